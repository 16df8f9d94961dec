//! The bridge's MAVLink 2 signing, per link: it signs every frame it sends, and admits a
//! received frame only when it is correctly signed and fresh, or unsigned but one of
//! [`BRIDGE_UNSIGNED`] (then only as proof of liveness: see [`Admission`]).
//!
//! Pure: the service passes the signing time in (its host clock), reads and writes the
//! state file, and hands the core what was admitted.

use skein_protocol::signing::{RejectCounts, SecretKey, Signer, Verdict, Verifier, BRIDGE_UNSIGNED};

/// What a received frame may do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Admission {
    /// Signed with the key and fresh (or signing is off): it may do anything.
    Authenticated,
    /// Unsigned, of a message allowed unsigned: it proves the link alive and nothing more.
    /// A radio, an ADS-B receiver or anyone on the link may have sent it.
    LivenessOnly,
    /// Refused (counted by reason), and why.
    Refused(skein_protocol::signing::Rejection),
}

/// Signing state for every link of one bridge: a signer and a verifier per signed link.
#[derive(Debug, Clone)]
pub struct Security {
    links: Vec<Option<(Signer, Verifier)>>,
}

impl Security {
    /// Link k signed with `keys[k]` (unsigned where `None`: another link's vehicles may
    /// sign while this one's do not), link ids 0, 1, …; link k's timestamps start above
    /// `starts[k]` (a previous run's, from the state files), or above 0.
    pub fn new(keys: &[Option<SecretKey>], starts: &[u64]) -> Self {
        Self {
            links: keys
                .iter()
                .enumerate()
                .map(|(k, key)| {
                    let start = starts.get(k).copied().unwrap_or(0);
                    // Link ids are a byte; a bridge with more than 256 links reuses them,
                    // which stays safe: each stream is also keyed by system and component.
                    key.as_ref().map(|key| {
                        (
                            Signer::new(key.clone(), k as u8, start),
                            Verifier::new(key.clone(), BRIDGE_UNSIGNED),
                        )
                    })
                })
                .collect(),
        }
    }

    /// Judges a frame received on `link`, `raw` its bytes, at signing time `now`.
    pub fn admit(&mut self, link: usize, raw: &[u8], now: u64) -> Admission {
        let Some(entry) = self.links.get_mut(link) else {
            // No such link: nothing can be signed for it.
            return Admission::Refused(skein_protocol::signing::Rejection::BadSignature);
        };
        let Some((_, v)) = entry else {
            return Admission::Authenticated; // an unsigned link
        };
        match v.check(raw, now) {
            Verdict::Signed => Admission::Authenticated,
            Verdict::UnsignedAllowed => Admission::LivenessOnly,
            Verdict::Rejected(why) => Admission::Refused(why),
        }
    }

    /// `frame`, one of the bridge's own for `link`, signed at `now` (as it is on an
    /// unsigned link).
    pub fn seal(&mut self, link: usize, frame: Vec<u8>, now: u64) -> Vec<u8> {
        match self.links.get_mut(link) {
            Some(Some((s, _))) => s.sign(&frame, now).unwrap_or(frame),
            _ => frame,
        }
    }

    /// Frames refused on every link, by reason.
    pub fn rejected(&self) -> RejectCounts {
        self.links
            .iter()
            .flatten()
            .fold(RejectCounts::default(), |mut a, (_, v)| {
                a += v.counts();
                a
            })
    }

    /// Each link's last signing timestamp, for the state file.
    pub fn timestamps(&self) -> Vec<u64> {
        self.links
            .iter()
            .map(|l| l.as_ref().map_or(0, |(s, _)| s.timestamp()))
            .collect()
    }
}

/// The state file's text: one line per link, its last timestamp plus `ahead`. Writing
/// ahead of what was sent keeps a bridge killed between two writes from reusing a
/// timestamp after a restart: the sender's timestamps run at the clock's pace (10 µs),
/// faster only in bursts of over 100 000 frames a second.
pub fn state_text(timestamps: &[u64], ahead: u64) -> String {
    timestamps.iter().map(|t| format!("{}\n", t + ahead)).collect()
}

