//! One control step per odometry sample, composed in one place: guidance → prescribed-
//! performance law → actuator model → axis demand, with the mission's watchdogs on the
//! vehicle's clock and the flight's metrics.
//!
//! [`Controller::step`] is pure: no clock, no socket. `run` feeds it samples from the link
//! and sends what it returns; `simloop` feeds it from an in-process emulator. Both fly
//! the same code.

pub mod actuator;
pub mod guidance;
pub mod invariants;
pub mod ppc;

use crate::config::controller::{ControllerConfig, LatencyParams, PpcParams};
use crate::control::actuator::ActuatorModel;
use crate::control::guidance::{Guidance, GuidanceError};
use crate::control::ppc::{Measurement, PpcOutput, PpcState};
use crate::link::timesync::TimeSyncStats;
use crate::link::{Setpoint, SetpointKind, encode_setpoint};
use crate::output::csvlog::ControlRecord;
use mavlink::dialects::ardupilotmega::MavMessage;
use planner::types::Leg;
use serde::{Deserialize, Serialize};

/// The mission's own watchdogs, on vehicle time (`[watchdog]` of a mission file).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogParams {
    /// No progress along the path for this long (vehicle time, s) ends the mission as
    /// stalled. A waypoint of the paper's scheme takes at most about 30 s (ρ_p from 2 m
    /// to its floor at λ_p = 0.15), a cruise corner less: 120 s is four of those.
    pub stall_s: f64,
    /// What counts as progress: the target's advance along the path, metres.
    pub min_progress_m: f64,
    /// Mission time limit (vehicle time from the first control step, s); `None` =
    /// `time_limit_factor` × path / cruise speed + `time_limit_extra_s`.
    pub time_limit_s: Option<f64>,
    /// Multiple of the nominal time (path with approach / cruise speed) allowed.
    pub time_limit_factor: f64,
    /// Added to the derived limit, s (start-up transients, the last stop).
    pub time_limit_extra_s: f64,
}

impl Default for WatchdogParams {
    fn default() -> Self {
        WatchdogParams {
            stall_s: 120.0,
            min_progress_m: 0.25,
            time_limit_s: None,
            time_limit_factor: 3.0,
            time_limit_extra_s: 120.0,
        }
    }
}

impl WatchdogParams {
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "watchdog.{name} must be a finite number > 0, got {v}"
                ))
            }
        };
        pos("stall_s", self.stall_s)?;
        pos("min_progress_m", self.min_progress_m)?;
        pos("time_limit_factor", self.time_limit_factor)?;
        if !(self.time_limit_extra_s.is_finite() && self.time_limit_extra_s >= 0.0) {
            return Err(format!(
                "watchdog.time_limit_extra_s must be >= 0, got {}",
                self.time_limit_extra_s
            ));
        }
        if let Some(t) = self.time_limit_s {
            pos("time_limit_s", t)?;
        }
        Ok(())
    }
}

/// What the loop measured, for report.json.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FlightMetrics {
    pub steps: u64,
    pub mission_time_s: f64,
    pub waypoints_done: usize,
    pub waypoints_total: usize,
    pub max_error_ratio: f64,
    pub max_error_ratio_axis: [f64; 2],
    /// Control steps in which |e| ≥ ρ_p on some axis.
    pub funnel_violations: u64,
    pub velocity_funnel_breaks: u64,
    pub saturated_steps: [u64; 2],
    pub max_abs_tau: [f64; 2],
    pub max_abs_tau_unsaturated: [f64; 2],
    pub max_abs_v_mod_mps: [f64; 2],
    pub clipped_setpoints: u64,
    pub funnel_resets: u64,
    pub distance_travelled_m: f64,
    pub odometry_losses: u64,
    /// Times the mission re-armed and went on after the vehicle's failsafe disarmed it
    /// (`after_failsafe_disarm = "resume"`).
    pub failsafe_resumes: u32,
    pub odometry_rate_hz: Option<f64>,
    pub pilot_gain: Option<f64>,
    /// τ_max that cannot be reached at the vehicle's pilot gain (MANUAL_CONTROL): [surge, sway].
    pub tau_max_unreachable: [bool; 2],
    /// The saturation level the law flew: τ_max, or less where the setpoint message cannot
    /// carry it (pilot gain), [surge, sway].
    pub tau_max_effective: [f64; 2],
    /// Mission time limit in force, vehicle seconds.
    pub time_limit_s: f64,
    /// The link's measured delay and the dead time the law predicted over.
    pub latency: LatencyMetrics,
    /// Flown trajectory (x, y) in local NED, one point per control step.
    #[serde(skip)]
    pub trajectory: Vec<[f64; 2]>,
}

