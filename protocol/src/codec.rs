//! MAVLink 2 frames ↔ decoded messages. Each UDP datagram is parsed on its own, so junk in
//! one datagram can never swallow the valid frames of the next.

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkVersion, Message};

/// What a datagram held besides valid frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeStats {
    pub frames: u64,
    /// Frames that failed to parse (unknown message, bad payload), and, in a datagram,
    /// each run of bytes outside any CRC-valid frame (the stream decoder skips those
    /// without counting them).
    pub rejected: u64,
}

/// One MAVLink 2 frame for `message`: the bytes the mavlink crate's `write_versioned_msg`
/// writes (a test holds them equal), sealed with [`crate::crc`].
pub fn encode(header: MavHeader, message: &MavMessage) -> Vec<u8> {
    let mut out = [0u8; V2_HEADER_LEN + MAX_PAYLOAD_LEN + V2_CRC_LEN];
    // MAVLink 2 drops the payload's trailing zero bytes: `ser` returns what is left.
    let payload = message.ser(
        MavlinkVersion::V2,
        &mut out[V2_HEADER_LEN..V2_HEADER_LEN + MAX_PAYLOAD_LEN],
    );
    let id = message.message_id().to_le_bytes();
    out[..V2_HEADER_LEN].copy_from_slice(&[
        V2_MAGIC,
        payload as u8,
        0, // incompatibility flags
        0, // compatibility flags
        header.sequence,
        // Skein's system ids are MAVLink's 8-bit ones.
        header.system_id as u8,
        header.component_id,
        id[0],
        id[1],
        id[2],
    ]);
    let crc_at = V2_HEADER_LEN + payload;
    let crc = crate::crc::frame_crc(&out[1..crc_at], MavMessage::extra_crc(message.message_id()));
    out[crc_at..crc_at + V2_CRC_LEN].copy_from_slice(&crc.to_le_bytes());
    out[..crc_at + V2_CRC_LEN].to_vec()
}

/// The longest MAVLink 2 payload.
const MAX_PAYLOAD_LEN: usize = 255;

/// Every valid MAVLink 2 frame in `datagram`, in order ([`decode_datagram_raw`] without
/// the bytes).
pub fn decode_datagram(datagram: &[u8], stats: &mut DecodeStats) -> Vec<(MavHeader, MavMessage)> {
    decode_datagram_raw(datagram, stats)
        .into_iter()
        .map(|(h, m, _)| (h, m))
        .collect()
}

/// The message of `frame`, exactly one CRC-valid MAVLink 2 frame (checked by
/// [`StreamDecoder::candidate`], so not again here); `None`, counted as rejected, when it
/// sets an incompatibility flag other than signing (a receiver must drop what it cannot
/// read) or its payload does not parse.
fn parse_frame(frame: &[u8], stats: &mut DecodeStats) -> Option<(MavHeader, MavMessage)> {
    let payload = usize::from(frame[1]);
    if frame[2] & !IFLAG_SIGNED != 0 {
        stats.rejected += 1;
        return None;
    }
    let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    match MavMessage::parse(
        MavlinkVersion::V2,
        id,
        &frame[V2_HEADER_LEN..V2_HEADER_LEN + payload],
    ) {
        Ok(message) => {
            stats.frames += 1;
            let header = MavHeader {
                sequence: frame[4],
                system_id: u32::from(frame[5]),
                component_id: frame[6],
            };
            Some((header, message))
        }
        Err(_) => {
            stats.rejected += 1;
            None
        }
    }
}

/// The longest MAVLink 2 frame: header, 255 payload bytes, CRC and signature.
pub const MAX_FRAME_LEN: usize = V2_HEADER_LEN + MAX_PAYLOAD_LEN + V2_CRC_LEN + V2_SIGNATURE_LEN;

/// A received frame's bytes exactly as they came, kept inline so that keeping them costs
/// no allocation (the tlog records them, rather than a re-encoding).
#[derive(Clone, Copy)]
pub struct RawFrame {
    len: u16,
    bytes: [u8; MAX_FRAME_LEN],
}

