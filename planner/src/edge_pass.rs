//! Edge passes: sweeps along the workspace's boundary and obstacle edges, half a footprint
//! inside, added where the parallel sweeps R leave water unswept.
//!
//! Why: a parallel sweep must stop half a footprint short of every edge (the vehicle stays
//! in free space), so beside an edge at a small angle α to the sweep direction each sweep
//! line leaves a notch of about w²·cot α / 2 unswept (4 m² at a 1 m footprint beside an
//! edge at 1 : 8), and a shallow apex beyond the last line leaves a sliver up to a
//! footprint thick. No placement of lines one footprint apart reaches them; a pass along
//! the edge sweeps everything within a footprint of it. The paper fills cells with R only;
//! this stage is ours (`edge_passes = false` in the planner options gives the paper's R).
//!
//! Method: the candidates are the free intervals of the line half a footprint inside each
//! edge, within the edge's own span, clipped exactly like the parallel sweeps
//! ([`crate::sweep`]), so they lie in the free region. The water the sweeps leave unswept
//! is rasterised ([`crate::coverage`]'s raster); passes are chosen greedily by the unswept
//! area they sweep, each trimmed to the stretch beside that water, while a pass sweeps at
//! least `min_gain_m2` and at least `min_fill` of its own swath is new water: every pass
//! costs a turn, so it must buy that much. Transitions, unknown here, sweep some of it too.

use crate::coverage::{COVERED, WATER, WaterRaster};
use crate::decompose::cell_of_sweep;
use crate::sweep::{Frame, MIN_SWEEP_LEN_M, free_intervals};
use crate::types::{Cell, Sweep, Workspace};
use geo::LineString;
use geo::orient::{Direction, Orient};
use std::ops::Range;

/// Raster cells per footprint when measuring unswept water (a tenth of a footprint, as
/// the planned-coverage figure).
pub(crate) const CELLS_PER_FOOTPRINT: f64 = 10.0;
/// Bound on the raster (4 bytes a cell): 16 MB; the cell coarsens beyond it.
pub(crate) const MAX_CELLS: usize = 1 << 22;

/// When an edge pass is worth its turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgePassCriteria {
    /// Least unswept water a pass must sweep, square metres.
    pub min_gain_m2: f64,
    /// Least share of its own swath (footprint × length) that must be unswept water: keeps
    /// passes for the notches of shallow edges, not for the scallops at sweep ends that
    /// the U-turns sweep anyway.
    pub min_fill: f64,
}

/// The edge passes to add to `sweeps` (the parallel sweeps of `cells`), in the order
/// chosen: each sweeps the most water that the sweeps and the passes before it leave, and
/// meets `criteria`. A pass is trimmed to the stretch beside unswept water; its
/// [`Sweep::cell`] is the cell holding its midpoint.
pub fn edge_passes(
    ws: &Workspace,
    cells: &[Cell],
    sweeps: &[Sweep],
    criteria: &EdgePassCriteria,
) -> Vec<Sweep> {
    let w = ws.footprint_m;
    let r = 0.5 * w;
    let candidates = candidates(ws);
    if candidates.is_empty() || !criteria.min_gain_m2.is_finite() || !criteria.min_fill.is_finite()
    {
        return Vec::new();
    }
    let Some(mut raster) = WaterRaster::new(&ws.polygon, w / CELLS_PER_FOOTPRINT, MAX_CELLS) else {
        return Vec::new();
    };
    let mut ranges = Vec::new();
    for s in sweeps {
        sweep_out(&mut raster, s, r, &mut ranges);
    }
    // Gains only fall as passes are added (the unswept set shrinks), so a stale gain is an
    // upper bound: re-measure the best until it stays the best (lazy greedy).
    let mut best_of: Vec<(f64, Sweep)> = candidates
        .iter()
        .map(|c| gain(&raster, c, r, &mut ranges))
        .collect();
    let mut fresh = vec![true; candidates.len()];
    let mut done = vec![false; candidates.len()];
    let mut out = Vec::new();
    loop {
        let best = (0..candidates.len())
            .filter(|&i| !done[i])
            .max_by(|&i, &j| best_of[i].0.total_cmp(&best_of[j].0).then(j.cmp(&i)));
        let Some(i) = best else { break };
        if best_of[i].0 < criteria.min_gain_m2.max(f64::MIN_POSITIVE) {
            break;
        }
        if !fresh[i] {
            best_of[i] = gain(&raster, &candidates[i], r, &mut ranges);
            fresh[i] = true;
            continue;
        }
        done[i] = true;
        let (g, pass) = best_of[i];
        if pass.length_m() < MIN_SWEEP_LEN_M || g < criteria.min_fill * w * pass.length_m().max(w) {
            continue;
        }
        sweep_out(&mut raster, &pass, r, &mut ranges);
        fresh.iter_mut().for_each(|f| *f = false);
        out.push(Sweep {
            cell: cell_of_sweep(cells, &pass),
            ..pass
        });
    }
    out
}

