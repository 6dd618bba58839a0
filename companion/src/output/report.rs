//! What a mission produced: report.json (coverage of the flown trajectory, funnel and
//! saturation figures, timing), report.svg (workspace, planned path, flown trajectory,
//! covered area) and funnel.svg (the funnels over time, see [`crate::output::funnel_svg`]),
//! beside control.csv, telemetry.tlog, plan.json and context.json.
//!
//! context.json is written before the flight with what the report needs besides the
//! plan and the log (controller parameters, setpoint, endpoint, watchdog, the parameter
//! files), so that [`rebuild`] (`companion report RUN_DIR`) can make the report again from
//! control.csv: after a crash, or to redraw it. Every figure control.csv carries is derived
//! from it again, with the same arithmetic as the flight; what only the flight knew
//! ([`FLIGHT_RECORD`]: the ending, link counters, vehicle messages, …) is kept from the
//! flight's own report.json, or named in `rebuilt.not_in_log` when there is none.

use crate::config::controller::ControllerConfig;
use crate::config::mission::{ParamSource, ParameterFiles};
use crate::config::vehicle::Compensation;
use crate::control::{FlightMetrics, WatchdogParams};
use crate::link::{LinkStats, SetpointKind, StatusText};
use crate::mission::latency::LatencySummary;
use crate::mission::outcome::{
    AbortReason, Ending, FlightOutcome, LatencyReport, LockstepUse, LogStats,
};
use crate::output::csvlog::{self, ControlRecord};
use geo::{Coord, LineString, Polygon};
use planner::Plan;
use planner::svg::{Style, SvgCanvas};
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::{Path, PathBuf};
use tracing::warn;

/// report.json.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub completed: bool,
    pub ending: Ending,
    /// Completed with every control step inside the position funnel (Theorem 1's promise):
    /// the verdict a survey is accepted on.
    pub funnel_held: bool,
    /// Condition (10) checked for this plan before flying, and the funnel parameters flown.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub funnel: Option<crate::mission::tune::FunnelCheck>,
    /// The saturation level the law flew (τ_max, or less where the pilot gain limits it).
    pub tau_max_effective: [f64; 2],
    /// Thruster compensation: "model" (dead band and curve inverted), "off".
    pub thruster_compensation: String,
    /// Whether the flight ran in lockstep with the vehicle, and why.
    pub lockstep: LockstepUse,
    /// From each odometry sample's arrival (the kernel's receive time) to the setpoint
    /// that answered it: p50, p99, max, ms (absent when rebuilt, or in-process).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub control_latency_ms: Option<LatencySummary>,
    /// control.csv rows written, and dropped because the writer fell behind.
    pub log: LogStats,
    /// Mission time limit in force, vehicle seconds.
    pub time_limit_s: f64,
    /// Where the local frame is on the Earth (a lon/lat workspace): the origin and the
    /// flown track's ends and extent in degrees, for GIS. Absent for a local workspace.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lonlat: Option<LonLatSummary>,
    /// Vehicle time from the first control step to the end, seconds.
    pub mission_time_s: f64,
    /// Waypoints (targets) of the guidance, and how many were reached.
    pub waypoints: usize,
    pub waypoints_done: usize,
    /// Free water within half a footprint of the flown trajectory / free water.
    pub coverage: f64,
    /// The same on the seafloor: free water within half a footprint of the *true*
    /// trajectory, where the vehicle sent its ground truth (SIMSTATE: ArduPilot SITL, our
    /// emulator); null without it, `coverage_true_reason` saying why. `coverage` is then
    /// the estimate's.
    pub coverage_true: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub coverage_true_reason: Option<String>,
    /// Largest and 95th-percentile |estimated − true| horizontal position over the control
    /// steps with a truth, m (null without one).
    pub max_estimate_error_m: Option<f64>,
    pub p95_estimate_error_m: Option<f64>,
    /// Control steps that had a ground truth.
    pub truth_steps: usize,
    /// The same for the planned path (from plan.json).
    pub planned_coverage: f64,
    /// Free water the flown trajectory came back over, more than 3 footprints of path
    /// after first covering it / free water (see `planner::coverage`): flying back over
    /// a line just swept counts, the overlap of a U-turn with its sweep ends does not.
    pub redundant_coverage: f64,
    pub covered_area_m2: f64,
    pub free_area_m2: f64,
    /// max over the mission and both axes of |e_i| / ρ_p,i.
    pub max_error_ratio: f64,
    /// Per axis `[surge, sway]`.
    pub max_error_ratio_axis: [f64; 2],
    /// Control steps where the position error reached its funnel on some axis (the error
    /// the law flew on: the measurement filter's estimate).
    pub funnel_violations: u64,
    /// The same judged on the vehicle's unfiltered estimate (LOCAL_POSITION_NED as it came).
    pub raw_funnel_violations: u64,
    pub max_raw_error_ratio: f64,
    /// Estimate jumps (changes of the estimate its velocity does not explain: acoustic
    /// fixes, resets) taken into the reference and returned (`control::jumps`): count,
    /// largest jump and largest shift at once, m.
    pub estimate_jumps: crate::control::jumps::JumpFigures,
    /// The odometry's white noise the measurement filter measured or was told, and the
    /// control steps it filtered (0: the odometry was used as it came).
    pub measurement_noise: crate::control::filter::NoiseFigures,
    pub filtered_steps: u64,
    pub velocity_funnel_breaks: u64,
    /// Fraction of control steps at the saturation limit, `[surge, sway]`.
    pub saturated_fraction: [f64; 2],
    /// Largest |sat(τ)| sent, `[surge, sway]` (normalised thrust).
    pub max_abs_tau: [f64; 2],
    /// Largest |τ| the control law asked for before saturation.
    pub max_abs_tau_unsaturated: [f64; 2],
    pub tau_max: [f64; 2],
    /// τ_max that the vehicle's pilot gain cannot deliver through MANUAL_CONTROL.
    pub tau_max_unreachable: [bool; 2],
    pub pilot_gain: Option<f64>,
    pub distance_travelled_m: f64,
    pub guidance: String,
    pub setpoint: String,
    pub path_length_m: f64,
    pub cruise_speed_mps: f64,
    /// The cruise-speed lower bound on the mission time, for comparison.
    pub path_length_over_cruise_speed_s: f64,
    pub control_steps: u64,
    pub odometry_rate_hz: Option<f64>,
    pub funnel_resets: u64,
    pub odometry_losses: u64,
    pub failsafe_resumes: u32,
    /// Control taken by someone else in flight (another GCS, a mode we did not ask for).
    #[serde(default)]
    pub takeovers: Vec<crate::mission::outcome::TakeoverRecord>,
    /// Pauses an operator asked for.
    #[serde(default)]
    pub pauses: Vec<crate::mission::outcome::PauseRecord>,
    pub clipped_setpoints: u64,
    pub workspace: String,
    pub footprint_m: f64,
    pub endpoint: String,
    /// Embedded emulator only.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub speedup: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub current_ned_mps: Option<[f64; 2]>,
    pub link: LinkStats,
    /// The link's delay as TIMESYNC measured it and the dead time the law predicted over.
    pub latency: LatencyReport,
    pub vehicle_messages: Vec<StatusText>,
    /// Which parameter files the flight was configured from (paths, or "compiled-in defaults").
    pub parameters: ParameterFiles,
    pub files: ReportFiles,
    /// Present when `companion report` rebuilt this from control.csv.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rebuilt: Option<Rebuilt>,
    /// The true track, for report.svg.
    #[serde(skip)]
    pub true_trajectory: Vec<[f64; 2]>,
    /// Contacts of the hull with something (the emulator's "SIM: contact" STATUSTEXTs; a
    /// real ArduSub reports none). Any contact fails the mission.
    pub contacts: usize,
    /// Each replan around an obstacle the sonar found (issue 18): time, obstacle, old and
    /// new remaining length, planning time, the paths.
    pub replans: Vec<crate::mission::replanning::ReplanRecord>,
    /// Coverage of the water the vehicle could still reach: the flown footprint over the
    /// charted water minus the discovered obstacles (grown by their clearance) minus what
    /// they cut off. Equal to `coverage` without replans.
    pub coverage_reachable: f64,
    /// Charted water the discovered obstacles took or cut off (not missed coverage), m².
    pub unreachable_m2: f64,
    /// Replanning time over the flight's replans, ms: p50 and max (null without replans).
    pub replan_time_ms: Option<[f64; 2]>,
}

