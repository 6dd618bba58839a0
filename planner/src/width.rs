//! Generalized width A(φ) of a polygon with holes (Bochkarev & Smith's "altitude", the
//! paper's Fig. 4) and its minimum over all sweep directions.
//!
//! Sweep lines run along `d = (cos φ, sin φ)`; the width is measured across them, along
//! `n = (−sin φ, cos φ)`. With k(h) the number of intervals in which the sweep line at offset
//! h meets the polygon, A(φ) = ∫ k(h) dh, so A(φ)/w approximates the number of sweeps at
//! footprint w. Two exact computations are given: the O(n) closed form
//! ([`generalized_width`]) used everywhere, and the event sweep of the paper's Fig. 4
//! ([`generalized_width_events`]) that checks it.
//!
//! # Units
//! Widths are in the polygon's units (metres for workspaces), angles in radians measured in
//! the (x, y) plane from the x axis towards the y axis.

use geo::{Coord, LineString, Polygon};
use std::f64::consts::PI;

/// Generalized width for sweep lines along `sweep_dir_rad`, by the closed form
/// A(φ) = ½ Σ_e |e|·|sin(θ_e − φ)| over every edge of the exterior and the holes.
///
/// A generic sweep line crosses the boundary 2·k(h) times, and an edge e contributes
/// |e|·|sin(θ_e − φ)| to ∫ (number of crossings) dh, hence the ½.
///
/// # Examples
/// ```
/// use geo::polygon;
/// use planner::width::generalized_width;
/// let rect = polygon![(x: 0., y: 0.), (x: 30., y: 0.), (x: 30., y: 20.), (x: 0., y: 20.)];
/// // Sweeps along x are stacked across y: 20 m wide.
/// assert!((generalized_width(&rect, 0.0) - 20.0).abs() < 1e-12);
/// assert!((generalized_width(&rect, std::f64::consts::FRAC_PI_2) - 30.0).abs() < 1e-12);
/// ```
pub fn generalized_width(poly: &Polygon<f64>, sweep_dir_rad: f64) -> f64 {
    let (s, c) = sweep_dir_rad.sin_cos();
    let mut sum = 0.0;
    for ring in rings(poly) {
        for w in ring.0.windows(2) {
            let (ex, ey) = (w[1].x - w[0].x, w[1].y - w[0].y);
            // |e|·|sin(θ_e − φ)| = |e × d|.
            sum += (ex * s - ey * c).abs();
        }
    }
    0.5 * sum
}

/// Generalized width by the event sweep of the paper's Fig. 4 (Huang 2001): vertices sorted
/// by their offset h across the sweep lines; k(h) rises by one at an Open or Split vertex
/// (both neighbours further along), falls by one at a Close or Merge vertex (both behind),
/// and A = Σ k·Δh.
///
/// Vertices on an edge parallel to the sweep lines: vertices are ordered by (h, s), s the
/// position along the sweep line, i.e. the sweep line is tilted by an infinitesimal angle.
/// This is the same as walking along the parallel chain to its first non-parallel
/// neighbours and classifying the chain as one vertex; since A(φ) is continuous, the
/// result is the exact A(φ).
pub fn generalized_width_events(poly: &Polygon<f64>, sweep_dir_rad: f64) -> f64 {
    let (sn, cs) = sweep_dir_rad.sin_cos();
    let key = |p: &Coord<f64>| (-p.x * sn + p.y * cs, p.x * cs + p.y * sn);
    let ahead = |a: (f64, f64), b: (f64, f64)| a.0 > b.0 || (a.0 == b.0 && a.1 > b.1);
    let mut events: Vec<(f64, i32)> = Vec::new();
    for ring in rings(poly) {
        let pts = ring_vertices(ring);
        let n = pts.len();
        if n < 3 {
            continue;
        }
        for i in 0..n {
            let v = key(&pts[i]);
            let prev = key(&pts[(i + n - 1) % n]);
            let next = key(&pts[(i + 1) % n]);
            let (pa, na) = (ahead(prev, v), ahead(next, v));
            if pa && na {
                events.push((v.0, 1)); // Open or Split
            } else if !pa && !na {
                events.push((v.0, -1)); // Close or Merge
            }
        }
    }
    events.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut k = 0i64;
    let mut area = 0.0;
    let mut last_h = events.first().map_or(0.0, |e| e.0);
    for (h, dk) in events {
        area += k as f64 * (h - last_h);
        last_h = h;
        k += dk as i64;
    }
    area
}

