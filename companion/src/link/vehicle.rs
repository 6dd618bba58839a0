//! What we know of the vehicle: a state machine fed by the messages it sends, one at a
//! time (it never reads a clock or touches a socket; when things were heard is the mission
//! supervisor's business, on its own clock).
//!
//! The first HEARTBEAT of a vehicle type (not a GCS, a real autopilot) whose system id we
//! accept decides which vehicle this is; everything else from other systems is ignored
//! here. Lists kept for the report are bounded: a chatty or hostile vehicle cannot grow
//! memory without end.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavState, MavType,
};
use serde::Serialize;
use std::collections::VecDeque;
use tracing::{debug, info, warn};

/// ArduSub flight-mode numbers (HEARTBEAT `custom_mode`), matched only here.
pub mod mode {
    use mavedge::ardusub::Mode;
    pub const STABILIZE: u32 = Mode::Stabilize.number();
    pub const ALT_HOLD: u32 = Mode::AltHold.number();
    pub const MANUAL: u32 = Mode::Manual.number();
    pub use mavedge::ardusub::mode_name as name;
}

/// One LOCAL_POSITION_NED sample: the vehicle's own estimate in its local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    pub time_boot_ms: u32,
    pub pos_ned_m: [f64; 3],
    pub vel_ned_mps: [f64; 3],
}

/// A STATUSTEXT from the vehicle.
#[derive(Debug, Clone, Serialize)]
pub struct StatusText {
    pub time_boot_ms: Option<u32>,
    pub severity: u8,
    pub text: String,
}

/// What we know of the vehicle, updated from every frame it sends.
#[derive(Debug, Clone, Default)]
pub struct VehicleState {
    pub sysid: Option<u8>,
    pub compid: Option<u8>,
    pub mavtype: Option<MavType>,
    pub custom_mode: Option<u32>,
    pub armed: bool,
    pub system_status: Option<MavState>,
    pub heartbeats: u64,
    /// Frames of any kind from the vehicle.
    pub frames: u64,
    /// Latest vehicle clock (`time_boot_ms` of any timed message).
    pub time_boot_ms: Option<u32>,
    pub odometry: Option<Odometry>,
    pub odometry_count: u64,
    /// Latest ATTITUDE yaw, radians (NED: 0 = north, positive clockwise seen from above).
    pub yaw_rad: Option<f64>,
    pub attitude_count: u64,
    /// NAMED_VALUE_FLOAT "PilotGain": ArduSub scales MANUAL_CONTROL by it.
    pub pilot_gain: Option<f64>,
    pub statustexts: Vec<StatusText>,
    /// STATUSTEXTs dropped beyond [`MAX_STATUSTEXTS`].
    pub statustexts_dropped: u64,
    /// LOCAL_POSITION_NED samples older than the latest (reordered on the link): ignored.
    pub stale_odometry: u64,
    /// COMMAND_ACKs not yet claimed by the command protocol (bounded, oldest dropped).
    pub acks: VecDeque<COMMAND_ACK_DATA>,
}

impl VehicleState {
    pub fn mode_name(&self) -> String {
        self.custom_mode
            .map(mode::name)
            .unwrap_or_else(|| "unknown".into())
    }
}

/// A vehicle clock that goes back by more than this (ms) has rebooted; less is a sample
/// reordered on the link.
pub const REBOOT_JUMP_MS: i64 = 10_000;

/// What one frame was, to the state machine.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// Not from the vehicle (another system, or before any vehicle was found).
    Other,
    /// The HEARTBEAT that identified the vehicle: the link locks onto its sender.
    Found,
    /// From the vehicle.
    Vehicle,
}

/// Timed messages that carry the vehicle's clock.
fn time_boot_ms_of(msg: &MavMessage) -> Option<u32> {
    match msg {
        MavMessage::LOCAL_POSITION_NED(d) => Some(d.time_boot_ms),
        MavMessage::ATTITUDE(d) => Some(d.time_boot_ms),
        MavMessage::SYSTEM_TIME(d) => Some(d.time_boot_ms),
        MavMessage::NAMED_VALUE_FLOAT(d) => Some(d.time_boot_ms),
        MavMessage::GLOBAL_POSITION_INT(d) => Some(d.time_boot_ms),
        MavMessage::VFR_HUD(_) => None,
        MavMessage::SCALED_PRESSURE(d) => Some(d.time_boot_ms),
        MavMessage::AHRS2(_) => None,
        _ => None,
    }
}

