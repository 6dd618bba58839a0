//! Workspaces in GeoJSON (RFC 7946, `[lon, lat]` on WGS84), projected onto the tangent
//! plane about an origin.

use super::ring::note;
use super::validate::{RawRings, build};
use super::{
    DEFAULT_FOOTPRINT_M, LoadOptions, Loaded, Note, NoteKind, Ring, RingRef, WorkspaceError,
    project,
};
use crate::types::GeoOrigin;
use geo::{Area, Coord, LineString, Polygon};

/// One polygon of a GeoJSON file, in lon/lat, with where it came from.
pub(super) struct GeoPolygon {
    rings: Vec<Vec<[f64; 2]>>,
    role: Option<Role>,
    /// `feature 3` or `geometry`.
    location: String,
    footprint_m: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Role {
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
    if b.rings.first().and_then(|r| r.first()).is_none() {
        return Err(parse_err(format!(
            "{}: the boundary polygon has no vertices",
            b.location
        )));
    }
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
    let footprint = b.footprint_m.unwrap_or(DEFAULT_FOOTPRINT_M);
    let rings = lonlat.into_iter().map(|(r, id)| (r.clone(), id)).collect();
    from_lonlat_rings(&name, footprint, rings, file, opts, notes)
}

/// The `role` and `footprint_m` properties of a feature.
pub(super) fn feature_props(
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
        // Written by [`to_geojson`] on its LineStrings, which are ignored anyway.
        Some(serde_json::Value::String(s)) if s == "path" || s == "track" => None,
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

/// Validates rings in `[lon, lat]` degrees (the first is the boundary), projects them
/// about the origin (`opts.origin`, else the boundary's first vertex) and builds the
/// workspace: shared by GeoJSON and QGroundControl plans.
pub(super) fn from_lonlat_rings(
    name: &str,
    footprint: f64,
    lonlat: Vec<(Vec<[f64; 2]>, RingRef)>,
    file: &str,
    opts: &LoadOptions,
    notes: Vec<Note>,
) -> Result<Loaded, WorkspaceError> {
    let parse_err = |message: String| WorkspaceError::Parse {
        file: file.to_string(),
        message,
    };
    let Some(first) = lonlat.first().and_then(|(r, _)| r.first()).copied() else {
        return Err(parse_err("the boundary polygon has no vertices".into()));
    };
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
    tracing::info!(
        "{file}: projected about origin lat {:.7}, lon {:.7}",
        origin.lat_deg,
        origin.lon_deg
    );
    build(
        name,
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

/// The workspace, a planned path and optionally a flown track as one RFC 7946
/// FeatureCollection in `[lon, lat]` about `origin`, for GIS: the boundary (`"role":
/// "boundary"`, with `footprint_m`) and each obstacle (`"role": "obstacle"`) as polygons, so
/// the file loads back as the same workspace; the path (`"role": "path"`) and the track
/// (`"role": "track"`) as LineStrings, which the loader ignores with a note. Rings follow
/// RFC 7946's right-hand rule (exterior counter-clockwise on the map).
pub fn to_geojson(
    ws: &crate::types::WorkspaceGeometry,
    path: &[[f64; 2]],
    track: Option<&[[f64; 2]]>,
    origin: GeoOrigin,
) -> serde_json::Value {
    use serde_json::json;
    let tp = geodesy::TangentPlane::new(origin);
    let lonlat = |p: &[f64; 2]| {
        let (lon, lat) = tp.to_geodetic(p[0], p[1]);
        [lon, lat]
    };
    // Closed ring, counter-clockwise in (lon, lat) when `ccw_on_map`.
    let ring = |r: &[[f64; 2]], ccw_on_map: bool| {
        let mut v: Vec<[f64; 2]> = r.iter().map(lonlat).collect();
        if v.first() != v.last()
            && let Some(f) = v.first().copied()
        {
            v.push(f);
        }
        let area2: f64 = v
            .windows(2)
            .map(|w| w[0][0] * w[1][1] - w[1][0] * w[0][1])
            .sum();
        if (area2 > 0.0) != ccw_on_map {
            v.reverse();
        }
        v
    };
    let mut features = vec![json!({
        "type": "Feature",
        "properties": {"role": "boundary", "footprint_m": ws.footprint_m},
        "geometry": {"type": "Polygon", "coordinates": [ring(&ws.boundary, true)]},
    })];
    for o in &ws.obstacles {
        features.push(json!({
            "type": "Feature",
            "properties": {"role": "obstacle"},
            "geometry": {"type": "Polygon", "coordinates": [ring(o, true)]},
        }));
    }
    let line = |pts: &[[f64; 2]], role: &str| {
        json!({
            "type": "Feature",
            "properties": {"role": role},
            "geometry": {"type": "LineString", "coordinates": pts.iter().map(lonlat).collect::<Vec<_>>()},
        })
    };
    if path.len() >= 2 {
        features.push(line(path, "path"));
    }
    if let Some(t) = track.filter(|t| t.len() >= 2) {
        features.push(line(t, "track"));
    }
    json!({
        "type": "FeatureCollection",
        "name": ws.name,
        "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg},
        "features": features,
    })
}

/// The LineString of `role` (`"path"` or `"track"`) of a file written by [`to_geojson`],
/// as local metres about `origin`.
pub fn line_from_geojson(text: &str, role: &str, origin: GeoOrigin) -> Option<Vec<[f64; 2]>> {
    let v: serde_json::Value = serde_json::from_str(text).ok()?;
    let tp = geodesy::TangentPlane::new(origin);
    v.get("features")?.as_array()?.iter().find_map(|f| {
        if f.pointer("/properties/role")?.as_str()? != role {
            return None;
        }
        f.pointer("/geometry/coordinates")?
            .as_array()?
            .iter()
            .map(|c| Some(tp.to_local(c.get(0)?.as_f64()?, c.get(1)?.as_f64()?)))
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use crate::workspace::test_util::*;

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
        let gj: ::geojson::GeoJson = text.parse().unwrap();
        let ::geojson::GeoJson::FeatureCollection(fc) = gj else {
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

    #[test]
    fn written_geojson_reads_back_as_the_same_workspace_path_and_track() {
        use crate::workspace::geojson::{line_from_geojson, to_geojson};
        let origin = GeoOrigin {
            lat_deg: 33.81,
            lon_deg: -118.39,
        };
        let ws = crate::types::WorkspaceGeometry {
            name: "box".into(),
            footprint_m: 1.5,
            boundary: vec![
                [0.0, 0.0],
                [40.0, 0.0],
                [40.0, 30.0],
                [0.0, 30.0],
                [0.0, 0.0],
            ],
            obstacles: vec![vec![
                [10.0, 10.0],
                [10.0, 20.0],
                [20.0, 20.0],
                [20.0, 10.0],
                [10.0, 10.0],
            ]],
        };
        let path = [[0.75, 0.75], [39.25, 0.75], [39.25, 2.25]];
        let track = [[0.0, 0.0], [0.7, 0.8], [39.3, 0.7]];
        let text = serde_json::to_string(&to_geojson(&ws, &path, Some(&track), origin)).unwrap();
        let l = gj(
            &text,
            &LoadOptions {
                origin: Some(origin),
                ..Default::default()
            },
        )
        .unwrap();
        let back = &l.workspace;
        assert_eq!((back.name.as_str(), back.footprint_m), ("box", 1.5));
        assert_eq!(back.polygon.interiors().len(), 1);
        for p in ws.boundary.iter().chain(&ws.obstacles[0]) {
            let near = back
                .polygon
                .exterior()
                .0
                .iter()
                .chain(&back.polygon.interiors()[0].0)
                .any(|q| (q.x - p[0]).hypot(q.y - p[1]) < 1e-3);
            assert!(near, "{p:?}");
        }
        // The two LineStrings are noted as ignored, and come back to the millimetre.
        assert_eq!(
            l.notes
                .iter()
                .filter(|n| n.kind == NoteKind::Ignored)
                .count(),
            2
        );
        for (role, pts) in [("path", &path[..]), ("track", &track[..])] {
            let got = line_from_geojson(&text, role, origin).unwrap();
            assert_eq!(got.len(), pts.len());
            for (a, b) in got.iter().zip(pts) {
                assert!(
                    (a[0] - b[0]).hypot(a[1] - b[1]) < 1e-3,
                    "{role}: {a:?} vs {b:?}"
                );
            }
        }
        // RFC 7946: the exterior is counter-clockwise on the map.
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let ext = v["features"][0]["geometry"]["coordinates"][0]
            .as_array()
            .unwrap();
        let c: Vec<[f64; 2]> = ext
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap()])
            .collect();
        let area2: f64 = c
            .windows(2)
            .map(|w| w[0][0] * w[1][1] - w[1][0] * w[0][1])
            .sum();
        assert!(area2 > 0.0);
    }
}
