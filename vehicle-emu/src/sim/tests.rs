//! The sim as a whole: the protocol handlers composed with the autopilot and the model, on simulated time.

#![cfg(test)]

use super::*;
use crate::autopilot::FORCE_ARM_MAGIC;
use crate::protocol::mission_store::{REQUEST_RESEND_MS, UPLOAD_TIMEOUT_MS};
use crate::protocol::params::{PARAM_READS_PER_INSTANT, PARAM_SEND_MAX, PARAM_SEND_PERIOD_US};
use mavedge::SigningKey;
use mavlink::dialects::ardupilotmega::*;

fn gcs() -> MavHeader {
    MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    }
}

fn texts(out: &[Outgoing]) -> Vec<String> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_string()),
            _ => None,
        })
        .collect()
}

fn acks(out: &[Outgoing]) -> Vec<(MavCmd, MavResult)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::COMMAND_ACK(a) => Some((a.command, a.result)),
            _ => None,
        })
        .collect()
}

fn arm_cmd() -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
        param1: 1.0,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

fn manual(x: i16, z: i16) -> MavMessage {
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x,
        z,
        target: 1,
        ..Default::default()
    })
}

fn hb() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        ..Default::default()
    })
}

/// Runs `secs` of simulated time with the GCS sending heartbeats at 1 Hz and (when
/// `input` is Some) MANUAL_CONTROL at 10 Hz; returns everything sent.
fn fly(sim: &mut Sim, secs: f64, input: Option<(i16, i16)>) -> Vec<Outgoing> {
    let end = sim.time_us() + (secs * 1e6) as u64;
    let mut out = Vec::new();
    while sim.time_us() < end {
        let t = sim.time_us();
        if t.is_multiple_of(1_000_000) {
            sim.handle(0, &gcs(), &hb());
        }
        if let Some((x, z)) = input
            && t.is_multiple_of(100_000)
        {
            sim.handle(0, &gcs(), &manual(x, z));
        }
        sim.step();
        out.extend(sim.drain_outbox());
    }
    out
}

#[test]
fn boot_sequence_as_sitl() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    let out = fly(&mut sim, 0.99, None);
    assert!(
        !out.iter()
            .any(|o| matches!(o.msg, MavMessage::HEARTBEAT(_))),
        "no heartbeat before ~1 s"
    );
    let out = fly(&mut sim, 1.1, None);
    assert!(
        out.iter()
            .any(|o| matches!(o.msg, MavMessage::HEARTBEAT(_)))
    );
    // Arming at 2.1 s: refused with the battery reason.
    sim.handle(0, &gcs(), &arm_cmd());
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(
        acks(&out),
        vec![(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            MavResult::MAV_RESULT_FAILED
        )]
    );
    assert_eq!(texts(&out), vec!["Arm: Battery 1 unhealthy"]);
    fly(&mut sim, 1.0, Some((0, 500)));
    sim.handle(0, &gcs(), &arm_cmd());
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(acks(&out)[0].1, MavResult::MAV_RESULT_ACCEPTED);
    assert!(sim.autopilot.armed);
    assert_eq!(texts(&out), vec!["Arming motors"]);
    // No LOCAL_POSITION_NED until SIM_POS_DELAY.
    let out = fly(&mut sim, 5.0, Some((0, 500)));
    assert!(
        !out.iter()
            .any(|o| matches!(o.msg, MavMessage::LOCAL_POSITION_NED(_)))
    );
}

#[test]
fn arming_needs_a_gcs_heartbeat() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    sim.run_until(4_000_000);
    sim.drain_outbox().for_each(drop);
    sim.handle(0, &gcs(), &arm_cmd());
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(acks(&out)[0].1, MavResult::MAV_RESULT_FAILED);
    assert_eq!(texts(&out), vec!["Arm: GCS heartbeat not seen"]);
    // Forced arming (param2 = 21196) skips the checks.
    let mut force = arm_cmd();
    if let MavMessage::COMMAND_LONG(c) = &mut force {
        c.param2 = FORCE_ARM_MAGIC;
    }
    sim.handle(0, &gcs(), &force);
    assert!(sim.autopilot.armed);
}

#[test]
fn pilot_input_failsafe_fires_at_three_seconds() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    fly(&mut sim, 4.0, Some((0, 500)));
    sim.handle(0, &gcs(), &arm_cmd());
    fly(&mut sim, 2.0, Some((500, 500)));
    assert!(sim.autopilot.armed);
    assert_eq!(sim.pwm[0], 1400, "forward x=500 → 1400 on motor 1");
    let last_input_ms = sim.failsafe.last_pilot_input_ms();
    // Heartbeats continue, input stops.
    let mut fired_ms = None;
    let mut disarm_ms = None;
    let mut neutral_ms = None;
    while sim.time_us() < (last_input_ms + 5000) * 1000 {
        let out = fly(&mut sim, 0.0025, None);
        let t = texts(&out);
        if t.iter().any(|s| s == "Lost manual control") {
            fired_ms = Some(sim.time_boot_ms() as u64);
        }
        if t.iter().any(|s| s == "Disarming motors") {
            disarm_ms = Some(sim.time_boot_ms() as u64);
        }
        if neutral_ms.is_none() && sim.pwm == [1500; 6] {
            neutral_ms = Some(sim.time_boot_ms() as u64);
        }
    }
    let fired = fired_ms.expect("failsafe fired") - last_input_ms;
    assert!(
        (3000..=3025).contains(&fired),
        "fired {fired} ms after input"
    );
    assert_eq!(disarm_ms, fired_ms, "disarmed in the same check");
    assert!(disarm_ms.unwrap() - last_input_ms <= 3025);
    assert!(!sim.autopilot.armed);
    assert!(neutral_ms.unwrap() - last_input_ms <= 3025);
    let MavMessage::HEARTBEAT(h) = streams::heartbeat(&sim.telemetry()) else {
        panic!()
    };
    assert_eq!(h.system_status, MavState::MAV_STATE_CRITICAL);
    assert_eq!(h.base_mode.bits(), 81);
    // Neutral input streaming again: re-arming accepted.
    fly(&mut sim, 0.5, Some((0, 500)));
    sim.handle(0, &gcs(), &arm_cmd());
    assert!(sim.autopilot.armed);
}

#[test]
fn gcs_failsafe_fires_after_five_seconds_and_clears() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    // FS_PILOT_INPUT off so that only the GCS failsafe can act.
    sim.params.set_by_name("FS_PILOT_INPUT", 0.0).unwrap();
    fly(&mut sim, 4.0, None);
    sim.handle(0, &gcs(), &arm_cmd());
    assert!(sim.autopilot.armed);
    // The last heartbeat goes out at 4.0 s.
    fly(&mut sim, 1.0, None);
    let last_hb_ms = 4000;
    let mut lost = None;
    while sim.time_us() < 12_000_000 {
        sim.step();
        let out: Vec<_> = sim.drain_outbox().collect();
        if texts(&out)
            .iter()
            .any(|s| s == "MYGCS: 255, heartbeat lost")
        {
            lost = Some(sim.time_boot_ms() as u64);
            assert!(texts(&out).contains(&"Disarming motors".to_string()));
        }
    }
    let lost = lost.expect("GCS failsafe") - last_hb_ms;
    assert!((5000..=5340).contains(&lost), "{lost} ms");
    assert!(!sim.autopilot.armed);
    let out = fly(&mut sim, 1.0, None);
    assert!(texts(&out).contains(&"GCS Failsafe Cleared".to_string()));
}

