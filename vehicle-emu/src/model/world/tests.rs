//! World tests: the file forms and their errors, and contact as a user sees it (the vehicle
//! driven at a wall stops at it and slides along it, lands on a low obstacle, passes over
//! it when high enough, never tunnels, touches the floor; one event per approach).

#![cfg(test)]

use super::*;
use crate::model::environment::EnvSample;
use crate::model::mixer::{AxisDemand, MixerParams, mix, output_to_pwm};
use crate::model::params::VehicleParams;
use crate::model::physics::{Model, VehicleState};
use geodesy::GeoOrigin;
use nalgebra::Vector3;
use std::path::Path;

fn toml_world(text: &str) -> World {
    from_toml_str(text, "w.toml", "w").unwrap_or_else(|e| panic!("{e}"))
}

fn toml_err(text: &str) -> String {
    match from_toml_str(text, "w.toml", "w") {
        Ok(w) => panic!("expected an error, got {w:?}"),
        Err(e) => e.to_string(),
    }
}

fn assert_has(msg: &str, parts: &[&str]) {
    for p in parts {
        assert!(msg.contains(p), "message {msg:?} lacks {p:?}");
    }
}

fn params(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../params")
        .join(rel)
}

const ORIGIN: GeoOrigin = GeoOrigin {
    lat_deg: 37.935,
    lon_deg: 23.641,
};

// ---------------------------------------------------------------------------------------
// Files

#[test]
fn a_workspace_file_is_a_world_file() {
    for ws in ["workspaces/bay.toml", "workspaces/fig8-left.toml"] {
        let w = load(&params(ws), ORIGIN).unwrap_or_else(|e| panic!("{e}"));
        assert!(w.floor.is_none());
        assert!(w.obstacles.iter().all(|o| o.height_m.is_none()), "{ws}");
    }
    let text = std::fs::read_to_string(params("workspaces/bay.toml")).unwrap();
    let w = toml_world(&text);
    let raw: toml::Value = toml::from_str(&text).unwrap();
    let n = raw
        .get("obstacles")
        .and_then(|o| o.as_array())
        .map_or(0, |a| a.len());
    assert_eq!(w.obstacles.len(), n, "every obstacle of bay.toml");
    assert!(n > 0, "bay.toml has obstacles");
}

#[test]
fn the_shipped_world_loads_with_its_heights_and_floor() {
    let w = load(&params("worlds/quay-ahead.toml"), ORIGIN).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(w.name, "quay-ahead");
    assert_eq!(w.obstacles.len(), 2);
    assert_eq!(w.obstacles[0].name.as_deref(), Some("quay"));
    assert_eq!(
        w.obstacles[0].height_m, None,
        "the quay reaches the surface"
    );
    assert_eq!(w.obstacles[1].height_m, Some(2.0));
    assert_eq!(w.floor, Some(Floor::Flat { depth_m: 15.0 }));
    let floor = w.floor_or(50.0);
    assert!(
        w.obstacle_at([0.0, 0.0, 2.0], &floor).is_none(),
        "home is in free water"
    );
    assert_eq!(
        w.obstacle_at([11.0, 0.0, 2.0], &floor).map(|o| o.index),
        Some(0)
    );
    assert!(
        w.obstacle_at([5.0, 7.0, 12.0], &floor).is_none(),
        "above the boulder"
    );
    assert_eq!(
        w.obstacle_at([5.0, 7.0, 14.0], &floor).map(|o| o.index),
        Some(1)
    );
}
#[test]
fn obstacles_with_heights_names_and_a_floor() {
    let w = toml_world(
        r#"
        name = "test bay"
        boundary = [[0, 0], [50, 0], [50, 50], [0, 50]]
        obstacles = [
          [[10, 10], [12, 10], [12, 12], [10, 12]],
          { ring = [[20, 20], [21, 20], [21, 21.5]], height_m = 1.5, name = "mooring block" },
          { ring = [[60, 60], [62, 60], [61, 63]] },
        ]
        [floor]
        kind = "flat"
        depth_m = 8.0
        "#,
    );
    assert_eq!(w.name, "test bay");
    assert_eq!(w.obstacles.len(), 3);
    assert_eq!(w.obstacles[0].height_m, None);
    assert_eq!(w.obstacles[1].height_m, Some(1.5));
    assert_eq!(w.obstacles[1].name.as_deref(), Some("mooring block"));
    assert_eq!(
        w.obstacles[2].index, 2,
        "outside the boundary is still water"
    );
    assert_eq!(w.floor, Some(Floor::Flat { depth_m: 8.0 }));
    let floor = w.floor_or(50.0);
    assert_eq!(World::top_z_m(&w.obstacles[1], &floor), Some(6.5));
    assert_eq!(World::top_z_m(&w.obstacles[0], &floor), None);
    // Rings come out counter-clockwise whatever the file's order.
    for o in &w.obstacles {
        assert!(geometry::signed_area(o.ring.points()) > 0.0);
    }
    // Overlapping obstacles are a world, not an error (a rock on a wreck).
    let w = toml_world("obstacles = [[[0,0],[4,0],[4,4],[0,4]], [[2,2],[6,2],[6,6],[2,6]]]");
    assert_eq!(w.obstacles.len(), 2);
}

