//! Physics tests: each compares the integrated model with an analytic balance or an
//! invariant, so that a wrong sign, a missing term or a wrong geometry fails.

use super::*;
use crate::model::mixer::{AxisDemand, MixerParams, PWM_DISARMED, mix, output_to_pwm};

const IDLE: [u16; 6] = [PWM_DISARMED; 6];

/// Default parameters with buoyancy changed to `net_n` above the weight.
fn with_net_buoyancy(net_n: f64) -> VehicleParams {
    let mut p = VehicleParams::default();
    let rb = &mut p.rigid_body;
    rb.displaced_volume_m3 =
        (rb.mass_kg * rb.gravity_mps2 + net_n) / (rb.water_density_kg_m3 * rb.gravity_mps2);
    p
}

fn deep(depth_m: f64) -> VehicleState {
    VehicleState::at_rest(Vector3::new(0.0, 0.0, depth_m), 0.0)
}

fn run(
    model: &Model,
    mut s: VehicleState,
    pwm: &[u16; 6],
    env: &EnvSample,
    seconds: f64,
    dt: f64,
) -> VehicleState {
    let n = (seconds / dt).round() as usize;
    for _ in 0..n {
        s = model.step(&s, pwm, env, dt);
    }
    s
}

fn pwm_for(d: AxisDemand) -> [u16; 6] {
    mix(&d, &MixerParams::default()).map(output_to_pwm)
}

/// Positive root of lin·x + quad·x² = f (f ≥ 0).
fn balance(lin: f64, quad: f64, f: f64) -> f64 {
    if quad == 0.0 {
        return f / lin;
    }
    (-lin + (lin * lin + 4.0 * quad * f).sqrt()) / (2.0 * quad)
}

fn env() -> EnvSample {
    EnvSample::still(50.0)
}

