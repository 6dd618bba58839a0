//! Obstacles out of the map: occupied cells clustered (cells closer than `link_m` are one
//! obstacle), each cluster's convex hull, reaching behind its seen face into water not yet
//! seen free, and a clearance to grow it by.
//!
//! The hidden side: a sonar's echoes come from the faces towards it, so the hull of the
//! echoes alone is a sliver along the near face of a box. Each occupied cell is extended
//! away from where it was seen from (the mean of its view directions), cell by cell, up to
//! the obstacle's seen width (at most `max_hidden_depth_m`) and no further than the first
//! cell seen free — water the sonar has looked through from elsewhere is not claimed. Seen
//! from around, the obstacle's hull is its seen faces' hull; seen from one side, it is
//! assumed about as deep as it is wide.
//!
//! The result is what `planner::replan` takes as a `DiscoveredObstacle`: the ring (convex,
//! counter-clockwise in (north, east)) and `clearance_m`, the vehicle's half-size plus
//! `sigma_k` times the worst navigation σ among the echoes that built it.

use crate::map::{Key, ObstacleMap};
use geo::{ConvexHull, Coord, MultiPoint, Point};
use std::collections::{HashMap, HashSet, VecDeque};

/// An obstacle found in the map.
#[derive(Debug, Clone, PartialEq)]
pub struct MapObstacle {
    /// Convex outline, counter-clockwise in (north, east), not closed, m.
    pub ring: Vec<[f64; 2]>,
    /// How far to grow the outline for planning, m.
    pub clearance_m: f64,
    /// Occupied cells that make it, and the echoes in them.
    pub cells: usize,
    pub hits: u32,
}

impl MapObstacle {
    /// The outline grown by `clearance_m` (its Minkowski sum with a `sides`-gon that
    /// encloses the clearance circle), counter-clockwise, not closed.
    pub fn grown(&self, sides: usize) -> Vec<[f64; 2]> {
        let n = sides.max(3);
        let r = self.clearance_m / (std::f64::consts::PI / n as f64).cos();
        let mut pts = Vec::with_capacity(self.ring.len() * n);
        for p in &self.ring {
            for k in 0..n {
                let a = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
                pts.push([p[0] + r * a.cos(), p[1] + r * a.sin()]);
            }
        }
        hull(&pts)
    }

