//! SET_POSITION_TARGET_LOCAL_NED and SET_POSITION_TARGET_GLOBAL_INT as ArduSub's
//! `GCS_MAVLINK_Sub::handle_message` takes them (read in `ArduSub/GCS_MAVLink_Sub.cpp`):
//!
//! - LOCAL_NED takes the frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED and BODY_OFFSET_NED (any
//!   other is ignored); a BODY_* position or velocity is rotated by the heading, and every frame
//!   but LOCAL_NED is an offset from the current position (BODY_NED too, as ArduSub does);
//! - GLOBAL_INT takes GLOBAL(_INT), GLOBAL_RELATIVE_ALT(_INT) and GLOBAL_TERRAIN_ALT(_INT); here
//!   the altitude is relative to the surface either way (home is at the surface), terrain frames
//!   are ignored (no terrain database);
//! - of the type mask only the position, velocity and acceleration "ignore" bits choose: position
//!   alone, velocity alone, or position and velocity; an acceleration, or nothing, is ignored, as
//!   are yaw and yaw rate (ArduSub's handler never reads them).
//!
//! The decoded [`PositionTarget`] is in the frame it came in; [`PositionTarget::resolve`] turns
//! it into the local NED position and velocity GUIDED flies to.

// ArduSub takes the BODY_NED / BODY_OFFSET_NED and _INT frames MAVLink has since deprecated.
#![allow(deprecated)]

use crate::protocol::outbox::{Addressee, Sender};
use mavedge::TrafficCounters;
use mavlink::dialects::ardupilotmega::{MavFrame, MavMessage, PositionTargetTypemask};

/// What a position target asks for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Request {
    Position([f64; 3]),
    Velocity([f64; 3]),
    PositionVelocity([f64; 3], [f64; 3]),
}

/// How the numbers are to be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Frame {
    /// NED from the EKF origin.
    Local,
    /// NED offset from the current position.
    LocalOffset,
    /// Rotated by the heading, offset from the current position.
    Body,
    /// Latitude, longitude (1e-7 °) and altitude above the surface (m, up): x, y, z.
    Global,
}

/// One accepted target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionTarget {
    pub frame: Frame,
    pub request: Request,
}

/// The target in `msg` if it is one for this vehicle that ArduSub would act on.
pub fn decode(
    _from: Sender,
    msg: &MavMessage,
    us: Addressee,
    counters: &mut TrafficCounters,
) -> Option<PositionTarget> {
    let (mask, frame, pos, vel) = match msg {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(m) => {
            if !us.check(m.target_system, m.target_component, counters) {
                return None;
            }
            let frame = match m.coordinate_frame {
                MavFrame::MAV_FRAME_LOCAL_NED => Frame::Local,
                MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => Frame::LocalOffset,
                MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => Frame::Body,
                _ => return None,
            };
            (
                m.type_mask,
                frame,
                [m.x as f64, m.y as f64, m.z as f64],
                [m.vx as f64, m.vy as f64, m.vz as f64],
            )
        }
        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(m) => {
            if !us.check(m.target_system, m.target_component, counters) {
                return None;
            }
            match m.coordinate_frame {
                MavFrame::MAV_FRAME_GLOBAL
                | MavFrame::MAV_FRAME_GLOBAL_INT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {}
                _ => return None,
            }
            (
                m.type_mask,
                Frame::Global,
                [m.lat_int as f64, m.lon_int as f64, m.alt as f64],
                [m.vx as f64, m.vy as f64, m.vz as f64],
            )
        }
        _ => return None,
    };
    let pos_ignore = mask.intersects(
        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_X_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Y_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_Z_IGNORE,
    );
    let vel_ignore = mask.intersects(
        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE,
    );
    let acc_ignore = mask.intersects(
        PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE
            | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE,
    );
    let finite = |v: [f64; 3]| v.iter().all(|x| x.is_finite());
    let request = match (pos_ignore, vel_ignore, acc_ignore) {
        (false, false, true) if finite(pos) && finite(vel) => Request::PositionVelocity(pos, vel),
        (true, false, true) if finite(vel) => Request::Velocity(vel),
        (false, true, true) if finite(pos) => Request::Position(pos),
        _ => return None,
    };
    Some(PositionTarget { frame, request })
}

