//! A survey flown in parts (issue 19): the sorties of one plan flown one after another
//! (`survey.json` in the survey's folder: which are done, the union of their coverage,
//! the next one), and a fleet's vehicles flown together (the fleet's report.json and
//! report.svg: every track in its colour, the union coverage, the makespan and the
//! closest approach between vehicles in the water at the same time). Pure: the driver
//! (`cli::survey`) flies and hands the tracks over.

use geo::{Coord, Polygon};
use planner::coverage::cumulative_coverage;
use planner::svg::{Style, SvgCanvas, strong_colour};
use serde::{Deserialize, Serialize};
use std::path::Path;

/// The survey state file in the survey's folder.
pub const SURVEY_FILE: &str = "survey.json";
/// A sortie's decimated tracks in its folder (what the union is computed from).
pub const TRACK_FILE: &str = "track.json";
/// Tracks are kept at this spacing, in footprints: the coverage raster's capsules between
/// the kept points differ from the full track's by far less than a cell.
pub const TRACK_STEP_FOOTPRINTS: f64 = 0.1;

/// One sortie as flown (an attempt: a sortie flown again after an abort has two).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SortieFlown {
    /// Its index in plan.json `sorties` (1, 2, …).
    pub index: usize,
    /// Its run folder, relative to the survey's.
    pub out: String,
    /// How it ended ("completed", "aborted: …", …: its last line's verdict).
    pub verdict: String,
    pub exit_code: i32,
    /// Flown to its end (the funnel held or not): the sortie counts as done.
    pub completed: bool,
    pub mission_time_s: f64,
    /// The planner's time for it (time model), s.
    pub planned_time_s: f64,
    /// Its own coverage of the whole survey's free water.
    pub coverage: f64,
    pub coverage_true: Option<f64>,
    pub max_error_ratio: f64,
    pub funnel_violations: u64,
}

/// survey.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SurveyState {
    pub workspace: String,
    /// The plan's sorties: a survey adds up sorties of one plan only.
    pub num_sorties: usize,
    pub endurance_s: f64,
    pub budget_s: f64,
    /// plan.json `sorties.total_time_s`: identifies the plan with the count.
    pub planned_total_time_s: f64,
    /// Every attempt, in flying order.
    pub flown: Vec<SortieFlown>,
    /// Sorties flown to their end, ascending.
    pub done: Vec<usize>,
    /// The first sortie not done (what `--sortie next` flies); none when all are.
    pub next: Option<usize>,
    /// Union coverage of every attempt's estimated track over the free water.
    pub coverage: f64,
    /// The same for the true tracks (where the vehicle sent its ground truth).
    pub coverage_true: Option<f64>,
    /// The planner's coverage of the sorties done (its union of their planned paths).
    pub planned_coverage: f64,
    /// Σ mission time of every attempt, s.
    pub mission_time_s: f64,
    /// Σ planned time of the sorties done, s.
    pub planned_time_done_s: f64,
    pub complete: bool,
}

/// A run folder's decimated tracks (`track.json`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Tracks {
    pub estimate: Vec<[f64; 2]>,
    #[serde(default)]
    pub truth: Vec<[f64; 2]>,
}

impl Tracks {
    /// Both tracks decimated to [`TRACK_STEP_FOOTPRINTS`] of `footprint_m`.
    pub fn new(estimate: &[[f64; 2]], truth: &[[f64; 2]], footprint_m: f64) -> Self {
        let step = footprint_m * TRACK_STEP_FOOTPRINTS;
        let keep = |t: &[[f64; 2]]| {
            crate::output::report::decimate(t, step)
                .into_iter()
                .map(|c| [c.x, c.y])
                .collect()
        };
        Tracks {
            estimate: keep(estimate),
            truth: keep(truth),
        }
    }
}

