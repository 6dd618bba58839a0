//! Missions on a map: a QGroundControl plan uploaded to the emulator with the mission
//! protocol and downloaded back; a lon/lat workspace flown against the emulator with its
//! EKF origin elsewhere in the world, placed through the vehicle's GPS_GLOBAL_ORIGIN.

mod common;

use common::{ChildGuard, bin, free_udp_port};
use companion::link::upload::{
    UploadOptions, compare, differences, download, items_from_plan, upload, upload_when_ready,
};
use companion::link::{Endpoint, Link, LinkConfig};
use geo::{Contains, Distance, Euclidean};
use geodesy::{GeoOrigin, TangentPlane};
use std::process::{Command, Stdio};
use std::time::Duration;

const ORIGIN: GeoOrigin = GeoOrigin {
    lat_deg: 33.81,
    lon_deg: -118.39,
};

#[test]
fn a_plan_uploaded_to_the_emulator_downloads_as_the_same_items() {
    // A 20 × 12 m lawnmower as the planner writes it, about the emulator's origin.
    let path: Vec<[f64; 2]> = (0..12)
        .flat_map(|i| {
            let y = 0.5 + i as f64;
            let (a, b) = if i % 2 == 0 { (0.5, 19.5) } else { (19.5, 0.5) };
            [[a, y], [b, y]]
        })
        .collect();
    let o = planner::workspace::qgc::QgcPlanOptions {
        origin: ORIGIN,
        depth_m: 3.0,
        speed_mps: 0.5,
        acceptance_radius_m: 0.5,
    };
    let boundary = [[0.0, 0.0], [20.0, 0.0], [20.0, 12.0], [0.0, 12.0]];
    let plan = planner::workspace::qgc::plan_to_qgc(&path, [0.0, 0.0], &boundary, &[], &o);
    let text = serde_json::to_string(&plan).unwrap();
    let wps = planner::workspace::qgc::plan_waypoints(&text, "t.plan").unwrap();
    let home = planner::workspace::qgc::planned_home(&text).unwrap();
    let items = items_from_plan(home, &wps).unwrap();
    assert_eq!(items.len(), 25);

    let rt = tokio::runtime::Runtime::new().unwrap();
    rt.block_on(async {
        let mut cfg = vehicle_emu::server::EmuConfig {
            endpoints: vec!["udpin:127.0.0.1:0".parse().unwrap()],
            ..Default::default()
        };
        cfg.sim.origin_lat_deg = ORIGIN.lat_deg;
        cfg.sim.origin_lon_deg = ORIGIN.lon_deg;
        cfg.speedup = 5.0;
        let emu = tokio::task::spawn_blocking(move || vehicle_emu::server::spawn(cfg))
            .await
            .unwrap()
            .unwrap();
        let mut link = Link::open(
            Endpoint::udpout(emu.local_addrs[0]),
            LinkConfig::default(),
            None,
        )
        .await
        .unwrap();
        link.wait_vehicle(Duration::from_secs(10)).await.unwrap();
        let opts = UploadOptions::default();
        // Right after the first heartbeat the emulator answers NO_SPACE, as ArduSub does while
        // its mission storage is not up; the upload is asked again until it is accepted.
        let mut retries = 0;
        upload_when_ready(&mut link, &items, &opts, |_| retries += 1)
            .await
            .unwrap();
        assert!(retries >= 1, "NO_SPACE at boot");
        let back = download(&mut link, &opts).await.unwrap();
        // As ArduSub keeps them: no acceptance radius, the non-INT frame; said in one line.
        assert!(back[1..].iter().all(|i| i.param2 == 0.0
            && i.frame
                == mavlink::dialects::ardupilotmega::MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT));
        let line = compare(&items, &back).ignored_line().unwrap();
        assert!(
            line.contains("param2 (acceptance radius) on 24 items"),
            "{line}"
        );
        assert_eq!(back.len(), items.len());
        assert!(
            differences(&items, &back).is_empty(),
            "{:?}",
            differences(&items, &back)
        );
        // Item 0 comes back as the vehicle's home: its EKF origin.
        assert_eq!((back[0].x, back[0].y), ORIGIN.to_e7());
        // Waypoints at −3 m relative altitude, in lon/lat within 1e-7° of the plan.
        let tp = TangentPlane::new(ORIGIN);
        for (it, p) in back[1..].iter().zip(&path) {
            assert_eq!(it.z, -3.0);
            let [n, e] = tp.to_local(it.y as f64 / 1e7, it.x as f64 / 1e7);
            assert!((n - p[0]).hypot(e - p[1]) < 0.02, "{n} {e} vs {p:?}");
        }
        // Uploading again replaces the mission (a shorter one).
        upload(&mut link, &items[..5], &opts).await.unwrap();
        assert_eq!(download(&mut link, &opts).await.unwrap().len(), 5);
        drop(link);
        tokio::task::spawn_blocking(move || emu.stop())
            .await
            .unwrap()
            .unwrap();
    });
}

