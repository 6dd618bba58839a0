//! The world beside the workspace: what stands in the water, which the planner never sees.
//!
//! A world file has the forms of a workspace file (see [`load`]): its `obstacles` are what
//! is in the water, each a vertical prism over its polygon from the floor up to `height_m`
//! (default: through the surface), its boundary is ignored, and an optional `[floor]` sets
//! the sea floor ([`Floor`]; flat today, an enum so that a plane or a bathymetry grid can
//! join it). The emulator takes one with `vehicle-emu --world FILE`.
//!
//! Two things use it, both pure functions of the state:
//! - the contact constraint ([`World::constrain`], after each physics step): the hull (a
//!   vertical cylinder of the vehicle's size, [`Hull`]) is kept out of every obstacle and
//!   off the floor, the velocity into it removed, so that the vehicle stops at the surface
//!   of what it hits and slides along it; [`ContactTracker`] turns touching into contact
//!   events (one per approach, not one per step) for the STATUSTEXT and the summary;
//! - the sonars (`model::sonar`), which cast rays against the same prisms.
//!
//! Frame: metres, x north, y east, z down (the frame of LOCAL_POSITION_NED); GeoJSON is
//! projected about the emulator's origin.

mod contact;
mod geometry;
mod load;
#[cfg(test)]
mod tests;

pub use contact::{Contact, ContactEvent, ContactTracker, ContactWith, Hull, RELEASE_M};
pub use geometry::{Nearest, Ring};
pub use load::{WorldError, from_geojson_str, from_toml_str, load};

use serde::{Deserialize, Serialize};

/// The sea floor of a world (`[floor]` in TOML, the collection's `floor` member in GeoJSON).
/// Earth-frame z, metres, down positive (depth below z = 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Floor {
    /// A level floor: `kind = "flat"`, `depth_m` (> 0).
    Flat {
        /// Depth of the floor, m (earth-frame z).
        depth_m: f64,
    },
}

impl Floor {
    /// Earth-frame z of the floor under (north, east), m.
    pub fn depth_at_m(&self, _north_m: f64, _east_m: f64) -> f64 {
        match *self {
            Floor::Flat { depth_m } => depth_m,
        }
    }

    /// Checks the numbers; returns what is wrong.
    pub fn check(&self) -> Result<(), String> {
        match *self {
            Floor::Flat { depth_m } if depth_m.is_finite() && depth_m > 0.0 => Ok(()),
            Floor::Flat { depth_m } => Err(format!(
                "depth_m must be a finite depth > 0 m below the surface, got {depth_m}"
            )),
        }
    }
}

/// One obstacle: a vertical prism over `ring` from the floor up to `height_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct Obstacle {
    /// Index in the file's order, from 0 (how messages name it: `obstacle 2`).
    pub index: usize,
    pub name: Option<String>,
    pub ring: Ring,
    /// Height above the floor beneath its centroid, m; `None`: it reaches the surface.
    pub height_m: Option<f64>,
}

/// A loaded world.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub name: String,
    /// The file it came from (named in messages).
    pub source: String,
    pub obstacles: Vec<Obstacle>,
    /// The file's floor; `None`: the vehicle file's `environment.floor_depth_m` (flat).
    pub floor: Option<Floor>,
}

impl World {
    /// A world with nothing in it but the floor (`None`: the vehicle file's).
    pub fn empty(floor: Option<Floor>) -> Self {
        World {
            name: "empty".into(),
            source: String::new(),
            obstacles: Vec::new(),
            floor,
        }
    }

    /// The floor in force: the file's, else a flat one at `default_depth_m`.
    pub fn floor_or(&self, default_depth_m: f64) -> Floor {
        self.floor.unwrap_or(Floor::Flat {
            depth_m: default_depth_m,
        })
    }

    /// Earth-frame z of the top of obstacle `o`, m, with `floor` in force; `None` when it
    /// reaches the surface (and beyond: nothing passes over it).
    pub fn top_z_m(o: &Obstacle, floor: &Floor) -> Option<f64> {
        o.height_m.map(|h| {
            let c = o.ring.centroid();
            floor.depth_at_m(c[0], c[1]) - h
        })
    }

    /// The obstacle whose prism contains the point (north, east, z), if any.
    pub fn obstacle_at(&self, p_ned_m: [f64; 3], floor: &Floor) -> Option<&Obstacle> {
        self.obstacles.iter().find(|o| {
            o.ring.contains([p_ned_m[0], p_ned_m[1]])
                && Self::top_z_m(o, floor).is_none_or(|top| p_ned_m[2] >= top)
        })
    }
}
