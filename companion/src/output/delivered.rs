//! What reached the vehicle, read back from a flight's frames (its telemetry.tlog, or the
//! in-process loop's taps): the horizontal thrust each setpoint carries once ArduSub has
//! read it, and the thrust of the motor outputs the vehicle reports (SERVO_OUTPUT_RAW),
//! both as fractions of full authority per axis. τ_max is checked there, after the law's
//! clamp, the actuator inverse, the wire encoding, the pilot-gain scaling and ArduSub's
//! truncations — not on the law's clamped output, which cannot exceed it by construction.
//!
//! - A setpoint's thrust: MANUAL_CONTROL x/y → channel = 1500 + x·0.4·gain (truncated,
//!   clamped to 1100..1900, ArduSub's `transform_manual_control_to_rc_override`) at the
//!   pilot gain the vehicle last reported (NAMED_VALUE_FLOAT "PilotGain"; full gain 1.0, the
//!   worst case, before it did), or RC_CHANNELS_OVERRIDE ch5/ch6 → `norm_input` → the mixer
//!   → the thrust curve of the companion's table: the force the companion commanded.
//! - An output's thrust: the six motor pulse widths separated into the mixer's forward,
//!   lateral and yaw parts (least squares on the factor table: ArduSub's heading hold mixes
//!   its own yaw into the same thrusters), the forward and lateral parts through the
//!   *vehicle's* thrusters (its own file, which may differ from the companion's table),
//!   over that vehicle's own full authority: the pilot axes' force that reached the water,
//!   in steady state. The whole force, yaw included, is reported beside it
//!   (measured over a lossy link: 0.302 against τ_max 0.291 in surge).
//!
//! Resolution: ArduSub truncates twice (stick → channel, mixer output → PWM) and the
//! actuator inverse aims [`QUANTISATION_MARGIN_US`] past the dead band, so a demand at
//! τ_max can carry up to [`RESOLUTION_US`] more pulse width than the continuous inverse;
//! the check allows exactly the thrust of that much pulse width beyond τ_max and no more.

use crate::control::actuator::{ActuatorModel, QUANTISATION_MARGIN_US};
use crate::control::invariants::first_saturation_violation;
use crate::link::vehicle::{Heard, VehicleState};
use mavedge::ardusub::{PWM_HALF_RANGE_US, PWM_MAX_US, PWM_MIN_US};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::MavMessage;
use serde::Serialize;
use vehicle_emu::autopilot::norm_input;
use vehicle_emu::model::params::VehicleParams;

/// Pulse width a demand at τ_max may carry beyond the continuous inverse, µs: two
/// truncations of 1 µs and the inverse's margin past the dead band.
pub const RESOLUTION_US: f64 = 2.0 + QUANTISATION_MARGIN_US;

/// The series of thrust that reached the vehicle; see the module doc.
#[derive(Debug, Clone)]
pub struct DeliveredThrust {
    /// The companion's table, as physics (no compensation margin): what a setpoint means.
    table: ActuatorModel,
    /// The vehicle's own thrusters: what its outputs give.
    vehicle: ActuatorModel,
    state: VehicleState,
    /// τ [surge, sway] carried by each setpoint, in the order sent.
    pub setpoint_tau: Vec<[f64; 2]>,
    /// τ [surge, sway] of the pilot axes each set of motor outputs carries (SERVO_OUTPUT_RAW,
    /// or the emulator's own), in the order received: the outputs' forward and lateral
    /// parts through the vehicle's thrusters, without the autopilot's yaw correction.
    pub output_tau: Vec<[f64; 2]>,
    /// max |τ| of the motor outputs' whole horizontal force, the autopilot's heading hold
    /// included, [surge, sway]: reported, not held to τ_max (see
    /// `ActuatorModel::pilot_axes_of_pwm`).
    pub max_output_tau_with_yaw: [f64; 2],
}

/// The largest thrust that reached the vehicle, and what it was held against.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct DeliveredSummary {
    pub setpoints: usize,
    pub outputs: usize,
    /// max |τ| over the setpoints, [surge, sway].
    pub max_setpoint_tau: [f64; 2],
    /// max |τ| over the motor outputs' pilot axes, [surge, sway].
    pub max_output_tau: [f64; 2],
    /// max |τ| of the outputs' whole horizontal force, heading hold included.
    pub max_output_tau_with_yaw: [f64; 2],
    /// The limit held: τ_max plus the thrust of [`RESOLUTION_US`] at τ_max, [surge, sway].
    pub limit: [f64; 2],
}

