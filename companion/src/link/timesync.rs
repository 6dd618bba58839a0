//! The link's delay, measured as the field does: MAVLink TIMESYNC round trips.
//!
//! A request carries our clock in `ts1` (ns) and `tc1 = 0`; ArduPilot
//! (`GCS_MAVLINK::handle_timesync`) answers every request with `ts1` mirrored and `tc1` its
//! boot clock at reception (ns), and ignores messages whose `tc1` is already set. The round
//! trip is then `now − ts1`. MAVROS (`sys_time.cpp`) and MAVSDK do the same and also derive
//! the clock offset `(ts1 + now − 2 tc1)/2`, which assumes the two directions take equally
//! long; we assume the same to turn the round trip into a one-way delay (RTT/2). A tether
//! or radio link is close to symmetric; where it is not, the loop's dead time (down + up)
//! is still the whole RTT, which is what the controller uses.
//!
//! [`TimeSync`] is pure: it reads no clock and owns no socket; the caller passes its own
//! monotonic time in ns (the link's wall clock, or simulated time in `simloop`).
//!
//! # Filter
//! Round trips are filtered by the **median of the last [`TimeSyncConfig::window`]**
//! samples. The median ignores up to half the window of outliers (a scheduling hiccup, a
//! burst in a queue) and, for a symmetric jitter, sits at the mean delay, which is what a
//! prediction of the state at the time the setpoint acts needs. The minimum (what clock
//! offset estimators prefer, the least-queued sample) would underestimate the typical delay
//! under jitter: for 50 ± 30 ms each way the minimum of 15 round trips is near 50 ms while
//! a setpoint takes 100 ms on average.
//!
//! # Which replies count
//! - a message with `tc1 == 0` is a request from someone else: not a sample;
//! - a reply whose `ts1` we did not send (another GCS's request, or a forged one), or sent
//!   more than [`TimeSyncConfig::max_outstanding`] requests ago, is unknown;
//! - a reply to a request older than one already answered arrived out of order: stale (it
//!   was overtaken, so its delay is older news than what we have);
//! - a round trip below 0 or above [`TimeSyncConfig::max_rtt_s`] is absurd (a clock jump
//!   of ours, or a reply so late that the link is dead anyway): rejected and counted.
//!
//! Each counts separately in [`TimeSyncStats`].

use mavlink::dialects::ardupilotmega::{MavMessage, TIMESYNC_DATA};
use serde::Serialize;
use std::collections::VecDeque;

/// How the estimator filters and what it accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimeSyncConfig {
    /// Round trips in the median filter.
    pub window: usize,
    /// Requests kept waiting for their reply; older ones count as lost.
    pub max_outstanding: usize,
    /// Longest round trip accepted, s: beyond ArduSub's 5 s GCS failsafe the link is
    /// considered dead, so anything above is rejected.
    pub max_rtt_s: f64,
}

impl Default for TimeSyncConfig {
    fn default() -> Self {
        TimeSyncConfig {
            window: 15,
            max_outstanding: 16,
            max_rtt_s: 5.0,
        }
    }
}

/// What one TIMESYNC did to the estimator.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TimeSyncEvent {
    /// A reply to one of ours: a round trip, s.
    Sample { rtt_s: f64 },
    /// A request (`tc1 == 0`) from someone else.
    Request,
    /// A reply to a request we did not send or no longer wait for.
    Unknown,
    /// A reply overtaken by the reply to a newer request.
    Stale,
    /// A round trip below 0 or above the limit, or a negative remote clock.
    Absurd,
}

/// Measured delay, for report.json.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimeSyncStats {
    pub requests: u64,
    /// Replies accepted as round-trip samples.
    pub samples: u64,
    pub rtt_median_ms: Option<f64>,
    pub rtt_p95_ms: Option<f64>,
    pub rtt_max_ms: Option<f64>,
    pub rtt_min_ms: Option<f64>,
    /// The filtered round trip at the end (median of the last window), ms.
    pub rtt_filtered_ms: Option<f64>,
    /// One-way delay estimate at the end: filtered RTT / 2 (symmetric link), ms.
    pub one_way_ms: Option<f64>,
    /// Requests never answered (lost either way, or answered too late).
    pub unanswered: u64,
    pub unknown_replies: u64,
    pub stale_replies: u64,
    pub absurd_replies: u64,
    /// Remote clock − ours at the end (median of the window's offsets), ms: how the
    /// vehicle's `time_boot_ms` maps onto our clock.
    pub clock_offset_ms: Option<f64>,
    /// Median age of odometry at arrival (our time of arrival − its `time_boot_ms` mapped
    /// onto our clock with the offset), ms: a cross-check of the down-link delay, valid when
    /// the vehicle's clock runs at our rate (not for an emulator at a speed-up).
    pub odometry_age_median_ms: Option<f64>,
}

