//! Replanning flown offline: worlds of obstacles the chart does not show, and a vehicle
//! that follows its plan exactly, sees an obstacle once it is within sonar range (and in
//! line of sight over water), and replans when a newly seen obstacle comes within
//! clearance + footprint/2 of the path still to fly, i.e. when that path would enter the
//! region a replan keeps the vehicle's centre out of. An obstacle seen but not in the
//! way is remembered: the next replan goes round it too.
//!
//! No controller and no sonar model here (the companion and the emulator have those):
//! this is the planner's side of issue 18 alone, so that the replan's invariants (free
//! water, coverage of what can still be reached, length against the [`oracle`]) are
//! tested on many worlds in seconds.
//!
//! [`hidden_obstacles`] makes such worlds from a seed: obstacles 0.5–3 m across centred
//! at random places on the planned path, clear of the shore, the charted obstacles, the
//! dock and each other.

use super::{
    DiscoveredObstacle, Replan, ReplanError, ReplanOptions, ReplanReport, Survey, SurveyState,
    oracle, replan,
};
use crate::types::{Plan, Point};
use geo::{
    Area, BooleanOps, ClosestPoint, Contains, Distance, Euclidean, Line, LineString, MultiPolygon,
    Polygon, Scale,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// How [`hidden_obstacles`] makes a world.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WorldOptions {
    /// Number of hidden obstacles. Default 3 (issue 18's acceptance worlds).
    pub count: usize,
    /// Least and largest size across (the largest distance between two vertices),
    /// metres. Defaults 0.5 and 3 (issue 18: a mooring block to a small wreck).
    pub min_across_m: f64,
    pub max_across_m: f64,
    /// Least gap to the shore, the charted obstacles and the other hidden obstacles,
    /// metres. Default 0.5: never overlapping nor touching them.
    pub gap_m: f64,
    /// Least distance from the dock, metres. Default 3: the vehicle starts in free water.
    pub dock_clear_m: f64,
}

impl Default for WorldOptions {
    fn default() -> Self {
        Self {
            count: 3,
            min_across_m: 0.5,
            max_across_m: 3.0,
            gap_m: 0.5,
            dock_clear_m: 3.0,
        }
    }
}

/// How [`fly`] flies.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrialOptions {
    /// Clearance every seen obstacle is grown by, metres. Default 0.5: a BlueROV2's
    /// half-width (0.29 m) plus 0.2 m of navigation uncertainty (DVL dead reckoning over
    /// a seed survey).
    pub clearance_m: f64,
    /// Range at which an obstacle is seen, metres. Default 5: half of the ~10 m a Ping360
    /// reaches against walls in field reports (its 50 m is the rated maximum).
    pub sonar_range_m: f64,
    /// Step along the path between two looks, metres. Default 0.25 (a Ping360 revolution
    /// takes 9–35 s; at 0.5 m/s a look every 0.5 s is generous, the step only bounds
    /// how late an obstacle at exactly the range is seen).
    pub step_m: f64,
    /// Upper bound on replans in one flight (a guard against a replan that loops).
    pub max_replans: usize,
}

impl Default for TrialOptions {
    fn default() -> Self {
        Self {
            clearance_m: 0.5,
            sonar_range_m: 5.0,
            step_m: 0.25,
            max_replans: 20,
        }
    }
}

/// One replan of a flight.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ReplanEvent {
    /// Where the vehicle was, metres.
    pub at: [f64; 2],
    /// Distance flown when it replanned, metres.
    pub flown_m: f64,
    /// Hidden obstacles seen so far (indices into the world's list).
    pub seen: Vec<usize>,
    pub report: ReplanReport,
}

