//! A whole headless run: options, the tick loop with its recording and expectations, and
//! its result.

use super::{Simulation, PARALLEL_MIN_VEHICLES};
use crate::mission::{self, MissionRecorder};
use crate::report::metrics::MetricsRecorder;
use crate::report::separation::SeparationRecorder;
use crate::report::trace::Trace;
use crate::report::RunResult;
use crate::scenario::Scenario;

/// How to run a scenario.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// Overrides the scenario's duration.
    pub duration_s: Option<f64>,
    /// Overrides the scenario's seed.
    pub seed: Option<u64>,
    /// Keep the per-vehicle trace (memory grows with vehicles × trace rate × time).
    pub record_trace: bool,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            duration_s: None,
            seed: None,
            record_trace: true,
        }
    }
}

/// Runs `job` on one of the thread pool's workers when a fleet of `vehicles` steps in
/// parallel: from a thread outside the pool, every tick is handed to the pool and waited
/// for, two context switches per tick.
pub(super) fn on_pool_worker<R: Send>(vehicles: usize, job: impl FnOnce() -> R + Send) -> R {
    if vehicles >= PARALLEL_MIN_VEHICLES {
        rayon::scope(|_| job())
    } else {
        job()
    }
}

/// Runs `scenario` to completion (or divergence).
pub fn run(scenario: &Scenario, options: &RunOptions) -> RunResult {
    run_reporting(scenario, options, |_| {})
}

/// How often [`run_reporting`] reports progress, in control ticks.
const PROGRESS_EVERY_TICKS: u64 = 1000;

/// [`run`], calling `progress(t_s)` with the simulated time every
/// [`PROGRESS_EVERY_TICKS`] ticks (a terminal's progress bar).
pub fn run_reporting(
    scenario: &Scenario,
    options: &RunOptions,
    progress: impl FnMut(f64) + Send,
) -> RunResult {
    on_pool_worker(scenario.vehicles.len(), || run_here(scenario, options, progress))
}

/// [`run_reporting`] on the calling thread.
fn run_here(scenario: &Scenario, options: &RunOptions, mut progress: impl FnMut(f64)) -> RunResult {
    let seed = options.seed.unwrap_or(scenario.seed);
    let duration_s = options.duration_s.unwrap_or(scenario.duration_s);
    let mut sim = Simulation::new(scenario, seed);
    let ticks = (duration_s * scenario.control_rate_hz).round() as u64;
    let trace_every = ((scenario.control_rate_hz / scenario.trace_rate_hz).round() as u64).max(1);
    let mut recorder = MetricsRecorder::default();
    let mut trace = options.record_trace.then(|| Trace::new(scenario.vehicles.len()));
    let mut divergence = None;
    let record_mission = !scenario.events.is_empty() || !scenario.expects.is_empty();
    let mut mission_rec = MissionRecorder::default();
    let bounds = scenario.bounds();
    let (mut bad_forces, mut forces) = (0usize, 0usize);
    let mut separation = scenario
        .safety
        .map(|s| SeparationRecorder::new(scenario.vehicles.len(), s.config.min_separation_m, s.enabled));

    for tick in 0..=ticks {
        if tick % PROGRESS_EVERY_TICKS == 0 {
            progress(sim.time_s());
        }
        let (sample, min_speed) = sim.sample_metrics();
        let keep = tick % trace_every == 0 || tick == ticks;
        recorder.record(sample, min_speed, keep);
        if record_mission && keep {
            sim.record_mission(&mut mission_rec);
        }
        if keep {
            sim.check_guards();
            if let Some(r) = separation.as_mut() {
                sim.record_separation(r);
            }
        }
        if let Some(reason) = sim.divergence(&sample, scenario.divergence_bound_m) {
            divergence = Some(reason);
            break;
        }
        if tick == ticks {
            break;
        }
        let t = sim.time_s();
        sim.step();
        for i in 0..sim.len() {
            if !sim.commanded(i) {
                continue;
            }
            let (applied_n, saturated) = sim.applied(i);
            recorder.record_force(t, &applied_n, saturated);
            if record_mission {
                mission_rec.record_force(&applied_n);
            }
            forces += 1;
            if !bounds.contains(&applied_n) {
                bad_forces += 1;
            }
        }
        // Its own pass: the force loop above runs at every tick for every vehicle, and
        // without `[safety]` it should carry nothing of the filter's.
        if let Some(r) = separation.as_mut() {
            for i in (0..sim.len()).filter(|&i| sim.commanded(i)) {
                r.record_step(i, t, sim.dt_control_s, &sim.filter_step(i));
            }
        }
        if let (Some(trace), true) = (trace.as_mut(), keep) {
            trace.push_rows(
                t,
                (0..sim.len()).map(|i| (sim.output(i), sim.estimates(i), sim.plant_state(i).pos_neu_m)),
            );
        }
    }
    let mut metrics = recorder.finish(scenario.run_header(duration_s, seed), divergence);
    metrics.final_pos_neu_m = (0..sim.len())
        .map(|i| {
            let p = sim.plant_state(i).pos_neu_m;
            [p.x, p.y, p.z]
        })
        .collect();
    // Where the run stopped: its end, or its divergence.
    metrics.final_t_s = Some(sim.time_s());
    let cx = mission::expect::Context {
        events: &scenario.events,
        setpoints: (bad_forces, forces),
        infeasible: &scenario.infeasible,
    };
    metrics.expectations = mission::evaluate(&scenario.expects, &mission_rec.samples, &cx);
    // A run in which the guard acted fails (a run in which it did not is unchanged).
    let trips: Vec<(usize, String)> = sim
        .guard_trips()
        .iter()
        .map(|(k, t, b)| (k + 1, format!("at {t:.1} s, {b}")))
        .collect();
    if !trips.is_empty() {
        metrics.expectations.push(mission::expect::guard_check(&trips));
    }
    let (report, separation_series) = separation.map(SeparationRecorder::finish).unzip();
    metrics.separation = report;
    RunResult {
        metrics,
        series: recorder.series,
        trace,
        mission: mission_rec.samples,
        separation: separation_series.unwrap_or_default(),
    }
}
