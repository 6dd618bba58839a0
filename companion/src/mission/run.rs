//! The mission over a MAVLink link (a real BlueROV2, ArduSub SITL, our emulator over UDP):
//! the driver of the one mission supervisor (`crate::mission::supervisor`) on a [`Link`].
//!
//! It turns what the link hears into the supervisor's events (every vehicle message, a
//! tick when nothing came for [`TICK`], Ctrl-C, a failed socket) and the supervisor's
//! commands into link calls: a setpoint is sent at once, requests are encoded for the
//! vehicle and sent (the supervisor retries them on its clock), the keep-alive and the
//! lockstep answers are the link's to stream. Logging, the progress line and its coverage
//! estimate go to the recorder thread (`crate::output::recorder`), never in the way of
//! the next sample. The control path's latency, from each odometry sample's arrival
//! (the kernel's receive time) to the setpoint that answers it, is measured here.

use crate::link::{Endpoint, Link, LinkConfig};
use crate::mission::latency::LatencyHistogram;
pub use crate::mission::outcome::RunError;
use crate::mission::outcome::{Ending, FlightOutcome, LogStats, StartFailure};
use crate::mission::supervisor::{
    Command, Event, OperatorRequest, Requester, Supervisor, SupervisorParams, View, log,
};
use crate::output::recorder::{DEFAULT_CAPACITY, ProgressSetup, Recorder};
use crate::tlog::Tlog;
use planner::types::Leg;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, SystemTime};
use tokio::time::Instant;
use tracing::info;

/// Longest wait for a message before the supervisor gets a clock reading: its timers
/// (the 0.8 s odometry watchdog among them) resolve to this.
pub const TICK: Duration = Duration::from_millis(100);

/// Our signing link id (MAVLink 2 signing: replay protection is per link id, system and
/// component). 0, as MAVProxy's first link.
pub const SIGNING_LINK_ID: u8 = 0;

/// Everything `fly` needs besides the plan.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub endpoint: Endpoint,
    pub link: LinkConfig,
    /// The mission supervisor's configuration.
    pub supervisor: SupervisorParams,
    pub out_dir: PathBuf,
    /// Show a progress line (only on a terminal).
    pub progress: bool,
    /// Free water and footprint radius, for "coverage so far" in the progress line.
    pub coverage_water: Option<(geo::Polygon<f64>, f64)>,
    /// MAVLink 2 signing: sign what we send, accept only validly signed frames.
    pub signing_key: Option<mavedge::SigningKey>,
    /// Replanning around what the sonar finds (with `supervisor.replan_sonar_hz`): the
    /// obstacle map and the replanner run here, the replans on a thread of their own
    /// and delivered when ready while the vehicle holds station.
    pub replan: Option<crate::mission::replanning::ReplanSetup>,
}