impl DeliveredThrust {
    /// `table` is the vehicle file the companion's actuator model uses, `vehicle` the one
    /// the vehicle really has (the same file unless testing a vehicle off the table).
    pub fn new(table: &VehicleParams, vehicle: &VehicleParams) -> Self {
        DeliveredThrust {
            table: ActuatorModel::new(table, false, 0.0),
            vehicle: ActuatorModel::new(vehicle, false, 0.0),
            state: VehicleState::default(),
            setpoint_tau: Vec::new(),
            output_tau: Vec::new(),
            max_output_tau_with_yaw: [0.0; 2],
        }
    }

    /// Reads every frame of a tlog (as `mavedge::tlog` writes it).
    pub fn read_tlog(&mut self, bytes: &[u8]) -> Result<(), String> {
        let mut counters = mavedge::TrafficCounters::default();
        for (_, raw) in mavedge::read_frames(bytes)? {
            for f in mavedge::decode_datagram(&raw, &mut counters, None) {
                self.observe(&f.header, &f.msg);
            }
        }
        Ok(())
    }

    /// One frame, from the vehicle or to it.
    pub fn observe(&mut self, header: &MavHeader, msg: &MavMessage) {
        let from_vehicle = self.state.observe(header, msg, None) != Heard::Other;
        match msg {
            MavMessage::SERVO_OUTPUT_RAW(s) if from_vehicle => self.motor_outputs(&[
                s.servo1_raw,
                s.servo2_raw,
                s.servo3_raw,
                s.servo4_raw,
                s.servo5_raw,
                s.servo6_raw,
            ]),
            MavMessage::MANUAL_CONTROL(m) if !from_vehicle => {
                let gain = self.state.pilot_gain.unwrap_or(1.0);
                let u = [stick_demand(m.x, gain), stick_demand(m.y, gain)];
                self.setpoint_tau.push(self.table.tau_of(u));
            }
            MavMessage::RC_CHANNELS_OVERRIDE(r) if !from_vehicle => {
                let u = [override_demand(r.chan5_raw), override_demand(r.chan6_raw)];
                self.setpoint_tau.push(self.table.tau_of(u));
            }
            _ => {}
        }
    }

    /// The vehicle's six motor outputs, µs (SERVO_OUTPUT_RAW servo1..6, or the emulator's
    /// own thruster commands).
    pub fn motor_outputs(&mut self, pwm_us: &[u16; 6]) {
        let pwm = pwm_us.map(|p| p as f64);
        let u = self.vehicle.pilot_axes_of_pwm(&pwm);
        self.output_tau.push(self.vehicle.tau_of(u));
        let all = self.vehicle.tau_of_pwm(&pwm);
        for (m, t) in self.max_output_tau_with_yaw.iter_mut().zip(all) {
            *m = m.max(t.abs());
        }
    }

    /// The thrust of [`RESOLUTION_US`] of pulse width at `tau_max` on each axis, in the
    /// companion's table (the larger of the two directions).
    fn resolution_tau(&self, tau_max: [f64; 2]) -> [f64; 2] {
        let mut comp = self.table.clone();
        comp.compensating = true;
        let du = RESOLUTION_US / PWM_HALF_RANGE_US;
        let mut out = [0.0; 2];
        for (a, o) in out.iter_mut().enumerate() {
            for sign in [1.0, -1.0] {
                let mut t = [0.0; 2];
                t[a] = sign * tau_max[a];
                let u = comp.command_for(t);
                let mut u2 = u;
                u2[a] = (u[a] + sign * du).clamp(-1.0, 1.0);
                let d = (comp.tau_of(u2)[a] - comp.tau_of(u)[a]).abs();
                *o = f64::max(*o, d);
            }
        }
        out
    }