#[test]
fn errors_name_the_file_the_obstacle_and_the_vertex() {
    let e = toml_err("obstacles = [[[0,0],[1,0],[1,1]], [[0,0],[1,0],[0,0]]]");
    assert_has(&e, &["w.toml", "obstacle 1", "2 distinct vertices"]);
    let e = toml_err("obstacles = [[[0,0],[1,0],[2,0]]]");
    assert_has(&e, &["w.toml", "obstacle 0", "zero area"]);
    let e = toml_err("obstacles = [[[0,0],[2,2],[2,0],[0,2]]]");
    assert_has(
        &e,
        &[
            "w.toml",
            "obstacle 0",
            "self-intersecting",
            "edge 0→1",
            "edge 2→3",
        ],
    );
    let e = toml_err("obstacles = [[[0,0],[1,0],[1,\"a\"]]]");
    assert_has(&e, &["w.toml", "obstacle 0 vertex 2", "[x, y]"]);
    let e = toml_err("obstacles = [{ ring = [[0,0],[1,0],[1,1]], heigth_m = 2 }]");
    assert_has(&e, &["w.toml", "obstacle 0", "unknown key `heigth_m`"]);
    let e = toml_err("obstacles = [{ ring = [[0,0],[1,0],[1,1]], height_m = -2 }]");
    assert_has(&e, &["w.toml", "obstacle 0", "height_m", "-2"]);
    let e = toml_err("obstacles = [{ height_m = 2 }]");
    assert_has(&e, &["w.toml", "obstacle 0", "missing `ring`"]);
    let e = toml_err("[floor]\nkind = \"flat\"\ndepth_m = -1\n");
    assert_has(&e, &["w.toml", "floor", "depth_m"]);
    let e = toml_err("[floor]\nkind = \"grid\"\n");
    assert_has(&e, &["w.toml", "grid"]);
    let e = toml_err("[floor]\nkind = \"flat\"\ndepth_m = 5\nslope = 1\n");
    assert_has(&e, &["w.toml", "slope"]);
    let e = toml_err("obstcles = []");
    assert_has(&e, &["w.toml", "obstcles"]);
    let e = from_toml_str("obstacles = [[[0,0],[1,0],[1,nan]]]", "w.toml", "w")
        .unwrap_err()
        .to_string();
    assert_has(&e, &["w.toml", "obstacle 0 vertex 2", "not finite"]);
    let missing = load(Path::new("/nonexistent/world.toml"), ORIGIN).unwrap_err();
    assert_has(
        &missing.to_string(),
        &["/nonexistent/world.toml", "cannot read"],
    );
}

fn square_lonlat(o: GeoOrigin, n0: f64, e0: f64, s: f64) -> String {
    let tp = geodesy::TangentPlane::new(o);
    let pts: Vec<String> = [
        [n0, e0],
        [n0 + s, e0],
        [n0 + s, e0 + s],
        [n0, e0 + s],
        [n0, e0],
    ]
    .iter()
    .map(|p| {
        let (lon, lat) = tp.to_geodetic(p[0], p[1]);
        format!("[{lon:.10}, {lat:.10}]")
    })
    .collect();
    format!("[[{}]]", pts.join(", "))
}

