//! The sonars' parameters (`[scanning_sonar]`, `[echosounder]` of the vehicle file) and the
//! constants of the messages they fill: apart from the models, so that the vehicle file's
//! types do not import the models (which read the vehicle's state).

use serde::{Deserialize, Serialize};

/// Bins of OBSTACLE_DISTANCE.
pub const BINS: usize = 72;
/// Width of a bin, degrees (72 × 5° = the full circle).
pub const BIN_DEG: f64 = 5.0;
/// "Unknown / not used" in OBSTACLE_DISTANCE.distances.
pub const UNKNOWN_CM: u16 = u16::MAX;
/// Gradians in a revolution (the Ping360's angle unit).
pub const GRAD_PER_REV: u16 = 400;

/// The scanning sonar (section `[scanning_sonar]` of the vehicle file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScanningSonarParams {
    /// Whether the vehicle carries one (OBSTACLE_DISTANCE is sent only then).
    pub fitted: bool,
    /// Range the sonar listens to, m (Ping360: 0.75–50). 20 m: a revolution in 19 s, seen
    /// at least 10 m ahead at survey speed.
    pub range_m: f64,
    /// Nearest range it can report, m (Ping360: 0.75, unconfirmed).
    pub min_range_m: f64,
    /// Head step per ping, gradians (1–200; Ping360: 1 = 0.9°).
    pub step_grad: u16,
    /// Scanned sector centred ahead, degrees: 360 = the full circle (the Ping360's default),
    /// less = back and forth over ±sector/2.
    pub sector_deg: f64,
    /// Horizontal beam width, degrees (Ping360: 2).
    pub horizontal_beam_deg: f64,
    /// Vertical beam width, degrees (Ping360: 25, unconfirmed).
    pub vertical_beam_deg: f64,
    /// Fixed time of a ping besides listening (transmit, head move, transfer), s; derived
    /// from the 9–35 s revolutions at 1–50 m.
    pub ping_overhead_s: f64,
    /// Speed of sound, m/s (fresh water ~1480, sea water ~1500).
    pub speed_of_sound_mps: f64,
    /// Samples per ping (Ping360: 200–1200): the range quantisation is range/samples.
    pub samples: u16,
    /// Standard deviation of the range noise, m (assumed).
    pub range_noise_std_m: f64,
    /// Probability that a ping misses a real target, 0–1 (assumed).
    pub dropout_probability: f64,
    /// Probability that a ping returns a spurious echo at a random range, 0–1 (assumed).
    pub false_return_probability: f64,
    /// Where the transducer sits, body frame, m (FRD from the body origin).
    pub mount_position_m: [f64; 3],
    /// Default OBSTACLE_DISTANCE rate, Hz (SET_MESSAGE_INTERVAL changes it).
    pub publish_hz: f64,
}

impl Default for ScanningSonarParams {
    fn default() -> Self {
        Self {
            fitted: true,
            range_m: 20.0,
            min_range_m: 0.75,
            step_grad: 1,
            sector_deg: 360.0,
            horizontal_beam_deg: 2.0,
            vertical_beam_deg: 25.0,
            ping_overhead_s: 0.021,
            speed_of_sound_mps: 1500.0,
            samples: 1200,
            range_noise_std_m: 0.05,
            dropout_probability: 0.03,
            false_return_probability: 0.005,
            mount_position_m: [0.0, 0.0, 0.0],
            publish_hz: 2.0,
        }
    }
}

/// The echosounder (section `[echosounder]` of the vehicle file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EchosounderParams {
    /// Whether the vehicle carries one (DISTANCE_SENSOR is sent only then).
    pub fitted: bool,
    /// Acoustic frequency, kHz (Ping: 115). Reported only.
    pub frequency_khz: f64,
    /// Full cone angle of the beam, degrees (current Ping: 25; older: 30).
    pub beam_deg: f64,
    /// Nearest and farthest ranges it measures, m (Ping1: 0.5; current Ping: 100).
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Pings per second (BlueOS polls the Ping at 10 Hz).
    pub rate_hz: f64,
    /// Standard deviation of the range noise, m (assumed).
    pub range_noise_std_m: f64,
    /// Probability that a ping finds no echo, 0–1 (assumed).
    pub dropout_probability: f64,
    /// Where the transducer sits, body frame, m (FRD from the body origin).
    pub mount_position_m: [f64; 3],
}

