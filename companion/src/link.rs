//! The vehicle connection: MAVLink 2 over UDP to an ArduSub vehicle (real BlueROV2 via
//! BlueOS, ArduSub SITL, or our emulator), and what we know of the vehicle's state.
//!
//! We own the UDP socket and parse each datagram on its own (a stream parser over
//! datagrams can stall for seconds on one truncated frame, reference A6), log every frame
//! in both directions to the .tlog, and keep our GCS heartbeat (and, while asked, neutral
//! pilot input) going on the *vehicle's* clock, so ArduSub's 3 s pilot-input and 5 s GCS
//! failsafes never fire at any emulator speed-up. A wall-clock fallback keeps the
//! heartbeat alive before the vehicle clock is known.

use crate::tlog::Tlog;
use mavlink::dialects::ardupilotmega::{
    COMMAND_ACK_DATA, COMMAND_LONG_DATA, HEARTBEAT_DATA, MANUAL_CONTROL_DATA, MavAutopilot, MavCmd,
    MavMessage, MavModeFlag, MavResult, MavState, MavType, RC_CHANNELS_OVERRIDE_DATA,
};
use mavlink::{MavHeader, MavlinkReader, Message};
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::fmt;
use std::net::SocketAddr;
use std::str::FromStr;
use std::time::Duration;
use tokio::net::UdpSocket;
use tokio::time::Instant;
use tracing::{debug, error, info, warn};

/// ArduSub flight-mode numbers (HEARTBEAT `custom_mode`), matched only here.
pub mod mode {
    pub const STABILIZE: u32 = 0;
    pub const ALT_HOLD: u32 = 2;
    pub const MANUAL: u32 = 19;

    pub fn name(mode: u32) -> String {
        match mode {
            0 => "STABILIZE".into(),
            1 => "ACRO".into(),
            2 => "ALT_HOLD".into(),
            3 => "AUTO".into(),
            4 => "GUIDED".into(),
            7 => "CIRCLE".into(),
            9 => "SURFACE".into(),
            16 => "POSHOLD".into(),
            19 => "MANUAL".into(),
            20 => "MOTOR_DETECT".into(),
            21 => "SURFTRAK".into(),
            other => format!("mode {other}"),
        }
    }
}

/// Message ids we request streams for.
pub const MSG_ID_LOCAL_POSITION_NED: u32 = 32;
pub const MSG_ID_ATTITUDE: u32 = 30;

/// Where the vehicle is: `udpin:ADDR:PORT` (we listen; ArduSub SITL and BlueOS send to
/// 14550) or `udpout:HOST:PORT` (we send first).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Endpoint {
    UdpIn(SocketAddr),
    UdpOut(SocketAddr),
}

impl FromStr for Endpoint {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (kind, addr) = s.split_once(':').ok_or_else(|| {
            format!("endpoint '{s}': expected udpin:ADDR:PORT or udpout:HOST:PORT")
        })?;
        let resolve = |a: &str| -> Result<SocketAddr, String> {
            use std::net::ToSocketAddrs;
            a.to_socket_addrs()
                .map_err(|e| format!("endpoint '{s}': cannot resolve '{a}': {e}"))?
                .next()
                .ok_or_else(|| format!("endpoint '{s}': '{a}' resolves to no address"))
        };
        match kind {
            "udpin" | "udp" => Ok(Endpoint::UdpIn(resolve(addr)?)),
            "udpout" => Ok(Endpoint::UdpOut(resolve(addr)?)),
            other => Err(format!(
                "endpoint '{s}': unsupported transport '{other}' (use udpin: or udpout:)"
            )),
        }
    }
}

impl fmt::Display for Endpoint {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Endpoint::UdpIn(a) => write!(f, "udpin:{a}"),
            Endpoint::UdpOut(a) => write!(f, "udpout:{a}"),
        }
    }
}

/// How we identify ourselves and pace our keep-alive traffic.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// Our system id: ArduSub accepts pilot input only from `SYSID_MYGCS` (default 255).
    pub gcs_sysid: u8,
    /// Our component id (190 = MAV_COMP_ID_MISSIONPLANNER, what QGroundControl uses).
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
            gcs_compid: 190,
            vehicle_sysid: None,
            heartbeat_period_s: 1.0,
            keepalive_period_s: 0.1,
            assumed_pilot_gain: 0.5,
        }
    }
}

/// One LOCAL_POSITION_NED sample: the vehicle's own estimate in its local NED frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Odometry {
    pub time_boot_ms: u32,
    pub pos_ned_m: [f64; 3],
    pub vel_ned_mps: [f64; 3],
}

/// A STATUSTEXT from the vehicle.
#[derive(Debug, Clone, Serialize)]
pub struct StatusText {
    pub time_boot_ms: Option<u32>,
    pub severity: u8,
    pub text: String,
}

