//! Parity of the two ways our physics is flown: by the emulator's own autopilot
//! (`vehicle_emu::sim::Sim`, everything in one process), and through SITL's JSON protocol
//! (`vehicle-emu json`'s backend over loopback UDP, driven by the reference SITL client with
//! the same autopilot as its firmware, reading the vehicle only from the JSON answers as
//! SITL reads them: f32 IMU and attitude, DCM → Euler). The same stick steps give the same
//! responses if the protocol carries the vehicle faithfully.
//!
//! The table in the README is printed by
//! `cargo test --release -p subsweep-tests --test sitl_json_parity -- --nocapture`.
//! Steps from rest at 5 m, MANUAL, pilot gain 0.5: surge x = 500, sway y = 500,
//! heave z = 250 (down), yaw r = 500, each 15 s; then ALT_HOLD: down at z = 250 for 10 s,
//! released, then forward x = 500 for 20 s (the depth held), from the surface.

mod common;

use common::sitl_client::SitlClient;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use vehicle_emu::autopilot::param_table::ParamTable;
use vehicle_emu::autopilot::{Autopilot, Estimate, Joystick, Sticks};
use vehicle_emu::model::mixer;
use vehicle_emu::model::params::VehicleParams;
use vehicle_emu::server::sitl_json::{self, JsonServerConfig};
use vehicle_emu::sim::{Sim, SimConfig};
use vehicle_emu::sitl_json::params::JsonBackendParams;

const RATE_HZ: f64 = 400.0;
const ALT_HOLD: u32 = 2;
const MANUAL: u32 = 19;
/// The MANUAL steps start from rest at this depth, clear of the surface.
const STEP_DEPTH_M: f64 = 5.0;

/// One phase of sticks held for a time.
#[derive(Clone, Copy)]
struct Phase {
    mode: u32,
    sticks: Sticks,
    secs: f64,
}

/// What is recorded each frame.
#[derive(Clone, Copy, Default)]
struct Sample {
    t_s: f64,
    /// Body-frame speeds u, v (m/s), heave speed down (m/s), yaw rate (rad/s), depth (m).
    u: f64,
    v: f64,
    w_down: f64,
    r: f64,
    depth: f64,
}

fn sticks(x: i16, y: i16, z: i16, r: i16) -> Sticks {
    Sticks::new(x, y, z, r, 0)
}

fn sample(t_s: f64, vel_ned: [f64; 3], yaw: f64, r: f64, depth: f64) -> Sample {
    let (s, c) = yaw.sin_cos();
    Sample {
        t_s,
        u: c * vel_ned[0] + s * vel_ned[1],
        v: -s * vel_ned[0] + c * vel_ned[1],
        w_down: vel_ned[2],
        r,
        depth,
    }
}

fn gcs() -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    }
}

/// The emulator flying itself, from rest at `depth_m`.
fn emulator(phases: &[Phase], depth_m: f64) -> Vec<Sample> {
    let mut sim = Sim::new(
        SimConfig {
            pos_delay_s: 0.0,
            home_depth_m: depth_m,
            ..Default::default()
        },
        VehicleParams::default(),
    );
    sim.force_arm_for_test();
    let mut out = Vec::new();
    for p in phases {
        let mode = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            param1: 1.0,
            param2: p.mode as f32,
            target_system: 1,
            ..Default::default()
        });
        sim.handle(0, &gcs(), &mode);
        let end = sim.time_us() + (p.secs * 1e6) as u64;
        while sim.time_us() < end {
            let t = sim.time_us();
            if t.is_multiple_of(1_000_000) {
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    mavtype: MavType::MAV_TYPE_GCS,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
                    ..Default::default()
                });
                sim.handle(0, &gcs(), &hb);
            }
            if t.is_multiple_of(100_000) {
                let s = p.sticks;
                let m = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                    x: s.x,
                    y: s.y,
                    z: s.z,
                    r: s.r,
                    target: 1,
                    ..Default::default()
                });
                sim.handle(0, &gcs(), &m);
            }
            sim.step();
            sim.drain_outbox().for_each(drop);
            let e = sim.estimate();
            out.push(sample(
                sim.time_us() as f64 * 1e-6,
                sim.vel_ned_mps(),
                e.yaw_rad,
                e.rates_radps[2],
                e.depth_m,
            ));
        }
    }
    out
}

