//! MAVLink over UDP: endpoint addresses, per-datagram decoding and encoding, and the
//! counters of bad traffic.
//!
//! Every datagram is decoded on its own (a fresh `MavlinkReader` over its bytes), so a
//! datagram that ends in a partial frame can never hold back the next one — the stall that
//! a stream parser over UDP shows (fact sheet A6). MAVLink 1 and 2 are accepted; the
//! emulator sends MAVLink 2.

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkVersion, Message};
use std::fmt;
use std::net::{SocketAddr, ToSocketAddrs};
use std::str::FromStr;

/// How an endpoint uses its UDP socket.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndpointKind {
    /// Bind an ephemeral port and send to a fixed address (ArduSub SITL / BlueOS style);
    /// whatever arrives on the port is received.
    UdpOut,
    /// Bind the address; reply to the sender of the most recent datagram. Nothing is sent
    /// before the first datagram arrives.
    UdpIn,
}

/// One endpoint, parsed from `udpout:HOST:PORT` or `udpin:ADDR:PORT`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Endpoint {
    pub kind: EndpointKind,
    pub addr: SocketAddr,
}

impl Endpoint {
    pub fn udpout(addr: SocketAddr) -> Self {
        Endpoint {
            kind: EndpointKind::UdpOut,
            addr,
        }
    }
    pub fn udpin(addr: SocketAddr) -> Self {
        Endpoint {
            kind: EndpointKind::UdpIn,
            addr,
        }
    }
}

/// A malformed endpoint string.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    #[error("endpoint {0:?}: expected udpout:HOST:PORT or udpin:ADDR:PORT")]
    Syntax(String),
    #[error("endpoint {0:?}: unsupported transport {1:?} (only udpout and udpin)")]
    Transport(String, String),
    #[error("endpoint {0:?}: cannot resolve address {1:?}: {2}")]
    Address(String, String, String),
}

impl FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let (transport, rest) = s
            .split_once(':')
            .ok_or_else(|| EndpointError::Syntax(s.to_string()))?;
        let kind = match transport {
            "udpout" => EndpointKind::UdpOut,
            "udpin" => EndpointKind::UdpIn,
            other => return Err(EndpointError::Transport(s.to_string(), other.to_string())),
        };
        if !rest.contains(':') {
            return Err(EndpointError::Syntax(s.to_string()));
        }
        let addr = rest
            .to_socket_addrs()
            .map_err(|e| EndpointError::Address(s.to_string(), rest.to_string(), e.to_string()))?
            .find(|a| a.is_ipv4())
            .or_else(|| rest.to_socket_addrs().ok().and_then(|mut it| it.next()))
            .ok_or_else(|| {
                EndpointError::Address(s.to_string(), rest.to_string(), "no address".into())
            })?;
        Ok(Endpoint { kind, addr })
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = match self.kind {
            EndpointKind::UdpOut => "udpout",
            EndpointKind::UdpIn => "udpin",
        };
        write!(f, "{t}:{}", self.addr)
    }
}

/// Counts of traffic in and out, bad traffic by kind. Never reset; logged at shutdown and
/// reported in the run summary.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize)]
pub struct TrafficCounters {
    pub datagrams_in: u64,
    pub messages_in: u64,
    pub messages_out: u64,
    /// Datagrams from which no valid frame could be decoded (bad CRC, random bytes).
    pub garbage_datagrams: u64,
    /// Frames with a message id outside the ardupilotmega dialect.
    pub unknown_msgid: u64,
    /// Frames with a valid CRC whose payload could not be decoded (e.g. bad enum value).
    pub parse_errors: u64,
    /// Messages for another system or component.
    pub wrong_target: u64,
    /// Pilot input from a system other than SYSID_MYGCS.
    pub wrong_sender: u64,
    /// Values outside their documented range (clamped or ignored).
    pub out_of_range: u64,
    /// Datagrams that could not be sent (socket full, no route).
    pub send_errors: u64,
}

impl TrafficCounters {
    /// Sum of all kinds of bad incoming traffic.
    pub fn bad_total(&self) -> u64 {
        self.garbage_datagrams
            + self.unknown_msgid
            + self.parse_errors
            + self.wrong_target
            + self.wrong_sender
            + self.out_of_range
    }

    pub fn add(&mut self, o: &TrafficCounters) {
        self.datagrams_in += o.datagrams_in;
        self.messages_in += o.messages_in;
        self.messages_out += o.messages_out;
        self.garbage_datagrams += o.garbage_datagrams;
        self.unknown_msgid += o.unknown_msgid;
        self.parse_errors += o.parse_errors;
        self.wrong_target += o.wrong_target;
        self.wrong_sender += o.wrong_sender;
        self.out_of_range += o.out_of_range;
        self.send_errors += o.send_errors;
    }
}

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;

/// Message id of a frame starting at `b[0]`, if the header is complete.
fn frame_msgid(b: &[u8]) -> Option<u32> {
    match *b.first()? {
        STX_V2 if b.len() >= 10 => Some(u32::from_le_bytes([b[7], b[8], b[9], 0])),
        STX_V1 if b.len() >= 6 => Some(b[5] as u32),
        _ => None,
    }
}

