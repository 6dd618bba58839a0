//! What ArduPilot's `AP_Mission` keeps of an uploaded MISSION_ITEM_INT, and what a download gives
//! back: `mavlink_int_to_mission_cmd` packs the item into a 15-byte `Mission_Command` (command id,
//! a 16-bit `p1`, and 12 bytes of either a packed location or command-specific content), and
//! `mission_cmd_to_mavlink_int` unpacks it. [`keep`] runs both, so the store holds each item as a
//! download returns it.
//!
//! As `AP_Mission.cpp` (ArduSub build, i.e. not Plane) does:
//! - parameters: NaN or ±inf are refused (MAV_MISSION_INVALID_PARAMn), except a NaN param4 on
//!   NAV_WAYPOINT and NAV_LAND (`sanity_check_params`);
//! - NAV_WAYPOINT keeps only param1 (the delay, whole seconds in `p1`): the acceptance radius
//!   (param2), pass-by distance (param3) and yaw (param4) come back 0 (the radius is kept in
//!   Plane only, "the 15 byte limit means we can't fit both delay and radius");
//! - every parameter stored in an integer field comes back truncated to that integer (C's
//!   float → integer conversion, here saturating);
//! - a location keeps lat/lon at 1e-7 degree exactly, and the altitude in whole centimetres
//!   (`alt = z * 100`, truncated towards zero, 24 bits); |z| ≥ 83 km or NaN is refused
//!   (MAV_MISSION_INVALID_PARAM7), a latitude beyond ±90° or longitude beyond ±180° too;
//! - the frame is kept as two flags (relative altitude, above terrain) and answered in the
//!   non-INT variant: GLOBAL / GLOBAL_INT / MISSION → MAV_FRAME_GLOBAL, GLOBAL_RELATIVE_ALT(_INT) →
//!   MAV_FRAME_GLOBAL_RELATIVE_ALT, GLOBAL_TERRAIN_ALT(_INT) → MAV_FRAME_GLOBAL_TERRAIN_ALT; any
//!   other frame is MAV_MISSION_UNSUPPORTED_FRAME;
//! - a command with no location comes back with x = y = z = 0 and frame 0 (the download packet
//!   is zeroed before the command is unpacked into it);
//! - a command `AP_Mission` does not know is MAV_MISSION_UNSUPPORTED. The commands here are
//!   those an ArduSub mission uses (the NAV_* it flies, the CONDITION_* and DO_* it runs);
//!   the rest of `AP_Mission`'s list (camera, parachute, VTOL, winch…) is refused as
//!   unsupported, a documented narrowing of the emulator.

use mavlink::dialects::ardupilotmega::{
    MISSION_ITEM_DATA, MISSION_ITEM_INT_DATA, MavCmd, MavFrame, MavMissionResult,
};

/// `LOCATION_ALT_MAX_M`: altitudes are stored in 24 bits of centimetres.
pub const LOCATION_ALT_MAX_M: f32 = 83_000.0;

/// The location part of a packed command.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Location {
    lat_e7: i32,
    lon_e7: i32,
    alt_cm: i32,
    relative_alt: bool,
    terrain_alt: bool,
}

/// C's float → integer conversion as ArduPilot's packing uses it (truncation towards zero);
/// out of range saturates here where C is undefined.
fn to_u16(v: f32) -> u16 {
    v as u16
}
fn to_i16(v: f32) -> i16 {
    v as i16
}
fn to_u8(v: f32) -> u8 {
    v as u8
}
fn to_i8(v: f32) -> i8 {
    v as i8
}

/// Which parameters may be NaN (`sanity_check_params`): bit n for param n+1.
fn nan_allowed(command: MavCmd) -> u8 {
    match command {
        MavCmd::MAV_CMD_NAV_WAYPOINT | MavCmd::MAV_CMD_NAV_LAND => 1 << 3,
        _ => 0,
    }
}

fn check_params(it: &MISSION_ITEM_INT_DATA) -> Result<(), MavMissionResult> {
    use MavMissionResult as R;
    let allowed = nan_allowed(it.command);
    let params = [it.param1, it.param2, it.param3, it.param4];
    let errors = [
        R::MAV_MISSION_INVALID_PARAM1,
        R::MAV_MISSION_INVALID_PARAM2,
        R::MAV_MISSION_INVALID_PARAM3,
        R::MAV_MISSION_INVALID_PARAM4,
    ];
    for (k, (p, e)) in params.iter().zip(errors).enumerate() {
        if p.is_infinite() || (p.is_nan() && allowed & (1 << k) == 0) {
            return Err(e);
        }
    }
    Ok(())
}

