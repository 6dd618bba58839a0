//! Local search on a GTSP tour (a cyclic sequence of nodes, one per cluster):
//! 2-opt and or-opt on the sequence (asymmetric costs handled exactly), re-insertion of a
//! cluster at its best position and node, and exact cluster optimisation.

use super::GtspInstance;
use super::cluster_opt::optimise_nodes;

/// What the moves need besides the tour.
pub(crate) struct Ctx<'a> {
    pub inst: &'a GtspInstance,
    pub owner: Vec<usize>,
    pub sym: bool,
}

impl<'a> Ctx<'a> {
    pub fn new(inst: &'a GtspInstance) -> Self {
        Self {
            inst,
            owner: inst.cluster_of(),
            sym: inst.is_symmetric(),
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

/// Runs all moves until none improves; returns the tour's cost.
pub(crate) fn local_search(ctx: &Ctx, tour: &mut Vec<usize>, scratch: &mut Scratch) -> f64 {
    let m = tour.len();
    if m < 4 {
        let c = ctx.inst.tour_cost(tour);
        return cluster_optimise(ctx, tour, c);
    }
    loop {
        let mut improved = false;
        while two_opt(ctx, tour, scratch) {
            improved = true;
        }
        improved |= or_opt(ctx, tour);
        improved |= reinsert(ctx, tour);
        if !improved {
            let c = ctx.inst.tour_cost(tour);
            let co = cluster_optimise(ctx, tour, c);
            if co < c - tol(c) {
                continue;
            }
            return co;
        }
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

#[derive(Default)]
pub(crate) struct Scratch {
    fwd: Vec<f64>,
    bwd: Vec<f64>,
}

/// One first-improvement 2-opt pass (segment reversal). With asymmetric costs the reversed
/// segment's cost change comes from prefix sums of the forward and backward arc costs.
fn two_opt(ctx: &Ctx, t: &mut [usize], s: &mut Scratch) -> bool {
    let m = t.len();
    let mut improved = false;
    let prefix = |t: &[usize], s: &mut Scratch| {
        s.fwd.clear();
        s.bwd.clear();
        s.fwd.push(0.0);
        s.bwd.push(0.0);
        for l in 0..m {
            let (a, b) = (t[l], t[(l + 1) % m]);
            s.fwd.push(s.fwd[l] + ctx.d(a, b));
            s.bwd.push(s.bwd[l] + ctx.d(b, a));
        }
    };
    if !ctx.sym {
        prefix(t, s);
    }
    let mut eps = tol(if ctx.sym {
        ctx.inst.tour_cost(t)
    } else {
        s.fwd[m].max(s.bwd[m])
    });
    for i in 0..m - 2 {
        let (a, a1) = (t[i], t[i + 1]);
        let d_a = ctx.d(a, a1);
        let jmax = if i == 0 { m - 1 } else { m };
        for j in i + 2..jmax {
            let (b, b1) = (t[j], t[(j + 1) % m]);
            let mut delta = ctx.d(a, b) + ctx.d(a1, b1) - d_a - ctx.d(b, b1);
            if !ctx.sym {
                delta += (s.bwd[j] - s.bwd[i + 1]) - (s.fwd[j] - s.fwd[i + 1]);
            }
            if delta < -eps {
                t[i + 1..=j].reverse();
                improved = true;
                if !ctx.sym {
                    prefix(t, s);
                    eps = tol(s.fwd[m].max(s.bwd[m]));
                }
                break;
            }
        }
    }
    improved
}

/// One pass of or-opt: move a segment of 2 or 3 nodes elsewhere, possibly reversed.
fn or_opt(ctx: &Ctx, t: &mut Vec<usize>) -> bool {
    let m = t.len();
    let mut improved = false;
    for len in 2..=3usize {
        if m < len + 3 {
            continue;
        }
        let mut i = 0;
        while i < m {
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
            let eps = tol(gain);
            let mut best = (-eps, 0usize, false);
            // Edges (u, v) of the tour without the segment, except (p, nx).
            for k in 0..m - len - 1 {
                let u = at(len + k);
                let v = at(len + k + 1);
                let duv = ctx.d(u, v);
                let fwd = ctx.d(u, s0) + ctx.d(sl, v) - duv - gain;
                if fwd < best.0 {
                    best = (fwd, k, false);
                }
                if len > 1 {
                    let rev = ctx.d(u, sl) + ctx.d(s0, v) - duv + rev_in - fwd_in - gain;
                    if rev < best.0 {
                        best = (rev, k, true);
                    }
                }
            }
            if best.0 < -eps {
                let (_, k, reversed) = best;
                let mut seg: Vec<usize> = (0..len).map(at).collect();
                if reversed {
                    seg.reverse();
                }
                let rest: Vec<usize> = (len..m).map(at).collect();
                let mut nt = Vec::with_capacity(m);
                nt.extend_from_slice(&rest[..=k]);
                nt.extend_from_slice(&seg);
                nt.extend_from_slice(&rest[k + 1..]);
                *t = nt;
                improved = true;
            }
            i += 1;
        }
    }
    improved
}

/// One pass of cluster re-insertion: take each cluster out and put it back at its best
/// position with its best node (possibly the same position with another node).
fn reinsert(ctx: &Ctx, t: &mut Vec<usize>) -> bool {
    let m = t.len();
    let mut improved = false;
    let mut i = 0;
    while i < m {
        let p = t[(i + m - 1) % m];
        let v = t[i];
        let nx = t[(i + 1) % m];
        let gain = ctx.d(p, v) + ctx.d(v, nx) - ctx.d(p, nx);
        let eps = tol(gain);
        let nodes = &ctx.inst.clusters[ctx.owner[v]];
        let mut best = (gain - eps, usize::MAX, v);
        // Edges of the tour without v: (t[i+1+k], t[i+2+k]) for k in 0..m-1; k = m-2 is (p, nx).
        for k in 0..m - 1 {
            let u = t[(i + 1 + k) % m];
            let w = t[(i + 2 + k) % m];
            let w = if k == m - 2 { nx } else { w };
            let u = if k == m - 2 { p } else { u };
            let duw = ctx.d(u, w);
            for &x in nodes {
                let c = ctx.d(u, x) + ctx.d(x, w) - duw;
                if c < best.0 {
                    best = (c, k, x);
                }
            }
        }
        if best.1 != usize::MAX {
            let (_, k, x) = best;
            let mut nt = Vec::with_capacity(m);
            for q in 0..m - 1 {
                nt.push(t[(i + 1 + q) % m]);
                if q == k {
                    nt.push(x);
                }
            }
            *t = nt;
            improved = true;
        }
        i += 1;
    }
    improved
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gtsp::test_support::random_instance;

    /// Every move keeps a valid tour and never makes it costlier.
    #[test]
    fn moves_keep_valid_tours_and_never_worsen() {
        for seed in 0..30 {
            let inst = random_instance(100 + seed, 6 + seed as usize % 10, 3, seed % 2 == 0);
            let ctx = Ctx::new(&inst);
            let mut t: Vec<usize> = inst.clusters.iter().map(|c| c[0]).collect();
            let start = inst.tour_cost(&t);
            let mut s = Scratch::default();
            let mut last = start;
            for step in 0..4 {
                match step {
                    0 => {
                        two_opt(&ctx, &mut t, &mut s);
                    }
                    1 => {
                        or_opt(&ctx, &mut t);
                    }
                    2 => {
                        reinsert(&ctx, &mut t);
                    }
                    _ => {
                        cluster_optimise(&ctx, &mut t, last);
                    }
                }
                inst.check_tour(&t).unwrap();
                let c = inst.tour_cost(&t);
                assert!(c <= last + 1e-6, "seed {seed} step {step}: {c} > {last}");
                last = c;
            }
            let c = local_search(&ctx, &mut t, &mut s);
            inst.check_tour(&t).unwrap();
            assert!((c - inst.tour_cost(&t)).abs() < 1e-6 && c <= last + 1e-6);
        }
    }
}