/// Decodes every MAVLink 1 or 2 frame in one datagram, counting what is bad. Trailing or
/// leading junk is skipped; a partial frame at the end is dropped with the datagram.
pub fn decode_datagram(buf: &[u8], counters: &mut TrafficCounters) -> Vec<(MavHeader, MavMessage)> {
    counters.datagrams_in += 1;
    let mut out = Vec::new();
    let mut reader = mavlink::MavlinkReader::new(buf);
    let mut parse_errors = 0;
    // Each iteration consumes at least one byte, so this bounds the loop.
    for _ in 0..=buf.len() {
        match reader.read_any_message::<MavMessage>() {
            Ok((h, m)) => out.push((h, m)),
            Err(MessageReadError::Parse(e)) => {
                parse_errors += 1;
                tracing::debug!(error = %e, "undecodable MAVLink payload");
            }
            Err(MessageReadError::Io(_)) => break,
        }
    }
    counters.parse_errors += parse_errors;
    counters.messages_in += out.len() as u64;
    if out.is_empty() && parse_errors == 0 && !buf.is_empty() {
        match frame_msgid(buf) {
            Some(id) if MavMessage::default_message_from_id(id).is_none() => {
                counters.unknown_msgid += 1;
                tracing::debug!(msgid = id, len = buf.len(), "unknown message id");
            }
            _ => {
                counters.garbage_datagrams += 1;
                tracing::debug!(len = buf.len(), "garbage datagram");
            }
        }
    }
    out
}

/// Appends one MAVLink 2 frame to `out`.
pub fn encode_v2(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    // Writing to a Vec cannot fail.
    let _ = mavlink::write_versioned_msg(out, MavlinkVersion::V2, header, msg);
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MANUAL_CONTROL_DATA};

    fn hdr(sysid: u32) -> MavHeader {
        MavHeader {
            system_id: sysid,
            component_id: 190,
            sequence: 0,
        }
    }

    #[test]
    fn parses_endpoints() {
        let e: Endpoint = "udpout:127.0.0.1:14550".parse().unwrap();
        assert_eq!(e, Endpoint::udpout("127.0.0.1:14550".parse().unwrap()));
        let e: Endpoint = "udpin:0.0.0.0:14551".parse().unwrap();
        assert_eq!(e.kind, EndpointKind::UdpIn);
        assert_eq!(e.to_string(), "udpin:0.0.0.0:14551");
        let e: Endpoint = "udpout:localhost:14550".parse().unwrap();
        assert!(e.addr.ip().is_loopback());
        assert!(matches!(
            "tcp:1.2.3.4:5".parse::<Endpoint>(),
            Err(EndpointError::Transport(..))
        ));
        assert!(matches!(
            "udpout:1.2.3.4".parse::<Endpoint>(),
            Err(EndpointError::Syntax(_))
        ));
        assert!(matches!(
            "udpin".parse::<Endpoint>(),
            Err(EndpointError::Syntax(_))
        ));
        assert!(matches!(
            "udpin:300.1.1.1:5".parse::<Endpoint>(),
            Err(EndpointError::Address(..))
        ));
    }

    #[test]
    fn decodes_each_datagram_alone_and_counts_garbage() {
        let mut c = TrafficCounters::default();
        // A datagram ending in a plausible header must not swallow the next datagram.
        assert!(decode_datagram(&[0xFD, 0xFF, 0x00], &mut c).is_empty());
        let mc = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x: 500,
            z: 500,
            target: 1,
            ..Default::default()
        });
        let mut buf = Vec::new();
        encode_v2(hdr(255), &mc, &mut buf);
        let got = decode_datagram(&buf, &mut c);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].0.system_id, 255);
        assert_eq!(got[0].1, mc);
        assert_eq!(c.garbage_datagrams, 1);
        // Two frames in one datagram with junk between them.
        let mut two = vec![0x00, 0x13, 0x37];
        encode_v2(hdr(255), &mc, &mut two);
        two.extend_from_slice(&[0xAA; 7]);
        encode_v2(
            hdr(255),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            &mut two,
        );
        assert_eq!(decode_datagram(&two, &mut c).len(), 2);
        // Corrupted CRC: garbage.
        let mut bad = buf.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        assert!(decode_datagram(&bad, &mut c).is_empty());
        assert_eq!(c.garbage_datagrams, 2);
        // A well-formed header with a message id no dialect knows.
        let mut unknown = buf.clone();
        unknown[7] = 0x99;
        unknown[8] = 0x99;
        assert!(decode_datagram(&unknown, &mut c).is_empty());
        assert_eq!(c.unknown_msgid, 1);
        assert_eq!(c.datagrams_in, 5);
        assert_eq!(c.messages_in, 3);
    }

    #[test]
    fn accepts_mavlink1() {
        let mut buf = Vec::new();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        mavlink::write_versioned_msg(&mut buf, MavlinkVersion::V1, hdr(255), &hb).unwrap();
        assert_eq!(buf[0], STX_V1);
        let mut c = TrafficCounters::default();
        let got = decode_datagram(&buf, &mut c);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].1, hb);
    }

    #[test]
    fn random_bytes_never_panic() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let mut c = TrafficCounters::default();
        for _ in 0..2000 {
            let n = rng.gen_range(0..300);
            let mut b: Vec<u8> = (0..n).map(|_| rng.r#gen()).collect();
            if n > 0 && rng.gen_bool(0.5) {
                b[0] = 0xFD;
            }
            let _ = decode_datagram(&b, &mut c);
        }
        assert_eq!(c.datagrams_in, 2000);
    }
}
