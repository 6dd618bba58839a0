//! What a path really covers: the area of free water within a radius (half the
//! footprint) of a path, and the area covered more than once.
//!
//! Used by the planner for `planned_coverage` and by the companion for the flown
//! trajectory.
//!
//! # Method
//! A raster of square cells over the water's bounding box, one sample a cell (jittered
//! per row, see `row_sample`, so that no edge direction aliases):
//! a cell is water when its sample is in the polygon (boundary minus obstacle holes),
//! covered when its sample is within `radius_m` of some segment of the path (the path
//! swept by a disc, each segment a capsule rasterised row by row in closed form).
//! The default cell is `radius_m / 10` (coarser if the raster would exceed
//! [`CoverageOptions::max_cells`]). The jittered samples make the count unbiased; its
//! noise is about √(perimeter / cell / 6) cells, so e.g. ±0.2 % of a 20 m strip of
//! 1 m footprint, and less on whole workspaces (see the tests).
//!
//! # Redundant coverage, precisely
//! A covered cell is covered *again* when the path comes back over it more than
//! [`CoverageOptions::revisit_gap_m`] of path length after it first covered it (default
//! 3 footprints). Each segment stamps a cell it covers with the arc length of the cell's
//! closest point on the segment; the first stamp is kept, and a later stamp more than the
//! gap beyond it makes the cell redundant. Measured along the path, not by whether the
//! path went away in between: flying back over a line just swept is redundant however
//! short the turn between (a reversal in place leaves only the last gap/2 before the turn
//! uncounted). One pass covers a cell over at most a footprint of arc, and a U-turn
//! between sweeps one footprint apart re-covers the sweep ends within about 2.6
//! footprints, so neither counts; an adjacent sweep overlapping its neighbour's strip, a
//! transition re-crossing covered water, or a vehicle circling on the spot do count.
//! `redundant_coverage` is the area of such cells over the free-water area.

use geo::{Area, BoundingRect, Coord, Polygon};

/// Results of [`coverage`]; ratios are over the free-water area.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CoverageStats {
    /// Covered free water / free water, in [0, 1].
    pub coverage: f64,
    /// Free water that the path came back over more than
    /// [`CoverageOptions::revisit_gap_m`] of path length after first covering it (see
    /// the module doc) / free water.
    pub redundant_coverage: f64,
    /// `coverage · free_area_m2`, square metres.
    pub covered_area_m2: f64,
    /// Exact area of the water polygon (boundary minus holes), square metres.
    pub free_area_m2: f64,
}

/// Raster settings of [`coverage_with`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CoverageOptions {
    /// Cell size, metres; `None` = `radius_m / 10`.
    pub cell_m: Option<f64>,
    /// Upper bound on the number of cells (memory: 4 bytes a cell); the cell grows to
    /// respect it. Default 2^24 (64 MB), e.g. a 400 m × 250 m workspace at 8 cm.
    pub max_cells: usize,
    /// Path length, metres, after which covering a cell again is redundant; `None` =
    /// 3 footprints (6 · radius): longer than one pass stays over a cell (a footprint) and
    /// than a U-turn between adjacent sweeps re-covers their ends (about 2.6 footprints).
    pub revisit_gap_m: Option<f64>,
}

impl Default for CoverageOptions {
    fn default() -> Self {
        Self {
            cell_m: None,
            max_cells: 1 << 24,
            revisit_gap_m: None,
        }
    }
}

