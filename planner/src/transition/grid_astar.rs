//! `grid-astar`, the paper's method (Algorithms 1 and 2, Fig. 7): a uniform 8-connected
//! grid over the free region, sweep endpoints added and linked to their visible
//! neighbours, transition cost = length of the shortest grid path.
//!
//! Instead of Algorithm 2's (2|R|)² independent A* runs, one Dijkstra from each distinct
//! endpoint (there are only 2|R|: the end of R¹ is the start of R²) yields a whole row of
//! the matrix; rows run in parallel. Geometry is produced only for the transitions the
//! tour uses (A* again), optionally string-pulled.
//!
//! At survey scale (more than [`graph::DENSE_MAX_TERMINALS`] endpoints) the table is a
//! [`graph::SparseTable`]: exact costs between near endpoints only, straight lines where
//! the segment lies in free water (no search), bounded searches elsewhere, far pairs on
//! demand.

use super::graph::{self, Graph, GraphTable, Terminals};
use super::region::{EPS_M, RegionIndex};
use super::{LengthBasis, Pose, TransitionCost, TransitionError, TransitionTable};
use crate::freespace::FreeSpace;
use crate::types::Point;
use indicatif::ProgressBar;
use std::collections::HashMap;

/// The grid strategy's parameters.
#[derive(Debug, Clone, Copy)]
pub struct GridAstar {
    /// Grid spacing, metres (the paper uses 0.5 m and 0.6 m).
    pub resolution_m: f64,
    /// String-pull the used paths (shorter, still in free space); the cost matrix stays
    /// the grid's either way.
    pub smooth: bool,
}

/// Largest grid accepted (nodes); beyond this the resolution is too fine for the area.
/// 64 M: a 10 km² survey at 0.5 m (40 M nodes) with room; one byte of edge flags a node
/// and a transient inside mask of as much, the searches' state in maps of what they touch.
pub const MAX_GRID_NODES: usize = 64_000_000;

// Edge bits stored at node (i, j): to (i+1, j), (i, j+1), (i+1, j+1), (i+1, j-1).
const E: u8 = 1;
const N: u8 = 2;
const NE: u8 = 4;
const SE: u8 = 8;
/// Node has links to terminals (look them up in `links`).
const LINKED: u8 = 16;

/// The grid graph: nodes `0..nx*ny` are grid points, then the terminals.
pub(crate) struct Grid {
    x0: f64,
    y0: f64,
    h: f64,
    nx: usize,
    ny: usize,
    flags: Vec<u8>,
    terminals: Vec<Point>,
    /// Extra undirected edges (terminal links), by node.
    links: HashMap<u32, Vec<(u32, f32)>>,
}

impl Grid {
    fn node(&self, i: usize, j: usize) -> u32 {
        (j * self.nx + i) as u32
    }

    fn grid_pos(&self, i: usize, j: usize) -> Point {
        Point {
            x: self.x0 + i as f64 * self.h,
            y: self.y0 + j as f64 * self.h,
        }
    }

