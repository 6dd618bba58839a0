//! A scripted ArduSub stand-in for the companion's own tests: ArduSub's link behaviour
//! (heartbeats, late LOCAL_POSITION_NED, arming refused at first, MANUAL_CONTROL accepted
//! only from sysid 255 with target 1 and scaled by the pilot gain, 3 s / 5 s failsafes,
//! SET_MESSAGE_INTERVAL) on a trivial planar double integrator with drag. The real
//! emulator is tested against the companion end to end in tests/.

// `..Default::default()` keeps struct literals compiling with mavlink's message extensions.
#![allow(clippy::needless_update)]

use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use tokio::net::UdpSocket;

/// Vehicle messages for the tests of the link, the request protocol and the supervisor.
pub mod msg {
    use mavlink::dialects::ardupilotmega::*;

    /// ArduSub's HEARTBEAT (a submarine, ArduPilot) in `custom_mode`.
    pub fn heartbeat(armed: bool, custom_mode: u32) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_SUBMARINE,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            } else {
                MavModeFlag::empty()
            },
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    pub fn ack(command: MavCmd, result: MavResult) -> MavMessage {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            ..Default::default()
        })
    }

    pub fn param(name: &str, value: f32) -> MavMessage {
        MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: value,
            param_id: name.into(),
            ..Default::default()
        })
    }

    pub fn statustext(text: &str) -> MavMessage {
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: MavSeverity::MAV_SEVERITY_CRITICAL,
            text: text.into(),
            ..Default::default()
        })
    }
}

#[derive(Clone, Debug)]
pub struct FakeVehicleConfig {
    pub speedup: f64,
    /// Simulated seconds before LOCAL_POSITION_NED starts (SITL: ~41 s).
    pub position_after_s: f64,
    /// Arming refused before this simulated time.
    pub arm_after_s: f64,
    pub pilot_gain: f32,
    /// Stop answering entirely after this much simulated time.
    pub die_after_s: Option<f64>,
    /// Answer nothing at all (not even heartbeats).
    pub silent: bool,
    /// No LOCAL_POSITION_NED in this simulated-time window (heartbeats continue).
    pub odometry_gap_s: Option<(f64, f64)>,
}

impl Default for FakeVehicleConfig {
    fn default() -> Self {
        FakeVehicleConfig {
            speedup: 10.0,
            position_after_s: 3.0,
            arm_after_s: 2.0,
            pilot_gain: 0.5,
            die_after_s: None,
            silent: false,
            odometry_gap_s: None,
        }
    }
}

/// What the fake vehicle saw, for assertions.
#[derive(Debug, Default, Clone)]
pub struct FakeVehicleLog {
    pub manual_controls: u64,
    pub max_abs_channel_offset_us: [f64; 2],
    pub gcs_heartbeats: u64,
    pub disarmed_by_failsafe: Option<String>,
    pub arm_refusals: u64,
    /// Disarm commands from the GCS.
    pub disarms_by_gcs: u64,
}

pub struct FakeVehicle {
    pub stop: Arc<AtomicBool>,
    pub handle: tokio::task::JoinHandle<FakeVehicleLog>,
}

/// Starts the fake vehicle sending to `gcs` (the companion's udpin port).
pub async fn spawn(cfg: FakeVehicleConfig, gcs: SocketAddr) -> FakeVehicle {
    let sock = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let stop2 = stop.clone();
    let handle = tokio::spawn(async move { run(cfg, sock, gcs, stop2).await });
    FakeVehicle { stop, handle }
}

