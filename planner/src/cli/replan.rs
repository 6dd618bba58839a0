//! `planner replan` (the rest of a survey, from where the vehicle is, round discovered
//! obstacles → a new plan.json) and `planner replan-trials` (offline flights through
//! seeded worlds of hidden obstacles, against the oracle).

use crate::pipeline::PlanOptions;
use crate::replan::offline::{self, TrialOptions, WorldOptions};
use crate::replan::{
    DiscoveredObstacle, ReplanOptions, Survey, SurveyState, replan, svg as replan_svg,
};
use crate::types::{Plan, Point};
use anyhow::{Context, bail};
use serde::Deserialize;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(Debug, clap::Args)]
pub struct ReplanArgs {
    /// The survey's plan.json (the first plan: a replan is always of the whole survey).
    pub plan: PathBuf,
    /// The track flown so far: the companion's control.csv (columns x_m, y_m) or a JSON
    /// array of [x, y]; without it nothing counts as covered.
    #[arg(long, value_name = "FILE")]
    pub track: Option<PathBuf>,
    /// The vehicle's position `x,y`, metres (default: the track's last point).
    #[arg(long, value_name = "X,Y", value_parser = super::plan::parse_pair, allow_hyphen_values = true)]
    pub at: Option<[f64; 2]>,
    /// The vehicle's heading, degrees from north towards east.
    #[arg(long, value_name = "DEG", allow_hyphen_values = true)]
    pub heading: Option<f64>,
    /// Discovered obstacles: TOML `[[obstacle]]` tables with `ring = [[x, y], ...]` and
    /// `clearance_m`, or the same as JSON; a top-level `clearance_m` is the default.
    #[arg(long, value_name = "FILE")]
    pub obstacles: Option<PathBuf>,
    /// Clearance of every obstacle, metres (overrides the file's).
    #[arg(long, value_name = "M")]
    pub clearance: Option<f64>,
    /// A TOML file whose `[planner]` section holds the options the survey was planned
    /// with and whose `[replan]` section the replan's (default: params/planner/default.toml's
    /// values, compiled in).
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Length of the old path still to fly, metres, for the report.
    #[arg(long, value_name = "M")]
    pub remaining: Option<f64>,
    /// Where to write the new plan (plan.json format: `companion run --plan` flies it).
    #[arg(long, value_name = "FILE", default_value = "replan.json")]
    pub out: PathBuf,
    /// Also write the replan's report (lengths, areas, cut-off water, time) as JSON.
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// Also draw it: covered water, obstacles, cut-off water, abandoned and new path.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Print the report JSON on stdout instead of the summary.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct TrialArgs {
    /// Workspace file (as for `planner plan`).
    pub workspace: PathBuf,
    /// Seeds of the worlds, `A..B` (inclusive) or one number.
    #[arg(long, value_name = "A..B", default_value = "1..20")]
    pub seeds: String,
    /// Hidden obstacles per world.
    #[arg(long, value_name = "N", default_value_t = 3)]
    pub count: usize,
    /// Clearance the seen obstacles are grown by, metres.
    #[arg(long, value_name = "M", default_value_t = TrialOptions::default().clearance_m)]
    pub clearance: f64,
    /// Range at which an obstacle is seen, metres.
    #[arg(long, value_name = "M", default_value_t = TrialOptions::default().sonar_range_m)]
    pub range: f64,
    /// Dock `x,y`, metres (default: the origin, the missions' dock).
    #[arg(long, value_name = "X,Y", value_parser = super::plan::parse_pair, allow_hyphen_values = true)]
    pub start: Option<[f64; 2]>,
    /// `[planner]` and `[replan]` options, as for `planner replan`.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Print one JSON object per world instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Draw each flight (flown track, hidden obstacles, replans) into this folder.
    #[arg(long, value_name = "DIR")]
    pub svg: Option<PathBuf>,
}

