//! MAVLink 2 frames ↔ decoded messages. Each UDP datagram is parsed on its own, so junk in
//! one datagram can never swallow the valid frames of the next.

use mavlink::dialects::common::MavMessage;
use mavlink::error::MessageReadError;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};

/// What a datagram held besides valid frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeStats {
    pub frames: u64,
    /// Frames that failed to parse (unknown message, bad payload); CRC-broken bytes and
    /// MAVLink 1 frames are skipped by the scanner without being counted here.
    pub rejected: u64,
}

/// One MAVLink 2 frame for `message`.
pub fn encode(header: MavHeader, message: &MavMessage) -> Vec<u8> {
    let mut out = Vec::with_capacity(64);
    // Writing into a Vec cannot fail for a message of the compiled dialect.
    let _ = mavlink::write_versioned_msg(&mut out, MavlinkVersion::V2, header, message);
    out
}

/// Every valid MAVLink 2 frame in `datagram`, in order.
pub fn decode_datagram(datagram: &[u8], stats: &mut DecodeStats) -> Vec<(MavHeader, MavMessage)> {
    let mut reader = MavlinkReader::new(datagram);
    let mut out = Vec::new();
    loop {
        match reader.read_message::<MavMessage>(MavlinkVersion::V2) {
            Ok(frame) => {
                stats.frames += 1;
                out.push(frame);
            }
            Err(MessageReadError::Io(_)) => break,
            Err(MessageReadError::Parse(_)) => stats.rejected += 1,
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};

    fn heartbeat(custom_mode: u32) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_FIXED_WING,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    #[test]
    fn frames_survive_garbage_around_and_between_them() {
        let h = MavHeader {
            system_id: 3,
            component_id: 1,
            sequence: 7,
        };
        let mut datagram = b"\xfd\x00junk\xfe\x09".to_vec();
        datagram.extend(encode(h, &heartbeat(1)));
        datagram.extend(b"\x00\xfd\xff\xff more junk");
        datagram.extend(encode(h, &heartbeat(2)));
        let mut stats = DecodeStats::default();
        let got = decode_datagram(&datagram, &mut stats);
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].0, h);
        assert_eq!(got[1].1, heartbeat(2));
    }

    #[test]
    fn every_truncation_of_a_frame_is_harmless() {
        let frame = encode(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            &heartbeat(6 << 16),
        );
        for cut in 0..frame.len() {
            let mut stats = DecodeStats::default();
            assert!(
                decode_datagram(&frame[..cut], &mut stats).is_empty(),
                "cut at {cut}"
            );
        }
        let mut stats = DecodeStats::default();
        assert_eq!(decode_datagram(&frame, &mut stats).len(), 1);
    }
}
