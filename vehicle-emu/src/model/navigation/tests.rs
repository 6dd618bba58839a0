//! Hand-checkable behaviour of the navigation model: rates from the range-mode table, no
//! report without bottom lock, dead-reckoning errors that grow as scale and rotation say, fixes
//! that bound them, `perfect` as the identity, and the error budget against a flown lawnmower.
//! Every run is seeded and deterministic.

use super::budget::{BudgetError, SurveyGeometry, error_budget};
use super::params::*;
use super::*;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use rand::{Rng, SeedableRng};

/// A truth moving steadily at `vel_ned` with heading `yaw_rad`, `altitude_m` above the floor.
fn truth(pos: Vector3<f64>, vel_ned: Vector3<f64>, yaw_rad: f64, altitude_m: f64) -> Truth {
    let att = UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_rad);
    Truth {
        pos_ned_m: pos,
        vel_ned_mps: vel_ned,
        accel_ned_mps2: Vector3::zeros(),
        vel_body_mps: att.inverse() * vel_ned,
        rate_body_rps: Vector3::zeros(),
        att,
        altitude_m,
    }
}

/// `t` with the acceleration that took the velocity from `prev_vel` to its own over `dt_s`.
fn accelerated(mut t: Truth, prev_vel: Vector3<f64>, dt_s: f64) -> Truth {
    t.accel_ned_mps2 = (t.vel_ned_mps - prev_vel) / dt_s;
    t
}

fn model(preset: Preset) -> EstimatedModel {
    EstimatedModel::preset(preset).expect("an estimated preset")
}

/// A model whose only error is what `f` sets (no noise, bias, drift or misalignment).
fn clean(f: impl FnOnce(&mut EstimatedModel)) -> NavigationModel {
    let mut m = model(Preset::DvlA50);
    m.dvl.velocity_noise_std_mps = 0.0;
    m.dvl.scale_factor_error = 0.0;
    m.dvl.misalignment_deg = 0.0;
    m.heading.bias_deg = 0.0;
    m.heading.drift_deg_per_min = 0.0;
    m.imu.accel_noise_mps2_per_rthz = 0.0;
    m.imu.accel_bias_mps2 = [0.0; 2];
    f(&mut m);
    NavigationModel::Estimated(m)
}

/// A kinematic path of straight segments flown at constant speed, heading along each.
struct Path {
    points: Vec<Vector2<f64>>,
    speed_mps: f64,
}

impl Path {
    /// A lawnmower: `legs` legs of `length_m` north and south, `spacing_m` apart to the east.
    fn lawnmower(legs: usize, length_m: f64, spacing_m: f64, speed_mps: f64) -> Path {
        let mut points = vec![Vector2::zeros()];
        for i in 0..legs {
            let e = i as f64 * spacing_m;
            let (from, to) = if i % 2 == 0 {
                (0.0, length_m)
            } else {
                (length_m, 0.0)
            };
            if i > 0 {
                points.push(Vector2::new(from, e));
            }
            points.push(Vector2::new(to, e));
        }
        Path { points, speed_mps }
    }

    fn duration_s(&self) -> f64 {
        self.points
            .windows(2)
            .map(|w| (w[1] - w[0]).norm())
            .sum::<f64>()
            / self.speed_mps
    }

    /// Position, NED velocity, heading and segment index at time `t_s` (at rest at the end).
    fn at(&self, t_s: f64) -> (Vector3<f64>, Vector3<f64>, f64, usize) {
        let mut left = t_s * self.speed_mps;
        for (i, w) in self.points.windows(2).enumerate() {
            let d = w[1] - w[0];
            let len = d.norm();
            let u = d / len;
            if left <= len {
                let p = w[0] + u * left;
                let v = u * self.speed_mps;
                return (
                    Vector3::new(p.x, p.y, 2.0),
                    Vector3::new(v.x, v.y, 0.0),
                    u.y.atan2(u.x),
                    i,
                );
            }
            left -= len;
        }
        let p = self.points.last().unwrap();
        let n = self.points.len() - 1;
        let d = self.points[n] - self.points[n - 1];
        (
            Vector3::new(p.x, p.y, 2.0),
            Vector3::zeros(),
            d.y.atan2(d.x),
            n,
        )
    }
}

