//! The storage side of the MAVLink mission protocol, as ArduPilot's
//! `GCS_MAVLink/MissionItemProtocol.cpp`, `MissionItemProtocol_Waypoints.cpp` and `AP_Mission`
//! implement it: upload (MISSION_COUNT → MISSION_REQUEST for each seq → MISSION_ITEM_INT … →
//! MISSION_ACK), download (MISSION_REQUEST_LIST → MISSION_COUNT, MISSION_REQUEST_INT →
//! MISSION_ITEM_INT, MISSION_REQUEST → MISSION_ITEM), MISSION_CLEAR_ALL, MISSION_SET_CURRENT →
//! MISSION_CURRENT. Flying AUTO is not emulated; the items are only stored.
//!
//! As in ArduPilot:
//! - each item is kept as `AP_Mission` packs it ([`packing`]): what a download returns is what
//!   ArduSub would return (NAV_WAYPOINT's acceptance radius 0, the non-INT frames, the altitude
//!   in whole centimetres), and an item it refuses is refused with its MAV_MISSION_RESULT;
//! - each item is written as it arrives (`append_item` / `replace_item`): MISSION_COUNT first
//!   truncates the stored mission to the new count, so an upload that fails or times out leaves
//!   what it had written;
//! - a MISSION_COUNT above what the storage holds at that moment is answered
//!   MAV_MISSION_NO_SPACE with the STATUSTEXT "Only N items are supported"
//!   (`MissionItemProtocol::handle_mission_count`: `packet.count > max_items()`, and
//!   `max_items()` is `mission.num_commands_max()`). Until [`MISSION_INIT_MS`] after boot that is
//!   0: ArduSub answers MAVLink from its delay callback while `init_ardupilot` is still running,
//!   and `AP_Mission::num_commands_max()` returns `_commands_max` (AP_Mission.h), which
//!   `AP_Mission::init` sets from the storage size (older versions: `(_storage.size() - 4) /
//!   AP_MISSION_EEPROM_COMMAND_SIZE`, AP_Mission.cpp). Afterwards it is [`MAX_ITEMS`];
//! - a completed upload is "Flight plan received" (INFO, on the uploading link), then
//!   MISSION_ACK ACCEPTED;
//! - item 0 is home: whatever is uploaded there, a download returns the vehicle's home
//!   (here the EKF origin at the surface, MAV_FRAME_GLOBAL, altitude 0);
//! - requests go out as MISSION_REQUEST (`queued_request_send`), and a request not answered
//!   within 1 s is sent again; an upload with no item for 8 s is cancelled
//!   (MAV_MISSION_OPERATION_CANCELLED, and "Mission upload timeout" on the uploading link). Those timers
//!   are [`MissionStore::poll`]'s, which the sim calls every step of simulated time, whether or not
//!   anything arrives;
//! - an item with the wrong seq is answered MAV_MISSION_INVALID_SEQUENCE and the upload
//!   goes on (the GCS resends); an item from another GCS is MAV_MISSION_DENIED, and so is
//!   a download while an upload is in progress; a request beyond the mission is answered with
//!   the mission's MISSION_COUNT and MAV_MISSION_ERROR (`get_item`);
//! - a second MISSION_COUNT from the same GCS restarts the upload;
//! - MISSION_CURRENT is not sent on upload: it is streamed in the EXTENDED_STATUS stream
//!   (ArduSub's `STREAM_EXTENDED_STATUS_msgs` has MSG_CURRENT_WAYPOINT; see
//!   `protocol::streams`), built by [`MissionStore::mission_current`], and sent once in answer
//!   to a MISSION_SET_CURRENT that `set_current_cmd` accepts.
//!
//! Only MAV_MISSION_TYPE_MISSION is stored (fence and rally points are not emulated).
//! MISSION_ITEM_REACHED is sent by a mission being flown, which this emulator does not do.

// ArduPilot still sends MISSION_REQUEST and answers MISSION_ITEM / MISSION_SET_CURRENT,
// all deprecated in MAVLink in favour of the _INT forms and MAV_CMD_DO_SET_MISSION_CURRENT.
#![allow(deprecated)]
// `..Default::default()` stands for the MAVLink 2 extension fields (mission_type, opaque_id).
#![allow(clippy::needless_update)]

