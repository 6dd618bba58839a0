//! Link and process faults, end to end: the emulator, the companion and the fault relay
//! (`subsweep-relay`) as separate processes over real UDP, the emulator paced against the
//! wall clock and no lockstep (`companion run --no-lockstep`), as with a real vehicle.
//!
//! The vehicle's side is watched by a listener on a second emulator endpoint (HEARTBEAT
//! armed flag, STATUSTEXT, LOCAL_POSITION_NED), which never sends: it is no GCS and feeds
//! no failsafe. The companion's side is read from its telemetry.tlog (every frame sent
//! and received, with wall-clock timestamps) and its outputs.
//!
//! ArduSub's failsafes as emulated (`ArduSub/failsafe.cpp`): no pilot input for
//! FS_PILOT_TIMEOUT (3 s) → "Lost manual control", neutral controls and, with
//! FS_PILOT_INPUT = 2 (default), disarm; no GCS heartbeat for FS_GCS_TIMEOUT (5 s) →
//! "MYGCS: 255, heartbeat lost" (and its action only if still armed).
//!
//! The long runs (box and left mission at real time through 0–100 ms and 20 % loss, and
//! memory under a flood) are `scripts/faults`.

mod common;

use common::{ChildGuard, bin, free_udp_port, repo_root};
use mavlink::dialects::ardupilotmega::MavMessage;
use serde_json::Value;
use std::net::UdpSocket;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Missions are CPU-heavy (2-core CI): one at a time.
static HEAVY: Mutex<()> = Mutex::new(());

/// Emulator pace of the mission tests: 10 simulated seconds per wall second keeps each
/// well under a minute and the loop's wall-clock latency (≈ 1 ms = 10 ms of vehicle time)
/// far below a control period.
const SPEEDUP: f64 = 10.0;

/// Seconds after boot before the emulator has a position (ArduSub SITL: ~41): short, the
/// start-up is not under test here.
const POS_DELAY_S: &str = "2";

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .unwrap()
        .as_micros() as u64
}

/// The relay binary (package `faultrelay`), built on demand like `common::bin`.
fn relay_bin() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    let profile_dir = exe.parent().unwrap().parent().unwrap().to_path_buf();
    let path = profile_dir.join("subsweep-relay");
    if !path.exists() {
        let mut cmd = Command::new(env!("CARGO"));
        cmd.args(["build", "-p", "faultrelay", "--bin", "subsweep-relay"]);
        if profile_dir.file_name().and_then(|s| s.to_str()) == Some("release") {
            cmd.arg("--release");
        }
        let status = cmd.current_dir(repo_root()).status().expect("cargo build");
        assert!(status.success(), "building subsweep-relay failed");
    }
    path
}

/// What the listener saw, in arrival order.
#[derive(Debug, Clone)]
enum Ev {
    Heartbeat { armed: bool },
    Text(String),
    Pos { time_boot_ms: u32, z_m: f32 },
}

#[derive(Debug, Clone)]
struct Rec {
    wall_us: u64,
    ev: Ev,
}

/// Records everything the emulator sends to one endpoint.
struct Listener {
    port: u16,
    events: Arc<Mutex<Vec<Rec>>>,
    stop: Arc<AtomicBool>,
}

impl Listener {
    fn start() -> Listener {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .unwrap();
        let port = socket.local_addr().unwrap().port();
        let events = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (ev, st) = (events.clone(), stop.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !st.load(Ordering::Relaxed) {
                let Ok((n, _)) = socket.recv_from(&mut buf) else {
                    continue;
                };
                let wall_us = unix_us();
                let mut r = mavlink::MavlinkReader::new(&buf[..n]);
                while let Ok((h, m)) = r.read_any_message::<MavMessage>() {
                    if h.system_id != 1 {
                        continue;
                    }
                    let e = match m {
                        MavMessage::HEARTBEAT(hb) => Ev::Heartbeat {
                            armed: hb.base_mode.bits() & 128 != 0,
                        },
                        MavMessage::STATUSTEXT(t) => {
                            Ev::Text(t.text.to_str().unwrap_or("").trim_end().to_string())
                        }
                        MavMessage::LOCAL_POSITION_NED(p) => Ev::Pos {
                            time_boot_ms: p.time_boot_ms,
                            z_m: p.z,
                        },
                        _ => continue,
                    };
                    ev.lock().unwrap().push(Rec { wall_us, ev: e });
                }
            }
        });
        Listener { port, events, stop }
    }

    fn events(&self) -> Vec<Rec> {
        self.events.lock().unwrap().clone()
    }
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
    }
}