/// Flies `path` with `model` at 2 m altitude in steps of `dt_s`; returns the largest
/// cross-track error on the north–south legs (east error; even segments) and the final
/// position error (estimate − truth).
fn fly(path: &Path, model: &NavigationModel, seed: u64, dt_s: f64) -> (f64, Vector2<f64>) {
    let (p, v, yaw, _) = path.at(0.0);
    let t0 = truth(p, v, yaw, 2.0);
    let mut nav = Navigation::new(model, seed, &t0);
    let steps = (path.duration_s() / dt_s).ceil() as usize;
    let mut max_cross = 0.0f64;
    let mut last = Vector2::zeros();
    let mut prev_vel = v;
    for k in 1..=steps {
        let (p, v, yaw, seg) = path.at(k as f64 * dt_s);
        let t = accelerated(truth(p, v, yaw, 2.0), prev_vel, dt_s);
        prev_vel = v;
        nav.step(&t, dt_s);
        let e = nav.estimate(&t);
        let err = Vector2::new(e.pos_ned_m.x - p.x, e.pos_ned_m.y - p.y);
        if seg % 2 == 0 {
            max_cross = max_cross.max(err.y.abs());
        }
        last = err;
    }
    (max_cross, last)
}

/// Holds the vehicle still at `altitude_m` for `secs` at 400 Hz; returns the counters.
fn hover(m: &NavigationModel, altitude_m: f64, secs: f64) -> NavCounters {
    let t = truth(
        Vector3::new(0.0, 0.0, 2.0),
        Vector3::zeros(),
        0.0,
        altitude_m,
    );
    let mut nav = Navigation::new(m, 1, &t);
    for _ in 0..(secs * 400.0).round() as usize {
        nav.step(&t, 0.0025);
    }
    nav.counters()
}

#[test]
fn an_accelerometer_at_rest_reads_minus_g_on_z() {
    let level = truth(Vector3::zeros(), Vector3::zeros(), 1.0, 2.0);
    let f = level.specific_force_body_mps2(9.81);
    assert!((f - Vector3::new(0.0, 0.0, -9.81)).norm() < 1e-12, "{f}");
    // Pitched 90° nose up the body x axis points up and reads +g.
    let mut up = level;
    up.att = UnitQuaternion::from_euler_angles(0.0, std::f64::consts::FRAC_PI_2, 0.0);
    let f = up.specific_force_body_mps2(9.81);
    assert!((f - Vector3::new(9.81, 0.0, 0.0)).norm() < 1e-9, "{f}");
    // Heading east the body y axis points south: accelerating north reads −1 m/s² on it.
    let mut fwd = truth(
        Vector3::zeros(),
        Vector3::zeros(),
        std::f64::consts::FRAC_PI_2,
        2.0,
    );
    fwd.accel_ned_mps2 = Vector3::new(1.0, 0.0, 0.0);
    let f = fwd.specific_force_body_mps2(9.81);
    assert!((f - Vector3::new(0.0, -1.0, -9.81)).norm() < 1e-9, "{f}");
}

#[test]
fn perfect_is_the_identity() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let t0 = truth(Vector3::zeros(), Vector3::zeros(), 0.0, 3.0);
    let mut nav = Navigation::new(&NavigationModel::Perfect, 9, &t0);
    assert!(nav.is_perfect());
    for _ in 0..1000 {
        let t = truth(
            Vector3::from_fn(|_, _| rng.gen_range(-50.0..50.0)),
            Vector3::from_fn(|_, _| rng.gen_range(-2.0..2.0)),
            rng.gen_range(-3.1..3.1),
            rng.gen_range(-10.0..100.0),
        );
        nav.step(&t, 0.0025);
        let e = nav.estimate(&t);
        assert_eq!(e, NavEstimate::of_truth(&t));
        assert_eq!(e.pos_ned_m, t.pos_ned_m);
        assert_eq!(e.vel_ned_mps, t.vel_ned_mps);
        assert_eq!(e.yaw_rad, t.att.euler_angles().2);
    }
    assert_eq!(nav.counters(), NavCounters::default());
}