/// The delay the controller saw and used, for report.json.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LatencyMetrics {
    /// `[latency] compensate` as flown.
    pub compensation: bool,
    /// The extra prediction horizon D the law took (`ppc::step_with_dead_time`; the
    /// measured dead time times `[latency] prediction_gain`), over the control steps:
    /// mean, largest, and at the last step, ms.
    pub dead_time_mean_ms: f64,
    pub dead_time_max_ms: f64,
    pub dead_time_last_ms: f64,
    /// The TIMESYNC round trips of the link (set by the loop that owns the link).
    pub timesync: Option<TimeSyncStats>,
    #[serde(skip)]
    dead_time_sum_s: f64,
}

/// How a step ended the mission, if it did.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Keep flying: send `setpoint`.
    Fly,
    /// The last target is reached.
    Completed,
    /// No progress along the path for `for_s` vehicle seconds.
    Stalled {
        waypoint: usize,
        total: usize,
        for_s: f64,
    },
    /// The mission's time limit passed.
    TimeLimit { limit_s: f64 },
}

/// What one step produced.
#[derive(Debug, Clone)]
pub struct StepOutput {
    pub verdict: Verdict,
    /// The axis demand to send (neutral unless flying).
    pub setpoint: Setpoint,
    /// The law's step, for logs.
    pub ppc: PpcOutput,
    /// The row of control.csv (only when flying).
    pub record: Option<ControlRecord>,
    /// max_i |e_i|/ρ_p,i of this step.
    pub error_ratio: f64,
}

/// Guidance, law, actuator model, watchdogs and metrics of one flight.
#[derive(Debug, Clone)]
pub struct Controller {
    guidance: Guidance,
    ppc: PpcParams,
    /// `ppc` with τ_max limited to what the setpoint can carry at `gain`.
    ppc_eff: PpcParams,
    gain: Option<f64>,
    kind: SetpointKind,
    actuator: ActuatorModel,
    watchdog: WatchdogParams,
    cruise_speed_mps: f64,
    state: PpcState,
    latency: LatencyParams,
    /// The link's filtered round trip, as the loop last set it.
    rtt_s: Option<f64>,
    t_start_s: Option<f64>,
    last_pos: Option<[f64; 2]>,
    best_progress_m: f64,
    progress_at_s: f64,
    /// A reset by [`Controller::reset_funnel`] not yet in a control.csv row.
    reset_pending: bool,
    pub metrics: FlightMetrics,
}

impl Controller {
    pub fn new(
        path: &[[f64; 2]],
        legs: &[Leg],
        controller: &ControllerConfig,
        actuator: ActuatorModel,
        kind: SetpointKind,
        watchdog: WatchdogParams,
    ) -> Result<Self, GuidanceError> {
        let guidance = Guidance::new(path, legs, &controller.ppc, &controller.guidance)?;
        Ok(Controller {
            guidance,
            ppc: controller.ppc.clone(),
            ppc_eff: controller.ppc.clone(),
            gain: None,
            kind,
            actuator,
            watchdog,
            cruise_speed_mps: controller.guidance.cruise_speed_mps,
            state: PpcState::new(0.0),
            latency: controller.latency.clone(),
            rtt_s: None,
            t_start_s: None,
            last_pos: None,
            best_progress_m: 0.0,
            progress_at_s: 0.0,
            reset_pending: false,
            metrics: FlightMetrics {
                latency: LatencyMetrics {
                    compensation: controller.latency.compensate,
                    ..LatencyMetrics::default()
                },
                ..FlightMetrics::default()
            },
        })
    }

    /// The link's filtered round trip (`TimeSync::rtt_s`), s, set by the loop before each
    /// step; `None` where there is none or it does not apply (lockstep: the setpoint acts at
    /// the sample's own instant). The step turns it into the dead time it predicts over
    /// (`LatencyParams::dead_time_s`); it never reads a clock.
    pub fn set_measured_rtt(&mut self, rtt_s: Option<f64>) {
        self.rtt_s = rtt_s;
    }

