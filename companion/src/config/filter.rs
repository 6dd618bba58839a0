//! `[filter]` of a controller file: the measurement filter's parameters (`control::filter`
//! runs it). Not in the paper.

use serde::{Deserialize, Serialize};

/// `[filter]` of a controller file: the measurement filter; see the module doc.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FilterParams {
    /// Filter the odometry when its noise (declared or measured) is above the
    /// `min_noise_*` thresholds. Default true; false gives the paper's law on the raw
    /// odometry.
    pub enabled: bool,
    /// Declared standard deviation of the white noise on reported position, m, ≥ 0
    /// (e.g. a navigation preset's documented figure); absent: measured from the odometry.
    pub pos_noise_std_m: Option<f64>,
    /// Declared standard deviation of the white noise on reported velocity, m/s, ≥ 0;
    /// absent: measured from the odometry.
    pub vel_noise_std_mps: Option<f64>,
    /// Standard deviation of the vehicle's acceleration the model does not predict,
    /// m/s², > 0: the process noise. Default 0.5: about what τ_max gives the standard
    /// BlueROV2 in surge (0.3 × 130 N / 19.9 kg ≈ 2 m/s² at full τ_max, but the law
    /// changes it by a fraction of that per sample); larger follows faster and smooths less.
    pub accel_std_mps2: f64,
    /// Position noise below this is not filtered, m. Default 0.002 (2 % of the paper's
    /// funnel floor ρ_p∞ = 0.1 m: the law absorbs it).
    pub min_noise_pos_m: f64,
    /// Velocity noise below this is not filtered, m/s. Default 0.002.
    pub min_noise_vel_mps: f64,
    /// Samples of second differences the noise is measured over (and the samples seen
    /// before the first measurement). Default 100 (5 s at 20 Hz).
    pub noise_window: usize,
}

impl Default for FilterParams {
    fn default() -> Self {
        FilterParams {
            enabled: true,
            pos_noise_std_m: None,
            vel_noise_std_mps: None,
            accel_std_mps2: 0.5,
            min_noise_pos_m: 0.002,
            min_noise_vel_mps: 0.002,
            noise_window: 100,
        }
    }
}

impl FilterParams {
    /// Range checks, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        let nonneg = [
            ("filter.pos_noise_std_m", self.pos_noise_std_m),
            ("filter.vel_noise_std_mps", self.vel_noise_std_mps),
            ("filter.min_noise_pos_m", Some(self.min_noise_pos_m)),
            ("filter.min_noise_vel_mps", Some(self.min_noise_vel_mps)),
        ];
        for (k, v) in nonneg {
            if let Some(v) = v
                && !(v.is_finite() && (0.0..=10.0).contains(&v))
            {
                return Err(format!("{k} must be in [0, 10], got {v}"));
            }
        }
        if !(self.accel_std_mps2.is_finite()
            && self.accel_std_mps2 > 0.0
            && self.accel_std_mps2 <= 100.0)
        {
            return Err(format!(
                "filter.accel_std_mps2 must be in (0, 100] m/s^2, got {}",
                self.accel_std_mps2
            ));
        }
        if !(10..=100_000).contains(&self.noise_window) {
            return Err(format!(
                "filter.noise_window must be in [10, 100000] samples, got {}",
                self.noise_window
            ));
        }
        Ok(())
    }
}
