//! Several vehicles sharing one area (issue 19, item 2): the free water split into one
//! region per vehicle so that the longest mission (the makespan) is as short as
//! possible, every region planned by the same min-turn pipeline.
//!
//! # Split
//! Regions are bands of the free water between cut lines. For each candidate direction
//! of the cuts — along the whole area's sweep direction (cuts between sweep lines cost
//! no extra turns) and across it — the cuts start at equal areas and are then moved by
//! the measured times: each region is planned with the full pipeline
//! ([`crate::pipeline::plan_region`]: its sweeps, transitions and dock legs anywhere in
//! the area's free water), its mission time `T_k` split into the dock transit `c_k` and
//! a rate `ρ_k = (T_k − c_k) / A_k` per square metre, and the areas re-chosen so that
//! `c_k + ρ_k A_k` is the same for all, `Σ A_k = A`. A few rounds of that converge (the
//! rates hardly move); the best round of the best direction is kept. DARP's code
//! (CC BY-NC) is not used; its grid-cell assignment knows nothing of turns.
//!
//! A band that falls into several pieces (an island or a bay across it) keeps its
//! largest piece; the others join the neighbouring region they share a cut with, so
//! every region is one connected polygon.
//!
//! # Separation
//! Regions partition the water (a buffer between them would leave water unswept), so
//! neighbours' border sweeps lie one footprint apart and separation is a matter of
//! timing. Every vehicle's path is timed with the [`TimeModel`] from its launch; a
//! vehicle is in the water from its launch until it is back at its dock (then it is
//! recovered). Vehicles sharing a dock launch one after the other, each once the one
//! before is `separation_m` away. Each closed tour may be flown either way round, and
//! the launch order is free: of all those choices the one keeping the vehicles farthest
//! apart (then the shortest makespan) is taken, and the closest approach between any two
//! vehicles in the water at the same time is reported against `separation_m`
//! (`separation_held`).

use crate::coverage::cumulative_coverage;
use crate::freespace::FreeSpace;
use crate::pipeline::{PlanError, PlanOptions, plan_region};
use crate::timing::TimeModel;
use crate::types::{Plan, Point, Workspace, WorkspaceGeometry, polygon_serde};
use geo::{Area, BooleanOps, Buffer, Coord, LineString, MultiPolygon, Polygon};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

/// One vehicle of a fleet plan.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct VehiclePlan {
    /// 1, 2, …: also the MAVLink system id the companion will fly it as.
    pub id: usize,
    /// Its dock `[x, y]`, metres: where its path starts and ends.
    pub dock: [f64; 2],
    /// Its region of the free water (boundary and obstacle rings, metres).
    pub region: RegionGeometry,
    pub region_area_m2: f64,
    /// The region's plan (the same format as a single-vehicle plan.json): path, legs,
    /// sweeps, cells, sorties when the endurance is limited.
    pub plan: Plan,
    pub length_m: f64,
    /// Mission time in the time model, seconds (its sorties' total with an endurance).
    pub time_s: f64,
    /// Dock → region and region → dock, seconds.
    pub dock_transit_s: f64,
    /// When it launches, seconds after the first vehicle.
    pub launch_s: f64,
    /// True when it flies its plan's path backwards (for separation; same length).
    pub reversed: bool,
}

/// A region's polygon as rings.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RegionGeometry {
    pub boundary: Vec<[f64; 2]>,
    pub obstacles: Vec<Vec<[f64; 2]>>,
}

/// Where two vehicles came closest.
#[derive(Debug, Clone, Copy, Serialize, Deserialize)]
pub struct Approach {
    pub distance_m: f64,
    /// Seconds after the first launch.
    pub t_s: f64,
    pub vehicles: [usize; 2],
}

/// One candidate split that was planned.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SplitRound {
    pub direction_deg: f64,
    pub round: usize,
    pub makespan_s: f64,
    /// Each region's time, seconds.
    pub times_s: Vec<f64>,
}

/// A fleet plan: plan.json for `--vehicles N > 1`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FleetPlan {
    /// The whole area.
    pub workspace: WorkspaceGeometry,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub origin: Option<geodesy::GeoOrigin>,
    pub num_vehicles: usize,
    pub vehicles: Vec<VehiclePlan>,
    /// The longest vehicle's launch + mission time, seconds.
    pub makespan_s: f64,
    /// One vehicle flying the whole area from the first dock, seconds.
    pub single_vehicle_time_s: f64,
    /// The longest dock round trip of any vehicle, seconds.
    pub longest_dock_transit_s: f64,
    /// `1.15 · single / N + longest dock transit`: the goal for the makespan.
    pub makespan_goal_s: f64,
    pub separation_m: f64,
    /// Least distance between two vehicles in the water at the same time, metres
    /// (infinite for one vehicle).
    pub closest_approach_m: f64,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub closest_approach: Option<Approach>,
    pub separation_held: bool,
    /// Union coverage of all vehicles' paths over the area's free water.
    pub coverage: f64,
    /// Direction of the cut lines, degrees from x (north) towards y (east), and the cuts'
    /// offsets across it, metres.
    pub cut_direction_deg: f64,
    pub cuts_m: Vec<f64>,
    /// Every split planned on the way, for the record.
    pub rounds: Vec<SplitRound>,
    pub time_model: TimeModel,
    /// Sampling step of the separation check, seconds (positions err by at most
    /// `speed · step`).
    pub separation_step_s: f64,
    pub timings_ms: BTreeMap<String, f64>,
    pub notes: Vec<String>,
}