/// Coverage of `water` by a disc of `radius_m` swept along `path` (see the module doc).
///
/// # Units
/// Coordinates and `radius_m` in metres; areas in square metres.
///
/// # Examples
/// ```
/// use geo::{coord, Rect};
/// use planner::coverage::coverage;
/// let water = Rect::new(coord! { x: 0.0, y: 0.0 }, coord! { x: 10.0, y: 2.0 }).to_polygon();
/// let path = [coord! { x: 0.0, y: 0.5 }, coord! { x: 10.0, y: 0.5 }, coord! { x: 10.0, y: 1.5 }, coord! { x: 0.0, y: 1.5 }];
/// let s = coverage(&water, &path, 0.5);
/// assert!(s.coverage > 0.99 && s.redundant_coverage < 0.01);
/// ```
pub fn coverage(water: &Polygon<f64>, path: &[Coord<f64>], radius_m: f64) -> CoverageStats {
    coverage_with(water, path, radius_m, &CoverageOptions::default())
}

/// Cell states kept in the two top bits of a cell word; the low 30 bits hold the arc
/// length (centimetres, saturating at about 10,700 km) at which the path first covered it.
pub(crate) const NOT_WATER: u32 = 0;
pub(crate) const WATER: u32 = 1 << 30;
pub(crate) const COVERED: u32 = 2 << 30;
const REDUNDANT: u32 = 3 << 30;
const STATE_MASK: u32 = 3 << 30;
const ARC_MASK: u32 = (1 << 30) - 1;
/// Arc-length stamps, per metre.
const ARC_PER_M: f64 = 100.0;

/// [`coverage`] with explicit raster settings.
pub fn coverage_with(
    water: &Polygon<f64>,
    path: &[Coord<f64>],
    radius_m: f64,
    opts: &CoverageOptions,
) -> CoverageStats {
    let free_area_m2 = water.unsigned_area();
    let empty = CoverageStats {
        free_area_m2,
        ..CoverageStats::default()
    };
    if !(radius_m > 0.0 && radius_m.is_finite()) || free_area_m2 <= 0.0 {
        return empty;
    }
    let cell = opts.cell_m.unwrap_or(radius_m / 10.0);
    let Some(mut raster) = WaterRaster::new(water, cell, opts.max_cells) else {
        return empty;
    };
    if raster.water_cells == 0 {
        return empty;
    }

    // Sweep the path segment by segment (a single point is a zero-length segment).
    let pts: Vec<Coord<f64>> = path
        .iter()
        .copied()
        .filter(|p| p.x.is_finite() && p.y.is_finite())
        .collect();
    let segs: Vec<(Coord<f64>, Coord<f64>)> = match pts.len() {
        0 => Vec::new(),
        1 => vec![(pts[0], pts[0])],
        _ => pts.windows(2).map(|w| (w[0], w[1])).collect(),
    };
    let gap = opts.revisit_gap_m.unwrap_or(6.0 * radius_m).max(0.0);
    let gap_stamps = (gap * ARC_PER_M).round() as u64;
    let mut covered: u64 = 0;
    let mut redundant: u64 = 0;
    let mut ranges = Vec::new();
    let mut s_a = 0.0f64; // arc length at the segment's start, metres
    for &(a, b) in &segs {
        let d = b - a;
        let len = d.x.hypot(d.y);
        let (ux, uy) = if len > 0.0 {
            (d.x / len, d.y / len)
        } else {
            (0.0, 0.0)
        };
        raster.capsule_ranges(a, b, radius_m, &mut ranges);
        for r in ranges.drain(..) {
            // The cell's closest point on ab, as arc length: linear in the sample's x
            // along a row, clamped to the segment.
            let first = raster.sample(r.start);
            let along0 = (first.x - a.x) * ux + (first.y - a.y) * uy;
            let step = raster.cell * ux;
            for (k, c) in raster.grid[r].iter_mut().enumerate() {
                let along = (along0 + k as f64 * step).clamp(0.0, len);
                let stamp = (((s_a + along) * ARC_PER_M) as u64).min(ARC_MASK as u64);
                match *c & STATE_MASK {
                    WATER => {
                        *c = COVERED | stamp as u32;
                        covered += 1;
                    }
                    COVERED if stamp > (*c & ARC_MASK) as u64 + gap_stamps => {
                        *c = REDUNDANT | (*c & ARC_MASK);
                        redundant += 1;
                    }
                    _ => {}
                }
            }
        }
        s_a += len;
    }
    let coverage = covered as f64 / raster.water_cells as f64;
    CoverageStats {
        coverage,
        redundant_coverage: redundant as f64 / raster.water_cells as f64,
        covered_area_m2: coverage * free_area_m2,
        free_area_m2,
    }
}