/// A small box drawn in lon/lat about 33.81 N, 118.39 W: local (−1, −1) … (9, 5) m.
fn drawn_polygon() -> Vec<[f64; 2]> {
    let tp = TangentPlane::new(ORIGIN);
    [
        [-1.0, -1.0],
        [9.0, -1.0],
        [9.0, 5.0],
        [-1.0, 5.0],
        [-1.0, -1.0],
    ]
    .iter()
    .map(|p| {
        let (lon, lat) = tp.to_geodetic(p[0], p[1]);
        [lon, lat]
    })
    .collect()
}

#[test]
fn a_lonlat_mission_flies_inside_the_drawn_polygon_about_the_vehicles_origin() {
    let dir = tempfile::tempdir().unwrap();
    let ring = drawn_polygon();
    let gj = serde_json::json!({"type": "Polygon", "coordinates": [ring]});
    let ws = dir.path().join("drawn.geojson");
    std::fs::write(&ws, gj.to_string()).unwrap();
    let port = free_udp_port();
    let _emu = ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args([
                "--out",
                &format!("udpout:127.0.0.1:{port}"),
                "--speedup",
                "10",
            ])
            .args(["--origin", "33.81,-118.39"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start vehicle-emu"),
    );
    let out = dir.path().join("run");
    let status = Command::new(bin("companion"))
        .arg("mission")
        .arg(&ws)
        .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
        .arg("--out")
        .arg(&out)
        .args(["--quiet", "--max-time", "600"])
        .status()
        .unwrap();
    assert_eq!(status.code(), Some(0), "companion mission failed");
    // The plan was placed about the vehicle's origin, not the polygon's first vertex.
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("plan.json")).unwrap()).unwrap();
    assert_eq!(plan["origin"]["lat_deg"], 33.81);
    assert_eq!(plan["origin"]["lon_deg"], -118.39);
    // report.json carries where on the Earth it flew: the origin and the track's extent,
    // inside the drawn polygon's.
    let rep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(rep["lonlat"]["origin_lat_deg"], 33.81);
    let bbox: Vec<f64> = rep["lonlat"]["track_bbox"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let (lo_lon, hi_lon) = ring
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[0]), b.max(p[0])));
    let (lo_lat, hi_lat) = ring
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), p| (a.min(p[1]), b.max(p[1])));
    assert!(
        bbox[0] >= lo_lon && bbox[2] <= hi_lon && bbox[1] >= lo_lat && bbox[3] <= hi_lat,
        "{bbox:?}"
    );
    let svg = std::fs::read_to_string(out.join("report.svg")).unwrap();
    assert!(
        svg.contains("origin 33.8100000, -118.3900000"),
        "report.svg names the origin"
    );
    // The plan and the flown track as GeoJSON, in lon/lat about the vehicle's origin.
    let gj = std::fs::read_to_string(out.join("track.geojson")).unwrap();
    let track = planner::workspace::line_from_geojson(&gj, "track", ORIGIN).unwrap();
    assert!(track.len() > 100);
    assert!(planner::workspace::line_from_geojson(&gj, "path", ORIGIN).is_some());
    // The flown track (local NED from control.csv) taken to lon/lat about the vehicle's
    // origin lies inside the drawn lon/lat polygon.
    let drawn = geo::Polygon::new(
        geo::LineString::from(ring.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>()),
        vec![],
    );
    let tp = TangentPlane::new(ORIGIN);
    let csv = std::fs::read_to_string(out.join("control.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (ix, iy) = (
        header.iter().position(|h| *h == "x_m").unwrap(),
        header.iter().position(|h| *h == "y_m").unwrap(),
    );
    let (mut inside, mut total, mut worst_out_m) = (0, 0, 0.0_f64);
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let (x, y): (f64, f64) = (f[ix].parse().unwrap(), f[iy].parse().unwrap());
        let (lon, lat) = tp.to_geodetic(x, y);
        total += 1;
        if drawn.contains(&geo::Point::new(lon, lat)) {
            inside += 1;
        } else {
            // Distance outside, in metres, measured in the local plane.
            let local = geo::Polygon::new(
                geo::LineString::from(
                    ring.iter()
                        .map(|p| {
                            let q = tp.to_local(p[0], p[1]);
                            (q[0], q[1])
                        })
                        .collect::<Vec<_>>(),
                ),
                vec![],
            );
            worst_out_m =
                worst_out_m.max(Euclidean.distance(&geo::Point::new(x, y), local.exterior()));
        }
    }
    println!(
        "track: {inside} of {total} samples inside the drawn polygon, worst {worst_out_m:.3} m outside"
    );
    assert!(total > 100, "{total} control steps");
    assert!(
        inside as f64 >= 0.99 * total as f64,
        "{inside} of {total} samples inside"
    );
    assert!(
        worst_out_m < 0.25,
        "a sample {worst_out_m} m outside the drawn polygon"
    );
}