/// Rounds of cut re-balancing per direction.
pub const BALANCE_ROUNDS: usize = 4;
/// Stop re-balancing when the slowest region is within this of the fastest.
pub const BALANCE_TOLERANCE: f64 = 0.02;
/// Least share of the area a region is given.
const MIN_SHARE: f64 = 0.02;

/// A vehicle's time: its sorties' total, else its path's.
fn plan_time(p: &Plan, tm: &TimeModel) -> f64 {
    match &p.sorties {
        Some(s) => s.total_time_s,
        None => p
            .legs
            .iter()
            .map(|l| tm.leg_s(&p.path[l.start..=l.end]))
            .sum(),
    }
}

/// The dock round trip of a plan: its first and last transition (of each sortie).
fn dock_transit(p: &Plan, tm: &TimeModel) -> f64 {
    if let Some(s) = &p.sorties {
        return s
            .sorties
            .iter()
            .map(|x| x.dock_out.time_s + x.dock_in.time_s)
            .fold(0.0, f64::max);
    }
    let leg = |i: usize| {
        let l = &p.legs[i];
        tm.leg_s(&p.path[l.start..=l.end])
    };
    match p.legs.len() {
        0 => 0.0,
        1 => leg(0),
        n => leg(0) + leg(n - 1),
    }
}

fn pt(p: [f64; 2]) -> Point {
    Point { x: p[0], y: p[1] }
}

/// The frame of the cuts: offset `h` across direction θ.
#[derive(Clone, Copy)]
struct Across {
    c: f64,
    s: f64,
}

impl Across {
    fn new(theta: f64) -> Self {
        let (s, c) = theta.sin_cos();
        Self { c, s }
    }
    fn h(&self, p: Coord<f64>) -> f64 {
        -p.x * self.s + p.y * self.c
    }
    fn along(&self, p: Coord<f64>) -> f64 {
        p.x * self.c + p.y * self.s
    }
    fn world(&self, along: f64, h: f64) -> Coord<f64> {
        Coord {
            x: along * self.c - h * self.s,
            y: along * self.s + h * self.c,
        }
    }
    /// The band `h0 ≤ h ≤ h1` as a polygon reaching past `water`.
    fn band(&self, water: &Polygon<f64>, h0: f64, h1: f64) -> Polygon<f64> {
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in water.exterior().coords() {
            let a = self.along(*p);
            lo = lo.min(a);
            hi = hi.max(a);
        }
        let (lo, hi) = (lo - 10.0, hi + 10.0);
        Polygon::new(
            LineString::from(vec![
                self.world(lo, h0),
                self.world(hi, h0),
                self.world(hi, h1),
                self.world(lo, h1),
            ]),
            vec![],
        )
    }
    fn extent(&self, water: &Polygon<f64>) -> (f64, f64) {
        let mut e = (f64::INFINITY, f64::NEG_INFINITY);
        for p in water.exterior().coords() {
            let h = self.h(*p);
            e = (e.0.min(h), e.1.max(h));
        }
        e
    }
}

fn area(mp: &MultiPolygon<f64>) -> f64 {
    mp.unsigned_area()
}

/// Offsets of the cuts that give the bands the area `shares` (in order).
fn cuts_for(water: &Polygon<f64>, fr: Across, shares: &[f64]) -> Vec<f64> {
    let (lo, hi) = fr.extent(water);
    let total = water.unsigned_area();
    let below = |h: f64| area(&water.intersection(&fr.band(water, lo - 1.0, h)));
    let mut cuts = Vec::new();
    let mut acc = 0.0;
    for s in &shares[..shares.len() - 1] {
        acc += s;
        let target = acc * total;
        let (mut a, mut b) = (cuts.last().copied().unwrap_or(lo), hi);
        for _ in 0..50 {
            let m = 0.5 * (a + b);
            if below(m) < target {
                a = m;
            } else {
                b = m;
            }
            if b - a < 1e-3 {
                break;
            }
        }
        cuts.push(0.5 * (a + b));
    }
    cuts
}

/// How far a stray piece is grown to meet the region across its cut, metres.
const JOIN_SNAP_M: f64 = 1e-6;

