//! Telemetry → validated own-state samples in the paper's NEU frame.
//!
//! The controller runs on LOCAL_POSITION_NED (the autopilot's filtered estimate, PAPER.md
//! "Use the autopilot's estimate"): each one becomes a [`StateSample`] with NED → NEU
//! conversion (n = x, e = y, up = −d) and its own time stamp. Anything that would poison
//! the controller is refused with a reason instead: non-finite or absurd values, and time
//! running backwards. HEARTBEAT gives the mode and armed state.

use std::time::Duration;

use mavlink::dialects::common::{MavMessage, MavModeFlag, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA};
use skein_sitl::aircraft::{PointMassState, Vec3};

/// Positions beyond this from the local origin are refused, m.
pub const MAX_ABS_POSITION_M: f64 = 1.0e6;
/// Speeds beyond this are refused, m/s.
pub const MAX_SPEED_MPS: f64 = 500.0;

/// One validated own-state sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    /// The autopilot's `time_boot_ms`.
    pub time_boot_ms: u32,
    pub state: PointMassState,
}

/// What the vehicle's HEARTBEAT says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Status {
    pub custom_mode: u32,
    pub armed: bool,
}

/// Why a message was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Refusal {
    NonFinite,
    Absurd,
    TimeWentBackwards,
    /// The time stamp ran ahead of the bridge's clock since the first accepted sample by
    /// more than [`MAX_AHEAD_MS`]: a forged or corrupt stamp, which would otherwise lock
    /// out every true sample after it as "backwards".
    TimeJumpedAhead,
}

/// How far a sample's `time_boot_ms` may run ahead of the bridge time elapsed since the
/// vehicle's first accepted sample, ms: telemetry bunched by a loaded link or host arrives
/// early by less than this. Measured from the first sample, not the last, so that a run of
/// forged stamps, each a little ahead of the one before, cannot walk the bound forward.
pub const MAX_AHEAD_MS: u64 = 1_000;
/// The vehicle's boot clock may also run faster than the bridge's by this much, parts per
/// million: ten times a poor crystal's drift.
const MAX_DRIFT_PPM: u64 = 1_000;

/// The result of one message.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decoded {
    Sample(StateSample),
    Status(Status),
    Refused(Refusal),
    /// A message the controller does not need.
    Other,
}

/// Decodes one vehicle's telemetry, remembering the first accepted time stamp with the
/// bridge time it arrived at, and the last accepted stamp.
#[derive(Debug, Clone, Default)]
pub struct TelemetryDecoder {
    first: Option<(u32, Duration)>,
    last_time_boot_ms: u32,
}

impl TelemetryDecoder {
    /// One message, arrived at bridge time `now`.
    pub fn decode(&mut self, message: &MavMessage, now: Duration) -> Decoded {
        match message {
            MavMessage::LOCAL_POSITION_NED(p) => self.local_position(p, now),
            MavMessage::HEARTBEAT(h) => Decoded::Status(status(h)),
            _ => Decoded::Other,
        }
    }

    fn local_position(&mut self, p: &LOCAL_POSITION_NED_DATA, now: Duration) -> Decoded {
        match check_values(p) {
            Ok(()) => self.checked_position(p, now),
            Err(why) => Decoded::Refused(why),
        }
    }

    /// A LOCAL_POSITION_NED whose values [`check_values`] already passed: its stamp is
    /// judged, and it becomes a sample.
    pub fn checked_position(&mut self, p: &LOCAL_POSITION_NED_DATA, now: Duration) -> Decoded {
        let pos = Vec3::new(f64::from(p.x), f64::from(p.y), -f64::from(p.z));
        let vel = Vec3::new(f64::from(p.vx), f64::from(p.vy), -f64::from(p.vz));
        match self.first {
            None => self.first = Some((p.time_boot_ms, now)),
            Some((first_ms, first_at)) => {
                if p.time_boot_ms <= self.last_time_boot_ms {
                    // A repeat or an older sample (duplicated, reordered) is never used twice.
                    return Decoded::Refused(Refusal::TimeWentBackwards);
                }
                let elapsed_ms = u64::try_from(now.saturating_sub(first_at).as_millis()).unwrap_or(u64::MAX);
                let allowed_ms = elapsed_ms
                    .saturating_add(elapsed_ms / (1_000_000 / MAX_DRIFT_PPM))
                    .saturating_add(MAX_AHEAD_MS);
                if u64::from(p.time_boot_ms - first_ms) > allowed_ms {
                    return Decoded::Refused(Refusal::TimeJumpedAhead);
                }
            }
        }
        self.last_time_boot_ms = p.time_boot_ms;
        Decoded::Sample(StateSample {
            time_boot_ms: p.time_boot_ms,
            state: PointMassState::new(pos, vel),
        })
    }
}

/// Why a sample's values (not its stamp) would be refused, if they would.
pub fn check_values(p: &LOCAL_POSITION_NED_DATA) -> Result<(), Refusal> {
    let values = [p.x, p.y, p.z, p.vx, p.vy, p.vz];
    if !values.iter().all(|v| v.is_finite()) {
        return Err(Refusal::NonFinite);
    }
    let pos = Vec3::new(f64::from(p.x), f64::from(p.y), -f64::from(p.z));
    let vel = Vec3::new(f64::from(p.vx), f64::from(p.vy), -f64::from(p.vz));
    if pos.amax() > MAX_ABS_POSITION_M || vel.norm() > MAX_SPEED_MPS {
        return Err(Refusal::Absurd);
    }
    Ok(())
}

