//! Generalized travelling salesman problem (GTSP): visit exactly one node of every
//! cluster on one closed tour of least cost.
//!
//! The coverage planner makes each sweep a cluster of its two traversal directions and
//! the start point a cluster of one; an open path is modelled by the caller with an extra
//! end cluster and 0 / [`FORBIDDEN`] costs. GTSPLIB files are read by [`tsplib`].
//!
//! The solver ([`AlnsSolver`], used by [`solve`]) is an adaptive large-neighbourhood
//! search in the spirit of GLNS (Smith & Imeson 2017): removal and re-insertion of
//! clusters (each inserted at its best node and position), local search on the cluster
//! sequence with node re-selection, and exact cluster optimisation
//! ([`cluster_opt::optimise_nodes`]) for a fixed cluster order. It runs on a
//! deterministic budget of iterations and restarts when it stalls. [`lazy`] solves
//! instances whose far arcs are only lower bounds (survey-scale plans).

pub mod cluster_opt;
pub mod lazy;
mod local;
mod search;
pub mod sparse;
pub mod tsplib;

pub use search::AlnsSolver;
pub use sparse::SparseCosts;

use std::time::Duration;

/// A finite "forbidden" arc cost (big-M). Use it instead of infinity: the solver adds and
/// subtracts costs, and a tour that must use such an arc is still a tour.
pub const FORBIDDEN: f64 = 1e9;

/// A GTSP instance: `n` nodes, a partition of (some of) them into clusters, and the arc
/// costs (asymmetric allowed): a dense row-major `n × n` matrix (`dist[from * n + to]`;
/// GTSPLIB, small plans), or, at survey scale, [`SparseCosts`] (known arcs between near
/// nodes, lower bounds for the rest; `dist` is then empty).
#[derive(Debug, Clone, PartialEq)]
pub struct GtspInstance {
    /// For reports (GTSPLIB `NAME`).
    pub name: String,
    /// Number of nodes; node ids are `0..n`.
    pub n: usize,
    /// Node ids of each cluster; a node belongs to at most one cluster.
    pub clusters: Vec<Vec<usize>>,
    /// Arc costs, row-major `n × n`: `dist[a * n + b]` is the cost of going from `a` to `b`
    /// (empty when `sparse` holds the costs).
    pub dist: Vec<f64>,
    /// The costs of a sparse instance ([`GtspInstance::new_sparse`]); `None` for a dense one.
    pub sparse: Option<SparseCosts>,
}

/// A closed tour: one node per cluster, in visiting order (the last node returns to the
/// first). [`TourSolver`]s return it rotated so that it starts in cluster 0.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Tour {
    pub nodes: Vec<usize>,
    /// Sum of the arc costs of the closed tour.
    pub cost: f64,
}

/// How long and how to search.
///
/// The search ends on a deterministic budget ([`Self::iterations`]), never on the wall
/// clock, so the same seed gives the same tour at any machine load. [`Self::time_limit`]
/// is an outer safety cap, off by default; when it ends a search the tour depends on the
/// machine's speed (the solver logs a warning).
#[derive(Debug, Clone)]
pub struct SolveOptions {
    /// Seed of the search's random number generator: the same seed and budget give the
    /// same tour.
    pub seed: u64,
    /// The search's budget, in iterations (one removal, re-insertion and local search
    /// each). The whole budget is spent: a stalled search restarts, it does not stop.
    pub iterations: usize,
    /// Outer wall-clock safety cap; `None` (the default) for reproducible results.
    pub time_limit: Option<Duration>,
    /// Stop as soon as a tour this cheap is found (for timing runs against known optima;
    /// never used to report a gap).
    pub target_cost: Option<f64>,
    /// A tour to start from (ignored unless it visits every cluster once): the lazy
    /// cost loop re-solves from its previous tour.
    pub warm_start: Option<Vec<usize>>,
    /// Show a progress bar (iterations, best cost) on stderr.
    pub progress: bool,
}

/// Budget of `planner gtsp` (and `planner bench`): iterations per cluster. A GTSPLIB
/// instance of m clusters gets `GTSPLIB_ITERATIONS_PER_CLUSTER · m` iterations; the
/// iteration cost grows about linearly with m, so 217 clusters (the largest shared
/// instance) take a few seconds on a 2-core machine.
pub const GTSPLIB_ITERATIONS_PER_CLUSTER: usize = 500;

