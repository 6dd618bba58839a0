//! Loading and validating workspaces: TOML in metres or GeoJSON in lon/lat, projected,
//! normalised and checked so that every later stage may assume a valid polygon with holes.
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
//!
//! # Frame
//! GeoJSON is projected onto the local tangent plane of the WGS84 ellipsoid at an origin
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

use crate::freespace::FreeSpace;
use crate::types::{GeoOrigin, Point, Workspace};
use geo::line_intersection::{LineIntersection, line_intersection};
use geo::{
    Area, BooleanOps, Buffer, Centroid, Contains, Coord, Line, LineString, MultiPolygon, Polygon,
};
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

/// A workspace file as written in TOML.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WorkspaceToml {
    name: String,
    footprint_m: Option<f64>,
    boundary: Vec<[f64; 2]>,
    #[serde(default)]
    obstacles: Vec<Vec<[f64; 2]>>,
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
    if is_json {
        load_geojson_str(&text, &file, &stem, opts)
    } else {
        load_toml_str(&text, &file, opts)
    }
}

/// Parses and validates a TOML workspace held in `text`; `file` names it in errors.
pub fn load_toml_str(text: &str, file: &str, opts: &LoadOptions) -> Result<Loaded, WorkspaceError> {
    let raw: WorkspaceToml = toml::from_str(text).map_err(|e| WorkspaceError::Parse {
        file: file.to_string(),
        message: format!("not a valid workspace TOML: {}", e.to_string().trim_end()),
    })?;
    let footprint = raw.footprint_m.unwrap_or(DEFAULT_FOOTPRINT_M);
    let rings = RawRings::plain(raw.boundary, raw.obstacles);
    build(&raw.name, footprint, rings, None, file, opts, Vec::new())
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
    let rings = RawRings::plain(boundary.to_vec(), obstacles.to_vec());
    build(name, footprint_m, rings, None, source, opts, Vec::new())
}

/// Rings as read, before cleaning, with where each came from.
struct RawRings {
    boundary: (Vec<[f64; 2]>, Option<String>),
    obstacles: Vec<(Vec<[f64; 2]>, Option<String>)>,
}

impl RawRings {
    fn plain(boundary: Vec<[f64; 2]>, obstacles: Vec<Vec<[f64; 2]>>) -> Self {
        Self {
            boundary: (boundary, None),
            obstacles: obstacles.into_iter().map(|o| (o, None)).collect(),
        }
    }
}

/// A cleaned ring: distinct consecutive vertices, not closed, with each vertex's index in
/// the ring as written.
#[derive(Debug, Clone)]
struct CleanRing {
    pts: Vec<Coord<f64>>,
    idx: Vec<usize>,
    id: RingRef,
}

impl CleanRing {
    fn n(&self) -> usize {
        self.pts.len()
    }
    fn line(&self, i: usize) -> Line<f64> {
        Line::new(self.pts[i], self.pts[(i + 1) % self.n()])
    }
    fn edge(&self, i: usize) -> Edge {
        Edge(self.idx[i], self.idx[(i + 1) % self.n()])
    }
    fn signed_area(&self) -> f64 {
        let n = self.n();
        (0..n)
            .map(|i| {
                let (a, b) = (self.pts[i], self.pts[(i + 1) % n]);
                a.x * b.y - b.x * a.y
            })
            .sum::<f64>()
            / 2.0
    }
    fn polygon(&self) -> Polygon<f64> {
        Polygon::new(LineString::from(self.pts.clone()), vec![])
    }
    /// Closed line string in the requested orientation (counter-clockwise when `ccw`).
    fn oriented(&self, ccw: bool) -> LineString<f64> {
        let mut pts = self.pts.clone();
        if (self.signed_area() > 0.0) != ccw {
            pts.reverse();
        }
        LineString::from(pts)
    }
}

fn clean_ring(raw: &[[f64; 2]], id: RingRef, file: &str) -> Result<CleanRing, WorkspaceError> {
    for (i, p) in raw.iter().enumerate() {
        if !p[0].is_finite() || !p[1].is_finite() {
            return Err(WorkspaceError::NonFinite {
                file: file.to_string(),
                ring: id,
                vertex: i,
                x: p[0],
                y: p[1],
            });
        }
    }
    let mut pts: Vec<Coord<f64>> = Vec::with_capacity(raw.len());
    let mut idx = Vec::with_capacity(raw.len());
    for (i, p) in raw.iter().enumerate() {
        let c = Coord { x: p[0], y: p[1] };
        if pts.last().is_some_and(|q| same(*q, c)) {
            continue;
        }
        pts.push(c);
        idx.push(i);
    }
    // Closing vertex (and any repeats of the first vertex at the end).
    while pts.len() > 1 && same(pts[0], *pts.last().unwrap()) {
        pts.pop();
        idx.pop();
    }
    let ring = CleanRing { pts, idx, id };
    let mut distinct: Vec<Coord<f64>> = Vec::new();
    for p in &ring.pts {
        if distinct.len() >= 3 {
            break;
        }
        if !distinct.iter().any(|q| same(*q, *p)) {
            distinct.push(*p);
        }
    }
    if distinct.len() < 3 {
        return Err(WorkspaceError::TooFewVertices {
            file: file.to_string(),
            distinct: distinct.len(),
            ring: ring.id,
            written: raw.len(),
        });
    }
    // All vertices on one line (within 1e-9 of the ring's size): zero area. A simple ring
    // that is not collinear has positive area, so this is checked before simplicity.
    let far = ring
        .pts
        .iter()
        .copied()
        .max_by(|a, b| dist(ring.pts[0], *a).total_cmp(&dist(ring.pts[0], *b)))
        .expect("three vertices");
    let span = dist(ring.pts[0], far);
    let off_line = ring
        .pts
        .iter()
        .map(|p| {
            let (u, v) = (far - ring.pts[0], *p - ring.pts[0]);
            (u.x * v.y - u.y * v.x).abs() / span
        })
        .fold(0.0, f64::max);
    if off_line <= 1e-9 * span {
        return Err(WorkspaceError::ZeroArea {
            file: file.to_string(),
            vertex: ring.idx[0],
            area_m2: ring.signed_area().abs(),
            ring: ring.id,
        });
    }
    check_simple(&ring, file)?;
    Ok(ring)
}

/// Two vertices closer than this are one vertex, metres.
const SAME_VERTEX_M: f64 = 1e-9;

fn same(a: Coord<f64>, b: Coord<f64>) -> bool {
    (a.x - b.x).abs() <= SAME_VERTEX_M && (a.y - b.y).abs() <= SAME_VERTEX_M
}

fn dist(a: Coord<f64>, b: Coord<f64>) -> f64 {
    (a.x - b.x).hypot(a.y - b.y)
}

