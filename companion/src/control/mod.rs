//! One control step per odometry sample, composed in one place: guidance → prescribed-
//! performance law → actuator model → axis demand, with the mission's watchdogs on the
//! vehicle's clock and the flight's metrics.
//!
//! [`Controller::step`] is pure: no clock, no socket, no MAVLink. It returns an
//! [`AxisDemand`] (what the vehicle is asked for on its pilot axes) and
//! `crate::link::setpoint` encodes that as MANUAL_CONTROL or RC_CHANNELS_OVERRIDE. The
//! mission supervisor (`crate::mission::supervisor`) calls it on every sample, whichever
//! driver feeds the supervisor.

pub mod actuator;
pub mod filter;
pub mod guidance;
pub mod invariants;
pub mod metrics;
pub mod ppc;
pub mod watchdog;

pub use crate::control::metrics::{FlightMetrics, LatencyMetrics};
pub use crate::control::watchdog::{Verdict, WatchdogParams};

use crate::config::controller::{ControllerConfig, LatencyParams, PpcParams};
use crate::control::actuator::ActuatorModel;
use crate::control::filter::MeasurementFilter;
use crate::control::guidance::{Guidance, GuidanceError};
use crate::control::ppc::{Measurement, PpcOutput, PpcState};
use crate::control::watchdog::Watchdog;
use crate::output::csvlog::ControlRecord;
use planner::types::Leg;

/// What the vehicle is asked for on its pilot axes, each a fraction of the axis's full
/// authority (1 = the full stick, 1900 µs on its RC channel; ArduSub's forward, lateral,
/// yaw and throttle inputs). In ALT_HOLD a zero heave holds the depth and a zero yaw the
/// heading.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AxisDemand {
    /// Forward (surge), body frame, [-1, 1].
    pub forward: f64,
    /// Right (sway), body frame, [-1, 1].
    pub lateral: f64,
    /// Yaw rate demand, clockwise seen from above, [-1, 1].
    pub yaw: f64,
    /// Up (+) / down (−), [-1, 1].
    pub heave: f64,
}

impl AxisDemand {
    /// Sticks centred: ArduSub's ALT_HOLD holds depth and heading.
    pub const NEUTRAL: AxisDemand = AxisDemand {
        forward: 0.0,
        lateral: 0.0,
        yaw: 0.0,
        heave: 0.0,
    };

    /// A straight-down demand of `heave` (negative: down), for a dive.
    pub fn heave(heave: f64) -> AxisDemand {
        AxisDemand {
            heave,
            ..AxisDemand::NEUTRAL
        }
    }

    /// The demand limited to ±`reach` on every axis, and whether anything was cut.
    pub fn clip(self, reach: f64) -> (AxisDemand, bool) {
        let r = reach.clamp(0.0, 1.0);
        let mut clipped = false;
        let mut c = |v: f64| {
            let out = v.clamp(-r, r);
            clipped |= (out - v).abs() > 1e-9;
            out
        };
        let out = AxisDemand {
            forward: c(self.forward),
            lateral: c(self.lateral),
            yaw: c(self.yaw),
            heave: c(self.heave),
        };
        (out, clipped)
    }

    pub fn is_neutral(&self) -> bool {
        *self == AxisDemand::NEUTRAL
    }
}

/// What one step produced.
#[derive(Debug, Clone)]
pub struct StepOutput {
    pub verdict: Verdict,
    /// The axis demand to send (neutral unless flying), within the reach the step was given.
    pub demand: AxisDemand,
    /// The demand had to be cut to the reach.
    pub clipped: bool,
    /// The saturation level in force changed at this step because the reach changed (the
    /// vehicle's pilot gain), and τ_max is now partly out of reach: worth a warning.
    pub tau_max_limited: bool,
    /// The law's step, for logs.
    pub ppc: PpcOutput,
    /// The row of control.csv (only when flying); `sent` and `pilot_gain` are left for the
    /// caller, who knows the wire encoding.
    pub record: Option<ControlRecord>,
    /// max_i |e_i|/ρ_p,i of this step.
    pub error_ratio: f64,
}

