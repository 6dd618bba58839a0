//! Invariant checkers shared by the tests of every decomposition strategy: cells partition
//! the workspace, sweeps lie in free water one footprint apart, neighbouring cells' sweeps
//! neither overlap nor leave gaps, and free water is covered.

#![cfg(test)]

use crate::freespace::FreeSpace;
use crate::types::{Cell, Decomposition, Point, Sweep, Workspace};
use geo::{
    Area, BooleanOps, BoundingRect, Contains, Coord, Distance, Euclidean, Line, LineString,
    Polygon, Validation,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

pub(crate) fn workspace(name: &str, polygon: Polygon<f64>, footprint_m: f64) -> Workspace {
    Workspace {
        name: name.into(),
        footprint_m,
        polygon,
        origin: None,
        source: name.into(),
        boundary_open_water: false,
    }
}

/// Seeded random polygons with 0–3 holes, about 40 m across, at a 1 m footprint, plus
/// hand-made awkward shapes (an L, a comb, a rectangle with a hole).
pub(crate) fn test_workspaces(n_random: usize, seed: u64) -> Vec<Workspace> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::new();
    let ring = |v: &[(f64, f64)]| LineString::from(v.to_vec());
    out.push(workspace(
        "l-shape",
        Polygon::new(
            ring(&[
                (0., 0.),
                (30., 0.),
                (30., 10.),
                (10., 10.),
                (10., 20.),
                (0., 20.),
            ]),
            vec![],
        ),
        1.0,
    ));
    out.push(workspace(
        "comb",
        Polygon::new(
            ring(&[
                (0., 0.),
                (24., 0.),
                (24., 20.),
                (20., 20.),
                (20., 6.),
                (14., 6.),
                (14., 20.),
                (10., 20.),
                (10., 6.),
                (4., 6.),
                (4., 20.),
                (0., 20.),
            ]),
            vec![],
        ),
        1.0,
    ));
    out.push(workspace(
        "rect-hole",
        Polygon::new(
            ring(&[(0., 0.), (30., 0.), (30., 20.), (0., 20.)]),
            vec![ring(&[(10., 6.), (10., 14.), (20., 14.), (20., 6.)])],
        ),
        1.0,
    ));
    for i in 0..n_random {
        let p = crate::width::tests::random_polygon(&mut rng, 3);
        // Scale to ~40 m across so the debug-build tests stay fast.
        let p = geo::Scale::scale(&p, rng.gen_range(0.3..0.5));
        out.push(workspace(&format!("random-{seed}-{i}"), p, 1.0));
    }
    out
}

/// A seed workspace of params/workspaces/, through the validating loader.
pub(crate) fn seed_workspace(name: &str) -> Workspace {
    let path = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../params/workspaces")
        .join(format!("{name}.toml"));
    crate::workspace::load(&path, &Default::default())
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .workspace
}

/// The small seed workspaces (the bay is for the benchmark).
pub(crate) const SEEDS: [&str; 3] = ["fig8-left", "fig8-right", "fig5"];

/// All invariants except coverage (see [`check_coverage`]).
pub(crate) fn check_all(ws: &Workspace, d: &Decomposition) {
    check_partition(ws, &d.cells);
    check_sweeps_in_free_water(ws, &d.sweeps);
    check_spacing(ws, &d.cells, &d.sweeps);
    check_no_overlap(ws, &d.cells, &d.sweeps);
}

