//! The sonars that see the world: a mechanically scanning sonar modelled after the Blue
//! Robotics Ping360 (its scan reported as OBSTACLE_DISTANCE) and a down-looking echosounder
//! modelled after the Blue Robotics Ping (reported as DISTANCE_SENSOR).
//!
//! Both are pure: [`ScanningSonar::advance`] and [`Echosounder::advance`] run the pings that
//! fall due up to a simulated time against the true pose and the [`World`]; the random
//! noise comes from a seeded stream, so a run replays exactly. Message encoding is in
//! `protocol::sensors`.
//!
//! # The scanning sonar (Ping360)
//! The transducer head steps `step_grad` gradians (400 to the turn; 1 grad = 0.9°) per ping,
//! round the full circle or back and forth over a sector ahead, and each ping listens for
//! the round trip to `range_m` at the speed of sound. Per ping it returns the nearest
//! obstacle face within the beam (2° wide, cast as three rays across it) in the horizontal
//! plane of the sensor, an obstacle whose top lies below the sensor seen once the vertical
//! beam (25°) reaches down to it. The floor and the surface are not echoes here: a real
//! obstacle-detection pipeline gates them out (assumed; at 2 m above a flat floor the lower
//! edge of a 25° beam meets it 9 m out, so the gate costs range near the floor).
//!
//! Figures (sourced where the reference notes give them, else marked):
//! - 50 m maximum range, 0.9° mechanical step, 2° horizontal beam, up to 1200 samples per
//!   ping: discuss.bluerobotics.com "Understanding the Ping 360 specifications";
//! - angle in gradians, 400 per revolution: Ping360 protocol (docs.bluerobotics.com);
//! - one revolution in 9–35 s depending on range (1–50 m): CentraleNantesRobotics/ping360_sonar
//!   issue 7. With the listening time 2R/c that is 400 × (2R/c + t₀): t₀ = 21 ms of fixed
//!   per-ping time fits both ends (22.5 ms at 1 m, 87.5 ms at 50 m) — derived;
//! - vertical beam 25°, minimum range 0.75 m: Blue Robotics' product page (not in the stored
//!   notes: unconfirmed);
//! - range noise 5 cm (σ) on top of the sample quantisation (range/1200), 3 % dropouts (no
//!   echo from a real target), 0.5 % spurious echoes at a random range: assumed, of the order
//!   field reports describe (an effective range of about 10 m against walls on the forum).
//!
//! # Reporting (OBSTACLE_DISTANCE, MAV_FRAME_BODY_FRD)
//! 72 bins of 5°, bin j centred j·5° clockwise from forward (ArduPilot's AP_Proximity_MAV
//! reads bin j at `j·increment + angle_offset`), distances in cm from the sensor;
//! `max_distance + 1` where the beam found nothing, `UINT16_MAX` where the head has not swept
//! since the previous message. A bin is refreshed when the head sweeps it (the minimum over
//! the pings that fell in it on that pass). Each message carries the bins swept since the
//! previous message on that link, so that every distance in it was measured at most one
//! message interval before its `time_usec` and a receiver can place it with the pose of that
//! moment; a full-circle scan at 20 m sweeps about two bins per 0.5 s. A Ping360 on a real
//! vehicle produces the same through a BlueOS extension that reads the ping service's
//! `device_data` (angle, samples), thresholds each profile into a range and sends each 5°
//! bin once when the head has swept it.
//!
//! # The echosounder (Ping)
//! 115 kHz, 25° beam, 0.5–100 m (the current Ping; the older one 30° and 30 m:
//! bluerobotics.com Ping sonar technical guide; 0.5 m minimum for the Ping1 per
//! clydemcqueen/ardusub_surftrak PR 1), 10 pings/s as BlueOS's ping service polls it
//! (`PING_INTERVAL_S = 0.1`, bluerobotics/BlueOS core/services/ping/ping1d_mavlink.py). It
//! returns the nearest surface within its cone: the floor (exactly, for any tilt of the
//! vehicle) or the top of an obstacle below (for a level beam). Noise 2 cm (σ) and 2 %
//! dropouts: assumed.