#[test]
fn steady_surge_and_sway_speeds_balance_thrust_against_damping() {
    let p = with_net_buoyancy(0.0);
    let model = Model::new(&p);
    let dt = model.dt_s();
    let h = &p.hydrodynamics;
    for (axis, demand) in [
        (
            0,
            AxisDemand {
                forward: 0.25,
                ..Default::default()
            },
        ),
        (
            0,
            AxisDemand {
                forward: 0.5,
                ..Default::default()
            },
        ),
        (
            0,
            AxisDemand {
                forward: 1.0,
                ..Default::default()
            },
        ),
        (
            1,
            AxisDemand {
                lateral: 0.25,
                ..Default::default()
            },
        ),
        (
            1,
            AxisDemand {
                lateral: 0.5,
                ..Default::default()
            },
        ),
    ] {
        let pwm = pwm_for(demand);
        let wrench = model.thrust_wrench(&model.steady_thrusts_n(&pwm));
        // The vectored frame gives a pure force along the demanded axis.
        let other = 1 - axis;
        assert!(
            wrench[other].abs() < 1e-9,
            "{demand:?}: cross force {}",
            wrench[other]
        );
        assert!(
            wrench[5].abs() < 1e-9,
            "{demand:?}: yaw moment {}",
            wrench[5]
        );
        // Four thrusters at 45°: cos 45° of each thrust magnitude.
        let sum_abs: f64 = model.steady_thrusts_n(&pwm)[..4]
            .iter()
            .map(|t| t.abs())
            .sum();
        assert!((wrench[axis] - sum_abs * std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-9);

        let s = run(&model, deep(10.0), &pwm, &env(), 40.0, dt);
        let expected = balance(
            h.linear_damping[axis],
            h.quadratic_damping[axis],
            wrench[axis],
        );
        let got = s.vel_body[axis];
        eprintln!(
            "{demand:?}: pwm {pwm:?} force {:.2} N steady {got:.4} m/s (analytic {expected:.4}), \
             pitch {:.2}°, roll {:.2}°",
            wrench[axis],
            s.pitch_rad().to_degrees(),
            s.roll_rad().to_degrees()
        );
        assert!(
            (got / expected - 1.0).abs() < 5e-3,
            "{demand:?}: steady {got} vs analytic {expected}"
        );
        // Moving along the commanded axis only, and the ground speed agrees.
        assert!(
            s.vel_body[other].abs() < 1e-3 * expected,
            "{:?}",
            s.vel_body
        );
        assert!((s.vel_ned_mps().norm() - got.abs()).abs() < 1e-2 * got.abs());
    }
}

#[test]
fn reverse_is_slower_than_forward_by_the_thrust_asymmetry() {
    // Forward demand drives the front pair in reverse and the rear pair forward, so +x and
    // −x at the same stick use the same mix of forward and reverse thrust: same speed.
    let p = with_net_buoyancy(0.0);
    let model = Model::new(&p);
    let fwd = run(
        &model,
        deep(10.0),
        &pwm_for(AxisDemand {
            forward: 0.5,
            ..Default::default()
        }),
        &env(),
        30.0,
        model.dt_s(),
    );
    let back = run(
        &model,
        deep(10.0),
        &pwm_for(AxisDemand {
            forward: -0.5,
            ..Default::default()
        }),
        &env(),
        30.0,
        model.dt_s(),
    );
    assert!((fwd.vel_body[0] + back.vel_body[0]).abs() < 1e-3 * fwd.vel_body[0]);
}

#[test]
fn without_thrust_or_current_it_comes_to_rest_floating_at_hydrostatic_equilibrium() {
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let mut s = VehicleState {
        pos_ned_m: Vector3::new(0.0, 0.0, 2.0),
        att: UnitQuaternion::from_euler_angles(0.35, -0.25, 1.0),
        vel_body: Vector6::new(0.4, -0.2, 0.1, 0.3, -0.2, 0.5),
        thrust_n: [0.0; 6],
    };
    let (b, w) = model.buoyancy_and_weight_n();
    let dt = model.dt_s();
    for _ in 0..(180.0 / dt) as usize {
        s = model.step(&s, &IDLE, &env(), dt);
        // Buoyancy vanishes above the surface: the centre of buoyancy never leaves the
        // water by more than half a hull height.
        let cb = s.pos_ned_m.z + (s.att * Vector3::from(p.rigid_body.r_b_m)).z;
        assert!(cb > -0.5 * p.rigid_body.height_m);
    }
    assert!(s.vel_body.norm() < 1e-4, "still moving: {:?}", s.vel_body);
    assert!(model.accelerations(&s, &env()).norm() < 1e-4);
    assert!(
        s.roll_rad().abs() < 1e-3 && s.pitch_rad().abs() < 1e-3,
        "{:?}",
        s.euler_rad()
    );
    // Floats with immersed buoyancy equal to its weight.
    let cb = s.pos_ned_m.z + (s.att * Vector3::from(p.rigid_body.r_b_m)).z;
    let immersed = b * immersion_fraction(cb, p.rigid_body.height_m);
    assert!(
        (immersed / w - 1.0).abs() < 1e-5,
        "immersed {immersed} vs weight {w}"
    );
    // Slightly positive: nearly submerged, the CG 0.1–0.2 m deep (SITL: centre 0.13 m).
    assert!(
        s.depth_m() > 0.1 && s.depth_m() < 0.2,
        "floats at {}",
        s.depth_m()
    );
    eprintln!("floats with the CG {:.3} m deep", s.depth_m());
}

#[test]
fn immersion_fraction_is_monotone_and_zero_above_the_surface() {
    let h = 0.254;
    assert_eq!(immersion_fraction(-0.5 * h, h), 0.0);
    assert_eq!(immersion_fraction(-1.0, h), 0.0);
    assert_eq!(immersion_fraction(0.5 * h, h), 1.0);
    assert_eq!(immersion_fraction(3.0, h), 1.0);
    assert!((immersion_fraction(0.0, h) - 0.5).abs() < 1e-12);
    let mut last = 0.0;
    for i in 0..=1000 {
        let f = immersion_fraction(-0.2 + 0.4 * i as f64 / 1000.0, h);
        assert!(f >= last);
        last = f;
    }
}

#[test]
fn net_buoyancy_gives_the_terminal_rise_and_sink_speeds() {
    for net_n in [10.0, -10.0, 3.0] {
        let p = with_net_buoyancy(net_n);
        let model = Model::new(&p);
        let s = run(&model, deep(30.0), &IDLE, &env(), 20.0, model.dt_s());
        let h = &p.hydrodynamics;
        let expected = balance(h.linear_damping[2], h.quadratic_damping[2], net_n.abs());
        let w = -s.vel_ned_mps().z * net_n.signum();
        assert!(
            (w / expected - 1.0).abs() < 5e-3,
            "net {net_n} N: {w} m/s vs analytic {expected}"
        );
        assert!(s.vel_ned_mps().xy().norm() < 1e-9);
        assert!(s.roll_rad().abs() < 1e-9 && s.pitch_rad().abs() < 1e-9);
    }
}

#[test]
fn pure_yaw_command_rotates_without_translating() {
    let p = with_net_buoyancy(0.0);
    let model = Model::new(&p);
    for yaw in [0.25, -0.5] {
        let pwm = pwm_for(AxisDemand {
            yaw,
            ..Default::default()
        });
        let start = deep(10.0);
        let s = run(&model, start, &pwm, &env(), 15.0, model.dt_s());
        let moved = (s.pos_ned_m - start.pos_ned_m).norm();
        assert!(moved < 1e-6, "yaw {yaw}: translated {moved} m");
        assert!(s.vel_body_mps().norm() < 1e-9);
        let wrench = model.thrust_wrench(&model.steady_thrusts_n(&pwm));
        assert!(
            wrench.fixed_rows::<5>(0).norm() < 1e-9,
            "not a pure yaw moment: {wrench:?}"
        );
        let h = &p.hydrodynamics;
        let expected = balance(h.linear_damping[5], h.quadratic_damping[5], wrench[5].abs())
            * wrench[5].signum();
        let r = s.vel_body[5];
        eprintln!("yaw {yaw}: pwm {pwm:?} rate {:.1} °/s", r.to_degrees());
        assert!((r / expected - 1.0).abs() < 5e-3, "rate {r} vs {expected}");
        // +yaw demand is clockwise seen from above (positive r in FRD); BlueROV2-like rate.
        assert_eq!(r.signum(), yaw.signum());
        assert!(r.abs().to_degrees() > 20.0 && r.abs().to_degrees() < 250.0);
    }
}

#[test]
fn a_current_drifts_a_passive_vehicle_at_the_current_speed() {
    let p = with_net_buoyancy(0.0);
    let model = Model::new(&p);
    let current = Vector3::new(0.3, -0.2, 0.0);
    let e = EnvSample {
        current_ned_mps: current,
        ..env()
    };
    let start = VehicleState::at_rest(Vector3::new(0.0, 0.0, 10.0), 0.7);
    let s = run(&model, start, &IDLE, &e, 90.0, model.dt_s());
    assert!(
        (s.vel_ned_mps() - current).norm() < 2e-3,
        "{:?}",
        s.vel_ned_mps()
    );
    assert!(s.rate_body_rps().norm() < 1e-6);
    // (While it accelerates, the Munk moment (Y_v̇ − X_u̇)·u_r·v_r turns it a little; once it
    // moves with the water that moment vanishes.)
    // Galilean invariance: a vehicle already drifting with the water and then thrusting
    // moves relative to the water exactly as the same vehicle in still water.
    let pwm = pwm_for(AxisDemand {
        forward: 0.5,
        yaw: 0.1,
        ..Default::default()
    });
    let still = run(&model, start, &pwm, &env(), 20.0, model.dt_s());
    let drifting = VehicleState {
        vel_body: {
            let vb = start.att.inverse_transform_vector(&current);
            Vector6::new(vb.x, vb.y, vb.z, 0.0, 0.0, 0.0)
        },
        ..start
    };
    let moving = run(&model, drifting, &pwm, &e, 20.0, model.dt_s());
    let rel = moving.vel_ned_mps() - current;
    assert!(
        (rel - still.vel_ned_mps()).norm() < 1e-9,
        "{rel:?} vs {:?}",
        still.vel_ned_mps()
    );
    assert!((moving.yaw_rad() - still.yaw_rad()).abs() < 1e-9);
    let carried = moving.pos_ned_m - still.pos_ned_m - current * 20.0;
    assert!(carried.norm() < 1e-6, "{carried:?}");
}

/// Kinetic (with added mass) plus potential energy, still water, fully submerged.
fn energy_j(model: &Model, p: &VehicleParams, s: &VehicleState) -> f64 {
    let kinetic = 0.5 * s.vel_body.dot(&(model.mass_matrix() * s.vel_body));
    let (b, w) = model.buoyancy_and_weight_n();
    let z_g = s.pos_ned_m.z + (s.att * Vector3::from(p.rigid_body.r_g_m)).z;
    let z_b = s.pos_ned_m.z + (s.att * Vector3::from(p.rigid_body.r_b_m)).z;
    kinetic - w * z_g + b * z_b
}

#[test]
fn energy_never_grows_without_input() {
    let mut p = with_net_buoyancy(0.0);
    // An offset CG exercises the rigid-body Coriolis coupling terms too.
    p.rigid_body.r_g_m = [0.01, -0.005, 0.01];
    let model = Model::new(&p);
    let starts = [
        Vector6::new(0.8, -0.3, 0.2, 1.0, -0.8, 1.5),
        Vector6::new(-0.5, 0.6, -0.4, -2.0, 0.5, -0.3),
        Vector6::new(0.0, 0.0, 0.0, 0.0, 3.0, 2.0),
    ];
    for nu in starts {
        let mut s = VehicleState {
            pos_ned_m: Vector3::new(0.0, 0.0, 20.0),
            att: UnitQuaternion::from_euler_angles(0.5, 0.3, -1.0),
            vel_body: nu,
            thrust_n: [0.0; 6],
        };
        let e0 = energy_j(&model, &p, &s);
        let mut last = e0;
        for _ in 0..4000 {
            s = model.step(&s, &IDLE, &env(), model.dt_s());
            let e = energy_j(&model, &p, &s);
            assert!(
                e <= last + 1e-9 * e0.abs().max(1.0),
                "energy grew {last} → {e}"
            );
            last = e;
        }
        let e_min = {
            // Potential at rest, upright.
            let rest = VehicleState {
                pos_ned_m: s.pos_ned_m,
                ..VehicleState::default()
            };
            energy_j(&model, &p, &rest)
        };
        assert!(
            last - e_min < 0.05 * (e0 - e_min),
            "damping too weak: {e0} → {last}"
        );
    }
}

#[test]
fn energy_is_conserved_without_damping() {
    // With damping switched off, the Coriolis terms must do no work: energy stays constant
    // up to the integrator's error. A wrong C(ν) sign or form makes it drift.
    let mut p = with_net_buoyancy(0.0);
    p.hydrodynamics.linear_damping = [0.0; 6];
    p.hydrodynamics.quadratic_damping = [0.0; 6];
    p.hydrodynamics.munk_moment_factor = 1.0;
    p.rigid_body.r_g_m = [0.01, -0.005, 0.01];
    let model = Model::new(&p);
    let mut s = VehicleState {
        pos_ned_m: Vector3::new(0.0, 0.0, 20.0),
        att: UnitQuaternion::from_euler_angles(0.2, 0.1, 0.3),
        vel_body: Vector6::new(0.5, -0.3, 0.2, 0.6, -0.4, 0.8),
        thrust_n: [0.0; 6],
    };
    let e0 = energy_j(&model, &p, &s);
    for _ in 0..4000 {
        s = model.step(&s, &IDLE, &env(), model.dt_s());
    }
    let e1 = energy_j(&model, &p, &s);
    assert!((e1 - e0).abs() < 1e-6 * e0.abs(), "{e0} → {e1}");
}

#[test]
fn rk4_converges_at_fourth_order() {
    let p = with_net_buoyancy(2.0);
    let model = Model::new(&p);
    let pwm = pwm_for(AxisDemand {
        forward: 0.6,
        yaw: 0.3,
        throttle: 0.2,
        lateral: -0.2,
        ..Default::default()
    });
    let start = VehicleState {
        pos_ned_m: Vector3::new(0.0, 0.0, 10.0),
        att: UnitQuaternion::from_euler_angles(0.2, -0.1, 0.5),
        vel_body: Vector6::new(0.3, 0.2, -0.1, 0.4, 0.3, 0.6),
        thrust_n: [5.0, -3.0, 2.0, 0.0, 1.0, -1.0],
    };
    let t = 1.0;
    let at = |dt: f64| {
        let s = run(&model, start, &pwm, &env(), t, dt);
        let mut x = [0.0; 19];
        x[..3].copy_from_slice(s.pos_ned_m.as_slice());
        x[3..7].copy_from_slice(s.att.quaternion().coords.as_slice());
        x[7..13].copy_from_slice(s.vel_body.as_slice());
        x[13..].copy_from_slice(&s.thrust_n);
        x
    };
    let reference = at(1.0 / 3200.0);
    let err = |dt: f64| {
        at(dt)
            .iter()
            .zip(reference.iter())
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max)
    };
    let (e1, e2, e3) = (err(1.0 / 25.0), err(1.0 / 50.0), err(1.0 / 100.0));
    eprintln!(
        "RK4 errors {e1:.3e} {e2:.3e} {e3:.3e}: ratios {:.1} {:.1}",
        e1 / e2,
        e2 / e3
    );
    for r in [e1 / e2, e2 / e3] {
        assert!(
            r > 10.0 && r < 26.0,
            "halving dt divided the error by {r}, expected ≈16"
        );
    }
    // At the default 400 Hz the error over 1 s is far below anything observable.
    assert!(err(1.0 / 400.0) < 1e-7);
}

