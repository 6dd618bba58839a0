//! What a mission produced: report.json (coverage of the flown trajectory, funnel and
//! saturation figures, timing) and report.svg (workspace, planned path, flown trajectory,
//! covered area), beside control.csv, telemetry.tlog and plan.json.

use crate::link::{LinkStats, StatusText};
use crate::run::{Ending, FlightOutcome};
use geo::{Coord, LineString, Polygon};
use planner::Plan;
use planner::svg::{Style, SvgCanvas};
use serde::Serialize;
use std::path::{Path, PathBuf};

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
    pub funnel: Option<crate::tune::FunnelCheck>,
    /// The saturation level the law flew (τ_max, or less where the pilot gain limits it).
    pub tau_max_effective: [f64; 2],
    /// Thruster compensation: "model" (dead band and curve inverted), "off".
    pub thruster_compensation: String,
    /// Mission time limit in force, vehicle seconds.
    pub time_limit_s: f64,
    /// Vehicle time from the first control step to the end, seconds.
    pub mission_time_s: f64,
    /// Waypoints (targets) of the guidance, and how many were reached.
    pub waypoints: usize,
    pub waypoints_done: usize,
    /// Free water within half a footprint of the flown trajectory / free water.
    pub coverage: f64,
    /// The same for the planned path (from plan.json).
    pub planned_coverage: f64,
    /// Free water covered more than once by the flown trajectory / free water.
    pub redundant_coverage: f64,
    pub covered_area_m2: f64,
    pub free_area_m2: f64,
    /// max over the mission and both axes of |e_i| / ρ_p,i.
    pub max_error_ratio: f64,
    /// Per axis `[surge, sway]`.
    pub max_error_ratio_axis: [f64; 2],
    /// Control steps where the position error reached its funnel on some axis.
    pub funnel_violations: u64,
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
    pub vehicle_messages: Vec<StatusText>,
    pub files: ReportFiles,
}

#[derive(Debug, Clone, Serialize)]
pub struct ReportFiles {
    pub control_csv: PathBuf,
    pub telemetry_tlog: PathBuf,
    pub plan_json: PathBuf,
    pub report_svg: PathBuf,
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
    pub funnel: Option<crate::tune::FunnelCheck>,
    pub thruster_compensation: String,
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
    let steps = m.steps.max(1) as f64;
    Report {
        completed: outcome.ending == Ending::Completed,
        ending: outcome.ending.clone(),
        funnel_held: outcome.ending == Ending::Completed && m.funnel_violations == 0,
        funnel: ctx.funnel.clone(),
        tau_max_effective: m.tau_max_effective,
        thruster_compensation: ctx.thruster_compensation.clone(),
        time_limit_s: m.time_limit_s,
        mission_time_s: m.mission_time_s,
        waypoints: m.waypoints_total,
        waypoints_done: m.waypoints_done,
        coverage: cov.coverage,
        planned_coverage: plan.planned_coverage,
        redundant_coverage: cov.redundant_coverage,
        covered_area_m2: cov.covered_area_m2,
        free_area_m2: cov.free_area_m2,
        max_error_ratio: m.max_error_ratio,
        max_error_ratio_axis: m.max_error_ratio_axis,
        funnel_violations: m.funnel_violations,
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
        clipped_setpoints: m.clipped_setpoints,
        workspace: plan.workspace.name.clone(),
        footprint_m: plan.workspace.footprint_m,
        endpoint: ctx.endpoint.clone(),
        speedup: ctx.speedup,
        current_ned_mps: ctx.current_ned_mps,
        link: outcome.link,
        vehicle_messages: outcome.statustexts.clone(),
        files: ReportFiles {
            control_csv: outcome.csv_path.clone(),
            telemetry_tlog: outcome.tlog_path.clone(),
            plan_json: out_dir.join("plan.json"),
            report_svg: out_dir.join("report.svg"),
        },
    }
}

/// Writes plan.json, report.json and report.svg into `out_dir`.
pub fn write_all(
    out_dir: &Path,
    plan: &Plan,
    report: &Report,
    trajectory: &[[f64; 2]],
) -> std::io::Result<()> {
    std::fs::create_dir_all(out_dir)?;
    std::fs::write(
        out_dir.join("plan.json"),
        serde_json::to_string_pretty(plan).map_err(std::io::Error::other)?,
    )?;
    std::fs::write(
        out_dir.join("report.json"),
        serde_json::to_string_pretty(report).map_err(std::io::Error::other)?,
    )?;
    std::fs::write(out_dir.join("report.svg"), svg(plan, report, trajectory))?;
    Ok(())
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
    let title = format!(
        "{}: coverage {:.3} (planned {:.3}), redundant {:.3}, mission {:.0} s, max |e|/ρ {:.2}, funnel violations {}",
        ws.name,
        report.coverage,
        report.planned_coverage,
        report.redundant_coverage,
        report.mission_time_s,
        report.max_error_ratio,
        report.funnel_violations
    );
    let water = water_polygon(plan);
    // The swath is a polyline one footprint wide, so its pixel width needs the canvas's
    // scale: the same picture without it has the same extent.
    let canvas = |swath_px: Option<f64>| {
        let mut c = SvgCanvas::new(&water).title(&title);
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
        if flown.len() >= 2 {
            c = c.polyline(&flown, Style::trajectory());
        }
        c
    };
    let scale = canvas(None).mapping().scale;
    canvas(Some(ws.footprint_m * scale)).render()
}

#[cfg(test)]
mod tests {
    use super::*;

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
}
