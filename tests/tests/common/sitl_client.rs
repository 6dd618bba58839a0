//! A reference client that speaks SITL's side of the JSON physics protocol exactly as
//! ArduPilot's `libraries/SITL/SIM_JSON.cpp` does (the strstr parser of ArduPilot 4.5–4.7,
//! `JSON::output_servos`, `JSON::recv_fdm`, `JSON::parse_sensors`), so that CI checks
//! `vehicle-emu json` without ArduPilot:
//!
//! - each `update` sends one servo packet (16 channels, magic 18458, or 32 with
//!   SERVO_32_ENABLE, magic 29569; `frame_rate` = `rate_hz` truncated to an integer,
//!   `frame_count` = answers accepted so far) and blocks for the answer: 100 ms receives,
//!   the packet sent again when more than a second has gone without one;
//! - received bytes go into a 65000-byte buffer whose newlines become NULs; the text between
//!   the last two NULs is parsed, the rest kept from the last NUL on;
//! - `parse_sensors` finds each key of the key table with `strstr` (the section first, then
//!   the key after it), skips `key":` and reads the value with `atof` or
//!   `sscanf("[%f, %f, %f]")`; a missing mandatory key (timestamp, imu.gyro,
//!   imu.accel_body, position, velocity) rejects the line, as does one with neither
//!   attitude nor quaternion;
//! - the clock: `time_now_us += deltat * 1e6` with deltat the timestamp difference (0 and
//!   "Detected physics reset" when it goes back); `rate_hz = 1 / deltat` when
//!   0 < deltat < 0.1; then `rate_hz` moves towards SIM_RATE_HZ by at most 1 Hz a frame.
//!
//! What SITL would print is counted instead. Nothing here is timed by the wall clock except
//! the receive timeout SITL itself uses; a client that gets no answer gives up after
//! `max_resends` re-sends (SITL waits forever).
#![allow(dead_code)]

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

/// SITL's receive timeout (`UDP_TIMEOUT_MS`).
const UDP_TIMEOUT_MS: u32 = 100;
/// `sensor_buffer` size.
const SENSOR_BUFFER_LEN: usize = 65000;

/// Bits of the key table (SIM_JSON.h `DataKey`).
pub mod key {
    pub const TIMESTAMP: u32 = 1 << 0;
    pub const GYRO: u32 = 1 << 1;
    pub const ACCEL_BODY: u32 = 1 << 2;
    pub const POSITION: u32 = 1 << 3;
    pub const EULER_ATT: u32 = 1 << 4;
    pub const QUAT_ATT: u32 = 1 << 5;
    pub const VELOCITY: u32 = 1 << 6;
    pub const RNG_1: u32 = 1 << 7;
}

#[derive(Clone, Copy)]
enum DataType {
    Double,
    Float,
    Vector3f,
    Vector3d,
    Quaternion,
    Boolean,
}

/// `keytable` of SIM_JSON.h: (section, key, type, required).
const KEYTABLE: [(&str, &str, DataType, bool); 17] = [
    ("", "timestamp", DataType::Double, true),
    ("imu", "gyro", DataType::Vector3f, true),
    ("imu", "accel_body", DataType::Vector3f, true),
    ("", "position", DataType::Vector3d, true),
    ("", "attitude", DataType::Vector3f, false),
    ("", "quaternion", DataType::Quaternion, false),
    ("", "velocity", DataType::Vector3f, true),
    ("", "rng_1", DataType::Float, false),
    ("", "rng_2", DataType::Float, false),
    ("", "rng_3", DataType::Float, false),
    ("", "rng_4", DataType::Float, false),
    ("", "rng_5", DataType::Float, false),
    ("", "rng_6", DataType::Float, false),
    ("windvane", "direction", DataType::Float, false),
    ("windvane", "speed", DataType::Float, false),
    ("", "airspeed", DataType::Float, false),
    ("", "no_time_sync", DataType::Boolean, false),
];

