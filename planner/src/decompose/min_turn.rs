//! Minimum-turn decomposition (Bochkarev & Smith, IEEE CASE 2016; the paper's §3.2.1):
//! start from the convex decomposition and re-optimise the cuts while the cost
//! Σ a*(P_i) — the sum of the cells' minimum generalized widths, eq. (4) — decreases.
//!
//! # Moves
//! Every cut of the convex decomposition, and every cut made here, ends at a reflex vertex
//! v of the workspace (exterior or hole). For each such v, two moves are tried:
//! 1. *Fan*: merge all cells having v as a vertex into one cell Q (v is reflex in Q), and
//!    re-cut Q by the best single cut from v, or keep Q whole.
//! 2. *Pair*: for each cut at v, merge just the two cells it separates into Q and re-cut Q
//!    by the best single cut from v (which may keep that cut, move it, or drop it).
//!
//! A move is kept only when it lowers the cost of the cells it touches by more than a
//! tolerance (1e-9 of the workspace size); otherwise the cells stay as they were.
//!
//! # Candidate cuts from v in Q
//! Directions are restricted to the part of v's cone of bisection inside Q: between the
//! backward extensions of v's two edges (for a reflex v), so that both new angles at v are
//! at most 180°. A cut from v in direction u ends where the ray first meets Q's boundary.
//! Along a boundary edge, A(Q_l, θ_l) + A(Q_r, θ_r) is piecewise linear in the cut's end
//! with breakpoints at the edge's end points and where the cut is parallel to θ_l or θ_r;
//! the minimum-width directions come from the parts' edge directions. So the candidates
//! are the cuts from v
//! - towards every vertex of Q (the visible part of each edge starts or ends there),
//! - along the two backward extensions of v's edges (the cone's sides),
//! - parallel to each edge of Q (the "transition points", where the cut adds no width).
//!
//! Each candidate is scored by a*(Q_l) + a*(Q_r), both minimised over all directions.
//!
//! # Starts
//! The convex decomposition, as the paper does; with obstacles also the boustrophedon
//! split in the whole workspace's best direction (cuts along the sweep lines from each
//! obstacle's extreme vertices), whose Σ a* never exceeds the whole workspace's width. Both
//! are re-optimised and the lower Σ a* is kept.
//!
//! # Stopping rule
//! Passes over all reflex vertices repeat until a pass keeps no move (or after
//! [`MinTurn::max_passes`]). Each kept move lowers Σ a* by more than the tolerance, and
//! Σ a* is bounded below, so this terminates.
//!
//! # Never worse than the baselines
//! Σ a* is a proxy for the number of sweeps. The result is compared, in sweeps, with
//! `none`, `greedy-convex` and the whole free water in its single direction with the
//! fewest sweeps ([`BestDirection`], Fields2Cover's objective) on the same workspace, and
//! the cells with the fewest sweeps are returned (ties keep the minimum-turn cells, then
//! that order), so `min-turn` never needs more sweeps than any of them;
//! [`Decomposer::decompose_explained`] says which won (plan.json `decomposition_winner`).

use super::best_direction::BestDirection;
use super::greedy_convex::{cells_of, convex_subdivision};
use super::none::NoDecomposition;
use super::subdivision::{Subdivision, ray_hit, turn};
use super::{DecomposeError, Decomposer};
use crate::sweep::{ParallelSweeps, SweepGenerator};
use crate::types::{Cell, Workspace};
use crate::width::min_width;
use geo::{Coord, LineString, Polygon};
use std::f64::consts::PI;

/// Bochkarev & Smith's minimum-turn decomposition.
#[derive(Debug, Clone, Copy)]
pub struct MinTurn {
    /// Upper bound on re-optimisation passes over the reflex vertices.
    pub max_passes: usize,
}

impl Default for MinTurn {
    fn default() -> Self {
        Self { max_passes: 20 }
    }
}

