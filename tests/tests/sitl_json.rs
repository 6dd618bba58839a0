//! `vehicle-emu json` as a real process on real UDP, driven by a reference client that
//! speaks SITL's side exactly as ArduPilot's SIM_JSON.cpp does (`common::sitl_client`):
//! frames in, JSON out, one physics step per frame, the IMU and attitude conventions on
//! known motions, restarts, bad input and silences.

mod common;

use std::io::{BufRead, BufReader, Read};
use std::net::SocketAddr;
use std::process::{Command, Stdio};
use std::sync::mpsc;

use common::sitl_client::{SitlClient, received_keys};
use common::{ChildGuard, bin, free_udp_port};
use serde_json::Value;

const G: f64 = 9.81;
const NEUTRAL: [u16; 6] = [1500; 6];
/// ArduSub's vectored mixer for forward 0.25 (MANUAL, x = 500 at gain 0.5).
const FORWARD: [u16; 6] = [1400, 1400, 1600, 1600, 1500, 1500];
/// Yaw 0.25 (r = 500): clockwise seen from above.
const YAW_CW: [u16; 6] = [1600, 1400, 1400, 1600, 1500, 1500];

fn servos(six: [u16; 6]) -> [u16; 32] {
    let mut s = [0u16; 32];
    s[..6].copy_from_slice(&six);
    s
}

struct Backend {
    child: ChildGuard,
    addr: SocketAddr,
    stdout: Option<std::process::ChildStdout>,
    log: mpsc::Receiver<String>,
}

/// Starts `vehicle-emu json` on a free port and waits for its ready line.
fn start(extra: &[&str]) -> Backend {
    let port = free_udp_port();
    let mut child = Command::new(bin("vehicle-emu"))
        .args(["json", "--port", &port.to_string()])
        .args(extra)
        .env("RUST_LOG", "info")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start vehicle-emu json");
    let stderr = child.stderr.take().unwrap();
    let stdout = child.stdout.take();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let b = Backend {
        child: ChildGuard(child),
        addr: SocketAddr::from(([127, 0, 0, 1], port)),
        stdout,
        log: rx,
    };
    // The ready line comes right after the bind; a closed stderr (the process died) ends it.
    for line in b.log.iter() {
        if line.contains("JSON physics backend ready") {
            return b;
        }
    }
    panic!("vehicle-emu json did not start");
}

/// SIGINT, then the JSON summary it prints.
fn stop(mut b: Backend) -> (Value, Vec<String>) {
    let ok = Command::new("kill")
        .args(["-INT", &b.child.0.id().to_string()])
        .status()
        .unwrap()
        .success();
    assert!(ok);
    let mut out = String::new();
    b.stdout.take().unwrap().read_to_string(&mut out).unwrap();
    let status = b.child.0.wait().unwrap();
    assert!(status.success(), "vehicle-emu json exited with {status:?}");
    let log: Vec<String> = b.log.try_iter().collect();
    let summary = serde_json::from_str(out.lines().last().expect("a summary line"))
        .unwrap_or_else(|e| panic!("summary {out:?}: {e}"));
    (summary, log)
}

fn run(c: &mut SitlClient, six: [u16; 6], frames: usize) {
    for _ in 0..frames {
        assert!(c.update(&servos(six)).expect("an answer"), "answer refused");
    }
}

