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
    #[command(flatten)]
    pub budget: BudgetArgs,
}

/// The search's budget: deterministic iterations, and an optional wall-clock safety cap.
#[derive(Debug, Clone, clap::Args)]
pub struct BudgetArgs {
    /// Search budget, iterations (default: 500 per cluster). The same seed and budget give
    /// the same tour at any machine load.
    #[arg(long, value_name = "N")]
    pub iterations: Option<usize>,
    /// Outer wall-clock safety cap, seconds (default: none). A search it cuts short
    /// depends on the machine's speed and load.
    #[arg(long, value_name = "S")]
    pub time_limit: Option<f64>,
    /// Random seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl BudgetArgs {
    fn options(&self, inst: &GtspInstance, progress: bool) -> anyhow::Result<SolveOptions> {
        let iterations = self
            .iterations
            .unwrap_or_else(|| gtsp::gtsplib_iterations(inst.clusters.len()));
        if iterations == 0 {
            bail!("--iterations must be at least 1");
        }
        Ok(SolveOptions {
            seed: self.seed,
            iterations,
            time_limit: self.time_limit.map(limit).transpose()?,
            target_cost: None,
            warm_start: None,
            progress,
        })
    }
}

#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// Folder with *.gtsp files and optima.tsv (default: shared/gtsplib next to the repository).
    pub dir: Option<PathBuf>,
    /// The same budget as `planner gtsp`.
    #[command(flatten)]
    pub budget: BudgetArgs,
    /// Stop each run at its known optimum (for time-to-optimum runs; the gap table's
    /// default runs the whole budget, as `planner gtsp` does).
    #[arg(long)]
    pub stop_at_optimum: bool,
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
    let opts = a.budget.options(&inst, show_progress(quiet))?;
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
            "seed": a.budget.seed,
            "iterations": opts.iterations,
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
    iterations: usize,
    gap_pct: f64,
    time_s: f64,
}

/// `shared/gtsplib` in the working directory or one of its ancestors. Never the checkout the
/// binary was built from: an installed binary looks only where it is run.
fn default_dir() -> anyhow::Result<PathBuf> {
    let cwd = std::env::current_dir().context("reading the working directory")?;
    cwd.ancestors()
        .map(|a| a.join("shared/gtsplib"))
        .find(|p| p.join("optima.tsv").is_file())
        .with_context(|| {
            format!(
                "no shared/gtsplib/optima.tsv in {} or above it; give DIR",
                cwd.display()
            )
        })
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
            target_cost: a.stop_at_optimum.then_some(*opt),
            ..a.budget.options(inst, false)?
        };
        let t0 = Instant::now();
        let tour = gtsp::AlnsSolver::default().solve(inst, &opts);
        let secs = t0.elapsed().as_secs_f64();
        inst.check_tour(&tour.nodes)
            .with_context(|| format!("{}: solver returned an invalid tour", inst.name))?;
        rows.push(Row {
            instance: inst.name.clone(),
            nodes: inst.n,
            clusters: inst.clusters.len(),
            optimum: *opt,
            found: tour.cost,
            iterations: opts.iterations,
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
    let max_s = rows.iter().map(|r| r.time_s).fold(0.0, f64::max);
    if a.json {
        let v = serde_json::json!({
            "iterations": a.budget.iterations,
            "time_limit_s": a.budget.time_limit,
            "stop_at_optimum": a.stop_at_optimum,
            "seed": a.budget.seed,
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
        "{:<12} {:>6} {:>8} {:>10} {:>10} {:>7} {:>9} {:>7}",
        "instance", "nodes", "clusters", "optimum", "found", "gap %", "iters", "time s"
    );
    for r in &rows {
        println!(
            "{:<12} {:>6} {:>8} {:>10} {:>10} {:>7.3} {:>9} {:>7.2}",
            r.instance, r.nodes, r.clusters, r.optimum, r.found, r.gap_pct, r.iterations, r.time_s
        );
    }
    println!(
        "mean gap {mean_gap:.3} %, optimum found on {solved}/{} ({:.0} %), total {total_s:.1} s, \
         slowest {max_s:.2} s (budget {}, seed {}{})",
        rows.len(),
        100.0 * solved as f64 / k,
        a.budget
            .iterations
            .map_or("500 iterations per cluster".to_string(), |n| format!(
                "{n} iterations"
            )),
        a.budget.seed,
        if a.stop_at_optimum {
            ", stopped at the optimum"
        } else {
            ""
        }
    );
    Ok(())
}
