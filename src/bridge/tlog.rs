//! MAVLink telemetry logs (`.tlog`), as QGroundControl, MAVProxy and pymavlink write them:
//! each frame is preceded by its time as a big-endian u64 of microseconds since the Unix
//! epoch. The crate has no writer (MAVLINK.md), so this is one.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// An open `.tlog`.
pub struct Tlog {
    out: BufWriter<File>,
    frames: u64,
}

impl Tlog {
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(Self {
            out: BufWriter::with_capacity(1 << 16, File::create(path)?),
            frames: 0,
        })
    }

    /// Appends one raw MAVLink frame stamped `unix_us`.
    pub fn write(&mut self, unix_us: u64, frame: &[u8]) -> std::io::Result<()> {
        self.out.write_all(&unix_us.to_be_bytes())?;
        self.out.write_all(frame)?;
        self.frames += 1;
        Ok(())
    }

    /// Appends a frame stamped with the host's UTC now.
    pub fn write_now(&mut self, frame: &[u8]) -> std::io::Result<()> {
        self.write(unix_now_us(), frame)
    }

    pub fn frames(&self) -> u64 {
        self.frames
    }

    pub fn flush(&mut self) -> std::io::Result<()> {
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
}
