//! Adaptive large-neighbourhood search for the GTSP (GLNS-style).
//!
//! Each iteration removes some clusters from the current tour (random, a segment, a set of
//! related clusters, or the costliest ones), re-inserts them (each at its best node and
//! position; random order, cheapest first, or farthest first), applies local search with
//! cluster optimisation, and accepts the result by simulated annealing. Heuristics are
//! chosen with adaptive weights; each annealing cycle starts again from the best tour of
//! the current run.
//!
//! The search spends its whole budget of iterations ([`SolveOptions::iterations`]): when a
//! run stalls (no better tour for `1000 + 20 m` iterations) it restarts, alternately from
//! a kicked copy of the best tour (a double bridge and a re-inserted segment, as GLKH's
//! kicks) and from a fresh random tour (GLNS's trials). All randomness comes from one
//! seeded ChaCha generator, and nothing reads the clock except the optional safety cap, so
//! a run is a function of the seed and the budget.

use super::cluster_opt::optimise_nodes;
use super::local::{Ctx, Scratch, local_search};
use super::tol;
use super::{GtspInstance, SolveOptions, Tour, TourSolver};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

/// The default GTSP solver.
#[derive(Debug, Clone, Default)]
pub struct AlnsSolver {
    /// Iterations without a better tour after which the search restarts (alternately from
    /// a kicked copy of the best tour and from a fresh random tour); `None` derives it from
    /// the number of clusters (`RESTART_BASE + RESTART_PER_CLUSTER · m`). The search never
    /// stops early on a stall: it spends its whole budget ([`SolveOptions::iterations`]).
    pub restart_after: Option<usize>,
}

const REMOVALS: usize = 5;
const INSERTIONS: usize = 3;
/// Restart rule: a restart after `RESTART_BASE + RESTART_PER_CLUSTER · m` iterations
/// without a better tour (GLNS restarts its trials after a similar stall).
const RESTART_BASE: usize = 1000;
const RESTART_PER_CLUSTER: usize = 20;