impl Decomposer for MinTurn {
    fn name(&self) -> &'static str {
        "min-turn"
    }

    fn decompose(&self, ws: &Workspace) -> Result<Vec<Cell>, DecomposeError> {
        Ok(self.decompose_explained(ws)?.0)
    }

    fn decompose_explained(
        &self,
        ws: &Workspace,
    ) -> Result<(Vec<Cell>, &'static str), DecomposeError> {
        let mut sub = convex_subdivision(ws)?;
        let convex = cells_of(&sub);
        let mut passes = reoptimise(&mut sub, self.max_passes);
        let whole = NoDecomposition.decompose(ws)?;
        // Second start for workspaces with obstacles: the boustrophedon split in the whole
        // workspace's best direction (Σ a* ≤ the whole's width from the start).
        if !ws.polygon.interiors().is_empty() {
            match Subdivision::boustrophedon(&ws.polygon, whole[0].sweep_dir_rad) {
                Ok(mut b) => {
                    let p = reoptimise(&mut b, self.max_passes);
                    if cost_of(&b) < cost_of(&sub) {
                        (sub, passes) = (b, p);
                    }
                }
                Err(e) => tracing::debug!(workspace = %ws.name, "no boustrophedon start: {e}"),
            }
        }
        let optimised = cells_of(&sub);
        let count = |cells: &[Cell]| ParallelSweeps.sweeps(ws, cells).len();
        let cost = |cells: &[Cell]| cells.iter().map(|c| c.min_width_m).sum::<f64>();
        let (n_opt, n_convex, n_whole) = (count(&optimised), count(&convex), count(&whole));
        let (single, n_single) = BestDirection::default().best_cell(ws);
        tracing::debug!(
            workspace = %ws.name,
            passes,
            cost_convex = cost(&convex),
            cost_min_turn = cost(&optimised),
            sweeps_min_turn = n_opt,
            sweeps_convex = n_convex,
            sweeps_none = n_whole,
            sweeps_best_direction = n_single,
            "min-turn re-optimisation"
        );
        let mut best = (n_opt, optimised, "min-turn");
        for (n, cells, name) in [
            (n_convex, convex, "greedy-convex"),
            (n_whole, whole, "none"),
            (n_single, vec![single], "best-direction"),
        ] {
            if n < best.0 {
                best = (n, cells, name);
            }
        }
        Ok((best.1, best.2))
    }
}

fn cost_of(sub: &Subdivision) -> f64 {
    sub.alive().map(|(_, c)| min_width(&sub.polygon(c)).0).sum()
}

/// Where a cut from v ends on Q's boundary (indices into Q's cycle).
#[derive(Debug, Clone, Copy)]
enum CutEnd {
    Vertex(usize),
    /// Inside edge q[k] → q[k + 1], at the point.
    Edge(usize, Coord<f64>),
}

/// Runs passes of fan and pair moves; returns the number of passes made.
fn reoptimise(sub: &mut Subdivision, max_passes: usize) -> usize {
    let eps = 1e-9 * sub.scale;
    let mut widths: Vec<f64> = sub
        .cells
        .iter()
        .map(|c| c.as_ref().map_or(0.0, |c| min_width(&sub.polygon(c)).0))
        .collect();
    let reflex = sub.reflex.clone();
    for pass in 1..=max_passes {
        let mut improved = false;
        for &v in &reflex {
            let fan = cells_at(sub, v);
            if try_recut(sub, &mut widths, &fan, v, eps) {
                improved = true;
            }
            // Pair moves over the cuts at v; restart the scan after each kept move.
            'pairs: loop {
                let fan = cells_at(sub, v);
                for (i, &a) in fan.iter().enumerate() {
                    for &b in &fan[i + 1..] {
                        if shares_edge_at(sub, a, b, v)
                            && try_recut(sub, &mut widths, &[a, b], v, eps)
                        {
                            improved = true;
                            continue 'pairs;
                        }
                    }
                }
                break;
            }
        }
        if !improved {
            return pass;
        }
    }
    max_passes
}

fn cells_at(sub: &Subdivision, v: usize) -> Vec<usize> {
    sub.alive()
        .filter(|(_, c)| c.contains(&v))
        .map(|(id, _)| id)
        .collect()
}