#[test]
fn rc_override_expires_after_rc_override_time() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    sim.params.set_by_name("FS_PILOT_INPUT", 0.0).unwrap();
    sim.run_until(4_000_000);
    sim.force_arm_for_test();
    let ov = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
        chan1_raw: u16::MAX,
        chan2_raw: u16::MAX,
        chan3_raw: 1500,
        chan4_raw: 1500,
        chan5_raw: 1600,
        chan6_raw: 1500,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    sim.handle(0, &gcs(), &ov);
    sim.run_until(5_000_000);
    assert_eq!(
        &sim.pwm[..4],
        &[1400, 1400, 1600, 1600],
        "override forward 1600 = MANUAL_CONTROL x=500"
    );
    sim.run_until(6_990_000);
    assert_eq!(sim.pwm[0], 1400);
    sim.run_until(7_010_000);
    assert_eq!(sim.pwm, [1500; 6], "override expired at 3 s");
    assert!(sim.autopilot.armed, "no failsafe with FS_PILOT_INPUT 0");
}

#[test]
fn pilot_input_only_from_mygcs_for_this_vehicle() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    sim.run_until(4_000_000);
    sim.force_arm_for_test();
    let other = MavHeader {
        system_id: 42,
        ..gcs()
    };
    sim.handle(0, &other, &manual(1000, 500));
    let mut wrong = manual(1000, 500);
    if let MavMessage::MANUAL_CONTROL(m) = &mut wrong {
        m.target = 7;
    }
    sim.handle(0, &gcs(), &wrong);
    sim.step();
    assert_eq!(sim.pwm[..4], [1500; 4]);
    assert_eq!(sim.counters.wrong_sender, 1);
    assert_eq!(sim.counters.wrong_target, 1);
    let mut wild = manual(5000, 500);
    if let MavMessage::MANUAL_CONTROL(m) = &mut wild {
        m.y = -3000;
    }
    sim.handle(0, &gcs(), &wild);
    sim.step();
    assert_eq!(sim.counters.out_of_range, 1);
    assert_eq!(sim.channels()[4], 1900, "clamped to 1900");
}

#[test]
#[allow(deprecated)]
fn modes_by_command_and_set_mode() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    let cmd = set_mode_cmd;
    sim.handle(0, &gcs(), &cmd(2.0));
    assert_eq!(sim.autopilot.mode.number(), 2);
    sim.handle(0, &gcs(), &cmd(4.0));
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(acks(&out)[0].1, MavResult::MAV_RESULT_ACCEPTED);
    assert_eq!(acks(&out)[1].1, MavResult::MAV_RESULT_FAILED);
    assert_eq!(sim.autopilot.mode.number(), 2);
    let sm = MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 0,
        target_system: 1,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    sim.handle(0, &gcs(), &sm);
    assert_eq!(sim.autopilot.mode.number(), 0);
    // Not for us: ignored and counted.
    let sm = MavMessage::SET_MODE(SET_MODE_DATA {
        custom_mode: 19,
        target_system: 9,
        base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    });
    sim.handle(0, &gcs(), &sm);
    assert_eq!(sim.autopilot.mode.number(), 0);
    assert_eq!(sim.counters.wrong_target, 1);
}

#[test]
fn params_over_mavlink() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    sim.handle(
        0,
        &gcs(),
        &MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        }),
    );
    // Queued, not a burst: nothing at once, then at most PARAM_SEND_MAX per period.
    assert_eq!(sim.drain_outbox().count(), 0);
    let n = sim.params.len();
    let mut got = Vec::new();
    let t0 = sim.time_us();
    while sim.param_list_pending(0) {
        sim.step();
        let pv: Vec<u16> = sim
            .drain_outbox()
            .filter_map(|o| match o.msg {
                MavMessage::PARAM_VALUE(v) => Some(v.param_index),
                _ => None,
            })
            .collect();
        assert!(pv.len() <= PARAM_SEND_MAX, "{} in one step", pv.len());
        got.extend(pv);
    }
    assert_eq!(
        got,
        (0..n as u16).collect::<Vec<_>>(),
        "every parameter once, in order"
    );
    let took_us = sim.time_us() - t0;
    let min_us = (n.div_ceil(PARAM_SEND_MAX) as u64 - 1) * PARAM_SEND_PERIOD_US;
    assert!(took_us >= min_us, "{took_us} µs for {n}");
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 9.0,
        target_system: 1,
        target_component: 1,
        param_id: "FS_PILOT_TIMEOUT".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    sim.handle(0, &gcs(), &set);
    let out: Vec<_> = sim.drain_outbox().collect();
    let MavMessage::PARAM_VALUE(v) = &out[0].msg else {
        panic!("{out:?}")
    };
    assert_eq!(v.param_id.to_str().unwrap(), "FS_PILOT_TIMEOUT");
    assert_eq!(v.param_value, 3.0, "clamped to the range");
    assert_eq!(sim.counters.out_of_range, 1);
    // Current set by parameter moves the vehicle.
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: 0.5,
        target_system: 1,
        target_component: 1,
        param_id: "SIM_CURRENT_E".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
    });
    sim.handle(0, &gcs(), &set);
    sim.run_until(20_000_000);
    assert!(sim.state.pos_ned_m.y > 1.0, "{:?}", sim.state.pos_ned_m);
}

/// Issue 11's amplifier: a flood of PARAM_REQUEST_LIST, PARAM_REQUEST_READ and
/// REQUEST_MESSAGE must not multiply the replies. 1000 of each per simulated second,
/// for 2 s: PARAM_VALUEs stay at the stream's rate, reads at 20 an instant, a
/// requested message at one an instant.
#[test]
fn request_floods_do_not_amplify() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: 1,
        target_component: 1,
    });
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: 3,
        target_system: 1,
        target_component: 1,
        param_id: "".into(),
    });
    let req = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
        param1: AUTOPILOT_VERSION_DATA::ID as f32,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    let (mut pv, mut av, mut requests) = (0usize, 0usize, 0usize);
    let end = sim.time_us() + 2_000_000;
    while sim.time_us() < end {
        // Three of each per 2.5 ms step: 1200 per simulated second.
        for _ in 0..3 {
            for m in [&list, &read, &req] {
                sim.handle(0, &gcs(), m);
                requests += 1;
            }
        }
        sim.step();
        for o in sim.drain_outbox() {
            match o.msg {
                MavMessage::PARAM_VALUE(_) => pv += 1,
                MavMessage::AUTOPILOT_VERSION(_) => av += 1,
                _ => {}
            }
        }
    }
    let steps = 800;
    // Reads: 3 an instant (under the 20 cap) = 2400; the list stream adds at most
    // 5 per 10 ms = 1000, restarted by each request but never more than that rate.
    assert!(
        pv <= 3 * steps + 2 * 500 + 5,
        "{pv} PARAM_VALUE for {requests} requests"
    );
    assert_eq!(
        av, steps,
        "one AUTOPILOT_VERSION an instant, not one a request"
    );
    // 21 reads at one instant: the 21st is dropped, as ArduPilot's full queue.
    let n = sim.drain_outbox().count();
    assert_eq!(n, 0);
    for _ in 0..21 {
        sim.handle(0, &gcs(), &read);
    }
    let replies = sim
        .drain_outbox()
        .filter(|o| matches!(o.msg, MavMessage::PARAM_VALUE(_)))
        .count();
    assert_eq!(replies, PARAM_READS_PER_INSTANT as usize);
}

