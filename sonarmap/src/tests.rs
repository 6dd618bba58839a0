//! The map against synthetic scans: a box seen from two places becomes one polygon that
//! holds it; noise, dropouts and spurious echoes make no obstacle of their own; water seen
//! through is not claimed; the navigation's uncertainty shows in the clearance.
//!
//! The scans are made here as a Ping360 through an OBSTACLE_DISTANCE bridge would make
//! them (each 5° bin the nearest echo of its 0.9° pings, each ping a 2° beam), with seeded
//! noise, and go through the same decoder as a vehicle's messages.

use crate::decode::{Pose, obstacle_distance};
use crate::{MapParams, ObstacleMap};
use mavlink::dialects::ardupilotmega::{MavDistanceSensor, MavFrame, OBSTACLE_DISTANCE_DATA};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

const MAX_M: f64 = 20.0;

/// Convex polygon, counter-clockwise in (north, east).
type Poly = Vec<[f64; 2]>;

fn rect(n0: f64, e0: f64, n1: f64, e1: f64) -> Poly {
    vec![[n0, e0], [n1, e0], [n1, e1], [n0, e1]]
}

/// Nearest intersection of a ray with any polygon's edges, m.
fn cast(polys: &[Poly], o: [f64; 2], bearing: f64) -> Option<f64> {
    let d = [bearing.cos(), bearing.sin()];
    let mut best: Option<f64> = None;
    for poly in polys {
        for i in 0..poly.len() {
            let (a, b) = (poly[i], poly[(i + 1) % poly.len()]);
            let e = [b[0] - a[0], b[1] - a[1]];
            let den = d[0] * e[1] - d[1] * e[0];
            if den.abs() < 1e-12 {
                continue;
            }
            let w = [a[0] - o[0], a[1] - o[1]];
            let t = (w[0] * e[1] - w[1] * e[0]) / den;
            let u = (w[0] * d[1] - w[1] * d[0]) / den;
            if t > 0.0 && (0.0..=1.0).contains(&u) && best.is_none_or(|x| t < x) {
                best = Some(t);
            }
        }
    }
    best.filter(|&t| t <= MAX_M)
}

struct Noise {
    rng: ChaCha8Rng,
    sigma_m: f64,
    dropout: f64,
    spurious: f64,
}

impl Noise {
    fn new(seed: u64, sigma_m: f64, dropout: f64, spurious: f64) -> Self {
        Noise {
            rng: ChaCha8Rng::seed_from_u64(seed),
            sigma_m,
            dropout,
            spurious,
        }
    }
}

/// One full revolution as an OBSTACLE_DISTANCE, from a vehicle at `at` heading `yaw_deg`.
#[allow(clippy::needless_update)]
fn scan(polys: &[Poly], at: [f64; 2], yaw_deg: f64, noise: &mut Noise) -> OBSTACLE_DISTANCE_DATA {
    let mut distances = [u16::MAX; 72];
    let normal = Normal::new(0.0, noise.sigma_m.max(1e-12)).unwrap();
    for (j, d) in distances.iter_mut().enumerate() {
        let mut bin: Option<f64> = None;
        let mut any_ping = false;
        for k in 0..6 {
            let head = j as f64 * 5.0 - 2.25 + 0.9 * k as f64;
            if head >= j as f64 * 5.0 + 2.5 {
                break;
            }
            any_ping = true;
            let bearing = (yaw_deg + head).to_radians();
            let truth = [-1.0f64, 0.0, 1.0]
                .iter()
                .filter_map(|&off| cast(polys, at, bearing + off.to_radians()))
                .reduce(f64::min);
            let r: Option<f64> = if noise.rng.r#gen::<f64>() < noise.spurious {
                Some(0.75 + noise.rng.r#gen::<f64>() * (MAX_M - 0.75))
            } else if noise.rng.r#gen::<f64>() < noise.dropout {
                None
            } else {
                truth.map(|t| t + normal.sample(&mut noise.rng))
            };
            if let Some(r) = r {
                bin = Some(bin.map_or(r, |b: f64| b.min(r)));
            }
        }
        if any_ping {
            *d = match bin {
                Some(r) => (r.clamp(0.75, MAX_M) * 100.0).round() as u16,
                None => 2001,
            };
        }
    }
    OBSTACLE_DISTANCE_DATA {
        time_usec: 0,
        distances,
        min_distance: 75,
        max_distance: 2000,
        sensor_type: MavDistanceSensor::MAV_DISTANCE_SENSOR_ULTRASOUND,
        increment: 5,
        increment_f: 5.0,
        angle_offset: 0.0,
        frame: MavFrame::MAV_FRAME_BODY_FRD,
        ..Default::default()
    }
}

