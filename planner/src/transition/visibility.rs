//! `visibility`: exact shortest paths in the free region, by a visibility graph over its
//! reflex vertices and the sweep endpoints.
//!
//! A shortest path among polygonal obstacles bends only at reflex vertices of the free
//! region (where it wraps around a grown obstacle or a boundary notch), so convex vertices
//! are left out; and a bend at vertex v is only possible along a line *tangent* at v
//! (both ring neighbours of v on one side), which prunes most pairs with an O(1) test
//! before the visibility test. That keeps the bay's round-join arcs cheap.

use super::graph::{self, Graph, GraphTable, Terminals};
use super::region::{EPS_M, RegionIndex};
use super::{LengthBasis, Pose, TransitionCost, TransitionError, TransitionTable};
use crate::freespace::FreeSpace;
use crate::types::Point;
use indicatif::ProgressBar;
use rayon::prelude::*;

/// The visibility-graph strategy (no parameters: paths are exact).
#[derive(Debug, Clone, Copy, Default)]
pub struct Visibility;

/// Nodes: reflex vertices first, then terminals; adjacency in CSR form.
pub(crate) struct VisGraph {
    pos: Vec<Point>,
    first_terminal: u32,
    start: Vec<u32>,
    adj: Vec<(u32, f32)>,
}

impl Graph for VisGraph {
    fn num_nodes(&self) -> usize {
        self.pos.len()
    }
    fn first_terminal(&self) -> u32 {
        self.first_terminal
    }
    fn num_terminals(&self) -> usize {
        self.pos.len() - self.first_terminal as usize
    }
    fn pos(&self, u: u32) -> Point {
        self.pos[u as usize]
    }
    #[inline]
    fn for_neighbors(&self, u: u32, mut f: impl FnMut(u32, f32)) {
        for &(v, w) in
            &self.adj[self.start[u as usize] as usize..self.start[u as usize + 1] as usize]
        {
            f(v, w);
        }
    }
}

fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

fn dist(a: Point, b: Point) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

/// Reflex corners of the region (region on the left of prev → v → next: a right turn).
fn reflex_corners(idx: &RegionIndex) -> Vec<[Point; 3]> {
    idx.corners()
        .iter()
        .filter(|[u, v, w]| {
            let l = dist(*u, *v) * dist(*v, *w);
            l > 0.0 && cross(*u, *v, *w) / l < -1e-9
        })
        .copied()
        .collect()
}

/// The line from corner `v` towards `x` is tangent at `v`: both ring neighbours of `v`
/// lie on one (closed) side of it.
fn tangent(corner: &[Point; 3], x: Point) -> bool {
    let [u, v, w] = *corner;
    let l = dist(v, x);
    if l < EPS_M {
        return false;
    }
    let c1 = cross(v, x, u) / l;
    let c2 = cross(v, x, w) / l;
    !((c1 > EPS_M && c2 < -EPS_M) || (c1 < -EPS_M && c2 > EPS_M))
}

impl VisGraph {
    pub(crate) fn build(idx: &RegionIndex, terminals: &[Point]) -> (Self, Vec<Point>) {
        let mut corners = reflex_corners(idx);
        // A corner coinciding with a terminal would be a duplicate node; drop it.
        corners.dedup_by(|a, b| a[1] == b[1]);
        let anchors: Vec<Point> = terminals
            .iter()
            .map(|&p| idx.clamp(p).unwrap_or(p))
            .collect();
        let nr = corners.len();
        let pos: Vec<Point> = corners
            .iter()
            .map(|c| c[1])
            .chain(anchors.iter().copied())
            .collect();
        let n = pos.len();
        // Edges u < v, found in parallel per u.
        let lists: Vec<Vec<(u32, f32)>> = (0..n)
            .into_par_iter()
            .map(|u| {
                let mut out = Vec::new();
                let pu = pos[u];
                for v in (u + 1)..n {
                    let pv = pos[v];
                    if u < nr && !tangent(&corners[u], pv) {
                        continue;
                    }
                    if v < nr && !tangent(&corners[v], pu) {
                        continue;
                    }
                    if idx.contains_segment(pu, pv) {
                        out.push((v as u32, dist(pu, pv) as f32));
                    }
                }
                out
            })
            .collect();
        let mut deg = vec![0u32; n];
        for (u, l) in lists.iter().enumerate() {
            deg[u] += l.len() as u32;
            for &(v, _) in l {
                deg[v as usize] += 1;
            }
        }
        let mut start = vec![0u32; n + 1];
        for u in 0..n {
            start[u + 1] = start[u] + deg[u];
        }
        let mut fill = start.clone();
        let mut adj = vec![(0u32, 0f32); start[n] as usize];
        for (u, l) in lists.iter().enumerate() {
            for &(v, w) in l {
                adj[fill[u] as usize] = (v, w);
                fill[u] += 1;
                adj[fill[v as usize] as usize] = (u as u32, w);
                fill[v as usize] += 1;
            }
        }
        tracing::debug!(
            reflex = nr,
            terminals = terminals.len(),
            edges = adj.len() / 2,
            "visibility graph"
        );
        (
            Self {
                pos,
                first_terminal: nr as u32,
                start,
                adj,
            },
            anchors,
        )
    }
}