#[test]
#[allow(deprecated)]
fn mission_messages_for_another_vehicle_are_not_ours() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    // Past the boot-time NO_SPACE.
    sim.run_until(crate::protocol::mission_store::MISSION_INIT_MS * 1000);
    sim.drain_outbox().for_each(drop);
    let count = |target_system| {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: 3,
            target_system,
            target_component: 1,
            ..Default::default()
        })
    };
    sim.handle(0, &gcs(), &count(7));
    assert_eq!(sim.drain_outbox().count(), 0);
    assert_eq!(sim.counters.wrong_target, 1);
    sim.handle(0, &gcs(), &count(1));
    assert!(
        sim.drain_outbox()
            .any(|o| matches!(o.msg, MavMessage::MISSION_REQUEST(_)))
    );
}

#[test]
fn setup_signing_is_refused_while_armed_and_passed_on_when_not() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    let setup = |k: [u8; 32], ts, target_system| {
        MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
            initial_timestamp: ts,
            target_system,
            target_component: 1,
            secret_key: k,
        })
    };
    sim.handle(0, &gcs(), &setup([5; 32], 99, 8));
    assert_eq!(sim.take_signing_setup(), None, "for another vehicle");
    sim.run_until(4_000_000);
    sim.force_arm_for_test();
    sim.drain_outbox().for_each(drop);
    sim.handle(0, &gcs(), &setup([5; 32], 99, 1));
    assert_eq!(sim.take_signing_setup(), None);
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(texts(&out), vec!["ERROR: Won't setup signing when armed"]);
    sim.autopilot.disarm(&mut Vec::new());
    sim.handle(1, &gcs(), &setup([5; 32], 99, 1));
    let got = sim.take_signing_setup().expect("accepted disarmed");
    assert_eq!(
        (got.key.clone(), got.initial_timestamp, got.link),
        (SigningKey([5; 32]), 99, 1)
    );
    assert!(!got.disables());
    sim.handle(0, &gcs(), &setup([0; 32], 0, 0));
    assert!(
        sim.take_signing_setup().unwrap().disables(),
        "all zero, broadcast"
    );
    sim.handle(0, &gcs(), &setup([0; 32], 1, 1));
    assert!(
        !sim.take_signing_setup().unwrap().disables(),
        "ArduPilot: a zero key with a timestamp is a key"
    );
}

/// Flies with the real BlueROV2 model: GCS heartbeats at 1 Hz and MANUAL_CONTROL
/// (x, y, z, r) at 10 Hz for `secs`.
fn fly_sticks(sim: &mut Sim, secs: f64, x: i16, z: i16, r: i16) {
    let end = sim.time_us() + (secs * 1e6) as u64;
    while sim.time_us() < end {
        let t = sim.time_us();
        if t.is_multiple_of(1_000_000) {
            sim.handle(0, &gcs(), &hb());
        }
        if t.is_multiple_of(100_000) {
            let m = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                z,
                r,
                target: 1,
                ..Default::default()
            });
            sim.handle(0, &gcs(), &m);
        }
        sim.step();
        sim.drain_outbox().for_each(drop);
    }
}

fn deep_sim(depth_m: f64) -> Sim {
    let cfg = SimConfig {
        home_depth_m: depth_m,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, Default::default());
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    sim.handle(0, &gcs(), &arm_cmd());
    assert!(sim.autopilot.armed);
    sim
}

fn set_mode_cmd(mode: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        param1: 1.0,
        param2: mode,
        target_system: 1,
        ..Default::default()
    })
}

#[test]
fn alt_hold_holds_depth_and_heading_while_moving_forward() {
    let mut sim = deep_sim(3.0);
    sim.handle(0, &gcs(), &set_mode_cmd(2.0));
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    let d0 = sim.state.pos_ned_m.z;
    let yaw0 = sim.estimate().yaw_rad;
    let x0 = sim.state.pos_ned_m.x;
    let (mut dmin, mut dmax) = (d0, d0);
    for _ in 0..150 {
        fly_sticks(&mut sim, 0.1, 1000, 500, 0);
        dmin = dmin.min(sim.state.pos_ned_m.z);
        dmax = dmax.max(sim.state.pos_ned_m.z);
    }
    assert!(
        dmax - d0 < 0.1 && d0 - dmin < 0.1,
        "{dmin}..{dmax} about {d0}"
    );
    assert!((sim.estimate().yaw_rad - yaw0).abs() < 0.03);
    let v = sim.vel_ned_mps()[0];
    assert!((0.5..1.3).contains(&v), "forward {v} m/s");
    assert!(sim.state.pos_ned_m.x - x0 > 8.0);
    let (roll, pitch, _) = sim.state.att.euler_angles();
    assert!(roll.abs() < 0.05 && pitch.abs() < 0.1, "{roll} {pitch}");
}

#[test]
fn alt_hold_climbs_and_descends_with_the_throttle_stick() {
    let mut sim = deep_sim(3.0);
    sim.handle(0, &gcs(), &set_mode_cmd(2.0));
    fly_sticks(&mut sim, 2.0, 0, 500, 0);
    let d0 = sim.state.pos_ned_m.z;
    fly_sticks(&mut sim, 5.0, 0, 200, 0);
    let d1 = sim.state.pos_ned_m.z;
    assert!(d1 - d0 > 1.0, "descended {d0} → {d1}");
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    let d2 = sim.state.pos_ned_m.z;
    fly_sticks(&mut sim, 5.0, 0, 500, 0);
    assert!(
        (sim.state.pos_ned_m.z - d2).abs() < 0.1,
        "held after release"
    );
    fly_sticks(&mut sim, 4.0, 0, 800, 0);
    assert!(sim.state.pos_ned_m.z < d2 - 0.8, "climbed");
}

#[test]
fn stabilize_holds_heading_after_a_turn() {
    let mut sim = deep_sim(3.0);
    sim.handle(0, &gcs(), &set_mode_cmd(0.0));
    fly_sticks(&mut sim, 2.0, 0, 500, 500);
    let turned = sim.estimate().yaw_rad;
    assert!(turned > 0.5, "turned clockwise: {turned}");
    fly_sticks(&mut sim, 1.0, 0, 500, 0);
    let settled = sim.estimate().yaw_rad;
    fly_sticks(&mut sim, 5.0, 0, 500, 0);
    let later = sim.estimate().yaw_rad;
    assert!((later - settled).abs() < 0.05, "{settled} → {later}");
    assert!(sim.estimate().rates_radps[2].abs() < 0.02);
}

#[test]
fn surface_mode_rises_to_the_surface() {
    let mut sim = deep_sim(5.0);
    sim.handle(0, &gcs(), &set_mode_cmd(2.0));
    fly_sticks(&mut sim, 2.0, 0, 500, 0);
    assert!(sim.state.pos_ned_m.z > 4.0);
    sim.handle(0, &gcs(), &set_mode_cmd(9.0));
    assert_eq!(sim.autopilot.mode.number(), 9);
    fly_sticks(&mut sim, 20.0, 0, 500, 0);
    assert!(sim.state.pos_ned_m.z < 0.4, "{}", sim.state.pos_ned_m.z);
}