#[test]
fn the_dvl_reports_at_its_range_modes_rate() {
    let m = NavigationModel::Estimated(model(Preset::DvlA50));
    // 2 m altitude: mode 1 (0.3–3.0 m), 10 Hz: 100 reports in 10 s.
    let c = hover(&m, 2.0, 10.0);
    assert_eq!(c.range_mode, Some(1));
    assert!((100..=101).contains(&c.dvl_reports), "{c:?}");
    for (alt, mode, per_10_s) in [(0.4, 0, 150), (5.0, 2, 55), (20.0, 3, 75), (40.0, 4, 30)] {
        let c = hover(&m, alt, 10.0);
        assert_eq!(c.range_mode, Some(mode), "at {alt} m");
        assert!(
            c.dvl_reports.abs_diff(per_10_s) <= 1,
            "{} reports at {alt} m, expected {per_10_s}",
            c.dvl_reports
        );
        assert_eq!(c.dvl_no_lock, 0);
    }
    // Locked to mode 2 ("=2"), 2 m is inside its band too: 5.5 Hz.
    let mut fixed = model(Preset::DvlA50);
    fixed.dvl.range_mode = "=2".parse().unwrap();
    let c = hover(&NavigationModel::Estimated(fixed), 2.0, 10.0);
    assert_eq!(
        (c.range_mode, c.dvl_reports.abs_diff(55) <= 1),
        (Some(2), true)
    );
    // Locked to mode 1, 5 m is outside its band: no lock.
    fixed.dvl.range_mode = "=1".parse().unwrap();
    let c = hover(&NavigationModel::Estimated(fixed), 5.0, 10.0);
    assert_eq!((c.dvl_reports, c.range_mode), (0, None));
}

#[test]
fn no_dvl_report_above_its_range_and_the_filter_holds_its_position_after_15_s() {
    let m = clean(|_| {});
    // 60 m above the floor: the A50 reaches 50 m.
    let start = truth(Vector3::zeros(), Vector3::zeros(), 0.0, 60.0);
    let mut nav = Navigation::new(&m, 1, &start);
    let dt = 0.0025;
    let mut aiding_at = Vec::new();
    for k in 1..=(30.0 / dt) as usize {
        let t_s = k as f64 * dt;
        // Moving north at 0.5 m/s from t = 0.
        let prev = if k == 1 {
            Vector3::zeros()
        } else {
            Vector3::new(0.5, 0.0, 0.0)
        };
        let t = accelerated(
            truth(
                Vector3::new(0.5 * t_s, 0.0, 2.0),
                Vector3::new(0.5, 0.0, 0.0),
                0.0,
                60.0,
            ),
            prev,
            dt,
        );
        nav.step(&t, dt);
        if k % 400 == 0 {
            aiding_at.push((t_s.round() as u32, nav.estimate(&t)));
        }
    }
    let c = nav.counters();
    assert_eq!(c.dvl_reports, 0);
    assert!(c.dvl_no_lock >= 290, "{c:?}");
    assert_eq!(c.range_mode, None);
    let at = |s: u32| aiding_at.iter().find(|(t, _)| *t == s).unwrap().1;
    assert_eq!(at(1).aiding, Aiding::Aided, "within EKF3's 1 s");
    assert_eq!(at(5).aiding, Aiding::DeadReckoning);
    assert_eq!(at(16).aiding, Aiding::Lost);
    // Lost: the position is held and the velocity is zero while the vehicle moves on.
    assert_eq!(at(20).pos_ned_m.x, at(29).pos_ned_m.x);
    assert_eq!(at(25).vel_ned_mps.x, 0.0);
    // The IMU saw the start (0 → 0.5 m/s in the first step), so the filter dead-reckoned
    // forward on it until it gave up.
    assert!(at(15).pos_ned_m.x > 5.0, "{}", at(15).pos_ned_m.x);
}

