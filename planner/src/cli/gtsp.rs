//! `planner gtsp` (solve one GTSPLIB file) and `planner bench` (the gap table over a
//! folder of GTSPLIB instances with known optima).

use crate::gtsp::{self, GtspInstance, SolveOptions, TourSolver, tsplib};
use anyhow::{Context, bail};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// GTSPLIB file (TSPLIB header with GTSP_SETS and GTSP_SET_SECTION).
    pub file: PathBuf,
    /// Print JSON with the tour (1-based node ids, as in TSPLIB) and its cost.
    #[arg(long)]
    pub json: bool,
    /// Search time limit, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub time_limit: f64,
    /// Random seed: the same seed gives the same tour when the search ends before the limit.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Folder with *.gtsp files and optima.tsv (default: shared/gtsplib next to the repository).
    pub dir: Option<PathBuf>,
    /// Time limit per instance, seconds (each run also stops at the known optimum).
    #[arg(long, default_value_t = 10.0)]
    pub time_limit: f64,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Print the table as JSON.
    #[arg(long)]
    pub json: bool,
    /// Only these instances (comma-separated names, e.g. 40d198,89pcb442).
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

fn limit(secs: f64) -> anyhow::Result<Duration> {
    if !(secs.is_finite() && secs > 0.0) {
        bail!("--time-limit must be a positive number of seconds, got {secs}");
    }
    Ok(Duration::from_secs_f64(secs))
}

fn show_progress(quiet: bool) -> bool {
    !quiet && std::io::stderr().is_terminal()
}

pub fn run(a: Args, quiet: bool) -> anyhow::Result<()> {
    let inst = tsplib::read(&a.file)?;
    let opts = SolveOptions {
        seed: a.seed,
        time_limit: limit(a.time_limit)?,
        target_cost: None,
        progress: show_progress(quiet),
    };
    let t0 = Instant::now();
    let tour = gtsp::solve(&inst, &opts);
    let secs = t0.elapsed().as_secs_f64();
    inst.check_tour(&tour.nodes)
        .context("solver returned an invalid tour")?;
    if a.json {
        let v = serde_json::json!({
            "name": inst.name,
            "nodes": inst.n,
            "clusters": inst.clusters.len(),
            "cost": tour.cost,
            "time_s": secs,
            "seed": a.seed,
            "tour": tour.nodes.iter().map(|v| v + 1).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!(
            "{}: cost {} ({} nodes, {} clusters) in {secs:.3} s",
            inst.name,
            tour.cost,
            inst.n,
            inst.clusters.len()
        );
    }
    Ok(())
}

/// One row of the bench table.
#[derive(Debug, serde::Serialize)]
struct Row {
    instance: String,
    nodes: usize,
    clusters: usize,
    optimum: f64,
    found: f64,
    gap_pct: f64,
    time_s: f64,
}

/// `shared/gtsplib` in an ancestor of the repository (or of the working directory).
fn default_dir() -> anyhow::Result<PathBuf> {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let cwd = std::env::current_dir().unwrap_or_default();
    repo.ancestors()
        .chain(cwd.ancestors())
        .map(|a| a.join("shared/gtsplib"))
        .find(|p| p.join("optima.tsv").is_file())
        .context("no shared/gtsplib/optima.tsv found next to the repository; give DIR")
}

/// `instance → optimum` from optima.tsv (header line first, tab-separated).
fn read_optima(path: &Path) -> anyhow::Result<Vec<(String, f64)>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate().skip(1) {
        if l.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = l.split('\t').collect();
        let opt = f.get(3).and_then(|s| s.trim().parse::<f64>().ok());
        match (f.first(), opt) {
            (Some(name), Some(o)) => out.push((name.trim().to_string(), o)),
            _ => bail!(
                "{}:{}: expected `instance<TAB>nodes<TAB>clusters<TAB>optimum…`",
                path.display(),
                i + 1
            ),
        }
    }
    Ok(out)
}

pub fn run_bench(a: BenchArgs, quiet: bool) -> anyhow::Result<()> {
    let dir = match a.dir {
        Some(d) => d,
        None => default_dir()?,
    };
    let time_limit = limit(a.time_limit)?;
    let mut optima = read_optima(&dir.join("optima.tsv"))?;
    if !a.only.is_empty() {
        for o in &a.only {
            if !optima.iter().any(|(n, _)| n == o) {
                bail!("--only: no instance `{o}` in {}/optima.tsv", dir.display());
            }
        }
        optima.retain(|(n, _)| a.only.contains(n));
    }
    let mut insts: Vec<(GtspInstance, f64)> = Vec::new();
    for (name, opt) in &optima {
        let mut inst = tsplib::read(&dir.join(format!("{name}.gtsp")))?;
        // The file's NAME may differ from its file name (`113pa561.tsp`, `40kroA200`).
        inst.name.clone_from(name);
        insts.push((inst, *opt));
    }
    insts.sort_by_key(|(i, _)| (i.clusters.len(), i.n));
    let pb = show_progress(quiet).then(|| {
        let pb = indicatif::ProgressBar::new(insts.len() as u64);
        pb.set_style(
            indicatif::ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
                .expect("valid template"),
        );
        pb
    });
    let mut rows = Vec::new();
    for (inst, opt) in &insts {
        if let Some(pb) = &pb {
            pb.set_message(inst.name.clone());
        }
        let opts = SolveOptions {
            seed: a.seed,
            time_limit,
            target_cost: Some(*opt),
            progress: false,
        };
        let t0 = Instant::now();
        // Runs end at the optimum or the time limit, not by the stall rule.
        let solver = gtsp::AlnsSolver {
            stall_iterations: Some(usize::MAX),
        };
        let tour = solver.solve(inst, &opts);
        let secs = t0.elapsed().as_secs_f64();
        inst.check_tour(&tour.nodes)
            .with_context(|| format!("{}: solver returned an invalid tour", inst.name))?;
        rows.push(Row {
            instance: inst.name.clone(),
            nodes: inst.n,
            clusters: inst.clusters.len(),
            optimum: *opt,
            found: tour.cost,
            gap_pct: 100.0 * (tour.cost - opt) / opt,
            time_s: secs,
        });
        if let Some(pb) = &pb {
            pb.inc(1);
        }
    }
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    let k = rows.len().max(1) as f64;
    let mean_gap = rows.iter().map(|r| r.gap_pct).sum::<f64>() / k;
    let solved = rows.iter().filter(|r| r.found <= r.optimum + 1e-9).count();
    let total_s: f64 = rows.iter().map(|r| r.time_s).sum();
    if a.json {
        let v = serde_json::json!({
            "time_limit_s": a.time_limit,
            "seed": a.seed,
            "rows": rows,
            "mean_gap_pct": mean_gap,
            "solved_to_optimum": solved,
            "instances": rows.len(),
            "total_time_s": total_s,
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
        return Ok(());
    }
    println!(
        "{:<12} {:>6} {:>8} {:>10} {:>10} {:>7} {:>7}",
        "instance", "nodes", "clusters", "optimum", "found", "gap %", "time s"
    );
    for r in &rows {
        println!(
            "{:<12} {:>6} {:>8} {:>10} {:>10} {:>7.3} {:>7.2}",
            r.instance, r.nodes, r.clusters, r.optimum, r.found, r.gap_pct, r.time_s
        );
    }
    println!(
        "mean gap {mean_gap:.3} %, optimum found on {solved}/{} ({:.0} %), total {total_s:.1} s \
         (limit {} s each, seed {})",
        rows.len(),
        100.0 * solved as f64 / k,
        a.time_limit,
        a.seed
    );
    Ok(())
}
