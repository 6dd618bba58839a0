//! Lockstep on simulated time: who the client is, whether a sample awaits its answer, and so whether
//! simulated time may advance ([`Lockstep::hold`]).
//!
//! Lockstep is the simulator's configuration, as in ArduPilot SITL, never a client's request: only an
//! emulator started with it (`--lockstep`, or embedded by the companion) has SIM_LOCKSTEP = 1 at boot and
//! lets a client write it; otherwise the parameter table locks it at 0 and a PARAM_SET is refused
//! (`protocol::params`). Offered, the sender of PARAM_SET SIM_LOCKSTEP = 1 becomes the client
//! ([`Lockstep::announced`]); each LOCAL_POSITION_NED sent to it opens a sample ([`Lockstep::sent`]) that
//! its next MANUAL_CONTROL or RC_CHANNELS_OVERRIDE closes ([`Lockstep::handle`]); PARAM_SET 0 ends it.
//! Waiting for the answer on the wall clock, resending a lost sample and giving up after a timeout are the
//! server's part.

use crate::autopilot::param_table::{P, ParamTable};
use crate::protocol::outbox::Sender;
use crate::protocol::streams::BOOT_MS;
use mavlink::dialects::ardupilotmega::MavMessage;

/// Why simulated time must not advance now (SIM_LOCKSTEP = 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Hold {
    /// A LOCAL_POSITION_NED went to the client and its setpoint has not arrived.
    Sample,
    /// Booted with lockstep on and no client has announced itself yet.
    Client,
}

/// Lockstep protocol state.
#[derive(Debug, Clone, Default)]
pub struct Lockstep {
    /// The sender of the PARAM_SET SIM_LOCKSTEP = 1 (link, system id, component id).
    client: Option<Sender>,
    sample_open: bool,
    /// The open sample, to send again if it seems lost (the client drops duplicates).
    sample: Option<MavMessage>,
    /// Samples the client answered, and announcements (the server watches it move).
    answers: u64,
}

/// Whether SIM_LOCKSTEP is on.
fn on(params: &ParamTable) -> bool {
    params.get(P::SimLockstep) >= 0.5
}

impl Lockstep {
    /// Whether simulated time must stop at `now_us` until the client answers.
    pub fn hold(&self, params: &ParamTable, now_us: u64) -> Option<Hold> {
        if !on(params) {
            return None;
        }
        match self.client {
            Some(_) if self.sample_open => Some(Hold::Sample),
            Some(_) => None,
            None if now_us >= BOOT_MS * 1000 => Some(Hold::Client),
            None => None,
        }
    }

    /// Whether lockstep is on with a client announced.
    pub fn has_client(&self, params: &ParamTable) -> bool {
        on(params) && self.client.is_some()
    }

    /// Whether `from` is the lockstep client.
    pub fn is_client(&self, params: &ParamTable, from: &Sender) -> bool {
        on(params) && self.client.as_ref() == Some(from)
    }

    /// Samples answered by the client plus announcements: it moves whenever the client shows it is there.
    pub fn answers(&self) -> u64 {
        self.answers
    }

    /// The open sample and the client's link, to send again (same time stamp: the client ignores a
    /// duplicate).
    pub fn open_sample(&self) -> Option<(usize, &MavMessage)> {
        match (&self.client, self.sample_open, &self.sample) {
            (Some(c), true, Some(m)) => Some((c.link, m)),
            _ => None,
        }
    }

    /// PARAM_SET SIM_LOCKSTEP stored `value`: 1 makes its sender the client (a new client starts with no
    /// open sample), 0 ends lockstep.
    pub fn announced(&mut self, from: Sender, value: f32, now_ms: u64) {
        if value >= 0.5 {
            tracing::info!(
                link = from.link,
                sysid = from.system_id,
                compid = from.component_id,
                now_ms,
                "lockstep client"
            );
            self.client = Some(from);
            self.answers += 1;
        } else {
            tracing::info!(now_ms, "lockstep off");
            self.client = None;
        }
        self.sample_open = false;
    }

