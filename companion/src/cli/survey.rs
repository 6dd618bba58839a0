//! `companion mission … --sortie K|next` and `companion mission … --vehicles N` (issue 19):
//! a survey flown in parts.
//!
//! **Sorties.** The mission is planned with its endurance (`[planner] endurance_s`,
//! `--endurance`); sortie K's own path (dock → its sweeps → dock, plan.json
//! `sorties[K-1]`) is flown alone, the vehicle put in the water at the dock, into
//! `OUT/s<K>/` (a run folder as any other), and `OUT/survey.json`
//! ([`crate::output::survey::SurveyState`]) takes it in: which sorties are done, the union
//! coverage of every sortie flown so far (estimate and truth), the next one. `--sortie
//! next` flies the first sortie not done, so a survey is flown battery by battery with
//! the same command; a sortie that did not end (aborted, interrupted) stays next and its
//! attempt still counts in the union.
//!
//! **Fleets.** One companion process drives the N vehicles of `planner::fleet`'s plan: N
//! links, each with its own supervisor and controller, flown concurrently on the runtime
//! (the one-process choice: one command, one plan, one report, no inter-process
//! coordination to fail; a vehicle's control step is a few microseconds, so one process
//! keeps up with many). Each vehicle is its own emulator, as a BlueOS/ArduSub fleet is one
//! autopilot per vehicle with its own SYSID_THISMAV: embedded ones (in-process, lockstep;
//! sysid = the plan's vehicle id, put in the water at its dock), or `--connect` with one
//! endpoint per vehicle, comma separated (`vehicle-emu --lockstep --sysid K --home X,Y`
//! each). The vehicles' clocks are their own (each lockstep emulator waits for its own
//! companion loop); the fleet's clock puts each vehicle's first control step at its
//! planned launch time, which is how a fleet would be launched, and the closest approach
//! between vehicles is measured on that clock while both are flying (true tracks where
//! every vehicle sends its ground truth). A separation broken in flight is a failed
//! fleet mission (exit 2, said in the last line and report.json).

use crate::cli::fly::{self, EmulatorArgs, FlyArgs, Placement};
use crate::config::mission::Mission;
use crate::mission::outcome::Ending;
use crate::output::report;
use crate::output::survey::{
    FleetReport, SURVEY_FILE, SortieFlown, SurveyState, TRACK_FILE, TimedTrack, Tracks,
    VehicleFlown, closest_approach, fleet_svg, union_coverage,
};
use anyhow::{Context, Result, anyhow};
use mavedge::cli::values;
use planner::Plan;
use planner::types::{Leg, SweepDir};
use std::io::Write;
use std::path::Path;
use tracing::{info, warn};

/// Which sortie `--sortie` flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SortieChoice {
    /// Sortie K (1, 2, …).
    Index(usize),
    /// The first not done in the survey's folder.
    Next,
}

/// `--sortie K|next`.
pub fn sortie_choice(s: &str) -> Result<SortieChoice, String> {
    if s.eq_ignore_ascii_case("next") {
        return Ok(SortieChoice::Next);
    }
    match s.parse::<usize>() {
        Ok(k) if k >= 1 => Ok(SortieChoice::Index(k)),
        _ => Err(format!("'{s}': a sortie number (1, 2, …) or `next`")),
    }
}

/// The flags of a survey flown in parts (`companion mission`).
#[derive(clap::Args, Clone, Default)]
pub struct SurveyArgs {
    /// Fly sortie K of the plan alone (dock → its sweeps → dock), or `next`: the first not
    /// done in the survey folder (--out, its survey.json adds the sorties up). Needs an
    /// endurance (`[planner] endurance_s` or --endurance).
    #[arg(long, value_parser = sortie_choice, value_name = "K|next")]
    pub sortie: Option<SortieChoice>,
    /// The vehicle's endurance, s (`[planner] endurance_s`): the tour is cut into sorties
    /// from the dock.
    #[arg(long, value_parser = values::positive_up_to(1e7, "s"))]
    pub endurance: Option<f64>,
    /// Fly N vehicles sharing the area (`[planner] vehicles`): one supervisor and
    /// controller each in this process, each vehicle its own emulator (sysid = its id,
    /// at its dock) or its own --connect endpoint (comma separated, in vehicle order).
    #[arg(long, value_parser = clap::value_parser!(u8).range(1..=16))]
    pub vehicles: Option<u8>,
    /// Least distance between two vehicles at the same time, m (`[planner] separation_m`).
    #[arg(long, value_parser = values::number_in(0.0, 1000.0, "m"))]
    pub separation: Option<f64>,
}

