//! End to end: the emulator and the companion as separate processes over real UDP, flying a
//! small lawnmower plan and the left seed mission; the outputs read back, the tlog with
//! pymavlink; the companion's refusals and failsafes as exit codes.
//!
//! The missions run in lockstep (`vehicle-emu --lockstep`: the emulator's time advances with
//! the companion's setpoints, as fast as the machine allows and the same on a loaded one),
//! except the box mission, which keeps the paced path (20x against the wall clock) tested.

mod common;

use common::{ChildGuard, bin, free_udp_port, python};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// Missions are CPU-heavy (2-core CI): one at a time.
static HEAVY: Mutex<()> = Mutex::new(());

/// Speed-up of the one paced mission. The loop's latency in vehicle time grows with it
/// (1 ms of wall-clock scheduling delay is 20 ms of vehicle time at 20x); the box mission
/// (~300 s of vehicle time with the 41 s position delay) takes about 15 s of wall time at
/// 20x. Override with SUBSWEEP_E2E_SPEEDUP.
fn speedup() -> f64 {
    std::env::var("SUBSWEEP_E2E_SPEEDUP")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0)
}

/// How the emulator's clock runs.
#[derive(Clone, Copy)]
enum Pace {
    /// `--lockstep`: held at each sample until the companion's setpoint, otherwise flat out.
    Lockstep,
    /// `--speedup N` against the wall clock, no lockstep.
    Paced(f64),
}

fn emulator(port: u16, pace: Pace, current: Option<&str>) -> ChildGuard {
    emulator_of(STANDARD, port, pace, current)
}

/// The vehicle file of the companion's actuator table (the missions' default).
const STANDARD: &str = "vehicle/bluerov2.toml";
/// Issue 16's vehicle off that table: 14 V thrust, 33 µs dead band, a more quadratic
/// curve, a slower ESC.
const OFF_TABLE: &str = "vehicle/bluerov2-14v.toml";

/// The emulator flying the vehicle file `params/<vehicle>`.
fn emulator_of(vehicle: &str, port: u16, pace: Pace, current: Option<&str>) -> ChildGuard {
    emulator_of_file(&common::params(vehicle), port, pace, current)
}

/// The emulator flying the vehicle file at `vehicle`.
fn emulator_of_file(vehicle: &Path, port: u16, pace: Pace, current: Option<&str>) -> ChildGuard {
    let mut cmd = Command::new(bin("vehicle-emu"));
    cmd.args(["--out", &format!("udpout:127.0.0.1:{port}")])
        .arg("--params")
        .arg(vehicle);
    match pace {
        Pace::Lockstep => cmd.arg("--lockstep"),
        Pace::Paced(s) => cmd.args(["--speedup", &s.to_string()]),
    };
    if let Some(c) = current {
        cmd.args(["--current", c]);
    }
    ChildGuard(
        cmd.stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start vehicle-emu"),
    )
}

/// A 10 m × 6 m box swept north-south at a 1 m footprint (six sweeps, 59 m), as plan.json.
fn box_plan(dir: &Path) -> PathBuf {
    let mut path = Vec::new();
    for i in 0..6 {
        let y = 0.5 + i as f64;
        let (a, b) = if i % 2 == 0 { (0.5, 9.5) } else { (9.5, 0.5) };
        path.push([a, y]);
        path.push([b, y]);
    }
    let plan = serde_json::json!({
        "workspace": {"name": "box", "footprint_m": 1.0,
            "boundary": [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]], "obstacles": []},
        "decomposition": "none", "transitions": "straight", "num_sweeps": 6, "num_turns": 5,
        "sweep_length_m": 54.0, "transition_length_m": 5.0, "path_length_m": 59.0,
        "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
        "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
    });
    let p = dir.join("box-plan.json");
    std::fs::write(&p, serde_json::to_string(&plan).unwrap()).unwrap();
    p
}

