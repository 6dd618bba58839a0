//! Replanning the rest of a survey around obstacles found on the way (issue 18).
//!
//! The paper plans once, from what the chart shows. When the vehicle finds an obstacle
//! the chart does not hold (a wreck, a mooring block), [`replan`] plans **the rest of the
//! survey** through the same pipeline, from where the vehicle is:
//!
//! 1. *Known water*: the charted water minus every discovered obstacle grown by its
//!    clearance (the caller's navigation uncertainty plus the vehicle's half-size), the
//!    part the vehicle is in. Transitions are routed in its free space (shrunk by half a
//!    footprint, as for charted obstacles), so the way from the vehicle to the first sweep
//!    goes round the new obstacle too. The vehicle's centre therefore keeps clearance +
//!    footprint/2 from a discovered obstacle: the clearance for what the caller does not
//!    know, half a footprint as for every charted obstacle (the swath stays off it).
//! 2. *Covered*: the swath of the flown track (every point within half a footprint of it,
//!    as [`crate::coverage`] counts), the track simplified to
//!    [`ReplanOptions::simplify_footprints`].
//! 3. *Remainder*: known water minus the swath. What no footprint of the vehicle's part of
//!    the free space can reach any more (cut off by the new obstacle) is **unreachable**,
//!    reported as polygons and area, not left to look like missed coverage. What is left
//!    is opened by a disc of [`ReplanOptions::sliver_footprints`] footprints (strips
//!    thinner than that produce no sweeps: the gaps a cross-track error leaves between
//!    flown sweeps) and pieces smaller than [`ReplanOptions::min_piece_footprints2`] are
//!    dropped (a piece must be worth a turn); both are counted as `left_m2`.
//! 4. *Sweeps*: each piece decomposed with the plan's decomposition (min-turn), its cells
//!    filled with parallel sweeps one footprint apart that stay half a footprint off land
//!    and obstacles but run up to the covered water; then edge passes where the sweeps
//!    and the flown track leave water unswept beside shallow edges.
//! 5. *Tour*: the pipeline's GTSP and transitions ([`crate::pipeline`]), an open path from
//!    the vehicle's position to the dock (a closed survey) or to the open survey's end.
//!
//! [`oracle`] plans the survey as if the obstacles had been charted from the start, so
//! callers and tests can compare lengths; [`offline`] flies the sequence offline against
//! worlds of hidden obstacles.
//!
//! The replan is a pure function of the survey (charted workspace, options, dock), the
//! whole flown track, the vehicle's pose and all obstacles discovered so far: it never
//! depends on earlier replans, so an obstacle map that refines an outline simply replans
//! with the new one.

pub mod offline;
mod remainder;

use crate::decompose::cell_from_polygon;
use crate::edge_pass::{EdgePassCriteria, edge_passes};
use crate::freespace::FreeSpace;
use crate::pipeline::{
    PLAN_ITERATIONS_BASE, PLAN_ITERATIONS_PER_SWEEP, PlanError, PlanOptions, SweepSet, plan_sweeps,
};
use crate::sweep::{ParallelSweeps, SweepGenerator};
use crate::transition::TransitionKind;
use crate::transition::region::RegionIndex;
use crate::types::{Cell, Plan, Point, Sweep, Workspace, polygon_serde};
use crate::workspace::{self, LoadOptions, WorkspaceError};
use geo::{Area, BooleanOps, Buffer, Contains, Distance, Euclidean, MultiPolygon, Polygon};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::time::Instant;

pub use remainder::GROW_JOIN_RAD;

/// How a replan treats what is left: the `[replan]` section of params/planner/*.toml.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplanOptions {
    /// Uncovered water thinner than this many footprints produces no sweeps (the
    /// remainder is opened by a disc of this diameter), in [0, 1]. Default 0.5: a strip
    /// narrower than half a footprint is the gap a cross-track error leaves between two
    /// flown sweeps; sweeping it costs a whole line and a turn for less than half a line's
    /// water, and more than half of that line's swath would fall on covered water.
    pub sliver_footprints: f64,
    /// Least area of a remaining piece of water that gets sweeps of its own, and of
    /// cut-off water reported as unreachable, footprints² (≥ 0). Default 2, the least an
    /// edge pass must sweep (`edge_pass_min_gain`): a sweep costs a turn; smaller pieces
    /// are corners and scraps, left to the edge passes.
    pub min_piece_footprints2: f64,
    /// Least share of a new sweep's own swath (footprint × length, once trimmed to the
    /// stretch beside uncovered water) that must be water neither the flown track nor the
    /// sweeps before it cover, in [0, 1]. Default 0.15: beside a flown sweep's rounded
    /// end the remainder (opened at half a footprint) reaches up to 0.043 footprints past
    /// the swath's edge, so a remaining band of k rows is up to about 0.09 footprints
    /// wider than k footprints and the sweep generator would add a line a few centimetres
    /// from another; a line adding less than 0.15 of its swath is that, or a leftover
    /// strip thinner than the slivers already dropped.
    pub min_sweep_fill: f64,
    /// Least uncovered water an edge pass of a replan must sweep, footprints² (≥ 0);
    /// its share of the pass's swath is the plan's `edge_pass_min_fill`. Default 1, half
    /// the plan's `edge_pass_min_gain`: the notches one pass of the first plan would have
    /// swept together lie partly in flown water now (a replan cuts a pass short, or
    /// flew the sweeps beside it), and a pass along what is left sweeps less. Measured on
    /// the seeded worlds of fig8-left and fig8-right: coverage of the reachable water
    /// 0.978 → 0.987 (mean), 0.965 → 0.977 (worst), for 1 % more length.
    pub edge_pass_min_gain_footprints2: f64,
    /// Tolerance to which the flown track and the remaining pieces' outlines are
    /// simplified, footprints, in [0, 0.25]. Default 0.05 (5 cm at a 1 m footprint): an
    /// odometry track of thousands of samples becomes tens of vertices, and an edge moves
    /// by at most that, well inside the 0.5 sliver width.
    pub simplify_footprints: f64,
    /// GTSP budget of a replan, iterations; default (unset): the plan's own budget
    /// (`gtsp_iterations`, else 500 + 5 per sweep) capped at `gtsp_iterations_cap`.
    /// Deterministic, like the plan's.
    pub gtsp_iterations: Option<usize>,
    /// Cap on the default budget of a replan, iterations (≥ 1). Default 1000: the seed
    /// workspaces' budgets are below it (650–770), so they replan as they were planned;
    /// it bounds the GTSP of large areas, measured (release) at +0.02 % length on the bay
    /// (257 sweeps left) and +0.11 % on the 0.25 km² survey (536 left), for 0.1 and
    /// 0.5 s less.
    pub gtsp_iterations_cap: usize,
}

