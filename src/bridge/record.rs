//! What a live flight (`skein run`, `skein fly`) leaves for its report: the same
//! [`RunResult`] as `skein sim`'s, from the fleet's positions sampled in mission time and
//! the bridge's controller steps.
//!
//! `skein run` samples the SITL's true state; `skein fly` has only telemetry, so it samples
//! the latest measured position of each vehicle ([`samples_from_log`]). The steps come
//! from the bounded [`StepLog`].

use super::step_log::StepLog;
use crate::control::{ControlOutput, Estimates, Vec3};
use crate::mission::{MissionRecorder, VehicleMode};
use crate::report::metrics::{self, MetricsRecorder};
use crate::report::separation::SeparationRecorder;
use crate::report::trace::Trace;
use crate::report::RunResult;
use crate::scenario::Scenario;
use skein_protocol::mode::Mode;

/// The fleet at one instant of mission time.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetSample {
    pub t_s: f64,
    pub pos_neu_m: Vec<Vec3>,
    pub min_speed_mps: f64,
    /// Each vehicle's mode; External means under formation control.
    pub modes: Vec<VehicleMode>,
}

/// Metrics, series and trace of a live run. `samples` must be in increasing mission time;
/// only those at t ≥ 0 count, as do only the steps that commanded a vehicle.
pub fn live_result(s: &Scenario, samples: &[FleetSample], log: &StepLog, duration_s: f64) -> RunResult {
    let n = s.vehicles.len();
    let mut recorder = MetricsRecorder::default();
    let (max_abs_force_n, saturated_until_s) = log.force_folds();
    recorder.record_force(0.0, &max_abs_force_n, false);
    if let Some(t) = saturated_until_s {
        recorder.record_force(t, &Vec3::zeros(), true);
    }
    let mut trace = Trace::new(n);
    let mut periods: Vec<_> = (0..n).map(|k| log.periods(k).peekable()).collect();
    let mut latest: Vec<Option<(ControlOutput, Estimates)>> = vec![None; n];
    let mut scratch = metrics::SampleScratch::default();
    let mut mission = MissionRecorder::default();
    let mut member = vec![true; n];
    let mut separation = log.separation().cloned();
    for sample in samples
        .iter()
        .filter(|x| x.t_s >= 0.0 && x.t_s <= duration_s + 1e-9)
    {
        for (m, mode) in member.iter_mut().zip(&sample.modes) {
            *m = *mode == VehicleMode::Flying(Mode::External);
        }
        // Each vehicle's periods up to this sample: the forces since the last sample, and
        // its latest committed step.
        let until = log.periods_until(sample.t_s);
        for (k, list) in periods.iter_mut().enumerate() {
            while let Some((_, p)) = list.next_if(|(j, _)| *j <= until) {
                if let Some(f) = p.force_sup_n {
                    mission.record_force(&f);
                }
                if let Some((_, output, estimates)) = p.committed {
                    latest[k] = Some((output, estimates));
                }
            }
        }
        mission.record(
            sample.t_s,
            &s.plan,
            &s.graph,
            &sample.pos_neu_m,
            &sample.modes,
            &member,
        );
        let m = metrics::sample_at(
            sample.t_s,
            s.plan.centre(sample.t_s).pos_neu_m,
            &s.plan,
            &s.graph,
            &sample.pos_neu_m,
            Some(&member),
            &mut scratch,
        );
        recorder.record(m, sample.min_speed_mps, true);
        if let Some(sep) = separation.as_mut() {
            sep.record_positions(sample.t_s, &sample.pos_neu_m, &sample.modes);
        }
        let rows = (0..n).map(|k| {
            let (output, estimates) = latest[k].unwrap_or_default();
            (output, estimates, sample.pos_neu_m[k])
        });
        trace.push_rows(sample.t_s, rows);
    }
    let mut metrics = recorder.finish(s.run_header(duration_s, s.seed), None);
    metrics.control_rate_hz = s.sitl.telemetry_rate_hz;
    if let Some(last) = samples
        .iter()
        .rev()
        .find(|x| x.t_s >= 0.0 && x.t_s <= duration_s + 1e-9)
    {
        metrics.final_pos_neu_m = last.pos_neu_m.iter().map(|p| [p.x, p.y, p.z]).collect();
        metrics.final_t_s = Some(last.t_s);
    }
    let (report, separation_series) = separation.map(SeparationRecorder::finish).unzip();
    metrics.separation = report;
    RunResult {
        metrics,
        series: recorder.series,
        trace: Some(trace),
        mission: mission.samples,
        separation: separation_series.unwrap_or_default(),
    }
}

