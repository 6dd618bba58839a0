//! ArduSub's horizontal position controller (`AC_PosControl::update_xy_controller` with ArduSub's
//! PSC_* defaults) and its hand-over to the thrusters (`Sub::translate_wpnav_rp`).
//!
//! - position: `v_target = PSC_POSXY_P · (p_target − p) + v_ff` (`AC_P_2D`);
//! - velocity: `a_target = PSC_VELXY_P · e + ∫ PSC_VELXY_I · e dt + a_ff` (`AC_PID_2D`, D = 0 in
//!   ArduSub, the error through its 5 Hz input filter, the integrator bounded by PSC_VELXY_IMAX and
//!   not grown while the output is limited);
//! - the acceleration is limited to what ANGLE_MAX would lean a multirotor to,
//!   `g · tan(ANGLE_MAX)`, and turned into lean angles (`accel_to_lean_angles`);
//! - ArduSub does not lean: `translate_wpnav_rp` sends those angles over ANGLE_MAX to the forward
//!   and lateral thrust channels (`forward = atan(a_fwd / g) / ANGLE_MAX`), so one unit of thrust
//!   demand stands for a 45° "lean".
//!
//! Pure: the estimate and the target in, a demand out; no clock.

use crate::autopilot::param_table::{P, ParamTable};
use crate::autopilot::wpnav::Target;
use nalgebra::{Vector2, Vector3};

/// GRAVITY_MSS.
pub const GRAVITY_MPSS: f64 = 9.80665;
/// ANGLE_MAX (ArduSub's DEFAULT_ANGLE_MAX 4500 cd), rad.
pub const ANGLE_MAX_RAD: f64 = std::f64::consts::FRAC_PI_4;
/// `POSCONTROL_VEL_XY_FILT_HZ`: the velocity error's input filter.
pub const VEL_XY_FILT_HZ: f64 = 5.0;

/// PSC_* gains in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosControlParams {
    /// PSC_POSXY_P, 1/s.
    pub pos_xy_p: f64,
    /// PSC_VELXY_P, 1/s.
    pub vel_xy_p: f64,
    /// PSC_VELXY_I, 1/s².
    pub vel_xy_i: f64,
    /// PSC_VELXY_IMAX, m/s².
    pub vel_xy_imax_mpss: f64,
    /// PSC_POSZ_P, 1/s.
    pub pos_z_p: f64,
}

impl PosControlParams {
    pub fn from_table(t: &ParamTable) -> Self {
        PosControlParams {
            pos_xy_p: t.get(P::PscPosxyP) as f64,
            vel_xy_p: t.get(P::PscVelxyP) as f64,
            vel_xy_i: t.get(P::PscVelxyI) as f64,
            vel_xy_imax_mpss: t.get(P::PscVelxyImax) as f64 / 100.0,
            pos_z_p: t.get(P::PscPoszP) as f64,
        }
    }
}

/// The controller's state: the velocity integrator and the filtered error.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PosControlXy {
    integrator_mpss: Vector2<f64>,
    error_filt_mps: Vector2<f64>,
    primed: bool,
}

/// One output: the NE acceleration asked for and the thrust demands it becomes.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct XyOutput {
    pub accel_ne_mpss: Vector2<f64>,
    /// Normalised forward and lateral (right) thrust demand, −1..1.
    pub forward: f64,
    pub lateral: f64,
    /// Whether the acceleration was limited.
    pub limited: bool,
}

impl PosControlXy {
    /// `init_xy_controller`: the integrator and filter reset.
    pub fn reset(&mut self) {
        *self = PosControlXy::default();
    }

