//! The vehicle connection: MAVLink 2 over UDP to an ArduSub vehicle (real BlueROV2 via
//! BlueOS, ArduSub SITL, or our emulator).
//!
//! We own the UDP socket and parse each datagram on its own (a stream parser over
//! datagrams can stall for seconds on one truncated frame, reference A6), log every frame
//! in both directions to the .tlog, and keep our GCS heartbeat (and, while asked, neutral
//! pilot input) going on the *vehicle's* clock, so ArduSub's 3 s pilot-input and 5 s GCS
//! failsafes never fire at any emulator speed-up. A wall-clock fallback keeps the
//! heartbeat alive before the vehicle clock is known. What the frames say about the
//! vehicle is `crate::link::vehicle`'s; the command protocol is `crate::link::command`'s.

pub mod command;
pub mod lockstep;
pub mod origin;
pub mod setpoint;
pub mod timesync;
pub mod upload;
pub mod vehicle;

pub use crate::link::setpoint::{
    AxisDemand, SetpointKind, encode_setpoint, gcs_heartbeat, pwm_from_tau, stick_from_tau,
    throttle_from_heave,
};
pub use crate::link::vehicle::{
    MAX_PENDING_ACKS, MAX_STATUSTEXTS, Odometry, StatusText, VehicleState, mode,
};

use crate::link::vehicle::Heard;
use mavedge::{PeerLock, Signing, Tlog, TrafficCounters, Transport, UdpTransport};
use mavlink::MavHeader;
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, SystemTime};
use tokio::time::Instant;
use tracing::{debug, error, info};

/// A STATUSTEXT from us: what a router hands to every GCS (Cockpit and QGroundControl
/// show it). MAVLink 2 carries 50 characters; longer text is cut there.
pub fn statustext(level: tracing::Level, text: &str) -> MavMessage {
    use mavlink::dialects::ardupilotmega::{MavSeverity, STATUSTEXT_DATA};
    let severity = match level {
        tracing::Level::ERROR => MavSeverity::MAV_SEVERITY_ERROR,
        tracing::Level::WARN => MavSeverity::MAV_SEVERITY_WARNING,
        tracing::Level::INFO => MavSeverity::MAV_SEVERITY_INFO,
        _ => MavSeverity::MAV_SEVERITY_DEBUG,
    };
    let mut end = text.len().min(50);
    while !text.is_char_boundary(end) {
        end -= 1;
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: text[..end].into(),
        ..Default::default()
    })
}

/// Our COMMAND_ACK to `command` from (`sysid`, `compid`).
pub fn command_ack(
    command: MavCmd,
    result: mavlink::dialects::ardupilotmega::MavResult,
    sysid: u8,
    compid: u8,
) -> MavMessage {
    MavMessage::COMMAND_ACK(mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA {
        command,
        result,
        target_system: sysid,
        target_component: compid,
        ..Default::default()
    })
}

/// Message ids we request streams for.
pub const MSG_ID_LOCAL_POSITION_NED: u32 = 32;
pub const MSG_ID_ATTITUDE: u32 = 30;

/// Where the vehicle is: `udpin:ADDR:PORT` (we listen; ArduSub SITL and BlueOS send to
/// 14550; `udp:` is the same, as in MAVProxy) or `udpout:HOST:PORT` (we send first).
pub use mavedge::{Endpoint, EndpointKind};

/// How we identify ourselves and pace our keep-alive traffic.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Our system id: ArduSub accepts pilot input only from `SYSID_MYGCS` (default 255).
    pub gcs_sysid: u8,
    /// Our component id (191 = MAV_COMP_ID_ONBOARD_COMPUTER, a companion computer: a GCS
    /// addresses pause / resume / abort to it; ArduSub ignores the component of pilot input).
    pub gcs_compid: u8,
    /// Talk only to this vehicle system id; `None` = the first vehicle heard.
    pub vehicle_sysid: Option<u8>,
    /// GCS heartbeat period, seconds of vehicle time (and of wall time as a fallback).
    pub heartbeat_period_s: f64,
    /// Period of neutral pilot input while waiting armed, seconds (vehicle and wall time).
    /// Far below ArduSub's 3 s FS_PILOT_TIMEOUT.
    pub keepalive_period_s: f64,
    /// Pilot gain assumed when the vehicle never reports NAMED_VALUE_FLOAT "PilotGain"
    /// (ArduSub's JS_GAIN_DEFAULT).
    pub assumed_pilot_gain: f64,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            gcs_sysid: 255,
            gcs_compid: 191,
            vehicle_sysid: None,
            heartbeat_period_s: 1.0,
            keepalive_period_s: 0.1,
            assumed_pilot_gain: 0.5,
        }
    }
}

