//! The edge of the emulator: UDP sockets and the wall clock.
//!
//! [`run`] binds the endpoints, then paces the [`Sim`] so that simulated time advances
//! `speedup` times faster than the wall clock (or as fast as the CPU allows), feeding it
//! each datagram as it arrives and sending what it queues. Nothing here decides vehicle
//! behaviour; physics (400 Hz), failsafe checks (50 Hz / 3 Hz) and streams are timed inside
//! the sim on simulated time, so the outcome does not depend on the speed-up.
//!
//! Embedding: [`spawn`] runs the emulator on its own thread and returns an [`EmuHandle`]
//! with the bound local addresses, a live [`EmuStatus`], and `stop()`.

use crate::model::params::VehicleParams;
use crate::protocol::lockstep::Hold;
use crate::protocol::signing::SigningSetup;
use crate::sim::{Sim, SimConfig};
use anyhow::Context;
use mavedge::queue::BoundedQueue;
use mavedge::signing::ONE_MINUTE;
use mavedge::{
    Endpoint, PeerLock, Signing, SigningKey, TrafficCounters, Transport, UdpTransport,
    decode_datagram, encode,
};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};
use std::collections::VecDeque;
use std::future::Future;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::mpsc;

/// Default endpoint, as ArduSub SITL with `--serial0 udpclient:` and BlueOS.
pub const DEFAULT_ENDPOINT: &str = "udpout:127.0.0.1:14550";

/// Default of [`EmuConfig::lockstep_timeout_s`]: far above a client's answer time (tens of
/// µs), short enough that a pymavlink user of `--lockstep` without a lockstep client barely
/// waits.
pub const DEFAULT_LOCKSTEP_TIMEOUT_S: f64 = 2.0;

/// How to run the emulator.
#[derive(Debug, Clone)]
pub struct EmuConfig {
    /// Endpoints (at least one; link n uses `SRn_*`).
    pub endpoints: Vec<Endpoint>,
    /// Simulated seconds per wall second; `f64::INFINITY` (or ≤ 0) = as fast as possible.
    pub speedup: f64,
    pub sim: SimConfig,
    pub vehicle: VehicleParams,
    /// Stop after this much simulated time (tests, benchmarks); None = until shutdown.
    pub max_sim_time_s: Option<f64>,
    /// (name, value) parameters set at boot, as if by PARAM_SET (clamped).
    pub param_overrides: Vec<(String, f32)>,
    /// Lockstep (SIM_LOCKSTEP = 1 at boot): time stops at boot until a client announces
    /// itself, then at each LOCAL_POSITION_NED sent to it until its setpoint arrives.
    pub lockstep: bool,
    /// Wall time the lockstep waits for the client before running free (paced at
    /// `speedup`, or real time when that is "as fast as possible"), s.
    pub lockstep_timeout_s: f64,
    /// SYSTEM_TIME reports the Unix time read from the wall clock when the run starts
    /// (else `sim.unix_start_us`).
    pub unix_time_from_wall_clock: bool,
    /// MAVLink 2 signing key at boot: with one, every link signs what it sends and refuses
    /// unsigned, wrongly signed and replayed frames. SETUP_SIGNING can set, change or clear
    /// it while running; it lives as long as the process (the emulator has no flash).
    pub signing: Option<SigningKey>,
    /// Datagrams queued between the receive tasks and the loop (oldest dropped beyond).
    pub inbound_capacity: usize,
}

impl Default for EmuConfig {
    fn default() -> Self {
        EmuConfig {
            endpoints: vec![DEFAULT_ENDPOINT.parse().expect("default endpoint")],
            speedup: 1.0,
            sim: SimConfig::default(),
            vehicle: VehicleParams::default(),
            max_sim_time_s: None,
            param_overrides: Vec::new(),
            lockstep: false,
            lockstep_timeout_s: DEFAULT_LOCKSTEP_TIMEOUT_S,
            unix_time_from_wall_clock: true,
            signing: None,
            inbound_capacity: mavedge::queue::DEFAULT_CAPACITY,
        }
    }
}

impl EmuConfig {
    fn as_fast_as_possible(&self) -> bool {
        !(self.speedup.is_finite() && self.speedup > 0.0)
    }
}

/// What a run did.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EmuSummary {
    pub sim_time_s: f64,
    pub wall_time_s: f64,
    /// Achieved simulated seconds per wall second.
    pub speedup: f64,
    pub physics_steps: u64,
    pub traffic: TrafficCounters,
    pub armed: bool,
    pub mode: u32,
    /// Times simulated time stopped for the lockstep client (samples it held plus the
    /// wait for a client), and times it gave up waiting.
    pub lockstep_holds: u64,
    pub lockstep_timeouts: u64,
}

/// Live view of a running emulator, refreshed every pacing batch.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct EmuStatus {
    pub time_boot_ms: u32,
    pub armed: bool,
    pub mode: u32,
    pub pos_ned_m: [f64; 3],
    pub traffic: TrafficCounters,
}

struct LinkSocket {
    transport: Arc<UdpTransport>,
    /// Where to send and whom to listen to: the fixed address (udpout) or the first
    /// accepted sender (udpin).
    lock: PeerLock,
    sequence: u8,
    signing: Option<Signing>,
}

/// Sockets bound for a configuration, before the loop starts.
pub struct Bound {
    links: Vec<LinkSocket>,
    /// Local address of each endpoint's socket, in endpoint order.
    pub local_addrs: Vec<SocketAddr>,
}

/// Binds every endpoint: udpin on its address, udpout on an ephemeral port of the
/// matching address family.
pub async fn bind(endpoints: &[Endpoint]) -> anyhow::Result<Bound> {
    anyhow::ensure!(!endpoints.is_empty(), "no endpoint given");
    let mut links = Vec::new();
    let mut local_addrs = Vec::new();
    for e in endpoints {
        let transport = UdpTransport::bind(e).await?;
        let local = transport.local_addr()?;
        tracing::info!(endpoint = %e, local = %local, "MAVLink endpoint");
        local_addrs.push(local);
        links.push(LinkSocket {
            transport: Arc::new(transport),
            lock: PeerLock::new(e),
            sequence: 0,
            signing: None,
        });
    }
    Ok(Bound { links, local_addrs })
}

/// Builds the sim for a configuration (parameter overrides applied).
pub fn build_sim(cfg: &EmuConfig) -> anyhow::Result<Sim> {
    // Overrides from the command line or a mission bypass the file's validation.
    cfg.vehicle
        .validate()
        .map_err(|(key, reason)| anyhow::anyhow!("vehicle parameter {key}: {reason}"))?;
    let mut sim_cfg = cfg.sim.clone();
    sim_cfg.n_links = cfg.endpoints.len().max(1);
    sim_cfg.lockstep = cfg.lockstep;
    sim_cfg.speedup = if cfg.as_fast_as_possible() {
        0.0
    } else {
        cfg.speedup
    };
    let mut sim = Sim::new(sim_cfg, cfg.vehicle.clone());
    for (name, value) in &cfg.param_overrides {
        sim.set_param(name, *value)
            .with_context(|| format!("--set {name}={value}"))?;
    }
    Ok(sim)
}

