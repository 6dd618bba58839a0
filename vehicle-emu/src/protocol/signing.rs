//! SETUP_SIGNING, as ArduPilot's `GCS_Signing.cpp` takes it: refused while armed ("ERROR: Won't setup
//! signing when armed"); otherwise the key (or an all-zero key and timestamp: signing off) is handed to the
//! server, which installs it on every link at once. With a key active only a validly signed SETUP_SIGNING
//! gets this far: the links drop the rest.

use crate::protocol::outbox::{Addressee, Outbox, Sender};
use mavedge::{SigningKey, TrafficCounters};
use mavlink::dialects::ardupilotmega::{MavMessage, MavSeverity};

/// A SETUP_SIGNING the vehicle accepted, for the server to install on every link.
#[derive(Debug, Clone, PartialEq)]
pub struct SigningSetup {
    pub key: SigningKey,
    pub initial_timestamp: u64,
    /// The link it came in on.
    pub link: usize,
}

impl SigningSetup {
    /// All-zero key and timestamp: signing off (ArduPilot's `load_signing_key`).
    pub fn disables(&self) -> bool {
        self.key.is_zero() && self.initial_timestamp == 0
    }
}

/// The SETUP_SIGNING accepted and not yet taken by the server.
#[derive(Debug, Clone, Default)]
pub struct SetupSigning {
    accepted: Option<SigningSetup>,
}

impl SetupSigning {
    /// SETUP_SIGNING addressed to `us`; any other message is left alone.
    pub fn handle(
        &mut self,
        from: Sender,
        msg: &MavMessage,
        armed: bool,
        us: Addressee,
        out: &mut Outbox,
        counters: &mut TrafficCounters,
    ) {
        let MavMessage::SETUP_SIGNING(m) = msg else {
            return;
        };
        if !us.check(m.target_system, m.target_component, counters) {
            return;
        }
        if armed {
            tracing::warn!(link = from.link, "SETUP_SIGNING refused: armed");
            out.say(
                MavSeverity::MAV_SEVERITY_ERROR,
                "ERROR: Won't setup signing when armed",
            );
        } else {
            self.accepted = Some(SigningSetup {
                key: SigningKey(m.secret_key),
                initial_timestamp: m.initial_timestamp,
                link: from.link,
            });
        }
    }

    /// The SETUP_SIGNING accepted since the last call.
    pub fn take(&mut self) -> Option<SigningSetup> {
        self.accepted.take()
    }
}