/// (time ms, message) of everything sent while stepping `secs` of simulated time with no frame arriving.
fn silent(sim: &mut Sim, secs: f64) -> Vec<(u64, MavMessage)> {
    let end = sim.time_us() + (secs * 1e6) as u64;
    let mut out = Vec::new();
    while sim.time_us() < end {
        sim.step();
        let t = sim.time_boot_ms() as u64;
        out.extend(sim.drain_outbox().map(|o| (t, o.msg)));
    }
    out
}

/// The mission upload's timers run from the sim's clock: with no frame arriving at all, the
/// request for the next item goes out again after 1 s of simulated time (and every second
/// after), and the upload is cancelled 8 s after the last item, with ArduPilot's text.
#[test]
#[allow(deprecated, clippy::needless_update)] // MISSION_COUNT's extension fields
fn a_stalled_upload_is_asked_again_each_second_and_cancelled_at_eight() {
    let mut sim = Sim::new(SimConfig::default(), Default::default());
    sim.run_until(2_000_000);
    sim.drain_outbox().for_each(drop);
    let count = MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 3,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    sim.handle(0, &gcs(), &count);
    let first: Vec<_> = sim.drain_outbox().collect();
    assert!(matches!(
        first[..],
        [Outgoing {
            link: Some(0),
            msg: MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA { seq: 0, .. })
        }]
    ));
    let item = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
        seq: 0,
        target_system: 1,
        target_component: 1,
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        ..Default::default()
    });
    sim.handle(0, &gcs(), &item);
    let last_item_ms = sim.time_boot_ms() as u64;
    sim.drain_outbox().for_each(drop);
    let out = silent(&mut sim, 9.0);
    let requests: Vec<u64> = out
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::MISSION_REQUEST(r) => {
                assert_eq!((r.seq, r.target_system, r.target_component), (1, 255, 190));
                Some(t - last_item_ms)
            }
            _ => None,
        })
        .collect();
    // Resent at the first step after more than REQUEST_RESEND_MS since the last request
    // (steps of 2.5 ms: 1 to 3 ms late), until the cancel.
    assert_eq!(requests.len(), 7, "{requests:?}");
    let mut last = 0;
    for dt in &requests {
        assert!(
            (REQUEST_RESEND_MS + 1..=REQUEST_RESEND_MS + 3).contains(&(dt - last)),
            "{requests:?}"
        );
        last = *dt;
    }
    let cancelled: Vec<u64> = out
        .iter()
        .filter_map(|(t, m)| match m {
            MavMessage::MISSION_ACK(a) => {
                assert_eq!(a.mavtype, MavMissionResult::MAV_MISSION_OPERATION_CANCELLED);
                assert_eq!((a.target_system, a.target_component), (255, 190));
                Some(t - last_item_ms)
            }
            _ => None,
        })
        .collect();
    assert_eq!(cancelled.len(), 1, "{cancelled:?}");
    assert!(
        (UPLOAD_TIMEOUT_MS..=UPLOAD_TIMEOUT_MS + 3).contains(&cancelled[0]),
        "cancelled at +{} ms",
        cancelled[0]
    );
    assert!(out.iter().any(|(t, m)| matches!(m, MavMessage::STATUSTEXT(s)
        if s.text.to_str().unwrap() == "Mission upload timeout" && *t - last_item_ms == cancelled[0])));
    assert!(
        requests.iter().all(|&r| r < cancelled[0]),
        "no request after the cancel"
    );
    // ArduPilot writes each item as it arrives: item 0 stays, nothing after it.
    assert_eq!(sim.mission.items().len(), 1, "what was written stays");
}

fn lockstep_set(value: f32) -> MavMessage {
    MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: value,
        target_system: 1,
        target_component: 1,
        param_id: "SIM_LOCKSTEP".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT8,
    })
}

fn lockstep_value(out: &[Outgoing]) -> Vec<(Option<usize>, f32)> {
    out.iter()
        .filter_map(|o| match &o.msg {
            MavMessage::PARAM_VALUE(v) if v.param_id.to_str().unwrap() == "SIM_LOCKSTEP" => {
                Some((o.link, v.param_value))
            }
            _ => None,
        })
        .collect()
}

fn ask_interval_20hz() -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
        param1: LOCAL_POSITION_NED_DATA::ID as f32,
        param2: 50_000.0,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    })
}

/// Lockstep is the simulator's configuration, never a client's request: started without it,
/// SIM_LOCKSTEP reads 0, a PARAM_SET to 1 is refused as ArduPilot refuses a read-only
/// parameter (the unchanged value on the requesting link, a STATUSTEXT saying why), and
/// simulated time never waits for anyone.
#[test]
fn without_lockstep_a_client_cannot_turn_it_on() {
    let cfg = SimConfig {
        pos_delay_s: 0.0,
        n_links: 2,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, Default::default());
    sim.run_until(1_000_000);
    sim.drain_outbox().for_each(drop);
    let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: 1,
        target_component: 1,
        param_id: "SIM_LOCKSTEP".into(),
    });
    sim.handle(1, &gcs(), &read);
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(lockstep_value(&out), [(Some(1), 0.0)], "reads 0");
    sim.handle(1, &gcs(), &hb());
    sim.handle(1, &gcs(), &lockstep_set(1.0));
    sim.handle(1, &gcs(), &ask_interval_20hz());
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(lockstep_value(&out), [(Some(1), 0.0)], "refused: still 0");
    assert_eq!(
        texts(&out),
        ["Param write denied (SIM_LOCKSTEP): no --lockstep"]
    );
    assert_eq!(sim.params.get(P::SimLockstep), 0.0);
    assert!(!sim.has_lockstep_client() && !sim.is_lockstep_client(1, &gcs()));
    // Samples go out to the would-be client and are never answered: time runs on.
    let mut samples = 0;
    for _ in 0..2000 {
        assert_eq!(
            sim.lockstep_hold(),
            None,
            "held at {} ms",
            sim.time_boot_ms()
        );
        sim.step();
        samples += sim
            .drain_outbox()
            .filter(|o| o.link == Some(1) && matches!(o.msg, MavMessage::LOCAL_POSITION_NED(_)))
            .count();
    }
    assert_eq!(samples, 100, "20 Hz for 5 s, none held");
    // Nor from the command line: --set SIM_LOCKSTEP=1 is refused with the reason.
    let e = sim.set_param("SIM_LOCKSTEP", 1.0).unwrap_err();
    assert!(e.to_string().contains("no --lockstep"), "{e}");
}

