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

impl Subdivision {
    /// Boustrophedon split for sweep direction `phi`: from the lowest and the highest vertex
    /// of every hole (across the sweep lines) a cut runs along the sweep direction both ways
    /// to the first boundary it meets. The cells are simple polygons (each hole is tied to
    /// the exterior through cuts: the hole reaching lowest in a chain of holes sends its
    /// cuts to the exterior), and since every cut is parallel to the sweep lines the cells'
    /// widths at `phi` add up to the workspace's A(phi): a starting point no worse than
    /// sweeping the workspace whole.
    pub fn boustrophedon(poly: &Polygon<f64>, phi: f64) -> Result<Self, String> {
        let poly = poly.orient(Direction::Default);
        let rings: Vec<Vec<Coord<f64>>> = std::iter::once(poly.exterior())
            .chain(poly.interiors())
            .map(|r| r.0[..r.0.len().saturating_sub(1)].to_vec())
            .collect();
        let mut pts: Vec<Coord<f64>> = Vec::new();
        let mut ring_ids: Vec<Vec<usize>> = Vec::new();
        for r in &rings {
            ring_ids.push((pts.len()..pts.len() + r.len()).collect());
            pts.extend_from_slice(r);
        }
        let scale = bbox_diagonal(&pts);
        let mut reflex = Vec::new();
        for ids in &ring_ids {
            let n = ids.len();
            for i in 0..n {
                if turn(
                    pts[ids[(i + n - 1) % n]],
                    pts[ids[i]],
                    pts[ids[(i + 1) % n]],
                ) < 0.0
                {
                    reflex.push(ids[i]);
                }
            }
        }
        // Ring edges as (from, to) ids, with free water on their left.
        let ring_edges: Vec<(usize, usize)> = ring_ids
            .iter()
            .flat_map(|ids| (0..ids.len()).map(move |i| (ids[i], ids[(i + 1) % ids.len()])))
            .collect();
        let (sn, cs) = phi.sin_cos();
        let h = |p: Coord<f64>| -p.x * sn + p.y * cs;
        let snap = 1e-9 * scale;
        // Splits of ring edges: edge index → [(param, vertex id)].
        let mut splits: HashMap<usize, Vec<(f64, usize)>> = HashMap::new();
        let mut cuts: Vec<(usize, usize)> = Vec::new();
        for ids in ring_ids.iter().skip(1) {
            let key = |&i: &usize| (h(pts[i]), pts[i].x * cs + pts[i].y * sn);
            let lo = *ids
                .iter()
                .min_by(|a, b| key(a).partial_cmp(&key(b)).unwrap())
                .unwrap();
            let hi = *ids
                .iter()
                .max_by(|a, b| key(a).partial_cmp(&key(b)).unwrap())
                .unwrap();
            for v in [lo, hi] {
                for sign in [1.0, -1.0] {
                    let dir = Coord {
                        x: sign * cs,
                        y: sign * sn,
                    };
                    let o = pts[v];
                    // No cut along an edge of the hole itself (a flat extreme edge).
                    let along_edge = ring_edges.iter().any(|&(a, b)| {
                        let w = if a == v {
                            b
                        } else if b == v {
                            a
                        } else {
                            return false;
                        };
                        let e = Coord {
                            x: pts[w].x - o.x,
                            y: pts[w].y - o.y,
                        };
                        (dir.x * e.y - dir.y * e.x).abs() <= 1e-12 * e.x.hypot(e.y)
                            && dir.x * e.x + dir.y * e.y > 0.0
                    });
                    if along_edge {
                        continue;
                    }
                    let mut best: Option<(f64, usize, f64)> = None;
                    for (k, &(a, b)) in ring_edges.iter().enumerate() {
                        if a == v || b == v {
                            continue;
                        }
                        let Some((t, s, _)) = ray_hit(o, dir, pts[a], pts[b], snap) else {
                            continue;
                        };
                        if best.is_none_or(|(bt, _, _)| t < bt) {
                            best = Some((t, k, s));
                        }
                    }
                    let Some((_, k, s)) = best else {
                        return Err("a cut from a hole found no boundary".into());
                    };
                    let (a, b) = ring_edges[k];
                    let len = self_dist(&pts, a, b);
                    let target = if s * len <= snap {
                        a
                    } else if (1.0 - s) * len <= snap {
                        b
                    } else {
                        let (p, r) = (pts[a], pts[b]);
                        pts.push(Coord {
                            x: p.x + s * (r.x - p.x),
                            y: p.y + s * (r.y - p.y),
                        });
                        splits.entry(k).or_default().push((s, pts.len() - 1));
                        pts.len() - 1
                    };
                    if !cuts.contains(&(v, target)) && !cuts.contains(&(target, v)) {
                        cuts.push((v, target));
                    }
                }
            }
        }
        // Half-edges: split ring edges one way, cuts both ways.
        let mut out: HashMap<usize, Vec<usize>> = HashMap::new();
        for (k, &(a, b)) in ring_edges.iter().enumerate() {
            let mut chain = vec![a];
            if let Some(sp) = splits.get_mut(&k) {
                sp.sort_by(|x, y| x.0.total_cmp(&y.0));
                chain.extend(sp.iter().map(|x| x.1));
            }
            chain.push(b);
            for w in chain.windows(2) {
                out.entry(w[0]).or_default().push(w[1]);
            }
        }
        for &(u, v) in &cuts {
            out.entry(u).or_default().push(v);
            out.entry(v).or_default().push(u);
        }
        let ang = |a: usize, b: usize| (pts[b].y - pts[a].y).atan2(pts[b].x - pts[a].x);
        let mut used: std::collections::HashSet<(usize, usize)> = Default::default();
        let mut cells = Vec::new();
        let mut starts: Vec<(usize, usize)> = out
            .iter()
            .flat_map(|(&u, vs)| vs.iter().map(move |&v| (u, v)))
            .collect();
        starts.sort();
        for (u0, v0) in starts {
            if used.contains(&(u0, v0)) {
                continue;
            }
            let mut cycle = Vec::new();
            let (mut u, mut v) = (u0, v0);
            loop {
                if !used.insert((u, v)) {
                    return Err("face traversal revisited an edge".into());
                }
                cycle.push(u);
                // Face on the left: the first outgoing edge clockwise from v→u.
                let reference = ang(v, u);
                let w = *out[&v]
                    .iter()
                    .filter(|&&w| w != u || out[&v].len() == 1)
                    .min_by(|&&x, &&y| {
                        let cx = (reference - ang(v, x)).rem_euclid(2.0 * std::f64::consts::PI);
                        let cy = (reference - ang(v, y)).rem_euclid(2.0 * std::f64::consts::PI);
                        cx.total_cmp(&cy)
                    })
                    .ok_or("dangling vertex")?;
                (u, v) = (v, w);
                if (u, v) == (u0, v0) {
                    break;
                }
                if cycle.len() > pts.len() + cuts.len() + 2 {
                    return Err("face traversal did not close".into());
                }
            }
            cells.push(Some(cycle));
        }
        let sub = Self {
            pts,
            cells,
            reflex,
            scale,
        };
        let expected = geo::Area::unsigned_area(&poly);
        let mut area = 0.0;
        for (_, c) in sub.alive() {
            let a = sub.cycle_area(c);
            if a <= 0.0 || c.iter().collect::<std::collections::HashSet<_>>().len() != c.len() {
                return Err("a boustrophedon face is not a simple positive cell".into());
            }
            area += a;
        }
        if (area - expected).abs() > 1e-9 * expected.max(1.0) {
            return Err(format!("boustrophedon cells cover {area} of {expected} m²"));
        }
        Ok(sub)
    }
}