/// Union coverage of several tracks over `water` (radius half a footprint); `None` when
/// no track has a point.
pub fn union_coverage(water: &Polygon<f64>, tracks: &[&[[f64; 2]]], radius_m: f64) -> Option<f64> {
    let paths: Vec<Vec<Coord<f64>>> = tracks
        .iter()
        .filter(|t| !t.is_empty())
        .map(|t| t.iter().map(|p| Coord { x: p[0], y: p[1] }).collect())
        .collect();
    if paths.is_empty() {
        return None;
    }
    let refs: Vec<&[Coord<f64>]> = paths.iter().map(|p| p.as_slice()).collect();
    cumulative_coverage(water, &refs, radius_m).last().copied()
}

/// Why a survey.json cannot be continued with this plan.
#[derive(Debug, thiserror::Error)]
pub enum SurveyError {
    #[error("{path}: {reason}")]
    Invalid { path: String, reason: String },
    #[error("cannot read {path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
}

impl SurveyState {
    /// A survey of `sorties` with nothing flown.
    pub fn new(workspace: &str, sorties: &planner::types::SortiePlan) -> Self {
        SurveyState {
            workspace: workspace.into(),
            num_sorties: sorties.num_sorties,
            endurance_s: sorties.endurance_s,
            budget_s: sorties.budget_s,
            planned_total_time_s: sorties.total_time_s,
            flown: Vec::new(),
            done: Vec::new(),
            next: (sorties.num_sorties > 0).then_some(1),
            coverage: 0.0,
            coverage_true: None,
            planned_coverage: 0.0,
            mission_time_s: 0.0,
            planned_time_done_s: 0.0,
            complete: sorties.num_sorties == 0,
        }
    }

    /// survey.json in `dir`, if there is one, checked against the plan's sorties.
    pub fn load(
        dir: &Path,
        workspace: &str,
        sorties: &planner::types::SortiePlan,
    ) -> Result<Option<Self>, SurveyError> {
        let path = dir.join(SURVEY_FILE);
        let shown = path.display().to_string();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => {
                return Err(SurveyError::Io {
                    path: shown,
                    source,
                });
            }
        };
        let s: SurveyState = serde_json::from_str(&text).map_err(|e| SurveyError::Invalid {
            path: shown.clone(),
            reason: format!("not a survey state: {e}"),
        })?;
        let same_time = (s.planned_total_time_s - sorties.total_time_s).abs()
            <= 1e-6 * sorties.total_time_s.abs().max(1.0);
        if s.workspace != workspace || s.num_sorties != sorties.num_sorties || !same_time {
            return Err(SurveyError::Invalid {
                path: shown,
                reason: format!(
                    "a survey of {} in {} sorties ({:.0} s planned), but this plan is {} in {} \
                     sorties ({:.0} s): sorties of different plans do not add up (another \
                     --out, or the mission's [planner] as it was)",
                    s.workspace,
                    s.num_sorties,
                    s.planned_total_time_s,
                    workspace,
                    sorties.num_sorties,
                    sorties.total_time_s
                ),
            });
        }
        Ok(Some(s))
    }

    /// Takes a flown attempt in and recomputes the union from every attempt's tracks
    /// (`tracks[i]` of `self.flown[i]`, the new one last) and the planned coverage of what
    /// is done.
    pub fn add(
        &mut self,
        flown: SortieFlown,
        tracks: &[Tracks],
        water: &Polygon<f64>,
        footprint_m: f64,
        sorties: &planner::types::SortiePlan,
    ) {
        if flown.completed && !self.done.contains(&flown.index) {
            self.done.push(flown.index);
            self.done.sort_unstable();
        }
        self.mission_time_s += flown.mission_time_s;
        self.flown.push(flown);
        let r = footprint_m / 2.0;
        let est: Vec<&[[f64; 2]]> = tracks.iter().map(|t| t.estimate.as_slice()).collect();
        self.coverage = union_coverage(water, &est, r).unwrap_or(0.0);
        // The truth only where every attempt has it (a union of some would understate).
        self.coverage_true = if tracks.iter().all(|t| !t.truth.is_empty()) {
            let tru: Vec<&[[f64; 2]]> = tracks.iter().map(|t| t.truth.as_slice()).collect();
            union_coverage(water, &tru, r)
        } else {
            None
        };
        let done: Vec<&planner::types::Sortie> = sorties
            .sorties
            .iter()
            .filter(|s| self.done.contains(&s.index))
            .collect();
        let planned: Vec<&[[f64; 2]]> = done.iter().map(|s| s.path.as_slice()).collect();
        self.planned_coverage = union_coverage(water, &planned, r).unwrap_or(0.0);
        self.planned_time_done_s = done.iter().map(|s| s.time_s).sum();
        self.next = (1..=self.num_sorties).find(|k| !self.done.contains(k));
        self.complete = self.next.is_none();
    }

    /// The sortie `--sortie next` flies, or why there is none.
    pub fn next_sortie(&self) -> Result<usize, String> {
        self.next.ok_or_else(|| {
            format!(
                "all {} sorties of this survey are done (coverage {:.3}); nothing to fly next",
                self.num_sorties, self.coverage
            )
        })
    }

    /// The folder name of a new attempt at sortie `k`: `s<k>`, then `s<k>-2`, ….
    pub fn attempt_dir(&self, k: usize) -> String {
        let n = self.flown.iter().filter(|f| f.index == k).count();
        if n == 0 {
            format!("s{k}")
        } else {
            format!("s{k}-{}", n + 1)
        }
    }
}

