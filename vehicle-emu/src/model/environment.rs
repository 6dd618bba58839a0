//! The water around the vehicle: a current (constant vector plus an optional slow, seeded
//! random variation), the free surface, the floor, and optional odometry noise.
//!
//! Everything here is deterministic given the seed and the sequence of `advance` calls, so
//! that a simulation run can be replayed exactly at any speed-up.

use nalgebra::Vector3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// Environment parameters (section `[environment]` of the vehicle file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvironmentParams {
    /// Mean water current in the earth frame (north, east, down), m/s. Default still water.
    pub current_ned_mps: [f64; 3],
    /// Standard deviation of the random horizontal variation about the mean, m/s, per axis
    /// (north and east). 0 disables the variation.
    pub current_variation_mps: f64,
    /// Correlation time of the variation (first-order Gauss–Markov), s. Tidal and
    /// wind-driven currents change over minutes: 60 s.
    pub variation_time_constant_s: f64,
    /// Seed of the random variation and of the odometry noise.
    pub seed: u64,
    /// Earth-frame z of the free surface, m (NED, down positive). 0: depth = z.
    pub surface_z_m: f64,
    /// Earth-frame z of the flat floor, m. 50 m as ArduSub SITL's sea floor.
    pub floor_depth_m: f64,
    /// Standard deviation of the white noise added to reported position, m. 0 = none.
    pub odometry_pos_noise_std_m: f64,
    /// Standard deviation of the white noise added to reported velocity, m/s. 0 = none.
    pub odometry_vel_noise_std_mps: f64,
}

impl Default for EnvironmentParams {
    fn default() -> Self {
        Self {
            current_ned_mps: [0.0; 3],
            current_variation_mps: 0.0,
            variation_time_constant_s: 60.0,
            seed: 0,
            surface_z_m: 0.0,
            floor_depth_m: 50.0,
            odometry_pos_noise_std_m: 0.0,
            odometry_vel_noise_std_mps: 0.0,
        }
    }
}

/// What the physics needs from the environment for one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnvSample {
    /// Water current, earth frame, m/s (held constant over a step).
    pub current_ned_mps: Vector3<f64>,
    /// Earth-frame z of the free surface, m.
    pub surface_z_m: f64,
    /// Earth-frame z of the floor, m.
    pub floor_depth_m: f64,
}

impl EnvSample {
    /// Still water with the surface at z = 0 and the floor at `floor_depth_m`.
    pub fn still(floor_depth_m: f64) -> Self {
        Self {
            current_ned_mps: Vector3::zeros(),
            surface_z_m: 0.0,
            floor_depth_m,
        }
    }
}

impl Default for EnvSample {
    fn default() -> Self {
        Self::still(EnvironmentParams::default().floor_depth_m)
    }
}

/// Environment state: the current's random deviation and the random streams.
#[derive(Debug, Clone)]
pub struct Environment {
    params: EnvironmentParams,
    time_s: f64,
    /// Deviation of the current from its mean, north and east, m/s.
    variation_ne_mps: [f64; 2],
    current_rng: ChaCha8Rng,
    noise_rng: ChaCha8Rng,
}

impl Environment {
    /// Starts at t = 0 with the variation drawn from its stationary distribution, so a run
    /// does not begin with a transient.
    pub fn new(params: &EnvironmentParams) -> Self {
        let mut current_rng = ChaCha8Rng::seed_from_u64(params.seed);
        current_rng.set_stream(1);
        let mut noise_rng = ChaCha8Rng::seed_from_u64(params.seed);
        noise_rng.set_stream(2);
        let sigma = params.current_variation_mps.max(0.0);
        let mut variation_ne_mps = [0.0; 2];
        if sigma > 0.0 {
            for v in &mut variation_ne_mps {
                let n: f64 = StandardNormal.sample(&mut current_rng);
                *v = sigma * n;
            }
        }
        Self {
            params: *params,
            time_s: 0.0,
            variation_ne_mps,
            current_rng,
            noise_rng,
        }
    }

    pub fn params(&self) -> &EnvironmentParams {
        &self.params
    }

    /// Simulated time since `new`, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Advances the variation by `dt_s` with the exact discretisation of the Gauss–Markov
    /// process (x ← φx + σ√(1−φ²)·n, φ = e^(−dt/T)), so its statistics do not depend on dt.
    pub fn advance(&mut self, dt_s: f64) {
        self.time_s += dt_s;
        let sigma = self.params.current_variation_mps;
        let tc = self.params.variation_time_constant_s;
        if sigma <= 0.0 || dt_s <= 0.0 {
            return;
        }
        let phi = if tc > 0.0 { (-dt_s / tc).exp() } else { 0.0 };
        let k = sigma * (1.0 - phi * phi).sqrt();
        for v in &mut self.variation_ne_mps {
            let n: f64 = StandardNormal.sample(&mut self.current_rng);
            *v = phi * *v + k * n;
        }
    }

