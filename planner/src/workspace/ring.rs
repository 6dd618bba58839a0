//! Rings once cleaned, and the geometry both validation and clipping need: distinct vertices, simplicity,
//! where two rings meet, and the notes that report what was changed.

use super::{At, Edge, Note, NoteKind, RingRef, WorkspaceError};
use geo::line_intersection::{LineIntersection, line_intersection};
use geo::{Centroid, Coord, Line, LineString, Polygon};

/// A cleaned ring: distinct consecutive vertices, not closed, with each vertex's index in
/// the ring as written.
#[derive(Debug, Clone)]
pub(super) struct CleanRing {
    pub(super) pts: Vec<Coord<f64>>,
    pub(super) idx: Vec<usize>,
    pub(super) id: RingRef,
}

impl CleanRing {
    pub(super) fn n(&self) -> usize {
        self.pts.len()
    }
    pub(super) fn line(&self, i: usize) -> Line<f64> {
        Line::new(self.pts[i], self.pts[(i + 1) % self.n()])
    }
    pub(super) fn edge(&self, i: usize) -> Edge {
        Edge(self.idx[i], self.idx[(i + 1) % self.n()])
    }
    pub(super) fn signed_area(&self) -> f64 {
        let n = self.n();
        (0..n)
            .map(|i| {
                let (a, b) = (self.pts[i], self.pts[(i + 1) % n]);
                a.x * b.y - b.x * a.y
            })
            .sum::<f64>()
            / 2.0
    }
    pub(super) fn polygon(&self) -> Polygon<f64> {
        Polygon::new(LineString::from(self.pts.clone()), vec![])
    }
    /// Closed line string in the requested orientation (counter-clockwise when `ccw`).
    pub(super) fn oriented(&self, ccw: bool) -> LineString<f64> {
        let mut pts = self.pts.clone();
        if (self.signed_area() > 0.0) != ccw {
            pts.reverse();
        }
        LineString::from(pts)
    }
}

pub(super) fn clean_ring(
    raw: &[[f64; 2]],
    id: RingRef,
    file: &str,
) -> Result<CleanRing, WorkspaceError> {
    for (i, p) in raw.iter().enumerate() {
        if !p[0].is_finite() || !p[1].is_finite() {
            return Err(WorkspaceError::NonFinite {
                file: file.to_string(),
                ring: id,
                vertex: i,
                x: p[0],
                y: p[1],
            });
        }
    }
    let mut pts: Vec<Coord<f64>> = Vec::with_capacity(raw.len());
    let mut idx = Vec::with_capacity(raw.len());
    for (i, p) in raw.iter().enumerate() {
        let c = Coord { x: p[0], y: p[1] };
        if pts.last().is_some_and(|q| same(*q, c)) {
            continue;
        }
        pts.push(c);
        idx.push(i);
    }
    // Closing vertex (and any repeats of the first vertex at the end).
    while pts.len() > 1 && same(pts[0], *pts.last().unwrap()) {
        pts.pop();
        idx.pop();
    }
    let ring = CleanRing { pts, idx, id };
    let mut distinct: Vec<Coord<f64>> = Vec::new();
    for p in &ring.pts {
        if distinct.len() >= 3 {
            break;
        }
        if !distinct.iter().any(|q| same(*q, *p)) {
            distinct.push(*p);
        }
    }
    if distinct.len() < 3 {
        return Err(WorkspaceError::TooFewVertices {
            file: file.to_string(),
            distinct: distinct.len(),
            ring: ring.id,
            written: raw.len(),
        });
    }
    // All vertices on one line (within 1e-9 of the ring's size): zero area. A simple ring
    // that is not collinear has positive area, so this is checked before simplicity.
    let far = ring
        .pts
        .iter()
        .copied()
        .max_by(|a, b| dist(ring.pts[0], *a).total_cmp(&dist(ring.pts[0], *b)))
        .expect("three vertices");
    let span = dist(ring.pts[0], far);
    let off_line = ring
        .pts
        .iter()
        .map(|p| {
            let (u, v) = (far - ring.pts[0], *p - ring.pts[0]);
            (u.x * v.y - u.y * v.x).abs() / span
        })
        .fold(0.0, f64::max);
    if off_line <= 1e-9 * span {
        return Err(WorkspaceError::ZeroArea {
            file: file.to_string(),
            vertex: ring.idx[0],
            area_m2: ring.signed_area().abs(),
            ring: ring.id,
        });
    }
    check_simple(&ring, file)?;
    Ok(ring)
}

