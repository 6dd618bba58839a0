//! How long a vehicle takes to fly a path: the planner's time model for sorties and
//! fleets (issue 19).
//!
//! The companion's cruise guidance (companion `guidance`, `params/controller/ppc.toml`
//! `[guidance]`) moves its target along the path at `cruise_speed_mps`, accelerating and
//! braking at `cruise_accel_mps2`, and stops at every vertex that turns by more than
//! `corner_angle_deg` (a sweep's end, a bend of a transition around an island). Between
//! two stops `d` metres apart the target follows a trapezoidal speed profile:
//!
//! ```text
//! t(d) = d / v + v / a        when d ≥ v² / a   (cruise reached)
//! t(d) = 2 √(d / a)           otherwise         (triangle)
//! ```
//!
//! so each stop costs `v / a` (3 s at 0.3 m/s and 0.1 m/s²) over `d / v`, the per-turn
//! allowance, and a boustrophedon U-turn of one footprint (two corners, a 1 m hop) about
//! 6 s. This is the companion's own estimate (`estimate_mission_time`'s cruise profile);
//! flown missions took 4–6 % longer than `path / speed` for that reason (README, the
//! left/right/fig5 table). Waits for the vehicle (funnel margins) are not modelled.
//!
//! For cutting a tour into sorties the time must add up over pieces, so [`TimeModel::
//! leg_s`] times each leg (sweep or transition) as if the vehicle stopped at both its
//! ends: exact where a leg meets its neighbour at a corner (sweep ends almost always),
//! and an upper bound otherwise (a stop never makes a stretch faster).

use crate::types::Point;

pub use crate::types::TimeModel;

fn dist(a: Point, b: Point) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

impl TimeModel {
    /// Rest-to-rest time of a straight stretch of `d` metres.
    pub fn stretch_s(&self, d: f64) -> f64 {
        let (v, a) = (self.speed_mps, self.accel_mps2);
        let d = d.max(0.0);
        if d >= v * v / a {
            d / v + v / a
        } else {
            2.0 * (d / a).sqrt()
        }
    }

    /// Time of a polyline flown from rest to rest, stopping at its corners.
    pub fn path_s(&self, path: &[Point]) -> f64 {
        let pts: Vec<Point> = {
            let mut v: Vec<Point> = Vec::with_capacity(path.len());
            for &p in path {
                if v.last().is_none_or(|&q| dist(q, p) > 1e-9) {
                    v.push(p);
                }
            }
            v
        };
        if pts.len() < 2 {
            return 0.0;
        }
        let cos_lim = self.corner_angle_deg.to_radians().cos();
        let mut t = 0.0;
        let mut run = 0.0;
        for k in 1..pts.len() {
            run += dist(pts[k - 1], pts[k]);
            let corner = k + 1 < pts.len() && {
                let (a, b, c) = (pts[k - 1], pts[k], pts[k + 1]);
                let (u, w) = (b - a, c - b);
                (u.x * w.x + u.y * w.y) / (u.x.hypot(u.y) * w.x.hypot(w.y)) < cos_lim
            };
            if corner || k + 1 == pts.len() {
                t += self.stretch_s(run);
                run = 0.0;
            }
        }
        t
    }

    /// Time of one leg of a plan, stopping at both its ends (see the module doc).
    pub fn leg_s(&self, path: &[[f64; 2]]) -> f64 {
        let pts: Vec<Point> = path.iter().map(|p| Point { x: p[0], y: p[1] }).collect();
        self.path_s(&pts)
    }

    /// Positions along `path` at times `0, dt, 2 dt, …` up to the end ([`Self::path_s`]'s
    /// profile: rest to rest between corners), the last sample at the end point. For
    /// timing vehicles against each other (a fleet's separation).
    pub fn sample(&self, path: &[Point], dt: f64) -> Vec<Point> {
        let mut pts: Vec<Point> = Vec::with_capacity(path.len());
        for &p in path {
            if pts.last().is_none_or(|&q| dist(q, p) > 1e-9) {
                pts.push(p);
            }
        }
        match pts.len() {
            0 => return Vec::new(),
            1 => return vec![pts[0]],
            _ => {}
        }
        let cos_lim = self.corner_angle_deg.to_radians().cos();
        // Stretches between stops: (first vertex, last vertex).
        let mut stops = vec![0usize];
        for k in 1..pts.len() - 1 {
            let (u, w) = (pts[k] - pts[k - 1], pts[k + 1] - pts[k]);
            if (u.x * w.x + u.y * w.y) / (u.x.hypot(u.y) * w.x.hypot(w.y)) < cos_lim {
                stops.push(k);
            }
        }
        stops.push(pts.len() - 1);
        let (v, a) = (self.speed_mps, self.accel_mps2);
        let mut out = Vec::new();
        let mut t0 = 0.0; // start time of the current stretch
        let mut next = 0.0; // next sample time
        for w in stops.windows(2) {
            let (i, j) = (w[0], w[1]);
            let seg: Vec<f64> = (i..j).map(|k| dist(pts[k], pts[k + 1])).collect();
            let d: f64 = seg.iter().sum();
            let dur = self.stretch_s(d);
            // Distance covered after τ seconds of this stretch.
            let (ramp_t, peak) = if d >= v * v / a {
                (v / a, v)
            } else {
                ((d / a).sqrt(), (a * d).sqrt())
            };
            let s_at = |tau: f64| -> f64 {
                if tau <= ramp_t {
                    0.5 * a * tau * tau
                } else if tau <= dur - ramp_t {
                    0.5 * a * ramp_t * ramp_t + peak * (tau - ramp_t)
                } else {
                    let r = (dur - tau).max(0.0);
                    d - 0.5 * a * r * r
                }
            };
            while next <= t0 + dur {
                let s = s_at(next - t0).clamp(0.0, d);
                // Walk the stretch's segments to arc length s.
                let mut acc = 0.0;
                let mut p = pts[j];
                for (k, &l) in seg.iter().enumerate() {
                    if acc + l >= s {
                        let f = if l > 0.0 { (s - acc) / l } else { 0.0 };
                        let (q0, q1) = (pts[i + k], pts[i + k + 1]);
                        p = q0 + (q1 - q0) * f;
                        break;
                    }
                    acc += l;
                }
                out.push(p);
                next += dt;
            }
            t0 += dur;
        }
        if out.last() != Some(&pts[pts.len() - 1]) {
            out.push(pts[pts.len() - 1]);
        }
        out
    }

