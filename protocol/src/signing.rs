//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>) on raw
//! frames, with Skein's own acceptance policy.
//!
//! The mavlink crate's `SigningData` drops what it rejects without saying why, accepts
//! unsigned frames all or nothing, and keeps its timestamp in memory. Skein signs and
//! checks the frame bytes itself instead: every rejection has a reason and is counted, a
//! short list of messages may arrive unsigned, and the signing timestamp is a value the
//! caller can persist.
//!
//! A signature is the first 6 bytes of SHA-256(secret key ‖ frame up to its CRC ‖ link id
//! ‖ 48-bit timestamp); the timestamp counts 10 µs since 2015-01-01 00:00 UTC. This module
//! is pure: the caller passes the time in.

use std::collections::HashMap;

use sha2::{Digest, Sha256};

use crate::codec::{V2_CRC_LEN, V2_HEADER_LEN, V2_MAGIC, V2_SIGNATURE_LEN};

/// The MAVLink 2 incompatibility flag of a signed frame.
pub use crate::codec::IFLAG_SIGNED;

/// Unix time of the signing epoch, 2015-01-01 00:00:00 UTC, s.
pub const EPOCH_UNIX_S: u64 = 1_420_070_400;

/// A frame whose stream is new is refused when its timestamp is this much older than the
/// newest time known (the spec's one minute), in 10 µs units.
pub const NEW_STREAM_MAX_AGE: u64 = 60 * 100_000;

/// At most this many (link, system, component) streams are remembered; only frames with
/// a good signature make one, and the stalest is forgotten first.
pub const MAX_STREAMS: usize = 1024;

/// Messages the bridge accepts unsigned, as the issue lists them: HEARTBEAT (for liveness
/// only: the caller must not let it change anything else), RADIO_STATUS, ADSB_VEHICLE and
/// COLLISION, which radios and traffic receivers inject without a key.
pub const BRIDGE_UNSIGNED: &[u32] = &[0, 109, 246, 247];

/// What PX4 accepts unsigned once it has a key (`mavlink_sign_control.cpp`,
/// `unsigned_messages`): RADIO_STATUS, ADSB_VEHICLE and COLLISION. Not HEARTBEAT.
pub const PX4_UNSIGNED: &[u32] = &[109, 246, 247];

/// Signing time, in 10 µs since [`EPOCH_UNIX_S`], of a Unix time in µs (0 before 2015).
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    unix_us.saturating_sub(EPOCH_UNIX_S * 1_000_000) / 10
}

/// A 32-byte signing secret. It never prints.
#[derive(Clone, PartialEq, Eq)]
pub struct SecretKey([u8; 32]);

impl std::fmt::Debug for SecretKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("SecretKey(<redacted>)")
    }
}

impl SecretKey {
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        Self(bytes)
    }

    /// A key file's contents: 64 hex digits (surrounding whitespace ignored), or exactly
    /// 32 raw bytes. The error never quotes the contents.
    pub fn parse(contents: &[u8]) -> Result<Self, String> {
        let text = std::str::from_utf8(contents).ok().map(str::trim);
        if let Some(hex) = text.filter(|t| t.len() == 64 && t.bytes().all(|b| b.is_ascii_hexdigit())) {
            let mut key = [0u8; 32];
            for (k, pair) in key.iter_mut().zip(hex.as_bytes().chunks(2)) {
                let digits = std::str::from_utf8(pair).map_err(|_| "not hex".to_string())?;
                *k = u8::from_str_radix(digits, 16).map_err(|_| "not hex".to_string())?;
            }
            return Ok(Self(key));
        }
        if let Ok(raw) = <[u8; 32]>::try_from(contents) {
            return Ok(Self(raw));
        }
        Err(format!(
            "a key is 64 hex digits or 32 raw bytes; this file has {} bytes",
            contents.len()
        ))
    }

    /// 64 lowercase hex digits, for writing a new key file.
    pub fn to_hex(&self) -> String {
        self.0.iter().map(|b| format!("{b:02x}")).collect()
    }

    pub fn as_bytes(&self) -> &[u8; 32] {
        &self.0
    }

    /// The 6-byte signature of `frame` (signed layout: its link id and timestamp already in
    /// place after the CRC).
    fn signature(&self, frame: &[u8], payload_len: usize) -> [u8; 6] {
        let crc_end = V2_HEADER_LEN + payload_len + V2_CRC_LEN;
        let mut h = Sha256::new();
        h.update(self.0);
        h.update(&frame[..crc_end + 7]);
        let digest = h.finalize();
        let mut out = [0u8; 6];
        out.copy_from_slice(&digest[..6]);
        out
    }
}

