//! `planner decompose`: load a workspace, decompose it, fill the cells with sweeps, and
//! print the cells and the total number of sweeps |R| (text or JSON), optionally an SVG.

use crate::decompose::{DecompositionKind, decompose};
use crate::svg::SvgCanvas;
use crate::types::polygon_serde::ring_to_vec;
use crate::types::{Decomposition, GeoOrigin, Workspace};
use crate::workspace::{LoadOptions, Loaded, Note, load};
use anyhow::Context;
use geo::Area;
use serde::Serialize;
use std::path::PathBuf;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Workspace file: TOML in metres (x north, y east) or GeoJSON in lon/lat.
    pub workspace: PathBuf,
    /// Footprint diameter in metres (sweep spacing); overrides the file's `footprint_m`.
    #[arg(long, value_name = "M")]
    pub footprint: Option<f64>,
    /// Decomposition strategy.
    #[arg(long, value_enum, default_value_t = DecompositionKind::MinTurn)]
    pub decomposition: DecompositionKind,
    /// Print one JSON object instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Also draw workspace, obstacles, cells and sweeps into this SVG file.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Origin of the local frame for GeoJSON input, degrees (default: the boundary's first
    /// vertex).
    #[arg(long, value_name = "LAT,LON", value_parser = parse_origin)]
    pub origin: Option<GeoOrigin>,
    /// Clip obstacles that leave or cross the boundary and merge overlapping ones, instead
    /// of rejecting the workspace (each change is reported).
    #[arg(long)]
    pub clip_obstacles: bool,
}

/// Parses `LAT,LON` in degrees ([`GeoOrigin`]'s `FromStr`, shared by every binary).
pub fn parse_origin(s: &str) -> Result<GeoOrigin, String> {
    s.parse()
}

/// One cell as printed by `--json`.
#[derive(Debug, Serialize)]
pub struct CellOut {
    pub index: usize,
    pub exterior: Vec<[f64; 2]>,
    pub holes: Vec<Vec<[f64; 2]>>,
    pub area_m2: f64,
    /// Sweep direction, degrees from north (x) towards east (y), in [0, 180).
    pub sweep_dir_deg: f64,
    pub min_width_m: f64,
    pub num_sweeps: usize,
}

/// The `--json` output.
#[derive(Debug, Serialize)]
pub struct DecomposeOut {
    pub workspace: String,
    pub source: String,
    pub footprint_m: f64,
    pub decomposition: String,
    /// Which candidate won (min-turn keeps the one with the fewest sweeps: `min-turn`,
    /// `greedy-convex`, `none` or `best-direction`).
    pub winner: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub origin: Option<GeoOrigin>,
    pub boundary: Vec<[f64; 2]>,
    pub obstacles: Vec<Vec<[f64; 2]>>,
    pub num_cells: usize,
    pub num_sweeps: usize,
    pub sum_min_width_m: f64,
    pub cells: Vec<CellOut>,
    /// Each sweep as `[[x1, y1], [x2, y2]]`, metres.
    pub sweeps: Vec<[[f64; 2]; 2]>,
    /// The cell of each sweep.
    pub sweep_cells: Vec<usize>,
    pub notes: Vec<Note>,
}

/// Builds the JSON-able summary of a decomposition.
pub fn summary(
    ws: &Workspace,
    kind: DecompositionKind,
    d: &Decomposition,
    notes: &[Note],
) -> DecomposeOut {
    let mut per_cell = vec![0usize; d.cells.len()];
    for s in &d.sweeps {
        if let Some(n) = per_cell.get_mut(s.cell) {
            *n += 1;
        }
    }
    DecomposeOut {
        workspace: ws.name.clone(),
        source: ws.source.clone(),
        footprint_m: ws.footprint_m,
        decomposition: kind.name().to_string(),
        winner: d.winner.clone(),
        origin: ws.origin,
        boundary: ring_to_vec(ws.polygon.exterior()),
        obstacles: ws.polygon.interiors().iter().map(ring_to_vec).collect(),
        num_cells: d.cells.len(),
        num_sweeps: d.sweeps.len(),
        sum_min_width_m: d.cells.iter().map(|c| c.min_width_m).sum(),
        cells: d
            .cells
            .iter()
            .enumerate()
            .map(|(i, c)| CellOut {
                index: i,
                exterior: ring_to_vec(c.polygon.exterior()),
                holes: c.polygon.interiors().iter().map(ring_to_vec).collect(),
                area_m2: c.polygon.unsigned_area(),
                sweep_dir_deg: c.sweep_dir_rad.to_degrees(),
                min_width_m: c.min_width_m,
                num_sweeps: per_cell[i],
            })
            .collect(),
        sweeps: d
            .sweeps
            .iter()
            .map(|s| [[s.a.x, s.a.y], [s.b.x, s.b.y]])
            .collect(),
        sweep_cells: d.sweeps.iter().map(|s| s.cell).collect(),
        notes: notes.to_vec(),
    }
}