impl Default for ReplanOptions {
    fn default() -> Self {
        Self {
            sliver_footprints: 0.5,
            min_piece_footprints2: 2.0,
            min_sweep_fill: 0.15,
            edge_pass_min_gain_footprints2: 1.0,
            simplify_footprints: 0.05,
            gtsp_iterations: None,
            gtsp_iterations_cap: 1000,
        }
    }
}

impl ReplanOptions {
    /// Reads the `[replan]` section of a TOML file (other sections are ignored, so a
    /// planner params file or a mission file can hold it); defaults without one.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, ReplanError> {
        let detail = |e: String| ReplanError::Options {
            detail: format!("{}: {e}", path.display()),
        };
        let text = std::fs::read_to_string(path).map_err(|e| detail(e.to_string()))?;
        let v: toml::Table = toml::from_str(&text).map_err(|e| detail(e.to_string()))?;
        let o: Self = match v.get("replan") {
            None => Self::default(),
            Some(s) => s
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| detail(format!("[replan]: {e}")))?,
        };
        o.check().map_err(|e| detail(format!("[replan]: {e}")))?;
        Ok(o)
    }

    /// Checks the ranges documented on the fields.
    pub fn check(&self) -> Result<(), ReplanError> {
        let bad = |detail: String| Err(ReplanError::Options { detail });
        if !(0.0..=1.0).contains(&self.sliver_footprints) {
            return bad(format!(
                "sliver_footprints must lie in [0, 1], got {}",
                self.sliver_footprints
            ));
        }
        if !(self.min_piece_footprints2.is_finite() && self.min_piece_footprints2 >= 0.0) {
            return bad(format!(
                "min_piece_footprints2 must be a non-negative number of footprints², got {}",
                self.min_piece_footprints2
            ));
        }
        if !(0.0..=1.0).contains(&self.min_sweep_fill) {
            return bad(format!(
                "min_sweep_fill must lie in [0, 1], got {}",
                self.min_sweep_fill
            ));
        }
        if !(self.edge_pass_min_gain_footprints2.is_finite()
            && self.edge_pass_min_gain_footprints2 >= 0.0)
        {
            return bad(format!(
                "edge_pass_min_gain_footprints2 must be a non-negative number of footprints², \
                 got {}",
                self.edge_pass_min_gain_footprints2
            ));
        }
        if !(0.0..=0.25).contains(&self.simplify_footprints) {
            return bad(format!(
                "simplify_footprints must lie in [0, 0.25], got {}",
                self.simplify_footprints
            ));
        }
        if self.gtsp_iterations == Some(0) {
            return bad("gtsp_iterations must be at least 1".into());
        }
        if self.gtsp_iterations_cap == 0 {
            return bad("gtsp_iterations_cap must be at least 1".into());
        }
        Ok(())
    }
}

/// An obstacle the chart did not show, as the caller's obstacle map has it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscoveredObstacle {
    /// Outline `[[x, y], ...]`, metres in the workspace frame (x north, y east); closed
    /// or not. One point or collinear points (a single return, a wall seen edge-on) are
    /// grown into a disc or a capsule.
    pub ring: Vec<[f64; 2]>,
    /// How far to grow it, metres (≥ 0; > 0 for a point or a line): the navigation's
    /// uncertainty plus the vehicle's half-size, which the caller knows.
    pub clearance_m: f64,
}

/// The survey being flown: its charted workspace, the options it was planned with and
/// where its path ends, with what every replan reuses.
#[derive(Debug, Clone)]
pub struct Survey {
    /// The charted workspace, with the footprint the plan used.
    pub workspace: Workspace,
    /// The options the survey was planned with (`footprint_m` already applied).
    pub options: PlanOptions,
    /// Where the path started (the dock, clamped into free water): a closed survey
    /// returns there.
    pub dock: Point,
    /// The end of an open survey; `None` for a closed one.
    pub end: Option<Point>,
    /// Water any footprint of the charted free space reaches (corners and passages
    /// narrower than the footprint excluded): water outside it was never reachable, so
    /// it does not count as cut off by a discovered obstacle.
    reach: MultiPolygon<f64>,
}