#[test]
fn no_report_beyond_the_dvls_maximum_velocity() {
    let m = clean(|_| {});
    let t = truth(Vector3::zeros(), Vector3::new(4.0, 0.0, 0.0), 0.0, 2.0);
    let mut nav = Navigation::new(&m, 1, &t);
    for _ in 0..4000 {
        nav.step(&t, 0.0025);
    }
    let c = nav.counters();
    assert_eq!(c.dvl_reports, 0);
    assert!((100..=101).contains(&c.dvl_invalid), "{c:?}");
}

#[test]
fn dead_reckoning_error_grows_with_the_scale_error() {
    // 200 s north at 0.5 m/s: 100 m. A scale error e puts the estimate e·100 m ahead.
    let path = Path {
        points: vec![Vector2::zeros(), Vector2::new(100.0, 0.0)],
        speed_mps: 0.5,
    };
    for (e, want) in [(0.0, 0.0), (0.01, 1.0), (0.02, 2.0), (-0.01, -1.0)] {
        let m = clean(|m| m.dvl.scale_factor_error = e);
        let (cross, last) = fly(&path, &m, 1, 0.01);
        assert!(
            (last.x - want).abs() < 0.03,
            "scale {e}: along-track {} m",
            last.x
        );
        assert!(
            cross < 1e-6,
            "no cross-track error from scale alone: {cross}"
        );
    }
}

#[test]
fn mounting_yaw_and_compass_bias_rotate_the_track() {
    let path = Path {
        points: vec![Vector2::zeros(), Vector2::new(100.0, 0.0)],
        speed_mps: 0.5,
    };
    let sin1 = 1f64.to_radians().sin() * 100.0;
    // The DVL yawed 1° clockwise reports the northward track 1° anticlockwise: west.
    let (_, last) = fly(&path, &clean(|m| m.dvl.misalignment_deg = 1.0), 1, 0.01);
    assert!((last.y + sin1).abs() < 0.03, "{last}");
    // A heading 1° too far clockwise rotates the same report east.
    let (_, last) = fly(&path, &clean(|m| m.heading.bias_deg = 1.0), 1, 0.01);
    assert!((last.y - sin1).abs() < 0.03, "{last}");
    // Both: they cancel.
    let both = clean(|m| {
        m.heading.bias_deg = 1.0;
        m.dvl.misalignment_deg = 1.0
    });
    let (_, last) = fly(&path, &both, 1, 0.01);
    assert!(last.norm() < 0.03, "{last}");
}

#[test]
fn heading_error_is_the_bias_plus_the_drift_the_compass_allows() {
    let t = truth(Vector3::zeros(), Vector3::zeros(), 3.1, 2.0);
    let run = |tau: f64, secs: f64| {
        let m = clean(|m| {
            m.heading.bias_deg = 1.0;
            m.heading.drift_deg_per_min = 0.2;
            m.heading.compass_time_constant_s = tau;
        });
        let mut nav = Navigation::new(&m, 1, &t);
        for _ in 0..(secs / 0.01) as usize {
            nav.step(&t, 0.01);
        }
        nav.estimate(&t)
    };
    // With the compass (τ = 60 s): 1° + 0.2°/min · 1 min after many τ.
    let e = run(60.0, 900.0);
    assert!(
        (e.heading_error_rad.to_degrees() - 1.2).abs() < 1e-6,
        "{}",
        e.heading_error_rad.to_degrees()
    );
    // Without: the drift integrates, 0.2°/min for 10 min = 2°.
    let e = run(0.0, 600.0);
    assert!((e.heading_error_rad.to_degrees() - 3.0).abs() < 1e-6);
    // ATTITUDE's yaw is the truth plus the error, wrapped: 3.1 rad + 3° is past π.
    let want = 3.1 + 3f64.to_radians() - std::f64::consts::TAU;
    assert!((e.yaw_rad - want).abs() < 1e-6, "{}", e.yaw_rad);
    assert!(e.yaw_rad > -std::f64::consts::PI && e.yaw_rad <= std::f64::consts::PI);
}

