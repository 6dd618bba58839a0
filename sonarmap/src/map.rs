//! An occupancy map of what the sonar has seen: a sparse grid of log-odds cells in the local
//! NED frame, updated by each [`Scan`] with an inverse sonar model.
//!
//! For a beam that hit at range d: the cells inside its cone nearer than d − band are
//! evidence of free water, the cells within ± band of d evidence of an obstacle, the cells
//! behind are not touched (the sonar cannot see there). For a beam that found nothing: free
//! up to its maximum range minus band. The band is the larger of a cell and `sigma_k` times
//! the navigation's position uncertainty combined with the range resolution; the cone is
//! widened by `sigma_k` times the heading uncertainty. So a poorly navigated vehicle builds
//! blurred, larger obstacles rather than sharp wrong ones.
//!
//! Noise does not make obstacles: a cell counts as occupied only once its log-odds passes
//! `occupied_log_odds` (two more hits than misses at the defaults) and it was hit at least
//! `min_hits` times; a spurious echo is one hit somewhere, a dropout one free update of a
//! cell that other pings keep hitting.

use crate::decode::{BeamResult, Scan, wrap_pi};
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

/// Map parameters (defaults for a Ping360-like sonar on a BlueROV2-sized vehicle).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapParams {
    /// Cell size, m. 0.2: a fifth of the paper's 1 m footprint.
    pub cell_m: f64,
    /// Log-odds added to a cell at an echo (0.85: p = 0.7 per hit).
    pub hit_log_odds: f64,
    /// Log-odds added to a cell the beam passed through (−0.4: p = 0.4 per miss).
    pub free_log_odds: f64,
    /// Log-odds are kept within ± this (a cell can change its mind after a few passes).
    pub clamp_log_odds: f64,
    /// A cell is occupied from this log-odds on (1.5: two hits net of misses).
    pub occupied_log_odds: f64,
    /// … and once hit this many times.
    pub min_hits: u32,
    /// How many standard deviations the bands and the clearance span.
    pub sigma_k: f64,
    /// Range resolution of the sonar, m (σ; Ping360 at 20 m: a few cm).
    pub range_sigma_m: f64,
    /// Half the sonar's own beam width added to the bin's, rad (Ping360: 1°).
    pub beam_half_width_rad: f64,
    /// Occupied cells closer than this belong to one obstacle, m.
    pub link_m: f64,
    /// The vehicle's half-size, m: part of every obstacle's clearance (BlueROV2: the
    /// circle through its frame's corners, 0.283 m).
    pub vehicle_half_size_m: f64,
    /// How far an obstacle is assumed to reach behind its seen face into water not yet
    /// seen free, m, at most (and at most its seen width): a sonar sees only the near side.
    pub max_hidden_depth_m: f64,
}

impl Default for MapParams {
    fn default() -> Self {
        MapParams {
            cell_m: 0.2,
            hit_log_odds: 0.85,
            free_log_odds: -0.4,
            clamp_log_odds: 4.0,
            occupied_log_odds: 1.5,
            min_hits: 2,
            sigma_k: 2.0,
            range_sigma_m: 0.05,
            beam_half_width_rad: 1f64.to_radians(),
            link_m: 0.5,
            vehicle_half_size_m: 0.283,
            max_hidden_depth_m: 3.0,
        }
    }
}

impl MapParams {
    /// Checks the numbers; returns the field and what is wrong.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let pos = |k: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err((k, format!("must be > 0, got {v}")))
            }
        };
        let nonneg = |k: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err((k, format!("must be ≥ 0, got {v}")))
            }
        };
        pos("cell_m", self.cell_m)?;
        pos("hit_log_odds", self.hit_log_odds)?;
        if !(self.free_log_odds.is_finite() && self.free_log_odds < 0.0) {
            return Err((
                "free_log_odds",
                format!("must be < 0, got {}", self.free_log_odds),
            ));
        }
        pos("clamp_log_odds", self.clamp_log_odds)?;
        pos("occupied_log_odds", self.occupied_log_odds)?;
        pos("sigma_k", self.sigma_k)?;
        nonneg("range_sigma_m", self.range_sigma_m)?;
        nonneg("beam_half_width_rad", self.beam_half_width_rad)?;
        nonneg("link_m", self.link_m)?;
        nonneg("vehicle_half_size_m", self.vehicle_half_size_m)?;
        nonneg("max_hidden_depth_m", self.max_hidden_depth_m)?;
        Ok(())
    }
}

/// One cell's evidence.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Cell {
    pub log_odds: f64,
    /// Echoes placed in it.
    pub hits: u32,
    /// Sum of the unit vectors from the sensor to it over its hits (which way it was seen).
    pub view_sum: [f64; 2],
    /// Largest position σ of the navigation at its hits, m.
    pub sigma_m: f64,
}

/// Cell index (i along north, j along east).
pub type Key = (i32, i32);

/// The occupancy map.
#[derive(Debug, Clone)]
pub struct ObstacleMap {
    pub params: MapParams,
    cells: HashMap<Key, Cell>,
    scans: u64,
}

impl ObstacleMap {
    pub fn new(params: MapParams) -> Self {
        ObstacleMap {
            params,
            cells: HashMap::new(),
            scans: 0,
        }
    }

