//! Sweep generation: each cell filled with straight sweep segments R one footprint apart
//! in the cell's best direction, lying in the free space (the workspace shrunk by half a
//! footprint, obstacles grown), so that every point of free water lies within about half a
//! footprint of a sweep.
//!
//! Lines are placed at offsets (k − ½)·w across the cell from its extreme vertex along the
//! normal `n = (−sin φ, cos φ)`, k = 1, 2, …, and the last line is moved to half a
//! footprint inside the opposite extreme, so the far margin is covered too (that one gap is
//! in (tol, w], all others are exactly w, tol = [`LINE_TOL_M`]). The family anchored at the
//! opposite extreme is tried too, and the one with fewer sweeps (then more length) kept. A
//! line meeting the cell in several intervals gives several sweeps.
//!
//! # Exact under rigid motion
//! A rotated or translated workspace is the same workspace, but its coordinates carry
//! rounding (from the rotation, from lon/lat projection, from a file's decimals) of 1e-15
//! to 1e-4 m, and the sweep set is degenerate exactly where that rounding lands: the last
//! line of a cell whose width is a whole number of footprints, and a line half a footprint
//! from an edge parallel to it (the first and last lines, and every line beside a
//! rectangular obstacle); and which extreme is "low" depends on whether the frame's
//! rotation wraps φ past π, hence both anchors. The two decisions use one tolerance, [`LINE_TOL_M`], the
//! slack [`FreeSpace`](crate::freespace::FreeSpace) containment already allows: the last
//! line is added only if more than tol would stay uncovered without it (else a 5e-5 m
//! gap gave a second sweep on top of the previous one, one extra turn and the line flown
//! twice), and an edge whose capsule the line only grazes (comes no closer than r − tol)
//! does not cut it (else a line 1e-9 m too close to a parallel obstacle edge was split in
//! two around it).
//!
//! Clipping is done analytically per line, not by polygon booleans: the line's intervals
//! inside the cell (crossings of its edges, with the half-open rule "a vertex at the line's
//! offset counts as below it", so a line through a vertex or along an edge parallel to it
//! is handled like a line slightly above it, and a line along a cut between two cells
//! belongs to one of them only), minus, for every edge of the workspace's exterior and
//! holes, the line's intersection with the open capsule of radius w/2 around that edge.
//! That is the exact erosion by a disc (round joins), the same set as
//! [`FreeSpace::region`](crate::freespace::FreeSpace) up to the buffer's arc approximation;
//! a capsule the line only grazes is ignored, so that a line exactly half a footprint
//! from a boundary edge parallel to it (the usual first sweep) is kept (the Fields2Cover
//! degeneracy noted in the reference).

use crate::types::{Cell, Point, Sweep, Workspace};
use geo::{Coord, LineString, Polygon};

/// Sweeps shorter than this are dropped (a line grazing a corner), metres.
pub const MIN_SWEEP_LEN_M: f64 = 1e-6;

/// Geometric tolerance of the sweep lines, metres: a last line closer than this to the one
/// before it is not added, and a line that comes no closer than r − tol to an edge is not
/// cut by it. Equal to the free-space containment slack, so sweeps still pass
/// [`FreeSpace::contains_segment`](crate::freespace::FreeSpace::contains_segment).
pub const LINE_TOL_M: f64 = crate::freespace::TOLERANCE_M;

/// Turns cells into sweeps.
pub trait SweepGenerator {
    fn name(&self) -> &'static str;
    /// Sweeps of one cell (`cell_index` is written into [`Sweep::cell`]).
    fn cell_sweeps(&self, ws: &Workspace, cell: &Cell, cell_index: usize) -> Vec<Sweep>;
    /// Sweeps of all cells, cell by cell, in line order within a cell.
    fn sweeps(&self, ws: &Workspace, cells: &[Cell]) -> Vec<Sweep> {
        cells
            .iter()
            .enumerate()
            .flat_map(|(i, c)| self.cell_sweeps(ws, c, i))
            .collect()
    }
}

/// Parallel straight sweeps one footprint apart (the paper's set R).
#[derive(Debug, Clone, Copy, Default)]
pub struct ParallelSweeps;