/// Guidance, law, actuator model, watchdogs and metrics of one flight.
#[derive(Debug, Clone)]
pub struct Controller {
    guidance: Guidance,
    ppc: PpcParams,
    /// `ppc` with τ_max limited to what the setpoint can carry at the reach.
    ppc_eff: PpcParams,
    reach: Option<f64>,
    actuator: ActuatorModel,
    watchdog_params: WatchdogParams,
    watchdog: Watchdog,
    cruise_speed_mps: f64,
    state: PpcState,
    /// The odometry as guidance and the law see it.
    filter: MeasurementFilter,
    latency: LatencyParams,
    /// The link's filtered round trip, as the caller last set it.
    rtt_s: Option<f64>,
    /// The vehicle's true position at the coming sample, as the caller last set it.
    true_pos_ned_m: Option<[f64; 2]>,
    t_start_s: Option<f64>,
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
        watchdog: WatchdogParams,
    ) -> Result<Self, GuidanceError> {
        let guidance = Guidance::new(path, legs, &controller.ppc, &controller.guidance)?;
        Ok(Controller {
            guidance,
            ppc: controller.ppc.clone(),
            ppc_eff: controller.ppc.clone(),
            reach: None,
            actuator,
            watchdog: Watchdog::new(watchdog.clone()),
            watchdog_params: watchdog,
            cruise_speed_mps: controller.guidance.cruise_speed_mps,
            state: PpcState::new(0.0),
            filter: MeasurementFilter::new(controller.filter.clone()),
            latency: controller.latency.clone(),
            rtt_s: None,
            true_pos_ned_m: None,
            t_start_s: None,
            reset_pending: false,
            metrics: FlightMetrics {
                latency: LatencyMetrics::new(controller.latency.compensate),
                ..FlightMetrics::default()
            },
        })
    }

    /// The link's filtered round trip (`TimeSync::rtt_s`), s, set before each step;
    /// `None` where there is none or it does not apply (lockstep: the setpoint acts at the
    /// sample's own instant). The step turns it into the dead time it predicts over
    /// (`LatencyParams::dead_time_s`); it never reads a clock.
    pub fn set_measured_rtt(&mut self, rtt_s: Option<f64>) {
        self.rtt_s = rtt_s;
    }

    /// The vehicle's true position at the next sample, [north, east] m, where the vehicle
    /// sends its ground truth (`VehicleState::true_pos_ned_m`); recorded beside the
    /// estimate for coverage on the seafloor, never used for control.
    pub fn set_true_position(&mut self, true_pos_ned_m: Option<[f64; 2]>) {
        self.true_pos_ned_m = true_pos_ned_m;
    }

    /// The dead time the next step predicts over, s.
    pub fn dead_time_s(&self) -> f64 {
        self.latency.dead_time_s(self.rtt_s)
    }

    /// The actuator model in use.
    pub fn actuator(&self) -> &ActuatorModel {
        &self.actuator
    }

    /// Limits τ_max to what an axis demand of at most `reach` gives; says whether the
    /// limit changed and now cuts τ_max.
    fn update_reach(&mut self, reach: f64) -> bool {
        if self.reach == Some(reach) {
            return false;
        }
        self.reach = Some(reach);
        let reachable = self.actuator.reachable_tau(reach);
        let mut limited = false;
        for (i, r) in reachable.iter().enumerate() {
            let eff = self.ppc.tau_max[i].min(*r);
            self.metrics.tau_max_unreachable[i] |= eff < self.ppc.tau_max[i] - 1e-9;
            limited |= eff < self.ppc.tau_max[i] - 1e-9;
            self.ppc_eff.tau_max[i] = eff;
        }
        self.metrics.tau_max_effective = self.ppc_eff.tau_max;
        limited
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

    /// Flies on after the vehicle could not fly for a while (a failsafe disarm, re-armed
    /// and back at depth): fresh funnels at `t_s`, and the stall watchdog counts from here.
    pub fn resume(&mut self, t_s: f64) {
        self.reset_funnel(t_s);
        self.watchdog.restart(t_s);
    }

    /// After a takeover moved the vehicle: the path resumes from `pos_ned_m` back to where
    /// the target left off (`Guidance::rejoin`).
    pub fn rejoin(&mut self, pos_ned_m: [f64; 2]) {
        self.guidance.rejoin(pos_ned_m);
    }

    /// One step on one odometry sample. `reach` is the largest axis demand the setpoint
    /// message carries now (the pilot gain for MANUAL_CONTROL, 1 for RC override).
    pub fn step(
        &mut self,
        time_boot_ms: u32,
        meas: &Measurement,
        z_m: f64,
        reach: f64,
    ) -> StepOutput {
        let tau_max_limited = self.update_reach(reach);
        // Guidance, law and watchdogs judge the filtered sample; the flown track (coverage,
        // distance) and control.csv's x/y stay the vehicle's own estimate.
        let raw = *meas;
        let meas = &self.filter.update(&raw);
        self.metrics.measurement_noise = self.filter.noise();
        self.metrics.filtered_steps = self.filter.filtered_samples;
        let t_s = meas.t_s;
        // A reset from outside (odometry gap, failsafe resume) counts at the step that flies it.
        let external_reset = self.reset_pending;
        let t_start = match self.t_start_s {
            Some(t) => t,
            None => {
                self.state = PpcState::new(t_s);
                self.watchdog.restart(t_s);
                self.t_start_s = Some(t_s);
                t_s
            }
        };
        let g = self.guidance.update(meas);
        let m = &mut self.metrics;
        m.waypoints_total = g.waypoints_total;
        m.waypoints_done = g.waypoint_index;
        m.mission_time_s = t_s - t_start;
        if m.time_limit_s == 0.0 {
            m.time_limit_s = self
                .watchdog_params
                .time_limit_for(self.guidance.track_length_m(), self.cruise_speed_mps);
        }
        let idle = |verdict| StepOutput {
            verdict,
            demand: AxisDemand::NEUTRAL,
            clipped: false,
            tau_max_limited,
            ppc: PpcOutput::default(),
            record: None,
            error_ratio: 0.0,
        };
        if g.done {
            m.waypoints_done = g.waypoints_total;
            return idle(Verdict::Completed);
        }
        let progress_m = g.progress * self.guidance.track_length_m();
        let verdict = self.watchdog.check(
            t_s,
            progress_m,
            m.mission_time_s,
            m.time_limit_s,
            g.waypoint_index,
            g.waypoints_total,
        );
        if verdict != Verdict::Fly {
            return idle(verdict);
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
        let (demand, clipped) = AxisDemand {
            forward: u[0],
            lateral: u[1],
            ..AxisDemand::NEUTRAL
        }
        .clip(reach);
        m.clipped_setpoints += clipped as u64;
        let ratio = m.record_step(&raw, &out);
        if let Some(t) = self.true_pos_ned_m {
            m.true_trajectory.push(t);
            m.estimate_error_m
                .push((raw.pos_ned_m[0] - t[0]).hypot(raw.pos_ned_m[1] - t[1]));
        }
        // The same error on the unfiltered estimate, for the report.
        let (sy, cy) = raw.yaw_rad.sin_cos();
        let d = [
            raw.pos_ned_m[0] - g.target.pos_ned_m[0],
            raw.pos_ned_m[1] - g.target.pos_ned_m[1],
        ];
        let e_raw = [cy * d[0] + sy * d[1], -sy * d[0] + cy * d[1]];
        let raw_ratio = (0..2)
            .map(|i| e_raw[i].abs() / out.rho_p[i].max(1e-12))
            .fold(0.0, f64::max);
        m.max_raw_error_ratio = m.max_raw_error_ratio.max(raw_ratio);
        m.raw_funnel_violations += (raw_ratio >= 1.0) as u64;
        let record = ControlRecord {
            t_s: t_s - t_start,
            time_boot_ms,
            x_m: raw.pos_ned_m[0],
            y_m: raw.pos_ned_m[1],
            z_m,
            vx_mps: raw.vel_ned_mps[0],
            vy_mps: raw.vel_ned_mps[1],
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
            sent: [0, 0],
            pilot_gain: 0.0,
            tau_max: self.ppc_eff.tau_max,
            saturated: out.saturated,
            funnel_broken_v: out.funnel_broken_v,
            clipped,
        };
        StepOutput {
            verdict: Verdict::Fly,
            demand,
            clipped,
            tau_max_limited,
            ppc: out,
            record: Some(record),
            error_ratio: ratio,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_demand_is_clipped_to_the_reach_and_says_so() {
        let d = AxisDemand {
            forward: 0.3,
            lateral: -0.7,
            ..AxisDemand::NEUTRAL
        };
        assert_eq!(d.clip(1.0), (d, false));
        let (c, clipped) = d.clip(0.5);
        assert!(clipped);
        assert_eq!((c.forward, c.lateral), (0.3, -0.5));
        assert!(AxisDemand::NEUTRAL.is_neutral() && !d.is_neutral());
        assert_eq!(AxisDemand::heave(-0.2).heave, -0.2);
    }
}