/// STATUSTEXTs kept for the report (first half and latest half beyond this).
pub const MAX_STATUSTEXTS: usize = 256;
/// Unclaimed COMMAND_ACKs kept (oldest dropped): only the commands we wait for matter.
pub const MAX_PENDING_ACKS: usize = 32;

impl VehicleState {
    pub fn is_vehicle(&self, header: &MavHeader) -> bool {
        self.sysid.map(|s| s as u32) == Some(header.system_id)
    }

    /// Takes one message into the state; `wanted` restricts which system id may become the
    /// vehicle (`None` = the first vehicle heard).
    pub fn observe(&mut self, header: &MavHeader, msg: &MavMessage, wanted: Option<u8>) -> Heard {
        let mut heard = Heard::Vehicle;
        if let MavMessage::HEARTBEAT(hb) = msg {
            let is_vehicle_type = hb.mavtype != MavType::MAV_TYPE_GCS
                && hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID;
            let wanted = wanted.is_none_or(|s| s as u32 == header.system_id);
            if self.sysid.is_none() && is_vehicle_type && wanted {
                self.sysid = Some(header.system_id as u8);
                self.compid = Some(header.component_id);
                self.mavtype = Some(hb.mavtype);
                info!(
                    sysid = header.system_id,
                    compid = header.component_id,
                    mavtype = ?hb.mavtype,
                    autopilot = ?hb.autopilot,
                    "vehicle found"
                );
                heard = Heard::Found;
            }
        }
        if !self.is_vehicle(header) {
            return Heard::Other;
        }
        self.frames += 1;
        // The vehicle's clock only moves forward, but for a reboot: a message overtaken on
        // the link does not set it back.
        if let Some(t) = time_boot_ms_of(msg)
            && self
                .time_boot_ms
                .is_none_or(|now| t >= now || (now as i64 - t as i64) >= REBOOT_JUMP_MS)
        {
            self.time_boot_ms = Some(t);
        }
        match msg {
            MavMessage::HEARTBEAT(hb) if header.component_id == self.compid.unwrap_or(1) => {
                let armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if self.heartbeats > 0 && armed != self.armed {
                    info!(
                        armed,
                        "vehicle {}",
                        if armed { "armed" } else { "disarmed" }
                    );
                }
                if self.custom_mode.is_some_and(|m| m != hb.custom_mode) {
                    info!(mode = %mode::name(hb.custom_mode), "vehicle mode changed");
                }
                self.armed = armed;
                self.custom_mode = Some(hb.custom_mode);
                self.system_status = Some(hb.system_status);
                self.heartbeats += 1;
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                // A repeated sample (our emulator sends a held one again) is not a new one,
                // nor is one overtaken on the link by a newer one: acting on it would step the
                // controller back in time. A jump back by more than `REBOOT_JUMP_MS` is a
                // reboot, and starts the clock again.
                if let Some(o) = self.odometry {
                    let back = o.time_boot_ms as i64 - p.time_boot_ms as i64;
                    if back == 0 {
                        return heard;
                    }
                    if back > 0 && back < REBOOT_JUMP_MS {
                        self.stale_odometry += 1;
                        return heard;
                    }
                }
                self.odometry = Some(Odometry {
                    time_boot_ms: p.time_boot_ms,
                    pos_ned_m: [p.x as f64, p.y as f64, p.z as f64],
                    vel_ned_mps: [p.vx as f64, p.vy as f64, p.vz as f64],
                });
                self.odometry_count += 1;
            }
            MavMessage::ATTITUDE(a) => {
                self.yaw_rad = Some(a.yaw as f64);
                self.attitude_count += 1;
            }
            MavMessage::NAMED_VALUE_FLOAT(nv)
                if nv.name.to_str().map(|s| s.trim()) == Ok("PilotGain") =>
            {
                let g = nv.value as f64;
                if self.pilot_gain.is_none_or(|old| (old - g).abs() > 1e-6) {
                    info!(pilot_gain = g, "vehicle pilot gain");
                }
                self.pilot_gain = Some(g);
            }
            MavMessage::STATUSTEXT(st) => {
                let text = st.text.to_str().unwrap_or("").trim_end().to_string();
                let severity = st.severity as u8;
                if severity <= 3 {
                    warn!(severity, "vehicle: {text}");
                } else {
                    info!(severity, "vehicle: {text}");
                }
                // The first messages (boot, arming) and the latest are what a report needs.
                if self.statustexts.len() >= MAX_STATUSTEXTS {
                    self.statustexts.remove(MAX_STATUSTEXTS / 2);
                    self.statustexts_dropped += 1;
                }
                self.statustexts.push(StatusText {
                    time_boot_ms: self.time_boot_ms,
                    severity,
                    text,
                });
            }
            MavMessage::COMMAND_ACK(ack) => {
                debug!(command = ?ack.command, result = ?ack.result, "COMMAND_ACK");
                if self.acks.len() >= MAX_PENDING_ACKS {
                    self.acks.pop_front();
                }
                self.acks.push_back(ack.clone());
            }
            _ => {}
        }
        heard
    }

