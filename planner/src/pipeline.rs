//! The whole planner in one visible place:
//! workspace → free space → decomposition + sweeps → edge passes → transition costs → GTSP
//! → path.
//!
//! GTSP model (the paper's §3.2.2): node 0 is the start point (the dock), a cluster of
//! one; sweep k is the cluster {1 + 2k (a→b), 2 + 2k (b→a)}; the cost of arc u → v is the
//! transition from the exit of u to the entry of v. The tour is closed (returns to the
//! dock, like the paper's GLKH solution) unless `open`: then an end node is a cluster of
//! one, end → dock costs 0 and every other arc out of the end, and dock → end, are
//! forbidden, so the cheapest closed tour is the cheapest open path dock … end.

use crate::decompose::{DecomposeError, DecompositionKind, decompose};
use crate::edge_pass::{EdgePassCriteria, edge_passes};
use crate::freespace::FreeSpace;
use crate::gtsp::lazy::BoundArcs;
use crate::gtsp::{self, GtspError, GtspInstance, SolveOptions};
use crate::sweep::{OverlappingSweeps, SweepGenerator};
use crate::transition::region::RegionIndex;
use crate::transition::{self, Pose, Transition, TransitionError, TransitionKind};
use crate::types::{
    Leg, LegKind, Plan, Point, Sweep, SweepDir, Workspace, WorkspaceGeometry, polygon_serde,
};
use indicatif::{ProgressBar, ProgressStyle};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// The planner's parameters: the `[planner]` section of params/planner/*.toml (and of a
/// mission TOML). Defaults are the paper's choices.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlanOptions {
    /// Sensor footprint diameter, metres; overrides the workspace's own when set.
    pub footprint_m: Option<f64>,
    /// Decomposition strategy (paper: min-turn).
    pub decomposition: DecompositionKind,
    /// Transition strategy (paper: grid A*).
    pub transitions: TransitionKind,
    /// Grid spacing of `grid-astar`, metres (paper: 0.5 m and 0.6 m).
    pub grid_m: f64,
    /// String-pull the grid paths the tour uses (shorter, still in free space); the GTSP
    /// costs stay grid lengths (at survey scale, straight lengths where the segment lies in
    /// free water: see [`crate::transition::grid_astar`]).
    pub smooth_transitions: bool,
    /// Turning radius of `dubins`, metres; default half the footprint (ref. [19]).
    pub turn_radius_m: Option<f64>,
    /// Start point (the dock) `[x, y]`, metres; default: the boundary point nearest the
    /// first sweep. Clamped into the free region.
    pub start: Option<[f64; 2]>,
    /// Open path ending at `end` instead of a closed tour back to the start.
    pub open: bool,
    /// End point of an open path `[x, y]`, metres (required with `open`).
    pub end: Option<[f64; 2]>,
    /// Add edge passes where the parallel sweeps leave water unswept beside shallow edges
    /// and apexes ([`crate::edge_pass`]; not in the paper: `false` gives its sweeps R).
    pub edge_passes: bool,
    /// Least unswept water an edge pass must sweep, in footprints² (footprint_m²).
    pub edge_pass_min_gain: f64,
    /// Least share of an edge pass's own swath that must be unswept water, in [0, 1].
    pub edge_pass_min_fill: f64,
    /// Side overlap of neighbouring sweeps, a fraction of the footprint in
    /// [0, [`crate::sweep::MAX_OVERLAP`]], as QGroundControl's survey "side overlap":
    /// spacing = footprint·(1 − overlap). Default 0, the paper's sweeps one footprint
    /// apart. A vehicle whose navigation drifts by e across the track needs at least
    /// 2e/footprint for the true swaths to leave no gap (`companion tune` derives it).
    pub overlap: f64,
    /// Margin past an open-water boundary, metres, ≥ 0 ([`crate::margin`]): when the
    /// workspace says its outer boundary is open water (`boundary_open_water = true`),
    /// the boundary is grown outward by this much (obstacles unchanged) and the whole
    /// pipeline runs on the grown area, so that a survey displaced as a whole by up to
    /// this much (dead reckoning: `companion tune --navigation` bounds it) still covers
    /// the original area; coverage is measured against the original area. Default 0:
    /// the boundary is a wall, the plan stays inside it. Ignored, with a note, on a
    /// workspace whose boundary is a wall.
    pub boundary_margin_m: f64,
    /// Seed of the GTSP search: the same seed gives the same plan.
    pub seed: u64,
    /// Budget of the GTSP search, iterations; default [`default_gtsp_iterations`] (500 +
    /// 5 per sweep up to 1,000 sweeps, 1 per sweep beyond). A budget, not a time, so the
    /// same seed gives the same plan at any machine load.
    pub gtsp_iterations: Option<usize>,
    /// Outer wall-clock safety cap on the GTSP search, seconds; off by default. When it
    /// cuts the search short the plan depends on the machine's speed and load.
    pub time_limit_s: Option<f64>,
    /// How long the vehicle can stay out, seconds, > 0: the tour is cut into sorties that
    /// leave the dock and come back within `endurance_s · (1 − reserve)`, at least total
    /// time ([`crate::sortie`], plan.json `sorties`). Default none: one tour.
    pub endurance_s: Option<f64>,
    /// Share of the endurance kept in reserve, in [0, 1). Default 0.1: a sortie plans for
    /// 90 % of the battery (the margin for currents and the ascent).
    pub reserve: f64,
    /// Cruise speed of the time model, m/s, > 0. Default 0.3: the companion's
    /// `cruise_speed_mps` (params/controller/ppc.toml `[guidance]`).
    pub speed_mps: f64,
    /// Acceleration and braking of the time model, m/s², > 0. Default 0.1: the
    /// companion's `cruise_accel_mps2`.
    pub accel_mps2: f64,
    /// Vertices turning by more than this stop the vehicle in the time model, degrees in
    /// [0, 180]. Default 45: the companion's `corner_angle_deg`.
    pub corner_angle_deg: f64,
    /// Re-solve each sortie's order from the dock and back, keeping it when faster.
    /// Default true.
    pub reorder_sorties: bool,
    /// Vehicles sharing the area, ≥ 1 ([`crate::fleet`], `planner plan --vehicles`);
    /// default 1. [`plan`] plans one vehicle and refuses more.
    pub vehicles: usize,
    /// The vehicles' docks `[[x, y], …]` metres: one per vehicle, or one shared by all.
    /// Default: `start` (or the default start) for every vehicle.
    pub docks: Option<Vec<[f64; 2]>>,
    /// Least distance between two vehicles at the same time, metres, ≥ 0. Default 5 m:
    /// twice a BlueROV2's length and the USBL fixes' scatter. Regions share their borders
    /// (a buffer would leave water unswept): launches and directions are chosen to keep
    /// the vehicles this far apart, checked on the timed paths (plan.json
    /// `closest_approach_m`, `separation_held`).
    pub separation_m: f64,
}