/// The same autopilot as SITL's firmware, flying the JSON backend through the reference
/// client; it sees the vehicle only as SITL parses it.
fn through_json(phases: &[Phase], depth_m: f64) -> Vec<Sample> {
    let backend = sitl_json::spawn(JsonServerConfig {
        bind: "127.0.0.1:0".parse().unwrap(),
        params: JsonBackendParams {
            start_depth_m: depth_m,
            ..Default::default()
        },
        ..Default::default()
    })
    .unwrap();
    let mut c = SitlClient::new(backend.local_addr, RATE_HZ as f32);
    // The emulator steps at 400 Hz from the start; so does this SITL.
    c.rate_hz = RATE_HZ as f32;
    let params = ParamTable::new(1);
    let mut joystick = Joystick::new(&params);
    let mut ap = Autopilot::new();
    let mut texts = Vec::new();
    c.fdm.position[2] = depth_m;
    let est = |c: &SitlClient| {
        let f = &c.fdm;
        Estimate {
            roll_rad: f64::from(f.euler[0]),
            pitch_rad: f64::from(f.euler[1]),
            yaw_rad: f64::from(f.euler[2]),
            rates_radps: f.gyro.map(f64::from),
            depth_m: f.position[2],
            vel_down_mps: f64::from(f.velocity_ef[2]),
        }
    };
    ap.arm(0, false, true, &params, &est(&c), &mut texts)
        .unwrap();
    let mut out = Vec::new();
    for p in phases {
        let now_ms = c.time_now_us / 1000;
        ap.set_mode(p.mode, &est(&c), now_ms, &mut texts).unwrap();
        let (chans, _) = joystick.transform(p.sticks, now_ms, &params, &mut texts);
        let frames = (p.secs * RATE_HZ).round() as usize;
        for _ in 0..frames {
            let e = est(&c);
            let now_ms = (c.time_now_us as f64 / 1000.0).round() as u64;
            let d = ap.update(now_ms, &chans, &e, joystick.gain, &params, 1.0 / RATE_HZ);
            let pwm = mixer::mix(&d, &VehicleParams::default().mixer).map(mixer::output_to_pwm);
            let mut servos = [0u16; 32];
            servos[..6].copy_from_slice(&pwm);
            assert!(c.update(&servos).unwrap(), "answer refused");
            let f = c.fdm;
            out.push(sample(
                f.timestamp_s,
                f.velocity_ef.map(f64::from),
                f64::from(f.euler[2]),
                f64::from(f.gyro[2]),
                f.position[2],
            ));
        }
    }
    let s = backend.stop().unwrap();
    assert_eq!(s.counters.rejected(), 0);
    out
}

/// Steady value (mean over the last 2 s) and the time to reach 90 % of it.
fn step_response(trace: &[Sample], get: impl Fn(&Sample) -> f64) -> (f64, f64) {
    let t_end = trace.last().unwrap().t_s;
    let t0 = trace[0].t_s;
    let tail: Vec<f64> = trace
        .iter()
        .filter(|s| s.t_s > t_end - 2.0)
        .map(&get)
        .collect();
    let steady = tail.iter().sum::<f64>() / tail.len() as f64;
    let t90 = trace
        .iter()
        .find(|s| get(s) >= 0.9 * steady)
        .map_or(f64::NAN, |s| s.t_s - t0);
    (steady, t90)
}

struct Row {
    name: &'static str,
    unit: &'static str,
    emu: (f64, f64),
    json: (f64, f64),
}

