//! The answer to SITL: one JSON object a frame, as `JSON::recv_fdm` / `parse_sensors` read it.
//!
//! ```text
//! \n{"timestamp":T,"imu":{"gyro":[p,q,r],"accel_body":[fx,fy,fz]},"position":[n,e,d],
//!   "velocity":[vn,ve,vd],"quaternion":[w,x,y,z],"rng_1":R}\n
//! ```
//!
//! Conventions, checked against `libraries/SITL/SIM_JSON.cpp` and the examples in
//! `libraries/SITL/examples/JSON/`:
//! - `timestamp`: absolute physics time, s (SITL advances its clock by the difference and
//!   says "Detected physics reset" when it goes back).
//! - `imu.gyro`: body rates (p, q, r) in FRD, rad/s.
//! - `imu.accel_body`: specific force in body FRD, m/s², what an accelerometer measures:
//!   R_nb^T (a_ned − g_ned) with g_ned = (0, 0, +g). At rest it reads (0, 0, −g): the
//!   pybullet example computes `accel.z -= GRAVITY_MSS` in NED then rotates into the body,
//!   as SITL's own models report −g on z on the ground.
//! - `position`: NED from the origin, m (down = depth below the surface at z = 0, as SITL's
//!   `SIM_Submarine` uses `position.z` for the depth); `velocity`: NED, m/s.
//! - `quaternion`: body → NED, [q1, q2, q3, q4] = [w, x, y, z] (ArduPilot's `Quaternion`,
//!   whose `rotation_matrix` is body to earth). SITL prefers it to `attitude` when both come.
//! - `rng_1`: distance from the rangefinder to the floor along the body's z axis, m.
//!
//! The line starts and ends with `\n`: SITL turns newlines into NULs and parses the text
//! between the last two, so a line that is not preceded by one is read only when the next
//! datagram arrives (the readme: "it should be preceded by and terminated with" a newline;
//! the newer field parser ignores the empty line). `parse_sensors` finds each key with
//! `strstr` and reads the value right after `"key":`, with `sscanf("[%f, %f, %f]")` for
//! arrays: the JSON must be compact (no space after a colon), which serde_json's writer is.

use nalgebra::{UnitQuaternion, Vector3};
use serde::Serialize;

use crate::model::physics::VehicleState;

/// A rangefinder beam that never meets the floor (the vehicle on its side) reads this, m:
/// finite, and beyond any rangefinder's maximum, so SITL's driver reports out of range.
pub const RANGEFINDER_NO_ECHO_M: f64 = 1000.0;

/// The IMU's two vectors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Imu {
    /// Body rates p, q, r (FRD), rad/s.
    #[serde(rename = "gyro")]
    pub gyro_radps: [f64; 3],
    /// Specific force in body FRD, m/s² ((0, 0, −g) at rest).
    #[serde(rename = "accel_body")]
    pub accel_body_mps2: [f64; 3],
}

/// One answer to SITL.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SensorAnswer {
    /// Absolute physics time, s.
    #[serde(rename = "timestamp")]
    pub timestamp_s: f64,
    pub imu: Imu,
    /// NED from the origin, m.
    #[serde(rename = "position")]
    pub position_ned_m: [f64; 3],
    /// NED, m/s.
    #[serde(rename = "velocity")]
    pub velocity_ned_mps: [f64; 3],
    /// Body → NED as [w, x, y, z].
    pub quaternion: [f64; 4],
    /// Down rangefinder, m.
    #[serde(rename = "rng_1", skip_serializing_if = "Option::is_none")]
    pub rng_1_m: Option<f64>,
}

/// Specific force in the body frame for an inertial acceleration `accel_ned_mps2` of the IMU
/// (at the body origin) and attitude `att` (body → NED): R^T (a − g), g = (0, 0, +gravity).
pub fn specific_force_body(
    att: &UnitQuaternion<f64>,
    accel_ned_mps2: &Vector3<f64>,
    gravity_mps2: f64,
) -> Vector3<f64> {
    att.inverse_transform_vector(&(accel_ned_mps2 - Vector3::new(0.0, 0.0, gravity_mps2)))
}

