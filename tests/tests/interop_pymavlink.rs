//! Interop with real pymavlink: the `vehicle-emu` binary as a separate process, sending to a
//! pymavlink `udpin` GCS (tests/python/emu_interop.py) that paces itself on the vehicle's
//! `time_boot_ms`. Each test runs the emulator at a speed-up so that a minute of simulated
//! time takes a few seconds of wall time; all assertions are on simulated time.

mod common;

use common::params;
use serde_json::Value;

/// Starts the Python scenario, waits until its socket is bound, then starts the emulator
/// sending to it; returns the scenario's JSON.
fn run_scenario(scenario: &str, speedup: f64, extra: &[&str]) -> Value {
    common::pyemu::run_against_emulator("emu_interop.py", &[scenario], speedup, extra)
}

fn f(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("{key} missing in {v}"))
}

#[test]
fn flight_arm_alt_hold_forward_then_pilot_failsafe() {
    let v = run_scenario("flight", 20.0, &[]);
    // Seen as a submarine ArduPilot vehicle, MANUAL, disarmed, MAVLink 2.
    let hb = &v["first_heartbeat"];
    assert_eq!(hb["type"], 12, "{v}");
    assert_eq!(hb["autopilot"], 3);
    assert_eq!(hb["custom_mode"], 19);
    assert_eq!(hb["base_mode"], 81);
    assert_eq!(
        (hb["sysid"].as_u64(), hb["compid"].as_u64()),
        (Some(1), Some(1))
    );
    assert_eq!(hb["mavlink2"], true);
    // Arming refused at boot with ArduSub's reason, then accepted.
    let refusals = v["refusals"].as_array().unwrap();
    assert!(!refusals.is_empty(), "arming at boot must be refused: {v}");
    assert!(
        v["refusal_texts"]
            .as_array()
            .unwrap()
            .iter()
            .all(|t| t == "Arm: Battery 1 unhealthy"),
        "{v}"
    );
    let armed_ms = f(&v, "armed_ms");
    assert!((2500.0..6000.0).contains(&armed_ms), "{v}");
    assert_eq!(v["arm_text"], true);
    // ALT_HOLD accepted and reported; armed base_mode 209.
    assert_eq!(v["mode_result"], 0);
    assert_eq!(v["mode_after"], 2);
    assert_eq!(v["armed_base_mode"], 209);
    // LOCAL_POSITION_NED only once the position is available (SITL: ~41 s).
    let first_lpn = f(&v, "first_lpn_ms");
    assert!((41_000.0..41_500.0).contains(&first_lpn), "{v}");
    // Forward at full stick, gain 0.5: a plausible BlueROV2 speed (SITL: 1.03 m/s).
    assert!(f(&v, "n_samples") >= 40.0, "3 Hz over 15 s: {v}");
    let speed = f(&v, "forward_speed_mps");
    assert!(
        (0.5..1.3).contains(&speed),
        "forward speed {speed} m/s: {v}"
    );
    assert!(f(&v, "forward_distance_m") > 7.0, "{v}");
    assert!(f(&v, "lateral_drift_m").abs() < 0.5, "{v}");
    // Depth held: descended under the stick, then within 10 cm while moving forward.
    let d0 = f(&v, "depth_start_m");
    assert!(d0 > f(&v, "surface_depth_m") + 1.5, "descended: {v}");
    assert!(f(&v, "depth_max_m") - d0 < 0.10, "{v}");
    assert!(d0 - f(&v, "depth_min_m") < 0.10, "{v}");
    // Pilot input stops: failsafe at 3.0 s, CRITICAL, disarm with it, heartbeat shows it.
    let lost = f(&v, "lost_after_ms");
    assert!(
        (2900.0..=3400.0).contains(&lost),
        "lost after {lost} ms: {v}"
    );
    assert_eq!(v["lost_severity"], 2);
    let disarming = f(&v, "disarming_after_ms");
    assert!((2900.0..=3400.0).contains(&disarming), "{v}");
    assert!(f(&v, "disarmed_heartbeat_after_ms") <= 4200.0, "{v}");
    assert_eq!(v["status_after"], 5, "CRITICAL after a failsafe disarm");
}

