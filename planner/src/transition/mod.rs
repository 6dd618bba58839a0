//! Transitions T between sweeps (the paper's section 3.2.2): the cost J(R_k^m, R_l^n)
//! from the exit of one directed sweep to the entry of another, and the path geometry of
//! the transitions the tour actually uses.
//!
//! One trait, [`TransitionCost`], three strategies (one file each):
//! - [`grid_astar::GridAstar`] (default, the paper's Algorithms 1–2): shortest paths on
//!   an 8-connected grid over the free region;
//! - [`visibility::Visibility`]: exact shortest paths in the same free region;
//! - [`dubins::Dubins`]: the ref. [19] baseline, curvature-bounded and blind to obstacles.

pub mod dubins;
mod graph;
pub mod grid_astar;
pub mod region;
pub mod visibility;

use crate::freespace::FreeSpace;
use crate::types::Point;
use indicatif::ProgressBar;
use serde::{Deserialize, Serialize};

/// Which transition strategy (`--transitions`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum TransitionKind {
    /// The paper's uniform 8-connected grid with A*/Dijkstra.
    #[default]
    GridAstar,
    /// Exact shortest paths by a visibility graph of the free region.
    Visibility,
    /// Dubins curves between sweep poses, ignoring obstacles (ref. [19]).
    Dubins,
}

impl TransitionKind {
    pub fn name(self) -> &'static str {
        match self {
            TransitionKind::GridAstar => "grid-astar",
            TransitionKind::Visibility => "visibility",
            TransitionKind::Dubins => "dubins",
        }
    }
}

impl std::fmt::Display for TransitionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// One end of a transition: a position in the workspace frame and, where the vehicle
/// arrives or leaves along a sweep, its heading (rad, from x towards y).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub pos: Point,
    pub heading_rad: Option<f64>,
}

/// The geometry of one transition: a polyline from the exit point to the entry point.
#[derive(Debug, Clone, PartialEq)]
pub struct Transition {
    pub path: Vec<Point>,
    pub length_m: f64,
}

pub use crate::types::LengthBasis;

/// A transition strategy: prepares the costs between every departure pose and every
/// arrival pose.
pub trait TransitionCost: Send + Sync {
    fn name(&self) -> &'static str;

    /// All departure → arrival costs, and routes on demand. `progress` counts the
    /// one-to-all searches (hidden bars are fine).
    fn prepare(
        &self,
        fs: &FreeSpace,
        departures: &[Pose],
        arrivals: &[Pose],
        progress: &ProgressBar,
    ) -> Result<Box<dyn TransitionTable>, TransitionError>;
}

/// Cost of an arc between points that free space does not connect (the free region has
/// several components): used only if unavoidable, and then reported.
pub const UNREACHABLE_M: f64 = 1e6;

/// What a table knows of a cost before any further search.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ArcCost {
    /// The cost, metres (`None`: no path in free space).
    Exact(Option<f64>),
    /// Not computed yet; at least this many metres (the straight-line distance).
    LowerBound(f64),
}

/// Prepared costs; indices refer to the `departures` and `arrivals` given to `prepare`.
///
/// A dense table knows every cost. A sparse one (survey scale) knows the near pairs and
/// gives lower bounds for the rest, made exact on demand by [`Self::exact_costs_m`]; the
/// GTSP asks only for the far transitions its tours use ([`crate::gtsp::lazy`]).
pub trait TransitionTable: Send + Sync {
    /// The transition cost, metres; `None` when no path exists in free space (the free
    /// region has several components). May search (sparse tables' far pairs).
    fn cost_m(&self, dep: usize, arr: usize) -> Option<f64>;
    /// The cost if known, else a lower bound; never searches.
    fn known_cost_m(&self, dep: usize, arr: usize) -> ArcCost {
        ArcCost::Exact(self.cost_m(dep, arr))
    }
    /// True when some costs are only [`ArcCost::LowerBound`]s: then the known ones are
    /// listed by [`Self::near_costs`] and the others are [`Self::lower_bound_m`].
    fn is_sparse(&self) -> bool {
        false
    }
    /// The known costs `(dep, arr, cost)` of a sparse table, sorted (empty for a dense one).
    fn near_costs(&self) -> Vec<(usize, usize, Option<f64>)> {
        Vec::new()
    }
    /// A lower bound of the cost (the straight-line distance), metres.
    fn lower_bound_m(&self, _dep: usize, _arr: usize) -> f64 {
        0.0
    }
    /// The points a sparse table's bounds are measured between, one per departure and one
    /// per arrival: [`Self::lower_bound_m`]`(d, a)` is the distance from `.0[d]` to `.1[a]`
    /// (rounded through `f32`). Lets the GTSP hold its bounds without the table
    /// ([`crate::gtsp::SparseCosts`]); `None` for a dense table.
    fn bound_points(&self) -> Option<(Vec<Point>, Vec<Point>)> {
        None
    }
    /// Exact costs of many pairs (in parallel where the table searches).
    fn exact_costs_m(&self, pairs: &[(usize, usize)]) -> Vec<Option<f64>> {
        pairs.iter().map(|&(d, a)| self.cost_m(d, a)).collect()
    }
    /// The transition's geometry, or `None` when there is none in free space.
    fn route(&self, dep: usize, arr: usize) -> Option<Transition>;
    fn length_basis(&self) -> LengthBasis;
}

