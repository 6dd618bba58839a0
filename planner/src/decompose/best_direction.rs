//! The whole workspace swept in the single direction that needs the fewest sweeps: the
//! objective of Fields2Cover's brute-force angle search ("number of swaths", 1° steps),
//! as a candidate the minimum-turn decomposition must beat.
//!
//! [`none`](super::none) sweeps the whole workspace in its minimum-width direction, which
//! minimises Σ a* (the proxy) but not always the count: sweep lines are placed half a
//! footprint inside and clipped around obstacles, so the count is a step function of the
//! angle that can drop a line or two away from every edge direction. Held-out maps showed
//! min-turn plans 1–2 sweeps above Fields2Cover's best single angle (issue 19, item 6).
//!
//! # Candidate directions
//! Every edge direction of the exterior (where the width is extreme), the minimum-width
//! direction, and a grid of [`BestDirection::step_deg`] (0.5° by default, twice as fine
//! as Fields2Cover's), each counted exactly by [`ParallelSweeps`]. Ties keep the
//! smaller generalized width (fewer metres of turning), then the smaller angle.
//!
//! # Not by leaving water unswept
//! The count alone can be gamed by the geometry: tilt a rectangle's lines a little and
//! the lines that would run half a footprint from a corner vanish from the free space, so
//! fewer sweeps leave the corners unswept (edge passes would then add them back). A
//! direction counts only if its sweeps' strips (`Σ length · w` plus the end caps) cover
//! at least as much as the minimum-width direction's, less [`SWEPT_SLACK_FOOTPRINTS2`]
//! footprints².

use super::{DecomposeError, Decomposer};
use crate::sweep::{ParallelSweeps, SweepGenerator};
use crate::types::{Cell, Workspace};
use crate::width::{edge_directions, generalized_width, min_width, normalize_dir};
use geo::Polygon;
use rayon::prelude::*;
use std::f64::consts::PI;

/// Swept area a direction may lose against the minimum-width direction, in
/// footprints² (rounding of the strips' ends, not a line's worth of water).
pub const SWEPT_SLACK_FOOTPRINTS2: f64 = 2.0;

/// The whole workspace in its best single direction by sweep count.
#[derive(Debug, Clone, Copy)]
pub struct BestDirection {
    /// Spacing of the grid of candidate directions, degrees (in (0, 90]).
    pub step_deg: f64,
}

impl Default for BestDirection {
    /// 0.5°: every angle of Fields2Cover's 1° search and the ones between.
    fn default() -> Self {
        Self { step_deg: 0.5 }
    }
}

impl Decomposer for BestDirection {
    fn name(&self) -> &'static str {
        "best-direction"
    }

    fn decompose(&self, ws: &Workspace) -> Result<Vec<Cell>, DecomposeError> {
        Ok(vec![self.best_cell(ws).0])
    }
}

impl BestDirection {
    /// The candidate directions, radians in [0, π), sorted, distinct.
    pub fn candidates(&self, poly: &Polygon<f64>) -> Vec<f64> {
        let step = self.step_deg.clamp(1e-3, 90.0).to_radians();
        let n = (PI / step).round().max(1.0) as usize;
        let mut dirs: Vec<f64> = (0..n).map(|k| k as f64 * PI / n as f64).collect();
        let exterior = Polygon::new(poly.exterior().clone(), vec![]);
        dirs.extend(edge_directions(&exterior));
        dirs.push(min_width(poly).1);
        let mut dirs: Vec<f64> = dirs.into_iter().map(normalize_dir).collect();
        dirs.sort_by(f64::total_cmp);
        dirs.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
        dirs
    }

