//! Fast, exact segment and point queries against the free region's boundary, shared by
//! the graph-based strategies.
//!
//! `FreeSpace::contains_segment` (geo's predicates) is the authority but costs a
//! full pass over a region with thousands of round-join vertices; building a grid or a
//! visibility graph needs millions of such tests. This index buckets the ring edges in a
//! uniform grid so a query only looks at the edges near the segment, and it is exact up
//! to [`EPS_M`]: a segment is free when it properly crosses no ring edge and every piece
//! between its contacts with the boundary lies inside (pieces running along the boundary
//! count as inside, so paths may hug grown obstacles).

use crate::types::Point;
use geo::{LineString, MultiPolygon};

/// Geometric slack of the index, metres; far below `freespace::TOLERANCE_M`, so whatever
/// the index accepts the authoritative check accepts too.
pub const EPS_M: f64 = 1e-7;

/// The region's ring edges in a bucket grid.
#[derive(Debug, Clone)]
pub struct RegionIndex {
    edges: Vec<[Point; 2]>,
    /// Ring vertices with their ring neighbours, oriented so the region lies on the left
    /// of prev → v → next: `(prev, v, next)`.
    corners: Vec<[Point; 3]>,
    x0: f64,
    y0: f64,
    cell_m: f64,
    nx: usize,
    ny: usize,
    /// CSR: edges whose bounding box meets bucket `iy * nx + ix`.
    bucket_start: Vec<u32>,
    bucket_edges: Vec<u32>,
    /// CSR: edges whose y-extent meets bucket row `iy` (for ray casting).
    row_start: Vec<u32>,
    row_edges: Vec<u32>,
}

fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

fn dist2(a: Point, b: Point) -> f64 {
    (a.x - b.x).powi(2) + (a.y - b.y).powi(2)
}

/// Closest point to `p` on segment `a`–`b`.
pub fn closest_on_segment(p: Point, a: Point, b: Point) -> Point {
    let d = b - a;
    let l2 = d.x * d.x + d.y * d.y;
    if l2 == 0.0 {
        return a;
    }
    let t = (((p.x - a.x) * d.x + (p.y - a.y) * d.y) / l2).clamp(0.0, 1.0);
    a + d * t
}

fn ring_points(r: &LineString<f64>) -> Vec<Point> {
    let mut v: Vec<Point> = r.0.clone();
    if v.len() > 1 && v.first() == v.last() {
        v.pop();
    }
    v
}

fn signed_area(v: &[Point]) -> f64 {
    let n = v.len();
    (0..n)
        .map(|i| {
            let (a, b) = (v[i], v[(i + 1) % n]);
            a.x * b.y - b.x * a.y
        })
        .sum::<f64>()
        / 2.0
}

impl RegionIndex {
    pub fn new(region: &MultiPolygon<f64>) -> Self {
        let mut edges = Vec::new();
        let mut corners = Vec::new();
        for poly in &region.0 {
            let rings = std::iter::once((poly.exterior(), true))
                .chain(poly.interiors().iter().map(|r| (r, false)));
            for (ring, exterior) in rings {
                let mut v = ring_points(ring);
                if v.len() < 3 {
                    continue;
                }
                // Region on the left: exterior counter-clockwise, holes clockwise.
                if (signed_area(&v) > 0.0) != exterior {
                    v.reverse();
                }
                let n = v.len();
                for i in 0..n {
                    edges.push([v[i], v[(i + 1) % n]]);
                    corners.push([v[(i + n - 1) % n], v[i], v[(i + 1) % n]]);
                }
            }
        }
        let (mut minx, mut miny, mut maxx, mut maxy) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for e in &edges {
            for p in e {
                minx = minx.min(p.x);
                miny = miny.min(p.y);
                maxx = maxx.max(p.x);
                maxy = maxy.max(p.y);
            }
        }
        if edges.is_empty() {
            (minx, miny, maxx, maxy) = (0.0, 0.0, 1.0, 1.0);
        }
        let (w, h) = ((maxx - minx).max(1e-6), (maxy - miny).max(1e-6));
        // About two edges per bucket on average, at most 512 buckets a side.
        let target = (edges.len().max(1) as f64 / 2.0).max(1.0);
        let mut cell_m = (w * h / target).sqrt().max(1e-3);
        cell_m = cell_m.max(w.max(h) / 512.0);
        let nx = (w / cell_m).floor() as usize + 1;
        let ny = (h / cell_m).floor() as usize + 1;
        let mut idx = Self {
            edges,
            corners,
            x0: minx,
            y0: miny,
            cell_m,
            nx,
            ny,
            bucket_start: vec![],
            bucket_edges: vec![],
            row_start: vec![],
            row_edges: vec![],
        };
        let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        let mut rows: Vec<Vec<u32>> = vec![Vec::new(); ny];
        for (k, e) in idx.edges.iter().enumerate() {
            let (ix0, iy0) = idx.cell_of(Point {
                x: e[0].x.min(e[1].x),
                y: e[0].y.min(e[1].y),
            });
            let (ix1, iy1) = idx.cell_of(Point {
                x: e[0].x.max(e[1].x),
                y: e[0].y.max(e[1].y),
            });
            for iy in iy0..=iy1 {
                rows[iy].push(k as u32);
                for ix in ix0..=ix1 {
                    buckets[iy * nx + ix].push(k as u32);
                }
            }
        }
        (idx.bucket_start, idx.bucket_edges) = to_csr(buckets);
        (idx.row_start, idx.row_edges) = to_csr(rows);
        idx
    }