/// Why transition costs could not be prepared.
#[derive(Debug, thiserror::Error)]
pub enum TransitionError {
    #[error("the free region is empty: nothing left once shrunk by half a footprint")]
    EmptyRegion,
    #[error("{0}")]
    BadParameter(String),
    #[error(
        "grid of {nodes} nodes at {resolution_m} m is too large (at most {max}); use a coarser --grid",
        max = grid_astar::MAX_GRID_NODES
    )]
    GridTooLarge { nodes: usize, resolution_m: f64 },
}

/// The strategy for `kind` with its parameters.
pub fn strategy(
    kind: TransitionKind,
    grid_m: f64,
    smooth: bool,
    turn_radius_m: f64,
) -> Box<dyn TransitionCost> {
    match kind {
        TransitionKind::GridAstar => Box::new(grid_astar::GridAstar {
            resolution_m: grid_m,
            smooth,
        }),
        TransitionKind::Visibility => Box::new(visibility::Visibility),
        TransitionKind::Dubins => Box::new(dubins::Dubins { turn_radius_m }),
    }
}

#[cfg(test)]
mod tests {
    //! Property test shared by the obstacle-aware strategies: on random workspaces with
    //! random obstacles, every transition between random free points lies in free water.
    use super::*;
    use geo::{LineString, Polygon};
    use proptest::prelude::*;

    fn random_workspace(holes: &[(f64, f64, f64, u8)]) -> Polygon<f64> {
        let ext = LineString::from(vec![(0.0, 0.0), (40.0, 0.0), (40.0, 30.0), (0.0, 30.0)]);
        let mut ints: Vec<LineString<f64>> = Vec::new();
        let mut placed: Vec<(f64, f64, f64)> = Vec::new();
        for &(x, y, r, n) in holes {
            // Keep obstacles apart and inside, so the workspace is valid.
            if placed
                .iter()
                .any(|&(px, py, pr)| (px - x).hypot(py - y) < pr + r + 0.5)
            {
                continue;
            }
            placed.push((x, y, r));
            let n = n as usize;
            let ring: Vec<(f64, f64)> = (0..n)
                .map(|k| {
                    let a = std::f64::consts::TAU * k as f64 / n as f64 + 0.3 * x;
                    (x + r * a.cos(), y + r * a.sin())
                })
                .collect();
            ints.push(LineString::from(ring));
        }
        Polygon::new(ext, ints)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 12, ..ProptestConfig::default() })]
        #[test]
        fn transitions_stay_in_free_water(
            holes in prop::collection::vec((6.0..34.0f64, 6.0..24.0f64, 1.0..5.0f64, 3u8..8), 0..5),
            pts in prop::collection::vec((0.6..39.4f64, 0.6..29.4f64), 4..8),
        ) {
            let ws = random_workspace(&holes);
            let fs = FreeSpace::with_clearance(&ws, 0.5);
            let idx = region::RegionIndex::new(&fs.region);
            let poses: Vec<Pose> = pts
                .iter()
                .map(|&(x, y)| Pose { pos: Point { x, y }, heading_rad: None })
                .filter(|p| idx.contains_point(p.pos))
                .collect();
            for kind in [TransitionKind::GridAstar, TransitionKind::Visibility] {
                let s = strategy(kind, 0.5, true, 0.5);
                let t = s.prepare(&fs, &poses, &poses, &ProgressBar::hidden()).unwrap();
                for i in 0..poses.len() {
                    for j in 0..poses.len() {
                        match (t.cost_m(i, j), t.route(i, j)) {
                            (Some(c), Some(r)) => {
                                prop_assert!(fs.contains_path(&r.path), "{kind} {i}->{j}");
                                prop_assert!(r.length_m <= c + 1e-3);
                                let straight = (poses[i].pos.x - poses[j].pos.x)
                                    .hypot(poses[i].pos.y - poses[j].pos.y);
                                prop_assert!(r.length_m + 1e-6 >= straight);
                            }
                            (None, None) => {}
                            other => prop_assert!(false, "cost and route disagree: {other:?}"),
                        }
                    }
                }
            }
        }
    }
}
