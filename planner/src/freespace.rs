//! Free space for the vehicle's centre: the workspace shrunk by half a footprint
//! (boundary buffered inwards, obstacles grown), as in the paper's Algorithm 1.
//!
//! Sweeps and transitions must lie in it; coverage is measured against the unshrunk
//! free water ([`FreeSpace::water`]).

use crate::types::{Point, Workspace};
use geo::{Buffer, Contains, Coord, Intersects, Line, MultiPolygon, Polygon};

/// The workspace's free water and the region the vehicle's centre may occupy.
#[derive(Debug, Clone)]
pub struct FreeSpace {
    /// Free water: the workspace polygon (boundary minus obstacles), unshrunk.
    pub water: Polygon<f64>,
    /// Where the vehicle's centre may be: `water` shrunk by `clearance_m`.
    pub region: MultiPolygon<f64>,
    /// `region` grown by [`TOLERANCE_M`], for robust containment tests of paths that
    /// run exactly along the region's boundary.
    tolerant: MultiPolygon<f64>,
    /// Half the footprint, metres.
    pub clearance_m: f64,
}

/// Slack of containment tests, metres: paths may touch the shrunk boundary within this.
pub const TOLERANCE_M: f64 = 1e-3;

impl FreeSpace {
    /// Shrinks the workspace by half its footprint.
    pub fn new(ws: &Workspace) -> Self {
        Self::with_clearance(&ws.polygon, ws.footprint_m / 2.0)
    }

    /// Shrinks `water` by `clearance_m`: the exact erosion by a disc of that radius (round
    /// joins), i.e. where a circular footprint's centre fits.
    pub fn with_clearance(water: &Polygon<f64>, clearance_m: f64) -> Self {
        let region = if clearance_m > 0.0 {
            water.buffer(-clearance_m)
        } else {
            MultiPolygon(vec![water.clone()])
        };
        let tolerant = region.buffer(TOLERANCE_M);
        Self {
            water: water.clone(),
            region,
            tolerant,
            clearance_m,
        }
    }

    /// The region grown by [`TOLERANCE_M`]: what the containment tests accept (for a
    /// fast index of the same set, `transition::region::RegionIndex`).
    pub fn tolerant_region(&self) -> &MultiPolygon<f64> {
        &self.tolerant
    }

    /// True when nothing is left to cover once shrunk.
    pub fn is_empty(&self) -> bool {
        self.region.0.is_empty()
    }

    /// True when `p` is in the region (within [`TOLERANCE_M`]).
    pub fn contains_point(&self, p: Point) -> bool {
        self.tolerant.contains(&geo::Point::from(p))
            || self.tolerant.intersects(&geo::Point::from(p))
    }

    /// True when the whole segment `a`–`b` lies in the region (within [`TOLERANCE_M`]).
    pub fn contains_segment(&self, a: Point, b: Point) -> bool {
        if a == b {
            return self.contains_point(a);
        }
        let line = Line::new(a, b);
        self.tolerant.0.iter().any(|p| p.contains(&line))
    }

    /// True when every segment of the polyline lies in the region.
    pub fn contains_path(&self, path: &[Coord<f64>]) -> bool {
        match path {
            [] => true,
            [p] => self.contains_point(*p),
            _ => path.windows(2).all(|w| self.contains_segment(w[0], w[1])),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use geo::{Area, LineString};

    /// 10 × 10 m with a 2 × 2 m hole in the middle (shared with the region tests).
    pub(crate) fn square_with_hole() -> Polygon<f64> {
        Polygon::new(
            LineString::from(vec![(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)]),
            vec![LineString::from(vec![
                (4.0, 4.0),
                (4.0, 6.0),
                (6.0, 6.0),
                (6.0, 4.0),
            ])],
        )
    }

    #[test]
    fn shrinks_boundary_and_grows_obstacles() {
        let fs = FreeSpace::with_clearance(&square_with_hole(), 1.0);
        // 8x8 outer minus the 4x4 grown hole (rounded corners: 2x2 + 4·2·1 + π).
        let expected = 64.0 - (4.0 + 8.0 + std::f64::consts::PI);
        assert!((fs.region.unsigned_area() - expected).abs() < 0.05);
        assert!(fs.contains_point(Coord { x: 1.0, y: 1.0 }));
        assert!(!fs.contains_point(Coord { x: 0.5, y: 5.0 }));
        assert!(!fs.contains_point(Coord { x: 3.5, y: 5.0 }));
        // A segment along the shrunk boundary is inside (tolerance), one through the hole is not.
        assert!(fs.contains_segment(Coord { x: 1.0, y: 1.0 }, Coord { x: 9.0, y: 1.0 }));
        assert!(!fs.contains_segment(Coord { x: 2.0, y: 5.0 }, Coord { x: 8.0, y: 5.0 }));
    }

    #[test]
    fn nothing_left_when_narrower_than_footprint() {
        let thin = Polygon::new(
            LineString::from(vec![(0.0, 0.0), (10.0, 0.0), (10.0, 0.8), (0.0, 0.8)]),
            vec![],
        );
        assert!(FreeSpace::with_clearance(&thin, 0.5).is_empty());
    }
}
