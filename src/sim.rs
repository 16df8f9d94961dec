//! The headless closed loop: every vehicle's controller against the SITL's plant, with no
//! MAVLink, as fast as the CPU allows.
//!
//! One control tick at t_k:
//! 1. each vehicle measures its plant (seeded noise) and computes its tracking errors —
//!    the only thing it publishes;
//! 2. each vehicle runs one controller step on its own measurement and its neighbours'
//!    published errors, then integrates its plant over the tick with F held.
//!
//! Within a phase, vehicles are independent, so large fleets run across cores (rayon).
//! Each vehicle owns its noise stream, so results do not depend on thread scheduling.

use rayon::prelude::*;
use skein_sitl::aircraft::{Plant, PlantInputs, PointMassState, SensorNoise};
use skein_sitl::profile::BoundProfile;

use crate::control::{
    Backstepping, ControlOutput, Controller, FaultTolerant, Graph, NeighbourErrors, OwnState,
    Reference, StepInput, TrackingErrors, Trajectory, Vec3,
};
use crate::report::metrics::{self, MetricSample, Metrics, MetricsRecorder};
use crate::report::trace::Trace;
use crate::scenario::{LawConfig, Scenario};

/// Fleets at least this large step their vehicles in parallel.
const PARALLEL_MIN_VEHICLES: usize = 64;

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

/// One vehicle: its true plant, its profiles, its sensor, and its controller.
#[derive(Debug, Clone)]
pub struct SimVehicle {
    pub plant: Plant,
    pub controller: Controller,
    noise: SensorNoise,
    effectiveness: BoundProfile,
    disturbance_n: BoundProfile,
    gust_neu_mps: BoundProfile,
    offset_m: Vec3,
    measured: OwnState,
    reference: Reference,
    /// The last step's output (applied F, errors, z).
    pub output: ControlOutput,
    neighbour_buf: Vec<NeighbourErrors>,
}

/// A running closed loop.
#[derive(Debug, Clone)]
pub struct Simulation {
    pub vehicles: Vec<SimVehicle>,
    graph: Graph,
    exchange: bool,
    trajectory: Trajectory,
    offsets_m: Vec<Vec3>,
    published: Vec<TrackingErrors>,
    dt_control_s: f64,
    plant_substeps: usize,
    tick: u64,
}

fn build_controller(scenario: &Scenario, k: usize) -> Controller {
    let v = &scenario.vehicles[k];
    let common = scenario.controller.common;
    match &scenario.controller.law {
        LawConfig::Backstepping { variant, xi0_n } => Controller::Backstepping(Backstepping::new(
            common,
            *variant,
            v.mass_estimate_kg,
            *xi0_n,
        )),
        LawConfig::FaultTolerant { options, theta0_n } => Controller::FaultTolerant(
            FaultTolerant::new(common, *options, v.mass_estimate_kg, *theta0_n, v.d_hat0_n),
        ),
    }
}

/// Fills `out` with N_i's published errors (empty without information exchange).
#[inline]
fn gather_neighbours(
    graph: &Graph,
    exchange: bool,
    i: usize,
    published: &[TrackingErrors],
    out: &mut Vec<NeighbourErrors>,
) {
    out.clear();
    if exchange {
        out.extend(
            graph
                .neighbours(i)
                .iter()
                .map(|&(j, weight)| NeighbourErrors {
                    weight,
                    errors: published[j],
                }),
        );
    }
}

impl SimVehicle {
    /// Phase 1: measure and publish errors at `t_s`.
    #[inline]
    fn measure(&mut self, trajectory: &Trajectory, t_s: f64) -> TrackingErrors {
        self.measured = self.noise.measure(&self.plant.state);
        self.reference = trajectory.sample(t_s).offset_by(&self.offset_m);
        TrackingErrors::new(&self.measured, &self.reference)
    }