impl TourSolver for AlnsSolver {
    fn solve(&self, inst: &GtspInstance, opts: &SolveOptions) -> Tour {
        if let Err(e) = inst.validate() {
            panic!("AlnsSolver::solve: invalid instance {}: {e}", inst.name);
        }
        let start = Instant::now();
        let m = inst.clusters.len();
        let ctx = Ctx::new(inst);
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        if m <= 3 {
            return finish(&ctx, exhaustive(inst));
        }
        let restart_after = self
            .restart_after
            .unwrap_or(RESTART_BASE + RESTART_PER_CLUSTER * m)
            .max(1);
        let reached = |c: f64| opts.target_cost.is_some_and(|t| c <= t + tol(t));
        let out_of_time = || opts.time_limit.is_some_and(|l| start.elapsed() >= l);
        let pb = opts.progress.then(|| {
            let pb = indicatif::ProgressBar::new(opts.iterations as u64);
            pb.set_message(format!("GTSP {}", inst.name));
            pb
        });

        let mut scratch = Scratch::default();
        let mut cur = match &opts.warm_start {
            Some(t) if inst.check_tour(t).is_ok() => t.clone(),
            _ if ctx.large => construct_nearest(&ctx),
            _ => construct(&ctx, &mut rng),
        };
        let mut cur_cost = local_search(&ctx, &mut cur, &mut scratch, None, f64::INFINITY);
        let mut best = cur.clone();
        let mut best_cost = cur_cost;

        let mut w_rm = [1.0f64; REMOVALS];
        let mut w_ins = [1.0f64; INSERTIONS];
        let mut score_rm = [(0.0f64, 0u32); REMOVALS];
        let mut score_ins = [(0.0f64, 0u32); INSERTIONS];
        let cycle = 300 + 3 * m;
        let t0 = 0.05;
        // Iterations since the best tour of this restart improved, and the restarts made.
        let mut since_best = 0usize;
        let mut restarts = 0usize;
        let mut run_best = best_cost;
        let mut run_tour = best.clone();
        let mut it = 0usize;
        let mut last_draw = start;
        let mut cut_short = false;
        let mut best_at = 0usize;
        while it < opts.iterations && !reached(best_cost) {
            if out_of_time() {
                cut_short = true;
                break;
            }
            it += 1;
            let phase = (it % cycle) as f64 / cycle as f64;
            if since_best >= restart_after {
                // Stalled: restart, alternately from a kicked copy of the best tour (GLKH's
                // kicks) and from a fresh random tour (GLNS's trials); the best is kept.
                restarts += 1;
                if restarts.is_multiple_of(2) {
                    cur = construct(&ctx, &mut rng);
                } else {
                    cur.clone_from(&best);
                    kick(&ctx, &mut cur, &mut rng);
                }
                cur_cost = local_search(&ctx, &mut cur, &mut scratch, None, f64::INFINITY);
                run_best = cur_cost;
                run_tour.clone_from(&cur);
                since_best = 0;
            } else if it.is_multiple_of(cycle) {
                // End of an annealing cycle: back to this restart's best tour.
                cur.clone_from(&run_tour);
                cur_cost = run_best;
            }
            let rm = pick(&w_rm, &mut rng);
            let ins = pick(&w_ins, &mut rng);
            let mut cand = cur.clone();
            let kmax = (m / 4).clamp(3, 30).min(m - 2);
            let k = rng.gen_range(1..=kmax);
            if rm == 4 {
                double_bridge(&mut cand, &mut rng);
            } else {
                let removed = remove(&ctx, &mut cand, rm, k, &mut rng);
                insert(&ctx, &mut cand, removed, ins, &mut rng);
            }
            let active = changed_clusters(&ctx, &cur, &cand);
            let temp = t0 * (1.0 - phase) * best_cost / m as f64;
            // Cluster optimisation only for candidates that may be accepted.
            let promising = cur_cost + 5.0 * temp + 1e-3 * cur_cost.abs();
            let c = local_search(&ctx, &mut cand, &mut scratch, Some(&active), promising);
            let mut score = 0.0;
            if c < best_cost - tol(best_cost) {
                best.clone_from(&cand);
                best_cost = c;
                best_at = it;
                score = 3.0;
            }
            if c < run_best - tol(run_best) {
                run_best = c;
                run_tour.clone_from(&cand);
                since_best = 0;
            } else {
                since_best += 1;
            }
            if c < cur_cost - tol(cur_cost) {
                score = f64::max(score, 1.0);
                cur = cand;
                cur_cost = c;
            } else if temp > 0.0 && rng.r#gen::<f64>() < (-(c - cur_cost) / temp).exp() {
                score = f64::max(score, 0.3);
                cur = cand;
                cur_cost = c;
            }
            score_rm[rm].0 += score;
            score_rm[rm].1 += 1;
            score_ins[ins].0 += score;
            score_ins[ins].1 += 1;
            if it.is_multiple_of(100) {
                adapt(&mut w_rm, &mut score_rm);
                adapt(&mut w_ins, &mut score_ins);
            }
            if let Some(pb) = &pb
                && last_draw.elapsed().as_millis() > 100
            {
                last_draw = Instant::now();
                pb.set_position(it as u64);
                pb.set_message(format!("GTSP {}: best {best_cost}", inst.name));
            }
        }
        if let Some(pb) = pb {
            pb.finish_and_clear();
        }
        if cut_short {
            tracing::warn!(
                instance = inst.name,
                iterations = it,
                budget = opts.iterations,
                "GTSP search cut short by its wall-clock safety cap: the tour now depends on \
                 the machine's speed and load"
            );
        }
        tracing::debug!(
            instance = inst.name,
            iterations = it,
            restarts,
            best_at,
            cost = best_cost,
            secs = start.elapsed().as_secs_f64(),
            "GTSP search finished"
        );
        finish(&ctx, (best, best_cost))
    }
}

/// Clusters whose predecessor, successor or node differs between the two tours: where
/// local search must look after a perturbation.
fn changed_clusters(ctx: &Ctx, old: &[usize], new: &[usize]) -> Vec<usize> {
    let mc = ctx.inst.clusters.len();
    let cl = |v: usize| ctx.owner[v];
    let mut around = vec![(usize::MAX, usize::MAX, usize::MAX); mc];
    let ring = |t: &[usize], i: usize| {
        let m = t.len();
        (t[(i + m - 1) % m], t[i], t[(i + 1) % m])
    };
    for i in 0..old.len() {
        let (p, v, nx) = ring(old, i);
        around[cl(v)] = (p, v, nx);
    }
    (0..new.len())
        .filter_map(|i| {
            let (p, v, nx) = ring(new, i);
            (around[cl(v)] != (p, v, nx)).then_some(cl(v))
        })
        .collect()
}

