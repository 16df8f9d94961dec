//! The mission clock: the time base of the centre trajectory, shared by every vehicle.
//!
//! Each vehicle's SYSTEM_TIME ties its `time_boot_ms` to UTC (GPS time on a real
//! autopilot, the simulated UTC in Skein's SITL), so a sample's mission time is
//! `(boot UTC + time_boot_ms − epoch)`, the same instant for every vehicle and every bridge
//! process that hears them, whatever the host clock or the SITL speed-up does. The epoch is
//! `bridge.epoch`: "engage" (default; the instant the first vehicle confirms external
//! control, so the trajectory starts when Skein takes over, and waits at its start until
//! then), "boot" (the first vehicle's boot: the SITL boots all vehicles together, so that
//! is simulated time zero, and every bridge process agrees on it), or a Unix time.
//!
//! Without any SYSTEM_TIME after [`UTC_WAIT`], the clock falls back to the bridge's own
//! clock from the first sample on: mission time is when the bridge processes a sample, which
//! biases the reference by V × telemetry latency (PAPER.md, "Time-stamp the reference").
//!
//! ## Trust
//! A SYSTEM_TIME is a claim, and on an unsigned link anybody can make it; a real autopilot's
//! UTC also jumps when GPS time arrives after an RTC start. So no single claim moves the
//! mission:
//! - **The fleet clock** is UTC as bridge time plus a skew (UTC − bridge time). The first
//!   claim fixes the skew; afterwards it only slews towards the median of the vehicles'
//!   accepted claims, by at most [`MAX_SLEW_PPM`] of the bridge time elapsed. It cannot
//!   jump, stop or run backwards, whatever the frames say.
//! - **A claim that disagrees** with the fleet clock by more than [`AGREE_US`] is refused
//!   and counted (a forged time, or a GPS time arriving after the clock was fixed). The
//!   vehicle keeps the boot anchor it had.
//! - **A sample's stamp** (the vehicle's anchor plus its `time_boot_ms`) is used only while
//!   it agrees with the fleet clock within [`AGREE_US`]; otherwise, and for a vehicle with
//!   no accepted claim, the sample is stamped with the fleet clock itself and counted.
//!   Either way, every mission time the bridge computes is within [`AGREE_US`] of the
//!   fleet clock, so nothing sized or scheduled by mission time can be driven by a frame.
//! - **The mission's own time** (when it ends, when its events fire) is the fleet clock's,
//!   not any one vehicle's.

use std::time::Duration;

use crate::scenario::Epoch;

/// How long to wait for a UTC-bearing SYSTEM_TIME before falling back to the host clock.
pub const UTC_WAIT: Duration = Duration::from_secs(3);
/// How far a vehicle's time may disagree with the fleet clock and still be believed, µs of
/// bridge time. It must cover telemetry latency under load (a sped-up run multiplies it);
/// a real GPS-disciplined fleet agrees to microseconds.
pub const AGREE_US: i64 = 1_000_000;
/// The fastest the fleet clock slews towards the vehicles' median, parts per million of
/// bridge time: ten times a poor crystal's drift against GPS.
pub const MAX_SLEW_PPM: i64 = 1_000;
/// How often the slew is recomputed, bridge time. The step is bounded by the time elapsed,
/// so slewing once a period moves the clock as far as slewing at every claim would, at a
/// median per period instead of one per claim (a fleet sends one claim per vehicle a
/// second).
const SLEW_PERIOD: Duration = Duration::from_secs(1);
/// A move of a vehicle's boot-to-UTC anchor smaller than this is jitter and is averaged in;
/// a larger one (a reboot, or an RTC correction that still agrees with the fleet) replaces
/// it.
const ANCHOR_JITTER_US: i64 = 50_000;

/// Which time base the clock settled on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ClockSource {
    /// Waiting for SYSTEM_TIME since the first sample.
    Pending { since: Duration },
    /// Vehicle UTC: stamps are µs since the Unix epoch.
    Utc,
    /// The bridge's clock: stamps are µs of bridge time.
    Host,
}

/// What the clock made of a SYSTEM_TIME.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Claim {
    /// It set or confirmed the vehicle's anchor.
    Accepted,
    /// It disagreed with the fleet clock by this much, µs (UTC claimed − fleet UTC).
    Refused { disagreement_us: i64 },
    /// No UTC in it (0, as ArduPilot sends before GPS time), or the clock runs on the host.
    Ignored,
}