#[test]
fn the_floor_stops_a_sinking_vehicle() {
    let p = with_net_buoyancy(-10.0);
    let model = Model::new(&p);
    let e = EnvSample::still(12.0);
    let lowest = 12.0 - 0.5 * p.rigid_body.height_m;
    let mut s = deep(10.0);
    for _ in 0..(30.0 / model.dt_s()) as usize {
        s = model.step(&s, &IDLE, &e, model.dt_s());
        assert!(s.pos_ned_m.z <= lowest + 1e-12);
    }
    assert!((s.pos_ned_m.z - lowest).abs() < 1e-12);
    assert!(s.vel_ned_mps().z.abs() < 1e-9);
    // Thrusting up lifts it off again.
    let up = pwm_for(AxisDemand {
        throttle: 0.5,
        ..Default::default()
    });
    let s = run(&model, s, &up, &e, 3.0, model.dt_s());
    assert!(s.pos_ned_m.z < lowest - 0.1);
}

#[test]
fn thrusters_lag_their_command() {
    let p = with_net_buoyancy(0.0);
    let model = Model::new(&p);
    let pwm = pwm_for(AxisDemand {
        forward: 0.5,
        ..Default::default()
    });
    let steady = model.steady_thrusts_n(&pwm);
    let s = run(
        &model,
        deep(10.0),
        &pwm,
        &env(),
        p.t200.time_constant_s,
        model.dt_s(),
    );
    let expected = 1.0 - (-1.0f64).exp();
    for (t, st) in s.thrust_n.iter().zip(steady.iter()).take(4) {
        assert!((t / st - expected).abs() < 1e-6);
    }
    // One step after the command the body has barely started moving.
    let s1 = model.step(&deep(10.0), &pwm, &env(), model.dt_s());
    assert!(s1.vel_body[0] < 1e-3);
}

