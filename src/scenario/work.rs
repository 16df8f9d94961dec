//! The work a run implies, bounded before it starts (issue #16 §3: a mutated config with
//! `duration_s = 1e12` made `skein check` hang, and `plant_rate_hz = 1e308` passed
//! validation and never ended).
//!
//! Each rate and duration has a range ([`RANGES`], also in the README's "Scenario
//! files"), and the products that size loops and buffers have budgets: plant steps over
//! the fleet, trace samples, and the feasibility check's samples. A scenario, or a CLI
//! override of its duration, that exceeds one is refused with the field and the numbers.

use super::Scenario;

/// The longest run, s: a day.
pub const MAX_DURATION_S: f64 = 86_400.0;
/// The fastest plant, control, trace, profile or telemetry rate, Hz.
pub const MAX_RATE_HZ: f64 = 100_000.0;
/// The longest time constant or timeout, s: an hour.
pub const MAX_TIME_S: f64 = 3_600.0;
/// Plant steps over the whole fleet (at ~100 ns a step, under twenty minutes of CPU).
pub const MAX_FLEET_STEPS: f64 = 1e10;
/// Trace samples over the whole fleet (a sample is a few hundred bytes when recorded).
pub const MAX_TRACE_SAMPLES: f64 = 2e7;
/// The feasibility check's reference samples over the fleet (one per 0.1 s).
pub const MAX_FEASIBILITY_SAMPLES: f64 = 2e7;

/// Every ranged field: (field, highest, unit). The lower bound is the validator's own
/// (positive or non-negative) check.
pub const RANGES: &[(&str, f64, &str)] = &[
    ("scenario.duration_s", MAX_DURATION_S, "s"),
    ("scenario.plant_rate_hz", MAX_RATE_HZ, "Hz"),
    ("scenario.control_rate_hz", MAX_RATE_HZ, "Hz"),
    ("scenario.trace_rate_hz", MAX_RATE_HZ, "Hz"),
    ("plant.profile_rate_hz", MAX_RATE_HZ, "Hz"),
    ("sitl.telemetry_rate_hz", MAX_RATE_HZ, "Hz"),
    ("sitl.inner_loop_tau_s", MAX_TIME_S, "s"),
    ("sitl.offboard_loss_s", MAX_TIME_S, "s"),
    ("sitl.guided_timeout_s", MAX_TIME_S, "s"),
    ("bridge.prestream_s", MAX_TIME_S, "s"),
    ("bridge.retry_initial_s", MAX_TIME_S, "s"),
    ("bridge.retry_max_s", MAX_TIME_S, "s"),
    ("bridge.own_stale_s", MAX_TIME_S, "s"),
    ("bridge.neighbour_max_age_s", MAX_TIME_S, "s"),
    ("bridge.heartbeat_timeout_s", MAX_TIME_S, "s"),
    ("bridge.shutdown_timeout_s", MAX_TIME_S, "s"),
    ("bridge.discovery_timeout_s", MAX_TIME_S, "s"),
    ("guard.divergence_s", MAX_TIME_S, "s"),
];

/// The highest value of `field` and its unit, if it has a range.
pub fn range_of(field: &str) -> Option<(f64, &'static str)> {
    RANGES
        .iter()
        .find(|(f, ..)| *f == field)
        .map(|&(_, hi, unit)| (hi, unit))
}

impl Scenario {
    /// Why flying `duration_s` of this scenario is refused: the field to blame and the
    /// reason, or `None` when the work it implies is within every budget.
    pub fn work_problem(&self, duration_s: f64) -> Option<(&'static str, String)> {
        let n = self.vehicles.len() as f64;
        if !(duration_s > 0.0 && duration_s <= MAX_DURATION_S) {
            return Some((
                "scenario.duration_s",
                format!("{duration_s} s is outside (0, {MAX_DURATION_S}] s"),
            ));
        }
        let steps = duration_s * self.plant_rate_hz * n;
        if steps > MAX_FLEET_STEPS {
            return Some((
                "scenario.plant_rate_hz",
                format!(
                    "{duration_s} s at {} Hz for {n} vehicles is {steps:.3e} plant steps, over the budget of \
                     {MAX_FLEET_STEPS:.0e}: shorten the run or lower the rate",
                    self.plant_rate_hz
                ),
            ));
        }
        let samples = duration_s * self.trace_rate_hz * n;
        if samples > MAX_TRACE_SAMPLES {
            return Some((
                "scenario.trace_rate_hz",
                format!(
                    "{duration_s} s at {} Hz for {n} vehicles is {samples:.3e} trace samples, over the budget \
                     of {MAX_TRACE_SAMPLES:.0e}: shorten the run or lower the rate",
                    self.trace_rate_hz
                ),
            ));
        }
        let checks = duration_s / super::feasibility::STEP_S * n;
        if checks > MAX_FEASIBILITY_SAMPLES {
            return Some((
                "scenario.duration_s",
                format!(
                    "{duration_s} s for {n} vehicles is {checks:.3e} feasibility samples (one per \
                     {} s), over the budget of {MAX_FEASIBILITY_SAMPLES:.0e}",
                    super::feasibility::STEP_S
                ),
            ));
        }
        None
    }
}
