//! Cleaning and validation of rings: distinct vertices, finite, non-zero area, simple,
//! obstacles inside the boundary and disjoint; then what is left to cover once shrunk
//! (narrow regions, splits).

use super::clip::clipped_polygon;
use super::ring::*;
use super::{LoadOptions, Loaded, Note, NoteKind, Ring, RingRef, WorkspaceError};
use crate::freespace::FreeSpace;
use crate::types::{GeoOrigin, Workspace};
use geo::{Area, BooleanOps, Buffer, Centroid, Contains, MultiPolygon, Polygon};

/// Rings as read, before cleaning, with where each came from.
pub(super) struct RawRings {
    pub(super) boundary: (Vec<[f64; 2]>, Option<String>),
    pub(super) obstacles: Vec<(Vec<[f64; 2]>, Option<String>)>,
}

impl RawRings {
    pub(super) fn plain(boundary: Vec<[f64; 2]>, obstacles: Vec<Vec<[f64; 2]>>) -> Self {
        Self {
            boundary: (boundary, None),
            obstacles: obstacles.into_iter().map(|o| (o, None)).collect(),
        }
    }
}

/// Cleans and checks rings, assembles the workspace, and checks what is left to cover.
pub(super) fn build(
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
        boundary_open_water: false,
    };
    check_free_space(&workspace, file, &mut notes)?;
    Ok(Loaded { workspace, notes })
}

/// Strict mode: every obstacle strictly inside the boundary and disjoint from the others.
pub(super) fn check_obstacles(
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

/// Rejects a workspace with nothing left once shrunk; notes narrow regions and splits.
pub(super) fn check_free_space(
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

#[cfg(test)]
mod tests {
    use crate::workspace::test_util::*;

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
}