impl RawFrame {
    /// `None` if `bytes` is longer than a MAVLink 2 frame can be.
    pub fn new(bytes: &[u8]) -> Option<Self> {
        let mut raw = Self {
            len: u16::try_from(bytes.len()).ok()?,
            bytes: [0; MAX_FRAME_LEN],
        };
        raw.bytes.get_mut(..bytes.len())?.copy_from_slice(bytes);
        Some(raw)
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }
}

impl std::fmt::Debug for RawFrame {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "RawFrame({} bytes)", self.len)
    }
}

/// One received frame: its header, its message, and its bytes as they came.
pub type RawDecoded = (MavHeader, MavMessage, RawFrame);

/// Every valid MAVLink 2 frame in `datagram`, in order, each with its own bytes, found
/// frame by frame: a CRC-valid frame at a magic byte, else the next magic byte. So each
/// frame's span is known, and a junk magic byte announcing a long frame cannot hide a
/// real frame behind it, as it could from a reader of the whole datagram (a test found
/// such a datagram).
///
/// Each run of bytes outside the CRC-valid frames (junk, broken or MAVLink 1 frames, a
/// frame cut short) counts once in `stats.rejected`, so a flood of junk is seen.
pub fn decode_datagram_raw(datagram: &[u8], stats: &mut DecodeStats) -> Vec<RawDecoded> {
    let mut out = Vec::new();
    let mut start = 0;
    // Where the bytes not yet accounted for by a frame begin.
    let mut covered = 0;
    while let Some(off) = datagram[start..].iter().position(|b| *b == V2_MAGIC) {
        let at = start + off;
        match StreamDecoder::candidate(&datagram[at..]) {
            Candidate::Frame(len) => {
                if at > covered {
                    stats.rejected += 1;
                }
                let bytes = &datagram[at..at + len];
                if let (Some((h, m)), Some(raw)) = (parse_frame(bytes, stats), RawFrame::new(bytes)) {
                    out.push((h, m, raw));
                }
                start = at + len;
                covered = start;
            }
            Candidate::Junk | Candidate::Incomplete => start = at + 1,
        }
    }
    if datagram.len() > covered {
        stats.rejected += 1;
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
        // The two runs of junk, each counted once.
        assert_eq!(stats.rejected, 2);
    }

    /// A datagram of frames alone counts nothing; junk alone, a frame cut short, or junk
    /// after the last frame counts one run each.
    #[test]
    fn junk_runs_in_a_datagram_are_counted() {
        let frame = encode(MavHeader::default(), &heartbeat(1));
        let count = |d: &[u8]| {
            let mut stats = DecodeStats::default();
            let n = decode_datagram(d, &mut stats).len();
            (n, stats.rejected)
        };
        assert_eq!(count(&[frame.clone(), frame.clone()].concat()), (2, 0));
        assert_eq!(count(b"\xfd\x28 noise"), (0, 1));
        assert_eq!(count(&frame[..frame.len() - 1]), (0, 1));
        assert_eq!(count(&[frame.clone(), b"tail".to_vec()].concat()), (1, 1));
        assert_eq!(count(&[]), (0, 0));
    }

    /// The raw decoder finds the same frames, and each one's bytes are the frame exactly
    /// as it was sent, whatever junk surrounds it.
    #[test]
    fn raw_frames_are_the_sent_bytes_and_the_same_frames() {
        let mut x: u32 = 99;
        let mut rand = || {
            x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            x
        };
        for round in 0..200 {
            let mut datagram = Vec::new();
            let mut sent = Vec::new();
            for k in 0..(rand() % 4) {
                let junk: Vec<u8> = (0..rand() % 12)
                    .map(|_| if rand() % 5 == 0 { 0xfd } else { rand() as u8 })
                    .collect();
                datagram.extend(junk);
                let h = MavHeader {
                    system_id: 1 + k,
                    component_id: 1,
                    sequence: round as u8,
                };
                let bytes = encode(h, &heartbeat(rand()));
                datagram.extend(&bytes);
                sent.push(bytes);
            }
            let (mut a, mut b) = (DecodeStats::default(), DecodeStats::default());
            let plain = decode_datagram(&datagram, &mut a);
            let raw = decode_datagram_raw(&datagram, &mut b);
            // Every frame sent, exactly, and nothing else.
            let got: Vec<&[u8]> = raw.iter().map(|r| r.2.as_bytes()).collect();
            let want: Vec<&[u8]> = sent.iter().map(|v| v.as_slice()).collect();
            assert_eq!(got, want, "round {round}");
            assert_eq!(b.frames, sent.len() as u64);
            // The reader of the whole datagram once lost a frame here (behind a junk magic
            // byte announcing a long frame): the two decoders agree now.
            let stripped: Vec<_> = raw.iter().map(|(h, m, _)| (*h, m.clone())).collect();
            assert_eq!(plain, stripped, "round {round}");
            assert_eq!(a, b);
        }
        assert!(RawFrame::new(&[0; MAX_FRAME_LEN + 1]).is_none());
    }

    /// Every message of the dialect, at its defaults and with fields set: the bytes the
    /// mavlink crate writes, and back to the same message.
    #[test]
    fn encode_writes_what_the_mavlink_crate_writes() {
        use mavlink::dialects::common::*;
        let header = MavHeader {
            system_id: 201,
            component_id: 190,
            sequence: 77,
        };
        let mut messages: Vec<MavMessage> = (0..=u16::MAX as u32)
            .filter_map(MavMessage::default_message_from_id)
            .collect();
        assert!(messages.len() > 200, "{}", messages.len());
        messages.push(heartbeat(0x0604_0000));
        messages.push(MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: 123_456,
            x: 1.5,
            y: -2.25,
            z: -100.0,
            vx: 18.0,
            vy: 0.0,
            vz: -0.5,
        }));
        messages.push(MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            time_boot_ms: 9,
            q: [0.9, 0.1, -0.2, 0.3],
            body_roll_rate: 0.0,
            body_pitch_rate: 0.0,
            body_yaw_rate: 0.0,
            thrust: 0.55,
            target_system: 3,
            target_component: 1,
            type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
            thrust_body: [0.0; 3],
        }));
        for m in &messages {
            let mut want = Vec::new();
            mavlink::write_versioned_msg(&mut want, MavlinkVersion::V2, header, m).unwrap();
            let got = encode(header, m);
            assert_eq!(got, want, "{}", m.message_name());
            let mut stats = DecodeStats::default();
            assert_eq!(decode_datagram(&got, &mut stats), vec![(header, m.clone())]);
        }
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

