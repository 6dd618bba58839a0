//! Straight-line waypoint navigation as ArduSub drives ArduPilot's `AC_WPNav`: a position, velocity
//! and acceleration target moved along the leg from origin to destination by a jerk-limited speed
//! profile, slowed when the vehicle falls behind it, for the position controller to follow.
//!
//! What ArduSub does with `AC_WPNav` (read in `ArduSub/mode_auto.cpp`, `commands_logic.cpp`,
//! `libraries/AC_WPNav/AC_WPNav.cpp`, `AP_Math/SCurve.cpp`):
//! - every NAV_WAYPOINT is `set_wp_destination` from the previous destination; ArduSub never calls
//!   `set_wp_destination_next`, so the S-curve of a leg has no next leg to blend into: the target
//!   comes to rest at each waypoint and the "corner" is whatever the vehicle's lag behind the
//!   target cuts (no S-curve corner blending, unlike Copter);
//! - a waypoint without delay is a "fast" waypoint (`set_fast_waypoint(true)`): the leg is done when
//!   the target has arrived, without the WPNAV_RADIUS check; with a delay (param1), the vehicle
//!   must also be within WPNAV_RADIUS of the destination (`advance_wp_target_along_track`);
//! - the leg's speed is WPNAV_SPEED horizontally, WPNAV_SPEED_UP / _DN vertically, whichever
//!   binds along the leg's direction; acceleration WPNAV_ACCEL / WPNAV_ACCEL_Z, jerk WPNAV_JERK;
//! - `_track_scalar_dt`: the profile's time runs at `0.05 + (v_along − PSC_POSXY_P·e_along) /
//!   |v_target|` (0..1) of real time when the vehicle lags, filtered with a time constant of
//!   WPNAV_ACCEL / WPNAV_JERK, so the target does not run away from a slow vehicle.
//!
//! The simplification: `SCurve` shapes jerk as raised-cosine pulses limited by a snap derived from
//! the attitude controller; here jerk is piecewise constant (the classic 7-segment profile) at
//! WPNAV_JERK. Peak speed, acceleration and distances are those of the S-curve; the profile's
//! corners in acceleration are sharper, and each acceleration phase a little shorter (at 0.3 m/s:
//! 1.1 s against SCurve's ~1.4 s).

use crate::autopilot::param_table::{P, ParamTable};
use nalgebra::Vector3;

/// `WPNAV_WP_SPEED_MIN`: the slowest WPNAV_SPEED honoured, m/s.
pub const SPEED_MIN_MPS: f64 = 0.20;
/// `WPNAV_WP_RADIUS_MIN`, m.
pub const RADIUS_MIN_M: f64 = 0.05;

/// The WPNAV_* parameters in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WpNavParams {
    /// WPNAV_SPEED, m/s (at least [`SPEED_MIN_MPS`]).
    pub speed_mps: f64,
    /// WPNAV_SPEED_UP, m/s.
    pub speed_up_mps: f64,
    /// WPNAV_SPEED_DN, m/s.
    pub speed_dn_mps: f64,
    /// WPNAV_ACCEL, m/s².
    pub accel_mpss: f64,
    /// WPNAV_ACCEL_Z, m/s².
    pub accel_z_mpss: f64,
    /// WPNAV_JERK, m/s³.
    pub jerk_mpsss: f64,
    /// WPNAV_RADIUS, m (at least [`RADIUS_MIN_M`]).
    pub radius_m: f64,
    /// PSC_POSXY_P, 1/s (the track scaler uses it).
    pub pos_xy_p: f64,
}

impl WpNavParams {
    /// From the parameter table, with `wp_and_spline_init`'s floors.
    pub fn from_table(t: &ParamTable) -> Self {
        let cm = |p: P| t.get(p) as f64 / 100.0;
        let accel = cm(P::WpnavAccel).max(0.5);
        let jerk = t.get(P::WpnavJerk) as f64;
        WpNavParams {
            speed_mps: cm(P::WpnavSpeed).max(SPEED_MIN_MPS),
            speed_up_mps: cm(P::WpnavSpeedUp).max(0.1),
            speed_dn_mps: cm(P::WpnavSpeedDn).max(0.1),
            accel_mpss: accel,
            accel_z_mpss: cm(P::WpnavAccelZ).max(0.5),
            // "if (!is_positive(_wp_jerk)) _wp_jerk.set(get_wp_acceleration())"
            jerk_mpsss: if jerk > 0.0 { jerk } else { accel },
            radius_m: cm(P::WpnavRadius).max(RADIUS_MIN_M),
            pos_xy_p: t.get(P::PscPosxyP) as f64,
        }
    }
}