/// Counters of what the clock believed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ClockStats {
    /// SYSTEM_TIME refused for disagreeing with the fleet clock.
    pub claims_refused: u64,
    /// Samples stamped with the fleet clock: their vehicle's time disagreed, or it had none.
    pub samples_restamped: u64,
}

/// One vehicle's accepted view of time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct VehicleTime {
    /// UTC of its boot, µs.
    boot_utc_us: Option<i64>,
    /// Its latest accepted claim's UTC − bridge time, µs.
    skew_us: Option<i64>,
    /// Its claims refused so far.
    refused: u64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MissionClock {
    epoch: Epoch,
    /// Mission zero as a stamp, once known.
    epoch_us: Option<i64>,
    source: Option<ClockSource>,
    /// Fleet UTC − bridge time, µs, once the first claim is in.
    skew_us: Option<i64>,
    /// When the skew last slewed, bridge time.
    slewed_at: Duration,
    vehicles: Vec<VehicleTime>,
    /// Scratch for the median, kept to spare an allocation per slew.
    skews: Vec<i64>,
    samples_restamped: u64,
}

fn micros(d: Duration) -> i64 {
    i64::try_from(d.as_micros()).unwrap_or(i64::MAX)
}

impl MissionClock {
    /// A clock for a fleet of `vehicles`.
    pub fn new(epoch: Epoch, vehicles: usize) -> Self {
        Self {
            epoch,
            epoch_us: match epoch {
                Epoch::UnixS(s) => Some((s * 1e6).round() as i64),
                Epoch::Engage | Epoch::Boot => None,
            },
            source: None,
            skew_us: None,
            slewed_at: Duration::ZERO,
            vehicles: vec![VehicleTime::default(); vehicles],
            skews: Vec::with_capacity(vehicles),
            samples_restamped: 0,
        }
    }

    pub fn source(&self) -> Option<ClockSource> {
        self.source
    }

    pub fn stats(&self) -> ClockStats {
        ClockStats {
            claims_refused: self.vehicles.iter().map(|v| v.refused).sum(),
            samples_restamped: self.samples_restamped,
        }
    }

    /// How many of vehicle `k`'s claims were refused.
    pub fn claims_refused(&self, k: usize) -> u64 {
        self.vehicles.get(k).map_or(0, |v| v.refused)
    }

    /// Mission zero as a stamp, once fixed.
    pub fn epoch_us(&self) -> Option<i64> {
        self.epoch_us
    }

    /// UTC of vehicle `k`'s boot, µs, as the clock believes it.
    pub fn boot_utc_us(&self, k: usize) -> Option<i64> {
        self.vehicles.get(k).and_then(|v| v.boot_utc_us)
    }

    /// The fleet clock at bridge time `now`: a stamp, µs; `None` while waiting for a time
    /// base.
    pub fn now_us(&self, now: Duration) -> Option<i64> {
        match self.source? {
            ClockSource::Utc => self.skew_us.map(|s| micros(now).saturating_add(s)),
            ClockSource::Host => Some(micros(now)),
            ClockSource::Pending { .. } => None,
        }
    }

    /// The fleet's mission time at bridge time `now`, s, once the epoch is fixed.
    pub fn mission_now_s(&self, now: Duration) -> Option<f64> {
        self.epoch_us?;
        self.now_us(now).map(|s| self.mission_s(s))
    }

    /// The bridge time at which the fleet clock reaches mission time `mission_s` at its
    /// current skew (to the microsecond, rounded up); `None` until the epoch and the time
    /// base are known. The inverse of [`Self::mission_now_s`].
    pub fn bridge_time_at(&self, mission_s: f64) -> Option<Duration> {
        let stamp = self.epoch_us?.saturating_add((mission_s * 1e6).ceil() as i64);
        let bridge_us = match self.source? {
            ClockSource::Utc => stamp.saturating_sub(self.skew_us?),
            ClockSource::Host => stamp,
            ClockSource::Pending { .. } => return None,
        };
        Some(Duration::from_micros(u64::try_from(bridge_us).unwrap_or(0)))
    }

