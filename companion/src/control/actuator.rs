//! Actuator-aware setpoints: the body force the control law asks for → the axis demand
//! that makes ArduSub and the T200 thrusters produce it.
//!
//! The law (eq. 9) computes τ, a body force. The paper treats τ as the input of an
//! Euler–Lagrange system, i.e. linear in force; Theorem 1 and condition (10) are about
//! that force. Between MANUAL_CONTROL and the water, upstream ArduSub does this (read in
//! ArduSub/joystick.cpp, mode_althold.cpp and AP_Motors6DOF.cpp):
//! - channel = 1500 + x·0.4·gain µs (truncated), forward/lateral = `norm_input` =
//!   (channel − 1500)/400, passed straight to the mixer in ALT_HOLD (no RC dead zone);
//! - each motor's output o_i = clip(F_i·forward + L_i·lateral + …, ±1) from the frame's
//!   factor table, then PWM = 1500 + 400·o_i, linear, with no dead-band compensation;
//! - the ESC and T200 then give no thrust within about ±25 µs of 1500, and a thrust that
//!   grows nearly quadratically beyond, weaker in reverse.
//!
//! So a demand of |τ| < 0.0625 produces nothing and τ = 0.3 produces about 12 % of full
//! thrust: the plant the law meets is a dead zone followed by a square, and the funnel at
//! ρ_p∞ = 0.1 m limit-cycles. [`ActuatorModel::command_for`] inverts that chain (mixer,
//! PWM, dead band, thrust curve, thruster directions) so that the vehicle's steady body force
//! is τ times the force at full authority on that axis. τ = 1 still means full stick.
//!
//! The model's figures are the vehicle parameter file's (`params/vehicle/bluerov2.toml`:
//! `[t200]`, `[[thrusters]]`, `[mixer]`), overridable per mission. Firmware that already
//! offsets the dead band after mixing (forks with MOT_DZ_PWM-like parameters) must not be
//! compensated twice: [`ActuatorModel::new`] takes the offset the firmware applies and
//! compensates only what is left.

pub use crate::config::vehicle::{ActuatorParams, Compensation};
use vehicle_emu::model::mixer::{AxisDemand, MixerParams, mix};
use vehicle_emu::model::params::VehicleParams;
use vehicle_emu::model::thrusters::{T200Params, steady_thrust_n};

/// A vehicle parameter through which forks of ArduSub that offset the ESC dead band after
/// mixing report the offset, µs (0 or absent = no offset).
pub const FIRMWARE_DEAD_BAND_PARAM: &str = "MOT_DZ_PWM";

/// PWM margin beyond the dead band edge for the smallest non-zero demand, µs. ArduSub
/// truncates twice (stick → channel, output → PWM), so a pulse computed to land exactly on
/// the edge can fall 1 µs inside the dead band and give nothing.
pub const QUANTISATION_MARGIN_US: f64 = 1.0;

/// Width in axis demand to which [`ActuatorModel::command_for`] solves each axis: 1e-12 of
/// full stick is 4e-10 µs of PWM, far below the microsecond ArduSub truncates to.
pub const AXIS_TOLERANCE: f64 = 1e-12;

/// Half-width in demand of the bracket a later Gauss–Seidel pass tries first around the
/// last pass's answer (the coupling between the axes moves it by far less).
const NEAR_BRACKET: f64 = 1e-4;

/// What lies between an axis demand and the body force; see the module doc.
#[derive(Debug, Clone, PartialEq)]
pub struct ActuatorModel {
    mixer: MixerParams,
    t200: T200Params,
    /// Horizontal force direction of each motor for positive thrust, body [x, y].
    dir_xy: [[f64; 2]; 6],
    /// Steady body force at full authority of each axis alone (u = ±1), N: what τ = 1
    /// means. Forward and reverse full-stick forces differ; this is their mean.
    pub full_force_n: [f64; 2],
    /// Compensation applied: false sends u = τ.
    pub compensating: bool,
    /// Dead band the companion compensates (the ESC's minus the firmware's offset), µs.
    pub compensated_dead_band_us: f64,
}

