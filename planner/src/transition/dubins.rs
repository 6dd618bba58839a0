//! `dubins`: the baseline of the paper's ref. [19] (Bochkarev & Smith): shortest
//! curvature-bounded paths (Dubins 1957) from the exit pose of one sweep to the entry pose
//! of the next, ignoring obstacles. The pipeline reports how many of them leave free water.
//!
//! Headings are measured in the workspace's (x, y) plane from the x axis towards the y
//! axis; "left" turns towards increasing heading.

use super::{LengthBasis, Pose, Transition, TransitionCost, TransitionError, TransitionTable};
use crate::freespace::FreeSpace;
use crate::types::Point;
use indicatif::ProgressBar;
use std::f64::consts::TAU;

/// The Dubins strategy's parameter.
#[derive(Debug, Clone, Copy)]
pub struct Dubins {
    /// Minimum turning radius, metres (default: half the footprint, as in ref. [19]).
    pub turn_radius_m: f64,
}

/// The six Dubins words.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Word {
    Lsl,
    Rsr,
    Lsr,
    Rsl,
    Rlr,
    Lrl,
}

impl Word {
    pub const ALL: [Word; 6] = [
        Word::Lsl,
        Word::Rsr,
        Word::Lsr,
        Word::Rsl,
        Word::Rlr,
        Word::Lrl,
    ];

    /// Curvature sign of each of the three pieces: +1 left, -1 right, 0 straight.
    fn steering(self) -> [f64; 3] {
        match self {
            Word::Lsl => [1.0, 0.0, 1.0],
            Word::Rsr => [-1.0, 0.0, -1.0],
            Word::Lsr => [1.0, 0.0, -1.0],
            Word::Rsl => [-1.0, 0.0, 1.0],
            Word::Rlr => [-1.0, 1.0, -1.0],
            Word::Lrl => [1.0, -1.0, 1.0],
        }
    }
}

/// A Dubins path: a word and its three piece lengths, normalised by the radius (arc
/// pieces are turning angles in radians).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DubinsPath {
    pub word: Word,
    pub params: [f64; 3],
    pub radius_m: f64,
}

fn mod2pi(a: f64) -> f64 {
    a.rem_euclid(TAU)
}

/// Piece lengths of `word` in the normalised frame (start at the origin heading `a`,
/// goal at (d, 0) heading `b`), or `None` if the word cannot connect them.
fn word_params(word: Word, a: f64, b: f64, d: f64) -> Option<[f64; 3]> {
    let (sa, sb, ca, cb) = (a.sin(), b.sin(), a.cos(), b.cos());
    let cab = (a - b).cos();
    match word {
        Word::Lsl => {
            let p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sa - sb);
            if p2 < 0.0 {
                return None;
            }
            let tmp = (cb - ca).atan2(d + sa - sb);
            Some([mod2pi(tmp - a), p2.sqrt(), mod2pi(b - tmp)])
        }
        Word::Rsr => {
            let p2 = 2.0 + d * d - 2.0 * cab + 2.0 * d * (sb - sa);
            if p2 < 0.0 {
                return None;
            }
            let tmp = (ca - cb).atan2(d - sa + sb);
            Some([mod2pi(a - tmp), p2.sqrt(), mod2pi(tmp - b)])
        }
        Word::Lsr => {
            let p2 = -2.0 + d * d + 2.0 * cab + 2.0 * d * (sa + sb);
            if p2 < 0.0 {
                return None;
            }
            let p = p2.sqrt();
            let tmp = (-ca - cb).atan2(d + sa + sb) - (-2.0f64).atan2(p);
            Some([mod2pi(tmp - a), p, mod2pi(tmp - b)])
        }
        Word::Rsl => {
            let p2 = -2.0 + d * d + 2.0 * cab - 2.0 * d * (sa + sb);
            if p2 < 0.0 {
                return None;
            }
            let p = p2.sqrt();
            let tmp = (ca + cb).atan2(d - sa - sb) - 2.0f64.atan2(p);
            Some([mod2pi(a - tmp), p, mod2pi(b - tmp)])
        }
        Word::Rlr => {
            let tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sa - sb)) / 8.0;
            if tmp.abs() > 1.0 {
                return None;
            }
            let p = mod2pi(TAU - tmp.acos());
            let t = mod2pi(a - (ca - cb).atan2(d - sa + sb) + p / 2.0);
            Some([t, p, mod2pi(a - b - t + p)])
        }
        Word::Lrl => {
            let tmp = (6.0 - d * d + 2.0 * cab + 2.0 * d * (sb - sa)) / 8.0;
            if tmp.abs() > 1.0 {
                return None;
            }
            let p = mod2pi(TAU - tmp.acos());
            let t = mod2pi(-a - (ca - cb).atan2(d + sa - sb) + p / 2.0);
            Some([t, p, mod2pi(b - a - t + p)])
        }
    }
}

