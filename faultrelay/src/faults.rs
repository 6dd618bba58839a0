//! What a direction of the relay does to its datagrams, and when nothing passes at all.

use serde::Serialize;
use std::time::Duration;

/// Faults of one direction. Probabilities are per datagram, in [0, 1].
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Faults {
    /// Probability that a datagram is dropped.
    pub loss: f64,
    /// Fixed delay added to every datagram, ms.
    pub delay_ms: f64,
    /// Half-width of the uniform jitter about `delay_ms`, ms: each datagram waits a delay
    /// drawn from [delay − jitter, delay + jitter] (clamped at 0), so a later datagram may
    /// overtake an earlier one (reordering by jitter).
    pub jitter_ms: f64,
    /// Probability that a datagram is held back and sent right after the next one
    /// (explicit reordering, independent of jitter).
    pub reorder: f64,
    /// Longest a held-back datagram waits for a next one before it goes anyway, ms: on a
    /// quiet link "behind the next" could otherwise mean never (that would be loss).
    pub reorder_max_hold_ms: f64,
    /// Probability that a datagram is sent twice (each copy with its own delay).
    pub duplicate: f64,
    /// Probability that a datagram is corrupted: half of them get 1–3 random bytes flipped,
    /// the other half are truncated to a random shorter length.
    pub corrupt: f64,
}

impl Faults {
    /// No faults: a transparent relay.
    pub const NONE: Faults = Faults {
        loss: 0.0,
        delay_ms: 0.0,
        jitter_ms: 0.0,
        reorder: 0.0,
        reorder_max_hold_ms: DEFAULT_REORDER_MAX_HOLD_MS,
        duplicate: 0.0,
        corrupt: 0.0,
    };

    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [
            ("loss", self.loss),
            ("reorder", self.reorder),
            ("duplicate", self.duplicate),
            ("corrupt", self.corrupt),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} probability {p} is not within [0, 1]"));
            }
        }
        for (name, v) in [
            ("delay-ms", self.delay_ms),
            ("jitter-ms", self.jitter_ms),
            ("reorder-max-hold-ms", self.reorder_max_hold_ms),
        ] {
            if !v.is_finite() || !(0.0..=MAX_DELAY_MS).contains(&v) {
                return Err(format!("{name} {v} must be within [0, {MAX_DELAY_MS}] ms"));
            }
        }
        Ok(())
    }
}

/// Default of [`Faults::reorder_max_hold_ms`]: longer than the gap between two samples of
/// a 20 Hz stream, so a held sample normally goes out behind the next one.
pub const DEFAULT_REORDER_MAX_HOLD_MS: f64 = 200.0;

/// Largest delay, jitter or hold accepted, ms (one minute): beyond it a datagram is lost,
/// and a queue of a minute of traffic is already large.
pub const MAX_DELAY_MS: f64 = 60_000.0;

/// A window in which nothing passes in either direction, timed from the relay's start
/// (its sockets bound).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Blackout {
    pub start_s: f64,
    pub duration_s: f64,
}

impl Blackout {
    pub fn contains(&self, since_start: Duration) -> bool {
        let t = since_start.as_secs_f64();
        t >= self.start_s && t < self.start_s + self.duration_s
    }

    pub fn end_s(&self) -> f64 {
        self.start_s + self.duration_s
    }
}

impl std::str::FromStr for Blackout {
    type Err = String;

    /// `START+DURATION`, seconds, e.g. `30+3`.
    fn from_str(s: &str) -> Result<Self, String> {
        let (a, b) = s.split_once('+').ok_or_else(|| {
            format!("blackout {s:?}: expected START+DURATION in seconds, e.g. 30+3")
        })?;
        let num = |x: &str, what: &str| -> Result<f64, String> {
            let v: f64 = x
                .trim()
                .parse()
                .map_err(|_| format!("blackout {s:?}: {what} {x:?} is not a number"))?;
            if !v.is_finite() || !(0.0..=1e9).contains(&v) {
                return Err(format!(
                    "blackout {s:?}: {what} {x:?} must be within [0, 1e9] s"
                ));
            }
            Ok(v)
        };
        let start_s = num(a, "start")?;
        let duration_s = num(b, "duration")?;
        if duration_s == 0.0 {
            return Err(format!("blackout {s:?}: duration must be > 0 s"));
        }
        Ok(Blackout {
            start_s,
            duration_s,
        })
    }
}

/// The blackouts of a run: the configured windows plus those started on demand (SIGUSR1).
#[derive(Debug, Clone, Default)]
pub struct Blackouts {
    windows: Vec<Blackout>,
}

impl Blackouts {
    pub fn new(windows: Vec<Blackout>) -> Self {
        Blackouts { windows }
    }

    /// Adds a window starting at `since_start`.
    pub fn start_now(&mut self, since_start: Duration, duration_s: f64) -> Blackout {
        let b = Blackout {
            start_s: since_start.as_secs_f64(),
            duration_s,
        };
        self.windows.push(b);
        b
    }

    pub fn active(&self, since_start: Duration) -> bool {
        self.windows.iter().any(|w| w.contains(since_start))
    }

    pub fn windows(&self) -> &[Blackout] {
        &self.windows
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blackout_parses_and_rejects_bad_windows() {
        let b: Blackout = "30+3".parse().unwrap();
        assert_eq!(
            b,
            Blackout {
                start_s: 30.0,
                duration_s: 3.0
            }
        );
        assert!(b.contains(Duration::from_secs_f64(30.0)));
        assert!(b.contains(Duration::from_secs_f64(32.999)));
        assert!(!b.contains(Duration::from_secs_f64(33.0)));
        assert!(!b.contains(Duration::from_secs_f64(29.999)));
        for bad in ["30", "x+3", "3+-1", "3+0", "nan+1", "1+inf"] {
            assert!(bad.parse::<Blackout>().is_err(), "{bad}");
        }
    }

    #[test]
    fn faults_validate_ranges() {
        assert!(Faults::NONE.validate().is_ok());
        let bad = [
            Faults {
                loss: 1.5,
                ..Faults::NONE
            },
            Faults {
                corrupt: -0.1,
                ..Faults::NONE
            },
            Faults {
                delay_ms: f64::NAN,
                ..Faults::NONE
            },
            Faults {
                jitter_ms: 1e300,
                ..Faults::NONE
            },
        ];
        for f in bad {
            assert!(f.validate().is_err(), "{f:?}");
        }
    }
}