/// Signs outgoing frames on one link: a link id and a timestamp that only rises.
#[derive(Debug, Clone)]
pub struct Signer {
    key: SecretKey,
    link_id: u8,
    /// The timestamp of the last frame signed (or the one to start above).
    last: u64,
}

impl Signer {
    /// `start` is a timestamp every frame will exceed: the one persisted by a previous run,
    /// so that a restarted sender is not taken for a replay.
    pub fn new(key: SecretKey, link_id: u8, start: u64) -> Self {
        Self {
            key,
            link_id,
            last: start,
        }
    }

    pub fn link_id(&self) -> u8 {
        self.link_id
    }

    /// The timestamp of the last frame signed: persist it.
    pub fn timestamp(&self) -> u64 {
        self.last
    }

    /// `frame`, one unsigned MAVLink 2 frame as [`crate::codec::encode`] makes it, signed
    /// at `now` (or just after the last frame, if the clock has not moved past it).
    /// `None` if `frame` is not one whole unsigned MAVLink 2 frame.
    pub fn sign(&mut self, frame: &[u8], now: u64) -> Option<Vec<u8>> {
        let payload_len = usize::from(*frame.get(1)?);
        let crc_at = V2_HEADER_LEN + payload_len;
        // Only plain frames (no flags: not signed, no 32-bit sysid) have this layout.
        if frame[0] != V2_MAGIC || frame[2] != 0 || frame.len() != crc_at + V2_CRC_LEN {
            return None;
        }
        let mut out = Vec::with_capacity(frame.len() + V2_SIGNATURE_LEN);
        out.extend_from_slice(&frame[..crc_at]);
        out[2] |= IFLAG_SIGNED;
        // The CRC covers the incompatibility flags: it changes with the signed flag.
        let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        let extra = <mavlink::dialects::common::MavMessage as mavlink::Message>::extra_crc(id);
        let crc = crate::crc::frame_crc(&out[1..crc_at], extra);
        out.extend_from_slice(&crc.to_le_bytes());
        self.last = now.max(self.last + 1) & 0xFFFF_FFFF_FFFF;
        out.push(self.link_id);
        out.extend_from_slice(&self.last.to_le_bytes()[..6]);
        let sig = self.key.signature(&out, payload_len);
        out.extend_from_slice(&sig);
        Some(out)
    }
}

/// Why a frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// Unsigned, and not one of the messages allowed unsigned.
    Unsigned,
    /// Signed, but not with this key, or changed since it was signed.
    BadSignature,
    /// A good signature whose timestamp is not newer than its stream's last.
    Replay,
    /// A good signature on a new stream, more than a minute older than the newest time
    /// known.
    Stale,
}

impl Rejection {
    pub fn reason(self) -> &'static str {
        match self {
            Rejection::Unsigned => "unsigned",
            Rejection::BadSignature => "bad signature (wrong key or tampered)",
            Rejection::Replay => "replayed (timestamp not newer)",
            Rejection::Stale => "stale (new stream over a minute old)",
        }
    }
}

/// What the verifier said of a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Correctly signed and fresh.
    Signed,
    /// Unsigned, of a message allowed unsigned.
    UnsignedAllowed,
    Rejected(Rejection),
}

/// Frames refused, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct RejectCounts {
    pub unsigned: u64,
    pub bad_signature: u64,
    pub replay: u64,
    pub stale: u64,
}

impl std::ops::AddAssign for RejectCounts {
    fn add_assign(&mut self, o: Self) {
        self.unsigned += o.unsigned;
        self.bad_signature += o.bad_signature;
        self.replay += o.replay;
        self.stale += o.stale;
    }
}

/// `N (unsigned a, bad signature b, replayed c, stale d)`: as the summary and the report
/// show it.
impl std::fmt::Display for RejectCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} (unsigned {}, bad signature {}, replayed {}, stale {})",
            self.total(),
            self.unsigned,
            self.bad_signature,
            self.replay,
            self.stale
        )
    }
}

impl RejectCounts {
    pub fn total(&self) -> u64 {
        self.unsigned + self.bad_signature + self.replay + self.stale
    }

    fn count(&mut self, r: Rejection) {
        let n = match r {
            Rejection::Unsigned => &mut self.unsigned,
            Rejection::BadSignature => &mut self.bad_signature,
            Rejection::Replay => &mut self.replay,
            Rejection::Stale => &mut self.stale,
        };
        *n += 1;
    }
}

/// Checks incoming frames against one key: signature, then freshness per (link id,
/// system, component) stream.
#[derive(Debug, Clone)]
pub struct Verifier {
    key: SecretKey,
    allow_unsigned: &'static [u32],
    streams: HashMap<(u8, u8, u8), u64>,
    /// The newest timestamp accepted.
    newest: u64,
    counts: RejectCounts,
}