/// The `planner gtsp` budget for an instance of `m` clusters.
pub fn gtsplib_iterations(m: usize) -> usize {
    GTSPLIB_ITERATIONS_PER_CLUSTER * m.max(1)
}

/// Default GTSP budget of a plan: `PLAN_ITERATIONS_BASE + PLAN_ITERATIONS_PER_SWEEP · m`.
/// Far below `planner gtsp`'s (sweep clusters are pairs of opposite directions and the
/// cost structure is local, so the search converges fast): the seed plans stay under
/// 100 ms, a 1,500-sweep survey's GTSP takes a few seconds.
pub const PLAN_ITERATIONS_BASE: usize = 500;
/// See [`PLAN_ITERATIONS_BASE`].
pub const PLAN_ITERATIONS_PER_SWEEP: usize = 5;
/// Iterations per sweep beyond [`PLAN_ITERATIONS_FULL_SWEEPS`]: a survey-scale search
/// starts from a nearest-neighbour tour that already follows the sweeps in order
/// ([`search`]), so its iterations go into the block ends and island detours, not into
/// untangling; 1 per sweep there keeps a 4 km² plan's GTSP near 10 s, with tours shorter
/// than 5 per sweep gave from a random start.
pub const PLAN_ITERATIONS_PER_SWEEP_LARGE: usize = 1;
/// Sweeps budgeted at [`PLAN_ITERATIONS_PER_SWEEP`]; the rest at
/// [`PLAN_ITERATIONS_PER_SWEEP_LARGE`].
pub const PLAN_ITERATIONS_FULL_SWEEPS: usize = 1000;

/// The default GTSP budget of a plan of `sweeps` sweeps (edge passes included).
pub fn default_gtsp_iterations(sweeps: usize) -> usize {
    let full = sweeps.min(PLAN_ITERATIONS_FULL_SWEEPS);
    PLAN_ITERATIONS_BASE
        + PLAN_ITERATIONS_PER_SWEEP * full
        + PLAN_ITERATIONS_PER_SWEEP_LARGE * (sweeps - full)
}

impl Default for SolveOptions {
    fn default() -> Self {
        Self {
            seed: 0,
            iterations: 10_000,
            time_limit: None,
            target_cost: None,
            warm_start: None,
            progress: false,
        }
    }
}

/// A GTSP strategy. Implementations must visit every cluster exactly once and be
/// deterministic for a given seed and budget.
pub trait TourSolver {
    /// Solves `inst`, which must pass [`GtspInstance::validate`].
    fn solve(&self, inst: &GtspInstance, opts: &SolveOptions) -> Tour;
}

/// Solves with the default [`AlnsSolver`].
pub fn solve(inst: &GtspInstance, opts: &SolveOptions) -> Tour {
    AlnsSolver::default().solve(inst, opts)
}

/// What is wrong with an instance or a tour.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum GtspError {
    #[error("cost matrix has {len} entries, expected n × n = {expected}")]
    MatrixSize { len: usize, expected: usize },
    #[error("instance has no clusters")]
    NoClusters,
    #[error("cluster {cluster} is empty")]
    EmptyCluster { cluster: usize },
    #[error("cluster {cluster} names node {node}, but there are only {n} nodes")]
    NodeOutOfRange {
        cluster: usize,
        node: usize,
        n: usize,
    },
    #[error("node {node} is in cluster {first} and in cluster {second}")]
    NodeInTwoClusters {
        node: usize,
        first: usize,
        second: usize,
    },
    #[error("cost from node {from} to node {to} is NaN")]
    NanCost { from: usize, to: usize },
    #[error("sparse costs: {0}")]
    Sparse(#[from] sparse::SparseError),
    #[error("tour has {len} nodes, expected one per cluster ({clusters})")]
    TourLength { len: usize, clusters: usize },
    #[error("tour node {node} is not in any cluster")]
    TourNodeUnclustered { node: usize },
    #[error("tour visits cluster {cluster} twice")]
    TourClusterTwice { cluster: usize },
}

/// Tolerance for "improving": large costs (big-M arcs) carry rounding error, and a false
/// improvement could make a move sequence cycle.
#[inline]
pub(crate) fn tol(cost: f64) -> f64 {
    1e-9 + 1e-12 * cost.abs()
}

/// Marks nodes that belong to no cluster in [`GtspInstance::cluster_of`].
pub const NO_CLUSTER: usize = usize::MAX;