/// The regions between `cuts`: one connected polygon each (module doc), in band order
/// (a piece that can join no band's region comes last, on its own). A band with no
/// water at all gives no region.
fn regions(water: &Polygon<f64>, fr: Across, cuts: &[f64]) -> Vec<Polygon<f64>> {
    let (lo, hi) = fr.extent(water);
    let mut edges = vec![lo - 1.0];
    edges.extend_from_slice(cuts);
    edges.push(hi + 1.0);
    // Pieces of each band, largest first.
    let mut pieces: Vec<Vec<Polygon<f64>>> = edges
        .windows(2)
        .map(|w| {
            let mut v: Vec<Polygon<f64>> = water.intersection(&fr.band(water, w[0], w[1])).0;
            v.retain(|p| p.unsigned_area() > 1e-6);
            v.sort_by(|a, b| b.unsigned_area().total_cmp(&a.unsigned_area()));
            v
        })
        .collect();
    let n = pieces.len();
    let mut core: Vec<Option<Polygon<f64>>> = pieces
        .iter_mut()
        .map(|v| (!v.is_empty()).then(|| v.remove(0)))
        .collect();
    // Strays join a neighbouring band's region they share a cut with.
    let mut strays: Vec<(usize, Polygon<f64>)> = pieces
        .into_iter()
        .enumerate()
        .flat_map(|(k, v)| v.into_iter().map(move |p| (k, p)))
        .collect();
    for _ in 0..=strays.len() {
        if strays.is_empty() {
            break;
        }
        let mut left = Vec::new();
        for (k, p) in strays {
            let mut joined = false;
            // The neighbouring bands' regions first; then any region (the piece across the
            // cut may itself have joined another band's region).
            let order = [k.wrapping_sub(1), k + 1].into_iter().chain(0..n);
            for j in order {
                if j >= n {
                    continue;
                }
                if let Some(c) = &core[j] {
                    let mut u = c.union(&p);
                    if u.0.len() != 1 {
                        // The pieces came from separate intersections: their shared cut
                        // may differ by rounding. Close it by a micrometre, then trim
                        // back to the water.
                        u = c.union(&p.buffer(JOIN_SNAP_M)).intersection(water);
                        u.0.retain(|q| q.unsigned_area() > 1e-9);
                    }
                    if u.0.len() == 1 {
                        core[j] = Some(u.0.into_iter().next().expect("one polygon"));
                        joined = true;
                        break;
                    }
                }
            }
            if !joined {
                left.push((k, p));
            }
        }
        strays = left;
    }
    // A piece that joins no region stays a region of its own: the caller then has more
    // regions than vehicles and drops this split.
    core.into_iter()
        .flatten()
        .chain(strays.into_iter().map(|(_, p)| p))
        .collect()
}

/// The docks of `n` vehicles: per vehicle, or one shared.
fn docks(opts: &PlanOptions, n: usize, default: [f64; 2]) -> Result<Vec<[f64; 2]>, PlanError> {
    match &opts.docks {
        None => Ok(vec![opts.start.unwrap_or(default); n]),
        Some(d) if d.len() == 1 => Ok(vec![d[0]; n]),
        Some(d) if d.len() == n => Ok(d.clone()),
        Some(d) => Err(PlanError::Options {
            detail: format!(
                "docks: {} given for {n} vehicles; give one per vehicle or one shared",
                d.len()
            ),
        }),
    }
}