/// Rotates the tour to start in cluster 0 and packs it.
fn finish(ctx: &Ctx, (mut nodes, _): (Vec<usize>, f64)) -> Tour {
    if let Some(i) = nodes.iter().position(|&v| ctx.owner[v] == 0) {
        nodes.rotate_left(i);
    }
    let cost = ctx.inst.tour_cost(&nodes);
    Tour { nodes, cost }
}

/// All cyclic orders of up to three clusters, each with its exact node choice.
fn exhaustive(inst: &GtspInstance) -> (Vec<usize>, f64) {
    let m = inst.clusters.len();
    let mut orders = vec![(0..m).collect::<Vec<_>>()];
    if m == 3 {
        orders.push(vec![0, 2, 1]);
    }
    orders
        .iter()
        .map(|o| optimise_nodes(inst, o))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("at least one order")
}

fn pick(w: &[f64], rng: &mut ChaCha8Rng) -> usize {
    let total: f64 = w.iter().sum();
    let mut r = rng.r#gen::<f64>() * total;
    for (i, &x) in w.iter().enumerate() {
        if r < x {
            return i;
        }
        r -= x;
    }
    w.len() - 1
}

fn adapt(w: &mut [f64], score: &mut [(f64, u32)]) {
    for (wi, s) in w.iter_mut().zip(score.iter_mut()) {
        if s.1 > 0 {
            *wi = (0.8 * *wi + 0.2 * (s.0 / s.1 as f64)).max(0.05);
        }
        *s = (0.0, 0);
    }
}

/// Random-order insertion of all clusters into an empty tour.
fn construct(ctx: &Ctx, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let m = ctx.inst.clusters.len();
    let mut order: Vec<usize> = (0..m).collect();
    order.shuffle(rng);
    let first = &ctx.inst.clusters[order[0]];
    let mut t = vec![first[rng.gen_range(0..first.len())]];
    let mut pos = Positions::of(ctx, &t);
    for &c in &order[1..] {
        let (_, at, x) = best_insertion(ctx, &t, &pos, c);
        t.insert(at + 1, x);
        pos.update(ctx, &t);
    }
    t
}

/// A large instance's first tour: from cluster 0, always on to the cheapest arc into an
/// unvisited cluster among the near ones (the whole rest only when all near ones are
/// visited). On a survey this follows the boustrophedon order sweep by sweep and jumps
/// only where a block of sweeps ends, so the search starts near a good tour instead of
/// spending thousands of iterations untangling a random one.
fn construct_nearest(ctx: &Ctx) -> Vec<usize> {
    let inst = ctx.inst;
    let m = inst.clusters.len();
    let mut visited = vec![false; m];
    let mut t = Vec::with_capacity(m);
    let mut cur = inst.clusters[0][0];
    visited[0] = true;
    t.push(cur);
    let mut unvisited: Vec<usize> = (1..m).collect();
    for _ in 1..m {
        let mut best: Option<(f64, usize)> = None;
        let consider = |c: usize, best: &mut Option<(f64, usize)>| {
            for &x in &inst.clusters[c] {
                let d = inst.d(cur, x);
                if best.is_none_or(|b| d < b.0) {
                    *best = Some((d, x));
                }
            }
        };
        for &nb in &ctx.neigh[ctx.owner[cur]] {
            if !visited[nb] {
                consider(nb, &mut best);
            }
        }
        if best.is_none() {
            unvisited.retain(|&c| !visited[c]);
            for &c in &unvisited {
                consider(c, &mut best);
            }
        }
        let (_, x) = best.expect("an unvisited cluster is left");
        visited[ctx.owner[x]] = true;
        t.push(x);
        cur = x;
    }
    t
}

/// Positions of the clusters in a partial tour (`usize::MAX` when absent).
struct Positions(Vec<usize>);

impl Positions {
    fn of(ctx: &Ctx, t: &[usize]) -> Self {
        let mut p = Positions(vec![usize::MAX; ctx.inst.clusters.len()]);
        p.update(ctx, t);
        p
    }

    fn update(&mut self, ctx: &Ctx, t: &[usize]) {
        self.0.fill(usize::MAX);
        for (i, &v) in t.iter().enumerate() {
            self.0[ctx.owner[v]] = i;
        }
    }
}