/// `check_lat` / `check_lng` on 1e-7 degrees.
fn lat_ok(lat_e7: i32) -> bool {
    lat_e7.unsigned_abs() <= 900_000_000
}
fn lon_ok(lon_e7: i32) -> bool {
    lon_e7.unsigned_abs() <= 1_800_000_000
}

fn pack_location(it: &MISSION_ITEM_INT_DATA) -> Result<Location, MavMissionResult> {
    use MavMissionResult as R;
    if !lat_ok(it.x) {
        return Err(R::MAV_MISSION_INVALID_PARAM5_X);
    }
    if !lon_ok(it.y) {
        return Err(R::MAV_MISSION_INVALID_PARAM6_Y);
    }
    if it.z.is_nan() || it.z.abs() >= LOCATION_ALT_MAX_M {
        return Err(R::MAV_MISSION_INVALID_PARAM7);
    }
    let (relative_alt, terrain_alt) = match it.frame {
        MavFrame::MAV_FRAME_MISSION
        | MavFrame::MAV_FRAME_GLOBAL
        | MavFrame::MAV_FRAME_GLOBAL_INT => (false, false),
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
            (true, false)
        }
        MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => {
            (true, true)
        }
        _ => return Err(R::MAV_MISSION_UNSUPPORTED_FRAME),
    };
    Ok(Location {
        lat_e7: it.x,
        lon_e7: it.y,
        // f32 arithmetic as ArduPilot's `packet.z * 100.0f`, truncated into the int field.
        alt_cm: (it.z * 100.0f32) as i32,
        relative_alt,
        terrain_alt,
    })
}

/// The parameters a download returns for `it`'s command, from what the packing kept; `None`
/// for a command `AP_Mission` does not know. The second value: whether it carries a location.
fn kept_params(it: &MISSION_ITEM_INT_DATA) -> Option<([f32; 4], bool)> {
    use MavCmd as C;
    let (p1, p2, p3, p4) = (it.param1, it.param2, it.param3, it.param4);
    Some(match it.command {
        // p1 = delay, s (not Plane).
        C::MAV_CMD_NAV_WAYPOINT | C::MAV_CMD_NAV_SPLINE_WAYPOINT => {
            ([to_u16(p1) as f32, 0.0, 0.0, 0.0], true)
        }
        // p1 = |radius|, the sign in the loiter_ccw flag.
        C::MAV_CMD_NAV_LOITER_UNLIM => {
            let r = to_u16(p3.abs()) as f32;
            ([0.0, 0.0, if p3 < 0.0 { -r } else { r }, 0.0], true)
        }
        // p1 = time, s; direction and crosstrack as flags.
        C::MAV_CMD_NAV_LOITER_TIME => (
            [
                to_u16(p1) as f32,
                0.0,
                if p3 < 0.0 { -1.0 } else { 1.0 },
                if p4 > 0.0 { 1.0 } else { 0.0 },
            ],
            true,
        ),
        C::MAV_CMD_NAV_RETURN_TO_LAUNCH => ([0.0; 4], false),
        // p1 = abort altitude (Plane), yaw direction as a flag.
        C::MAV_CMD_NAV_LAND => (
            [
                to_u16(p1) as f32,
                0.0,
                0.0,
                if p4 < 0.0 { -1.0 } else { 1.0 },
            ],
            true,
        ),
        // content.delay.seconds (float).
        C::MAV_CMD_CONDITION_DELAY => ([p1, 0.0, 0.0, 0.0], false),
        // content.distance.meters (float).
        C::MAV_CMD_CONDITION_DISTANCE => ([p1, 0.0, 0.0, 0.0], false),
        // angle_deg, turn_rate_dps (float), direction (int8), relative_angle (uint8).
        C::MAV_CMD_CONDITION_YAW => ([p1, p2, to_i8(p3) as f32, to_u8(p4) as f32], false),
        // jump.target (uint16), jump.num_times (int16).
        C::MAV_CMD_DO_JUMP => ([to_u16(p1) as f32, to_i16(p2) as f32, 0.0, 0.0], false),
        // speed_type (uint8), target_ms, throttle_pct (float).
        C::MAV_CMD_DO_CHANGE_SPEED => ([to_u8(p1) as f32, p2, p3, 0.0], false),
        // p1 = use current location (0) or the given one (1).
        C::MAV_CMD_DO_SET_HOME => ([to_u16(p1) as f32, 0.0, 0.0, 0.0], true),
        // relay.num, relay.state (uint8).
        C::MAV_CMD_DO_SET_RELAY => ([to_u8(p1) as f32, to_u8(p2) as f32, 0.0, 0.0], false),
        // servo.channel, servo.pwm (uint16).
        C::MAV_CMD_DO_SET_SERVO => ([to_u16(p1) as f32, to_u16(p2) as f32, 0.0, 0.0], false),
        // p1 = ROI mode.
        C::MAV_CMD_DO_SET_ROI => ([to_u16(p1) as f32, 0.0, 0.0, 0.0], true),
        _ => return None,
    })
}

