//! Navigation as a BlueROV2 has it: what the autopilot believes, beside what is true.
//!
//! A real BlueROV2 reports an EKF3 estimate, not its position. With a Water Linked DVL and the
//! BlueOS extension, EKF3 dead-reckons on the DVL's body-frame velocity (VISION_POSITION_DELTA,
//! `EK3_SRC1_VELXY = 6`) rotated by its own attitude, whose yaw comes from the compass; depth comes
//! from the pressure sensor (`EK3_SRC1_POSZ = 1`); an Underwater GPS adds acoustic position fixes
//! (GPS_INPUT, `EK3_SRC1_POSXY = 3`). This module models that chain as a pure step function of the
//! truth, simulated time and a seeded random stream:
//!
//! - **DVL** ([`DvlParams`]): a velocity report at the rate of the range mode that holds bottom
//!   lock at the vehicle's altitude above the floor (mode 1, 0.3–3 m: 10 Hz), none below its
//!   minimum or above its maximum altitude or beyond its maximum velocity; each report is
//!   `(1 + e)·R_mᵀ·v_body + n`: scale-factor error e, mounting yaw m, white noise n.
//! - **Heading** ([`HeadingParams`]): the EKF's yaw is the true yaw plus a compass bias and the
//!   gyro's drift, which the compass fusion pulls back with a time constant.
//! - **IMU** ([`ImuParams`]): the filter predicts with the true change of velocity plus the
//!   accelerometers' noise and residual bias, rotated by its (erroneous) heading.
//! - **Fixes** ([`FixParams`]): optional UGPS-like position fixes with white noise.
//! - **Filter** ([`filter::Kf`], [`FilterParams`]): a Kalman filter on horizontal position and
//!   velocity with EKF3's noise parameters; after EKF3's 15 s without any aiding it stops dead
//!   reckoning and holds its position ([`Aiding::Lost`]) until a measurement returns. A fix is
//!   fused only inside EKF3's innovation gate (EK3_POS_I_GATE, 5σ).
//! - **Output** ([`OutputPredictor`]): what is reported is not the filter's state but EKF3's
//!   output predictor (`NavEKF3_core::calcOutputStates`): the IMU integrated at the current
//!   time and pulled towards the filter's state by a PI feedback with EK3_TAU_OUTPUT's time
//!   constant (0.25 s), so a fix's correction reaches LOCAL_POSITION_NED spread over about
//!   half a second instead of as a step.
//!
//! What it leaves out: the DVL's lever arm and its latency (4 ms mean), its periodic bottom-lock
//! re-checks, water tracking, sound-speed errors beyond the scale factor, roll and pitch errors,
//! fix latency and the topside GPS's own error, EKF3's delayed fusion horizon, and its position
//! reset after a gate has rejected fixes for its timeout.
//!
//! With [`NavigationModel::Perfect`] the estimate is the truth exactly and nothing is drawn.
//! Sources of every figure are in [`params`]; [`budget`] turns a model into the cross-track
//! error a survey can expect.

pub mod budget;
pub mod filter;
pub mod params;

use nalgebra::{Rotation2, UnitQuaternion, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Serialize;

use crate::model::physics::VehicleState;
use crate::model::world::Floor;
use filter::Kf;
pub use params::{
    DvlParams, EstimatedModel, FilterParams, FixParams, HeadingParams, ImuParams, NavigationModel,
    NavigationRanges, NavigationSection, Preset, RangeSpec,
};

/// Random stream of the navigation within `environment.seed` (1: current, 2: odometry noise).
const RNG_STREAM: u64 = 3;
/// How often a DVL without bottom lock tries again, s (it keeps pinging to find the bottom).
const SEARCH_PERIOD_S: f64 = 0.1;
/// EKF3 declares dead reckoning after this long without aiding, s (`deadReckonDeclare_ms`).
const DEAD_RECKON_DECLARE_S: f64 = 1.0;

/// What is true at one instant, as the navigation's sensors see it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Truth {
    pub pos_ned_m: Vector3<f64>,
    pub vel_ned_mps: Vector3<f64>,
    /// Acceleration over the last step, m/s² (NED; kinematic, without gravity).
    pub accel_ned_mps2: Vector3<f64>,
    /// Velocity over ground in the body frame, m/s (what bottom tracking measures).
    pub vel_body_mps: Vector3<f64>,
    /// Angular rate in the body frame (p, q, r), rad/s.
    pub rate_body_rps: Vector3<f64>,
    /// Attitude, body (FRD) → NED.
    pub att: UnitQuaternion<f64>,
    /// Height of the vehicle above the floor, m (what the DVL's beams range).
    pub altitude_m: f64,
}