/// A jerk-limited rest-to-rest speed profile along a leg: seven segments of constant jerk
/// (+j, 0, −j, cruise, −j, 0, +j).
#[derive(Debug, Clone, PartialEq)]
pub struct Profile {
    /// (duration s, jerk m/s³) of each segment.
    segments: [(f64, f64); 7],
    length_m: f64,
}

/// Time and distance to accelerate from rest to `v` with acceleration `a` and jerk `j`.
fn accel_phase(v: f64, a: f64, j: f64) -> (f64, f64, f64) {
    // (jerk time, constant-acceleration time, distance)
    if v >= a * a / j {
        let tj = a / j;
        let ta = (v - a * a / j) / a;
        (tj, ta, v * (2.0 * tj + ta) / 2.0)
    } else {
        let tj = (v / j).sqrt();
        (tj, 0.0, v * tj)
    }
}

impl Profile {
    /// A profile over `length_m` at most `v_max`, `a_max`, `j_max` (all > 0). A leg too short to
    /// reach `v_max` peaks at the speed whose acceleration and braking just fill it.
    pub fn new(length_m: f64, v_max: f64, a_max: f64, j_max: f64) -> Profile {
        let length_m = length_m.max(0.0);
        if length_m == 0.0 {
            return Profile {
                segments: [(0.0, 0.0); 7],
                length_m,
            };
        }
        let mut v = v_max;
        if 2.0 * accel_phase(v, a_max, j_max).2 > length_m {
            // Bisect the peak speed: the distance of accelerating and braking grows with it.
            let (mut lo, mut hi) = (0.0, v_max);
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if 2.0 * accel_phase(mid, a_max, j_max).2 > length_m {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            v = lo;
        }
        let (tj, ta, d) = accel_phase(v, a_max, j_max);
        let a_peak = (j_max * tj).min(a_max);
        let j = a_peak / tj.max(1e-12);
        let cruise = if v > 0.0 {
            ((length_m - 2.0 * d) / v).max(0.0)
        } else {
            0.0
        };
        Profile {
            segments: [
                (tj, j),
                (ta, 0.0),
                (tj, -j),
                (cruise, 0.0),
                (tj, -j),
                (ta, 0.0),
                (tj, j),
            ],
            length_m,
        }
    }

    /// Total duration, s.
    pub fn duration_s(&self) -> f64 {
        self.segments.iter().map(|s| s.0).sum()
    }

    /// Leg length, m.
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// (distance m, speed m/s, acceleration m/s²) along the leg at time `t_s` (clamped).
    pub fn at(&self, t_s: f64) -> (f64, f64, f64) {
        let (mut s, mut v, mut a) = (0.0, 0.0, 0.0);
        let mut left = t_s.max(0.0);
        for &(dur, j) in &self.segments {
            let dt = left.min(dur);
            s += v * dt + a * dt * dt / 2.0 + j * dt * dt * dt / 6.0;
            v += a * dt + j * dt * dt / 2.0;
            a += j * dt;
            left -= dt;
            if left <= 0.0 {
                break;
            }
        }
        if t_s >= self.duration_s() {
            return (self.length_m, 0.0, 0.0);
        }
        (s.min(self.length_m), v.max(0.0), a)
    }
}

/// What the position controller follows: NED position, velocity and acceleration.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Target {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    pub accel_ned_mpss: Vector3<f64>,
}

/// The waypoint navigator: one leg at a time.
#[derive(Debug, Clone)]
pub struct WpNav {
    pub params: WpNavParams,
    origin: Vector3<f64>,
    destination: Vector3<f64>,
    profile: Profile,
    /// Profile time elapsed, s.
    t_s: f64,
    /// `_track_scalar_dt`.
    track_scaler: f64,
    fast: bool,
    reached: bool,
    last: Target,
}

impl WpNav {
    /// `wp_and_spline_init`: origin and destination at `stopping_point`, reached.
    pub fn new(params: WpNavParams, stopping_point: Vector3<f64>) -> Self {
        WpNav {
            params,
            origin: stopping_point,
            destination: stopping_point,
            profile: Profile::new(0.0, 1.0, 1.0, 1.0),
            t_s: 0.0,
            track_scaler: 1.0,
            fast: false,
            reached: true,
            last: Target {
                pos_ned_m: stopping_point,
                ..Default::default()
            },
        }
    }

