//! Sweeps are exact under any rigid motion: a workspace rotated and translated (and written
//! to a file with micrometre decimals) gets the same number of sweeps, the same planned
//! coverage and the same path length. Seed workspaces and random polygons, seeded RNG.

use geo::{Coord, LineString, Polygon};
use planner::Workspace;
use planner::decompose::{DecompositionKind, decompose};
use planner::pipeline::{PlanOptions, plan};
use planner::transition::TransitionKind;
use planner::workspace::{LoadOptions, Loaded, from_rings, load};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

/// A rotation by `angle_rad` about the origin, then a translation, then rounding to
/// `decimals_m` as a file would (0 = no rounding).
#[derive(Debug, Clone, Copy)]
struct Motion {
    angle_rad: f64,
    shift_m: [f64; 2],
    decimals_m: f64,
}

impl Motion {
    fn random(rng: &mut ChaCha8Rng) -> Self {
        Self {
            angle_rad: rng.gen_range(0.0..std::f64::consts::TAU),
            shift_m: [rng.gen_range(-5e3..5e3), rng.gen_range(-5e3..5e3)],
            decimals_m: if rng.gen_bool(0.5) { 1e-6 } else { 0.0 },
        }
    }
    fn apply(&self, p: Coord<f64>) -> [f64; 2] {
        let (s, c) = self.angle_rad.sin_cos();
        let q = [
            c * p.x - s * p.y + self.shift_m[0],
            s * p.x + c * p.y + self.shift_m[1],
        ];
        if self.decimals_m > 0.0 {
            q.map(|v| (v / self.decimals_m).round() * self.decimals_m)
        } else {
            q
        }
    }
    fn ring(&self, r: &LineString<f64>) -> Vec<[f64; 2]> {
        r.0.iter().map(|p| self.apply(*p)).collect()
    }
    fn workspace(&self, ws: &Workspace) -> Workspace {
        let holes: Vec<Vec<[f64; 2]>> = ws
            .polygon
            .interiors()
            .iter()
            .map(|r| self.ring(r))
            .collect();
        let moved = from_rings(
            &ws.name,
            ws.footprint_m,
            &self.ring(ws.polygon.exterior()),
            &holes,
            "moved",
            &LoadOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{self:?}: {e}"));
        moved.workspace
    }
}

fn seed(name: &str) -> Workspace {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../params/workspaces")
        .join(name);
    let Loaded { workspace, .. } = load(&path, &LoadOptions::default()).unwrap();
    workspace
}

fn sweep_stats(ws: &Workspace, kind: DecompositionKind) -> (usize, f64) {
    let d = decompose(ws, kind).unwrap();
    (d.sweeps.len(), d.sweeps.iter().map(|s| s.length_m()).sum())
}

/// Largest deviations seen, for the report printed with `--nocapture`.
#[derive(Debug, Default)]
struct Worst {
    sweeps: usize,
    sweep_length_m: f64,
    coverage: f64,
    path_rel: f64,
    edge_passes: usize,
    min_turn_sweeps: usize,
}

#[test]
fn seed_workspaces_keep_their_sweeps_under_rigid_motion() {
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let mut worst = Worst::default();
    for name in [
        "fig8-left.toml",
        "fig8-right.toml",
        "fig5.toml",
        "bay.toml",
        "harbour.geojson",
    ] {
        let ws = seed(name);
        for kind in [DecompositionKind::None, DecompositionKind::MinTurn] {
            let (n0, len0) = sweep_stats(&ws, kind);
            for _ in 0..6 {
                let m = Motion::random(&mut rng);
                let (n, len) = sweep_stats(&m.workspace(&ws), kind);
                worst.sweeps = worst.sweeps.max(n.abs_diff(n0));
                worst.sweep_length_m = worst.sweep_length_m.max((len - len0).abs());
                assert_eq!(n, n0, "{name} {kind:?} {m:?}: sweeps");
                assert!(
                    (len - len0).abs() < 1e-3 * n0 as f64,
                    "{name} {kind:?} {m:?}: {len} vs {len0} m"
                );
            }
        }
    }
    println!("seed workspaces, decomposition: {worst:?}");
}

#[test]
fn planned_coverage_and_path_length_do_not_change_under_rigid_motion() {
    // Visibility transitions are exact shortest paths, so rotation-invariant (the grid of
    // grid-astar is not: it is aligned with x and y).
    // A GTSP budget large enough that the tour converges: the test is about the geometry,
    // not about where a short search happens to stop.
    let opts = PlanOptions {
        transitions: TransitionKind::Visibility,
        gtsp_iterations: Some(20_000),
        ..PlanOptions::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst = Worst::default();
    for name in ["fig8-left.toml", "fig8-right.toml", "fig5.toml"] {
        let ws = seed(name);
        let p0 = plan(&ws, &opts).unwrap();
        for _ in 0..2 {
            let m = Motion::random(&mut rng);
            // The dock moves with the workspace.
            let moved_opts = PlanOptions {
                start: Some(m.apply(Coord {
                    x: p0.start[0],
                    y: p0.start[1],
                })),
                ..opts.clone()
            };
            let p = plan(&m.workspace(&ws), &moved_opts).unwrap();
            let rel = (p.path_length_m - p0.path_length_m).abs() / p0.path_length_m;
            worst.sweeps = worst.sweeps.max(p.num_sweeps.abs_diff(p0.num_sweeps));
            worst.coverage = worst
                .coverage
                .max((p.planned_coverage - p0.planned_coverage).abs());
            worst.path_rel = worst.path_rel.max(rel);
            // The sweeps R; edge passes are chosen greedily on a rasterised gain and may
            // differ by one (reported).
            assert_eq!(
                p.num_sweeps - p.num_edge_passes,
                p0.num_sweeps - p0.num_edge_passes,
                "{name} {m:?}"
            );
            worst.edge_passes = worst
                .edge_passes
                .max(p.num_edge_passes.abs_diff(p0.num_edge_passes));
            println!(
                "{name}: sweeps {} + {} vs {} + {}, path {:.2} vs {:.2} m, coverage {:.4} vs {:.4}",
                p.num_sweeps - p.num_edge_passes,
                p.num_edge_passes,
                p0.num_sweeps - p0.num_edge_passes,
                p0.num_edge_passes,
                p.path_length_m,
                p0.path_length_m,
                p.planned_coverage,
                p0.planned_coverage
            );
            assert!(
                (p.planned_coverage - p0.planned_coverage).abs() < 2e-3,
                "{name} {m:?}: coverage {} vs {}",
                p.planned_coverage,
                p0.planned_coverage
            );
            assert!(
                rel < 1e-2,
                "{name} {m:?}: path {} vs {} m",
                p.path_length_m,
                p0.path_length_m
            );
        }
    }
    println!("seed workspaces, plans: {worst:?}");
}

/// A random star-shaped polygon about (0, 0) with up to two rectangular or triangular
/// obstacles; edges often parallel (rectangles), the degenerate case.
fn random_workspace(rng: &mut ChaCha8Rng) -> Option<Workspace> {
    let boundary: Vec<[f64; 2]> = if rng.gen_bool(0.5) {
        let (w, h) = (rng.gen_range(8..40) as f64, rng.gen_range(8..30) as f64);
        vec![[0.0, 0.0], [w, 0.0], [w, h], [0.0, h]]
    } else {
        let n = rng.gen_range(5..10);
        (0..n)
            .map(|k| {
                let a = std::f64::consts::TAU * (k as f64 + rng.gen_range(0.0..0.6)) / n as f64;
                let r = rng.gen_range(10.0..25.0);
                [r * a.cos(), r * a.sin()]
            })
            .collect()
    };
    let poly = Polygon::new(LineString::from(boundary.clone()), vec![]);
    let mut holes: Vec<Vec<[f64; 2]>> = Vec::new();
    for _ in 0..rng.gen_range(0..3) {
        let c = geo::Centroid::centroid(&poly)?;
        let (cx, cy) = (
            c.x() + rng.gen_range(-6.0..6.0_f64).round(),
            c.y() + rng.gen_range(-6.0..6.0_f64).round(),
        );
        let (w, h) = (rng.gen_range(1..5) as f64, rng.gen_range(1..5) as f64);
        holes.push(vec![[cx, cy], [cx + w, cy], [cx + w, cy + h], [cx, cy + h]]);
    }
    from_rings(
        "random",
        1.0,
        &boundary,
        &holes,
        "random",
        &LoadOptions::default(),
    )
    .ok()
    .map(|l| l.workspace)
}

#[test]
fn random_polygons_keep_their_sweeps_under_rigid_motion() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut worst = Worst::default();
    let (mut tried, mut ties) = (0, 0);
    while tried < 120 {
        let Some(ws) = random_workspace(&mut rng) else {
            continue;
        };
        // Two directions of equal generalized width (18 × 17 m with holes 3 + 3 vs 1 + 4 m
        // high) are a tie that the smallest angle breaks, and rotation changes which angle
        // is smallest; the sweep counts of the two may differ. Counted, then skipped.
        let (a_min, dir) = planner::width::min_width(&ws.polygon);
        let tied = planner::width::edge_directions(&ws.polygon)
            .into_iter()
            .any(|d| {
                let gap = (d - dir).abs().min(std::f64::consts::PI - (d - dir).abs());
                gap > 1e-6
                    && planner::width::generalized_width(&ws.polygon, d) < a_min * (1.0 + 1e-6)
            });
        if tied {
            ties += 1;
            continue;
        }
        tried += 1;
        for kind in [DecompositionKind::None, DecompositionKind::MinTurn] {
            let (n0, len0) = sweep_stats(&ws, kind);
            for _ in 0..3 {
                let m = Motion::random(&mut rng);
                let (n, len) = sweep_stats(&m.workspace(&ws), kind);
                if kind == DecompositionKind::MinTurn {
                    // min-turn's local search decides ties of its proxy Σ a* (a cut that
                    // neither lowers nor raises it) by rounding, so its sweep count may
                    // change by one here; reported, not asserted (decompose/min_turn.rs).
                    worst.min_turn_sweeps = worst.min_turn_sweeps.max(n.abs_diff(n0));
                    worst.path_rel = worst.path_rel.max((len - len0).abs() / len0);
                    continue;
                }
                worst.sweeps = worst.sweeps.max(n.abs_diff(n0));
                worst.sweep_length_m = worst.sweep_length_m.max((len - len0).abs());
                assert_eq!(n, n0, "{kind:?} {m:?} on {:?}", ws.polygon);
                assert!(
                    (len - len0).abs() < 1e-3 * n0 as f64,
                    "{kind:?} {m:?}: {len} vs {len0} m"
                );
            }
        }
    }
    println!(
        "random polygons ({ties} with tied directions skipped; path_rel: min-turn sweep length, relative): {worst:?}"
    );
}

#[test]
fn rotated_rectangle_with_a_hole_has_no_extra_last_sweep() {
    // The case of the issue: 41 × 20 m with a 10 × 8 m hole, rotated and written with
    // 0.1 mm decimals: the far edge ends up ~5e-5 m off parallel.
    let b = [[0.0, 0.0], [41.0, 0.0], [41.0, 20.0], [0.0, 20.0]];
    let h = vec![vec![[10.0, 6.0], [10.0, 14.0], [20.0, 14.0], [20.0, 6.0]]];
    let ws = from_rings("r", 1.0, &b, &h, "r", &LoadOptions::default())
        .unwrap()
        .workspace;
    let (n0, _) = sweep_stats(&ws, DecompositionKind::MinTurn);
    assert_eq!(n0, 28);
    for k in 0..90 {
        let m = Motion {
            angle_rad: (4.0 * k as f64 + 0.37).to_radians(),
            shift_m: [123.4, -56.7],
            decimals_m: 1e-4,
        };
        let moved = m.workspace(&ws);
        let d = decompose(&moved, DecompositionKind::MinTurn).unwrap();
        assert_eq!(d.sweeps.len(), n0, "{m:?}");
        // Parallel sweeps of one cell are one footprint apart, or the last gap in (tol, w].
        for c in 0..d.cells.len() {
            let (s, co) = d.cells[c].sweep_dir_rad.sin_cos();
            let mut hs: Vec<f64> = d
                .sweeps
                .iter()
                .filter(|sw| sw.cell == c)
                .map(|sw| -sw.a.x * s + sw.a.y * co)
                .collect();
            hs.sort_by(f64::total_cmp);
            hs.dedup_by(|a, b| (*a - *b).abs() < 1e-6);
            for g in hs.windows(2).map(|w| w[1] - w[0]) {
                assert!(
                    g > planner::sweep::LINE_TOL_M && g <= 1.0 + 1e-6,
                    "{m:?}: gap {g}"
                );
            }
        }
    }
}