/// Cheapest way to insert cluster `c` into `t`: (cost increase, insert after index, node).
/// Looks at the arcs next to `c`'s near clusters that are in the tour, or at all arcs
/// when none is.
fn best_insertion(ctx: &Ctx, t: &[usize], pos: &Positions, c: usize) -> (f64, usize, usize) {
    let len = t.len();
    let nodes = &ctx.inst.clusters[c];
    let mut best = (f64::INFINITY, 0, nodes[0]);
    let eval = |k: usize, best: &mut (f64, usize, usize)| {
        let (u, w) = (t[k], t[(k + 1) % len]);
        let duw = ctx.inst.d(u, w);
        for &x in nodes {
            let cst = ctx.inst.d(u, x) + ctx.inst.d(x, w) - duw;
            if cst < best.0 {
                *best = (cst, k, x);
            }
        }
    };
    let mut any = false;
    for &nb in &ctx.neigh[c] {
        let j = pos.0[nb];
        if j != usize::MAX {
            any = true;
            eval((j + len - 1) % len, &mut best);
            eval(j, &mut best);
        }
    }
    if !any && ctx.large {
        // A large instance's removed segment often takes all near clusters with it: look
        // among the neighbours' neighbours (a few rings out) before scanning every arc.
        let mut ring: Vec<usize> = ctx.neigh[c].clone();
        let mut seen: Vec<usize> = ring.clone();
        seen.push(c);
        for _ in 0..NEAR_RINGS {
            let mut next = Vec::new();
            for &x in &ring {
                for &nb in &ctx.neigh[x] {
                    if seen.contains(&nb) {
                        continue;
                    }
                    seen.push(nb);
                    let j = pos.0[nb];
                    if j != usize::MAX {
                        any = true;
                        eval((j + len - 1) % len, &mut best);
                        eval(j, &mut best);
                    } else {
                        next.push(nb);
                    }
                }
            }
            if any || next.is_empty() {
                break;
            }
            ring = next;
        }
    }
    if !any {
        for k in 0..len {
            eval(k, &mut best);
        }
    }
    best
}

/// How many rings of neighbours a large instance's insertion looks through for a cluster
/// whose near clusters are all out of the tour.
const NEAR_RINGS: usize = 4;

/// Removes `k` clusters from `t` by heuristic `how`; returns their cluster ids.
fn remove(ctx: &Ctx, t: &mut Vec<usize>, how: usize, k: usize, rng: &mut ChaCha8Rng) -> Vec<usize> {
    let m = t.len();
    let k = k.min(m - 2);
    let mut out = vec![false; m];
    match how {
        // Random positions.
        0 => {
            for i in rand::seq::index::sample(rng, m, k) {
                out[i] = true;
            }
        }
        // A segment.
        1 => {
            let s = rng.gen_range(0..m);
            for q in 0..k {
                out[(s + q) % m] = true;
            }
        }
        // Related: the nodes closest to a random seed node (Shaw removal), biased pick.
        2 => {
            let s = t[rng.gen_range(0..m)];
            let related = |i: usize| {
                let v = t[i];
                (ctx.inst.d(s, v).min(ctx.inst.d(v, s)), i)
            };
            let mut by: Vec<(f64, usize)> = if ctx.large {
                // The seed's near clusters, rings out through the neighbour lists, instead
                // of a pass over the whole tour.
                near_positions(ctx, t, ctx.owner[s], (8 * k).max(64))
                    .into_iter()
                    .map(related)
                    .collect()
            } else {
                (0..m).map(related).collect()
            };
            biased_pick(&mut by, k, rng, &mut out);
        }
        // Worst: the largest savings from removal, biased pick (a large instance: within
        // a random stretch of the tour).
        _ => {
            let (from, count) = if ctx.large {
                (rng.gen_range(0..m), (16 * k).max(256).min(m))
            } else {
                (0, m)
            };
            let mut by: Vec<(f64, usize)> = (from..from + count)
                .map(|i| i % m)
                .map(|i| {
                    let (p, v, nx) = (t[(i + m - 1) % m], t[i], t[(i + 1) % m]);
                    let gain = ctx.inst.d(p, v) + ctx.inst.d(v, nx) - ctx.inst.d(p, nx);
                    (-gain, i)
                })
                .collect();
            biased_pick(&mut by, k, rng, &mut out);
        }
    }
    let mut removed = Vec::with_capacity(k);
    let mut kept = Vec::with_capacity(m);
    for (i, &v) in t.iter().enumerate() {
        if out[i] {
            removed.push(ctx.owner[v]);
        } else {
            kept.push(v);
        }
    }
    *t = kept;
    removed
}