fn pose(at: [f64; 2], yaw_deg: f64, sigma_m: f64) -> Pose {
    Pose {
        north_m: at[0],
        east_m: at[1],
        depth_m: 2.0,
        yaw_rad: yaw_deg.to_radians(),
        pos_sigma_m: sigma_m,
        yaw_sigma_rad: 0.5f64.to_radians(),
    }
}

/// Flies past `polys` along `track` (points, heading `yaw_deg`), one revolution at each.
fn survey(
    map: &mut ObstacleMap,
    polys: &[Poly],
    track: &[[f64; 2]],
    yaw_deg: f64,
    noise: &mut Noise,
    sigma_m: f64,
) {
    for &at in track {
        let m = scan(polys, at, yaw_deg, noise);
        let s = obstacle_distance(&m, &pose(at, yaw_deg, sigma_m), [0.0; 3]).unwrap();
        map.integrate(&s);
    }
}

fn line(from: [f64; 2], to: [f64; 2], n: usize) -> Vec<[f64; 2]> {
    (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1).max(1) as f64;
            [
                from[0] + t * (to[0] - from[0]),
                from[1] + t * (to[1] - from[1]),
            ]
        })
        .collect()
}

fn ring_area(r: &[[f64; 2]]) -> f64 {
    let n = r.len();
    (0..n)
        .map(|i| r[i][0] * r[(i + 1) % n][1] - r[(i + 1) % n][0] * r[i][1])
        .sum::<f64>()
        .abs()
        / 2.0
}

fn noisy(seed: u64) -> Noise {
    // The emulator's Ping360 defaults: 5 cm, 3 % dropouts, 0.5 % spurious echoes.
    Noise::new(seed, 0.05, 0.03, 0.005)
}

#[test]
fn a_box_seen_from_two_places_is_one_polygon_that_holds_it() {
    let block = rect(20.0, 0.0, 22.0, 2.0);
    let polys = vec![block.clone()];
    let mut map = ObstacleMap::new(MapParams::default());
    let mut noise = noisy(1);
    // Heading north towards it from the south, then south of it off to the east side.
    survey(
        &mut map,
        &polys,
        &line([6.0, -3.0], [14.0, -3.0], 9),
        0.0,
        &mut noise,
        0.1,
    );
    survey(
        &mut map,
        &polys,
        &line([26.0, 8.0], [16.0, 8.0], 11),
        180.0,
        &mut noise,
        0.1,
    );
    let obs = map.obstacles();
    assert_eq!(obs.len(), 1, "one obstacle: {obs:?}");
    let o = &obs[0];
    for c in &block {
        assert!(o.contains(*c, 1e-9), "corner {c:?} outside {:?}", o.ring);
    }
    // Not absurdly large: the 4 m² box within at most 10 m² before growing.
    let a = ring_area(&o.ring);
    assert!((4.0..10.0).contains(&a), "area {a} m²: {:?}", o.ring);
    assert!((o.clearance_m - (0.283 + 2.0 * 0.1)).abs() < 1e-9);
    let g = o.grown(16);
    assert!(ring_area(&g) > a);
}

#[test]
fn seen_from_one_side_it_is_assumed_about_as_deep_as_wide() {
    let block = rect(20.0, -1.0, 22.0, 1.0);
    let polys = vec![block.clone()];
    let mut map = ObstacleMap::new(MapParams::default());
    survey(
        &mut map,
        &polys,
        &line([5.0, 0.0], [12.0, 0.0], 8),
        0.0,
        &mut noisy(2),
        0.1,
    );
    let obs = map.obstacles();
    assert_eq!(obs.len(), 1, "{obs:?}");
    // Only the south face (x = 20) was seen; the far corners at x = 22 are held anyway.
    for c in &block {
        assert!(
            obs[0].contains(*c, obs[0].clearance_m),
            "{c:?} outside {:?}",
            obs[0].ring
        );
    }
}

