//! The mission flown against the emulator in-process and without sockets: the one
//! mission supervisor (`crate::mission::supervisor`) driven over the emulator's [`Sim`],
//! stepped at its physics rate. Every message the vehicle emits goes through the same
//! vehicle-state machine the link uses and then to the supervisor; what the supervisor
//! commands goes back as the same MAVLink messages (MANUAL_CONTROL / RC_CHANNELS_OVERRIDE,
//! COMMAND_LONG, PARAM_REQUEST_READ), before simulated time moves on.
//!
//! The driver does what the link does over UDP: a GCS HEARTBEAT every second of vehicle
//! time, a TIMESYNC request every second, the keep-alive setpoint (answering each sample
//! the supervisor does not answer, as the link does in lockstep). The vehicle's failsafes
//! and pilot-gain scaling act as on a real link. Deterministic for a seed, and as fast as
//! the CPU allows: `companion tune --verify` flies proposals with it, and tests fly whole
//! seed missions with the paper's parameters on the T200 model. The supervisor's wall
//! clock is simulated time here.
//!
//! # Link model
//! [`LinkModel`] puts a seeded link between the two: each message is delayed by its
//! direction's delay plus a uniform jitter (so messages overtake each other, as over a
//! real network), or lost. Down: everything the vehicle sends. Up: everything the
//! companion sends (setpoints, heartbeats, TIMESYNC, and the requests, which the
//! supervisor retries as it does over UDP); a lost or late setpoint leaves the vehicle on
//! the previous one, as ArduSub holds the last pilot input until its 3 s timeout. Here the
//! vehicle is not held for the companion: simulated time runs on while messages travel,
//! as with a real vehicle. The companion measures the delay with TIMESYNC and the
//! controller predicts over it (`[latency]`), as over UDP.

use crate::config::controller::ControllerConfig;
use crate::control::{AxisDemand, FlightMetrics};
use crate::link::setpoint::{SetpointKind, encode_setpoint, gcs_heartbeat};
use crate::link::timesync::{TimeSync, TimeSyncStats};
use crate::link::vehicle::{Heard, VehicleState};
use crate::mission::outcome::{Ending, FlightOutcome, LockstepUse, LogStats, RunError};
use crate::mission::supervisor::{
    ActuatorSetup, Command, Event, OperatorRequest, Supervisor, SupervisorParams, View, log,
};
use crate::mission::tune::FunnelCheck;
use crate::output::csvlog::ControlRecord;
use crate::output::delivered::DeliveredThrust;
use crate::output::recorder::{DEFAULT_CAPACITY, ProgressSetup, Recorder, StepLog};
use crate::tlog::Tlog;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use planner::types::Leg;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use vehicle_emu::model::params::VehicleParams;
use vehicle_emu::sim::{Sim, SimConfig};

/// How an in-process flight is set up.
#[derive(Debug, Clone)]
pub struct SimFlight {
    /// The supervisor's configuration, as for a flight over UDP (its actuator model is
    /// the companion's belief about the vehicle).
    pub supervisor: SupervisorParams,
    /// The emulated vehicle (its current, noise and seed in `environment`).
    pub vehicle: VehicleParams,
    pub sim: SimConfig,
    /// Keep every control.csv row in the outcome.
    pub keep_records: bool,
    /// Give up after this much simulated time, s (a harness guard; the watchdogs end
    /// a stuck mission long before).
    pub max_sim_s: f64,
    /// Loop delay, s: each setpoint reaches the vehicle this long after the sample it
    /// answers (a link's latency, or a paced emulator outrunning the companion); added
    /// to the up-link delay of `link`.
    pub loop_delay_s: f64,
    /// The link between companion and vehicle (default: none, instant and lossless).
    pub link: LinkModel,
    /// Replanning around what the sonar finds (with `supervisor.replan_sonar_hz`): the
    /// obstacle map runs in the loop, each replan on a worker thread, its answer
    /// delivered `hold_s` of vehicle time after the ask (the loop waits for the worker if
    /// it is slower), so a flight stays a function of its seed.
    pub replan: Option<crate::mission::replanning::ReplanSetup>,
}

/// One direction of a simulated link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkDirection {
    /// Mean delay, s.
    pub delay_s: f64,
    /// Each message's delay is `delay_s` + uniform(−jitter, +jitter), at least 0, s.
    pub jitter_s: f64,
    /// Probability that a message is lost, [0, 1).
    pub loss: f64,
}

impl LinkDirection {
    fn is_ideal(&self) -> bool {
        self.delay_s == 0.0 && self.jitter_s == 0.0 && self.loss == 0.0
    }
}

/// A seeded link both ways; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkModel {
    /// Vehicle → companion.
    pub down: LinkDirection,
    /// Companion → vehicle.
    pub up: LinkDirection,
    pub seed: u64,
}

impl LinkModel {
    /// The same delay, jitter and loss both ways.
    pub fn symmetric(delay_s: f64, jitter_s: f64, loss: f64, seed: u64) -> Self {
        let d = LinkDirection {
            delay_s,
            jitter_s,
            loss,
        };
        LinkModel {
            down: d,
            up: d,
            seed,
        }
    }

    /// Delays and jitters finite, in [0, 10] s; loss in [0, 1).
    pub fn validate(&self) -> Result<(), String> {
        for (name, d) in [("down", &self.down), ("up", &self.up)] {
            for (what, v) in [("delay", d.delay_s), ("jitter", d.jitter_s)] {
                if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                    return Err(format!("link {name} {what} must be in [0, 10] s, got {v}"));
                }
            }
            if !(d.loss.is_finite() && (0.0..1.0).contains(&d.loss)) {
                return Err(format!(
                    "link {name} loss must be in [0, 1), got {}",
                    d.loss
                ));
            }
        }
        Ok(())
    }
}