impl Truth {
    /// The truth of the physics state over a flat floor at earth z `floor_depth_m`, with the
    /// acceleration of the step that led to it.
    pub fn of(state: &VehicleState, accel_ned_mps2: Vector3<f64>, floor_depth_m: f64) -> Truth {
        Truth {
            pos_ned_m: state.pos_ned_m,
            vel_ned_mps: state.vel_ned_mps(),
            accel_ned_mps2,
            vel_body_mps: state.vel_body_mps(),
            rate_body_rps: state.rate_body_rps(),
            att: state.att,
            altitude_m: floor_depth_m - state.pos_ned_m.z,
        }
    }

    /// The truth of the physics state over `floor` (a world file's `[floor]`, else the
    /// vehicle file's flat `environment.floor_depth_m`): the altitude the DVL ranges is the
    /// floor under the vehicle's own position, so the world's floor sets its range mode and
    /// its bottom lock.
    pub fn over(state: &VehicleState, accel_ned_mps2: Vector3<f64>, floor: &Floor) -> Truth {
        let p = state.pos_ned_m;
        Self::of(state, accel_ned_mps2, floor.depth_at_m(p.x, p.y))
    }

    /// What an accelerometer at the body origin reads, m/s² (body FRD): the specific force
    /// Rᵀ·(a − g) with g = (0, 0, `gravity_mps2`) down, so −g on z at rest (SITL's
    /// `accel_body`, SIMSTATE's xacc/yacc/zacc).
    pub fn specific_force_body_mps2(&self, gravity_mps2: f64) -> Vector3<f64> {
        self.att.inverse() * (self.accel_ned_mps2 - Vector3::new(0.0, 0.0, gravity_mps2))
    }
}

/// How the filter is aided (EKF3's aiding states, simplified).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Aiding {
    /// `perfect`: the truth.
    Truth,
    /// A DVL report or a fix within the last second.
    Aided,
    /// No measurement for more than 1 s: predicting on the IMU alone.
    DeadReckoning,
    /// No measurement for longer than the aiding timeout: position held, velocity zero.
    Lost,
}

/// What the navigation reports: LOCAL_POSITION_NED, GLOBAL_POSITION_INT and ATTITUDE's yaw.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavEstimate {
    /// Position, m (NED); z is the pressure sensor's depth (the truth).
    pub pos_ned_m: Vector3<f64>,
    /// Velocity, m/s (NED); z from the pressure sensor's rate (the truth).
    pub vel_ned_mps: Vector3<f64>,
    pub roll_rad: f64,
    pub pitch_rad: f64,
    /// Heading, rad in −π..π.
    pub yaw_rad: f64,
    /// Estimated minus true heading, rad.
    pub heading_error_rad: f64,
    /// The filter's own horizontal position standard deviation, m (0 for `perfect`).
    pub pos_std_m: f64,
    pub aiding: Aiding,
}

impl NavEstimate {
    /// The truth as an estimate (`perfect`).
    pub fn of_truth(t: &Truth) -> NavEstimate {
        let (roll_rad, pitch_rad, yaw_rad) = t.att.euler_angles();
        NavEstimate {
            pos_ned_m: t.pos_ned_m,
            vel_ned_mps: t.vel_ned_mps,
            roll_rad,
            pitch_rad,
            yaw_rad,
            heading_error_rad: 0.0,
            pos_std_m: 0.0,
            aiding: Aiding::Truth,
        }
    }
}

