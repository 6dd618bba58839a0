//! End to end in a real browser (issue 21 item 5): headless Chromium (Debian's `chromium`,
//! installed by `scripts/test` where missing) loads the live mission page of a paced
//! lockstep mission (`vehicle-emu --lockstep --speedup 4`, `companion run --web`) and the
//! test reads what a person would see: the coverage figure rising, the yellow track drawn
//! on the map growing (pixels of the canvas), an action clicked without the token refused
//! with the mission still flying, PAUSE with the token (confirmed in the page's dialog)
//! stopping the vehicle (its pose and vehicle time still over many updates), RESUME, then
//! ABORT: the page shows the honest verdict and the companion exits 2.
//!
//! Skipped, loudly, only where no Chromium is installed. `SUBSWEEP_PAGE_SCREENSHOT=FILE`
//! writes a screenshot of the page mid-mission (docs/page.png is one).

mod common;

use common::cdp::{Browser, Page, chromium};
use common::web::start_page_mission;
use serde_json::Value;
use std::io::Read;

/// Pixels of the canvas drawn in the estimated track's colour (the night theme's
/// --est, #ffd23f, where the line is drawn opaque).
const TRACK_PIXELS: &str = r#"(() => {
  const c = document.getElementById("canvas");
  const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4)
    if (Math.abs(d[i] - 0xff) < 8 && Math.abs(d[i + 1] - 0xd2) < 8 && Math.abs(d[i + 2] - 0x3f) < 8) n++;
  return n;
})()"#;

/// The page's update count (each SSE update it took).
fn seq(p: &mut Page) -> u64 {
    p.eval("live ? live.seq : 0").as_u64().unwrap()
}

/// "12.3 %" → 0.123.
fn coverage(text: &str) -> Option<f64> {
    text.trim()
        .strip_suffix('%')
        .and_then(|t| t.trim().parse::<f64>().ok())
        .map(|p| p / 100.0)
}

/// "N 1.2 m  E 3.4 m  depth …" → [1.2, 3.4].
fn pose(text: &str) -> Option<[f64; 2]> {
    let w: Vec<&str> = text.split_whitespace().collect();
    let n = w.iter().position(|s| *s == "N")?;
    let e = w.iter().position(|s| *s == "E")?;
    Some([w.get(n + 1)?.parse().ok()?, w.get(e + 1)?.parse().ok()?])
}