/// Why there is no `coverage_true` when the vehicle sent no ground truth (also said at the
/// start of the survey).
pub const NO_TRUTH_REASON: &str = "the vehicle sends no SIMSTATE: coverage is the estimate's";

/// Coverage on the seafloor and the estimate's error, from the true track.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthSummary {
    pub coverage_true: Option<f64>,
    pub reason: Option<String>,
    pub max_estimate_error_m: Option<f64>,
    pub p95_estimate_error_m: Option<f64>,
    pub steps: usize,
}

/// `coverage_true` and the estimate's error of a flight, or why there are none.
pub fn truth_summary(plan: &Plan, m: &FlightMetrics) -> TruthSummary {
    if m.true_trajectory.is_empty() {
        return TruthSummary {
            coverage_true: None,
            reason: Some(NO_TRUTH_REASON.into()),
            max_estimate_error_m: None,
            p95_estimate_error_m: None,
            steps: 0,
        };
    }
    let mut e = m.estimate_error_m.clone();
    e.sort_by(f64::total_cmp);
    let p95 = e[((e.len() as f64 * 0.95).ceil() as usize).clamp(1, e.len()) - 1];
    let partial = m.true_trajectory.len() < m.trajectory.len();
    TruthSummary {
        coverage_true: Some(flown_coverage(plan, &m.true_trajectory).coverage),
        reason: partial.then(|| {
            format!(
                "the vehicle's ground truth covers {} of {} control steps",
                m.true_trajectory.len(),
                m.trajectory.len()
            )
        }),
        max_estimate_error_m: e.last().copied(),
        p95_estimate_error_m: Some(p95),
        steps: m.true_trajectory.len(),
    }
}

#[derive(Debug, Clone, Serialize)]
pub struct ReportFiles {
    pub control_csv: PathBuf,
    pub telemetry_tlog: PathBuf,
    pub plan_json: PathBuf,
    pub report_svg: PathBuf,
    pub funnel_svg: PathBuf,
}

/// How a rebuilt report was made, and what it could not know.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Rebuilt {
    /// Rows of control.csv used.
    pub rows: usize,
    /// Where the run's context came from: its context.json, or (without one) the
    /// controller parameters given (`--controller`, else the compiled-in defaults).
    pub context: ParamSource,
    /// The [`FLIGHT_RECORD`] fields no report.json of the flight said: estimated from
    /// the log or left empty.
    pub not_in_log: Vec<String>,
}

/// report.json's fields that only the flight knew: control.csv does not carry them.
/// [`rebuild`] keeps them from the flight's own report.json and names the missing ones in
/// `rebuilt.not_in_log`. Every other field is derived again from plan.json,
/// context.json and control.csv.
pub const FLIGHT_RECORD: &[&str] = &[
    "ending",
    "funnel",
    "time_limit_s",
    "mission_time_s",
    "waypoints_done",
    "odometry_rate_hz",
    "odometry_losses",
    "failsafe_resumes",
    "takeovers",
    "pauses",
    "link",
    "latency",
    "control_latency_ms",
    "lockstep",
    "log",
    "vehicle_messages",
    // The true track (SIMSTATE) and the measurement filter's figures: control.csv carries
    // the estimate the law flew on, not the truth nor the raw odometry.
    "coverage_true",
    "coverage_true_reason",
    "max_estimate_error_m",
    "p95_estimate_error_m",
    "truth_steps",
    "raw_funnel_violations",
    "max_raw_error_ratio",
    "estimate_jumps",
    "measurement_noise",
    "filtered_steps",
    // The replans and contacts: what the sonar and the world did is in the tlog, not in
    // control.csv.
    "contacts",
    "replans",
    "coverage_reachable",
    "unreachable_m2",
    "replan_time_ms",
];

/// The geographic side of a report (WGS84 degrees, through the shared tangent plane).
#[derive(Debug, Clone, Serialize)]
pub struct LonLatSummary {
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
    /// First and last flown positions, [lon, lat] (GeoJSON order).
    pub track_start_lon_lat: Option<[f64; 2]>,
    pub track_end_lon_lat: Option<[f64; 2]>,
    /// Extent of the flown track: [min lon, min lat, max lon, max lat] (GeoJSON bbox).
    pub track_bbox: Option<[f64; 4]>,
}