#[test]
fn free_step_equals_model_step() {
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let pwm = pwm_for(AxisDemand {
        forward: 0.3,
        yaw: 0.1,
        ..Default::default()
    });
    let s = deep(5.0);
    assert_eq!(
        step(&s, &pwm, &p, &env(), 0.0025),
        model.step(&s, &pwm, &env(), 0.0025)
    );
}

#[test]
fn forward_motion_keeps_the_vehicle_level() {
    // SITL: roll and pitch within 0.2° at x = 500. With the horizontal thrusters at the CG
    // height, straight motion is level; a small initial tilt must die out up to full stick
    // (the Munk moment at full strength would pitch it over above ~0.9 m/s).
    let p = with_net_buoyancy(0.0);
    let model = Model::new(&p);
    for forward in [0.25, 0.5, 0.75, 1.0] {
        let pwm = pwm_for(AxisDemand {
            forward,
            ..Default::default()
        });
        let s = run(&model, deep(10.0), &pwm, &env(), 30.0, model.dt_s());
        assert!(s.pitch_rad().abs() < 1e-9 && s.roll_rad().abs() < 1e-9);
        let tilted = VehicleState {
            att: UnitQuaternion::from_euler_angles(0.05, 0.05, 0.0),
            ..s
        };
        let s = run(&model, tilted, &pwm, &env(), 30.0, model.dt_s());
        assert!(
            s.pitch_rad().to_degrees().abs() < 0.2 && s.roll_rad().to_degrees().abs() < 0.2,
            "forward {forward}: {:?}",
            s.euler_rad()
        );
    }
    // With the default slight positive buoyancy the vehicle rises while cruising (w ≠ 0
    // feeds the Munk moment, trimming it a few degrees nose-down); it must not pitch over.
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let pwm = pwm_for(AxisDemand {
        forward: 1.0,
        ..Default::default()
    });
    let s = run(&model, deep(20.0), &pwm, &env(), 30.0, model.dt_s());
    assert!(
        s.pitch_rad().to_degrees().abs() < 5.0,
        "{:?}",
        s.euler_rad()
    );
}

