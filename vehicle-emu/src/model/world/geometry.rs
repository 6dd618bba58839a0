//! Plane geometry of the world's obstacles: a simple polygon (a [`Ring`]) with its bounding
//! box, and what the contact constraint and the sonar ask of it: is a point inside, how far
//! is it and which way is out, where does a ray enter and leave.
//!
//! Coordinates are metres in the local NED frame's horizontal plane, `[north, east]`.

/// A simple polygon, counter-clockwise in (north, east), not closed (the last vertex joins
/// the first), with at least three vertices and non-zero area (the loader checks).
#[derive(Debug, Clone, PartialEq)]
pub struct Ring {
    pts: Vec<[f64; 2]>,
    lo: [f64; 2],
    hi: [f64; 2],
}

/// The point of a ring's boundary nearest to a query point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Nearest {
    /// The nearest boundary point, m.
    pub point: [f64; 2],
    /// Distance to it, m (≥ 0).
    pub distance_m: f64,
    /// Whether the query point is inside the ring.
    pub inside: bool,
    /// Unit normal of the boundary there, pointing out of the ring.
    pub outward: [f64; 2],
}

impl Ring {
    /// A ring from vertices as the loader cleaned them (distinct, not closed, simple).
    /// Reorients it counter-clockwise.
    pub fn new(mut pts: Vec<[f64; 2]>) -> Self {
        if signed_area(&pts) < 0.0 {
            pts.reverse();
        }
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for p in &pts {
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        Ring { pts, lo, hi }
    }

    /// The vertices, counter-clockwise in (north, east).
    pub fn points(&self) -> &[[f64; 2]] {
        &self.pts
    }

    /// Bounding box (min, max), m.
    pub fn bbox(&self) -> ([f64; 2], [f64; 2]) {
        (self.lo, self.hi)
    }

    /// Area, m².
    pub fn area_m2(&self) -> f64 {
        signed_area(&self.pts).abs()
    }

    /// Area centroid, m.
    pub fn centroid(&self) -> [f64; 2] {
        let n = self.pts.len();
        let (mut cx, mut cy, mut a2) = (0.0, 0.0, 0.0);
        // About the first vertex, for precision far from the origin.
        let o = self.pts[0];
        for i in 0..n {
            let p = sub(self.pts[i], o);
            let q = sub(self.pts[(i + 1) % n], o);
            let c = cross(p, q);
            a2 += c;
            cx += (p[0] + q[0]) * c;
            cy += (p[1] + q[1]) * c;
        }
        [o[0] + cx / (3.0 * a2), o[1] + cy / (3.0 * a2)]
    }

    /// Distance from `p` to the bounding box (0 inside it): a lower bound of the distance to
    /// the ring, for cheap rejection.
    pub fn bbox_distance_m(&self, p: [f64; 2]) -> f64 {
        let dx = (self.lo[0] - p[0]).max(p[0] - self.hi[0]).max(0.0);
        let dy = (self.lo[1] - p[1]).max(p[1] - self.hi[1]).max(0.0);
        dx.hypot(dy)
    }

    /// Whether `p` lies inside (crossing number; a point on the boundary may go either way).
    pub fn contains(&self, p: [f64; 2]) -> bool {
        if p[0] < self.lo[0] || p[0] > self.hi[0] || p[1] < self.lo[1] || p[1] > self.hi[1] {
            return false;
        }
        let n = self.pts.len();
        let mut inside = false;
        let mut j = n - 1;
        for i in 0..n {
            let (a, b) = (self.pts[i], self.pts[j]);
            if (a[1] > p[1]) != (b[1] > p[1]) {
                let x = a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]);
                if p[0] < x {
                    inside = !inside;
                }
            }
            j = i;
        }
        inside
    }

    /// The boundary point nearest to `p`, and which way is out there.
    pub fn nearest(&self, p: [f64; 2]) -> Nearest {
        let n = self.pts.len();
        let mut best = (f64::INFINITY, [0.0; 2], 0usize, 0.0);
        for i in 0..n {
            let (a, b) = (self.pts[i], self.pts[(i + 1) % n]);
            let ab = sub(b, a);
            let len2 = dot(ab, ab);
            let t = if len2 > 0.0 {
                (dot(sub(p, a), ab) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let q = [a[0] + t * ab[0], a[1] + t * ab[1]];
            let d2 = dot(sub(p, q), sub(p, q));
            if d2 < best.0 {
                best = (d2, q, i, t);
            }
        }
        let (d2, q, i, t) = best;
        let inside = self.contains(p);
        let d = d2.sqrt();
        let outward = if d > 1e-12 {
            let v = sub(p, q);
            let s = if inside { -1.0 / d } else { 1.0 / d };
            [v[0] * s, v[1] * s]
        } else {
            // On the boundary: the edge's outward normal, or at a vertex the mean of the two.
            let edge_normal = |k: usize| {
                let (a, b) = (self.pts[k], self.pts[(k + 1) % n]);
                let e = sub(b, a);
                let l = e[0].hypot(e[1]);
                // Counter-clockwise in (x, y): the outside is on the right of each edge.
                [e[1] / l, -e[0] / l]
            };
            let mut m = edge_normal(i);
            if t <= 0.0 || t >= 1.0 {
                let other = if t <= 0.0 {
                    (i + n - 1) % n
                } else {
                    (i + 1) % n
                };
                let o = edge_normal(other);
                let s = [m[0] + o[0], m[1] + o[1]];
                let l = s[0].hypot(s[1]);
                if l > 1e-12 {
                    m = [s[0] / l, s[1] / l];
                }
            }
            m
        };
        Nearest {
            point: q,
            distance_m: d,
            inside,
            outward,
        }
    }

    /// The stretches of the ray `origin + t·dir` (`dir` a unit vector, 0 ≤ t ≤ `max_t`) that
    /// lie inside the ring, in increasing t, appended to `out` as (enter, leave).
    pub fn ray_intervals(
        &self,
        origin: [f64; 2],
        dir: [f64; 2],
        max_t: f64,
        out: &mut Vec<(f64, f64)>,
    ) {
        // Reject when the box lies wholly behind, beside or beyond the ray's reach.
        if self.bbox_distance_m(origin) > max_t {
            return;
        }
        let n = self.pts.len();
        let mut crossings: Vec<f64> = Vec::new();
        // Half-open rule on the side of each vertex, so that a ray through a vertex counts
        // one crossing or two, never one and a half.
        let side = |q: [f64; 2]| cross(dir, sub(q, origin));
        for i in 0..n {
            let (a, b) = (self.pts[i], self.pts[(i + 1) % n]);
            if (side(a) > 0.0) == (side(b) > 0.0) {
                continue;
            }
            // Where along the ray the edge crosses its line.
            let e = sub(b, a);
            let denom = cross(dir, e);
            if denom == 0.0 {
                continue;
            }
            let t = cross(sub(a, origin), e) / denom;
            if t > 0.0 {
                crossings.push(t);
            }
        }
        crossings.sort_by(f64::total_cmp);
        let mut start = if self.contains(origin) {
            Some(0.0)
        } else {
            None
        };
        for &t in crossings.iter() {
            if t > max_t {
                break;
            }
            match start.take() {
                Some(s) => out.push((s, t)),
                None => start = Some(t),
            }
        }
        if let Some(s) = start {
            out.push((s, max_t));
        }
    }
}

/// Signed area of a ring (positive counter-clockwise in (x, y)), m².
pub fn signed_area(pts: &[[f64; 2]]) -> f64 {
    let n = pts.len();
    if n < 3 {
        return 0.0;
    }
    let o = pts[0];
    (0..n)
        .map(|i| cross(sub(pts[i], o), sub(pts[(i + 1) % n], o)))
        .sum::<f64>()
        / 2.0
}

/// Where segments `a0`–`a1` and `b0`–`b1` meet (touching counts), if they do.
pub fn segments_meet(a0: [f64; 2], a1: [f64; 2], b0: [f64; 2], b1: [f64; 2]) -> Option<[f64; 2]> {
    let r = sub(a1, a0);
    let s = sub(b1, b0);
    let denom = cross(r, s);
    let qp = sub(b0, a0);
    let scale = dot(r, r).max(dot(s, s)).max(1e-300);
    if denom.abs() <= 1e-12 * scale {
        // Parallel: they meet only if collinear and overlapping.
        if cross(qp, r).abs() > 1e-12 * scale {
            return None;
        }
        let rr = dot(r, r);
        if rr == 0.0 {
            return None;
        }
        let t0 = dot(qp, r) / rr;
        let t1 = t0 + dot(s, r) / rr;
        let (lo, hi) = (t0.min(t1), t0.max(t1));
        if hi < 0.0 || lo > 1.0 {
            return None;
        }
        let t = lo.max(0.0);
        return Some([a0[0] + t * r[0], a0[1] + t * r[1]]);
    }
    let t = cross(qp, s) / denom;
    let u = cross(qp, r) / denom;
    let eps = 1e-12;
    if (-eps..=1.0 + eps).contains(&t) && (-eps..=1.0 + eps).contains(&u) {
        Some([a0[0] + t * r[0], a0[1] + t * r[1]])
    } else {
        None
    }
}

#[inline]
pub fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
pub fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

#[inline]
pub fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square(x: f64, y: f64, s: f64) -> Ring {
        // Clockwise on purpose: `new` reorients.
        Ring::new(vec![[x, y], [x, y + s], [x + s, y + s], [x + s, y]])
    }

    #[test]
    fn orientation_area_centroid() {
        let r = square(2.0, 3.0, 2.0);
        assert!(signed_area(r.points()) > 0.0);
        assert!((r.area_m2() - 4.0).abs() < 1e-12);
        let c = r.centroid();
        assert!((c[0] - 3.0).abs() < 1e-12 && (c[1] - 4.0).abs() < 1e-12);
    }

    #[test]
    fn nearest_outside_inside_and_on_a_corner() {
        let r = square(0.0, 0.0, 2.0);
        let n = r.nearest([-1.0, 1.0]);
        assert!(!n.inside);
        assert!((n.distance_m - 1.0).abs() < 1e-12);
        assert_eq!(n.point, [0.0, 1.0]);
        assert!((n.outward[0] + 1.0).abs() < 1e-12 && n.outward[1].abs() < 1e-12);
        // Inside, nearer the north side: out is north (+x).
        let n = r.nearest([1.7, 1.0]);
        assert!(n.inside);
        assert!((n.distance_m - 0.3).abs() < 1e-12);
        assert!((n.outward[0] - 1.0).abs() < 1e-12);
        // Exactly on a corner: out along the diagonal.
        let n = r.nearest([2.0, 2.0]);
        assert!(n.distance_m < 1e-12);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        assert!((n.outward[0] - s).abs() < 1e-9 && (n.outward[1] - s).abs() < 1e-9);
    }

    #[test]
    fn ray_enters_and_leaves_a_concave_ring() {
        // A U open to the east: the ray along y = 1 from the west crosses both arms.
        let u = Ring::new(vec![
            [0.0, 0.0],
            [3.0, 0.0],
            [3.0, 3.0],
            [2.0, 3.0],
            [2.0, 1.0],
            [1.0, 1.0],
            [1.0, 3.0],
            [0.0, 3.0],
        ]);
        let mut out = Vec::new();
        // Along +x (north) at y = 2: through the west arm, the gap, the east arm.
        u.ray_intervals([-1.0, 2.0], [1.0, 0.0], 100.0, &mut out);
        assert_eq!(out.len(), 2, "{out:?}");
        assert!((out[0].0 - 1.0).abs() < 1e-12 && (out[0].1 - 2.0).abs() < 1e-12);
        assert!((out[1].0 - 3.0).abs() < 1e-12 && (out[1].1 - 4.0).abs() < 1e-12);
        // Cut off by the range.
        out.clear();
        u.ray_intervals([-1.0, 2.0], [1.0, 0.0], 1.5, &mut out);
        assert_eq!(out, vec![(1.0, 1.5)]);
        // From inside: starts at 0.
        out.clear();
        u.ray_intervals([0.5, 0.5], [0.0, 1.0], 100.0, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].0, 0.0);
        assert!((out[0].1 - 2.5).abs() < 1e-12);
        // Pointing away: nothing.
        out.clear();
        u.ray_intervals([-1.0, 2.0], [-1.0, 0.0], 100.0, &mut out);
        assert!(out.is_empty());
    }

    #[test]
    fn ray_through_a_vertex_counts_once() {
        let diamond = Ring::new(vec![[1.0, 0.0], [2.0, 1.0], [1.0, 2.0], [0.0, 1.0]]);
        let mut out = Vec::new();
        // Through the west and east vertices exactly.
        diamond.ray_intervals([1.0, -1.0], [0.0, 1.0], 10.0, &mut out);
        assert_eq!(out.len(), 1, "{out:?}");
        assert!((out[0].0 - 1.0).abs() < 1e-12 && (out[0].1 - 3.0).abs() < 1e-12);
        // Grazing the north vertex: touches, no interior.
        out.clear();
        diamond.ray_intervals([2.0, -1.0], [0.0, 1.0], 10.0, &mut out);
        assert!(out.iter().all(|(a, b)| (b - a).abs() < 1e-9), "{out:?}");
    }

    #[test]
    fn segments() {
        assert_eq!(
            segments_meet([0.0, 0.0], [2.0, 2.0], [0.0, 2.0], [2.0, 0.0]),
            Some([1.0, 1.0])
        );
        assert_eq!(
            segments_meet([0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]),
            None
        );
        assert!(segments_meet([0.0, 0.0], [2.0, 0.0], [1.0, 0.0], [3.0, 0.0]).is_some());
        assert_eq!(
            segments_meet([0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [1.0, 1.0]),
            None
        );
    }
}
