use super::*;
use crate::model::environment::EnvSample;
use crate::sitl_json::frame::{LEN_16, MAGIC_16, encode};
use nalgebra::{UnitQuaternion, Vector6};

const FWD: [u16; 6] = [1400, 1400, 1600, 1600, 1500, 1500];
const YAW: [u16; 6] = [1600, 1400, 1400, 1600, 1500, 1500];

fn frame(count: u32, rate: u16, six: [u16; 6]) -> ServoFrame {
    let mut pwm_us = [0u16; 32];
    pwm_us[..16].fill(1500);
    pwm_us[..6].copy_from_slice(&six);
    ServoFrame {
        frame_rate_hz: rate,
        frame_count: count,
        channels: 16,
        pwm_us,
    }
}

fn backend() -> Backend {
    Backend::new(VehicleParams::default(), JsonBackendParams::default())
}

/// The BlueROV2 with buoyancy equal to weight, so that a vehicle at rest at depth stays at
/// rest exactly (the shipped one is 1.2 N positive and rises).
fn neutral_vehicle() -> VehicleParams {
    let mut v = VehicleParams::default();
    let rb = &v.rigid_body;
    v.rigid_body.displaced_volume_m3 = rb.mass_kg / rb.water_density_kg_m3;
    v
}

fn json(b: &Backend) -> serde_json::Value {
    let text = std::str::from_utf8(b.answer()).unwrap();
    assert!(text.starts_with('\n') && text.ends_with('\n'));
    serde_json::from_str(text.trim()).unwrap()
}

#[test]
fn each_new_frame_is_one_step_of_one_over_frame_rate() {
    let mut b = backend();
    let model = Model::new(&VehicleParams::default());
    let mut s = *b.state();
    for k in 0..400u32 {
        assert_eq!(b.handle(&encode(&frame(k, 400, FWD))), Ok(Handled::Stepped));
        s = model.step(&s, &FWD, &EnvSample::default(), 0.0025);
        assert_eq!(b.state(), &s, "frame {k}");
    }
    assert!((b.time_s() - 1.0).abs() < 1e-12, "{}", b.time_s());
    assert_eq!(b.counters().frames_stepped, 400);
    let j = json(&b);
    // serde_json's reader may be an ulp off its writer's shortest form; SITL's atof is not.
    assert!((j["timestamp"].as_f64().unwrap() - b.time_s()).abs() < 1e-15);
    // A second of forward thrust: moving forward (north).
    assert!(j["velocity"][0].as_f64().unwrap() > 0.2, "{j}");
}

#[test]
fn a_low_frame_rate_is_integrated_in_sub_steps_of_the_vehicle_files_rate() {
    let mut b = backend();
    let model = Model::new(&VehicleParams::default());
    b.handle_frame(&frame(0, 50, FWD));
    let mut s = VehicleState::default();
    for _ in 0..8 {
        s = model.step(&s, &FWD, &EnvSample::default(), 0.02 / 8.0);
    }
    assert_eq!(b.state(), &s);
    assert!((b.time_s() - 0.02).abs() < 1e-15);
    // A rate that varies frame by frame (SITL moves rate_hz by 1 Hz a frame): time is the sum.
    let mut t = 0.02;
    for (k, rate) in (1u32..).zip([1200u16, 1199, 1198, 1197]) {
        b.handle_frame(&frame(k, rate, FWD));
        t += 1.0 / f64::from(rate);
    }
    assert!((b.time_s() - t).abs() < 1e-15);
}

#[test]
fn a_repeated_frame_gets_the_same_answer_without_a_step() {
    let mut b = backend();
    for k in 0..10 {
        b.handle_frame(&frame(k, 400, FWD));
    }
    let answer = b.answer().to_vec();
    let state = *b.state();
    for _ in 0..3 {
        // SITL re-sends the frame it has no answer for, maybe with other servos.
        assert_eq!(b.handle_frame(&frame(9, 400, YAW)), Handled::Duplicate);
        assert_eq!(b.answer(), &answer[..]);
        assert_eq!(b.state(), &state);
    }
    assert_eq!(b.counters().duplicates, 3);
    assert_eq!(b.handle_frame(&frame(10, 400, FWD)), Handled::Stepped);
    assert!((b.time_s() - 11.0 * 0.0025).abs() < 1e-12);
}

