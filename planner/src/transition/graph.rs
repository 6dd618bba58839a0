//! Shortest paths on the strategies' graphs: one-to-all Dijkstra for the cost matrix
//! (one search per distinct sweep endpoint, in parallel), A* for the few transitions the
//! tour uses.

use super::{LengthBasis, Pose, Transition, TransitionTable};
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
    let goal = g.pos(dst);
    let h = |u: u32| {
        let p = g.pos(u);
        (((p.x - goal.x).powi(2) + (p.y - goal.y).powi(2)).sqrt() as f32) * 0.9999
    };
    let mut gs: HashMap<u32, (f32, u32)> = HashMap::new();
    let mut heap = BinaryHeap::new();
    gs.insert(src, (0.0, u32::MAX));
    heap.push(key(h(src), src));
    let mut closed: std::collections::HashSet<u32> = Default::default();
    while let Some(k) = heap.pop() {
        let (_, u) = unkey(k);
        if !closed.insert(u) {
            continue;
        }
        if u == dst {
            let mut path = vec![dst];
            let mut c = dst;
            while let Some(&(_, p)) = gs.get(&c) {
                if p == u32::MAX {
                    break;
                }
                path.push(p);
                c = p;
            }
            path.reverse();
            return Some(path);
        }
        let du = gs[&u].0;
        g.for_neighbors(u, |v, w| {
            let nd = du + w;
            if gs.get(&v).is_none_or(|&(d, _)| nd < d) {
                gs.insert(v, (nd, u));
                heap.push(key(nd + h(v), v));
            }
        });
    }
    None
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