/// Distance along the body z axis from a sensor at `sensor_body_m` to a flat floor at earth
/// z = `floor_z_m`; [`RANGEFINDER_NO_ECHO_M`] when the beam points level or up, or the
/// floor is beyond it; 0 when the sensor is at or below the floor.
pub fn rangefinder_range_m(s: &VehicleState, sensor_body_m: &Vector3<f64>, floor_z_m: f64) -> f64 {
    let sensor_ned = s.pos_ned_m + s.att * sensor_body_m;
    let beam_ned = s.att * Vector3::z();
    let height = floor_z_m - sensor_ned.z;
    if height <= 0.0 {
        return 0.0;
    }
    if beam_ned.z <= 1e-6 {
        return RANGEFINDER_NO_ECHO_M;
    }
    (height / beam_ned.z).min(RANGEFINDER_NO_ECHO_M)
}

impl SensorAnswer {
    /// The answer for the state `after` a frame of `dt_s` that began at `before`: the
    /// acceleration is the frame's mean, (v_after − v_before) / dt in NED, which is what an
    /// IMU's delta-velocity over the frame gives and keeps a contact with the floor in it.
    pub fn after_frame(
        timestamp_s: f64,
        before: &VehicleState,
        after: &VehicleState,
        dt_s: f64,
        gravity_mps2: f64,
        rng_1_m: Option<f64>,
    ) -> Self {
        let v0 = before.vel_ned_mps();
        let v1 = after.vel_ned_mps();
        let a_ned = (v1 - v0) / dt_s;
        Self::with_accel(timestamp_s, after, &a_ned, gravity_mps2, rng_1_m)
    }

    /// The answer for a state with a known inertial acceleration (NED, m/s²).
    pub fn with_accel(
        timestamp_s: f64,
        s: &VehicleState,
        accel_ned_mps2: &Vector3<f64>,
        gravity_mps2: f64,
        rng_1_m: Option<f64>,
    ) -> Self {
        let f = specific_force_body(&s.att, accel_ned_mps2, gravity_mps2);
        let w = s.rate_body_rps();
        let v = s.vel_ned_mps();
        let q = s.att.quaternion();
        let p = s.pos_ned_m;
        SensorAnswer {
            timestamp_s,
            imu: Imu {
                gyro_radps: [w.x, w.y, w.z],
                accel_body_mps2: [f.x, f.y, f.z],
            },
            position_ned_m: [p.x, p.y, p.z],
            velocity_ned_mps: [v.x, v.y, v.z],
            quaternion: [q.w, q.i, q.j, q.k],
            rng_1_m,
        }
    }

    /// Whether every number is finite (serde_json would write a NaN as `null`, which SITL's
    /// `sscanf` cannot read).
    pub fn is_finite(&self) -> bool {
        let all = |v: &[f64]| v.iter().all(|x| x.is_finite());
        self.timestamp_s.is_finite()
            && all(&self.imu.gyro_radps)
            && all(&self.imu.accel_body_mps2)
            && all(&self.position_ned_m)
            && all(&self.velocity_ned_mps)
            && all(&self.quaternion)
            && self.rng_1_m.is_none_or(f64::is_finite)
    }

    /// Replaces `buf` with the datagram: `\n`, the compact JSON object, `\n`.
    pub fn write_datagram(&self, buf: &mut Vec<u8>) {
        buf.clear();
        buf.push(b'\n');
        // Writing plain numbers, arrays and objects into a Vec cannot fail.
        serde_json::to_writer(&mut *buf, self).expect("JSON of finite numbers into a Vec");
        buf.push(b'\n');
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
        a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
    }

