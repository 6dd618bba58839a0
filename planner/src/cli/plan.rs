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
    /// Side overlap of neighbouring sweeps, a fraction of the footprint (`[planner] overlap`).
    #[arg(long, value_name = "FRACTION")]
    pub overlap: Option<f64>,
    /// Plan past an open-water boundary by this many metres (`[planner]
    /// boundary_margin_m`; the workspace must say `boundary_open_water = true`).
    #[arg(long, value_name = "M")]
    pub boundary_margin: Option<f64>,
    /// Seed of the GTSP search (same seed, same plan).
    #[arg(long, value_name = "N")]
    pub seed: Option<u64>,
    /// Wall-clock safety cap on the GTSP search, seconds (default: none; a capped search
    /// depends on the machine's load).
    #[arg(long, value_name = "S")]
    pub time_limit: Option<f64>,
    /// The vehicle's endurance, seconds: cut the tour into sorties from the dock that each
    /// fit in endurance · (1 − reserve) ([planner] endurance_s).
    #[arg(long, value_name = "S")]
    pub endurance: Option<f64>,
    /// Share of the endurance kept in reserve, in [0, 1) ([planner] reserve, default 0.1).
    #[arg(long, value_name = "F")]
    pub reserve: Option<f64>,
    /// Cruise speed of the time model, m/s ([planner] speed_mps, default the companion's
    /// 0.3).
    #[arg(long, value_name = "MPS")]
    pub cruise_speed: Option<f64>,
    /// Vehicles sharing the area ([planner] vehicles): the free water is split into one
    /// region each, balancing the longest mission.
    #[arg(long, value_name = "N")]
    pub vehicles: Option<usize>,
    /// A vehicle's dock `x,y`, metres: once per vehicle, or once for a dock they share
    /// ([planner] docks; default --start).
    #[arg(long = "dock", value_name = "X,Y", value_parser = parse_pair, allow_hyphen_values = true)]
    pub docks: Vec<[f64; 2]>,
    /// Least distance between vehicles at the same time, metres ([planner] separation_m,
    /// default 5).
    #[arg(long, value_name = "M")]
    pub separation: Option<f64>,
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
        if let Some(v) = self.overlap {
            o.overlap = v;
        }
        if let Some(m) = self.boundary_margin {
            o.boundary_margin_m = m;
        }
        if let Some(s) = self.seed {
            o.seed = s;
        }
        if let Some(t) = self.time_limit {
            o.time_limit_s = Some(t);
        }
        if self.endurance.is_some() {
            o.endurance_s = self.endurance;
        }
        if let Some(r) = self.reserve {
            o.reserve = r;
        }
        if let Some(v) = self.cruise_speed {
            o.speed_mps = v;
        }
        if let Some(n) = self.vehicles {
            o.vehicles = n;
        }
        if !self.docks.is_empty() {
            o.docks = Some(self.docks.clone());
        }
        if let Some(m) = self.separation {
            o.separation_m = m;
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
    if opts.vehicles > 1 {
        return run_fleet(&a, &ws, &opts, load_ms);
    }
    let mut plan = plan_with_progress(&ws, &opts, show_progress(quiet))?;
    plan.timings_ms.insert("workspace".into(), load_ms);
    *plan.timings_ms.entry("total".into()).or_default() += load_ms;
    let json = serde_json::to_string_pretty(&plan)?;
    write(&a.out, &json)?;
    if let Some(svg) = &a.svg {
        write(svg, &plan_svg(&plan))?;
    }
    let geo_out = GeoOutputs::new(&a, plan.origin)?;
    geo_out.write_plan(&a, &plan, &plan.workspace, None)?;
    if a.json {
        println!("{json}");
    } else {
        print_summary(&plan, &a.out, a.svg.as_deref());
    }
    Ok(())
}

/// `--geojson` and `--qgc`, per vehicle and per sortie (file names: [`tagged`]).
struct GeoOutputs {
    origin: Option<crate::types::GeoOrigin>,
}

impl GeoOutputs {
    fn new(a: &PlanArgs, plan_origin: Option<crate::types::GeoOrigin>) -> anyhow::Result<Self> {
        if a.geojson.is_none() && a.qgc.is_none() {
            return Ok(Self { origin: None });
        }
        let origin = plan_origin
            .or(a.input.origin.map(|[lat_deg, lon_deg]| crate::types::GeoOrigin { lat_deg, lon_deg }))
            .context("--geojson and --qgc write lon/lat: give a GeoJSON or .plan workspace, or --origin LAT,LON for a TOML one")?;
        Ok(Self {
            origin: Some(origin),
        })
    }