/// Coverage of `water` by several paths flown one after the other (sorties, or vehicles
/// of a fleet): the covered share after each, cumulatively (`out[k]` counts paths
/// `0..=k`), on one raster, so each share is what that path added. Same method and
/// resolution as [`coverage`].
///
/// # Examples
/// ```
/// use geo::{coord, Rect};
/// use planner::coverage::cumulative_coverage;
/// let water = Rect::new(coord! { x: 0.0, y: 0.0 }, coord! { x: 10.0, y: 2.0 }).to_polygon();
/// let a = [coord! { x: 0.0, y: 0.5 }, coord! { x: 10.0, y: 0.5 }];
/// let b = [coord! { x: 0.0, y: 1.5 }, coord! { x: 10.0, y: 1.5 }];
/// let c = cumulative_coverage(&water, &[&a[..], &b[..], &a[..]], 0.5);
/// assert!((c[0] - 0.5).abs() < 0.02 && c[1] > 0.99 && c[2] == c[1]);
/// ```
pub fn cumulative_coverage(
    water: &Polygon<f64>,
    paths: &[&[Coord<f64>]],
    radius_m: f64,
) -> Vec<f64> {
    let zeros = vec![0.0; paths.len()];
    if !(radius_m > 0.0 && radius_m.is_finite()) || water.unsigned_area() <= 0.0 {
        return zeros;
    }
    let opts = CoverageOptions::default();
    let Some(mut raster) = WaterRaster::new(water, radius_m / 10.0, opts.max_cells) else {
        return zeros;
    };
    if raster.water_cells == 0 {
        return zeros;
    }
    let mut covered: u64 = 0;
    let mut ranges = Vec::new();
    let mut out = Vec::with_capacity(paths.len());
    for path in paths {
        let pts: Vec<Coord<f64>> = path
            .iter()
            .copied()
            .filter(|p| p.x.is_finite() && p.y.is_finite())
            .collect();
        let segs: Vec<(Coord<f64>, Coord<f64>)> = match pts.len() {
            0 => Vec::new(),
            1 => vec![(pts[0], pts[0])],
            _ => pts.windows(2).map(|w| (w[0], w[1])).collect(),
        };
        for (a, b) in segs {
            raster.capsule_ranges(a, b, radius_m, &mut ranges);
            for r in ranges.drain(..) {
                for c in &mut raster.grid[r] {
                    if *c & STATE_MASK == WATER {
                        *c = COVERED;
                        covered += 1;
                    }
                }
            }
        }
        out.push(covered as f64 / raster.water_cells as f64);
    }
    out
}

/// A raster of the water polygon (see the module doc): one `u32` a cell, `NOT_WATER` or
/// `WATER` when built; callers keep their own states in it. Shared by [`coverage_with`]
/// and the planner's edge passes.
pub(crate) struct WaterRaster {
    nx: usize,
    ny: usize,
    x0: f64,
    y0: f64,
    cell: f64,
    pub(crate) grid: Vec<u32>,
    pub(crate) water_cells: u64,
}

