//! OBSTACLE_DISTANCE and DISTANCE_SENSOR as observations in the local NED frame.
//!
//! OBSTACLE_DISTANCE (id 330), as the MAVLink spec and ArduPilot's `AP_Proximity_MAV` read
//! it: bin j is centred at `j·increment + angle_offset` degrees clockwise, from the vehicle's
//! forward axis in `MAV_FRAME_BODY_FRD` (a body-mounted sensor) or from north in
//! `MAV_FRAME_GLOBAL` / `MAV_FRAME_LOCAL_NED`; `increment_f` overrides `increment` when
//! non-zero; distances in cm from the sensor, `max_distance + 1` (or anything above the
//! maximum) = nothing within range, `UINT16_MAX` = unknown (not measured in this message),
//! below `min_distance` = not usable (ArduPilot drops 0 and below-minimum values too).
//! At most `360 / increment` bins are read.
//!
//! DISTANCE_SENSOR (id 132): `orientation` PITCH_270 is an echosounder looking down (range
//! to the floor, or what stands on it); NONE … YAW_315 are horizontal beams every 45° from
//! forward (a proximity sensor) and read as one-beam scans; other orientations are not
//! placed. A reading outside `min_distance..=max_distance` is no measurement, as ArduPilot's
//! rangefinder takes it.

use mavlink::dialects::ardupilotmega::{
    DISTANCE_SENSOR_DATA, MavFrame, MavSensorOrientation, OBSTACLE_DISTANCE_DATA,
};
use std::f64::consts::PI;

/// Where the vehicle was and how sure the navigation was of it, at a message's time (the
/// estimate's LOCAL_POSITION_NED and ATTITUDE, not the truth).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub north_m: f64,
    pub east_m: f64,
    /// Depth of the body origin, m (z down).
    pub depth_m: f64,
    /// Heading, rad, clockwise from north.
    pub yaw_rad: f64,
    /// Standard deviation of the horizontal position estimate, m (per axis).
    pub pos_sigma_m: f64,
    /// Standard deviation of the heading estimate, rad.
    pub yaw_sigma_rad: f64,
}

impl Pose {
    /// Where a sensor mounted at `mount_m` (body FRD; its height is not used) is, m (NE).
    pub fn sensor_ne(&self, mount_m: [f64; 3]) -> [f64; 2] {
        let (s, c) = self.yaw_rad.sin_cos();
        [
            self.north_m + c * mount_m[0] - s * mount_m[1],
            self.east_m + s * mount_m[0] + c * mount_m[1],
        ]
    }
}

/// What one beam found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BeamResult {
    /// An echo at this range, m.
    Hit { range_m: f64 },
    /// Nothing within this range, m.
    Clear { range_m: f64 },
}

/// One beam in the local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Beam {
    /// The sensor's position, m (NE).
    pub origin_ne_m: [f64; 2],
    /// Bearing of the beam's centre, rad clockwise from north.
    pub bearing_rad: f64,
    /// Half of the angle the echo may have come from (half a bin), rad.
    pub half_width_rad: f64,
    pub result: BeamResult,
}

impl Beam {
    /// The point an echo at the beam's centre came from, if it was a hit, m (NE).
    pub fn hit_point(&self) -> Option<[f64; 2]> {
        match self.result {
            BeamResult::Hit { range_m } => Some([
                self.origin_ne_m[0] + range_m * self.bearing_rad.cos(),
                self.origin_ne_m[1] + range_m * self.bearing_rad.sin(),
            ]),
            BeamResult::Clear { .. } => None,
        }
    }
}

/// The beams of one message, with the pose's uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// The message's time stamp (OBSTACLE_DISTANCE `time_usec`; DISTANCE_SENSOR
    /// `time_boot_ms` × 1000), µs.
    pub time_usec: u64,
    pub beams: Vec<Beam>,
    /// Range limits the sensor declared, m.
    pub min_range_m: f64,
    pub max_range_m: f64,
    pub pos_sigma_m: f64,
    pub yaw_sigma_rad: f64,
}

/// A down-looking reading: the range below the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EchoReading {
    pub time_boot_ms: u32,
    /// Range to the floor (or what stands on it), m; `None` when outside the declared
    /// limits (no echo).
    pub range_m: Option<f64>,
    /// `signal_quality` (0 unknown, 1 invalid … 100 perfect).
    pub quality_pct: u8,
}

/// What a DISTANCE_SENSOR says.
#[derive(Debug, Clone, PartialEq)]
pub enum RangeReading {
    /// Looking down (PITCH_270).
    Down(EchoReading),
    /// A horizontal beam (NONE … YAW_315).
    Horizontal(Scan),
    /// Another orientation: not placed.
    Other(MavSensorOrientation),
}

