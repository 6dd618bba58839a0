//! The storage side of the MAVLink mission protocol, as ArduPilot's
//! `GCS_MAVLink/MissionItemProtocol.cpp` and `AP_Mission` implement it: upload
//! (MISSION_COUNT → MISSION_REQUEST for each seq → MISSION_ITEM_INT … → MISSION_ACK),
//! download (MISSION_REQUEST_LIST → MISSION_COUNT, MISSION_REQUEST_INT → MISSION_ITEM_INT,
//! MISSION_REQUEST → MISSION_ITEM), MISSION_CLEAR_ALL, MISSION_SET_CURRENT →
//! MISSION_CURRENT. Flying AUTO is not emulated; the items are only stored.
//!
//! As in ArduPilot:
//! - item 0 is home: whatever is uploaded there, a download returns the vehicle's home
//!   (here the EKF origin at the surface, relative altitude 0);
//! - requests go out as MISSION_REQUEST (`queued_request_send`), and a request not answered
//!   within 1 s is sent again; an upload with no item for 8 s is cancelled
//!   (MAV_MISSION_OPERATION_CANCELLED, and "Mission upload timeout" on the uploading link). Those timers
//!   are [`MissionStore::poll`]'s, which the sim calls every step of simulated time, whether or not
//!   anything arrives;
//! - an item with the wrong seq is answered MAV_MISSION_INVALID_SEQUENCE and the upload
//!   goes on (the GCS resends); an item from another GCS is MAV_MISSION_DENIED, and so is
//!   a download while an upload is in progress;
//! - a second MISSION_COUNT from the same GCS restarts the upload.
//!
//! Only MAV_MISSION_TYPE_MISSION is stored (this mavlink build has no `mission_type`
//! field, so every message is of that type).

// ArduPilot still sends MISSION_REQUEST and answers MISSION_ITEM / MISSION_SET_CURRENT,
// all deprecated in MAVLink in favour of the _INT forms and MAV_CMD_DO_SET_MISSION_CURRENT.
#![allow(deprecated)]
// `..Default::default()` stands for the MAVLink 2 extension fields (mission_type, opaque_id)
// that this mavlink build leaves out; with them, they must default to the mission type.
#![allow(clippy::needless_update)]

use crate::protocol::outbox::{Addressee, Outbox, Sender};
use mavedge::TrafficCounters;
use mavlink::Message;
use mavlink::dialects::ardupilotmega::{
    MISSION_ACK_DATA, MISSION_COUNT_DATA, MISSION_CURRENT_DATA, MISSION_ITEM_DATA,
    MISSION_ITEM_INT_DATA, MISSION_REQUEST_DATA, MavFrame, MavMessage, MavMissionResult,
    MavSeverity,
};

/// ArduPilot's `upload_timeout_ms`.
pub const UPLOAD_TIMEOUT_MS: u64 = 8000;
/// ArduPilot's resend period of an unanswered item request (`wp_recv_timeout_ms`).
pub const REQUEST_RESEND_MS: u64 = 1000;
/// Most items stored (ArduSub's limit depends on the board's storage; SITL holds
/// thousands). A path of a few thousand waypoints fits.
pub const MAX_ITEMS: usize = 5000;

/// An upload in progress.
#[derive(Debug, Clone)]
struct Upload {
    /// The uploading GCS (system, component) and the link its MISSION_COUNT came in on.
    from: (u8, u8),
    link: usize,
    items: Vec<MISSION_ITEM_INT_DATA>,
    count: u16,
    last_receive_ms: u64,
    last_request_ms: u64,
}

/// The stored mission and the upload state machine.
#[derive(Debug, Clone, Default)]
pub struct MissionStore {
    items: Vec<MISSION_ITEM_INT_DATA>,
    current: u16,
    upload: Option<Upload>,
    /// Home returned as item 0: (lat e7, lon e7).
    home_e7: (i32, i32),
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

impl MissionStore {
    /// The stored items (item 0 as uploaded).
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
        for r in self.handle(from, msg, now_ms).unwrap_or_default() {
            out.reply(from.link, r);
        }
    }

