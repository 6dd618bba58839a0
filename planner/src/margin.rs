//! A boundary margin: the survey planned past an open-water boundary.
//!
//! A vehicle on dead reckoning flies its plan displaced as a whole (a compass bias turns
//! the track about the start; a DVL scale error stretches it): the strip along the
//! boundary that the displaced survey leaves is lost whatever the side overlap. Survey
//! planners extend their lines past the area where its edge is open water
//! (QGroundControl's survey "turnaround distance" runs each line on past the polygon;
//! hydrographic planners extend lines and add an outer line). Here the outer boundary is
//! grown outward by `margin_m` — the Minkowski sum of the area bounded by the exterior
//! ring with a disc of that radius (round joins) — and every stage (free space,
//! decomposition, sweeps, edge passes, transitions, GTSP) runs on the grown area.
//! Obstacles are unchanged and stay holes. Coverage is still measured against the
//! original area.
//!
//! Why a disc: if the plan's swath covers the area A grown by m, then for any
//! displacement d with |d| ≤ m the displaced original area A − d lies inside it, so the
//! true swath (the planned one moved by d) covers A. The disc is the smallest set with
//! that property: a mitred corner would add path and buy nothing more.
//!
//! Water the growth encloses (two arms of a U-shaped boundary closer than 2m) is
//! left out as a hole: it is outside the original area and farther than the margin
//! from it, so it need not be swept.

use crate::types::Workspace;
use geo::algorithm::buffer::{BufferStyle, LineJoin};
use geo::{Area, Buffer, Contains, Intersects, Polygon, Validation};

/// Why a boundary could not be grown.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MarginError {
    #[error("boundary_margin_m must be a non-negative number of metres, got {0}")]
    BadMargin(f64),
    #[error(
        "workspace {name}: the boundary grown by boundary_margin_m = {margin_m} m is not a \
         single valid polygon ({detail})"
    )]
    InvalidGrowth {
        name: String,
        margin_m: f64,
        detail: String,
    },
    #[error(
        "workspace {name}: obstacle {obstacle} is not inside the boundary grown by \
         boundary_margin_m = {margin_m} m"
    )]
    ObstacleOutside {
        name: String,
        obstacle: usize,
        margin_m: f64,
    },
}

/// Join angle of the arcs at convex corners, rad: geo's default (≈ 11.5°), whose chords
/// fall short of the true disc by margin·(1 − cos(0.1)) = 0.5 % of the margin.
const JOIN_ANGLE_RAD: f64 = 0.2;

/// True when `margin_m` applies to `ws`: a positive margin and an open-water boundary.
pub fn applies(ws: &Workspace, margin_m: f64) -> bool {
    margin_m > 0.0 && ws.boundary_open_water
}

