//! End to end: the live mission page (`--web`, issue 21 items 3 and 4) over real HTTP on
//! loopback, against a real emulator process in lockstep, paced (`--speedup`) so that the
//! page has a mission to watch. The page is read as a browser would (GET /, the SSE
//! stream), BlueOS's helper's `/register_service` is checked, an action without the token
//! is refused and changes nothing, pause with the token stops the flown steps and the
//! vehicle, resume flies on, and the mission completes with the funnel held.

mod common;

use common::web::{Events, http, pose, start_page_mission};
use serde_json::Value;
use std::io::Read;

#[test]
fn the_page_shows_the_mission_and_its_token_gates_pause_and_resume() {
    let mut m = start_page_mission("8");
    let (addr, token, out) = (m.addr, m.token.clone(), m.out.clone());

    // The page, with the title BlueOS's helper shows, its assets compiled in.
    let (code, head, body) = http(addr, "GET", "/", None);
    assert_eq!(code, 200);
    assert!(
        head.to_ascii_lowercase()
            .contains("content-type: text/html")
    );
    assert!(body.contains("<title>subsweep mission</title>"), "{body}");
    for asset in ["/page.js", "/page.css", "/icon.svg"] {
        assert_eq!(http(addr, "GET", asset, None).0, 200, "{asset}");
    }
    // BlueOS's ServiceMetadata.
    let (code, _, body) = http(addr, "GET", "/register_service", None);
    assert_eq!(code, 200);
    let meta: Value = serde_json::from_str(&body).unwrap();
    for field in [
        "name",
        "description",
        "icon",
        "company",
        "version",
        "webpage",
        "api",
    ] {
        assert!(
            meta[field].as_str().is_some_and(|s| !s.is_empty()),
            "{field}: {meta}"
        );
    }
    assert_eq!(meta["works_in_relative_paths"], true);
    let (_, _, body) = http(addr, "GET", "/api/mission", None);
    let mission: Value = serde_json::from_str(&body).unwrap();
    assert_eq!(mission["path"].as_array().unwrap().len(), 6);
    assert_eq!(mission["rings"][0].as_array().unwrap().len(), 5);

    // Flying: the coverage rises and the track grows, on the stream.
    let mut ev = Events::open(addr);
    let mut track = Vec::new();
    let early = ev.until(4000, &mut track, |u| {
        u["phase"] == "fly" && u["coverage"].as_f64().is_some_and(|c| c > 0.0)
    });
    let n0 = track.len();
    let c0 = early["coverage"].as_f64().unwrap();
    let later = ev.until(4000, &mut track, |u| {
        u["coverage"].as_f64().unwrap() > c0 + 0.05
    });
    assert!(track.len() > n0, "the track grew");
    assert!(later["link"]["frames_in"].as_u64().unwrap() > 0);
    assert!(later["funnel_margin"][0].as_f64().unwrap() > 0.0);

    // Without the token (or with a wrong one): refused, nothing changes.
    let steps_before = later["steps"].as_u64().unwrap();
    for t in [None, Some("0000")] {
        let (code, _, body) = http(addr, "POST", "/api/pause", t);
        assert_eq!(code, 401, "{body}");
        let (code, _, _) = http(addr, "POST", "/api/abort", t);
        assert_eq!(code, 401);
    }
    let u = ev.until(4000, &mut track, |u| {
        u["steps"].as_u64().unwrap() > steps_before + 20
    });
    assert_eq!(u["phase"], "fly", "still flying after the refused actions");

    // With the token: paused; no flown step while paused, and the vehicle stops.
    let (code, _, body) = http(addr, "POST", "/api/pause", Some(&token));
    assert_eq!(code, 200, "{body}");
    let p = ev.until(400, &mut track, |u| u["phase"] == "paused");
    let steps_paused = p["steps"].as_u64().unwrap();
    let mut poses = Vec::new();
    for _ in 0..12 {
        let u = ev.until(1, &mut track, |_| true);
        assert_eq!(u["phase"], "paused");
        assert_eq!(
            u["steps"].as_u64().unwrap(),
            steps_paused,
            "no control step while paused"
        );
        poses.push(pose(&u));
    }
    let (a, b) = (poses[6], poses[11]);
    let moved = (a[0] - b[0]).hypot(a[1] - b[1]);
    assert!(
        moved < 0.15,
        "the vehicle stopped: {moved:.3} m over the last updates"
    );

    // Resume with the token: it flies on and completes, funnel held.
    let (code, _, body) = http(addr, "POST", "/api/resume", Some(&token));
    assert_eq!(code, 200, "{body}");
    let f = ev.until(400, &mut track, |u| u["phase"] == "fly");
    assert!(f["steps"].as_u64().unwrap() >= steps_paused);
    let done = ev.until(100_000, &mut track, |u| u["verdict"].is_string());
    assert!(
        done["verdict"]
            .as_str()
            .unwrap()
            .contains("completed, funnel held"),
        "{done}"
    );
    let mut rest = String::new();
    m.stdout.read_to_string(&mut rest).unwrap();
    let status = m.comp.0.wait().unwrap();
    assert_eq!(status.code(), Some(0), "{rest}");
    assert!(
        rest.trim_end()
            .lines()
            .last()
            .unwrap()
            .contains("completed, funnel held")
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["funnel_violations"], 0);
    assert_eq!(
        report["pauses"].as_array().unwrap().len(),
        1,
        "{}",
        report["pauses"]
    );
    // The figure the README reports (page open).
    eprintln!(
        "control_latency_ms with the page open: {}",
        report["control_latency_ms"]
    );
}