/// Two vertices closer than this are one vertex, metres.
pub(super) const SAME_VERTEX_M: f64 = 1e-9;

pub(super) fn same(a: Coord<f64>, b: Coord<f64>) -> bool {
    (a.x - b.x).abs() <= SAME_VERTEX_M && (a.y - b.y).abs() <= SAME_VERTEX_M
}

pub(super) fn dist(a: Coord<f64>, b: Coord<f64>) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

pub(super) fn bbox(pts: &[Coord<f64>]) -> (Coord<f64>, Coord<f64>) {
    let mut lo = Coord {
        x: f64::INFINITY,
        y: f64::INFINITY,
    };
    let mut hi = Coord {
        x: f64::NEG_INFINITY,
        y: f64::NEG_INFINITY,
    };
    for p in pts {
        lo.x = lo.x.min(p.x);
        lo.y = lo.y.min(p.y);
        hi.x = hi.x.max(p.x);
        hi.y = hi.y.max(p.y);
    }
    (lo, hi)
}

/// Where two segments meet, if they do (a touch counts).
pub(super) fn meet(a: Line<f64>, b: Line<f64>) -> Option<Coord<f64>> {
    match line_intersection(a, b)? {
        LineIntersection::SinglePoint { intersection, .. } => Some(intersection),
        LineIntersection::Collinear { intersection } => Some(intersection.start),
    }
}

/// Rejects a ring whose edges meet anywhere but at the shared vertex of neighbours
/// (crossings, touchings, and spikes that double back along an edge). O(n²) with a
/// bounding-box reject, fast enough for the few thousand vertices of a real shoreline.
pub(super) fn check_simple(ring: &CleanRing, file: &str) -> Result<(), WorkspaceError> {
    let n = ring.n();
    for i in 0..n {
        let li = ring.line(i);
        for j in (i + 1)..n {
            let lj = ring.line(j);
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            let hit = match line_intersection(li, lj) {
                None => None,
                Some(LineIntersection::Collinear { intersection }) => {
                    if adjacent && intersection.start == intersection.end {
                        None
                    } else {
                        Some(intersection.start)
                    }
                }
                Some(LineIntersection::SinglePoint { intersection, .. }) => {
                    if adjacent {
                        None
                    } else {
                        Some(intersection)
                    }
                }
            };
            if let Some(at) = hit {
                return Err(WorkspaceError::SelfIntersecting {
                    file: file.to_string(),
                    ring: ring.id.clone(),
                    edge_a: ring.edge(i),
                    edge_b: ring.edge(j),
                    at: at.into(),
                });
            }
        }
    }
    Ok(())
}

/// First meeting of two rings' edges: (edge of a, edge of b, point).
pub(super) fn rings_meet(a: &CleanRing, b: &CleanRing) -> Option<(usize, usize, Coord<f64>)> {
    let (alo, ahi) = bbox(&a.pts);
    let (blo, bhi) = bbox(&b.pts);
    if ahi.x < blo.x || bhi.x < alo.x || ahi.y < blo.y || bhi.y < alo.y {
        return None;
    }
    for i in 0..a.n() {
        let li = a.line(i);
        for j in 0..b.n() {
            if let Some(p) = meet(li, b.line(j)) {
                return Some((i, j, p));
            }
        }
    }
    None
}

pub(super) fn note(notes: &mut Vec<Note>, kind: NoteKind, message: String, at: Option<Coord<f64>>) {
    tracing::warn!("{message}");
    notes.push(Note {
        kind,
        message,
        at: at.map(|c| [c.x, c.y]),
    });
}

pub(super) fn at_of(p: &Polygon<f64>) -> At {
    p.centroid()
        .map(|c| At::from(c.0))
        .unwrap_or(At(f64::NAN, f64::NAN))
}
