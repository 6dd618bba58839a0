//! Mission files (`params/missions/*.toml`): which workspace, how to plan it, which controller, which
//! vehicle. `companion mission` plans and flies one; with no vehicle endpoint it starts our emulator
//! in-process on loopback.
//!
//! ```toml
//! workspace = "../workspaces/fig8-left.toml"  # relative to this file
//! [planner]                                   # planner::pipeline::PlanOptions
//! [controller]                                # config::controller::ControllerSection
//! # path = "../controller/ppc.toml"           # absent: the compiled-in section 4.3 values
//! [vehicle]                                   # config::vehicle::VehicleSection
//! # connect = "udpin:0.0.0.0:14550"           # absent: the embedded emulator
//! depth_m = 2.0
//! [vehicle.actuator]                          # config::vehicle::ActuatorParams
//! [emulator]                                  # config::emulator::EmulatorSection
//! [watchdog]  [timeouts]  [dive]  [failsafe]
//! ```
//!
//! Files are read only where the user names them: the mission file (or a bare workspace) on the command line,
//! and what the mission file names, relative to the mission file's own folder. Everything else is compiled in:
//! [`MissionFile::default`] is `params/missions/defaults.toml`, `ControllerConfig::default` is
//! `params/controller/ppc.toml` and `VehicleParams::default` is `params/vehicle/bluerov2.toml` (the tests of
//! `crate::config` check them key by key). [`ParameterFiles`] records what was read, for report.json.

use crate::config::controller::{ControllerConfig, ControllerSection};
use crate::config::dive::Dive;
use crate::config::emulator::EmulatorSection;
use crate::config::failsafe::Failsafe;
use crate::config::timeouts::Timeouts;
use crate::config::vehicle::{ActuatorParams, VehicleSection};
use crate::control::WatchdogParams;
use planner::pipeline::PlanOptions;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use vehicle_emu::model::params::VehicleParams;

pub use crate::config::vehicle::{DEFAULT_SURVEY_DEPTH_M, SURFACE_DEPTH_M, check_depth};

/// A mission file; without `workspace`, the sections a bare workspace is flown with
/// (`params/missions/defaults.toml`, compiled in as [`MissionFile::default`]). Every section is optional and
/// every key in it: what is left out takes its default.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MissionFile {
    /// The workspace to cover (TOML, GeoJSON or a QGroundControl .plan), relative to the mission file.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub workspace: Option<PathBuf>,
    /// `[planner]`: `planner::pipeline::PlanOptions`, the keys of `params/planner/default.toml`.
    #[serde(default)]
    pub planner: PlanOptions,
    #[serde(default)]
    pub controller: ControllerSection,
    #[serde(default)]
    pub vehicle: VehicleSection,
    #[serde(default)]
    pub emulator: EmulatorSection,
    #[serde(default)]
    pub watchdog: WatchdogParams,
    #[serde(default)]
    pub timeouts: Timeouts,
    #[serde(default)]
    pub dive: Dive,
    #[serde(default)]
    pub failsafe: Failsafe,
    #[serde(default)]
    pub takeover: crate::config::takeover::Takeover,
    /// `[replan]`: replanning around what the sonar finds, with `--world` on the embedded
    /// emulator (`crate::mission::replanning::ReplanParams`).
    #[serde(default)]
    pub replan: crate::mission::replanning::ReplanParams,
}

/// Where a set of parameters came from: a file the user named, or the values compiled into the binary.
/// In JSON: the file's path, or the string `"compiled-in defaults"`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum ParamSource {
    #[default]
    CompiledIn,
    File(PathBuf),
}

/// How [`ParamSource::CompiledIn`] reads in report.json and context.json.
pub const COMPILED_IN: &str = "compiled-in defaults";

impl Serialize for ParamSource {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ParamSource::CompiledIn => s.serialize_str(COMPILED_IN),
            ParamSource::File(p) => p.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for ParamSource {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = PathBuf::deserialize(d)?;
        Ok(if s.as_os_str() == COMPILED_IN {
            ParamSource::CompiledIn
        } else {
            ParamSource::File(s)
        })
    }
}

