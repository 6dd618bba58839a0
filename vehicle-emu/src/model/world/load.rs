//! Reading a world file: the forms of a workspace file (TOML in metres, GeoJSON in lon/lat),
//! with an optional `height_m` (and `name`) per obstacle and an optional `[floor]`.
//!
//! The planner's loader (`planner::workspace`) is not reused: it enforces what a *survey*
//! needs (obstacles inside the boundary and disjoint, water left to cover at a footprint) and
//! a world must not (a rock on a wreck overlaps it, a mooring outside the survey is still in
//! the water), it knows no heights, and depending on it would bring the planner (rayon, geo's
//! boolean operations) into the emulator. What is shared is the file's shape and the ring
//! checks (finite, three distinct vertices, non-zero area, simple), with errors that name the
//! file, the obstacle and the vertex or edge as the planner's do.

use super::geometry::{Ring, segments_meet, signed_area};
use super::{Floor, Obstacle, World};
use geodesy::{GeoOrigin, TangentPlane};
use serde::Deserialize;
use serde_json::Value as Json;
use std::path::Path;

/// Why a world file was rejected. Every message starts with the file.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{file}: {message}")]
    Parse { file: String, message: String },
    /// A problem with one obstacle (`what` names it: `obstacle 2`, with the GeoJSON feature
    /// where there is one, and the vertex or edge).
    #[error("{file}: {what}: {problem}")]
    Invalid {
        file: String,
        what: String,
        problem: String,
    },
}

/// Loads a world from TOML (`.toml`) or GeoJSON (`.geojson`, `.json`, or any file whose first
/// non-blank character is `{`). GeoJSON is projected about `origin`, the emulator's origin
/// of LOCAL_POSITION_NED, so that the world sits where a lon/lat workspace of the same
/// place does.
pub fn load(path: &Path, origin: GeoOrigin) -> Result<World, WorldError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|source| WorldError::Io {
        file: file.clone(),
        source,
    })?;
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("world")
        .to_string();
    let is_json = match ext.as_deref() {
        Some("toml") => false,
        Some("geojson") | Some("json") => true,
        _ => text.trim_start().starts_with('{'),
    };
    if is_json {
        from_geojson_str(&text, &file, &stem, origin)
    } else {
        from_toml_str(&text, &file, &stem)
    }
}

/// A world file as written in TOML. A workspace file is a world file: its `boundary`,
/// `footprint_m` and `boundary_open_water` are accepted and ignored.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct WorldToml {
    name: Option<String>,
    /// A workspace's footprint: not the world's concern.
    #[serde(default, rename = "footprint_m")]
    _footprint_m: Option<f64>,
    /// The survey's boundary: ignored (the water goes on beyond it).
    #[serde(default, rename = "boundary")]
    _boundary: Option<Vec<[f64; 2]>>,
    /// Whether the planner may plan past the boundary: the planner's concern.
    #[serde(default, rename = "boundary_open_water")]
    _boundary_open_water: Option<bool>,
    /// Each a ring `[[x, y], ...]` (to the surface) or a table
    /// `{ ring = [[x, y], ...], height_m = 2.0, name = "wreck" }`.
    #[serde(default)]
    obstacles: Vec<toml::Value>,
    floor: Option<Floor>,
}

/// Parses and validates a TOML world held in `text`; `file` names it in errors and
/// `default_name` names the world when the file does not.
pub fn from_toml_str(text: &str, file: &str, default_name: &str) -> Result<World, WorldError> {
    let raw: WorldToml = toml::from_str(text).map_err(|e| WorldError::Parse {
        file: file.to_string(),
        message: format!("not a valid world TOML: {}", e.to_string().trim_end()),
    })?;
    let mut obstacles = Vec::with_capacity(raw.obstacles.len());
    for (k, v) in raw.obstacles.iter().enumerate() {
        let what = format!("obstacle {k}");
        let raw = toml_obstacle(v, file, &what)?;
        obstacles.push(build_obstacle(k, raw, None, file)?);
    }
    finish(
        raw.name.unwrap_or_else(|| default_name.to_string()),
        file,
        obstacles,
        raw.floor,
    )
}

/// An obstacle as read, before its ring is checked.
struct RawObstacle {
    ring: Vec<[f64; 2]>,
    height_m: Option<f64>,
    name: Option<String>,
}