/// True when cells a and b share an edge incident to v.
fn shares_edge_at(sub: &Subdivision, a: usize, b: usize, v: usize) -> bool {
    let (Some(ca), Some(cb)) = (&sub.cells[a], &sub.cells[b]) else {
        return false;
    };
    let n = ca.len();
    let Some(i) = ca.iter().position(|&x| x == v) else {
        return false;
    };
    let nbrs = [ca[(i + 1) % n], ca[(i + n - 1) % n]];
    let m = cb.len();
    cb.iter().enumerate().any(|(j, &x)| {
        x == v && (nbrs.contains(&cb[(j + 1) % m]) || nbrs.contains(&cb[(j + m - 1) % m]))
    })
}

/// Merges `group` into Q and replaces it by the best of: Q whole, or Q cut once from v;
/// only if that lowers the group's Σ a* by more than `eps`. Returns whether it did.
fn try_recut(
    sub: &mut Subdivision,
    widths: &mut Vec<f64>,
    group: &[usize],
    v: usize,
    eps: f64,
) -> bool {
    if group.is_empty() {
        return false;
    }
    let before: f64 = group.iter().map(|&g| widths[g]).sum();
    let Some(q) = sub.merged_cycle(group) else {
        return false;
    };
    let Some(i) = q.iter().position(|&x| x == v) else {
        return false;
    };
    if q.iter().filter(|&&x| x == v).count() != 1 {
        return false;
    }
    let q_width = if group.len() == 1 {
        before
    } else {
        min_width(&sub.polygon(&q)).0
    };
    let mut best: (f64, Option<(CutEnd, f64, f64)>) = (q_width, None);
    for end in candidate_cuts(sub, &q, i) {
        let (p1, p2) = split_coords(sub, &q, i, end);
        if signed_area(&p1) <= 0.0 || signed_area(&p2) <= 0.0 {
            continue;
        }
        let a1 = min_width(&ring_polygon(&p1)).0;
        let a2 = min_width(&ring_polygon(&p2)).0;
        if a1 + a2 < best.0 - eps {
            best = (a1 + a2, Some((end, a1, a2)));
        }
    }
    if best.0 >= before - eps {
        return false;
    }
    match best.1 {
        None => {
            let id = sub.replace(group, vec![q])[0];
            set_width(widths, id, best.0);
        }
        Some((end, a1, a2)) => {
            let (c1, c2) = split_ids(sub, &q, i, end);
            let ids = sub.replace(group, vec![c1, c2]);
            set_width(widths, ids[0], a1);
            set_width(widths, ids[1], a2);
        }
    }
    true
}

fn set_width(widths: &mut Vec<f64>, id: usize, w: f64) {
    if widths.len() <= id {
        widths.resize(id + 1, 0.0);
    }
    widths[id] = w;
}

/// The finite candidate set described in the module documentation.
fn candidate_cuts(sub: &Subdivision, q: &[usize], i: usize) -> Vec<CutEnd> {
    let n = q.len();
    let pts = &sub.pts;
    let v = pts[q[i]];
    let a = pts[q[(i + n - 1) % n]];
    let b = pts[q[(i + 1) % n]];
    let ang = |p: Coord<f64>| (p.y - v.y).atan2(p.x - v.x);
    let base = ang(b);
    // Interior angle at v, from the outgoing edge counter-clockwise to the incoming one.
    let alpha = (ang(a) - base).rem_euclid(2.0 * PI);
    let tiny = 1e-9;
    let (lo, hi) = ((alpha - PI).max(tiny), PI.min(alpha - tiny));
    if lo > hi {
        return Vec::new();
    }
    let mut dirs: Vec<f64> = vec![base + lo, base + hi];
    for (j, &w) in q.iter().enumerate() {
        if j != i {
            dirs.push(ang(pts[w]));
        }
        let (p, r) = (pts[w], pts[q[(j + 1) % n]]);
        let t = (r.y - p.y).atan2(r.x - p.x);
        dirs.push(t);
        dirs.push(t + PI);
    }
    let mut offs: Vec<f64> = dirs
        .into_iter()
        .map(|t| (t - base).rem_euclid(2.0 * PI))
        .filter(|&o| o >= lo - 1e-12 && o <= hi + 1e-12)
        .map(|o| o.clamp(lo, hi))
        .collect();
    offs.sort_by(f64::total_cmp);
    offs.dedup_by(|x, y| (*x - *y).abs() < 1e-12);
    let mut ends = Vec::new();
    for o in offs {
        let (s, c) = (base + o).sin_cos();
        if let Some(end) = ray_cast(sub, q, i, Coord { x: c, y: s }) {
            ends.push(end);
        }
    }
    ends
}