#[test]
fn geojson_worlds_project_about_the_emulators_origin() {
    let text = format!(
        r#"{{"type": "FeatureCollection", "name": "harbour", "floor": {{"kind": "flat", "depth_m": 12}},
        "features": [
          {{"type": "Feature", "properties": {{"role": "boundary"}}, "geometry": {{"type": "Polygon", "coordinates": {b}}}}},
          {{"type": "Feature", "properties": {{"role": "obstacle", "height_m": 2.5, "name": "wreck"}},
            "geometry": {{"type": "Polygon", "coordinates": {o}}}}},
          {{"type": "Feature", "properties": {{}}, "geometry": {{"type": "LineString", "coordinates": [[0,0],[1,1]]}}}}
        ]}}"#,
        b = square_lonlat(ORIGIN, -10.0, -10.0, 100.0),
        o = square_lonlat(ORIGIN, 20.0, 30.0, 4.0),
    );
    let w = from_geojson_str(&text, "h.geojson", "h", ORIGIN).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(w.name, "harbour");
    assert_eq!(w.floor, Some(Floor::Flat { depth_m: 12.0 }));
    assert_eq!(w.obstacles.len(), 1, "the boundary is not an obstacle");
    let o = &w.obstacles[0];
    assert_eq!(o.height_m, Some(2.5));
    assert_eq!(o.name.as_deref(), Some("wreck"));
    let c = o.ring.centroid();
    assert!(
        (c[0] - 22.0).abs() < 0.01 && (c[1] - 32.0).abs() < 0.01,
        "{c:?}"
    );
    // The shipped GeoJSON workspace loads as a world too.
    let h = load(&params("workspaces/harbour.geojson"), ORIGIN).unwrap_or_else(|e| panic!("{e}"));
    assert!(!h.obstacles.is_empty());
    // Bad positions are named.
    let bad = r#"{"type": "Feature", "properties": {"role": "obstacle"}, "geometry": {"type": "Polygon",
        "coordinates": [[[23.6, 37.9], [23.6, 137.9], [23.7, 37.9], [23.6, 37.9]]]}}"#;
    let e = from_geojson_str(bad, "b.geojson", "b", ORIGIN)
        .unwrap_err()
        .to_string();
    assert_has(
        &e,
        &[
            "b.geojson",
            "obstacle 0 (feature 0, ring 0) vertex 1",
            "WGS84",
        ],
    );
    let e = from_geojson_str("{\"type\": \"Point\"}", "p.geojson", "p", ORIGIN)
        .unwrap_err()
        .to_string();
    assert_has(&e, &["p.geojson", "Point"]);
}

// ---------------------------------------------------------------------------------------
// Contact

struct Run {
    model: Model,
    world: World,
    hull: Hull,
    floor: Floor,
    env: EnvSample,
    tracker: ContactTracker,
    s: VehicleState,
    t_s: f64,
    events: Vec<ContactEvent>,
    max_overlap_m: f64,
}

impl Run {
    /// A neutrally buoyant BlueROV2 (it neither rises nor sinks while driven level).
    fn new(world: World, start: VehicleState) -> Self {
        let mut p = VehicleParams::default();
        let rb = &mut p.rigid_body;
        rb.displaced_volume_m3 = rb.mass_kg / rb.water_density_kg_m3;
        let floor = world.floor_or(p.environment.floor_depth_m);
        let env = EnvSample {
            floor_depth_m: floor.depth_at_m(0.0, 0.0),
            ..EnvSample::still(50.0)
        };
        Run {
            model: Model::new(&p),
            hull: Hull::of_frame(
                p.rigid_body.length_m,
                p.rigid_body.width_m,
                p.rigid_body.height_m,
            ),
            world,
            floor,
            env,
            tracker: ContactTracker::default(),
            s: start,
            t_s: 0.0,
            events: Vec::new(),
            max_overlap_m: 0.0,
        }
    }

    /// Flies `demand` for `seconds` at the physics rate (or `dt`), constraint after each step.
    fn fly(&mut self, demand: AxisDemand, seconds: f64, dt: f64) {
        let pwm = mix(&demand, &MixerParams::default()).map(output_to_pwm);
        let n = (seconds / dt).round() as usize;
        for _ in 0..n {
            let before = self.s;
            self.s = self.model.step(&before, &pwm, &self.env, dt);
            let touches = self
                .world
                .constrain(&self.hull, &self.floor, 0.0, &before, &mut self.s);
            self.t_s += dt;
            let new = self.tracker.update(
                &self.world,
                &self.hull,
                &self.floor,
                0.0,
                &self.s,
                &touches,
                self.t_s,
            );
            self.events.extend(new);
            for o in &self.world.obstacles {
                let g = self.world.gap_m(
                    ContactWith::Obstacle(o.index),
                    &self.hull,
                    &self.floor,
                    0.0,
                    &self.s,
                );
                self.max_overlap_m = self.max_overlap_m.max(-g);
            }
        }
    }
}

