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
pub mod jumps;
pub mod metrics;
pub mod ppc;
pub mod watchdog;

pub use crate::control::metrics::{FlightMetrics, LatencyMetrics};
pub use crate::control::watchdog::{Verdict, WatchdogParams};

use crate::config::controller::{ControllerConfig, LatencyParams, PpcParams};
use crate::control::actuator::ActuatorModel;
use crate::control::filter::MeasurementFilter;
use crate::control::guidance::{Guidance, GuidanceError};
use crate::control::jumps::JumpAbsorber;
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
    /// Estimate jumps taken into the reference, before the filter.
    jumps: JumpAbsorber,
    latency: LatencyParams,
    /// The link's filtered round trip, as the caller last set it.
    rtt_s: Option<f64>,
    /// The vehicle's true position at the coming sample, as the caller last set it.
    true_pos_ned_m: Option<[f64; 2]>,
    t_start_s: Option<f64>,
    /// A reset by [`Controller::reset_funnel`] not yet in a control.csv row.
    reset_pending: bool,
    /// Holding station on this point (while the rest of the survey is replanned).
    hold_ned_m: Option<[f64; 2]>,
    controller_config: ControllerConfig,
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
            jumps: JumpAbsorber::new(controller.jumps.clone()),
            latency: controller.latency.clone(),
            rtt_s: None,
            true_pos_ned_m: None,
            t_start_s: None,
            reset_pending: false,
            hold_ned_m: None,
            controller_config: controller.clone(),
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

    /// Holds station on `point_ned_m` from `t_s` on: the target is the point at rest, with
    /// fresh funnels at it (as at a waypoint), and the stall watchdog does not count the
    /// hold as a stall. Ends with [`Controller::replace_path`].
    pub fn hold(&mut self, point_ned_m: [f64; 2], t_s: f64) {
        self.hold_ned_m = Some(point_ned_m);
        self.reset_funnel(t_s);
    }

    /// Whether the controller is holding station.
    pub fn holding(&self) -> Option<[f64; 2]> {
        self.hold_ned_m
    }

    /// What is left of the path ahead of the target (see `Guidance::remaining_path`).
    pub fn remaining_path(&self) -> Vec<[f64; 2]> {
        self.guidance.remaining_path()
    }

    /// Flies `path` from here on (a replanned rest of the survey): guidance starts on it
    /// as on a new plan (its first sample restarts the funnels, as at a waypoint), the
    /// hold ends, the stall watchdog counts from `t_s` and the time limit becomes the
    /// time flown so far plus the new path's own limit.
    pub fn replace_path(
        &mut self,
        path: &[[f64; 2]],
        legs: &[Leg],
        t_s: f64,
    ) -> Result<(), GuidanceError> {
        let c = &self.controller_config;
        let g = Guidance::new(path, legs, &c.ppc, &c.guidance)?;
        self.guidance = g;
        self.hold_ned_m = None;
        // Progress is measured along the new path from here.
        self.watchdog = Watchdog::new(self.watchdog_params.clone());
        self.watchdog.restart(t_s);
        let new_len: f64 = path
            .windows(2)
            .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
            .sum();
        let t_start = self.t_start_s.unwrap_or(t_s);
        self.metrics.time_limit_s = (t_s - t_start)
            + self
                .watchdog_params
                .time_limit_for(new_len, self.cruise_speed_mps);
        Ok(())
    }

    /// Guidance's output while holding station on `p`: the point at rest, the progress
    /// where it was.
    fn hold_output(&self, p: [f64; 2]) -> crate::control::guidance::GuidanceOutput {
        let m = &self.metrics;
        crate::control::guidance::GuidanceOutput {
            target: crate::control::ppc::Target::waypoint(p),
            reset_funnel: false,
            waypoint_index: m.waypoints_done,
            waypoints_total: m.waypoints_total,
            progress: 0.0,
            leg: None,
            error_ratio: 0.0,
            speed_factor: 0.0,
            done: false,
        }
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
        // An estimate jump is taken into the reference (`control::jumps`) before the filter
        // measures the noise; guidance and the law fly on the estimate minus that shift.
        let rho_v_inf = self.ppc.rho_v_inf[0].min(self.ppc.rho_v_inf[1]);
        let absorbed = self.jumps.update(&raw, self.filter.noise(), rho_v_inf);
        self.metrics.estimate_jumps = self.jumps.figures;
        let meas = &self.filter.update(&absorbed);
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
        let g = match self.hold_ned_m {
            Some(p) => self.hold_output(p),
            None => self.guidance.update(meas),
        };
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
        // Holding station is no stall: the watchdog restarts when the new path comes.
        let verdict = if self.hold_ned_m.is_some() {
            if m.mission_time_s > m.time_limit_s {
                Verdict::TimeLimit {
                    limit_s: m.time_limit_s,
                }
            } else {
                Verdict::Fly
            }
        } else {
            self.watchdog.check(
                t_s,
                progress_m,
                m.mission_time_s,
                m.time_limit_s,
                g.waypoint_index,
                g.waypoints_total,
            )
        };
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

    /// A planar point mass at heading north (body = NED) under the actuator's force, with
    /// linear and quadratic drag (about a BlueROV2's in surge), and an estimate that is the
    /// truth plus `offset(t)`. Flies a 30 m sweep north at section 4.3's parameters; returns
    /// the controller and the true east position at the end.
    fn fly_with_estimate_offset(
        jumps: bool,
        offset: impl Fn(f64) -> [f64; 2],
    ) -> (Controller, f64, Verdict) {
        let mut cfg = ControllerConfig::default();
        cfg.jumps.enabled = jumps;
        let vehicle = vehicle_emu::model::params::VehicleParams::default();
        let actuator = ActuatorModel::new(&vehicle, true, 0.0);
        let path = [[0.0, 0.0], [30.0, 0.0]];
        let mut c = Controller::new(&path, &[], &cfg, actuator, WatchdogParams::default())
            .expect("a controller");
        let (mass_kg, lin, quad) = (19.9, 5.0, 20.0);
        let (mut p, mut v) = ([0.0f64, -offset(0.0)[1]], [0.0f64; 2]);
        let dt = 0.05;
        let mut verdict = Verdict::Fly;
        for k in 0..4000u32 {
            let t = k as f64 * dt;
            let o = offset(t);
            let meas = Measurement {
                t_s: t,
                pos_ned_m: [p[0] + o[0], p[1] + o[1]],
                vel_ned_mps: v,
                yaw_rad: 0.0,
            };
            let out = c.step((t * 1000.0) as u32, &meas, 2.0, 1.0);
            verdict = out.verdict;
            if verdict != Verdict::Fly {
                break;
            }
            let u = [out.demand.forward, out.demand.lateral];
            for _ in 0..10 {
                let f = c.actuator().force_n(u);
                for i in 0..2 {
                    let a = (f[i] - lin * v[i] - quad * v[i] * v[i].abs()) / mass_kg;
                    v[i] += a * dt / 10.0;
                    p[i] += v[i] * dt / 10.0;
                }
            }
        }
        (c, p[1], verdict)
    }

    /// Issue 16: an aiding correction (a fix, an EKF position reset) steps the estimate by
    /// 0.3 m across the sweep mid-way: before it the estimate was 0.3 m off, so the true
    /// track was. Taken into the reference, the step breaks no funnel and the vehicle then
    /// converges onto the path; given to the law as error it breaks section 4.3's 0.1 m
    /// funnel.
    #[test]
    fn a_step_in_the_estimate_mid_sweep_breaks_no_funnel_and_the_vehicle_converges_to_the_path() {
        let offset = |t: f64| if t < 40.0 { [0.0, -0.3] } else { [0.0, 0.0] };
        let (c, east_m, verdict) = fly_with_estimate_offset(true, offset);
        assert_eq!(verdict, Verdict::Completed);
        let m = &c.metrics;
        assert_eq!(m.funnel_violations, 0, "max |e|/ρ {}", m.max_error_ratio);
        assert_eq!(m.estimate_jumps.count, 1, "{:?}", m.estimate_jumps);
        assert!(
            (m.estimate_jumps.max_m - 0.3).abs() < 0.01,
            "{:?}",
            m.estimate_jumps
        );
        // The true track is on the path at the end of the sweep (the shift returned).
        assert!(east_m.abs() < 0.05, "{east_m} m off the path");
        assert_eq!(c.jumps.shift_m(), [0.0, 0.0]);

        let (c, _, _) = fly_with_estimate_offset(false, offset);
        assert!(
            c.metrics.funnel_violations > 0,
            "the law took the step as error"
        );
    }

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