    /// Ring edges, each oriented with the region on its left.
    pub fn edges(&self) -> &[[Point; 2]] {
        &self.edges
    }

    /// Every ring vertex as `(prev, v, next)`, region on the left.
    pub fn corners(&self) -> &[[Point; 3]] {
        &self.corners
    }

    fn cell_of(&self, p: Point) -> (usize, usize) {
        let ix = ((p.x - self.x0) / self.cell_m).floor();
        let iy = ((p.y - self.y0) / self.cell_m).floor();
        (
            (ix.max(0.0) as usize).min(self.nx - 1),
            (iy.max(0.0) as usize).min(self.ny - 1),
        )
    }

    fn bucket(&self, ix: usize, iy: usize) -> &[u32] {
        let b = iy * self.nx + ix;
        &self.bucket_edges[self.bucket_start[b] as usize..self.bucket_start[b + 1] as usize]
    }

    /// Calls `f` with every edge id in the buckets the segment passes through (with a
    /// one-bucket margin); ids may repeat.
    fn for_edges_near(&self, a: Point, b: Point, mut f: impl FnMut(u32) -> bool) -> bool {
        let (ax, _) = self.cell_of(a);
        let (bx, _) = self.cell_of(b);
        let (cx0, cx1) = (ax.min(bx), ax.max(bx));
        for ix in cx0.saturating_sub(1)..=(cx1 + 1).min(self.nx - 1) {
            // The segment's y-range within this bucket column.
            let xl = self.x0 + ix as f64 * self.cell_m;
            let xr = xl + self.cell_m;
            let (ylo, yhi) = if (b.x - a.x).abs() < 1e-12 {
                (a.y.min(b.y), a.y.max(b.y))
            } else {
                let t0 = ((xl - a.x) / (b.x - a.x)).clamp(0.0, 1.0);
                let t1 = ((xr - a.x) / (b.x - a.x)).clamp(0.0, 1.0);
                let y0 = a.y + (b.y - a.y) * t0;
                let y1 = a.y + (b.y - a.y) * t1;
                (y0.min(y1), y0.max(y1))
            };
            let (_, iy0) = self.cell_of(Point { x: xl, y: ylo });
            let (_, iy1) = self.cell_of(Point { x: xl, y: yhi });
            for iy in iy0.saturating_sub(1)..=(iy1 + 1).min(self.ny - 1) {
                for &e in self.bucket(ix, iy) {
                    if !f(e) {
                        return false;
                    }
                }
            }
        }
        true
    }