/// Plans `opts.vehicles` vehicles over `ws` (module doc).
pub fn plan_fleet(ws_in: &Workspace, opts: &PlanOptions) -> Result<FleetPlan, PlanError> {
    let t_start = Instant::now();
    let mut timings_ms = BTreeMap::new();
    let mut notes = Vec::new();
    let n = opts.vehicles;
    if n == 0 {
        return Err(PlanError::Options {
            detail: "vehicles must be at least 1".into(),
        });
    }
    let mut ws = ws_in.clone();
    if let Some(f) = opts.footprint_m {
        ws.footprint_m = f;
    }
    if n > 1 && crate::margin::applies(&ws, opts.boundary_margin_m) {
        return Err(PlanError::Options {
            detail: format!(
                "boundary_margin_m = {} m with {n} vehicles: a fleet's regions are not grown \
                 yet; plan one vehicle, or set boundary_margin_m = 0",
                opts.boundary_margin_m
            ),
        });
    }
    let tm = opts.time_model();
    let single_opts = PlanOptions {
        vehicles: 1,
        docks: None,
        ..opts.clone()
    };
    if let Some(d) = &opts.docks {
        if d.len() != 1 && d.len() != n {
            return Err(PlanError::Options {
                detail: format!(
                    "docks: {} given for {n} vehicles; give one per vehicle or one shared",
                    d.len()
                ),
            });
        }
        for (i, p) in d.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(PlanError::Options {
                    detail: format!("docks[{i}] must be finite, got [{}, {}]", p[0], p[1]),
                });
            }
        }
    }
    // One vehicle over everything: the reference, and the default dock.
    let first_dock = opts.docks.as_ref().map(|d| d[0]).or(opts.start);
    let single = plan_region(
        &ws,
        None,
        &PlanOptions {
            start: first_dock,
            ..single_opts.clone()
        },
        false,
    )?;
    let single_time = plan_time(&single, &tm);
    let dock_list = docks(opts, n, single.start)?;
    timings_ms.insert("single".into(), ms(t_start));
    let water = FreeSpace::new(&ws).water;
    let total_area = water.unsigned_area();

    // The area's main sweep direction: that of its largest cell.
    let main_dir = single
        .cells
        .iter()
        .max_by(|a, b| {
            a.polygon
                .unsigned_area()
                .total_cmp(&b.polygon.unsigned_area())
        })
        .map_or(0.0, |c| c.sweep_dir_rad);
    let directions = if n == 1 {
        vec![main_dir]
    } else {
        vec![main_dir, main_dir + std::f64::consts::FRAC_PI_2]
    };

    struct Candidate {
        theta: f64,
        cuts: Vec<f64>,
        regions: Vec<Polygon<f64>>,
        plans: Vec<Plan>,
        assign: Vec<usize>,
        makespan: f64,
    }
    let mut best: Option<Candidate> = None;
    let mut rounds = Vec::new();
    for &theta in &directions {
        let fr = Across::new(theta);
        let mut shares = vec![1.0 / n as f64; n];
        let mut assign: Option<Vec<usize>> = None;
        for round in 0..BALANCE_ROUNDS {
            let cuts = if n == 1 {
                Vec::new()
            } else {
                cuts_for(&water, fr, &shares)
            };
            let regs = if n == 1 {
                vec![water.clone()]
            } else {
                regions(&water, fr, &cuts)
            };
            if regs.len() != n {
                notes.push(format!(
                    "cuts at {:.0}° give {} regions for {n} vehicles; direction skipped",
                    theta.to_degrees(),
                    regs.len()
                ));
                break;
            }
            // Docks to regions: the assignment with the least longest estimated time.
            let a = assign
                .get_or_insert_with(|| {
                    assign_docks(&regs, &dock_list, single_time, total_area, &tm)
                })
                .clone();
            let mut plans = Vec::with_capacity(n);
            for (k, r) in regs.iter().enumerate() {
                let rws = Workspace {
                    name: format!("{}-v{}", ws.name, a[k] + 1),
                    footprint_m: ws.footprint_m,
                    polygon: r.clone(),
                    origin: ws.origin,
                    source: ws.source.clone(),
                    boundary_open_water: false,
                };
                let o = PlanOptions {
                    start: Some(dock_list[a[k]]),
                    ..single_opts.clone()
                };
                plans.push(plan_region(&rws, Some(&ws), &o, false)?);
            }
            let times: Vec<f64> = plans.iter().map(|p| plan_time(p, &tm)).collect();
            let transits: Vec<f64> = plans.iter().map(|p| dock_transit(p, &tm)).collect();
            let makespan = times.iter().copied().fold(0.0, f64::max);
            rounds.push(SplitRound {
                direction_deg: theta.to_degrees(),
                round,
                makespan_s: makespan,
                times_s: times.clone(),
            });
            tracing::debug!(
                direction_deg = theta.to_degrees(),
                round,
                makespan,
                "fleet split planned"
            );
            if best.as_ref().is_none_or(|b| makespan < b.makespan) {
                best = Some(Candidate {
                    theta,
                    cuts: cuts.clone(),
                    regions: regs.clone(),
                    plans,
                    assign: a.clone(),
                    makespan,
                });
            }
            let min = times.iter().copied().fold(f64::INFINITY, f64::min);
            if n == 1 || makespan <= min * (1.0 + BALANCE_TOLERANCE) {
                break;
            }
            // Re-balance: c_k + ρ_k A_k equal for all (module doc).
            let areas: Vec<f64> = regs.iter().map(|r| r.unsigned_area()).collect();
            let c: Vec<f64> = (0..n).map(|k| transits[k].min(times[k] * 0.9)).collect();
            let rho: Vec<f64> = (0..n)
                .map(|k| ((times[k] - c[k]) / areas[k].max(1e-9)).max(1e-12))
                .collect();
            let t_star = (total_area + (0..n).map(|k| c[k] / rho[k]).sum::<f64>())
                / (0..n).map(|k| 1.0 / rho[k]).sum::<f64>();
            let mut new: Vec<f64> = (0..n)
                .map(|k| ((t_star - c[k]) / rho[k] / total_area).max(MIN_SHARE))
                .collect();
            let sum: f64 = new.iter().sum();
            new.iter_mut().for_each(|s| *s /= sum);
            shares = new;
        }
    }
    let best = best.ok_or_else(|| PlanError::Options {
        detail: format!(
            "no split of {} into {n} connected regions was found",
            ws.name
        ),
    })?;
    timings_ms.insert("split".into(), ms(t_start));

    // Timing, orientation and launches for separation.
    let dt = (best.makespan / 2e5).max(0.5);
    let sep = opts.separation_m;
    let samples: Vec<[Vec<Point>; 2]> = best
        .plans
        .iter()
        .map(|p| {
            let path = timed_path(p);
            let rev: Vec<Point> = path.iter().rev().copied().collect();
            [tm.sample(&path, dt), tm.sample(&rev, dt)]
        })
        .collect();
    let shared: Vec<bool> = (0..n)
        .map(|k| (0..n).any(|j| j != k && best.plans[j].start == best.plans[k].start))
        .collect();
    let schedule = schedule(&samples, &best.plans, &shared, sep, dt);
    timings_ms.insert("separation".into(), ms(t_start));

    // Union coverage of all paths.
    let paths: Vec<Vec<Point>> = best.plans.iter().map(timed_path).collect();
    let refs: Vec<&[Point]> = paths.iter().map(|p| p.as_slice()).collect();
    let coverage = cumulative_coverage(&water, &refs, ws.footprint_m / 2.0)
        .last()
        .copied()
        .unwrap_or(0.0);

    let mut vehicles: Vec<VehiclePlan> = best
        .plans
        .into_iter()
        .zip(&best.regions)
        .enumerate()
        .map(|(k, (plan, r))| {
            let time_s = plan_time(&plan, &tm);
            VehiclePlan {
                id: best.assign[k] + 1,
                dock: dock_list[best.assign[k]],
                region: RegionGeometry {
                    boundary: polygon_serde::ring_to_vec(r.exterior()),
                    obstacles: r
                        .interiors()
                        .iter()
                        .map(polygon_serde::ring_to_vec)
                        .collect(),
                },
                region_area_m2: r.unsigned_area(),
                length_m: plan.path_length_m,
                time_s,
                dock_transit_s: dock_transit(&plan, &tm),
                launch_s: schedule.launch_s[k],
                reversed: schedule.reversed[k],
                plan,
            }
        })
        .collect();
    vehicles.sort_by_key(|v| v.id);
    let makespan = vehicles
        .iter()
        .map(|v| v.launch_s + v.time_s)
        .fold(0.0, f64::max);
    let longest_transit = vehicles
        .iter()
        .map(|v| v.dock_transit_s)
        .fold(0.0, f64::max);
    // The approach names vehicle ids, not region indices.
    let closest = schedule.closest.map(|c| Approach {
        vehicles: [
            best.assign[c.vehicles[0]] + 1,
            best.assign[c.vehicles[1]] + 1,
        ],
        ..c
    });
    let closest_m = closest.map_or(f64::INFINITY, |c| c.distance_m);
    if closest_m < sep {
        notes.push(format!(
            "vehicles {} and {} come within {closest_m:.2} m of each other at t = {:.0} s, \
             less than the separation of {sep} m",
            closest.map_or(0, |c| c.vehicles[0]),
            closest.map_or(0, |c| c.vehicles[1]),
            closest.map_or(0.0, |c| c.t_s)
        ));
    }
    timings_ms.insert("total".into(), ms(t_start));
    Ok(FleetPlan {
        workspace: single.workspace.clone(),
        origin: ws.origin,
        num_vehicles: n,
        vehicles,
        makespan_s: makespan,
        single_vehicle_time_s: single_time,
        longest_dock_transit_s: longest_transit,
        makespan_goal_s: 1.15 * single_time / n as f64 + longest_transit,
        separation_m: sep,
        closest_approach_m: closest_m,
        closest_approach: closest,
        separation_held: closest_m >= sep,
        coverage,
        cut_direction_deg: best.theta.to_degrees(),
        cuts_m: best.cuts,
        rounds,
        time_model: tm,
        separation_step_s: dt,
        timings_ms,
        notes,
    })
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// The path a vehicle flies: its sorties one after the other, else its plan's path.
pub fn timed_path(p: &Plan) -> Vec<Point> {
    match &p.sorties {
        Some(s) => s
            .sorties
            .iter()
            .flat_map(|x| x.path.iter().map(|&q| pt(q)))
            .collect(),
        None => p.path.iter().map(|&q| pt(q)).collect(),
    }
}