fn invalid(file: &str, what: &str, problem: impl Into<String>) -> WorldError {
    WorldError::Invalid {
        file: file.to_string(),
        what: what.to_string(),
        problem: problem.into(),
    }
}

fn toml_obstacle(v: &toml::Value, file: &str, what: &str) -> Result<RawObstacle, WorldError> {
    let ring_of = |v: &toml::Value| -> Result<Vec<[f64; 2]>, WorldError> {
        let arr = v.as_array().ok_or_else(|| {
            invalid(
                file,
                what,
                format!("ring must be an array of [x, y] in metres, got {v}"),
            )
        })?;
        arr.iter()
            .enumerate()
            .map(|(i, p)| {
                let xy = p.as_array().filter(|a| a.len() == 2).and_then(|a| {
                    let num = |x: &toml::Value| x.as_float().or(x.as_integer().map(|i| i as f64));
                    Some([num(&a[0])?, num(&a[1])?])
                });
                xy.ok_or_else(|| {
                    invalid(
                        file,
                        &format!("{what} vertex {i}"),
                        format!("expected [x, y] in metres, got {p}"),
                    )
                })
            })
            .collect()
    };
    match v {
        toml::Value::Array(_) => Ok(RawObstacle {
            ring: ring_of(v)?,
            height_m: None,
            name: None,
        }),
        toml::Value::Table(t) => {
            for key in t.keys() {
                if !matches!(key.as_str(), "ring" | "height_m" | "name") {
                    return Err(invalid(
                        file,
                        what,
                        format!("unknown key `{key}` (expected ring, height_m, name)"),
                    ));
                }
            }
            let ring = ring_of(
                t.get("ring")
                    .ok_or_else(|| invalid(file, what, "missing `ring`"))?,
            )?;
            let height_m = match t.get("height_m") {
                None => None,
                Some(h) => Some(
                    h.as_float()
                        .or(h.as_integer().map(|i| i as f64))
                        .ok_or_else(|| {
                            invalid(
                                file,
                                what,
                                format!("height_m must be a number of metres, got {h}"),
                            )
                        })?,
                ),
            };
            let name = match t.get("name") {
                None => None,
                Some(n) => Some(
                    n.as_str()
                        .ok_or_else(|| {
                            invalid(file, what, format!("name must be a string, got {n}"))
                        })?
                        .to_string(),
                ),
            };
            Ok(RawObstacle {
                ring,
                height_m,
                name,
            })
        }
        other => Err(invalid(
            file,
            what,
            format!(
                "expected a ring [[x, y], ...] or a table {{ ring = ..., height_m = ... }}, got {other}"
            ),
        )),
    }
}

/// Cleans and checks one obstacle: `location` (GeoJSON: `feature 3, ring 0`) is added to
/// its name in errors.
fn build_obstacle(
    index: usize,
    raw: RawObstacle,
    location: Option<&str>,
    file: &str,
) -> Result<Obstacle, WorldError> {
    let what = match location {
        Some(l) => format!("obstacle {index} ({l})"),
        None => format!("obstacle {index}"),
    };
    if let Some(h) = raw.height_m
        && !(h.is_finite() && h > 0.0)
    {
        return Err(invalid(
            file,
            &what,
            format!("height_m must be a finite number of metres > 0, got {h}"),
        ));
    }
    let pts = clean_ring(&raw.ring, file, &what)?;
    Ok(Obstacle {
        index,
        name: raw.name,
        ring: Ring::new(pts),
        height_m: raw.height_m,
    })
}