use crate::model::physics::VehicleState;
use crate::model::world::{Floor, World};
use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

pub mod params;
pub use params::{BIN_DEG, BINS, EchosounderParams, GRAD_PER_REV, ScanningSonarParams, UNKNOWN_CM};

/// Where a sensor is and which way it looks: from the vehicle's true state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorPose {
    /// Sensor position, m (NED).
    pub pos_ned_m: Vector3<f64>,
    /// Vehicle heading, rad (0 north, clockwise seen from above).
    pub yaw_rad: f64,
    /// The body's down axis in NED (the echosounder's beam axis).
    pub down_ned: Vector3<f64>,
}

impl SensorPose {
    /// The pose of a sensor mounted at `mount_m` (body FRD) on a vehicle in state `s`.
    pub fn of(s: &VehicleState, mount_m: [f64; 3]) -> Self {
        SensorPose {
            pos_ned_m: s.pos_ned_m + s.att * Vector3::from(mount_m),
            yaw_rad: s.yaw_rad(),
            down_ned: s.att * Vector3::z(),
        }
    }
}

/// What the world looks like to the sensors: obstacles, the floor in force, the surface.
#[derive(Debug, Clone, Copy)]
pub struct Scene<'a> {
    pub world: &'a World,
    pub floor: Floor,
    pub surface_z_m: f64,
}

impl Scene<'_> {
    /// Range along the horizontal ray at `bearing_rad` (0 north, clockwise) from `p` to the
    /// nearest obstacle face within `max_m`, with a vertical half-beam `v_half_rad` (an
    /// obstacle whose top is below the sensor is seen where the beam's lower edge reaches it).
    pub fn ray_m(
        &self,
        p: Vector3<f64>,
        bearing_rad: f64,
        v_half_rad: f64,
        max_m: f64,
    ) -> Option<f64> {
        let dir = [bearing_rad.cos(), bearing_rad.sin()];
        let origin = [p.x, p.y];
        let tan_half = v_half_rad.tan();
        let mut best: Option<f64> = None;
        let mut spans = Vec::new();
        for o in &self.world.obstacles {
            spans.clear();
            o.ring.ray_intervals(origin, dir, max_m, &mut spans);
            if spans.is_empty() {
                continue;
            }
            // Where the beam's lower edge first reaches the top (0 when the top is above).
            let from = match World::top_z_m(o, &self.floor) {
                None => 0.0,
                Some(top) if top <= p.z => 0.0,
                Some(top) if tan_half > 0.0 => (top - p.z) / tan_half,
                Some(_) => f64::INFINITY,
            };
            for &(a, b) in &spans {
                let hit = a.max(from);
                if hit <= b && hit <= max_m && best.is_none_or(|r| hit < r) {
                    best = Some(hit);
                }
            }
        }
        best
    }

    /// Nearest surface within a downward cone of half-angle `half_rad` about `axis` (unit,
    /// NED) from `p`: the floor, or an obstacle's top below `p` (for a near-vertical axis).
    pub fn down_m(&self, p: Vector3<f64>, axis: Vector3<f64>, half_rad: f64) -> Option<f64> {
        let floor_z = self.floor.depth_at_m(p.x, p.y);
        let h = floor_z - p.z;
        let mut best = None;
        if h > 0.0 {
            // Nearest point of a horizontal plane within the cone: straight down when the
            // vertical is inside the cone, else along the cone's edge nearest the vertical.
            let tilt = axis.z.clamp(-1.0, 1.0).acos();
            if tilt <= half_rad {
                best = Some(h);
            } else if tilt - half_rad < std::f64::consts::FRAC_PI_2 {
                best = Some(h / (tilt - half_rad).cos());
            }
        }
        let tan_half = half_rad.tan();
        for o in &self.world.obstacles {
            let Some(top) = World::top_z_m(o, &self.floor) else {
                continue;
            };
            let dz = top - p.z;
            if dz <= 0.0 {
                continue;
            }
            let near = o.ring.nearest([p.x, p.y]);
            let dh = if near.inside { 0.0 } else { near.distance_m };
            if dh <= dz * tan_half {
                let r = dz.hypot(dh);
                if best.is_none_or(|b| r < b) {
                    best = Some(r);
                }
            }
        }
        best
    }
}