/// First point where the ray from q[i] along `dir` meets Q's boundary (edges at q[i]
/// excluded). Hits within 1e-9 of the workspace size from a vertex snap to it; a hit on a
/// neighbour of q[i] (a cut along an edge) is no cut.
fn ray_cast(sub: &Subdivision, q: &[usize], i: usize, dir: Coord<f64>) -> Option<CutEnd> {
    let n = q.len();
    let pts = &sub.pts;
    let o = pts[q[i]];
    let snap = 1e-9 * sub.scale;
    let mut best: Option<(f64, CutEnd)> = None;
    for k in 0..n {
        let k1 = (k + 1) % n;
        if k == i || k1 == i {
            continue;
        }
        let (p, r) = (pts[q[k]], pts[q[k1]]);
        let Some((t, s, len)) = ray_hit(o, dir, p, r, snap) else {
            continue;
        };
        if best.as_ref().is_some_and(|(bt, _)| *bt <= t) {
            continue;
        }
        let end = if s * len <= snap {
            CutEnd::Vertex(k)
        } else if (1.0 - s) * len <= snap {
            CutEnd::Vertex(k1)
        } else {
            CutEnd::Edge(
                k,
                Coord {
                    x: p.x + s * (r.x - p.x),
                    y: p.y + s * (r.y - p.y),
                },
            )
        };
        best = Some((t, end));
    }
    match best?.1 {
        CutEnd::Vertex(j) if j == (i + 1) % n || j == (i + n - 1) % n => None,
        end => Some(end),
    }
}

/// Cycle indices from `from` to `to` inclusive, going forward.
fn walk(n: usize, from: usize, to: usize) -> impl Iterator<Item = usize> {
    let len = (to + n - from) % n + 1;
    (0..len).map(move |d| (from + d) % n)
}

fn split_coords(
    sub: &Subdivision,
    q: &[usize],
    i: usize,
    end: CutEnd,
) -> (Vec<Coord<f64>>, Vec<Coord<f64>>) {
    let n = q.len();
    let c = |j: usize| sub.pts[q[j]];
    match end {
        CutEnd::Vertex(j) => (
            walk(n, i, j).map(c).collect(),
            walk(n, j, i).map(c).collect(),
        ),
        CutEnd::Edge(k, p) => {
            let mut p1: Vec<_> = walk(n, i, k).map(c).collect();
            p1.push(p);
            let mut p2 = vec![p];
            p2.extend(walk(n, (k + 1) % n, i).map(c));
            (p1, p2)
        }
    }
}

/// The two cells of a cut as vertex-id cycles; a new end point joins the vertex pool and
/// every cell using the edge it lies on.
fn split_ids(
    sub: &mut Subdivision,
    q: &[usize],
    i: usize,
    end: CutEnd,
) -> (Vec<usize>, Vec<usize>) {
    let n = q.len();
    match end {
        CutEnd::Vertex(j) => (
            walk(n, i, j).map(|x| q[x]).collect(),
            walk(n, j, i).map(|x| q[x]).collect(),
        ),
        CutEnd::Edge(k, p) => {
            sub.pts.push(p);
            let pid = sub.pts.len() - 1;
            sub.insert_on_edge(q[k], q[(k + 1) % n], pid);
            let mut c1: Vec<usize> = walk(n, i, k).map(|x| q[x]).collect();
            c1.push(pid);
            let mut c2 = vec![pid];
            c2.extend(walk(n, (k + 1) % n, i).map(|x| q[x]));
            (c1, c2)
        }
    }
}

