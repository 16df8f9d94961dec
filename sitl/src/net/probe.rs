//! A latency probe: the SITL's own send and receive timestamps.
//!
//! Each LOCAL_POSITION_NED a vehicle sends is remembered by (vehicle, time_boot_ms) with the
//! host instant it left (the vehicle is its index in the SITL run: a sysid repeats across
//! links); a SET_ATTITUDE_TARGET that arrives for that vehicle carrying the
//! same `time_boot_ms` (the bridge stamps each setpoint with its sample's time) closes the
//! pair: telemetry-to-setpoint latency as the vehicle sees it.
//!
//! Two kinds: [`LatencyProbe::default`] keeps every measurement (benchmarks, which pick
//! their own window and quantiles); [`LatencyProbe::per_second`] keeps only counts per
//! second of host time, bounded whatever the run's length (`skein run`'s `latency.csv`).

use std::collections::HashMap;
use std::time::{Duration, Instant};

/// Samples older than this without an answer are forgotten (and stay unanswered).
const FORGET_AFTER: Duration = Duration::from_secs(2);
/// The most seconds [`PerSecond`] keeps apart (a day); later ones share the last.
pub const MAX_SECONDS: usize = 86_400;

#[derive(Debug, Default)]
pub struct LatencyProbe {
    sent: HashMap<(usize, u32), Instant>,
    /// (when the sample left, latency) for every answered sample (all-keeping probes).
    pub answered: Vec<(Instant, Duration)>,
    /// (vehicle, when) of every sample sent (all-keeping probes).
    pub samples: Vec<(usize, Instant)>,
    /// The per-second counts, for a bounded probe; `None`: it keeps everything.
    per_second: Option<PerSecond>,
    last_prune: Option<Instant>,
}

/// Samples sent and answered on time, per second of host time since `start`.
#[derive(Debug, Clone)]
pub struct PerSecond {
    start: Instant,
    /// A sample is on time if its setpoint arrives within this (the telemetry period:
    /// before the vehicle's next sample).
    pub deadline: Duration,
    /// (samples sent, answered within `deadline`) in second k of the run.
    pub seconds: Vec<(u64, u64)>,
}

impl PerSecond {
    fn bucket(&mut self, at: Instant) -> &mut (u64, u64) {
        let k = (at.saturating_duration_since(self.start).as_secs() as usize).min(MAX_SECONDS - 1);
        if self.seconds.len() <= k {
            self.seconds.resize(k + 1, (0, 0));
        }
        &mut self.seconds[k]
    }

    /// The share of samples answered on time over the seconds the setpoints flowed: from
    /// the second after the first on-time answer to the second before the last (the
    /// partial seconds of discovery and shutdown left out); `None` before that span has a
    /// sample.
    pub fn on_time_fraction(&self) -> Option<f64> {
        let answered = |s: &&(u64, u64)| s.1 > 0;
        let first = self.seconds.iter().position(|s| answered(&s))?;
        let last = self.seconds.iter().rposition(|s| answered(&s))?;
        let span = if last >= first + 2 {
            &self.seconds[first + 1..last]
        } else {
            &self.seconds[first..=last]
        };
        let (sent, on_time) = span.iter().fold((0, 0), |(a, b), s| (a + s.0, b + s.1));
        (sent > 0).then(|| on_time as f64 / sent as f64)
    }
}

impl LatencyProbe {
    /// A probe that keeps only per-second counts from `start`, with `deadline` the
    /// on-time bound.
    pub fn per_second(start: Instant, deadline: Duration) -> Self {
        Self {
            per_second: Some(PerSecond {
                start,
                deadline,
                seconds: Vec::new(),
            }),
            ..Self::default()
        }
    }

    pub fn counts(&self) -> Option<&PerSecond> {
        self.per_second.as_ref()
    }

    /// A sample left for `vehicle`; `commanded`: it was under offboard control, so owed a
    /// setpoint. The per-second counts (the share a run reports) take only those: a vehicle
    /// its pilot took, or one never engaged, is not late. The all-keeping probe keeps every
    /// sample, so a benchmark's vehicle that never engaged counts against it.
    pub fn on_sample_sent(&mut self, vehicle: usize, time_boot_ms: u32, commanded: bool, at: Instant) {
        match self.per_second.as_mut() {
            Some(_) if !commanded => return,
            Some(p) => p.bucket(at).0 += 1,
            None => self.samples.push((vehicle, at)),
        }
        self.sent.insert((vehicle, time_boot_ms), at);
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
            let latency = at.saturating_duration_since(sent);
            match self.per_second.as_mut() {
                Some(p) if latency < p.deadline => p.bucket(sent).1 += 1,
                Some(_) => {}
                None => self.answered.push((sent, latency)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Counts land in the second their sample left; a late or missing answer is a sample
    /// not on time; the fraction leaves out the first and last seconds of the flow.
    #[test]
    fn per_second_counts_samples_where_they_left() {
        let start = Instant::now();
        let ms = |t: u64| start + Duration::from_millis(t);
        let mut p = LatencyProbe::per_second(start, Duration::from_millis(20));
        for k in 0..400u32 {
            // 100 Hz for 4 s; every tenth sample is answered late, every 20th never.
            let t = u64::from(k) * 10;
            p.on_sample_sent(0, k, true, ms(t));
            match k % 20 {
                0 => {}
                10 => p.on_setpoint(0, k, ms(t + 25)),
                _ => p.on_setpoint(0, k, ms(t + 5)),
            }
        }
        let c = p.counts().unwrap();
        assert_eq!(c.seconds.len(), 4);
        assert!(c
            .seconds
            .iter()
            .all(|&(sent, on_time)| sent == 100 && on_time == 90));
        assert_eq!(c.on_time_fraction(), Some(0.9));
        assert!(
            p.samples.is_empty() && p.answered.is_empty(),
            "bounded: nothing kept"
        );
        // A day's worth of seconds at most.
        p.on_sample_sent(
            0,
            10_000,
            true,
            start + Duration::from_secs(10 * MAX_SECONDS as u64),
        );
        assert_eq!(p.counts().unwrap().seconds.len(), MAX_SECONDS);
    }

    /// A vehicle not under offboard control (released, or never engaged) is owed no
    /// setpoint: a run's share leaves its samples out; a benchmark's all-keeping probe
    /// keeps them, so they count against it.
    #[test]
    fn only_commanded_samples_count_in_a_runs_share() {
        let start = Instant::now();
        let ms = |t: u64| start + Duration::from_millis(t);
        let mut run = LatencyProbe::per_second(start, Duration::from_millis(20));
        let mut bench = LatencyProbe::default();
        for k in 0..400u32 {
            let t = u64::from(k) * 10;
            for p in [&mut run, &mut bench] {
                // Vehicle 0 is flown and answered; vehicle 1 was released.
                p.on_sample_sent(0, k, true, ms(t));
                p.on_setpoint(0, k, ms(t + 5));
                p.on_sample_sent(1, k, false, ms(t));
            }
        }
        assert_eq!(run.counts().unwrap().on_time_fraction(), Some(1.0));
        assert_eq!(bench.samples.len(), 800);
        assert_eq!(bench.answered.len(), 400);
    }
}