/// A step case: its name, the unit of its steady value, the sticks, and what it measures.
type StepCase = (&'static str, &'static str, Sticks, fn(&Sample) -> f64);

fn steps() -> Vec<Row> {
    let cases: [StepCase; 4] = [
        ("surge x=500", "m/s", sticks(500, 0, 500, 0), |s| s.u),
        ("sway y=500", "m/s", sticks(0, 500, 500, 0), |s| s.v),
        ("heave z=250 (down)", "m/s", sticks(0, 0, 250, 0), |s| {
            s.w_down
        }),
        ("yaw r=500", "deg/s", sticks(0, 0, 500, 500), |s| {
            s.r.to_degrees()
        }),
    ];
    cases
        .iter()
        .map(|&(name, unit, st, get)| {
            let phases = [Phase {
                mode: MANUAL,
                sticks: st,
                secs: 15.0,
            }];
            Row {
                name,
                unit,
                emu: step_response(&emulator(&phases, STEP_DEPTH_M), get),
                json: step_response(&through_json(&phases, STEP_DEPTH_M), get),
            }
        })
        .collect()
}

/// ALT_HOLD: descend 10 s, release, then 20 s forward. Depth at release + 3 s and the
/// largest departure from it while moving forward.
fn depth_hold(trace: &[Sample]) -> (f64, f64) {
    let held_at = 10.0 + 3.0;
    let held = trace.iter().find(|s| s.t_s >= held_at).unwrap().depth;
    let max_dev = trace
        .iter()
        .filter(|s| s.t_s > 16.0)
        .map(|s| (s.depth - held).abs())
        .fold(0.0, f64::max);
    (held, max_dev)
}

#[test]
fn the_protocol_flies_our_physics_as_the_emulator_does() {
    let rows = steps();
    let hold = [
        Phase {
            mode: ALT_HOLD,
            sticks: sticks(0, 0, 250, 0),
            secs: 10.0,
        },
        Phase {
            mode: ALT_HOLD,
            sticks: sticks(0, 0, 500, 0),
            secs: 5.0,
        },
        Phase {
            mode: ALT_HOLD,
            sticks: sticks(500, 0, 500, 0),
            secs: 20.0,
        },
    ];
    let (emu_d, emu_dev) = depth_hold(&emulator(&hold, 0.0));
    let (json_d, json_dev) = depth_hold(&through_json(&hold, 0.0));

    let mut table = String::from(
        "| step (MANUAL, gain 0.5) | emulator: steady, t90 | through JSON: steady, t90 |\n|---|---|---|\n",
    );
    for r in &rows {
        table += &format!(
            "| {} | {:.3} {}, {:.2} s | {:.3} {}, {:.2} s |\n",
            r.name, r.emu.0, r.unit, r.emu.1, r.json.0, r.unit, r.json.1
        );
    }
    table += &format!(
        "| ALT_HOLD: depth held after z=250 for 10 s; max departure while x=500 | {emu_d:.3} m; {emu_dev:.4} m | {json_d:.3} m; {json_dev:.4} m |\n"
    );
    println!("{table}");

    for r in &rows {
        assert!(
            r.emu.0 > 0.1,
            "{}: the step moves the vehicle ({})",
            r.name,
            r.emu.0
        );
        let rel = (r.json.0 - r.emu.0).abs() / r.emu.0.abs();
        assert!(
            rel < 0.005,
            "{}: steady {} vs {}",
            r.name,
            r.json.0,
            r.emu.0
        );
        assert!(
            (r.json.1 - r.emu.1).abs() <= 0.02,
            "{}: t90 {} vs {}",
            r.name,
            r.json.1,
            r.emu.1
        );
    }
    assert!(emu_d > 0.5, "ALT_HOLD descended to {emu_d} m");
    assert!((json_d - emu_d).abs() < 0.01, "held {json_d} vs {emu_d}");
    assert!(emu_dev < 0.1 && json_dev < 0.1, "{emu_dev} {json_dev}");
}
