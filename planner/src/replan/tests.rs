//! Replan tests: hand-made situations with one answer each, and the offline flights of
//! issue 18's acceptance worlds (seeded, on the paper's seed workspaces).

#![cfg(test)]

use super::offline::{self, TrialOptions, WorldOptions};
use super::*;
use crate::decompose::checks::{SEEDS, check_sweeps_in_free_water, seed_workspace};
use crate::types::LegKind;
use geo::{Coord, LineString};

fn pt(p: [f64; 2]) -> Point {
    Coord { x: p[0], y: p[1] }
}

fn path_of(p: &Plan) -> Vec<Point> {
    p.path.iter().map(|&q| pt(q)).collect()
}

/// The seed workspace's survey as the missions fly it (dock at the origin).
fn seed_survey(name: &str) -> (Survey, Plan) {
    let ws = seed_workspace(name);
    let opts = PlanOptions {
        start: Some([0.0, 0.0]),
        ..PlanOptions::default()
    };
    let plan = crate::pipeline::plan(&ws, &opts).unwrap();
    (Survey::new(&ws, &opts, &plan), plan)
}

/// The first `frac` of a plan's path (by length), as flown.
fn flown_part(plan: &Plan, frac: f64) -> Vec<Point> {
    let path = path_of(plan);
    let target = frac * plan.path_length_m;
    let mut out = vec![path[0]];
    let mut s = 0.0;
    for w in path.windows(2) {
        let l = (w[1].x - w[0].x).hypot(w[1].y - w[0].y);
        if s + l >= target {
            let t = ((target - s) / l).clamp(0.0, 1.0);
            out.push(w[0] + (w[1] - w[0]) * t);
            return out;
        }
        s += l;
        out.push(w[1]);
    }
    out
}

fn square(cx: f64, cy: f64, half: f64, clearance_m: f64) -> DiscoveredObstacle {
    DiscoveredObstacle {
        ring: vec![
            [cx - half, cy - half],
            [cx + half, cy - half],
            [cx + half, cy + half],
            [cx - half, cy + half],
        ],
        clearance_m,
    }
}

/// Every leg of the plan lies in the free space of the water it was planned in (the
/// escape leg of a start inside a clearance excepted), its sweeps too, and the sweeps
/// appear once each.
fn check_plan_in_free_water(r: &Replan) {
    let p = &r.plan;
    let ws = Survey::from_plan(p, &PlanOptions::default())
        .map(|s| s.workspace)
        .unwrap_or_else(|e| panic!("replanned workspace does not load back: {e}"));
    let fs = FreeSpace::new(&ws);
    let escape = p.notes.iter().any(|n| n.contains("first leaves it"));
    for (i, leg) in p.legs.iter().enumerate() {
        let from = if i == 0 && escape {
            leg.start + 1
        } else {
            leg.start
        };
        let seg: Vec<Point> = p.path[from..=leg.end].iter().map(|&q| pt(q)).collect();
        assert!(
            fs.contains_path(&seg),
            "{}: {:?} leg {i} leaves the known free water",
            ws.name,
            leg.kind
        );
    }
    let sweeps: Vec<Sweep> = p
        .sweeps
        .iter()
        .map(|s| Sweep {
            a: pt(s[0]),
            b: pt(s[1]),
            cell: 0,
        })
        .collect();
    check_sweeps_in_free_water(&ws, &sweeps);
    let mut seen = vec![0; p.num_sweeps];
    for l in p.legs.iter().filter(|l| l.kind == LegKind::Sweep) {
        seen[l.sweep.unwrap()] += 1;
    }
    assert!(seen.iter().all(|&n| n == 1), "{seen:?}");
    let total: f64 = p.legs.iter().map(|l| l.length_m).sum();
    assert!((total - p.path_length_m).abs() < 1e-6);
}

/// Distance from a path to an obstacle ring, metres.
fn distance_to(path: &[Point], o: &DiscoveredObstacle) -> f64 {
    let poly = Polygon::new(
        LineString::from(o.ring.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>()),
        vec![],
    );
    Euclidean.distance(&LineString::from(path.to_vec()), &poly)
}