fn forward(x: f64) -> AxisDemand {
    AxisDemand {
        forward: x,
        ..Default::default()
    }
}

/// A wall across the way north, 10 m ahead, through the surface.
fn wall_world() -> World {
    toml_world("obstacles = [[[10, -20], [12, -20], [12, 20], [10, 20]]]")
}

#[test]
fn driven_at_a_wall_at_full_speed_it_stops_at_its_surface() {
    let mut run = Run::new(
        wall_world(),
        VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0),
    );
    let dt = run.model.dt_s();
    run.fly(forward(1.0), 15.0, dt);
    let r = run.hull.radius_m;
    // Stopped one hull radius short of the wall, pinned there by its thrusters.
    let x = run.s.pos_ned_m.x;
    assert!(
        (x - (10.0 - r)).abs() < 1e-6,
        "x {x}, wall at 10, radius {r}"
    );
    assert!(run.s.vel_ned_mps().x.abs() < 1e-6, "no speed into the wall");
    assert!(
        run.max_overlap_m < 1e-9,
        "never inside: {}",
        run.max_overlap_m
    );
    // One contact, at full speed (about 1.5 m/s), reported as the simulator's.
    assert_eq!(run.tracker.count(), 1, "{:?}", run.events);
    let e = run.events[0];
    assert_eq!(e.with, ContactWith::Obstacle(0));
    assert!(e.speed_mps > 1.2, "hit at {} m/s", e.speed_mps);
    assert!((e.at_ned_m[0] - 10.0).abs() < 1e-6);
    let text = e.statustext();
    assert!(
        text.starts_with("SIM: contact with obstacle 0 at 10.0,"),
        "{text}"
    );
    assert!(text.len() <= 50);
    // Backing off and coming again is a second contact.
    run.fly(forward(-0.5), 3.0, dt);
    assert!(run.s.pos_ned_m.x < 10.0 - r - RELEASE_M);
    run.fly(forward(0.5), 10.0, dt);
    assert_eq!(run.tracker.count(), 2);
}

#[test]
fn it_slides_along_a_wall_it_meets_at_an_angle() {
    // Heading 30° east of north at a wall facing south: the northward part is stopped, the
    // eastward part goes on.
    let yaw = 30f64.to_radians();
    let mut run = Run::new(
        wall_world(),
        VehicleState::at_rest(Vector3::new(8.0, 0.0, 2.0), yaw),
    );
    let dt = run.model.dt_s();
    run.fly(forward(0.6), 20.0, dt);
    let r = run.hull.radius_m;
    assert!((run.s.pos_ned_m.x - (10.0 - r)).abs() < 1e-6);
    assert!(run.s.pos_ned_m.y > 3.0, "slid east: {}", run.s.pos_ned_m.y);
    assert!(run.s.vel_ned_mps().y > 0.1, "still moving along it");
    assert!(run.max_overlap_m < 1e-9);
    assert_eq!(run.tracker.count(), 1, "one contact for the whole slide");
}

#[test]
fn no_tunnelling_through_a_thin_post_even_at_a_coarse_step() {
    // A 2 cm post; 50 ms steps move the vehicle 7.5 cm at full speed, a 10 m/s push
    // half a metre: both are caught.
    let post = toml_world("obstacles = [[[5, -0.01], [5.02, -0.01], [5.02, 0.01], [5, 0.01]]]");
    for dt in [1.0 / 400.0, 0.05] {
        let mut run = Run::new(
            post.clone(),
            VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0),
        );
        run.fly(forward(1.0), 10.0, dt);
        assert!(
            run.s.pos_ned_m.x < 5.0,
            "dt {dt}: went through to {}",
            run.s.pos_ned_m.x
        );
        assert_eq!(run.tracker.count(), 1, "dt {dt}");
    }
    let mut before = VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0);
    before.vel_body[0] = 10.0;
    let mut after = before;
    after.pos_ned_m.x = 10.0;
    let rb = VehicleParams::default().rigid_body;
    let hull = Hull::of_frame(rb.length_m, rb.width_m, rb.height_m);
    let floor = post.floor_or(50.0);
    let touches = post.constrain(&hull, &floor, 0.0, &before, &mut after);
    assert_eq!(touches.len(), 1);
    assert!(
        after.pos_ned_m.x < 5.0 - hull.radius_m + 1e-9,
        "{}",
        after.pos_ned_m.x
    );
    assert!(after.vel_ned_mps().x.abs() < 1e-9);
}

