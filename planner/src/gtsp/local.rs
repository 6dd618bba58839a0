//! Local search on a GTSP tour (a cyclic sequence of nodes, one per cluster):
//! 2-opt and or-opt on the sequence (asymmetric costs handled exactly), re-insertion of a
//! cluster at its best position and node, and exact cluster optimisation.
//!
//! Moves look only at each cluster's nearest clusters (candidate lists), and only clusters
//! next to a change are re-examined (a work queue, like Bentley's don't-look bits), so a
//! local search after a small perturbation costs time in proportion to the perturbation,
//! not to the tour.

use super::cluster_opt::optimise_nodes;
use super::{GtspInstance, NO_CLUSTER};
use std::collections::VecDeque;

/// How many nearest clusters each cluster's moves consider.
const NEIGHBOURS: usize = 12;

/// What the moves need besides the tour.
pub(crate) struct Ctx<'a> {
    pub inst: &'a GtspInstance,
    pub owner: Vec<usize>,
    pub sym: bool,
    /// For each cluster, the nearest other clusters (by their closest pair of nodes, either
    /// direction), nearest first: the candidate lists of all moves.
    pub neigh: Vec<Vec<usize>>,
}

impl<'a> Ctx<'a> {
    pub fn new(inst: &'a GtspInstance) -> Self {
        let owner = inst.cluster_of();
        let m = inst.clusters.len();
        let mut cd = vec![f64::INFINITY; m * m];
        for a in 0..inst.n {
            let ca = owner[a];
            if ca == NO_CLUSTER {
                continue;
            }
            // Row by row (one direction here, the other by the transpose below): reading
            // the matrix by columns costs a cache miss per arc on survey-scale instances.
            let row = &inst.dist[a * inst.n..(a + 1) * inst.n];
            for (&d, &cb) in row.iter().zip(&owner) {
                if cb == NO_CLUSTER || cb == ca {
                    continue;
                }
                let e = &mut cd[ca * m + cb];
                if d < *e {
                    *e = d;
                }
            }
        }
        for x in 0..m {
            for y in x + 1..m {
                let d = cd[x * m + y].min(cd[y * m + x]);
                cd[x * m + y] = d;
                cd[y * m + x] = d;
            }
        }
        let neigh = (0..m)
            .map(|c| {
                let mut o: Vec<usize> = (0..m).filter(|&x| x != c).collect();
                let by =
                    |x: &usize, y: &usize| cd[c * m + x].total_cmp(&cd[c * m + y]).then(x.cmp(y));
                // Partial selection first: survey-scale instances have thousands of clusters.
                if o.len() > NEIGHBOURS {
                    o.select_nth_unstable_by(NEIGHBOURS, by);
                    o.truncate(NEIGHBOURS);
                }
                o.sort_by(by);
                o
            })
            .collect();
        Self {
            inst,
            owner,
            sym: inst.is_symmetric(),
            neigh,
        }
    }

    #[inline]
    fn d(&self, a: usize, b: usize) -> f64 {
        self.inst.d(a, b)
    }
}

/// Tolerance for "improving": large costs (big-M arcs) carry rounding error, and a false
/// improvement could make a move sequence cycle.
#[inline]
pub(crate) fn tol(cost: f64) -> f64 {
    1e-9 + 1e-12 * cost.abs()
}

/// Reusable buffers: positions of clusters in the tour, prefix sums of forward and
/// backward arc costs (for reversals under asymmetric costs), the work queue.
#[derive(Default)]
pub(crate) struct Scratch {
    fwd: Vec<f64>,
    bwd: Vec<f64>,
    pos: Vec<usize>,
    queued: Vec<bool>,
    queue: VecDeque<usize>,
    /// Magnitude of the tour's costs, for [`tol`].
    scale: f64,
}

impl Scratch {
    fn rebuild(&mut self, ctx: &Ctx, t: &[usize]) {
        let m = t.len();
        self.pos.resize(ctx.inst.clusters.len(), usize::MAX);
        for (i, &v) in t.iter().enumerate() {
            self.pos[ctx.owner[v]] = i;
        }
        self.fwd.clear();
        self.bwd.clear();
        self.fwd.push(0.0);
        self.bwd.push(0.0);
        for l in 0..m {
            let (a, b) = (t[l], t[(l + 1) % m]);
            self.fwd.push(self.fwd[l] + ctx.d(a, b));
            if !ctx.sym {
                self.bwd.push(self.bwd[l] + ctx.d(b, a));
            }
        }
        self.scale = if ctx.sym {
            self.fwd[m]
        } else {
            self.fwd[m].max(self.bwd[m])
        };
    }

    fn push(&mut self, c: usize) {
        if !self.queued[c] {
            self.queued[c] = true;
            self.queue.push_back(c);
        }
    }
}