fn companion_run(plan: &Path, port: u16, out: &Path, extra: &[&str]) -> Command {
    let mut cmd = Command::new(bin("companion"));
    cmd.arg("run")
        .arg("--plan")
        .arg(plan)
        .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
        .arg("--out")
        .arg(out)
        .args(["--quiet", "--max-time", "600"])
        .args(extra);
    cmd
}

fn report(out: &Path) -> Value {
    let p = out.join("report.json");
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("report.json has no number '{key}': {v}"))
}

fn fly(dir: &Path, current: Option<&str>) -> (PathBuf, Value) {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let plan = box_plan(dir);
    let out = dir.join("run");
    let port = free_udp_port();
    let _emu = emulator(port, Pace::Paced(speedup()), current);
    // Paced against the wall clock, the funnel depends on how fast this machine answers
    // (each millisecond is 20 ms of vehicle time): a broken funnel (exit 3) is reported,
    // not hidden, and asserted in the lockstep runs instead.
    let r = run_to_report_codes(
        companion_run(&plan, port, &out, &[]),
        &out,
        "box",
        current,
        &[0, 3],
    );
    (out, r)
}

/// Runs the companion to its end, asserts it completed with the funnel held (exit 0) and
/// returns its report.json.
fn run_to_report(cmd: Command, out: &Path, what: &str, current: Option<&str>) -> Value {
    let r = run_to_report_codes(cmd, out, what, current, &[0]);
    assert_eq!(r["funnel_held"], Value::Bool(true), "{what}: {r}");
    r
}

/// Runs the companion to its end, asserts its exit status is one of `codes` and returns
/// its report.json.
fn run_to_report_codes(
    mut cmd: Command,
    out: &Path,
    what: &str,
    current: Option<&str>,
    codes: &[i32],
) -> Value {
    let t = Instant::now();
    let output = cmd.output().unwrap();
    eprintln!(
        "{what} mission (current {current:?}) took {:.0} s wall",
        t.elapsed().as_secs_f64()
    );
    let stderr = String::from_utf8_lossy(&output.stderr).to_string();
    assert!(
        output.status.code().is_some_and(|c| codes.contains(&c)),
        "companion failed ({:?}): {}",
        output.status,
        &stderr[stderr.len().saturating_sub(3000)..]
    );
    report(out)
}

/// The paper's left seed workspace flown with `companion mission params/missions/left.toml`
/// against the emulator as a separate process over UDP, in lockstep.
fn fly_left(dir: &Path, current: Option<&str>) -> Value {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let out = dir.join("left");
    let port = free_udp_port();
    let _emu = emulator(port, Pace::Lockstep, current);
    let mut cmd = Command::new(bin("companion"));
    cmd.arg("mission")
        .arg(common::params("missions/left.toml"))
        .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--max-time", "1200"]);
    let r = run_to_report(cmd, &out, "left", current);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    r
}

/// The thrust that reached the vehicle, read back from the tlog: every MANUAL_CONTROL as
/// ArduSub reads it at the pilot gain the vehicle reported, through the companion's table,
/// and every SERVO_OUTPUT_RAW through the thrusters of `vehicle` (the emulator's file),
/// within τ_max and the effective τ_max the gain leaves (report.json). Not the law's
/// clamped τ, which cannot exceed τ_max.
fn assert_tau_within_limits(out: &Path, r: &Value, vehicle: &str) {
    let load = |rel: &str| vehicle_emu::model::params::load(common::params(rel)).unwrap();
    let mut d = companion::output::delivered::DeliveredThrust::new(&load(STANDARD), &load(vehicle));
    d.read_tlog(&std::fs::read(out.join("telemetry.tlog")).unwrap())
        .unwrap();
    let pair = |k: &str| {
        let a = r[k]
            .as_array()
            .unwrap_or_else(|| panic!("report.json has no {k}: {r}"));
        [a[0].as_f64().unwrap(), a[1].as_f64().unwrap()]
    };
    let (tau_max, eff) = (pair("tau_max"), pair("tau_max_effective"));
    let limit = [tau_max[0].min(eff[0]), tau_max[1].min(eff[1])];
    let s = d
        .check(limit)
        .unwrap_or_else(|e| panic!("{}: {e}", out.display()));
    eprintln!("thrust at the vehicle: {s:?}");
    assert!(s.setpoints as f64 >= f(r, "control_steps"), "{s:?}");
    // SERVO_OUTPUT_RAW streams at 2 Hz (ArduSub's SR0_RC_CHAN).
    assert!(s.outputs as f64 >= f(r, "mission_time_s"), "{s:?}");
}

