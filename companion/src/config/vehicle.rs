//! `[vehicle]` and `[vehicle.actuator]` of a mission file: which vehicle, how to talk to it, the survey depth,
//! and the thruster model the companion inverts (`crate::control::actuator`).

use crate::config::check;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use vehicle_emu::model::thrusters::T200Params;

/// Which MAVLink message carries the setpoints (`[vehicle] setpoint`; encoded by `crate::link::setpoint`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SetpointKind {
    /// MANUAL_CONTROL, scaled by the vehicle's pilot gain so the vehicle receives exactly τ.
    #[default]
    ManualControl,
    /// RC_CHANNELS_OVERRIDE, ch5 forward, ch6 lateral, ch3 throttle at 1500 + 400·τ µs.
    RcOverride,
}

/// Survey depth when nothing else is said, m: deep enough to be clear of the surface and its waves (the
/// BlueROV2 floats with its centre 0.13–0.16 m deep), shallow enough for a harbour or a pool.
pub const DEFAULT_SURVEY_DEPTH_M: f64 = 2.0;

/// Shallower than this is "at the surface": refused unless `allow_surface`.
pub const SURFACE_DEPTH_M: f64 = 0.5;

/// Deepest survey depth accepted, m: the BlueROV2's rated depth is 100 m (300 m with the aluminium tubes).
pub const MAX_DEPTH_M: f64 = 300.0;

/// `[vehicle]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSection {
    /// MAVLink endpoint of a real or simulated vehicle (`udpin:ADDR:PORT`, `udpout:HOST:PORT`); absent = the
    /// embedded emulator on loopback (`--connect`).
    pub connect: Option<String>,
    /// Dive to this depth before flying, m (positive down), in [0, 300]. Default [`DEFAULT_SURVEY_DEPTH_M`];
    /// absent (only with `allow_surface`) flies where the vehicle is (`--depth`).
    pub depth_m: Option<f64>,
    /// Allow a survey shallower than [`SURFACE_DEPTH_M`], or at the vehicle's current depth when `depth_m`
    /// is absent. Default false: a survey is never flown at the surface by accident (`--allow-surface`).
    pub allow_surface: bool,
    /// Thruster compensation and the vehicle model it uses (`[vehicle.actuator]`).
    pub actuator: ActuatorParams,
    /// Our GCS system id, 1..=255: ArduSub obeys only `SYSID_MYGCS`, default 255 (`--gcs-sysid`).
    pub gcs_sysid: u8,
    /// The message that carries the setpoints: "manual-control" (default, what a pilot's joystick sends)
    /// or "rc-override" (`--setpoint`).
    pub setpoint: SetpointKind,
    /// Control rate requested from the vehicle (LOCAL_POSITION_NED, ATTITUDE), Hz, in (0, 400]. Default 20:
    /// the rate the paper's controller was tuned at, well inside ArduSub's 400 Hz loop (`--rate`).
    pub control_rate_hz: f64,
}

impl Default for VehicleSection {
    fn default() -> Self {
        VehicleSection {
            connect: None,
            depth_m: Some(DEFAULT_SURVEY_DEPTH_M),
            allow_surface: false,
            actuator: ActuatorParams::default(),
            gcs_sysid: 255,
            setpoint: SetpointKind::ManualControl,
            control_rate_hz: 20.0,
        }
    }
}

impl VehicleSection {
    /// Checks the ranges in the field docs and the surface rule; names the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.gcs_sysid == 0 {
            return Err(
                "vehicle.gcs_sysid must be in 1..=255 (0 is MAVLink's broadcast id), got 0".into(),
            );
        }
        check::positive_at_most(
            "vehicle",
            "control_rate_hz",
            self.control_rate_hz,
            400.0,
            "Hz",
        )?;
        if let Some(c) = &self.connect {
            c.parse::<mavedge::Endpoint>()
                .map_err(|e| format!("vehicle.connect = {c:?}: {e}"))?;
        }
        check_depth(self)
    }
}

/// A survey at the surface only when asked for.
pub fn check_depth(v: &VehicleSection) -> Result<(), String> {
    match v.depth_m {
        Some(d) if !(d.is_finite() && (0.0..=MAX_DEPTH_M).contains(&d)) => Err(format!(
            "[vehicle] depth_m = {d}: must be a depth in metres, positive down, at most {MAX_DEPTH_M}"
        )),
        Some(d) if d < SURFACE_DEPTH_M && !v.allow_surface => Err(format!(
            "[vehicle] depth_m = {d} m flies the survey at the surface (shallower than \
             {SURFACE_DEPTH_M} m); set allow_surface = true if that is meant"
        )),
        None if !v.allow_surface => Err(
            "[vehicle] has no depth_m: the survey would be flown at whatever depth the vehicle \
             is (at the surface after launch); give depth_m or set allow_surface = true"
                .into(),
        ),
        _ => Ok(()),
    }
}

/// Whether the companion compensates the thrusters' dead band and curve.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Compensation {
    /// Compensate with the model, minus what the firmware reports compensating itself (the vehicle
    /// parameter `MOT_DZ_PWM`, `crate::control::actuator::FIRMWARE_DEAD_BAND_PARAM`, absent on upstream
    /// ArduSub).
    #[default]
    Auto,
    /// Compensate with the model, whatever the firmware does.
    On,
    /// Send τ as the axis demand, as upstream ArduSub expects of a pilot.
    Off,
}

/// `[vehicle.actuator]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorParams {
    /// Dead-band and curve compensation: "auto" (default), "on", "off" (`--compensation`).
    pub compensation: Compensation,
    /// Vehicle parameter file whose `[t200]`, `[[thrusters]]` and `[mixer]` describe the real vehicle,
    /// relative to the mission file; absent = the compiled-in BlueROV2 (equal to
    /// `params/vehicle/bluerov2.toml`).
    pub vehicle: Option<PathBuf>,
    /// Replaces the vehicle's `[t200]` (keys left out take the T200 defaults), e.g. the dead band measured on
    /// your own ESCs; absent = the vehicle file's.
    pub t200: Option<T200Params>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn depth_and_numbers_are_checked_by_key() {
        assert!(VehicleSection::default().validate().is_ok());
        let v = VehicleSection {
            depth_m: Some(0.2),
            ..VehicleSection::default()
        };
        assert!(v.validate().unwrap_err().contains("allow_surface"));
        let v = VehicleSection {
            depth_m: None,
            allow_surface: true,
            ..VehicleSection::default()
        };
        assert!(v.validate().is_ok());
        let v = VehicleSection {
            control_rate_hz: 0.0,
            ..VehicleSection::default()
        };
        assert!(
            v.validate()
                .unwrap_err()
                .contains("vehicle.control_rate_hz")
        );
        let v = VehicleSection {
            connect: Some("tcp:1.2.3.4".into()),
            ..VehicleSection::default()
        };
        assert!(v.validate().unwrap_err().contains("vehicle.connect"));
        let v = VehicleSection {
            gcs_sysid: 0,
            ..VehicleSection::default()
        };
        assert!(v.validate().unwrap_err().contains("vehicle.gcs_sysid"));
    }
}
