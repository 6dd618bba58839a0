//! `planner survey-bench`: plans each survey workspace in its own process and tabulates
//! the planning time by stage and the peak memory (issue 19, item 4: 0.25 / 1 / 4 /
//! 10 km²). A process per workspace, because peak memory (`VmHWM`) is per process.

use anyhow::{Context, bail};
use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Workspaces to plan (default: params/workspaces/survey-{0.25km2,1km2,4km2,10km2}.toml,
    /// relative to the current folder: run it from the repository root).
    pub workspaces: Vec<PathBuf>,
    /// A TOML file whose `[planner]` section sets the planner options.
    #[arg(long, value_name = "FILE")]
    pub params: Option<PathBuf>,
    /// Print the rows as JSON.
    #[arg(long)]
    pub json: bool,
}

/// One workspace's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Row {
    pub workspace: String,
    pub area_km2: f64,
    pub sweeps: u64,
    pub path_km: f64,
    pub tour_cost_m: f64,
    /// Wall time of the whole `planner plan` process, seconds.
    pub wall_s: f64,
    /// Stage times from plan.json `timings_ms`, seconds.
    pub decomposition_s: f64,
    pub transition_costs_s: f64,
    pub gtsp_s: f64,
    pub path_s: f64,
    pub peak_memory_mb: f64,
}

const DEFAULT: [&str; 4] = [
    "params/workspaces/survey-0.25km2.toml",
    "params/workspaces/survey-1km2.toml",
    "params/workspaces/survey-4km2.toml",
    "params/workspaces/survey-10km2.toml",
];

pub fn run(a: Args) -> anyhow::Result<()> {
    let files: Vec<PathBuf> = if a.workspaces.is_empty() {
        DEFAULT.iter().map(PathBuf::from).collect()
    } else {
        a.workspaces.clone()
    };
    for f in &files {
        if !f.is_file() {
            bail!(
                "{}: no such workspace (run from the repository root, or name the files)",
                f.display()
            );
        }
    }
    let exe = std::env::current_exe().context("finding the planner binary")?;
    let dir = std::env::temp_dir().join(format!("planner-survey-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut rows = Vec::new();
    for f in &files {
        let out = dir.join("plan.json");
        let mut cmd = Command::new(&exe);
        cmd.arg("--quiet").arg("plan").arg(f).arg("--out").arg(&out);
        if let Some(p) = &a.params {
            cmd.arg("--params").arg(p);
        }
        let t0 = Instant::now();
        let o = cmd
            .output()
            .with_context(|| format!("running planner plan {}", f.display()))?;
        let wall_s = t0.elapsed().as_secs_f64();
        if !o.status.success() {
            bail!(
                "planner plan {} failed: {}",
                f.display(),
                String::from_utf8_lossy(&o.stderr)
            );
        }
        let stdout = String::from_utf8_lossy(&o.stdout);
        let peak_memory_mb = stdout
            .lines()
            .find_map(|l| l.trim().strip_prefix("peak memory "))
            .and_then(|r| r.trim_end_matches(" MB").parse::<f64>().ok())
            .unwrap_or(f64::NAN);
        let p: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(&out).with_context(|| format!("reading {}", out.display()))?,
        )?;
        let t = |k: &str| p["timings_ms"][k].as_f64().unwrap_or(0.0) / 1e3;
        let ring = |r: &serde_json::Value| -> f64 {
            let v: Vec<[f64; 2]> = serde_json::from_value(r.clone()).unwrap_or_default();
            let n = v.len();
            (0..n)
                .map(|i| v[i][0] * v[(i + 1) % n][1] - v[(i + 1) % n][0] * v[i][1])
                .sum::<f64>()
                .abs()
                / 2.0
        };
        let water = ring(&p["workspace"]["boundary"])
            - p["workspace"]["obstacles"]
                .as_array()
                .map_or(0.0, |o| o.iter().map(ring).sum());
        rows.push(Row {
            workspace: p["workspace"]["name"].as_str().unwrap_or("?").to_string(),
            area_km2: water / 1e6,
            sweeps: p["num_sweeps"].as_u64().unwrap_or(0),
            path_km: p["path_length_m"].as_f64().unwrap_or(0.0) / 1e3,
            tour_cost_m: p["tour_cost_m"].as_f64().unwrap_or(0.0),
            wall_s,
            decomposition_s: t("decomposition"),
            transition_costs_s: t("transition_costs"),
            gtsp_s: t("gtsp"),
            path_s: t("path"),
            peak_memory_mb,
        });
    }
    let _ = std::fs::remove_dir_all(&dir);
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", table(&rows));
    }
    Ok(())
}

/// The rows as a Markdown table.
pub fn table(rows: &[Row]) -> String {
    let mut s = String::from(
        "| workspace | water km² | sweeps | path km | tour cost m | wall s | decomposition s | transition costs s | GTSP s | path s | peak MB |\n\
         |---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n",
    );
    for r in rows {
        s += &format!(
            "| {} | {:.2} | {} | {:.1} | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} |\n",
            r.workspace,
            r.area_km2,
            r.sweeps,
            r.path_km,
            r.tour_cost_m,
            r.wall_s,
            r.decomposition_s,
            r.transition_costs_s,
            r.gtsp_s,
            r.path_s,
            r.peak_memory_mb
        );
    }
    s
}