/// Counters for the report: the edge's counts of every datagram and frame, and ours.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LinkStats {
    pub heartbeats_out: u64,
    /// STATUSTEXTs dropped beyond [`MAX_STATUSTEXTS`] (the vehicle state's count).
    pub statustexts_dropped: u64,
    /// Every datagram by kind: bad, foreign (not the locked peer), refused by signing;
    /// frames in (`messages_in`) and out (`messages_out`).
    pub traffic: TrafficCounters,
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("socket error on {endpoint}: {source}")]
    Io {
        endpoint: Endpoint,
        source: std::io::Error,
    },
    #[error("no answer (COMMAND_ACK) to {command:?} after {attempts} attempts")]
    NoAck { command: MavCmd, attempts: u32 },
    #[error("no vehicle HEARTBEAT on {endpoint} within {waited_s:.0} s{hint}")]
    NoVehicle {
        endpoint: Endpoint,
        waited_s: f64,
        hint: String,
    },
    #[error("{0}")]
    Refused(String),
    #[error("{0}")]
    Timeout(String),
}

/// The connection: transport, the peer it is locked on, signing, vehicle state, keep-alive
/// schedule and telemetry log. UDP unless built on another [`Transport`] (tests drive it
/// through `mavedge::MemoryTransport`).
pub struct Link<T: Transport = UdpTransport> {
    transport: T,
    endpoint: Endpoint,
    /// udpin: the vehicle's address, locked at its first HEARTBEAT (as ArduPilot locks a
    /// udpin port on its first peer); others are ignored and counted. udpout: the
    /// destination, and only it is heard.
    peer: PeerLock,
    signing: Option<Signing>,
    cfg: LinkConfig,
    seq: u8,
    pub vehicle: VehicleState,
    pub stats: LinkStats,
    tlog: Option<Tlog>,
    hb_last_wall: Option<Instant>,
    hb_last_vehicle_ms: Option<u32>,
    /// While set, this demand is streamed as a setpoint of this kind on the keep-alive
    /// period (or, in lockstep, answers each sample nobody else answered).
    keepalive: Option<(SetpointKind, AxisDemand)>,
    ka_last_wall: Option<Instant>,
    ka_last_vehicle_ms: Option<u32>,
    pending: VecDeque<(MavHeader, MavMessage)>,
    buf: Vec<u8>,
    /// Lockstep with our emulator (crate::link::lockstep): every odometry sample is answered by
    /// exactly one setpoint, of this kind when nobody else sends one.
    lockstep: Option<SetpointKind>,
    /// `vehicle.odometry_count` when the last setpoint was sent.
    answered_odometry: u64,
    /// Someone else flies (a takeover): no pilot input of ours at all.
    silent: bool,
    /// When the datagram of the latest odometry sample arrived: the kernel's receive time
    /// of a UDP socket, else when it was read.
    odometry_rx: Option<SystemTime>,
    /// The UDP socket, for the kernel's receive timestamps (Linux).
    rx_fd: Option<RawFd>,
    /// The link's round trips, from TIMESYNC requests every `TIMESYNC_PERIOD` of wall time.
    pub timesync: crate::link::timesync::TimeSync,
    /// Our monotonic clock for TIMESYNC (ns since the link opened).
    ts_epoch: Instant,
    ts_last: Option<Instant>,
}

/// Wall time between TIMESYNC requests.
pub const TIMESYNC_PERIOD: Duration = Duration::from_secs(1);

impl Link<UdpTransport> {
    /// Binds the socket. For `udpout` the peer is known at once; for `udpin` it is the
    /// source of the vehicle's first HEARTBEAT.
    pub async fn open(
        endpoint: Endpoint,
        cfg: LinkConfig,
        tlog: Option<Tlog>,
    ) -> Result<Link, LinkError> {
        let transport = UdpTransport::bind(&endpoint)
            .await
            .map_err(|source| LinkError::Io { endpoint, source })?;
        let fd = transport.socket().as_raw_fd();
        let mut link = Link::with_transport(transport, endpoint, cfg, tlog);
        link.rx_fd = Some(fd);
        Ok(link)
    }
}

impl<T: Transport> Link<T> {
    /// A link over any transport; `endpoint` says how its peer is found.
    pub fn with_transport(
        transport: T,
        endpoint: Endpoint,
        cfg: LinkConfig,
        tlog: Option<Tlog>,
    ) -> Link<T> {
        info!(%endpoint, local = %transport.local_addr().map(|a| a.to_string()).unwrap_or_default(), "MAVLink link open");
        Link {
            transport,
            endpoint,
            peer: PeerLock::new(&endpoint),
            signing: None,
            cfg,
            seq: 0,
            vehicle: VehicleState::default(),
            stats: LinkStats::default(),
            tlog,
            hb_last_wall: None,
            hb_last_vehicle_ms: None,
            keepalive: None,
            ka_last_wall: None,
            ka_last_vehicle_ms: None,
            pending: VecDeque::new(),
            buf: vec![0u8; mavedge::MAX_DATAGRAM_LEN + 1],
            lockstep: None,
            answered_odometry: 0,
            silent: false,
            odometry_rx: None,
            rx_fd: None,
            timesync: Default::default(),
            ts_epoch: Instant::now(),
            ts_last: None,
        }
    }

