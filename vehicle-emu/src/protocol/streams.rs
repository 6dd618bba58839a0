//! Telemetry: HEARTBEAT at 1 Hz outside the stream system, and ArduSub's streams per link
//! at their `SRn_*` rates (set by PARAM_SET or REQUEST_DATA_STREAM), overridden per message by
//! MAV_CMD_SET_MESSAGE_INTERVAL. [`Streams`] keeps the schedules of every link; the builders below
//! encode a [`Telemetry`] snapshot.
//!
//! Message builders encode a [`Telemetry`] snapshot that the sim takes of itself, and stamp
//! its simulated time (`time_boot_ms`, `time_usec`); they never read a clock of their own
//! and know nothing of the sim (the sim depends on this module, not the other way round).

// Struct literals end in `..Default::default()` so that they compile with and without
// mavlink's `mav2-message-extensions` feature (fact sheet A7).
#![allow(clippy::needless_update)]

use crate::autopilot::param_table::{ParamTable, Stream};
use crate::autopilot::{Estimate, N_CHANNELS};
use crate::protocol::outbox::{Addressee, Sender};
use mavedge::TrafficCounters;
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
    // ArduPilot's `STREAM_EXTRA1_msgs` has SIMSTATE beside ATTITUDE; only a SITL build sends it.
    (SIMSTATE_DATA::ID, Stream::Extra1),
    (VFR_HUD_DATA::ID, Stream::Extra2),
    (SYSTEM_TIME_DATA::ID, Stream::Extra3),
];

/// Messages in no stream, sent only when a client asks for them (MAV_CMD_REQUEST_MESSAGE, or
/// MAV_CMD_SET_MESSAGE_INTERVAL): SIM_STATE, as SITL's `MSG_SIM_STATE`.
pub const ON_REQUEST: &[u32] = &[SIM_STATE_DATA::ID];

use mavlink::MessageData;

/// Where a streamed message's default rate comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Rate {
    /// One of ArduSub's streams (`SRn_*`, REQUEST_DATA_STREAM); None: in no stream (sent only
    /// at an interval a client set).
    Stream(Option<Stream>),
    /// A sensor's own rate, µs (the sonars' messages, which BlueOS sends at the rate the
    /// device allows whatever the autopilot's streams are; see `protocol::sensors`).
    Sensor(u64),
}

