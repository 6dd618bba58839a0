//! The horizontal part of an EKF3-like navigation filter: a linear Kalman filter on
//! x = [p_N, p_E, v_N, v_E] (m, m/s), predicting with the IMU's delta velocity and updating on
//! velocity (the DVL, as EKF3 fuses VISION_POSITION_DELTA's body-frame odometry) and on
//! position (fixes, as GPS_INPUT). Depth comes from the pressure sensor outside this filter.
//!
//! # Process noise
//! EKF3 adds `(EK3_ACC_P_NSE·Δt)²` to the velocity variance on each prediction of
//! `EKF_TARGET_DT` = 12 ms. This filter predicts at whatever step it is given, so it uses the
//! white-acceleration model with the spectral density that gives the same growth per second,
//! `q = EK3_ACC_P_NSE²·0.012 s` (m²/s³): Q = q·[Δt³/3, Δt²/2; Δt²/2, Δt] per axis. The result
//! does not depend on the step.

use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};

/// EKF3's prediction period, s (`EKF_TARGET_DT`, AP_NavEKF3_core.h).
pub const EKF_TARGET_DT_S: f64 = 0.012;

/// Filter state and covariance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kf {
    /// [p_N, p_E, v_N, v_E].
    pub x: Vector4<f64>,
    pub p: Matrix4<f64>,
}

impl Kf {
    /// At `pos`/`vel` with independent uncertainties `pos_std_m`, `vel_std_mps`.
    pub fn new(pos: Vector2<f64>, vel: Vector2<f64>, pos_std_m: f64, vel_std_mps: f64) -> Kf {
        let (a, b) = (pos_std_m * pos_std_m, vel_std_mps * vel_std_mps);
        Kf {
            x: Vector4::new(pos.x, pos.y, vel.x, vel.y),
            p: Matrix4::from_diagonal(&Vector4::new(a, a, b, b)),
        }
    }

    pub fn pos(&self) -> Vector2<f64> {
        Vector2::new(self.x[0], self.x[1])
    }

    pub fn vel(&self) -> Vector2<f64> {
        Vector2::new(self.x[2], self.x[3])
    }

    /// Spectral density of the white acceleration that matches EKF3's `accel_noise_mps2` per
    /// 12 ms prediction, m²/s³.
    pub fn process_density(accel_noise_mps2: f64) -> f64 {
        accel_noise_mps2 * accel_noise_mps2 * EKF_TARGET_DT_S
    }

    /// Propagates over `dt_s` with the measured change of velocity `dv` (m/s, NED) over it:
    /// p += v·dt + dv·dt/2, v += dv; P = F P Fᵀ + Q.
    pub fn predict(&mut self, dv: Vector2<f64>, dt_s: f64, q: f64) {
        let (px, py, vx, vy) = (self.x[0], self.x[1], self.x[2], self.x[3]);
        self.x = Vector4::new(
            px + (vx + 0.5 * dv.x) * dt_s,
            py + (vy + 0.5 * dv.y) * dt_s,
            vx + dv.x,
            vy + dv.y,
        );
        self.predict_covariance(dt_s, q);
    }

    /// The covariance part of [`Kf::predict`] alone.
    pub fn predict_covariance(&mut self, dt_s: f64, q: f64) {
        let mut f = Matrix4::identity();
        f[(0, 2)] = dt_s;
        f[(1, 3)] = dt_s;
        let (q11, q12, q22) = (q * dt_s.powi(3) / 3.0, q * dt_s * dt_s / 2.0, q * dt_s);
        let mut qm = Matrix4::zeros();
        for a in 0..2 {
            qm[(a, a)] = q11;
            qm[(a, a + 2)] = q12;
            qm[(a + 2, a)] = q12;
            qm[(a + 2, a + 2)] = q22;
        }
        self.p = f * self.p * f.transpose() + qm;
    }

    /// Fuses a measurement of velocity (`first` = 2) or position (`first` = 0), independent
    /// per axis with standard deviation `r_std`. Returns the gain's diagonal entry on the
    /// measured state (the same on both axes when the covariance is isotropic).
    fn update(&mut self, first: usize, z: Vector2<f64>, r_std: f64) -> f64 {
        let h =
            |m: &Matrix4<f64>| -> Matrix2<f64> { m.fixed_view::<2, 2>(first, first).into_owned() };
        let s = h(&self.p) + Matrix2::from_diagonal_element(r_std * r_std);
        let Some(s_inv) = s.try_inverse() else {
            return 0.0;
        };
        // K = P Hᵀ S⁻¹: the columns of P for the measured states.
        let pht = self.p.fixed_view::<4, 2>(0, first).into_owned();
        let k = pht * s_inv;
        let predicted = Vector2::new(self.x[first], self.x[first + 1]);
        self.x += k * (z - predicted);
        // P = (I − K H) P, symmetrised against rounding.
        let mut kh = Matrix4::zeros();
        kh.fixed_view_mut::<4, 2>(0, first).copy_from(&k);
        self.p = (Matrix4::identity() - kh) * self.p;
        self.p = (self.p + self.p.transpose()) * 0.5;
        k[(first, 0)]
    }