    /// STATUSTEXTs received so far (kept or dropped).
    pub fn statustexts_total(&self) -> u64 {
        self.statustexts.len() as u64 + self.statustexts_dropped
    }

    /// The STATUSTEXTs received since the total was `total_before`
    /// ([`VehicleState::statustexts_total`]), as far as they are kept (the latest are).
    pub fn statustexts_since(&self, total_before: u64) -> &[StatusText] {
        let n = self.statustexts_total().saturating_sub(total_before) as usize;
        &self.statustexts[self.statustexts.len() - n.min(self.statustexts.len())..]
    }

    /// Claims the oldest unclaimed COMMAND_ACK for `command`.
    pub fn take_ack(&mut self, command: MavCmd) -> Option<COMMAND_ACK_DATA> {
        let i = self.acks.iter().position(|a| a.command == command)?;
        self.acks.remove(i)
    }

    /// Forgets stale answers to `command` before asking again.
    pub fn forget_acks(&mut self, command: MavCmd) {
        self.acks.retain(|a| a.command != command);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_ACK_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, MavResult, STATUSTEXT_DATA,
    };

    fn hdr(sys: u32) -> MavHeader {
        MavHeader {
            system_id: sys,
            component_id: 1,
            sequence: 0,
        }
    }

    fn heartbeat(mavtype: MavType, armed: bool) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 2,
            mavtype,
            autopilot: if mavtype == MavType::MAV_TYPE_GCS {
                MavAutopilot::MAV_AUTOPILOT_INVALID
            } else {
                MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA
            },
            base_mode: if armed {
                MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
            } else {
                MavModeFlag::empty()
            },
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn odometry(t: u32, x: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            x,
            ..Default::default()
        })
    }

    #[test]
    fn a_gcs_or_an_unwanted_system_never_becomes_the_vehicle() {
        let mut v = VehicleState::default();
        assert_eq!(
            v.observe(&hdr(200), &heartbeat(MavType::MAV_TYPE_GCS, false), None),
            Heard::Other
        );
        assert_eq!(
            v.observe(
                &hdr(2),
                &heartbeat(MavType::MAV_TYPE_SUBMARINE, false),
                Some(1)
            ),
            Heard::Other
        );
        assert_eq!(v.sysid, None);
        // Odometry before the vehicle is known is not the vehicle's.
        assert_eq!(v.observe(&hdr(1), &odometry(10, 1.0), None), Heard::Other);
        assert_eq!(
            v.observe(
                &hdr(1),
                &heartbeat(MavType::MAV_TYPE_SUBMARINE, true),
                Some(1)
            ),
            Heard::Found
        );
        assert!(v.armed);
        assert_eq!(v.mode_name(), "ALT_HOLD");
        // A second vehicle does not take over, nor do its messages count.
        assert_eq!(
            v.observe(
                &hdr(3),
                &heartbeat(MavType::MAV_TYPE_SUBMARINE, false),
                None
            ),
            Heard::Other
        );
        assert_eq!(v.observe(&hdr(3), &odometry(20, 9.0), None), Heard::Other);
        assert!(v.armed);
        assert_eq!(v.odometry_count, 0);
    }

    #[test]
    fn repeated_odometry_samples_count_once_and_set_the_clock() {
        let mut v = VehicleState::default();
        v.observe(
            &hdr(1),
            &heartbeat(MavType::MAV_TYPE_SUBMARINE, false),
            None,
        );
        for (t, x) in [(100, 1.0), (100, 1.0), (200, 2.0)] {
            assert_eq!(v.observe(&hdr(1), &odometry(t, x), None), Heard::Vehicle);
        }
        assert_eq!(v.odometry_count, 2);
        assert_eq!(v.time_boot_ms, Some(200));
        assert_eq!(v.odometry.unwrap().pos_ned_m[0], 2.0);
    }

    /// A sample overtaken on the link by a newer one is dropped and counted, and the
    /// vehicle clock does not step back; a jump back of more than `REBOOT_JUMP_MS` is a
    /// reboot and starts the clock again. Any frame of the vehicle says the link is alive.
    #[test]
    fn reordered_samples_never_step_back_and_every_frame_keeps_the_link_alive() {
        let mut v = VehicleState::default();
        let sub = heartbeat(MavType::MAV_TYPE_SUBMARINE, false);
        v.observe(&hdr(1), &sub, None);
        v.observe(&hdr(1), &odometry(200, 2.0), None);
        v.observe(&hdr(1), &odometry(150, 9.0), None);
        assert_eq!(v.odometry_count, 1);
        assert_eq!(v.stale_odometry, 1);
        assert_eq!(v.odometry.unwrap().pos_ned_m[0], 2.0);
        assert_eq!(v.time_boot_ms, Some(200));
        let reboot = 200 + REBOOT_JUMP_MS as u32 + 1;
        v.observe(&hdr(1), &odometry(reboot, 3.0), None);
        v.observe(&hdr(1), &odometry(50, 4.0), None);
        assert_eq!(v.odometry_count, 3);
        assert_eq!(v.odometry.unwrap().pos_ned_m[0], 4.0);
        assert_eq!(v.time_boot_ms, Some(50));
        assert_eq!(v.frames, 5);
        v.observe(&hdr(7), &odometry(70, 1.0), None);
        assert_eq!(v.frames, 5, "another system is not the vehicle");
    }

    #[test]
    #[allow(clippy::needless_update)] // fields differ with mav2-message-extensions
    fn statustexts_and_acks_stay_bounded_and_acks_are_claimed_by_command() {
        let mut v = VehicleState::default();
        v.observe(
            &hdr(1),
            &heartbeat(MavType::MAV_TYPE_SUBMARINE, false),
            None,
        );
        for i in 0..(MAX_STATUSTEXTS + 100) {
            let st = MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                severity: mavlink::dialects::ardupilotmega::MavSeverity::MAV_SEVERITY_INFO,
                text: format!("text {i}").as_str().into(),
                ..Default::default()
            });
            v.observe(&hdr(1), &st, None);
        }
        assert_eq!(v.statustexts.len(), MAX_STATUSTEXTS);
        assert_eq!(v.statustexts_dropped, 100);
        assert_eq!(v.statustexts[0].text, "text 0");
        let total = v.statustexts_total();
        assert_eq!(total, MAX_STATUSTEXTS as u64 + 100);
        assert_eq!(v.statustexts_since(total - 2).len(), 2);
        assert_eq!(
            v.statustexts_since(total - 1)[0].text,
            format!("text {}", MAX_STATUSTEXTS + 99)
        );
        assert!(v.statustexts_since(total).is_empty());
        assert_eq!(
            v.statustexts.last().unwrap().text,
            format!("text {}", MAX_STATUSTEXTS + 99)
        );
        for _ in 0..(MAX_PENDING_ACKS * 3) {
            let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                command: MavCmd::MAV_CMD_REQUEST_MESSAGE,
                result: MavResult::MAV_RESULT_ACCEPTED,
                ..Default::default()
            });
            v.observe(&hdr(1), &ack, None);
        }
        assert_eq!(v.acks.len(), MAX_PENDING_ACKS);
        let arm = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            result: MavResult::MAV_RESULT_DENIED,
            ..Default::default()
        });
        v.observe(&hdr(1), &arm, None);
        let got = v.take_ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).unwrap();
        assert_eq!(got.result, MavResult::MAV_RESULT_DENIED);
        assert!(v.take_ack(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).is_none());
        v.forget_acks(MavCmd::MAV_CMD_REQUEST_MESSAGE);
        assert!(v.acks.is_empty());
    }
}