    /// ArduPilot's stopping point: where the vehicle at `pos` with `vel` comes to rest braking at
    /// the position controller's gain and WPNAV_ACCEL (`get_stopping_point_xy/z`).
    pub fn stopping_point(
        params: &WpNavParams,
        pos: Vector3<f64>,
        vel: Vector3<f64>,
    ) -> Vector3<f64> {
        let k = params.pos_xy_p.max(1e-3);
        let a = params.accel_mpss;
        let stop = |v: f64| {
            // stopping_distance: linear inside a/k of speed, then the braking parabola.
            let speed = v.abs();
            let d = if speed < a / k {
                speed / k
            } else {
                a / (2.0 * k * k) + speed * speed / (2.0 * a)
            };
            d * v.signum()
        };
        Vector3::new(pos.x + stop(vel.x), pos.y + stop(vel.y), pos.z)
    }

    /// `set_wp_destination`: a new leg from the previous destination to `destination` (NED m).
    /// `fast`: a waypoint without delay, done when the target arrives.
    pub fn set_destination(&mut self, destination: Vector3<f64>, fast: bool) {
        self.origin = self.destination;
        self.destination = destination;
        let d = destination - self.origin;
        let len = d.norm();
        let p = &self.params;
        let (v, a) = if len > 0.0 {
            let u = d / len;
            let h = (u.x * u.x + u.y * u.y).sqrt();
            let vz = if u.z < 0.0 {
                p.speed_up_mps
            } else {
                p.speed_dn_mps
            };
            // SCurve's kinematic_limit: the axis that binds first along the direction.
            let lim = |xy: f64, z: f64| {
                let mut l = f64::INFINITY;
                if h > 1e-9 {
                    l = l.min(xy / h);
                }
                if u.z.abs() > 1e-9 {
                    l = l.min(z / u.z.abs());
                }
                l
            };
            (lim(p.speed_mps, vz), lim(p.accel_mpss, p.accel_z_mpss))
        } else {
            (p.speed_mps, p.accel_mpss)
        };
        self.profile = Profile::new(len, v, a, p.jerk_mpsss);
        self.t_s = 0.0;
        self.fast = fast;
        self.reached = false;
    }

    pub fn origin(&self) -> Vector3<f64> {
        self.origin
    }

    pub fn destination(&self) -> Vector3<f64> {
        self.destination
    }

    /// Whether the leg's waypoint is "fast" (no delay: done when the target arrives).
    pub fn is_fast(&self) -> bool {
        self.fast
    }

    /// `reached_wp_destination`.
    pub fn reached(&self) -> bool {
        self.reached
    }

    /// The last target handed out.
    pub fn target(&self) -> Target {
        self.last
    }

