//! The GTSP over costs that are partly lower bounds (survey-scale plans): solve, make the
//! bounded arcs the tour uses exact, re-solve from that tour, until the tour uses exact
//! arcs only.
//!
//! A sparse transition table knows the costs between near sweep ends and gives the
//! straight-line distance, a lower bound, for the rest; computing all of them would cost a
//! search per pair, while a coverage tour uses only a handful of far transitions. Because
//! a bound never overstates a cost, a far jump that only looks cheap is found out when the
//! tour uses it, and the re-solve can replace it.

use super::{GtspInstance, SolveOptions, Tour, TourSolver};

/// The true costs of the given arcs `(from, to)`, in order.
pub type ExactCosts<'a> = dyn FnMut(&[(usize, usize)]) -> Vec<f64> + 'a;

/// Which arcs of an instance hold only a lower bound (a bit per arc).
#[derive(Debug, Clone)]
pub struct BoundArcs {
    n: usize,
    bits: Vec<u64>,
}

impl BoundArcs {
    /// No bounded arcs among `n` nodes.
    pub fn new(n: usize) -> Self {
        Self {
            n,
            bits: vec![0; (n * n).div_ceil(64)],
        }
    }

    pub fn set(&mut self, a: usize, b: usize, bound: bool) {
        let k = a * self.n + b;
        if bound {
            self.bits[k / 64] |= 1 << (k % 64);
        } else {
            self.bits[k / 64] &= !(1 << (k % 64));
        }
    }

    pub fn is_bound(&self, a: usize, b: usize) -> bool {
        let k = a * self.n + b;
        self.bits[k / 64] & (1 << (k % 64)) != 0
    }

    /// For a sparse instance, which knows its bounded arcs itself ([`SparseCosts`]): no
    /// bits at all.
    ///
    /// [`SparseCosts`]: super::SparseCosts
    pub fn none() -> Self {
        Self {
            n: 0,
            bits: Vec::new(),
        }
    }
}

/// Whether `a → b` of `inst` holds only a lower bound: a sparse instance knows, a dense
/// one is told by `bounds`.
fn is_bound(inst: &GtspInstance, bounds: &BoundArcs, a: usize, b: usize) -> bool {
    match &inst.sparse {
        Some(s) => s.is_bound(a, b),
        None => bounds.is_bound(a, b),
    }
}

/// How the lazy loop went.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LazyReport {
    /// Searches run (the first plus the re-solves).
    pub rounds: usize,
    /// Bounded arcs made exact.
    pub resolved: usize,
}

/// At most this many solves; a tour still using a bounded arc after them is made exact
/// arc by arc and returned as is (its reported cost is exact either way).
pub const MAX_ROUNDS: usize = 8;

/// A re-solve gets `1 / RESOLVE_FRACTION` of the first solve's budget: it starts from a
/// converged tour with a few arcs raised.
pub const RESOLVE_FRACTION: usize = 8;

