//! The whole emulated vehicle: physics state, environment, autopilot, failsafes, parameters
//! and telemetry schedules, advanced by [`Sim::step`] one physics period at a time.
//!
//! No wall clock and no sockets: MAVLink messages come in through [`Sim::handle`] and
//! everything the vehicle sends (replies, STATUSTEXT, HEARTBEAT, streams) collects in an
//! outbox that [`Sim::drain_outbox`] empties. Time is simulated time only, so tests run it
//! as fast as they like and get the same result. Telemetry is encoded by [`streams`] from a
//! [`Telemetry`] snapshot the sim takes of itself.
//!
//! Lockstep (SIM_LOCKSTEP = 1) is decided here too, on simulated time alone: the sender of
//! the PARAM_SET that turned it on is the client; each LOCAL_POSITION_NED sent to it opens a
//! sample that its next setpoint (MANUAL_CONTROL or RC_CHANNELS_OVERRIDE) closes, and
//! [`Sim::lockstep_hold`] says when time must not advance. Waiting for that on the wall
//! clock, and giving up, is the server's part.

use crate::autopilot::failsafe::{
    Failsafe, FailsafeAction, GCS_CHECK_PERIOD_MS, PILOT_CHECK_PERIOD_MS,
};
use crate::autopilot::param_table::{P, ParamTable, Stream};
use crate::autopilot::{
    Autopilot, ButtonAction, Estimate, FORCE_ARM_MAGIC, Joystick, N_CHANNELS, NEUTRAL_CHANNELS,
    PWM_TRIM, Sticks, Text,
};
use crate::model::environment::Environment;
use crate::model::mixer::{self, PWM_DISARMED};
use crate::model::params::VehicleParams;
use crate::model::physics::{Model, VehicleState};
use crate::protocol::streams::{self, BOOT_MS, HEARTBEAT_PERIOD_US, StreamSchedule, Telemetry};
use mavedge::{SigningKey, TrafficCounters};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, Message, MessageData};
use std::collections::HashMap;

/// Everything that fixes a run besides the vehicle parameters (current, odometry noise
/// and seed are in `VehicleParams::environment`; the physics rate in its `integrator`).
#[derive(Debug, Clone)]
pub struct SimConfig {
    /// SYSID_THISMAV at boot.
    pub sysid: u8,
    /// Component id of the autopilot (MAV_COMP_ID_AUTOPILOT1 = 1).
    pub compid: u8,
    /// Number of MAVLink links (one stream schedule and `SRn_*` set each).
    pub n_links: usize,
    /// Origin of LOCAL_POSITION_NED, degrees (default: ArduPilot SITL's CMAC home).
    pub origin_lat_deg: f64,
    pub origin_lon_deg: f64,
    /// Altitude of the water surface above MSL, m.
    pub origin_alt_m: f64,
    /// Depth of the vehicle at boot, m.
    pub home_depth_m: f64,
    /// SIM_POS_DELAY at boot, s: LOCAL_POSITION_NED only after this (SITL: ~41 s).
    pub pos_delay_s: f64,
    /// Reported as SIM_SPEEDUP (0 = as fast as possible).
    pub speedup: f64,
    /// Unix time at boot for SYSTEM_TIME, µs (0: not known, as before GPS time).
    pub unix_start_us: u64,
    /// SIM_LOCKSTEP at boot: hold at boot until a lockstep client announces itself.
    pub lockstep: bool,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            sysid: 1,
            compid: 1,
            n_links: 1,
            origin_lat_deg: -35.363_261,
            origin_lon_deg: 149.165_230,
            origin_alt_m: 0.0,
            home_depth_m: 0.0,
            pos_delay_s: 41.0,
            speedup: 1.0,
            unix_start_us: 0,
            lockstep: false,
        }
    }
}

/// A message for the links: `link` None = every link (STATUSTEXT, HEARTBEAT, PARAM_VALUE
/// after a change), Some(i) = the link a request came in on, or its streams.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub link: Option<usize>,
    pub msg: MavMessage,
}

/// PARAM_VALUEs of a PARAM_REQUEST_LIST sent per [`PARAM_SEND_PERIOD_US`] on a link:
/// ArduPilot's `queued_param_send` sends at most 5 per call on a link without flow control
/// (and at most 30 % of the link's bandwidth), so a request never becomes a burst.
pub const PARAM_SEND_MAX: usize = 5;
/// Period of the parameter stream, µs of simulated time (500 PARAM_VALUE/s at most).
pub const PARAM_SEND_PERIOD_US: u64 = 10_000;
/// PARAM_REQUEST_READs answered per link at one simulated instant: ArduPilot queues at most
/// 20 (`param_requests(20)`) and drops requests beyond.
pub const PARAM_READS_PER_INSTANT: u32 = 20;

/// A SETUP_SIGNING the vehicle accepted, for the server to install on every link.
#[derive(Debug, Clone, PartialEq)]
pub struct SigningSetup {
    pub key: SigningKey,
    pub initial_timestamp: u64,
    /// The link it came in on.
    pub link: usize,
}

impl SigningSetup {
    /// All-zero key and timestamp: signing off (ArduPilot's `load_signing_key`).
    pub fn disables(&self) -> bool {
        self.key.is_zero() && self.initial_timestamp == 0
    }
}

/// Why simulated time must not advance now (SIM_LOCKSTEP = 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// A LOCAL_POSITION_NED went to the client and its setpoint has not arrived.
    Sample,
    /// Booted with lockstep on and no client has announced itself yet.
    Client,
}

/// Lockstep protocol state: who the client is and whether a sample awaits its answer.
#[derive(Debug, Clone, Default)]
struct Lockstep {
    /// (link, system id, component id) of the sender of the PARAM_SET SIM_LOCKSTEP = 1.
    client: Option<(usize, u32, u8)>,
    sample_open: bool,
    /// The open sample, to send again if it seems lost (the client drops duplicates).
    sample: Option<MavMessage>,
    /// Samples the client answered, and announcements (the server watches it move).
    answers: u64,
}

/// RC overrides per channel, with the time each was last set.
#[derive(Debug, Clone, Default)]
struct RcOverrides {
    chans: [Option<(u16, u64)>; N_CHANNELS],
}

impl RcOverrides {
    fn set_all(&mut self, c: [u16; N_CHANNELS], now_ms: u64) {
        for (slot, v) in self.chans.iter_mut().zip(c) {
            *slot = Some((v, now_ms));
        }
    }

    /// Effective channels: an override while valid (RC_OVERRIDE_TIME), else neutral — a
    /// BlueROV2 has no RC receiver behind the overrides.
    fn channels(&self, now_ms: u64, override_time_s: f32) -> [u16; N_CHANNELS] {
        let mut out = NEUTRAL_CHANNELS;
        if override_time_s == 0.0 {
            return out;
        }
        for (o, slot) in out.iter_mut().zip(&self.chans) {
            if let Some((v, t)) = *slot {
                let valid = override_time_s < 0.0
                    || (now_ms.saturating_sub(t) as f64) < override_time_s as f64 * 1000.0;
                if valid {
                    *o = v;
                }
            }
        }
        out
    }
}