/// The names SITL prints under "JSON received:" for a bitmask.
pub fn received_keys(mask: u32) -> Vec<&'static str> {
    KEYTABLE
        .iter()
        .enumerate()
        .filter(|(i, _)| mask & (1 << i) != 0)
        .map(|(_, (_, k, _, _))| *k)
        .collect()
}

/// SIM_JSON's `state`: what the parser writes into (kept across lines, as in C).
#[derive(Debug, Clone, Copy, Default)]
pub struct JsonState {
    pub timestamp_s: f64,
    pub gyro: [f32; 3],
    pub accel_body: [f32; 3],
    pub position: [f64; 3],
    pub attitude: [f32; 3],
    /// q1..q4 = w, x, y, z.
    pub quaternion: [f32; 4],
    pub velocity: [f32; 3],
    pub rng: [f32; 6],
    pub windvane: [f32; 2],
    pub airspeed: f32,
    pub no_time_sync: bool,
}

/// What SITL would have printed, counted.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ClientCounters {
    /// Frames sent (first sends and re-sends).
    pub frames_sent: u64,
    /// "No JSON sensor message received, resending servos".
    pub resends: u64,
    /// Datagrams after which no complete line was in the buffer.
    pub no_line: u64,
    /// "Did not contain all mandatory fields".
    pub missing_mandatory: u64,
    /// "Did not receive attitude or quaternion".
    pub no_attitude: u64,
    /// "JSON received:" printed (the set of keys changed).
    pub keys_printed: u64,
    /// "Detected physics reset".
    pub physics_resets: u64,
    /// Answers accepted (frame_counter increments).
    pub accepted: u64,
}

/// The aircraft state SITL builds from an accepted answer.
#[derive(Debug, Clone, Copy, Default)]
pub struct Fdm {
    pub timestamp_s: f64,
    pub gyro: [f32; 3],
    pub accel_body: [f32; 3],
    pub velocity_ef: [f32; 3],
    pub position: [f64; 3],
    /// Body → earth rotation matrix (rows), from the quaternion.
    pub dcm: [[f32; 3]; 3],
    /// `dcm.to_euler`: roll, pitch, yaw (rad).
    pub euler: [f32; 3],
    /// Rangefinders 1..6 (NaN: none received).
    pub rangefinder_m: [f32; 6],
}

/// SITL's side of the protocol.
pub struct SitlClient {
    sock: UdpSocket,
    target: SocketAddr,
    /// SIM_RATE_HZ.
    pub loop_rate_hz: f32,
    /// `Aircraft::rate_hz` (1200 at start).
    pub rate_hz: f32,
    /// SERVO_32_ENABLE.
    pub servo_32: bool,
    pub frame_counter: u32,
    last_timestamp_s: f64,
    /// SITL's simulated clock, µs.
    pub time_now_us: u64,
    sensor_buffer: Vec<u8>,
    pub last_received_bitmask: u32,
    pub state: JsonState,
    pub fdm: Fdm,
    pub counters: ClientCounters,
    /// Re-sends without any answer before `update` gives up (SITL never does).
    pub max_resends: u32,
    /// The frame_rate field of the last packet sent.
    pub last_frame_rate: u16,
}

/// `update` got no answer in `max_resends` re-sends.
#[derive(Debug)]
pub struct NoAnswer {
    pub resends: u32,
}

impl SitlClient {
    /// A SITL at SIM_RATE_HZ = `loop_rate_hz` sending to `target`.
    pub fn new(target: SocketAddr, loop_rate_hz: f32) -> Self {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind the SITL socket");
        sock.set_read_timeout(Some(Duration::from_millis(u64::from(UDP_TIMEOUT_MS))))
            .unwrap();
        let fdm = Fdm {
            rangefinder_m: [f32::NAN; 6],
            ..Default::default()
        };
        SitlClient {
            sock,
            target,
            loop_rate_hz,
            rate_hz: 1200.0,
            servo_32: false,
            frame_counter: 0,
            last_timestamp_s: 0.0,
            time_now_us: 0,
            sensor_buffer: Vec::with_capacity(SENSOR_BUFFER_LEN),
            last_received_bitmask: 0,
            state: JsonState::default(),
            fdm,
            counters: ClientCounters::default(),
            max_resends: 20,
            last_frame_rate: 0,
        }
    }