#[test]
fn an_obstacle_dropped_on_the_path_is_gone_round_and_the_rest_still_covered() {
    for name in SEEDS {
        let (survey, plan) = seed_survey(name);
        let track = flown_part(&plan, 0.4);
        let here = *track.last().unwrap();
        // A 2 m block on the path 40 % further on.
        let ahead = *flown_part(&plan, 0.6).last().unwrap();
        let rock = square(ahead.x, ahead.y, 1.0, 0.5);
        let state = SurveyState {
            track: &track,
            position: here,
            heading_rad: None,
            obstacles: std::slice::from_ref(&rock),
            remaining_old_m: Some(0.6 * plan.path_length_m),
        };
        let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
        check_plan_in_free_water(&r);
        assert_eq!(r.plan.path[0], [here.x, here.y], "{name}");
        assert_eq!(pt(*r.plan.path.last().unwrap()), survey.dock, "{name}");
        // The vehicle's centre keeps clearance + footprint/2 from the rock.
        let d = distance_to(&path_of(&r.plan), &rock);
        assert!(d >= 0.5 + 0.5 - 2e-3, "{name}: path {d} m from the rock");
        let a = r.report.areas;
        assert!(
            (a.known_water_m2 - (a.covered_m2 + a.planned_m2 + a.left_m2 + a.unreachable_m2)).abs()
                < 1e-6 * a.water_m2,
            "{name}: {a:?}"
        );
        assert_eq!(a.cut_off_m2, 0.0, "{name}");
        assert!(a.unreachable_m2 < 0.01 * a.water_m2, "{name}: {a:?}");
        assert!(
            r.report.coverage_reachable_planned >= 0.97,
            "{name}: {}",
            r.report.coverage_reachable_planned
        );
        // About 60 % of the survey is left: the new plan is not much longer than the rest
        // of the old one.
        let ratio = r.plan.path_length_m / (0.6 * plan.path_length_m);
        assert!(ratio > 0.7 && ratio < 1.25, "{name}: {ratio}");
        if let Ok(dir) = std::env::var("REPLAN_SVG_DIR") {
            let old: Vec<Point> = path_of(&plan);
            std::fs::write(
                format!("{dir}/{name}-dropped.svg"),
                svg(&survey, &r, &state, Some(&old)),
            )
            .unwrap();
            let mut all = track.clone();
            all.extend(path_of(&r.plan));
            let missed = r
                .reachable_water
                .difference(&remainder::swath(&all, 0.5, 0.0));
            let pic = crate::svg::SvgCanvas::new(&survey.workspace.polygon)
                .covered(&remainder::swath(&all, 0.5, 0.0).0, 0.3)
                .areas(&missed.0, "#ff0000", 0.9, "missed")
                .polyline(&all, crate::svg::Style::trajectory())
                .render();
            std::fs::write(format!("{dir}/{name}-missed.svg"), pic).unwrap();
            let sw: Vec<Sweep> = r
                .plan
                .sweeps
                .iter()
                .map(|s| Sweep {
                    a: pt(s[0]),
                    b: pt(s[1]),
                    cell: 0,
                })
                .collect();
            let pic = crate::svg::SvgCanvas::new(&survey.workspace.polygon)
                .covered(&r.covered.0, 0.3)
                .cells(&r.plan.cells)
                .sweeps(&sw)
                .render();
            std::fs::write(format!("{dir}/{name}-cells.svg"), pic).unwrap();
        }
        eprintln!(
            "{name}: rest {:.1} m → {:.1} m, {} sweeps, planned coverage {:.4}, {:.0} ms",
            0.6 * plan.path_length_m,
            r.plan.path_length_m,
            r.plan.num_sweeps,
            r.report.coverage_reachable_planned,
            r.report.planning_time_ms
        );
    }
}

