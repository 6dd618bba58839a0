//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>).
//!
//! The signature is the first 48 bits of SHA-256(secret key ‖ header ‖ payload ‖ CRC ‖
//! link id ‖ 48-bit timestamp), computed by rust-mavlink's
//! `MAVLinkV2MessageRaw::calculate_signature`. The timestamp counts 10 µs since
//! 2015-01-01 00:00 UTC; we send max(wall clock, last sent + 1), so it increases on every
//! frame of a link even faster than the clock.
//!
//! Incoming frames are checked as the spec says, per stream (link id, system, component):
//! a timestamp not newer than the stream's last is a replay; a stream seen for the first
//! time must not be more than one minute behind our own timestamp; and our timestamp
//! follows the newest valid frame. The state is ours rather than rust-mavlink's
//! `SigningData` because we need the verdict (to count and report why a frame was
//! refused) and a bound on the stream table, which the C library has too
//! (`MAVLINK_MAX_SIGNING_STREAMS`).

use mavlink::MAVLinkV2MessageRaw;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// 2015-01-01 00:00:00 UTC in Unix seconds: the signing timestamp's epoch.
pub const SIGNING_EPOCH_UNIX_S: u64 = 1_420_070_400;
/// One minute in timestamp units (10 µs): how far behind a new stream may start.
pub const ONE_MINUTE: u64 = 60 * 100_000;
/// Streams remembered; a validly signed frame of a further stream is refused (the C
/// library's MAVLINK_MAX_SIGNING_STREAMS is 16; one per GCS component is plenty).
pub const MAX_STREAMS: usize = 64;
/// The 48-bit timestamp's range.
const TIMESTAMP_MASK: u64 = (1 << 48) - 1;
const IFLAG_SIGNED: u8 = 0x01;

/// Messages accepted unsigned even when signing is required: RADIO_STATUS and RADIO,
/// which SiK telemetry radios inject without a key. ArduPilot's `accept_unsigned_callback`
/// (GCS_Signing.cpp) and MAVProxy's signing module allow exactly these.
pub const ACCEPT_UNSIGNED: [u32; 2] = [109, 166];

/// The current signing timestamp from the wall clock.
pub fn wall_clock_timestamp() -> u64 {
    let us = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    us.saturating_sub(SIGNING_EPOCH_UNIX_S * 1_000_000) / 10
}

/// A 32-byte secret key. Its Debug output does not show the key.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "SigningKey(<{} bytes>)", self.0.len())
    }
}

/// A key file or string that is not a key.
#[derive(Debug, thiserror::Error)]
pub enum SigningKeyError {
    #[error("signing key file {}: {source}", path.display())]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error(
        "signing key file {}: holds {len} bytes; expected 32 raw bytes or 64 hex digits",
        path.display()
    )]
    BadFile { path: PathBuf, len: usize },
    #[error("signing key: {0}")]
    Hex(String),
    #[error("--signing-passphrase: the passphrase is empty")]
    EmptyPassphrase,
}

impl SigningKey {
    /// The key of the command-line pair `--signing-key FILE` / `--signing-passphrase TEXT`
    /// that both binaries take (the file wins; neither = no signing).
    pub fn from_options(
        file: Option<&Path>,
        passphrase: Option<&str>,
    ) -> Result<Option<Self>, SigningKeyError> {
        match (file, passphrase) {
            (Some(f), _) => SigningKey::from_file(f).map(Some),
            (None, Some("")) => Err(SigningKeyError::EmptyPassphrase),
            (None, Some(p)) => Ok(Some(SigningKey::from_passphrase(p))),
            (None, None) => Ok(None),
        }
    }

