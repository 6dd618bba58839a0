//! The mission supervisor: one state machine, sans I/O, that sequences every flight.
//!
//! Events and clock readings go in ([`Supervisor::handle`] with a [`View`]: the wall
//! clock, the vehicle's state as the link knows it, the link's round trip), commands come
//! out ([`Command`]: send this axis demand, stream this keep-alive, send this request, log
//! this control step, say this, end). It never reads a clock, touches a socket or blocks,
//! so the same code flies over UDP (`crate::mission::run`), against the in-process
//! emulator (`crate::mission::simloop`, `companion tune --verify`) and in its own tests,
//! which feed it event sequences and read the commands.
//!
//! # Phases
//! ```text
//! Boot ─► Lockstep ─► DeadBand ─► Streams ─► Position ─► Rate ─► PilotGain ─► (tune)
//!   ─► Mode ─► Arm ─► Dive ─► Settle ─► Fly ─► WindDown ─► Done
//!                ▲                       │
//!                └─ failsafe disarm, `[failsafe] after_failsafe_disarm = "resume"`
//! ```
//! - **Boot**: the vehicle's first HEARTBEAT (`[timeouts] vehicle_s`).
//! - **Lockstep**: read SIM_LOCKSTEP; join only if it already reads 1 (`crate::link::lockstep`).
//! - **DeadBand**: read MOT_DZ_PWM when the compensation is `auto`, so the firmware's own
//!   dead-band offset is never compensated twice; the actuator model is built here.
//! - **Streams**: SET_MESSAGE_INTERVAL for LOCAL_POSITION_NED and ATTITUDE at the control rate.
//! - **Position** / **Rate** / **PilotGain**: the first position estimate and heading, the
//!   odometry rate over `rate_window_s` of vehicle time, the vehicle's pilot gain. Then
//!   condition (10) on this plan, vehicle and gain (`crate::mission::tune`; with
//!   `auto_tune`, its proposal is flown) and the [`Controller`] is built.
//! - **Mode** / **Arm**: ALT_HOLD, then arming, each retried until its timeout (ArduSub
//!   refuses to arm in its first seconds), with neutral input streaming from here on.
//! - **Dive** / **Settle**: down at `[dive] heave` to the survey depth, neutral for
//!   `settle_s` while ALT_HOLD captures it.
//! - **Fly**: one [`Controller::step`] per new LOCAL_POSITION_NED; the failsafe policy
//!   (below) and the controller's own verdicts (completed, stalled, time limit).
//! - **WindDown**: neutral, disarm unless the link is dead, flush, then [`Command::End`].
//!
//! # Failsafe policy (in flight)
//! - No odometry for `odometry_loss_s` of wall time (not in lockstep) or `odometry_gap_s`
//!   of vehicle time: neutral keep-alive until it returns, then fresh funnels.
//! - Nothing heard for `link_loss_s` (wall): abort; the wind-down does not try to disarm.
//! - Disarmed: by the vehicle's failsafe if its failsafe text arrived or odometry was lost
//!   since the last armed HEARTBEAT, then abort or resume (`[failsafe]`); else by the pilot,
//!   abort. ALT_HOLD left (the pilot, or another GCS): abort.
//! - Ctrl-C (an [`OperatorRequest`]): wind down from any phase.
//! - A panic in the control step (or anywhere in the supervisor): wind down.
//!
//! # Clocks
//! Link-health limits run on the wall clock ([`View::wall_s`]): a dead link stops the
//! vehicle's clock too. Waits for the vehicle to do something (position, mode, arming,
//! dive, request retries) run on the supervisor's clock: the vehicle's own
//! (`time_boot_ms`) in lockstep, where its time waits for us and a slow answer of ours
//! costs it nothing, and the wall clock otherwise. In lockstep a flight is then a function
//! of vehicle time alone.
//!
//! # Extending it
//! New phases (hold station and replan, issue 18; pause / resume / takeover by the pilot,
//! issue 21) are variants of [`Phase`] with their own step method; what a phase may do is
//! only to emit commands and move to another phase, so a new one cannot bypass the
//! wind-down. Operator requests are [`OperatorRequest`] variants, decided in
//! [`Supervisor::operator`].

use crate::config::controller::ControllerConfig;
use crate::config::dive::Dive;
use crate::config::failsafe::{AfterFailsafeDisarm, Failsafe, is_failsafe_text};
use crate::config::takeover::Takeover;
use crate::config::timeouts::Timeouts;
use crate::control::actuator::{
    ActuatorModel, ActuatorParams, Compensation, FIRMWARE_DEAD_BAND_PARAM,
};
use crate::control::ppc::Measurement;
use crate::control::{AxisDemand, Controller, FlightMetrics, StepOutput, Verdict, WatchdogParams};
use crate::link::command::{Answer, Exchange, Poll, Request};
use crate::link::setpoint::{SetpointKind, reach, wire_values};
use crate::link::vehicle::{VehicleState, mode};
use crate::link::{MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED, lockstep};
use crate::mission::outcome::{
    AbortReason, Ending, LockstepUse, PauseRecord, StartFailure, TakeoverRecord,
};
use crate::mission::replanning::{
    ReplanAsk, ReplanDone, ReplanLog, ReplanRecord, cuts_path, length_m,
};
use crate::mission::tune::{self, FunnelCheck, TuneInputs};
use crate::output::recorder::StepLog;
use mavlink::dialects::ardupilotmega::{COMMAND_LONG_DATA, MavCmd, MavMessage, MavResult};
use planner::replan::DiscoveredObstacle;
use planner::types::Leg;
use std::panic::AssertUnwindSafe;
use tracing::Level;
use vehicle_emu::model::params::VehicleParams;

/// The vehicle model the actuator compensation uses, and how to apply it.
#[derive(Debug, Clone, Default)]
pub struct ActuatorSetup {
    pub params: ActuatorParams,
    pub vehicle: VehicleParams,
}

/// Everything the supervisor is configured with besides the plan.
#[derive(Debug, Clone)]
pub struct SupervisorParams {
    /// The controller parameters (section 4.3's values).
    pub controller: ControllerConfig,
    pub actuator: ActuatorSetup,
    pub watchdog: WatchdogParams,
    pub timeouts: Timeouts,
    pub dive: Dive,
    pub failsafe: Failsafe,
    /// Which message carries the setpoints.
    pub setpoint: SetpointKind,
    /// Rate requested for LOCAL_POSITION_NED and ATTITUDE (the control rate), Hz.
    pub control_rate_hz: f64,
    /// Dive to this depth (m, positive down) before flying; `None` = fly where it is.
    pub depth_m: Option<f64>,
    /// Join lockstep where the vehicle offers it (`--no-lockstep`: never).
    pub lockstep: bool,
    /// Fly the funnels `tune::propose` gives instead of the configured ones.
    pub auto_tune: bool,
    /// Water current speed the funnel check assumes, m/s.
    pub current_mps: f64,
    /// The pilot gain assumed when the vehicle reports none (ArduSub's JS_GAIN_DEFAULT);
    /// the link encodes with the same (`LinkConfig::assumed_pilot_gain`).
    pub assumed_pilot_gain: f64,
    /// `[takeover]`: when a paused mission holds the vehicle again, and may resume.
    pub takeover: Takeover,
    /// Our own (system id, component id) on the link: COMMAND_LONGs addressed to them are
    /// ours to answer; pilot input from any other pair is someone else's (a takeover).
    pub own_ids: (u8, u8),
    /// Replanning around obstacles the sonar finds (issue 18): `Some` requests
    /// OBSTACLE_DISTANCE at this rate (Hz), and [`Event::Obstacles`] that cut the path
    /// ahead make the supervisor hold station and ask for a replan
    /// ([`Command::Replan`]); the driver runs the obstacle map and the replanner
    /// (`crate::mission::replanning`). `None`: no sonar, no replans.
    pub replan_sonar_hz: Option<f64>,
}

/// MAV_COMP_ID_ONBOARD_COMPUTER: the companion's component id (a GCS's commands to the
/// mission are addressed to it).
pub const COMPANION_COMPID: u8 = 191;

impl SupervisorParams {
    pub fn new(controller: ControllerConfig) -> Self {
        SupervisorParams {
            controller,
            actuator: ActuatorSetup::default(),
            watchdog: WatchdogParams::default(),
            timeouts: Timeouts::default(),
            dive: Dive::default(),
            failsafe: Failsafe::default(),
            setpoint: SetpointKind::ManualControl,
            control_rate_hz: 20.0,
            depth_m: None,
            lockstep: true,
            auto_tune: false,
            current_mps: 0.0,
            assumed_pilot_gain: 0.5,
            takeover: Takeover::default(),
            own_ids: (255, COMPANION_COMPID),
            replan_sonar_hz: None,
        }
    }

    /// Every section in range; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        self.timeouts.validate()?;
        self.dive.validate()?;
        self.failsafe.validate()?;
        self.watchdog.validate()?;
        self.takeover.validate()?;
        if !(self.control_rate_hz.is_finite() && self.control_rate_hz > 0.0) {
            return Err(format!(
                "control rate {} Hz: must be > 0",
                self.control_rate_hz
            ));
        }
        if !(self.assumed_pilot_gain > 0.0 && self.assumed_pilot_gain <= 1.0) {
            return Err(format!(
                "assumed pilot gain {}: must be in (0, 1]",
                self.assumed_pilot_gain
            ));
        }
        Ok(())
    }
}

/// What the supervisor reads with every event: the clock and what the link knows now.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    /// Monotonic wall clock of the driver, s (simulated time in `simloop`).
    pub wall_s: f64,
    /// The vehicle as the link knows it, after the event's message if there was one.
    pub vehicle: &'a VehicleState,
    /// The link's filtered round trip (TIMESYNC), s.
    pub rtt_s: Option<f64>,
}

impl View<'_> {
    fn vehicle_s(&self) -> Option<f64> {
        self.vehicle.time_boot_ms.map(|t| t as f64 / 1000.0)
    }
}

/// What happened.
#[derive(Debug, Clone, Copy)]
pub enum Event<'a> {
    /// A message from the vehicle (the link already took it into [`View::vehicle`]).
    Heard(&'a MavMessage),
    /// Nothing heard: a clock reading.
    Tick,
    /// The operator asks.
    Operator(OperatorRequest),
    /// Sending or receiving failed for good.
    LinkFailed(&'a str),
    /// A message from another system or component than the vehicle and us, as a router
    /// (BlueOS's) delivers every GCS's traffic: another GCS's pilot input (a takeover) or a
    /// COMMAND_LONG addressed to us (pause, resume, abort).
    Other {
        sysid: u8,
        compid: u8,
        msg: &'a MavMessage,
    },
    /// The obstacle map's obstacles changed (all of them, in the estimate's frame).
    Obstacles(&'a [DiscoveredObstacle]),
    /// The replan asked for with [`Command::Replan`] is ready (or failed).
    Replanned(&'a Result<ReplanDone, String>),
}

/// Who asked for a pause, a resume or an abort: where the answer goes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Requester {
    /// A COMMAND_LONG from this system and component: answered with COMMAND_ACK.
    Mavlink {
        sysid: u8,
        compid: u8,
        command: MavCmd,
    },
    /// The mission page's request number `id`.
    Page { id: u64 },
}

impl std::fmt::Display for Requester {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Requester::Mavlink {
                sysid,
                compid,
                command,
            } => write!(f, "{command:?} from system {sysid} component {compid}"),
            Requester::Page { .. } => write!(f, "the mission page"),
        }
    }
}

/// What the operator can ask of a running mission.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum OperatorRequest {
    /// Ctrl-C, SIGTERM, SIGHUP: neutral, disarm, every output written (exit 130).
    Interrupt,
    /// Hold the mission: neutral input, the vehicle holds in ALT_HOLD (in flight only).
    Pause(Requester),
    /// Fly on from a pause or a takeover (after `[takeover] quiet_s` of quiet): fresh
    /// funnels at the current position, as at a waypoint.
    Resume(Requester),
    /// End the mission: neutral, disarm, an aborted verdict (exit 2).
    Abort(Requester),
}

/// What the supervisor wants done, in order.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Send this demand now: the answer to the latest odometry sample.
    Setpoint(AxisDemand),
    /// Stream this demand as the keep-alive (neutral while armed but not flying, the
    /// dive's during the dive; in lockstep it answers each sample we do not answer);
    /// `None` stops it: from then on our setpoints feed the vehicle.
    KeepAlive(Option<AxisDemand>),
    /// Send attempt `attempt` (0 first) of this request to the vehicle.
    Request { request: Request, attempt: u32 },
    /// The vehicle accepted us as its lockstep client: answer every sample from now on.
    Lockstep,
    /// A flown control step, for control.csv and the progress display: never on the
    /// control path (the drivers hand it to another task).
    Record(Box<StepLog>),
    /// Say this (the log; STATUSTEXT-worthy news for whoever watches).
    Say { level: Level, text: String },
    /// Flush the logs.
    Flush,
    /// Replan the rest of the survey (on a worker: the vehicle holds station meanwhile)
    /// and answer with [`Event::Replanned`].
    Replan(Box<ReplanAsk>),
    /// The mission is over; nothing follows.
    End(Ending),
    /// Answer an operator's request (a COMMAND_ACK for a MAVLink one).
    Answer {
        to: Requester,
        result: MavResult,
        text: String,
    },
    /// `true`: send no pilot input at all from now on (someone else flies; GCS heartbeats
    /// continue); `false`: the keep-alive and setpoints may flow again.
    Silence(bool),
    /// Tell the GCSs (a STATUSTEXT from us, which a router hands to every GCS).
    StatusText { level: Level, text: String },
}

/// What a finished supervisor hands back.
#[derive(Debug, Clone)]
pub struct Flown {
    pub ending: Ending,
    pub metrics: FlightMetrics,
    /// Condition (10) as checked before flying (none if it never got there).
    pub funnel: Option<FunnelCheck>,
    /// The controller parameters flown (the proposal, with auto-tune).
    pub controller: ControllerConfig,
    pub lockstep: LockstepUse,
    /// Control taken by someone else, in order.
    pub takeovers: Vec<TakeoverRecord>,
    /// Pauses asked for by an operator, in order.
    pub pauses: Vec<PauseRecord>,
    /// The replans flown, and the water still reachable after the last.
    pub replans: ReplanLog,
}

