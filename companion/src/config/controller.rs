//! Controller and guidance parameters: `[ppc]` and `[guidance]` of
//! `params/controller/ppc.toml`, one serde struct each, whose `Default` holds the
//! paper's values (section 4.3).
//!
//! Per-axis values are `[surge, sway]` arrays: the controller runs on the two
//! horizontal axes of the body frame (the paper's i = 1, 2).

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Index of the surge (body x, forward) axis in `[surge, sway]` arrays.
pub const SURGE: usize = 0;
/// Index of the sway (body y, starboard) axis in `[surge, sway]` arrays.
pub const SWAY: usize = 1;

/// Prescribed-performance controller with reference modification (paper, 3.3 and 4.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PpcParams {
    /// β_i of the modification module (eq. 5), 1/s. How fast v_mod forgets a past
    /// saturation; larger adapts the velocity reference faster. Paper: 0.1.
    pub beta: [f64; 2],
    /// λ_p,i, decay rate of the position funnel ρ_p, 1/s. Larger closes the funnel
    /// faster at the cost of control effort. Paper: 0.15 (the funnel is within 10 % of
    /// its floor after about 20 s).
    pub lambda_p: [f64; 2],
    /// ρ_p,i(0), initial position-error bound, metres: every target must start
    /// closer than this on each body axis. Paper: 2.
    pub rho_p0: [f64; 2],
    /// ρ_p,i(∞), steady-state position-error bound, metres. Paper: 0.1, a tenth of the
    /// 1 m footprint, so tracking errors barely change coverage.
    pub rho_p_inf: [f64; 2],
    /// λ_v,i, decay rate of the velocity funnel ρ_v, 1/s. Paper: 0.05, slow, so that
    /// the velocity loop stays gentle and rarely saturates.
    pub lambda_v: [f64; 2],
    /// ρ_v,i(0), initial bound of the modified velocity error, m/s; must exceed the
    /// speed at a reset. Paper: 5.
    pub rho_v0: [f64; 2],
    /// ρ_v,i(∞), steady-state bound of the modified velocity error, m/s. Paper: 0.2.
    pub rho_v_inf: [f64; 2],
    /// k_p,i, gain of the virtual velocity v_d = −k_p T(ξ_p) (eq. 7), m/s. Paper: 1.
    pub k_p: [f64; 2],
    /// k_v,i, gain of the control law (eq. 9), normalised thrust · m/s. Paper: 1.
    pub k_v: [f64; 2],
    /// τ_i,max, saturation level of eq. 3 as a normalised thrust demand (1.0 = full
    /// authority of the axis, 1900 µs on the RC channel). Paper: 0.3 surge, 0.5 sway.
    pub tau_max: [f64; 2],
    /// b̂_i, an upper estimate of the acceleration one unit of τ gives on the axis
    /// (full-authority thrust over mass plus added mass), m/s². Not in the paper: it is
    /// used only to evaluate eqs. 8–9 at the end of the sample interval (implicit
    /// discretisation, see `ppc`), which removes the chattering of the high-gain law at
    /// 20 Hz; 0 gives the paper's explicit law. Overestimating is safe (a softer velocity
    /// loop); underestimating brings chattering back. Default 16: our BlueROV2 gives
    /// 130 N / 19.9 kg ≈ 6.5 at every τ once `actuator` linearises the thrusters, and the
    /// T200's 0.1 s lag behind the 20 Hz samples needs about 2.5× that (measured on the
    /// left seed mission: b̂ = 8 let surge τ chatter between ±τ_max on 11 % of the steps
    /// while holding position at the funnel floor, b̂ = 16 on none).
    pub accel_per_tau_mps2: [f64; 2],
    /// L, the actuation lag the law looks ahead by, seconds: eq. 7 uses the position
    /// error predicted L ahead (e + v L) and eqs. 8–9 the velocity predicted over h + L.
    /// Not in the paper (its SITL thrusters respond at once): with our T200 model's
    /// 0.1 s lag, L = 0 lets the 20 rad/s position loop at ρ_p∞ = 0.1 m oscillate out of
    /// its funnel; 0.1 (the thrusters' time constant) holds it. 0 = the paper's law.
    pub lead_s: f64,
}