/// Tour positions of up to `want` clusters near cluster `c` (itself first), breadth first
/// through the neighbour lists.
fn near_positions(ctx: &Ctx, t: &[usize], c: usize, want: usize) -> Vec<usize> {
    let mut seen = vec![c];
    let mut k = 0;
    while k < seen.len() && seen.len() < want {
        for &nb in &ctx.neigh[seen[k]] {
            if seen.len() >= want {
                break;
            }
            if !seen.contains(&nb) {
                seen.push(nb);
            }
        }
        k += 1;
    }
    // Positions by one pass of the tour (no cost lookups).
    let pos = Positions::of(ctx, t);
    seen.into_iter()
        .map(|x| pos.0[x])
        .filter(|&i| i != usize::MAX)
        .collect()
}

/// Marks `k` entries of `by` in order of their key, preferring the front (index
/// ⌊len · r³⌋ of the sorted list). Only the front `max(8k, 64)` entries are sorted: the
/// pick rarely goes deeper, and survey-scale tours have thousands of clusters.
fn biased_pick(by: &mut Vec<(f64, usize)>, k: usize, rng: &mut ChaCha8Rng, out: &mut [bool]) {
    let cmp = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
    let front = (8 * k).max(64);
    if by.len() > front {
        by.select_nth_unstable_by(front, cmp);
        by.truncate(front);
    }
    by.sort_by(cmp);
    let mut left: Vec<usize> = by.iter().map(|x| x.1).collect();
    for _ in 0..k {
        let r: f64 = rng.r#gen();
        let j = ((left.len() as f64) * r * r * r) as usize;
        out[left.remove(j.min(left.len() - 1))] = true;
    }
}