// The plan's GTSP budget lives with the solver's other budgets.
pub use crate::gtsp::{
    PLAN_ITERATIONS_BASE, PLAN_ITERATIONS_FULL_SWEEPS, PLAN_ITERATIONS_PER_SWEEP,
    PLAN_ITERATIONS_PER_SWEEP_LARGE, default_gtsp_iterations,
};

impl Default for PlanOptions {
    fn default() -> Self {
        Self {
            footprint_m: None,
            decomposition: DecompositionKind::MinTurn,
            transitions: TransitionKind::GridAstar,
            grid_m: 0.5,
            smooth_transitions: true,
            turn_radius_m: None,
            start: None,
            open: false,
            end: None,
            edge_passes: true,
            edge_pass_min_gain: 2.0,
            edge_pass_min_fill: 0.25,
            overlap: 0.0,
            boundary_margin_m: 0.0,
            seed: 1,
            gtsp_iterations: None,
            time_limit_s: None,
            endurance_s: None,
            reserve: 0.1,
            speed_mps: 0.3,
            accel_mps2: 0.1,
            corner_angle_deg: 45.0,
            reorder_sorties: true,
            vehicles: 1,
            docks: None,
            separation_m: 5.0,
        }
    }
}

/// A params file holding a `[planner]` section.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PlannerSection {
    #[serde(default)]
    pub planner: PlanOptions,
}

impl PlanOptions {
    /// The time model of sorties and fleets.
    pub fn time_model(&self) -> crate::timing::TimeModel {
        crate::timing::TimeModel {
            speed_mps: self.speed_mps,
            accel_mps2: self.accel_mps2,
            corner_angle_deg: self.corner_angle_deg,
        }
    }

    /// The sortie split's options for an endurance of `endurance_s`.
    pub fn sortie_options(&self, endurance_s: f64) -> crate::sortie::SortieOptions {
        crate::sortie::SortieOptions {
            endurance_s,
            reserve: self.reserve,
            time: self.time_model(),
            reorder: self.reorder_sorties,
            seed: self.seed,
        }
    }

    /// Reads the `[planner]` section of a TOML file (other sections are ignored, so a
    /// mission file can hold it too).
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, PlanError> {
        let text = std::fs::read_to_string(path).map_err(|e| PlanError::Options {
            detail: format!("{}: {e}", path.display()),
        })?;
        let v: toml::Table = toml::from_str(&text).map_err(|e| PlanError::Options {
            detail: format!("{}: {e}", path.display()),
        })?;
        match v.get("planner") {
            None => Ok(Self::default()),
            Some(section) => {
                section
                    .clone()
                    .try_into()
                    .map_err(|e: toml::de::Error| PlanError::Options {
                        detail: format!("{}: [planner]: {e}", path.display()),
                    })
            }
        }
    }
}