impl Default for PpcParams {
    fn default() -> Self {
        Self {
            beta: [0.1; 2],
            lambda_p: [0.15; 2],
            rho_p0: [2.0; 2],
            rho_p_inf: [0.1; 2],
            lambda_v: [0.05; 2],
            rho_v0: [5.0; 2],
            rho_v_inf: [0.2; 2],
            k_p: [1.0; 2],
            k_v: [1.0; 2],
            tau_max: [0.3, 0.5],
            accel_per_tau_mps2: [16.0, 16.0],
            lead_s: 0.1,
        }
    }
}

impl PpcParams {
    /// Checks the ranges the control law needs; names the offending field and axis.
    pub fn validate(&self) -> Result<(), String> {
        let axis = |i: usize| if i == SURGE { "surge" } else { "sway" };
        for i in 0..2 {
            let positive = [
                ("lambda_p", self.lambda_p[i]),
                ("rho_p0", self.rho_p0[i]),
                ("rho_p_inf", self.rho_p_inf[i]),
                ("lambda_v", self.lambda_v[i]),
                ("rho_v0", self.rho_v0[i]),
                ("rho_v_inf", self.rho_v_inf[i]),
                ("k_p", self.k_p[i]),
                ("k_v", self.k_v[i]),
                ("tau_max", self.tau_max[i]),
            ];
            for (name, v) in positive {
                if !(v.is_finite() && v > 0.0) {
                    return Err(format!(
                        "ppc.{name}[{}] ({}) must be > 0, got {v}",
                        i,
                        axis(i)
                    ));
                }
            }
            if !(self.accel_per_tau_mps2[i].is_finite() && self.accel_per_tau_mps2[i] >= 0.0) {
                return Err(format!(
                    "ppc.accel_per_tau_mps2[{i}] ({}) must be >= 0, got {}",
                    axis(i),
                    self.accel_per_tau_mps2[i]
                ));
            }
            if i == 0 && !(self.lead_s.is_finite() && (0.0..=2.0).contains(&self.lead_s)) {
                return Err(format!(
                    "ppc.lead_s must be in [0, 2] s, got {}",
                    self.lead_s
                ));
            }
            if !(self.beta[i].is_finite() && self.beta[i] >= 0.0) {
                return Err(format!(
                    "ppc.beta[{i}] ({}) must be >= 0, got {}",
                    axis(i),
                    self.beta[i]
                ));
            }
            if self.rho_p0[i] < self.rho_p_inf[i] {
                return Err(format!(
                    "ppc.rho_p0[{i}] ({}) = {} must be >= rho_p_inf = {}: the funnel must not widen",
                    axis(i),
                    self.rho_p0[i],
                    self.rho_p_inf[i]
                ));
            }
            if self.rho_v0[i] < self.rho_v_inf[i] {
                return Err(format!(
                    "ppc.rho_v0[{i}] ({}) = {} must be >= rho_v_inf = {}: the funnel must not widen",
                    axis(i),
                    self.rho_v0[i],
                    self.rho_v_inf[i]
                ));
            }
            if self.tau_max[i] > 1.0 {
                return Err(format!(
                    "ppc.tau_max[{i}] ({}) = {} exceeds 1.0, the full authority of the axis",
                    axis(i),
                    self.tau_max[i]
                ));
            }
        }
        Ok(())
    }
}

/// How the plan's path becomes controller targets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum GuidanceMode {
    /// The paper's scheme: fixed waypoints, the controller re-initialised for each one.
    Waypoint,
    /// A target moving along the path at the cruise speed with feed-forward velocity,
    /// slowed by the funnel margin; re-initialised only at sharp corners.
    Cruise,
}