fn bbox(pts: &[Coord<f64>]) -> (Coord<f64>, Coord<f64>) {
    let mut lo = Coord {
        x: f64::INFINITY,
        y: f64::INFINITY,
    };
    let mut hi = Coord {
        x: f64::NEG_INFINITY,
        y: f64::NEG_INFINITY,
    };
    for p in pts {
        lo.x = lo.x.min(p.x);
        lo.y = lo.y.min(p.y);
        hi.x = hi.x.max(p.x);
        hi.y = hi.y.max(p.y);
    }
    (lo, hi)
}

/// Where two segments meet, if they do (a touch counts).
fn meet(a: Line<f64>, b: Line<f64>) -> Option<Coord<f64>> {
    match line_intersection(a, b)? {
        LineIntersection::SinglePoint { intersection, .. } => Some(intersection),
        LineIntersection::Collinear { intersection } => Some(intersection.start),
    }
}

/// Rejects a ring whose edges meet anywhere but at the shared vertex of neighbours
/// (crossings, touchings, and spikes that double back along an edge). O(n²) with a
/// bounding-box reject, fast enough for the few thousand vertices of a real shoreline.
fn check_simple(ring: &CleanRing, file: &str) -> Result<(), WorkspaceError> {
    let n = ring.n();
    for i in 0..n {
        let li = ring.line(i);
        for j in (i + 1)..n {
            let lj = ring.line(j);
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            let hit = match line_intersection(li, lj) {
                None => None,
                Some(LineIntersection::Collinear { intersection }) => {
                    if adjacent && intersection.start == intersection.end {
                        None
                    } else {
                        Some(intersection.start)
                    }
                }
                Some(LineIntersection::SinglePoint { intersection, .. }) => {
                    if adjacent {
                        None
                    } else {
                        Some(intersection)
                    }
                }
            };
            if let Some(at) = hit {
                return Err(WorkspaceError::SelfIntersecting {
                    file: file.to_string(),
                    ring: ring.id.clone(),
                    edge_a: ring.edge(i),
                    edge_b: ring.edge(j),
                    at: at.into(),
                });
            }
        }
    }
    Ok(())
}

/// First meeting of two rings' edges: (edge of a, edge of b, point).
fn rings_meet(a: &CleanRing, b: &CleanRing) -> Option<(usize, usize, Coord<f64>)> {
    let (alo, ahi) = bbox(&a.pts);
    let (blo, bhi) = bbox(&b.pts);
    if ahi.x < blo.x || bhi.x < alo.x || ahi.y < blo.y || bhi.y < alo.y {
        return None;
    }
    for i in 0..a.n() {
        let li = a.line(i);
        for j in 0..b.n() {
            if let Some(p) = meet(li, b.line(j)) {
                return Some((i, j, p));
            }
        }
    }
    None
}

fn note(notes: &mut Vec<Note>, kind: NoteKind, message: String, at: Option<Coord<f64>>) {
    tracing::warn!("{message}");
    notes.push(Note {
        kind,
        message,
        at: at.map(|c| [c.x, c.y]),
    });
}

/// Cleans and checks rings, assembles the workspace, and checks what is left to cover.
fn build(
    name: &str,
    footprint_m: f64,
    rings: RawRings,
    origin: Option<GeoOrigin>,
    file: &str,
    opts: &LoadOptions,
    mut notes: Vec<Note>,
) -> Result<Loaded, WorkspaceError> {
    let footprint_m = opts.footprint_override.unwrap_or(footprint_m);
    if !(footprint_m.is_finite() && footprint_m > 0.0) {
        return Err(WorkspaceError::BadFootprint {
            file: file.to_string(),
            value: footprint_m,
        });
    }
    let boundary = clean_ring(
        &rings.boundary.0,
        RingRef {
            ring: Ring::Boundary,
            location: rings.boundary.1.clone(),
        },
        file,
    )?;
    let mut obstacles = Vec::with_capacity(rings.obstacles.len());
    for (k, (raw, loc)) in rings.obstacles.iter().enumerate() {
        obstacles.push(clean_ring(
            raw,
            RingRef {
                ring: Ring::Obstacle(k),
                location: loc.clone(),
            },
            file,
        )?);
    }

    let polygon = if opts.clip_obstacles {
        clipped_polygon(&boundary, &obstacles, file, &mut notes)
    } else {
        check_obstacles(&boundary, &obstacles, file)?;
        Polygon::new(
            boundary.oriented(true),
            obstacles.iter().map(|o| o.oriented(false)).collect(),
        )
    };

    let workspace = Workspace {
        name: name.to_string(),
        footprint_m,
        polygon,
        origin,
        source: file.to_string(),
    };
    check_free_space(&workspace, file, &mut notes)?;
    Ok(Loaded { workspace, notes })
}

/// Strict mode: every obstacle strictly inside the boundary and disjoint from the others.
fn check_obstacles(
    boundary: &CleanRing,
    obstacles: &[CleanRing],
    file: &str,
) -> Result<(), WorkspaceError> {
    let bpoly = boundary.polygon();
    for o in obstacles {
        if let Some((i, j, p)) = rings_meet(o, boundary) {
            return Err(WorkspaceError::ObstacleCrossesBoundary {
                file: file.to_string(),
                obstacle: o.id.clone(),
                edge: o.edge(i),
                boundary_edge: boundary.edge(j),
                at: p.into(),
            });
        }
        if !bpoly.contains(&geo::Point::from(o.pts[0])) {
            return Err(WorkspaceError::ObstacleOutside {
                file: file.to_string(),
                obstacle: o.id.clone(),
                vertex: o.idx[0],
                at: o.pts[0].into(),
            });
        }
    }
    for (ia, a) in obstacles.iter().enumerate() {
        for b in &obstacles[ia + 1..] {
            if let Some((i, j, p)) = rings_meet(a, b) {
                return Err(WorkspaceError::ObstaclesCross {
                    file: file.to_string(),
                    a: a.id.clone(),
                    edge_a: a.edge(i),
                    b: b.id.clone(),
                    edge_b: b.edge(j),
                    at: p.into(),
                });
            }
            for (inner, outer) in [(a, b), (b, a)] {
                if outer.polygon().contains(&geo::Point::from(inner.pts[0])) {
                    return Err(WorkspaceError::ObstacleInsideObstacle {
                        file: file.to_string(),
                        inner: inner.id.clone(),
                        outer: outer.id.clone(),
                        vertex: inner.idx[0],
                        at: inner.pts[0].into(),
                    });
                }
            }
        }
    }
    Ok(())
}