/// The scanning sonar's state: the head, the bins, the random stream.
#[derive(Debug, Clone)]
pub struct ScanningSonar {
    params: ScanningSonarParams,
    /// Head angle from forward, gradians (clockwise); −200..200 in sector mode.
    head_grad: i32,
    /// +1 clockwise, −1 back (sector mode).
    dir: i32,
    next_ping_s: f64,
    /// Latest distance per bin, cm, and when it was last refreshed (s; −∞ never).
    bins_cm: [u16; BINS],
    swept_at_s: [f64; BINS],
    /// The bin the head is in and the pass it belongs to (a new pass starts when it enters).
    current_bin: Option<usize>,
    rng: ChaCha8Rng,
    pings: u64,
}

impl ScanningSonar {
    /// A sonar at boot; the first ping at `start_s`. `seed`: the vehicle's random seed.
    pub fn new(params: ScanningSonarParams, seed: u64, start_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(3);
        let half = if params.sector_deg >= 360.0 {
            0
        } else {
            -((params.sector_deg / 2.0 / 0.9).round() as i32)
        };
        ScanningSonar {
            params,
            head_grad: half,
            dir: 1,
            next_ping_s: start_s,
            bins_cm: [UNKNOWN_CM; BINS],
            swept_at_s: [f64::NEG_INFINITY; BINS],
            current_bin: None,
            rng,
            pings: 0,
        }
    }

    pub fn params(&self) -> &ScanningSonarParams {
        &self.params
    }

    /// Simulated time of the next ping, s.
    pub fn next_ping_s(&self) -> f64 {
        self.next_ping_s
    }

    /// Pings since boot.
    pub fn pings(&self) -> u64 {
        self.pings
    }

    /// Head angle from forward, degrees (clockwise).
    pub fn head_deg(&self) -> f64 {
        f64::from(self.head_grad) * 360.0 / f64::from(GRAD_PER_REV)
    }

    /// Runs the pings due up to `t_s` from the pose `pose` (held over the call: the caller
    /// advances it every physics step, so a pose is at most one step old).
    pub fn advance(&mut self, t_s: f64, pose: &SensorPose, scene: &Scene) {
        let period = self.params.ping_period_s();
        while self.next_ping_s <= t_s {
            let at = self.next_ping_s;
            self.ping(at, pose, scene);
            self.next_ping_s += period;
        }
    }

    fn ping(&mut self, t_s: f64, pose: &SensorPose, scene: &Scene) {
        let p = self.params;
        let theta_deg = self.head_deg();
        let bearing = pose.yaw_rad + theta_deg.to_radians();
        let h_half = 0.5 * p.horizontal_beam_deg.to_radians();
        let v_half = 0.5 * p.vertical_beam_deg.to_radians();
        let truth = [-h_half, 0.0, h_half]
            .iter()
            .filter_map(|&d| scene.ray_m(pose.pos_ned_m, bearing + d, v_half, p.range_m))
            .reduce(f64::min);
        let measured = self.measure(truth);
        let cm = match measured {
            None => p.max_cm() + 1,
            Some(r) => ((r.max(p.min_range_m) * 100.0).round() as u16).min(p.max_cm()),
        };
        let j = bin_of_deg(theta_deg);
        if self.current_bin == Some(j) {
            self.bins_cm[j] = self.bins_cm[j].min(cm);
        } else {
            self.bins_cm[j] = cm;
            self.current_bin = Some(j);
        }
        self.swept_at_s[j] = t_s;
        self.pings += 1;
        self.step_head();
    }

