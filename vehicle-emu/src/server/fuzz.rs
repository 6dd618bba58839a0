//! Property tests of the emulator's whole receive path on hostile input: size check, peer
//! lock, signing, decoding, lockstep deferral and `Sim::handle`, exactly as the server loop
//! runs them (`Inbox::receive`), with the sim stepped in between.
//!
//! Ordinary run: proptest's default case count. The documented long run (a million
//! cases, release):
//!
//! ```text
//! PROPTEST_CASES=1000000 cargo test --release -p vehicle-emu --lib fuzz_long -- --ignored
//! ```
//!
//! Properties: no panic; after any datagrams, from the peer or from strangers, a valid
//! request from the peer in the next datagram is answered (no stall); the sim's queues, the
//! lockstep deferral, the mission store and the signing streams stay within their bounds.

#![cfg(test)]
// SET_MODE and REQUEST_DATA_STREAM are deprecated in MAVLink; GCSs still send them.
#![allow(deprecated)]
// `..Default::default()` stands for the MAVLink 2 extension fields some builds add.
#![allow(clippy::needless_update)]

use super::*;
use crate::autopilot::param_table::P;
use mavedge::signing::MAX_STREAMS;
use mavedge::{Signing, SigningKey};
use mavlink::dialects::ardupilotmega::*;
use proptest::prelude::*;

const PEER: &str = "127.0.0.1:40001";
const STRANGER: &str = "127.0.0.1:40002";

/// The receive side of one udpin link, the sim behind it, and a GCS that holds the key.
struct Harness {
    _rt: tokio::runtime::Runtime,
    links: Vec<LinkSocket>,
    sim: Sim,
    deferred: VecDeque<(usize, MavHeader, MavMessage)>,
    warned: SigningWarnings,
    counters: TrafficCounters,
    /// The GCS's signing state (follows whatever key the link has).
    tx: Option<Signing>,
    seq: u8,
}

impl Harness {
    fn new(key: Option<SigningKey>) -> Harness {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let endpoint: Endpoint = "udpin:127.0.0.1:0".parse().unwrap();
        let transport = rt.block_on(UdpTransport::bind(&endpoint)).unwrap();
        let mut links = vec![LinkSocket {
            transport: Arc::new(transport),
            lock: PeerLock::new(&endpoint),
            sequence: 0,
            signing: None,
        }];
        if let Some(k) = &key {
            install_signing(&mut links, k, 0);
        }
        let mut sim = Sim::new(SimConfig::default(), VehicleParams::default());
        sim.run_until(3_000_000);
        sim.drain_outbox().for_each(drop);
        let mut h = Harness {
            _rt: rt,
            links,
            sim,
            deferred: VecDeque::new(),
            warned: SigningWarnings::default(),
            counters: TrafficCounters::default(),
            tx: None,
            seq: 0,
        };
        // The GCS speaks first and takes the lock.
        let hb = h.gcs_frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        h.receive(&hb, PEER.parse().unwrap());
        assert_eq!(h.links[0].lock.peer(), Some(PEER.parse().unwrap()));
        h
    }

