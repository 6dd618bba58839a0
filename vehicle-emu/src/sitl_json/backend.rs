//! The backend as a pure state machine: one servo packet in, one physics step of exactly
//! 1 / frame_rate, one answer out. No socket, no clock: [`crate::server::sitl_json`] owns
//! those.
//!
//! Rules, from SITL's side of the protocol (`SIM_JSON.cpp`):
//! - SITL sends a frame, then blocks for the answer and advances its clock by the answer's
//!   timestamp difference; `frame_count` counts the answers it accepted. So each new frame
//!   is stepped exactly once, by 1 / `frame_rate` (integrated in sub-steps no longer than the
//!   vehicle file's `integrator.rate_hz` when SITL's rate is lower).
//! - The same `frame_count` again is SITL re-sending because our answer did not arrive or
//!   could not be read (it re-sends every second while it waits): it gets the previous
//!   answer again and the physics does not move, or it would run ahead of SITL's clock.
//! - A `frame_count` lower than the last means SITL restarted: the vehicle goes back to its
//!   start and time to 0 before the frame is stepped (ArduPilot's examples do the same on
//!   `frame_number < last_SITL_frame`).
//! - A `frame_count` more than one ahead means frames were lost on the way; the frame is
//!   stepped once and the gap counted (SITL's clock only moves by what we answer).
//! - Bad datagrams are refused with a [`FrameError`] and counted; nothing changes.
//! - A physics state that is no longer finite resets the vehicle to its start (counted); the
//!   answer's timestamp goes back, which SITL reports as "Detected physics reset".
//!
//! Servo outputs reach the thrusters through `JsonBackendParams::servo_channels` (SERVO1..6
//! = motor 1..6 by default, ArduSub's vectored-frame order), then the vehicle file's T200
//! model (dead band, thrust curve, first-order lag) inside the physics step. A channel at 0
//! (no pulse: SITL's outputs before they are set up) stops its thruster.
//!
//! With a world file ([`Backend::with_world`], `vehicle-emu json --world FILE`) each physics
//! sub-step is followed by the emulator's contact constraint (`model::surroundings`, the
//! same code as `Sim::step`): the hull stops at the obstacles and the floor, each contact
//! is counted and logged as a warning with the emulator's "SIM: contact ..." text, and the
//! world's floor (if it has one) is the floor of the physics and of `rng_1`. The answer's
//! acceleration is taken after the constraint, so the IMU feels a stop at a wall. Without a
//! world nothing of this runs.

use nalgebra::Vector3;
use serde::Serialize;

use crate::model::environment::Environment;
use crate::model::params::VehicleParams;
use crate::model::physics::{Model, VehicleState};
use crate::model::surroundings::Surroundings;
use crate::model::world::{ContactEvent, World};
use crate::sitl_json::frame::{self, FrameError, ServoFrame};
use crate::sitl_json::params::JsonBackendParams;
use crate::sitl_json::state::{SensorAnswer, rangefinder_range_m};

/// Neutral pulse given to a thruster whose channel carries no pulse, µs.
const NO_PULSE_NEUTRAL_US: u16 = 1500;

/// What the backend did with one datagram.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Handled {
    /// A new frame: stepped once, answered.
    Stepped,
    /// `frame_count` went back: the vehicle was reset to its start, then the frame stepped.
    Restarted { previous_frame: u32 },
    /// The frame already answered: the same answer again, no step.
    Duplicate,
    /// The physics became non-finite: the vehicle was reset to its start and the start
    /// answered (timestamp 0).
    PhysicsReset,
}

/// Counters of everything the backend saw.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct BackendCounters {
    /// Datagrams handed in.
    pub datagrams: u64,
    /// Frames stepped (each one physics step of 1 / frame_rate).
    pub frames_stepped: u64,
    /// Frames answered again without a step.
    pub duplicates: u64,
    /// Frames missing between two consecutive ones (summed gaps).
    pub frames_missed: u64,
    /// SITL restarts followed (frame_count back, or a new sender).
    pub restarts: u64,
    /// Resets after a non-finite physics state.
    pub physics_resets: u64,
    /// Refused: shorter than a packet.
    pub rejected_short: u64,
    /// Refused: neither magic.
    pub rejected_magic: u64,
    /// Refused: a magic with the other length.
    pub rejected_length: u64,
    /// Refused: frame_rate 0.
    pub rejected_frame_rate: u64,
    /// 16-channel frames when a thruster is mapped above SERVO16 (that thruster stopped).
    pub frames_missing_channels: u64,
    /// 32-channel frames received.
    pub frames_32: u64,
}

impl BackendCounters {
    /// Datagrams refused, all reasons.
    pub fn rejected(&self) -> u64 {
        self.rejected_short + self.rejected_magic + self.rejected_length + self.rejected_frame_rate
    }