impl std::fmt::Display for ParamSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ParamSource::CompiledIn => f.write_str(COMPILED_IN),
            ParamSource::File(p) => write!(f, "{}", p.display()),
        }
    }
}

/// Which files a flight's parameters came from (report.json `parameters`). Paths are absolute.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ParameterFiles {
    /// The mission file; absent for a bare workspace and for `companion run --plan`, which take the
    /// compiled-in mission sections.
    pub mission: Option<PathBuf>,
    /// The workspace file planned; absent for `companion run --plan`.
    pub workspace: Option<PathBuf>,
    /// The plan file flown by `companion run --plan`.
    pub plan: Option<PathBuf>,
    /// The controller parameters (`[controller] path`, `--controller`).
    pub controller: ParamSource,
    /// The vehicle model of the thruster compensation (`[vehicle.actuator] vehicle`).
    pub vehicle: ParamSource,
}

/// A mission with its paths resolved and its files loaded.
#[derive(Debug, Clone)]
pub struct Mission {
    /// The file named on the command line (a mission file or a bare workspace).
    pub source: PathBuf,
    pub workspace_path: PathBuf,
    pub planner: PlanOptions,
    pub controller: ControllerConfig,
    pub vehicle: VehicleSection,
    pub emulator: EmulatorSection,
    pub watchdog: WatchdogParams,
    pub timeouts: Timeouts,
    pub dive: Dive,
    pub failsafe: Failsafe,
    pub takeover: crate::config::takeover::Takeover,
    pub replan: crate::mission::replanning::ReplanParams,
    /// The vehicle model of `[vehicle.actuator]` (its `[t200]` override applied).
    pub actuator_vehicle: VehicleParams,
    /// What was read.
    pub files: ParameterFiles,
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

/// `p` as named in a file in `base_dir`: itself if absolute, else relative to that folder; see [`absolute`].
pub fn relative_to(p: &Path, base_dir: &Path) -> PathBuf {
    let joined = if p.is_absolute() {
        p.to_path_buf()
    } else {
        base_dir.join(p)
    };
    absolute(&joined)
}

/// The file `p` names, as the report gives it: canonical if it exists (`..` and links resolved), else
/// absolute as written (to say where it was looked for), else `p` itself.
pub fn absolute(p: &Path) -> PathBuf {
    std::fs::canonicalize(p)
        .or_else(|_| std::path::absolute(p))
        .unwrap_or_else(|_| p.to_path_buf())
}

impl MissionFile {
    /// Parses a mission file's text; `path` names it in errors.
    pub fn from_toml_str(text: &str, path: &Path) -> Result<MissionFile, MissionError> {
        toml::from_str(text).map_err(|e| MissionError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })
    }

    /// Range checks of every section; the message names the section and key.
    pub fn validate(&self) -> Result<(), String> {
        self.vehicle.validate()?;
        self.emulator.validate()?;
        self.watchdog.validate()?;
        self.timeouts.validate()?;
        self.dive.validate()?;
        self.failsafe.validate()?;
        self.takeover.validate()?;
        self.replan.validate()
    }
}

/// The controller a `[controller]` section gives (file relative to `base_dir`, then its inline sections), and
/// where it came from.
pub fn load_controller(
    section: &ControllerSection,
    base_dir: &Path,
) -> Result<(ControllerConfig, ParamSource), crate::config::controller::ParamsError> {
    let (mut c, source) = match &section.path {
        Some(p) => {
            let p = relative_to(p, base_dir);
            (crate::config::controller::load(&p)?, ParamSource::File(p))
        }
        None => (ControllerConfig::default(), ParamSource::CompiledIn),
    };
    if let Some(p) = &section.ppc {
        c.ppc = p.clone();
    }
    if let Some(g) = &section.guidance {
        c.guidance = g.clone();
    }
    if let Some(l) = &section.latency {
        c.latency = l.clone();
    }
    if let Some(f) = &section.filter {
        c.filter = f.clone();
    }
    if let Some(j) = &section.jumps {
        c.jumps = j.clone();
    }
    Ok((c, source))
}