    /// The environment now.
    pub fn sample(&self) -> EnvSample {
        let c = self.params.current_ned_mps;
        EnvSample {
            current_ned_mps: Vector3::new(
                c[0] + self.variation_ne_mps[0],
                c[1] + self.variation_ne_mps[1],
                c[2],
            ),
            surface_z_m: self.params.surface_z_m,
            floor_depth_m: self.params.floor_depth_m,
        }
    }

    /// One draw of odometry noise: (position, m; velocity, m/s), earth frame. Zero vectors
    /// (and no random draws) when both standard deviations are 0.
    pub fn odometry_noise(&mut self) -> (Vector3<f64>, Vector3<f64>) {
        let sp = self.params.odometry_pos_noise_std_m;
        let sv = self.params.odometry_vel_noise_std_mps;
        let mut draw = |s: f64| -> Vector3<f64> {
            if s > 0.0 {
                let rng = &mut self.noise_rng;
                Vector3::from_fn(|_, _| {
                    let n: f64 = StandardNormal.sample(&mut *rng);
                    s * n
                })
            } else {
                Vector3::zeros()
            }
        };
        let p = draw(sp);
        let v = draw(sv);
        (p, v)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn varying(seed: u64) -> EnvironmentParams {
        EnvironmentParams {
            current_ned_mps: [0.2, -0.1, 0.0],
            current_variation_mps: 0.05,
            variation_time_constant_s: 20.0,
            seed,
            ..EnvironmentParams::default()
        }
    }

    #[test]
    fn constant_current_without_variation() {
        let mut e = Environment::new(&EnvironmentParams {
            current_ned_mps: [0.3, 0.1, 0.0],
            ..EnvironmentParams::default()
        });
        for _ in 0..1000 {
            e.advance(0.01);
            assert_eq!(e.sample().current_ned_mps, Vector3::new(0.3, 0.1, 0.0));
        }
        assert_eq!(e.odometry_noise(), (Vector3::zeros(), Vector3::zeros()));
    }

    #[test]
    fn same_seed_same_sequence_other_seed_differs() {
        let run = |seed| {
            let mut e = Environment::new(&varying(seed));
            (0..500)
                .map(|_| {
                    e.advance(0.1);
                    e.sample().current_ned_mps
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(run(7), run(7));
        assert_ne!(run(7), run(8));
    }

    #[test]
    fn variation_is_slow_and_has_the_configured_spread() {
        let p = varying(3);
        let mut e = Environment::new(&p);
        let dt = 0.5;
        let n = 200_000;
        let (mut sum, mut sum2, mut max_jump) = (0.0, 0.0, 0.0f64);
        let mut last = e.sample().current_ned_mps.x;
        for _ in 0..n {
            e.advance(dt);
            let x = e.sample().current_ned_mps.x - p.current_ned_mps[0];
            sum += x;
            sum2 += x * x;
            max_jump = max_jump.max((x + p.current_ned_mps[0] - last).abs());
            last = x + p.current_ned_mps[0];
        }
        let mean = sum / n as f64;
        let std = (sum2 / n as f64 - mean * mean).sqrt();
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((std / 0.05 - 1.0).abs() < 0.1, "std {std}");
        // Per 0.5 s step the change is σ√(1−φ²) ≈ 0.011 m/s: slow, no jumps.
        assert!(max_jump < 0.06, "jump {max_jump}");
        assert_eq!(e.sample().current_ned_mps.z, 0.0);
    }

    #[test]
    fn odometry_noise_has_the_configured_std_and_does_not_disturb_the_current() {
        let mut p = varying(5);
        let mut quiet = Environment::new(&p);
        p.odometry_pos_noise_std_m = 0.1;
        p.odometry_vel_noise_std_mps = 0.02;
        let mut noisy = Environment::new(&p);
        let (mut s_p, mut s_v) = (0.0, 0.0);
        let n = 20_000;
        for _ in 0..n {
            let (dp, dv) = noisy.odometry_noise();
            s_p += dp.norm_squared();
            s_v += dv.norm_squared();
            noisy.advance(0.1);
            quiet.advance(0.1);
            assert_eq!(noisy.sample(), quiet.sample());
        }
        let std_p = (s_p / (3.0 * n as f64)).sqrt();
        let std_v = (s_v / (3.0 * n as f64)).sqrt();
        assert!((std_p / 0.1 - 1.0).abs() < 0.05, "{std_p}");
        assert!((std_v / 0.02 - 1.0).abs() < 0.05, "{std_v}");
    }
}