/// Guidance: path → waypoints or a moving target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GuidanceParams {
    /// Waypoint or cruise. Default cruise: it keeps the position funnel on both body
    /// axes (so on the cross-track error that coverage depends on) without waiting at
    /// every waypoint for a funnel to close; see `guidance`.
    pub mode: GuidanceMode,
    /// Waypoint mode: maximum distance between consecutive waypoints along the path,
    /// metres. Also bounded by `funnel_margin · ρ_p0` so that each waypoint starts
    /// inside its funnel.
    pub waypoint_spacing_m: f64,
    /// Fraction of ρ_p0 that the initial error of a target may use on each body axis,
    /// in (0, 1); the rest is margin for the error at switching time.
    pub funnel_margin: f64,
    /// Waypoint mode: the next waypoint is taken once the horizontal error is within
    /// this, metres. `None` (key absent) = ρ_p∞ of the narrower axis, as in the paper.
    pub acceptance_radius_m: Option<f64>,
    /// Cruise mode: speed of the target along the path, m/s. Default 0.3: about half of
    /// what τ_max = 0.3 gives in surge, leaving margin for currents and corners.
    pub cruise_speed_mps: f64,
    /// Cruise mode: deceleration/acceleration of the target's speed profile, m/s².
    pub cruise_accel_mps2: f64,
    /// Cruise mode: a path vertex turning by more than this (degrees) is a corner where
    /// the target stops (speed profile to zero).
    pub corner_angle_deg: f64,
    /// Cruise mode: re-initialise the funnel at each corner (after the vehicle has
    /// reached it), as the waypoint scheme does for every waypoint.
    pub reset_at_corners: bool,
    /// Cruise mode: above this max |e_i|/ρ_p,i the target slows down linearly...
    pub slow_error_ratio: f64,
    /// ...and stops at this ratio, waiting for the vehicle.
    pub stop_error_ratio: f64,
    /// Cruise mode: the mission ends when the target has reached the end of the path and
    /// the error is within this, metres. `None` = as `acceptance_radius_m`.
    pub final_radius_m: Option<f64>,
}

impl Default for GuidanceParams {
    fn default() -> Self {
        Self {
            mode: GuidanceMode::Cruise,
            waypoint_spacing_m: 1.0,
            funnel_margin: 0.7,
            acceptance_radius_m: None,
            cruise_speed_mps: 0.3,
            cruise_accel_mps2: 0.1,
            corner_angle_deg: 45.0,
            reset_at_corners: true,
            slow_error_ratio: 0.3,
            stop_error_ratio: 0.6,
            final_radius_m: None,
        }
    }
}

impl GuidanceParams {
    /// Checks ranges; names the offending field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = [
            ("waypoint_spacing_m", self.waypoint_spacing_m),
            ("cruise_speed_mps", self.cruise_speed_mps),
            ("cruise_accel_mps2", self.cruise_accel_mps2),
            ("corner_angle_deg", self.corner_angle_deg),
        ];
        for (name, v) in pos {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("guidance.{name} must be > 0, got {v}"));
            }
        }
        if !(self.funnel_margin > 0.0 && self.funnel_margin < 1.0) {
            return Err(format!(
                "guidance.funnel_margin must be in (0, 1), got {}",
                self.funnel_margin
            ));
        }
        for (name, v) in [
            ("acceptance_radius_m", self.acceptance_radius_m),
            ("final_radius_m", self.final_radius_m),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(format!("guidance.{name} must be > 0, got {v}"));
            }
        }
        if !(self.slow_error_ratio > 0.0
            && self.slow_error_ratio < self.stop_error_ratio
            && self.stop_error_ratio < 1.0)
        {
            return Err(format!(
                "guidance: need 0 < slow_error_ratio ({}) < stop_error_ratio ({}) < 1",
                self.slow_error_ratio, self.stop_error_ratio
            ));
        }
        Ok(())
    }

    /// The acceptance radius in effect, metres (default ρ_p∞, the smaller axis).
    pub fn acceptance_radius(&self, ppc: &PpcParams) -> f64 {
        self.acceptance_radius_m
            .unwrap_or_else(|| ppc.rho_p_inf[0].min(ppc.rho_p_inf[1]))
    }
}

/// Latency-aware control (`[latency]`, not in the paper): the loop's dead time, measured
/// by TIMESYNC round trips (`crate::link::timesync`), taken into the law's prediction as the
/// thrusters' lag `lead_s` is (`ppc::step_with_dead_time`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LatencyParams {
    /// Predict over the measured dead time. Off = the law as on loopback, whatever the
    /// link. Default on: without a measurement (no TIMESYNC answer, lockstep) the dead
    /// time is 0 anyway.
    pub compensate: bool,
    /// Added to the round trip: the vehicle takes a setpoint at its next main-loop tick,
    /// half of ArduSub's 400 Hz loop on average, seconds.
    pub input_hold_s: f64,
    /// Seconds of prediction per second of measured dead time. A pure delay costs the
    /// loop more phase than the first-order thruster lag that `lead_s` answers one to one,
    /// and the law's own velocity response adds to it: flown in `simloop` (left seed
    /// mission, 50 ms each way), 1 crawls (8244 s against 3082 s without delay), 2 takes
    /// 3785 s, 3 takes 3247 s, 4 3217 s but breaks the funnel at 0 ms with 20 % loss on the
    /// box; all with the paper's funnels held. Default 3.
    pub prediction_gain: f64,
}