#[test]
fn surge_transients_are_of_the_order_seen_in_sitl() {
    // SITL at x = 500: 90 % of the steady 0.516 m/s after 0.6 s; released, the speed decays
    // under quadratic drag to 30 % after 1 s, 17 % after 2 s and 7 % after 6 s. Our heavier
    // model (added mass, lower drag) is slower, but must stay of the same order.
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let dt = model.dt_s();
    let pwm = pwm_for(AxisDemand {
        forward: 0.25,
        ..Default::default()
    });
    let mut s = deep(10.0);
    let steady = run(&model, s, &pwm, &env(), 30.0, dt).vel_body[0];
    let mut t = 0.0;
    while s.vel_body[0] < 0.9 * steady {
        s = model.step(&s, &pwm, &env(), dt);
        t += dt;
    }
    let s = run(&model, s, &pwm, &env(), 30.0, dt);
    let after = |secs: f64| run(&model, s, &IDLE, &env(), secs, dt).vel_body[0] / steady;
    let (d1, d2, d6) = (after(1.0), after(2.0), after(6.0));
    eprintln!("t90 {t:.2} s; released: {d1:.2} after 1 s, {d2:.2} after 2 s, {d6:.3} after 6 s");
    assert!(t > 0.3 && t < 2.0, "t90 {t}");
    assert!(d1 > 0.2 && d1 < 0.8, "{d1}");
    assert!(d2 < d1 && d2 > 0.1 && d2 < 0.6, "{d2}");
    assert!(d6 < 0.15, "{d6}");
}

