//! SITL's servo packet: what ArduPilot's JSON backend (`libraries/SITL/SIM_JSON.{h,cpp}`,
//! `JSON::output_servos`) sends to the physics once per frame.
//!
//! ```text
//! 16 channels (default):        uint16 magic = 18458, uint16 frame_rate, uint32 frame_count, uint16 pwm[16]   40 bytes
//! 32 channels (SERVO_32_ENABLE): uint16 magic = 29569, uint16 frame_rate, uint32 frame_count, uint16 pwm[32]   72 bytes
//! ```
//!
//! The packet is the C struct sent as it lies in memory (`sock.sendto(&pkt, sizeof(pkt), …)`),
//! so it is in the host's byte order with no padding (every field is naturally aligned).
//! SITL runs on little-endian hosts (x86-64, ARM64), and every JSON physics backend reads it
//! as such (the Python examples unpack `'HHI16H'` with the native order; ardupilot_gazebo
//! copies it into the same struct): this codec reads and writes little-endian on any host.
//!
//! `frame_rate` is SITL's `rate_hz` truncated to an integer (SIM_RATE_HZ, moved towards it
//! by at most 1 Hz a frame); `frame_count` counts the answers SITL accepted: it repeats
//! when SITL sends again without an answer, and starts again from 0 when SITL restarts.

/// Magic of the 16-channel packet (`servo_packet_16::magic`).
pub const MAGIC_16: u16 = 18458;
/// Magic of the 32-channel packet (`servo_packet_32::magic`, with SERVO_32_ENABLE = 1).
pub const MAGIC_32: u16 = 29569;
/// Bytes before the PWM array: magic, frame_rate, frame_count.
pub const HEADER_LEN: usize = 8;
/// Length of the 16-channel packet, bytes.
pub const LEN_16: usize = HEADER_LEN + 2 * 16;
/// Length of the 32-channel packet, bytes.
pub const LEN_32: usize = HEADER_LEN + 2 * 32;

/// One decoded servo packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ServoFrame {
    /// SITL's frame rate, Hz: the physics steps 1 / `frame_rate_hz` for this frame.
    pub frame_rate_hz: u16,
    /// SITL's frame counter.
    pub frame_count: u32,
    /// Channels carried: 16 or 32.
    pub channels: usize,
    /// Servo outputs in µs, SERVO1 at index 0; beyond `channels` zero.
    pub pwm_us: [u16; 32],
}

/// Why a datagram is not a servo packet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Too short to hold even the magic and header.
    #[error(
        "short datagram: {len} bytes, a servo packet has {LEN_16} (16 channels) or {LEN_32} (32)"
    )]
    Short { len: usize },
    /// The first two bytes are neither magic.
    #[error(
        "wrong magic {magic} (expected {MAGIC_16} for 16 channels or {MAGIC_32} for 32), {len} bytes"
    )]
    WrongMagic { magic: u16, len: usize },
    /// A known magic but not its packet's length.
    #[error("{len} bytes with magic {magic}: its packet has {expected} bytes")]
    WrongLength {
        magic: u16,
        len: usize,
        expected: usize,
    },
    /// `frame_rate` 0: no step length to take.
    #[error("frame_rate 0 in frame {frame_count}: no step length")]
    ZeroFrameRate { frame_count: u32 },
}

#[inline]
fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

/// Decodes one datagram. Only a packet of exactly its magic's length is accepted, as the
/// ArduPilot examples do (`len(data) != struct.calcsize(...)` is a bad packet).
pub fn decode(datagram: &[u8]) -> Result<ServoFrame, FrameError> {
    let len = datagram.len();
    if len < HEADER_LEN {
        return Err(FrameError::Short { len });
    }
    let magic = u16_at(datagram, 0);
    let expected = match magic {
        MAGIC_16 => LEN_16,
        MAGIC_32 => LEN_32,
        _ => return Err(FrameError::WrongMagic { magic, len }),
    };
    if len < expected {
        // A packet cut short is "short" whatever its magic says.
        return Err(FrameError::Short { len });
    }
    if len != expected {
        return Err(FrameError::WrongLength {
            magic,
            len,
            expected,
        });
    }
    let frame_rate_hz = u16_at(datagram, 2);
    let frame_count = u32::from_le_bytes([datagram[4], datagram[5], datagram[6], datagram[7]]);
    if frame_rate_hz == 0 {
        return Err(FrameError::ZeroFrameRate { frame_count });
    }
    let channels = (expected - HEADER_LEN) / 2;
    let mut pwm_us = [0u16; 32];
    for (i, p) in pwm_us.iter_mut().take(channels).enumerate() {
        *p = u16_at(datagram, HEADER_LEN + 2 * i);
    }
    Ok(ServoFrame {
        frame_rate_hz,
        frame_count,
        channels,
        pwm_us,
    })
}