#[test]
fn parameter_protocol_with_pymavlink() {
    let v = run_scenario("params", 10.0, &[]);
    let val = |k: &str| v[k]["value"].as_f64().unwrap_or_else(|| panic!("{k}: {v}"));
    assert_eq!(val("JS_GAIN_DEFAULT"), 0.5);
    assert_eq!(val("FS_PILOT_TIMEOUT"), 3.0);
    assert_eq!(val("FS_GCS_ENABLE"), 2.0);
    assert_eq!(val("SYSID_MYGCS"), 255.0);
    assert_eq!(val("SR0_POSITION"), 3.0);
    assert_eq!(val("SIM_POS_DELAY"), 41.0);
    assert_eq!(v["JS_GAIN_DEFAULT"]["type"], 9, "REAL32");
    assert_eq!(v["FS_GCS_ENABLE"]["type"], 2, "INT8");
    assert!(v["missing"].is_null(), "unknown names get no reply: {v}");
    assert_eq!(f(&v, "set_timeout_1_5"), 1.5);
    assert_eq!(f(&v, "set_timeout_10_clamped"), 3.0, "clamped to 0.1..3");
    assert_eq!(f(&v, "set_speedup_read_only"), 10.0, "read only: unchanged");
    assert_eq!(v["readback_timeout"]["value"], 3.0);
    let count = f(&v, "list_count");
    assert!(count > 30.0, "{v}");
    assert_eq!(f(&v, "list_received"), count, "every parameter once: {v}");
    assert_eq!(v["list_has_sr0"], true);
}

#[test]
fn set_message_interval_changes_local_position_rate() {
    let v = run_scenario("interval", 20.0, &["--pos-delay", "5"]);
    let hz = |k: &str| f(&v, k);
    assert!((2.5..3.5).contains(&hz("before_hz")), "default 3 Hz: {v}");
    assert_eq!(v["fast_result"], 0);
    assert!((18.0..22.0).contains(&hz("fast_hz")), "20 Hz: {v}");
    assert_eq!(v["off_result"], 0);
    assert_eq!(hz("off_hz"), 0.0, "disabled: {v}");
    assert_eq!(v["default_result"], 0);
    assert!((2.5..3.5).contains(&hz("default_hz")), "restored: {v}");
    assert_eq!(v["request_message_result"], 0);
    assert_eq!(v["autopilot_version"], true);
    assert!(
        (9.0..11.0).contains(&hz("stream10_hz")),
        "REQUEST_DATA_STREAM: {v}"
    );
}

#[test]
fn garbage_datagrams_neither_stop_nor_delay_the_emulator() {
    let v = run_scenario("garbage", 10.0, &[]);
    assert!(f(&v, "sent_junk") > 50.0, "{v}");
    assert_eq!(f(&v, "lost_manual_control"), 0.0, "input kept flowing: {v}");
    assert_eq!(v["still_armed"], true);
    assert!(f(&v, "n_acks") >= 3.0, "{v}");
    assert_eq!(v["ack_results"], serde_json::json!([0]));
    // A command right behind a 3-byte partial header is answered at once (a stream parser
    // over UDP would hold it ~1 s).
    assert!(f(&v, "max_ack_wall_s") < 0.25, "{v}");
}

/// Range from `(x, y)` along bearing `theta` (rad, clockwise from north) to the south face
/// of the quay wall of params/worlds/quay-ahead.toml (x = 10 m, y in −10..10), within `max_m`.
fn quay_range_m(x: f64, y: f64, theta: f64, max_m: f64) -> Option<f64> {
    let c = theta.cos();
    if c <= 1e-9 || x >= 10.0 {
        return None;
    }
    let t = (10.0 - x) / c;
    let yy = y + t * theta.sin();
    ((-10.0..=10.0).contains(&yy) && t <= max_m).then_some(t)
}

