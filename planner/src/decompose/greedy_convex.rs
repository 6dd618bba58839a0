//! Greedy convex decomposition: ear-cut triangulation (holes bridged by earcut), then
//! Hertel–Mehlhorn merging: repeatedly remove the diagonal whose two pieces form a convex
//! polygon, choosing greedily the merge that lowers Σ a* (the sum of minimum widths) most
//! (ties: the longest diagonal). Each cell is swept in its own best direction: the paper's
//! Fig. 9 first row and the starting point of [`min_turn`](super::min_turn).
//!
//! When no merge is left every remaining diagonal is essential (removing it would create a
//! reflex vertex), so the classic Hertel–Mehlhorn bound holds: at most four times the
//! minimum number of convex pieces. Merging two convex pieces that share an edge never
//! raises Σ a* (their projections overlap), so every step helps.

use super::subdivision::Subdivision;
use super::{DecomposeError, Decomposer, cell_from_polygon};
use crate::types::{Cell, Workspace};
use crate::width::min_width;
use std::collections::HashMap;

/// Convex cells by triangulation and Hertel–Mehlhorn merging.
#[derive(Debug, Clone, Copy, Default)]
pub struct GreedyConvex;

impl Decomposer for GreedyConvex {
    fn name(&self) -> &'static str {
        "greedy-convex"
    }

    fn decompose(&self, ws: &Workspace) -> Result<Vec<Cell>, DecomposeError> {
        let sub = convex_subdivision(ws)?;
        Ok(cells_of(&sub))
    }
}

/// The convex subdivision of a workspace.
pub(crate) fn convex_subdivision(ws: &Workspace) -> Result<Subdivision, DecomposeError> {
    let mut sub =
        Subdivision::triangulated(&ws.polygon).map_err(|detail| DecomposeError::Triangulation {
            name: ws.name.clone(),
            detail,
        })?;
    sub.absorb_slivers();
    hertel_mehlhorn(&mut sub);
    Ok(sub)
}

pub(crate) fn cells_of(sub: &Subdivision) -> Vec<Cell> {
    sub.alive()
        .map(|(_, c)| cell_from_polygon(sub.polygon(c)))
        .collect()
}

fn hertel_mehlhorn(sub: &mut Subdivision) {
    let mut widths: HashMap<usize, f64> = sub
        .alive()
        .map(|(id, c)| (id, min_width(&sub.polygon(c)).0))
        .collect();
    // Convex unions of two cells by cell pair: Some((merged cycle, its min width)).
    type Union = Option<(Vec<usize>, f64)>;
    let mut unions: HashMap<(usize, usize), Union> = HashMap::new();
    loop {
        let owner = sub.edge_owner();
        let mut best: Option<(f64, f64, (usize, usize))> = None;
        for (&(u, v), &ca) in &owner {
            let Some(&cb) = owner.get(&(v, u)) else {
                continue;
            };
            if ca >= cb {
                continue;
            }
            let entry = unions.entry((ca, cb)).or_insert_with(|| {
                let merged = sub.merged_cycle(&[ca, cb])?;
                sub.is_convex(&merged).then(|| {
                    let w = min_width(&sub.polygon(&merged)).0;
                    (merged, w)
                })
            });
            let Some((_, w)) = entry else { continue };
            let gain = widths[&ca] + widths[&cb] - *w;
            let len = sub.dist(u, v);
            let better = match best {
                None => true,
                Some((g, l, pair)) => {
                    gain > g + 1e-12 * sub.scale
                        || (gain > g - 1e-12 * sub.scale && (len, (ca, cb)) > (l, pair))
                }
            };
            if better {
                best = Some((gain, len, (ca, cb)));
            }
        }
        let Some((_, _, (ca, cb))) = best else { return };
        let (merged, w) = unions
            .remove(&(ca, cb))
            .flatten()
            .expect("a chosen merge is a convex union");
        let id = sub.replace(&[ca, cb], vec![merged])[0];
        widths.insert(id, w);
    }
}

#[cfg(test)]
mod tests {
    use super::super::{DecompositionKind, checks, decompose};
    use super::*;

    #[test]
    fn convex_cells_pass_the_shared_checks() {
        for ws in checks::test_workspaces(12, 22) {
            let d = decompose(&ws, DecompositionKind::GreedyConvex).expect("decompose");
            for c in &d.cells {
                assert!(
                    geo::IsConvex::is_convex(c.polygon.exterior()) || {
                        let ids: Vec<usize> = (0..c.polygon.exterior().0.len() - 1).collect();
                        let sub = Subdivision {
                            pts: c.polygon.exterior().0.clone(),
                            cells: vec![],
                            reflex: vec![],
                            scale: 1.0,
                        };
                        sub.is_convex(&ids)
                    },
                    "{}: cell not convex",
                    ws.name
                );
            }
            checks::check_all(&ws, &d);
            checks::check_coverage(&ws, &d, 1.0);
        }
    }

    #[test]
    fn l_shape_is_two_rectangles() {
        let ws = &checks::test_workspaces(0, 0)[0];
        let cells = GreedyConvex.decompose(ws).unwrap();
        assert_eq!(cells.len(), 2);
    }
}
