//! Cluster optimisation: for a fixed cyclic order of clusters, the cheapest choice of one
//! node per cluster, exactly, by a layered shortest path (Fischetti et al. 1997; the final
//! step of GLNS and of Gutin & Karapetyan's memetic algorithm).
//!
//! The cycle is cut at its smallest cluster (the root); for every root node the shortest
//! path through the layers back to that same node is found. Cost:
//! `O(|root| · Σ |C_i| |C_{i+1}|)`, so clusters of one or two nodes are cheap.

use super::GtspInstance;

/// Cheapest nodes for the cyclic cluster `order`: returns the node of each `order[i]`
/// (same indexing) and the closed tour's cost.
pub fn optimise_nodes(inst: &GtspInstance, order: &[usize]) -> (Vec<usize>, f64) {
    let m = order.len();
    assert!(m > 0, "optimise_nodes: empty order");
    if m == 1 {
        let (v, c) = inst.clusters[order[0]]
            .iter()
            .map(|&v| (v, inst.d(v, v)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .expect("non-empty cluster");
        return (vec![v], c);
    }
    // Rotate so the smallest cluster comes first.
    let root = (0..m)
        .min_by_key(|&i| inst.clusters[order[i]].len())
        .expect("m > 0");
    let layer = |k: usize| &inst.clusters[order[(root + k) % m]];
    // Offsets of each layer's nodes in the flat parent table.
    let mut offset = Vec::with_capacity(m + 1);
    offset.push(0);
    for k in 0..m {
        offset.push(offset[k] + layer(k).len());
    }
    let mut parent = vec![0u32; offset[m]];
    let mut best_parent = parent.clone();
    let mut best = (f64::INFINITY, 0usize);
    let mut prev: Vec<f64> = Vec::new();
    let mut cur: Vec<f64> = Vec::new();
    for (si, &s) in layer(0).iter().enumerate() {
        prev.clear();
        prev.push(0.0);
        let mut prev_nodes: &[usize] = std::slice::from_ref(&layer(0)[si]);
        for k in 1..m {
            let nodes = layer(k);
            cur.clear();
            for (wi, &w) in nodes.iter().enumerate() {
                let mut bc = f64::INFINITY;
                let mut bp = 0u32;
                for (ui, &u) in prev_nodes.iter().enumerate() {
                    let c = prev[ui] + inst.d(u, w);
                    if c < bc {
                        bc = c;
                        bp = ui as u32;
                    }
                }
                cur.push(bc);
                parent[offset[k] + wi] = bp;
            }
            std::mem::swap(&mut prev, &mut cur);
            prev_nodes = nodes;
        }
        let (mut bc, mut bl) = (f64::INFINITY, 0usize);
        for (ui, &u) in prev_nodes.iter().enumerate() {
            let c = prev[ui] + inst.d(u, s);
            if c < bc {
                bc = c;
                bl = ui;
            }
        }
        if bc < best.0 {
            best = (bc, bl);
            best_parent[offset[1]..].copy_from_slice(&parent[offset[1]..]);
            best_parent[0] = si as u32;
        }
    }
    // Walk the parents back from the last layer.
    let mut nodes = vec![0usize; m];
    let mut idx = best.1;
    for k in (1..m).rev() {
        nodes[(root + k) % m] = layer(k)[idx];
        idx = if k > 1 {
            best_parent[offset[k] + idx] as usize
        } else {
            0
        };
    }
    nodes[root] = layer(0)[best_parent[0] as usize];
    (nodes, best.0)
}

/// Cheapest nodes for the `len` positions of the closed tour `tour` from `lo` on (indices
/// mod the tour's length), the nodes before and after them kept: a shortest path through
/// their clusters' layers between two fixed nodes, `O(Σ |C_i| |C_{i+1}|)` over the window
/// only. Returns the window's nodes and the change in tour cost when that is an
/// improvement. Needs `1 ≤ len ≤ tour.len() − 2`.
pub fn optimise_window(
    inst: &GtspInstance,
    owner: &[usize],
    tour: &[usize],
    lo: usize,
    len: usize,
) -> Option<(Vec<usize>, f64)> {
    let m = tour.len();
    assert!(
        len >= 1 && len + 2 <= m,
        "optimise_window: window {len} of {m}"
    );
    let at = |k: usize| tour[(lo + k) % m];
    let before = tour[(lo + m - 1) % m];
    let after = at(len);
    let layer = |k: usize| &inst.clusters[owner[at(k)]];
    // Cost of the window as it is.
    let mut now = inst.d(before, at(0)) + inst.d(at(len - 1), after);
    for k in 0..len - 1 {
        now += inst.d(at(k), at(k + 1));
    }
    let mut offset = Vec::with_capacity(len + 1);
    offset.push(0);
    for k in 0..len {
        offset.push(offset[k] + layer(k).len());
    }
    let mut parent = vec![0u32; offset[len]];
    let mut prev: Vec<f64> = layer(0).iter().map(|&w| inst.d(before, w)).collect();
    let mut cur: Vec<f64> = Vec::new();
    for k in 1..len {
        let (from, nodes) = (layer(k - 1), layer(k));
        cur.clear();
        for (wi, &w) in nodes.iter().enumerate() {
            let (mut bc, mut bp) = (f64::INFINITY, 0u32);
            for (ui, &u) in from.iter().enumerate() {
                let c = prev[ui] + inst.d(u, w);
                if c < bc {
                    bc = c;
                    bp = ui as u32;
                }
            }
            cur.push(bc);
            parent[offset[k] + wi] = bp;
        }
        std::mem::swap(&mut prev, &mut cur);
    }
    let last = layer(len - 1);
    let (mut best, mut idx) = (f64::INFINITY, 0usize);
    for (ui, &u) in last.iter().enumerate() {
        let c = prev[ui] + inst.d(u, after);
        if c < best {
            best = c;
            idx = ui;
        }
    }
    if best >= now - super::tol(now) {
        return None;
    }
    let mut nodes = vec![0usize; len];
    for k in (0..len).rev() {
        nodes[k] = layer(k)[idx];
        if k > 0 {
            idx = parent[offset[k] + idx] as usize;
        }
    }
    Some((nodes, best - now))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gtsp::test_support::{brute_nodes, random_instance};

    #[test]
    fn matches_brute_force_on_random_orders() {
        for seed in 0..40 {
            let asym = seed % 2 == 1;
            let inst = random_instance(seed, 2 + (seed as usize % 5), 4, asym);
            let m = inst.clusters.len();
            let mut order: Vec<usize> = (0..m).collect();
            order.rotate_left(seed as usize % m);
            order.reverse();
            let (nodes, cost) = optimise_nodes(&inst, &order);
            let want = brute_nodes(&inst, &order);
            assert!((cost - want).abs() < 1e-6, "seed {seed}: {cost} vs {want}");
            // The nodes returned realise the cost and follow the order.
            assert!((inst.tour_cost(&nodes) - cost).abs() < 1e-6);
            let owner = inst.cluster_of();
            for (i, &v) in nodes.iter().enumerate() {
                assert_eq!(owner[v], order[i]);
            }
        }
    }

    #[test]
    fn single_cluster_picks_cheapest_self_loop() {
        let inst = GtspInstance::new("one", 2, vec![vec![0, 1]], vec![5.0, 0.0, 0.0, 2.0]).unwrap();
        assert_eq!(optimise_nodes(&inst, &[0]), (vec![1], 2.0));
    }

    #[test]
    fn a_window_matches_brute_force_with_its_ends_fixed() {
        for seed in 0..30 {
            let inst = random_instance(200 + seed, 7, 3, seed % 2 == 0);
            let owner = inst.cluster_of();
            let m = inst.clusters.len();
            let tour: Vec<usize> = (0..m).map(|c| inst.clusters[c][0]).collect();
            let (lo, len) = (seed as usize % m, 1 + seed as usize % (m - 2));
            let got = optimise_window(&inst, &owner, &tour, lo, len);
            // Brute force over the window's node choices.
            let mut best = inst.tour_cost(&tour);
            let mut idx = vec![0usize; len];
            loop {
                let mut t = tour.clone();
                for k in 0..len {
                    let c = owner[tour[(lo + k) % m]];
                    t[(lo + k) % m] = inst.clusters[c][idx[k]];
                }
                best = best.min(inst.tour_cost(&t));
                let mut k = 0;
                while k < len {
                    idx[k] += 1;
                    if idx[k] < inst.clusters[owner[tour[(lo + k) % m]]].len() {
                        break;
                    }
                    idx[k] = 0;
                    k += 1;
                }
                if k == len {
                    break;
                }
            }
            let start = inst.tour_cost(&tour);
            match got {
                None => assert!(best >= start - 1e-6, "seed {seed}: missed {best} < {start}"),
                Some((nodes, delta)) => {
                    let mut t = tour.clone();
                    for (k, &v) in nodes.iter().enumerate() {
                        t[(lo + k) % m] = v;
                    }
                    assert!((inst.tour_cost(&t) - (start + delta)).abs() < 1e-6);
                    assert!((start + delta - best).abs() < 1e-6, "seed {seed}");
                }
            }
        }
    }
}
