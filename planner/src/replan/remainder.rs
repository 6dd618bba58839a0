//! The geometry of a replan: discovered obstacles grown by their clearance, the swath of
//! the flown track, and what of the water is left, split into what the new plan sweeps,
//! what it leaves (slivers, corners) and what became unreachable.
//!
//! All of it is polygon booleans and buffers (geo's i_overlay), on outlines simplified to
//! a small tolerance so that the later stages (decomposition, visibility graph) see
//! tens of vertices, not thousands.

use super::{DiscoveredObstacle, ReplanError};
use crate::types::Point;
use geo::algorithm::buffer::{BufferStyle, LineCap, LineJoin};
use geo::orient::{Direction, Orient};
use geo::{
    Area, BooleanOps, Buffer, ConvexHull, Coord, LineString, MultiPolygon, Polygon,
    RemoveRepeatedPoints, Simplify, Validation,
};

/// Chord angle of the arcs around a grown obstacle, radians: 0.5 gives 13 chords a full
/// turn (geo's default 0.2 would give 32, each one more vertex for the decomposition and
/// the visibility graph). The buffer distance is divided by cos(angle / 2) so that the
/// chords, not only their ends, keep the clearance: the grown outline contains every
/// point within the clearance of the obstacle (and at most 3.2 % of it more).
pub const GROW_JOIN_RAD: f64 = 0.5;

/// The obstacle's outline as the caller gave it, checked: finite vertices, a positive
/// and finite clearance, a simple ring when it has area. Returns the polygon, or the
/// points of a degenerate one (a single sonar return, a wall seen edge-on), which is
/// grown as a disc or a capsule.
pub(crate) enum Outline {
    Area(Polygon<f64>),
    Points(Vec<Coord<f64>>),
}

pub(crate) fn outline(i: usize, o: &DiscoveredObstacle) -> Result<Outline, ReplanError> {
    let bad = |detail: String| Err(ReplanError::Obstacle { index: i, detail });
    if !(o.clearance_m.is_finite() && o.clearance_m >= 0.0) {
        return bad(format!(
            "clearance_m must be a non-negative number of metres, got {}",
            o.clearance_m
        ));
    }
    if o.ring.is_empty() {
        return bad("ring has no vertices".into());
    }
    let mut pts: Vec<Coord<f64>> = Vec::with_capacity(o.ring.len());
    for (k, p) in o.ring.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return bad(format!(
                "vertex {k}: coordinate is not finite ({}, {})",
                p[0], p[1]
            ));
        }
        let c = Coord { x: p[0], y: p[1] };
        if pts.last() != Some(&c) {
            pts.push(c);
        }
    }
    if pts.len() > 1 && pts.first() == pts.last() {
        pts.pop();
    }
    let poly = Polygon::new(LineString::from(pts.clone()), vec![]);
    // No area (one point, two, or collinear ones): a disc or capsule of the clearance.
    let scale = pts
        .iter()
        .map(|p| p.x.abs().max(p.y.abs()))
        .fold(1.0, f64::max);
    let hull = geo::MultiPoint::from(pts.clone()).convex_hull();
    if pts.len() < 3 || hull.unsigned_area() <= 1e-12 * scale * scale {
        if o.clearance_m <= 0.0 {
            return bad(format!(
                "ring of {} distinct vertices has no area; a point or line obstacle needs a \
                 positive clearance_m",
                pts.len()
            ));
        }
        return Ok(Outline::Points(pts));
    }
    if let Err(e) = poly.check_validation() {
        return bad(format!("ring is not a simple polygon: {e}"));
    }
    Ok(Outline::Area(poly.orient(Direction::Default)))
}

/// The obstacle grown by its clearance (see [`GROW_JOIN_RAD`]).
pub(crate) fn grow(outline: &Outline, clearance_m: f64) -> MultiPolygon<f64> {
    let d = clearance_m / (0.5 * GROW_JOIN_RAD).cos();
    let style = || {
        BufferStyle::new(d)
            .line_join(LineJoin::Round(GROW_JOIN_RAD))
            .line_cap(LineCap::Round(GROW_JOIN_RAD))
    };
    match outline {
        Outline::Area(p) if clearance_m <= 0.0 => MultiPolygon(vec![p.clone()]),
        Outline::Area(p) => p.buffer_with_style(style()),
        Outline::Points(pts) if pts.len() == 1 => geo::Point(pts[0]).buffer_with_style(style()),
        Outline::Points(pts) => LineString::from(pts.clone()).buffer_with_style(style()),
    }
}