impl Survey {
    /// The survey of `plan`, planned from `workspace` with `options`.
    pub fn new(workspace: &Workspace, options: &PlanOptions, plan: &Plan) -> Self {
        let mut ws = workspace.clone();
        ws.footprint_m = plan.workspace.footprint_m;
        let mut options = options.clone();
        options.footprint_m = None;
        let reach = FreeSpace::new(&ws).region.buffer(0.5 * ws.footprint_m);
        let p = |q: [f64; 2]| Point { x: q[0], y: q[1] };
        Self {
            workspace: ws,
            options,
            dock: p(plan.start),
            end: if plan.closed { None } else { plan.end.map(p) },
            reach,
        }
    }

    /// The survey of a plan read from plan.json: its workspace is the plan's own geometry
    /// (checked as a workspace file is), its options `options` (the plan's decomposition,
    /// transitions and seed replace theirs).
    pub fn from_plan(plan: &Plan, options: &PlanOptions) -> Result<Self, ReplanError> {
        let g = &plan.workspace;
        let mut ws = workspace::from_rings(
            &g.name,
            g.footprint_m,
            &g.boundary,
            &g.obstacles,
            &format!("plan of {}", g.name),
            &LoadOptions::default(),
        )
        .map_err(|e| ReplanError::Workspace(Box::new(e)))?
        .workspace;
        ws.origin = plan.origin;
        let mut o = options.clone();
        let named = |v: &str| serde_json::Value::String(v.to_string());
        if let Ok(d) = serde_json::from_value(named(&plan.decomposition)) {
            o.decomposition = d;
        }
        if let Ok(t) = serde_json::from_value(named(&plan.transitions)) {
            o.transitions = t;
        }
        o.seed = plan.seed;
        Ok(Self::new(&ws, &o, plan))
    }

    /// Footprint diameter, metres.
    pub fn footprint_m(&self) -> f64 {
        self.workspace.footprint_m
    }

    /// Where a replanned path ends: the dock of a closed survey, the end of an open one.
    pub fn path_end(&self) -> Point {
        self.end.unwrap_or(self.dock)
    }
}

/// Where the survey stands when a replan is asked for.
#[derive(Debug, Clone, Copy)]
pub struct SurveyState<'a> {
    /// Everything flown since the survey began (positions in order, metres): its swath is
    /// what has been covered.
    pub track: &'a [Point],
    /// The vehicle's position, metres.
    pub position: Point,
    /// The vehicle's heading, rad from x (north) towards y (east); used by heading-aware
    /// transitions (dubins).
    pub heading_rad: Option<f64>,
    /// Every obstacle discovered so far (not only the new one).
    pub obstacles: &'a [DiscoveredObstacle],
    /// Length of the path being flown from the vehicle to its end, metres, if the caller
    /// knows it (its guidance does): reported beside the new plan's.
    pub remaining_old_m: Option<f64>,
}

/// Areas of a replan, square metres: `known_water_m2 = covered + planned + left +
/// unreachable`; `water_m2 − known_water_m2` is lost to the grown obstacles.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ReplanAreas {
    /// The charted water.
    pub water_m2: f64,
    /// The charted water minus the discovered obstacles grown by their clearance.
    pub known_water_m2: f64,
    /// Known water inside the flown track's swath.
    pub covered_m2: f64,
    /// Uncovered water the new plan's parallel sweeps are for (the pieces).
    pub planned_m2: f64,
    /// Uncovered water within reach but left out: slivers and scraps (edge passes may
    /// still sweep some of it).
    pub left_m2: f64,
    /// Uncovered water no footprint of the vehicle can reach from where it is: cut off
    /// by discovered obstacles, and the corners and narrow passages no footprint ever
    /// reached.
    pub unreachable_m2: f64,
    /// The part of `unreachable_m2` the discovered obstacles cut off (pieces of at least
    /// `min_piece_footprints2`, drawn and listed as [`ReplanReport::cut_off`]).
    pub cut_off_m2: f64,
    /// Known water the vehicle can still reach, or has covered: `known − unreachable`,
    /// what `coverage_reachable` is measured over.
    pub reachable_m2: f64,
}

/// What a replan did, for logs and report.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReplanReport {
    /// Length of the abandoned path from the vehicle to its end, if the caller gave it.
    pub remaining_old_m: Option<f64>,
    /// Length of the new plan, metres.
    pub remaining_new_m: f64,
    /// Sweeps of the new plan (parallel sweeps + edge passes) and how many are edge passes.
    pub num_sweeps: usize,
    pub num_edge_passes: usize,
    pub areas: ReplanAreas,
    /// Covered / reachable water now.
    pub coverage_reachable_now: f64,
    /// Coverage of the reachable water by the flown track and the new plan together
    /// (measured on the raster of [`crate::coverage`]): what the survey will have covered
    /// when the new plan is flown as planned.
    pub coverage_reachable_planned: f64,
    /// Outlines (exterior rings) of the water the discovered obstacles cut off.
    pub cut_off: Vec<Vec<[f64; 2]>>,
    /// Wall time of the whole replan, milliseconds.
    pub planning_time_ms: f64,
    /// Things the replan adjusted (a start inside a grown obstacle, a dock cut off).
    pub notes: Vec<String>,
}

