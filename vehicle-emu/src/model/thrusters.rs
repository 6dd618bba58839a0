//! Blue Robotics T200 thruster model: a static PWM → bollard-thrust curve and a first-order
//! response.
//!
//! The curve has a dead band around the neutral pulse (the ESC does not spin the motor
//! below about 300 rpm), different maximum thrust forward and reverse (the propeller is
//! optimised for forward), and grows roughly quadratically with the command above the dead
//! band. Positive thrust acts along the thruster's direction vector (1500–1900 µs), negative
//! against it (1100–1500 µs).
//!
//! The thrust actually delivered is a state that relaxes towards the steady curve with the
//! time constant `time_constant_s` (motor spin-up and ESC ramp); the physics integrates it
//! with the rigid body so that a PWM step does not produce an instantaneous force step.

use serde::{Deserialize, Serialize};

/// T200 parameters. Defaults: Blue Robotics T200 at 16 V (see params/vehicle/bluerov2.toml).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct T200Params {
    /// Neutral (zero-thrust) pulse, µs. ESC convention: 1500.
    pub neutral_us: f64,
    /// Lowest accepted pulse, µs (full reverse); shorter pulses saturate here. 1100.
    pub pwm_min_us: f64,
    /// Highest accepted pulse, µs (full forward); longer pulses saturate here. 1900.
    pub pwm_max_us: f64,
    /// Half-width of the dead band around neutral, µs: |pwm − neutral| ≤ this gives no
    /// thrust. 25 µs as ArduSub SITL (1475–1525); Blue Robotics' data shows 28–36 µs.
    pub dead_band_us: f64,
    /// Bollard thrust at `pwm_max_us`, N. 51.5 N = 5.25 kgf (T200 at 16 V, also SITL's value).
    pub max_forward_thrust_n: f64,
    /// Bollard thrust magnitude at `pwm_min_us`, N. 40.2 N = 4.1 kgf (T200 at 16 V).
    pub max_reverse_thrust_n: f64,
    /// Share of the curve that is linear in the command, 0..1: thrust/max = (1−a)·c² + a·c
    /// with c the command beyond the dead band normalised to 0..1. 0 = purely quadratic.
    /// 0.3 makes the curve pass near the published chart's mid-range (≈1.5 kgf at 1700 µs)
    /// where a pure quadratic gives about 1.1 kgf.
    pub linear_fraction: f64,
    /// First-order time constant of the delivered thrust, s. Must be > 0.
    pub time_constant_s: f64,
}

impl Default for T200Params {
    fn default() -> Self {
        Self {
            neutral_us: 1500.0,
            pwm_min_us: 1100.0,
            pwm_max_us: 1900.0,
            dead_band_us: 25.0,
            max_forward_thrust_n: 51.5,
            max_reverse_thrust_n: 40.2,
            linear_fraction: 0.3,
            time_constant_s: 0.1,
        }
    }
}

/// Normalised command beyond the dead band, 0..1, for a pulse deviation `dev_us` ≥ 0 over a
/// half-range `range_us`.
#[inline]
fn command_fraction(dev_us: f64, range_us: f64, dead_band_us: f64) -> f64 {
    let span = range_us - dead_band_us;
    if span <= 0.0 {
        return 0.0;
    }
    ((dev_us - dead_band_us) / span).clamp(0.0, 1.0)
}

/// Steady (bollard) thrust in N for a pulse width in µs; positive along the thruster's
/// direction. Pulses outside `pwm_min_us..=pwm_max_us` saturate at the limits.
///
/// # Examples
/// ```
/// use vehicle_emu::model::thrusters::{steady_thrust_n, T200Params};
/// let p = T200Params::default();
/// assert_eq!(steady_thrust_n(1500.0, &p), 0.0);
/// assert_eq!(steady_thrust_n(1520.0, &p), 0.0); // inside the dead band
/// assert!((steady_thrust_n(1900.0, &p) - 51.5).abs() < 1e-9);
/// assert!((steady_thrust_n(1100.0, &p) + 40.2).abs() < 1e-9);
/// ```
#[inline]
pub fn steady_thrust_n(pwm_us: f64, p: &T200Params) -> f64 {
    let pwm = pwm_us.clamp(p.pwm_min_us, p.pwm_max_us);
    let dev = pwm - p.neutral_us;
    let a = p.linear_fraction;
    if dev > 0.0 {
        let c = command_fraction(dev, p.pwm_max_us - p.neutral_us, p.dead_band_us);
        p.max_forward_thrust_n * ((1.0 - a) * c * c + a * c)
    } else if dev < 0.0 {
        let c = command_fraction(-dev, p.neutral_us - p.pwm_min_us, p.dead_band_us);
        -p.max_reverse_thrust_n * ((1.0 - a) * c * c + a * c)
    } else {
        0.0
    }
}

