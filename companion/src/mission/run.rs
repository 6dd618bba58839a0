//! The control loop where the controller meets the link: connect, wait for the vehicle's
//! position estimate, set ALT_HOLD, arm, optionally dive, then on each LOCAL_POSITION_NED
//! sample step guidance and the prescribed-performance controller on the vehicle's own
//! clock and send the saturated demand. Link failsafes are timed on the wall clock (a dead
//! link stops the vehicle's clock too).

use crate::config::controller::ControllerConfig;
use crate::control::actuator::{
    ActuatorModel, ActuatorParams, Compensation, FIRMWARE_DEAD_BAND_PARAM,
};
use crate::control::ppc::Measurement;
use crate::control::{Controller, Verdict, WatchdogParams};
use crate::link::{
    Endpoint, Link, LinkConfig, LinkError, LinkStats, MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED,
    Setpoint, SetpointKind, mode,
};
use crate::mission::tune::{self, FunnelCheck, TuneInputs};
use crate::output::csvlog::ControlCsv;
use crate::output::progress::Progress;
use crate::tlog::Tlog;
use futures::FutureExt;
use mavlink::dialects::ardupilotmega::MavMessage;
use planner::types::Leg;
use serde::{Deserialize, Serialize};
use std::panic::AssertUnwindSafe;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::time::Instant;
use tracing::{info, warn};

pub use crate::config::dive::Dive;
use crate::config::failsafe::is_failsafe_text;
pub use crate::config::failsafe::{AfterFailsafeDisarm, Failsafe};
pub use crate::config::timeouts::Timeouts;

/// Resumes after failsafe disarms per flight by default (`[failsafe] max_resumes`).
pub const MAX_FAILSAFE_RESUMES: u32 = 3;

/// Everything `fly` needs besides the plan.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub endpoint: Endpoint,
    pub link: LinkConfig,
    pub controller: ControllerConfig,
    pub setpoint: SetpointKind,
    /// Rate requested for LOCAL_POSITION_NED and ATTITUDE (the control rate), Hz.
    pub control_rate_hz: f64,
    /// Dive to this depth (m, positive down) before flying; `None` = fly where it is.
    pub depth_m: Option<f64>,
    pub timeouts: Timeouts,
    /// How the dive to `depth_m` is flown (`[dive]`).
    pub dive: Dive,
    /// What to do after the vehicle's failsafe disarmed it (`[failsafe]`).
    pub failsafe: Failsafe,
    pub out_dir: PathBuf,
    /// Show a progress line (only on a terminal).
    pub progress: bool,
    /// Free water and footprint radius, for "coverage so far" in the progress line.
    pub coverage_water: Option<(geo::Polygon<f64>, f64)>,
    /// Thruster model and compensation.
    pub actuator: ActuatorSetup,
    /// Stall and time-limit watchdogs (vehicle time).
    pub watchdog: WatchdogParams,
    /// Fly the funnels `tune::propose` gives instead of the configured ones.
    pub auto_tune: bool,
    /// Water current speed the funnel check assumes, m/s (the embedded emulator's).
    pub current_mps: f64,
    /// MAVLink 2 signing: sign what we send, accept only validly signed frames.
    pub signing_key: Option<mavedge::SigningKey>,
    /// Take lockstep when the vehicle offers it (`crate::link::lockstep`); off flies against
    /// the wall clock as with a real vehicle, whatever the emulator offers.
    pub lockstep: bool,
}

/// The vehicle model the actuator compensation uses, and how to apply it.
#[derive(Debug, Clone, Default)]
pub struct ActuatorSetup {
    pub params: ActuatorParams,
    pub vehicle: vehicle_emu::model::params::VehicleParams,
}

/// Our signing link id (MAVLink 2 signing: replay protection is per link id, system and
/// component). 0, as MAVProxy's first link.
pub const SIGNING_LINK_ID: u8 = 0;

impl RunOptions {
    pub fn new(endpoint: Endpoint, controller: ControllerConfig, out_dir: PathBuf) -> Self {
        RunOptions {
            endpoint,
            link: LinkConfig::default(),
            controller,
            setpoint: SetpointKind::ManualControl,
            control_rate_hz: 20.0,
            depth_m: None,
            timeouts: Timeouts::default(),
            dive: Dive::default(),
            failsafe: Failsafe::default(),
            out_dir,
            progress: true,
            coverage_water: None,
            actuator: ActuatorSetup::default(),
            watchdog: WatchdogParams::default(),
            auto_tune: false,
            current_mps: 0.0,
            signing_key: None,
            lockstep: true,
        }
    }
}