/// control.csv read back and held to its funnels with the companion's own checkers.
fn assert_inside_funnels(out: &Path) {
    use companion::control::invariants::assert_inside_funnel;
    let rows = companion::output::csvlog::read(&out.join("control.csv")).unwrap();
    assert!(rows.len() > 100, "{} rows", rows.len());
    for (i, axis) in ["surge", "sway"].iter().enumerate() {
        let e: Vec<f64> = rows.iter().map(|r| r.e_m[i]).collect();
        let rho: Vec<f64> = rows.iter().map(|r| r.rho_p_m[i]).collect();
        assert_inside_funnel(axis, &e, &rho);
    }
}

#[test]
fn left_seed_mission_covers_the_workspace_inside_its_funnel() {
    let dir = tempfile::tempdir().unwrap();
    let r = fly_left(dir.path(), None);
    assert_eq!(r["completed"], Value::Bool(true));
    let coverage = f(&r, "coverage");
    let planned = f(&r, "planned_coverage");
    assert!(coverage >= 0.98, "coverage {coverage}");
    assert!(
        coverage >= 0.98 * planned,
        "coverage {coverage} < 0.98 x planned {planned}"
    );
    // Section 4.3's funnels, unchanged, on the T200 model: held, within τ_max, on time.
    assert_eq!(f(&r, "funnel_violations"), 0.0);
    assert_eq!(
        r["funnel"]["feasible"],
        Value::Bool(true),
        "{}",
        r["funnel"]
    );
    assert_eq!(
        r["funnel"]["parameters"]["rho_p_inf"][0].as_f64(),
        Some(0.1)
    );
    assert_tau_within_limits(&dir.path().join("left"), &r, STANDARD);
    assert_inside_funnels(&dir.path().join("left"));
    let nominal = f(&r, "path_length_over_cruise_speed_s");
    assert!(f(&r, "mission_time_s") <= 1.3 * nominal, "{r}");
}

#[test]
fn left_seed_mission_completes_against_a_current() {
    let dir = tempfile::tempdir().unwrap();
    let r = fly_left(dir.path(), Some("0.1,0"));
    assert_eq!(r["completed"], Value::Bool(true));
    let coverage = f(&r, "coverage");
    assert!(
        coverage >= 0.98,
        "coverage {coverage} with a 0.1 m/s current"
    );
    assert_eq!(f(&r, "funnel_violations"), 0.0);
    assert_tau_within_limits(&dir.path().join("left"), &r, STANDARD);
    assert_inside_funnels(&dir.path().join("left"));
}

/// pymavlink's scripts live beside the venv's python.
fn python_tool(name: &str) -> PathBuf {
    python().parent().unwrap().join(name)
}

