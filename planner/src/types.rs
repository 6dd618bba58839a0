//! Plain data types of the planner, with no logic beyond trivial accessors.
//! Coordinates are metres in a local frame: by default the vehicle's local NED
//! frame (x north, y east), the frame of LOCAL_POSITION_NED.

use geo::{Coord, Polygon};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A point in the workspace frame, metres (x north, y east).
pub type Point = Coord<f64>;

/// Geodetic origin of the local frame, used when the workspace came in lon/lat: the one
/// [`geodesy`] type shared with the emulator and the companion.
pub use geodesy::GeoOrigin;

/// A validated workspace: exterior boundary with obstacle holes, normalised
/// (exterior counter-clockwise in (x, y), holes clockwise, closed rings, no repeated vertices).
#[derive(Debug, Clone)]
pub struct Workspace {
    pub name: String,
    /// Sensor footprint diameter, metres: sweeps are this far apart.
    pub footprint_m: f64,
    /// Exterior = boundary ring, interiors = obstacles.
    pub polygon: Polygon<f64>,
    /// Set when the workspace was projected from GeoJSON lon/lat.
    pub origin: Option<GeoOrigin>,
    /// Where it came from (file path), for error messages and reports.
    pub source: String,
    /// The outer boundary is open water (the survey area's edge is a line drawn on the
    /// chart, not a quay or a shore): `[planner] boundary_margin_m` may plan past it
    /// ([`crate::margin`]). False (the default of every input form): the boundary is a
    /// wall and the plan stays inside it.
    pub boundary_open_water: bool,
}

/// One cell of a decomposition, swept in its own best direction.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Cell {
    /// Cell polygon (may have holes).
    #[serde(with = "polygon_serde")]
    pub polygon: Polygon<f64>,
    /// Sweep direction (direction of travel along the sweeps), radians, measured in the
    /// (x, y) plane from the x axis towards the y axis; in [0, π).
    pub sweep_dir_rad: f64,
    /// Generalized width of the cell at `sweep_dir_rad`, metres: its minimum, except for
    /// a cell swept in the direction with the fewest sweeps instead (`best-direction`).
    pub min_width_m: f64,
}

/// One straight sweep segment R_k; the planner may traverse it either way.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Sweep {
    pub a: Point,
    pub b: Point,
    /// Index of the cell it covers.
    pub cell: usize,
}

impl Sweep {
    pub fn length_m(&self) -> f64 {
        ((self.b.x - self.a.x).powi(2) + (self.b.y - self.a.y).powi(2)).sqrt()
    }
    /// Start and end point when traversed in `dir` (Forward = a→b).
    pub fn endpoints(&self, dir: SweepDir) -> (Point, Point) {
        match dir {
            SweepDir::Forward => (self.a, self.b),
            SweepDir::Reverse => (self.b, self.a),
        }
    }
}

/// One of the two traversal directions of a sweep (the two nodes of its GTSP cluster).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum SweepDir {
    Forward,
    Reverse,
}

/// A decomposition of a workspace into cells and the sweeps that fill them.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Decomposition {
    pub cells: Vec<Cell>,
    pub sweeps: Vec<Sweep>,
    /// Which candidate the cells came from: `min-turn`, `greedy-convex`, `none` or
    /// `best-direction` for the min-turn strategy (it keeps the one with the fewest
    /// sweeps), else the strategy's own name.
    #[serde(default)]
    pub winner: String,
}

/// What one stretch of the coverage path is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LegKind {
    Sweep,
    Transition,
}

/// One stretch of `Plan::path`: waypoints `start..=end` (indices into `path`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Leg {
    pub kind: LegKind,
    pub start: usize,
    pub end: usize,
    /// For a sweep leg: the sweep index and the direction flown.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub sweep: Option<usize>,
    /// For a sweep leg: the direction flown (forward = sweep's `a` → `b`).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub dir: Option<SweepDir>,
    pub length_m: f64,
}

/// Workspace geometry as written into plan.json, so that consumers (the companion's
/// coverage report) need not re-read the input file.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct WorkspaceGeometry {
    pub name: String,
    pub footprint_m: f64,
    pub boundary: Vec<[f64; 2]>,
    pub obstacles: Vec<Vec<[f64; 2]>>,
}

