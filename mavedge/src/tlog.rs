//! Telemetry log in the `.tlog` format that pymavlink, MAVProxy and Mission Planner read:
//! each MAVLink frame as sent on the wire, prefixed by the wall-clock time it was seen as a
//! big-endian `u64` of microseconds since the Unix epoch.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Appends frames to a .tlog file; both directions go into the same file, in the order seen.
pub struct Tlog {
    path: PathBuf,
    out: BufWriter<File>,
    frames: u64,
    last_flush: Instant,
}

/// Longest a frame waits in the buffer: what a `kill -9` or a power cut can take from the
/// log (a frame a millisecond would otherwise lose seconds).
pub const FLUSH_EVERY: Duration = Duration::from_millis(250);

impl Tlog {
    pub fn create(path: &Path) -> std::io::Result<Tlog> {
        let file = File::create(path)?;
        Ok(Tlog {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
            frames: 0,
            last_flush: Instant::now(),
        })
    }

    /// Writes one complete MAVLink frame (v1 or v2, as on the wire) stamped with the current time.
    pub fn write_frame(&mut self, frame: &[u8]) -> std::io::Result<()> {
        let usec = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_micros() as u64)
            .unwrap_or(0);
        self.write_frame_at(usec, frame)
    }

    /// Writes one frame with an explicit timestamp (µs since the Unix epoch).
    pub fn write_frame_at(&mut self, unix_usec: u64, frame: &[u8]) -> std::io::Result<()> {
        self.out.write_all(&unix_usec.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.frames += 1;
        if self.last_flush.elapsed() >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.last_flush = Instant::now();
        self.out.flush()
    }
}

impl Drop for Tlog {
    fn drop(&mut self) {
        let _ = self.out.flush();
    }
}

/// Splits a .tlog back into `(unix_usec, frame)` pairs, for tests and post-processing.
/// Frame lengths come from the MAVLink header (v2: 0xFD, v1: 0xFE). A record cut short at
/// the very end (the writer was killed mid-write) ends the log; anything else malformed is
/// an error.
pub fn read_frames(bytes: &[u8]) -> Result<Vec<(u64, Vec<u8>)>, String> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < bytes.len() {
        if i + 9 > bytes.len() {
            break; // a cut-off last record
        }
        let usec = u64::from_be_bytes(bytes[i..i + 8].try_into().unwrap());
        let stx = bytes[i + 8];
        if stx != 0xFD && stx != 0xFE {
            return Err(format!("byte {}: 0x{stx:02X} is not a MAVLink STX", i + 8));
        }
        let (Some(&len), Some(&flags)) = (bytes.get(i + 9), bytes.get(i + 10)) else {
            break; // a cut-off last record
        };
        let len = len as usize;
        let frame_len = if stx == 0xFD {
            12 + len + if flags & 1 != 0 { 13 } else { 0 }
        } else {
            8 + len
        };
        let end = i + 8 + frame_len;
        if end > bytes.len() {
            break; // a cut-off last record
        }
        out.push((usec, bytes[i + 8..end].to_vec()));
        i = end;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{HEARTBEAT_DATA, MavMessage};
    use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};

    #[test]
    fn frames_round_trip_with_big_endian_timestamps() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("t.tlog");
        let mut frame = Vec::new();
        mavlink::write_v2_msg(
            &mut frame,
            MavHeader::default(),
            &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()),
        )
        .unwrap();
        {
            let mut t = Tlog::create(&path).unwrap();
            t.write_frame_at(0x0102_0304_0506_0708, &frame).unwrap();
            t.write_frame(&frame).unwrap();
            assert_eq!(t.frames(), 2);
        }
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], &[1, 2, 3, 4, 5, 6, 7, 8]);
        let frames = read_frames(&bytes).unwrap();
        assert_eq!(frames.len(), 2);
        assert!(frames[1].0 > 1_600_000_000_000_000, "wall clock in µs");
        for (_, f) in frames {
            let (_, msg) = MavlinkReader::new(&f[..])
                .read_message::<MavMessage>(MavlinkVersion::V2)
                .unwrap();
            assert!(matches!(msg, MavMessage::HEARTBEAT(_)));
        }
    }

    #[test]
    fn garbage_is_reported_not_misread() {
        assert!(read_frames(&[0u8; 9]).is_err());
    }

    /// A writer killed mid-record leaves a cut-off tail: the frames before it are read.
    #[test]
    fn a_cut_off_last_record_ends_the_log() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.tlog");
        let mut t = Tlog::create(&p).unwrap();
        let mut f = Vec::new();
        crate::codec::encode(
            MavHeader::default(),
            &MavMessage::HEARTBEAT(Default::default()),
            None,
            &mut f,
        );
        t.write_frame_at(1, &f).unwrap();
        t.write_frame_at(2, &f).unwrap();
        drop(t);
        let bytes = std::fs::read(&p).unwrap();
        for cut in 1..(8 + f.len()) {
            let frames = read_frames(&bytes[..bytes.len() - cut]).unwrap();
            assert_eq!(frames.len(), 1, "cut {cut}");
        }
    }
}
