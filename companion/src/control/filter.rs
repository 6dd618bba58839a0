//! The measurement filter: the odometry as guidance and the law see it.
//!
//! The law is high-gain near its floor: around e = 0, v_d = −k_p T(e/ρ_p) ≈ −2 k_p e/ρ_p,
//! 20 (m/s)/m at ρ_p∞ = 0.1 m. White position noise of 2 cm on the odometry is then a
//! velocity reference jumping by 0.4 m/s from sample to sample, which the velocity loop
//! answers with a thrust jumping between its limits (issue 16: 15 % of the steps saturated,
//! 44 funnel violations, 2.5× the mission time), and the guidance's slow/stop rule, judging
//! the noisy |e|/ρ_p, stops the target for errors that are not there. A real BlueROV2's
//! estimate (an EKF fed by a DVL) is noisy the same way.
//!
//! The filter is a Kalman filter per horizontal NED axis on position and velocity, both
//! measured (LOCAL_POSITION_NED gives both), with the constant-velocity model
//! p⁺ = p + v·h, v⁺ = v + w·h and w white acceleration of standard deviation
//! `accel_std_mps2` (how much the vehicle's velocity can change between samples that is
//! not noise). With a velocity much better than the position (a DVL's, or our emulator's
//! 1 cm/s against 2 cm), the position estimate follows the integrated velocity and is
//! pulled to the measured position over a few seconds: the position noise is averaged
//! over that time while the motion itself comes through at once, without the lag of a
//! low-pass on the position. What lag remains (the velocity estimate trails a change of
//! acceleration by about a sample) the law predicts over as it does over the thrusters'
//! lag (`ppc`, `lead_s`).
//!
//! The noise figures are the ones declared (`[filter] pos_noise_std_m`,
//! `vel_noise_std_mps`, e.g. the navigation's documented error) or, by default, measured
//! from the odometry itself: the second difference of a sampled smooth signal is nearly
//! zero, so the spread of x_k − 2 x_{k−1} + x_{k−2} over the last samples (its median
//! absolute value, robust to the vehicle's own manoeuvres; scaled for irregular sample
//! times) is √6 σ of the white noise.
//! Below `min_noise_*` the odometry is used as it comes: that is sub-millimetre sampling
//! of a manoeuvring vehicle, not noise, and filtering it would only add lag.
//!
//! Pure: no clock, no I/O; stepped on each sample with the vehicle's time.

use crate::control::ppc::Measurement;
use serde::Serialize;

pub use crate::config::filter::FilterParams;

/// The noise the filter works with, and where it came from.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct NoiseFigures {
    /// White position noise, m (std).
    pub pos_std_m: f64,
    /// White velocity noise, m/s (std).
    pub vel_std_mps: f64,
    /// Second differences the figures were measured over (0: both declared, or not yet
    /// measured).
    pub samples: usize,
}

/// The white noise of a sampled series measured from its second differences: with
/// r = (t_k − t_{k−1})/(t_{k−1} − t_{k−2}), the residual of the straight-line extrapolation
/// d = x_k − x_{k−1} − r (x_{k−1} − x_{k−2}) has variance (1 + (1 + r)² + r²) σ² for white
/// noise of σ (6σ² at a steady rate, the plain x_k − 2x_{k−1} + x_{k−2}) and nearly none
/// for a smooth signal, even sampled irregularly; σ is the median |d| over a window,
/// normalised, / 0.6745.
#[derive(Debug, Clone, Default)]
struct SecondDifferences {
    /// (t, x) of the two samples before.
    last: [Option<(f64, f64)>; 2],
    window: Vec<f64>,
    next: usize,
}

impl SecondDifferences {
    fn push(&mut self, t: f64, x: f64, cap: usize) {
        if let [Some((ta, a)), Some((tb, b))] = self.last {
            let (h0, h1) = (tb - ta, t - tb);
            if h0 > 1e-6 && h1 > 1e-6 && h1 < 10.0 * h0 && h0 < 10.0 * h1 {
                let r = h1 / h0;
                let d = (x - b - r * (b - a)).abs() / (1.0 + (1.0 + r).powi(2) + r * r).sqrt();
                if self.window.len() < cap {
                    self.window.push(d);
                } else {
                    self.window[self.next] = d;
                }
                self.next = (self.next + 1) % cap;
            }
        }
        self.last = [self.last[1], Some((t, x))];
    }