/// Why a flight was aborted: one variant per cause, so that the wind-down and the exit
/// status are decided on the cause, not on its wording.
#[derive(Debug, Clone, PartialEq)]
pub enum AbortReason {
    /// Nothing from the vehicle for `after_s` (wall clock): the link is gone.
    LinkLost { after_s: f64 },
    /// The vehicle disarmed (pilot, or a vehicle failsafe); its last STATUSTEXT.
    Disarmed { last_text: Option<String> },
    /// The vehicle's failsafe disarmed it across a link gap and the configuration
    /// ([`AfterFailsafeDisarm`]) says abort, or resuming failed or was used up.
    FailsafeDisarm {
        failsafe_text: Option<String>,
        resumes: u32,
        resume_error: Option<String>,
    },
    /// The vehicle left ALT_HOLD: the pilot took over.
    ModeChanged { mode: String },
    /// No progress along the path for `for_s` vehicle seconds.
    Stalled {
        waypoint: usize,
        total: usize,
        for_s: f64,
    },
    /// The mission's time limit (vehicle time) passed.
    TimeLimit { limit_s: f64 },
    /// The wall-clock limit of `--max-time` passed.
    WallTimeLimit { limit_s: f64 },
    /// The dive to the survey depth failed.
    Dive(String),
    /// The path could not be turned into targets.
    Guidance(String),
    /// Sending or receiving failed.
    LinkError(String),
    /// Something inside the control loop panicked; the wind-down still ran.
    Panic(String),
    /// An abort read back from a run's records (`companion report`), in its own words.
    Recorded(String),
}

impl std::fmt::Display for AbortReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            AbortReason::LinkLost { after_s } => {
                write!(f, "nothing from the vehicle for {after_s:.0} s: link lost")
            }
            AbortReason::Disarmed { last_text } => {
                write!(f, "the vehicle disarmed (pilot or vehicle failsafe)")?;
                if let Some(t) = last_text {
                    write!(f, " (last vehicle message: \"{t}\")")?;
                }
                Ok(())
            }
            AbortReason::FailsafeDisarm {
                failsafe_text,
                resumes,
                resume_error,
            } => {
                write!(f, "the vehicle's failsafe disarmed it across a link gap")?;
                if let Some(t) = failsafe_text {
                    write!(f, " (\"{t}\")")?;
                }
                match resume_error {
                    Some(e) => write!(f, "; resuming failed: {e}"),
                    None if *resumes >= MAX_FAILSAFE_RESUMES => {
                        write!(f, "; already resumed {resumes} times")
                    }
                    None => write!(f, "; after_failsafe_disarm = abort"),
                }
            }
            AbortReason::ModeChanged { mode } => {
                write!(
                    f,
                    "the vehicle left ALT_HOLD (now {mode}): the pilot took over"
                )
            }
            AbortReason::Stalled {
                waypoint,
                total,
                for_s,
            } => write!(
                f,
                "stalled at waypoint {waypoint} of {total} (no progress along the path for {for_s:.0} s of vehicle time)"
            ),
            AbortReason::TimeLimit { limit_s } => {
                write!(
                    f,
                    "mission time limit of {limit_s:.0} s (vehicle time) reached"
                )
            }
            AbortReason::WallTimeLimit { limit_s } => {
                write!(f, "mission took longer than {limit_s:.0} s (wall clock)")
            }
            AbortReason::Dive(e) => write!(f, "dive: {e}"),
            AbortReason::Guidance(e) => write!(f, "guidance: {e}"),
            AbortReason::LinkError(e) => write!(f, "link error: {e}"),
            AbortReason::Panic(e) => write!(f, "internal error in the control loop: {e}"),
            AbortReason::Recorded(e) => write!(f, "{e}"),
        }
    }
}

impl AbortReason {
    /// Whether the vehicle can still be told to disarm.
    pub fn link_alive(&self) -> bool {
        !matches!(self, AbortReason::LinkLost { .. })
    }
}

/// Why the mission ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Ending {
    Completed,
    Interrupted,
    Aborted(AbortReason),
}

impl Ending {
    /// The text of an abort's reason, if aborted.
    pub fn reason(&self) -> Option<String> {
        match self {
            Ending::Aborted(r) => Some(r.to_string()),
            _ => None,
        }
    }
}

/// As `{"kind": "completed"}` or `{"kind": "aborted", "reason": "stalled at …"}`.
impl Serialize for Ending {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut m = s.serialize_map(None)?;
        match self {
            Ending::Completed => m.serialize_entry("kind", "completed")?,
            Ending::Interrupted => m.serialize_entry("kind", "interrupted")?,
            Ending::Aborted(r) => {
                m.serialize_entry("kind", "aborted")?;
                m.serialize_entry("reason", &r.to_string())?;
            }
        }
        m.end()
    }
}

/// Reads what `Serialize` wrote (report.json's `ending`); an abort's reason comes back in
/// its own words ([`AbortReason::Recorded`]).
impl<'de> Deserialize<'de> for Ending {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(tag = "kind", rename_all = "lowercase")]
        enum Recorded {
            Completed,
            Interrupted,
            Aborted { reason: String },
        }
        Ok(match Recorded::deserialize(d)? {
            Recorded::Completed => Ending::Completed,
            Recorded::Interrupted => Ending::Interrupted,
            Recorded::Aborted { reason } => Ending::Aborted(AbortReason::Recorded(reason)),
        })
    }
}

pub use crate::control::FlightMetrics;

/// The result of `fly`: how it ended, what was measured, link counters.
#[derive(Debug, Clone)]
pub struct FlightOutcome {
    pub ending: Ending,
    /// Condition (10) as checked before flying.
    pub funnel: Option<FunnelCheck>,
    /// The controller parameters flown (the proposal, with auto-tune).
    pub controller: ControllerConfig,
    pub metrics: FlightMetrics,
    pub link: LinkStats,
    pub statustexts: Vec<crate::link::StatusText>,
    pub tlog_path: PathBuf,
    pub csv_path: PathBuf,
}

