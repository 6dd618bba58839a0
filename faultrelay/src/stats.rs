//! Counters of one direction and the histogram of the delays it applied.

use serde::Serialize;
use std::time::Duration;

/// Width of a delay histogram bin, ms.
pub const DELAY_BIN_MS: u64 = 10;
/// Bins up to this delay; longer delays are counted in `above`.
pub const DELAY_HISTOGRAM_MAX_MS: u64 = 1000;

/// What one direction did. Every datagram in ends as exactly one of passed, lost, blacked
/// out or overflow, or is still queued at exit; a duplicate adds one datagram that ends
/// the same way: `datagrams_in + duplicated = passed + lost + blacked_out + overflow +
/// queued_at_exit`.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DirectionStats {
    pub datagrams_in: u64,
    pub bytes_in: u64,
    /// Handed to the socket (duplicates included).
    pub passed: u64,
    pub lost: u64,
    pub duplicated: u64,
    pub corrupted: u64,
    /// Held back behind the next datagram (explicit reordering; jitter reorders too,
    /// uncounted).
    pub reordered: u64,
    /// Dropped because they arrived, or fell due, inside a blackout.
    pub blacked_out: u64,
    /// Dropped because the queue was full ([`crate::engine::MAX_QUEUED`]).
    pub overflow: u64,
    /// Datagrams the socket refused to send (counted within `passed`).
    pub send_errors: u64,
    /// Down only: due before any client had spoken, so with nowhere to go.
    pub no_client: u64,
    /// Datagrams from an address other than the forward target (ignored).
    pub foreign: u64,
    pub queued_at_exit: u64,
    /// Delay applied to each datagram passed (arrival to due time).
    pub delay: DelayHistogram,
}

/// Delays in [`DELAY_BIN_MS`] bins, with the extremes and the mean.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DelayHistogram {
    counts: Vec<u64>,
    above: u64,
    n: u64,
    sum_ms: f64,
    min_ms: Option<f64>,
    max_ms: Option<f64>,
}

impl DelayHistogram {
    pub fn record(&mut self, d: Duration) {
        let ms = d.as_secs_f64() * 1000.0;
        let bin = (ms / DELAY_BIN_MS as f64) as usize;
        let bins = (DELAY_HISTOGRAM_MAX_MS / DELAY_BIN_MS) as usize;
        if bin < bins {
            if self.counts.len() <= bin {
                self.counts.resize(bin + 1, 0);
            }
            self.counts[bin] += 1;
        } else {
            self.above += 1;
        }
        self.n += 1;
        self.sum_ms += ms;
        self.min_ms = Some(self.min_ms.map_or(ms, |m| m.min(ms)));
        self.max_ms = Some(self.max_ms.map_or(ms, |m| m.max(ms)));
    }

    pub fn count(&self) -> u64 {
        self.n
    }

    pub fn min_ms(&self) -> Option<f64> {
        self.min_ms
    }

    pub fn max_ms(&self) -> Option<f64> {
        self.max_ms
    }

    pub fn mean_ms(&self) -> Option<f64> {
        (self.n > 0).then(|| self.sum_ms / self.n as f64)
    }
}

/// As `{"bin_ms": 10, "bins": [{"from_ms": 20, "to_ms": 30, "count": 12}, …], "above_ms":
/// 1000, "above": 0, "count": …, "min_ms": …, "max_ms": …, "mean_ms": …}`, empty bins left
/// out.
impl Serialize for DelayHistogram {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let bins: Vec<_> = self
            .counts
            .iter()
            .enumerate()
            .filter(|(_, c)| **c > 0)
            .map(|(i, c)| {
                let from = i as u64 * DELAY_BIN_MS;
                serde_json::json!({"from_ms": from, "to_ms": from + DELAY_BIN_MS, "count": c})
            })
            .collect();
        let mut m = s.serialize_map(None)?;
        m.serialize_entry("bin_ms", &DELAY_BIN_MS)?;
        m.serialize_entry("bins", &bins)?;
        m.serialize_entry("above_ms", &DELAY_HISTOGRAM_MAX_MS)?;
        m.serialize_entry("above", &self.above)?;
        m.serialize_entry("count", &self.n)?;
        m.serialize_entry("min_ms", &self.min_ms)?;
        m.serialize_entry("max_ms", &self.max_ms)?;
        m.serialize_entry("mean_ms", &self.mean_ms())?;
        m.end()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_bins_and_summarises() {
        let mut h = DelayHistogram::default();
        for ms in [0, 9, 10, 55, 2000] {
            h.record(Duration::from_millis(ms));
        }
        let v = serde_json::to_value(&h).unwrap();
        assert_eq!(v["count"], 5);
        assert_eq!(v["above"], 1);
        assert_eq!(v["bins"][0]["count"], 2);
        assert_eq!(v["bins"][1]["from_ms"], 10);
        assert_eq!(v["bins"][2]["from_ms"], 50);
        assert_eq!(v["min_ms"], 0.0);
        assert_eq!(v["max_ms"], 2000.0);
        assert!((h.mean_ms().unwrap() - 414.8).abs() < 1e-9);
    }
}