/// What we know of the vehicle, updated from every frame it sends.
#[derive(Debug, Clone, Default)]
pub struct VehicleState {
    pub sysid: Option<u8>,
    pub compid: Option<u8>,
    pub mavtype: Option<MavType>,
    pub custom_mode: Option<u32>,
    pub armed: bool,
    pub system_status: Option<MavState>,
    pub heartbeats: u64,
    /// Wall time of the last vehicle HEARTBEAT (the link failsafe is timed on the wall clock).
    pub last_heartbeat: Option<Instant>,
    /// Latest vehicle clock (`time_boot_ms` of any timed message).
    pub time_boot_ms: Option<u32>,
    pub odometry: Option<Odometry>,
    pub odometry_count: u64,
    pub last_odometry: Option<Instant>,
    /// Latest ATTITUDE yaw, radians (NED: 0 = north, positive clockwise seen from above).
    pub yaw_rad: Option<f64>,
    pub attitude_count: u64,
    /// NAMED_VALUE_FLOAT "PilotGain": ArduSub scales MANUAL_CONTROL by it.
    pub pilot_gain: Option<f64>,
    pub statustexts: Vec<StatusText>,
}

impl VehicleState {
    pub fn mode_name(&self) -> String {
        self.custom_mode
            .map(mode::name)
            .unwrap_or_else(|| "unknown".into())
    }
}

/// Counters for the report.
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct LinkStats {
    pub datagrams_in: u64,
    pub frames_in: u64,
    pub frames_out: u64,
    pub datagrams_without_frame: u64,
    pub heartbeats_out: u64,
    /// STATUSTEXTs dropped beyond [`MAX_STATUSTEXTS`].
    pub statustexts_dropped: u64,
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

/// A normalised pilot demand: 1.0 = full authority of the axis (1900 µs on the RC channel).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Setpoint {
    /// Forward (surge), body frame.
    pub surge: f64,
    /// Right (sway), body frame.
    pub sway: f64,
    /// Up (+) / down (−) throttle; 0 holds depth in ALT_HOLD.
    pub heave: f64,
}

impl Setpoint {
    pub const NEUTRAL: Setpoint = Setpoint {
        surge: 0.0,
        sway: 0.0,
        heave: 0.0,
    };
}

/// Which MAVLink message carries the setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum, Default)]
#[serde(rename_all = "kebab-case")]
pub enum SetpointKind {
    /// MANUAL_CONTROL, scaled by the vehicle's pilot gain so the vehicle receives exactly τ.
    #[default]
    ManualControl,
    /// RC_CHANNELS_OVERRIDE, ch5 forward, ch6 lateral, ch3 throttle at 1500 + 400·τ µs.
    RcOverride,
}

/// The MANUAL_CONTROL stick value that makes ArduSub (channel = 1500 + x·0.4·gain) output
/// 1500 + 400·`tau` µs, and whether it had to be clipped to ±1000.
pub fn stick_from_tau(tau: f64, pilot_gain: f64) -> (i16, bool) {
    let x = 1000.0 * tau / pilot_gain.max(1e-3);
    let clipped = x.abs() > 1000.0 + 1e-9;
    (x.clamp(-1000.0, 1000.0).round() as i16, clipped)
}

/// MANUAL_CONTROL throttle: ch3 = 1500 + 0.8·gain·(z − 500), so z = 500 + 500·heave/gain.
pub fn throttle_from_heave(heave: f64, pilot_gain: f64) -> i16 {
    (500.0 + 500.0 * heave / pilot_gain.max(1e-3))
        .clamp(0.0, 1000.0)
        .round() as i16
}

/// RC channel pulse width for a normalised demand.
pub fn pwm_from_tau(tau: f64) -> u16 {
    (1500.0 + 400.0 * tau.clamp(-1.0, 1.0)).round() as u16
}

/// Encodes a setpoint for vehicle `target`; the flag says a demand was clipped.
// `..Default::default()` keeps this compiling with mavlink's `mav2-message-extensions`.
#[allow(clippy::needless_update)]
pub fn encode_setpoint(
    sp: Setpoint,
    kind: SetpointKind,
    pilot_gain: f64,
    target_system: u8,
    target_component: u8,
) -> (MavMessage, bool) {
    match kind {
        SetpointKind::ManualControl => {
            let (x, cx) = stick_from_tau(sp.surge, pilot_gain);
            let (y, cy) = stick_from_tau(sp.sway, pilot_gain);
            let msg = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
                x,
                y,
                z: throttle_from_heave(sp.heave, pilot_gain),
                r: 0,
                buttons: 0,
                target: target_system,
                ..Default::default()
            });
            (msg, cx || cy)
        }
        SetpointKind::RcOverride => {
            let clipped = sp.surge.abs() > 1.0 || sp.sway.abs() > 1.0;
            let msg = MavMessage::RC_CHANNELS_OVERRIDE(RC_CHANNELS_OVERRIDE_DATA {
                chan1_raw: 1500,                   // pitch
                chan2_raw: 1500,                   // roll
                chan3_raw: pwm_from_tau(sp.heave), // throttle
                chan4_raw: 1500,                   // yaw
                chan5_raw: pwm_from_tau(sp.surge), // forward
                chan6_raw: pwm_from_tau(sp.sway),  // lateral
                chan7_raw: u16::MAX,               // camera pan: no change
                chan8_raw: u16::MAX,               // camera tilt: no change
                target_system,
                target_component,
                ..Default::default()
            });
            (msg, clipped)
        }
    }
}

