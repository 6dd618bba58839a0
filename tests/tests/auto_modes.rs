//! The emulator flies what ArduSub flies: a mission uploaded by real pymavlink as a
//! QGroundControl user's ground station would (tests/python/auto_mission.py), flown in AUTO by the
//! `vehicle-emu` binary over UDP. The long acceptance flight (the right seed at WPNAV_SPEED 30 cm/s)
//! is `#[ignore]`d; its command and figures are in the README.

mod common;

use serde_json::Value;

/// Starts auto_mission.py with `args`, then the emulator sending to it at `speedup`.
fn run(args: &[&str], speedup: f64, extra: &[&str]) -> Value {
    common::pyemu::run_against_emulator("auto_mission.py", args, speedup, extra)
}

/// A 6 m square uploaded by pymavlink in the first second after boot (NO_SPACE, "Only 0 items are
/// supported", retried), kept as ArduSub keeps it (acceptance radius 0, the non-INT frame),
/// then AUTO and arm: every item reached in order, MISSION_CURRENT following, COMPLETE.
#[test]
fn pymavlink_uploads_a_square_and_the_emulator_flies_it_in_auto() {
    // The position estimate after 1 s instead of SITL's 41 s, to keep the test short.
    let v = run(&["square"], 20.0, &["--set", "SIM_POS_DELAY=1"]);
    println!("{v}");
    assert_eq!(v["upload"], 0, "MAV_MISSION_ACCEPTED: {v}");
    let back = v["download"].as_array().unwrap();
    assert_eq!(back.len(), 6, "{v}");
    for it in &back[1..] {
        assert_eq!(it["command"], 16);
        assert_eq!(
            it["frame"], 3,
            "answered as MAV_FRAME_GLOBAL_RELATIVE_ALT: {it}"
        );
        assert_eq!(
            it["param2"], 0.0,
            "AP_Mission drops the acceptance radius: {it}"
        );
        assert_eq!(it["z"], -2.0);
    }
    assert_eq!(v["wpnav_speed"], 50.0);
    assert_eq!(v["mode_result"], 0, "DO_SET_MODE AUTO accepted: {v}");
    let reached: Vec<u64> = v["reached"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s.as_u64().unwrap())
        .collect();
    assert_eq!(reached, vec![1, 2, 3, 4, 5], "{v}");
    assert_eq!(v["reached_texts"], 5);
    let currents = v["currents"].as_array().unwrap();
    for s in 1..=5u64 {
        assert!(currents.iter().any(|c| c == s), "MISSION_CURRENT {s}: {v}");
    }
    assert_eq!(v["final_state"], 5, "MISSION_STATE_COMPLETE: {v}");
    let t = v["mission_time_s"].as_f64().unwrap();
    // 24 m at 0.5 m/s, plus the dive to 2 m and a stop at each waypoint.
    assert!((48.0..130.0).contains(&t), "{v}");
    let max = v["xtrack_max_m"].as_f64().unwrap();
    assert!(max < 1.5, "{v}");
}

/// The acceptance flight: the right seed (`planner plan params/workspaces/fig8-right.toml --start
/// 0,0 --origin -35.363261,149.16523 --depth 2 --qgc right.plan`) uploaded by pymavlink and flown
/// in AUTO at WPNAV_SPEED 30 cm/s, WPNAV_RADIUS 30 cm. Set SUBSWEEP_RIGHT_PLAN to the .plan file;
/// run with `cargo test --release -p subsweep-tests --test auto_modes -- --ignored --nocapture`.
#[test]
#[ignore]
fn right_seed_in_auto_against_sitl() {
    let plan = std::env::var("SUBSWEEP_RIGHT_PLAN").expect("SUBSWEEP_RIGHT_PLAN=FILE.plan");
    let v = run(&["plan", &plan, "30", "30"], 40.0, &[]);
    println!("{v}");
    let t = v["mission_time_s"].as_f64().unwrap();
    let p95 = v["xtrack_p95_m"].as_f64().unwrap();
    println!("mission time {t:.0} s (SITL 3711 s), cross-track p95 {p95:.3} m (SITL 0.052 m)");
    assert!(
        (t / 3711.0 - 1.0).abs() <= 0.10,
        "mission time {t} s vs SITL 3711 s"
    );
    assert!(
        p95 <= 2.0 * 0.052,
        "cross-track p95 {p95} m vs SITL 0.052 m"
    );
}