    /// A frame from the GCS (sysid 255), signed with the link's current key if it has one.
    fn gcs_frame(&mut self, m: &MavMessage) -> Vec<u8> {
        let link_key = self.links[0]
            .signing
            .as_ref()
            .map(|s| (s.key().clone(), s.timestamp()));
        let tx = match link_key {
            None => None,
            Some((k, ts)) => {
                if self.tx.as_ref().is_none_or(|t| t.key() != &k) {
                    self.tx = Some(Signing::new(k, 7, true));
                }
                let tx = self.tx.as_mut().unwrap();
                // A GCS in step with the vehicle (it sent the initial timestamp itself).
                tx.advance_timestamp_to(ts);
                Some(tx)
            }
        };
        let mut b = Vec::new();
        let h = MavHeader {
            system_id: 255,
            component_id: 190,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        mavedge::encode(h, m, tx, &mut b);
        b
    }

    fn receive(&mut self, bytes: &[u8], from: SocketAddr) {
        let mut inbox = Inbox {
            sim: &mut self.sim,
            deferred: &mut self.deferred,
            locked: true,
            warned: &mut self.warned,
        };
        inbox.receive(&mut self.links, &mut self.counters, 0, bytes, from);
    }

    fn step(&mut self) -> Vec<MavMessage> {
        self.sim.step();
        self.sim.drain_outbox().map(|o| o.msg).collect()
    }

    /// The canary: a PARAM_REQUEST_READ from the peer at a fresh instant must be answered.
    fn assert_answers(&mut self, after: &str) {
        self.step();
        let peer = self.links[0].lock.peer().expect("locked");
        let thismav = self.sim.params.get(P::SysidThismav) as u8;
        let read = MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
            param_index: -1,
            target_system: thismav,
            target_component: 1,
            param_id: "FS_PILOT_TIMEOUT".into(),
        });
        let b = self.gcs_frame(&read);
        self.receive(&b, peer);
        let answered = self.sim.drain_outbox().any(|o| {
            matches!(&o.msg, MavMessage::PARAM_VALUE(v)
                if v.param_id.to_str().unwrap_or("") == "FS_PILOT_TIMEOUT")
        });
        assert!(answered, "no answer after {after}: {:?}", self.counters);
    }

    fn assert_bounded(&self) {
        let [outbox, texts, requested, items] = self.sim.state_sizes();
        assert!(
            outbox < 4096 && texts < 64,
            "outbox {outbox}, texts {texts}"
        );
        assert!(requested <= 512, "requested_at {requested}");
        assert!(items <= crate::protocol::mission_store::MAX_ITEMS);
        assert!(self.deferred.len() <= MAX_DEFERRED);
        if let Some(s) = &self.links[0].signing {
            assert!(s.streams() <= MAX_STREAMS);
        }
    }
}