#[test]
fn frames_in_json_out_one_physics_step_per_frame() {
    let b = start(&[]);
    let mut c = SitlClient::new(b.addr, 400.0);
    let mut last_ts = 0.0;
    let mut sitl_clock_us = 0.0;
    for k in 0..1500 {
        assert!(c.update(&servos(NEUTRAL)).unwrap());
        let sent_rate = c.last_frame_rate;
        // SITL starts at 1200 Hz and walks down to SIM_RATE_HZ by 1 Hz a frame.
        if k == 0 {
            assert_eq!(sent_rate, 1200);
        }
        let step = c.fdm.timestamp_s - last_ts;
        assert!(
            (step - 1.0 / f64::from(sent_rate)).abs() < 1e-12,
            "frame {k}: stepped {step} s at {sent_rate} Hz"
        );
        sitl_clock_us += step * 1e6;
        last_ts = c.fdm.timestamp_s;
    }
    assert_eq!(c.last_frame_rate, 400);
    assert_eq!(c.frame_counter, 1500);
    // SITL's clock followed the physics (it truncates to whole µs each frame).
    assert!((sitl_clock_us - c.time_now_us as f64).abs() < 1500.0);
    assert_eq!(c.counters.physics_resets, 0);
    assert_eq!(
        c.counters.no_line, 0,
        "the first answer must be read at once"
    );
    assert_eq!(c.counters.missing_mandatory, 0);
    assert_eq!(c.counters.keys_printed, 1);
    assert_eq!(c.counters.resends, 0);
    assert_eq!(
        received_keys(c.last_received_bitmask),
        [
            "timestamp",
            "gyro",
            "accel_body",
            "position",
            "quaternion",
            "velocity",
            "rng_1"
        ]
    );
    // The floor is 50 m down, the sensor 0.127 m below the body origin (level).
    let rng = f64::from(c.fdm.rangefinder_m[0]);
    let expected = 50.0 - c.fdm.position[2] - 0.127;
    assert!(
        (rng - expected).abs() < 1e-3,
        "rng_1 {rng}, expected {expected}"
    );
    let (s, _) = stop(b);
    assert_eq!(s["counters"]["frames_stepped"], 1500);
    assert_eq!(s["counters"]["duplicates"], 0);
    assert_eq!(s["counters"]["rejected_short"], 0);
}

#[test]
fn imu_and_attitude_conventions_on_rest_surge_and_yaw() {
    let b = start(&[]);
    let mut c = SitlClient::new(b.addr, 400.0);
    // Rest: the shipped vehicle floats; after 20 s it lies still at the surface.
    run(&mut c, NEUTRAL, 8000);
    let f = c.fdm;
    assert!(
        f.accel_body[0].abs() < 0.01 && f.accel_body[1].abs() < 0.01,
        "{:?}",
        f.accel_body
    );
    assert!(
        (f64::from(f.accel_body[2]) + G).abs() < 0.01,
        "at rest the accelerometer reads -g on body z: {:?}",
        f.accel_body
    );
    assert!(f.gyro.iter().all(|w| w.abs() < 1e-3), "{:?}", f.gyro);
    assert!(f.euler[0].abs() < 1e-3 && f.euler[1].abs() < 1e-3 && f.euler[2].abs() < 1e-6);
    assert!(
        f.position[2] > 0.1 && f.position[2] < 0.2,
        "floats at {:?}",
        f.position
    );

    // Surge: forward thrust at heading 0 accelerates north; body x reads it, and SITL's
    // strapdown (dcm · accel + g) integrates to the velocity it is told.
    let v0 = c.fdm.velocity_ef;
    let mut dv_imu = [0.0f64; 3];
    let mut max_fx: f64 = 0.0;
    for _ in 0..800 {
        let before = c.fdm.timestamp_s;
        run(&mut c, FORWARD, 1);
        let dt = c.fdm.timestamp_s - before;
        let a = common::sitl_client::mul(&c.fdm.dcm, c.fdm.accel_body);
        for i in 0..3 {
            dv_imu[i] += (a[i] + if i == 2 { G } else { 0.0 }) * dt;
        }
        max_fx = max_fx.max(f64::from(c.fdm.accel_body[0]));
    }
    let v1 = c.fdm.velocity_ef;
    for i in 0..3 {
        let dv = f64::from(v1[i]) - f64::from(v0[i]);
        assert!(
            (dv - dv_imu[i]).abs() < 2e-3,
            "axis {i}: velocity changed {dv}, the IMU says {}",
            dv_imu[i]
        );
    }
    assert!(v1[0] > 0.2 && v1[1].abs() < 0.01, "{v1:?}");
    assert!(max_fx > 0.3, "surge acceleration on body x: {max_fx}");

    // Stop, then a pure clockwise yaw: +r on the gyro, the heading grows by its integral,
    // and the accelerometer keeps gravity on z.
    run(&mut c, NEUTRAL, 4000);
    let yaw0 = c.fdm.euler[2];
    let mut yaw_gyro = 0.0f64;
    let mut max_fxy: f64 = 0.0;
    let mut last_r = c.fdm.gyro[2];
    for _ in 0..800 {
        let before = c.fdm.timestamp_s;
        run(&mut c, YAW_CW, 1);
        let dt = c.fdm.timestamp_s - before;
        let r = c.fdm.gyro[2];
        yaw_gyro += 0.5 * f64::from(r + last_r) * dt;
        last_r = r;
        let fa = c.fdm.accel_body;
        max_fxy = max_fxy.max(f64::from(fa[0].hypot(fa[1])));
    }
    let dyaw = f64::from(c.fdm.euler[2] - yaw0);
    assert!(last_r > 0.3, "yaw rate {last_r}");
    assert!(dyaw > 0.3, "heading change {dyaw}");
    assert!(
        (dyaw - yaw_gyro).abs() < 2e-3,
        "heading changed {dyaw}, the gyro says {yaw_gyro}"
    );
    assert!(
        max_fxy < 0.1,
        "a pure yaw couple reads {max_fxy} m/s² sideways"
    );
    assert!((f64::from(c.fdm.accel_body[2]) + G).abs() < 0.05);
    stop(b);
}

