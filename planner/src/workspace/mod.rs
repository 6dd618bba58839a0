//! Loading and validating workspaces: TOML in metres, GeoJSON or a QGroundControl `.plan`
//! in lon/lat, projected, normalised and checked so that every later stage may assume a
//! valid polygon with holes.
//!
//! One file per concern: [`toml`](self::toml) and [`geojson`](self::geojson) and [`qgc`]
//! read (and the last two write) the formats, `validate` cleans and checks rings and what is
//! left to cover, `clip` does `--clip-obstacles`; the projection is the shared [`geodesy`]
//! crate.
//!
//! # Input forms
//! - **TOML** (`params/workspaces/*.toml`): `name = "..."`, optional `footprint_m` (default
//!   1.0), `boundary = [[x, y], ...]`, `obstacles = [[[x, y], ...], ...]`; metres, x north,
//!   y east. Unknown keys are rejected.
//! - **GeoJSON** (RFC 7946, `[lon, lat]` in degrees on WGS84): a `Polygon` (first ring the
//!   boundary, the others obstacles), a `MultiPolygon`, a `Feature` or a `FeatureCollection`.
//!   Polygon features may carry a property `"role": "boundary"` or `"role": "obstacle"`; at
//!   most one boundary. Without any `"boundary"` role the polygon of largest area is the
//!   boundary. The boundary polygon's holes are obstacles too; holes inside obstacles
//!   (a lagoon on an island) are unreachable and dropped with a note; non-polygon features
//!   are ignored with a note. Optional: the collection's foreign member `"name"` and the
//!   boundary feature's property `"footprint_m"`.
//! - **QGroundControl plan** (`.plan`): see [`qgc`].
//!
//! # Frame
//! GeoJSON and plans are projected onto the local tangent plane of the WGS84 ellipsoid at an origin
//! (the `origin` option, else the boundary's first vertex): geodetic → ECEF → ENU, then
//! x = north, y = east, the frame of LOCAL_POSITION_NED. The tangent plane departs from
//! geodesic distances by about d³/(6R²): 0.1 mm at 3 km, 4 mm at 10 km. The origin used is
//! recorded in [`Workspace::origin`].
//!
//! # Normalisation
//! A closing vertex (last = first) and repeated consecutive vertices are dropped; the
//! boundary is made counter-clockwise in (x, y) and obstacles clockwise, geo's convention
//! ([`geo::orient::Direction::Default`]). Because x is north and y east, a ring that is
//! counter-clockwise in (x, y) appears clockwise in a picture drawn east-right, north-up.
//!
//! # Validation
//! Errors name the file, the ring (`boundary`, `obstacle N`, counting from 0 in the order
//! of the file) and the vertex or edge (indices count from 0 in the ring as written in the
//! file, so a dropped repeated vertex does not shift them). See [`WorkspaceError`].

// The error names file, rings, edges and a point; it is built once, on the cold path.
#![allow(clippy::result_large_err)]

mod clip;
mod geojson;
pub mod qgc;
mod ring;
mod toml;
mod validate;

pub use geojson::{line_from_geojson, load_geojson_str, to_geojson};
pub use toml::load_toml_str;
pub use validate::narrow_regions;

use crate::types::{GeoOrigin, Point, Workspace};
use geo::Coord;
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::Path;

/// Options of [`load`] and [`from_rings`].
#[derive(Debug, Clone, Default)]
pub struct LoadOptions {
    /// Replaces the file's `footprint_m`.
    pub footprint_override: Option<f64>,
    /// Origin of the local frame for GeoJSON input; default the boundary's first vertex.
    pub origin: Option<GeoOrigin>,
    /// Clip obstacles that leave or cross the boundary and merge overlapping ones, instead
    /// of rejecting the workspace; each change is reported as a [`Note`].
    pub clip_obstacles: bool,
}

/// A validated workspace and what the loader had to say about it.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub workspace: Workspace,
    /// Warnings (also logged with `tracing::warn!`): clipped obstacles, regions narrower
    /// than the footprint, ignored GeoJSON features.
    pub notes: Vec<Note>,
}

