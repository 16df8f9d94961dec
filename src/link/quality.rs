//! A link's health as an operator reads it: the telemetry rate (own-state samples a
//! second) and the loss, from the gaps in the MAVLink sequence numbers of the autopilot's
//! frames (QGroundControl's measure), both over windows of [`WINDOW`] of bridge time.
//!
//! A frame up to [`LATE`] behind the newest is a duplicate or a late one: received, and a
//! late one takes back the loss its gap had counted. A jump of any other size, forwards
//! by 127 or more or backwards by more than [`LATE`], is a restarted counter (a reboot,
//! another component): the count starts again from it, so it never shows as a burst of
//! loss.

use std::time::Duration;

/// How far behind the newest sequence number a frame may be and still be a late one.
pub const LATE: u8 = 16;

/// How long each measurement window is.
pub const WINDOW: Duration = Duration::from_secs(1);

#[derive(Debug, Clone, Default)]
pub struct LinkQuality {
    last_seq: Option<u8>,
    window_start: Option<Duration>,
    received: u64,
    lost: u64,
    samples: u64,
    /// The last complete window's (samples a second, lost fraction).
    measured: Option<(f64, f64)>,
}

impl LinkQuality {
    /// One frame from the autopilot at bridge time `now`, with its sequence number;
    /// `sample`: an own-state sample the controller used.
    pub fn on_frame(&mut self, now: Duration, seq: u8, sample: bool) {
        let start = *self.window_start.get_or_insert(now);
        match self.last_seq {
            Some(last) => {
                let gap = seq.wrapping_sub(last).wrapping_sub(1);
                if gap < 127 {
                    self.lost += u64::from(gap);
                    self.last_seq = Some(seq);
                } else if gap >= u8::MAX - LATE {
                    // A duplicate (gap 255) or a late frame, counted lost when its gap opened.
                    if gap != u8::MAX {
                        self.lost = self.lost.saturating_sub(1);
                    }
                } else {
                    self.last_seq = Some(seq);
                }
            }
            None => self.last_seq = Some(seq),
        }
        self.received += 1;
        self.samples += u64::from(sample);
        let elapsed = now.saturating_sub(start);
        if elapsed >= WINDOW {
            let total = self.received + self.lost;
            self.measured = Some((
                self.samples as f64 / elapsed.as_secs_f64(),
                self.lost as f64 / total.max(1) as f64,
            ));
            self.window_start = Some(now);
            (self.received, self.lost, self.samples) = (0, 0, 0);
        }
    }

    /// Own-state samples a second over the last window.
    pub fn telemetry_hz(&self) -> Option<f64> {
        self.measured.map(|m| m.0)
    }

    /// The fraction of the autopilot's frames lost over the last window, 0..1.
    pub fn loss(&self) -> Option<f64> {
        self.measured.map(|m| m.1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ms(t: u64) -> Duration {
        Duration::from_millis(t)
    }

    #[test]
    fn every_fourth_frame_lost_is_a_quarter_across_the_wrap() {
        let mut q = LinkQuality::default();
        assert_eq!(q.loss(), None, "nothing measured yet");
        // 50 Hz, sequence from 200 (it wraps past 255), every fourth frame missing.
        let mut seq: u8 = 200;
        let mut t = 0;
        for k in 0..200u64 {
            if k % 4 != 3 {
                q.on_frame(ms(t), seq, true);
            }
            seq = seq.wrapping_add(1);
            t += 20;
        }
        let loss = q.loss().unwrap();
        assert!((loss - 0.25).abs() < 0.02, "{loss}");
        // 37.5 samples a second arrive of the 50 sent.
        let hz = q.telemetry_hz().unwrap();
        assert!((hz - 37.5).abs() < 1.5, "{hz}");
    }

    #[test]
    fn duplicates_reordering_and_restarts_are_not_loss() {
        let mut q = LinkQuality::default();
        // One window (0–1000 ms).
        let frames = [10u8, 11, 11, 13, 12, 14, 15, 3, 4, 5, 6];
        for (k, s) in frames.into_iter().enumerate() {
            q.on_frame(ms(k as u64 * 100), s, false);
        }
        // 12 came late, not lost; 15 → 3 is a restarted counter, not 244 frames lost.
        assert_eq!(q.loss(), Some(0.0));
        assert_eq!(q.telemetry_hz(), Some(0.0), "no samples among them");
    }
}