/// `clip_obstacles` mode: free water = boundary − ⋃ obstacles, keeping the largest piece.
/// Notes say which obstacles were cut back, merged or dropped, and what water was lost.
fn clipped_polygon(
    boundary: &CleanRing,
    obstacles: &[CleanRing],
    file: &str,
    notes: &mut Vec<Note>,
) -> Polygon<f64> {
    let bpoly = boundary.polygon();
    for (k, o) in obstacles.iter().enumerate() {
        let opoly = o.polygon();
        if let Some((i, j, p)) = rings_meet(o, boundary) {
            let inside = opoly.intersection(&bpoly).unsigned_area();
            note(
                notes,
                NoteKind::ObstacleClipped,
                format!(
                    "{file}: {} crosses the boundary ({} meets boundary {} at {}): clipped to the \
                     boundary, {:.2} m² of its {:.2} m² kept",
                    o.id,
                    o.edge(i),
                    boundary.edge(j),
                    At::from(p),
                    inside,
                    opoly.unsigned_area()
                ),
                Some(p),
            );
        } else if !bpoly.contains(&geo::Point::from(o.pts[0])) {
            note(
                notes,
                NoteKind::ObstacleClipped,
                format!(
                    "{file}: {} lies outside the boundary (vertex {} at {}): dropped",
                    o.id,
                    o.idx[0],
                    At::from(o.pts[0])
                ),
                Some(o.pts[0]),
            );
        }
        for b in &obstacles[k + 1..] {
            let overlap = rings_meet(o, b).map(|(_, _, p)| p).or_else(|| {
                [(o, b), (b, o)]
                    .into_iter()
                    .find(|(inner, outer)| {
                        outer.polygon().contains(&geo::Point::from(inner.pts[0]))
                    })
                    .map(|(inner, _)| inner.pts[0])
            });
            if let Some(p) = overlap {
                note(
                    notes,
                    NoteKind::ObstacleClipped,
                    format!(
                        "{file}: {} overlaps {} (near {}): merged into one obstacle",
                        o.id,
                        b.id,
                        At::from(p)
                    ),
                    Some(p),
                );
            }
        }
    }
    let obstacle_union = obstacles
        .iter()
        .fold(MultiPolygon::<f64>(vec![]), |acc, o| {
            acc.union(&o.polygon())
        });
    let water = MultiPolygon(vec![bpoly.clone()]).difference(&obstacle_union);
    let mut parts = water.0;
    parts.sort_by(|a, b| b.unsigned_area().total_cmp(&a.unsigned_area()));
    let Some(main) = parts.first().cloned() else {
        // Obstacles cover everything: an empty polygon, reported as nothing to cover.
        return Polygon::new(LineString::new(vec![]), vec![]);
    };
    for lost in &parts[1..] {
        note(
            notes,
            NoteKind::ObstacleClipped,
            format!(
                "{file}: obstacles cut off {:.2} m² of water near {} from the rest: dropped",
                lost.unsigned_area(),
                at_of(lost)
            ),
            lost.centroid().map(|c| c.0),
        );
    }
    orient_polygon(&main)
}

fn at_of(p: &Polygon<f64>) -> At {
    p.centroid()
        .map(|c| At::from(c.0))
        .unwrap_or(At(f64::NAN, f64::NAN))
}

/// Exterior counter-clockwise, holes clockwise, no closing-vertex duplicates beyond geo's own.
fn orient_polygon(p: &Polygon<f64>) -> Polygon<f64> {
    use geo::orient::{Direction, Orient};
    p.orient(Direction::Default)
}

/// Rejects a workspace with nothing left once shrunk; notes narrow regions and splits.
fn check_free_space(
    ws: &Workspace,
    file: &str,
    notes: &mut Vec<Note>,
) -> Result<(), WorkspaceError> {
    let fs = FreeSpace::new(ws);
    if fs.is_empty() || fs.region.unsigned_area() <= 0.0 {
        return Err(WorkspaceError::NothingToCover {
            file: file.to_string(),
            footprint_m: ws.footprint_m,
            clearance_m: fs.clearance_m,
        });
    }
    for n in narrow_regions(&fs, ws.footprint_m) {
        note(
            notes,
            NoteKind::NarrowRegion,
            format!(
                "{file}: a region of {:.2} m² near {} is narrower than the footprint ({} m) and \
                 will not be swept",
                n.unsigned_area(),
                at_of(&n),
                ws.footprint_m
            ),
            n.centroid().map(|c| c.0),
        );
    }
    if fs.region.0.len() > 1 {
        note(
            notes,
            NoteKind::FreeSpaceSplit,
            format!(
                "{file}: once shrunk by half the footprint, the free space falls into {} separate \
                 parts joined only by passages narrower than the footprint ({} m)",
                fs.region.0.len(),
                ws.footprint_m
            ),
            None,
        );
    }
    Ok(())
}

/// Parts of the free water that a footprint-sized disc cannot reach: the water minus the
/// morphological opening (shrunk region grown back by half a footprint). Every convex
/// corner leaves a sliver of about r²·(cot(θ/2) − (π − θ)/2); pieces smaller than one
/// footprint squared are those corners and are not reported. A 20° spike (about 1.1 m² at
/// a 1 m footprint) or an inlet a few footprints long is.
pub fn narrow_regions(fs: &FreeSpace, footprint_m: f64) -> Vec<Polygon<f64>> {
    let reached = fs.region.buffer(fs.clearance_m);
    let unreached = MultiPolygon(vec![fs.water.clone()]).difference(&reached);
    unreached
        .0
        .into_iter()
        .filter(|p| p.unsigned_area() >= footprint_m * footprint_m)
        .collect()
}

// ---------------------------------------------------------------------------------------
// GeoJSON and the local tangent-plane projection.

/// WGS84 semi-major axis, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;

fn e2() -> f64 {
    WGS84_F * (2.0 - WGS84_F)
}

/// Geodetic (degrees, height metres) → Earth-centred Earth-fixed, metres.
fn ecef(lat_deg: f64, lon_deg: f64, h_m: f64) -> [f64; 3] {
    let (lat, lon) = (lat_deg.to_radians(), lon_deg.to_radians());
    let n = WGS84_A_M / (1.0 - e2() * lat.sin().powi(2)).sqrt();
    [
        (n + h_m) * lat.cos() * lon.cos(),
        (n + h_m) * lat.cos() * lon.sin(),
        (n * (1.0 - e2()) + h_m) * lat.sin(),
    ]
}

/// ECEF → geodetic (degrees, degrees, metres), by fixed-point iteration (converges to
/// machine precision in a few steps near the surface).
fn geodetic(p: [f64; 3]) -> (f64, f64, f64) {
    let lon = p[1].atan2(p[0]);
    let r = p[0].hypot(p[1]);
    let mut lat = p[2].atan2(r * (1.0 - e2()));
    let mut h = 0.0;
    for _ in 0..10 {
        let n = WGS84_A_M / (1.0 - e2() * lat.sin().powi(2)).sqrt();
        h = r / lat.cos() - n;
        lat = p[2].atan2(r * (1.0 - e2() * n / (n + h)));
    }
    (lat.to_degrees(), lon.to_degrees(), h)
}

/// Rows east, north, up of the ECEF → ENU rotation at `o`.
fn enu_basis(o: GeoOrigin) -> [[f64; 3]; 3] {
    let (lat, lon) = (o.lat_deg.to_radians(), o.lon_deg.to_radians());
    let (sl, cl, sp, cp) = (lon.sin(), lon.cos(), lat.sin(), lat.cos());
    [
        [-sl, cl, 0.0],
        [-sp * cl, -sp * sl, cp],
        [cp * cl, cp * sl, sp],
    ]
}