/// Frames from a byte stream (TCP, serial) that may split frames anywhere: bytes are
/// buffered until a whole frame is there, and junk is skipped a byte at a time.
#[derive(Debug, Clone, Default)]
pub struct StreamDecoder {
    buf: Vec<u8>,
}

/// MAVLink 2: magic, length, incompat flags, compat flags, seq, sysid, compid, 3-byte id.
pub(crate) const V2_HEADER_LEN: usize = 10;
pub(crate) const V2_CRC_LEN: usize = 2;
pub(crate) const V2_SIGNATURE_LEN: usize = 13;
pub(crate) const V2_MAGIC: u8 = 0xFD;
/// The incompatibility flag of a signed frame.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Beyond this much unparsed input the oldest bytes are dropped (a hostile peer cannot
/// grow the buffer without bound).
const MAX_BUFFERED: usize = 64 * 1024;

/// What sits at a magic byte in the buffer.
enum Candidate {
    /// A whole CRC-valid frame of this many bytes.
    Frame(usize),
    /// Not a frame (bad CRC, unknown message).
    Junk,
    /// Not enough bytes yet to tell.
    Incomplete,
}

/// The length of the CRC-valid MAVLink 2 frame at the start of `bytes`, whether or not
/// its payload parses (the decoders skip such a frame whole); `None` if there is none.
pub fn crc_valid_frame_len(bytes: &[u8]) -> Option<usize> {
    match StreamDecoder::candidate(bytes) {
        Candidate::Frame(len) => Some(len),
        Candidate::Junk | Candidate::Incomplete => None,
    }
}

