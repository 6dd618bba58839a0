//! The control loop where the controller meets the link: connect, wait for the vehicle's
//! position estimate, set ALT_HOLD, arm, optionally dive, then on each LOCAL_POSITION_NED
//! sample step guidance and the prescribed-performance controller on the vehicle's own
//! clock and send the saturated demand. Link failsafes are timed on the wall clock (a dead
//! link stops the vehicle's clock too).

use crate::csvlog::{ControlCsv, ControlRecord};
use crate::guidance::Guidance;
use crate::link::{
    Endpoint, Link, LinkConfig, LinkError, LinkStats, MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED,
    Setpoint, SetpointKind, encode_setpoint, mode,
};
use crate::params::ControllerConfig;
use crate::ppc::{self, Measurement, PpcState};
use crate::progress::Progress;
use crate::tlog::Tlog;
use mavlink::dialects::ardupilotmega::MavMessage;
use planner::types::Leg;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::time::Instant;
use tracing::{info, warn};

/// Timeouts of the start-up sequence and the link failsafes (wall clock, seconds).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Timeouts {
    /// First vehicle HEARTBEAT.
    pub vehicle_s: f64,
    /// First LOCAL_POSITION_NED: ArduSub SITL sends it only ~41 s after boot, a real
    /// BlueROV2 only with a DVL or acoustic positioning.
    pub position_s: f64,
    /// Arming accepted (ArduSub refuses in its first seconds).
    pub arm_s: f64,
    /// No odometry for this long: neutral setpoints, wait for it to return.
    pub odometry_loss_s: f64,
    /// No vehicle HEARTBEAT for this long: neutral, abort.
    pub heartbeat_loss_s: f64,
    /// Dive: give up reaching the depth after this long.
    pub dive_s: f64,
    /// Whole mission, wall clock; `None` = no limit.
    pub mission_s: Option<f64>,
}

impl Default for Timeouts {
    fn default() -> Self {
        Timeouts {
            vehicle_s: 15.0,
            position_s: 120.0,
            arm_s: 60.0,
            odometry_loss_s: 1.0,
            heartbeat_loss_s: 5.0,
            dive_s: 120.0,
            mission_s: None,
        }
    }
}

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
    pub out_dir: PathBuf,
    /// Show a progress line (only on a terminal).
    pub progress: bool,
    /// Free water and footprint radius, for "coverage so far" in the progress line.
    pub coverage_water: Option<(geo::Polygon<f64>, f64)>,
}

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
            out_dir,
            progress: true,
            coverage_water: None,
        }
    }
}

/// Why the mission ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case", tag = "kind", content = "reason")]
pub enum Ending {
    Completed,
    Interrupted,
    Aborted(String),
}

/// What the loop measured, for report.json.
#[derive(Debug, Clone, Default, Serialize)]
pub struct FlightMetrics {
    pub steps: u64,
    pub mission_time_s: f64,
    pub waypoints_done: usize,
    pub waypoints_total: usize,
    pub max_error_ratio: f64,
    pub max_error_ratio_axis: [f64; 2],
    /// Control steps in which |e| ≥ ρ_p on some axis.
    pub funnel_violations: u64,
    pub velocity_funnel_breaks: u64,
    pub saturated_steps: [u64; 2],
    pub max_abs_tau: [f64; 2],
    pub max_abs_tau_unsaturated: [f64; 2],
    pub clipped_setpoints: u64,
    pub funnel_resets: u64,
    pub distance_travelled_m: f64,
    pub odometry_losses: u64,
    pub odometry_rate_hz: Option<f64>,
    pub pilot_gain: Option<f64>,
    /// τ_max that cannot be reached at the vehicle's pilot gain (MANUAL_CONTROL): [surge, sway].
    pub tau_max_unreachable: [bool; 2],
    /// Flown trajectory (x, y) in local NED, one point per control step.
    #[serde(skip)]
    pub trajectory: Vec<[f64; 2]>,
}