impl Verifier {
    pub fn new(key: SecretKey, allow_unsigned: &'static [u32]) -> Self {
        Self {
            key,
            allow_unsigned,
            streams: HashMap::new(),
            newest: 0,
            counts: RejectCounts::default(),
        }
    }

    pub fn counts(&self) -> RejectCounts {
        self.counts
    }

    /// Judges `frame`, one whole CRC-valid MAVLink 2 frame (as the codec found it), at
    /// signing time `now`; a rejection is counted.
    pub fn check(&mut self, frame: &[u8], now: u64) -> Verdict {
        let verdict = self.judge(frame, now);
        if let Verdict::Rejected(r) = verdict {
            self.counts.count(r);
        }
        verdict
    }

    fn judge(&mut self, frame: &[u8], now: u64) -> Verdict {
        if frame.len() < V2_HEADER_LEN + V2_CRC_LEN {
            return Verdict::Rejected(Rejection::BadSignature);
        }
        let payload_len = usize::from(frame[1]);
        let id = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
        if frame[2] & IFLAG_SIGNED == 0 {
            return if self.allow_unsigned.contains(&id) {
                Verdict::UnsignedAllowed
            } else {
                Verdict::Rejected(Rejection::Unsigned)
            };
        }
        let sig_at = V2_HEADER_LEN + payload_len + V2_CRC_LEN + 7;
        if frame.len() != sig_at + 6 || self.key.signature(frame, payload_len) != frame[sig_at..] {
            return Verdict::Rejected(Rejection::BadSignature);
        }
        let link = frame[sig_at - 7];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&frame[sig_at - 6..sig_at]);
        let ts = u64::from_le_bytes(ts);
        let stream = (link, frame[5], frame[6]);
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Verdict::Rejected(Rejection::Replay),
            Some(_) => {}
            None => {
                if ts + NEW_STREAM_MAX_AGE < now.max(self.newest) {
                    return Verdict::Rejected(Rejection::Stale);
                }
                if self.streams.len() >= MAX_STREAMS {
                    if let Some(stalest) = self.streams.iter().min_by_key(|(_, t)| **t).map(|(k, _)| *k) {
                        self.streams.remove(&stalest);
                    }
                }
            }
        }
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        Verdict::Signed
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{decode_datagram, encode, DecodeStats};
    use mavlink::dialects::common::{MavMessage, COMMAND_LONG_DATA, HEARTBEAT_DATA};
    use mavlink::MavHeader;

    const NOW: u64 = 3_000_000_000_000; // about 2024

    fn key(b: u8) -> SecretKey {
        SecretKey::from_bytes([b; 32])
    }

    fn header(sysid: u32) -> MavHeader {
        MavHeader {
            system_id: sysid,
            component_id: 190,
            sequence: 4,
        }
    }

    fn command() -> MavMessage {
        MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
            target_system: 1,
            target_component: 1,
            command: mavlink::dialects::common::MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            param1: 1.0,
            ..Default::default()
        })
    }

    /// The mavlink crate's own verifier accepts what this module signs: an independent
    /// implementation of the same specification.
    #[test]
    fn the_mavlink_crates_verifier_accepts_our_signatures() {
        use mavlink::{MAVLinkV2MessageRaw, SigningConfig, SigningData};
        let mut signer = Signer::new(key(7), 3, 0);
        let now_ts = timestamp_from_unix_us(
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .unwrap()
                .as_micros() as u64,
        );
        let theirs = SigningData::from_config(SigningConfig::new([7; 32], 0, false, false));
        for k in 0..20u32 {
            let signed = signer.sign(&encode(header(k), &command()), now_ts).unwrap();
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.as_mut_slice()[..signed.len()].copy_from_slice(&signed);
            assert!(theirs.verify_signature(&raw), "frame {k}");
        }
        // And the codec still decodes a signed frame to the same message.
        let signed = signer.sign(&encode(header(9), &command()), now_ts).unwrap();
        let got = decode_datagram(&signed, &mut DecodeStats::default());
        assert_eq!(got, vec![(header(9), command())]);
    }

    #[test]
    fn forged_tampered_and_replayed_frames_are_each_refused_for_their_reason() {
        let mut ours = Signer::new(key(1), 0, 0);
        let mut forger = Signer::new(key(2), 0, 0);
        let mut v = Verifier::new(key(1), BRIDGE_UNSIGNED);
        let good = ours.sign(&encode(header(1), &command()), NOW).unwrap();
        assert_eq!(v.check(&good, NOW), Verdict::Signed);
        // Replayed: the same frame again, and an older one of the same stream.
        assert_eq!(v.check(&good, NOW), Verdict::Rejected(Rejection::Replay));
        // Wrong key.
        let forged = forger.sign(&encode(header(1), &command()), NOW + 10).unwrap();
        assert_eq!(v.check(&forged, NOW), Verdict::Rejected(Rejection::BadSignature));
        // Every single bit flipped after the magic byte, each on its own.
        let fresh = ours.sign(&encode(header(1), &command()), NOW + 20).unwrap();
        for bit in 8..fresh.len() * 8 {
            let mut t = fresh.clone();
            t[bit / 8] ^= 1 << (bit % 8);
            let verdict = v.check(&t, NOW);
            assert!(
                matches!(
                    verdict,
                    Verdict::Rejected(Rejection::BadSignature | Rejection::Unsigned)
                ),
                "bit {bit}: {verdict:?}"
            );
        }
        // Unsigned: a command refused, a HEARTBEAT let through.
        let plain = encode(header(1), &command());
        assert_eq!(v.check(&plain, NOW), Verdict::Rejected(Rejection::Unsigned));
        let hb = encode(header(1), &MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        assert_eq!(v.check(&hb, NOW), Verdict::UnsignedAllowed);
        // Stale: a new stream over a minute older than the newest time known.
        let mut old = Signer::new(key(1), 5, 0);
        let stale = old
            .sign(&encode(header(2), &command()), NOW - NEW_STREAM_MAX_AGE - 1)
            .unwrap();
        assert_eq!(v.check(&stale, NOW), Verdict::Rejected(Rejection::Stale));
        let c = v.counts();
        let flips = fresh.len() as u64 * 8 - 8;
        assert_eq!((c.replay, c.stale), (1, 1));
        // The forged frame, every flip, and the unsigned command.
        assert_eq!(c.bad_signature + c.unsigned, 1 + flips + 1);
        assert_eq!(c.total(), 1 + 1 + 1 + flips + 1);
        // The untouched frame still passes: nothing above advanced its stream.
        assert_eq!(v.check(&fresh, NOW), Verdict::Signed);
    }

    #[test]
    fn a_restarted_signer_that_starts_from_its_saved_timestamp_is_not_a_replay() {
        let mut v = Verifier::new(key(1), BRIDGE_UNSIGNED);
        let mut first = Signer::new(key(1), 0, 0);
        // A burst faster than the clock: timestamps still rise one by one.
        for _ in 0..5 {
            assert_eq!(
                v.check(&first.sign(&encode(header(1), &command()), NOW).unwrap(), NOW),
                Verdict::Signed
            );
        }
        let saved = first.timestamp();
        assert_eq!(saved, NOW + 4);
        // Restarted at once, the clock not yet past the last timestamp: from zero it would
        // be a replay; from the saved one it is not.
        let mut naive = Signer::new(key(1), 0, 0);
        let again = naive.sign(&encode(header(1), &command()), NOW).unwrap();
        assert_eq!(v.check(&again, NOW), Verdict::Rejected(Rejection::Replay));
        let mut restarted = Signer::new(key(1), 0, saved);
        let next = restarted.sign(&encode(header(1), &command()), NOW).unwrap();
        assert_eq!(v.check(&next, NOW), Verdict::Signed);
    }

    #[test]
    fn the_stream_table_stays_bounded() {
        let mut v = Verifier::new(key(1), BRIDGE_UNSIGNED);
        for link in 0..=255u8 {
            for sys in 0..8u32 {
                let mut s = Signer::new(key(1), link, 0);
                let f = s.sign(&encode(header(sys), &command()), NOW).unwrap();
                assert_eq!(v.check(&f, NOW), Verdict::Signed);
            }
        }
        assert_eq!(v.streams.len(), MAX_STREAMS);
    }

    #[test]
    fn keys_parse_from_hex_or_raw_bytes_and_never_print() {
        let hex = "00112233445566778899aabbccddeeff00112233445566778899aabbccddeeff\n";
        let k = SecretKey::parse(hex.as_bytes()).unwrap();
        assert_eq!(k.to_hex(), hex.trim());
        assert_eq!(SecretKey::parse(k.as_bytes()).unwrap(), k);
        assert_eq!(format!("{k:?}"), "SecretKey(<redacted>)");
        let e = SecretKey::parse(b"0011").unwrap_err();
        assert!(e.contains("4 bytes") && !e.contains("0011"), "{e}");
    }

    #[test]
    fn a_signed_or_broken_frame_is_not_signed_again() {
        let mut s = Signer::new(key(1), 0, 0);
        let signed = s.sign(&encode(header(1), &command()), NOW).unwrap();
        assert!(s.sign(&signed, NOW).is_none());
        assert!(s.sign(&[], NOW).is_none());
        assert!(s.sign(&[V2_MAGIC, 200, 0], NOW).is_none());
    }
}