    fn sigma(&self) -> f64 {
        if self.window.is_empty() {
            return 0.0;
        }
        let mut w = self.window.clone();
        let mid = w.len() / 2;
        let (_, m, _) = w.select_nth_unstable_by(mid, f64::total_cmp);
        *m / 0.674_49
    }
}

/// One axis: state [p, v] and its covariance [[P00, P01], [P01, P11]].
#[derive(Debug, Clone, Copy, Default)]
struct Axis {
    p: f64,
    v: f64,
    cov: [f64; 3],
}

impl Axis {
    fn init(&mut self, p: f64, v: f64, n: &NoiseFigures) {
        self.p = p;
        self.v = v;
        self.cov = [n.pos_std_m.powi(2), 0.0, n.vel_std_mps.powi(2)];
    }

    /// Predict over `h` with white acceleration `q` (std), then update with the measured
    /// position and velocity (noise `n`).
    fn step(&mut self, h: f64, q: f64, zp: f64, zv: f64, n: &NoiseFigures) {
        // Predict.
        let [p00, p01, p11] = self.cov;
        let q2 = q * q;
        self.p += self.v * h;
        let a00 = p00 + 2.0 * h * p01 + h * h * p11 + q2 * h.powi(4) / 4.0;
        let a01 = p01 + h * p11 + q2 * h.powi(3) / 2.0;
        let a11 = p11 + q2 * h * h;
        // Update with z = [zp, zv], R = diag(rp, rv): K = A (A + R)⁻¹.
        let rp = n.pos_std_m.powi(2).max(1e-12);
        let rv = n.vel_std_mps.powi(2).max(1e-12);
        let s00 = a00 + rp;
        let s11 = a11 + rv;
        let det = s00 * s11 - a01 * a01;
        let (i00, i01, i11) = (s11 / det, -a01 / det, s00 / det);
        let k00 = a00 * i00 + a01 * i01;
        let k01 = a00 * i01 + a01 * i11;
        let k10 = a01 * i00 + a11 * i01;
        let k11 = a01 * i01 + a11 * i11;
        let (yp, yv) = (zp - self.p, zv - self.v);
        self.p += k00 * yp + k01 * yv;
        self.v += k10 * yp + k11 * yv;
        // P = (I − K) A.
        let n00 = (1.0 - k00) * a00 - k01 * a01;
        let n01 = (1.0 - k00) * a01 - k01 * a11;
        let n11 = -k10 * a01 + (1.0 - k11) * a11;
        self.cov = [n00, n01, n11];
    }
}

/// The filter's steady-state position error, std m, for white odometry noise `noise` at
/// sample interval `h_s` and process noise `accel_std_mps2`: what remains of the noise
/// after the filter, the figure condition (10)'s floor takes (`mission::tune`). Noise
/// below the thresholds of `params` passes unfiltered: its own σ.
pub fn steady_state_pos_std_m(params: &FilterParams, noise: &NoiseFigures, h_s: f64) -> f64 {
    let below =
        noise.pos_std_m <= params.min_noise_pos_m && noise.vel_std_mps <= params.min_noise_vel_mps;
    if !params.enabled || below || h_s.is_nan() || h_s <= 0.0 {
        return noise.pos_std_m;
    }
    let mut a = Axis::default();
    a.init(0.0, 0.0, noise);
    for _ in 0..100_000 {
        let before = a.cov;
        a.step(h_s, params.accel_std_mps2, 0.0, 0.0, noise);
        if (a.cov[0] - before[0]).abs() <= 1e-15 * a.cov[0].max(1e-30) {
            break;
        }
    }
    a.cov[0].max(0.0).sqrt()
}

/// Longest gap between samples the filter predicts over, s; a longer one restarts it
/// on the measurement.
pub const MAX_GAP_S: f64 = 1.0;

/// The filter; see the module doc.
#[derive(Debug, Clone)]
pub struct MeasurementFilter {
    params: FilterParams,
    axes: [Axis; 2],
    t_last_s: Option<f64>,
    /// Second differences per [north, east] of position and of velocity.
    pos_d2: [SecondDifferences; 2],
    vel_d2: [SecondDifferences; 2],
    seen: usize,
    noise: NoiseFigures,
    active: bool,
    /// Samples the filter changed (active), for the report.
    pub filtered_samples: u64,
}