    /// The raw socket (to send what SITL never would).
    pub fn socket(&self) -> &UdpSocket {
        &self.sock
    }

    /// `JSON::update`: send the servos, block for the answer, then move `rate_hz` towards
    /// SIM_RATE_HZ. Returns whether an answer was accepted (frame_counter moved).
    pub fn update(&mut self, servos: &[u16; 32]) -> Result<bool, NoAnswer> {
        self.output_servos(servos);
        let accepted = self.recv_fdm(servos)?;
        // adjust_frame_time(constrain_float(sitl->loop_rate_hz, rate_hz-1, rate_hz+1))
        self.rate_hz = self
            .loop_rate_hz
            .clamp(self.rate_hz - 1.0, self.rate_hz + 1.0);
        Ok(accepted)
    }

    /// `JSON::output_servos`.
    pub fn output_servos(&mut self, servos: &[u16; 32]) {
        // pkt.frame_rate = rate_hz: a float assigned to uint16_t (truncation).
        let frame_rate = self.rate_hz as u16;
        self.last_frame_rate = frame_rate;
        let (magic, n): (u16, usize) = if self.servo_32 {
            (29569, 32)
        } else {
            (18458, 16)
        };
        let mut pkt = Vec::with_capacity(8 + 2 * n);
        pkt.extend_from_slice(&magic.to_le_bytes());
        pkt.extend_from_slice(&frame_rate.to_le_bytes());
        pkt.extend_from_slice(&self.frame_counter.to_le_bytes());
        for s in &servos[..n] {
            pkt.extend_from_slice(&s.to_le_bytes());
        }
        self.sock.send_to(&pkt, self.target).expect("send servos");
        self.counters.frames_sent += 1;
    }

    fn recv(&mut self) -> Option<Vec<u8>> {
        let mut buf = vec![0u8; SENSOR_BUFFER_LEN - self.sensor_buffer.len()];
        match self.sock.recv(&mut buf) {
            Ok(n) if n > 0 => {
                buf.truncate(n);
                Some(buf)
            }
            _ => None,
        }
    }

