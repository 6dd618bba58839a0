//! Off the control path: control.csv, the progress display and its coverage estimate run
//! on a thread of their own, fed through a bounded queue.
//!
//! The control loop hands each flown step over with [`Recorder::record`] and goes straight
//! back to the link: formatting a row, a write to disk, redrawing the progress bar and
//! the coverage so far (a polygon union over the whole trajectory) never delay the answer
//! to the next odometry sample. When the writer falls behind and the queue is full, a
//! flight against a free-running vehicle drops the row and counts it (control.csv then
//! says less, the flight is unharmed); a flight in lockstep waits instead, since there the
//! vehicle's clock waits with it and nothing is lost.

use crate::output::csvlog::{ControlCsv, ControlRecord};
use crate::output::progress::{Progress, Snapshot};
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use tracing::warn;

/// One flown control step as the logs take it.
#[derive(Debug, Clone, PartialEq)]
pub struct StepLog {
    pub row: ControlRecord,
    pub waypoints_total: usize,
    /// max |e|/ρ_p of this step and of the flight so far.
    pub error_ratio: f64,
    pub max_error_ratio: f64,
}

/// Steps queued between the control loop and the writer: 4096 is 200 s of a 20 Hz
/// flight, far more than a disk stall, and 1.3 MB.
pub const DEFAULT_CAPACITY: usize = 4096;

enum Msg {
    Step(Box<StepLog>),
    Flush,
    /// The run loop's status for the live page (`crate::web`).
    Status(Box<crate::web::Status>),
}

/// The writer thread's handle; see the module doc.
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    dropped: u64,
    thread: Option<JoinHandle<u64>>,
}

/// How the writer shows progress.
pub struct ProgressSetup {
    /// Draw at all (`--quiet`: no).
    pub wanted: bool,
    /// Free water and footprint radius, for "coverage so far".
    pub water: Option<(geo::Polygon<f64>, f64)>,
}

impl Recorder {
    /// Creates control.csv at `csv_path` (an error here is the caller's to report before
    /// flying) and starts the writer.
    pub fn start(
        csv_path: &Path,
        progress: ProgressSetup,
        capacity: usize,
    ) -> std::io::Result<Recorder> {
        Self::start_with_page(csv_path, progress, capacity, None)
    }

    /// As [`Recorder::start`], also feeding the live mission page (`--web`) from the
    /// writer's thread.
    pub fn start_with_page(
        csv_path: &Path,
        progress: ProgressSetup,
        capacity: usize,
        page: Option<crate::web::LiveFeed>,
    ) -> std::io::Result<Recorder> {
        let csv = ControlCsv::create(csv_path)?;
        let (tx, rx) = sync_channel(capacity.max(1));
        let thread = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || write_loop(rx, csv, progress, page))?;
        Ok(Recorder {
            tx: Some(tx),
            dropped: 0,
            thread: Some(thread),
        })
    }

    /// Hands one step to the writer. With `wait` (lockstep) a full queue blocks until there
    /// is room; otherwise the step is dropped and counted.
    pub fn record(&mut self, step: Box<StepLog>, wait: bool) {
        let Some(tx) = &self.tx else { return };
        let r = if wait {
            tx.send(Msg::Step(step)).map_err(|_| ())
        } else {
            match tx.try_send(Msg::Step(step)) {
                Ok(()) => Ok(()),
                Err(TrySendError::Full(_)) => {
                    self.dropped += 1;
                    Ok(())
                }
                Err(TrySendError::Disconnected(_)) => Err(()),
            }
        };
        if r.is_err() {
            // The writer is gone (it failed to write): stop feeding it.
            self.tx = None;
        }
    }

    /// Asks the writer to flush what it has (never blocks).
    pub fn flush(&mut self) {
        if let Some(tx) = &self.tx {
            let _ = tx.try_send(Msg::Flush);
        }
    }

    /// Hands the live page the run loop's status (never blocks: dropped when the queue
    /// is full, the next one follows).
    pub fn status(&mut self, status: crate::web::Status) {
        if let Some(tx) = &self.tx {
            let _ = tx.try_send(Msg::Status(Box::new(status)));
        }
    }

    /// Rows dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Lets the writer finish what is queued, flushes control.csv, ends the progress
    /// display; returns (rows written, rows dropped).
    pub fn finish(mut self) -> (u64, u64) {
        self.tx = None;
        let rows = self.thread.take().and_then(|t| t.join().ok()).unwrap_or(0);
        (rows, self.dropped)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn write_loop(
    rx: Receiver<Msg>,
    mut csv: ControlCsv,
    setup: ProgressSetup,
    mut page: Option<crate::web::LiveFeed>,
) -> u64 {
    let mut progress = Progress::new(setup.wanted);
    let mut trajectory: Vec<[f64; 2]> = Vec::new();
    let mut failed = false;
    for msg in rx {
        match msg {
            Msg::Step(s) => {
                if !failed && let Err(e) = csv.write(&s.row) {
                    warn!("writing control.csv failed: {e}; no more rows are written");
                    failed = true;
                }
                trajectory.push([s.row.x_m, s.row.y_m]);
                let snapshot = Snapshot {
                    t_s: s.row.t_s,
                    waypoint: s.row.waypoint_index,
                    waypoints: s.waypoints_total,
                    error_ratio: s.error_ratio,
                    max_error_ratio: s.max_error_ratio,
                    trajectory: &trajectory,
                };
                progress.tick(&snapshot, setup.water.as_ref());
                if let Some(p) = &mut page {
                    p.step(&s.row, s.waypoints_total, s.max_error_ratio);
                }
            }
            Msg::Flush => {
                let _ = csv.flush();
            }
            Msg::Status(st) => {
                if let Some(p) = &mut page {
                    p.status(&st);
                }
            }
        }
    }
    if let Some(p) = &mut page {
        p.finish();
    }
    let _ = csv.flush();
    progress.finish();
    csv.rows()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn step(k: u64) -> Box<StepLog> {
        Box::new(StepLog {
            row: ControlRecord {
                t_s: k as f64 * 0.05,
                time_boot_ms: 1000 + 50 * k as u32,
                x_m: k as f64,
                ..Default::default()
            },
            waypoints_total: 4,
            error_ratio: 0.1,
            max_error_ratio: 0.2,
        })
    }

    fn quiet() -> ProgressSetup {
        ProgressSetup {
            wanted: false,
            water: None,
        }
    }

    /// Waiting (lockstep) writes every row, in order; control.csv reads back whole.
    #[test]
    fn in_lockstep_every_row_is_written_in_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("control.csv");
        let mut r = Recorder::start(&path, quiet(), 2).unwrap();
        for k in 0..500 {
            r.record(step(k), true);
        }
        assert_eq!(r.finish(), (500, 0));
        let rows = crate::output::csvlog::read(&path).unwrap();
        assert_eq!(rows.len(), 500);
        assert!(rows.windows(2).all(|w| w[1].x_m == w[0].x_m + 1.0));
    }

    /// Not waiting: a full queue drops and counts, and never blocks the caller; what was
    /// written plus what was dropped is everything handed over.
    #[test]
    fn without_waiting_a_full_queue_drops_and_counts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("control.csv");
        let mut r = Recorder::start(&path, quiet(), 1).unwrap();
        for k in 0..20_000 {
            r.record(step(k), false);
        }
        let (rows, dropped) = r.finish();
        assert_eq!(rows + dropped, 20_000);
        assert_eq!(
            crate::output::csvlog::read(&path).unwrap().len() as u64,
            rows
        );
    }
}