    /// The key MAVProxy's `signing setup PASSPHRASE` installs: SHA-256 of the passphrase
    /// (MAVProxy/modules/mavproxy_signing.py, `passphrase_to_key`, over its UTF-8 bytes).
    pub fn from_passphrase(passphrase: &str) -> Self {
        SigningKey(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// 64 hex digits (either case; whitespace anywhere is ignored).
    pub fn from_hex(s: &str) -> Result<Self, SigningKeyError> {
        let digits: Vec<u8> = s.bytes().filter(|b| !b.is_ascii_whitespace()).collect();
        if digits.len() != 64 {
            return Err(SigningKeyError::Hex(format!(
                "{} hex digits; a key is 64 (32 bytes)",
                digits.len()
            )));
        }
        let mut key = [0u8; 32];
        for (i, pair) in digits.chunks(2).enumerate() {
            let hex = |c: u8| (c as char).to_digit(16);
            match (hex(pair[0]), hex(pair[1])) {
                (Some(h), Some(l)) => key[i] = (h * 16 + l) as u8,
                _ => {
                    return Err(SigningKeyError::Hex(format!(
                        "{:?} at digit {} is not hex",
                        String::from_utf8_lossy(pair),
                        2 * i
                    )));
                }
            }
        }
        Ok(SigningKey(key))
    }

    /// A key file: exactly 32 raw bytes, or 64 hex digits (optionally with whitespace and
    /// a trailing newline, as `openssl rand -hex 32 > key` writes).
    pub fn from_file(path: &Path) -> Result<Self, SigningKeyError> {
        let bytes = std::fs::read(path).map_err(|source| SigningKeyError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if bytes.len() == 32 {
            let mut key = [0u8; 32];
            key.copy_from_slice(&bytes);
            return Ok(SigningKey(key));
        }
        let bad = || SigningKeyError::BadFile {
            path: path.to_path_buf(),
            len: bytes.len(),
        };
        // Text of letters and digits is meant as hex (and gets the hex error); anything
        // else is a raw key of the wrong length.
        let text = std::str::from_utf8(&bytes)
            .ok()
            .filter(|t| {
                t.chars()
                    .all(|c| c.is_ascii_alphanumeric() || c.is_ascii_whitespace())
            })
            .ok_or_else(bad)?;
        SigningKey::from_hex(text).map_err(|e| match e {
            SigningKeyError::Hex(why) => {
                SigningKeyError::Hex(format!("signing key file {}: {why}", path.display()))
            }
            other => other,
        })
    }

    pub fn bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// All 32 bytes zero (with a zero timestamp, SETUP_SIGNING's "disable signing").
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&b| b == 0)
    }
}

/// What the signing check says of one incoming frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// No signature (MAVLink 1, or MAVLink 2 without the signed flag).
    Unsigned,
    Valid,
    /// The signature does not match our key.
    BadSignature,
    /// Valid signature, but not newer than its stream's last frame, or a new stream more
    /// than a minute behind our timestamp.
    Replayed,
    /// Valid and new, but the stream table is full ([`MAX_STREAMS`]).
    TooManyStreams,
}

/// Signing policy and state of one link: the key, our link id, whether unsigned frames are
/// refused, our timestamp and the last timestamp of each stream heard.
#[derive(Debug, Clone)]
pub struct Signing {
    key: SigningKey,
    link_id: u8,
    require: bool,
    timestamp: u64,
    streams: HashMap<(u8, u32, u8), u64>,
}

impl Signing {
    /// `require`: refuse unsigned frames (except [`ACCEPT_UNSIGNED`]); bad and replayed
    /// signatures are refused either way.
    pub fn new(key: SigningKey, link_id: u8, require: bool) -> Self {
        Signing {
            key,
            link_id,
            require,
            timestamp: 0,
            streams: HashMap::new(),
        }
    }

    pub fn key(&self) -> &SigningKey {
        &self.key
    }

    pub fn link_id(&self) -> u8 {
        self.link_id
    }

    pub fn required(&self) -> bool {
        self.require
    }

    /// Our timestamp: the last one sent or the newest valid one received.
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Raises our timestamp (never lowers it): SETUP_SIGNING's initial_timestamp.
    pub fn advance_timestamp_to(&mut self, ts: u64) {
        self.timestamp = self.timestamp.max(ts & TIMESTAMP_MASK);
    }

    /// Whether an unsigned frame of this message id is accepted.
    pub fn accepts_unsigned(&self, msgid: u32) -> bool {
        !self.require || ACCEPT_UNSIGNED.contains(&msgid)
    }