/// Errors before the mission could start; the message says what to check.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("cannot write {path}: {source}")]
    Output {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{0}")]
    Vehicle(String),
    #[error("invalid plan: {0}")]
    Plan(String),
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// Sends neutral setpoints a few times (one may be lost) without waiting for anything.
async fn send_neutral(link: &mut Link, kind: SetpointKind) {
    for _ in 0..3 {
        let _ = link.send_setpoint(Setpoint::NEUTRAL, kind).await;
    }
}

/// Waits for the first LOCAL_POSITION_NED and ATTITUDE, then measures the odometry rate
/// over about two seconds of vehicle time.
async fn wait_position(link: &mut Link, opts: &RunOptions) -> Result<Option<f64>, RunError> {
    let start = Instant::now();
    let timeout = Duration::from_secs_f64(opts.timeouts.position_s);
    let mut announced = false;
    while link.vehicle.odometry.is_none() || link.vehicle.yaw_rad.is_none() {
        if start.elapsed() > timeout {
            let what = if link.vehicle.odometry.is_none() {
                "LOCAL_POSITION_NED (the vehicle has no position estimate: ArduSub needs a \
                 positioning system such as a DVL or USBL; SITL sends it about 41 s after boot)"
            } else {
                "ATTITUDE"
            };
            return Err(RunError::Vehicle(format!(
                "no {what} within {:.0} s; refusing to start",
                opts.timeouts.position_s
            )));
        }
        if !announced && start.elapsed() > Duration::from_secs(2) {
            info!(
                "waiting for the vehicle's position estimate (LOCAL_POSITION_NED), up to {:.0} s",
                opts.timeouts.position_s
            );
            announced = true;
        }
        check_heartbeat(link, opts)?;
        link.recv(Duration::from_millis(200)).await?;
    }
    // Measured rate over vehicle time.
    let n0 = link.vehicle.odometry_count;
    let t0 = link.vehicle.odometry.unwrap().time_boot_ms;
    let wall0 = Instant::now();
    loop {
        let t = link.vehicle.odometry.unwrap().time_boot_ms;
        let dt_s = (t.wrapping_sub(t0)) as f64 / 1000.0;
        if dt_s >= opts.timeouts.rate_window_s || wall0.elapsed() > Duration::from_secs(5) {
            let n = link.vehicle.odometry_count - n0;
            if dt_s <= 0.0 {
                return Ok(None);
            }
            let hz = n as f64 / dt_s;
            if hz < 0.7 * opts.control_rate_hz {
                warn!(
                    measured_hz = hz,
                    requested_hz = opts.control_rate_hz,
                    "LOCAL_POSITION_NED arrives slower than requested; control runs at the measured rate"
                );
            } else {
                info!(measured_hz = format!("{hz:.1}"), "LOCAL_POSITION_NED rate");
            }
            return Ok(Some(hz));
        }
        check_heartbeat(link, opts)?;
        link.recv(Duration::from_millis(200)).await?;
    }
}

fn check_heartbeat(link: &Link, opts: &RunOptions) -> Result<(), RunError> {
    if let Some(t) = link.vehicle.last_heard
        && t.elapsed().as_secs_f64() > opts.timeouts.link_loss_s
    {
        return Err(RunError::Vehicle(format!(
            "nothing from the vehicle for {:.0} s: link lost",
            opts.timeouts.link_loss_s
        )));
    }
    Ok(())
}

/// Flies `path` (metres, local NED x/y) with guidance + PPC. Writes control.csv and
/// telemetry.tlog into `opts.out_dir`. Start-up failures are errors; once flying, every
/// ending (completed, Ctrl-C, failsafe) is an outcome with what was measured so far.
pub async fn fly(
    path: &[[f64; 2]],
    legs: &[Leg],
    opts: &RunOptions,
    interrupted: Arc<AtomicBool>,
) -> Result<FlightOutcome, RunError> {
    if path.len() < 2 {
        return Err(RunError::Plan(format!(
            "the path has {} waypoint(s); at least 2 are needed",
            path.len()
        )));
    }
    std::fs::create_dir_all(&opts.out_dir).map_err(io_err(&opts.out_dir))?;
    let tlog_path = opts.out_dir.join("telemetry.tlog");
    let csv_path = opts.out_dir.join("control.csv");
    let tlog = Tlog::create(&tlog_path).map_err(io_err(&tlog_path))?;
    let mut csv = ControlCsv::create(&csv_path).map_err(io_err(&csv_path))?;
    let mut link = Link::open(opts.endpoint, opts.link.clone(), Some(tlog)).await?;
    if let Some(key) = &opts.signing_key {
        link.set_signing(mavedge::Signing::new(key.clone(), SIGNING_LINK_ID, true));
    }
    let kind = opts.setpoint;
    // 1. Vehicle, streams, position.
    info!(endpoint = %opts.endpoint, "waiting for the vehicle's HEARTBEAT");
    link.wait_vehicle(Duration::from_secs_f64(opts.timeouts.vehicle_s))
        .await?;
    // The firmware's dead-band offset is read before lockstep starts: a lockstep emulator
    // holds its clock at boot until we announce ourselves, so this wait changes nothing
    // it simulates.
    let actuator = actuator_model(&mut link, &opts.actuator).await?;
    if opts.lockstep {
        crate::link::lockstep::announce(&mut link, kind).await?;
    }
    for id in [MSG_ID_LOCAL_POSITION_NED, MSG_ID_ATTITUDE] {
        match link.set_message_interval(id, opts.control_rate_hz).await {
            Ok(()) => {}
            Err(e @ (LinkError::Refused(_) | LinkError::NoAck { .. })) => {
                warn!("{e}; flying at the vehicle's own stream rate")
            }
            Err(e) => return Err(e.into()),
        }
    }
    let odometry_rate_hz = wait_position(&mut link, opts).await?;

    // Pilot gain: ArduSub reports it at 2 Hz; give it a moment.
    let t = Instant::now();
    while link.vehicle.pilot_gain.is_none()
        && t.elapsed() < Duration::from_secs_f64(opts.timeouts.pilot_gain_s)
    {
        link.recv(Duration::from_millis(100)).await?;
    }
    // Condition (10) on this plan, vehicle and pilot gain; with auto-tune, fly its proposal.
    let u_limit = match kind {
        SetpointKind::ManualControl => link.pilot_gain(),
        SetpointKind::RcOverride => 1.0,
    };
    let inputs = TuneInputs {
        vehicle: opts.actuator.vehicle.clone(),
        tau_reachable: actuator.reachable_tau(u_limit),
        actuator: actuator.clone(),
        control_rate_hz: odometry_rate_hz.unwrap_or(opts.control_rate_hz),
        link_delay_s: 0.0,
        current_mps: opts.current_mps,
        path: path.to_vec(),
    };
    let mut controller = opts.controller.clone();
    let check = if opts.auto_tune {
        let (fp, chk) = tune::propose(&controller, &inputs);
        controller = fp.apply(&controller);
        info!(proposal = ?fp, "auto-tune: flying the proposed funnels");
        chk
    } else {
        tune::evaluate(&controller, &inputs)
    };
    if check.feasible {
        info!(
            margin = format!("{:.2}", check.margin),
            binding = %check.binding,
            "condition (10): the funnels are feasible on this plan"
        );
    } else {
        for f in &check.failures {
            warn!("condition (10) fails: {f}");
        }
        warn!("the funnels may break on this plan; `companion tune` proposes feasible ones");
    }
    let mut ctrl = Controller::new(
        path,
        legs,
        &controller,
        actuator,
        kind,
        opts.watchdog.clone(),
    )
    .map_err(|e| RunError::Plan(format!("guidance: {e}")))?;
    ctrl.metrics.odometry_rate_hz = odometry_rate_hz;

    // 2. ALT_HOLD, arm (neutral input streaming from here on).
    link.set_keepalive(Some(kind));
    link.set_mode(
        mode::ALT_HOLD,
        Duration::from_secs_f64(opts.timeouts.mode_s),
    )
    .await
    .map_err(|e| RunError::Vehicle(format!("cannot set ALT_HOLD: {e}")))?;
    link.arm(Duration::from_secs_f64(opts.timeouts.arm_s))
        .await
        .map_err(|e| RunError::Vehicle(format!("cannot arm: {e}")))?;

    // A panic anywhere in the loop must not skip the wind-down below.
    let ending = match AssertUnwindSafe(control_loop(
        &mut link,
        opts,
        &mut ctrl,
        &interrupted,
        &mut csv,
    ))
    .catch_unwind()
    .await
    {
        Ok(e) => e,
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "panic".into());
            tracing::error!("the control loop panicked: {msg}; neutral setpoints, disarming");
            Ending::Aborted(AbortReason::Panic(msg))
        }
    };

    // 3. Wind down: neutral, disarm (unless the vehicle already is), write everything.
    link.set_keepalive(Some(kind));
    send_neutral(&mut link, kind).await;
    let link_alive = match &ending {
        Ending::Aborted(r) => r.link_alive(),
        _ => true,
    };
    if link.vehicle.armed && link_alive {
        match link.disarm().await {
            Ok(true) => info!("disarmed"),
            Ok(false) => warn!("the vehicle did not acknowledge disarming"),
            Err(e) => warn!("disarming failed: {e}"),
        }
        let _ = link.pump_for(Duration::from_millis(300)).await;
    }
    link.set_keepalive(None);
    link.flush();
    let _ = csv.flush();
    ctrl.metrics.latency.timesync = Some(link.timesync.stats());
    Ok(FlightOutcome {
        ending,
        funnel: Some(check),
        controller,
        metrics: ctrl.metrics,
        link: link.stats(),
        statustexts: link.vehicle.statustexts.clone(),
        tlog_path,
        csv_path,
    })
}