    /// `JSON::recv_fdm`.
    fn recv_fdm(&mut self, servos: &[u16; 32]) -> Result<bool, NoAnswer> {
        let mut got = self.recv();
        let mut wait_ms = UDP_TIMEOUT_MS;
        let mut resends = 0;
        while got.is_none() {
            got = self.recv();
            wait_ms += UDP_TIMEOUT_MS;
            if wait_ms > 1000 {
                wait_ms = 0;
                self.counters.resends += 1;
                resends += 1;
                if resends > self.max_resends {
                    return Err(NoAnswer { resends });
                }
                self.output_servos(servos);
            }
        }
        let mut data = got.unwrap();
        // convert '\n' into nul
        for b in data.iter_mut() {
            if *b == b'\n' {
                *b = 0;
            }
        }
        self.sensor_buffer.extend_from_slice(&data);
        let buf = &self.sensor_buffer;
        let Some(p2) = buf.iter().rposition(|&b| b == 0) else {
            self.counters.no_line += 1;
            return Ok(false);
        };
        if p2 == 0 {
            self.counters.no_line += 1;
            return Ok(false);
        }
        let Some(p1) = buf[..p2].iter().rposition(|&b| b == 0) else {
            self.counters.no_line += 1;
            return Ok(false);
        };
        // The C string from p1+1 to the next NUL (p2 or earlier).
        let line_end = buf[p1 + 1..].iter().position(|&b| b == 0).unwrap() + p1 + 1;
        let line = buf[p1 + 1..line_end].to_vec();
        let received_bitmask = self.parse_sensors(&line);
        if received_bitmask == 0 {
            self.counters.missing_mandatory += 1;
            return Ok(false);
        }
        if received_bitmask & (key::EULER_ATT | key::QUAT_ATT) == 0 {
            self.counters.no_attitude += 1;
            return Ok(false);
        }
        if received_bitmask != self.last_received_bitmask {
            self.counters.keys_printed += 1;
        }
        self.last_received_bitmask = received_bitmask;
        // memmove(sensor_buffer, p2, ...): keep from the last NUL on.
        self.sensor_buffer.drain(..p2);

        let s = self.state;
        self.fdm.accel_body = s.accel_body;
        self.fdm.gyro = s.gyro;
        self.fdm.velocity_ef = s.velocity;
        self.fdm.position = s.position;
        self.fdm.dcm = if received_bitmask & key::QUAT_ATT != 0 {
            quaternion_rotation_matrix(s.quaternion)
        } else {
            dcm_from_euler(s.attitude)
        };
        self.fdm.euler = dcm_to_euler(&self.fdm.dcm);
        for i in 0..6 {
            if received_bitmask & (key::RNG_1 << i) != 0 {
                self.fdm.rangefinder_m[i] = s.rng[i];
            }
        }
        self.fdm.timestamp_s = s.timestamp_s;
        let deltat = if s.timestamp_s < self.last_timestamp_s {
            self.counters.physics_resets += 1;
            self.last_received_bitmask = 0;
            0.0
        } else {
            s.timestamp_s - self.last_timestamp_s
        };
        // time_now_us += deltat * 1.0e6 (uint64_t += double: truncated).
        self.time_now_us = (self.time_now_us as f64 + deltat * 1.0e6) as u64;
        if deltat > 0.0 && deltat < 0.1 && !s.no_time_sync {
            // adjust_frame_time(1.0 / deltat): a float rate.
            self.rate_hz = (1.0 / deltat) as f32;
        }
        self.last_timestamp_s = s.timestamp_s;
        self.frame_counter = self.frame_counter.wrapping_add(1);
        self.counters.accepted += 1;
        Ok(true)
    }

    /// `JSON::parse_sensors` on one NUL-free line.
    fn parse_sensors(&mut self, json: &[u8]) -> u32 {
        let mut received = 0u32;
        for (i, &(section, name, ty, required)) in KEYTABLE.iter().enumerate() {
            // const char *p = strstr(json, key.section);
            let Some(mut p) = strstr(json, 0, section.as_bytes()) else {
                if required {
                    return 0;
                }
                continue;
            };
            // p += strlen(key.section)+1;
            p += section.len() + 1;
            let Some(q) = strstr(json, p, name.as_bytes()) else {
                if required {
                    return 0;
                }
                continue;
            };
            received |= 1 << i;
            // p += strlen(key.key)+2;
            let v = (q + name.len() + 2).min(json.len());
            let text = &json[v..];
            let st = &mut self.state;
            match ty {
                DataType::Double => set_double(i, st, atof(text)),
                DataType::Float => set_float(i, st, atof(text) as f32),
                DataType::Boolean => st.no_time_sync = strtoull(text) != 0,
                DataType::Vector3f => {
                    let (n, vals) = scan_floats(text, 3);
                    let target = match i {
                        1 => &mut st.gyro,
                        2 => &mut st.accel_body,
                        4 => &mut st.attitude,
                        _ => &mut st.velocity,
                    };
                    for (t, v) in target.iter_mut().zip(&vals[..n]) {
                        *t = *v as f32;
                    }
                    if n != 3 {
                        return received;
                    }
                }
                DataType::Vector3d => {
                    let (n, vals) = scan_floats_f64(text, 3);
                    st.position[..n].copy_from_slice(&vals[..n]);
                    if n != 3 {
                        return received;
                    }
                }
                DataType::Quaternion => {
                    let (n, vals) = scan_floats(text, 4);
                    for (t, v) in st.quaternion.iter_mut().zip(&vals[..n]) {
                        *t = *v as f32;
                    }
                    if n != 4 {
                        return received;
                    }
                }
            }
        }
        received
    }
}

