//! Decomposition of a workspace into cells, each swept in its own best direction.
//!
//! One trait, [`Decomposer`], with one strategy a file: [`none`] (the whole workspace),
//! [`greedy_convex`] (a convex decomposition, the paper's Fig. 9 first row) and
//! [`min_turn`] (Bochkarev & Smith's minimum-turn decomposition, the paper's §3.2.1).
//! [`decompose`] runs a strategy and then the sweep generator: it is what the command line
//! and the pipeline call.

pub mod best_direction;
pub mod greedy_convex;
pub mod min_turn;
pub mod none;
mod subdivision;

#[cfg(test)]
pub(crate) mod checks;

use crate::sweep::{ParallelSweeps, SweepGenerator};
use crate::types::{Cell, Decomposition, Sweep, Workspace};
use crate::width::min_width;
use geo::Polygon;
use serde::{Deserialize, Serialize};

/// Why a workspace could not be decomposed.
#[derive(Debug, thiserror::Error)]
pub enum DecomposeError {
    #[error("workspace {name}: footprint {footprint_m} m must be positive and finite")]
    BadFootprint { name: String, footprint_m: f64 },
    #[error(
        "workspace {name}: nothing left to cover once shrunk by half a footprint ({footprint_m} m)"
    )]
    NothingToCover { name: String, footprint_m: f64 },
    #[error("workspace {name}: triangulation failed ({detail})")]
    Triangulation { name: String, detail: String },
    #[error("workspace {name}: decomposition `{strategy}` is not available yet")]
    Unavailable {
        name: String,
        strategy: &'static str,
    },
}

/// A decomposition strategy: workspace in, cells that partition it out.
pub trait Decomposer {
    fn name(&self) -> &'static str;
    fn decompose(&self, ws: &Workspace) -> Result<Vec<Cell>, DecomposeError>;
    /// The cells and the name of the candidate they came from: a strategy that keeps the
    /// best of several (min-turn) says which won; the others are their own name.
    fn decompose_explained(
        &self,
        ws: &Workspace,
    ) -> Result<(Vec<Cell>, &'static str), DecomposeError> {
        Ok((self.decompose(ws)?, self.name()))
    }
}

/// The strategies, as chosen with `--decomposition` and in parameter files.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, Default, clap::ValueEnum, Serialize, Deserialize,
)]
#[serde(rename_all = "kebab-case")]
#[value(rename_all = "kebab-case")]
pub enum DecompositionKind {
    /// The whole workspace swept in its single best direction.
    None,
    /// Convex cells, each in its own best direction (the paper's Fig. 9 first row).
    GreedyConvex,
    /// Bochkarev & Smith's minimum-turn decomposition (the paper's method).
    #[default]
    MinTurn,
}

impl DecompositionKind {
    /// The strategy object behind this name.
    pub fn decomposer(self) -> Box<dyn Decomposer> {
        match self {
            DecompositionKind::None => Box::new(none::NoDecomposition),
            DecompositionKind::GreedyConvex => Box::new(greedy_convex::GreedyConvex),
            DecompositionKind::MinTurn => Box::new(min_turn::MinTurn::default()),
        }
    }

    /// The kebab-case name (`none`, `greedy-convex`, `min-turn`).
    pub fn name(self) -> &'static str {
        match self {
            DecompositionKind::None => "none",
            DecompositionKind::GreedyConvex => "greedy-convex",
            DecompositionKind::MinTurn => "min-turn",
        }
    }
}

impl std::fmt::Display for DecompositionKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Decomposes `ws` with the chosen strategy and fills every cell with parallel sweeps.
pub fn decompose(ws: &Workspace, kind: DecompositionKind) -> Result<Decomposition, DecomposeError> {
    check_footprint(ws)?;
    let (cells, winner) = kind.decomposer().decompose_explained(ws)?;
    let sweeps = ParallelSweeps.sweeps(ws, &cells);
    tracing::debug!(
        workspace = %ws.name,
        decomposition = kind.name(),
        winner,
        cells = cells.len(),
        sweeps = sweeps.len(),
        "decomposed"
    );
    if sweeps.is_empty() {
        return Err(DecomposeError::NothingToCover {
            name: ws.name.clone(),
            footprint_m: ws.footprint_m,
        });
    }
    Ok(Decomposition {
        cells,
        sweeps,
        winner: winner.to_string(),
    })
}

fn check_footprint(ws: &Workspace) -> Result<(), DecomposeError> {
    if ws.footprint_m.is_finite() && ws.footprint_m > 0.0 {
        Ok(())
    } else {
        Err(DecomposeError::BadFootprint {
            name: ws.name.clone(),
            footprint_m: ws.footprint_m,
        })
    }
}

/// A cell swept in its minimum-width direction.
pub fn cell_from_polygon(polygon: Polygon<f64>) -> Cell {
    let (min_width_m, sweep_dir_rad) = min_width(&polygon);
    Cell {
        polygon,
        sweep_dir_rad,
        min_width_m,
    }
}

/// The cell holding a sweep: the one containing its midpoint, else the nearest (a sweep
/// on a cut, or rounded in plan.json).
pub fn cell_of_sweep(cells: &[Cell], s: &Sweep) -> usize {
    use geo::{Contains, Distance, Euclidean};
    let mid = geo::Point::new(0.5 * (s.a.x + s.b.x), 0.5 * (s.a.y + s.b.y));
    cells
        .iter()
        .position(|c| c.polygon.contains(&mid))
        .or_else(|| {
            (0..cells.len()).min_by(|&i, &j| {
                let d = |k: usize| Euclidean.distance(&mid, &cells[k].polygon);
                d(i).total_cmp(&d(j))
            })
        })
        .unwrap_or(0)
}