impl ActuatorModel {
    /// The model of `vehicle`; `firmware_offset_us` is the dead-band offset the firmware
    /// adds itself (0 for upstream ArduSub), `compensate` false gives the identity.
    pub fn new(vehicle: &VehicleParams, compensate: bool, firmware_offset_us: f64) -> Self {
        let mut dir_xy = [[0.0; 2]; 6];
        for (d, t) in dir_xy.iter_mut().zip(&vehicle.thrusters) {
            *d = [t.direction[0], t.direction[1]];
        }
        let mut t200 = vehicle.t200;
        let compensated = (t200.dead_band_us - firmware_offset_us.max(0.0)).max(0.0);
        // The inverse aims past the edge by the quantisation margin: a pulse computed to
        // land exactly on it can be truncated back inside.
        if compensate && compensated > 0.0 {
            t200.dead_band_us = compensated + QUANTISATION_MARGIN_US;
        } else {
            t200.dead_band_us = compensated;
        }
        let mut m = ActuatorModel {
            mixer: vehicle.mixer,
            t200,
            dir_xy,
            full_force_n: [1.0, 1.0],
            compensating: compensate,
            compensated_dead_band_us: if compensate { compensated } else { 0.0 },
        };
        let fwd = m.force_n([1.0, 0.0])[0] - m.force_n([-1.0, 0.0])[0];
        let lat = m.force_n([0.0, 1.0])[1] - m.force_n([0.0, -1.0])[1];
        m.full_force_n = [0.5 * fwd, 0.5 * lat];
        m
    }

    /// Steady horizontal body force [surge, sway] (N) for the axis demand
    /// `u` = [forward, lateral] ∈ [−1, 1]², through the mixer and the thrust curve (the
    /// continuous curve: PWM not truncated).
    pub fn force_n(&self, u: [f64; 2]) -> [f64; 2] {
        let out = mix(
            &AxisDemand {
                forward: u[0],
                lateral: u[1],
                ..AxisDemand::default()
            },
            &self.mixer,
        );
        let mut pwm_us = [0.0; 6];
        for (p, o) in pwm_us.iter_mut().zip(&out) {
            *p = self.t200.neutral_us + 400.0 * o;
        }
        self.force_of_pwm_n(&pwm_us)
    }

    /// Steady horizontal body force [surge, sway] (N) of the six motor outputs `pwm_us`
    /// (SERVO_OUTPUT_RAW's servo1..6), through the thrust curve and the thrusters'
    /// directions.
    pub fn force_of_pwm_n(&self, pwm_us: &[f64; 6]) -> [f64; 2] {
        let mut f = [0.0; 2];
        for (p, d) in pwm_us.iter().zip(&self.dir_xy) {
            if d[0] == 0.0 && d[1] == 0.0 {
                continue;
            }
            let thrust = steady_thrust_n(*p, &self.t200);
            f[0] += thrust * d[0];
            f[1] += thrust * d[1];
        }
        f
    }

    /// The pilot axes [forward, lateral] the six motor outputs `pwm_us` carry, separated
    /// from the yaw the autopilot's heading hold adds: the least-squares solution of
    /// o_i = dir_i (F_i·forward + L_i·lateral + Y_i·yaw) over the horizontal motors (the
    /// mixer's factor table), o_i = (pwm_i − neutral)/400. In ALT_HOLD the vehicle mixes its
    /// own yaw correction into the same four thrusters; through the convex thrust curve
    /// that adds a little body force no pilot input asked for (about 1 % of full authority
    /// at τ = 0.3 with a 0.1 yaw correction), which is not the law's thrust.
    pub fn pilot_axes_of_pwm(&self, pwm_us: &[f64; 6]) -> [f64; 2] {
        let mut ata = [[0.0; 3]; 3];
        let mut atb = [0.0; 3];
        for ((m, p), d) in self.mixer.motors.iter().zip(pwm_us).zip(&self.dir_xy) {
            if d[0] == 0.0 && d[1] == 0.0 {
                continue;
            }
            let row = [
                m.direction * m.forward,
                m.direction * m.lateral,
                m.direction * m.yaw,
            ];
            let o = (p - self.t200.neutral_us) / 400.0;
            for r in 0..3 {
                atb[r] += row[r] * o;
                for c in 0..3 {
                    ata[r][c] += row[r] * row[c];
                }
            }
        }
        // Cramer's rule on the 3×3 normal equations (the vectored frame's rows are
        // orthogonal; any frame with independent forward, lateral and yaw rows works).
        let det3 = |m: [[f64; 3]; 3]| {
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
                - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
                + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        };
        let det = det3(ata);
        if det.abs() < 1e-12 {
            return [0.0, 0.0];
        }
        let solve = |k: usize| {
            let mut m = ata;
            for r in 0..3 {
                m[r][k] = atb[r];
            }
            det3(m) / det
        };
        [solve(0), solve(1)]
    }