    /// Handles one message if it belongs to the mission protocol: `Some(replies)` (for the
    /// link it came on), `None` for any other message. [`MissionStore::poll`] runs the timers.
    pub fn handle(
        &mut self,
        sender: Sender,
        msg: &MavMessage,
        now_ms: u64,
    ) -> Option<Vec<MavMessage>> {
        let from = sender.target();
        let ack = |r: MavMissionResult| {
            MavMessage::MISSION_ACK(MISSION_ACK_DATA {
                target_system: from.0,
                target_component: from.1,
                mavtype: r,
                ..Default::default()
            })
        };
        let out = match msg {
            MavMessage::MISSION_COUNT(m) => {
                if let Some(u) = &self.upload
                    && u.from != from
                {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_DENIED)]);
                }
                if m.count as usize > MAX_ITEMS {
                    tracing::warn!(
                        count = m.count,
                        "mission upload: only {MAX_ITEMS} items are supported"
                    );
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_NO_SPACE)]);
                }
                if m.count == 0 {
                    self.upload = None;
                    self.items.clear();
                    self.current = 0;
                    return Some(vec![
                        ack(MavMissionResult::MAV_MISSION_ACCEPTED),
                        self.mission_current(),
                    ]);
                }
                self.upload = Some(Upload {
                    from,
                    link: sender.link,
                    items: Vec::with_capacity(m.count as usize),
                    count: m.count,
                    last_receive_ms: now_ms,
                    last_request_ms: now_ms,
                });
                vec![self.request(0)]
            }
            MavMessage::MISSION_ITEM_INT(it) => {
                let Some(u) = self.upload.as_mut() else {
                    // ArduPilot: an item outside an upload is an error.
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_ERROR)]);
                };
                if u.from != from {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_DENIED)]);
                }
                if it.seq as usize != u.items.len() {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)]);
                }
                u.items.push(it.clone());
                u.last_receive_ms = now_ms;
                u.last_request_ms = now_ms;
                if u.items.len() == u.count as usize {
                    let u = self.upload.take().expect("upload");
                    self.items = u.items;
                    self.current = self.current.min(self.items.len().saturating_sub(1) as u16);
                    tracing::info!(items = self.items.len(), "mission uploaded");
                    vec![
                        ack(MavMissionResult::MAV_MISSION_ACCEPTED),
                        self.mission_current(),
                    ]
                } else {
                    let seq = u.items.len() as u16;
                    vec![self.request(seq)]
                }
            }
            MavMessage::MISSION_ITEM(_) => {
                // MAVLink 2 GCSs upload MISSION_ITEM_INT; ArduPilot converts the float
                // form, which loses precision: not accepted here.
                vec![ack(MavMissionResult::MAV_MISSION_UNSUPPORTED)]
            }
            MavMessage::MISSION_REQUEST_LIST(_) => {
                if self.upload.is_some() {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_DENIED)]);
                }
                vec![MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: self.items.len() as u16,
                    target_system: from.0,
                    target_component: from.1,
                    ..Default::default()
                })]
            }
            MavMessage::MISSION_REQUEST_INT(r) => {
                if self.upload.is_some() {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_DENIED)]);
                }
                match self.stored(r.seq, from) {
                    Some(it) => vec![MavMessage::MISSION_ITEM_INT(it)],
                    None => vec![ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)],
                }
            }
            MavMessage::MISSION_REQUEST(r) => {
                if self.upload.is_some() {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_DENIED)]);
                }
                match self.stored(r.seq, from) {
                    Some(it) => vec![MavMessage::MISSION_ITEM(to_float(&it))],
                    None => vec![ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)],
                }
            }
            MavMessage::MISSION_CLEAR_ALL(_) => {
                if self.upload.is_some() {
                    return Some(vec![ack(MavMissionResult::MAV_MISSION_ERROR)]);
                }
                self.items.clear();
                self.current = 0;
                vec![
                    ack(MavMissionResult::MAV_MISSION_ACCEPTED),
                    self.mission_current(),
                ]
            }
            MavMessage::MISSION_SET_CURRENT(s) => {
                if (s.seq as usize) < self.items.len() {
                    self.current = s.seq;
                    vec![self.mission_current()]
                } else {
                    vec![ack(MavMissionResult::MAV_MISSION_INVALID_SEQUENCE)]
                }
            }
            // The end of a download: nothing to do, as in ArduPilot.
            MavMessage::MISSION_ACK(_) => Vec::new(),
            _ => return None,
        };
        Some(out)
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
            let seq = u.items.len() as u16;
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

    /// MISSION_CURRENT for the stored mission.
    pub fn mission_current(&self) -> MavMessage {
        MavMessage::MISSION_CURRENT(MISSION_CURRENT_DATA {
            seq: self.current,
            ..Default::default()
        })
    }

    /// Item `seq` as a download returns it (item 0 = home), addressed to `to`.
    fn stored(&self, seq: u16, to: (u8, u8)) -> Option<MISSION_ITEM_INT_DATA> {
        let mut it = self.items.get(seq as usize)?.clone();
        if seq == 0 {
            it.x = self.home_e7.0;
            it.y = self.home_e7.1;
            it.z = 0.0;
            it.frame = MavFrame::MAV_FRAME_GLOBAL;
        }
        it.target_system = to.0;
        it.target_component = to.1;
        it.current = u8::from(seq == self.current);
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
        MISSION_REQUEST_INT_DATA, MISSION_REQUEST_LIST_DATA, MavCmd,
    };

    fn gcs() -> Sender {
        Sender {
            link: 0,
            system_id: 255,
            component_id: 190,
        }
    }

    /// What `poll` sends at `now_ms`.
    fn poll(s: &mut MissionStore, now_ms: u64) -> Vec<MavMessage> {
        let mut out = Outbox::default();
        s.poll(now_ms, &mut out);
        out.drain().map(|o| o.msg).collect()
    }

    fn item(seq: u16) -> MISSION_ITEM_INT_DATA {
        MISSION_ITEM_INT_DATA {
            seq,
            x: 338_100_000 + seq as i32,
            y: -1_183_900_000,
            z: -2.0,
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

    #[test]
    fn upload_requests_each_item_then_acks_and_download_returns_them() {
        let mut s = MissionStore::default();
        s.set_home_e7(1, 2);
        let r = s
            .handle(
                gcs(),
                &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 3,
                    ..Default::default()
                }),
                0,
            )
            .unwrap();
        assert!(matches!(
            r[..],
            [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq: 0,
                ..
            })]
        ));
        // A wrong seq is refused and the upload goes on.
        let r = s
            .handle(gcs(), &MavMessage::MISSION_ITEM_INT(item(1)), 10)
            .unwrap();
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_INVALID_SEQUENCE]);
        // Unanswered for over a second: the request goes out again.
        assert!(poll(&mut s, 500).is_empty());
        assert!(matches!(
            poll(&mut s, 1200)[..],
            [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA {
                seq: 0,
                ..
            })]
        ));
        for k in 0..3 {
            let r = s
                .handle(gcs(), &MavMessage::MISSION_ITEM_INT(item(k)), 1300)
                .unwrap();
            if k < 2 {
                assert!(
                    matches!(r[..], [MavMessage::MISSION_REQUEST(MISSION_REQUEST_DATA { seq, .. })] if seq == k + 1)
                );
            } else {
                assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ACCEPTED]);
            }
        }
        let r = s
            .handle(
                gcs(),
                &MavMessage::MISSION_REQUEST_LIST(MISSION_REQUEST_LIST_DATA::default()),
                2000,
            )
            .unwrap();
        assert!(matches!(
            r[..],
            [MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 3,
                target_system: 255,
                ..
            })]
        ));
        for k in 0..3u16 {
            let r = s
                .handle(
                    gcs(),
                    &MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                        seq: k,
                        ..Default::default()
                    }),
                    2000,
                )
                .unwrap();
            let MavMessage::MISSION_ITEM_INT(got) = &r[0] else {
                panic!("{r:?}")
            };
            if k == 0 {
                assert_eq!((got.x, got.y, got.z), (1, 2, 0.0), "item 0 is home");
            } else {
                assert_eq!(
                    (got.seq, got.x, got.y, got.z, got.command, got.frame),
                    (
                        k,
                        item(k).x,
                        item(k).y,
                        -2.0,
                        item(k).command,
                        item(k).frame
                    )
                );
            }
        }
        let r = s
            .handle(
                gcs(),
                &MavMessage::MISSION_CLEAR_ALL(Default::default()),
                3000,
            )
            .unwrap();
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_ACCEPTED]);
        assert!(s.items().is_empty());
    }

    #[test]
    fn a_silent_upload_is_cancelled_and_another_gcs_is_denied() {
        let mut s = MissionStore::default();
        s.handle(
            gcs(),
            &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count: 2,
                ..Default::default()
            }),
            0,
        );
        let other = Sender {
            system_id: 254,
            ..gcs()
        };
        let r = s
            .handle(
                other,
                &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 1,
                    ..Default::default()
                }),
                10,
            )
            .unwrap();
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_DENIED]);
        let r = s
            .handle(
                gcs(),
                &MavMessage::MISSION_REQUEST_LIST(Default::default()),
                10,
            )
            .unwrap();
        assert_eq!(acks(&r), [MavMissionResult::MAV_MISSION_DENIED]);
        let cancel = poll(&mut s, UPLOAD_TIMEOUT_MS + 1);
        assert_eq!(
            acks(&cancel),
            [MavMissionResult::MAV_MISSION_OPERATION_CANCELLED]
        );
        assert!(matches!(&cancel[0], MavMessage::STATUSTEXT(t)
            if t.text.to_str().unwrap() == "Mission upload timeout"));
        assert!(
            poll(&mut s, UPLOAD_TIMEOUT_MS + 2000).is_empty(),
            "cancelled once"
        );
        // Nothing was stored; a new upload may start.
        assert!(s.items().is_empty());
        let r = s
            .handle(
                other,
                &MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 1,
                    ..Default::default()
                }),
                9000,
            )
            .unwrap();
        assert!(matches!(r[..], [MavMessage::MISSION_REQUEST(_)]));
    }
}