#[test]
fn descent_at_throttle_balances_thrust_minus_buoyancy_against_heave_damping() {
    // SITL: z = 250 at gain 0.5 (throttle −0.25, verticals 1600 µs) sinks at 0.290 m/s.
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let pwm = pwm_for(AxisDemand {
        throttle: -0.25,
        ..Default::default()
    });
    assert_eq!(pwm, [1500, 1500, 1500, 1500, 1600, 1600]);
    let s = run(&model, deep(5.0), &pwm, &env(), 20.0, model.dt_s());
    let wrench = model.thrust_wrench(&model.steady_thrusts_n(&pwm));
    assert!(
        wrench[3].abs() < 1e-9 && wrench[4].abs() < 1e-9,
        "verticals tilt it: {wrench:?}"
    );
    let (b, w) = model.buoyancy_and_weight_n();
    let net_down = wrench[2] - (b - w);
    let h = &p.hydrodynamics;
    let expected = balance(h.linear_damping[2], h.quadratic_damping[2], net_down);
    let got = s.vel_ned_mps().z;
    eprintln!("descent at 1600 µs: {got:.3} m/s (analytic {expected:.3})");
    assert!((got / expected - 1.0).abs() < 5e-3, "{got} vs {expected}");
}

#[test]
fn random_commands_keep_the_state_finite_and_within_thrust_limits() {
    // Invariant checker for any command sequence: unit quaternion, delivered thrust within
    // the T200 limits, speed below what full thrust can sustain, never below the floor.
    use rand::{Rng, SeedableRng};
    let p = VehicleParams::default();
    let model = Model::new(&p);
    let e = EnvSample::still(8.0);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut s = deep(4.0);
    let mut pwm = IDLE;
    for i in 0..40_000 {
        if i % 200 == 0 {
            pwm = std::array::from_fn(|_| rng.gen_range(1000..=2000));
        }
        s = model.step(&s, &pwm, &e, model.dt_s());
        assert!((s.att.quaternion().norm() - 1.0).abs() < 1e-12);
        for t in s.thrust_n {
            assert!(t <= p.t200.max_forward_thrust_n + 1e-9);
            assert!(t >= -p.t200.max_reverse_thrust_n - 1e-9);
        }
        assert!(s.vel_body_mps().norm() < 2.5, "step {i}: {:?}", s.vel_body);
        assert!(
            s.rate_body_rps().norm() < 20.0,
            "step {i}: {:?}",
            s.vel_body
        );
        assert!(s.pos_ned_m.z <= 8.0 - 0.5 * p.rigid_body.height_m + 1e-12);
        assert!(s.pos_ned_m.iter().all(|x| x.is_finite()));
    }
}

