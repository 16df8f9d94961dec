//! MAVLink 2 signing as PX4 does it (`src/modules/mavlink/mavlink_sign_control.cpp`),
//! for a vehicle with `sitl.signing` on.
//!
//! - Without a key, signing is not initialised: every frame is accepted and nothing is
//!   signed, so SETUP_SIGNING can arrive unsigned.
//! - With a key, every frame sent is signed, and a frame received is accepted only when
//!   correctly signed and fresh, or unsigned but one of [`PX4_UNSIGNED`] (RADIO_STATUS,
//!   ADSB_VEHICLE, COLLISION; PX4 does not accept an unsigned HEARTBEAT). Refused frames
//!   get no answer at all, as PX4 drops them before its receiver sees them.
//! - SETUP_SIGNING sets the key and the starting timestamp; an all-zero key and timestamp
//!   turns signing off again, as in PX4. Skein refuses it while armed (the rule:
//!   a key change in flight could lock the ground station out).

use std::time::Duration;

use mavlink::dialects::common::SETUP_SIGNING_DATA;
use skein_protocol::signing::{
    timestamp_from_unix_us, RejectCounts, SecretKey, Signer, Verdict, Verifier, PX4_UNSIGNED,
};

/// A vehicle's signing state.
#[derive(Debug, Clone)]
pub struct VehicleSigning {
    keys: Option<(Signer, Verifier)>,
    /// The vehicle's idea of Unix time at boot, µs: its signing clock is this plus its
    /// time since boot (a real autopilot's comes from GPS or its stored timestamp).
    boot_unix_us: u64,
    /// SETUP_SIGNING frames refused (armed, or unsigned once a key is set).
    pub setups_refused: u64,
}

impl VehicleSigning {
    /// Signing on, with `key` provisioned already or none yet.
    pub fn new(key: Option<SecretKey>, boot_unix_us: u64) -> Self {
        let mut s = Self {
            keys: None,
            boot_unix_us,
            setups_refused: 0,
        };
        if let Some(k) = key {
            s.set_key(k, 0);
        }
        s
    }

    fn set_key(&mut self, key: SecretKey, start: u64) {
        // PX4 signs on link id = its MAVLink instance; a SITL vehicle has one link.
        self.keys = Some((
            Signer::new(key.clone(), 0, start),
            Verifier::new(key, PX4_UNSIGNED),
        ));
    }

    /// Sets the signing clock: Unix time at boot, µs.
    pub fn set_boot_unix_us(&mut self, boot_unix_us: u64) {
        self.boot_unix_us = boot_unix_us;
    }

    pub fn has_key(&self) -> bool {
        self.keys.is_some()
    }

    fn clock(&self, now: Duration) -> u64 {
        timestamp_from_unix_us(self.boot_unix_us + now.as_micros() as u64)
    }

    /// Whether the frame `raw` may be handled at vehicle time `now`.
    pub fn admit(&mut self, raw: &[u8], now: Duration) -> bool {
        let t = self.clock(now);
        match &mut self.keys {
            None => true,
            Some((_, v)) => !matches!(v.check(raw, t), Verdict::Rejected(_)),
        }
    }

    /// `frame` as it goes out: signed once a key is set.
    pub fn seal(&mut self, frame: Vec<u8>, now: Duration) -> Vec<u8> {
        let t = self.clock(now);
        match &mut self.keys {
            None => frame,
            Some((s, _)) => s.sign(&frame, t).unwrap_or(frame),
        }
    }

    /// SETUP_SIGNING, already admitted (so signed with the current key if there is one).
    /// Returns whether it took effect.
    pub fn setup(&mut self, data: &SETUP_SIGNING_DATA, armed: bool) -> bool {
        if armed {
            self.setups_refused += 1;
            return false;
        }
        if data.secret_key == [0; 32] && data.initial_timestamp == 0 {
            self.keys = None;
        } else {
            self.set_key(SecretKey::from_bytes(data.secret_key), data.initial_timestamp);
        }
        true
    }

    /// Frames refused by reason (zero without a key).
    pub fn rejected(&self) -> RejectCounts {
        self.keys.as_ref().map(|(_, v)| v.counts()).unwrap_or_default()
    }
}
