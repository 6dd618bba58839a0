//! Estimate jumps absorbed as a reference modification.
//!
//! A vehicle on an EKF reports an estimate, and an aiding measurement (an acoustic fix at
//! 1 Hz, the DVL regaining bottom lock, an EKF position reset) moves that estimate by a
//! correction the vehicle never flew. The law sees the correction as position error: a
//! 0.2 m correction against section 4.3's 0.1 m funnel floor breaks the funnel although
//! nothing happened to the vehicle.
//!
//! # Choice: shift the reference, then return it (rather than restarting the funnel)
//! Two anchors:
//! - ArduPilot: on an EKF position reset `AC_PosControl::handle_ekf_NE_reset` moves its
//!   position target by the reset so that the error it flies on stays continuous.
//! - The paper's reference modification (eqs. 5–9): what the vehicle cannot follow is taken
//!   into the reference (v_mod), which then returns to zero at its own rate
//!   (v̇_mod = −β v_mod + Δτ), so the error stays inside the prescribed funnel (11)–(12).
//!
//! Here the jump is taken into the reference the same way: the reference is shifted by the
//! jump (equivalently, guidance and law see the estimate minus the shift), and the shift
//! returns to zero in a straight line at `return_fraction`·ρ_v∞ (0.05 m/s with section 4.3's
//! values). A reference moving at that speed costs the law k_p·T(ξ) = 0.05 m/s, a normalised
//! error ξ ≈ 0.025: the funnel follows it, and the vehicle converges to the path in the
//! corrected estimate within |jump|/0.05 s (4 s for 0.2 m).
//!
//! Restarting the funnel as at a waypoint was the alternative: it re-opens ρ_p to ρ_p0 = 2 m
//! at every fix (once a second with UGPS), so the funnel would never be at its 0.1 m floor
//! and the prescribed performance would mean nothing; it also changes guidance's slow/stop
//! rule for the whole transient. The shift keeps the funnel as prescribed and moves only the
//! reference, by exactly what the estimate moved.
//!
//! # Detection
//! A jump is a change of position the reported velocity does not explain. Over a window of
//! `window` samples the residual Σ(Δp − v̄Δt) (trapezoidal) is compared with what white noise
//! explains, √(2σ_p² + n σ_v² Δt²) (σ from the measurement filter's figures), times
//! `k_sigma`, and never below `min_jump_m`. Beyond it the whole window's residual is the
//! jump: it goes into the shift and the window starts again. EKF3 spreads a correction over
//! about 0.5 s (its output predictor, EK3_TAU_OUTPUT); what of it stays below the threshold
//! reaches the law as a small error, the rest is absorbed in one or more pieces.
//!
//! An odometry without velocity (zeros, as a position-only source fills LOCAL_POSITION_NED)
//! cannot tell a jump from motion; there nothing is detected and the estimate passes as it
//! comes.
//!
//! Pure: no clock, samples in, samples out.

use std::collections::VecDeque;

pub use crate::config::jumps::JumpParams;
use crate::control::filter::NoiseFigures;
use crate::control::ppc::Measurement;
use serde::Serialize;

/// What was absorbed, for report.json (`estimate_jumps`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct JumpFigures {
    /// Jumps absorbed.
    pub count: u64,
    /// Largest jump, m.
    pub max_m: f64,
    /// Largest shift in force at once (jumps pile up when they come faster than the shift
    /// returns), m.
    pub max_shift_m: f64,
}

/// The absorber of one flight.
#[derive(Debug, Clone)]
pub struct JumpAbsorber {
    params: JumpParams,
    last: Option<Measurement>,
    window: VecDeque<[f64; 2]>,
    sum: [f64; 2],
    shift: [f64; 2],
    pub figures: JumpFigures,
}

impl JumpAbsorber {
    pub fn new(params: JumpParams) -> Self {
        JumpAbsorber {
            params,
            last: None,
            window: VecDeque::new(),
            sum: [0.0; 2],
            shift: [0.0; 2],
            figures: JumpFigures::default(),
        }
    }

    /// The reference shift in force, [north, east] m.
    pub fn shift_m(&self) -> [f64; 2] {
        self.shift
    }

    fn restart_window(&mut self) {
        self.window.clear();
        self.sum = [0.0; 2];
    }