/// The actuator model for this vehicle: in `auto`, what the firmware already compensates
/// (its [`FIRMWARE_DEAD_BAND_PARAM`]) is left out, so the dead band is never compensated
/// twice.
async fn actuator_model(link: &mut Link, setup: &ActuatorSetup) -> Result<ActuatorModel, RunError> {
    let (compensate, offset_us) = match setup.params.compensation {
        Compensation::Off => (false, 0.0),
        Compensation::On => (true, 0.0),
        Compensation::Auto => {
            let v = link
                .read_param(FIRMWARE_DEAD_BAND_PARAM, Duration::from_millis(1500))
                .await?;
            match v {
                Some(us) if us > 0.0 => {
                    info!(
                        "the vehicle offsets the thruster dead band itself ({FIRMWARE_DEAD_BAND_PARAM} = {us} us): \
                         compensating only the rest"
                    );
                    (true, us as f64)
                }
                _ => (true, 0.0),
            }
        }
    };
    let model = ActuatorModel::new(&setup.vehicle, compensate, offset_us);
    if compensate {
        info!(
            dead_band_us = model.compensated_dead_band_us,
            full_force_n = ?model.full_force_n,
            "thruster compensation on: the vehicle's force follows tau"
        );
    } else {
        info!("thruster compensation off: tau is sent as the axis demand");
    }
    Ok(model)
}