fn set_double(i: usize, st: &mut JsonState, v: f64) {
    if i == 0 {
        st.timestamp_s = v;
    }
}

fn set_float(i: usize, st: &mut JsonState, v: f32) {
    match i {
        7..=12 => st.rng[i - 7] = v,
        13 => st.windvane[0] = v,
        14 => st.windvane[1] = v,
        15 => st.airspeed = v,
        _ => {}
    }
}

/// `strstr(hay + from, needle)` on a NUL-free slice: the index of the first match.
fn strstr(hay: &[u8], from: usize, needle: &[u8]) -> Option<usize> {
    if from > hay.len() {
        // Past the string's end: C would read beyond; no real line gets here.
        return None;
    }
    if needle.is_empty() {
        return Some(from);
    }
    hay[from..]
        .windows(needle.len())
        .position(|w| w == needle)
        .map(|i| i + from)
}

fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c)
}

/// Length of the longest prefix of `s` that strtod reads as a number (after no leading
/// space), 0 if none. Decimal forms and inf/infinity/nan.
fn number_prefix(s: &[u8]) -> usize {
    let mut i = 0;
    if i < s.len() && (s[i] == b'+' || s[i] == b'-') {
        i += 1;
    }
    let lower: Vec<u8> = s[i..]
        .iter()
        .take(8)
        .map(|b| b.to_ascii_lowercase())
        .collect();
    if lower.starts_with(b"infinity") {
        return i + 8;
    }
    if lower.starts_with(b"inf") || lower.starts_with(b"nan") {
        return i + 3;
    }
    let start = i;
    while i < s.len() && s[i].is_ascii_digit() {
        i += 1;
    }
    let mut digits = i > start;
    if i < s.len() && s[i] == b'.' {
        let j = i + 1;
        let mut k = j;
        while k < s.len() && s[k].is_ascii_digit() {
            k += 1;
        }
        if k > j || digits {
            digits = digits || k > j;
            i = k;
        }
    }
    if !digits {
        return 0;
    }
    if i < s.len() && (s[i] == b'e' || s[i] == b'E') {
        let mut k = i + 1;
        if k < s.len() && (s[k] == b'+' || s[k] == b'-') {
            k += 1;
        }
        let d = k;
        while k < s.len() && s[k].is_ascii_digit() {
            k += 1;
        }
        if k > d {
            i = k;
        }
    }
    i
}

fn parse_prefix<T: std::str::FromStr + Default>(s: &[u8]) -> Option<(T, usize)> {
    let n = number_prefix(s);
    if n == 0 {
        return None;
    }
    let text = std::str::from_utf8(&s[..n]).ok()?.to_ascii_lowercase();
    let text = text.replace("infinity", "inf");
    text.parse::<T>().ok().map(|v| (v, n))
}

/// `atof`: leading space skipped, the longest number prefix, 0 without one.
fn atof(s: &[u8]) -> f64 {
    let i = s.iter().position(|&b| !is_space(b)).unwrap_or(s.len());
    parse_prefix::<f64>(&s[i..]).map_or(0.0, |(v, _)| v)
}

/// `strtoull(p, nullptr, 10)`.
fn strtoull(s: &[u8]) -> u64 {
    let i = s.iter().position(|&b| !is_space(b)).unwrap_or(s.len());
    let d: String = s[i..]
        .iter()
        .take_while(|b| b.is_ascii_digit())
        .map(|&b| b as char)
        .collect();
    d.parse().unwrap_or(0)
}

