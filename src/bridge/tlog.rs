//! MAVLink telemetry logs (`.tlog`), as QGroundControl, MAVProxy and pymavlink write them:
//! each frame is preceded by its time as a big-endian u64 of microseconds since the Unix
//! epoch. The crate has no writer (MAVLINK.md), so this is one.
//!
//! What a crash can lose: frames are buffered in the process, and the buffer goes to the
//! kernel (which keeps it through a SIGKILL of the process) at most [`FLUSH_EVERY`] after
//! its oldest frame was written: by the next write past that age, or by the service's
//! wake-up at [`Tlog::flush_due`] when no frame follows. A SIGKILL loses the frames of
//! the last [`FLUSH_EVERY`] and the loop's latency, under 100 ms (`tests/restarts.rs`
//! measures the gap between the last frame logged and the kill).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use mavlink::dialects::common::MavMessage;
use skein_protocol::codec::{decode_datagram, DecodeStats};

/// The longest a frame stays in the process's buffer.
pub const FLUSH_EVERY: Duration = Duration::from_millis(50);

/// Every frame of `bytes` (a tlog), in order: (stamp µs, sender sysid, message), each
/// decoded with the CRC-checked codec (a damaged record is skipped, and reading
/// resynchronises on the next frame start).
pub fn frames(bytes: &[u8]) -> Vec<(u64, u8, MavMessage)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i + 8 + 12 <= bytes.len() {
        let stamp = u64::from_be_bytes(bytes[i..i + 8].try_into().expect("8 bytes"));
        let at = i + 8;
        let len = match bytes[at] {
            0xFD => 12 + usize::from(bytes[at + 1]) + if bytes[at + 2] & 1 != 0 { 13 } else { 0 },
            0xFE => 8 + usize::from(bytes[at + 1]),
            // Not a record boundary: resynchronise a byte on.
            _ => {
                i += 1;
                continue;
            }
        };
        let end = (at + len).min(bytes.len());
        let mut stats = DecodeStats::default();
        for (h, m) in decode_datagram(&bytes[at..end], &mut stats) {
            out.push((stamp, h.system_id as u8, m));
        }
        i = end;
    }
    out
}

/// An open `.tlog`.
pub struct Tlog {
    out: BufWriter<File>,
    frames: u64,
    /// When the oldest frame not yet handed to the kernel was written.
    unflushed_since: Option<Instant>,
}

impl Tlog {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(Self {
            out: BufWriter::with_capacity(1 << 16, File::create(path)?),
            frames: 0,
            unflushed_since: None,
        })
    }

    /// Appends one raw MAVLink frame stamped `unix_us`.
    pub fn write(&mut self, unix_us: u64, frame: &[u8]) -> std::io::Result<()> {
        self.out.write_all(&unix_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.frames += 1;
        let now = Instant::now();
        let since = *self.unflushed_since.get_or_insert(now);
        if now.duration_since(since) >= FLUSH_EVERY {
            self.flush()?;
        }
        Ok(())
    }

    /// When the buffer must next go to the kernel: [`FLUSH_EVERY`] after its oldest
    /// frame; `None` while it is empty.
    pub fn flush_due(&self) -> Option<Instant> {
        self.unflushed_since.map(|t| t + FLUSH_EVERY)
    }

    /// Flushes if [`Tlog::flush_due`] has passed.
    pub fn flush_if_due(&mut self) -> std::io::Result<()> {
        match self.flush_due() {
            Some(due) if Instant::now() >= due => self.flush(),
            _ => Ok(()),
        }
    }

    /// Appends a frame stamped with the host's UTC now.
    pub fn write_now(&mut self, frame: &[u8]) -> std::io::Result<()> {
        self.write(unix_now_us(), frame)
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
        self.unflushed_since = None;
        self.out.flush()
    }
}

pub fn unix_now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
    };
    use mavlink::MavHeader;
    use skein_protocol::codec::{encode, DecodeStats, StreamDecoder};

    #[test]
    fn records_are_a_big_endian_stamp_then_the_frame() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.tlog");
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 7,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        let frame = encode(MavHeader::default(), &hb);
        let mut t = Tlog::create(&path).unwrap();
        t.write(0x0102_0304_0506_0708, &frame).unwrap();
        t.write(2, &frame).unwrap();
        t.flush().unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(bytes.len(), 2 * (8 + frame.len()));
        assert_eq!(&bytes[..8], &[1, 2, 3, 4, 5, 6, 7, 8]);
        assert_eq!(&bytes[8..8 + frame.len()], &frame[..]);
        // A stream decoder that skips the stamps finds both frames again.
        let mut d = StreamDecoder::default();
        let mut stats = DecodeStats::default();
        assert_eq!(d.push(&bytes, &mut stats).len(), 2);
    }

    /// A frame reaches the file once it is [`FLUSH_EVERY`] old: by the next write, or by
    /// the flush the service makes at `flush_due` when nothing follows.
    #[test]
    fn frames_reach_the_file_within_the_flush_bound() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.tlog");
        let mut t = Tlog::create(&path).unwrap();
        let on_disk = || std::fs::metadata(&path).unwrap().len();
        assert_eq!(t.flush_due(), None);
        t.write(1, &[0xFD; 20]).unwrap();
        let due = t.flush_due().expect("a frame is buffered");
        assert_eq!(on_disk(), 0, "buffered, not yet written");
        t.flush_if_due().unwrap();
        assert!(Instant::now() < due || on_disk() == 28);
        std::thread::sleep(FLUSH_EVERY);
        t.flush_if_due().unwrap();
        assert_eq!(on_disk(), 28);
        assert_eq!(t.flush_due(), None);
        // A write past the bound flushes everything before it, itself included.
        t.write(2, &[0xFD; 20]).unwrap();
        std::thread::sleep(FLUSH_EVERY);
        t.write(3, &[0xFD; 20]).unwrap();
        assert_eq!(on_disk(), 3 * 28);
    }
}