#[test]
fn box_mission_over_udp_covers_it_within_thrust_limits_and_logs_what_pymavlink_reads() {
    let dir = tempfile::tempdir().unwrap();
    let (out, r) = fly(dir.path(), None);
    eprintln!("{}", serde_json::to_string_pretty(&r).unwrap());
    assert_eq!(r["completed"], Value::Bool(true));
    let coverage = f(&r, "coverage");
    assert!(coverage >= 0.9, "coverage {coverage}");
    assert_tau_within_limits(&out, &r, STANDARD);
    assert!(f(&r, "mission_time_s") > 0.0);
    assert!(f(&r, "distance_travelled_m") >= 0.9 * f(&r, "path_length_m"));

    // Outputs: control.csv with its header and one row per step, SVG, plan copy.
    let csv = std::fs::read_to_string(out.join("control.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for col in [
        "t_s",
        "x_m",
        "y_m",
        "rho_p_surge_m",
        "xi_p_sway",
        "tau_sat_surge",
    ] {
        assert!(header.split(',').any(|h| h == col), "no column {col}");
    }
    assert_eq!(csv.lines().count() as f64 - 1.0, f(&r, "control_steps"));
    let svg = std::fs::read_to_string(out.join("report.svg")).unwrap();
    assert!(svg.starts_with("<svg") && svg.contains("polyline"));
    for layer in [
        "planned path",
        "flown trajectory",
        "covered (flown footprint)",
    ] {
        assert!(svg.contains(layer), "report.svg has no {layer}");
    }
    assert!(out.join("plan.json").exists());

    // The tlog reads with pymavlink: our HEARTBEATs and MANUAL_CONTROLs and the vehicle's.
    let tlog = out.join("telemetry.tlog");
    let script = r#"
import sys
from pymavlink import mavutil
m = mavutil.mavlink_connection(sys.argv[1])
counts = {}
while True:
    msg = m.recv_match()
    if msg is None:
        break
    key = (msg.get_type(), msg.get_srcSystem())
    counts[key] = counts.get(key, 0) + 1
for (t, s), n in sorted(counts.items()):
    print(t, s, n)
"#;
    let out_py = Command::new(python())
        .args(["-c", script])
        .arg(&tlog)
        .output()
        .unwrap();
    assert!(
        out_py.status.success(),
        "{}",
        String::from_utf8_lossy(&out_py.stderr)
    );
    let text = String::from_utf8_lossy(&out_py.stdout);
    let count = |t: &str, sys: u32| -> u64 {
        text.lines()
            .filter_map(|l| {
                let mut it = l.split_whitespace();
                let (a, b, c) = (it.next()?, it.next()?, it.next()?);
                (a == t && b.parse::<u32>().ok()? == sys).then(|| c.parse::<u64>().ok())?
            })
            .sum()
    };
    assert!(count("HEARTBEAT", 255) > 10, "{text}");
    assert!(count("HEARTBEAT", 1) > 10, "{text}");
    assert!(
        count("MANUAL_CONTROL", 255) as f64 >= 0.9 * f(&r, "control_steps"),
        "{text}"
    );
    assert!(count("LOCAL_POSITION_NED", 1) as f64 >= f(&r, "control_steps"));

    // And pymavlink's own log tool reads it.
    let dump = Command::new(python())
        .arg(python_tool("mavlogdump.py"))
        .args(["--types", "MANUAL_CONTROL"])
        .arg(&tlog)
        .output()
        .unwrap();
    assert!(
        dump.status.success(),
        "{}",
        String::from_utf8_lossy(&dump.stderr)
    );
    assert!(String::from_utf8_lossy(&dump.stdout).contains("MANUAL_CONTROL"));
}

/// Lockstep makes a flight a function of its inputs: the box flown twice against separate
/// emulator processes (the second started after the companion, so in the other order)
/// gives a byte-identical control.csv.
#[test]
fn box_mission_in_lockstep_flies_bit_identical_twice() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = box_plan(dir.path());
    let mut csvs = Vec::new();
    for (k, emulator_first) in [true, false].into_iter().enumerate() {
        let out = dir.path().join(format!("run{k}"));
        let port = free_udp_port();
        let mut cmd = companion_run(&plan, port, &out, &[]);
        let _emu;
        let r = if emulator_first {
            _emu = emulator(port, Pace::Lockstep, None);
            run_to_report(cmd, &out, "box (lockstep)", None)
        } else {
            let mut child = ChildGuard(cmd.stderr(Stdio::null()).spawn().unwrap());
            std::thread::sleep(Duration::from_millis(300));
            _emu = emulator(port, Pace::Lockstep, None);
            let status = child.0.wait().unwrap();
            assert!(status.success(), "companion started first: {status:?}");
            report(&out)
        };
        assert_eq!(r["completed"], Value::Bool(true));
        csvs.push(std::fs::read(out.join("control.csv")).unwrap());
    }
    assert!(csvs[0].len() > 1000, "control.csv has rows");
    assert!(
        csvs[0] == csvs[1],
        "control.csv differs between two lockstep runs"
    );
}

