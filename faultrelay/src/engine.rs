//! One direction of the relay as a pure state machine on a clock it is given: datagrams
//! in, faults drawn from its own seeded RNG, a delay queue (binary heap on due time) out.
//! No sockets and no wall clock here, so tests drive it with made-up times.
//!
//! Per datagram the draws are taken in a fixed order (loss, corruption, duplication, the
//! delay of each copy, reordering), every one of them whatever the probabilities, so a
//! run is reproducible from its seed and the arrival times of its input.

use crate::faults::{Blackouts, Faults};
use crate::stats::DirectionStats;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::time::Duration;

/// Most datagrams queued (delayed or held) in one direction; beyond it arrivals are
/// dropped and counted as `overflow`, so a flood through a delaying relay cannot grow the
/// relay's memory without bound. At 20 Hz odometry and 1 s of delay a link queues ~50.
pub const MAX_QUEUED: usize = 100_000;

#[derive(Debug, PartialEq, Eq, PartialOrd, Ord)]
struct Pending {
    due: Duration,
    /// Arrival order: ties on `due` go out in the order scheduled.
    seq: u64,
    arrived: Duration,
    bytes: Vec<u8>,
}

#[derive(Debug)]
struct Held {
    arrived: Duration,
    deadline: Duration,
    bytes: Vec<u8>,
}

/// One direction (companion → vehicle or back).
#[derive(Debug)]
pub struct Direction {
    faults: Faults,
    rng: ChaCha8Rng,
    queue: BinaryHeap<Reverse<Pending>>,
    held: Option<Held>,
    seq: u64,
    pub stats: DirectionStats,
}

impl Direction {
    /// `stream` tells the directions of one relay apart: each gets its own RNG stream of
    /// the same seed, so the faults of one do not depend on the traffic of the other.
    pub fn new(faults: Faults, seed: u64, stream: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        rng.set_stream(stream);
        Direction {
            faults,
            rng,
            queue: BinaryHeap::new(),
            held: None,
            seq: 0,
            stats: DirectionStats::default(),
        }
    }

    pub fn faults(&self) -> &Faults {
        &self.faults
    }

    /// Datagrams waiting (delayed or held back).
    pub fn queued(&self) -> usize {
        self.queue.len() + usize::from(self.held.is_some())
    }

    fn schedule(&mut self, arrived: Duration, due: Duration, bytes: Vec<u8>) {
        self.seq += 1;
        self.queue.push(Reverse(Pending {
            due,
            seq: self.seq,
            arrived,
            bytes,
        }));
    }

    fn draw_delay(&mut self) -> Duration {
        let u: f64 = self.rng.r#gen();
        let ms = self.faults.delay_ms + self.faults.jitter_ms * (2.0 * u - 1.0);
        Duration::from_secs_f64(ms.max(0.0) / 1000.0)
    }