impl RunOptions {
    pub fn new(endpoint: Endpoint, supervisor: SupervisorParams, out_dir: PathBuf) -> Self {
        RunOptions {
            endpoint,
            link: LinkConfig {
                assumed_pilot_gain: supervisor.assumed_pilot_gain,
                ..LinkConfig::default()
            },
            supervisor,
            out_dir,
            progress: true,
            coverage_water: None,
            signing_key: None,
            replan: None,
        }
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> RunError + '_ {
    move |source| RunError::Output {
        path: path.to_path_buf(),
        source,
    }
}

/// Flies `path` (metres, local NED x/y) over the link of `opts`. Writes control.csv and
/// telemetry.tlog into `opts.out_dir`. Every ending the supervisor reaches (completed,
/// aborted, never started, interrupted) is an outcome; errors are only what kept it from
/// starting at all.
pub async fn fly(
    path: &[[f64; 2]],
    legs: &[Leg],
    opts: &RunOptions,
    interrupted: Arc<AtomicBool>,
) -> Result<FlightOutcome, RunError> {
    fly_with_page(path, legs, opts, interrupted, None).await
}

/// As [`fly`], with the live mission page (`--web`): the recorder thread feeds it, and its
/// pause / resume / abort requests go into the supervisor as the page's
/// ([`Requester::Page`]), answered with the supervisor's result.
pub async fn fly_with_page(
    path: &[[f64; 2]],
    legs: &[Leg],
    opts: &RunOptions,
    interrupted: Arc<AtomicBool>,
    page: Option<&mut crate::web::WebHandle>,
) -> Result<FlightOutcome, RunError> {
    let feed = page.as_ref().map(|p| p.feed());
    let mut page_requests = page.and_then(|p| p.requests.take());
    let mut sup = Supervisor::new(path, legs, opts.supervisor.clone()).map_err(RunError::Plan)?;
    std::fs::create_dir_all(&opts.out_dir).map_err(io_err(&opts.out_dir))?;
    let tlog_path = opts.out_dir.join("telemetry.tlog");
    let csv_path = opts.out_dir.join("control.csv");
    let tlog = Tlog::create(&tlog_path).map_err(io_err(&tlog_path))?;
    let mut recorder = Recorder::start_with_page(
        &csv_path,
        ProgressSetup {
            wanted: opts.progress,
            water: opts.coverage_water.clone(),
        },
        DEFAULT_CAPACITY,
        feed,
    )
    .map_err(io_err(&csv_path))?;
    let mut link = Link::open(opts.endpoint, opts.link.clone(), Some(tlog)).await?;
    if let Some(key) = &opts.signing_key {
        link.set_signing(mavedge::Signing::new(key.clone(), SIGNING_LINK_ID, true));
    }
    info!(endpoint = %opts.endpoint, "waiting for the vehicle's HEARTBEAT");
    let mut driver = Driver {
        kind: opts.supervisor.setpoint,
        latency: LatencyHistogram::default(),
        answered_rx: None,
        failure: None,
        ending: None,
        page_replies: std::collections::HashMap::new(),
        asks: Vec::new(),
    };
    let mut watch = opts
        .replan
        .as_ref()
        .map(crate::mission::replanning::ObstacleWatch::new);
    let mut worker = opts
        .replan
        .as_ref()
        .map(crate::mission::replanning::ReplanWorker::start);
    let start = Instant::now();
    let mut next_page_id = 0u64;
    let mut last_status: Option<Instant> = None;
    sup.start(0.0);
    let mut cmds = Vec::new();
    let mut interrupt_sent = false;
    while !sup.is_done() {
        let got = link.recv(TICK).await;
        let view = View {
            wall_s: start.elapsed().as_secs_f64(),
            vehicle: &link.vehicle,
            rtt_s: link.timesync.rtt_s(),
        };
        match (&got, driver.failure.take()) {
            (_, Some(e)) => sup.handle(&view, Event::LinkFailed(&e), &mut cmds),
            (Ok(Some((h, msg))), None) if link.vehicle.is_vehicle(h) => {
                sup.handle(&view, Event::Heard(msg), &mut cmds)
            }
            // Another GCS's traffic, as a router delivers it.
            (Ok(Some((h, msg))), None) if link.vehicle.sysid.is_some() => sup.handle(
                &view,
                Event::Other {
                    sysid: h.system_id as u8,
                    compid: h.component_id,
                    msg,
                },
                &mut cmds,
            ),
            (Err(e), None) => sup.handle(&view, Event::LinkFailed(&e.to_string()), &mut cmds),
            (Ok(_), None) => sup.handle(&view, Event::Tick, &mut cmds),
        }
        // The sonar into the obstacle map; its news to the supervisor.
        if let (
            Ok(Some((h, mavlink::dialects::ardupilotmega::MavMessage::OBSTACLE_DISTANCE(m)))),
            Some(w),
        ) = (&got, watch.as_mut())
            && link.vehicle.is_vehicle(h)
            && let Some(obs) = w.scan(m, &link.vehicle)
        {
            sup.handle(&view, Event::Obstacles(&obs), &mut cmds);
        }
        if let Some(w) = worker.as_mut()
            && let Some(r) = w.try_answer()
        {
            sup.handle(&view, Event::Replanned(&r), &mut cmds);
        }
        if !interrupt_sent && interrupted.load(Ordering::SeqCst) {
            interrupt_sent = true;
            sup.handle(
                &view,
                Event::Operator(OperatorRequest::Interrupt),
                &mut cmds,
            );
        }
        // The page's requests, as the supervisor's operator requests.
        while let Some(req) = page_requests.as_mut().and_then(|r| r.try_recv().ok()) {
            next_page_id += 1;
            driver.page_replies.insert(next_page_id, req.reply);
            sup.handle(
                &view,
                Event::Operator(page_request(req.action, next_page_id)),
                &mut cmds,
            );
        }
        driver.execute(&mut cmds, &mut link, &mut recorder).await;
        // After the setpoint went out: the page's status, a few Hz, never waiting.
        if page_requests.is_some()
            && last_status.is_none_or(|t| t.elapsed() >= crate::web::STATUS_PERIOD)
        {
            last_status = Some(Instant::now());
            recorder.status(crate::web::Status {
                phase: sup.phase_name().to_string(),
                armed: link.vehicle.armed,
                frames_in: link.vehicle.frames,
                odometry_age_s: link
                    .odometry_received_at()
                    .and_then(|t| SystemTime::now().duration_since(t).ok())
                    .map(|d| d.as_secs_f64()),
                rtt_ms: link.timesync.rtt_s().map(|s| s * 1e3),
                true_pos_m: link.vehicle.true_pos_ned_m(),
                pose: link.vehicle.odometry.map(|o| {
                    let p = o.pos_ned_m;
                    [p[0], p[1], p[2], link.vehicle.yaw_rad.unwrap_or(0.0)]
                }),
                takeovers: sup.takeovers().len(),
            });
        }
        for ask in driver.asks.drain(..) {
            match worker.as_mut() {
                Some(w) => w.submit(ask),
                None => tracing::error!("a replan was asked for without a replanner"),
            }
        }
    }
    link.set_keepalive(None);
    link.flush();
    let (rows, dropped) = recorder.finish();
    let flown = sup.finish();
    let ending = match driver.ending.take().unwrap_or(flown.ending) {
        // The supervisor knows no link: say what this one saw.
        Ending::NotStarted(StartFailure::NoVehicle { waited_s, .. }) => {
            Ending::NotStarted(StartFailure::NoVehicle {
                waited_s,
                endpoint: link.endpoint().to_string(),
                hint: link.no_vehicle_hint(),
            })
        }
        e => e,
    };
    Ok(FlightOutcome {
        ending,
        funnel: flown.funnel,
        controller: flown.controller,
        metrics: flown.metrics,
        lockstep: flown.lockstep,
        link: link.stats(),
        timesync: Some(link.timesync.stats()),
        control_latency: driver.latency.summary(),
        log: LogStats { rows, dropped },
        statustexts: link.vehicle.statustexts.clone(),
        replans: flown.replans,
        tlog_path,
        csv_path,
        takeovers: flown.takeovers,
        pauses: flown.pauses,
    })
}

/// The supervisor's request for the page's `action`, request number `id`.
fn page_request(action: crate::web::PageAction, id: u64) -> OperatorRequest {
    use crate::web::PageAction;
    let by = Requester::Page { id };
    match action {
        PageAction::Pause => OperatorRequest::Pause(by),
        PageAction::Resume => OperatorRequest::Resume(by),
        PageAction::Abort => OperatorRequest::Abort(by),
    }
}

/// The driver's side of the loop: what the commands need besides the link.
struct Driver {
    kind: crate::link::SetpointKind,
    latency: LatencyHistogram,
    /// Arrival of the sample the last measured setpoint answered (one measure a sample).
    answered_rx: Option<SystemTime>,
    /// A send that failed, for the supervisor's next event.
    failure: Option<String>,
    ending: Option<Ending>,
    /// The page's requests waiting for the supervisor's answer, by request number.
    page_replies: std::collections::HashMap<
        u64,
        tokio::sync::oneshot::Sender<(mavlink::dialects::ardupilotmega::MavResult, String)>,
    >,
    /// Replans the supervisor asked for, for the worker.
    asks: Vec<crate::mission::replanning::ReplanAsk>,
}

impl Driver {
    /// Does what the supervisor asked, in order; the setpoint goes out before anything
    /// that follows it.
    async fn execute(&mut self, cmds: &mut Vec<Command>, link: &mut Link, recorder: &mut Recorder) {
        for cmd in cmds.drain(..) {
            let sent = match cmd {
                Command::Setpoint(d) => {
                    let r = link.send_setpoint(d, self.kind).await;
                    if let Some(rx) = link.odometry_received_at()
                        && self.answered_rx != Some(rx)
                    {
                        self.answered_rx = Some(rx);
                        if let Ok(dt) = SystemTime::now().duration_since(rx) {
                            self.latency.record_ms(dt.as_secs_f64() * 1e3);
                        }
                    }
                    r.map(|_| ())
                }
                Command::KeepAlive(k) => {
                    link.set_keepalive(k.map(|d| (self.kind, d)));
                    Ok(())
                }
                Command::Request { request, attempt } => {
                    let msg = request.message(attempt, link.target());
                    link.send(&msg).await.map(|_| ())
                }
                Command::Lockstep => {
                    link.set_lockstep(Some(self.kind));
                    Ok(())
                }
                Command::Record(step) => {
                    // In lockstep the vehicle waits for us: a full queue may wait too.
                    recorder.record(step, link.in_lockstep());
                    Ok(())
                }
                Command::Say { level, text } => {
                    log(level, &text);
                    Ok(())
                }
                Command::Flush => {
                    link.flush();
                    recorder.flush();
                    Ok(())
                }
                Command::End(e) => {
                    self.ending = Some(e);
                    Ok(())
                }
                Command::Silence(on) => {
                    link.set_silent(on);
                    Ok(())
                }
                Command::StatusText { level, text } => link
                    .send(&crate::link::statustext(level, &text))
                    .await
                    .map(|_| ()),
                Command::Answer { to, result, text } => match to {
                    Requester::Mavlink {
                        sysid,
                        compid,
                        command,
                    } => {
                        info!(%to, ?result, "{text}");
                        link.send(&crate::link::command_ack(command, result, sysid, compid))
                            .await
                            .map(|_| ())
                    }
                    Requester::Page { id } => {
                        info!(%to, ?result, "{text}");
                        if let Some(reply) = self.page_replies.remove(&id) {
                            let _ = reply.send((result, text));
                        }
                        Ok(())
                    }
                },
                Command::Replan(ask) => {
                    self.asks.push(*ask);
                    Ok(())
                }
            };
            if let Err(e) = sent {
                self.failure.get_or_insert_with(|| e.to_string());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::controller::ControllerConfig;
    use crate::control::actuator::Compensation;
    use crate::mission::outcome::AbortReason;
    use crate::testkit::{self, FakeVehicleConfig};

    async fn options(dir: &Path) -> (RunOptions, std::net::SocketAddr) {
        // Reserve a port for our udpin endpoint.
        let port = std::net::UdpSocket::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let addr: std::net::SocketAddr = format!("127.0.0.1:{port}").parse().unwrap();
        let mut sp = SupervisorParams::new(ControllerConfig::default());
        // The fake vehicle has no parameters: do not wait for MOT_DZ_PWM.
        sp.actuator.params.compensation = Compensation::On;
        sp.timeouts.position_s = 10.0;
        sp.timeouts.arm_s = 10.0;
        sp.timeouts.mission_s = Some(60.0);
        let mut o = RunOptions::new(Endpoint::udpin(addr), sp, dir.to_path_buf());
        o.progress = false;
        (o, addr)
    }

    /// Flies `path` with no sweep legs and no Ctrl-C.
    async fn fly_path(path: &[[f64; 2]], opts: &RunOptions) -> FlightOutcome {
        fly(path, &[], opts, Arc::new(AtomicBool::new(false)))
            .await
            .unwrap()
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
        let out = fly_path(&path, &opts).await;
        v.stop.store(true, Ordering::SeqCst);
        let log = v.handle.await.unwrap();
        assert_completed_without_failsafe(&out, &log);
        assert!(log.arm_refusals >= 1, "arming was retried after a refusal");
        assert!(out.metrics.steps > 20);
        // The vehicle received at most τ_max (1500 + 400·τ µs) despite the 0.5 pilot gain,
        // and something close to it (the scaling is not off by the gain).
        let tau_max = opts.supervisor.controller.ppc.tau_max;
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
        // The fake ArduSub has no SIM_LOCKSTEP: no lockstep, and the reason says why.
        assert!(!out.lockstep.on && out.lockstep.why.contains("real vehicle"));
        // Every answered sample's latency was measured (each flown step's, and the last
        // sample's, answered by the wind-down's neutral), and the logs are whole.
        let lat = out.control_latency.unwrap();
        assert_eq!(lat.samples, out.metrics.steps + 1);
        assert!(lat.p50 <= lat.p99 && lat.p99 <= lat.max, "{lat:?}");
        let csv = std::fs::read_to_string(&out.csv_path).unwrap();
        assert_eq!(csv.lines().count() as u64, out.metrics.steps + 1);
        assert_eq!(
            out.log,
            LogStats {
                rows: out.metrics.steps,
                dropped: 0
            }
        );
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
        opts.supervisor.timeouts.vehicle_s = 0.5;
        let out = fly_path(&[[0.0, 0.0], [1.0, 0.0]], &opts).await;
        let msg = out.ending.reason().unwrap();
        assert!(matches!(out.ending, Ending::NotStarted(_)), "{msg}");
        assert!(
            msg.contains("no vehicle HEARTBEAT on udpin:127.0.0.1"),
            "{msg}"
        );
        assert!(msg.contains("nothing was received"), "{msg}");
        assert_eq!(out.ending.exit_code(true), 1);
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn refuses_to_start_without_a_position_estimate() {
        let dir = tempfile::tempdir().unwrap();
        let (mut opts, addr) = options(dir.path()).await;
        opts.supervisor.timeouts.position_s = 1.0;
        let v = testkit::spawn(
            FakeVehicleConfig {
                speedup: 1.0,
                position_after_s: 1e9,
                ..Default::default()
            },
            addr,
        )
        .await;
        let out = fly_path(&[[0.0, 0.0], [1.0, 0.0]], &opts).await;
        v.stop.store(true, Ordering::SeqCst);
        let msg = out.ending.reason().unwrap();
        assert!(
            matches!(
                out.ending,
                Ending::NotStarted(StartFailure::NoPosition { .. })
            ),
            "{msg}"
        );
        assert!(msg.contains("LOCAL_POSITION_NED"), "{msg}");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn aborts_when_the_vehicle_goes_silent() {
        let dir = tempfile::tempdir().unwrap();
        let (mut opts, addr) = options(dir.path()).await;
        opts.supervisor.timeouts.link_loss_s = 1.0;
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
        let out = fly_path(&path, &opts).await;
        v.stop.store(true, Ordering::SeqCst);
        match &out.ending {
            Ending::Aborted(r) => assert!(matches!(r, AbortReason::LinkLost { .. }), "{r}"),
            other => panic!("expected an abort, got {other:?}"),
        }
        assert!(out.metrics.steps > 0, "it flew before the vehicle died");
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn waits_with_neutral_setpoints_through_an_odometry_gap() {
        let dir = tempfile::tempdir().unwrap();
        let (opts, addr) = options(dir.path()).await;
        // 2 s of wall time without odometry (at speed-up 2), heartbeats continuing: longer
        // than the 0.8 s odometry watchdog, shorter than ArduSub's 3 s pilot-input timeout
        // in vehicle time only because neutral input keeps flowing.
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
        let out = fly_path(&[[0.0, 0.0], [1.5, 0.0]], &opts).await;
        v.stop.store(true, Ordering::SeqCst);
        let log = v.handle.await.unwrap();
        assert_completed_without_failsafe(&out, &log);
        assert!(out.metrics.odometry_losses >= 1);
        assert!(
            out.metrics.funnel_resets >= 1,
            "a fresh funnel after the gap"
        );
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
        let csv = dir.path().join("control.csv");
        tokio::spawn(async move {
            // Once it flies (control rows appear), Ctrl-C.
            loop {
                tokio::time::sleep(Duration::from_millis(50)).await;
                let rows = std::fs::read_to_string(&csv)
                    .map(|s| s.lines().count())
                    .unwrap_or(0);
                if rows > 5 {
                    break;
                }
            }
            f2.store(true, Ordering::SeqCst);
        });
        let out = fly(&[[0.0, 0.0], [30.0, 0.0]], &[], &opts, flag)
            .await
            .unwrap();
        v.stop.store(true, Ordering::SeqCst);
        let log = v.handle.await.unwrap();
        assert_eq!(out.ending, Ending::Interrupted);
        assert!(out.metrics.steps > 0);
        assert!(log.disarms_by_gcs >= 1, "{log:?}");
    }
}