/// Options of a replan: `[planner]` and `[replan]` of `params`, else the defaults.
fn options(params: Option<&Path>) -> anyhow::Result<(PlanOptions, ReplanOptions)> {
    match params {
        Some(p) => Ok((
            PlanOptions::from_toml_file(p)?,
            ReplanOptions::from_toml_file(p)?,
        )),
        None => Ok((PlanOptions::default(), ReplanOptions::default())),
    }
}

/// A track file: the companion's control.csv (x_m, y_m columns) or a JSON [[x, y], ...].
pub fn read_track(path: &Path) -> anyhow::Result<Vec<Point>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file = path.display();
    let is_json =
        path.extension().is_some_and(|e| e == "json") || text.trim_start().starts_with('[');
    let pts: Vec<[f64; 2]> = if is_json {
        serde_json::from_str(&text)
            .with_context(|| format!("{file}: not a JSON array of [x, y] points"))?
    } else {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next().with_context(|| format!("{file}: empty"))?;
        let cols: Vec<&str> = header.split(',').map(str::trim).collect();
        let col = |name: &str| {
            cols.iter()
                .position(|c| *c == name)
                .with_context(|| format!("{file}: line 1: no `{name}` column in the header"))
        };
        let (xi, yi) = (col("x_m")?, col("y_m")?);
        let mut out = Vec::new();
        for (i, line) in lines {
            let f: Vec<&str> = line.split(',').collect();
            let get = |k: usize, name: &str| -> anyhow::Result<f64> {
                let s = f
                    .get(k)
                    .with_context(|| format!("{file}: line {}: no `{name}` field", i + 1))?;
                s.trim().parse::<f64>().with_context(|| {
                    format!(
                        "{file}: line {}: `{name}` = `{}` is not a number",
                        i + 1,
                        s.trim()
                    )
                })
            };
            out.push([get(xi, "x_m")?, get(yi, "y_m")?]);
        }
        out
    };
    for (i, p) in pts.iter().enumerate() {
        if !(p[0].is_finite() && p[1].is_finite()) {
            bail!("{file}: point {i} is not finite ({}, {})", p[0], p[1]);
        }
    }
    Ok(pts
        .into_iter()
        .map(|p| Point { x: p[0], y: p[1] })
        .collect())
}

/// An obstacle as written in an obstacles file: the clearance may come from the file's
/// top level or `--clearance`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileObstacle {
    ring: Vec<[f64; 2]>,
    #[serde(default)]
    clearance_m: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileObstacles {
    #[serde(default)]
    clearance_m: Option<f64>,
    #[serde(default)]
    obstacle: Vec<FileObstacle>,
}

/// Reads an obstacles file (TOML, or JSON by extension or a leading `{`).
pub fn read_obstacles(
    path: &Path,
    clearance_override: Option<f64>,
) -> anyhow::Result<Vec<DiscoveredObstacle>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let file = path.display();
    let parsed: FileObstacles =
        if path.extension().is_some_and(|e| e == "json") || text.trim_start().starts_with('{') {
            serde_json::from_str(&text)
                .with_context(|| format!("{file}: not a valid obstacles JSON"))?
        } else {
            toml::from_str(&text).with_context(|| format!("{file}: not a valid obstacles TOML"))?
        };
    parsed
        .obstacle
        .into_iter()
        .enumerate()
        .map(|(i, o)| {
            let clearance_m = clearance_override
                .or(o.clearance_m)
                .or(parsed.clearance_m)
                .with_context(|| {
                    format!(
                        "{file}: obstacle {i}: no clearance_m (give it, a top-level clearance_m, \
                         or --clearance)"
                    )
                })?;
            Ok(DiscoveredObstacle {
                ring: o.ring,
                clearance_m,
            })
        })
        .collect()
}