/// Messages the emulator acts on, with arbitrary fields (and targets, and senders).
fn message() -> impl Strategy<Value = MavMessage> {
    let target = prop_oneof![Just(1u8), Just(0u8), any::<u8>()];
    prop_oneof![
        (any::<[i16; 4]>(), any::<u16>(), target.clone()).prop_map(|(a, b, t)| {
            MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x: a[0],
                y: a[1],
                z: a[2],
                r: a[3],
                buttons: b,
                target: t,
                ..Default::default()
            })
        }),
        (0usize..8, any::<[f32; 7]>(), target.clone()).prop_map(|(c, p, t)| {
            #[allow(deprecated)]
            let cmds = [
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                MavCmd::MAV_CMD_GET_MESSAGE_INTERVAL,
                MavCmd::MAV_CMD_REQUEST_MESSAGE,
                MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                MavCmd::MAV_CMD_NAV_WAYPOINT,
                MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
            ];
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                command: cmds[c],
                param1: p[0],
                param2: p[1],
                param3: p[2],
                param4: p[3],
                param5: p[4],
                param6: p[5],
                param7: p[6],
                target_system: t,
                target_component: 1,
                confirmation: 0,
            })
        }),
        (any::<[u16; 6]>(), target.clone()).prop_map(|(c, t)| {
            MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
                chan1_raw: c[0],
                chan2_raw: c[1],
                chan3_raw: c[2],
                chan4_raw: c[3],
                chan5_raw: c[4],
                chan6_raw: c[5],
                target_system: t,
                target_component: 1,
                ..Default::default()
            })
        }),
        Just(MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
        (any::<u32>(), target.clone()).prop_map(|(custom_mode, t)| {
            MavMessage::SET_MODE(SET_MODE_DATA {
                custom_mode,
                target_system: t,
                base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            })
        }),
        Just(MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 1,
            target_component: 1,
        })),
        (any::<i16>(), "[A-Z_]{0,16}").prop_map(|(i, n)| {
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: i,
                target_system: 1,
                target_component: 1,
                param_id: n.as_str().into(),
            })
        }),
        // Random names (a hit on SYSID_THISMAV would need 13 given letters) and the
        // stream-rate parameters, with any value including NaN and infinities.
        (
            prop_oneof![
                "[A-Z_]{0,16}",
                Just("SR0_POSITION".to_string()),
                Just("FS_PILOT_TIMEOUT".to_string())
            ],
            any::<f32>()
        )
            .prop_map(|(n, v)| {
                MavMessage::PARAM_SET(PARAM_SET_DATA {
                    param_value: v,
                    target_system: 1,
                    target_component: 1,
                    param_id: n.as_str().into(),
                    param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
                })
            }),
        (0usize..9, any::<u16>(), 0u8..3).prop_map(|(id, rate, ss)| {
            use MavDataStream as S;
            let ids = [
                S::MAV_DATA_STREAM_ALL,
                S::MAV_DATA_STREAM_RAW_SENSORS,
                S::MAV_DATA_STREAM_EXTENDED_STATUS,
                S::MAV_DATA_STREAM_RC_CHANNELS,
                S::MAV_DATA_STREAM_RAW_CONTROLLER,
                S::MAV_DATA_STREAM_POSITION,
                S::MAV_DATA_STREAM_EXTRA1,
                S::MAV_DATA_STREAM_EXTRA2,
                S::MAV_DATA_STREAM_EXTRA3,
            ];
            MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
                req_message_rate: rate,
                target_system: 1,
                target_component: 1,
                req_stream_id: ids[id],
                start_stop: ss,
            })
        }),
        (any::<u16>(), target.clone()).prop_map(|(count, t)| {
            MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                count,
                target_system: t,
                target_component: 1,
                ..Default::default()
            })
        }),
        (any::<u16>(), any::<[i32; 2]>(), any::<f32>()).prop_map(|(seq, xy, z)| {
            MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
                seq,
                x: xy[0],
                y: xy[1],
                z,
                command: MavCmd::MAV_CMD_NAV_WAYPOINT,
                target_system: 1,
                target_component: 1,
                frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
                ..Default::default()
            })
        }),
        (any::<u16>()).prop_map(
            |seq| MavMessage::MISSION_REQUEST_INT(MISSION_REQUEST_INT_DATA {
                seq,
                target_system: 1,
                target_component: 1,
                ..Default::default()
            })
        ),
        Just(MavMessage::MISSION_REQUEST_LIST(
            MISSION_REQUEST_LIST_DATA {
                target_system: 1,
                target_component: 1,
                ..Default::default()
            }
        )),
        // SETUP_SIGNING: another key, or all zero (signing off); realistic timestamps
        // (below 2^47, year 2059).
        (any::<[u8; 32]>(), 0u64..(1 << 47), any::<bool>(), target).prop_map(|(k, ts, zero, t)| {
            MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA {
                initial_timestamp: if zero { 0 } else { ts },
                target_system: t,
                target_component: 1,
                secret_key: if zero { [0; 32] } else { k },
            })
        }),
    ]
}

/// How a frame is made and who sends its datagram.
#[derive(Debug, Clone)]
enum Make {
    /// From the GCS, signed if the link has a key.
    Gcs,
    /// Unsigned MAVLink 2 from any sysid.
    Plain(u8),
    V1(u8),
    WrongKey,
    Truncate(usize),
    Flip(usize, u8),
    Junk(Vec<u8>),
}

fn make() -> impl Strategy<Value = Make> {
    prop_oneof![
        4 => Just(Make::Gcs),
        2 => any::<u8>().prop_map(Make::Plain),
        1 => any::<u8>().prop_map(Make::V1),
        1 => Just(Make::WrongKey),
        1 => any::<usize>().prop_map(Make::Truncate),
        2 => (any::<usize>(), 1u8..=255).prop_map(|(i, x)| Make::Flip(i, x)),
        1 => proptest::collection::vec(any::<u8>(), 0..200).prop_map(Make::Junk),
    ]
}

#[derive(Debug, Clone)]
struct Dgram {
    frames: Vec<(Make, MavMessage)>,
    from_stranger: bool,
    oversize: bool,
    steps_after: u8,
}