/// Marks the water within `r` of `s` swept.
pub(crate) fn sweep_out(
    raster: &mut WaterRaster,
    s: &Sweep,
    r: f64,
    ranges: &mut Vec<Range<usize>>,
) {
    raster.capsule_ranges(s.a, s.b, r, ranges);
    for rg in ranges.drain(..) {
        for c in &mut raster.grid[rg] {
            if *c == WATER {
                *c = COVERED;
            }
        }
    }
}

/// Unswept water within `r` of `s`, square metres, and `s` trimmed to the stretch beside
/// it (the trimmed capsule holds the same unswept cells).
pub(crate) fn gain(
    raster: &WaterRaster,
    s: &Sweep,
    r: f64,
    ranges: &mut Vec<Range<usize>>,
) -> (f64, Sweep) {
    raster.capsule_ranges(s.a, s.b, r, ranges);
    let len = s.length_m();
    let (ux, uy) = ((s.b.x - s.a.x) / len, (s.b.y - s.a.y) / len);
    let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
    let mut n = 0usize;
    for rg in ranges.drain(..) {
        for idx in rg {
            if raster.grid[idx] == WATER {
                n += 1;
                let p = raster.sample(idx);
                let t = ((p.x - s.a.x) * ux + (p.y - s.a.y) * uy).clamp(0.0, len);
                t0 = t0.min(t);
                t1 = t1.max(t);
            }
        }
    }
    if n == 0 {
        return (0.0, *s);
    }
    let at = |t: f64| geo::Coord {
        x: s.a.x + ux * t,
        y: s.a.y + uy * t,
    };
    let trimmed = Sweep {
        a: at(t0),
        b: at(t1),
        cell: s.cell,
    };
    (n as f64 * raster.cell_area_m2(), trimmed)
}

