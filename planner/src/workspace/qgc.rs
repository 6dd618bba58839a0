//! QGroundControl `.plan` files (JSON, `"fileType": "Plan"`): read as a workspace, and our
//! plan written as one.
//!
//! Format as QGroundControl reads and writes it (`src/MissionManager/PlanMasterController`,
//! `MissionController`, `SimpleMissionItem`, `SurveyComplexItem`, `GeoFenceController`,
//! `QGCFencePolygon`, `JsonHelper`): coordinates are `[lat, lon]` (latitude first, unlike
//! GeoJSON), with altitude as a third element for mission items; a NaN is written `null`.
//!
//! # Reading
//! The boundary is the polygon of the first survey (`"type": "ComplexItem"`,
//! `"complexItemType": "survey"`, key `"polygon"`), else the geofence's one inclusion polygon
//! (`geoFence.polygons[k].inclusion = true`); exclusion polygons are obstacles. The rings
//! are then checked and projected exactly as GeoJSON is, and errors name the ring as
//! `boundary (mission item 2, survey polygon)` or `obstacle 0 (geoFence polygon 1)`.
//!
//! # Writing
//! The path as simple `MAV_CMD_NAV_WAYPOINT` items in `MAV_FRAME_GLOBAL_RELATIVE_ALT` at
//! altitude −depth: ArduSub's mission altitude is relative to home, which is at the
//! surface, so a waypoint below the surface has a negative altitude. The workspace goes
//! into the geofence (boundary inclusion, obstacles exclusion), so the file also reads back
//! as the same workspace.

use super::geojson::from_lonlat_rings;
use super::{
    DEFAULT_FOOTPRINT_M, LoadOptions, Loaded, Note, NoteKind, Ring, RingRef, WorkspaceError,
};
use crate::types::GeoOrigin;
use serde_json::{Value, json};

/// MAV_CMD_NAV_WAYPOINT.
pub const MAV_CMD_NAV_WAYPOINT: u16 = 16;
/// MAV_FRAME_GLOBAL_RELATIVE_ALT: altitude relative to home (ArduSub: the surface).
pub const MAV_FRAME_GLOBAL_RELATIVE_ALT: u8 = 3;
/// MAV_AUTOPILOT_ARDUPILOTMEGA, the plan's `firmwareType`.
pub const MAV_AUTOPILOT_ARDUPILOTMEGA: u8 = 3;
/// MAV_TYPE_SUBMARINE, the plan's `vehicleType`.
pub const MAV_TYPE_SUBMARINE: u8 = 12;