impl WaterRaster {
    /// The raster of `water` with square cells of `cell_m` (coarser if it would exceed
    /// `max_cells`); None for an empty bounding box.
    pub(crate) fn new(water: &Polygon<f64>, cell_m: f64, max_cells: usize) -> Option<Self> {
        let bbox = water.bounding_rect()?;
        let (w, h) = (bbox.width(), bbox.height());
        let mut cell = cell_m;
        let max_cells = max_cells.max(1) as f64;
        if cell.is_nan() || cell <= 0.0 || (w / cell).ceil() * (h / cell).ceil() > max_cells {
            cell = (w * h / max_cells).sqrt() * 1.01;
        }
        if !(cell > 0.0 && cell.is_finite()) {
            return None;
        }
        let nx = ((w / cell).ceil() as usize).max(1);
        let ny = ((h / cell).ceil() as usize).max(1);
        let (x0, y0) = (bbox.min().x, bbox.min().y);
        let mut grid = vec![NOT_WATER; nx * ny];
        // Water mask: even-odd scanline over all rings at each row's sample line.
        let rings: Vec<&geo::LineString<f64>> = std::iter::once(water.exterior())
            .chain(water.interiors().iter())
            .collect();
        let mut xs: Vec<f64> = Vec::new();
        let mut water_cells: u64 = 0;
        for j in 0..ny {
            let (y, xoff) = row_sample(j, y0, cell);
            xs.clear();
            for ring in &rings {
                for l in ring.lines() {
                    let (a, b) = (l.start, l.end);
                    if (a.y <= y) != (b.y <= y) {
                        xs.push(a.x + (y - a.y) / (b.y - a.y) * (b.x - a.x));
                    }
                }
            }
            xs.sort_by(f64::total_cmp);
            let row = &mut grid[j * nx..(j + 1) * nx];
            for pair in xs.chunks_exact(2) {
                let (i0, i1) = cell_range(pair[0], pair[1], x0, xoff, cell, nx);
                for c in &mut row[i0..i1] {
                    *c = WATER;
                }
                water_cells += (i1 - i0) as u64;
            }
        }
        Some(Self {
            nx,
            ny,
            x0,
            y0,
            cell,
            grid,
            water_cells,
        })
    }

    /// Area of one cell, square metres.
    pub(crate) fn cell_area_m2(&self) -> f64 {
        self.cell * self.cell
    }

    /// The sample point of cell `idx` (an index into `grid`).
    pub(crate) fn sample(&self, idx: usize) -> Coord<f64> {
        let (j, i) = (idx / self.nx, idx % self.nx);
        let (y, xoff) = row_sample(j, self.y0, self.cell);
        Coord {
            x: self.x0 + (i as f64 + xoff) * self.cell,
            y,
        }
    }

    /// Appends to `out` the index ranges (into `grid`, one a row) of the cells whose
    /// samples lie within `r` of segment ab.
    pub(crate) fn capsule_ranges(
        &self,
        a: Coord<f64>,
        b: Coord<f64>,
        r: f64,
        out: &mut Vec<std::ops::Range<usize>>,
    ) {
        let ylo = a.y.min(b.y) - r;
        let yhi = a.y.max(b.y) + r;
        // Rows whose sample line may fall in [ylo, yhi] (offsets are within the cell).
        let j0 = ((ylo - self.y0) / self.cell - 1.0).floor().max(0.0) as usize;
        let j1 = (((yhi - self.y0) / self.cell + 1.0).ceil().max(0.0) as usize).min(self.ny);
        for j in j0..j1 {
            let (y, xoff) = row_sample(j, self.y0, self.cell);
            if let Some((xa, xb)) = capsule_row(a, b, r, y) {
                let (i0, i1) = cell_range(xa, xb, self.x0, xoff, self.cell, self.nx);
                if i1 > i0 {
                    out.push(j * self.nx + i0..j * self.nx + i1);
                }
            }
        }
    }
}

/// The sample line of row `j` and the x offset of its samples (fractions of a cell):
/// each row is sampled at a pseudo-random height inside it, and its samples shifted by
/// a pseudo-random fraction, so that the sample set is no lattice and edges at 45° (or
/// any rational slope) do not alias into a biased count. Deterministic in `j`.
#[inline]
fn row_sample(j: usize, y0: f64, cell: f64) -> (f64, f64) {
    let mut z = (j as u64).wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut next = || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^= x >> 31;
        (x >> 11) as f64 / (1u64 << 53) as f64
    };
    let u = next();
    let v = next();
    (y0 + (j as f64 + u) * cell, v)
}