/// The box in lockstep against an emulator whose thrusters are not the companion's table
/// (params/vehicle/bluerov2-14v.toml, the companion inverting bluerov2.toml): completed
/// inside section 4.3's funnels (report and control.csv), and the thrust in the tlog,
/// setpoints and motor outputs, within τ_max.
#[test]
fn box_mission_off_the_table_holds_its_funnels_and_thrust_limits_at_the_vehicle() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = box_plan(dir.path());
    let out = dir.path().join("run");
    let port = free_udp_port();
    let _emu = emulator_of(OFF_TABLE, port, Pace::Lockstep, None);
    let r = run_to_report(
        companion_run(&plan, port, &out, &[]),
        &out,
        "box (off the table)",
        None,
    );
    assert_eq!(r["completed"], Value::Bool(true));
    assert_eq!(f(&r, "funnel_violations"), 0.0, "{r}");
    assert!(f(&r, "coverage") >= 0.9, "{r}");
    assert_inside_funnels(&out);
    assert_tau_within_limits(&out, &r, OFF_TABLE);
    // The emulator streams its truth as SIMSTATE (as ArduPilot SITL does): coverage on the
    // seafloor beside the estimate's, and (navigation `perfect`) an estimate within a few mm.
    assert!(f(&r, "coverage_true") >= 0.9, "{r}");
    assert!(r["coverage_true_reason"].is_null(), "{r}");
    assert!(f(&r, "max_estimate_error_m") < 0.05, "{r}");
}

/// A vehicle that does not stream its truth (`[navigation] stream_truth = false`, as SITL
/// with its sim-state messages stopped, or a real BlueROV2): the companion completes the box
/// and reports `coverage_true: null` with the reason, and the estimate's coverage only.
#[test]
fn without_simstate_the_report_says_there_is_no_true_coverage_and_why() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = box_plan(dir.path());
    let shipped = std::fs::read_to_string(common::params("vehicle/bluerov2.toml")).unwrap();
    assert!(
        shipped.contains("\n[navigation]\n"),
        "the shipped file has [navigation]"
    );
    let vehicle = dir.path().join("no-truth.toml");
    std::fs::write(
        &vehicle,
        shipped.replace("\n[navigation]\n", "\n[navigation]\nstream_truth = false\n"),
    )
    .unwrap();
    let out = dir.path().join("run");
    let port = free_udp_port();
    let _emu = emulator_of_file(&vehicle, port, Pace::Lockstep, None);
    let r = run_to_report(
        companion_run(&plan, port, &out, &[]),
        &out,
        "box (no SIMSTATE)",
        None,
    );
    assert_eq!(r["completed"], Value::Bool(true));
    assert!(f(&r, "coverage") >= 0.9, "{r}");
    assert!(r["coverage_true"].is_null(), "{r}");
    let why = r["coverage_true_reason"]
        .as_str()
        .unwrap_or_else(|| panic!("{r}"));
    assert!(why.contains("SIMSTATE"), "{why}");
    assert!(r["max_estimate_error_m"].is_null(), "{r}");
}

#[test]
fn companion_exits_non_zero_when_no_vehicle_answers() {
    // Serialised with the flights: a port freed by `free_udp_port` could otherwise be
    // handed to two tests at once.
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = box_plan(dir.path());
    let port = free_udp_port();
    let t = Instant::now();
    let output = companion_run(
        &plan,
        port,
        &dir.path().join("run"),
        &["--vehicle-timeout", "2"],
    )
    .output()
    .unwrap();
    assert_eq!(output.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&output.stderr);
    assert!(stderr.contains("no vehicle HEARTBEAT"), "{stderr}");
    assert!(t.elapsed() < Duration::from_secs(60));
}

