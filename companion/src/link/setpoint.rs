//! Setpoints on the wire: the controller's [`AxisDemand`] encoded as MANUAL_CONTROL (scaled
//! by the vehicle's pilot gain) or RC_CHANNELS_OVERRIDE, as ArduSub reads them
//! (joystick.cpp: channel = 1500 + x·0.4·gain).

// Which message carries the setpoints is configuration (`[vehicle] setpoint`), so it lives in
// `config::vehicle`, below both this module and `control`.
pub use crate::config::vehicle::SetpointKind;
pub use crate::control::AxisDemand;
use mavedge::ardusub::{PWM_HALF_RANGE_US, PWM_NEUTRAL_US};
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MANUAL_CONTROL_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
    RC_CHANNELS_OVERRIDE_DATA,
};

/// The MANUAL_CONTROL stick value that makes ArduSub (channel = 1500 + x·0.4·gain) output
/// 1500 + 400·`tau` µs, and whether it had to be clipped to ±1000.
pub fn stick_from_tau(tau: f64, pilot_gain: f64) -> (i16, bool) {
    let x = 1000.0 * tau / pilot_gain.max(1e-3);
    let clipped = x.abs() > 1000.0 + 1e-9;
    (x.clamp(-1000.0, 1000.0).round() as i16, clipped)
}

/// MANUAL_CONTROL throttle: ch3 = 1500 + 0.8·gain·(z − 500), so z = 500 + 500·heave/gain.
pub fn throttle_from_heave(heave: f64, pilot_gain: f64) -> i16 {
    (500.0 + 500.0 * heave / pilot_gain.max(1e-3))
        .clamp(0.0, 1000.0)
        .round() as i16
}

/// RC channel pulse width for a normalised demand.
pub fn pwm_from_tau(tau: f64) -> u16 {
    (PWM_NEUTRAL_US as f64 + PWM_HALF_RANGE_US * tau.clamp(-1.0, 1.0)).round() as u16
}

/// The largest axis demand `kind` carries at the vehicle's `pilot_gain`: ArduSub scales
/// MANUAL_CONTROL by the gain, RC override reaches full authority.
pub fn reach(kind: SetpointKind, pilot_gain: f64) -> f64 {
    match kind {
        SetpointKind::ManualControl => pilot_gain.clamp(0.0, 1.0),
        SetpointKind::RcOverride => 1.0,
    }
}

/// Encodes a demand for vehicle `target`; the flag says a demand was clipped to what the
/// message carries.
// `..Default::default()` keeps this compiling with mavlink's `mav2-message-extensions`.
#[allow(clippy::needless_update)]
pub fn encode_setpoint(
    d: AxisDemand,
    kind: SetpointKind,
    pilot_gain: f64,
    target_system: u8,
    target_component: u8,
) -> (MavMessage, bool) {
    match kind {
        SetpointKind::ManualControl => {
            let (x, cx) = stick_from_tau(d.forward, pilot_gain);
            let (y, cy) = stick_from_tau(d.lateral, pilot_gain);
            let (r, cr) = stick_from_tau(d.yaw, pilot_gain);
            let msg = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                y,
                z: throttle_from_heave(d.heave, pilot_gain),
                r,
                buttons: 0,
                target: target_system,
                ..Default::default()
            });
            (msg, cx || cy || cr)
        }
        SetpointKind::RcOverride => {
            let clipped = [d.forward, d.lateral, d.yaw, d.heave]
                .iter()
                .any(|v| v.abs() > 1.0);
            let msg = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
                chan1_raw: PWM_NEUTRAL_US,          // pitch
                chan2_raw: PWM_NEUTRAL_US,          // roll
                chan3_raw: pwm_from_tau(d.heave),   // throttle
                chan4_raw: pwm_from_tau(d.yaw),     // yaw
                chan5_raw: pwm_from_tau(d.forward), // forward
                chan6_raw: pwm_from_tau(d.lateral), // lateral
                chan7_raw: u16::MAX,                // camera pan: no change
                chan8_raw: u16::MAX,                // camera tilt: no change
                target_system,
                target_component,
                ..Default::default()
            });
            (msg, clipped)
        }
    }
}