/// The swath of the flown track: every point within `radius_m` of it (as
/// [`crate::coverage`] counts covered water), the track first simplified to `tol_m`.
pub(crate) fn swath(track: &[Point], radius_m: f64, tol_m: f64) -> MultiPolygon<f64> {
    let mut pts: Vec<Point> = Vec::with_capacity(track.len());
    for &p in track {
        if pts.last() != Some(&p) {
            pts.push(p);
        }
    }
    match pts.len() {
        0 => MultiPolygon(vec![]),
        1 => geo::Point(pts[0]).buffer(radius_m),
        _ => {
            let line = LineString::from(pts);
            let line = if tol_m > 0.0 {
                line.simplify(tol_m)
            } else {
                line
            };
            line.buffer(radius_m)
        }
    }
}

/// Morphological opening by a disc of diameter `width_m`: what is left once every part
/// thinner than `width_m` is removed (eroded by half, grown back, kept inside `mp`).
pub(crate) fn opening(mp: &MultiPolygon<f64>, width_m: f64) -> MultiPolygon<f64> {
    if width_m <= 0.0 || mp.0.is_empty() {
        return mp.clone();
    }
    let eroded = mp.buffer(-0.5 * width_m);
    if eroded.0.is_empty() {
        return eroded;
    }
    eroded.buffer(0.5 * width_m).intersection(mp)
}

/// `p` with its rings simplified to `tol_m` when that leaves a valid polygon, oriented as
/// a workspace (exterior counter-clockwise, holes clockwise) and without repeated
/// vertices; holes that vanish are dropped.
pub(crate) fn tidy(p: &Polygon<f64>, tol_m: f64) -> Polygon<f64> {
    let clean = |q: &Polygon<f64>| {
        let q = q.remove_repeated_points();
        let holes: Vec<LineString<f64>> = q
            .interiors()
            .iter()
            .filter(|h| h.0.len() >= 4 && Polygon::new((*h).clone(), vec![]).unsigned_area() > 0.0)
            .cloned()
            .collect();
        Polygon::new(q.exterior().clone(), holes).orient(Direction::Default)
    };
    let base = clean(p);
    if tol_m <= 0.0 {
        return base;
    }
    let simple = clean(&base.simplify(tol_m));
    let (a0, a1) = (base.unsigned_area(), simple.unsigned_area());
    // Simplification moves an edge by at most tol: the area may change by about
    // perimeter · tol; more than that, or an invalid ring, and the original is kept.
    let perimeter: f64 = std::iter::once(base.exterior())
        .chain(base.interiors())
        .map(|r| r.lines().map(|l| l.dx().hypot(l.dy())).sum::<f64>())
        .sum();
    if simple.exterior().0.len() >= 4
        && simple.is_valid()
        && (a1 - a0).abs() <= perimeter * tol_m + 1e-9
    {
        simple
    } else {
        base
    }
}