/// The plan for the rest of the survey, and the geometry behind it.
#[derive(Debug, Clone)]
pub struct Replan {
    /// The new plan: an open path from the vehicle's position to the dock (or the open
    /// survey's end). Its `workspace` is the known water, discovered obstacles grown;
    /// its `planned_coverage` is [`ReplanReport::coverage_reachable_planned`].
    pub plan: Plan,
    pub report: ReplanReport,
    /// The charted water minus the grown discovered obstacles (all parts).
    pub known_water: MultiPolygon<f64>,
    /// The discovered obstacles, grown by their clearance.
    pub grown_obstacles: MultiPolygon<f64>,
    /// Known water inside the flown track's swath.
    pub covered: MultiPolygon<f64>,
    /// The pieces of uncovered water the new plan sweeps.
    pub remaining: Vec<Polygon<f64>>,
    /// Uncovered water the discovered obstacles cut off from the vehicle.
    pub cut_off: Vec<Polygon<f64>>,
    /// Known water the vehicle can still reach or has covered: the denominator of
    /// `coverage_reachable`.
    pub reachable_water: MultiPolygon<f64>,
}

/// Why no replan could be made.
#[derive(Debug, thiserror::Error)]
pub enum ReplanError {
    #[error("discovered obstacle {index}: {detail}")]
    Obstacle { index: usize, detail: String },
    #[error("{what}: {detail}")]
    Input { what: String, detail: String },
    #[error(
        "no free water is left around the vehicle at ({x:.2}, {y:.2}) once the discovered \
         obstacles are grown by their clearance and the water shrunk by half a footprint"
    )]
    NoRoom { x: f64, y: f64 },
    #[error("replan options: {detail}")]
    Options { detail: String },
    #[error(transparent)]
    Workspace(Box<WorkspaceError>),
    #[error(transparent)]
    Plan(#[from] PlanError),
}

/// The charted water minus the grown discovered obstacles.
struct Known {
    water: MultiPolygon<f64>,
    grown: MultiPolygon<f64>,
}

fn known_water(survey: &Survey, obstacles: &[DiscoveredObstacle]) -> Result<Known, ReplanError> {
    let mut grown_parts = Vec::with_capacity(obstacles.len());
    for (i, o) in obstacles.iter().enumerate() {
        let outline = remainder::outline(i, o)?;
        grown_parts.push(remainder::grow(&outline, o.clearance_m));
    }
    let grown = geo::unary_union(grown_parts.iter());
    let charted = MultiPolygon(vec![survey.workspace.polygon.clone()]);
    let water = if grown.0.is_empty() {
        charted
    } else {
        charted.difference(&grown)
    };
    Ok(Known { water, grown })
}

/// The part of `water` holding `p`, else the nearest one.
fn part_of(water: &MultiPolygon<f64>, p: Point) -> Option<usize> {
    let gp = geo::Point(p);
    (0..water.0.len()).min_by(|&i, &j| {
        let d = |k: usize| {
            if water.0[k].contains(&gp) {
                0.0
            } else {
                Euclidean.distance(&gp, &water.0[k])
            }
        };
        d(i).total_cmp(&d(j))
    })
}

/// The known water part `k` as a workspace (normalised, exact charted vertices kept).
fn part_workspace(survey: &Survey, water: &MultiPolygon<f64>, k: usize) -> Workspace {
    let ws = &survey.workspace;
    Workspace {
        name: ws.name.clone(),
        footprint_m: ws.footprint_m,
        polygon: remainder::tidy(&water.0[k], 0.0),
        origin: ws.origin,
        source: ws.source.clone(),
        boundary_open_water: false,
    }
}

fn check_state(state: &SurveyState<'_>) -> Result<(), ReplanError> {
    let bad = |what: &str, detail: String| {
        Err(ReplanError::Input {
            what: what.to_string(),
            detail,
        })
    };
    let p = state.position;
    if !(p.x.is_finite() && p.y.is_finite()) {
        return bad(
            "position",
            format!("must be finite, got ({}, {})", p.x, p.y),
        );
    }
    if let Some(h) = state.heading_rad
        && !h.is_finite()
    {
        return bad("heading", format!("must be finite, got {h}"));
    }
    if let Some(i) = state
        .track
        .iter()
        .position(|q| !(q.x.is_finite() && q.y.is_finite()))
    {
        let q = state.track[i];
        return bad(
            "track",
            format!("point {i} is not finite ({}, {})", q.x, q.y),
        );
    }
    if let Some(r) = state.remaining_old_m
        && !(r.is_finite() && r >= 0.0)
    {
        return bad(
            "remaining_old_m",
            format!("must be a non-negative number of metres, got {r}"),
        );
    }
    Ok(())
}

/// Index of the region component nearest `p` (the one holding it).
fn component_of(region: &MultiPolygon<f64>, p: Point) -> usize {
    part_of(region, p).unwrap_or(0)
}