#[test]
fn a_frame_count_going_back_restarts_the_vehicle() {
    let mut b = backend();
    for k in 0..800 {
        b.handle_frame(&frame(k, 400, FWD));
    }
    assert!(b.state().pos_ned_m.x > 0.1);
    assert_eq!(
        b.handle_frame(&frame(0, 400, [1500; 6])),
        Handled::Restarted {
            previous_frame: 799
        }
    );
    // Back at the start, one frame in.
    let model = Model::new(&VehicleParams::default());
    let s = model.step(
        &VehicleState::default(),
        &[1500; 6],
        &EnvSample::default(),
        0.0025,
    );
    assert_eq!(b.state(), &s);
    assert!((b.time_s() - 0.0025).abs() < 1e-15);
    assert_eq!(b.counters().restarts, 1);
    // The new SITL's frames go on from there.
    assert_eq!(b.handle_frame(&frame(1, 400, [1500; 6])), Handled::Stepped);
}

#[test]
fn lost_frames_are_counted_and_the_next_one_stepped_once() {
    let mut b = backend();
    b.handle_frame(&frame(0, 400, FWD));
    assert_eq!(b.handle_frame(&frame(5, 400, FWD)), Handled::Stepped);
    assert_eq!(b.counters().frames_missed, 4);
    assert!((b.time_s() - 0.005).abs() < 1e-15);
}

#[test]
fn bad_datagrams_are_refused_counted_and_change_nothing() {
    let mut b = backend();
    b.handle_frame(&frame(0, 400, FWD));
    let (answer, state) = (b.answer().to_vec(), *b.state());
    let good = encode(&frame(1, 400, FWD));
    let mut magic = good.clone();
    magic[1] = 0;
    let mut zero_rate = good.clone();
    zero_rate[2..4].copy_from_slice(&[0, 0]);
    let mut long = good.clone();
    long.extend_from_slice(&[0; 8]);
    assert!(matches!(
        b.handle(&good[..10]),
        Err(FrameError::Short { .. })
    ));
    assert!(matches!(b.handle(&[]), Err(FrameError::Short { .. })));
    assert!(matches!(
        b.handle(&magic),
        Err(FrameError::WrongMagic { .. })
    ));
    assert!(matches!(
        b.handle(&long),
        Err(FrameError::WrongLength { .. })
    ));
    assert!(matches!(
        b.handle(&zero_rate),
        Err(FrameError::ZeroFrameRate { .. })
    ));
    assert!(matches!(
        b.handle(b"{\"timestamp\":1}\n"),
        Err(FrameError::WrongMagic { .. })
    ));
    let c = b.counters();
    assert_eq!(
        (
            c.rejected_short,
            c.rejected_magic,
            c.rejected_length,
            c.rejected_frame_rate
        ),
        (2, 2, 1, 1)
    );
    assert_eq!(c.rejected(), 6);
    assert_eq!(b.answer(), &answer[..]);
    assert_eq!(b.state(), &state);
    assert_eq!(b.handle(&good), Ok(Handled::Stepped));
    assert_eq!(good.len(), LEN_16);
    assert_eq!(u16::from_le_bytes([good[0], good[1]]), MAGIC_16);
}