/// Counts of what the sensors delivered, and the DVL's current range mode.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct NavCounters {
    /// Valid DVL velocity reports fused.
    pub dvl_reports: u64,
    /// DVL pings without bottom lock (altitude outside its range).
    pub dvl_no_lock: u64,
    /// Reports dropped as invalid (beyond the maximum velocity).
    pub dvl_invalid: u64,
    /// Acoustic fixes fused.
    pub fixes: u64,
    /// Acoustic fixes rejected by the innovation gate.
    pub fixes_rejected: u64,
    /// Range mode of the last ping with bottom lock (`None` before, or without lock).
    pub range_mode: Option<u8>,
}

/// The estimator's state.
#[derive(Debug, Clone)]
struct Estimator {
    m: EstimatedModel,
    rng: ChaCha8Rng,
    time_s: f64,
    kf: Kf,
    /// The gyro-drift part of the heading error, rad.
    drift_rad: f64,
    next_ping_s: f64,
    next_fix_s: f64,
    last_aid_s: f64,
    /// Position held while [`Aiding::Lost`].
    held: Option<Vector2<f64>>,
    /// What is reported: EKF3's output predictor.
    output: OutputPredictor,
    counters: NavCounters,
}

/// The navigation of one vehicle: `perfect`, or an estimator stepped with the physics.
#[derive(Debug, Clone)]
pub struct Navigation {
    estimator: Option<Box<Estimator>>,
}

impl Navigation {
    /// Starts at `truth` (the EKF origin is where the vehicle boots, as in SITL). `seed` is the
    /// vehicle file's `environment.seed`; the navigation draws from its own stream of it.
    pub fn new(model: &NavigationModel, seed: u64, truth: &Truth) -> Navigation {
        let NavigationModel::Estimated(m) = model else {
            return Navigation { estimator: None };
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(RNG_STREAM);
        let p = truth.pos_ned_m;
        let v = truth.vel_ned_mps;
        Navigation {
            estimator: Some(Box::new(Estimator {
                m: *m,
                rng,
                time_s: 0.0,
                kf: Kf::new(
                    Vector2::new(p.x, p.y),
                    Vector2::new(v.x, v.y),
                    m.filter.initial_position_std_m,
                    m.filter.initial_velocity_std_mps,
                ),
                drift_rad: 0.0,
                next_ping_s: 0.0,
                next_fix_s: if m.fixes.enabled {
                    1.0 / m.fixes.rate_hz
                } else {
                    f64::INFINITY
                },
                last_aid_s: 0.0,
                held: None,
                output: OutputPredictor::new(Vector2::new(p.x, p.y), Vector2::new(v.x, v.y)),
                counters: NavCounters::default(),
            })),
        }
    }

    /// Whether this is the truth (`perfect`).
    pub fn is_perfect(&self) -> bool {
        self.estimator.is_none()
    }

    /// Advances by `dt_s` to the instant of `truth`: heading drift, an IMU prediction, and the
    /// DVL reports and fixes that fall due. Does nothing for `perfect`.
    pub fn step(&mut self, truth: &Truth, dt_s: f64) {
        if let Some(e) = self.estimator.as_deref_mut() {
            e.step(truth, dt_s);
        }
    }

    /// The estimate at the instant of `truth` (the instant of the last step).
    pub fn estimate(&self, truth: &Truth) -> NavEstimate {
        match self.estimator.as_deref() {
            None => NavEstimate::of_truth(truth),
            Some(e) => e.estimate(truth),
        }
    }

    /// What the sensors delivered so far.
    pub fn counters(&self) -> NavCounters {
        self.estimator
            .as_deref()
            .map(|e| e.counters)
            .unwrap_or_default()
    }
}

fn normal(rng: &mut ChaCha8Rng) -> f64 {
    StandardNormal.sample(rng)
}

impl Estimator {
    fn heading_error_rad(&self) -> f64 {
        self.m.heading.bias_deg.to_radians() + self.drift_rad
    }