/// The HEARTBEAT of a ground station (MAV_TYPE_GCS), which ArduSub's GCS failsafe and
/// arming check wait for.
pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

/// Timed messages that carry the vehicle's clock.
fn time_boot_ms_of(msg: &MavMessage) -> Option<u32> {
    match msg {
        MavMessage::LOCAL_POSITION_NED(d) => Some(d.time_boot_ms),
        MavMessage::ATTITUDE(d) => Some(d.time_boot_ms),
        MavMessage::SYSTEM_TIME(d) => Some(d.time_boot_ms),
        MavMessage::NAMED_VALUE_FLOAT(d) => Some(d.time_boot_ms),
        MavMessage::GLOBAL_POSITION_INT(d) => Some(d.time_boot_ms),
        MavMessage::VFR_HUD(_) => None,
        MavMessage::SCALED_PRESSURE(d) => Some(d.time_boot_ms),
        MavMessage::AHRS2(_) => None,
        _ => None,
    }
}

/// STATUSTEXTs kept for the report (first half and latest half beyond this).
pub const MAX_STATUSTEXTS: usize = 256;
/// Unclaimed COMMAND_ACKs kept (oldest dropped): only the commands we wait for matter.
pub const MAX_PENDING_ACKS: usize = 32;

/// The connection: socket, peer, vehicle state, keep-alive schedule and telemetry log.
pub struct Link {
    socket: UdpSocket,
    endpoint: Endpoint,
    peer: Option<SocketAddr>,
    cfg: LinkConfig,
    seq: u8,
    pub vehicle: VehicleState,
    pub stats: LinkStats,
    tlog: Option<Tlog>,
    hb_last_wall: Option<Instant>,
    hb_last_vehicle_ms: Option<u32>,
    /// While set, a setpoint of this kind is streamed (neutral) on the keep-alive period.
    keepalive: Option<(SetpointKind, Setpoint)>,
    ka_last_wall: Option<Instant>,
    ka_last_vehicle_ms: Option<u32>,
    acks: VecDeque<COMMAND_ACK_DATA>,
    pending: VecDeque<(MavHeader, MavMessage)>,
    buf: Vec<u8>,
    warned_gain: bool,
    /// Lockstep with our emulator (crate::lockstep): every odometry sample is answered by
    /// exactly one setpoint, of this kind when nobody else sends one.
    lockstep: Option<SetpointKind>,
    /// `vehicle.odometry_count` when the last setpoint was sent.
    answered_odometry: u64,
    /// The link's round trips, from TIMESYNC requests every `TIMESYNC_PERIOD` of wall time.
    pub timesync: crate::timesync::TimeSync, // timesync
    ts_epoch: Instant,        // timesync
    ts_last: Option<Instant>, // timesync
}

/// Wall time between TIMESYNC requests. // timesync
pub const TIMESYNC_PERIOD: Duration = Duration::from_secs(1); // timesync

impl Link {
    /// Binds the socket. For `udpout` the peer is known at once; for `udpin` it is the
    /// source of the vehicle's first HEARTBEAT.
    pub async fn open(
        endpoint: Endpoint,
        cfg: LinkConfig,
        tlog: Option<Tlog>,
    ) -> Result<Link, LinkError> {
        let (bind, peer): (SocketAddr, _) = match endpoint {
            Endpoint::UdpIn(a) => (a, None),
            Endpoint::UdpOut(a) => {
                let any: SocketAddr = if a.is_ipv4() {
                    "0.0.0.0:0".parse().unwrap()
                } else {
                    "[::]:0".parse().unwrap()
                };
                (any, Some(a))
            }
        };
        let socket = UdpSocket::bind(bind)
            .await
            .map_err(|source| LinkError::Io { endpoint, source })?;
        info!(%endpoint, local = %socket.local_addr().map(|a| a.to_string()).unwrap_or_default(), "MAVLink link open");
        Ok(Link {
            socket,
            endpoint,
            peer,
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
            acks: VecDeque::new(),
            pending: VecDeque::new(),
            buf: vec![0u8; 65536],
            warned_gain: false,
            lockstep: None,
            answered_odometry: 0,
            timesync: Default::default(), // timesync
            ts_epoch: Instant::now(),     // timesync
            ts_last: None,                // timesync
        })
    }