/// The timestamps a state file holds (unreadable lines are skipped: a damaged file only
/// loses its protection against a fast restart, which the clock mostly gives anyway).
pub fn parse_state(text: &str) -> Vec<u64> {
    text.lines().filter_map(|l| l.trim().parse().ok()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavMessage, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA};
    use mavlink::MavHeader;
    use skein_protocol::codec::encode;
    use skein_protocol::signing::Rejection;

    const NOW: u64 = 3_000_000_000_000;

    fn frame(message: &MavMessage) -> Vec<u8> {
        encode(
            MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            },
            message,
        )
    }

    #[test]
    fn signed_telemetry_is_authenticated_and_an_unsigned_heartbeat_proves_only_liveness() {
        let key = SecretKey::from_bytes([3; 32]);
        let mut vehicle = Signer::new(key.clone(), 0, 0);
        let mut s = Security::new(&[Some(key.clone()), Some(key.clone())], &[]);
        let sample = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA::default());
        let signed = vehicle.sign(&frame(&sample), NOW).unwrap();
        assert_eq!(s.admit(1, &signed, NOW), Admission::Authenticated);
        assert_eq!(
            s.admit(1, &frame(&sample), NOW),
            Admission::Refused(Rejection::Unsigned)
        );
        let hb = frame(&MavMessage::HEARTBEAT(HEARTBEAT_DATA::default()));
        assert_eq!(s.admit(1, &hb, NOW), Admission::LivenessOnly);
        assert!(
            matches!(s.admit(5, &signed, NOW), Admission::Refused(_)),
            "no such link"
        );
        assert_eq!(s.rejected().unsigned, 1);
    }

    #[test]
    fn a_restart_from_the_state_file_is_not_a_replay() {
        let key = SecretKey::from_bytes([3; 32]);
        let mut vehicle_side = Verifier::new(key.clone(), &[]);
        let mut first = Security::new(&[Some(key.clone())], &[]);
        let sample = MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA::default());
        // A burst ahead of the clock, then the bridge dies and restarts at once.
        for _ in 0..50 {
            let f = first.seal(0, frame(&sample), NOW);
            assert_eq!(vehicle_side.check(&f, NOW), Verdict::Signed);
        }
        let saved = parse_state(&state_text(&first.timestamps(), 100_000));
        let mut restarted = Security::new(&[Some(key.clone())], &saved);
        let f = restarted.seal(0, frame(&sample), NOW);
        assert_eq!(vehicle_side.check(&f, NOW), Verdict::Signed);
        // Without the state file the same restart is a replay.
        let mut naive = Security::new(&[Some(key.clone())], &[]);
        let f = naive.seal(0, frame(&sample), NOW);
        assert!(matches!(vehicle_side.check(&f, NOW), Verdict::Rejected(_)));
    }

    /// Each link checks with its own key; an unsigned link takes and sends frames as
    /// they are.
    #[test]
    fn each_link_signs_with_its_own_key_or_none() {
        let (a, b) = (SecretKey::from_bytes([3; 32]), SecretKey::from_bytes([4; 32]));
        let mut s = Security::new(&[Some(a.clone()), Some(b.clone()), None], &[]);
        let sample = frame(&MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA::default()));
        let by_a = Signer::new(a.clone(), 0, 0).sign(&sample, NOW).unwrap();
        let by_b = Signer::new(b.clone(), 0, 0).sign(&sample, NOW).unwrap();
        assert_eq!(s.admit(0, &by_a, NOW), Admission::Authenticated);
        assert_eq!(
            s.admit(1, &by_a, NOW),
            Admission::Refused(Rejection::BadSignature),
            "a's key on b's link"
        );
        assert_eq!(s.admit(1, &by_b, NOW), Admission::Authenticated);
        assert_eq!(
            s.admit(2, &sample, NOW),
            Admission::Authenticated,
            "unsigned link"
        );
        assert_eq!(s.seal(2, sample.clone(), NOW), sample);
        let sealed = s.seal(1, sample.clone(), NOW);
        assert_eq!(Verifier::new(b, &[]).check(&sealed, NOW), Verdict::Signed);
        assert!(matches!(
            Verifier::new(a, &[]).check(&sealed, NOW),
            Verdict::Rejected(_)
        ));
        assert_eq!(s.rejected().bad_signature, 1);
        assert_eq!(s.timestamps()[2], 0);
    }

    #[test]
    fn a_damaged_state_file_loses_only_its_lines() {
        assert_eq!(parse_state("12\nnot a number\n  40 \n"), vec![12, 40]);
    }
}
