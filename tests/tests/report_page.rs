//! End to end: a finished run opened in the mission page (`companion report RUN_DIR
//! --serve`, issue 21 item 4) over real HTTP on loopback. A small plan is flown first (a
//! real emulator process, free lockstep: a few seconds); the served page's state is the
//! finished run's (its verdict, report.json's coverage, control.csv's track), every action
//! is refused (the mission is over), and a folder that is not a run is a clear error.

mod common;

use common::web::{Events, http, page_address, small_plan};
use common::{ChildGuard, bin, free_udp_port};
use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

/// Flies `plan` to the end into `out` (exit 0).
fn fly(plan: &Path, out: &Path) {
    let port = free_udp_port();
    let _emu = ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args(["--out", &format!("udpout:127.0.0.1:{port}"), "--lockstep"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let o = Command::new(bin("companion"))
        .args(["run", "--plan"])
        .arg(plan)
        .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
        .args(["--quiet", "--max-time", "600", "--out"])
        .arg(out)
        .output()
        .unwrap();
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}

#[test]
fn a_finished_run_opens_in_the_page_read_only() {
    let dir = tempfile::tempdir().unwrap();
    let plan = small_plan(dir.path());
    let out = dir.path().join("run");
    fly(&plan, &out);
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let csv = std::fs::read_to_string(out.join("control.csv")).unwrap();
    let last_row: Vec<&str> = csv.lines().last().unwrap().split(',').collect();
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = |name: &str| -> f64 {
        last_row[header.iter().position(|h| *h == name).unwrap()]
            .parse()
            .unwrap()
    };
    let (last_x, last_y) = (col("x_m"), col("y_m"));
    let before = std::fs::read(out.join("report.json")).unwrap();

    let mut srv = ChildGuard(
        Command::new(bin("companion"))
            .arg("report")
            .arg(&out)
            .args(["--serve", "127.0.0.1:0"])
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap(),
    );
    let mut first = String::new();
    BufReader::new(srv.0.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(first.starts_with("report page: http://"), "{first:?}");
    assert!(first.contains("completed, funnel held"), "{first:?}");
    let (addr, _) = page_address(&first);

    // The same page, its assets compiled in.
    let (code, _, body) = http(addr, "GET", "/", None);
    assert_eq!(code, 200);
    assert!(body.contains("<title>subsweep mission</title>"));
    assert_eq!(http(addr, "GET", "/page.js", None).0, 200);
    // The mission: the plan's workspace and path, and the page told it is over.
    let (_, _, body) = http(addr, "GET", "/api/mission", None);
    let mission: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(mission["path"].as_array().unwrap().len(), 6);
    assert_eq!(mission["rings"][0].as_array().unwrap().len(), 5);
    assert!(
        mission["finished"]
            .as_str()
            .is_some_and(|s| s.contains("read-only")),
        "{mission}"
    );

    // The state: the finished run's verdict, report.json's coverage, control.csv's track.
    let (code, _, body) = http(addr, "GET", "/api/live", None);
    assert_eq!(code, 200);
    let live: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(live["phase"], "done");
    assert_eq!(live["verdict"], "completed, funnel held", "{live}");
    assert_eq!(live["coverage"], report["coverage"]);
    assert!(report["coverage"].as_f64().unwrap() > 0.5);
    assert_eq!(live["steps"], report["control_steps"]);
    assert_eq!(live["waypoints"], report["waypoints"]);
    assert_eq!(live["t_s"], report["mission_time_s"]);
    let track = live["track"].as_array().unwrap();
    assert!(track.len() > 20, "{}", track.len());
    let end = track.last().unwrap();
    let gap = (end[0].as_f64().unwrap() - last_x).hypot(end[1].as_f64().unwrap() - last_y);
    assert!(
        gap < 0.25,
        "the track ends where control.csv ends: {gap:.3} m"
    );
    assert!(
        (live["pose"][0].as_f64().unwrap() - last_x).abs() < 1e-9,
        "{live}"
    );
    // The stream gives the same picture.
    let u = Events::open(addr).next().expect("one update");
    assert_eq!(u["verdict"], live["verdict"]);
    assert_eq!(u["track"].as_array().unwrap().len(), track.len());

    // Every action refused, with a token or without: the mission is over.
    for (what, token) in [("pause", None), ("resume", Some("0000")), ("abort", None)] {
        let (code, _, body) = http(addr, "POST", &format!("/api/{what}"), token);
        assert_eq!(code, 409, "{what}: {body}");
        let a: Value = serde_json::from_str(&body).unwrap();
        assert_eq!(a["accepted"], false);
        assert_eq!(a["result"], "MISSION_OVER", "{a}");
    }
    // Read-only: the run folder is as it was.
    assert_eq!(std::fs::read(out.join("report.json")).unwrap(), before);
}

#[test]
fn a_folder_that_is_not_a_finished_run_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let serve = |d: &Path| {
        Command::new(bin("companion"))
            .arg("report")
            .arg(d)
            .args(["--serve", "127.0.0.1:0"])
            .output()
            .unwrap()
    };
    let missing = dir.path().join("no-such-run");
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let broken = dir.path().join("broken");
    std::fs::create_dir(&broken).unwrap();
    std::fs::write(broken.join("report.json"), "{\"completed\": true,}").unwrap();
    for (d, says) in [
        (&missing, "no-such-run: no such directory".to_string()),
        (&empty, "report.json: not found".to_string()),
        (
            &broken,
            format!(
                "{}: trailing comma at line 1",
                broken.join("report.json").display()
            ),
        ),
    ] {
        let o = serve(d);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{}: {err}", d.display());
        assert!(err.contains(&says), "{}: {err}", d.display());
        assert!(!err.contains("panicked"), "{err}");
    }
}
