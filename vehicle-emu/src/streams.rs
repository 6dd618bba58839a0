//! Telemetry: HEARTBEAT at 1 Hz outside the stream system, and ArduSub's streams per link
//! at their `SRn_*` rates, overridden per message by MAV_CMD_SET_MESSAGE_INTERVAL.
//!
//! Message builders read the [`Sim`] and stamp simulated time (`time_boot_ms`,
//! `time_usec`); they never read a clock of their own.

// Struct literals end in `..Default::default()` so that they compile with and without
// mavlink's `mav2-message-extensions` feature (fact sheet A7).
#![allow(clippy::needless_update)]

use crate::autopilot::Text;
use crate::param_table::Stream;
use crate::sim::Sim;
use mavlink::dialects::ardupilotmega::*;

/// First HEARTBEAT and first stream message, after boot (observed: ~1 s).
pub const BOOT_MS: u64 = 1000;
pub const HEARTBEAT_PERIOD_US: u64 = 1_000_000;

/// Message ids the stream system sends, and the stream each belongs to (ArduSub's
/// `STREAM_*` lists in `GCS_MAVLink_Sub.cpp`).
pub const STREAMED: &[(u32, Stream)] = &[
    (SCALED_PRESSURE_DATA::ID, Stream::RawSens),
    (SCALED_PRESSURE2_DATA::ID, Stream::RawSens),
    (SYS_STATUS_DATA::ID, Stream::ExtStat),
    (NAMED_VALUE_FLOAT_DATA::ID, Stream::ExtStat),
    (SERVO_OUTPUT_RAW_DATA::ID, Stream::RcChan),
    (RC_CHANNELS_DATA::ID, Stream::RcChan),
    (GLOBAL_POSITION_INT_DATA::ID, Stream::Position),
    (LOCAL_POSITION_NED_DATA::ID, Stream::Position),
    (ATTITUDE_DATA::ID, Stream::Extra1),
    (VFR_HUD_DATA::ID, Stream::Extra2),
    (SYSTEM_TIME_DATA::ID, Stream::Extra3),
];

use mavlink::MessageData;

#[derive(Debug, Clone, Copy)]
struct Entry {
    msg_id: u32,
    stream: Stream,
    /// SET_MESSAGE_INTERVAL: Some(interval µs) or Some(-1) = disabled; None = stream rate.
    override_us: Option<i64>,
    next_due_us: u64,
}

/// When each streamed message is next due on one link.
#[derive(Debug, Clone)]
pub struct StreamSchedule {
    link: usize,
    entries: Vec<Entry>,
}

impl StreamSchedule {
    pub fn new(link: usize) -> Self {
        StreamSchedule {
            link,
            entries: STREAMED
                .iter()
                .map(|&(msg_id, stream)| Entry {
                    msg_id,
                    stream,
                    override_us: None,
                    next_due_us: BOOT_MS * 1000,
                })
                .collect(),
        }
    }

    fn interval_of(&self, e: &Entry, sim: &Sim) -> Option<u64> {
        match e.override_us {
            Some(us) if us > 0 => Some(us as u64),
            Some(_) => None,
            None => {
                let hz = sim.params.stream_hz(self.link, e.stream);
                (hz > 0.0).then(|| (1.0e6 / hz as f64).round() as u64)
            }
        }
    }