/// `sscanf(p, "[%f, %f, …]")` with `n` conversions: the count converted and the values
/// (read as f32, as `%f` stores floats).
fn scan_floats(s: &[u8], n: usize) -> (usize, [f64; 4]) {
    scan(s, n, |t| {
        parse_prefix::<f32>(t).map(|(v, k)| (f64::from(v), k))
    })
}

/// The same with `%lf` (doubles), for `position`.
fn scan_floats_f64(s: &[u8], n: usize) -> (usize, [f64; 3]) {
    let (k, v) = scan(s, n, parse_prefix::<f64>);
    (k, [v[0], v[1], v[2]])
}

fn scan(s: &[u8], n: usize, conv: impl Fn(&[u8]) -> Option<(f64, usize)>) -> (usize, [f64; 4]) {
    let mut out = [0.0; 4];
    let mut i = 0;
    // '[' is an ordinary character: it must be the next byte (no space skipped).
    if s.first() != Some(&b'[') {
        return (0, out);
    }
    i += 1;
    for (k, slot) in out.iter_mut().enumerate().take(n) {
        if k > 0 {
            // "," must match exactly; the " " after it skips any white space.
            if s.get(i) != Some(&b',') {
                return (k, out);
            }
            i += 1;
            while i < s.len() && is_space(s[i]) {
                i += 1;
            }
        }
        // %f skips leading white space itself.
        while i < s.len() && is_space(s[i]) {
            i += 1;
        }
        match conv(&s[i..]) {
            Some((v, used)) => {
                *slot = v;
                i += used;
            }
            None => return (k, out),
        }
    }
    (n, out)
}

/// `Quaternion::rotation_matrix` (q1 = w): body → earth.
pub fn quaternion_rotation_matrix(q: [f32; 4]) -> [[f32; 3]; 3] {
    let [q1, q2, q3, q4] = q;
    let (q1q2, q1q3, q1q4) = (q1 * q2, q1 * q3, q1 * q4);
    let (q2q2, q2q3, q2q4) = (q2 * q2, q2 * q3, q2 * q4);
    let (q3q3, q3q4, q4q4) = (q3 * q3, q3 * q4, q4 * q4);
    [
        [
            1.0 - 2.0 * (q3q3 + q4q4),
            2.0 * (q2q3 - q1q4),
            2.0 * (q2q4 + q1q3),
        ],
        [
            2.0 * (q2q3 + q1q4),
            1.0 - 2.0 * (q2q2 + q4q4),
            2.0 * (q3q4 - q1q2),
        ],
        [
            2.0 * (q2q4 - q1q3),
            2.0 * (q3q4 + q1q2),
            1.0 - 2.0 * (q2q2 + q3q3),
        ],
    ]
}

/// `Matrix3::from_euler` (roll, pitch, yaw; 3-2-1).
pub fn dcm_from_euler(e: [f32; 3]) -> [[f32; 3]; 3] {
    let (sr, cr) = e[0].sin_cos();
    let (sp, cp) = e[1].sin_cos();
    let (sy, cy) = e[2].sin_cos();
    [
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ]
}

/// `Matrix3::to_euler`.
pub fn dcm_to_euler(m: &[[f32; 3]; 3]) -> [f32; 3] {
    let pitch = -(m[2][0].clamp(-1.0, 1.0)).asin();
    let roll = m[2][1].atan2(m[2][2]);
    let yaw = m[1][0].atan2(m[0][0]);
    [roll, pitch, yaw]
}

/// `dcm * v`.
pub fn mul(m: &[[f32; 3]; 3], v: [f32; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for (o, row) in out.iter_mut().zip(m) {
        *o = row
            .iter()
            .zip(v)
            .map(|(a, b)| f64::from(*a) * f64::from(b))
            .sum();
    }
    out
}
