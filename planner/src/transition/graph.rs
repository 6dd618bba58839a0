//! Shortest paths on the strategies' graphs: one-to-all Dijkstra for the cost matrix
//! (one search per distinct sweep endpoint, in parallel), A* for the few transitions the
//! tour uses; at survey scale a sparse table of near pairs ([`SparseTable`]).

use super::{ArcCost, LengthBasis, Pose, Transition, TransitionTable};
use crate::types::Point;
use indicatif::ProgressBar;
use rayon::prelude::*;
use std::cmp::Reverse;
use std::collections::{BinaryHeap, HashMap};

/// A weighted undirected graph whose last `num_terminals` nodes are the terminals
/// (distinct transition end points).
pub(crate) trait Graph: Sync {
    fn num_nodes(&self) -> usize;
    fn first_terminal(&self) -> u32;
    fn num_terminals(&self) -> usize;
    fn pos(&self, u: u32) -> Point;
    fn for_neighbors(&self, u: u32, f: impl FnMut(u32, f32));
}

/// Heap entry: distance bits (non-negative f32 order like their bits) above the node id.
fn key(d: f32, u: u32) -> Reverse<u64> {
    Reverse(((d.to_bits() as u64) << 32) | u as u64)
}

fn unkey(k: Reverse<u64>) -> (f32, u32) {
    (f32::from_bits((k.0 >> 32) as u32), k.0 as u32)
}

/// Distances from terminal `src` to every terminal (`f32::INFINITY` if unreachable);
/// stops once all terminals are settled.
fn one_to_terminals<G: Graph>(g: &G, src: u32, dist: &mut Vec<f32>, out: &mut [f32]) {
    dist.clear();
    dist.resize(g.num_nodes(), f32::INFINITY);
    out.fill(f32::INFINITY);
    let t0 = g.first_terminal();
    let mut left = g.num_terminals();
    let mut heap = BinaryHeap::new();
    dist[src as usize] = 0.0;
    heap.push(key(0.0, src));
    while let Some(k) = heap.pop() {
        let (d, u) = unkey(k);
        if d > dist[u as usize] {
            continue;
        }
        if u >= t0 && out[(u - t0) as usize].is_infinite() {
            out[(u - t0) as usize] = d;
            left -= 1;
            if left == 0 {
                break;
            }
        }
        g.for_neighbors(u, |v, w| {
            let nd = d + w;
            if nd < dist[v as usize] {
                dist[v as usize] = nd;
                heap.push(key(nd, v));
            }
        });
    }
}

/// The terminal-to-terminal distance matrix (row-major, `f64::INFINITY` if
/// unreachable), one Dijkstra per terminal, in parallel.
pub(crate) fn terminal_matrix<G: Graph>(g: &G, progress: &ProgressBar) -> Vec<f64> {
    let t = g.num_terminals();
    let t0 = g.first_terminal();
    progress.set_length(t as u64);
    let rows: Vec<Vec<f32>> = (0..t as u32)
        .into_par_iter()
        .map_init(Vec::new, |dist, i| {
            let mut out = vec![f32::INFINITY; t];
            one_to_terminals(g, t0 + i, dist, &mut out);
            progress.inc(1);
            out
        })
        .collect();
    // Symmetrise against f32 rounding so that d(a, b) == d(b, a) exactly.
    let mut m = vec![f64::INFINITY; t * t];
    for i in 0..t {
        for j in 0..t {
            let d = rows[i][j].min(rows[j][i]);
            m[i * t + j] = d as f64;
        }
    }
    m
}

/// A* from node `src` to node `dst` with the Euclidean heuristic (admissible: every edge
/// weighs at least its straight length). Returns the node sequence.
pub(crate) fn astar<G: Graph>(g: &G, src: u32, dst: u32) -> Option<Vec<u32>> {
    astar_cost(g, src, dst).map(|(p, _)| p)
}

