//! Every numeric value a user types is checked before anything starts: a clear error
//! naming the flag or field, a non-zero exit that is not a panic's 101, and no panic
//! message.

mod common;

use common::{bin, params};
use std::process::{Command, Stdio};
use std::time::Duration;

/// Runs `exe args` (killed after 60 s) and expects a clean refusal mentioning `needle`.
fn refused(exe: &str, args: &[&str], needle: &str) {
    let mut child = Command::new(bin(exe))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn");
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("{exe} {args:?} did not refuse within 60 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    let code = out.status.code();
    assert!(
        code.is_some_and(|c| c != 0 && c != 101),
        "{exe} {args:?}: exit {code:?}\n{err}"
    );
    assert!(!err.contains("panicked"), "{exe} {args:?} panicked:\n{err}");
    assert!(
        err.contains(needle),
        "{exe} {args:?}: stderr lacks {needle:?}:\n{err}"
    );
}

#[test]
fn emulator_numbers() {
    refused("vehicle-emu", &["--speedup", "1e300"], "1e300");
    refused("vehicle-emu", &["--speedup", "-1"], "speed-up");
    refused("vehicle-emu", &["--speedup", "nan"], "speed-up");
    refused("vehicle-emu", &["--lockstep-timeout", "-1"], "lockstep");
    refused("vehicle-emu", &["--current", "nan,0"], "current");
    refused(
        "vehicle-emu",
        &["--current", "1e9,0", "--duration", "1"],
        "environment.current_ned_mps",
    );
}

#[test]
fn relay_numbers() {
    let relay = |extra: &[&str], needle: &str| {
        let mut a = vec!["--listen", "127.0.0.1:0", "--forward", "127.0.0.1:9"];
        a.extend_from_slice(extra);
        refused("subsweep-relay", &a, needle);
    };
    relay(&["--loss", "2"], "probability '2' must be within [0, 1]");
    relay(&["--up-delay-ms", "-1"], "'-1' for '--up-delay-ms");
    relay(&["--jitter-ms", "nan"], "finite");
    relay(&["--signal-blackout", "0"], "'0' for '--signal-blackout");
    refused(
        "subsweep-relay",
        &[
            "flood",
            "--target",
            "127.0.0.1:9",
            "--rate",
            "0",
            "--seconds",
            "1",
        ],
        "'0' for '--rate",
    );
}

#[test]
fn companion_numbers() {
    let left = params("missions/left.toml");
    let left = left.to_str().unwrap();
    refused(
        "companion",
        &["mission", left, "--speedup", "1e300"],
        "1e300",
    );
    refused(
        "companion",
        &["mission", left, "--speedup", "0"],
        "--speedup",
    );
    refused(
        "companion",
        &["mission", left, "--current", "nan,0"],
        "north",
    );
    refused(
        "companion",
        &["mission", left, "--current", "9,0"],
        "9.000 m/s",
    );
    refused(
        "companion",
        &["mission", left, "--stall-timeout", "-1"],
        "stall_s",
    );
    refused(
        "companion",
        &["mission", left, "--time-limit", "0"],
        "time_limit_s",
    );
    refused(
        "companion",
        &["tune", left, "--tau-max", "0,0.1"],
        "tau_max",
    );
    refused(
        "companion",
        &["tune", left, "--loop-delay", "-1"],
        "loop-delay",
    );
    let plan = tempfile::tempdir().unwrap();
    let out = Command::new(bin("planner"))
        .args(["plan", "--quiet"])
        .arg(params("workspaces/fig5.toml"))
        .arg("--out")
        .arg(plan.path().join("plan.json"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let p = plan.path().join("plan.json");
    let p = p.to_str().unwrap();
    let run = |extra: &[&str], needle: &str| {
        let mut a = vec!["run", "--plan", p, "--connect", "udpout:127.0.0.1:9"];
        a.extend_from_slice(extra);
        refused("companion", &a, needle);
    };
    run(&["--rate", "0"], "'0' for '--rate");
    run(&["--rate", "1e300"], "'1e300' for '--rate");
    run(&["--depth", "-3"], "'-3' for '--depth");
    run(&["--gcs-sysid", "0"], "'0' for '--gcs-sysid");
    run(&["--vehicle-timeout", "-1"], "vehicle-timeout");
    run(&["--position-timeout", "inf"], "position-timeout");
    refused(
        "companion",
        &[
            "upload",
            p,
            "--connect",
            "udpout:127.0.0.1:9",
            "--vehicle-timeout",
            "-1",
        ],
        "vehicle-timeout",
    );
}

#[test]
fn planner_numbers() {
    let dir = tempfile::tempdir().unwrap();
    let huge = dir.path().join("huge.gtsp");
    std::fs::write(
        &huge,
        "NAME: x\nTYPE: GTSP\nDIMENSION: 99999999999\nGTSP_SETS: 2\n\
         EDGE_WEIGHT_TYPE: EXPLICIT\nEDGE_WEIGHT_FORMAT: FULL_MATRIX\nEDGE_WEIGHT_SECTION\n0 1\n",
    )
    .unwrap();
    refused(
        "planner",
        &["gtsp", huge.to_str().unwrap()],
        "line 3: DIMENSION 99999999999 is too large",
    );
    let ws = params("workspaces/fig5.toml");
    let ws = ws.to_str().unwrap();
    refused(
        "planner",
        &["plan", ws, "--time-limit", "-1"],
        "time_limit_s",
    );
    refused("planner", &["plan", ws, "--footprint", "0"], "footprint");
}
