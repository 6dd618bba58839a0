//! A pymavlink script against the `vehicle-emu` binary: the script binds its `udpin` socket
//! first (it prints READY on stderr), then the emulator starts sending to it; the script's
//! stdout is one JSON object, its verdict.

use super::{ChildGuard, bin, free_udp_port, params, python, repo_root};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};

/// Runs `tests/python/<script>` with `args[0]`, the port, then `args[1..]`, against the
/// emulator (shipped BlueROV2 file, `--speedup speedup`, and `extra`); panics with the
/// script's stderr unless it exits 0 with JSON that has no `error`.
pub fn run_against_emulator(script: &str, args: &[&str], speedup: f64, extra: &[&str]) -> Value {
    let port = free_udp_port();
    let mut py = Command::new(python())
        .arg(repo_root().join("tests/python").join(script))
        .arg(args[0])
        .arg(port.to_string())
        .args(&args[1..])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start python");
    let mut py_err = BufReader::new(py.stderr.take().unwrap());
    let mut py_out = py.stdout.take().unwrap();
    let mut py = ChildGuard(py);
    let mut line = String::new();
    loop {
        line.clear();
        let n = py_err.read_line(&mut line).expect("python stderr");
        assert!(n > 0, "python exited before it was ready");
        if line.trim() == "READY" {
            break;
        }
    }
    let _emu = ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args(["--out", &format!("udpout:127.0.0.1:{port}")])
            .args(["--speedup", &speedup.to_string()])
            .arg("--params")
            .arg(params("vehicle/bluerov2.toml"))
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start vehicle-emu"),
    );
    let mut out = String::new();
    py_out.read_to_string(&mut out).expect("python stdout");
    let mut rest = String::new();
    let _ = py_err.read_to_string(&mut rest);
    let status = py.0.wait().expect("python wait");
    let v: Value = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("bad JSON from {script} {args:?}: {e}: {out:?}\n{rest}"));
    assert!(
        status.success() && v.get("error").is_none(),
        "{script} {args:?} failed: {v}\n{rest}"
    );
    v
}