#[test]
fn a_lonlat_mission_is_refused_when_the_vehicle_has_no_origin() {
    // The emulator has no origin before its position estimate (41 s of vehicle time);
    // give up after 2 s of wall time at 1x.
    let dir = tempfile::tempdir().unwrap();
    let gj = serde_json::json!({"type": "Polygon", "coordinates": [drawn_polygon()]});
    let ws = dir.path().join("drawn.geojson");
    std::fs::write(&ws, gj.to_string()).unwrap();
    let port = free_udp_port();
    let _emu = ChildGuard(
        Command::new(bin("vehicle-emu"))
            .args(["--out", &format!("udpout:127.0.0.1:{port}")])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("start vehicle-emu"),
    );
    let out = Command::new(bin("companion"))
        .arg("mission")
        .arg(&ws)
        .args(["--connect", &format!("udpin:127.0.0.1:{port}")])
        .args(["--position-timeout", "3", "--quiet"])
        .arg("--out")
        .arg(dir.path().join("run"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no EKF origin (GPS_GLOBAL_ORIGIN)"), "{err}");
}

#[test]
fn the_emulator_reports_positions_on_the_shared_tangent_plane() {
    let cfg = vehicle_emu::sim::SimConfig {
        origin_lat_deg: ORIGIN.lat_deg,
        origin_lon_deg: ORIGIN.lon_deg,
        ..Default::default()
    };
    let sim = vehicle_emu::sim::Sim::new(cfg, Default::default());
    let tp = TangentPlane::new(ORIGIN);
    for (n, e) in [
        (3000.0, 0.0),
        (0.0, 3000.0),
        (-2121.3, 2121.3),
        (12.5, -7.25),
    ] {
        let (lat_e7, lon_e7) =
            vehicle_emu::protocol::streams::ned_to_latlon_e7(&sim.telemetry(), n, e);
        let [n2, e2] = tp.to_local(lon_e7 as f64 / 1e7, lat_e7 as f64 / 1e7);
        // Within MAVLink's 10⁻⁷° (1.1 cm in latitude, 0.9 cm in longitude here).
        assert!(
            (n2 - n).abs() < 0.006 && (e2 - e).abs() < 0.005,
            "({n}, {e}) → ({n2}, {e2})"
        );
    }
}