/// splitmix64: a small, seeded, portable generator (the flight must be a function of the seed).
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Messages in flight one way, delivered in order of arrival time (then of sending).
struct Channel {
    dir: LinkDirection,
    rng: Rng,
    seq: u64,
    /// (arrival µs, sequence, message), sorted.
    queue: std::collections::VecDeque<(u64, u64, MavMessage)>,
    lost: u64,
    sent: u64,
}

impl Channel {
    fn new(dir: LinkDirection, seed: u64) -> Self {
        Channel {
            dir,
            rng: Rng(seed),
            seq: 0,
            queue: Default::default(),
            lost: 0,
            sent: 0,
        }
    }

    /// Sends at `now_us`; `Some(msg)` when it arrives at once (an ideal direction).
    fn send(&mut self, now_us: u64, msg: MavMessage) -> Option<MavMessage> {
        self.sent += 1;
        if self.dir.is_ideal() {
            return Some(msg);
        }
        if self.dir.loss > 0.0 && self.rng.next_f64() < self.dir.loss {
            self.lost += 1;
            return None;
        }
        let jitter = if self.dir.jitter_s > 0.0 {
            (2.0 * self.rng.next_f64() - 1.0) * self.dir.jitter_s
        } else {
            0.0
        };
        let at = now_us + ((self.dir.delay_s + jitter).max(0.0) * 1e6).round() as u64;
        self.seq += 1;
        let key = (at, self.seq);
        let i = self.queue.partition_point(|(t, s, _)| (*t, *s) <= key);
        self.queue.insert(i, (at, self.seq, msg));
        None
    }

    /// The next message arrived by `now_us`.
    fn arrived(&mut self, now_us: u64) -> Option<MavMessage> {
        if self.queue.front().is_some_and(|(t, _, _)| *t <= now_us) {
            self.queue.pop_front().map(|(_, _, m)| m)
        } else {
            None
        }
    }
}

impl SimFlight {
    /// `controller` flown on `vehicle`, which the companion's actuator model also takes
    /// as the truth; the survey depth is the default one, the emulator's position
    /// estimate comes 5 s after boot (ArduSub SITL: 41 s), and it runs as fast as the CPU.
    pub fn new(controller: ControllerConfig, vehicle: VehicleParams) -> Self {
        let mut supervisor = SupervisorParams::new(controller);
        supervisor.actuator = ActuatorSetup {
            params: Default::default(),
            vehicle: vehicle.clone(),
        };
        supervisor.depth_m = Some(crate::config::mission::DEFAULT_SURVEY_DEPTH_M);
        SimFlight {
            supervisor,
            vehicle,
            sim: SimConfig {
                pos_delay_s: 5.0,
                speedup: 0.0,
                ..SimConfig::default()
            },
            keep_records: false,
            max_sim_s: 100_000.0,
            loop_delay_s: 0.0,
            link: LinkModel::default(),
            replan: None,
        }
    }
}

/// What an in-process flight did.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    pub ending: Ending,
    pub metrics: FlightMetrics,
    /// Condition (10) as the supervisor checked it before flying.
    pub funnel: Option<FunnelCheck>,
    pub lockstep: LockstepUse,
    pub timesync: TimeSyncStats,
    /// Every control.csv row, with `keep_records`.
    pub records: Vec<ControlRecord>,
    /// Simulated seconds from boot to the end.
    pub sim_time_s: f64,
    /// Messages lost on the link model, [down, up].
    pub link_lost: [u64; 2],
    /// The thrust that reached the vehicle: every setpoint as the vehicle read it, every
    /// SERVO_OUTPUT_RAW through the vehicle's own thrusters.
    pub delivered: DeliveredThrust,
    /// Contacts of the hull with the world, as the Sim counted them.
    pub contacts: u64,
    /// The replans flown around discovered obstacles.
    pub replans: crate::mission::replanning::ReplanLog,
}

/// Our header on the emulator's link 0 (the companion's GCS identity).
const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// What watches an in-process flight besides the supervisor: the frames both ways (for a
/// tlog), the flown steps (control.csv), and whether to stop.
pub trait Taps {
    /// A message sent by `header`'s system at simulated time `t_us`: the companion's when
    /// it sends it, the vehicle's when it arrives.
    fn frame(&mut self, _header: &MavHeader, _msg: &MavMessage, _t_us: u64) {}
    /// The vehicle's six motor outputs changed (µs): the Sim's own thruster commands, not
    /// the SERVO_OUTPUT_RAW samples of them.
    fn outputs(&mut self, _pwm_us: &[u16; 6]) {}
    /// A flown control step.
    fn step(&mut self, _s: Box<StepLog>) {}
    fn flush(&mut self) {}
    /// Ctrl-C: asked once a simulated millisecond or so.
    fn interrupted(&self) -> bool {
        false
    }
}

/// Keeps the control.csv rows in memory (or nothing), and the thrust that reached the
/// vehicle.
struct KeepRows {
    keep: bool,
    rows: Vec<ControlRecord>,
    delivered: DeliveredThrust,
}

impl Taps for KeepRows {
    fn frame(&mut self, header: &MavHeader, msg: &MavMessage, _t_us: u64) {
        // Every change of the outputs comes through `outputs`; their 2 Hz samples add nothing.
        if !matches!(msg, MavMessage::SERVO_OUTPUT_RAW(_)) {
            self.delivered.observe(header, msg);
        }
    }

    fn outputs(&mut self, pwm_us: &[u16; 6]) {
        self.delivered.motor_outputs(pwm_us);
    }

    fn step(&mut self, s: Box<StepLog>) {
        if self.keep {
            self.rows.push(s.row);
        }
    }
}

