//! `planner plan` (one complete coverage path → plan.json, plan.svg) and `planner compare`
//! (the paper's Fig. 9 comparison on any workspace).

use crate::decompose::{DecompositionKind, cell_of_sweep};
use crate::pipeline::{PlanOptions, plan_with_progress};
use crate::svg::SvgCanvas;
use crate::transition::TransitionKind;
use crate::types::{LegKind, Plan, Sweep};
use crate::workspace::{self, LoadOptions};
use anyhow::Context;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Parses `x,y` (metres) or `lat,lon` (degrees).
pub(crate) fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 2 {
        return Err(format!(
            "expected two comma-separated numbers `x,y`, got `{s}`"
        ));
    }
    let mut out = [0.0; 2];
    for (o, p) in out.iter_mut().zip(&parts) {
        *o = p
            .parse::<f64>()
            .map_err(|e| format!("`{p}` in `{s}` is not a number: {e}"))?;
        if !o.is_finite() {
            return Err(format!("`{p}` in `{s}` is not finite"));
        }
    }
    Ok(out)
}

/// How the workspace is read (shared by `plan` and `compare`).
#[derive(Debug, clap::Args)]
pub struct InputArgs {
    /// Workspace file: TOML (metres, local frame), GeoJSON or a QGroundControl .plan (lon/lat).
    pub workspace: PathBuf,
    /// Footprint diameter, metres (overrides the workspace file's).
    #[arg(long, value_name = "M")]
    pub footprint: Option<f64>,
    /// Origin `lat,lon` (degrees) of the local frame for GeoJSON and .plan input (default:
    /// the first boundary vertex); for TOML input, the origin --geojson and --qgc use.
    #[arg(long, value_name = "LAT,LON", value_parser = parse_pair)]
    pub origin: Option<[f64; 2]>,
    /// Clip obstacles that cross the boundary or overlap, instead of rejecting them.
    #[arg(long)]
    pub clip_obstacles: bool,
    /// A TOML file whose `[planner]` section sets the planner options (flags override it).
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Grid spacing of grid-astar, metres (paper: 0.5 and 0.6).
    #[arg(long, value_name = "M")]
    pub grid: Option<f64>,
    /// Turning radius of dubins, metres (default: half the footprint).
    #[arg(long, value_name = "M")]
    pub turn_radius: Option<f64>,
    /// Report grid paths as found instead of string-pulled ones.
    #[arg(long)]
    pub no_smooth: bool,
    /// Start point (dock) `x,y`, metres (default: the boundary point nearest the first sweep).
    #[arg(long, value_name = "X,Y", value_parser = parse_pair, allow_hyphen_values = true)]
    pub start: Option<[f64; 2]>,
    /// Plan an open path ending at --end instead of a closed tour back to the start.
    #[arg(long, requires = "end")]
    pub open: bool,
    /// End point `x,y` of an open path, metres.
    #[arg(long, value_name = "X,Y", value_parser = parse_pair, allow_hyphen_values = true, requires = "open")]
    pub end: Option<[f64; 2]>,
    /// Sweeps R only: no edge passes along shallow edges (the paper's plan).
    #[arg(long)]
    pub no_edge_passes: bool,
    /// Seed of the GTSP search (same seed, same plan).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Wall-clock safety cap on the GTSP search, seconds (default: none; a capped search
    /// depends on the machine's load).
    #[arg(long, value_name = "S")]
    pub time_limit: Option<f64>,
}

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Decomposition strategy.
    #[arg(long, value_enum)]
    pub decomposition: Option<DecompositionKind>,
    /// Transition strategy.
    #[arg(long, value_enum)]
    pub transitions: Option<TransitionKind>,
    /// Where to write the plan JSON.
    #[arg(long, value_name = "FILE", default_value = "plan.json")]
    pub out: PathBuf,
    /// Also draw the plan as SVG (workspace, cells, sweeps, transitions, O entry, X exit).
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Print the plan JSON on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
    /// Also write the workspace and the path as GeoJSON in lon/lat, for GIS (needs a
    /// lon/lat workspace or --origin).
    #[arg(long, value_name = "FILE")]
    pub geojson: Option<PathBuf>,
    /// Also write the path as a QGroundControl .plan of MAV_CMD_NAV_WAYPOINT items at
    /// --depth, with the workspace as its geofence (needs a lon/lat workspace or --origin).
    #[arg(long, value_name = "FILE")]
    pub qgc: Option<PathBuf>,
    /// Survey depth of the .plan's waypoints, metres below the surface (altitude −depth).
    #[arg(long, value_name = "M", default_value_t = 2.0)]
    pub depth: f64,
    /// Cruise speed written into the .plan, m/s.
    #[arg(long, value_name = "MPS", default_value_t = 0.5)]
    pub speed: f64,
}

