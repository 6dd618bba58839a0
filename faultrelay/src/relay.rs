//! The relay's sockets and clock: one UDP socket facing the client (`--listen`), one facing
//! the vehicle (bound on an ephemeral port, sending to `--forward`), the two
//! [`Direction`]s between them, and one tokio timer for the earliest due datagram of both
//! delay queues (no sleep per datagram).

use crate::engine::Direction;
use crate::faults::{Blackout, Blackouts, Faults};
use crate::stats::DirectionStats;
use anyhow::Context;
use serde::Serialize;
use std::future::Future;
use std::net::SocketAddr;
use std::time::{Duration, SystemTime, UNIX_EPOCH};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::Instant;
use tracing::{info, warn};

/// RNG stream of the companion → vehicle direction (the other gets `DOWN_STREAM`).
pub const UP_STREAM: u64 = 1;
pub const DOWN_STREAM: u64 = 2;

#[derive(Debug, Clone)]
pub struct RelayConfig {
    /// Faces the client (e.g. the companion's udpout).
    pub listen: SocketAddr,
    /// Faces the vehicle (e.g. the emulator's udpin).
    pub forward: SocketAddr,
    pub seed: u64,
    /// Client → vehicle.
    pub up: Faults,
    /// Vehicle → client.
    pub down: Faults,
    /// Windows in which nothing passes, from the relay's start.
    pub blackouts: Vec<Blackout>,
}

/// A blackout window as it was applied, with its wall-clock times (µs since the Unix
/// epoch, comparable with a tlog's timestamps).
#[derive(Debug, Clone, Serialize)]
pub struct AppliedBlackout {
    pub start_s: f64,
    pub duration_s: f64,
    pub start_unix_us: u64,
    pub end_unix_us: u64,
    /// Started by a request (SIGUSR1) rather than configured.
    pub on_demand: bool,
}

#[derive(Debug, Clone, Serialize)]
pub struct DirectionReport {
    pub faults: Faults,
    pub stats: DirectionStats,
}

/// What a run did: written as `--stats` JSON and logged at exit.
#[derive(Debug, Clone, Serialize)]
pub struct RelayReport {
    pub listen: SocketAddr,
    pub forward: SocketAddr,
    pub seed: u64,
    pub started_unix_us: u64,
    pub duration_s: f64,
    pub blackouts: Vec<AppliedBlackout>,
    /// Client → vehicle.
    pub up: DirectionReport,
    /// Vehicle → client.
    pub down: DirectionReport,
}

fn unix_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

/// Sockets bound, not yet relaying: lets a caller learn the addresses first.
pub struct Relay {
    cfg: RelayConfig,
    client: UdpSocket,
    vehicle: UdpSocket,
}

impl Relay {
    pub async fn bind(cfg: RelayConfig) -> anyhow::Result<Relay> {
        cfg.up.validate().map_err(|e| anyhow::anyhow!("up: {e}"))?;
        cfg.down
            .validate()
            .map_err(|e| anyhow::anyhow!("down: {e}"))?;
        let client = UdpSocket::bind(cfg.listen)
            .await
            .with_context(|| format!("cannot bind --listen {}", cfg.listen))?;
        let any: SocketAddr = if cfg.forward.is_ipv4() {
            "0.0.0.0:0".parse()?
        } else {
            "[::]:0".parse()?
        };
        let vehicle = UdpSocket::bind(any)
            .await
            .with_context(|| format!("cannot bind a socket towards {}", cfg.forward))?;
        Ok(Relay {
            cfg,
            client,
            vehicle,
        })
    }

    /// The address clients send to.
    pub fn listen_addr(&self) -> std::io::Result<SocketAddr> {
        self.client.local_addr()
    }