    /// Builds the grid over `idx`'s region and links `terminals` into it.
    pub(crate) fn build(
        idx: &RegionIndex,
        h: f64,
        terminals: &[Point],
    ) -> Result<(Self, Vec<Point>), TransitionError> {
        let (mut minx, mut miny, mut maxx, mut maxy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for e in idx.edges() {
            minx = minx.min(e[0].x);
            miny = miny.min(e[0].y);
            maxx = maxx.max(e[0].x);
            maxy = maxy.max(e[0].y);
        }
        // Globally aligned lattice (multiples of h), so the grid does not shift with the
        // region's extent.
        let x0 = (minx / h).floor() * h;
        let y0 = (miny / h).floor() * h;
        let nx = ((maxx - x0) / h).floor() as usize + 2;
        let ny = ((maxy - y0) / h).floor() as usize + 2;
        if nx.saturating_mul(ny) > MAX_GRID_NODES {
            return Err(TransitionError::GridTooLarge {
                nodes: nx.saturating_mul(ny),
                resolution_m: h,
            });
        }
        let mut g = Grid {
            x0,
            y0,
            h,
            nx,
            ny,
            flags: vec![0; nx * ny],
            terminals: terminals.to_vec(),
            links: HashMap::new(),
        };
        // Inside test per row by scanline crossings (even-odd over all rings).
        let mut inside = vec![false; nx * ny];
        let mut xs: Vec<f64> = Vec::new();
        for j in 0..ny {
            let y = y0 + j as f64 * h;
            xs.clear();
            for &[a, b] in idx.edges() {
                if (a.y > y) != (b.y > y) {
                    xs.push(a.x + (y - a.y) * (b.x - a.x) / (b.y - a.y));
                }
            }
            xs.sort_by(f64::total_cmp);
            for pair in xs.chunks_exact(2) {
                let i0 = ((pair[0] - x0) / h).ceil().max(0.0) as usize;
                let i1 = (((pair[1] - x0) / h).floor().max(-1.0) + 1.0) as usize;
                for i in i0..i1.min(nx) {
                    inside[j * nx + i] = true;
                }
            }
        }
        for j in 0..ny {
            for i in 0..nx {
                if !inside[j * nx + i] {
                    continue;
                }
                let mut f = 0;
                if i + 1 < nx && inside[j * nx + i + 1] {
                    f |= E;
                }
                if j + 1 < ny && inside[(j + 1) * nx + i] {
                    f |= N;
                }
                if i + 1 < nx && j + 1 < ny && inside[(j + 1) * nx + i + 1] {
                    f |= NE;
                }
                if i + 1 < nx && j > 0 && inside[(j - 1) * nx + i + 1] {
                    f |= SE;
                }
                g.flags[j * nx + i] = f;
            }
        }
        // Cut every grid edge that meets a ring edge (touching included: conservative).
        for &[a, b] in idx.edges() {
            let ci0 = ((a.x.min(b.x) - x0) / h).floor() as isize - 1;
            let ci1 = ((a.x.max(b.x) - x0) / h).floor() as isize + 1;
            let cj0 = ((a.y.min(b.y) - y0) / h).floor() as isize - 1;
            let cj1 = ((a.y.max(b.y) - y0) / h).floor() as isize + 1;
            for j in cj0.max(0)..=cj1.min(ny as isize - 1) {
                for i in ci0.max(0)..=ci1.min(nx as isize - 1) {
                    let (i, j) = (i as usize, j as usize);
                    let k = j * nx + i;
                    let f = g.flags[k];
                    if f == 0 {
                        continue;
                    }
                    let p = g.grid_pos(i, j);
                    let mut cut = 0;
                    for (bit, di, dj) in [(E, 1, 0), (N, 0, 1), (NE, 1, 1), (SE, 1, -1)] {
                        if f & bit != 0 {
                            let q = g.grid_pos(i + di, (j as isize + dj) as usize);
                            if segments_meet(p, q, a, b) {
                                cut |= bit;
                            }
                        }
                    }
                    g.flags[k] &= !cut;
                }
            }
        }
        // Link each terminal to the visible grid points around it (growing the window
        // if none is visible, e.g. in a passage narrower than the grid), and to nearby
        // terminals.
        let t0 = (nx * ny) as u32;
        let mut anchors = Vec::with_capacity(terminals.len());
        let mut bucket: HashMap<(i64, i64), Vec<u32>> = HashMap::new();
        for (t, &p) in terminals.iter().enumerate() {
            let anchor = idx.clamp(p).unwrap_or(p);
            anchors.push(anchor);
            bucket
                .entry((
                    ((anchor.x - x0) / h).floor() as i64,
                    ((anchor.y - y0) / h).floor() as i64,
                ))
                .or_default()
                .push(t as u32);
        }
        let mut extra: Vec<(u32, u32, f32)> = Vec::new();
        for (t, &a) in anchors.iter().enumerate() {
            let ci = ((a.x - x0) / h).floor() as isize;
            let cj = ((a.y - y0) / h).floor() as isize;
            for r in [2isize, 4, 8] {
                let mut found = false;
                for j in (cj - r + 1).max(0)..=(cj + r).min(ny as isize - 1) {
                    for i in (ci - r + 1).max(0)..=(ci + r).min(nx as isize - 1) {
                        let (i, j) = (i as usize, j as usize);
                        if !inside[j * nx + i] {
                            continue;
                        }
                        let q = g.grid_pos(i, j);
                        if idx.contains_segment(a, q) {
                            extra.push((t0 + t as u32, g.node(i, j), dist(a, q) as f32));
                            found = true;
                        }
                    }
                }
                if found {
                    break;
                }
            }
            for dj in -2..=2 {
                for di in -2..=2 {
                    if let Some(others) = bucket.get(&(ci as i64 + di, cj as i64 + dj)) {
                        for &u in others {
                            if (u as usize) > t && dist(a, anchors[u as usize]) <= 2.0 * h {
                                let b = anchors[u as usize];
                                if idx.contains_segment(a, b) {
                                    extra.push((t0 + t as u32, t0 + u, dist(a, b) as f32));
                                }
                            }
                        }
                    }
                }
            }
        }
        for (u, v, w) in extra {
            g.links.entry(u).or_default().push((v, w));
            g.links.entry(v).or_default().push((u, w));
            for x in [u, v] {
                if x < t0 {
                    g.flags[x as usize] |= LINKED;
                }
            }
        }
        Ok((g, anchors))
    }

    /// Grid points and their enabled edges, for pictures and tests.
    #[cfg(test)]
    pub(crate) fn edges(&self) -> Vec<(Point, Point)> {
        let mut out = Vec::new();
        for u in 0..(self.nx * self.ny) as u32 {
            self.for_neighbors(u, |v, _| {
                if v > u {
                    out.push((self.pos(u), self.pos(v)));
                }
            });
        }
        out
    }
}

fn dist(a: Point, b: Point) -> f64 {
    ((a.x - b.x).powi(2) + (a.y - b.y).powi(2)).sqrt()
}

fn orient(a: Point, b: Point, c: Point) -> f64 {
    (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x)
}

/// Closed segments `p`–`q` and `a`–`b` share a point (within [`EPS_M`]).
fn segments_meet(p: Point, q: Point, a: Point, b: Point) -> bool {
    let near =
        |x: Point, s: Point, t: Point| dist(x, super::region::closest_on_segment(x, s, t)) <= EPS_M;
    let (o1, o2) = (orient(p, q, a), orient(p, q, b));
    let (o3, o4) = (orient(a, b, p), orient(a, b, q));
    if ((o1 > 0.0 && o2 < 0.0) || (o1 < 0.0 && o2 > 0.0))
        && ((o3 > 0.0 && o4 < 0.0) || (o3 < 0.0 && o4 > 0.0))
    {
        return true;
    }
    near(a, p, q) || near(b, p, q) || near(p, a, b) || near(q, a, b)
}

impl Graph for Grid {
    fn num_nodes(&self) -> usize {
        self.nx * self.ny + self.terminals.len()
    }
    fn first_terminal(&self) -> u32 {
        (self.nx * self.ny) as u32
    }
    fn num_terminals(&self) -> usize {
        self.terminals.len()
    }
    fn pos(&self, u: u32) -> Point {
        let n = self.nx * self.ny;
        if (u as usize) < n {
            let (i, j) = (u as usize % self.nx, u as usize / self.nx);
            self.grid_pos(i, j)
        } else {
            self.terminals[u as usize - n]
        }
    }
    #[inline]
    fn for_neighbors(&self, u: u32, mut f: impl FnMut(u32, f32)) {
        let n = self.nx * self.ny;
        let h = self.h as f32;
        let hd = h * std::f32::consts::SQRT_2;
        if (u as usize) < n {
            let k = u as usize;
            let nx = self.nx;
            let (i, j) = (k % nx, k / nx);
            let fl = self.flags[k];
            if fl & E != 0 {
                f(u + 1, h);
            }
            if fl & N != 0 {
                f(u + nx as u32, h);
            }
            if fl & NE != 0 {
                f(u + nx as u32 + 1, hd);
            }
            if fl & SE != 0 {
                f(u - nx as u32 + 1, hd);
            }
            if i > 0 && self.flags[k - 1] & E != 0 {
                f(u - 1, h);
            }
            if j > 0 && self.flags[k - nx] & N != 0 {
                f(u - nx as u32, h);
            }
            if i > 0 && j > 0 && self.flags[k - nx - 1] & NE != 0 {
                f(u - nx as u32 - 1, hd);
            }
            if i > 0 && j + 1 < self.ny && self.flags[k + nx - 1] & SE != 0 {
                f(u + nx as u32 - 1, hd);
            }
            if fl & LINKED == 0 {
                return;
            }
        }
        if let Some(l) = self.links.get(&u) {
            for &(v, w) in l {
                f(v, w);
            }
        }
    }
}

impl TransitionCost for GridAstar {
    fn name(&self) -> &'static str {
        "grid-astar"
    }