/// [`astar`] with the path's length in the graph.
pub(crate) fn astar_cost<G: Graph>(g: &G, src: u32, dst: u32) -> Option<(Vec<u32>, f32)> {
    let goal = g.pos(dst);
    let h = |u: u32| {
        let p = g.pos(u);
        (((p.x - goal.x).powi(2) + (p.y - goal.y).powi(2)).sqrt() as f32) * 0.9999
    };
    // Node → (cost so far, parent, settled). A map, not an array over the grid: a search
    // touches a small part of a survey's millions of nodes, and the lazy GTSP runs many.
    let mut gs: HashMap<u32, (f32, u32, bool), NodeHash> = HashMap::default();
    let mut heap = BinaryHeap::new();
    gs.insert(src, (0.0, u32::MAX, false));
    heap.push(key(h(src), src));
    while let Some(k) = heap.pop() {
        let (_, u) = unkey(k);
        let du = match gs.get_mut(&u) {
            Some(e) if !e.2 => {
                e.2 = true;
                e.0
            }
            _ => continue,
        };
        if u == dst {
            let mut path = vec![dst];
            let mut c = dst;
            while let Some(&(_, p, _)) = gs.get(&c) {
                if p == u32::MAX {
                    break;
                }
                path.push(p);
                c = p;
            }
            path.reverse();
            return Some((path, du));
        }
        g.for_neighbors(u, |v, w| {
            let nd = du + w;
            match gs.get_mut(&v) {
                Some(e) if e.2 || nd >= e.0 => {}
                Some(e) => {
                    *e = (nd, u, false);
                    heap.push(key(nd + h(v), v));
                }
                None => {
                    gs.insert(v, (nd, u, false));
                    heap.push(key(nd + h(v), v));
                }
            }
        });
    }
    None
}

/// A multiplicative hash of node ids for the searches' maps (Fibonacci hashing, as
/// rustc's FxHash): node ids are not adversarial, and SipHash cost a third of a search.
#[derive(Default, Clone, Copy)]
pub(crate) struct NodeHash;

impl std::hash::BuildHasher for NodeHash {
    type Hasher = NodeHasher;
    fn build_hasher(&self) -> NodeHasher {
        NodeHasher(0)
    }
}

/// The hasher of [`NodeHash`].
pub(crate) struct NodeHasher(u64);