/// Runs the emulator until `shutdown` resolves (or `max_sim_time_s` is reached).
pub async fn run(
    cfg: EmuConfig,
    shutdown: impl Future<Output = ()> + Send + 'static,
) -> anyhow::Result<EmuSummary> {
    let bound = bind(&cfg.endpoints).await?;
    run_bound(cfg, bound, shutdown, None).await
}

/// Maximum simulated time stepped between two looks at the sockets, µs: bounds the input
/// latency in simulated time when running flat out.
const MAX_BATCH_US: u64 = 50_000;

/// How far simulated time may fall behind its wall-clock schedule before the schedule
/// slips: the larger of this much simulated time, µs, and [`MAX_LAG_WALL_S`] of wall time
/// at the speed-up. A stalled process must not be followed by a burst of simulated seconds
/// stepped faster than any client can answer: at 20× a 200 ms stall would otherwise become
/// 4 s of simulated time without pilot input, and ArduSub's 3 s pilot-input failsafe would
/// fire. Like SITL and Gazebo, the real-time factor drops instead.
const MAX_LAG_US: u64 = 100_000;

/// The wall-time part of the allowed lag. It must exceed the timer's granularity: tokio
/// sleeps in whole milliseconds, a simulated second at 1000×, and an allowance of 100 ms
/// of simulated time alone slipped on every sleep, which capped the achieved speed-up near
/// 88× whatever was asked.
const MAX_LAG_WALL_S: f64 = 0.010;

/// Pace of the free run after a lockstep timeout when the configuration asks for "as fast
/// as possible": a client that stopped answering cannot follow an unpaced vehicle.
const FREE_RUN_SPEEDUP: f64 = 1.0;

/// Pace cap in lockstep before the first sample (the position delay, ~41 s): nothing holds
/// the clock there, and a flat-out burst of telemetry overflows the client's socket buffer
/// and loses the first sample. 250× costs 0.16 s.
const LOCKSTEP_PRE_SAMPLE_SPEEDUP: f64 = 250.0;

/// Held this long without an answer, the open sample is sent again (and every such
/// period after).
const RESEND_SAMPLE_AFTER: Duration = Duration::from_millis(100);

/// The pacing schedule: simulated time `sim_us` is due at wall time `wall`.
struct Schedule {
    wall: Instant,
    sim_us: u64,
}

impl Schedule {
    fn restart(&mut self, sim_us: u64) {
        self.wall = Instant::now();
        self.sim_us = sim_us;
    }

    /// Simulated time to step to now at `speedup`, from `now_us`; slips the schedule when
    /// it is more than the allowed lag ahead.
    fn target(&mut self, now_us: u64, speedup: f64) -> u64 {
        let wall = self.wall.elapsed().as_secs_f64();
        let mut t = self.sim_us + (wall * speedup * 1e6) as u64;
        let max_lag = MAX_LAG_US.max((speedup * MAX_LAG_WALL_S * 1e6) as u64);
        if t > now_us + max_lag {
            tracing::debug!(
                lag_ms = (t - now_us) / 1000,
                "behind schedule: slipping the pacing clock"
            );
            self.restart(now_us + max_lag);
            t = self.sim_us;
        }
        t.min(now_us + MAX_BATCH_US.max((speedup * 2_000.0) as u64))
    }

    /// Wall time at which simulated time `sim_us` is due.
    fn due(&self, sim_us: u64, speedup: f64) -> Instant {
        let ahead_s = sim_us.saturating_sub(self.sim_us) as f64 * 1e-6;
        self.wall + Duration::from_secs_f64(ahead_s / speedup)
    }
}

/// The server's side of lockstep: how long the sim has been held, and whether the client
/// was given up on (free run) after [`EmuConfig::lockstep_timeout_s`].
struct LockstepWait {
    free: bool,
    since: Option<Instant>,
    /// `Sim::lockstep_answers` when last looked at: a change while free ends the free run.
    answers: u64,
    /// Last HEARTBEAT (waiting for a client) or sample sent again (waiting for an answer).
    last_heartbeat: Option<Instant>,
    /// HEARTBEAT sent while holding a sample: the wall clock keeps the client's link-loss
    /// check fed while simulated time (and with it the 1 Hz stream) stands still.
    hold_heartbeat: Option<Instant>,
    holds: u64,
    timeouts: u64,
}