#[test]
fn a_restarted_sitl_is_followed() {
    let b = start(&[]);
    let mut a = SitlClient::new(b.addr, 400.0);
    run(&mut a, FORWARD, 1200);
    let north = a.fdm.position[0];
    assert!(north > 0.05, "{north}");
    // A new SITL process: a new port, frame_count from 0.
    let mut n = SitlClient::new(b.addr, 400.0);
    run(&mut n, NEUTRAL, 1);
    assert!((n.fdm.timestamp_s - 1.0 / 1200.0).abs() < 1e-12);
    assert!(n.fdm.position[0].abs() < 1e-6, "{:?}", n.fdm.position);
    assert_eq!(n.counters.physics_resets, 0);
    run(&mut n, FORWARD, 1200);
    // The same SITL socket with its frame counter back at 0 (frame_count goes back).
    let ts = n.fdm.timestamp_s;
    n.frame_counter = 0;
    run(&mut n, NEUTRAL, 1);
    assert!(n.fdm.timestamp_s < ts);
    assert_eq!(
        n.counters.physics_resets, 1,
        "SITL sees \"Detected physics reset\""
    );
    assert!(n.fdm.position[0].abs() < 1e-6);
    let (s, log) = stop(b);
    assert_eq!(s["counters"]["restarts"], 2);
    assert!(
        log.iter().any(|l| l.contains("frame_count went back")),
        "{log:?}"
    );
    assert!(log.iter().any(|l| l.contains("a new SITL")), "{log:?}");
}

#[test]
fn bad_datagrams_are_ignored_counted_and_never_answered() {
    let b = start(&[]);
    let mut c = SitlClient::new(b.addr, 400.0);
    run(&mut c, NEUTRAL, 10);
    let ts = c.fdm.timestamp_s;
    let raw = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut frame = vec![0x1Au8, 0x48, 0x90, 0x01, 10, 0, 0, 0];
    frame.extend(std::iter::repeat_n([0xDCu8, 0x05], 16).flatten());
    let mut wrong_magic = frame.clone();
    wrong_magic[0] = 0x1B;
    let mut zero_rate = frame.clone();
    zero_rate[2..4].fill(0);
    let mut long = frame.clone();
    long.push(0);
    for d in [
        &frame[..10],
        &[][..],
        &wrong_magic,
        &long,
        &zero_rate,
        b"{\"timestamp\":0}\n",
    ] {
        raw.send_to(d, b.addr).unwrap();
    }
    // The real SITL goes on as if nothing happened.
    run(&mut c, NEUTRAL, 10);
    assert!((c.fdm.timestamp_s - ts - 10.0 / f64::from(c.last_frame_rate)).abs() < 1e-3);
    let (s, log) = stop(b);
    let k = &s["counters"];
    assert_eq!(k["rejected_short"], 2);
    assert_eq!(k["rejected_magic"], 2);
    assert_eq!(k["rejected_length"], 1);
    assert_eq!(k["rejected_frame_rate"], 1);
    assert_eq!(k["frames_stepped"], 20);
    assert_eq!(
        log.iter()
            .filter(|l| l.contains("not a servo packet"))
            .count(),
        4,
        "the first of each kind is logged: {log:?}"
    );
}

#[test]
fn thirty_two_channel_sitl_flies_the_same() {
    let b = start(&[]);
    let mut c16 = SitlClient::new(b.addr, 400.0);
    run(&mut c16, FORWARD, 600);
    let p16 = c16.fdm.position;
    let mut c32 = SitlClient::new(b.addr, 400.0);
    c32.servo_32 = true;
    run(&mut c32, FORWARD, 600);
    assert_eq!(c32.fdm.position, p16);
    let (s, _) = stop(b);
    assert_eq!(s["counters"]["frames_32"], 600);
}