/// `ws` with its outer boundary grown outward by `margin_m` (obstacles unchanged); `ws`
/// itself when the margin is 0. Does not look at [`Workspace::boundary_open_water`]:
/// callers decide with [`applies`].
///
/// # Units
/// `margin_m` in metres, ≥ 0.
///
/// # Examples
/// ```
/// use geo::{Area, LineString, Polygon};
/// use planner::types::Workspace;
/// let ws = Workspace {
///     name: "square".into(),
///     footprint_m: 1.0,
///     polygon: Polygon::new(
///         LineString::from(vec![(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]),
///         vec![],
///     ),
///     origin: None,
///     source: String::new(),
///     boundary_open_water: true,
/// };
/// let grown = planner::margin::grow_boundary(&ws, 1.0).unwrap();
/// // 10 × 10 + four 10 × 1 strips + four quarter discs of radius 1.
/// assert!((grown.polygon.unsigned_area() - (100.0 + 40.0 + std::f64::consts::PI)).abs() < 0.05);
/// ```
pub fn grow_boundary(ws: &Workspace, margin_m: f64) -> Result<Workspace, MarginError> {
    if !(margin_m.is_finite() && margin_m >= 0.0) {
        return Err(MarginError::BadMargin(margin_m));
    }
    if margin_m == 0.0 {
        return Ok(ws.clone());
    }
    let invalid = |detail: String| MarginError::InvalidGrowth {
        name: ws.name.clone(),
        margin_m,
        detail,
    };
    let outer = Polygon::new(ws.polygon.exterior().clone(), vec![]);
    let style = BufferStyle::new(margin_m).line_join(LineJoin::Round(JOIN_ANGLE_RAD));
    let grown = outer.buffer_with_style(style);
    // Growing a connected area outward keeps it connected: one polygon (its holes are
    // water the growth enclosed).
    let Some(g) = grown
        .0
        .iter()
        .max_by(|a, b| a.unsigned_area().total_cmp(&b.unsigned_area()))
    else {
        return Err(invalid("the buffer is empty".into()));
    };
    if grown.0.len() > 1 {
        return Err(invalid(format!("{} separate pieces", grown.0.len())));
    }
    let obstacles = ws.polygon.interiors();
    for (k, o) in obstacles.iter().enumerate() {
        let op = Polygon::new(o.clone(), vec![]);
        let inside = Polygon::new(g.exterior().clone(), vec![]).contains(&op)
            && !g
                .interiors()
                .iter()
                .any(|h| Polygon::new(h.clone(), vec![]).intersects(&op));
        if !inside {
            return Err(MarginError::ObstacleOutside {
                name: ws.name.clone(),
                obstacle: k,
                margin_m,
            });
        }
    }
    let mut holes = g.interiors().to_vec();
    holes.extend(obstacles.iter().cloned());
    let mut polygon = Polygon::new(g.exterior().clone(), holes);
    use geo::orient::{Direction, Orient};
    polygon = polygon.orient(Direction::Default);
    if let Err(e) = polygon.check_validation() {
        return Err(invalid(e.to_string()));
    }
    Ok(Workspace {
        name: ws.name.clone(),
        polygon,
        ..ws.clone()
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::decompose::checks::seed_workspace;
    use geo::{Coord, Distance, Euclidean, LineString};

    fn square(open: bool) -> Workspace {
        Workspace {
            name: "square".into(),
            footprint_m: 1.0,
            polygon: Polygon::new(
                LineString::from(vec![(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)]),
                vec![LineString::from(vec![
                    (8.0, 8.0),
                    (8.0, 12.0),
                    (12.0, 12.0),
                    (12.0, 8.0),
                ])],
            ),
            origin: None,
            source: String::new(),
            boundary_open_water: open,
        }
    }

    #[test]
    fn grows_the_boundary_only_and_keeps_the_obstacles() {
        let ws = square(true);
        let g = grow_boundary(&ws, 2.0).unwrap();
        // Outer 20 × 20 + 4 · 20 · 2 + π·2², minus the unchanged 4 × 4 obstacle.
        let expected = 400.0 + 160.0 + std::f64::consts::PI * 4.0 - 16.0;
        assert!(
            (g.polygon.unsigned_area() - expected).abs() < 0.2,
            "{}",
            g.polygon.unsigned_area()
        );
        assert_eq!(g.polygon.interiors(), ws.polygon.interiors());
        // Every grown vertex lies about 2 m from the original exterior (arc chords a
        // little inside), none outside.
        let ext = ws.polygon.exterior();
        for c in g.polygon.exterior().coords() {
            let d = Euclidean.distance(&geo::Point::from(*c), ext);
            assert!((1.98..=2.0 + 1e-6).contains(&d), "vertex {c:?} at {d} m");
        }
        assert!(g.polygon.contains(&ws.polygon));
    }

    #[test]
    fn zero_margin_and_walls_change_nothing() {
        let ws = square(true);
        assert_eq!(grow_boundary(&ws, 0.0).unwrap().polygon, ws.polygon);
        assert!(!applies(&square(false), 2.0));
        assert!(!applies(&ws, 0.0));
        assert!(applies(&ws, 0.5));
        assert_eq!(
            grow_boundary(&ws, -1.0).unwrap_err(),
            MarginError::BadMargin(-1.0)
        );
        assert!(grow_boundary(&ws, f64::NAN).is_err());
    }

    #[test]
    fn water_the_growth_encloses_stays_out() {
        // A C: a 12 m bay reached through a 2 m channel. A 1.5 m margin closes the
        // channel; the bay's water farther than 1.5 m from the C is enclosed, left out
        // as a hole. A margin of 0.5 m leaves the channel open: no hole.
        let c = Workspace {
            polygon: Polygon::new(
                LineString::from(vec![
                    (0.0, 0.0),
                    (20.0, 0.0),
                    (20.0, 20.0),
                    (0.0, 20.0),
                    (0.0, 11.0),
                    (4.0, 11.0),
                    (4.0, 16.0),
                    (16.0, 16.0),
                    (16.0, 4.0),
                    (4.0, 4.0),
                    (4.0, 9.0),
                    (0.0, 9.0),
                ]),
                vec![],
            ),
            ..square(true)
        };
        let g = grow_boundary(&c, 0.5).unwrap();
        assert!(g.polygon.contains(&c.polygon));
        assert_eq!(g.polygon.interiors().len(), 0);
        let g = grow_boundary(&c, 1.5).unwrap();
        assert!(g.polygon.contains(&c.polygon));
        assert_eq!(
            g.polygon.interiors().len(),
            1,
            "the bay's middle is enclosed"
        );
        assert!(!g.polygon.contains(&Coord { x: 10.0, y: 10.0 }));
        assert!(g.polygon.contains(&Coord { x: 5.0, y: 10.0 }));
    }

    #[test]
    fn seed_workspaces_grow_valid() {
        for name in ["fig8-left", "fig8-right", "fig5"] {
            let mut ws = seed_workspace(name);
            ws.boundary_open_water = true;
            for m in [0.5, 2.2, 4.4] {
                let g = grow_boundary(&ws, m).unwrap();
                assert!(g.polygon.is_valid(), "{name} at {m} m");
                assert!(g.polygon.contains(&ws.polygon), "{name} at {m} m");
                assert_eq!(g.polygon.interiors().len(), ws.polygon.interiors().len());
            }
        }
    }

    /// The plan over `name`, open water, with `margin_m`.
    fn plan_with(name: &str, margin_m: f64) -> (Workspace, crate::types::Plan) {
        let mut ws = seed_workspace(name);
        ws.boundary_open_water = true;
        let opts = crate::pipeline::PlanOptions {
            boundary_margin_m: margin_m,
            transitions: crate::transition::TransitionKind::Visibility,
            ..Default::default()
        };
        let plan = crate::pipeline::plan(&ws, &opts).unwrap();
        (ws, plan)
    }

    #[test]
    fn the_path_stays_in_the_grown_water_and_out_of_every_obstacle() {
        let (ws, plan) = plan_with("fig8-right", 1.5);
        assert!(!ws.polygon.interiors().is_empty());
        assert_eq!(plan.boundary_margin_m, 1.5);
        // plan.json keeps the original area; the grown boundary is beside it.
        assert_eq!(
            plan.workspace.boundary,
            crate::types::polygon_serde::ring_to_vec(ws.polygon.exterior())
        );
        let grown =
            crate::types::polygon_serde::vec_to_ring(plan.planned_boundary.as_ref().unwrap());
        let water = Polygon::new(grown, ws.polygon.interiors().to_vec());
        let tolerant = water.buffer(1e-3);
        let mut outside_original = 0;
        for w in plan.path.windows(2) {
            let (a, b) = (
                Coord {
                    x: w[0][0],
                    y: w[0][1],
                },
                Coord {
                    x: w[1][0],
                    y: w[1][1],
                },
            );
            let seg = geo::Line::new(a, b);
            assert!(
                tolerant.contains(&seg),
                "segment {a:?} → {b:?} leaves the grown water"
            );
            for (k, o) in ws.polygon.interiors().iter().enumerate() {
                let op = Polygon::new(o.clone(), vec![]);
                // The grown obstacles' arcs are chords: up to 0.5 % of the clearance inside.
                let d = Euclidean.distance(&seg, &op);
                assert!(
                    d >= ws.footprint_m / 2.0 - 0.01,
                    "segment {a:?} → {b:?} {d} m from obstacle {k}"
                );
            }
            outside_original += usize::from(!ws.polygon.contains(&seg));
        }
        assert!(outside_original > 0, "the margin is used");
        assert_eq!(plan.transitions_leaving_water, 0);
        assert_eq!(plan.transitions_leaving_free_water, 0);
    }

    #[test]
    fn a_displaced_survey_covers_more_of_the_original_area_with_the_margin() {
        let margin_m = 1.5;
        for name in ["fig8-left", "fig8-right"] {
            let (ws, bare) = plan_with(name, 0.0);
            let (_, grown) = plan_with(name, margin_m);
            // Coverage is of the original area, and the margin loses none of it.
            assert!(grown.planned_coverage >= bare.planned_coverage - 0.002);
            let r = ws.footprint_m / 2.0;
            let displaced = |p: &crate::types::Plan, d: [f64; 2]| {
                let pts: Vec<Coord<f64>> = p
                    .path
                    .iter()
                    .map(|q| Coord {
                        x: q[0] + d[0],
                        y: q[1] + d[1],
                    })
                    .collect();
                crate::coverage::coverage(&ws.polygon, &pts, r).coverage
            };
            for k in 0..8 {
                let th = k as f64 * std::f64::consts::FRAC_PI_4 + 0.3;
                let d_m = 0.9 * margin_m;
                let d = [d_m * th.cos(), d_m * th.sin()];
                let (without, with) = (displaced(&bare, d), displaced(&grown, d));
                assert!(
                    with > without + 0.01,
                    "{name}, displaced by {d:?}: {with} with the margin, {without} without"
                );
                // Without obstacles the margin recovers all of it; beside obstacles the
                // displaced track still loses what it moves onto them (no margin helps).
                assert!(
                    name != "fig8-left" || with >= bare.planned_coverage - 0.01,
                    "{name}, displaced by {d:?}: {with} with the margin against {} planned",
                    bare.planned_coverage
                );
            }
        }
    }

    #[test]
    fn a_wall_is_not_grown_and_says_so() {
        let mut ws = seed_workspace("fig8-left");
        ws.boundary_open_water = false;
        let opts = crate::pipeline::PlanOptions {
            boundary_margin_m: 1.5,
            transitions: crate::transition::TransitionKind::Visibility,
            ..Default::default()
        };
        let plan = crate::pipeline::plan(&ws, &opts).unwrap();
        assert_eq!(plan.boundary_margin_m, 0.0);
        assert!(plan.planned_boundary.is_none());
        assert!(
            plan.notes.iter().any(|n| n.contains("is a wall")),
            "{:?}",
            plan.notes
        );
        let bad = crate::pipeline::PlanOptions {
            boundary_margin_m: -1.0,
            ..Default::default()
        };
        let e = crate::pipeline::plan(&ws, &bad).unwrap_err().to_string();
        assert!(e.contains("boundary_margin_m"), "{e}");
    }
}
