//! A mission that cannot progress ends by the watchdog, says so in its exit status, its
//! last line and report.json, and leaves every output behind: the companion binary against
//! its embedded emulator over loopback UDP.

mod common;

use common::{bin, params};
use std::process::Command;

#[test]
fn a_mission_against_a_current_it_cannot_beat_ends_stalled_with_exit_2_and_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    // 1.2 m/s of current against a vehicle whose τ_max gives about half a metre a
    // second: it never reaches its first target. The stall limit is 40 s of vehicle time.
    let o = Command::new(bin("companion"))
        .arg("mission")
        .arg(params("workspaces/fig5.toml"))
        .args([
            "--current",
            "-1.2,0",
            "--stall-timeout",
            "40",
            "--speedup",
            "40",
        ])
        .args(["--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "stdout {stdout}\nstderr {stderr}");
    let last = stdout.lines().last().unwrap_or("");
    assert!(last.contains("ABORTED: stalled at waypoint"), "{last}");
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(r["ending"]["kind"], "aborted");
    assert!(
        r["ending"]["reason"]
            .as_str()
            .unwrap()
            .starts_with("stalled at waypoint"),
        "{}",
        r["ending"]
    );
    assert_eq!(r["funnel_held"], false);
    assert_eq!(r["completed"], false);
    // Ended by the stall limit (40 s), not the time limit.
    let t = r["mission_time_s"].as_f64().unwrap();
    assert!(t < r["time_limit_s"].as_f64().unwrap(), "{t}");
    for f in ["control.csv", "telemetry.tlog", "plan.json", "report.svg"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

#[test]
fn a_survey_at_the_surface_is_refused_unless_asked_for() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(bin("companion"))
        .arg("mission")
        .arg(params("workspaces/fig5.toml"))
        .args(["--depth", "0.2", "--quiet", "--out"])
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("at the surface"), "{stderr}");
}