/// The normalised frame of a query: distance over radius, and the two headings relative
/// to the line from start to goal.
fn normalise(q0: (Point, f64), q1: (Point, f64), r: f64) -> (f64, f64, f64) {
    let (dx, dy) = (q1.0.x - q0.0.x, q1.0.y - q0.0.y);
    let d = dx.hypot(dy) / r;
    let theta = if d > 0.0 { mod2pi(dy.atan2(dx)) } else { 0.0 };
    (mod2pi(q0.1 - theta), mod2pi(q1.1 - theta), d)
}

impl DubinsPath {
    /// The path of `word` between two poses, if it exists.
    pub fn with_word(q0: (Point, f64), q1: (Point, f64), r: f64, word: Word) -> Option<Self> {
        let (a, b, d) = normalise(q0, q1, r);
        word_params(word, a, b, d).map(|params| Self {
            word,
            params,
            radius_m: r,
        })
    }

    /// The shortest Dubins path between two poses (position, heading rad).
    pub fn shortest(q0: (Point, f64), q1: (Point, f64), r: f64) -> Self {
        Word::ALL
            .iter()
            .filter_map(|&w| Self::with_word(q0, q1, r, w))
            .min_by(|x, y| x.length_m().total_cmp(&y.length_m()))
            .expect("LSL or RSR always exists")
    }

    pub fn length_m(&self) -> f64 {
        self.params.iter().sum::<f64>() * self.radius_m
    }

    /// The pose after travelling `s` metres from `q0` along the path.
    pub fn pose_at(&self, q0: (Point, f64), s: f64) -> (Point, f64) {
        let r = self.radius_m;
        let mut left = s.max(0.0) / r;
        let (mut p, mut th) = q0;
        for (&k, &len) in self.word.steering().iter().zip(&self.params) {
            let step = left.min(len);
            if k == 0.0 {
                p.x += r * step * th.cos();
                p.y += r * step * th.sin();
            } else {
                let th1 = th + k * step;
                p.x += k * r * (th1.sin() - th.sin());
                p.y -= k * r * (th1.cos() - th.cos());
                th = th1;
            }
            left -= step;
            if left <= 0.0 {
                break;
            }
        }
        (p, mod2pi(th))
    }

    /// Points along the path no more than `step_m` apart, both ends included.
    pub fn sample(&self, q0: (Point, f64), step_m: f64) -> Vec<Point> {
        let len = self.length_m();
        let n = ((len / step_m).ceil() as usize).max(1);
        (0..=n)
            .map(|i| self.pose_at(q0, len * i as f64 / n as f64).0)
            .collect()
    }
}

struct DubinsTable {
    departures: Vec<Pose>,
    arrivals: Vec<Pose>,
    radius_m: f64,
}

impl DubinsTable {
    /// A pose without heading (the dock) is joined by a straight line: the vehicle can
    /// yaw on the spot there.
    fn path(&self, dep: usize, arr: usize) -> Option<DubinsPath> {
        let (a, b) = (self.departures[dep], self.arrivals[arr]);
        match (a.heading_rad, b.heading_rad) {
            (Some(h0), Some(h1)) => Some(DubinsPath::shortest(
                (a.pos, h0),
                (b.pos, h1),
                self.radius_m,
            )),
            _ => None,
        }
    }
}

impl TransitionTable for DubinsTable {
    fn cost_m(&self, dep: usize, arr: usize) -> Option<f64> {
        Some(match self.path(dep, arr) {
            Some(p) => p.length_m(),
            None => {
                let (a, b) = (self.departures[dep].pos, self.arrivals[arr].pos);
                (a.x - b.x).hypot(a.y - b.y)
            }
        })
    }