impl TransitionCost for Visibility {
    fn name(&self) -> &'static str {
        "visibility"
    }

    fn prepare(
        &self,
        fs: &FreeSpace,
        departures: &[Pose],
        arrivals: &[Pose],
        progress: &ProgressBar,
    ) -> Result<Box<dyn TransitionTable>, TransitionError> {
        if fs.is_empty() {
            return Err(TransitionError::EmptyRegion);
        }
        let idx = RegionIndex::new(&fs.region);
        let terminals = Terminals::new(departures, arrivals);
        let (g, anchors) = VisGraph::build(&idx, &terminals.points);
        let matrix = graph::terminal_matrix(&g, progress);
        Ok(Box::new(GraphTable {
            graph: g,
            terminals,
            anchors,
            matrix,
            basis: LengthBasis::Exact,
            smoother: None,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transition::grid_astar::GridAstar;
    use geo::{LineString, Polygon};

    fn pose(x: f64, y: f64) -> Pose {
        Pose {
            pos: Point { x, y },
            heading_rad: None,
        }
    }

    #[test]
    fn exact_around_a_square_obstacle() {
        // 20 x 20, square hole [8, 12]², no clearance: the shortest path from (2, 10) to
        // (18, 10) goes over a corner pair: 2·hypot(6, 2) + 4.
        let ws = Polygon::new(
            LineString::from(vec![(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]),
            vec![LineString::from(vec![
                (8.0, 8.0),
                (8.0, 12.0),
                (12.0, 12.0),
                (12.0, 8.0),
            ])],
        );
        let fs = FreeSpace::with_clearance(&ws, 0.0);
        let pts = [pose(2.0, 10.0), pose(18.0, 10.0), pose(5.0, 15.0)];
        let t = Visibility
            .prepare(&fs, &pts, &pts, &ProgressBar::hidden())
            .unwrap();
        let want = 2.0 * 6.0f64.hypot(2.0) + 4.0;
        assert!((t.cost_m(0, 1).unwrap() - want).abs() < 1e-4);
        assert!((t.cost_m(0, 2).unwrap() - 3.0f64.hypot(5.0)).abs() < 1e-4);
        let r = t.route(0, 1).unwrap();
        assert_eq!(r.path.len(), 4);
        assert!(fs.contains_path(&r.path));
        assert!((r.length_m - want).abs() < 1e-4);
    }

    #[test]
    fn never_longer_than_grid_and_within_grid_error() {
        let ws = Polygon::new(
            LineString::from(vec![(0.0, 0.0), (30.0, 0.0), (30.0, 20.0), (0.0, 20.0)]),
            vec![
                LineString::from(vec![(5.0, 3.0), (9.0, 4.0), (7.0, 12.0)]),
                LineString::from(vec![(15.0, 8.0), (22.0, 8.0), (22.0, 16.0), (15.0, 14.0)]),
            ],
        );
        let fs = FreeSpace::with_clearance(&ws, 0.5);
        let pts: Vec<Pose> = [
            (1.0, 1.0),
            (28.0, 18.0),
            (12.0, 10.0),
            (25.0, 3.0),
            (3.0, 18.0),
        ]
        .iter()
        .map(|&(x, y)| pose(x, y))
        .collect();
        let vis = Visibility
            .prepare(&fs, &pts, &pts, &ProgressBar::hidden())
            .unwrap();
        let grid = GridAstar {
            resolution_m: 0.25,
            smooth: false,
        }
        .prepare(&fs, &pts, &pts, &ProgressBar::hidden())
        .unwrap();
        for i in 0..pts.len() {
            for j in 0..pts.len() {
                let (v, g) = (vis.cost_m(i, j).unwrap(), grid.cost_m(i, j).unwrap());
                assert!(v <= g + 1e-3, "{i}->{j}: vis {v} grid {g}");
                assert!(g <= v * 1.0824 + 0.5, "{i}->{j}: vis {v} grid {g}");
                let r = vis.route(i, j).unwrap();
                assert!(fs.contains_path(&r.path));
                assert!((r.length_m - v).abs() < 1e-3);
            }
        }
    }
}