/// Drops repeated and closing vertices; rejects non-finite coordinates, fewer than three
/// distinct vertices, zero area and self-intersection. Vertex and edge indices in errors are
/// those of the file.
fn clean_ring(raw: &[[f64; 2]], file: &str, what: &str) -> Result<Vec<[f64; 2]>, WorldError> {
    for (i, p) in raw.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            return Err(invalid(
                file,
                &format!("{what} vertex {i}"),
                format!("coordinate is not finite ({}, {})", p[0], p[1]),
            ));
        }
    }
    const SAME_M: f64 = 1e-9;
    let same =
        |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() <= SAME_M && (a[1] - b[1]).abs() <= SAME_M;
    let mut pts: Vec<[f64; 2]> = Vec::with_capacity(raw.len());
    let mut idx: Vec<usize> = Vec::with_capacity(raw.len());
    for (i, &p) in raw.iter().enumerate() {
        if pts.last().is_some_and(|&q| same(q, p)) {
            continue;
        }
        pts.push(p);
        idx.push(i);
    }
    while pts.len() > 1 && same(pts[0], *pts.last().expect("non-empty")) {
        pts.pop();
        idx.pop();
    }
    if pts.len() < 3 {
        return Err(invalid(
            file,
            what,
            format!(
                "has {} distinct vertices (of {} written); a ring needs at least 3",
                pts.len(),
                raw.len()
            ),
        ));
    }
    // Collinear: every vertex on the line from the first to the one farthest from it. (Not
    // a zero signed area: a symmetric bow-tie has that too, and is reported as crossing.)
    let far = pts
        .iter()
        .copied()
        .max_by(|a, b| {
            let d = |p: [f64; 2]| (p[0] - pts[0][0]).hypot(p[1] - pts[0][1]);
            d(*a).total_cmp(&d(*b))
        })
        .expect("at least 3 vertices");
    let span = (far[0] - pts[0][0]).hypot(far[1] - pts[0][1]);
    let off_line = |p: &[f64; 2]| {
        ((far[0] - pts[0][0]) * (p[1] - pts[0][1]) - (far[1] - pts[0][1]) * (p[0] - pts[0][0]))
            .abs()
    };
    if pts.iter().all(|p| off_line(p) <= 1e-9 * span * span) {
        return Err(invalid(
            file,
            what,
            format!(
                "has zero area: its vertices from vertex {} on are collinear",
                idx[0]
            ),
        ));
    }
    let n = pts.len();
    for i in 0..n {
        for j in (i + 1)..n {
            let adjacent = j == i + 1 || (i == 0 && j == n - 1);
            let (a0, a1) = (pts[i], pts[(i + 1) % n]);
            let (b0, b1) = (pts[j], pts[(j + 1) % n]);
            let Some(at) = segments_meet(a0, a1, b0, b1) else {
                continue;
            };
            if adjacent {
                // Neighbours share a vertex; anything more is a spike doubling back.
                let shared = if j == i + 1 { a1 } else { a0 };
                let (u, v) = if j == i + 1 { (a0, b1) } else { (a1, b0) };
                let (du, dv) = (
                    [u[0] - shared[0], u[1] - shared[1]],
                    [v[0] - shared[0], v[1] - shared[1]],
                );
                let crossz = du[0] * dv[1] - du[1] * dv[0];
                let dotp = du[0] * dv[0] + du[1] * dv[1];
                if !(crossz.abs() <= 1e-12 * (du[0].hypot(du[1]) * dv[0].hypot(dv[1]))
                    && dotp > 0.0)
                {
                    continue;
                }
            }
            let edge = |k: usize| format!("edge {}→{}", idx[k], idx[(k + 1) % n]);
            return Err(invalid(
                file,
                what,
                format!(
                    "is self-intersecting: {} meets {} at ({:.3}, {:.3})",
                    edge(i),
                    edge(j),
                    at[0],
                    at[1]
                ),
            ));
        }
    }
    Ok(pts)
}

fn finish(
    name: String,
    file: &str,
    obstacles: Vec<Obstacle>,
    floor: Option<Floor>,
) -> Result<World, WorldError> {
    if let Some(f) = &floor {
        f.check()
            .map_err(|problem| invalid(file, "floor", problem))?;
    }
    Ok(World {
        name,
        source: file.to_string(),
        obstacles,
        floor,
    })
}

/// One polygon of a GeoJSON file, in lon/lat.
struct GeoPolygon {
    rings: Vec<Vec<[f64; 2]>>,
    role: Option<Role>,
    location: String,
    height_m: Option<f64>,
    name: Option<String>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Boundary,
    Obstacle,
}