/// The complete coverage plan: what `planner plan` writes as plan.json and the
/// companion flies.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Plan {
    pub workspace: WorkspaceGeometry,
    pub decomposition: String,
    /// Which candidate of the decomposition won ([`Decomposition::winner`]): for
    /// min-turn, `min-turn`, `greedy-convex`, `none` or `best-direction` (the whole free
    /// water in its single direction with the fewest sweeps).
    #[serde(default)]
    pub decomposition_winner: String,
    pub transitions: String,
    pub num_sweeps: usize,
    pub num_turns: usize,
    /// How many of the sweeps are edge passes ([`crate::edge_pass`]).
    #[serde(default)]
    pub num_edge_passes: usize,
    /// Indices into `sweeps` of the edge passes (the others are the parallel sweeps R).
    #[serde(default)]
    pub edge_passes: Vec<usize>,
    pub sweep_length_m: f64,
    pub transition_length_m: f64,
    pub path_length_m: f64,
    /// Ordered waypoints of the whole path `[[x, y], ...]`, metres in the workspace frame.
    pub path: Vec<[f64; 2]>,
    pub legs: Vec<Leg>,
    pub cells: Vec<Cell>,
    pub sweeps: Vec<[[f64; 2]; 2]>,
    /// Area of free water within half a footprint of the path over the free-water area.
    pub planned_coverage: f64,
    pub transitions_leaving_free_water: usize,
    pub closed: bool,
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub origin: Option<GeoOrigin>,
    pub timings_ms: BTreeMap<String, f64>,
    /// What `transition_length_m` and the transition legs' lengths measure.
    #[serde(default = "default_length_basis")]
    pub transition_lengths: LengthBasis,
    /// Transitions whose centre line crosses land or an obstacle (the unshrunk water's
    /// boundary), a stricter failure than leaving the clearance region.
    #[serde(default)]
    pub transitions_leaving_water: usize,
    /// Start point (the dock) of the path, clamped into the free region.
    #[serde(default)]
    pub start: [f64; 2],
    /// End point of an open path.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub end: Option<[f64; 2]>,
    /// Cost of the GTSP tour that ordered the path (the transition costs' basis).
    #[serde(default)]
    pub tour_cost_m: f64,
    /// Seed of the GTSP search.
    #[serde(default)]
    pub seed: u64,
    /// Things the planner adjusted or could not do (a clamped start, unroutable
    /// transitions).
    #[serde(default)]
    pub notes: Vec<String>,
    /// The margin the plan was grown by past an open-water boundary, metres
    /// ([`crate::margin`]); 0 when the boundary is a wall or no margin was asked.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub boundary_margin_m: f64,
    /// With a margin: the grown boundary the plan was made in (`workspace` stays the
    /// original area, which coverage is measured against).
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub planned_boundary: Option<Vec<[f64; 2]>>,
    /// With an endurance (`[planner] endurance_s`): the tour cut into sorties from the
    /// dock, each with its own path ([`crate::sortie`]); absent otherwise.
    #[serde(skip_serializing_if = "Option::is_none", default)]
    pub sorties: Option<SortiePlan>,
}

fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn default_length_basis() -> LengthBasis {
    LengthBasis::Grid
}

/// The time model's parameters ([`crate::timing`]), the companion's cruise guidance
/// defaults.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TimeModel {
    /// Cruise speed along the path, m/s, > 0.
    pub speed_mps: f64,
    /// Acceleration and braking, m/s², > 0.
    pub accel_mps2: f64,
    /// Vertices turning by more than this are stops, degrees in [0, 180].
    pub corner_angle_deg: f64,
}

impl Default for TimeModel {
    /// `params/controller/ppc.toml` `[guidance]`: cruise 0.3 m/s, 0.1 m/s², corners 45°.
    fn default() -> Self {
        Self {
            speed_mps: 0.3,
            accel_mps2: 0.1,
            corner_angle_deg: 45.0,
        }
    }
}

/// A trip between the dock and the survey: its length and time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct DockLeg {
    pub length_m: f64,
    pub time_s: f64,
}