/// Why a message cannot be placed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("OBSTACLE_DISTANCE: increment and increment_f are both 0 (the bins have no width)")]
    NoIncrement,
    #[error("OBSTACLE_DISTANCE: increment_f {0} is not a finite angle in 0..360°")]
    BadIncrement(f32),
    #[error("OBSTACLE_DISTANCE: angle_offset {0} is not finite")]
    BadOffset(f32),
    #[error(
        "OBSTACLE_DISTANCE: frame {0:?} is not one a scan can be in (BODY_FRD, or GLOBAL / LOCAL_NED for north-aligned)"
    )]
    Frame(MavFrame),
    #[error("{what}: max_distance {max_cm} cm is not above min_distance {min_cm} cm")]
    Limits {
        what: &'static str,
        min_cm: u16,
        max_cm: u16,
    },
}

/// The 72 bins of an OBSTACLE_DISTANCE as beams, with `pose` the estimate at the message's
/// time and `mount_m` the sensor's place on the vehicle (body FRD).
pub fn obstacle_distance(
    m: &OBSTACLE_DISTANCE_DATA,
    pose: &Pose,
    mount_m: [f64; 3],
) -> Result<Scan, DecodeError> {
    if m.max_distance <= m.min_distance {
        return Err(DecodeError::Limits {
            what: "OBSTACLE_DISTANCE",
            min_cm: m.min_distance,
            max_cm: m.max_distance,
        });
    }
    let increment_deg = if m.increment_f != 0.0 {
        if !(m.increment_f.is_finite() && m.increment_f > 0.0 && m.increment_f <= 360.0) {
            return Err(DecodeError::BadIncrement(m.increment_f));
        }
        f64::from(m.increment_f)
    } else if m.increment != 0 {
        f64::from(m.increment)
    } else {
        return Err(DecodeError::NoIncrement);
    };
    if !m.angle_offset.is_finite() {
        return Err(DecodeError::BadOffset(m.angle_offset));
    }
    let zero_rad = match m.frame {
        MavFrame::MAV_FRAME_BODY_FRD => pose.yaw_rad,
        MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_LOCAL_NED => 0.0,
        other => return Err(DecodeError::Frame(other)),
    };
    let origin = pose.sensor_ne(mount_m);
    let (min_m, max_m) = (
        f64::from(m.min_distance) * 0.01,
        f64::from(m.max_distance) * 0.01,
    );
    let n = ((360.0 / increment_deg + 0.5) as usize).min(m.distances.len());
    let half = 0.5 * increment_deg.to_radians();
    let mut beams = Vec::new();
    for (j, &cm) in m.distances.iter().take(n).enumerate() {
        let result = if cm == u16::MAX || cm < m.min_distance {
            continue;
        } else if cm > m.max_distance {
            BeamResult::Clear { range_m: max_m }
        } else {
            BeamResult::Hit {
                range_m: f64::from(cm) * 0.01,
            }
        };
        let deg = j as f64 * increment_deg + f64::from(m.angle_offset);
        beams.push(Beam {
            origin_ne_m: origin,
            bearing_rad: wrap_pi(zero_rad + deg.to_radians()),
            half_width_rad: half,
            result,
        });
    }
    Ok(Scan {
        time_usec: m.time_usec,
        beams,
        min_range_m: min_m,
        max_range_m: max_m,
        pos_sigma_m: pose.pos_sigma_m,
        yaw_sigma_rad: pose.yaw_sigma_rad,
    })
}

/// Full cone angle assumed for a horizontal DISTANCE_SENSOR that gives no `horizontal_fov`,
/// rad (30°, a typical ultrasonic beam).
pub const DEFAULT_FOV_RAD: f64 = PI / 6.0;

