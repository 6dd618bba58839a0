//! The whole emulated vehicle: the model (physics, thrusters, mixer, environment), the autopilot (modes,
//! failsafes, parameters) and the MAVLink protocol (`protocol/`), composed and advanced by [`Sim::step`] one
//! physics period at a time on simulated time.
//!
//! No wall clock and no sockets: messages come in through [`Sim::handle`], which hands each to the
//! protocol handler of its family and carries out what they decode (arming, a mode, pilot input, a
//! parameter's side effects); everything the vehicle sends (replies, STATUSTEXT, HEARTBEAT, streams)
//! collects in an outbox that [`Sim::drain_outbox`] empties. Every protocol timer (the parameter stream,
//! the mission upload's resend and timeout, the streams) runs from the sim's clock in [`Sim::step`], so
//! tests run it as fast as they like and get the same result. Telemetry is encoded by
//! [`crate::protocol::streams`] from a [`Telemetry`] snapshot the sim takes of itself.
//!
//! Lockstep (SIM_LOCKSTEP = 1, offered only when [`SimConfig::lockstep`] is set) is decided on simulated
//! time too ([`crate::protocol::lockstep`]); [`Sim::lockstep_hold`] says when time must not advance. Waiting
//! for that on the wall clock, and giving up, is the server's part.

use crate::autopilot::failsafe::{
    Failsafe, FailsafeAction, GCS_CHECK_PERIOD_MS, PILOT_CHECK_PERIOD_MS,
};
use crate::autopilot::mode_auto::{self, Event as AutoEvent, NavInput};
use crate::autopilot::param_table::{P, ParamError, ParamTable};
use crate::autopilot::{
    Autopilot, ButtonAction, Estimate, Joystick, Mode, N_CHANNELS, NEUTRAL_CHANNELS,
};
use crate::model::environment::Environment;
use crate::model::mixer::{self, PWM_DISARMED};
use crate::model::navigation::{NavEstimate, Navigation, Truth};
use crate::model::params::VehicleParams;
use crate::model::physics::{Model, VehicleState};
use crate::model::surroundings::Surroundings;
use crate::model::world::World;
use crate::protocol::commands::{self, Command, CommandRequest, Commands};
use crate::protocol::lockstep::{Hold, Lockstep};
use crate::protocol::mission_store::MissionStore;
use crate::protocol::outbox::{Addressee, Outbox, Outgoing, Sender};
use crate::protocol::params::ParamProtocol;
use crate::protocol::position_target;
use crate::protocol::rc::{FromGcs, RcOverrides};
use crate::protocol::sensors;
use crate::protocol::signing::{SetupSigning, SigningSetup};
use crate::protocol::streams::{self, Streams, Telemetry, TruthTelemetry};
use crate::protocol::timesync;
use mavedge::TrafficCounters;
use mavedge::ardusub::{PWM_HALF_RANGE_US, PWM_NEUTRAL_US};
use mavlink::MavHeader;
use mavlink::MessageData;
use mavlink::dialects::ardupilotmega::{
    AUTOPILOT_VERSION_DATA, GPS_GLOBAL_ORIGIN_DATA, LOCAL_POSITION_NED_DATA,
    MISSION_ITEM_REACHED_DATA, MavMessage, MavResult, MavSeverity, MissionState,
};