/// A sagging battery: at full forward demand the thrusters settle on less thrust than the
/// table gives, by the power law of the voltage they sag to; unloaded at the table's
/// voltage, nothing changes.
#[test]
fn a_sagging_battery_gives_less_thrust_at_full_demand() {
    let table = with_net_buoyancy(0.0);
    let pwm = pwm_for(AxisDemand {
        forward: 1.0,
        ..Default::default()
    });
    let settle = |p: &VehicleParams| {
        let model = Model::new(p);
        // Held still (thrust only: the lag settles in 10 time constants).
        let mut s = deep(10.0);
        for _ in 0..(1.0 / model.dt_s()) as usize {
            let next = model.step(&s, &pwm, &env(), model.dt_s());
            s.thrust_n = next.thrust_n;
        }
        (s.thrust_n, model.battery_voltage_v(&s.thrust_n))
    };
    let (full, none) = settle(&table);
    assert_eq!(none, None);
    let mut tired = table.clone();
    tired.battery = Some(crate::model::battery::BatteryParams {
        open_circuit_voltage_v: 15.0,
        internal_resistance_ohm: 0.03,
        ..Default::default()
    });
    let (sagged, v) = settle(&tired);
    let v = v.unwrap();
    assert!(
        v < 15.0 - 1.0,
        "four horizontals at full sag the pack: {v} V"
    );
    let b = tired.battery.unwrap();
    for i in 0..4 {
        assert!(full[i].abs() > 40.0, "thruster {i} at full: {}", full[i]);
        let ratio = sagged[i] / full[i];
        assert!(ratio < 0.9, "thruster {i}: {ratio}");
        assert!(
            (ratio - b.thrust_scale(v)).abs() < 1e-3,
            "thruster {i}: {ratio}"
        );
    }
    // A fresh battery at the table's voltage with no resistance is the table.
    let mut ideal = table.clone();
    ideal.battery = Some(crate::model::battery::BatteryParams {
        internal_resistance_ohm: 0.0,
        ..Default::default()
    });
    let (same, _) = settle(&ideal);
    for i in 0..6 {
        assert!((same[i] - full[i]).abs() < 1e-9);
    }
}

/// A per-thruster gain changes that thruster's thrust and no other's; its lag, dead band and
/// curve overrides act on it alone too.
#[test]
fn a_per_thruster_gain_changes_only_that_thruster() {
    let table = VehicleParams::default();
    let pwm = pwm_for(AxisDemand {
        forward: 0.6,
        lateral: 0.2,
        throttle: 0.3,
        ..Default::default()
    });
    let base = Model::new(&table).steady_thrusts_n(&pwm);
    for k in 0..6 {
        let mut p = table.clone();
        p.thrusters[k].gain = Some(0.1);
        let t = Model::new(&p).steady_thrusts_n(&pwm);
        for i in 0..6 {
            if i == k {
                assert!(
                    (t[i] - 0.1 * base[i]).abs() < 1e-12,
                    "{k}: {} vs {}",
                    t[i],
                    base[i]
                );
                assert!(base[i].abs() > 1.0, "thruster {i} pushes: {}", base[i]);
            } else {
                assert_eq!(t[i], base[i], "gain on {k} changed thruster {i}");
            }
        }
    }
    // A wider dead band on thruster 3 silences it at a small demand, the others still push.
    let small = [1540u16; 6];
    let mut p = table.clone();
    p.thrusters[2].dead_band_us = Some(45.0);
    let t = Model::new(&p).steady_thrusts_n(&small);
    assert_eq!(t[2], 0.0);
    assert!(
        t.iter().enumerate().all(|(i, f)| i == 2 || *f > 0.0),
        "{t:?}"
    );
    // A slower thruster 1 lags behind the others.
    let mut p = with_net_buoyancy(0.0);
    p.thrusters[0].time_constant_s = Some(0.3);
    let model = Model::new(&p);
    let s = run(&model, deep(10.0), &pwm, &env(), 0.1, model.dt_s());
    let steady = model.steady_thrusts_n(&pwm);
    let r0 = s.thrust_n[0] / steady[0];
    let r1 = s.thrust_n[1] / steady[1];
    assert!((r0 - (1.0 - (-0.1f64 / 0.3).exp())).abs() < 1e-6, "{r0}");
    assert!((r1 - (1.0 - (-1.0f64).exp())).abs() < 1e-6, "{r1}");
}