#[test]
fn companion_stops_and_exits_non_zero_when_the_emulator_dies() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = box_plan(dir.path());
    let out = dir.path().join("run");
    let port = free_udp_port();
    let mut emu = emulator(port, Pace::Paced(speedup()), None);
    let mut child = ChildGuard(
        companion_run(&plan, port, &out, &[])
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap(),
    );
    // Wait until it is flying (control rows appear), then kill the vehicle.
    let csv = out.join("control.csv");
    let start = Instant::now();
    loop {
        let rows = std::fs::read_to_string(&csv)
            .map(|s| s.lines().count())
            .unwrap_or(0);
        if rows > 50 {
            break;
        }
        if let Some(status) = child.0.try_wait().unwrap() {
            let mut err = String::new();
            if let Some(mut e) = child.0.stderr.take() {
                let _ = std::io::Read::read_to_string(&mut e, &mut err);
            }
            panic!("companion ended before flying ({status:?}): {err}");
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "never started flying"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    emu.0.kill().unwrap();
    let killed = Instant::now();
    let status = loop {
        if let Some(s) = child.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            killed.elapsed() < Duration::from_secs(30),
            "companion did not stop after the vehicle died"
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    assert_eq!(status.code(), Some(2));
    let mut stderr = String::new();
    use std::io::Read;
    child
        .0
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut stderr)
        .unwrap();
    assert!(
        stderr.contains("nothing from the vehicle for 5 s"),
        "{stderr}"
    );
    let r = report(&out);
    assert_eq!(r["completed"], Value::Bool(false));
}

/// MAVLink 2 signing end to end, two processes over UDP: with the same passphrase the box
/// is flown as usual and every frame in the tlog, both ways, is signed; with another
/// passphrase the companion hears no vehicle (its telemetry is not validly signed) and
/// exits non-zero without arming it.
#[test]
fn box_mission_flies_signed_and_a_wrong_key_hears_no_vehicle() {
    let _g = HEAVY.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let plan = box_plan(dir.path());
    let signed_emulator = |port: u16| {
        ChildGuard(
            Command::new(bin("vehicle-emu"))
                .args(["--out", &format!("udpout:127.0.0.1:{port}"), "--lockstep"])
                .args(["--signing-passphrase", "reef survey"])
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("start vehicle-emu"),
        )
    };
    let out = dir.path().join("signed");
    let port = free_udp_port();
    let _emu = signed_emulator(port);
    let cmd = companion_run(&plan, port, &out, &["--signing-passphrase", "reef survey"]);
    let r = run_to_report(cmd, &out, "box (signed)", None);
    assert!(f(&r, "coverage") > 0.9, "{r}");
    let traffic = &r["link"]["traffic"];
    for k in ["unsigned_rejected", "bad_signature", "replayed"] {
        assert_eq!(traffic[k], 0, "{k}: {traffic}");
    }
    let tlog = std::fs::read(out.join("telemetry.tlog")).unwrap();
    let frames = mavedge::read_frames(&tlog).unwrap();
    assert!(frames.len() > 1000, "{} frames", frames.len());
    // MAVLink 2 frame: byte 2 holds the incompatibility flags, 0x01 = signed.
    let unsigned = frames
        .iter()
        .filter(|(_, f)| !(f[0] == 0xFD && f[2] & 0x01 == 1))
        .count();
    assert_eq!(unsigned, 0, "unsigned frames in the tlog");
    drop(_emu);

    let out = dir.path().join("wrong");
    let port = free_udp_port();
    let _emu = signed_emulator(port);
    let mut cmd = companion_run(
        &plan,
        port,
        &out,
        &["--signing-passphrase", "guess", "--vehicle-timeout", "3"],
    );
    let o = cmd.stderr(Stdio::piped()).output().unwrap();
    assert_eq!(o.status.code(), Some(1), "{o:?}");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no vehicle HEARTBEAT") && err.contains("refused by signing"),
        "{err}"
    );
}