/// Total area of polygons, square metres.
pub(crate) fn area_m2(polys: &[Polygon<f64>]) -> f64 {
    polys.iter().map(|p| p.unsigned_area()).sum::<f64>() + 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ob(ring: &[[f64; 2]], c: f64) -> DiscoveredObstacle {
        DiscoveredObstacle {
            ring: ring.to_vec(),
            clearance_m: c,
        }
    }

    #[test]
    fn grown_obstacles_keep_their_clearance_everywhere() {
        use geo::{Contains, Distance, Euclidean};
        let sq = ob(&[[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [0.0, 1.0]], 0.5);
        let g = grow(&outline(0, &sq).unwrap(), 0.5);
        let poly = Polygon::new(
            LineString::from(vec![(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)]),
            vec![],
        );
        // Every point within the clearance is inside, on a ring of test points at 0.499 m.
        for k in 0..720 {
            let a = k as f64 * std::f64::consts::TAU / 720.0;
            let c = geo::Point::new(1.0 + 1.499 * a.cos(), 0.5 + 0.999 * a.sin());
            let d = Euclidean.distance(&c, &poly);
            if d <= 0.499 {
                assert!(g.contains(&c), "{c:?} at {d} m not inside");
            }
        }
        // ... and not much more: area within 4 % of the exact offset (2 + 2·3·0.5 + π/4).
        let exact = 2.0 + 3.0 + std::f64::consts::PI * 0.25;
        assert!(
            g.unsigned_area() > exact && g.unsigned_area() < exact * 1.04,
            "{}",
            g.unsigned_area()
        );
        // Points and lines grow to discs and capsules (chords outside the exact ones).
        let pi = std::f64::consts::PI;
        let pt = grow(&outline(1, &ob(&[[5.0, 5.0]], 1.0)).unwrap(), 1.0);
        assert!(pt.unsigned_area() > pi && pt.unsigned_area() < 1.07 * pi);
        let line = grow(
            &outline(2, &ob(&[[0.0, 0.0], [4.0, 0.0], [2.0, 0.0]], 0.5)).unwrap(),
            0.5,
        );
        let exact = 4.0 + pi * 0.25;
        let a = line.unsigned_area();
        assert!(a > exact && a < 1.07 * exact, "{a}");
    }

    #[test]
    fn bad_obstacles_are_named() {
        let e = |o: DiscoveredObstacle| match outline(3, &o) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("accepted"),
        };
        let m = e(ob(&[[0.0, 0.0], [f64::NAN, 1.0], [1.0, 1.0]], 0.5));
        assert!(m.contains("obstacle 3") && m.contains("vertex 1"), "{m}");
        let m = e(ob(&[[0.0, 0.0], [2.0, 2.0], [2.0, 0.0], [0.0, 1.0]], 0.5));
        assert!(m.contains("obstacle 3") && m.contains("simple"), "{m}");
        let m = e(ob(&[[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]], -1.0));
        assert!(m.contains("clearance_m"), "{m}");
        let m = e(ob(&[[0.0, 0.0]], 0.0));
        assert!(m.contains("positive clearance"), "{m}");
        let m = e(ob(&[], 0.5));
        assert!(m.contains("no vertices"), "{m}");
    }

    #[test]
    fn opening_removes_slivers_and_keeps_bodies() {
        // A 10 × 10 square with a 0.3 m-wide, 10 m-long strip attached.
        let body = Polygon::new(
            LineString::from(vec![
                (0.0, 0.0),
                (10.0, 0.0),
                (10.0, 10.0),
                (10.3, 10.0),
                (10.3, 20.0),
                (10.0, 20.0),
                (10.0, 10.0),
                (0.0, 10.0),
            ]),
            vec![],
        )
        .orient(Direction::Default);
        let open = opening(&MultiPolygon(vec![body]), 0.5);
        let a = open.unsigned_area();
        // The strip (3 m²) is gone, the square (less its rounded corners' tips) is kept.
        assert!(a < 100.0 && a > 99.9, "{a}");
    }

    #[test]
    fn the_swath_is_the_covered_band() {
        let track = [
            Point { x: 0.0, y: 0.0 },
            Point { x: 10.0, y: 0.0 },
            Point { x: 10.0, y: 1.0 },
            Point { x: 0.0, y: 1.0 },
        ];
        let s = swath(&track, 0.5, 0.01);
        // Two 10 m strips one footprint apart, joined: the 10 × 2 m band, the half
        // capsule beyond x = 10 (0.5 + π/8) and two half discs before x = 0 (π/4).
        let a = s.unsigned_area();
        let want = 20.5 + 3.0 * std::f64::consts::PI / 8.0;
        assert!((a - want).abs() < 0.02, "{a} vs {want}");
        assert_eq!(s.0.len(), 1);
        assert!(swath(&[], 0.5, 0.0).0.is_empty());
    }
}