    /// Checks the parameters; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |v: f64| v.is_finite() && v > 0.0;
        if !pos(self.speed_mps) {
            return Err(format!(
                "speed_mps must be a positive speed in m/s, got {}",
                self.speed_mps
            ));
        }
        if !pos(self.accel_mps2) {
            return Err(format!(
                "accel_mps2 must be a positive acceleration in m/s², got {}",
                self.accel_mps2
            ));
        }
        if !(0.0..=180.0).contains(&self.corner_angle_deg) {
            return Err(format!(
                "corner_angle_deg must lie in [0, 180] degrees, got {}",
                self.corner_angle_deg
            ));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(x: f64, y: f64) -> Point {
        Point { x, y }
    }

    #[test]
    fn stretches_follow_the_trapezoid_and_the_triangle() {
        let m = TimeModel::default();
        // 0.9 m ramp distance: 10 m takes 10/0.3 + 3 s.
        assert!((m.stretch_s(10.0) - (10.0 / 0.3 + 3.0)).abs() < 1e-12);
        // 0.4 m never reaches cruise: 2·√(0.4/0.1) = 4 s.
        assert!((m.stretch_s(0.4) - 4.0).abs() < 1e-12);
        // Continuous at the ramp distance.
        let d = 0.3 * 0.3 / 0.1;
        assert!((m.stretch_s(d) - 2.0 * (d / 0.1f64).sqrt()).abs() < 1e-12);
        assert_eq!(m.stretch_s(0.0), 0.0);
    }

    #[test]
    fn corners_stop_and_gentle_bends_do_not() {
        let m = TimeModel::default();
        // A U of two 10 m sweeps 1 m apart: stops at both corners.
        let u = [p(0., 0.), p(10., 0.), p(10., 1.), p(0., 1.)];
        let want = 2.0 * m.stretch_s(10.0) + m.stretch_s(1.0);
        assert!((m.path_s(&u) - want).abs() < 1e-12);
        // A 10° bend is no corner: one stretch of 20 m.
        let (s, c) = 10f64.to_radians().sin_cos();
        let bend = [p(0., 0.), p(10., 0.), p(10. + 10. * c, 10. * s)];
        assert!((m.path_s(&bend) - m.stretch_s(20.0)).abs() < 1e-9);
        // Repeated points are ignored; a single point takes no time.
        assert_eq!(m.path_s(&[p(1., 1.), p(1., 1.)]), 0.0);
        // Splitting a path at a corner changes nothing; at a straight point it adds time.
        let a = m.leg_s(&[[0., 0.], [10., 0.]]) + m.leg_s(&[[10., 0.], [10., 1.], [0., 1.]]);
        assert!((a - want).abs() < 1e-12);
        let split = m.leg_s(&[[0., 0.], [5., 0.]]) + m.leg_s(&[[5., 0.], [10., 0.]]);
        assert!(split > m.stretch_s(10.0));
    }

    #[test]
    fn samples_follow_the_profile_and_end_at_the_end() {
        let m = TimeModel::default();
        let path = [p(0., 0.), p(10., 0.), p(10., 1.)];
        let dt = 0.5;
        let s = m.sample(&path, dt);
        let total = m.path_s(&path);
        // One sample per dt, plus the end point.
        assert_eq!(s.len(), (total / dt).floor() as usize + 2);
        assert_eq!(s[0], p(0., 0.));
        assert_eq!(*s.last().unwrap(), p(10., 1.));
        // Never faster than cruise, and at rest at the corner.
        for w in s.windows(2) {
            assert!(dist(w[0], w[1]) <= 0.3 * dt + 1e-9);
        }
        let k = (m.stretch_s(10.0) / dt).round() as usize;
        assert!(dist(s[k], p(10., 0.)) < 0.01, "{:?}", s[k]);
        // Half way along the first stretch at half its time (symmetric profile).
        let mid = s[(m.stretch_s(10.0) / 2.0 / dt).round() as usize];
        assert!((mid.x - 5.0).abs() < 0.3 * dt, "{mid:?}");
    }

    #[test]
    fn bad_parameters_are_named() {
        let bad = TimeModel {
            speed_mps: 0.0,
            ..TimeModel::default()
        };
        assert!(bad.validate().unwrap_err().contains("speed_mps"));
        let bad = TimeModel {
            corner_angle_deg: 200.0,
            ..TimeModel::default()
        };
        assert!(bad.validate().unwrap_err().contains("corner_angle_deg"));
        assert!(TimeModel::default().validate().is_ok());
    }
}