/// One vehicle of a fleet as flown.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleFlown {
    /// The fleet plan's vehicle id, also its MAVLink system id.
    pub id: usize,
    pub sysid: u8,
    pub dock: [f64; 2],
    /// Its run folder, relative to the fleet's.
    pub out: String,
    pub verdict: String,
    pub exit_code: i32,
    pub completed: bool,
    /// Its launch after the first vehicle's, s (the plan's, for separation).
    pub launch_s: f64,
    /// Flown the plan's path backwards (the plan's choice, for separation).
    pub reversed: bool,
    pub mission_time_s: f64,
    pub planned_time_s: f64,
    pub coverage: f64,
    pub coverage_true: Option<f64>,
    pub max_error_ratio: f64,
    pub funnel_violations: u64,
}

/// Where two vehicles came closest in flight.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ApproachFlown {
    pub distance_m: f64,
    /// Seconds after the first launch.
    pub t_s: f64,
    pub vehicles: [usize; 2],
    pub at_m: [[f64; 2]; 2],
}

/// A vehicle's track on the fleet's clock: (seconds after the first launch, [x, y]).
pub type TimedTrack = Vec<(f64, [f64; 2])>;

/// The fleet's report.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FleetReport {
    pub workspace: String,
    pub num_vehicles: usize,
    pub vehicles: Vec<VehicleFlown>,
    /// Union coverage of the estimated tracks over the whole area's free water.
    pub coverage: f64,
    /// Of the true tracks, where every vehicle sent its ground truth.
    pub coverage_true: Option<f64>,
    /// The plan's union coverage.
    pub planned_coverage: f64,
    /// max over vehicles of launch + mission time, s.
    pub makespan_s: f64,
    pub planned_makespan_s: f64,
    /// One vehicle over the whole area (the plan's time model), s.
    pub single_vehicle_time_s: f64,
    pub longest_dock_transit_s: f64,
    /// 1.15 · one vehicle / N + the longest dock transit (issue 19), s.
    pub makespan_goal_s: f64,
    pub separation_m: f64,
    /// Least distance between two vehicles in the water at the same time, m: on the true
    /// tracks where there are, else on the estimates (`closest_approach_on`); infinite for
    /// one vehicle.
    pub closest_approach_m: f64,
    pub closest_approach_on: String,
    pub closest_approach: Option<ApproachFlown>,
    /// The same on the estimated tracks, m.
    pub closest_approach_estimate_m: f64,
    /// The plan's closest approach, m.
    pub planned_closest_approach_m: f64,
    pub separation_held: bool,
    pub all_completed: bool,
    /// The fleet's last line, after the workspace name.
    pub verdict: String,
}

