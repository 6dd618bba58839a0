//! The control path's latency: from an odometry sample's arrival to the setpoint that
//! answered it, kept as a histogram of bounded size (a flight of any length) with 2 %
//! resolution, summarised as p50 / p99 / max for report.json (`control_latency_ms`).

use serde::Serialize;

/// Bins per factor of 2 (about 2.2 % wide each).
const BINS_PER_OCTAVE: f64 = 32.0;
/// The smallest latency resolved, ms (below it: the first bin).
const MIN_MS: f64 = 1e-3;
/// Octaves above `MIN_MS` kept: up to about 17 min.
const OCTAVES: usize = 30;

/// Latencies, log-binned.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    bins: Vec<u64>,
    count: u64,
    max_ms: f64,
}

impl Default for LatencyHistogram {
    fn default() -> Self {
        LatencyHistogram {
            bins: vec![0; OCTAVES * BINS_PER_OCTAVE as usize + 1],
            count: 0,
            max_ms: 0.0,
        }
    }
}

/// report.json's `control_latency_ms`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencySummary {
    pub samples: u64,
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
}

impl LatencyHistogram {
    pub fn record_ms(&mut self, ms: f64) {
        if !ms.is_finite() {
            return;
        }
        let ms = ms.max(0.0);
        let i = if ms <= MIN_MS {
            0
        } else {
            ((ms / MIN_MS).log2() * BINS_PER_OCTAVE).ceil() as usize
        };
        let last = self.bins.len() - 1;
        self.bins[i.min(last)] += 1;
        self.count += 1;
        self.max_ms = self.max_ms.max(ms);
    }

    /// The upper edge of the bin holding quantile `q` (never above the largest seen).
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        if self.count == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.count as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, n) in self.bins.iter().enumerate() {
            seen += n;
            if seen >= rank {
                let edge = MIN_MS * (i as f64 / BINS_PER_OCTAVE).exp2();
                return Some(edge.min(self.max_ms));
            }
        }
        Some(self.max_ms)
    }

    pub fn summary(&self) -> Option<LatencySummary> {
        Some(LatencySummary {
            samples: self.count,
            p50: self.quantile_ms(0.5)?,
            p99: self.quantile_ms(0.99)?,
            max: self.max_ms,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_the_bin_resolution() {
        let mut h = LatencyHistogram::default();
        assert!(h.summary().is_none());
        // 1..=1000 µs, uniform: p50 0.5 ms, p99 0.99 ms.
        for k in 1..=1000 {
            h.record_ms(k as f64 * 1e-3);
        }
        let s = h.summary().unwrap();
        assert_eq!(s.samples, 1000);
        assert!((s.p50 / 0.5 - 1.0).abs() < 0.025, "{s:?}");
        assert!((s.p99 / 0.99 - 1.0).abs() < 0.025, "{s:?}");
        assert_eq!(s.max, 1.0);
        h.record_ms(f64::NAN);
        h.record_ms(5e9);
        assert_eq!(h.summary().unwrap().samples, 1001);
        assert_eq!(h.summary().unwrap().max, 5e9);
    }
}