/// How far [`samples_from_log`] carries a measured position forward, s: a telemetry
/// period or two. A vehicle silent for longer stays where it was last heard.
const CARRY_AT_MOST_S: f64 = 0.25;

/// Where a vehicle measured at `pos` and `vel` at `at_s` is at `t_s` (`t_s ≥ at_s`), at
/// constant velocity for at most [`CARRY_AT_MOST_S`]: the report's errors then pair a
/// position and the reference at one instant. Uncarried, a sample up to one telemetry
/// period old reads up to 1 m behind at 50 m/s: the JSBSim flight's μ1 read 0.59–0.71 m
/// at 60 s where the controller's own errors stayed within 0.21 m over the last 10 s;
/// carried, 0.14 m.
fn position_at(t_s: f64, at_s: f64, pos: Vec3, vel: Vec3) -> Vec3 {
    let dt_s = t_s - at_s;
    if dt_s > 0.0 && dt_s <= CARRY_AT_MOST_S && vel.iter().all(|x| x.is_finite()) {
        pos + vel * dt_s
    } else {
        pos
    }
}

/// Fleet samples from telemetry alone: every `1/rate` of mission time (the log's trace
/// rate) up to the last step or the scenario's duration, whichever is first, each
/// vehicle's latest measured position carried to the sample's instant ([`position_at`];
/// vehicles not yet heard are left at their scenario start). The count is sized by the
/// scenario, never by a time that came in a frame.
pub fn samples_from_log(s: &Scenario, log: &StepLog) -> Vec<FleetSample> {
    let Some(end) = log.last_t_s() else {
        return Vec::new();
    };
    let n = s.vehicles.len();
    // Each vehicle's latest measured (time, position, velocity); not yet heard: its start.
    let mut heard: Vec<(f64, Vec3, Vec3)> = s
        .vehicles
        .iter()
        .map(|v| (f64::NEG_INFINITY, v.initial.pos_neu_m, Vec3::zeros()))
        .collect();
    // From telemetry: a committed step, or a HEARTBEAT showing OFFBOARD/GUIDED (a vehicle
    // only listened to, commanded by its own bridge), means formation control.
    let mut modes = vec![VehicleMode::Flying(Mode::Hold); n];
    let mut periods: Vec<_> = (0..n).map(|k| log.periods(k).peekable()).collect();
    let mut out = Vec::new();
    let steps = log.periods_until(end);
    for k in 0..=steps {
        let t_s = k as f64 / s.trace_rate_hz;
        for (slot, list) in periods.iter_mut().enumerate() {
            while let Some((_, p)) = list.next_if(|(j, _)| *j <= k) {
                heard[slot] = (p.latest_t_s, p.pos_neu_m, p.vel_neu_mps);
                modes[slot] = VehicleMode::Flying(if p.external {
                    Mode::External
                } else {
                    p.mode.unwrap_or(Mode::Hold)
                });
            }
        }
        out.push(FleetSample {
            t_s,
            pos_neu_m: heard
                .iter()
                .map(|&(at_s, pos, vel)| position_at(t_s, at_s, pos, vel))
                .collect(),
            min_speed_mps: f64::NAN,
            modes: modes.clone(),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bridge::core::StepRecord;
    use crate::bridge::step_log::Period;
    use skein_protocol::setpoint::AttitudeSetpoint;

    fn record(slot: usize, t_s: f64) -> StepRecord {
        StepRecord {
            slot,
            t_s,
            time_boot_ms: 0,
            pos_neu_m: Vec3::new(1.0, 2.0, 3.0),
            vel_neu_mps: Vec3::zeros(),
            output: ControlOutput::default(),
            estimates: Estimates::default(),
            setpoint: AttitudeSetpoint {
                roll_rad: 0.0,
                pitch_rad: 0.0,
                yaw_rad: 0.0,
                thrust: 0.5,
            },
            committed: true,
            sent: true,
            neighbours: Default::default(),
            mode: Some(Mode::External),
            safety: Default::default(),
        }
    }

    fn paper() -> Scenario {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
        crate::scenario::load(&path).unwrap()
    }

    fn log_of(s: &Scenario, records: &[StepRecord]) -> StepLog {
        let mut log = StepLog::new(s);
        for r in records {
            log.push(r);
        }
        log
    }

    /// The out-of-memory case found by fuzzing: a record stamped 10⁹ s into the mission
    /// once sized the sample list. Now the scenario's duration bounds it.
    #[test]
    fn a_record_from_the_far_future_does_not_size_the_samples() {
        let s = paper();
        let records = [
            record(0, 1.0),
            record(1, 2.0),
            record(2, 1e9),
            record(3, f64::MAX),
        ];
        let samples = samples_from_log(&s, &log_of(&s, &records));
        assert_eq!(samples.len(), 201, "0 … 2 s at the paper's 100 Hz trace");
        assert_eq!(samples.last().unwrap().pos_neu_m[1], Vec3::new(1.0, 2.0, 3.0));
        let only_far = samples_from_log(&s, &log_of(&s, &[record(0, 1e9)]));
        assert!(only_far.is_empty());
    }

    /// The log's memory is sized by the scenario: a minute of the paper's four vehicles
    /// at 1 kHz (240 000 steps, out of order within each period) keeps one entry per
    /// vehicle and trace period, and the folds still see every step.
    #[test]
    fn the_log_keeps_one_entry_per_vehicle_and_trace_period() {
        let s = paper();
        let mut log = StepLog::new(&s);
        for step in 0..60_000u32 {
            for slot in 0..4 {
                // Pairs swapped: 1, 0, 3, 2, … ms.
                let t_s = f64::from(step ^ 1) * 1e-3;
                let mut r = record(slot, t_s);
                r.output.applied_n = Vec3::new(f64::from(step % 7), 0.0, -(slot as f64));
                r.output.saturated = step == 31_337;
                log.push(&r);
            }
        }
        assert_eq!(log.kept(), 4 * 6001, "periods 0..=6000 of 60 s at 100 Hz");
        assert_eq!(log.setpoint_checks(&[0, 1, 2, 3]), (0, 240_000));
        let (max_f, saturated_until) = log.force_folds();
        assert_eq!(max_f, Vec3::new(6.0, 0.0, 3.0));
        assert_eq!(saturated_until, Some(f64::from(31_337u32 ^ 1) * 1e-3));
    }

    /// Against keeping every step: at every sample on the trace grid, each vehicle's
    /// latest committed step at or before it, its latest position, and the largest force
    /// since the sample before, from random steps in random order.
    #[test]
    fn the_log_sees_at_each_grid_sample_what_every_step_would_show() {
        use proptest::prelude::*;
        let s = paper();
        let step = (0usize..4, 0.0f64..6.0, any::<bool>(), -50.0f64..50.0);
        proptest!(ProptestConfig::with_cases(64), |(steps in prop::collection::vec(step, 1..400))| {
            let records: Vec<StepRecord> = steps
                .iter()
                .map(|&(slot, t_s, committed, f)| {
                    let mut r = record(slot, t_s);
                    r.committed = committed;
                    r.pos_neu_m = Vec3::new(t_s, f, 0.0);
                    r.output.applied_n = Vec3::new(f, 0.0, 0.0);
                    r.estimates.mass_kg = t_s;
                    r
                })
                .collect();
            let log = log_of(&s, &records);
            let mut previous = f64::NEG_INFINITY;
            for k in 0..=600u32 {
                let t = f64::from(k) / s.trace_rate_hz;
                let until = log.periods_until(t);
                for slot in 0..4 {
                    // Every step, kept: the latest at or before t (the later arrival on a tie).
                    let upto = |r: &&StepRecord| r.slot == slot && r.t_s <= t;
                    let want_latest = records.iter().filter(upto).max_by(|a, b| a.t_s.total_cmp(&b.t_s));
                    let want_committed = records
                        .iter()
                        .filter(upto)
                        .filter(|r| r.committed)
                        .max_by(|a, b| a.t_s.total_cmp(&b.t_s))
                        .map(|r| r.estimates.mass_kg);
                    let kept: Vec<&Period> = log
                        .periods(slot)
                        .filter(|(j, _)| *j <= until)
                        .map(|(_, p)| p)
                        .collect();
                    let got_latest = kept.last().map(|p| p.pos_neu_m.x);
                    let got_committed = kept
                        .iter()
                        .rev()
                        .find_map(|p| p.committed)
                        .map(|(_, _, e)| e.mass_kg);
                    prop_assert_eq!(got_latest, want_latest.map(|r| r.pos_neu_m.x));
                    prop_assert_eq!(got_committed, want_committed);
                    let want_force = records
                        .iter()
                        .filter(|r| r.slot == slot && r.committed && r.t_s <= t && r.t_s > previous)
                        .map(|r| r.output.applied_n.x.abs())
                        .reduce(f64::max);
                    let got_force = log
                        .periods(slot)
                        .filter(|(j, _)| *j <= until && (k == 0 || *j > log.periods_until(previous)))
                        .filter_map(|(_, p)| p.force_sup_n)
                        .map(|f| f.x)
                        .reduce(f64::max);
                    prop_assert_eq!(got_force, want_force);
                }
                previous = t;
            }
        });
    }

    /// `skein fly`'s samples pair each position with the reference at one instant: a
    /// vehicle measured at 50 Hz, 7 ms off the 10 Hz grid, flying 50 m/s, is sampled where
    /// it is at each grid instant (not where it was up to 20 ms before); one silent for a
    /// second stays where it was last heard.
    #[test]
    fn samples_carry_each_position_to_their_instant() {
        let mut s = paper();
        s.trace_rate_hz = 10.0;
        let vel = Vec3::new(0.0, 50.0, -1.0);
        let truth = |t: f64| Vec3::new(10.0, 0.0, 300.0) + vel * t;
        let mut log = StepLog::new(&s);
        for j in 0..200 {
            let t_s = 0.007 + f64::from(j) * 0.02;
            for slot in 0..2 {
                // Vehicle 2 falls silent after 1 s.
                if slot == 1 && t_s > 1.0 {
                    continue;
                }
                let mut r = record(slot, t_s);
                r.pos_neu_m = truth(t_s);
                r.vel_neu_mps = vel;
                log.push(&r);
            }
        }
        let samples = samples_from_log(&s, &log);
        for x in samples.iter().filter(|x| x.t_s > 0.05) {
            assert!((x.pos_neu_m[0] - truth(x.t_s)).norm() < 1e-9, "at {} s", x.t_s);
        }
        let late = samples.iter().find(|x| x.t_s > 2.0).unwrap();
        assert!(
            (late.pos_neu_m[1] - truth(0.987)).norm() < 1e-9,
            "last heard at 0.987 s"
        );
    }
}