/// The vehicle model of `[vehicle.actuator]` (file relative to `base_dir`, else compiled in), its `[t200]`
/// replaced if given, and where it came from.
pub fn load_actuator_vehicle(
    a: &ActuatorParams,
    base_dir: &Path,
) -> Result<(VehicleParams, ParamSource), String> {
    let (mut v, source) = match &a.vehicle {
        Some(p) => {
            let p = relative_to(p, base_dir);
            (
                vehicle_emu::model::params::load(&p).map_err(|e| e.to_string())?,
                ParamSource::File(p),
            )
        }
        None => (VehicleParams::default(), ParamSource::CompiledIn),
    };
    if let Some(t) = a.t200 {
        v.t200 = t;
        v.validate()
            .map_err(|(field, msg)| format!("t200 override: {field}: {msg}"))?;
    }
    Ok((v, source))
}

impl Mission {
    /// Loads a mission file, or wraps a workspace file (TOML, GeoJSON, .plan) in the compiled-in mission
    /// sections.
    pub fn load(path: &Path) -> Result<Mission, MissionError> {
        let text = std::fs::read_to_string(path).map_err(|source| MissionError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let invalid = |message: String| MissionError::Invalid {
            path: path.to_path_buf(),
            message,
        };
        let base = path.parent().unwrap_or(Path::new("."));
        let (file, mission_path, workspace_path) = if is_mission_text(&text) {
            let file = MissionFile::from_toml_str(&text, path)?;
            let ws = file
                .workspace
                .as_deref()
                .map(|w| relative_to(w, base))
                .ok_or_else(|| invalid("no workspace".into()))?;
            if !ws.exists() {
                return Err(invalid(format!(
                    "workspace '{}' not found (it is read relative to the mission file: {})",
                    file.workspace.as_deref().unwrap_or(Path::new("")).display(),
                    ws.display()
                )));
            }
            (file, Some(absolute(path)), ws)
        } else {
            // A bare workspace: the compiled-in sections.
            (MissionFile::default(), None, absolute(path))
        };
        file.validate().map_err(invalid)?;
        let (controller, controller_source) = load_controller(&file.controller, base)?;
        controller
            .validate()
            .map_err(|message| invalid(format!("[controller]: {message}")))?;
        let (actuator_vehicle, vehicle_source) =
            load_actuator_vehicle(&file.vehicle.actuator, base)
                .map_err(|m| invalid(format!("[vehicle.actuator]: {m}")))?;
        Ok(Mission {
            source: path.to_path_buf(),
            files: ParameterFiles {
                mission: mission_path,
                workspace: Some(workspace_path.clone()),
                plan: None,
                controller: controller_source,
                vehicle: vehicle_source,
            },
            workspace_path,
            planner: file.planner,
            controller,
            vehicle: file.vehicle,
            emulator: file.emulator,
            watchdog: file.watchdog,
            timeouts: file.timeouts,
            dive: file.dive,
            failsafe: file.failsafe,
            takeover: file.takeover,
            replan: file.replan,
            actuator_vehicle,
        })
    }
}

/// The checkout's root, for tests that read the shipped files (never the binary: it reads only what the user
/// names).
#[cfg(test)]
pub(crate) fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo() -> PathBuf {
        repo_root()
    }