impl GtspInstance {
    /// Builds and validates an instance.
    pub fn new(
        name: impl Into<String>,
        n: usize,
        clusters: Vec<Vec<usize>>,
        dist: Vec<f64>,
    ) -> Result<Self, GtspError> {
        let inst = Self {
            name: name.into(),
            n,
            clusters,
            dist,
            sparse: None,
        };
        inst.validate()?;
        Ok(inst)
    }

    /// Builds and validates a sparse instance (`costs` for `n` nodes).
    pub fn new_sparse(
        name: impl Into<String>,
        n: usize,
        clusters: Vec<Vec<usize>>,
        costs: SparseCosts,
    ) -> Result<Self, GtspError> {
        let inst = Self {
            name: name.into(),
            n,
            clusters,
            dist: Vec::new(),
            sparse: Some(costs),
        };
        inst.validate()?;
        Ok(inst)
    }

    /// Checks the matrix size, that clusters are non-empty and disjoint with valid node ids,
    /// and that no cost is NaN.
    pub fn validate(&self) -> Result<(), GtspError> {
        if let Some(s) = &self.sparse {
            if s.len() != self.n || !self.dist.is_empty() {
                return Err(GtspError::MatrixSize {
                    len: s.len(),
                    expected: self.n,
                });
            }
        } else if self.dist.len() != self.n * self.n {
            return Err(GtspError::MatrixSize {
                len: self.dist.len(),
                expected: self.n * self.n,
            });
        }
        if self.clusters.is_empty() {
            return Err(GtspError::NoClusters);
        }
        let mut owner = vec![NO_CLUSTER; self.n];
        for (c, nodes) in self.clusters.iter().enumerate() {
            if nodes.is_empty() {
                return Err(GtspError::EmptyCluster { cluster: c });
            }
            for &v in nodes {
                if v >= self.n {
                    return Err(GtspError::NodeOutOfRange {
                        cluster: c,
                        node: v,
                        n: self.n,
                    });
                }
                if owner[v] != NO_CLUSTER {
                    return Err(GtspError::NodeInTwoClusters {
                        node: v,
                        first: owner[v],
                        second: c,
                    });
                }
                owner[v] = c;
            }
        }
        if let Some(k) = self.dist.iter().position(|d| d.is_nan()) {
            return Err(GtspError::NanCost {
                from: k / self.n,
                to: k % self.n,
            });
        }
        Ok(())
    }

    /// Cost of the arc `a → b`.
    #[inline]
    pub fn d(&self, a: usize, b: usize) -> f64 {
        match &self.sparse {
            None => self.dist[a * self.n + b],
            Some(s) => s.cost(a, b),
        }
    }

    /// Sets the cost of the arc `a → b` (the lazy loop's exact costs).
    pub fn set_cost(&mut self, a: usize, b: usize, c: f64) {
        match &mut self.sparse {
            None => self.dist[a * self.n + b] = c,
            Some(s) => s.set(a, b, c),
        }
    }

    /// Cluster of every node ([`NO_CLUSTER`] for nodes outside all clusters).
    pub fn cluster_of(&self) -> Vec<usize> {
        let mut owner = vec![NO_CLUSTER; self.n];
        for (c, nodes) in self.clusters.iter().enumerate() {
            for &v in nodes {
                owner[v] = c;
            }
        }
        owner
    }

    /// Cost of the closed tour through `nodes` in order.
    pub fn tour_cost(&self, nodes: &[usize]) -> f64 {
        let m = nodes.len();
        (0..m).map(|i| self.d(nodes[i], nodes[(i + 1) % m])).sum()
    }

    /// Checks that `nodes` visits every cluster exactly once.
    pub fn check_tour(&self, nodes: &[usize]) -> Result<(), GtspError> {
        if nodes.len() != self.clusters.len() {
            return Err(GtspError::TourLength {
                len: nodes.len(),
                clusters: self.clusters.len(),
            });
        }
        let owner = self.cluster_of();
        let mut seen = vec![false; self.clusters.len()];
        for &v in nodes {
            let c = owner.get(v).copied().unwrap_or(NO_CLUSTER);
            if c == NO_CLUSTER {
                return Err(GtspError::TourNodeUnclustered { node: v });
            }
            if std::mem::replace(&mut seen[c], true) {
                return Err(GtspError::TourClusterTwice { cluster: c });
            }
        }
        Ok(())
    }