fn write(path: &Path, text: &str) -> anyhow::Result<()> {
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Lines on stdout; a closed pipe ends the output quietly.
fn say(lines: &[String]) {
    let mut out = std::io::stdout().lock();
    for l in lines {
        if writeln!(out, "{l}").is_err() {
            return;
        }
    }
}

pub fn run_replan(a: ReplanArgs) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(&a.plan)
        .with_context(|| format!("reading {}", a.plan.display()))?;
    let plan: Plan = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a plan.json", a.plan.display()))?;
    let (popts, ropts) = options(a.params.as_deref())?;
    let survey = Survey::from_plan(&plan, &popts)?;
    let track = match &a.track {
        Some(t) => read_track(t)?,
        None => Vec::new(),
    };
    let position = match (a.at, track.last()) {
        (Some([x, y]), _) => Point { x, y },
        (None, Some(p)) => *p,
        (None, None) => {
            bail!("give the vehicle's position (--at X,Y) or the track flown (--track)")
        }
    };
    let obstacles = match &a.obstacles {
        Some(f) => read_obstacles(f, a.clearance)?,
        None => Vec::new(),
    };
    let heading_rad = a.heading.map(f64::to_radians);
    let state = SurveyState {
        track: &track,
        position,
        heading_rad,
        obstacles: &obstacles,
        remaining_old_m: a.remaining,
    };
    let r = replan(&survey, &state, &ropts)?;
    write(&a.out, &serde_json::to_string_pretty(&r.plan)?)?;
    let report = serde_json::to_string_pretty(&r.report)?;
    if let Some(f) = &a.report {
        write(f, &report)?;
    }
    if let Some(f) = &a.svg {
        let old: Vec<Point> = plan
            .path
            .iter()
            .map(|p| Point { x: p[0], y: p[1] })
            .collect();
        write(f, &replan_svg(&survey, &r, &state, Some(&old)))?;
    }
    if a.json {
        say(&[report]);
        return Ok(());
    }
    let rep = &r.report;
    let ar = &rep.areas;
    let mut lines = vec![
        format!(
            "replanned {} from ({:.2}, {:.2}) round {} discovered obstacle(s): {} sweeps ({} edge passes), {:.1} m to {} ({:.2}, {:.2}){}",
            survey.workspace.name,
            position.x,
            position.y,
            obstacles.len(),
            rep.num_sweeps,
            rep.num_edge_passes,
            rep.remaining_new_m,
            if survey.end.is_some() {
                "the end"
            } else {
                "the dock"
            },
            survey.path_end().x,
            survey.path_end().y,
            rep.remaining_old_m.map_or(String::new(), |m| format!(
                " (the old path had {m:.1} m left)"
            ))
        ),
        format!(
            "  water {:.1} m²: covered {:.1}, to sweep {:.1}, left (slivers, scraps) {:.1}, unreachable {:.1} (cut off by the obstacles {:.1} in {} piece(s)), lost to the grown obstacles {:.1}",
            ar.water_m2,
            ar.covered_m2,
            ar.planned_m2,
            ar.left_m2,
            ar.unreachable_m2,
            ar.cut_off_m2,
            rep.cut_off.len(),
            ar.water_m2 - ar.known_water_m2
        ),
        format!(
            "  coverage of the reachable water: {:.4} now, {:.4} once the new plan is flown; planned in {:.0} ms",
            rep.coverage_reachable_now, rep.coverage_reachable_planned, rep.planning_time_ms
        ),
    ];
    lines.extend(rep.notes.iter().map(|n| format!("  note: {n}")));
    let mut wrote = format!("  wrote {}", a.out.display());
    for f in [&a.report, &a.svg].into_iter().flatten() {
        wrote.push_str(&format!(", {}", f.display()));
    }
    lines.push(wrote);
    say(&lines);
    Ok(())
}

