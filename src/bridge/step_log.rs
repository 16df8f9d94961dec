//! What a live flight keeps of the bridge's controller steps, for its report: folds of
//! every step (the force metrics, the safety filter's activity, the setpoint checks) and,
//! per vehicle, one entry per trace period, so that its memory is sized by the scenario
//! (vehicles × duration × trace rate, within the trace's own budget) and not by the
//! control rate or by how long the flight ran.
//!
//! It once kept every step (320 B each): 85 MiB resident after 10 s of a 1000-vehicle
//! `skein fly` (measured at the ninth stop of #14), and, computed, 1.15 GB an hour for the
//! paper's four vehicles at 250 Hz.
//!
//! Period k holds the steps with mission time in ((k − 1)/rate, k/rate] (period 0: t = 0),
//! so a sample at k/rate sees exactly the steps at or before it, as the report did when
//! it kept them all. A sample between grid points sees the steps up to the grid point
//! before it; `skein run` samples its SITL on the grid.

use super::core::StepRecord;
use crate::control::{ControlOutput, Estimates, Vec3};
use crate::mission::expect;
use crate::report::separation::SeparationRecorder;
use crate::scenario::Scenario;
use skein_protocol::mode::Mode;
use skein_sitl::mapping::AirframeLimits;

/// A vehicle's steps in one trace period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Period {
    /// The period's latest step, committed or not: when, where the vehicle was and how
    /// fast it flew, and whether it was under formation control (a committed step, or a
    /// HEARTBEAT showing OFFBOARD/GUIDED) or else in which mode.
    pub latest_t_s: f64,
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
    pub external: bool,
    pub mode: Option<Mode>,
    /// The period's latest committed step: when, its output and estimates.
    pub committed: Option<(f64, ControlOutput, Estimates)>,
    /// The largest |F| (per axis) of its committed steps.
    pub force_sup_n: Option<Vec3>,
}

/// One vehicle's kept steps.
#[derive(Debug, Clone, Default)]
struct SlotLog {
    steps: usize,
    bad_setpoints: usize,
    /// (period, its steps), in increasing period: steps come nearly in order, so this is
    /// an append with a rare insertion (a B-tree's half-full nodes would double it).
    periods: Vec<(u64, Period)>,
}

impl SlotLog {
    /// Period `k`'s entry, made if it is new.
    fn period_mut(&mut self, k: u64, fresh: Period) -> &mut Period {
        let at = match self.periods.last() {
            Some((last, _)) if *last == k => self.periods.len() - 1,
            Some((last, _)) if *last > k => match self.periods.binary_search_by_key(&k, |(j, _)| *j) {
                Ok(at) => at,
                Err(at) => {
                    self.periods.insert(at, (k, fresh));
                    at
                }
            },
            _ => {
                self.periods.push((k, fresh));
                self.periods.len() - 1
            }
        };
        &mut self.periods[at].1
    }
}

/// The bridge's controller steps as a live report needs them; see the module docs.
#[derive(Debug, Clone)]
pub struct StepLog {
    rate_hz: f64,
    duration_s: f64,
    limits: AirframeLimits,
    telemetry_dt_s: f64,
    slots: Vec<SlotLog>,
    max_abs_force_n: Vec3,
    saturated_until_s: Option<f64>,
    separation: Option<SeparationRecorder>,
}

impl StepLog {
    /// For scenario `s`: its vehicles, trace rate, duration, setpoint limits and safety
    /// filter.
    pub fn new(s: &Scenario) -> Self {
        let n = s.vehicles.len();
        Self {
            rate_hz: s.trace_rate_hz,
            duration_s: s.duration_s,
            limits: s.airframe_limits(),
            telemetry_dt_s: 1.0 / s.sitl.telemetry_rate_hz,
            slots: vec![SlotLog::default(); n],
            max_abs_force_n: Vec3::zeros(),
            saturated_until_s: None,
            separation: s
                .safety
                .map(|c| SeparationRecorder::new(n, c.config.min_separation_m, c.enabled)),
        }
    }

