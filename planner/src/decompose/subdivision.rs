//! A planar subdivision of a workspace into simple polygonal cells sharing one vertex pool,
//! used by the convex and minimum-turn decompositions.
//!
//! Cells are counter-clockwise cycles of vertex ids. Neighbouring cells use the very same
//! vertex ids (and so the very same coordinates) along their common edges; a cut that ends
//! inside an edge inserts its end point into every cell using that edge. Merging and
//! splitting are therefore combinatorial and the cells always partition the workspace
//! exactly, with no floating-point slivers.

use geo::orient::{Direction, Orient};
use geo::{Coord, LineString, Polygon, TriangulateEarcut};
use std::collections::HashMap;

/// z of (b − a) × (c − b): > 0 for a left (convex) turn at b.
pub(crate) fn turn(a: Coord<f64>, b: Coord<f64>, c: Coord<f64>) -> f64 {
    (b.x - a.x) * (c.y - b.y) - (b.y - a.y) * (c.x - b.x)
}

#[derive(Debug, Clone)]
pub(crate) struct Subdivision {
    pub pts: Vec<Coord<f64>>,
    /// Counter-clockwise cycles; `None` once merged away.
    pub cells: Vec<Option<Vec<usize>>>,
    /// Reflex vertices of the workspace (exterior and holes).
    pub reflex: Vec<usize>,
    /// Scale of the workspace (bounding-box diagonal), for tolerances.
    pub scale: f64,
}

impl Subdivision {
    /// Triangulates the workspace (ear cutting, holes bridged by earcut) into one cell per
    /// triangle. Zero-area triangles (collinear vertices) are kept: the first merge pass
    /// absorbs them into a neighbour.
    pub fn triangulated(poly: &Polygon<f64>) -> Result<Self, String> {
        let poly = poly.orient(Direction::Default);
        let tri = poly.earcut_triangulation();
        let pts: Vec<Coord<f64>> = tri
            .vertices
            .iter()
            .map(|v| Coord { x: v[0], y: v[1] })
            .collect();
        let mut reflex = Vec::new();
        let mut offset = 0;
        for ring in std::iter::once(poly.exterior()).chain(poly.interiors()) {
            let n = ring.0.len().saturating_sub(1);
            for i in 0..n {
                let (a, b, c) = (
                    pts[offset + (i + n - 1) % n],
                    pts[offset + i],
                    pts[offset + (i + 1) % n],
                );
                if turn(a, b, c) < 0.0 {
                    reflex.push(offset + i);
                }
            }
            offset += n;
        }
        if offset != pts.len() {
            return Err(format!(
                "{} vertices triangulated, {offset} in rings",
                pts.len()
            ));
        }
        let cells = tri
            .triangle_indices
            .chunks_exact(3)
            .map(|t| {
                let (a, b, c) = (t[0], t[1], t[2]);
                if turn(pts[a], pts[b], pts[c]) >= 0.0 {
                    Some(vec![a, b, c])
                } else {
                    Some(vec![a, c, b])
                }
            })
            .collect();
        let scale = bbox_diagonal(&pts);
        let sub = Self {
            pts,
            cells,
            reflex,
            scale,
        };
        let area: f64 = sub.alive().map(|(_, c)| sub.cycle_area(c)).sum();
        let expected = geo::Area::unsigned_area(&poly);
        if (area - expected).abs() > 1e-9 * expected.max(1.0) {
            return Err(format!("triangles cover {area} of {expected} m²"));
        }
        Ok(sub)
    }

    pub fn alive(&self) -> impl Iterator<Item = (usize, &Vec<usize>)> {
        self.cells
            .iter()
            .enumerate()
            .filter_map(|(i, c)| c.as_ref().map(|c| (i, c)))
    }

    pub fn cycle_area(&self, c: &[usize]) -> f64 {
        let n = c.len();
        0.5 * (0..n)
            .map(|i| {
                let (p, q) = (self.pts[c[i]], self.pts[c[(i + 1) % n]]);
                p.x * q.y - q.x * p.y
            })
            .sum::<f64>()
    }

    pub fn polygon(&self, c: &[usize]) -> Polygon<f64> {
        Polygon::new(
            LineString::from(c.iter().map(|&i| self.pts[i]).collect::<Vec<_>>()),
            vec![],
        )
    }

    /// True when every vertex of the cycle turns left or goes straight (within a relative
    /// tolerance, so collinear T-junction vertices pass).
    pub fn is_convex(&self, c: &[usize]) -> bool {
        let n = c.len();
        (0..n).all(|i| {
            let (a, b, d) = (
                self.pts[c[(i + n - 1) % n]],
                self.pts[c[i]],
                self.pts[c[(i + 1) % n]],
            );
            let l1 = (b.x - a.x).hypot(b.y - a.y);
            let l2 = (d.x - b.x).hypot(d.y - b.y);
            turn(a, b, d) >= -1e-12 * l1 * l2
        })
    }