    /// Phase 2: one controller step, then the plant over the tick with F held.
    #[inline]
    fn control_and_fly(&mut self, ctx: &TickContext<'_>, i: usize, t_s: f64) {
        gather_neighbours(
            ctx.graph,
            ctx.exchange,
            i,
            ctx.published,
            &mut self.neighbour_buf,
        );
        let input = StepInput {
            dt_s: ctx.dt_control_s,
            own: self.measured,
            reference: self.reference,
            neighbours: &self.neighbour_buf,
        };
        self.output = self.controller.step(&input);
        let h = ctx.dt_control_s / ctx.plant_substeps as f64;
        for s in 0..ctx.plant_substeps {
            // Profiles are sampled at the sub-step's midpoint and held across its stages.
            let t_mid = t_s + (s as f64 + 0.5) * h;
            let inputs = PlantInputs {
                force_wind_n: self.output.applied_n,
                effectiveness: self.effectiveness.eval(t_mid),
                disturbance_n: self.disturbance_n.eval(t_mid),
                wind_neu_mps: self.gust_neu_mps.eval(t_mid),
            };
            self.plant.step(&inputs, h);
        }
    }
}

struct TickContext<'a> {
    graph: &'a Graph,
    exchange: bool,
    published: &'a [TrackingErrors],
    dt_control_s: f64,
    plant_substeps: usize,
}

impl Simulation {
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        let p = &scenario.plant;
        let vehicles = scenario
            .vehicles
            .iter()
            .enumerate()
            .map(|(k, v)| SimVehicle {
                plant: Plant::new(v.initial, v.mass_kg, p.airframe, p.placement),
                controller: build_controller(scenario, k),
                noise: SensorNoise::new(p.pos_sigma_m, p.vel_sigma_mps, seed, k as u64),
                effectiveness: p.effectiveness.bind_vehicle(k + 1),
                disturbance_n: p.disturbance_n.bind_vehicle(k + 1),
                gust_neu_mps: p.gust_neu_mps.bind_vehicle(k + 1),
                offset_m: scenario.offsets_m[k],
                measured: v.initial,
                reference: Reference::default(),
                output: ControlOutput::default(),
                neighbour_buf: Vec::with_capacity(scenario.graph.neighbours(k).len()),
            })
            .collect::<Vec<_>>();
        Self {
            published: vec![TrackingErrors::default(); vehicles.len()],
            vehicles,
            graph: scenario.graph.clone(),
            exchange: scenario.controller.information_exchange,
            trajectory: scenario.trajectory,
            offsets_m: scenario.offsets_m.clone(),
            dt_control_s: 1.0 / scenario.control_rate_hz,
            plant_substeps: scenario.plant_steps_per_control(),
            tick: 0,
        }
    }

    /// Simulated time of the next tick, s.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.dt_control_s
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    /// One control tick (both phases).
    pub fn step(&mut self) {
        let t = self.time_s();
        let parallel = self.vehicles.len() >= PARALLEL_MIN_VEHICLES;
        let trajectory = self.trajectory;
        if parallel {
            self.vehicles
                .par_iter_mut()
                .zip(self.published.par_iter_mut())
                .for_each(|(v, out)| *out = v.measure(&trajectory, t));
        } else {
            for (v, out) in self.vehicles.iter_mut().zip(self.published.iter_mut()) {
                *out = v.measure(&trajectory, t);
            }
        }
        let ctx = TickContext {
            graph: &self.graph,
            exchange: self.exchange,
            published: &self.published,
            dt_control_s: self.dt_control_s,
            plant_substeps: self.plant_substeps,
        };
        if parallel {
            self.vehicles
                .par_iter_mut()
                .enumerate()
                .for_each(|(i, v)| v.control_and_fly(&ctx, i, t));
        } else {
            for (i, v) in self.vehicles.iter_mut().enumerate() {
                v.control_and_fly(&ctx, i, t);
            }
        }
        self.tick += 1;
    }

    /// What every vehicle's controller would output for the given measured states at time
    /// `t_s`, without advancing anything. Uses the same neighbour path as [`Self::step`].
    pub fn preview(&self, measured: &[PointMassState], t_s: f64) -> Vec<ControlOutput> {
        let refs: Vec<Reference> = self
            .offsets_m
            .iter()
            .map(|o| self.trajectory.sample(t_s).offset_by(o))
            .collect();
        let published: Vec<TrackingErrors> = measured
            .iter()
            .zip(&refs)
            .map(|(m, r)| TrackingErrors::new(m, r))
            .collect();
        let mut buf = Vec::new();
        (0..measured.len())
            .map(|i| {
                gather_neighbours(&self.graph, self.exchange, i, &published, &mut buf);
                let mut controller = self.vehicles[i].controller.clone();
                let input = StepInput {
                    dt_s: self.dt_control_s,
                    own: measured[i],
                    reference: refs[i],
                    neighbours: &buf,
                };
                controller.step(&input)
            })
            .collect()
    }

    /// True positions and true tracking errors at the current time.
    pub fn truth(&self) -> (Vec<Vec3>, Vec<Vec3>) {
        let centre = self.trajectory.sample(self.time_s());
        let pos: Vec<Vec3> = self
            .vehicles
            .iter()
            .map(|v| v.plant.state.pos_neu_m)
            .collect();
        let e1 = pos
            .iter()
            .zip(&self.offsets_m)
            .map(|(p, o)| p - centre.offset_by(o).pos_neu_m)
            .collect();
        (pos, e1)
    }

    /// The metrics of the true state now.
    pub fn sample_metrics(&self) -> (MetricSample, f64) {
        let (pos, e1) = self.truth();
        let min_speed = self
            .vehicles
            .iter()
            .map(|v| v.plant.state.vel_neu_mps.norm())
            .fold(f64::INFINITY, f64::min);
        let sample = MetricSample {
            t_s: self.time_s(),
            mu1_m: metrics::mu1(&e1),
            mu2_m: metrics::mu2(&pos),
            formation_error_m: metrics::formation_error(&self.graph, &pos, &self.offsets_m),
        };
        (sample, min_speed)
    }

    fn divergence(&self, sample: &MetricSample, bound_m: f64) -> Option<String> {
        for (k, v) in self.vehicles.iter().enumerate() {
            if !v.plant.state.is_finite() || !v.controller.is_finite() {
                return Some(format!(
                    "vehicle {} state became non-finite at t = {:.3} s",
                    k + 1,
                    sample.t_s
                ));
            }
        }
        (sample.mu1_m > bound_m).then(|| {
            format!(
                "μ1 = {:.1} m exceeded {bound_m} m at t = {:.3} s",
                sample.mu1_m, sample.t_s
            )
        })
    }
}