impl SweepGenerator for ParallelSweeps {
    fn name(&self) -> &'static str {
        "parallel"
    }

    fn cell_sweeps(&self, ws: &Workspace, cell: &Cell, cell_index: usize) -> Vec<Sweep> {
        parallel_cell_sweeps(ws, cell, cell_index, ws.footprint_m)
    }
}

/// Parallel straight sweeps with a side overlap, as QGroundControl's survey "side
/// overlap": neighbouring sweeps `footprint·(1 − overlap)` apart, the outer ones still half
/// a footprint inside the cell. Overlap 0 is [`ParallelSweeps`]. Where the vehicle's
/// cross-track error (its navigation's, not its controller's) can reach e, an overlap of at
/// least 2e/footprint leaves no gap between neighbouring swaths on the seafloor.
#[derive(Debug, Clone, Copy, Default)]
pub struct OverlappingSweeps {
    /// Fraction of the footprint neighbouring swaths share, in [0, 1).
    pub overlap: f64,
}

impl SweepGenerator for OverlappingSweeps {
    fn name(&self) -> &'static str {
        "parallel-overlap"
    }

    fn cell_sweeps(&self, ws: &Workspace, cell: &Cell, cell_index: usize) -> Vec<Sweep> {
        let spacing = ws.footprint_m * (1.0 - self.overlap.clamp(0.0, MAX_OVERLAP));
        parallel_cell_sweeps(ws, cell, cell_index, spacing)
    }
}

/// Largest side overlap the generator takes (sweeps a twentieth of a footprint apart).
pub const MAX_OVERLAP: f64 = 0.95;

/// The sweeps of one cell, `spacing_m` apart, the outer ones half a footprint inside.
fn parallel_cell_sweeps(
    ws: &Workspace,
    cell: &Cell,
    cell_index: usize,
    spacing_m: f64,
) -> Vec<Sweep> {
    {
        let w = ws.footprint_m;
        let frame = Frame::new(cell.sweep_dir_rad);
        let cell_edges = frame.edges(&cell.polygon);
        let ws_edges = frame.edges(&ws.polygon);
        let r = 0.5 * w;
        let (cell_bands, ws_bands) = (Bands::new(&cell_edges, r), Bands::new(&ws_edges, r));
        let lines = |offsets: Vec<f64>| -> Vec<(f64, f64, f64)> {
            let mut out = Vec::new();
            for h in offsets {
                for (s0, s1) in free_intervals_near(cell_bands.near(h), ws_bands.near(h), h, r) {
                    if s1 - s0 >= MIN_SWEEP_LEN_M {
                        out.push((h, s0, s1));
                    }
                }
            }
            out
        };
        // The family anchored at the low side and its mirror anchored at the high side:
        // φ and φ + π are one direction, so which side is "low" flips under rotation.
        // Keep the one with fewer sweeps, then the longer one (more water swept), so the
        // choice does not depend on the frame.
        let lo_family = lines(spaced_line_offsets(&cell_edges, w, spacing_m));
        let (lo, hi) = extent(&cell_edges);
        let mut mirrored: Vec<f64> = spaced_line_offsets(&cell_edges, w, spacing_m)
            .into_iter()
            .map(|h| lo + hi - h)
            .collect();
        mirrored.reverse();
        let hi_family = lines(mirrored);
        let length = |f: &[(f64, f64, f64)]| f.iter().map(|l| l.2 - l.1).sum::<f64>();
        let take_hi = hi_family.len() < lo_family.len()
            || (hi_family.len() == lo_family.len()
                && length(&hi_family) > length(&lo_family) + LINE_TOL_M);
        let family = if take_hi { hi_family } else { lo_family };
        family
            .into_iter()
            .map(|(h, s0, s1)| Sweep {
                a: frame.to_world(s0, h),
                b: frame.to_world(s1, h),
                cell: cell_index,
            })
            .collect()
    }
}

/// Offsets of the sweep lines across a cell anchored at its low side: (k − ½)·w from the
/// lowest vertex, the last one at half a footprint below the highest; a cell narrower than
/// w gets one line in the middle. [`ParallelSweeps`] also tries the mirrored family.
pub fn line_offsets_for(cell: &Polygon<f64>, sweep_dir_rad: f64, footprint_m: f64) -> Vec<f64> {
    line_offsets(&Frame::new(sweep_dir_rad).edges(cell), footprint_m)
}