/// A flight through a world of hidden obstacles.
#[derive(Debug, Clone)]
pub struct Trial {
    /// The track flown, from the dock to the end.
    pub flown: Vec<Point>,
    pub flown_length_m: f64,
    /// The plans flown: the original, then one per replan.
    pub plans: Vec<Plan>,
    pub replans: Vec<ReplanEvent>,
    /// The plan that knew the hidden obstacles from the start.
    pub oracle: Plan,
    /// The world's water the vehicle could reach, hidden obstacles grown by the clearance
    /// and what they cut off removed (from a replan at the end that knew every obstacle).
    pub reachable_water: MultiPolygon<f64>,
    /// Coverage of `reachable_water` by the flown track.
    pub coverage_reachable: f64,
    /// Uncovered water cut off by the hidden obstacles, square metres.
    pub cut_off_m2: f64,
    /// Hidden obstacles never seen.
    pub unseen: Vec<usize>,
}

impl Trial {
    /// Flown length over the oracle's path length.
    pub fn length_ratio(&self) -> f64 {
        self.flown_length_m / self.oracle.path_length_m
    }
}

/// The hidden obstacle `i` as a discovered one, grown by `clearance_m`.
pub fn as_discovered(o: &Polygon<f64>, clearance_m: f64) -> DiscoveredObstacle {
    DiscoveredObstacle {
        ring: o
            .exterior()
            .0
            .iter()
            .take(o.exterior().0.len().saturating_sub(1))
            .map(|c| [c.x, c.y])
            .collect(),
        clearance_m,
    }
}

/// A seeded world: `wo.count` obstacles centred on random points of `plan`'s path (see
/// [`WorldOptions`]). Same seed, same world.
pub fn hidden_obstacles(
    survey: &Survey,
    plan: &Plan,
    wo: &WorldOptions,
    seed: u64,
) -> Result<Vec<Polygon<f64>>, ReplanError> {
    let bad = |detail: String| ReplanError::Input {
        what: "world options".into(),
        detail,
    };
    if !(wo.min_across_m > 0.0 && wo.min_across_m <= wo.max_across_m && wo.max_across_m.is_finite())
    {
        return Err(bad(format!(
            "need 0 < min_across_m ≤ max_across_m, got {} and {}",
            wo.min_across_m, wo.max_across_m
        )));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let path: Vec<Point> = plan
        .path
        .iter()
        .map(|p| Point { x: p[0], y: p[1] })
        .collect();
    let cum = cumulative(&path);
    let total = *cum.last().unwrap_or(&0.0);
    let water = &survey.workspace.polygon;
    let shore: Vec<LineString<f64>> = std::iter::once(water.exterior().clone())
        .chain(water.interiors().iter().cloned())
        .collect();
    let dock = geo::Point(survey.dock);
    let mut out: Vec<Polygon<f64>> = Vec::new();
    for _ in 0..200 * wo.count.max(1) {
        if out.len() == wo.count {
            break;
        }
        let c = point_at(&path, &cum, rng.gen_range(0.0..total.max(1e-9)));
        let across = rng.gen_range(wo.min_across_m..=wo.max_across_m);
        let o = blob(&mut rng, c, across);
        let ok = water.contains(&o)
            && shore.iter().all(|r| Euclidean.distance(r, &o) >= wo.gap_m)
            && out.iter().all(|q| Euclidean.distance(q, &o) >= wo.gap_m)
            && Euclidean.distance(&dock, &o) >= wo.dock_clear_m;
        if ok {
            out.push(o);
        }
    }
    if out.len() < wo.count {
        return Err(bad(format!(
            "could place only {} of {} obstacles on the path of {} (seed {seed})",
            out.len(),
            wo.count,
            survey.workspace.name
        )));
    }
    Ok(out)
}

/// A star-shaped blob of 6–9 vertices about `c`, scaled to `across_m` across.
fn blob(rng: &mut ChaCha8Rng, c: Point, across_m: f64) -> Polygon<f64> {
    let n = rng.gen_range(6..=9);
    let squash = rng.gen_range(0.5..=1.0);
    let rot: f64 = rng.gen_range(0.0..std::f64::consts::PI);
    let (s, co) = rot.sin_cos();
    let pts: Vec<Point> = (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * (k as f64 + rng.gen_range(-0.3..0.3)) / n as f64;
            let r = rng.gen_range(0.8..=1.0);
            let (u, v) = (r * a.cos(), squash * r * a.sin());
            Point {
                x: c.x + u * co - v * s,
                y: c.y + u * s + v * co,
            }
        })
        .collect();
    let mut d = 0.0f64;
    for a in &pts {
        for b in &pts {
            d = d.max((a.x - b.x).hypot(a.y - b.y));
        }
    }
    let p = Polygon::new(LineString::from(pts), vec![]);
    let f = across_m / d.max(1e-9);
    p.scale_around_point(f, f, c)
}

