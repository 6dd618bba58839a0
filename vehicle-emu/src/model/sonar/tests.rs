//! Sonar tests against the geometry: what a wall, a post or a low block returns, when, and
//! with the noise and dropouts the parameters say.

use super::*;
use crate::model::world::from_toml_str;
use nalgebra::UnitQuaternion;

fn world(text: &str) -> World {
    from_toml_str(text, "w.toml", "w").unwrap_or_else(|e| panic!("{e}"))
}

fn quiet() -> ScanningSonarParams {
    ScanningSonarParams {
        range_noise_std_m: 0.0,
        dropout_probability: 0.0,
        false_return_probability: 0.0,
        ..ScanningSonarParams::default()
    }
}

fn pose(n: f64, e: f64, depth: f64, yaw_deg: f64) -> SensorPose {
    let s = VehicleState::at_rest(Vector3::new(n, e, depth), yaw_deg.to_radians());
    SensorPose::of(&s, [0.0, 0.0, 0.0])
}

fn scene(w: &World) -> Scene<'_> {
    Scene {
        world: w,
        floor: w.floor_or(50.0),
        surface_z_m: 0.0,
    }
}

/// One full revolution from boot, returns the latest bins.
fn revolution(p: ScanningSonarParams, w: &World, pose: &SensorPose, seed: u64) -> [u16; BINS] {
    let mut s = ScanningSonar::new(p, seed, 0.0);
    s.advance(p.sweep_period_s() - 1e-9, pose, &scene(w));
    assert_eq!(s.pings(), 400, "one revolution is 400 pings of 0.9°");
    *s.latest()
}

#[test]
fn revolution_time_matches_the_ping360_at_1_and_50_m() {
    // 9–35 s for 1–50 m (the figures the overhead is derived from).
    for (range, want_s) in [(1.0, 9.0), (50.0, 35.0), (20.0, 19.07)] {
        let p = ScanningSonarParams {
            range_m: range,
            ..ScanningSonarParams::default()
        };
        let t = p.sweep_period_s();
        assert!((t - want_s).abs() < 0.15, "{range} m: {t} s");
        assert!(p.validate().is_ok());
    }
    assert!((ScanningSonarParams::default().step_deg() - 0.9).abs() < 1e-12);
}

#[test]
fn a_wall_ahead_and_one_to_the_right_land_in_their_bins() {
    // Wall across the north at 10 m, another along the east at 5 m.
    let w = world(
        "obstacles = [[[10, -30], [11, -30], [11, 30], [10, 30]], [[-30, 5], [9, 5], [9, 6], [-30, 6]]]",
    );
    let bins = revolution(quiet(), &w, &pose(0.0, 0.0, 2.0, 0.0), 1);
    let q_cm = 20.0 / 1200.0 * 100.0;
    assert!(
        (f64::from(bins[0]) - 1000.0).abs() <= q_cm + 1.0,
        "ahead: {}",
        bins[0]
    );
    assert!(
        (f64::from(bins[18]) - 500.0).abs() <= q_cm + 1.0,
        "right: {}",
        bins[18]
    );
    // Behind and to the left there is nothing within 20 m: max_distance + 1.
    assert_eq!(bins[36], 2001);
    assert_eq!(bins[54], 2001);
    // 45° to the right the nearer wall is the east one, and the bin (42.5°..47.5°) keeps
    // its nearest return: the last ping in it, at 46.8°, whose beam edge at 47.8° meets the
    // wall at 5/sin 47.8° = 6.75 m (7.07 m at the bin's centre).
    let want = 500.0 / 47.8f64.to_radians().sin();
    assert!(
        (f64::from(bins[9]) - want).abs() <= q_cm + 1.0,
        "{} vs {want}",
        bins[9]
    );
    // Every bin was swept.
    assert!(bins.iter().all(|&b| b != UNKNOWN_CM));
    // Turned to face east, the east wall is ahead and the north wall on the left.
    let bins = revolution(quiet(), &w, &pose(0.0, 0.0, 2.0, 90.0), 1);
    assert!(
        (f64::from(bins[0]) - 500.0).abs() <= q_cm + 1.0,
        "{}",
        bins[0]
    );
    assert!(
        (f64::from(bins[54]) - 1000.0).abs() <= q_cm + 1.0,
        "{}",
        bins[54]
    );
}