/// Lowest and highest offset h of a cell's vertices.
fn extent(cell_edges: &[[(f64, f64); 2]]) -> (f64, f64) {
    cell_edges
        .iter()
        .flat_map(|e| [e[0].1, e[1].1])
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
            (a.min(h), b.max(h))
        })
}

fn line_offsets(cell_edges: &[[(f64, f64); 2]], w: f64) -> Vec<f64> {
    let (lo, hi) = extent(cell_edges);
    if !lo.is_finite() || !hi.is_finite() {
        return Vec::new();
    }
    let width = hi - lo;
    if width <= w + LINE_TOL_M {
        return vec![0.5 * (lo + hi)];
    }
    // Lines at (k − ½)w cover [lo, lo + k·w]; the last one is needed only if more than
    // the tolerance would stay uncovered, so it is never within tol of the one before.
    let n = ((width - LINE_TOL_M) / w).ceil().max(1.0) as usize;
    let mut v: Vec<f64> = (1..n).map(|k| lo + (k as f64 - 0.5) * w).collect();
    // At most one footprint past the previous line: when less than tol would stay
    // uncovered beyond it, hi − w/2 may lie up to tol further.
    v.push((hi - 0.5 * w).min(lo + (n as f64 - 0.5) * w));
    v
}

/// Line offsets `s` apart for a footprint `w` (s ≤ w): the first half a footprint above the
/// lowest vertex, the last half a footprint below the highest (at most `s` past the one
/// before); with s = w, (k − ½)·w from the lowest vertex.
fn spaced_line_offsets(cell_edges: &[[(f64, f64); 2]], w: f64, s: f64) -> Vec<f64> {
    if s >= w {
        return line_offsets(cell_edges, w);
    }
    let s = s.max(1e-6 * w);
    let (lo, hi) = extent(cell_edges);
    if !lo.is_finite() || !hi.is_finite() {
        return Vec::new();
    }
    let width = hi - lo;
    if width <= w + LINE_TOL_M {
        return vec![0.5 * (lo + hi)];
    }
    // Lines at w/2 + (k − 1)s cover [lo, lo + w + (k − 1)s]; the last one is needed only
    // if more than the tolerance would stay uncovered, so it is never within tol of the one
    // before.
    let n = ((width - w - LINE_TOL_M) / s).ceil().max(0.0) as usize + 1;
    let mut v: Vec<f64> = (1..n).map(|k| lo + 0.5 * w + (k - 1) as f64 * s).collect();
    // At most one spacing past the previous line: when less than tol would stay
    // uncovered beyond it, hi − w/2 may lie up to tol further.
    v.push((hi - 0.5 * w).min(lo + 0.5 * w + (n - 1) as f64 * s));
    v
}

/// Rotated frame: s along the sweep direction d, h across it along n.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Frame {
    c: f64,
    s: f64,
}

impl Frame {
    pub(crate) fn new(phi: f64) -> Self {
        let (s, c) = phi.sin_cos();
        Self { c, s }
    }
    pub(crate) fn to_frame(self, p: Coord<f64>) -> (f64, f64) {
        (p.x * self.c + p.y * self.s, -p.x * self.s + p.y * self.c)
    }
    pub(crate) fn to_world(self, s: f64, h: f64) -> Point {
        Coord {
            x: s * self.c - h * self.s,
            y: s * self.s + h * self.c,
        }
    }
    /// All ring edges of a polygon as (s, h) pairs.
    pub(crate) fn edges(self, poly: &Polygon<f64>) -> Vec<[(f64, f64); 2]> {
        let ring_edges = |r: &LineString<f64>| {
            r.0.windows(2)
                .map(|w| [self.to_frame(w[0]), self.to_frame(w[1])])
                .collect::<Vec<_>>()
        };
        std::iter::once(poly.exterior())
            .chain(poly.interiors())
            .flat_map(ring_edges)
            .collect()
    }
}

/// Edges (in a rotated frame) bucketed by their offset h, widened by a margin: the edges
/// a line at offset h can meet, or come within the margin of, without scanning them all.
/// A survey's whole-workspace cell has hundreds of island edges and thousands of lines,
/// each of which meets a few; scanning every edge for every line made sweep generation
/// quadratic. Within a band the edges keep their order, so results are those of a scan.
pub(crate) struct Bands<'a> {
    edges: &'a [[(f64, f64); 2]],
    h0: f64,
    step: f64,
    bands: Vec<Vec<u32>>,
}