/// The first `length_m` of the plan's path, as flown: its points up to there and the
/// point at that length (the whole path if it is shorter).
pub fn flown_prefix(plan: &Plan, length_m: f64) -> Vec<Point> {
    let path: Vec<Point> = plan
        .path
        .iter()
        .map(|p| Point { x: p[0], y: p[1] })
        .collect();
    let cum = cumulative(&path);
    let mut out: Vec<Point> = path
        .iter()
        .zip(&cum)
        .take_while(|(_, c)| **c < length_m)
        .map(|(p, _)| *p)
        .collect();
    out.push(point_at(
        &path,
        &cum,
        length_m.min(*cum.last().unwrap_or(&0.0)),
    ));
    out
}

/// A square obstacle `across_m` wide (axis-aligned) centred on the plan's path `at_m`
/// along it, to be grown by `clearance_m`: an obstacle dropped onto the planned path.
pub fn obstacle_on_path(
    plan: &Plan,
    at_m: f64,
    across_m: f64,
    clearance_m: f64,
) -> DiscoveredObstacle {
    let c = *flown_prefix(plan, at_m).last().expect("a path");
    let h = 0.5 * across_m;
    DiscoveredObstacle {
        ring: vec![
            [c.x - h, c.y - h],
            [c.x + h, c.y - h],
            [c.x + h, c.y + h],
            [c.x - h, c.y + h],
        ],
        clearance_m,
    }
}

fn cumulative(path: &[Point]) -> Vec<f64> {
    let mut cum = Vec::with_capacity(path.len());
    let mut s = 0.0;
    for (i, p) in path.iter().enumerate() {
        if i > 0 {
            s += (p.x - path[i - 1].x).hypot(p.y - path[i - 1].y);
        }
        cum.push(s);
    }
    cum
}

fn point_at(path: &[Point], cum: &[f64], s: f64) -> Point {
    let i = cum
        .partition_point(|&c| c <= s)
        .clamp(1, path.len().max(2) - 1);
    if path.len() < 2 {
        return path.first().copied().unwrap_or(Point { x: 0.0, y: 0.0 });
    }
    let (a, b) = (path[i - 1], path[i]);
    let l = cum[i] - cum[i - 1];
    let t = if l > 0.0 { (s - cum[i - 1]) / l } else { 0.0 };
    a + (b - a) * t.clamp(0.0, 1.0)
}

fn polyline_length_m(p: &[Point]) -> f64 {
    p.windows(2)
        .map(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y))
        .sum()
}

/// True when the obstacle is within range of `q` and the line of sight to its nearest
/// point runs over charted water.
fn sees(water: &Polygon<f64>, q: Point, o: &Polygon<f64>, range_m: f64) -> bool {
    let gq = geo::Point(q);
    if Euclidean.distance(&gq, o) > range_m {
        return false;
    }
    let near = match o.closest_point(&gq) {
        geo::Closest::SinglePoint(p) | geo::Closest::Intersection(p) => p.0,
        geo::Closest::Indeterminate => return true,
    };
    // Stop just short of the obstacle: the end point is on its outline, in the water.
    let end = q + (near - q) * 0.999;
    q == end || water.contains(&Line::new(q, end))
}

