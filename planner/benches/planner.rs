//! Planner benchmarks, one group per stage: `width` (minimum generalized width),
//! `decompose` (strategy + sweep generation, the composed `planner::decompose::decompose`),
//! `sweeps` (sweep generation alone). Workspaces: the seeds of params/workspaces/ and the
//! bay (~400 m × 250 m, three islands, hundreds of sweeps). `plan` (the whole pipeline,
//! seeds only). `survey_transitions`: the default grid-astar transition table (grid,
//! near-pair costs) on the survey squares of 0.25, 1 and 4 km² (params/workspaces/
//! survey-*.toml, 1 m footprint), for its growth with area; the whole survey plans (0.25,
//! 1, 4, 10 km²), with their stage split and peak memory, are measured each in its own
//! process by `planner survey-bench` (README, Planning).
//!
//! Targets (release build, this 2-core machine): under 20 ms per seed workspace, under 2 s
//! for the bay, seed plans under 100 ms. Run with `cargo bench -p planner --bench planner`.

use criterion::{Criterion, criterion_group, criterion_main};
use planner::decompose::{DecompositionKind, decompose};
use planner::sweep::{ParallelSweeps, SweepGenerator};
use planner::types::Workspace;
use planner::width::min_width;
use std::hint::black_box;
use std::path::PathBuf;
use std::time::Duration;

const WORKSPACES: [&str; 4] = ["fig8-left", "fig8-right", "fig5", "bay"];
const KINDS: [DecompositionKind; 3] = [
    DecompositionKind::None,
    DecompositionKind::GreedyConvex,
    DecompositionKind::MinTurn,
];

fn workspace(name: &str) -> Workspace {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../params/workspaces")
        .join(format!("{name}.toml"));
    planner::workspace::load(&path, &Default::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .workspace
}

fn width(c: &mut Criterion) {
    let mut g = c.benchmark_group("width");
    for name in WORKSPACES {
        let ws = workspace(name);
        g.bench_function(name, |b| b.iter(|| min_width(black_box(&ws.polygon))));
    }
    g.finish();
}

fn decomposition(c: &mut Criterion) {
    let mut g = c.benchmark_group("decompose");
    g.warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    for name in WORKSPACES {
        let ws = workspace(name);
        if name == "bay" {
            g.sample_size(10);
        }
        for kind in KINDS {
            g.bench_function(format!("{kind}/{name}"), |b| {
                b.iter(|| decompose(black_box(&ws), kind).expect("decompose"))
            });
        }
    }
    g.finish();
}

fn sweeps(c: &mut Criterion) {
    let mut g = c.benchmark_group("sweeps");
    for name in WORKSPACES {
        let ws = workspace(name);
        let cells = decompose(&ws, DecompositionKind::MinTurn)
            .expect("decompose")
            .cells;
        g.bench_function(format!("min-turn/{name}"), |b| {
            b.iter(|| ParallelSweeps.sweeps(black_box(&ws), black_box(&cells)))
        });
    }
    g.finish();
}

/// The whole pipeline (`planner::pipeline::plan`, default options: min-turn + grid-astar,
/// GTSP seed 0) on each seed workspace. Target: under 100 ms each.
fn plan(c: &mut Criterion) {
    let mut g = c.benchmark_group("plan");
    g.sample_size(10).measurement_time(Duration::from_secs(3));
    let opts = planner::pipeline::PlanOptions::default();
    for name in &WORKSPACES[..3] {
        let ws = workspace(name);
        g.bench_function(*name, |b| {
            b.iter(|| planner::pipeline::plan(black_box(&ws), &opts).unwrap())
        });
    }
    g.finish();
}

/// Departure and arrival poses of every directed sweep, as the pipeline builds them.
fn sweep_poses(sweeps: &[planner::types::Sweep]) -> Vec<planner::transition::Pose> {
    sweeps
        .iter()
        .flat_map(|s| [(s.a, s.b), (s.b, s.a)])
        .flat_map(|(a, b)| {
            let h = Some((b.y - a.y).atan2(b.x - a.x));
            [
                planner::transition::Pose {
                    pos: a,
                    heading_rad: h,
                },
                planner::transition::Pose {
                    pos: b,
                    heading_rad: h,
                },
            ]
        })
        .collect()
}

/// The grid-astar transition table on the survey squares (0.25, 1, 4 km²).
fn survey_transitions(c: &mut Criterion) {
    let mut g = c.benchmark_group("survey_transitions");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(100))
        .measurement_time(Duration::from_secs(5));
    for name in ["survey-0.25km2", "survey-1km2", "survey-4km2"] {
        let ws = workspace(name);
        let sweeps = decompose(&ws, DecompositionKind::MinTurn)
            .expect("decompose")
            .sweeps;
        let fs = planner::freespace::FreeSpace::new(&ws);
        let poses = sweep_poses(&sweeps);
        let strategy = planner::transition::strategy(
            planner::transition::TransitionKind::GridAstar,
            0.5,
            true,
            0.5,
        );
        g.bench_function(format!("grid-astar/{name}"), |b| {
            b.iter(|| {
                strategy
                    .prepare(
                        &fs,
                        black_box(&poses),
                        &poses,
                        &indicatif::ProgressBar::hidden(),
                    )
                    .expect("transition table")
            })
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    width,
    decomposition,
    sweeps,
    plan,
    survey_transitions
);
criterion_main!(benches);