async fn run_bound(
    cfg: EmuConfig,
    bound: Bound,
    shutdown: impl Future<Output = ()> + Send + 'static,
    status: Option<Arc<Mutex<EmuStatus>>>,
) -> anyhow::Result<EmuSummary> {
    let mut cfg = cfg;
    if cfg.unix_time_from_wall_clock {
        cfg.sim.unix_start_us = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0);
    }
    let mut sim = build_sim(&cfg)?;
    let mut links = bound.links;
    if let Some(key) = &cfg.signing {
        install_signing(&mut links, key, 0);
        tracing::info!("MAVLink 2 signing required on every link");
    }
    let afap = cfg.as_fast_as_possible();
    let max_us = cfg.max_sim_time_s.map(|s| (s * 1e6) as u64);
    let lockstep_timeout = Duration::from_secs_f64(cfg.lockstep_timeout_s.max(0.0));

    let stop = Arc::new(AtomicBool::new(false));
    let (stop_tx, mut stop_rx) = mpsc::channel::<()>(1);
    {
        let stop = stop.clone();
        tokio::spawn(async move {
            shutdown.await;
            stop.store(true, Ordering::SeqCst);
            let _ = stop_tx.send(()).await;
        });
    }

    // One receive task per socket; datagrams reach the loop whole, with their sender,
    // through a bounded queue that drops the oldest when a flood outruns the loop. A
    // datagram longer than MAX_DATAGRAM_LEN arrives as MAX + 1 bytes and is counted there.
    let rx = Arc::new(BoundedQueue::<(usize, Vec<u8>, SocketAddr)>::new(
        cfg.inbound_capacity,
    ));
    let mut recv_tasks = Vec::new();
    for (i, l) in links.iter().enumerate() {
        let transport = l.transport.clone();
        let tx = rx.clone();
        recv_tasks.push(tokio::spawn(async move {
            let mut buf = vec![0u8; mavedge::MAX_DATAGRAM_LEN + 1];
            loop {
                match transport.recv_from(&mut buf).await {
                    Ok((n, peer)) => {
                        tx.push((i, buf[..n].to_vec(), peer));
                    }
                    // ICMP port unreachable from an earlier send and the like: keep going.
                    Err(e) => {
                        tracing::trace!(link = i, error = %e, "recv error");
                        tokio::time::sleep(Duration::from_millis(1)).await;
                    }
                }
            }
        }));
    }

    let mut link_counters = TrafficCounters::default();
    let mut warned = SigningWarnings::default();
    let mut out_buf = Vec::with_capacity(512);
    let wall_start = Instant::now();
    let sim_start_us = sim.time_us();
    let mut sched = Schedule {
        wall: wall_start,
        sim_us: sim_start_us,
    };
    // The lockstep client's messages that arrived while time ran between two samples:
    // they apply at the next sample, in the order sent.
    let mut deferred: VecDeque<(usize, MavHeader, MavMessage)> = VecDeque::new();
    let mut ls = LockstepWait {
        free: false,
        since: None,
        answers: sim.lockstep_answers(),
        last_heartbeat: None,
        hold_heartbeat: None,
        holds: 0,
        timeouts: 0,
    };
    let mut steps: u64 = 0;
    let mut last_bad_logged = 0u64;
    let mut last_report = Instant::now();

    'outer: loop {
        // Incoming first, so input applies at the current simulated time.
        while let Some((i, bytes, peer)) = rx.try_pop() {
            let mut inbox = Inbox {
                sim: &mut sim,
                deferred: &mut deferred,
                locked: !ls.free,
                warned: &mut warned,
            };
            inbox.receive(&mut links, &mut link_counters, i, &bytes, peer);
        }
        rx.report_into(&mut link_counters);
        if stop.load(Ordering::SeqCst) {
            break;
        }
        if !ls.free
            && let Some(hold) = sim.lockstep_hold()
        {
            // Held: the client's messages apply at this instant, in order, up to its answer.
            while sim.lockstep_hold().is_some()
                && let Some((i, h, m)) = deferred.pop_front()
            {
                handle(&mut sim, &mut links, &mut warned, i, &h, &m);
            }
            if sim.lockstep_hold().is_some() {
                let since = *ls.since.get_or_insert_with(Instant::now);
                if hold == Hold::Client
                    && ls
                        .last_heartbeat
                        .is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
                {
                    sim.heartbeat_now();
                    ls.last_heartbeat = Some(Instant::now());
                }
                flush(&mut sim, &mut links, &mut link_counters, &mut out_buf);
                let deadline = since + lockstep_timeout;
                if Instant::now() >= deadline {
                    give_up(&mut sim, &mut ls, hold, cfg.lockstep_timeout_s);
                    for (i, h, m) in deferred.drain(..) {
                        handle(&mut sim, &mut links, &mut warned, i, &h, &m);
                    }
                    sched.restart(sim.time_us());
                    continue;
                }
                if hold == Hold::Sample
                    && ls.last_heartbeat.unwrap_or(since).elapsed() >= RESEND_SAMPLE_AFTER
                {
                    sim.resend_sample();
                    if since.elapsed() >= Duration::from_secs(1)
                        && ls
                            .hold_heartbeat
                            .is_none_or(|h| h.elapsed() >= Duration::from_secs(1))
                    {
                        sim.heartbeat_now();
                        ls.hold_heartbeat = Some(Instant::now());
                    }
                    ls.last_heartbeat = Some(Instant::now());
                    flush(&mut sim, &mut links, &mut link_counters, &mut out_buf);
                }
                let period = match hold {
                    Hold::Client => Duration::from_secs(1),
                    Hold::Sample => RESEND_SAMPLE_AFTER,
                };
                let heartbeat_due =
                    tokio::time::Instant::from_std(ls.last_heartbeat.unwrap_or(since) + period);
                let wake = tokio::time::Instant::from_std(deadline).min(heartbeat_due);
                tokio::select! {
                    got = rx.pop() => {
                        if let Some((i, bytes, peer)) = got {
                            let mut inbox = Inbox { sim: &mut sim, deferred: &mut deferred, locked: true, warned: &mut warned };
                            inbox.receive(&mut links, &mut link_counters, i, &bytes, peer);
                            if hold == Hold::Client {
                                // Someone spoke (perhaps from a new udpin peer): greet it.
                                ls.last_heartbeat = None;
                            }
                        }
                    }
                    _ = tokio::time::sleep_until(wake) => {}
                    _ = stop_rx.recv() => {}
                }
                continue;
            }
            // Replies to what the hold applied go out at the held instant.
            flush(&mut sim, &mut links, &mut link_counters, &mut out_buf);
        }
        if ls.since.take().is_some() {
            // The schedule is not restarted: a short hold (the usual answer takes tens of
            // µs) is made up at once, a long one slips the schedule by the lag rule.
            ls.holds += 1;
            ls.last_heartbeat = None;
            ls.hold_heartbeat = None;
        }
        if ls.free && sim.lockstep_answers() != ls.answers {
            ls.free = false;
            tracing::info!(
                now_ms = sim.time_boot_ms(),
                "lockstep: the client answers again; holding at each sample"
            );
            sim.say(MavSeverity::MAV_SEVERITY_INFO, "Lockstep resumed");
        }
        ls.answers = sim.lockstep_answers();

        let speedup = if ls.free && afap {
            FREE_RUN_SPEEDUP
        } else if !ls.free && sim.has_lockstep_client() && !sim.position_available() {
            cfg.speedup.min(LOCKSTEP_PRE_SAMPLE_SPEEDUP)
        } else {
            cfg.speedup
        };
        let paced = speedup.is_finite() && speedup > 0.0;
        let target_us = if paced {
            sched.target(sim.time_us(), speedup)
        } else {
            sim.time_us() + MAX_BATCH_US
        };
        while sim.time_us() + sim.dt_us() <= target_us {
            sim.step();
            steps += 1;
            flush(&mut sim, &mut links, &mut link_counters, &mut out_buf);
            if max_us.is_some_and(|m| sim.time_us() >= m) {
                break 'outer;
            }
            if !ls.free && sim.lockstep_hold().is_some() {
                break;
            }
        }
        if let Some(st) = &status {
            let mut s = st.lock().expect("status lock");
            s.time_boot_ms = sim.time_boot_ms();
            s.armed = sim.autopilot.armed;
            s.mode = sim.autopilot.mode.number();
            let p = sim.state.pos_ned_m;
            s.pos_ned_m = [p.x, p.y, p.z];
            s.traffic = link_counters;
            s.traffic.add(&sim.counters);
        }
        let bad = link_counters.bad_total() + sim.counters.bad_total();
        if bad != last_bad_logged && last_report.elapsed() > Duration::from_secs(5) {
            let mut t = link_counters;
            t.add(&sim.counters);
            tracing::warn!(?t, "bad MAVLink traffic so far");
            last_bad_logged = bad;
            last_report = Instant::now();
        }
        if !ls.free && sim.lockstep_hold().is_some() {
            continue;
        }
        if !paced {
            tokio::task::yield_now().await;
        } else {
            // Sleep until the next physics step is due on the wall clock, or input arrives.
            let due =
                tokio::time::Instant::from_std(sched.due(sim.time_us() + sim.dt_us(), speedup));
            tokio::select! {
                _ = tokio::time::sleep_until(due) => {}
                got = rx.pop() => {
                    if let Some((i, bytes, peer)) = got {
                        let mut inbox = Inbox { sim: &mut sim, deferred: &mut deferred, locked: !ls.free, warned: &mut warned };
                        inbox.receive(&mut links, &mut link_counters, i, &bytes, peer);
                    }
                }
                _ = stop_rx.recv() => {}
            }
        }
    }
    for t in recv_tasks {
        t.abort();
    }
    rx.report_into(&mut link_counters);
    let wall = wall_start.elapsed().as_secs_f64();
    let sim_s = (sim.time_us() - sim_start_us) as f64 * 1e-6;
    let mut traffic = link_counters;
    traffic.add(&sim.counters);
    let summary = EmuSummary {
        sim_time_s: sim_s,
        wall_time_s: wall,
        speedup: if wall > 0.0 { sim_s / wall } else { 0.0 },
        physics_steps: steps,
        traffic,
        armed: sim.autopilot.armed,
        mode: sim.autopilot.mode.number(),
        lockstep_holds: ls.holds,
        lockstep_timeouts: ls.timeouts,
    };
    tracing::info!(
        sim_s = format!("{sim_s:.1}"),
        wall_s = format!("{wall:.2}"),
        speedup = format!("{:.1}", summary.speedup),
        lockstep_holds = ls.holds,
        ?traffic,
        "emulator stopped"
    );
    Ok(summary)
}