/// A 30 × 20 m box (x north, y east) with a 3 m channel leading north to a 10 × 12 m
/// basin.
fn channel_and_basin() -> Workspace {
    // Written as (y, x) pairs, east first, as drawn on a map; swapped below.
    let ring = [
        (0.0, 0.0),
        (20.0, 0.0),
        (20.0, 30.0),
        (11.0, 30.0),
        (11.0, 36.0),
        (16.0, 36.0),
        (16.0, 46.0),
        (4.0, 46.0),
        (4.0, 36.0),
        (8.0, 36.0),
        (8.0, 30.0),
        (0.0, 30.0),
    ];
    let ring: Vec<[f64; 2]> = ring.iter().map(|&(y, x)| [x, y]).collect();
    crate::workspace::from_rings("channel", 1.0, &ring, &[], "test", &Default::default())
        .unwrap()
        .workspace
}

fn survey_of(ws: &Workspace, dock: [f64; 2]) -> (Survey, Plan) {
    let opts = PlanOptions {
        start: Some(dock),
        ..PlanOptions::default()
    };
    let plan = crate::pipeline::plan(ws, &opts).unwrap();
    (Survey::new(ws, &opts, &plan), plan)
}

#[test]
fn water_cut_off_by_an_obstacle_is_reported_not_missed() {
    let ws = channel_and_basin();
    let (survey, plan) = survey_of(&ws, [0.5, 0.5]);
    // A 2 m block in the 3 m channel: grown by 0.5 m it closes it.
    let block = square(33.0, 9.5, 1.0, 0.5);
    let here = pt(plan.path[0]);
    let state = SurveyState {
        track: &[here],
        position: here,
        heading_rad: None,
        obstacles: std::slice::from_ref(&block),
        remaining_old_m: None,
    };
    let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    check_plan_in_free_water(&r);
    // The basin (10 × 12 m) and the channel beyond the block are cut off, in one piece.
    let a = r.report.areas;
    assert_eq!(r.cut_off.len(), 1, "{:?}", r.report.cut_off);
    assert!(a.cut_off_m2 > 120.0 && a.cut_off_m2 < 132.0, "{a:?}");
    let basin = geo::Point::new(41.0, 10.0);
    assert!(r.cut_off[0].contains(&basin));
    assert!(!r.reachable_water.contains(&basin));
    // Nothing is planned beyond the block, and what is left is covered.
    assert!(
        r.plan.path.iter().all(|p| p[0] < 33.0),
        "the path enters the channel"
    );
    assert!(
        r.report.coverage_reachable_planned >= 0.97,
        "{:?}",
        r.report
    );
    assert!(
        (a.known_water_m2 - (a.covered_m2 + a.planned_m2 + a.left_m2 + a.unreachable_m2)).abs()
            < 1e-6 * a.water_m2
    );
    // The oracle knew it too: its plan stays south of the block as well.
    let o = oracle(&survey, std::slice::from_ref(&block)).unwrap();
    assert!(o.path.iter().all(|p| p[0] < 33.0));
    assert!(o.closed && o.path[0] == plan.start);
}

#[test]
fn a_dock_cut_off_ends_the_path_where_the_vehicle_can_still_reach_and_says_so() {
    let ws = channel_and_basin();
    // Docked in the basin; the vehicle is out in the box when the channel is closed.
    let (survey, _) = survey_of(&ws, [41.0, 10.0]);
    let here = Point { x: 10.0, y: 10.0 };
    let block = square(33.0, 9.5, 1.0, 0.5);
    let state = SurveyState {
        track: &[here],
        position: here,
        heading_rad: None,
        obstacles: std::slice::from_ref(&block),
        remaining_old_m: None,
    };
    let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    check_plan_in_free_water(&r);
    assert!(
        r.report
            .notes
            .iter()
            .any(|n| n.contains("dock (41.00, 10.00)") && n.contains("cut off")),
        "{:?}",
        r.report.notes
    );
    let end = pt(*r.plan.path.last().unwrap());
    assert!(end.x < 33.0 - 1.0, "{end:?}");
}