async fn dive(link: &mut Link, opts: &RunOptions, depth_m: f64) -> Result<(), String> {
    let kind = opts.setpoint;
    let down = Setpoint {
        heave: opts.dive.heave,
        ..Setpoint::NEUTRAL
    };
    info!(depth_m, "diving");
    link.set_keepalive_setpoint(kind, down);
    let start = Instant::now();
    loop {
        let z = link.vehicle.odometry.map(|o| o.pos_ned_m[2]).unwrap_or(0.0);
        if z >= depth_m - opts.dive.depth_tolerance_m {
            break;
        }
        if start.elapsed().as_secs_f64() > opts.timeouts.dive_s {
            link.set_keepalive(Some(kind));
            return Err(format!(
                "did not reach {depth_m} m within {:.0} s (at {z:.2} m)",
                opts.timeouts.dive_s
            ));
        }
        if !link.vehicle.armed {
            return Err("the vehicle disarmed during the dive".into());
        }
        link.recv(Duration::from_millis(100))
            .await
            .map_err(|e| e.to_string())?;
    }
    link.set_keepalive(Some(kind));
    // Let ALT_HOLD capture the depth.
    let _ = link
        .pump_for(Duration::from_secs_f64(opts.dive.settle_s))
        .await;
    info!(depth_m, "at depth");
    Ok(())
}

/// After a failsafe disarm: neutral input, ALT_HOLD, arm, back to the survey depth.
async fn resume_after_failsafe(link: &mut Link, opts: &RunOptions) -> Result<(), String> {
    let kind = opts.setpoint;
    link.set_keepalive(Some(kind));
    if link.vehicle.custom_mode != Some(mode::ALT_HOLD) {
        link.set_mode(
            mode::ALT_HOLD,
            Duration::from_secs_f64(opts.timeouts.mode_s),
        )
        .await
        .map_err(|e| format!("cannot set ALT_HOLD: {e}"))?;
    }
    link.arm(Duration::from_secs_f64(opts.timeouts.arm_s))
        .await
        .map_err(|e| format!("cannot arm: {e}"))?;
    if let Some(depth) = opts.depth_m {
        dive(link, opts, depth).await?;
    }
    Ok(())
}

/// Checks of the vehicle's state that end a flight, on the wall clock and its heartbeat.
fn vehicle_check(link: &Link, opts: &RunOptions, start_wall: Instant) -> Option<AbortReason> {
    if let Some(t) = link.vehicle.last_heard
        && t.elapsed().as_secs_f64() > opts.timeouts.link_loss_s
    {
        return Some(AbortReason::LinkLost {
            after_s: opts.timeouts.link_loss_s,
        });
    }
    if !link.vehicle.armed {
        return Some(AbortReason::Disarmed {
            last_text: link.vehicle.statustexts.last().map(|s| s.text.clone()),
        });
    }
    if link.vehicle.custom_mode != Some(mode::ALT_HOLD) {
        return Some(AbortReason::ModeChanged {
            mode: link.vehicle.mode_name(),
        });
    }
    if let Some(limit) = opts.timeouts.mission_s
        && start_wall.elapsed().as_secs_f64() > limit
    {
        return Some(AbortReason::WallTimeLimit { limit_s: limit });
    }
    None
}