/// The picture `--svg` writes.
pub fn picture(ws: &Workspace, kind: DecompositionKind, d: &Decomposition) -> String {
    SvgCanvas::new(&ws.polygon)
        .title(&format!(
            "{} — {}: {} cells, |R| = {} sweeps (footprint {} m)",
            ws.name,
            kind,
            d.cells.len(),
            d.sweeps.len(),
            ws.footprint_m
        ))
        .cells(&d.cells)
        .sweeps(&d.sweeps)
        .render()
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let opts = LoadOptions {
        footprint_override: a.footprint,
        origin: a.origin,
        clip_obstacles: a.clip_obstacles,
    };
    let Loaded {
        workspace: ws,
        notes,
    } = load(&a.workspace, &opts)?;
    let d = decompose(&ws, a.decomposition)
        .with_context(|| format!("{}: decomposition {}", ws.source, a.decomposition))?;
    let out = summary(&ws, a.decomposition, &d, &notes);
    if let Some(path) = &a.svg {
        std::fs::write(path, picture(&ws, a.decomposition, &d))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if a.json {
        println!("{}", serde_json::to_string(&out)?);
        return Ok(());
    }
    println!(
        "workspace {} ({}): footprint {} m, free water {:.1} m², {} obstacle(s)",
        ws.name,
        ws.source,
        ws.footprint_m,
        ws.polygon.unsigned_area(),
        ws.polygon.interiors().len()
    );
    if let Some(o) = ws.origin {
        println!(
            "origin: lat {:.7}, lon {:.7} (local frame x north, y east, metres)",
            o.lat_deg, o.lon_deg
        );
    }
    println!(
        "decomposition {}: {} cell(s) (winner: {})",
        a.decomposition, out.num_cells, out.winner
    );
    println!(
        "{:>4}  {:>8}  {:>5}  {:>10}  {:>13}  {:>12}  {:>6}",
        "cell", "vertices", "holes", "area m²", "sweep dir deg", "min width m", "sweeps"
    );
    for (c, cell) in out.cells.iter().zip(&d.cells) {
        println!(
            "{:>4}  {:>8}  {:>5}  {:>10.1}  {:>13.2}  {:>12.3}  {:>6}",
            c.index,
            cell.polygon.exterior().0.len().saturating_sub(1),
            c.holes.len(),
            c.area_m2,
            c.sweep_dir_deg,
            c.min_width_m,
            c.num_sweeps
        );
    }
    println!(
        "total sweeps |R| = {} (sum of minimum widths {:.2} m)",
        out.num_sweeps, out.sum_min_width_m
    );
    for n in &notes {
        println!("note: {n}");
    }
    if let Some(path) = &a.svg {
        println!("picture: {}", path.display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn origin_parses_lat_then_lon() {
        let o = parse_origin("37.9351, 23.6412").unwrap();
        assert_eq!((o.lat_deg, o.lon_deg), (37.9351, 23.6412));
        assert!(parse_origin("37.9").unwrap_err().contains("LAT,LON"));
        assert!(
            parse_origin("north,23")
                .unwrap_err()
                .contains("latitude \"north\"")
        );
        assert!(parse_origin("95,23").unwrap_err().contains("[-90, 90]"));
    }

    #[test]
    fn summary_counts_sweeps_per_cell_and_in_total() {
        let ws = crate::workspace::from_rings(
            "sq",
            1.0,
            &[[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]],
            &[],
            "sq.toml",
            &LoadOptions::default(),
        )
        .unwrap()
        .workspace;
        let d = decompose(&ws, DecompositionKind::None).unwrap();
        let out = summary(&ws, DecompositionKind::None, &d, &[]);
        assert_eq!(out.num_sweeps, d.sweeps.len());
        assert_eq!(
            out.cells.iter().map(|c| c.num_sweeps).sum::<usize>(),
            out.num_sweeps
        );
        assert_eq!(out.sweeps.len(), out.sweep_cells.len());
        // A 10 m x 6 m rectangle at a 1 m footprint: 6 sweeps along its long side.
        assert_eq!(out.num_sweeps, 6);
        let json = serde_json::to_value(&out).unwrap();
        assert!(json.get("origin").is_none(), "no origin for TOML input");
        assert_eq!(json["sweeps"][0].as_array().unwrap().len(), 2);
        let svg = picture(&ws, DecompositionKind::None, &d);
        assert_eq!(svg.matches(r#"class="cell""#).count(), 1);
    }
}