/// Which dock serves which region: `out[k]` the dock (vehicle) index of region `k`, the
/// permutation with the least longest estimated time (area share of the single
/// vehicle's time plus the round trip to the region); identity for a shared dock.
fn assign_docks(
    regs: &[Polygon<f64>],
    docks: &[[f64; 2]],
    single_time: f64,
    total_area: f64,
    tm: &TimeModel,
) -> Vec<usize> {
    let n = regs.len();
    let all_same = docks.iter().all(|d| *d == docks[0]);
    if all_same || n > 8 {
        return (0..n).collect();
    }
    let est = |k: usize, d: usize| {
        let dist = regs[k]
            .exterior()
            .coords()
            .map(|c| (c.x - docks[d][0]).hypot(c.y - docks[d][1]))
            .fold(f64::INFINITY, f64::min);
        single_time * regs[k].unsigned_area() / total_area + 2.0 * tm.stretch_s(dist)
    };
    let mut perm: Vec<usize> = (0..n).collect();
    let mut best = (f64::INFINITY, perm.clone());
    permutations(&mut perm, 0, &mut |p| {
        let worst = (0..n).map(|k| est(k, p[k])).fold(0.0, f64::max);
        if worst < best.0 {
            best = (worst, p.to_vec());
        }
    });
    best.1
}