    /// Scans integrated so far.
    pub fn scans(&self) -> u64 {
        self.scans
    }

    /// The cell holding point `p` (NE, m).
    pub fn key(&self, p: [f64; 2]) -> Key {
        let c = self.params.cell_m;
        ((p[0] / c).floor() as i32, (p[1] / c).floor() as i32)
    }

    /// Centre of cell `k`, m.
    pub fn centre(&self, k: Key) -> [f64; 2] {
        let c = self.params.cell_m;
        [(f64::from(k.0) + 0.5) * c, (f64::from(k.1) + 0.5) * c]
    }

    pub fn cell(&self, k: Key) -> Option<&Cell> {
        self.cells.get(&k)
    }

    /// Every cell with evidence.
    pub fn cells(&self) -> impl Iterator<Item = (Key, &Cell)> {
        self.cells.iter().map(|(k, c)| (*k, c))
    }

    /// Whether cell `k` counts as occupied.
    pub fn occupied(&self, k: Key) -> bool {
        self.cells.get(&k).is_some_and(|c| self.is_occupied(c))
    }

    pub(crate) fn is_occupied(&self, c: &Cell) -> bool {
        c.log_odds >= self.params.occupied_log_odds && c.hits >= self.params.min_hits
    }

    /// Whether cell `k` has been seen free more than occupied.
    pub fn seen_free(&self, k: Key) -> bool {
        self.cells.get(&k).is_some_and(|c| c.log_odds < 0.0)
    }

    /// Adds one scan's evidence.
    pub fn integrate(&mut self, scan: &Scan) {
        let p = self.params;
        let cell = p.cell_m;
        let sigma = scan.pos_sigma_m.max(0.0).hypot(p.range_sigma_m);
        let band = cell.max(p.sigma_k * sigma);
        let widen = p.beam_half_width_rad + p.sigma_k * scan.yaw_sigma_rad.max(0.0);
        let mut hits: Vec<(Key, [f64; 2])> = Vec::new();
        let mut free: Vec<Key> = Vec::new();
        for b in &scan.beams {
            let (hit_at, reach) = match b.result {
                BeamResult::Hit { range_m } => (Some(range_m), range_m + band),
                BeamResult::Clear { range_m } => (None, range_m - band),
            };
            if reach <= 0.0 {
                continue;
            }
            let half = b.half_width_rad + widen;
            let o = b.origin_ne_m;
            // Bounding box of the sector: the origin and the arc's ends and middle.
            let mut lo = o;
            let mut hi = o;
            for a in [-half, -0.5 * half, 0.0, 0.5 * half, half] {
                let q = [
                    o[0] + reach * (b.bearing_rad + a).cos(),
                    o[1] + reach * (b.bearing_rad + a).sin(),
                ];
                for k in 0..2 {
                    lo[k] = lo[k].min(q[k]);
                    hi[k] = hi[k].max(q[k]);
                }
            }
            let (k0, k1) = (self.key(lo), self.key(hi));
            for i in k0.0..=k1.0 {
                for j in k0.1..=k1.1 {
                    let c = self.centre((i, j));
                    let v = [c[0] - o[0], c[1] - o[1]];
                    let r = v[0].hypot(v[1]);
                    // Cells whose centre is in the cone: no padding, which would carve the
                    // edge of what a neighbouring bin sees, or widen every echo by a cell.
                    if r > reach
                        || r == 0.0
                        || wrap_pi(v[1].atan2(v[0]) - b.bearing_rad).abs() > half
                    {
                        continue;
                    }
                    match hit_at {
                        Some(d) if (r - d).abs() <= band => {
                            hits.push(((i, j), [v[0] / r, v[1] / r]))
                        }
                        Some(d) if r < d - band => free.push((i, j)),
                        Some(_) => {}
                        None => free.push((i, j)),
                    }
                }
            }
            // Near the sensor the cone may be narrower than a cell: the echo's own cell.
            if let Some(q) = b.hit_point() {
                let d = hit_at.unwrap_or(0.0).max(1e-9);
                let u = [(q[0] - o[0]) / d, (q[1] - o[1]) / d];
                hits.push((self.key(q), u));
            }
        }
        // Each cell once per scan: an echo outweighs a miss of another beam in the same
        // scan (adjacent bins overlap by the padding).
        hits.sort_by_key(|h| h.0);
        hits.dedup_by_key(|h| h.0);
        free.sort_unstable();
        free.dedup();
        let clamp = p.clamp_log_odds;
        for k in free {
            if hits.binary_search_by_key(&k, |h| h.0).is_ok() {
                continue;
            }
            let c = self.cells.entry(k).or_default();
            c.log_odds = (c.log_odds + p.free_log_odds).max(-clamp);
        }
        for (k, view) in hits {
            let c = self.cells.entry(k).or_default();
            c.log_odds = (c.log_odds + p.hit_log_odds).min(clamp);
            c.hits += 1;
            c.view_sum[0] += view[0];
            c.view_sum[1] += view[1];
            c.sigma_m = c.sigma_m.max(scan.pos_sigma_m);
        }
        self.scans += 1;
    }
}
