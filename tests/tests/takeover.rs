//! End to end: the pilot beside the companion (issue 21). A second GCS (pymavlink, system
//! 255 component 240 as Cockpit through mavlink2rest) on a MAVLink router between the
//! emulator and the companion (tests/python/second_gcs.py: every datagram forwarded, as
//! BlueOS's router does, and the GCS's own frames sent to both through the same sockets)
//! takes over with MANUAL_CONTROL, pauses, resumes and aborts with COMMAND_LONG; the
//! companion's setpoints, its COMMAND_ACKs, its exit status and report.json are checked.
//!
//! In lockstep (`vehicle-emu --lockstep`): the GCS paces itself on the vehicle's clock,
//! and while the companion is silent it answers each sample with an override that takes
//! no channel, so the results do not depend on the machine's load.

mod common;

use common::{ChildGuard, bin, free_udp_port, python, repo_root};
use serde_json::Value;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;

/// Missions are CPU-heavy (2-core CI): one at a time.
static HEAVY: Mutex<()> = Mutex::new(());

const ACCEPTED: i64 = 0;
const TEMPORARILY_REJECTED: i64 = 1;

/// Three 6 m sweeps 1 m apart (17 m), as plan.json.
fn small_plan(dir: &Path) -> PathBuf {
    let path = [
        [0.5, 0.5],
        [6.5, 0.5],
        [6.5, 1.5],
        [0.5, 1.5],
        [0.5, 2.5],
        [6.5, 2.5],
    ];
    let plan = serde_json::json!({
        "workspace": {"name": "small", "footprint_m": 1.0,
            "boundary": [[0.0, 0.0], [7.0, 0.0], [7.0, 3.0], [0.0, 3.0]], "obstacles": []},
        "decomposition": "none", "transitions": "straight", "num_sweeps": 3, "num_turns": 2,
        "sweep_length_m": 18.0, "transition_length_m": 2.0, "path_length_m": 20.0,
        "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
        "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
    });
    let p = dir.join("plan.json");
    std::fs::write(&p, serde_json::to_string(&plan).unwrap()).unwrap();
    p
}

struct Flown {
    code: i32,
    stdout: String,
    stderr: String,
    report: Value,
    gcs: Value,
}

/// The router with its second GCS running `scenario`, the emulator behind it in lockstep,
/// the companion in front; flown to the companion's end.
fn fly(scenario: &str) -> Flown {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = small_plan(dir.path());
    let out = dir.path().join("run");
    let (vport, cport) = (free_udp_port(), free_udp_port());
    let mut router = ChildGuard(
        Command::new(python())
            .arg(repo_root().join("tests/python/second_gcs.py"))
            .args([scenario, &vport.to_string(), &cport.to_string()])
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the router"),
    );
    let mut err = BufReader::new(router.0.stderr.take().unwrap());
    let mut line = String::new();
    err.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "router: {line}");
    let _emu = ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args(["--out", &format!("udpout:127.0.0.1:{vport}"), "--lockstep"])
            .arg("--params")
            .arg(common::params("vehicle/bluerov2.toml"))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start vehicle-emu"),
    );
    let output = Command::new(bin("companion"))
        .arg("run")
        .arg("--plan")
        .arg(&plan)
        .args(["--connect", &format!("udpin:127.0.0.1:{cport}")])
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--max-time", "300"])
        .output()
        .unwrap();
    // The companion ended: the router reports.
    drop(router.0.stdin.take());
    let mut text = String::new();
    router
        .0
        .stdout
        .take()
        .unwrap()
        .read_to_string(&mut text)
        .unwrap();
    let mut rest = String::new();
    let _ = err.read_to_string(&mut rest);
    let gcs: Value = serde_json::from_str(&text)
        .unwrap_or_else(|e| panic!("router output {text:?}: {e}; stderr {rest}"));
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    let report_path = out.join("report.json");
    let report: Value = serde_json::from_str(
        &std::fs::read_to_string(&report_path)
            .unwrap_or_else(|e| panic!("{}: {e}; {stderr}", report_path.display())),
    )
    .unwrap();
    Flown {
        code: output.status.code().unwrap_or(-1),
        stdout: String::from_utf8_lossy(&output.stdout).to_string(),
        stderr,
        report,
        gcs,
    }
}

fn acks(gcs: &Value) -> Vec<(String, i64)> {
    gcs["acks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            (
                a["state"].as_str().unwrap().to_string(),
                a["result"].as_i64().unwrap(),
            )
        })
        .collect()
}

fn tail(s: &str) -> &str {
    &s[s.len().saturating_sub(3000)..]
}