pub mod packing;

use crate::protocol::outbox::{Addressee, Outbox, Sender};
use mavedge::TrafficCounters;
use mavlink::Message;
use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA, MavCmd, MavFrame, MavMessage, MavMissionResult,
    MavSeverity, MissionState,
};

/// ArduPilot's `upload_timeout_ms`.
pub const UPLOAD_TIMEOUT_MS: u64 = 8000;
/// ArduPilot's resend period of an unanswered item request (`wp_recv_timeout_ms`).
pub const REQUEST_RESEND_MS: u64 = 1000;
/// Most items stored once the storage is up: `num_commands_max()`, the mission storage's bytes
/// over 15 bytes a command. It depends on the board (about 700 on a Pixhawk's FRAM, thousands
/// with the SD-card mission storage of newer boards and SITL); not measured here. A path of a
/// few thousand waypoints fits.
pub const MAX_ITEMS: usize = 5000;
/// Simulated time after boot until the mission storage holds anything (before it,
/// `num_commands_max()` is 0 and every non-empty upload is NO_SPACE). ArduSub SITL 4.7 refused a
/// 115-item upload about one second after start and accepted it a few seconds later (issue 22);
/// the emulator's first HEARTBEAT is at 1 s (`streams::BOOT_MS`), and 2 s is where its boot
/// reaches the storage. A GCS that retries NO_SPACE for a few seconds gets through.
pub const MISSION_INIT_MS: u64 = 2000;
/// `MAV_CMD_NAV_LAST`: command ids up to it are navigation commands (`AP_Mission::is_nav_cmd`).
const NAV_LAST: u32 = 95;

/// An upload in progress.
#[derive(Debug, Clone)]
struct Upload {
    /// The uploading GCS (system, component) and the link its MISSION_COUNT came in on.
    from: (u8, u8),
    link: usize,
    /// The next seq requested (`request_i`) and the number of items (`request_last` + 1).
    next: u16,
    count: u16,
    last_receive_ms: u64,
    last_request_ms: u64,
}

/// The stored mission and the upload state machine.
#[derive(Debug, Clone, Default)]
pub struct MissionStore {
    /// The items as `AP_Mission` keeps them (what a download returns, item 0 as uploaded).
    items: Vec<MISSION_ITEM_INT_DATA>,
    /// The current navigation command's index (`_nav_cmd.index`), None: none
    /// (`AP_MISSION_CMD_INDEX_NONE`).
    current: Option<u16>,
    upload: Option<Upload>,
    /// Home returned as item 0: (lat e7, lon e7).
    home_e7: (i32, i32),
    /// The state of a mission AUTO has flown (ACTIVE, COMPLETE, PAUSED), None: never started.
    flight: Option<MissionState>,
}

/// Whether `msg` belongs to the mission protocol (what [`MissionStore::handle`] takes).
pub fn is_mission_message(msg: &MavMessage) -> bool {
    matches!(
        msg,
        MavMessage::MISSION_COUNT(_)
            | MavMessage::MISSION_ITEM_INT(_)
            | MavMessage::MISSION_ITEM(_)
            | MavMessage::MISSION_REQUEST_LIST(_)
            | MavMessage::MISSION_REQUEST_INT(_)
            | MavMessage::MISSION_REQUEST(_)
            | MavMessage::MISSION_CLEAR_ALL(_)
            | MavMessage::MISSION_SET_CURRENT(_)
            | MavMessage::MISSION_ACK(_)
    )
}

/// `num_commands_max()` at `now_ms` of simulated time since boot.
pub fn max_items(now_ms: u64) -> usize {
    if now_ms < MISSION_INIT_MS {
        0
    } else {
        MAX_ITEMS
    }
}

impl MissionStore {
    /// The stored items as `AP_Mission` keeps them (item 0 as uploaded).
    pub fn items(&self) -> &[MISSION_ITEM_INT_DATA] {
        &self.items
    }

    /// Sets the home returned as item 0 on download (the EKF origin).
    pub fn set_home_e7(&mut self, lat_e7: i32, lon_e7: i32) {
        self.home_e7 = (lat_e7, lon_e7);
    }