/// Parses and validates a GeoJSON world (RFC 7946, `[lon, lat]` on WGS84) held in `text`,
/// projected about `origin`. The forms of a GeoJSON workspace: a `Polygon` (first ring the
/// boundary, the others obstacles), a `MultiPolygon`, a `Feature` or a `FeatureCollection`;
/// features may carry `"role": "boundary" | "obstacle"`, and obstacle features `height_m`
/// and `name`; without any boundary role, the largest polygon not marked obstacle is the
/// boundary (ignored; its holes are obstacles). The collection's foreign members `name` and
/// `floor` (`{"kind": "flat", "depth_m": 20}`) are read.
pub fn from_geojson_str(
    text: &str,
    file: &str,
    default_name: &str,
    origin: GeoOrigin,
) -> Result<World, WorldError> {
    let parse_err = |message: String| WorldError::Parse {
        file: file.to_string(),
        message,
    };
    let gj: Json =
        serde_json::from_str(text).map_err(|e| parse_err(format!("not valid JSON: {e}")))?;
    let mut polys: Vec<GeoPolygon> = Vec::new();
    let mut name = default_name.to_string();
    let mut floor = None;
    let kind = gj.get("type").and_then(Json::as_str).unwrap_or("");
    match kind {
        "FeatureCollection" => {
            if let Some(n) = gj.get("name").and_then(Json::as_str) {
                name = n.to_string();
            }
            if let Some(f) = gj.get("floor") {
                floor = Some(
                    serde_json::from_value::<Floor>(f.clone())
                        .map_err(|e| parse_err(format!("floor: {e}")))?,
                );
            }
            let features = gj
                .get("features")
                .and_then(Json::as_array)
                .ok_or_else(|| parse_err("a FeatureCollection needs a `features` array".into()))?;
            for (k, f) in features.iter().enumerate() {
                feature(f, &format!("feature {k}"), file, &mut polys)?;
            }
        }
        "Feature" => feature(&gj, "feature 0", file, &mut polys)?,
        "Polygon" | "MultiPolygon" => {
            geometry(&gj, None, "geometry".into(), None, None, file, &mut polys)?
        }
        other => {
            return Err(parse_err(format!(
                "GeoJSON of type {other:?}: expected a FeatureCollection, Feature, Polygon or MultiPolygon"
            )));
        }
    }
    let plane = TangentPlane::new(origin);
    let project = |ring: &[[f64; 2]], what: &str| -> Result<Vec<[f64; 2]>, WorldError> {
        ring.iter()
            .enumerate()
            .map(|(i, p)| {
                let (lon, lat) = (p[0], p[1]);
                if !(lon.is_finite() && lat.is_finite() && lon.abs() <= 180.0 && lat.abs() <= 90.0) {
                    return Err(invalid(
                        file,
                        &format!("{what} vertex {i}"),
                        format!(
                            "[lon, lat] = [{lon}, {lat}] is not a valid WGS84 position \
                             (lon in [-180, 180], lat in [-90, 90], and GeoJSON puts longitude first)"
                        ),
                    ));
                }
                Ok(plane.to_local(lon, lat))
            })
            .collect()
    };
    // The boundary: the one marked so, else the largest polygon not marked an obstacle.
    let marked: Vec<usize> = (0..polys.len())
        .filter(|&i| polys[i].role == Some(Role::Boundary))
        .collect();
    let boundary = if marked.is_empty() {
        let mut best: Option<(usize, f64)> = None;
        for (i, p) in polys.iter().enumerate() {
            if p.role == Some(Role::Obstacle) {
                continue;
            }
            let Some(r) = p.rings.first() else { continue };
            let area = signed_area(&project(r, &format!("{}, ring 0", p.location))?).abs();
            if best.is_none_or(|(_, a)| area > a) {
                best = Some((i, area));
            }
        }
        best.map(|(i, _)| i).into_iter().collect()
    } else {
        marked
    };
    // Obstacles in the planner's order: the boundary's holes first, then the other polygons.
    let mut raws: Vec<(RawObstacle, String)> = Vec::new();
    for &b in &boundary {
        let p = &polys[b];
        for (r, ring) in p.rings.iter().enumerate().skip(1) {
            let loc = format!("{}, ring {r}", p.location);
            let k = raws.len();
            raws.push((
                RawObstacle {
                    ring: project(ring, &format!("obstacle {k} ({loc})"))?,
                    height_m: None,
                    name: None,
                },
                loc,
            ));
        }
    }
    for (i, p) in polys.iter().enumerate() {
        if boundary.contains(&i) {
            continue;
        }
        let Some(ring) = p.rings.first() else {
            continue;
        };
        let loc = format!("{}, ring 0", p.location);
        let k = raws.len();
        if p.rings.len() > 1 {
            tracing::warn!(
                "{file}: {}: {} hole(s) inside an obstacle are solid in the world: ignored",
                p.location,
                p.rings.len() - 1
            );
        }
        raws.push((
            RawObstacle {
                ring: project(ring, &format!("obstacle {k} ({loc})"))?,
                height_m: p.height_m,
                name: p.name.clone(),
            },
            loc,
        ));
    }
    let mut obstacles = Vec::with_capacity(raws.len());
    for (k, (raw, loc)) in raws.into_iter().enumerate() {
        obstacles.push(build_obstacle(k, raw, Some(&loc), file)?);
    }
    finish(name, file, obstacles, floor)
}

