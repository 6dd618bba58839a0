//! Local search on a GTSP tour (a cyclic sequence of nodes, one per cluster):
//! 2-opt and or-opt on the sequence (asymmetric costs handled exactly), re-insertion of a
//! cluster at its best position and node, and exact cluster optimisation.
//!
//! Moves look only at each cluster's nearest clusters (candidate lists), and only clusters
//! next to a change are re-examined (a work queue, like Bentley's don't-look bits), so a
//! local search after a small perturbation costs time in proportion to the perturbation,
//! not to the tour.

use super::cluster_opt::{optimise_nodes, optimise_window};
use super::{GtspInstance, NO_CLUSTER, tol};
use std::collections::VecDeque;

/// How many nearest clusters each cluster's moves consider.
const NEIGHBOURS: usize = 12;

/// Above this many clusters an instance is "large" (survey-scale plans): cluster
/// optimisation after a local search runs over windows of [`WINDOW`] positions around what
/// changed, and insertion looks for a place near a cluster's neighbours' neighbours before
/// it scans the whole tour. Both are `O(m)` per iteration otherwise, which made a 4,000-
/// cluster search spend most of its time on parts of the tour a perturbation never
/// touched. GTSPLIB's instances (at most 217 clusters) and the seed plans stay below it
/// and search exactly as before.
pub(crate) const LARGE_CLUSTERS: usize = 1000;

/// Positions on each side of a change that a large instance's cluster optimisation
/// re-optimises (the changed positions' nodes with their neighbours': a better node
/// choice seldom propagates further along a tour of near sweeps).
pub(crate) const WINDOW: usize = 24;

/// What the moves need besides the tour.
pub(crate) struct Ctx<'a> {
    pub inst: &'a GtspInstance,
    pub owner: Vec<usize>,
    pub sym: bool,
    /// More than [`LARGE_CLUSTERS`] clusters.
    pub large: bool,
    /// For each cluster, the nearest other clusters (by their closest pair of nodes, either
    /// direction), nearest first: the candidate lists of all moves.
    pub neigh: Vec<Vec<usize>>,
}

impl<'a> Ctx<'a> {
    pub fn new(inst: &'a GtspInstance) -> Self {
        let owner = inst.cluster_of();
        let neigh = match &inst.sparse {
            None => dense_neighbours(inst, &owner),
            Some(s) => sparse_neighbours(inst, s, &owner),
        };
        Self {
            inst,
            owner,
            sym: inst.is_symmetric(),
            large: inst.clusters.len() > LARGE_CLUSTERS,
            neigh,
        }
    }

    #[inline]
    fn d(&self, a: usize, b: usize) -> f64 {
        self.inst.d(a, b)
    }
}