fn permutations(v: &mut Vec<usize>, k: usize, f: &mut impl FnMut(&[usize])) {
    if k == v.len() {
        f(v);
        return;
    }
    for i in k..v.len() {
        v.swap(k, i);
        permutations(v, k + 1, f);
        v.swap(k, i);
    }
}

/// The separation schedule: launch times, orientations, and the closest approach.
struct Schedule {
    launch_s: Vec<f64>,
    reversed: Vec<bool>,
    closest: Option<Approach>,
}

/// Least distance between vehicles `a` and `b` flying `sa` from sample `la` and `sb` from
/// sample `lb` on (samples `dt` apart): distance, sample index. Between two samples each
/// vehicle moves along the straight line between them, so the minimum is taken over the
/// whole interval (the closest point of approach of two linear motions), not only at the
/// samples: the separation holds at every instant, not just every `dt`.
fn closest_pair(sa: &[Point], la: usize, sb: &[Point], lb: usize) -> (f64, usize) {
    let start = la.max(lb);
    let end = (la + sa.len()).min(lb + sb.len());
    let mut best = (f64::INFINITY, start);
    for t in start..end {
        let (p, q) = (sa[t - la], sb[t - lb]);
        let r0 = (p.x - q.x, p.y - q.y);
        let (mut d, mut at) = (r0.0.hypot(r0.1), t);
        if t + 1 < end {
            let (p1, q1) = (sa[t + 1 - la], sb[t + 1 - lb]);
            let dr = (p1.x - q1.x - r0.0, p1.y - q1.y - r0.1);
            let dr2 = dr.0 * dr.0 + dr.1 * dr.1;
            if dr2 > 0.0 {
                let s = (-(r0.0 * dr.0 + r0.1 * dr.1) / dr2).clamp(0.0, 1.0);
                let ds = (r0.0 + s * dr.0).hypot(r0.1 + s * dr.1);
                if ds < d {
                    // The sample nearest the closest point of approach.
                    (d, at) = (ds, t + usize::from(s > 0.5));
                }
            }
        }
        if d < best.0 {
            best = (d, at);
        }
    }
    best
}

/// Extra launch delays tried per vehicle after the orientation and order search,
/// seconds: a vehicle held back a little often clears a neighbour it would meet at a
/// shared border or on its way out.
const EXTRA_DELAYS_S: [f64; 8] = [0.0, 10.0, 30.0, 60.0, 120.0, 240.0, 480.0, 960.0];

