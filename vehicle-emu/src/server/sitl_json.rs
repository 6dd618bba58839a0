//! The JSON backend's edge: its one UDP socket and the wall clock.
//!
//! SITL sends each servo packet from its own (ephemeral) port and blocks for the answer, so
//! the loop answers every packet at once, to its sender, with what
//! [`crate::sitl_json::backend::Backend`] makes of it: the pair runs in lockstep as fast as
//! both can. A frame from a new address is a new SITL (a restarted one comes from a new
//! port): the vehicle is reset first. Bad datagrams are counted and logged at the 1st, 10th,
//! 100th, … of each kind, never answered. Silence (no packet for `silence_warning_s` of
//! wall time) is said once, and again when SITL is back.

use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Context;
use serde::Serialize;

use crate::model::params::VehicleParams;
use crate::model::world::{ContactEvent, World};
use crate::sitl_json::backend::{Backend, BackendCounters, Handled};
use crate::sitl_json::frame::{self, FrameError};
use crate::sitl_json::params::JsonBackendParams;

/// SITL's default physics port (`SIM_JSON.h`: `control_port = 9002`).
pub const DEFAULT_PORT: u16 = 9002;

/// How long one receive waits before the loop looks at the stop flag and the silence.
const POLL: Duration = Duration::from_millis(100);

/// How to run the backend.
#[derive(Debug, Clone)]
pub struct JsonServerConfig {
    /// Where to listen (SITL's `--model JSON:<ip>` sends to <ip>:9002).
    pub bind: SocketAddr,
    pub vehicle: VehicleParams,
    pub params: JsonBackendParams,
    /// The world file (`--world`): obstacles the hull stops at, the floor. None: open water.
    pub world: Option<World>,
}

impl Default for JsonServerConfig {
    fn default() -> Self {
        JsonServerConfig {
            bind: SocketAddr::from(([127, 0, 0, 1], DEFAULT_PORT)),
            vehicle: VehicleParams::default(),
            params: JsonBackendParams::default(),
            world: None,
        }
    }
}

/// What a run did (printed as JSON when `vehicle-emu json` stops).
#[derive(Debug, Clone, Default, Serialize)]
pub struct JsonSummary {
    pub counters: BackendCounters,
    /// Physics time at the end, s (since the last restart).
    pub sim_time_s: f64,
    /// Physics time stepped over the whole run, restarts included, s.
    pub sim_time_total_s: f64,
    /// Wall time from the first packet to the last, s.
    pub wall_time_active_s: f64,
    /// Physics seconds per wall second while SITL was sending.
    pub speedup: f64,
    /// The last SITL address answered.
    pub sitl: Option<String>,
    /// Times SITL went silent for `silence_warning_s`.
    pub silences: u64,
    /// Answers the socket refused to send.
    pub send_errors: u64,
    /// Contacts of the hull with the world's obstacles or floor (0 without `--world`; each
    /// also logged as a "SIM: contact with …" warning), and the first of them.
    pub contacts: u64,
    pub contact_events: Vec<ContactEvent>,
}

/// The bound backend, before its loop runs.
pub struct JsonServer {
    socket: UdpSocket,
    backend: Backend,
    silence: Duration,
    sitl: Option<SocketAddr>,
    summary: JsonSummary,
}

impl JsonServer {
    /// Binds the socket.
    pub fn bind(cfg: JsonServerConfig) -> anyhow::Result<Self> {
        let socket = UdpSocket::bind(cfg.bind)
            .with_context(|| format!("binding UDP {} for SITL's servo packets", cfg.bind))?;
        socket
            .set_read_timeout(Some(POLL))
            .context("setting the socket's read timeout")?;
        let silence = Duration::from_secs_f64(cfg.params.silence_warning_s);
        Ok(JsonServer {
            socket,
            backend: Backend::with_world(cfg.vehicle, cfg.params, cfg.world)?,
            silence,
            sitl: None,
            summary: JsonSummary::default(),
        })
    }