async fn control_loop(
    link: &mut Link,
    opts: &RunOptions,
    ctrl: &mut Controller,
    interrupted: &AtomicBool,
    csv: &mut ControlCsv,
) -> Ending {
    let kind = opts.setpoint;
    if let Some(depth) = opts.depth_m
        && let Err(e) = dive(link, opts, depth).await
    {
        return Ending::Aborted(AbortReason::Dive(e));
    }
    let mut progress = Progress::new(opts.progress);
    let start_wall = Instant::now();
    let mut last_ms: Option<u32> = None;
    let mut odometry_lost = false;
    // Failsafe-disarm detection (see `AfterFailsafeDisarm`): odometry was lost since the
    // last HEARTBEAT that showed the vehicle armed; the vehicle's failsafe STATUSTEXT and
    // the armed HEARTBEATs seen since it.
    let mut gap_since_armed = false;
    let mut failsafe_text: Option<(String, u32)> = None;
    let mut resumes = 0u32;
    let mut fresh_funnel = false;
    let sysid = link.vehicle.sysid.map(|s| s as u32);
    // From here on our own setpoints feed the vehicle: one per odometry sample.
    link.set_keepalive(None);

    let ending = loop {
        if interrupted.load(Ordering::SeqCst) {
            break Ending::Interrupted;
        }
        if let Some(r) = vehicle_check(link, opts, start_wall) {
            if matches!(r, AbortReason::Disarmed { .. })
                && (gap_since_armed || failsafe_text.is_some())
            {
                let failsafe_text = failsafe_text.take().map(|(t, _)| t);
                warn!(
                    ?failsafe_text,
                    policy = ?opts.failsafe.after_failsafe_disarm,
                    "the vehicle's failsafe disarmed it across a link gap"
                );
                if opts.failsafe.after_failsafe_disarm == AfterFailsafeDisarm::Abort
                    || resumes >= opts.failsafe.max_resumes
                {
                    break Ending::Aborted(AbortReason::FailsafeDisarm {
                        failsafe_text,
                        resumes,
                        resume_error: None,
                    });
                }
                match resume_after_failsafe(link, opts).await {
                    Ok(()) => {
                        resumes += 1;
                        ctrl.metrics.failsafe_resumes = resumes;
                        info!(resumes, "re-armed in ALT_HOLD: resuming the mission");
                        gap_since_armed = false;
                        odometry_lost = false;
                        last_ms = None;
                        fresh_funnel = true;
                        link.set_keepalive(None);
                        continue;
                    }
                    Err(e) => {
                        break Ending::Aborted(AbortReason::FailsafeDisarm {
                            failsafe_text,
                            resumes,
                            resume_error: Some(e),
                        });
                    }
                }
            }
            break Ending::Aborted(r);
        }
        let odo_age = link
            .vehicle
            .last_odometry
            .map(|t| t.elapsed().as_secs_f64())
            .unwrap_or(f64::INFINITY);
        // In lockstep a slow step of ours only slows the vehicle's clock: not a loss.
        if odo_age > opts.timeouts.odometry_loss_s && !odometry_lost && !link.in_lockstep() {
            warn!(
                "no LOCAL_POSITION_NED for {:.1} s: neutral setpoints, waiting",
                odo_age
            );
            odometry_lost = true;
            gap_since_armed = true;
            ctrl.metrics.odometry_losses += 1;
            link.set_keepalive(Some(kind));
        }

        // The same on the vehicle's clock (other messages still tick it): at a high
        // speed-up the wall-clock second is many vehicle seconds, more than ArduSub's 3 s
        // pilot-input timeout.
        if !odometry_lost
            && let (Some(now), Some(last)) = (link.vehicle.time_boot_ms, last_ms)
            && now.saturating_sub(last) > 500
        {
            warn!(
                "no LOCAL_POSITION_NED for {:.1} s of vehicle time: neutral setpoints, waiting",
                (now - last) as f64 / 1000.0
            );
            odometry_lost = true;
            gap_since_armed = true;
            ctrl.metrics.odometry_losses += 1;
            link.set_keepalive(Some(kind));
        }
        let msg = match link.recv(Duration::from_millis(100)).await {
            Ok(Some((h, msg))) => (h, msg),
            Ok(None) => continue,
            Err(e) => break Ending::Aborted(AbortReason::LinkError(e.to_string())),
        };
        if Some(msg.0.system_id) != sysid {
            continue;
        }
        let p = match msg {
            (_, MavMessage::LOCAL_POSITION_NED(p)) => p,
            (_, MavMessage::HEARTBEAT(_)) => {
                if link.vehicle.armed && !odometry_lost {
                    gap_since_armed = false;
                    // ArduSub disarms in the step that sends its failsafe text: two armed
                    // HEARTBEATs after it, the failsafe did not disarm.
                    if let Some((_, n)) = &mut failsafe_text {
                        *n += 1;
                        if *n >= 2 {
                            failsafe_text = None;
                        }
                    }
                }
                continue;
            }
            (_, MavMessage::STATUSTEXT(_)) => {
                if let Some(t) = link.vehicle.statustexts.last()
                    && is_failsafe_text(&t.text)
                {
                    failsafe_text = Some((t.text.clone(), 0));
                }
                continue;
            }
            _ => continue,
        };
        if last_ms.is_some_and(|l| p.time_boot_ms <= l) {
            continue; // duplicate or out of order
        }
        last_ms = Some(p.time_boot_ms);
        let t_s = p.time_boot_ms as f64 / 1000.0;
        if odometry_lost || fresh_funnel {
            if odometry_lost {
                info!("odometry is back");
            }
            odometry_lost = false;
            fresh_funnel = false;
            link.set_keepalive(None);
            // The error may have left the funnel meanwhile: start a fresh one.
            ctrl.reset_funnel(t_s);
        }
        let meas = Measurement {
            t_s,
            pos_ned_m: [p.x as f64, p.y as f64],
            vel_ned_mps: [p.vx as f64, p.vy as f64],
            yaw_rad: link.vehicle.yaw_rad.unwrap_or(0.0),
        };
        let gain = link.pilot_gain();
        // The measured round trip is the loop's dead time, except in lockstep, where each
        // setpoint acts at its sample's own instant.
        ctrl.set_measured_rtt(link.timesync.rtt_s().filter(|_| !link.in_lockstep()));
        let (out, gain_changed) = ctrl.step(p.time_boot_ms, &meas, p.z as f64, gain);
        if gain_changed {
            let eff = ctrl.tau_max_effective();
            warn!(
                "tau_max {:?} cannot be reached through {kind:?} at the vehicle's pilot gain {gain}: \
                 the law saturates at {eff:.3?} (raise the gain, JS_GAIN_DEFAULT, or use --setpoint rc-override)",
                opts.controller.ppc.tau_max
            );
        }
        match out.verdict {
            Verdict::Fly => {}
            Verdict::Completed => break Ending::Completed,
            Verdict::Stalled {
                waypoint,
                total,
                for_s,
            } => {
                break Ending::Aborted(AbortReason::Stalled {
                    waypoint,
                    total,
                    for_s,
                });
            }
            Verdict::TimeLimit { limit_s } => {
                break Ending::Aborted(AbortReason::TimeLimit { limit_s });
            }
        }
        if let Err(e) = link.send_setpoint(out.setpoint, kind).await {
            break Ending::Aborted(AbortReason::LinkError(e.to_string()));
        }
        if let Some(rec) = &out.record
            && let Err(e) = csv.write(rec)
        {
            warn!("writing control.csv failed: {e}");
        }
        let m = &ctrl.metrics;
        let snapshot = crate::output::progress::Snapshot {
            t_s: m.mission_time_s,
            waypoint: m.waypoints_done,
            waypoints: m.waypoints_total,
            error_ratio: out.error_ratio,
            max_error_ratio: m.max_error_ratio,
            trajectory: &m.trajectory,
        };
        progress.tick(&snapshot, opts.coverage_water.as_ref());
    };
    progress.finish();
    let m = &ctrl.metrics;
    match &ending {
        Ending::Completed => info!(
            mission_time_s = format!("{:.1}", m.mission_time_s),
            "mission completed"
        ),
        Ending::Interrupted => warn!("interrupted: neutral setpoints, disarming"),
        Ending::Aborted(r) => warn!("mission aborted: {r}"),
    }
    ending
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testkit::{self, FakeVehicleConfig};

    async fn options(dir: &Path) -> (RunOptions, std::net::SocketAddr) {
        // Reserve a port for our udpin endpoint.
        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let mut o = RunOptions::new(
            Endpoint::udpin(addr),
            ControllerConfig::default(),
            dir.to_path_buf(),
        );
        o.progress = false;
        // The fake vehicle has no parameters: do not wait for MOT_DZ_PWM.
        o.actuator.params.compensation = crate::control::actuator::Compensation::On;
        o.timeouts.position_s = 10.0;
        o.timeouts.arm_s = 10.0;
        o.timeouts.mission_s = Some(60.0);
        (o, addr)
    }

    /// Flies `path` with no sweep legs and no Ctrl-C.
    async fn fly_path(path: &[[f64; 2]], opts: &RunOptions) -> Result<FlightOutcome, RunError> {
        fly(path, &[], opts, Arc::new(AtomicBool::new(false))).await
    }

    /// The flight completed and the vehicle's failsafe never had to disarm it.
    fn assert_completed_without_failsafe(out: &FlightOutcome, log: &testkit::FakeVehicleLog) {
        assert_eq!(out.ending, Ending::Completed, "{:?}", out.ending);
        assert!(
            log.disarmed_by_failsafe.is_none(),
            "{:?}",
            log.disarmed_by_failsafe
        );
    }

    #[test]
    fn a_failsafe_disarm_aborts_by_default_and_reads_ardusubs_texts() {
        assert!(is_failsafe_text("Lost manual control"));
        assert!(is_failsafe_text("MYGCS: 255, heartbeat lost"));
        assert!(!is_failsafe_text("GCS Failsafe Cleared"));
        assert!(!is_failsafe_text("Disarming motors"));
        let r = AbortReason::FailsafeDisarm {
            failsafe_text: Some("Lost manual control".into()),
            resumes: 0,
            resume_error: None,
        };
        assert!(r.link_alive());
        assert_eq!(
            r.to_string(),
            "the vehicle's failsafe disarmed it across a link gap (\"Lost manual control\"); after_failsafe_disarm = abort"
        );
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn flies_a_short_path_against_an_ardusub_like_vehicle() {
        let dir = tempfile::tempdir().unwrap();
        let (opts, addr) = options(dir.path()).await;
        let v = testkit::spawn(
            FakeVehicleConfig {
                speedup: 20.0,
                position_after_s: 4.0,
                arm_after_s: 15.0,
                ..Default::default()
            },
            addr,
        )
        .await;
        let path = [[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]];
        let out = fly_path(&path, &opts).await.unwrap();
        v.stop.store(true, Ordering::SeqCst);
        let log = v.handle.await.unwrap();
        assert_completed_without_failsafe(&out, &log);
        assert!(log.arm_refusals >= 1, "arming was retried after a refusal");
        assert!(out.metrics.steps > 20);
        // The vehicle received at most τ_max (1500 + 400·τ µs) despite the 0.5 pilot gain,
        // and something close to it (the scaling is not off by the gain).
        let tau_max = opts.controller.ppc.tau_max;
        for (i, limit) in tau_max.iter().enumerate() {
            assert!(out.metrics.max_abs_tau[i] <= limit + 1e-9);
            assert!(log.max_abs_channel_offset_us[i] <= 400.0 * limit + 0.5);
        }
        assert!(log.max_abs_channel_offset_us[0] > 0.5 * 400.0 * out.metrics.max_abs_tau[0]);
        // Odometry was requested at 20 Hz and measured.
        assert!(
            out.metrics.odometry_rate_hz.unwrap() > 14.0,
            "{:?}",
            out.metrics.odometry_rate_hz
        );
        // Logs.
        let csv = std::fs::read_to_string(&out.csv_path).unwrap();
        assert_eq!(csv.lines().count() as u64, out.metrics.steps + 1);
        let frames = crate::tlog::read_frames(&std::fs::read(&out.tlog_path).unwrap()).unwrap();
        assert!(
            frames.len() as u64 >= out.link.traffic.messages_in + out.link.traffic.messages_out - 5
        );
        assert!(log.gcs_heartbeats >= 3);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn refuses_to_start_when_no_vehicle_answers() {
        let dir = tempfile::tempdir().unwrap();
        let (mut opts, _addr) = options(dir.path()).await;
        opts.timeouts.vehicle_s = 0.5;
        let err = fly_path(&[[0.0, 0.0], [1.0, 0.0]], &opts)
            .await
            .unwrap_err();
        let msg = err.to_string();
        assert!(msg.contains("no vehicle HEARTBEAT"), "{msg}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn refuses_to_start_without_a_position_estimate() {
        let dir = tempfile::tempdir().unwrap();
        let (mut opts, addr) = options(dir.path()).await;
        opts.timeouts.position_s = 1.0;
        let v = testkit::spawn(
            FakeVehicleConfig {
                speedup: 1.0,
                position_after_s: 1e9,
                ..Default::default()
            },
            addr,
        )
        .await;
        let err = fly_path(&[[0.0, 0.0], [1.0, 0.0]], &opts)
            .await
            .unwrap_err();
        v.stop.store(true, Ordering::SeqCst);
        assert!(err.to_string().contains("LOCAL_POSITION_NED"), "{err}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn aborts_when_the_vehicle_goes_silent() {
        let dir = tempfile::tempdir().unwrap();
        let (mut opts, addr) = options(dir.path()).await;
        opts.timeouts.link_loss_s = 1.0;
        let v = testkit::spawn(
            FakeVehicleConfig {
                speedup: 10.0,
                position_after_s: 1.0,
                arm_after_s: 0.0,
                die_after_s: Some(12.0),
                ..Default::default()
            },
            addr,
        )
        .await;
        let path = [[0.0, 0.0], [30.0, 0.0]];
        let t = Instant::now();
        let out = fly_path(&path, &opts).await.unwrap();
        v.stop.store(true, Ordering::SeqCst);
        match &out.ending {
            Ending::Aborted(r) => assert!(matches!(r, AbortReason::LinkLost { .. }), "{r}"),
            other => panic!("expected an abort, got {other:?}"),
        }
        assert!(t.elapsed() < Duration::from_secs(10));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn waits_with_neutral_setpoints_through_an_odometry_gap() {
        let dir = tempfile::tempdir().unwrap();
        let (opts, addr) = options(dir.path()).await;
        // 2 s of wall time without odometry (at speed-up 2), heartbeats continuing: longer
        // than the 1 s odometry failsafe, shorter than ArduSub's 3 s pilot-input timeout in
        // vehicle time only because neutral input keeps flowing.
        let v = testkit::spawn(
            FakeVehicleConfig {
                speedup: 2.0,
                position_after_s: 1.0,
                arm_after_s: 0.0,
                odometry_gap_s: Some((8.0, 12.0)),
                ..Default::default()
            },
            addr,
        )
        .await;
        let out = fly_path(&[[0.0, 0.0], [1.5, 0.0]], &opts).await.unwrap();
        v.stop.store(true, Ordering::SeqCst);
        let log = v.handle.await.unwrap();
        assert_completed_without_failsafe(&out, &log);
        assert!(out.metrics.odometry_losses >= 1);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn ctrl_c_stops_neutral_and_disarms() {
        let dir = tempfile::tempdir().unwrap();
        let (opts, addr) = options(dir.path()).await;
        let v = testkit::spawn(
            FakeVehicleConfig {
                speedup: 10.0,
                position_after_s: 1.0,
                arm_after_s: 0.0,
                ..Default::default()
            },
            addr,
        )
        .await;
        let flag = Arc::new(AtomicBool::new(false));
        let f2 = flag.clone();
        tokio::spawn(async move {
            tokio::time::sleep(Duration::from_secs(2)).await;
            f2.store(true, Ordering::SeqCst);
        });
        let out = fly(&[[0.0, 0.0], [30.0, 0.0]], &[], &opts, flag)
            .await
            .unwrap();
        v.stop.store(true, Ordering::SeqCst);
        v.handle.await.unwrap();
        assert_eq!(out.ending, Ending::Interrupted);
        assert!(out.metrics.steps > 0);
    }
}