    /// The sample as guidance and the law see it: the estimate minus the shift. `noise` is
    /// the odometry's white noise as last measured; `rho_v_inf_mps` the velocity funnel's
    /// floor (the smaller axis), which sets the shift's return speed.
    pub fn update(
        &mut self,
        m: &Measurement,
        noise: NoiseFigures,
        rho_v_inf_mps: f64,
    ) -> Measurement {
        if !self.params.enabled {
            return *m;
        }
        let prev = self.last.replace(*m);
        let dt = prev.map(|p| m.t_s - p.t_s).unwrap_or(0.0);
        if dt > 0.0 {
            // The shift returns to zero along its direction at the return speed.
            let s = self.shift[0].hypot(self.shift[1]);
            if s > 0.0 {
                let keep = (s - self.params.return_fraction * rho_v_inf_mps * dt).max(0.0) / s;
                self.shift = [self.shift[0] * keep, self.shift[1] * keep];
            }
        }
        // An odometry without velocity (both axes exactly 0 at both samples, as a position-only
        // source fills LOCAL_POSITION_NED) cannot tell a jump from motion: nothing is detected.
        let no_velocity = |s: &Measurement| s.vel_ned_mps == [0.0, 0.0];
        match prev {
            Some(p)
                if dt > 0.0
                    && dt <= self.params.max_gap_s
                    && !(no_velocity(m) && no_velocity(&p)) =>
            {
                let r = [0, 1].map(|i| {
                    m.pos_ned_m[i]
                        - p.pos_ned_m[i]
                        - 0.5 * (m.vel_ned_mps[i] + p.vel_ned_mps[i]) * dt
                });
                self.window.push_back(r);
                self.sum = [self.sum[0] + r[0], self.sum[1] + r[1]];
                if self.window.len() > self.params.window {
                    let old = self.window.pop_front().unwrap_or_default();
                    self.sum = [self.sum[0] - old[0], self.sum[1] - old[1]];
                }
                let n = self.window.len() as f64;
                let sigma =
                    (2.0 * noise.pos_std_m.powi(2) + n * (noise.vel_std_mps * dt).powi(2)).sqrt();
                let threshold = (self.params.k_sigma * sigma).max(self.params.min_jump_m);
                let jump = self.sum[0].hypot(self.sum[1]);
                if jump > threshold {
                    self.shift = [self.shift[0] + self.sum[0], self.shift[1] + self.sum[1]];
                    let f = &mut self.figures;
                    f.count += 1;
                    f.max_m = f.max_m.max(jump);
                    f.max_shift_m = f.max_shift_m.max(self.shift[0].hypot(self.shift[1]));
                    self.restart_window();
                }
            }
            _ => self.restart_window(),
        }
        Measurement {
            pos_ned_m: [
                m.pos_ned_m[0] - self.shift[0],
                m.pos_ned_m[1] - self.shift[1],
            ],
            ..*m
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t_s: f64, x: f64, vx: f64) -> Measurement {
        Measurement {
            t_s,
            pos_ned_m: [x, 0.0],
            vel_ned_mps: [vx, 0.0],
            yaw_rad: 0.0,
        }
    }

    #[test]
    fn steady_motion_is_not_a_jump_and_a_step_is_absorbed_then_returned() {
        let mut a = JumpAbsorber::new(JumpParams::default());
        let quiet = NoiseFigures::default();
        let mut t = 0.0;
        for _ in 0..100 {
            let out = a.update(&sample(t, 0.3 * t, 0.3), quiet, 0.2);
            assert_eq!(out.pos_ned_m[0], 0.3 * t);
            t += 0.05;
        }
        assert_eq!(a.figures.count, 0);
        // The estimate steps 0.2 m forward: the law sees no step.
        let x = |t: f64| 0.3 * t + 0.2;
        let out = a.update(&sample(t, x(t), 0.3), quiet, 0.2);
        assert!((out.pos_ned_m[0] - 0.3 * t).abs() < 1e-9, "{out:?}");
        assert_eq!(a.figures.count, 1);
        assert!((a.figures.max_m - 0.2).abs() < 1e-9);
        // The shift returns at 0.25 · 0.2 = 0.05 m/s: gone after 4 s, never faster.
        let mut prev = out.pos_ned_m[0];
        for _ in 0..100 {
            t += 0.05;
            let out = a.update(&sample(t, x(t), 0.3), quiet, 0.2);
            let moved = out.pos_ned_m[0] - prev - 0.3 * 0.05;
            assert!(moved > -1e-9 && moved <= 0.05 * 0.05 + 1e-9, "{moved}");
            prev = out.pos_ned_m[0];
        }
        assert!((prev - x(t)).abs() < 1e-9);
        assert_eq!(a.figures.count, 1);
    }

    #[test]
    fn a_jump_spread_over_several_samples_is_absorbed_and_noise_is_not() {
        // The estimate drifts 0.2 m in 0.5 s against a velocity of zero (EKF3's output
        // predictor spreading a fix's correction), without noise.
        let noise = NoiseFigures {
            pos_std_m: 0.0,
            vel_std_mps: 0.0,
            samples: 0,
        };
        let mut a = JumpAbsorber::new(JumpParams::default());
        let (mut worst, mut last): (f64, f64) = (0.0, 0.0);
        for k in 0..400 {
            let t = k as f64 * 0.05;
            let x = if t < 5.0 {
                0.0
            } else {
                0.2 * (1.0 - (-(t - 5.0) / 0.25).exp())
            };
            // A vehicle holding station: its velocity is reported, and zero north-south.
            let mut m = sample(t, x, 0.0);
            m.vel_ned_mps[1] = 1e-4;
            m.pos_ned_m[1] = 1e-4 * t;
            let out = a.update(&m, noise, 0.2);
            worst = worst.max((out.pos_ned_m[0] - last).abs());
            last = out.pos_ned_m[0];
        }
        assert!(a.figures.count >= 1, "{:?}", a.figures);
        // The law sees the jump arrive in steps no larger than the threshold (plus the
        // return's 2.5 mm per sample), and the whole of it once the shift has returned.
        assert!(
            worst <= JumpParams::default().min_jump_m + 0.05 * 0.05 + 1e-9,
            "{worst}"
        );
        assert!((last - 0.2).abs() < 1e-6, "{last}");
        assert_eq!(a.shift_m(), [0.0, 0.0]);
        // White noise inside its σ is left to the filter and the law.
        let noisy = NoiseFigures {
            pos_std_m: 0.02,
            vel_std_mps: 0.01,
            samples: 100,
        };
        let mut b = JumpAbsorber::new(JumpParams::default());
        let mut x: u64 = 7;
        for k in 0..2000 {
            // A deterministic uniform draw in ±√3 σ (unit variance).
            x = x
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let u = ((x >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 2.0 * 3f64.sqrt();
            let mut m = sample(k as f64 * 0.05, 0.02 * u, 0.0);
            m.vel_ned_mps[1] = 1e-4;
            m.pos_ned_m[1] = 1e-4 * m.t_s;
            b.update(&m, noisy, 0.2);
        }
        assert_eq!(b.figures.count, 0, "{:?}", b.figures);
    }

    #[test]
    fn a_gap_or_a_disabled_absorber_passes_the_estimate_unchanged() {
        let mut a = JumpAbsorber::new(JumpParams::default());
        let q = NoiseFigures::default();
        a.update(&sample(0.0, 0.0, 0.0), q, 0.2);
        // 2 s without odometry, then 0.5 m away: not a jump (the funnel restarts on a gap).
        let out = a.update(&sample(2.0, 0.5, 0.0), q, 0.2);
        assert_eq!(out.pos_ned_m[0], 0.5);
        // Position-only odometry (velocity zeros): motion is not taken for jumps.
        let mut blind = JumpAbsorber::new(JumpParams::default());
        for k in 0..100 {
            let t = k as f64 * 0.05;
            let out = blind.update(&sample(t, 0.3 * t, 0.0), q, 0.2);
            assert_eq!(out.pos_ned_m[0], 0.3 * t);
        }
        assert_eq!(blind.figures.count, 0);
        let mut off = JumpAbsorber::new(JumpParams {
            enabled: false,
            ..JumpParams::default()
        });
        off.update(&sample(0.0, 0.0, 0.0), q, 0.2);
        assert_eq!(
            off.update(&sample(0.05, 0.3, 0.0), q, 0.2).pos_ned_m[0],
            0.3
        );
        assert_eq!(off.figures.count, 0);
        assert!(
            JumpParams {
                window: 1,
                ..JumpParams::default()
            }
            .validate()
            .unwrap_err()
            .contains("jumps.window")
        );
    }
}
