//! `subsweep-relay flood`: datagrams at a fixed rate at one target, to measure what a
//! receiver's memory and valid traffic do under hostile or careless input.
//!
//! Kinds: random bytes (`garbage`), valid MAVLink 2 HEARTBEATs, valid PARAM_REQUEST_LISTs
//! (each answered by ArduPilot with its whole parameter table: the amplifier), or a seeded
//! mix of the three.

use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{
    HEARTBEAT_DATA, MavAutopilot, MavMessage, MavModeFlag, MavState, MavType,
    PARAM_REQUEST_LIST_DATA,
};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum FloodKind {
    Garbage,
    Heartbeat,
    ParamRequestList,
    Mixed,
}

#[derive(Debug, Clone)]
pub struct FloodConfig {
    pub target: SocketAddr,
    /// Datagrams per second, > 0.
    pub rate: f64,
    pub seconds: f64,
    pub kind: FloodKind,
    pub seed: u64,
    /// Source system and component of the MAVLink frames (255 = the GCS id ArduSub listens
    /// to by default: the worst case).
    pub sysid: u8,
    pub compid: u8,
    /// target_system / target_component of PARAM_REQUEST_LIST.
    pub target_system: u8,
    pub target_component: u8,
}

#[derive(Debug, Clone, Serialize)]
pub struct FloodReport {
    pub target: SocketAddr,
    pub kind: FloodKind,
    pub requested_rate: f64,
    pub seconds: f64,
    pub sent: u64,
    pub send_errors: u64,
    pub bytes: u64,
    /// Datagrams sent per wall second over the whole run.
    pub achieved_rate: f64,
}

/// Largest rate accepted: a loopback socket on one core sends a few hundred thousand a
/// second; beyond that the request cannot mean anything.
pub const MAX_RATE: f64 = 10_000_000.0;

impl FloodConfig {
    pub fn validate(&self) -> Result<(), String> {
        if !self.rate.is_finite() || self.rate <= 0.0 || self.rate > MAX_RATE {
            return Err(format!(
                "--rate {:?} must be within (0, {MAX_RATE:?}] datagrams/s",
                self.rate
            ));
        }
        if !self.seconds.is_finite() || self.seconds <= 0.0 || self.seconds > 86_400.0 {
            return Err(format!(
                "--seconds {:?} must be within (0, 86400]",
                self.seconds
            ));
        }
        Ok(())
    }
}

fn frame(msg: &MavMessage, sysid: u8, compid: u8, seq: u8) -> Vec<u8> {
    let mut v = Vec::with_capacity(300);
    let header = MavHeader {
        system_id: sysid as u32,
        component_id: compid,
        sequence: seq,
    };
    mavlink::write_v2_msg(&mut v, header, msg).expect("writing to a Vec cannot fail");
    v
}

/// A pool of 256 datagrams of `kind` (one per sequence number), drawn from `rng`.
pub fn datagrams(cfg: &FloodConfig, rng: &mut ChaCha8Rng) -> Vec<Vec<u8>> {
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let prl = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
        target_system: cfg.target_system,
        target_component: cfg.target_component,
    });
    (0..=255u8)
        .map(|seq| {
            let kind = match cfg.kind {
                FloodKind::Mixed => match rng.gen_range(0..3) {
                    0 => FloodKind::Garbage,
                    1 => FloodKind::Heartbeat,
                    _ => FloodKind::ParamRequestList,
                },
                k => k,
            };
            match kind {
                FloodKind::Heartbeat => frame(&heartbeat, cfg.sysid, cfg.compid, seq),
                FloodKind::ParamRequestList => frame(&prl, cfg.sysid, cfg.compid, seq),
                _ => {
                    let n = rng.gen_range(1..=280usize);
                    let mut b = vec![0u8; n];
                    rng.fill(&mut b[..]);
                    // Half start like a MAVLink 2 frame, to reach the parser's frame path.
                    if rng.r#gen::<bool>() {
                        b[0] = 0xFD;
                    }
                    b
                }
            }
        })
        .collect()
}

