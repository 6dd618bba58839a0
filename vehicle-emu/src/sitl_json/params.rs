//! Parameters of the JSON backend (`params/sitl/json.toml`, section `[json]`): how SITL's
//! servo outputs reach the six thrusters, where the vehicle starts, the down rangefinder and
//! the silence warning. The vehicle itself (mass, hydrodynamics, T200s, currents) is the
//! vehicle file, as for the emulator.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The file: one section.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JsonBackendFile {
    pub json: JsonBackendParams,
}

/// How the backend maps SITL onto the vehicle model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct JsonBackendParams {
    /// SERVOn (1-based, 1..=32) that drives each thruster of the vehicle file, in its order
    /// (motor 1..6). Default 1..6: ArduSub's SERVO1..6_FUNCTION are Motor1..6 (33..38), and
    /// AP_Motors6DOF's vectored frame numbers its motors as the vehicle file does (the same
    /// order as SITL's own `SIM_Submarine` thruster table, servo 0..5 = motor 1..6).
    pub servo_channels: [u8; 6],
    /// Depth of the body origin at start and after a SITL restart, m (≥ 0). 0: at the
    /// surface, where a BlueROV2 boots; ArduSub zeroes its depth sensor at boot, so a vehicle
    /// started deeper reads that depth as 0.
    pub start_depth_m: f64,
    /// Heading at start, degrees (0 = north, clockwise).
    pub start_heading_deg: f64,
    /// Send a down rangefinder as `rng_1` (SITL's rangefinder 1, RNGFND1_TYPE = 100): the
    /// distance along the body's z axis from `rangefinder_position_m` to the floor.
    pub rangefinder: bool,
    /// Where the rangefinder sits in the body frame, m (FRD). Default the centre of the hull's
    /// bottom, half the 0.254 m hull height below the CG.
    pub rangefinder_position_m: [f64; 3],
    /// Wall seconds without a servo packet after which the backend says SITL is silent
    /// (once; again when it comes back). SITL re-sends its frame every second while it waits,
    /// so 5 s of silence means it stopped. > 0.
    pub silence_warning_s: f64,
}

impl Default for JsonBackendParams {
    fn default() -> Self {
        Self {
            servo_channels: [1, 2, 3, 4, 5, 6],
            start_depth_m: 0.0,
            start_heading_deg: 0.0,
            rangefinder: true,
            rangefinder_position_m: [0.0, 0.0, 0.127],
            silence_warning_s: 5.0,
        }
    }
}

/// Why a backend parameter file was rejected; names the file and the key.
#[derive(Debug, thiserror::Error)]
pub enum JsonParamsError {
    #[error("cannot read JSON backend parameters {path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("invalid JSON backend parameters {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("invalid JSON backend parameters {path}: `json.{key}` {reason}")]
    Invalid {
        path: PathBuf,
        key: String,
        reason: String,
    },
}

/// Reads and validates a backend parameter file; missing keys take the defaults.
pub fn load(path: impl AsRef<Path>) -> Result<JsonBackendParams, JsonParamsError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| JsonParamsError::Io {
        path: path.to_owned(),
        source,
    })?;
    from_toml_str(&text, path)
}

/// Parses and validates TOML text; `origin` names it in errors.
pub fn from_toml_str(
    text: &str,
    origin: impl AsRef<Path>,
) -> Result<JsonBackendParams, JsonParamsError> {
    let path = origin.as_ref();
    let f: JsonBackendFile = toml::from_str(text).map_err(|e| JsonParamsError::Parse {
        path: path.to_owned(),
        message: e.to_string(),
    })?;
    f.json
        .validate()
        .map_err(|(key, reason)| JsonParamsError::Invalid {
            path: path.to_owned(),
            key,
            reason,
        })?;
    Ok(f.json)
}

impl JsonBackendParams {
    /// Checks the values; returns the offending key and why.
    pub fn validate(&self) -> Result<(), (String, String)> {
        for (i, &c) in self.servo_channels.iter().enumerate() {
            if !(1..=32).contains(&c) {
                return Err((
                    format!("servo_channels[{i}]"),
                    format!("must be a servo output 1..32, got {c}"),
                ));
            }
            if let Some(j) = self.servo_channels[..i].iter().position(|&o| o == c) {
                return Err((
                    format!("servo_channels[{i}]"),
                    format!("SERVO{c} already drives thruster {}", j + 1),
                ));
            }
        }
        if !(self.start_depth_m.is_finite() && self.start_depth_m >= 0.0) {
            return Err((
                "start_depth_m".into(),
                format!("must be a depth ≥ 0 m, got {}", self.start_depth_m),
            ));
        }
        if !self.start_heading_deg.is_finite() {
            return Err((
                "start_heading_deg".into(),
                format!("must be finite, got {}", self.start_heading_deg),
            ));
        }
        if !self.rangefinder_position_m.iter().all(|x| x.is_finite()) {
            return Err((
                "rangefinder_position_m".into(),
                format!("must be finite, got {:?}", self.rangefinder_position_m),
            ));
        }
        if !(self.silence_warning_s.is_finite() && self.silence_warning_s > 0.0) {
            return Err((
                "silence_warning_s".into(),
                format!("must be > 0 s, got {}", self.silence_warning_s),
            ));
        }
        Ok(())
    }

    /// The 0-based index into SITL's servo array of each thruster.
    pub fn servo_index(&self) -> [usize; 6] {
        self.servo_channels.map(|c| usize::from(c) - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_file_equals_defaults() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../params/sitl/json.toml");
        assert_eq!(load(&path).unwrap(), JsonBackendParams::default());
        assert!(JsonBackendParams::default().validate().is_ok());
    }

    #[test]
    fn bad_values_name_the_file_and_key() {
        let e = from_toml_str("[json]\nservo_channels = [1, 2, 3, 4, 5, 5]\n", "j.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("j.toml") && e.contains("json.servo_channels[5]"),
            "{e}"
        );
        assert!(e.contains("SERVO5 already drives thruster 5"), "{e}");
        let e = from_toml_str("[json]\nservo_channels = [0, 2, 3, 4, 5, 6]\n", "j.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("servo_channels[0]") && e.contains("1..32"),
            "{e}"
        );
        let e = from_toml_str("[json]\nstart_depth_m = -1.0\n", "j.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("json.start_depth_m"), "{e}");
        let e = from_toml_str("[json]\nsilence_warning_s = 0\n", "j.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("json.silence_warning_s"), "{e}");
        let e = from_toml_str("[json]\nport = 9002\n", "j.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("j.toml") && e.contains("port"), "{e}");
        let e = load("/nonexistent/json.toml").unwrap_err().to_string();
        assert!(e.contains("/nonexistent/json.toml"), "{e}");
    }

    #[test]
    fn servo_index_is_zero_based() {
        let p = JsonBackendParams {
            servo_channels: [9, 10, 11, 12, 13, 14],
            ..Default::default()
        };
        assert!(p.validate().is_ok());
        assert_eq!(p.servo_index(), [8, 9, 10, 11, 12, 13]);
    }
}
