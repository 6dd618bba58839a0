//! Property tests of `decode_datagram` on hostile input, and the replay of the regression
//! corpus in `fuzz-corpus/`.
//!
//! The ordinary run takes proptest's default case count (256, or `PROPTEST_CASES`). The
//! long run, a million cases in release:
//!
//! ```text
//! PROPTEST_CASES=1000000 cargo test --release -p mavedge --test fuzz_decode -- --ignored
//! ```
//!
//! Properties: no panic; a valid frame in the next datagram is always decoded (no stall);
//! the output is bounded by the input (at most one frame per 8 bytes read, the smallest
//! MAVLink 1 frame); every datagram is counted once; with signing, nothing unsigned or
//! wrongly signed gets through and the stream table stays bounded.

// `..Default::default()` stands for the MAVLink 2 extension fields some builds add.
#![allow(clippy::needless_update)]
use mavedge::signing::MAX_STREAMS;
use mavedge::{Signing, SigningKey, TrafficCounters, decode_datagram, encode, encode_v1};
use mavlink::dialects::ardupilotmega::*;
use mavlink::{MavHeader, Message};
use proptest::prelude::*;
use std::path::PathBuf;

fn key() -> SigningKey {
    SigningKey::from_passphrase("fuzz")
}

/// A valid message of a kind the emulator handles, with arbitrary field values.
fn message() -> impl Strategy<Value = MavMessage> {
    prop_oneof![
        (
            any::<i16>(),
            any::<i16>(),
            any::<i16>(),
            any::<i16>(),
            any::<u16>(),
            any::<u8>()
        )
            .prop_map(|(x, y, z, r, buttons, target)| MavMessage::MANUAL_CONTROL(
                MANUAL_CONTROL_DATA {
                    x,
                    y,
                    z,
                    r,
                    buttons,
                    target,
                    ..Default::default()
                }
            )),
        (any::<u16>(), any::<[f32; 7]>(), any::<u8>(), any::<u8>()).prop_map(|(c, p, ts, tc)| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: known_cmd(c),
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                target_system: ts,
                target_component: tc,
                confirmation: 0,
            })
        }),
        Just(MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
        (any::<[u16; 8]>(), any::<u8>()).prop_map(|(c, t)| MavMessage::RC_CHANNELS_OVERRIDE(
            RC_CHANNELS_OVERRIDE_DATA {
                chan1_raw: c[0],
                chan2_raw: c[1],
                chan3_raw: c[2],
                chan4_raw: c[3],
                chan5_raw: c[4],
                chan6_raw: c[5],
                chan7_raw: c[6],
                chan8_raw: c[7],
                target_system: t,
                target_component: 1,
                ..Default::default()
            }
        )),
        (any::<i16>(), "[A-Z_]{0,16}").prop_map(|(i, name)| MavMessage::PARAM_REQUEST_READ(
            PARAM_REQUEST_READ_DATA {
                param_index: i,
                target_system: 1,
                target_component: 1,
                param_id: name.as_str().into(),
            }
        )),
        (any::<u16>(), any::<u8>()).prop_map(|(count, t)| MavMessage::MISSION_COUNT(
            MISSION_COUNT_DATA {
                count,
                target_system: t,
                target_component: 1,
                ..Default::default()
            }
        )),
    ]
}

/// A command id from the dialect's enum (unknown ids do not deserialize, so they go in as
/// raw bytes in the mutation cases instead).
#[allow(deprecated)]
fn known_cmd(c: u16) -> MavCmd {
    use mavlink::dialects::ardupilotmega::MavCmd as C;
    const KNOWN: [MavCmd; 8] = [
        C::MAV_CMD_COMPONENT_ARM_DISARM,
        C::MAV_CMD_DO_SET_MODE,
        C::MAV_CMD_SET_MESSAGE_INTERVAL,
        C::MAV_CMD_GET_MESSAGE_INTERVAL,
        C::MAV_CMD_REQUEST_MESSAGE,
        C::MAV_CMD_NAV_WAYPOINT,
        C::MAV_CMD_DO_REPOSITION,
        C::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
    ];
    KNOWN[c as usize % KNOWN.len()]
}

/// How one frame of a datagram is made.
#[derive(Debug, Clone)]
enum Make {
    V2,
    V1,
    Signed,
    WrongKey,
    Truncate(usize),
    Flip(usize, u8),
    BadLen(u8),
    Junk(Vec<u8>),
}

fn make() -> impl Strategy<Value = Make> {
    prop_oneof![
        3 => Just(Make::V2),
        1 => Just(Make::V1),
        2 => Just(Make::Signed),
        1 => Just(Make::WrongKey),
        2 => any::<usize>().prop_map(Make::Truncate),
        3 => (any::<usize>(), 1u8..=255).prop_map(|(i, x)| Make::Flip(i, x)),
        1 => any::<u8>().prop_map(Make::BadLen),
        2 => proptest::collection::vec(any::<u8>(), 0..300).prop_map(Make::Junk),
    ]
}

fn header() -> impl Strategy<Value = MavHeader> {
    (
        prop_oneof![Just(255u32), any::<u8>().prop_map(u32::from)],
        any::<u8>(),
        any::<u8>(),
    )
        .prop_map(|(system_id, component_id, sequence)| MavHeader {
            system_id,
            component_id,
            sequence,
        })
}