    /// `advance_wp_target_along_track` for `dt_s`, seen from the navigation estimate `pos`/`vel`.
    pub fn update(&mut self, pos: Vector3<f64>, vel: Vector3<f64>, dt_s: f64) -> Target {
        let p = self.params;
        let v_target = self.last.vel_ned_mps;
        let mut scaler = 1.0;
        if v_target.norm_squared() > 0.0 {
            let dir = v_target.normalize();
            let err_along = (self.last.pos_ned_m - pos).dot(&dir);
            let vel_along = vel.dot(&dir);
            scaler =
                (0.05 + (vel_along - p.pos_xy_p * err_along) / v_target.norm()).clamp(0.0, 1.0);
        }
        let tc = (p.accel_mpss / p.jerk_mpsss).max(1e-3);
        self.track_scaler += (scaler - self.track_scaler) * (dt_s / tc).min(1.0);
        self.t_s += self.track_scaler * dt_s;
        let (s, v, a) = self.profile.at(self.t_s);
        let d = self.destination - self.origin;
        let u = if d.norm() > 0.0 {
            d / d.norm()
        } else {
            Vector3::zeros()
        };
        self.last = Target {
            pos_ned_m: self.origin + u * s,
            vel_ned_mps: u * v,
            accel_ned_mpss: u * a,
        };
        if !self.reached && self.t_s >= self.profile.duration_s() {
            self.reached = self.fast || (pos - self.destination).norm() <= p.radius_m;
        }
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn profile_is_rest_to_rest_within_its_limits() {
        for &(len, v, a, j) in &[
            (10.0, 0.3, 2.5, 1.0),
            (0.1, 0.3, 2.5, 1.0),
            (50.0, 1.0, 0.5, 1.0),
            (1.0, 2.0, 1.0, 5.0),
        ] {
            let p = Profile::new(len, v, a, j);
            let n = 20_000;
            let t_end = p.duration_s();
            let mut prev = (0.0, 0.0, 0.0);
            for k in 0..=n {
                let t = t_end * k as f64 / n as f64;
                let (s, sv, sa) = p.at(t);
                assert!(sv <= v + 1e-9, "speed {sv} > {v} on ({len},{v},{a},{j})");
                assert!(sa.abs() <= a + 1e-9, "accel {sa} > {a}");
                assert!(s + 1e-12 >= prev.0, "distance never goes back");
                if k > 0 {
                    let jerk = (sa - prev.2) / (t_end / n as f64);
                    assert!(jerk.abs() <= j * 1.001 + 1e-6, "jerk {jerk} > {j}");
                }
                prev = (s, sv, sa);
            }
            let (s, sv, _) = p.at(t_end);
            assert!((s - len).abs() < 1e-6, "ends at {s}, not {len}");
            assert_eq!(sv, 0.0);
        }
        // A long leg cruises at the speed limit: 10 m at 0.3 m/s, 1.1 s of acceleration.
        let p = Profile::new(10.0, 0.3, 2.5, 1.0);
        assert!((p.at(p.duration_s() / 2.0).1 - 0.3).abs() < 1e-9);
        let accel_s = 2.0 * (0.3f64 / 1.0).sqrt();
        assert!(
            (p.duration_s() - (10.0 / 0.3 + accel_s)).abs() < 1e-6,
            "{}",
            p.duration_s()
        );
    }

    fn params() -> WpNavParams {
        WpNavParams::from_table(&ParamTable::new(1))
    }

    #[test]
    fn defaults_are_ardusubs() {
        let p = params();
        assert_eq!(p.speed_mps, 10.0);
        assert_eq!(p.radius_m, 2.0);
        assert_eq!(p.speed_up_mps, 2.5);
        assert_eq!(p.speed_dn_mps, 1.5);
        assert_eq!(p.accel_mpss, 2.5);
        assert_eq!(p.accel_z_mpss, 1.0);
        assert_eq!(p.jerk_mpsss, 1.0);
        assert_eq!(p.pos_xy_p, 1.0);
    }

    #[test]
    fn a_vertical_leg_is_limited_by_the_descent_speed() {
        let mut nav = WpNav::new(params(), Vector3::zeros());
        nav.set_destination(Vector3::new(0.0, 0.0, 30.0), true);
        let mut max_v: f64 = 0.0;
        // The vehicle follows the target exactly.
        for _ in 0..40_000 {
            let t = nav.target();
            let t = nav.update(t.pos_ned_m, t.vel_ned_mps, 0.01);
            max_v = max_v.max(t.vel_ned_mps.z);
        }
        assert!(nav.reached());
        assert!((max_v - 1.5).abs() < 1e-6, "{max_v}");
    }

    #[test]
    fn a_lagging_vehicle_slows_the_target_and_a_delayed_waypoint_needs_the_radius() {
        let mut nav = WpNav::new(params(), Vector3::zeros());
        nav.set_destination(Vector3::new(20.0, 0.0, 0.0), false);
        // The vehicle does not move: the target stalls short of running away.
        for _ in 0..10_000 {
            nav.update(Vector3::zeros(), Vector3::zeros(), 0.01);
        }
        assert!(
            nav.target().pos_ned_m.x < 5.0,
            "{}",
            nav.target().pos_ned_m.x
        );
        assert!(!nav.reached());
        // Following it, the target arrives; a non-fast waypoint is reached only within the radius.
        let mut pos = Vector3::zeros();
        for _ in 0..100_000 {
            let t = nav.target();
            pos = t.pos_ned_m;
            nav.update(pos, t.vel_ned_mps, 0.01);
            if nav.reached() {
                break;
            }
        }
        assert!(nav.reached());
        assert!((pos - Vector3::new(20.0, 0.0, 0.0)).norm() <= 2.0);
    }
}
