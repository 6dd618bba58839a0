//! A finished run in the mission page (`companion report RUN_DIR --serve [ADDR:PORT]`): the
//! same page and assets, fed once from the run folder instead of a flight. The workspace
//! and the plan come from plan.json, the flown track, pose, waypoint, funnel margin and
//! saturation from control.csv (through the same [`LiveFeed::step`] as a flight, so the
//! page shows what it would have shown at the last step), and the verdict, coverage and
//! vehicle time from report.json (the flight's own figures, not recomputed).
//!
//! Read-only: the mission is over. `/api/mission` says so (`finished`), the page hides its
//! controls, and `POST /api/pause|resume|abort` answers 409 `MISSION_OVER`, token or not.
//! control.csv carries no true track: the page shows the estimated one only.

use super::{Live, MissionView, WebHandle};
use crate::mission::outcome::Ending;
use crate::output::csvlog;
use crate::output::report;
use crate::output::verdict::{VerdictFacts, verdict};
use planner::Plan;
use serde::Deserialize;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// What the page reads from report.json (the flight's figures; other fields are left).
#[derive(Debug, Clone, Deserialize)]
pub struct FinishedReport {
    pub ending: Ending,
    pub workspace: String,
    pub coverage: f64,
    #[serde(default)]
    pub coverage_true: Option<f64>,
    pub mission_time_s: f64,
    pub waypoints: usize,
    pub waypoints_done: usize,
    pub funnel_violations: u64,
    pub control_steps: u64,
    pub max_error_ratio: f64,
    #[serde(default)]
    pub contacts: usize,
    #[serde(default)]
    pub replans: Vec<serde_json::Value>,
    #[serde(default = "one")]
    pub coverage_reachable: f64,
    #[serde(default)]
    pub takeovers: Vec<serde_json::Value>,
}

fn one() -> f64 {
    1.0
}

/// A run folder, read and checked.
#[derive(Debug, Clone)]
pub struct FinishedRun {
    pub dir: PathBuf,
    pub report: FinishedReport,
    pub plan: Plan,
    pub rows: Vec<csvlog::ControlRecord>,
    /// The verdict as the flight's last line said it.
    pub verdict: String,
}

/// Why a folder cannot be shown: each names the file.
#[derive(Debug, thiserror::Error)]
pub enum FinishedError {
    #[error("{0}: no such directory")]
    NoDir(PathBuf),
    #[error(
        "{0}: not found: {1} is not a run folder (a finished run has report.json, plan.json and control.csv)"
    )]
    NotARun(PathBuf, PathBuf),
    #[error("cannot read {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: {reason}")]
    Invalid { path: PathBuf, reason: String },
    #[error(transparent)]
    Log(#[from] csvlog::ReadError),
    #[error("{0}: no control steps logged: no track to show")]
    NoRows(PathBuf),
}

impl FinishedRun {
    /// Reads report.json, plan.json and control.csv of `dir`.
    pub fn load(dir: &Path) -> Result<Self, FinishedError> {
        if !dir.is_dir() {
            return Err(FinishedError::NoDir(dir.to_path_buf()));
        }
        let read = |name: &str| {
            let path = dir.join(name);
            match std::fs::read_to_string(&path) {
                Ok(t) => Ok((t, path)),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                    Err(FinishedError::NotARun(path, dir.to_path_buf()))
                }
                Err(source) => Err(FinishedError::Io { path, source }),
            }
        };
        let (text, path) = read("report.json")?;
        let report: FinishedReport =
            serde_json::from_str(&text).map_err(|e| FinishedError::Invalid {
                path,
                reason: e.to_string(),
            })?;
        let (text, path) = read("plan.json")?;
        let plan: Plan = serde_json::from_str(&text).map_err(|e| FinishedError::Invalid {
            path,
            reason: e.to_string(),
        })?;
        let csv = dir.join("control.csv");
        if !csv.exists() {
            return Err(FinishedError::NotARun(csv, dir.to_path_buf()));
        }
        let rows = csvlog::read(&csv)?;
        if rows.is_empty() {
            return Err(FinishedError::NoRows(csv));
        }
        let (verdict, _) = verdict(&VerdictFacts {
            ending: &report.ending,
            funnel_violations: report.funnel_violations,
            control_steps: report.control_steps,
            max_error_ratio: report.max_error_ratio,
            contacts: report.contacts,
            replans: report.replans.len(),
            coverage_reachable: report.coverage_reachable,
            replanning: false,
        });
        Ok(FinishedRun {
            dir: dir.to_path_buf(),
            report,
            plan,
            rows,
            verdict,
        })
    }

    /// What the page says instead of its controls.
    pub fn read_only_note(&self) -> String {
        format!(
            "finished run ({}): the mission is over, this page is read-only",
            self.dir.display()
        )
    }
}

/// Serves `run` on `addr` until [`WebHandle::shutdown`]: the page's last picture of it.
pub async fn serve(addr: SocketAddr, run: &FinishedRun) -> std::io::Result<WebHandle> {
    let water = report::water_polygon(&run.plan);
    let mut view = MissionView::new(
        &run.plan.workspace.name,
        &water,
        &run.plan.path,
        run.plan.workspace.footprint_m,
    );
    view.finished = Some(run.read_only_note());
    let handle = super::start_with(addr, view, None, String::new(), true).await?;
    let mut feed = handle.feed();
    let mut max_ratio = 0.0f64;
    for r in &run.rows {
        for i in 0..2 {
            if r.rho_p_m[i] > 0.0 {
                max_ratio = max_ratio.max(r.e_m[i].abs() / r.rho_p_m[i]);
            }
        }
        feed.step(r, run.report.waypoints, max_ratio);
    }
    let rep = &run.report;
    handle.tx.send_modify(|l: &mut Live| {
        l.seq += 1;
        l.phase = "done".into();
        l.t_s = rep.mission_time_s;
        l.waypoint = rep.waypoints_done;
        l.waypoints = rep.waypoints;
        l.coverage = Some(rep.coverage);
        l.max_error_ratio = rep.max_error_ratio;
        l.steps = rep.control_steps;
        l.takeovers = rep.takeovers.len();
        l.verdict = Some(run.verdict.clone());
    });
    Ok(handle)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_that_is_not_a_run_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("nope");
        let e = FinishedRun::load(&missing).unwrap_err().to_string();
        assert!(e.contains("nope") && e.contains("no such directory"), "{e}");
        let e = FinishedRun::load(dir.path()).unwrap_err().to_string();
        assert!(
            e.contains("report.json: not found") && e.contains("not a run folder"),
            "{e}"
        );
        std::fs::write(dir.path().join("report.json"), "{\"ending\": ").unwrap();
        let e = FinishedRun::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("report.json: EOF"), "{e}");
        std::fs::write(
            dir.path().join("report.json"),
            r#"{"ending": {"kind": "completed"}}"#,
        )
        .unwrap();
        let e = FinishedRun::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("report.json: missing field `workspace`"), "{e}");
    }
}