#[derive(Debug, Clone, Copy)]
struct Entry {
    msg_id: u32,
    rate: Rate,
    /// SET_MESSAGE_INTERVAL: Some(interval µs) or Some(-1) = disabled; None = default rate.
    override_us: Option<i64>,
    next_due_us: u64,
    /// When it was last sent on this link and the time before (µs): what a message that
    /// carries "what changed since the previous one" needs (OBSTACLE_DISTANCE).
    sent_us: Option<u64>,
    previous_sent_us: Option<u64>,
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
                .map(|&(msg_id, stream)| (msg_id, Some(stream)))
                .chain(ON_REQUEST.iter().map(|&msg_id| (msg_id, None)))
                .map(|(msg_id, stream)| Entry {
                    msg_id,
                    rate: Rate::Stream(stream),
                    override_us: None,
                    next_due_us: BOOT_MS * 1000,
                    sent_us: None,
                    previous_sent_us: None,
                })
                .collect(),
        }
    }

    /// Streams `msg_id` at a sensor's own rate `hz` (> 0) from boot, until SET_MESSAGE_INTERVAL
    /// says otherwise; REQUEST_DATA_STREAM and `SRn_*` leave it alone.
    pub fn add_sensor(&mut self, msg_id: u32, hz: f64) {
        let interval_us = (1.0e6 / hz).round().max(1.0) as u64;
        self.entries.retain(|e| e.msg_id != msg_id);
        self.entries.push(Entry {
            msg_id,
            rate: Rate::Sensor(interval_us),
            override_us: None,
            next_due_us: BOOT_MS * 1000,
            sent_us: None,
            previous_sent_us: None,
        });
    }

    /// When `msg_id` was sent on this link before the latest time (µs); None if it has been
    /// sent at most once.
    pub fn previous_sent_us(&self, msg_id: u32) -> Option<u64> {
        self.entries
            .iter()
            .find(|e| e.msg_id == msg_id)
            .and_then(|e| e.previous_sent_us)
    }

    fn interval_of(&self, e: &Entry, params: &ParamTable) -> Option<u64> {
        match e.override_us {
            Some(us) if us > 0 => Some(us as u64),
            Some(_) => None,
            None => match e.rate {
                Rate::Stream(stream) => {
                    let hz = params.stream_hz(self.link, stream?);
                    (hz > 0.0).then(|| (1.0e6 / hz as f64).round() as u64)
                }
                Rate::Sensor(us) => Some(us),
            },
        }
    }

    /// Current interval of `msg_id` as MESSAGE_INTERVAL reports it: µs, −1 disabled,
    /// 0 not available (not a streamed message).
    pub fn interval_us(&self, msg_id: u32, params: &ParamTable) -> i32 {
        match self.entries.iter().find(|e| e.msg_id == msg_id) {
            Some(e) => self
                .interval_of(e, params)
                .map(|us| us.min(i32::MAX as u64) as i32)
                .unwrap_or(-1),
            None => 0,
        }
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL: `interval_us` > 0 sets, −1 disables, 0 restores the
    /// stream's default. Takes effect at the first multiple of the interval after boot that
    /// is later than now, so that when the request arrives does not shift the samples: a
    /// client that asks for 20 Hz gets samples at 1.00 s + k·50 ms whatever its start-up
    /// took (lockstep runs are reproducible only if this holds; a request handled at the
    /// instant of a sample does not repeat it). Returns false for a message it cannot stream.
    pub fn set_interval(&mut self, msg_id: u32, interval_us: i64, now_us: u64) -> bool {
        match self.entries.iter_mut().find(|e| e.msg_id == msg_id) {
            Some(e) => {
                e.override_us = match interval_us {
                    0 => None,
                    us if us < 0 => Some(-1),
                    us => Some(us),
                };
                let boot_us = BOOT_MS * 1000;
                e.next_due_us = match e.override_us {
                    Some(us) if us > 0 && now_us >= boot_us => {
                        let us = us as u64;
                        boot_us + ((now_us - boot_us) / us + 1) * us
                    }
                    _ => now_us.max(boot_us),
                };
                true
            }
            None => false,
        }
    }

    /// REQUEST_DATA_STREAM changed a stream's rate: restart its messages at once.
    pub fn restart_stream(&mut self, stream: Option<Stream>, now_us: u64) {
        for e in &mut self.entries {
            let Rate::Stream(s) = e.rate else {
                continue;
            };
            if stream.is_none_or(|want| Some(want) == s) {
                e.next_due_us = now_us.max(BOOT_MS * 1000);
            }
        }
    }

    /// Ids of the messages due at `now_us`, advancing their schedule.
    pub fn due(&mut self, now_us: u64, params: &ParamTable, out: &mut Vec<u32>) {
        for i in 0..self.entries.len() {
            let e = self.entries[i];
            if now_us < e.next_due_us {
                continue;
            }
            let Some(interval) = self.interval_of(&e, params) else {
                continue;
            };
            out.push(e.msg_id);
            self.entries[i].previous_sent_us = e.sent_us;
            self.entries[i].sent_us = Some(now_us);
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

/// The telemetry schedules of every link and the 1 Hz HEARTBEAT, on simulated time: which messages are
/// due when ([`Streams::due`]), and the messages that set their rates (REQUEST_DATA_STREAM here;
/// MAV_CMD_SET/GET_MESSAGE_INTERVAL through the sim's commands). The sim builds what is due from a
/// [`Telemetry`] snapshot.
#[derive(Debug, Clone)]
pub struct Streams {
    schedules: Vec<StreamSchedule>,
    /// Earliest time any stream message is due, µs (nothing to look at before).
    next_due_us: u64,
    next_heartbeat_us: u64,
    /// Scratch for one link's due ids (no allocation per step).
    ids: Vec<u32>,
}

impl Streams {
    pub fn new(n_links: usize) -> Self {
        Streams {
            schedules: (0..n_links.max(1)).map(StreamSchedule::new).collect(),
            next_due_us: BOOT_MS * 1000,
            next_heartbeat_us: BOOT_MS * 1000,
            ids: Vec::new(),
        }
    }

    /// Whether the 1 Hz HEARTBEAT is due at `now_us` (first at boot, then every second).
    pub fn heartbeat_due(&mut self, now_us: u64) -> bool {
        if now_us < self.next_heartbeat_us {
            return false;
        }
        self.next_heartbeat_us += HEARTBEAT_PERIOD_US;
        true
    }

    /// (link, message id) of every stream message due at `now_us`, link by link, advancing their
    /// schedules.
    pub fn due(&mut self, now_us: u64, params: &ParamTable, out: &mut Vec<(usize, u32)>) {
        if now_us < self.next_due_us {
            return;
        }
        let mut next = u64::MAX;
        for (link, sched) in self.schedules.iter_mut().enumerate() {
            self.ids.clear();
            sched.due(now_us, params, &mut self.ids);
            out.extend(self.ids.iter().map(|&id| (link, id)));
            next = next.min(sched.next_due_us());
        }
        self.next_due_us = next;
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL on `link` ([`StreamSchedule::set_interval`]); false for a message
    /// it cannot stream or a link it does not have.
    pub fn set_interval(
        &mut self,
        link: usize,
        msg_id: u32,
        interval_us: i64,
        now_us: u64,
    ) -> bool {
        let ok = self
            .schedules
            .get_mut(link)
            .is_some_and(|s| s.set_interval(msg_id, interval_us, now_us));
        if ok {
            self.next_due_us = self.next_due_us.min(now_us);
        }
        ok
    }

    /// MESSAGE_INTERVAL of `msg_id` on `link`, as MAV_CMD_GET_MESSAGE_INTERVAL answers (HEARTBEAT: 1 s).
    pub fn message_interval(&self, link: usize, msg_id: u32, params: &ParamTable) -> MavMessage {
        let interval_us = if msg_id == HEARTBEAT_DATA::ID {
            HEARTBEAT_PERIOD_US as i32
        } else {
            self.schedules
                .get(link)
                .map(|s| s.interval_us(msg_id, params))
                .unwrap_or(0)
        };
        MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
            interval_us,
            message_id: msg_id as u16,
        })
    }

    /// Streams `msg_id` on every link at a sensor's own rate `hz` ([`StreamSchedule::add_sensor`]).
    pub fn add_sensor(&mut self, msg_id: u32, hz: f64) {
        for s in &mut self.schedules {
            s.add_sensor(msg_id, hz);
        }
    }

    /// When `msg_id` was sent on `link` before the latest time, µs ([`StreamSchedule::previous_sent_us`]).
    pub fn previous_sent_us(&self, link: usize, msg_id: u32) -> Option<u64> {
        self.schedules
            .get(link)
            .and_then(|s| s.previous_sent_us(msg_id))
    }

    /// A rate changed: the messages of `stream` (None: all) on `link` (None: every link) restart now.
    pub fn restart(&mut self, link: Option<usize>, stream: Option<Stream>, now_us: u64) {
        for (i, s) in self.schedules.iter_mut().enumerate() {
            if link.is_none_or(|l| l == i) {
                s.restart_stream(stream, now_us);
            }
        }
        self.next_due_us = self.next_due_us.min(now_us);
    }

    /// REQUEST_DATA_STREAM addressed to `us` (deprecated in MAVLink; ArduSub and most GCSs still use
    /// it): sets the `SRn_*` rate of the stream (or all) on the link it came in on, and restarts it.
    /// Any other message is left alone.
    #[allow(deprecated)]
    pub fn handle(
        &mut self,
        from: Sender,
        msg: &MavMessage,
        now_us: u64,
        us: Addressee,
        params: &mut ParamTable,
        counters: &mut TrafficCounters,
    ) {
        let MavMessage::REQUEST_DATA_STREAM(m) = msg else {
            return;
        };
        if !us.check(m.target_system, m.target_component, counters) {
            return;
        }
        let hz = if m.start_stop == 0 {
            0.0
        } else {
            m.req_message_rate as f32
        };
        let stream = match m.req_stream_id {
            MavDataStream::MAV_DATA_STREAM_ALL => None,
            MavDataStream::MAV_DATA_STREAM_RAW_SENSORS => Some(Stream::RawSens),
            MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS => Some(Stream::ExtStat),
            MavDataStream::MAV_DATA_STREAM_RC_CHANNELS => Some(Stream::RcChan),
            MavDataStream::MAV_DATA_STREAM_RAW_CONTROLLER => Some(Stream::RawCtrl),
            MavDataStream::MAV_DATA_STREAM_POSITION => Some(Stream::Position),
            MavDataStream::MAV_DATA_STREAM_EXTRA1 => Some(Stream::Extra1),
            MavDataStream::MAV_DATA_STREAM_EXTRA2 => Some(Stream::Extra2),
            MavDataStream::MAV_DATA_STREAM_EXTRA3 => Some(Stream::Extra3),
        };
        match stream {
            Some(s) => params.set_stream_hz(from.link, s, hz),
            None => {
                for s in Stream::ALL {
                    params.set_stream_hz(from.link, s, hz);
                }
            }
        }
        self.restart(Some(from.link), stream, now_us);
    }
}

/// What the telemetry reports, taken by the sim of itself at one instant of simulated time
/// ([`crate::sim::Sim::telemetry`]). Plain data: the builders below only encode it.
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// Simulated time since boot, µs.
    pub time_us: u64,
    pub armed: bool,
    /// ArduSub mode number (HEARTBEAT custom_mode).
    pub mode: u32,
    /// A vehicle failsafe is active, or the boot-time battery check still fails.
    pub critical: bool,
    /// Boot not finished: the battery monitor is not yet healthy.
    pub booting: bool,
    /// The AHRS view (attitude, rates, depth).
    pub estimate: Estimate,
    /// The navigation's position, m, and velocity, m/s, in local NED: what LOCAL_POSITION_NED
    /// and GLOBAL_POSITION_INT report (the truth on `perfect`).
    pub pos_ned_m: [f64; 3],
    pub vel_ned_mps: [f64; 3],
    /// The truth, for SIMSTATE and SIM_STATE.
    pub truth: TruthTelemetry,
    /// SIMSTATE and SIM_STATE are sent (`[navigation] stream_truth`, default true).
    pub stream_truth: bool,
    /// The EKF has a position: LOCAL_POSITION_NED and GPS_GLOBAL_ORIGIN may be sent.
    pub position_available: bool,
    /// Odometry noise drawn by the sim for this LOCAL_POSITION_NED (position m, velocity
    /// m/s; north and east), one seeded draw per sample sent.
    pub odom_noise_ned: Option<([f64; 2], [f64; 2])>,
    pub pwm: [u16; 6],
    pub channels: [u16; N_CHANNELS],
    pub pilot_gain: f64,
    /// Throttle demand of the last step, −1..1 (VFR_HUD throttle).
    pub throttle_demand: f64,
    pub battery_voltage_v: f64,
    pub battery_current_a: f64,
    /// Origin of LOCAL_POSITION_NED, degrees, and the water surface above MSL, m.
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
    pub origin_alt_m: f64,
    /// Unix time at boot, µs (0: not known).
    pub unix_start_us: u64,
}

/// The truth as ArduPilot SITL's `sitl_fdm` state has it, for SIMSTATE and SIM_STATE.
#[derive(Debug, Clone, Copy, Default)]
pub struct TruthTelemetry {
    /// Position, m, and velocity, m/s, in local NED.
    pub pos_ned_m: [f64; 3],
    pub vel_ned_mps: [f64; 3],
    /// Attitude body (FRD) → NED as a quaternion w, x, y, z.
    pub quat_wxyz: [f64; 4],
    pub roll_rad: f64,
    pub pitch_rad: f64,
    /// Heading, rad in −π..π (SITL wraps `yawDeg` to −180..180).
    pub yaw_rad: f64,
    /// What the accelerometers read: specific force in the body frame, m/s² (−g on z at rest).
    pub accel_body_mps2: [f64; 3],
    /// Body rates p, q, r, rad/s.
    pub rate_body_rps: [f64; 3],
}

impl Telemetry {
    fn time_boot_ms(&self) -> u32 {
        (self.time_us / 1000) as u32
    }
}

/// HEARTBEAT as ArduSub sends it: SUBMARINE, ARDUPILOTMEGA, custom_mode = mode number,
/// base_mode 81 disarmed / 209 armed, system_status CRITICAL in failsafe (and while the
/// boot-time battery check fails), ACTIVE armed, else STANDBY.
pub fn heartbeat(t: &Telemetry) -> MavMessage {
    let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
        | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
    if t.armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    let status = if t.critical {
        MavState::MAV_STATE_CRITICAL
    } else if t.armed {
        MavState::MAV_STATE_ACTIVE
    } else {
        MavState::MAV_STATE_STANDBY
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: t.mode,
        mavtype: MavType::MAV_TYPE_SUBMARINE,
        autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: base,
        system_status: status,
        mavlink_version: 3,
    })
}

