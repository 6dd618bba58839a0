//! Benchmarks of the emulator.
//!
//! Group `physics`: one fixed-step RK4 physics step of the BlueROV2 model (19 states,
//! thrusters included) on one core; criterion reports steps per second as throughput.
//! Target: at least 1,000,000 steps/s in a release build.
//! The `physics` group measures the benchmark thread's CPU time (CLOCK_THREAD_CPUTIME_ID),
//! not wall time: "steps per second on one core" stays meaningful on a loaded machine where
//! the thread is often descheduled. Groups that measure real-time behaviour should use
//! criterion's default wall-clock measurement in their own `criterion_group!`.
//! Run: `cargo bench -p vehicle-emu --bench emu -- physics`.
//!
//! Group `speedup`: one simulated second of the whole vehicle (autopilot in ALT_HOLD flying
//! forward, physics at 400 Hz, failsafe checks, every telemetry stream at ArduSub's default
//! rates encoded to MAVLink 2 bytes), wall time; throughput is simulated seconds per second,
//! i.e. the speed-up the sim alone allows. Target: at least 200x. The same with real UDP to a
//! decoding client: `vehicle-emu bench`. Run: `cargo bench -p vehicle-emu --bench emu -- speedup`.
//!
//! Group `lockstep`: one lockstep sample, LOCAL_POSITION_NED to the client at 20 Hz answered by one
//! MANUAL_CONTROL. `sim_sample` is the sim alone (the 20 physics steps, the streams and the protocol of
//! one sample, in-process); `udp_round_trip` is the emulator's server on its own thread over loopback UDP,
//! measured at the client from its setpoint sent to the next sample received (wall time; it includes the
//! server's wake-up on a shared machine). Run: `cargo bench -p vehicle-emu --bench emu -- lockstep`.

use std::hint::black_box;
use std::time::Duration;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{UnitQuaternion, Vector3, Vector6};
use vehicle_emu::model::environment::EnvSample;
use vehicle_emu::model::mixer::{AxisDemand, MixerParams, mix, output_to_pwm};
use vehicle_emu::model::params::VehicleParams;
use vehicle_emu::model::physics::{self, Model, VehicleState};

/// CPU time consumed by the calling thread.
fn thread_cpu_time() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; the clock id is a constant
    // supported on Linux.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// criterion measurement: CPU time of the benchmark thread, reported like wall time.
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

impl Measurement for ThreadCpuTime {
    type Intermediate = Duration;
    type Value = Duration;
    fn start(&self) -> Duration {
        thread_cpu_time()
    }
    fn end(&self, start: Duration) -> Duration {
        thread_cpu_time().saturating_sub(start)
    }
    fn add(&self, a: &Duration, b: &Duration) -> Duration {
        *a + *b
    }
    fn zero(&self) -> Duration {
        Duration::ZERO
    }
    fn to_f64(&self, v: &Duration) -> f64 {
        v.as_nanos() as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        WALL.formatter()
    }
}

fn physics_group(c: &mut Criterion<ThreadCpuTime>) {
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let dt = model.dt_s();
    let env = EnvSample {
        current_ned_mps: Vector3::new(0.2, -0.1, 0.0),
        ..EnvSample::still(50.0)
    };
    let pwm = mix(
        &AxisDemand {
            forward: 0.5,
            yaw: 0.2,
            throttle: -0.1,
            ..Default::default()
        },
        &MixerParams::default(),
    )
    .map(output_to_pwm);
    let start = VehicleState {
        pos_ned_m: Vector3::new(0.0, 0.0, 5.0),
        att: UnitQuaternion::from_euler_angles(0.02, -0.01, 0.3),
        vel_body: Vector6::new(0.4, 0.05, 0.01, 0.0, 0.0, 0.3),
        thrust_n: [0.0; 6],
    };

    let mut g = c.benchmark_group("physics");
    g.throughput(Throughput::Elements(1));
    // A chain of steps (each depends on the last), as in the simulation loop.
    g.bench_function("model_step", |b| {
        let mut s = start;
        b.iter(|| {
            s = model.step(black_box(&s), black_box(&pwm), black_box(&env), dt);
        });
    });
    // The convenience free function, which rebuilds the Model (and inverts M) each call.
    g.bench_function("free_step", |b| {
        let mut s = start;
        b.iter(|| {
            s = physics::step(black_box(&s), black_box(&pwm), black_box(&p), &env, dt);
        });
    });
    g.finish();
}

criterion_group! {
    name = physics;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = physics_group
}
fn speedup_group(c: &mut Criterion) {
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::*;
    use vehicle_emu::sim::{Sim, SimConfig};
    let cfg = SimConfig {
        home_depth_m: 3.0,
        pos_delay_s: 0.0,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, VehicleParams::default());
    // Input that never times out, so the run stays armed and flying.
    for (name, v) in [
        ("FS_PILOT_INPUT", 0.0),
        ("FS_GCS_ENABLE", 0.0),
        ("RC_OVERRIDE_TIME", -1.0),
    ] {
        sim.set_param(name, v).expect("bench parameter");
    }
    sim.force_arm_for_test();
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let set_mode = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command: MavCmd::MAV_CMD_DO_SET_MODE,
        param1: 1.0,
        param2: 2.0,
        target_system: 1,
        ..Default::default()
    });
    sim.handle(0, &gcs, &set_mode);
    let forward = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
        chan1_raw: 1500,
        chan2_raw: 1500,
        chan3_raw: 1500,
        chan4_raw: 1500,
        chan5_raw: 1700,
        chan6_raw: 1500,
        target_system: 1,
        target_component: 1,
        ..Default::default()
    });
    sim.handle(0, &gcs, &forward);
    let header = sim.header();
    let mut buf = Vec::with_capacity(512);

    let mut g = c.benchmark_group("speedup");
    g.throughput(Throughput::Elements(1));
    g.sample_size(10);
    g.bench_function("sim_second_full_telemetry", |b| {
        b.iter(|| {
            let end = sim.time_us() + 1_000_000;
            while sim.time_us() < end {
                sim.step();
                for o in sim.drain_outbox() {
                    buf.clear();
                    mavedge::encode(header, &o.msg, None, &mut buf);
                    black_box(&buf);
                }
            }
        });
    });
    g.finish();
    assert!(sim.autopilot.armed, "stayed armed through the benchmark");
}