impl Default for EchosounderParams {
    fn default() -> Self {
        Self {
            fitted: true,
            frequency_khz: 115.0,
            beam_deg: 25.0,
            min_range_m: 0.5,
            max_range_m: 100.0,
            rate_hz: 10.0,
            range_noise_std_m: 0.02,
            dropout_probability: 0.02,
            mount_position_m: [0.0, 0.0, 0.0],
        }
    }
}

impl ScanningSonarParams {
    /// Checks physical sense; returns the offending key (below `scanning_sonar.`) and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let key = |k: &str| format!("scanning_sonar.{k}");
        let in_range = |k: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err((key(k), format!("must be in {lo}..{hi}, got {v}")))
            }
        };
        in_range("range_m", self.range_m, 0.1, 200.0)?;
        in_range("min_range_m", self.min_range_m, 0.0, self.range_m)?;
        in_range("step_grad", f64::from(self.step_grad), 1.0, 200.0)?;
        in_range("sector_deg", self.sector_deg, self.step_deg(), 360.0)?;
        in_range("horizontal_beam_deg", self.horizontal_beam_deg, 0.0, 90.0)?;
        in_range("vertical_beam_deg", self.vertical_beam_deg, 0.0, 90.0)?;
        in_range("ping_overhead_s", self.ping_overhead_s, 0.0, 10.0)?;
        in_range(
            "speed_of_sound_mps",
            self.speed_of_sound_mps,
            1000.0,
            2000.0,
        )?;
        in_range("samples", f64::from(self.samples), 1.0, 65535.0)?;
        in_range("range_noise_std_m", self.range_noise_std_m, 0.0, 10.0)?;
        in_range("dropout_probability", self.dropout_probability, 0.0, 1.0)?;
        in_range(
            "false_return_probability",
            self.false_return_probability,
            0.0,
            1.0,
        )?;
        in_range("publish_hz", self.publish_hz, 0.01, 100.0)?;
        if !self.mount_position_m.iter().all(|x| x.is_finite()) {
            return Err((key("mount_position_m"), "must be finite".into()));
        }
        if self.range_m * 100.0 + 1.0 >= f64::from(UNKNOWN_CM) {
            return Err((key("range_m"), "must be below 655 m (cm in a u16)".into()));
        }
        Ok(())
    }

    /// Head step, degrees.
    pub fn step_deg(&self) -> f64 {
        f64::from(self.step_grad) * 360.0 / f64::from(GRAD_PER_REV)
    }

    /// Time of one ping, s: the round trip to the range and the fixed overhead.
    pub fn ping_period_s(&self) -> f64 {
        2.0 * self.range_m / self.speed_of_sound_mps + self.ping_overhead_s
    }

    /// Time of one full revolution (or one pass over the sector), s.
    pub fn sweep_period_s(&self) -> f64 {
        (self.sector_deg / self.step_deg()).round().max(1.0) * self.ping_period_s()
    }

    /// `max_distance` of OBSTACLE_DISTANCE, cm.
    pub fn max_cm(&self) -> u16 {
        (self.range_m * 100.0).round() as u16
    }

    /// `min_distance` of OBSTACLE_DISTANCE, cm.
    pub fn min_cm(&self) -> u16 {
        (self.min_range_m * 100.0).round() as u16
    }
}

impl EchosounderParams {
    /// Checks physical sense; returns the offending key (below `echosounder.`) and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        let key = |k: &str| format!("echosounder.{k}");
        let in_range = |k: &str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v >= lo && v <= hi {
                Ok(())
            } else {
                Err((key(k), format!("must be in {lo}..{hi}, got {v}")))
            }
        };
        in_range("frequency_khz", self.frequency_khz, 1.0, 10_000.0)?;
        in_range("beam_deg", self.beam_deg, 0.0, 120.0)?;
        in_range("max_range_m", self.max_range_m, 0.1, 600.0)?;
        in_range("min_range_m", self.min_range_m, 0.0, self.max_range_m)?;
        in_range("rate_hz", self.rate_hz, 0.01, 100.0)?;
        in_range("range_noise_std_m", self.range_noise_std_m, 0.0, 10.0)?;
        in_range("dropout_probability", self.dropout_probability, 0.0, 1.0)?;
        if !self.mount_position_m.iter().all(|x| x.is_finite()) {
            return Err((key("mount_position_m"), "must be finite".into()));
        }
        Ok(())
    }
}