fn dgram() -> impl Strategy<Value = Dgram> {
    (
        proptest::collection::vec((make(), message()), 1..5),
        prop::bool::weighted(0.2),
        prop::bool::weighted(0.02),
        0u8..4,
    )
        .prop_map(|(frames, from_stranger, oversize, steps_after)| Dgram {
            frames,
            from_stranger,
            oversize,
            steps_after,
        })
}

fn build(h: &mut Harness, d: &Dgram) -> Vec<u8> {
    let mut buf = Vec::new();
    for (m, msg) in &d.frames {
        let hdr = |sys: u8| MavHeader {
            system_id: sys as u32,
            component_id: 190,
            sequence: 0,
        };
        match m {
            Make::Gcs => buf.extend(h.gcs_frame(msg)),
            Make::Plain(s) => mavedge::encode(hdr(*s), msg, None, &mut buf),
            Make::V1(s) => mavedge::encode_v1(hdr(*s), msg, &mut buf),
            Make::WrongKey => {
                let mut evil = Signing::new(SigningKey([0xEE; 32]), 1, true);
                mavedge::encode(hdr(255), msg, Some(&mut evil), &mut buf)
            }
            Make::Truncate(n) => {
                let f = h.gcs_frame(msg);
                buf.extend_from_slice(&f[..n % f.len()]);
            }
            Make::Flip(i, x) => {
                let mut f = h.gcs_frame(msg);
                let i = i % f.len();
                f[i] ^= x;
                buf.extend(f);
            }
            Make::Junk(j) => buf.extend_from_slice(j),
        }
    }
    if d.oversize {
        buf.resize(mavedge::MAX_DATAGRAM_LEN + 1, 0xFD);
    }
    buf
}

fn run_case(signed: bool, dgrams: &[Dgram]) {
    let key = signed.then(|| SigningKey::from_passphrase("fuzz"));
    let mut h = Harness::new(key);
    let peer: SocketAddr = PEER.parse().unwrap();
    let stranger: SocketAddr = STRANGER.parse().unwrap();
    for (k, d) in dgrams.iter().enumerate() {
        let bytes = build(&mut h, d);
        h.receive(&bytes, if d.from_stranger { stranger } else { peer });
        for _ in 0..d.steps_after {
            h.step();
        }
        h.assert_bounded();
        if k % 3 == 2 {
            h.assert_answers(&format!("datagram {k}: {d:?}"));
        }
    }
    h.assert_answers("the whole case");
    h.assert_bounded();
    assert_eq!(
        h.links[0].lock.peer(),
        Some(peer),
        "a stranger never takes the lock"
    );
}

proptest! {
    #[test]
    fn fuzz_receive_path(signed in any::<bool>(), d in proptest::collection::vec(dgram(), 1..8)) {
        run_case(signed, &d);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { failure_persistence: None, ..ProptestConfig::default() })]
    /// The documented long run: PROPTEST_CASES=1000000, --release, --ignored.
    #[test]
    #[ignore]
    fn fuzz_long_receive_path(signed in any::<bool>(), d in proptest::collection::vec(dgram(), 1..8)) {
        run_case(signed, &d);
    }
}

/// The corpus of mavedge/fuzz-corpus through the whole receive path, from the peer and
/// from a stranger, with and without signing: no panic, bounded, and still answering.
#[test]
fn fuzz_receive_corpus_replays() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../mavedge/fuzz-corpus");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .expect("mavedge/fuzz-corpus")
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "bin"))
        .collect();
    files.sort();
    assert!(files.len() >= 10);
    for signed in [false, true] {
        let mut h = Harness::new(signed.then(|| SigningKey::from_passphrase("fuzz")));
        for f in &files {
            let bytes = std::fs::read(f).unwrap();
            for from in [PEER, STRANGER] {
                h.receive(&bytes, from.parse().unwrap());
                h.step();
                h.assert_bounded();
                h.assert_answers(&f.display().to_string());
            }
        }
        assert!(h.counters.oversize >= 1, "{:?}", h.counters);
    }
}