#[test]
fn fixes_bound_the_error_that_dead_reckoning_lets_grow() {
    // 20 legs of 40 m, 2 m apart, at 0.5 m/s: about 1700 s, out to 40 m from the start.
    let path = Path::lawnmower(20, 40.0, 2.0, 0.5);
    let mut dr = model(Preset::DvlA50);
    dr.heading.bias_deg = 2.0;
    let mut fixed = dr;
    fixed.fixes = FixParams::UGPS;
    let (cross_dr, last_dr) = fly(&path, &NavigationModel::Estimated(dr), 3, 0.01);
    let (cross_fix, last_fix) = fly(&path, &NavigationModel::Estimated(fixed), 3, 0.01);
    // Dead reckoning: a 2.5° rotation (2° bias, 0.5° mount, drift) about the start, out to 40 m.
    assert!(cross_dr > 1.2, "dead reckoning {cross_dr} m");
    assert!(last_dr.norm() > 1.2, "{last_dr}");
    // With a 1 Hz, 0.5 m fix the error stays under a metre and well below dead reckoning.
    assert!(cross_fix < 1.0, "with fixes {cross_fix} m");
    assert!(cross_fix < 0.6 * cross_dr, "{cross_fix} vs {cross_dr}");
    assert!(last_fix.norm() < 1.0, "{last_fix}");
}

#[test]
fn the_estimate_is_deterministic_per_seed() {
    let path = Path::lawnmower(2, 20.0, 2.0, 0.5);
    let m = NavigationModel::Estimated(model(Preset::DvlA50Ugps));
    let a = fly(&path, &m, 11, 0.0025);
    assert_eq!(a, fly(&path, &m, 11, 0.0025));
    assert_ne!(a, fly(&path, &m, 12, 0.0025));
}

#[test]
fn the_error_budget_bounds_a_flown_lawnmower_and_is_not_vacuous() {
    let path = Path::lawnmower(16, 30.0, 2.0, 0.5);
    let extent_m = path.points.iter().map(|p| p.norm()).fold(0.0, f64::max);
    let g = SurveyGeometry {
        extent_m,
        speed_mps: 0.5,
        duration_s: path.duration_s(),
        altitude_m: 2.0,
    };
    for preset in [Preset::DvlA50, Preset::DvlA50Ugps] {
        let m = NavigationModel::Estimated(model(preset));
        let b = error_budget(&m, &g).unwrap();
        assert_eq!(b.dvl_rate_hz, 10.0);
        assert_eq!(
            b.fix_time_constant_s.is_some(),
            preset == Preset::DvlA50Ugps
        );
        for seed in 1..=3 {
            let (cross, _) = fly(&path, &m, seed, 0.01);
            assert!(
                cross <= b.cross_track_m,
                "{preset} seed {seed}: {cross} m > budget {b:?}"
            );
            assert!(
                b.cross_track_m <= 4.0 * cross + 0.2,
                "{preset}: budget {b:?} vs {cross} m flown"
            );
        }
    }
    assert_eq!(
        error_budget(&NavigationModel::Perfect, &g)
            .unwrap()
            .cross_track_m,
        0.0
    );
    let far = SurveyGeometry {
        altitude_m: 60.0,
        ..g
    };
    assert!(matches!(
        error_budget(&NavigationModel::Estimated(model(Preset::DvlA50)), &far),
        Err(BudgetError::NoBottomLock { .. })
    ));
}