/// The companion side of the in-process link: what it sends goes up through the model.
struct Companion<'t, T: Taps> {
    up: Channel,
    kind: SetpointKind,
    target: (u8, u8),
    keepalive: Option<AxisDemand>,
    /// Someone else flies (a takeover): no setpoint of ours reaches the vehicle.
    silent: bool,
    /// The vehicle's odometry count when we last sent a setpoint.
    answered: u64,
    seq: u8,
    /// Messages sent, for the link counters.
    sent: u64,
    /// Replans the supervisor asked for, for the worker.
    asks: Vec<crate::mission::replanning::ReplanAsk>,
    taps: &'t mut T,
}

impl<T: Taps> Companion<'_, T> {
    fn send(&mut self, sim: &mut Sim, msg: MavMessage) {
        let header = MavHeader {
            sequence: self.seq,
            ..GCS
        };
        self.seq = self.seq.wrapping_add(1);
        self.sent += 1;
        self.taps.frame(&header, &msg, sim.time_us());
        if let Some(m) = self.up.send(sim.time_us(), msg) {
            sim.handle(0, &GCS, &m);
        }
    }

    fn setpoint(&mut self, sim: &mut Sim, d: AxisDemand, vehicle: &VehicleState, gain: f64) {
        if self.silent {
            return;
        }
        let (msg, _) = encode_setpoint(d, self.kind, gain, self.target.0, self.target.1);
        self.send(sim, msg);
        self.answered = vehicle.odometry_count;
    }

    /// Does what the supervisor asked, in order.
    fn execute(
        &mut self,
        cmds: &mut Vec<Command>,
        sim: &mut Sim,
        vehicle: &VehicleState,
        gain: f64,
    ) {
        for cmd in cmds.drain(..) {
            match cmd {
                Command::Setpoint(d) => self.setpoint(sim, d, vehicle, gain),
                Command::KeepAlive(k) => self.keepalive = k,
                Command::Request { request, attempt } => {
                    let m = request.message(attempt, self.target);
                    self.send(sim, m);
                }
                // Each sample is answered before simulated time moves on: the lockstep
                // the emulator offered holds by construction. The loop sees the end.
                Command::Lockstep | Command::End(_) => {}
                Command::Flush => self.taps.flush(),
                Command::Record(s) => self.taps.step(s),
                Command::Say { level, text } => log(level, &text),
                Command::Answer { to, result, text } => {
                    tracing::info!(%to, ?result, "{text}")
                }
                Command::Silence(on) => self.silent = on,
                // The in-process vehicle has no GCS to tell: the Say beside it logs it.
                Command::StatusText { .. } => {}
                Command::Replan(ask) => self.asks.push(*ask),
            }
        }
    }
}

/// What the loop hands back besides the taps' records.
struct Loop {
    flown: crate::mission::supervisor::Flown,
    timesync: TimeSyncStats,
    sim_time_s: f64,
    link_lost: [u64; 2],
    messages: [u64; 2],
    heartbeats_out: u64,
    statustexts: Vec<crate::link::StatusText>,
    contacts: u64,
}

/// Flies `path` in-process; see the module doc. An error is a harness failure (bad
/// parameters, no ending within `max_sim_s`); every flight's ending is in the outcome.
pub fn fly(path: &[[f64; 2]], legs: &[Leg], f: &SimFlight) -> Result<SimOutcome, String> {
    let mut taps = KeepRows {
        keep: f.keep_records,
        rows: Vec::new(),
        delivered: DeliveredThrust::new(&f.supervisor.actuator.vehicle, &f.vehicle),
    };
    let l = run_loop(path, legs, f, &mut taps)?;
    Ok(SimOutcome {
        ending: l.flown.ending,
        metrics: l.flown.metrics,
        funnel: l.flown.funnel,
        lockstep: l.flown.lockstep,
        timesync: l.timesync,
        records: taps.rows,
        sim_time_s: l.sim_time_s,
        link_lost: l.link_lost,
        delivered: taps.delivered,
        contacts: l.contacts,
        replans: l.flown.replans,
    })
}