/// Longest measured dead time (round trip + hold) the law is told of, seconds: 150 ms
/// each way. Beyond it the paper's funnels do not hold whatever the prediction (100 ± 50 ms
/// each way already breaks them: `companion tune MISSION --verify --as-given --link-delay
/// 100 --link-jitter 50`), so a larger measurement is a stalled or bogus one and is held
/// here.
pub const MAX_MEASURED_DEAD_TIME_S: f64 = 0.3;

impl Default for LatencyParams {
    fn default() -> Self {
        LatencyParams {
            compensate: true,
            input_hold_s: 0.00125,
            prediction_gain: 3.0,
        }
    }
}

impl LatencyParams {
    pub fn validate(&self) -> Result<(), String> {
        if !(self.input_hold_s.is_finite() && (0.0..=0.1).contains(&self.input_hold_s)) {
            return Err(format!(
                "latency.input_hold_s must be in [0, 0.1] s, got {}",
                self.input_hold_s
            ));
        }
        if !(self.prediction_gain.is_finite() && (0.0..=10.0).contains(&self.prediction_gain)) {
            return Err(format!(
                "latency.prediction_gain must be in [0, 10], got {}",
                self.prediction_gain
            ));
        }
        Ok(())
    }

    /// The measured dead time for a filtered round trip: RTT + hold, held below
    /// [`MAX_MEASURED_DEAD_TIME_S`]; 0 without a measurement or with compensation off.
    pub fn measured_dead_time_s(&self, rtt_s: Option<f64>) -> f64 {
        match rtt_s {
            Some(r) if self.compensate && r.is_finite() && r >= 0.0 => {
                (r + self.input_hold_s).min(MAX_MEASURED_DEAD_TIME_S)
            }
            _ => 0.0,
        }
    }

    /// The extra prediction horizon the law takes (`ppc::step_with_dead_time`), s.
    pub fn dead_time_s(&self, rtt_s: Option<f64>) -> f64 {
        self.prediction_gain * self.measured_dead_time_s(rtt_s)
    }
}

/// `params/controller/ppc.toml`: `[ppc]`, `[guidance]`, `[latency]` and `[filter]` (absent
/// from the shipped file: its defaults are compiled in).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerConfig {
    pub ppc: PpcParams,
    pub guidance: GuidanceParams,
    pub latency: LatencyParams,
    /// `[filter]`: the measurement filter (not in the paper; `control::filter`).
    pub filter: crate::config::filter::FilterParams,
    /// `[jumps]`: how an estimate jump is absorbed (not in the paper; `control::jumps`).
    pub jumps: crate::config::jumps::JumpParams,
}

/// `[controller]` of a mission file: the controller file, and sections that replace its own.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Controller parameter file (`[ppc]`, `[guidance]`, `[latency]`), relative to the mission file; absent =
    /// the compiled-in section 4.3 values, equal to `params/controller/ppc.toml` (`--controller FILE`
    /// replaces both).
    pub path: Option<PathBuf>,
    /// `[controller.ppc]`: replaces the file's `[ppc]` (keys left out take the paper's values).
    pub ppc: Option<PpcParams>,
    /// `[controller.guidance]`: replaces the file's `[guidance]`.
    pub guidance: Option<GuidanceParams>,
    /// `[controller.latency]`: replaces the file's `[latency]`.
    pub latency: Option<LatencyParams>,
    /// `[controller.filter]`: replaces the file's `[filter]` (the measurement filter,
    /// `control::filter`).
    pub filter: Option<crate::config::filter::FilterParams>,
    /// `[controller.jumps]`: replaces the file's `[jumps]` (estimate jumps, `control::jumps`).
    pub jumps: Option<crate::config::jumps::JumpParams>,
}

/// Why a controller parameter file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    #[error("cannot read controller parameters {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid controller parameters in {path}: {source}")]
    Parse {
        path: PathBuf,
        source: Box<toml::de::Error>,
    },
    #[error("invalid controller parameters in {path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
}

