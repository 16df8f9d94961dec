//! Ingress noise, told to the operator at most once a second: a flood of junk, frames from
//! unknown systems or a second source, refused signatures and refused samples would
//! otherwise be one log line per frame (50 000 a second is easy to send), or nothing at
//! all. Pure: the service hands it counters and the time.

use std::fmt::Write as _;
use std::time::{Duration, Instant};

/// The least time between two noise lines.
pub const EVERY: Duration = Duration::from_secs(1);

/// Running totals of what the bridge heard but did not believe.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Noise {
    /// Byte runs that were not valid frames.
    pub junk: u64,
    pub unknown_system: u64,
    pub second_source: u64,
    pub sources_refused: u64,
    pub signing_refused: u64,
    /// Own-state samples refused, and HEARTBEATs that contradicted discovery.
    pub samples_refused: u64,
    pub inconsistent_heartbeats: u64,
}

impl Noise {
    fn fields(&self) -> [(&'static str, u64); 7] {
        [
            ("byte runs not frames", self.junk),
            ("frames from unknown systems", self.unknown_system),
            ("claims of a known sysid from a second source", self.second_source),
            ("frames from sources beyond the cap", self.sources_refused),
            ("signing refusals", self.signing_refused),
            ("samples refused", self.samples_refused),
            ("inconsistent heartbeats", self.inconsistent_heartbeats),
        ]
    }
}

/// Turns rising totals into at most one line per [`EVERY`].
#[derive(Debug, Default)]
pub struct NoiseWarner {
    told: Noise,
    /// When the totals were last read (and told, if they had risen).
    told_at: Option<Instant>,
}

impl NoiseWarner {
    /// Whether [`NoiseWarner::poll`] could say anything now: the totals need reading only
    /// then (on a large fleet, reading them is a pass over every session).
    pub fn due(&self, now: Instant) -> bool {
        self.told_at.is_none_or(|t| now.duration_since(t) >= EVERY)
    }

    /// The line to log now, if the totals rose since the last line and that was at least
    /// [`EVERY`] ago: what rose, by how much, over how long.
    pub fn poll(&mut self, now: Instant, totals: Noise) -> Option<String> {
        if !self.due(now) {
            return None;
        }
        if totals == self.told {
            // Checked: nothing rose since `told_at`, so the next rise is timed from now.
            self.told_at = Some(now);
            return None;
        }
        let mut line = String::new();
        for ((name, new), (_, old)) in totals.fields().into_iter().zip(self.told.fields()) {
            if new > old {
                let sep = if line.is_empty() { "" } else { ", " };
                let _ = write!(line, "{sep}{} {name}", new - old);
            }
        }
        let over = self.told_at.map_or(String::new(), |t| {
            format!(" in the last {:.1} s", now.duration_since(t).as_secs_f64())
        });
        // (A first line has no interval: its totals are all the run has seen.)
        self.told = totals;
        self.told_at = Some(now);
        (!line.is_empty()).then(|| format!("ingress noise{over}: {line} (refused and counted)"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A flood of a million frames over 10 s makes at most 11 lines, each saying what rose;
    /// a quiet link says nothing.
    #[test]
    fn a_flood_is_told_at_most_once_a_second() {
        let start = Instant::now();
        let mut w = NoiseWarner::default();
        let mut totals = Noise::default();
        let mut lines = Vec::new();
        for k in 0..1_000_000u64 {
            totals.junk += 1;
            if k % 2 == 0 {
                totals.unknown_system += 1;
            }
            let now = start + Duration::from_micros(k * 10);
            lines.extend(w.poll(now, totals));
        }
        assert!((10..=11).contains(&lines.len()), "{}", lines.len());
        assert_eq!(
            lines[0],
            "ingress noise: 1 byte runs not frames, 1 frames from unknown systems (refused and counted)"
        );
        assert!(
            lines[1].contains(
                "in the last 1.0 s: 100000 byte runs not frames, 50000 frames from unknown systems"
            ),
            "{}",
            lines[1]
        );
        // The last second's rise is told at the next look; after that, nothing new is
        // nothing said, however much later.
        let rest = w
            .poll(start + Duration::from_secs(60), totals)
            .expect("the remainder");
        assert!(rest.contains("99999 byte runs not frames"), "{rest}");
        assert_eq!(w.poll(start + Duration::from_secs(120), totals), None);
    }
}
