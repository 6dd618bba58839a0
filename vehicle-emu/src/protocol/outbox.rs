//! What every protocol handler shares: who sent a message ([`Sender`]), whether it is addressed to this
//! vehicle ([`Addressee`]), and where replies, broadcasts and STATUSTEXTs go ([`Outbox`]).
//!
//! A leaf of `protocol/`: it imports no other protocol module, so every handler can use it.

use crate::autopilot::Text;
use mavedge::TrafficCounters;
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity, STATUSTEXT_DATA};

/// A message for the links: `link` None = every link (STATUSTEXT, HEARTBEAT, PARAM_VALUE after a change),
/// Some(i) = the link a request came in on, or its streams.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub link: Option<usize>,
    pub msg: MavMessage,
}

/// Who sent a message: the link it came in on and the MAVLink system and component ids of its header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sender {
    pub link: usize,
    pub system_id: u32,
    pub component_id: u8,
}

impl Sender {
    pub fn new(link: usize, header: &MavHeader) -> Self {
        Sender {
            link,
            system_id: header.system_id,
            component_id: header.component_id,
        }
    }

    /// The sender as a (system, component) pair of MAVLink target fields.
    pub fn target(&self) -> (u8, u8) {
        (self.system_id as u8, self.component_id)
    }
}

/// This vehicle's ids, as the target fields of what it receives name it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Addressee {
    /// SYSID_THISMAV.
    pub system_id: u32,
    /// The autopilot's component id.
    pub component_id: u8,
}

impl Addressee {
    /// Whether `target_system`/`target_component` address this vehicle (0 = broadcast).
    pub fn accepts(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system as u32 == self.system_id)
            && (target_component == 0 || target_component == self.component_id)
    }

    /// [`Addressee::accepts`], counting a message for another vehicle as `wrong_target`.
    pub fn check(
        &self,
        target_system: u8,
        target_component: u8,
        counters: &mut TrafficCounters,
    ) -> bool {
        let ok = self.accepts(target_system, target_component);
        if !ok {
            counters.wrong_target += 1;
            tracing::debug!(
                target_system,
                target_component,
                "message for another vehicle"
            );
        }
        ok
    }

    /// Whether `from` is this vehicle itself (its own traffic reflected back, e.g. a broadcast).
    pub fn is(&self, from: &Sender) -> bool {
        from.system_id == self.system_id && from.component_id == self.component_id
    }
}

/// STATUSTEXT of a [`Text`].
// `..Default::default()` stands for the MAVLink 2 extension fields where this mavlink build has them.
#[allow(clippy::needless_update)]
pub fn statustext(t: &Text) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity: t.severity,
        text: t.text.as_str().into(),
        ..Default::default()
    })
}

/// Everything the vehicle has to send since the server last emptied it, in order, and the STATUSTEXTs
/// queued by the autopilot (which writes [`Text`]s) until they are flushed into it.
#[derive(Debug, Default)]
pub struct Outbox {
    queued: Vec<Outgoing>,
    texts: Vec<Text>,
}

impl Outbox {
    /// A message for the link `link` only (a reply, a stream).
    pub fn reply(&mut self, link: usize, msg: MavMessage) {
        self.queued.push(Outgoing {
            link: Some(link),
            msg,
        });
    }

    /// A message for every link.
    pub fn broadcast(&mut self, msg: MavMessage) {
        self.queued.push(Outgoing { link: None, msg });
    }

    /// The pending STATUSTEXTs, for the autopilot's calls that say something.
    pub fn texts(&mut self) -> &mut Vec<Text> {
        &mut self.texts
    }

    /// Queues a STATUSTEXT for every link (sent at the next [`Outbox::flush_texts`]).
    pub fn say(&mut self, severity: MavSeverity, text: impl Into<String>) {
        self.texts.push(Text::new(severity, text));
    }

    /// A STATUSTEXT for the link `link` only (ArduPilot's `link->send_text`), logged as every text is.
    pub fn say_on(&mut self, link: usize, severity: MavSeverity, text: impl Into<String>) {
        let t = Text::new(severity, text);
        tracing::info!(link, severity = ?t.severity, text = %t.text, "STATUSTEXT");
        self.reply(link, statustext(&t));
    }

    /// The pending STATUSTEXTs, logged and queued for every link.
    pub fn flush_texts(&mut self) {
        for t in self.texts.drain(..) {
            tracing::info!(severity = ?t.severity, text = %t.text, "STATUSTEXT");
            self.queued.push(Outgoing {
                link: None,
                msg: statustext(&t),
            });
        }
    }

    /// Everything queued since the last call, in order.
    pub fn drain(&mut self) -> std::vec::Drain<'_, Outgoing> {
        self.queued.drain(..)
    }

    /// Messages queued and STATUSTEXTs pending (both bounded: drained every step).
    pub fn sizes(&self) -> (usize, usize) {
        (self.queued.len(), self.texts.len())
    }

    /// Drops the pending STATUSTEXTs (tests that set the vehicle up without its chatter).
    pub fn discard_texts(&mut self) {
        self.texts.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn broadcast_target_and_own_traffic() {
        let us = Addressee {
            system_id: 1,
            component_id: 1,
        };
        let mut c = TrafficCounters::default();
        assert!(us.check(0, 0, &mut c) && us.check(1, 0, &mut c) && us.check(1, 1, &mut c));
        assert!(!us.check(2, 1, &mut c));
        assert!(!us.check(1, 190, &mut c));
        assert_eq!(c.wrong_target, 2);
        let own = Sender {
            link: 0,
            system_id: 1,
            component_id: 1,
        };
        assert!(us.is(&own));
        assert!(!us.is(&Sender {
            system_id: 255,
            ..own
        }));
    }

    #[test]
    fn texts_wait_for_the_flush_and_keep_their_order() {
        let mut out = Outbox::default();
        out.say(MavSeverity::MAV_SEVERITY_INFO, "one");
        out.reply(0, MavMessage::HEARTBEAT(Default::default()));
        assert_eq!(out.sizes(), (1, 1));
        out.say(MavSeverity::MAV_SEVERITY_WARNING, "two");
        out.flush_texts();
        let got: Vec<_> = out.drain().collect();
        assert_eq!(got.len(), 3);
        assert!(matches!(got[0].msg, MavMessage::HEARTBEAT(_)) && got[0].link == Some(0));
        let texts: Vec<_> = got[1..]
            .iter()
            .map(|o| match &o.msg {
                MavMessage::STATUSTEXT(t) => (o.link, t.text.to_str().unwrap().to_string()),
                m => panic!("{m:?}"),
            })
            .collect();
        assert_eq!(texts, [(None, "one".into()), (None, "two".into())]);
        assert_eq!(out.sizes(), (0, 0));
    }
}
