//! Per-datagram decoding and MAVLink 2 encoding, with signing.
//!
//! Every datagram is decoded on its own (a fresh reader over its bytes), so a datagram that
//! ends in a partial frame can never hold back the next one — the stall a stream parser
//! shows over UDP. MAVLink 1 and 2 frames are read; junk between frames is skipped; frames
//! are CRC-checked against the ardupilotmega dialect.

use crate::counters::TrafficCounters;
use crate::signing::{Signing, Verdict};
use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MAVLinkMessageRaw, MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// The incompatibility flags MAVLink 2 defines: only "signed". rust-mavlink also reads a
/// 32-bit system id flag of its own; a frame carrying it is not MAVLink and is refused
/// (its system id would not fit a u8 and could alias SYSID_MYGCS when truncated).
const DEFINED_IFLAGS: u8 = 0x01;

/// One decoded frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub header: MavHeader,
    pub msg: MavMessage,
    pub version: MavlinkVersion,
    /// The frame carried a signature (checked valid when a [`Signing`] was given).
    pub signed: bool,
    /// The frame's bytes as received (signature included): what a .tlog records.
    pub raw: Vec<u8>,
}

/// Message id of a frame starting at `b[0]`, if the header is complete.
fn frame_msgid(b: &[u8]) -> Option<u32> {
    match *b.first()? {
        STX_V2 if b.len() >= 10 => Some(u32::from_le_bytes([b[7], b[8], b[9], 0])),
        STX_V1 if b.len() >= 6 => Some(b[5] as u32),
        _ => None,
    }
}