    /// The whole workspace as one cell in the direction with the fewest sweeps, and that
    /// count.
    pub fn best_cell(&self, ws: &Workspace) -> (Cell, usize) {
        let poly = &ws.polygon;
        let w = ws.footprint_m;
        // (sweeps, swept strips m², width, direction) of a direction.
        let count = |phi: f64| {
            let width = generalized_width(poly, phi);
            let cell = Cell {
                polygon: poly.clone(),
                sweep_dir_rad: phi,
                min_width_m: width,
            };
            let sweeps = ParallelSweeps.cell_sweeps(ws, &cell, 0);
            let swept: f64 = sweeps.iter().map(|s| s.length_m() * w).sum::<f64>()
                + sweeps.len() as f64 * std::f64::consts::FRAC_PI_4 * w * w;
            (sweeps.len(), swept, width, phi)
        };
        let reference = count(min_width(poly).1);
        let least_swept = reference.1 - SWEPT_SLACK_FOOTPRINTS2 * w * w;
        let counted: Vec<(usize, f64, f64)> = self
            .candidates(poly)
            .into_par_iter()
            .map(count)
            .filter(|c| c.1 >= least_swept)
            .map(|(n, _, width, phi)| (n, width, phi))
            .collect();
        let (n, width, phi) = counted
            .into_iter()
            .chain([(reference.0, reference.2, reference.3)])
            .min_by(|a, b| {
                a.0.cmp(&b.0)
                    .then(a.1.total_cmp(&b.1))
                    .then(a.2.total_cmp(&b.2))
            })
            .expect("at least one candidate direction");
        (
            Cell {
                polygon: poly.clone(),
                sweep_dir_rad: phi,
                min_width_m: width,
            },
            n,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::{DecompositionKind, checks, decompose};
    use super::*;

    /// Sweeps and swept strips (m²) of the whole workspace in direction `phi`.
    fn sweeps_at(ws: &Workspace, phi: f64) -> (usize, f64) {
        let w = ws.footprint_m;
        let cell = Cell {
            polygon: ws.polygon.clone(),
            sweep_dir_rad: phi,
            min_width_m: generalized_width(&ws.polygon, phi),
        };
        let s = ParallelSweeps.cell_sweeps(ws, &cell, 0);
        let swept = s.iter().map(|x| x.length_m() * w).sum::<f64>()
            + s.len() as f64 * std::f64::consts::FRAC_PI_4 * w * w;
        (s.len(), swept)
    }

    /// Fields2Cover's objective at its own 1° steps by brute force, among the directions
    /// that sweep as much water as the minimum-width one (module doc).
    fn f2c_best(ws: &Workspace) -> usize {
        let reference = sweeps_at(ws, min_width(&ws.polygon).1);
        let least = reference.1 - SWEPT_SLACK_FOOTPRINTS2 * ws.footprint_m.powi(2);
        (0..180)
            .map(|deg| sweeps_at(ws, (deg as f64).to_radians()))
            .filter(|c| c.1 >= least)
            .map(|c| c.0)
            .chain([reference.0])
            .min()
            .unwrap()
    }

    /// Counting alone, a slightly tilted family drops lines near corners: fewer sweeps,
    /// corners unswept. Such a direction is not taken.
    #[test]
    fn fewer_sweeps_by_leaving_corners_unswept_do_not_count() {
        let ws = checks::workspace(
            "rect",
            geo::Polygon::new(
                geo::LineString::from(vec![(0., 0.), (30., 0.), (30., 20.), (0., 20.)]),
                vec![],
            ),
            1.0,
        );
        let raw = (0..360)
            .map(|k| sweeps_at(&ws, (k as f64 * 0.5).to_radians()).0)
            .min()
            .unwrap();
        assert!(raw < 20, "the degenerate count exists: {raw}");
        assert_eq!(BestDirection::default().best_cell(&ws).1, 20);
    }

    #[test]
    fn no_single_angle_needs_fewer_sweeps_and_none_is_never_beaten_by_it() {
        for ws in checks::test_workspaces(8, 31) {
            let (cell, n) = BestDirection::default().best_cell(&ws);
            assert!(n <= f2c_best(&ws), "{}", ws.name);
            assert_eq!(n, ParallelSweeps.cell_sweeps(&ws, &cell, 0).len());
            let whole = decompose(&ws, DecompositionKind::None)
                .unwrap()
                .sweeps
                .len();
            assert!(n <= whole, "{}: {n} > none's {whole}", ws.name);
        }
    }

    #[test]
    fn a_rectangle_is_swept_along_its_long_side() {
        let ws = checks::workspace(
            "rect",
            geo::Polygon::new(
                geo::LineString::from(vec![(0., 0.), (30., 0.), (30., 20.), (0., 20.)]),
                vec![],
            ),
            1.0,
        );
        let (cell, n) = BestDirection::default().best_cell(&ws);
        assert_eq!(n, 20);
        assert!(cell.sweep_dir_rad.abs() < 1e-12, "{}", cell.sweep_dir_rad);
    }

    /// The min-turn decomposition against the best single direction at Fields2Cover's 1°
    /// steps, on the seed workspaces and on random polygons with holes (property).
    fn min_turn_never_beaten_by_one_direction(ws: &Workspace) -> (usize, usize, String) {
        let d = decompose(ws, DecompositionKind::MinTurn).unwrap();
        let single = f2c_best(ws);
        assert!(
            d.sweeps.len() <= single,
            "{}: min-turn {} sweeps ({}), one direction {single}",
            ws.name,
            d.sweeps.len(),
            d.winner
        );
        (d.sweeps.len(), single, d.winner)
    }

    #[test]
    fn seed_workspaces_never_need_more_sweeps_than_one_direction() {
        for name in checks::SEEDS {
            min_turn_never_beaten_by_one_direction(&checks::seed_workspace(name));
        }
    }

    /// Bochkarev & Smith's polygon library (`shared/planner-maps/bochkarev-maps.json`, map
    /// units), at footprints where its maps take tens of sweeps.
    #[test]
    fn bochkarev_maps_never_need_more_sweeps_than_one_direction() {
        let file = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .map(|a| a.join("shared/planner-maps/bochkarev-maps.json"))
            .find(|p| p.is_file())
            .expect("../shared/planner-maps/bochkarev-maps.json");
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&file).unwrap()).unwrap();
        let ring = |r: &serde_json::Value| -> Vec<[f64; 2]> {
            r.as_array()
                .unwrap()
                .iter()
                .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
                .collect()
        };
        let mut rows = Vec::new();
        for (name, m) in v["maps"].as_object().unwrap() {
            let holes: Vec<Vec<[f64; 2]>> =
                m["holes"].as_array().unwrap().iter().map(ring).collect();
            for footprint in [0.25, 0.5] {
                let ws = crate::workspace::from_rings(
                    &format!("map{name}"),
                    footprint,
                    &ring(&m["exterior"]),
                    &holes,
                    "bochkarev-maps.json",
                    &Default::default(),
                )
                .unwrap()
                .workspace;
                let (mt, single, winner) = min_turn_never_beaten_by_one_direction(&ws);
                rows.push(format!(
                    "map {name} w {footprint}: min-turn {mt} ({winner}), one direction {single}"
                ));
            }
        }
        println!("{}", rows.join("\n"));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig { cases: 16, ..Default::default() })]
        #[test]
        fn random_workspaces_never_need_more_sweeps_than_one_direction(seed in 0u64..1_000_000) {
            let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
            let p = crate::width::tests::random_polygon(&mut rng, 3);
            let p = geo::Scale::scale(&p, 0.4);
            let ws = checks::workspace(&format!("random-{seed}"), p, 1.0);
            min_turn_never_beaten_by_one_direction(&ws);
        }
    }
}