    fn prepare(
        &self,
        fs: &FreeSpace,
        departures: &[Pose],
        arrivals: &[Pose],
        progress: &ProgressBar,
    ) -> Result<Box<dyn TransitionTable>, TransitionError> {
        if !(self.resolution_m.is_finite() && self.resolution_m > 0.0) {
            return Err(TransitionError::BadParameter(format!(
                "grid resolution must be a positive number of metres, got {}",
                self.resolution_m
            )));
        }
        if fs.is_empty() {
            return Err(TransitionError::EmptyRegion);
        }
        let idx = RegionIndex::new(&fs.region);
        let terminals = Terminals::new(departures, arrivals);
        let (grid, anchors) = Grid::build(&idx, self.resolution_m, &terminals.points)?;
        tracing::debug!(
            nodes = grid.nx * grid.ny,
            terminals = terminals.points.len(),
            "grid built"
        );
        let basis = if self.smooth {
            LengthBasis::Smoothed
        } else {
            LengthBasis::Grid
        };
        if terminals.points.len() > graph::DENSE_MAX_TERMINALS {
            // Survey scale: near pairs only (straight where free), far pairs on demand.
            return Ok(Box::new(graph::SparseTable::new(
                grid,
                terminals,
                anchors,
                idx,
                self.smooth,
                basis,
                progress,
            )));
        }
        let matrix = graph::terminal_matrix(&grid, progress);
        Ok(Box::new(GraphTable {
            graph: grid,
            terminals,
            anchors,
            matrix,
            basis,
            smoother: self.smooth.then_some(idx),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::transition::ArcCost;
    use geo::{LineString, Polygon};

    fn c(x: f64, y: f64) -> Point {
        Point { x, y }
    }

    fn pose(x: f64, y: f64) -> Pose {
        Pose {
            pos: c(x, y),
            heading_rad: None,
        }
    }

    fn wall_workspace() -> Polygon<f64> {
        // 20 x 10 with a wall from the bottom up to y = 7 at x in [9, 11].
        Polygon::new(
            LineString::from(vec![(0.0, 0.0), (20.0, 0.0), (20.0, 10.0), (0.0, 10.0)]),
            vec![LineString::from(vec![
                (9.0, 0.5),
                (9.0, 7.0),
                (11.0, 7.0),
                (11.0, 0.5),
            ])],
        )
    }

    #[test]
    fn grid_edges_stay_in_free_space() {
        let fs = FreeSpace::with_clearance(&wall_workspace(), 0.5);
        let idx = RegionIndex::new(&fs.region);
        let (g, _) = Grid::build(&idx, 0.5, &[]).unwrap();
        let edges = g.edges();
        assert!(edges.len() > 1000);
        for (a, b) in edges {
            assert!(fs.contains_segment(a, b), "{a:?}-{b:?}");
        }
    }

    #[test]
    fn detours_around_the_wall_and_is_close_to_euclidean_in_the_open() {
        let fs = FreeSpace::with_clearance(&wall_workspace(), 0.5);
        let pts = [
            pose(2.0, 2.0),
            pose(18.0, 2.0),
            pose(2.0, 9.0),
            pose(6.0, 9.0),
        ];
        for smooth in [false, true] {
            let s = GridAstar {
                resolution_m: 0.5,
                smooth,
            };
            let t = s.prepare(&fs, &pts, &pts, &ProgressBar::hidden()).unwrap();
            // Around the wall: over y = 7 + 0.5 clearance.
            let direct = 16.0;
            let around = 2.0 * ((7.0f64 - 2.0 + 0.5).hypot(7.0 - 0.5)) + 2.0 + 1.0;
            let d = t.cost_m(0, 1).unwrap();
            assert!(d > direct + 2.0 && d < around * 1.09, "{d}");
            // In the open: within the 8-connected grid's 1/cos(22.5°) of the straight line.
            let open = t.cost_m(2, 3).unwrap();
            assert!((4.0..=4.0 * 1.0824 + 1e-3).contains(&open), "{open}");
            // Symmetric, zero on the diagonal.
            assert_eq!(t.cost_m(0, 1), t.cost_m(1, 0));
            assert_eq!(t.cost_m(2, 2), Some(0.0));
            let r = t.route(0, 1).unwrap();
            assert!(fs.contains_path(&r.path));
            assert_eq!(r.path[0], pts[0].pos);
            assert_eq!(*r.path.last().unwrap(), pts[1].pos);
            if smooth {
                assert!(r.length_m <= d + 1e-6);
            } else {
                assert!((r.length_m - d).abs() < 1e-3, "{} vs {d}", r.length_m);
            }
        }
    }

    /// Above [`graph::DENSE_MAX_TERMINALS`] the table is sparse: near costs are exact
    /// (straight where free, else no shorter than the straight line and no longer than
    /// the dense grid's), far ones are lower bounds made exact on demand, and every route
    /// lies in free water and is no longer than its cost.
    #[test]
    fn sparse_tables_agree_with_the_dense_grid_and_stay_in_free_water() {
        use rand::{Rng, SeedableRng};
        let fs = FreeSpace::with_clearance(&wall_workspace(), 0.5);
        let idx = RegionIndex::new(&fs.region);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let mut pts = Vec::new();
        while pts.len() < graph::DENSE_MAX_TERMINALS + 50 {
            let p = c(rng.gen_range(0.0..20.0), rng.gen_range(0.0..10.0));
            if idx.contains_point(p) {
                pts.push(pose(p.x, p.y));
            }
        }
        let s = GridAstar {
            resolution_m: 0.5,
            smooth: true,
        };
        let t = s.prepare(&fs, &pts, &pts, &ProgressBar::hidden()).unwrap();
        assert!(t.is_sparse());
        let (grid, _) =
            Grid::build(&idx, 0.5, &pts.iter().map(|p| p.pos).collect::<Vec<_>>()).unwrap();
        let dense = graph::terminal_matrix(&grid, &ProgressBar::hidden());
        let n = pts.len();
        let near = t.near_costs();
        assert!(near.len() >= n * graph::NEAR_TERMINALS && near.len() < n * n / 10);
        let mut seen_far = 0;
        for k in 0..2000 {
            let (i, j) = if k < near.len().min(1000) {
                (near[k * 7 % near.len()].0, near[k * 7 % near.len()].1)
            } else {
                (rng.gen_range(0..n), rng.gen_range(0..n))
            };
            let straight = (pts[i].pos.x - pts[j].pos.x).hypot(pts[i].pos.y - pts[j].pos.y);
            let exact = t.cost_m(i, j).unwrap();
            match t.known_cost_m(i, j) {
                ArcCost::Exact(c) => assert_eq!(c, Some(exact)),
                ArcCost::LowerBound(b) => {
                    seen_far += 1;
                    assert!(b <= exact + 1e-4 && b == t.lower_bound_m(i, j));
                }
            }
            assert_eq!(t.exact_costs_m(&[(i, j)]), vec![Some(exact)]);
            assert!(exact + 1e-4 >= straight && exact <= dense[i * n + j] + 1e-3);
            let r = t.route(i, j).unwrap();
            assert!(fs.contains_path(&r.path), "{i}->{j}");
            assert!(r.length_m <= exact + 1e-3, "{} > {exact}", r.length_m);
        }
        assert!(seen_far > 100);
    }

    #[test]
    fn disconnected_components_are_unreachable() {
        // Two rooms joined by a 0.6 m gap: closed once shrunk by 0.5 m.
        let ws = Polygon::new(
            LineString::from(vec![
                (0.0, 0.0),
                (10.0, 0.0),
                (10.0, 4.7),
                (11.0, 4.7),
                (11.0, 0.0),
                (21.0, 0.0),
                (21.0, 10.0),
                (11.0, 10.0),
                (11.0, 5.3),
                (10.0, 5.3),
                (10.0, 10.0),
                (0.0, 10.0),
            ]),
            vec![],
        );
        let fs = FreeSpace::with_clearance(&ws, 0.5);
        let pts = [pose(2.0, 2.0), pose(19.0, 2.0)];
        let s = GridAstar {
            resolution_m: 0.5,
            smooth: true,
        };
        let t = s.prepare(&fs, &pts, &pts, &ProgressBar::hidden()).unwrap();
        assert_eq!(t.cost_m(0, 1), None);
        assert!(t.route(0, 1).is_none());
    }
}