/// Cells of a row whose samples lie in [xa, xb]: index range `i0..i1`.
#[inline]
fn cell_range(xa: f64, xb: f64, x0: f64, xoff: f64, cell: f64, nx: usize) -> (usize, usize) {
    // Sample of cell i is at x0 + (i + xoff) cell.
    let i0 = ((xa - x0) / cell - xoff).ceil().max(0.0);
    let i1 = ((xb - x0) / cell - xoff).floor() + 1.0;
    let i0 = (i0 as usize).min(nx);
    let i1 = (i1.max(0.0) as usize).min(nx);
    (i0, i1.max(i0))
}

/// The x-interval of the horizontal line at `y` within `r` of segment ab (a capsule,
/// convex, so one interval): the union of the two end discs and the band between.
#[inline]
fn capsule_row(a: Coord<f64>, b: Coord<f64>, r: f64, y: f64) -> Option<(f64, f64)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for c in [a, b] {
        let dy = y - c.y;
        let s = r * r - dy * dy;
        if s >= 0.0 {
            let h = s.sqrt();
            lo = lo.min(c.x - h);
            hi = hi.max(c.x + h);
        }
    }
    let d = b - a;
    let len = (d.x * d.x + d.y * d.y).sqrt();
    if len > 0.0 {
        // Points p = (x, y) with 0 ≤ (p−a)·u ≤ len and |(p−a)×u| ≤ r, u = d/len.
        let (ux, uy) = (d.x / len, d.y / len);
        let dy = y - a.y;
        // Along: (x−ax) ux + dy uy ∈ [0, len]; across: (x−ax) uy − dy ux ∈ [−r, r].
        let mut blo = f64::NEG_INFINITY;
        let mut bhi = f64::INFINITY;
        let mut ok = true;
        for (coef, offset, min, max) in [(ux, dy * uy, 0.0, len), (uy, -dy * ux, -r, r)] {
            // coef·t + offset ∈ [min, max], t = x − ax.
            if coef.abs() < 1e-15 {
                if offset < min || offset > max {
                    ok = false;
                }
            } else {
                let t1 = (min - offset) / coef;
                let t2 = (max - offset) / coef;
                blo = blo.max(t1.min(t2));
                bhi = bhi.min(t1.max(t2));
            }
        }
        if ok && blo <= bhi {
            lo = lo.min(a.x + blo);
            hi = hi.max(a.x + bhi);
        }
    }
    (lo <= hi).then_some((lo, hi))
}

#[cfg(test)]
mod tests {
    use super::*;
    use geo::{LineString, Rect, coord};

    fn rect(w: f64, h: f64) -> Polygon<f64> {
        Rect::new(coord! { x: 0.0, y: 0.0 }, coord! { x: w, y: h }).to_polygon()
    }

    #[test]
    fn straight_line_covers_a_capsule() {
        let water = rect(40.0, 20.0);
        let (r, l) = (0.5, 20.0);
        let path = [coord! { x: 10.0, y: 10.0 }, coord! { x: 30.0, y: 10.0 }];
        let s = coverage(&water, &path, r);
        let exact = (2.0 * r * l + std::f64::consts::PI * r * r) / 800.0;
        assert!(
            (s.coverage - exact).abs() / exact < 0.005,
            "{s:?} vs {exact}"
        );
        assert_eq!(s.redundant_coverage, 0.0);
        assert!((s.free_area_m2 - 800.0).abs() < 1e-9);
        // Densely resampled (a flown trajectory): the same area, still no redundancy.
        let dense: Vec<_> = (0..=2000)
            .map(|k| coord! { x: 10.0 + k as f64 * 0.01, y: 10.0 })
            .collect();
        let d = coverage(&water, &dense, r);
        assert!(
            (d.coverage - s.coverage).abs() < 1e-3 && d.redundant_coverage == 0.0,
            "{d:?}"
        );
        // Diagonal line: same capsule area, whatever the orientation.
        let diag = [
            coord! { x: 5.0, y: 5.0 },
            coord! { x: 5.0 + l / 2f64.sqrt(), y: 5.0 + l / 2f64.sqrt() },
        ];
        let g = coverage(&water, &diag, r);
        assert!((g.coverage - exact).abs() / exact < 0.01, "{g:?}");
    }

