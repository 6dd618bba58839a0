//! The progress of a flight for whoever watches: an indicatif bar on stderr (vehicle
//! time, waypoint, coverage so far, funnel margin) when stderr is a terminal, a log line
//! every 30 s of wall time otherwise, nothing with `--quiet`.
//!
//! Nothing here can panic or stop a flight: indicatif ignores write errors (a closed
//! terminal, a broken pipe), and the log line goes through `tracing`.

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::io::IsTerminal;
use std::time::{Duration, Instant};
use tracing::info;

/// How often the bar is redrawn, and the log line written without a terminal (wall time).
const BAR_PERIOD: Duration = Duration::from_millis(100);
const LOG_PERIOD: Duration = Duration::from_secs(30);
/// Coverage so far costs a polygon union over the whole trajectory: at most this often.
const COVERAGE_PERIOD: Duration = Duration::from_secs(5);

/// One control step as the progress display sees it.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Vehicle time since the first control step, s.
    pub t_s: f64,
    pub waypoint: usize,
    pub waypoints: usize,
    /// max |e|/ρ_p over the axes at this step (the funnel margin is 1 − this).
    pub error_ratio: f64,
    pub max_error_ratio: f64,
    /// Flown trajectory so far (x, y) in local NED.
    pub trajectory: &'a [[f64; 2]],
}

enum Display {
    Off,
    Bar(ProgressBar),
    Log,
}

/// The progress display of one flight.
pub struct Progress {
    display: Display,
    last: Option<Instant>,
    last_coverage: Option<Instant>,
    coverage: Option<f64>,
}

impl Progress {
    /// `wanted` false (`--quiet`): nothing. Otherwise a bar when stderr is a terminal, a
    /// log line every 30 s when it is not.
    pub fn new(wanted: bool) -> Self {
        let display = if !wanted {
            Display::Off
        } else if std::io::stderr().is_terminal() {
            let style = ProgressStyle::with_template(
                "  {elapsed:>4} [{bar:28.cyan/blue}] waypoint {pos}/{len}  {msg}",
            )
            .map(|s| s.progress_chars("=> "))
            .unwrap_or_else(|_| ProgressStyle::default_bar());
            let bar = ProgressBar::with_draw_target(Some(1), ProgressDrawTarget::stderr())
                .with_style(style);
            Display::Bar(bar)
        } else {
            Display::Log
        };
        Progress {
            display,
            last: None,
            last_coverage: None,
            coverage: None,
        }
    }

    /// Called on every control step; draws at most every 100 ms (bar) or 30 s (log).
    pub fn tick(&mut self, s: &Snapshot, water: Option<&(geo::Polygon<f64>, f64)>) {
        let period = match self.display {
            Display::Off => return,
            Display::Bar(_) => BAR_PERIOD,
            Display::Log => LOG_PERIOD,
        };
        if self.last.is_some_and(|l| l.elapsed() < period) {
            return;
        }
        self.last = Some(Instant::now());
        if let Some((poly, r)) = water
            && self
                .last_coverage
                .is_none_or(|l| l.elapsed() > COVERAGE_PERIOD)
        {
            let pts = crate::output::report::decimate(s.trajectory, r / 5.0);
            self.coverage = Some(planner::coverage::coverage(poly, &pts, *r).coverage);
            self.last_coverage = Some(Instant::now());
        }
        let cov = self
            .coverage
            .map(|c| format!("{:5.1} %", 100.0 * c))
            .unwrap_or_else(|| "  -  ".into());
        let line = format!(
            "vehicle time {:7.1} s  coverage {cov}  funnel margin {:4.2}  max |e|/ρ {:4.2}",
            s.t_s,
            1.0 - s.error_ratio,
            s.max_error_ratio
        );
        match &self.display {
            Display::Bar(bar) => {
                bar.set_length(s.waypoints.max(1) as u64);
                bar.set_position(s.waypoint as u64);
                bar.set_message(line);
            }
            Display::Log => info!(
                "t {:7.1} s  waypoint {:5}/{:<5}  {line}",
                s.t_s, s.waypoint, s.waypoints
            ),
            Display::Off => {}
        }
    }

    /// Leaves the bar's last state on screen (and the cursor on a new line).
    pub fn finish(&self) {
        if let Display::Bar(bar) = &self.display {
            bar.abandon();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Under `cargo test` stderr is captured, not a terminal: the log form, which must
    /// draw without panicking and only once per period.
    #[test]
    fn draws_without_a_terminal_at_most_once_per_period() {
        let mut p = Progress::new(true);
        assert!(matches!(p.display, Display::Log) || matches!(p.display, Display::Bar(_)));
        let traj = [[0.0, 0.0], [1.0, 0.0]];
        let s = Snapshot {
            t_s: 1.0,
            waypoint: 1,
            waypoints: 4,
            error_ratio: 0.2,
            max_error_ratio: 0.4,
            trajectory: &traj,
        };
        p.tick(&s, None);
        let first = p.last.expect("drawn once");
        p.tick(&s, None);
        assert_eq!(p.last, Some(first), "not redrawn within the period");
        p.finish();
        let mut off = Progress::new(false);
        off.tick(&s, None);
        assert!(off.last.is_none(), "--quiet draws nothing");
    }
}
