//! The `planner` command line as a user meets it: exit codes, error messages that name
//! file, ring and vertex, and the outputs of `planner decompose`.

mod common;

use common::{bin, params};
use std::path::Path;
use std::process::{Command, Output};

fn planner(args: &[&str]) -> Output {
    Command::new(bin("planner"))
        .arg("--quiet")
        .args(args)
        .output()
        .expect("run planner")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.display().to_string()
}

/// Runs `planner decompose FILE` and expects a failure whose message holds `parts`.
fn fails_with(file: &str, extra: &[&str], parts: &[&str]) {
    let mut args = vec!["decompose", file];
    args.extend_from_slice(extra);
    let o = planner(&args);
    assert!(!o.status.success(), "expected failure for {file}");
    let e = stderr(&o);
    for p in parts {
        assert!(e.contains(p), "stderr {e:?} lacks {p:?}");
    }
}

#[test]
fn decompose_rejects_bad_workspaces_naming_file_ring_and_vertex() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let bow = write(
        d,
        "bow.toml",
        "name = \"bow\"\nboundary = [[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]]\n",
    );
    fails_with(
        &bow,
        &[],
        &[
            &bow,
            "boundary is self-intersecting",
            "edge 0→1",
            "edge 2→3",
        ],
    );

    let nan = write(
        d,
        "nan.toml",
        "name = \"nan\"\nboundary = [[0.0, 0.0], [10.0, 0.0], [10.0, nan], [0.0, 10.0]]\n",
    );
    fails_with(&nan, &[], &[&nan, "boundary vertex 2", "not finite"]);

    let sq = "boundary = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]\n";
    let crossing = write(
        d,
        "cross.toml",
        &format!(
            "name = \"c\"\n{sq}obstacles = [[[18.0, 5.0], [22.0, 5.0], [22.0, 9.0], [18.0, 9.0]]]\n"
        ),
    );
    fails_with(
        &crossing,
        &[],
        &[
            &crossing,
            "obstacle 0 crosses the boundary",
            "boundary edge 1→2",
            "--clip-obstacles",
        ],
    );
    // With --clip-obstacles the same file is accepted and the clip is reported.
    let o = planner(&[
        "decompose",
        &crossing,
        "--clip-obstacles",
        "--decomposition",
        "none",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let notes = v["notes"].as_array().unwrap();
    assert!(notes.iter().any(|n| n["kind"] == "obstacle_clipped"
        && n["message"].as_str().unwrap().contains("obstacle 0")));

    let overlap = write(
        d,
        "overlap.toml",
        &format!(
            "name = \"o\"\n{sq}obstacles = [[[2.0, 2.0], [6.0, 2.0], [6.0, 6.0], [2.0, 6.0]], [[4.0, 4.0], [8.0, 4.0], [8.0, 8.0], [4.0, 8.0]]]\n"
        ),
    );
    fails_with(&overlap, &[], &[&overlap, "obstacle 0 overlaps obstacle 1"]);

    let typo = write(
        d,
        "typo.toml",
        &format!("name = \"t\"\n{sq}obstacle = []\n"),
    );
    fails_with(&typo, &[], &[&typo, "unknown field `obstacle`"]);

    let thin = write(
        d,
        "thin.toml",
        "name = \"thin\"\nboundary = [[0.0, 0.0], [0.8, 0.0], [0.8, 10.0], [0.0, 10.0]]\n",
    );
    fails_with(&thin, &[], &[&thin, "nothing left to cover"]);
    // A smaller footprint makes the same strip coverable.
    let o = planner(&[
        "decompose",
        &thin,
        "--footprint",
        "0.4",
        "--decomposition",
        "none",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));

    fails_with(
        "/nonexistent/ws.toml",
        &[],
        &["/nonexistent/ws.toml", "cannot read"],
    );
    let gj = params("workspaces/harbour.geojson").display().to_string();
    fails_with(&gj, &["--origin", "95,10"], &["[-90, 90]"]);
}

#[test]
fn decompose_json_has_sweeps_cells_and_the_total() {
    let ws = params("workspaces/fig5.toml").display().to_string();
    let o = planner(&["decompose", &ws, "--decomposition", "none", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    let sweeps = v["sweeps"].as_array().unwrap();
    assert_eq!(v["num_sweeps"].as_u64().unwrap() as usize, sweeps.len());
    assert!((40..=55).contains(&sweeps.len()), "{} sweeps", sweeps.len());
    for s in sweeps {
        let s = s.as_array().unwrap();
        assert_eq!(s.len(), 2);
        assert!(s.iter().all(|p| p.as_array().unwrap().len() == 2));
    }
    let cells = v["cells"].as_array().unwrap();
    assert_eq!(cells.len(), 1);
    assert_eq!(cells[0]["num_sweeps"], v["num_sweeps"]);
    assert!(v.get("origin").is_none());
}

#[test]
fn decompose_geojson_reports_its_origin_and_draws_an_svg() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("h.svg");
    let gj = params("workspaces/harbour.geojson").display().to_string();
    let o = planner(&[
        "decompose",
        &gj,
        "--decomposition",
        "none",
        "--json",
        "--svg",
        svg.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["origin"]["lat_deg"].as_f64(), Some(37.9351));
    assert_eq!(v["origin"]["lon_deg"].as_f64(), Some(23.6412));
    let pic = std::fs::read_to_string(&svg).unwrap();
    assert!(pic.starts_with("<svg") && pic.trim_end().ends_with("</svg>"));
    assert_eq!(pic.matches(r#"class="obstacle""#).count(), 2);
    // Text output names the origin too; a given origin is used as given.
    let o = planner(&[
        "decompose",
        &gj,
        "--decomposition",
        "none",
        "--origin",
        "37.936,23.642",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("origin: lat 37.9360000, lon 23.6420000"),
        "{out}"
    );
    assert!(out.contains("total sweeps |R| = "), "{out}");
}

fn json(o: &Output) -> serde_json::Value {
    assert!(o.status.success(), "planner failed: {}", stderr(o));
    serde_json::from_slice(&o.stdout).expect("stdout is JSON")
}

#[test]
fn plan_writes_a_complete_plan_and_its_picture() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("plan.json");
    let svg = dir.path().join("plan.svg");
    let ws = params("workspaces/fig8-left.toml");
    let o = planner(&[
        "plan",
        ws.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--svg",
        svg.to_str().unwrap(),
        "--json",
        "--time-limit",
        "2",
    ]);
    let printed = json(&o);
    let p: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(printed, p, "--json prints what --out writes");
    let sweeps = p["num_sweeps"].as_u64().unwrap();
    assert!(sweeps > 0 && p["sweeps"].as_array().unwrap().len() as u64 == sweeps);
    assert!(p["num_turns"].as_u64().unwrap() >= sweeps - 1);
    let path = p["path"].as_array().unwrap();
    let legs = p["legs"].as_array().unwrap();
    assert_eq!(
        legs.iter().filter(|l| l["kind"] == "sweep").count() as u64,
        sweeps,
        "every sweep flown once"
    );
    for l in legs {
        assert!(l["end"].as_u64().unwrap() < path.len() as u64);
    }
    assert!(
        p["planned_coverage"].as_f64().unwrap() >= 0.97,
        "{}",
        p["planned_coverage"]
    );
    assert_eq!(p["transitions_leaving_free_water"], 0);
    // fig8-left's shallow edges get edge passes, listed and drawn apart from the sweeps R.
    let passes = p["edge_passes"].as_array().unwrap();
    assert_eq!(passes.len() as u64, p["num_edge_passes"].as_u64().unwrap());
    assert!(!passes.is_empty() && passes.len() as u64 * 4 < sweeps);
    for stage in ["decomposition", "edge_passes", "gtsp", "total"] {
        assert!(p["timings_ms"][stage].as_f64().is_some(), "timing {stage}");
    }
    let pic = std::fs::read_to_string(&svg).unwrap();
    assert!(pic.starts_with("<svg") && pic.trim_end().ends_with("</svg>"));
    assert!(
        pic.contains(">O</text>") && pic.contains(">X</text>"),
        "entry and exit markers"
    );
    assert!(pic.contains("edge passes"), "edge passes in the legend");
}

/// The large seeds (the 400 m bay with islands, the GeoJSON harbour): hundreds of sweeps,
/// every leg in free water, planned coverage at least 0.97.
#[test]
fn large_seed_plans_stay_in_free_water_and_cover() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["bay.toml", "harbour.geojson"] {
        let ws = params(&format!("workspaces/{name}"));
        let out = dir.path().join(format!("{name}.json"));
        let o = planner(&[
            "plan",
            ws.to_str().unwrap(),
            "--transitions",
            "visibility",
            "--time-limit",
            "3",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        let p: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
        assert!(p["num_sweeps"].as_u64().unwrap() > 300, "{name}");
        assert_eq!(p["transitions_leaving_free_water"], 0, "{name}");
        assert_eq!(p["transitions_leaving_water"], 0, "{name}");
        let cov = p["planned_coverage"].as_f64().unwrap();
        assert!(cov >= 0.97, "{name}: planned coverage {cov}");
    }
}

#[test]
fn compare_gives_the_four_strategy_rows() {
    let ws = params("workspaces/fig8-left.toml");
    let o = planner(&[
        "compare",
        ws.to_str().unwrap(),
        "--json",
        "--time-limit",
        "1",
    ]);
    let c = json(&o);
    let rows: Vec<(String, String)> = c["rows"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| {
            (
                r["decomposition"].as_str().unwrap().to_string(),
                r["transitions"].as_str().unwrap().to_string(),
            )
        })
        .collect();
    let want = [
        ("greedy-convex", "grid-astar"),
        ("min-turn", "dubins"),
        ("min-turn", "grid-astar"),
        ("min-turn", "visibility"),
    ];
    assert_eq!(
        rows,
        want.map(|(d, t)| (d.to_string(), t.to_string())).to_vec()
    );
}

#[test]
fn plan_of_a_bad_workspace_fails_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let bad = write(
        dir.path(),
        "broken.toml",
        "name = \"broken\"\nboundary = [[0.0, 0.0]]\n",
    );
    let out = dir.path().join("plan.json");
    let o = planner(&["plan", &bad, "--out", out.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains(&bad), "{}", stderr(&o));
    assert!(!out.exists(), "no plan written");
}

fn read_json(p: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

/// Fleets and sorties from the command line (issue 19): `--vehicles 2 --dock …` writes
/// the fleet plan, each vehicle's own plan and its waypoint files; `--endurance` writes
/// the sorties and one waypoint file per sortie; bad values fail naming what is wrong.
#[test]
fn plan_flags_for_fleets_and_sorties() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ws = params("workspaces/fig5.toml");
    let ws = ws.to_str().unwrap();
    let f = |name: &str| d.join(name).display().to_string();
    let o = planner(&[
        "plan",
        ws,
        "--vehicles",
        "2",
        "--dock",
        "0.5,40",
        "--out",
        &f("plan.json"),
        "--svg",
        &f("plan.svg"),
        "--qgc",
        &f("plan.plan"),
        "--geojson",
        &f("plan.geojson"),
        "--origin",
        "37.9,23.6",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let fleet = read_json(&d.join("plan.json"));
    assert_eq!(fleet["num_vehicles"], 2);
    let vehicles = fleet["vehicles"].as_array().unwrap();
    assert_eq!(vehicles.len(), 2);
    let makespan = fleet["makespan_s"].as_f64().unwrap();
    let single = fleet["single_vehicle_time_s"].as_f64().unwrap();
    assert!(
        makespan < 0.7 * single,
        "makespan {makespan} vs one vehicle {single}"
    );
    assert!(
        fleet["coverage"].as_f64().unwrap() >= 0.98,
        "{}",
        fleet["coverage"]
    );
    assert_eq!(fleet["separation_m"], 5.0);
    assert!(fleet["closest_approach_m"].as_f64().is_some());
    for v in vehicles {
        let id = v["id"].as_u64().unwrap();
        // Each vehicle's plan on its own, in the single-vehicle format, from the dock.
        let own = read_json(&d.join(format!("plan.v{id}.json")));
        assert_eq!(own["path"], v["plan"]["path"]);
        assert_eq!(own["start"], serde_json::json!([0.5, 40.0]));
        assert!(own["num_sweeps"].as_u64().unwrap() > 10);
        let qgc = read_json(&d.join(format!("plan.v{id}.plan")));
        let items = qgc["mission"]["items"].as_array().unwrap();
        assert!(items.len() > 10, "vehicle {id}: {} waypoints", items.len());
        let gj = read_json(&d.join(format!("plan.v{id}.geojson")));
        assert!(
            gj["features"]
                .as_array()
                .unwrap()
                .iter()
                .any(|x| x["properties"]["role"] == "path")
        );
    }
    let pic = std::fs::read_to_string(d.join("plan.svg")).unwrap();
    assert!(
        pic.contains("vehicle 1") && pic.contains("region 2"),
        "legend"
    );

    // Sorties: fig5 takes about 7,500 s in one go; half an hour each (27 min with the
    // reserve) is several sorties.
    let o = planner(&[
        "plan",
        ws,
        "--endurance",
        "1800",
        "--out",
        &f("s.json"),
        "--qgc",
        &f("s.plan"),
        "--origin",
        "37.9,23.6",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("sorties "), "{out}");
    let p = read_json(&d.join("s.json"));
    let s = &p["sorties"];
    let n = s["num_sorties"].as_u64().unwrap();
    assert!(n >= 4, "{n} sorties");
    for x in s["sorties"].as_array().unwrap() {
        assert!(x["time_s"].as_f64().unwrap() <= s["budget_s"].as_f64().unwrap());
        let k = x["index"].as_u64().unwrap();
        let qgc = read_json(&d.join(format!("s.s{k}.plan")));
        assert!(!qgc["mission"]["items"].as_array().unwrap().is_empty());
    }
    assert!(!d.join(format!("s.s{}.plan", n + 1)).exists());
    assert!(d.join("s.plan").exists(), "the whole tour too");

    // No sortie can hold a sweep of fig5 in 200 s; three docks for two vehicles.
    let o = planner(&["plan", ws, "--endurance", "200", "--out", &f("bad.json")]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("cannot be flown within one sortie"),
        "{}",
        stderr(&o)
    );
    let o = planner(&[
        "plan",
        ws,
        "--vehicles",
        "2",
        "--dock",
        "1,1",
        "--dock",
        "2,2",
        "--dock",
        "3,3",
        "--out",
        &f("bad.json"),
    ]);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("docks: 3 given for 2 vehicles"),
        "{}",
        stderr(&o)
    );
}