fn self_dist(pts: &[Coord<f64>], a: usize, b: usize) -> f64 {
    (pts[a].x - pts[b].x).hypot(pts[a].y - pts[b].y)
}

/// Where the ray from `o` along `dir` meets segment p→r: `(t, s, len)` with the hit at
/// o + t·dir = p + s·(r − p) and `len` = |r − p|; none when parallel, within `snap` of
/// `o`, or more than `snap` beyond either end of the segment.
pub(crate) fn ray_hit(
    o: Coord<f64>,
    dir: Coord<f64>,
    p: Coord<f64>,
    r: Coord<f64>,
    snap: f64,
) -> Option<(f64, f64, f64)> {
    let e = Coord {
        x: r.x - p.x,
        y: r.y - p.y,
    };
    let den = dir.x * e.y - dir.y * e.x;
    let len = e.x.hypot(e.y);
    if den.abs() < 1e-15 * len {
        return None;
    }
    let w = Coord {
        x: p.x - o.x,
        y: p.y - o.y,
    };
    let t = (w.x * e.y - w.y * e.x) / den;
    let s = (w.x * dir.y - w.y * dir.x) / den;
    if t <= snap || s * len < -snap || (1.0 - s) * len < -snap {
        return None;
    }
    Some((t, s, len))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decompose::checks;
    use crate::width::{generalized_width, min_width};

    #[test]
    fn boustrophedon_cells_partition_and_keep_the_width_at_its_direction() {
        for ws in checks::test_workspaces(15, 31)
            .into_iter()
            .chain(checks::SEEDS.iter().map(|n| checks::seed_workspace(n)))
        {
            let (_, phi) = min_width(&ws.polygon);
            let sub = match Subdivision::boustrophedon(&ws.polygon, phi) {
                Ok(s) => s,
                Err(e) => panic!("{}: {e}", ws.name),
            };
            let cells: Vec<_> = sub
                .alive()
                .map(|(_, c)| crate::decompose::cell_from_polygon(sub.polygon(c)))
                .collect();
            checks::check_partition(&ws, &cells);
            let at_phi: f64 = cells
                .iter()
                .map(|c| generalized_width(&c.polygon, phi))
                .sum();
            let whole = generalized_width(&ws.polygon, phi);
            assert!(
                (at_phi - whole).abs() < 1e-6 * whole,
                "{}: {at_phi} vs {whole}",
                ws.name
            );
            if ws.polygon.interiors().is_empty() {
                assert_eq!(cells.len(), 1);
            }
        }
    }
}