#[test]
fn slivers_thinner_than_half_a_footprint_get_no_sweeps() {
    // A 10 × 20 m rectangle flown along y on lines `spacing` apart (the last half a
    // footprint off the far side): the gaps between their swaths are spacing − 1 m wide.
    let ring = [[0.0, 0.0], [10.0, 0.0], [10.0, 20.0], [0.0, 20.0]];
    let ws = crate::workspace::from_rings("rect", 1.0, &ring, &[], "test", &Default::default())
        .unwrap()
        .workspace;
    let (survey, _) = survey_of(&ws, [0.5, 0.5]);
    let flown = |spacing: f64| {
        let mut xs: Vec<f64> = (0..)
            .map(|k| 0.5 + k as f64 * spacing)
            .take_while(|&x| x < 9.5 - 1e-9)
            .collect();
        xs.push(9.5);
        let mut t = Vec::new();
        for (k, &x) in xs.iter().enumerate() {
            let (a, b) = if k % 2 == 0 { (0.5, 19.5) } else { (19.5, 0.5) };
            t.push(Point { x, y: a });
            t.push(Point { x, y: b });
        }
        t
    };
    let run = |spacing: f64| {
        let track = flown(spacing);
        let here = *track.last().unwrap();
        let state = SurveyState {
            track: &track,
            position: here,
            heading_rad: None,
            obstacles: &[],
            remaining_old_m: None,
        };
        replan(&survey, &state, &ReplanOptions::default()).unwrap()
    };
    // Gaps of 0.3 m (and one of 0.2): slivers, left, no parallel sweep.
    let r = run(1.3);
    check_plan_in_free_water(&r);
    assert_eq!(
        r.report.num_sweeps - r.report.num_edge_passes,
        0,
        "{:?}",
        r.report
    );
    assert_eq!(r.report.areas.planned_m2, 0.0);
    assert!(
        r.report.areas.left_m2 > 6.0 * 0.25 * 18.0,
        "{:?}",
        r.report.areas
    );
    // Gaps of 0.8 m: one sweep down the middle of each of the five gaps.
    let r = run(1.8);
    check_plan_in_free_water(&r);
    let parallel = r.report.num_sweeps - r.report.num_edge_passes;
    assert_eq!(parallel, 5, "{:?}", r.report);
    assert!(r.report.coverage_reachable_planned > 0.99, "{:?}", r.report);
}

#[test]
fn nothing_left_to_sweep_is_a_way_home() {
    let ring = [[0.0, 0.0], [8.0, 0.0], [8.0, 12.0], [0.0, 12.0]];
    let ws = crate::workspace::from_rings("small", 1.0, &ring, &[], "test", &Default::default())
        .unwrap()
        .workspace;
    let (survey, plan) = survey_of(&ws, [0.5, 0.5]);
    // The whole survey flown but its way home.
    let track = flown_part(&plan, 0.999);
    let here = *track.last().unwrap();
    let state = SurveyState {
        track: &track,
        position: here,
        heading_rad: None,
        obstacles: &[],
        remaining_old_m: None,
    };
    let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    assert_eq!(r.plan.num_sweeps, 0, "{:?}", r.report);
    assert_eq!(r.plan.legs.len(), 1);
    assert_eq!(pt(*r.plan.path.last().unwrap()), survey.dock);
    assert!(r.report.coverage_reachable_now > 0.97, "{:?}", r.report);
}

#[test]
fn a_vehicle_inside_the_clearance_first_leaves_it() {
    let (survey, plan) = seed_survey("fig5");
    let track = flown_part(&plan, 0.3);
    let here = *track.last().unwrap();
    // A rock 0.8 m off the vehicle: it is inside clearance + footprint/2 = 1 m of it.
    let rock = square(here.x + 1.3, here.y, 0.5, 0.5);
    let state = SurveyState {
        track: &track,
        position: here,
        heading_rad: Some(0.3),
        obstacles: std::slice::from_ref(&rock),
        remaining_old_m: None,
    };
    let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    check_plan_in_free_water(&r);
    assert_eq!(pt(r.plan.path[0]), here);
    assert!(
        r.report.notes.iter().any(|n| n.contains("first leaves it")),
        "{:?}",
        r.report.notes
    );
    // After the escape the path keeps its distance.
    let rest: Vec<Point> = path_of(&r.plan)[1..].to_vec();
    assert!(distance_to(&rest, &rock) >= 1.0 - 2e-3);
}