    fn count(&mut self, e: &FrameError) {
        match e {
            FrameError::Short { .. } => self.rejected_short += 1,
            FrameError::WrongMagic { .. } => self.rejected_magic += 1,
            FrameError::WrongLength { .. } => self.rejected_length += 1,
            FrameError::ZeroFrameRate { .. } => self.rejected_frame_rate += 1,
        }
    }
}

/// The JSON physics backend.
#[derive(Debug, Clone)]
pub struct Backend {
    vehicle: VehicleParams,
    params: JsonBackendParams,
    servo_index: [usize; 6],
    rangefinder_body_m: Vector3<f64>,
    model: Model,
    env: Environment,
    start: VehicleState,
    state: VehicleState,
    time_s: f64,
    last_frame: Option<u32>,
    pwm_us: [u16; 6],
    answer: SensorAnswer,
    datagram: Vec<u8>,
    counters: BackendCounters,
    /// The world file's obstacles and floor, with the contacts (None: open water, the
    /// vehicle file's floor, no contact watched).
    surroundings: Option<Surroundings>,
}

impl Backend {
    /// A backend for a validated vehicle file and backend parameters.
    pub fn new(vehicle: VehicleParams, params: JsonBackendParams) -> Self {
        let model = Model::new(&vehicle);
        let env = Environment::new(&vehicle.environment);
        let start = VehicleState::at_rest(
            Vector3::new(0.0, 0.0, params.start_depth_m),
            params.start_heading_deg.to_radians(),
        );
        let mut b = Backend {
            servo_index: params.servo_index(),
            rangefinder_body_m: Vector3::from(params.rangefinder_position_m),
            vehicle,
            params,
            model,
            env,
            start,
            state: start,
            time_s: 0.0,
            last_frame: None,
            pwm_us: [NO_PULSE_NEUTRAL_US; 6],
            answer: SensorAnswer::with_accel(0.0, &start, &Vector3::zeros(), 0.0, None),
            datagram: Vec::with_capacity(512),
            counters: BackendCounters::default(),
            surroundings: None,
        };
        b.answer_start();
        b
    }

    /// A backend whose vehicle moves in `world` (None: as [`Self::new`]). Errors if the
    /// start position lies inside one of its obstacles.
    pub fn with_world(
        vehicle: VehicleParams,
        params: JsonBackendParams,
        world: Option<World>,
    ) -> anyhow::Result<Self> {
        let mut b = Self::new(vehicle, params);
        let Some(world) = world else {
            return Ok(b);
        };
        let s = Surroundings::new(Some(world), &b.vehicle, 0.0);
        let p = b.start.pos_ned_m;
        if let Some(k) = s.inside_obstacle([p.x, p.y, p.z]) {
            anyhow::bail!(
                "world {}: the vehicle starts at ({:.2}, {:.2}, {:.2}) inside obstacle {k}; move the obstacle or the vehicle's start",
                s.world().source,
                p.x,
                p.y,
                p.z
            );
        }
        b.surroundings = Some(s);
        b.answer_start();
        Ok(b)
    }

    /// Handles one datagram from SITL. On success the answer to send back is [`Self::answer`].
    pub fn handle(&mut self, datagram: &[u8]) -> Result<Handled, FrameError> {
        match frame::decode(datagram) {
            Ok(f) => Ok(self.handle_frame(&f)),
            Err(e) => {
                self.reject(&e);
                Err(e)
            }
        }
    }

    /// Counts a datagram that did not decode.
    pub fn reject(&mut self, e: &FrameError) {
        self.counters.datagrams += 1;
        self.counters.count(e);
    }

    /// Handles one decoded frame.
    pub fn handle_frame(&mut self, f: &ServoFrame) -> Handled {
        self.counters.datagrams += 1;
        if f.channels == 32 {
            self.counters.frames_32 += 1;
        }
        let mut outcome = Handled::Stepped;
        match self.last_frame {
            Some(last) if f.frame_count == last => {
                self.counters.duplicates += 1;
                return Handled::Duplicate;
            }
            Some(last) if f.frame_count < last => {
                tracing::info!(
                    previous_frame = last,
                    frame = f.frame_count,
                    "SITL restarted (frame_count went back): vehicle reset to its start"
                );
                self.reset();
                self.counters.restarts += 1;
                outcome = Handled::Restarted {
                    previous_frame: last,
                };
            }
            Some(last) if f.frame_count > last.wrapping_add(1) => {
                self.counters.frames_missed += u64::from(f.frame_count - last - 1);
            }
            _ => {}
        }
        self.last_frame = Some(f.frame_count);
        self.set_pwm(f);
        let dt_s = 1.0 / f64::from(f.frame_rate_hz);
        if !self.step(dt_s) {
            tracing::error!(
                time_s = self.time_s,
                "physics state not finite: vehicle reset to its start"
            );
            self.counters.physics_resets += 1;
            self.reset();
            self.last_frame = Some(f.frame_count);
            return Handled::PhysicsReset;
        }
        self.counters.frames_stepped += 1;
        outcome
    }

