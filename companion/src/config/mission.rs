//! Mission files (`params/missions/*.toml`): which workspace, how to plan it, which
//! controller, which vehicle. `companion mission` plans and flies one; with no vehicle
//! endpoint it starts our emulator in-process on loopback.
//!
//! ```toml
//! workspace = "../workspaces/fig8-left.toml"  # relative to this file, else to the repo
//! [planner]                                   # planner::pipeline::PlanOptions
//! [controller]
//! path = "../controller/ppc.toml"             # and/or inline [controller.ppc], [controller.guidance], [controller.filter]
//! [vehicle]
//! # connect = "udpin:0.0.0.0:14550"           # absent: the embedded emulator
//! depth_m = 2.0
//! gcs_sysid = 255
//! setpoint = "manual-control"
//! [emulator]
//! speedup = 1.0
//! current_ned_mps = [0.0, 0.0]
//! ```

use crate::config::controller::{ControllerConfig, GuidanceParams, PpcParams};
use crate::link::SetpointKind;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[controller]`: a parameter file and/or inline sections that replace its sections.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerSection {
    /// Controller parameter file; default `params/controller/ppc.toml` of the repo.
    pub path: Option<PathBuf>,
    pub ppc: Option<PpcParams>,
    pub guidance: Option<GuidanceParams>,
    /// Replaces the file's `[filter]` (the measurement filter, `control::filter`).
    pub filter: Option<crate::control::filter::FilterParams>,
}

/// Survey depth when nothing else is said, m: deep enough to be clear of the surface and
/// its waves (the BlueROV2 floats with its centre 0.13–0.16 m deep), shallow enough for a
/// harbour or a pool.
pub const DEFAULT_SURVEY_DEPTH_M: f64 = 2.0;

/// Shallower than this is "at the surface": refused unless `allow_surface`.
pub const SURFACE_DEPTH_M: f64 = 0.5;

/// `[vehicle]`.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleSection {
    /// MAVLink endpoint of a real or simulated vehicle; `None` = the embedded emulator.
    pub connect: Option<String>,
    /// Dive to this depth (m, positive down) before flying. Default
    /// [`DEFAULT_SURVEY_DEPTH_M`]; `None` (or absent with `allow_surface`) flies where the
    /// vehicle is.
    pub depth_m: Option<f64>,
    /// Allow a survey shallower than [`SURFACE_DEPTH_M`] (or at the vehicle's current depth
    /// when `depth_m` is unset). A survey is never flown at the surface by accident.
    pub allow_surface: bool,
    /// Thruster compensation and the vehicle model it uses (`[vehicle.actuator]`).
    pub actuator: crate::control::actuator::ActuatorParams,
    /// Our GCS system id (ArduSub's SYSID_MYGCS, default 255).
    pub gcs_sysid: u8,
    pub setpoint: SetpointKind,
    /// Control rate requested from the vehicle (LOCAL_POSITION_NED, ATTITUDE), Hz.
    pub control_rate_hz: f64,
    /// Wait this long (s, wall clock) for the vehicle's position estimate.
    pub position_timeout_s: f64,
}

impl Default for VehicleSection {
    fn default() -> Self {
        VehicleSection {
            connect: None,
            depth_m: Some(DEFAULT_SURVEY_DEPTH_M),
            allow_surface: false,
            actuator: crate::control::actuator::ActuatorParams::default(),
            gcs_sysid: 255,
            setpoint: SetpointKind::ManualControl,
            control_rate_hz: 20.0,
            position_timeout_s: 120.0,
        }
    }
}

/// `[emulator]`: only used when no vehicle endpoint is given.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EmulatorSection {
    /// Simulated seconds per wall second.
    pub speedup: f64,
    /// Water current, m/s, (north, east).
    pub current_ned_mps: [f64; 2],
    /// Extra endpoint the emulator also streams to (e.g. MAVProxy or pymavlink watching),
    /// like `udpout:127.0.0.1:14560`.
    pub extra_out: Option<String>,
}

impl Default for EmulatorSection {
    fn default() -> Self {
        EmulatorSection {
            speedup: 1.0,
            current_ned_mps: [0.0, 0.0],
            extra_out: None,
        }
    }
}

/// A mission file.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    pub workspace: PathBuf,
    #[serde(default)]
    pub planner: toml::Table,
    #[serde(default)]
    pub controller: ControllerSection,
    #[serde(default)]
    pub vehicle: VehicleSection,
    #[serde(default)]
    pub emulator: EmulatorSection,
    #[serde(default)]
    pub watchdog: crate::control::WatchdogParams,
}

/// A mission with its paths resolved and its controller loaded.
#[derive(Debug, Clone)]
pub struct Mission {
    pub source: PathBuf,
    pub workspace_path: PathBuf,
    pub planner: toml::Table,
    pub controller: ControllerConfig,
    pub controller_path: PathBuf,
    pub vehicle: VehicleSection,
    pub emulator: EmulatorSection,
    pub watchdog: crate::control::WatchdogParams,
    /// The vehicle model of `[vehicle.actuator]` (its `[t200]` override applied).
    pub actuator_vehicle: vehicle_emu::model::params::VehicleParams,
}

/// The repository root: the folder holding `params/` above the crate.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .map(Path::to_path_buf)
        .unwrap_or_else(|| PathBuf::from("."))
}

/// Resolves `p` relative to `base_dir` if it exists there, else to the current folder,
/// else to the repository root.
pub fn resolve(p: &Path, base_dir: &Path) -> PathBuf {
    if p.is_absolute() {
        return p.to_path_buf();
    }
    for cand in [base_dir.join(p), p.to_path_buf(), repo_root().join(p)] {
        if cand.exists() {
            return cand;
        }
    }
    base_dir.join(p)
}

#[derive(Debug, thiserror::Error)]
pub enum MissionError {
    #[error("cannot read mission {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("invalid mission {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("mission {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    #[error(transparent)]
    Controller(#[from] crate::config::controller::ParamsError),
}

/// Is this TOML a mission (has `workspace = ...`) rather than a workspace?
pub fn is_mission_text(text: &str) -> bool {
    toml::from_str::<toml::Table>(text)
        .map(|t| t.get("workspace").is_some_and(|v| v.is_str()))
        .unwrap_or(false)
}

impl Mission {
    /// Loads a mission file, or wraps a workspace file in a default mission.
    pub fn load(path: &Path) -> Result<Mission, MissionError> {
        let text = std::fs::read_to_string(path).map_err(|source| MissionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let base = path.parent().unwrap_or(Path::new("."));
        let file: MissionFile = if is_mission_text(&text) {
            toml::from_str(&text).map_err(|e| MissionError::Parse {
                path: path.to_path_buf(),
                message: e.to_string(),
            })?
        } else {
            // A bare workspace (TOML or GeoJSON): the defaults mission's sections.
            defaults_for(path)?
        };
        let workspace_path = resolve(&file.workspace, base);
        if !workspace_path.exists() {
            return Err(MissionError::Invalid {
                path: path.to_path_buf(),
                message: format!(
                    "workspace '{}' not found (looked beside the mission file, in the current folder and in the repository)",
                    file.workspace.display()
                ),
            });
        }
        let controller_path = match &file.controller.path {
            Some(p) => resolve(p, base),
            None => repo_root().join("params/controller/ppc.toml"),
        };
        let mut controller = if controller_path.exists() {
            crate::config::controller::load(&controller_path)?
        } else if file.controller.path.is_some() {
            return Err(MissionError::Invalid {
                path: path.to_path_buf(),
                message: format!("controller file '{}' not found", controller_path.display()),
            });
        } else {
            ControllerConfig::default()
        };
        if let Some(p) = file.controller.ppc {
            controller.ppc = p;
        }
        if let Some(f) = file.controller.filter {
            controller.filter = f;
        }
        if let Some(g) = file.controller.guidance {
            controller.guidance = g;
        }
        controller
            .validate()
            .map_err(|message| MissionError::Invalid {
                path: path.to_path_buf(),
                message: format!("[controller]: {message}"),
            })?;
        if !(file.emulator.speedup > 0.0 && file.emulator.speedup.is_finite()) {
            return Err(MissionError::Invalid {
                path: path.to_path_buf(),
                message: format!(
                    "[emulator] speedup = {} must be positive",
                    file.emulator.speedup
                ),
            });
        }
        let invalid = |message: String| MissionError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        file.watchdog
            .validate()
            .map_err(|m| invalid(format!("[watchdog]: {m}")))?;
        check_depth(&file.vehicle).map_err(invalid)?;
        let actuator_vehicle = load_actuator_vehicle(&file.vehicle.actuator, base)
            .map_err(|m| invalid(format!("[vehicle.actuator]: {m}")))?;
        Ok(Mission {
            source: path.to_path_buf(),
            workspace_path,
            planner: file.planner,
            controller,
            controller_path,
            vehicle: file.vehicle,
            emulator: file.emulator,
            watchdog: file.watchdog,
            actuator_vehicle,
        })
    }
}

/// `params/missions/defaults.toml`: the sections a bare workspace is flown with.
pub fn defaults_path() -> PathBuf {
    repo_root().join("params/missions/defaults.toml")
}

/// The defaults mission for the workspace `path` (the built-in defaults if the file is
/// missing).
pub fn defaults_for(path: &Path) -> Result<MissionFile, MissionError> {
    let dp = defaults_path();
    let mut table: toml::Table = match std::fs::read_to_string(&dp) {
        Ok(t) => toml::from_str(&t).map_err(|e| MissionError::Parse {
            path: dp.clone(),
            message: e.to_string(),
        })?,
        Err(_) => toml::Table::new(),
    };
    table.insert(
        "workspace".into(),
        toml::Value::String(path.to_string_lossy().into_owned()),
    );
    let mut file: MissionFile =
        toml::Value::Table(table)
            .try_into()
            .map_err(|e: toml::de::Error| MissionError::Parse {
                path: dp.clone(),
                message: e.to_string(),
            })?;
    // The defaults' own paths are relative to the defaults file, not to the workspace.
    let dir = dp.parent().unwrap_or(Path::new("."));
    if let Some(c) = &file.controller.path {
        file.controller.path = Some(resolve(c, dir));
    }
    if let Some(v) = &file.vehicle.actuator.vehicle {
        file.vehicle.actuator.vehicle = Some(resolve(v, dir));
    }
    Ok(file)
}

/// A survey at the surface only when asked for.
pub fn check_depth(v: &VehicleSection) -> Result<(), String> {
    match v.depth_m {
        Some(d) if !(d.is_finite() && d >= 0.0) => Err(format!(
            "[vehicle] depth_m = {d}: must be a depth in metres, positive down"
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

/// The vehicle file of `[vehicle.actuator]`, with its `[t200]` replaced if given.
pub fn load_actuator_vehicle(
    a: &crate::control::actuator::ActuatorParams,
    base: &Path,
) -> Result<vehicle_emu::model::params::VehicleParams, String> {
    let p = match &a.vehicle {
        Some(p) => resolve(p, base),
        None => repo_root().join("params/vehicle/bluerov2.toml"),
    };
    let mut v = vehicle_emu::model::params::load(&p).map_err(|e| e.to_string())?;
    if let Some(t) = a.t200 {
        v.t200 = t;
        v.validate()
            .map_err(|(field, msg)| format!("t200 override: {field}: {msg}"))?;
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shipped_missions_load() {
        let dir = repo_root().join("params/missions");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") && p != defaults_path() {
                let m = Mission::load(&p).unwrap_or_else(|e| panic!("{e}"));
                assert!(m.workspace_path.exists());
                n += 1;
            }
        }
        assert!(n >= 1);
    }

    #[test]
    fn a_bare_workspace_anywhere_takes_the_defaults_with_their_own_paths() {
        let dir = tempfile::tempdir().unwrap();
        let ws = dir.path().join("ws.toml");
        std::fs::copy(repo_root().join("params/workspaces/fig5.toml"), &ws).unwrap();
        let m = Mission::load(&ws).unwrap();
        assert_eq!(m.vehicle.depth_m, Some(DEFAULT_SURVEY_DEPTH_M));
        assert_eq!(
            m.controller,
            crate::config::controller::ControllerConfig::default()
        );
        assert_eq!(
            m.actuator_vehicle,
            vehicle_emu::model::params::VehicleParams::default()
        );
    }

    #[test]
    fn unknown_keys_and_missing_workspaces_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("m.toml");
        std::fs::write(&p, "workspace = \"nowhere.toml\"\n").unwrap();
        let e = Mission::load(&p).unwrap_err().to_string();
        assert!(e.contains("nowhere.toml"), "{e}");
        std::fs::write(
            &p,
            "workspace = \"nowhere.toml\"\n[vehicle]\nconect = \"udpin:0.0.0.0:1\"\n",
        )
        .unwrap();
        let e = Mission::load(&p).unwrap_err().to_string();
        assert!(e.contains("conect"), "{e}");
    }
}