/// Cells are valid polygons inside the workspace, with no interior overlap, and their
/// areas sum to the workspace's.
pub(crate) fn check_partition(ws: &Workspace, cells: &[Cell]) {
    let total = ws.polygon.unsigned_area();
    let tol = 1e-7 * total.max(1.0);
    let mut sum = 0.0;
    for (i, c) in cells.iter().enumerate() {
        assert!(
            c.polygon.is_valid(),
            "{}: cell {i} is not a valid polygon: {:?}",
            ws.name,
            c.polygon.validation_errors()
        );
        let a = c.polygon.unsigned_area();
        assert!(a > 0.0, "{}: cell {i} has no area", ws.name);
        sum += a;
        let outside = c.polygon.difference(&ws.polygon).unsigned_area();
        assert!(
            outside < tol,
            "{}: cell {i} sticks out by {outside} m²",
            ws.name
        );
        assert!((0.0..std::f64::consts::PI).contains(&c.sweep_dir_rad));
        // The width at the cell's direction: its minimum, or more for a cell swept in
        // its direction of fewest sweeps.
        let (mw, _) = crate::width::min_width(&c.polygon);
        let at = crate::width::generalized_width(&c.polygon, c.sweep_dir_rad);
        assert!((at - c.min_width_m).abs() < 1e-6 * at.max(1.0));
        assert!(c.min_width_m >= mw - 1e-6 * mw.max(1.0));
    }
    assert!(
        (sum - total).abs() < tol,
        "{}: cell areas sum to {sum}, workspace has {total}",
        ws.name
    );
    let boxes: Vec<_> = cells.iter().map(|c| c.polygon.bounding_rect()).collect();
    for i in 0..cells.len() {
        for j in i + 1..cells.len() {
            let (Some(a), Some(b)) = (boxes[i], boxes[j]) else {
                continue;
            };
            if a.max().x < b.min().x
                || b.max().x < a.min().x
                || a.max().y < b.min().y
                || b.max().y < a.min().y
            {
                continue;
            }
            let overlap = cells[i]
                .polygon
                .intersection(&cells[j].polygon)
                .unsigned_area();
            assert!(
                overlap < tol,
                "{}: cells {i} and {j} overlap by {overlap} m²",
                ws.name
            );
        }
    }
}

/// Every sweep lies in the free space (the workspace shrunk by half a footprint).
pub(crate) fn check_sweeps_in_free_water(ws: &Workspace, sweeps: &[Sweep]) {
    let fs = FreeSpace::new(ws);
    for (k, s) in sweeps.iter().enumerate() {
        assert!(
            fs.contains_segment(s.a, s.b),
            "{}: sweep {k} {s:?} leaves free water",
            ws.name
        );
    }
}

fn frame(phi: f64) -> impl Fn(Point) -> (f64, f64) {
    let (sn, cs) = phi.sin_cos();
    move |p: Point| (p.x * cs + p.y * sn, -p.x * sn + p.y * cs)
}

/// Within a cell, sweeps run along the cell's direction, lie inside it, and sit on lines
/// exactly one footprint apart, counted from half a footprint above the cell's lowest
/// vertex, except the last line, half a footprint below the highest.
pub(crate) fn check_spacing(ws: &Workspace, cells: &[Cell], sweeps: &[Sweep]) {
    let w = ws.footprint_m;
    for (ci, c) in cells.iter().enumerate() {
        let f = frame(c.sweep_dir_rad);
        let hs: Vec<f64> = c.polygon.exterior().0.iter().map(|&p| f(p).1).collect();
        let lo = hs.iter().cloned().fold(f64::INFINITY, f64::min);
        let hi = hs.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mut offsets: Vec<f64> = Vec::new();
        for s in sweeps.iter().filter(|s| s.cell == ci) {
            let (a, b) = (f(s.a), f(s.b));
            assert!(
                (a.1 - b.1).abs() < 1e-6,
                "{}: sweep {s:?} not along its cell",
                ws.name
            );
            assert!(b.0 > a.0, "{}: sweep {s:?} runs backwards", ws.name);
            let mid = Coord {
                x: 0.5 * (s.a.x + s.b.x),
                y: 0.5 * (s.a.y + s.b.y),
            };
            assert!(
                c.polygon.contains(&geo::Point::from(mid))
                    || Euclidean.distance(&geo::Point::from(mid), c.polygon.exterior()) < 1e-6,
                "{}: sweep {s:?} outside its cell {ci}",
                ws.name
            );
            offsets.push(a.1);
        }
        offsets.sort_by(f64::total_cmp);
        offsets.dedup_by(|x, y| (*x - *y).abs() < 1e-6);
        // Lines are on the footprint grid from one extreme of the cell (either: the sweep
        // generator keeps the better of the two anchors), the line furthest from it at
        // half a footprint inside the other.
        let n = offsets.len();
        let on_grid_from = |h: f64, anchor: f64, other: f64, last: bool| {
            let k = (h - anchor).abs() / w - 0.5;
            let on_grid = (k - k.round()).abs() < 1e-6;
            let far = last && ((h - other).abs() - 0.5 * w).abs() < 1e-6;
            let middle = hi - lo <= w && (h - 0.5 * (lo + hi)).abs() < 1e-6;
            on_grid || far || middle
        };
        let from_lo = offsets
            .iter()
            .enumerate()
            .all(|(i, &h)| on_grid_from(h, lo, hi, i + 1 == n));
        let from_hi = offsets
            .iter()
            .enumerate()
            .all(|(i, &h)| on_grid_from(h, hi, lo, i == 0));
        assert!(
            from_lo || from_hi,
            "{}: cell {ci} sweep lines {offsets:?} off the footprint grid from {lo} and from {hi}",
            ws.name
        );
        for (i, h) in offsets.iter().enumerate() {
            if i > 0 {
                let gap = h - offsets[i - 1];
                assert!(
                    gap <= w + 1e-6,
                    "{}: cell {ci} line gap {gap} > footprint",
                    ws.name
                );
            }
        }
    }
}