/// Why no plan could be made.
#[derive(Debug, thiserror::Error)]
pub enum PlanError {
    #[error(transparent)]
    Decompose(#[from] DecomposeError),
    #[error("workspace {name}: transitions: {source}")]
    Transition {
        name: String,
        #[source]
        source: TransitionError,
    },
    #[error("workspace {name}: GTSP: {source}")]
    Gtsp {
        name: String,
        #[source]
        source: GtspError,
    },
    #[error("planner options: {detail}")]
    Options { detail: String },
    #[error(transparent)]
    Margin(#[from] crate::margin::MarginError),
    #[error("workspace {name}: sorties: {source}")]
    Sortie {
        name: String,
        #[source]
        source: crate::sortie::SortieError,
    },
}

pub use crate::transition::UNREACHABLE_M;

/// Plans with progress bars hidden.
pub fn plan(ws: &Workspace, opts: &PlanOptions) -> Result<Plan, PlanError> {
    plan_with_progress(ws, opts, false)
}

/// The whole pipeline; `progress` shows bars on stderr for the cost matrix and the GTSP.
pub fn plan_with_progress(
    ws_in: &Workspace,
    opts: &PlanOptions,
    progress: bool,
) -> Result<Plan, PlanError> {
    plan_region(ws_in, None, opts, progress)
}

/// The pipeline for the sweeps of `ws_in`, with the dock and the transitions anywhere in
/// the free water of `transit` (default `ws_in` itself): one vehicle's region of a fleet
/// ([`crate::fleet`]), reached from a dock outside it and routed around its neighbours'
/// islands. The plan's workspace, cells and planned coverage are the region's.
pub fn plan_region(
    ws_in: &Workspace,
    transit: Option<&Workspace>,
    opts: &PlanOptions,
    progress: bool,
) -> Result<Plan, PlanError> {
    let mut timings_ms = BTreeMap::new();
    let mut notes = Vec::new();
    let mut clock = Instant::now();
    let mut lap = |name: &str, timings: &mut BTreeMap<String, f64>| {
        timings.insert(name.to_string(), clock.elapsed().as_secs_f64() * 1e3);
        clock = Instant::now();
    };
    check_options(opts)?;

    // 1. Workspace (footprint override), grown past an open-water boundary by the
    // margin, and free space. `area` is what the plan covers and is measured against;
    // `ws` what it is planned on.
    let mut area = ws_in.clone();
    if let Some(f) = opts.footprint_m {
        area.footprint_m = f;
    }
    let margin_m = if crate::margin::applies(&area, opts.boundary_margin_m) {
        if transit.is_some() {
            return Err(PlanError::Options {
                detail: format!(
                    "boundary_margin_m = {} m with several vehicles: a fleet's regions are \
                     not grown yet; plan one vehicle, or set boundary_margin_m = 0",
                    opts.boundary_margin_m
                ),
            });
        }
        opts.boundary_margin_m
    } else {
        if opts.boundary_margin_m > 0.0 {
            let note = format!(
                "boundary_margin_m = {} m not applied: the boundary of {} is a wall \
                 (set boundary_open_water = true in the workspace file if it is open water)",
                opts.boundary_margin_m, area.name
            );
            tracing::warn!("{note}");
            notes.push(note);
        }
        0.0
    };
    let ws = crate::margin::grow_boundary(&area, margin_m)?;
    let area_fs;
    let fs = FreeSpace::new(&ws);
    let cover_fs: &FreeSpace = if margin_m > 0.0 {
        area_fs = FreeSpace::with_clearance(&area.polygon, area.footprint_m / 2.0);
        &area_fs
    } else {
        &fs
    };
    let transit_fs;
    let tfs: &FreeSpace = match transit {
        Some(t) => {
            transit_fs = FreeSpace::with_clearance(&t.polygon, ws.footprint_m / 2.0);
            &transit_fs
        }
        None => &fs,
    };
    let region = RegionIndex::new(&tfs.region);
    lap("free_space", &mut timings_ms);

    // 2. Decomposition and sweeps, then edge passes where the sweeps leave water unswept.
    let dec = decompose(&ws, opts.decomposition)?;
    lap("decomposition", &mut timings_ms);
    // The cells and their directions are the decomposition's; a side overlap only spaces
    // each cell's sweeps closer.
    let base_sweeps = if opts.overlap > 0.0 {
        OverlappingSweeps {
            overlap: opts.overlap,
        }
        .sweeps(&ws, &dec.cells)
    } else {
        dec.sweeps.clone()
    };
    let mut sweeps = base_sweeps.clone();
    if opts.edge_passes {
        let w = ws.footprint_m;
        let criteria = EdgePassCriteria {
            min_gain_m2: opts.edge_pass_min_gain * w * w,
            min_fill: opts.edge_pass_min_fill,
        };
        sweeps.extend(edge_passes(&ws, &dec.cells, &base_sweeps, &criteria));
        lap("edge_passes", &mut timings_ms);
    }
    let edge_pass_indices: Vec<usize> = (base_sweeps.len()..sweeps.len()).collect();
    let sweeps = &sweeps;
    let set = SweepSet {
        ws: &area,
        fs: cover_fs,
        region: &region,
        cells: &dec.cells,
        sweeps,
        edge_pass_indices,
        start_heading_rad: None,
        measure_coverage: true,
    };
    let mut plan = plan_sweeps_in(&set, tfs, opts, progress, timings_ms, notes)?;
    plan.decomposition_winner = dec.winner.clone();
    if margin_m > 0.0 {
        plan.boundary_margin_m = margin_m;
        plan.planned_boundary = Some(polygon_serde::ring_to_vec(ws.polygon.exterior()));
    }
    Ok(plan)
}

/// Sweeps made by some stage before (the pipeline's decomposition, or
/// [`crate::replan`]'s remainder) and the free space they are ordered and joined in:
/// what [`plan_sweeps`] turns into a [`Plan`].
pub(crate) struct SweepSet<'a> {
    /// The workspace the plan is written for (plan.json's geometry, the name in errors).
    pub ws: &'a Workspace,
    /// Its free space: transitions are routed in it, and coverage measured against it.
    pub fs: &'a FreeSpace,
    pub region: &'a RegionIndex,
    pub cells: &'a [crate::types::Cell],
    pub sweeps: &'a [Sweep],
    /// Indices into `sweeps` of the edge passes.
    pub edge_pass_indices: Vec<usize>,
    /// Heading of the vehicle at the start, rad (used by heading-aware transitions).
    pub start_heading_rad: Option<f64>,
    /// Measure `planned_coverage` against `fs.water` (a caller that measures it otherwise
    /// leaves it 0 and saves the raster).
    pub measure_coverage: bool,
}

/// Steps 3–7 of the pipeline: GTSP nodes, transition costs, tour, routed path, planned
/// coverage, sorties. `timings_ms` and `notes` carry on those of the stages before.
pub(crate) fn plan_sweeps(
    set: &SweepSet<'_>,
    opts: &PlanOptions,
    progress: bool,
    timings_ms: BTreeMap<String, f64>,
    notes: Vec<String>,
) -> Result<Plan, PlanError> {
    plan_sweeps_in(set, set.fs, opts, progress, timings_ms, notes)
}

/// [`plan_sweeps`] with the dock and the transitions in the free space `tfs` (a fleet's
/// whole area, [`plan_region`]) while coverage is measured against `set.fs` (the region).
/// `set.region` indexes `tfs.region`.
fn plan_sweeps_in(
    set: &SweepSet<'_>,
    tfs: &FreeSpace,
    opts: &PlanOptions,
    progress: bool,
    mut timings_ms: BTreeMap<String, f64>,
    mut notes: Vec<String>,
) -> Result<Plan, PlanError> {
    let (ws, fs, region, sweeps) = (set.ws, set.fs, set.region, set.sweeps);
    let edge_pass_indices = set.edge_pass_indices.clone();
    let mut clock = Instant::now();
    let mut lap = |name: &str, timings: &mut BTreeMap<String, f64>| {
        timings.insert(name.to_string(), clock.elapsed().as_secs_f64() * 1e3);
        clock = Instant::now();
    };

    // 3. GTSP nodes: dock, the two directions of every sweep, the end of an open path.
    let start = match opts.start {
        Some([x, y]) => clamp_into(region, Point { x, y }, "start", &mut notes),
        // The boundary point is outside the region by construction: clamp silently.
        None => {
            let p = default_start(tfs, &sweeps[0]);
            region.clamp(p).unwrap_or(p)
        }
    };
    let end = opts
        .end
        .map(|[x, y]| clamp_into(region, Point { x, y }, "end", &mut notes));
    let nodes = Nodes::new(sweeps, start, if opts.open { end } else { None });
    let (mut departures, arrivals) = nodes.poses();
    departures[0].heading_rad = set.start_heading_rad;
    let radius = opts.turn_radius_m.unwrap_or(ws.footprint_m / 2.0);
    let strategy = transition::strategy(
        opts.transitions,
        opts.grid_m,
        opts.smooth_transitions,
        radius,
    );
    let bar = bar(progress, "transition costs");
    let table = strategy
        .prepare(tfs, &departures, &arrivals, &bar)
        .map_err(|source| PlanError::Transition {
            name: ws.name.clone(),
            source,
        })?;
    bar.finish_and_clear();
    let (mut inst, mut bounds) =
        nodes
            .instance(&ws.name, table.as_ref())
            .map_err(|source| PlanError::Gtsp {
                name: ws.name.clone(),
                source,
            })?;
    lap("transition_costs", &mut timings_ms);

    // 4. GTSP, on a deterministic budget; far transitions the tours use are made exact
    // on demand (sparse tables only).
    let iterations = opts
        .gtsp_iterations
        .unwrap_or_else(|| default_gtsp_iterations(sweeps.len()));
    let solve_opts = SolveOptions {
        seed: opts.seed,
        iterations,
        time_limit: opts.time_limit_s.map(Duration::from_secs_f64),
        target_cost: None,
        warm_start: None,
        progress,
    };
    let mut exact = |arcs: &[(usize, usize)]| -> Vec<f64> {
        table
            .exact_costs_m(arcs)
            .into_iter()
            .map(|c| c.unwrap_or(UNREACHABLE_M))
            .collect()
    };
    let (tour, lazy) = gtsp::lazy::solve_lazy(
        &gtsp::AlnsSolver::default(),
        &mut inst,
        &mut bounds,
        &mut exact,
        &solve_opts,
    );
    if lazy.resolved > 0 {
        tracing::debug!(
            rounds = lazy.rounds,
            resolved = lazy.resolved,
            "far transitions made exact for the tour"
        );
    }
    inst.check_tour(&tour.nodes)
        .map_err(|source| PlanError::Gtsp {
            name: ws.name.clone(),
            source,
        })?;
    lap("gtsp", &mut timings_ms);

    // 5. The path: transitions routed (in parallel), sweeps in tour order.
    let order = nodes.path_order(&tour.nodes);
    let pairs: Vec<(usize, usize)> = order.windows(2).map(|w| (w[0], w[1])).collect();
    let routes: Vec<(Transition, bool)> = {
        use rayon::prelude::*;
        pairs
            .par_iter()
            .map(|&(u, v)| match table.route(u, v) {
                Some(t) => (t, true),
                None => {
                    let (a, b) = (departures[u].pos, arrivals[v].pos);
                    let length_m = (a.x - b.x).hypot(a.y - b.y);
                    (
                        Transition {
                            path: vec![a, b],
                            length_m,
                        },
                        false,
                    )
                }
            })
            .collect()
    };
    let mut path: Vec<Point> = vec![departures[order[0]].pos];
    let mut legs = Vec::new();
    let (mut sweep_len, mut trans_len) = (0.0, 0.0);
    let (mut leaving_region, mut leaving_water, mut unroutable) = (0, 0, 0);
    let water = FreeSpace::with_clearance(&tfs.water, 0.0);
    let water_idx = RegionIndex::new(&water.region);
    // The sets the authoritative tests accept (grown by their tolerance), indexed: paths
    // along the region's boundary (between sweep ends) pass here instead of in geo's
    // predicates, which cost milliseconds each at survey scale.
    let region_tol = RegionIndex::new(tfs.tolerant_region());
    let water_tol = RegionIndex::new(water.tolerant_region());
    for (&(_, v), (t, routed)) in pairs.iter().zip(&routes) {
        let s = path.len() - 1;
        path.extend(t.path.iter().skip(1).copied());
        if path.len() - 1 == s {
            path.push(t.path[0]); // zero-length transition still gets a leg of two points
        }
        legs.push(Leg {
            kind: LegKind::Transition,
            start: s,
            end: path.len() - 1,
            sweep: None,
            dir: None,
            length_m: t.length_m,
        });
        trans_len += t.length_m;
        unroutable += usize::from(!routed);
        if !(region.contains_path(&t.path)
            || region_tol.contains_path(&t.path)
            || tfs.contains_path(&t.path))
        {
            leaving_region += 1;
        }
        if !(water_idx.contains_path(&t.path)
            || water_tol.contains_path(&t.path)
            || water.contains_path(&t.path))
        {
            leaving_water += 1;
        }
        if let Some((sweep, dir)) = nodes.sweep_of(v) {
            let (a, b) = sweeps[sweep].endpoints(dir);
            let s = path.len() - 1;
            debug_assert_eq!(path[s], a);
            path.push(b);
            let l = sweeps[sweep].length_m();
            legs.push(Leg {
                kind: LegKind::Sweep,
                start: s,
                end: s + 1,
                sweep: Some(sweep),
                dir: Some(dir),
                length_m: l,
            });
            sweep_len += l;
        }
    }
    if unroutable > 0 {
        notes.push(format!(
            "{unroutable} transition(s) have no path in free space (the free region has \
             several components): drawn as straight lines"
        ));
        tracing::warn!(unroutable, "transitions without a path in free space");
    }
    lap("path", &mut timings_ms);

    // 6. Planned coverage against the unshrunk free water.
    let planned_coverage = if set.measure_coverage {
        crate::coverage::coverage(&fs.water, &path, ws.footprint_m / 2.0).coverage
    } else {
        0.0
    };
    lap("coverage", &mut timings_ms);

    // 7. Sorties from the dock when the endurance is limited ([`crate::sortie`]).
    let sorties = match opts.endurance_s {
        None => None,
        Some(endurance_s) => {
            let tour = crate::sortie::Tour {
                name: &ws.name,
                path: &path,
                legs: &legs,
                sweeps,
                table: table.as_ref(),
                water: &fs.water,
                footprint_m: ws.footprint_m,
            };
            let s = crate::sortie::plan_sorties(&tour, &opts.sortie_options(endurance_s)).map_err(
                |source| PlanError::Sortie {
                    name: ws.name.clone(),
                    source,
                },
            )?;
            lap("sorties", &mut timings_ms);
            Some(s)
        }
    };
    let total: f64 = timings_ms.values().sum();
    timings_ms.insert("total".to_string(), total);

    Ok(Plan {
        workspace: WorkspaceGeometry {
            name: ws.name.clone(),
            footprint_m: ws.footprint_m,
            boundary: polygon_serde::ring_to_vec(ws.polygon.exterior()),
            obstacles: ws
                .polygon
                .interiors()
                .iter()
                .map(polygon_serde::ring_to_vec)
                .collect(),
        },
        decomposition: opts.decomposition.name().to_string(),
        // Set by the caller that decomposed (replan's remainder has no single winner).
        decomposition_winner: String::new(),
        transitions: strategy.name().to_string(),
        num_sweeps: sweeps.len(),
        num_turns: sweeps.len().saturating_sub(1),
        num_edge_passes: edge_pass_indices.len(),
        edge_passes: edge_pass_indices,
        sweep_length_m: sweep_len,
        transition_length_m: trans_len,
        path_length_m: sweep_len + trans_len,
        path: path.iter().map(|p| [p.x, p.y]).collect(),
        legs,
        cells: set.cells.to_vec(),
        sweeps: sweeps
            .iter()
            .map(|s| [[s.a.x, s.a.y], [s.b.x, s.b.y]])
            .collect(),
        planned_coverage,
        transitions_leaving_free_water: leaving_region,
        closed: !opts.open,
        origin: ws.origin,
        timings_ms,
        transition_lengths: table.length_basis(),
        transitions_leaving_water: leaving_water,
        start: [start.x, start.y],
        end: end.filter(|_| opts.open).map(|p| [p.x, p.y]),
        tour_cost_m: tour.cost,
        seed: opts.seed,
        notes,
        boundary_margin_m: 0.0,
        planned_boundary: None,
        sorties,
    })
}

fn check_options(opts: &PlanOptions) -> Result<(), PlanError> {
    let bad = |detail: String| Err(PlanError::Options { detail });
    if let Some(f) = opts.footprint_m
        && !(f.is_finite() && f > 0.0)
    {
        return bad(format!(
            "footprint_m must be a positive number of metres, got {f}"
        ));
    }
    if !(opts.grid_m.is_finite() && opts.grid_m > 0.0) {
        return bad(format!(
            "grid_m must be a positive number of metres, got {}",
            opts.grid_m
        ));
    }
    if let Some(r) = opts.turn_radius_m
        && !(r.is_finite() && r > 0.0)
    {
        return bad(format!(
            "turn_radius_m must be a positive number of metres, got {r}"
        ));
    }
    if !(opts.edge_pass_min_gain.is_finite() && opts.edge_pass_min_gain >= 0.0) {
        return bad(format!(
            "edge_pass_min_gain must be a non-negative number of footprints², got {}",
            opts.edge_pass_min_gain
        ));
    }
    if !(opts.overlap.is_finite() && (0.0..=crate::sweep::MAX_OVERLAP).contains(&opts.overlap)) {
        return bad(format!(
            "overlap must be a fraction of the footprint in [0, {}], got {}",
            crate::sweep::MAX_OVERLAP,
            opts.overlap
        ));
    }
    if !(opts.boundary_margin_m.is_finite() && opts.boundary_margin_m >= 0.0) {
        return bad(format!(
            "boundary_margin_m must be a non-negative number of metres, got {}",
            opts.boundary_margin_m
        ));
    }
    if !(0.0..=1.0).contains(&opts.edge_pass_min_fill) {
        return bad(format!(
            "edge_pass_min_fill must lie in [0, 1], got {}",
            opts.edge_pass_min_fill
        ));
    }
    if let Some(t) = opts.time_limit_s
        && !(t.is_finite() && t > 0.0)
    {
        return bad(format!(
            "time_limit_s must be a positive number of seconds, got {t}"
        ));
    }
    if opts.gtsp_iterations == Some(0) {
        return bad("gtsp_iterations must be at least 1".into());
    }
    if opts.vehicles != 1 {
        return bad(format!(
            "vehicles = {}: plan() plans one vehicle; plan a fleet with planner::fleet \
             (`planner plan --vehicles N`)",
            opts.vehicles
        ));
    }
    if let Some(e) = opts.endurance_s {
        if !(e.is_finite() && e > 0.0) {
            return bad(format!(
                "endurance_s must be a positive number of seconds, got {e}"
            ));
        }
        if opts.open {
            return bad(
                "sorties (endurance_s) start and end at the dock: they need a closed tour, \
                 not --open"
                    .into(),
            );
        }
    }
    if !(0.0..1.0).contains(&opts.reserve) {
        return bad(format!("reserve must lie in [0, 1), got {}", opts.reserve));
    }
    if let Err(detail) = opts.time_model().validate() {
        return bad(detail);
    }
    if !(opts.separation_m.is_finite() && opts.separation_m >= 0.0) {
        return bad(format!(
            "separation_m must be a non-negative number of metres, got {}",
            opts.separation_m
        ));
    }
    if opts.open && opts.end.is_none() {
        return bad("an open path (--open) needs an end point (--end x,y)".into());
    }
    if !opts.open && opts.end.is_some() {
        return bad("an end point (--end) is only used with --open".into());
    }
    for (what, p) in [("start", opts.start), ("end", opts.end)] {
        if let Some([x, y]) = p
            && !(x.is_finite() && y.is_finite())
        {
            return bad(format!("{what} point must be finite, got [{x}, {y}]"));
        }
    }
    Ok(())
}

/// The workspace boundary point (exterior or obstacle) nearest the first sweep's start.
fn default_start(fs: &FreeSpace, first: &Sweep) -> Point {
    let water = RegionIndex::new(&geo::MultiPolygon(vec![fs.water.clone()]));
    water.closest_boundary_point(first.a).unwrap_or(first.a)
}

/// `p` moved to the nearest point of the free region if it lies outside (with a note).
fn clamp_into(region: &RegionIndex, p: Point, what: &str, notes: &mut Vec<String>) -> Point {
    let q = region.clamp(p).unwrap_or(p);
    let moved = (q.x - p.x).hypot(q.y - p.y);
    if moved > 1e-9 {
        let msg = format!(
            "{what} point ({:.3}, {:.3}) is outside the free region; moved {moved:.3} m to ({:.3}, {:.3})",
            p.x, p.y, q.x, q.y
        );
        tracing::debug!("{msg}");
        notes.push(msg);
    }
    q
}

fn bar(show: bool, what: &'static str) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::new(0).with_message(what);
    b.set_style(
        ProgressStyle::with_template("{msg:>18} [{bar:30}] {pos}/{len} searches ({eta})")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    b
}

/// The GTSP node set of a plan.
struct Nodes<'a> {
    sweeps: &'a [Sweep],
    start: Point,
    end: Option<Point>,
}

impl<'a> Nodes<'a> {
    fn new(sweeps: &'a [Sweep], start: Point, end: Option<Point>) -> Self {
        Self { sweeps, start, end }
    }