#[test]
fn a_second_gcs_takes_over_the_companion_falls_silent_and_resumes_when_asked() {
    let f = fly("takeover");
    let (r, g) = (&f.report, &f.gcs);
    assert_eq!(f.code, 0, "{g}\n{}\n{}", f.stdout, tail(&f.stderr));
    assert_eq!(r["ending"]["kind"], "completed", "{}", r["ending"]);
    assert_eq!(r["funnel_held"], Value::Bool(true));
    assert_eq!(g["final_state"], "resumed", "{g}");
    // Within one control period: at most the setpoint already on its way.
    let during = g["companion_setpoints_during_takeover"].as_i64().unwrap();
    assert!(
        during <= 1,
        "{during} setpoints of ours while the pilot flew: {g}"
    );
    assert_eq!(g["companion_overrides_taking_channels"], 0, "{g}");
    assert!(g["pilot_frames"].as_i64().unwrap() >= 25, "{g}");
    // The pilot's sticks moved the vehicle: they reached it and ours did not fight them.
    let (a, b) = (&g["pos_at_takeover"], &g["pos_after_pilot"]);
    let moved = (a[0].as_f64().unwrap() - b[0].as_f64().unwrap())
        .hypot(a[1].as_f64().unwrap() - b[1].as_f64().unwrap());
    assert!(moved > 0.3, "the pilot moved it {moved} m: {g}");
    // Resume too soon is refused; after the quiet time it is accepted.
    let acks = acks(g);
    assert_eq!(
        acks,
        vec![
            ("takeover".to_string(), TEMPORARILY_REJECTED),
            ("resumed".to_string(), ACCEPTED)
        ],
        "{g}"
    );
    let texts = g["companion_texts"].to_string();
    assert!(texts.contains("takeover"), "{texts}");
    // report.json: when, by whom, how long.
    let t = r["takeovers"].as_array().unwrap();
    assert_eq!(t.len(), 1, "{}", r["takeovers"]);
    assert_eq!(t[0]["by_sysid"], 255);
    assert_eq!(t[0]["by_compid"], 240);
    let at = t[0]["at_vehicle_s"].as_f64().unwrap();
    let takeover_at = g["takeover_at_s"].as_f64().unwrap();
    assert!((at - takeover_at).abs() < 0.5, "{at} vs {takeover_at}");
    let d = t[0]["duration_s"].as_f64().unwrap();
    assert!((2.0..=3.5).contains(&d), "pilot input for {d} s");
    assert!(t[0]["resumed_at_vehicle_s"].as_f64().unwrap() > at + 8.0);
}

#[test]
fn pause_by_command_long_stops_the_vehicle_and_resume_completes() {
    let f = fly("pause");
    let (r, g) = (&f.report, &f.gcs);
    assert_eq!(f.code, 0, "{g}\n{}\n{}", f.stdout, tail(&f.stderr));
    assert_eq!(r["ending"]["kind"], "completed", "{}", r["ending"]);
    assert_eq!(r["funnel_held"], Value::Bool(true));
    assert_eq!(
        acks(g),
        vec![
            ("paused".to_string(), ACCEPTED),
            ("resumed".to_string(), ACCEPTED)
        ],
        "{g}"
    );
    // At most the setpoint already on its way when the pause was sent.
    let n = g["companion_nonneutral_during_pause"].as_i64().unwrap();
    assert!(n <= 1, "{n} non-neutral setpoints while paused: {g}");
    let v = g["pause_speed_mps"].as_f64().unwrap();
    assert!(v < 0.05, "still moving at {v} m/s 8 s into the pause");
    let p = r["pauses"].as_array().unwrap();
    assert_eq!(p.len(), 1, "{}", r["pauses"]);
    assert!(
        p[0]["by"]
            .as_str()
            .unwrap()
            .contains("system 255 component 240")
    );
    assert!(r["takeovers"].as_array().unwrap().is_empty());
}

#[test]
fn abort_by_command_long_disarms_and_says_so() {
    let f = fly("abort");
    let (r, g) = (&f.report, &f.gcs);
    assert_eq!(f.code, 2, "{g}\n{}", tail(&f.stderr));
    assert_eq!(r["ending"]["kind"], "aborted");
    assert_eq!(r["ending"]["cause"]["cause"], "operator", "{}", r["ending"]);
    assert_eq!(acks(g), vec![("aborted".to_string(), ACCEPTED)], "{g}");
    let last = f.stdout.lines().last().unwrap_or_default();
    assert!(last.contains("ABORTED: aborted by the operator"), "{last}");
    assert!(f.stderr.contains("disarmed"), "{}", tail(&f.stderr));
}