/// Encodes a frame as SITL sends it (16 or 32 channels by `frame.channels`; anything but 32
/// is sent as 16). For the reference client, tests and benchmarks.
pub fn encode(frame: &ServoFrame) -> Vec<u8> {
    let (magic, channels) = if frame.channels == 32 {
        (MAGIC_32, 32)
    } else {
        (MAGIC_16, 16)
    };
    let mut out = Vec::with_capacity(HEADER_LEN + 2 * channels);
    out.extend_from_slice(&magic.to_le_bytes());
    out.extend_from_slice(&frame.frame_rate_hz.to_le_bytes());
    out.extend_from_slice(&frame.frame_count.to_le_bytes());
    for p in &frame.pwm_us[..channels] {
        out.extend_from_slice(&p.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(channels: usize) -> ServoFrame {
        let mut pwm_us = [0u16; 32];
        for (i, p) in pwm_us.iter_mut().take(channels).enumerate() {
            *p = 1100 + 25 * i as u16;
        }
        ServoFrame {
            frame_rate_hz: 1200,
            frame_count: 0x0102_0304,
            channels,
            pwm_us,
        }
    }

    #[test]
    fn sixteen_channel_packet_is_40_little_endian_bytes() {
        let f = frame(16);
        let b = encode(&f);
        assert_eq!(b.len(), 40);
        // magic 18458 = 0x481A, little-endian.
        assert_eq!(&b[..2], &[0x1A, 0x48]);
        assert_eq!(&b[2..4], &1200u16.to_le_bytes());
        assert_eq!(&b[4..8], &[0x04, 0x03, 0x02, 0x01]);
        assert_eq!(&b[8..10], &1100u16.to_le_bytes());
        assert_eq!(decode(&b), Ok(f));
    }

    #[test]
    fn thirty_two_channel_packet_keeps_every_channel() {
        let f = frame(32);
        let b = encode(&f);
        assert_eq!(b.len(), 72);
        assert_eq!(u16::from_le_bytes([b[0], b[1]]), MAGIC_32);
        let d = decode(&b).unwrap();
        assert_eq!(d.channels, 32);
        assert_eq!(d.pwm_us[31], 1100 + 25 * 31);
        assert_eq!(d, f);
    }

    #[test]
    fn the_bytes_python_struct_pack_makes_decode_the_same() {
        // struct.pack('<HHI16H', 18458, 400, 7, 1500, ..., 1500) as SITL's examples unpack it.
        let mut b = vec![0x1A, 0x48, 0x90, 0x01, 0x07, 0x00, 0x00, 0x00];
        for _ in 0..16 {
            b.extend_from_slice(&[0xDC, 0x05]);
        }
        let d = decode(&b).unwrap();
        assert_eq!((d.frame_rate_hz, d.frame_count, d.channels), (400, 7, 16));
        assert!(d.pwm_us[..16].iter().all(|&p| p == 1500));
    }

    #[test]
    fn short_datagrams_are_refused() {
        let b = encode(&frame(16));
        for len in [0, 1, 7, 8, 20, 39] {
            assert_eq!(decode(&b[..len]), Err(FrameError::Short { len }), "{len}");
        }
        // A 32-channel packet cut to 16 channels' length is short, not a 16-channel one.
        let b32 = encode(&frame(32));
        assert_eq!(decode(&b32[..40]), Err(FrameError::Short { len: 40 }));
    }

    #[test]
    fn wrong_magic_and_wrong_length_are_refused() {
        let mut b = encode(&frame(16));
        b[0] ^= 0x01;
        assert!(matches!(
            decode(&b),
            Err(FrameError::WrongMagic { len: 40, .. })
        ));
        // Big-endian magic (a backend on the wrong byte order) is a wrong magic too.
        let mut be = encode(&frame(16));
        be[..2].copy_from_slice(&MAGIC_16.to_be_bytes());
        assert!(matches!(decode(&be), Err(FrameError::WrongMagic { .. })));
        let mut long = encode(&frame(16));
        long.push(0);
        assert_eq!(
            decode(&long),
            Err(FrameError::WrongLength {
                magic: MAGIC_16,
                len: 41,
                expected: 40
            })
        );
        let mut zero = frame(16);
        zero.frame_rate_hz = 0;
        assert_eq!(
            decode(&encode(&zero)),
            Err(FrameError::ZeroFrameRate {
                frame_count: 0x0102_0304
            })
        );
    }

    proptest::proptest! {
        #[test]
        fn decode_never_panics_and_round_trips(bytes in proptest::collection::vec(proptest::num::u8::ANY, 0..100)) {
            if let Ok(f) = decode(&bytes) {
                proptest::prop_assert_eq!(encode(&f), bytes);
            }
        }
    }
}