/// The lon/lat summary of a flight over a plan with a geographic origin.
pub fn lonlat_summary(plan: &Plan, trajectory: &[[f64; 2]]) -> Option<LonLatSummary> {
    let origin = plan.origin?;
    let tp = geodesy::TangentPlane::new(origin);
    let ll = |p: &[f64; 2]| {
        let (lon, lat) = tp.to_geodetic(p[0], p[1]);
        [lon, lat]
    };
    let bbox = trajectory
        .iter()
        .map(ll)
        .fold(None, |b: Option<[f64; 4]>, q| {
            Some(match b {
                None => [q[0], q[1], q[0], q[1]],
                Some(b) => [
                    b[0].min(q[0]),
                    b[1].min(q[1]),
                    b[2].max(q[0]),
                    b[3].max(q[1]),
                ],
            })
        });
    Some(LonLatSummary {
        origin_lat_deg: origin.lat_deg,
        origin_lon_deg: origin.lon_deg,
        track_start_lon_lat: trajectory.first().map(ll),
        track_end_lon_lat: trajectory.last().map(ll),
        track_bbox: bbox,
    })
}

/// context.json: what the report needs that neither plan.json nor control.csv carries,
/// written before the flight.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunContext {
    pub controller: ControllerConfig,
    pub setpoint: SetpointKind,
    pub endpoint: String,
    /// Embedded emulator only.
    pub speedup: Option<f64>,
    pub current_ned_mps: Option<[f64; 2]>,
    /// Thruster compensation flown ("model", "off").
    #[serde(default)]
    pub thruster_compensation: Option<String>,
    /// The watchdogs flown (for the time limit of a run without its report.json).
    #[serde(default)]
    pub watchdog: WatchdogParams,
    /// Which parameter files were used.
    #[serde(default)]
    pub parameters: ParameterFiles,
}

impl RunContext {
    pub fn new(
        controller: &ControllerConfig,
        setpoint: SetpointKind,
        endpoint: &impl std::fmt::Display,
        speedup: Option<f64>,
        current_ned_mps: Option<[f64; 2]>,
    ) -> Self {
        RunContext {
            controller: controller.clone(),
            setpoint,
            endpoint: endpoint.to_string(),
            speedup,
            current_ned_mps,
            thruster_compensation: None,
            watchdog: WatchdogParams::default(),
            parameters: ParameterFiles::default(),
        }
    }

    /// The report's context for this run.
    pub fn report_context(&self) -> ReportContext {
        ReportContext {
            guidance: format!("{:?}", self.controller.guidance.mode).to_lowercase(),
            setpoint: setpoint_name(self.setpoint).into(),
            cruise_speed_mps: self.controller.guidance.cruise_speed_mps,
            tau_max: self.controller.ppc.tau_max,
            endpoint: self.endpoint.clone(),
            speedup: self.speedup,
            current_ned_mps: self.current_ned_mps,
            funnel: None,
            thruster_compensation: self
                .thruster_compensation
                .clone()
                .unwrap_or_else(|| "unknown".into()),
            parameters: self.parameters.clone(),
        }
    }
}

/// Thruster compensation as report.json names it: "model" (the dead band and curve
/// inverted, `auto` or `on`) or "off".
pub fn compensation_name(c: Compensation) -> &'static str {
    match c {
        Compensation::Off => "off",
        Compensation::Auto | Compensation::On => "model",
    }
}

/// The setpoint message as report.json names it.
pub fn setpoint_name(kind: SetpointKind) -> &'static str {
    match kind {
        SetpointKind::ManualControl => "manual-control",
        SetpointKind::RcOverride => "rc-override",
    }
}

/// Writes context.json into `out_dir` (before the flight).
pub fn write_context(out_dir: &Path, ctx: &RunContext) -> std::io::Result<()> {
    std::fs::create_dir_all(out_dir)?;
    crate::output::atomic::write(
        &out_dir.join("context.json"),
        serde_json::to_string_pretty(ctx).map_err(std::io::Error::other)?,
    )
}

/// Context of the run that the outcome does not carry.
#[derive(Debug, Clone)]
pub struct ReportContext {
    pub guidance: String,
    pub setpoint: String,
    pub cruise_speed_mps: f64,
    pub tau_max: [f64; 2],
    pub endpoint: String,
    pub speedup: Option<f64>,
    pub current_ned_mps: Option<[f64; 2]>,
    pub funnel: Option<crate::mission::tune::FunnelCheck>,
    pub thruster_compensation: String,
    pub parameters: ParameterFiles,
}

/// Free water of a plan: its boundary with the obstacles as holes.
pub fn water_polygon(plan: &Plan) -> Polygon<f64> {
    let ring =
        |v: &[[f64; 2]]| LineString::from(v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>());
    Polygon::new(
        ring(&plan.workspace.boundary),
        plan.workspace.obstacles.iter().map(|o| ring(o)).collect(),
    )
}

/// Drops trajectory samples closer than `min_step_m` to the last kept one (the raster
/// does not need 20 Hz samples of a slow vehicle), always keeping the last.
pub fn decimate(traj: &[[f64; 2]], min_step_m: f64) -> Vec<Coord<f64>> {
    let mut out: Vec<Coord<f64>> = Vec::with_capacity(traj.len() / 4 + 2);
    for p in traj {
        let c = Coord { x: p[0], y: p[1] };
        if out
            .last()
            .is_none_or(|l| (l.x - c.x).hypot(l.y - c.y) >= min_step_m)
        {
            out.push(c);
        }
    }
    if let (Some(last), Some(kept)) = (traj.last(), out.last())
        && (kept.x != last[0] || kept.y != last[1])
    {
        out.push(Coord {
            x: last[0],
            y: last[1],
        });
    }
    out
}

/// Coverage of the flown trajectory (radius = half a footprint).
pub fn flown_coverage(plan: &Plan, traj: &[[f64; 2]]) -> planner::coverage::CoverageStats {
    let water = water_polygon(plan);
    let r = plan.workspace.footprint_m / 2.0;
    let pts = decimate(traj, r / 10.0);
    planner::coverage::coverage(&water, &pts, r)
}