/// What a [`Note`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NoteKind {
    /// An obstacle was cut back to the boundary, merged with another or dropped (only
    /// with [`LoadOptions::clip_obstacles`]).
    ObstacleClipped,
    /// Part of the free water is narrower than the footprint and will not be swept.
    NarrowRegion,
    /// The shrunk free space falls apart into several pieces joined by narrow passages.
    FreeSpaceSplit,
    /// Something in the input file was ignored (GeoJSON non-polygon feature, hole in an
    /// obstacle).
    Ignored,
}

/// A warning from loading a workspace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Note {
    pub kind: NoteKind,
    pub message: String,
    /// A representative point (centroid of the region concerned), metres.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub at: Option<[f64; 2]>,
}

impl fmt::Display for Note {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

/// Which ring of a workspace.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ring {
    Boundary,
    /// Obstacle by its index (from 0) in the file's order.
    Obstacle(usize),
}

impl fmt::Display for Ring {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Ring::Boundary => write!(f, "boundary"),
            Ring::Obstacle(i) => write!(f, "obstacle {i}"),
        }
    }
}

/// A ring and, for GeoJSON, where in the file it is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RingRef {
    pub ring: Ring,
    /// e.g. `feature 2, ring 0` for GeoJSON; `None` for TOML and [`from_rings`].
    pub location: Option<String>,
}

impl fmt::Display for RingRef {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.location {
            Some(l) => write!(f, "{} ({l})", self.ring),
            None => write!(f, "{}", self.ring),
        }
    }
}

/// An edge of a ring by its two vertex indices (as written in the file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Edge(pub usize, pub usize);

impl fmt::Display for Edge {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "edge {}→{}", self.0, self.1)
    }
}

/// A point in messages: metres with millimetres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct At(pub f64, pub f64);

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({:.3}, {:.3})", self.0, self.1)
    }
}

impl From<Coord<f64>> for At {
    fn from(c: Coord<f64>) -> Self {
        At(c.x, c.y)
    }
}

/// Why a workspace was rejected. Every message starts with the file.
#[derive(Debug, thiserror::Error)]
pub enum WorkspaceError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    #[error("{file}: footprint_m must be a finite number of metres > 0, got {value}")]
    BadFootprint { file: String, value: f64 },
    #[error("{file}: {ring} vertex {vertex}: coordinate is not finite ({x}, {y})")]
    NonFinite {
        file: String,
        ring: RingRef,
        vertex: usize,
        x: f64,
        y: f64,
    },
    #[error(
        "{file}: {ring} vertex {vertex}: [lon, lat] = [{lon}, {lat}] is not a valid WGS84 position \
         (lon in [-180, 180], lat in [-90, 90], and GeoJSON puts longitude first)"
    )]
    BadLonLat {
        file: String,
        ring: RingRef,
        vertex: usize,
        lon: f64,
        lat: f64,
    },
    #[error(
        "{file}: {ring} has {distinct} distinct vertices (of {written} written, vertex 0 to {}); \
         a ring needs at least 3", written.saturating_sub(1)
    )]
    TooFewVertices {
        file: String,
        ring: RingRef,
        distinct: usize,
        written: usize,
    },
    #[error(
        "{file}: {ring} has zero area: its vertices from vertex {vertex} on are collinear (area {area_m2:.3e} m²)"
    )]
    ZeroArea {
        file: String,
        ring: RingRef,
        vertex: usize,
        area_m2: f64,
    },
    #[error("{file}: {ring} is self-intersecting: {edge_a} meets {edge_b} at {at}")]
    SelfIntersecting {
        file: String,
        ring: RingRef,
        edge_a: Edge,
        edge_b: Edge,
        at: At,
    },
    #[error(
        "{file}: {obstacle} lies outside the boundary (its vertex {vertex} at {at} is outside); \
         remove it or pass --clip-obstacles"
    )]
    ObstacleOutside {
        file: String,
        obstacle: RingRef,
        vertex: usize,
        at: At,
    },
    #[error(
        "{file}: {obstacle} crosses the boundary: its {edge} meets boundary {boundary_edge} at {at}; \
         move it inside, make it part of the boundary, or pass --clip-obstacles"
    )]
    ObstacleCrossesBoundary {
        file: String,
        obstacle: RingRef,
        edge: Edge,
        boundary_edge: Edge,
        at: At,
    },
    #[error(
        "{file}: {a} overlaps {b}: {a} {edge_a} meets {b} {edge_b} at {at}; merge them or pass --clip-obstacles"
    )]
    ObstaclesCross {
        file: String,
        a: RingRef,
        edge_a: Edge,
        b: RingRef,
        edge_b: Edge,
        at: At,
    },
    #[error(
        "{file}: {inner} overlaps {outer}: it lies inside it (its vertex {vertex} at {at}); \
         remove it or pass --clip-obstacles"
    )]
    ObstacleInsideObstacle {
        file: String,
        inner: RingRef,
        outer: RingRef,
        vertex: usize,
        at: At,
    },
    #[error(
        "{file}: nothing left to cover once the workspace is shrunk by half the footprint \
         ({clearance_m} m): every part of the free water is narrower than the footprint ({footprint_m} m)"
    )]
    NothingToCover {
        file: String,
        footprint_m: f64,
        clearance_m: f64,
    },
}

