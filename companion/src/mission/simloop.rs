//! The companion's control step flown against the emulator in-process, in lockstep and
//! without sockets: the emulator's [`Sim`] is stepped at its physics rate, every
//! LOCAL_POSITION_NED it emits is handed to the same [`Controller`] `run` uses, and the
//! setpoint goes back as the same MANUAL_CONTROL / RC_CHANNELS_OVERRIDE message, before
//! simulated time moves on.
//!
//! It sends what the companion sends over a link (GCS HEARTBEAT every second of vehicle
//! time, SET_MESSAGE_INTERVAL, DO_SET_MODE ALT_HOLD, arming, the dive) and reads what it
//! reads (ATTITUDE for the heading, the PilotGain NAMED_VALUE_FLOAT), so the vehicle's
//! failsafes and pilot-gain scaling act as on a real link. Deterministic for a seed, and as
//! fast as the CPU allows: `companion tune --verify` flies proposals with it, and tests fly
//! whole seed missions with the paper's parameters on the T200 model.
//!
//! # Link model
//! [`LinkModel`] puts a seeded link between the two: each message is delayed by its
//! direction's delay plus a uniform jitter (so messages overtake each other, as over a
//! real network), or lost. Down: everything the vehicle sends (odometry, attitude,
//! TIMESYNC answers). Up: setpoints, heartbeats and TIMESYNC requests; a lost or late
//! setpoint leaves the vehicle on the previous one, as ArduSub holds the last pilot input
//! until its 3 s timeout. The set-up commands (stream rates, mode, arming) skip the model:
//! over a real link they are retried until acknowledged. Here the vehicle is not held for
//! the companion: simulated time runs on while messages travel, as with a real vehicle.
//! The companion measures the delay with TIMESYNC once a (simulated) second and the
//! controller predicts over it (`[latency]`), as `run` does over UDP.

use crate::config::controller::ControllerConfig;
use crate::control::actuator::ActuatorModel;
use crate::control::ppc::Measurement;
use crate::control::{Controller, FlightMetrics, Verdict, WatchdogParams};
use crate::link::timesync::TimeSync;
use crate::link::{self, MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED, Setpoint, SetpointKind};
use crate::output::csvlog::ControlRecord;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use planner::types::Leg;
use vehicle_emu::model::params::VehicleParams;
use vehicle_emu::sim::{Sim, SimConfig};

/// How an in-process flight is set up.
#[derive(Debug, Clone)]
pub struct SimFlight {
    pub controller: ControllerConfig,
    pub actuator: ActuatorModel,
    pub kind: SetpointKind,
    pub watchdog: WatchdogParams,
    /// The emulated vehicle (its current, noise and seed in `environment`).
    pub vehicle: VehicleParams,
    pub sim: SimConfig,
    /// Control rate requested (LOCAL_POSITION_NED and ATTITUDE), Hz.
    pub control_rate_hz: f64,
    /// Survey depth, m.
    pub depth_m: f64,
    /// Arm and dive timeouts (`[timeouts]` `arm_s`, `dive_s`), here on simulated time.
    pub timeouts: crate::config::timeouts::Timeouts,
    /// How the dive is flown (`[dive]`).
    pub dive: crate::config::dive::Dive,
    /// Keep every control.csv row in the outcome.
    pub keep_records: bool,
    /// Give up after this much simulated time, s (a harness guard; the watchdogs end
    /// a stuck mission long before).
    pub max_sim_s: f64,
    /// Loop delay, s: each setpoint reaches the vehicle this long after the sample it
    /// answers (a link's latency, or a paced emulator outrunning the companion); added
    /// to the up-link delay of `link`.
    pub loop_delay_s: f64,
    /// The link between companion and vehicle (default: none, instant and lossless).
    pub link: LinkModel,
}

/// One direction of a simulated link.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkDirection {
    /// Mean delay, s.
    pub delay_s: f64,
    /// Each message's delay is `delay_s` + uniform(−jitter, +jitter), at least 0, s.
    pub jitter_s: f64,
    /// Probability that a message is lost, [0, 1).
    pub loss: f64,
}

impl LinkDirection {
    fn is_ideal(&self) -> bool {
        self.delay_s == 0.0 && self.jitter_s == 0.0 && self.loss == 0.0
    }
}