/// Solves `inst`, whose `bounds` arcs (a sparse instance's unlisted arcs) hold lower bounds, asking `exact` for the true
/// costs of the bounded arcs each tour uses; done when they all equal their bounds. The first solve has `opts`' budget, each
/// re-solve an eighth of it from the previous tour (and the next seed), so the result is
/// a function of the seed and budget. The returned tour's cost is exact.
pub fn solve_lazy(
    solver: &dyn TourSolver,
    inst: &mut GtspInstance,
    bounds: &mut BoundArcs,
    exact: &mut ExactCosts<'_>,
    opts: &SolveOptions,
) -> (Tour, LazyReport) {
    let mut report = LazyReport::default();
    let mut o = opts.clone();
    // The cheapest tour seen whose arcs are all exact (every tour is, once its bounded
    // arcs are resolved).
    let mut best: Option<Tour> = None;
    loop {
        let mut tour = solver.solve(inst, &o);
        report.rounds += 1;
        let m = tour.nodes.len();
        let arcs: Vec<(usize, usize)> = (0..m)
            .map(|i| (tour.nodes[i], tour.nodes[(i + 1) % m]))
            .filter(|&(a, b)| is_bound(inst, bounds, a, b))
            .collect();
        // Whether a bound was below its arc's cost (a straight line that is not free):
        // only then can a re-solve find something better.
        let mut raised = false;
        if !arcs.is_empty() {
            let costs = exact(&arcs);
            for (&(a, b), &c) in arcs.iter().zip(&costs) {
                raised |= c > inst.d(a, b) + super::tol(c);
                inst.set_cost(a, b, c);
                if inst.sparse.is_none() {
                    bounds.set(a, b, false);
                }
            }
            report.resolved += arcs.len();
            tour.cost = inst.tour_cost(&tour.nodes);
            tracing::debug!(
                round = report.rounds,
                resolved = arcs.len(),
                "GTSP tour used far arcs: made exact, re-solving"
            );
        }
        let done = !raised || report.rounds >= MAX_ROUNDS;
        o.warm_start = Some(tour.nodes.clone());
        if best.as_ref().is_none_or(|b| tour.cost < b.cost) {
            best = Some(tour);
        }
        if done {
            return (best.expect("one round at least"), report);
        }
        o.iterations = (opts.iterations / RESOLVE_FRACTION).max(1);
        o.seed = opts.seed.wrapping_add(report.rounds as u64);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gtsp::AlnsSolver;
    use crate::gtsp::test_support::random_instance;

    /// Far arcs replaced by bounds below their costs (as a straight line is below a detour): the lazy loop ends with a tour
    /// whose reported cost is its exact cost, as good as the solve with all costs known,
    /// and asks only for the arcs tours used.
    #[test]
    fn lazy_costs_end_exact_and_match_the_full_solve() {
        let mut asked_in_all = 0;
        for seed in 0..4 {
            let full = random_instance(40 + seed, 30, 2, false);
            let n = full.n;
            let opts = SolveOptions {
                seed,
                iterations: 2000,
                ..SolveOptions::default()
            };
            let want = AlnsSolver::default().solve(&full, &opts);
            let mut lazy = full.clone();
            let mut bounds = BoundArcs::new(n);
            // Arcs longer than 50 only bounded, at 70 % of their cost.
            let mut bounded = 0;
            for a in 0..n {
                for b in 0..n {
                    if full.d(a, b) > 50.0 {
                        lazy.dist[a * n + b] = 0.7 * full.d(a, b);
                        bounds.set(a, b, true);
                        bounded += 1;
                    }
                }
            }
            let mut asked = 0usize;
            let mut exact = |arcs: &[(usize, usize)]| {
                asked += arcs.len();
                arcs.iter().map(|&(a, b)| full.d(a, b)).collect()
            };
            let (tour, report) = solve_lazy(
                &AlnsSolver::default(),
                &mut lazy,
                &mut bounds,
                &mut exact,
                &opts,
            );
            full.check_tour(&tour.nodes).unwrap();
            assert!((tour.cost - full.tour_cost(&tour.nodes)).abs() < 1e-6);
            assert!(
                tour.cost <= want.cost * 1.02,
                "seed {seed}: {} vs {}",
                tour.cost,
                want.cost
            );
            assert_eq!(report.resolved, asked);
            asked_in_all += asked;
            assert!(asked * 4 < bounded, "asked for {asked} of {bounded} arcs");
        }
        assert!(asked_in_all > 0, "no tour used a bounded arc");
    }

    /// A sparse instance whose far arcs hide detours (one in seven costs 1.6 times its
    /// straight line): the lazy loop ends with a tour whose cost is exact, having asked
    /// only for arcs tours used, never an n × n matrix.
    #[test]
    fn sparse_bounds_are_made_exact_where_the_tour_uses_them() {
        use crate::gtsp::test_support::sweep_instance;
        for seed in 0..3 {
            let (mut inst, exact_cost) = sweep_instance(60 + seed, 120, 8, 1.6);
            let opts = SolveOptions {
                seed,
                iterations: 3000,
                ..SolveOptions::default()
            };
            let mut asked = 0usize;
            let mut exact = |arcs: &[(usize, usize)]| {
                asked += arcs.len();
                arcs.iter().map(|&(a, b)| exact_cost(a, b)).collect()
            };
            let (tour, report) = solve_lazy(
                &AlnsSolver::default(),
                &mut inst,
                &mut BoundArcs::none(),
                &mut exact,
                &opts,
            );
            inst.check_tour(&tour.nodes).unwrap();
            let m = tour.nodes.len();
            let true_cost: f64 = (0..m)
                .map(|i| exact_cost(tour.nodes[i], tour.nodes[(i + 1) % m]))
                .sum();
            assert!(
                (tour.cost - true_cost).abs() < 1e-6,
                "seed {seed}: {} vs {true_cost}",
                tour.cost
            );
            assert_eq!(report.resolved, asked);
            assert!(asked < inst.n * 4, "asked for {asked} arcs");
        }
    }
}