#[derive(Debug, clap::Args)]
pub struct CompareArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Print the rows as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write one SVG per row into this folder.
    #[arg(long, value_name = "DIR")]
    pub svg: Option<PathBuf>,
}

impl InputArgs {
    fn load(&self) -> anyhow::Result<crate::types::Workspace> {
        #[allow(clippy::needless_update)] // future LoadOptions fields keep their defaults
        let opts = LoadOptions {
            footprint_override: self.footprint,
            origin: self.origin.map(|[lat, lon]| crate::types::GeoOrigin {
                lat_deg: lat,
                lon_deg: lon,
            }),
            clip_obstacles: self.clip_obstacles,
            ..LoadOptions::default()
        };
        let loaded = workspace::load(&self.workspace, &opts)?;
        for n in &loaded.notes {
            tracing::warn!("{}: {}", self.workspace.display(), n.message);
        }
        Ok(loaded.workspace)
    }

    fn options(&self) -> anyhow::Result<PlanOptions> {
        let mut o = match &self.params {
            Some(p) => PlanOptions::from_toml_file(p)?,
            None => PlanOptions::default(),
        };
        if self.footprint.is_some() {
            o.footprint_m = self.footprint;
        }
        if let Some(g) = self.grid {
            o.grid_m = g;
        }
        if self.turn_radius.is_some() {
            o.turn_radius_m = self.turn_radius;
        }
        if self.no_smooth {
            o.smooth_transitions = false;
        }
        if self.start.is_some() {
            o.start = self.start;
        }
        if self.open {
            o.open = true;
            o.end = self.end;
        }
        if self.no_edge_passes {
            o.edge_passes = false;
        }
        if let Some(s) = self.seed {
            o.seed = s;
        }
        if let Some(t) = self.time_limit {
            o.time_limit_s = Some(t);
        }
        Ok(o)
    }
}