    /// The dead time the next step predicts over, s.
    pub fn dead_time_s(&self) -> f64 {
        self.latency.dead_time_s(self.rtt_s)
    }

    /// The actuator model in use.
    pub fn actuator(&self) -> &ActuatorModel {
        &self.actuator
    }

    /// Limits τ_max to what the setpoint message reaches at this pilot gain; warns once
    /// per change through the returned flag.
    fn update_gain(&mut self, gain: f64) -> bool {
        if self.gain == Some(gain) {
            return false;
        }
        self.gain = Some(gain);
        let u_limit = match self.kind {
            SetpointKind::ManualControl => gain,
            SetpointKind::RcOverride => 1.0,
        };
        let reach = self.actuator.reachable_tau(u_limit);
        let mut changed = false;
        for (i, r) in reach.iter().enumerate() {
            let eff = self.ppc.tau_max[i].min(*r);
            self.metrics.tau_max_unreachable[i] |= eff < self.ppc.tau_max[i] - 1e-9;
            changed |= eff < self.ppc.tau_max[i] - 1e-9;
            self.ppc_eff.tau_max[i] = eff;
        }
        self.metrics.pilot_gain = Some(gain);
        self.metrics.tau_max_effective = self.ppc_eff.tau_max;
        changed
    }

    /// The saturation level flown now, [surge, sway].
    pub fn tau_max_effective(&self) -> [f64; 2] {
        self.ppc_eff.tau_max
    }

    /// Starts fresh funnels at `t_s` (after an odometry gap); the next control.csv row says so.
    pub fn reset_funnel(&mut self, t_s: f64) {
        self.state = self.state.reinit(t_s);
        self.guidance.notify_funnel_reset(t_s);
        self.reset_pending = true;
    }