    /// Relays until `shutdown` completes. Each `f64` received on `blackout_now` starts a
    /// blackout of that many seconds at once.
    pub async fn run(
        self,
        shutdown: impl Future<Output = ()>,
        mut blackout_now: mpsc::UnboundedReceiver<f64>,
    ) -> anyhow::Result<RelayReport> {
        let Relay {
            cfg,
            client,
            vehicle,
        } = self;
        let start = Instant::now();
        let started_unix_us = unix_us();
        let mut blackouts = Blackouts::new(cfg.blackouts.clone());
        let mut on_demand = vec![false; cfg.blackouts.len()];
        let mut up = Direction::new(cfg.up, cfg.seed, UP_STREAM);
        let mut down = Direction::new(cfg.down, cfg.seed, DOWN_STREAM);
        let mut client_addr: Option<SocketAddr> = None;
        let mut buf_up = vec![0u8; 65_536];
        let mut buf_down = vec![0u8; 65_536];
        let mut requests_open = true;
        info!(listen = %client.local_addr()?, forward = %cfg.forward, seed = cfg.seed, "relaying");
        tokio::pin!(shutdown);
        loop {
            let next = match (up.next_due(), down.next_due()) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            let wake = start + next.unwrap_or(Duration::from_secs(3600));
            tokio::select! {
                _ = &mut shutdown => break,
                r = client.recv_from(&mut buf_up) => match r {
                    Ok((n, from)) => {
                        if client_addr != Some(from) {
                            info!(client = %from, "client");
                            client_addr = Some(from);
                        }
                        up.push(start.elapsed(), buf_up[..n].to_vec(), &blackouts);
                    }
                    Err(e) => tracing::debug!("client socket: {e}"),
                },
                r = vehicle.recv_from(&mut buf_down) => match r {
                    Ok((n, from)) if from == cfg.forward => {
                        down.push(start.elapsed(), buf_down[..n].to_vec(), &blackouts);
                    }
                    Ok(_) => down.stats.foreign += 1,
                    Err(e) => tracing::debug!("vehicle socket: {e}"),
                },
                d = blackout_now.recv(), if requests_open => match d {
                    Some(d) => {
                        let b = blackouts.start_now(start.elapsed(), d);
                        on_demand.push(true);
                        warn!(start_s = b.start_s, duration_s = b.duration_s, "blackout (on demand)");
                    }
                    None => requests_open = false,
                },
                _ = tokio::time::sleep_until(wake) => {}
            }
            let now = start.elapsed();
            for b in up.pop_due(now, &blackouts) {
                if vehicle.send_to(&b, cfg.forward).await.is_err() {
                    up.stats.send_errors += 1;
                }
            }
            for b in down.pop_due(now, &blackouts) {
                match client_addr {
                    Some(c) => {
                        if client.send_to(&b, c).await.is_err() {
                            down.stats.send_errors += 1;
                        }
                    }
                    None => down.stats.no_client += 1,
                }
            }
        }
        up.stats.queued_at_exit = up.queued() as u64;
        down.stats.queued_at_exit = down.queued() as u64;
        let applied = blackouts
            .windows()
            .iter()
            .zip(on_demand)
            .map(|(w, on_demand)| AppliedBlackout {
                start_s: w.start_s,
                duration_s: w.duration_s,
                start_unix_us: started_unix_us + (w.start_s * 1e6) as u64,
                end_unix_us: started_unix_us + (w.end_s() * 1e6) as u64,
                on_demand,
            })
            .collect();
        Ok(RelayReport {
            listen: cfg.listen,
            forward: cfg.forward,
            seed: cfg.seed,
            started_unix_us,
            duration_s: start.elapsed().as_secs_f64(),
            blackouts: applied,
            up: DirectionReport {
                faults: cfg.up,
                stats: up.stats,
            },
            down: DirectionReport {
                faults: cfg.down,
                stats: down.stats,
            },
        })
    }
}

/// One line per direction for the log at exit.
pub fn log_report(r: &RelayReport) {
    for (name, d) in [("up", &r.up), ("down", &r.down)] {
        let s = &d.stats;
        info!(
            direction = name,
            datagrams_in = s.datagrams_in,
            passed = s.passed,
            lost = s.lost,
            duplicated = s.duplicated,
            corrupted = s.corrupted,
            reordered = s.reordered,
            blacked_out = s.blacked_out,
            overflow = s.overflow,
            delay_mean_ms = s.delay.mean_ms().map(|m| format!("{m:.1}")),
            delay_min_ms = s.delay.min_ms().map(|m| format!("{m:.1}")),
            delay_max_ms = s.delay.max_ms().map(|m| format!("{m:.1}")),
            "relay statistics"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Over real loopback sockets: an echo "vehicle", a client, 2 of each 3 datagrams
    /// through (seeded loss), the delay applied, counters that add up.
    #[tokio::test]
    async fn relays_both_ways_over_udp_with_delay_and_loss() {
        let echo = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let forward = echo.local_addr().unwrap();
        tokio::spawn(async move {
            let mut b = [0u8; 2048];
            while let Ok((n, from)) = echo.recv_from(&mut b).await {
                let _ = echo.send_to(&b[..n], from).await;
            }
        });
        let faults = Faults {
            loss: 0.2,
            delay_ms: 20.0,
            jitter_ms: 5.0,
            ..Faults::NONE
        };
        let relay = Relay::bind(RelayConfig {
            listen: "127.0.0.1:0".parse().unwrap(),
            forward,
            seed: 1,
            up: faults,
            down: Faults::NONE,
            blackouts: vec![],
        })
        .await
        .unwrap();
        let addr = relay.listen_addr().unwrap();
        let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
        let (_req_tx, req_rx) = mpsc::unbounded_channel();
        let task = tokio::spawn(relay.run(
            async {
                let _ = stop_rx.await;
            },
            req_rx,
        ));
        let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let n = 300u32;
        let t0 = Instant::now();
        for i in 0..n {
            client.send_to(&i.to_le_bytes(), addr).await.unwrap();
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
        let mut got = 0u32;
        let mut b = [0u8; 64];
        while let Ok(Ok((k, _))) =
            tokio::time::timeout(Duration::from_millis(300), client.recv_from(&mut b)).await
        {
            assert_eq!(k, 4);
            got += 1;
        }
        assert!(t0.elapsed() >= Duration::from_millis(15));
        stop_tx.send(()).unwrap();
        let r = task.await.unwrap().unwrap();
        assert_eq!(r.up.stats.datagrams_in, n as u64);
        assert_eq!(r.up.stats.passed + r.up.stats.lost, n as u64);
        assert_eq!(got as u64, r.up.stats.passed);
        assert_eq!(r.down.stats.passed, r.up.stats.passed);
        let (lo, hi) = (
            r.up.stats.delay.min_ms().unwrap(),
            r.up.stats.delay.max_ms().unwrap(),
        );
        assert!(lo >= 15.0 && hi <= 25.0, "[{lo}, {hi}]");
        assert!(
            r.up.stats.lost > 20 && r.up.stats.lost < 110,
            "{}",
            r.up.stats.lost
        );
    }
}