    /// A received message: a mission message addressed to `us` is handled and answered on the link it
    /// came in on; one for another vehicle is not ours (ArduPilot routes it on) and is counted as
    /// `wrong_target`; any other message is left alone.
    pub fn receive(
        &mut self,
        from: Sender,
        msg: &MavMessage,
        now_ms: u64,
        us: Addressee,
        out: &mut Outbox,
        counters: &mut TrafficCounters,
    ) {
        if !is_mission_message(msg) {
            return;
        }
        let for_us = msg
            .target_system_id()
            .is_none_or(|s| us.accepts(s, msg.target_component_id().unwrap_or(0)));
        if !for_us {
            counters.wrong_target += 1;
            return;
        }
        self.handle(from, msg, now_ms, out);
    }

    /// Handles one message of the mission protocol at `now_ms` (simulated time since boot):
    /// replies go to the link it came on, texts as ArduPilot sends them (to every link, or to
    /// the uploading one). Returns whether the message belongs to the protocol.
    /// [`MissionStore::poll`] runs the timers.
    pub fn handle(
        &mut self,
        sender: Sender,
        msg: &MavMessage,
        now_ms: u64,
        out: &mut Outbox,
    ) -> bool {
        let from = sender.target();
        let link = sender.link;
        let ack = |r: MavMissionResult| {
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: from.0,
                target_component: from.1,
                mavtype: r,
                ..Default::default()
            })
        };
        match msg {
            MavMessage::MISSION_COUNT(m) => {
                if let Some(u) = &self.upload
                    && u.from != from
                {
                    out.reply(link, ack(MavMissionResult::MAV_MISSION_DENIED));
                    return true;
                }
                // The same GCS restarts its upload.
                self.upload = None;
                let max = max_items(now_ms);
                if m.count as usize > max {
                    tracing::warn!(count = m.count, max, now_ms, "mission upload: no space");
                    out.reply(link, ack(MavMissionResult::MAV_MISSION_NO_SPACE));
                    out.say(
                        MavSeverity::MAV_SEVERITY_WARNING,
                        format!("Only {max} items are supported"),
                    );
                    return true;
                }
                // `mission.truncate(count)`.
                self.items.truncate(m.count as usize);
                self.flight = None;
                if m.count == 0 {
                    self.complete(link, from, out);
                    return true;
                }
                self.upload = Some(Upload {
                    from,
                    link,
                    next: 0,
                    count: m.count,
                    last_receive_ms: now_ms,
                    last_request_ms: now_ms,
                });
                out.reply(link, self.request(0));
            }
            MavMessage::MISSION_ITEM_INT(it) => self.item(it, from, link, now_ms, out),
            MavMessage::MISSION_ITEM(it) => match packing::from_float(it) {
                Ok(int) => self.item(&int, from, link, now_ms, out),
                // Answered, and the upload goes on (`GCS_MAVLINK::handle_mission_item`).
                Err(r) => out.reply(link, ack(r)),
            },
            MavMessage::MISSION_REQUEST_LIST(_) => {
                if self.upload.is_some() {
                    out.reply(link, ack(MavMissionResult::MAV_MISSION_DENIED));
                    return true;
                }
                out.reply(link, self.count_message(from));
            }
            MavMessage::MISSION_REQUEST_INT(r) => {
                if self.upload.is_some() {
                    out.reply(link, ack(MavMissionResult::MAV_MISSION_DENIED));
                    return true;
                }
                match self.stored(r.seq, from) {
                    Some(it) => out.reply(link, MavMessage::MISSION_ITEM_INT(it)),
                    None => {
                        out.reply(link, self.count_message(from));
                        out.reply(link, ack(MavMissionResult::MAV_MISSION_ERROR));
                    }
                }
            }
            MavMessage::MISSION_REQUEST(r) => {
                if self.upload.is_some() {
                    out.reply(link, ack(MavMissionResult::MAV_MISSION_DENIED));
                    return true;
                }
                match self.stored(r.seq, from) {
                    Some(it) => out.reply(link, MavMessage::MISSION_ITEM(to_float(&it))),
                    None => {
                        out.reply(link, self.count_message(from));
                        out.reply(link, ack(MavMissionResult::MAV_MISSION_ERROR));
                    }
                }
            }
            MavMessage::MISSION_CLEAR_ALL(_) => {
                if self.upload.is_some() {
                    out.reply(link, ack(MavMissionResult::MAV_MISSION_ERROR));
                    return true;
                }
                self.items.clear();
                self.current = None;
                self.flight = None;
                out.reply(link, ack(MavMissionResult::MAV_MISSION_ACCEPTED));
            }
            MavMessage::MISSION_SET_CURRENT(s) => {
                // `set_current_cmd` with the mission stopped: the first navigation command at
                // or after seq (0 meaning 1) becomes current; refused silently otherwise.
                if let Some(k) = self.set_current(s.seq) {
                    self.current = Some(k);
                    out.reply(link, MavMessage::MISSION_CURRENT(self.mission_current()));
                }
            }
            // The end of a download: nothing to do, as in ArduPilot.
            MavMessage::MISSION_ACK(_) => {}
            _ => return false,
        }
        true
    }

    /// One item of an upload (`MissionItemProtocol::handle_mission_item`).
    fn item(
        &mut self,
        it: &MISSION_ITEM_INT_DATA,
        from: (u8, u8),
        link: usize,
        now_ms: u64,
        out: &mut Outbox,
    ) {
        let ack = |r: MavMissionResult| {
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: from.0,
                target_component: from.1,
                mavtype: r,
                ..Default::default()
            })
        };
        let Some(u) = self.upload.as_ref() else {
            // ArduPilot: an item outside an upload is an error.
            out.reply(link, ack(MavMissionResult::MAV_MISSION_ERROR));
            return;
        };
        if it.seq != u.next {
            out.reply(link, ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE));
            return;
        }
        if u.from != from {
            out.reply(link, ack(MavMissionResult::MAV_MISSION_DENIED));
            return;
        }
        let (up_link, count) = (u.link, u.count);
        let kept = packing::keep(it).and_then(|k| {
            let seq = k.seq as usize;
            if seq < self.items.len() {
                self.items[seq] = k;
                Ok(())
            } else if seq == self.items.len() {
                self.items.push(k);
                Ok(())
            } else {
                Err(MavMissionResult::MAV_MISSION_ERROR)
            }
        });
        if let Err(r) = kept {
            tracing::warn!(seq = it.seq, command = ?it.command, result = ?r, "mission item refused");
            out.reply(up_link, ack(r));
            self.upload = None;
            return;
        }
        let u = self.upload.as_mut().expect("upload");
        u.next += 1;
        u.last_receive_ms = now_ms;
        if u.next >= count {
            self.upload = None;
            self.complete(up_link, from, out);
        } else {
            u.last_request_ms = now_ms;
            let next = u.next;
            out.reply(up_link, self.request(next));
        }
    }

    /// `transfer_is_complete`: "Flight plan received" on the uploading link, then the ACK.
    fn complete(&mut self, link: usize, from: (u8, u8), out: &mut Outbox) {
        tracing::info!(items = self.items.len(), "mission uploaded");
        out.say_on(link, MavSeverity::MAV_SEVERITY_INFO, "Flight plan received");
        out.reply(
            link,
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: from.0,
                target_component: from.1,
                mavtype: MavMissionResult::MAV_MISSION_ACCEPTED,
                ..Default::default()
            }),
        );
    }

    /// `AP_Mission::set_current_cmd` on a stopped mission: the index of the first navigation
    /// command at or after `seq` (0 restarts at 1), None when refused (seq beyond the mission,
    /// a mission of home only, no navigation command after it).
    fn set_current(&self, seq: u16) -> Option<u16> {
        let n = self.items.len();
        if seq as usize >= n || n == 1 {
            return None;
        }
        let first = seq.max(1) as usize;
        self.items[first..]
            .iter()
            .position(|it| {
                let id = it.command as u32;
                id <= NAV_LAST || it.command == MavCmd::MAV_CMD_NAV_SET_YAW_SPEED
            })
            .map(|k| (first + k) as u16)
    }

    /// Upload timers (ArduPilot's `MissionItemProtocol::update`) at `now_ms` of simulated time: the
    /// request sent again after [`REQUEST_RESEND_MS`] unanswered, the upload cancelled after
    /// [`UPLOAD_TIMEOUT_MS`] without an item. Replies go to the uploading GCS's link.
    pub fn poll(&mut self, now_ms: u64, out: &mut Outbox) {
        let Some(u) = self.upload.as_mut() else {
            return;
        };
        let (from, link) = (u.from, u.link);
        if now_ms.saturating_sub(u.last_receive_ms) > UPLOAD_TIMEOUT_MS {
            self.upload = None;
            tracing::warn!(now_ms, "mission upload timed out");
            out.say_on(
                link,
                MavSeverity::MAV_SEVERITY_WARNING,
                "Mission upload timeout",
            );
            out.reply(
                link,
                MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                    target_system: from.0,
                    target_component: from.1,
                    mavtype: MavMissionResult::MAV_MISSION_OPERATION_CANCELLED,
                    ..Default::default()
                }),
            );
        } else if now_ms.saturating_sub(u.last_request_ms) > REQUEST_RESEND_MS {
            u.last_request_ms = now_ms;
            let seq = u.next;
            out.reply(link, self.request(seq));
        }
    }

    fn request(&self, seq: u16) -> MavMessage {
        let from = self.upload.as_ref().map_or((0, 0), |u| u.from);
        MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
            seq,
            target_system: from.0,
            target_component: from.1,
            ..Default::default()
        })
    }

    fn count_message(&self, to: (u8, u8)) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: self.items.len() as u16,
            target_system: to.0,
            target_component: to.1,
            ..Default::default()
        })
    }

    /// AUTO flies navigation command `seq` (or has finished the mission, `state` COMPLETE):
    /// MISSION_CURRENT follows it.
    pub fn set_flying(&mut self, seq: u16, state: MissionState) {
        self.current = Some(seq);
        self.flight = Some(state);
    }

    /// AUTO left before the end (`AP_Mission::stop`): PAUSED where it was.
    pub fn stop_flying(&mut self) {
        if self.flight == Some(MissionState::MISSION_STATE_ACTIVE) {
            self.flight = Some(MissionState::MISSION_STATE_PAUSED);
        }
    }

    /// Where AUTO resumes (`start_or_resume` with MIS_RESTART 0): the current command unless the
    /// mission was completed.
    pub fn resume_seq(&self) -> Option<u16> {
        match self.flight {
            Some(MissionState::MISSION_STATE_COMPLETE) => None,
            _ => self.current,
        }
    }

    /// MISSION_CURRENT as ArduPilot's `send_mission_current` fills it: seq the current
    /// navigation command (0 when none, `get_current_nav_index`), total the items without home,
    /// state NO_MISSION or NOT_STARTED until AUTO flies it, then ACTIVE / PAUSED / COMPLETE;
    /// mission_mode 1 while in AUTO ([`MissionStore::set_flying`]), else 0.
    pub fn mission_current(&self) -> MISSION_CURRENT_DATA {
        let total = self.items.len().saturating_sub(1) as u16;
        let mission_state = match (total, self.flight) {
            (0, _) => MissionState::MISSION_STATE_NO_MISSION,
            (_, Some(s)) => s,
            _ => MissionState::MISSION_STATE_NOT_STARTED,
        };
        MISSION_CURRENT_DATA {
            seq: self.current.unwrap_or(0),
            total,
            mission_state,
            mission_mode: u8::from(matches!(
                self.flight,
                Some(MissionState::MISSION_STATE_ACTIVE | MissionState::MISSION_STATE_COMPLETE)
            )),
            ..Default::default()
        }
    }

    /// Item `seq` as a download returns it (item 0 = home, readable even with no mission),
    /// addressed to `to`.
    fn stored(&self, seq: u16, to: (u8, u8)) -> Option<MISSION_ITEM_INT_DATA> {
        let mut it = if seq == 0 {
            MISSION_ITEM_INT_DATA {
                x: self.home_e7.0,
                y: self.home_e7.1,
                z: 0.0,
                command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                frame: MavFrame::MAV_FRAME_GLOBAL,
                autocontinue: 1,
                ..Default::default()
            }
        } else {
            self.items.get(seq as usize)?.clone()
        };
        it.seq = seq;
        it.target_system = to.0;
        it.target_component = to.1;
        // ArduPilot compares the command id with the current nav index here (`get_item`),
        // which for a mission not being flown never matches.
        it.current = 0;
        Some(it)
    }
}