    /// Normalised body force (fraction of full authority) of the motor outputs `pwm_us`.
    pub fn tau_of_pwm(&self, pwm_us: &[f64; 6]) -> [f64; 2] {
        let f = self.force_of_pwm_n(pwm_us);
        [f[0] / self.full_force_n[0], f[1] / self.full_force_n[1]]
    }

    /// Normalised body force (fraction of full authority) for the axis demand `u`.
    pub fn tau_of(&self, u: [f64; 2]) -> [f64; 2] {
        let f = self.force_n(u);
        [f[0] / self.full_force_n[0], f[1] / self.full_force_n[1]]
    }

    /// The axis demand [forward, lateral] whose steady body force is `tau` × full
    /// authority, clipped to ±1 where that force cannot be made. Identity when not
    /// compensating. τ = 0 gives exactly 0 (neutral, no dead-band kick).
    pub fn command_for(&self, tau: [f64; 2]) -> [f64; 2] {
        if !self.compensating {
            return [tau[0].clamp(-1.0, 1.0), tau[1].clamp(-1.0, 1.0)];
        }
        let target = [tau[0] * self.full_force_n[0], tau[1] * self.full_force_n[1]];
        // Each axis force is non-decreasing in its own demand (every motor's thrust is
        // monotone in its output and its direction has the sign of its factor), so a
        // bisection per axis is exact; the axes couple through the curve's nonlinearity
        // and the forward/reverse asymmetry, and a few Gauss–Seidel passes settle it.
        let mut u = [0.0; 2];
        for pass in 0..12 {
            let before = u;
            for a in 0..2 {
                u[a] = if target[a] == 0.0 || !target[a].is_finite() {
                    0.0
                } else if pass > 0 {
                    // The last pass's answer is close: bracket the root around it first.
                    self.solve_axis_near(a, u, target[a], before[a])
                } else {
                    self.solve_axis(a, u, target[a])
                };
            }
            if (u[0] - before[0]).abs() + (u[1] - before[1]).abs() < 1e-7 {
                break;
            }
        }
        u
    }

    /// The demand on axis `a` of `u` whose force on that axis is `target` (N): the edge of
    /// `{x : force ≥ target}` for a positive target, of `{x : force < target}` for a
    /// negative one, to [`AXIS_TOLERANCE`] in demand.
    ///
    /// The axis force is monotone in its own demand, so the root is bracketed from the
    /// start; false position with the Illinois modification converges superlinearly on the
    /// smooth part of the thrust curve (about 10 evaluations where a bisection to the same
    /// width takes 40), and a bisection step whenever the bracket fails to halve over two
    /// steps keeps the worst case that of the bisection (the dead band's flat edge).
    fn solve_axis(&self, a: usize, mut u: [f64; 2], target: f64) -> f64 {
        let (lo, hi) = if target > 0.0 {
            (0.0, 1.0)
        } else {
            (-1.0, 0.0)
        };
        let mut g = |x: f64| {
            u[a] = x;
            self.force_n(u)[a] - target
        };
        // g(lo) < 0 ≤ g(hi) throughout, as a bisection keeps it: the end at full authority
        // is evaluated first and gives as much as there is when it cannot reach the target.
        let (g_lo, g_hi);
        if target > 0.0 {
            g_hi = g(hi);
            if g_hi <= 0.0 {
                return hi; // beyond full authority: as much as there is
            }
            g_lo = g(lo);
        } else {
            g_lo = g(lo);
            if g_lo >= 0.0 {
                return lo; // beyond full authority: as much as there is
            }
            g_hi = g(hi);
        }
        if g_lo >= 0.0 || g_hi < 0.0 {
            // The zero-demand end already reaches the target (the other axis's thrust
            // spills over onto this one): the edge is at zero demand on this axis, where a
            // bisection of the same tolerance ends.
            return if target > 0.0 {
                AXIS_TOLERANCE
            } else {
                -AXIS_TOLERANCE
            };
        }
        self.refine_axis(a, u, target, [lo, hi], [g_lo, g_hi])
    }