#[test]
fn the_beam_catches_a_post_thinner_than_the_step_far_out() {
    // A 0.3 m post 15 m ahead spans 1.1°: the 2° beam sees it on the passes through it.
    let w = world("obstacles = [[[15, -0.15], [15.3, -0.15], [15.3, 0.15], [15, 0.15]]]");
    let bins = revolution(quiet(), &w, &pose(0.0, 0.0, 2.0, 0.0), 2);
    assert!((f64::from(bins[0]) - 1500.0).abs() < 3.0, "{}", bins[0]);
    assert_eq!(bins[1], 2001);
    assert_eq!(bins[71], 2001);
}

#[test]
fn a_low_block_is_seen_only_once_the_vertical_beam_reaches_down_to_it() {
    // 1 m high on a 10 m floor (top at 9 m), 5 m ahead.
    let w = world(
        "obstacles = [{ ring = [[5, -2], [7, -2], [7, 2], [5, 2]], height_m = 1.0 }]\n\
         [floor]\nkind = \"flat\"\ndepth_m = 10.0\n",
    );
    let s = scene(&w);
    let v_half = 12.5f64.to_radians();
    // From 2 m depth the beam's lower edge reaches 9 m only 31.6 m out: beyond 20 m.
    assert_eq!(
        s.ray_m(Vector3::new(0.0, 0.0, 2.0), 0.0, v_half, 20.0),
        None
    );
    // From 8.5 m it reaches the top 2.26 m out, before the block: the face at 5 m.
    let r = s
        .ray_m(Vector3::new(0.0, 0.0, 8.5), 0.0, v_half, 20.0)
        .unwrap();
    assert!((r - 5.0).abs() < 1e-9, "{r}");
    // From 7 m it reaches the top 9.0 m out, inside the block (5..7 m): nothing.
    assert_eq!(
        s.ray_m(Vector3::new(0.0, 0.0, 7.0), 0.0, v_half, 20.0),
        None
    );
    // From 8 m the top is reached at 4.51 m: the face at 5 m is seen.
    assert!(
        s.ray_m(Vector3::new(0.0, 0.0, 8.0), 0.0, v_half, 20.0)
            .is_some()
    );
    // Beside it at 9.5 m (below its top) it is a wall.
    let r = s
        .ray_m(Vector3::new(0.0, 0.0, 9.5), 0.0, v_half, 20.0)
        .unwrap();
    assert!((r - 5.0).abs() < 1e-9);
}

#[test]
fn noise_dropouts_and_spurious_echoes_have_the_configured_rates() {
    let p = ScanningSonarParams {
        false_return_probability: 0.02,
        ..ScanningSonarParams::default()
    };
    let mut s = ScanningSonar::new(p, 7, 0.0);
    let (mut hits, mut misses, mut far, mut sum, mut sum2) = (0u32, 0u32, 0u32, 0.0, 0.0);
    let n = 100_000;
    for _ in 0..n {
        match s.measure(Some(10.0)) {
            None => misses += 1,
            Some(r) if (r - 10.0).abs() > 0.5 => far += 1,
            Some(r) => {
                hits += 1;
                sum += r - 10.0;
                sum2 += (r - 10.0) * (r - 10.0);
            }
        }
    }
    let std = (sum2 / f64::from(hits)).sqrt();
    // 5 cm of noise and 1.7 cm quantisation steps: sqrt(0.05² + q²/12).
    let q = 20.0 / 1200.0;
    let want = (0.05f64.powi(2) + q * q / 12.0).sqrt();
    assert!(
        (std - want).abs() < 0.002,
        "range noise {std} m, want {want}"
    );
    assert!((sum / f64::from(hits)).abs() < 0.001, "unbiased");
    let miss_rate = f64::from(misses) / f64::from(n);
    assert!(
        (miss_rate - 0.03 * 0.98).abs() < 0.003,
        "dropouts {miss_rate}"
    );
    // Spurious echoes land anywhere in 0.75..20 m; those within 0.5 m of the target pass
    // as hits.
    let far_rate = f64::from(far) / f64::from(n);
    assert!(
        (far_rate - 0.02 * (1.0 - 1.0 / 19.25)).abs() < 0.003,
        "spurious {far_rate}"
    );
    // No target: only spurious echoes.
    let none = (0..n).filter(|_| s.measure(None).is_some()).count();
    assert!((none as f64 / f64::from(n) - 0.02).abs() < 0.003);
    // Same seed, same pings; another seed differs.
    let w = world("obstacles = [[[10, -30], [11, -30], [11, 30], [10, 30]]]");
    let at = pose(0.0, 0.0, 2.0, 0.0);
    let run = |seed| {
        let mut s = ScanningSonar::new(p, seed, 0.0);
        s.advance(60.0, &at, &scene(&w));
        *s.latest()
    };
    assert_eq!(run(3), run(3));
    assert_ne!(run(3), run(4));
}