fn run_loop<T: Taps>(
    path: &[[f64; 2]],
    legs: &[Leg],
    f: &SimFlight,
    taps: &mut T,
) -> Result<Loop, String> {
    f.link.validate()?;
    if !(f.loop_delay_s.is_finite() && f.loop_delay_s >= 0.0) {
        return Err(format!("loop delay must be >= 0 s, got {}", f.loop_delay_s));
    }
    let mut sup = Supervisor::new(path, legs, f.supervisor.clone()).map_err(|e| e.to_string())?;
    let mut sim_cfg = f.sim.clone();
    // An instant, lossless link answers every sample before time moves on: that is
    // lockstep, and the emulator says it offers it. Over a modelled link it runs free.
    sim_cfg.lockstep = f.link == LinkModel::default() && f.loop_delay_s == 0.0;
    let mut sim = Sim::new(sim_cfg, f.vehicle.clone());
    let mut up_dir = f.link.up;
    up_dir.delay_s += f.loop_delay_s;
    let mut c = Companion {
        up: Channel::new(up_dir, f.link.seed ^ 0x5550),
        kind: f.supervisor.setpoint,
        target: (sim.header().system_id as u8, sim.cfg.compid),
        keepalive: None,
        silent: false,
        answered: 0,
        seq: 0,
        sent: 0,
        asks: Vec::new(),
        taps,
    };
    let mut watch = f
        .replan
        .as_ref()
        .map(crate::mission::replanning::ObstacleWatch::new);
    let mut worker = f
        .replan
        .as_ref()
        .map(crate::mission::replanning::ReplanWorker::start);
    let hold_us = f
        .replan
        .as_ref()
        .map_or(0, |r| (r.params.hold_s * 1e6) as u64);
    // The replan in progress: when its answer is due (vehicle time, µs).
    let mut replan_due_us: Option<u64> = None;
    let mut down = Channel::new(f.link.down, f.link.seed ^ 0x444f_574e);
    let assumed_gain = f.supervisor.assumed_pilot_gain;
    let mut vehicle_header = sim.header();
    let heartbeat = gcs_heartbeat();
    let mut vehicle = VehicleState::default();
    // The companion's clock is simulated time here: TIMESYNC measures the model's delay.
    let mut timesync = TimeSync::default();
    let mut next_timesync_ms = 0u32;
    let mut next_heartbeat_ms = 0u32;
    let mut heartbeats_out = 0u64;
    let mut received = 0u64;
    let mut interrupt_sent = false;
    let mut cmds = Vec::new();
    let mut inbox: Vec<MavMessage> = Vec::new();
    let mut last_pwm = sim.pwm;
    sup.start(0.0);
    while !sup.is_done() {
        sim.step();
        if sim.pwm != last_pwm {
            last_pwm = sim.pwm;
            c.taps.outputs(&last_pwm);
        }
        while let Some(m) = c.up.arrived(sim.time_us()) {
            sim.handle(0, &GCS, &m);
        }
        let now_ms = sim.time_boot_ms();
        let now_us = sim.time_us();
        let now_ns = now_us as i64 * 1000;
        let wall_s = now_us as f64 * 1e-6;
        if now_ms >= next_heartbeat_ms {
            c.send(&mut sim, heartbeat.clone());
            heartbeats_out += 1;
            next_heartbeat_ms = now_ms + 1000;
        }
        if now_ms >= next_timesync_ms {
            let req = timesync.request(now_ns);
            c.send(&mut sim, req);
            next_timesync_ms = now_ms + 1000;
        }
        if wall_s > f.max_sim_s {
            return Err(format!(
                "no ending after {} s of simulated time (in phase {})",
                f.max_sim_s,
                sup.phase_name()
            ));
        }
        inbox.clear();
        // The emulator streams SIMSTATE (its truth) in EXTRA1 as ArduPilot SITL does: the
        // true track reaches the companion through the same message as against SITL.
        for o in sim.drain_outbox() {
            inbox.extend(down.send(now_us, o.msg));
        }
        while let Some(m) = down.arrived(now_us) {
            inbox.push(m);
        }
        let mut heard_any = false;
        for msg in &inbox {
            received += 1;
            c.taps.frame(&vehicle_header, msg, now_us);
            vehicle_header.sequence = vehicle_header.sequence.wrapping_add(1);
            let samples = vehicle.odometry_count;
            if vehicle.observe(&vehicle_header, msg, None) == Heard::Other {
                continue;
            }
            match msg {
                MavMessage::TIMESYNC(t) => {
                    timesync.on_timesync(t, now_ns);
                }
                MavMessage::LOCAL_POSITION_NED(p) if vehicle.odometry_count > samples => {
                    timesync.observe_sample_age(p.time_boot_ms, now_ns);
                }
                _ => {}
            }
            heard_any = true;
            let view = View {
                wall_s,
                vehicle: &vehicle,
                rtt_s: timesync.rtt_s(),
            };
            sup.handle(&view, Event::Heard(msg), &mut cmds);
            // The sonar into the obstacle map; its news to the supervisor.
            if let (MavMessage::OBSTACLE_DISTANCE(m), Some(w)) = (msg, watch.as_mut())
                && let Some(obs) = w.scan(m, &vehicle)
            {
                sup.handle(&view, Event::Obstacles(&obs), &mut cmds);
            }
            let gain = vehicle.pilot_gain.unwrap_or(assumed_gain);
            c.execute(&mut cmds, &mut sim, &vehicle, gain);
            for ask in c.asks.drain(..) {
                if let Some(w) = worker.as_mut() {
                    w.submit(ask);
                    replan_due_us = Some(now_us + hold_us);
                }
            }
            // The keep-alive answers each sample nobody answered.
            if vehicle.odometry_count > c.answered
                && let Some(d) = c.keepalive
            {
                c.setpoint(&mut sim, d, &vehicle, gain);
            }
            if sup.is_done() {
                break;
            }
        }
        if sup.is_done() {
            break;
        }
        if let (Some(due), Some(w)) = (replan_due_us, worker.as_mut())
            && now_us >= due
        {
            replan_due_us = None;
            let r = w.wait();
            let view = View {
                wall_s,
                vehicle: &vehicle,
                rtt_s: timesync.rtt_s(),
            };
            sup.handle(&view, Event::Replanned(&r), &mut cmds);
            let gain = vehicle.pilot_gain.unwrap_or(assumed_gain);
            c.execute(&mut cmds, &mut sim, &vehicle, gain);
            for ask in c.asks.drain(..) {
                w.submit(ask);
                replan_due_us = Some(now_us + hold_us);
            }
        }
        let interrupt = !interrupt_sent && now_us.is_multiple_of(1000) && c.taps.interrupted();
        if !heard_any || interrupt {
            let view = View {
                wall_s,
                vehicle: &vehicle,
                rtt_s: timesync.rtt_s(),
            };
            let event = if interrupt {
                interrupt_sent = true;
                Event::Operator(OperatorRequest::Interrupt)
            } else {
                Event::Tick
            };
            sup.handle(&view, event, &mut cmds);
            let gain = vehicle.pilot_gain.unwrap_or(assumed_gain);
            c.execute(&mut cmds, &mut sim, &vehicle, gain);
        }
    }
    let sent = c.sent;
    let up_lost = c.up.lost;
    Ok(Loop {
        flown: sup.finish(),
        timesync: timesync.stats(),
        sim_time_s: sim.time_us() as f64 * 1e-6,
        link_lost: [down.lost, up_lost],
        messages: [received, sent],
        heartbeats_out,
        statustexts: vehicle.statustexts,
        contacts: sim.surroundings.contacts().count(),
    })
}