/// Round trips kept for the run's statistics (a sample a second: hours).
const MAX_KEPT: usize = 1 << 16;

/// The TIMESYNC round-trip estimator; see the module doc.
#[derive(Debug, Clone)]
pub struct TimeSync {
    cfg: TimeSyncConfig,
    /// ts1 of requests waiting for their reply, oldest first.
    outstanding: VecDeque<i64>,
    last_ts1: Option<i64>,
    /// ts1 of requests answered or given up on (bounded): a reply to one is stale.
    retired: VecDeque<i64>,
    window: VecDeque<f64>,
    offsets_ns: VecDeque<f64>,
    all_rtt: Vec<f64>,
    ages: Vec<f64>,
    requests: u64,
    unanswered: u64,
    unknown: u64,
    stale: u64,
    absurd: u64,
}

impl Default for TimeSync {
    fn default() -> Self {
        Self::new(TimeSyncConfig::default())
    }
}

impl TimeSync {
    pub fn new(cfg: TimeSyncConfig) -> Self {
        let cfg = TimeSyncConfig {
            window: cfg.window.max(1),
            max_outstanding: cfg.max_outstanding.max(1),
            ..cfg
        };
        TimeSync {
            cfg,
            outstanding: VecDeque::new(),
            last_ts1: None,
            retired: VecDeque::new(),
            window: VecDeque::new(),
            offsets_ns: VecDeque::new(),
            all_rtt: Vec::new(),
            ages: Vec::new(),
            requests: 0,
            unanswered: 0,
            unknown: 0,
            stale: 0,
            absurd: 0,
        }
    }

    /// A request stamped `now_ns` (our monotonic clock, ns), to send to the vehicle. Stamps
    /// are kept strictly increasing (and non-zero) so that each reply names one request.
    #[allow(clippy::needless_update)]
    pub fn request(&mut self, now_ns: i64) -> MavMessage {
        let ts1 = match self.last_ts1 {
            Some(l) if now_ns <= l => l + 1,
            _ => now_ns.max(1),
        };
        self.last_ts1 = Some(ts1);
        self.outstanding.push_back(ts1);
        while self.outstanding.len() > self.cfg.max_outstanding {
            self.retire_oldest();
            self.unanswered += 1;
        }
        self.requests += 1;
        MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: 0,
            ts1,
            ..Default::default()
        })
    }

    /// Takes one received TIMESYNC at `now_ns` (the clock `request` was given).
    pub fn on_timesync(&mut self, msg: &TIMESYNC_DATA, now_ns: i64) -> TimeSyncEvent {
        if msg.tc1 == 0 {
            return TimeSyncEvent::Request;
        }
        let Some(pos) = self.outstanding.iter().position(|&t| t == msg.ts1) else {
            if self.retired.contains(&msg.ts1) {
                // One of ours, already answered, overtaken, or given up on.
                self.stale += 1;
                return TimeSyncEvent::Stale;
            }
            self.unknown += 1;
            return TimeSyncEvent::Unknown;
        };
        let rtt_ns = now_ns.saturating_sub(msg.ts1);
        let rtt_s = rtt_ns as f64 * 1e-9;
        if msg.tc1 < 0 || rtt_ns < 0 || rtt_s > self.cfg.max_rtt_s {
            if let Some(t) = self.outstanding.remove(pos) {
                self.retire(t);
            }
            self.absurd += 1;
            return TimeSyncEvent::Absurd;
        }
        // Everything sent before this request and still waiting was lost or is overtaken.
        for _ in 0..pos {
            self.retire_oldest();
            self.unanswered += 1;
        }
        self.retire_oldest();
        push_bounded(&mut self.window, rtt_s, self.cfg.window);
        // MAVROS's offset: remote − local at the midpoint of the round trip.
        let offset = msg.tc1 as f64 - (msg.ts1 as f64 + now_ns as f64) / 2.0;
        push_bounded(&mut self.offsets_ns, offset, self.cfg.window);
        if self.all_rtt.len() < MAX_KEPT {
            self.all_rtt.push(rtt_s);
        }
        TimeSyncEvent::Sample { rtt_s }
    }

    fn retire_oldest(&mut self) {
        if let Some(t) = self.outstanding.pop_front() {
            self.retire(t);
        }
    }

    fn retire(&mut self, ts1: i64) {
        self.retired.push_back(ts1);
        while self.retired.len() > 2 * self.cfg.max_outstanding {
            self.retired.pop_front();
        }
    }

    /// The filtered round trip, s (median of the window); `None` before the first reply.
    pub fn rtt_s(&self) -> Option<f64> {
        median(self.window.iter().copied().collect())
    }

    /// One-way delay estimate, s: the filtered round trip / 2 (a symmetric link).
    pub fn one_way_delay_s(&self) -> Option<f64> {
        self.rtt_s().map(|r| r / 2.0)
    }

    /// Remote clock − ours, ns (median of the window), once a reply came.
    pub fn clock_offset_ns(&self) -> Option<f64> {
        median(self.offsets_ns.iter().copied().collect())
    }

    /// Notes the arrival at `now_ns` of a sample stamped `time_boot_ms` by the vehicle and
    /// returns its age, s (needs the clock offset; `None` before the first reply).
    pub fn observe_sample_age(&mut self, time_boot_ms: u32, now_ns: i64) -> Option<f64> {
        let off = self.clock_offset_ns()?;
        let taken_local_ns = time_boot_ms as f64 * 1e6 - off;
        let age_s = (now_ns as f64 - taken_local_ns) * 1e-9;
        if self.ages.len() < MAX_KEPT && age_s.is_finite() {
            self.ages.push(age_s);
        }
        Some(age_s)
    }

    /// The run's figures.
    pub fn stats(&self) -> TimeSyncStats {
        let ms = |v: Option<f64>| v.map(|s| s * 1e3);
        let mut all = self.all_rtt.clone();
        all.sort_by(f64::total_cmp);
        TimeSyncStats {
            requests: self.requests,
            samples: self.all_rtt.len() as u64,
            rtt_median_ms: ms(quantile(&all, 0.5)),
            rtt_p95_ms: ms(quantile(&all, 0.95)),
            rtt_max_ms: ms(all.last().copied()),
            rtt_min_ms: ms(all.first().copied()),
            rtt_filtered_ms: ms(self.rtt_s()),
            one_way_ms: ms(self.one_way_delay_s()),
            unanswered: self.unanswered,
            unknown_replies: self.unknown,
            stale_replies: self.stale,
            absurd_replies: self.absurd,
            clock_offset_ms: self.clock_offset_ns().map(|o| o * 1e-6),
            odometry_age_median_ms: ms(median(self.ages.clone())),
        }
    }
}