fn feature(f: &Json, loc: &str, file: &str, polys: &mut Vec<GeoPolygon>) -> Result<(), WorldError> {
    let props = f.get("properties").filter(|p| !p.is_null());
    let prop = |key: &str| props.and_then(|p| p.get(key)).filter(|v| !v.is_null());
    let role = match prop("role") {
        None => None,
        Some(Json::String(s)) if s == "boundary" => Some(Role::Boundary),
        Some(Json::String(s)) if s == "obstacle" => Some(Role::Obstacle),
        // What `planner` writes on its paths and tracks (LineStrings, ignored anyway).
        Some(Json::String(s)) if s == "path" || s == "track" => None,
        Some(other) => {
            return Err(invalid(
                file,
                loc,
                format!("property \"role\" is {other}; expected \"boundary\" or \"obstacle\""),
            ));
        }
    };
    let height_m = match prop("height_m") {
        None => None,
        Some(v) => Some(v.as_f64().ok_or_else(|| {
            invalid(
                file,
                loc,
                format!("property \"height_m\" is {v}; expected a number of metres"),
            )
        })?),
    };
    let name = match prop("name") {
        None => None,
        Some(v) => Some(
            v.as_str()
                .ok_or_else(|| {
                    invalid(
                        file,
                        loc,
                        format!("property \"name\" is {v}; expected a string"),
                    )
                })?
                .to_string(),
        ),
    };
    match f.get("geometry").filter(|g| !g.is_null()) {
        Some(g) => geometry(g, role, loc.to_string(), height_m, name, file, polys),
        None => {
            tracing::warn!("{file}: {loc} has no geometry: ignored");
            Ok(())
        }
    }
}

fn geometry(
    g: &Json,
    role: Option<Role>,
    location: String,
    height_m: Option<f64>,
    name: Option<String>,
    file: &str,
    polys: &mut Vec<GeoPolygon>,
) -> Result<(), WorldError> {
    let kind = g.get("type").and_then(Json::as_str).unwrap_or("");
    let coords = g.get("coordinates");
    let rings_of = |v: &Json, loc: &str| -> Result<Vec<Vec<[f64; 2]>>, WorldError> {
        let bad = || {
            invalid(
                file,
                loc,
                "Polygon coordinates must be an array of rings of [lon, lat]",
            )
        };
        v.as_array()
            .ok_or_else(bad)?
            .iter()
            .map(|r| {
                r.as_array()
                    .ok_or_else(bad)?
                    .iter()
                    .map(|p| {
                        let a = p.as_array().filter(|a| a.len() >= 2).ok_or_else(bad)?;
                        Ok([
                            a[0].as_f64().unwrap_or(f64::NAN),
                            a[1].as_f64().unwrap_or(f64::NAN),
                        ])
                    })
                    .collect()
            })
            .collect()
    };
    match (kind, coords) {
        ("Polygon", Some(c)) => polys.push(GeoPolygon {
            rings: rings_of(c, &location)?,
            role,
            location,
            height_m,
            name,
        }),
        ("MultiPolygon", Some(c)) => {
            let parts = c.as_array().ok_or_else(|| {
                invalid(
                    file,
                    &location,
                    "MultiPolygon coordinates must be an array of polygons",
                )
            })?;
            for (k, p) in parts.iter().enumerate() {
                let loc = format!("{location}, polygon {k}");
                polys.push(GeoPolygon {
                    rings: rings_of(p, &loc)?,
                    role,
                    location: loc,
                    height_m,
                    name: name.clone(),
                });
            }
        }
        (other, _) => {
            tracing::warn!("{file}: {location}: a {other} is not a polygon: ignored");
        }
    }
    Ok(())
}