    /// One period of `update_xy_controller` then `translate_wpnav_rp`: `target` against the
    /// navigation estimate (`pos`, `vel`, NED), heading `yaw_rad` (of the estimate).
    pub fn update(
        &mut self,
        target: &Target,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
        yaw_rad: f64,
        g: &PosControlParams,
        dt_s: f64,
    ) -> XyOutput {
        let xy = |v: Vector3<f64>| Vector2::new(v.x, v.y);
        let vel_target = g.pos_xy_p * (xy(target.pos_ned_m) - xy(pos)) + xy(target.vel_ned_mps);
        let err = vel_target - xy(vel);
        if self.primed {
            let alpha = {
                let rc = 1.0 / (std::f64::consts::TAU * VEL_XY_FILT_HZ);
                dt_s / (dt_s + rc)
            };
            self.error_filt_mps += (err - self.error_filt_mps) * alpha;
        } else {
            self.error_filt_mps = err;
            self.primed = true;
        }
        let e = self.error_filt_mps;
        let mut accel = g.vel_xy_p * e + self.integrator_mpss + xy(target.accel_ned_mpss);
        let accel_max = GRAVITY_MPSS * ANGLE_MAX_RAD.tan();
        let limited = accel.norm() > accel_max;
        if limited {
            accel *= accel_max / accel.norm();
        }
        // AC_PID_2D: the integrator grows unless the output is limited in the error's direction.
        let grow = !limited || e.dot(&accel) < 0.0;
        if grow {
            self.integrator_mpss += e * g.vel_xy_i * dt_s;
            let n = self.integrator_mpss.norm();
            if n > g.vel_xy_imax_mpss && n > 0.0 {
                self.integrator_mpss *= g.vel_xy_imax_mpss / n;
            }
        }
        let (s, c) = yaw_rad.sin_cos();
        let fwd = accel.x * c + accel.y * s;
        let right = -accel.x * s + accel.y * c;
        // accel_to_lean_angles, then translate_wpnav_rp's division by ANGLE_MAX.
        let pitch = (-fwd / GRAVITY_MPSS).atan();
        let roll = (right * pitch.cos() / GRAVITY_MPSS).atan();
        XyOutput {
            accel_ne_mpss: accel,
            forward: (-pitch / ANGLE_MAX_RAD).clamp(-1.0, 1.0),
            lateral: (roll / ANGLE_MAX_RAD).clamp(-1.0, 1.0),
            limited,
        }
    }

    /// The velocity integrator, m/s² NE (for tests and telemetry).
    pub fn integrator_mpss(&self) -> Vector2<f64> {
        self.integrator_mpss
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn gains() -> PosControlParams {
        PosControlParams::from_table(&ParamTable::new(1))
    }

    #[test]
    fn ardusub_defaults() {
        let g = gains();
        assert_eq!(
            (
                g.pos_xy_p,
                g.vel_xy_p,
                g.vel_xy_i,
                g.vel_xy_imax_mpss,
                g.pos_z_p
            ),
            (1.0, 1.0, 0.5, 10.0, 3.0)
        );
    }

    #[test]
    fn error_ahead_pushes_forward_in_the_body_frame() {
        let g = gains();
        let mut pc = PosControlXy::default();
        let target = Target {
            pos_ned_m: Vector3::new(0.0, 1.0, 0.0),
            ..Default::default()
        };
        // Target 1 m east; vehicle faces east: all forward, no lateral.
        let o = pc.update(
            &target,
            Vector3::zeros(),
            Vector3::zeros(),
            std::f64::consts::FRAC_PI_2,
            &g,
            0.0025,
        );
        assert!(o.forward > 0.0 && o.lateral.abs() < 1e-9, "{o:?}");
        // 1 m error → 1 m/s wanted → 1 m/s² → atan(1/g)/45° of thrust.
        let expect = (1.0 / GRAVITY_MPSS).atan() / ANGLE_MAX_RAD;
        assert!(
            (o.forward - expect).abs() < 1e-3,
            "{} vs {expect}",
            o.forward
        );
        // Facing north: the same target is to the right.
        let mut pc = PosControlXy::default();
        let o = pc.update(&target, Vector3::zeros(), Vector3::zeros(), 0.0, &g, 0.0025);
        assert!(o.lateral > 0.0 && o.forward.abs() < 1e-9, "{o:?}");
    }

    #[test]
    fn integrator_builds_on_a_steady_error_and_is_bounded() {
        let g = gains();
        let mut pc = PosControlXy::default();
        let target = Target {
            vel_ned_mps: Vector3::new(0.3, 0.0, 0.0),
            ..Default::default()
        };
        let mut last = 0.0;
        for k in 0..400 * 600 {
            // Holding the target position (pos error 0), vehicle stopped: 0.3 m/s error.
            let o = pc.update(&target, Vector3::zeros(), Vector3::zeros(), 0.0, &g, 0.0025);
            if k == 400 {
                last = o.forward;
            }
        }
        // Bounded by PSC_VELXY_IMAX, and it stops growing once the output is at ANGLE_MAX.
        let i = pc.integrator_mpss();
        assert!(i.x > 9.0 && i.norm() <= 10.0 + 1e-9, "{i:?}");
        let o = pc.update(&target, Vector3::zeros(), Vector3::zeros(), 0.0, &g, 0.0025);
        assert!(o.forward > last && o.forward <= 1.0);
    }
}