    /// True when `d(a, b) == d(b, a)` for all nodes.
    pub fn is_symmetric(&self) -> bool {
        if let Some(s) = &self.sparse {
            return s.is_symmetric();
        }
        (0..self.n).all(|a| (a + 1..self.n).all(|b| self.d(a, b) == self.d(b, a)))
    }
}

#[cfg(test)]
pub(crate) mod test_support {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A random instance: `m` clusters of 1..=`max_size` nodes, Euclidean (symmetric) or
    /// with random asymmetric costs, some arcs forbidden.
    pub fn random_instance(seed: u64, m: usize, max_size: usize, asym: bool) -> GtspInstance {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sizes: Vec<usize> = (0..m).map(|_| rng.gen_range(1..=max_size)).collect();
        let n: usize = sizes.iter().sum();
        let mut order: Vec<usize> = (0..n).collect();
        rand::seq::SliceRandom::shuffle(&mut order[..], &mut rng);
        let mut clusters = Vec::new();
        let mut k = 0;
        for s in sizes {
            clusters.push(order[k..k + s].to_vec());
            k += s;
        }
        let pts: Vec<(f64, f64)> = (0..n)
            .map(|_| (rng.gen_range(0.0..100.0), rng.gen_range(0.0..100.0)))
            .collect();
        let mut dist = vec![0.0; n * n];
        for a in 0..n {
            for b in 0..n {
                let e = ((pts[a].0 - pts[b].0).powi(2) + (pts[a].1 - pts[b].1).powi(2)).sqrt();
                dist[a * n + b] = if asym && a != b {
                    if rng.gen_bool(0.1) {
                        FORBIDDEN
                    } else {
                        e + rng.gen_range(0.0..30.0)
                    }
                } else {
                    e
                };
            }
        }
        GtspInstance::new(format!("random{seed}"), n, clusters, dist).unwrap()
    }