/// The plan for the rest of the survey (see the module doc).
///
/// # Units
/// Metres and radians in the workspace frame (x north, y east).
///
/// # Examples
/// ```
/// use planner::replan::{replan, DiscoveredObstacle, ReplanOptions, Survey, SurveyState};
/// use planner::{pipeline, workspace};
/// let ws = workspace::from_rings("box", 1.0, &[[0.0, 0.0], [20.0, 0.0], [20.0, 12.0], [0.0, 12.0]],
///     &[], "doc", &Default::default()).unwrap().workspace;
/// let opts = pipeline::PlanOptions { start: Some([0.5, 0.5]), ..Default::default() };
/// let plan = pipeline::plan(&ws, &opts).unwrap();
/// let survey = Survey::new(&ws, &opts, &plan);
/// // A third of the path flown, then a 2 m rock found ahead.
/// let track: Vec<_> = plan.path.iter().take(plan.path.len() / 3)
///     .map(|p| geo::Coord { x: p[0], y: p[1] }).collect();
/// let rock = DiscoveredObstacle { ring: vec![[9.0, 5.0], [11.0, 5.0], [11.0, 7.0], [9.0, 7.0]], clearance_m: 0.4 };
/// let state = SurveyState { track: &track, position: *track.last().unwrap(), heading_rad: None,
///     obstacles: std::slice::from_ref(&rock), remaining_old_m: None };
/// let r = replan(&survey, &state, &ReplanOptions::default()).unwrap();
/// assert_eq!(r.plan.path[0], [track.last().unwrap().x, track.last().unwrap().y]);
/// assert!(r.report.coverage_reachable_planned > 0.95);
/// ```
pub fn replan(
    survey: &Survey,
    state: &SurveyState<'_>,
    ropts: &ReplanOptions,
) -> Result<Replan, ReplanError> {
    let t0 = Instant::now();
    let mut timings_ms = BTreeMap::new();
    let mut clock = Instant::now();
    let mut lap = |name: &str, timings: &mut BTreeMap<String, f64>| {
        timings.insert(name.to_string(), clock.elapsed().as_secs_f64() * 1e3);
        clock = Instant::now();
    };
    ropts.check()?;
    check_state(state)?;
    let w = survey.footprint_m();
    let r = 0.5 * w;
    let tol = ropts.simplify_footprints * w;
    let min_area = ropts.min_piece_footprints2 * w * w;
    let mut notes = Vec::new();
    let pos = state.position;

    // 1. Known water, its free space, and the vehicle's component of it.
    let known = known_water(survey, state.obstacles)?;
    let no_room = || ReplanError::NoRoom { x: pos.x, y: pos.y };
    let part = part_of(&known.water, pos).ok_or_else(no_room)?;
    let ws = part_workspace(survey, &known.water, part);
    let fs = FreeSpace::new(&ws);
    if fs.is_empty() {
        return Err(no_room());
    }
    let region = RegionIndex::new(&fs.region);
    let start = region.clamp(pos).ok_or_else(no_room)?;
    let comp = component_of(&fs.region, start);
    let comp_region = MultiPolygon(vec![fs.region.0[comp].clone()]);
    let in_comp = |s: &Sweep| {
        let mid = Point {
            x: 0.5 * (s.a.x + s.b.x),
            y: 0.5 * (s.a.y + s.b.y),
        };
        component_of(&fs.region, mid) == comp
    };
    lap("known_water", &mut timings_ms);

    // 2. The swath of the flown track; the remainder of the known water.
    let track = simplified(state.track, tol);
    let covered_swath = remainder::swath(&track, r, 0.0);
    let rest = if covered_swath.0.is_empty() {
        known.water.clone()
    } else {
        known.water.difference(&covered_swath)
    };
    lap("swath", &mut timings_ms);

    // 3. Reachable from the vehicle's component; cut off; slivers.
    let reach = comp_region.buffer(r);
    let rest_reach = rest.intersection(&reach);
    let out_of_reach = rest.difference(&reach);
    let cut_off: Vec<Polygon<f64>> = out_of_reach
        .intersection(&survey.reach)
        .0
        .into_iter()
        .filter(|p| p.unsigned_area() >= min_area)
        .collect();
    let opened: Vec<Polygon<f64>> = remainder::opening(&rest_reach, ropts.sliver_footprints * w)
        .0
        .into_iter()
        .filter(|p| p.unsigned_area() >= min_area)
        .collect();
    // Areas of the pieces as cut (simplified outlines may move by the tolerance).
    let planned_m2 = remainder::area_m2(&opened);
    let pieces: Vec<Polygon<f64>> = opened.iter().map(|p| remainder::tidy(p, tol)).collect();
    lap("remainder", &mut timings_ms);

    // 4. Cells of the pieces, and their sweeps in the known water's free space.
    let decomposer = survey.options.decomposition.decomposer();
    let mut cells: Vec<Cell> = Vec::new();
    for (k, p) in pieces.iter().enumerate() {
        let pws = Workspace {
            name: format!("{} remainder {k}", ws.name),
            polygon: p.clone(),
            ..ws.clone()
        };
        match decomposer.decompose(&pws) {
            Ok(c) => cells.extend(c),
            Err(e) => {
                notes.push(format!(
                    "remaining piece {k} ({:.1} m²) swept whole: {e}",
                    p.unsigned_area()
                ));
                cells.push(cell_from_polygon(p.clone()));
            }
        }
    }
    let generator = RemainderSweeps {
        slack_m: ropts.sliver_footprints * w,
    };
    let mut sweeps = generator.sweeps(&ws, &cells);
    sweeps.retain(in_comp);
    let mut sweeps = new_water_sweeps(&ws, &track, sweeps, ropts.min_sweep_fill);
    let n_parallel = sweeps.len();
    lap("decomposition", &mut timings_ms);

    // 5. Edge passes where the new sweeps and the flown track leave water unswept.
    if survey.options.edge_passes {
        let criteria = EdgePassCriteria {
            min_gain_m2: ropts.edge_pass_min_gain_footprints2 * w * w,
            min_fill: survey.options.edge_pass_min_fill,
        };
        let mut swept = sweeps.clone();
        swept.extend(track_segments(&track));
        let passes = edge_passes(&ws, &cells, &swept, &criteria);
        sweeps.extend(passes.into_iter().filter(|s| in_comp(s)));
        lap("edge_passes", &mut timings_ms);
    }

    // 6. The tour from the vehicle to the end, through the pipeline.
    let comp_idx = RegionIndex::new(&comp_region);
    let want_end = survey.path_end();
    let end = comp_idx.clamp(want_end).unwrap_or(want_end);
    let moved_end = (end.x - want_end.x).hypot(end.y - want_end.y);
    if moved_end > 1e-6 {
        notes.push(format!(
            "the {} ({:.2}, {:.2}) is inside a discovered obstacle's clearance or cut off from \
             the vehicle by discovered obstacles; the path ends at the nearest point the \
             vehicle can reach, ({:.2}, {:.2}), {moved_end:.1} m from it",
            if survey.end.is_some() { "end" } else { "dock" },
            want_end.x,
            want_end.y,
            end.x,
            end.y
        ));
    }
    let mut popts = survey.options.clone();
    popts.footprint_m = None;
    popts.start = Some([start.x, start.y]);
    popts.open = true;
    popts.end = Some([end.x, end.y]);
    popts.gtsp_iterations = Some(ropts.gtsp_iterations.unwrap_or_else(|| {
        survey
            .options
            .gtsp_iterations
            .unwrap_or(PLAN_ITERATIONS_BASE + PLAN_ITERATIONS_PER_SWEEP * sweeps.len())
            .min(ropts.gtsp_iterations_cap)
    }));
    let set = SweepSet {
        ws: &ws,
        fs: &fs,
        region: &region,
        cells: &cells,
        sweeps: &sweeps,
        edge_pass_indices: (n_parallel..sweeps.len()).collect(),
        start_heading_rad: state.heading_rad,
        measure_coverage: false,
    };
    let mut plan = plan_sweeps(&set, &popts, false, timings_ms.clone(), notes.clone())?;
    // A transition that leaves the free water (the grid found no way through a passage
    // narrower than its cells, or the strategy ignores obstacles) must not be flown next
    // to an obstacle just found: the exact shortest paths of the visibility graph join
    // everything in one component of the free region.
    let leaving = plan.transitions_leaving_free_water + plan.transitions_leaving_water;
    if leaving > 0 && popts.transitions != TransitionKind::Visibility {
        let was = popts.transitions;
        popts.transitions = TransitionKind::Visibility;
        let mut again = notes;
        again.push(format!(
            "{leaving} {was} transition(s) left the free water: transitions planned on the \
             visibility graph instead"
        ));
        plan = plan_sweeps(&set, &popts, false, timings_ms, again)?;
    }
    let clock = Instant::now();
    let moved = (start.x - pos.x).hypot(start.y - pos.y);
    if moved > 1e-9 {
        prepend_start(&mut plan, pos);
        plan.notes.push(format!(
            "the vehicle at ({:.2}, {:.2}) is {moved:.2} m inside the clearance of an obstacle \
             or the shore: the path first leaves it straight to ({:.2}, {:.2})",
            pos.x, pos.y, start.x, start.y
        ));
    }

    // 7. Areas, and the coverage the survey will have reached.
    let area = |mp: &MultiPolygon<f64>| mp.unsigned_area();
    let known_m2 = area(&known.water);
    let rest_m2 = area(&rest);
    let unreachable_m2 = area(&out_of_reach);
    let cut_off_m2 = remainder::area_m2(&cut_off);
    let reachable_water = if out_of_reach.0.is_empty() {
        known.water.clone()
    } else {
        known.water.difference(&out_of_reach)
    };
    let reachable_m2 = known_m2 - unreachable_m2;
    let mut flown_then_planned: Vec<Point> = track.clone();
    flown_then_planned.extend(plan.path.iter().map(|q| Point { x: q[0], y: q[1] }));
    let coverage_reachable_planned = coverage_of(&reachable_water, &flown_then_planned, r);
    plan.planned_coverage = coverage_reachable_planned;
    plan.timings_ms.insert(
        "replan_coverage".into(),
        clock.elapsed().as_secs_f64() * 1e3,
    );
    let planning_time_ms = t0.elapsed().as_secs_f64() * 1e3;
    plan.timings_ms.insert("total".into(), planning_time_ms);
    let areas = ReplanAreas {
        water_m2: survey.workspace.polygon.unsigned_area(),
        known_water_m2: known_m2,
        covered_m2: known_m2 - rest_m2,
        planned_m2,
        left_m2: (rest_m2 - planned_m2 - unreachable_m2).max(0.0),
        unreachable_m2,
        cut_off_m2,
        reachable_m2,
    };
    let report = ReplanReport {
        remaining_old_m: state.remaining_old_m,
        remaining_new_m: plan.path_length_m,
        num_sweeps: plan.num_sweeps,
        num_edge_passes: plan.num_edge_passes,
        areas,
        coverage_reachable_now: if reachable_m2 > 0.0 {
            (areas.covered_m2 / reachable_m2).min(1.0)
        } else {
            1.0
        },
        coverage_reachable_planned,
        cut_off: cut_off
            .iter()
            .map(|p| polygon_serde::ring_to_vec(p.exterior()))
            .collect(),
        planning_time_ms,
        notes: plan.notes.clone(),
    };
    tracing::info!(
        sweeps = plan.num_sweeps,
        remaining_old_m = ?state.remaining_old_m,
        remaining_new_m = plan.path_length_m,
        cut_off_m2,
        planning_time_ms,
        "replanned the rest of the survey"
    );
    Ok(Replan {
        covered: covered_swath.intersection(&known.water),
        plan,
        report,
        known_water: known.water,
        grown_obstacles: known.grown,
        remaining: pieces,
        cut_off,
        reachable_water,
    })
}