    /// Noise, quantisation, dropouts and spurious echoes on a true range.
    fn measure(&mut self, truth: Option<f64>) -> Option<f64> {
        let p = self.params;
        let u: f64 = self.rng.r#gen();
        if u < p.false_return_probability {
            let r: f64 = self.rng.r#gen();
            return Some(p.min_range_m + r * (p.range_m - p.min_range_m));
        }
        let truth = truth?;
        let d: f64 = self.rng.r#gen();
        if d < p.dropout_probability {
            return None;
        }
        let n: f64 = StandardNormal.sample(&mut self.rng);
        let q = p.range_m / f64::from(p.samples);
        let r = ((truth + p.range_noise_std_m * n) / q).round() * q;
        Some(r.clamp(0.0, p.range_m))
    }

    fn step_head(&mut self) {
        let step = i32::from(self.params.step_grad);
        if self.params.sector_deg >= 360.0 {
            self.head_grad = (self.head_grad + step).rem_euclid(i32::from(GRAD_PER_REV));
            return;
        }
        let half = (self.params.sector_deg / 2.0 / 0.9).round() as i32;
        let next = self.head_grad + self.dir * step;
        if next > half || next < -half {
            self.dir = -self.dir;
            self.head_grad += self.dir * step;
        } else {
            self.head_grad = next;
        }
    }

    /// The 72 bins (cm) swept after `since_s`; `UINT16_MAX` for the others.
    pub fn swept_since(&self, since_s: f64) -> [u16; BINS] {
        std::array::from_fn(|j| {
            if self.swept_at_s[j] > since_s {
                self.bins_cm[j]
            } else {
                UNKNOWN_CM
            }
        })
    }

    /// The latest value of every bin, cm (`UINT16_MAX` never swept).
    pub fn latest(&self) -> &[u16; BINS] {
        &self.bins_cm
    }
}

/// OBSTACLE_DISTANCE bin of a head angle (degrees clockwise from forward): bin j is centred
/// at j·5°.
pub fn bin_of_deg(theta_deg: f64) -> usize {
    ((theta_deg / BIN_DEG).round() as i64).rem_euclid(BINS as i64) as usize
}

/// One echosounder reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EchoReading {
    /// Simulated time of the ping, s.
    pub time_s: f64,
    /// Range to the nearest surface in the beam, m; `None`: no echo (dropout or out of range).
    pub distance_m: Option<f64>,
    /// The Ping's confidence, 0–100 %.
    pub confidence_pct: u8,
}

/// The echosounder's state.
#[derive(Debug, Clone)]
pub struct Echosounder {
    params: EchosounderParams,
    next_ping_s: f64,
    last: Option<EchoReading>,
    rng: ChaCha8Rng,
}

impl Echosounder {
    pub fn new(params: EchosounderParams, seed: u64, start_s: f64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(4);
        Echosounder {
            params,
            next_ping_s: start_s,
            last: None,
            rng,
        }
    }

    pub fn params(&self) -> &EchosounderParams {
        &self.params
    }

    /// Simulated time of the next ping, s.
    pub fn next_ping_s(&self) -> f64 {
        self.next_ping_s
    }

    /// The latest reading (None before the first ping).
    pub fn last(&self) -> Option<EchoReading> {
        self.last
    }

    /// Runs the pings due up to `t_s`.
    pub fn advance(&mut self, t_s: f64, pose: &SensorPose, scene: &Scene) {
        let p = self.params;
        let period = 1.0 / p.rate_hz;
        while self.next_ping_s <= t_s {
            let at = self.next_ping_s;
            let truth = scene
                .down_m(pose.pos_ned_m, pose.down_ned, 0.5 * p.beam_deg.to_radians())
                .filter(|&r| r <= p.max_range_m);
            let d: f64 = self.rng.r#gen();
            let n: f64 = StandardNormal.sample(&mut self.rng);
            let reading = match truth {
                Some(r) if d >= p.dropout_probability => EchoReading {
                    time_s: at,
                    distance_m: Some(
                        (r + p.range_noise_std_m * n).clamp(p.min_range_m, p.max_range_m),
                    ),
                    confidence_pct: 100,
                },
                _ => EchoReading {
                    time_s: at,
                    distance_m: None,
                    confidence_pct: 0,
                },
            };
            self.last = Some(reading);
            self.next_ping_s += period;
        }
    }
}

#[cfg(test)]
mod tests;
