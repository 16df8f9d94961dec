//! A latency probe for benchmarks: the SITL's own send and receive timestamps.
//!
//! Each LOCAL_POSITION_NED a vehicle sends is remembered by (vehicle, time_boot_ms) with the
//! host instant it left (the vehicle is its index in the SITL run: a sysid repeats across
//! links); a SET_ATTITUDE_TARGET that arrives for that vehicle carrying the
//! same `time_boot_ms` (the bridge stamps each setpoint with its sample's time) closes the
//! pair: telemetry-to-setpoint latency as the vehicle sees it.

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Samples older than this without an answer are forgotten (and stay unanswered).
const FORGET_AFTER: Duration = Duration::from_secs(2);

#[derive(Debug, Default)]
pub struct LatencyProbe {
    sent: HashMap<(usize, u32), Instant>,
    /// (when the sample left, latency) for every answered sample.
    pub answered: Vec<(Instant, Duration)>,
    /// (vehicle, when) of every sample sent.
    pub samples: Vec<(usize, Instant)>,
    last_prune: Option<Instant>,
}

impl LatencyProbe {
    pub fn on_sample_sent(&mut self, vehicle: usize, time_boot_ms: u32, at: Instant) {
        self.sent.insert((vehicle, time_boot_ms), at);
        self.samples.push((vehicle, at));
        if self
            .last_prune
            .is_none_or(|p| at.duration_since(p) > FORGET_AFTER)
        {
            self.sent.retain(|_, t| at.duration_since(*t) < FORGET_AFTER);
            self.last_prune = Some(at);
        }
    }

    /// Takes in another run's measurements whose vehicle 0 is this run's vehicle `first`
    /// (a SITL instance flying part of the fleet).
    pub fn absorb(&mut self, other: LatencyProbe, first: usize) {
        self.answered.extend(other.answered);
        self.samples
            .extend(other.samples.into_iter().map(|(k, at)| (k + first, at)));
    }

    pub fn on_setpoint(&mut self, vehicle: usize, time_boot_ms: u32, at: Instant) {
        if let Some(sent) = self.sent.remove(&(vehicle, time_boot_ms)) {
            self.answered.push((sent, at.duration_since(sent)));
        }
    }
}