    /// The trace period that holds mission time `t_s` (≥ 0).
    fn period_of(&self, t_s: f64) -> u64 {
        (t_s * self.rate_hz - 1e-9).ceil().max(0.0) as u64
    }

    /// The last period whose steps a sample at `t_s` sees.
    pub fn periods_until(&self, t_s: f64) -> u64 {
        (t_s * self.rate_hz + 1e-9).floor().max(0.0) as u64
    }

    /// Takes in one step. Steps of one vehicle may come in any order.
    pub fn push(&mut self, r: &StepRecord) {
        let Some(slot) = self.slots.get_mut(r.slot) else {
            return;
        };
        slot.steps += 1;
        if !expect::setpoint_in_limits(&r.setpoint, &self.limits) {
            slot.bad_setpoints += 1;
        }
        let counts = r.t_s >= 0.0;
        if r.committed && counts {
            self.max_abs_force_n = self.max_abs_force_n.sup(&r.output.applied_n.abs());
            if r.output.saturated {
                self.saturated_until_s = Some(self.saturated_until_s.map_or(r.t_s, |t| t.max(r.t_s)));
            }
            if let Some(sep) = self.separation.as_mut() {
                sep.record_step(r.slot, r.t_s, self.telemetry_dt_s, &r.safety);
            }
        }
        // Nothing after the mission's end is ever sampled (and NaN fails both tests).
        if !(counts && r.t_s <= self.duration_s) {
            return;
        }
        let k = self.period_of(r.t_s);
        let slot = &mut self.slots[r.slot];
        let p = slot.period_mut(
            k,
            Period {
                latest_t_s: f64::NEG_INFINITY,
                pos_neu_m: r.pos_neu_m,
                vel_neu_mps: r.vel_neu_mps,
                external: false,
                mode: None,
                committed: None,
                force_sup_n: None,
            },
        );
        // Ties go to the later arrival, as a stable sort by time would give them.
        if r.t_s >= p.latest_t_s {
            p.latest_t_s = r.t_s;
            p.pos_neu_m = r.pos_neu_m;
            p.vel_neu_mps = r.vel_neu_mps;
            p.external = r.committed || r.mode == Some(Mode::External);
            p.mode = r.mode;
        }
        if r.committed {
            if p.committed.is_none_or(|(t, _, _)| r.t_s >= t) {
                p.committed = Some((r.t_s, r.output, r.estimates));
            }
            let f = r.output.applied_n.abs();
            p.force_sup_n = Some(p.force_sup_n.map_or(f, |s| s.sup(&f)));
        }
    }

    /// Each vehicle's periods, in increasing order.
    pub fn periods(&self, slot: usize) -> impl Iterator<Item = (u64, &Period)> {
        self.slots
            .get(slot)
            .into_iter()
            .flat_map(|s| s.periods.iter().map(|(k, p)| (*k, p)))
    }

    /// The latest step of any vehicle within the mission, s.
    pub fn last_t_s(&self) -> Option<f64> {
        self.slots
            .iter()
            .filter_map(|s| s.periods.last())
            .map(|(_, p)| p.latest_t_s)
            .reduce(f64::max)
    }

    /// (setpoints out of limits, setpoints) of the vehicles in `slots`.
    pub fn setpoint_checks(&self, slots: &[usize]) -> (usize, usize) {
        slots
            .iter()
            .filter_map(|&k| self.slots.get(k))
            .fold((0, 0), |(bad, all), s| (bad + s.bad_setpoints, all + s.steps))
    }

    /// The largest |F| per axis of every committed step at t ≥ 0, and the last time one
    /// was saturated.
    pub fn force_folds(&self) -> (Vec3, Option<f64>) {
        (self.max_abs_force_n, self.saturated_until_s)
    }

    /// The safety filter's per-step account so far, if the scenario has one.
    pub fn separation(&self) -> Option<&SeparationRecorder> {
        self.separation.as_ref()
    }

    /// Entries kept, over all vehicles (what bounds the memory).
    pub fn kept(&self) -> usize {
        self.slots.iter().map(|s| s.periods.len()).sum()
    }
}