fn show_progress(quiet: bool) -> bool {
    !quiet && std::io::stderr().is_terminal()
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

pub fn run_plan(a: PlanArgs, quiet: bool) -> anyhow::Result<()> {
    let t0 = std::time::Instant::now();
    let ws = a.input.load()?;
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut opts = a.input.options()?;
    if let Some(d) = a.decomposition {
        opts.decomposition = d;
    }
    if let Some(t) = a.transitions {
        opts.transitions = t;
    }
    let mut plan = plan_with_progress(&ws, &opts, show_progress(quiet))?;
    plan.timings_ms.insert("workspace".into(), load_ms);
    *plan.timings_ms.entry("total".into()).or_default() += load_ms;
    let json = serde_json::to_string_pretty(&plan)?;
    write(&a.out, &json)?;
    if let Some(svg) = &a.svg {
        write(svg, &plan_svg(&plan))?;
    }
    if a.geojson.is_some() || a.qgc.is_some() {
        let origin = plan
            .origin
            .or(a.input.origin.map(|[lat_deg, lon_deg]| crate::types::GeoOrigin { lat_deg, lon_deg }))
            .context("--geojson and --qgc write lon/lat: give a GeoJSON or .plan workspace, or --origin LAT,LON for a TOML one")?;
        if let Some(f) = &a.geojson {
            let v = workspace::to_geojson(&plan.workspace, &plan.path, None, origin);
            write(f, &serde_json::to_string_pretty(&v)?)?;
        }
        if let Some(f) = &a.qgc {
            let o = workspace::qgc::QgcPlanOptions {
                origin,
                depth_m: a.depth,
                speed_mps: a.speed,
                acceptance_radius_m: 0.5 * plan.workspace.footprint_m,
            };
            let v = workspace::qgc::plan_to_qgc(
                &plan.path,
                plan.start,
                &plan.workspace.boundary,
                &plan.workspace.obstacles,
                &o,
            );
            write(f, &serde_json::to_string_pretty(&v)?)?;
        }
    }
    if a.json {
        println!("{json}");
    } else {
        print_summary(&plan, &a.out, a.svg.as_deref());
    }
    Ok(())
}

fn print_summary(p: &Plan, out: &Path, svg: Option<&Path>) {
    println!(
        "workspace {}: {} + {}, footprint {} m",
        p.workspace.name, p.decomposition, p.transitions, p.workspace.footprint_m
    );
    println!(
        "  cells {}, sweeps {} (|R| = {} + {} edge passes), turns {}",
        p.cells.len(),
        p.num_sweeps,
        p.num_sweeps - p.num_edge_passes,
        p.num_edge_passes,
        p.num_turns
    );
    println!(
        "  path {:.1} m = sweeps {:.1} m + transitions {:.1} m ({:?} lengths), {} closed",
        p.path_length_m,
        p.sweep_length_m,
        p.transition_length_m,
        p.transition_lengths,
        if p.closed { "" } else { "not" }
    );
    println!(
        "  planned coverage {:.4}, transitions leaving free space {} (crossing land/obstacles {})",
        p.planned_coverage, p.transitions_leaving_free_water, p.transitions_leaving_water
    );
    let t: Vec<String> = p
        .timings_ms
        .iter()
        .map(|(k, v)| format!("{k} {v:.1}"))
        .collect();
    println!("  timings ms: {}", t.join(", "));
    for n in &p.notes {
        println!("  note: {n}");
    }
    print!("  wrote {}", out.display());
    if let Some(s) = svg {
        print!(", {}", s.display());
    }
    println!();
}

/// The rows of the paper's Fig. 9 (plus the exact visibility row).
pub const COMPARE_ROWS: [(DecompositionKind, TransitionKind); 4] = [
    (DecompositionKind::GreedyConvex, TransitionKind::GridAstar),
    (DecompositionKind::MinTurn, TransitionKind::Dubins),
    (DecompositionKind::MinTurn, TransitionKind::GridAstar),
    (DecompositionKind::MinTurn, TransitionKind::Visibility),
];

/// One row of `planner compare`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct CompareRow {
    pub decomposition: String,
    pub transitions: String,
    pub num_sweeps: usize,
    pub num_edge_passes: usize,
    pub num_turns: usize,
    pub path_length_m: f64,
    pub transition_length_m: f64,
    pub transitions_leaving_free_water: usize,
    pub transitions_leaving_water: usize,
    pub planned_coverage: f64,
    pub planning_ms: f64,
}

pub fn run_compare(a: CompareArgs, quiet: bool) -> anyhow::Result<()> {
    let ws = a.input.load()?;
    let base = a.input.options()?;
    let mut rows = Vec::new();
    for (i, (d, t)) in COMPARE_ROWS.iter().enumerate() {
        let opts = PlanOptions {
            decomposition: *d,
            transitions: *t,
            ..base.clone()
        };
        let plan = plan_with_progress(&ws, &opts, show_progress(quiet))
            .with_context(|| format!("{d} + {t}"))?;
        if let Some(dir) = &a.svg {
            write(
                &dir.join(format!("{}-{d}-{t}.svg", i + 1)),
                &plan_svg(&plan),
            )?;
        }
        rows.push(CompareRow {
            decomposition: d.to_string(),
            transitions: t.to_string(),
            num_sweeps: plan.num_sweeps,
            num_edge_passes: plan.num_edge_passes,
            num_turns: plan.num_turns,
            path_length_m: plan.path_length_m,
            transition_length_m: plan.transition_length_m,
            transitions_leaving_free_water: plan.transitions_leaving_free_water,
            transitions_leaving_water: plan.transitions_leaving_water,
            planned_coverage: plan.planned_coverage,
            planning_ms: plan.timings_ms.get("total").copied().unwrap_or(0.0),
        });
    }
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&serde_json::json!({
                "workspace": ws.name,
                "footprint_m": ws.footprint_m,
                "rows": rows,
            }))?
        );
    } else {
        print!("{}", compare_table(&ws.name, ws.footprint_m, &rows));
    }
    Ok(())
}