/// One sortie: from the dock, over its sweeps, back to the dock.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sortie {
    /// 1, 2, … in flying order (the `K` of `--sortie K`; file names `….s<K>.…`).
    pub index: usize,
    /// The sweep legs of the plan's tour it covers: indices into the plan's `legs` of its
    /// first and last sweep leg (before any re-ordering within the sortie).
    pub tour_legs: [usize; 2],
    /// Sweep indices (into the plan's `sweeps`) in the order flown.
    pub sweeps: Vec<usize>,
    /// The whole sortie, dock to dock, `[[x, y], …]` metres: fly this.
    pub path: Vec<[f64; 2]>,
    /// Its legs (indices into `path`), transition and sweep alternating, as the plan's.
    pub legs: Vec<Leg>,
    pub length_m: f64,
    /// Expected time in the time model, seconds (≤ the budget).
    pub time_s: f64,
    /// Dock → first sweep.
    pub dock_out: DockLeg,
    /// Last sweep → dock.
    pub dock_in: DockLeg,
    /// Length of its sweeps, metres.
    pub sweep_length_m: f64,
    /// Free water this sortie covers that earlier sorties did not, over all free water.
    pub covered_share: f64,
    /// Free water covered by sorties `0..=index`, over all free water (what a report of a
    /// survey flown so far should show).
    pub cumulative_coverage: f64,
    /// True when its order was re-optimised (differs from the tour's).
    pub reordered: bool,
}

/// The sorties of a plan, and how good they are (plan.json `sorties`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SortiePlan {
    pub endurance_s: f64,
    pub reserve: f64,
    /// `endurance · (1 − reserve)`: the longest a sortie may take, seconds.
    pub budget_s: f64,
    pub time_model: TimeModel,
    pub num_sorties: usize,
    /// Σ sortie times, seconds.
    pub total_time_s: f64,
    /// No way of flying these sweeps in sorties from this dock takes less (module doc).
    pub lower_bound_s: f64,
    /// Σ sweep times, seconds (part of the bound).
    pub sweep_time_s: f64,
    /// The least number of sorties the budget allows by load alone.
    pub min_sorties: usize,
    /// The whole tour flown in one go (unlimited endurance), seconds.
    pub single_tour_time_s: f64,
    /// Time the re-ordering saved over the tour's own order, seconds (0 without it).
    pub reorder_saving_s: f64,
    pub sorties: Vec<Sortie>,
}

/// serde for `geo::Polygon` as `{ "exterior": [[x,y],..], "holes": [[[x,y],..],..] }`.
pub mod polygon_serde {
    use geo::{LineString, Polygon};
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    #[derive(Serialize, Deserialize)]
    struct Rings {
        exterior: Vec<[f64; 2]>,
        holes: Vec<Vec<[f64; 2]>>,
    }

    pub fn ring_to_vec(r: &LineString<f64>) -> Vec<[f64; 2]> {
        r.0.iter().map(|c| [c.x, c.y]).collect()
    }

    pub fn vec_to_ring(v: &[[f64; 2]]) -> LineString<f64> {
        LineString::from(v.iter().map(|p| (p[0], p[1])).collect::<Vec<_>>())
    }

    pub fn serialize<S: Serializer>(p: &Polygon<f64>, s: S) -> Result<S::Ok, S::Error> {
        Rings {
            exterior: ring_to_vec(p.exterior()),
            holes: p.interiors().iter().map(ring_to_vec).collect(),
        }
        .serialize(s)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Polygon<f64>, D::Error> {
        let r = Rings::deserialize(d)?;
        Ok(Polygon::new(
            vec_to_ring(&r.exterior),
            r.holes.iter().map(|h| vec_to_ring(h)).collect(),
        ))
    }
}

/// What the reported transition lengths measure.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LengthBasis {
    /// Length of the 8-connected grid path (the paper's cost).
    Grid,
    /// Grid path string-pulled through free space (the GTSP costs stay grid lengths).
    Smoothed,
    /// Exact shortest path in the free region.
    Exact,
    /// Dubins curve length.
    Dubins,
}