/// The survey planned as if `obstacles` had been charted from the start (grown by their
/// clearance, as a replan grows them), with the survey's options and dock: the length a
/// sequence of replans is compared with.
pub fn oracle(survey: &Survey, obstacles: &[DiscoveredObstacle]) -> Result<Plan, ReplanError> {
    let known = known_water(survey, obstacles)?;
    let dock = survey.dock;
    let part = part_of(&known.water, dock).ok_or(ReplanError::NoRoom {
        x: dock.x,
        y: dock.y,
    })?;
    let ws = part_workspace(survey, &known.water, part);
    let mut o = survey.options.clone();
    o.start = Some([dock.x, dock.y]);
    o.open = survey.end.is_some();
    o.end = survey.end.map(|e| [e.x, e.y]);
    let plan = crate::pipeline::plan(&ws, &o)?;
    // As a replan does: no transition through what the oracle knows.
    let leaving = plan.transitions_leaving_free_water + plan.transitions_leaving_water;
    if leaving > 0 && o.transitions != TransitionKind::Visibility {
        let was = o.transitions;
        o.transitions = TransitionKind::Visibility;
        let mut p = crate::pipeline::plan(&ws, &o)?;
        p.notes.push(format!(
            "{leaving} {was} transition(s) left the free water: transitions planned on the \
             visibility graph instead"
        ));
        return Ok(p);
    }
    Ok(plan)
}

