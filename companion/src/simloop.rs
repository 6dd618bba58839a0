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

use crate::actuator::ActuatorModel;
use crate::control::{Controller, FlightMetrics, Verdict, WatchdogParams};
use crate::csvlog::ControlRecord;
use crate::link::{self, MSG_ID_ATTITUDE, MSG_ID_LOCAL_POSITION_NED, Setpoint, SetpointKind};
use crate::params::ControllerConfig;
use crate::ppc::Measurement;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::*;
use planner::types::Leg;
use vehicle_emu::params::VehicleParams;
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
    /// Keep every control.csv row in the outcome.
    pub keep_records: bool,
    /// Give up after this much simulated time, s (a harness guard; the watchdogs end
    /// a stuck mission long before).
    pub max_sim_s: f64,
    /// Loop delay, s: each setpoint reaches the vehicle this long after the sample it
    /// answers (a link's latency, or a paced emulator outrunning the companion).
    pub loop_delay_s: f64,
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
            depth_m: crate::mission::DEFAULT_SURVEY_DEPTH_M,
            keep_records: false,
            max_sim_s: 100_000.0,
            loop_delay_s: 0.0,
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

/// Setpoints on their way to the vehicle, delivered `delay_us` after they were sent.
struct DelayLine {
    delay_us: u64,
    queue: std::collections::VecDeque<(u64, MavMessage)>,
}

impl DelayLine {
    fn send(&mut self, sim: &mut Sim, msg: MavMessage) {
        if self.delay_us == 0 {
            sim.handle(0, &GCS, &msg);
        } else {
            self.queue.push_back((sim.time_us() + self.delay_us, msg));
        }
    }

    fn deliver(&mut self, sim: &mut Sim) {
        while self.queue.front().is_some_and(|(t, _)| *t <= sim.time_us()) {
            let (_, msg) = self.queue.pop_front().unwrap();
            sim.handle(0, &GCS, &msg);
        }
    }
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
    let mut line = DelayLine {
        delay_us: (f.loop_delay_s.max(0.0) * 1e6) as u64,
        queue: Default::default(),
    };
    let kind = f.kind;
    let send = |line: &mut DelayLine, sim: &mut Sim, sp: Setpoint, gain: f64| {
        let (msg, _) = link::encode_setpoint(sp, kind, gain, target.0, target.1);
        line.send(sim, msg);
    };
    let mut yaw_rad = 0.0;
    let mut gain = 0.5;
    let mut next_heartbeat_ms = 0u32;
    let mut phase = Phase::Boot;
    let mut records = Vec::new();
    let mut dive_s = 0.0;
    let ending = 'outer: loop {
        sim.step();
        line.deliver(&mut sim);
        let now_ms = sim.time_boot_ms();
        if now_ms >= next_heartbeat_ms {
            sim.handle(0, &GCS, &heartbeat);
            if matches!(phase, Phase::Boot) {
                // Neutral input before the position estimate, as `run`'s keep-alive.
                send(&mut line, &mut sim, Setpoint::NEUTRAL, gain);
            }
            next_heartbeat_ms = now_ms + 1000;
        }
        if now_ms as f64 / 1000.0 > f.max_sim_s {
            break SimEnding::Vehicle(format!("no ending after {} s", f.max_sim_s));
        }
        let outbox: Vec<_> = sim.drain_outbox().map(|o| o.msg).collect();
        for msg in outbox {
            match msg {
                MavMessage::ATTITUDE(a) => yaw_rad = a.yaw as f64,
                MavMessage::NAMED_VALUE_FLOAT(n)
                    if n.name.to_str().is_ok_and(|s| s == "PilotGain") =>
                {
                    gain = n.value as f64;
                }
                MavMessage::LOCAL_POSITION_NED(p) => {
                    let t_s = p.time_boot_ms as f64 / 1000.0;
                    match phase {
                        Phase::Boot => {
                            send(&mut line, &mut sim, Setpoint::NEUTRAL, gain);
                            if t_s > 3.0 {
                                let m = command(&sim, MavCmd::MAV_CMD_DO_SET_MODE, 1.0, 2.0);
                                sim.handle(0, &GCS, &m);
                                phase = Phase::Arming;
                            }
                        }
                        Phase::Arming => {
                            send(&mut line, &mut sim, Setpoint::NEUTRAL, gain);
                            let m = command(&sim, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 1.0, 0.0);
                            sim.handle(0, &GCS, &m);
                            if sim.autopilot.armed {
                                phase = Phase::Dive { since_s: t_s };
                            } else if t_s > 60.0 {
                                break 'outer SimEnding::Vehicle("would not arm".into());
                            }
                        }
                        Phase::Dive { since_s } => {
                            if p.z as f64 >= f.depth_m - 0.05 {
                                send(&mut line, &mut sim, Setpoint::NEUTRAL, gain);
                                dive_s = t_s - since_s;
                                phase = Phase::Fly;
                            } else if t_s - since_s > 120.0 {
                                break 'outer SimEnding::Vehicle("did not reach the depth".into());
                            } else {
                                let down = Setpoint {
                                    heave: -0.2,
                                    ..Setpoint::NEUTRAL
                                };
                                send(&mut line, &mut sim, down, gain);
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
                            let (out, _) = ctrl.step(p.time_boot_ms, &meas, p.z as f64, gain);
                            match out.verdict {
                                Verdict::Fly => {}
                                Verdict::Completed => break 'outer SimEnding::Completed,
                                Verdict::Stalled {
                                    waypoint, total, ..
                                } => break 'outer SimEnding::Stalled { waypoint, total },
                                Verdict::TimeLimit { .. } => break 'outer SimEnding::TimeLimit,
                            }
                            send(&mut line, &mut sim, out.setpoint, gain);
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
    Ok(SimOutcome {
        ending,
        metrics: ctrl.metrics,
        records,
        sim_time_s: sim.time_us() as f64 * 1e-6,
        dive_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::invariants::assert_within_saturation;
    use crate::mission::Mission;

    /// Plans a mission file (or bare workspace) of the repository and flies it in-process.
    fn fly_mission(rel: &str, tweak: impl FnOnce(&mut SimFlight)) -> (SimOutcome, planner::Plan) {
        let m = Mission::load(&crate::mission::repo_root().join(rel)).unwrap();
        let ws = planner::workspace::load(&m.workspace_path, &Default::default())
            .unwrap()
            .workspace;
        let opts: planner::pipeline::PlanOptions =
            toml::Value::Table(m.planner.clone()).try_into().unwrap();
        let plan = planner::pipeline::plan(&ws, &opts).unwrap();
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
        let cov = crate::report::flown_coverage(plan, &m.trajectory).coverage;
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