async fn run(
    cfg: FakeVehicleConfig,
    sock: UdpSocket,
    gcs: SocketAddr,
    stop: Arc<AtomicBool>,
) -> FakeVehicleLog {
    let mut log = FakeVehicleLog::default();
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    let mut t_s = 0.0f64;
    let (mut pos, mut vel) = ([0.0f64; 2], [0.0f64; 2]);
    let mut armed = false;
    let mut mode = 19u32;
    let mut last_pilot_s = f64::NEG_INFINITY;
    let mut last_gcs_hb_s = f64::NEG_INFINITY;
    let mut tau = [0.0f64; 2];
    let mut lpn_period = 1.0 / 3.0;
    let mut att_period = 0.1;
    let (mut next_hb, mut next_lpn, mut next_att, mut next_gain) = (0.0, 0.0, 0.0, 0.0);
    let mut buf = vec![0u8; 2048];
    let wall_dt = 0.005;
    let mut ticker = tokio::time::interval(Duration::from_secs_f64(wall_dt));
    let send = |msg: MavMessage| {
        let mut v = Vec::new();
        mavlink::write_v2_msg(&mut v, header, &msg).unwrap();
        v
    };
    let text = |s: &str| {
        MavMessage::STATUSTEXT(STATUSTEXT_DATA {
            severity: MavSeverity::MAV_SEVERITY_CRITICAL,
            text: s.into(),
            ..Default::default()
        })
    };
    while !stop.load(Ordering::SeqCst) {
        ticker.tick().await;
        let dead = cfg.silent || cfg.die_after_s.is_some_and(|d| t_s > d);
        // Inputs.
        while let Ok((n, _from)) = sock.try_recv_from(&mut buf) {
            if dead {
                continue;
            }
            let mut r = MavlinkReader::new(&buf[..n]);
            while let Ok((h, msg)) = r.read_message::<MavMessage>(MavlinkVersion::V2) {
                if h.system_id != 255 {
                    continue;
                }
                let mut out = Vec::new();
                match msg {
                    MavMessage::HEARTBEAT(_) => {
                        log.gcs_heartbeats += 1;
                        last_gcs_hb_s = t_s;
                    }
                    MavMessage::MANUAL_CONTROL(mc) if mc.target == 1 => {
                        last_pilot_s = t_s;
                        last_gcs_hb_s = t_s;
                        log.manual_controls += 1;
                        let g = cfg.pilot_gain as f64;
                        for (i, v) in [mc.x, mc.y].into_iter().enumerate() {
                            let ch = (1500.0 + v as f64 * 0.4 * g).clamp(1100.0, 1900.0);
                            log.max_abs_channel_offset_us[i] =
                                log.max_abs_channel_offset_us[i].max((ch - 1500.0).abs());
                            tau[i] = if armed { (ch - 1500.0) / 400.0 } else { 0.0 };
                        }
                    }
                    MavMessage::COMMAND_LONG(c) => {
                        let result = match c.command {
                            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => {
                                let p = c.param2 as f64 / 1e6;
                                match c.param1 as u32 {
                                    32 => lpn_period = p,
                                    30 => att_period = p,
                                    _ => {}
                                }
                                MavResult::MAV_RESULT_ACCEPTED
                            }
                            MavCmd::MAV_CMD_DO_SET_MODE => {
                                mode = c.param2 as u32;
                                MavResult::MAV_RESULT_ACCEPTED
                            }
                            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                                if c.param1 > 0.5 {
                                    if t_s < cfg.arm_after_s || last_gcs_hb_s < 0.0 {
                                        log.arm_refusals += 1;
                                        out.push(send(text("Arm: Battery 1 unhealthy")));
                                        MavResult::MAV_RESULT_FAILED
                                    } else {
                                        armed = true;
                                        last_pilot_s = t_s;
                                        MavResult::MAV_RESULT_ACCEPTED
                                    }
                                } else {
                                    armed = false;
                                    log.disarms_by_gcs += 1;
                                    MavResult::MAV_RESULT_ACCEPTED
                                }
                            }
                            _ => MavResult::MAV_RESULT_UNSUPPORTED,
                        };
                        out.push(send(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                            command: c.command,
                            result,
                            ..Default::default()
                        })));
                    }
                    _ => {}
                }
                for f in out {
                    let _ = sock.send_to(&f, gcs).await;
                }
            }
        }
        if dead {
            continue;
        }
        // Physics and failsafes, 10 ms substeps.
        let sim_dt = wall_dt * cfg.speedup;
        let n = (sim_dt / 0.01).ceil() as usize;
        let mut out = Vec::new();
        let h = sim_dt / n as f64;
        for _ in 0..n {
            t_s += h;
            if armed && t_s - last_pilot_s > 3.0 {
                armed = false;
                log.disarmed_by_failsafe = Some("Lost manual control".into());
                let _ = sock.send_to(&send(text("Lost manual control")), gcs).await;
            }
            if armed && t_s - last_gcs_hb_s > 5.0 {
                armed = false;
                log.disarmed_by_failsafe = Some("MYGCS: 255, heartbeat lost".into());
                let _ = sock
                    .send_to(&send(text("MYGCS: 255, heartbeat lost")), gcs)
                    .await;
            }
            for i in 0..2 {
                let u = if armed { tau[i] } else { 0.0 };
                // ~1 m/s at τ = 0.5 in steady state, time constant ~0.5 s.
                let acc = 4.0 * u - 2.0 * vel[i] - 2.0 * vel[i].abs() * vel[i];
                vel[i] += acc * h;
                pos[i] += vel[i] * h;
            }
            let ms = (t_s * 1000.0) as u32;
            if t_s >= next_hb {
                next_hb += 1.0;
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED
                    | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
                if armed {
                    base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
                }
                out.push(send(MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: mode,
                    mavtype: MavType::MAV_TYPE_SUBMARINE,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode: base,
                    system_status: if armed {
                        MavState::MAV_STATE_ACTIVE
                    } else {
                        MavState::MAV_STATE_STANDBY
                    },
                    mavlink_version: 3,
                })));
            }
            if t_s >= next_att {
                next_att = t_s + att_period;
                out.push(send(MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    ..Default::default()
                })));
            }
            if t_s >= next_gain {
                next_gain = t_s + 0.5;
                out.push(send(MavMessage::NAMED_VALUE_FLOAT(
                    NAMED_VALUE_FLOAT_DATA {
                        time_boot_ms: ms,
                        value: cfg.pilot_gain,
                        name: "PilotGain".into(),
                    },
                )));
            }
            let in_gap = cfg.odometry_gap_s.is_some_and(|(a, b)| t_s >= a && t_s < b);
            if t_s >= cfg.position_after_s && t_s >= next_lpn && !in_gap {
                next_lpn = t_s + lpn_period;
                out.push(send(MavMessage::LOCAL_POSITION_NED(
                    LOCAL_POSITION_NED_DATA {
                        time_boot_ms: ms,
                        x: pos[0] as f32,
                        y: pos[1] as f32,
                        z: 0.0,
                        vx: vel[0] as f32,
                        vy: vel[1] as f32,
                        vz: 0.0,
                    },
                )));
            }
        }
        for f in out {
            let _ = sock.send_to(&f, gcs).await;
        }
    }
    log
}