/// Least distance between two tracks over the time both are in the water, the vehicles
/// moving straight between samples: (distance, time, points), or none without overlap.
fn pair_approach(a: &TimedTrack, b: &TimedTrack) -> Option<(f64, f64, [[f64; 2]; 2])> {
    let (a0, a1) = (a.first()?.0, a.last()?.0);
    let (b0, b1) = (b.first()?.0, b.last()?.0);
    let (t0, t1) = (a0.max(b0), a1.min(b1));
    if t0 > t1 {
        return None;
    }
    let at = |tr: &TimedTrack, i: &mut usize, t: f64| -> [f64; 2] {
        while *i + 1 < tr.len() && tr[*i + 1].0 < t {
            *i += 1;
        }
        let (ta, pa) = tr[*i];
        if *i + 1 >= tr.len() || t <= ta {
            return pa;
        }
        let (tb, pb) = tr[*i + 1];
        let s = if tb > ta { (t - ta) / (tb - ta) } else { 1.0 };
        [pa[0] + (pb[0] - pa[0]) * s, pa[1] + (pb[1] - pa[1]) * s]
    };
    // Every sample time of either inside the overlap, in order.
    let mut times: Vec<f64> = a
        .iter()
        .chain(b.iter())
        .map(|s| s.0)
        .filter(|t| *t >= t0 && *t <= t1)
        .chain([t0, t1])
        .collect();
    times.sort_by(f64::total_cmp);
    times.dedup();
    let (mut ia, mut ib) = (0usize, 0usize);
    let mut best: Option<(f64, f64, [[f64; 2]; 2])> = None;
    let mut prev: Option<(f64, [f64; 2], [f64; 2])> = None;
    for &t in &times {
        let (pa, pb) = (at(a, &mut ia, t), at(b, &mut ib, t));
        let mut consider = |d: f64, tt: f64, p: [[f64; 2]; 2]| {
            if best.is_none_or(|(bd, ..)| d < bd) {
                best = Some((d, tt, p));
            }
        };
        consider(dist(pa, pb), t, [pa, pb]);
        // Within the interval both move straight: the relative position is linear in t.
        if let Some((tp, qa, qb)) = prev {
            let d0 = [qb[0] - qa[0], qb[1] - qa[1]];
            let d1 = [pb[0] - pa[0], pb[1] - pa[1]];
            let dd = [d1[0] - d0[0], d1[1] - d0[1]];
            let den = dd[0] * dd[0] + dd[1] * dd[1];
            if den > 0.0 {
                let s = (-(d0[0] * dd[0] + d0[1] * dd[1]) / den).clamp(0.0, 1.0);
                if s > 0.0 && s < 1.0 {
                    let lerp = |u: [f64; 2], v: [f64; 2]| {
                        [u[0] + (v[0] - u[0]) * s, u[1] + (v[1] - u[1]) * s]
                    };
                    let (ma, mb) = (lerp(qa, pa), lerp(qb, pb));
                    consider(dist(ma, mb), tp + (t - tp) * s, [ma, mb]);
                }
            }
        }
        prev = Some((t, pa, pb));
    }
    best
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// The closest approach of any two of `tracks` (`ids[i]` of `tracks[i]`) while both are in
/// the water (between their first and last samples).
pub fn closest_approach(tracks: &[TimedTrack], ids: &[usize]) -> Option<ApproachFlown> {
    let mut best: Option<ApproachFlown> = None;
    for i in 0..tracks.len() {
        for j in i + 1..tracks.len() {
            if let Some((d, t, at)) = pair_approach(&tracks[i], &tracks[j])
                && best.is_none_or(|b| d < b.distance_m)
            {
                best = Some(ApproachFlown {
                    distance_m: d,
                    t_s: t,
                    vehicles: [ids[i], ids[j]],
                    at_m: at,
                });
            }
        }
    }
    best
}

/// report.svg of a fleet: the area, each vehicle's planned path (dashed) and flown track
/// in its colour, the docks, the closest approach.
pub fn fleet_svg(
    water: &Polygon<f64>,
    report: &FleetReport,
    planned: &[Vec<[f64; 2]>],
    flown: &[Vec<[f64; 2]>],
) -> String {
    let c = |v: &[[f64; 2]]| -> Vec<Coord<f64>> {
        v.iter().map(|p| Coord { x: p[0], y: p[1] }).collect()
    };
    let truth = match report.coverage_true {
        Some(t) => format!(", true {t:.3}"),
        None => String::new(),
    };
    let mut canvas = SvgCanvas::new(water).title(&format!(
        "{}: {} vehicles, union coverage {:.3}{truth} (planned {:.3}), makespan {:.0} s (planned {:.0}, goal {:.0}), closest approach {:.2} m (separation {:.1} m)",
        report.workspace,
        report.num_vehicles,
        report.coverage,
        report.planned_coverage,
        report.makespan_s,
        report.planned_makespan_s,
        report.makespan_goal_s,
        report.closest_approach_m,
        report.separation_m
    ));
    for (i, v) in report.vehicles.iter().enumerate() {
        let colour = strong_colour(i);
        if let Some(p) = planned.get(i) {
            canvas = canvas.polyline(&c(p), Style::new(colour, 1.0).dashed("4,3").opacity(0.4));
        }
        if let Some(f) = flown.get(i) {
            canvas = canvas.polyline(
                &c(f),
                Style::new(colour, 1.5).label(&format!("vehicle {} (sysid {})", v.id, v.sysid)),
            );
        }
        canvas = canvas.marker(
            Coord {
                x: v.dock[0],
                y: v.dock[1],
            },
            &format!("D{}", v.id),
        );
    }
    if let Some(a) = report.closest_approach {
        let mid = Coord {
            x: (a.at_m[0][0] + a.at_m[1][0]) / 2.0,
            y: (a.at_m[0][1] + a.at_m[1][1]) / 2.0,
        };
        canvas = canvas.marker(mid, "closest");
    }
    canvas.render()
}

#[cfg(test)]
mod tests {
    use super::*;
    use geo::polygon;

    fn track(t0: f64, from: [f64; 2], v: [f64; 2], n: usize) -> TimedTrack {
        (0..n)
            .map(|i| {
                let t = i as f64;
                (t0 + t, [from[0] + v[0] * t, from[1] + v[1] * t])
            })
            .collect()
    }

    #[test]
    fn closest_approach_is_found_between_samples_and_only_while_both_are_in_the_water() {
        // Two vehicles crossing head-on, 2 m apart sideways: they pass at t = 5.5 (between
        // samples), 2 m apart.
        let a = track(0.0, [0.0, 0.0], [1.0, 0.0], 12);
        let b = track(0.0, [11.0, 2.0], [-1.0, 0.0], 12);
        let c = closest_approach(&[a.clone(), b], &[1, 2]).unwrap();
        assert!((c.distance_m - 2.0).abs() < 1e-9, "{c:?}");
        assert!((c.t_s - 5.5).abs() < 1e-9, "{c:?}");
        assert_eq!(c.vehicles, [1, 2]);
        // The same meeting place, but the second launches after the first is recovered:
        // they are never in the water together.
        let late = track(20.0, [11.0, 2.0], [-1.0, 0.0], 12);
        assert!(closest_approach(&[a.clone(), late], &[1, 2]).is_none());
        // A third far away does not change the pair that came closest.
        let far = track(0.0, [0.0, 100.0], [1.0, 0.0], 12);
        let b = track(0.0, [11.0, 2.0], [-1.0, 0.0], 12);
        let c = closest_approach(&[far, a, b], &[3, 1, 2]).unwrap();
        assert_eq!(c.vehicles, [1, 2]);
    }

    fn sortie(index: usize, path: Vec<[f64; 2]>) -> planner::types::Sortie {
        let leg = planner::types::DockLeg {
            length_m: 0.0,
            time_s: 0.0,
        };
        planner::types::Sortie {
            index,
            tour_legs: [0, 0],
            sweeps: vec![],
            path,
            legs: vec![],
            length_m: 10.0,
            time_s: 40.0,
            dock_out: leg,
            dock_in: leg,
            sweep_length_m: 10.0,
            covered_share: 0.5,
            cumulative_coverage: 0.5 * index as f64,
            reordered: false,
        }
    }

    #[test]
    fn a_survey_adds_up_its_sorties_and_flies_again_what_did_not_end() {
        let water =
            polygon![(x: 0.0, y: 0.0), (x: 0.0, y: 10.0), (x: 2.0, y: 10.0), (x: 2.0, y: 0.0)];
        let low = vec![[0.5, 0.0], [0.5, 10.0]];
        let high = vec![[1.5, 0.0], [1.5, 10.0]];
        let plan = planner::types::SortiePlan {
            endurance_s: 100.0,
            reserve: 0.1,
            budget_s: 90.0,
            time_model: planner::types::TimeModel::default(),
            num_sorties: 2,
            total_time_s: 80.0,
            lower_bound_s: 70.0,
            sweep_time_s: 66.0,
            min_sorties: 2,
            single_tour_time_s: 70.0,
            reorder_saving_s: 0.0,
            sorties: vec![sortie(1, low.clone()), sortie(2, high.clone())],
        };
        let mut s = SurveyState::new("strip", &plan);
        assert_eq!(s.next_sortie(), Ok(1));
        let attempt = |index, completed| SortieFlown {
            index,
            out: String::new(),
            verdict: String::new(),
            exit_code: if completed { 0 } else { 2 },
            completed,
            mission_time_s: 40.0,
            planned_time_s: 40.0,
            coverage: 0.5,
            coverage_true: None,
            max_error_ratio: 0.5,
            funnel_violations: 0,
        };
        let t1 = Tracks::new(&low, &low, 1.0);
        s.add(
            attempt(1, true),
            std::slice::from_ref(&t1),
            &water,
            1.0,
            &plan,
        );
        assert!((s.coverage - 0.5).abs() < 0.02, "{}", s.coverage);
        assert_eq!((s.done.clone(), s.next), (vec![1], Some(2)));
        // Sortie 2 aborted half way: counted in the union, not done, flown next again.
        let half = Tracks::new(&[[1.5, 0.0], [1.5, 5.0]], &[[1.5, 0.0], [1.5, 5.0]], 1.0);
        s.add(
            attempt(2, false),
            &[t1.clone(), half.clone()],
            &water,
            1.0,
            &plan,
        );
        assert!((s.coverage - 0.75).abs() < 0.02, "{}", s.coverage);
        assert_eq!(s.next_sortie(), Ok(2));
        assert_eq!(s.attempt_dir(2), "s2-2");
        let t2 = Tracks::new(&high, &high, 1.0);
        s.add(attempt(2, true), &[t1, half, t2], &water, 1.0, &plan);
        assert!(s.coverage > 0.98 && s.complete, "{s:?}");
        assert!(s.coverage_true.unwrap() > 0.98);
        assert!(s.planned_coverage > 0.98);
        assert!(s.next_sortie().unwrap_err().contains("all 2 sorties"));
        assert_eq!(s.mission_time_s, 120.0);
        // Another plan's survey.json is refused, naming both.
        let dir = std::env::temp_dir().join(format!("subsweep-survey-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join(SURVEY_FILE), serde_json::to_string(&s).unwrap()).unwrap();
        assert!(SurveyState::load(&dir, "strip", &plan).unwrap().is_some());
        let mut other = plan.clone();
        other.num_sorties = 3;
        let e = SurveyState::load(&dir, "strip", &other)
            .unwrap_err()
            .to_string();
        assert!(e.contains("in 2 sorties") && e.contains("in 3"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