/// Builds the report from the outcome; `out_dir` holds the files.
pub fn build(plan: &Plan, outcome: &FlightOutcome, ctx: &ReportContext, out_dir: &Path) -> Report {
    let m = &outcome.metrics;
    let cov = flown_coverage(plan, &m.trajectory);
    let truth = truth_summary(plan, m);
    let steps = m.steps.max(1) as f64;
    Report {
        completed: outcome.ending == Ending::Completed,
        ending: outcome.ending.clone(),
        funnel_held: outcome.ending == Ending::Completed && m.funnel_violations == 0,
        funnel: ctx.funnel.clone(),
        tau_max_effective: m.tau_max_effective,
        thruster_compensation: ctx.thruster_compensation.clone(),
        lockstep: outcome.lockstep.clone(),
        control_latency_ms: outcome.control_latency,
        log: outcome.log,
        time_limit_s: m.time_limit_s,
        lonlat: lonlat_summary(plan, &m.trajectory),
        mission_time_s: m.mission_time_s,
        waypoints: m.waypoints_total,
        waypoints_done: m.waypoints_done,
        coverage: cov.coverage,
        coverage_true: truth.coverage_true,
        coverage_true_reason: truth.reason,
        max_estimate_error_m: truth.max_estimate_error_m,
        p95_estimate_error_m: truth.p95_estimate_error_m,
        truth_steps: truth.steps,
        planned_coverage: plan.planned_coverage,
        redundant_coverage: cov.redundant_coverage,
        covered_area_m2: cov.covered_area_m2,
        free_area_m2: cov.free_area_m2,
        max_error_ratio: m.max_error_ratio,
        max_error_ratio_axis: m.max_error_ratio_axis,
        funnel_violations: m.funnel_violations,
        raw_funnel_violations: m.raw_funnel_violations,
        max_raw_error_ratio: m.max_raw_error_ratio,
        estimate_jumps: m.estimate_jumps,
        measurement_noise: m.measurement_noise,
        filtered_steps: m.filtered_steps,
        velocity_funnel_breaks: m.velocity_funnel_breaks,
        saturated_fraction: [
            m.saturated_steps[0] as f64 / steps,
            m.saturated_steps[1] as f64 / steps,
        ],
        max_abs_tau: m.max_abs_tau,
        max_abs_tau_unsaturated: m.max_abs_tau_unsaturated,
        tau_max: ctx.tau_max,
        tau_max_unreachable: m.tau_max_unreachable,
        pilot_gain: m.pilot_gain,
        distance_travelled_m: m.distance_travelled_m,
        guidance: ctx.guidance.clone(),
        setpoint: ctx.setpoint.clone(),
        path_length_m: plan.path_length_m,
        cruise_speed_mps: ctx.cruise_speed_mps,
        path_length_over_cruise_speed_s: plan.path_length_m / ctx.cruise_speed_mps.max(1e-9),
        control_steps: m.steps,
        odometry_rate_hz: m.odometry_rate_hz,
        funnel_resets: m.funnel_resets,
        odometry_losses: m.odometry_losses,
        failsafe_resumes: m.failsafe_resumes,
        takeovers: outcome.takeovers.clone(),
        pauses: outcome.pauses.clone(),
        clipped_setpoints: m.clipped_setpoints,
        workspace: plan.workspace.name.clone(),
        footprint_m: plan.workspace.footprint_m,
        endpoint: ctx.endpoint.clone(),
        speedup: ctx.speedup,
        current_ned_mps: ctx.current_ned_mps,
        link: outcome.link,
        latency: outcome.latency_report(),
        vehicle_messages: outcome.statustexts.clone(),
        parameters: ctx.parameters.clone(),
        files: ReportFiles {
            control_csv: outcome.csv_path.clone(),
            telemetry_tlog: outcome.tlog_path.clone(),
            plan_json: out_dir.join("plan.json"),
            report_svg: out_dir.join("report.svg"),
            funnel_svg: out_dir.join("funnel.svg"),
        },
        rebuilt: None,
        true_trajectory: m.true_trajectory.clone(),
        contacts: count_contacts(&outcome.statustexts),
        replans: outcome.replans.records.clone(),
        coverage_reachable: match &outcome.replans.reachable_water {
            Some(w) => reachable_coverage(w, &m.trajectory, plan.workspace.footprint_m / 2.0),
            None => cov.coverage,
        },
        unreachable_m2: match &outcome.replans.reachable_water {
            Some(w) => (cov.free_area_m2 - geo::Area::unsigned_area(w)).max(0.0),
            None => 0.0,
        },
        replan_time_ms: replan_time_ms(&outcome.replans.records),
    }
}

/// The emulator's contact STATUSTEXTs among the vehicle's messages.
pub fn count_contacts(texts: &[StatusText]) -> usize {
    texts
        .iter()
        .filter(|t| t.text.starts_with("SIM: contact"))
        .count()
}

/// p50 and max of the replans' planning times, ms.
pub fn replan_time_ms(r: &[crate::mission::replanning::ReplanRecord]) -> Option<[f64; 2]> {
    if r.is_empty() {
        return None;
    }
    let mut t: Vec<f64> = r.iter().map(|x| x.planning_time_ms).collect();
    t.sort_by(f64::total_cmp);
    Some([t[(t.len() - 1) / 2], t[t.len() - 1]])
}

/// Coverage of `water` (every part) by the footprint along `traj`, area-weighted.
pub fn reachable_coverage(water: &geo::MultiPolygon<f64>, traj: &[[f64; 2]], r: f64) -> f64 {
    let pts = decimate(traj, r / 10.0);
    let (mut covered, mut total) = (0.0, 0.0);
    for part in &water.0 {
        let c = planner::coverage::coverage(part, &pts, r);
        covered += c.covered_area_m2;
        total += c.free_area_m2;
    }
    if total > 0.0 { covered / total } else { 0.0 }
}

/// plan.json as a run folder keeps it: without the planning wall times (they vary from
/// run to run and are in the log), so that the same mission, seed and parameters give
/// the same file.
pub fn plan_json(plan: &Plan) -> serde_json::Result<String> {
    let mut p = plan.clone();
    p.timings_ms.clear();
    serde_json::to_string_pretty(&p)
}

/// Writes plan.json, report.json, report.svg and funnel.svg (from the report's
/// control.csv) into `out_dir`.
pub fn write_all(
    out_dir: &Path,
    plan: &Plan,
    report: &Report,
    trajectory: &[[f64; 2]],
) -> std::io::Result<()> {
    std::fs::create_dir_all(out_dir)?;
    crate::output::atomic::write(
        &out_dir.join("plan.json"),
        plan_json(plan).map_err(std::io::Error::other)?,
    )?;
    let rows = match csvlog::read(&report.files.control_csv) {
        Ok(rows) => rows,
        Err(e) => {
            warn!("funnel.svg: {e}");
            Vec::new()
        }
    };
    let json = serde_json::to_value(report).map_err(std::io::Error::other)?;
    write_report_files(out_dir, plan, report, &json, trajectory, &rows)
}

/// report.json (as `json`), report.svg and funnel.svg (from `rows`, none if empty).
fn write_report_files(
    out_dir: &Path,
    plan: &Plan,
    report: &Report,
    json: &Value,
    trajectory: &[[f64; 2]],
    rows: &[ControlRecord],
) -> std::io::Result<()> {
    crate::output::atomic::write(
        &out_dir.join("report.json"),
        serde_json::to_string_pretty(json).map_err(std::io::Error::other)?,
    )?;
    crate::output::atomic::write(&out_dir.join("report.svg"), svg(plan, report, trajectory))?;
    if !rows.is_empty() {
        crate::output::atomic::write(
            &out_dir.join("funnel.svg"),
            crate::output::funnel_svg::svg(
                rows,
                report.tau_max,
                &report.workspace,
                report.waypoints,
            ),
        )?;
    }
    Ok(())
}