    pub fn local_addr(&self) -> std::io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    /// Answers SITL until `stop` is set; returns what it did.
    pub fn run(mut self, stop: &AtomicBool) -> JsonSummary {
        let mut buf = [0u8; 2048];
        let mut first_rx: Option<Instant> = None;
        let mut last_rx = Instant::now();
        let mut silent = false;
        let mut sim_before_restart = 0.0;
        while !stop.load(Ordering::Relaxed) {
            let (n, from) = match self.socket.recv_from(&mut buf) {
                Ok(r) => r,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    if !silent && last_rx.elapsed() >= self.silence {
                        silent = true;
                        self.said_silent(first_rx.is_some(), last_rx.elapsed());
                    }
                    continue;
                }
                // An answer to a SITL that has gone comes back as ICMP port unreachable,
                // which Linux reports on the next receive: nothing to do.
                Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => continue,
                Err(e) => {
                    tracing::warn!(error = %e, "receiving from SITL");
                    continue;
                }
            };
            let now = Instant::now();
            if !silent && now - last_rx >= self.silence {
                // The loop did not run while SITL was away (a loaded machine): say it now.
                silent = true;
                self.said_silent(first_rx.is_some(), now - last_rx);
            }
            if silent {
                silent = false;
                tracing::info!(
                    silent_s = (now - last_rx).as_secs_f64(),
                    from = %from,
                    "SITL is sending again"
                );
            }
            last_rx = now;
            let f = match frame::decode(&buf[..n]) {
                Ok(f) => f,
                Err(e) => {
                    self.backend.reject(&e);
                    self.log_rejected(&e, from);
                    continue;
                }
            };
            first_rx.get_or_insert(now);
            match self.sitl {
                None => {
                    tracing::info!(sitl = %from, channels = f.channels, frame_rate_hz = f.frame_rate_hz, "SITL connected");
                    self.sitl = Some(from);
                }
                Some(prev) if prev != from => {
                    tracing::info!(sitl = %from, previous = %prev, "a new SITL: vehicle reset to its start");
                    sim_before_restart += self.backend.time_s();
                    self.backend.restart();
                    self.sitl = Some(from);
                }
                Some(_) => {}
            }
            let time_before = self.backend.time_s();
            match self.backend.handle_frame(&f) {
                Handled::Restarted { .. } | Handled::PhysicsReset => {
                    sim_before_restart += time_before;
                }
                Handled::Stepped | Handled::Duplicate => {}
            }
            if let Err(e) = self.socket.send_to(self.backend.answer(), from) {
                self.summary.send_errors += 1;
                if self.summary.send_errors.is_power_of_two() {
                    tracing::warn!(error = %e, to = %from, count = self.summary.send_errors, "sending the answer to SITL");
                }
            }
        }
        let s = &mut self.summary;
        s.counters = *self.backend.counters();
        s.sim_time_s = self.backend.time_s();
        s.sim_time_total_s = sim_before_restart + self.backend.time_s();
        s.wall_time_active_s = first_rx.map_or(0.0, |t| (last_rx - t).as_secs_f64());
        s.speedup = if s.wall_time_active_s > 0.0 {
            s.sim_time_total_s / s.wall_time_active_s
        } else {
            0.0
        };
        s.sitl = self.sitl.map(|a| a.to_string());
        s.contacts = self.backend.contacts();
        s.contact_events = self.backend.contact_events().to_vec();
        self.summary
    }

    fn said_silent(&mut self, connected: bool, silent: Duration) {
        if connected {
            self.summary.silences += 1;
            tracing::warn!(
                silent_s = silent.as_secs_f64(),
                last_frame = ?self.backend.last_frame(),
                physics_time_s = self.backend.time_s(),
                "no servo packet from SITL: waiting (a running SITL re-sends every second)"
            );
        } else {
            tracing::warn!(
                waited_s = silent.as_secs_f64(),
                "no SITL yet: waiting for its first servo packet (SITL --model JSON:<this address>)"
            );
        }
    }

    fn log_rejected(&self, e: &FrameError, from: SocketAddr) {
        let c = self.backend.counters();
        let count = match e {
            FrameError::Short { .. } => c.rejected_short,
            FrameError::WrongMagic { .. } => c.rejected_magic,
            FrameError::WrongLength { .. } => c.rejected_length,
            FrameError::ZeroFrameRate { .. } => c.rejected_frame_rate,
        };
        if is_power_of_ten(count) {
            tracing::warn!(from = %from, count, "ignored a datagram that is not a servo packet: {e}");
        }
    }
}