/// A seeded link both ways; see the module doc.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LinkModel {
    /// Vehicle → companion.
    pub down: LinkDirection,
    /// Companion → vehicle.
    pub up: LinkDirection,
    pub seed: u64,
}

impl LinkModel {
    /// The same delay, jitter and loss both ways.
    pub fn symmetric(delay_s: f64, jitter_s: f64, loss: f64, seed: u64) -> Self {
        let d = LinkDirection {
            delay_s,
            jitter_s,
            loss,
        };
        LinkModel {
            down: d,
            up: d,
            seed,
        }
    }

    /// Delays and jitters finite, in [0, 10] s; loss in [0, 1).
    pub fn validate(&self) -> Result<(), String> {
        for (name, d) in [("down", &self.down), ("up", &self.up)] {
            for (what, v) in [("delay", d.delay_s), ("jitter", d.jitter_s)] {
                if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                    return Err(format!("link {name} {what} must be in [0, 10] s, got {v}"));
                }
            }
            if !(d.loss.is_finite() && (0.0..1.0).contains(&d.loss)) {
                return Err(format!(
                    "link {name} loss must be in [0, 1), got {}",
                    d.loss
                ));
            }
        }
        Ok(())
    }
}

/// splitmix64: a small, seeded, portable generator (the flight must be a function of the seed).
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Messages in flight one way, delivered in order of arrival time (then of sending).
struct Channel {
    dir: LinkDirection,
    rng: Rng,
    seq: u64,
    /// (arrival µs, sequence, message), sorted.
    queue: std::collections::VecDeque<(u64, u64, MavMessage)>,
    lost: u64,
    sent: u64,
}

impl Channel {
    fn new(dir: LinkDirection, seed: u64) -> Self {
        Channel {
            dir,
            rng: Rng(seed),
            seq: 0,
            queue: Default::default(),
            lost: 0,
            sent: 0,
        }
    }

    /// Sends at `now_us`; `Some(msg)` when it arrives at once (an ideal direction).
    fn send(&mut self, now_us: u64, msg: MavMessage) -> Option<MavMessage> {
        self.sent += 1;
        if self.dir.is_ideal() {
            return Some(msg);
        }
        if self.dir.loss > 0.0 && self.rng.next_f64() < self.dir.loss {
            self.lost += 1;
            return None;
        }
        let jitter = if self.dir.jitter_s > 0.0 {
            (2.0 * self.rng.next_f64() - 1.0) * self.dir.jitter_s
        } else {
            0.0
        };
        let at = now_us + ((self.dir.delay_s + jitter).max(0.0) * 1e6).round() as u64;
        self.seq += 1;
        let key = (at, self.seq);
        let i = self.queue.partition_point(|(t, s, _)| (*t, *s) <= key);
        self.queue.insert(i, (at, self.seq, msg));
        None
    }

    /// The next message arrived by `now_us`.
    fn arrived(&mut self, now_us: u64) -> Option<MavMessage> {
        if self.queue.front().is_some_and(|(t, _, _)| *t <= now_us) {
            self.queue.pop_front().map(|(_, _, m)| m)
        } else {
            None
        }
    }
}

impl SimFlight {
    pub fn new(controller: ControllerConfig, vehicle: VehicleParams) -> Self {
        let actuator = ActuatorModel::new(&vehicle, true, 0.0);
        SimFlight {
            controller,
            actuator,
            kind: SetpointKind::ManualControl,
            watchdog: WatchdogParams::default(),
            vehicle,
            sim: SimConfig {
                pos_delay_s: 5.0,
                speedup: 0.0,
                ..SimConfig::default()
            },
            control_rate_hz: 20.0,
            depth_m: crate::config::mission::DEFAULT_SURVEY_DEPTH_M,
            timeouts: crate::config::timeouts::Timeouts::default(),
            dive: crate::config::dive::Dive::default(),
            keep_records: false,
            max_sim_s: 100_000.0,
            loop_delay_s: 0.0,
            link: LinkModel::default(),
        }
    }
}

/// How it ended.
#[derive(Debug, Clone, PartialEq)]
pub enum SimEnding {
    Completed,
    Stalled {
        waypoint: usize,
        total: usize,
    },
    TimeLimit,
    /// The vehicle disarmed (a failsafe), or would not arm / dive.
    Vehicle(String),
}

