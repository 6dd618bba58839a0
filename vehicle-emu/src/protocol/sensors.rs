//! The sonars' messages, as a vehicle with a Ping360 and a Ping behind BlueOS sends them.
//!
//! - OBSTACLE_DISTANCE (330) from the scanning sonar: `MAV_FRAME_BODY_FRD`, 72 bins of 5°
//!   (`increment` 5 and `increment_f` 5.0), `angle_offset` 0 (bin 0 straight ahead),
//!   `min_distance`/`max_distance` the sonar's limits in cm, `max_distance + 1` for nothing
//!   within range and `UINT16_MAX` for bins not swept since the previous message (see
//!   `model::sonar`), `sensor_type` ULTRASOUND (MAVLink has no sonar class; BlueOS reports the
//!   Ping as ultrasound too), `time_usec` simulated time since boot.
//! - DISTANCE_SENSOR (132) from the echosounder, field for field as BlueOS's ping service
//!   (`core/services/ping/ping1d_mavlink.py`): orientation PITCH_270, type ULTRASOUND,
//!   covariance 255 (unknown), both fields of view the beam's cone, quaternion zero (the
//!   orientation field says it), `signal_quality` the Ping's confidence (at least 1: 0 means
//!   "unknown" in MAVLink). BlueOS writes `min_distance` 20 and `max_distance` 12000 whatever
//!   the device; here they are the modelled sensor's limits (50 and 10000 cm), and a ping
//!   without an echo reports `max_distance + 1` with quality 1, which ArduPilot's rangefinder
//!   reads as out of range.

//!
//! Both are streamed like the telemetry (`protocol::streams`), on every link, at the sensor's own
//! rate rather than an `SRn_*` stream: OBSTACLE_DISTANCE at `scanning_sonar.publish_hz` (2 Hz),
//! DISTANCE_SENSOR at `echosounder.rate_hz` (10 Hz, one per ping), each changed or stopped per
//! link by MAV_CMD_SET_MESSAGE_INTERVAL and untouched by REQUEST_DATA_STREAM. They go out with
//! the autopilot's system and component ids (the emulator is one MAVLink component; on a real
//! vehicle DISTANCE_SENSOR reaches the GCS from ArduSub too, which relays its rangefinder).

// Struct literals end in `..Default::default()` (extensions, fact sheet A7).
#![allow(clippy::needless_update)]

use crate::model::params::VehicleParams;
use crate::model::sonar::{BIN_DEG, BINS, EchoReading, EchosounderParams, ScanningSonarParams};
use crate::model::surroundings::Surroundings;
use crate::protocol::streams::Streams;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::*;

/// `streams` with the fitted sonars' messages added at their own rates.
pub fn streams_with_sensors(mut streams: Streams, vehicle: &VehicleParams) -> Streams {
    if vehicle.scanning_sonar.fitted {
        streams.add_sensor(
            OBSTACLE_DISTANCE_DATA::ID,
            vehicle.scanning_sonar.publish_hz,
        );
    }
    if vehicle.echosounder.fitted {
        streams.add_sensor(DISTANCE_SENSOR_DATA::ID, vehicle.echosounder.rate_hz);
    }
    streams
}

/// The sonar message `id` due at `time_us` on a link that last had it at `since_us` (None:
/// never): OBSTACLE_DISTANCE with the bins swept since then, DISTANCE_SENSOR with the latest
/// ping. None for any other id, for a sensor not fitted, and before the echosounder's first ping.
pub fn build(
    id: u32,
    time_us: u64,
    since_us: Option<u64>,
    surroundings: &Surroundings,
) -> Option<MavMessage> {
    match id {
        OBSTACLE_DISTANCE_DATA::ID => {
            let sonar = surroundings.sonar()?;
            let since_s = since_us.map_or(f64::NEG_INFINITY, |us| us as f64 * 1e-6);
            Some(obstacle_distance(
                time_us,
                sonar.swept_since(since_s),
                sonar.params(),
            ))
        }
        DISTANCE_SENSOR_DATA::ID => {
            let e = surroundings.echosounder()?;
            distance_sensor((time_us / 1000) as u32, e.last(), e.params())
        }
        _ => None,
    }
}