/// Offered (`--lockstep`): SIM_LOCKSTEP reads 1, time waits at boot for a client, the sender
/// of PARAM_SET 1 becomes it and each of its samples holds until its setpoint; PARAM_SET 0
/// ends lockstep, and 1 again re-announces.
#[test]
fn offered_the_client_announces_itself_and_can_end_it() {
    let cfg = SimConfig {
        pos_delay_s: 0.0,
        lockstep: true,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, Default::default());
    assert_eq!(sim.params.get(P::SimLockstep), 1.0);
    sim.run_until(1_000_000);
    assert_eq!(sim.lockstep_hold(), Some(Hold::Client));
    sim.drain_outbox().for_each(drop);
    sim.handle(0, &gcs(), &lockstep_set(1.0));
    sim.handle(0, &gcs(), &ask_interval_20hz());
    let out: Vec<_> = sim.drain_outbox().collect();
    assert_eq!(lockstep_value(&out), [(None, 1.0)]);
    assert!(texts(&out).is_empty());
    assert!(sim.has_lockstep_client() && sim.is_lockstep_client(0, &gcs()));
    let answers = sim.lockstep_answers();
    let mut held = 0;
    for _ in 0..2000 {
        sim.step();
        if sim.lockstep_hold() == Some(Hold::Sample) {
            held += 1;
            // Held: the server steps no further until the setpoint releases it.
            sim.handle(0, &gcs(), &manual(0, 500));
            assert_eq!(sim.lockstep_hold(), None);
        }
    }
    assert_eq!(held, 100, "every 20 Hz sample held for 5 s");
    assert_eq!(sim.lockstep_answers(), answers + 100);
    // PARAM_SET 0: off, nothing held, and the parameter reads 0.
    sim.handle(0, &gcs(), &lockstep_set(0.0));
    assert_eq!(
        lockstep_value(&sim.drain_outbox().collect::<Vec<_>>()),
        [(None, 0.0)]
    );
    assert!(!sim.has_lockstep_client());
    sim.run_until(sim.time_us() + 1_000_000);
    assert_eq!(sim.lockstep_hold(), None);
    sim.handle(0, &gcs(), &lockstep_set(1.0));
    assert!(
        sim.has_lockstep_client(),
        "offered: a client may take it again"
    );
}

// ---------------------------------------------------------------------------------------
// The world and the sonars (issue 18): what the streams carry and what contact says.

/// The shipped world (a quay wall 10 m north, through the surface; floor at 15 m), the
/// vehicle 3 m down at the origin.
fn quay_sim() -> Sim {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../params/worlds/quay-ahead.toml"
    ))
    .unwrap();
    let world = crate::model::world::from_toml_str(&text, "quay-ahead.toml", "quay").unwrap();
    let cfg = SimConfig {
        home_depth_m: 3.0,
        world: Some(world),
        ..SimConfig::default()
    };
    Sim::new(cfg, Default::default())
}

#[test]
fn the_sonars_stream_at_their_own_rates_and_see_the_world() {
    let mut sim = quay_sim();
    // Boot, then 20 s: just over one revolution of the 20 m scan (19.1 s).
    let out = fly(&mut sim, 21.0, None);
    let scans: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::OBSTACLE_DISTANCE(d) => Some(d.clone()),
            _ => None,
        })
        .collect();
    assert_eq!(scans.len(), 41, "2 Hz from boot at 1 s to 21 s");
    let mut swept = [0usize; 72];
    for d in &scans {
        assert_eq!(d.frame, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!((d.increment, d.increment_f), (5, 5.0));
        let fresh: Vec<usize> = (0..72).filter(|&j| d.distances[j] != u16::MAX).collect();
        assert!(
            fresh.len() <= 3,
            "only the bins swept since the last: {fresh:?}"
        );
        for j in fresh {
            swept[j] += 1;
        }
    }
    assert!(
        swept.iter().all(|&n| n >= 1),
        "one revolution sweeps every bin: {swept:?}"
    );
    // Bin 0 (straight ahead) is the quay 10 m north; bin 36 (astern) open water.
    let ahead: Vec<u16> = scans
        .iter()
        .map(|d| d.distances[0])
        .filter(|&c| c != u16::MAX)
        .collect();
    let x = sim.state.pos_ned_m.x;
    assert!(
        ahead
            .iter()
            .any(|&c| (f64::from(c) / 100.0 - (10.0 - x)).abs() < 0.2),
        "the quay ahead at {:.2} m: {ahead:?}",
        10.0 - x
    );
    let astern: Vec<u16> = scans
        .iter()
        .map(|d| d.distances[36])
        .filter(|&c| c != u16::MAX)
        .collect();
    assert!(
        !astern.is_empty() && astern.iter().all(|&c| c == 2001),
        "{astern:?}"
    );
    // The echosounder: 10 Hz, the floor 15 m down from the vehicle's depth.
    let echoes: Vec<_> = out
        .iter()
        .filter_map(|o| match &o.msg {
            MavMessage::DISTANCE_SENSOR(d) => Some(d.clone()),
            _ => None,
        })
        .collect();
    assert!(
        (199..=201).contains(&echoes.len()),
        "{} at 10 Hz",
        echoes.len()
    );
    let last = echoes.last().unwrap();
    assert_eq!(
        last.orientation,
        MavSensorOrientation::MAV_SENSOR_ROTATION_PITCH_270
    );
    let want_cm = (15.0 - sim.state.pos_ned_m.z) * 100.0;
    let near = echoes
        .iter()
        .rev()
        .take(20)
        .filter(|d| (f64::from(d.current_distance) - want_cm).abs() < 10.0)
        .count();
    assert!(
        near >= 15,
        "the floor at {want_cm:.0} cm: {:?}",
        last.current_distance
    );
}

#[test]
fn set_message_interval_stops_and_restores_a_sonar_and_data_streams_leave_it_alone() {
    let mut sim = quay_sim();
    fly(&mut sim, 2.0, None);
    let count = |out: &[Outgoing]| {
        out.iter()
            .filter(|o| matches!(o.msg, MavMessage::OBSTACLE_DISTANCE(_)))
            .count()
    };
    let interval = |us: f32| {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            param1: OBSTACLE_DISTANCE_DATA::ID as f32,
            param2: us,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        })
    };
    sim.handle(0, &gcs(), &interval(-1.0));
    assert_eq!(
        acks(&sim.drain_outbox().collect::<Vec<_>>())[0].1,
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert_eq!(count(&fly(&mut sim, 3.0, None)), 0, "disabled");
    sim.handle(0, &gcs(), &interval(100_000.0));
    sim.drain_outbox().for_each(drop);
    let n = count(&fly(&mut sim, 3.0, None));
    assert!((29..=31).contains(&n), "10 Hz: {n}");
    sim.handle(0, &gcs(), &interval(0.0));
    #[allow(deprecated)]
    sim.handle(
        0,
        &gcs(),
        &MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
            target_system: 1,
            target_component: 1,
            req_stream_id: MavDataStream::MAV_DATA_STREAM_ALL,
            req_message_rate: 0,
            start_stop: 0,
        }),
    );
    let out = fly(&mut sim, 3.0, None);
    assert!(
        !out.iter().any(|o| matches!(o.msg, MavMessage::ATTITUDE(_))),
        "the autopilot's streams stopped"
    );
    let n = count(&out);
    assert!((5..=7).contains(&n), "the sonar at its own 2 Hz again: {n}");
}

#[test]
fn driven_into_the_quay_it_stops_there_and_says_so_once() {
    let mut sim = quay_sim();
    fly(&mut sim, 4.0, Some((0, 500)));
    sim.handle(0, &gcs(), &arm_cmd());
    assert!(sim.autopilot.armed);
    // Full forward (MANUAL) for 40 s: about 1.5 m/s, the quay is 10 m away.
    let out = fly(&mut sim, 40.0, Some((1000, 500)));
    let radius = sim.surroundings.hull().radius_m;
    assert!(
        sim.state.pos_ned_m.x <= 10.0 - radius + 1e-6,
        "stopped at the wall: x = {:.3}",
        sim.state.pos_ned_m.x
    );
    assert!(
        sim.state.pos_ned_m.x > 10.0 - radius - 0.3,
        "and pressed against it"
    );
    let contact: Vec<String> = texts(&out)
        .into_iter()
        .filter(|t| t.starts_with("SIM: contact with obstacle 0"))
        .collect();
    assert_eq!(contact.len(), 1, "one contact per approach: {contact:?}");
    assert_eq!(sim.surroundings.contacts().count(), 1);
}