/// Coverage of the water `mp` (several polygons) by a disc of `radius_m` along `path`.
pub(crate) fn coverage_of(mp: &MultiPolygon<f64>, path: &[Point], radius_m: f64) -> f64 {
    let opts = crate::coverage::CoverageOptions {
        max_cells: 1 << 21,
        ..Default::default()
    };
    let (mut covered, mut total) = (0.0, 0.0);
    for p in &mp.0 {
        let s = crate::coverage::coverage_with(p, path, radius_m, &opts);
        covered += s.covered_area_m2;
        total += s.free_area_m2;
    }
    if total > 0.0 { covered / total } else { 1.0 }
}

/// The replan drawn for people: the charted workspace, the covered water (green), the
/// discovered obstacles grown by their clearance (red) and as given (dark), water they
/// cut off (orange), the flown track, the abandoned path (dashed grey, when given), the new
/// plan's sweeps and transitions, O at the vehicle and X at the end.
pub fn svg(
    survey: &Survey,
    r: &Replan,
    state: &SurveyState<'_>,
    abandoned: Option<&[Point]>,
) -> String {
    use crate::svg::{Style, SvgCanvas};
    let plan = &r.plan;
    let to_pt = |p: &[f64; 2]| Point { x: p[0], y: p[1] };
    let sweeps: Vec<Sweep> = plan
        .sweeps
        .iter()
        .map(|s| Sweep {
            a: to_pt(&s[0]),
            b: to_pt(&s[1]),
            cell: 0,
        })
        .collect();
    let is_pass = |k: &usize| plan.edge_passes.contains(k);
    let parallel: Vec<Sweep> = (0..sweeps.len())
        .filter(|k| !is_pass(k))
        .map(|k| sweeps[k])
        .collect();
    let passes: Vec<Sweep> = (0..sweeps.len())
        .filter(is_pass)
        .map(|k| sweeps[k])
        .collect();
    let transitions: Vec<Vec<Point>> = plan
        .legs
        .iter()
        .filter(|l| l.kind == crate::types::LegKind::Transition)
        .map(|l| plan.path[l.start..=l.end].iter().map(to_pt).collect())
        .collect();
    let as_given: Vec<Polygon<f64>> = state
        .obstacles
        .iter()
        .filter(|o| o.ring.len() >= 3)
        .map(|o| {
            Polygon::new(
                geo::LineString::from(o.ring.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>()),
                vec![],
            )
        })
        .collect();
    let mut c = SvgCanvas::new(&survey.workspace.polygon)
        .title(&format!(
            "{}: replanned from ({:.1}, {:.1}), {:.0} m left (was {}), {} sweeps",
            survey.workspace.name,
            state.position.x,
            state.position.y,
            plan.path_length_m,
            r.report
                .remaining_old_m
                .map_or("?".to_string(), |m| format!("{m:.0} m")),
            plan.num_sweeps
        ))
        .covered(&r.covered.0, 0.35)
        .areas(&r.cut_off, "#ff7f0e", 0.55, "water cut off")
        .areas(
            &r.grown_obstacles.0,
            "#d62728",
            0.30,
            "discovered obstacles, grown",
        )
        .areas(&as_given, "#5a1010", 0.9, "discovered obstacles");
    if let Some(a) = abandoned {
        c = c.polyline(
            a,
            Style::new("#7f7f7f", 1.2)
                .dashed("2 3")
                .label("abandoned path"),
        );
    }
    c.polyline(state.track, Style::trajectory().label("flown track"))
        .sweeps(&parallel)
        .edge_passes(&passes)
        .transitions(&transitions)
        .marker(state.position, "O")
        .marker(to_pt(plan.path.last().unwrap_or(&plan.start)), "X")
        .render()
}

