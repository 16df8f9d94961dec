//! What a live flight (`skein run`, `skein fly`) leaves for its report: the same
//! [`RunResult`] as `skein sim`'s, from the fleet's positions sampled in mission time and
//! the bridge's controller steps.
//!
//! `skein run` samples the SITL's true state; `skein fly` has only telemetry, so it samples
//! the latest measured position of each vehicle ([`samples_from_records`]).

use super::core::StepRecord;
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
pub fn live_result(
    s: &Scenario,
    samples: &[FleetSample],
    records: &[StepRecord],
    duration_s: f64,
) -> RunResult {
    let n = s.vehicles.len();
    let mut per_slot: Vec<Vec<&StepRecord>> = vec![Vec::new(); n];
    for r in records.iter().filter(|r| r.committed && r.t_s >= 0.0) {
        per_slot[r.slot].push(r);
    }
    for v in per_slot.iter_mut() {
        v.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    }
    let mut recorder = MetricsRecorder::default();
    let mut forces: Vec<&StepRecord> = per_slot.iter().flatten().copied().collect();
    forces.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    for r in &forces {
        recorder.record_force(r.t_s, &r.output.applied_n, r.output.saturated);
    }
    let mut trace = Trace::new(n);
    let mut cursor = vec![0usize; n];
    let mut scratch = metrics::SampleScratch::default();
    let mut mission = MissionRecorder::default();
    let mut member = vec![true; n];
    let mut force_cursor = 0usize;
    let mut separation = s
        .safety
        .map(|c| SeparationRecorder::new(n, c.config.min_separation_m, c.enabled));
    if let Some(sep) = separation.as_mut() {
        let dt_s = 1.0 / s.sitl.telemetry_rate_hz;
        for r in &forces {
            sep.record_step(r.slot, r.t_s, dt_s, &r.safety);
        }
    }
    for sample in samples
        .iter()
        .filter(|x| x.t_s >= 0.0 && x.t_s <= duration_s + 1e-9)
    {
        for (m, mode) in member.iter_mut().zip(&sample.modes) {
            *m = *mode == VehicleMode::Flying(Mode::External);
        }
        while force_cursor < forces.len() && forces[force_cursor].t_s <= sample.t_s {
            mission.record_force(&forces[force_cursor].output.applied_n);
            force_cursor += 1;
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
            let list = &per_slot[k];
            while cursor[k] + 1 < list.len() && list[cursor[k] + 1].t_s <= sample.t_s {
                cursor[k] += 1;
            }
            let latest = list.get(cursor[k]).filter(|r| r.t_s <= sample.t_s);
            (
                latest.map_or(ControlOutput::default(), |r| r.output),
                latest.map_or(Estimates::default(), |r| r.estimates),
                sample.pos_neu_m[k],
            )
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

/// Fleet samples from telemetry alone: every `1/rate_hz` of mission time up to the last
/// record or the scenario's duration, whichever is first, each vehicle's latest measured
/// position (vehicles not yet heard are left at their scenario start). The count is sized by
/// the scenario, never by a time that came in a frame.
pub fn samples_from_records(s: &Scenario, records: &[StepRecord], rate_hz: f64) -> Vec<FleetSample> {
    let mut sorted: Vec<&StepRecord> = records
        .iter()
        .filter(|r| r.t_s >= 0.0 && r.t_s <= s.duration_s)
        .collect();
    sorted.sort_by(|a, b| a.t_s.total_cmp(&b.t_s));
    let Some(end) = sorted.last().map(|r| r.t_s) else {
        return Vec::new();
    };
    let mut pos: Vec<Vec3> = s.vehicles.iter().map(|v| v.initial.pos_neu_m).collect();
    // From telemetry: a committed step, or a HEARTBEAT showing OFFBOARD/GUIDED (a vehicle
    // only listened to, commanded by its own bridge), means formation control.
    let mut modes = vec![VehicleMode::Flying(Mode::Hold); s.vehicles.len()];
    let mut out = Vec::new();
    let mut next = 0usize;
    let steps = (end * rate_hz).floor() as usize;
    for k in 0..=steps {
        let t = k as f64 / rate_hz;
        while next < sorted.len() && sorted[next].t_s <= t {
            let r = sorted[next];
            pos[r.slot] = r.pos_neu_m;
            let external = r.committed || r.mode == Some(Mode::External);
            modes[r.slot] = VehicleMode::Flying(if external {
                Mode::External
            } else {
                r.mode.unwrap_or(Mode::Hold)
            });
            next += 1;
        }
        out.push(FleetSample {
            t_s: t,
            pos_neu_m: pos.clone(),
            min_speed_mps: f64::NAN,
            modes: modes.clone(),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_protocol::setpoint::AttitudeSetpoint;

    fn record(slot: usize, t_s: f64) -> StepRecord {
        StepRecord {
            slot,
            t_s,
            time_boot_ms: 0,
            pos_neu_m: Vec3::new(1.0, 2.0, 3.0),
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

    /// The out-of-memory case found by fuzzing: a record stamped 10⁹ s into the mission
    /// once sized the sample list. Now the scenario's duration bounds it.
    #[test]
    fn a_record_from_the_far_future_does_not_size_the_samples() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-backstepping.toml");
        let s = crate::scenario::load(&path).unwrap();
        let records = [
            record(0, 1.0),
            record(1, 2.0),
            record(2, 1e9),
            record(3, f64::MAX),
        ];
        let samples = samples_from_records(&s, &records, 10.0);
        assert_eq!(samples.len(), 21, "0 … 2 s at 10 Hz");
        assert_eq!(samples.last().unwrap().pos_neu_m[1], Vec3::new(1.0, 2.0, 3.0));
        let only_far = samples_from_records(&s, &[record(0, 1e9)], 10.0);
        assert!(only_far.is_empty());
    }
}