/// Surface pressure, hPa.
const SURFACE_PRESSURE_HPA: f64 = 1013.25;
/// Fresh water (ArduSub BARO_SPEC_GRAV 1.0, kg/m³ × g).
const WATER_RHO_G: f64 = 997.0 * 9.80665;

/// The EKF origin as GPS_GLOBAL_ORIGIN reports it: the configured one at 10⁻⁷ degree, as
/// ArduPilot stores a `Location`.
pub fn origin(t: &Telemetry) -> geodesy::GeoOrigin {
    geodesy::GeoOrigin {
        lat_deg: t.origin_lat_deg,
        lon_deg: t.origin_lon_deg,
    }
    .quantized_e7()
}

/// Position about the origin as lat/lon in 1e-7 degrees, on the WGS84 tangent plane (the
/// frame the planner and the companion place lon/lat workspaces in).
pub fn ned_to_latlon_e7(t: &Telemetry, north_m: f64, east_m: f64) -> (i32, i32) {
    let (lon, lat) = geodesy::TangentPlane::new(origin(t)).to_geodetic(north_m, east_m);
    (geodesy::deg_to_e7(lat), geodesy::deg_to_e7(lon))
}

/// Builds telemetry message `id` from a snapshot; `None` when it cannot be sent now
/// (LOCAL_POSITION_NED before a position is available) or is not telemetry.
pub fn build(id: u32, sim: &Telemetry) -> Option<MavMessage> {
    let t_ms = sim.time_boot_ms();
    let est = sim.estimate;
    let pos = sim.pos_ned_m;
    let vel_ned = sim.vel_ned_mps;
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
            if sim.booting {
                health.remove(S::MAV_SYS_STATUS_SENSOR_BATTERY);
            }
            let mut enabled = present;
            if !sim.armed {
                enabled.remove(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS);
            }
            MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: present,
                onboard_control_sensors_enabled: enabled,
                onboard_control_sensors_health: health,
                load: 120,
                voltage_battery: (sim.battery_voltage_v * 1000.0) as u16,
                current_battery: (sim.battery_current_a * 100.0) as i16,
                battery_remaining: 100,
                ..Default::default()
            })
        }
        NAMED_VALUE_FLOAT_DATA::ID => MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
            time_boot_ms: t_ms,
            value: sim.pilot_gain as f32,
            name: "PilotGain".into(),
        }),
        SERVO_OUTPUT_RAW_DATA::ID => {
            let p = sim.pwm;
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                time_usec: sim.time_us as u32,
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
            let c = sim.channels;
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
            let (lat, lon) = if sim.position_available {
                ned_to_latlon_e7(sim, pos[0], pos[1])
            } else {
                (0, 0)
            };
            let alt_mm = ((sim.origin_alt_m - est.depth_m) * 1000.0).round() as i32;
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
            if !sim.position_available {
                return None;
            }
            let (np, nv) = sim.odom_noise_ned.unwrap_or_default();
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: (pos[0] + np[0]) as f32,
                y: (pos[1] + np[1]) as f32,
                // Depth comes from the pressure sensor: no odometry noise on it.
                z: pos[2] as f32,
                vx: (vel_ned[0] + nv[0]) as f32,
                vy: (vel_ned[1] + nv[1]) as f32,
                vz: vel_ned[2] as f32,
            })
        }
        GPS_GLOBAL_ORIGIN_DATA::ID => {
            if !sim.position_available {
                return None;
            }
            MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                latitude: origin(sim).to_e7().0,
                longitude: origin(sim).to_e7().1,
                altitude: (sim.origin_alt_m * 1000.0).round() as i32,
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
        // SITL's `SIM::simstate_send`: attitude, accelerometer, body rates, lat/lng in degE7.
        SIMSTATE_DATA::ID if !sim.stream_truth => return None,
        SIM_STATE_DATA::ID if !sim.stream_truth => return None,
        SIMSTATE_DATA::ID => {
            let tr = &sim.truth;
            let (lat, lng) = ned_to_latlon_e7(sim, tr.pos_ned_m[0], tr.pos_ned_m[1]);
            MavMessage::SIMSTATE(SIMSTATE_DATA {
                roll: tr.roll_rad as f32,
                pitch: tr.pitch_rad as f32,
                yaw: tr.yaw_rad as f32,
                xacc: tr.accel_body_mps2[0] as f32,
                yacc: tr.accel_body_mps2[1] as f32,
                zacc: tr.accel_body_mps2[2] as f32,
                xgyro: tr.rate_body_rps[0] as f32,
                ygyro: tr.rate_body_rps[1] as f32,
                zgyro: tr.rate_body_rps[2] as f32,
                lat,
                lng,
            })
        }
        // SITL's `SIM::sim_state_send`. Its float lat/lon carry degE7 as SITL fills them
        // (`state.latitude*1.0e7`, where common.xml says degrees); alt is above MSL; no
        // position accuracy (0). The lat_int/lon_int extensions are sent only when mavlink is
        // built with message extensions (the workspace is not): receivers see 0.
        SIM_STATE_DATA::ID => {
            let tr = &sim.truth;
            let (lat, lon) = ned_to_latlon_e7(sim, tr.pos_ned_m[0], tr.pos_ned_m[1]);
            let q = tr.quat_wxyz;
            MavMessage::SIM_STATE(SIM_STATE_DATA {
                q1: q[0] as f32,
                q2: q[1] as f32,
                q3: q[2] as f32,
                q4: q[3] as f32,
                roll: tr.roll_rad as f32,
                pitch: tr.pitch_rad as f32,
                yaw: tr.yaw_rad as f32,
                xacc: tr.accel_body_mps2[0] as f32,
                yacc: tr.accel_body_mps2[1] as f32,
                zacc: tr.accel_body_mps2[2] as f32,
                xgyro: tr.rate_body_rps[0] as f32,
                ygyro: tr.rate_body_rps[1] as f32,
                zgyro: tr.rate_body_rps[2] as f32,
                lat: lat as f32,
                lon: lon as f32,
                alt: (sim.origin_alt_m - tr.pos_ned_m[2]) as f32,
                std_dev_horz: 0.0,
                std_dev_vert: 0.0,
                vn: tr.vel_ned_mps[0] as f32,
                ve: tr.vel_ned_mps[1] as f32,
                vd: tr.vel_ned_mps[2] as f32,
                ..Default::default()
            })
        }
        VFR_HUD_DATA::ID => MavMessage::VFR_HUD(VFR_HUD_DATA {
            airspeed: 0.0,
            groundspeed: vel_ned[0].hypot(vel_ned[1]) as f32,
            alt: (sim.origin_alt_m - est.depth_m) as f32,
            climb: -vel_ned[2] as f32,
            heading: est.yaw_rad.to_degrees().rem_euclid(360.0) as i16,
            throttle: ((sim.throttle_demand * 50.0 + 50.0).round()) as u16,
        }),
        SYSTEM_TIME_DATA::ID => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: if sim.unix_start_us > 0 {
                sim.unix_start_us + sim.time_us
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

    #[test]
    fn default_rates_are_ardusubs() {
        let params = ParamTable::new(1);
        let mut sched = StreamSchedule::new(0);
        let mut counts = std::collections::HashMap::<u32, u32>::new();
        let mut due = Vec::new();
        // Ten simulated seconds in 10 ms ticks, after boot.
        for k in 0..1000u64 {
            due.clear();
            sched.due(BOOT_MS * 1000 + k * 10_000, &params, &mut due);
            for id in &due {
                *counts.entry(*id).or_default() += 1;
            }
        }
        assert_eq!(counts[&ATTITUDE_DATA::ID], 100);
        assert_eq!(
            counts[&SIMSTATE_DATA::ID],
            100,
            "SIMSTATE in EXTRA1 beside ATTITUDE"
        );
        assert!(
            !counts.contains_key(&SIM_STATE_DATA::ID),
            "SIM_STATE only on request"
        );
        assert_eq!(counts[&LOCAL_POSITION_NED_DATA::ID], 30);
        assert_eq!(counts[&SYS_STATUS_DATA::ID], 20);
        assert_eq!(counts[&SERVO_OUTPUT_RAW_DATA::ID], 20);
        assert_eq!(counts[&SYSTEM_TIME_DATA::ID], 30);
        // Position is not available at boot: LOCAL_POSITION_NED is not built.
        let t = Telemetry::default();
        assert!(build(LOCAL_POSITION_NED_DATA::ID, &t).is_none());
        assert!(build(ATTITUDE_DATA::ID, &t).is_some());
    }

    #[test]
    fn message_interval_overrides_and_restores() {
        let params = ParamTable::new(1);
        let mut sched = StreamSchedule::new(0);
        let id = LOCAL_POSITION_NED_DATA::ID;
        assert_eq!(sched.interval_us(id, &params), 333_333);
        assert!(sched.set_interval(id, 50_000, 2_000_000));
        assert_eq!(sched.interval_us(id, &params), 50_000);
        let mut n = 0;
        let mut due = Vec::new();
        for k in 1..=100u64 {
            due.clear();
            sched.due(2_000_000 + k * 10_000, &params, &mut due);
            n += due.iter().filter(|&&d| d == id).count();
        }
        assert_eq!(n, 20, "20 Hz over one second");
        sched.set_interval(id, -1, 3_000_000);
        assert_eq!(sched.interval_us(id, &params), -1);
        sched.set_interval(id, 0, 3_000_000);
        assert_eq!(sched.interval_us(id, &params), 333_333);
        assert!(!sched.set_interval(HEARTBEAT_DATA::ID + 9999, 1000, 0));
        assert_eq!(sched.interval_us(9999, &params), 0);
    }

    /// SIM_STATE is in no stream: disabled until SET_MESSAGE_INTERVAL asks for it, then at
    /// that interval, and off again at 0 (its default).
    #[test]
    fn sim_state_streams_only_at_an_interval_asked_for() {
        let params = ParamTable::new(1);
        let mut sched = StreamSchedule::new(0);
        let id = SIM_STATE_DATA::ID;
        assert_eq!(sched.interval_us(id, &params), -1);
        let count = |sched: &mut StreamSchedule, from_us: u64| {
            let mut due = Vec::new();
            let mut n = 0;
            for k in 1..=100u64 {
                due.clear();
                sched.due(from_us + k * 10_000, &params, &mut due);
                n += due.iter().filter(|&&d| d == id).count();
            }
            n
        };
        assert_eq!(count(&mut sched, 2_000_000), 0);
        assert!(sched.set_interval(id, 100_000, 3_000_000));
        assert_eq!(count(&mut sched, 3_000_000), 10, "10 Hz over one second");
        sched.set_interval(id, 0, 4_000_000);
        assert_eq!(count(&mut sched, 4_000_000), 0);
        // REQUEST_MESSAGE builds it from any snapshot that streams the truth, and neither
        // SIM_STATE nor SIMSTATE from one that does not (`[navigation] stream_truth = false`).
        let truth = Telemetry {
            stream_truth: true,
            ..Default::default()
        };
        assert!(build(id, &truth).is_some());
        assert!(build(SIMSTATE_DATA::ID, &truth).is_some());
        assert!(build(id, &Telemetry::default()).is_none());
        assert!(build(SIMSTATE_DATA::ID, &Telemetry::default()).is_none());
    }

    /// Samples fall on boot + k·interval whenever the request arrives, so that two runs
    /// whose clients asked at different moments sample at the same instants.
    #[test]
    fn message_interval_keeps_its_phase_whenever_it_is_asked_for() {
        let params = ParamTable::new(1);
        let id = LOCAL_POSITION_NED_DATA::ID;
        let times = |asked_us: u64| {
            let mut sched = StreamSchedule::new(0);
            sched.set_interval(id, 50_000, asked_us);
            let mut due = Vec::new();
            let mut t = Vec::new();
            for k in 0..2000u64 {
                let now = asked_us + k * 2_500;
                due.clear();
                sched.due(now, &params, &mut due);
                if due.contains(&id) && now >= 3_000_000 {
                    t.push(now);
                }
            }
            t[..10].to_vec()
        };
        let a = times(1_002_500);
        assert_eq!(a, times(1_730_000));
        assert_eq!(a, times(2_000_000));
        assert!(a.iter().all(|t| (t - 1_000_000) % 50_000 == 0), "{a:?}");
    }

    #[test]
    fn heartbeat_fields_match_ardusub() {
        let mut t = Telemetry {
            mode: 19,
            critical: true,
            booting: true,
            ..Default::default()
        };
        let MavMessage::HEARTBEAT(hb) = heartbeat(&t) else {
            panic!()
        };
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_SUBMARINE);
        assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
        assert_eq!(hb.custom_mode, 19);
        assert_eq!(hb.base_mode.bits(), 81);
        assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL, "boot");
        t.armed = true;
        t.critical = false;
        let MavMessage::HEARTBEAT(hb) = heartbeat(&t) else {
            panic!()
        };
        assert_eq!(hb.base_mode.bits(), 209);
        assert_eq!(hb.system_status, MavState::MAV_STATE_ACTIVE);
    }
}