/// A DISTANCE_SENSOR as a reading: down, or a one-beam scan.
pub fn distance_sensor(
    m: &DISTANCE_SENSOR_DATA,
    pose: &Pose,
    mount_m: [f64; 3],
) -> Result<RangeReading, DecodeError> {
    use MavSensorOrientation as O;
    if m.max_distance <= m.min_distance {
        return Err(DecodeError::Limits {
            what: "DISTANCE_SENSOR",
            min_cm: m.min_distance,
            max_cm: m.max_distance,
        });
    }
    let valid = (m.min_distance..=m.max_distance).contains(&m.current_distance);
    let range_m = f64::from(m.current_distance) * 0.01;
    let sector = match m.orientation {
        O::MAV_SENSOR_ROTATION_PITCH_270 => {
            return Ok(RangeReading::Down(EchoReading {
                time_boot_ms: m.time_boot_ms,
                range_m: valid.then_some(range_m),
                quality_pct: m.signal_quality,
            }));
        }
        O::MAV_SENSOR_ROTATION_NONE => 0,
        O::MAV_SENSOR_ROTATION_YAW_45 => 1,
        O::MAV_SENSOR_ROTATION_YAW_90 => 2,
        O::MAV_SENSOR_ROTATION_YAW_135 => 3,
        O::MAV_SENSOR_ROTATION_YAW_180 => 4,
        O::MAV_SENSOR_ROTATION_YAW_225 => 5,
        O::MAV_SENSOR_ROTATION_YAW_270 => 6,
        O::MAV_SENSOR_ROTATION_YAW_315 => 7,
        other => return Ok(RangeReading::Other(other)),
    };
    let fov = if m.horizontal_fov.is_finite() && m.horizontal_fov > 0.0 {
        f64::from(m.horizontal_fov)
    } else {
        DEFAULT_FOV_RAD
    };
    let max_m = f64::from(m.max_distance) * 0.01;
    let result = if m.current_distance > m.max_distance {
        BeamResult::Clear { range_m: max_m }
    } else if valid {
        BeamResult::Hit { range_m }
    } else {
        // Below the minimum: nothing usable.
        return Ok(RangeReading::Horizontal(Scan {
            time_usec: u64::from(m.time_boot_ms) * 1000,
            beams: Vec::new(),
            min_range_m: f64::from(m.min_distance) * 0.01,
            max_range_m: max_m,
            pos_sigma_m: pose.pos_sigma_m,
            yaw_sigma_rad: pose.yaw_sigma_rad,
        }));
    };
    Ok(RangeReading::Horizontal(Scan {
        time_usec: u64::from(m.time_boot_ms) * 1000,
        beams: vec![Beam {
            origin_ne_m: pose.sensor_ne(mount_m),
            bearing_rad: wrap_pi(pose.yaw_rad + f64::from(sector) * PI / 4.0),
            half_width_rad: 0.5 * fov,
            result,
        }],
        min_range_m: f64::from(m.min_distance) * 0.01,
        max_range_m: max_m,
        pos_sigma_m: pose.pos_sigma_m,
        yaw_sigma_rad: pose.yaw_sigma_rad,
    }))
}