    /// One step on one odometry sample. `gain` is the vehicle's pilot gain now; returns
    /// whether the τ_max in force changed (for a warning) with the output.
    pub fn step(
        &mut self,
        time_boot_ms: u32,
        meas: &Measurement,
        z_m: f64,
        gain: f64,
    ) -> (StepOutput, bool) {
        let gain_changed = self.update_gain(gain);
        let t_s = meas.t_s;
        // A reset from outside (odometry gap, failsafe resume) counts at the step that flies it.
        let external_reset = self.reset_pending;
        let t_start = *self.t_start_s.get_or_insert_with(|| {
            self.state = PpcState::new(t_s);
            self.progress_at_s = t_s;
            t_s
        });
        let m = &mut self.metrics;
        let g = self.guidance.update(meas);
        m.waypoints_total = g.waypoints_total;
        m.waypoints_done = g.waypoint_index;
        m.mission_time_s = t_s - t_start;
        if m.time_limit_s == 0.0 {
            m.time_limit_s = self.watchdog.time_limit_s.unwrap_or(
                self.watchdog.time_limit_factor * self.guidance.track_length_m()
                    / self.cruise_speed_mps
                    + self.watchdog.time_limit_extra_s,
            );
        }
        let idle = |verdict| StepOutput {
            verdict,
            setpoint: Setpoint::NEUTRAL,
            ppc: PpcOutput::default(),
            record: None,
            error_ratio: 0.0,
        };
        if g.done {
            m.waypoints_done = g.waypoints_total;
            return (idle(Verdict::Completed), gain_changed);
        }
        // Watchdogs on vehicle time.
        let progress_m = g.progress * self.guidance.track_length_m();
        if progress_m >= self.best_progress_m + self.watchdog.min_progress_m {
            self.best_progress_m = progress_m;
            self.progress_at_s = t_s;
        }
        if t_s - self.progress_at_s > self.watchdog.stall_s {
            let verdict = Verdict::Stalled {
                waypoint: (g.waypoint_index + 1).min(g.waypoints_total),
                total: g.waypoints_total,
                for_s: t_s - self.progress_at_s,
            };
            return (idle(verdict), gain_changed);
        }
        if m.mission_time_s > m.time_limit_s {
            let verdict = Verdict::TimeLimit {
                limit_s: m.time_limit_s,
            };
            return (idle(verdict), gain_changed);
        }
        if g.reset_funnel {
            self.state = self.state.reinit(t_s);
        }
        let funnel_reset = g.reset_funnel || external_reset;
        m.funnel_resets += funnel_reset as u64;
        self.reset_pending = false;
        let dead_time_s = self.latency.dead_time_s(self.rtt_s);
        let (next, out) =
            ppc::step_with_dead_time(&self.state, &self.ppc_eff, meas, &g.target, dead_time_s);
        self.state = next;
        let u = self.actuator.command_for(out.tau_sat);
        let sp = Setpoint {
            surge: u[0],
            sway: u[1],
            heave: 0.0,
        };
        let (sent_msg, clipped) = encode_setpoint(sp, self.kind, gain, 0, 0);
        let sent = match sent_msg {
            MavMessage::MANUAL_CONTROL(mc) => [mc.x as i32, mc.y as i32],
            MavMessage::RC_CHANNELS_OVERRIDE(rc) => [rc.chan5_raw as i32, rc.chan6_raw as i32],
            _ => [0, 0],
        };
        m.clipped_setpoints += clipped as u64;

        m.steps += 1;
        let mut ratio = 0.0f64;
        for i in 0..2 {
            let r = out.e_body_m[i].abs() / out.rho_p[i].max(1e-12);
            m.max_error_ratio_axis[i] = m.max_error_ratio_axis[i].max(r);
            ratio = ratio.max(r);
            m.max_abs_tau[i] = m.max_abs_tau[i].max(out.tau_sat[i].abs());
            m.max_abs_tau_unsaturated[i] = m.max_abs_tau_unsaturated[i].max(out.tau[i].abs());
            m.max_abs_v_mod_mps[i] = m.max_abs_v_mod_mps[i].max(out.v_mod[i].abs());
            m.saturated_steps[i] += out.saturated[i] as u64;
        }
        m.max_error_ratio = m.max_error_ratio.max(ratio);
        let lat = &mut m.latency;
        lat.dead_time_sum_s += out.dead_time_s;
        lat.dead_time_mean_ms = 1e3 * lat.dead_time_sum_s / m.steps as f64;
        lat.dead_time_max_ms = lat.dead_time_max_ms.max(1e3 * out.dead_time_s);
        lat.dead_time_last_ms = 1e3 * out.dead_time_s;
        m.funnel_violations += out.funnel_broken_p.iter().any(|&b| b) as u64;
        m.velocity_funnel_breaks += out.funnel_broken_v.iter().any(|&b| b) as u64;
        if let Some(lp) = self.last_pos {
            m.distance_travelled_m += (meas.pos_ned_m[0] - lp[0]).hypot(meas.pos_ned_m[1] - lp[1]);
        }
        self.last_pos = Some(meas.pos_ned_m);
        m.trajectory.push(meas.pos_ned_m);

        let record = ControlRecord {
            t_s: t_s - t_start,
            time_boot_ms,
            x_m: meas.pos_ned_m[0],
            y_m: meas.pos_ned_m[1],
            z_m,
            vx_mps: meas.vel_ned_mps[0],
            vy_mps: meas.vel_ned_mps[1],
            yaw_rad: meas.yaw_rad,
            target_x_m: g.target.pos_ned_m[0],
            target_y_m: g.target.pos_ned_m[1],
            target_vx_mps: g.target.vel_ned_mps[0],
            target_vy_mps: g.target.vel_ned_mps[1],
            waypoint_index: g.waypoint_index,
            funnel_reset,
            t_funnel_s: out.t_rel_s,
            e_m: out.e_body_m,
            rho_p_m: out.rho_p,
            rho_v_mps: out.rho_v,
            xi_p: out.xi_p,
            xi_v: out.xi_v,
            v_d_mps: out.v_d,
            v_mod_mps: out.v_mod,
            tau: out.tau,
            tau_sat: out.tau_sat,
            funnel_broken_p: out.funnel_broken_p,
            sent,
            pilot_gain: gain,
            tau_max: self.ppc_eff.tau_max,
            saturated: out.saturated,
            funnel_broken_v: out.funnel_broken_v,
            clipped,
        };
        (
            StepOutput {
                verdict: Verdict::Fly,
                setpoint: sp,
                ppc: out,
                record: Some(record),
                error_ratio: ratio,
            },
            gain_changed,
        )
    }
}
