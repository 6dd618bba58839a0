//! `companion tune`: condition (10) of the mission's funnels on its plan and vehicle, the tightest feasible
//! funnels when it fails, and with `--verify` an in-process flight of what it recommends.

use crate::cli::fly::plan_mission;
use crate::cli::{apply_guidance, current};
use crate::config::controller::GuidanceMode;
use crate::config::mission::Mission;
use crate::config::vehicle::Compensation;
use crate::link::SetpointKind;
use crate::mission::simloop::LinkModel;
use anyhow::{Result, anyhow};
use mavedge::cli::values;
use std::io::Write;
use std::path::PathBuf;

/// `companion tune`'s arguments.
#[derive(clap::Args, Clone)]
pub struct TuneArgs {
    /// Mission TOML or a workspace.
    pub file: PathBuf,
    /// Replace τ_max [surge, sway], e.g. 0.1,0.1.
    #[arg(long, value_parser = values::surge_sway, allow_hyphen_values = true)]
    pub tau_max: Option<[f64; 2]>,
    /// Water current N,E in m/s to allow for and to fly the verification in (default:
    /// the mission's emulator current).
    #[arg(long, value_parser = current, allow_hyphen_values = true)]
    pub current: Option<[f64; 2]>,
    /// Guidance mode (overrides the controller file).
    #[arg(long, value_enum)]
    pub guidance: Option<GuidanceMode>,
    /// Pilot gain of the vehicle (MANUAL_CONTROL reaches at most this axis demand).
    #[arg(long, default_value_t = 0.5, value_parser = values::positive_up_to(1.0, ""))]
    pub pilot_gain: f64,
    /// Fly the verdict's parameters against the emulator in-process (lockstep, as fast
    /// as the CPU allows) and report what the flight measured.
    #[arg(long)]
    pub verify: bool,
    /// With --verify: fly the given funnels even when the check proposes others.
    #[arg(long, requires = "verify")]
    pub as_given: bool,
    /// Loop delay (sample to setpoint), s: checked, and flown with --verify.
    #[arg(long, default_value_t = 0.0, value_parser = values::number_in(0.0, 2.0, "s"))]
    pub loop_delay: f64,
    /// With --verify: a simulated link, this mean delay each way, ms (checked too).
    #[arg(long, default_value_t = 0.0, value_parser = values::number_in(0.0, 10_000.0, "ms"))]
    pub link_delay: f64,
    /// With --verify: uniform jitter of the link's delay, ± ms each way (reorders).
    #[arg(long, default_value_t = 0.0, value_parser = values::number_in(0.0, 10_000.0, "ms"))]
    pub link_jitter: f64,
    /// With --verify: probability that a message is lost, each way, in [0, 1).
    #[arg(long, default_value_t = 0.0, value_parser = values::probability)]
    pub link_loss: f64,
    /// With --verify: seed of the link's delays and losses.
    #[arg(long, default_value_t = 1)]
    pub link_seed: u64,
    /// With --verify: the controller ignores the measured delay (`[latency] compensate
    /// = false`).
    #[arg(long)]
    pub no_latency_compensation: bool,
    /// The vehicle as it is (a vehicle file, e.g. params/vehicle/bluerov2-14v.toml, or one
    /// with `odometry_*_noise_std`): its odometry noise enters the floor of ρ_p∞ and
    /// --verify flies it; the companion keeps its own table (`[vehicle.actuator]`).
    #[arg(long, value_name = "FILE")]
    pub vehicle_params: Option<PathBuf>,
    /// White noise of the vehicle's odometry, position m and velocity m/s (std), e.g.
    /// 0.02,0.01: what the floor of ρ_p∞ accounts for after the measurement filter
    /// (default: `[controller.filter]`'s declared figures, else the vehicle file's).
    #[arg(long, value_parser = odometry_noise, value_name = "POS_M,VEL_MPS")]
    pub odometry_noise: Option<[f64; 2]>,
    /// 95 % cross-track error of the vehicle's position estimate, m (its navigation's
    /// drift between fixes): the side overlap `[planner] overlap` that keeps the true
    /// swaths together is derived from it (≥ 2·e95/footprint), and --verify flies it.
    #[arg(long, value_name = "M", value_parser = values::number_in(0.0, 100.0, "m"))]
    pub nav_error_m: Option<f64>,
    /// Navigation preset of the vehicle ("perfect", "dvl-a50", "dvl-a50+ugps"; default: the
    /// `[navigation]` of --vehicle-params): its error budget (`vehicle_emu::model::navigation::
    /// budget`) sets the noise the floor of ρ_p∞ accounts for and the side overlap, and
    /// --verify flies it. The DVL's altitude is the vehicle file's `floor_depth_m` minus the
    /// survey depth.
    #[arg(long, value_parser = navigation_preset, value_name = "PRESET")]
    pub navigation: Option<vehicle_emu::model::navigation::Preset>,
    /// Print the verdict as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs `companion tune`; exit 0 when the given or the proposed funnels are feasible, 3 when neither.
pub fn run(a: &TuneArgs) -> Result<i32> {
    use crate::mission::tune;
    let link = LinkModel::symmetric(
        a.link_delay / 1e3,
        a.link_jitter / 1e3,
        a.link_loss,
        a.link_seed,
    );
    link.validate().map_err(|e| anyhow!("--link-*: {e}"))?;
    let file = &a.file;
    let mut m = Mission::load(file)?;
    let mut controller = m.controller.clone();
    controller.latency.compensate &= !a.no_latency_compensation;
    apply_guidance(&mut controller, a.guidance);
    if let Some(t) = a.tau_max {
        controller.ppc.tau_max = t;
        controller
            .validate()
            .map_err(|e| anyhow!("--tau-max: {e}"))?;
    }
    // The vehicle as it is: its noise keys (or the declared noise) and, for --verify, its
    // thrusters; the companion's table stays `[vehicle.actuator]`'s.
    let mut real_vehicle = match &a.vehicle_params {
        Some(p) => vehicle_emu::model::params::load(p)?,
        None => m.actuator_vehicle.clone(),
    };
    if let Some([p, v]) = a.odometry_noise {
        if !(p.is_finite()
            && v.is_finite()
            && (0.0..=10.0).contains(&p)
            && (0.0..=10.0).contains(&v))
        {
            return Err(anyhow!(
                "--odometry-noise {p},{v}: position m and velocity m/s must be in [0, 10]"
            ));
        }
        real_vehicle.environment.odometry_pos_noise_std_m = p;
        real_vehicle.environment.odometry_vel_noise_std_mps = v;
    }
    if let Some(p) = a.navigation {
        real_vehicle.navigation = vehicle_emu::model::navigation::NavigationSection {
            preset: p,
            ..Default::default()
        };
    }
    let nav = navigation_budget(&m, &controller, &real_vehicle)?;
    if let Some(n) = &nav {
        // What reaches the law of the estimate's error, as white noise: the DVL's velocity
        // noise, and (with fixes) what of a fix's correction stays below the jump absorber's
        // threshold, taken as its 3σ. Larger declared or vehicle-file figures stand.
        let e = &mut real_vehicle.environment;
        e.odometry_pos_noise_std_m = e.odometry_pos_noise_std_m.max(n.pos_noise_std_m);
        e.odometry_vel_noise_std_mps = e.odometry_vel_noise_std_mps.max(n.vel_noise_std_mps);
    }
    let overlap = match (a.nav_error_m, &nav) {
        (None, Some(n)) => {
            let fp = plan_footprint_m(&m)?;
            let o = tune::overlap_for_navigation(n.neighbour_error_m, fp)
                .map_err(|r| anyhow!("--navigation {}: {r}", n.preset))?;
            m.planner.overlap = o;
            Some(serde_json::json!({
                "navigation": n.preset,
                "budget": n.budget,
                "neighbour_error_m": n.neighbour_error_m,
                "footprint_m": fp,
                "overlap": o,
                "displacement_m": n.budget.cross_track_m,
            }))
        }
        _ => None,
    };
    let overlap = match a.nav_error_m {
        None => overlap,
        Some(e) => {
            let fp = plan_footprint_m(&m)?;
            let o =
                tune::overlap_for_navigation(e, fp).map_err(|r| anyhow!("--nav-error-m: {r}"))?;
            m.planner.overlap = o;
            Some(serde_json::json!({"nav_error_95_m": e, "footprint_m": fp, "overlap": o}))
        }
    };
    // The survey displaced as a whole (the budget's displacement bound) loses the strip along
    // the boundary whatever the overlap: past an open-water boundary, plan that far beyond it.
    let margin = match (&nav, &overlap) {
        (Some(n), Some(_)) if a.nav_error_m.is_none() => {
            let margin_m = margin_for_displacement(n.budget.cross_track_m);
            let open_water = workspace_open_water(&m)?;
            let without_m = plan_mission(&m, None)?.path_length_m;
            if open_water {
                m.planner.boundary_margin_m = margin_m;
            }
            Some(serde_json::json!({
                "boundary_margin_m": margin_m,
                "displacement_m": n.budget.cross_track_m,
                "boundary_open_water": open_water,
                "applied": open_water,
                "path_length_without_m": without_m,
                "key": "[planner] boundary_margin_m",
            }))
        }
        _ => None,
    };
    let plan = plan_mission(&m, None)?;
    let compensate = m.vehicle.actuator.compensation != Compensation::Off;
    let actuator =
        crate::control::actuator::ActuatorModel::new(&m.actuator_vehicle, compensate, 0.0);
    let u_limit = match m.vehicle.setpoint {
        SetpointKind::ManualControl => a.pilot_gain,
        SetpointKind::RcOverride => 1.0,
    };
    let current_ned = a.current.unwrap_or(m.emulator.current_ned_mps);
    let cur = current_ned[0].hypot(current_ned[1]);
    let mut noisy_table = m.actuator_vehicle.clone();
    noisy_table.environment.odometry_pos_noise_std_m =
        real_vehicle.environment.odometry_pos_noise_std_m;
    noisy_table.environment.odometry_vel_noise_std_mps =
        real_vehicle.environment.odometry_vel_noise_std_mps;
    let inputs = tune::TuneInputs {
        vehicle: noisy_table,
        tau_reachable: actuator.reachable_tau(u_limit),
        actuator,
        control_rate_hz: m.vehicle.control_rate_hz,
        link_delay_s: a.loop_delay / 2.0 + link.down.delay_s.max(link.up.delay_s),
        current_mps: cur,
        path: plan.path.clone(),
    };
    let given = tune::evaluate(&controller, &inputs);
    let (proposal, proposed) = tune::propose(&controller, &inputs);
    let mut out = std::io::stdout();
    let flown = if a.as_given {
        controller.clone()
    } else {
        proposal.apply(&controller)
    };
    let verification = if a.verify {
        let mut sf =
            crate::mission::simloop::SimFlight::new(flown.clone(), m.actuator_vehicle.clone());
        sf.vehicle = real_vehicle.clone();
        sf.supervisor.actuator.params = m.vehicle.actuator.clone();
        sf.supervisor.setpoint = m.vehicle.setpoint;
        sf.supervisor.watchdog = m.watchdog.clone();
        sf.supervisor.timeouts = m.timeouts.clone();
        sf.supervisor.dive = m.dive.clone();
        sf.supervisor.failsafe = m.failsafe.clone();
        sf.supervisor.depth_m = Some(
            m.vehicle
                .depth_m
                .unwrap_or(crate::config::mission::DEFAULT_SURVEY_DEPTH_M),
        );
        sf.supervisor.control_rate_hz = m.vehicle.control_rate_hz;
        sf.vehicle.environment.current_ned_mps = [current_ned[0], current_ned[1], 0.0];
        sf.sim.speedup = 0.0;
        sf.loop_delay_s = a.loop_delay;
        sf.link = link;
        let v =
            crate::mission::simloop::fly(&plan.path, &plan.legs, &sf).map_err(|e| anyhow!(e))?;
        let cov = crate::output::report::flown_coverage(&plan, &v.metrics.trajectory);
        Some(serde_json::json!({
            "ending": v.ending,
            "lockstep": v.lockstep,
            "link": {
                "delay_ms": link.down.delay_s * 1e3,
                "jitter_ms": link.down.jitter_s * 1e3,
                "loss": link.down.loss,
                "seed": link.seed,
                "lost_down_up": v.link_lost,
            },
            "latency": crate::mission::outcome::LatencyReport {
                law: v.metrics.latency.clone(),
                timesync: Some(v.timesync.clone()),
            },
            "funnel_violations": v.metrics.funnel_violations,
            "max_error_ratio": v.metrics.max_error_ratio,
            "max_abs_tau": v.metrics.max_abs_tau,
            "saturated_fraction": [
                v.metrics.saturated_steps[0] as f64 / v.metrics.steps.max(1) as f64,
                v.metrics.saturated_steps[1] as f64 / v.metrics.steps.max(1) as f64,
            ],
            "tau_max_effective": v.metrics.tau_max_effective,
            "mission_time_s": v.metrics.mission_time_s,
            "coverage": cov.coverage,
            "raw_funnel_violations": v.metrics.raw_funnel_violations,
            "measurement_noise": v.metrics.measurement_noise,
            "delivered_thrust": v.delivered.check(v.metrics.tau_max_effective).map_err(|e| e.to_string()),
            "path_length_m": plan.path_length_m,
            "path_length_over_cruise_speed_s": plan.path_length_m / flown.guidance.cruise_speed_mps,
        }))
    } else {
        None
    };
    if a.json {
        let v = serde_json::json!({
            "given": given,
            "proposal": proposal,
            "proposal_check": proposed,
            "overlap": overlap,
            "boundary_margin": margin,
            "verification": verification,
        });
        let _ = writeln!(out, "{}", serde_json::to_string_pretty(&v)?);
    } else {
        let p = &given.parameters;
        let _ = writeln!(
            out,
            "{}: condition (10) with rho_p_inf {:?} m, lambda_p {:?}, rho_v0/inf {:?}/{:?} m/s, lambda_v {:?}, tau_max {:?} (flown {:.3?}), cruise {} m/s:",
            m.source.display(),
            p.rho_p_inf,
            p.lambda_p,
            p.rho_v0,
            p.rho_v_inf,
            p.lambda_v,
            p.tau_max,
            [given.axes[0].tau_max, given.axes[1].tau_max],
            p.cruise_speed_mps
        );
        for a in &given.axes {
            let _ = writeln!(
                out,
                "  {:5}: needs tau {:.3} of {:.3} (damping {:.3} + reference {:.3} + rho_v {:.3}), tau(0) {:.3}; rho_p floor {:.3} m, corners {:.3} m; closing speed {:.3} of {:.3} m/s spare",
                a.axis,
                a.tau_needed,
                a.tau_max,
                a.tau_damping,
                a.tau_reference_accel,
                a.tau_rho_v_rate,
                a.tau_at_start,
                a.rho_p_floor_m,
                a.rho_p_corner_m,
                a.closing_speed_needed_mps,
                a.speed_margin_mps
            );
        }
        if given.feasible {
            let _ = writeln!(
                out,
                "FEASIBLE: margin {:.2} (binding: {})",
                given.margin, given.binding
            );
        } else {
            for f in &given.failures {
                let _ = writeln!(out, "  fails: {f}");
            }
            let _ = writeln!(
                out,
                "INFEASIBLE; proposal ({}): rho_p_inf {:?} m, lambda_p {:?}, rho_v_inf {:?} m/s, lambda_v {:?}, cruise_speed {} m/s",
                if proposed.feasible {
                    "feasible"
                } else {
                    "still infeasible"
                },
                proposal.rho_p_inf,
                proposal.lambda_p,
                proposal.rho_v_inf,
                proposal.lambda_v,
                proposal.cruise_speed_mps
            );
        }
        let _ = writeln!(
            out,
            "  odometry noise {:.3} m / {:.3} m/s, {:.4} m after the measurement filter (3 sigma of it in the floor)",
            given.odometry_noise.pos_std_m,
            given.odometry_noise.vel_std_mps,
            given.filtered_pos_std_m
        );
        if let Some(o) = &overlap {
            if o.get("navigation").is_some() {
                let _ = writeln!(
                    out,
                    "  navigation {}: side overlap {} (neighbouring sweeps {:.3} m apart in error, footprint {} m); path {:.1} m; \
                     the survey as a whole may be displaced by up to {:.2} m, lost at its edges whatever the overlap",
                    o["navigation"],
                    o["overlap"],
                    o["neighbour_error_m"].as_f64().unwrap_or(0.0),
                    o["footprint_m"],
                    plan.path_length_m,
                    o["displacement_m"].as_f64().unwrap_or(0.0)
                );
            } else {
                let _ = writeln!(
                    out,
                    "  side overlap for the navigation: {} (95 % cross-track error {} m, footprint {} m); path {:.1} m",
                    o["overlap"], o["nav_error_95_m"], o["footprint_m"], plan.path_length_m
                );
            }
        }
        if let Some(g) = &margin {
            let margin_m = g["boundary_margin_m"].as_f64().unwrap_or(0.0);
            let without = g["path_length_without_m"].as_f64().unwrap_or(0.0);
            if g["applied"].as_bool() == Some(true) {
                let _ = writeln!(
                    out,
                    "  boundary margin {margin_m:.1} m past the open-water boundary (the displacement bound): \
                     path {:.1} m with it, {without:.1} m without (+{:.0} %); fly it with `[planner] \
                     boundary_margin_m = {margin_m:.1}` in the mission (and `overlap = {}`)",
                    plan.path_length_m,
                    100.0 * (plan.path_length_m / without.max(1e-9) - 1.0),
                    m.planner.overlap
                );
            } else {
                let _ = writeln!(
                    out,
                    "  boundary margin {margin_m:.1} m would recover the displaced strip, but the workspace's \
                     boundary is a wall: not planned (if it is open water, set `boundary_open_water = true` in \
                     the workspace file and `[planner] boundary_margin_m = {margin_m:.1}` in the mission)"
                );
            }
        }
        if let Some(v) = &verification {
            let _ = writeln!(out, "verification flight (in-process emulator): {v}");
        }
    }
    Ok(if given.feasible || proposed.feasible {
        0
    } else {
        3
    })
}

/// The footprint a mission is planned with (`[planner] footprint_m`, else the workspace's).
fn plan_footprint_m(m: &Mission) -> Result<f64> {
    if let Some(f) = m.planner.footprint_m {
        return Ok(f);
    }
    let loaded = planner::workspace::load(&m.workspace_path, &Default::default())
        .map_err(|e| anyhow!("{e}"))?;
    Ok(loaded.workspace.footprint_m)
}

/// The boundary margin for a survey displaced by up to `displacement_m`: the bound rounded
/// up to the next 0.1 m.
pub(crate) fn margin_for_displacement(displacement_m: f64) -> f64 {
    ((displacement_m * 10.0 - 1e-9).ceil() / 10.0).max(0.0)
}

/// Whether the mission's workspace says its boundary is open water.
fn workspace_open_water(m: &Mission) -> Result<bool> {
    let loaded = planner::workspace::load(&m.workspace_path, &Default::default())
        .map_err(|e| anyhow!("{e}"))?;
    Ok(loaded.workspace.boundary_open_water)
}

/// The navigation's error budget over a mission, as `tune` uses it.
struct NavigationBudget {
    preset: &'static str,
    budget: vehicle_emu::model::navigation::budget::ErrorBudget,
    /// Cross-track error between neighbouring sweeps, m: the rotation and scale over one
    /// sweep spacing plus the random walk over the time between them (what opens gaps
    /// between swaths; the whole budget, `budget.cross_track_m`, displaces the survey as a
    /// whole and is lost at its edges, which overlap does not recover).
    neighbour_error_m: f64,
    pos_noise_std_m: f64,
    vel_noise_std_mps: f64,
}

/// The budget of `vehicle`'s `[navigation]` over `m`'s plan (`None` for `perfect`).
fn navigation_budget(
    m: &Mission,
    controller: &crate::config::controller::ControllerConfig,
    vehicle: &vehicle_emu::model::params::VehicleParams,
) -> Result<Option<NavigationBudget>> {
    use vehicle_emu::model::navigation::{
        NavigationModel,
        budget::{SurveyGeometry, error_budget},
    };
    let model = vehicle
        .navigation
        .resolve()
        .map_err(|(k, why)| anyhow!("{k}: {why}"))?;
    let NavigationModel::Estimated(em) = &model else {
        return Ok(None);
    };
    let plan = plan_mission(m, None)?;
    let cruise = controller.guidance.cruise_speed_mps;
    let depth = m
        .vehicle
        .depth_m
        .unwrap_or(crate::config::mission::DEFAULT_SURVEY_DEPTH_M);
    let extent_m = plan
        .path
        .iter()
        .map(|p| p[0].hypot(p[1]))
        .fold(0.0, f64::max);
    let duration_s = plan.path_length_m / cruise;
    let g = SurveyGeometry {
        extent_m,
        speed_mps: cruise,
        duration_s,
        altitude_m: vehicle.environment.floor_depth_m - depth,
    };
    let budget = error_budget(&model, &g).map_err(|e| {
        anyhow!(
            "--navigation {}: {e} (the floor is the vehicle file's environment.floor_depth_m = {} m,              the survey at {depth} m)",
            vehicle.navigation.preset.name(),
            vehicle.environment.floor_depth_m
        )
    })?;
    let fp = plan_footprint_m(m)?;
    let sweeps = plan.num_sweeps.max(1) as f64;
    let pair_s = (2.0 * plan.path_length_m / sweeps / cruise).min(duration_s);
    let share = if duration_s > 0.0 {
        pair_s / duration_s
    } else {
        1.0
    };
    let neighbour_error_m =
        (budget.rotation_rad + budget.scale_factor_error) * fp + budget.random_m * share.sqrt();
    let vel_noise_std_mps = em.dvl.velocity_noise_std_mps;
    let pos_noise_std_m = if em.fixes.enabled && controller.jumps.enabled {
        controller.jumps.min_jump_m / 3.0
    } else if em.fixes.enabled {
        em.fixes.noise_std_m.max(em.filter.fix_noise_floor_m) / 3.0
    } else {
        vel_noise_std_mps / budget.dvl_rate_hz.max(1.0)
    };
    Ok(Some(NavigationBudget {
        preset: vehicle.navigation.preset.name(),
        budget,
        neighbour_error_m,
        pos_noise_std_m,
        vel_noise_std_mps,
    }))
}

/// `--navigation PRESET`.
fn navigation_preset(s: &str) -> Result<vehicle_emu::model::navigation::Preset, String> {
    use vehicle_emu::model::navigation::Preset;
    Preset::ALL
        .into_iter()
        .find(|p| p.name() == s)
        .ok_or_else(|| {
            let names: Vec<&str> = Preset::ALL.iter().map(|p| p.name()).collect();
            format!(
                "unknown navigation preset {s:?}: one of {}",
                names.join(", ")
            )
        })
}

/// `--odometry-noise POS_M,VEL_MPS`.
fn odometry_noise(s: &str) -> Result<[f64; 2], String> {
    values::numbers(s, ["position m", "velocity m/s"])
}

#[cfg(test)]
mod tests {
    use super::margin_for_displacement;

    #[test]
    fn the_margin_is_the_displacement_bound_rounded_up() {
        assert_eq!(margin_for_displacement(2.1), 2.1);
        assert_eq!(margin_for_displacement(2.13), 2.2);
        assert_eq!(margin_for_displacement(4.41), 4.5);
        assert_eq!(margin_for_displacement(0.0), 0.0);
    }
}