/// Re-inserts `removed` clusters by heuristic `how`.
fn insert(
    ctx: &Ctx,
    t: &mut Vec<usize>,
    mut removed: Vec<usize>,
    how: usize,
    rng: &mut ChaCha8Rng,
) {
    let mut pos = Positions::of(ctx, t);
    match how {
        0 => {
            removed.shuffle(rng);
            for c in removed {
                let (_, at, x) = best_insertion(ctx, t, &pos, c);
                t.insert(at + 1, x);
                pos.update(ctx, t);
            }
        }
        _ => {
            // Cheapest (1) or farthest (2) first, each at its best place. Each removed
            // cluster's best insertion is cached by arc (u, w) and updated after every
            // insertion: recomputed when its arc was split, else compared with the two
            // new arcs only.
            let mut cache: Vec<(f64, usize, usize, usize)> = removed
                .iter()
                .map(|&c| {
                    let (cst, at, x) = best_insertion(ctx, t, &pos, c);
                    (cst, t[at], t[(at + 1) % t.len()], x)
                })
                .collect();
            while !removed.is_empty() {
                let mut pickd = 0usize;
                let mut key = if how == 1 {
                    f64::INFINITY
                } else {
                    f64::NEG_INFINITY
                };
                for (ri, e) in cache.iter().enumerate() {
                    let noisy = e.0 * (1.0 + 0.1 * (rng.r#gen::<f64>() - 0.5));
                    if (how == 1 && noisy < key) || (how != 1 && noisy > key) {
                        key = noisy;
                        pickd = ri;
                    }
                }
                removed.swap_remove(pickd);
                let (_, u, w, x) = cache.swap_remove(pickd);
                let at = pos.0[ctx.owner[u]];
                t.insert(at + 1, x);
                pos.update(ctx, t);
                for (ri, &c) in removed.iter().enumerate() {
                    let e = &mut cache[ri];
                    if (e.1, e.2) == (u, w) {
                        let (cst, at, y) = best_insertion(ctx, t, &pos, c);
                        *e = (cst, t[at], t[(at + 1) % t.len()], y);
                        continue;
                    }
                    for (a, b) in [(u, x), (x, w)] {
                        let dab = ctx.inst.d(a, b);
                        for &y in &ctx.inst.clusters[c] {
                            let cst = ctx.inst.d(a, y) + ctx.inst.d(y, b) - dab;
                            if cst < e.0 {
                                *e = (cst, a, b, y);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The double-bridge kick of iterated Lin-Kernighan: cut into A B C D, join as A C B D.
fn double_bridge(t: &mut Vec<usize>, rng: &mut ChaCha8Rng) {
    let m = t.len();
    if m < 8 {
        return;
    }
    let mut cuts = rand::seq::index::sample(rng, m - 1, 3).into_vec();
    cuts.iter_mut().for_each(|c| *c += 1);
    cuts.sort_unstable();
    let (a, b, c) = (cuts[0], cuts[1], cuts[2]);
    let mut nt = Vec::with_capacity(m);
    nt.extend_from_slice(&t[..a]);
    nt.extend_from_slice(&t[b..c]);
    nt.extend_from_slice(&t[a..b]);
    nt.extend_from_slice(&t[c..]);
    *t = nt;
}

/// A restart's perturbation of the best tour: a double bridge, then a segment of about a
/// tenth of the clusters removed and re-inserted at random (bigger than any iteration's).
fn kick(ctx: &Ctx, t: &mut Vec<usize>, rng: &mut ChaCha8Rng) {
    double_bridge(t, rng);
    let m = t.len();
    let k = (m / 10).clamp(2, 60).min(m - 2);
    let removed = remove(ctx, t, 1, k, rng);
    insert(ctx, t, removed, 0, rng);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gtsp::test_support::{brute_force, random_instance};
    /// A budget of 600 iterations, restarts after 300 without improvement.
    fn opts(seed: u64) -> SolveOptions {
        SolveOptions {
            seed,
            iterations: 600,
            ..SolveOptions::default()
        }
    }

    fn quick() -> AlnsSolver {
        AlnsSolver {
            restart_after: Some(300),
        }
    }

    #[test]
    fn finds_the_brute_force_optimum_on_small_instances() {
        for seed in 0..24 {
            let m = 1 + seed as usize % 7;
            let inst = random_instance(seed, m, 3, seed % 3 == 0);
            let tour = quick().solve(&inst, &opts(seed));
            inst.check_tour(&tour.nodes).unwrap();
            assert_eq!(inst.cluster_of()[tour.nodes[0]], 0);
            assert!((tour.cost - inst.tour_cost(&tour.nodes)).abs() < 1e-6);
            let want = brute_force(&inst);
            assert!(
                (tour.cost - want).abs() < 1e-6,
                "seed {seed} m {m}: {} vs optimum {want}",
                tour.cost
            );
        }
    }

    #[test]
    fn same_seed_same_tour_and_every_cluster_once() {
        for asym in [false, true] {
            let inst = random_instance(7, 40, 4, asym);
            let a = quick().solve(&inst, &opts(3));
            let b = quick().solve(&inst, &opts(3));
            assert_eq!(a, b);
            inst.check_tour(&a.nodes).unwrap();
        }
    }

    #[test]
    fn forbidden_arcs_are_avoided_when_possible() {
        // An open path 0 → 1 → … modelled as a closed tour: only the arc from the end
        // cluster back to the start is free, all other arcs into the start are forbidden.
        let inst = random_instance(11, 25, 2, true);
        let n = inst.n;
        let mut inst = inst;
        let start = inst.clusters[0][0];
        let end = inst.clusters[1][0];
        inst.clusters[0].truncate(1);
        inst.clusters[1].truncate(1);
        let mut dist = inst.dist.clone();
        for a in 0..n {
            dist[a * n + start] = super::super::FORBIDDEN;
            dist[end * n + a] = super::super::FORBIDDEN;
        }
        dist[end * n + start] = 0.0;
        for a in 0..n {
            for b in 0..n {
                if dist[a * n + b] >= super::super::FORBIDDEN && b != start && a != end {
                    dist[a * n + b] = 500.0;
                }
            }
        }
        inst.dist = dist;
        let inst = GtspInstance::new("open", n, inst.clusters, inst.dist).unwrap();
        let tour = quick().solve(&inst, &opts(1));
        inst.check_tour(&tour.nodes).unwrap();
        assert!(tour.cost < super::super::FORBIDDEN, "cost {}", tour.cost);
        assert_eq!(tour.nodes[0], start);
        assert_eq!(*tour.nodes.last().unwrap(), end);
    }

    /// Two small GTSPLIB instances reach their proven optima (no timing asserted: the
    /// limit is generous and the run ends by its stall rule).
    #[test]
    fn small_gtsplib_instances_reach_their_optima() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .ancestors()
            .map(|a| a.join("shared/gtsplib"))
            .find(|p| p.is_dir())
            .expect("GTSPLIB folder ../shared/gtsplib");
        for (name, opt) in [("10att48", 5394.0), ("11eil51", 174.0)] {
            let inst = crate::gtsp::tsplib::read(&dir.join(format!("{name}.gtsp"))).unwrap();
            let tour = AlnsSolver::default().solve(
                &inst,
                &SolveOptions {
                    iterations: 4000,
                    ..opts(1)
                },
            );
            inst.check_tour(&tour.nodes).unwrap();
            assert_eq!(tour.cost, opt, "{name}");
        }
    }
}