/// `it` as `AP_Mission` keeps it, as MISSION_ITEM_INT would return it on download (seq and
/// command as sent; `current` 0, `autocontinue` 1, targets 0: the store sets those), or why
/// ArduPilot refuses it. Item 0 (home) is packed the same way; a download answers the
/// vehicle's home there instead.
pub fn keep(it: &MISSION_ITEM_INT_DATA) -> Result<MISSION_ITEM_INT_DATA, MavMissionResult> {
    check_params(it)?;
    let Some((params, has_location)) = kept_params(it) else {
        return Err(MavMissionResult::MAV_MISSION_UNSUPPORTED);
    };
    let mut out = MISSION_ITEM_INT_DATA {
        seq: it.seq,
        command: it.command,
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        autocontinue: 1,
        mission_type: it.mission_type,
        ..Default::default()
    };
    if has_location {
        let loc = pack_location(it)?;
        out.x = loc.lat_e7;
        out.y = loc.lon_e7;
        // `alt / 100.0f`.
        out.z = loc.alt_cm as f32 / 100.0;
        out.frame = match (loc.relative_alt, loc.terrain_alt) {
            (_, true) => MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT,
            (true, false) => MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            (false, false) => MavFrame::MAV_FRAME_GLOBAL,
        };
    } else {
        // Zeroed packet: frame 0 is MAV_FRAME_GLOBAL.
        out.frame = MavFrame::MAV_FRAME_GLOBAL;
    }
    Ok(out)
}