fn to_float(it: &MISSION_ITEM_INT_DATA) -> MISSION_ITEM_DATA {
    MISSION_ITEM_DATA {
        param1: it.param1,
        param2: it.param2,
        param3: it.param3,
        param4: it.param4,
        x: it.x as f32 * 1e-7,
        y: it.y as f32 * 1e-7,
        z: it.z,
        seq: it.seq,
        command: it.command,
        target_system: it.target_system,
        target_component: it.target_component,
        frame: it.frame,
        current: it.current,
        autocontinue: it.autocontinue,
        ..Default::default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MISSION_SET_CURRENT_DATA,
    };

    /// Booted: the storage is up.
    const UP_MS: u64 = MISSION_INIT_MS + 1000;

    fn gcs() -> Sender {
        Sender {
            link: 0,
            system_id: 255,
            component_id: 190,
        }
    }

    /// What `handle` sends (texts included) for `msg` at `now_ms`.
    fn handle(s: &mut MissionStore, from: Sender, msg: MavMessage, now_ms: u64) -> Vec<MavMessage> {
        let mut out = Outbox::default();
        assert!(s.handle(from, &msg, now_ms, &mut out));
        out.flush_texts();
        out.drain().map(|o| o.msg).collect()
    }

    /// What `poll` sends at `now_ms`.
    fn poll(s: &mut MissionStore, now_ms: u64) -> Vec<MavMessage> {
        let mut out = Outbox::default();
        s.poll(now_ms, &mut out);
        out.drain().map(|o| o.msg).collect()
    }

    fn count(n: u16) -> MavMessage {
        MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
            count: n,
            ..Default::default()
        })
    }

    fn item(seq: u16) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            seq,
            x: 338_100_000 + seq as i32,
            y: -1_183_900_000,
            z: -2.0,
            param1: 3.0,
            param2: 0.5,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            autocontinue: 1,
            ..Default::default()
        }
    }

    fn acks(v: &[MavMessage]) -> Vec<MavMissionResult> {
        v.iter()
            .filter_map(|m| match m {
                MavMessage::MISSION_ACK(a) => Some(a.mavtype),
                _ => None,
            })
            .collect()
    }

    fn texts(v: &[MavMessage]) -> Vec<String> {
        v.iter()
            .filter_map(|m| match m {
                MavMessage::STATUSTEXT(t) => Some(t.text.to_str().unwrap().to_string()),
                _ => None,
            })
            .collect()
    }

    /// Uploads `items` from the GCS at `now_ms`, every step answered; the last replies.
    fn upload_all(
        s: &mut MissionStore,
        items: &[MISSION_ITEM_INT_DATA],
        now_ms: u64,
    ) -> Vec<MavMessage> {
        let mut r = handle(s, gcs(), count(items.len() as u16), now_ms);
        for it in items {
            assert!(
                matches!(r[..], [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA { seq, .. })] if seq == it.seq),
                "{r:?}"
            );
            r = handle(s, gcs(), MavMessage::MISSION_ITEM_INT(it.clone()), now_ms);
        }
        r
    }

    fn download(s: &mut MissionStore, seq: u16) -> Vec<MavMessage> {
        handle(
            s,
            gcs(),
            MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                ..Default::default()
            }),
            UP_MS,
        )
    }

    #[test]
    fn upload_requests_each_item_then_acks_and_download_returns_them_as_ardusub_keeps_them() {
        let mut s = MissionStore::default();
        s.set_home_e7(1, 2);
        let r = handle(&mut s, gcs(), count(3), UP_MS);
        assert!(matches!(
            r[..],
            [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq: 0,
                ..
            })]
        ));
        // A wrong seq is refused and the upload goes on.
        let r = handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_ITEM_INT(item(1)),
            UP_MS + 10,
        );
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_INVALID_SEQUENCE]);
        // Unanswered for over a second: the request goes out again.
        assert!(poll(&mut s, UP_MS + 500).is_empty());
        assert!(matches!(
            poll(&mut s, UP_MS + 1200)[..],
            [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq: 0,
                ..
            })]
        ));
        let items: Vec<_> = (0..3).map(item).collect();
        let mut r = Vec::new();
        for it in &items {
            r = handle(
                &mut s,
                gcs(),
                MavMessage::MISSION_ITEM_INT(it.clone()),
                UP_MS + 1300,
            );
        }
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ACCEPTED]);
        assert_eq!(texts(&r), ["Flight plan received"]);
        assert!(
            r.iter()
                .all(|m| !matches!(m, MavMessage::MISSION_CURRENT(_))),
            "MISSION_CURRENT is streamed, not sent on upload"
        );
        let r = handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
            UP_MS,
        );
        assert!(matches!(
            r[..],
            [MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 3,
                target_system: 255,
                ..
            })]
        ));
        for k in 0..3u16 {
            let r = download(&mut s, k);
            let MavMessage::MISSION_ITEM_INT(got) = &r[0] else {
                panic!("{r:?}")
            };
            assert_eq!((got.target_system, got.target_component), (255, 190));
            if k == 0 {
                assert_eq!((got.x, got.y, got.z), (1, 2, 0.0), "item 0 is home");
                assert_eq!(got.frame, MavFrame::MAV_FRAME_GLOBAL);
            } else {
                let sent = item(k);
                assert_eq!(
                    (got.seq, got.x, got.y, got.z, got.command, got.param1),
                    (k, sent.x, sent.y, -2.0, sent.command, 3.0)
                );
                // ArduSub: the acceptance radius is not kept, the frame is the non-INT one.
                assert_eq!(got.param2, 0.0);
                assert_eq!(got.frame, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT);
                assert_eq!((got.autocontinue, got.current), (1, 0));
            }
        }
        // Beyond the mission: the count again, then an error.
        let r = download(&mut s, 3);
        assert!(matches!(
            r[0],
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA { count: 3, .. })
        ));
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ERROR]);
        let r = handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_CLEAR_ALL(Default::default()),
            UP_MS,
        );
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ACCEPTED]);
        assert!(s.items().is_empty());
    }

    #[test]
    fn before_the_storage_is_up_an_upload_is_no_space_with_ardupilots_text_and_later_accepted() {
        let mut s = MissionStore::default();
        let r = handle(&mut s, gcs(), count(115), 1000);
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_NO_SPACE]);
        assert_eq!(texts(&r), ["Only 0 items are supported"]);
        assert!(poll(&mut s, 1500).is_empty(), "no upload started");
        // The same count once the storage is up: the first request.
        let r = handle(&mut s, gcs(), count(115), MISSION_INIT_MS);
        assert!(matches!(
            r[..],
            [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq: 0,
                ..
            })]
        ));
        // Above the board's capacity: NO_SPACE, whatever the time.
        let r = handle(&mut s, gcs(), count(MAX_ITEMS as u16 + 1), UP_MS);
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_NO_SPACE]);
        assert_eq!(texts(&r), [format!("Only {MAX_ITEMS} items are supported")]);
        // An empty mission needs no space.
        let r = handle(&mut s, gcs(), count(0), 500);
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ACCEPTED]);
    }

    #[test]
    fn a_refused_item_ends_the_upload_and_leaves_what_was_written() {
        let mut s = MissionStore::default();
        let old: Vec<_> = (0..5).map(item).collect();
        assert_eq!(
            acks(&upload_all(&mut s, &old, UP_MS)),
            [MavMissionResult::MAV_MISSION_ACCEPTED]
        );
        // A new upload of 4 whose item 2 has an unsupported frame.
        let mut new: Vec<_> = (0..4)
            .map(|k| MISSION_ITEM_INT_DATA { z: -7.0, ..item(k) })
            .collect();
        new[2].frame = MavFrame::MAV_FRAME_LOCAL_NED;
        let mut r = handle(&mut s, gcs(), count(4), UP_MS);
        for it in &new[..3] {
            assert!(matches!(r[..], [MavMessage::MISSION_REQUEST(_)]), "{r:?}");
            r = handle(
                &mut s,
                gcs(),
                MavMessage::MISSION_ITEM_INT(it.clone()),
                UP_MS,
            );
        }
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME]);
        // Truncated to 4 at the count, items 0 and 1 replaced, 2 and 3 the old ones.
        let z: Vec<f32> = s.items().iter().map(|i| i.z).collect();
        assert_eq!(z, [-7.0, -7.0, -2.0, -2.0]);
        // The upload is over: an item now is an error.
        let r = handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_ITEM_INT(new[3].clone()),
            UP_MS,
        );
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ERROR]);
    }

    #[test]
    fn a_float_item_is_taken_and_a_float_download_answers_the_non_int_frame() {
        let mut s = MissionStore::default();
        handle(&mut s, gcs(), count(2), UP_MS);
        handle(&mut s, gcs(), MavMessage::MISSION_ITEM_INT(item(0)), UP_MS);
        let f = MISSION_ITEM_DATA {
            seq: 1,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            x: 33.81,
            y: -118.39,
            z: -3.0,
            autocontinue: 1,
            ..Default::default()
        };
        let r = handle(&mut s, gcs(), MavMessage::MISSION_ITEM(f), UP_MS);
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ACCEPTED]);
        let r = handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq: 1,
                ..Default::default()
            }),
            UP_MS,
        );
        let MavMessage::MISSION_ITEM(got) = &r[0] else {
            panic!("{r:?}")
        };
        assert!((got.x - 33.81).abs() < 1e-5 && (got.y + 118.39).abs() < 1e-5);
        assert_eq!(
            (got.z, got.frame),
            (-3.0, MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT)
        );
    }

    #[test]
    fn mission_current_follows_set_current_to_the_next_navigation_command() {
        let mut s = MissionStore::default();
        assert_eq!(
            s.mission_current().mission_state,
            MissionState::MISSION_STATE_NO_MISSION
        );
        let mut items: Vec<_> = (0..4).map(item).collect();
        items[1] = MISSION_ITEM_INT_DATA {
            seq: 1,
            command: MavCmd::MAV_CMD_DO_CHANGE_SPEED,
            param1: 1.0,
            param2: 0.3,
            ..Default::default()
        };
        upload_all(&mut s, &items, UP_MS);
        let c = s.mission_current();
        assert_eq!((c.seq, c.total), (0, 3));
        assert_eq!(c.mission_state, MissionState::MISSION_STATE_NOT_STARTED);
        let set = |seq| {
            MavMessage::MISSION_SET_CURRENT(MISSION_SET_CURRENT_DATA {
                seq,
                ..Default::default()
            })
        };
        // 0 restarts at 1, a DO command is skipped to the next waypoint.
        let r = handle(&mut s, gcs(), set(0), UP_MS);
        assert!(
            matches!(
                r[..],
                [MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                    seq: 2,
                    ..
                })]
            ),
            "{r:?}"
        );
        let r = handle(&mut s, gcs(), set(3), UP_MS);
        assert!(matches!(
            r[..],
            [MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
                seq: 3,
                total: 3,
                ..
            })]
        ));
        // Beyond the mission: refused, nothing sent, nothing changed.
        assert!(handle(&mut s, gcs(), set(4), UP_MS).is_empty());
        assert_eq!(s.mission_current().seq, 3);
        handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_CLEAR_ALL(Default::default()),
            UP_MS,
        );
        let c = s.mission_current();
        assert_eq!((c.seq, c.total), (0, 0));
    }

    #[test]
    fn a_silent_upload_is_cancelled_and_another_gcs_is_denied() {
        let mut s = MissionStore::default();
        handle(&mut s, gcs(), count(2), UP_MS);
        let other = Sender {
            system_id: 254,
            ..gcs()
        };
        let r = handle(&mut s, other, count(1), UP_MS + 10);
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_DENIED]);
        let r = handle(
            &mut s,
            gcs(),
            MavMessage::MISSION_REQUEST_LIST(Default::default()),
            UP_MS + 10,
        );
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_DENIED]);
        let cancel = poll(&mut s, UP_MS + UPLOAD_TIMEOUT_MS + 1);
        assert_eq!(
            acks(&cancel),
            [MavMissionResult::MAV_MISSION_OPERATION_CANCELLED]
        );
        assert!(matches!(&cancel[0], MavMessage::STATUSTEXT(t)
            if t.text.to_str().unwrap() == "Mission upload timeout"));
        assert!(
            poll(&mut s, UP_MS + UPLOAD_TIMEOUT_MS + 2000).is_empty(),
            "cancelled once"
        );
        // Nothing was stored; a new upload may start.
        assert!(s.items().is_empty());
        let r = handle(&mut s, other, count(1), UP_MS + 9000);
        assert!(matches!(r[..], [MavMessage::MISSION_REQUEST(_)]));
    }
}