    /// One path as GeoJSON and QGC .plan, at the files tagged `tag` (None: as given).
    fn write_path(
        &self,
        a: &PlanArgs,
        path: &[[f64; 2]],
        dock: [f64; 2],
        ws: &crate::types::WorkspaceGeometry,
        tag: Option<&str>,
    ) -> anyhow::Result<()> {
        let Some(origin) = self.origin else {
            return Ok(());
        };
        let name = |f: &Path| match tag {
            Some(t) => tagged(f, t),
            None => f.to_path_buf(),
        };
        if let Some(f) = &a.geojson {
            let v = workspace::to_geojson(ws, path, None, origin);
            write(&name(f), &serde_json::to_string_pretty(&v)?)?;
        }
        if let Some(f) = &a.qgc {
            let o = workspace::qgc::QgcPlanOptions {
                origin,
                depth_m: a.depth,
                speed_mps: a.speed,
                acceptance_radius_m: 0.5 * ws.footprint_m,
            };
            let v = workspace::qgc::plan_to_qgc(path, dock, &ws.boundary, &ws.obstacles, &o);
            write(&name(f), &serde_json::to_string_pretty(&v)?)?;
        }
        Ok(())
    }

    /// A plan's path (tagged `vehicle` if given) and each of its sorties'
    /// (`…s<k>` or `…v<id>.s<k>`).
    fn write_plan(
        &self,
        a: &PlanArgs,
        plan: &Plan,
        ws: &crate::types::WorkspaceGeometry,
        vehicle: Option<usize>,
    ) -> anyhow::Result<()> {
        if self.origin.is_none() {
            return Ok(());
        }
        let v = vehicle.map(|id| format!("v{id}"));
        self.write_path(a, &plan.path, plan.start, ws, v.as_deref())?;
        if let Some(s) = &plan.sorties {
            for x in &s.sorties {
                let tag = match &v {
                    Some(v) => format!("{v}.s{}", x.index),
                    None => format!("s{}", x.index),
                };
                self.write_path(a, &x.path, plan.start, ws, Some(&tag))?;
            }
        }
        Ok(())
    }
}

/// `dir/plan.plan` tagged `v2` is `dir/plan.v2.plan` (the tag before the extension).
pub fn tagged(path: &Path, tag: &str) -> PathBuf {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let name = match path.extension() {
        Some(e) => format!("{stem}.{tag}.{}", e.to_string_lossy()),
        None => format!("{stem}.{tag}"),
    };
    path.with_file_name(name)
}

/// `planner plan --vehicles N` (N > 1): the fleet plan, one plan per vehicle.
fn run_fleet(
    a: &PlanArgs,
    ws: &crate::types::Workspace,
    opts: &PlanOptions,
    load_ms: f64,
) -> anyhow::Result<()> {
    let mut fleet = crate::fleet::plan_fleet(ws, opts)?;
    fleet.timings_ms.insert("workspace".into(), load_ms);
    let json = serde_json::to_string_pretty(&fleet)?;
    write(&a.out, &json)?;
    // Each vehicle's plan on its own, flyable as a single plan (`companion run --plan`).
    for v in &fleet.vehicles {
        write(
            &tagged(&a.out, &format!("v{}", v.id)),
            &serde_json::to_string_pretty(&v.plan)?,
        )?;
    }
    if let Some(svg) = &a.svg {
        write(svg, &fleet_svg(&fleet))?;
    }
    let geo_out = GeoOutputs::new(a, fleet.origin)?;
    for v in &fleet.vehicles {
        geo_out.write_plan(a, &v.plan, &fleet.workspace, Some(v.id))?;
    }
    if a.json {
        println!("{json}");
    } else {
        print_fleet_summary(&fleet, &a.out);
    }
    if !fleet.separation_held {
        // The plan is written (to look at), but it is not one to fly: a failing exit.
        let (pair, t_s) = fleet
            .closest_approach
            .as_ref()
            .map_or(([0, 0], 0.0), |c| (c.vehicles, c.t_s));
        anyhow::bail!(
            "{}: vehicles {} and {} come within {:.2} m of each other at t = {:.0} s, less than \
             the separation of {} m (plan written with separation_held = false; try other \
             docks or fewer vehicles)",
            a.out.display(),
            pair[0],
            pair[1],
            fleet.closest_approach_m,
            t_s,
            fleet.separation_m
        );
    }
    Ok(())
}

fn print_fleet_summary(f: &crate::fleet::FleetPlan, out: &Path) {
    println!(
        "workspace {}: {} vehicles, cuts at {:.1}°",
        f.workspace.name, f.num_vehicles, f.cut_direction_deg
    );
    for v in &f.vehicles {
        let sorties = v
            .plan
            .sorties
            .as_ref()
            .map_or(String::new(), |s| format!(", {} sorties", s.num_sorties));
        println!(
            "  vehicle {}: dock ({:.1}, {:.1}), region {:.0} m², {} sweeps, path {:.1} m, time {:.0} s{sorties}, launch +{:.0} s{}",
            v.id,
            v.dock[0],
            v.dock[1],
            v.region_area_m2,
            v.plan.num_sweeps,
            v.length_m,
            v.time_s,
            v.launch_s,
            if v.reversed { ", flown reversed" } else { "" }
        );
    }
    println!(
        "  makespan {:.0} s (one vehicle {:.0} s; goal 1.15 · {:.0} / {} + {:.0} = {:.0} s), union coverage {:.4}",
        f.makespan_s,
        f.single_vehicle_time_s,
        f.single_vehicle_time_s,
        f.num_vehicles,
        f.longest_dock_transit_s,
        f.makespan_goal_s,
        f.coverage
    );
    println!(
        "  closest approach {:.2} m (separation {} m): {}",
        f.closest_approach_m,
        f.separation_m,
        if f.separation_held {
            "held"
        } else {
            "NOT HELD"
        }
    );
    for n in &f.notes {
        println!("  note: {n}");
    }
    println!("  wrote {}", out.display());
}