/// The lockstep client did not answer within the timeout: run free (paced) from here, and
/// say so once, on the log and as STATUSTEXT.
fn give_up(sim: &mut Sim, ls: &mut LockstepWait, hold: Hold, timeout_s: f64) {
    ls.free = true;
    ls.since = None;
    ls.timeouts += 1;
    ls.answers = sim.lockstep_answers();
    let text = match hold {
        Hold::Sample => format!("Lockstep: no setpoint for {timeout_s:.1} s, running free"),
        Hold::Client => format!("Lockstep: no client for {timeout_s:.1} s, running free"),
    };
    tracing::warn!(now_ms = sim.time_boot_ms(), "{text}");
    sim.say(MavSeverity::MAV_SEVERITY_WARNING, &text);
}

/// Most of the lockstep client's messages held for the next sample; beyond, the oldest
/// are dropped (counted as `queue_dropped`). A client sends about three per sample.
const MAX_DEFERRED: usize = 1024;

/// Signing refusals already logged (once each kind) and whether the one STATUSTEXT went out.
#[derive(Debug, Default)]
struct SigningWarnings {
    unsigned: bool,
    bad_signature: bool,
    replayed: bool,
    said: bool,
}

impl SigningWarnings {
    /// Logs each kind of refusal the first time it happens and says so once in a
    /// STATUSTEXT (GCSs show it; a GCS without the key still reads unsigned... and signed
    /// frames, since only a keyed receiver checks signatures).
    fn note(
        &mut self,
        sim: &mut Sim,
        link: usize,
        before: &TrafficCounters,
        now: &TrafficCounters,
    ) {
        let kinds = [
            (
                now.unsigned_rejected > before.unsigned_rejected,
                &mut self.unsigned,
                "unsigned",
            ),
            (
                now.bad_signature > before.bad_signature,
                &mut self.bad_signature,
                "wrongly signed",
            ),
            (
                now.replayed > before.replayed,
                &mut self.replayed,
                "replayed",
            ),
        ];
        for (happened, logged, what) in kinds {
            if happened && !*logged {
                *logged = true;
                tracing::warn!(
                    link,
                    "signing: ignoring {what} MAVLink messages (commands, setpoints, parameters)"
                );
                if !self.said {
                    self.said = true;
                    sim.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        &format!("Signing required: ignoring {what} messages"),
                    );
                }
            }
        }
    }
}

/// Installs `key` on every link (each with its own link id and replay table), as
/// ArduPilot's `load_signing_key` enables signing on all channels; `initial_timestamp`
/// plus a minute is where the timestamps start, as there.
fn install_signing(links: &mut [LinkSocket], key: &SigningKey, initial_timestamp: u64) {
    for (i, l) in links.iter_mut().enumerate() {
        let mut s = Signing::new(key.clone(), i as u8, true);
        if initial_timestamp > 0 {
            s.advance_timestamp_to(initial_timestamp.saturating_add(ONE_MINUTE));
        }
        l.signing = Some(s);
    }
}

/// A SETUP_SIGNING accepted by the sim: new key, or signing off (all zero).
fn apply_signing_setup(
    links: &mut [LinkSocket],
    setup: &SigningSetup,
    warned: &mut SigningWarnings,
) {
    if setup.disables() {
        for l in links.iter_mut() {
            l.signing = None;
        }
        tracing::warn!(
            link = setup.link,
            "SETUP_SIGNING: signing disabled (all-zero key)"
        );
    } else {
        install_signing(links, &setup.key, setup.initial_timestamp);
        tracing::info!(
            link = setup.link,
            initial_timestamp = setup.initial_timestamp,
            "SETUP_SIGNING: new key installed on every link, signing required (kept for the life of the process)"
        );
    }
    *warned = SigningWarnings::default();
}

/// Hands one message to the sim and installs a SETUP_SIGNING it accepted before the next
/// frame is decoded.
fn handle(
    sim: &mut Sim,
    links: &mut [LinkSocket],
    warned: &mut SigningWarnings,
    i: usize,
    h: &MavHeader,
    m: &MavMessage,
) {
    sim.handle(i, h, m);
    if let Some(setup) = sim.take_signing_setup() {
        apply_signing_setup(links, &setup, warned);
    }
}

/// Where a received message goes: into the sim now, or, for the lockstep client's messages
/// while time runs between two samples, to the back of the queue applied at the next one.
struct Inbox<'a> {
    sim: &'a mut Sim,
    deferred: &'a mut VecDeque<(usize, MavHeader, MavMessage)>,
    /// Lockstep is being honoured (not given up after a timeout).
    locked: bool,
    warned: &'a mut SigningWarnings,
}

impl Inbox<'_> {
    /// One datagram from `peer` on link `i`: size and peer checks, decoding with the
    /// link's signing, then each frame to the sim (or deferred for lockstep).
    fn receive(
        &mut self,
        links: &mut [LinkSocket],
        counters: &mut TrafficCounters,
        i: usize,
        bytes: &[u8],
        peer: SocketAddr,
    ) {
        if bytes.len() > mavedge::MAX_DATAGRAM_LEN {
            counters.datagrams_in += 1;
            counters.oversize += 1;
            tracing::debug!(link = i, len = bytes.len(), "oversize datagram dropped");
            return;
        }
        let link = &mut links[i];
        if !link.lock.admits(peer, counters) {
            return;
        }
        let before = *counters;
        let required = link.signing.as_ref().is_some_and(|s| s.required());
        let frames = decode_datagram(bytes, counters, link.signing.as_mut());
        link.lock.confirm(peer, &frames, required);
        if counters.signing_rejected() > before.signing_rejected() {
            self.warned.note(self.sim, i, &before, counters);
        }
        for f in frames {
            let (h, m) = (f.header, f.msg);
            // Before the position estimate no sample will come to apply them at.
            let defer = self.sim.is_lockstep_client(i, &h)
                && self.sim.position_available()
                && ((self.locked && self.sim.lockstep_hold().is_none())
                    || !self.deferred.is_empty());
            if defer {
                if self.deferred.len() >= MAX_DEFERRED {
                    self.deferred.pop_front();
                    counters.queue_dropped += 1;
                }
                self.deferred.push_back((i, h, m));
            } else {
                handle(self.sim, links, self.warned, i, &h, &m);
            }
        }
    }
}