/// Chooses orientations and (for shared docks) the launch order and stagger that keep
/// the vehicles farthest apart, then the shortest makespan (module doc); then, vehicle by
/// vehicle, an extra launch delay from [`EXTRA_DELAYS_S`] when that keeps them farther
/// apart still (or as far, sooner).
fn schedule(
    samples: &[[Vec<Point>; 2]],
    plans: &[Plan],
    shared: &[bool],
    sep: f64,
    dt: f64,
) -> Schedule {
    let n = samples.len();
    type Score = (f64, f64, f64);
    let evaluate = |rev: &[bool], order: &[usize], extra: &[usize]| -> (Score, Schedule) {
        // Launches: a vehicle sharing a dock waits until the one launched before it
        // from that dock is `sep` away from it.
        let mut launch = vec![0usize; n];
        let mut launched = vec![false; n];
        for &k in order {
            let dock = plans[k].start;
            let prev = (0..n)
                .filter(|&j| launched[j] && plans[j].start == dock)
                .max_by_key(|&j| launch[j]);
            if shared[k]
                && let Some(j) = prev
            {
                let s = &samples[j][usize::from(rev[j])];
                let away = s
                    .iter()
                    .position(|p| (p.x - dock[0]).hypot(p.y - dock[1]) >= sep)
                    .unwrap_or(s.len());
                launch[k] = launch[j] + away;
            }
            launch[k] += extra[k];
            launched[k] = true;
        }
        let mut closest: Option<Approach> = None;
        for a in 0..n {
            for b in a + 1..n {
                let (d, t) = closest_pair(
                    &samples[a][usize::from(rev[a])],
                    launch[a],
                    &samples[b][usize::from(rev[b])],
                    launch[b],
                );
                if closest.is_none_or(|c| d < c.distance_m) {
                    closest = Some(Approach {
                        distance_m: d,
                        t_s: t as f64 * dt,
                        vehicles: [a, b],
                    });
                }
            }
        }
        let makespan = (0..n)
            .map(|k| (launch[k] + samples[k][0].len()) as f64 * dt)
            .fold(0.0, f64::max);
        let c = closest.map_or(f64::INFINITY, |c| c.distance_m);
        (
            (c.min(sep), -makespan, c),
            Schedule {
                launch_s: launch.iter().map(|&l| l as f64 * dt).collect(),
                reversed: rev.to_vec(),
                closest,
            },
        )
    };
    let better = |x: &Score, y: &Score| {
        x.0 > y.0 + 1e-9
            || ((x.0 - y.0).abs() <= 1e-9
                && (x.1 > y.1 + 1e-9 || ((x.1 - y.1).abs() <= 1e-9 && x.2 > y.2 + 1e-9)))
    };
    let ids: Vec<usize> = (0..n).collect();
    let mut orders: Vec<Vec<usize>> = Vec::new();
    if shared.iter().any(|&s| s) && n <= 5 {
        let mut p = ids.clone();
        permutations(&mut p, 0, &mut |q| orders.push(q.to_vec()));
    } else {
        orders.push(ids.clone());
    }
    let combos = if n <= 5 { 1usize << n } else { 1 };
    let none = vec![0usize; n];
    let mut ranked: Vec<(Score, Vec<bool>, Vec<usize>, Schedule)> = Vec::new();
    for mask in 0..combos {
        let rev: Vec<bool> = (0..n).map(|k| mask & (1 << k) != 0).collect();
        for order in &orders {
            let (score, sch) = evaluate(&rev, order, &none);
            ranked.push((score, rev.clone(), order.clone(), sch));
        }
    }
    ranked.sort_by(|x, y| {
        if better(&x.0, &y.0) {
            std::cmp::Ordering::Less
        } else if better(&y.0, &x.0) {
            std::cmp::Ordering::Greater
        } else {
            std::cmp::Ordering::Equal
        }
    });
    let Some(first) = ranked.first() else {
        return Schedule {
            launch_s: vec![0.0; n],
            reversed: vec![false; n],
            closest: None,
        };
    };
    if first.0.0 >= sep {
        return ranked.swap_remove(0).3;
    }
    // Extra delays for the most promising orientations and orders: each vehicle's alone,
    // then each pair's together.
    let steps: Vec<usize> = EXTRA_DELAYS_S
        .iter()
        .map(|d| (d / dt).round() as usize)
        .collect();
    let mut best: Option<(Score, Schedule)> = None;
    for (score0, rev, order, sch0) in ranked.into_iter().take(DELAY_CANDIDATES) {
        let (mut score, mut sch, mut extra) = (score0, sch0, none.clone());
        for k in 0..n {
            for &d in &steps {
                let mut e = extra.clone();
                e[k] = d;
                let (s2, sch2) = evaluate(&rev, &order, &e);
                if better(&s2, &score) {
                    (score, sch, extra) = (s2, sch2, e);
                }
            }
        }
        if score.0 < sep {
            for a in 0..n {
                for b in a + 1..n {
                    for &da in &steps {
                        for &db in &steps {
                            let mut e = extra.clone();
                            (e[a], e[b]) = (da, db);
                            let (s2, sch2) = evaluate(&rev, &order, &e);
                            if better(&s2, &score) {
                                (score, sch) = (s2, sch2);
                            }
                        }
                    }
                }
            }
        }
        if best.as_ref().is_none_or(|b| better(&score, &b.0)) {
            best = Some((score, sch));
        }
    }
    best.map(|b| b.1).expect("at least one candidate")
}

/// How many of the best orientation and order choices get the delay search.
const DELAY_CANDIDATES: usize = 6;