impl PositionTarget {
    /// The local NED position (None: hold none) and velocity (None: zero) this target asks for,
    /// seen from `here` (NED m) with heading `yaw_rad`; `origin` converts a global one.
    pub fn resolve(
        &self,
        here: [f64; 3],
        yaw_rad: f64,
        origin: geodesy::GeoOrigin,
    ) -> (Option<[f64; 3]>, Option<[f64; 3]>) {
        let (s, c) = yaw_rad.sin_cos();
        let rotate = |v: [f64; 3]| [v[0] * c - v[1] * s, v[0] * s + v[1] * c, v[2]];
        let place = |p: [f64; 3]| -> [f64; 3] {
            match self.frame {
                Frame::Local => p,
                Frame::LocalOffset => [here[0] + p[0], here[1] + p[1], here[2] + p[2]],
                Frame::Body => {
                    let r = rotate(p);
                    [here[0] + r[0], here[1] + r[1], here[2] + r[2]]
                }
                Frame::Global => {
                    let [n, e] = geodesy::ardupilot_offset_m(origin, p[1] * 1e-7, p[0] * 1e-7);
                    [n, e, -p[2]]
                }
            }
        };
        let turn = |v: [f64; 3]| match self.frame {
            Frame::Body => rotate(v),
            _ => v,
        };
        match self.request {
            Request::Position(p) => (Some(place(p)), None),
            Request::Velocity(v) => (None, Some(turn(v))),
            Request::PositionVelocity(p, v) => (Some(place(p)), Some(turn(v))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::SET_POSITION_TARGET_LOCAL_NED_DATA;

    fn us() -> Addressee {
        Addressee {
            system_id: 1,
            component_id: 1,
        }
    }

    fn local(frame: MavFrame, mask: u16) -> MavMessage {
        MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            target_system: 1,
            target_component: 1,
            coordinate_frame: frame,
            type_mask: PositionTargetTypemask::from_bits_truncate(mask),
            x: 2.0,
            y: 1.0,
            z: 3.0,
            vx: 0.5,
            ..Default::default()
        })
    }

    #[test]
    fn masks_and_frames_as_ardusub() {
        let mut c = TrafficCounters::default();
        let from = Sender::new(0, &mavlink::MavHeader::default());
        // Position only (0b110111111000 = 3576): pymavlink's usual mask.
        let t = decode(
            from,
            &local(MavFrame::MAV_FRAME_LOCAL_NED, 3576),
            us(),
            &mut c,
        )
        .unwrap();
        assert_eq!(t.request, Request::Position([2.0, 1.0, 3.0]));
        // Velocity only (3527).
        let t = decode(
            from,
            &local(MavFrame::MAV_FRAME_LOCAL_NED, 3527),
            us(),
            &mut c,
        )
        .unwrap();
        assert_eq!(t.request, Request::Velocity([0.5, 0.0, 0.0]));
        // Position and velocity (3520).
        let t = decode(
            from,
            &local(MavFrame::MAV_FRAME_LOCAL_NED, 3520),
            us(),
            &mut c,
        )
        .unwrap();
        assert!(matches!(t.request, Request::PositionVelocity(..)));
        // Acceleration asked for, or nothing ignored: ignored, as ArduSub does.
        assert!(decode(from, &local(MavFrame::MAV_FRAME_LOCAL_NED, 0), us(), &mut c).is_none());
        // A frame ArduSub does not take.
        assert!(
            decode(
                from,
                &local(MavFrame::MAV_FRAME_LOCAL_ENU, 3576),
                us(),
                &mut c
            )
            .is_none()
        );
        // Body frame: rotated by the heading and offset from here.
        let t = decode(
            from,
            &local(MavFrame::MAV_FRAME_BODY_NED, 3576),
            us(),
            &mut c,
        )
        .unwrap();
        let o = geodesy::GeoOrigin {
            lat_deg: 0.0,
            lon_deg: 0.0,
        };
        let (p, _) = t.resolve([10.0, 10.0, 1.0], std::f64::consts::FRAC_PI_2, o);
        let p = p.unwrap();
        assert!(
            (p[0] - 9.0).abs() < 1e-9 && (p[1] - 12.0).abs() < 1e-9 && p[2] == 4.0,
            "{p:?}"
        );
    }
}