impl<'a> Bands<'a> {
    /// Buckets `edges` so that [`Self::near`]`(h)` yields every edge whose offsets, widened
    /// by `margin` each way, contain h.
    pub(crate) fn new(edges: &'a [[(f64, f64); 2]], margin: f64) -> Self {
        let (lo, hi) = extent(edges);
        let (h0, h1) = (lo - margin, hi + margin);
        if !(h0.is_finite() && h1.is_finite() && h1 > h0) {
            return Self {
                edges,
                h0: 0.0,
                step: 1.0,
                bands: vec![(0..edges.len() as u32).collect()],
            };
        }
        // About four bands per edge: fine enough that a band holds few edges, coarse
        // enough that long edges do not fill memory.
        let count = (4 * edges.len() + 64).min(1 << 16);
        let step = (h1 - h0) / count as f64;
        let mut bands = vec![Vec::new(); count];
        let band = |h: f64| (((h - h0) / step).floor().max(0.0) as usize).min(count - 1);
        for (i, e) in edges.iter().enumerate() {
            let (a, b) = (e[0].1.min(e[1].1) - margin, e[0].1.max(e[1].1) + margin);
            for bucket in &mut bands[band(a)..=band(b)] {
                bucket.push(i as u32);
            }
        }
        Self {
            edges,
            h0,
            step,
            bands,
        }
    }

    /// The edges that may matter to the line at offset `h` (a superset, in input order).
    pub(crate) fn near(&self, h: f64) -> impl Iterator<Item = &'a [(f64, f64); 2]> + '_ {
        let count = self.bands.len();
        let k = ((h - self.h0) / self.step).floor();
        // The same rounding as the bucketing, clamped at the ends as it was.
        let list: &[u32] = if count == 1 || h.is_nan() {
            &self.bands[0]
        } else if h < self.h0 || h > self.h0 + self.step * count as f64 {
            &[]
        } else {
            &self.bands[(k.max(0.0) as usize).min(count - 1)]
        };
        list.iter().map(|&i| &self.edges[i as usize])
    }
}

/// Intervals (s0, s1) of the line at offset `h` that lie in the cell and at least `r` from
/// every workspace edge.
pub(crate) fn free_intervals(
    cell_edges: &[[(f64, f64); 2]],
    ws_edges: &[[(f64, f64); 2]],
    h: f64,
    r: f64,
) -> Vec<(f64, f64)> {
    free_intervals_near(cell_edges.iter(), ws_edges.iter(), h, r)
}

/// [`free_intervals`] over the edges that may matter to the line ([`Bands::near`]).
pub(crate) fn free_intervals_near<'e>(
    cell_edges: impl Iterator<Item = &'e [(f64, f64); 2]>,
    ws_edges: impl Iterator<Item = &'e [(f64, f64); 2]>,
    h: f64,
    r: f64,
) -> Vec<(f64, f64)> {
    let mut xs: Vec<f64> = Vec::new();
    for &[(s0, h0), (s1, h1)] in cell_edges {
        if (h0 > h) != (h1 > h) {
            xs.push(s0 + (h - h0) / (h1 - h0) * (s1 - s0));
        }
    }
    xs.sort_by(f64::total_cmp);
    let mut inside: Vec<(f64, f64)> = xs.chunks_exact(2).map(|p| (p[0], p[1])).collect();
    if inside.is_empty() {
        return inside;
    }
    let mut blocked: Vec<(f64, f64)> = ws_edges
        .filter(|e| line_to_edge_m(e, h) < r - LINE_TOL_M)
        .filter_map(|e| capsule_interval(e, h, r))
        .collect();
    blocked.sort_by(|a, b| a.0.total_cmp(&b.0));
    for (b0, b1) in blocked {
        let mut next = Vec::with_capacity(inside.len() + 1);
        for (a0, a1) in inside {
            if b1 <= a0 || b0 >= a1 {
                next.push((a0, a1));
                continue;
            }
            if b0 > a0 {
                next.push((a0, b0));
            }
            if b1 < a1 {
                next.push((b1, a1));
            }
        }
        inside = next;
        if inside.is_empty() {
            break;
        }
    }
    inside
}