    pub fn endpoint(&self) -> Endpoint {
        self.endpoint
    }

    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.socket.local_addr().ok()
    }

    pub fn config(&self) -> &LinkConfig {
        &self.cfg
    }

    pub fn tlog_mut(&mut self) -> Option<&mut Tlog> {
        self.tlog.as_mut()
    }

    /// The pilot gain the vehicle applies to MANUAL_CONTROL (reported or assumed).
    pub fn pilot_gain(&mut self) -> f64 {
        match self.vehicle.pilot_gain {
            Some(g) => g,
            None => {
                if !self.warned_gain {
                    warn!(
                        assumed = self.cfg.assumed_pilot_gain,
                        "vehicle has not reported NAMED_VALUE_FLOAT PilotGain; assuming JS_GAIN_DEFAULT"
                    );
                    self.warned_gain = true;
                }
                self.cfg.assumed_pilot_gain
            }
        }
    }

    /// Sends one message with our GCS header. Before a `udpin` peer is known nothing can be
    /// sent; that returns `Ok(false)`.
    pub async fn send(&mut self, msg: &MavMessage) -> Result<bool, LinkError> {
        let Some(peer) = self.peer else {
            return Ok(false);
        };
        let header = MavHeader {
            system_id: self.cfg.gcs_sysid as u32,
            component_id: self.cfg.gcs_compid,
            sequence: self.seq,
        };
        self.seq = self.seq.wrapping_add(1);
        let mut frame = Vec::with_capacity(64);
        mavlink::write_v2_msg(&mut frame, header, msg).expect("writing to a Vec cannot fail");
        if let Some(t) = self.tlog.as_mut()
            && let Err(e) = t.write_frame(&frame)
        {
            error!("writing the tlog failed: {e}");
        }
        match self.socket.send_to(&frame, peer).await {
            Ok(_) => {}
            // ICMP port unreachable from a peer that is not (yet) listening: not fatal.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::ConnectionRefused | std::io::ErrorKind::ConnectionReset
                ) =>
            {
                debug!("send to {peer}: {e}");
            }
            Err(source) => {
                return Err(LinkError::Io {
                    endpoint: self.endpoint,
                    source,
                });
            }
        }
        self.stats.frames_out += 1;
        Ok(true)
    }

    /// Sends a setpoint to the vehicle, scaled for MANUAL_CONTROL by its pilot gain.
    /// Returns whether a demand had to be clipped to what the message can carry.
    pub async fn send_setpoint(
        &mut self,
        sp: Setpoint,
        kind: SetpointKind,
    ) -> Result<bool, LinkError> {
        let gain = self.pilot_gain();
        let (msg, clipped) = encode_setpoint(
            sp,
            kind,
            gain,
            self.vehicle.sysid.unwrap_or(1),
            self.vehicle.compid.unwrap_or(1),
        );
        self.send(&msg).await?;
        self.answered_odometry = self.vehicle.odometry_count;
        Ok(clipped)
    }

    /// Lockstep on (`Some(kind)`, after crate::lockstep::announce) or off. While on, the
    /// keep-alive setpoint (else neutral of `kind`) answers each odometry sample that no
    /// other setpoint answered, instead of following a timer, and `pump_for` counts
    /// vehicle time: the vehicle's clock advances only as we answer.
    pub fn set_lockstep(&mut self, kind: Option<SetpointKind>) {
        self.lockstep = kind;
    }

    pub fn in_lockstep(&self) -> bool {
        self.lockstep.is_some()
    }

    /// Stream neutral input of `kind` on the keep-alive period (armed but not yet flying),
    /// or stop it with `None`.
    pub fn set_keepalive(&mut self, kind: Option<SetpointKind>) {
        self.keepalive = kind.map(|k| (k, Setpoint::NEUTRAL));
    }

    /// Stream `sp` on the keep-alive period (used for the dive).
    pub fn set_keepalive_setpoint(&mut self, kind: SetpointKind, sp: Setpoint) {
        self.keepalive = Some((kind, sp));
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
        ) && self.peer.is_some()
        {
            self.send_heartbeat().await?;
            self.hb_last_wall = Some(Instant::now());
            self.hb_last_vehicle_ms = now_ms;
        }
        // timesync: a request a wall second, stamped with our monotonic clock in ns.
        if self.peer.is_some() && self.ts_last.is_none_or(|t| t.elapsed() >= TIMESYNC_PERIOD) {
            let msg = self
                .timesync
                .request(self.ts_epoch.elapsed().as_nanos() as i64);
            self.send(&msg).await?;
            self.ts_last = Some(Instant::now());
        }
        if let Some(kind) = self.lockstep {
            if self.vehicle.odometry_count > self.answered_odometry {
                let (kind, sp) = self.keepalive.unwrap_or((kind, Setpoint::NEUTRAL));
                self.send_setpoint(sp, kind).await?;
            }
        } else if let Some((kind, sp)) = self.keepalive
            && Self::due(
                self.cfg.keepalive_period_s,
                self.ka_last_wall,
                self.ka_last_vehicle_ms,
                now_ms,
            )
        {
            self.send_setpoint(sp, kind).await?;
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
            let r = tokio::time::timeout_at(wake, self.socket.recv_from(&mut buf)).await;
            match r {
                Err(_) => {}
                Ok(Ok((n, from))) => self.ingest(&buf[..n], from),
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

    /// Parses one datagram on its own, frame by frame.
    fn ingest(&mut self, datagram: &[u8], from: SocketAddr) {
        self.stats.datagrams_in += 1;
        let mut reader = MavlinkReader::new(datagram);
        let mut any = false;
        while let Ok(raw) = reader.read_any_raw_message::<MavMessage>() {
            let (bytes, version) = match &raw {
                mavlink::MAVLinkMessageRaw::V1(r) => (r.raw_bytes(), mavlink::MavlinkVersion::V1),
                mavlink::MAVLinkMessageRaw::V2(r) => (r.raw_bytes(), mavlink::MavlinkVersion::V2),
            };
            let msg = match MavMessage::parse(version, raw.message_id(), raw.payload()) {
                Ok(m) => m,
                Err(e) => {
                    debug!("undecodable frame id {}: {e:?}", raw.message_id());
                    continue;
                }
            };
            any = true;
            self.stats.frames_in += 1;
            if let Some(t) = self.tlog.as_mut()
                && let Err(e) = t.write_frame(bytes)
            {
                error!("writing the tlog failed: {e}");
            }
            let header = MavHeader {
                system_id: raw.system_id(),
                component_id: raw.component_id(),
                sequence: raw.sequence(),
            };
            self.update_state(&header, &msg, from);
            self.pending.push_back((header, msg));
        }
        if !any {
            self.stats.datagrams_without_frame += 1;
        }
        // Bound memory if nobody consumes (the state is what matters).
        while self.pending.len() > 4096 {
            self.pending.pop_front();
        }
    }

    fn is_vehicle(&self, header: &MavHeader) -> bool {
        self.vehicle.sysid.map(|s| s as u32) == Some(header.system_id)
    }

    fn update_state(&mut self, header: &MavHeader, msg: &MavMessage, from: SocketAddr) {
        if let MavMessage::HEARTBEAT(hb) = msg {
            let is_vehicle_type = hb.mavtype != MavType::MAV_TYPE_GCS
                && hb.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID;
            let wanted = self
                .cfg
                .vehicle_sysid
                .is_none_or(|s| s as u32 == header.system_id);
            if self.vehicle.sysid.is_none() && is_vehicle_type && wanted {
                self.vehicle.sysid = Some(header.system_id as u8);
                self.vehicle.compid = Some(header.component_id);
                self.vehicle.mavtype = Some(hb.mavtype);
                info!(
                    sysid = header.system_id,
                    compid = header.component_id,
                    mavtype = ?hb.mavtype,
                    autopilot = ?hb.autopilot,
                    %from,
                    "vehicle found"
                );
            }
        }
        if !self.is_vehicle(header) {
            return;
        }
        if matches!(self.endpoint, Endpoint::UdpIn(_)) && self.peer != Some(from) {
            if self.peer.is_some() {
                info!(%from, "vehicle now sends from a new address");
            }
            self.peer = Some(from);
        }
        if let Some(t) = time_boot_ms_of(msg) {
            self.vehicle.time_boot_ms = Some(t);
        }
        match msg {
            MavMessage::HEARTBEAT(hb)
                if header.component_id == self.vehicle.compid.unwrap_or(1) =>
            {
                let armed = hb
                    .base_mode
                    .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if self.vehicle.heartbeats > 0 && armed != self.vehicle.armed {
                    info!(
                        armed,
                        "vehicle {}",
                        if armed { "armed" } else { "disarmed" }
                    );
                }
                if self
                    .vehicle
                    .custom_mode
                    .is_some_and(|m| m != hb.custom_mode)
                {
                    info!(mode = %mode::name(hb.custom_mode), "vehicle mode changed");
                }
                self.vehicle.armed = armed;
                self.vehicle.custom_mode = Some(hb.custom_mode);
                self.vehicle.system_status = Some(hb.system_status);
                self.vehicle.heartbeats += 1;
                self.vehicle.last_heartbeat = Some(Instant::now());
            }
            MavMessage::LOCAL_POSITION_NED(p) => {
                // A repeated sample (our emulator sends a held one again) is not a new one.
                if self
                    .vehicle
                    .odometry
                    .is_some_and(|o| o.time_boot_ms == p.time_boot_ms)
                {
                    return;
                }
                self.vehicle.odometry = Some(Odometry {
                    time_boot_ms: p.time_boot_ms,
                    pos_ned_m: [p.x as f64, p.y as f64, p.z as f64],
                    vel_ned_mps: [p.vx as f64, p.vy as f64, p.vz as f64],
                });
                self.vehicle.odometry_count += 1;
                self.vehicle.last_odometry = Some(Instant::now());
                let now_ns = self.ts_epoch.elapsed().as_nanos() as i64; // timesync
                self.timesync.observe_sample_age(p.time_boot_ms, now_ns); // timesync
            }
            MavMessage::ATTITUDE(a) => {
                self.vehicle.yaw_rad = Some(a.yaw as f64);
                self.vehicle.attitude_count += 1;
            }
            MavMessage::NAMED_VALUE_FLOAT(nv)
                if nv.name.to_str().map(|s| s.trim()) == Ok("PilotGain") =>
            {
                let g = nv.value as f64;
                if self
                    .vehicle
                    .pilot_gain
                    .is_none_or(|old| (old - g).abs() > 1e-6)
                {
                    info!(pilot_gain = g, "vehicle pilot gain");
                }
                self.vehicle.pilot_gain = Some(g);
            }
            MavMessage::STATUSTEXT(st) => {
                let text = st.text.to_str().unwrap_or("").trim_end().to_string();
                let severity = st.severity as u8;
                if severity <= 3 {
                    warn!(severity, "vehicle: {text}");
                } else {
                    info!(severity, "vehicle: {text}");
                }
                // Bounded: a chatty or hostile vehicle must not grow memory without end;
                // the first messages (boot, arming) and the latest are what a report needs.
                if self.vehicle.statustexts.len() >= MAX_STATUSTEXTS {
                    self.vehicle.statustexts.remove(MAX_STATUSTEXTS / 2);
                    self.stats.statustexts_dropped += 1;
                }
                self.vehicle.statustexts.push(StatusText {
                    time_boot_ms: self.vehicle.time_boot_ms,
                    severity,
                    text,
                });
            }
            MavMessage::TIMESYNC(t) => {
                // timesync
                let now_ns = self.ts_epoch.elapsed().as_nanos() as i64;
                self.timesync.on_timesync(t, now_ns);
            }
            MavMessage::COMMAND_ACK(ack) => {
                debug!(command = ?ack.command, result = ?ack.result, "COMMAND_ACK");
                if self.acks.len() >= MAX_PENDING_ACKS {
                    self.acks.pop_front();
                }
                self.acks.push_back(ack.clone());
            }
            _ => {}
        }
    }

    /// Waits (wall clock) for the vehicle's first HEARTBEAT; for `udpout` we send ours
    /// first so the vehicle learns where to send.
    pub async fn wait_vehicle(&mut self, timeout: Duration) -> Result<(), LinkError> {
        let start = Instant::now();
        while self.vehicle.heartbeats == 0 {
            let left = timeout.saturating_sub(start.elapsed());
            if left.is_zero() {
                let hint = match self.endpoint {
                    Endpoint::UdpIn(_) => format!(
                        " (nothing was received: is the vehicle sending to this port? {} datagrams seen)",
                        self.stats.datagrams_in
                    ),
                    Endpoint::UdpOut(a) => format!(
                        " (sent {} heartbeats to {a}; {} datagrams came back)",
                        self.stats.heartbeats_out, self.stats.datagrams_in
                    ),
                };
                return Err(LinkError::NoVehicle {
                    endpoint: self.endpoint,
                    waited_s: timeout.as_secs_f64(),
                    hint,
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

    /// Sends COMMAND_LONG and waits for its COMMAND_ACK, retrying (with the confirmation
    /// counter raised) when none comes within `wait_each`.
    pub async fn command(
        &mut self,
        command: MavCmd,
        params: [f32; 7],
        attempts: u32,
        wait_each: Duration,
    ) -> Result<MavResult, LinkError> {
        self.acks.retain(|a| a.command != command);
        for attempt in 0..attempts {
            let msg = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: params[0],
                param2: params[1],
                param3: params[2],
                param4: params[3],
                param5: params[4],
                param6: params[5],
                param7: params[6],
                command,
                target_system: self.vehicle.sysid.unwrap_or(1),
                target_component: self.vehicle.compid.unwrap_or(1),
                confirmation: attempt.min(255) as u8,
            });
            self.send(&msg).await?;
            let end = Instant::now() + wait_each;
            loop {
                if let Some(i) = self.acks.iter().position(|a| a.command == command) {
                    let ack = self.acks.remove(i).unwrap();
                    return Ok(ack.result);
                }
                let left = end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                self.recv(left).await?;
            }
            debug!(?command, attempt, "no COMMAND_ACK yet, retrying");
        }
        Err(LinkError::NoAck { command, attempts })
    }

    /// Reads one vehicle parameter by name (PARAM_REQUEST_READ, twice within `timeout`);
    /// `None` when the vehicle does not answer, as ArduPilot does for a name it lacks.
    pub async fn read_param(
        &mut self,
        name: &str,
        timeout: Duration,
    ) -> Result<Option<f32>, LinkError> {
        let msg = MavMessage::PARAM_REQUEST_READ(
            mavlink::dialects::ardupilotmega::PARAM_REQUEST_READ_DATA {
                param_index: -1,
                target_system: self.vehicle.sysid.unwrap_or(1),
                target_component: self.vehicle.compid.unwrap_or(1),
                param_id: name.into(),
            },
        );
        for _ in 0..2 {
            self.send(&msg).await?;
            let end = Instant::now() + timeout / 2;
            loop {
                let left = end.saturating_duration_since(Instant::now());
                if left.is_zero() {
                    break;
                }
                if let Some((h, MavMessage::PARAM_VALUE(v))) = self.recv(left).await?
                    && self.is_vehicle(&h)
                    && v.param_id.to_str().is_ok_and(|id| id == name)
                {
                    return Ok(Some(v.param_value));
                }
            }
        }
        Ok(None)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL for one message id at `hz`.
    pub async fn set_message_interval(&mut self, msg_id: u32, hz: f64) -> Result<(), LinkError> {
        let interval_us = (1e6 / hz).round() as f32;
        let r = self
            .command(
                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL,
                [msg_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0],
                3,
                Duration::from_secs(1),
            )
            .await?;
        if r != MavResult::MAV_RESULT_ACCEPTED {
            return Err(LinkError::Refused(format!(
                "vehicle answered {r:?} to SET_MESSAGE_INTERVAL for message {msg_id} at {hz} Hz"
            )));
        }
        info!(msg_id, hz, "message interval accepted");
        Ok(())
    }

    /// Sets an ArduSub mode (MAV_CMD_DO_SET_MODE, custom mode) and waits for a HEARTBEAT
    /// that shows it.
    pub async fn set_mode(&mut self, custom_mode: u32, timeout: Duration) -> Result<(), LinkError> {
        let start = Instant::now();
        let mut last = None;
        while start.elapsed() < timeout {
            let r = self
                .command(
                    MavCmd::MAV_CMD_DO_SET_MODE,
                    [1.0, custom_mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
                    3,
                    Duration::from_secs(1),
                )
                .await;
            match r {
                Ok(MavResult::MAV_RESULT_ACCEPTED) => {
                    let seen_at = Instant::now();
                    while seen_at.elapsed() < Duration::from_secs(3) {
                        if self.vehicle.custom_mode == Some(custom_mode) {
                            info!(mode = %mode::name(custom_mode), "mode set");
                            return Ok(());
                        }
                        self.recv(Duration::from_millis(100)).await?;
                    }
                    last = Some("accepted, but no HEARTBEAT showed the mode".to_string());
                }
                Ok(other) => {
                    last = Some(format!("{other:?}"));
                    self.pump_for(Duration::from_millis(500)).await?;
                }
                Err(LinkError::NoAck { .. }) => last = Some("no COMMAND_ACK".into()),
                Err(e) => return Err(e),
            }
        }
        Err(LinkError::Refused(format!(
            "vehicle did not enter {} within {:.0} s (last answer: {})",
            mode::name(custom_mode),
            timeout.as_secs_f64(),
            last.unwrap_or_else(|| "none".into())
        )))
    }

    /// Arms (MAV_CMD_COMPONENT_ARM_DISARM), retrying while the vehicle refuses (ArduSub
    /// refuses in its first seconds), until a HEARTBEAT shows it armed or `timeout` passes.
    pub async fn arm(&mut self, timeout: Duration) -> Result<(), LinkError> {
        let start = Instant::now();
        let mut last = String::from("none");
        while start.elapsed() < timeout {
            if self.vehicle.armed {
                return Ok(());
            }
            let n_text = self.vehicle.statustexts.len();
            match self
                .command(
                    MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                    [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                    3,
                    Duration::from_secs(1),
                )
                .await
            {
                Ok(MavResult::MAV_RESULT_ACCEPTED) => {
                    let t = Instant::now();
                    while t.elapsed() < Duration::from_secs(3) {
                        if self.vehicle.armed {
                            info!("armed");
                            return Ok(());
                        }
                        self.recv(Duration::from_millis(100)).await?;
                    }
                    last = "accepted, but no HEARTBEAT showed it armed".into();
                }
                Ok(r) => {
                    self.pump_for(Duration::from_millis(300)).await?;
                    let why = self.vehicle.statustexts
                        [n_text.min(self.vehicle.statustexts.len())..]
                        .iter()
                        .map(|s| s.text.clone())
                        .collect::<Vec<_>>()
                        .join("; ");
                    last = if why.is_empty() {
                        format!("{r:?}")
                    } else {
                        format!("{r:?} ({why})")
                    };
                    info!("arming refused: {last}; retrying");
                    self.pump_for(Duration::from_millis(700)).await?;
                }
                Err(LinkError::NoAck { .. }) => last = "no COMMAND_ACK".into(),
                Err(e) => return Err(e),
            }
        }
        Err(LinkError::Refused(format!(
            "vehicle refused to arm for {:.0} s (last answer: {last})",
            timeout.as_secs_f64()
        )))
    }

    /// Disarms; returns whether the vehicle acknowledged.
    pub async fn disarm(&mut self) -> Result<bool, LinkError> {
        match self
            .command(
                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
                [0.0; 7],
                3,
                Duration::from_millis(700),
            )
            .await
        {
            Ok(MavResult::MAV_RESULT_ACCEPTED) => Ok(true),
            Ok(r) => {
                warn!("disarm answered {r:?}");
                Ok(false)
            }
            Err(LinkError::NoAck { .. }) => Ok(false),
            Err(e) => Err(e),
        }
    }

    /// Flushes the telemetry log.
    pub fn flush(&mut self) {
        if let Some(t) = self.tlog.as_mut() {
            let _ = t.flush();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn endpoints_parse_and_reject_clearly() {
        assert_eq!(
            "udpin:0.0.0.0:14550".parse::<Endpoint>().unwrap(),
            Endpoint::UdpIn("0.0.0.0:14550".parse().unwrap())
        );
        assert_eq!(
            "udpout:127.0.0.1:14551".parse::<Endpoint>().unwrap(),
            Endpoint::UdpOut("127.0.0.1:14551".parse().unwrap())
        );
        let e = "tcp:1.2.3.4:5".parse::<Endpoint>().unwrap_err();
        assert!(e.contains("tcp"), "{e}");
        assert!("udpin".parse::<Endpoint>().is_err());
    }

    #[test]
    fn manual_control_is_scaled_so_the_vehicle_receives_tau() {
        // ArduSub: channel = 1500 + x·0.4·gain. We want 1500 + 400·τ.
        for gain in [0.25, 0.5, 0.75, 1.0] {
            for tau in [-0.3, -0.1, 0.0, 0.05, 0.2] {
                let (x, clipped) = stick_from_tau(tau, gain);
                if tau.abs() > gain {
                    assert!(clipped, "gain {gain} cannot give tau {tau}");
                    continue;
                }
                let channel = 1500.0 + x as f64 * 0.4 * gain;
                assert!(
                    (channel - (1500.0 + 400.0 * tau)).abs() <= 0.5 * 0.4 * gain + 1e-9,
                    "gain {gain} tau {tau}: x {x} → {channel}"
                );
                assert!(!clipped || tau.abs() > gain);
            }
        }
        // τ above the gain cannot be reached: clipped and flagged.
        let (x, clipped) = stick_from_tau(0.5, 0.25);
        assert_eq!(x, 1000);
        assert!(clipped);
        // Throttle neutral is 500 at any gain.
        assert_eq!(throttle_from_heave(0.0, 0.5), 500);
        assert!(throttle_from_heave(-0.2, 0.5) < 500);
    }

    #[test]
    fn rc_override_uses_ardusubs_channel_map() {
        let sp = Setpoint {
            surge: 0.3,
            sway: -0.5,
            heave: 0.0,
        };
        let (msg, clipped) = encode_setpoint(sp, SetpointKind::RcOverride, 0.5, 1, 1);
        assert!(!clipped);
        let MavMessage::RC_CHANNELS_OVERRIDE(rc) = msg else {
            panic!()
        };
        assert_eq!(rc.chan5_raw, 1620);
        assert_eq!(rc.chan6_raw, 1300);
        assert_eq!(rc.chan3_raw, 1500);
        assert_eq!(rc.chan4_raw, 1500);
        assert_eq!(rc.chan7_raw, u16::MAX);
        assert_eq!(rc.target_system, 1);
    }

    #[test]
    fn manual_control_targets_the_vehicle_with_neutral_throttle_and_yaw() {
        let sp = Setpoint {
            surge: 0.25,
            sway: 0.1,
            heave: 0.0,
        };
        let (msg, _) = encode_setpoint(sp, SetpointKind::ManualControl, 0.5, 7, 1);
        let MavMessage::MANUAL_CONTROL(mc) = msg else {
            panic!()
        };
        assert_eq!((mc.x, mc.y, mc.z, mc.r, mc.target), (500, 200, 500, 0, 7));
    }
}