#[test]
fn presets_resolve_and_their_values_lie_in_their_documented_ranges() {
    assert_eq!(
        NavigationSection::default().resolve(),
        Ok(NavigationModel::Perfect)
    );
    assert_eq!(NavigationRanges::of(Preset::Perfect), None);
    for preset in [Preset::DvlA50, Preset::DvlA50Ugps] {
        let s = NavigationSection {
            preset,
            ..Default::default()
        };
        let NavigationModel::Estimated(m) = s.resolve().unwrap() else {
            panic!("{preset} is estimated")
        };
        assert_eq!(m.fixes.enabled, preset == Preset::DvlA50Ugps);
        let r = NavigationRanges::of(preset).unwrap();
        assert!(r.contains(&m), "{preset}: {m:?} outside {r:?}");
        assert_eq!(r.fix_rate_hz.is_some(), m.fixes.enabled);
        // Samples stay in the ranges, are seeded, and vary.
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let a: Vec<_> = (0..200).map(|_| r.sample(&m, &mut rng)).collect();
        assert!(a.iter().all(|s| r.contains(s) && s.validate().is_ok()));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        assert_eq!(a[0], r.sample(&m, &mut rng));
        assert!(a.iter().any(|s| s.dvl.scale_factor_error < 0.0));
        assert!(a.iter().any(|s| s.dvl.scale_factor_error > 0.0));
        assert!(a.iter().all(|s| s.heading.drift_deg_per_min.abs() >= 0.1));
    }
}

#[test]
fn overrides_replace_the_presets_values() {
    let s: NavigationSection = toml::from_str(
        "preset = \"dvl-a50\"\n[dvl]\nscale_factor_error = -0.002\nrange_mode = \"0<=2\"\n\
         [fixes]\nenabled = true\nnoise_std_m = 1.5\n[filter]\nfix_noise_floor_m = 100.0\n",
    )
    .unwrap();
    let NavigationModel::Estimated(m) = s.resolve().unwrap() else {
        panic!()
    };
    assert_eq!(m.dvl.scale_factor_error, -0.002);
    assert_eq!(m.dvl.range_mode, RangeSpec::Modes { first: 0, last: 2 });
    assert_eq!(m.dvl.max_altitude_m, 50.0, "the rest from the preset");
    assert!(m.fixes.enabled);
    assert_eq!((m.fixes.noise_std_m, m.fixes.rate_hz), (1.5, 1.0));
    assert_eq!(m.filter.fix_noise_floor_m, 100.0);
    assert_eq!(m.filter.accel_process_noise_mps2, 0.35);
}

