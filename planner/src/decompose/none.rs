//! No decomposition: the whole workspace is one cell, swept in its single best direction
//! (the paper's Fig. 5 top, |R| = 49 there).

use super::{DecomposeError, Decomposer, cell_from_polygon};
use crate::types::{Cell, Workspace};

/// The whole workspace as one cell.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoDecomposition;

impl Decomposer for NoDecomposition {
    fn name(&self) -> &'static str {
        "none"
    }

    fn decompose(&self, ws: &Workspace) -> Result<Vec<Cell>, DecomposeError> {
        Ok(vec![cell_from_polygon(ws.polygon.clone())])
    }
}

#[cfg(test)]
mod tests {
    use super::super::checks;

    #[test]
    fn whole_workspace_passes_the_shared_checks() {
        for ws in checks::test_workspaces(12, 21) {
            let d = super::super::decompose(&ws, super::super::DecompositionKind::None)
                .expect("decompose");
            assert_eq!(d.cells.len(), 1);
            checks::check_all(&ws, &d);
            checks::check_coverage(&ws, &d, 0.5);
        }
    }
}