/// The result of `fly`: how it ended, what was measured, link counters.
#[derive(Debug, Clone)]
pub struct FlightOutcome {
    pub ending: Ending,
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
        if dt_s >= 2.0 || wall0.elapsed() > Duration::from_secs(5) {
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
    if let Some(t) = link.vehicle.last_heartbeat
        && t.elapsed().as_secs_f64() > opts.timeouts.heartbeat_loss_s
    {
        return Err(RunError::Vehicle(format!(
            "no vehicle HEARTBEAT for {:.0} s: link lost",
            opts.timeouts.heartbeat_loss_s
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
    let kind = opts.setpoint;
    let ppc_params = &opts.controller.ppc;

    // 1. Vehicle, streams, position.
    info!(endpoint = %opts.endpoint, "waiting for the vehicle's HEARTBEAT");
    link.wait_vehicle(Duration::from_secs_f64(opts.timeouts.vehicle_s))
        .await?;
    crate::lockstep::announce(&mut link, kind).await?;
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
    while link.vehicle.pilot_gain.is_none() && t.elapsed() < Duration::from_secs(2) {
        link.recv(Duration::from_millis(100)).await?;
    }
    let mut metrics = FlightMetrics {
        odometry_rate_hz,
        ..Default::default()
    };
    let gain = link.pilot_gain();
    metrics.pilot_gain = Some(gain);
    if kind == SetpointKind::ManualControl {
        for (axis, name) in [(0, "surge"), (1, "sway")] {
            if ppc_params.tau_max[axis] > gain + 1e-9 {
                metrics.tau_max_unreachable[axis] = true;
                warn!(
                    "tau_max {name} = {} cannot be reached through MANUAL_CONTROL at the vehicle's pilot \
                     gain {gain}: at most {gain} will be applied (raise the gain, JS_GAIN_DEFAULT, or use \
                     --setpoint rc-override)",
                    ppc_params.tau_max[axis]
                );
            }
        }
    }

    // 2. ALT_HOLD, arm (neutral input streaming from here on).
    link.set_keepalive(Some(kind));
    link.set_mode(mode::ALT_HOLD, Duration::from_secs(15))
        .await
        .map_err(|e| RunError::Vehicle(format!("cannot set ALT_HOLD: {e}")))?;
    link.arm(Duration::from_secs_f64(opts.timeouts.arm_s))
        .await
        .map_err(|e| RunError::Vehicle(format!("cannot arm: {e}")))?;

    let ending = control_loop(
        &mut link,
        opts,
        path,
        legs,
        &interrupted,
        &mut csv,
        &mut metrics,
    )
    .await;

    // 3. Wind down: neutral, disarm (unless the vehicle already is), write everything.
    link.set_keepalive(Some(kind));
    send_neutral(&mut link, kind).await;
    let link_alive = !matches!(&ending, Ending::Aborted(r) if r.contains("HEARTBEAT"));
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
    Ok(FlightOutcome {
        ending,
        metrics,
        link: link.stats,
        statustexts: link.vehicle.statustexts.clone(),
        tlog_path,
        csv_path,
    })
}

async fn dive(link: &mut Link, opts: &RunOptions, depth_m: f64) -> Result<(), String> {
    let kind = opts.setpoint;
    let down = Setpoint {
        heave: -0.2,
        ..Setpoint::NEUTRAL
    };
    info!(depth_m, "diving");
    link.set_keepalive_setpoint(kind, down);
    let start = Instant::now();
    loop {
        let z = link.vehicle.odometry.map(|o| o.pos_ned_m[2]).unwrap_or(0.0);
        if z >= depth_m - 0.05 {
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
    let _ = link.pump_for(Duration::from_millis(500)).await;
    info!(depth_m, "at depth");
    Ok(())
}

async fn control_loop(
    link: &mut Link,
    opts: &RunOptions,
    path: &[[f64; 2]],
    legs: &[Leg],
    interrupted: &AtomicBool,
    csv: &mut ControlCsv,
    m: &mut FlightMetrics,
) -> Ending {
    let kind = opts.setpoint;
    let params = &opts.controller.ppc;
    if let Some(depth) = opts.depth_m
        && let Err(e) = dive(link, opts, depth).await
    {
        return Ending::Aborted(format!("dive: {e}"));
    }
    // Guidance adds the approach from wherever the vehicle is to the path's start.
    let mut guidance = match Guidance::new(path, legs, params, &opts.controller.guidance) {
        Ok(g) => g,
        Err(e) => return Ending::Aborted(format!("guidance: {e}")),
    };
    let mut progress = Progress::new(opts.progress);
    let start_wall = Instant::now();
    let mut t0_s: Option<f64> = None;
    let mut last_ms: Option<u32> = None;
    let mut state = PpcState::new(0.0);
    let mut last_pos: Option<[f64; 2]> = None;
    let mut odometry_lost = false;
    let sysid = link.vehicle.sysid.map(|s| s as u32);
    // From here on our own setpoints feed the vehicle: one per odometry sample.
    link.set_keepalive(None);

    let ending = loop {
        if interrupted.load(Ordering::SeqCst) {
            break Ending::Interrupted;
        }
        // Failsafes on the wall clock.
        if let Some(t) = link.vehicle.last_heartbeat
            && t.elapsed().as_secs_f64() > opts.timeouts.heartbeat_loss_s
        {
            break Ending::Aborted(format!(
                "no vehicle HEARTBEAT for {:.0} s: link lost",
                opts.timeouts.heartbeat_loss_s
            ));
        }
        if !link.vehicle.armed {
            let why = link
                .vehicle
                .statustexts
                .last()
                .map(|s| format!(" (last vehicle message: \"{}\")", s.text))
                .unwrap_or_default();
            break Ending::Aborted(format!(
                "the vehicle disarmed (pilot or vehicle failsafe){why}"
            ));
        }
        if link.vehicle.custom_mode != Some(mode::ALT_HOLD) {
            break Ending::Aborted(format!(
                "the vehicle left ALT_HOLD (now {}): the pilot took over",
                link.vehicle.mode_name()
            ));
        }
        if let Some(limit) = opts.timeouts.mission_s
            && start_wall.elapsed().as_secs_f64() > limit
        {
            break Ending::Aborted(format!(
                "mission took longer than {limit:.0} s (wall clock)"
            ));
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
            m.odometry_losses += 1;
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
            m.odometry_losses += 1;
            link.set_keepalive(Some(kind));
        }
        let msg = match link.recv(Duration::from_millis(100)).await {
            Ok(Some((h, msg))) => (h, msg),
            Ok(None) => continue,
            Err(e) => break Ending::Aborted(format!("link error: {e}")),
        };
        let (header, MavMessage::LOCAL_POSITION_NED(p)) = msg else {
            continue;
        };
        if Some(header.system_id) != sysid {
            continue;
        }
        if last_ms.is_some_and(|l| p.time_boot_ms <= l) {
            continue; // duplicate or out of order
        }
        last_ms = Some(p.time_boot_ms);
        let t_s = p.time_boot_ms as f64 / 1000.0;
        if odometry_lost {
            info!("odometry is back");
            odometry_lost = false;
            link.set_keepalive(None);
            // The error may have left the funnel meanwhile: start a fresh one.
            state = state.reinit(t_s);
            guidance.notify_funnel_reset(t_s);
            m.funnel_resets += 1;
        }
        let t_start = *t0_s.get_or_insert_with(|| {
            state = PpcState::new(t_s);
            t_s
        });
        let meas = Measurement {
            t_s,
            pos_ned_m: [p.x as f64, p.y as f64],
            vel_ned_mps: [p.vx as f64, p.vy as f64],
            yaw_rad: link.vehicle.yaw_rad.unwrap_or(0.0),
        };
        let g = guidance.update(&meas);
        m.waypoints_total = g.waypoints_total;
        m.waypoints_done = g.waypoint_index;
        m.mission_time_s = t_s - t_start;
        if g.done {
            m.waypoints_done = g.waypoints_total;
            break Ending::Completed;
        }
        if g.reset_funnel {
            state = state.reinit(t_s);
            m.funnel_resets += 1;
        }
        let (next, out) = ppc::step(&state, params, &meas, &g.target);
        state = next;

        let sp = Setpoint {
            surge: out.tau_sat[0],
            sway: out.tau_sat[1],
            heave: 0.0,
        };
        let gain = link.pilot_gain();
        let (sent_msg, clipped) = encode_setpoint(sp, kind, gain, 0, 0);
        let sent = match sent_msg {
            MavMessage::MANUAL_CONTROL(mc) => [mc.x as i32, mc.y as i32],
            MavMessage::RC_CHANNELS_OVERRIDE(rc) => [rc.chan5_raw as i32, rc.chan6_raw as i32],
            _ => [0, 0],
        };
        match link.send_setpoint(sp, kind).await {
            Ok(c) => m.clipped_setpoints += c as u64,
            Err(e) => break Ending::Aborted(format!("link error: {e}")),
        }
        let _ = clipped;

        // Metrics.
        m.steps += 1;
        let mut ratio = 0.0f64;
        for i in 0..2 {
            let r = out.e_body_m[i].abs() / out.rho_p[i].max(1e-12);
            m.max_error_ratio_axis[i] = m.max_error_ratio_axis[i].max(r);
            ratio = ratio.max(r);
            m.max_abs_tau[i] = m.max_abs_tau[i].max(out.tau_sat[i].abs());
            m.max_abs_tau_unsaturated[i] = m.max_abs_tau_unsaturated[i].max(out.tau[i].abs());
            m.saturated_steps[i] += out.saturated[i] as u64;
        }
        m.max_error_ratio = m.max_error_ratio.max(ratio);
        if out.funnel_broken_p.iter().any(|&b| b) {
            m.funnel_violations += 1;
        }
        if out.funnel_broken_v.iter().any(|&b| b) {
            m.velocity_funnel_breaks += 1;
        }
        if let Some(lp) = last_pos {
            m.distance_travelled_m += (meas.pos_ned_m[0] - lp[0]).hypot(meas.pos_ned_m[1] - lp[1]);
        }
        last_pos = Some(meas.pos_ned_m);
        m.trajectory.push(meas.pos_ned_m);

        let rec = ControlRecord {
            t_s: t_s - t_start,
            time_boot_ms: p.time_boot_ms,
            x_m: meas.pos_ned_m[0],
            y_m: meas.pos_ned_m[1],
            z_m: p.z as f64,
            vx_mps: meas.vel_ned_mps[0],
            vy_mps: meas.vel_ned_mps[1],
            yaw_rad: meas.yaw_rad,
            target_x_m: g.target.pos_ned_m[0],
            target_y_m: g.target.pos_ned_m[1],
            target_vx_mps: g.target.vel_ned_mps[0],
            target_vy_mps: g.target.vel_ned_mps[1],
            waypoint_index: g.waypoint_index,
            funnel_reset: g.reset_funnel,
            t_funnel_s: out.t_rel_s,
            e_m: out.e_body_m,
            rho_p_m: out.rho_p,
            rho_v_mps: out.rho_v,
            xi_p: out.xi_p,
            xi_v: out.xi_v,
            v_d_mps: out.v_d,
            v_mod_mps: out.v_mod,
            tau: out.tau,
            tau_sat: out.tau_sat,
            funnel_broken_p: out.funnel_broken_p,
            sent,
            pilot_gain: gain,
        };
        if let Err(e) = csv.write(&rec) {
            warn!("writing control.csv failed: {e}");
        }
        let snapshot = crate::progress::Snapshot {
            t_s: t_s - t_start,
            waypoint: m.waypoints_done,
            waypoints: m.waypoints_total,
            error_ratio: ratio,
            max_error_ratio: m.max_error_ratio,
            trajectory: &m.trajectory,
        };
        progress.tick(&snapshot, opts.coverage_water.as_ref());
    };
    progress.finish();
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
            Endpoint::UdpIn(addr),
            ControllerConfig::default(),
            dir.to_path_buf(),
        );
        o.progress = false;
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
        assert!(frames.len() as u64 >= out.link.frames_in + out.link.frames_out - 5);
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
        opts.timeouts.heartbeat_loss_s = 1.0;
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
            Ending::Aborted(r) => assert!(r.contains("HEARTBEAT"), "{r}"),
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