fn ring_polygon(pts: &[Coord<f64>]) -> Polygon<f64> {
    Polygon::new(LineString::from(pts.to_vec()), vec![])
}

fn signed_area(pts: &[Coord<f64>]) -> f64 {
    let n = pts.len();
    if n < 3 {
        return 0.0;
    }
    let a: f64 = (0..n)
        .map(|i| {
            let (p, q) = (pts[i], pts[(i + 1) % n]);
            p.x * q.y - q.x * p.y
        })
        .sum();
    // Also reject parts that fold back on themselves at v (both angles must stay ≤ 180°).
    if (0..n).any(|i| {
        let (a, b, c) = (pts[(i + n - 1) % n], pts[i], pts[(i + 1) % n]);
        a == b
            || b == c
            || (turn(a, b, c) == 0.0 && (c.x - b.x) * (b.x - a.x) + (c.y - b.y) * (b.y - a.y) < 0.0)
    }) {
        return 0.0;
    }
    0.5 * a
}

#[cfg(test)]
mod tests {
    use super::super::{DecompositionKind, checks, decompose};
    use super::*;

    fn sweeps(ws: &Workspace, kind: DecompositionKind) -> usize {
        decompose(ws, kind).expect("decompose").sweeps.len()
    }

    #[test]
    fn min_turn_passes_the_shared_checks_and_never_needs_more_sweeps() {
        for ws in checks::test_workspaces(12, 23) {
            let d = decompose(&ws, DecompositionKind::MinTurn).expect("decompose");
            checks::check_all(&ws, &d);
            checks::check_coverage(&ws, &d, 1.0);
            let n = d.sweeps.len();
            assert!(n <= sweeps(&ws, DecompositionKind::None), "{}", ws.name);
            assert!(
                n <= sweeps(&ws, DecompositionKind::GreedyConvex),
                "{}",
                ws.name
            );
        }
    }

    #[test]
    fn re_optimisation_never_raises_the_cost_and_keeps_a_partition() {
        for ws in checks::test_workspaces(12, 24) {
            let mut sub = convex_subdivision(&ws).unwrap();
            let before = cost(&sub);
            reoptimise(&mut sub, 20);
            let after = cost(&sub);
            assert!(after <= before + 1e-9, "{}: {before} → {after}", ws.name);
            checks::check_partition(&ws, &cells_of(&sub));
        }
    }

    fn cost(s: &Subdivision) -> f64 {
        s.alive().map(|(_, c)| min_width(&s.polygon(c)).0).sum()
    }

    #[test]
    fn seed_workspaces_pass_the_checks_and_min_turn_saves_sweeps_on_fig5() {
        for name in checks::SEEDS {
            let ws = checks::seed_workspace(name);
            let mut counts = Vec::new();
            for kind in [
                DecompositionKind::None,
                DecompositionKind::GreedyConvex,
                DecompositionKind::MinTurn,
            ] {
                let d = decompose(&ws, kind).expect("decompose");
                checks::check_all(&ws, &d);
                checks::check_coverage(&ws, &d, if d.cells.len() == 1 { 0.5 } else { 1.0 });
                counts.push(d.sweeps.len());
            }
            assert!(
                counts[2] <= counts[0] && counts[2] <= counts[1],
                "{name}: {counts:?}"
            );
            if name == "fig5" {
                // The paper's Fig. 5 story: decomposing saves sweeps over sweeping it whole.
                assert!(counts[2] < counts[0], "fig5: {counts:?}");
            }
        }
    }

    #[test]
    fn re_optimisation_merges_the_notched_fig8_left_back_to_fewer_wider_cells() {
        // Its convex pieces fan out from one vertex and sum to far more width than the
        // whole polygon: re-optimisation must find that out.
        let ws = checks::seed_workspace("fig8-left");
        let mut sub = convex_subdivision(&ws).unwrap();
        let before = cost(&sub);
        reoptimise(&mut sub, 20);
        let after = cost(&sub);
        let (whole, _) = min_width(&ws.polygon);
        assert!(after < before - 10.0, "{before} → {after}");
        assert!(after <= whole + 1e-9, "{after} vs whole {whole}");
    }
}
