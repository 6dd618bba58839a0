//! Sorties: a coverage tour longer than one battery, cut into trips that each leave the
//! dock and come back to it within the vehicle's endurance (issue 19, item 1).
//!
//! # Method
//! The planned tour visits the sweeps in a fixed order `s_0 … s_{m−1}`. A cut after
//! `s_j` sends the vehicle home from the exit of `s_j` and out again to the entry of
//! `s_{j+1}` instead of flying the transition between them. A sortie flying `s_i … s_j`
//! takes, in the [`TimeModel`],
//!
//! ```text
//! T(i, j) = in(i) + Σ legs from s_i to s_j (sweeps and the transitions between) + out(j)
//! ```
//!
//! with `in(i)` the dock → entry of `s_i` transition and `out(j)` the exit of `s_j` →
//! dock one, both routed through free water by the plan's transition strategy. The cut
//! points minimising Σ T over sorties, subject to every `T(i, j) ≤ endurance · (1 −
//! reserve)`, come from an exact dynamic programme over the cut points,
//!
//! ```text
//! f(0) = 0,   f(j + 1) = min over i ≤ j with T(i, j) ≤ budget of f(i) + T(i, j)
//! ```
//!
//! `O(m · w)` for sorties of at most `w` sweeps ([`cut_points`], checked against brute
//! force over all cut sets in the tests). The transit to and from the dock is part of
//! the cost, so the programme prefers cuts where the tour passes near the dock, not where
//! the battery happens to run low (a greedy cut).
//!
//! # Re-ordering inside a sortie
//! The tour's order was optimised for one closed trip. With `reorder`, each sortie's
//! sweeps are re-solved as their own GTSP from the dock and back (the same solver and
//! transition costs); the new order is kept when it is faster and still fits. On the bay
//! with an hour of endurance sorties hold two or three sweeps and re-ordering picks which
//! end to enter by; see README for the measured gain.
//!
//! # Lower bound
//! Every sweep must be flown (`Σ sweep times`), and every sortie must reach its sweeps
//! from the dock and come back. A sortie of load `w_σ ≤ budget` whose farthest sweep lies
//! `R_σ` from the dock travels at least `2 R_σ ≥ Σ_{s∈σ} 2 d_s w_s / budget` (`d_s` the
//! straight distance from the dock to the nearer end of `s`, `w_s` its time), so all
//! sorties travel at least `Σ_s 2 d_s w_s / budget` (the radial bound of vehicle routing),
//! at the cruise speed. They are also at least `⌈Σ w_s / (budget − r)⌉` sorties of a
//! round trip of at least `r` each (`r` the round trip to the nearest sweep end). The
//! bound is `Σ w_s` plus the larger of the two transits: valid for any order and any cut,
//! so the gap to it is an honest measure of what the dock transits cost.

use crate::coverage::cumulative_coverage;
use crate::gtsp::{self, GtspInstance, SolveOptions, lazy::BoundArcs};
use crate::timing::TimeModel;
use crate::transition::{ArcCost, Transition, TransitionTable};
use crate::types::{Leg, LegKind, Point, Sweep, SweepDir};
use geo::Polygon;
use rayon::prelude::*;

/// What the sortie split needs to know (from `[planner]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SortieOptions {
    /// Time the vehicle can stay out, seconds.
    pub endurance_s: f64,
    /// Share of the endurance kept in reserve, in [0, 1).
    pub reserve: f64,
    pub time: TimeModel,
    /// Re-solve each sortie's order from the dock and back.
    pub reorder: bool,
    /// GTSP seed of the re-ordering.
    pub seed: u64,
}

impl SortieOptions {
    /// The time a sortie may take: `endurance · (1 − reserve)`.
    pub fn budget_s(&self) -> f64 {
        self.endurance_s * (1.0 - self.reserve)
    }
}

// The sortie types are plain data of plan.json (`crate::types`).
pub use crate::types::{DockLeg, Sortie, SortiePlan};