    /// Signs what we send and, when `signing.required()`, drops unsigned, wrongly signed
    /// and replayed frames from anyone (the vehicle's telemetry included).
    pub fn set_signing(&mut self, signing: Signing) {
        info!(
            link_id = signing.link_id(),
            required = signing.required(),
            "MAVLink 2 signing on"
        );
        self.signing = Some(signing);
    }

    pub fn endpoint(&self) -> Endpoint {
        self.endpoint
    }

    /// Where we send: the destination (udpout) or the locked vehicle address (udpin).
    pub fn peer(&self) -> Option<SocketAddr> {
        self.peer.peer()
    }

    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.transport.local_addr().ok()
    }

    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    pub fn tlog_mut(&mut self) -> Option<&mut Tlog> {
        self.tlog.as_mut()
    }

    /// The vehicle as a command target: (system id, component id).
    pub fn target(&self) -> (u8, u8) {
        (
            self.vehicle.sysid.unwrap_or(1),
            self.vehicle.compid.unwrap_or(1),
        )
    }

    /// When the latest odometry sample arrived (see `odometry_rx`).
    pub fn odometry_received_at(&self) -> Option<SystemTime> {
        self.odometry_rx
    }

    /// The pilot gain the vehicle applies to MANUAL_CONTROL (reported, else
    /// `LinkConfig::assumed_pilot_gain`).
    pub fn pilot_gain(&self) -> f64 {
        self.vehicle
            .pilot_gain
            .unwrap_or(self.cfg.assumed_pilot_gain)
    }

    /// Sends one message with our GCS header. Before a `udpin` peer is known nothing can be
    /// sent; that returns `Ok(false)`.
    pub async fn send(&mut self, msg: &MavMessage) -> Result<bool, LinkError> {
        let Some(peer) = self.peer.peer() else {
            return Ok(false);
        };
        let header = MavHeader {
            system_id: self.cfg.gcs_sysid as u32,
            component_id: self.cfg.gcs_compid,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut frame = Vec::with_capacity(64);
        mavedge::encode(header, msg, self.signing.as_mut(), &mut frame);
        if let Some(t) = self.tlog.as_mut()
            && let Err(e) = t.write_frame(&frame)
        {
            error!("writing the tlog failed: {e}");
        }
        match self.transport.send_to(&frame, peer) {
            Ok(_) => {}
            // ICMP port unreachable from a peer that is not (yet) listening, or a full
            // socket buffer: the datagram is lost, as UDP may lose it anyway.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::ConnectionRefused
                        | std::io::ErrorKind::ConnectionReset
                        | std::io::ErrorKind::WouldBlock
                ) =>
            {
                self.stats.traffic.send_errors += 1;
                debug!("send to {peer}: {e}");
            }
            Err(source) => {
                return Err(LinkError::Io {
                    endpoint: self.endpoint,
                    source,
                });
            }
        }
        self.stats.traffic.messages_out += 1;
        Ok(true)
    }

    /// Sends a setpoint to the vehicle, scaled for MANUAL_CONTROL by its pilot gain.
    /// Returns whether a demand had to be clipped to what the message can carry.
    pub async fn send_setpoint(
        &mut self,
        demand: AxisDemand,
        kind: SetpointKind,
    ) -> Result<bool, LinkError> {
        if self.silent {
            return Ok(false);
        }
        let gain = self.pilot_gain();
        let (sys, comp) = self.target();
        let (msg, clipped) = encode_setpoint(demand, kind, gain, sys, comp);
        self.send(&msg).await?;
        self.answered_odometry = self.vehicle.odometry_count;
        Ok(clipped)
    }

    /// Lockstep on (`Some(kind)`, once the vehicle accepted us as its lockstep client:
    /// `crate::link::lockstep`) or off. While on, the keep-alive setpoint (else neutral of
    /// `kind`) answers each odometry sample that no other setpoint answered, instead of
    /// following a timer, and `pump_for` counts vehicle time: the vehicle's clock advances
    /// only as we answer.
    pub fn set_lockstep(&mut self, kind: Option<SetpointKind>) {
        self.lockstep = kind;
    }

    pub fn in_lockstep(&self) -> bool {
        self.lockstep.is_some()
    }

    /// Stream this demand as a setpoint of this kind on the keep-alive period (neutral
    /// while armed but not flying, the dive's during the dive), or stop with `None`.
    /// `true`: send no pilot input at all (setpoints and the keep-alive are dropped; GCS
    /// heartbeats and requests continue). In lockstep each sample is then answered with an
    /// RC_CHANNELS_OVERRIDE that leaves every channel as it is (UINT16_MAX), which moves
    /// the emulator's clock and takes no channel from whoever flies.
    pub fn set_silent(&mut self, silent: bool) {
        self.silent = silent;
    }

    pub fn set_keepalive(&mut self, keepalive: Option<(SetpointKind, AxisDemand)>) {
        self.keepalive = keepalive;
    }

    async fn send_heartbeat(&mut self) -> Result<(), LinkError> {
        if self.send(&gcs_heartbeat()).await? {
            self.stats.heartbeats_out += 1;
        }
        Ok(())
    }

    /// Due when a period has passed on the vehicle clock or, as a fallback, the wall clock.
    fn due(
        period_s: f64,
        last_wall: Option<Instant>,
        last_vehicle_ms: Option<u32>,
        vehicle_ms: Option<u32>,
    ) -> bool {
        let period_ms = (period_s * 1000.0) as i64;
        let by_vehicle = match (last_vehicle_ms, vehicle_ms) {
            (Some(last), Some(now)) => {
                let d = now as i64 - last as i64;
                d >= period_ms || d < 0 // d < 0: the vehicle rebooted
            }
            (None, Some(_)) => true,
            _ => false,
        };
        let by_wall = match last_wall {
            Some(w) => w.elapsed().as_secs_f64() >= period_s,
            None => true,
        };
        by_vehicle || by_wall
    }

    /// Sends what is due: the GCS heartbeat and the keep-alive setpoint.
    async fn service(&mut self) -> Result<(), LinkError> {
        let now_ms = self.vehicle.time_boot_ms;
        if Self::due(
            self.cfg.heartbeat_period_s,
            self.hb_last_wall,
            self.hb_last_vehicle_ms,
            now_ms,
        ) && self.peer.is_locked()
        {
            self.send_heartbeat().await?;
            self.hb_last_wall = Some(Instant::now());
            self.hb_last_vehicle_ms = now_ms;
        }
        // A TIMESYNC request a wall second, stamped with our monotonic clock in ns: the
        // round trip is the loop's dead time (crate::link::timesync).
        if self.peer.is_locked() && self.ts_last.is_none_or(|t| t.elapsed() >= TIMESYNC_PERIOD) {
            let msg = self
                .timesync
                .request(self.ts_epoch.elapsed().as_nanos() as i64);
            self.send(&msg).await?;
            self.ts_last = Some(Instant::now());
        }
        if let Some(kind) = self.lockstep {
            if self.silent && self.vehicle.odometry_count > self.answered_odometry {
                let (sys, comp) = self.target();
                let msg = MavMessage::RC_CHANNELS_OVERRIDE(
                    mavlink::dialects::ardupilotmega::RC_CHANNELS_OVERRIDE_DATA {
                        target_system: sys,
                        target_component: comp,
                        chan1_raw: u16::MAX,
                        chan2_raw: u16::MAX,
                        chan3_raw: u16::MAX,
                        chan4_raw: u16::MAX,
                        chan5_raw: u16::MAX,
                        chan6_raw: u16::MAX,
                        chan7_raw: u16::MAX,
                        chan8_raw: u16::MAX,
                        ..Default::default()
                    },
                );
                self.send(&msg).await?;
                self.answered_odometry = self.vehicle.odometry_count;
            } else if self.vehicle.odometry_count > self.answered_odometry {
                let (kind, d) = self.keepalive.unwrap_or((kind, AxisDemand::NEUTRAL));
                self.send_setpoint(d, kind).await?;
            }
        } else if let Some((kind, d)) = self.keepalive
            && Self::due(
                self.cfg.keepalive_period_s,
                self.ka_last_wall,
                self.ka_last_vehicle_ms,
                now_ms,
            )
        {
            self.send_setpoint(d, kind).await?;
            self.ka_last_wall = Some(Instant::now());
            self.ka_last_vehicle_ms = now_ms;
        }
        Ok(())
    }

    fn next_service_wall(&self) -> Instant {
        let now = Instant::now();
        let hb = self
            .hb_last_wall
            .map(|w| w + Duration::from_secs_f64(self.cfg.heartbeat_period_s))
            .unwrap_or(now);
        match (self.keepalive, self.ka_last_wall) {
            (Some(_), Some(w)) => hb.min(w + Duration::from_secs_f64(self.cfg.keepalive_period_s)),
            (Some(_), None) => now,
            _ => hb,
        }
    }

    /// The next message from anyone, or `None` after `timeout`. Keeps heartbeats and
    /// keep-alive input flowing meanwhile; vehicle state is updated before returning.
    pub async fn recv(
        &mut self,
        timeout: Duration,
    ) -> Result<Option<(MavHeader, MavMessage)>, LinkError> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(m) = self.pending.pop_front() {
                return Ok(Some(m));
            }
            self.service().await?;
            let now = Instant::now();
            if now >= deadline {
                return Ok(None);
            }
            let wake = deadline.min(self.next_service_wall().max(now + Duration::from_millis(1)));
            let mut buf = std::mem::take(&mut self.buf);
            let r = tokio::time::timeout_at(wake, self.transport.recv_from(&mut buf)).await;
            match r {
                Err(_) => {}
                Ok(Ok((n, from))) => {
                    let rx = self
                        .rx_fd
                        .and_then(kernel_rx_time)
                        .unwrap_or_else(SystemTime::now);
                    self.ingest_at(&buf[..n], from, rx)
                }
                Ok(Err(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::ConnectionReset
                    ) =>
                {
                    debug!("recv: {e}");
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
                Ok(Err(source)) => {
                    self.buf = buf;
                    return Err(LinkError::Io {
                        endpoint: self.endpoint,
                        source,
                    });
                }
            }
            self.buf = buf;
        }
    }

    /// Decodes one datagram on its own (`mavedge::decode_datagram`), if it comes from the
    /// peer (or, before the lock, from anyone), and takes its frames into the state.
    #[cfg(test)]
    fn ingest(&mut self, datagram: &[u8], from: SocketAddr) {
        self.ingest_at(datagram, from, SystemTime::now())
    }

    /// [`Link::ingest`] of a datagram that arrived at `rx`.
    fn ingest_at(&mut self, datagram: &[u8], from: SocketAddr, rx: SystemTime) {
        let traffic = &mut self.stats.traffic;
        if datagram.len() > mavedge::MAX_DATAGRAM_LEN {
            traffic.datagrams_in += 1;
            traffic.oversize += 1;
            return;
        }
        if !self.peer.admits(from, traffic) {
            traffic.datagrams_in += 1;
            return;
        }
        let frames = mavedge::decode_datagram(datagram, traffic, self.signing.as_mut());
        let required = self.signing.as_ref().is_some_and(|s| s.required());
        for frame in frames {
            if let Some(t) = self.tlog.as_mut()
                && let Err(e) = t.write_frame(&frame.raw)
            {
                error!("writing the tlog failed: {e}");
            }
            let samples = self.vehicle.odometry_count;
            let heard = self
                .vehicle
                .observe(&frame.header, &frame.msg, self.cfg.vehicle_sysid);
            let now_ns = self.ts_epoch.elapsed().as_nanos() as i64;
            match (&frame.msg, heard) {
                (_, Heard::Other) => {}
                (MavMessage::TIMESYNC(ts), _) => {
                    self.timesync.on_timesync(ts, now_ns);
                }
                (MavMessage::LOCAL_POSITION_NED(p), _) if self.vehicle.odometry_count > samples => {
                    self.timesync.observe_sample_age(p.time_boot_ms, now_ns);
                    self.odometry_rx = Some(rx);
                }
                _ => {}
            }
            if heard == Heard::Found
                && self
                    .peer
                    .confirm(from, std::slice::from_ref(&frame), required)
            {
                info!(%from, "locked on the vehicle's address");
            }
            self.pending.push_back((frame.header, frame.msg));
        }
        // Bound memory if nobody consumes (the state is what matters).
        while self.pending.len() > 4096 {
            self.pending.pop_front();
        }
    }

    /// What the link saw when no vehicle was found, for the message: datagrams received,
    /// frames refused by signing, heartbeats sent (` (…)`, or empty).
    pub fn no_vehicle_hint(&self) -> String {
        let tr = &self.stats.traffic;
        let refused = tr.signing_rejected();
        if refused > 0 {
            format!(
                " ({refused} frames refused by signing: {} unsigned, {} with a bad \
                 signature, {} replayed; is the key the vehicle's?)",
                tr.unsigned_rejected, tr.bad_signature, tr.replayed
            )
        } else {
            match self.endpoint.kind {
                EndpointKind::UdpIn if tr.datagrams_in == 0 => {
                    " (nothing was received: is the vehicle sending to this port?)".to_string()
                }
                EndpointKind::UdpIn => format!(
                    " ({} datagrams seen, none a vehicle HEARTBEAT)",
                    tr.datagrams_in
                ),
                EndpointKind::UdpOut => format!(
                    " (sent {} heartbeats to {}; {} datagrams came back)",
                    self.stats.heartbeats_out, self.endpoint.addr, tr.datagrams_in
                ),
            }
        }
    }

    /// Waits (wall clock) for the vehicle's first HEARTBEAT; for `udpout` we send ours
    /// first so the vehicle learns where to send.
    pub async fn wait_vehicle(&mut self, timeout: Duration) -> Result<(), LinkError> {
        let start = Instant::now();
        while self.vehicle.heartbeats == 0 {
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                return Err(LinkError::NoVehicle {
                    endpoint: self.endpoint,
                    waited_s: timeout.as_secs_f64(),
                    hint: self.no_vehicle_hint(),
                });
            }
            self.recv(left).await?;
        }
        Ok(())
    }

    /// Pumps the link for `d` of wall time (state updates, heartbeats), discarding messages.
    /// In lockstep `d` is vehicle time (within a wall-clock bound of `d` + 5 s).
    pub async fn pump_for(&mut self, d: Duration) -> Result<(), LinkError> {
        let until_ms = self
            .lockstep
            .and(self.vehicle.time_boot_ms)
            .map(|t| t as u64 + d.as_millis() as u64);
        let end = Instant::now()
            + d
            + if until_ms.is_some() {
                Duration::from_secs(5)
            } else {
                Duration::ZERO
            };
        loop {
            let left = end.saturating_duration_since(Instant::now());
            if left.is_zero()
                || until_ms
                    .is_some_and(|u| self.vehicle.time_boot_ms.is_some_and(|t| t as u64 >= u))
            {
                return Ok(());
            }
            self.recv(left).await?;
        }
    }

    /// The counters for the report.
    pub fn stats(&self) -> LinkStats {
        LinkStats {
            statustexts_dropped: self.vehicle.statustexts_dropped,
            ..self.stats
        }
    }

    /// Flushes the telemetry log.
    pub fn flush(&mut self) {
        if let Some(t) = self.tlog.as_mut() {
            let _ = t.flush();
        }
    }
}