/// The comparison as a Markdown table.
pub fn compare_table(name: &str, footprint_m: f64, rows: &[CompareRow]) -> String {
    let mut s = format!("workspace {name} (footprint {footprint_m} m)\n\n");
    s += "| decomposition | transitions | sweeps (R + edge) | turns | path m | transitions m | leaving free space | crossing obstacles | coverage | time ms |\n";
    s += "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n";
    for r in rows {
        s += &format!(
            "| {} | {} | {} + {} | {} | {:.1} | {:.1} | {} | {} | {:.4} | {:.0} |\n",
            r.decomposition,
            r.transitions,
            r.num_sweeps - r.num_edge_passes,
            r.num_edge_passes,
            r.num_turns,
            r.path_length_m,
            r.transition_length_m,
            r.transitions_leaving_free_water,
            r.transitions_leaving_water,
            r.planned_coverage,
            r.planning_ms
        );
    }
    s
}

/// One panel of the paper's Fig. 9, drawn with the shared [`SvgCanvas`]: workspace,
/// obstacles, cells, sweeps, transitions (dashed), "O" at the entry (where the first sweep
/// starts) and "X" at the exit (where the last sweep ends). East (y) right, north (x) up.
pub fn plan_svg(p: &Plan) -> String {
    use crate::types::polygon_serde::vec_to_ring;
    use geo::{Coord, Polygon};
    let ws = Polygon::new(
        vec_to_ring(&p.workspace.boundary),
        p.workspace
            .obstacles
            .iter()
            .map(|o| vec_to_ring(o))
            .collect(),
    );
    let pt = |q: &[f64; 2]| Coord { x: q[0], y: q[1] };
    // plan.json keeps sweeps without their cell: recovered from the geometry.
    let (sweeps, passes): (Vec<Sweep>, Vec<Sweep>) = {
        let all = p.sweeps.iter().map(|[a, b]| {
            let s = Sweep {
                a: pt(a),
                b: pt(b),
                cell: 0,
            };
            Sweep {
                cell: cell_of_sweep(&p.cells, &s),
                ..s
            }
        });
        let (mut r, mut e) = (Vec::new(), Vec::new());
        for (k, s) in all.enumerate() {
            if p.edge_passes.contains(&k) {
                e.push(s);
            } else {
                r.push(s);
            }
        }
        (r, e)
    };
    let transitions: Vec<Vec<Coord<f64>>> = p
        .legs
        .iter()
        .filter(|l| l.kind == LegKind::Transition)
        .map(|l| p.path[l.start..=l.end].iter().map(pt).collect())
        .collect();
    let mut canvas = SvgCanvas::new(&ws)
        .title(&format!(
            "{}: {} + {}, |R| = {} sweeps + {} edge passes, {} turns, path {:.1} m",
            p.workspace.name,
            p.decomposition,
            p.transitions,
            p.num_sweeps - p.num_edge_passes,
            p.num_edge_passes,
            p.num_turns,
            p.path_length_m
        ))
        .cells(&p.cells)
        .sweeps(&sweeps)
        .edge_passes(&passes)
        .transitions(&transitions);
    let flown: Vec<_> = p.legs.iter().filter(|l| l.kind == LegKind::Sweep).collect();
    if let (Some(first), Some(last)) = (flown.first(), flown.last()) {
        canvas = canvas
            .marker(pt(&p.path[first.start]), "O")
            .marker(pt(&p.path[last.end]), "X");
    }
    canvas.render()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pairs_parse_with_clear_errors() {
        assert_eq!(parse_pair("1.5, -2").unwrap(), [1.5, -2.0]);
        assert!(parse_pair("1").unwrap_err().contains("two comma-separated"));
        assert!(parse_pair("1,x").unwrap_err().contains("`x`"));
        assert!(parse_pair("1,inf").is_err());
    }
}