/// Why no sorties could be planned.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SortieError {
    #[error(
        "sweep {sweep} (tour position {position}) cannot be flown within one sortie: dock → \
         sweep → dock takes {time_s:.0} s (out {to_sweep_s:.0} s, sweep {sweep_s:.0} s, back {back_s:.0} s) \
         but a sortie may take {budget_s:.0} s (endurance · (1 − reserve)); raise endurance_s, \
         lower reserve, or move the dock"
    )]
    SweepTooLong {
        sweep: usize,
        position: usize,
        time_s: f64,
        to_sweep_s: f64,
        sweep_s: f64,
        back_s: f64,
        budget_s: f64,
    },
    #[error(
        "sweep {sweep} (tour position {position}) has no path in free water from or to the dock"
    )]
    Unreachable { sweep: usize, position: usize },
    #[error("{0}")]
    Options(String),
}

/// The tour a sortie split works on.
pub struct Tour<'a> {
    /// Workspace name, for the GTSP's logs.
    pub name: &'a str,
    /// The plan's path and legs (transition, sweep, …, transition; closed at the dock).
    pub path: &'a [Point],
    pub legs: &'a [Leg],
    /// All sweeps of the plan (its `sweeps`).
    pub sweeps: &'a [Sweep],
    /// The transition table over the plan's GTSP nodes: node 0 the dock, sweep k's
    /// directions `1 + 2k` (a → b) and `2 + 2k` (b → a).
    pub table: &'a dyn TransitionTable,
    /// Free water (for the coverage shares) and the footprint, metres.
    pub water: &'a Polygon<f64>,
    pub footprint_m: f64,
}

/// The GTSP node of sweep `k` flown in `dir`.
fn node(k: usize, dir: SweepDir) -> usize {
    match dir {
        SweepDir::Forward => 1 + 2 * k,
        SweepDir::Reverse => 2 + 2 * k,
    }
}

fn sweep_of(u: usize) -> (usize, SweepDir) {
    let k = (u - 1) / 2;
    (
        k,
        if (u - 1).is_multiple_of(2) {
            SweepDir::Forward
        } else {
            SweepDir::Reverse
        },
    )
}

fn pts(v: &[Point]) -> Vec<[f64; 2]> {
    v.iter().map(|p| [p.x, p.y]).collect()
}

/// Minimum-total-time cut of a fixed sequence into sorties: `sweep_s[p]` the time of the
/// sweep at position p, `hop_s[p]` of the transition from p to p + 1, `in_s[p]` / `out_s[p]`
/// of the dock legs to and from p (infinite where there is none). Returns the sorties as
/// inclusive position ranges, or the first position that fits in no sortie at all.
pub fn cut_points(
    sweep_s: &[f64],
    hop_s: &[f64],
    in_s: &[f64],
    out_s: &[f64],
    budget_s: f64,
) -> Result<Vec<(usize, usize)>, usize> {
    let m = sweep_s.len();
    assert!(hop_s.len() + 1 == m.max(1) && in_s.len() == m && out_s.len() == m);
    // Prefix sums of the legs between: work(i, j) = P[j] − P[i] + sweep_s[j]... kept as
    // W[p] = Σ_{q<p} (sweep_s[q] + hop_s[q]).
    let mut w = vec![0.0; m + 1];
    for p in 0..m {
        w[p + 1] = w[p] + sweep_s[p] + if p + 1 < m { hop_s[p] } else { 0.0 };
    }
    let work = |i: usize, j: usize| w[j] - w[i] + sweep_s[j];
    let mut f = vec![f64::INFINITY; m + 1];
    let mut from = vec![usize::MAX; m + 1];
    let mut count = vec![usize::MAX; m + 1];
    f[0] = 0.0;
    count[0] = 0;
    for j in 0..m {
        for i in (0..=j).rev() {
            let inner = work(i, j);
            if inner > budget_s {
                break;
            }
            let t = in_s[i] + inner + out_s[j];
            if t > budget_s || !f[i].is_finite() {
                continue;
            }
            let c = f[i] + t;
            // Ties: fewer sorties.
            if c < f[j + 1] - 1e-9 || ((c - f[j + 1]).abs() <= 1e-9 && count[i] + 1 < count[j + 1])
            {
                f[j + 1] = c;
                from[j + 1] = i;
                count[j + 1] = count[i] + 1;
            }
        }
    }
    if !f[m].is_finite() {
        // Every sweep alone is a partition; without one, some sweep fits in no sortie.
        let bad = (0..m)
            .find(|&p| in_s[p] + sweep_s[p] + out_s[p] > budget_s)
            .unwrap_or(m - 1);
        return Err(bad);
    }
    let mut out = Vec::new();
    let mut j = m;
    while j > 0 {
        let i = from[j];
        out.push((i, j - 1));
        j = i;
    }
    out.reverse();
    Ok(out)
}