/// Runs all moves until none improves; returns the tour's cost. Only the clusters in
/// `active` (all when `None`) are examined at first ("don't look bits"); each applied move
/// re-activates the clusters at the ends of the arcs it changed. The exact cluster
/// optimisation, the costliest step, runs only when the moves leave the tour cheaper than
/// `optimise_below` (a candidate the search would reject anyway is not worth it).
pub(crate) fn local_search(
    ctx: &Ctx,
    t: &mut Vec<usize>,
    s: &mut Scratch,
    active: Option<&[usize]>,
    optimise_below: f64,
) -> f64 {
    let m = t.len();
    if m < 4 {
        let c = ctx.inst.tour_cost(t);
        return cluster_optimise(ctx, t, c);
    }
    s.queued.clear();
    s.queued.resize(ctx.inst.clusters.len(), false);
    s.queue.clear();
    match active {
        Some(a) => a.iter().for_each(|&c| s.push(c)),
        None => {
            for &v in t.iter() {
                s.push(ctx.owner[v]);
            }
        }
    }
    s.rebuild(ctx, t);
    loop {
        while let Some(c) = s.queue.pop_front() {
            s.queued[c] = false;
            let touched = try_two_opt(ctx, t, s, c)
                .or_else(|| try_or_opt(ctx, t, s, c))
                .or_else(|| try_reinsert(ctx, t, s, c));
            if let Some(touched) = touched {
                s.rebuild(ctx, t);
                s.push(c);
                for v in touched {
                    s.push(ctx.owner[v]);
                }
            }
        }
        // The prefix sums are current (rebuilt after every move): their total is the cost.
        let c = s.fwd[m];
        if c >= optimise_below {
            return c;
        }
        let before = t.clone();
        let co = cluster_optimise(ctx, t, c);
        if co < c - tol(c) {
            for i in 0..m {
                if before[i] != t[i] {
                    for k in [i + m - 1, i, i + 1] {
                        s.push(ctx.owner[t[k % m]]);
                    }
                }
            }
            s.rebuild(ctx, t);
            continue;
        }
        return co;
    }
}

/// Replaces the nodes by the exact best ones for the tour's cluster order when cheaper.
pub(crate) fn cluster_optimise(ctx: &Ctx, tour: &mut [usize], cost: f64) -> f64 {
    let order: Vec<usize> = tour.iter().map(|&v| ctx.owner[v]).collect();
    let (nodes, c) = optimise_nodes(ctx.inst, &order);
    if c < cost - tol(cost) {
        tour.copy_from_slice(&nodes);
        c
    } else {
        cost
    }
}

/// Cost change of reversing `t[lo+1..=hi]` (arcs `(t_lo, t_lo+1)`, `(t_hi, t_hi+1)` replaced
/// by `(t_lo, t_hi)`, `(t_lo+1, t_hi+1)`); exact for asymmetric costs via the prefix sums.
#[inline]
fn two_opt_delta(ctx: &Ctx, t: &[usize], s: &Scratch, lo: usize, hi: usize) -> f64 {
    let m = t.len();
    let (a, a1, b, b1) = (t[lo], t[lo + 1], t[hi], t[(hi + 1) % m]);
    let mut delta = ctx.d(a, b) + ctx.d(a1, b1) - ctx.d(a, a1) - ctx.d(b, b1);
    if !ctx.sym {
        delta += (s.bwd[hi] - s.bwd[lo + 1]) - (s.fwd[hi] - s.fwd[lo + 1]);
    }
    delta
}

/// 2-opt from cluster `c`: new arcs from its node (either side) towards a near cluster.
fn try_two_opt(ctx: &Ctx, t: &mut [usize], s: &Scratch, c: usize) -> Option<Vec<usize>> {
    let m = t.len();
    let i = s.pos[c];
    let eps = tol(s.scale);
    for &nb in &ctx.neigh[c] {
        let j = s.pos[nb];
        for (x, y) in [(i, j), ((i + m - 1) % m, (j + m - 1) % m)] {
            let (lo, hi) = if x < y { (x, y) } else { (y, x) };
            if hi - lo < 2 || (lo == 0 && hi == m - 1) {
                continue;
            }
            if two_opt_delta(ctx, t, s, lo, hi) < -eps {
                let touched = vec![t[lo], t[lo + 1], t[hi], t[(hi + 1) % m]];
                t[lo + 1..=hi].reverse();
                return Some(touched);
            }
        }
    }
    None
}