#[test]
fn water_seen_through_is_not_claimed_behind_a_thin_wall() {
    // A 0.3 m thick, 3 m wide wall.
    let wall = rect(20.0, -1.5, 20.3, 1.5);
    let polys = vec![wall.clone()];
    let depth = |o: &crate::MapObstacle| {
        let (lo, hi) = o
            .ring
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p[0]), hi.max(p[0]))
            });
        hi - lo
    };
    // Seen from the south only: assumed as deep as it is wide (3 m).
    let mut map = ObstacleMap::new(MapParams::default());
    let mut noise = noisy(3);
    survey(
        &mut map,
        &polys,
        &line([8.0, -4.0], [14.0, -4.0], 7),
        0.0,
        &mut noise,
        0.05,
    );
    let obs = map.obstacles();
    assert_eq!(obs.len(), 1, "{obs:?}");
    assert!(
        depth(&obs[0]) > 3.0,
        "one side seen: {} m deep",
        depth(&obs[0])
    );
    // Then from the north as well: the water behind it is seen free and no longer claimed.
    // What is left is the wall and the smear of 5° bins met at an angle (an echo is placed
    // anywhere across its bin: ±0.3 m here).
    survey(
        &mut map,
        &polys,
        &line([32.0, 4.0], [26.0, 4.0], 7),
        180.0,
        &mut noise,
        0.05,
    );
    let obs = map.obstacles();
    assert_eq!(obs.len(), 1, "{obs:?}");
    let o = &obs[0];
    for c in &wall {
        assert!(o.contains(*c, 1e-9), "{c:?} outside {:?}", o.ring);
    }
    assert!(
        depth(o) < 2.0,
        "both sides seen: {} m deep: {:?}",
        depth(o),
        o.ring
    );
}

#[test]
fn noise_dropouts_and_spurious_echoes_make_no_obstacle() {
    // Open water, a long run with ten times the spurious echoes of the default.
    let mut map = ObstacleMap::new(MapParams::default());
    let mut noise = Noise::new(4, 0.05, 0.05, 0.05);
    let track: Vec<[f64; 2]> = line([0.0, 0.0], [60.0, 0.0], 61);
    survey(&mut map, &[], &track, 0.0, &mut noise, 0.1);
    assert!(map.obstacles().is_empty(), "{:?}", map.obstacles());
    // With one real obstacle: exactly one.
    let mut map = ObstacleMap::new(MapParams::default());
    let polys = vec![rect(30.0, 4.0, 31.0, 5.0)];
    survey(&mut map, &polys, &track, 0.0, &mut noise, 0.1);
    let obs = map.obstacles();
    assert_eq!(obs.len(), 1, "{obs:?}");
    assert!(obs[0].contains([30.5, 4.5], 1e-9));
}

#[test]
fn poorer_navigation_gives_a_larger_clearance_and_still_holds_the_obstacle() {
    let block = rect(20.0, 0.0, 21.0, 1.0);
    let polys = vec![block.clone()];
    let mut map = ObstacleMap::new(MapParams::default());
    let sigma = 0.5;
    // The estimate wanders about the truth by σ: the scans are placed with the estimate.
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let n = Normal::new(0.0, sigma).unwrap();
    let mut noise = noisy(5);
    for at in line([6.0, -4.0], [15.0, -4.0], 10) {
        let m = scan(&polys, at, 0.0, &mut noise);
        let est = [at[0] + n.sample(&mut rng), at[1] + n.sample(&mut rng)];
        map.integrate(&obstacle_distance(&m, &pose(est, 0.0, sigma), [0.0; 3]).unwrap());
    }
    let obs = map.obstacles();
    assert!(!obs.is_empty());
    let o = &obs[0];
    assert!((o.clearance_m - (0.283 + 1.0)).abs() < 1e-9);
    for c in &block {
        assert!(
            o.contains(*c, o.clearance_m),
            "{c:?} outside {:?} + {}",
            o.ring,
            o.clearance_m
        );
    }
}