    /// True when `p` is inside the region or within [`EPS_M`] of its boundary (the same
    /// slack as the contact test of [`Self::contains_segment`], so a point accepted here
    /// never makes a segment from it count as a crossing).
    pub fn contains_point(&self, p: Point) -> bool {
        let (ix, iy) = self.cell_of(p);
        let tol2 = EPS_M.powi(2);
        for jy in iy.saturating_sub(1)..=(iy + 1).min(self.ny - 1) {
            for jx in ix.saturating_sub(1)..=(ix + 1).min(self.nx - 1) {
                for &e in self.bucket(jx, jy) {
                    let [a, b] = self.edges[e as usize];
                    if dist2(p, closest_on_segment(p, a, b)) <= tol2 {
                        return true;
                    }
                }
            }
        }
        if p.y < self.y0 || p.y > self.y0 + self.ny as f64 * self.cell_m {
            return false;
        }
        // Even-odd ray cast towards +x over the edges of p's bucket row (each edge once).
        let row = &self.row_edges[self.row_start[iy] as usize..self.row_start[iy + 1] as usize];
        let mut inside = false;
        for &e in row {
            let [a, b] = self.edges[e as usize];
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y);
                if x > p.x {
                    inside = !inside;
                }
            }
        }
        inside
    }

    /// True when the closed segment `a`–`b` lies in the closed region.
    pub fn contains_segment(&self, a: Point, b: Point) -> bool {
        let len = dist2(a, b).sqrt();
        if len < EPS_M {
            return self.contains_point(a);
        }
        let mut ts: Vec<f64> = vec![0.0, 1.0];
        let d = b - a;
        let ok = self.for_edges_near(a, b, |e| {
            let [c, q] = self.edges[e as usize];
            let lc = dist2(c, q).sqrt();
            if lc < EPS_M {
                return true;
            }
            // Signed distances: of c, q from line ab; of a, b from line cq.
            let s1 = cross(a, b, c) / len;
            let s2 = cross(a, b, q) / len;
            let s3 = cross(c, q, a) / lc;
            let s4 = cross(c, q, b) / lc;
            let strict = |u: f64, v: f64| (u > EPS_M && v < -EPS_M) || (u < -EPS_M && v > EPS_M);
            if strict(s1, s2) && strict(s3, s4) {
                return false; // proper crossing
            }
            for (s, p) in [(s1, c), (s2, q)] {
                if s.abs() <= EPS_M {
                    let t = ((p.x - a.x) * d.x + (p.y - a.y) * d.y) / (len * len);
                    if t > 0.0 && t < 1.0 {
                        ts.push(t);
                    }
                }
            }
            true
        });
        if !ok {
            return false;
        }
        ts.sort_by(f64::total_cmp);
        ts.dedup_by(|x, y| (*x - *y) * len < EPS_M);
        let min_piece = 2.0 * EPS_M / len;
        // Pieces between contacts are wholly in or out: test each midpoint, plus the
        // ends themselves.
        if !self.contains_point(a) || !self.contains_point(b) {
            return false;
        }
        ts.windows(2).all(|w| {
            if w[1] - w[0] < min_piece {
                return true;
            }
            let t = 0.5 * (w[0] + w[1]);
            self.contains_point(a + d * t)
        })
    }

    /// True when every segment of the polyline lies in the region.
    pub fn contains_path(&self, path: &[Point]) -> bool {
        match path {
            [] => true,
            [p] => self.contains_point(*p),
            _ => path.windows(2).all(|w| self.contains_segment(w[0], w[1])),
        }
    }

    /// The nearest point of the region's boundary to `p` (brute force: rare calls).
    pub fn closest_boundary_point(&self, p: Point) -> Option<Point> {
        self.edges
            .iter()
            .map(|&[a, b]| closest_on_segment(p, a, b))
            .min_by(|x, y| dist2(p, *x).total_cmp(&dist2(p, *y)))
    }

    /// `p` itself when inside, else the nearest point of the region (on its boundary).
    pub fn clamp(&self, p: Point) -> Option<Point> {
        if self.contains_point(p) {
            Some(p)
        } else {
            self.closest_boundary_point(p)
        }
    }
}

fn to_csr(lists: Vec<Vec<u32>>) -> (Vec<u32>, Vec<u32>) {
    let mut start = Vec::with_capacity(lists.len() + 1);
    let mut flat = Vec::new();
    start.push(0);
    for l in lists {
        flat.extend(l);
        start.push(flat.len() as u32);
    }
    (start, flat)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::freespace::FreeSpace;
    use crate::freespace::tests::square_with_hole;
    use rand::{Rng, SeedableRng};

    fn c(x: f64, y: f64) -> Point {
        Point { x, y }
    }

    #[test]
    fn touching_and_running_along_the_boundary_is_inside() {
        let region = MultiPolygon(vec![square_with_hole()]);
        let idx = RegionIndex::new(&region);
        // Along the hole's edge, and through its corner.
        assert!(idx.contains_segment(c(4.0, 2.0), c(4.0, 8.0)));
        assert!(!idx.contains_segment(c(2.0, 2.0), c(8.0, 8.0)));
        assert!(idx.contains_segment(c(2.0, 6.0), c(6.0, 6.0)));
        assert!(!idx.contains_segment(c(3.0, 7.0), c(5.0, 5.0)));
        assert!(idx.contains_segment(c(0.0, 0.0), c(10.0, 0.0)));
        assert!(!idx.contains_segment(c(-1.0, 1.0), c(1.0, 1.0)));
        // Touching the hole only at its corner (6, 6).
        assert!(idx.contains_segment(c(4.0, 8.0), c(8.0, 4.0)));
    }

    /// The index agrees with geo's predicates on random segments in a buffered workspace
    /// (away from the tolerance band, where the two may legitimately differ).
    #[test]
    fn agrees_with_freespace_on_random_segments() {
        let fs = FreeSpace::with_clearance(&square_with_hole(), 0.7);
        let idx = RegionIndex::new(&fs.region);
        let strict = FreeSpace::with_clearance(&square_with_hole(), 0.7 + 2e-3);
        let loose = FreeSpace::with_clearance(&square_with_hole(), 0.7 - 2e-3);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut agree, mut n_in) = (0, 0);
        for _ in 0..2000 {
            let a = c(rng.gen_range(-1.0..11.0), rng.gen_range(-1.0..11.0));
            let b = c(rng.gen_range(-1.0..11.0), rng.gen_range(-1.0..11.0));
            let got = idx.contains_segment(a, b);
            // Anything the index accepts is accepted by the authority; anything clearly
            // inside (with margin) is accepted by the index.
            if got {
                n_in += 1;
                assert!(fs.contains_segment(a, b), "{a:?} {b:?}");
                assert!(loose.contains_segment(a, b));
            }
            if strict.contains_segment(a, b) {
                assert!(got, "{a:?} {b:?}");
            }
            agree += (got == fs.contains_segment(a, b)) as usize;
        }
        assert!(n_in > 100 && agree > 1990, "in {n_in} agree {agree}");
    }
}