/// Or-opt from cluster `c`: move the segment of 2 or 3 nodes starting at `c` next to a
/// cluster near one of its ends, possibly reversed.
fn try_or_opt(ctx: &Ctx, t: &mut Vec<usize>, s: &Scratch, c: usize) -> Option<Vec<usize>> {
    let m = t.len();
    let i = s.pos[c];
    let eps = tol(s.scale);
    for len in 2..=3usize {
        if m < len + 3 {
            continue;
        }
        let at = |k: usize| t[(i + k) % m];
        let p = t[(i + m - 1) % m];
        let nx = at(len);
        let (s0, sl) = (at(0), at(len - 1));
        let (mut fwd_in, mut rev_in) = (0.0, 0.0);
        for k in 0..len - 1 {
            fwd_in += ctx.d(at(k), at(k + 1));
            rev_in += ctx.d(at(k + 1), at(k));
        }
        let gain = ctx.d(p, s0) + ctx.d(sl, nx) - ctx.d(p, nx);
        let mut best = (-eps, usize::MAX, false);
        for end in [s0, sl] {
            for &nb in &ctx.neigh[ctx.owner[end]] {
                let j = s.pos[nb];
                for q in [(j + m - 1) % m, j] {
                    // Arc (t_q, t_q+1) must lie outside the segment and its two arcs.
                    if (q + m + 1 - i) % m <= len {
                        continue;
                    }
                    let (u, v) = (t[q], t[(q + 1) % m]);
                    let duv = ctx.d(u, v);
                    let fwd = ctx.d(u, s0) + ctx.d(sl, v) - duv - gain;
                    if fwd < best.0 {
                        best = (fwd, q, false);
                    }
                    let rev = ctx.d(u, sl) + ctx.d(s0, v) - duv + rev_in - fwd_in - gain;
                    if rev < best.0 {
                        best = (rev, q, true);
                    }
                }
            }
        }
        if best.1 != usize::MAX {
            let (_, q, reversed) = best;
            let mut seg: Vec<usize> = (0..len).map(at).collect();
            if reversed {
                seg.reverse();
            }
            let (u, v) = (t[q], t[(q + 1) % m]);
            // The rest of the tour from nx round to p; u sits at index (q - (i + len)) mod m.
            let k = (q + 2 * m - i - len) % m;
            let mut nt = Vec::with_capacity(m);
            for r in 0..m - len {
                nt.push(at(len + r));
                if r == k {
                    nt.extend_from_slice(&seg);
                }
            }
            *t = nt;
            return Some(vec![p, nx, s0, sl, u, v]);
        }
    }
    None
}

/// Re-insertion of cluster `c` at its best node and position among the arcs next to its
/// near clusters, or at its own place with another node.
fn try_reinsert(ctx: &Ctx, t: &mut Vec<usize>, s: &Scratch, c: usize) -> Option<Vec<usize>> {
    let m = t.len();
    let i = s.pos[c];
    let p = t[(i + m - 1) % m];
    let v = t[i];
    let nx = t[(i + 1) % m];
    let gain = ctx.d(p, v) + ctx.d(v, nx) - ctx.d(p, nx);
    let eps = tol(s.scale);
    let nodes = &ctx.inst.clusters[c];
    // (cost, arc index q of (t_q, t_q+1) or usize::MAX for "in place", node).
    let mut best = (gain - eps, usize::MAX - 1, v);
    let dpn = ctx.d(p, nx);
    for &x in nodes {
        let cst = ctx.d(p, x) + ctx.d(x, nx) - dpn;
        if cst < best.0 {
            best = (cst, usize::MAX, x);
        }
    }
    for &nb in &ctx.neigh[c] {
        let j = s.pos[nb];
        for q in [(j + m - 1) % m, j] {
            // Skip the arcs (p, v) and (v, nx).
            if (q + m + 1 - i) % m <= 1 {
                continue;
            }
            let (u, w) = (t[q], t[(q + 1) % m]);
            let duw = ctx.d(u, w);
            for &x in nodes {
                let cst = ctx.d(u, x) + ctx.d(x, w) - duw;
                if cst < best.0 {
                    best = (cst, q, x);
                }
            }
        }
    }
    let (_, q, x) = best;
    if q == usize::MAX - 1 {
        return None;
    }
    if q == usize::MAX {
        t[i] = x;
        return Some(vec![p, nx]);
    }
    let (u, w) = (t[q], t[(q + 1) % m]);
    // The rest from nx round to p; u sits at index (q - (i + 1)) mod m.
    let k = (q + m - i - 1) % m;
    let mut nt = Vec::with_capacity(m);
    for r in 0..m - 1 {
        nt.push(t[(i + 1 + r) % m]);
        if r == k {
            nt.push(x);
        }
    }
    *t = nt;
    Some(vec![p, nx, u, w])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gtsp::test_support::random_instance;

    /// Local search keeps a valid tour, never makes it costlier, reports its cost, and
    /// leaves a tour no single move improves (checked by a full 2-opt scan).
    #[test]
    fn local_search_keeps_valid_tours_and_never_worsens() {
        for seed in 0..30 {
            let inst = random_instance(100 + seed, 6 + seed as usize % 20, 3, seed % 2 == 0);
            let ctx = Ctx::new(&inst);
            let mut t: Vec<usize> = inst.clusters.iter().map(|c| c[0]).collect();
            let start = inst.tour_cost(&t);
            let mut s = Scratch::default();
            let c = local_search(&ctx, &mut t, &mut s, None, f64::INFINITY);
            inst.check_tour(&t).unwrap();
            assert!((c - inst.tour_cost(&t)).abs() < 1e-6 && c <= start + 1e-6);
            s.rebuild(&ctx, &t);
            let m = t.len();
            if m < 2 + NEIGHBOURS {
                for lo in 0..m {
                    for hi in lo + 2..m {
                        if lo == 0 && hi == m - 1 {
                            continue;
                        }
                        assert!(two_opt_delta(&ctx, &t, &s, lo, hi) > -1e-6, "seed {seed}");
                    }
                }
            }
        }
    }
}