/// Vehicle time bracket [last position before, first position after] of event `i`, ms.
fn vehicle_time(evs: &[Rec], i: usize) -> (u32, u32) {
    let before = evs[..i]
        .iter()
        .rev()
        .find_map(|r| match r.ev {
            Ev::Pos { time_boot_ms, .. } => Some(time_boot_ms),
            _ => None,
        })
        .expect("a position before");
    let after = evs[i..]
        .iter()
        .find_map(|r| match r.ev {
            Ev::Pos { time_boot_ms, .. } => Some(time_boot_ms),
            _ => None,
        })
        .expect("a position after");
    (before, after)
}

fn find_text(evs: &[Rec], from: usize, pred: impl Fn(&str) -> bool) -> Option<usize> {
    (from..evs.len()).find(|&i| matches!(&evs[i].ev, Ev::Text(t) if pred(t)))
}

fn find_heartbeat(evs: &[Rec], from: usize, armed: bool) -> Option<usize> {
    (from..evs.len()).find(|&i| matches!(evs[i].ev, Ev::Heartbeat { armed: a } if a == armed))
}

/// The emulator, paced at `speedup`: udpin on `port` for the companion (or the relay),
/// udpout to the listener with LOCAL_POSITION_NED at 10 Hz there.
fn emulator(
    port: u16,
    listener: &Listener,
    speedup: f64,
    dir: &Path,
    extra: &[&str],
) -> ChildGuard {
    let log = std::fs::File::create(dir.join("emulator.log")).unwrap();
    ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args(["--out", &format!("udpin:127.0.0.1:{port}")])
            .args(["--out", &format!("udpout:127.0.0.1:{}", listener.port)])
            .args([
                "--speedup",
                &speedup.to_string(),
                "--pos-delay",
                POS_DELAY_S,
            ])
            .args(["--set", "SR1_POSITION=10"])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start vehicle-emu"),
    )
}

/// The relay between `listen` (the companion's side) and the emulator's `forward` port.
fn relay(listen: u16, forward: u16, stats: &Path, faults: &[&str]) -> ChildGuard {
    ChildGuard(
        Command::new(relay_bin())
            .args(["--listen", &format!("127.0.0.1:{listen}")])
            .args(["--forward", &format!("127.0.0.1:{forward}")])
            .arg("--stats")
            .arg(stats)
            .args(faults)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start subsweep-relay"),
    )
}

fn signal(child: &ChildGuard, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.0.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok, "kill {sig}");
}

/// Stops the relay with SIGTERM and reads its statistics.
fn stop_relay(mut r: ChildGuard, stats: &Path) -> Value {
    signal(&r, "-TERM");
    let status = r.0.wait().unwrap();
    assert!(status.success(), "relay: {status:?}");
    serde_json::from_str(&std::fs::read_to_string(stats).unwrap()).unwrap()
}

/// A lawnmower of `sweeps` north-south sweeps `len` m long, 1 m apart, as plan.json.
fn lawnmower(dir: &Path, sweeps: usize, len: f64) -> PathBuf {
    let mut path = Vec::new();
    for i in 0..sweeps {
        let y = 0.5 + i as f64;
        let (a, b) = if i % 2 == 0 {
            (0.5, len - 0.5)
        } else {
            (len - 0.5, 0.5)
        };
        path.push([a, y]);
        path.push([b, y]);
    }
    let sweep_m = sweeps as f64 * (len - 1.0);
    let plan = serde_json::json!({
        "workspace": {"name": "box", "footprint_m": 1.0,
            "boundary": [[0.0, 0.0], [len, 0.0], [len, sweeps as f64], [0.0, sweeps as f64]],
            "obstacles": []},
        "decomposition": "none", "transitions": "straight", "num_sweeps": sweeps,
        "num_turns": sweeps - 1, "sweep_length_m": sweep_m,
        "transition_length_m": (sweeps - 1) as f64, "path_length_m": sweep_m + (sweeps - 1) as f64,
        "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
        "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
    });
    let p = dir.join("plan-in.json");
    std::fs::write(&p, serde_json::to_string(&plan).unwrap()).unwrap();
    p
}