    /// The vehicle back at its start, time 0, the environment re-seeded; the next frame of any
    /// count is stepped (a new SITL, e.g. from another address).
    pub fn restart(&mut self) {
        self.reset();
        self.counters.restarts += 1;
    }

    fn reset(&mut self) {
        self.state = self.start;
        self.env = Environment::new(&self.vehicle.environment);
        self.time_s = 0.0;
        self.last_frame = None;
        self.pwm_us = [NO_PULSE_NEUTRAL_US; 6];
        self.answer_start();
    }

    fn answer_start(&mut self) {
        let rng = self.rangefinder();
        self.answer = SensorAnswer::with_accel(
            self.time_s,
            &self.state,
            &Vector3::zeros(),
            self.vehicle.rigid_body.gravity_mps2,
            rng,
        );
        self.answer.write_datagram(&mut self.datagram);
    }

    fn set_pwm(&mut self, f: &ServoFrame) {
        let mut missing = false;
        for (pwm, &idx) in self.pwm_us.iter_mut().zip(&self.servo_index) {
            let p = if idx < f.channels { f.pwm_us[idx] } else { 0 };
            missing |= idx >= f.channels;
            *pwm = if p == 0 { NO_PULSE_NEUTRAL_US } else { p };
        }
        if missing {
            self.counters.frames_missing_channels += 1;
        }
    }

    fn rangefinder(&self) -> Option<f64> {
        self.params.rangefinder.then(|| {
            rangefinder_range_m(&self.state, &self.rangefinder_body_m, self.floor_depth_m())
        })
    }

    /// Earth-frame z of the floor under the vehicle: the world's, else the vehicle file's.
    fn floor_depth_m(&self) -> f64 {
        match &self.surroundings {
            Some(s) => s.floor_depth_under(&self.state),
            None => self.env.sample().floor_depth_m,
        }
    }

    /// One frame of `dt_s`; false if the state stopped being finite.
    fn step(&mut self, dt_s: f64) -> bool {
        let before = self.state;
        let max_h = self.model.dt_s();
        let n = ((dt_s / max_h) - 1e-9).ceil().max(1.0) as u32;
        let h = dt_s / f64::from(n);
        for i in 1..=n {
            let mut sample = self.env.sample();
            let Some(surroundings) = self.surroundings.as_mut() else {
                self.state = self.model.step(&self.state, &self.pwm_us, &sample, h);
                self.env.advance(h);
                continue;
            };
            sample.floor_depth_m = surroundings.floor_depth_under(&self.state);
            let sub_before = self.state;
            self.state = self.model.step(&sub_before, &self.pwm_us, &sample, h);
            self.env.advance(h);
            let t_s = self.time_s + h * f64::from(i);
            for e in surroundings.contact(&sub_before, &mut self.state, t_s) {
                tracing::warn!(
                    time_s = e.time_s,
                    speed_mps = e.speed_mps,
                    "{}",
                    e.statustext()
                );
            }
        }
        self.time_s += dt_s;
        let rng = self.rangefinder();
        self.answer = SensorAnswer::after_frame(
            self.time_s,
            &before,
            &self.state,
            dt_s,
            self.vehicle.rigid_body.gravity_mps2,
            rng,
        );
        if !self.answer.is_finite() {
            return false;
        }
        self.answer.write_datagram(&mut self.datagram);
        true
    }

    /// The datagram answering the last frame (the start state before any).
    pub fn answer(&self) -> &[u8] {
        &self.datagram
    }

    /// The last answer as numbers.
    pub fn sensors(&self) -> &SensorAnswer {
        &self.answer
    }

    /// The vehicle's state now (the truth).
    pub fn state(&self) -> &VehicleState {
        &self.state
    }

    /// Physics time, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// The last frame answered.
    pub fn last_frame(&self) -> Option<u32> {
        self.last_frame
    }

    /// The six thruster pulses of the last frame, µs.
    pub fn pwm_us(&self) -> [u16; 6] {
        self.pwm_us
    }

    pub fn counters(&self) -> &BackendCounters {
        &self.counters
    }

    /// Contacts with the world since start (restarts included; 0 without a world).
    pub fn contacts(&self) -> u64 {
        self.surroundings
            .as_ref()
            .map_or(0, |s| s.contacts().count())
    }

    /// The first contact events (the summary's list).
    pub fn contact_events(&self) -> &[ContactEvent] {
        self.surroundings
            .as_ref()
            .map_or(&[], |s| s.contacts().events())
    }

    pub fn params(&self) -> &JsonBackendParams {
        &self.params
    }

    pub fn vehicle(&self) -> &VehicleParams {
        &self.vehicle
    }

    /// Puts the vehicle in a given state (tests of known motions).
    pub fn set_state(&mut self, s: VehicleState) {
        self.state = s;
        self.answer_start();
    }
}

#[cfg(test)]
mod tests;