impl SurveyArgs {
    /// True when the flight is a survey in parts rather than one mission.
    pub fn wanted(&self) -> bool {
        self.sortie.is_some() || self.vehicles.is_some_and(|n| n > 1)
    }
}

/// `companion mission FILE --sortie …` or `--vehicles N`.
pub async fn run(file: &Path, fly: &FlyArgs, emu: &EmulatorArgs, sa: &SurveyArgs) -> Result<i32> {
    let (mut m, origin) = fly::load_mission(file, fly).await?;
    if let Some(e) = sa.endurance {
        m.planner.endurance_s = Some(e);
    }
    if let Some(s) = sa.separation {
        m.planner.separation_m = s;
    }
    let n = sa.vehicles.unwrap_or(1) as usize;
    if n > 1 {
        if sa.sortie.is_some() {
            return Err(anyhow!(
                "--sortie with --vehicles {n}: a fleet's vehicles fly their whole regions; \
                 fly sorties with one vehicle"
            ));
        }
        if m.planner.endurance_s.is_some() {
            return Err(anyhow!(
                "--vehicles {n} with an endurance ([planner] endurance_s or --endurance): a \
                 fleet flies each region in one go here; its sorties are not flown"
            ));
        }
        m.planner.vehicles = n;
        return fleet(&m, origin, fly, emu).await;
    }
    match sa.sortie {
        Some(choice) => sortie(&m, origin, fly, emu, choice).await,
        None => Err(anyhow!(
            "nothing to fly in parts: give --sortie or --vehicles N > 1"
        )),
    }
}

fn load_workspace(m: &Mission, origin: Option<geodesy::GeoOrigin>) -> Result<planner::Workspace> {
    let opts = planner::workspace::LoadOptions {
        origin,
        ..Default::default()
    };
    Ok(planner::workspace::load(&m.workspace_path, &opts)
        .map_err(|e| anyhow!("{e}"))?
        .workspace)
}

fn write_json<T: serde::Serialize>(path: &Path, v: &T) -> Result<()> {
    let text = serde_json::to_string_pretty(v)?;
    crate::output::atomic::write(path, text)
        .with_context(|| format!("cannot write {}", path.display()))
}

fn say(line: &str) {
    // A closed stdout must not turn the exit status into a panic's.
    let _ = writeln!(std::io::stdout(), "{line}");
}