/// Default footprint diameter, metres: the paper's BlueROV2 footprint.
pub const DEFAULT_FOOTPRINT_M: f64 = 1.0;

/// Loads a workspace from TOML (`.toml`) or GeoJSON (`.geojson`, `.json`, or any file whose
/// first non-blank character is `{`).
pub fn load(path: &Path, opts: &LoadOptions) -> Result<Loaded, WorkspaceError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| WorkspaceError::Io {
        file: file.clone(),
        source,
    })?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let is_json = match ext.as_deref() {
        Some("toml") => false,
        Some("geojson") | Some("json") => true,
        _ => text.trim_start().starts_with('{'),
    };
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("workspace")
        .to_string();
    if ext.as_deref() == Some("plan") {
        qgc::load_plan_str(&text, &file, &stem, opts)
    } else if is_json {
        load_geojson_str(&text, &file, &stem, opts)
    } else {
        load_toml_str(&text, &file, opts)
    }
}

/// Validates a workspace given as rings in metres (x north, y east), as [`load`] does for a
/// file; `source` names it in errors. For tests and programmatic use.
pub fn from_rings(
    name: &str,
    footprint_m: f64,
    boundary: &[[f64; 2]],
    obstacles: &[Vec<[f64; 2]>],
    source: &str,
    opts: &LoadOptions,
) -> Result<Loaded, WorkspaceError> {
    let rings = validate::RawRings::plain(boundary.to_vec(), obstacles.to_vec());
    validate::build(name, footprint_m, rings, None, source, opts, Vec::new())
}

// ---------------------------------------------------------------------------------------
// The local tangent plane: the shared [`geodesy`] crate.

pub use geodesy::{WGS84_A_M, WGS84_F};

/// Projects a point on the WGS84 ellipsoid (`lon_deg`, `lat_deg`, height 0) onto the
/// tangent plane at `origin`: x = north, y = east, metres ([`geodesy::TangentPlane`]).
pub fn project(origin: GeoOrigin, lon_deg: f64, lat_deg: f64) -> Point {
    let [x, y] = geodesy::TangentPlane::new(origin).to_local(lon_deg, lat_deg);
    Coord { x, y }
}

/// Inverse of [`project`]: the point on the ellipsoid whose tangent-plane coordinates at
/// `origin` are `p` (x north, y east); returns (lon_deg, lat_deg).
pub fn unproject(origin: GeoOrigin, p: Point) -> (f64, f64) {
    geodesy::TangentPlane::new(origin).to_geodetic(p.x, p.y)
}

#[cfg(test)]
pub(super) mod test_util {

    pub(super) use super::ring::*;
    pub(crate) use super::*;
    pub(crate) use crate::types::GeoOrigin;
    pub(crate) use geo::{Area, Line, LineString, Polygon};
    pub(crate) use std::path::{Path, PathBuf};