criterion_group! {
    name = speedup;
    config = Criterion::default();
    targets = speedup_group
}
/// The lockstep client's PARAM_SET SIM_LOCKSTEP = 1 and 20 Hz odometry request.
fn lockstep_announcement() -> [mavlink::dialects::ardupilotmega::MavMessage; 3] {
    use mavlink::MessageData;
    use mavlink::dialects::ardupilotmega::*;
    [
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            ..Default::default()
        }),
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
    ]
}

fn lockstep_setpoint() -> mavlink::dialects::ardupilotmega::MavMessage {
    use mavlink::dialects::ardupilotmega::*;
    MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        z: 500,
        target: 1,
        ..Default::default()
    })
}

fn lockstep_group(c: &mut Criterion) {
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::MavMessage;
    use std::time::Instant;
    use vehicle_emu::sim::{Sim, SimConfig};
    let gcs = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };
    let mut g = c.benchmark_group("lockstep");
    g.throughput(Throughput::Elements(1));

    let cfg = SimConfig {
        pos_delay_s: 0.0,
        lockstep: true,
        ..Default::default()
    };
    let mut sim = Sim::new(cfg, VehicleParams::default());
    for m in lockstep_announcement() {
        sim.handle(0, &gcs, &m);
    }
    let header = sim.header();
    let mut buf = Vec::with_capacity(512);
    let setpoint = lockstep_setpoint();
    g.bench_function("sim_sample", |b| {
        b.iter(|| {
            // Run to the next sample held for the client, encode what went out, answer it.
            let mut steps = 0;
            while sim.lockstep_hold().is_none() {
                sim.step();
                steps += 1;
                assert!(steps <= 1000, "no lockstep sample within 2.5 s");
            }
            for o in sim.drain_outbox() {
                buf.clear();
                mavedge::encode(header, &o.msg, None, &mut buf);
                black_box(&buf);
            }
            sim.handle(0, &gcs, &setpoint);
        });
    });

    let client = std::net::UdpSocket::bind("127.0.0.1:0").expect("client socket");
    client
        .set_read_timeout(Some(Duration::from_secs(5)))
        .expect("read timeout");
    let mut emu_cfg = vehicle_emu::server::EmuConfig {
        endpoints: vec![mavedge::Endpoint::udpout(
            client.local_addr().expect("client address"),
        )],
        speedup: f64::INFINITY,
        lockstep: true,
        // Criterion's analysis between and after the measurements must not read as a lost client.
        lockstep_timeout_s: 3600.0,
        unix_time_from_wall_clock: false,
        ..Default::default()
    };
    emu_cfg.sim.pos_delay_s = 0.0;
    let emu = vehicle_emu::server::spawn(emu_cfg).expect("emulator");
    let emu_addr = std::net::SocketAddr::from(([127, 0, 0, 1], emu.local_addrs[0].port()));
    let mut seq = 0u8;
    let mut send = |m: &MavMessage| {
        let mut out = Vec::with_capacity(64);
        mavedge::encode(
            MavHeader {
                sequence: seq,
                ..gcs
            },
            m,
            None,
            &mut out,
        );
        seq = seq.wrapping_add(1);
        client.send_to(&out, emu_addr).expect("send");
    };
    let mut rbuf = [0u8; 2048];
    let mut counters = mavedge::TrafficCounters::default();
    // The next message from the emulator that `want` picks, skipping everything else.
    let mut next = |want: fn(&MavMessage) -> bool| loop {
        let (n, _) = client.recv_from(&mut rbuf).expect("a message within 5 s");
        if mavedge::decode_datagram(&rbuf[..n], &mut counters, None)
            .iter()
            .any(|f| want(&f.msg))
        {
            return;
        }
    };
    let is_sample: fn(&MavMessage) -> bool = |m| matches!(m, MavMessage::LOCAL_POSITION_NED(_));
    // Wait for the emulator's first HEARTBEAT (it holds there for a client), then announce.
    next(|m| matches!(m, MavMessage::HEARTBEAT(_)));
    for m in lockstep_announcement() {
        send(&m);
    }
    next(is_sample);
    g.bench_function("udp_round_trip", |b| {
        b.iter_custom(|iters| {
            let t0 = Instant::now();
            for _ in 0..iters {
                send(&setpoint);
                next(is_sample);
            }
            t0.elapsed()
        });
    });
    g.finish();
    let summary = emu.stop().expect("emulator summary");
    assert!(summary.lockstep_holds > 0, "{summary:?}");
}

criterion_group! {
    name = lockstep;
    config = Criterion::default();
    targets = lockstep_group
}
criterion_main!(physics, speedup, lockstep);