#[test]
fn a_bin_holds_the_nearest_return_of_its_latest_pass() {
    // A post 8 m ahead, 1° right of the bow, and a wall 12 m ahead: bin 0 (−2.5°..2.5°)
    // sees both on one pass and keeps the post.
    let w = world(
        "obstacles = [[[8, 0.1], [8.2, 0.1], [8.2, 0.2], [8, 0.2]], [[12, -30], [13, -30], [13, 30], [12, 30]]]",
    );
    // Bin 0's pass runs across the end of a revolution (357.3°..1.8°): finish it.
    let p = quiet();
    let mut s = ScanningSonar::new(p, 1, 0.0);
    let at = pose(0.0, 0.0, 2.0, 0.0);
    s.advance((400.0 + 2.5) * p.ping_period_s(), &at, &scene(&w));
    assert_eq!(s.pings(), 403, "a revolution and bin 0's last three pings");
    let bins = *s.latest();
    assert!((f64::from(bins[0]) - 800.0).abs() < 3.0, "{}", bins[0]);
    // Bin 2 (7.5°..12.5°) sees the wall at its nearest ray: between 6.5° (the first ping's
    // beam edge) and the bin's centre.
    let b2 = f64::from(bins[2]);
    let (lo, hi) = (
        1200.0 / 6.5f64.to_radians().cos(),
        1200.0 / 10f64.to_radians().cos(),
    );
    assert!(b2 > lo - 3.0 && b2 < hi, "{b2} not in {lo}..{hi}");
}

#[test]
fn each_message_carries_only_the_bins_swept_since_the_last() {
    let w = world("obstacles = [[[10, -30], [11, -30], [11, 30], [10, 30]]]");
    let mut s = ScanningSonar::new(quiet(), 1, 0.0);
    let at = pose(0.0, 0.0, 2.0, 0.0);
    assert!(
        s.swept_since(f64::NEG_INFINITY)
            .iter()
            .all(|&b| b == UNKNOWN_CM)
    );
    let mut last = 0.0;
    let mut seen = [false; BINS];
    let mut t = 0.0;
    while t < 19.1 {
        t += 0.5;
        s.advance(t, &at, &scene(&w));
        let msg = s.swept_since(last);
        last = t;
        let fresh: Vec<usize> = (0..BINS).filter(|&j| msg[j] != UNKNOWN_CM).collect();
        // 0.5 s of 47.7 ms pings is 10.5 pings of 0.9°: two or three 5° bins.
        assert!((1..=3).contains(&fresh.len()), "t {t}: {fresh:?}");
        for j in fresh {
            seen[j] = true;
        }
    }
    assert!(seen.iter().all(|&x| x), "a revolution sweeps every bin");
}