    fn len(&self) -> usize {
        1 + 2 * self.sweeps.len() + usize::from(self.end.is_some())
    }

    fn end_node(&self) -> Option<usize> {
        self.end.map(|_| 1 + 2 * self.sweeps.len())
    }

    /// The sweep and direction of node `u`, if it is a sweep node.
    fn sweep_of(&self, u: usize) -> Option<(usize, SweepDir)> {
        (u >= 1 && u <= 2 * self.sweeps.len()).then(|| {
            let k = (u - 1) / 2;
            let dir = if (u - 1).is_multiple_of(2) {
                SweepDir::Forward
            } else {
                SweepDir::Reverse
            };
            (k, dir)
        })
    }

    /// Exit pose (departure) and entry pose (arrival) of every node.
    fn poses(&self) -> (Vec<Pose>, Vec<Pose>) {
        let n = self.len();
        let mut dep = Vec::with_capacity(n);
        let mut arr = Vec::with_capacity(n);
        let fixed = |p: Point| Pose {
            pos: p,
            heading_rad: None,
        };
        dep.push(fixed(self.start));
        arr.push(fixed(self.start));
        for u in 1..=2 * self.sweeps.len() {
            let (k, dir) = self.sweep_of(u).unwrap();
            let (a, b) = self.sweeps[k].endpoints(dir);
            let h = (b.y - a.y).atan2(b.x - a.x);
            dep.push(Pose {
                pos: b,
                heading_rad: Some(h),
            });
            arr.push(Pose {
                pos: a,
                heading_rad: Some(h),
            });
        }
        if let Some(e) = self.end {
            dep.push(fixed(e));
            arr.push(fixed(e));
        }
        (dep, arr)
    }