#[test]
fn a_low_obstacle_is_passed_over_or_landed_on() {
    // A 1 m block on a 10 m floor: its top at 9 m.
    let block = toml_world(
        "obstacles = [{ ring = [[5, -2], [7, -2], [7, 2], [5, 2]], height_m = 1.0 }]\n\
         [floor]\nkind = \"flat\"\ndepth_m = 10.0\n",
    );
    // At 2 m depth it passes over: no contact.
    let mut run = Run::new(
        block.clone(),
        VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0),
    );
    let dt = run.model.dt_s();
    run.fly(forward(0.5), 25.0, dt);
    assert!(run.s.pos_ned_m.x > 8.0, "went on past it");
    assert_eq!(run.tracker.count(), 0, "{:?}", run.events);
    // At 9.5 m (hull from 9.37 to 9.63) it is stopped at its side.
    let mut run = Run::new(
        block.clone(),
        VehicleState::at_rest(Vector3::new(0.0, 0.0, 9.5), 0.0),
    );
    run.fly(forward(0.5), 25.0, dt);
    assert!(run.s.pos_ned_m.x < 5.0 - run.hull.radius_m + 1e-6);
    assert_eq!(run.tracker.events()[0].with, ContactWith::Obstacle(0));
    // Descending onto it from above, it lands on the top and stays there.
    let mut run = Run::new(
        block,
        VehicleState::at_rest(Vector3::new(6.0, 0.0, 8.0), 0.0),
    );
    let down = AxisDemand {
        throttle: -0.5,
        ..Default::default()
    };
    run.fly(down, 10.0, dt);
    let bottom = run.s.pos_ned_m.z + 0.5 * run.hull.height_m;
    assert!(
        (bottom - 9.0).abs() < 1e-6,
        "resting on the top at 9 m: {bottom}"
    );
    assert!(
        (run.s.pos_ned_m.x - 6.0).abs() < 0.05,
        "not pushed sideways"
    );
    assert_eq!(run.tracker.count(), 1);
}

#[test]
fn floor_contact_is_counted_once_per_landing() {
    let w = toml_world("[floor]\nkind = \"flat\"\ndepth_m = 4.0\n");
    let mut run = Run::new(w, VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.0));
    let dt = run.model.dt_s();
    let down = AxisDemand {
        throttle: -0.6,
        ..Default::default()
    };
    run.fly(down, 15.0, dt);
    let bottom = run.s.pos_ned_m.z + 0.5 * run.hull.height_m;
    assert!((bottom - 4.0).abs() < 1e-9, "on the floor: {bottom}");
    assert_eq!(run.tracker.count(), 1);
    assert_eq!(run.events[0].with, ContactWith::Floor);
    assert!(run.events[0].speed_mps > 0.1);
    let text = run.events[0].statustext();
    assert!(
        text.starts_with("SIM: contact with floor at ") && text.ends_with(",4.0 m"),
        "{text}"
    );
    // Up and down again: a second landing.
    let up = AxisDemand {
        throttle: 0.6,
        ..Default::default()
    };
    run.fly(up, 3.0, dt);
    run.fly(down, 10.0, dt);
    assert_eq!(run.tracker.count(), 2);
}

#[test]
fn an_empty_world_changes_nothing() {
    let mut with = Run::new(
        World::empty(None),
        VehicleState::at_rest(Vector3::new(0.0, 0.0, 2.0), 0.3),
    );
    let model = with.model.clone();
    let pwm = mix(&forward(0.7), &MixerParams::default()).map(output_to_pwm);
    let mut s = with.s;
    for _ in 0..2000 {
        s = model.step(&s, &pwm, &with.env, model.dt_s());
    }
    with.fly(forward(0.7), 2000.0 * model.dt_s(), model.dt_s());
    assert_eq!(with.s, s);
    assert_eq!(with.tracker.count(), 0);
}

#[test]
fn statustext_fits_far_from_the_origin() {
    let e = ContactEvent {
        time_s: 1.0,
        with: ContactWith::Obstacle(123),
        at_ned_m: [-12345.6, -23456.7, 49.9],
        speed_mps: 1.0,
    };
    let t = e.statustext();
    assert!(t.len() <= 50, "{t}");
    assert!(t.starts_with("SIM: contact with obstacle 123"), "{t}");
}