/// A mode change this soon after another GCS's mode request is theirs, s.
const MODE_BLAME_S: f64 = 2.0;
/// Transitions followed within one event at most (each phase moves on at most once per
/// event; the bound only guards against a cycle).
const MAX_TRANSITIONS: usize = 32;
/// Attempts of a COMMAND_LONG and the wait for each ACK (QGroundControl's figures).
const COMMAND_ATTEMPTS: u32 = 3;
const COMMAND_WAIT_S: f64 = 1.0;
/// Disarming in the wind-down: quicker retries, the mission is over.
const DISARM_WAIT_S: f64 = 0.7;
/// After an accepted mode change or arming, a HEARTBEAT must show it within this.
const CONFIRM_S: f64 = 3.0;
/// After a refused mode change, ask again this much later.
const MODE_RETRY_S: f64 = 0.5;
/// Reads of a parameter and the wait for each (MOT_DZ_PWM).
const PARAM_ATTEMPTS: u32 = 2;
const PARAM_WAIT_S: f64 = 0.75;
/// Neutral setpoints sent at the wind-down (one may be lost).
const WIND_DOWN_NEUTRALS: usize = 3;
/// Wait after the disarm for its HEARTBEAT and last messages to arrive and be logged.
const DRAIN_S: f64 = 0.3;
/// The position wait is announced after this long.
const ANNOUNCE_WAIT_S: f64 = 2.0;
/// The odometry rate is measured over at most this multiple of `rate_window_s`.
const RATE_WINDOW_SLACK: f64 = 2.5;
/// Slower than this fraction of the requested rate is worth a warning.
const SLOW_RATE_FRACTION: f64 = 0.7;
/// Armed HEARTBEATs after a failsafe text that show the failsafe did not disarm (ArduSub
/// disarms in the step that sends its text).
const FAILSAFE_TEXT_HEARTBEATS: u32 = 2;
/// OBSTACLE_DISTANCE's message id (the sonar, for replanning).
const MSG_ID_OBSTACLE_DISTANCE: u32 = 330;
/// The start of the emulator's contact STATUSTEXT (`vehicle_emu`'s `ContactEvent`).
const CONTACT_TEXT: &str = "SIM: contact";
/// The path ahead is checked against obstacles at this spacing, m.
const CUT_STEP_M: f64 = 0.1;

/// A mode change or arming, retried until its deadline.
#[derive(Debug, Clone)]
struct Attempts {
    since: f64,
    ex: Option<Exchange>,
    /// Accepted: the HEARTBEAT must show it by then.
    confirm_until: Option<f64>,
    /// Refused: ask again then.
    retry_at: Option<f64>,
    last: String,
    /// STATUSTEXTs received when the attempt started (ArduSub says why it refuses).
    texts_at: u64,
}

impl Attempts {
    fn new(since: f64) -> Self {
        Attempts {
            since,
            ex: None,
            confirm_until: None,
            retry_at: None,
            last: "none".into(),
            texts_at: 0,
        }
    }
}

/// In flight.
#[derive(Debug, Clone)]
struct Fly {
    since_wall: f64,
    /// The odometry sample last stepped on: count, vehicle time, wall time.
    seen_count: u64,
    last_sample_ms: Option<u32>,
    last_sample_wall: f64,
    odometry_lost: bool,
    /// Start fresh funnels at the next sample (after a resume).
    fresh: bool,
    /// ... and rejoin the path from where the vehicle is (after a pause or takeover).
    rejoin: bool,
    /// Odometry was lost since the last HEARTBEAT that showed the vehicle armed.
    gap_since_armed: bool,
    /// The vehicle's failsafe text, and the armed HEARTBEATs seen since it.
    failsafe_text: Option<(String, u32)>,
    /// Holding station while the rest of the survey is replanned.
    hold: Option<Hold>,
}

/// Holding station for a replan: what was asked, and when (vehicle time).
#[derive(Debug, Clone)]
struct Hold {
    ask: ReplanAsk,
    since_s: f64,
}

/// Why the mission is paused.
#[derive(Debug, Clone, Copy, PartialEq)]
enum PauseCause {
    /// An operator asked (COMMAND_LONG, the page): neutral input holds the vehicle.
    Operator,
    /// Someone else took control: silent while they send, neutral once they are quiet.
    Takeover,
}

/// Paused in flight.
#[derive(Debug, Clone)]
struct Paused {
    cause: PauseCause,
    /// When the pause began (the supervisor's clock).
    since: f64,
    /// Neutral input holds the vehicle (else we are silent).
    holding: bool,
}

#[derive(Debug, Clone)]
enum WindStage {
    Disarming(Exchange),
    Draining { until: f64 },
}

#[derive(Debug, Clone)]
enum Phase {
    Boot {
        since_wall: f64,
    },
    /// Reading SIM_LOCKSTEP, then (`joining`) announcing ourselves.
    Lockstep {
        ex: Exchange,
        joining: bool,
    },
    DeadBand {
        ex: Option<Exchange>,
    },
    Streams {
        next: usize,
        ex: Option<Exchange>,
    },
    Position {
        since: f64,
        announced: bool,
    },
    Rate {
        n0: u64,
        t0_ms: u32,
        since: f64,
    },
    PilotGain {
        since: f64,
    },
    Mode(Attempts),
    Arm(Attempts),
    Dive {
        since: f64,
    },
    Settle {
        until: f64,
    },
    Fly(Box<Fly>),
    /// Paused by an operator or a takeover; left by a resume (through Mode) or an ending.
    Paused(Box<Paused>),
    WindDown {
        ending: Ending,
        stage: WindStage,
    },
    Done,
    /// The phase is being stepped (a placeholder while its step method owns it).
    Stepping,
}

/// A resume after a failsafe disarm in progress: its failures end the mission as
/// [`AbortReason::FailsafeDisarm`].
#[derive(Debug, Clone)]
struct Resume {
    failsafe_text: Option<String>,
    /// A resume after a pause or a takeover (not a failsafe's).
    after_pause: bool,
}

/// The mission supervisor; see the module doc.
#[derive(Debug)]
pub struct Supervisor {
    params: SupervisorParams,
    path: Vec<[f64; 2]>,
    legs: Vec<Leg>,
    phase: Phase,
    lockstep: LockstepUse,
    actuator: Option<ActuatorModel>,
    controller: Option<Controller>,
    /// The parameters flown (the proposal, with auto-tune).
    flown: ControllerConfig,
    funnel: Option<FunnelCheck>,
    odometry_rate_hz: Option<f64>,
    last_heard_wall: Option<f64>,
    /// An arming was asked for: from here on the wind-down disarms.
    arm_requested: bool,
    resume: Option<Resume>,
    resumes: u32,
    /// STATUSTEXTs of the vehicle looked at so far.
    texts_seen: u64,
    warned_gain: bool,
    /// Every obstacle the map holds now, and how many replans there were.
    obstacles: Vec<DiscoveredObstacle>,
    replans: ReplanLog,
    winding_down: bool,
    ending: Option<Ending>,
    takeovers: Vec<TakeoverRecord>,
    pauses: Vec<PauseRecord>,
    /// Someone else's latest pilot input: (supervisor clock, sysid, compid).
    other_input: Option<(f64, u8, u8)>,
    /// Someone else's latest mode request (SET_MODE, DO_SET_MODE): (clock, sysid, compid).
    other_mode_request: Option<(f64, u8, u8)>,
    /// We send no pilot input (a takeover).
    silenced: bool,
    warned_other: bool,
    #[cfg(test)]
    fail_next_step: bool,
}

impl Supervisor {
    /// A supervisor for `path` (local NED, m) with its sweep `legs`. Fails when the
    /// parameters are out of range or guidance cannot fly the path.
    pub fn new(
        path: &[[f64; 2]],
        legs: &[Leg],
        params: SupervisorParams,
    ) -> Result<Supervisor, StartFailure> {
        let plan_error = |error: String| StartFailure::Plan { error };
        params.validate().map_err(plan_error)?;
        if path.len() < 2 {
            return Err(plan_error(format!(
                "the path has {} waypoint(s); at least 2 are needed",
                path.len()
            )));
        }
        // Guidance's checks now rather than after the start-up.
        crate::control::guidance::Guidance::new(
            path,
            legs,
            &params.controller.ppc,
            &params.controller.guidance,
        )
        .map_err(|e| plan_error(format!("guidance: {e}")))?;
        Ok(Supervisor {
            flown: params.controller.clone(),
            params,
            path: path.to_vec(),
            legs: legs.to_vec(),
            phase: Phase::Boot { since_wall: 0.0 },
            lockstep: LockstepUse::default(),
            actuator: None,
            controller: None,
            funnel: None,
            odometry_rate_hz: None,
            last_heard_wall: None,
            arm_requested: false,
            resume: None,
            resumes: 0,
            texts_seen: 0,
            warned_gain: false,
            obstacles: Vec::new(),
            replans: ReplanLog::default(),
            winding_down: false,
            ending: None,
            takeovers: Vec::new(),
            pauses: Vec::new(),
            other_input: None,
            other_mode_request: None,
            silenced: false,
            warned_other: false,
            #[cfg(test)]
            fail_next_step: false,
        })
    }

    /// Starts the clock of the first wait at `wall_s`.
    pub fn start(&mut self, wall_s: f64) {
        self.phase = Phase::Boot { since_wall: wall_s };
    }

    /// The ending, once [`Command::End`] was emitted.
    pub fn ending(&self) -> Option<&Ending> {
        self.ending.as_ref()
    }

    pub fn is_done(&self) -> bool {
        self.ending.is_some()
    }

    /// Whether we fly in lockstep with the vehicle.
    pub fn in_lockstep(&self) -> bool {
        self.lockstep.on
    }