#[test]
fn a_person_at_the_page_sees_the_mission_and_drives_it() {
    let Some(exe) = chromium() else {
        eprintln!(
            "\n\n*** SKIPPED browser_page: no Chromium found (install Debian's `chromium`, \
             as scripts/test does, or set SUBSWEEP_CHROMIUM) ***\n\n"
        );
        return;
    };
    // The browser first: its start-up does not eat into the mission.
    let mut browser = Browser::launch(&exe, 1280, 800);

    let mut m = start_page_mission("4");
    let (addr, token, out) = (m.addr, m.token.clone(), m.out.clone());

    let mut page = browser.open(&format!("http://{addr}/"));
    let title = page.until(200, "its title", |p| {
        let t = p.eval("document.title");
        (t == "subsweep mission").then_some(t)
    });
    assert_eq!(title, "subsweep mission");
    // The workspace's name in the header, from /api/mission.
    page.until(200, "the workspace's name", |p| {
        p.text("name").starts_with("small").then_some(())
    });

    // Flying: the coverage figure rises and the track drawn grows.
    let (c0, px0) = page.until(1200, "the vehicle flying with some coverage", |p| {
        let c = coverage(&p.text("coverage"))?;
        (p.text("phase").starts_with("fly") && c > 0.0).then(|| (c, p.eval(TRACK_PIXELS)))
    });
    let px0 = px0.as_u64().unwrap();
    let (c1, px1) = page.until(1200, "the coverage rising", |p| {
        let c = coverage(&p.text("coverage"))?;
        (c > c0 + 0.05).then(|| (c, p.eval(TRACK_PIXELS).as_u64().unwrap()))
    });
    assert!(c1 > c0, "the coverage figure rose: {c0} → {c1}");
    assert!(
        px1 > px0 + 50,
        "the track drawn on the map grew: {px0} → {px1} pixels"
    );
    if let Ok(path) = std::env::var("SUBSWEEP_PAGE_SCREENSHOT") {
        std::fs::write(&path, page.screenshot()).unwrap();
        eprintln!("screenshot of the page: {path}");
    }

    // PAUSE clicked (and confirmed) without the token: refused, still flying.
    page.eval(
        r#"document.getElementById("token").value = ""; document.getElementById("pause").click()"#,
    );
    let answer = page.until(200, "the refusal", |p| {
        let a = p.text("answer");
        (!a.is_empty()).then_some(a)
    });
    assert!(answer.contains("UNAUTHORIZED"), "{answer}");
    let t_refused = page.text("time");
    page.until(1200, "the mission flying on", |p| {
        (p.text("phase").starts_with("fly") && p.text("time") != t_refused).then_some(())
    });

    // PAUSE with the token: the page says paused, and the vehicle stops.
    page.eval(&format!(
        r#"document.getElementById("answer").textContent = ""; document.getElementById("token").value = "{token}"; document.getElementById("pause").click()"#
    ));
    let answer = page.until(200, "the pause's answer", |p| {
        let a = p.text("answer");
        (!a.is_empty()).then_some(a)
    });
    assert!(answer.contains("MAV_RESULT_ACCEPTED"), "{answer}");
    page.until(400, "the phase paused", |p| {
        p.text("phase").starts_with("paused").then_some(())
    });
    // Settled (the vehicle brakes to a stop), then still over 8 more updates (2 s at 4 Hz).
    let s0 = seq(&mut page);
    page.until(1200, "updates while paused", |p| {
        (seq(p) > s0 + 8).then_some(())
    });
    let (a, ta) = (pose(&page.text("pose")).unwrap(), page.text("time"));
    let s1 = seq(&mut page);
    page.until(1200, "more updates while paused", |p| {
        (seq(p) > s1 + 8).then_some(())
    });
    let (b, tb) = (pose(&page.text("pose")).unwrap(), page.text("time"));
    assert!(page.text("phase").starts_with("paused"));
    let moved = (a[0] - b[0]).hypot(a[1] - b[1]);
    assert!(
        moved <= 0.15,
        "the vehicle stopped: it moved {moved:.2} m over 8 updates while paused"
    );
    assert_eq!(ta, tb, "no control step while paused (vehicle time)");

    // RESUME, then ABORT, each with the token: the page shows the honest verdict.
    page.eval(r#"document.getElementById("answer").textContent = ""; document.getElementById("resume").click()"#);
    let answer = page.until(200, "the resume's answer", |p| {
        let a = p.text("answer");
        (!a.is_empty()).then_some(a)
    });
    assert!(answer.contains("MAV_RESULT_ACCEPTED"), "{answer}");
    page.until(400, "flying again", |p| {
        p.text("phase").starts_with("fly").then_some(())
    });
    page.eval(r#"document.getElementById("answer").textContent = ""; document.getElementById("abort").click()"#);
    let verdict = page.until(1200, "the verdict", |p| {
        let v = p.text("verdict");
        (!v.is_empty()).then_some(v)
    });
    assert!(verdict.starts_with("ABORTED"), "{verdict}");
    let bad: Value = page.eval(r#"document.getElementById("verdict").className"#);
    assert!(bad.as_str().unwrap().contains("bad"), "shown as a failure");

    let mut rest = String::new();
    m.stdout.read_to_string(&mut rest).unwrap();
    let status = m.comp.0.wait().unwrap();
    assert_eq!(status.code(), Some(2), "aborted: exit 2\n{rest}");
    assert!(
        rest.trim_end().lines().last().unwrap().contains("ABORTED"),
        "{rest}"
    );
    let report: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["ending"]["kind"], "aborted", "{}", report["ending"]);
    assert_eq!(report["pauses"].as_array().unwrap().len(), 1);
}

/// docs/page.png, of a page already serving (a mission flying, or a finished run):
/// `SUBSWEEP_PAGE_URL=http://127.0.0.1:8720/ SUBSWEEP_PAGE_SCREENSHOT=docs/page.png cargo
/// test -p subsweep-tests --test browser_page -- --ignored screenshot`.
#[test]
#[ignore = "a documented command: needs a page serving at $SUBSWEEP_PAGE_URL"]
fn screenshot_of_a_serving_page() {
    let url = std::env::var("SUBSWEEP_PAGE_URL").expect("SUBSWEEP_PAGE_URL");
    let file = std::env::var("SUBSWEEP_PAGE_SCREENSHOT").expect("SUBSWEEP_PAGE_SCREENSHOT");
    let exe = chromium().expect("no Chromium");
    let mut browser = Browser::launch(&exe, 1280, 760);
    let mut page = browser.open(&url);
    page.until(1200, "the coverage", |p| {
        coverage(&p.text("coverage")).map(|_| ())
    });
    // A few updates more, so that the track is drawn as it is now.
    let s0 = seq(&mut page);
    page.until(1200, "a few updates", |p| {
        (seq(p) > s0 + 2 || p.text("phase") == "done").then_some(())
    });
    std::fs::write(&file, page.screenshot()).unwrap();
    eprintln!("{file}");
}
