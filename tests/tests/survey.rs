//! Surveys flown in parts (issue 19): a survey flown sortie by sortie with
//! `companion mission … --sortie next` (survey.json adds them up), and a fleet of three
//! vehicles flown by one companion against three `vehicle-emu` processes over UDP, in
//! lockstep. A 12 m × 20 m box keeps both to seconds.

mod common;

use common::{ChildGuard, bin, free_udp_port};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

/// A 12 m × 20 m box at a 1 m footprint (about 900 s for one vehicle), and a mission file
/// with its dock on a corner.
fn box_mission(dir: &Path) -> PathBuf {
    std::fs::write(
        dir.join("box.toml"),
        "name = \"box\"\nfootprint_m = 1.0\n\
         boundary = [[0.0, 0.0], [0.0, 20.0], [12.0, 20.0], [12.0, 0.0]]\nobstacles = []\n",
    )
    .unwrap();
    let m = dir.join("mission.toml");
    std::fs::write(
        &m,
        "workspace = \"box.toml\"\n[planner]\nstart = [11.5, 0.5]\n[vehicle]\ndepth_m = 2.0\n",
    )
    .unwrap();
    m
}

fn json(p: &Path) -> Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("no number '{key}' in {v}"))
}

fn tail(o: &Output) -> String {
    let e = String::from_utf8_lossy(&o.stderr);
    format!(
        "{}\n{}",
        &e[e.len().saturating_sub(2000)..],
        String::from_utf8_lossy(&o.stdout)
    )
}

fn last_line(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout)
        .lines()
        .last()
        .unwrap_or_default()
        .to_string()
}

/// Two sorties of a 600 s endurance, each flown alone from the dock with `--sortie next`
/// (the embedded emulator in-process, lockstep): survey.json adds them up to the whole
/// box, each sortie stayed within the endurance, and a third `next` has nothing to fly.
#[test]
fn a_survey_flown_sortie_by_sortie_resumes_and_adds_up_to_the_whole_area() {
    let dir = tempfile::tempdir().unwrap();
    let mission = box_mission(dir.path());
    let out = dir.path().join("survey");
    let next = || {
        Command::new(bin("companion"))
            .arg("mission")
            .arg(&mission)
            .args(["--endurance", "600", "--sortie", "next", "--quiet", "--out"])
            .arg(&out)
            .output()
            .unwrap()
    };
    let first = next();
    assert!(first.status.success(), "{}", tail(&first));
    assert!(
        last_line(&first).contains("sortie 1 of 2") && last_line(&first).contains("next sortie 2"),
        "{}",
        last_line(&first)
    );
    let s = json(&out.join("survey.json"));
    assert_eq!(s["done"], serde_json::json!([1]));
    let half = f(&s, "coverage");
    assert!(half > 0.3 && half < 0.8, "one sortie of two: {half}");

    let second = next();
    assert!(second.status.success(), "{}", tail(&second));
    assert!(
        last_line(&second).contains("survey complete"),
        "{}",
        last_line(&second)
    );
    let s = json(&out.join("survey.json"));
    assert_eq!(s["done"], serde_json::json!([1, 2]));
    assert_eq!(s["complete"], Value::Bool(true));
    assert!(f(&s, "coverage") >= 0.98, "{s}");
    assert!(f(&s, "coverage_true") >= 0.98, "{s}");
    for a in s["flown"].as_array().unwrap() {
        assert_eq!(a["completed"], Value::Bool(true), "{a}");
        assert_eq!(f(a, "funnel_violations"), 0.0, "{a}");
        // Flown within the endurance; the planner's budget is 90 % of it.
        assert!(f(a, "mission_time_s") <= 600.0, "{a}");
        let run = out.join(a["out"].as_str().unwrap());
        assert!(run.join("report.json").exists() && run.join("track.json").exists());
        // Each sortie alone covers part of the box: the survey's union is more.
        assert!(f(a, "coverage") < f(&s, "coverage"), "{a}");
    }

    let third = next();
    assert_eq!(third.status.code(), Some(1), "{}", tail(&third));
    assert!(
        String::from_utf8_lossy(&third.stderr).contains("all 2 sorties"),
        "{}",
        tail(&third)
    );
}

/// One companion drives three vehicles, each a `vehicle-emu --lockstep` process of its own
/// (SYSID_THISMAV 1, 2, 3, put in the water at the dock) over UDP: every vehicle completes
/// inside its funnels, the union covers the box, and the vehicles stay the separation
/// apart while flying at the same time.
#[test]
fn three_vehicles_flown_over_udp_in_lockstep_cover_the_area_and_keep_apart() {
    let dir = tempfile::tempdir().unwrap();
    let mission = box_mission(dir.path());
    let out = dir.path().join("fleet");
    let ports: Vec<u16> = (0..3).map(|_| free_udp_port()).collect();
    let _emus: Vec<ChildGuard> = ports
        .iter()
        .enumerate()
        .map(|(i, port)| {
            ChildGuard(
                Command::new(bin("vehicle-emu"))
                    .args(["--out", &format!("udpout:127.0.0.1:{port}")])
                    .args(["--lockstep", "--sysid", &(i + 1).to_string()])
                    .args(["--home", "11.5,0.5"])
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .spawn()
                    .expect("start vehicle-emu"),
            )
        })
        .collect();
    let connect: Vec<String> = ports
        .iter()
        .map(|p| format!("udpin:127.0.0.1:{p}"))
        .collect();
    let o = Command::new(bin("companion"))
        .arg("mission")
        .arg(&mission)
        .args(["--vehicles", "3", "--connect", &connect.join(",")])
        .args(["--quiet", "--max-time", "300", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", tail(&o));
    let line = last_line(&o);
    assert!(
        line.contains("fleet of 3") && line.contains("separation held"),
        "{line}"
    );
    let r = json(&out.join("report.json"));
    let vehicles = r["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), 3);
    for (i, v) in vehicles.iter().enumerate() {
        assert_eq!(f(v, "sysid"), (i + 1) as f64, "{v}");
        assert_eq!(v["completed"], Value::Bool(true), "{v}");
        assert_eq!(f(v, "funnel_violations"), 0.0, "{v}");
        // Each flew its own region: the vehicle's own report says so.
        let own = json(&out.join(v["out"].as_str().unwrap()).join("report.json"));
        assert_eq!(own["completed"], Value::Bool(true));
        assert!(f(&own, "coverage") >= 0.95, "{own}");
    }
    assert!(f(&r, "coverage") >= 0.98, "{r}");
    assert!(f(&r, "coverage_true") >= 0.98, "{r}");
    assert_eq!(r["closest_approach_on"], "truth");
    assert!(f(&r, "closest_approach_m") >= f(&r, "separation_m"), "{r}");
    assert_eq!(r["separation_held"], Value::Bool(true));
    // The flown makespan is the planned one within a few per cent (the time model).
    let (flown, planned) = (f(&r, "makespan_s"), f(&r, "planned_makespan_s"));
    assert!(
        (flown - planned).abs() <= 0.05 * planned,
        "{flown} vs {planned}"
    );
    let svg = std::fs::read_to_string(out.join("report.svg")).unwrap();
    for k in 1..=3 {
        assert!(
            svg.contains(&format!("vehicle {k} (sysid {k})")),
            "no vehicle {k}"
        );
    }
}
