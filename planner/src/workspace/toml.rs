//! Workspaces in TOML, metres in the local NED frame (x north, y east).

use super::validate::{RawRings, build};
use super::{DEFAULT_FOOTPRINT_M, LoadOptions, Loaded, WorkspaceError};
use serde::Deserialize;

/// A workspace file as written in TOML.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WorkspaceToml {
    name: String,
    footprint_m: Option<f64>,
    boundary: Vec<[f64; 2]>,
    #[serde(default)]
    obstacles: Vec<Vec<[f64; 2]>>,
    /// The boundary is open water, not a wall ([`crate::types::Workspace::boundary_open_water`]).
    #[serde(default)]
    boundary_open_water: bool,
}

/// Parses and validates a TOML workspace held in `text`; `file` names it in errors.
pub fn load_toml_str(text: &str, file: &str, opts: &LoadOptions) -> Result<Loaded, WorkspaceError> {
    let raw: WorkspaceToml = toml::from_str(text).map_err(|e| WorkspaceError::Parse {
        file: file.to_string(),
        message: format!("not a valid workspace TOML: {}", e.to_string().trim_end()),
    })?;
    let footprint = raw.footprint_m.unwrap_or(DEFAULT_FOOTPRINT_M);
    let rings = RawRings::plain(raw.boundary, raw.obstacles);
    let mut loaded = build(&raw.name, footprint, rings, None, file, opts, Vec::new())?;
    loaded.workspace.boundary_open_water = raw.boundary_open_water;
    Ok(loaded)
}