#[test]
fn pymavlink_reads_the_sonars_against_the_worlds_geometry() {
    let world = params("worlds/quay-ahead.toml");
    let v = run_scenario(
        "sonar",
        20.0,
        &[
            "--pos-delay",
            "5",
            "--home-depth",
            "3",
            "--world",
            world.to_str().unwrap(),
        ],
    );
    let od = v["obstacle_distance"]
        .as_array()
        .expect("obstacle_distance");
    // 24 s of simulated time at the default 2 Hz.
    assert!(
        od.len() >= 40,
        "OBSTACLE_DISTANCE at about 2 Hz: {} messages",
        od.len()
    );
    let (mut near_ok, mut near_n, mut clear_ok, mut clear_n) = (0, 0, 0, 0);
    for m in od {
        assert_eq!(m["n"], 72, "72 distances");
        assert_eq!(m["frame"], 12, "MAV_FRAME_BODY_FRD");
        assert_eq!(m["increment"], 5);
        assert_eq!(m["increment_f"].as_f64(), Some(5.0));
        assert_eq!(m["angle_offset"].as_f64(), Some(0.0));
        let (min_cm, max_cm) = (f(m, "min_distance"), f(m, "max_distance"));
        assert_eq!((min_cm, max_cm), (75.0, 2000.0), "the sonar's 0.75-20 m");
        let p = &m["pose"];
        let (x, y, yaw) = (f(p, "x"), f(p, "y"), f(p, "yaw"));
        for (j, d) in m["distances"].as_array().unwrap().iter().enumerate() {
            let d = d.as_u64().unwrap();
            if d == u64::from(u16::MAX) {
                continue; // not swept since the previous message
            }
            // Whatever in the bin (±2.5°) and the beam (±1°) is nearest gives the echo.
            let centre = yaw + (j as f64 * 5.0).to_radians();
            let ranges: Vec<Option<f64>> = (-35..=35)
                .map(|k| quay_range_m(x, y, centre + (k as f64 * 0.1).to_radians(), 20.0))
                .collect();
            if ranges.iter().all(Option::is_some) {
                // A bin holds the nearest echo of the pings in it so far (a pass may be cut
                // by a message): a range the wall gives somewhere in the bin and its beam,
                // within 5 cm noise (σ), 1.7 cm samples, 1 cm rounding and the pose's drift.
                let lo = ranges.iter().flatten().fold(f64::MAX, |a, &b| a.min(b));
                let hi = ranges.iter().flatten().fold(0.0, |a: f64, &b| a.max(b));
                near_n += 1;
                if (lo - 0.3..=hi + 0.3).contains(&(d as f64 / 100.0)) {
                    near_ok += 1;
                }
            } else if ranges.iter().all(Option::is_none) {
                clear_n += 1;
                if d as f64 == max_cm + 1.0 {
                    clear_ok += 1;
                }
            }
        }
    }
    // The wall covers ±45° ahead at 10 m: about 16 whole bins, each swept at least once.
    assert!(near_n >= 14, "bins that see the wall: {near_n}");
    assert!(
        near_ok as f64 >= 0.9 * near_n as f64,
        "{near_ok} of {near_n} wall bins at the geometry's range"
    );
    assert!(clear_n >= 40, "bins in open water: {clear_n}");
    // 0.5 % spurious echoes a ping, about 5 pings a bin, a pass reported in up to two
    // messages: a few percent of open-water readings (4 of 105 measured) are echoes of nothing.
    assert!(
        clear_ok as f64 >= 0.9 * clear_n as f64,
        "{clear_ok} of {clear_n} open-water bins say max_distance + 1"
    );

    let ds = v["distance_sensor"].as_array().expect("distance_sensor");
    assert!(
        ds.len() >= 200,
        "DISTANCE_SENSOR at about 10 Hz: {}",
        ds.len()
    );
    let mut floor_ok = 0;
    for m in ds {
        assert_eq!(m["orientation"], 25, "MAV_SENSOR_ROTATION_PITCH_270");
        assert_eq!(
            (f(m, "min_distance"), f(m, "max_distance")),
            (50.0, 10000.0)
        );
        // The world's floor at 15 m below the vehicle's depth (2 cm noise, 1 cm rounding).
        let want_m = 15.0 - f(&m["pose"], "z");
        if (f(m, "current_distance") / 100.0 - want_m).abs() <= 0.1 {
            floor_ok += 1;
        }
    }
    assert!(
        floor_ok as f64 >= 0.9 * ds.len() as f64,
        "{floor_ok} of {} echosounder readings at the floor",
        ds.len()
    );
}