fn is_power_of_ten(mut n: u64) -> bool {
    if n == 0 {
        return false;
    }
    while n.is_multiple_of(10) {
        n /= 10;
    }
    n == 1
}

/// A backend running on its own thread.
pub struct JsonHandle {
    pub local_addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<JsonSummary>>,
}

impl JsonHandle {
    /// Stops the loop (within 0.1 s) and returns its summary.
    pub fn stop(mut self) -> anyhow::Result<JsonSummary> {
        self.stop.store(true, Ordering::Relaxed);
        self.thread
            .take()
            .expect("joined once")
            .join()
            .map_err(|_| anyhow::anyhow!("the JSON backend's thread panicked"))
    }
}

impl Drop for JsonHandle {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Binds and runs the backend on its own thread.
pub fn spawn(cfg: JsonServerConfig) -> anyhow::Result<JsonHandle> {
    let server = JsonServer::bind(cfg)?;
    let local_addr = server.local_addr()?;
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    let thread = std::thread::Builder::new()
        .name("sitl-json".into())
        .spawn(move || server.run(&flag))
        .context("starting the JSON backend's thread")?;
    Ok(JsonHandle {
        local_addr,
        stop,
        thread: Some(thread),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sitl_json::frame::{ServoFrame, encode};

    fn frame(count: u32) -> Vec<u8> {
        let mut pwm_us = [1500u16; 32];
        pwm_us[..4].copy_from_slice(&[1400, 1400, 1600, 1600]);
        encode(&ServoFrame {
            frame_rate_hz: 400,
            frame_count: count,
            channels: 16,
            pwm_us,
        })
    }

    fn client() -> UdpSocket {
        let c = UdpSocket::bind("127.0.0.1:0").unwrap();
        c.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        c
    }

    #[test]
    fn answers_each_frame_to_its_sender_and_ignores_garbage() {
        let h = spawn(JsonServerConfig {
            bind: "127.0.0.1:0".parse().unwrap(),
            ..Default::default()
        })
        .unwrap();
        let c = client();
        let mut buf = [0u8; 2048];
        for k in 0..50 {
            c.send_to(&frame(k), h.local_addr).unwrap();
            let (n, from) = c.recv_from(&mut buf).unwrap();
            assert_eq!(from, h.local_addr);
            let v: serde_json::Value = serde_json::from_slice(&buf[1..n - 1]).unwrap();
            assert!((v["timestamp"].as_f64().unwrap() - 0.0025 * f64::from(k + 1)).abs() < 1e-12);
        }
        // Garbage gets no answer; the next frame does.
        c.send_to(b"hello", h.local_addr).unwrap();
        let mut wrong = frame(50);
        wrong[0] = 0;
        c.send_to(&wrong, h.local_addr).unwrap();
        c.send_to(&frame(50)[..30], h.local_addr).unwrap();
        c.send_to(&frame(50), h.local_addr).unwrap();
        let (n, _) = c.recv_from(&mut buf).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&buf[1..n - 1]).unwrap();
        assert!((v["timestamp"].as_f64().unwrap() - 0.0025 * 51.0).abs() < 1e-12);
        // A second SITL (new address) restarts the vehicle.
        let c2 = client();
        c2.send_to(&frame(0), h.local_addr).unwrap();
        let (n, _) = c2.recv_from(&mut buf).unwrap();
        let v: serde_json::Value = serde_json::from_slice(&buf[1..n - 1]).unwrap();
        assert_eq!(v["timestamp"].as_f64(), Some(0.0025));
        let s = h.stop().unwrap();
        assert_eq!(s.counters.frames_stepped, 52);
        assert_eq!(s.counters.rejected_magic, 1);
        assert_eq!(s.counters.rejected_short, 2);
        assert_eq!(s.counters.restarts, 1);
        assert!((s.sim_time_total_s - 0.0025 * 52.0).abs() < 1e-9);
    }

    #[test]
    fn powers_of_ten() {
        let p: Vec<u64> = (0..2000).filter(|&n| is_power_of_ten(n)).collect();
        assert_eq!(p, [1, 10, 100, 1000]);
    }
}
