//! The whole control path of one odometry sample, as `mission::run` takes it between the
//! socket's `recv` and `send`: the LOCAL_POSITION_NED datagram decoded (`mavedge::codec`),
//! taken into the vehicle state, handed to the mission supervisor (guidance, the
//! measurement filter, the law, the actuator model, the funnel bookkeeping), and the
//! demand it answers with encoded as MANUAL_CONTROL into a MAVLink 2 frame. Only the
//! sockets are left out (their cost is the kernel's, and report.json's
//! `control_latency_ms` measures it in flight).
//!
//! The supervisor is brought to its survey by a scripted ArduSub (parameters, mode, arming
//! and dive answered as ArduSub answers them) on a vehicle that goes where it is told;
//! only the survey's steps are timed.
//!
//! `cargo bench -p companion --bench control_path`

// `..Default::default()` keeps struct literals compiling with mavlink's message extensions.
#![allow(clippy::needless_update)]

use companion::config::controller::ControllerConfig;
use companion::link::command::Request;
use companion::link::setpoint::{SetpointKind, encode_setpoint};
use companion::link::vehicle::VehicleState;
use companion::mission::supervisor::{Command, Event, Supervisor, SupervisorParams, View};
use criterion::{Criterion, criterion_group, criterion_main};
use mavedge::codec;
use mavedge::counters::TrafficCounters;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use std::hint::black_box;
use std::time::{Duration, Instant};

const VEHICLE: MavHeader = MavHeader {
    system_id: 1,
    component_id: 1,
    sequence: 0,
};
const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

/// The supervisor, what the link would know, and a scripted ArduSub that goes where the
/// controller's target is.
struct Flight {
    sup: Supervisor,
    v: VehicleState,
    counters: TrafficCounters,
    t_ms: u32,
    wall_s: f64,
    armed: bool,
    mode: u32,
    pos: [f64; 3],
    diving: bool,
    cmds: Vec<Command>,
}

fn heartbeat(armed: bool, custom_mode: u32) -> MavMessage {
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

fn ack(command: MavCmd) -> MavMessage {
    MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
        command,
        result: MavResult::MAV_RESULT_ACCEPTED,
        ..Default::default()
    })
}

impl Flight {
    fn new() -> Flight {
        // A 40-sweep lawnmower, 30 m sweeps 1 m apart: about 1,300 m, hours of steps.
        let mut path = Vec::new();
        for k in 0..40 {
            let (a, b) = if k % 2 == 0 { (0.0, 30.0) } else { (30.0, 0.0) };
            path.push([a, k as f64]);
            path.push([b, k as f64]);
        }
        let mut p = SupervisorParams::new(ControllerConfig::default());
        p.depth_m = Some(2.0);
        // The scripted vehicle has no parameters: no lockstep, no dead band to read.
        p.lockstep = false;
        let mut sup = Supervisor::new(&path, &[], p).expect("a valid plan");
        sup.start(0.0);
        Flight {
            sup,
            v: VehicleState::default(),
            counters: TrafficCounters::default(),
            t_ms: 1000,
            wall_s: 0.0,
            armed: false,
            mode: 19, // MANUAL
            pos: [0.0; 3],
            diving: false,
            cmds: Vec::new(),
        }
    }

    /// One message heard, its commands answered as ArduSub would.
    fn hear(&mut self, msg: MavMessage) {
        let mut pending = vec![msg];
        while let Some(m) = pending.pop() {
            self.v.observe(&VEHICLE, &m, None);
            let view = View {
                wall_s: self.wall_s,
                vehicle: &self.v,
                rtt_s: None,
            };
            let mut out = Vec::new();
            self.sup.handle(&view, Event::Heard(&m), &mut out);
            for c in &out {
                match c {
                    Command::Request {
                        request: Request::Command { command, params },
                        ..
                    } => {
                        match command {
                            MavCmd::MAV_CMD_DO_SET_MODE => self.mode = params[1] as u32,
                            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.armed = params[0] == 1.0,
                            _ => {}
                        }
                        pending.push(ack(*command));
                    }
                    Command::KeepAlive(k) => self.diving = k.is_some_and(|d| d.heave < 0.0),
                    Command::Record(s) => {
                        self.pos[0] = s.row.target_x_m;
                        self.pos[1] = s.row.target_y_m;
                    }
                    _ => {}
                }
            }
            self.cmds = out;
        }
    }