/// `A..B` or `N`.
fn parse_seeds(s: &str) -> anyhow::Result<Vec<u64>> {
    let bad = || format!("--seeds: expected `A..B` or a number, got `{s}`");
    if let Some((a, b)) = s.split_once("..") {
        let a: u64 = a.trim().parse().with_context(bad)?;
        let b: u64 = b.trim().parse().with_context(bad)?;
        if b < a {
            bail!("--seeds: `{s}` is empty (B < A)");
        }
        Ok((a..=b).collect())
    } else {
        Ok(vec![s.trim().parse().with_context(bad)?])
    }
}

fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() - 1) as f64 * q).round() as usize]
}

pub fn run_trials(a: TrialArgs, quiet: bool) -> anyhow::Result<()> {
    let _ = quiet;
    let ws = crate::workspace::load(&a.workspace, &Default::default())?.workspace;
    let (mut popts, ropts) = options(a.params.as_deref())?;
    popts.start = Some(a.start.unwrap_or([0.0, 0.0]));
    let plan = crate::pipeline::plan(&ws, &popts)?;
    let survey = Survey::new(&ws, &popts, &plan);
    let wo = WorldOptions {
        count: a.count,
        ..WorldOptions::default()
    };
    let topts = TrialOptions {
        clearance_m: a.clearance,
        sonar_range_m: a.range,
        ..TrialOptions::default()
    };
    let mut ratios = Vec::new();
    let mut times = Vec::new();
    let mut coverages = Vec::new();
    let mut lines = Vec::new();
    if !a.json {
        lines.push(format!(
            "{}: plan {:.1} m; {} hidden obstacle(s) of {}–{} m on the path, clearance {} m, seen at {} m",
            ws.name, plan.path_length_m, a.count, wo.min_across_m, wo.max_across_m, a.clearance, a.range
        ));
        lines.push(
            "| seed | replans | flown m | oracle m | flown / oracle | coverage of reachable | cut off m² | replan ms (max) |"
                .into(),
        );
        lines.push("|---:|---:|---:|---:|---:|---:|---:|---:|".into());
    }
    for seed in parse_seeds(&a.seeds)? {
        let hidden = offline::hidden_obstacles(&survey, &plan, &wo, seed)?;
        let t = offline::fly(&survey, &plan, &hidden, &topts, &ropts)
            .with_context(|| format!("seed {seed}"))?;
        let ms: Vec<f64> = t
            .replans
            .iter()
            .map(|e| e.report.planning_time_ms)
            .collect();
        times.extend(&ms);
        ratios.push(t.length_ratio());
        coverages.push(t.coverage_reachable);
        if let Some(dir) = &a.svg {
            let mut c = crate::svg::SvgCanvas::new(&survey.workspace.polygon)
                .title(&format!(
                    "{} seed {seed}: {} replans, flown {:.0} m = {:.3} × oracle",
                    ws.name,
                    t.replans.len(),
                    t.flown_length_m,
                    t.length_ratio()
                ))
                .areas(&hidden, "#5a1010", 0.9, "hidden obstacles")
                .polyline(
                    &t.oracle
                        .path
                        .iter()
                        .map(|p| Point { x: p[0], y: p[1] })
                        .collect::<Vec<_>>(),
                    crate::svg::Style::new("#7f7f7f", 1.0)
                        .dashed("2 3")
                        .label("oracle"),
                )
                .polyline(&t.flown, crate::svg::Style::trajectory());
            for e in &t.replans {
                c = c.marker(
                    Point {
                        x: e.at[0],
                        y: e.at[1],
                    },
                    "R",
                );
            }
            write(&dir.join(format!("{}-{seed}.svg", ws.name)), &c.render())?;
        }
        if a.json {
            lines.push(serde_json::to_string(&serde_json::json!({
                "workspace": ws.name,
                "seed": seed,
                "replans": t.replans.len(),
                "flown_m": t.flown_length_m,
                "oracle_m": t.oracle.path_length_m,
                "ratio": t.length_ratio(),
                "coverage_reachable": t.coverage_reachable,
                "cut_off_m2": t.cut_off_m2,
                "replan_ms": ms,
            }))?);
        } else {
            lines.push(format!(
                "| {seed} | {} | {:.1} | {:.1} | {:.3} | {:.4} | {:.1} | {:.0} |",
                t.replans.len(),
                t.flown_length_m,
                t.oracle.path_length_m,
                t.length_ratio(),
                t.coverage_reachable,
                t.cut_off_m2 + 0.0,
                ms.iter().cloned().fold(0.0, f64::max)
            ));
        }
    }
    if !a.json {
        ratios.sort_by(f64::total_cmp);
        times.sort_by(f64::total_cmp);
        coverages.sort_by(f64::total_cmp);
        lines.push(format!(
            "flown / oracle: min {:.3}, median {:.3}, max {:.3}; coverage of reachable water: min {:.4}; replan time over {} replans: p50 {:.0} ms, max {:.0} ms",
            quantile(&ratios, 0.0),
            quantile(&ratios, 0.5),
            quantile(&ratios, 1.0),
            quantile(&coverages, 0.0),
            times.len(),
            quantile(&times, 0.5),
            quantile(&times, 1.0)
        ));
    }
    say(&lines);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tracks_read_from_control_csv_and_json_and_bad_lines_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let csv = dir.path().join("control.csv");
        std::fs::write(&csv, "t_s,x_m,y_m,z_m\n0,1.5,2,0\n0.05,1.6,2.1,0\n").unwrap();
        let t = read_track(&csv).unwrap();
        assert_eq!(t, vec![Point { x: 1.5, y: 2.0 }, Point { x: 1.6, y: 2.1 }]);
        let json = dir.path().join("t.json");
        std::fs::write(&json, "[[0, 0], [3, 4]]").unwrap();
        assert_eq!(read_track(&json).unwrap().len(), 2);
        std::fs::write(&csv, "t_s,x_m,y_m\n0,1,2\n1,abc,2\n").unwrap();
        let e = format!("{:#}", read_track(&csv).unwrap_err());
        assert!(
            e.contains("line 3") && e.contains("x_m") && e.contains("abc"),
            "{e}"
        );
        std::fs::write(&csv, "t_s,north,east\n0,1,2\n").unwrap();
        let e = format!("{:#}", read_track(&csv).unwrap_err());
        assert!(e.contains("no `x_m` column"), "{e}");
    }

    #[test]
    fn obstacle_files_take_a_default_clearance_and_reject_unknown_keys() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("o.toml");
        std::fs::write(
            &f,
            "clearance_m = 0.4\n[[obstacle]]\nring = [[0, 0], [1, 0], [1, 1]]\n\
             [[obstacle]]\nring = [[5, 5]]\nclearance_m = 1.0\n",
        )
        .unwrap();
        let o = read_obstacles(&f, None).unwrap();
        assert_eq!(o.len(), 2);
        assert_eq!((o[0].clearance_m, o[1].clearance_m), (0.4, 1.0));
        assert!(
            read_obstacles(&f, Some(0.7))
                .unwrap()
                .iter()
                .all(|o| o.clearance_m == 0.7)
        );
        std::fs::write(&f, "[[obstacle]]\nring = [[0, 0]]\n").unwrap();
        let e = format!("{:#}", read_obstacles(&f, None).unwrap_err());
        assert!(e.contains("obstacle 0") && e.contains("clearance_m"), "{e}");
        std::fs::write(&f, "[[obstacle]]\nring = [[0, 0]]\nheight = 2\n").unwrap();
        let e = format!("{:#}", read_obstacles(&f, Some(0.5)).unwrap_err());
        assert!(e.contains("o.toml") && e.contains("height"), "{e}");
    }

    #[test]
    fn seed_ranges_parse() {
        assert_eq!(parse_seeds("1..3").unwrap(), vec![1, 2, 3]);
        assert_eq!(parse_seeds("7").unwrap(), vec![7]);
        assert!(parse_seeds("3..1").is_err() && parse_seeds("x").is_err());
    }
}