    /// Current interval of `msg_id` as MESSAGE_INTERVAL reports it: µs, −1 disabled,
    /// 0 not available (not a streamed message).
    pub fn interval_us(&self, msg_id: u32, sim: &Sim) -> i32 {
        match self.entries.iter().find(|e| e.msg_id == msg_id) {
            Some(e) => self
                .interval_of(e, sim)
                .map(|us| us.min(i32::MAX as u64) as i32)
                .unwrap_or(-1),
            None => 0,
        }
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: `interval_us` > 0 sets, −1 disables, 0 restores the
    /// stream's default. Takes effect at once. Returns false for a message it cannot stream.
    pub fn set_interval(&mut self, msg_id: u32, interval_us: i64, now_us: u64) -> bool {
        match self.entries.iter_mut().find(|e| e.msg_id == msg_id) {
            Some(e) => {
                e.override_us = match interval_us {
                    0 => None,
                    us if us < 0 => Some(-1),
                    us => Some(us),
                };
                e.next_due_us = now_us.max(BOOT_MS * 1000);
                true
            }
            None => false,
        }
    }

    /// REQUEST_DATA_STREAM changed a stream's rate: restart its messages at once.
    pub fn restart_stream(&mut self, stream: Option<Stream>, now_us: u64) {
        for e in &mut self.entries {
            if stream.is_none_or(|s| s == e.stream) {
                e.next_due_us = now_us.max(BOOT_MS * 1000);
            }
        }
    }

    /// Ids of the messages due at `now_us`, advancing their schedule.
    pub fn due(&mut self, now_us: u64, sim: &Sim, out: &mut Vec<u32>) {
        for i in 0..self.entries.len() {
            let e = self.entries[i];
            if now_us < e.next_due_us {
                continue;
            }
            let Some(interval) = self.interval_of(&e, sim) else {
                continue;
            };
            out.push(e.msg_id);
            let mut next = e.next_due_us + interval;
            if next <= now_us {
                // Fell behind (rate raised, or a long step): resume from now.
                next = now_us + interval;
            }
            self.entries[i].next_due_us = next;
        }
    }

    /// Earliest time any message is due (µs), for pacing loops.
    pub fn next_due_us(&self) -> u64 {
        self.entries
            .iter()
            .map(|e| e.next_due_us)
            .min()
            .unwrap_or(u64::MAX)
    }
}

/// HEARTBEAT as ArduSub sends it: SUBMARINE, ARDUPILOTMEGA, custom_mode = mode number,
/// base_mode 81 disarmed / 209 armed, system_status CRITICAL in failsafe (and while the
/// boot-time battery check fails), ACTIVE armed, else STANDBY.
pub fn heartbeat(sim: &Sim) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
    if sim.autopilot.armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let status = if sim.failsafe.any_active() || sim.booting() {
        MavState::MAV_STATE_CRITICAL
    } else if sim.autopilot.armed {
        MavState::MAV_STATE_ACTIVE
    } else {
        MavState::MAV_STATE_STANDBY
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: sim.autopilot.mode.number(),
        mavtype: MavType::MAV_TYPE_SUBMARINE,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: base,
        system_status: status,
        mavlink_version: 3,
    })
}

pub fn statustext(t: &Text) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity: t.severity,
        text: t.text.as_str().into(),
        ..Default::default()
    })
}

pub fn command_ack(command: MavCmd, result: MavResult) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result,
        ..Default::default()
    })
}

/// Surface pressure, hPa.
const SURFACE_PRESSURE_HPA: f64 = 1013.25;
/// Fresh water (ArduSub BARO_SPEC_GRAV 1.0, kg/m³ × g).
const WATER_RHO_G: f64 = 997.0 * 9.80665;

/// The EKF origin as GPS_GLOBAL_ORIGIN reports it: the configured one at 10⁻⁷ degree, as
/// ArduPilot stores a `Location`.
pub fn origin(sim: &Sim) -> geodesy::GeoOrigin {
    geodesy::GeoOrigin {
        lat_deg: sim.cfg.origin_lat_deg,
        lon_deg: sim.cfg.origin_lon_deg,
    }
    .quantized_e7()
}

/// Position about the origin as lat/lon in 1e-7 degrees, on the WGS84 tangent plane (the
/// frame the planner and the companion place lon/lat workspaces in).
pub fn ned_to_latlon_e7(sim: &Sim, north_m: f64, east_m: f64) -> (i32, i32) {
    let (lon, lat) = geodesy::TangentPlane::new(origin(sim)).to_geodetic(north_m, east_m);
    (geodesy::deg_to_e7(lat), geodesy::deg_to_e7(lon))
}

