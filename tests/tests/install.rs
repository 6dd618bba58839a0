//! Installable (issue 17): `cargo install --path companion --root DIR` (and the emulator, the relay, the
//! planner) gives binaries that need nothing from the checkout. From an empty folder outside it,
//! `DIR/bin/companion mission …/left.toml` plans and flies the left seed mission with the compiled-in
//! defaults, reading only the mission file and the workspace it names, and says so in report.json.
//!
//! Cheap on CI: the install reuses this test run's build (`--debug` or not as the test was built, the same
//! `--target-dir`, `--locked --offline`), so it links and copies; it builds nothing that the tests did not.
//! That holds for `companion` and `planner`, whose dependencies resolve to the same features alone as in
//! the workspace. `vehicle-emu` and `faultrelay` alone resolve `futures` (and through it the mavlink crates)
//! without the companion's features, so installing them rebuilds the dialect: about two minutes each on
//! CI's two cores. The default test runs their workspace builds from the empty folder instead; the
//! `#[ignore]`d one installs them too (`cargo test -p subsweep-tests --test install -- --ignored`).

mod common;

use common::{bin as workspace_bin, free_udp_port, params, repo_root};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Instant;

/// target/ and the profile (`debug` / `release`) this test was built in.
fn target_and_profile() -> (PathBuf, String) {
    let exe = std::env::current_exe().expect("current_exe");
    // target/<profile>/deps/<test>-<hash>
    let profile_dir = exe.parent().unwrap().parent().unwrap();
    let profile = profile_dir
        .file_name()
        .unwrap()
        .to_string_lossy()
        .into_owned();
    (profile_dir.parent().unwrap().to_path_buf(), profile)
}

/// `cargo install --path <package> --root <root>` into a fresh root, from this test's build.
fn install(package: &str, root: &Path) {
    let (target, profile) = target_and_profile();
    let mut cmd = Command::new(env!("CARGO"));
    cmd.arg("install")
        .arg("--path")
        .arg(repo_root().join(package))
        .arg("--root")
        .arg(root)
        .arg("--target-dir")
        .arg(&target)
        .args(["--locked", "--offline", "--quiet", "--no-track"]);
    if profile == "debug" {
        cmd.arg("--debug");
    }
    let out = cmd.output().expect("cargo install");
    assert!(
        out.status.success(),
        "cargo install --path {package} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Runs an installed binary from `cwd` with a bare environment (no cargo variables), killed after
/// `limit_s` s of wall time (a guard only, never the verdict).
fn run_installed(exe: &Path, cwd: &Path, args: &[&str], limit_s: u64) -> std::process::Output {
    let mut child = Command::new(exe)
        .args(args)
        .current_dir(cwd)
        .env_clear()
        .env("PATH", "/usr/bin:/bin")
        .env("RUST_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the installed binary");
    let start = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed().as_secs() > limit_s {
            let _ = child.kill();
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().unwrap()
}

#[test]
fn installed_binaries_fly_from_an_empty_folder_with_the_compiled_in_defaults() {
    let root = tempfile::tempdir().unwrap();
    let empty = tempfile::tempdir().unwrap();
    let t0 = Instant::now();
    for package in ["companion", "planner"] {
        install(package, root.path());
    }
    let install_s = t0.elapsed().as_secs_f64();
    let installed = |name: &str| root.path().join("bin").join(name);
    for name in ["companion", "planner"] {
        assert!(installed(name).is_file(), "{name} not installed");
    }
    // The emulator and the relay as the workspace built them (installed by the ignored test below).
    let bin = |name: &str| match name {
        "vehicle-emu" | "subsweep-relay" => workspace_bin(name),
        n => installed(n),
    };

    // The left seed mission, from the checkout, flown from an empty folder.
    let left = params("missions/left.toml");
    let out = run_installed(
        &bin("companion"),
        empty.path(),
        &["mission", left.to_str().unwrap(), "--out", "run", "--quiet"],
        600,
    );
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(0),
        "companion mission left.toml:\n{stdout}\n{stderr}"
    );
    assert!(
        stdout
            .trim_end()
            .lines()
            .last()
            .unwrap_or("")
            .contains("completed, funnel held"),
        "{stdout}"
    );
    let run = empty.path().join("run");
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("report.json")).unwrap()).unwrap();
    let p = &report["parameters"];
    assert_eq!(p["controller"], "compiled-in defaults", "{p}");
    assert_eq!(p["vehicle"], "compiled-in defaults", "{p}");
    let canonical = std::fs::canonicalize(&left).unwrap();
    assert_eq!(p["mission"], canonical.to_str().unwrap(), "{p}");
    assert!(
        p["workspace"]
            .as_str()
            .unwrap()
            .ends_with("workspaces/fig8-left.toml"),
        "{p}"
    );
    assert!(
        report["coverage"].as_f64().unwrap() > 0.97,
        "{}",
        report["coverage"]
    );
    for f in [
        "control.csv",
        "telemetry.tlog",
        "plan.json",
        "report.svg",
        "funnel.svg",
    ] {
        assert!(run.join(f).is_file(), "{f}");
    }
    // Nothing was written anywhere but where the output was asked for.
    let written: Vec<_> = std::fs::read_dir(empty.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(written, ["run"]);

    // A bare workspace in that folder: the compiled-in mission sections, no mission file.
    std::fs::copy(params("workspaces/fig5.toml"), empty.path().join("ws.toml")).unwrap();
    let out = run_installed(
        &bin("companion"),
        empty.path(),
        &["tune", "ws.toml", "--json"],
        120,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["given"]["feasible"], true, "{v}");

    // The planner, the emulator and the relay run from there too.
    let out = run_installed(
        &bin("planner"),
        empty.path(),
        &["plan", "ws.toml", "--out", "plan.json", "--quiet"],
        120,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    emulator_and_relay_run(&bin("vehicle-emu"), &bin("subsweep-relay"), empty.path());
    eprintln!(
        "install: {install_s:.1} s for companion and planner; whole test {:.1} s",
        t0.elapsed().as_secs_f64()
    );
}

/// `cargo install` of the emulator and the relay: they install and run from an empty folder with
/// a bare environment. Ignored by default: each rebuilds the mavlink dialect (see the module doc).
#[test]
#[ignore]
fn emulator_and_relay_install_and_run_from_an_empty_folder() {
    let root = tempfile::tempdir().unwrap();
    let empty = tempfile::tempdir().unwrap();
    for package in ["vehicle-emu", "faultrelay"] {
        install(package, root.path());
    }
    let bin = |name: &str| root.path().join("bin").join(name);
    emulator_and_relay_run(&bin("vehicle-emu"), &bin("subsweep-relay"), empty.path());
}

/// The emulator runs 5 s of simulated time from `dir` and the relay floods it briefly.
fn emulator_and_relay_run(emulator: &Path, relay: &Path, dir: &Path) {
    let port = free_udp_port().to_string();
    let out = run_installed(
        emulator,
        dir,
        &[
            "--out",
            &format!("udpout:127.0.0.1:{port}"),
            "--speedup",
            "max",
            "--duration",
            "5",
        ],
        60,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let summary: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(summary["sim_time_s"].as_f64().unwrap() >= 5.0, "{summary}");
    let out = run_installed(
        relay,
        dir,
        &[
            "flood",
            "--target",
            &format!("127.0.0.1:{port}"),
            "--rate",
            "100",
            "--seconds",
            "0.2",
        ],
        60,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