#[test]
fn a_silent_sitl_is_waited_for_and_a_stalled_backend_gets_the_frame_again() {
    let dir = tempfile::tempdir().unwrap();
    let params = dir.path().join("json.toml");
    std::fs::write(&params, "[json]\nsilence_warning_s = 0.3\n").unwrap();
    let b = start(&["--backend-params", params.to_str().unwrap()]);
    let mut c = SitlClient::new(b.addr, 400.0);
    run(&mut c, FORWARD, 100);
    // SITL stops (paused in a debugger, say) and comes back: the physics carries on.
    std::thread::sleep(std::time::Duration::from_millis(700));
    let ts = c.fdm.timestamp_s;
    run(&mut c, FORWARD, 100);
    assert!(c.fdm.timestamp_s > ts);
    assert_eq!(c.counters.physics_resets, 0);

    // The backend stalls for 1.5 s: SITL re-sends the same frame after a second; both copies
    // are answered alike and the physics steps once.
    let pid = b.child.0.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-STOP", &pid])
            .status()
            .unwrap()
            .success()
    );
    let cont = std::thread::spawn(move || {
        std::thread::sleep(std::time::Duration::from_millis(1500));
        Command::new("kill").args(["-CONT", &pid]).status().unwrap();
    });
    let before = c.fdm.timestamp_s;
    run(&mut c, FORWARD, 1);
    cont.join().unwrap();
    assert!(c.counters.resends >= 1, "{:?}", c.counters);
    assert!(c.fdm.timestamp_s > before);
    run(&mut c, FORWARD, 50);
    assert_eq!(c.counters.physics_resets, 0);
    let (s, log) = stop(b);
    assert!(s["counters"]["duplicates"].as_u64().unwrap() >= 1, "{s}");
    assert!(s["silences"].as_u64().unwrap() >= 1, "{s}");
    assert!(log.iter().any(|l| l.contains("no servo packet from SITL")));
    assert!(log.iter().any(|l| l.contains("SITL is sending again")));
}

#[test]
fn a_world_file_stops_the_hull_at_a_wall_and_sets_the_floor() {
    let dir = tempfile::tempdir().unwrap();
    let world = dir.path().join("wall.toml");
    std::fs::write(
        &world,
        "name = \"wall\"\n\
         obstacles = [{ name = \"wall\", ring = [[2.0, -5.0], [3.0, -5.0], [3.0, 5.0], [2.0, 5.0]] }]\n\
         [floor]\nkind = \"flat\"\ndepth_m = 8.0\n",
    )
    .unwrap();
    let params = dir.path().join("json.toml");
    std::fs::write(&params, "[json]\nstart_depth_m = 3.0\n").unwrap();
    let b = start(&[
        "--world",
        world.to_str().unwrap(),
        "--backend-params",
        params.to_str().unwrap(),
    ]);
    let mut c = SitlClient::new(b.addr, 400.0);
    run(&mut c, NEUTRAL, 1);
    // rng_1 from the world's 8 m floor, not the vehicle file's 50 m: below the sensor
    // (0.127 m under the body origin at about 3 m).
    let rng = f64::from(c.fdm.rangefinder_m[0]);
    assert!((rng - (8.0 - 3.0 - 0.127)).abs() < 0.05, "{rng}");
    run(&mut c, [1100, 1100, 1900, 1900, 1500, 1500], 4000);
    // The BlueROV2's hull radius: half the diagonal of 0.457 m × 0.338 m.
    let radius = 0.5 * 0.457f64.hypot(0.338);
    let x = c.fdm.position[0];
    assert!((x - (2.0 - radius)).abs() < 1e-3, "stopped at {x}");
    assert!(f64::from(c.fdm.velocity_ef[0]).abs() < 1e-3);
    let (s, log) = stop(b);
    assert_eq!(s["contacts"], 1, "{s}");
    assert_eq!(s["contact_events"][0]["with"]["obstacle"], 0, "{s}");
    let warned: Vec<_> = log
        .iter()
        .filter(|l| l.contains("SIM: contact with obstacle 0 at 2.0,"))
        .collect();
    assert_eq!(warned.len(), 1, "{log:?}");
}