impl StreamDecoder {
    fn candidate(bytes: &[u8]) -> Candidate {
        if bytes.len() < V2_HEADER_LEN {
            return Candidate::Incomplete;
        }
        let payload = bytes[1] as usize;
        let signed = bytes[2] & 0x01 != 0;
        let len = V2_HEADER_LEN + payload + V2_CRC_LEN + if signed { V2_SIGNATURE_LEN } else { 0 };
        if bytes.len() < len {
            return Candidate::Incomplete;
        }
        let id = u32::from_le_bytes([bytes[7], bytes[8], bytes[9], 0]);
        let extra = <MavMessage as mavlink::Message>::extra_crc(id);
        let crc = crate::crc::frame_crc(&bytes[1..V2_HEADER_LEN + payload], extra);
        let sent = u16::from_le_bytes([bytes[V2_HEADER_LEN + payload], bytes[V2_HEADER_LEN + payload + 1]]);
        if crc == sent {
            Candidate::Frame(len)
        } else {
            Candidate::Junk
        }
    }

    /// The next magic byte at or after `from` whose candidate is a whole valid frame.
    fn next_valid(&self, from: usize) -> Option<usize> {
        (from..self.buf.len())
            .filter(|&i| self.buf[i] == V2_MAGIC)
            .find(|&i| matches!(Self::candidate(&self.buf[i..]), Candidate::Frame(_)))
    }

    /// Adds `bytes` and returns every frame now complete, in order.
    pub fn push(&mut self, bytes: &[u8], stats: &mut DecodeStats) -> Vec<(MavHeader, MavMessage)> {
        self.push_raw(bytes, stats)
            .into_iter()
            .map(|(h, m, _)| (h, m))
            .collect()
    }

    /// [`Self::push`], each frame with its bytes as they came.
    pub fn push_raw(&mut self, bytes: &[u8], stats: &mut DecodeStats) -> Vec<RawDecoded> {
        self.buf.extend_from_slice(bytes);
        let mut out = Vec::new();
        let mut start = 0;
        loop {
            let Some(off) = self.buf[start..].iter().position(|b| *b == V2_MAGIC) else {
                start = self.buf.len();
                break;
            };
            let at = start + off;
            match Self::candidate(&self.buf[at..]) {
                Candidate::Frame(len) => {
                    let frame = &self.buf[at..at + len];
                    if let (Some((h, m)), Some(raw)) = (parse_frame(frame, stats), RawFrame::new(frame)) {
                        out.push((h, m, raw));
                    }
                    start = at + len;
                }
                Candidate::Junk => start = at + 1,
                // A stray magic byte can announce a long frame; a valid frame later in the
                // buffer proves it was junk, since real frames do not overlap.
                Candidate::Incomplete => match self.next_valid(at + 1) {
                    Some(later) => start = later,
                    None => {
                        start = at;
                        break;
                    }
                },
            }
        }
        self.buf.drain(..start);
        if self.buf.len() > MAX_BUFFERED {
            let excess = self.buf.len() - MAX_BUFFERED;
            self.buf.drain(..excess);
        }
        out
    }
}

#[cfg(test)]
mod stream_tests {
    use super::*;
    use mavlink::dialects::common::{MavAutopilot, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};

    fn frame(k: u32) -> Vec<u8> {
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: k,
            mavtype: MavType::MAV_TYPE_FIXED_WING,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        });
        encode(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: k as u8,
            },
            &hb,
        )
    }

    /// The rust-mavlink idiom: feed the same input in every chunk size.
    #[test]
    fn every_chunk_size_yields_the_same_frames() {
        let mut input = b"\xfd\x01junk".to_vec();
        for k in 0..5 {
            input.extend(frame(k));
            input.extend(b"\x00\xfd");
        }
        for chunk in 1..=input.len() {
            let mut d = StreamDecoder::default();
            let mut stats = DecodeStats::default();
            let got: Vec<u32> = input
                .chunks(chunk)
                .flat_map(|c| d.push(c, &mut stats))
                .map(|(_, m)| match m {
                    MavMessage::HEARTBEAT(h) => h.custom_mode,
                    _ => unreachable!(),
                })
                .collect();
            assert_eq!(got, vec![0, 1, 2, 3, 4], "chunk size {chunk}");
        }
    }

    #[test]
    fn a_flood_of_junk_stays_bounded() {
        let mut d = StreamDecoder::default();
        let mut stats = DecodeStats::default();
        for _ in 0..100 {
            d.push(&[0xFD; 4096], &mut stats);
        }
        assert!(d.buf.len() <= MAX_BUFFERED);
        assert_eq!(
            d.push(&frame(9), &mut stats).len(),
            1,
            "still decodes after the flood"
        );
    }
}
