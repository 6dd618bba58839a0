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
//!
//! In lockstep the steps go over in batches (up to [`BATCH_STEPS`], or whatever has
//! gathered after [`BATCH_WALL`] of wall time): one hand-over per step cost the embedded
//! mission about a tenth of its CPU in thread switches and queue locking. A free-running
//! flight hands each step over at once, so that a slow writer can only cost it rows.

use crate::output::csvlog::{ControlCsv, ControlRecord};
use crate::output::progress::{Progress, Snapshot};
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError, sync_channel};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};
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

/// Most steps a lockstep batch holds (1.6 s of a 20 Hz flight).
pub const BATCH_STEPS: usize = 32;

/// Longest wall time a step waits in a lockstep batch, so that the progress display and
/// the live page stay current however slowly the vehicle's clock runs.
pub const BATCH_WALL: Duration = Duration::from_millis(50);

enum Msg {
    Step(Box<StepLog>),
    Steps(Vec<StepLog>),
    Flush,
    /// The run loop's status for the live page (`crate::web`).
    Status(Box<crate::web::Status>),
}

/// The writer thread's handle; see the module doc.
pub struct Recorder {
    tx: Option<SyncSender<Msg>>,
    /// Lockstep steps not yet handed over, and when the first of them came.
    batch: Vec<StepLog>,
    batch_since: Option<Instant>,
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
            batch: Vec::with_capacity(BATCH_STEPS),
            batch_since: None,
            dropped: 0,
            thread: Some(thread),
        })
    }

    /// Hands one step to the writer. With `wait` (lockstep) a full queue blocks until there
    /// is room; otherwise the step is dropped and counted.
    pub fn record(&mut self, step: Box<StepLog>, wait: bool) {
        if self.tx.is_none() {
            return;
        }
        if wait {
            let since = *self.batch_since.get_or_insert_with(Instant::now);
            self.batch.push(*step);
            if self.batch.len() >= BATCH_STEPS || since.elapsed() >= BATCH_WALL {
                self.send_batch();
            }
            return;
        }
        // Free-running: what waits in a batch (from a lockstep stretch) goes first, in order.
        self.send_batch();
        let Some(tx) = &self.tx else { return };
        let r = {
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

    /// Hands the lockstep batch over (blocking until there is room, as lockstep waits).
    fn send_batch(&mut self) {
        self.batch_since = None;
        if self.batch.is_empty() {
            return;
        }
        let steps = std::mem::replace(&mut self.batch, Vec::with_capacity(BATCH_STEPS));
        if let Some(tx) = &self.tx
            && tx.send(Msg::Steps(steps)).is_err()
        {
            self.tx = None;
        }
    }

    /// Asks the writer to flush what it has (never blocks on the writer's disk; a
    /// lockstep batch is handed over first).
    pub fn flush(&mut self) {
        self.send_batch();
        if let Some(tx) = &self.tx {
            let _ = tx.try_send(Msg::Flush);
        }
    }

    /// Hands the live page the run loop's status (never blocks: dropped when the queue
    /// is full, the next one follows).
    pub fn status(&mut self, status: crate::web::Status) {
        self.send_batch();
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
        self.send_batch();
        self.tx = None;
        let rows = self.thread.take().and_then(|t| t.join().ok()).unwrap_or(0);
        (rows, self.dropped)
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        self.send_batch();
        self.tx = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The writer thread's state: control.csv, the trajectory so far, the displays.
struct Writer {
    csv: ControlCsv,
    failed: bool,
    trajectory: Vec<[f64; 2]>,
    progress: Progress,
    water: Option<(geo::Polygon<f64>, f64)>,
    page: Option<crate::web::LiveFeed>,
}

impl Writer {
    fn take(&mut self, s: &StepLog) {
        if !self.failed
            && let Err(e) = self.csv.write(&s.row)
        {
            warn!("writing control.csv failed: {e}; no more rows are written");
            self.failed = true;
        }
        self.trajectory.push([s.row.x_m, s.row.y_m]);
        let snapshot = Snapshot {
            t_s: s.row.t_s,
            waypoint: s.row.waypoint_index,
            waypoints: s.waypoints_total,
            error_ratio: s.error_ratio,
            max_error_ratio: s.max_error_ratio,
            trajectory: &self.trajectory,
        };
        self.progress.tick(&snapshot, self.water.as_ref());
        if let Some(p) = &mut self.page {
            p.step(&s.row, s.waypoints_total, s.max_error_ratio);
        }
    }
}

fn write_loop(
    rx: Receiver<Msg>,
    csv: ControlCsv,
    setup: ProgressSetup,
    page: Option<crate::web::LiveFeed>,
) -> u64 {
    let mut w = Writer {
        csv,
        failed: false,
        trajectory: Vec::new(),
        progress: Progress::new(setup.wanted),
        water: setup.water,
        page,
    };
    for msg in rx {
        match msg {
            Msg::Step(s) => w.take(&s),
            Msg::Steps(steps) => steps.iter().for_each(|s| w.take(s)),
            Msg::Flush => {
                let _ = w.csv.flush();
            }
            Msg::Status(st) => {
                if let Some(p) = &mut w.page {
                    p.status(&st);
                }
            }
        }
    }
    if let Some(p) = &mut w.page {
        p.finish();
    }
    let _ = w.csv.flush();
    w.progress.finish();
    w.csv.rows()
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

    /// A lockstep stretch (batched) followed by a free-running one: every row arrives, in
    /// order, and a batch shorter than BATCH_STEPS is not lost at the end.
    #[test]
    fn lockstep_batches_and_free_running_steps_keep_their_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("control.csv");
        let mut r = Recorder::start(&path, quiet(), 64).unwrap();
        for k in 0..(BATCH_STEPS as u64 + 5) {
            r.record(step(k), true);
        }
        for k in (BATCH_STEPS as u64 + 5)..(BATCH_STEPS as u64 + 10) {
            r.record(step(k), false);
        }
        for k in (BATCH_STEPS as u64 + 10)..(BATCH_STEPS as u64 + 13) {
            r.record(step(k), true);
        }
        let n = BATCH_STEPS as u64 + 13;
        assert_eq!(r.finish(), (n, 0));
        let rows = crate::output::csvlog::read(&path).unwrap();
        assert_eq!(rows.len() as u64, n);
        assert!(rows.windows(2).all(|w| w[1].x_m == w[0].x_m + 1.0));
    }
}