    /// Vehicle `k`'s SYSTEM_TIME (`time_unix_usec`, `time_boot_ms`), heard at bridge time
    /// `now`.
    pub fn observe_system_time(&mut self, k: usize, unix_us: u64, time_boot_ms: u32, now: Duration) -> Claim {
        if unix_us == 0 || k >= self.vehicles.len() || self.source == Some(ClockSource::Host) {
            return Claim::Ignored;
        }
        let Ok(unix_us) = i64::try_from(unix_us) else {
            return self.refuse(k, i64::MAX);
        };
        let skew_us = unix_us - micros(now);
        let boot_us = unix_us - i64::from(time_boot_ms) * 1000;
        match self.skew_us {
            None => {
                self.skew_us = Some(skew_us);
                self.slewed_at = now;
                self.source = Some(ClockSource::Utc);
                if self.epoch == Epoch::Boot {
                    self.epoch_us = Some(boot_us);
                }
            }
            Some(fleet) => {
                let disagreement_us = skew_us.saturating_sub(fleet);
                if disagreement_us.abs() > AGREE_US {
                    return self.refuse(k, disagreement_us);
                }
            }
        }
        let v = &mut self.vehicles[k];
        v.boot_utc_us = Some(match v.boot_utc_us {
            Some(old) if (boot_us - old).abs() <= ANCHOR_JITTER_US => old + (boot_us - old) / 8,
            _ => boot_us,
        });
        v.skew_us = Some(skew_us);
        if now >= self.slewed_at + SLEW_PERIOD {
            self.slew(now);
        }
        Claim::Accepted
    }

    fn refuse(&mut self, k: usize, disagreement_us: i64) -> Claim {
        self.vehicles[k].refused += 1;
        Claim::Refused { disagreement_us }
    }

    /// Moves the skew towards the (lower) median of the vehicles' accepted skews, at
    /// bounded rate.
    fn slew(&mut self, now: Duration) {
        let Some(fleet) = self.skew_us else { return };
        self.skews.clear();
        self.skews.extend(self.vehicles.iter().filter_map(|v| v.skew_us));
        if self.skews.is_empty() {
            return;
        }
        let mid = (self.skews.len() - 1) / 2;
        let median = *self.skews.select_nth_unstable(mid).1;
        let elapsed_us = micros(now.saturating_sub(self.slewed_at));
        let step = elapsed_us.saturating_mul(MAX_SLEW_PPM) / 1_000_000;
        self.skew_us = Some(fleet + (median - fleet).clamp(-step, step));
        self.slewed_at = now;
    }

    /// The time-base stamp, µs, of vehicle `k`'s sample stamped `time_boot_ms`, processed at
    /// bridge time `now`; `None` while waiting for a time base. Within [`AGREE_US`] of the
    /// fleet clock by construction.
    pub fn stamp_us(&mut self, k: usize, time_boot_ms: u32, now: Duration) -> Option<i64> {
        match self.source {
            None => self.source = Some(ClockSource::Pending { since: now }),
            Some(ClockSource::Pending { since }) if now >= since + UTC_WAIT => {
                self.source = Some(ClockSource::Host);
                if self.epoch == Epoch::Boot {
                    self.epoch_us = Some(micros(since));
                }
            }
            _ => {}
        }
        let fleet_us = self.now_us(now)?;
        if self.source == Some(ClockSource::Host) {
            return Some(fleet_us);
        }
        let own = self
            .boot_utc_us(k)
            .map(|b| b + i64::from(time_boot_ms) * 1000)
            .filter(|s| (s - fleet_us).abs() <= AGREE_US);
        Some(own.unwrap_or_else(|| {
            self.samples_restamped += 1;
            fleet_us
        }))
    }

    /// With the "engage" epoch, fixes mission zero at `stamp_us` (the first time only).
    pub fn engaged_at(&mut self, stamp_us: i64) {
        if self.epoch == Epoch::Engage && self.epoch_us.is_none() {
            self.epoch_us = Some(stamp_us);
        }
    }