impl ControllerConfig {
    /// Parses TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &Path) -> Result<Self, ParamsError> {
        let cfg: ControllerConfig = toml::from_str(text).map_err(|e| ParamsError::Parse {
            path: origin.to_path_buf(),
            source: Box::new(e),
        })?;
        cfg.validate().map_err(|reason| ParamsError::Invalid {
            path: origin.to_path_buf(),
            reason,
        })?;
        Ok(cfg)
    }

    /// The sections' range checks.
    pub fn validate(&self) -> Result<(), String> {
        self.ppc.validate()?;
        self.guidance.validate()?;
        self.latency.validate()?;
        self.filter.validate()?;
        self.jumps.validate()
    }
}

/// Loads and validates `params/controller/ppc.toml` (or any file of that shape).
pub fn load(path: impl AsRef<Path>) -> Result<ControllerConfig, ParamsError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| ParamsError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    ControllerConfig::from_toml_str(&text, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_file() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../params/controller/ppc.toml")
    }

    #[test]
    fn shipped_file_holds_the_defaults() {
        let cfg = load(repo_file()).unwrap();
        assert_eq!(cfg, ControllerConfig::default());
    }

    #[test]
    fn unknown_key_is_rejected_with_its_name() {
        let err =
            ControllerConfig::from_toml_str("[ppc]\nbeta_typo = [0.1, 0.1]\n", Path::new("x.toml"))
                .unwrap_err()
                .to_string();
        assert!(err.contains("beta_typo") && err.contains("x.toml"), "{err}");
    }

    #[test]
    fn bad_ranges_name_field_and_axis() {
        let err =
            ControllerConfig::from_toml_str("[ppc]\ntau_max = [0.3, -1.0]\n", Path::new("y.toml"))
                .unwrap_err()
                .to_string();
        assert!(err.contains("tau_max[1]") && err.contains("sway"), "{err}");
        let err = ControllerConfig::from_toml_str(
            "[guidance]\nslow_error_ratio = 0.8\nstop_error_ratio = 0.5\n",
            Path::new("z.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("slow_error_ratio"), "{err}");
    }

    #[test]
    fn partial_file_keeps_other_defaults() {
        let cfg = ControllerConfig::from_toml_str(
            "[guidance]\nmode = \"waypoint\"\nacceptance_radius_m = 0.2\n",
            Path::new("p.toml"),
        )
        .unwrap();
        assert_eq!(cfg.guidance.mode, GuidanceMode::Waypoint);
        assert_eq!(cfg.guidance.acceptance_radius(&cfg.ppc), 0.2);
        assert_eq!(cfg.ppc, PpcParams::default());
        assert_eq!(GuidanceParams::default().acceptance_radius(&cfg.ppc), 0.1);
    }

    #[test]
    fn latency_dead_time_is_the_round_trip_plus_the_hold_bounded_and_switchable() {
        let l = LatencyParams::default();
        assert_eq!(l.dead_time_s(None), 0.0);
        assert!((l.measured_dead_time_s(Some(0.1)) - 0.10125).abs() < 1e-12);
        assert!((l.dead_time_s(Some(0.1)) - 3.0 * 0.10125).abs() < 1e-12);
        assert_eq!(l.measured_dead_time_s(Some(7.0)), MAX_MEASURED_DEAD_TIME_S);
        assert!(l.dead_time_s(Some(7.0)) <= crate::control::ppc::MAX_DEAD_TIME_S);
        assert_eq!(l.dead_time_s(Some(f64::NAN)), 0.0);
        let off = LatencyParams {
            compensate: false,
            ..l
        };
        assert_eq!(off.dead_time_s(Some(0.1)), 0.0);
        let err = ControllerConfig::from_toml_str(
            "[latency]\ninput_hold_s = -1.0\n",
            Path::new("l.toml"),
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("latency.input_hold_s"), "{err}");
        let cfg =
            ControllerConfig::from_toml_str("[latency]\ncompensate = false\n", Path::new("l.toml"))
                .unwrap();
        assert!(!cfg.latency.compensate);
    }

    #[test]
    fn missing_file_names_the_path() {
        let err = load("/nonexistent/ppc.toml").unwrap_err().to_string();
        assert!(err.contains("/nonexistent/ppc.toml"), "{err}");
    }
}