/// What `encode_setpoint` puts on the wire for the forward and lateral axes (MANUAL_CONTROL
/// x/y, or RC channel 5/6 in µs), for control.csv.
pub fn wire_values(d: AxisDemand, kind: SetpointKind, pilot_gain: f64) -> [i32; 2] {
    match kind {
        SetpointKind::ManualControl => [
            stick_from_tau(d.forward, pilot_gain).0 as i32,
            stick_from_tau(d.lateral, pilot_gain).0 as i32,
        ],
        SetpointKind::RcOverride => [
            pwm_from_tau(d.forward) as i32,
            pwm_from_tau(d.lateral) as i32,
        ],
    }
}

/// The HEARTBEAT of a ground station (MAV_TYPE_GCS), which ArduSub's GCS failsafe and
/// arming check wait for.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn manual_control_is_scaled_so_the_vehicle_receives_tau() {
        // ArduSub: channel = 1500 + x·0.4·gain. We want 1500 + 400·τ.
        for gain in [0.25, 0.5, 0.75, 1.0] {
            for tau in [-0.3, -0.1, 0.0, 0.05, 0.2] {
                let (x, clipped) = stick_from_tau(tau, gain);
                if tau.abs() > gain {
                    assert!(clipped, "gain {gain} cannot give tau {tau}");
                    continue;
                }
                let channel = 1500.0 + x as f64 * 0.4 * gain;
                assert!(
                    (channel - (1500.0 + 400.0 * tau)).abs() <= 0.5 * 0.4 * gain + 1e-9,
                    "gain {gain} tau {tau}: x {x} → {channel}"
                );
                assert!(!clipped || tau.abs() > gain);
            }
        }
        // τ above the gain cannot be reached: clipped and flagged.
        let (x, clipped) = stick_from_tau(0.5, 0.25);
        assert_eq!(x, 1000);
        assert!(clipped);
        // Throttle neutral is 500 at any gain.
        assert_eq!(throttle_from_heave(0.0, 0.5), 500);
        assert!(throttle_from_heave(-0.2, 0.5) < 500);
    }

    #[test]
    fn rc_override_uses_ardusubs_channel_map() {
        let d = AxisDemand {
            forward: 0.3,
            lateral: -0.5,
            ..AxisDemand::NEUTRAL
        };
        let (msg, clipped) = encode_setpoint(d, SetpointKind::RcOverride, 0.5, 1, 1);
        assert_eq!(wire_values(d, SetpointKind::RcOverride, 0.5), [1620, 1300]);
        assert!(!clipped);
        let MavMessage::RC_CHANNELS_OVERRIDE(rc) = msg else {
            panic!()
        };
        assert_eq!(rc.chan5_raw, 1620);
        assert_eq!(rc.chan6_raw, 1300);
        assert_eq!(rc.chan3_raw, 1500);
        assert_eq!(rc.chan4_raw, 1500);
        assert_eq!(rc.chan7_raw, u16::MAX);
        assert_eq!(rc.target_system, 1);
    }

    #[test]
    fn manual_control_targets_the_vehicle_with_neutral_throttle_and_yaw() {
        let d = AxisDemand {
            forward: 0.25,
            lateral: 0.1,
            ..AxisDemand::NEUTRAL
        };
        let (msg, clipped) = encode_setpoint(d, SetpointKind::ManualControl, 0.5, 7, 1);
        let MavMessage::MANUAL_CONTROL(mc) = msg else {
            panic!()
        };
        assert_eq!((mc.x, mc.y, mc.z, mc.r, mc.target), (500, 200, 500, 0, 7));
        assert!(!clipped);
        assert_eq!(wire_values(d, SetpointKind::ManualControl, 0.5), [500, 200]);
        // Beyond the gain: clipped, and the reach says where the message stops.
        assert_eq!(reach(SetpointKind::ManualControl, 0.5), 0.5);
        assert_eq!(reach(SetpointKind::RcOverride, 0.5), 1.0);
        let (_, clipped) = encode_setpoint(
            AxisDemand {
                forward: 0.6,
                ..AxisDemand::NEUTRAL
            },
            SetpointKind::ManualControl,
            0.5,
            7,
            1,
        );
        assert!(clipped);
    }
}