/// Sortie K alone, then survey.json.
async fn sortie(
    m: &Mission,
    origin: Option<geodesy::GeoOrigin>,
    fly: &FlyArgs,
    emu: &EmulatorArgs,
    choice: SortieChoice,
) -> Result<i32> {
    let Some(out) = fly.out.clone() else {
        return Err(anyhow!(
            "--sortie needs --out DIR: the survey's folder, where survey.json keeps the \
             sorties flown so far"
        ));
    };
    if m.planner.endurance_s.is_none() {
        return Err(anyhow!(
            "{}: --sortie needs an endurance to cut the tour into sorties: [planner] \
             endurance_s or --endurance S",
            m.source.display()
        ));
    }
    let plan = fly::plan_mission(m, origin)?;
    let sorties = plan
        .sorties
        .clone()
        .ok_or_else(|| anyhow!("the plan has no sorties (endurance not applied)"))?;
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    let name = plan.workspace.name.clone();
    let mut state = SurveyState::load(&out, &name, &sorties)?
        .unwrap_or_else(|| SurveyState::new(&name, &sorties));
    let k = match choice {
        SortieChoice::Index(k) => k,
        SortieChoice::Next => state
            .next_sortie()
            .map_err(|e| anyhow!("{}: {e}", out.display()))?,
    };
    let Some(s) = sorties.sorties.iter().find(|s| s.index == k) else {
        return Err(anyhow!(
            "--sortie {k}: the plan of {} has {} sorties (endurance {:.0} s)",
            name,
            sorties.num_sorties,
            sorties.endurance_s
        ));
    };
    info!(
        sortie = k,
        of = sorties.num_sorties,
        planned_time_s = format!("{:.0}", s.time_s),
        budget_s = format!("{:.0}", sorties.budget_s),
        "flying one sortie"
    );
    let mut sp = plan.clone();
    sp.path = s.path.clone();
    sp.legs = s.legs.clone();
    sp.path_length_m = s.length_m;
    sp.num_sweeps = s.sweeps.len();
    sp.planned_coverage = report::flown_coverage(&plan, &s.path).coverage;
    let dir = state.attempt_dir(k);
    let mut fk = fly.clone();
    fk.out = Some(out.join(&dir));
    let place = Placement {
        home_ned_m: s.path.first().copied(),
        ..Placement::default()
    };
    let flight = fly::prepare(m, sp, &fk, emu, &place).await?;
    let flown = fly::execute_flown(flight, &fk).await?;
    let footprint = plan.workspace.footprint_m;
    let tracks = Tracks::new(&flown.trajectory, &flown.report.true_trajectory, footprint);
    write_json(&flown.out_dir.join(TRACK_FILE), &tracks)?;
    // Every earlier attempt's tracks, from its folder.
    let mut all = Vec::with_capacity(state.flown.len() + 1);
    for f in &state.flown {
        let p = out.join(&f.out).join(TRACK_FILE);
        match std::fs::read_to_string(&p)
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str::<Tracks>(&t).map_err(|e| e.to_string()))
        {
            Ok(t) => all.push(t),
            Err(e) => {
                warn!(
                    "{}: {e}: sortie {} left out of the union",
                    p.display(),
                    f.index
                );
                all.push(Tracks::default());
            }
        }
    }
    all.push(tracks);
    let rep = &flown.report;
    let attempt = SortieFlown {
        index: k,
        out: dir,
        verdict: flown.verdict.clone(),
        exit_code: flown.code,
        completed: matches!(rep.ending, Ending::Completed),
        mission_time_s: rep.mission_time_s,
        planned_time_s: s.time_s,
        coverage: rep.coverage,
        coverage_true: rep.coverage_true,
        max_error_ratio: rep.max_error_ratio,
        funnel_violations: rep.funnel_violations,
    };
    state.add(
        attempt,
        &all,
        &report::water_polygon(&plan),
        footprint,
        &sorties,
    );
    let sp_path = out.join(SURVEY_FILE);
    write_json(&sp_path, &state)?;
    let truth = state
        .coverage_true
        .map_or(String::new(), |c| format!(", true {c:.3}"));
    let next = match state.next {
        Some(n) => format!("next sortie {n}"),
        None => "survey complete".into(),
    };
    say(&format!(
        "{name}: sortie {k} of {}: {}; survey: {} of {} sorties done, coverage {:.3}{truth} (planned so far {:.3}), {:.0} s flown in {} attempts; {next}; {}",
        sorties.num_sorties,
        flown.verdict,
        state.done.len(),
        state.num_sorties,
        state.coverage,
        state.planned_coverage,
        state.mission_time_s,
        state.flown.len(),
        sp_path.display()
    ));
    Ok(flown.code)
}

/// `plan` flown the other way round: the path reversed, its legs reversed and each sweep
/// flown in the other direction.
pub fn reversed(plan: &Plan) -> Plan {
    let mut p = plan.clone();
    let n = p.path.len();
    p.path.reverse();
    p.legs = plan
        .legs
        .iter()
        .rev()
        .map(|l| Leg {
            start: n - 1 - l.end,
            end: n - 1 - l.start,
            dir: l.dir.map(|d| match d {
                SweepDir::Forward => SweepDir::Reverse,
                SweepDir::Reverse => SweepDir::Forward,
            }),
            ..l.clone()
        })
        .collect();
    p
}

