//! Planner benchmarks, one group per stage: `width` (minimum generalized width),
//! `decompose` (strategy + sweep generation, the composed `planner::decompose::decompose`),
//! `sweeps` (sweep generation alone). Workspaces: the seeds of params/workspaces/ and the
//! bay (~400 m × 250 m, three islands, hundreds of sweeps). `plan` (the whole pipeline,
//! seeds only).
//!
//! Targets (release build, this 2-core machine): under 20 ms per seed workspace, under 2 s
//! for the bay. Run with `cargo bench -p planner --bench planner`.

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

criterion_group!(benches, width, decomposition, sweeps, plan);
criterion_main!(benches);