#[test]
fn bad_navigation_input_names_the_key() {
    let s: NavigationSection = toml::from_str("[dvl]\nscale_factor_error = 0.01\n").unwrap();
    let (key, why) = s.resolve().unwrap_err();
    assert_eq!(key, "navigation.dvl.scale_factor_error");
    assert!(why.contains("perfect"), "{why}");
    let s: NavigationSection =
        toml::from_str("preset = \"dvl-a50\"\n[dvl]\nmax_velocity_mps = -1.0\n").unwrap();
    assert_eq!(
        s.resolve().unwrap_err().0,
        "navigation.dvl.max_velocity_mps"
    );
    let s: NavigationSection =
        toml::from_str("preset = \"dvl-a50\"\n[heading]\ncompass_time_constant_s = -5\n").unwrap();
    assert_eq!(
        s.resolve().unwrap_err().0,
        "navigation.heading.compass_time_constant_s"
    );
    let e = toml::from_str::<NavigationSection>("preset = \"dvl-a50\"\n[dvl]\nscale = 0.01\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("scale"), "{e}");
    let e = toml::from_str::<NavigationSection>("preset = \"usbl\"\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("usbl") && e.contains("dvl-a50+ugps"), "{e}");
    let e =
        toml::from_str::<NavigationSection>("preset = \"dvl-a50\"\n[dvl]\nrange_mode = \"wt\"\n")
            .unwrap_err()
            .to_string();
    assert!(e.contains("water tracking"), "{e}");
}

#[test]
fn range_specifiers_parse_as_water_linked_writes_them() {
    assert_eq!("auto".parse(), Ok(RangeSpec::Auto));
    assert_eq!("=3".parse(), Ok(RangeSpec::Modes { first: 3, last: 3 }));
    assert_eq!("1<=4".parse(), Ok(RangeSpec::Modes { first: 1, last: 4 }));
    for bad in ["", "=5", "3<=1", "2", "wt", "a<=b", "=-1"] {
        assert!(bad.parse::<RangeSpec>().is_err(), "{bad:?}");
    }
    for s in [
        RangeSpec::Auto,
        RangeSpec::Modes { first: 2, last: 2 },
        RangeSpec::Modes { first: 0, last: 3 },
    ] {
        assert_eq!(s.to_string().parse(), Ok(s));
    }
}

#[test]
fn the_output_predictor_spreads_a_correction_over_ekf3s_time_constant() {
    // The filter's state steps 0.3 m north while the vehicle is still: the output follows as a
    // first-order lag of 0.25 s (EK3_TAU_OUTPUT) with a small integral, never as a step.
    let tau = FilterParams::EKF3.output_time_constant_s;
    let dt = 0.0025;
    let mut out = OutputPredictor::new(Vector2::zeros(), Vector2::zeros());
    let target = Vector2::new(0.3, 0.0);
    let mut t = 0.0;
    let mut at_50ms = None;
    let mut peak: f64 = 0.0;
    while t < 3.0 - 1e-9 {
        out.step(Vector2::zeros(), dt, target, Vector2::zeros(), tau);
        t += dt;
        if at_50ms.is_none() && t >= 0.05 - 1e-9 {
            at_50ms = Some(out.pos_m.x);
        }
        peak = peak.max(out.pos_m.x);
    }
    let first = at_50ms.unwrap();
    let lag = 0.3 * (1.0 - (-0.05f64 / tau).exp());
    assert!(
        first < 1.2 * lag && first > 0.8 * lag,
        "{first} after 50 ms vs {lag}"
    );
    // The integral leaves a small overshoot that decays with the PI's slow pole (≈ 2.2 s).
    assert!(
        (out.pos_m.x - 0.3).abs() < 0.015,
        "{} after 3 s",
        out.pos_m.x
    );
    assert!(peak < 0.33, "overshoot to {peak}");
    // It integrates the IMU between corrections: steady motion is reported unchanged.
    let mut moving = OutputPredictor::new(Vector2::zeros(), Vector2::new(0.5, 0.0));
    for i in 1..=400 {
        let p = Vector2::new(0.5 * i as f64 * dt, 0.0);
        moving.step(Vector2::zeros(), dt, p, Vector2::new(0.5, 0.0), tau);
    }
    assert!((moving.pos_m.x - 0.5).abs() < 1e-9, "{}", moving.pos_m);
}

#[test]
fn with_fixes_the_reported_position_moves_with_the_reported_velocity() {
    // dvl-a50+ugps, 1 Hz fixes: the reported position's change over a 50 ms sample differs
    // from the reported velocity's integral by a fraction of a fix's correction, and no fix of
    // a steady flight is rejected by the gate.
    let m = NavigationModel::Estimated(model(Preset::DvlA50Ugps));
    let dt = 0.0025;
    let vel = Vector3::new(0.5, 0.0, 0.0);
    let t0 = truth(Vector3::zeros(), vel, 0.0, 2.0);
    let mut nav = Navigation::new(&m, 5, &t0);
    let (mut last_p, mut last_v) = (Vector2::zeros(), Vector2::new(0.5, 0.0));
    let (mut last_kf, mut worst_kf) = (nav.estimator.as_ref().unwrap().kf, 0.0f64);
    let mut worst: f64 = 0.0;
    for i in 1..=(120.0 / dt) as usize {
        let t = truth(vel * (i as f64 * dt), vel, 0.0, 2.0);
        nav.step(&t, dt);
        if i % 20 == 0 {
            let e = nav.estimate(&t);
            let (p, v) = (e.pos_ned_m.xy(), e.vel_ned_mps.xy());
            let step = (p - last_p - (v + last_v) * 0.025).norm();
            let kf = nav.estimator.as_ref().unwrap().kf;
            let kf_step = (kf.pos() - last_kf.pos() - (kf.vel() + last_kf.vel()) * 0.025).norm();
            if i > 20 * 20 {
                worst = worst.max(step);
                worst_kf = worst_kf.max(kf_step);
            }
            (last_p, last_v, last_kf) = (p, v, kf);
        }
    }
    let c = nav.counters();
    assert!(c.fixes >= 115 && c.fixes_rejected == 0, "{c:?}");
    // A fix steps the filter's state by up to a few decimetres; over 50 ms the output passes
    // about 1 − e^(−0.2) ≈ 18 % of such a step, plus what the velocity it corrects adds.
    assert!(worst_kf > 0.1, "the filter's largest step {worst_kf} m");
    assert!(
        worst < 0.5 * worst_kf,
        "largest inconsistency over 50 ms {worst} m against the filter's {worst_kf} m"
    );
}

#[test]
fn the_dvl_ranges_the_world_files_floor_not_the_vehicle_files() {
    use crate::model::physics::VehicleState;
    use crate::model::world::{Floor, World};
    let m = NavigationModel::Estimated(model(Preset::DvlA50));
    let at_2_m = VehicleState::at_rest(Vector3::new(3.0, -4.0, 2.0), 0.0);
    // The vehicle file's floor at 50 m; a world file's `[floor]` at 4 m, at 70 m, or none.
    let hover_over = |world: Option<Floor>| {
        let floor = World::empty(world).floor_or(50.0);
        let t = Truth::over(&at_2_m, Vector3::zeros(), &floor);
        let mut nav = Navigation::new(&m, 1, &t);
        for _ in 0..4000 {
            nav.step(&t, 0.0025);
        }
        (t.altitude_m, nav.counters())
    };
    // 2 m above a 4 m world floor: mode 1, 10 Hz.
    let (alt, c) = hover_over(Some(Floor::Flat { depth_m: 4.0 }));
    assert_eq!(alt, 2.0);
    assert_eq!(c.range_mode, Some(1));
    assert!((100..=101).contains(&c.dvl_reports), "{c:?}");
    // Without a world, the vehicle file's 50 m: 48 m up, mode 4 at 2–4 Hz.
    let (alt, c) = hover_over(None);
    assert_eq!(alt, 48.0);
    assert_eq!(c.range_mode, Some(4));
    assert!(c.dvl_reports.abs_diff(30) <= 1, "{c:?}");
    // A world floor at 70 m is beyond the A50's 50 m: no bottom lock, no report.
    let (alt, c) = hover_over(Some(Floor::Flat { depth_m: 70.0 }));
    assert_eq!(alt, 68.0);
    assert_eq!((c.dvl_reports, c.range_mode), (0, None));
    assert!(c.dvl_no_lock > 0);
}

#[test]
fn the_emulator_takes_the_dvls_altitude_from_the_world_floor() {
    use crate::model::params::VehicleParams;
    use crate::model::world::{Floor, World};
    use crate::sim::{Sim, SimConfig};
    let mut vehicle = VehicleParams::default();
    vehicle.navigation.preset = Preset::DvlA50;
    vehicle.environment.floor_depth_m = 50.0;
    let sim = |world: Option<World>| {
        let cfg = SimConfig {
            world,
            ..SimConfig::default()
        };
        Sim::new(cfg, vehicle.clone())
    };
    let plain = sim(None);
    let z = plain.truth().pos_ned_m.z;
    assert_eq!(plain.truth().altitude_m, 50.0 - z);
    let shallow = sim(Some(World::empty(Some(Floor::Flat { depth_m: 4.0 }))));
    assert_eq!(shallow.truth().altitude_m, 4.0 - z);
}