/// A vehicle's control.csv as a track on the fleet's clock (its first control step at
/// `launch_s`), and its true track on the same clock where it has one for every step.
fn timed_tracks(
    rows: &[(f64, [f64; 2])],
    truth: &[[f64; 2]],
    launch_s: f64,
) -> (TimedTrack, TimedTrack) {
    let t0 = rows.first().map_or(0.0, |r| r.0);
    let est: TimedTrack = rows.iter().map(|(t, p)| (launch_s + t - t0, *p)).collect();
    let tru = if truth.len() == rows.len() {
        est.iter().zip(truth).map(|((t, _), p)| (*t, *p)).collect()
    } else {
        Vec::new()
    };
    (est, tru)
}

/// N vehicles of the fleet plan flown at once, then the fleet's report.
async fn fleet(
    m: &Mission,
    origin: Option<geodesy::GeoOrigin>,
    fly: &FlyArgs,
    emu: &EmulatorArgs,
) -> Result<i32> {
    let n = m.planner.vehicles;
    let ws = load_workspace(m, origin)?;
    let fp = planner::fleet::plan_fleet(&ws, &m.planner).map_err(|e| {
        anyhow!(
            "{}: planning {} for {n} vehicles: {e}",
            m.source.display(),
            m.workspace_path.display()
        )
    })?;
    let endpoints: Vec<Option<String>> = match &m.vehicle.connect {
        Some(c) => {
            let v: Vec<String> = c.split(',').map(|s| s.trim().to_string()).collect();
            if v.len() != n {
                return Err(anyhow!(
                    "--connect {c}: {} endpoint(s) for --vehicles {n}: give one per vehicle, \
                     comma separated, in vehicle order",
                    v.len()
                ));
            }
            v.into_iter().map(Some).collect()
        }
        None => vec![None; n],
    };
    let out = fly.out.clone().unwrap_or_else(fly::default_out_dir);
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    write_json(&out.join("plan.json"), &fp)?;
    info!(
        vehicles = n,
        planned_makespan_s = format!("{:.0}", fp.makespan_s),
        planned_closest_approach_m = format!("{:.2}", fp.closest_approach_m),
        out = %out.display(),
        "fleet plan ready"
    );
    let mut flights = Vec::with_capacity(n);
    let mut plans = Vec::with_capacity(n);
    for (v, ep) in fp.vehicles.iter().zip(&endpoints) {
        let plan = if v.reversed {
            reversed(&v.plan)
        } else {
            v.plan.clone()
        };
        let mut fk = fly.clone();
        fk.out = Some(out.join(format!("v{}", v.id)));
        // N progress lines would overwrite each other on one terminal.
        fk.quiet = true;
        let place = Placement {
            home_ned_m: Some(v.dock),
            sysid: Some(u8::try_from(v.id).map_err(|_| anyhow!("vehicle id {} > 255", v.id))?),
            connect: ep.clone(),
        };
        plans.push(plan.clone());
        let flight = fly::prepare(m, plan, &fk, emu, &place).await?;
        flights.push(async move { fly::execute_flown(flight, &fk).await });
    }
    let results = futures::future::join_all(flights).await;
    // The whole area's water, not the first region's.
    let water = {
        let mut p = plans[0].clone();
        p.workspace = fp.workspace.clone();
        report::water_polygon(&p)
    };
    let r = fp.workspace.footprint_m / 2.0;
    let mut vehicles = Vec::with_capacity(n);
    let (mut est_tracks, mut true_tracks, mut flown_xy) = (Vec::new(), Vec::new(), Vec::new());
    let mut all_truth = true;
    for (v, res) in fp.vehicles.iter().zip(results) {
        let sysid = v.id as u8;
        match res {
            Ok(f) => {
                let rows: Vec<(f64, [f64; 2])> =
                    match crate::output::csvlog::read(&f.report.files.control_csv) {
                        Ok(rows) => rows.iter().map(|r| (r.t_s, [r.x_m, r.y_m])).collect(),
                        Err(e) => {
                            warn!("vehicle {}: {e}", v.id);
                            Vec::new()
                        }
                    };
                let (est, tru) = timed_tracks(&rows, &f.report.true_trajectory, v.launch_s);
                all_truth &= !tru.is_empty();
                est_tracks.push(est);
                true_tracks.push(tru);
                flown_xy.push(f.trajectory.clone());
                vehicles.push(VehicleFlown {
                    id: v.id,
                    sysid,
                    dock: v.dock,
                    out: format!("v{}", v.id),
                    verdict: f.verdict.clone(),
                    exit_code: f.code,
                    completed: matches!(f.report.ending, Ending::Completed),
                    launch_s: v.launch_s,
                    reversed: v.reversed,
                    mission_time_s: f.report.mission_time_s,
                    planned_time_s: v.time_s,
                    coverage: f.report.coverage,
                    coverage_true: f.report.coverage_true,
                    max_error_ratio: f.report.max_error_ratio,
                    funnel_violations: f.report.funnel_violations,
                });
            }
            Err(e) => {
                all_truth = false;
                est_tracks.push(Vec::new());
                true_tracks.push(Vec::new());
                flown_xy.push(Vec::new());
                vehicles.push(VehicleFlown {
                    id: v.id,
                    sysid,
                    dock: v.dock,
                    out: format!("v{}", v.id),
                    verdict: format!("NOT STARTED: {e:#}"),
                    exit_code: 1,
                    completed: false,
                    launch_s: v.launch_s,
                    reversed: v.reversed,
                    mission_time_s: 0.0,
                    planned_time_s: v.time_s,
                    coverage: 0.0,
                    coverage_true: None,
                    max_error_ratio: 0.0,
                    funnel_violations: 0,
                });
            }
        }
    }
    let xy = |t: &TimedTrack| t.iter().map(|s| s.1).collect::<Vec<_>>();
    let est_xy: Vec<Vec<[f64; 2]>> = est_tracks.iter().map(xy).collect();
    let tru_xy: Vec<Vec<[f64; 2]>> = true_tracks.iter().map(xy).collect();
    let refs = |v: &[Vec<[f64; 2]>]| -> Vec<Vec<[f64; 2]>> {
        v.iter()
            .map(|t| {
                report::decimate(t, r / 10.0)
                    .into_iter()
                    .map(|c| [c.x, c.y])
                    .collect()
            })
            .collect()
    };
    let (est_d, tru_d) = (refs(&est_xy), refs(&tru_xy));
    let coverage = union_coverage(
        &water,
        &est_d.iter().map(|t| t.as_slice()).collect::<Vec<_>>(),
        r,
    )
    .unwrap_or(0.0);
    let coverage_true = if all_truth {
        union_coverage(
            &water,
            &tru_d.iter().map(|t| t.as_slice()).collect::<Vec<_>>(),
            r,
        )
    } else {
        None
    };
    let ids: Vec<usize> = fp.vehicles.iter().map(|v| v.id).collect();
    let approach_est = closest_approach(&est_tracks, &ids);
    let (approach, on) = if all_truth {
        (closest_approach(&true_tracks, &ids), "truth")
    } else {
        (approach_est, "estimate")
    };
    let closest_m = approach.map_or(f64::INFINITY, |a| a.distance_m);
    let separation_held = closest_m >= fp.separation_m;
    let makespan_s = vehicles
        .iter()
        .map(|v| v.launch_s + v.mission_time_s)
        .fold(0.0, f64::max);
    let all_completed = vehicles.iter().all(|v| v.completed);
    let funnels_held = vehicles.iter().all(|v| v.funnel_violations == 0);
    let mut verdict = String::new();
    if !separation_held {
        let a = approach.expect("a broken separation has an approach");
        verdict.push_str(&format!(
            "SEPARATION BROKEN: vehicles {} and {} came {:.2} m apart at {:.0} s (separation {:.1} m); ",
            a.vehicles[0], a.vehicles[1], a.distance_m, a.t_s, fp.separation_m
        ));
    }
    let failed: Vec<String> = vehicles
        .iter()
        .filter(|v| v.exit_code != 0)
        .map(|v| format!("vehicle {}: {}", v.id, v.verdict))
        .collect();
    if failed.is_empty() {
        verdict.push_str("all vehicles completed, funnels held");
    } else {
        verdict.push_str(&failed.join("; "));
    }
    if separation_held {
        verdict.push_str(", separation held");
    }
    let planned_coverage = fp.coverage;
    let rep = FleetReport {
        workspace: fp.workspace.name.clone(),
        num_vehicles: n,
        vehicles,
        coverage,
        coverage_true,
        planned_coverage,
        makespan_s,
        planned_makespan_s: fp.makespan_s,
        single_vehicle_time_s: fp.single_vehicle_time_s,
        longest_dock_transit_s: fp.longest_dock_transit_s,
        makespan_goal_s: fp.makespan_goal_s,
        separation_m: fp.separation_m,
        closest_approach_m: closest_m,
        closest_approach_on: on.into(),
        closest_approach: approach,
        closest_approach_estimate_m: approach_est.map_or(f64::INFINITY, |a| a.distance_m),
        planned_closest_approach_m: fp.closest_approach_m,
        separation_held,
        all_completed: all_completed && funnels_held,
        verdict: verdict.clone(),
    };
    write_json(&out.join("report.json"), &rep)?;
    let planned: Vec<Vec<[f64; 2]>> = plans.iter().map(|p| p.path.clone()).collect();
    let svg_path = out.join("report.svg");
    crate::output::atomic::write(&svg_path, fleet_svg(&water, &rep, &planned, &flown_xy))
        .with_context(|| format!("cannot write {}", svg_path.display()))?;
    let truth = coverage_true.map_or(String::new(), |c| format!(" (true {c:.3})"));
    say(&format!(
        "{}: fleet of {n}: {verdict}; makespan {:.0} s (planned {:.0}, goal {:.0}), union coverage {:.3}{truth} (planned {:.3}), closest approach {:.2} m on the {on} (separation {:.1} m); report {}",
        rep.workspace,
        rep.makespan_s,
        rep.planned_makespan_s,
        rep.makespan_goal_s,
        rep.coverage,
        rep.planned_coverage,
        rep.closest_approach_m,
        rep.separation_m,
        svg_path.display()
    ));
    let worst = rep.vehicles.iter().map(|v| v.exit_code).max().unwrap_or(0);
    Ok(if !separation_held {
        worst.max(2)
    } else {
        worst
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sortie_choice_is_a_number_or_next() {
        assert_eq!(sortie_choice("3"), Ok(SortieChoice::Index(3)));
        assert_eq!(sortie_choice("next"), Ok(SortieChoice::Next));
        assert!(sortie_choice("0").unwrap_err().contains("sortie number"));
        assert!(sortie_choice("-1").is_err());
    }

    #[test]
    fn a_reversed_plan_flies_the_same_legs_backwards() {
        let ws = planner::types::Workspace {
            name: "box".into(),
            footprint_m: 1.0,
            polygon: geo::Rect::new((0.0, 0.0), (4.0, 6.0)).to_polygon(),
            origin: None,
            source: String::new(),
            boundary_open_water: false,
        };
        let plan =
            planner::pipeline::plan(&ws, &planner::pipeline::PlanOptions::default()).unwrap();
        let r = reversed(&plan);
        assert_eq!(r.path.first(), plan.path.last());
        assert_eq!(r.legs.len(), plan.legs.len());
        for (a, b) in r.legs.iter().zip(plan.legs.iter().rev()) {
            assert_eq!(a.kind, b.kind);
            assert_eq!(r.path[a.start], plan.path[b.end]);
            assert_eq!(r.path[a.end], plan.path[b.start]);
            if let (Some(x), Some(y)) = (a.dir, b.dir) {
                assert_ne!(x, y, "a sweep is flown the other way");
            }
        }
        assert_eq!(reversed(&r).path, plan.path);
    }
}
