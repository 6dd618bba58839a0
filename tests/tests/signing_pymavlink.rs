//! MAVLink 2 signing interop with real pymavlink (tests/python/signing_interop.py): the
//! `vehicle-emu` binary with `--signing-passphrase` (or none, for SETUP_SIGNING) sending to
//! a pymavlink `udpin` GCS. Each run also reads the emulator's own counters from the JSON
//! summary it prints at `--duration`.

mod common;

use common::{ChildGuard, bin, free_udp_port, python, repo_root};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::process::{Command, Stdio};

const PASSPHRASE: &str = "seafloor survey key";

/// Runs a scenario against an emulator started with `emu_args`; returns (pymavlink's
/// observations, the emulator's summary).
fn run(scenario: &str, emu_args: &[&str]) -> (Value, Value) {
    let port = free_udp_port();
    let mut py = Command::new(python())
        .arg(repo_root().join("tests/python/signing_interop.py"))
        .args([scenario, &port.to_string(), PASSPHRASE])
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
        assert!(
            py_err.read_line(&mut line).expect("python stderr") > 0,
            "python exited before it was ready"
        );
        if line.trim() == "READY" {
            break;
        }
    }
    // 150 s of vehicle time at 20x: 7.5 s of wall time, longer than any scenario.
    let mut emu = Command::new(bin("vehicle-emu"))
        .args(["--out", &format!("udpout:127.0.0.1:{port}")])
        .args(["--speedup", "20", "--duration", "150"])
        .args(emu_args)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("start vehicle-emu");
    let mut emu_out = emu.stdout.take().unwrap();
    let mut emu = ChildGuard(emu);
    let mut out = String::new();
    py_out.read_to_string(&mut out).expect("python stdout");
    let mut rest = String::new();
    let _ = py_err.read_to_string(&mut rest);
    let status = py.0.wait().expect("python wait");
    let v: Value = serde_json::from_str(out.trim())
        .unwrap_or_else(|e| panic!("bad JSON from {scenario}: {e}: {out:?}\n{rest}"));
    assert!(
        status.success() && v.get("error").is_none(),
        "{scenario} failed: {v}\n{rest}"
    );
    let mut summary = String::new();
    emu_out
        .read_to_string(&mut summary)
        .expect("emulator stdout");
    assert!(emu.0.wait().expect("emulator wait").success());
    let s: Value = serde_json::from_str(summary.trim())
        .unwrap_or_else(|e| panic!("bad emulator summary: {e}: {summary:?}"));
    eprintln!(
        "{scenario}: pymavlink {v}\n  emulator traffic {}",
        s["traffic"]
    );
    (v, s)
}

fn n(v: &Value, path: &[&str]) -> u64 {
    let mut x = v;
    for k in path {
        x = &x[*k];
    }
    x.as_u64()
        .unwrap_or_else(|| panic!("{path:?} missing in {v}"))
}

fn texts(v: &Value) -> Vec<String> {
    v["texts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| t.as_str().unwrap().to_string())
        .collect()
}

/// The same key on both sides: pymavlink arms the emulator, and every frame it got from
/// the emulator carried a valid signature.
#[test]
fn pymavlink_with_the_key_arms_and_sees_valid_signatures() {
    let (v, s) = run("same_key", &["--signing-passphrase", PASSPHRASE]);
    assert!(v["armed_ms"].is_u64(), "{v}");
    assert_eq!(v["armed"], true);
    assert!(n(&v, &["signing", "goodsig"]) > 20, "{v}");
    assert_eq!(n(&v, &["signing", "badsig"]), 0);
    assert_eq!(
        n(&v, &["signing", "sig_count"]),
        n(&v, &["signing", "goodsig"]),
        "all signed"
    );
    assert_eq!(
        n(&s, &["traffic", "bad_signature"]) + n(&s, &["traffic", "replayed"]),
        0
    );
    assert_eq!(n(&s, &["traffic", "unsigned_rejected"]), 0);
    assert!(s["armed"].as_bool().is_some());
}

/// Without a key pymavlink cannot arm: no ACK at all, the emulator says why once, and its
/// counters show the refused unsigned frames.
#[test]
fn pymavlink_without_the_key_cannot_arm() {
    let (v, s) = run("no_key", &["--signing-passphrase", PASSPHRASE]);
    assert!(v["armed_ms"].is_null(), "{v}");
    assert_eq!(v["armed"], false);
    assert!(
        v["results"].as_array().unwrap().iter().all(|r| r.is_null()),
        "ignored, not answered: {v}"
    );
    let said: Vec<_> = texts(&v)
        .into_iter()
        .filter(|t| t.starts_with("Signing required"))
        .collect();
    assert_eq!(said, ["Signing required: ignoring unsigned messages"]);
    assert!(n(&s, &["traffic", "unsigned_rejected"]) >= 6, "{s}");
    assert_eq!(s["armed"], false);
}

/// With a wrong key the commands are refused as wrongly signed.
#[test]
fn pymavlink_with_a_wrong_key_cannot_arm() {
    let (v, s) = run("wrong_key", &["--signing-passphrase", PASSPHRASE]);
    assert!(v["armed_ms"].is_null(), "{v}");
    assert_eq!(v["armed"], false);
    assert!(
        n(&v, &["signing", "badsig"]) > 0,
        "pymavlink cannot verify ours either"
    );
    assert!(
        texts(&v).contains(&"Signing required: ignoring wrongly signed messages".to_string()),
        "{v}"
    );
    assert!(n(&s, &["traffic", "bad_signature"]) >= 6, "{s}");
    assert_eq!(n(&s, &["traffic", "unsigned_rejected"]), 0, "{s}");
}

/// A signed COMMAND_LONG arm captured and sent again after a disarm is a replay: refused,
/// unanswered, counted.
#[test]
fn a_replayed_signed_arm_is_refused() {
    let (v, s) = run("replay", &["--signing-passphrase", PASSPHRASE]);
    assert!(v["armed_ms"].is_u64(), "{v}");
    assert_eq!(v["disarm_result"], 0, "MAV_RESULT_ACCEPTED");
    assert_eq!(v["armed_after_disarm"], false);
    assert_eq!(v["replay_acks"], 0, "{v}");
    assert_eq!(v["armed_after_replay"], false);
    assert!(n(&s, &["traffic", "replayed"]) >= 3, "{s}");
}

/// SETUP_SIGNING from pymavlink (what MAVProxy's `signing setup` sends) installs the key:
/// from then on the emulator's frames verify under it and signed commands arm.
#[test]
fn setup_signing_from_pymavlink_installs_the_key() {
    let (v, s) = run("setup", &[]);
    assert!(v["armed_ms"].is_u64(), "{v}");
    assert!(n(&v, &["goodsig_after_setup"]) > 20, "{v}");
    assert_eq!(n(&s, &["traffic", "bad_signature"]), 0, "{s}");
}