/// Cuts `tour` into sorties (module doc).
pub fn plan_sorties(tour: &Tour, opts: &SortieOptions) -> Result<SortiePlan, SortieError> {
    opts.time.validate().map_err(SortieError::Options)?;
    if !(opts.endurance_s.is_finite() && opts.endurance_s > 0.0) {
        return Err(SortieError::Options(format!(
            "endurance_s must be a positive number of seconds, got {}",
            opts.endurance_s
        )));
    }
    if !(0.0..1.0).contains(&opts.reserve) {
        return Err(SortieError::Options(format!(
            "reserve must lie in [0, 1), got {}",
            opts.reserve
        )));
    }
    let tm = &opts.time;
    let budget = opts.budget_s();
    let leg_path = |l: &Leg| &tour.path[l.start..=l.end];
    let leg_time = |l: &Leg| tm.path_s(leg_path(l));
    let sweep_legs: Vec<usize> = (0..tour.legs.len())
        .filter(|&i| tour.legs[i].kind == LegKind::Sweep)
        .collect();
    let m = sweep_legs.len();
    let nodes: Vec<usize> = sweep_legs
        .iter()
        .map(|&i| {
            let l = &tour.legs[i];
            node(l.sweep.expect("sweep leg"), l.dir.expect("sweep leg"))
        })
        .collect();
    let sweep_s: Vec<f64> = sweep_legs
        .iter()
        .map(|&i| leg_time(&tour.legs[i]))
        .collect();
    let hop_s: Vec<f64> = sweep_legs
        .windows(2)
        .map(|w| leg_time(&tour.legs[w[0] + 1]))
        .collect();
    // Every dock leg a cut may need, routed (in parallel).
    let route = |dep: usize, arr: usize| tour.table.route(dep, arr);
    let dock_routes: Vec<(Option<Transition>, Option<Transition>)> = nodes
        .par_iter()
        .map(|&u| (route(0, u), route(u, 0)))
        .collect();
    let t_of = |r: &Option<Transition>| r.as_ref().map_or(f64::INFINITY, |t| tm.path_s(&t.path));
    let in_s: Vec<f64> = dock_routes.iter().map(|r| t_of(&r.0)).collect();
    let out_s: Vec<f64> = dock_routes.iter().map(|r| t_of(&r.1)).collect();
    let cuts = cut_points(&sweep_s, &hop_s, &in_s, &out_s, budget).map_err(|p| {
        let sweep = tour.legs[sweep_legs[p]].sweep.unwrap_or(0);
        if !(in_s[p].is_finite() && out_s[p].is_finite()) {
            return SortieError::Unreachable { sweep, position: p };
        }
        SortieError::SweepTooLong {
            sweep,
            position: p,
            time_s: in_s[p] + sweep_s[p] + out_s[p],
            to_sweep_s: in_s[p],
            sweep_s: sweep_s[p],
            back_s: out_s[p],
            budget_s: budget,
        }
    })?;

    // Each sortie's own path: dock leg, the tour's legs, dock leg.
    let mut sorties: Vec<Sortie> = cuts
        .iter()
        .enumerate()
        .map(|(index, &(i, j))| {
            let inward = dock_routes[i].0.clone().expect("finite time");
            let outward = dock_routes[j].1.clone().expect("finite time");
            let mut path: Vec<Point> = inward.path.clone();
            let mut legs = vec![Leg {
                kind: LegKind::Transition,
                start: 0,
                end: path.len() - 1,
                sweep: None,
                dir: None,
                length_m: inward.length_m,
            }];
            for l in &tour.legs[sweep_legs[i]..=sweep_legs[j]] {
                let s = path.len() - 1;
                path.extend_from_slice(&tour.path[l.start + 1..=l.end]);
                legs.push(Leg {
                    start: s,
                    end: path.len() - 1,
                    ..*l
                });
            }
            let s = path.len() - 1;
            path.extend(outward.path.iter().skip(1).copied());
            if path.len() - 1 == s {
                path.push(outward.path[0]);
            }
            legs.push(Leg {
                kind: LegKind::Transition,
                start: s,
                end: path.len() - 1,
                sweep: None,
                dir: None,
                length_m: outward.length_m,
            });
            finish(
                index + 1,
                [sweep_legs[i], sweep_legs[j]],
                path,
                legs,
                in_s[i],
                out_s[j],
                tm,
            )
        })
        .collect();
    let cut_total: f64 = sorties.iter().map(|s| s.time_s).sum();

    // Re-ordering each sortie from the dock and back.
    if opts.reorder {
        let better: Vec<Option<Sortie>> = sorties
            .par_iter()
            .map(|s| reorder(tour, s, opts, budget))
            .collect();
        for (s, b) in sorties.iter_mut().zip(better) {
            if let Some(b) = b {
                *s = b;
            }
        }
    }

    // Coverage shares, sortie by sortie on one raster.
    let paths: Vec<Vec<Point>> = sorties
        .iter()
        .map(|s| s.path.iter().map(|p| Point { x: p[0], y: p[1] }).collect())
        .collect();
    let refs: Vec<&[Point]> = paths.iter().map(|p| p.as_slice()).collect();
    let cum = cumulative_coverage(tour.water, &refs, tour.footprint_m / 2.0);
    let mut before = 0.0;
    for (s, c) in sorties.iter_mut().zip(&cum) {
        s.cumulative_coverage = *c;
        s.covered_share = c - before;
        before = *c;
    }

    // The lower bound (module doc).
    let sweep_time: f64 = sweep_s.iter().sum();
    let dock = tour.path[0];
    let near_end = |k: usize| {
        let s = &tour.sweeps[k];
        (s.a.x - dock.x)
            .hypot(s.a.y - dock.y)
            .min((s.b.x - dock.x).hypot(s.b.y - dock.y))
    };
    let mut radial = 0.0;
    let mut d_min = f64::INFINITY;
    for (p, &li) in sweep_legs.iter().enumerate() {
        let d = near_end(tour.legs[li].sweep.unwrap_or(0));
        d_min = d_min.min(d);
        radial += 2.0 * d / tm.speed_mps * sweep_s[p] / budget;
    }
    let round_trip = 2.0 * tm.stretch_s(d_min);
    let min_sorties = if budget > round_trip {
        (sweep_time / (budget - round_trip)).ceil().max(1.0) as usize
    } else {
        m
    };
    let lower_bound_s = sweep_time + radial.max(min_sorties as f64 * round_trip);
    let total: f64 = sorties.iter().map(|s| s.time_s).sum();
    Ok(SortiePlan {
        endurance_s: opts.endurance_s,
        reserve: opts.reserve,
        budget_s: budget,
        time_model: *tm,
        num_sorties: sorties.len(),
        total_time_s: total,
        lower_bound_s,
        sweep_time_s: sweep_time,
        min_sorties,
        single_tour_time_s: tour.legs.iter().map(leg_time).sum(),
        reorder_saving_s: cut_total - total,
        sorties,
    })
}