/// Sweeps of different cells never overlap: collinear sweeps share at most an end point,
/// others do not cross.
pub(crate) fn check_no_overlap(ws: &Workspace, cells: &[Cell], sweeps: &[Sweep]) {
    let _ = cells;
    for i in 0..sweeps.len() {
        for j in i + 1..sweeps.len() {
            let (p, q) = (&sweeps[i], &sweeps[j]);
            if p.cell == q.cell {
                continue;
            }
            let (l1, l2) = (Line::new(p.a, p.b), Line::new(q.a, q.b));
            if let Some(x) = geo::line_intersection::line_intersection(l1, l2) {
                match x {
                    geo::line_intersection::LineIntersection::SinglePoint {
                        intersection, ..
                    } => {
                        // Sweeps of neighbouring cells may meet end to end on their cut.
                        let x = geo::Point::from(intersection);
                        let near_end = [p.a, p.b, q.a, q.b]
                            .iter()
                            .any(|&e| Euclidean.distance(&x, &geo::Point::from(e)) < 1e-6);
                        assert!(near_end, "{}: sweeps {i} and {j} cross at {x:?}", ws.name);
                    }
                    geo::line_intersection::LineIntersection::Collinear { intersection } => {
                        let len = Euclidean.distance(
                            &geo::Point::from(intersection.start),
                            &geo::Point::from(intersection.end),
                        );
                        assert!(
                            len < 1e-6,
                            "{}: sweeps {i} and {j} overlap by {len} m",
                            ws.name
                        );
                    }
                }
            }
        }
    }
}

/// Every sampled point of free water at least a footprint from the workspace boundary lies
/// within `max_dist_footprints` footprints of a sweep (½ means full coverage by a circular
/// footprint; at cuts between cells swept in different directions up to one footprint is
/// allowed: neighbouring sweeps then leave no gap wider than the footprint).
pub(crate) fn check_coverage(ws: &Workspace, d: &Decomposition, max_dist_footprints: f64) {
    let w = ws.footprint_m;
    let Some(bb) = ws.polygon.bounding_rect() else {
        return;
    };
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let boundary: Vec<&LineString<f64>> = std::iter::once(ws.polygon.exterior())
        .chain(ws.polygon.interiors())
        .collect();
    let mut checked = 0;
    for _ in 0..3000 {
        let p = geo::Point::new(
            rng.gen_range(bb.min().x..bb.max().x),
            rng.gen_range(bb.min().y..bb.max().y),
        );
        if !ws.polygon.contains(&p) || boundary.iter().any(|r| Euclidean.distance(&p, *r) < w) {
            continue;
        }
        checked += 1;
        let dist = d
            .sweeps
            .iter()
            .map(|s| Euclidean.distance(&p, &Line::new(s.a, s.b)))
            .fold(f64::INFINITY, f64::min);
        assert!(
            dist <= max_dist_footprints * w + 1e-6,
            "{}: point {:?} is {dist} m from the nearest sweep",
            ws.name,
            p
        );
    }
    assert!(
        checked >= 100,
        "{}: only {checked} coverage samples",
        ws.name
    );
}