/// A vehicle on `preset` 2 m above a floor at 4 m (range mode 1), position from boot.
fn nav_sim(preset: crate::model::navigation::Preset) -> Sim {
    let mut vehicle = VehicleParams::default();
    vehicle.environment.floor_depth_m = 4.0;
    vehicle.navigation.preset = preset;
    let cfg = SimConfig {
        home_depth_m: 2.0,
        pos_delay_s: 0.0,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, vehicle);
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    sim.handle(0, &gcs(), &arm_cmd());
    sim.handle(0, &gcs(), &set_mode_cmd(2.0));
    assert!(sim.autopilot.armed);
    sim
}

/// Steps with the sticks at (x, z, r), GCS heartbeats at 1 Hz and MANUAL_CONTROL at 10 Hz, and
/// hands `each` what every step sent together with the sim right after it.
fn fly_watching(sim: &mut Sim, secs: f64, x: i16, r: i16, mut each: impl FnMut(&Sim, &[Outgoing])) {
    let end = sim.time_us() + (secs * 1e6) as u64;
    while sim.time_us() < end {
        let t = sim.time_us();
        if t.is_multiple_of(1_000_000) {
            sim.handle(0, &gcs(), &hb());
        }
        if t.is_multiple_of(100_000) {
            let m = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                z: 500,
                r,
                target: 1,
                ..Default::default()
            });
            sim.handle(0, &gcs(), &m);
        }
        sim.step();
        let out: Vec<Outgoing> = sim.drain_outbox().collect();
        each(sim, &out);
    }
}

#[test]
fn perfect_reports_the_truth_and_streams_it_as_simstate() {
    let mut sim = nav_sim(crate::model::navigation::Preset::Perfect);
    let (mut lpn, mut simstate) = (0, 0);
    fly_watching(&mut sim, 20.0, 800, 200, |sim, out| {
        let truth = sim.truth();
        assert_eq!(sim.navigation_estimate(), NavEstimate::of_truth(&truth));
        for o in out {
            match &o.msg {
                MavMessage::LOCAL_POSITION_NED(m) => {
                    lpn += 1;
                    let p = truth.pos_ned_m.map(|v| v as f32);
                    let v = truth.vel_ned_mps.map(|v| v as f32);
                    assert_eq!(
                        [m.x, m.y, m.z, m.vx, m.vy, m.vz],
                        [p.x, p.y, p.z, v.x, v.y, v.z]
                    );
                }
                MavMessage::SIMSTATE(m) => {
                    simstate += 1;
                    let (_, _, yaw) = truth.att.euler_angles();
                    assert_eq!(m.yaw, yaw as f32);
                    assert_eq!(m.zgyro, truth.rate_body_rps.z as f32);
                }
                _ => {}
            }
        }
    });
    // ArduSub's defaults: POSITION at 3 Hz, EXTRA1 at 10 Hz.
    assert!((59..=61).contains(&lpn), "{lpn}");
    assert!((199..=201).contains(&simstate), "{simstate}");
    assert_eq!(
        sim.navigation().counters().dvl_reports,
        0,
        "perfect has no sensors"
    );
}

#[test]
fn a_dvl_vehicle_reports_its_estimate_and_simstate_the_truth() {
    use crate::model::navigation::{Aiding, Preset};
    let mut sim = nav_sim(Preset::DvlA50);
    let reports0 = sim.navigation().counters().dvl_reports;
    let (mut lpn, mut att, mut simstate) = (0, 0, 0);
    let mut max_err_m: f64 = 0.0;
    let origin = streams::origin(&sim.telemetry());
    let plane = geodesy::TangentPlane::new(origin);
    fly_watching(&mut sim, 60.0, 800, 0, |sim, out| {
        let (truth, est) = (sim.truth(), sim.navigation_estimate());
        for o in out {
            match &o.msg {
                MavMessage::LOCAL_POSITION_NED(m) => {
                    lpn += 1;
                    assert_eq!(
                        [m.x, m.y, m.z, m.vx, m.vy],
                        [
                            est.pos_ned_m.x as f32,
                            est.pos_ned_m.y as f32,
                            truth.pos_ned_m.z as f32,
                            est.vel_ned_mps.x as f32,
                            est.vel_ned_mps.y as f32
                        ],
                        "LOCAL_POSITION_NED is the estimate (depth from the pressure sensor)"
                    );
                    let e = (est.pos_ned_m - truth.pos_ned_m).xy().norm();
                    max_err_m = max_err_m.max(e);
                }
                MavMessage::ATTITUDE(m) => {
                    att += 1;
                    assert_eq!(m.yaw, est.yaw_rad as f32, "ATTITUDE's yaw is the estimate");
                    assert!(est.heading_error_rad.abs() > 0.5_f64.to_radians());
                }
                MavMessage::SIMSTATE(m) => {
                    simstate += 1;
                    let (_, _, yaw) = truth.att.euler_angles();
                    assert_eq!(m.yaw, yaw as f32, "SIMSTATE's yaw is the truth");
                    let [n, e] = plane.to_local(m.lng as f64 * 1e-7, m.lat as f64 * 1e-7);
                    assert!(
                        (n - truth.pos_ned_m.x).abs() < 0.02
                            && (e - truth.pos_ned_m.y).abs() < 0.02,
                        "SIMSTATE at the true position: ({n}, {e}) vs {:?}",
                        truth.pos_ned_m
                    );
                }
                MavMessage::GLOBAL_POSITION_INT(m) => {
                    let [n, e] = plane.to_local(m.lon as f64 * 1e-7, m.lat as f64 * 1e-7);
                    assert!(
                        (n - est.pos_ned_m.x).abs() < 0.02 && (e - est.pos_ned_m.y).abs() < 0.02,
                        "GLOBAL_POSITION_INT at the estimate"
                    );
                }
                _ => {}
            }
        }
    });
    assert!(
        (179..=181).contains(&lpn) && (599..=601).contains(&att),
        "{lpn} {att}"
    );
    assert!((599..=601).contains(&simstate), "{simstate}");
    let c = sim.navigation().counters();
    assert_eq!(c.range_mode, Some(1), "2 m above the floor: range mode 1");
    let reports = c.dvl_reports - reports0;
    assert!((595..=605).contains(&reports), "10 Hz for 60 s: {reports}");
    assert_eq!(sim.navigation_estimate().aiding, Aiding::Aided);
    // Dead reckoning on a straight line: the estimated track is the true one scaled by the
    // DVL's 1 + e and turned by the heading error ψ less the mounting yaw m, so after D metres
    // it is off by D·√(e² + (ψ − m)²) (hand-checkable: 1 %, 1° + drift − 0.5°; ~0.55 m at 39 m).
    let travelled = sim.truth().pos_ned_m.xy().norm();
    assert!(travelled > 20.0, "{travelled} m");
    let m = crate::model::navigation::EstimatedModel::preset(Preset::DvlA50).unwrap();
    let turn_rad =
        sim.navigation_estimate().heading_error_rad - m.dvl.misalignment_deg.to_radians();
    let expected_m = travelled * m.dvl.scale_factor_error.hypot(turn_rad);
    assert!(
        (0.7 * expected_m..1.3 * expected_m).contains(&max_err_m),
        "{max_err_m} m off after {travelled} m, expected {expected_m} m"
    );
}

