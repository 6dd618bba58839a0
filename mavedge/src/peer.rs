//! Which sender an endpoint listens to.
//!
//! What the field does for a listening UDP port:
//! - ArduPilot (AP_HAL_Linux `UDPDevice::read`, the `udpin` of a companion or BlueOS-side
//!   ArduSub) `connect()`s its socket to the source of the first datagram it receives, so
//!   the kernel drops everything from other senders from then on; there is no timeout and
//!   no re-lock short of a restart.
//! - pymavlink's `udpin` (`mavudp.recv`) keeps no lock: older versions answer the latest
//!   sender, newer ones a set of clients; MAVProxy's `--master udpin:` inherits that.
//!
//! A vehicle is the side that must not be hijacked, so we follow ArduPilot: the first
//! accepted peer is kept for the endpoint's life and others are ignored, counted
//! (`foreign_peer`) and logged once per address. "Accepted" is stricter than ArduPilot's
//! first datagram: the datagram must decode to at least one valid frame, and with signing
//! required to a validly signed one, so that junk or an unsigned forgery cannot take the
//! lock. A `udpout` endpoint accepts datagrams only from the address it sends to, as a
//! `connect()`ed UDP socket does.

use crate::codec::Frame;
use crate::counters::TrafficCounters;
use crate::endpoint::{Endpoint, EndpointKind};
use std::collections::HashSet;
use std::net::SocketAddr;

/// Foreign senders logged by address; beyond this many, further ones are counted only,
/// so a spoofed flood from random addresses cannot grow the set.
pub const MAX_LOGGED_FOREIGN: usize = 256;

/// The peer of one endpoint.
#[derive(Debug, Clone)]
pub struct PeerLock {
    kind: EndpointKind,
    peer: Option<SocketAddr>,
    logged: HashSet<SocketAddr>,
}

impl PeerLock {
    /// udpout: locked on the destination from the start; udpin: unlocked.
    pub fn new(endpoint: &Endpoint) -> Self {
        PeerLock {
            kind: endpoint.kind,
            peer: match endpoint.kind {
                EndpointKind::UdpOut => Some(endpoint.addr),
                EndpointKind::UdpIn => None,
            },
            logged: HashSet::new(),
        }
    }

    /// Where to send: the destination (udpout) or the locked peer (udpin; `None` before it).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer
    }

    pub fn is_locked(&self) -> bool {
        self.peer.is_some()
    }

    /// Whether a datagram from `from` is to be decoded at all. A foreign sender is counted
    /// and logged (once per address).
    pub fn admits(&mut self, from: SocketAddr, counters: &mut TrafficCounters) -> bool {
        match self.peer {
            None => true,
            Some(p) if p == from => true,
            Some(p) => {
                counters.foreign_peer += 1;
                if self.logged.len() < MAX_LOGGED_FOREIGN && self.logged.insert(from) {
                    tracing::warn!(
                        %from,
                        peer = %p,
                        endpoint = self.kind.as_str(),
                        "ignoring datagrams from a sender other than the peer"
                    );
                }
                false
            }
        }
    }

    /// After decoding an admitted datagram: an unlocked udpin endpoint locks on its sender
    /// if it carried a valid frame (a signed one when `signing_required`). Returns true when
    /// this datagram took the lock.
    pub fn confirm(&mut self, from: SocketAddr, frames: &[Frame], signing_required: bool) -> bool {
        if self.peer.is_some() {
            return false;
        }
        let valid = frames.iter().any(|f| f.signed || !signing_required);
        if valid {
            self.peer = Some(from);
            tracing::info!(peer = %from, "udpin peer locked");
        }
        valid
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};
    use mavlink::{MavHeader, MavlinkVersion};

    fn frame(signed: bool) -> Frame {
        Frame {
            header: MavHeader::default(),
            msg: MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            version: MavlinkVersion::V2,
            signed,
            raw: Vec::new(),
        }
    }

    fn a(s: &str) -> SocketAddr {
        s.parse().unwrap()
    }

    #[test]
    fn udpin_keeps_the_first_valid_sender() {
        let mut lock = PeerLock::new(&"udpin:0.0.0.0:14550".parse().unwrap());
        let mut c = TrafficCounters::default();
        assert_eq!(lock.peer(), None);
        // Junk from anyone is decoded (admitted) but does not lock.
        assert!(lock.admits(a("10.0.0.9:1"), &mut c));
        assert!(!lock.confirm(a("10.0.0.9:1"), &[], false));
        assert!(lock.admits(a("10.0.0.2:14551"), &mut c));
        assert!(lock.confirm(a("10.0.0.2:14551"), &[frame(false)], false));
        assert_eq!(lock.peer(), Some(a("10.0.0.2:14551")));
        // A second sender, even with valid frames, is ignored and counted; logged once.
        for _ in 0..3 {
            assert!(!lock.admits(a("10.0.0.9:1"), &mut c));
        }
        assert!(!lock.confirm(a("10.0.0.9:1"), &[frame(true)], false));
        assert_eq!(c.foreign_peer, 3);
        assert_eq!(lock.logged.len(), 1);
        // The same address on another port is another sender.
        assert!(!lock.admits(a("10.0.0.2:14552"), &mut c));
        assert!(lock.admits(a("10.0.0.2:14551"), &mut c));
    }

    #[test]
    fn with_signing_required_only_a_signed_frame_locks() {
        let mut lock = PeerLock::new(&"udpin:0.0.0.0:14550".parse().unwrap());
        assert!(!lock.confirm(a("10.0.0.9:1"), &[frame(false)], true));
        assert!(!lock.is_locked());
        assert!(lock.confirm(a("10.0.0.2:1"), &[frame(false), frame(true)], true));
        assert_eq!(lock.peer(), Some(a("10.0.0.2:1")));
    }

    #[test]
    fn udpout_accepts_only_its_destination_and_logging_is_bounded() {
        let mut lock = PeerLock::new(&"udpout:127.0.0.1:14550".parse().unwrap());
        let mut c = TrafficCounters::default();
        assert_eq!(lock.peer(), Some(a("127.0.0.1:14550")));
        assert!(lock.admits(a("127.0.0.1:14550"), &mut c));
        for port in 1..=1000u16 {
            assert!(!lock.admits(SocketAddr::new([127, 0, 0, 2].into(), port), &mut c));
        }
        assert_eq!(c.foreign_peer, 1000);
        assert_eq!(lock.logged.len(), MAX_LOGGED_FOREIGN);
    }
}