/// Rate of change of the delivered thrust, N/s: first-order relaxation towards `steady_n`.
#[inline]
pub fn thrust_rate_n_per_s(thrust_n: f64, steady_n: f64, p: &T200Params) -> f64 {
    (steady_n - thrust_n) / p.time_constant_s
}

/// Delivered thrust after `dt_s` of constant command, by the exact solution of the
/// first-order lag (for callers that step thrusters outside the rigid-body integrator).
#[inline]
pub fn relax_thrust_n(thrust_n: f64, steady_n: f64, dt_s: f64, p: &T200Params) -> f64 {
    steady_n + (thrust_n - steady_n) * (-dt_s / p.time_constant_s).exp()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dead_band_gives_no_thrust_and_edges_are_continuous() {
        let p = T200Params::default();
        for pwm in 1475..=1525 {
            assert_eq!(steady_thrust_n(pwm as f64, &p), 0.0, "pwm {pwm}");
        }
        // Just outside the band the thrust starts from zero (no jump).
        assert!(steady_thrust_n(1526.0, &p) > 0.0);
        assert!(steady_thrust_n(1526.0, &p) < 0.5);
        assert!(steady_thrust_n(1474.0, &p) < 0.0);
        assert!(steady_thrust_n(1474.0, &p) > -0.5);
    }

    #[test]
    fn monotone_saturating_and_asymmetric() {
        let p = T200Params::default();
        let mut last = f64::NEG_INFINITY;
        for pwm in 1000..=2000 {
            let f = steady_thrust_n(pwm as f64, &p);
            assert!(f >= last, "not monotone at {pwm}");
            last = f;
        }
        assert_eq!(steady_thrust_n(2000.0, &p), steady_thrust_n(1900.0, &p));
        assert_eq!(steady_thrust_n(1000.0, &p), steady_thrust_n(1100.0, &p));
        // Same pulse deviation: reverse is weaker than forward by the max-thrust ratio.
        for dev in [50.0, 100.0, 200.0, 400.0] {
            let fwd = steady_thrust_n(1500.0 + dev, &p);
            let rev = -steady_thrust_n(1500.0 - dev, &p);
            let ratio = rev / fwd;
            assert!((ratio - 40.2 / 51.5).abs() < 1e-12, "dev {dev}: {ratio}");
        }
    }

    #[test]
    fn roughly_quadratic_above_dead_band() {
        // With a purely quadratic curve, doubling the command beyond the dead band gives
        // four times the thrust; with the default blend it gives between 2 and 4 times.
        let mut p = T200Params {
            linear_fraction: 0.0,
            ..T200Params::default()
        };
        let f1 = steady_thrust_n(1525.0 + 100.0, &p);
        let f2 = steady_thrust_n(1525.0 + 200.0, &p);
        assert!((f2 / f1 - 4.0).abs() < 1e-9);
        p.linear_fraction = 0.3;
        let r = steady_thrust_n(1725.0, &p) / steady_thrust_n(1625.0, &p);
        assert!(r > 2.5 && r < 4.0, "{r}");
    }

    #[test]
    fn first_order_response_reaches_63_percent_after_one_time_constant() {
        let p = T200Params::default();
        let target = steady_thrust_n(1700.0, &p);
        let after = relax_thrust_n(0.0, target, p.time_constant_s, &p);
        assert!((after / target - (1.0 - (-1.0f64).exp())).abs() < 1e-12);
        // Euler-integrating the rate agrees with the closed form.
        let mut f = 0.0;
        let dt = 1e-5;
        for _ in 0..(p.time_constant_s / dt).round() as usize {
            f += dt * thrust_rate_n_per_s(f, target, &p);
        }
        assert!((f - after).abs() < 1e-3 * target.abs());
    }
}