/// The emulated vehicle.
#[derive(Debug)]
pub struct Sim {
    pub cfg: SimConfig,
    pub params: ParamTable,
    pub vehicle: VehicleParams,
    model: Model,
    pub env: Environment,
    pub state: VehicleState,
    pub autopilot: Autopilot,
    pub joystick: Joystick,
    pub failsafe: Failsafe,
    /// Thruster PWMs of the last step (SERVO_OUTPUT_RAW).
    pub pwm: [u16; 6],
    /// Bad and good traffic seen by the message handlers.
    pub counters: TrafficCounters,
    rc: RcOverrides,
    time_us: u64,
    dt_us: u64,
    next_pilot_check_us: u64,
    next_gcs_check_us: u64,
    next_heartbeat_us: u64,
    next_stream_us: u64,
    schedules: Vec<StreamSchedule>,
    position_announced: bool,
    lockstep: Lockstep,
    outbox: Vec<Outgoing>,
    texts: Vec<Text>,
    due_scratch: Vec<u32>,
    /// The mission protocol's storage side (upload, download, clear).
    pub mission: crate::protocol::mission_store::MissionStore,
    /// Per link: the index of the next PARAM_VALUE of a PARAM_REQUEST_LIST, if one is
    /// being sent.
    param_stream: Vec<Option<usize>>,
    next_param_send_us: u64,
    /// Per link: (simulated instant, PARAM_REQUEST_READs answered at it).
    param_reads: Vec<(u64, u32)>,
    /// (link, message id) → simulated instant a MAV_CMD_REQUEST_MESSAGE was last answered:
    /// requests for the same message at one instant get one message, as ArduPilot's
    /// deferred-message bitmask sends a pushed message once.
    requested_at: HashMap<(usize, u32), u64>,
    signing_setup: Option<SigningSetup>,
}

impl Sim {
    pub fn new(cfg: SimConfig, vehicle: VehicleParams) -> Self {
        let mut params = ParamTable::new(cfg.n_links);
        params.set_internal(P::SysidThismav, cfg.sysid as f32);
        let e = &vehicle.environment;
        params.set_internal(P::SimCurrentN, e.current_ned_mps[0] as f32);
        params.set_internal(P::SimCurrentE, e.current_ned_mps[1] as f32);
        params.set_internal(P::SimCurrentD, e.current_ned_mps[2] as f32);
        params.set_internal(P::SimCurrentVar, e.current_variation_mps as f32);
        params.set_internal(P::SimOdomNoise, e.odometry_pos_noise_std_m as f32);
        params.set_internal(P::SimPosDelay, cfg.pos_delay_s as f32);
        params.set_internal(P::SimSpeedup, cfg.speedup as f32);
        params.set_internal(P::SimLockstep, if cfg.lockstep { 1.0 } else { 0.0 });
        let env = Environment::new(&vehicle.environment);
        let model = Model::new(&vehicle);
        let state = VehicleState::at_rest(nalgebra::Vector3::new(0.0, 0.0, cfg.home_depth_m), 0.0);
        let dt_us = (model.dt_s() * 1.0e6).round().max(1.0) as u64;
        let joystick = Joystick::new(&params);
        let n_links = cfg.n_links.max(1);
        let schedules = (0..n_links).map(StreamSchedule::new).collect();
        Sim {
            cfg,
            params,
            vehicle,
            model,
            env,
            state,
            autopilot: Autopilot::new(),
            joystick,
            failsafe: Failsafe::new(),
            pwm: [PWM_DISARMED; 6],
            counters: TrafficCounters::default(),
            rc: RcOverrides::default(),
            time_us: 0,
            dt_us,
            next_pilot_check_us: 0,
            next_gcs_check_us: 0,
            next_heartbeat_us: BOOT_MS * 1000,
            next_stream_us: BOOT_MS * 1000,
            schedules,
            position_announced: false,
            lockstep: Lockstep::default(),
            outbox: Vec::new(),
            texts: Vec::new(),
            due_scratch: Vec::new(),
            mission: Default::default(),
            param_stream: vec![None; n_links],
            next_param_send_us: 0,
            param_reads: vec![(u64::MAX, 0); n_links],
            requested_at: HashMap::new(),
            signing_setup: None,
        }
    }

    /// Lengths of the sim's growable state: outbox, pending STATUSTEXTs, answered
    /// REQUEST_MESSAGEs, stored mission items. Each is bounded (drained every step, one
    /// entry per link and message id, MAX_ITEMS); the fuzz tests check it under attack.
    pub fn state_sizes(&self) -> [usize; 4] {
        [
            self.outbox.len(),
            self.texts.len(),
            self.requested_at.len(),
            self.mission.items().len(),
        ]
    }

    /// A SETUP_SIGNING accepted since the last call: the server installs it on its links.
    pub fn take_signing_setup(&mut self) -> Option<SigningSetup> {
        self.signing_setup.take()
    }

    /// Whether a PARAM_REQUEST_LIST is still being answered on `link`.
    pub fn param_list_pending(&self, link: usize) -> bool {
        self.param_stream.get(link).is_some_and(|s| s.is_some())
    }

    /// Simulated time since boot, µs.
    pub fn time_us(&self) -> u64 {
        self.time_us
    }

    /// Simulated time since boot, ms (`time_boot_ms` of every message).
    pub fn time_boot_ms(&self) -> u32 {
        (self.time_us / 1000) as u32
    }

    fn now_ms(&self) -> u64 {
        self.time_us / 1000
    }

    /// Physics period, µs.
    pub fn dt_us(&self) -> u64 {
        self.dt_us
    }

    /// The header of everything the vehicle sends (the sequence is set by the link).
    pub fn header(&self) -> MavHeader {
        MavHeader {
            system_id: self.params.get(P::SysidThismav) as u32,
            component_id: self.cfg.compid,
            sequence: 0,
        }
    }

    /// During boot the battery monitor is not yet healthy (arming refused, status CRITICAL).
    pub fn booting(&self) -> bool {
        self.now_ms() < crate::autopilot::BATTERY_HEALTHY_AFTER_MS
    }

    /// Whether the "EKF" has a position (LOCAL_POSITION_NED is sent).
    pub fn position_available(&self) -> bool {
        self.time_us as f64 >= self.params.get(P::SimPosDelay) as f64 * 1.0e6
    }

    /// Effective RC channels now (overrides while valid, else neutral).
    pub fn channels(&self) -> [u16; N_CHANNELS] {
        self.rc
            .channels(self.now_ms(), self.params.get(P::RcOverrideTime))
    }

    /// Velocity in NED, m/s.
    pub fn vel_ned_mps(&self) -> [f64; 3] {
        let v = self.state.vel_body;
        let n = self.state.att * nalgebra::Vector3::new(v[0], v[1], v[2]);
        [n.x, n.y, n.z]
    }

    /// The AHRS view of the truth state.
    pub fn estimate(&self) -> Estimate {
        let (roll, pitch, yaw) = self.state.att.euler_angles();
        let v = self.state.vel_body;
        Estimate {
            roll_rad: roll,
            pitch_rad: pitch,
            yaw_rad: yaw,
            rates_radps: [v[3], v[4], v[5]],
            depth_m: self.state.pos_ned_m.z,
            vel_down_mps: self.vel_ned_mps()[2],
        }
    }

    /// One draw of odometry noise (position m, velocity m/s; NED), seeded.
    pub fn odom_noise(&mut self) -> (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>) {
        self.env.odometry_noise()
    }

    /// The snapshot the telemetry is encoded from (no odometry noise drawn).
    pub fn telemetry(&self) -> Telemetry {
        let p = self.state.pos_ned_m;
        Telemetry {
            time_us: self.time_us,
            armed: self.autopilot.armed,
            mode: self.autopilot.mode.number(),
            critical: self.failsafe.any_active() || self.booting(),
            booting: self.booting(),
            estimate: self.estimate(),
            pos_ned_m: [p.x, p.y, p.z],
            vel_ned_mps: self.vel_ned_mps(),
            position_available: self.position_available(),
            odom_noise_ned: None,
            pwm: self.pwm,
            channels: self.channels(),
            pilot_gain: self.joystick.gain,
            throttle_demand: self.autopilot.last_demand.throttle,
            battery_voltage_v: self.battery_voltage_v(),
            battery_current_a: self.battery_current_a(),
            origin_lat_deg: self.cfg.origin_lat_deg,
            origin_lon_deg: self.cfg.origin_lon_deg,
            origin_alt_m: self.cfg.origin_alt_m,
            unix_start_us: self.cfg.unix_start_us,
        }
    }

    /// Builds telemetry message `id` now; a LOCAL_POSITION_NED draws its odometry noise.
    fn build(&mut self, id: u32) -> Option<MavMessage> {
        let mut t = self.telemetry();
        if id == LOCAL_POSITION_NED_DATA::ID && t.position_available {
            let (np, nv) = self.odom_noise();
            t.odom_noise_ned = Some(([np.x, np.y], [nv.x, nv.y]));
        }
        streams::build(id, &t)
    }