    /// A message arrived: the client's MANUAL_CONTROL or RC_CHANNELS_OVERRIDE answers the open sample
    /// (whether or not the autopilot then accepts it as pilot input).
    pub fn handle(&mut self, from: Sender, msg: &MavMessage, params: &ParamTable) {
        let setpoint = matches!(
            msg,
            MavMessage::MANUAL_CONTROL(_) | MavMessage::RC_CHANNELS_OVERRIDE(_)
        );
        if setpoint && self.is_client(params, &from) {
            self.sample_open = false;
            self.answers += 1;
        }
    }

    /// A stream message is going out on `link`: a LOCAL_POSITION_NED to the client opens a sample.
    pub fn sent(&mut self, link: usize, msg: &MavMessage) {
        if matches!(msg, MavMessage::LOCAL_POSITION_NED(_))
            && self.client.is_some_and(|c| c.link == link)
        {
            self.sample_open = true;
            self.sample = Some(msg.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{LOCAL_POSITION_NED_DATA, MANUAL_CONTROL_DATA};

    const CLIENT: Sender = Sender {
        link: 1,
        system_id: 255,
        component_id: 190,
    };

    fn sample(t: u32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            ..Default::default()
        })
    }

    fn setpoint() -> MavMessage {
        MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA::default())
    }

    #[test]
    fn off_it_never_holds() {
        let params = ParamTable::new(2);
        let mut l = Lockstep::default();
        l.announced(CLIENT, 1.0, 0);
        l.sent(1, &sample(1000));
        assert_eq!(l.hold(&params, 2_000_000), None, "SIM_LOCKSTEP 0");
        assert!(!l.is_client(&params, &CLIENT) && !l.has_client(&params));
    }

    #[test]
    fn the_clients_setpoint_closes_the_sample_sent_on_its_link() {
        let mut params = ParamTable::new(2);
        params.set_internal(P::SimLockstep, 1.0);
        let mut l = Lockstep::default();
        assert_eq!(l.hold(&params, 999_000), None, "booting");
        assert_eq!(l.hold(&params, 1_000_000), Some(Hold::Client));
        l.announced(CLIENT, 1.0, 1000);
        assert_eq!(l.answers(), 1);
        assert_eq!(l.hold(&params, 1_000_000), None);
        // A sample on another link, or another message to the client, opens nothing.
        l.sent(0, &sample(1050));
        l.sent(1, &MavMessage::HEARTBEAT(Default::default()));
        assert_eq!(l.hold(&params, 1_050_000), None);
        l.sent(1, &sample(1100));
        assert_eq!(l.hold(&params, 1_100_000), Some(Hold::Sample));
        assert_eq!(l.open_sample(), Some((1, &sample(1100))));
        // Someone else's setpoint, and the client's other messages, do not answer it.
        let other = Sender {
            component_id: 191,
            ..CLIENT
        };
        l.handle(other, &setpoint(), &params);
        l.handle(CLIENT, &MavMessage::HEARTBEAT(Default::default()), &params);
        assert_eq!(l.hold(&params, 1_100_000), Some(Hold::Sample));
        l.handle(CLIENT, &setpoint(), &params);
        assert_eq!(l.hold(&params, 1_100_000), None);
        assert_eq!(l.answers(), 2);
        assert_eq!(l.open_sample(), None);
        // PARAM_SET 0: no client; set 1 again by another sender: that one is the client.
        l.sent(1, &sample(1150));
        l.announced(CLIENT, 0.0, 1150);
        assert_eq!(l.open_sample(), None);
        assert!(!l.has_client(&params));
        l.announced(other, 1.0, 1150);
        assert!(l.is_client(&params, &other) && !l.is_client(&params, &CLIENT));
    }
}
