//! `companion campaign`: the table is a function of the seed (not of the threads), and a
//! vehicle that cannot hold its funnel is counted as what it is. Small inputs: a 10 m × 6 m box
//! at a 1 m footprint, 2–3 vehicles, in-process and in lockstep.

mod common;

use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::Command;

/// A box workspace and a mission flying it at 2 m.
fn box_mission(dir: &Path) -> PathBuf {
    std::fs::write(
        dir.join("box.toml"),
        "name = \"box\"\nfootprint_m = 1.0\n\
         boundary = [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]]\nobstacles = []\n",
    )
    .unwrap();
    let m = dir.join("box-mission.toml");
    std::fs::write(
        &m,
        "workspace = \"box.toml\"\n[planner]\nstart = [0.0, 0.0]\n[vehicle]\ndepth_m = 2.0\n",
    )
    .unwrap();
    m
}

fn campaign(args: &[&str], out: &Path) -> (i32, Value, String) {
    let o = Command::new(common::bin("companion"))
        .arg("campaign")
        .args(args)
        .arg("--out")
        .arg(out)
        .env("RUST_LOG", "warn")
        .output()
        .expect("companion campaign");
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    let json = std::fs::read_to_string(out.join("campaign.json")).unwrap_or_else(|e| {
        panic!(
            "no campaign.json ({e}); stdout {stdout}; stderr {}",
            String::from_utf8_lossy(&o.stderr)
        )
    });
    let svg = std::fs::read_to_string(out.join("campaign.svg")).expect("campaign.svg");
    assert!(
        svg.starts_with("<svg") && svg.contains("coverage_true"),
        "{svg}"
    );
    (
        o.status.code().unwrap_or(-1),
        serde_json::from_str(&json).unwrap(),
        stdout,
    )
}

#[test]
fn the_same_seed_gives_the_same_table_on_one_thread_and_on_two() {
    let dir = tempfile::tempdir().unwrap();
    let m = box_mission(dir.path());
    let m = m.to_str().unwrap();
    let args = |jobs: &'static str| {
        [
            m,
            "--vehicles",
            "3",
            "--seed",
            "11",
            "--jobs",
            jobs,
            "--navigation",
            "dvl-a50",
        ]
    };
    let (code1, one, _) = campaign(&args("1"), &dir.path().join("j1"));
    let (code2, two, _) = campaign(&args("2"), &dir.path().join("j2"));
    assert_eq!(one["jobs"], 1);
    assert_eq!(two["jobs"], 2);
    assert_eq!(one["rows"], two["rows"]);
    assert_eq!(one["summary"], two["summary"]);
    assert_eq!(code1, code2);
    let rows = one["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    // Three different vehicles, each flown to an ending with its figures.
    let seeds: std::collections::BTreeSet<_> = rows
        .iter()
        .map(|r| r["perturbation"]["seed"].as_u64().unwrap())
        .collect();
    assert_eq!(seeds.len(), 3);
    for r in rows {
        assert!(r["verdict"].is_string());
        assert!(r["mission_time_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["coverage_true"].as_f64().is_some(), "{r}");
        assert!(r["perturbation"]["navigation"]["dvl_scale_factor_error"].is_number());
    }
    // A different seed, different vehicles.
    let (_, other, _) = campaign(
        &[
            m,
            "--vehicles",
            "1",
            "--seed",
            "12",
            "--jobs",
            "1",
            "--navigation",
            "dvl-a50",
        ],
        &dir.path().join("s12"),
    );
    assert_ne!(
        other["rows"][0]["perturbation"],
        one["rows"][0]["perturbation"]
    );
}

/// Two diagonally opposite horizontal thrusters dead (gain 0; 1 front right and 4 rear left push
/// along the same diagonal): no force is left along that diagonal, while the companion still
/// inverts the table. Each vehicle gets an honest verdict (not "completed, funnel held"), the
/// summary counts them as failed, and the campaign's exit status says the goal was missed.
/// (One thruster at gain 0.1 is not enough to break the box: the law absorbs it, measured.)
#[test]
fn a_broken_thruster_is_an_honest_failure_in_the_table_and_the_summary() {
    let dir = tempfile::tempdir().unwrap();
    let m = box_mission(dir.path());
    let file = std::fs::read_to_string(common::params("vehicle/bluerov2.toml")).unwrap();
    let broken = file
        .replacen(
            "[[thrusters]] # 1 front right\nposition_m = [0.156, 0.111, 0.0]\n",
            "[[thrusters]] # 1 front right\nposition_m = [0.156, 0.111, 0.0]\ngain = 0.0\n",
            1,
        )
        .replacen(
            "[[thrusters]] # 4 rear left\nposition_m = [-0.156, -0.111, 0.0]\n",
            "[[thrusters]] # 4 rear left\nposition_m = [-0.156, -0.111, 0.0]\ngain = 0.0\n",
            1,
        );
    assert_eq!(
        broken.matches("gain = 0.0").count(),
        2,
        "the thrusters' entries moved"
    );
    let v = dir.path().join("broken.toml");
    std::fs::write(&v, broken).unwrap();
    let (code, table, stdout) = campaign(
        &[
            m.to_str().unwrap(),
            "--vehicles",
            "2",
            "--seed",
            "3",
            "--jobs",
            "2",
            "--vehicle-params",
            v.to_str().unwrap(),
        ],
        &dir.path().join("out"),
    );
    assert_eq!(code, 4, "{stdout}");
    assert!(stdout.contains("GOAL NOT MET"), "{stdout}");
    let rows = table["rows"].as_array().unwrap();
    for r in rows {
        assert_eq!(r["success"], false, "{r}");
        assert_ne!(r["exit_status"], 0, "{r}");
        assert_ne!(r["verdict"], "completed, funnel held", "{r}");
        assert!(r["verdict"].as_str().unwrap().len() > 10, "{r}");
    }
    let s = &table["summary"];
    assert_eq!(s["vehicles"], 2);
    assert_eq!(s["succeeded"], 0);
    assert_eq!(s["goal_met"], false);
    let counted: u64 = s["exit_statuses"]
        .as_array()
        .unwrap()
        .iter()
        .skip(1)
        .map(|c| c.as_u64().unwrap())
        .sum();
    assert_eq!(counted, 2, "{s}");
}

#[test]
fn bad_input_is_named() {
    let dir = tempfile::tempdir().unwrap();
    let m = box_mission(dir.path());
    let c = dir.path().join("c.toml");
    std::fs::write(&c, "[campaign]\nthruster_gain = [1.2, 0.8]\n").unwrap();
    let o = Command::new(common::bin("companion"))
        .args([
            "campaign",
            m.to_str().unwrap(),
            "--vehicles",
            "1",
            "--seed",
            "1",
        ])
        .arg("--campaign")
        .arg(&c)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(
        err.contains("c.toml") && err.contains("campaign.thruster_gain"),
        "{err}"
    );
    let o = Command::new(common::bin("companion"))
        .args([
            "campaign",
            m.to_str().unwrap(),
            "--vehicles",
            "1",
            "--seed",
            "1",
        ])
        .args(["--navigation", "gps"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_ne!(o.status.code(), Some(0));
    assert!(err.contains("gps") && err.contains("dvl-a50"), "{err}");
}