    fn clusters(&self) -> Vec<Vec<usize>> {
        let mut c = vec![vec![0]];
        c.extend((0..self.sweeps.len()).map(|k| vec![1 + 2 * k, 2 + 2 * k]));
        if let Some(e) = self.end_node() {
            c.push(vec![e]);
        }
        c
    }

    /// The GTSP instance and which of its arcs hold only lower bounds (far pairs of a
    /// sparse table; none for a dense one).
    fn instance(
        &self,
        name: &str,
        table: &dyn transition::TransitionTable,
    ) -> Result<(GtspInstance, BoundArcs), GtspError> {
        let n = self.len();
        let cluster_of: Vec<usize> = {
            let mut v = vec![0; n];
            for (c, members) in self.clusters().iter().enumerate() {
                for &u in members {
                    v[u] = c;
                }
            }
            v
        };
        let end = self.end_node();
        // The open path's end node: its arcs are fixed, never transitions.
        let fixed = |u: usize, v: usize| match (Some(u) == end, Some(v) == end) {
            (true, _) if v == 0 => Some(0.0),
            (true, _) => Some(gtsp::FORBIDDEN),
            (false, true) if u == 0 && n > 2 => Some(gtsp::FORBIDDEN),
            _ => None,
        };
        let sparse = table.is_sparse();
        if sparse && let Some((from, to)) = table.bound_points() {
            // Survey scale: the near arcs only, bounds from the points (no n × n matrix).
            let pt = |p: &Point| [p.x, p.y];
            let mut arcs: Vec<(usize, usize, f64)> = table
                .near_costs()
                .into_iter()
                .filter(|&(u, v, _)| cluster_of[u] != cluster_of[v] && fixed(u, v).is_none())
                .map(|(u, v, c)| (u, v, c.unwrap_or(UNREACHABLE_M)))
                .collect();
            let mut closed = Vec::new();
            if let Some(e) = end {
                closed.push(e);
                arcs.extend([(e, 0, 0.0)]);
                if let Some(c) = fixed(0, e) {
                    arcs.push((0, e, c));
                }
            }
            let costs = gtsp::SparseCosts::new(
                from.iter().map(pt).collect(),
                to.iter().map(pt).collect(),
                closed,
                arcs,
            )?;
            return Ok((
                GtspInstance::new_sparse(name, n, self.clusters(), costs)?,
                BoundArcs::none(),
            ));
        }
        let mut dist = vec![gtsp::FORBIDDEN; n * n];
        let mut bounds = BoundArcs::new(n);
        for u in 0..n {
            for v in 0..n {
                if cluster_of[u] == cluster_of[v] {
                    continue;
                }
                dist[u * n + v] = match fixed(u, v) {
                    Some(c) => c,
                    None if sparse => {
                        bounds.set(u, v, true);
                        table.lower_bound_m(u, v)
                    }
                    None => table.cost_m(u, v).unwrap_or(UNREACHABLE_M),
                };
            }
        }
        for (u, v, c) in table.near_costs() {
            if cluster_of[u] != cluster_of[v] && fixed(u, v).is_none() {
                dist[u * n + v] = c.unwrap_or(UNREACHABLE_M);
                bounds.set(u, v, false);
            }
        }
        Ok((GtspInstance::new(name, n, self.clusters(), dist)?, bounds))
    }