/// Why `companion report RUN_DIR` could not rebuild the report.
#[derive(Debug, thiserror::Error)]
pub enum RebuildError {
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Log(#[from] csvlog::ReadError),
    #[error("{0}: no control steps logged: nothing to report")]
    NoRows(PathBuf),
}

/// A field of the flight's report.json, read with its type's serde; `None` if absent
/// or of another shape.
fn recorded<T: serde::de::DeserializeOwned>(previous: Option<&Value>, key: &str) -> Option<T> {
    previous
        .and_then(|v| v.get(key))
        .and_then(|v| serde_json::from_value(v.clone()).ok())
}

/// Rebuilds report.json, report.svg and funnel.svg in `run_dir` from its control.csv,
/// plan.json and context.json (for a run without context.json, `fallback`'s controller
/// parameters and its source). Every figure control.csv carries is derived again as the
/// flight derived it; the [`FLIGHT_RECORD`] fields are kept from the run's own
/// report.json, and where there is none (a crash) they are estimated from the log (the
/// ending: an abort "stopped without a report") and listed in `rebuilt.not_in_log`.
pub fn rebuild(
    run_dir: &Path,
    fallback: (ControllerConfig, ParamSource),
) -> Result<Report, RebuildError> {
    let read = |name: &str| {
        let path = run_dir.join(name);
        std::fs::read_to_string(&path).map_err(|source| RebuildError::Io { path, source })
    };
    let invalid = |name: &str, e: &dyn std::fmt::Display| RebuildError::Invalid {
        path: run_dir.join(name),
        reason: e.to_string(),
    };
    let plan: Plan =
        serde_json::from_str(&read("plan.json")?).map_err(|e| invalid("plan.json", &e))?;
    let context_path = run_dir.join("context.json");
    let (run_ctx, context) = if context_path.exists() {
        let c: RunContext = serde_json::from_str(&read("context.json")?)
            .map_err(|e| invalid("context.json", &e))?;
        (
            c,
            ParamSource::File(crate::config::mission::absolute(&context_path)),
        )
    } else {
        warn!(
            "{} is missing: taking the controller parameters from {}",
            context_path.display(),
            fallback.1
        );
        let c = RunContext {
            controller: fallback.0,
            setpoint: SetpointKind::default(),
            endpoint: "unknown".into(),
            speedup: None,
            current_ned_mps: None,
            thruster_compensation: None,
            watchdog: WatchdogParams::default(),
            parameters: ParameterFiles {
                controller: fallback.1.clone(),
                ..ParameterFiles::default()
            },
        };
        (c, fallback.1)
    };
    let csv_path = run_dir.join("control.csv");
    let rows = csvlog::read(&csv_path)?;
    if rows.is_empty() {
        return Err(RebuildError::NoRows(csv_path));
    }
    // The flight's own report, if it wrote one (a rebuilt one keeps what it did not know).
    let previous: Option<Value> = read("report.json")
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .filter(Value::is_object);
    let previous = previous.as_ref();
    // The flight's report holds its whole record (a field it left out was none); a
    // rebuilt one holds what its own rebuild knew; without either, nothing is known.
    let not_in_log: Vec<String> = match (previous, recorded::<Rebuilt>(previous, "rebuilt")) {
        (Some(_), Some(earlier)) => earlier.not_in_log,
        (Some(_), None) => Vec::new(),
        (None, _) => FLIGHT_RECORD.iter().map(|k| k.to_string()).collect(),
    };
    let mut metrics = metrics_from_log(&rows, &plan, &run_ctx);
    let ending = recorded::<Ending>(previous, "ending").unwrap_or(Ending::Aborted(
        AbortReason::Unreported {
            last_step_s: metrics.mission_time_s,
            waypoint: metrics.waypoints_done,
            total: metrics.waypoints_total,
        },
    ));
    let previous_lockstep = recorded::<LockstepUse>(previous, "lockstep");
    if let Some(t) = recorded(previous, "mission_time_s") {
        metrics.mission_time_s = t;
    }
    if let Some(t) = recorded(previous, "time_limit_s") {
        metrics.time_limit_s = t;
    }
    if let Some(w) = recorded(previous, "waypoints_done") {
        metrics.waypoints_done = w;
    }
    if let Some(r) = recorded(previous, "odometry_rate_hz") {
        metrics.odometry_rate_hz = r;
    }
    if let Some(n) = recorded(previous, "odometry_losses") {
        metrics.odometry_losses = n;
    }
    if let Some(n) = recorded(previous, "failsafe_resumes") {
        metrics.failsafe_resumes = n;
    }
    let outcome = FlightOutcome {
        ending,
        funnel: None,
        controller: run_ctx.controller.clone(),
        metrics,
        lockstep: previous_lockstep.unwrap_or(LockstepUse {
            on: false,
            why: "unknown: rebuilt from control.csv without a report".into(),
        }),
        link: LinkStats::default(),
        timesync: None,
        control_latency: None,
        log: LogStats {
            rows: rows.len() as u64,
            dropped: 0,
        },
        statustexts: Vec::new(),
        replans: Default::default(),
        tlog_path: run_dir.join("telemetry.tlog"),
        csv_path,
        takeovers: recorded(previous, "takeovers").unwrap_or_default(),
        pauses: recorded(previous, "pauses").unwrap_or_default(),
    };
    let mut report = build(&plan, &outcome, &run_ctx.report_context(), run_dir);
    report.coverage_true_reason =
        Some("rebuilt from control.csv, which does not carry the true track".into());
    report.rebuilt = Some(Rebuilt {
        rows: rows.len(),
        context,
        not_in_log,
    });
    // What only the flight knew, as it wrote it.
    let mut json = serde_json::to_value(&report).map_err(|e| invalid("report.json", &e))?;
    if let (Some(p), Some(j)) = (previous, json.as_object_mut()) {
        // A field the flight's report left out was none (skipped when serialised).
        for k in FLIGHT_RECORD {
            match p.get(*k) {
                Some(v) => j.insert(k.to_string(), v.clone()),
                None => j.remove(*k),
            };
        }
    }
    write_report_files(
        run_dir,
        &plan,
        &report,
        &json,
        &outcome.metrics.trajectory,
        &rows,
    )
    .map_err(|source| RebuildError::Io {
        path: run_dir.to_path_buf(),
        source,
    })?;
    Ok(report)
}

/// The loop's metrics again, from the rows it logged, with the flight's own arithmetic
/// (see [`rebuild`] for what the log cannot give: those are estimated here).
fn metrics_from_log(rows: &[ControlRecord], plan: &Plan, ctx: &RunContext) -> FlightMetrics {
    let ppc = &ctx.controller.ppc;
    let mut m = FlightMetrics {
        steps: rows.len() as u64,
        ..Default::default()
    };
    let mut last: Option<[f64; 2]> = None;
    for r in rows {
        let mut ratio = 0.0f64;
        for i in 0..2 {
            let q = r.e_m[i].abs() / r.rho_p_m[i].max(1e-12);
            m.max_error_ratio_axis[i] = m.max_error_ratio_axis[i].max(q);
            ratio = ratio.max(q);
            m.max_abs_tau[i] = m.max_abs_tau[i].max(r.tau_sat[i].abs());
            m.max_abs_tau_unsaturated[i] = m.max_abs_tau_unsaturated[i].max(r.tau[i].abs());
            m.saturated_steps[i] += r.saturated[i] as u64;
            m.tau_max_unreachable[i] |= r.tau_max[i] < ppc.tau_max[i] - 1e-9;
        }
        m.max_error_ratio = m.max_error_ratio.max(ratio);
        m.funnel_violations += r.funnel_broken_p.iter().any(|&b| b) as u64;
        m.velocity_funnel_breaks += r.funnel_broken_v.iter().any(|&b| b) as u64;
        m.funnel_resets += r.funnel_reset as u64;
        m.clipped_setpoints += r.clipped as u64;
        let p = [r.x_m, r.y_m];
        if let Some(l) = last {
            m.distance_travelled_m += (p[0] - l[0]).hypot(p[1] - l[1]);
        }
        last = Some(p);
        m.trajectory.push(p);
    }
    let (first, end) = (&rows[0], &rows[rows.len() - 1]);
    m.mission_time_s = end.t_s;
    m.waypoints_done = end.waypoint_index;
    let span_s = end.time_boot_ms.wrapping_sub(first.time_boot_ms) as f64 / 1000.0;
    m.odometry_rate_hz = (rows.len() > 1 && span_s > 0.0).then(|| (rows.len() - 1) as f64 / span_s);
    m.pilot_gain = Some(end.pilot_gain);
    m.tau_max_effective = end.tau_max;
    m.latency.compensation = ctx.controller.latency.compensate;
    // The guidance as the loop built it: the plan's path with the approach from where
    // the vehicle was at the first step; its waypoints and, without a report, the time
    // limit the watchdog set from its length.
    let guidance = crate::control::guidance::Guidance::new(
        &plan.path,
        &plan.legs,
        ppc,
        &ctx.controller.guidance,
    );
    let (total, track_m) = guidance
        .map(|mut g| {
            let out = g.update(&crate::control::ppc::Measurement {
                t_s: first.time_boot_ms as f64 / 1000.0,
                pos_ned_m: [first.x_m, first.y_m],
                vel_ned_mps: [first.vx_mps, first.vy_mps],
                yaw_rad: first.yaw_rad,
            });
            (out.waypoints_total, g.track_length_m())
        })
        .unwrap_or((0, 0.0));
    m.waypoints_total = total.max(end.waypoint_index);
    let w = &ctx.watchdog;
    m.time_limit_s = w.time_limit_s.unwrap_or(
        w.time_limit_factor * track_m / ctx.controller.guidance.cruise_speed_mps
            + w.time_limit_extra_s,
    );
    m
}

/// report.svg, drawn with the planner's canvas (north up, east right, scale bar, legend):
/// the workspace, the water the flown footprint swept (green), the planned path (blue,
/// dashed) and the flown trajectory (red).
pub fn svg(plan: &Plan, report: &Report, trajectory: &[[f64; 2]]) -> String {
    let ws = &plan.workspace;
    let planned: Vec<Coord<f64>> = plan
        .path
        .iter()
        .map(|p| Coord { x: p[0], y: p[1] })
        .collect();
    let flown = decimate(trajectory, ws.footprint_m / 20.0);
    let truth = decimate(&report.true_trajectory, ws.footprint_m / 20.0);
    let true_cov = match report.coverage_true {
        Some(c) => format!(
            ", true {c:.3} (estimate error max {:.2} m, p95 {:.2} m)",
            report.max_estimate_error_m.unwrap_or(0.0),
            report.p95_estimate_error_m.unwrap_or(0.0)
        ),
        None => String::new(),
    };
    let replans = if report.replans.is_empty() && report.contacts == 0 {
        String::new()
    } else {
        format!(
            ", {} replans, reachable coverage {:.3}, contacts {}",
            report.replans.len(),
            report.coverage_reachable,
            report.contacts
        )
    };
    let mut title = format!(
        "{}: coverage {:.3}{true_cov}{replans} (planned {:.3}), redundant {:.3}, mission {:.0} s, max |e|/ρ {:.2}, funnel violations {}",
        ws.name,
        report.coverage,
        report.planned_coverage,
        report.redundant_coverage,
        report.mission_time_s,
        report.max_error_ratio,
        report.funnel_violations
    );
    if let Some(g) = &report.lonlat {
        title.push_str(&format!(
            "; origin {:.7}, {:.7} (lat, lon)",
            g.origin_lat_deg, g.origin_lon_deg
        ));
    }
    let water = water_polygon(plan);
    // The swath is a polyline one footprint wide, so its pixel width needs the canvas's
    // scale: the same picture without it has the same extent.
    let canvas = |swath_px: Option<f64>| {
        let mut c = SvgCanvas::new(&water).title(&title);
        if let Some(px) = swath_px
            && truth.len() >= 2
        {
            c = c.polyline(
                &truth,
                Style::new("#f59e0b", px)
                    .opacity(0.3)
                    .label("covered on the seafloor (true footprint)"),
            );
        }
        if let Some(px) = swath_px
            && flown.len() >= 2
        {
            c = c.polyline(
                &flown,
                Style::new("#22c55e", px)
                    .opacity(0.35)
                    .label("covered (flown footprint)"),
            );
        }
        c = c.polyline(
            &planned,
            Style::new("#2563eb", 1.2)
                .dashed("4 3")
                .label("planned path"),
        );
        // Replans: the obstacle that cut the path, the path abandoned, the new one.
        let coords = |v: &[[f64; 2]]| -> Vec<Coord<f64>> {
            v.iter().map(|p| Coord { x: p[0], y: p[1] }).collect()
        };
        if !report.replans.is_empty() {
            let found: Vec<Polygon<f64>> = report
                .replans
                .iter()
                .map(|r| {
                    let mut ring = coords(&r.obstacle.ring);
                    if let Some(f) = ring.first().copied() {
                        ring.push(f);
                    }
                    Polygon::new(LineString::from(ring), vec![])
                })
                .collect();
            c = c.areas(&found, "#dc2626", 0.6, "discovered obstacles (sonar)");
        }
        for (i, r) in report.replans.iter().enumerate() {
            let mut a = Style::new("#dc2626", 1.0).dashed("2 3");
            let mut b = Style::new("#7c3aed", 1.2);
            if i == 0 {
                a = a.label("abandoned path");
                b = b.label("replanned path");
            }
            c = c.polyline(&coords(&r.abandoned_path), a);
            c = c.polyline(&coords(&r.new_path), b);
        }
        if flown.len() >= 2 {
            c = c.polyline(&flown, Style::trajectory());
        }
        if truth.len() >= 2 {
            c = c.polyline(
                &truth,
                Style::new("#111827", 1.0)
                    .dashed("2 2")
                    .label("true trajectory (SIMSTATE)"),
            );
        }
        c
    };
    let scale = canvas(None).mapping().scale;
    canvas(Some(ws.footprint_m * scale)).render()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The true track's coverage beside the estimate's: a track flown 0.8 m off to the
    /// side on the seafloor leaves a strip unswept that the estimate says was covered.
    #[test]
    fn coverage_on_the_seafloor_is_measured_on_the_true_track_or_said_missing() {
        let ws = planner::types::Workspace {
            name: "strip".into(),
            footprint_m: 1.0,
            polygon: geo::Rect::new((0.0, 0.0), (10.0, 2.0)).to_polygon(),
            origin: None,
            source: String::new(),
        };
        let plan = planner::pipeline::plan(&ws, &Default::default()).unwrap();
        let mut m = FlightMetrics::default();
        let track = |y: f64, m: &mut Vec<[f64; 2]>| {
            for x in 0..=100 {
                m.push([x as f64 * 0.1, y]);
            }
            for x in (0..=100).rev() {
                m.push([x as f64 * 0.1, y + 1.0]);
            }
        };
        track(0.5, &mut m.trajectory);
        let none = truth_summary(&plan, &m);
        assert_eq!(none.coverage_true, None);
        assert_eq!(none.reason.as_deref(), Some(NO_TRUTH_REASON));
        track(1.3, &mut m.true_trajectory);
        m.estimate_error_m = (0..m.true_trajectory.len())
            .map(|k| 0.8 + 0.001 * (k % 100) as f64)
            .collect();
        let t = truth_summary(&plan, &m);
        let estimated = flown_coverage(&plan, &m.trajectory).coverage;
        let truth = t.coverage_true.unwrap();
        assert!(estimated > 0.97, "{estimated}");
        assert!(truth < 0.7 && truth > 0.5, "{truth}");
        assert_eq!(t.reason, None);
        assert!((t.max_estimate_error_m.unwrap() - 0.899).abs() < 1e-9);
        let p95 = t.p95_estimate_error_m.unwrap();
        assert!((0.89..0.899).contains(&p95), "{p95}");
        // A truth for part of the flight is said to be partial.
        m.true_trajectory.truncate(50);
        m.estimate_error_m.truncate(50);
        assert!(
            truth_summary(&plan, &m)
                .reason
                .unwrap()
                .contains("50 of 202")
        );
    }

    #[test]
    fn decimation_keeps_ends_and_spacing() {
        let traj: Vec<[f64; 2]> = (0..=100).map(|i| [i as f64 * 0.01, 0.0]).collect();
        let d = decimate(&traj, 0.1);
        assert_eq!(d.first().unwrap().x, 0.0);
        assert_eq!(d.last().unwrap().x, 1.0);
        assert!(d.len() >= 10 && d.len() <= 12, "{}", d.len());
        for w in d.windows(2).take(d.len() - 2) {
            assert!((w[1].x - w[0].x) >= 0.1 - 1e-9);
        }
    }

    /// The tolerance of a field re-derived from control.csv's text, `(absolute, relative)`:
    /// positions are written to 0.1 mm, e, ρ and τ to 10 µm; everything else (counts, flags,
    /// τ_max, what the plan or context.json say, what the flight recorded) must be equal.
    fn tolerance(path: &str) -> (f64, f64) {
        let field = path.split(['[', '.']).next().unwrap_or("");
        match field {
            // Free water within half a footprint of the flown track, on a raster.
            "coverage" => (1e-3, 0.0),
            "covered_area_m2" => (0.0, 1e-3),
            // A few raster cells of a small box flip with the rounding of the positions.
            "redundant_coverage" => (2e-3, 0.02),
            "max_error_ratio" | "max_error_ratio_axis" => (0.0, 1e-3),
            "max_abs_tau" | "max_abs_tau_unsaturated" => (5e-6, 0.0),
            "distance_travelled_m" => (1e-3, 1e-4),
            _ => (0.0, 0.0),
        }
    }

    /// Every leaf of `a` and `b` (report.json as written) compared, but `skip`'s fields.
    fn differences(a: &Value, b: &Value, path: &str, skip: &[String], out: &mut Vec<String>) {
        let top = path.split(['[', '.']).next().unwrap_or("");
        if skip.iter().any(|s| s == top) {
            return;
        }
        match (a, b) {
            (Value::Object(x), Value::Object(y)) => {
                let keys: std::collections::BTreeSet<_> = x.keys().chain(y.keys()).collect();
                for k in keys {
                    let p = if path.is_empty() {
                        k.clone()
                    } else {
                        format!("{path}.{k}")
                    };
                    match (x.get(k), y.get(k)) {
                        (Some(u), Some(v)) => differences(u, v, &p, skip, out),
                        _ if skip.iter().any(|s| s == k) => {}
                        (u, v) => out.push(format!("{p}: {u:?} vs {v:?}")),
                    }
                }
            }
            (Value::Array(x), Value::Array(y)) if x.len() == y.len() => {
                for (i, (u, v)) in x.iter().zip(y).enumerate() {
                    differences(u, v, &format!("{path}[{i}]"), skip, out);
                }
            }
            (Value::Number(x), Value::Number(y)) => {
                let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
                let (abs, rel) = tolerance(path);
                if (x - y).abs() > abs + rel * x.abs().max(y.abs()) {
                    out.push(format!("{path}: {x} vs {y}"));
                }
            }
            (x, y) if x == y => {}
            (x, y) => out.push(format!("{path}: {x} vs {y}")),
        }
    }

    /// issue 17: `companion report RUN_DIR` rebuilds the live report.json field by field, with
    /// report.json present (the flight's record kept) and after a crash without one (every
    /// field the log carries still equal, the rest named in `rebuilt.not_in_log`). Flown in
    /// lockstep against the emulator in-process over loopback UDP, as `companion mission`.
    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn the_rebuilt_report_equals_the_live_one_field_by_field() {
        use crate::mission::run::{self, RunOptions};
        use crate::mission::supervisor::SupervisorParams;
        use std::sync::Arc;
        use std::sync::atomic::AtomicBool;

        let dir = tempfile::tempdir().unwrap();
        let ws = planner::types::Workspace {
            name: "box".into(),
            footprint_m: 1.0,
            polygon: geo::Rect::new((0.0, 0.0), (4.0, 3.0)).to_polygon(),
            origin: None,
            source: String::new(),
        };
        let plan = planner::pipeline::plan(&ws, &Default::default()).unwrap();
        let cfg = vehicle_emu::server::EmuConfig {
            endpoints: vec!["udpin:127.0.0.1:0".parse().unwrap()],
            speedup: f64::INFINITY,
            lockstep: true,
            ..Default::default()
        };
        let emu = tokio::task::spawn_blocking(move || vehicle_emu::server::spawn(cfg))
            .await
            .unwrap()
            .unwrap();
        let endpoint = crate::link::Endpoint::udpout(emu.local_addrs[0]);
        let mut sp = SupervisorParams::new(ControllerConfig::default());
        sp.depth_m = Some(2.0);
        let mut opts = RunOptions::new(endpoint, sp, dir.path().into());
        opts.progress = false;
        let mut ctx = RunContext::new(
            &opts.supervisor.controller,
            opts.supervisor.setpoint,
            &opts.endpoint,
            None,
            None,
        );
        ctx.thruster_compensation =
            Some(compensation_name(opts.supervisor.actuator.params.compensation).into());
        ctx.parameters.controller = ParamSource::CompiledIn;
        write_context(dir.path(), &ctx).unwrap();
        let out = run::fly(
            &plan.path,
            &plan.legs,
            &opts,
            Arc::new(AtomicBool::new(false)),
        )
        .await
        .unwrap();
        tokio::task::spawn_blocking(move || emu.stop())
            .await
            .unwrap()
            .unwrap();
        assert_eq!(out.ending, Ending::Completed, "{:?}", out.ending);
        let mut rctx = ctx.report_context();
        rctx.funnel = out.funnel.clone();
        let live = build(&plan, &out, &rctx, dir.path());
        write_all(dir.path(), &plan, &live, &out.metrics.trajectory).unwrap();
        // Enough of a flight to compare: steps, a pilot-gain-limited τ_max, corners.
        assert!(live.control_steps > 500, "{}", live.control_steps);
        assert!(live.tau_max_effective[0] > 0.0 && live.tau_max_effective[0] < live.tau_max[0]);
        assert!(live.funnel_resets > 0 && live.distance_travelled_m > 10.0);
        let live_json: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
                .unwrap();

        let fallback = || (ControllerConfig::default(), ParamSource::CompiledIn);
        let skip = vec!["rebuilt".to_string()];
        // 1. With the flight's report.json: every field equal.
        let again = rebuild(dir.path(), fallback()).unwrap();
        let rebuilt: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
                .unwrap();
        let mut diff = Vec::new();
        differences(&live_json, &rebuilt, "", &skip, &mut diff);
        assert!(
            diff.is_empty(),
            "rebuilt with report.json:\n{}",
            diff.join("\n")
        );
        assert_eq!(rebuilt["rebuilt"]["not_in_log"], serde_json::json!([]));
        assert_eq!(again.tau_max_effective, live.tau_max_effective);
        assert_eq!(again.saturated_fraction, live.saturated_fraction);
        for f in ["report.svg", "funnel.svg"] {
            assert!(dir.path().join(f).exists(), "{f}");
        }

        // 2. After a crash: no report.json. What the log carries is still equal; the
        // flight's record is named as not in the log.
        std::fs::remove_file(dir.path().join("report.json")).unwrap();
        let crashed = rebuild(dir.path(), fallback()).unwrap();
        let rebuilt: Value =
            serde_json::from_str(&std::fs::read_to_string(dir.path().join("report.json")).unwrap())
                .unwrap();
        let not_in_log = crashed.rebuilt.as_ref().unwrap().not_in_log.clone();
        assert_eq!(not_in_log, FLIGHT_RECORD);
        let mut skip_crash = skip.clone();
        skip_crash.extend(not_in_log.iter().cloned());
        // `completed` and `funnel_held` follow the ending, which only the flight knew.
        skip_crash.extend(["completed".to_string(), "funnel_held".to_string()]);
        let mut diff = Vec::new();
        differences(&live_json, &rebuilt, "", &skip_crash, &mut diff);
        assert!(
            diff.is_empty(),
            "rebuilt without report.json:\n{}",
            diff.join("\n")
        );
        match &crashed.ending {
            Ending::Aborted(why @ AbortReason::Unreported { .. }) => {
                assert!(why.to_string().contains("without a report"), "{why}")
            }
            e => panic!("{e:?}"),
        }
        // The estimates of what the flight recorded are close to it.
        assert!((crashed.mission_time_s - live.mission_time_s).abs() < 0.2);
        assert!((crashed.time_limit_s - live.time_limit_s).abs() < 0.01 * live.time_limit_s);
        // The rebuilt report, rebuilt again, keeps saying what it did not know.
        let twice = rebuild(dir.path(), fallback()).unwrap();
        assert_eq!(twice.rebuilt.unwrap().not_in_log, not_in_log);
    }

    /// The comparison finds a changed field, a missing one and a float beyond its tolerance.
    #[test]
    fn the_comparison_finds_what_differs() {
        let a = serde_json::json!({"coverage": 0.9, "n": 3, "link": {"x": 1}, "max_abs_tau": [0.1, 0.2]});
        let mut out = Vec::new();
        differences(&a, &a, "", &[], &mut out);
        assert!(out.is_empty());
        let b = serde_json::json!({"coverage": 0.9005, "n": 4, "max_abs_tau": [0.1, 0.20001]});
        differences(&a, &b, "", &[], &mut out);
        assert_eq!(out.len(), 3, "{out:?}");
        assert!(out.iter().any(|d| d.starts_with("n:")));
        assert!(out.iter().any(|d| d.starts_with("link:")));
        assert!(out.iter().any(|d| d.starts_with("max_abs_tau[1]")));
        out.clear();
        differences(
            &a,
            &b,
            "",
            &["n".into(), "link".into(), "max_abs_tau".into()],
            &mut out,
        );
        assert!(out.is_empty(), "{out:?}");
    }
}