/// OBSTACLE_DISTANCE of `bins` (cm) at simulated time `time_us`.
pub fn obstacle_distance(time_us: u64, bins: [u16; BINS], p: &ScanningSonarParams) -> MavMessage {
    MavMessage::OBSTACLE_DISTANCE(OBSTACLE_DISTANCE_DATA {
        time_usec: time_us,
        distances: bins,
        min_distance: p.min_cm(),
        max_distance: p.max_cm(),
        sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
        increment: BIN_DEG as u8,
        increment_f: BIN_DEG as f32,
        angle_offset: 0.0,
        frame: MavFrame::MAV_FRAME_BODY_FRD,
        ..Default::default()
    })
}

/// Onboard id of the echosounder in DISTANCE_SENSOR (BlueOS sends the Ping's device id).
pub const ECHOSOUNDER_ID: u8 = 1;

/// DISTANCE_SENSOR of the latest echosounder reading at `time_boot_ms`; None before the
/// first ping.
pub fn distance_sensor(
    time_boot_ms: u32,
    reading: Option<EchoReading>,
    p: &EchosounderParams,
) -> Option<MavMessage> {
    let r = reading?;
    let min_cm = (p.min_range_m * 100.0).round() as u16;
    let max_cm = (p.max_range_m * 100.0).round().min(f64::from(u16::MAX - 1)) as u16;
    let current = match r.distance_m {
        Some(d) => ((d * 100.0).round() as u16).clamp(min_cm, max_cm),
        None => max_cm + 1,
    };
    let fov = p.beam_deg.to_radians() as f32;
    Some(MavMessage::DISTANCE_SENSOR(DISTANCE_SENSOR_DATA {
        time_boot_ms,
        min_distance: min_cm,
        max_distance: max_cm,
        current_distance: current,
        mavtype: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
        id: ECHOSOUNDER_ID,
        orientation: MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270,
        covariance: u8::MAX,
        horizontal_fov: fov,
        vertical_fov: fov,
        quaternion: [0.0; 4],
        signal_quality: r.confidence_pct.max(1),
        ..Default::default()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::{MavHeader, Message};

    /// Encodes and decodes a message the way the links do (mavedge's codec).
    fn round_trip(m: &MavMessage) -> MavMessage {
        let mut buf = Vec::new();
        mavedge::encode(MavHeader::default(), m, None, &mut buf);
        let mut c = mavedge::TrafficCounters::default();
        let frames = mavedge::decode_datagram(&buf, &mut c, None);
        assert_eq!(frames.len(), 1);
        frames[0].msg.clone()
    }

    #[test]
    fn obstacle_distance_carries_the_body_frame_and_the_bins() {
        let mut bins = [u16::MAX; BINS];
        bins[0] = 1000;
        bins[1] = 2001;
        let m = obstacle_distance(12_345_678, bins, &ScanningSonarParams::default());
        assert_eq!(m.message_id(), 330);
        match round_trip(&m) {
            MavMessage::OBSTACLE_DISTANCE(d) => {
                assert_eq!(
                    d.frame,
                    MavFrame::MAV_FRAME_BODY_FRD,
                    "the extension survives"
                );
                assert_eq!(d.increment_f, 5.0);
                assert_eq!(d.increment, 5);
                assert_eq!((d.min_distance, d.max_distance), (75, 2000));
                assert_eq!(d.distances, bins);
                assert_eq!(d.time_usec, 12_345_678);
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn distance_sensor_as_blueos_sends_it() {
        let p = EchosounderParams::default();
        assert!(distance_sensor(0, None, &p).is_none());
        let r = EchoReading {
            time_s: 1.0,
            distance_m: Some(8.123),
            confidence_pct: 100,
        };
        match round_trip(&distance_sensor(1000, Some(r), &p).unwrap()) {
            MavMessage::DISTANCE_SENSOR(d) => {
                assert_eq!(
                    d.orientation,
                    MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270
                );
                assert_eq!(d.orientation as u8, 25);
                assert_eq!(
                    (d.min_distance, d.max_distance, d.current_distance),
                    (50, 10000, 812)
                );
                assert_eq!(d.covariance, 255);
                assert_eq!(d.signal_quality, 100);
                assert!((d.horizontal_fov - 25f32.to_radians()).abs() < 1e-6);
            }
            other => panic!("{other:?}"),
        }
        let none = EchoReading {
            distance_m: None,
            confidence_pct: 0,
            ..r
        };
        match distance_sensor(1000, Some(none), &p).unwrap() {
            MavMessage::DISTANCE_SENSOR(d) => {
                assert_eq!(d.current_distance, 10001);
                assert_eq!(d.signal_quality, 1);
            }
            other => panic!("{other:?}"),
        }
    }
}
