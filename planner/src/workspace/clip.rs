//! `--clip-obstacles`: obstacles cut back to the boundary, overlapping ones merged, outside
//! ones dropped, and water cut off from the rest dropped; each change a [`Note`].

use super::ring::{CleanRing, at_of, note, rings_meet};
use super::{At, Note, NoteKind};
use geo::{Area, BooleanOps, Centroid, Contains, LineString, MultiPolygon, Polygon};

/// `clip_obstacles` mode: free water = boundary − ⋃ obstacles, keeping the largest piece.
/// Notes say which obstacles were cut back, merged or dropped, and what water was lost.
pub(super) fn clipped_polygon(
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

/// Exterior counter-clockwise, holes clockwise, no closing-vertex duplicates beyond geo's own.
pub(super) fn orient_polygon(p: &Polygon<f64>) -> Polygon<f64> {
    use geo::orient::{Direction, Orient};
    p.orient(Direction::Default)
}

#[cfg(test)]
mod tests {
    use crate::workspace::test_util::*;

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
}