/// Everything a run produces.
#[derive(Debug, Clone)]
pub struct SimResult {
    pub metrics: Metrics,
    pub series: Vec<MetricSample>,
    pub trace: Option<Trace>,
}

/// Runs `scenario` to completion (or divergence).
pub fn run(scenario: &Scenario, options: &RunOptions) -> SimResult {
    let seed = options.seed.unwrap_or(scenario.seed);
    let duration_s = options.duration_s.unwrap_or(scenario.duration_s);
    let mut sim = Simulation::new(scenario, seed);
    let ticks = (duration_s * scenario.control_rate_hz).round() as u64;
    let trace_every = ((scenario.control_rate_hz / scenario.trace_rate_hz).round() as u64).max(1);
    let mut recorder = MetricsRecorder::default();
    let mut trace = options
        .record_trace
        .then(|| Trace::new(scenario.vehicles.len()));
    let mut divergence = None;

    for tick in 0..=ticks {
        let (sample, min_speed) = sim.sample_metrics();
        let keep = tick % trace_every == 0 || tick == ticks;
        recorder.record(sample, min_speed, keep);
        if let Some(reason) = sim.divergence(&sample, scenario.divergence_bound_m) {
            divergence = Some(reason);
            break;
        }
        if tick == ticks {
            break;
        }
        let t = sim.time_s();
        sim.step();
        for v in &sim.vehicles {
            recorder.record_force(t, &v.output.applied_n, v.output.saturated);
        }
        if let (Some(trace), true) = (trace.as_mut(), keep) {
            trace.push(t, &sim.vehicles);
        }
    }
    let metrics = recorder.finish(scenario, duration_s, seed, divergence);
    SimResult {
        metrics,
        series: recorder.series,
        trace,
    }
}