/// Why SIM_LOCKSTEP cannot be written on an emulator started without lockstep (the end of its
/// "Param write denied (SIM_LOCKSTEP): …" STATUSTEXT, which must fit 50 characters).
pub const LOCKSTEP_NOT_OFFERED: &str = "no --lockstep";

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
    /// Where the vehicle is put in the water, [north, east] m in the local frame (a fleet's
    /// or a sortie's dock; `--home`). Default the origin.
    pub home_ned_m: [f64; 2],
    /// SIM_POS_DELAY at boot, s: LOCAL_POSITION_NED only after this (SITL: ~41 s).
    pub pos_delay_s: f64,
    /// Reported as SIM_SPEEDUP (0 = as fast as possible).
    pub speedup: f64,
    /// Unix time at boot for SYSTEM_TIME, µs (0: not known, as before GPS time).
    pub unix_start_us: u64,
    /// Lockstep offered (`--lockstep`): SIM_LOCKSTEP = 1 at boot, held at boot until a client announces
    /// itself, and writable by PARAM_SET. Off (default), SIM_LOCKSTEP reads 0 and a PARAM_SET of it is
    /// refused: no client can switch a free-running emulator into lockstep.
    pub lockstep: bool,
    /// The world beside the workspace (`--world`): obstacles the hull stops at, the floor,
    /// what the sonars see. None: open water, no contact watched.
    pub world: Option<World>,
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
            home_ned_m: [0.0, 0.0],
            pos_delay_s: 41.0,
            speedup: 1.0,
            unix_start_us: 0,
            lockstep: false,
            world: None,
        }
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
    /// The world, contact with it and the sonars (`model::surroundings`).
    pub surroundings: Surroundings,
    pub autopilot: Autopilot,
    pub joystick: Joystick,
    pub failsafe: Failsafe,
    /// Thruster PWMs of the last step (SERVO_OUTPUT_RAW).
    pub pwm: [u16; 6],
    /// Bad and good traffic seen by the message handlers.
    pub counters: TrafficCounters,
    time_us: u64,
    dt_us: u64,
    next_pilot_check_us: u64,
    next_gcs_check_us: u64,
    position_announced: bool,
    outbox: Outbox,
    rc: RcOverrides,
    param_protocol: ParamProtocol,
    commands: Commands,
    streams: Streams,
    due_scratch: Vec<(usize, u32)>,
    lockstep: Lockstep,
    signing: SetupSigning,
    /// The mission protocol's storage side (upload, download, clear).
    pub mission: MissionStore,
    /// What the autopilot believes of its position ([`Sim::navigation_estimate`]) beside the
    /// truth ([`Sim::truth`]): `perfect` or an EKF-like estimate on a DVL, compass and fixes.
    navigation: Navigation,
    /// NED acceleration over the last physics step, m/s² (the IMU's input; SIMSTATE's accel).
    accel_ned_mps2: nalgebra::Vector3<f64>,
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
        if !cfg.lockstep {
            params.lock(P::SimLockstep, LOCKSTEP_NOT_OFFERED);
        }
        let env = Environment::new(&vehicle.environment);
        let surroundings =
            Surroundings::new(cfg.world.clone(), &vehicle, streams::BOOT_MS as f64 * 1e-3);
        let model = Model::new(&vehicle);
        let state = VehicleState::at_rest(
            nalgebra::Vector3::new(cfg.home_ned_m[0], cfg.home_ned_m[1], cfg.home_depth_m),
            0.0,
        );
        let dt_us = (model.dt_s() * 1.0e6).round().max(1.0) as u64;
        let joystick = Joystick::new(&params);
        let n_links = cfg.n_links.max(1);
        let streams = sensors::streams_with_sensors(Streams::new(n_links), &vehicle);
        let mut mission = MissionStore::default();
        let (lat_e7, lon_e7) = geodesy::GeoOrigin {
            lat_deg: cfg.origin_lat_deg,
            lon_deg: cfg.origin_lon_deg,
        }
        .quantized_e7()
        .to_e7();
        mission.set_home_e7(lat_e7, lon_e7);
        // `VehicleParams::validate` resolved the section already; a section built in code that
        // does not resolve is a programming error, reported as such.
        let nav_model = vehicle
            .navigation
            .resolve()
            .unwrap_or_else(|(key, why)| panic!("vehicle file: {key} {why}"));
        let navigation = Navigation::new(
            &nav_model,
            vehicle.environment.seed,
            &Truth::over(&state, nalgebra::Vector3::zeros(), surroundings.floor()),
        );
        Sim {
            cfg,
            params,
            vehicle,
            model,
            env,
            state,
            surroundings,
            autopilot: Autopilot::new(),
            joystick,
            failsafe: Failsafe::new(),
            pwm: [PWM_DISARMED; 6],
            counters: TrafficCounters::default(),
            time_us: 0,
            dt_us,
            next_pilot_check_us: 0,
            next_gcs_check_us: 0,
            position_announced: false,
            outbox: Outbox::default(),
            rc: RcOverrides::default(),
            param_protocol: ParamProtocol::new(n_links),
            commands: Commands::default(),
            streams,
            due_scratch: Vec::new(),
            lockstep: Lockstep::default(),
            signing: SetupSigning::default(),
            mission,
            navigation,
            accel_ned_mps2: nalgebra::Vector3::zeros(),
        }
    }

    /// Lengths of the sim's growable state: outbox, pending STATUSTEXTs, answered
    /// REQUEST_MESSAGEs, stored mission items. Each is bounded (drained every step, one
    /// entry per link and message id, MAX_ITEMS); the fuzz tests check it under attack.
    pub fn state_sizes(&self) -> [usize; 4] {
        let (outbox, texts) = self.outbox.sizes();
        [
            outbox,
            texts,
            self.commands.len(),
            self.mission.items().len(),
        ]
    }

    /// A SETUP_SIGNING accepted since the last call: the server installs it on its links.
    pub fn take_signing_setup(&mut self) -> Option<SigningSetup> {
        self.signing.take()
    }

    /// Whether a PARAM_REQUEST_LIST is still being answered on `link`.
    pub fn param_list_pending(&self, link: usize) -> bool {
        self.param_protocol.list_pending(link)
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

    /// This vehicle's ids, as the target fields of what it receives name it.
    fn addressee(&self) -> Addressee {
        Addressee {
            system_id: self.params.get(P::SysidThismav) as u32,
            component_id: self.cfg.compid,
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

    /// The AHRS view the autopilot flies on: attitude, rates and depth of the truth state, the
    /// heading of the navigation (its compass bias and drift; the truth on `perfect`).
    pub fn estimate(&self) -> Estimate {
        let (roll, pitch, mut yaw) = self.state.att.euler_angles();
        if !self.navigation.is_perfect() {
            yaw = self.navigation_estimate().yaw_rad;
        }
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

    /// What is true now, as the navigation's sensors and SIMSTATE/SIM_STATE see it (the floor:
    /// the world file's `[floor]` under the vehicle, else `environment.floor_depth_m`).
    pub fn truth(&self) -> Truth {
        Truth::over(&self.state, self.accel_ned_mps2, self.surroundings.floor())
    }

    /// What the navigation believes now: what LOCAL_POSITION_NED, GLOBAL_POSITION_INT and
    /// ATTITUDE's yaw report (before the `odometry_*_noise_std` white noise); the truth on
    /// `perfect`.
    pub fn navigation_estimate(&self) -> NavEstimate {
        self.navigation.estimate(&self.truth())
    }

    /// The navigation model (its counters: DVL reports, lost bottom lock, fixes).
    pub fn navigation(&self) -> &Navigation {
        &self.navigation
    }

    /// The truth as SITL's SIMSTATE and SIM_STATE report it.
    fn truth_telemetry(&self) -> TruthTelemetry {
        let t = self.truth();
        let (roll_rad, pitch_rad, yaw_rad) = t.att.euler_angles();
        let q = t.att.quaternion();
        let f = t.specific_force_body_mps2(self.vehicle.rigid_body.gravity_mps2);
        TruthTelemetry {
            pos_ned_m: t.pos_ned_m.into(),
            vel_ned_mps: t.vel_ned_mps.into(),
            quat_wxyz: [q.w, q.i, q.j, q.k],
            roll_rad,
            pitch_rad,
            yaw_rad,
            accel_body_mps2: f.into(),
            rate_body_rps: t.rate_body_rps.into(),
        }
    }

    /// One draw of odometry noise (position m, velocity m/s; NED), seeded.
    pub fn odom_noise(&mut self) -> (nalgebra::Vector3<f64>, nalgebra::Vector3<f64>) {
        self.env.odometry_noise()
    }

    /// The snapshot the telemetry is encoded from (no odometry noise drawn).
    pub fn telemetry(&self) -> Telemetry {
        let nav = self.navigation_estimate();
        let (p, v) = (nav.pos_ned_m, nav.vel_ned_mps);
        Telemetry {
            time_us: self.time_us,
            armed: self.autopilot.armed,
            mode: self.autopilot.mode.number(),
            critical: self.failsafe.any_active() || self.booting(),
            booting: self.booting(),
            estimate: self.estimate(),
            pos_ned_m: [p.x, p.y, p.z],
            vel_ned_mps: [v.x, v.y, v.z],
            truth: self.truth_telemetry(),
            stream_truth: self.vehicle.navigation.streams_truth(),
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
            mission_current: self.mission.mission_current(),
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
        self.lockstep.hold(&self.params, self.time_us)
    }

    /// Whether lockstep is on with a client announced.
    pub fn has_lockstep_client(&self) -> bool {
        self.lockstep.has_client(&self.params)
    }

    /// Sends the open sample again (a datagram lost on a full socket buffer would otherwise
    /// stop the clock until the timeout). Same time stamp: the client ignores a duplicate.
    pub fn resend_sample(&mut self) {
        if let Some((link, msg)) = self.lockstep.open_sample() {
            let msg = msg.clone();
            self.outbox.reply(link, msg);
        }
    }

    /// Whether a message on `link` with `header` comes from the lockstep client.
    pub fn is_lockstep_client(&self, link: usize, header: &MavHeader) -> bool {
        self.lockstep
            .is_client(&self.params, &Sender::new(link, header))
    }

    /// Samples answered by the lockstep client plus announcements: it moves whenever the
    /// client shows it is there.
    pub fn lockstep_answers(&self) -> u64 {
        self.lockstep.answers()
    }

    /// Queues a STATUSTEXT on every link (for what the server decides, e.g. lockstep given
    /// up after a timeout).
    pub fn say(&mut self, severity: MavSeverity, text: &str) {
        self.outbox.say(severity, text);
        self.outbox.flush_texts();
    }

    /// Queues a HEARTBEAT now, outside its 1 Hz schedule: while held waiting for a lockstep
    /// client, so that a client that starts after the emulator finds it.
    pub fn heartbeat_now(&mut self) {
        self.outbox.broadcast(streams::heartbeat(&self.telemetry()));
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
                let o = (p as f64 - PWM_NEUTRAL_US as f64) / PWM_HALF_RANGE_US;
                17.0 * o * o
            })
            .sum::<f64>()
    }

    /// Advances one physics period: control at the channels, mixing, physics, then the
    /// failsafe checks, heartbeat, streams and protocol timers that fall due.
    pub fn step(&mut self) {
        let now_ms = self.now_ms();
        let dt_s = self.dt_us as f64 * 1e-6;
        let chans = self.channels();
        let est = self.estimate();
        let nav = self.navigation_estimate();
        self.autopilot.set_navigation(NavInput {
            pos_ned_m: nav.pos_ned_m,
            vel_ned_mps: nav.vel_ned_mps,
            position_ok: self.position_available(),
        });
        let demand =
            self.autopilot
                .update(now_ms, &chans, &est, self.joystick.gain, &self.params, dt_s);
        self.auto_output();
        self.pwm = if self.autopilot.armed {
            mixer::mix(&demand, &self.vehicle.mixer).map(mixer::output_to_pwm)
        } else {
            [PWM_DISARMED; 6]
        };
        let mut sample = self.env.sample();
        sample.floor_depth_m = self.surroundings.floor_depth_under(&self.state);
        let before = self.state;
        let vel_before = self.state.vel_ned_mps();
        self.state = self.model.step(&before, &self.pwm, &sample, dt_s);
        self.env.advance(dt_s);
        self.time_us += self.dt_us;
        let t_s = self.time_us as f64 * 1e-6;
        for e in self.surroundings.step(&before, &mut self.state, t_s) {
            let text = e.statustext();
            tracing::warn!(time_s = e.time_s, speed_mps = e.speed_mps, "{text}");
            self.outbox.say(MavSeverity::MAV_SEVERITY_WARNING, text);
        }
        // After the contact constraint: a stop at a wall is a deceleration the IMU feels.
        self.accel_ned_mps2 = (self.state.vel_ned_mps() - vel_before) / dt_s;
        if !self.navigation.is_perfect() {
            let truth = self.truth();
            self.navigation.step(&truth, dt_s);
        }
        self.run_timers();
    }

    /// What AUTO said and did this period: its STATUSTEXTs, MISSION_CURRENT's seq and state, and
    /// MISSION_ITEM_REACHED to every link (`send_mission_item_reached_message`).
    fn auto_output(&mut self) {
        let (texts, events) = self.autopilot.take_auto_output();
        for t in texts {
            self.outbox.say(t.severity, &t.text);
        }
        for e in events {
            match e {
                AutoEvent::Current(seq) => self
                    .mission
                    .set_flying(seq, MissionState::MISSION_STATE_ACTIVE),
                AutoEvent::Reached(seq) => {
                    tracing::info!(seq, "mission item reached");
                    self.outbox.broadcast(MavMessage::MISSION_ITEM_REACHED(
                        MISSION_ITEM_REACHED_DATA { seq },
                    ));
                }
                AutoEvent::Complete => {
                    let seq = self.mission.mission_current().seq;
                    self.mission
                        .set_flying(seq, MissionState::MISSION_STATE_COMPLETE);
                }
            }
        }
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
            let actions =
                self.failsafe
                    .check_pilot_input(now_ms, &self.params, self.outbox.texts());
            self.apply_failsafe(&actions);
        }
        if now_us >= self.next_gcs_check_us {
            self.next_gcs_check_us = now_us + GCS_CHECK_PERIOD_MS * 1000;
            let actions = self.failsafe.check_gcs(
                now_ms,
                self.autopilot.armed,
                &self.params,
                self.outbox.texts(),
            );
            self.apply_failsafe(&actions);
        }
        if self.streams.heartbeat_due(now_us) {
            self.heartbeat_now();
        }
        if !self.position_announced && self.position_available() {
            self.position_announced = true;
            tracing::info!(now_ms, "position estimate available");
            self.outbox
                .say(MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 origin set");
            if let Some(m) = self.build(GPS_GLOBAL_ORIGIN_DATA::ID) {
                self.outbox.broadcast(m);
            }
        }
        self.outbox.flush_texts();
        self.send_streams();
        self.param_protocol
            .poll(now_us, &self.params, &mut self.outbox);
        self.mission.poll(now_ms, &mut self.outbox);
    }

    /// The stream messages due now on each link; a LOCAL_POSITION_NED to the lockstep client
    /// opens a sample.
    fn send_streams(&mut self) {
        let mut due = std::mem::take(&mut self.due_scratch);
        due.clear();
        self.streams.due(self.time_us, &self.params, &mut due);
        for &(link, id) in &due {
            let since_us = self.streams.previous_sent_us(link, id);
            let sensor = sensors::build(id, self.time_us, since_us, &self.surroundings);
            if let Some(msg) = sensor.or_else(|| self.build(id)) {
                self.lockstep.sent(link, &msg);
                self.outbox.reply(link, msg);
            }
        }
        self.due_scratch = due;
    }

    fn apply_failsafe(&mut self, actions: &[FailsafeAction]) {
        let now_ms = self.now_ms();
        for a in actions {
            match *a {
                FailsafeAction::NeutralControls => self.rc.set_all(NEUTRAL_CHANNELS, now_ms),
                FailsafeAction::Disarm => {
                    self.autopilot.disarm(self.outbox.texts());
                }
                FailsafeAction::SetMode(m) => {
                    if self.set_mode(m.number()) != MavResult::MAV_RESULT_ACCEPTED {
                        self.autopilot.disarm(self.outbox.texts());
                    }
                }
            }
        }
    }

    /// Everything queued for the links since the last call.
    pub fn drain_outbox(&mut self) -> std::vec::Drain<'_, Outgoing> {
        self.outbox.drain()
    }

    /// Handles one received message, as ArduSub's `GCS_MAVLINK_Sub::handle_message` would:
    /// each protocol handler takes the messages of its family and ignores the rest; what they
    /// decode for the vehicle is carried out here.
    pub fn handle(&mut self, link: usize, header: &MavHeader, msg: &MavMessage) {
        let from = Sender::new(link, header);
        let us = self.addressee();
        if us.is(&from) {
            // Our own traffic reflected back (e.g. a broadcast): ignore.
            return;
        }
        let (now_us, now_ms) = (self.time_us, self.now_ms());
        // Before the pilot-input checks: the client's setpoint answers its sample even if
        // the autopilot then refuses it.
        self.lockstep.handle(from, msg, &self.params);
        self.mission
            .receive(from, msg, now_ms, us, &mut self.outbox, &mut self.counters);
        if let Some(input) = self
            .rc
            .handle(from, msg, now_ms, us, &self.params, &mut self.counters)
        {
            self.pilot_input(input);
        }
        if let Some(req) = commands::decode(from, msg, us, &mut self.counters) {
            self.command(&req);
        }
        if let Some(t) = position_target::decode(from, msg, us, &mut self.counters) {
            self.position_target(&t);
        }
        if let Some(change) = self.param_protocol.handle(
            from,
            msg,
            now_us,
            us,
            &mut self.params,
            &mut self.outbox,
            &mut self.counters,
        ) {
            self.param_changed(change.index);
            if change.index == P::SimLockstep as usize {
                self.lockstep.announced(change.from, change.value, now_ms);
            }
        }
        self.streams
            .handle(from, msg, now_us, us, &mut self.params, &mut self.counters);
        self.signing.handle(
            from,
            msg,
            self.autopilot.armed,
            us,
            &mut self.outbox,
            &mut self.counters,
        );
        if let Some(reply) = timesync::answer(msg, now_us) {
            self.outbox.reply(link, reply);
        }
        self.outbox.flush_texts();
    }

    /// A SET_POSITION_TARGET_* for GUIDED, from the navigation estimate's position and heading
    /// (ignored outside GUIDED, as ArduSub does).
    fn position_target(&mut self, t: &position_target::PositionTarget) {
        if self.autopilot.mode != Mode::Guided {
            return;
        }
        let nav = self.navigation_estimate();
        let origin = geodesy::GeoOrigin {
            lat_deg: self.cfg.origin_lat_deg,
            lon_deg: self.cfg.origin_lon_deg,
        };
        let here = [nav.pos_ned_m.x, nav.pos_ned_m.y, nav.pos_ned_m.z];
        let now_ms = self.now_ms();
        match t.resolve(here, nav.yaw_rad, origin) {
            (Some(p), _) => {
                self.autopilot.guided_set_destination(p);
            }
            (None, Some(v)) => {
                self.autopilot.guided_set_velocity(v, now_ms);
            }
            (None, None) => {}
        }
    }

    /// Pilot input accepted from the GCS: the joystick, the failsafe timers, the buttons.
    fn pilot_input(&mut self, input: FromGcs) {
        let now_ms = self.now_ms();
        match input {
            FromGcs::Heartbeat => self.failsafe.gcs_seen(now_ms),
            FromGcs::Sticks(sticks) => {
                let (chans, actions) =
                    self.joystick
                        .transform(sticks, now_ms, &self.params, self.outbox.texts());
                self.rc.set_all(chans, now_ms);
                self.failsafe.pilot_input_seen(now_ms);
                self.failsafe.gcs_seen(now_ms);
                for a in actions {
                    self.button(a);
                }
            }
            FromGcs::Override => self.failsafe.pilot_input_seen(now_ms),
        }
    }

    /// Carries out a decoded command and answers it (COMMAND_ACK, then the message asked for).
    fn command(&mut self, req: &CommandRequest) {
        use MavResult as R;
        let link = req.from.link;
        let now_us = self.time_us;
        let (result, follow_up) = match req.command {
            Command::Arm { checks } => (commands::accepted(self.arm(checks)), None),
            Command::Disarm => {
                self.autopilot.disarm(self.outbox.texts());
                (R::MAV_RESULT_ACCEPTED, None)
            }
            Command::SetMode(number) => (self.set_mode(number), None),
            Command::SetMessageInterval {
                msg_id,
                interval_us,
            } => {
                let ok = self.streams.set_interval(link, msg_id, interval_us, now_us);
                (commands::accepted(ok), None)
            }
            Command::GetMessageInterval(msg_id) => (
                R::MAV_RESULT_ACCEPTED,
                Some(self.streams.message_interval(link, msg_id, &self.params)),
            ),
            Command::RequestMessage(msg_id) => {
                let again = self.commands.answered(link, msg_id, now_us);
                match self.build(msg_id) {
                    Some(_) if again => (R::MAV_RESULT_ACCEPTED, None),
                    Some(m) => {
                        self.commands.record(link, msg_id, now_us);
                        (R::MAV_RESULT_ACCEPTED, Some(m))
                    }
                    None => (R::MAV_RESULT_FAILED, None),
                }
            }
            Command::RequestAutopilotCapabilities => (
                R::MAV_RESULT_ACCEPTED,
                self.build(AUTOPILOT_VERSION_DATA::ID),
            ),
            Command::Unsupported => (R::MAV_RESULT_UNSUPPORTED, None),
        };
        commands::answer(req, result, follow_up, &mut self.outbox);
    }

    /// Sets a parameter as PARAM_SET would (clamped, side effects applied), without
    /// sending anything. Returns the value stored.
    pub fn set_param(&mut self, name: &str, value: f32) -> Result<f32, ParamError> {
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
            self.streams.restart(None, None, self.time_us);
        }
    }

    fn set_mode(&mut self, number: u32) -> MavResult {
        let est = self.estimate();
        let now_ms = self.now_ms();
        let was_auto = self.autopilot.mode == Mode::Auto;
        if number == Mode::Auto.number() && !was_auto {
            let origin = geodesy::GeoOrigin {
                lat_deg: self.cfg.origin_lat_deg,
                lon_deg: self.cfg.origin_lon_deg,
            };
            let items = mode_auto::items_from_mission(self.mission.items(), origin);
            self.autopilot
                .load_mission(items, self.mission.resume_seq());
        }
        let ok = self
            .autopilot
            .set_mode_with(number, &est, now_ms, &self.params, self.outbox.texts())
            .is_ok();
        self.auto_output();
        if was_auto && self.autopilot.mode != Mode::Auto {
            // ModeAuto::exit → mission.stop(): MISSION_CURRENT shows it paused.
            self.mission.stop_flying();
        }
        commands::accepted(ok)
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
                self.outbox.texts(),
            )
            .is_ok()
    }

    fn button(&mut self, a: ButtonAction) {
        match a {
            ButtonAction::Arm => {
                self.arm(true);
            }
            ButtonAction::Disarm => {
                self.autopilot.disarm(self.outbox.texts());
            }
            ButtonAction::ModeManual => {
                self.set_mode(Mode::Manual.number());
            }
            ButtonAction::ModeDepthHold => {
                self.set_mode(Mode::AltHold.number());
            }
            ButtonAction::ModeStabilize => {
                self.set_mode(Mode::Stabilize.number());
            }
            ButtonAction::GainInc | ButtonAction::GainDec => {}
        }
    }

    /// Arms without checks (tests and benchmarks that skip the boot sequence).
    pub fn force_arm_for_test(&mut self) {
        self.failsafe.gcs_seen(self.now_ms());
        self.arm(false);
        self.outbox.discard_texts();
    }
}

#[cfg(test)]
mod tests;