/// A MISSION_ITEM (float lat/lon in degrees) as ArduPilot takes it
/// (`convert_MISSION_ITEM_to_MISSION_ITEM_INT`): latitude and longitude checked in degrees,
/// then multiplied by 1e7 in f32.
pub fn from_float(it: &MISSION_ITEM_DATA) -> Result<MISSION_ITEM_INT_DATA, MavMissionResult> {
    if it.x.is_nan() || it.x.abs() > 90.0 {
        return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM5_X);
    }
    if it.y.is_nan() || it.y.abs() > 180.0 {
        return Err(MavMissionResult::MAV_MISSION_INVALID_PARAM6_Y);
    }
    Ok(MISSION_ITEM_INT_DATA {
        param1: it.param1,
        param2: it.param2,
        param3: it.param3,
        param4: it.param4,
        x: (it.x * 1.0e7f32) as i32,
        y: (it.y * 1.0e7f32) as i32,
        z: it.z,
        seq: it.seq,
        command: it.command,
        target_system: it.target_system,
        target_component: it.target_component,
        frame: it.frame,
        current: it.current,
        autocontinue: it.autocontinue,
        mission_type: it.mission_type,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wp(param1: f32, param2: f32, z: f32, frame: MavFrame) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            seq: 3,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame,
            x: 338_123_457,
            y: -1_183_987_654,
            z,
            param1,
            param2,
            param3: 1.5,
            param4: f32::NAN,
            autocontinue: 1,
            ..Default::default()
        }
    }

    #[test]
    fn a_waypoint_keeps_its_delay_and_position_and_loses_its_acceptance_radius() {
        let k = keep(&wp(
            2.7,
            0.5,
            -2.345,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ))
        .unwrap();
        assert_eq!((k.seq, k.command), (3, MavCmd::MAV_CMD_NAV_WAYPOINT));
        assert_eq!(
            (k.x, k.y),
            (338_123_457, -1_183_987_654),
            "1e-7 degree kept"
        );
        assert_eq!(k.param1, 2.0, "delay in whole seconds");
        assert_eq!((k.param2, k.param3, k.param4), (0.0, 0.0, 0.0));
        // -234.5 cm truncated to -234 cm.
        assert_eq!(k.z, -2.34);
        assert_eq!(
            k.frame,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            "non-INT frame"
        );
        let k = keep(&wp(0.0, 0.0, 10.0, MavFrame::MAV_FRAME_GLOBAL_INT)).unwrap();
        assert_eq!(k.frame, MavFrame::MAV_FRAME_GLOBAL);
        let k = keep(&wp(
            0.0,
            0.0,
            10.0,
            MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
        ))
        .unwrap();
        assert_eq!(k.frame, MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT);
        // Kept twice is kept once: a download uploaded again comes back the same.
        let again = keep(&k).unwrap();
        assert_eq!(again, k);
    }

    #[test]
    fn what_ardupilot_refuses_is_refused_with_its_reason() {
        use MavMissionResult as R;
        let bad = |f: &dyn Fn(&mut MISSION_ITEM_INT_DATA)| {
            let mut it = wp(0.0, 0.0, -1.0, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT);
            f(&mut it);
            keep(&it).unwrap_err()
        };
        assert_eq!(bad(&|i| i.param1 = f32::NAN), R::MAV_MISSION_INVALID_PARAM1);
        assert_eq!(
            bad(&|i| i.param2 = f32::INFINITY),
            R::MAV_MISSION_INVALID_PARAM2
        );
        assert_eq!(
            bad(&|i| i.param4 = f32::INFINITY),
            R::MAV_MISSION_INVALID_PARAM4
        );
        assert_eq!(bad(&|i| i.x = 900_000_001), R::MAV_MISSION_INVALID_PARAM5_X);
        assert_eq!(
            bad(&|i| i.y = -1_800_000_001),
            R::MAV_MISSION_INVALID_PARAM6_Y
        );
        assert_eq!(bad(&|i| i.z = f32::NAN), R::MAV_MISSION_INVALID_PARAM7);
        assert_eq!(bad(&|i| i.z = 83_000.0), R::MAV_MISSION_INVALID_PARAM7);
        assert_eq!(
            bad(&|i| i.frame = MavFrame::MAV_FRAME_LOCAL_NED),
            R::MAV_MISSION_UNSUPPORTED_FRAME
        );
        assert_eq!(
            bad(&|i| {
                i.command = MavCmd::MAV_CMD_DO_DIGICAM_CONTROL;
                i.param4 = 0.0;
            }),
            R::MAV_MISSION_UNSUPPORTED
        );
    }

    #[test]
    fn commands_without_a_location_come_back_with_their_typed_content_and_no_position() {
        let jump = MISSION_ITEM_INT_DATA {
            command: MavCmd::MAV_CMD_DO_JUMP,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            param1: 2.9,
            param2: -1.0,
            x: 5,
            y: 6,
            z: 7.0,
            ..Default::default()
        };
        let k = keep(&jump).unwrap();
        assert_eq!((k.param1, k.param2), (2.0, -1.0));
        assert_eq!(
            (k.x, k.y, k.z, k.frame),
            (0, 0, 0.0, MavFrame::MAV_FRAME_GLOBAL)
        );
        let yaw = MISSION_ITEM_INT_DATA {
            command: MavCmd::MAV_CMD_CONDITION_YAW,
            param1: 90.5,
            param2: 10.25,
            param3: -1.7,
            param4: 1.0,
            ..Default::default()
        };
        let k = keep(&yaw).unwrap();
        assert_eq!(
            [k.param1, k.param2, k.param3, k.param4],
            [90.5, 10.25, -1.0, 1.0]
        );
        let loiter = MISSION_ITEM_INT_DATA {
            command: MavCmd::MAV_CMD_NAV_LOITER_UNLIM,
            frame: MavFrame::MAV_FRAME_GLOBAL_INT,
            param3: -3.6,
            x: 1,
            y: 2,
            z: -5.0,
            ..Default::default()
        };
        let k = keep(&loiter).unwrap();
        assert_eq!((k.param3, k.x, k.y, k.z), (-3.0, 1, 2, -5.0));
    }

    #[test]
    fn a_float_item_is_taken_at_f32_precision() {
        let f = MISSION_ITEM_DATA {
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            x: 33.812_345,
            y: -118.398_76,
            z: -2.0,
            ..Default::default()
        };
        let it = from_float(&f).unwrap();
        assert!((it.x - 338_123_450).abs() < 40, "{}", it.x);
        assert!((it.y + 1_183_987_600).abs() < 80, "{}", it.y);
        let bad = MISSION_ITEM_DATA { x: 91.0, ..f };
        assert_eq!(
            from_float(&bad).unwrap_err(),
            MavMissionResult::MAV_MISSION_INVALID_PARAM5_X
        );
    }
}