/// What an in-process flight measured.
#[derive(Debug, Clone)]
pub struct SimOutcome {
    pub ending: SimEnding,
    pub metrics: FlightMetrics,
    pub records: Vec<ControlRecord>,
    /// Simulated seconds from boot to the end.
    pub sim_time_s: f64,
    /// Seconds spent diving.
    pub dive_s: f64,
    /// Messages lost on the link model, [down, up].
    pub link_lost: [u64; 2],
}

const GCS: MavHeader = MavHeader {
    system_id: 255,
    component_id: 190,
    sequence: 0,
};

fn command(sim: &Sim, command: MavCmd, p1: f32, p2: f32) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        command,
        param1: p1,
        param2: p2,
        target_system: sim.header().system_id as u8,
        target_component: sim.cfg.compid,
        ..Default::default()
    })
}

enum Phase {
    Boot,
    Arming,
    Dive { since_s: f64 },
    Fly,
}

/// Flies `path` in-process; see the module doc.
pub fn fly(path: &[[f64; 2]], legs: &[Leg], f: &SimFlight) -> Result<SimOutcome, String> {
    let mut ctrl = Controller::new(
        path,
        legs,
        &f.controller,
        f.actuator.clone(),
        f.kind,
        f.watchdog.clone(),
    )
    .map_err(|e| e.to_string())?;
    let mut sim = Sim::new(f.sim.clone(), f.vehicle.clone());
    let interval_us = (1e6 / f.control_rate_hz).round() as f32;
    for id in [MSG_ID_LOCAL_POSITION_NED, MSG_ID_ATTITUDE] {
        let m = command(
            &sim,
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
            id as f32,
            interval_us,
        );
        sim.handle(0, &GCS, &m);
    }
    let heartbeat = link::gcs_heartbeat();
    let target = (sim.header().system_id as u8, sim.cfg.compid);
    f.link.validate()?;
    if !(f.loop_delay_s.is_finite() && f.loop_delay_s >= 0.0) {
        return Err(format!("loop delay must be >= 0 s, got {}", f.loop_delay_s));
    }
    let mut up_dir = f.link.up;
    up_dir.delay_s += f.loop_delay_s;
    let mut up = Channel::new(up_dir, f.link.seed ^ 0x5550);
    let mut down = Channel::new(f.link.down, f.link.seed ^ 0x444f_574e);
    let kind = f.kind;
    // Everything the companion sends over the link goes up through the model.
    let uplink = |up: &mut Channel, sim: &mut Sim, msg: MavMessage| {
        if let Some(m) = up.send(sim.time_us(), msg) {
            sim.handle(0, &GCS, &m);
        }
    };
    let send = |up: &mut Channel, sim: &mut Sim, sp: Setpoint, gain: f64| {
        let (msg, _) = link::encode_setpoint(sp, kind, gain, target.0, target.1);
        uplink(up, sim, msg);
    };
    // The companion's clock is simulated time here: TIMESYNC measures the model's delay.
    let mut timesync = TimeSync::default();
    let mut next_timesync_ms = 0u32;
    let mut last_sample_ms: Option<u32> = None;
    let mut attitude_ms: Option<u32> = None;
    let mut yaw_rad = 0.0;
    let mut gain = 0.5;
    let mut next_heartbeat_ms = 0u32;
    let mut phase = Phase::Boot;
    let mut records = Vec::new();
    let mut dive_s = 0.0;
    let ending = 'outer: loop {
        sim.step();
        while let Some(m) = up.arrived(sim.time_us()) {
            sim.handle(0, &GCS, &m);
        }
        let now_ms = sim.time_boot_ms();
        let now_ns = sim.time_us() as i64 * 1000;
        if now_ms >= next_heartbeat_ms {
            uplink(&mut up, &mut sim, heartbeat.clone());
            if matches!(phase, Phase::Boot) {
                // Neutral input before the position estimate, as `run`'s keep-alive.
                send(&mut up, &mut sim, Setpoint::NEUTRAL, gain);
            }
            next_heartbeat_ms = now_ms + 1000;
        }
        if now_ms >= next_timesync_ms {
            let req = timesync.request(now_ns);
            uplink(&mut up, &mut sim, req);
            next_timesync_ms = now_ms + 1000;
        }
        if now_ms as f64 / 1000.0 > f.max_sim_s {
            break SimEnding::Vehicle(format!("no ending after {} s", f.max_sim_s));
        }
        let sent: Vec<_> = sim.drain_outbox().map(|o| o.msg).collect();
        let mut outbox: Vec<MavMessage> = Vec::new();
        for msg in sent {
            outbox.extend(down.send(sim.time_us(), msg));
        }
        while let Some(m) = down.arrived(sim.time_us()) {
            outbox.push(m);
        }
        for msg in outbox {
            match msg {
                // The latest attitude: an overtaken older one is no news.
                MavMessage::ATTITUDE(a) if attitude_ms.is_none_or(|t| a.time_boot_ms >= t) => {
                    attitude_ms = Some(a.time_boot_ms);
                    yaw_rad = a.yaw as f64;
                }
                MavMessage::TIMESYNC(t) => {
                    timesync.on_timesync(&t, now_ns);
                }
                MavMessage::NAMED_VALUE_FLOAT(n)
                    if n.name.to_str().is_ok_and(|s| s == "PilotGain") =>
                {
                    gain = n.value as f64;
                }
                MavMessage::LOCAL_POSITION_NED(p) => {
                    // A sample overtaken by a newer one is stale, as in `run`: not answered.
                    if last_sample_ms.is_some_and(|l| p.time_boot_ms <= l) {
                        continue;
                    }
                    last_sample_ms = Some(p.time_boot_ms);
                    timesync.observe_sample_age(p.time_boot_ms, now_ns);
                    let t_s = p.time_boot_ms as f64 / 1000.0;
                    match phase {
                        Phase::Boot => {
                            send(&mut up, &mut sim, Setpoint::NEUTRAL, gain);
                            if t_s > 3.0 {
                                let m = command(&sim, MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 2.0);
                                sim.handle(0, &GCS, &m);
                                phase = Phase::Arming;
                            }
                        }
                        Phase::Arming => {
                            send(&mut up, &mut sim, Setpoint::NEUTRAL, gain);
                            let m = command(&sim, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0);
                            sim.handle(0, &GCS, &m);
                            if sim.autopilot.armed {
                                phase = Phase::Dive { since_s: t_s };
                            } else if t_s > f.timeouts.arm_s {
                                break 'outer SimEnding::Vehicle("would not arm".into());
                            }
                        }
                        Phase::Dive { since_s } => {
                            if p.z as f64 >= f.depth_m - f.dive.depth_tolerance_m {
                                send(&mut up, &mut sim, Setpoint::NEUTRAL, gain);
                                dive_s = t_s - since_s;
                                phase = Phase::Fly;
                            } else if t_s - since_s > f.timeouts.dive_s {
                                break 'outer SimEnding::Vehicle("did not reach the depth".into());
                            } else {
                                let down = Setpoint {
                                    heave: f.dive.heave,
                                    ..Setpoint::NEUTRAL
                                };
                                send(&mut up, &mut sim, down, gain);
                            }
                        }
                        Phase::Fly => {
                            if !sim.autopilot.armed {
                                break 'outer SimEnding::Vehicle("the vehicle disarmed".into());
                            }
                            let meas = Measurement {
                                t_s,
                                pos_ned_m: [p.x as f64, p.y as f64],
                                vel_ned_mps: [p.vx as f64, p.vy as f64],
                                yaw_rad,
                            };
                            ctrl.set_measured_rtt(timesync.rtt_s());
                            let (out, _) = ctrl.step(p.time_boot_ms, &meas, p.z as f64, gain);
                            match out.verdict {
                                Verdict::Fly => {}
                                Verdict::Completed => break 'outer SimEnding::Completed,
                                Verdict::Stalled {
                                    waypoint, total, ..
                                } => break 'outer SimEnding::Stalled { waypoint, total },
                                Verdict::TimeLimit { .. } => break 'outer SimEnding::TimeLimit,
                            }
                            send(&mut up, &mut sim, out.setpoint, gain);
                            if f.keep_records
                                && let Some(r) = out.record
                            {
                                records.push(r);
                            }
                        }
                    }
                }
                _ => {}
            }
        }
    };
    ctrl.metrics.latency.timesync = Some(timesync.stats());
    Ok(SimOutcome {
        ending,
        metrics: ctrl.metrics,
        records,
        sim_time_s: sim.time_us() as f64 * 1e-6,
        dive_s,
        link_lost: [down.lost, up.lost],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::mission::Mission;
    use crate::control::invariants::assert_within_saturation;

    /// Plans a mission file (or bare workspace) of the repository and flies it in-process.
    fn fly_mission(rel: &str, tweak: impl FnOnce(&mut SimFlight)) -> (SimOutcome, planner::Plan) {
        let m = Mission::load(&crate::config::mission::repo_root().join(rel)).unwrap();
        let ws = planner::workspace::load(&m.workspace_path, &Default::default())
            .unwrap()
            .workspace;
        let plan = planner::pipeline::plan(&ws, &m.planner).unwrap();
        let mut f = SimFlight::new(m.controller.clone(), m.actuator_vehicle.clone());
        f.depth_m = m.vehicle.depth_m.unwrap();
        tweak(&mut f);
        (fly(&plan.path, &plan.legs, &f).unwrap(), plan)
    }

    /// Section 4.3's parameters, unchanged, on the emulator's T200 model (dead band, curve,
    /// lag): the whole mission inside the funnel, within τ_max, with its coverage, in
    /// about the time the path takes at cruise speed.
    fn assert_funnel_held(o: &SimOutcome, plan: &planner::Plan, f_tau_max: [f64; 2]) {
        assert_eq!(o.ending, SimEnding::Completed);
        let m = &o.metrics;
        assert_eq!(m.funnel_violations, 0, "max |e|/rho {}", m.max_error_ratio);
        assert!(m.max_error_ratio < 1.0);
        for (t, lim) in m.max_abs_tau.iter().zip(f_tau_max) {
            assert!(*t <= lim + 1e-12, "{:?}", m.max_abs_tau);
        }
        let cov = crate::output::report::flown_coverage(plan, &m.trajectory).coverage;
        assert!(cov >= 0.98, "coverage {cov}");
        let nominal = plan.path_length_m / 0.3;
        assert!(
            m.mission_time_s <= 1.3 * nominal,
            "{} vs {nominal}",
            m.mission_time_s
        );
    }

    #[test]
    fn left_seed_mission_holds_section_4_3_funnels_on_the_t200_model() {
        let (o, plan) = fly_mission("params/missions/left.toml", |f| f.keep_records = true);
        assert_funnel_held(&o, &plan, [0.3, 0.5]);
        let surge: Vec<f64> = o.records.iter().map(|r| r.tau_sat[0]).collect();
        let sway: Vec<f64> = o.records.iter().map(|r| r.tau_sat[1]).collect();
        assert_within_saturation(&surge, 0.3);
        assert_within_saturation(&sway, 0.5);
        assert!(surge.len() as u64 == o.metrics.steps);
        // And the thrust does not chatter between its limits to hold it (real T200s
        // would buzz): under 1 % of the steps saturated on either axis.
        for i in 0..2 {
            assert!(
                o.metrics.saturated_steps[i] * 100 < o.metrics.steps,
                "axis {i}: {} of {} steps saturated",
                o.metrics.saturated_steps[i],
                o.metrics.steps
            );
        }
    }

    #[test]
    fn right_seed_mission_holds_its_funnels_against_a_current() {
        let (o, plan) = fly_mission("params/missions/right.toml", |f| {
            f.vehicle.environment.current_ned_mps = [0.0, 0.1, 0.0];
        });
        assert_funnel_held(&o, &plan, [0.3, 0.5]);
    }

    #[test]
    fn compensation_keeps_the_mission_on_time_under_loop_delay() {
        // 50 ms between sample and setpoint (a tether, or a paced emulator the companion
        // lags behind): with the dead band and curve compensated the mission keeps its
        // pace; sent uncompensated, the small demands at every stop vanish in the dead
        // band and the vehicle creeps (measured 3416 s against 3467 s on this mission).
        let delayed = |f: &mut SimFlight| f.loop_delay_s = 0.05;
        let (with, plan) = fly_mission("params/missions/left.toml", delayed);
        let (without, _) = fly_mission("params/missions/left.toml", |f| {
            delayed(f);
            f.actuator = ActuatorModel::new(&f.vehicle, false, 0.0);
        });
        assert_funnel_held(&with, &plan, [0.3, 0.5]);
        assert!(
            with.metrics.mission_time_s < without.metrics.mission_time_s,
            "{} vs {}",
            with.metrics.mission_time_s,
            without.metrics.mission_time_s
        );
    }

    /// The box of tests/tests/e2e_mission.rs: 10 m × 6 m swept at a 1 m footprint.
    fn box_plan() -> planner::Plan {
        let mut path = Vec::new();
        for i in 0..6 {
            let y = 0.5 + i as f64;
            let (a, b) = if i % 2 == 0 { (0.5, 9.5) } else { (9.5, 0.5) };
            path.push([a, y]);
            path.push([b, y]);
        }
        serde_json::from_value(serde_json::json!({
            "workspace": {"name": "box", "footprint_m": 1.0,
                "boundary": [[0.0, 0.0], [10.0, 0.0], [10.0, 6.0], [0.0, 6.0]], "obstacles": []},
            "decomposition": "none", "transitions": "straight", "num_sweeps": 6, "num_turns": 5,
            "sweep_length_m": 54.0, "transition_length_m": 5.0, "path_length_m": 59.0,
            "path": path, "legs": [], "cells": [], "sweeps": [], "planned_coverage": 1.0,
            "transitions_leaving_free_water": 0, "closed": false, "timings_ms": {}
        }))
        .unwrap()
    }

    fn fly_box(tweak: impl FnOnce(&mut SimFlight)) -> (SimOutcome, planner::Plan) {
        let m =
            Mission::load(&crate::config::mission::repo_root().join("params/missions/left.toml"))
                .unwrap();
        let plan = box_plan();
        let mut f = SimFlight::new(m.controller.clone(), m.actuator_vehicle.clone());
        f.depth_m = m.vehicle.depth_m.unwrap();
        tweak(&mut f);
        (fly(&plan.path, &plan.legs, &f).unwrap(), plan)
    }

    fn coverage(o: &SimOutcome, plan: &planner::Plan) -> f64 {
        crate::output::report::flown_coverage(plan, &o.metrics.trajectory).coverage
    }

    /// The bad link: 50 ± 30 ms each way and 20 % loss both ways.
    fn bad_link(f: &mut SimFlight) {
        f.link = LinkModel::symmetric(0.05, 0.03, 0.2, 1);
    }

    fn uncompensated(f: &mut SimFlight) {
        f.controller.latency.compensate = false;
    }

    #[test]
    fn the_box_completes_over_a_delayed_lossy_link_with_latency_compensation() {
        let (o, plan) = fly_box(bad_link);
        assert_eq!(o.ending, SimEnding::Completed);
        let cov = coverage(&o, &plan);
        assert!(cov >= 0.93, "coverage {cov}");
        assert!(
            o.link_lost[0] > 0 && o.link_lost[1] > 0,
            "{:?}",
            o.link_lost
        );
        // TIMESYNC measured the model's round trip (100 ms mean) and the law used it.
        let lat = &o.metrics.latency;
        let ts = lat.timesync.as_ref().unwrap();
        let rtt = ts.rtt_median_ms.unwrap();
        assert!((90.0..=115.0).contains(&rtt), "{ts:?}");
        assert!(ts.samples > 100 && ts.unanswered > 0, "{ts:?}");
        assert!(lat.compensation && lat.dead_time_mean_ms > 250.0, "{lat:?}");
        // The same flight without it crawls and breaks the funnel (measured: time limit,
        // coverage 0.83, 664 violations).
        let (without, _) = fly_box(|f| {
            bad_link(f);
            uncompensated(f);
        });
        assert_eq!(without.metrics.latency.dead_time_max_ms, 0.0);
        assert!(
            without.metrics.funnel_violations > o.metrics.funnel_violations
                && without.metrics.mission_time_s > o.metrics.mission_time_s,
            "with: {} violations, {} s; without: {} violations, {} s",
            o.metrics.funnel_violations,
            o.metrics.mission_time_s,
            without.metrics.funnel_violations,
            without.metrics.mission_time_s
        );
    }

    #[test]
    fn the_left_mission_completes_over_a_delayed_lossy_link_with_latency_compensation() {
        let (o, plan) = fly_mission("params/missions/left.toml", bad_link);
        assert_eq!(o.ending, SimEnding::Completed);
        let cov = coverage(&o, &plan);
        assert!(cov >= 0.93, "coverage {cov}");
        for (t, lim) in o.metrics.max_abs_tau.iter().zip([0.3, 0.5]) {
            assert!(*t <= lim + 1e-12, "{:?}", o.metrics.max_abs_tau);
        }
    }

    #[test]
    fn latency_compensation_leaves_the_ideal_link_as_it_was() {
        for rel in ["box", "params/missions/left.toml"] {
            let fly_it = |tweak: fn(&mut SimFlight)| {
                if rel == "box" {
                    fly_box(tweak)
                } else {
                    fly_mission(rel, tweak)
                }
            };
            let (with, plan) = fly_it(|_| {});
            let (without, _) = fly_it(uncompensated);
            assert_eq!(with.ending, SimEnding::Completed, "{rel}");
            assert_eq!(with.metrics.funnel_violations, 0, "{rel}");
            assert!(with.metrics.max_error_ratio < 1.0, "{rel}");
            // Only the vehicle's input hold is predicted over on an ideal link.
            assert!(with.metrics.latency.dead_time_max_ms < 5.0, "{rel}");
            let (cw, co) = (coverage(&with, &plan), coverage(&without, &plan));
            assert!(cw >= co - 1e-3, "{rel}: coverage {cw} vs {co}");
            assert!(
                with.metrics.mission_time_s <= without.metrics.mission_time_s * 1.01,
                "{rel}: {} s vs {} s",
                with.metrics.mission_time_s,
                without.metrics.mission_time_s
            );
            assert!(
                with.metrics.max_error_ratio <= without.metrics.max_error_ratio + 0.05,
                "{rel}"
            );
        }
    }

    #[test]
    fn the_link_model_delays_reorders_and_loses_as_seeded() {
        let dir = LinkDirection {
            delay_s: 0.05,
            jitter_s: 0.03,
            loss: 0.2,
        };
        let run = |seed| {
            let mut ch = Channel::new(dir, seed);
            let mut got = Vec::new();
            for k in 0..2000u64 {
                let now = k * 10_000; // a message every 10 ms
                let msg = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: k as u32,
                    ..Default::default()
                });
                assert!(ch.send(now, msg).is_none());
                while let Some(MavMessage::HEARTBEAT(h)) = ch.arrived(now) {
                    got.push((h.custom_mode as u64, now));
                }
            }
            (got, ch.lost)
        };
        let (got, lost) = run(7);
        assert_eq!(run(7), (got.clone(), lost), "a function of the seed");
        assert_ne!(run(8).0, got);
        assert!((300..500).contains(&lost), "lost {lost} of 2000");
        let delays: Vec<f64> = got
            .iter()
            .map(|(k, at)| (at - k * 10_000) as f64 * 1e-6)
            .collect();
        assert!(
            delays.iter().all(|d| (0.02..=0.09).contains(d)),
            "within 50 ± 30 ms (+ 10 ms steps)"
        );
        let mean = delays.iter().sum::<f64>() / delays.len() as f64;
        assert!((mean - 0.055).abs() < 0.005, "mean {mean}");
        assert!(got.windows(2).any(|w| w[1].0 < w[0].0), "jitter reorders");
        let ideal = LinkModel::default();
        let mut ch = Channel::new(ideal.up, 1);
        assert!(
            ch.send(0, MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()))
                .is_some()
        );
        assert!(LinkModel::symmetric(0.05, 0.03, 1.0, 1).validate().is_err());
        assert!(
            LinkModel::symmetric(f64::NAN, 0.0, 0.0, 1)
                .validate()
                .is_err()
        );
    }

    #[test]
    fn a_vehicle_that_cannot_make_headway_ends_stalled_by_the_watchdog() {
        // A 1 m/s current against a vehicle whose τ_max gives about 0.5 m/s: no progress.
        let (o, _) = fly_mission("params/missions/left.toml", |f| {
            f.vehicle.environment.current_ned_mps = [-1.0, -1.0, 0.0];
            f.watchdog.stall_s = 60.0;
        });
        match o.ending {
            SimEnding::Stalled { waypoint, total } => assert!(waypoint <= total),
            other => panic!("expected a stall, got {other:?}"),
        }
        // Ended within the stall limit of the last progress, long before the time limit.
        assert!(o.metrics.mission_time_s < o.metrics.time_limit_s);
    }
}