    /// Whether simulated time must stop here until the lockstep client answers.
    pub fn lockstep_hold(&self) -> Option<Hold> {
        if self.params.get(P::SimLockstep) < 0.5 {
            return None;
        }
        match self.lockstep.client {
            Some(_) if self.lockstep.sample_open => Some(Hold::Sample),
            Some(_) => None,
            None if self.time_us >= BOOT_MS * 1000 => Some(Hold::Client),
            None => None,
        }
    }

    /// Whether lockstep is on with a client announced.
    pub fn has_lockstep_client(&self) -> bool {
        self.params.get(P::SimLockstep) >= 0.5 && self.lockstep.client.is_some()
    }

    /// Sends the open sample again (a datagram lost on a full socket buffer would otherwise
    /// stop the clock until the timeout). Same time stamp: the client ignores a duplicate.
    pub fn resend_sample(&mut self) {
        if let (Some((link, _, _)), true, Some(msg)) = (
            self.lockstep.client,
            self.lockstep.sample_open,
            self.lockstep.sample.clone(),
        ) {
            self.outbox.push(Outgoing {
                link: Some(link),
                msg,
            });
        }
    }

    /// Whether a message on `link` with `header` comes from the lockstep client.
    pub fn is_lockstep_client(&self, link: usize, header: &MavHeader) -> bool {
        self.params.get(P::SimLockstep) >= 0.5
            && self.lockstep.client == Some((link, header.system_id, header.component_id))
    }

    /// Samples answered by the lockstep client plus announcements: it moves whenever the
    /// client shows it is there.
    pub fn lockstep_answers(&self) -> u64 {
        self.lockstep.answers
    }

    /// Queues a STATUSTEXT on every link (for what the server decides, e.g. lockstep given
    /// up after a timeout).
    pub fn say(&mut self, severity: MavSeverity, text: &str) {
        self.texts.push(Text::new(severity, text));
        self.flush_texts();
    }

    /// Queues a HEARTBEAT now, outside its 1 Hz schedule: while held waiting for a lockstep
    /// client, so that a client that starts after the emulator finds it.
    pub fn heartbeat_now(&mut self) {
        self.outbox.push(Outgoing {
            link: None,
            msg: streams::heartbeat(&self.telemetry()),
        });
    }

    /// A setpoint arrived: if it is the lockstep client's, it answers the open sample.
    fn lockstep_setpoint(&mut self, link: usize, header: &MavHeader) {
        if self.is_lockstep_client(link, header) {
            self.lockstep.sample_open = false;
            self.lockstep.answers += 1;
        }
    }

    pub fn battery_voltage_v(&self) -> f64 {
        16.0 - 0.02 * self.battery_current_a()
    }

    /// A rough T200 draw: ~17 A per thruster at full output, quadratic in output.
    pub fn battery_current_a(&self) -> f64 {
        0.4 + self
            .pwm
            .iter()
            .map(|&p| {
                let o = (p as f64 - 1500.0) / 400.0;
                17.0 * o * o
            })
            .sum::<f64>()
    }

    /// Advances one physics period: control at the channels, mixing, physics, then the
    /// failsafe checks, heartbeat and streams that fall due.
    pub fn step(&mut self) {
        let now_ms = self.now_ms();
        let dt_s = self.dt_us as f64 * 1e-6;
        let chans = self.channels();
        let est = self.estimate();
        let demand =
            self.autopilot
                .update(now_ms, &chans, &est, self.joystick.gain, &self.params, dt_s);
        self.pwm = if self.autopilot.armed {
            mixer::mix(&demand, mixer_params(&self.vehicle)).map(mixer::output_to_pwm)
        } else {
            [PWM_DISARMED; 6]
        };
        let sample = self.env.sample();
        self.state = self.model.step(&self.state, &self.pwm, &sample, dt_s);
        self.env.advance(dt_s);
        self.time_us += self.dt_us;
        self.run_timers();
    }

    /// Steps until simulated time reaches `t_us`.
    pub fn run_until(&mut self, t_us: u64) {
        while self.time_us < t_us {
            self.step();
        }
    }

    fn run_timers(&mut self) {
        let now_us = self.time_us;
        let now_ms = self.now_ms();
        if now_us >= self.next_pilot_check_us {
            self.next_pilot_check_us = now_us + PILOT_CHECK_PERIOD_MS * 1000;
            let actions = self
                .failsafe
                .check_pilot_input(now_ms, &self.params, &mut self.texts);
            self.apply_failsafe(&actions);
        }
        if now_us >= self.next_gcs_check_us {
            self.next_gcs_check_us = now_us + GCS_CHECK_PERIOD_MS * 1000;
            let actions = self.failsafe.check_gcs(
                now_ms,
                self.autopilot.armed,
                &self.params,
                &mut self.texts,
            );
            self.apply_failsafe(&actions);
        }
        if now_us >= self.next_heartbeat_us {
            self.next_heartbeat_us += HEARTBEAT_PERIOD_US;
            self.outbox.push(Outgoing {
                link: None,
                msg: streams::heartbeat(&self.telemetry()),
            });
        }
        if !self.position_announced && self.position_available() {
            self.position_announced = true;
            tracing::info!(now_ms, "position estimate available");
            self.texts.push(Text::new(
                MavSeverity::MAV_SEVERITY_INFO,
                "EKF3 IMU0 origin set",
            ));
            if let Some(m) = self.build(GPS_GLOBAL_ORIGIN_DATA::ID) {
                self.outbox.push(Outgoing { link: None, msg: m });
            }
        }
        self.flush_texts();
        if now_us >= self.next_stream_us {
            self.poll_streams();
        }
        if now_us >= self.next_param_send_us {
            self.next_param_send_us = now_us + PARAM_SEND_PERIOD_US;
            self.send_queued_params();
        }
    }

    /// The next few PARAM_VALUEs of each link's PARAM_REQUEST_LIST.
    fn send_queued_params(&mut self) {
        for link in 0..self.param_stream.len() {
            let Some(mut next) = self.param_stream[link] else {
                continue;
            };
            for _ in 0..PARAM_SEND_MAX {
                if next >= self.params.len() {
                    break;
                }
                let v = self.param_value(next);
                self.reply(link, v);
                next += 1;
            }
            self.param_stream[link] = (next < self.params.len()).then_some(next);
        }
    }

    fn poll_streams(&mut self) {
        let now_us = self.time_us;
        let mut schedules = std::mem::take(&mut self.schedules);
        let mut due = std::mem::take(&mut self.due_scratch);
        let mut next = u64::MAX;
        for (link, sched) in schedules.iter_mut().enumerate() {
            due.clear();
            sched.due(now_us, &self.params, &mut due);
            for &id in &due {
                if let Some(msg) = self.build(id) {
                    if id == LOCAL_POSITION_NED_DATA::ID
                        && self.lockstep.client.is_some_and(|(l, _, _)| l == link)
                    {
                        self.lockstep.sample_open = true;
                        self.lockstep.sample = Some(msg.clone());
                    }
                    self.outbox.push(Outgoing {
                        link: Some(link),
                        msg,
                    });
                }
            }
            next = next.min(sched.next_due_us());
        }
        self.schedules = schedules;
        self.due_scratch = due;
        self.next_stream_us = next;
    }

    fn flush_texts(&mut self) {
        for t in self.texts.drain(..) {
            tracing::info!(severity = ?t.severity, text = %t.text, "STATUSTEXT");
            self.outbox.push(Outgoing {
                link: None,
                msg: streams::statustext(&t),
            });
        }
    }