    pub(crate) fn params(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap()
            .join("params")
            .join(rel)
    }

    pub(crate) fn rings(
        boundary: &[[f64; 2]],
        obstacles: &[Vec<[f64; 2]>],
    ) -> Result<Loaded, WorkspaceError> {
        from_rings(
            "t",
            1.0,
            boundary,
            obstacles,
            "t.toml",
            &LoadOptions::default(),
        )
    }

    pub(crate) fn err(boundary: &[[f64; 2]], obstacles: &[Vec<[f64; 2]>]) -> String {
        match rings(boundary, obstacles) {
            Ok(_) => panic!("expected an error"),
            Err(e) => e.to_string(),
        }
    }

    pub(crate) fn assert_has(msg: &str, parts: &[&str]) {
        for p in parts {
            assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
        }
    }

    pub(crate) const SQ: [[f64; 2]; 4] = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]];

    pub(crate) fn square(x: f64, y: f64, s: f64) -> Vec<[f64; 2]> {
        vec![[x, y], [x + s, y], [x + s, y + s], [x, y + s]]
    }

    pub(crate) fn signed_area(r: &LineString<f64>) -> f64 {
        r.0.windows(2)
            .map(|w| w[0].x * w[1].y - w[1].x * w[0].y)
            .sum::<f64>()
            / 2.0
    }

    /// Closed-form generalized width ½ Σ |e| |sin(θe − φ)| minimised over edge directions.
    pub(crate) fn min_width(p: &Polygon<f64>) -> f64 {
        let edges: Vec<Line<f64>> = std::iter::once(p.exterior())
            .chain(p.interiors())
            .flat_map(|r| r.lines())
            .collect();
        edges
            .iter()
            .map(|d| {
                let phi = d.dy().atan2(d.dx());
                edges
                    .iter()
                    .map(|e| 0.5 * e.dx().hypot(e.dy()) * (e.dy().atan2(e.dx()) - phi).sin().abs())
                    .sum::<f64>()
            })
            .fold(f64::INFINITY, f64::min)
    }
}

#[cfg(test)]
mod tests {
    use super::test_util::*;
    #[test]
    fn projection_matches_geodesics_to_the_centimetre() {
        use geo::{Destination, Distance, Geodesic};
        let origin = GeoOrigin {
            lat_deg: 37.935,
            lon_deg: 23.641,
        };
        let o = geo::Point::new(origin.lon_deg, origin.lat_deg);
        let p0 = project(origin, origin.lon_deg, origin.lat_deg);
        assert!(p0.x.abs() < 1e-9 && p0.y.abs() < 1e-9);
        for bearing in [0.0_f64, 30.0, 90.0, 135.0, 200.0, 290.0] {
            for dist in [100.0, 1000.0, 5000.0] {
                let q = Geodesic.destination(o, bearing, dist);
                let p = project(origin, q.x(), q.y());
                // x north, y east: the bearing is measured from x towards y.
                let b = bearing.to_radians();
                let (ex, ey) = (dist * b.cos(), dist * b.sin());
                assert!(
                    (p.x - ex).hypot(p.y - ey) < 0.01,
                    "bearing {bearing}, {dist} m: ({}, {}) vs ({ex}, {ey})",
                    p.x,
                    p.y
                );
                assert!((p.x.hypot(p.y) - Geodesic.distance(o, q)).abs() < 0.01);
                let (lon, lat) = unproject(origin, p);
                assert!((lon - q.x()).abs() < 1e-9 && (lat - q.y()).abs() < 1e-9);
            }
        }
        // A spherical equirectangular approximation would be off by metres here; the
        // ellipsoid's north-south scale differs from the sphere's by ~0.5%.
        let q = Geodesic.destination(o, 0.0, 3000.0);
        let sphere_m = (q.y() - o.y()).to_radians() * 6_371_000.0;
        assert!((sphere_m - 3000.0).abs() > 1.0);
        assert!((project(origin, q.x(), q.y()).x - 3000.0).abs() < 0.01);
    }
}