    /// Holds every setpoint's and every output's |τ| within `tau_max` (plus the thrust of
    /// the wire's resolution); the error names the series, the sample and the axis.
    pub fn check(&self, tau_max: [f64; 2]) -> Result<DeliveredSummary, String> {
        let res = self.resolution_tau(tau_max);
        let limit = [tau_max[0] + res[0], tau_max[1] + res[1]];
        let max = |s: &[[f64; 2]], a: usize| s.iter().map(|t| t[a].abs()).fold(0.0, f64::max);
        for (what, series) in [
            ("setpoint", &self.setpoint_tau),
            ("motor output", &self.output_tau),
        ] {
            for (a, axis) in ["surge", "sway"].iter().enumerate() {
                let s: Vec<f64> = series.iter().map(|t| t[a]).collect();
                if let Some((k, t)) = first_saturation_violation(&s, limit[a]) {
                    return Err(format!(
                        "{what} {k} of {} carries {axis} thrust {t:.4} of full authority, beyond \
                         tau_max {:.4} (+{:.4} for {RESOLUTION_US} us of resolution)",
                        series.len(),
                        tau_max[a],
                        res[a]
                    ));
                }
            }
        }
        Ok(DeliveredSummary {
            setpoints: self.setpoint_tau.len(),
            outputs: self.output_tau.len(),
            max_setpoint_tau: [max(&self.setpoint_tau, 0), max(&self.setpoint_tau, 1)],
            max_output_tau: [max(&self.output_tau, 0), max(&self.output_tau, 1)],
            max_output_tau_with_yaw: self.max_output_tau_with_yaw,
            limit,
        })
    }
}

/// ArduSub's reading of a MANUAL_CONTROL stick at `gain`: the axis demand it mixes.
pub fn stick_demand(x: i16, gain: f64) -> f64 {
    let rpy_scale = 0.4 * gain as f32;
    let ch = ((x as f32 * rpy_scale + 1500.0) as i32).clamp(PWM_MIN_US as i32, PWM_MAX_US as i32);
    norm_input(ch as u16)
}