/// Minimum generalized width over all sweep directions, and the direction (in [0, π))
/// where it is attained.
///
/// Exact: each term |e|·|sin(θ_e − φ)| is concave between its zeros (φ = θ_e mod π), so A is
/// piecewise concave with breakpoints at the edge directions and its minimum lies at one of
/// them. Among directions whose widths tie (within 1e-9 relative) the smallest angle wins,
/// so the choice is deterministic.
///
/// # Examples
/// ```
/// use geo::polygon;
/// use planner::width::min_width;
/// let rect = polygon![(x: 0., y: 0.), (x: 30., y: 0.), (x: 30., y: 20.), (x: 0., y: 20.)];
/// let (w, dir) = min_width(&rect);
/// assert!((w - 20.0).abs() < 1e-12 && dir.abs() < 1e-12);
/// ```
pub fn min_width(poly: &Polygon<f64>) -> (f64, f64) {
    // Edges as vectors e' of angle θ' ∈ [0, π), sorted by θ'. For φ ∈ [0, π),
    // e' × d = |e'|·sin(φ − θ') is ≥ 0 exactly when θ' ≤ φ, so
    // A(φ) = ½ [(S_≤ − S_>) × d] with S_≤, S_> the sums of e' on either side of φ:
    // all candidate directions in O(n log n) with prefix sums.
    let mut es: Vec<(f64, f64, f64)> = Vec::new();
    for ring in rings(poly) {
        for w in ring.0.windows(2) {
            let (ex, ey) = (w[1].x - w[0].x, w[1].y - w[0].y);
            let len = ex.hypot(ey);
            if len > 0.0 {
                let a = normalize_dir(ey.atan2(ex));
                es.push((a, len * a.cos(), len * a.sin()));
            }
        }
    }
    if es.is_empty() {
        return (0.0, 0.0);
    }
    es.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (tx, ty) = es.iter().fold((0.0, 0.0), |(x, y), e| (x + e.1, y + e.2));
    let mut best = (f64::INFINITY, 0.0);
    let (mut px, mut py) = (0.0, 0.0);
    let mut i = 0;
    while i < es.len() {
        let phi = es[i].0;
        // The group of edges parallel to φ contributes nothing; put it on the ≤ side.
        while i < es.len() && es[i].0 - phi < 1e-12 {
            px += es[i].1;
            py += es[i].2;
            i += 1;
        }
        let (sn, cs) = phi.sin_cos();
        let (dx, dy) = (px - (tx - px), py - (ty - py));
        let a = 0.5 * (dx * sn - dy * cs);
        if a < best.0 * (1.0 - 1e-9) - 1e-12 {
            best = (a, phi);
        }
    }
    // Exact value at the chosen direction by the closed form.
    (generalized_width(poly, best.1), best.1)
}

/// Distinct edge directions of all rings, reduced to [0, π) and sorted.
pub fn edge_directions(poly: &Polygon<f64>) -> Vec<f64> {
    let mut dirs: Vec<f64> = Vec::new();
    for ring in rings(poly) {
        for w in ring.0.windows(2) {
            let (ex, ey) = (w[1].x - w[0].x, w[1].y - w[0].y);
            if ex == 0.0 && ey == 0.0 {
                continue;
            }
            dirs.push(normalize_dir(ey.atan2(ex)));
        }
    }
    dirs.sort_by(f64::total_cmp);
    dirs.dedup_by(|a, b| (*a - *b).abs() < 1e-12);
    // π wraps to 0.
    if dirs.len() > 1 && (PI - dirs[dirs.len() - 1]) < 1e-12 {
        dirs.pop();
    }
    dirs
}

/// Reduces an angle to [0, π): a sweep direction and its reverse are the same.
pub fn normalize_dir(phi: f64) -> f64 {
    let r = phi.rem_euclid(PI);
    if r >= PI { 0.0 } else { r }
}

fn rings(poly: &Polygon<f64>) -> impl Iterator<Item = &LineString<f64>> {
    std::iter::once(poly.exterior()).chain(poly.interiors())
}