/// Where an in-process flight leaves its records, as a flight over a link does.
pub struct Recording {
    pub out_dir: PathBuf,
    pub progress: ProgressSetup,
    /// Set by Ctrl-C, SIGTERM, SIGHUP.
    pub interrupted: Arc<AtomicBool>,
}

/// The tlog and control.csv of an in-process flight. Frames are stamped with the wall
/// clock at the start plus simulated time, so the tlog reads as the flight's own time.
struct Files {
    tlog: Tlog,
    recorder: Recorder,
    start_unix_us: u64,
    buf: Vec<u8>,
    interrupted: Arc<AtomicBool>,
}

impl Taps for Files {
    fn frame(&mut self, header: &MavHeader, msg: &MavMessage, t_us: u64) {
        self.buf.clear();
        mavedge::encode(*header, msg, None, &mut self.buf);
        if let Err(e) = self
            .tlog
            .write_frame_at(self.start_unix_us + t_us, &self.buf)
        {
            tracing::error!("writing the tlog failed: {e}");
        }
    }

    fn step(&mut self, s: Box<StepLog>) {
        // The vehicle's clock waits for us here: never drop a row.
        self.recorder.record(s, true);
    }

    fn flush(&mut self) {
        let _ = self.tlog.flush();
        self.recorder.flush();
    }

    fn interrupted(&self) -> bool {
        self.interrupted.load(Ordering::Relaxed)
    }
}

