//! Telling an autopilot's reboot from reordering and forgery, by its boot clock.
//!
//! A reboot restarts `time_boot_ms` (and the link's sequence, but one byte wraps every 256
//! frames, about a second of telemetry here, so a restart cannot be told from loss by it).
//! A stamp far behind the newest one is a reboot only when the clock it belongs to goes
//! on: [`CONFIRM`] stamps in a row, each newer than the last and none from the old clock
//! in between. UDP reordering moves a stamp by milliseconds, not [`BACKSTEP_MS`]; a lone
//! forged stamp, or forged ones interleaved with the vehicle's own, never confirm. (A
//! steady forgery on an unsigned link can: it can also command the vehicle. Signing is
//! the answer to that.)

/// A stamp at least this far behind the newest is not reordering, ms.
pub const BACKSTEP_MS: u32 = 1_000;
/// Stamps of the new clock in a row that confirm a reboot.
pub const CONFIRM: u32 = 3;
/// The new clock's stamps must follow each other this closely to count as a run, ms.
const RUN_GAP_MS: u32 = 5_000;

/// What one stamp says.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// The boot clock known (or the first stamp).
    Same,
    /// Far behind: perhaps a new boot, not yet confirmed. Use nothing it stamps.
    Maybe,
    /// A new boot, confirmed by this stamp: the vehicle rebooted.
    Rebooted,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BootWatch {
    newest_ms: Option<u32>,
    /// A candidate new clock: its newest stamp and how many in a row.
    candidate: Option<(u32, u32)>,
}

impl BootWatch {
    /// The newest stamp of the boot clock known.
    pub fn newest(&self) -> Option<u32> {
        self.newest_ms
    }

    /// One `time_boot_ms` from the vehicle's autopilot.
    pub fn observe(&mut self, t_ms: u32) -> Verdict {
        let Some(newest) = self.newest_ms else {
            self.newest_ms = Some(t_ms);
            return Verdict::Same;
        };
        if t_ms.saturating_add(BACKSTEP_MS) > newest {
            // The known clock: a stamp that moves it on proves the old boot alive.
            if t_ms > newest {
                self.newest_ms = Some(t_ms);
                self.candidate = None;
            }
            return Verdict::Same;
        }
        match self.candidate {
            Some((last, run)) if t_ms > last && t_ms - last <= RUN_GAP_MS => {
                if run + 1 >= CONFIRM {
                    self.newest_ms = Some(t_ms);
                    self.candidate = None;
                    return Verdict::Rebooted;
                }
                self.candidate = Some((t_ms, run + 1));
            }
            _ => self.candidate = Some((t_ms, 1)),
        }
        Verdict::Maybe
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn feed(w: &mut BootWatch, stamps: impl IntoIterator<Item = u32>) -> Vec<Verdict> {
        stamps.into_iter().map(|t| w.observe(t)).collect()
    }

    #[test]
    fn a_restarted_clock_is_a_reboot_on_its_third_stamp() {
        let mut w = BootWatch::default();
        assert!(feed(&mut w, (0..500).map(|k| 10_000 + 20 * k))
            .iter()
            .all(|&v| v == Verdict::Same));
        let after = feed(&mut w, [15, 35, 55, 75]);
        assert_eq!(
            after,
            [Verdict::Maybe, Verdict::Maybe, Verdict::Rebooted, Verdict::Same]
        );
    }

    /// Forged old stamps interleaved with the vehicle's own never confirm; a lone one is
    /// forgotten as soon as the real clock moves on.
    #[test]
    fn forgeries_among_the_real_clock_are_no_reboot() {
        let mut w = BootWatch::default();
        let mut t = 50_000;
        for k in 0..1_000u32 {
            t += 20;
            assert_eq!(w.observe(t), Verdict::Same);
            let forged = 100 + k; // ever newer, far behind
            assert_ne!(w.observe(forged), Verdict::Rebooted);
        }
    }

    proptest! {
        /// Reordering within the backstep window never looks like a reboot.
        #[test]
        fn reordering_is_never_a_reboot(jitter in proptest::collection::vec(0u32..900, 1..400)) {
            let mut w = BootWatch::default();
            for (k, j) in jitter.iter().enumerate() {
                let t = 100_000 + 20 * k as u32;
                prop_assert_eq!(w.observe(t.saturating_sub(*j)), Verdict::Same);
            }
        }
    }
}