#[test]
fn thirty_two_channel_frames_fly_the_same_and_can_map_high_servos() {
    let mut a = backend();
    let mut b = Backend::new(
        VehicleParams::default(),
        JsonBackendParams {
            servo_channels: [17, 18, 19, 20, 21, 22],
            ..Default::default()
        },
    );
    for k in 0..200 {
        a.handle_frame(&frame(k, 400, FWD));
        let mut f = frame(k, 400, [1500; 6]);
        f.channels = 32;
        f.pwm_us[16..22].copy_from_slice(&FWD);
        let bytes = encode(&f);
        assert_eq!(bytes.len(), 72);
        assert_eq!(b.handle(&bytes), Ok(Handled::Stepped));
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(b.counters().frames_32, 200);
    // The same mapping fed 16-channel frames has no SERVO17..22: thrusters stopped, counted.
    let mut c = Backend::new(VehicleParams::default(), b.params().clone());
    c.handle_frame(&frame(0, 400, FWD));
    assert_eq!(c.pwm_us(), [1500; 6]);
    assert_eq!(c.counters().frames_missing_channels, 1);
}

#[test]
fn a_channel_without_pulse_stops_its_thruster() {
    let mut a = backend();
    let mut b = backend();
    for k in 0..100 {
        a.handle_frame(&frame(k, 400, [1500; 6]));
        b.handle_frame(&frame(k, 400, [0; 6]));
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(b.pwm_us(), [1500; 6]);
}

#[test]
fn rest_reads_minus_g_on_body_z_and_nothing_else() {
    let mut b = Backend::new(
        neutral_vehicle(),
        JsonBackendParams {
            start_depth_m: 5.0,
            start_heading_deg: 123.0,
            ..Default::default()
        },
    );
    for k in 0..400 {
        b.handle_frame(&frame(k, 400, [1500; 6]));
        let s = b.sensors();
        let f = s.imu.accel_body_mps2;
        assert!(f[0].abs() < 1e-9 && f[1].abs() < 1e-9, "{f:?}");
        assert!((f[2] + 9.81).abs() < 1e-9, "{f:?}");
        assert!(s.imu.gyro_radps.iter().all(|w| w.abs() < 1e-9));
        assert!(s.velocity_ned_mps.iter().all(|v| v.abs() < 1e-9));
    }
    let j = json(&b);
    assert!((j["position"][2].as_f64().unwrap() - 5.0).abs() < 1e-9);
    let q: Vec<f64> = (0..4)
        .map(|i| j["quaternion"][i].as_f64().unwrap())
        .collect();
    let yaw = 123f64.to_radians();
    assert!((q[0] - (yaw / 2.0).cos()).abs() < 1e-9 && (q[3] - (yaw / 2.0).sin()).abs() < 1e-9);
    // The rangefinder sees the floor (50 m) from 5.127 m.
    assert!(
        (j["rng_1"].as_f64().unwrap() - (50.0 - 5.127)).abs() < 1e-9,
        "{j}"
    );
}

#[test]
fn a_pure_yaw_rotation_shows_in_the_gyro_and_the_quaternion_not_the_accelerometer() {
    let mut b = Backend::new(neutral_vehicle(), JsonBackendParams::default());
    let mut s = VehicleState::at_rest(Vector3::new(0.0, 0.0, 5.0), 0.0);
    s.vel_body = Vector6::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.5);
    b.set_state(s);
    let mut yaw_from_gyro = 0.0;
    let mut last_r = 0.5;
    for k in 0..200 {
        b.handle_frame(&frame(k, 400, [1500; 6]));
        let a = b.sensors();
        let r = a.imu.gyro_radps[2];
        // Trapezoid of the gyro over the frame.
        yaw_from_gyro += 0.5 * (r + last_r) * 0.0025;
        last_r = r;
        assert!(a.imu.gyro_radps[0].abs() < 1e-9 && a.imu.gyro_radps[1].abs() < 1e-9);
        let f = a.imu.accel_body_mps2;
        assert!(
            f[0].abs() < 1e-9 && f[1].abs() < 1e-9 && (f[2] + 9.81).abs() < 1e-9,
            "{f:?}"
        );
        let [w, x, y, z] = a.quaternion;
        let yaw = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z))
            .euler_angles()
            .2;
        assert!(
            (yaw - yaw_from_gyro).abs() < 1e-5,
            "frame {k}: {yaw} vs {yaw_from_gyro}"
        );
    }
    // Clockwise seen from above (+r in FRD) is a growing heading; damping slows it.
    assert!(
        yaw_from_gyro > 0.08 && last_r < 0.5 && last_r > 0.02,
        "{yaw_from_gyro} {last_r}"
    );
}

#[test]
fn a_surge_acceleration_reads_forward_and_integrates_to_the_velocity() {
    // Heading east: the body's forward is NED east.
    let mut b = Backend::new(
        neutral_vehicle(),
        JsonBackendParams {
            start_depth_m: 5.0,
            start_heading_deg: 90.0,
            ..Default::default()
        },
    );
    let g = Vector3::new(0.0, 0.0, 9.81);
    let mut v_imu = Vector3::zeros();
    for k in 0..400 {
        let before = b.state().vel_ned_mps();
        b.handle_frame(&frame(k, 400, FWD));
        let a = b.sensors();
        let [w, x, y, z] = a.quaternion;
        let att = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
        let f = Vector3::from(a.imu.accel_body_mps2);
        // What an EKF does with it: rotate to NED, add gravity, integrate.
        let a_ned = att * f + g;
        v_imu += a_ned * 0.0025;
        let v = Vector3::from(a.velocity_ned_mps);
        assert!((a_ned - (v - before) / 0.0025).norm() < 1e-9);
        if k > 40 && k < 200 {
            assert!(f.x > 0.05, "frame {k}: surge reads {f}");
            assert!(f.y.abs() < 0.02 * f.x, "frame {k}: {f}");
        }
    }
    let v = Vector3::from(b.sensors().velocity_ned_mps);
    assert!((v_imu - v).norm() < 1e-9, "{v_imu} vs {v}");
    assert!(v.y > 0.3 && v.x.abs() < 0.01 * v.y, "{v}");
}

#[test]
fn the_current_in_the_vehicle_file_carries_the_vehicle() {
    let mut v = neutral_vehicle();
    v.environment.current_ned_mps = [0.2, 0.0, 0.0];
    let mut b = Backend::new(
        v,
        JsonBackendParams {
            start_depth_m: 5.0,
            ..Default::default()
        },
    );
    for k in 0..400 * 60 {
        b.handle_frame(&frame(k, 400, [1500; 6]));
    }
    let vel = b.sensors().velocity_ned_mps;
    assert!(
        (vel[0] - 0.2).abs() < 0.01 && vel[1].abs() < 1e-6,
        "{vel:?}"
    );
}