fn flush(
    sim: &mut Sim,
    links: &mut [LinkSocket],
    counters: &mut TrafficCounters,
    buf: &mut Vec<u8>,
) {
    let mut header = sim.header();
    for o in sim.drain_outbox() {
        for (i, l) in links.iter_mut().enumerate() {
            if o.link.is_some_and(|k| k != i) {
                continue;
            }
            let Some(dest) = l.lock.peer() else { continue };
            header.sequence = l.sequence;
            l.sequence = l.sequence.wrapping_add(1);
            buf.clear();
            encode(header, &o.msg, l.signing.as_mut(), buf);
            match l.transport.send_to(buf, dest) {
                Ok(_) => counters.messages_out += 1,
                Err(e) => {
                    counters.send_errors += 1;
                    tracing::trace!(link = i, error = %e, "send failed");
                }
            }
        }
    }
}

/// A running emulator on its own thread.
pub struct EmuHandle {
    /// Local address of each endpoint's socket, in endpoint order (for udpin: where to
    /// send; for udpout: where the vehicle's datagrams come from).
    pub local_addrs: Vec<SocketAddr>,
    status: Arc<Mutex<EmuStatus>>,
    stop_tx: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<anyhow::Result<EmuSummary>>>,
}

impl EmuHandle {
    /// Latest status (refreshed every pacing batch).
    pub fn status(&self) -> EmuStatus {
        self.status.lock().expect("status lock").clone()
    }

    /// Whether the emulator has stopped on its own (max_sim_time_s reached, or an error).
    pub fn is_finished(&self) -> bool {
        self.thread.as_ref().is_none_or(|t| t.is_finished())
    }

    /// Stops the emulator and returns its summary.
    pub fn stop(mut self) -> anyhow::Result<EmuSummary> {
        self.stop_inner()
    }

    fn stop_inner(&mut self) -> anyhow::Result<EmuSummary> {
        if let Some(tx) = self.stop_tx.take() {
            let _ = tx.send(());
        }
        match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| anyhow::anyhow!("emulator thread panicked"))?,
            None => anyhow::bail!("emulator already stopped"),
        }
    }
}

impl Drop for EmuHandle {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.stop_inner();
        }
    }
}

/// Starts the emulator on a background thread (its own single-threaded tokio runtime) and
/// returns once the sockets are bound.
pub fn spawn(cfg: EmuConfig) -> anyhow::Result<EmuHandle> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("tokio runtime")?;
    let bound = rt.block_on(bind(&cfg.endpoints))?;
    let local_addrs = bound.local_addrs.clone();
    let status = Arc::new(Mutex::new(EmuStatus::default()));
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let st = status.clone();
    let thread = std::thread::Builder::new()
        .name("vehicle-emu".into())
        .spawn(move || {
            rt.block_on(run_bound(
                cfg,
                bound,
                async move {
                    let _ = stop_rx.await;
                },
                Some(st),
            ))
        })
        .context("spawning the emulator thread")?;
    Ok(EmuHandle {
        local_addrs,
        status,
        stop_tx: Some(stop_tx),
        thread: Some(thread),
    })
}

#[cfg(test)]
#[path = "fuzz.rs"]
mod fuzz;

#[cfg(test)]
mod tests {
    use super::*;
    use mavedge::{Signing, SigningKey};
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::*;

    fn recv_all(sock: &std::net::UdpSocket, until: Instant) -> Vec<(MavHeader, MavMessage)> {
        let mut out = Vec::new();
        let mut buf = [0u8; 2048];
        let mut c = TrafficCounters::default();
        while Instant::now() < until {
            if let Ok((n, _)) = sock.recv_from(&mut buf) {
                out.extend(
                    decode_datagram(&buf[..n], &mut c, None)
                        .into_iter()
                        .map(|f| (f.header, f.msg)),
                );
            }
        }
        out
    }