    fn apply_failsafe(&mut self, actions: &[FailsafeAction]) {
        let now_ms = self.now_ms();
        for a in actions {
            match *a {
                FailsafeAction::NeutralControls => self.rc.set_all(NEUTRAL_CHANNELS, now_ms),
                FailsafeAction::Disarm => {
                    self.autopilot.disarm(&mut self.texts);
                }
                FailsafeAction::SetMode(m) => {
                    let est = self.estimate();
                    if self
                        .autopilot
                        .set_mode(m.number(), &est, now_ms, &mut self.texts)
                        .is_err()
                    {
                        self.autopilot.disarm(&mut self.texts);
                    }
                }
            }
        }
    }

    /// Everything queued for the links since the last call.
    pub fn drain_outbox(&mut self) -> std::vec::Drain<'_, Outgoing> {
        self.outbox.drain(..)
    }

    /// Whether `target_system`/`target_component` address this vehicle (0 = broadcast).
    fn addressed(&mut self, target_system: u8, target_component: u8) -> bool {
        let ok = (target_system == 0 || target_system as f32 == self.params.get(P::SysidThismav))
            && (target_component == 0 || target_component == self.cfg.compid);
        if !ok {
            self.counters.wrong_target += 1;
            tracing::debug!(
                target_system,
                target_component,
                "message for another vehicle"
            );
        }
        ok
    }

    fn reply(&mut self, link: usize, msg: MavMessage) {
        self.outbox.push(Outgoing {
            link: Some(link),
            msg,
        });
    }

    /// Handles one received message, as ArduSub's `GCS_MAVLINK_Sub::handle_message` would.
    /// SET_MODE and REQUEST_DATA_STREAM are deprecated in MAVLink but ArduSub and most
    /// GCSs still use them.
    #[allow(deprecated)]
    pub fn handle(&mut self, link: usize, header: &MavHeader, msg: &MavMessage) {
        let now_ms = self.now_ms();
        let mygcs = self.params.get(P::SysidMygcs) as u32;
        let thismav = self.params.get(P::SysidThismav) as u32;
        if header.system_id == thismav && header.component_id == self.cfg.compid {
            // Our own traffic reflected back (e.g. a broadcast): ignore.
            return;
        }
        let (lat_e7, lon_e7) = geodesy::GeoOrigin {
            lat_deg: self.cfg.origin_lat_deg,
            lon_deg: self.cfg.origin_lon_deg,
        }
        .quantized_e7()
        .to_e7();
        self.mission.set_home_e7(lat_e7, lon_e7);
        let mut replies = self.mission.poll(now_ms);
        // Mission messages for another vehicle are not ours (ArduPilot routes them on).
        let for_us = match (msg.target_system_id(), msg.target_component_id()) {
            (Some(s), c) => {
                (s == 0 || s as f32 == self.params.get(P::SysidThismav))
                    && c.is_none_or(|c| c == 0 || c == self.cfg.compid)
            }
            (None, _) => true,
        };
        if for_us {
            replies.extend(self.mission.handle(header, msg, now_ms).unwrap_or_default());
        } else if crate::protocol::mission_store::is_mission_message(msg) {
            self.counters.wrong_target += 1;
        }
        for r in replies {
            self.reply(link, r);
        }
        match msg {
            MavMessage::HEARTBEAT(_) if header.system_id == mygcs => {
                self.failsafe.gcs_seen(now_ms);
            }
            MavMessage::MANUAL_CONTROL(m) => {
                self.lockstep_setpoint(link, header);
                if header.system_id != mygcs {
                    self.counters.wrong_sender += 1;
                    return;
                }
                if m.target as u32 != thismav {
                    self.counters.wrong_target += 1;
                    return;
                }
                if !(-1000..=1000).contains(&m.x)
                    || !(-1000..=1000).contains(&m.y)
                    || !(-1000..=1000).contains(&m.r)
                    || !(0..=1000).contains(&m.z)
                {
                    self.counters.out_of_range += 1;
                }
                let (chans, actions) = self.joystick.transform(
                    Sticks::new(m.x, m.y, m.z, m.r, m.buttons as u32),
                    now_ms,
                    &self.params,
                    &mut self.texts,
                );
                self.rc.set_all(chans, now_ms);
                self.failsafe.pilot_input_seen(now_ms);
                self.failsafe.gcs_seen(now_ms);
                for a in actions {
                    self.button(a);
                }
            }
            MavMessage::RC_CHANNELS_OVERRIDE(m) => {
                self.lockstep_setpoint(link, header);
                if header.system_id != mygcs {
                    self.counters.wrong_sender += 1;
                    return;
                }
                if !self.addressed(m.target_system, m.target_component) {
                    return;
                }
                let raw = [
                    m.chan1_raw,
                    m.chan2_raw,
                    m.chan3_raw,
                    m.chan4_raw,
                    m.chan5_raw,
                    m.chan6_raw,
                ];
                for (i, v) in raw.into_iter().enumerate() {
                    match v {
                        u16::MAX => {}
                        0 => self.rc.chans[i] = None,
                        v => {
                            if !(800..=2200).contains(&v) {
                                self.counters.out_of_range += 1;
                            }
                            self.rc.chans[i] = Some((v, now_ms));
                        }
                    }
                }
                self.failsafe.pilot_input_seen(now_ms);
            }
            MavMessage::COMMAND_LONG(c) => {
                if !self.addressed(c.target_system, c.target_component) {
                    return;
                }
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.param5, c.param6, c.param7,
                ];
                self.command(link, c.command, p);
            }
            MavMessage::COMMAND_INT(c) => {
                if !self.addressed(c.target_system, c.target_component) {
                    return;
                }
                let p = [
                    c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
                ];
                self.command(link, c.command, p);
            }
            MavMessage::SET_MODE(m) => {
                if !self.addressed(m.target_system, 0) {
                    return;
                }
                let result = if m
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                {
                    self.set_mode(m.custom_mode)
                } else {
                    MavResult::MAV_RESULT_UNSUPPORTED
                };
                self.reply(
                    link,
                    streams::command_ack(MavCmd::MAV_CMD_DO_SET_MODE, result),
                );
            }
            MavMessage::PARAM_REQUEST_LIST(m) => {
                if !self.addressed(m.target_system, m.target_component) {
                    return;
                }
                // As ArduPilot's handle_param_request_list: (re)start this link's queued
                // stream, sent a few at a time by the timers. A flood of requests restarts
                // one stream; it never multiplies the replies.
                if let Some(s) = self.param_stream.get_mut(link) {
                    *s = Some(0);
                }
            }
            MavMessage::PARAM_REQUEST_READ(m) => {
                if !self.addressed(m.target_system, m.target_component) {
                    return;
                }
                let now_us = self.time_us;
                let Some(reads) = self.param_reads.get_mut(link) else {
                    return;
                };
                if reads.0 != now_us {
                    *reads = (now_us, 0);
                }
                if reads.1 >= PARAM_READS_PER_INSTANT {
                    // ArduPilot's request queue is full: the request is dropped.
                    self.counters.out_of_range += 1;
                    return;
                }
                reads.1 += 1;
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize).filter(|&i| i < self.params.len())
                } else {
                    m.param_id
                        .to_str()
                        .ok()
                        .and_then(|n| self.params.index_of(n))
                };
                match index {
                    Some(i) => {
                        let v = self.param_value(i);
                        self.reply(link, v);
                    }
                    None => {
                        self.counters.out_of_range += 1;
                        tracing::debug!(index = m.param_index, id = ?m.param_id.to_str(), "unknown parameter read");
                    }
                }
            }
            MavMessage::PARAM_SET(m) => {
                if !self.addressed(m.target_system, m.target_component) {
                    return;
                }
                let name = m.param_id.to_str().unwrap_or("").to_string();
                match self.params.index_of(&name) {
                    None => {
                        self.counters.out_of_range += 1;
                        tracing::debug!(%name, "PARAM_SET of an unknown parameter");
                    }
                    Some(i) => {
                        if self.params.out_of_range(i, m.param_value) {
                            self.counters.out_of_range += 1;
                        }
                        match self.params.set_by_name(&name, m.param_value) {
                            Ok((_, v)) => {
                                tracing::info!(%name, requested = m.param_value, stored = v, "parameter set");
                                self.param_changed(i);
                                if name == "SIM_LOCKSTEP" {
                                    self.lockstep_announced(link, header, v);
                                }
                            }
                            Err(e) => {
                                tracing::warn!(%name, error = %e, "parameter write refused");
                                self.texts.push(Text::new(
                                    MavSeverity::MAV_SEVERITY_WARNING,
                                    format!("Param write denied ({name})"),
                                ));
                                self.flush_texts();
                            }
                        }
                        // ArduPilot answers a PARAM_SET on every link with the stored value.
                        let v = self.param_value(i);
                        self.outbox.push(Outgoing { link: None, msg: v });
                    }
                }
            }
            MavMessage::SETUP_SIGNING(m) => {
                if !self.addressed(m.target_system, m.target_component) {
                    return;
                }
                // ArduPilot (GCS_Signing.cpp): refused while armed; otherwise the key is
                // stored and activated on every link at once. With a key active, only a
                // validly signed SETUP_SIGNING gets here (the links drop the rest).
                if self.autopilot.armed {
                    tracing::warn!(link, "SETUP_SIGNING refused: armed");
                    self.texts.push(Text::new(
                        MavSeverity::MAV_SEVERITY_ERROR,
                        "ERROR: Won't setup signing when armed",
                    ));
                } else {
                    self.signing_setup = Some(SigningSetup {
                        key: SigningKey(m.secret_key),
                        initial_timestamp: m.initial_timestamp,
                        link,
                    });
                }
            }
            MavMessage::REQUEST_DATA_STREAM(m) => {
                if !self.addressed(m.target_system, m.target_component) {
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
                    Some(s) => self.params.set_stream_hz(link, s, hz),
                    None => {
                        for s in Stream::ALL {
                            self.params.set_stream_hz(link, s, hz);
                        }
                    }
                }
                if let Some(s) = self.schedules.get_mut(link) {
                    s.restart_stream(stream, self.time_us);
                }
                self.next_stream_us = self.next_stream_us.min(self.time_us);
            }
            // As ArduPilot's GCS_MAVLINK::handle_timesync: only a request (tc1 == 0) is
            // answered, on the link it came in on, with ts1 mirrored and tc1 our boot clock
            // at reception in ns (simulated time here; never 0, which would read as a
            // request). ArduPilot leaves the target_system/target_component extensions at 0,
            // and rust-mavlink 0.21 without `mav2-message-extensions` has no such fields.
            #[allow(clippy::needless_update)]
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                let tc1 = (self.time_us.max(1) as i64).saturating_mul(1000);
                self.reply(
                    link,
                    MavMessage::TIMESYNC(TIMESYNC_DATA {
                        tc1,
                        ts1: t.ts1,
                        ..Default::default()
                    }),
                );
            }
            _ => {}
        }
        self.flush_texts();
    }

    /// PARAM_SET SIM_LOCKSTEP: 1 makes its sender the client (a new client starts with no
    /// open sample), 0 ends lockstep.
    fn lockstep_announced(&mut self, link: usize, header: &MavHeader, value: f32) {
        if value >= 0.5 {
            let client = (link, header.system_id, header.component_id);
            tracing::info!(
                link,
                sysid = header.system_id,
                compid = header.component_id,
                now_ms = self.now_ms(),
                "lockstep client"
            );
            self.lockstep.client = Some(client);
            self.lockstep.answers += 1;
        } else {
            tracing::info!("lockstep off");
            self.lockstep.client = None;
        }
        self.lockstep.sample_open = false;
    }

    fn param_value(&self, i: usize) -> MavMessage {
        let d = self.params.def(i).expect("index in range");
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.params.value(i).unwrap_or(0.0),
            param_count: self.params.len() as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.kind.mav_type(),
        })
    }

    /// Sets a parameter as PARAM_SET would (clamped, side effects applied), without
    /// sending anything. Returns the value stored.
    pub fn set_param(
        &mut self,
        name: &str,
        value: f32,
    ) -> Result<f32, crate::autopilot::param_table::ParamError> {
        let (i, v) = self.params.set_by_name(name, value)?;
        self.param_changed(i);
        Ok(v)
    }

    /// Side effects of a parameter change.
    fn param_changed(&mut self, i: usize) {
        let name = self.params.def(i).map(|d| d.name).unwrap_or("");
        if name.starts_with("SIM_CURRENT") || name == "SIM_ODOM_NOISE" {
            let p = &self.params;
            let e = &mut self.vehicle.environment;
            e.current_ned_mps = [
                p.get(P::SimCurrentN) as f64,
                p.get(P::SimCurrentE) as f64,
                p.get(P::SimCurrentD) as f64,
            ];
            e.current_variation_mps = p.get(P::SimCurrentVar) as f64;
            e.odometry_pos_noise_std_m = p.get(P::SimOdomNoise) as f64;
            // The environment keeps its parameters; a new one starts the variation afresh.
            self.env = Environment::new(e);
        }
        if name.starts_with("SR") {
            for s in &mut self.schedules {
                s.restart_stream(None, self.time_us);
            }
            self.next_stream_us = self.time_us;
        }
    }

    fn set_mode(&mut self, number: u32) -> MavResult {
        let est = self.estimate();
        match self
            .autopilot
            .set_mode(number, &est, self.now_ms(), &mut self.texts)
        {
            Ok(_) => MavResult::MAV_RESULT_ACCEPTED,
            Err(_) => MavResult::MAV_RESULT_FAILED,
        }
    }

    fn arm(&mut self, check: bool) -> bool {
        let est = self.estimate();
        self.autopilot
            .arm(
                self.now_ms(),
                check,
                self.failsafe.gcs_ever_seen(),
                &self.params,
                &est,
                &mut self.texts,
            )
            .is_ok()
    }

    fn button(&mut self, a: ButtonAction) {
        match a {
            ButtonAction::Arm => {
                self.arm(true);
            }
            ButtonAction::Disarm => {
                self.autopilot.disarm(&mut self.texts);
            }
            ButtonAction::ModeManual => {
                self.set_mode(crate::autopilot::Mode::Manual.number());
            }
            ButtonAction::ModeDepthHold => {
                self.set_mode(crate::autopilot::Mode::AltHold.number());
            }
            ButtonAction::ModeStabilize => {
                self.set_mode(crate::autopilot::Mode::Stabilize.number());
            }
            ButtonAction::GainInc | ButtonAction::GainDec => {}
        }
    }

    /// COMMAND_LONG / COMMAND_INT, answered with COMMAND_ACK on the link it came from.
    /// (GET_MESSAGE_INTERVAL and REQUEST_AUTOPILOT_CAPABILITIES are deprecated but still
    /// sent by GCSs, and ArduSub answers them.)
    #[allow(deprecated)]
    fn command(&mut self, link: usize, cmd: MavCmd, p: [f32; 7]) {
        use MavResult as R;
        let mut follow_up: Option<MavMessage> = None;
        let result = match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                if p[0] == 1.0 {
                    if self.arm(p[1] != FORCE_ARM_MAGIC) {
                        R::MAV_RESULT_ACCEPTED
                    } else {
                        R::MAV_RESULT_FAILED
                    }
                } else if p[0] == 0.0 {
                    self.autopilot.disarm(&mut self.texts);
                    R::MAV_RESULT_ACCEPTED
                } else {
                    self.counters.out_of_range += 1;
                    R::MAV_RESULT_UNSUPPORTED
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let base = p[0] as u32;
                if base & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32 != 0
                    && p[1] >= 0.0
                {
                    self.set_mode(p[1] as u32)
                } else {
                    R::MAV_RESULT_UNSUPPORTED
                }
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let interval = p[1] as i64;
                let now = self.time_us;
                let ok = self
                    .schedules
                    .get_mut(link)
                    .is_some_and(|s| s.set_interval(id, interval, now));
                if ok {
                    self.next_stream_us = self.next_stream_us.min(now);
                    R::MAV_RESULT_ACCEPTED
                } else {
                    R::MAV_RESULT_FAILED
                }
            }
            MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL => {
                let id = p[0] as u32;
                let us = self
                    .schedules
                    .get(link)
                    .map(|s| s.interval_us(id, &self.params))
                    .unwrap_or(0);
                let us = if id == HEARTBEAT_DATA::ID {
                    HEARTBEAT_PERIOD_US as i32
                } else {
                    us
                };
                follow_up = Some(MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA {
                    interval_us: us,
                    message_id: id as u16,
                }));
                R::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                let id = p[0] as u32;
                let now = self.time_us;
                let again = self.requested_at.get(&(link, id)) == Some(&now);
                match self.build(id) {
                    Some(_) if again => R::MAV_RESULT_ACCEPTED,
                    Some(m) => {
                        // Bounded: one entry per (link, message id of the dialect).
                        self.requested_at.insert((link, id), now);
                        follow_up = Some(m);
                        R::MAV_RESULT_ACCEPTED
                    }
                    None => R::MAV_RESULT_FAILED,
                }
            }
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                follow_up = self.build(AUTOPILOT_VERSION_DATA::ID);
                R::MAV_RESULT_ACCEPTED
            }
            other => {
                tracing::debug!(command = ?other, "unsupported command");
                R::MAV_RESULT_UNSUPPORTED
            }
        };
        self.reply(link, streams::command_ack(cmd, result));
        if let Some(m) = follow_up {
            self.reply(link, m);
        }
    }

    /// Arms without checks (tests and benchmarks that skip the boot sequence).
    pub fn force_arm_for_test(&mut self) {
        self.failsafe.gcs_seen(self.now_ms());
        self.arm(false);
        self.texts.clear();
    }
}