/// Projects a point on the WGS84 ellipsoid (`lon_deg`, `lat_deg`, height 0) onto the
/// tangent plane at `origin`: x = north, y = east, metres.
pub fn project(origin: GeoOrigin, lon_deg: f64, lat_deg: f64) -> Point {
    let p = ecef(lat_deg, lon_deg, 0.0);
    let o = ecef(origin.lat_deg, origin.lon_deg, 0.0);
    let d = [p[0] - o[0], p[1] - o[1], p[2] - o[2]];
    let b = enu_basis(origin);
    let dot = |r: [f64; 3]| r[0] * d[0] + r[1] * d[1] + r[2] * d[2];
    Coord {
        x: dot(b[1]),
        y: dot(b[0]),
    }
}

/// Inverse of [`project`]: the point on the ellipsoid whose tangent-plane coordinates at
/// `origin` are `p` (x north, y east); returns (lon_deg, lat_deg).
pub fn unproject(origin: GeoOrigin, p: Point) -> (f64, f64) {
    let o = ecef(origin.lat_deg, origin.lon_deg, 0.0);
    let b = enu_basis(origin);
    // Start below the plane by the sphere's sag, then correct the height to zero.
    let mut up = -(p.x * p.x + p.y * p.y) / (2.0 * WGS84_A_M);
    let mut out = (origin.lon_deg, origin.lat_deg);
    for _ in 0..6 {
        let enu = [p.y, p.x, up];
        let q = [
            o[0] + b[0][0] * enu[0] + b[1][0] * enu[1] + b[2][0] * enu[2],
            o[1] + b[0][1] * enu[0] + b[1][1] * enu[1] + b[2][1] * enu[2],
            o[2] + b[0][2] * enu[0] + b[1][2] * enu[1] + b[2][2] * enu[2],
        ];
        let (lat, lon, h) = geodetic(q);
        out = (lon, lat);
        // Moving along the origin's up shifts the height by about cos(angle) ≈ 1 per metre;
        // the horizontal drift this causes is second order and re-solved next step.
        let back = project(origin, lon, lat);
        up -= h;
        if (back.x - p.x).abs() < 1e-9 && (back.y - p.y).abs() < 1e-9 && h.abs() < 1e-9 {
            break;
        }
    }
    out
}

/// One polygon of a GeoJSON file, in lon/lat, with where it came from.
struct GeoPolygon {
    rings: Vec<Vec<[f64; 2]>>,
    role: Option<Role>,
    /// `feature 3` or `geometry`.
    location: String,
    footprint_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Boundary,
    Obstacle,
}