#[test]
fn obstacles_against_the_shore_over_a_charted_one_and_a_single_return_are_gone_round() {
    let (survey, plan) = seed_survey("fig8-right");
    let track = flown_part(&plan, 0.2);
    let here = *track.last().unwrap();
    // Straddling the west boundary (x = 10), over a charted obstacle's corner ([4, 6]),
    // and a single sonar return in open water.
    let obstacles = vec![
        square(10.0, 0.0, 1.0, 0.4),
        square(4.0, 6.0, 0.8, 0.4),
        DiscoveredObstacle {
            ring: vec![[12.0, 30.0]],
            clearance_m: 0.6,
        },
    ];
    let state = SurveyState {
        track: &track,
        position: here,
        heading_rad: None,
        obstacles: &obstacles,
        remaining_old_m: None,
    };
    let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    check_plan_in_free_water(&r);
    let path = path_of(&r.plan);
    for o in &obstacles[..2] {
        assert!(distance_to(&path, o) >= 0.4 + 0.5 - 2e-3);
    }
    let ret = geo::Point::new(12.0, 30.0);
    let d = Euclidean.distance(&ret, &LineString::from(path.clone()));
    assert!(d >= 0.6 + 0.5 - 2e-3, "{d}");
    assert!(
        r.report.coverage_reachable_planned >= 0.97,
        "{:?}",
        r.report
    );
}

#[test]
fn the_same_request_gives_the_same_plan() {
    let (survey, plan) = seed_survey("fig8-right");
    let track = flown_part(&plan, 0.5);
    let here = *track.last().unwrap();
    let ahead = *flown_part(&plan, 0.55).last().unwrap();
    let rock = square(ahead.x, ahead.y, 0.7, 0.5);
    let state = SurveyState {
        track: &track,
        position: here,
        heading_rad: None,
        obstacles: std::slice::from_ref(&rock),
        remaining_old_m: None,
    };
    let a = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    let b = replan(&survey, &state, &ReplanOptions::default()).unwrap();
    assert_eq!(a.plan.path, b.plan.path);
    assert_eq!(a.report.areas, b.report.areas);
}