/// A fleet plan drawn: each vehicle's region and path in its own colour, its dock.
pub fn fleet_svg(f: &crate::fleet::FleetPlan) -> String {
    use crate::svg::strong_colour;
    use crate::types::polygon_serde::vec_to_ring;
    use geo::{Coord, Polygon};
    let ring = |b: &[[f64; 2]], o: &[Vec<[f64; 2]>]| {
        Polygon::new(vec_to_ring(b), o.iter().map(|h| vec_to_ring(h)).collect())
    };
    let ws = ring(&f.workspace.boundary, &f.workspace.obstacles);
    let pt = |q: &[f64; 2]| Coord { x: q[0], y: q[1] };
    let mut c = SvgCanvas::new(&ws).title(&format!(
        "{}: {} vehicles, makespan {:.0} s (one vehicle {:.0} s), closest approach {:.1} m",
        f.workspace.name,
        f.num_vehicles,
        f.makespan_s,
        f.single_vehicle_time_s,
        f.closest_approach_m
    ));
    for v in &f.vehicles {
        let k = v.id - 1;
        c = c.areas(
            &[ring(&v.region.boundary, &v.region.obstacles)],
            strong_colour(k),
            0.22,
            &format!("region {}", v.id),
        );
    }
    for v in &f.vehicles {
        let k = v.id - 1;
        c = add_path_layers(
            c,
            &v.plan,
            Some(strong_colour(k)),
            &format!("vehicle {}", v.id),
        );
        c = c.marker(pt(&v.dock), &format!("{}", v.id));
    }
    c.render()
}

/// A plan's path in `colour` (a vehicle's), or with sorties and no colour each sortie in
/// its own; with a colour, sorties alternate solid and dashed. Sorties are numbered at
/// their first sweep when there are at most 40.
fn add_path_layers(mut c: SvgCanvas, p: &Plan, colour: Option<&str>, label: &str) -> SvgCanvas {
    use crate::svg::{Style, strong_colour};
    use geo::Coord;
    let pt = |q: &[f64; 2]| Coord { x: q[0], y: q[1] };
    match &p.sorties {
        None => {
            let path: Vec<Coord<f64>> = p.path.iter().map(pt).collect();
            c = c.polyline(
                &path,
                Style::new(colour.unwrap_or("#1f77b4"), 1.2).label(label),
            );
        }
        Some(s) => {
            for x in &s.sorties {
                let path: Vec<Coord<f64>> = x.path.iter().map(pt).collect();
                let mut st = Style::new(colour.unwrap_or(strong_colour(x.index - 1)), 1.2);
                if colour.is_some() && x.index % 2 == 0 {
                    st = st.dashed("4 2");
                }
                if x.index <= 2 {
                    st = st.label(&format!("{label}, sortie {}", x.index));
                }
                c = c.polyline(&path, st);
                if s.sorties.len() <= 40
                    && let Some(l) = x.legs.iter().find(|l| l.kind == LegKind::Sweep)
                {
                    c = c.marker(pt(&x.path[l.start]), &format!("{}", x.index));
                }
            }
        }
    }
    c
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
    if let Some(mb) = super::peak_memory_mb() {
        println!("  peak memory {mb:.0} MB");
    }
    if let Some(s) = &p.sorties {
        let longest = s.sorties.iter().map(|x| x.time_s).fold(0.0, f64::max);
        println!(
            "  sorties {} (endurance {:.0} s, reserve {:.0} %: at most {:.0} s each, longest {:.0} s), total {:.0} s, lower bound {:.0} s (×{:.3}), one tour {:.0} s",
            s.num_sorties,
            s.endurance_s,
            100.0 * s.reserve,
            s.budget_s,
            longest,
            s.total_time_s,
            s.lower_bound_s,
            s.total_time_s / s.lower_bound_s,
            s.single_tour_time_s
        );
    }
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
    if let Some(s) = &p.sorties {
        // Sorties, each in its own colour, numbered; the dock marked D.
        canvas = add_path_layers(canvas, p, None, "path")
            .marker(pt(&p.start), "D")
            .title(&format!(
                "{}: {} sweeps in {} sorties of at most {:.0} s (endurance {:.0} s), total {:.0} s",
                p.workspace.name,
                p.num_sweeps,
                s.num_sorties,
                s.budget_s,
                s.endurance_s,
                s.total_time_s
            ));
        return canvas.render();
    }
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