/// The pipeline's parallel sweeps, except that a cell at most `slack_m` wider than a
/// footprint gets one line in its middle instead of two (a remaining strip between two
/// flown sweeps is a little wider than a footprint where the corners beside their rounded
/// ends widen it; one line in the middle leaves at most `slack_m / 2` on either side,
/// thinner than the slivers the remainder already drops).
struct RemainderSweeps {
    slack_m: f64,
}

impl SweepGenerator for RemainderSweeps {
    fn name(&self) -> &'static str {
        "remainder"
    }

    fn cell_sweeps(&self, ws: &Workspace, cell: &Cell, cell_index: usize) -> Vec<Sweep> {
        use crate::sweep::{Frame, LINE_TOL_M, MIN_SWEEP_LEN_M, free_intervals};
        let w = ws.footprint_m;
        let frame = Frame::new(cell.sweep_dir_rad);
        let edges = frame.edges(&cell.polygon);
        let (lo, hi) = edges
            .iter()
            .flat_map(|e| [e[0].1, e[1].1])
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
                (a.min(h), b.max(h))
            });
        let width = hi - lo;
        if !(width > w + LINE_TOL_M && width <= w + self.slack_m) {
            return ParallelSweeps.cell_sweeps(ws, cell, cell_index);
        }
        let h = 0.5 * (lo + hi);
        free_intervals(&edges, &frame.edges(&ws.polygon), h, 0.5 * w)
            .into_iter()
            .filter(|(s0, s1)| s1 - s0 >= MIN_SWEEP_LEN_M)
            .map(|(s0, s1)| Sweep {
                a: frame.to_world(s0, h),
                b: frame.to_world(s1, h),
                cell: cell_index,
            })
            .collect()
    }
}

/// The track as segments (a single point as a segment of no length).
fn track_segments(track: &[Point]) -> Vec<Sweep> {
    let seg = |a: Point, b: Point| Sweep { a, b, cell: 0 };
    match track {
        [] => Vec::new(),
        [p] => vec![seg(*p, *p)],
        _ => track.windows(2).map(|s| seg(s[0], s[1])).collect(),
    }
}

/// The sweeps, in order, that each add at least `min_fill` of their own swath in water
/// that neither the track nor the sweeps kept before them cover, each trimmed to the
/// stretch beside that water (on [`crate::edge_pass`]'s raster).
fn new_water_sweeps(
    ws: &Workspace,
    track: &[Point],
    sweeps: Vec<Sweep>,
    min_fill: f64,
) -> Vec<Sweep> {
    use crate::edge_pass::{CELLS_PER_FOOTPRINT, MAX_CELLS, gain, sweep_out};
    let w = ws.footprint_m;
    let r = 0.5 * w;
    let Some(mut raster) =
        crate::coverage::WaterRaster::new(&ws.polygon, w / CELLS_PER_FOOTPRINT, MAX_CELLS)
    else {
        return sweeps;
    };
    let mut ranges = Vec::new();
    for s in track_segments(track) {
        sweep_out(&mut raster, &s, r, &mut ranges);
    }
    let mut out = Vec::with_capacity(sweeps.len());
    for s in sweeps {
        if s.length_m() < crate::sweep::MIN_SWEEP_LEN_M {
            continue;
        }
        let (g, trimmed) = gain(&raster, &s, r, &mut ranges);
        if g > 0.0 && g >= min_fill * w * trimmed.length_m().max(w) {
            sweep_out(&mut raster, &trimmed, r, &mut ranges);
            out.push(trimmed);
        }
    }
    out
}

/// The track with consecutive repeats dropped and simplified to `tol_m`.
fn simplified(track: &[Point], tol_m: f64) -> Vec<Point> {
    use geo::Simplify;
    let mut pts: Vec<Point> = Vec::with_capacity(track.len());
    for &p in track {
        if pts.last() != Some(&p) {
            pts.push(p);
        }
    }
    if pts.len() < 3 || tol_m <= 0.0 {
        return pts;
    }
    geo::LineString::from(pts).simplify(tol_m).0
}

/// Puts `p` before the plan's first point, as part of its first (transition) leg.
fn prepend_start(plan: &mut Plan, p: Point) {
    let first = plan.path[0];
    let d = (first[0] - p.x).hypot(first[1] - p.y);
    plan.path.insert(0, [p.x, p.y]);
    for (i, leg) in plan.legs.iter_mut().enumerate() {
        if i > 0 {
            leg.start += 1;
        }
        leg.end += 1;
    }
    if let Some(l) = plan.legs.first_mut() {
        l.length_m += d;
    }
    plan.transition_length_m += d;
    plan.path_length_m += d;
    plan.start = [p.x, p.y];
}

#[cfg(test)]
mod tests;