/// The mode and armed state a HEARTBEAT reports.
pub fn status(h: &HEARTBEAT_DATA) -> Status {
    Status {
        custom_mode: h.custom_mode,
        armed: h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    use skein_sitl::vehicle::{Vehicle, VehicleConfig};

    fn local(t: u32, x: f32, vz: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            x,
            y: 2.0,
            z: -500.0,
            vx: 1.0,
            vy: 60.0,
            vz,
        })
    }

    /// The SITL's own telemetry decodes back to its true state (NED → NEU round trip).
    #[test]
    fn sitl_telemetry_decodes_to_the_true_state() {
        let initial = PointMassState::new(Vec3::new(10.0, -20.0, 500.0), Vec3::new(3.0, 60.0, -2.0));
        let mut v = Vehicle::new(VehicleConfig::px4(1, 1.8, initial));
        let mut d = TelemetryDecoder::default();
        let now = Duration::from_millis(1000);
        v.step(now);
        let truth = *v.state();
        let mut sample = None;
        let mut armed = None;
        while let Some(t) = v.poll_transmit(now) {
            match d.decode(&t.message, now) {
                Decoded::Sample(s) => sample = Some(s),
                Decoded::Status(s) => armed = Some(s.armed),
                _ => {}
            }
        }
        let s = sample.expect("a LOCAL_POSITION_NED");
        assert_eq!(s.time_boot_ms, 1000);
        assert!(
            (s.state.pos_neu_m - truth.pos_neu_m).norm() < 1e-3,
            "{:?} vs {:?}",
            s.state,
            truth
        );
        assert!((s.state.vel_neu_mps - truth.vel_neu_mps).norm() < 1e-4);
        assert_eq!(armed, Some(true));
    }

    fn ms(t: u64) -> Duration {
        Duration::from_millis(t)
    }

    #[test]
    fn a_stamp_far_ahead_of_the_bridge_clock_is_refused_and_locks_nothing_out() {
        let mut d = TelemetryDecoder::default();
        assert!(matches!(
            d.decode(&local(1000, 1.0, 0.0), ms(5000)),
            Decoded::Sample(_)
        ));
        // A forged stamp an hour ahead, 4 ms of bridge time later.
        assert_eq!(
            d.decode(&local(3_601_000, 1.0, 0.0), ms(5004)),
            Decoded::Refused(Refusal::TimeJumpedAhead)
        );
        assert_eq!(
            d.decode(&local(u32::MAX, 1.0, 0.0), ms(5006)),
            Decoded::Refused(Refusal::TimeJumpedAhead)
        );
        // The true stream goes on, even bunched (early by up to MAX_AHEAD_MS) …
        assert!(matches!(
            d.decode(&local(1004, 1.0, 0.0), ms(5008)),
            Decoded::Sample(_)
        ));
        assert!(matches!(
            d.decode(&local(1900, 1.0, 0.0), ms(5010)),
            Decoded::Sample(_)
        ));
        // … and after a 30 s silence its stamp has run on with the bridge's clock.
        assert!(matches!(
            d.decode(&local(31_900, 1.0, 0.0), ms(35_010)),
            Decoded::Sample(_)
        ));
    }

    /// The ahead rule bounds a forger's accepted samples by the bridge's clock: stamps
    /// 1 ms apart, all at one instant, are accepted for MAX_AHEAD_MS only, then one per
    /// millisecond that passes (plus the drift allowance). A run of stamps each a little
    /// ahead of the last cannot walk the bound forward.
    #[test]
    fn a_flood_of_rising_stamps_is_accepted_at_the_bridge_clock_s_rate_at_most() {
        let mut d = TelemetryDecoder::default();
        let mut accepted = |from: u32, now: Duration| {
            (from..from + 10_000)
                .filter(|&t| matches!(d.decode(&local(t, 1.0, 0.0), now), Decoded::Sample(_)))
                .count()
        };
        assert_eq!(accepted(1, ms(0)), 1 + MAX_AHEAD_MS as usize);
        assert_eq!(accepted(1_002, ms(500)), 500);
        // An hour on, the bound has moved with the bridge's clock, and 1000 ppm of drift.
        assert_eq!(accepted(3_601_002, ms(3_600_500)), 3_600 + 500);
    }

    #[test]
    fn poison_is_refused_with_a_reason() {
        let mut d = TelemetryDecoder::default();
        assert!(matches!(
            d.decode(&local(100, 1.0, 0.0), ms(100)),
            Decoded::Sample(_)
        ));
        assert_eq!(
            d.decode(&local(200, f32::NAN, 0.0), ms(200)),
            Decoded::Refused(Refusal::NonFinite)
        );
        assert_eq!(
            d.decode(&local(200, 1.0, f32::INFINITY), ms(200)),
            Decoded::Refused(Refusal::NonFinite)
        );
        assert_eq!(
            d.decode(&local(200, 3.0e7, 0.0), ms(200)),
            Decoded::Refused(Refusal::Absurd)
        );
        assert_eq!(
            d.decode(&local(200, 1.0, 900.0), ms(200)),
            Decoded::Refused(Refusal::Absurd)
        );
        assert_eq!(
            d.decode(&local(100, 1.0, 0.0), ms(100)),
            Decoded::Refused(Refusal::TimeWentBackwards)
        );
        assert_eq!(
            d.decode(&local(50, 1.0, 0.0), ms(50)),
            Decoded::Refused(Refusal::TimeWentBackwards)
        );
        // A refused sample does not move the clock: the next good one is accepted.
        assert!(matches!(
            d.decode(&local(150, 1.0, 0.0), ms(150)),
            Decoded::Sample(_)
        ));
    }
}