    /// The name of the phase, for logs and tests.
    pub fn phase_name(&self) -> &'static str {
        match self.phase {
            Phase::Boot { .. } => "boot",
            Phase::Lockstep { .. } => "lockstep",
            Phase::DeadBand { .. } => "dead-band",
            Phase::Streams { .. } => "streams",
            Phase::Position { .. } => "position",
            Phase::Rate { .. } => "rate",
            Phase::PilotGain { .. } => "pilot-gain",
            Phase::Mode(_) => "mode",
            Phase::Arm(_) => "arm",
            Phase::Dive { .. } => "dive",
            Phase::Settle { .. } => "settle",
            Phase::Fly(ref f) if f.hold.is_some() => "hold-replan",
            Phase::Fly(_) => "fly",
            Phase::Paused(_) => "paused",
            Phase::WindDown { .. } => "wind-down",
            Phase::Done | Phase::Stepping => "done",
        }
    }

    /// The metrics so far (empty before the controller exists).
    pub fn metrics(&self) -> Option<&FlightMetrics> {
        self.controller.as_ref().map(|c| &c.metrics)
    }

    /// What the flight did; the ending is `Interrupted` if it never ended.
    pub fn finish(self) -> Flown {
        Flown {
            ending: self.ending.unwrap_or(Ending::Interrupted),
            metrics: self.controller.map(|c| c.metrics).unwrap_or_default(),
            funnel: self.funnel,
            controller: self.flown,
            lockstep: self.lockstep,
            takeovers: self.takeovers,
            pauses: self.pauses,
            replans: self.replans,
        }
    }

    /// Control taken by someone else so far.
    pub fn takeovers(&self) -> &[TakeoverRecord] {
        &self.takeovers
    }

    /// Makes the next control step panic (the wind-down test).
    #[cfg(test)]
    pub(crate) fn fail_next_step(&mut self) {
        self.fail_next_step = true;
    }

    /// Takes one event; appends what to do to `out`, in order.
    pub fn handle(&mut self, v: &View<'_>, event: Event<'_>, out: &mut Vec<Command>) {
        if self.is_done() {
            return;
        }
        let n = out.len();
        let r = std::panic::catch_unwind(AssertUnwindSafe(|| self.handle_inner(v, event, out)));
        if let Err(p) = r {
            let message = panic_message(&p);
            // Whatever it had queued may be half done: the wind-down decides afresh.
            out.truncate(n);
            self.say(
                out,
                Level::ERROR,
                format!("the control loop panicked: {message}; neutral setpoints, disarming"),
            );
            if self.winding_down {
                // A panic inside the wind-down itself: end now, neutral held.
                out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
                self.finish_now(Ending::Aborted(AbortReason::Panic { message }), out);
            } else {
                self.wind_down(v, Ending::Aborted(AbortReason::Panic { message }), out);
            }
        }
    }

    fn handle_inner(&mut self, v: &View<'_>, event: Event<'_>, out: &mut Vec<Command>) {
        let mut heard = None;
        match event {
            Event::Heard(msg) => {
                self.last_heard_wall = Some(v.wall_s);
                heard = Some(msg);
            }
            Event::Tick => {}
            Event::Operator(r) => return self.operator(v, r, out),
            Event::Other { sysid, compid, msg } => return self.other(v, sysid, compid, msg, out),
            Event::Obstacles(obs) => {
                self.obstacles = obs.to_vec();
                return self.obstacles_changed(v, out);
            }
            Event::Replanned(r) => return self.replanned(v, r, out),
            Event::LinkFailed(e) => {
                let error = e.to_string();
                return if self.flying() {
                    self.wind_down(v, Ending::Aborted(AbortReason::LinkError { error }), out)
                } else {
                    self.finish_now(Ending::NotStarted(StartFailure::LinkError { error }), out)
                };
            }
        }
        if self.link_lost(v, out) {
            return;
        }
        for _ in 0..MAX_TRANSITIONS {
            if !self.step(v, heard, out) || self.is_done() {
                break;
            }
            // The message belonged to the phase that moved on.
            heard = None;
        }
    }

    /// Past the point where the vehicle may be armed: endings are aborts, and the
    /// wind-down disarms.
    fn flying(&self) -> bool {
        self.arm_requested
    }

    fn operator(&mut self, v: &View<'_>, r: OperatorRequest, out: &mut Vec<Command>) {
        match r {
            OperatorRequest::Interrupt => {
                // A vehicle we never asked to arm is not ours to disarm.
                if self.flying() {
                    self.wind_down(v, Ending::Interrupted, out)
                } else {
                    self.say(out, Level::WARN, "interrupted before arming".into());
                    self.finish_now(Ending::Interrupted, out)
                }
            }
            OperatorRequest::Pause(by) => self.pause(v, by, out),
            OperatorRequest::Resume(by) => self.resume_request(v, by, out),
            OperatorRequest::Abort(by) => {
                if self.winding_down {
                    return self.answer(out, by, MavResult::MAV_RESULT_DENIED, "already ending");
                }
                self.answer(
                    out,
                    by,
                    MavResult::MAV_RESULT_ACCEPTED,
                    "aborting the mission",
                );
                self.announce(out, Level::WARN, format!("abort asked by {by}"));
                self.close_pause(v);
                let ending = Ending::Aborted(AbortReason::Operator { by: by.to_string() });
                if self.flying() {
                    self.wind_down(v, ending, out)
                } else {
                    self.finish_now(ending, out)
                }
            }
        }
    }

    fn answer(&self, out: &mut Vec<Command>, to: Requester, result: MavResult, text: &str) {
        out.push(Command::Answer {
            to,
            result,
            text: text.to_string(),
        });
    }

    /// Says it on the log and to the GCSs.
    fn announce(&self, out: &mut Vec<Command>, level: Level, text: String) {
        out.push(Command::StatusText {
            level,
            text: text.clone(),
        });
        self.say(out, level, text);
    }

    /// A message from someone else: their pilot input, their mode request, or a command to us.
    /// (SET_MODE is deprecated for DO_SET_MODE, but GCSs and ArduSub still use it.)
    #[allow(deprecated)]
    fn other(
        &mut self,
        v: &View<'_>,
        sysid: u8,
        compid: u8,
        msg: &MavMessage,
        out: &mut Vec<Command>,
    ) {
        if (sysid, compid) == self.params.own_ids || self.winding_down {
            return;
        }
        let vehicle = v.vehicle.sysid;
        let now = self.clock(v);
        let what = match msg {
            MavMessage::MANUAL_CONTROL(m) if vehicle.is_none_or(|s| s == m.target) => {
                "MANUAL_CONTROL"
            }
            MavMessage::RC_CHANNELS_OVERRIDE(m)
                if vehicle.is_none_or(|s| s == m.target_system)
                    && [
                        m.chan1_raw,
                        m.chan2_raw,
                        m.chan3_raw,
                        m.chan4_raw,
                        m.chan5_raw,
                        m.chan6_raw,
                    ]
                    .iter()
                    .any(|&c| c != 0 && c != u16::MAX) =>
            {
                "RC_CHANNELS_OVERRIDE"
            }
            MavMessage::SET_MODE(_) => {
                self.other_mode_request = Some((now, sysid, compid));
                return;
            }
            MavMessage::COMMAND_LONG(c)
                if c.command == MavCmd::MAV_CMD_DO_SET_MODE
                    && vehicle.is_some_and(|s| s == c.target_system) =>
            {
                self.other_mode_request = Some((now, sysid, compid));
                return;
            }
            MavMessage::COMMAND_LONG(c)
                if (c.target_system, c.target_component) == self.params.own_ids =>
            {
                return self.command(v, sysid, compid, c, out);
            }
            _ => return,
        };
        self.other_input = Some((now, sysid, compid));
        let vehicle_s = v.vehicle_s();
        if let Some(t) = self.takeovers.last_mut()
            && t.resumed_at_vehicle_s.is_none()
            && matches!(self.phase, Phase::Paused(_))
        {
            t.last_input_vehicle_s = vehicle_s;
            t.duration_s = vehicle_s.zip(t.at_vehicle_s).map(|(a, b)| a - b);
            if t.by_sysid.is_none() {
                (t.by_sysid, t.by_compid) = (Some(sysid), Some(compid));
            }
        }
        let by = format!("{what} from system {sysid} component {compid}");
        match &mut self.phase {
            Phase::Dive { .. } | Phase::Settle { .. } | Phase::Fly(_) => {
                self.take_over(v, Some((sysid, compid)), by, out)
            }
            Phase::Paused(p) if p.cause == PauseCause::Operator => {
                self.close_pause(v);
                self.take_over(v, Some((sysid, compid)), by, out)
            }
            Phase::Paused(p) => {
                if p.holding {
                    p.holding = false;
                    out.push(Command::KeepAlive(None));
                    out.push(Command::Silence(true));
                    self.silenced = true;
                    self.announce(
                        out,
                        Level::WARN,
                        format!("{by} again: the companion is silent"),
                    );
                }
            }
            _ => {
                if !self.warned_other {
                    self.warned_other = true;
                    let phase = self.phase_name();
                    self.say(
                        out,
                        Level::WARN,
                        format!(
                            "{by} while the mission is not flying (phase {phase}): not a \
                             takeover yet; two GCSs feed the vehicle"
                        ),
                    );
                }
            }
        }
    }

    /// Someone else has control: silent at once, the mission paused.
    fn take_over(
        &mut self,
        v: &View<'_>,
        ids: Option<(u8, u8)>,
        by: String,
        out: &mut Vec<Command>,
    ) {
        let now = self.clock(v);
        out.push(Command::KeepAlive(None));
        out.push(Command::Silence(true));
        self.silenced = true;
        let vehicle_s = v.vehicle_s();
        self.takeovers.push(TakeoverRecord {
            at_vehicle_s: vehicle_s,
            by: by.clone(),
            by_sysid: ids.map(|i| i.0),
            by_compid: ids.map(|i| i.1),
            phase: self.phase_name().to_string(),
            last_input_vehicle_s: ids.and(vehicle_s),
            duration_s: ids.map(|_| 0.0),
            resumed_at_vehicle_s: None,
        });
        if let Some(c) = self.controller.as_mut() {
            c.metrics.takeovers += 1;
        }
        let (s, c) = self.params.own_ids;
        self.announce(
            out,
            Level::WARN,
            format!(
                "takeover: {by}; the companion stops sending, the mission is paused \
                 (resume: MAV_CMD_DO_PAUSE_CONTINUE 1 or MAV_CMD_MISSION_START to {s}/{c}, \
                 after {:.0} s of quiet)",
                self.params.takeover.quiet_s
            ),
        );
        self.phase = Phase::Paused(Box::new(Paused {
            cause: PauseCause::Takeover,
            since: now,
            holding: false,
        }));
    }

    /// A COMMAND_LONG addressed to us.
    fn command(
        &mut self,
        v: &View<'_>,
        sysid: u8,
        compid: u8,
        c: &COMMAND_LONG_DATA,
        out: &mut Vec<Command>,
    ) {
        let by = Requester::Mavlink {
            sysid,
            compid,
            command: c.command,
        };
        let r = match c.command {
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE if c.param1 == 0.0 => OperatorRequest::Pause(by),
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE if c.param1 == 1.0 => OperatorRequest::Resume(by),
            MavCmd::MAV_CMD_MISSION_START => OperatorRequest::Resume(by),
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1 == 0.0 => OperatorRequest::Abort(by),
            MavCmd::MAV_CMD_DO_FLIGHTTERMINATION if c.param1 >= 0.5 => OperatorRequest::Abort(by),
            MavCmd::MAV_CMD_DO_PAUSE_CONTINUE => {
                return self.answer(
                    out,
                    by,
                    MavResult::MAV_RESULT_DENIED,
                    "param1 must be 0 or 1",
                );
            }
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                return self.answer(
                    out,
                    by,
                    MavResult::MAV_RESULT_DENIED,
                    "the mission arms the vehicle itself; param1 0 aborts",
                );
            }
            _ => {
                return self.answer(out, by, MavResult::MAV_RESULT_UNSUPPORTED, "unsupported");
            }
        };
        self.operator(v, r, out)
    }

    fn pause(&mut self, v: &View<'_>, by: Requester, out: &mut Vec<Command>) {
        match &self.phase {
            Phase::Fly(_) => {}
            Phase::Paused(_) => {
                return self.answer(out, by, MavResult::MAV_RESULT_ACCEPTED, "already paused");
            }
            _ => {
                let text = format!("not flying the survey (phase {})", self.phase_name());
                return self.answer(out, by, MavResult::MAV_RESULT_TEMPORARILY_REJECTED, &text);
            }
        }
        self.answer(out, by, MavResult::MAV_RESULT_ACCEPTED, "paused");
        out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
        self.announce(
            out,
            Level::INFO,
            format!("paused by {by}: neutral input, the vehicle holds"),
        );
        self.pauses.push(PauseRecord {
            at_vehicle_s: v.vehicle_s(),
            by: by.to_string(),
            resumed_at_vehicle_s: None,
        });
        if let Some(c) = self.controller.as_mut() {
            c.metrics.pauses += 1;
        }
        self.phase = Phase::Paused(Box::new(Paused {
            cause: PauseCause::Operator,
            since: self.clock(v),
            holding: true,
        }));
    }

    /// The open pause and takeover records end now.
    fn close_pause(&mut self, v: &View<'_>) {
        let t = v.vehicle_s();
        if let Some(p) = self.pauses.last_mut()
            && p.resumed_at_vehicle_s.is_none()
        {
            p.resumed_at_vehicle_s = t;
        }
        if let Some(p) = self.takeovers.last_mut()
            && p.resumed_at_vehicle_s.is_none()
        {
            p.resumed_at_vehicle_s = t;
        }
    }

    fn resume_request(&mut self, v: &View<'_>, by: Requester, out: &mut Vec<Command>) {
        let now = self.clock(v);
        let (cause, since) = match &self.phase {
            Phase::Paused(p) => (p.cause, p.since),
            Phase::Fly(_) => {
                return self.answer(out, by, MavResult::MAV_RESULT_DENIED, "not paused: flying");
            }
            _ => {
                let text = format!("not paused (phase {})", self.phase_name());
                return self.answer(out, by, MavResult::MAV_RESULT_DENIED, &text);
            }
        };
        if cause == PauseCause::Takeover {
            let last = self.other_input.map(|o| o.0).unwrap_or(since).max(since);
            let quiet_s = now - last;
            let need_s = self.params.takeover.quiet_s;
            if quiet_s < need_s {
                let text = format!(
                    "the other source was heard {quiet_s:.1} s ago; resuming needs {need_s:.0} s of quiet"
                );
                self.say(out, Level::WARN, format!("resume by {by} refused: {text}"));
                return self.answer(out, by, MavResult::MAV_RESULT_TEMPORARILY_REJECTED, &text);
            }
        }
        if !v.vehicle.armed {
            return self.answer(
                out,
                by,
                MavResult::MAV_RESULT_DENIED,
                "the vehicle is disarmed",
            );
        }
        self.answer(out, by, MavResult::MAV_RESULT_ACCEPTED, "resuming");
        self.close_pause(v);
        if self.silenced {
            self.silenced = false;
            out.push(Command::Silence(false));
        }
        out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
        self.announce(
            out,
            Level::INFO,
            format!("resume asked by {by}: ALT_HOLD, back at depth, then fresh funnels from here"),
        );
        self.resume = Some(Resume {
            failsafe_text: None,
            after_pause: true,
        });
        self.phase = Phase::Mode(Attempts::new(now));
    }

    /// Paused: the vehicle must stay armed; after a takeover, neutral input once the other
    /// source is quiet (else ArduSub's pilot-input failsafe would disarm it).
    fn paused(
        &mut self,
        v: &View<'_>,
        now: f64,
        mut p: Paused,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        if !v.vehicle.armed {
            self.close_pause(v);
            let last_text = v.vehicle.statustexts.last().map(|s| s.text.clone());
            self.wind_down(v, Ending::Aborted(AbortReason::Disarmed { last_text }), out);
            return (Phase::Done, false);
        }
        if p.cause == PauseCause::Operator && v.vehicle.custom_mode != Some(mode::ALT_HOLD) {
            self.close_pause(v);
            let by = self.mode_changer(now, v);
            let ids = self
                .other_mode_request
                .filter(|m| now - m.0 < MODE_BLAME_S)
                .map(|m| (m.1, m.2));
            self.take_over(v, ids, by, out);
            return (Phase::Done, false);
        }
        if p.cause == PauseCause::Takeover && !p.holding {
            let last = self
                .other_input
                .map(|o| o.0)
                .unwrap_or(p.since)
                .max(p.since);
            let quiet_s = now - last;
            if quiet_s >= self.params.takeover.hold_after_s {
                p.holding = true;
                self.silenced = false;
                out.push(Command::Silence(false));
                out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
                self.announce(
                    out,
                    Level::INFO,
                    format!(
                        "no pilot input from the other source for {quiet_s:.1} s: neutral input \
                         holds the vehicle; the mission stays paused"
                    ),
                );
            }
        }
        (Phase::Paused(Box::new(p)), false)
    }

    /// Who changed the mode, as far as we saw: a mode request from another GCS shortly before.
    fn mode_changer(&self, now: f64, v: &View<'_>) -> String {
        let mode = v.vehicle.mode_name();
        match self.other_mode_request.filter(|m| now - m.0 < MODE_BLAME_S) {
            Some((_, s, c)) => format!("mode {mode} asked by system {s} component {c}"),
            None => format!("mode {mode} (set by someone else: the pilot, another GCS)"),
        }
    }

    /// Nothing heard for `link_loss_s` of wall time: ends the mission.
    fn link_lost(&mut self, v: &View<'_>, out: &mut Vec<Command>) -> bool {
        let after_s = self.params.timeouts.link_loss_s;
        let lost = self.last_heard_wall.is_some_and(|t| v.wall_s - t > after_s);
        if !lost || self.winding_down {
            return false;
        }
        if self.flying() {
            self.wind_down(v, Ending::Aborted(AbortReason::LinkLost { after_s }), out);
        } else {
            self.finish_now(Ending::NotStarted(StartFailure::LinkLost { after_s }), out);
        }
        true
    }

    /// The supervisor's clock for waits on the vehicle: its own in lockstep, else the wall.
    fn clock(&self, v: &View<'_>) -> f64 {
        match (self.lockstep.on, v.vehicle_s()) {
            (true, Some(t)) => t,
            _ => v.wall_s,
        }
    }

    fn say(&self, out: &mut Vec<Command>, level: Level, text: String) {
        out.push(Command::Say { level, text });
    }

    /// Drives `ex` at `now` against `heard`: its answer, or `None` while waiting (a
    /// (re)send is queued when due), or `Some(None)` when every attempt went unanswered.
    fn drive(
        ex: &mut Exchange,
        now: f64,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> Option<Option<Answer>> {
        if ex.attempts_sent() > 0
            && let Some(a) = heard.and_then(|m| ex.answer(m))
        {
            return Some(Some(a));
        }
        match ex.poll(now) {
            Poll::Send(attempt) => {
                out.push(Command::Request {
                    request: ex.request.clone(),
                    attempt,
                });
                None
            }
            Poll::Wait => None,
            Poll::GaveUp => Some(None),
        }
    }

    /// One step of the current phase; true when it moved to another.
    fn step(&mut self, v: &View<'_>, heard: Option<&MavMessage>, out: &mut Vec<Command>) -> bool {
        let now = self.clock(v);
        let phase = std::mem::replace(&mut self.phase, Phase::Stepping);
        let (next, moved) = match phase {
            Phase::Boot { since_wall } => self.boot(v, since_wall, out),
            Phase::Lockstep { ex, joining } => self.lockstep_step(v, ex, joining, heard, out),
            Phase::DeadBand { ex } => self.dead_band(now, ex, heard, out),
            Phase::Streams { next, ex } => self.streams(v, next, ex, heard, out),
            Phase::Position { since, announced } => self.position(v, now, since, announced, out),
            Phase::Rate { n0, t0_ms, since } => self.rate(v, now, n0, t0_ms, since, out),
            Phase::PilotGain { since } => self.pilot_gain(v, now, since, out),
            Phase::Mode(a) => self.mode(v, now, a, heard, out),
            Phase::Arm(a) => self.arm(v, now, a, heard, out),
            Phase::Dive { since } => self.dive(v, now, since, out),
            Phase::Settle { until } => self.settle(v, now, until, out),
            Phase::Fly(f) => self.fly(v, *f, heard, out),
            Phase::Paused(p) => self.paused(v, now, *p, out),
            Phase::WindDown { ending, stage } => {
                self.wind_down_step(v, now, ending, stage, heard, out)
            }
            Phase::Done | Phase::Stepping => (Phase::Done, false),
        };
        // A step that wound down or ended set the phase itself.
        if matches!(self.phase, Phase::Stepping) {
            self.phase = next;
            moved
        } else {
            false
        }
    }

    fn boot(&mut self, v: &View<'_>, since_wall: f64, out: &mut Vec<Command>) -> (Phase, bool) {
        if v.vehicle.heartbeats > 0 {
            self.texts_seen = v.vehicle.statustexts_total();
            if !self.params.lockstep {
                self.decide_lockstep(false, "not asked for (--no-lockstep)".into(), out);
                return (self.after_lockstep(v, out), true);
            }
            let mut ex = Exchange::new(
                Request::read_param(lockstep::PARAM),
                lockstep::ATTEMPTS,
                lockstep::WAIT_EACH_S,
            );
            Self::drive(&mut ex, v.wall_s, None, out);
            return (Phase::Lockstep { ex, joining: false }, true);
        }
        let waited_s = self.params.timeouts.vehicle_s;
        if v.wall_s - since_wall > waited_s {
            self.finish_now(
                Ending::NotStarted(StartFailure::NoVehicle {
                    waited_s,
                    endpoint: String::new(),
                    hint: String::new(),
                }),
                out,
            );
        }
        (Phase::Boot { since_wall }, false)
    }

    fn decide_lockstep(&mut self, on: bool, why: String, out: &mut Vec<Command>) {
        self.say(
            out,
            Level::INFO,
            format!("lockstep: {}: {why}", if on { "on" } else { "off" }),
        );
        if on {
            out.push(Command::Lockstep);
        }
        self.lockstep = LockstepUse { on, why };
    }

    /// The lockstep probe (wall clock: the decision is what sets the clock).
    fn lockstep_step(
        &mut self,
        v: &View<'_>,
        mut ex: Exchange,
        joining: bool,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        let Some(answer) = Self::drive(&mut ex, v.wall_s, heard, out) else {
            return (Phase::Lockstep { ex, joining }, false);
        };
        let value = match answer {
            Some(Answer::Param(x)) => Some(x),
            _ => None,
        };
        if !joining {
            let offer = lockstep::Offer::of(value);
            if let Some(why) = offer.refusal() {
                self.decide_lockstep(false, why.into(), out);
                return (self.after_lockstep(v, out), true);
            }
            let mut ex = Exchange::new(
                Request::set_param_int8(lockstep::PARAM, 1.0),
                lockstep::ATTEMPTS,
                lockstep::WAIT_EACH_S,
            );
            Self::drive(&mut ex, v.wall_s, None, out);
            return (Phase::Lockstep { ex, joining: true }, true);
        }
        if value == Some(1.0) {
            self.decide_lockstep(
                true,
                "the emulator was started for lockstep (SIM_LOCKSTEP = 1) and took us as its \
                 client: its time advances with our setpoints"
                    .into(),
                out,
            );
        } else {
            self.decide_lockstep(
                false,
                format!(
                    "the emulator offers SIM_LOCKSTEP but did not take us as its client \
                     (answer: {value:?})"
                ),
                out,
            );
        }
        (self.after_lockstep(v, out), true)
    }

    fn after_lockstep(&mut self, v: &View<'_>, out: &mut Vec<Command>) -> Phase {
        let now = self.clock(v);
        if self.params.actuator.params.compensation == Compensation::Auto {
            let mut ex = Exchange::new(
                Request::read_param(FIRMWARE_DEAD_BAND_PARAM),
                PARAM_ATTEMPTS,
                PARAM_WAIT_S,
            );
            Self::drive(&mut ex, now, None, out);
            Phase::DeadBand { ex: Some(ex) }
        } else {
            Phase::DeadBand { ex: None }
        }
    }

    /// The actuator model: in `auto`, what the firmware already compensates is left out.
    fn dead_band(
        &mut self,
        now: f64,
        ex: Option<Exchange>,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        let (compensate, offset_us) = match (self.params.actuator.params.compensation, ex) {
            (Compensation::Off, _) => (false, 0.0),
            (Compensation::On, _) | (Compensation::Auto, None) => (true, 0.0),
            (Compensation::Auto, Some(mut ex)) => match Self::drive(&mut ex, now, heard, out) {
                None => return (Phase::DeadBand { ex: Some(ex) }, false),
                Some(Some(Answer::Param(us))) if us > 0.0 => {
                    self.say(
                        out,
                        Level::INFO,
                        format!(
                            "the vehicle offsets the thruster dead band itself \
                             ({FIRMWARE_DEAD_BAND_PARAM} = {us} us): compensating only the rest"
                        ),
                    );
                    (true, us as f64)
                }
                Some(_) => (true, 0.0),
            },
        };
        let model = ActuatorModel::new(&self.params.actuator.vehicle, compensate, offset_us);
        let text = if compensate {
            format!(
                "thruster compensation on: the vehicle's force follows tau (dead band {:.1} us, \
                 full force {:.1?} N)",
                model.compensated_dead_band_us, model.full_force_n
            )
        } else {
            "thruster compensation off: tau is sent as the axis demand".into()
        };
        self.say(out, Level::INFO, text);
        self.actuator = Some(model);
        (Phase::Streams { next: 0, ex: None }, true)
    }

    fn streams(
        &mut self,
        v: &View<'_>,
        next: usize,
        ex: Option<Exchange>,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        let mut ids = vec![
            (MSG_ID_LOCAL_POSITION_NED, self.params.control_rate_hz),
            (MSG_ID_ATTITUDE, self.params.control_rate_hz),
        ];
        if let Some(hz) = self.params.replan_sonar_hz {
            ids.push((MSG_ID_OBSTACLE_DISTANCE, hz));
        }
        let now = self.clock(v);
        let Some(&(id, hz)) = ids.get(next) else {
            return (
                Phase::Position {
                    since: now,
                    announced: false,
                },
                true,
            );
        };
        let mut ex = ex.unwrap_or_else(|| {
            Exchange::new(
                Request::message_interval(id, hz),
                COMMAND_ATTEMPTS,
                COMMAND_WAIT_S,
            )
        });
        match Self::drive(&mut ex, now, heard, out) {
            None => return (Phase::Streams { next, ex: Some(ex) }, false),
            Some(Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED))) => self.say(
                out,
                Level::INFO,
                format!("message {id} interval accepted at {hz} Hz"),
            ),
            Some(Some(a)) => self.say(
                out,
                Level::WARN,
                format!(
                    "vehicle answered {a:?} to SET_MESSAGE_INTERVAL for message {id} at {hz} Hz; \
                     flying at the vehicle's own stream rate"
                ),
            ),
            Some(None) => self.say(
                out,
                Level::WARN,
                format!(
                    "no answer (COMMAND_ACK) to SET_MESSAGE_INTERVAL for message {id}; flying at \
                     the vehicle's own stream rate"
                ),
            ),
        }
        (
            Phase::Streams {
                next: next + 1,
                ex: None,
            },
            true,
        )
    }

    fn position(
        &mut self,
        v: &View<'_>,
        now: f64,
        since: f64,
        mut announced: bool,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        let vs = v.vehicle;
        if let (Some(o), Some(_)) = (vs.odometry, vs.yaw_rad) {
            return (
                Phase::Rate {
                    n0: vs.odometry_count,
                    t0_ms: o.time_boot_ms,
                    since: now,
                },
                true,
            );
        }
        let waited_s = self.params.timeouts.position_s;
        if now - since > waited_s {
            let missing = if vs.odometry.is_none() {
                "LOCAL_POSITION_NED (the vehicle has no position estimate: ArduSub needs a \
                 positioning system such as a DVL or USBL; SITL sends it about 41 s after boot)"
            } else {
                "ATTITUDE"
            };
            self.finish_now(
                Ending::NotStarted(StartFailure::NoPosition {
                    waited_s,
                    missing: missing.into(),
                }),
                out,
            );
        } else if !announced && now - since > ANNOUNCE_WAIT_S {
            self.say(
                out,
                Level::INFO,
                format!(
                    "waiting for the vehicle's position estimate (LOCAL_POSITION_NED), up to {waited_s:.0} s"
                ),
            );
            announced = true;
        }
        (Phase::Position { since, announced }, false)
    }

    fn rate(
        &mut self,
        v: &View<'_>,
        now: f64,
        n0: u64,
        t0_ms: u32,
        since: f64,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        let window_s = self.params.timeouts.rate_window_s;
        let Some(o) = v.vehicle.odometry else {
            return (Phase::Rate { n0, t0_ms, since }, false);
        };
        let dt_s = o.time_boot_ms.wrapping_sub(t0_ms) as f64 / 1000.0;
        if dt_s < window_s && now - since < RATE_WINDOW_SLACK * window_s {
            return (Phase::Rate { n0, t0_ms, since }, false);
        }
        let requested = self.params.control_rate_hz;
        self.odometry_rate_hz = (dt_s > 0.0).then(|| (v.vehicle.odometry_count - n0) as f64 / dt_s);
        match self.odometry_rate_hz {
            Some(hz) if hz < SLOW_RATE_FRACTION * requested => self.say(
                out,
                Level::WARN,
                format!(
                    "LOCAL_POSITION_NED arrives at {hz:.1} Hz, slower than the {requested} Hz \
                     requested; control runs at the measured rate"
                ),
            ),
            Some(hz) => self.say(
                out,
                Level::INFO,
                format!("LOCAL_POSITION_NED rate {hz:.1} Hz"),
            ),
            None => {}
        }
        (Phase::PilotGain { since: now }, true)
    }

    /// The pilot gain in force: the vehicle's, else the assumed one (said once).
    fn pilot_gain_now(&mut self, v: &View<'_>, out: &mut Vec<Command>) -> f64 {
        match v.vehicle.pilot_gain {
            Some(g) => g,
            None => {
                let g = self.params.assumed_pilot_gain;
                if !self.warned_gain {
                    self.warned_gain = true;
                    self.say(
                        out,
                        Level::WARN,
                        format!(
                            "vehicle has not reported NAMED_VALUE_FLOAT PilotGain; assuming \
                             JS_GAIN_DEFAULT = {g}"
                        ),
                    );
                }
                g
            }
        }
    }

    fn pilot_gain(
        &mut self,
        v: &View<'_>,
        now: f64,
        since: f64,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        if v.vehicle.pilot_gain.is_none() && now - since < self.params.timeouts.pilot_gain_s {
            return (Phase::PilotGain { since }, false);
        }
        let gain = self.pilot_gain_now(v, out);
        if let Err(f) = self.prepare_controller(gain, out) {
            self.finish_now(Ending::NotStarted(f), out);
            return (Phase::Done, false);
        }
        out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
        (Phase::Mode(Attempts::new(now)), true)
    }

    /// Condition (10) on this plan, vehicle and gain; with auto-tune its proposal is what
    /// flies. Then the controller.
    fn prepare_controller(
        &mut self,
        gain: f64,
        out: &mut Vec<Command>,
    ) -> Result<(), StartFailure> {
        let actuator = self
            .actuator
            .clone()
            .expect("the actuator model is built before the controller");
        let p = &self.params;
        let inputs = TuneInputs {
            vehicle: p.actuator.vehicle.clone(),
            tau_reachable: actuator.reachable_tau(reach(p.setpoint, gain)),
            actuator: actuator.clone(),
            control_rate_hz: self.odometry_rate_hz.unwrap_or(p.control_rate_hz),
            link_delay_s: 0.0,
            current_mps: p.current_mps,
            path: self.path.clone(),
        };
        let mut flown = p.controller.clone();
        let check = if p.auto_tune {
            let (proposal, check) = tune::propose(&flown, &inputs);
            flown = proposal.apply(&flown);
            self.say(
                out,
                Level::INFO,
                format!("auto-tune: flying the proposed funnels {proposal:?}"),
            );
            check
        } else {
            tune::evaluate(&flown, &inputs)
        };
        if check.feasible {
            self.say(
                out,
                Level::INFO,
                format!(
                    "condition (10): the funnels are feasible on this plan (margin {:.2}, binding: {})",
                    check.margin, check.binding
                ),
            );
        } else {
            for f in &check.failures {
                self.say(out, Level::WARN, format!("condition (10) fails: {f}"));
            }
            self.say(
                out,
                Level::WARN,
                "the funnels may break on this plan; `companion tune` proposes feasible ones"
                    .into(),
            );
        }
        let mut ctrl = Controller::new(
            &self.path,
            &self.legs,
            &flown,
            actuator,
            self.params.watchdog.clone(),
        )
        .map_err(|e| StartFailure::Plan {
            error: format!("guidance: {e}"),
        })?;
        ctrl.metrics.odometry_rate_hz = self.odometry_rate_hz;
        self.controller = Some(ctrl);
        self.funnel = Some(check);
        self.flown = flown;
        Ok(())
    }

    /// A start-up step failed: the mission never started (wound down if arming was
    /// asked for); in a resume it is the failsafe's abort.
    fn failed(
        &mut self,
        v: &View<'_>,
        what: StartFailure,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        match self.resume.take() {
            Some(r) => {
                let ending = self.resume_failed(r, what.to_string());
                self.wind_down(v, ending, out)
            }
            None if self.flying() => self.wind_down(v, Ending::NotStarted(what), out),
            None => self.finish_now(Ending::NotStarted(what), out),
        }
        (Phase::Done, false)
    }

    fn resume_failed(&self, r: Resume, error: String) -> Ending {
        if r.after_pause {
            return Ending::Aborted(AbortReason::ResumeFailed { error });
        }
        Ending::Aborted(AbortReason::FailsafeDisarm {
            failsafe_text: r.failsafe_text,
            resumes: self.resumes,
            max_resumes: self.params.failsafe.max_resumes,
            resume_error: Some(error),
        })
    }

    fn mode(
        &mut self,
        v: &View<'_>,
        now: f64,
        mut a: Attempts,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        let target = mode::ALT_HOLD;
        if v.vehicle.custom_mode == Some(target) {
            self.say(out, Level::INFO, "mode ALT_HOLD".into());
            return (Phase::Arm(Attempts::new(now)), true);
        }
        let waited_s = self.params.timeouts.mode_s;
        if now - a.since > waited_s {
            let f = StartFailure::ModeRefused {
                mode: mode::name(target),
                waited_s,
                last: a.last,
            };
            return self.failed(v, f, out);
        }
        if a.confirm_until.is_some_and(|t| now > t) {
            a.confirm_until = None;
            a.last = "accepted, but no HEARTBEAT showed the mode".into();
        }
        if a.retry_at.is_some_and(|t| now < t) || a.confirm_until.is_some() {
            return (Phase::Mode(a), false);
        }
        a.retry_at = None;
        let mut ex = a.ex.take().unwrap_or_else(|| {
            Exchange::new(Request::set_mode(target), COMMAND_ATTEMPTS, COMMAND_WAIT_S)
        });
        match Self::drive(&mut ex, now, heard, out) {
            None => a.ex = Some(ex),
            Some(Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED))) => {
                a.confirm_until = Some(now + CONFIRM_S)
            }
            Some(Some(other)) => {
                a.last = format!("{other:?}");
                a.retry_at = Some(now + MODE_RETRY_S);
            }
            Some(None) => a.last = "no COMMAND_ACK".into(),
        }
        (Phase::Mode(a), false)
    }

    fn arm(
        &mut self,
        v: &View<'_>,
        now: f64,
        mut a: Attempts,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        if v.vehicle.armed && self.arm_requested {
            self.say(out, Level::INFO, "armed".into());
            return match self.params.depth_m {
                Some(depth_m) => {
                    out.push(Command::KeepAlive(Some(AxisDemand::heave(
                        self.params.dive.heave,
                    ))));
                    self.say(out, Level::INFO, format!("diving to {depth_m} m"));
                    (Phase::Dive { since: now }, true)
                }
                None => (self.enter_fly(v, out), true),
            };
        }
        let waited_s = self.params.timeouts.arm_s;
        if now - a.since > waited_s {
            let f = StartFailure::ArmRefused {
                waited_s,
                last: a.last,
            };
            return self.failed(v, f, out);
        }
        if a.confirm_until.is_some_and(|t| now > t) {
            a.confirm_until = None;
            a.last = "accepted, but no HEARTBEAT showed it armed".into();
        }
        if let Some(t) = a.retry_at {
            if now < t {
                return (Phase::Arm(a), false);
            }
            self.say(
                out,
                Level::INFO,
                format!("arming refused: {}; retrying", a.last),
            );
            a.retry_at = None;
        }
        if a.confirm_until.is_some() {
            return (Phase::Arm(a), false);
        }
        let mut ex = match a.ex.take() {
            Some(ex) => ex,
            None => {
                a.texts_at = v.vehicle.statustexts_total();
                self.arm_requested = true;
                Exchange::new(Request::arm(), COMMAND_ATTEMPTS, COMMAND_WAIT_S)
            }
        };
        match Self::drive(&mut ex, now, heard, out) {
            None => a.ex = Some(ex),
            Some(Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED))) => {
                a.confirm_until = Some(now + CONFIRM_S)
            }
            Some(Some(other)) => {
                // ArduSub says why it refuses (PreArm: …) before its ACK.
                let why: Vec<_> = v
                    .vehicle
                    .statustexts_since(a.texts_at)
                    .iter()
                    .map(|s| s.text.clone())
                    .collect();
                a.last = match other {
                    Answer::Ack(r) => format!("{r:?}"),
                    Answer::Param(x) => format!("{x}"),
                };
                if !why.is_empty() {
                    a.last = format!("{} ({})", a.last, why.join("; "));
                }
                a.retry_at = Some(now + self.params.timeouts.arm_retry_s);
            }
            Some(None) => a.last = "no COMMAND_ACK".into(),
        }
        (Phase::Arm(a), false)
    }

    /// Armed but not flying: the vehicle must stay armed and in ALT_HOLD.
    fn armed_check(&mut self, v: &View<'_>, out: &mut Vec<Command>) -> bool {
        if !v.vehicle.armed {
            let error = "the vehicle disarmed during the dive".to_string();
            let ending = match self.resume.take() {
                Some(r) => self.resume_failed(r, error),
                None => Ending::Aborted(AbortReason::Dive { error }),
            };
            self.wind_down(v, ending, out);
            return true;
        }
        if v.vehicle.custom_mode != Some(mode::ALT_HOLD) {
            let now = self.clock(v);
            let by = self.mode_changer(now, v);
            let ids = self
                .other_mode_request
                .filter(|m| now - m.0 < MODE_BLAME_S)
                .map(|m| (m.1, m.2));
            self.resume = None;
            self.take_over(v, ids, by, out);
            return true;
        }
        false
    }

    fn dive(
        &mut self,
        v: &View<'_>,
        now: f64,
        since: f64,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        if self.armed_check(v, out) {
            return (Phase::Done, false);
        }
        let depth_m = self.params.depth_m.unwrap_or(0.0);
        let z = v.vehicle.odometry.map(|o| o.pos_ned_m[2]).unwrap_or(0.0);
        if z >= depth_m - self.params.dive.depth_tolerance_m {
            out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
            return (
                Phase::Settle {
                    until: now + self.params.dive.settle_s,
                },
                true,
            );
        }
        let dive_s = self.params.timeouts.dive_s;
        if now - since > dive_s {
            out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
            let error = format!("did not reach {depth_m} m within {dive_s:.0} s (at {z:.2} m)");
            let ending = match self.resume.take() {
                Some(r) => self.resume_failed(r, format!("dive: {error}")),
                None => Ending::Aborted(AbortReason::Dive { error }),
            };
            self.wind_down(v, ending, out);
            return (Phase::Done, false);
        }
        (Phase::Dive { since }, false)
    }

    fn settle(
        &mut self,
        v: &View<'_>,
        now: f64,
        until: f64,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        if self.armed_check(v, out) {
            return (Phase::Done, false);
        }
        if now < until {
            return (Phase::Settle { until }, false);
        }
        if let Some(d) = self.params.depth_m {
            self.say(out, Level::INFO, format!("at depth {d} m"));
        }
        (self.enter_fly(v, out), true)
    }

    /// From here on our own setpoints feed the vehicle: one per odometry sample.
    fn enter_fly(&mut self, v: &View<'_>, out: &mut Vec<Command>) -> Phase {
        out.push(Command::KeepAlive(None));
        let resume = self.resume.take();
        let fresh = resume.is_some();
        let rejoin = resume.as_ref().is_some_and(|r| r.after_pause);
        if rejoin {
            self.announce(
                out,
                Level::INFO,
                "resuming the mission: fresh funnels from the current position".into(),
            );
        } else if fresh {
            self.resumes += 1;
            if let Some(c) = self.controller.as_mut() {
                c.metrics.failsafe_resumes = self.resumes;
            }
            self.say(
                out,
                Level::INFO,
                format!(
                    "re-armed in ALT_HOLD: resuming the mission (resume {} of at most {})",
                    self.resumes, self.params.failsafe.max_resumes
                ),
            );
        }
        self.texts_seen = v.vehicle.statustexts_total();
        if !fresh && self.resumes == 0 {
            // By now (boot, arming, dive) a simulator has streamed its EXTRA1 group.
            if v.vehicle.simstate_count == 0 {
                self.say(
                    out,
                    Level::INFO,
                    crate::output::report::NO_TRUTH_REASON.to_string(),
                );
            }
        }
        Phase::Fly(Box::new(Fly {
            since_wall: v.wall_s,
            seen_count: v.vehicle.odometry_count,
            last_sample_ms: v.vehicle.odometry.map(|o| o.time_boot_ms),
            last_sample_wall: v.wall_s,
            odometry_lost: false,
            fresh,
            rejoin,
            gap_since_armed: false,
            failsafe_text: None,
            hold: None,
        }))
    }

    fn fly(
        &mut self,
        v: &View<'_>,
        mut f: Fly,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        // The vehicle's failsafe texts since we last looked.
        let mut contact = None;
        for t in v.vehicle.statustexts_since(self.texts_seen) {
            if is_failsafe_text(&t.text) {
                f.failsafe_text = Some((t.text.clone(), 0));
            }
            if t.text.starts_with(CONTACT_TEXT) && contact.is_none() {
                contact = Some(t.text.clone());
            }
        }
        if let Some(text) = contact {
            self.texts_seen = v.vehicle.statustexts_total();
            self.wind_down(v, Ending::Aborted(AbortReason::Contact { text }), out);
            return (Phase::Done, false);
        }
        self.texts_seen = v.vehicle.statustexts_total();
        if let Some(MavMessage::HEARTBEAT(_)) = heard
            && v.vehicle.armed
            && !f.odometry_lost
        {
            f.gap_since_armed = false;
            if let Some((_, n)) = &mut f.failsafe_text {
                *n += 1;
                if *n >= FAILSAFE_TEXT_HEARTBEATS {
                    f.failsafe_text = None;
                }
            }
        }
        if !v.vehicle.armed {
            return self.disarmed(v, f, out);
        }
        if v.vehicle.custom_mode != Some(mode::ALT_HOLD) {
            // The pilot always wins: a mode we did not ask for is a takeover.
            let now = self.clock(v);
            let by = self.mode_changer(now, v);
            let ids = self
                .other_mode_request
                .filter(|m| now - m.0 < MODE_BLAME_S)
                .map(|m| (m.1, m.2));
            self.take_over(v, ids, by, out);
            return (Phase::Done, false);
        }
        if let Some(limit_s) = self.params.timeouts.mission_s
            && v.wall_s - f.since_wall > limit_s
        {
            self.wind_down(
                v,
                Ending::Aborted(AbortReason::WallTimeLimit { limit_s }),
                out,
            );
            return (Phase::Done, false);
        }
        let t = &self.params.timeouts;
        let new_sample = v.vehicle.odometry_count > f.seen_count;
        if !f.odometry_lost && !new_sample {
            let wall_gap_s = v.wall_s - f.last_sample_wall;
            let vehicle_gap_s = match (v.vehicle.time_boot_ms, f.last_sample_ms) {
                (Some(now), Some(last)) => now.saturating_sub(last) as f64 / 1000.0,
                _ => 0.0,
            };
            // In lockstep a slow step of ours only slows the vehicle's clock: not a loss.
            let text = if wall_gap_s > t.odometry_loss_s && !self.lockstep.on {
                Some(format!(
                    "no LOCAL_POSITION_NED for {wall_gap_s:.1} s: neutral setpoints, waiting"
                ))
            } else if vehicle_gap_s > t.odometry_gap_s {
                Some(format!(
                    "no LOCAL_POSITION_NED for {vehicle_gap_s:.1} s of vehicle time: neutral \
                     setpoints, waiting"
                ))
            } else {
                None
            };
            if let Some(text) = text {
                self.say(out, Level::WARN, text);
                f.odometry_lost = true;
                f.gap_since_armed = true;
                if let Some(c) = self.controller.as_mut() {
                    c.metrics.odometry_losses += 1;
                }
                out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
            }
        }
        if new_sample && let Some(o) = v.vehicle.odometry {
            f.seen_count = v.vehicle.odometry_count;
            let finite = o
                .pos_ned_m
                .iter()
                .chain(&o.vel_ned_mps)
                .all(|x| x.is_finite());
            let yaw_rad = v.vehicle.yaw_rad.filter(|y| y.is_finite()).unwrap_or(0.0);
            if !finite {
                // A corrupt estimate is no sample: the odometry watchdog takes over if
                // nothing better follows.
                return (Phase::Fly(Box::new(f)), false);
            }
            f.last_sample_ms = Some(o.time_boot_ms);
            f.last_sample_wall = v.wall_s;
            let t_s = o.time_boot_ms as f64 / 1000.0;
            if f.odometry_lost || f.fresh {
                if f.odometry_lost {
                    self.say(out, Level::INFO, "odometry is back".into());
                }
                out.push(Command::KeepAlive(None));
                let resumed = f.fresh;
                f.odometry_lost = false;
                f.fresh = false;
                if let Some(c) = self.controller.as_mut() {
                    // The error may have left the funnel meanwhile: start a fresh one.
                    if resumed {
                        c.resume(t_s);
                        if std::mem::take(&mut f.rejoin) {
                            c.rejoin([o.pos_ned_m[0], o.pos_ned_m[1]]);
                        }
                    } else {
                        c.reset_funnel(t_s);
                    }
                }
            }
            let meas = Measurement {
                t_s,
                pos_ned_m: [o.pos_ned_m[0], o.pos_ned_m[1]],
                vel_ned_mps: [o.vel_ned_mps[0], o.vel_ned_mps[1]],
                yaw_rad,
            };
            let gain = self.pilot_gain_now(v, out);
            let reach = reach(self.params.setpoint, gain);
            let step = self.control_step(v, o.time_boot_ms, &meas, o.pos_ned_m[2], reach);
            if let Some(c) = self.controller.as_mut() {
                c.metrics.pilot_gain = Some(gain);
            }
            if step.tau_max_limited {
                let eff = self.controller.as_ref().map(|c| c.tau_max_effective());
                self.say(
                    out,
                    Level::WARN,
                    format!(
                        "tau_max {:?} cannot be reached through {:?} at the vehicle's pilot gain \
                         {gain}: the law saturates at {eff:.3?} (raise the gain, \
                         JS_GAIN_DEFAULT, or use --setpoint rc-override)",
                        self.flown.ppc.tau_max, self.params.setpoint
                    ),
                );
            }
            let ending = match step.verdict {
                Verdict::Fly => None,
                Verdict::Completed => Some(Ending::Completed),
                Verdict::Stalled {
                    waypoint,
                    total,
                    for_s,
                } => Some(Ending::Aborted(AbortReason::Stalled {
                    waypoint,
                    total,
                    for_s,
                })),
                Verdict::TimeLimit { limit_s } => {
                    Some(Ending::Aborted(AbortReason::TimeLimit { limit_s }))
                }
            };
            if let Some(e) = ending {
                self.wind_down(v, e, out);
                return (Phase::Done, false);
            }
            // The setpoint first: it is what the vehicle waits for.
            out.push(Command::Setpoint(step.demand));
            if let Some(mut row) = step.record {
                row.sent = wire_values(step.demand, self.params.setpoint, gain);
                row.pilot_gain = gain;
                let (waypoints_total, max_error_ratio) = self
                    .metrics()
                    .map(|m| (m.waypoints_total, m.max_error_ratio))
                    .unwrap_or((0, 0.0));
                out.push(Command::Record(Box::new(StepLog {
                    row,
                    waypoints_total,
                    error_ratio: step.error_ratio,
                    max_error_ratio,
                })));
            }
        }
        (Phase::Fly(Box::new(f)), false)
    }

    /// The obstacles changed: in flight, one that comes onto the path ahead (within its
    /// clearance) starts a hold and a replan.
    fn obstacles_changed(&mut self, v: &View<'_>, out: &mut Vec<Command>) {
        let Phase::Fly(f) = &mut self.phase else {
            return;
        };
        let (Some(c), Some(o)) = (self.controller.as_mut(), v.vehicle.odometry) else {
            return;
        };
        if f.hold.is_some() || f.odometry_lost || c.metrics.steps == 0 {
            return;
        }
        let ahead = c.remaining_path();
        let Some((trigger, at_m)) = self
            .obstacles
            .iter()
            .enumerate()
            .find_map(|(i, ob)| cuts_path(&ahead, ob, CUT_STEP_M).map(|s| (i, s)))
        else {
            return;
        };
        let t_s = o.time_boot_ms as f64 / 1000.0;
        let here = [o.pos_ned_m[0], o.pos_ned_m[1]];
        c.hold(here, t_s);
        let ask = ReplanAsk {
            time_s: c.metrics.mission_time_s,
            position_ned_m: here,
            heading_rad: v.vehicle.yaw_rad.unwrap_or(0.0),
            track: c.metrics.trajectory.clone(),
            obstacles: self.obstacles.clone(),
            trigger,
            abandoned: ahead,
        };
        out.push(Command::Say {
            level: Level::WARN,
            text: format!(
                "obstacle {trigger} ({} known) on the path {at_m:.1} m ahead: holding station at ({:.1}, {:.1}), replanning the rest of the survey",
                self.obstacles.len(),
                here[0],
                here[1]
            ),
        });
        f.hold = Some(Hold {
            ask: ask.clone(),
            since_s: t_s,
        });
        out.push(Command::Replan(Box::new(ask)));
    }

    /// The replan's answer: fly the new path (fresh funnels, as at a waypoint), or end.
    fn replanned(&mut self, v: &View<'_>, r: &Result<ReplanDone, String>, out: &mut Vec<Command>) {
        let Phase::Fly(f) = &mut self.phase else {
            return;
        };
        let Some(hold) = f.hold.take() else {
            return;
        };
        let done = match r {
            Ok(d) => d,
            Err(error) => {
                let error = error.clone();
                return self.wind_down(
                    v,
                    Ending::Aborted(AbortReason::ReplanFailed { error }),
                    out,
                );
            }
        };
        let t_s = v
            .vehicle
            .odometry
            .map(|o| o.time_boot_ms as f64 / 1000.0)
            .unwrap_or(hold.since_s);
        let c = self
            .controller
            .as_mut()
            .expect("the controller is built before flying");
        if let Err(e) = c.replace_path(&done.path, &done.legs, t_s) {
            let error = format!("guidance refused the new path: {e}");
            return self.wind_down(v, Ending::Aborted(AbortReason::ReplanFailed { error }), out);
        }
        let rep = &done.report;
        let record = ReplanRecord {
            time_s: hold.ask.time_s,
            obstacle: hold.ask.obstacles[hold.ask.trigger].clone(),
            obstacles_known: hold.ask.obstacles.len(),
            remaining_old_m: length_m(&hold.ask.abandoned),
            remaining_new_m: rep.remaining_new_m,
            planning_time_ms: rep.planning_time_ms,
            hold_s: t_s - hold.since_s,
            unreachable_m2: rep.areas.unreachable_m2,
            cut_off_m2: rep.areas.cut_off_m2,
            coverage_reachable_planned: rep.coverage_reachable_planned,
            abandoned_path: hold.ask.abandoned.clone(),
            new_path: done.path.clone(),
            notes: rep.notes.clone(),
        };
        out.push(Command::Say {
            level: Level::INFO,
            text: format!(
                "replan {}: {:.0} m left instead of {:.0} m ({:.0} ms of planning, {:.1} s held); flying on",
                self.replans.records.len() + 1,
                record.remaining_new_m,
                record.remaining_old_m,
                record.planning_time_ms,
                record.hold_s
            ),
        });
        self.replans.records.push(record);
        self.replans.reachable_water = Some(done.reachable_water.clone());
        self.path = done.path.clone();
        self.legs = done.legs.clone();
        // What the map learnt while we held may already cut the new path.
        self.obstacles_changed(v, out);
    }

    /// The controller's step, guarded: a panic in it becomes the supervisor's (wind-down).
    fn control_step(
        &mut self,
        v: &View<'_>,
        time_boot_ms: u32,
        meas: &Measurement,
        z_m: f64,
        reach: f64,
    ) -> StepOutput {
        #[cfg(test)]
        if std::mem::take(&mut self.fail_next_step) {
            panic!("injected failure in the control step");
        }
        let ctrl = self
            .controller
            .as_mut()
            .expect("the controller is built before flying");
        // The measured round trip is the loop's dead time, except in lockstep, where each
        // setpoint acts at its sample's own instant.
        ctrl.set_measured_rtt(v.rtt_s.filter(|_| !self.lockstep.on));
        ctrl.set_true_position(v.vehicle.true_pos_ned_m());
        ctrl.step(time_boot_ms, meas, z_m, reach)
    }

    /// The vehicle disarmed in flight: the failsafe's (then abort or resume) or the pilot's.
    fn disarmed(&mut self, v: &View<'_>, f: Fly, out: &mut Vec<Command>) -> (Phase, bool) {
        if !(f.gap_since_armed || f.failsafe_text.is_some()) {
            let last_text = v.vehicle.statustexts.last().map(|s| s.text.clone());
            self.wind_down(v, Ending::Aborted(AbortReason::Disarmed { last_text }), out);
            return (Phase::Done, false);
        }
        let failsafe_text = f.failsafe_text.map(|(t, _)| t);
        let policy = self.params.failsafe.after_failsafe_disarm;
        let max_resumes = self.params.failsafe.max_resumes;
        self.say(
            out,
            Level::WARN,
            format!(
                "the vehicle's failsafe disarmed it across a link gap ({failsafe_text:?}); \
                 policy {policy:?}"
            ),
        );
        if policy == AfterFailsafeDisarm::Abort || self.resumes >= max_resumes {
            self.wind_down(
                v,
                Ending::Aborted(AbortReason::FailsafeDisarm {
                    failsafe_text,
                    resumes: self.resumes,
                    max_resumes,
                    resume_error: None,
                }),
                out,
            );
            return (Phase::Done, false);
        }
        self.resume = Some(Resume {
            failsafe_text,
            after_pause: false,
        });
        out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
        (Phase::Mode(Attempts::new(self.clock(v))), true)
    }

    /// Neutral, disarm unless the link is dead, flush, end; from any phase.
    fn wind_down(&mut self, v: &View<'_>, ending: Ending, out: &mut Vec<Command>) {
        self.winding_down = true;
        if self.silenced {
            // Someone else flies: no neutral of ours, no disarm against them.
            self.say(
                out,
                Level::WARN,
                format!(
                    "ending during a takeover: the vehicle stays with the other GCS (no neutral \
                     input, no disarm): {}",
                    ending.reason().unwrap_or_default()
                ),
            );
            self.finish_now(ending, out);
            return;
        }
        match &ending {
            Ending::Completed => {
                let t = self.metrics().map(|m| m.mission_time_s).unwrap_or(0.0);
                self.say(out, Level::INFO, format!("mission completed in {t:.1} s"));
            }
            Ending::Interrupted => self.say(
                out,
                Level::WARN,
                "interrupted: neutral setpoints, disarming".into(),
            ),
            Ending::Aborted(r) => self.say(out, Level::WARN, format!("mission aborted: {r}")),
            Ending::NotStarted(f) => self.say(out, Level::WARN, format!("not started: {f}")),
        }
        out.push(Command::KeepAlive(Some(AxisDemand::NEUTRAL)));
        for _ in 0..WIND_DOWN_NEUTRALS {
            out.push(Command::Setpoint(AxisDemand::NEUTRAL));
        }
        let link_alive = match &ending {
            Ending::Aborted(r) => r.link_alive(),
            _ => true,
        };
        if v.vehicle.armed && link_alive {
            let mut ex = Exchange::new(Request::disarm(), COMMAND_ATTEMPTS, DISARM_WAIT_S);
            Self::drive(&mut ex, self.clock(v), None, out);
            self.phase = Phase::WindDown {
                ending,
                stage: WindStage::Disarming(ex),
            };
        } else {
            self.finish_now(ending, out);
        }
    }

    fn wind_down_step(
        &mut self,
        v: &View<'_>,
        now: f64,
        ending: Ending,
        stage: WindStage,
        heard: Option<&MavMessage>,
        out: &mut Vec<Command>,
    ) -> (Phase, bool) {
        match stage {
            WindStage::Disarming(mut ex) => match Self::drive(&mut ex, now, heard, out) {
                None => (
                    Phase::WindDown {
                        ending,
                        stage: WindStage::Disarming(ex),
                    },
                    false,
                ),
                Some(answer) => {
                    match answer {
                        Some(Answer::Ack(MavResult::MAV_RESULT_ACCEPTED)) => {
                            self.say(out, Level::INFO, "disarmed".into())
                        }
                        Some(a) => self.say(out, Level::WARN, format!("disarm answered {a:?}")),
                        None => self.say(
                            out,
                            Level::WARN,
                            "the vehicle did not acknowledge disarming".into(),
                        ),
                    }
                    (
                        Phase::WindDown {
                            ending,
                            stage: WindStage::Draining {
                                until: now + DRAIN_S,
                            },
                        },
                        true,
                    )
                }
            },
            WindStage::Draining { until } => {
                if now < until && v.vehicle.armed {
                    return (
                        Phase::WindDown {
                            ending,
                            stage: WindStage::Draining { until },
                        },
                        false,
                    );
                }
                self.finish_now(ending, out);
                (Phase::Done, false)
            }
        }
    }

    /// Ends now: the keep-alive stops, the logs are flushed, [`Command::End`].
    fn finish_now(&mut self, ending: Ending, out: &mut Vec<Command>) {
        out.push(Command::KeepAlive(None));
        out.push(Command::Flush);
        out.push(Command::End(ending.clone()));
        self.ending = Some(ending);
        self.phase = Phase::Done;
    }
}