#[test]
fn the_oracle_without_obstacles_is_the_plan_and_from_plan_json_is_the_same_survey() {
    let (survey, plan) = seed_survey("fig8-left");
    let same_path = |a: &Plan, b: &Plan| {
        a.path.len() == b.path.len()
            && a.path
                .iter()
                .zip(&b.path)
                .all(|(p, q)| (p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9)
    };
    let o = oracle(&survey, &[]).unwrap();
    assert!(same_path(&o, &plan));
    // plan.json carries the workspace, the dock and the options' names.
    let json = serde_json::to_string(&plan).unwrap();
    let back: Plan = serde_json::from_str(&json).unwrap();
    let s2 = Survey::from_plan(&back, &PlanOptions::default()).unwrap();
    // (serde_json reads floats back to within an ulp, not exactly)
    assert!((s2.dock.x - survey.dock.x).abs() < 1e-12 && (s2.dock.y - survey.dock.y).abs() < 1e-12);
    assert_eq!(s2.end, None);
    assert!(same_path(&oracle(&s2, &[]).unwrap(), &plan));
}

#[test]
fn bad_requests_and_options_are_refused_with_what_and_where() {
    let (survey, plan) = seed_survey("fig8-left");
    let here = pt(plan.path[3]);
    let ok = [pt(plan.path[0]), here];
    let run =
        |track: &[Point], position: Point, obstacles: &[DiscoveredObstacle], ro: &ReplanOptions| {
            let state = SurveyState {
                track,
                position,
                heading_rad: None,
                obstacles,
                remaining_old_m: None,
            };
            replan(&survey, &state, ro)
                .map(|_| ())
                .unwrap_err()
                .to_string()
        };
    let d = ReplanOptions::default();
    let e = run(
        &ok,
        Point {
            x: f64::NAN,
            y: 1.0,
        },
        &[],
        &d,
    );
    assert!(e.contains("position") && e.contains("finite"), "{e}");
    let e = run(
        &[
            here,
            Point {
                x: 1.0,
                y: f64::INFINITY,
            },
        ],
        here,
        &[],
        &d,
    );
    assert!(e.contains("track") && e.contains("point 1"), "{e}");
    let bad = [square(5.0, 5.0, 1.0, 0.5), square(9.0, 9.0, 1.0, f64::NAN)];
    let e = run(&ok, here, &bad, &d);
    assert!(
        e.contains("discovered obstacle 1") && e.contains("clearance_m"),
        "{e}"
    );
    let e = run(
        &ok,
        here,
        &[],
        &ReplanOptions {
            sliver_footprints: 2.0,
            ..d.clone()
        },
    );
    assert!(e.contains("sliver_footprints"), "{e}");
    let e = run(
        &ok,
        here,
        &[],
        &ReplanOptions {
            gtsp_iterations: Some(0),
            ..d.clone()
        },
    );
    assert!(e.contains("gtsp_iterations"), "{e}");
    // The shipped [replan] section is the compiled-in default; unknown keys are refused.
    let shipped =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../params/planner/default.toml");
    assert_eq!(ReplanOptions::from_toml_file(&shipped).unwrap(), d);
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("r.toml");
    std::fs::write(&f, "[replan]\nsliver = 0.5\n").unwrap();
    let e = ReplanOptions::from_toml_file(&f).unwrap_err().to_string();
    assert!(e.contains("r.toml") && e.contains("sliver"), "{e}");
    std::fs::write(&f, "[replan]\nmin_sweep_fill = 1.5\n").unwrap();
    let e = ReplanOptions::from_toml_file(&f).unwrap_err().to_string();
    assert!(e.contains("r.toml") && e.contains("min_sweep_fill"), "{e}");
}

#[test]
fn seeded_worlds_put_obstacles_on_the_path_clear_of_shore_dock_and_each_other() {
    let wo = WorldOptions::default();
    for name in ["fig8-left", "fig8-right"] {
        let (survey, plan) = seed_survey(name);
        let path = LineString::from(path_of(&plan));
        let water = &survey.workspace.polygon;
        for seed in 1..=20 {
            let h = offline::hidden_obstacles(&survey, &plan, &wo, seed).unwrap();
            assert_eq!(
                h,
                offline::hidden_obstacles(&survey, &plan, &wo, seed).unwrap()
            );
            assert_eq!(h.len(), 3);
            for (i, o) in h.iter().enumerate() {
                let v = &o.exterior().0;
                let across = v
                    .iter()
                    .flat_map(|a| v.iter().map(move |b| (a.x - b.x).hypot(a.y - b.y)))
                    .fold(0.0, f64::max);
                assert!((0.5 - 1e-9..=3.0 + 1e-9).contains(&across), "{across}");
                assert!(water.contains(o));
                assert!(Euclidean.distance(water.exterior(), o) >= wo.gap_m);
                for hole in water.interiors() {
                    assert!(Euclidean.distance(hole, o) >= wo.gap_m);
                }
                assert_eq!(Euclidean.distance(&path, o), 0.0, "not on the path");
                assert!(Euclidean.distance(&geo::Point(survey.dock), o) >= wo.dock_clear_m);
                for q in &h[..i] {
                    assert!(Euclidean.distance(q, o) >= wo.gap_m);
                }
            }
        }
    }
}

/// One offline flight through a seeded world of three hidden obstacles: every flown
/// stretch in the true world's free water, every plan in the free water it knew of, the
/// reachable water covered, and the length against the oracle.
fn fly_seed(name: &str, seed: u64) -> offline::Trial {
    let (survey, plan) = seed_survey(name);
    let hidden = offline::hidden_obstacles(&survey, &plan, &WorldOptions::default(), seed)
        .unwrap_or_else(|e| panic!("{name} seed {seed}: {e}"));
    let topts = TrialOptions::default();
    let t = offline::fly(&survey, &plan, &hidden, &topts, &ReplanOptions::default())
        .unwrap_or_else(|e| panic!("{name} seed {seed}: {e}"));
    // The flown track stays in the true world's free water: half a footprint off the
    // shore, the charted and the hidden obstacles.
    let truth = offline::true_water(&survey, &hidden);
    assert_eq!(
        truth.0.len(),
        1,
        "{name} seed {seed}: the world falls apart"
    );
    let fs = FreeSpace::with_clearance(&truth.0[0], 0.5 * survey.footprint_m());
    for (i, s) in t.flown.windows(2).enumerate() {
        assert!(
            fs.contains_segment(s[0], s[1]),
            "{name} seed {seed}: flown segment {i} {:?} → {:?} leaves the true free water",
            s[0],
            s[1]
        );
    }
    // Every replanned path in the free water it was planned in, and clear of the
    // obstacles seen by then by clearance + footprint/2.
    for (k, (p, ev)) in t.plans[1..].iter().zip(&t.replans).enumerate() {
        let ws = Survey::from_plan(p, &PlanOptions::default())
            .unwrap()
            .workspace;
        let fs = FreeSpace::new(&ws);
        assert!(
            fs.contains_path(&path_of(p)),
            "{name} seed {seed}: replan {k} leaves its free water"
        );
        for &j in &ev.seen {
            let d = distance_to(&path_of(p), &offline::as_discovered(&hidden[j], 0.0));
            assert!(
                d >= topts.clearance_m + 0.5 * survey.footprint_m() - 2e-3,
                "{name} seed {seed}: replan {k} passes {d} m from obstacle {j}"
            );
        }
    }
    if let Ok(dir) = std::env::var("REPLAN_SVG_DIR") {
        let sw = remainder::swath(&t.flown, 0.5, 0.0);
        let missed = t.reachable_water.difference(&sw);
        let mut c = crate::svg::SvgCanvas::new(&survey.workspace.polygon)
            .covered(&sw.0, 0.3)
            .areas(&missed.0, "#ff0000", 0.9, "missed")
            .areas(&hidden, "#5a1010", 0.9, "hidden obstacles")
            .polyline(&t.flown, crate::svg::Style::trajectory());
        for e in &t.replans {
            c = c.marker(pt(e.at), "R");
        }
        std::fs::write(format!("{dir}/{name}-{seed}-trial.svg"), c.render()).unwrap();
    }
    assert!(
        t.coverage_reachable >= 0.97,
        "{name} seed {seed}: coverage of the reachable water {}",
        t.coverage_reachable
    );
    assert!(
        t.unseen.is_empty(),
        "{name} seed {seed}: never saw {:?}",
        t.unseen
    );
    t
}

fn summary(name: &str, seed: u64, t: &offline::Trial) -> String {
    let times: Vec<String> = t
        .replans
        .iter()
        .map(|e| format!("{:.0}", e.report.planning_time_ms))
        .collect();
    format!(
        "{name} seed {seed}: {} replans, flown {:.1} m, oracle {:.1} m, ratio {:.3}, coverage of reachable {:.4}, cut off {:.1} m², replan ms [{}]",
        t.replans.len(),
        t.flown_length_m,
        t.oracle.path_length_m,
        t.length_ratio(),
        t.coverage_reachable,
        t.cut_off_m2 + 0.0,
        times.join(", ")
    )
}

#[test]
fn three_hidden_obstacles_on_the_left_and_right_paths_are_flown_round() {
    for name in ["fig8-left", "fig8-right"] {
        let t = fly_seed(name, 1);
        eprintln!("{}", summary(name, 1, &t));
        assert!(!t.replans.is_empty(), "{name}: no replan");
    }
}

/// Issue 18's held-out style test: 20 seeded worlds, all flown in free water with the
/// reachable water covered; prints the distribution of the length against the oracle.
fn twenty_worlds(name: &str) {
    let mut ratios = Vec::new();
    for seed in 1..=20 {
        let t = fly_seed(name, seed);
        eprintln!("{}", summary(name, seed, &t));
        ratios.push(t.length_ratio());
    }
    ratios.sort_by(f64::total_cmp);
    eprintln!(
        "{name}: flown / oracle over 20 worlds: min {:.3}, median {:.3}, max {:.3}",
        ratios[0], ratios[10], ratios[19]
    );
}

#[test]
fn twenty_seeded_worlds_on_fig8_left_are_flown_in_free_water_and_covered() {
    twenty_worlds("fig8-left");
}

#[test]
fn twenty_seeded_worlds_on_fig8_right_are_flown_in_free_water_and_covered() {
    twenty_worlds("fig8-right");
}
