//! What the control step measured over a flight, for report.json: funnel and saturation
//! figures, distance, the dead time the law predicted over. Accumulated one step at a time
//! by [`crate::control::Controller::step`]; pure.

use crate::control::ppc::{Measurement, PpcOutput};
use serde::Serialize;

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
    /// Steps whose axis demand was beyond what the setpoint message carries (clipped).
    pub clipped_setpoints: u64,
    pub funnel_resets: u64,
    pub distance_travelled_m: f64,
    pub odometry_losses: u64,
    /// Times the mission re-armed and went on after the vehicle's failsafe disarmed it
    /// (`after_failsafe_disarm = "resume"`).
    pub failsafe_resumes: u32,
    /// Times someone else took control (another GCS's pilot input, a mode we did not ask
    /// for): the mission paused silent.
    pub takeovers: u32,
    /// Pauses an operator asked for (COMMAND_LONG, the page).
    pub pauses: u32,
    pub odometry_rate_hz: Option<f64>,
    pub pilot_gain: Option<f64>,
    /// τ_max that cannot be reached at the vehicle's pilot gain (MANUAL_CONTROL): [surge, sway].
    pub tau_max_unreachable: [bool; 2],
    /// The saturation level the law flew: τ_max, or less where the setpoint message cannot
    /// carry it (pilot gain), [surge, sway].
    pub tau_max_effective: [f64; 2],
    /// Mission time limit in force, vehicle seconds.
    pub time_limit_s: f64,
    /// The dead time the law predicted over.
    pub latency: LatencyMetrics,
    /// The odometry's white noise as the measurement filter measured (or was told) it.
    pub measurement_noise: crate::control::filter::NoiseFigures,
    /// Control steps the measurement filter changed the sample (its noise above the
    /// thresholds of `[filter]`).
    pub filtered_steps: u64,
    /// Largest |e|/ρ_p with e taken on the vehicle's unfiltered estimate (the law's own
    /// error, `max_error_ratio`, is on the filtered one).
    pub max_raw_error_ratio: f64,
    /// Control steps in which the unfiltered estimate was outside ρ_p on some axis.
    pub raw_funnel_violations: u64,
    /// Estimate jumps taken into the reference (`control::jumps`).
    pub estimate_jumps: crate::control::jumps::JumpFigures,
    /// Flown trajectory (x, y) in local NED, one point per control step.
    #[serde(skip)]
    pub trajectory: Vec<[f64; 2]>,
    /// The true trajectory where the vehicle sends its ground truth (SIMSTATE), one point
    /// per control step that had one.
    #[serde(skip)]
    pub true_trajectory: Vec<[f64; 2]>,
    /// |estimate − truth| of those steps, m.
    #[serde(skip)]
    pub estimate_error_m: Vec<f64>,
}

/// The dead time the controller used, for report.json.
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
    #[serde(skip)]
    dead_time_sum_s: f64,
}

impl LatencyMetrics {
    /// Nothing measured yet, with `[latency] compensate` as flown.
    pub fn new(compensation: bool) -> Self {
        LatencyMetrics {
            compensation,
            ..Default::default()
        }
    }
}

impl FlightMetrics {
    /// Takes one flown step: the law's output `out` on the sample `meas`; returns
    /// max_i |e_i|/ρ_p,i of the step.
    pub(crate) fn record_step(&mut self, meas: &Measurement, out: &PpcOutput) -> f64 {
        self.steps += 1;
        let mut ratio = 0.0f64;
        for i in 0..2 {
            let r = out.e_body_m[i].abs() / out.rho_p[i].max(1e-12);
            self.max_error_ratio_axis[i] = self.max_error_ratio_axis[i].max(r);
            ratio = ratio.max(r);
            self.max_abs_tau[i] = self.max_abs_tau[i].max(out.tau_sat[i].abs());
            self.max_abs_tau_unsaturated[i] = self.max_abs_tau_unsaturated[i].max(out.tau[i].abs());
            self.max_abs_v_mod_mps[i] = self.max_abs_v_mod_mps[i].max(out.v_mod[i].abs());
            self.saturated_steps[i] += out.saturated[i] as u64;
        }
        self.max_error_ratio = self.max_error_ratio.max(ratio);
        let lat = &mut self.latency;
        lat.dead_time_sum_s += out.dead_time_s;
        lat.dead_time_mean_ms = 1e3 * lat.dead_time_sum_s / self.steps as f64;
        lat.dead_time_max_ms = lat.dead_time_max_ms.max(1e3 * out.dead_time_s);
        lat.dead_time_last_ms = 1e3 * out.dead_time_s;
        self.funnel_violations += out.funnel_broken_p.iter().any(|&b| b) as u64;
        self.velocity_funnel_breaks += out.funnel_broken_v.iter().any(|&b| b) as u64;
        if let Some(lp) = self.trajectory.last() {
            self.distance_travelled_m +=
                (meas.pos_ned_m[0] - lp[0]).hypot(meas.pos_ned_m[1] - lp[1]);
        }
        self.trajectory.push(meas.pos_ned_m);
        ratio
    }
}