    #[test]
    fn shipped_missions_load_with_the_compiled_in_parameters() {
        let dir = repo().join("params/missions");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") && !p.ends_with("defaults.toml") {
                let m = Mission::load(&p).unwrap_or_else(|e| panic!("{e}"));
                assert!(m.workspace_path.is_absolute() && m.workspace_path.exists());
                assert_eq!(m.files.mission, Some(absolute(&p)));
                assert_eq!(m.files.controller, ParamSource::CompiledIn);
                assert_eq!(m.controller, ControllerConfig::default());
                n += 1;
            }
        }
        assert!(n >= 2);
    }

    #[test]
    fn a_bare_workspace_anywhere_takes_the_compiled_in_sections() {
        let dir = tempfile::tempdir().unwrap();
        let ws = dir.path().join("ws.toml");
        std::fs::copy(repo().join("params/workspaces/fig5.toml"), &ws).unwrap();
        let m = Mission::load(&ws).unwrap();
        assert_eq!(m.vehicle.depth_m, Some(DEFAULT_SURVEY_DEPTH_M));
        assert_eq!(m.controller, ControllerConfig::default());
        assert_eq!(m.actuator_vehicle, VehicleParams::default());
        assert_eq!(m.timeouts, Timeouts::default());
        assert_eq!(
            m.files,
            ParameterFiles {
                mission: None,
                workspace: Some(absolute(&ws)),
                plan: None,
                controller: ParamSource::CompiledIn,
                vehicle: ParamSource::CompiledIn,
            }
        );
        let json = serde_json::to_value(&m.files).unwrap();
        assert_eq!(json["controller"], COMPILED_IN);
        let back: ParameterFiles = serde_json::from_value(json).unwrap();
        assert_eq!(back, m.files);
    }

    /// Files named by a mission file are read beside it, never from the current folder or the checkout.
    #[test]
    fn named_files_are_read_relative_to_the_mission_file_only() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("m");
        std::fs::create_dir_all(&sub).unwrap();
        std::fs::copy(
            repo().join("params/workspaces/fig5.toml"),
            sub.join("ws.toml"),
        )
        .unwrap();
        std::fs::write(sub.join("ppc.toml"), "[ppc]\nrho_p_inf = [0.2, 0.2]\n").unwrap();
        let p = sub.join("mission.toml");
        std::fs::write(
            &p,
            "workspace = \"ws.toml\"\n[controller]\npath = \"ppc.toml\"\n[controller.guidance]\nmode = \"waypoint\"\n",
        )
        .unwrap();
        let m = Mission::load(&p).unwrap();
        assert_eq!(m.controller.ppc.rho_p_inf, [0.2, 0.2]);
        assert_eq!(
            m.controller.guidance.mode,
            crate::config::controller::GuidanceMode::Waypoint
        );
        assert_eq!(
            m.files.controller,
            ParamSource::File(absolute(&sub.join("ppc.toml")))
        );
        // `params/controller/ppc.toml` exists relative to the checkout, not to this file: refused, named.
        std::fs::write(
            &p,
            "workspace = \"ws.toml\"\n[controller]\npath = \"params/controller/ppc.toml\"\n",
        )
        .unwrap();
        let e = Mission::load(&p).unwrap_err().to_string();
        assert!(
            e.contains(&sub.join("params/controller/ppc.toml").display().to_string()),
            "{e}"
        );
        std::fs::write(&p, "workspace = \"../ws.toml\"\n").unwrap();
        let e = Mission::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("../ws.toml") && e.contains("relative to the mission file"),
            "{e}"
        );
    }

    #[test]
    fn unknown_keys_and_bad_values_are_named() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::copy(
            repo().join("params/workspaces/fig5.toml"),
            dir.path().join("ws.toml"),
        )
        .unwrap();
        let p = dir.path().join("m.toml");
        for (text, needle) in [
            ("[vehicle]\nconect = \"udpin:0.0.0.0:1\"\n", "conect"),
            ("[planner]\ndecompositon = \"none\"\n", "decompositon"),
            ("[timeouts]\narm_s = -1.0\n", "timeouts.arm_s"),
            ("[dive]\nheave = 0.3\n", "dive.heave"),
            ("[failsafe]\nafter_failsafe_disarm = \"retry\"\n", "retry"),
            ("[emulator]\nspeedup = 0.0\n", "emulator.speedup"),
            ("[watchdog]\nstall_s = 0.0\n", "stall_s"),
            ("[vehicle]\ndepth_m = 0.1\n", "allow_surface"),
            ("[controller.ppc]\ntau_max = [0.3, 2.0]\n", "tau_max[1]"),
        ] {
            std::fs::write(&p, format!("workspace = \"ws.toml\"\n{text}")).unwrap();
            let e = Mission::load(&p).unwrap_err().to_string();
            assert!(e.contains(needle) && e.contains("m.toml"), "{text}: {e}");
        }
    }
}