/// The free intervals of the line half a footprint inside every edge of the workspace,
/// within the edge's span.
fn candidates(ws: &Workspace) -> Vec<Sweep> {
    let w = ws.footprint_m;
    // Exterior counter-clockwise, holes clockwise: water lies left of every edge, on the
    // frame's +h side.
    let poly = ws.polygon.orient(Direction::Default);
    let r = 0.5 * w * (1.0 - 1e-9);
    let rings: Vec<&LineString<f64>> = std::iter::once(poly.exterior())
        .chain(poly.interiors())
        .collect();
    let mut out = Vec::new();
    for ring in rings {
        for e in ring.lines() {
            let (dx, dy) = (e.end.x - e.start.x, e.end.y - e.start.y);
            if dx.hypot(dy) < MIN_SWEEP_LEN_M {
                continue;
            }
            let frame = Frame::new(dy.atan2(dx));
            let edges = frame.edges(&poly);
            let (s0, h) = frame.to_frame(e.start);
            let (s1, _) = frame.to_frame(e.end);
            let line = h + 0.5 * w;
            for (a, b) in free_intervals(&edges, &edges, line, r) {
                let (a, b) = (a.max(s0), b.min(s1));
                if b - a >= MIN_SWEEP_LEN_M {
                    out.push(Sweep {
                        a: frame.to_world(a, line),
                        b: frame.to_world(b, line),
                        cell: 0,
                    });
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coverage::coverage;
    use crate::freespace::FreeSpace;
    use crate::sweep::{ParallelSweeps, SweepGenerator};
    use crate::width::min_width;
    use geo::{Coord, Polygon};

    fn ws(poly: Polygon<f64>) -> Workspace {
        Workspace {
            name: "test".into(),
            footprint_m: 1.0,
            polygon: poly,
            origin: None,
            source: "test".into(),
            boundary_open_water: false,
        }
    }

    fn whole(ws: &Workspace) -> Vec<Cell> {
        let (min_width_m, sweep_dir_rad) = min_width(&ws.polygon);
        vec![Cell {
            polygon: ws.polygon.clone(),
            sweep_dir_rad,
            min_width_m,
        }]
    }

    fn crit(min_gain_m2: f64) -> EdgePassCriteria {
        EdgePassCriteria {
            min_gain_m2,
            min_fill: 0.25,
        }
    }

    /// Coverage of the water by sweeps alone, each its own path.
    fn swept(ws: &Workspace, sweeps: &[Sweep]) -> f64 {
        let mut path: Vec<Coord<f64>> = Vec::new();
        for s in sweeps {
            // Join sweeps by a zero-width jump far outside the water: covers nothing.
            path.extend([
                Coord { x: -1e4, y: -1e4 },
                s.a,
                s.b,
                Coord { x: -1e4, y: -1e4 },
            ]);
        }
        coverage(&ws.polygon, &path, 0.5 * ws.footprint_m).coverage
    }

    #[test]
    fn a_rectangle_needs_no_edge_pass() {
        let w = ws(Polygon::new(
            LineString::from(vec![(0.0, 0.0), (30.0, 0.0), (30.0, 20.0), (0.0, 20.0)]),
            vec![],
        ));
        let cells = whole(&w);
        let sweeps = ParallelSweeps.sweeps(&w, &cells);
        assert!(edge_passes(&w, &cells, &sweeps, &crit(2.0)).is_empty());
    }

    #[test]
    fn a_shallow_edge_gets_a_pass_that_sweeps_its_notches_and_stays_in_free_space() {
        // A trapezoid whose top rises 1 : 8 across the 1 m sweeps along x: each line stops
        // half a footprint short of the slope and leaves a notch of about 4 m².
        let w = ws(Polygon::new(
            LineString::from(vec![(0.0, 0.0), (40.0, 0.0), (40.0, 8.0), (0.0, 3.0)]),
            vec![],
        ));
        let cells = vec![Cell {
            polygon: w.polygon.clone(),
            sweep_dir_rad: 0.0,
            min_width_m: 8.0,
        }];
        let sweeps = ParallelSweeps.sweeps(&w, &cells);
        let before = swept(&w, &sweeps);
        let passes = edge_passes(&w, &cells, &sweeps, &crit(2.0));
        assert_eq!(passes.len(), 1, "{passes:?}");
        let p = passes[0];
        // Along the slope, half a footprint below it.
        let slope: Coord<f64> = Coord { x: 40.0, y: 5.0 };
        let len = slope.x.hypot(slope.y);
        let cross = |q: Coord<f64>| (slope.x * (q.y - 3.0) - slope.y * q.x) / len;
        assert!(
            (cross(p.a) + 0.5).abs() < 1e-9 && (cross(p.b) + 0.5).abs() < 1e-9,
            "{p:?}"
        );
        assert!(p.length_m() > 38.0, "{p:?}");
        let fs = FreeSpace::new(&w);
        assert!(fs.contains_segment(p.a, p.b));
        let mut all = sweeps.clone();
        all.extend(passes);
        let after = swept(&w, &all);
        assert!(before < 0.93 && after > 0.99, "{before} → {after}");
    }

    #[test]
    fn passes_beside_an_obstacle_stay_clear_of_it_and_the_gain_bounds_them() {
        // A triangle obstacle with an edge at 1 : 6 to the sweeps.
        let hole = LineString::from(vec![(10.0, 6.0), (22.0, 8.0), (22.0, 6.0)]);
        let w = ws(Polygon::new(
            LineString::from(vec![(0.0, 0.0), (40.0, 0.0), (40.0, 16.0), (0.0, 16.0)]),
            vec![hole],
        ));
        let cells = whole(&w);
        let sweeps = ParallelSweeps.sweeps(&w, &cells);
        let passes = edge_passes(&w, &cells, &sweeps, &crit(1.0));
        assert!(!passes.is_empty());
        let fs = FreeSpace::new(&w);
        for p in &passes {
            assert!(fs.contains_segment(p.a, p.b), "{p:?} leaves free space");
        }
        let mut all = sweeps.clone();
        all.extend(passes.iter().copied());
        assert!(swept(&w, &all) > swept(&w, &sweeps));
        // A higher bar adds fewer passes; an unreachable one none.
        assert!(edge_passes(&w, &cells, &sweeps, &crit(3.0)).len() <= passes.len());
        assert!(edge_passes(&w, &cells, &sweeps, &crit(1e6)).is_empty());
    }
}