    fn corrupt(&mut self, bytes: &mut Vec<u8>) {
        if bytes.is_empty() {
            return;
        }
        if self.rng.r#gen::<bool>() {
            let flips = self.rng.gen_range(1..=3usize);
            for _ in 0..flips {
                let i = self.rng.gen_range(0..bytes.len());
                bytes[i] ^= self.rng.gen_range(1..=255u8);
            }
        } else {
            let len = self.rng.gen_range(0..bytes.len());
            bytes.truncate(len);
        }
    }

    /// A datagram arrived at `now` (time since the relay started).
    pub fn push(&mut self, now: Duration, mut bytes: Vec<u8>, blackouts: &Blackouts) {
        self.stats.datagrams_in += 1;
        self.stats.bytes_in += bytes.len() as u64;
        if blackouts.active(now) {
            self.stats.blacked_out += 1;
            return;
        }
        let lost = self.rng.r#gen::<f64>() < self.faults.loss;
        let corrupt = self.rng.r#gen::<f64>() < self.faults.corrupt;
        let duplicate = self.rng.r#gen::<f64>() < self.faults.duplicate;
        let delays = [self.draw_delay(), self.draw_delay()];
        let reorder = self.rng.r#gen::<f64>() < self.faults.reorder;
        if lost {
            self.stats.lost += 1;
            return;
        }
        if self.queued() >= MAX_QUEUED {
            self.stats.overflow += 1;
            return;
        }
        if corrupt {
            self.corrupt(&mut bytes);
            self.stats.corrupted += 1;
        }
        let copy = duplicate.then(|| bytes.clone());
        if reorder && self.held.is_none() {
            self.stats.reordered += 1;
            self.held = Some(Held {
                arrived: now,
                deadline: now
                    + delays[0]
                    + Duration::from_secs_f64(self.faults.reorder_max_hold_ms / 1000.0),
                bytes,
            });
        } else {
            let due = now + delays[0];
            self.schedule(now, due, bytes);
            // Whatever was held goes right behind this one.
            if let Some(h) = self.held.take() {
                self.schedule(h.arrived, due.max(h.arrived), h.bytes);
            }
        }
        if let Some(c) = copy {
            self.stats.duplicated += 1;
            self.schedule(now, now + delays[1], c);
        }
    }

    /// When the next datagram falls due (or a held one stops waiting).
    pub fn next_due(&self) -> Option<Duration> {
        let q = self.queue.peek().map(|Reverse(p)| p.due);
        let h = self.held.as_ref().map(|h| h.deadline);
        match (q, h) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The datagrams due at `now`, in due order. One whose due time falls in a blackout is
    /// dropped there: nothing is delivered inside a window, whenever it arrived.
    pub fn pop_due(&mut self, now: Duration, blackouts: &Blackouts) -> Vec<Vec<u8>> {
        if let Some(h) = &self.held
            && h.deadline <= now
        {
            let h = self.held.take().expect("held");
            self.schedule(h.arrived, h.deadline, h.bytes);
        }
        let mut out = Vec::new();
        while let Some(Reverse(p)) = self.queue.peek() {
            if p.due > now {
                break;
            }
            let Reverse(p) = self.queue.pop().expect("peeked");
            if blackouts.active(p.due) {
                self.stats.blacked_out += 1;
                continue;
            }
            self.stats.passed += 1;
            self.stats.delay.record(p.due - p.arrived);
            out.push(p.bytes);
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::faults::Blackout;

    fn ms(v: u64) -> Duration {
        Duration::from_millis(v)
    }

    /// Feeds `n` datagrams (payload = index, 4 bytes) at 1 ms intervals and collects what
    /// comes out and when, polling every millisecond.
    fn drive(d: &mut Direction, n: u32, blackouts: &Blackouts) -> Vec<(Duration, Vec<u8>)> {
        let mut out = Vec::new();
        let mut t = 0u64;
        loop {
            if t < n as u64 {
                d.push(ms(t), (t as u32).to_le_bytes().to_vec(), blackouts);
            }
            for b in d.pop_due(ms(t), blackouts) {
                out.push((ms(t), b));
            }
            if t >= n as u64 && d.queued() == 0 {
                break;
            }
            t += 1;
            assert!(t < n as u64 + 120_000, "queue never drained");
        }
        out
    }

    fn index(b: &[u8]) -> u32 {
        u32::from_le_bytes(b.try_into().unwrap())
    }

    #[test]
    fn the_same_seed_and_input_give_the_same_output_and_another_seed_does_not() {
        let f = Faults {
            loss: 0.2,
            delay_ms: 50.0,
            jitter_ms: 30.0,
            reorder: 0.05,
            duplicate: 0.05,
            corrupt: 0.05,
            ..Faults::NONE
        };
        let none = Blackouts::default();
        let a = drive(&mut Direction::new(f, 7, 0), 5000, &none);
        let b = drive(&mut Direction::new(f, 7, 0), 5000, &none);
        let c = drive(&mut Direction::new(f, 8, 0), 5000, &none);
        let other_stream = drive(&mut Direction::new(f, 7, 1), 5000, &none);
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert_ne!(a, other_stream, "the two directions draw independently");
    }

    #[test]
    fn loss_rate_lies_within_binomial_bounds() {
        let n = 100_000u32;
        for p in [0.01, 0.2, 0.5] {
            let mut d = Direction::new(
                Faults {
                    loss: p,
                    ..Faults::NONE
                },
                3,
                0,
            );
            let out = drive(&mut d, n, &Blackouts::default());
            let lost = d.stats.lost as f64;
            let mean = n as f64 * p;
            let sd = (n as f64 * p * (1.0 - p)).sqrt();
            assert!(
                (lost - mean).abs() < 5.0 * sd,
                "p {p}: lost {lost}, expected {mean} ± {sd}"
            );
            assert_eq!(out.len() as u64 + d.stats.lost, n as u64);
        }
    }

    #[test]
    fn every_delay_lies_within_delay_plus_minus_jitter_and_jitter_reorders() {
        let f = Faults {
            delay_ms: 50.0,
            jitter_ms: 30.0,
            ..Faults::NONE
        };
        let mut d = Direction::new(f, 11, 0);
        let out = drive(&mut d, 20_000, &Blackouts::default());
        assert_eq!(out.len(), 20_000);
        let mut min = u64::MAX;
        let mut max = 0;
        let mut overtaken = 0;
        let mut last = 0;
        for (t, b) in &out {
            let i = index(b) as u64;
            // Sent at i ms; polled every ms, so due time rounds up by < 1 ms.
            let delay = t.as_millis() as u64 - i;
            min = min.min(delay);
            max = max.max(delay);
            if i < last {
                overtaken += 1;
            }
            last = last.max(i);
        }
        assert!(min >= 20 && max <= 81, "delays in [{min}, {max}] ms");
        assert!(
            min <= 22 && max >= 78,
            "uniform over the whole range: [{min}, {max}]"
        );
        assert!(
            overtaken > 1000,
            "jitter of 60 ms over 1 ms spacing reorders"
        );
    }

    #[test]
    fn a_blackout_drops_everything_in_its_window_and_nothing_outside() {
        let w = Blackout {
            start_s: 1.0,
            duration_s: 0.5,
        };
        let blackouts = Blackouts::new(vec![w]);
        // With a delay, datagrams sent just before the window fall due inside it.
        let f = Faults {
            delay_ms: 100.0,
            ..Faults::NONE
        };
        let mut d = Direction::new(f, 1, 0);
        let out = drive(&mut d, 3000, &blackouts);
        for (t, b) in &out {
            let sent = Duration::from_millis(index(b) as u64);
            assert!(!w.contains(*t), "delivered at {t:?} inside the window");
            assert!(!w.contains(sent), "sent at {sent:?} inside the window");
        }
        // Sent in [0.9, 1.5) s: due in the window (0.9–1.0) or sent in it (1.0–1.5).
        assert_eq!(d.stats.blacked_out, 600);
        assert_eq!(out.len(), 2400);
    }

    #[test]
    fn duplication_and_corruption_counts_follow_their_probabilities() {
        let n = 50_000u32;
        let f = Faults {
            duplicate: 0.1,
            corrupt: 0.1,
            ..Faults::NONE
        };
        let mut d = Direction::new(f, 5, 0);
        let out = drive(&mut d, n, &Blackouts::default());
        let sd = (n as f64 * 0.1 * 0.9).sqrt();
        for (what, k) in [
            ("duplicated", d.stats.duplicated),
            ("corrupted", d.stats.corrupted),
        ] {
            assert!(
                (k as f64 - 5000.0).abs() < 5.0 * sd,
                "{what} {k} of {n} at p 0.1"
            );
        }
        assert_eq!(out.len() as u64, n as u64 + d.stats.duplicated);
        // A corrupted datagram is changed: flipped (same length, other bytes) or truncated.
        let changed = out
            .iter()
            .filter(|(_, b)| b.len() != 4 || index(b) >= n)
            .count() as u64;
        let intact = out.len() as u64 - changed;
        assert!(changed > 0);
        // Flips may land on a byte and still give an index < n, so `changed` undercounts;
        // but it can never exceed what was corrupted (and duplicated from a corrupt one).
        assert!(changed <= 2 * d.stats.corrupted, "{changed}");
        assert!(intact >= n as u64 - d.stats.corrupted);
    }

    #[test]
    fn a_reordered_datagram_goes_out_right_behind_the_next_or_after_its_hold() {
        let f = Faults {
            reorder: 1.0,
            reorder_max_hold_ms: 50.0,
            ..Faults::NONE
        };
        let none = Blackouts::default();
        let mut d = Direction::new(f, 1, 0);
        d.push(ms(0), vec![1], &none);
        assert!(d.pop_due(ms(0), &none).is_empty(), "held");
        d.push(ms(10), vec![2], &none); // held slot taken: 2 passes, 1 right behind
        assert_eq!(d.pop_due(ms(10), &none), vec![vec![2], vec![1]]);
        d.push(ms(20), vec![3], &none);
        assert!(d.pop_due(ms(69), &none).is_empty());
        assert_eq!(d.next_due(), Some(ms(70)));
        assert_eq!(
            d.pop_due(ms(70), &none),
            vec![vec![3]],
            "released after its hold"
        );
        assert_eq!(d.stats.reordered, 2);
    }

    #[test]
    fn the_queue_is_bounded() {
        let f = Faults {
            delay_ms: 10_000.0,
            ..Faults::NONE
        };
        let none = Blackouts::default();
        let mut d = Direction::new(f, 1, 0);
        for i in 0..(MAX_QUEUED + 10) {
            d.push(Duration::from_micros(i as u64), vec![0; 8], &none);
        }
        assert_eq!(d.queued(), MAX_QUEUED);
        assert_eq!(d.stats.overflow, 10);
    }
}