/// The mixer parameters inside the vehicle parameters.
fn mixer_params(v: &VehicleParams) -> &mixer::MixerParams {
    &v.mixer
}

/// Throttle channel value at neutral (for callers building RC overrides).
pub const THROTTLE_NEUTRAL_PWM: u16 = PWM_TRIM;

#[cfg(test)]
mod tests {
    use super::*;

    fn gcs() -> MavHeader {
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        }
    }

    fn texts(out: &[Outgoing]) -> Vec<String> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_string()),
                _ => None,
            })
            .collect()
    }

    fn acks(out: &[Outgoing]) -> Vec<(MavCmd, MavResult)> {
        out.iter()
            .filter_map(|o| match &o.msg {
                MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
                _ => None,
            })
            .collect()
    }

    fn arm_cmd() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    fn manual(x: i16, z: i16) -> MavMessage {
        MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x,
            z,
            target: 1,
            ..Default::default()
        })
    }

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        })
    }

    /// Runs `secs` of simulated time with the GCS sending heartbeats at 1 Hz and (when
    /// `input` is Some) MANUAL_CONTROL at 10 Hz; returns everything sent.
    fn fly(sim: &mut Sim, secs: f64, input: Option<(i16, i16)>) -> Vec<Outgoing> {
        let end = sim.time_us() + (secs * 1e6) as u64;
        let mut out = Vec::new();
        while sim.time_us() < end {
            let t = sim.time_us();
            if t.is_multiple_of(1_000_000) {
                sim.handle(0, &gcs(), &hb());
            }
            if let Some((x, z)) = input
                && t.is_multiple_of(100_000)
            {
                sim.handle(0, &gcs(), &manual(x, z));
            }
            sim.step();
            out.extend(sim.drain_outbox());
        }
        out
    }

    #[test]
    fn boot_sequence_as_sitl() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let out = fly(&mut sim, 0.99, None);
        assert!(
            !out.iter()
                .any(|o| matches!(o.msg, MavMessage::HEARTBEAT(_))),
            "no heartbeat before ~1 s"
        );
        let out = fly(&mut sim, 1.1, None);
        assert!(
            out.iter()
                .any(|o| matches!(o.msg, MavMessage::HEARTBEAT(_)))
        );
        // Arming at 2.1 s: refused with the battery reason.
        sim.handle(0, &gcs(), &arm_cmd());
        let out: Vec<_> = sim.drain_outbox().collect();
        assert_eq!(
            acks(&out),
            vec![(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavResult::MAV_RESULT_FAILED
            )]
        );
        assert_eq!(texts(&out), vec!["Arm: Battery 1 unhealthy"]);
        fly(&mut sim, 1.0, Some((0, 500)));
        sim.handle(0, &gcs(), &arm_cmd());
        let out: Vec<_> = sim.drain_outbox().collect();
        assert_eq!(acks(&out)[0].1, MavResult::MAV_RESULT_ACCEPTED);
        assert!(sim.autopilot.armed);
        assert_eq!(texts(&out), vec!["Arming motors"]);
        // No LOCAL_POSITION_NED until SIM_POS_DELAY.
        let out = fly(&mut sim, 5.0, Some((0, 500)));
        assert!(
            !out.iter()
                .any(|o| matches!(o.msg, MavMessage::LOCAL_POSITION_NED(_)))
        );
    }

    #[test]
    fn arming_needs_a_gcs_heartbeat() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        sim.run_until(4_000_000);
        sim.drain_outbox().for_each(drop);
        sim.handle(0, &gcs(), &arm_cmd());
        let out: Vec<_> = sim.drain_outbox().collect();
        assert_eq!(acks(&out)[0].1, MavResult::MAV_RESULT_FAILED);
        assert_eq!(texts(&out), vec!["Arm: GCS heartbeat not seen"]);
        // Forced arming (param2 = 21196) skips the checks.
        let mut force = arm_cmd();
        if let MavMessage::COMMAND_LONG(c) = &mut force {
            c.param2 = FORCE_ARM_MAGIC;
        }
        sim.handle(0, &gcs(), &force);
        assert!(sim.autopilot.armed);
    }

    #[test]
    fn pilot_input_failsafe_fires_at_three_seconds() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        fly(&mut sim, 4.0, Some((0, 500)));
        sim.handle(0, &gcs(), &arm_cmd());
        fly(&mut sim, 2.0, Some((500, 500)));
        assert!(sim.autopilot.armed);
        assert_eq!(sim.pwm[0], 1400, "forward x=500 → 1400 on motor 1");
        let last_input_ms = sim.failsafe.last_pilot_input_ms();
        // Heartbeats continue, input stops.
        let mut fired_ms = None;
        let mut disarm_ms = None;
        let mut neutral_ms = None;
        while sim.time_us() < (last_input_ms + 5000) * 1000 {
            let out = fly(&mut sim, 0.0025, None);
            let t = texts(&out);
            if t.iter().any(|s| s == "Lost manual control") {
                fired_ms = Some(sim.time_boot_ms() as u64);
            }
            if t.iter().any(|s| s == "Disarming motors") {
                disarm_ms = Some(sim.time_boot_ms() as u64);
            }
            if neutral_ms.is_none() && sim.pwm == [1500; 6] {
                neutral_ms = Some(sim.time_boot_ms() as u64);
            }
        }
        let fired = fired_ms.expect("failsafe fired") - last_input_ms;
        assert!(
            (3000..=3025).contains(&fired),
            "fired {fired} ms after input"
        );
        assert_eq!(disarm_ms, fired_ms, "disarmed in the same check");
        assert!(disarm_ms.unwrap() - last_input_ms <= 3025);
        assert!(!sim.autopilot.armed);
        assert!(neutral_ms.unwrap() - last_input_ms <= 3025);
        let MavMessage::HEARTBEAT(h) = streams::heartbeat(&sim.telemetry()) else {
            panic!()
        };
        assert_eq!(h.system_status, MavState::MAV_STATE_CRITICAL);
        assert_eq!(h.base_mode.bits(), 81);
        // Neutral input streaming again: re-arming accepted.
        fly(&mut sim, 0.5, Some((0, 500)));
        sim.handle(0, &gcs(), &arm_cmd());
        assert!(sim.autopilot.armed);
    }

    #[test]
    fn gcs_failsafe_fires_after_five_seconds_and_clears() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        // FS_PILOT_INPUT off so that only the GCS failsafe can act.
        sim.params.set_by_name("FS_PILOT_INPUT", 0.0).unwrap();
        fly(&mut sim, 4.0, None);
        sim.handle(0, &gcs(), &arm_cmd());
        assert!(sim.autopilot.armed);
        // The last heartbeat goes out at 4.0 s.
        fly(&mut sim, 1.0, None);
        let last_hb_ms = 4000;
        let mut lost = None;
        while sim.time_us() < 12_000_000 {
            sim.step();
            let out: Vec<_> = sim.drain_outbox().collect();
            if texts(&out)
                .iter()
                .any(|s| s == "MYGCS: 255, heartbeat lost")
            {
                lost = Some(sim.time_boot_ms() as u64);
                assert!(texts(&out).contains(&"Disarming motors".to_string()));
            }
        }
        let lost = lost.expect("GCS failsafe") - last_hb_ms;
        assert!((5000..=5340).contains(&lost), "{lost} ms");
        assert!(!sim.autopilot.armed);
        let out = fly(&mut sim, 1.0, None);
        assert!(texts(&out).contains(&"GCS Failsafe Cleared".to_string()));
    }

    #[test]
    fn rc_override_expires_after_rc_override_time() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        sim.params.set_by_name("FS_PILOT_INPUT", 0.0).unwrap();
        sim.run_until(4_000_000);
        sim.force_arm_for_test();
        let ov = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
            chan1_raw: u16::MAX,
            chan2_raw: u16::MAX,
            chan3_raw: 1500,
            chan4_raw: 1500,
            chan5_raw: 1600,
            chan6_raw: 1500,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        sim.handle(0, &gcs(), &ov);
        sim.run_until(5_000_000);
        assert_eq!(
            &sim.pwm[..4],
            &[1400, 1400, 1600, 1600],
            "override forward 1600 = MANUAL_CONTROL x=500"
        );
        sim.run_until(6_990_000);
        assert_eq!(sim.pwm[0], 1400);
        sim.run_until(7_010_000);
        assert_eq!(sim.pwm, [1500; 6], "override expired at 3 s");
        assert!(sim.autopilot.armed, "no failsafe with FS_PILOT_INPUT 0");
    }

    #[test]
    fn pilot_input_only_from_mygcs_for_this_vehicle() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        sim.run_until(4_000_000);
        sim.force_arm_for_test();
        let other = MavHeader {
            system_id: 42,
            ..gcs()
        };
        sim.handle(0, &other, &manual(1000, 500));
        let mut wrong = manual(1000, 500);
        if let MavMessage::MANUAL_CONTROL(m) = &mut wrong {
            m.target = 7;
        }
        sim.handle(0, &gcs(), &wrong);
        sim.step();
        assert_eq!(sim.pwm[..4], [1500; 4]);
        assert_eq!(sim.counters.wrong_sender, 1);
        assert_eq!(sim.counters.wrong_target, 1);
        let mut wild = manual(5000, 500);
        if let MavMessage::MANUAL_CONTROL(m) = &mut wild {
            m.y = -3000;
        }
        sim.handle(0, &gcs(), &wild);
        sim.step();
        assert_eq!(sim.counters.out_of_range, 1);
        assert_eq!(sim.channels()[4], 1900, "clamped to 1900");
    }

    #[test]
    #[allow(deprecated)]
    fn modes_by_command_and_set_mode() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let cmd = set_mode_cmd;
        sim.handle(0, &gcs(), &cmd(2.0));
        assert_eq!(sim.autopilot.mode.number(), 2);
        sim.handle(0, &gcs(), &cmd(4.0));
        let out: Vec<_> = sim.drain_outbox().collect();
        assert_eq!(acks(&out)[0].1, MavResult::MAV_RESULT_ACCEPTED);
        assert_eq!(acks(&out)[1].1, MavResult::MAV_RESULT_FAILED);
        assert_eq!(sim.autopilot.mode.number(), 2);
        let sm = MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: 0,
            target_system: 1,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        });
        sim.handle(0, &gcs(), &sm);
        assert_eq!(sim.autopilot.mode.number(), 0);
        // Not for us: ignored and counted.
        let sm = MavMessage::SET_MODE(SET_MODE_DATA {
            custom_mode: 19,
            target_system: 9,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
        });
        sim.handle(0, &gcs(), &sm);
        assert_eq!(sim.autopilot.mode.number(), 0);
        assert_eq!(sim.counters.wrong_target, 1);
    }

    #[test]
    fn params_over_mavlink() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        sim.handle(
            0,
            &gcs(),
            &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
            }),
        );
        // Queued, not a burst: nothing at once, then at most PARAM_SEND_MAX per period.
        assert_eq!(sim.drain_outbox().count(), 0);
        let n = sim.params.len();
        let mut got = Vec::new();
        let t0 = sim.time_us();
        while sim.param_list_pending(0) {
            sim.step();
            let pv: Vec<u16> = sim
                .drain_outbox()
                .filter_map(|o| match o.msg {
                    MavMessage::PARAM_VALUE(v) => Some(v.param_index),
                    _ => None,
                })
                .collect();
            assert!(pv.len() <= PARAM_SEND_MAX, "{} in one step", pv.len());
            got.extend(pv);
        }
        assert_eq!(
            got,
            (0..n as u16).collect::<Vec<_>>(),
            "every parameter once, in order"
        );
        let took_us = sim.time_us() - t0;
        let min_us = (n.div_ceil(PARAM_SEND_MAX) as u64 - 1) * PARAM_SEND_PERIOD_US;
        assert!(took_us >= min_us, "{took_us} µs for {n}");
        let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 9.0,
            target_system: 1,
            target_component: 1,
            param_id: "FS_PILOT_TIMEOUT".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        sim.handle(0, &gcs(), &set);
        let out: Vec<_> = sim.drain_outbox().collect();
        let MavMessage::PARAM_VALUE(v) = &out[0].msg else {
            panic!("{out:?}")
        };
        assert_eq!(v.param_id.to_str().unwrap(), "FS_PILOT_TIMEOUT");
        assert_eq!(v.param_value, 3.0, "clamped to the range");
        assert_eq!(sim.counters.out_of_range, 1);
        // Current set by parameter moves the vehicle.
        let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 0.5,
            target_system: 1,
            target_component: 1,
            param_id: "SIM_CURRENT_E".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        sim.handle(0, &gcs(), &set);
        sim.run_until(20_000_000);
        assert!(sim.state.pos_ned_m.y > 1.0, "{:?}", sim.state.pos_ned_m);
    }

    /// Issue 11's amplifier: a flood of PARAM_REQUEST_LIST, PARAM_REQUEST_READ and
    /// REQUEST_MESSAGE must not multiply the replies. 1000 of each per simulated second,
    /// for 2 s: PARAM_VALUEs stay at the stream's rate, reads at 20 an instant, a
    /// requested message at one an instant.
    #[test]
    fn request_floods_do_not_amplify() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        });
        let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: 3,
            target_system: 1,
            target_component: 1,
            param_id: "".into(),
        });
        let req = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
            param1: AUTOPILOT_VERSION_DATA::ID as f32,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let (mut pv, mut av, mut requests) = (0usize, 0usize, 0usize);
        let end = sim.time_us() + 2_000_000;
        while sim.time_us() < end {
            // Three of each per 2.5 ms step: 1200 per simulated second.
            for _ in 0..3 {
                for m in [&list, &read, &req] {
                    sim.handle(0, &gcs(), m);
                    requests += 1;
                }
            }
            sim.step();
            for o in sim.drain_outbox() {
                match o.msg {
                    MavMessage::PARAM_VALUE(_) => pv += 1,
                    MavMessage::AUTOPILOT_VERSION(_) => av += 1,
                    _ => {}
                }
            }
        }
        let steps = 800;
        // Reads: 3 an instant (under the 20 cap) = 2400; the list stream adds at most
        // 5 per 10 ms = 1000, restarted by each request but never more than that rate.
        assert!(
            pv <= 3 * steps + 2 * 500 + 5,
            "{pv} PARAM_VALUE for {requests} requests"
        );
        assert_eq!(
            av, steps,
            "one AUTOPILOT_VERSION an instant, not one a request"
        );
        // 21 reads at one instant: the 21st is dropped, as ArduPilot's full queue.
        let n = sim.drain_outbox().count();
        assert_eq!(n, 0);
        for _ in 0..21 {
            sim.handle(0, &gcs(), &read);
        }
        let replies = sim
            .drain_outbox()
            .filter(|o| matches!(o.msg, MavMessage::PARAM_VALUE(_)))
            .count();
        assert_eq!(replies, PARAM_READS_PER_INSTANT as usize);
    }

    #[test]
    #[allow(deprecated)]
    fn mission_messages_for_another_vehicle_are_not_ours() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let count = |target_system| {
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 3,
                target_system,
                target_component: 1,
            })
        };
        sim.handle(0, &gcs(), &count(7));
        assert_eq!(sim.drain_outbox().count(), 0);
        assert_eq!(sim.counters.wrong_target, 1);
        sim.handle(0, &gcs(), &count(1));
        assert!(
            sim.drain_outbox()
                .any(|o| matches!(o.msg, MavMessage::MISSION_REQUEST(_)))
        );
    }

    #[test]
    fn setup_signing_is_refused_while_armed_and_passed_on_when_not() {
        let mut sim = Sim::new(SimConfig::default(), Default::default());
        let setup = |k: [u8; 32], ts, target_system| {
            MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
                initial_timestamp: ts,
                target_system,
                target_component: 1,
                secret_key: k,
            })
        };
        sim.handle(0, &gcs(), &setup([5; 32], 99, 8));
        assert_eq!(sim.take_signing_setup(), None, "for another vehicle");
        sim.run_until(4_000_000);
        sim.force_arm_for_test();
        sim.drain_outbox().for_each(drop);
        sim.handle(0, &gcs(), &setup([5; 32], 99, 1));
        assert_eq!(sim.take_signing_setup(), None);
        let out: Vec<_> = sim.drain_outbox().collect();
        assert_eq!(texts(&out), vec!["ERROR: Won't setup signing when armed"]);
        sim.autopilot.disarm(&mut Vec::new());
        sim.handle(1, &gcs(), &setup([5; 32], 99, 1));
        let got = sim.take_signing_setup().expect("accepted disarmed");
        assert_eq!(
            (got.key.clone(), got.initial_timestamp, got.link),
            (SigningKey([5; 32]), 99, 1)
        );
        assert!(!got.disables());
        sim.handle(0, &gcs(), &setup([0; 32], 0, 0));
        assert!(
            sim.take_signing_setup().unwrap().disables(),
            "all zero, broadcast"
        );
        sim.handle(0, &gcs(), &setup([0; 32], 1, 1));
        assert!(
            !sim.take_signing_setup().unwrap().disables(),
            "ArduPilot: a zero key with a timestamp is a key"
        );
    }

    /// Flies with the real BlueROV2 model: GCS heartbeats at 1 Hz and MANUAL_CONTROL
    /// (x, y, z, r) at 10 Hz for `secs`.
    fn fly_sticks(sim: &mut Sim, secs: f64, x: i16, z: i16, r: i16) {
        let end = sim.time_us() + (secs * 1e6) as u64;
        while sim.time_us() < end {
            let t = sim.time_us();
            if t.is_multiple_of(1_000_000) {
                sim.handle(0, &gcs(), &hb());
            }
            if t.is_multiple_of(100_000) {
                let m = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                    x,
                    z,
                    r,
                    target: 1,
                    ..Default::default()
                });
                sim.handle(0, &gcs(), &m);
            }
            sim.step();
            sim.drain_outbox().for_each(drop);
        }
    }

    fn deep_sim(depth_m: f64) -> Sim {
        let cfg = SimConfig {
            home_depth_m: depth_m,
            ..Default::default()
        };
        let mut sim = Sim::new(cfg, Default::default());
        fly_sticks(&mut sim, 3.0, 0, 500, 0);
        sim.handle(0, &gcs(), &arm_cmd());
        assert!(sim.autopilot.armed);
        sim
    }

    fn set_mode_cmd(mode: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            param1: 1.0,
            param2: mode,
            target_system: 1,
            ..Default::default()
        })
    }

    #[test]
    fn alt_hold_holds_depth_and_heading_while_moving_forward() {
        let mut sim = deep_sim(3.0);
        sim.handle(0, &gcs(), &set_mode_cmd(2.0));
        fly_sticks(&mut sim, 3.0, 0, 500, 0);
        let d0 = sim.state.pos_ned_m.z;
        let yaw0 = sim.estimate().yaw_rad;
        let x0 = sim.state.pos_ned_m.x;
        let (mut dmin, mut dmax) = (d0, d0);
        for _ in 0..150 {
            fly_sticks(&mut sim, 0.1, 1000, 500, 0);
            dmin = dmin.min(sim.state.pos_ned_m.z);
            dmax = dmax.max(sim.state.pos_ned_m.z);
        }
        assert!(
            dmax - d0 < 0.1 && d0 - dmin < 0.1,
            "{dmin}..{dmax} about {d0}"
        );
        assert!((sim.estimate().yaw_rad - yaw0).abs() < 0.03);
        let v = sim.vel_ned_mps()[0];
        assert!((0.5..1.3).contains(&v), "forward {v} m/s");
        assert!(sim.state.pos_ned_m.x - x0 > 8.0);
        let (roll, pitch, _) = sim.state.att.euler_angles();
        assert!(roll.abs() < 0.05 && pitch.abs() < 0.1, "{roll} {pitch}");
    }

    #[test]
    fn alt_hold_climbs_and_descends_with_the_throttle_stick() {
        let mut sim = deep_sim(3.0);
        sim.handle(0, &gcs(), &set_mode_cmd(2.0));
        fly_sticks(&mut sim, 2.0, 0, 500, 0);
        let d0 = sim.state.pos_ned_m.z;
        fly_sticks(&mut sim, 5.0, 0, 200, 0);
        let d1 = sim.state.pos_ned_m.z;
        assert!(d1 - d0 > 1.0, "descended {d0} → {d1}");
        fly_sticks(&mut sim, 3.0, 0, 500, 0);
        let d2 = sim.state.pos_ned_m.z;
        fly_sticks(&mut sim, 5.0, 0, 500, 0);
        assert!(
            (sim.state.pos_ned_m.z - d2).abs() < 0.1,
            "held after release"
        );
        fly_sticks(&mut sim, 4.0, 0, 800, 0);
        assert!(sim.state.pos_ned_m.z < d2 - 0.8, "climbed");
    }

    #[test]
    fn stabilize_holds_heading_after_a_turn() {
        let mut sim = deep_sim(3.0);
        sim.handle(0, &gcs(), &set_mode_cmd(0.0));
        fly_sticks(&mut sim, 2.0, 0, 500, 500);
        let turned = sim.estimate().yaw_rad;
        assert!(turned > 0.5, "turned clockwise: {turned}");
        fly_sticks(&mut sim, 1.0, 0, 500, 0);
        let settled = sim.estimate().yaw_rad;
        fly_sticks(&mut sim, 5.0, 0, 500, 0);
        let later = sim.estimate().yaw_rad;
        assert!((later - settled).abs() < 0.05, "{settled} → {later}");
        assert!(sim.estimate().rates_radps[2].abs() < 0.02);
    }

    #[test]
    fn surface_mode_rises_to_the_surface() {
        let mut sim = deep_sim(5.0);
        sim.handle(0, &gcs(), &set_mode_cmd(2.0));
        fly_sticks(&mut sim, 2.0, 0, 500, 0);
        assert!(sim.state.pos_ned_m.z > 4.0);
        sim.handle(0, &gcs(), &set_mode_cmd(9.0));
        assert_eq!(sim.autopilot.mode.number(), 9);
        fly_sticks(&mut sim, 20.0, 0, 500, 0);
        assert!(sim.state.pos_ned_m.z < 0.4, "{}", sim.state.pos_ned_m.z);
    }
}