/// The truth as ArduPilot SITL streams it (`SIM::simstate_send`, `SIM::sim_state_send`):
/// SIMSTATE in EXTRA1 beside ATTITUDE, SIM_STATE on REQUEST_MESSAGE and SET_MESSAGE_INTERVAL,
/// decoded by pymavlink and checked against LOCAL_POSITION_NED of a `perfect` vehicle (the
/// shipped file) at the same instants: on `perfect` the estimate is the truth, so both must
/// agree to the resolution of their fields.
#[test]
fn simstate_and_sim_state_stream_the_truth_as_sitl_does() {
    let v = run_scenario("truth", 20.0, &["--pos-delay", "2"]);
    assert_eq!(v["mode_result"], 0, "{v}");
    assert_eq!(v["request_result"], 0, "REQUEST_MESSAGE SIM_STATE: {v}");
    assert_eq!(v["requested"], true, "SIM_STATE answered on request: {v}");
    assert_eq!(
        v["interval_result"], 0,
        "SET_MESSAGE_INTERVAL SIM_STATE: {v}"
    );
    let rows = |k: &str| -> Vec<Vec<f64>> {
        v[k].as_array()
            .unwrap_or_else(|| panic!("{k} missing"))
            .iter()
            .map(|r| {
                r.as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect()
            })
            .collect()
    };
    let (lpn, att, simstate, sim_state) = (
        rows("lpn"),
        rows("attitude"),
        rows("simstate"),
        rows("sim_state"),
    );
    // 10 s of vehicle time: EXTRA1 at ArduSub's 10 Hz, SIM_STATE and LOCAL_POSITION_NED at
    // the 10 Hz asked for.
    for (name, n) in [
        ("ATTITUDE", att.len()),
        ("SIMSTATE", simstate.len()),
        ("SIM_STATE", sim_state.len()),
        ("LOCAL_POSITION_NED", lpn.len()),
    ] {
        assert!((90..=110).contains(&n), "{name}: {n} in 10 s");
    }
    let origin = v["origin"].as_array().expect("GPS_GLOBAL_ORIGIN");
    let (lat0, lon0) = (
        origin[0].as_i64().unwrap() as i32,
        origin[1].as_i64().unwrap() as i32,
    );
    let alt0_m = origin[2].as_f64().unwrap() / 1000.0;
    let plane = geodesy::TangentPlane::new(geodesy::GeoOrigin::from_e7(lat0, lon0));
    let at = |table: &[Vec<f64>], t: f64| table.iter().find(|r| r[0] == t).cloned();
    let mut paired = 0;
    let mut travelled_m: f64 = 0.0;
    for p in &lpn {
        let t = p[0];
        let (Some(s), Some(q), Some(a)) = (at(&simstate, t), at(&sim_state, t), at(&att, t)) else {
            continue;
        };
        paired += 1;
        // SIMSTATE: attitude and body rates as ATTITUDE has them on `perfect`.
        for k in 0..3 {
            assert!(
                (s[1 + k] - a[1 + k]).abs() < 1e-6,
                "angle {k} at {t}: {s:?} {a:?}"
            );
            assert!(
                (s[7 + k] - a[4 + k]).abs() < 1e-6,
                "rate {k} at {t}: {s:?} {a:?}"
            );
        }
        // lat/lng degE7 on the origin's tangent plane: LOCAL_POSITION_NED's x, y (1e-7° is
        // 1.1 cm of latitude).
        let [n, e] = plane.to_local(s[11] * 1e-7, s[10] * 1e-7);
        assert!(
            (n - p[1]).abs() < 0.02 && (e - p[2]).abs() < 0.02,
            "SIMSTATE at {t}: ({n}, {e}) vs LOCAL_POSITION_NED {p:?}"
        );
        travelled_m = travelled_m.max(n.hypot(e));
        // The accelerometer's specific force: about g, pointing up in the body frame.
        let f = (s[4].powi(2) + s[5].powi(2) + s[6].powi(2)).sqrt();
        assert!(
            (8.8..10.8).contains(&f) && s[6] < -8.5,
            "accel at {t}: {s:?}"
        );
        // SIM_STATE: the same truth, plus the quaternion, altitude and NED velocity.
        let qn = (q[1].powi(2) + q[2].powi(2) + q[3].powi(2) + q[4].powi(2)).sqrt();
        assert!((qn - 1.0).abs() < 1e-5, "unit quaternion at {t}: {q:?}");
        let yaw_q =
            (2.0 * (q[1] * q[4] + q[2] * q[3])).atan2(1.0 - 2.0 * (q[3].powi(2) + q[4].powi(2)));
        let dyaw = (yaw_q - q[7] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
            - std::f64::consts::PI;
        assert!(dyaw.abs() < 1e-4, "yaw of the quaternion at {t}: {q:?}");
        for k in 0..3 {
            assert_eq!(
                q[5 + k],
                s[1 + k],
                "SIM_STATE angle {k} = SIMSTATE's at {t}"
            );
            assert_eq!(
                q[8 + k],
                s[4 + k],
                "SIM_STATE accel {k} = SIMSTATE's at {t}"
            );
            assert_eq!(
                q[11 + k],
                s[7 + k],
                "SIM_STATE gyro {k} = SIMSTATE's at {t}"
            );
            assert!(
                (q[19 + k] - p[4 + k]).abs() < 1e-4,
                "velocity {k} at {t}: {q:?} vs {p:?}"
            );
        }
        // SITL fills the float lat/lon with degE7 (state.latitude*1.0e7): SIMSTATE's, rounded
        // to a float (the lat_int/lon_int extensions are not sent: the workspace
        // builds mavlink without message extensions); alt is above MSL.
        assert!(
            q[14] == s[10] as f32 as f64 && q[15] == s[11] as f32 as f64,
            "SIM_STATE lat/lon at {t}: {q:?} vs SIMSTATE {s:?}"
        );
        assert!(
            (q[16] - (alt0_m - p[3])).abs() < 2e-3,
            "alt at {t}: {} vs {}",
            q[16],
            alt0_m - p[3]
        );
    }
    assert!(paired >= 80, "{paired} instants with all four messages");
    assert!(travelled_m > 1.0, "the vehicle moved: {travelled_m} m");
}