    #[test]
    fn at_rest_level_the_accelerometer_reads_minus_g_on_body_z() {
        let s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 3.0), 0.0);
        let a = SensorAnswer::after_frame(0.0025, &s, &s, 0.0025, G, None);
        assert_eq!(a.imu.accel_body_mps2, [0.0, 0.0, -G]);
        assert_eq!(a.imu.gyro_radps, [0.0, 0.0, 0.0]);
        // Any heading: gravity stays on body z.
        let s = VehicleState::at_rest(Vector3::zeros(), 2.0);
        let f = specific_force_body(&s.att, &Vector3::zeros(), G);
        assert!(close(f.as_slice(), &[0.0, 0.0, -G], 1e-12), "{f}");
    }

    #[test]
    fn gravity_moves_to_body_x_when_pitched_nose_up() {
        // Nose up 90°: body x points up, so the accelerometer's x reads +g (it is pushed up
        // along its own x axis, as a level one is pushed up along −z).
        let mut s = VehicleState {
            att: UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0),
            ..Default::default()
        };
        let f = specific_force_body(&s.att, &Vector3::zeros(), G);
        assert!(close(f.as_slice(), &[G, 0.0, 0.0], 1e-9), "{f}");
        // Rolled right 90°: body y points down, reads −g.
        s.att = UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        let f = specific_force_body(&s.att, &Vector3::zeros(), G);
        assert!(close(f.as_slice(), &[0.0, -G, 0.0], 1e-9), "{f}");
    }

    #[test]
    fn a_surge_acceleration_reads_forward_in_the_body_at_any_heading() {
        // Heading east, accelerating east at 0.5 m/s²: body x reads +0.5.
        let s = VehicleState::at_rest(Vector3::zeros(), std::f64::consts::FRAC_PI_2);
        let a = SensorAnswer::with_accel(1.0, &s, &Vector3::new(0.0, 0.5, 0.0), G, None);
        assert!(
            close(&a.imu.accel_body_mps2, &[0.5, 0.0, -G], 1e-12),
            "{:?}",
            a.imu.accel_body_mps2
        );
    }

    #[test]
    fn the_quaternion_is_w_first_and_body_to_ned() {
        let yaw: f64 = 0.7;
        let s = VehicleState::at_rest(Vector3::zeros(), yaw);
        let a = SensorAnswer::with_accel(0.0, &s, &Vector3::zeros(), G, None);
        assert!(close(
            &a.quaternion,
            &[(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()],
            1e-12
        ));
    }

    #[test]
    fn the_datagram_is_one_compact_line_between_newlines() {
        let s = VehicleState::at_rest(Vector3::new(1.0, -2.0, 3.5), 0.0);
        let mut buf = Vec::new();
        SensorAnswer::after_frame(12.5, &s, &s, 0.0025, G, Some(46.373)).write_datagram(&mut buf);
        let text = std::str::from_utf8(&buf).unwrap();
        assert!(text.starts_with("\n{") && text.ends_with("}\n"), "{text:?}");
        assert_eq!(text.matches('\n').count(), 2);
        assert!(!text.contains(' '), "spaces break SITL's sscanf: {text}");
        assert_eq!(
            text.trim(),
            r#"{"timestamp":12.5,"imu":{"gyro":[0.0,0.0,0.0],"accel_body":[0.0,0.0,-9.81]},"position":[1.0,-2.0,3.5],"velocity":[0.0,0.0,0.0],"quaternion":[1.0,0.0,0.0,0.0],"rng_1":46.373}"#
        );
        let mut a = SensorAnswer::after_frame(1.0, &s, &s, 0.0025, G, None);
        assert!(a.is_finite());
        a.imu.gyro_radps[1] = f64::NAN;
        assert!(!a.is_finite());
    }

    #[test]
    fn rangefinder_reads_the_slant_distance_to_the_floor() {
        let sensor = Vector3::new(0.0, 0.0, 0.127);
        let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 10.0), 0.0);
        assert!((rangefinder_range_m(&s, &sensor, 50.0) - (40.0 - 0.127)).abs() < 1e-12);
        // Rolled 60°: the beam is twice as long to the same floor (sensor 0.127·cos 60° lower).
        s.att = UnitQuaternion::from_euler_angles(60f64.to_radians(), 0.0, 0.0);
        let h = 40.0 - 0.127 * 0.5;
        assert!((rangefinder_range_m(&s, &sensor, 50.0) - 2.0 * h).abs() < 1e-9);
        // On its side: no echo.
        s.att = UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        assert_eq!(
            rangefinder_range_m(&s, &sensor, 50.0),
            RANGEFINDER_NO_ECHO_M
        );
        // On the floor.
        s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 50.0), 0.0);
        assert_eq!(rangefinder_range_m(&s, &sensor, 50.0), 0.0);
    }
}