    /// Whether `p` lies inside the outline grown by `margin_m` (convex: inside every edge's
    /// offset line, or within reach of a vertex near the corners' arcs).
    pub fn contains(&self, p: [f64; 2], margin_m: f64) -> bool {
        let n = self.ring.len();
        if n < 3 {
            return false;
        }
        // Distance to a convex polygon: ≤ 0 inside.
        let mut inside = true;
        let mut best = f64::INFINITY;
        for i in 0..n {
            let (a, b) = (self.ring[i], self.ring[(i + 1) % n]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let v = [p[0] - a[0], p[1] - a[1]];
            if e[0] * v[1] - e[1] * v[0] < 0.0 {
                inside = false;
            }
            let l2 = e[0] * e[0] + e[1] * e[1];
            let t = if l2 > 0.0 {
                ((v[0] * e[0] + v[1] * e[1]) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let d = (v[0] - t * e[0]).hypot(v[1] - t * e[1]);
            best = best.min(d);
        }
        inside || best <= margin_m
    }
}

/// Whether two convex rings (counter-clockwise) overlap or touch: no edge of either
/// separates them (the separating axis theorem).
fn overlap(a: &[[f64; 2]], b: &[[f64; 2]]) -> bool {
    let separated_by = |p: &[[f64; 2]], q: &[[f64; 2]]| {
        (0..p.len()).any(|i| {
            let (u, v) = (p[i], p[(i + 1) % p.len()]);
            let e = [v[0] - u[0], v[1] - u[1]];
            // Every point of q strictly on the outer (right) side of edge u→v.
            q.iter()
                .all(|w| e[0] * (w[1] - u[1]) - e[1] * (w[0] - u[0]) < -1e-12)
        })
    };
    !(separated_by(a, b) || separated_by(b, a))
}

/// Convex hull of points, counter-clockwise in (x, y), not closed.
fn hull(pts: &[[f64; 2]]) -> Vec<[f64; 2]> {
    let mp: MultiPoint<f64> = pts.iter().map(|p| Point::new(p[0], p[1])).collect();
    let poly = mp.convex_hull();
    let ring = &poly.exterior().0;
    let m = ring.len().saturating_sub(1);
    ring[..m].iter().map(|c: &Coord<f64>| [c.x, c.y]).collect()
}

impl ObstacleMap {
    /// The obstacles the map holds now (largest first).
    pub fn obstacles(&self) -> Vec<MapObstacle> {
        let p = self.params;
        let cell = p.cell_m;
        let occupied: HashSet<Key> = self
            .cells()
            .filter(|(_, c)| self.is_occupied(c))
            .map(|(k, _)| k)
            .collect();
        let reach = ((p.link_m + cell) / cell).ceil() as i32;
        let link2 = (p.link_m + cell).powi(2);
        let mut label: HashMap<Key, usize> = HashMap::new();
        let mut clusters: Vec<Vec<Key>> = Vec::new();
        let mut seeds: Vec<Key> = occupied.iter().copied().collect();
        seeds.sort_unstable();
        for seed in seeds {
            if label.contains_key(&seed) {
                continue;
            }
            let id = clusters.len();
            let mut members = vec![seed];
            label.insert(seed, id);
            let mut queue = VecDeque::from([seed]);
            while let Some(k) = queue.pop_front() {
                for di in -reach..=reach {
                    for dj in -reach..=reach {
                        let n = (k.0 + di, k.1 + dj);
                        let d2 = (f64::from(di) * cell).powi(2) + (f64::from(dj) * cell).powi(2);
                        if d2 > link2 || label.contains_key(&n) || !occupied.contains(&n) {
                            continue;
                        }
                        label.insert(n, id);
                        members.push(n);
                        queue.push_back(n);
                    }
                }
            }
            clusters.push(members);
        }
        let mut out: Vec<MapObstacle> = clusters
            .iter()
            .map(|members| self.outline(members))
            .collect();
        // Outlines that overlap are one obstacle (a stray cell inside a box's hidden part,
        // two faces of one wreck seen as two clusters): merged until none overlap.
        loop {
            let mut merged = false;
            'pairs: for i in 0..out.len() {
                for j in (i + 1)..out.len() {
                    if overlap(&out[i].ring, &out[j].ring) {
                        let b = out.swap_remove(j);
                        let a = &mut out[i];
                        let pts: Vec<[f64; 2]> = a.ring.iter().chain(&b.ring).copied().collect();
                        a.ring = hull(&pts);
                        a.clearance_m = a.clearance_m.max(b.clearance_m);
                        a.cells += b.cells;
                        a.hits += b.hits;
                        merged = true;
                        break 'pairs;
                    }
                }
            }
            if !merged {
                break;
            }
        }
        out.sort_by_key(|o| std::cmp::Reverse(o.cells));
        out
    }

    fn outline(&self, members: &[Key]) -> MapObstacle {
        let p = self.params;
        let cell = p.cell_m;
        let h = 0.5 * cell;
        let centres: Vec<[f64; 2]> = members.iter().map(|&k| self.centre(k)).collect();
        // Seen width: the largest distance between two of its cells, plus a cell.
        let mut width: f64 = 0.0;
        for (i, a) in centres.iter().enumerate() {
            for b in &centres[i + 1..] {
                width = width.max((a[0] - b[0]).hypot(a[1] - b[1]));
            }
        }
        let depth = (width + cell).min(p.max_hidden_depth_m);
        let mut pts: Vec<[f64; 2]> = Vec::new();
        let corners = |c: [f64; 2], pts: &mut Vec<[f64; 2]>| {
            for (dx, dy) in [(-h, -h), (h, -h), (h, h), (-h, h)] {
                pts.push([c[0] + dx, c[1] + dy]);
            }
        };
        let (mut hits, mut sigma) = (0u32, 0.0f64);
        for (&k, &c) in members.iter().zip(&centres) {
            corners(c, &mut pts);
            let Some(cell_ev) = self.cell(k) else {
                continue;
            };
            hits += cell_ev.hits;
            sigma = sigma.max(cell_ev.sigma_m);
            let v = cell_ev.view_sum;
            let l = v[0].hypot(v[1]);
            if l < 1e-9 {
                continue;
            }
            let u = [v[0] / l, v[1] / l];
            let steps = (depth / cell).floor() as usize;
            for s in 1..=steps {
                let q = [c[0] + u[0] * cell * s as f64, c[1] + u[1] * cell * s as f64];
                if self.seen_free(self.key(q)) {
                    break;
                }
                corners(self.centre(self.key(q)), &mut pts);
            }
        }
        MapObstacle {
            ring: hull(&pts),
            clearance_m: p.vehicle_half_size_m + p.sigma_k * sigma,
            cells: members.len(),
            hits,
        }
    }
}