    /// Directed edge → cell owning it.
    pub fn edge_owner(&self) -> HashMap<(usize, usize), usize> {
        let mut m = HashMap::new();
        for (id, c) in self.alive() {
            for i in 0..c.len() {
                m.insert((c[i], c[(i + 1) % c.len()]), id);
            }
        }
        m
    }

    /// The boundary cycle of the union of `group`: shared edges cancel, the rest chains into
    /// one cycle. None when the union is not a simple polygon (it has a hole, is pinched at
    /// a vertex, or is disconnected).
    pub fn merged_cycle(&self, group: &[usize]) -> Option<Vec<usize>> {
        if group.len() == 1 {
            return self.cells[group[0]].clone();
        }
        let mut edges: HashMap<(usize, usize), usize> = HashMap::new();
        for &g in group {
            let c = self.cells[g].as_ref()?;
            for i in 0..c.len() {
                *edges.entry((c[i], c[(i + 1) % c.len()])).or_default() += 1;
            }
        }
        let mut next: HashMap<usize, usize> = HashMap::new();
        for (&(u, v), _) in edges.iter() {
            if edges.contains_key(&(v, u)) {
                continue;
            }
            if next.insert(u, v).is_some() {
                return None; // pinched
            }
        }
        let &start = next.keys().min()?;
        let mut cycle = vec![start];
        let mut cur = next[&start];
        while cur != start {
            if cycle.len() > next.len() {
                return None;
            }
            cycle.push(cur);
            cur = *next.get(&cur)?;
        }
        (cycle.len() == next.len()).then_some(cycle)
    }

    /// Replaces the cells of `group` by `parts`; returns the new cells' ids.
    pub fn replace(&mut self, group: &[usize], parts: Vec<Vec<usize>>) -> Vec<usize> {
        for &g in group {
            self.cells[g] = None;
        }
        parts
            .into_iter()
            .map(|p| {
                self.cells.push(Some(p));
                self.cells.len() - 1
            })
            .collect()
    }

    /// Inserts vertex `p` between `a` and `b` in every cell having the edge a→b or b→a.
    pub fn insert_on_edge(&mut self, a: usize, b: usize, p: usize) {
        for c in self.cells.iter_mut().flatten() {
            let n = c.len();
            if let Some(i) = (0..n).find(|&i| {
                let (u, v) = (c[i], c[(i + 1) % n]);
                (u, v) == (a, b) || (u, v) == (b, a)
            }) {
                c.insert(i + 1, p);
            }
        }
    }

    /// Drops cells of (numerically) zero area by merging each into the neighbour across its
    /// longest edge; their vertices then lie straight on that neighbour's boundary.
    pub fn absorb_slivers(&mut self) {
        loop {
            let owner = self.edge_owner();
            let sliver = self.alive().find_map(|(id, c)| {
                let a = self.cycle_area(c).abs();
                let per = self.perimeter(c);
                (a <= 1e-12 * per * per).then(|| (id, c.clone()))
            });
            let Some((id, c)) = sliver else { return };
            let n = c.len();
            let mut edges: Vec<(usize, usize)> = (0..n).map(|i| (c[i], c[(i + 1) % n])).collect();
            edges.sort_by(|&(a, b), &(p, q)| self.dist(p, q).total_cmp(&self.dist(a, b)));
            let neighbour = edges.iter().find_map(|&(u, v)| owner.get(&(v, u)).copied());
            match neighbour.and_then(|nb| Some((nb, self.merged_cycle(&[id, nb])?))) {
                Some((nb, merged)) => {
                    self.replace(&[id, nb], vec![merged]);
                }
                None => {
                    // A sliver alone on the boundary: nothing to merge with; keep it
                    // out of the partition (it has no area).
                    self.cells[id] = None;
                }
            }
        }
    }

    pub fn dist(&self, a: usize, b: usize) -> f64 {
        let (p, q) = (self.pts[a], self.pts[b]);
        (p.x - q.x).hypot(p.y - q.y)
    }

    fn perimeter(&self, c: &[usize]) -> f64 {
        (0..c.len())
            .map(|i| self.dist(c[i], c[(i + 1) % c.len()]))
            .sum()
    }
}

fn bbox_diagonal(pts: &[Coord<f64>]) -> f64 {
    let (mut x0, mut y0, mut x1, mut y1) = (
        f64::INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NEG_INFINITY,
    );
    for p in pts {
        x0 = x0.min(p.x);
        y0 = y0.min(p.y);
        x1 = x1.max(p.x);
        y1 = y1.max(p.y);
    }
    (x1 - x0).hypot(y1 - y0).max(1e-9)
}