    fn step(&mut self, t: &Truth, dt_s: f64) {
        if dt_s <= 0.0 {
            return;
        }
        self.time_s += dt_s;
        let m = self.m;
        // Heading: ḋ = r − d/τ, solved exactly over the step.
        let r = m.heading.drift_deg_per_min.to_radians() / 60.0;
        let tau = m.heading.compass_time_constant_s;
        self.drift_rad = if tau > 0.0 {
            let phi = (-dt_s / tau).exp();
            self.drift_rad * phi + r * tau * (1.0 - phi)
        } else {
            self.drift_rad + r * dt_s
        };
        // The EKF rotates body-frame measurements to NED with its own heading: by the heading
        // error more than the truth does.
        let rot = Rotation2::new(self.heading_error_rad());

        // IMU: the true change of velocity plus the accelerometers' bias and noise.
        let dv_true = t.accel_ned_mps2 * dt_s;
        let b = m.imu.accel_bias_mps2;
        let bias_ned = t.att * Vector3::new(b[0], b[1], 0.0);
        let sigma_dv = m.imu.accel_noise_mps2_per_rthz * dt_s.sqrt();
        let (n1, n2) = if sigma_dv > 0.0 {
            (normal(&mut self.rng), normal(&mut self.rng))
        } else {
            (0.0, 0.0)
        };
        let dv = Vector2::new(
            dv_true.x + bias_ned.x * dt_s + sigma_dv * n1,
            dv_true.y + bias_ned.y * dt_s + sigma_dv * n2,
        );
        let q = Kf::process_density(m.filter.accel_process_noise_mps2);
        let dv_ned = rot * dv;
        self.kf.predict(dv_ned, dt_s, q);

        if self.time_s + 1e-9 >= self.next_ping_s {
            self.ping(t, &rot);
        }
        if self.time_s + 1e-9 >= self.next_fix_s {
            self.next_fix_s += 1.0 / m.fixes.rate_hz;
            if self.next_fix_s <= self.time_s {
                self.next_fix_s = self.time_s + 1.0 / m.fixes.rate_hz;
            }
            let s = m.fixes.noise_std_m;
            let (n1, n2) = (normal(&mut self.rng), normal(&mut self.rng));
            let z = Vector2::new(t.pos_ned_m.x + s * n1, t.pos_ned_m.y + s * n2);
            // EKF3: the reported accuracy, floored at EK3_POSNE_M_NSE, inside its gate.
            let fused = self.kf.update_position_gated(
                z,
                s.max(m.filter.fix_noise_floor_m),
                m.filter.position_innovation_gate_sd,
            );
            if fused.is_some() {
                self.counters.fixes += 1;
                self.aided();
            } else {
                self.counters.fixes_rejected += 1;
            }
        }

        if self.time_s - self.last_aid_s > m.filter.aiding_timeout_s {
            let held = *self.held.get_or_insert_with(|| self.kf.pos());
            self.kf.x = nalgebra::Vector4::new(held.x, held.y, 0.0, 0.0);
            // Giving up aiding resets the states, and EKF3's resets move the output predictor
            // with them (`ResetPositionNE`, `ResetVelocity` shift `storedOutput`).
            self.output = OutputPredictor::new(held, Vector2::zeros());
            return;
        }
        self.output.step(
            dv_ned,
            dt_s,
            self.kf.pos(),
            self.kf.vel(),
            m.filter.output_time_constant_s,
        );
    }

    /// A measurement was fused: the filter is aided again (a held position is let go).
    fn aided(&mut self) {
        self.last_aid_s = self.time_s;
        self.held = None;
    }

    /// One DVL ping: a velocity report if it has bottom lock and the velocity is in range.
    fn ping(&mut self, t: &Truth, rot: &Rotation2<f64>) {
        let d = self.m.dvl;
        let Some((mode, rate_hz)) = d.range_mode.select(t.altitude_m, &d) else {
            self.counters.range_mode = None;
            self.counters.dvl_no_lock += 1;
            self.next_ping_s = self.time_s + SEARCH_PERIOD_S;
            return;
        };
        self.counters.range_mode = Some(mode);
        self.next_ping_s += 1.0 / rate_hz;
        if self.next_ping_s <= self.time_s {
            self.next_ping_s = self.time_s + 1.0 / rate_hz;
        }
        let s = d.velocity_noise_std_mps;
        let noise = Vector3::new(
            normal(&mut self.rng),
            normal(&mut self.rng),
            normal(&mut self.rng),
        ) * s;
        if t.vel_body_mps.norm() > d.max_velocity_mps {
            // "velocity_valid": false; the BlueOS extension drops it.
            self.counters.dvl_invalid += 1;
            return;
        }
        // The DVL's frame is yawed by the mounting error relative to the hull.
        let mount = UnitQuaternion::from_euler_angles(0.0, 0.0, d.misalignment_deg.to_radians());
        let v_dvl = (mount.inverse() * t.vel_body_mps) * (1.0 + d.scale_factor_error) + noise;
        // The integration takes it as body velocity and rotates it with the EKF's attitude.
        let v_ned = t.att * v_dvl;
        let z = rot * Vector2::new(v_ned.x, v_ned.y);
        // The DVL reports its figure of merit; the filter weighs the report by it.
        let r_std = self.m.filter.dvl_velocity_error_mps(s);
        self.kf.update_velocity(z, r_std);
        self.counters.dvl_reports += 1;
        self.aided();
    }