/// How a driver says a [`Command::Say`]: on the log, at its level.
pub fn log(level: Level, text: &str) {
    match level {
        Level::ERROR => tracing::error!("{text}"),
        Level::WARN => tracing::warn!("{text}"),
        Level::INFO => tracing::info!("{text}"),
        _ => tracing::debug!("{text}"),
    }
}

fn panic_message(p: &Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<String>()
        .cloned()
        .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
        .unwrap_or_else(|| "panic".into())
}

#[cfg(test)]
mod tests {
    //! The supervisor alone, fed event sequences as the link would deliver them, its
    //! commands read back. A scripted vehicle answers its requests as ArduSub does.
    #![allow(clippy::needless_update)] // fields differ with mav2-message-extensions

    use super::*;
    use crate::testkit::msg::{ack, heartbeat, param, statustext as text};
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::{
        ATTITUDE_DATA, LOCAL_POSITION_NED_DATA, MANUAL_CONTROL_DATA, NAMED_VALUE_FLOAT_DATA,
    };

    const HDR: MavHeader = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };

    /// A scripted ArduSub: how it answers requests.
    struct Script {
        /// SIM_LOCKSTEP's value, if it has the parameter.
        sim_lockstep: Option<f32>,
        /// MOT_DZ_PWM's value, if it has the parameter.
        dead_band_us: Option<f32>,
        /// Arming requests refused (with a PreArm text) before one is accepted.
        arm_refusals: u32,
        /// Never answers an arming request.
        arm_silent: bool,
        /// Answers SET_MESSAGE_INTERVAL with this.
        interval_result: MavResult,
    }

    impl Default for Script {
        fn default() -> Self {
            Script {
                sim_lockstep: None,
                dead_band_us: None,
                arm_refusals: 0,
                arm_silent: false,
                interval_result: MavResult::MAV_RESULT_ACCEPTED,
            }
        }
    }

    /// The supervisor, the vehicle state the link would keep, the clocks, and what was
    /// commanded so far.
    struct Bench {
        sup: Supervisor,
        v: VehicleState,
        script: Script,
        wall_s: f64,
        t_ms: u32,
        mode: u32,
        armed: bool,
        pos: [f64; 3],
        /// Everything commanded, in order.
        log: Vec<Command>,
        /// Requests whose answers are due with the next event.
        replies: Vec<MavMessage>,
    }

    fn params() -> SupervisorParams {
        let mut p = SupervisorParams::new(ControllerConfig::default());
        p.depth_m = Some(2.0);
        p
    }

    impl Bench {
        fn new(p: SupervisorParams, script: Script) -> Bench {
            // 30 m straight north: long enough to be in flight for a while.
            Self::with_path(&[[0.0, 0.0], [30.0, 0.0]], p, script)
        }

        fn with_path(path: &[[f64; 2]], p: SupervisorParams, script: Script) -> Bench {
            let mut sup = Supervisor::new(path, &[], p).unwrap();
            sup.start(0.0);
            Bench {
                sup,
                v: VehicleState::default(),
                script,
                wall_s: 0.0,
                t_ms: 1000,
                mode: mode::MANUAL,
                armed: false,
                pos: [0.0; 3],
                log: Vec::new(),
                replies: Vec::new(),
            }
        }

        /// Feeds one event and answers what it asked for; returns its commands.
        fn feed(&mut self, event: Option<&MavMessage>) -> Vec<Command> {
            let mut out = Vec::new();
            let view = View {
                wall_s: self.wall_s,
                vehicle: &self.v,
                rtt_s: None,
            };
            match event {
                Some(m) => self.sup.handle(&view, Event::Heard(m), &mut out),
                None => self.sup.handle(&view, Event::Tick, &mut out),
            }
            for c in &out {
                if let Command::Request { request, .. } = c {
                    self.answer(request);
                }
            }
            self.log.extend(out.iter().cloned());
            out
        }

        /// The operator asks; the scripted vehicle answers what follows.
        fn operator(&mut self, r: OperatorRequest) -> Vec<Command> {
            let mut out = Vec::new();
            let view = View {
                wall_s: self.wall_s,
                vehicle: &self.v,
                rtt_s: None,
            };
            self.sup.handle(&view, Event::Operator(r), &mut out);
            for c in &out {
                if let Command::Request { request, .. } = c {
                    self.answer(request);
                }
            }
            self.log.extend(out.iter().cloned());
            out
        }

        /// Another GCS's message, through the router.
        fn other(&mut self, sysid: u8, compid: u8, msg: &MavMessage) -> Vec<Command> {
            let mut out = Vec::new();
            let view = View {
                wall_s: self.wall_s,
                vehicle: &self.v,
                rtt_s: None,
            };
            self.sup
                .handle(&view, Event::Other { sysid, compid, msg }, &mut out);
            for c in &out {
                if let Command::Request { request, .. } = c {
                    self.answer(request);
                }
            }
            self.log.extend(out.iter().cloned());
            out
        }

        fn hear(&mut self, msg: MavMessage) -> Vec<Command> {
            self.v.observe(&HDR, &msg, None);
            let mut out = self.feed(Some(&msg));
            // The scripted vehicle's answers arrive right after (and theirs after them).
            while !self.replies.is_empty() {
                for r in std::mem::take(&mut self.replies) {
                    self.v.observe(&HDR, &r, None);
                    out.extend(self.feed(Some(&r)));
                }
            }
            out
        }

        fn tick(&mut self) -> Vec<Command> {
            self.feed(None)
        }

        /// What the scripted vehicle says to a request.
        fn answer(&mut self, r: &Request) {
            let reply = match r {
                Request::ReadParam { name } => match name.as_str() {
                    lockstep::PARAM => self.script.sim_lockstep.map(|v| param(name, v)),
                    FIRMWARE_DEAD_BAND_PARAM => self.script.dead_band_us.map(|v| param(name, v)),
                    _ => None,
                },
                Request::SetParam { name, value, .. } => (name == lockstep::PARAM
                    && self.script.sim_lockstep.is_some())
                .then(|| param(name, *value)),
                Request::Command { command, params } => match command {
                    MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                        Some(ack(*command, self.script.interval_result))
                    }
                    MavCmd::MAV_CMD_DO_SET_MODE => {
                        self.mode = params[1] as u32;
                        Some(ack(*command, MavResult::MAV_RESULT_ACCEPTED))
                    }
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if params[0] == 1.0 => {
                        if self.script.arm_silent {
                            None
                        } else if self.script.arm_refusals > 0 {
                            self.script.arm_refusals -= 1;
                            self.replies.push(text("PreArm: Battery 1 unhealthy"));
                            Some(ack(*command, MavResult::MAV_RESULT_DENIED))
                        } else {
                            self.armed = true;
                            Some(ack(*command, MavResult::MAV_RESULT_ACCEPTED))
                        }
                    }
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                        self.armed = false;
                        Some(ack(*command, MavResult::MAV_RESULT_ACCEPTED))
                    }
                    _ => Some(ack(*command, MavResult::MAV_RESULT_UNSUPPORTED)),
                },
            };
            self.replies.extend(reply);
        }

        /// Time passes (both clocks).
        fn advance(&mut self, dt_s: f64) {
            self.wall_s += dt_s;
            self.t_ms += (dt_s * 1000.0).round() as u32;
        }

        fn odometry(&self) -> MavMessage {
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: self.t_ms,
                x: self.pos[0] as f32,
                y: self.pos[1] as f32,
                z: self.pos[2] as f32,
                ..Default::default()
            })
        }

        fn attitude(&self) -> MavMessage {
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: self.t_ms,
                ..Default::default()
            })
        }

        /// One 50 ms period of ArduSub's streams: ATTITUDE, LOCAL_POSITION_NED (unless
        /// `odometry` is false), and the 1 Hz HEARTBEAT and 2 Hz PilotGain when due. The
        /// vehicle goes where the controller's target is (a perfect plant), and down while
        /// the dive's demand is streamed.
        fn period(&mut self, odometry: bool) -> Vec<Command> {
            self.advance(0.05);
            let mut out = Vec::new();
            if self.t_ms % 1000 < 50 {
                out.extend(self.hear(heartbeat(self.armed, self.mode)));
            }
            if self.t_ms % 500 < 50 {
                out.extend(
                    self.hear(MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                        time_boot_ms: self.t_ms,
                        value: 0.5,
                        name: "PilotGain".into(),
                    })),
                );
            }
            out.extend(self.hear(self.attitude()));
            if odometry {
                out.extend(self.hear(self.odometry()));
            }
            if self.armed && self.keepalive().is_some_and(|k| k.heave < 0.0) {
                self.pos[2] += 0.05;
            }
            if let Some(Command::Record(s)) =
                out.iter().rev().find(|c| matches!(c, Command::Record(_)))
            {
                self.pos[0] = s.row.target_x_m;
                self.pos[1] = s.row.target_y_m;
            }
            out
        }

        /// The keep-alive in force, by the commands so far.
        fn keepalive(&self) -> Option<AxisDemand> {
            self.log.iter().rev().find_map(|c| match c {
                Command::KeepAlive(k) => Some(*k),
                _ => None,
            })?
        }

        /// Runs periods until the supervisor is in `phase` (at most `max_s` of time).
        fn until_phase(&mut self, phase: &str, max_s: f64) {
            let end = self.wall_s + max_s;
            while self.sup.phase_name() != phase {
                assert!(
                    self.wall_s < end && !self.sup.is_done(),
                    "never reached {phase}: in {} with {:?}",
                    self.sup.phase_name(),
                    self.sup.ending()
                );
                self.period(true);
            }
        }

        /// From boot to flying, with the scripted vehicle.
        fn reach_flight(&mut self) {
            self.hear(heartbeat(false, self.mode));
            self.until_phase("fly", 200.0);
        }

        fn ending(&self) -> Ending {
            self.log
                .iter()
                .find_map(|c| match c {
                    Command::End(e) => Some(e.clone()),
                    _ => None,
                })
                .unwrap_or_else(|| panic!("no ending; in {}", self.sup.phase_name()))
        }

        fn said(&self, needle: &str) -> bool {
            self.log
                .iter()
                .any(|c| matches!(c, Command::Say { text, .. } if text.contains(needle)))
        }

        fn requests(&self, pred: impl Fn(&Request) -> bool) -> usize {
            self.log
                .iter()
                .filter(|c| matches!(c, Command::Request { request, .. } if pred(request)))
                .count()
        }

        /// Runs periods (with `odometry`) until the mission ends, at most `max_s`.
        fn until_end(&mut self, odometry: bool, max_s: f64) -> Ending {
            let end = self.wall_s + max_s;
            while !self.sup.is_done() {
                assert!(self.wall_s < end, "no ending; in {}", self.sup.phase_name());
                self.period(odometry);
            }
            self.ending()
        }
    }

    fn is_disarm(r: &Request) -> bool {
        r.arming() == Some(false)
    }

    fn is_arm(r: &Request) -> bool {
        r.arming() == Some(true)
    }

    /// What the wind-down must have done: neutral streamed and sent, then (link alive,
    /// vehicle armed) a disarm request, then the end.
    fn assert_wound_down(b: &Bench, disarm: bool) {
        let end = b
            .log
            .iter()
            .position(|c| matches!(c, Command::End(_)))
            .unwrap();
        let neutral_ka = b.log[..end]
            .iter()
            .rposition(|c| *c == Command::KeepAlive(Some(AxisDemand::NEUTRAL)))
            .expect("neutral keep-alive in the wind-down");
        let neutrals = b.log[neutral_ka..end]
            .iter()
            .filter(|c| **c == Command::Setpoint(AxisDemand::NEUTRAL))
            .count();
        assert!(
            neutrals >= WIND_DOWN_NEUTRALS,
            "{neutrals} neutral setpoints"
        );
        let disarms = b.log[neutral_ka..end]
            .iter()
            .filter(|c| matches!(c, Command::Request { request, .. } if is_disarm(request)))
            .count();
        assert_eq!(disarms > 0, disarm, "disarm requests: {disarms}");
        // Nothing but neutral after the wind-down began.
        assert!(b.log[neutral_ka..].iter().all(|c| match c {
            Command::Setpoint(d) => d.is_neutral(),
            _ => true,
        }));
        assert_eq!(b.log.last(), Some(&Command::End(b.ending())));
    }

    #[test]
    fn a_clean_start_up_flies_the_path_to_completion_and_disarms() {
        let mut b = Bench::new(params(), Script::default());
        b.hear(heartbeat(false, mode::MANUAL));
        assert_eq!(b.sup.phase_name(), "lockstep");
        // The vehicle has no SIM_LOCKSTEP: after the reads, off, and never set.
        while b.sup.phase_name() == "lockstep" {
            b.advance(0.05);
            b.tick();
        }
        assert!(!b.sup.in_lockstep());
        assert_eq!(b.requests(|r| matches!(r, Request::SetParam { .. })), 0);
        assert_eq!(
            b.requests(|r| matches!(r, Request::ReadParam { name } if name == lockstep::PARAM)),
            lockstep::ATTEMPTS as usize
        );
        b.until_phase("fly", 200.0);
        // In order: streams, ALT_HOLD, arm, then the dive's demand streamed, then neutral.
        let first = |pred: &dyn Fn(&Command) -> bool| b.log.iter().position(pred).unwrap();
        let interval = first(&|c| {
            matches!(
                c,
                Command::Request {
                    request: Request::Command {
                        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                        ..
                    },
                    ..
                }
            )
        });
        let mode_req = first(&|c| {
            matches!(
                c,
                Command::Request {
                    request: Request::Command {
                        command: MavCmd::MAV_CMD_DO_SET_MODE,
                        ..
                    },
                    ..
                }
            )
        });
        let arm = first(&|c| matches!(c, Command::Request { request, .. } if is_arm(request)));
        let dive = first(&|c| *c == Command::KeepAlive(Some(AxisDemand::heave(-0.2))));
        assert!(interval < mode_req && mode_req < arm && arm < dive);
        assert!(b.pos[2] >= 2.0 - 0.05, "dived to {}", b.pos[2]);
        let e = b.until_end(true, 400.0);
        assert_eq!(e, Ending::Completed);
        assert_wound_down(&b, true);
        let flown = b.sup.finish();
        assert!(flown.metrics.steps > 100);
        assert!(flown.funnel.is_some());
        assert!(!flown.lockstep.on);
        // Every flown step's setpoint came before its record.
        let setpoints = b
            .log
            .windows(2)
            .filter(|w| matches!((&w[0], &w[1]), (Command::Setpoint(_), Command::Record(_))))
            .count() as u64;
        assert_eq!(setpoints, flown.metrics.steps);
    }

    #[test]
    fn arming_refused_is_retried_with_the_vehicles_reason_then_accepted() {
        let mut b = Bench::new(
            params(),
            Script {
                arm_refusals: 2,
                ..Default::default()
            },
        );
        b.reach_flight();
        assert_eq!(b.requests(is_arm), 3);
        assert!(
            b.said("arming refused: MAV_RESULT_DENIED (PreArm: Battery 1 unhealthy); retrying"),
            "{:?}",
            b.log
        );
    }

    #[test]
    fn arming_refused_until_the_timeout_never_starts() {
        let mut p = params();
        p.timeouts.arm_s = 5.0;
        let mut b = Bench::new(
            p,
            Script {
                arm_refusals: u32::MAX,
                ..Default::default()
            },
        );
        b.hear(heartbeat(false, mode::MANUAL));
        let e = b.until_end(true, 60.0);
        match &e {
            Ending::NotStarted(StartFailure::ArmRefused { waited_s, last }) => {
                assert_eq!(*waited_s, 5.0);
                assert!(last.contains("PreArm: Battery 1 unhealthy"), "{last}");
            }
            e => panic!("{e:?}"),
        }
        assert_eq!(e.exit_code(true), 1);
        // About one attempt per arm_retry_s, and no disarm of a vehicle that never armed.
        let n = b.requests(is_arm);
        assert!((4..=6).contains(&n), "{n} arming requests in 5 s");
        assert_wound_down(&b, false);
    }

    #[test]
    fn a_silent_arming_is_sent_again_with_the_confirmation_raised() {
        let mut p = params();
        p.timeouts.arm_s = 4.0;
        let mut b = Bench::new(
            p,
            Script {
                arm_silent: true,
                ..Default::default()
            },
        );
        b.hear(heartbeat(false, mode::MANUAL));
        let e = b.until_end(true, 60.0);
        assert!(
            matches!(&e, Ending::NotStarted(StartFailure::ArmRefused { last, .. }) if last == "no COMMAND_ACK"),
            "{e:?}"
        );
        let attempts: Vec<u32> = b
            .log
            .iter()
            .filter_map(|c| match c {
                Command::Request { request, attempt } if is_arm(request) => Some(*attempt),
                _ => None,
            })
            .collect();
        assert_eq!(&attempts[..3], &[0, 1, 2], "{attempts:?}");
    }

    #[test]
    fn a_dive_that_never_reaches_the_depth_times_out_and_winds_down() {
        let mut p = params();
        p.timeouts.dive_s = 10.0;
        p.depth_m = Some(50.0);
        let mut b = Bench::new(p, Script::default());
        b.hear(heartbeat(false, mode::MANUAL));
        b.until_phase("dive", 100.0);
        // The vehicle stops sinking at 3 m.
        let e = loop {
            b.period(true);
            b.pos[2] = b.pos[2].min(3.0);
            if b.sup.is_done() {
                break b.ending();
            }
            // The disarm is answered, which ends the wind-down.
            assert!(b.wall_s < 200.0);
        };
        match &e {
            Ending::Aborted(AbortReason::Dive { error }) => {
                assert!(error.contains("did not reach 50 m within 10 s"), "{error}")
            }
            e => panic!("{e:?}"),
        }
        assert_eq!(e.exit_code(true), 2);
        assert_wound_down(&b, true);
    }

    #[test]
    fn an_odometry_gap_gets_neutral_within_a_period_and_a_fresh_funnel_after() {
        let mut b = Bench::new(params(), Script::default());
        b.reach_flight();
        for _ in 0..40 {
            b.period(true);
        }
        let resets = b.sup.metrics().unwrap().funnel_resets;
        // Odometry stops; ATTITUDE and HEARTBEAT go on. Ticks every 50 ms.
        let lost_at = b.wall_s;
        let mut neutral_at = None;
        for _ in 0..30 {
            let out = b.period(false);
            assert!(
                !out.iter()
                    .any(|c| matches!(c, Command::Setpoint(d) if !d.is_neutral()))
            );
            if neutral_at.is_none() && out.contains(&Command::KeepAlive(Some(AxisDemand::NEUTRAL)))
            {
                neutral_at = Some(b.wall_s);
            }
        }
        let after = neutral_at.expect("neutral during the gap") - lost_at;
        // The vehicle-time watchdog (0.5 s) fires first here, within one 50 ms period.
        assert!(after > 0.5 && after <= 0.5 + 0.05 + 1e-9, "{after}");
        assert!(b.said("no LOCAL_POSITION_NED for"));
        assert_eq!(b.sup.metrics().unwrap().odometry_losses, 1);
        // Back: the keep-alive stops, a fresh funnel, the controller's setpoints again.
        let out = b.period(true);
        assert!(out.contains(&Command::KeepAlive(None)), "{out:?}");
        assert!(out.iter().any(|c| matches!(c, Command::Setpoint(_))));
        assert!(b.sup.metrics().unwrap().funnel_resets > resets);
        assert!(b.said("odometry is back"));
    }

    #[test]
    fn the_wall_clock_odometry_watchdog_fires_when_the_vehicle_clock_stops_too() {
        let mut b = Bench::new(params(), Script::default());
        b.reach_flight();
        b.period(true);
        // A dead link: nothing at all, only ticks of the wall clock.
        let start = b.wall_s;
        let mut at = None;
        while b.wall_s - start < 2.0 {
            b.wall_s += 0.1;
            if b.tick()
                .contains(&Command::KeepAlive(Some(AxisDemand::NEUTRAL)))
            {
                at.get_or_insert(b.wall_s - start);
            }
        }
        let at = at.expect("neutral on a dead link");
        assert!(at > 0.8 && at <= 0.9 + 1e-9, "{at}");
        assert!(!b.sup.is_done());
    }

    /// Into flight, then the link drops long enough for the vehicle's failsafe (no
    /// odometry, then a disarmed HEARTBEAT).
    fn failsafe_disarm(p: SupervisorParams) -> Bench {
        let mut b = Bench::new(p, Script::default());
        b.reach_flight();
        for _ in 0..20 {
            b.period(true);
        }
        for _ in 0..20 {
            b.period(false);
        }
        b.armed = false;
        b.hear(heartbeat(false, mode::ALT_HOLD));
        b
    }

    #[test]
    fn a_failsafe_disarm_across_a_gap_aborts_by_default() {
        let mut b = failsafe_disarm(params());
        let e = b.ending();
        assert!(
            matches!(
                &e,
                Ending::Aborted(AbortReason::FailsafeDisarm {
                    resumes: 0,
                    resume_error: None,
                    ..
                })
            ),
            "{e:?}"
        );
        assert!(
            e.reason()
                .unwrap()
                .ends_with("after_failsafe_disarm = abort")
        );
        // Disarmed already: neutral, no disarm request, no re-arm.
        assert_wound_down(&b, false);
        let arms_before = b.requests(is_arm);
        b.period(true);
        assert_eq!(b.requests(is_arm), arms_before);
    }

    #[test]
    fn a_failsafe_disarm_resumes_when_configured_and_only_so_often() {
        let mut p = params();
        p.failsafe.after_failsafe_disarm = AfterFailsafeDisarm::Resume;
        p.failsafe.max_resumes = 1;
        let mut b = failsafe_disarm(p);
        assert!(!b.sup.is_done());
        b.until_phase("fly", 100.0);
        assert_eq!(b.requests(is_arm), 2, "re-armed once");
        assert!(b.said("resuming the mission"));
        assert!(b.pos[2] >= 1.95, "back at depth");
        for _ in 0..5 {
            b.period(true);
        }
        assert_eq!(b.sup.metrics().unwrap().failsafe_resumes, 1);
        // Its failsafe text, on a link that keeps dropping: the second time, abort.
        b.hear(text("Lost manual control"));
        b.armed = false;
        b.hear(heartbeat(false, mode::ALT_HOLD));
        let e = b.ending();
        assert!(
            matches!(&e, Ending::Aborted(AbortReason::FailsafeDisarm { resumes: 1, failsafe_text: Some(t), .. }) if t == "Lost manual control"),
            "{e:?}"
        );
        assert!(e.reason().unwrap().contains("already resumed 1 times"));
    }

    #[test]
    fn a_disarm_on_a_healthy_link_is_the_pilots_and_aborts() {
        let mut b = Bench::new(params(), Script::default());
        b.reach_flight();
        for _ in 0..30 {
            b.period(true);
        }
        b.hear(text("Disarming motors"));
        b.armed = false;
        b.hear(heartbeat(false, mode::ALT_HOLD));
        let e = b.ending();
        assert_eq!(
            e,
            Ending::Aborted(AbortReason::Disarmed {
                last_text: Some("Disarming motors".into())
            })
        );
        assert_wound_down(&b, false);
    }

    /// Cockpit's joystick through BlueOS's router: system 255, MAV_COMP_ID_UDP_BRIDGE.
    const PILOT: (u8, u8) = (255, 240);

    fn sticks(x: i16) -> MavMessage {
        MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            target: 1,
            x,
            z: 500,
            ..Default::default()
        })
    }

    fn command_to(target: (u8, u8), command: MavCmd, param1: f32) -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: target.0,
            target_component: target.1,
            command,
            param1,
            ..Default::default()
        })
    }

    /// The answer to a request, if `out` has one.
    fn answer_of(out: &[Command]) -> Option<MavResult> {
        out.iter().find_map(|c| match c {
            Command::Answer { result, .. } => Some(*result),
            _ => None,
        })
    }

    fn setpoints(out: &[Command]) -> usize {
        out.iter()
            .filter(|c| matches!(c, Command::Setpoint(_)))
            .count()
    }

    #[test]
    fn another_gcss_pilot_input_silences_at_once_and_resume_waits_for_quiet() {
        let mut b = Bench::new(params(), Script::default());
        let us = b.sup.params.own_ids;
        b.reach_flight();
        for _ in 0..20 {
            b.period(true);
        }
        let flown_before = b.sup.metrics().unwrap().steps;
        // Our own echo is not a takeover.
        assert_eq!(b.other(us.0, us.1, &sticks(300)), vec![]);
        let out = b.other(PILOT.0, PILOT.1, &sticks(300));
        assert!(out.contains(&Command::Silence(true)), "{out:?}");
        assert!(out.contains(&Command::KeepAlive(None)), "{out:?}");
        assert!(
            out.iter().any(
                |c| matches!(c, Command::StatusText { text, .. } if text.contains("takeover"))
            ),
            "{out:?}"
        );
        assert_eq!(setpoints(&out), 0);
        assert_eq!(b.sup.phase_name(), "paused");
        // The pilot flies for 2 s: not one setpoint of ours, nothing recorded.
        for _ in 0..40 {
            let mut out = b.period(true);
            out.extend(b.other(PILOT.0, PILOT.1, &sticks(200)));
            assert_eq!(setpoints(&out), 0, "{out:?}");
            assert!(!out.iter().any(|c| matches!(c, Command::KeepAlive(Some(_)))));
        }
        assert_eq!(b.sup.metrics().unwrap().steps, flown_before);
        // Too soon: refused, and it says why.
        let resume = command_to(us, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0);
        let out = b.other(PILOT.0, PILOT.1, &resume);
        assert_eq!(
            answer_of(&out),
            Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
        );
        // Quiet: after hold_after_s neutral holds the vehicle (ArduSub's pilot failsafe).
        let mut held_at = None;
        for i in 0..200 {
            let out = b.period(true);
            if out.contains(&Command::KeepAlive(Some(AxisDemand::NEUTRAL))) {
                assert!(out.contains(&Command::Silence(false)));
                held_at.get_or_insert(i);
            }
            assert_eq!(setpoints(&out), 0);
        }
        let held_at = held_at.expect("neutral hold once the pilot is quiet") as f64 * 0.05;
        assert!((0.9..=1.2).contains(&held_at), "{held_at}");
        // Resume: ALT_HOLD (it is), the depth (it is), fresh funnels, completion.
        let start = command_to(us, MavCmd::MAV_CMD_MISSION_START, 0.0);
        let out = b.other(PILOT.0, PILOT.1, &start);
        assert_eq!(answer_of(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
        let e = b.until_end(true, 300.0);
        assert_eq!(e, Ending::Completed);
        let t = b.sup.takeovers().to_vec();
        assert_eq!(t.len(), 1);
        assert_eq!((t[0].by_sysid, t[0].by_compid), (Some(255), Some(240)));
        let d = t[0].duration_s.unwrap();
        assert!((1.9..=2.1).contains(&d), "{t:?}");
        assert!(t[0].resumed_at_vehicle_s.unwrap() > t[0].at_vehicle_s.unwrap() + 10.0);
        let m = b.sup.metrics().unwrap();
        assert_eq!(m.takeovers, 1);
        assert!(
            m.max_error_ratio < 1.0,
            "the funnels held: {}",
            m.max_error_ratio
        );
    }

    #[test]
    fn a_mode_changed_by_someone_else_is_a_takeover_and_resume_restores_alt_hold() {
        let mut b = Bench::new(params(), Script::default());
        let us = b.sup.params.own_ids;
        b.reach_flight();
        for _ in 0..10 {
            b.period(true);
        }
        b.mode = mode::MANUAL;
        let out = b.hear(heartbeat(true, mode::MANUAL));
        assert!(out.contains(&Command::Silence(true)), "{out:?}");
        assert_eq!(b.sup.phase_name(), "paused");
        for _ in 0..200 {
            assert_eq!(setpoints(&b.period(true)), 0);
        }
        let out = b.other(
            PILOT.0,
            PILOT.1,
            &command_to(us, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0),
        );
        assert_eq!(answer_of(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
        let e = b.until_end(true, 300.0);
        assert_eq!(e, Ending::Completed);
        // ALT_HOLD was asked for again.
        assert!(
            b.requests(|r| matches!(
                r,
                Request::Command {
                    command: MavCmd::MAV_CMD_DO_SET_MODE,
                    ..
                }
            )) >= 2
        );
        let t = &b.sup.takeovers()[0];
        assert!(t.by.contains("mode MANUAL"), "{t:?}");
        assert_eq!(t.by_sysid, None);
    }

    #[test]
    fn pause_resume_and_abort_over_command_long() {
        let mut b = Bench::new(params(), Script::default());
        let us = b.sup.params.own_ids;
        let gcs = (255, 190);
        // Before flying: a pause is refused, a resume denied.
        b.hear(heartbeat(false, b.mode));
        let out = b.other(
            gcs.0,
            gcs.1,
            &command_to(us, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0),
        );
        assert_eq!(
            answer_of(&out),
            Some(MavResult::MAV_RESULT_TEMPORARILY_REJECTED)
        );
        b.until_phase("fly", 200.0);
        for _ in 0..20 {
            b.period(true);
        }
        // Addressed to the vehicle, not to us: not ours.
        assert_eq!(
            b.other(
                gcs.0,
                gcs.1,
                &command_to((1, 1), MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0)
            ),
            vec![]
        );
        let out = b.other(
            gcs.0,
            gcs.1,
            &command_to(us, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 0.0),
        );
        assert_eq!(answer_of(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
        assert!(out.contains(&Command::KeepAlive(Some(AxisDemand::NEUTRAL))));
        let steps = b.sup.metrics().unwrap().steps;
        for _ in 0..40 {
            assert_eq!(setpoints(&b.period(true)), 0);
        }
        assert_eq!(b.sup.metrics().unwrap().steps, steps);
        // An operator's pause needs no quiet: resumed at once.
        let out = b.other(
            gcs.0,
            gcs.1,
            &command_to(us, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 1.0),
        );
        assert_eq!(answer_of(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
        b.until_phase("fly", 10.0);
        for _ in 0..20 {
            b.period(true);
        }
        assert!(b.sup.metrics().unwrap().steps > steps + 10);
        let out = b.other(
            gcs.0,
            gcs.1,
            &command_to(us, MavCmd::MAV_CMD_DO_PAUSE_CONTINUE, 7.0),
        );
        assert_eq!(answer_of(&out), Some(MavResult::MAV_RESULT_DENIED));
        let out = b.other(
            gcs.0,
            gcs.1,
            &command_to(us, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0.0),
        );
        assert_eq!(answer_of(&out), Some(MavResult::MAV_RESULT_ACCEPTED));
        let e = b.until_end(true, 10.0);
        match &e {
            Ending::Aborted(AbortReason::Operator { by }) => {
                assert!(
                    by.contains("MAV_CMD_COMPONENT_ARM_DISARM from system 255"),
                    "{by}"
                )
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(e.exit_code(true), 2);
        assert_wound_down(&b, true);
        let p = &b.sup.pauses;
        assert_eq!(p.len(), 1);
        assert!(p[0].resumed_at_vehicle_s.unwrap() >= p[0].at_vehicle_s.unwrap() + 1.9);
    }

    #[test]
    fn ctrl_c_in_flight_sends_neutral_and_disarms() {
        let mut b = Bench::new(params(), Script::default());
        b.reach_flight();
        for _ in 0..10 {
            b.period(true);
        }
        b.operator(OperatorRequest::Interrupt);
        let e = b.until_end(true, 5.0);
        assert_eq!(e, Ending::Interrupted);
        assert_eq!(e.exit_code(true), 130);
        assert_wound_down(&b, true);
        assert!(!b.armed, "the scripted vehicle was disarmed");
    }

    #[test]
    fn ctrl_c_before_arming_ends_without_touching_the_vehicle() {
        let mut b = Bench::new(params(), Script::default());
        b.hear(heartbeat(false, mode::MANUAL));
        b.until_phase("dead-band", 10.0);
        let out = b.operator(OperatorRequest::Interrupt);
        assert_eq!(out.last(), Some(&Command::End(Ending::Interrupted)));
        assert!(
            !out.iter()
                .any(|c| matches!(c, Command::Request { .. } | Command::Setpoint(_)))
        );
    }

    #[test]
    fn a_panic_in_the_control_step_winds_down() {
        let mut b = Bench::new(params(), Script::default());
        b.reach_flight();
        for _ in 0..10 {
            b.period(true);
        }
        b.sup.fail_next_step();
        let e = b.until_end(true, 5.0);
        match &e {
            Ending::Aborted(AbortReason::Panic { message }) => {
                assert!(message.contains("injected failure"), "{message}")
            }
            e => panic!("{e:?}"),
        }
        assert!(b.said("the control loop panicked"));
        assert_wound_down(&b, true);
    }

    #[test]
    fn a_silent_vehicle_is_a_lost_link_before_and_after_arming() {
        let mut p = params();
        p.timeouts.link_loss_s = 2.0;
        // Before arming: it never started.
        let mut b = Bench::new(p.clone(), Script::default());
        b.hear(heartbeat(false, mode::MANUAL));
        b.until_phase("dead-band", 10.0);
        while !b.sup.is_done() {
            b.wall_s += 0.1;
            b.tick();
            assert!(b.wall_s < 10.0);
        }
        assert_eq!(
            b.ending(),
            Ending::NotStarted(StartFailure::LinkLost { after_s: 2.0 })
        );
        // In flight: aborted, and no disarm is tried over a dead link.
        let mut b = Bench::new(p, Script::default());
        b.reach_flight();
        b.period(true);
        while !b.sup.is_done() {
            b.wall_s += 0.1;
            b.tick();
            assert!(b.wall_s < 1000.0);
        }
        assert_eq!(
            b.ending(),
            Ending::Aborted(AbortReason::LinkLost { after_s: 2.0 })
        );
        assert_wound_down(&b, false);
    }

    #[test]
    fn no_vehicle_within_the_timeout_never_starts() {
        let mut p = params();
        p.timeouts.vehicle_s = 3.0;
        let mut b = Bench::new(p, Script::default());
        while !b.sup.is_done() {
            b.wall_s += 0.1;
            b.tick();
        }
        assert!((b.wall_s - 3.0).abs() < 0.15, "{}", b.wall_s);
        assert!(matches!(
            b.ending(),
            Ending::NotStarted(StartFailure::NoVehicle { waited_s: 3.0, .. })
        ));
        assert!(b.log.iter().all(|c| !matches!(c, Command::Request { .. })));
    }

    #[test]
    fn lockstep_is_joined_only_where_the_emulator_offers_it() {
        // SIM_LOCKSTEP = 1: announced by setting it, then the supervisor's clock is the
        // vehicle's: the dead-band read times out in vehicle time with the wall clock still.
        let mut b = Bench::new(
            params(),
            Script {
                sim_lockstep: Some(1.0),
                ..Default::default()
            },
        );
        b.hear(heartbeat(false, mode::MANUAL));
        assert!(b.sup.in_lockstep());
        assert!(b.log.contains(&Command::Lockstep));
        assert_eq!(
            b.requests(|r| matches!(r, Request::SetParam { name, value, .. } if name == lockstep::PARAM && *value == 1.0)),
            1
        );
        assert!(b.said("lockstep: on"));
        assert_eq!(b.sup.phase_name(), "dead-band");
        let wall = b.wall_s;
        while b.sup.phase_name() == "dead-band" {
            b.t_ms += 100;
            b.hear(b.attitude());
        }
        assert_eq!(
            b.wall_s, wall,
            "no wall time spent on the dead-band read in lockstep"
        );
        // SIM_LOCKSTEP = 0: a free-running emulator is never set into lockstep.
        let mut b = Bench::new(
            params(),
            Script {
                sim_lockstep: Some(0.0),
                ..Default::default()
            },
        );
        b.reach_flight();
        assert!(!b.sup.in_lockstep());
        assert_eq!(b.requests(|r| matches!(r, Request::SetParam { .. })), 0);
        assert!(b.said("lockstep: off: SIM_LOCKSTEP = 0"));
        // --no-lockstep: not even asked.
        let mut p = params();
        p.lockstep = false;
        let mut b = Bench::new(
            p,
            Script {
                sim_lockstep: Some(1.0),
                ..Default::default()
            },
        );
        b.reach_flight();
        assert!(!b.sup.in_lockstep());
        assert_eq!(
            b.requests(|r| matches!(r, Request::ReadParam { name } if name == lockstep::PARAM)),
            0
        );
        let flown = b.sup.finish();
        assert!(flown.lockstep.why.contains("--no-lockstep"));
    }

    #[test]
    fn the_firmwares_own_dead_band_offset_is_not_compensated_twice() {
        let mut p = params();
        p.actuator.params.compensation = Compensation::Auto;
        let mut b = Bench::new(
            p,
            Script {
                dead_band_us: Some(25.0),
                ..Default::default()
            },
        );
        b.reach_flight();
        assert!(b.said("MOT_DZ_PWM = 25 us"));
        let m = b.sup.controller.as_ref().unwrap().actuator();
        let full = ActuatorModel::new(&VehicleParams::default(), true, 0.0);
        assert!(m.compensated_dead_band_us < full.compensated_dead_band_us);
    }

    #[test]
    fn refused_streams_are_a_warning_not_a_failure() {
        let mut b = Bench::new(
            params(),
            Script {
                interval_result: MavResult::MAV_RESULT_UNSUPPORTED,
                ..Default::default()
            },
        );
        b.reach_flight();
        assert!(b.said("flying at the vehicle's own stream rate"));
    }

    #[test]
    fn a_non_finite_estimate_is_not_flown_on() {
        let mut b = Bench::new(params(), Script::default());
        b.reach_flight();
        b.period(true);
        let steps = b.sup.metrics().unwrap().steps;
        b.pos[0] = f64::NAN;
        let out = b.period(true);
        assert!(
            !out.iter()
                .any(|c| matches!(c, Command::Setpoint(_) | Command::Record(_)))
        );
        assert_eq!(b.sup.metrics().unwrap().steps, steps);
    }

    #[test]
    fn the_controllers_verdicts_end_the_flight() {
        // A stall: the vehicle never moves.
        let mut p = params();
        p.watchdog.stall_s = 5.0;
        let mut b = Bench::new(p, Script::default());
        b.reach_flight();
        let e = loop {
            b.period(true);
            b.pos = [0.0, 0.0, 2.0];
            if b.sup.is_done() {
                break b.ending();
            }
            assert!(b.wall_s < 300.0);
        };
        assert!(
            matches!(e, Ending::Aborted(AbortReason::Stalled { .. })),
            "{e:?}"
        );
        assert_wound_down(&b, true);
    }

    #[test]
    fn bad_parameters_and_paths_are_refused_before_anything_starts() {
        let short = Supervisor::new(&[[0.0, 0.0]], &[], params()).unwrap_err();
        assert!(short.to_string().contains("at least 2"), "{short}");
        let mut p = params();
        p.timeouts.arm_s = -1.0;
        let e = Supervisor::new(&[[0.0, 0.0], [1.0, 0.0]], &[], p).unwrap_err();
        assert!(e.to_string().contains("timeouts.arm_s"), "{e}");
    }
}
