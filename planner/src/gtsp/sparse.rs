//! Sparse arc costs for survey-scale GTSP instances: a candidate set of known arcs per
//! node (the transitions between near sweep ends, as LKH/GLKH's candidate lists of the
//! k nearest), and for every other arc a lower bound from the nodes' positions.
//!
//! A dense `n × n` matrix of a 4 km² survey (4,200 sweeps, 8,300 nodes) is 560 MB, and the
//! solver's neighbour lists built from it another 140 MB; at 10 km² it would be 2 GB. The
//! tour's moves look only at each cluster's nearest clusters, so almost none of those arcs
//! is ever asked for, and those that are (a far jump the search tries) get a lower bound:
//! the straight-line distance from where the arc leaves `u` to where it enters `v`. A
//! bound never overstates a cost, so [`super::lazy`] makes exact those a tour uses and
//! re-solves, as it did with the dense matrix of bounds.
//!
//! # Memory
//! `O(n · k)` for the candidate arcs (k ≈ 30 at survey scale) plus two points per node:
//! 9 MB at 4 km² instead of 700 MB.

use super::FORBIDDEN;

/// The arc costs of a sparse instance: known arcs by row, lower bounds for the rest.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseCosts {
    /// Known arcs out of each node, `(to, cost)` sorted by `to`.
    rows: Vec<Vec<(u32, f64)>>,
    /// Where each node's arcs leave from (its exit), metres.
    from: Vec<[f64; 2]>,
    /// Where each node's arcs arrive (its entry), metres.
    to: Vec<[f64; 2]>,
    /// Nodes whose arcs not listed in their row are [`FORBIDDEN`] rather than bounds
    /// (the end node of an open path: only its arc back to the start is allowed).
    closed: Vec<bool>,
}

/// What is wrong with a sparse cost set.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SparseError {
    #[error("sparse costs for {n} nodes need {n} exits and entries, got {from} and {to}")]
    Points { n: usize, from: usize, to: usize },
    #[error("sparse arc {from} → {to} names a node beyond the {n} nodes")]
    NodeOutOfRange { from: usize, to: usize, n: usize },
    #[error("sparse arc {from} → {to} is NaN")]
    NanCost { from: usize, to: usize },
    #[error("node {node}'s exit or entry is not finite")]
    NonFinitePoint { node: usize },
}