    /// As [`Self::solve_axis`], first within ±[`NEAR_BRACKET`] of `near` (the previous
    /// Gauss–Seidel pass's answer, which the coupling moves only a little): two
    /// evaluations bracket the root there and a few more settle it. Falls back to the
    /// whole half-range when the root is not in that bracket.
    fn solve_axis_near(&self, a: usize, mut u: [f64; 2], target: f64, near: f64) -> f64 {
        let (lim_lo, lim_hi) = if target > 0.0 {
            (0.0, 1.0)
        } else {
            (-1.0, 0.0)
        };
        let lo = (near - NEAR_BRACKET).max(lim_lo);
        let hi = (near + NEAR_BRACKET).min(lim_hi);
        // Only strictly inside the half-range: its ends are solve_axis's special cases.
        if lo > lim_lo && hi < lim_hi {
            u[a] = lo;
            let g_lo = self.force_n(u)[a] - target;
            u[a] = hi;
            let g_hi = self.force_n(u)[a] - target;
            if g_lo < 0.0 && g_hi >= 0.0 {
                return self.refine_axis(a, u, target, [lo, hi], [g_lo, g_hi]);
            }
        }
        self.solve_axis(a, u, target)
    }

    /// Illinois false position with bisection safeguard on `[lo, hi]`, where
    /// g(lo) < 0 ≤ g(hi) for g(x) = force on axis `a` at demand x − `target`.
    fn refine_axis(
        &self,
        a: usize,
        mut u: [f64; 2],
        target: f64,
        [mut lo, mut hi]: [f64; 2],
        [mut g_lo, mut g_hi]: [f64; 2],
    ) -> f64 {
        let mut g = |x: f64| {
            u[a] = x;
            self.force_n(u)[a] - target
        };
        // Which end false position kept last time (−1 lo, +1 hi), for Illinois' halving.
        let mut kept = 0i8;
        let mut width_before = [f64::INFINITY; 2];
        while hi - lo > AXIS_TOLERANCE {
            let width = hi - lo;
            let x = if width > 0.5 * width_before[1] || g_hi == g_lo {
                0.5 * (lo + hi)
            } else {
                // Strictly inside the bracket: g_lo < 0 ≤ g_hi.
                let t = hi - g_hi * (hi - lo) / (g_hi - g_lo);
                if t > lo && t < hi { t } else { 0.5 * (lo + hi) }
            };
            width_before = [width, width_before[0]];
            let gx = g(x);
            if gx < 0.0 {
                lo = x;
                g_lo = gx;
                if kept == 1 {
                    g_hi *= 0.5;
                }
                kept = 1;
            } else {
                hi = x;
                g_hi = gx;
                if kept == -1 {
                    g_lo *= 0.5;
                }
                kept = -1;
            }
        }
        // The end nearer zero force in the dead band would give nothing: take the end on
        // the far side of the target.
        if target > 0.0 { hi } else { lo }
    }