/// A sortie from its path and legs, with lengths and times.
fn finish(
    index: usize,
    tour_legs: [usize; 2],
    path: Vec<Point>,
    legs: Vec<Leg>,
    dock_out_s: f64,
    dock_in_s: f64,
    tm: &TimeModel,
) -> Sortie {
    let time_s: f64 = legs.iter().map(|l| tm.path_s(&path[l.start..=l.end])).sum();
    let first = legs.first().expect("a dock leg");
    let last = legs.last().expect("a dock leg");
    Sortie {
        index,
        tour_legs,
        sweeps: legs.iter().filter_map(|l| l.sweep).collect(),
        length_m: legs.iter().map(|l| l.length_m).sum(),
        time_s,
        dock_out: DockLeg {
            length_m: first.length_m,
            time_s: dock_out_s,
        },
        dock_in: DockLeg {
            length_m: last.length_m,
            time_s: dock_in_s,
        },
        sweep_length_m: legs
            .iter()
            .filter(|l| l.kind == LegKind::Sweep)
            .map(|l| l.length_m)
            .sum(),
        path: pts(&path),
        legs,
        covered_share: 0.0,
        cumulative_coverage: 0.0,
        reordered: false,
    }
}

/// The sortie's sweeps re-solved as a GTSP from the dock and back; `Some` when that is
/// faster and still within the budget.
fn reorder(tour: &Tour, s: &Sortie, opts: &SortieOptions, budget: f64) -> Option<Sortie> {
    let ks = &s.sweeps;
    if ks.len() < 2 {
        return None;
    }
    // Sub-instance: 0 the dock, 1 + 2i / 2 + 2i sweep ks[i] forward / reverse.
    let n = 1 + 2 * ks.len();
    let full = |u: usize| {
        if u == 0 {
            0
        } else {
            let (i, d) = ((u - 1) / 2, (u - 1) % 2);
            1 + 2 * ks[i] + d
        }
    };
    let cluster = |u: usize| if u == 0 { 0 } else { 1 + (u - 1) / 2 };
    let mut dist = vec![gtsp::FORBIDDEN; n * n];
    let mut bounds = BoundArcs::new(n);
    for u in 0..n {
        for v in 0..n {
            if cluster(u) == cluster(v) {
                continue;
            }
            dist[u * n + v] = match tour.table.known_cost_m(full(u), full(v)) {
                ArcCost::Exact(c) => c.unwrap_or(crate::transition::UNREACHABLE_M),
                ArcCost::LowerBound(b) => {
                    bounds.set(u, v, true);
                    b
                }
            };
        }
    }
    let mut clusters = vec![vec![0]];
    clusters.extend((0..ks.len()).map(|i| vec![1 + 2 * i, 2 + 2 * i]));
    let mut inst = GtspInstance::new("sortie", n, clusters, dist).ok()?;
    let solve = SolveOptions {
        seed: opts.seed,
        iterations: gtsp::default_gtsp_iterations(ks.len()),
        ..SolveOptions::default()
    };
    let mut exact = |arcs: &[(usize, usize)]| -> Vec<f64> {
        let mapped: Vec<(usize, usize)> = arcs.iter().map(|&(u, v)| (full(u), full(v))).collect();
        tour.table
            .exact_costs_m(&mapped)
            .into_iter()
            .map(|c| c.unwrap_or(crate::transition::UNREACHABLE_M))
            .collect()
    };
    let (t, _) = gtsp::lazy::solve_lazy(
        &gtsp::AlnsSolver::default(),
        &mut inst,
        &mut bounds,
        &mut exact,
        &solve,
    );
    let k = t.nodes.iter().position(|&u| u == 0)?;
    let mut order: Vec<usize> = t.nodes[k..]
        .iter()
        .chain(&t.nodes[..k])
        .map(|&u| full(u))
        .collect();
    order.push(0);
    // The path: transitions routed, sweeps whole.
    let mut path: Vec<Point> = vec![tour.path[0]];
    let mut legs = Vec::new();
    let (mut first_s, mut last_s) = (0.0, 0.0);
    for (w, pair) in order.windows(2).enumerate() {
        let (u, v) = (pair[0], pair[1]);
        let r = tour.table.route(u, v)?;
        let st = path.len() - 1;
        path.extend(r.path.iter().skip(1).copied());
        if path.len() - 1 == st {
            path.push(r.path[0]);
        }
        legs.push(Leg {
            kind: LegKind::Transition,
            start: st,
            end: path.len() - 1,
            sweep: None,
            dir: None,
            length_m: r.length_m,
        });
        let t_leg = opts.time.path_s(&path[st..]);
        if w == 0 {
            first_s = t_leg;
        }
        if v == 0 {
            last_s = t_leg;
            break;
        }
        let (sk, dir) = sweep_of(v);
        let (a, b) = tour.sweeps[sk].endpoints(dir);
        let st = path.len() - 1;
        if path[st] != a {
            path.push(a);
        }
        path.push(b);
        legs.push(Leg {
            kind: LegKind::Sweep,
            start: path.len() - 2,
            end: path.len() - 1,
            sweep: Some(sk),
            dir: Some(dir),
            length_m: tour.sweeps[sk].length_m(),
        });
    }
    let mut out = finish(
        s.index,
        s.tour_legs,
        path,
        legs,
        first_s,
        last_s,
        &opts.time,
    );
    if out.sweeps == s.sweeps && out.legs.len() == s.legs.len() {
        let same_dirs = out.legs.iter().zip(&s.legs).all(|(a, b)| a.dir == b.dir);
        if same_dirs {
            return None;
        }
    }
    if out.time_s < s.time_s - 1e-6 && out.time_s <= budget {
        out.reordered = true;
        Some(out)
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// Every cut set of a small sequence, by brute force: the least total time.
    #[allow(clippy::needless_range_loop)] // positions index four arrays at once
    fn brute(sweep: &[f64], hop: &[f64], tin: &[f64], tout: &[f64], budget: f64) -> Option<f64> {
        let m = sweep.len();
        let mut best: Option<f64> = None;
        for mask in 0u32..(1 << (m - 1)) {
            let mut total = 0.0;
            let mut start = 0;
            let mut ok = true;
            for p in 0..m {
                let cut_here = p + 1 == m || mask & (1 << p) != 0;
                if cut_here {
                    let inner: f64 = (start..=p).map(|q| sweep[q]).sum::<f64>()
                        + (start..p).map(|q| hop[q]).sum::<f64>();
                    let t = tin[start] + inner + tout[p];
                    if t > budget {
                        ok = false;
                        break;
                    }
                    total += t;
                    start = p + 1;
                }
            }
            if ok && best.is_none_or(|b| total < b) {
                best = Some(total);
            }
        }
        best
    }

    #[test]
    fn the_cut_is_optimal_against_brute_force_and_every_sortie_fits() {
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        for case in 0..300 {
            let m: usize = rng.gen_range(1..=10);
            let sweep: Vec<f64> = (0..m).map(|_| rng.gen_range(10.0..100.0)).collect();
            let hop: Vec<f64> = (0..m.saturating_sub(1))
                .map(|_| rng.gen_range(1.0..30.0))
                .collect();
            let tin: Vec<f64> = (0..m).map(|_| rng.gen_range(5.0..80.0)).collect();
            let tout: Vec<f64> = (0..m).map(|_| rng.gen_range(5.0..80.0)).collect();
            let budget = rng.gen_range(120.0..400.0);
            let want = brute(&sweep, &hop, &tin, &tout, budget);
            match cut_points(&sweep, &hop, &tin, &tout, budget) {
                Ok(cuts) => {
                    // Contiguous, in order, covering every position once.
                    assert_eq!(cuts[0].0, 0);
                    assert_eq!(cuts.last().unwrap().1, m - 1);
                    for w in cuts.windows(2) {
                        assert_eq!(w[1].0, w[0].1 + 1);
                    }
                    let mut total = 0.0;
                    for &(i, j) in &cuts {
                        let t = tin[i]
                            + (i..=j).map(|q| sweep[q]).sum::<f64>()
                            + (i..j).map(|q| hop[q]).sum::<f64>()
                            + tout[j];
                        assert!(t <= budget + 1e-9, "case {case}: sortie {t} > {budget}");
                        total += t;
                    }
                    let want = want.expect("brute force finds a cut too");
                    assert!(
                        (total - want).abs() < 1e-6,
                        "case {case}: {total} vs optimum {want}"
                    );
                }
                Err(p) => {
                    assert!(
                        want.is_none(),
                        "case {case}: DP failed, brute force found {want:?}"
                    );
                    assert!(tin[p] + sweep[p] + tout[p] > budget);
                }
            }
        }
    }

    #[test]
    fn a_cut_near_the_dock_beats_a_greedy_one() {
        // Four sweeps; positions 1 and 3 end near the dock. Greedy packing (as many as fit)
        // would cut after position 2, far from the dock.
        let sweep = [50.0, 50.0, 50.0, 50.0];
        let hop = [5.0, 5.0, 5.0];
        let tin = [10.0, 60.0, 10.0, 60.0];
        let tout = [60.0, 10.0, 60.0, 10.0];
        let cuts = cut_points(&sweep, &hop, &tin, &tout, 200.0).unwrap();
        assert_eq!(cuts, vec![(0, 1), (2, 3)]);
    }
}