    fn route(&self, dep: usize, arr: usize) -> Option<Transition> {
        let (a, b) = (self.departures[dep], self.arrivals[arr]);
        Some(match self.path(dep, arr) {
            Some(p) => {
                let q0 = (a.pos, a.heading_rad.unwrap_or(0.0));
                let mut path = p.sample(q0, (self.radius_m / 8.0).min(0.1));
                // Land exactly on the sweep's start despite rounding.
                *path.last_mut().unwrap() = b.pos;
                Transition {
                    path,
                    length_m: p.length_m(),
                }
            }
            None => Transition {
                path: vec![a.pos, b.pos],
                length_m: (a.pos.x - b.pos.x).hypot(a.pos.y - b.pos.y),
            },
        })
    }

    fn length_basis(&self) -> LengthBasis {
        LengthBasis::Dubins
    }
}

impl TransitionCost for Dubins {
    fn name(&self) -> &'static str {
        "dubins"
    }

    fn prepare(
        &self,
        _fs: &FreeSpace,
        departures: &[Pose],
        arrivals: &[Pose],
        _progress: &ProgressBar,
    ) -> Result<Box<dyn TransitionTable>, TransitionError> {
        if !(self.turn_radius_m.is_finite() && self.turn_radius_m > 0.0) {
            return Err(TransitionError::BadParameter(format!(
                "turn radius must be a positive number of metres, got {}",
                self.turn_radius_m
            )));
        }
        Ok(Box::new(DubinsTable {
            departures: departures.to_vec(),
            arrivals: arrivals.to_vec(),
            radius_m: self.turn_radius_m,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use std::f64::consts::PI;

    fn c(x: f64, y: f64) -> Point {
        Point { x, y }
    }

    fn ang_diff(a: f64, b: f64) -> f64 {
        let d = mod2pi(a - b);
        d.min(TAU - d)
    }

    /// Every word that exists ends exactly at the goal pose: the closed forms are right.
    #[test]
    fn every_word_reaches_the_goal_pose() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut found = [0usize; 6];
        for _ in 0..3000 {
            let r = rng.gen_range(0.2..3.0);
            let q0 = (
                c(rng.gen_range(-10.0..10.0), rng.gen_range(-10.0..10.0)),
                rng.gen_range(0.0..TAU),
            );
            let q1 = (
                c(rng.gen_range(-10.0..10.0), rng.gen_range(-10.0..10.0)),
                rng.gen_range(0.0..TAU),
            );
            for (k, w) in Word::ALL.iter().enumerate() {
                if let Some(p) = DubinsPath::with_word(q0, q1, r, *w) {
                    found[k] += 1;
                    let (e, th) = p.pose_at(q0, p.length_m());
                    assert!(
                        (e.x - q1.0.x).hypot(e.y - q1.0.y) < 1e-6,
                        "{w:?} {q0:?} {q1:?}"
                    );
                    assert!(ang_diff(th, q1.1) < 1e-6, "{w:?}");
                    assert!(p.params.iter().all(|&x| x >= 0.0));
                }
            }
            let best = DubinsPath::shortest(q0, q1, r);
            assert!(best.length_m() + 1e-9 >= (q1.0.x - q0.0.x).hypot(q1.0.y - q0.0.y));
        }
        // Every word type occurs (RLR and LRL only for close poses).
        assert!(found.iter().all(|&n| n > 0), "{found:?}");
    }

    #[test]
    fn known_shapes() {
        let r = 0.5;
        // U-turn to the left between two sweeps one footprint (2r) apart: a half circle.
        let p = DubinsPath::shortest((c(0.0, 0.0), 0.0), (c(0.0, 1.0), PI), r);
        assert!((p.length_m() - PI * r).abs() < 1e-9, "{p:?}");
        assert_eq!(p.word.steering()[0], 1.0);
        // Straight ahead.
        let p = DubinsPath::shortest((c(0.0, 0.0), 0.0), (c(5.0, 0.0), 0.0), r);
        assert!((p.length_m() - 5.0).abs() < 1e-9);
        // Sweeps closer than 2r: a U-turn needs more than a half circle (RLR/LRL or a
        // wide CSC).
        let p = DubinsPath::shortest((c(0.0, 0.0), 0.0), (c(0.0, 0.5), PI), r);
        assert!(p.length_m() > PI * r);
        // Samples are spaced as asked and follow the curve.
        let q0 = (c(0.0, 0.0), 0.0);
        let s = DubinsPath::shortest(q0, (c(3.0, 4.0), 2.0), r).sample(q0, 0.05);
        assert!(
            s.windows(2)
                .all(|w| (w[1].x - w[0].x).hypot(w[1].y - w[0].y) <= 0.05 + 1e-9)
        );
    }
}