/// `companion run` of `plan` to udpout `port`, without lockstep.
fn companion(plan: &Path, port: u16, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(bin("companion"));
    cmd.arg("run")
        .arg("--plan")
        .arg(plan)
        .args(["--connect", &format!("udpout:127.0.0.1:{port}")])
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--no-lockstep", "--max-time", "300"])
        .args(extra);
    cmd
}

/// Spawns the companion with its stdout and stderr in files of `dir`.
fn spawn_companion(mut cmd: Command, dir: &Path) -> ChildGuard {
    let out = std::fs::File::create(dir.join("companion.stdout")).unwrap();
    let err = std::fs::File::create(dir.join("companion.log")).unwrap();
    ChildGuard(
        cmd.stdout(out)
            .stderr(err)
            .spawn()
            .expect("start companion"),
    )
}

fn read(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name)).unwrap_or_default()
}

/// Waits until control.csv has more than `rows` rows (the mission is flying).
fn wait_flying(child: &mut ChildGuard, out: &Path, rows: usize, dir: &Path) {
    let csv = out.join("control.csv");
    let start = Instant::now();
    loop {
        let n = std::fs::read_to_string(&csv)
            .map(|s| s.lines().count())
            .unwrap_or(0);
        if n > rows {
            return;
        }
        if let Some(status) = child.0.try_wait().unwrap() {
            panic!(
                "companion ended before flying ({status:?}): {}",
                read(dir, "companion.log")
            );
        }
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "never started flying: {}",
            read(dir, "companion.log")
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn wait_exit(child: &mut ChildGuard, limit: Duration, dir: &Path) -> std::process::ExitStatus {
    let start = Instant::now();
    loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            return s;
        }
        assert!(
            start.elapsed() < limit,
            "companion still running after {limit:?}: {}",
            read(dir, "companion.log")
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn report(out: &Path) -> Value {
    let p = out.join("report.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

/// The companion's tlog as (unix µs, sent by us, message).
fn tlog(out: &Path) -> Vec<(u64, bool, MavMessage)> {
    let bytes = std::fs::read(out.join("telemetry.tlog")).unwrap();
    companion::tlog::read_frames(&bytes)
        .unwrap()
        .into_iter()
        .filter_map(|(us, f)| {
            let (h, m) = mavlink::MavlinkReader::new(&f[..])
                .read_any_message::<MavMessage>()
                .ok()?;
            Some((us, h.system_id == 255, m))
        })
        .collect()
}

fn is_neutral(m: &MavMessage) -> bool {
    matches!(m, MavMessage::MANUAL_CONTROL(c) if c.x == 0 && c.y == 0 && c.z == 500 && c.r == 0)
}

struct BlackoutRun {
    status: std::process::ExitStatus,
    out: PathBuf,
    dir: tempfile::TempDir,
    listener_events: Vec<Rec>,
    relay_stats: Value,
}

/// The box (6 sweeps of 10 m) through the relay; a 3 s blackout (SIGUSR1) once the
/// mission has flown 1000 control steps (50 s of vehicle time).
fn fly_through_a_blackout(policy: &str) -> BlackoutRun {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = lawnmower(dir.path(), 6, 10.0);
    let out = dir.path().join("run");
    let (emu_port, relay_port) = (free_udp_port(), free_udp_port());
    let listener = Listener::start();
    let _emu = emulator(emu_port, &listener, SPEEDUP, dir.path(), &[]);
    let stats = dir.path().join("relay.json");
    let r = relay(relay_port, emu_port, &stats, &["--signal-blackout", "3"]);
    let mut c = spawn_companion(
        companion(
            &plan,
            relay_port,
            &out,
            &["--after-failsafe-disarm", policy],
        ),
        dir.path(),
    );
    wait_flying(&mut c, &out, 1000, dir.path());
    signal(&r, "-USR1");
    let status = wait_exit(&mut c, Duration::from_secs(120), dir.path());
    let relay_stats = stop_relay(r, &stats);
    BlackoutRun {
        status,
        out,
        listener_events: listener.events(),
        dir,
        relay_stats,
    }
}

/// What both policies share: the companion's neutral within its odometry watchdog of the
/// blackout's start, and the emulator's failsafes acting as ArduSub's.
fn assert_blackout_handled_as_ardusub_would(b: &BlackoutRun) -> usize {
    let w = &b.relay_stats["blackouts"][0];
    assert_eq!(w["on_demand"], true, "{}", b.relay_stats);
    let (start_us, end_us) = (
        w["start_unix_us"].as_u64().unwrap(),
        w["end_unix_us"].as_u64().unwrap(),
    );
    assert!(
        b.relay_stats["up"]["stats"]["blacked_out"]
            .as_u64()
            .unwrap()
            > 0
    );
    assert!(
        b.relay_stats["down"]["stats"]["blacked_out"]
            .as_u64()
            .unwrap()
            > 0
    );

    // The companion: its last sample before the blackout, its answer, then neutral
    // keep-alives only, the first within odometry_loss_s (0.8 s) of the last sample plus
    // one receive tick (0.1 s) and one keep-alive period (0.1 s): within 1 s of the blackout.
    // Nothing reaches the companion while the relay is blacked out, so the last sample before
    // the blackout is the last one received before it ends: a datagram the relay forwarded just
    // before it went dark can be logged a few ms after the blackout's start.
    let frames = tlog(&b.out);
    let last_pos = frames
        .iter()
        .rposition(|(us, ours, m)| {
            !ours && *us < end_us && matches!(m, MavMessage::LOCAL_POSITION_NED(_))
        })
        .expect("a position before the blackout");
    let (last_pos_us, _, last_pos_msg) = &frames[last_pos];
    let MavMessage::LOCAL_POSITION_NED(p) = last_pos_msg else {
        unreachable!()
    };
    let last_input_vehicle_ms = p.time_boot_ms;
    let mut setpoints = frames[last_pos + 1..]
        .iter()
        .filter(|(_, ours, m)| *ours && matches!(m, MavMessage::MANUAL_CONTROL(_)));
    let answer = setpoints.next().expect("the answer to the last sample");
    assert!(
        !is_neutral(&answer.2),
        "mid-sweep the controller's setpoint is not neutral"
    );
    let neutral = setpoints.next().expect("a keep-alive");
    assert!(is_neutral(&neutral.2), "{:?}", neutral.2);
    let after_sample_s = (neutral.0 - last_pos_us) as f64 / 1e6;
    let after_blackout_s = neutral.0 as f64 / 1e6 - start_us as f64 / 1e6;
    eprintln!(
        "neutral {after_sample_s:.3} s after the last sample, {after_blackout_s:.3} s after the blackout began"
    );
    assert!(
        (0.8..=1.0).contains(&after_sample_s),
        "neutral {after_sample_s:.3} s after the last sample"
    );
    let in_flight_s = (*last_pos_us as f64 - start_us as f64).max(0.0) / 1e6;
    assert!(
        after_blackout_s <= 1.0 + in_flight_s,
        "{after_blackout_s:.3} s after the blackout began (last sample {in_flight_s:.3} s after it)"
    );
    let log = read(b.dir.path(), "companion.log");
    assert!(
        log.contains("no LOCAL_POSITION_NED for"),
        "odometry watchdog: {log}"
    );

    // The vehicle: armed into the blackout, "Lost manual control" FS_PILOT_TIMEOUT (3 s)
    // after the last input, disarmed with it; "MYGCS: 255, heartbeat lost" 5–5.33 s after
    // the last GCS heartbeat (ArduSub's 3 Hz check), no GCS action (already disarmed).
    let evs = &b.listener_events;
    let first_in = evs.iter().position(|r| r.wall_us >= start_us).unwrap();
    assert!(
        evs[..first_in]
            .iter()
            .rev()
            .find_map(|r| match r.ev {
                Ev::Heartbeat { armed } => Some(armed),
                _ => None,
            })
            .unwrap(),
        "armed before the blackout"
    );
    let lost =
        find_text(evs, first_in, |t| t == "Lost manual control").expect("Lost manual control");
    let (lo, hi) = vehicle_time(evs, lost);
    let (lo_s, hi_s) = (
        (lo as f64 - last_input_vehicle_ms as f64) / 1000.0,
        (hi as f64 - last_input_vehicle_ms as f64) / 1000.0,
    );
    eprintln!("Lost manual control {lo_s:.2}–{hi_s:.2} s (vehicle) after the last input");
    assert!(
        lo_s <= 3.05 && (2.95..=3.3).contains(&hi_s),
        "[{lo_s}, {hi_s}]"
    );
    assert!(evs[lost].wall_us < end_us, "during the blackout");
    let disarmed = find_heartbeat(evs, lost, false).expect("disarmed");
    assert!(
        find_heartbeat(evs, first_in, false).unwrap() >= disarmed,
        "not disarmed before the failsafe"
    );
    let gcs = find_text(evs, first_in, |t| t == "MYGCS: 255, heartbeat lost")
        .expect("GCS heartbeat lost");
    let (glo, ghi) = vehicle_time(evs, gcs);
    let (glo_s, ghi_s) = (
        (glo as f64 - last_input_vehicle_ms as f64) / 1000.0,
        (ghi as f64 - last_input_vehicle_ms as f64) / 1000.0,
    );
    eprintln!("MYGCS: 255, heartbeat lost {glo_s:.2}–{ghi_s:.2} s (vehicle) after the last input");
    // The last GCS heartbeat went out up to 1 s before the last input (1 Hz).
    assert!(glo_s <= 5.4 && ghi_s >= 4.0, "[{glo_s}, {ghi_s}]");
    disarmed
}

#[test]
fn a_blackout_mid_mission_is_met_with_neutral_and_ardusubs_failsafes_and_aborts_by_default() {
    let b = fly_through_a_blackout("abort");
    let disarmed = assert_blackout_handled_as_ardusub_would(&b);
    assert_eq!(
        b.status.code(),
        Some(2),
        "{}",
        read(b.dir.path(), "companion.log")
    );
    let stdout = read(b.dir.path(), "companion.stdout");
    let last = stdout.lines().last().unwrap_or("");
    assert!(
        last.contains("ABORTED: the vehicle's failsafe disarmed it across a link gap"),
        "{last}"
    );
    let r = report(&b.out);
    assert_eq!(r["completed"], false);
    assert_eq!(r["ending"]["kind"], "aborted");
    assert!(
        r["ending"]["reason"]
            .as_str()
            .unwrap()
            .ends_with("after_failsafe_disarm = abort"),
        "{}",
        r["ending"]
    );
    // It stayed disarmed: the companion did not re-arm.
    assert!(
        find_heartbeat(&b.listener_events, disarmed, true).is_none(),
        "re-armed"
    );
}

#[test]
fn a_blackout_mid_mission_resumes_in_alt_hold_when_configured_and_completes() {
    let b = fly_through_a_blackout("resume");
    let disarmed = assert_blackout_handled_as_ardusub_would(&b);
    let log = read(b.dir.path(), "companion.log");
    assert!(
        matches!(b.status.code(), Some(0 | 3)),
        "{:?}: {log}",
        b.status
    );
    assert!(log.contains("resuming the mission"), "{log}");
    let r = report(&b.out);
    assert_eq!(r["completed"], true, "{r}");
    assert_eq!(r["failsafe_resumes"], 1, "{r}");
    let coverage = r["coverage"].as_f64().unwrap();
    eprintln!(
        "resumed: coverage {coverage:.3}, mission time {} s, funnel violations {}",
        r["mission_time_s"], r["funnel_violations"]
    );
    assert!(coverage >= 0.9, "coverage {coverage}");
    // Re-armed after the failsafe, and back at the survey depth (2 m) before the end.
    let evs = &b.listener_events;
    let rearmed = find_heartbeat(evs, disarmed, true).expect("re-armed");
    let z_max = evs[rearmed..]
        .iter()
        .filter_map(|r| match r.ev {
            Ev::Pos { z_m, .. } => Some(z_m),
            _ => None,
        })
        .fold(f32::MIN, f32::max);
    assert!(
        z_max >= 1.9,
        "dived back: deepest {z_max} m after re-arming"
    );
}

/// Depth the listener saw at vehicle times in [from_ms, to_ms].
fn depths(evs: &[Rec], from_ms: u32, to_ms: u32) -> Vec<(u32, f32)> {
    evs.iter()
        .filter_map(|r| match r.ev {
            Ev::Pos { time_boot_ms, z_m } if (from_ms..=to_ms).contains(&time_boot_ms) => {
                Some((time_boot_ms, z_m))
            }
            _ => None,
        })
        .collect()
}

/// Flies the box straight to the emulator and kills the companion (SIGKILL: no
/// wind-down, its tlog cut mid-buffer) mid-sweep; returns the listener's events after
/// `vehicle_s` more seconds of vehicle time, and the vehicle-time bracket of the
/// companion's last input, ms (and the first event after the kill): the kill's wall time between two listener positions, less
/// one control period (50 ms) at the low end.
fn kill_the_companion(params: &[&str], vehicle_s: f64) -> (Vec<Rec>, usize, (u32, u32)) {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = lawnmower(dir.path(), 6, 10.0);
    let out = dir.path().join("run");
    let port = free_udp_port();
    let listener = Listener::start();
    let sets: Vec<&str> = params.iter().flat_map(|p| ["--set", p]).collect();
    let _emu = emulator(port, &listener, SPEEDUP, dir.path(), &sets);
    let mut c = spawn_companion(companion(&plan, port, &out, &[]), dir.path());
    wait_flying(&mut c, &out, 1000, dir.path());
    let kill_us = unix_us();
    c.0.kill().unwrap();
    c.0.wait().unwrap();
    std::thread::sleep(Duration::from_secs_f64(vehicle_s / SPEEDUP));
    let evs = listener.events();
    let at = evs.iter().position(|r| r.wall_us > kill_us).unwrap();
    let (lo, hi) = vehicle_time(&evs, at);
    (evs, at, (lo.saturating_sub(50), hi))
}

/// Seconds from the last input (bracket `input`) to an event (bracket `ev`), ms → s:
/// the shortest and longest the interval can be.
fn interval_s(input: (u32, u32), ev: (u32, u32)) -> (f64, f64) {
    (
        (ev.0 as f64 - input.1 as f64) / 1000.0,
        (ev.1 as f64 - input.0 as f64) / 1000.0,
    )
}

#[test]
fn a_killed_companion_leaves_the_vehicle_to_ardusubs_pilot_input_failsafe() {
    let (evs, killed, input) = kill_the_companion(&[], 20.0);
    // (ArduSub's timer runs from boot: the vehicle reported it once before we armed.)
    let lost =
        find_text(&evs, killed, |t| t == "Lost manual control").expect("Lost manual control");
    let (lo, hi) = interval_s(input, vehicle_time(&evs, lost));
    eprintln!("Lost manual control {lo:.2}–{hi:.2} s (vehicle) after the last input");
    // FS_PILOT_TIMEOUT = 3 s, checked at 50 Hz; the bracket is ~0.25 s wide.
    assert!(lo <= 3.05 && hi >= 2.98 && hi - lo <= 0.4, "[{lo}, {hi}]");
    let armed_before = (0..lost).rev().find_map(|i| match evs[i].ev {
        Ev::Heartbeat { armed } => Some(armed),
        _ => None,
    });
    assert_eq!(armed_before, Some(true));
    let disarmed = find_heartbeat(&evs, lost, false).expect("disarmed by the failsafe");
    let (dlo, _) = interval_s(input, vehicle_time(&evs, disarmed));
    assert!(
        dlo <= 4.1,
        "disarmed with the failsafe (by the next 1 Hz heartbeat): {dlo}"
    );
    // ALT_HOLD held the depth through the 3 s the last input stood.
    let t_lost = vehicle_time(&evs, lost);
    let held = depths(&evs, input.1, t_lost.0);
    let (zmin, zmax) = held.iter().fold((f32::MAX, f32::MIN), |(a, b), (_, z)| {
        (a.min(*z), b.max(*z))
    });
    eprintln!("depth until the failsafe: {zmin:.3}–{zmax:.3} m");
    assert!(held.len() >= 20 && zmax - zmin <= 0.1, "{held:?}");
    // Disarmed, the slightly buoyant vehicle (1.2 N) drifts up slowly.
    let drift = depths(&evs, t_lost.1, t_lost.1 + 15_000);
    let (t0, z0) = drift[0];
    let (t1, z1) = *drift.last().unwrap();
    let rate = (z0 - z1) as f64 / ((t1 - t0) as f64 / 1000.0);
    eprintln!(
        "disarmed: rises {rate:.3} m/s ({z0:.2} → {z1:.2} m in {:.1} s)",
        (t1 - t0) as f64 / 1000.0
    );
    assert!(rate > 0.0 && rate < 0.3, "{rate}");
}

#[test]
fn a_killed_companion_with_failsafes_set_to_hold_leaves_the_vehicle_holding_depth() {
    // FS_PILOT_INPUT = 1 (warn: neutral controls, no disarm) and FS_GCS_ENABLE = 3 (enter
    // depth hold): the vehicle stays armed in ALT_HOLD and holds its depth.
    let (evs, killed, input) = kill_the_companion(&["FS_PILOT_INPUT=1", "FS_GCS_ENABLE=3"], 20.0);
    let lost =
        find_text(&evs, killed, |t| t == "Lost manual control").expect("Lost manual control");
    let (lo, hi) = interval_s(input, vehicle_time(&evs, lost));
    assert!(lo <= 3.05 && hi >= 2.98, "[{lo}, {hi}]");
    let gcs =
        find_text(&evs, killed, |t| t == "MYGCS: 255, heartbeat lost").expect("GCS heartbeat lost");
    let (glo, ghi) = interval_s(input, vehicle_time(&evs, gcs));
    eprintln!("MYGCS: 255, heartbeat lost {glo:.2}–{ghi:.2} s (vehicle) after the last input");
    // 5–5.33 s after the last GCS heartbeat, which went out up to 1 s before the kill.
    assert!(glo <= 5.4 && ghi >= 4.0, "[{glo}, {ghi}]");
    assert!(find_heartbeat(&evs, lost, false).is_none(), "stays armed");
    let held = depths(&evs, input.1, u32::MAX);
    let (zmin, zmax) = held.iter().fold((f32::MAX, f32::MIN), |(a, b), (_, z)| {
        (a.min(*z), b.max(*z))
    });
    eprintln!(
        "depth over {:.0} s after the kill: {zmin:.3}–{zmax:.3} m",
        (held.last().unwrap().0 - input.1) as f64 / 1000.0
    );
    assert!(held.len() >= 150 && zmax - zmin <= 0.1, "{zmin} {zmax}");
}

#[test]
fn a_killed_emulator_ends_the_mission_within_the_heartbeat_timeout_with_every_output() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = lawnmower(dir.path(), 6, 10.0);
    let out = dir.path().join("run");
    let port = free_udp_port();
    let listener = Listener::start();
    let mut emu = emulator(port, &listener, SPEEDUP, dir.path(), &[]);
    let mut c = spawn_companion(companion(&plan, port, &out, &[]), dir.path());
    wait_flying(&mut c, &out, 500, dir.path());
    emu.0.kill().unwrap();
    let killed = Instant::now();
    let status = wait_exit(&mut c, Duration::from_secs(30), dir.path());
    let took = killed.elapsed().as_secs_f64();
    eprintln!("companion exited {status:?} {took:.2} s after the emulator was killed");
    assert_eq!(status.code(), Some(2));
    // `[timeouts] link_loss_s` (5 s) after the last HEARTBEAT (≤ 0.1 s before the kill at 10x),
    // plus the wind-down and the report.
    assert!(took <= 6.0, "{took:.2} s");
    let stdout = read(dir.path(), "companion.stdout");
    let last = stdout.lines().last().unwrap_or("");
    assert!(
        last.contains("ABORTED: nothing from the vehicle for 5 s"),
        "{last}"
    );
    let r = report(&out);
    assert_eq!(r["ending"]["kind"], "aborted");
    assert_eq!(r["completed"], false);
    let plan_out: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan_out["path"].as_array().unwrap().len(), 12);
    let csv = std::fs::read_to_string(out.join("control.csv")).unwrap();
    assert!(csv.ends_with('\n'), "control.csv ends with a whole row");
    let width = csv.lines().next().unwrap().split(',').count();
    let rows: Vec<_> = csv.lines().skip(1).collect();
    assert!(rows.iter().all(|l| l.split(',').count() == width));
    assert_eq!(rows.len() as f64, r["control_steps"].as_f64().unwrap());
    assert!(rows.len() > 500);
    for f in ["telemetry.tlog", "report.svg"] {
        assert!(out.join(f).exists(), "{f} missing");
    }
}

#[test]
fn a_short_mission_completes_through_20_percent_loss_and_50_ms_jitter_each_way() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // Two 6 m sweeps at 2x: the relay's 50 ± 30 ms of wall time are 100 ± 60 ms of
    // vehicle time, twice the delay asked for.
    let speedup = 2.0;
    let plan = lawnmower(dir.path(), 2, 6.0);
    let out = dir.path().join("run");
    let (emu_port, relay_port) = (free_udp_port(), free_udp_port());
    let listener = Listener::start();
    let _emu = emulator(emu_port, &listener, speedup, dir.path(), &[]);
    let stats = dir.path().join("relay.json");
    let r = relay(
        relay_port,
        emu_port,
        &stats,
        &[
            "--seed",
            "3",
            "--loss",
            "0.2",
            "--delay-ms",
            "50",
            "--jitter-ms",
            "30",
        ],
    );
    let mut c = spawn_companion(companion(&plan, relay_port, &out, &[]), dir.path());
    let status = wait_exit(&mut c, Duration::from_secs(150), dir.path());
    let s = stop_relay(r, &stats);
    let rep = report(&out);
    eprintln!(
        "through loss and delay: exit {:?}, coverage {}, mission time {} s, funnel violations {} of {} steps",
        status.code(),
        rep["coverage"],
        rep["mission_time_s"],
        rep["funnel_violations"],
        rep["control_steps"]
    );
    assert!(
        matches!(status.code(), Some(0 | 3)),
        "{status:?}: {}",
        read(dir.path(), "companion.log")
    );
    assert_eq!(rep["completed"], true);
    assert!(rep["coverage"].as_f64().unwrap() >= 0.9, "{rep}");
    // The relay did what it was asked: about a fifth lost each way, delays in [20, 80] ms.
    for d in ["up", "down"] {
        let st = &s[d]["stats"];
        let (n, lost) = (
            st["datagrams_in"].as_f64().unwrap(),
            st["lost"].as_f64().unwrap(),
        );
        assert!(n > 500.0, "{d}: {st}");
        assert!((lost / n - 0.2).abs() < 0.05, "{d}: {lost} of {n}");
        let (lo, hi) = (
            st["delay"]["min_ms"].as_f64().unwrap(),
            st["delay"]["max_ms"].as_f64().unwrap(),
        );
        assert!(lo >= 20.0 && hi <= 80.0, "{d}: [{lo}, {hi}]");
    }
}

/// SIGTERM (a supervisor) and SIGHUP (the SSH session gone) mid-mission wind down as
/// Ctrl-C does: neutral, disarm by the companion (before any vehicle failsafe), every
/// output, exit 130.
#[test]
fn sigterm_and_sighup_mid_mission_wind_down_as_ctrl_c_does() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    for sig in ["-TERM", "-HUP"] {
        let dir = tempfile::tempdir().unwrap();
        let plan = lawnmower(dir.path(), 6, 10.0);
        let out = dir.path().join("run");
        let port = free_udp_port();
        let listener = Listener::start();
        let _emu = emulator(port, &listener, SPEEDUP, dir.path(), &[]);
        let mut c = spawn_companion(companion(&plan, port, &out, &[]), dir.path());
        wait_flying(&mut c, &out, 500, dir.path());
        let sent_us = unix_us();
        signal(&c, sig);
        let status = wait_exit(&mut c, Duration::from_secs(20), dir.path());
        assert_eq!(
            status.code(),
            Some(130),
            "{sig}: {}",
            read(dir.path(), "companion.log")
        );
        let r = report(&out);
        assert_eq!(r["ending"]["kind"], "interrupted", "{sig}");
        assert!(out.join("control.csv").exists() && out.join("report.svg").exists());
        std::thread::sleep(Duration::from_millis(500));
        let evs = listener.events();
        let at = evs.iter().position(|e| e.wall_us > sent_us).unwrap();
        let disarmed = find_heartbeat(&evs, at, false).expect("disarmed");
        let (lo, _) = vehicle_time(&evs, disarmed);
        let (s0, _) = vehicle_time(&evs, at);
        assert!(
            (lo as f64 - s0 as f64) / 1000.0 < 3.0,
            "{sig}: disarmed by the companion, before ArduSub's 3 s failsafe"
        );
        let failsafe = find_text(&evs, at, |t| t == "Lost manual control");
        assert!(
            failsafe.is_none_or(|i| i > disarmed),
            "{sig}: no pilot-input failsafe before the disarm"
        );
    }
}

/// With stdout and stderr closed (the terminal gone), the companion keeps flying to the end
/// and exits with its documented status, never 101 (a panic on a write).
#[test]
fn a_mission_with_stdout_and_stderr_closed_flies_to_the_end() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = lawnmower(dir.path(), 2, 6.0);
    let out = dir.path().join("run");
    let port = free_udp_port();
    let listener = Listener::start();
    let _emu = emulator(port, &listener, SPEEDUP, dir.path(), &[]);
    let mut cmd = companion(&plan, port, &out, &[]);
    let mut child = ChildGuard(
        cmd.stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    drop(child.0.stdout.take());
    drop(child.0.stderr.take());
    let status = wait_exit(&mut child, Duration::from_secs(120), dir.path());
    assert!(matches!(status.code(), Some(0 | 3)), "{status:?}");
    let r = report(&out);
    assert_eq!(r["completed"], true, "{r}");
}