/// Sends the flood (blocking; paced in 1 ms slices) and reports what went out.
pub fn flood(cfg: &FloodConfig) -> anyhow::Result<FloodReport> {
    cfg.validate().map_err(|e| anyhow::anyhow!(e))?;
    let any: SocketAddr = if cfg.target.is_ipv4() {
        "0.0.0.0:0".parse()?
    } else {
        "[::]:0".parse()?
    };
    let socket = UdpSocket::bind(any)?;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let pool = datagrams(cfg, &mut rng);
    let start = Instant::now();
    let total = (cfg.rate * cfg.seconds).round() as u64;
    let (mut sent, mut errors, mut bytes) = (0u64, 0u64, 0u64);
    while sent + errors < total {
        let due = ((start.elapsed().as_secs_f64() * cfg.rate) as u64).min(total);
        while sent + errors < due {
            let d = &pool[((sent + errors) % pool.len() as u64) as usize];
            match socket.send_to(d, cfg.target) {
                Ok(_) => {
                    sent += 1;
                    bytes += d.len() as u64;
                }
                Err(_) => errors += 1,
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let wall = start.elapsed().as_secs_f64();
    Ok(FloodReport {
        target: cfg.target,
        kind: cfg.kind,
        requested_rate: cfg.rate,
        seconds: wall,
        sent,
        send_errors: errors,
        bytes,
        achieved_rate: sent as f64 / wall,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(kind: FloodKind) -> FloodConfig {
        FloodConfig {
            target: "127.0.0.1:9".parse().unwrap(),
            rate: 1000.0,
            seconds: 1.0,
            kind,
            seed: 1,
            sysid: 255,
            compid: 190,
            target_system: 1,
            target_component: 1,
        }
    }

    #[test]
    fn valid_kinds_decode_as_their_message_and_garbage_is_random() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for (kind, id) in [
            (FloodKind::Heartbeat, 0u32),
            (FloodKind::ParamRequestList, 21),
        ] {
            let pool = datagrams(&cfg(kind), &mut rng);
            assert_eq!(pool.len(), 256);
            for d in &pool {
                let (h, m) = mavlink::MavlinkReader::new(&d[..])
                    .read_any_message::<MavMessage>()
                    .unwrap();
                assert_eq!(mavlink::Message::message_id(&m), id);
                assert_eq!(h.system_id, 255);
            }
        }
        let g = datagrams(&cfg(FloodKind::Garbage), &mut rng);
        assert!(g.iter().any(|d| d.len() > 100) && g.iter().any(|d| d.len() < 50));
        let mixed = datagrams(&cfg(FloodKind::Mixed), &mut rng);
        let valid = mixed
            .iter()
            .filter(|d| {
                mavlink::MavlinkReader::new(&d[..])
                    .read_any_message::<MavMessage>()
                    .is_ok()
            })
            .count();
        assert!(valid > 120 && valid < 220, "{valid} of 256 valid in a mix");
    }

    #[test]
    fn bad_rates_and_durations_are_refused() {
        for (rate, seconds) in [
            (0.0, 1.0),
            (-1.0, 1.0),
            (f64::NAN, 1.0),
            (1e300, 1.0),
            (1.0, 0.0),
        ] {
            let c = FloodConfig {
                rate,
                seconds,
                ..cfg(FloodKind::Garbage)
            };
            assert!(c.validate().is_err(), "{rate} {seconds}");
        }
    }

    #[test]
    fn floods_at_the_requested_rate_into_a_socket() {
        let rx = UdpSocket::bind("127.0.0.1:0").unwrap();
        rx.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
        let c = FloodConfig {
            target: rx.local_addr().unwrap(),
            rate: 2000.0,
            seconds: 0.5,
            ..cfg(FloodKind::Heartbeat)
        };
        let h = std::thread::spawn(move || {
            let mut b = [0u8; 512];
            let mut n = 0;
            while rx.recv_from(&mut b).is_ok() {
                n += 1;
            }
            n
        });
        let r = flood(&c).unwrap();
        assert_eq!(r.sent, 1000);
        assert!(r.seconds >= 0.49, "{r:?}");
        let got = h.join().unwrap();
        assert!(got > 900, "received {got} of 1000 on loopback");
    }
}
