//! The mission's own watchdogs, on vehicle time: no progress along the path for too long
//! (stalled), and the mission time limit. Pure: the control step feeds it the vehicle's
//! time and the target's progress.

use serde::{Deserialize, Serialize};

/// How a step ended the mission, if it did.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    /// Keep flying: send the demand.
    Fly,
    /// The last target is reached.
    Completed,
    /// No progress along the path for `for_s` vehicle seconds.
    Stalled {
        waypoint: usize,
        total: usize,
        for_s: f64,
    },
    /// The mission's time limit passed.
    TimeLimit { limit_s: f64 },
}

/// `[watchdog]` of a mission file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogParams {
    /// No progress along the path for this long (vehicle time, s) ends the mission as
    /// stalled. A waypoint of the paper's scheme takes at most about 30 s (ρ_p from 2 m
    /// to its floor at λ_p = 0.15), a cruise corner less: 120 s is four of those.
    pub stall_s: f64,
    /// What counts as progress: the target's advance along the path, metres.
    pub min_progress_m: f64,
    /// Mission time limit (vehicle time from the first control step, s); `None` =
    /// `time_limit_factor` × path / cruise speed + `time_limit_extra_s`.
    pub time_limit_s: Option<f64>,
    /// Multiple of the nominal time (path with approach / cruise speed) allowed.
    pub time_limit_factor: f64,
    /// Added to the derived limit, s (start-up transients, the last stop).
    pub time_limit_extra_s: f64,
}

impl Default for WatchdogParams {
    fn default() -> Self {
        WatchdogParams {
            stall_s: 120.0,
            min_progress_m: 0.25,
            time_limit_s: None,
            time_limit_factor: 3.0,
            time_limit_extra_s: 120.0,
        }
    }
}

impl WatchdogParams {
    pub fn validate(&self) -> Result<(), String> {
        let pos = |name: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!(
                    "watchdog.{name} must be a finite number > 0, got {v}"
                ))
            }
        };
        pos("stall_s", self.stall_s)?;
        pos("min_progress_m", self.min_progress_m)?;
        pos("time_limit_factor", self.time_limit_factor)?;
        if !(self.time_limit_extra_s.is_finite() && self.time_limit_extra_s >= 0.0) {
            return Err(format!(
                "watchdog.time_limit_extra_s must be >= 0, got {}",
                self.time_limit_extra_s
            ));
        }
        if let Some(t) = self.time_limit_s {
            pos("time_limit_s", t)?;
        }
        Ok(())
    }

    /// The time limit in force for a track of `track_length_m` flown at `cruise_speed_mps`.
    pub fn time_limit_for(&self, track_length_m: f64, cruise_speed_mps: f64) -> f64 {
        self.time_limit_s.unwrap_or(
            self.time_limit_factor * track_length_m / cruise_speed_mps + self.time_limit_extra_s,
        )
    }
}

/// The watchdogs' state over one flight.
#[derive(Debug, Clone)]
pub struct Watchdog {
    params: WatchdogParams,
    /// Furthest progress along the path so far, m, and when it was made (vehicle s).
    best_progress_m: f64,
    progress_at_s: f64,
}

impl Watchdog {
    pub fn new(params: WatchdogParams) -> Self {
        Watchdog {
            params,
            best_progress_m: 0.0,
            progress_at_s: 0.0,
        }
    }

    /// Counts no-progress time from `t_s` on (the first step, or a resume after the
    /// vehicle was disarmed: the time it could not fly is not a stall).
    pub fn restart(&mut self, t_s: f64) {
        self.progress_at_s = t_s;
    }

    /// The verdict at vehicle time `t_s`, with the target `progress_m` along the path and
    /// `mission_time_s` of the `time_limit_s` in force flown.
    pub fn check(
        &mut self,
        t_s: f64,
        progress_m: f64,
        mission_time_s: f64,
        time_limit_s: f64,
        waypoint: usize,
        total: usize,
    ) -> Verdict {
        if progress_m >= self.best_progress_m + self.params.min_progress_m {
            self.best_progress_m = progress_m;
            self.progress_at_s = t_s;
        }
        if t_s - self.progress_at_s > self.params.stall_s {
            return Verdict::Stalled {
                waypoint: (waypoint + 1).min(total),
                total,
                for_s: t_s - self.progress_at_s,
            };
        }
        if mission_time_s > time_limit_s {
            return Verdict::TimeLimit {
                limit_s: time_limit_s,
            };
        }
        Verdict::Fly
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stalls_after_stall_s_without_progress_and_restarts_on_resume() {
        let mut w = Watchdog::new(WatchdogParams {
            stall_s: 10.0,
            ..Default::default()
        });
        w.restart(100.0);
        assert_eq!(w.check(105.0, 1.0, 5.0, 1000.0, 0, 4), Verdict::Fly);
        // 0.1 m more is not progress (min 0.25 m): the clock runs from 105 s.
        assert_eq!(w.check(114.0, 1.1, 14.0, 1000.0, 0, 4), Verdict::Fly);
        match w.check(115.5, 1.1, 15.5, 1000.0, 1, 4) {
            Verdict::Stalled {
                waypoint,
                total,
                for_s,
            } => assert_eq!((waypoint, total, for_s), (2, 4, 10.5)),
            v => panic!("{v:?}"),
        }
        w.restart(200.0);
        assert_eq!(w.check(205.0, 1.1, 105.0, 1000.0, 1, 4), Verdict::Fly);
        assert_eq!(
            w.check(206.0, 9.0, 1001.0, 1000.0, 1, 4),
            Verdict::TimeLimit { limit_s: 1000.0 }
        );
    }

    #[test]
    fn the_time_limit_derives_from_the_path_unless_given() {
        let p = WatchdogParams::default();
        assert_eq!(p.time_limit_for(300.0, 0.3), 3.0 * 1000.0 + 120.0);
        let given = WatchdogParams {
            time_limit_s: Some(50.0),
            ..p
        };
        assert_eq!(given.time_limit_for(300.0, 0.3), 50.0);
        assert!(
            WatchdogParams {
                stall_s: 0.0,
                ..Default::default()
            }
            .validate()
            .is_err()
        );
    }
}