    /// A sweep-like sparse instance: a dock (cluster 0) and `m` random segments, each a
    /// cluster of its two directions; an arc costs the straight distance from one
    /// direction's exit to the other's entry, times `detour` where the pair is "behind an
    /// island" (one in seven, by index). The `k` nearest entries of each exit are known;
    /// every other arc holds its straight-line bound. Returns the instance and the exact
    /// cost of every arc.
    pub fn sweep_instance(
        seed: u64,
        m: usize,
        k: usize,
        detour: f64,
    ) -> (GtspInstance, impl Fn(usize, usize) -> f64) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = 1 + 2 * m;
        let mut from: Vec<[f64; 2]> = vec![[50.0, 50.0]];
        let mut to: Vec<[f64; 2]> = vec![[50.0, 50.0]];
        for _ in 0..m {
            let a = [rng.gen_range(0.0..100.0), rng.gen_range(0.0..100.0)];
            let b = [
                a[0] + rng.gen_range(-5.0..5.0),
                a[1] + rng.gen_range(-5.0..5.0),
            ];
            from.extend([b, a]);
            to.extend([a, b]);
        }
        let (f2, t2) = (from.clone(), to.clone());
        let exact = move |u: usize, v: usize| {
            let (p, q) = (f2[u], t2[v]);
            let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
            let d = (dx * dx + dy * dy).sqrt() as f32 as f64;
            if (u * 31 + v * 17).is_multiple_of(7) {
                d * detour
            } else {
                d
            }
        };
        let cluster = |u: usize| if u == 0 { 0 } else { 1 + (u - 1) / 2 };
        let mut arcs = Vec::new();
        for (u, p) in from.iter().enumerate() {
            let mut near: Vec<(f64, usize)> = (0..n)
                .filter(|&v| cluster(v) != cluster(u))
                .map(|v| {
                    let q = to[v];
                    ((p[0] - q[0]).hypot(p[1] - q[1]), v)
                })
                .collect();
            near.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for &(_, v) in near.iter().take(k) {
                arcs.push((u, v, exact(u, v)));
            }
        }
        let mut clusters = vec![vec![0]];
        clusters.extend((0..m).map(|i| vec![1 + 2 * i, 2 + 2 * i]));
        let costs = SparseCosts::new(from, to, vec![], arcs).unwrap();
        (
            GtspInstance::new_sparse(format!("sweeps{seed}"), n, clusters, costs).unwrap(),
            exact,
        )
    }

    /// Exact optimum by enumerating every cluster order (cluster 0 first) and choosing
    /// nodes by brute force.
    pub fn brute_force(inst: &GtspInstance) -> f64 {
        let m = inst.clusters.len();
        let mut rest: Vec<usize> = (1..m).collect();
        let mut best = f64::INFINITY;
        permute(&mut rest, 0, &mut |perm| {
            let mut order = vec![0];
            order.extend_from_slice(perm);
            best = best.min(brute_nodes(inst, &order));
        });
        best
    }

    /// Cheapest node choice for a fixed order, by enumerating all combinations.
    pub fn brute_nodes(inst: &GtspInstance, order: &[usize]) -> f64 {
        let mut idx = vec![0usize; order.len()];
        let mut best = f64::INFINITY;
        loop {
            let nodes: Vec<usize> = order
                .iter()
                .zip(&idx)
                .map(|(&c, &i)| inst.clusters[c][i])
                .collect();
            best = best.min(inst.tour_cost(&nodes));
            let mut k = 0;
            loop {
                if k == order.len() {
                    return best;
                }
                idx[k] += 1;
                if idx[k] < inst.clusters[order[k]].len() {
                    break;
                }
                idx[k] = 0;
                k += 1;
            }
        }
    }

    fn permute(v: &mut [usize], k: usize, f: &mut impl FnMut(&[usize])) {
        if k == v.len() {
            f(v);
            return;
        }
        for i in k..v.len() {
            v.swap(k, i);
            permute(v, k + 1, f);
            v.swap(k, i);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validate_rejects_bad_instances() {
        let ok = || GtspInstance {
            name: "x".into(),
            n: 3,
            clusters: vec![vec![0], vec![1, 2]],
            dist: vec![0.0; 9],
            sparse: None,
        };
        assert!(ok().validate().is_ok());
        let mut i = ok();
        i.dist.pop();
        assert!(matches!(i.validate(), Err(GtspError::MatrixSize { .. })));
        let mut i = ok();
        i.clusters[1].push(0);
        assert_eq!(
            i.validate(),
            Err(GtspError::NodeInTwoClusters {
                node: 0,
                first: 0,
                second: 1
            })
        );
        let mut i = ok();
        i.clusters.push(vec![]);
        assert_eq!(i.validate(), Err(GtspError::EmptyCluster { cluster: 2 }));
        let mut i = ok();
        i.clusters[0].push(7);
        assert!(matches!(
            i.validate(),
            Err(GtspError::NodeOutOfRange { node: 7, .. })
        ));
        let mut i = ok();
        i.dist[5] = f64::NAN;
        assert_eq!(i.validate(), Err(GtspError::NanCost { from: 1, to: 2 }));
    }

    /// A sparse instance that lists every arc is the dense one: the solver finds the
    /// same tours on both (the representation changes nothing but memory).
    #[test]
    fn a_sparse_instance_with_every_arc_solves_as_the_dense_one() {
        for seed in 0..6 {
            let dense = test_support::random_instance(300 + seed, 25, 3, seed % 2 == 0);
            let n = dense.n;
            let arcs: Vec<(usize, usize, f64)> = (0..n)
                .flat_map(|u| (0..n).map(move |v| (u, v)))
                .map(|(u, v)| (u, v, dense.d(u, v)))
                .collect();
            let zero = vec![[0.0, 0.0]; n];
            let costs = SparseCosts::new(zero.clone(), zero, vec![], arcs).unwrap();
            let sparse = GtspInstance::new_sparse("s", n, dense.clusters.clone(), costs).unwrap();
            assert_eq!(sparse.is_symmetric(), dense.is_symmetric());
            let opts = SolveOptions {
                seed,
                iterations: 1500,
                ..SolveOptions::default()
            };
            let (a, b) = (solve(&dense, &opts), solve(&sparse, &opts));
            assert_eq!(a, b, "seed {seed}");
        }
    }

    #[test]
    fn check_tour_finds_missing_and_repeated_clusters() {
        let inst = GtspInstance::new("x", 3, vec![vec![0], vec![1, 2]], vec![1.0; 9]).unwrap();
        assert!(inst.check_tour(&[0, 2]).is_ok());
        assert_eq!(
            inst.check_tour(&[1, 2]),
            Err(GtspError::TourClusterTwice { cluster: 1 })
        );
        assert!(matches!(
            inst.check_tour(&[0]),
            Err(GtspError::TourLength { .. })
        ));
        assert_eq!(inst.tour_cost(&[0, 2]), 2.0);
    }
}