impl SparseCosts {
    /// Costs of `n = from.len()` nodes: `arcs` are the known ones `(from, to, cost)` (a
    /// repeated arc keeps its last cost); every other arc `u → v` costs at least the
    /// distance from `from[u]` to `to[v]` and is treated as that bound, except out of
    /// `closed` nodes, where it is forbidden.
    pub fn new(
        from: Vec<[f64; 2]>,
        to: Vec<[f64; 2]>,
        closed: Vec<usize>,
        arcs: impl IntoIterator<Item = (usize, usize, f64)>,
    ) -> Result<Self, SparseError> {
        let n = from.len();
        if to.len() != n {
            return Err(SparseError::Points {
                n,
                from: from.len(),
                to: to.len(),
            });
        }
        if let Some(node) = (0..n).find(|&u| {
            !(from[u].iter().all(|c| c.is_finite()) && to[u].iter().all(|c| c.is_finite()))
        }) {
            return Err(SparseError::NonFinitePoint { node });
        }
        let mut rows: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
        for (a, b, c) in arcs {
            if a >= n || b >= n {
                return Err(SparseError::NodeOutOfRange { from: a, to: b, n });
            }
            if c.is_nan() {
                return Err(SparseError::NanCost { from: a, to: b });
            }
            rows[a].push((b as u32, c));
        }
        for r in &mut rows {
            // Stable sort, then keep the last of equal targets.
            r.sort_by_key(|&(b, _)| b);
            let mut out: Vec<(u32, f64)> = Vec::with_capacity(r.len());
            for &(b, c) in r.iter() {
                match out.last_mut() {
                    Some(last) if last.0 == b => last.1 = c,
                    _ => out.push((b, c)),
                }
            }
            out.shrink_to_fit();
            *r = out;
        }
        let mut is_closed = vec![false; n];
        for u in closed {
            if u >= n {
                return Err(SparseError::NodeOutOfRange { from: u, to: u, n });
            }
            is_closed[u] = true;
        }
        Ok(Self {
            rows,
            from,
            to,
            closed: is_closed,
        })
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True when there are no nodes.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// The known cost of `a → b`, if listed.
    #[inline]
    pub fn known(&self, a: usize, b: usize) -> Option<f64> {
        let r = &self.rows[a];
        r.binary_search_by_key(&(b as u32), |&(t, _)| t)
            .ok()
            .map(|i| r[i].1)
    }

    /// The cost of `a → b`: known, else the bound (or [`FORBIDDEN`] out of a closed node).
    #[inline]
    pub fn cost(&self, a: usize, b: usize) -> f64 {
        match self.known(a, b) {
            Some(c) => c,
            None if self.closed[a] => FORBIDDEN,
            None => self.bound(a, b),
        }
    }

    /// The straight-line lower bound of `a → b`, metres, rounded through `f32` as the
    /// transition tables store their costs (`√(dx² + dy²)`: the search asks for bounds
    /// millions of times, and `hypot`'s overflow care costs five times as much; the two
    /// differ by at most one rounding step, which the lazy loop's exact costs absorb).
    #[inline]
    pub fn bound(&self, a: usize, b: usize) -> f64 {
        let (p, q) = (self.from[a], self.to[b]);
        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
        (dx * dx + dy * dy).sqrt() as f32 as f64
    }

    /// True when `a → b` holds only a lower bound (not listed, and `a` not closed).
    #[inline]
    pub fn is_bound(&self, a: usize, b: usize) -> bool {
        !self.closed[a] && self.known(a, b).is_none()
    }

    /// Lists `a → b` with cost `c` (replacing a bound or a known cost).
    pub fn set(&mut self, a: usize, b: usize, c: f64) {
        let r = &mut self.rows[a];
        match r.binary_search_by_key(&(b as u32), |&(t, _)| t) {
            Ok(i) => r[i].1 = c,
            Err(i) => r.insert(i, (b as u32, c)),
        }
    }

    /// The known arcs out of `a`, `(to, cost)` sorted by `to`.
    pub fn row(&self, a: usize) -> &[(u32, f64)] {
        &self.rows[a]
    }

    /// Number of known arcs.
    pub fn num_known(&self) -> usize {
        self.rows.iter().map(Vec::len).sum()
    }

    /// True when every cost equals its reverse: the known arcs pair up and the bounds are
    /// symmetric (every node enters where it leaves, none closed).
    pub fn is_symmetric(&self) -> bool {
        let n = self.len();
        (0..n).all(|u| self.from[u] == self.to[u] && !self.closed[u])
            && (0..n).all(|u| {
                self.rows[u]
                    .iter()
                    .all(|&(v, c)| self.cost(v as usize, u) == c)
            })
    }

    /// Heap memory held, bytes (for benchmarks and logs).
    pub fn memory_bytes(&self) -> usize {
        self.rows
            .iter()
            .map(|r| r.capacity() * std::mem::size_of::<(u32, f64)>())
            .sum::<usize>()
            + self.rows.capacity() * std::mem::size_of::<Vec<(u32, f64)>>()
            + 2 * self.from.capacity() * std::mem::size_of::<[f64; 2]>()
            + self.closed.capacity()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pts(v: &[(f64, f64)]) -> Vec<[f64; 2]> {
        v.iter().map(|&(x, y)| [x, y]).collect()
    }

    #[test]
    fn known_arcs_override_bounds_and_closed_rows_forbid() {
        let from = pts(&[(0.0, 0.0), (3.0, 0.0), (0.0, 4.0)]);
        let to = from.clone();
        let mut s =
            SparseCosts::new(from, to, vec![2], [(0, 1, 7.0), (2, 0, 0.0), (0, 1, 5.0)]).unwrap();
        assert_eq!(s.cost(0, 1), 5.0, "the last of a repeated arc");
        assert!(!s.is_bound(0, 1));
        assert_eq!(s.cost(1, 2), 5.0, "3-4-5 bound");
        assert!(s.is_bound(1, 2));
        assert_eq!(s.cost(2, 0), 0.0);
        assert_eq!(s.cost(2, 1), FORBIDDEN);
        assert!(!s.is_bound(2, 1));
        s.set(1, 2, 9.0);
        assert_eq!(s.cost(1, 2), 9.0);
        assert!(!s.is_bound(1, 2));
        assert_eq!(s.num_known(), 3);
        assert!(!s.is_symmetric());
    }

    #[test]
    fn bad_input_is_named() {
        let p = pts(&[(0.0, 0.0), (1.0, 0.0)]);
        assert_eq!(
            SparseCosts::new(p.clone(), p.clone(), vec![], [(0, 2, 1.0)]).unwrap_err(),
            SparseError::NodeOutOfRange {
                from: 0,
                to: 2,
                n: 2
            }
        );
        assert_eq!(
            SparseCosts::new(p.clone(), p.clone(), vec![], [(1, 0, f64::NAN)]).unwrap_err(),
            SparseError::NanCost { from: 1, to: 0 }
        );
        assert!(matches!(
            SparseCosts::new(p.clone(), p[..1].to_vec(), vec![], []),
            Err(SparseError::Points { .. })
        ));
        let bad = pts(&[(0.0, f64::INFINITY), (1.0, 0.0)]);
        assert_eq!(
            SparseCosts::new(bad, p, vec![], []).unwrap_err(),
            SparseError::NonFinitePoint { node: 0 }
        );
    }
}