/// Flies `path` in-process as `companion mission` does with its embedded emulator: the
/// same supervisor, control.csv and telemetry.tlog in `rec.out_dir`, and the outcome a
/// flight over a link gives.
pub fn fly_recorded(
    path: &[[f64; 2]],
    legs: &[Leg],
    f: &SimFlight,
    rec: Recording,
) -> Result<FlightOutcome, RunError> {
    let io = |path: &std::path::Path| {
        let path = path.to_path_buf();
        move |source| RunError::Output { path, source }
    };
    std::fs::create_dir_all(&rec.out_dir).map_err(io(&rec.out_dir))?;
    let tlog_path = rec.out_dir.join("telemetry.tlog");
    let csv_path = rec.out_dir.join("control.csv");
    let tlog = Tlog::create(&tlog_path).map_err(io(&tlog_path))?;
    let recorder =
        Recorder::start(&csv_path, rec.progress, DEFAULT_CAPACITY).map_err(io(&csv_path))?;
    let start_unix_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    let mut files = Files {
        tlog,
        recorder,
        start_unix_us,
        buf: Vec::with_capacity(300),
        interrupted: rec.interrupted,
    };
    let wall = std::time::Instant::now();
    let l = run_loop(path, legs, f, &mut files)
        .map_err(|e| RunError::Plan(crate::mission::outcome::StartFailure::Plan { error: e }))?;
    let wall_s = wall.elapsed().as_secs_f64();
    tracing::info!(
        vehicle_time_s = format!("{:.1}", l.sim_time_s),
        wall_time_s = format!("{wall_s:.2}"),
        speedup = format!("{:.0}", l.sim_time_s / wall_s.max(1e-9)),
        "in-process flight: vehicle time / wall time"
    );
    let _ = files.tlog.flush();
    let (rows, dropped) = files.recorder.finish();
    let mut link = crate::link::LinkStats {
        heartbeats_out: l.heartbeats_out,
        ..Default::default()
    };
    link.traffic.messages_in = l.messages[0];
    link.traffic.messages_out = l.messages[1];
    Ok(FlightOutcome {
        ending: l.flown.ending,
        funnel: l.flown.funnel,
        controller: l.flown.controller,
        metrics: l.flown.metrics,
        lockstep: l.flown.lockstep,
        link,
        timesync: Some(l.timesync),
        control_latency: None,
        log: LogStats { rows, dropped },
        statustexts: l.statustexts,
        replans: l.flown.replans,
        tlog_path,
        csv_path,
        takeovers: l.flown.takeovers,
        pauses: l.flown.pauses,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::mission::Mission;
    use crate::control::actuator::Compensation;
    use crate::control::invariants::assert_inside_funnel;
    use crate::mission::outcome::AbortReason;

    /// Plans a mission file (or bare workspace) of the repository and flies it in-process.
    fn fly_mission(rel: &str, tweak: impl FnOnce(&mut SimFlight)) -> (SimOutcome, planner::Plan) {
        let m = Mission::load(&crate::config::mission::repo_root().join(rel)).unwrap();
        let ws = planner::workspace::load(&m.workspace_path, &Default::default())
            .unwrap()
            .workspace;
        let plan = planner::pipeline::plan(&ws, &m.planner).unwrap();
        let mut f = SimFlight::new(m.controller.clone(), m.actuator_vehicle.clone());
        f.supervisor.depth_m = m.vehicle.depth_m;
        tweak(&mut f);
        (fly(&plan.path, &plan.legs, &f).unwrap(), plan)
    }

    /// Section 4.3's parameters, unchanged, on the emulator's T200 model (dead band, curve,
    /// lag): the whole mission inside the funnel, within τ_max where the thrust reaches the
    /// vehicle, with its coverage, in about the time the path takes at cruise speed.
    fn assert_funnel_held(o: &SimOutcome, plan: &planner::Plan, f_tau_max: [f64; 2]) {
        assert_eq!(o.ending, Ending::Completed);
        let m = &o.metrics;
        assert_eq!(m.funnel_violations, 0, "max |e|/rho {}", m.max_error_ratio);
        assert!(m.max_error_ratio < 1.0);
        assert_thrust_delivered_within(o, f_tau_max);
        let cov = crate::output::report::flown_coverage(plan, &m.trajectory).coverage;
        assert!(cov >= 0.98, "coverage {cov}");
        let nominal = plan.path_length_m / 0.3;
        assert!(
            m.mission_time_s <= 1.3 * nominal,
            "{} vs {nominal}",
            m.mission_time_s
        );
    }

    /// Every setpoint as the vehicle read it (pilot gain, truncation) and every motor output
    /// it reported, through the vehicle's own thrusters, within τ_max (and the effective
    /// τ_max the pilot gain leaves).
    fn assert_thrust_delivered_within(o: &SimOutcome, tau_max: [f64; 2]) {
        let eff = o.metrics.tau_max_effective;
        let limit = [tau_max[0].min(eff[0]), tau_max[1].min(eff[1])];
        let s = o.delivered.check(limit).unwrap_or_else(|e| panic!("{e}"));
        assert!(s.setpoints as u64 >= o.metrics.steps, "{s:?}");
        assert!(s.outputs as f64 >= o.metrics.mission_time_s, "{s:?}");
    }

    #[test]
    fn left_seed_mission_holds_section_4_3_funnels_on_the_t200_model() {
        let (o, plan) = fly_mission("params/missions/left.toml", |f| f.keep_records = true);
        assert_funnel_held(&o, &plan, [0.3, 0.5]);
        let e = |i: usize| o.records.iter().map(|r| r.e_m[i]).collect::<Vec<f64>>();
        let rho = |i: usize| o.records.iter().map(|r| r.rho_p_m[i]).collect::<Vec<f64>>();
        assert_inside_funnel("surge", &e(0), &rho(0));
        assert_inside_funnel("sway", &e(1), &rho(1));
        assert!(o.records.len() as u64 == o.metrics.steps);
        // And the thrust does not chatter between its limits to hold it (real T200s
        // would buzz): under 1 % of the steps saturated on either axis.
        for i in 0..2 {
            assert!(
                o.metrics.saturated_steps[i] * 100 < o.metrics.steps,
                "axis {i}: {} of {} steps saturated",
                o.metrics.saturated_steps[i],
                o.metrics.steps
            );
        }
    }

    fn vehicle_file(rel: &str) -> VehicleParams {
        vehicle_emu::model::params::load(crate::config::mission::repo_root().join(rel)).unwrap()
    }

    /// Issue 16's vehicle off the table (params/vehicle/bluerov2-14v.toml: 14 % less
    /// thrust, a wider dead band, a more quadratic curve, a slower ESC) flown while the
    /// companion inverts bluerov2.toml: the funnels hold with section 4.3's parameters
    /// and the thrust that reaches it stays within τ_max of its own authority.
    #[test]
    fn left_seed_mission_holds_its_funnels_on_thrusters_off_the_table() {
        let weak = vehicle_file("params/vehicle/bluerov2-14v.toml");
        let (o, plan) = fly_mission("params/missions/left.toml", |f| {
            assert_ne!(f.vehicle.t200, weak.t200, "the table is not the vehicle");
            f.vehicle = weak.clone();
        });
        assert_funnel_held(&o, &plan, [0.3, 0.5]);
    }

    /// Issue 16's white odometry noise (2 cm / 1 cm/s, the vehicle file's keys) with the
    /// thrusters off the table: the measurement filter measures the noise and the law holds
    /// section 4.3's funnels on the filtered estimate, on time, and the true track (the
    /// Sim's truth as SIMSTATE) covers the workspace. Unfiltered, the same flight broke its
    /// funnel (measured: 22 violations, 7694 s, 15 % saturated).
    #[test]
    fn left_seed_mission_holds_its_funnels_on_noisy_odometry_and_covers_the_seafloor() {
        let weak = vehicle_file("params/vehicle/bluerov2-14v.toml");
        let (o, plan) = fly_mission("params/missions/left.toml", |f| {
            f.vehicle = weak.clone();
            f.vehicle.environment.odometry_pos_noise_std_m = 0.02;
            f.vehicle.environment.odometry_vel_noise_std_mps = 0.01;
        });
        assert_funnel_held(&o, &plan, [0.3, 0.5]);
        let m = &o.metrics;
        assert!(
            m.filtered_steps * 10 > m.steps * 9,
            "{} of {}",
            m.filtered_steps,
            m.steps
        );
        assert!(
            (m.measurement_noise.pos_std_m - 0.02).abs() < 0.004,
            "{:?}",
            m.measurement_noise
        );
        let t = crate::output::report::truth_summary(&plan, m);
        let cov = t.coverage_true.unwrap_or_else(|| panic!("{:?}", t.reason));
        assert!(cov >= 0.97, "coverage on the seafloor {cov}");
        assert_eq!(t.steps as u64, m.steps, "a truth at every step");
        // The estimate's error is the noise: a few σ at most.
        let max_e = t.max_estimate_error_m.unwrap();
        assert!(max_e > 0.02 && max_e < 0.15, "{t:?}");
    }

    #[test]
    fn right_seed_mission_holds_its_funnels_against_a_current() {
        let (o, plan) = fly_mission("params/missions/right.toml", |f| {
            f.vehicle.environment.current_ned_mps = [0.0, 0.1, 0.0];
        });
        assert_funnel_held(&o, &plan, [0.3, 0.5]);
    }

    #[test]
    fn compensation_keeps_the_mission_on_time_under_loop_delay() {
        // 50 ms between sample and setpoint (a tether, or a paced emulator the companion
        // lags behind): with the dead band and curve compensated the mission keeps its
        // pace; sent uncompensated, the small demands at every stop vanish in the dead
        // band and the vehicle creeps (measured 3416 s against 3467 s on this mission).
        let delayed = |f: &mut SimFlight| f.loop_delay_s = 0.05;
        let (with, plan) = fly_mission("params/missions/left.toml", delayed);
        let (without, _) = fly_mission("params/missions/left.toml", |f| {
            delayed(f);
            f.supervisor.actuator.params.compensation = Compensation::Off;
        });
        assert_funnel_held(&with, &plan, [0.3, 0.5]);
        assert!(
            with.metrics.mission_time_s < without.metrics.mission_time_s,
            "{} vs {}",
            with.metrics.mission_time_s,
            without.metrics.mission_time_s
        );
    }

    /// The box of tests/tests/e2e_mission.rs: 10 m × 6 m swept at a 1 m footprint.
    fn box_plan() -> planner::Plan {
        let mut path = Vec::new();
        for i in 0..6 {
            let y = 0.5 + i as f64;
            let (a, b) = if i % 2 == 0 { (0.5, 9.5) } else { (9.5, 0.5) };
            path.push([a, y]);
            path.push([b, y]);
        }
        serde_json::from_value(serde_json::json!({
            "workspace": {"name": "box", "footprint_m": 1.0,
                "boundary": [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]], "obstacles": []},
            "decomposition": "none", "transitions": "straight", "num_sweeps": 6, "num_turns": 5,
            "sweep_length_m": 54.0, "transition_length_m": 5.0, "path_length_m": 59.0,
            "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
            "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
        }))
        .unwrap()
    }

    fn fly_box(tweak: impl FnOnce(&mut SimFlight)) -> (SimOutcome, planner::Plan) {
        let m =
            Mission::load(&crate::config::mission::repo_root().join("params/missions/left.toml"))
                .unwrap();
        let plan = box_plan();
        let mut f = SimFlight::new(m.controller.clone(), m.actuator_vehicle.clone());
        f.supervisor.depth_m = m.vehicle.depth_m;
        tweak(&mut f);
        (fly(&plan.path, &plan.legs, &f).unwrap(), plan)
    }

    /// The box on `dvl-a50+ugps` 2 m above a 4 m floor: 1 Hz acoustic fixes move the
    /// estimate by decimetres the vehicle never flew.
    fn on_acoustic_fixes(f: &mut SimFlight) {
        f.vehicle.navigation.preset = vehicle_emu::model::navigation::Preset::DvlA50Ugps;
        f.vehicle.environment.floor_depth_m = 4.0;
    }

    /// Issue 16's CI flight on `dvl-a50` (2 m above a 4 m floor, dead reckoning on the DVL):
    /// the box completes inside section 4.3's funnels on the estimate, the true coverage is
    /// reported from the emulator's SIMSTATE, and it is below the estimate's, as drift makes it.
    #[test]
    fn the_box_on_dead_reckoning_holds_its_funnels_and_reports_a_lower_true_coverage() {
        let (o, plan) = fly_box(|f| {
            f.vehicle.navigation.preset = vehicle_emu::model::navigation::Preset::DvlA50;
            f.vehicle.environment.floor_depth_m = 4.0;
        });
        let m = &o.metrics;
        assert_eq!(o.ending, Ending::Completed);
        assert_eq!(m.funnel_violations, 0, "max |e|/rho {}", m.max_error_ratio);
        let t = crate::output::report::truth_summary(&plan, m);
        let cov_true = t.coverage_true.unwrap_or_else(|| panic!("{:?}", t.reason));
        let cov = coverage(&o, &plan);
        assert!(cov >= 0.98, "coverage {cov}");
        let max_e = t.max_estimate_error_m.unwrap();
        assert!(max_e > 0.01, "the estimate drifted: {t:?}");
        assert!(cov_true < cov, "true {cov_true} vs estimated {cov}");
        assert!(cov_true > 0.9, "true {cov_true}");
    }

    /// Issue 16: each fix moves the estimate (EKF3's output predictor spreads it over about
    /// half a second, not more). Taken into the reference in pieces (`control::jumps`), the
    /// fixes break no funnel and the true track stays on the path, on time. (On this short
    /// box the spread corrections alone reach |e|/ρ = 0.75 without the absorber; the step
    /// that breaks the funnel without it is `control::tests`' mid-sweep step.)
    #[test]
    fn the_box_holds_its_funnels_through_acoustic_fixes_taken_into_the_reference() {
        let (o, plan) = fly_box(on_acoustic_fixes);
        let m = &o.metrics;
        assert_eq!(o.ending, Ending::Completed);
        assert_eq!(m.funnel_violations, 0, "max |e|/rho {}", m.max_error_ratio);
        assert!(m.estimate_jumps.count >= 10, "{:?}", m.estimate_jumps);
        let t = crate::output::report::truth_summary(&plan, m);
        let cov = t.coverage_true.unwrap_or_else(|| panic!("{:?}", t.reason));
        assert!(cov >= 0.95, "coverage on the seafloor {cov}");
        // The estimate stays within the fixes' accuracy (0.5 m) of the truth.
        let max_e = t.max_estimate_error_m.unwrap();
        assert!(max_e < 0.6, "{t:?}");
        let nominal = plan.path_length_m / 0.3;
        assert!(m.mission_time_s <= 1.3 * nominal, "{}", m.mission_time_s);
    }

    fn coverage(o: &SimOutcome, plan: &planner::Plan) -> f64 {
        crate::output::report::flown_coverage(plan, &o.metrics.trajectory).coverage
    }

    /// The bad link: 50 ± 30 ms each way and 20 % loss both ways.
    fn bad_link(f: &mut SimFlight) {
        f.link = LinkModel::symmetric(0.05, 0.03, 0.2, 1);
    }

    fn uncompensated(f: &mut SimFlight) {
        f.supervisor.controller.latency.compensate = false;
    }

    #[test]
    fn the_box_completes_over_a_delayed_lossy_link_with_latency_compensation() {
        let (o, plan) = fly_box(bad_link);
        assert_eq!(o.ending, Ending::Completed);
        let cov = coverage(&o, &plan);
        assert!(cov >= 0.93, "coverage {cov}");
        assert!(
            o.link_lost[0] > 0 && o.link_lost[1] > 0,
            "{:?}",
            o.link_lost
        );
        // TIMESYNC measured the model's round trip (100 ms mean) and the law used it.
        let lat = &o.metrics.latency;
        let ts = &o.timesync;
        let rtt = ts.rtt_median_ms.unwrap();
        assert!((90.0..=115.0).contains(&rtt), "{ts:?}");
        assert!(ts.samples > 100 && ts.unanswered > 0, "{ts:?}");
        assert!(lat.compensation && lat.dead_time_mean_ms > 250.0, "{lat:?}");
        // The same flight without it crawls and breaks the funnel (measured: time limit,
        // coverage 0.83, 664 violations).
        let (without, _) = fly_box(|f| {
            bad_link(f);
            uncompensated(f);
        });
        assert_eq!(without.metrics.latency.dead_time_max_ms, 0.0);
        assert!(
            without.metrics.funnel_violations > o.metrics.funnel_violations
                && without.metrics.mission_time_s > o.metrics.mission_time_s,
            "with: {} violations, {} s; without: {} violations, {} s",
            o.metrics.funnel_violations,
            o.metrics.mission_time_s,
            without.metrics.funnel_violations,
            without.metrics.mission_time_s
        );
    }

    #[test]
    fn the_left_mission_completes_over_a_delayed_lossy_link_with_latency_compensation() {
        let (o, plan) = fly_mission("params/missions/left.toml", bad_link);
        assert_eq!(o.ending, Ending::Completed);
        let cov = coverage(&o, &plan);
        assert!(cov >= 0.93, "coverage {cov}");
        assert_thrust_delivered_within(&o, [0.3, 0.5]);
    }

    #[test]
    fn latency_compensation_leaves_the_ideal_link_as_it_was() {
        for rel in ["box", "params/missions/left.toml"] {
            let fly_it = |tweak: fn(&mut SimFlight)| {
                if rel == "box" {
                    fly_box(tweak)
                } else {
                    fly_mission(rel, tweak)
                }
            };
            let (with, plan) = fly_it(|_| {});
            let (without, _) = fly_it(uncompensated);
            assert_eq!(with.ending, Ending::Completed, "{rel}");
            assert_eq!(with.metrics.funnel_violations, 0, "{rel}");
            assert!(with.metrics.max_error_ratio < 1.0, "{rel}");
            // Only the vehicle's input hold is predicted over on an ideal link.
            assert!(with.metrics.latency.dead_time_max_ms < 5.0, "{rel}");
            let (cw, co) = (coverage(&with, &plan), coverage(&without, &plan));
            assert!(cw >= co - 1e-3, "{rel}: coverage {cw} vs {co}");
            assert!(
                with.metrics.mission_time_s <= without.metrics.mission_time_s * 1.01,
                "{rel}: {} s vs {} s",
                with.metrics.mission_time_s,
                without.metrics.mission_time_s
            );
            assert!(
                with.metrics.max_error_ratio <= without.metrics.max_error_ratio + 0.05,
                "{rel}"
            );
        }
    }

    #[test]
    fn the_link_model_delays_reorders_and_loses_as_seeded() {
        let dir = LinkDirection {
            delay_s: 0.05,
            jitter_s: 0.03,
            loss: 0.2,
        };
        let run = |seed| {
            let mut ch = Channel::new(dir, seed);
            let mut got = Vec::new();
            for k in 0..2000u64 {
                let now = k * 10_000; // a message every 10 ms
                let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: k as u32,
                    ..Default::default()
                });
                assert!(ch.send(now, msg).is_none());
                while let Some(MavMessage::HEARTBEAT(h)) = ch.arrived(now) {
                    got.push((h.custom_mode as u64, now));
                }
            }
            (got, ch.lost)
        };
        let (got, lost) = run(7);
        assert_eq!(run(7), (got.clone(), lost), "a function of the seed");
        assert_ne!(run(8).0, got);
        assert!((300..500).contains(&lost), "lost {lost} of 2000");
        let delays: Vec<f64> = got
            .iter()
            .map(|(k, at)| (at - k * 10_000) as f64 * 1e-6)
            .collect();
        assert!(
            delays.iter().all(|d| (0.02..=0.09).contains(d)),
            "within 50 ± 30 ms (+ 10 ms steps)"
        );
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        assert!((mean - 0.055).abs() < 0.005, "mean {mean}");
        assert!(got.windows(2).any(|w| w[1].0 < w[0].0), "jitter reorders");
        let ideal = LinkModel::default();
        let mut ch = Channel::new(ideal.up, 1);
        assert!(
            ch.send(0, MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
                .is_some()
        );
        assert!(LinkModel::symmetric(0.05, 0.03, 1.0, 1).validate().is_err());
        assert!(
            LinkModel::symmetric(f64::NAN, 0.0, 0.0, 1)
                .validate()
                .is_err()
        );
    }

    #[test]
    fn a_vehicle_that_cannot_make_headway_ends_stalled_by_the_watchdog() {
        // A 1 m/s current against a vehicle whose τ_max gives about 0.5 m/s: no progress.
        let (o, _) = fly_mission("params/missions/left.toml", |f| {
            f.vehicle.environment.current_ned_mps = [-1.0, -1.0, 0.0];
            f.supervisor.watchdog.stall_s = 60.0;
        });
        match o.ending {
            Ending::Aborted(AbortReason::Stalled {
                waypoint, total, ..
            }) => {
                assert!(waypoint <= total)
            }
            other => panic!("expected a stall, got {other:?}"),
        }
        // Ended within the stall limit of the last progress, long before the time limit.
        assert!(o.metrics.mission_time_s < o.metrics.time_limit_s);
    }
}