/// Ring vertices without the closing vertex and without consecutive repeats.
fn ring_vertices(ring: &LineString<f64>) -> Vec<Coord<f64>> {
    let mut pts: Vec<Coord<f64>> = Vec::with_capacity(ring.0.len());
    for &p in &ring.0 {
        if pts.last() != Some(&p) {
            pts.push(p);
        }
    }
    while pts.len() > 1 && pts.first() == pts.last() {
        pts.pop();
    }
    pts
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use geo::{Contains, Intersects};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Random simple polygon with up to `max_holes` disjoint holes: a star-shaped exterior
    /// (radii jittered around a circle) and small star-shaped holes placed well inside.
    pub(crate) fn random_polygon(rng: &mut ChaCha8Rng, max_holes: usize) -> Polygon<f64> {
        let star = |rng: &mut ChaCha8Rng, cx: f64, cy: f64, r: f64, n: usize, ccw: bool| {
            let mut pts: Vec<(f64, f64)> = (0..n)
                .map(|i| {
                    let t = 2.0 * PI * (i as f64 + rng.gen_range(-0.3..0.3)) / n as f64;
                    let rr = r * rng.gen_range(0.45..1.0);
                    (cx + rr * t.cos(), cy + rr * t.sin())
                })
                .collect();
            if !ccw {
                pts.reverse();
            }
            LineString::from(pts)
        };
        let n = rng.gen_range(3..14);
        let ext = star(rng, 0.0, 0.0, 50.0, n, true);
        let outer = Polygon::new(ext.clone(), vec![]);
        // Holes: small stars, kept only when strictly inside the exterior and clear of
        // the holes already placed.
        let nh = rng.gen_range(0..=max_holes);
        let mut holes: Vec<Polygon<f64>> = Vec::new();
        for _ in 0..40 * nh {
            if holes.len() == nh {
                break;
            }
            let (cx, cy) = (rng.gen_range(-30.0..30.0), rng.gen_range(-30.0..30.0));
            let m = rng.gen_range(3..7);
            let r = rng.gen_range(2.0..8.0);
            let hole = Polygon::new(star(rng, cx, cy, r, m, false), vec![]);
            if outer.contains(&hole) && holes.iter().all(|h| !h.intersects(&hole)) {
                holes.push(hole);
            }
        }
        Polygon::new(
            ext,
            holes.into_iter().map(|h| h.exterior().clone()).collect(),
        )
    }

    /// ∫ k(h) dh by brute force: count the intervals of many sweep lines (midpoint rule).
    fn brute_force_width(poly: &Polygon<f64>, phi: f64, samples: usize) -> f64 {
        let (sn, cs) = phi.sin_cos();
        let h = |p: &Coord<f64>| -p.x * sn + p.y * cs;
        let s = |p: &Coord<f64>| p.x * cs + p.y * sn;
        let all: Vec<f64> = rings(poly).flat_map(|r| r.0.iter().map(h)).collect();
        let (lo, hi) = all
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| {
                (a.min(x), b.max(x))
            });
        let dh = (hi - lo) / samples as f64;
        let mut total = 0.0;
        for i in 0..samples {
            let y = lo + (i as f64 + 0.5) * dh;
            let mut xs: Vec<f64> = Vec::new();
            for ring in rings(poly) {
                for w in ring.0.windows(2) {
                    let (h0, h1) = (h(&w[0]), h(&w[1]));
                    if (h0 > y) != (h1 > y) {
                        let t = (y - h0) / (h1 - h0);
                        xs.push(s(&w[0]) + t * (s(&w[1]) - s(&w[0])));
                    }
                }
            }
            // Crossings come in pairs; each pair is one interval.
            total += (xs.len() / 2) as f64 * dh;
        }
        total
    }

    #[test]
    fn closed_form_and_event_sweep_match_brute_force_on_random_polygons() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..60 {
            let poly = random_polygon(&mut rng, 3);
            let phi = rng.gen_range(0.0..PI);
            let closed = generalized_width(&poly, phi);
            let events = generalized_width_events(&poly, phi);
            assert!(
                (closed - events).abs() < 1e-9 * closed.max(1.0),
                "closed {closed} vs events {events}"
            );
            let brute = brute_force_width(&poly, phi, 20_000);
            // Midpoint rule over ~100 m with 20 000 lines: error ≲ a few lines' height
            // per event vertex.
            assert!(
                (closed - brute).abs() < 0.02 * closed.max(1.0),
                "closed {closed} vs brute force {brute}"
            );
        }
    }

    #[test]
    fn event_sweep_handles_edges_parallel_to_the_sweep_lines() {
        // Axis-aligned polygons swept along x and y: every vertex sits on a parallel edge.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..30 {
            // A staircase-ish orthogonal polygon with an orthogonal hole.
            let w = rng.gen_range(10.0..40.0f64).round();
            let hgt = rng.gen_range(10.0..40.0f64).round();
            let nx = rng.gen_range(1.0..w / 2.0).round();
            let ny = rng.gen_range(1.0..hgt / 2.0).round();
            let ext = LineString::from(vec![
                (0.0, 0.0),
                (w, 0.0),
                (w, hgt - ny),
                (w - nx, hgt - ny),
                (w - nx, hgt),
                (0.0, hgt),
            ]);
            let hole = LineString::from(vec![(2.0, 2.0), (2.0, 4.0), (5.0, 4.0), (5.0, 2.0)]);
            let poly = Polygon::new(ext, vec![hole]);
            for phi in [0.0, PI / 2.0] {
                let closed = generalized_width(&poly, phi);
                let events = generalized_width_events(&poly, phi);
                assert!((closed - events).abs() < 1e-9, "{closed} vs {events}");
            }
            // Across x lines (φ = 0): height plus the hole's height (two intervals there).
            assert!((generalized_width(&poly, 0.0) - (hgt + 2.0)).abs() < 1e-9);
        }
    }

    #[test]
    fn prefix_sum_minimum_equals_evaluating_every_edge_direction() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..200 {
            let poly = random_polygon(&mut rng, 3);
            let (best, _) = min_width(&poly);
            let direct = edge_directions(&poly)
                .into_iter()
                .map(|phi| generalized_width(&poly, phi))
                .fold(f64::INFINITY, f64::min);
            assert!((best - direct).abs() < 1e-9 * direct, "{best} vs {direct}");
        }
    }

    #[test]
    fn minimum_over_edge_directions_matches_dense_scan() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for _ in 0..25 {
            let poly = random_polygon(&mut rng, 2);
            let (best, dir) = min_width(&poly);
            assert!((0.0..PI).contains(&dir));
            assert!((generalized_width(&poly, dir) - best).abs() < 1e-9);
            // Dense 0.01° scan: never below the exact minimum; its best is close to it.
            let steps = 18_000;
            let mut scan = f64::INFINITY;
            for i in 0..steps {
                let phi = PI * i as f64 / steps as f64;
                let a = generalized_width(&poly, phi);
                assert!(a >= best - 1e-9, "scan {a} at {phi} below minimum {best}");
                scan = scan.min(a);
            }
            // A's slope is at most the perimeter; a 0.005° half-step bounds the gap.
            let perimeter: f64 = rings(&poly)
                .flat_map(|r| {
                    r.0.windows(2)
                        .map(|w| (w[1] - w[0]).x.hypot((w[1] - w[0]).y))
                })
                .sum();
            assert!(scan - best <= perimeter * (0.005f64).to_radians() + 1e-9);
        }
    }

    #[derive(serde::Deserialize)]
    struct MapFile {
        maps: std::collections::BTreeMap<String, MapEntry>,
    }
    #[derive(serde::Deserialize)]
    struct MapEntry {
        exterior: Vec<[f64; 2]>,
        holes: Vec<Vec<[f64; 2]>>,
        min_altitude: f64,
    }

    /// Bochkarev & Smith's polygon library with the minimum altitudes stored beside each map.
    pub(crate) fn bochkarev_maps() -> Vec<(String, Polygon<f64>, f64)> {
        // CARGO_MANIFEST_DIR/../../shared on main; a worktree sits one level deeper, so
        // look in the ancestors' `shared/` folders.
        let rel = "shared/planner-maps/bochkarev-maps.json";
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .skip(2)
            .map(|d| d.join(rel))
            .find(|p| p.exists())
            .unwrap_or_else(|| panic!("{rel} not found above {}", env!("CARGO_MANIFEST_DIR")));
        let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
        let file: MapFile = serde_json::from_str(&text).expect("bochkarev-maps.json");
        let ring =
            |v: &[[f64; 2]]| LineString::from(v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>());
        file.maps
            .into_iter()
            .map(|(name, m)| {
                let poly =
                    Polygon::new(ring(&m.exterior), m.holes.iter().map(|h| ring(h)).collect());
                (name, poly, m.min_altitude)
            })
            .collect()
    }

    #[test]
    fn bochkarev_maps_minimum_widths() {
        let maps = bochkarev_maps();
        assert_eq!(maps.len(), 8, "all maps of the library are checked");
        for (name, poly, expected) in maps {
            let (best, dir) = min_width(&poly);
            assert!(
                (best - expected).abs() < 1e-9,
                "map {name}: minimum width {best}, library says {expected}"
            );
            assert!(
                (generalized_width_events(&poly, dir) - best).abs() < 1e-11,
                "map {name}: event sweep disagrees at the minimum"
            );
            for i in 0..18_000 {
                let phi = PI * i as f64 / 18_000.0;
                let a = generalized_width(&poly, phi);
                assert!((a - generalized_width_events(&poly, phi)).abs() < 1e-11);
                assert!(
                    a >= best - 1e-9,
                    "map {name}: scan {a} at {phi} below {best}"
                );
            }
        }
    }
}