/// Parses and validates a GeoJSON workspace held in `text`; `file` names it in errors and
/// `default_name` names the workspace when the file does not.
pub fn load_geojson_str(
    text: &str,
    file: &str,
    default_name: &str,
    opts: &LoadOptions,
) -> Result<Loaded, WorkspaceError> {
    let parse_err = |message: String| WorkspaceError::Parse {
        file: file.to_string(),
        message,
    };
    let gj: geojson::GeoJson = text
        .parse()
        .map_err(|e| parse_err(format!("not valid GeoJSON: {e}")))?;
    let mut notes = Vec::new();
    let mut polys: Vec<GeoPolygon> = Vec::new();
    let mut name = default_name.to_string();
    let mut push_geometry = |g: &geojson::Geometry,
                             role: Option<Role>,
                             location: String,
                             footprint_m: Option<f64>,
                             notes: &mut Vec<Note>| {
        use geojson::GeometryValue as G;
        let to_rings = |p: &Vec<Vec<geojson::Position>>| -> Vec<Vec<[f64; 2]>> {
            p.iter()
                .map(|r| {
                    r.iter()
                        .map(|pos| {
                            let s = pos.as_slice();
                            [
                                s.first().copied().unwrap_or(f64::NAN),
                                s.get(1).copied().unwrap_or(f64::NAN),
                            ]
                        })
                        .collect()
                })
                .collect()
        };
        match &g.value {
            G::Polygon { coordinates } => polys.push(GeoPolygon {
                rings: to_rings(coordinates),
                role,
                location,
                footprint_m,
            }),
            G::MultiPolygon { coordinates } => {
                for (k, p) in coordinates.iter().enumerate() {
                    polys.push(GeoPolygon {
                        rings: to_rings(p),
                        role,
                        location: format!("{location}, polygon {k}"),
                        footprint_m,
                    });
                }
            }
            other => note(
                notes,
                NoteKind::Ignored,
                format!(
                    "{file}: {location}: a {} is not a polygon: ignored",
                    other.type_name()
                ),
                None,
            ),
        }
    };
    match &gj {
        geojson::GeoJson::Geometry(g) => {
            push_geometry(g, None, "geometry".into(), None, &mut notes);
        }
        geojson::GeoJson::Feature(f) => {
            let (role, fp) = feature_props(f, "feature 0", file)?;
            match &f.geometry {
                Some(g) => push_geometry(g, role, "feature 0".into(), fp, &mut notes),
                None => return Err(parse_err("the feature has no geometry".into())),
            }
        }
        geojson::GeoJson::FeatureCollection(fc) => {
            if let Some(serde_json::Value::String(n)) =
                fc.foreign_members.as_ref().and_then(|m| m.get("name"))
            {
                name = n.clone();
            }
            for (k, f) in fc.features.iter().enumerate() {
                let loc = format!("feature {k}");
                let (role, fp) = feature_props(f, &loc, file)?;
                match &f.geometry {
                    Some(g) => push_geometry(g, role, loc, fp, &mut notes),
                    None => note(
                        &mut notes,
                        NoteKind::Ignored,
                        format!("{file}: {loc} has no geometry: ignored"),
                        None,
                    ),
                }
            }
        }
    }
    if polys.is_empty() {
        return Err(parse_err("no Polygon or MultiPolygon found".into()));
    }
    let boundaries: Vec<usize> = (0..polys.len())
        .filter(|&i| polys[i].role == Some(Role::Boundary))
        .collect();
    let bi = match boundaries.as_slice() {
        [one] => *one,
        [] => {
            // Largest polygon by its exterior's area, projected about its own first vertex.
            let area = |p: &GeoPolygon| -> f64 {
                let Some(r) = p.rings.first().filter(|r| !r.is_empty()) else {
                    return 0.0;
                };
                let o = GeoOrigin {
                    lon_deg: r[0][0],
                    lat_deg: r[0][1],
                };
                let pts: Vec<Coord<f64>> = r.iter().map(|c| project(o, c[0], c[1])).collect();
                Polygon::new(LineString::from(pts), vec![]).unsigned_area()
            };
            (0..polys.len())
                .filter(|&i| polys[i].role != Some(Role::Obstacle))
                .max_by(|&a, &b| area(&polys[a]).total_cmp(&area(&polys[b])))
                .ok_or_else(|| {
                    parse_err("every polygon has role \"obstacle\": no boundary".into())
                })?
        }
        many => {
            return Err(parse_err(format!(
                "{} polygons have role \"boundary\" ({}); a workspace has exactly one",
                many.len(),
                many.iter()
                    .map(|&i| polys[i].location.clone())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    };
    let b = &polys[bi];
    let Some(first) = b.rings.first().and_then(|r| r.first()) else {
        return Err(parse_err(format!(
            "{}: the boundary polygon has no vertices",
            b.location
        )));
    };
    // Rings in lon/lat with their names: the boundary's holes are the first obstacles.
    let mut lonlat: Vec<(&Vec<[f64; 2]>, RingRef)> = vec![(
        &b.rings[0],
        RingRef {
            ring: Ring::Boundary,
            location: Some(format!("{}, ring 0", b.location)),
        },
    )];
    for (r, ring) in b.rings.iter().enumerate().skip(1) {
        let k = lonlat.len() - 1;
        lonlat.push((
            ring,
            RingRef {
                ring: Ring::Obstacle(k),
                location: Some(format!("{}, ring {r}", b.location)),
            },
        ));
    }
    for (i, p) in polys.iter().enumerate() {
        if i == bi {
            continue;
        }
        if let Some(r) = p.rings.first() {
            let k = lonlat.len() - 1;
            lonlat.push((
                r,
                RingRef {
                    ring: Ring::Obstacle(k),
                    location: Some(format!("{}, ring 0", p.location)),
                },
            ));
        }
        if p.rings.len() > 1 {
            note(
                &mut notes,
                NoteKind::Ignored,
                format!(
                    "{file}: {}: {} hole(s) inside an obstacle are unreachable: ignored",
                    p.location,
                    p.rings.len() - 1
                ),
                None,
            );
        }
    }
    for (ring, id) in &lonlat {
        for (v, c) in ring.iter().enumerate() {
            if !c[0].is_finite() || !c[1].is_finite() {
                return Err(WorkspaceError::NonFinite {
                    file: file.to_string(),
                    ring: id.clone(),
                    vertex: v,
                    x: c[0],
                    y: c[1],
                });
            }
            if !(-180.0..=180.0).contains(&c[0]) || !(-90.0..=90.0).contains(&c[1]) {
                return Err(WorkspaceError::BadLonLat {
                    file: file.to_string(),
                    ring: id.clone(),
                    vertex: v,
                    lon: c[0],
                    lat: c[1],
                });
            }
        }
    }
    let origin = opts.origin.unwrap_or(GeoOrigin {
        lon_deg: first[0],
        lat_deg: first[1],
    });
    if !(origin.lat_deg.is_finite()
        && origin.lon_deg.is_finite()
        && (-90.0..=90.0).contains(&origin.lat_deg)
        && (-180.0..=180.0).contains(&origin.lon_deg))
    {
        return Err(parse_err(format!(
            "origin lat {}, lon {} is not a valid WGS84 position",
            origin.lat_deg, origin.lon_deg
        )));
    }
    let mut projected = lonlat.into_iter().map(|(ring, id)| {
        let pts: Vec<[f64; 2]> = ring
            .iter()
            .map(|c| {
                let p = project(origin, c[0], c[1]);
                [p.x, p.y]
            })
            .collect();
        (pts, id.location)
    });
    let boundary = projected.next().expect("the boundary ring");
    let obstacles: Vec<_> = projected.collect();
    let footprint = b.footprint_m.unwrap_or(DEFAULT_FOOTPRINT_M);
    tracing::info!(
        "{file}: projected about origin lat {:.7}, lon {:.7}",
        origin.lat_deg,
        origin.lon_deg
    );
    build(
        &name,
        footprint,
        RawRings {
            boundary,
            obstacles,
        },
        Some(origin),
        file,
        opts,
        notes,
    )
}

/// The `role` and `footprint_m` properties of a feature.
fn feature_props(
    f: &geojson::Feature,
    loc: &str,
    file: &str,
) -> Result<(Option<Role>, Option<f64>), WorkspaceError> {
    let Some(props) = &f.properties else {
        return Ok((None, None));
    };
    let role = match props.get("role") {
        None | Some(serde_json::Value::Null) => None,
        Some(serde_json::Value::String(s)) if s == "boundary" => Some(Role::Boundary),
        Some(serde_json::Value::String(s)) if s == "obstacle" => Some(Role::Obstacle),
        Some(other) => {
            return Err(WorkspaceError::Parse {
                file: file.to_string(),
                message: format!(
                    "{loc}: property \"role\" is {other}; expected \"boundary\" or \"obstacle\""
                ),
            });
        }
    };
    let fp = match props.get("footprint_m") {
        None | Some(serde_json::Value::Null) => None,
        Some(v) => Some(v.as_f64().ok_or_else(|| WorkspaceError::Parse {
            file: file.to_string(),
            message: format!("{loc}: property \"footprint_m\" is {v}; expected a number of metres"),
        })?),
    };
    Ok((role, fp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn params(rel: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap()
            .join("params")
            .join(rel)
    }

    fn rings(boundary: &[[f64; 2]], obstacles: &[Vec<[f64; 2]>]) -> Result<Loaded, WorkspaceError> {
        from_rings(
            "t",
            1.0,
            boundary,
            obstacles,
            "t.toml",
            &LoadOptions::default(),
        )
    }

    fn err(boundary: &[[f64; 2]], obstacles: &[Vec<[f64; 2]>]) -> String {
        match rings(boundary, obstacles) {
            Ok(_) => panic!("expected an error"),
            Err(e) => e.to_string(),
        }
    }

    fn assert_has(msg: &str, parts: &[&str]) {
        for p in parts {
            assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
        }
    }

    const SQ: [[f64; 2]; 4] = [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]];

    fn square(x: f64, y: f64, s: f64) -> Vec<[f64; 2]> {
        vec![[x, y], [x + s, y], [x + s, y + s], [x, y + s]]
    }

    fn signed_area(r: &LineString<f64>) -> f64 {
        r.0.windows(2)
            .map(|w| w[0].x * w[1].y - w[1].x * w[0].y)
            .sum::<f64>()
            / 2.0
    }

    /// Closed-form generalized width ½ Σ |e| |sin(θe − φ)| minimised over edge directions.
    fn min_width(p: &Polygon<f64>) -> f64 {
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

    #[test]
    fn seed_workspaces_load_and_have_their_target_sizes() {
        // (file, range of the undecomposed min width / footprint = estimated sweeps)
        for (file, lo, hi) in [
            ("fig8-left.toml", 28.0, 34.0),
            ("fig8-right.toml", 37.0, 45.0),
            ("fig5.toml", 47.0, 51.0),
            ("bay.toml", 200.0, 500.0),
        ] {
            let l = load(
                &params(&format!("workspaces/{file}")),
                &LoadOptions::default(),
            )
            .unwrap_or_else(|e| panic!("{e}"));
            let ws = &l.workspace;
            assert_eq!(ws.footprint_m, 1.0);
            assert!(ws.origin.is_none());
            let sweeps = min_width(&ws.polygon) / ws.footprint_m;
            assert!((lo..=hi).contains(&sweeps), "{file}: {sweeps} sweeps");
            assert!(
                l.notes.iter().all(|n| n.kind != NoteKind::FreeSpaceSplit),
                "{file}: {:?}",
                l.notes
            );
        }
        let bay = load(&params("workspaces/bay.toml"), &LoadOptions::default()).unwrap();
        assert_eq!(bay.workspace.polygon.interiors().len(), 3);
        let (lo, hi) = bbox(&bay.workspace.polygon.exterior().0);
        assert!((230.0..270.0).contains(&(hi.x - lo.x)) && (380.0..420.0).contains(&(hi.y - lo.y)));
    }

    #[test]
    fn normalises_closing_vertex_repeats_and_orientation() {
        // Clockwise boundary, closed, with a repeated vertex; counter-clockwise hole.
        let b = [
            [0.0, 0.0],
            [0.0, 20.0],
            [0.0, 20.0],
            [20.0, 20.0],
            [20.0, 0.0],
            [0.0, 0.0],
        ];
        let hole = vec![[5.0, 5.0], [8.0, 5.0], [8.0, 8.0], [5.0, 8.0], [5.0, 5.0]];
        let l = rings(&b, &[hole]).unwrap();
        let p = &l.workspace.polygon;
        assert_eq!(
            p.exterior().0.len(),
            5,
            "4 distinct vertices + geo's closing one"
        );
        assert!(
            signed_area(p.exterior()) > 0.0,
            "exterior counter-clockwise"
        );
        assert!(signed_area(&p.interiors()[0]) < 0.0, "holes clockwise");
        assert!((p.unsigned_area() - (400.0 - 9.0)).abs() < 1e-9);
        assert!(l.notes.is_empty(), "{:?}", l.notes);
    }

    #[test]
    fn rejects_too_few_distinct_vertices() {
        let m = err(&[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0]], &[]);
        assert_has(
            &m,
            &["t.toml", "boundary", "2 distinct vertices", "at least 3"],
        );
        // Alternating between two points is still two distinct vertices.
        let m = err(&SQ, &[vec![[1.0, 1.0], [2.0, 2.0], [1.0, 1.0], [2.0, 2.0]]]);
        assert_has(&m, &["obstacle 0", "2 distinct vertices", "of 4 written"]);
    }

    #[test]
    fn rejects_non_finite_coordinates() {
        let m = err(&[[0.0, 0.0], [f64::NAN, 1.0], [1.0, 1.0]], &[]);
        assert_has(&m, &["t.toml", "boundary vertex 1", "not finite"]);
        let m = err(
            &SQ,
            &[
                square(2.0, 2.0, 1.0),
                vec![[5.0, 5.0], [6.0, 5.0], [6.0, f64::INFINITY]],
            ],
        );
        assert_has(&m, &["obstacle 1 vertex 2", "not finite"]);
        // TOML spells them `nan` and `inf`.
        let e = load_toml_str(
            "name = \"x\"\nboundary = [[0.0, 0.0], [10.0, 0.0], [inf, 10.0]]\n",
            "x.toml",
            &LoadOptions::default(),
        )
        .unwrap_err();
        assert_has(
            &e.to_string(),
            &["x.toml", "boundary vertex 2", "not finite"],
        );
    }

    #[test]
    fn rejects_zero_area() {
        let m = err(&[[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [3.0, 3.0]], &[]);
        assert_has(
            &m,
            &["t.toml", "boundary has zero area", "vertex 0", "collinear"],
        );
    }

    #[test]
    fn rejects_self_intersection_naming_both_edges() {
        // A bow tie: edge 0→1 crosses edge 2→3 at (5, 5).
        let m = err(&[[0.0, 0.0], [10.0, 10.0], [10.0, 0.0], [0.0, 10.0]], &[]);
        assert_has(
            &m,
            &[
                "t.toml",
                "boundary is self-intersecting",
                "edge 0→1",
                "edge 2→3",
                "(5.000, 5.000)",
            ],
        );
        // A ring that revisits a vertex (vertex 4 is vertex 2 again).
        let pinch = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [14.0, 10.0],
            [10.0, 10.0],
            [0.0, 10.0],
        ];
        let m = err(&pinch, &[]);
        assert_has(
            &m,
            &[
                "self-intersecting",
                "edge 1→2",
                "edge 3→4",
                "(10.000, 10.000)",
            ],
        );
        // A spike doubling back along the edge it came from.
        let spike = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [10.0, 5.0],
            [0.0, 10.0],
        ];
        let m = err(&spike, &[]);
        assert_has(&m, &["self-intersecting", "edge 1→2", "edge 2→3"]);
        // Indices are those of the file even after a repeated vertex was dropped.
        let m = err(
            &SQ,
            &[vec![
                [2.0, 2.0],
                [2.0, 2.0],
                [6.0, 6.0],
                [6.0, 2.0],
                [2.0, 6.0],
            ]],
        );
        assert_has(
            &m,
            &["obstacle 0 is self-intersecting", "edge 0→2", "edge 3→4"],
        );
    }

    #[test]
    fn rejects_obstacle_outside_the_boundary() {
        let m = err(&SQ, &[square(2.0, 2.0, 2.0), square(30.0, 30.0, 2.0)]);
        assert_has(
            &m,
            &[
                "t.toml",
                "obstacle 1 lies outside the boundary",
                "vertex 0",
                "(30.000, 30.000)",
                "--clip-obstacles",
            ],
        );
    }

    #[test]
    fn rejects_obstacle_crossing_the_boundary() {
        let m = err(&SQ, &[square(18.0, 5.0, 4.0)]);
        assert_has(
            &m,
            &[
                "obstacle 0 crosses the boundary",
                "edge 0→1",
                "boundary edge 1→2",
                "(20.000, 5.000)",
            ],
        );
        // Touching the boundary from inside counts as crossing it.
        let m = err(&SQ, &[square(16.0, 5.0, 4.0)]);
        assert_has(&m, &["obstacle 0 crosses the boundary"]);
    }

    #[test]
    fn rejects_overlapping_obstacles() {
        let m = err(
            &SQ,
            &[
                square(2.0, 2.0, 4.0),
                square(10.0, 10.0, 2.0),
                square(4.0, 4.0, 4.0),
            ],
        );
        assert_has(
            &m,
            &[
                "obstacle 0 overlaps obstacle 2",
                "obstacle 0 edge",
                "obstacle 2 edge",
            ],
        );
        let m = err(&SQ, &[square(2.0, 2.0, 8.0), square(4.0, 4.0, 2.0)]);
        assert_has(
            &m,
            &[
                "obstacle 1 overlaps obstacle 0",
                "lies inside it",
                "vertex 0",
                "(4.000, 4.000)",
            ],
        );
    }

    #[test]
    fn rejects_a_workspace_with_nothing_left_once_shrunk() {
        let m = err(&[[0.0, 0.0], [10.0, 0.0], [10.0, 0.8], [0.0, 0.8]], &[]);
        assert_has(
            &m,
            &[
                "t.toml",
                "nothing left to cover",
                "0.5 m",
                "footprint (1 m)",
            ],
        );
        // The footprint override applies too: 4 m wide water, 5 m footprint.
        let opts = LoadOptions {
            footprint_override: Some(5.0),
            ..Default::default()
        };
        let e = from_rings("t", 1.0, &square(0.0, 0.0, 4.0), &[], "t.toml", &opts).unwrap_err();
        assert!(
            matches!(e, WorkspaceError::NothingToCover { footprint_m, .. } if footprint_m == 5.0)
        );
    }

    #[test]
    fn rejects_a_bad_footprint() {
        for fp in [0.0, -1.0, f64::NAN] {
            let e = from_rings("t", fp, &SQ, &[], "t.toml", &LoadOptions::default()).unwrap_err();
            assert_has(&e.to_string(), &["t.toml", "footprint_m must be", "> 0"]);
        }
    }

    #[test]
    fn rejects_unknown_keys_and_missing_fields_in_toml() {
        let opts = LoadOptions::default();
        let e = load_toml_str(
            "name = \"x\"\nboundary = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]]\nobstacle = []\n",
            "x.toml",
            &opts,
        )
        .unwrap_err();
        assert_has(
            &e.to_string(),
            &["x.toml", "unknown field `obstacle`", "obstacles"],
        );
        let e = load_toml_str("name = \"x\"\n", "x.toml", &opts).unwrap_err();
        assert_has(&e.to_string(), &["x.toml", "missing field `boundary`"]);
        let e = load(Path::new("/nonexistent/ws.toml"), &opts).unwrap_err();
        assert_has(&e.to_string(), &["/nonexistent/ws.toml", "cannot read"]);
    }

    #[test]
    fn clip_obstacles_cuts_merges_and_drops_with_notes() {
        let opts = LoadOptions {
            clip_obstacles: true,
            ..Default::default()
        };
        let obstacles = [
            square(18.0, 5.0, 4.0), // crosses the boundary: 2 x 4 m² of it inside
            square(2.0, 2.0, 4.0),  // overlaps the next: merged
            square(4.0, 4.0, 4.0),
            square(30.0, 30.0, 2.0), // outside: dropped
        ];
        let l = from_rings("t", 1.0, &SQ, &obstacles, "t.toml", &opts).unwrap();
        let p = &l.workspace.polygon;
        let merged = 16.0 + 16.0 - 4.0;
        assert!(
            (p.unsigned_area() - (400.0 - 8.0 - merged)).abs() < 1e-6,
            "{}",
            p.unsigned_area()
        );
        assert_eq!(
            p.interiors().len(),
            1,
            "the two overlapping obstacles become one hole"
        );
        assert!(signed_area(p.exterior()) > 0.0 && signed_area(&p.interiors()[0]) < 0.0);
        let clipped: Vec<&Note> = l
            .notes
            .iter()
            .filter(|n| n.kind == NoteKind::ObstacleClipped)
            .collect();
        assert_eq!(clipped.len(), 3, "{:?}", l.notes);
        assert_has(
            &clipped[0].message,
            &[
                "obstacle 0 crosses the boundary",
                "8.00 m² of its 16.00 m² kept",
            ],
        );
        assert_has(
            &clipped[1].message,
            &["obstacle 1 overlaps obstacle 2", "merged"],
        );
        assert_has(&clipped[2].message, &["obstacle 3 lies outside", "dropped"]);
        // An obstacle cutting the water in two keeps the larger part and says so.
        let wall = vec![[-1.0, 5.0], [21.0, 5.0], [21.0, 6.0], [-1.0, 6.0]];
        let l = from_rings("t", 1.0, &SQ, &[wall], "t.toml", &opts).unwrap();
        assert!((l.workspace.polygon.unsigned_area() - 280.0).abs() < 1e-6);
        assert!(
            l.notes
                .iter()
                .any(|n| n.message.contains("cut off 100.00 m²")),
            "{:?}",
            l.notes
        );
    }

    #[test]
    fn reports_regions_narrower_than_the_footprint() {
        // A 20 m square with a 0.6 m wide, 10 m long inlet on its east side.
        let b = [
            [0.0, 0.0],
            [20.0, 0.0],
            [20.0, 20.0],
            [10.3, 20.0],
            [10.3, 30.0],
            [9.7, 30.0],
            [9.7, 20.0],
            [0.0, 20.0],
        ];
        let l = rings(&b, &[]).unwrap();
        let narrow: Vec<&Note> = l
            .notes
            .iter()
            .filter(|n| n.kind == NoteKind::NarrowRegion)
            .collect();
        assert_eq!(narrow.len(), 1, "{:?}", l.notes);
        let at = narrow[0].at.unwrap();
        assert!((at[0] - 10.0).abs() < 0.1 && at[1] > 20.0, "{at:?}");
        assert_has(
            &narrow[0].message,
            &[
                "t.toml",
                "narrower than the footprint (1 m)",
                "not be swept",
            ],
        );
        // Two basins joined by that kind of channel: the free space splits, and it is said.
        let b = [
            [0.0, 0.0],
            [10.0, 0.0],
            [10.0, 10.0],
            [5.3, 10.0],
            [5.3, 15.0],
            [10.0, 15.0],
            [10.0, 25.0],
            [0.0, 25.0],
            [0.0, 15.0],
            [4.7, 15.0],
            [4.7, 10.0],
            [0.0, 10.0],
        ];
        let l = rings(&b, &[]).unwrap();
        assert!(
            l.notes
                .iter()
                .any(|n| n.kind == NoteKind::FreeSpaceSplit && n.message.contains("2 separate"))
        );
        assert!(l.notes.iter().any(|n| n.kind == NoteKind::NarrowRegion));
        // A plain square (right-angled corners) has nothing to report.
        assert!(
            rings(&SQ, &[square(5.0, 5.0, 3.0)])
                .unwrap()
                .notes
                .is_empty()
        );
    }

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

    #[test]
    fn loads_the_harbour_geojson_about_its_first_vertex() {
        use geo::GeodesicArea;
        let l = load(
            &params("workspaces/harbour.geojson"),
            &LoadOptions::default(),
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let ws = &l.workspace;
        let origin = ws.origin.expect("origin recorded");
        assert_eq!((origin.lon_deg, origin.lat_deg), (23.64120, 37.93510));
        assert_eq!(ws.name, "harbour");
        assert_eq!(ws.polygon.interiors().len(), 2);
        // The projected area equals the ellipsoidal area of the lon/lat polygon.
        let text = std::fs::read_to_string(params("workspaces/harbour.geojson")).unwrap();
        let gj: geojson::GeoJson = text.parse().unwrap();
        let geojson::GeoJson::FeatureCollection(fc) = gj else {
            panic!()
        };
        let geo_area = |i: usize| -> f64 {
            let g: geo::Geometry<f64> =
                fc.features[i].geometry.clone().unwrap().try_into().unwrap();
            let geo::Geometry::Polygon(p) = g else {
                panic!()
            };
            // geo's geodesic area wants RFC 7946's counter-clockwise exterior.
            use geo::orient::{Direction, Orient};
            p.orient(Direction::Default).geodesic_area_unsigned()
        };
        let expected = geo_area(0) - geo_area(1) - geo_area(2);
        assert!((ws.polygon.unsigned_area() - expected).abs() / expected < 1e-5);
        assert!(
            (40_000.0..200_000.0).contains(&expected),
            "{expected} m²: a few hundred metres across"
        );
        assert!(
            l.notes.iter().all(|n| n.kind != NoteKind::FreeSpaceSplit),
            "{:?}",
            l.notes
        );
    }

    const GJ_SQUARE: &str =
        r#"[[10.0, 50.0], [10.001, 50.0], [10.001, 50.001], [10.0, 50.001], [10.0, 50.0]]"#;
    const GJ_HOLE: &str = r#"[[10.0003, 50.0003], [10.0003, 50.0005], [10.0005, 50.0005], [10.0005, 50.0003], [10.0003, 50.0003]]"#;

    fn gj(text: &str, opts: &LoadOptions) -> Result<Loaded, WorkspaceError> {
        load_geojson_str(text, "w.geojson", "w", opts)
    }

    #[test]
    fn geojson_polygon_first_ring_is_the_boundary_and_origin_option_is_used() {
        let text = format!(r#"{{"type": "Polygon", "coordinates": [{GJ_SQUARE}, {GJ_HOLE}]}}"#);
        let origin = GeoOrigin {
            lat_deg: 50.0005,
            lon_deg: 10.0005,
        };
        let l = gj(
            &text,
            &LoadOptions {
                origin: Some(origin),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(l.workspace.origin, Some(origin));
        let p = &l.workspace.polygon;
        assert_eq!(p.interiors().len(), 1);
        // The origin is the square's centre: the boundary straddles (0, 0), x north.
        let (lo, hi) = bbox(&p.exterior().0);
        assert!((lo.x + hi.x).abs() < 0.01 && (lo.y + hi.y).abs() < 0.01);
        assert!(
            (hi.x - lo.x - 111.2).abs() < 0.5,
            "0.001° of latitude ≈ 111.2 m"
        );
        assert!(
            (hi.y - lo.y - 71.7).abs() < 0.5,
            "0.001° of longitude at 50° ≈ 71.7 m"
        );
        assert!(signed_area(p.exterior()) > 0.0 && signed_area(&p.interiors()[0]) < 0.0);
    }

    #[test]
    fn geojson_without_roles_takes_the_largest_polygon_as_boundary() {
        let text = format!(
            r#"{{"type": "FeatureCollection", "features": [
              {{"type": "Feature", "properties": null, "geometry": {{"type": "Polygon", "coordinates": [{GJ_HOLE}]}}}},
              {{"type": "Feature", "properties": {{}}, "geometry": {{"type": "Polygon", "coordinates": [{GJ_SQUARE}]}}}},
              {{"type": "Feature", "properties": {{}}, "geometry": {{"type": "Point", "coordinates": [10.0, 50.0]}}}}
            ]}}"#
        );
        let l = gj(&text, &LoadOptions::default()).unwrap();
        assert_eq!(
            l.workspace.origin.map(|o| (o.lon_deg, o.lat_deg)),
            Some((10.0, 50.0))
        );
        assert_eq!(l.workspace.polygon.interiors().len(), 1);
        assert!(
            l.notes
                .iter()
                .any(|n| n.kind == NoteKind::Ignored && n.message.contains("feature 2: a Point"))
        );
    }

    #[test]
    fn geojson_errors_name_the_feature_ring_and_vertex() {
        let opts = LoadOptions::default();
        let fc = |features: &str| {
            format!(r#"{{"type": "FeatureCollection", "features": [{features}]}}"#)
        };
        let feat = |role: &str, coords: &str| {
            format!(
                r#"{{"type": "Feature", "properties": {{"role": {role}}}, "geometry": {{"type": "Polygon", "coordinates": [{coords}]}}}}"#
            )
        };
        let two = fc(&format!(
            "{},{}",
            feat("\"boundary\"", GJ_SQUARE),
            feat("\"boundary\"", GJ_HOLE)
        ));
        assert_has(
            &gj(&two, &opts).unwrap_err().to_string(),
            &[
                "w.geojson",
                "2 polygons have role \"boundary\"",
                "feature 0, feature 1",
            ],
        );
        let bad_role = fc(&feat("\"island\"", GJ_SQUARE));
        assert_has(
            &gj(&bad_role, &opts).unwrap_err().to_string(),
            &[
                "w.geojson",
                "feature 0",
                "\"island\"",
                "expected \"boundary\" or \"obstacle\"",
            ],
        );
        // Latitude first by mistake: 95° is no latitude.
        let swapped = r#"[[50.0, 10.0], [50.0, 95.0], [50.001, 10.001], [50.0, 10.0]]"#;
        let e = gj(
            &fc(&format!(
                "{},{}",
                feat("\"boundary\"", GJ_SQUARE),
                feat("\"obstacle\"", swapped)
            )),
            &opts,
        )
        .unwrap_err();
        assert_has(
            &e.to_string(),
            &[
                "w.geojson",
                "obstacle 0 (feature 1, ring 0) vertex 1",
                "[50, 95]",
                "longitude first",
            ],
        );
        // A bow-tie obstacle: the error names its feature as well.
        let bow = r#"[[10.0002, 50.0002], [10.0004, 50.0004], [10.0004, 50.0002], [10.0002, 50.0004], [10.0002, 50.0002]]"#;
        let e = gj(
            &fc(&format!(
                "{},{}",
                feat("\"boundary\"", GJ_SQUARE),
                feat("\"obstacle\"", bow)
            )),
            &opts,
        )
        .unwrap_err();
        assert_has(
            &e.to_string(),
            &[
                "obstacle 0 (feature 1, ring 0) is self-intersecting",
                "edge 0→1",
                "edge 2→3",
            ],
        );
        let none = fc(
            r#"{"type": "Feature", "properties": {}, "geometry": {"type": "Point", "coordinates": [1.0, 2.0]}}"#,
        );
        assert_has(
            &gj(&none, &opts).unwrap_err().to_string(),
            &["w.geojson", "no Polygon"],
        );
        assert_has(
            &gj("{ not json", &opts).unwrap_err().to_string(),
            &["w.geojson", "not valid GeoJSON"],
        );
    }
}
