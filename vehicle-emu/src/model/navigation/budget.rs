//! The cross-track error a survey can expect from a navigation model, from its parameters alone:
//! what the planner's side overlap and `companion tune` need to space sweeps for the navigation.
//!
//! # The bound
//! A heading error ψ, a DVL mounting yaw m and a scale-factor error e turn the dead-reckoned track
//! into the true one rotated by ψ − m and scaled by 1 + e about where the navigation started, so
//! the error at a point a distance D from there is at most (|ψ| + |m| + |e|)·D: **systematic**,
//! with ψ the compass bias plus the gyro drift's share at the end of the survey
//! (r·τ·(1 − e^(−T/τ)), or r·T without a compass). The DVL's white noise σ_v at rate f integrates
//! to a random walk of σ_v·√(T/f): **random**, counted at 3σ (the largest of the many nearly
//! independent errors one survey sees, not one draw).
//!
//! With fixes the filter pulls the estimate back with a time constant τ_fix read off its own
//! steady-state gain K (−1/(f_fix·ln(1 − K)), from the covariance recursion of the filter with
//! the model's rates and noises), so the systematic error is at most the drift rate
//! (|ψ| + |m| + |e|)·U times τ_fix, and the fixes' own noise adds 2σ_fix·√(K/(2 − K)) (a first-order
//! smoother of white noise, at 3σ); each capped by the dead-reckoning figure.
//!
//! The bound covers the worst point of the survey; a unit test flies the model over a lawnmower
//! and checks that the error stays below it and that the bound is not vacuous.

use serde::Serialize;

use super::filter::{EKF_TARGET_DT_S, Kf};
use super::params::{EstimatedModel, NavigationModel};
use nalgebra::Vector2;

/// The survey the budget is for.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SurveyGeometry {
    /// Largest distance of any survey point from where the navigation starts (its origin), m.
    pub extent_m: f64,
    /// Speed along the sweeps, m/s.
    pub speed_mps: f64,
    /// Duration of the survey from when the navigation starts, s.
    pub duration_s: f64,
    /// Altitude above the floor during the survey, m (sets the DVL's range mode and rate).
    pub altitude_m: f64,
}

/// The expected error, m, and what it is made of.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ErrorBudget {
    /// Bound on the cross-track position error anywhere on the survey, m: systematic + random.
    pub cross_track_m: f64,
    /// Rotation and scale of the track, m.
    pub systematic_m: f64,
    /// Integrated noise at 3σ, m.
    pub random_m: f64,
    /// |compass bias| + |gyro drift at the end| + |DVL mounting yaw|, rad.
    pub rotation_rad: f64,
    /// |DVL scale-factor error|.
    pub scale_factor_error: f64,
    /// DVL update rate at the survey altitude, Hz (0 for `perfect`).
    pub dvl_rate_hz: f64,
    /// Time constant of the fixes' correction, s (`None` without fixes).
    pub fix_time_constant_s: Option<f64>,
}

impl ErrorBudget {
    const ZERO: ErrorBudget = ErrorBudget {
        cross_track_m: 0.0,
        systematic_m: 0.0,
        random_m: 0.0,
        rotation_rad: 0.0,
        scale_factor_error: 0.0,
        dvl_rate_hz: 0.0,
        fix_time_constant_s: None,
    };
}

/// Why there is no budget.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BudgetError {
    #[error(
        "the DVL has no bottom lock at {altitude_m} m above the floor (range {min_m}–{max_m} m): \
         the estimate would not be aided"
    )]
    NoBottomLock {
        altitude_m: f64,
        min_m: f64,
        max_m: f64,
    },
    #[error("survey geometry: {0} must be a finite number ≥ 0")]
    Geometry(&'static str),
}

/// The cross-track error budget of `model` over survey `g`.
pub fn error_budget(
    model: &NavigationModel,
    g: &SurveyGeometry,
) -> Result<ErrorBudget, BudgetError> {
    for (name, v) in [
        ("extent_m", g.extent_m),
        ("speed_mps", g.speed_mps),
        ("duration_s", g.duration_s),
        ("altitude_m", g.altitude_m),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(BudgetError::Geometry(name));
        }
    }
    let NavigationModel::Estimated(m) = model else {
        return Ok(ErrorBudget::ZERO);
    };
    let d = &m.dvl;
    let Some((_, f_dvl)) = d.range_mode.select(g.altitude_m, d) else {
        return Err(BudgetError::NoBottomLock {
            altitude_m: g.altitude_m,
            min_m: d.min_altitude_m,
            max_m: d.max_altitude_m,
        });
    };
    let h = &m.heading;
    let r = h.drift_deg_per_min.abs().to_radians() / 60.0;
    let tau = h.compass_time_constant_s;
    let drift = if tau > 0.0 {
        r * tau * (1.0 - (-g.duration_s / tau).exp())
    } else {
        r * g.duration_s
    };
    let rotation_rad =
        h.bias_deg.abs().to_radians() + drift + d.misalignment_deg.abs().to_radians();
    let scale = d.scale_factor_error.abs();
    let sigma_v = d.velocity_noise_std_mps;
    let mut systematic_m = (rotation_rad + scale) * g.extent_m;
    let mut random_m = 3.0 * sigma_v * (g.duration_s / f_dvl).sqrt();
    let mut fix_time_constant_s = None;
    if m.fixes.enabled {
        let k = steady_fix_gain(m, f_dvl);
        let tau_fix = if k > 0.0 && k < 1.0 {
            -1.0 / (m.fixes.rate_hz * (1.0 - k).ln())
        } else if k >= 1.0 {
            1.0 / m.fixes.rate_hz
        } else {
            f64::INFINITY
        };
        fix_time_constant_s = Some(tau_fix);
        systematic_m = systematic_m.min((rotation_rad + scale) * g.speed_mps * tau_fix);
        let fix_noise = 3.0 * m.fixes.noise_std_m * (k / (2.0 - k)).max(0.0).sqrt();
        random_m = random_m.min(fix_noise + 3.0 * sigma_v * (tau_fix / f_dvl).sqrt());
    }
    Ok(ErrorBudget {
        cross_track_m: systematic_m + random_m,
        systematic_m,
        random_m,
        rotation_rad,
        scale_factor_error: scale,
        dvl_rate_hz: f_dvl,
        fix_time_constant_s,
    })
}

/// The filter's steady-state position gain at a fix: the covariance recursion of [`Kf`] with
/// the model's DVL rate and noises run for 20 minutes of fixes.
fn steady_fix_gain(m: &EstimatedModel, f_dvl: f64) -> f64 {
    let f = &m.filter;
    let q = Kf::process_density(f.accel_process_noise_mps2);
    let r_v = f.dvl_velocity_error_mps(m.dvl.velocity_noise_std_mps);
    let r_p = m.fixes.noise_std_m.max(f.fix_noise_floor_m);
    let mut kf = Kf::new(
        Vector2::zeros(),
        Vector2::zeros(),
        f.initial_position_std_m,
        f.initial_velocity_std_mps,
    );
    let (mut next_ping, mut next_fix, mut k) = (0.0, 1.0 / m.fixes.rate_hz, 0.0);
    let mut t = 0.0;
    while t < 1200.0 {
        t += EKF_TARGET_DT_S;
        kf.predict_covariance(EKF_TARGET_DT_S, q);
        if t >= next_ping {
            next_ping += 1.0 / f_dvl;
            kf.update_velocity(Vector2::zeros(), r_v);
        }
        if t >= next_fix {
            next_fix += 1.0 / m.fixes.rate_hz;
            k = kf.update_position(Vector2::zeros(), r_p);
        }
    }
    k
}