    fn estimate(&self, t: &Truth) -> NavEstimate {
        let (roll_rad, pitch_rad, yaw) = t.att.euler_angles();
        let e = self.heading_error_rad();
        let since = self.time_s - self.last_aid_s;
        let aiding = if self.held.is_some() {
            Aiding::Lost
        } else if since > DEAD_RECKON_DECLARE_S {
            Aiding::DeadReckoning
        } else {
            Aiding::Aided
        };
        let (p, v) = (self.output.pos_m, self.output.vel_mps);
        NavEstimate {
            pos_ned_m: Vector3::new(p.x, p.y, t.pos_ned_m.z),
            vel_ned_mps: Vector3::new(v.x, v.y, t.vel_ned_mps.z),
            roll_rad,
            pitch_rad,
            yaw_rad: wrap_pi(yaw + e),
            heading_error_rad: e,
            pos_std_m: self.kf.pos_std_m(),
            aiding,
        }
    }
}

/// EKF3's output predictor on the horizontal axes (`NavEKF3_core::calcOutputStates`): it
/// integrates the IMU's change of velocity (trapezoidal position) and is pulled towards the
/// filter's state by EKF3's PI feedback. Per EKF update of period h EKF3 adds
/// `e·h/τ + Σe·(h/τ)²·0.1` (e the tracking error, Σe its running sum over updates); as a rate
/// that is `e/τ + 0.1·∫e dt/τ²`, which this applies over whatever step it is given. EKF3
/// compares at its delayed fusion horizon; this filter fuses without delay, so it compares
/// at the current time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OutputPredictor {
    pub pos_m: Vector2<f64>,
    pub vel_mps: Vector2<f64>,
    pos_err_integral_ms: Vector2<f64>,
    vel_err_integral_m: Vector2<f64>,
}

impl OutputPredictor {
    /// Both of EKF3's integral gains, relative to (1/τ)².
    const INTEGRAL_GAIN: f64 = 0.1;

    pub fn new(pos_m: Vector2<f64>, vel_mps: Vector2<f64>) -> OutputPredictor {
        OutputPredictor {
            pos_m,
            vel_mps,
            pos_err_integral_ms: Vector2::zeros(),
            vel_err_integral_m: Vector2::zeros(),
        }
    }

    /// Integrates `dv` (NED, m/s, the change of velocity the filter predicted with) over
    /// `dt_s`, then corrects towards the filter's `pos`/`vel` with time constant `tau_s`.
    pub fn step(
        &mut self,
        dv: Vector2<f64>,
        dt_s: f64,
        pos: Vector2<f64>,
        vel: Vector2<f64>,
        tau_s: f64,
    ) {
        let last = self.vel_mps;
        self.vel_mps += dv;
        self.pos_m += (self.vel_mps + last) * (0.5 * dt_s);
        let (ep, ev) = (pos - self.pos_m, vel - self.vel_mps);
        self.pos_err_integral_ms += ep * dt_s;
        self.vel_err_integral_m += ev * dt_s;
        let (g, gi) = (dt_s / tau_s, Self::INTEGRAL_GAIN * dt_s / (tau_s * tau_s));
        self.pos_m += ep * g + self.pos_err_integral_ms * gi;
        self.vel_mps += ev * g + self.vel_err_integral_m * gi;
    }
}

/// An angle in −π..π.
fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

#[cfg(test)]
mod tests;