impl MeasurementFilter {
    pub fn new(params: FilterParams) -> Self {
        let noise = NoiseFigures {
            pos_std_m: params.pos_noise_std_m.unwrap_or(0.0),
            vel_std_mps: params.vel_noise_std_mps.unwrap_or(0.0),
            samples: 0,
        };
        MeasurementFilter {
            params,
            axes: [Axis::default(); 2],
            t_last_s: None,
            pos_d2: Default::default(),
            vel_d2: Default::default(),
            seen: 0,
            noise,
            active: false,
            filtered_samples: 0,
        }
    }

    /// The noise figures in use.
    pub fn noise(&self) -> NoiseFigures {
        self.noise
    }

    /// Whether the last sample was filtered.
    pub fn is_active(&self) -> bool {
        self.active
    }

    fn measure_noise(&mut self, m: &Measurement) {
        let cap = self.params.noise_window;
        for i in 0..2 {
            self.pos_d2[i].push(m.t_s, m.pos_ned_m[i], cap);
            self.vel_d2[i].push(m.t_s, m.vel_ned_mps[i], cap);
        }
        self.seen += 1;
        // Re-measured every tenth of a window once a window is full.
        if self.seen >= cap && self.seen.is_multiple_of((cap / 10).max(1)) {
            // The noisier axis: one filter for both, never trusting a measurement more
            // than its worse axis deserves.
            let worst = |d: &[SecondDifferences; 2]| d[0].sigma().max(d[1].sigma());
            if self.params.pos_noise_std_m.is_none() {
                self.noise.pos_std_m = worst(&self.pos_d2);
                self.noise.samples = self.pos_d2[0].window.len();
            }
            if self.params.vel_noise_std_mps.is_none() {
                self.noise.vel_std_mps = worst(&self.vel_d2);
                self.noise.samples = self.vel_d2[0].window.len();
            }
        }
    }

