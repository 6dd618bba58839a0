//! Replanning the rest of a survey (`planner::replan::replan`, issue 18): how long the
//! vehicle holds station for. Each case plans the workspace with the default options
//! (min-turn, grid-astar, edge passes; dock at the origin, the missions' dock), flies the
//! first 40 % of the path and drops a 2 m obstacle (clearance 0.5 m) onto the path 10 m
//! further on; the benchmark is the replan from there (known water, swath, remainder,
//! decomposition, sweeps, edge passes, transition costs, GTSP, path, coverage).
//!
//! Cases: the seed workspaces (fig8-left, fig8-right, fig5; target under 1 s each, release
//! build, this 2-core machine) and, for the growth with area, the bay (400 m × 250 m, three
//! islands) and the 0.25 km² survey square. Run with `cargo bench -p planner --bench
//! replan` (the larger cases alone: `-- replan/bay` or `-- replan/survey`).

use criterion::{Criterion, criterion_group, criterion_main};
use planner::pipeline::{PlanOptions, plan};
use planner::replan::offline::{flown_prefix, obstacle_on_path};
use planner::replan::{ReplanOptions, Survey, SurveyState, replan};
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

fn case(
    name: &str,
) -> (
    Survey,
    Vec<geo::Coord<f64>>,
    planner::replan::DiscoveredObstacle,
) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../params/workspaces")
        .join(format!("{name}.toml"));
    let ws = planner::workspace::load(&path, &Default::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .workspace;
    let opts = PlanOptions {
        start: Some([0.0, 0.0]),
        ..PlanOptions::default()
    };
    let p = plan(&ws, &opts).expect("plan");
    let at = 0.4 * p.path_length_m;
    let track = flown_prefix(&p, at);
    let rock = obstacle_on_path(&p, at + 10.0, 2.0, 0.5);
    (Survey::new(&ws, &opts, &p), track, rock)
}

fn bench_replan(c: &mut Criterion) {
    let mut g = c.benchmark_group("replan");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    for name in ["fig8-left", "fig8-right", "fig5", "bay", "survey-0.25km2"] {
        if name == "bay" {
            g.sample_size(10).measurement_time(Duration::from_secs(20));
        }
        let (survey, track, rock) = case(name);
        let state = SurveyState {
            track: &track,
            position: *track.last().unwrap(),
            heading_rad: None,
            obstacles: std::slice::from_ref(&rock),
            remaining_old_m: None,
        };
        let ro = ReplanOptions::default();
        g.bench_function(name, |b| {
            b.iter(|| replan(black_box(&survey), black_box(&state), &ro).expect("replan"))
        });
    }
    g.finish();
}

criterion_group!(benches, bench_replan);
criterion_main!(benches);