    /// Fuses a NED velocity measurement (DVL).
    pub fn update_velocity(&mut self, z: Vector2<f64>, r_std_mps: f64) -> f64 {
        self.update(2, z, r_std_mps)
    }

    /// Fuses a NE position measurement (an acoustic fix).
    pub fn update_position(&mut self, z: Vector2<f64>, r_std_m: f64) -> f64 {
        self.update(0, z, r_std_m)
    }

    /// Fuses a NE position fix only if it passes EKF3's innovation consistency test: the
    /// squared innovation below `gate_sd²` times the summed innovation variances of the two
    /// axes (`FuseVelPosNED`: `posTestRatio = (innovN² + innovE²) / (gate² (varN + varE))`).
    /// Returns the gain as [`Kf::update_position`] does, or `None` for a rejected fix.
    pub fn update_position_gated(
        &mut self,
        z: Vector2<f64>,
        r_std_m: f64,
        gate_sd: f64,
    ) -> Option<f64> {
        let innovation = z - self.pos();
        let var = self.p[(0, 0)] + self.p[(1, 1)] + 2.0 * r_std_m * r_std_m;
        let ratio = innovation.norm_squared() / (gate_sd.max(1.0).powi(2) * var);
        (ratio < 1.0).then(|| self.update_position(z, r_std_m))
    }

    /// Standard deviation of the horizontal position, m (root of the mean of the two variances).
    pub fn pos_std_m(&self) -> f64 {
        (0.5 * (self.p[(0, 0)] + self.p[(1, 1)])).max(0.0).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prediction_integrates_velocity_and_delta_velocity() {
        let mut kf = Kf::new(Vector2::zeros(), Vector2::new(1.0, 0.0), 0.1, 0.1);
        // 1 s at 1 m/s, then a change of +0.2 m/s north over the next second.
        kf.predict(Vector2::zeros(), 1.0, 0.0);
        kf.predict(Vector2::new(0.2, 0.0), 1.0, 0.0);
        assert!((kf.pos().x - 2.1).abs() < 1e-12, "{}", kf.pos());
        assert!((kf.vel().x - 1.2).abs() < 1e-12);
    }

    #[test]
    fn process_noise_does_not_depend_on_the_step() {
        let q = Kf::process_density(0.35);
        let run = |n: usize| {
            let mut kf = Kf::new(Vector2::zeros(), Vector2::zeros(), 0.5, 0.5);
            for _ in 0..n {
                kf.predict_covariance(10.0 / n as f64, q);
            }
            kf.p
        };
        let (a, b) = (run(10), run(4000));
        assert!((a - b).norm() < 1e-9 * a.norm(), "{a}\n{b}");
        // Velocity variance grows by q per second: 0.25 + 10 q.
        assert!((a[(2, 2)] - (0.25 + 10.0 * q)).abs() < 1e-12);
    }

    #[test]
    fn a_fix_beyond_the_gate_is_not_fused() {
        // Prior 1 m per axis, fix 1 m: innovation variance 4 m² over both axes, a 5σ gate
        // passes |innovation|² < 100 m².
        let mut kf = Kf::new(Vector2::zeros(), Vector2::zeros(), 1.0, 1.0);
        assert!(
            kf.update_position_gated(Vector2::new(9.9, 0.0), 1.0, 5.0)
                .is_some()
        );
        let mut kf = Kf::new(Vector2::zeros(), Vector2::zeros(), 1.0, 1.0);
        let before = kf;
        assert!(
            kf.update_position_gated(Vector2::new(10.1, 0.0), 1.0, 5.0)
                .is_none()
        );
        assert_eq!(kf, before);
    }

    #[test]
    fn an_update_moves_halfway_when_prior_and_measurement_agree_in_weight() {
        let mut kf = Kf::new(Vector2::zeros(), Vector2::zeros(), 1.0, 1.0);
        let k = kf.update_position(Vector2::new(2.0, -2.0), 1.0);
        assert!((k - 0.5).abs() < 1e-12);
        assert!((kf.pos() - Vector2::new(1.0, -1.0)).norm() < 1e-12);
        assert!((kf.pos_std_m() - 0.5f64.sqrt()).abs() < 1e-12);
        let k = kf.update_velocity(Vector2::new(0.3, 0.0), 1.0);
        assert!((k - 0.5).abs() < 1e-12);
        assert!((kf.vel().x - 0.15).abs() < 1e-12);
    }
}