/// Builds telemetry message `id` from the sim's current state; `None` when it cannot be
/// sent now (LOCAL_POSITION_NED before a position is available) or is not telemetry.
pub fn build(id: u32, sim: &mut Sim) -> Option<MavMessage> {
    let t_ms = sim.time_boot_ms();
    let est = sim.estimate();
    let s = &sim.state;
    let vel_ned = sim.vel_ned_mps();
    let msg = match id {
        HEARTBEAT_DATA::ID => heartbeat(sim),
        SYS_STATUS_DATA::ID => {
            use MavSysStatusSensor as S;
            let present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
                | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                | S::MAV_SYS_STATUS_SENSOR_3D_MAG
                | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
                | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | S::MAV_SYS_STATUS_AHRS
                | S::MAV_SYS_STATUS_SENSOR_BATTERY;
            let mut health = present;
            if sim.booting() {
                health.remove(S::MAV_SYS_STATUS_SENSOR_BATTERY);
            }
            let mut enabled = present;
            if !sim.autopilot.armed {
                enabled.remove(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS);
            }
            MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: present,
                onboard_control_sensors_enabled: enabled,
                onboard_control_sensors_health: health,
                load: 120,
                voltage_battery: (sim.battery_voltage_v() * 1000.0) as u16,
                current_battery: (sim.battery_current_a() * 100.0) as i16,
                battery_remaining: 100,
                ..Default::default()
            })
        }
        NAMED_VALUE_FLOAT_DATA::ID => MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: t_ms,
            value: sim.joystick.gain as f32,
            name: "PilotGain".into(),
        }),
        SERVO_OUTPUT_RAW_DATA::ID => {
            let p = sim.pwm;
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                time_usec: sim.time_us() as u32,
                servo1_raw: p[0],
                servo2_raw: p[1],
                servo3_raw: p[2],
                servo4_raw: p[3],
                servo5_raw: p[4],
                servo6_raw: p[5],
                ..Default::default()
            })
        }
        RC_CHANNELS_DATA::ID => {
            let c = sim.channels();
            MavMessage::RC_CHANNELS(RC_CHANNELS_DATA {
                time_boot_ms: t_ms,
                chan1_raw: c[0],
                chan2_raw: c[1],
                chan3_raw: c[2],
                chan4_raw: c[3],
                chan5_raw: c[4],
                chan6_raw: c[5],
                chancount: 6,
                rssi: u8::MAX,
                ..Default::default()
            })
        }
        GLOBAL_POSITION_INT_DATA::ID => {
            let (lat, lon) = if sim.position_available() {
                ned_to_latlon_e7(sim, s.pos_ned_m.x, s.pos_ned_m.y)
            } else {
                (0, 0)
            };
            let alt_mm = ((sim.cfg.origin_alt_m - est.depth_m) * 1000.0).round() as i32;
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: t_ms,
                lat,
                lon,
                alt: alt_mm,
                relative_alt: (-est.depth_m * 1000.0).round() as i32,
                vx: (vel_ned[0] * 100.0).round() as i16,
                vy: (vel_ned[1] * 100.0).round() as i16,
                vz: (vel_ned[2] * 100.0).round() as i16,
                hdg: (est.yaw_rad.to_degrees().rem_euclid(360.0) * 100.0) as u16,
            })
        }
        LOCAL_POSITION_NED_DATA::ID => {
            if !sim.position_available() {
                return None;
            }
            let (np, nv) = sim.odom_noise();
            let s = &sim.state;
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: (s.pos_ned_m.x + np.x) as f32,
                y: (s.pos_ned_m.y + np.y) as f32,
                // Depth comes from the pressure sensor: no odometry noise on it.
                z: s.pos_ned_m.z as f32,
                vx: (vel_ned[0] + nv.x) as f32,
                vy: (vel_ned[1] + nv.y) as f32,
                vz: vel_ned[2] as f32,
            })
        }
        GPS_GLOBAL_ORIGIN_DATA::ID => {
            if !sim.position_available() {
                return None;
            }
            MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude: origin(sim).to_e7().0,
                longitude: origin(sim).to_e7().1,
                altitude: (sim.cfg.origin_alt_m * 1000.0).round() as i32,
                ..Default::default()
            })
        }
        ATTITUDE_DATA::ID => MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: t_ms,
            roll: est.roll_rad as f32,
            pitch: est.pitch_rad as f32,
            yaw: est.yaw_rad as f32,
            rollspeed: est.rates_radps[0] as f32,
            pitchspeed: est.rates_radps[1] as f32,
            yawspeed: est.rates_radps[2] as f32,
        }),
        VFR_HUD_DATA::ID => MavMessage::VFR_HUD(VFR_HUD_DATA {
            airspeed: 0.0,
            groundspeed: vel_ned[0].hypot(vel_ned[1]) as f32,
            alt: (sim.cfg.origin_alt_m - est.depth_m) as f32,
            climb: -vel_ned[2] as f32,
            heading: est.yaw_rad.to_degrees().rem_euclid(360.0) as i16,
            throttle: ((sim.autopilot.last_demand.throttle * 50.0 + 50.0).round()) as u16,
        }),
        SYSTEM_TIME_DATA::ID => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: if sim.cfg.unix_start_us > 0 {
                sim.cfg.unix_start_us + sim.time_us()
            } else {
                0
            },
            time_boot_ms: t_ms,
        }),
        SCALED_PRESSURE_DATA::ID => MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
            // The board's own barometer, inside the dry enclosure.
            time_boot_ms: t_ms,
            press_abs: SURFACE_PRESSURE_HPA as f32,
            temperature: 3000,
            ..Default::default()
        }),
        SCALED_PRESSURE2_DATA::ID => MavMessage::SCALED_PRESSURE2(SCALED_PRESSURE2_DATA {
            // The external depth sensor (Bar30).
            time_boot_ms: t_ms,
            press_abs: (SURFACE_PRESSURE_HPA + WATER_RHO_G * est.depth_m.max(0.0) / 100.0) as f32,
            press_diff: 0.0,
            temperature: 1500,
            ..Default::default()
        }),
        #[allow(deprecated)] // PARAM_FLOAT: what ArduPilot still reports.
        AUTOPILOT_VERSION_DATA::ID => {
            use MavProtocolCapability as C;
            MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                capabilities: C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | C::MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                    | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | C::MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION,
                // 4.5.0 official, the ArduSub series BlueOS ships.
                flight_sw_version: (4 << 24) | (5 << 16) | 0xFF,
                uid: 0x5355_4253_5745_4550, // "SUBSWEEP"
                ..Default::default()
            })
        }
        _ => return None,
    };
    Some(msg)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::{Sim, SimConfig};

    #[test]
    fn default_rates_are_ardusubs() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let mut sched = StreamSchedule::new(0);
        let mut counts = std::collections::HashMap::<u32, u32>::new();
        let mut due = Vec::new();
        // Ten simulated seconds in 10 ms ticks, after boot.
        for k in 0..1000u64 {
            due.clear();
            sched.due(BOOT_MS * 1000 + k * 10_000, &sim, &mut due);
            for id in &due {
                *counts.entry(*id).or_default() += 1;
            }
        }
        assert_eq!(counts[&ATTITUDE_DATA::ID], 100);
        assert_eq!(counts[&LOCAL_POSITION_NED_DATA::ID], 30);
        assert_eq!(counts[&SYS_STATUS_DATA::ID], 20);
        assert_eq!(counts[&SERVO_OUTPUT_RAW_DATA::ID], 20);
        assert_eq!(counts[&SYSTEM_TIME_DATA::ID], 30);
        // Position is not available at boot: LOCAL_POSITION_NED is not built.
        assert!(build(LOCAL_POSITION_NED_DATA::ID, &mut sim).is_none());
        assert!(build(ATTITUDE_DATA::ID, &mut sim).is_some());
    }

    #[test]
    fn message_interval_overrides_and_restores() {
        let sim = Sim::new(SimConfig::default(), Default::default());
        let mut sched = StreamSchedule::new(0);
        let id = LOCAL_POSITION_NED_DATA::ID;
        assert_eq!(sched.interval_us(id, &sim), 333_333);
        assert!(sched.set_interval(id, 50_000, 2_000_000));
        assert_eq!(sched.interval_us(id, &sim), 50_000);
        let mut n = 0;
        let mut due = Vec::new();
        for k in 0..100u64 {
            due.clear();
            sched.due(2_000_000 + k * 10_000, &sim, &mut due);
            n += due.iter().filter(|&&d| d == id).count();
        }
        assert_eq!(n, 20, "20 Hz over one second");
        sched.set_interval(id, -1, 3_000_000);
        assert_eq!(sched.interval_us(id, &sim), -1);
        sched.set_interval(id, 0, 3_000_000);
        assert_eq!(sched.interval_us(id, &sim), 333_333);
        assert!(!sched.set_interval(HEARTBEAT_DATA::ID + 9999, 1000, 0));
        assert_eq!(sched.interval_us(9999, &sim), 0);
    }

    #[test]
    fn heartbeat_fields_match_ardusub() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let MavMessage::HEARTBEAT(hb) = heartbeat(&sim) else {
            panic!()
        };
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_SUBMARINE);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert_eq!(hb.custom_mode, 19);
        assert_eq!(hb.base_mode.bits(), 81);
        assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL, "boot");
        sim.force_arm_for_test();
        let MavMessage::HEARTBEAT(hb) = heartbeat(&sim) else {
            panic!()
        };
        assert_eq!(hb.base_mode.bits(), 209);
    }
}