    /// Signs a frame serialized with the signed flag set
    /// (`serialize_message_for_signing`), stamped with the wall clock.
    pub fn sign(&mut self, raw: &mut MAVLinkV2MessageRaw) {
        self.sign_at(raw, wall_clock_timestamp());
    }

    /// [`Signing::sign`] with an explicit clock reading (tests).
    pub fn sign_at(&mut self, raw: &mut MAVLinkV2MessageRaw, now: u64) {
        let ts = self.timestamp.saturating_add(1).max(now) & TIMESTAMP_MASK;
        self.timestamp = ts;
        raw.signature_timestamp_bytes_mut()
            .copy_from_slice(&ts.to_le_bytes()[..6]);
        *raw.signature_link_id_mut() = self.link_id;
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        raw.signature_value_mut().copy_from_slice(&sig);
    }

    /// Checks an incoming frame and, if valid, records its stream's timestamp.
    pub fn check(&mut self, raw: &MAVLinkV2MessageRaw) -> Verdict {
        self.check_at(raw, wall_clock_timestamp())
    }

    /// [`Signing::check`] with an explicit clock reading (tests).
    pub fn check_at(&mut self, raw: &MAVLinkV2MessageRaw, now: u64) -> Verdict {
        if raw.incompatibility_flags() & IFLAG_SIGNED == 0 {
            return Verdict::Unsigned;
        }
        let mut sig = [0u8; 6];
        raw.calculate_signature(&self.key.0, &mut sig);
        if sig != raw.signature_value() {
            return Verdict::BadSignature;
        }
        self.timestamp = self.timestamp.max(now);
        let ts = raw.signature_timestamp();
        let stream = (raw.signature_link_id(), raw.system_id(), raw.component_id());
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Verdict::Replayed,
            Some(_) => {}
            None if ts.saturating_add(ONE_MINUTE) < self.timestamp => return Verdict::Replayed,
            None if self.streams.len() >= MAX_STREAMS => return Verdict::TooManyStreams,
            None => {}
        }
        self.streams.insert(stream, ts);
        self.timestamp = self.timestamp.max(ts);
        Verdict::Valid
    }

    /// Streams remembered (bounded by [`MAX_STREAMS`]).
    pub fn streams(&self) -> usize {
        self.streams.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::MavHeader;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};

    fn signed_frame(s: &mut Signing, sysid: u32, now: u64) -> MAVLinkV2MessageRaw {
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.serialize_message_for_signing(
            MavHeader {
                system_id: sysid,
                component_id: 190,
                sequence: 0,
            },
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        s.sign_at(&mut raw, now);
        raw
    }

    #[test]
    fn passphrase_is_sha256_as_mavproxy() {
        // hashlib.sha256(b"abc").hexdigest() (FIPS 180-2 test vector).
        let k = SigningKey::from_passphrase("abc");
        assert_eq!(
            k,
            SigningKey::from_hex(
                "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
            )
            .unwrap()
        );
        assert!(!format!("{k:?}").contains("ba"), "Debug hides the key");
    }

    #[test]
    fn key_files_raw_or_hex_with_clear_errors() {
        let dir = tempfile::tempdir().unwrap();
        let raw = dir.path().join("raw.key");
        std::fs::write(&raw, [7u8; 32]).unwrap();
        assert_eq!(SigningKey::from_file(&raw).unwrap(), SigningKey([7; 32]));
        let hex = dir.path().join("hex.key");
        std::fs::write(&hex, format!("{}\n", "0A".repeat(16) + &" 0b".repeat(16))).unwrap();
        let mut want = [0x0A; 32];
        want[16..].fill(0x0B);
        assert_eq!(SigningKey::from_file(&hex).unwrap(), SigningKey(want));
        let short = dir.path().join("short.key");
        std::fs::write(&short, [1u8; 31]).unwrap();
        let e = SigningKey::from_file(&short).unwrap_err().to_string();
        assert!(e.contains("short.key") && e.contains("31 bytes"), "{e}");
        let bad = dir.path().join("bad.key");
        std::fs::write(&bad, "zz".repeat(32)).unwrap();
        let e = SigningKey::from_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.key") && e.contains("not hex"), "{e}");
        let e = SigningKey::from_file(&dir.path().join("none"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("none"), "{e}");
        assert!(
            SigningKey::from_hex("abcd")
                .unwrap_err()
                .to_string()
                .contains("4 hex digits")
        );
        assert!(SigningKey([0; 32]).is_zero());
    }

    #[test]
    fn verdicts_follow_the_spec() {
        let key = SigningKey::from_passphrase("secret");
        let now = 1_000_000_000;
        let mut tx = Signing::new(key.clone(), 3, true);
        let mut rx = Signing::new(key.clone(), 0, true);
        let a = signed_frame(&mut tx, 255, now);
        assert_eq!(a.signature_link_id(), 3);
        assert_eq!(a.signature_timestamp(), now);
        assert_eq!(rx.check_at(&a, now), Verdict::Valid);
        // The same frame again: replay.
        assert_eq!(rx.check_at(&a, now), Verdict::Replayed);
        // The next one (timestamp + 1, even within the same clock tick) is valid.
        let b = signed_frame(&mut tx, 255, now);
        assert_eq!(b.signature_timestamp(), now + 1);
        assert_eq!(rx.check_at(&b, now), Verdict::Valid);
        // A wrong key: bad signature, and the stream's timestamp is not touched.
        let mut evil = Signing::new(SigningKey::from_passphrase("guess"), 3, true);
        let c = signed_frame(&mut evil, 255, now + 100);
        assert_eq!(rx.check_at(&c, now), Verdict::BadSignature);
        // A flipped payload bit: bad signature.
        let mut d = signed_frame(&mut tx, 255, now);
        d.as_mut_slice()[12] ^= 1;
        assert_eq!(rx.check_at(&d, now), Verdict::BadSignature);
        // A new stream (another system) more than a minute behind our clock: refused;
        // within the minute: accepted.
        let mut old = Signing::new(key.clone(), 3, true);
        let e = signed_frame(&mut old, 7, now - ONE_MINUTE - 10);
        assert_eq!(rx.check_at(&e, now), Verdict::Replayed);
        let f = signed_frame(&mut old, 8, now - ONE_MINUTE + 10);
        assert_eq!(rx.check_at(&f, now), Verdict::Valid);
        assert_eq!(rx.streams(), 2);
        // Unsigned: the policy decides.
        let mut u = MAVLinkV2MessageRaw::new();
        u.serialize_message(
            MavHeader::default(),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        );
        assert_eq!(rx.check_at(&u, now), Verdict::Unsigned);
        assert!(!rx.accepts_unsigned(0));
        assert!(rx.accepts_unsigned(109), "RADIO_STATUS as ArduPilot");
        assert!(Signing::new(key, 0, false).accepts_unsigned(0));
    }

    #[test]
    fn our_timestamp_never_goes_back_and_the_stream_table_is_bounded() {
        let key = SigningKey([9; 32]);
        let mut tx = Signing::new(key.clone(), 0, true);
        tx.advance_timestamp_to(5_000);
        let a = signed_frame(&mut tx, 1, 10);
        assert_eq!(
            a.signature_timestamp(),
            5_001,
            "initial_timestamp ahead of the clock"
        );
        tx.advance_timestamp_to(10);
        assert_eq!(tx.timestamp(), 5_001);
        let mut rx = Signing::new(key.clone(), 0, true);
        let now = 50_000_000;
        for sys in 0..MAX_STREAMS as u32 {
            let mut s = Signing::new(key.clone(), 1, true);
            assert_eq!(
                rx.check_at(&signed_frame(&mut s, sys, now), now),
                Verdict::Valid
            );
        }
        let mut s = Signing::new(key, 1, true);
        let extra = signed_frame(&mut s, 9999, now);
        assert_eq!(rx.check_at(&extra, now), Verdict::TooManyStreams);
        assert_eq!(rx.streams(), MAX_STREAMS);
    }

    #[test]
    fn wall_clock_is_in_ten_microsecond_units_since_2015() {
        let ts = wall_clock_timestamp();
        // 2024-01-01 is 9 years (~2.84e13 units) after the epoch; the 48-bit range lasts
        // to 2104.
        assert!(ts > 28_000_000_000_000 && ts < TIMESTAMP_MASK, "{ts}");
    }
}