    /// A boustrophedon with sweeps one footprint apart covers a rectangle fully.
    #[test]
    fn lawnmower_covers_the_rectangle() {
        let water = rect(20.0, 10.0);
        let mut path = Vec::new();
        for k in 0..10 {
            let y = 0.5 + k as f64;
            let (xa, xb) = if k % 2 == 0 { (0.5, 19.5) } else { (19.5, 0.5) };
            path.push(coord! { x: xa, y: y });
            path.push(coord! { x: xb, y: y });
        }
        let s = coverage(&water, &path, 0.5);
        // Corners of the rectangle outside the end discs are missed: 4·(1 − π/4)·r² per
        // sweep end pair at most, well under 1 %.
        assert!(s.coverage > 0.99, "{s:?}");
        // Adjacent sweeps only touch; U-turns re-join their own sweep ends.
        assert!(s.redundant_coverage < 0.01, "{s:?}");
        assert!((s.covered_area_m2 - s.coverage * 200.0).abs() < 1e-9);
    }

    #[test]
    fn flying_a_line_twice_is_redundant() {
        let water = rect(40.0, 20.0);
        let path = [
            coord! { x: 10.0, y: 10.0 },
            coord! { x: 30.0, y: 10.0 },
            coord! { x: 30.0, y: 15.0 },
            coord! { x: 10.0, y: 15.0 },
            coord! { x: 10.0, y: 10.0 },
            coord! { x: 30.0, y: 10.0 },
        ];
        let s = coverage(&water, &path, 0.5);
        // The strip y = 10 ± 0.5 over x in [10, 30] (20 m², plus end caps partly) again.
        let strip = 20.0 / 800.0;
        assert!(
            s.redundant_coverage > 0.9 * strip && s.redundant_coverage < 1.2 * strip,
            "{s:?}"
        );
    }

    /// The path cut into pieces of `piece_m` of arc length, each a polyline.
    fn pieces(path: &[Coord<f64>], piece_m: f64) -> Vec<LineString<f64>> {
        let mut out = Vec::new();
        let mut cur = vec![path[0]];
        let mut left = piece_m;
        for w in path.windows(2) {
            let (mut a, b) = (w[0], w[1]);
            let mut len = (b - a).x.hypot((b - a).y);
            while len >= left {
                let cut = a + (b - a) * (left / len);
                cur.push(cut);
                out.push(LineString::from(std::mem::replace(&mut cur, vec![cut])));
                a = cut;
                len -= left;
                left = piece_m;
            }
            cur.push(b);
            left -= len;
        }
        if cur.len() >= 2 {
            out.push(LineString::from(cur));
        }
        out
    }

    /// Independent reference of issue 9, with geo's polygon operations instead of the
    /// raster: the path cut into 1 m pieces; each piece's footprint (the piece buffered
    /// by `r`) intersected with the union of the footprints of the pieces that ended more
    /// than 3 m of path before it started; the union of those, within the water, over
    /// the water's area.
    fn reference_redundancy(water: &Polygon<f64>, path: &[Coord<f64>], r: f64) -> f64 {
        use geo::{BooleanOps, Buffer, MultiPolygon};
        let (piece_m, gap_m) = (1.0, 3.0);
        let feet: Vec<MultiPolygon<f64>> =
            pieces(path, piece_m).iter().map(|p| p.buffer(r)).collect();
        let mut earlier = MultiPolygon::<f64>::new(vec![]);
        let mut redundant = MultiPolygon::<f64>::new(vec![]);
        let mut added = 0;
        for (i, f) in feet.iter().enumerate() {
            // Piece j spans [j, j+1] m of arc: it ended more than gap_m before i started.
            while (added as f64 + 1.0) * piece_m < i as f64 * piece_m - gap_m {
                earlier = earlier.union(&feet[added]);
                added += 1;
            }
            if added > 0 {
                redundant = redundant.union(&f.intersection(&earlier));
            }
        }
        redundant.intersection(water).unsigned_area() / water.unsigned_area()
    }