/// Flies `plan` through a world of `hidden` obstacles, replanning as the module doc says,
/// and measures the flight against the [`oracle`].
pub fn fly(
    survey: &Survey,
    plan: &Plan,
    hidden: &[Polygon<f64>],
    topts: &TrialOptions,
    ropts: &ReplanOptions,
) -> Result<Trial, ReplanError> {
    let w = survey.footprint_m();
    let trigger_m = topts.clearance_m + 0.5 * w;
    let water = &survey.workspace.polygon;
    let mut seen = vec![false; hidden.len()];
    let mut known: Vec<DiscoveredObstacle> = Vec::new();
    let mut seen_order: Vec<usize> = Vec::new();
    let to_pt = |p: &[f64; 2]| Point { x: p[0], y: p[1] };
    let mut flown: Vec<Point> = vec![to_pt(&plan.path[0])];
    let mut plans = vec![plan.clone()];
    let mut replans: Vec<ReplanEvent> = Vec::new();
    let step = topts.step_m.max(1e-3);
    'flight: loop {
        let path: Vec<Point> = plans.last().unwrap().path.iter().map(to_pt).collect();
        for i in 0..path.len().saturating_sub(1) {
            let (a, b) = (path[i], path[i + 1]);
            let n = ((a.x - b.x).hypot(a.y - b.y) / step).ceil().max(1.0) as usize;
            for k in 1..=n {
                let q = a + (b - a) * (k as f64 / n as f64);
                let mut new = Vec::new();
                for (j, o) in hidden.iter().enumerate() {
                    if !seen[j] && sees(water, q, o, topts.sonar_range_m) {
                        seen[j] = true;
                        seen_order.push(j);
                        known.push(as_discovered(o, topts.clearance_m));
                        new.push(j);
                    }
                }
                if new.is_empty() {
                    continue;
                }
                let mut rest = vec![q];
                rest.extend_from_slice(&path[i + 1..]);
                let rest_line = LineString::from(rest.clone());
                let in_the_way = new
                    .iter()
                    .any(|&j| Euclidean.distance(&rest_line, &hidden[j]) < trigger_m);
                if !in_the_way {
                    continue;
                }
                if replans.len() >= topts.max_replans {
                    return Err(ReplanError::Input {
                        what: "flight".into(),
                        detail: format!("more than {} replans", topts.max_replans),
                    });
                }
                flown.push(q);
                let state = SurveyState {
                    track: &flown,
                    position: q,
                    heading_rad: Some((b.y - a.y).atan2(b.x - a.x)),
                    obstacles: &known,
                    remaining_old_m: Some(polyline_length_m(&rest)),
                };
                let Replan {
                    plan: next, report, ..
                } = replan(survey, &state, ropts)?;
                replans.push(ReplanEvent {
                    at: [q.x, q.y],
                    flown_m: polyline_length_m(&flown),
                    seen: seen_order.clone(),
                    report,
                });
                plans.push(next);
                continue 'flight;
            }
            flown.push(b);
        }
        break;
    }
    // The reachable water of the true world: a replan at the end that knows everything.
    let everything: Vec<DiscoveredObstacle> = hidden
        .iter()
        .map(|o| as_discovered(o, topts.clearance_m))
        .collect();
    let end = *flown.last().unwrap();
    let last = replan(
        survey,
        &SurveyState {
            track: &flown,
            position: end,
            heading_rad: None,
            obstacles: &everything,
            remaining_old_m: None,
        },
        ropts,
    )?;
    let coverage_reachable = super::coverage_of(&last.reachable_water, &flown, 0.5 * w);
    let oracle = oracle(survey, &everything)?;
    Ok(Trial {
        flown_length_m: polyline_length_m(&flown),
        flown,
        plans,
        replans,
        oracle,
        coverage_reachable,
        cut_off_m2: last.report.areas.cut_off_m2,
        reachable_water: last.reachable_water,
        unseen: (0..hidden.len()).filter(|&j| !seen[j]).collect(),
    })
}

/// The true world's water: the charted water minus the hidden obstacles (not grown).
pub fn true_water(survey: &Survey, hidden: &[Polygon<f64>]) -> MultiPolygon<f64> {
    let charted = MultiPolygon(vec![survey.workspace.polygon.clone()]);
    if hidden.is_empty() {
        return charted;
    }
    charted.difference(&MultiPolygon(hidden.to_vec()))
}

/// Area of the hidden obstacles, square metres.
pub fn hidden_area_m2(hidden: &[Polygon<f64>]) -> f64 {
    hidden.iter().map(|p| p.unsigned_area()).sum()
}