fn push_bounded(q: &mut VecDeque<f64>, v: f64, n: usize) {
    q.push_back(v);
    while q.len() > n {
        q.pop_front();
    }
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    quantile(&v, 0.5)
}

/// Quantile of sorted values by linear interpolation.
fn quantile(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() {
        return None;
    }
    let x = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let (i, f) = (x.floor() as usize, x.fract());
    let next = sorted[(i + 1).min(sorted.len() - 1)];
    Some(sorted[i] + f * (next - sorted[i]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MavHeader;
    use vehicle_emu::model::params::VehicleParams;
    use vehicle_emu::sim::{Sim, SimConfig};

    const MS: i64 = 1_000_000;

    fn ts1_of(m: &MavMessage) -> i64 {
        match m {
            MavMessage::TIMESYNC(t) => {
                assert_eq!(t.tc1, 0, "a request has tc1 = 0");
                t.ts1
            }
            other => panic!("not a TIMESYNC: {other:?}"),
        }
    }

    #[allow(clippy::needless_update)]
    fn reply(ts1: i64, tc1: i64) -> TIMESYNC_DATA {
        TIMESYNC_DATA {
            tc1,
            ts1,
            ..Default::default()
        }
    }

    #[test]
    fn round_trips_are_matched_by_ts1_and_filtered_by_the_median() {
        let mut ts = TimeSync::default();
        assert_eq!(ts.rtt_s(), None);
        let mut t = 1_000 * MS;
        for k in 0..15 {
            let id = ts1_of(&ts.request(t));
            // 100 ms round trips, one 900 ms outlier: the median does not see it.
            let rtt = if k == 7 { 900 * MS } else { 100 * MS };
            let ev = ts.on_timesync(&reply(id, 5 * MS), t + rtt);
            assert_eq!(
                ev,
                TimeSyncEvent::Sample {
                    rtt_s: rtt as f64 * 1e-9
                }
            );
            t += 1_000 * MS;
        }
        assert!((ts.rtt_s().unwrap() - 0.1).abs() < 1e-12);
        assert!((ts.one_way_delay_s().unwrap() - 0.05).abs() < 1e-12);
        let s = ts.stats();
        assert_eq!((s.requests, s.samples), (15, 15));
        assert!((s.rtt_max_ms.unwrap() - 900.0).abs() < 1e-9);
        assert!((s.rtt_median_ms.unwrap() - 100.0).abs() < 1e-9);
    }

    #[test]
    fn requests_unknown_stale_and_absurd_replies_are_not_samples() {
        let mut ts = TimeSync::default();
        let a = ts1_of(&ts.request(10 * MS));
        let b = ts1_of(&ts.request(10 * MS)); // same clock: still a distinct stamp
        assert!(b > a);
        let c = ts1_of(&ts.request(30 * MS));
        // Someone's request, a reply to a stamp we never sent.
        assert_eq!(
            ts.on_timesync(&reply(a, 0), 40 * MS),
            TimeSyncEvent::Request
        );
        assert_eq!(
            ts.on_timesync(&reply(12_345, 7), 40 * MS),
            TimeSyncEvent::Unknown
        );
        // b's reply first; a's then arrives out of order: stale.
        assert!(matches!(
            ts.on_timesync(&reply(b, 7), 50 * MS),
            TimeSyncEvent::Sample { .. }
        ));
        assert_eq!(ts.on_timesync(&reply(a, 7), 55 * MS), TimeSyncEvent::Stale);
        // A duplicate of b's reply: no longer waited for.
        assert_eq!(ts.on_timesync(&reply(b, 7), 56 * MS), TimeSyncEvent::Stale);
        // A reply "before" its request (our clock went back) and one 10 s late.
        assert_eq!(ts.on_timesync(&reply(c, 7), 20 * MS), TimeSyncEvent::Absurd);
        let d = ts1_of(&ts.request(100 * MS));
        assert_eq!(
            ts.on_timesync(&reply(d, 7), 10_100 * MS),
            TimeSyncEvent::Absurd
        );
        let s = ts.stats();
        assert_eq!(s.samples, 1);
        assert_eq!(s.unknown_replies, 1);
        assert_eq!(s.stale_replies, 2);
        assert_eq!(s.absurd_replies, 2);
        assert_eq!(s.unanswered, 1, "a, overtaken by b");
        assert!((ts.rtt_s().unwrap() - 0.04).abs() < 1e-8); // b is 1 ns after a
    }

    #[test]
    fn unanswered_requests_are_bounded_and_counted() {
        let mut ts = TimeSync::new(TimeSyncConfig {
            max_outstanding: 4,
            ..TimeSyncConfig::default()
        });
        let first = ts1_of(&ts.request(MS));
        for k in 2..=10 {
            ts.request(k * MS);
        }
        assert_eq!(ts.stats().unanswered, 6);
        // Its reply, should it still come, is too late to count.
        assert_eq!(
            ts.on_timesync(&reply(first, 1), 11 * MS),
            TimeSyncEvent::Stale
        );
    }

    #[test]
    fn offset_and_sample_age_follow_the_remote_clock() {
        // The vehicle's clock is ours + 3 s; 40 ms down, 40 ms up.
        let mut ts = TimeSync::default();
        let t0 = 500 * MS;
        let id = ts1_of(&ts.request(t0));
        ts.on_timesync(&reply(id, t0 + 40 * MS + 3_000 * MS), t0 + 80 * MS);
        assert!((ts.clock_offset_ns().unwrap() - 3_000.0 * MS as f64).abs() < 1.0);
        // A sample stamped at our 600 ms (vehicle 3600 ms) arriving at our 640 ms: 40 ms old.
        let age = ts.observe_sample_age(3_600, 640 * MS).unwrap();
        assert!((age - 0.04).abs() < 1e-9, "{age}");
        assert!((ts.stats().odometry_age_median_ms.unwrap() - 40.0).abs() < 1e-6);
    }

    /// The emulator answers as ArduPilot does: requests only, ts1 mirrored, tc1 its boot
    /// clock in ns, on the link the request came in on.
    #[test]
    fn the_emulator_answers_requests_as_ardupilot_does() {
        let mut sim = Sim::new(SimConfig::default(), VehicleParams::default());
        for _ in 0..400 {
            sim.step();
        }
        let _ = sim.drain_outbox().count();
        let gcs = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: 0,
        };
        let mut ts = TimeSync::default();
        let req = ts.request(7 * MS);
        sim.handle(1, &gcs, &req);
        let out: Vec<_> = sim.drain_outbox().collect();
        let replies: Vec<_> = out
            .iter()
            .filter_map(|o| match &o.msg {
                MavMessage::TIMESYNC(t) => Some((o.link, t.clone())),
                _ => None,
            })
            .collect();
        assert_eq!(replies.len(), 1, "{out:?}");
        let (link, r) = replies[0].clone();
        assert_eq!(link, Some(1));
        assert_eq!(r.ts1, ts1_of(&req));
        assert_eq!(r.tc1, sim.time_us() as i64 * 1000);
        // A reply (tc1 set) is not answered.
        sim.handle(1, &gcs, &MavMessage::TIMESYNC(r.clone()));
        assert!(
            !sim.drain_outbox()
                .any(|o| matches!(o.msg, MavMessage::TIMESYNC(_)))
        );
        // And the estimator takes the answer.
        assert!(matches!(
            ts.on_timesync(&r, 27 * MS),
            TimeSyncEvent::Sample { .. }
        ));
        assert!((ts.rtt_s().unwrap() - 0.02).abs() < 1e-12);
    }
}