/// Uploads `items` (item 0 home first) as a GCS would: MISSION_COUNT, then each MISSION_ITEM_INT
/// the vehicle requests, until its MISSION_ACK.
#[allow(deprecated, clippy::needless_update)] // MISSION_COUNT's extension fields
fn upload(sim: &mut Sim, items: &[MISSION_ITEM_INT_DATA]) -> MavMissionResult {
    sim.handle(
        0,
        &gcs(),
        &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: items.len() as u16,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        }),
    );
    for _ in 0..10 * items.len() + 10 {
        let out: Vec<_> = sim.drain_outbox().collect();
        for o in out {
            match o.msg {
                MavMessage::MISSION_REQUEST(r) => {
                    let mut it = items[r.seq as usize].clone();
                    it.seq = r.seq;
                    it.target_system = 1;
                    it.target_component = 1;
                    sim.handle(0, &gcs(), &MavMessage::MISSION_ITEM_INT(it));
                }
                MavMessage::MISSION_ACK(a) => return a.mavtype,
                _ => {}
            }
        }
    }
    panic!("no MISSION_ACK");
}

/// A waypoint `n`, `e` metres from the sim's origin at `depth_m`, as a ground station sends it
/// (QGroundControl's relative-altitude INT frame, deprecated in MAVLink, still what it sends).
#[allow(deprecated)]
fn waypoint(sim: &Sim, n: f64, e: f64, depth_m: f64) -> MISSION_ITEM_INT_DATA {
    let plane = geodesy::TangentPlane::new(geodesy::GeoOrigin {
        lat_deg: sim.cfg.origin_lat_deg,
        lon_deg: sim.cfg.origin_lon_deg,
    });
    let (lon, lat) = plane.to_geodetic(n, e);
    MISSION_ITEM_INT_DATA {
        command: MavCmd::MAV_CMD_NAV_WAYPOINT,
        frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        x: geodesy::deg_to_e7(lat),
        y: geodesy::deg_to_e7(lon),
        z: -depth_m as f32,
        param2: 0.3,
        autocontinue: 1,
        ..Default::default()
    }
}

/// Distance from `p` to the segment `a`–`b` (horizontal).
fn to_segment(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    ((p[0] - a[0] - t * dx).powi(2) + (p[1] - a[1] - t * dy).powi(2)).sqrt()
}

/// AUTO flies an uploaded 6 m square at WPNAV_SPEED 30 cm/s, WPNAV_RADIUS 30 cm on the real
/// BlueROV2 model: every item reached in order with MISSION_ITEM_REACHED and "Reached command #N",
/// MISSION_CURRENT following and COMPLETE at the end, never faster than WPNAV_SPEED, on the track
/// but for the overshoot at each corner (the target stops there; the velocity integrator carrying
/// the drag does not: 0.70 m here, ArduSub SITL's right-seed maximum was 0.67 m at this speed).
#[test]
fn auto_flies_an_uploaded_square_as_ardusub() {
    let cfg = SimConfig {
        home_depth_m: 2.0,
        pos_delay_s: 1.0,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, Default::default());
    sim.set_param("WPNAV_SPEED", 30.0).unwrap();
    sim.set_param("WPNAV_RADIUS", 30.0).unwrap();
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    let corners = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0], [0.0, 0.0]];
    let mut items = vec![waypoint(&sim, 0.0, 0.0, 0.0)];
    for c in corners {
        items.push(waypoint(&sim, c[0], c[1], 2.0));
    }
    assert_eq!(
        upload(&mut sim, &items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    sim.handle(0, &gcs(), &set_mode_cmd(3.0));
    assert_eq!(sim.autopilot.mode, Mode::Auto);
    sim.handle(0, &gcs(), &arm_cmd());
    assert!(sim.autopilot.armed);
    let (mut reached, mut texts_seen, mut currents) = (Vec::new(), Vec::new(), Vec::new());
    let (mut max_speed, mut max_off): (f64, f64) = (0.0, 0.0);
    let mut corner_cut = [f64::INFINITY; 5];
    let mut worst = ([0.0, 0.0], 0.0);
    let mut offs = Vec::new();
    let t0 = sim.time_us();
    while sim.time_us() - t0 < 200_000_000
        && sim.mission.mission_current().mission_state != MissionState::MISSION_STATE_COMPLETE
    {
        let t = sim.time_us();
        if t.is_multiple_of(1_000_000) {
            sim.handle(0, &gcs(), &hb());
        }
        if t.is_multiple_of(100_000) {
            // A GCS in AUTO keeps the pilot-input failsafe fed with neutral sticks.
            sim.handle(0, &gcs(), &manual(0, 500));
        }
        sim.step();
        for o in sim.drain_outbox() {
            match o.msg {
                MavMessage::MISSION_ITEM_REACHED(r) => reached.push(r.seq),
                MavMessage::MISSION_CURRENT(c) => currents.push(c.seq),
                MavMessage::STATUSTEXT(s) => texts_seen.push(s.text.to_str().unwrap().to_string()),
                _ => {}
            }
        }
        let v = sim.vel_ned_mps();
        max_speed = max_speed.max((v[0] * v[0] + v[1] * v[1]).sqrt());
        let p = [sim.state.pos_ned_m.x, sim.state.pos_ned_m.y];
        let off = (0..4)
            .map(|k| to_segment(p, corners[k], corners[k + 1]))
            .fold(f64::INFINITY, f64::min);
        if corners
            .iter()
            .all(|c| ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt() > 2.5)
        {
            offs.push(off);
        }
        if off > max_off {
            max_off = off;
            worst = (p, (sim.time_us() - t0) as f64 * 1e-6);
        }
        for (k, c) in corners.iter().enumerate() {
            corner_cut[k] =
                corner_cut[k].min(((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2)).sqrt());
        }
    }
    let secs = (sim.time_us() - t0) as f64 * 1e-6;
    println!(
        "square: {secs:.1} s, max speed {max_speed:.3} m/s, max off-track {max_off:.3} m at {worst:?}, closest to corners {corner_cut:?}"
    );
    assert_eq!(reached, vec![1, 2, 3, 4, 5], "{texts_seen:?}");
    assert!(texts_seen.iter().any(|t| t == "Reached command #5"));
    assert!(texts_seen.iter().any(|t| t == "Mission: 3 WP"));
    assert!(
        currents.contains(&3) && currents.contains(&5),
        "{currents:?}"
    );
    assert_eq!(sim.mission.mission_current().mission_mode, 1);
    // 24 m at 0.3 m/s is 80 s, plus the stop and start at each corner.
    assert!(secs > 80.0 && secs < 140.0, "{secs}");
    assert!(max_speed <= 0.3 * 1.05, "{max_speed}");
    offs.sort_by(f64::total_cmp);
    let p95 = offs[offs.len() * 95 / 100];
    // Measured 0.094 m: the velocity integrator wound along the last leg is across this one
    // and unwinds at PSC_VELXY_I; the middle of the legs is where that has settled.
    println!("cross-track p95 {p95:.3} m more than 2.5 m from the corners");
    assert!(p95 < 0.15, "cross-track p95 {p95} m away from the corners");
    assert!(max_off < 1.0, "off the track by {max_off} m");
    // Corners 1..3 passed within the radius (the vehicle lags the target into each stop).
    for c in &corner_cut[1..4] {
        assert!(*c < 0.3, "{corner_cut:?}");
    }
}

fn position_target(frame: MavFrame, mask: u16, xyz: [f32; 3], v: [f32; 3]) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        target_system: 1,
        target_component: 1,
        coordinate_frame: frame,
        type_mask: PositionTargetTypemask::from_bits_truncate(mask),
        x: xyz[0],
        y: xyz[1],
        z: xyz[2],
        vx: v[0],
        vy: v[1],
        vz: v[2],
        ..Default::default()
    })
}