    /// Mission time of a stamp, s; zero until the epoch is fixed (the reference waits at
    /// the trajectory's start).
    pub fn mission_s(&self, stamp_us: i64) -> f64 {
        self.epoch_us
            .map_or(0.0, |e| stamp_us.saturating_sub(e) as f64 * 1e-6)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOOT: i64 = 1_700_000_000_000_000;

    fn secs(x: f64) -> Duration {
        Duration::from_secs_f64(x)
    }

    /// A vehicle booted at `boot` (UTC, µs) on a host whose bridge time 0 is UTC `BOOT`:
    /// its SYSTEM_TIME at bridge time `at`.
    fn claim(c: &mut MissionClock, k: usize, boot: i64, at: f64) -> Claim {
        let unix = BOOT + (at * 1e6) as i64;
        let boot_ms = ((unix - boot) / 1000) as u32;
        c.observe_system_time(k, unix as u64, boot_ms, secs(at))
    }

    fn time(c: &mut MissionClock, k: usize, ms: u32, now: Duration) -> Option<f64> {
        c.stamp_us(k, ms, now).map(|s| c.mission_s(s))
    }

    #[test]
    fn vehicles_with_utc_share_one_time_base_whatever_the_host_clock() {
        let mut c = MissionClock::new(Epoch::Boot, 2);
        // Vehicle A booted at BOOT, vehicle B 2.5 s later.
        assert_eq!(claim(&mut c, 0, BOOT, 9.0), Claim::Accepted);
        assert_eq!(claim(&mut c, 1, BOOT + 2_500_000, 9.0), Claim::Accepted);
        let a = time(&mut c, 0, 10_000, secs(10.0)).unwrap();
        let b = time(&mut c, 1, 7_500, secs(10.0)).unwrap();
        assert_eq!(a, 10.0);
        assert_eq!(b, 10.0, "the same instant");
        assert_eq!(c.mission_now_s(secs(10.0)), Some(10.0));
    }

    #[test]
    fn bridge_time_at_inverts_the_mission_time() {
        let mut c = MissionClock::new(Epoch::Boot, 1);
        assert_eq!(c.bridge_time_at(5.0), None, "no time base yet");
        claim(&mut c, 0, BOOT + 2_000_000, 9.0);
        for d in [0.0, 5.0, 12.345_678_9, 60.0] {
            let t = c.bridge_time_at(d).unwrap();
            let there = c.mission_now_s(t).unwrap();
            assert!(there >= d - 1e-9 && there < d + 2e-6, "{d}: {there}");
            let before = c.mission_now_s(t - Duration::from_micros(1)).unwrap();
            assert!(before < d, "{d}: {before}");
        }
    }

    #[test]
    fn a_configured_epoch_wins() {
        let mut c = MissionClock::new(Epoch::UnixS(BOOT as f64 * 1e-6 + 4.0), 1);
        claim(&mut c, 0, BOOT, 5.0);
        assert_eq!(time(&mut c, 0, 5_000, secs(5.0)), Some(1.0));
    }

    #[test]
    fn the_engage_epoch_holds_time_at_zero_until_the_first_engagement() {
        let mut c = MissionClock::new(Epoch::Engage, 1);
        claim(&mut c, 0, BOOT, 1.0);
        assert_eq!(time(&mut c, 0, 1_000, secs(1.0)), Some(0.0));
        assert_eq!(c.mission_now_s(secs(1.0)), None, "no epoch yet");
        let stamp = c.stamp_us(0, 2_000, secs(2.0)).unwrap();
        c.engaged_at(stamp);
        c.engaged_at(stamp + 5_000_000);
        assert_eq!(time(&mut c, 0, 3_500, secs(3.5)), Some(1.5));
    }

    #[test]
    fn without_system_time_it_waits_then_falls_back_to_the_host_clock() {
        let mut c = MissionClock::new(Epoch::Boot, 1);
        assert_eq!(time(&mut c, 0, 0, secs(1.0)), None);
        assert_eq!(time(&mut c, 0, 1000, secs(2.0)), None);
        assert_eq!(time(&mut c, 0, 3000, secs(4.0)), Some(3.0));
        assert_eq!(c.source(), Some(ClockSource::Host));
        // A SYSTEM_TIME after the fallback changes nothing.
        assert_eq!(claim(&mut c, 0, BOOT, 5.0), Claim::Ignored);
        assert_eq!(time(&mut c, 0, 5000, secs(5.0)), Some(4.0));
    }

    /// The case found by fuzzing: one vehicle's link claims a UTC 10⁹ s ahead. The claim is
    /// refused and counted; the mission time of every vehicle, that one's included, stays
    /// with the bridge's clock.
    #[test]
    fn a_forged_clock_jump_moves_no_one() {
        let mut c = MissionClock::new(Epoch::Boot, 4);
        for k in 0..4 {
            assert_eq!(claim(&mut c, k, BOOT, 1.0), Claim::Accepted);
        }
        for (i, jump_s) in [1e9, -1e9, 5.0, -3.0, 1.5].iter().enumerate() {
            let at = 2.0 + i as f64 * 0.2;
            let unix = BOOT + ((at + jump_s) * 1e6) as i64;
            let r = c.observe_system_time(2, unix as u64, (at * 1000.0) as u32, secs(at));
            assert!(matches!(r, Claim::Refused { .. }), "{jump_s}: {r:?}");
        }
        // Hostile boot times too: u64::MAX, and a boot clock far from the claimed UTC.
        assert!(matches!(
            c.observe_system_time(2, u64::MAX, 0, secs(3.0)),
            Claim::Refused { .. }
        ));
        assert_eq!(c.stats().claims_refused, 6);
        assert_eq!(c.claims_refused(2), 6);
        assert_eq!(c.claims_refused(1), 0);
        for k in 0..4 {
            assert_eq!(time(&mut c, k, 10_000, secs(10.0)), Some(10.0), "vehicle {k}");
        }
        assert_eq!(c.mission_now_s(secs(10.0)), Some(10.0));
    }

    /// A forged claim that agrees in UTC but lies about the boot clock moves that vehicle's
    /// anchor; its samples then disagree with the fleet clock and are stamped with it, so
    /// even its own mission time stays within the bound.
    #[test]
    fn a_lying_boot_clock_is_stamped_with_the_fleet_clock() {
        let mut c = MissionClock::new(Epoch::Boot, 2);
        claim(&mut c, 0, BOOT, 1.0);
        claim(&mut c, 1, BOOT, 1.0);
        let unix = BOOT + 2_000_000;
        assert_eq!(
            c.observe_system_time(1, unix as u64, u32::MAX, secs(2.0)),
            Claim::Accepted
        );
        let t = time(&mut c, 1, 3_000, secs(3.0)).unwrap();
        assert!((t - 3.0).abs() < 1e-9, "{t}");
        assert_eq!(c.stats().samples_restamped, 1);
    }

    /// A real autopilot's UTC jumps when GPS time arrives after an RTC start. The jumping
    /// vehicle is refused until its time agrees again; the mission goes on at the bridge's
    /// rate throughout.
    #[test]
    fn a_gps_time_arriving_late_neither_jumps_nor_stops_the_mission() {
        let mut c = MissionClock::new(Epoch::Boot, 4);
        for k in 0..4 {
            claim(&mut c, k, BOOT, 0.5);
        }
        let mut last = f64::NEG_INFINITY;
        for step in 0..200u32 {
            let at_ms = 1000 + step * 100;
            let at = f64::from(at_ms) * 1e-3;
            for k in 0..4 {
                // Vehicles 1 and 2 get GPS time 37 s ahead of their RTC at 5 s and 8 s.
                let ahead_s = match k {
                    1 if at >= 5.0 => 37.0,
                    2 if at >= 8.0 => 37.0,
                    _ => 0.0,
                };
                let unix = BOOT + i64::from(at_ms) * 1000 + (ahead_s * 1e6) as i64;
                c.observe_system_time(k, unix as u64, at_ms, secs(at));
                let t = time(&mut c, k, at_ms, secs(at)).unwrap();
                assert!((t - at).abs() < 1e-6, "vehicle {k} at {at}: {t}");
                assert!(t >= last - 1e-9, "time runs on");
                last = last.max(t);
            }
        }
        assert!(c.stats().claims_refused > 0);
    }

    #[test]
    fn the_fleet_clock_slews_to_the_median_at_a_bounded_rate() {
        let mut c = MissionClock::new(Epoch::Boot, 3);
        claim(&mut c, 0, BOOT, 0.0);
        // Every vehicle's UTC runs 0.5 s ahead of the first claim from now on.
        for step in 1..=100 {
            let at = step as f64;
            for k in 0..3 {
                let unix = BOOT + ((at + 0.5) * 1e6) as i64;
                c.observe_system_time(k, unix as u64, (at * 1000.0) as u32, secs(at));
            }
            let behind_us = BOOT + ((at + 0.5) * 1e6) as i64 - c.now_us(secs(at)).unwrap();
            let allowed_us = 500_000 - (at * 1e6) as i64 * MAX_SLEW_PPM / 1_000_000;
            assert!(behind_us >= allowed_us.max(0) - 1, "{at}: {behind_us} µs");
        }
        // 100 s at 1000 ppm is 0.1 s of the 0.5 s slewed.
        let behind_us = BOOT + 100_500_000 - c.now_us(secs(100.0)).unwrap();
        assert!((behind_us - 400_000).abs() <= 1_000, "{behind_us}");
    }

    /// A reboot restarts `time_boot_ms` while UTC runs on: the claim agrees with the fleet
    /// clock, so the vehicle's anchor moves to its new boot.
    #[test]
    fn a_reboot_moves_the_anchor() {
        let mut c = MissionClock::new(Epoch::Boot, 1);
        claim(&mut c, 0, BOOT, 1.0);
        assert_eq!(claim(&mut c, 0, BOOT + 30_000_000, 31.0), Claim::Accepted);
        assert_eq!(c.boot_utc_us(0), Some(BOOT + 30_000_000));
        assert_eq!(time(&mut c, 0, 2_000, secs(32.0)), Some(32.0));
    }
}