    /// The largest |τ| each axis can reach alone when the axis demand is limited to
    /// `u_limit` (the pilot gain through MANUAL_CONTROL, 1 through RC override).
    pub fn reachable_tau(&self, u_limit: f64) -> [f64; 2] {
        let l = u_limit.clamp(0.0, 1.0);
        if !self.compensating {
            return [l, l];
        }
        let t = |u: [f64; 2], a: usize| self.tau_of(u)[a].abs();
        [
            t([l, 0.0], 0).min(t([-l, 0.0], 0)),
            t([0.0, l], 1).min(t([0.0, -l], 1)),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vehicle_emu::autopilot::param_table::ParamTable;
    use vehicle_emu::autopilot::{Joystick, Sticks, norm_input};
    use vehicle_emu::model::mixer::output_to_pwm;

    fn vehicle() -> VehicleParams {
        vehicle_emu::model::params::load(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../params/vehicle/bluerov2.toml"),
        )
        .unwrap()
    }

    /// The emulator's whole chain for one MANUAL_CONTROL: ArduSub's stick scaling and
    /// truncation, `norm_input`, the mixer, PWM truncation and the T200 curve; returns the
    /// steady body force [surge, sway], N.
    fn emulated_force(v: &VehicleParams, u: [f64; 2], gain: f64) -> [f64; 2] {
        let (x, _) = crate::link::stick_from_tau(u[0], gain);
        let (y, _) = crate::link::stick_from_tau(u[1], gain);
        let params = ParamTable::new(1);
        let mut js = Joystick::new(&params);
        js.gain = gain;
        let (chans, _) = js.transform(Sticks::new(x, y, 500, 0, 0), 0, &params, &mut Vec::new());
        let demand = AxisDemand {
            forward: norm_input(chans[vehicle_emu::autopilot::ch::FORWARD]),
            lateral: norm_input(chans[vehicle_emu::autopilot::ch::LATERAL]),
            ..AxisDemand::default()
        };
        let mut f = [0.0; 2];
        for (o, t) in mix(&demand, &v.mixer).iter().zip(&v.thrusters) {
            let thrust = steady_thrust_n(output_to_pwm(*o) as f64, &v.t200);
            f[0] += thrust * t.direction[0];
            f[1] += thrust * t.direction[1];
        }
        f
    }

    #[test]
    fn round_trip_through_the_emulated_chain_gives_the_demanded_force() {
        // Every τ within τ_max = [0.3, 0.5] on a grid (both signs, combined axes), sent as
        // MANUAL_CONTROL at gain 1 and carried through the emulator's own stick scaling,
        // mixer and T200 model: the body force is τ × full authority within 1 % of full
        // authority (PWM is whole microseconds: about 0.65 N a microsecond at full thrust).
        let v = vehicle();
        let m = ActuatorModel::new(&v, true, 0.0);
        let full = m.full_force_n;
        assert!(full[0] > 100.0 && full[0] < 160.0, "{full:?}");
        let mut worst: f64 = 0.0;
        for i in -15..=15 {
            for j in -25..=25 {
                let tau = [0.02 * i as f64, 0.02 * j as f64];
                let u = m.command_for(tau);
                let f = emulated_force(&v, u, 1.0);
                for a in 0..2 {
                    let err = (f[a] - tau[a] * full[a]).abs() / full[a];
                    worst = worst.max(err);
                    assert!(err < 0.01, "tau {tau:?} u {u:?} axis {a}: force {f:?}");
                }
            }
        }
        assert!(worst > 0.0);
    }

    /// The Gauss–Seidel passes of `command_for` with the axis solved by a plain 48-step
    /// bisection: what `command_for` computed before its false-position solve.
    fn command_by_bisection(m: &ActuatorModel, tau: [f64; 2]) -> [f64; 2] {
        let target = [tau[0] * m.full_force_n[0], tau[1] * m.full_force_n[1]];
        let mut u = [0.0; 2];
        for _ in 0..12 {
            let before = u;
            for a in 0..2 {
                u[a] = if target[a] == 0.0 {
                    0.0
                } else {
                    let t = target[a];
                    let (mut lo, mut hi) = if t > 0.0 { (0.0, 1.0) } else { (-1.0, 0.0) };
                    let mut w = u;
                    w[a] = if t > 0.0 { hi } else { lo };
                    let f = m.force_n(w)[a];
                    if (t > 0.0 && f <= t) || (t < 0.0 && f >= t) {
                        w[a]
                    } else {
                        for _ in 0..48 {
                            w[a] = 0.5 * (lo + hi);
                            if m.force_n(w)[a] < t {
                                lo = w[a];
                            } else {
                                hi = w[a];
                            }
                        }
                        if t > 0.0 { hi } else { lo }
                    }
                };
            }
            if (u[0] - before[0]).abs() + (u[1] - before[1]).abs() < 1e-7 {
                break;
            }
        }
        u
    }

    #[test]
    fn the_axis_solve_finds_the_bisections_answer() {
        // Over the whole demand square (both signs, combined axes, beyond full authority,
        // the dead band's edge) and for a firmware-offset model: the same demand as the
        // bisection to within 1e-9 of full stick (0.4 nµs of PWM), and the same force.
        let v = vehicle();
        for m in [
            ActuatorModel::new(&v, true, 0.0),
            ActuatorModel::new(&v, true, 10.0),
        ] {
            let mut worst: f64 = 0.0;
            for i in -60..=60 {
                for j in -60..=60 {
                    let tau = [i as f64 / 50.0, j as f64 / 55.0 + 0.0013 * i as f64];
                    let fast = m.command_for(tau);
                    let slow = command_by_bisection(&m, tau);
                    for a in 0..2 {
                        let d = (fast[a] - slow[a]).abs();
                        worst = worst.max(d);
                        assert!(d < 1e-9, "tau {tau:?}: {fast:?} vs bisection {slow:?}");
                    }
                }
            }
            assert!(worst < 1e-9, "{worst}");
        }
    }

    #[test]
    fn small_demands_clear_the_dead_band_and_keep_their_sign() {
        // Without compensation, |τ| < 0.0625 gives no thrust at all; with it, the
        // smallest demands give a small force of the right sign.
        let v = vehicle();
        let m = ActuatorModel::new(&v, true, 0.0);
        let off = ActuatorModel::new(&v, false, 0.0);
        for &t in &[0.001, 0.01, 0.05, -0.001, -0.01, -0.05] {
            let f = emulated_force(&v, m.command_for([t, 0.0]), 1.0);
            assert!(f[0] * t > 0.0, "tau {t}: force {f:?}");
            assert!(f[0].abs() <= (t.abs() + 0.01) * m.full_force_n[0]);
            let f_off = emulated_force(&v, off.command_for([t, 0.0]), 1.0);
            assert_eq!(f_off[0], 0.0, "uncompensated tau {t} lies in the dead band");
        }
        assert_eq!(m.command_for([0.0, 0.0]), [0.0, 0.0]);
    }

    #[test]
    fn inverse_is_monotone_and_reaches_full_authority() {
        let v = vehicle();
        let m = ActuatorModel::new(&v, true, 0.0);
        let mut last = -2.0;
        for k in -100..=100 {
            let u = m.command_for([k as f64 / 100.0, 0.0])[0];
            assert!(u >= last, "not monotone at {k}");
            last = u;
        }
        assert!((m.command_for([1.0, 0.0])[0] - 1.0).abs() < 1e-9);
        assert!((m.command_for([-1.0, 0.0])[0] + 1.0).abs() < 1e-9);
        // Beyond full authority it saturates rather than inventing force.
        assert_eq!(m.command_for([1.7, 0.0])[0], 1.0);
    }

    #[test]
    fn reachable_tau_at_the_default_pilot_gain() {
        // At ArduSub's JS_GAIN_DEFAULT 0.5, full stick is u = 0.5: about 29 % of full
        // force with this curve; at gain 1, all of it.
        let v = vehicle();
        let m = ActuatorModel::new(&v, true, 0.0);
        let r = m.reachable_tau(0.5);
        assert!(r[0] > 0.25 && r[0] < 0.33, "{r:?}");
        let r1 = m.reachable_tau(1.0);
        assert!((r1[0] - 1.0).abs() < 0.15 && r1[0] <= 1.0 + 1e-9, "{r1:?}");
        let off = ActuatorModel::new(&v, false, 0.0);
        assert_eq!(off.command_for([0.3, -0.2]), [0.3, -0.2]);
    }

    #[test]
    fn a_firmware_offset_is_not_compensated_twice() {
        let v = vehicle();
        let full = ActuatorModel::new(&v, true, 0.0);
        let fw = ActuatorModel::new(&v, true, v.t200.dead_band_us);
        assert_eq!(fw.compensated_dead_band_us, 0.0);
        assert_eq!(full.compensated_dead_band_us, v.t200.dead_band_us);
        // The smallest demand: ours steps over the dead band, the firmware-aware one does
        // not (the firmware adds it).
        let a = full.command_for([0.001, 0.0])[0] * 400.0;
        let b = fw.command_for([0.001, 0.0])[0] * 400.0;
        assert!(a > v.t200.dead_band_us && b < 3.0, "{a} {b}");
    }
}