/// GUIDED as ArduSub's: refused without a position estimate; a SET_POSITION_TARGET_LOCAL_NED
/// position (pymavlink's position-only mask) is flown to and held; outside GUIDED it changes
/// nothing; a velocity target moves the vehicle and stops 3 s after the last one.
#[test]
#[allow(deprecated)] // MAV_FRAME_BODY_NED: what ArduSub takes
fn guided_flies_to_a_position_target_and_holds_it() {
    let cfg = SimConfig {
        home_depth_m: 2.0,
        pos_delay_s: 5.0,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, Default::default());
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    sim.handle(0, &gcs(), &set_mode_cmd(4.0));
    assert_ne!(sim.autopilot.mode, Mode::Guided, "no position yet");
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    sim.handle(0, &gcs(), &arm_cmd());
    // Outside GUIDED a target changes nothing.
    sim.handle(
        0,
        &gcs(),
        &position_target(
            MavFrame::MAV_FRAME_LOCAL_NED,
            3576,
            [5.0, 3.0, 2.5],
            [0.0; 3],
        ),
    );
    sim.handle(0, &gcs(), &set_mode_cmd(4.0));
    assert_eq!(sim.autopilot.mode, Mode::Guided);
    fly_sticks(&mut sim, 2.0, 0, 500, 0);
    assert!(
        sim.state.pos_ned_m.xy().norm() < 0.2,
        "{:?}",
        sim.state.pos_ned_m
    );
    sim.handle(
        0,
        &gcs(),
        &position_target(
            MavFrame::MAV_FRAME_LOCAL_NED,
            3576,
            [5.0, 3.0, 2.5],
            [0.0; 3],
        ),
    );
    fly_sticks(&mut sim, 40.0, 0, 500, 0);
    let p = sim.state.pos_ned_m;
    let off = (p - nalgebra::Vector3::new(5.0, 3.0, 2.5)).norm();
    assert!(off < 0.3, "at {p:?}, {off} m from the target");
    // A body-frame velocity target (forward 0.3 m/s, heading north), then silence: it stops.
    sim.handle(
        0,
        &gcs(),
        &position_target(
            MavFrame::MAV_FRAME_BODY_NED,
            3527,
            [0.0; 3],
            [0.3, 0.0, 0.0],
        ),
    );
    let x0 = sim.state.pos_ned_m.x;
    fly_sticks(&mut sim, 10.0, 0, 500, 0);
    let moved = sim.state.pos_ned_m.x - x0;
    assert!(
        moved > 0.4 && moved < 1.5,
        "moved {moved} m in 3 s of target and 7 s of timeout"
    );
    // The target moved 3 s × 0.3 m/s = 0.9 m, then stopped: the vehicle settles there.
    fly_sticks(&mut sim, 20.0, 0, 500, 0);
    let settled = sim.state.pos_ned_m.x - x0;
    assert!(
        (settled - 0.9).abs() < 0.3,
        "settled {settled} m from the start, not 0.9"
    );
}

/// The acceptance flight in-process: the waypoints of a QGroundControl plan (SUBSWEEP_AUTO_WPS: a
/// JSON list of [lat, lon, alt], e.g. from `planner plan … --qgc`) uploaded and flown in AUTO at
/// WPNAV_SPEED 30 cm/s, WPNAV_RADIUS 30 cm; prints the mission time and the true cross-track error.
/// `SUBSWEEP_AUTO_WPS=wps.json cargo test -p vehicle-emu --lib auto_plan -- --ignored --nocapture`.
#[test]
#[ignore]
#[allow(deprecated)]
fn auto_plan_from_env() {
    let path = std::env::var("SUBSWEEP_AUTO_WPS").expect("SUBSWEEP_AUTO_WPS=FILE");
    let wps: Vec<[f64; 3]> = serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let cfg = SimConfig {
        pos_delay_s: 1.0,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, Default::default());
    sim.set_param("WPNAV_SPEED", 30.0).unwrap();
    sim.set_param("WPNAV_RADIUS", 30.0).unwrap();
    fly_sticks(&mut sim, 3.0, 0, 500, 0);
    let plane = geodesy::GeoOrigin {
        lat_deg: sim.cfg.origin_lat_deg,
        lon_deg: sim.cfg.origin_lon_deg,
    };
    let mut items = vec![waypoint(&sim, 0.0, 0.0, 0.0)];
    let mut track = Vec::new();
    for w in &wps {
        items.push(MISSION_ITEM_INT_DATA {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            x: geodesy::deg_to_e7(w[0]),
            y: geodesy::deg_to_e7(w[1]),
            z: w[2] as f32,
            param2: 0.3,
            autocontinue: 1,
            ..Default::default()
        });
        track.push(geodesy::ardupilot_offset_m(plane, w[1], w[0]));
    }
    assert_eq!(
        upload(&mut sim, &items),
        MavMissionResult::MAV_MISSION_ACCEPTED
    );
    sim.handle(0, &gcs(), &set_mode_cmd(3.0));
    sim.handle(0, &gcs(), &arm_cmd());
    assert!(sim.autopilot.armed && sim.autopilot.mode == Mode::Auto);
    let t0 = sim.time_us();
    let mut errs = Vec::new();
    let mut k = 0u64;
    while sim.mission.mission_current().mission_state != MissionState::MISSION_STATE_COMPLETE
        && sim.time_us() - t0 < 20_000_000_000
    {
        let t = sim.time_us();
        if t.is_multiple_of(1_000_000) {
            sim.handle(0, &gcs(), &hb());
        }
        if t.is_multiple_of(100_000) {
            sim.handle(0, &gcs(), &manual(0, 500));
        }
        sim.step();
        sim.drain_outbox().for_each(drop);
        k += 1;
        if k.is_multiple_of(40) && sim.mission.mission_current().seq >= 2 {
            let p = [sim.state.pos_ned_m.x, sim.state.pos_ned_m.y];
            let e = track
                .windows(2)
                .map(|w| to_segment(p, w[0], w[1]))
                .fold(f64::INFINITY, f64::min);
            errs.push(e);
        }
    }
    let secs = (sim.time_us() - t0) as f64 * 1e-6;
    errs.sort_by(f64::total_cmp);
    let q = |f: f64| errs[((errs.len() as f64 * f) as usize).min(errs.len() - 1)];
    println!(
        "AUTO: {} waypoints, {secs:.0} s, cross-track p50 {:.3} p95 {:.3} max {:.3} m (true position, from item 1 on)",
        wps.len(),
        q(0.5),
        q(0.95),
        errs[errs.len() - 1]
    );
}