/// An RC override channel's axis demand (0 = released and u16::MAX = unchanged count as
/// neutral: the companion sends neither on the forward and lateral channels).
fn override_demand(pwm: u16) -> f64 {
    if pwm == 0 || pwm == u16::MAX {
        0.0
    } else {
        norm_input(pwm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::AxisDemand;
    use crate::link::setpoint::{SetpointKind, encode_setpoint};
    use mavlink::dialects::ardupilotmega::*;

    fn vehicle(rel: &str) -> VehicleParams {
        vehicle_emu::model::params::load(crate::config::mission::repo_root().join(rel)).unwrap()
    }

    const VEHICLE: MavHeader = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    const GCS: MavHeader = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: 0,
    };

    fn heard_vehicle(d: &mut DeliveredThrust, gain: f64) {
        d.observe(
            &VEHICLE,
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                mavtype: MavType::MAV_TYPE_SUBMARINE,
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                ..Default::default()
            }),
        );
        d.observe(
            &VEHICLE,
            &MavMessage::NAMED_VALUE_FLOAT(NAMED_VALUE_FLOAT_DATA {
                time_boot_ms: 1000,
                value: gain as f32,
                name: "PilotGain".into(),
            }),
        );
    }

    /// The companion's own chain (inverse, encoding) at τ_max passes; a demand the law
    /// never clamped, or sent at twice the gain, fails: the check can fail.
    #[test]
    fn setpoints_at_tau_max_pass_and_beyond_it_fail() {
        let v = vehicle("params/vehicle/bluerov2.toml");
        let act = ActuatorModel::new(&v, true, 0.0);
        let tau_max = [0.3, 0.5];
        // At full pilot gain MANUAL_CONTROL reaches every axis demand (at 0.5, τ_max = 0.5
        // in sway is out of reach: `tau_max_effective`).
        for kind in [SetpointKind::ManualControl, SetpointKind::RcOverride] {
            let mut d = DeliveredThrust::new(&v, &v);
            heard_vehicle(&mut d, 1.0);
            for t in [
                [0.3, 0.0],
                [-0.3, 0.0],
                [0.0, 0.5],
                [0.0, -0.5],
                [0.3, -0.5],
                [0.1, 0.2],
            ] {
                let u = act.command_for(t);
                let dm = AxisDemand {
                    forward: u[0],
                    lateral: u[1],
                    ..AxisDemand::NEUTRAL
                };
                let (msg, clipped) = encode_setpoint(dm, kind, 1.0, 1, 1);
                assert!(!clipped);
                d.observe(&GCS, &msg);
            }
            let s = d.check(tau_max).unwrap_or_else(|e| panic!("{kind:?}: {e}"));
            assert_eq!(s.setpoints, 6);
            for (a, t) in tau_max.iter().enumerate() {
                assert!((s.max_setpoint_tau[a] - t).abs() < 0.02, "{s:?}");
                assert!(s.limit[a] - t < 0.03, "{s:?}");
            }
            // τ = 0.36 in surge: a clamp that was not there.
            let u = act.command_for([0.36, 0.0]);
            let dm = AxisDemand {
                forward: u[0],
                ..AxisDemand::NEUTRAL
            };
            d.observe(&GCS, &encode_setpoint(dm, kind, 1.0, 1, 1).0);
            let e = d.check(tau_max).unwrap_err();
            assert!(e.contains("setpoint 6") && e.contains("surge"), "{e}");
        }
        // Encoded for gain 0.5, read by a vehicle at gain 1.0: twice the demand.
        let mut d = DeliveredThrust::new(&v, &v);
        heard_vehicle(&mut d, 1.0);
        let u = act.command_for([0.2, 0.0]);
        let dm = AxisDemand {
            forward: u[0],
            ..AxisDemand::NEUTRAL
        };
        d.observe(
            &GCS,
            &encode_setpoint(dm, SetpointKind::ManualControl, 0.5, 1, 1).0,
        );
        assert!(d.check(tau_max).is_err());
    }

    #[test]
    fn motor_outputs_are_judged_on_the_vehicles_own_thrusters() {
        let table = vehicle("params/vehicle/bluerov2.toml");
        let weak = vehicle("params/vehicle/bluerov2-14v.toml");
        let servo = |p: [u16; 6]| {
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                servo1_raw: p[0],
                servo2_raw: p[1],
                servo3_raw: p[2],
                servo4_raw: p[3],
                servo5_raw: p[4],
                servo6_raw: p[5],
                ..Default::default()
            })
        };
        // Full forward: outputs 1 (-1 on the front pair, whose factors are -1).
        let full = servo([1100, 1100, 1900, 1900, 1500, 1500]);
        let mut d = DeliveredThrust::new(&table, &weak);
        heard_vehicle(&mut d, 0.5);
        d.observe(&VEHICLE, &full);
        d.observe(&VEHICLE, &servo([1500; 6]));
        // A setpoint from the vehicle is not ours; a SERVO_OUTPUT_RAW from us is not the vehicle's.
        d.observe(&GCS, &full);
        assert_eq!(d.output_tau.len(), 2);
        assert!(
            (d.output_tau[0][0] - 1.0).abs() < 0.05,
            "{:?}",
            d.output_tau
        );
        assert_eq!(d.output_tau[1], [0.0, 0.0]);
        let e = d.check([0.3, 0.5]).unwrap_err();
        assert!(e.contains("motor output 0") && e.contains("surge"), "{e}");
        // The heading hold's yaw (factors +1, −1, −1, +1) on top of a forward demand is
        // not the pilot axes' thrust: judged on the forward part alone.
        let mut d = DeliveredThrust::new(&table, &table);
        let fwd = 0.2;
        let yaw = 0.15;
        let o = [-fwd + yaw, -fwd - yaw, fwd - yaw, fwd + yaw];
        let p = o.map(|o| (1500.0 + 400.0 * o) as u16);
        d.motor_outputs(&[p[0], p[1], p[2], p[3], 1500, 1500]);
        let act = ActuatorModel::new(&table, false, 0.0);
        let alone = act.tau_of([fwd, 0.0])[0];
        assert!(
            (d.output_tau[0][0] - alone).abs() < 0.01,
            "{:?} vs {alone}",
            d.output_tau
        );
        assert!(d.output_tau[0][1].abs() < 0.01);
        assert!(
            d.max_output_tau_with_yaw[0] > alone + 0.005,
            "{:?}",
            d.max_output_tau_with_yaw
        );
    }

    #[test]
    fn ardusub_reads_sticks_as_the_emulator_does() {
        let params = vehicle_emu::autopilot::param_table::ParamTable::new(1);
        for gain in [0.25, 0.5, 1.0] {
            let mut js = vehicle_emu::autopilot::Joystick::new(&params);
            js.gain = gain;
            for x in [-1000i16, -613, -1, 0, 1, 377, 999, 1000] {
                let sticks = vehicle_emu::autopilot::Sticks::new(x, 0, 500, 0, 0);
                let (ch, _) = js.transform(sticks, 0, &params, &mut Vec::new());
                let fwd = norm_input(ch[vehicle_emu::autopilot::ch::FORWARD]);
                assert_eq!(stick_demand(x, gain), fwd, "x {x} gain {gain}");
            }
        }
    }
}