/// Parses and validates a QGroundControl plan held in `text` as a workspace; `file` names
/// it in errors and `default_name` names the workspace.
pub fn load_plan_str(
    text: &str,
    file: &str,
    default_name: &str,
    opts: &LoadOptions,
) -> Result<Loaded, WorkspaceError> {
    let parse_err = |message: String| WorkspaceError::Parse {
        file: file.to_string(),
        message,
    };
    let v: Value = serde_json::from_str(text)
        .map_err(|e| parse_err(format!("not a valid QGroundControl plan (JSON): {e}")))?;
    match v.get("fileType").and_then(Value::as_str) {
        Some("Plan") => {}
        Some(other) => {
            return Err(parse_err(format!(
                "not a QGroundControl plan: fileType is {other:?}, expected \"Plan\""
            )));
        }
        None => {
            return Err(parse_err(
                "not a QGroundControl plan: no \"fileType\"".into(),
            ));
        }
    }
    let mut notes = Vec::new();
    let ring_of = |poly: &Value, what: &str| -> Result<Vec<[f64; 2]>, WorkspaceError> {
        let pts = poly
            .as_array()
            .ok_or_else(|| parse_err(format!("{what}: \"polygon\" is not an array")))?;
        pts.iter()
            .enumerate()
            .map(|(k, p)| {
                let lat = p.get(0).and_then(coord);
                let lon = p.get(1).and_then(coord);
                match (lat, lon) {
                    // [lat, lon] in the file; [lon, lat] for the shared checks.
                    (Some(lat), Some(lon)) => Ok([lon, lat]),
                    _ => Err(parse_err(format!(
                        "{what}: vertex {k} is {p}, expected [lat, lon] in degrees"
                    ))),
                }
            })
            .collect()
    };

    let mut boundary: Option<(Vec<[f64; 2]>, String)> = None;
    let items = v
        .pointer("/mission/items")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    for (k, item) in items.iter().enumerate() {
        let is_survey = item.get("type").and_then(Value::as_str) == Some("ComplexItem")
            && item.get("complexItemType").and_then(Value::as_str) == Some("survey");
        if !is_survey {
            continue;
        }
        let what = format!("mission item {k}, survey polygon");
        let poly = item
            .get("polygon")
            .ok_or_else(|| parse_err(format!("mission item {k}: a survey without \"polygon\"")))?;
        if boundary.is_some() {
            note_ignored(
                &mut notes,
                format!("{file}: {what}: a second survey: ignored"),
            );
        } else {
            boundary = Some((ring_of(poly, &what)?, what));
        }
    }
    let mut obstacles: Vec<(Vec<[f64; 2]>, String)> = Vec::new();
    let fences = v
        .pointer("/geoFence/polygons")
        .and_then(Value::as_array)
        .cloned()
        .unwrap_or_default();
    let mut inclusions = Vec::new();
    for (k, f) in fences.iter().enumerate() {
        let inclusion = f
            .get("inclusion")
            .and_then(Value::as_bool)
            .ok_or_else(|| parse_err(format!("geoFence polygon {k}: no boolean \"inclusion\"")))?;
        let what = format!("geoFence polygon {k}");
        let ring = ring_of(f.get("polygon").unwrap_or(&Value::Null), &what)?;
        if inclusion {
            inclusions.push((ring, what));
        } else {
            obstacles.push((ring, what));
        }
    }
    if let Some(circles) = v.pointer("/geoFence/circles").and_then(Value::as_array)
        && !circles.is_empty()
    {
        note_ignored(
            &mut notes,
            format!(
                "{file}: {} geofence circle(s) are not polygons: ignored",
                circles.len()
            ),
        );
    }
    let boundary = match (boundary, inclusions.len()) {
        (Some(b), n) => {
            if n > 0 {
                note_ignored(
                    &mut notes,
                    format!(
                        "{file}: the survey polygon is the boundary; {n} geofence inclusion polygon(s) ignored"
                    ),
                );
            }
            b
        }
        (None, 1) => inclusions.pop().expect("one"),
        (None, 0) => {
            return Err(parse_err(
                "no survey polygon and no geofence inclusion polygon: nothing to use as the boundary"
                    .into(),
            ));
        }
        (None, n) => {
            return Err(parse_err(format!(
                "{n} geofence inclusion polygons ({}) and no survey; a workspace has exactly one boundary",
                inclusions
                    .iter()
                    .map(|(_, w)| w.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )));
        }
    };
    let mut rings = vec![(
        boundary.0,
        RingRef {
            ring: Ring::Boundary,
            location: Some(boundary.1),
        },
    )];
    for (k, (r, what)) in obstacles.into_iter().enumerate() {
        rings.push((
            r,
            RingRef {
                ring: Ring::Obstacle(k),
                location: Some(what),
            },
        ));
    }
    // QGC rings are not closed; the shared cleaning accepts either.
    from_lonlat_rings(default_name, DEFAULT_FOOTPRINT_M, rings, file, opts, notes)
}

fn coord(v: &Value) -> Option<f64> {
    v.as_f64()
}

fn note_ignored(notes: &mut Vec<Note>, message: String) {
    tracing::warn!("{message}");
    notes.push(Note {
        kind: NoteKind::Ignored,
        message,
        at: None,
    });
}

/// What [`plan_to_qgc`] needs beyond the path.
#[derive(Debug, Clone)]
pub struct QgcPlanOptions {
    /// Local frame origin of the path and workspace.
    pub origin: GeoOrigin,
    /// Survey depth, metres below the surface (written as altitude −depth).
    pub depth_m: f64,
    /// `cruiseSpeed` / `hoverSpeed` of the plan, m/s.
    pub speed_mps: f64,
    /// Waypoint acceptance radius (param 2), metres.
    pub acceptance_radius_m: f64,
}

/// A QGroundControl plan of simple waypoints along `path` (local metres, x north, y east),
/// with the workspace rings (`boundary`, `obstacles`, local metres) as its geofence and
/// `home` (local metres) as planned home at the surface.
pub fn plan_to_qgc(
    path: &[[f64; 2]],
    home: [f64; 2],
    boundary: &[[f64; 2]],
    obstacles: &[Vec<[f64; 2]>],
    o: &QgcPlanOptions,
) -> Value {
    let tp = geodesy::TangentPlane::new(o.origin);
    let latlon = |p: [f64; 2]| {
        let (lon, lat) = tp.to_geodetic(p[0], p[1]);
        [lat, lon]
    };
    let alt = -o.depth_m;
    let mut items = Vec::new();
    let mut last: Option<[f64; 2]> = None;
    for &p in path {
        if last.is_some_and(|q| (q[0] - p[0]).hypot(q[1] - p[1]) < 1e-3) {
            continue;
        }
        last = Some(p);
        let [lat, lon] = latlon(p);
        items.push(json!({
            "type": "SimpleItem",
            "autoContinue": true,
            "command": MAV_CMD_NAV_WAYPOINT,
            "doJumpId": items.len() + 1,
            "frame": MAV_FRAME_GLOBAL_RELATIVE_ALT,
            // hold s, acceptance radius m, pass radius m, yaw (NaN = unchanged), lat, lon, alt.
            "params": [0.0, o.acceptance_radius_m, 0.0, Value::Null, lat, lon, alt],
            "Altitude": alt,
            "AltitudeMode": 1,
            "AMSLAltAboveTerrain": Value::Null,
        }));
    }
    let ring = |r: &[[f64; 2]]| -> Vec<[f64; 2]> {
        // QGC's polygons are open rings.
        let mut v: Vec<[f64; 2]> = r.iter().map(|p| latlon(*p)).collect();
        if v.len() > 1 && v.first() == v.last() {
            v.pop();
        }
        v
    };
    let mut polygons = vec![json!({"inclusion": true, "polygon": ring(boundary), "version": 1})];
    polygons.extend(
        obstacles
            .iter()
            .map(|r| json!({"inclusion": false, "polygon": ring(r), "version": 1})),
    );
    let [hlat, hlon] = latlon(home);
    json!({
        "fileType": "Plan",
        "version": 1,
        "groundStation": "subsweep",
        "mission": {
            "version": 2,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "vehicleType": MAV_TYPE_SUBMARINE,
            "globalPlanAltitudeMode": 1,
            "cruiseSpeed": o.speed_mps,
            "hoverSpeed": o.speed_mps,
            "plannedHomePosition": [hlat, hlon, 0.0],
            "items": items,
        },
        "geoFence": {"version": 2, "circles": [], "polygons": polygons},
        "rallyPoints": {"version": 2, "points": []},
    })
}

/// One waypoint of a plan file: (lat, lon, alt) as written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanWaypoint {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
    pub command: u16,
    pub frame: u8,
    /// Param 1: hold time at the waypoint, s.
    pub hold_s: f64,
    /// Param 2: acceptance radius, m.
    pub acceptance_radius_m: f64,
}