/// Distance from the whole line at offset `h` to an edge: 0 if the edge reaches the line,
/// else that of its nearer end.
fn line_to_edge_m(e: &[(f64, f64); 2], h: f64) -> f64 {
    let (a, b) = (e[0].1 - h, e[1].1 - h);
    if (a <= 0.0) != (b <= 0.0) || a == 0.0 || b == 0.0 {
        0.0
    } else {
        a.abs().min(b.abs())
    }
}

/// The interval of the line at offset `h` within distance < `r` of the edge (its open
/// capsule), or None. The capsule is convex, so the hull of its three parts (two end discs
/// and the slab over the edge) is exact.
fn capsule_interval(e: &[(f64, f64); 2], h: f64, r: f64) -> Option<(f64, f64)> {
    let [(sp, hp), (sq, hq)] = *e;
    if h <= hp.min(hq) - r || h >= hp.max(hq) + r {
        return None;
    }
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut add = |a: f64, b: f64| {
        if a < b {
            lo = lo.min(a);
            hi = hi.max(b);
        }
    };
    for (s, hh) in [(sp, hp), (sq, hq)] {
        let dh = h - hh;
        if dh.abs() < r {
            let half = (r * r - dh * dh).sqrt();
            add(s - half, s + half);
        }
    }
    let (es, eh) = (sq - sp, hq - hp);
    let len2 = es * es + eh * eh;
    if len2 > 0.0 {
        let len = len2.sqrt();
        let dh = h - hp;
        if eh == 0.0 {
            if dh.abs() < r {
                add(sp.min(sq), sp.max(sq));
            }
        } else {
            // |es·dh − eh·x| < r·len, x = s − sp.
            let (c0, c1) = ((es * dh - r * len) / eh, (es * dh + r * len) / eh);
            let (mut x0, mut x1) = (c0.min(c1), c0.max(c1));
            // 0 ≤ (x·es + dh·eh)/len² ≤ 1.
            if es != 0.0 {
                let (t0, t1) = ((-dh * eh) / es, (len2 - dh * eh) / es);
                x0 = x0.max(t0.min(t1));
                x1 = x1.min(t0.max(t1));
                add(sp + x0, sp + x1);
            } else {
                let t = dh * eh / len2;
                if (0.0..=1.0).contains(&t) {
                    add(sp + x0, sp + x1);
                }
            }
        }
    }
    (lo < hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::width::min_width;
    use geo::LineString;

    fn ws(poly: Polygon<f64>, footprint_m: f64) -> Workspace {
        Workspace {
            name: "test".into(),
            footprint_m,
            polygon: poly,
            origin: None,
            source: "test".into(),
            boundary_open_water: false,
        }
    }

    fn whole(poly: &Polygon<f64>) -> Cell {
        let (min_width_m, sweep_dir_rad) = min_width(poly);
        Cell {
            polygon: poly.clone(),
            sweep_dir_rad,
            min_width_m,
        }
    }

    fn rect(w: f64, h: f64) -> Polygon<f64> {
        Polygon::new(
            LineString::from(vec![(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)]),
            vec![],
        )
    }

    /// QGroundControl's side overlap: spacing footprint·(1 − overlap), the outer lines
    /// still half a footprint inside; overlap 0 is the paper's set R.
    #[test]
    fn side_overlap_spaces_sweeps_closer_and_keeps_the_margins() {
        let w = ws(geo::Rect::new((0.0, 0.0), (10.0, 6.0)).to_polygon(), 1.0);
        let c = Cell {
            polygon: w.polygon.clone(),
            sweep_dir_rad: 0.0,
            min_width_m: 6.0,
        };
        let plain = ParallelSweeps.cell_sweeps(&w, &c, 0);
        let zero = OverlappingSweeps { overlap: 0.0 }.cell_sweeps(&w, &c, 0);
        assert_eq!(plain, zero);
        let ys = |s: &[Sweep]| {
            let mut v: Vec<f64> = s.iter().map(|s| s.a.y).collect();
            v.sort_by(f64::total_cmp);
            v
        };
        assert_eq!(plain.len(), 6);
        let o = OverlappingSweeps { overlap: 0.2 }.cell_sweeps(&w, &c, 0);
        let y = ys(&o);
        // 6 m wide: lines from 0.5 to 5.5 at most 0.8 apart: ceil(5 / 0.8) + 1 = 8.
        assert_eq!(y.len(), 8, "{y:?}");
        assert!(
            (y[0] - 0.5).abs() < 1e-9 && (y[7] - 5.5).abs() < 1e-9,
            "{y:?}"
        );
        for p in y.windows(2) {
            assert!(p[1] - p[0] <= 0.8 + 1e-9 && p[1] - p[0] > 0.1, "{y:?}");
        }
    }

    #[test]
    fn rectangle_gets_width_over_footprint_sweeps_half_a_footprint_inside() {
        // The reference's check: 30 × 20 m at 1 m gives 20 sweeps of 29 m (599 m path).
        let w = ws(rect(30.0, 20.0), 1.0);
        let cell = whole(&w.polygon);
        let sweeps = ParallelSweeps.cell_sweeps(&w, &cell, 0);
        assert_eq!(sweeps.len(), 20);
        for (k, s) in sweeps.iter().enumerate() {
            assert!((s.length_m() - 29.0).abs() < 1e-6, "{s:?}");
            assert!((s.a.y - (k as f64 + 0.5)).abs() < 1e-9 && (s.b.y - s.a.y).abs() < 1e-9);
            assert!((s.a.x - 0.5).abs() < 1e-6 && (s.b.x - 29.5).abs() < 1e-6);
        }
    }

    #[test]
    fn width_not_a_multiple_of_the_footprint_gets_a_last_line_half_a_footprint_inside() {
        let w = ws(rect(30.0, 20.4), 1.0);
        let sweeps = ParallelSweeps.cell_sweeps(&w, &whole(&w.polygon), 0);
        assert_eq!(sweeps.len(), 21);
        assert!((sweeps[19].a.y - 19.5).abs() < 1e-9);
        assert!((sweeps[20].a.y - 19.9).abs() < 1e-9);
    }

    #[test]
    fn line_past_a_hole_gives_two_sweeps_that_keep_clear_of_it() {
        // 30 × 20 with a 10 × 8 hole: lines crossing the (grown) hole split in two.
        let hole = LineString::from(vec![(10.0, 6.0), (10.0, 14.0), (20.0, 14.0), (20.0, 6.0)]);
        let poly = Polygon::new(rect(30.0, 20.0).exterior().clone(), vec![hole]);
        let w = ws(poly, 1.0);
        let cell = Cell {
            polygon: w.polygon.clone(),
            sweep_dir_rad: 0.0,
            min_width_m: 28.0,
        };
        let sweeps = ParallelSweeps.cell_sweeps(&w, &cell, 0);
        // Lines at y = 0.5..19.5; those at 6.5..13.5 (8 lines) are split: 28 sweeps, as
        // Fields2Cover's count for this rectangle.
        assert_eq!(sweeps.len(), 28);
        let fs = crate::freespace::FreeSpace::new(&w);
        for s in &sweeps {
            assert!(fs.contains_segment(s.a, s.b), "{s:?} leaves free water");
        }
        // A split line stops half a footprint before the hole.
        let split: Vec<_> = sweeps
            .iter()
            .filter(|s| (s.a.y - 10.5).abs() < 1e-9)
            .collect();
        assert_eq!(split.len(), 2);
        assert!((split[0].b.x - 9.5).abs() < 1e-6 && (split[1].a.x - 20.5).abs() < 1e-6);
    }

    #[test]
    fn capsule_interval_is_the_set_within_r_of_the_edge() {
        let e = [(0.0, 0.0), (4.0, 3.0)];
        for i in 0..200 {
            let h = -2.0 + 7.0 * i as f64 / 200.0;
            let iv = capsule_interval(&e, h, 1.0);
            for j in 0..400 {
                let s = -3.0 + 10.0 * j as f64 / 400.0;
                let d = geo::Distance::distance(
                    &geo::Euclidean,
                    &geo::Point::new(s, h),
                    &geo::Line::new(Coord { x: 0.0, y: 0.0 }, Coord { x: 4.0, y: 3.0 }),
                );
                let inside = iv.is_some_and(|(a, b)| a < s && s < b);
                if (d - 1.0).abs() > 1e-9 {
                    assert_eq!(inside, d < 1.0, "s {s} h {h} d {d} iv {iv:?}");
                }
            }
        }
    }
}