    fn odometry(&self) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: self.t_ms,
            x: self.pos[0] as f32,
            y: self.pos[1] as f32,
            z: self.pos[2] as f32,
            ..Default::default()
        })
    }

    /// One 50 ms period of ArduSub's streams, untimed (until the survey).
    fn period(&mut self) {
        self.t_ms += 50;
        self.wall_s += 0.05;
        if self.t_ms % 1000 < 50 {
            self.hear(heartbeat(self.armed, self.mode));
        }
        if self.t_ms % 500 < 50 {
            self.hear(MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                time_boot_ms: self.t_ms,
                value: 0.5,
                name: "PilotGain".into(),
            }));
        }
        self.hear(MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: self.t_ms,
            ..Default::default()
        }));
        self.hear(self.odometry());
        if self.armed && self.diving {
            self.pos[2] += 0.05;
        }
    }

    fn reach_survey(&mut self) {
        self.hear(heartbeat(false, self.mode));
        for _ in 0..20_000 {
            if self.sup.phase_name() == "fly" {
                // The sample that started the survey was answered: the next one is timed.
                self.follow();
                return;
            }
            assert!(!self.sup.is_done(), "ended: {:?}", self.sup.ending());
            self.period();
        }
        panic!("never reached the survey: in {}", self.sup.phase_name());
    }

    /// The timed part: the sample's datagram in, the setpoint's frame out.
    fn control_step(&mut self, datagram: &[u8], frame: &mut Vec<u8>) -> bool {
        let frames = codec::decode_datagram(datagram, &mut self.counters, None);
        let mut sent = false;
        for f in &frames {
            self.v.observe(&f.header, &f.msg, None);
            let view = View {
                wall_s: self.wall_s,
                vehicle: &self.v,
                rtt_s: None,
            };
            self.cmds.clear();
            self.sup.handle(&view, Event::Heard(&f.msg), &mut self.cmds);
            for c in &self.cmds {
                if let Command::Setpoint(d) = c {
                    let gain = self.v.pilot_gain.unwrap_or(0.5);
                    let (msg, _) = encode_setpoint(*d, SetpointKind::ManualControl, gain, 1, 1);
                    frame.clear();
                    codec::encode(GCS, &msg, None, frame);
                    sent = true;
                }
            }
        }
        sent
    }

    /// Moves the scripted vehicle to the target just flown (untimed).
    fn follow(&mut self) {
        for c in &self.cmds {
            if let Command::Record(s) = c {
                self.pos[0] = s.row.target_x_m;
                self.pos[1] = s.row.target_y_m;
            }
        }
        self.t_ms += 50;
        self.wall_s += 0.05;
        // ArduSub's other streams between two samples.
        if self.t_ms % 1000 < 50 {
            self.hear(heartbeat(self.armed, self.mode));
        }
        self.hear(MavMessage::ATTITUDE(ATTITUDE_DATA {
            time_boot_ms: self.t_ms,
            ..Default::default()
        }));
    }
}

fn bench_control_path(c: &mut Criterion) {
    c.bench_function("control_path_odometry_to_setpoint", |b| {
        b.iter_custom(|iters| {
            let mut flight = Flight::new();
            flight.reach_survey();
            let mut datagram = Vec::new();
            let mut frame = Vec::with_capacity(64);
            let mut total = Duration::ZERO;
            for _ in 0..iters {
                if flight.sup.phase_name() != "fly" {
                    // The survey flown to its end (a few thousand steps): fly another.
                    flight = Flight::new();
                    flight.reach_survey();
                }
                datagram.clear();
                codec::encode(VEHICLE, &flight.odometry(), None, &mut datagram);
                let t0 = Instant::now();
                let sent = flight.control_step(black_box(&datagram), &mut frame);
                total += t0.elapsed();
                assert!(
                    sent || flight.sup.phase_name() != "fly",
                    "a survey sample went unanswered in {}: {:?}",
                    flight.sup.phase_name(),
                    flight.cmds
                );
                black_box(&frame);
                flight.follow();
            }
            total
        })
    });
}

criterion_group!(benches, bench_control_path);
criterion_main!(benches);