    /// `pts` resampled every `step_m` with a lateral wiggle of `wiggle_m`, as a flown
    /// trajectory at 20 Hz looks.
    fn flown(pts: &[Coord<f64>], step_m: f64, wiggle_m: f64) -> Vec<Coord<f64>> {
        let mut out = Vec::new();
        for w in pts.windows(2) {
            let d = w[1] - w[0];
            let len = d.x.hypot(d.y);
            let n = (len / step_m).ceil().max(1.0) as usize;
            let normal = coord! { x: -d.y / len, y: d.x / len };
            for k in 0..n {
                let t = k as f64 / n as f64;
                let q = out.len() as f64 * 0.1;
                out.push(w[0] + d * t + normal * (wiggle_m * q.sin()));
            }
        }
        out.push(*pts.last().unwrap());
        out
    }

    /// A semicircle from `a` to `b` (bulging to the side of `out`), as a polyline.
    fn u_turn(a: Coord<f64>, b: Coord<f64>, out: f64) -> Vec<Coord<f64>> {
        let c = (a + b) * 0.5;
        let r = (b - a).x.hypot((b - a).y) / 2.0;
        let a0 = (a.y - c.y).atan2(a.x - c.x);
        (0..=16)
            .map(|k| {
                let th = a0 - out * std::f64::consts::PI * k as f64 / 16.0;
                coord! { x: c.x + r * th.cos(), y: c.y + r * th.sin() }
            })
            .collect()
    }

    /// Issue 9: a 41 m line flown twice back to back, as the vehicle flies it (dense,
    /// wiggling samples, a reversal through a 0.2 m turn), was measured 0.000 by the
    /// previous hysteresis. It must count the line's strip once, as the polygon
    /// reference does.
    #[test]
    fn a_line_flown_twice_back_to_back_matches_the_polygon_reference() {
        let water = rect(60.0, 20.0);
        let r = 0.5;
        let (a, b) = (coord! { x: 5.0, y: 10.0 }, coord! { x: 46.0, y: 10.0 });
        let b2 = coord! { x: 46.0, y: 10.2 };
        let mut shape = vec![a, b];
        shape.extend(u_turn(b, b2, -1.0).into_iter().skip(1));
        shape.push(coord! { x: 5.0, y: 10.2 });
        let path = flown(&shape, 0.025, 0.02);
        let s = coverage(&water, &path, r);
        let reference = reference_redundancy(&water, &path, r);
        // The return overlaps 0.8 m of the 1 m strip, over the 41 m less the few metres
        // before the turn: about 31 m² of 1200 m².
        assert!(reference > 0.024 && reference < 0.028, "{reference}");
        assert!(
            (s.redundant_coverage - reference).abs() < 0.05 * reference,
            "raster {} vs reference {reference}",
            s.redundant_coverage
        );
        // The sparse planned path of the same shape: the same figure.
        let sparse = coverage(&water, &shape, r);
        assert!(
            (sparse.redundant_coverage - reference).abs() < 0.05 * reference,
            "{sparse:?} vs {reference}"
        );
    }

