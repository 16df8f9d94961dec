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

use std::time::Duration;

use crate::scenario::Epoch;

/// How long to wait for a UTC-bearing SYSTEM_TIME before falling back to the host clock.
pub const UTC_WAIT: Duration = Duration::from_secs(3);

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

#[derive(Debug, Clone, PartialEq)]
pub struct MissionClock {
    epoch: Epoch,
    /// Mission zero as a stamp, once known.
    epoch_us: Option<i64>,
    source: Option<ClockSource>,
}

impl MissionClock {
    pub fn new(epoch: Epoch) -> Self {
        Self {
            epoch,
            epoch_us: match epoch {
                Epoch::UnixS(s) => Some((s * 1e6).round() as i64),
                Epoch::Engage | Epoch::Boot => None,
            },
            source: None,
        }
    }

    pub fn source(&self) -> Option<ClockSource> {
        self.source
    }

    /// Mission zero as a stamp, once fixed.
    pub fn epoch_us(&self) -> Option<i64> {
        self.epoch_us
    }

    /// The time-base stamp, µs, of a sample stamped `time_boot_ms` by a vehicle whose boot
    /// UTC is `boot_utc_us` (if known), processed at bridge time `now`. `None` while
    /// waiting for a time base, or for a vehicle without UTC in a UTC-timed fleet.
    pub fn stamp_us(&mut self, boot_utc_us: Option<i64>, time_boot_ms: u32, now: Duration) -> Option<i64> {
        match (self.source, boot_utc_us) {
            (None | Some(ClockSource::Pending { .. }), Some(boot)) => {
                self.source = Some(ClockSource::Utc);
                if self.epoch == Epoch::Boot {
                    self.epoch_us = Some(boot);
                }
            }
            (None, None) => self.source = Some(ClockSource::Pending { since: now }),
            (Some(ClockSource::Pending { since }), None) if now >= since + UTC_WAIT => {
                self.source = Some(ClockSource::Host);
                if self.epoch == Epoch::Boot {
                    self.epoch_us = Some(since.as_micros() as i64);
                }
            }
            _ => {}
        }
        match (self.source?, boot_utc_us) {
            (ClockSource::Utc, Some(boot)) => Some(boot + i64::from(time_boot_ms) * 1000),
            (ClockSource::Utc, None) | (ClockSource::Pending { .. }, _) => None,
            (ClockSource::Host, _) => Some(now.as_micros() as i64),
        }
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
        self.epoch_us.map_or(0.0, |e| (stamp_us - e) as f64 * 1e-6)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BOOT: i64 = 1_700_000_000_000_000;

    fn time(c: &mut MissionClock, boot: Option<i64>, ms: u32, now: Duration) -> Option<f64> {
        c.stamp_us(boot, ms, now).map(|s| c.mission_s(s))
    }

    #[test]
    fn vehicles_with_utc_share_one_time_base_whatever_the_host_clock() {
        let mut c = MissionClock::new(Epoch::Boot);
        // Vehicle A booted at BOOT, vehicle B 2.5 s later; host times are arbitrary.
        let a = time(&mut c, Some(BOOT), 10_000, Duration::from_secs(100)).unwrap();
        let b = time(&mut c, Some(BOOT + 2_500_000), 7_500, Duration::from_secs(3)).unwrap();
        assert_eq!(a, 10.0);
        assert_eq!(b, 10.0, "the same instant");
    }

    #[test]
    fn a_configured_epoch_wins() {
        let mut c = MissionClock::new(Epoch::UnixS(BOOT as f64 * 1e-6 + 4.0));
        assert_eq!(time(&mut c, Some(BOOT), 5_000, Duration::ZERO), Some(1.0));
    }

    #[test]
    fn the_engage_epoch_holds_time_at_zero_until_the_first_engagement() {
        let mut c = MissionClock::new(Epoch::Engage);
        assert_eq!(time(&mut c, Some(BOOT), 1_000, Duration::ZERO), Some(0.0));
        let stamp = c.stamp_us(Some(BOOT), 2_000, Duration::ZERO).unwrap();
        c.engaged_at(stamp);
        c.engaged_at(stamp + 5_000_000);
        assert_eq!(time(&mut c, Some(BOOT), 3_500, Duration::ZERO), Some(1.5));
    }

    #[test]
    fn without_system_time_it_waits_then_falls_back_to_the_host_clock() {
        let mut c = MissionClock::new(Epoch::Boot);
        let s = |x: f64| Duration::from_secs_f64(x);
        assert_eq!(time(&mut c, None, 0, s(1.0)), None);
        assert_eq!(time(&mut c, None, 1000, s(2.0)), None);
        assert_eq!(time(&mut c, None, 3000, s(4.0)), Some(3.0));
        assert_eq!(c.source(), Some(ClockSource::Host));
    }
}