    /// The sample as guidance and the law should see it.
    pub fn update(&mut self, m: &Measurement) -> Measurement {
        if !self.params.enabled {
            return *m;
        }
        self.measure_noise(m);
        let n = self.noise;
        let noisy = n.pos_std_m > self.params.min_noise_pos_m
            || n.vel_std_mps > self.params.min_noise_vel_mps;
        let gap = self.t_last_s.map(|t| m.t_s - t);
        self.t_last_s = Some(m.t_s);
        let restart = !self.active || gap.is_none_or(|g| !(0.0..=MAX_GAP_S).contains(&g));
        self.active = noisy;
        if !noisy {
            return *m;
        }
        if restart {
            for i in 0..2 {
                self.axes[i].init(m.pos_ned_m[i], m.vel_ned_mps[i], &n);
            }
            return *m;
        }
        let h = gap.unwrap_or(0.0);
        for i in 0..2 {
            self.axes[i].step(
                h,
                self.params.accel_std_mps2,
                m.pos_ned_m[i],
                m.vel_ned_mps[i],
                &n,
            );
        }
        self.filtered_samples += 1;
        Measurement {
            pos_ned_m: [self.axes[0].p, self.axes[1].p],
            vel_ned_mps: [self.axes[0].v, self.axes[1].v],
            ..*m
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// splitmix64 → Box–Muller: seeded white noise for the tests.
    struct Noise(u64);
    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            ((z >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        }
        fn gauss(&mut self) -> f64 {
            let (a, b) = (self.uniform(), self.uniform());
            (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()
        }
    }

    /// A vehicle accelerating to 0.3 m/s, cruising and stopping, sampled at 20 Hz.
    fn truth(k: usize) -> (f64, f64) {
        truth_at(k as f64 * 0.05)
    }

    fn truth_at(t: f64) -> (f64, f64) {
        let v = if t < 3.0 {
            0.1 * t
        } else if t < 60.0 {
            0.3
        } else {
            (0.3 - 0.1 * (t - 60.0)).max(0.0)
        };
        let p = if t < 3.0 {
            0.05 * t * t
        } else if t < 60.0 {
            0.45 + 0.3 * (t - 3.0)
        } else {
            let tt = (t - 60.0).min(3.0);
            0.45 + 0.3 * 57.0 + 0.3 * tt - 0.05 * tt * tt
        };
        (p, v)
    }

    fn fly(params: FilterParams, sp: f64, sv: f64) -> (f64, f64, f64, MeasurementFilter) {
        let mut f = MeasurementFilter::new(params);
        let mut rng = Noise(7);
        let (mut raw2, mut est2, mut vel2, mut n) = (0.0, 0.0, 0.0, 0.0);
        for k in 0..1400 {
            let (p, v) = truth(k);
            let m = Measurement {
                t_s: k as f64 * 0.05,
                pos_ned_m: [p + sp * rng.gauss(), 0.0],
                vel_ned_mps: [v + sv * rng.gauss(), 0.0],
                yaw_rad: 0.0,
            };
            let out = f.update(&m);
            if k > 300 {
                raw2 += (m.pos_ned_m[0] - p).powi(2);
                est2 += (out.pos_ned_m[0] - p).powi(2);
                vel2 += (out.vel_ned_mps[0] - v).powi(2);
                n += 1.0;
            }
        }
        ((raw2 / n).sqrt(), (est2 / n).sqrt(), (vel2 / n).sqrt(), f)
    }

    #[test]
    fn the_issues_noise_is_measured_and_filtered_without_lag() {
        let (raw, est, vel, f) = fly(FilterParams::default(), 0.02, 0.01);
        let n = f.noise();
        assert!((n.pos_std_m - 0.02).abs() < 0.004, "{n:?}");
        assert!((n.vel_std_mps - 0.01).abs() < 0.002, "{n:?}");
        assert!(f.is_active());
        // 2 cm of position noise down to a few mm, and no bias from the manoeuvres.
        assert!((raw - 0.02).abs() < 0.003, "raw {raw}");
        assert!(est < 0.006, "filtered position error {est} m (raw {raw})");
        assert!(vel < 0.01, "filtered velocity error {vel} m/s");
    }

    #[test]
    fn clean_odometry_passes_unchanged_and_declared_noise_is_used() {
        // Sampled irregularly (a paced link: ±15 ms on 50 ms), positions and velocities
        // of the sample's own time.
        let mut f = MeasurementFilter::new(FilterParams::default());
        let mut jitter = Noise(3);
        for k in 0..400 {
            let t = k as f64 * 0.05 + 0.015 * (2.0 * jitter.uniform() - 1.0);
            let (p, v) = truth_at(t);
            let m = Measurement {
                t_s: t,
                pos_ned_m: [p, -p],
                vel_ned_mps: [v, -v],
                yaw_rad: 0.3,
            };
            assert_eq!(f.update(&m), m, "sample {k}");
        }
        assert!(!f.is_active() && f.filtered_samples == 0);
        let declared = FilterParams {
            pos_noise_std_m: Some(0.02),
            vel_noise_std_mps: Some(0.01),
            ..FilterParams::default()
        };
        let (_, est, _, f) = fly(declared, 0.02, 0.01);
        assert_eq!(f.noise().samples, 0);
        assert!(est < 0.006, "{est}");
        // Off: the raw odometry.
        let (raw, est, _, _) = fly(
            FilterParams {
                enabled: false,
                ..FilterParams::default()
            },
            0.02,
            0.01,
        );
        assert_eq!(raw, est);
    }

    #[test]
    fn the_steady_state_error_is_what_the_filter_achieves() {
        let n = NoiseFigures {
            pos_std_m: 0.02,
            vel_std_mps: 0.01,
            samples: 0,
        };
        let p = FilterParams::default();
        let ss = steady_state_pos_std_m(&p, &n, 0.05);
        let (_, est, _, _) = fly(
            FilterParams {
                pos_noise_std_m: Some(0.02),
                vel_noise_std_mps: Some(0.01),
                ..FilterParams::default()
            },
            0.02,
            0.01,
        );
        assert!(ss < 0.02 && ss > 0.0, "{ss}");
        // The flown error (with the manoeuvres the model does not predict) near the
        // covariance's figure.
        assert!(
            (est - ss).abs() < 0.5 * ss + 0.001,
            "flown {est}, steady state {ss}"
        );
        let off = FilterParams {
            enabled: false,
            ..FilterParams::default()
        };
        assert_eq!(steady_state_pos_std_m(&off, &n, 0.05), 0.02);
    }

    #[test]
    fn bad_parameters_name_their_key() {
        let p = FilterParams {
            accel_std_mps2: 0.0,
            ..FilterParams::default()
        };
        assert!(p.validate().unwrap_err().contains("filter.accel_std_mps2"));
        let p = FilterParams {
            pos_noise_std_m: Some(-1.0),
            ..FilterParams::default()
        };
        assert!(p.validate().unwrap_err().contains("filter.pos_noise_std_m"));
        assert!(FilterParams::default().validate().is_ok());
    }
}