    /// A clean lawnmower (sweeps one footprint apart, semicircle U-turns, flown densely
    /// with a 1 cm wiggle, turned 20° off the raster's rows so that the thin overlaps
    /// between neighbours are sampled fairly): redundancy is only the wiggle's overlap
    /// between neighbours, a fraction of a percent, as the polygon reference finds it;
    /// the U-turns re-covering their sweep ends count nothing.
    #[test]
    fn a_clean_lawnmower_is_hardly_redundant_as_the_polygon_reference_finds() {
        use geo::{Point, Rotate};
        let (r, turn) = (0.5, 20.0);
        let origin = Point::new(0.0, 0.0);
        let water = rect(20.0, 8.0).rotate_around_point(turn, origin);
        let mut shape: Vec<Coord<f64>> = Vec::new();
        for k in 0..8 {
            let y = 0.5 + k as f64;
            let (xa, xb) = if k % 2 == 0 { (0.5, 19.5) } else { (19.5, 0.5) };
            let (a, b) = (coord! { x: xa, y: y }, coord! { x: xb, y: y });
            if let Some(&last) = shape.last() {
                let side = if k % 2 == 0 { 1.0 } else { -1.0 };
                shape.extend(u_turn(last, a, side).into_iter().skip(1));
            } else {
                shape.push(a);
            }
            shape.push(b);
        }
        let shape: Vec<Coord<f64>> = LineString::from(shape).rotate_around_point(turn, origin).0;
        for wiggle in [0.0, 0.01] {
            let path = flown(&shape, 0.025, wiggle);
            let s = coverage(&water, &path, r);
            let reference = reference_redundancy(&water, &path, r);
            assert!(s.coverage > 0.98, "{s:?}");
            assert!(reference < 0.005, "{reference}");
            assert!(s.redundant_coverage < 0.005, "{s:?}");
            assert!(
                (s.redundant_coverage - reference).abs() < 0.3 * reference + 2e-4,
                "wiggle {wiggle}: raster {} vs reference {reference}",
                s.redundant_coverage
            );
        }
    }

    #[test]
    fn obstacles_are_not_water() {
        let hole = LineString::from(vec![
            (10.0, 5.0),
            (10.0, 15.0),
            (30.0, 15.0),
            (30.0, 5.0),
            (10.0, 5.0),
        ]);
        let water = Polygon::new(rect(40.0, 20.0).exterior().clone(), vec![hole]);
        assert!((water.unsigned_area() - 600.0).abs() < 1e-9);
        // A line straight through the obstacle covers only its parts in water.
        let path = [coord! { x: 0.0, y: 10.0 }, coord! { x: 40.0, y: 10.0 }];
        let s = coverage(&water, &path, 0.5);
        let exact = 20.0 / 600.0;
        assert!((s.coverage - exact).abs() / exact < 0.01, "{s:?}");
        assert!((s.free_area_m2 - 600.0).abs() < 1e-9);
    }

    #[test]
    fn degenerate_inputs() {
        let water = rect(10.0, 10.0);
        assert_eq!(coverage(&water, &[], 0.5).coverage, 0.0);
        let one = coverage(&water, &[coord! { x: 5.0, y: 5.0 }], 1.0);
        let exact = std::f64::consts::PI / 100.0;
        // 314 cells, about 60 on the edge: a few cells of sampling noise.
        assert!((one.coverage - exact).abs() / exact < 0.03, "{one:?}");
        // Outside the water: nothing.
        assert_eq!(
            coverage(
                &water,
                &[coord! { x: 50.0, y: 5.0 }, coord! { x: 60.0, y: 5.0 }],
                0.5
            )
            .coverage,
            0.0
        );
        // A cell cap coarsens instead of allocating without bound.
        let opts = CoverageOptions {
            cell_m: None,
            max_cells: 1000,
            ..Default::default()
        };
        let c = coverage_with(
            &water,
            &[coord! { x: 0.0, y: 5.0 }, coord! { x: 10.0, y: 5.0 }],
            0.5,
            &opts,
        );
        // About three rows of 0.32 m cells across a 1 m strip: coarse, but bounded and sane.
        assert!((c.coverage - 0.1).abs() < 0.05, "{c:?}");
    }
}