#[test]
fn a_physics_blow_up_resets_the_vehicle_and_says_so_with_the_timestamp() {
    let mut v = VehicleParams::default();
    v.hydrodynamics.quadratic_damping = [1.0e6; 6];
    v.integrator.rate_hz = 1.0;
    let mut b = Backend::new(v, JsonBackendParams::default());
    let mut s = VehicleState::default();
    s.vel_body[0] = 1.0;
    b.set_state(s);
    let mut reset = false;
    for k in 0..20 {
        if b.handle_frame(&frame(k, 1, [1500; 6])) == Handled::PhysicsReset {
            reset = true;
            break;
        }
    }
    assert!(reset, "the blow-up was not caught");
    assert_eq!(b.counters().physics_resets, 1);
    assert_eq!(b.time_s(), 0.0);
    assert!(b.sensors().is_finite());
    assert_eq!(json(&b)["timestamp"].as_f64(), Some(0.0));
}

/// Full forward surge: the four horizontal thrusters at full throw.
const FULL_FWD: [u16; 6] = [1100, 1100, 1900, 1900, 1500, 1500];

/// A quay wall 3 m north of the start, through the surface, over a 12 m floor.
fn quay_world() -> World {
    crate::model::world::from_toml_str(
        "name = \"quay\"\n\
         obstacles = [{ name = \"quay\", ring = [[3.0, -10.0], [5.0, -10.0], [5.0, 10.0], [3.0, 10.0]] }]\n\
         [floor]\nkind = \"flat\"\ndepth_m = 12.0\n",
        "quay.toml",
        "quay",
    )
    .unwrap()
}

#[test]
fn full_surge_at_a_quay_wall_stops_at_the_hull_radius_and_counts_one_contact() {
    let params = JsonBackendParams {
        start_depth_m: 5.0,
        ..Default::default()
    };
    let mut b = Backend::with_world(neutral_vehicle(), params, Some(quay_world())).unwrap();
    let rb = &b.vehicle().rigid_body;
    let radius = crate::model::world::Hull::of_frame(rb.length_m, rb.width_m, rb.height_m).radius_m;
    // The world's floor, not the vehicle file's 50 m: 12 − 5 − 0.127 below the sensor.
    let rng = b.sensors().rng_1_m.unwrap();
    assert!((rng - (12.0 - 5.0 - 0.127)).abs() < 1e-9, "{rng}");
    let mut min_ax = 0.0f64;
    for k in 0..4000u32 {
        b.handle_frame(&frame(k, 400, FULL_FWD));
        min_ax = min_ax.min(b.sensors().imu.accel_body_mps2[0]);
        assert!(b.state().pos_ned_m.x <= 3.0 - radius + 1e-9, "frame {k}");
    }
    let s = *b.state();
    assert!(
        (s.pos_ned_m.x - (3.0 - radius)).abs() < 1e-6,
        "{}",
        s.pos_ned_m
    );
    assert!(s.vel_ned_mps().x.abs() < 1e-9, "{}", s.vel_ned_mps());
    assert_eq!(b.contacts(), 1);
    let e = b.contact_events()[0];
    assert_eq!(e.with, crate::model::world::ContactWith::Obstacle(0));
    assert!(
        e.statustext()
            .starts_with("SIM: contact with obstacle 0 at 3.0,"),
        "{}",
        e.statustext()
    );
    // The stop is a deceleration the accelerometer feels (a full-speed stop in one frame).
    assert!(min_ax < -50.0, "{min_ax}");
    assert_eq!(b.counters().frames_stepped, 4000);
}

#[test]
fn a_start_inside_an_obstacle_is_refused() {
    let params = JsonBackendParams {
        start_heading_deg: 0.0,
        ..Default::default()
    };
    let mut w = quay_world();
    w.obstacles[0].ring =
        crate::model::world::Ring::new(vec![[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]);
    let e = Backend::with_world(VehicleParams::default(), params, Some(w)).unwrap_err();
    assert!(e.to_string().contains("inside obstacle 0"), "{e}");
}

#[test]
fn without_a_world_the_backend_is_unchanged() {
    let mut a = backend();
    let mut b =
        Backend::with_world(VehicleParams::default(), JsonBackendParams::default(), None).unwrap();
    for k in 0..4000u32 {
        a.handle_frame(&frame(k, 400, FULL_FWD));
        b.handle_frame(&frame(k, 400, FULL_FWD));
    }
    assert_eq!(a.answer(), b.answer());
    assert_eq!(a.state(), b.state());
    assert_eq!(b.contacts(), 0);
    assert!(a.state().pos_ned_m.x > 1.0, "{}", a.state().pos_ned_m);
}