    #[test]
    fn udpout_streams_heartbeats_in_sim_time_at_speedup() {
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup: 20.0,
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let msgs = recv_all(&client, Instant::now() + Duration::from_millis(600));
        let summary = emu.stop().unwrap();
        let hb: Vec<_> = msgs
            .iter()
            .filter(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
            .collect();
        // ~12 s of simulated time in 0.6 s: about 11 heartbeats (the first at 1 s).
        assert!(
            (8..=13).contains(&hb.len()),
            "{} heartbeats, {summary:?}",
            hb.len()
        );
        assert!(
            hb.iter()
                .all(|(h, _)| h.system_id == 1 && h.component_id == 1)
        );
        let att_times: Vec<u32> = msgs
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::ATTITUDE(a) => Some(a.time_boot_ms),
                _ => None,
            })
            .collect();
        assert!(att_times.windows(2).all(|w| w[1] > w[0]));
        assert!(
            summary.speedup > 15.0 && summary.speedup < 25.0,
            "{summary:?}"
        );
    }

    #[test]
    fn udpin_replies_only_after_the_gcs_spoke() {
        let cfg = EmuConfig {
            endpoints: vec!["udpin:127.0.0.1:0".parse().unwrap()],
            speedup: 50.0,
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let addr = emu.local_addrs[0];
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let silent = recv_all(&client, Instant::now() + Duration::from_millis(150));
        assert!(silent.is_empty(), "nothing before the GCS speaks");
        let mut buf = Vec::new();
        mavedge::encode(
            MavHeader {
                system_id: 255,
                component_id: 190,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            None,
            &mut buf,
        );
        // Garbage first: must not delay the heartbeat behind it.
        client.send_to(&[0xFD, 0xFF, 0x00], addr).unwrap();
        client.send_to(&buf, addr).unwrap();
        let msgs = recv_all(&client, Instant::now() + Duration::from_millis(300));
        assert!(
            msgs.iter()
                .any(|(_, m)| matches!(m, MavMessage::HEARTBEAT(_)))
        );
        let st = emu.status();
        assert_eq!(st.traffic.garbage_datagrams, 1);
        let summary = emu.stop().unwrap();
        assert_eq!(summary.traffic.messages_in, 1);
    }

    fn gcs_hdr(seq: u8) -> MavHeader {
        MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: seq,
        }
    }

    fn frame(m: &MavMessage, signing: Option<&mut Signing>) -> Vec<u8> {
        let mut buf = Vec::new();
        mavedge::encode(gcs_hdr(0), m, signing, &mut buf);
        buf
    }

    fn force_arm() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            param2: crate::autopilot::FORCE_ARM_MAGIC,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    fn disarm() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 0.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    }

    fn wait_for(emu: &EmuHandle, what: impl Fn(&EmuStatus) -> bool) -> bool {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(3) {
            if what(&emu.status()) {
                return true;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        false
    }

    /// The hijack of issue 11: on udpin the first sender with a valid frame is the peer for
    /// good; junk first does not take the lock; a second sender is ignored and counted.
    #[test]
    fn udpin_locks_on_the_first_valid_sender_and_ignores_others() {
        let cfg = EmuConfig {
            endpoints: vec!["udpin:127.0.0.1:0".parse().unwrap()],
            speedup: 20.0,
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let addr = emu.local_addrs[0];
        let gcs = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        let intruder = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        for s in [&gcs, &intruder] {
            s.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        }
        let hb = frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()), None);
        intruder.send_to(&[0xFD, 0x09, 0, 0, 0], addr).unwrap();
        gcs.send_to(&hb, addr).unwrap();
        assert!(!recv_all(&gcs, Instant::now() + Duration::from_millis(300)).is_empty());
        // The intruder speaks valid MAVLink as the same GCS and force-arms: ignored.
        intruder.send_to(&hb, addr).unwrap();
        intruder.send_to(&frame(&force_arm(), None), addr).unwrap();
        assert!(wait_for(&emu, |s| s.traffic.foreign_peer == 2));
        assert!(recv_all(&intruder, Instant::now() + Duration::from_millis(200)).is_empty());
        assert!(!emu.status().armed);
        // The peer itself still commands the vehicle (a fresh heartbeat first: the GCS
        // failsafe has fired in the seconds of vehicle time since the last one).
        gcs.send_to(&hb, addr).unwrap();
        gcs.send_to(&frame(&force_arm(), None), addr).unwrap();
        assert!(wait_for(&emu, |s| s.armed), "{:?}", emu.status());
        let s = emu.stop().unwrap();
        assert_eq!(s.traffic.garbage_datagrams, 1);
        assert_eq!(s.traffic.foreign_peer, 2);
    }

    /// Signing required (key at boot): unsigned, wrongly signed and replayed commands are
    /// ignored, counted, and one STATUSTEXT says so; the key's holder arms; everything the
    /// emulator sends is validly signed.
    #[test]
    fn signing_refuses_unsigned_wrong_and_replayed_commands() {
        let key = SigningKey::from_passphrase("reef");
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup: 20.0,
            signing: Some(key.clone()),
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let addr: SocketAddr = format!("127.0.0.1:{}", emu.local_addrs[0].port())
            .parse()
            .unwrap();
        let mut ours = Signing::new(key.clone(), 0, true);
        let mut wrong = Signing::new(SigningKey::from_passphrase("guess"), 0, true);
        client.send_to(&frame(&force_arm(), None), addr).unwrap();
        client
            .send_to(&frame(&force_arm(), Some(&mut wrong)), addr)
            .unwrap();
        assert!(wait_for(&emu, |s| s.traffic.unsigned_rejected == 1
            && s.traffic.bad_signature == 1));
        assert!(!emu.status().armed);
        let arm = frame(&force_arm(), Some(&mut ours));
        client.send_to(&arm, addr).unwrap();
        assert!(wait_for(&emu, |s| s.armed));
        client
            .send_to(&frame(&disarm(), Some(&mut ours)), addr)
            .unwrap();
        assert!(wait_for(&emu, |s| !s.armed));
        client.send_to(&arm, addr).unwrap();
        assert!(wait_for(&emu, |s| s.traffic.replayed == 1));
        std::thread::sleep(Duration::from_millis(50));
        assert!(!emu.status().armed, "a replayed arm is refused");
        // What the emulator sent: all signed with the key, and one STATUSTEXT about it.
        let mut check = Signing::new(key, 1, true);
        let mut c = TrafficCounters::default();
        let mut texts = Vec::new();
        let mut buf = [0u8; 2048];
        let until = Instant::now() + Duration::from_millis(400);
        while Instant::now() < until {
            if let Ok((n, _)) = client.recv_from(&mut buf) {
                for f in decode_datagram(&buf[..n], &mut c, Some(&mut check)) {
                    assert!(f.signed);
                    if let MavMessage::STATUSTEXT(t) = f.msg {
                        texts.push(t.text.to_str().unwrap().to_string());
                    }
                }
            }
        }
        let s = emu.stop().unwrap();
        assert!(c.messages_in > 10, "{c:?}");
        assert_eq!(c.signing_rejected(), 0, "every frame validly signed: {c:?}");
        let said: Vec<_> = texts
            .iter()
            .filter(|t| t.starts_with("Signing required"))
            .collect();
        assert_eq!(
            said,
            ["Signing required: ignoring unsigned messages"],
            "{texts:?}"
        );
        assert_eq!(
            (
                s.traffic.unsigned_rejected,
                s.traffic.bad_signature,
                s.traffic.replayed
            ),
            (1, 1, 1)
        );
    }

    /// SETUP_SIGNING, as MAVProxy's `signing setup` sends it, installs a key on every link:
    /// from then on unsigned commands are ignored and the frames sent are signed. Refused
    /// while armed; an all-zero key turns signing off again.
    #[test]
    fn setup_signing_installs_and_clears_the_key() {
        let key = SigningKey::from_passphrase("setup");
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup: 20.0,
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let addr: SocketAddr = format!("127.0.0.1:{}", emu.local_addrs[0].port())
            .parse()
            .unwrap();
        let setup = |k: [u8; 32], ts: u64| {
            MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
                initial_timestamp: ts,
                target_system: 1,
                target_component: 1,
                secret_key: k,
            })
        };
        // Armed: refused with ArduPilot's text; the vehicle still takes unsigned commands.
        client.send_to(&frame(&force_arm(), None), addr).unwrap();
        assert!(wait_for(&emu, |s| s.armed));
        client
            .send_to(
                &frame(
                    &setup(key.0, mavedge::signing::wall_clock_timestamp()),
                    None,
                ),
                addr,
            )
            .unwrap();
        let msgs = recv_all(&client, Instant::now() + Duration::from_millis(200));
        assert!(
            msgs.iter()
                .any(|(_, m)| matches!(m, MavMessage::STATUSTEXT(t)
            if t.text.to_str().unwrap() == "ERROR: Won't setup signing when armed"))
        );
        client.send_to(&frame(&disarm(), None), addr).unwrap();
        assert!(wait_for(&emu, |s| !s.armed));
        client
            .send_to(
                &frame(
                    &setup(key.0, mavedge::signing::wall_clock_timestamp()),
                    None,
                ),
                addr,
            )
            .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        client.send_to(&frame(&force_arm(), None), addr).unwrap();
        assert!(wait_for(&emu, |s| s.traffic.unsigned_rejected >= 1));
        assert!(!emu.status().armed);
        let mut ours = Signing::new(key.clone(), 0, true);
        let mut check = Signing::new(key, 1, true);
        let mut c = TrafficCounters::default();
        let mut buf = [0u8; 2048];
        // What was sent before the key took effect may still be in our socket buffer.
        recv_all(&client, Instant::now() + Duration::from_millis(50));
        let until = Instant::now() + Duration::from_millis(200);
        while Instant::now() < until {
            if let Ok((n, _)) = client.recv_from(&mut buf) {
                assert!(
                    decode_datagram(&buf[..n], &mut c, Some(&mut check))
                        .iter()
                        .all(|f| f.signed)
                );
            }
        }
        assert!(c.messages_in > 0 && c.signing_rejected() == 0, "{c:?}");
        client
            .send_to(&frame(&force_arm(), Some(&mut ours)), addr)
            .unwrap();
        assert!(wait_for(&emu, |s| s.armed));
        client
            .send_to(&frame(&disarm(), Some(&mut ours)), addr)
            .unwrap();
        assert!(wait_for(&emu, |s| !s.armed));
        // All zero, signed with the current key: off again, unsigned commands work.
        client
            .send_to(&frame(&setup([0; 32], 0), Some(&mut ours)), addr)
            .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        client.send_to(&frame(&force_arm(), None), addr).unwrap();
        assert!(wait_for(&emu, |s| s.armed));
        emu.stop().unwrap();
    }

    /// Lockstep with signing required: an unsigned (forged) setpoint from the client's ids
    /// does not answer the sample; the signed one does.
    #[test]
    fn lockstep_ignores_a_refused_setpoint() {
        let key = SigningKey([3; 32]);
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let mut cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup: f64::INFINITY,
            lockstep: true,
            signing: Some(key.clone()),
            unix_time_from_wall_clock: false,
            ..Default::default()
        };
        cfg.sim.pos_delay_s = 2.0;
        let emu = spawn(cfg).unwrap();
        let addr: SocketAddr = format!("127.0.0.1:{}", emu.local_addrs[0].port())
            .parse()
            .unwrap();
        let mut ours = Signing::new(key.clone(), 0, true);
        let mut check = Signing::new(key, 1, true);
        let setpoint = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            z: 500,
            target: 1,
            ..Default::default()
        });
        let mut c = TrafficCounters::default();
        let mut buf = [0u8; 2048];
        // Next LOCAL_POSITION_NED time after `after`, within `wall`.
        let mut next_sample = |after: u32, wall: Duration| -> Option<u32> {
            let until = Instant::now() + wall;
            while Instant::now() < until {
                if let Ok((n, _)) = client.recv_from(&mut buf) {
                    for f in decode_datagram(&buf[..n], &mut c, Some(&mut check)) {
                        if let MavMessage::LOCAL_POSITION_NED(p) = f.msg
                            && p.time_boot_ms > after
                        {
                            return Some(p.time_boot_ms);
                        }
                    }
                }
            }
            None
        };
        std::thread::sleep(Duration::from_millis(100));
        for m in [
            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            MavMessage::PARAM_SET(PARAM_SET_DATA {
                param_value: 1.0,
                target_system: 1,
                target_component: 1,
                param_id: "SIM_LOCKSTEP".into(),
                param_type: MavParamType::MAV_PARAM_TYPE_INT8,
            }),
        ] {
            client.send_to(&frame(&m, Some(&mut ours)), addr).unwrap();
        }
        let t1 = next_sample(0, Duration::from_secs(3)).expect("first sample");
        client.send_to(&frame(&setpoint, None), addr).unwrap();
        assert_eq!(
            next_sample(t1, Duration::from_millis(400)),
            None,
            "held: the forged answer does not count"
        );
        client
            .send_to(&frame(&setpoint, Some(&mut ours)), addr)
            .unwrap();
        let t2 = next_sample(t1, Duration::from_secs(1)).expect("the signed answer releases it");
        assert!(t2 > t1);
        let s = emu.stop().unwrap();
        assert_eq!(s.traffic.unsigned_rejected, 1);
        assert_eq!(s.lockstep_timeouts, 0);
    }

    /// A scripted lockstep client: announces itself, asks for 20 Hz odometry, force-arms on
    /// the first sample and steers north to x = 5 m, answering each sample with one
    /// MANUAL_CONTROL after `delay(k)`. Returns the first `n` samples bit for bit.
    fn fly_lockstep(
        speedup: f64,
        n: usize,
        delay: impl Fn(usize) -> Duration,
    ) -> (Vec<[u32; 4]>, EmuSummary) {
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup,
            lockstep: true,
            unix_time_from_wall_clock: false,
            ..Default::default()
        };
        cfg.sim.pos_delay_s = 2.0;
        let emu = spawn(cfg).unwrap();
        let emu_addr: SocketAddr = format!("127.0.0.1:{}", emu.local_addrs[0].port())
            .parse()
            .unwrap();
        let mut seq = 0u8;
        let mut send = |m: MavMessage| {
            let mut buf = Vec::new();
            mavedge::encode(
                MavHeader {
                    system_id: 255,
                    component_id: 190,
                    sequence: seq,
                },
                &m,
                None,
                &mut buf,
            );
            seq = seq.wrapping_add(1);
            client.send_to(&buf, emu_addr).unwrap();
        };
        let gcs_heartbeat = || {
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_GCS,
                autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                ..Default::default()
            })
        };
        let mut buf = [0u8; 2048];
        let mut c = TrafficCounters::default();
        let mut samples = Vec::new();
        let mut announced = false;
        for _ in 0..100_000 {
            if samples.len() >= n {
                break;
            }
            let Ok((len, _)) = client.recv_from(&mut buf) else {
                continue;
            };
            for f in decode_datagram(&buf[..len], &mut c, None) {
                let m = f.msg;
                match m {
                    MavMessage::HEARTBEAT(_) if !announced => {
                        announced = true;
                        send(gcs_heartbeat());
                        send(MavMessage::PARAM_SET(PARAM_SET_DATA {
                            param_value: 1.0,
                            target_system: 1,
                            target_component: 1,
                            param_id: "SIM_LOCKSTEP".into(),
                            param_type: MavParamType::MAV_PARAM_TYPE_INT8,
                        }));
                        send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                            param1: LOCAL_POSITION_NED_DATA::ID as f32,
                            param2: 50_000.0,
                            target_system: 1,
                            target_component: 1,
                            ..Default::default()
                        }));
                    }
                    MavMessage::LOCAL_POSITION_NED(p) => {
                        let k = samples.len();
                        samples.push([
                            p.time_boot_ms,
                            p.x.to_bits(),
                            p.y.to_bits(),
                            p.vx.to_bits(),
                        ]);
                        std::thread::sleep(delay(k));
                        if k == 0 {
                            send(MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                                command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                                param1: 1.0,
                                param2: crate::autopilot::FORCE_ARM_MAGIC,
                                target_system: 1,
                                target_component: 1,
                                ..Default::default()
                            }));
                        }
                        if k % 20 == 0 {
                            send(gcs_heartbeat());
                        }
                        let x = ((5.0 - p.x) * 300.0).clamp(-1000.0, 1000.0) as i16;
                        send(MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                            x,
                            z: 500,
                            target: 1,
                            ..Default::default()
                        }));
                    }
                    _ => {}
                }
            }
        }
        let summary = emu.stop().unwrap();
        (samples, summary)
    }

    /// Lockstep: the same client flies bit for bit the same samples as fast as possible,
    /// paced at 30x, and when it answers late (as on a loaded machine).
    #[test]
    fn lockstep_flies_the_same_at_any_speedup_and_answer_time() {
        let n = 120;
        let (fast, s1) = fly_lockstep(f64::INFINITY, n, |_| Duration::ZERO);
        assert_eq!(fast.len(), n);
        assert_eq!(s1.lockstep_timeouts, 0, "{s1:?}");
        assert!(
            fast.windows(2).all(|w| w[1][0] - w[0][0] == 50),
            "one sample each 50 ms of vehicle time: {:?}",
            fast.iter().map(|s| s[0]).take(12).collect::<Vec<_>>()
        );
        assert_eq!((fast[0][0] - 1000) % 50, 0, "sampled on boot + k·50 ms");
        let x_end = f32::from_bits(fast[n - 1][1]);
        assert!(x_end > 1.0, "the setpoints moved the vehicle: x = {x_end}");
        let (paced, s2) = fly_lockstep(30.0, n, |_| Duration::ZERO);
        assert_eq!(s2.lockstep_timeouts, 0, "{s2:?}");
        assert_eq!(paced, fast, "paced at 30x");
        let (late, s3) = fly_lockstep(f64::INFINITY, n, |k| {
            Duration::from_micros((k as u64 * 7919) % 3000)
        });
        assert_eq!(s3.lockstep_timeouts, 0, "{s3:?}");
        assert_eq!(late, fast, "answers 0..3 ms late");
    }

    /// Without a client's answer the emulator runs free after the timeout and says so.
    #[test]
    fn lockstep_without_a_client_runs_free_after_the_timeout_and_says_so() {
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        let cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup: 20.0,
            lockstep: true,
            lockstep_timeout_s: 0.3,
            unix_time_from_wall_clock: false,
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let msgs = recv_all(&client, Instant::now() + Duration::from_millis(1200));
        let summary = emu.stop().unwrap();
        let texts: Vec<String> = msgs
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_string()),
                _ => None,
            })
            .collect();
        assert_eq!(
            texts
                .iter()
                .filter(|t| t.starts_with("Lockstep: no client"))
                .count(),
            1,
            "{texts:?}"
        );
        assert_eq!(summary.lockstep_timeouts, 1);
        assert!(
            summary.sim_time_s > 2.0,
            "ran on after the wait: {summary:?}"
        );
    }

    /// Lockstep only where it was offered: to an emulator started without it, a client's
    /// PARAM_SET SIM_LOCKSTEP = 1 is refused (the parameter stays 0, a STATUSTEXT says why),
    /// and its clock never waits for that client's setpoints.
    #[test]
    fn without_lockstep_a_client_cannot_hold_the_clock() {
        let client = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        client
            .set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let mut cfg = EmuConfig {
            endpoints: vec![Endpoint::udpout(client.local_addr().unwrap())],
            speedup: 50.0,
            unix_time_from_wall_clock: false,
            ..Default::default()
        };
        cfg.sim.pos_delay_s = 0.0;
        let emu = spawn(cfg).unwrap();
        let addr: SocketAddr = format!("127.0.0.1:{}", emu.local_addrs[0].port())
            .parse()
            .unwrap();
        let mut buf = [0u8; 2048];
        let mut c = TrafficCounters::default();
        let mut announced = false;
        let (mut value, mut denied) = (None, Vec::new());
        let mut samples: Vec<u32> = Vec::new();
        for _ in 0..2_000 {
            if samples.len() >= 40 && value.is_some() && !denied.is_empty() {
                break;
            }
            let Ok((n, _)) = client.recv_from(&mut buf) else {
                continue;
            };
            for f in decode_datagram(&buf[..n], &mut c, None) {
                match f.msg {
                    MavMessage::HEARTBEAT(_) if !announced => {
                        announced = true;
                        for m in [
                            MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
                            MavMessage::PARAM_SET(PARAM_SET_DATA {
                                param_value: 1.0,
                                target_system: 1,
                                target_component: 1,
                                param_id: "SIM_LOCKSTEP".into(),
                                param_type: MavParamType::MAV_PARAM_TYPE_INT8,
                            }),
                            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                                command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                                param1: LOCAL_POSITION_NED_DATA::ID as f32,
                                param2: 50_000.0,
                                target_system: 1,
                                target_component: 1,
                                ..Default::default()
                            }),
                        ] {
                            client.send_to(&frame(&m, None), addr).unwrap();
                        }
                    }
                    MavMessage::PARAM_VALUE(v)
                        if v.param_id.to_str().unwrap() == "SIM_LOCKSTEP" =>
                    {
                        value = Some(v.param_value);
                    }
                    MavMessage::STATUSTEXT(t) => {
                        let t = t.text.to_str().unwrap().to_string();
                        if t.starts_with("Param write denied") {
                            denied.push(t);
                        }
                    }
                    // Never answered with a setpoint.
                    MavMessage::LOCAL_POSITION_NED(p) if value.is_some() => {
                        samples.push(p.time_boot_ms)
                    }
                    _ => {}
                }
            }
        }
        let s = emu.stop().unwrap();
        assert_eq!(value, Some(0.0), "the refused PARAM_SET is answered with 0");
        assert_eq!(denied, ["Param write denied (SIM_LOCKSTEP): no --lockstep"]);
        assert!(samples.len() >= 40, "{} samples, {s:?}", samples.len());
        assert!(samples.windows(2).all(|w| w[1] > w[0]));
        assert_eq!((s.lockstep_holds, s.lockstep_timeouts), (0, 0), "{s:?}");
    }

    #[test]
    fn stops_at_max_sim_time_as_fast_as_possible() {
        let cfg = EmuConfig {
            endpoints: vec!["udpin:127.0.0.1:0".parse().unwrap()],
            speedup: f64::INFINITY,
            max_sim_time_s: Some(30.0),
            ..Default::default()
        };
        let emu = spawn(cfg).unwrap();
        let t0 = Instant::now();
        while !emu.is_finished() {
            assert!(t0.elapsed() < Duration::from_secs(20));
            std::thread::sleep(Duration::from_millis(5));
        }
        let s = emu.stop().unwrap();
        assert!((s.sim_time_s - 30.0).abs() < 0.01, "{s:?}");
        assert_eq!(s.physics_steps, 12_000);
    }
}