fn build(
    m: &Make,
    h: MavHeader,
    msg: &MavMessage,
    tx: &mut Signing,
    evil: &mut Signing,
) -> Vec<u8> {
    let mut b = Vec::new();
    match m {
        Make::V2 => encode(h, msg, None, &mut b),
        Make::V1 => encode_v1(h, msg, &mut b),
        Make::Signed => encode(h, msg, Some(tx), &mut b),
        Make::WrongKey => encode(h, msg, Some(evil), &mut b),
        Make::Truncate(n) => {
            encode(h, msg, Some(tx), &mut b);
            let n = n % b.len().max(1);
            b.truncate(n);
        }
        Make::Flip(i, x) => {
            encode(h, msg, None, &mut b);
            let i = i % b.len();
            b[i] ^= x;
        }
        Make::BadLen(len) => {
            encode(h, msg, None, &mut b);
            b[1] = *len;
        }
        Make::Junk(j) => b.extend_from_slice(j),
    }
    b
}

/// A valid, signed MANUAL_CONTROL (the frame that must always get through).
fn canary(tx: &mut Signing, seq: u8) -> (Vec<u8>, MavMessage) {
    let msg = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 123,
        z: 456,
        target: 1,
        ..Default::default()
    });
    let mut b = Vec::new();
    let h = MavHeader {
        system_id: 255,
        component_id: 190,
        sequence: seq,
    };
    encode(h, &msg, Some(tx), &mut b);
    (b, msg)
}

type Datagram = Vec<(Make, MavHeader, MavMessage)>;

fn datagrams() -> impl Strategy<Value = Vec<Datagram>> {
    proptest::collection::vec(
        proptest::collection::vec((make(), header(), message()), 1..6),
        1..6,
    )
}

fn check_case(dgrams: &[Datagram], require: bool) {
    let mut tx = Signing::new(key(), 1, true);
    let mut evil = Signing::new(SigningKey::from_passphrase("not the key"), 1, true);
    let mut rx = Signing::new(key(), 0, require);
    let mut c = TrafficCounters::default();
    let mut replay: Option<Vec<u8>> = None;
    for (k, frames) in dgrams.iter().enumerate() {
        let mut buf = Vec::new();
        for (m, h, msg) in frames {
            buf.extend(build(m, *h, msg, &mut tx, &mut evil));
        }
        if k == 1
            && let Some(r) = &replay
        {
            buf.extend_from_slice(r);
        }
        let before = c;
        let got = decode_datagram(&buf, &mut c, Some(&mut rx));
        assert_eq!(c.datagrams_in, before.datagrams_in + 1);
        assert!(
            got.len() <= buf.len() / 8,
            "{} frames from {} bytes",
            got.len(),
            buf.len()
        );
        if require {
            assert!(
                got.iter()
                    .all(|f| f.signed || f.msg.message_id() == 109 || f.msg.message_id() == 166)
            );
        }
        // Whatever came before, a valid frame in the next datagram is decoded.
        let (cb, cmsg) = canary(&mut tx, k as u8);
        if replay.is_none() {
            replay = Some(cb.clone());
        }
        let got = decode_datagram(&cb, &mut c, Some(&mut rx));
        assert_eq!(got.len(), 1, "canary after {frames:?}: {c:?}");
        assert_eq!(got[0].msg, cmsg);
        // And without signing, the same bytes decode too.
        let mut c2 = TrafficCounters::default();
        let _ = decode_datagram(&buf, &mut c2, None);
        assert_eq!(decode_datagram(&cb, &mut c2, None).len(), 1);
    }
    assert!(rx.streams() <= MAX_STREAMS);
}

fn random_bytes_case(bytes: &[u8]) {
    let mut rx = Signing::new(key(), 0, true);
    let mut c = TrafficCounters::default();
    let got = decode_datagram(bytes, &mut c, Some(&mut rx));
    assert!(
        got.is_empty() || got.iter().all(|f| f.signed),
        "random bytes forged a signed frame"
    );
    let _ = decode_datagram(bytes, &mut c, None);
    let mut tx = Signing::new(key(), 1, true);
    let (cb, _) = canary(&mut tx, 0);
    assert_eq!(decode_datagram(&cb, &mut c, Some(&mut rx)).len(), 1);
}

proptest! {
    #[test]
    fn hostile_datagrams_never_panic_nor_stall(d in datagrams(), require in any::<bool>()) {
        check_case(&d, require);
    }

    #[test]
    fn random_bytes_never_panic(b in proptest::collection::vec(any::<u8>(), 0..1200)) {
        random_bytes_case(&b);
    }
}

proptest! {
    // The documented long run: PROPTEST_CASES=1000000, --release, --ignored.
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::default() })]
    #[test]
    #[ignore]
    fn long_run_hostile_datagrams(d in datagrams(), require in any::<bool>()) {
        check_case(&d, require);
    }

    #[test]
    #[ignore]
    fn long_run_random_bytes(b in proptest::collection::vec(any::<u8>(), 0..1200)) {
        random_bytes_case(&b);
    }
}

fn corpus_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("fuzz-corpus")
}

/// Every file of the corpus is one datagram: decoded with and without signing, no panic,
/// and the canary after it still decodes. The corpus must not be empty.
#[test]
fn regression_corpus_replays() {
    let mut files: Vec<_> = std::fs::read_dir(corpus_dir())
        .expect("mavedge/fuzz-corpus")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .collect();
    files.sort();
    assert!(files.len() >= 10, "corpus has {} files", files.len());
    let mut tx = Signing::new(key(), 1, true);
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        for require in [false, true] {
            let mut rx = Signing::new(key(), 0, require);
            let mut c = TrafficCounters::default();
            let _ = decode_datagram(&bytes, &mut c, Some(&mut rx));
            let _ = decode_datagram(&bytes, &mut c, None);
            let (cb, _) = canary(&mut tx, 0);
            assert_eq!(
                decode_datagram(&cb, &mut c, Some(&mut rx)).len(),
                1,
                "{}",
                f.display()
            );
        }
    }
}