    /// The tour as a node sequence from the dock along the path: closed tours come back
    /// to the dock, open ones end at the end node.
    fn path_order(&self, tour: &[usize]) -> Vec<usize> {
        let k = tour.iter().position(|&u| u == 0).unwrap_or(0);
        let mut order: Vec<usize> = tour[k..].iter().chain(&tour[..k]).copied().collect();
        match self.end_node() {
            // end → dock is the free closing arc, so the end node is last; should the
            // solver have broken that arc, the path still ends there.
            Some(e) => {
                order.retain(|&u| u != e);
                order.push(e);
            }
            None => order.push(0),
        }
        order
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::workspace::{LoadOptions, load};

    fn seed(name: &str) -> Workspace {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../params/workspaces")
            .join(format!("{name}.toml"));
        load(&path, &LoadOptions::default()).unwrap().workspace
    }

    fn opts(t: TransitionKind) -> PlanOptions {
        PlanOptions {
            transitions: t,
            ..PlanOptions::default()
        }
    }

    fn pt(p: [f64; 2]) -> Point {
        Point { x: p[0], y: p[1] }
    }

    /// The tour visits every cluster once: every sweep appears exactly once, whole (its
    /// two endpoints, one after the other), legs alternate and join up, and a closed path
    /// starts and ends at the dock.
    fn check_structure(p: &Plan) {
        let mut seen = vec![0usize; p.num_sweeps];
        assert_eq!(p.legs.first().unwrap().start, 0);
        assert_eq!(p.legs.last().unwrap().end, p.path.len() - 1);
        for (i, leg) in p.legs.iter().enumerate() {
            let want = if i % 2 == 0 {
                LegKind::Transition
            } else {
                LegKind::Sweep
            };
            assert_eq!(leg.kind, want, "leg {i}");
            if i > 0 {
                assert_eq!(leg.start, p.legs[i - 1].end);
            }
            if let Some(k) = leg.sweep {
                seen[k] += 1;
                let [a, b] = p.sweeps[k];
                let (s, e) = (p.path[leg.start], p.path[leg.end]);
                assert_eq!(leg.end, leg.start + 1);
                assert!(
                    (s == a && e == b) || (s == b && e == a),
                    "sweep {k} not whole"
                );
            }
        }
        assert!(seen.iter().all(|&n| n == 1), "sweep visits {seen:?}");
        assert_eq!(p.legs.len(), 2 * p.num_sweeps + 1);
        assert_eq!(p.path[0], p.start);
        if p.closed {
            assert_eq!(*p.path.last().unwrap(), p.start);
        }
        let total: f64 = p.legs.iter().map(|l| l.length_m).sum();
        assert!((total - p.path_length_m).abs() < 1e-6);
    }

    #[test]
    fn seed_plans_are_whole_stay_in_free_water_and_cover() {
        for name in ["fig8-left", "fig5", "fig8-right"] {
            let ws = seed(name);
            let fs = FreeSpace::new(&ws);
            for t in [TransitionKind::GridAstar, TransitionKind::Visibility] {
                let p = plan(&ws, &opts(t)).unwrap();
                check_structure(&p);
                assert_eq!(p.transitions_leaving_free_water, 0, "{name} {t}");
                assert_eq!(p.transitions_leaving_water, 0, "{name} {t}");
                for leg in &p.legs {
                    let seg: Vec<Point> =
                        p.path[leg.start..=leg.end].iter().map(|&q| pt(q)).collect();
                    assert!(
                        fs.contains_path(&seg),
                        "{name} {t}: {:?} leg leaves free space",
                        leg.kind
                    );
                }
                assert!(
                    p.planned_coverage >= 0.97,
                    "{name} {t}: {}",
                    p.planned_coverage
                );
                assert!(p.notes.is_empty(), "{:?}", p.notes);
            }
        }
    }

    /// Survey scale (params/workspaces/survey-0.25km2: 500 m, three islands, ~800
    /// sweeps): the sparse transition table and the lazy GTSP give a whole plan whose every
    /// leg stays in free water, with a small GTSP budget to keep the test quick.
    #[test]
    fn survey_scale_plans_are_whole_and_stay_in_free_water() {
        let ws = seed("survey-0.25km2");
        let o = PlanOptions {
            gtsp_iterations: Some(300),
            ..PlanOptions::default()
        };
        let p = plan(&ws, &o).unwrap();
        assert!(p.num_sweeps > 700, "{}", p.num_sweeps);
        check_structure(&p);
        assert_eq!(p.transitions_leaving_free_water, 0);
        assert_eq!(p.transitions_leaving_water, 0);
        let fs = FreeSpace::new(&ws);
        for leg in &p.legs {
            let seg: Vec<Point> = p.path[leg.start..=leg.end].iter().map(|&q| pt(q)).collect();
            assert!(
                fs.contains_path(&seg),
                "{:?} leg leaves free space",
                leg.kind
            );
        }
        // Transitions are short hops: the plan is almost all sweeping.
        assert!(p.transition_length_m < 0.02 * p.sweep_length_m);
        assert!(p.planned_coverage >= 0.99, "{}", p.planned_coverage);
    }

    /// Same seed and budget, same plan: the search ends on its iteration budget, never on
    /// the wall clock (no safety cap by default).
    #[test]
    fn the_gtsp_budget_is_deterministic_and_the_time_cap_off_by_default() {
        assert_eq!(PlanOptions::default().time_limit_s, None);
        let ws = seed("fig8-right");
        let o = PlanOptions {
            gtsp_iterations: Some(2000),
            ..PlanOptions::default()
        };
        let a = plan(&ws, &o).unwrap();
        let b = plan(&ws, &o).unwrap();
        assert_eq!(a.path, b.path);
        assert_eq!(a.tour_cost_m, b.tour_cost_m);
    }

    /// `[planner] overlap`: more sweeps, closer, over the same cells; the path longer by
    /// about 1/(1 − overlap) and the planned coverage kept; out of range is an error.
    #[test]
    fn side_overlap_adds_sweeps_over_the_same_cells() {
        let ws = seed("fig8-left");
        let base = plan(&ws, &opts(TransitionKind::Visibility)).unwrap();
        let o = plan(
            &ws,
            &PlanOptions {
                overlap: 0.3,
                ..opts(TransitionKind::Visibility)
            },
        )
        .unwrap();
        assert_eq!(o.cells.len(), base.cells.len());
        let sweeps = |p: &Plan| p.num_sweeps - p.num_edge_passes;
        assert!(
            sweeps(&o) as f64 >= 1.3 * sweeps(&base) as f64,
            "{} vs {}",
            sweeps(&o),
            sweeps(&base)
        );
        let ratio = o.sweep_length_m / base.sweep_length_m;
        assert!((1.25..1.6).contains(&ratio), "sweep length x{ratio}");
        assert!(o.planned_coverage >= base.planned_coverage - 0.005);
        for bad in [-0.1, 0.96, f64::NAN] {
            let e = plan(
                &ws,
                &PlanOptions {
                    overlap: bad,
                    ..opts(TransitionKind::Visibility)
                },
            )
            .unwrap_err();
            assert!(e.to_string().contains("overlap"), "{e}");
        }
    }

    #[test]
    fn edge_passes_buy_coverage_and_can_be_left_out() {
        // fig8-right's shallow apex, its 1 : 8 edge and the obstacle sides leave ~5 % of
        // the water beside the sweeps R alone; the edge passes sweep most of it.
        let ws = seed("fig8-right");
        let with = plan(&ws, &opts(TransitionKind::Visibility)).unwrap();
        let without = plan(
            &ws,
            &PlanOptions {
                edge_passes: false,
                ..opts(TransitionKind::Visibility)
            },
        )
        .unwrap();
        let dec = decompose(&ws, DecompositionKind::MinTurn).unwrap();
        assert_eq!(without.num_edge_passes, 0);
        assert_eq!(without.num_sweeps, dec.sweeps.len());
        assert!(with.num_edge_passes > 0);
        assert_eq!(with.num_sweeps, dec.sweeps.len() + with.num_edge_passes);
        assert_eq!(
            with.edge_passes,
            (dec.sweeps.len()..with.num_sweeps).collect::<Vec<_>>()
        );
        // The parallel sweeps come first, unchanged.
        for (k, s) in dec.sweeps.iter().enumerate() {
            assert_eq!(with.sweeps[k], [[s.a.x, s.a.y], [s.b.x, s.b.y]]);
        }
        assert!(
            without.planned_coverage < 0.96 && with.planned_coverage > 0.98,
            "{} → {}",
            without.planned_coverage,
            with.planned_coverage
        );
        // Each pass is worth its turn: far fewer passes than sweeps.
        assert!(with.num_edge_passes * 4 < dec.sweeps.len());
    }

    #[test]
    fn visibility_is_never_longer_than_grid_and_dubins_is_counted() {
        let ws = seed("fig8-left");
        let g = plan(&ws, &opts(TransitionKind::GridAstar)).unwrap();
        let v = plan(&ws, &opts(TransitionKind::Visibility)).unwrap();
        let d = plan(&ws, &opts(TransitionKind::Dubins)).unwrap();
        // Same sweeps; exact costs are a lower bound of grid costs (up to the tour search).
        assert_eq!(g.sweeps, v.sweeps);
        assert!(
            v.tour_cost_m <= g.tour_cost_m * 1.01,
            "{} {}",
            v.tour_cost_m,
            g.tour_cost_m
        );
        check_structure(&d);
        // U-turns of radius footprint/2 from sweeps ending on the shrunk boundary bulge out.
        assert!(d.transitions_leaving_free_water > 0);
        assert_eq!(d.transition_lengths, transition::LengthBasis::Dubins);
    }

    #[test]
    fn same_seed_same_plan_and_open_paths_end_at_the_end() {
        let ws = seed("fig8-left");
        let o = opts(TransitionKind::GridAstar);
        let (a, b) = (plan(&ws, &o).unwrap(), plan(&ws, &o).unwrap());
        assert_eq!(a.path, b.path);
        assert_eq!(a.tour_cost_m, b.tour_cost_m);
        let open = PlanOptions {
            open: true,
            start: Some([5.0, 5.0]),
            end: Some([20.0, 30.0]),
            ..o
        };
        let p = plan(&ws, &open).unwrap();
        check_structure(&p);
        assert!(!p.closed);
        assert_eq!(p.path[0], [5.0, 5.0]);
        assert_eq!(*p.path.last().unwrap(), [20.0, 30.0]);
        assert!(p.tour_cost_m < UNREACHABLE_M);
        // A start outside the free region is clamped into it, and said so.
        let out = PlanOptions {
            start: Some([-3.0, 5.0]),
            ..opts(TransitionKind::Visibility)
        };
        let p = plan(&ws, &out).unwrap();
        assert!(FreeSpace::new(&ws).contains_point(pt(p.start)));
        assert_eq!(p.notes.len(), 1, "{:?}", p.notes);
    }

    /// fig5 with an endurance of a fifth of its tour: every sortie starts and ends at the
    /// dock, fits the budget, stays in free water; together they fly every sweep once and
    /// cover what the tour covers; the total is no less than the lower bound.
    #[test]
    fn sorties_fit_the_endurance_fly_every_sweep_once_and_cover() {
        let ws = seed("fig5");
        let one = plan(&ws, &PlanOptions::default()).unwrap();
        let o = PlanOptions {
            endurance_s: Some(1800.0),
            ..PlanOptions::default()
        };
        let p = plan(&ws, &o).unwrap();
        let s = p.sorties.as_ref().expect("sorties");
        assert_eq!(p.path, one.path, "the tour itself is unchanged");
        assert!(s.num_sorties >= 4, "{} sorties", s.num_sorties);
        assert!((s.budget_s - 1800.0 * 0.9).abs() < 1e-9);
        let fs = FreeSpace::new(&ws);
        let mut flown = vec![0usize; p.num_sweeps];
        for x in &s.sorties {
            assert!(x.time_s <= s.budget_s, "sortie {}: {} s", x.index, x.time_s);
            assert_eq!(x.path[0], p.start);
            assert_eq!(*x.path.last().unwrap(), p.start);
            for leg in &x.legs {
                let seg: Vec<Point> = x.path[leg.start..=leg.end].iter().map(|&q| pt(q)).collect();
                assert!(
                    fs.contains_path(&seg),
                    "sortie {} leaves free water",
                    x.index
                );
                if let Some(k) = leg.sweep {
                    flown[k] += 1;
                }
            }
        }
        assert!(flown.iter().all(|&n| n == 1), "{flown:?}");
        let last = s.sorties.last().unwrap().cumulative_coverage;
        assert!(
            (last - p.planned_coverage).abs() < 0.01,
            "{last} vs {}",
            p.planned_coverage
        );
        assert!(s.total_time_s >= s.lower_bound_s && s.total_time_s >= s.single_tour_time_s);
        assert!(s.num_sorties >= s.min_sorties);
        // Indices run 1, 2, … in order.
        assert!(s.sorties.iter().enumerate().all(|(i, x)| x.index == i + 1));
    }

    #[test]
    fn an_endurance_shorter_than_a_sweep_is_a_clear_error() {
        let ws = seed("fig5");
        let o = PlanOptions {
            endurance_s: Some(200.0),
            ..PlanOptions::default()
        };
        let e = plan(&ws, &o).unwrap_err().to_string();
        assert!(
            e.contains("cannot be flown within one sortie") && e.contains("sweep"),
            "{e}"
        );
        let e = plan(
            &ws,
            &PlanOptions {
                endurance_s: Some(-1.0),
                ..PlanOptions::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("endurance_s"), "{e}");
        let e = plan(
            &ws,
            &PlanOptions {
                vehicles: 2,
                ..PlanOptions::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("vehicles"), "{e}");
    }

    #[test]
    fn options_load_from_the_planner_section_and_reject_unknown_keys() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../params/planner/default.toml");
        assert_eq!(
            PlanOptions::from_toml_file(&path).unwrap(),
            PlanOptions::default()
        );
        let dir = tempfile::tempdir().unwrap();
        let bad = dir.path().join("bad.toml");
        std::fs::write(&bad, "[planner]\ngrid = 0.5\n").unwrap();
        let e = PlanOptions::from_toml_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("grid"), "{e}");
        let ws = seed("fig5");
        let e = plan(
            &ws,
            &PlanOptions {
                open: true,
                ..PlanOptions::default()
            },
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("--end"), "{e}");
    }
}