/// The kernel's receive time of the last datagram read from the UDP socket `fd`
/// (SIOCGSTAMPNS: what the socket layer stamped on arrival), so that a sample that waited in
/// the socket buffer while the loop was busy counts its wait. `None` where unsupported.
#[cfg(target_os = "linux")]
fn kernel_rx_time(fd: RawFd) -> Option<SystemTime> {
    // asm-generic/sockios.h: SIOCGSTAMPNS(_OLD), 64-bit timespec on 64-bit targets.
    const SIOCGSTAMPNS: libc::c_ulong = 0x8907;
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `fd` is the link's own open UDP socket (the transport outlives every call),
    // and the ioctl writes one timespec into `ts`.
    let r = unsafe { libc::ioctl(fd, SIOCGSTAMPNS as _, &mut ts as *mut libc::timespec) };
    if r != 0 || ts.tv_sec <= 0 {
        return None;
    }
    SystemTime::UNIX_EPOCH.checked_add(Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32))
}

#[cfg(not(target_os = "linux"))]
fn kernel_rx_time(_fd: RawFd) -> Option<SystemTime> {
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse_and_reject_clearly() {
        assert_eq!(
            "udpin:0.0.0.0:14550".parse::<Endpoint>().unwrap(),
            Endpoint::udpin("0.0.0.0:14550".parse().unwrap())
        );
        assert_eq!(
            "udp:0.0.0.0:14550".parse::<Endpoint>().unwrap(),
            Endpoint::udpin("0.0.0.0:14550".parse().unwrap())
        );
        assert_eq!(
            "udpout:127.0.0.1:14551".parse::<Endpoint>().unwrap(),
            Endpoint::udpout("127.0.0.1:14551".parse().unwrap())
        );
        let e = "tcp:1.2.3.4:5".parse::<Endpoint>().unwrap_err().to_string();
        assert!(e.contains("tcp"), "{e}");
        assert!("udpin".parse::<Endpoint>().is_err());
    }

    use mavedge::{MemoryTransport, SigningKey};
    use mavlink::dialects::ardupilotmega::LOCAL_POSITION_NED_DATA;

    const VEHICLE: &str = "10.0.0.2:14550";
    const STRANGER: &str = "10.0.0.66:14550";

    fn vehicle_heartbeat(armed: bool) -> MavMessage {
        crate::testkit::msg::heartbeat(armed, 2)
    }

    fn frame(msg: &MavMessage, seq: u8, signing: Option<&mut Signing>) -> Vec<u8> {
        let mut out = Vec::new();
        let header = MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: seq,
        };
        mavedge::encode(header, msg, signing, &mut out);
        out
    }

    fn udpin_link() -> (Link<MemoryTransport>, MemoryTransport) {
        let ours: SocketAddr = "10.0.0.1:14550".parse().unwrap();
        let (a, b) = MemoryTransport::pair(ours, VEHICLE.parse().unwrap(), 64);
        let link = Link::with_transport(a, Endpoint::udpin(ours), LinkConfig::default(), None);
        (link, b)
    }

    fn odometry(t: u32, x: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            x,
            ..Default::default()
        })
    }

    /// The hijack of issue 11: one datagram from a stranger using the vehicle's system id
    /// used to redirect our commands. Now the lock holds and the stranger is only counted.
    #[tokio::test]
    async fn udpin_keeps_the_vehicle_it_locked_on() {
        let (mut link, vehicle) = udpin_link();
        let inject = link.transport.injector();
        // Garbage first: it neither locks nor stalls what follows.
        inject
            .send_from(STRANGER.parse().unwrap(), &[0xFD, 9, 0, 0])
            .unwrap();
        vehicle
            .send_to(
                &frame(&vehicle_heartbeat(false), 0, None),
                "0.0.0.0:0".parse().unwrap(),
            )
            .unwrap();
        link.wait_vehicle(Duration::from_secs(2)).await.unwrap();
        assert_eq!(link.peer(), Some(VEHICLE.parse().unwrap()));
        // The stranger forges an armed HEARTBEAT and odometry as system 1.
        for (i, m) in [vehicle_heartbeat(true), odometry(500, 42.0)]
            .iter()
            .enumerate()
        {
            inject
                .send_from(STRANGER.parse().unwrap(), &frame(m, i as u8, None))
                .unwrap();
        }
        vehicle
            .send_to(
                &frame(&odometry(100, 1.0), 2, None),
                "0.0.0.0:0".parse().unwrap(),
            )
            .unwrap();
        link.pump_for(Duration::from_millis(200)).await.unwrap();
        assert_eq!(link.peer(), Some(VEHICLE.parse().unwrap()), "peer hijacked");
        assert!(!link.vehicle.armed, "a forged HEARTBEAT armed our view");
        assert_eq!(link.vehicle.odometry.unwrap().pos_ned_m[0], 1.0);
        assert_eq!(link.stats.traffic.foreign_peer, 2);
        assert!(link.stats.traffic.garbage_datagrams >= 1);
    }

    /// With a key, telemetry that is unsigned or signed with another key is ignored; the
    /// vehicle's signed frames are taken and what we send is signed.
    #[tokio::test]
    async fn with_signing_only_signed_telemetry_counts() {
        let key = SigningKey::from_passphrase("reef survey");
        let (mut link, vehicle) = udpin_link();
        link.set_signing(Signing::new(key.clone(), 0, true));
        let mut theirs = Signing::new(key.clone(), 1, true);
        let mut wrong = Signing::new(SigningKey::from_passphrase("guess"), 1, true);
        let to: SocketAddr = "0.0.0.0:0".parse().unwrap();
        // Unsigned and wrongly signed HEARTBEATs: no vehicle, no lock.
        vehicle
            .send_to(&frame(&vehicle_heartbeat(false), 0, None), to)
            .unwrap();
        vehicle
            .send_to(&frame(&vehicle_heartbeat(false), 1, Some(&mut wrong)), to)
            .unwrap();
        assert!(link.wait_vehicle(Duration::from_millis(300)).await.is_err());
        assert_eq!(link.peer(), None);
        assert_eq!(link.stats.traffic.unsigned_rejected, 1);
        assert_eq!(link.stats.traffic.bad_signature, 1);
        vehicle
            .send_to(&frame(&vehicle_heartbeat(false), 2, Some(&mut theirs)), to)
            .unwrap();
        link.wait_vehicle(Duration::from_secs(2)).await.unwrap();
        // Unsigned odometry from the vehicle's own address is ignored too.
        vehicle
            .send_to(&frame(&odometry(100, 7.0), 3, None), to)
            .unwrap();
        vehicle
            .send_to(&frame(&odometry(200, 2.0), 4, Some(&mut theirs)), to)
            .unwrap();
        link.pump_for(Duration::from_millis(200)).await.unwrap();
        assert_eq!(link.vehicle.odometry_count, 1);
        assert_eq!(link.vehicle.odometry.unwrap().pos_ned_m[0], 2.0);
        // Our heartbeat went out signed: the vehicle's check accepts it.
        let mut buf = vec![0u8; 512];
        let (n, _) = vehicle.recv_from(&mut buf).await.unwrap();
        let mut c = TrafficCounters::default();
        let got = mavedge::decode_datagram(&buf[..n], &mut c, Some(&mut theirs));
        assert_eq!(got.len(), 1, "{c:?}");
        assert!(got[0].signed);
    }

    /// Fuzz of the companion's receive path (edge decode + vehicle-state machine): random
    /// bytes, truncated and mutated frames, v1 frames, other systems. No panic, bounded
    /// memory, and the valid odometry that follows is still taken. CI runs 256 cases; the
    /// long run is `PROPTEST_CASES=1000000 cargo test --release -p companion --lib
    /// receive_path_survives`.
    mod fuzz {
        use super::*;
        use mavlink::dialects::ardupilotmega::{
            COMMAND_ACK_DATA, MavCmd, MavResult, MavSeverity, PARAM_VALUE_DATA, STATUSTEXT_DATA,
        };
        use proptest::prelude::*;

        #[allow(clippy::needless_update)] // fields differ with mav2-message-extensions
        fn message(kind: u8, n: u32) -> MavMessage {
            match kind % 5 {
                0 => vehicle_heartbeat(n.is_multiple_of(2)),
                1 => odometry(n, n as f32),
                2 => MavMessage::STATUSTEXT(STATUSTEXT_DATA {
                    severity: MavSeverity::MAV_SEVERITY_INFO,
                    text: "x".into(),
                    ..Default::default()
                }),
                3 => MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
                    command: MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    result: MavResult::MAV_RESULT_ACCEPTED,
                    ..Default::default()
                }),
                _ => MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
                    param_value: n as f32,
                    param_id: "MOT_DZ_PWM".into(),
                    ..Default::default()
                }),
            }
        }

        /// One hostile datagram: (what, message kind, sysid, cut, flip position, flip mask).
        fn datagram(
            what: u8,
            kind: u8,
            sysid: u8,
            cut: usize,
            at: usize,
            mask: u8,
            bytes: &[u8],
        ) -> Vec<u8> {
            let header = MavHeader {
                system_id: sysid as u32,
                component_id: 1,
                sequence: kind,
            };
            let mut v = Vec::new();
            match what % 5 {
                0 => return bytes.to_vec(),
                1 => mavedge::encode_v1(header, &message(kind, cut as u32), &mut v),
                _ => mavedge::encode(header, &message(kind, cut as u32), None, &mut v),
            }
            match what % 5 {
                3 if !v.is_empty() => v.truncate(cut % v.len()),
                4 if !v.is_empty() => {
                    let i = at % v.len();
                    v[i] ^= mask.max(1);
                }
                _ => {}
            }
            v
        }

        /// The shared regression corpus (mavedge/fuzz-corpus) through the companion's side:
        /// nothing in it panics, and the valid odometry after each file is still taken.
        #[test]
        fn receive_path_replays_the_corpus() {
            let dir =
                std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../mavedge/fuzz-corpus");
            let mut files: Vec<_> = std::fs::read_dir(&dir)
                .unwrap()
                .map(|e| e.unwrap().path())
                .filter(|p| p.extension().is_some_and(|x| x == "bin"))
                .collect();
            files.sort();
            assert!(files.len() >= 10, "corpus at {}", dir.display());
            let (mut link, _vehicle) = udpin_link();
            let from: SocketAddr = VEHICLE.parse().unwrap();
            link.ingest(&frame(&vehicle_heartbeat(false), 0, None), from);
            for (k, f) in files.iter().enumerate() {
                let bytes = std::fs::read(f).unwrap();
                link.ingest(&bytes, from);
                let t = 1000 * (k as u32 + 1);
                link.ingest(&frame(&odometry(t, k as f32), 1, None), from);
                assert_eq!(
                    link.vehicle.odometry.map(|o| o.time_boot_ms),
                    Some(t),
                    "after {}",
                    f.display()
                );
            }
        }

        proptest! {
            #![proptest_config(ProptestConfig {
                cases: std::env::var("PROPTEST_CASES").ok().and_then(|s| s.parse().ok()).unwrap_or(256),
                failure_persistence: None,
                ..ProptestConfig::default()
            })]
            #[test]
            fn receive_path_survives(
                input in proptest::collection::vec(
                    (any::<u8>(), any::<u8>(), prop_oneof![Just(1u8), any::<u8>()], any::<usize>(), any::<usize>(), any::<u8>(),
                     proptest::collection::vec(any::<u8>(), 0..300)),
                    0..40),
            ) {
                let (mut link, _vehicle) = udpin_link();
                let from: SocketAddr = VEHICLE.parse().unwrap();
                link.ingest(&frame(&vehicle_heartbeat(false), 0, None), from);
                prop_assert!(link.vehicle.sysid == Some(1));
                for (what, kind, sysid, cut, at, mask, bytes) in &input {
                    let d = datagram(*what, *kind, *sysid, *cut, *at, *mask, bytes);
                    link.ingest(&d, from);
                }
                prop_assert!(link.vehicle.statustexts.len() <= MAX_STATUSTEXTS);
                prop_assert!(link.vehicle.acks.len() <= MAX_PENDING_ACKS);
                prop_assert!(link.pending.len() <= 4096);
                let before = link.vehicle.odometry_count;
                let next = link.vehicle.odometry.map_or(1, |o| o.time_boot_ms.wrapping_add(1));
                link.ingest(&frame(&odometry(next, 3.5), 9, None), from);
                prop_assert_eq!(link.vehicle.odometry_count, before + 1);
                prop_assert_eq!(link.vehicle.odometry.unwrap().pos_ned_m[0], 3.5);
            }
        }
    }
}