/// The plan's `plannedHomePosition` (lat, lon degrees), if it has one.
pub fn planned_home(text: &str) -> Option<(f64, f64)> {
    let v: Value = serde_json::from_str(text).ok()?;
    let h = v.pointer("/mission/plannedHomePosition")?;
    Some((h.get(0)?.as_f64()?, h.get(1)?.as_f64()?))
}

/// The simple items of a plan (what `companion upload` sends), in order; complex items
/// are refused (QGC expands them into simple items only when it uploads them itself).
pub fn plan_waypoints(text: &str, file: &str) -> Result<Vec<PlanWaypoint>, WorkspaceError> {
    let parse_err = |message: String| WorkspaceError::Parse {
        file: file.to_string(),
        message,
    };
    let v: Value = serde_json::from_str(text)
        .map_err(|e| parse_err(format!("not a valid QGroundControl plan (JSON): {e}")))?;
    if v.get("fileType").and_then(Value::as_str) != Some("Plan") {
        return Err(parse_err(
            "not a QGroundControl plan (fileType is not \"Plan\")".into(),
        ));
    }
    let items = v
        .pointer("/mission/items")
        .and_then(Value::as_array)
        .ok_or_else(|| parse_err("no mission.items".into()))?;
    items
        .iter()
        .enumerate()
        .map(|(k, it)| {
            if it.get("type").and_then(Value::as_str) != Some("SimpleItem") {
                return Err(parse_err(format!(
                    "mission item {k} is not a SimpleItem (write the plan with `planner plan --qgc`, or let QGroundControl upload it)"
                )));
            }
            let params = it.get("params").and_then(Value::as_array);
            let p = |i: usize| params.and_then(|a| a.get(i)).and_then(Value::as_f64);
            match (p(4), p(5), p(6)) {
                (Some(lat_deg), Some(lon_deg), Some(alt_m)) => Ok(PlanWaypoint {
                    lat_deg,
                    lon_deg,
                    alt_m,
                    command: it.get("command").and_then(Value::as_u64).unwrap_or(0) as u16,
                    frame: it.get("frame").and_then(Value::as_u64).unwrap_or(0) as u8,
                    hold_s: p(0).unwrap_or(0.0),
                    acceptance_radius_m: p(1).unwrap_or(0.0),
                }),
                _ => Err(parse_err(format!("mission item {k}: params 5–7 are not lat, lon, alt"))),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use crate::workspace::qgc::*;
    use crate::workspace::test_util::*;

    const SURVEY: &str = r#"{
      "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
      "mission": {"version": 2, "firmwareType": 3, "vehicleType": 12, "cruiseSpeed": 1, "hoverSpeed": 1,
        "plannedHomePosition": [33.81, -118.39, 0],
        "items": [
          {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": true, "doJumpId": 1,
           "params": [0, 0, 0, null, 33.81, -118.39, -2]},
          {"type": "ComplexItem", "complexItemType": "survey", "version": 5,
           "polygon": [[33.8100, -118.3900], [33.8100, -118.3895], [33.8104, -118.3895], [33.8104, -118.3900]]}
        ]},
      "geoFence": {"version": 2, "circles": [], "polygons": [
        {"inclusion": false, "version": 1, "polygon": [[33.81015, -118.38985], [33.81015, -118.38975], [33.81025, -118.38975], [33.81025, -118.38985]]}
      ]},
      "rallyPoints": {"version": 2, "points": []}
    }"#;

    #[test]
    fn survey_polygon_is_the_boundary_and_exclusions_are_obstacles() {
        let l = load_plan_str(SURVEY, "s.plan", "s", &LoadOptions::default()).unwrap();
        let ws = &l.workspace;
        assert_eq!(ws.polygon.interiors().len(), 1);
        assert_eq!(
            ws.origin.map(|o| (o.lat_deg, o.lon_deg)),
            Some((33.81, -118.39))
        );
        // 0.0004° of latitude ≈ 44.4 m, 0.0005° of longitude at 33.8° ≈ 46.3 m, minus the hole.
        let area = geo::Area::unsigned_area(&ws.polygon);
        assert!(
            (area - (44.37 * 46.29 - 11.09 * 9.26)).abs() < 5.0,
            "{area}"
        );
    }

    #[test]
    fn errors_name_the_plan_item_or_fence_polygon() {
        let opts = LoadOptions::default();
        let bow = SURVEY.replace(
            "[[33.8100, -118.3900], [33.8100, -118.3895], [33.8104, -118.3895], [33.8104, -118.3900]]",
            "[[33.8100, -118.3900], [33.8104, -118.3895], [33.8100, -118.3895], [33.8104, -118.3900]]",
        );
        assert_has(
            &load_plan_str(&bow, "s.plan", "s", &opts)
                .unwrap_err()
                .to_string(),
            &[
                "s.plan",
                "boundary (mission item 1, survey polygon) is self-intersecting",
            ],
        );
        let outside = SURVEY.replace(
            "[33.81015, -118.38985], [33.81015",
            "[35.81015, -118.38985], [33.81015",
        );
        assert_has(
            &load_plan_str(&outside, "s.plan", "s", &opts)
                .unwrap_err()
                .to_string(),
            &["s.plan", "obstacle 0 (geoFence polygon 0)"],
        );
        let swapped = SURVEY.replace("[33.8104, -118.3900]]", "[-118.3900, 33.8104]]");
        assert_has(
            &load_plan_str(&swapped, "s.plan", "s", &opts)
                .unwrap_err()
                .to_string(),
            &[
                "s.plan",
                "boundary (mission item 1, survey polygon) vertex 3",
                "not a valid WGS84 position",
            ],
        );
        assert_has(
            &load_plan_str(r#"{"fileType": "Mission"}"#, "s.plan", "s", &opts)
                .unwrap_err()
                .to_string(),
            &["s.plan", "fileType is \"Mission\""],
        );
        let no_boundary = r#"{"fileType": "Plan", "version": 1, "mission": {"items": []}, "geoFence": {"polygons": []}}"#;
        assert_has(
            &load_plan_str(no_boundary, "s.plan", "s", &opts)
                .unwrap_err()
                .to_string(),
            &["s.plan", "nothing to use as the boundary"],
        );
    }

    #[test]
    fn written_plan_reads_back_as_the_same_workspace_and_waypoints() {
        let origin = GeoOrigin {
            lat_deg: 33.81,
            lon_deg: -118.39,
        };
        let boundary = [[0.0, 0.0], [40.0, 0.0], [40.0, 30.0], [0.0, 30.0]];
        let hole = vec![[10.0, 10.0], [10.0, 20.0], [20.0, 20.0], [20.0, 10.0]];
        let path = [[0.5, 0.5], [39.5, 0.5], [39.5, 1.5], [0.5, 1.5], [0.5, 1.5]];
        let o = QgcPlanOptions {
            origin,
            depth_m: 3.0,
            speed_mps: 0.5,
            acceptance_radius_m: 0.5,
        };
        let v = plan_to_qgc(
            &path,
            [0.0, 0.0],
            &boundary,
            std::slice::from_ref(&hole),
            &o,
        );
        let text = serde_json::to_string_pretty(&v).unwrap();
        // Read back as a workspace about the same origin: the same rings to a millimetre.
        let opts = LoadOptions {
            origin: Some(origin),
            ..Default::default()
        };
        let ws = load_plan_str(&text, "w.plan", "w", &opts)
            .unwrap()
            .workspace;
        let ext: Vec<_> = ws.polygon.exterior().0.clone();
        for p in &boundary {
            assert!(
                ext.iter().any(|q| (q.x - p[0]).hypot(q.y - p[1]) < 1e-3),
                "{p:?} in {ext:?}"
            );
        }
        assert_eq!(ws.polygon.interiors().len(), 1);
        // Waypoints: the path (repeat dropped), at altitude −3 m, relative frame.
        let wps = plan_waypoints(&text, "w.plan").unwrap();
        assert_eq!(wps.len(), 4);
        let tp = geodesy::TangentPlane::new(origin);
        for (w, p) in wps.iter().zip(&path) {
            assert_eq!((w.command, w.frame, w.alt_m), (16, 3, -3.0));
            let [n, e] = tp.to_local(w.lon_deg, w.lat_deg);
            assert!((n - p[0]).hypot(e - p[1]) < 1e-3);
        }
        assert_eq!(v["mission"]["vehicleType"], 12);
        assert_eq!(
            v["mission"]["items"][0]["params"][3],
            serde_json::Value::Null
        );
    }
}