#[test]
fn a_sector_scan_sweeps_back_and_forth_ahead_only() {
    let p = ScanningSonarParams {
        sector_deg: 90.0,
        ..quiet()
    };
    let w = world("obstacles = [[[10, -30], [11, -30], [11, 30], [10, 30]]]");
    let mut s = ScanningSonar::new(p, 1, 0.0);
    let (mut lo, mut hi) = (0.0f64, 0.0f64);
    for k in 0..1000 {
        s.advance(
            k as f64 * p.ping_period_s(),
            &pose(0.0, 0.0, 2.0, 0.0),
            &scene(&w),
        );
        lo = lo.min(s.head_deg());
        hi = hi.max(s.head_deg());
    }
    assert!(
        (lo + 45.0).abs() < 1.0 && (hi - 45.0).abs() < 1.0,
        "{lo}..{hi}"
    );
    let bins = s.latest();
    for (j, &b) in bins.iter().enumerate() {
        let ahead = j <= 9 || j >= 63;
        assert_eq!(b != UNKNOWN_CM, ahead, "bin {j}: {b}");
    }
    // Half the sector's pings per pass: faster refresh than a full turn.
    assert!(p.sweep_period_s() < ScanningSonarParams::default().sweep_period_s() / 3.0);
}

#[test]
fn echosounder_reads_the_floor_and_what_stands_on_it() {
    let w = world(
        "obstacles = [{ ring = [[5, -2], [7, -2], [7, 2], [5, 2]], height_m = 3.0 }]\n\
         [floor]\nkind = \"flat\"\ndepth_m = 10.0\n",
    );
    let sc = scene(&w);
    let half = 12.5f64.to_radians();
    let level = Vector3::z();
    assert!((sc.down_m(Vector3::new(0.0, 0.0, 2.0), level, half).unwrap() - 8.0).abs() < 1e-12);
    // Rolled 20°: the cone's edge is 7.5° off the vertical.
    let rolled = UnitQuaternion::from_euler_angles(20f64.to_radians(), 0.0, 0.0) * Vector3::z();
    let r = sc
        .down_m(Vector3::new(0.0, 0.0, 2.0), rolled, half)
        .unwrap();
    assert!((r - 8.0 / 7.5f64.to_radians().cos()).abs() < 1e-9, "{r}");
    // Over the block (top at 7 m): 5 m.
    assert!((sc.down_m(Vector3::new(6.0, 0.0, 2.0), level, half).unwrap() - 5.0).abs() < 1e-12);
    // 1 m beside it the cone (1.11 m wide at 5 m down) still catches its edge.
    let r = sc.down_m(Vector3::new(4.0, 0.0, 2.0), level, half).unwrap();
    assert!((r - 5.0f64.hypot(1.0)).abs() < 1e-9, "{r}");
    // Readings: noisy, at 10 Hz, with dropouts.
    let p = EchosounderParams::default();
    let mut e = Echosounder::new(p, 5, 0.0);
    let at = pose(0.0, 0.0, 2.0, 0.0);
    let (mut n, mut none, mut sum2) = (0, 0, 0.0);
    let mut t = 0.0;
    while t < 200.0 {
        e.advance(t, &at, &sc);
        let r = e.last().unwrap();
        assert!((r.time_s - t).abs() < 1e-9);
        match r.distance_m {
            Some(d) => {
                sum2 += (d - 8.0) * (d - 8.0);
                assert_eq!(r.confidence_pct, 100);
            }
            None => none += 1,
        }
        n += 1;
        t += 0.1;
    }
    let std = (sum2 / f64::from(n - none)).sqrt();
    assert!((std - 0.02).abs() < 0.004, "{std}");
    let rate = f64::from(none) / f64::from(n);
    assert!((0.005..0.04).contains(&rate), "{rate}");
    // Out of range: no echo.
    let short = EchosounderParams {
        max_range_m: 5.0,
        dropout_probability: 0.0,
        ..p
    };
    let mut e = Echosounder::new(short, 5, 0.0);
    e.advance(0.0, &at, &sc);
    assert_eq!(e.last().unwrap().distance_m, None);
}

#[test]
fn bad_parameters_are_named() {
    let p = ScanningSonarParams {
        range_m: 0.0,
        ..ScanningSonarParams::default()
    };
    assert_eq!(p.validate().unwrap_err().0, "scanning_sonar.range_m");
    let p = ScanningSonarParams {
        dropout_probability: 1.5,
        ..ScanningSonarParams::default()
    };
    assert_eq!(
        p.validate().unwrap_err().0,
        "scanning_sonar.dropout_probability"
    );
    let p = EchosounderParams {
        rate_hz: 0.0,
        ..EchosounderParams::default()
    };
    assert_eq!(p.validate().unwrap_err().0, "echosounder.rate_hz");
}