/// The nearest clusters of every cluster by their closest pair of nodes (either
/// direction), from the whole matrix.
fn dense_neighbours(inst: &GtspInstance, owner: &[usize]) -> Vec<Vec<usize>> {
    let m = inst.clusters.len();
    let mut cd = vec![f64::INFINITY; m * m];
    for a in 0..inst.n {
        let ca = owner[a];
        if ca == NO_CLUSTER {
            continue;
        }
        // Row by row (one direction here, the other by the transpose below): reading
        // the matrix by columns costs a cache miss per arc on large instances.
        let row = &inst.dist[a * inst.n..(a + 1) * inst.n];
        for (&d, &cb) in row.iter().zip(owner) {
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
    (0..m)
        .map(|c| {
            let mut o: Vec<usize> = (0..m).filter(|&x| x != c).collect();
            let by = |x: &usize, y: &usize| cd[c * m + x].total_cmp(&cd[c * m + y]).then(x.cmp(y));
            // Partial selection first: survey-scale instances have thousands of clusters.
            if o.len() > NEIGHBOURS {
                o.select_nth_unstable_by(NEIGHBOURS, by);
                o.truncate(NEIGHBOURS);
            }
            o.sort_by(by);
            o
        })
        .collect()
}

/// The same lists for a sparse instance, from its known arcs only (its candidate set: the
/// arcs between near nodes); `O(arcs)` instead of an `m × m` table.
fn sparse_neighbours(
    inst: &GtspInstance,
    s: &super::SparseCosts,
    owner: &[usize],
) -> Vec<Vec<usize>> {
    let m = inst.clusters.len();
    let mut pairs: Vec<Vec<(usize, f64)>> = vec![Vec::new(); m];
    for a in 0..inst.n {
        let ca = owner[a];
        if ca == NO_CLUSTER {
            continue;
        }
        for &(b, d) in s.row(a) {
            let cb = owner[b as usize];
            if cb == NO_CLUSTER || cb == ca || d >= super::FORBIDDEN {
                continue;
            }
            pairs[ca].push((cb, d));
            pairs[cb].push((ca, d));
        }
    }
    pairs
        .into_iter()
        .map(|mut p| {
            // Closest pair per cluster, then the nearest clusters.
            p.sort_by(|x, y| x.0.cmp(&y.0).then(x.1.total_cmp(&y.1)));
            p.dedup_by_key(|x| x.0);
            p.sort_by(|x, y| x.1.total_cmp(&y.1).then(x.0.cmp(&y.0)));
            p.truncate(NEIGHBOURS);
            p.into_iter().map(|x| x.0).collect()
        })
        .collect()
}

/// Reusable buffers: positions of clusters in the tour, prefix sums of forward and
/// backward arc costs (for reversals under asymmetric costs), the work queue.
///
/// The arc costs of the last tour rebuilt are kept: a move changes a handful of arcs, so
/// a rebuild looks up only the arcs that are new (an arc, or its reverse, still next to
/// each other keeps its cost) and the rest is additions. On survey-scale instances a cost
/// lookup is a cache miss (dense) or a search of a row (sparse), and rebuilds after every
/// move dominated the search; the sums are the same numbers either way.
#[derive(Default)]
pub(crate) struct Scratch {
    fwd: Vec<f64>,
    bwd: Vec<f64>,
    pos: Vec<usize>,
    queued: Vec<bool>,
    queue: VecDeque<usize>,
    /// Magnitude of the tour's costs, for [`tol`].
    scale: f64,
    /// The tour of the last rebuild, its arc costs `d(t_l, t_l+1)` and `d(t_l+1, t_l)`.
    prev: Vec<usize>,
    arc_f: Vec<f64>,
    arc_b: Vec<f64>,
    new_f: Vec<f64>,
    new_b: Vec<f64>,
    /// Clusters queued during the current local search (a large instance's cluster
    /// optimisation windows are around them).
    touched: Vec<usize>,
}

impl Scratch {
    fn rebuild(&mut self, ctx: &Ctx, t: &[usize]) {
        let m = t.len();
        // Positions in the previous tour (still in `pos`), to find unchanged arcs.
        let have_prev = self.prev.len() == m && self.pos.len() == ctx.inst.clusters.len();
        self.new_f.clear();
        self.new_b.clear();
        for l in 0..m {
            let (u, v) = (t[l], t[if l + 1 == m { 0 } else { l + 1 }]);
            let mut hit = None;
            if have_prev {
                let i = self.pos[ctx.owner[u]];
                if i < m && self.prev[i] == u {
                    let nx = if i + 1 == m { 0 } else { i + 1 };
                    let pv = if i == 0 { m - 1 } else { i - 1 };
                    if self.prev[nx] == v {
                        hit = Some((self.arc_f[i], self.arc_b[i]));
                    } else if self.prev[pv] == v {
                        hit = Some((self.arc_b[pv], self.arc_f[pv]));
                    }
                }
            }
            let (f, b) = hit.unwrap_or_else(|| {
                let f = ctx.d(u, v);
                (f, if ctx.sym { f } else { ctx.d(v, u) })
            });
            self.new_f.push(f);
            self.new_b.push(b);
        }
        std::mem::swap(&mut self.arc_f, &mut self.new_f);
        std::mem::swap(&mut self.arc_b, &mut self.new_b);
        self.prev.clear();
        self.prev.extend_from_slice(t);
        self.pos.resize(ctx.inst.clusters.len(), usize::MAX);
        for (i, &v) in t.iter().enumerate() {
            self.pos[ctx.owner[v]] = i;
        }
        self.fwd.clear();
        self.bwd.clear();
        self.fwd.push(0.0);
        self.bwd.push(0.0);
        for l in 0..m {
            self.fwd.push(self.fwd[l] + self.arc_f[l]);
            if !ctx.sym {
                self.bwd.push(self.bwd[l] + self.arc_b[l]);
            }
        }
        self.scale = if ctx.sym {
            self.fwd[m]
        } else {
            self.fwd[m].max(self.bwd[m])
        };
    }

    /// A large instance's update after a move rewrote the `count` positions from `a` on
    /// (mod the tour's length) in place: their positions, the arcs into, within and out of
    /// them, and the prefix sums from there on (additions only). Keeps the state of
    /// [`Self::rebuild`] without an `O(m)` pass of cost lookups per move.
    fn update_range(&mut self, ctx: &Ctx, t: &[usize], a: usize, count: usize) {
        let m = t.len();
        let first_arc = (a + m - 1) % m;
        let arcs: Vec<(f64, f64)> = (0..=count)
            .map(|k| self.lookup_arc(ctx, t, (first_arc + k) % m))
            .collect();
        self.write_range(ctx, t, a, count, &arcs);
    }

    /// The costs of arc `l` of `t` (from position l to l + 1), looked up.
    fn lookup_arc(&self, ctx: &Ctx, t: &[usize], l: usize) -> (f64, f64) {
        let m = t.len();
        let (u, v) = (t[l], t[if l + 1 == m { 0 } else { l + 1 }]);
        let f = ctx.d(u, v);
        (f, if ctx.sym { f } else { ctx.d(v, u) })
    }

    /// Positions `a .. a + count` rewritten in `t`, with the costs `arcs` of arcs
    /// `a − 1 ..= a + count − 1` (forward, backward): positions, arcs, prefix sums.
    fn write_range(&mut self, ctx: &Ctx, t: &[usize], a: usize, count: usize, arcs: &[(f64, f64)]) {
        let m = t.len();
        debug_assert_eq!(arcs.len(), count + 1);
        for k in 0..count {
            let p = (a + k) % m;
            self.pos[ctx.owner[t[p]]] = p;
            self.prev[p] = t[p];
        }
        let first_arc = (a + m - 1) % m;
        for (k, &(f, b)) in arcs.iter().enumerate() {
            let l = (first_arc + k) % m;
            self.arc_f[l] = f;
            self.arc_b[l] = b;
        }
        let from = if first_arc + count + 1 > m {
            0
        } else {
            first_arc
        };
        for l in from..m {
            self.fwd[l + 1] = self.fwd[l] + self.arc_f[l];
            if !ctx.sym {
                self.bwd[l + 1] = self.bwd[l] + self.arc_b[l];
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
            self.touched.push(c);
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
    s.touched.clear();
    let windowed = ctx.large && active.is_some();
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
                // A large instance's moves update the scratch state themselves.
                if !ctx.large {
                    s.rebuild(ctx, t);
                }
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
        let co = if windowed {
            cluster_optimise_near(ctx, t, s, c)
        } else {
            cluster_optimise(ctx, t, c)
        };
        s.touched.clear();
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

/// A large instance's cluster optimisation: the exact best nodes within [`WINDOW`]
/// positions of every cluster this local search touched, the rest of the tour kept
/// (windows that meet are optimised as one). `s` must be current for `t`.
fn cluster_optimise_near(ctx: &Ctx, t: &mut [usize], s: &mut Scratch, cost: f64) -> f64 {
    let m = t.len();
    if 2 * WINDOW + 3 >= m {
        return cluster_optimise(ctx, t, cost);
    }
    let mut at: Vec<usize> = s.touched.iter().map(|&c| s.pos[c]).collect();
    at.sort_unstable();
    at.dedup();
    // Windows [p − W, p + W] in unrolled positions, merged where they meet.
    let mut windows: Vec<(usize, usize)> = Vec::new();
    for &p in &at {
        let (a, b) = (p + m - WINDOW, p + m + WINDOW);
        match windows.last_mut() {
            Some(w) if a <= w.1 + 1 => w.1 = w.1.max(b),
            _ => windows.push((a, b)),
        }
    }
    // The tour is a cycle: a window that wraps past the last joins the first.
    if windows.len() > 1 {
        let (first, last) = (windows[0], *windows.last().unwrap());
        if last.1 + 1 >= first.0 + m {
            windows.pop();
            windows[0] = (last.0, first.1 + m);
        }
    }
    let mut total = cost;
    for (a, b) in windows {
        let len = (b - a + 1).min(m - 2);
        if let Some((nodes, delta)) = optimise_window(ctx.inst, &ctx.owner, t, a % m, len) {
            for (k, &v) in nodes.iter().enumerate() {
                t[(a + k) % m] = v;
            }
            s.update_range(ctx, t, a % m, len);
            total += delta;
        }
    }
    total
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
fn try_two_opt(ctx: &Ctx, t: &mut [usize], s: &mut Scratch, c: usize) -> Option<Vec<usize>> {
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
                if ctx.large {
                    s.update_range(ctx, t, lo + 1, hi - lo);
                }
                return Some(touched);
            }
        }
    }
    None
}

/// Or-opt from cluster `c`: move the segment of 2 or 3 nodes starting at `c` next to a
/// cluster near one of its ends, possibly reversed.
fn try_or_opt(ctx: &Ctx, t: &mut Vec<usize>, s: &mut Scratch, c: usize) -> Option<Vec<usize>> {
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
            if ctx.large {
                relocate(ctx, t, s, i, len, q, &seg);
                return Some(vec![p, nx, s0, sl, u, v]);
            }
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

/// A large instance's relocation in place: the `len` positions from `i` (mod m) leave,
/// and `seg` (their nodes, possibly reversed or re-chosen) goes in between positions `q`
/// and `q + 1`, which lie outside them. The block between the two places shifts by `len`
/// the shorter way round (the tour is a cycle, so either way gives the same tour), and
/// only the positions rewritten are updated.
fn relocate(
    ctx: &Ctx,
    t: &mut [usize],
    s: &mut Scratch,
    i: usize,
    len: usize,
    q: usize,
    seg: &[usize],
) {
    let m = t.len();
    // Nodes after the segment up to q inclusive (forward), or after q up to the segment.
    let fwd = (q + m - (i + len - 1)) % m;
    let back = m - len - fwd;
    let reversed = len > 1 && seg[0] != t[i];
    let old_arc = |l: usize| (s.arc_f[l % m], s.arc_b[l % m]);
    // The segment's own arcs in its new order: the old ones, swapped when reversed.
    let seg_arcs: Vec<(f64, f64)> = (0..len - 1)
        .map(|k| {
            if reversed {
                let (f, b) = old_arc(i + len - 2 - k);
                (b, f)
            } else {
                old_arc(i + k)
            }
        })
        .collect();
    let mut buf: Vec<usize> = Vec::with_capacity(len + fwd.min(back));
    let mut arcs: Vec<(f64, f64)> = Vec::with_capacity(len + fwd.min(back) + 1);
    let arc = |u: usize, v: usize| {
        let f = ctx.d(u, v);
        (f, if ctx.sym { f } else { ctx.d(v, u) })
    };
    let start = if fwd <= back {
        // ... F S' ...: the block F after the segment moves back, its arcs with it.
        buf.extend((0..fwd).map(|k| t[(i + len + k) % m]));
        buf.extend_from_slice(seg);
        arcs.push(arc(t[(i + m - 1) % m], buf[0]));
        arcs.extend((0..fwd - 1).map(|k| old_arc(i + len + k)));
        arcs.push(arc(buf[fwd - 1], seg[0]));
        arcs.extend_from_slice(&seg_arcs);
        arcs.push(arc(seg[len - 1], t[(q + 1) % m]));
        i
    } else {
        // ... S' B ...: the block B before the segment moves on, its arcs with it.
        buf.extend_from_slice(seg);
        buf.extend((0..back).map(|k| t[(q + 1 + k) % m]));
        arcs.push(arc(t[q], seg[0]));
        arcs.extend_from_slice(&seg_arcs);
        arcs.push(arc(seg[len - 1], buf[len]));
        arcs.extend((0..back - 1).map(|k| old_arc(q + 1 + k)));
        arcs.push(arc(buf[len + back - 1], t[(i + len) % m]));
        (q + 1) % m
    };
    for (k, &v) in buf.iter().enumerate() {
        t[(start + k) % m] = v;
    }
    s.write_range(ctx, t, start, buf.len(), &arcs);
}

/// Re-insertion of cluster `c` at its best node and position among the arcs next to its
/// near clusters, or at its own place with another node.
fn try_reinsert(ctx: &Ctx, t: &mut Vec<usize>, s: &mut Scratch, c: usize) -> Option<Vec<usize>> {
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
        if ctx.large {
            s.update_range(ctx, t, i, 1);
        }
        return Some(vec![p, nx]);
    }
    let (u, w) = (t[q], t[(q + 1) % m]);
    if ctx.large {
        relocate(ctx, t, s, i, 1, q, &[x]);
        return Some(vec![p, nx, u, w]);
    }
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

    /// A large instance's in-place moves keep the scratch state (positions, arc costs,
    /// prefix sums) exactly what a rebuild from scratch gives, and the cost they report is
    /// the tour's.
    #[test]
    fn large_instance_moves_keep_the_state_of_a_rebuild() {
        use crate::gtsp::test_support::sweep_instance;
        let (inst, _) = sweep_instance(5, LARGE_CLUSTERS + 100, 16, 1.0);
        let ctx = Ctx::new(&inst);
        assert!(ctx.large);
        let m = inst.clusters.len();
        // A scrambled tour: clusters in a random order.
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(9);
        let mut order: Vec<usize> = (1..m).collect();
        rand::seq::SliceRandom::shuffle(&mut order[..], &mut rng);
        let mut t = vec![0];
        t.extend(order.iter().map(|&c| inst.clusters[c][c % 2]));
        let start = inst.tour_cost(&t);
        let mut s = Scratch::default();
        let c = local_search(&ctx, &mut t, &mut s, None, f64::INFINITY);
        inst.check_tour(&t).unwrap();
        assert!(
            (c - inst.tour_cost(&t)).abs() < 1e-6 * c,
            "{c} vs {}",
            inst.tour_cost(&t)
        );
        assert!(c < 0.5 * start, "{start} → {c}");
        // Perturb a stretch and search again from it, windowed as the solver does.
        t[10..40].reverse();
        let active: Vec<usize> = t[8..42].iter().map(|&v| ctx.owner[v]).collect();
        let c2 = local_search(&ctx, &mut t, &mut s, Some(&active), f64::INFINITY);
        inst.check_tour(&t).unwrap();
        assert!((c2 - inst.tour_cost(&t)).abs() < 1e-6 * c2);
        let mut fresh = Scratch::default();
        fresh.rebuild(&ctx, &t);
        assert_eq!(s.pos, fresh.pos);
        for l in 0..=m {
            assert!((s.fwd[l] - fresh.fwd[l]).abs() < 1e-6 * c2, "fwd[{l}]");
            assert!((s.bwd[l] - fresh.bwd[l]).abs() < 1e-6 * c2, "bwd[{l}]");
        }
    }
}