/// Decodes every frame of one datagram, counting what is bad.
///
/// With `signing` given: bad and replayed signatures are dropped and counted; unsigned
/// frames (MAVLink 1 included) are dropped and counted when signing is required, except
/// the message ids of [`crate::signing::ACCEPT_UNSIGNED`]. Without it, signatures are not
/// checked and signed frames are accepted as they are.
pub fn decode_datagram(
    buf: &[u8],
    counters: &mut TrafficCounters,
    mut signing: Option<&mut Signing>,
) -> Vec<Frame> {
    counters.datagrams_in += 1;
    let mut out = Vec::new();
    let mut reader = mavlink::MavlinkReader::new(buf);
    let mut refused = 0u64;
    // Each read consumes at least one byte, so this bounds the loop.
    for _ in 0..=buf.len() {
        let raw = match reader.read_any_raw_message::<MavMessage>() {
            Ok(raw) => raw,
            Err(MessageReadError::Io(_)) => break,
            Err(MessageReadError::Parse(e)) => {
                counters.parse_errors += 1;
                refused += 1;
                tracing::debug!(error = %e, "undecodable MAVLink frame");
                continue;
            }
        };
        let bytes = match &raw {
            MAVLinkMessageRaw::V1(r) => r.raw_bytes(),
            MAVLinkMessageRaw::V2(r) => r.raw_bytes(),
        };
        let (version, header, msgid, payload, signed) = match &raw {
            MAVLinkMessageRaw::V1(r) => (
                MavlinkVersion::V1,
                MavHeader {
                    system_id: r.system_id() as u32,
                    component_id: r.component_id(),
                    sequence: r.sequence(),
                },
                r.message_id() as u32,
                r.payload(),
                false,
            ),
            MAVLinkMessageRaw::V2(r) => {
                if r.incompatibility_flags() & !DEFINED_IFLAGS != 0 {
                    counters.parse_errors += 1;
                    refused += 1;
                    tracing::debug!(
                        flags = r.incompatibility_flags(),
                        "MAVLink 2 frame with undefined incompatibility flags"
                    );
                    continue;
                }
                (
                    MavlinkVersion::V2,
                    MavHeader {
                        system_id: r.system_id(),
                        component_id: r.component_id(),
                        sequence: r.sequence(),
                    },
                    r.message_id(),
                    r.payload(),
                    r.incompatibility_flags() & DEFINED_IFLAGS != 0,
                )
            }
        };
        if let Some(s) = signing.as_deref_mut() {
            let verdict = match &raw {
                MAVLinkMessageRaw::V1(_) => Verdict::Unsigned,
                MAVLinkMessageRaw::V2(r) => s.check(r),
            };
            let refuse = match verdict {
                Verdict::Valid => false,
                Verdict::Unsigned if s.accepts_unsigned(msgid) => false,
                Verdict::Unsigned => {
                    counters.unsigned_rejected += 1;
                    true
                }
                Verdict::BadSignature | Verdict::TooManyStreams => {
                    counters.bad_signature += 1;
                    true
                }
                Verdict::Replayed => {
                    counters.replayed += 1;
                    true
                }
            };
            if refuse {
                refused += 1;
                tracing::debug!(
                    ?verdict,
                    msgid,
                    sysid = header.system_id,
                    "frame refused by signing"
                );
                continue;
            }
        }
        match MavMessage::parse(version, msgid, payload) {
            Ok(msg) => out.push(Frame {
                header,
                msg,
                version,
                signed,
                raw: bytes.to_vec(),
            }),
            Err(e) => {
                counters.parse_errors += 1;
                refused += 1;
                tracing::debug!(error = %e, msgid, "undecodable MAVLink payload");
            }
        }
    }
    counters.messages_in += out.len() as u64;
    if out.is_empty() && refused == 0 {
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

/// Appends one MAVLink 2 frame to `out`, signed when `signing` is given.
pub fn encode(
    header: MavHeader,
    msg: &MavMessage,
    signing: Option<&mut Signing>,
    out: &mut Vec<u8>,
) {
    let mut raw = MAVLinkV2MessageRaw::new();
    match signing {
        Some(s) => {
            raw.serialize_message_for_signing(header, msg);
            s.sign(&mut raw);
        }
        None => raw.serialize_message(header, msg),
    }
    out.extend_from_slice(raw.raw_bytes());
}

/// Appends one MAVLink 1 frame (tests of v1 input; messages with ids above 255 have no
/// MAVLink 1 form and are skipped).
pub fn encode_v1(header: MavHeader, msg: &MavMessage, out: &mut Vec<u8>) {
    if msg.message_id() > 255 {
        return;
    }
    // Writing to a Vec cannot fail.
    let _ = mavlink::write_versioned_msg(out, MavlinkVersion::V1, header, msg);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::signing::SigningKey;
    use mavlink::dialects::ardupilotmega::{
        COMMAND_LONG_DATA, HEARTBEAT_DATA, MANUAL_CONTROL_DATA, MavCmd, RADIO_STATUS_DATA,
    };

    fn hdr(sysid: u32) -> MavHeader {
        MavHeader {
            system_id: sysid,
            component_id: 190,
            sequence: 0,
        }
    }

    fn manual() -> MavMessage {
        MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
            x: 500,
            z: 500,
            target: 1,
            ..Default::default()
        })
    }

    #[test]
    fn decodes_each_datagram_alone_and_counts_garbage() {
        let mut c = TrafficCounters::default();
        // A datagram ending in a plausible header must not swallow the next datagram.
        assert!(decode_datagram(&[0xFD, 0xFF, 0x00], &mut c, None).is_empty());
        let mut buf = Vec::new();
        encode(hdr(255), &manual(), None, &mut buf);
        let got = decode_datagram(&buf, &mut c, None);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].header.system_id, 255);
        assert_eq!(got[0].msg, manual());
        assert_eq!(got[0].version, MavlinkVersion::V2);
        assert!(!got[0].signed);
        assert_eq!(c.garbage_datagrams, 1);
        // Two frames in one datagram with junk between them.
        let mut two = vec![0x00, 0x13, 0x37];
        encode(hdr(255), &manual(), None, &mut two);
        two.extend_from_slice(&[0xAA; 7]);
        encode(
            hdr(255),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
            None,
            &mut two,
        );
        assert_eq!(decode_datagram(&two, &mut c, None).len(), 2);
        // Corrupted CRC: garbage.
        let mut bad = buf.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        assert!(decode_datagram(&bad, &mut c, None).is_empty());
        assert_eq!(c.garbage_datagrams, 2);
        // A well-formed header with a message id no dialect knows.
        let mut unknown = buf.clone();
        unknown[7] = 0x99;
        unknown[8] = 0x99;
        assert!(decode_datagram(&unknown, &mut c, None).is_empty());
        assert_eq!(c.unknown_msgid, 1);
        assert_eq!(c.datagrams_in, 5);
        assert_eq!(c.messages_in, 3);
    }

    #[test]
    fn accepts_mavlink1() {
        let mut buf = Vec::new();
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        encode_v1(hdr(255), &hb, &mut buf);
        assert_eq!(buf[0], STX_V1);
        let mut c = TrafficCounters::default();
        let got = decode_datagram(&buf, &mut c, None);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].msg, hb);
        assert_eq!(got[0].version, MavlinkVersion::V1);
    }

    #[test]
    fn refuses_the_32_bit_system_id_flag() {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message(hdr(255 + 256), &manual());
        assert_ne!(raw.incompatibility_flags() & 0x02, 0);
        let mut c = TrafficCounters::default();
        assert!(decode_datagram(raw.raw_bytes(), &mut c, None).is_empty());
        assert_eq!(c.parse_errors, 1);
    }

    #[test]
    fn signed_round_trip_and_refusals() {
        let key = SigningKey::from_passphrase("reef");
        let mut tx = Signing::new(key.clone(), 0, true);
        let mut rx = Signing::new(key.clone(), 0, true);
        let mut c = TrafficCounters::default();
        let arm = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            target_system: 1,
            target_component: 1,
            ..Default::default()
        });
        let mut signed = Vec::new();
        encode(hdr(255), &arm, Some(&mut tx), &mut signed);
        assert_eq!(signed[2] & 1, 1, "signed flag");
        let got = decode_datagram(&signed, &mut c, Some(&mut rx));
        assert_eq!(got.len(), 1);
        assert!(got[0].signed);
        assert_eq!(got[0].msg, arm);
        // Replayed, unsigned, wrong key, MAVLink 1: all refused and counted by kind.
        assert!(decode_datagram(&signed, &mut c, Some(&mut rx)).is_empty());
        let mut unsigned = Vec::new();
        encode(hdr(255), &arm, None, &mut unsigned);
        assert!(decode_datagram(&unsigned, &mut c, Some(&mut rx)).is_empty());
        let mut wrong = Vec::new();
        let mut evil = Signing::new(SigningKey::from_passphrase("guess"), 0, true);
        encode(hdr(255), &arm, Some(&mut evil), &mut wrong);
        assert!(decode_datagram(&wrong, &mut c, Some(&mut rx)).is_empty());
        let mut v1 = Vec::new();
        encode_v1(hdr(255), &manual(), &mut v1);
        assert!(decode_datagram(&v1, &mut c, Some(&mut rx)).is_empty());
        assert_eq!(
            (c.replayed, c.unsigned_rejected, c.bad_signature),
            (1, 2, 1)
        );
        assert_eq!(c.garbage_datagrams, 0, "refused frames are not garbage");
        // RADIO_STATUS passes unsigned, as in ArduPilot.
        let mut radio = Vec::new();
        encode(
            hdr(51),
            &MavMessage::RADIO_STATUS(RADIO_STATUS_DATA::default()),
            None,
            &mut radio,
        );
        assert_eq!(decode_datagram(&radio, &mut c, Some(&mut rx)).len(), 1);
        // Not required: unsigned passes, a bad signature still does not.
        let mut lax = Signing::new(key, 0, false);
        assert_eq!(decode_datagram(&unsigned, &mut c, Some(&mut lax)).len(), 1);
        assert!(decode_datagram(&wrong, &mut c, Some(&mut lax)).is_empty());
        // No signing given: signatures are not looked at.
        assert_eq!(decode_datagram(&wrong, &mut c, None).len(), 1);
    }

    #[test]
    fn a_refused_frame_does_not_hide_a_valid_one_in_the_same_datagram() {
        let key = SigningKey([1; 32]);
        let mut tx = Signing::new(key.clone(), 0, true);
        let mut rx = Signing::new(key, 0, true);
        let mut buf = Vec::new();
        encode(hdr(255), &manual(), None, &mut buf);
        encode(hdr(255), &manual(), Some(&mut tx), &mut buf);
        let mut c = TrafficCounters::default();
        let got = decode_datagram(&buf, &mut c, Some(&mut rx));
        assert_eq!(got.len(), 1);
        assert!(got[0].signed);
        assert_eq!(c.unsigned_rejected, 1);
    }
}