/// An angle in −π..π.
pub fn wrap_pi(a: f64) -> f64 {
    let w = (a + PI).rem_euclid(2.0 * PI) - PI;
    if w <= -PI { w + 2.0 * PI } else { w }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::MavDistanceSensor;

    fn pose(yaw_deg: f64) -> Pose {
        Pose {
            north_m: 10.0,
            east_m: -5.0,
            depth_m: 2.0,
            yaw_rad: yaw_deg.to_radians(),
            pos_sigma_m: 0.1,
            yaw_sigma_rad: 0.01,
        }
    }

    #[allow(clippy::needless_update)]
    fn msg(distances: [u16; 72], frame: MavFrame) -> OBSTACLE_DISTANCE_DATA {
        OBSTACLE_DISTANCE_DATA {
            time_usec: 5_000_000,
            distances,
            min_distance: 75,
            max_distance: 2000,
            sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
            increment: 5,
            increment_f: 5.0,
            angle_offset: 0.0,
            frame,
            ..Default::default()
        }
    }

    #[test]
    fn body_frame_bins_turn_with_the_heading() {
        let mut d = [u16::MAX; 72];
        d[0] = 1000; // ahead, 10 m
        d[18] = 2001; // right: clear
        d[36] = 10; // behind: below the minimum, unusable
        let s = obstacle_distance(&msg(d, MavFrame::MAV_FRAME_BODY_FRD), &pose(90.0), [0.0; 3])
            .unwrap();
        assert_eq!(s.beams.len(), 2, "unknown and unusable bins give no beam");
        // Heading east: bin 0 looks east, bin 18 south.
        let p = s.beams[0].hit_point().unwrap();
        assert!(
            (p[0] - 10.0).abs() < 1e-9 && (p[1] - 5.0).abs() < 1e-9,
            "{p:?}"
        );
        assert!(
            (s.beams[1].bearing_rad - PI).abs() < 1e-9
                || (s.beams[1].bearing_rad + PI).abs() < 1e-9
        );
        assert_eq!(s.beams[1].result, BeamResult::Clear { range_m: 20.0 });
        assert!((s.beams[0].half_width_rad - 2.5f64.to_radians()).abs() < 1e-12);
        assert_eq!(s.max_range_m, 20.0);
        // North-aligned frames ignore the heading.
        let s =
            obstacle_distance(&msg(d, MavFrame::MAV_FRAME_GLOBAL), &pose(90.0), [0.0; 3]).unwrap();
        let p = s.beams[0].hit_point().unwrap();
        assert!(
            (p[0] - 20.0).abs() < 1e-9 && (p[1] + 5.0).abs() < 1e-9,
            "{p:?}"
        );
    }

    #[test]
    fn increment_offset_and_mount_are_applied() {
        let mut d = [u16::MAX; 72];
        d[2] = 500;
        let mut m = msg(d, MavFrame::MAV_FRAME_BODY_FRD);
        m.increment_f = 1.5;
        m.angle_offset = -10.0;
        // Bin 2 at 2 × 1.5 − 10 = −7°, from a sensor 0.2 m ahead of the origin.
        let s = obstacle_distance(&m, &pose(0.0), [0.2, 0.0, 0.0]).unwrap();
        assert_eq!(s.beams.len(), 1);
        assert!((s.beams[0].bearing_rad - (-7f64).to_radians()).abs() < 1e-6);
        assert_eq!(s.beams[0].origin_ne_m, [10.2, -5.0]);
        // With increment_f 0 the integer increment counts; both 0 is an error.
        m.increment_f = 0.0;
        m.increment = 10;
        let s = obstacle_distance(&m, &pose(0.0), [0.0; 3]).unwrap();
        assert!((s.beams[0].bearing_rad - 10f64.to_radians()).abs() < 1e-9);
        m.increment = 0;
        assert_eq!(
            obstacle_distance(&m, &pose(0.0), [0.0; 3]),
            Err(DecodeError::NoIncrement)
        );
        // A 10° increment reads 36 bins only.
        let mut m = msg([1000; 72], MavFrame::MAV_FRAME_BODY_FRD);
        m.increment_f = 10.0;
        assert_eq!(
            obstacle_distance(&m, &pose(0.0), [0.0; 3])
                .unwrap()
                .beams
                .len(),
            36
        );
        // Frames a scan cannot be in, and limits that make no sense.
        let m = msg([1000; 72], MavFrame::MAV_FRAME_LOCAL_ENU);
        assert!(matches!(
            obstacle_distance(&m, &pose(0.0), [0.0; 3]),
            Err(DecodeError::Frame(_))
        ));
        let mut m = msg([1000; 72], MavFrame::MAV_FRAME_BODY_FRD);
        m.max_distance = 75;
        assert!(obstacle_distance(&m, &pose(0.0), [0.0; 3]).is_err());
        let mut m = msg([1000; 72], MavFrame::MAV_FRAME_BODY_FRD);
        m.increment_f = f32::NAN;
        assert!(matches!(
            obstacle_distance(&m, &pose(0.0), [0.0; 3]),
            Err(DecodeError::BadIncrement(_))
        ));
    }

    #[allow(clippy::needless_update)]
    #[test]
    fn distance_sensor_down_and_sideways() {
        let mut m = DISTANCE_SENSOR_DATA {
            time_boot_ms: 1234,
            min_distance: 50,
            max_distance: 10000,
            current_distance: 812,
            orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
            signal_quality: 100,
            ..Default::default()
        };
        match distance_sensor(&m, &pose(0.0), [0.0; 3]).unwrap() {
            RangeReading::Down(e) => {
                assert!((e.range_m.unwrap() - 8.12).abs() < 1e-12);
                assert_eq!(e.quality_pct, 100);
            }
            other => panic!("{other:?}"),
        }
        m.current_distance = 10001;
        match distance_sensor(&m, &pose(0.0), [0.0; 3]).unwrap() {
            RangeReading::Down(e) => assert_eq!(e.range_m, None),
            other => panic!("{other:?}"),
        }
        m.orientation = MavSensorOrientation::MAV_SENSOR_ROTATION_YAW_90;
        m.current_distance = 300;
        match distance_sensor(&m, &pose(0.0), [0.0; 3]).unwrap() {
            RangeReading::Horizontal(s) => {
                let p = s.beams[0].hit_point().unwrap();
                assert!(
                    (p[0] - 10.0).abs() < 1e-9 && (p[1] + 2.0).abs() < 1e-9,
                    "{p:?}"
                );
                assert!((s.beams[0].half_width_rad - DEFAULT_FOV_RAD / 2.0).abs() < 1e-12);
            }
            other => panic!("{other:?}"),
        }
        m.orientation = MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_90;
        assert!(matches!(
            distance_sensor(&m, &pose(0.0), [0.0; 3]).unwrap(),
            RangeReading::Other(_)
        ));
    }

    #[test]
    fn wrap() {
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-12);
        assert!((wrap_pi(2.0 * PI + 0.25) - 0.25).abs() < 1e-12);
    }
}