/// True when every leg of the plan that is a sweep lies in `region` (for tests).
#[cfg(test)]
fn sweeps_in(p: &Plan, region: &Polygon<f64>, clearance_m: f64) -> bool {
    use crate::types::LegKind;
    let fs = FreeSpace::with_clearance(region, clearance_m);
    p.legs.iter().filter(|l| l.kind == LegKind::Sweep).all(|l| {
        let seg: Vec<Point> = p.path[l.start..=l.end].iter().map(|&q| pt(q)).collect();
        fs.contains_path(&seg)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::workspace::{LoadOptions, load};

    fn seed(name: &str) -> Workspace {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../params/workspaces")
            .join(format!("{name}.toml"));
        load(&path, &LoadOptions::default()).unwrap().workspace
    }

    /// Two vehicles crossing head-on between samples: at the samples they are 2 m and
    /// 2 m apart, at the midpoint 0 m; the closest approach sees the midpoint, and a launch
    /// offset lines the samples up.
    #[test]
    fn closest_approach_is_taken_between_samples() {
        let p = |x: f64, y: f64| Point { x, y };
        let a = [p(-1.0, 0.0), p(1.0, 0.0)];
        let b = [p(1.0, 0.0), p(-1.0, 0.0)];
        let (d, t) = closest_pair(&a, 0, &b, 0);
        assert!(d < 1e-12, "{d}");
        assert_eq!(t, 0);
        // Parallel, 3 m apart, b launched one sample later: only the overlap counts.
        let a = [p(0.0, 0.0), p(0.0, 1.0), p(0.0, 2.0)];
        let b = [p(3.0, 5.0), p(3.0, 5.0)];
        let (d, t) = closest_pair(&a, 0, &b, 1);
        assert!((d - (9.0f64 + 9.0).sqrt()).abs() < 1e-12, "{d}");
        assert_eq!(t, 2);
    }

    /// Regions partition the water: no overlap, nothing left out, each one polygon.
    fn check_partition(water: &Polygon<f64>, regs: &[Polygon<f64>]) {
        let total: f64 = regs.iter().map(|r| r.unsigned_area()).sum();
        let a = water.unsigned_area();
        assert!((total - a).abs() < 1e-6 * a.max(1.0), "{total} vs {a}");
        for (i, r) in regs.iter().enumerate() {
            for s in &regs[i + 1..] {
                let o = r.intersection(s).unsigned_area();
                assert!(o < 1e-6 * a, "regions overlap by {o} m²");
            }
            let outside = MultiPolygon(vec![r.clone()])
                .difference(water)
                .unsigned_area();
            assert!(
                outside < 1e-6 * a,
                "region outside the water by {outside} m²"
            );
        }
    }

    #[test]
    fn bands_partition_the_water_into_connected_regions() {
        for name in ["fig5", "bay", "fig8-right"] {
            let ws = seed(name);
            let water = FreeSpace::new(&ws).water;
            for theta_deg in [0.0f64, 30.0, 90.0, 135.0] {
                let fr = Across::new(theta_deg.to_radians());
                for n in 2..=4 {
                    let cuts = cuts_for(&water, fr, &vec![1.0 / n as f64; n]);
                    assert_eq!(cuts.len(), n - 1);
                    assert!(cuts.windows(2).all(|w| w[0] <= w[1]), "{cuts:?}");
                    let regs = regions(&water, fr, &cuts);
                    check_partition(&water, &regs);
                    // Each region is one polygon (connected) by construction; its area
                    // is near its share unless a stray piece joined it.
                    assert!(
                        regs.len() <= n && !regs.is_empty(),
                        "{name} θ {theta_deg} n {n}: {} regions {:?}",
                        regs.len(),
                        regs.iter().map(|r| r.unsigned_area()).collect::<Vec<_>>()
                    );
                }
            }
        }
    }

    #[test]
    fn fig5_with_three_vehicles_covers_stays_in_regions_and_is_faster() {
        let ws = seed("fig5");
        let opts = PlanOptions {
            vehicles: 3,
            start: Some([0.5, 40.0]),
            ..PlanOptions::default()
        };
        let f = plan_fleet(&ws, &opts).unwrap();
        assert_eq!(f.vehicles.len(), 3);
        let water = FreeSpace::new(&ws).water;
        let regs: Vec<Polygon<f64>> = f
            .vehicles
            .iter()
            .map(|v| {
                Polygon::new(
                    polygon_serde::vec_to_ring(&v.region.boundary),
                    v.region
                        .obstacles
                        .iter()
                        .map(|o| polygon_serde::vec_to_ring(o))
                        .collect(),
                )
            })
            .collect();
        check_partition(&water, &regs);
        for (v, r) in f.vehicles.iter().zip(&regs) {
            // Sweeps in the region's free water; the path starts and ends at the dock.
            assert!(
                sweeps_in(&v.plan, r, ws.footprint_m / 2.0),
                "vehicle {}",
                v.id
            );
            assert_eq!(v.plan.path[0], v.plan.start);
            assert_eq!(*v.plan.path.last().unwrap(), v.plan.start);
        }
        assert!(f.coverage >= 0.98, "union coverage {}", f.coverage);
        assert!(
            f.makespan_s < f.single_vehicle_time_s,
            "{} vs {}",
            f.makespan_s,
            f.single_vehicle_time_s
        );
        assert!(
            f.makespan_s <= f.makespan_goal_s,
            "makespan {} > goal {}",
            f.makespan_s,
            f.makespan_goal_s
        );
        assert!(
            f.separation_held,
            "closest approach {} m",
            f.closest_approach_m
        );
        let ids: Vec<usize> = f.vehicles.iter().map(|v| v.id).collect();
        assert_eq!(ids, vec![1, 2, 3]);
    }
}