impl std::hash::Hasher for NodeHasher {
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0.rotate_left(5) ^ b as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
        }
    }
    fn write_u32(&mut self, i: u32) {
        self.0 = (self.0.rotate_left(5) ^ i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

/// Maps transition poses to distinct points (terminals): end of R¹ and start of R² are
/// the same point, so 2|R| directed sweeps share |R|·2 points, not 4|R|.
#[derive(Debug, Clone)]
pub(crate) struct Terminals {
    pub points: Vec<Point>,
    pub of_departure: Vec<u32>,
    pub of_arrival: Vec<u32>,
}

impl Terminals {
    pub fn new(departures: &[Pose], arrivals: &[Pose]) -> Self {
        let mut ids: HashMap<(u64, u64), u32> = HashMap::new();
        let mut points = Vec::new();
        let mut id = |p: Point| {
            *ids.entry((p.x.to_bits(), p.y.to_bits()))
                .or_insert_with(|| {
                    points.push(p);
                    (points.len() - 1) as u32
                })
        };
        let of_departure = departures.iter().map(|q| id(q.pos)).collect();
        let of_arrival = arrivals.iter().map(|q| id(q.pos)).collect();
        Self {
            points,
            of_departure,
            of_arrival,
        }
    }
}

/// Path length of a polyline, metres.
pub(crate) fn polyline_length_m(path: &[Point]) -> f64 {
    path.windows(2)
        .map(|w| ((w[1].x - w[0].x).powi(2) + (w[1].y - w[0].y).powi(2)).sqrt())
        .sum()
}

/// A terminal-to-terminal table over a graph: costs from the matrix, routes by A*,
/// optionally string-pulled through the free region.
pub(crate) struct GraphTable<G: Graph + Send> {
    pub graph: G,
    pub terminals: Terminals,
    /// Where each terminal joins the graph (itself, or the nearest region point when it
    /// lies just outside): routes start and end with the terminal itself.
    pub anchors: Vec<Point>,
    pub matrix: Vec<f64>,
    pub basis: LengthBasis,
    pub smoother: Option<super::region::RegionIndex>,
}

impl<G: Graph + Send> TransitionTable for GraphTable<G> {
    fn cost_m(&self, dep: usize, arr: usize) -> Option<f64> {
        let t = self.terminals.points.len();
        let (i, j) = (
            self.terminals.of_departure[dep] as usize,
            self.terminals.of_arrival[arr] as usize,
        );
        let d = self.matrix[i * t + j];
        d.is_finite().then_some(d)
    }

    fn route(&self, dep: usize, arr: usize) -> Option<Transition> {
        let (i, j) = (
            self.terminals.of_departure[dep],
            self.terminals.of_arrival[arr],
        );
        let (a, b) = (
            self.terminals.points[i as usize],
            self.terminals.points[j as usize],
        );
        if i == j {
            return Some(Transition {
                path: vec![a, b],
                length_m: 0.0,
            });
        }
        let t0 = self.graph.first_terminal();
        let nodes = astar(&self.graph, t0 + i, t0 + j)?;
        let mut path: Vec<Point> = Vec::with_capacity(nodes.len() + 2);
        path.push(a);
        for (k, &u) in nodes.iter().enumerate() {
            let p = if k == 0 {
                self.anchors[i as usize]
            } else if k == nodes.len() - 1 {
                self.anchors[j as usize]
            } else {
                self.graph.pos(u)
            };
            if path.last() != Some(&p) {
                path.push(p);
            }
        }
        if path.last() != Some(&b) {
            path.push(b);
        }
        if let Some(idx) = &self.smoother {
            path = string_pull(idx, &path);
        }
        let length_m = polyline_length_m(&path);
        Some(Transition { path, length_m })
    }

    fn length_basis(&self) -> LengthBasis {
        self.basis
    }
}

/// Greedy string pulling: drop every waypoint whose neighbours see each other through
/// the free region. Never longer than the input (triangle inequality), never outside.
pub(crate) fn string_pull(idx: &super::region::RegionIndex, path: &[Point]) -> Vec<Point> {
    if path.len() <= 2 {
        return path.to_vec();
    }
    let mut out = vec![path[0]];
    let mut anchor = path[0];
    for k in 2..path.len() {
        if !idx.contains_segment(anchor, path[k]) {
            anchor = path[k - 1];
            out.push(anchor);
        }
    }
    out.push(*path.last().unwrap());
    out
}

/// Above this many terminals (distinct transition end points) a [`GraphTable`]'s
/// all-pairs matrix gives way to a [`SparseTable`]: a survey-scale plan has thousands of
/// terminals and a grid of millions of nodes, where one full search per terminal costs
/// minutes while the tour only ever uses transitions to near terminals.
pub const DENSE_MAX_TERMINALS: usize = 400;

/// How many nearest terminals (by straight-line distance) get an exact cost up front in a
/// [`SparseTable`]; the tour's moves look at near clusters only, and the few far
/// transitions it uses are made exact lazily.
pub const NEAR_TERMINALS: usize = 16;

/// A terminal-to-terminal table for many terminals: exact costs only between each terminal
/// and its [`NEAR_TERMINALS`] nearest ones, the rest computed on demand.
///
/// Where the straight segment between two terminals lies in the free region (most near
/// pairs in open water) it is the shortest path, and the cost is its length; no search is
/// needed. The other near pairs (around islands and shore bends) get their graph distance
/// from one bounded Dijkstra per terminal, which stops once its partners are settled. Far
/// pairs report the straight-line distance as a lower bound ([`ArcCost::LowerBound`]);
/// [`TransitionTable::exact_costs_m`] makes them exact (straight when free, else A*).
pub(crate) struct SparseTable<G: Graph + Send> {
    pub graph: G,
    pub terminals: Terminals,
    pub anchors: Vec<Point>,
    /// Free region, for straight-line tests (and string pulling when `smooth`).
    pub region: super::region::RegionIndex,
    pub smooth: bool,
    pub basis: LengthBasis,
    /// Exact costs of the near pairs, by unordered terminal pair `(min, max)`;
    /// `f32::INFINITY` when no path exists.
    pub near: HashMap<(u32, u32), f32>,
    /// Departures and arrivals at each terminal (CSR would do; lists are short).
    pub deps_at: Vec<Vec<u32>>,
    pub arrs_at: Vec<Vec<u32>>,
}

/// Every terminal's `k` nearest other terminals by distance between anchors, by a bucket
/// grid; ties broken by index, so the result is deterministic.
fn nearest_terminals(points: &[Point], k: usize) -> Vec<Vec<u32>> {
    let n = points.len();
    if n == 0 {
        return Vec::new();
    }
    let (mut minx, mut miny, mut maxx, mut maxy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
    for p in points {
        minx = minx.min(p.x);
        miny = miny.min(p.y);
        maxx = maxx.max(p.x);
        maxy = maxy.max(p.y);
    }
    let area = ((maxx - minx) * (maxy - miny)).max(1.0);
    // About k terminals per bucket on average.
    let cell = (area * k as f64 / n as f64).sqrt().max(1e-3);
    let nx = ((maxx - minx) / cell) as usize + 1;
    let ny = ((maxy - miny) / cell) as usize + 1;
    let cell_of = |p: Point| {
        (
            (((p.x - minx) / cell) as usize).min(nx - 1),
            (((p.y - miny) / cell) as usize).min(ny - 1),
        )
    };
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
    for (i, &p) in points.iter().enumerate() {
        let (cx, cy) = cell_of(p);
        buckets[cy * nx + cx].push(i as u32);
    }
    (0..n)
        .into_par_iter()
        .map(|i| {
            let p = points[i];
            let (cx, cy) = cell_of(p);
            let mut found: Vec<(f64, u32)> = Vec::new();
            let mut r = 0usize;
            loop {
                // Ring r around (cx, cy).
                let (x0, x1) = (cx.saturating_sub(r), (cx + r).min(nx - 1));
                let (y0, y1) = (cy.saturating_sub(r), (cy + r).min(ny - 1));
                for y in y0..=y1 {
                    for x in x0..=x1 {
                        let on_ring = x + r == cx || x == cx + r || y + r == cy || y == cy + r;
                        if !on_ring {
                            continue;
                        }
                        for &j in &buckets[y * nx + x] {
                            if j as usize != i {
                                let q = points[j as usize];
                                found.push(((p.x - q.x).hypot(p.y - q.y), j));
                            }
                        }
                    }
                }
                found.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
                // Everything within r cells is seen: the k-th is final once it is closer.
                let covered = r as f64 * cell;
                let whole = x0 == 0 && y0 == 0 && x1 == nx - 1 && y1 == ny - 1;
                if whole || (found.len() >= k && found[k - 1].0 <= covered) {
                    break;
                }
                r += 1;
            }
            found.truncate(k);
            found.into_iter().map(|(_, j)| j).collect()
        })
        .collect()
}

/// Graph distances from terminal `src` to the terminals `targets` (`f32::INFINITY` for
/// those not settled before the search passes `radius_m`). The distances live in a map
/// of the nodes touched (cleared after), not an array over the grid: a survey's grid has
/// tens of millions of nodes, and an array per search thread was most of a 4 km² plan's
/// memory, while a bounded search touches a few thousand.
fn bounded_to_terminals<G: Graph>(
    g: &G,
    src: u32,
    targets: &[u32],
    radius_m: f32,
    dist: &mut HashMap<u32, f32, NodeHash>,
) -> Vec<f32> {
    dist.clear();
    let mut out = vec![f32::INFINITY; targets.len()];
    let mut left = targets.len();
    let mut heap = BinaryHeap::new();
    dist.insert(src, 0.0);
    heap.push(key(0.0, src));
    while let Some(k) = heap.pop() {
        let (d, u) = unkey(k);
        if dist.get(&u).is_some_and(|&x| d > x) {
            continue;
        }
        if d > radius_m {
            break;
        }
        if u >= g.first_terminal() {
            for (t, &x) in targets.iter().enumerate() {
                if x == u && out[t].is_infinite() {
                    out[t] = d;
                    left -= 1;
                }
            }
            if left == 0 {
                break;
            }
        }
        g.for_neighbors(u, |v, w| {
            let nd = d + w;
            let e = dist.entry(v).or_insert(f32::INFINITY);
            if nd < *e {
                *e = nd;
                heap.push(key(nd, v));
            }
        });
    }
    dist.clear();
    out
}

impl<G: Graph + Send> SparseTable<G> {
    /// Builds the near costs: straight lines where free, else one bounded search per
    /// terminal (in parallel) over the pairs it owns (the smaller index of each).
    pub fn new(
        graph: G,
        terminals: Terminals,
        anchors: Vec<Point>,
        region: super::region::RegionIndex,
        smooth: bool,
        basis: LengthBasis,
        progress: &ProgressBar,
    ) -> Self {
        let t = terminals.points.len();
        let knn = nearest_terminals(&anchors, NEAR_TERMINALS);
        // Unordered near pairs, each owned by its smaller terminal.
        let mut owned: Vec<Vec<u32>> = vec![Vec::new(); t];
        for (i, list) in knn.iter().enumerate() {
            for &j in list {
                let (a, b) = if (i as u32) < j {
                    (i as u32, j)
                } else {
                    (j, i as u32)
                };
                owned[a as usize].push(b);
            }
        }
        for l in &mut owned {
            l.sort_unstable();
            l.dedup();
        }
        progress.set_length(t as u64);
        let t0 = graph.first_terminal();
        let rows: Vec<Vec<(u32, u32, f32)>> = (0..t)
            .into_par_iter()
            .map_init(HashMap::<u32, f32, NodeHash>::default, |dist, i| {
                let a = anchors[i];
                let mut out = Vec::with_capacity(owned[i].len());
                let mut search: Vec<u32> = Vec::new();
                let mut far_m = 0.0f64;
                for &j in &owned[i] {
                    let b = anchors[j as usize];
                    if region.contains_segment(a, b) {
                        out.push((i as u32, j, dist_m(a, b) as f32));
                    } else {
                        far_m = far_m.max(dist_m(a, b));
                        search.push(t0 + j);
                    }
                }
                if !search.is_empty() {
                    // A detour around an island is rarely three times the straight
                    // line; pairs beyond that stay lazy (exact on demand).
                    let radius = (3.0 * far_m + 20.0) as f32;
                    let d = bounded_to_terminals(&graph, t0 + i as u32, &search, radius, dist);
                    for (k, &v) in search.iter().enumerate() {
                        if d[k].is_finite() {
                            out.push((i as u32, v - t0, d[k]));
                        }
                    }
                }
                progress.inc(1);
                out
            })
            .collect();
        let near: HashMap<(u32, u32), f32> = rows
            .into_iter()
            .flatten()
            .map(|(i, j, c)| ((i, j), c))
            .collect();
        let mut deps_at = vec![Vec::new(); t];
        let mut arrs_at = vec![Vec::new(); t];
        for (d, &ti) in terminals.of_departure.iter().enumerate() {
            deps_at[ti as usize].push(d as u32);
        }
        for (a, &ti) in terminals.of_arrival.iter().enumerate() {
            arrs_at[ti as usize].push(a as u32);
        }
        Self {
            graph,
            terminals,
            anchors,
            region,
            smooth,
            basis,
            near,
            deps_at,
            arrs_at,
        }
    }

    fn terminal_pair(&self, dep: usize, arr: usize) -> (u32, u32) {
        (
            self.terminals.of_departure[dep],
            self.terminals.of_arrival[arr],
        )
    }

    /// The exact cost between terminals `i` and `j`: stored, straight, or by A*.
    fn exact_terminal_cost(&self, i: u32, j: u32) -> Option<f64> {
        if i == j {
            return Some(0.0);
        }
        let k = (i.min(j), i.max(j));
        if let Some(&c) = self.near.get(&k) {
            return c.is_finite().then_some(c as f64);
        }
        let (a, b) = (self.anchors[i as usize], self.anchors[j as usize]);
        if self.region.contains_segment(a, b) {
            return Some(dist_m(a, b) as f32 as f64);
        }
        let t0 = self.graph.first_terminal();
        astar_cost(&self.graph, t0 + k.0, t0 + k.1).map(|(_, c)| c as f64)
    }
}

fn dist_m(a: Point, b: Point) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

impl<G: Graph + Send> TransitionTable for SparseTable<G> {
    fn cost_m(&self, dep: usize, arr: usize) -> Option<f64> {
        let (i, j) = self.terminal_pair(dep, arr);
        self.exact_terminal_cost(i, j)
    }

    fn known_cost_m(&self, dep: usize, arr: usize) -> ArcCost {
        let (i, j) = self.terminal_pair(dep, arr);
        if i == j {
            return ArcCost::Exact(Some(0.0));
        }
        match self.near.get(&(i.min(j), i.max(j))) {
            Some(&c) => ArcCost::Exact(c.is_finite().then_some(c as f64)),
            None => ArcCost::LowerBound(
                dist_m(self.anchors[i as usize], self.anchors[j as usize]) as f32 as f64
            ),
        }
    }

    fn near_costs(&self) -> Vec<(usize, usize, Option<f64>)> {
        let mut out = Vec::new();
        let mut emit = |i: u32, j: u32, c: Option<f64>| {
            for &d in &self.deps_at[i as usize] {
                for &a in &self.arrs_at[j as usize] {
                    out.push((d as usize, a as usize, c));
                }
            }
        };
        for (&(i, j), &c) in &self.near {
            let c = c.is_finite().then_some(c as f64);
            emit(i, j, c);
            emit(j, i, c);
        }
        for i in 0..self.terminals.points.len() as u32 {
            emit(i, i, Some(0.0));
        }
        out.sort_by_key(|a| (a.0, a.1));
        out
    }

    fn is_sparse(&self) -> bool {
        true
    }

    fn lower_bound_m(&self, dep: usize, arr: usize) -> f64 {
        let (i, j) = self.terminal_pair(dep, arr);
        dist_m(self.anchors[i as usize], self.anchors[j as usize]) as f32 as f64
    }

    fn bound_points(&self) -> Option<(Vec<Point>, Vec<Point>)> {
        let at = |ts: &[u32]| ts.iter().map(|&t| self.anchors[t as usize]).collect();
        Some((
            at(&self.terminals.of_departure),
            at(&self.terminals.of_arrival),
        ))
    }

    fn exact_costs_m(&self, pairs: &[(usize, usize)]) -> Vec<Option<f64>> {
        pairs
            .par_iter()
            .map(|&(d, a)| {
                let (i, j) = self.terminal_pair(d, a);
                self.exact_terminal_cost(i, j)
            })
            .collect()
    }

    fn route(&self, dep: usize, arr: usize) -> Option<Transition> {
        let (i, j) = self.terminal_pair(dep, arr);
        let (a, b) = (
            self.terminals.points[i as usize],
            self.terminals.points[j as usize],
        );
        let (ai, aj) = (self.anchors[i as usize], self.anchors[j as usize]);
        let mut path = vec![a];
        let push = |p: Point, path: &mut Vec<Point>| {
            if path.last() != Some(&p) {
                path.push(p);
            }
        };
        if i == j || self.region.contains_segment(ai, aj) {
            push(ai, &mut path);
            push(aj, &mut path);
        } else {
            let t0 = self.graph.first_terminal();
            let (nodes, _) = astar_cost(&self.graph, t0 + i, t0 + j)?;
            for (k, &u) in nodes.iter().enumerate() {
                let p = if k == 0 {
                    ai
                } else if k == nodes.len() - 1 {
                    aj
                } else {
                    self.graph.pos(u)
                };
                push(p, &mut path);
            }
            if self.smooth {
                push(b, &mut path);
                return Some(finish_route(string_pull(&self.region, &path)));
            }
        }
        push(b, &mut path);
        if path.len() == 1 {
            path.push(b);
        }
        Some(finish_route(path))
    }

    fn length_basis(&self) -> LengthBasis {
        self.basis
    }
}

fn finish_route(path: Vec<Point>) -> Transition {
    let length_m = polyline_length_m(&path);
    Transition { path, length_m }
}
