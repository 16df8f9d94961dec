//! The headless closed loop: every vehicle's controller against the SITL's plant, with no
//! MAVLink, as fast as the CPU allows.
//!
//! Each control tick at t_k, each vehicle
//! 1. runs one controller step on its own measurement and its neighbours' errors, both
//!    taken at t_k;
//! 2. integrates its plant to t_{k+1} with F held;
//! 3. measures its plant (seeded noise) at t_{k+1} and publishes its tracking errors —
//!    the only thing a vehicle shares.
//!
//! Within a phase, vehicles are independent, so large fleets run across cores (rayon).
//! Each vehicle owns its noise stream, so results do not depend on thread scheduling.

use rayon::prelude::*;
use skein_sitl::aircraft::{Plant, PlantInputs, PointMassState, SensorNoise};
use skein_sitl::profile::{FleetProfile, LanePool, ProfileSampler};

use crate::control::{
    Backstepping, CommonConfig, ControlOutput, Controller, FaultTolerant, Graph, NeighbourErrors, OwnState,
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

/// The controller side of one vehicle: what it senses, its law, its last output.
#[derive(Debug, Clone)]
struct Agent {
    controller: Controller,
    noise: SensorNoise,
    offset_m: Vec3,
    measured: OwnState,
    reference: Reference,
    output: ControlOutput,
    neighbour_buf: Vec<NeighbourErrors>,
}

/// The plant side's time-varying inputs, evaluated for a range of vehicles at once.
#[derive(Debug, Clone)]
struct Profiles {
    effectiveness: FleetProfile,
    disturbance_n: FleetProfile,
    gust_neu_mps: FleetProfile,
    rate_hz: Option<f64>,
}

/// Per-chunk sampling state and buffers for profile evaluation, reused every tick.
#[derive(Debug, Clone, Default)]
struct Scratch {
    samplers: [ProfileSampler; 3],
    values: [Vec<Vec3>; 3],
    pool: LanePool,
}

impl Profiles {
    /// Fills `inputs` for vehicles with 1-based indices `lanes_i` at `t_s`.
    fn fill(
        &self,
        t_s: f64,
        lanes_i: &[f64],
        agents: &[Agent],
        inputs: &mut [PlantInputs],
        sc: &mut Scratch,
    ) {
        let profiles = [&self.effectiveness, &self.disturbance_n, &self.gust_neu_mps];
        for ((profile, sampler), values) in profiles.into_iter().zip(&mut sc.samplers).zip(&mut sc.values) {
            values.resize(lanes_i.len(), Vec3::zeros());
            sampler.values(profile, self.rate_hz, t_s, lanes_i, values, &mut sc.pool);
        }
        for (k, (input, agent)) in inputs.iter_mut().zip(agents).enumerate() {
            *input = PlantInputs {
                force_wind_n: agent.output.applied_n,
                effectiveness: sc.values[0][k],
                disturbance_n: sc.values[1][k],
                wind_neu_mps: sc.values[2][k],
            };
        }
    }
}

/// A running closed loop. Vehicles are stored column-wise (agents, plants, inputs), so
/// that plants can be stepped in batches.
#[derive(Debug, Clone)]
pub struct Simulation {
    agents: Vec<Agent>,
    plants: Vec<Plant>,
    profiles: Profiles,
    /// 1-based vehicle indices, the `i` of the profile expressions.
    lanes_i: Vec<f64>,
    inputs: Vec<PlantInputs>,
    /// Vehicles per parallel task, and one scratch per task.
    chunk: usize,
    scratch: Vec<Scratch>,
    /// Errors measured at the current tick's time, read by every controller.
    published: Vec<TrackingErrors>,
    /// Errors measured at the next tick's time, written during this tick.
    next_published: Vec<TrackingErrors>,
    graph: Graph,
    exchange: bool,
    trajectory: Trajectory,
    offsets_m: Vec<Vec3>,
    dt_control_s: f64,
    plant_substeps: usize,
    tick: u64,
    /// Scratch for [`Self::sample_metrics`]: true positions and true errors.
    truth_pos: Vec<Vec3>,
    truth_e1: Vec<Vec3>,
}

/// Vehicle `k`'s controller as the scenario sets it up, with `common` settings (the
/// scenario's own for `skein sim`, [`Scenario::live_common`] in live flight).
pub fn controller_for(scenario: &Scenario, k: usize, common: CommonConfig) -> Controller {
    let v = &scenario.vehicles[k];
    match &scenario.controller.law {
        LawConfig::Backstepping { variant, xi0_n } => {
            Controller::Backstepping(Backstepping::new(common, *variant, v.mass_estimate_kg, *xi0_n))
        }
        LawConfig::FaultTolerant { options, theta0_n } => Controller::FaultTolerant(FaultTolerant::new(
            common,
            *options,
            v.mass_estimate_kg,
            *theta0_n,
            v.d_hat0_n,
        )),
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
        out.extend(graph.neighbours(i).iter().map(|&(j, weight)| NeighbourErrors {
            weight,
            errors: published[j],
        }));
    }
}

impl Agent {
    /// Phase 1: measure and publish errors at `t_s`.
    #[inline]
    fn measure(&mut self, plant: &Plant, trajectory: &Trajectory, t_s: f64) -> TrackingErrors {
        self.measured = self.noise.measure(&plant.state);
        self.reference = trajectory.sample(t_s).offset_by(&self.offset_m);
        TrackingErrors::new(&self.measured, &self.reference)
    }

    /// Phase 2a: one controller step on own measurement and neighbours' errors.
    #[inline]
    fn control(&mut self, ctx: &TickContext<'_>, i: usize) {
        gather_neighbours(ctx.graph, ctx.exchange, i, ctx.published, &mut self.neighbour_buf);
        let input = StepInput {
            dt_s: ctx.dt_control_s,
            own: self.measured,
            reference: self.reference,
            neighbours: &self.neighbour_buf,
        };
        self.output = self.controller.step(&input);
    }
}

struct TickContext<'a> {
    graph: &'a Graph,
    exchange: bool,
    published: &'a [TrackingErrors],
    trajectory: &'a Trajectory,
    dt_control_s: f64,
    plant_substeps: usize,
}

/// What zipping the column chunks yields, before it becomes a [`Chunk`].
type ChunkParts<'a> = (
    usize,
    (
        (
            ((&'a mut [Agent], &'a mut [Plant]), &'a mut [PlantInputs]),
            &'a mut Scratch,
        ),
        &'a mut [TrackingErrors],
    ),
);

/// One parallel task's share of phase 2: vehicles `first .. first + agents.len()`.
struct Chunk<'a> {
    first: usize,
    agents: &'a mut [Agent],
    plants: &'a mut [Plant],
    inputs: &'a mut [PlantInputs],
    scratch: &'a mut Scratch,
    /// Where this chunk publishes its errors for the next tick.
    next: &'a mut [TrackingErrors],
}

/// One tick for a chunk: controllers at t, the plants to t_next with F held (profiles
/// sampled at each sub-step's midpoint, held across its RK4 stages), then measurements at
/// t_next.
fn tick_chunk(
    ctx: &TickContext<'_>,
    profiles: &Profiles,
    lanes_i: &[f64],
    (t, t_next): (f64, f64),
    c: Chunk<'_>,
) {
    for (k, agent) in c.agents.iter_mut().enumerate() {
        agent.control(ctx, c.first + k);
    }
    let lanes = &lanes_i[c.first..c.first + c.agents.len()];
    let h = ctx.dt_control_s / ctx.plant_substeps as f64;
    for s in 0..ctx.plant_substeps {
        let t_mid = t + (s as f64 + 0.5) * h;
        profiles.fill(t_mid, lanes, c.agents, c.inputs, c.scratch);
        Plant::step_batch(c.plants, c.inputs, h);
    }
    for ((agent, plant), out) in c.agents.iter_mut().zip(c.plants.iter()).zip(c.next.iter_mut()) {
        *out = agent.measure(plant, ctx.trajectory, t_next);
    }
}

impl Simulation {
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        let p = &scenario.plant;
        let n = scenario.vehicles.len();
        let agents = (0..n)
            .map(|k| Agent {
                controller: controller_for(scenario, k, scenario.controller.common),
                noise: SensorNoise::new(p.pos_sigma_m, p.vel_sigma_mps, seed, k as u64),
                offset_m: scenario.offsets_m[k],
                measured: scenario.vehicles[k].initial,
                reference: Reference::default(),
                output: ControlOutput::default(),
                neighbour_buf: Vec::with_capacity(scenario.graph.neighbours(k).len()),
            })
            .collect();
        let plants = scenario
            .vehicles
            .iter()
            .map(|v| Plant::new(v.initial, v.mass_kg, p.airframe, p.placement))
            .collect();
        let profiles = Profiles {
            effectiveness: p.effectiveness.for_fleet(),
            disturbance_n: p.disturbance_n.for_fleet(),
            gust_neu_mps: p.gust_neu_mps.for_fleet(),
            rate_hz: p.profile_rate_hz,
        };
        // A few chunks per thread balance the load without a task per vehicle.
        let chunk = if n >= PARALLEL_MIN_VEHICLES {
            n.div_ceil(4 * rayon::current_num_threads()).max(16)
        } else {
            n.max(1)
        };
        let mut sim = Self {
            agents,
            plants,
            profiles,
            lanes_i: (1..=n).map(|i| i as f64).collect(),
            inputs: vec![PlantInputs::nominal(Vec3::zeros()); n],
            chunk,
            scratch: vec![Scratch::default(); n.div_ceil(chunk)],
            published: vec![TrackingErrors::default(); n],
            next_published: vec![TrackingErrors::default(); n],
            graph: scenario.graph.clone(),
            exchange: scenario.controller.information_exchange,
            trajectory: scenario.trajectory.clone(),
            offsets_m: scenario.offsets_m.clone(),
            dt_control_s: 1.0 / scenario.control_rate_hz,
            plant_substeps: scenario.plant_steps_per_control(),
            tick: 0,
            truth_pos: Vec::with_capacity(n),
            truth_e1: Vec::with_capacity(n),
        };
        // Phase 1 of the first tick: everyone measures at t = 0.
        for ((a, p), out) in sim
            .agents
            .iter_mut()
            .zip(&sim.plants)
            .zip(sim.published.iter_mut())
        {
            *out = a.measure(p, &sim.trajectory, 0.0);
        }
        sim
    }

    /// Simulated time of the next tick, s.
    pub fn time_s(&self) -> f64 {
        self.tick as f64 * self.dt_control_s
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    pub fn len(&self) -> usize {
        self.plants.len()
    }

    pub fn is_empty(&self) -> bool {
        self.plants.is_empty()
    }

    /// Vehicle `i`'s true plant.
    pub fn plant(&self, i: usize) -> &Plant {
        &self.plants[i]
    }

    /// Vehicle `i`'s controller.
    pub fn controller(&self, i: usize) -> &Controller {
        &self.agents[i].controller
    }

    /// Vehicle `i`'s last controller output.
    pub fn output(&self, i: usize) -> &ControlOutput {
        &self.agents[i].output
    }

    /// One control tick: every vehicle's controller on the errors published at t_k, its
    /// plant to t_{k+1}, then its measurement at t_{k+1} (published for the next tick).
    /// One parallel region per tick: measuring right after flying needs only the vehicle's
    /// own plant, and the errors are double-buffered so no task reads what another writes.
    pub fn step(&mut self) {
        let t = self.time_s();
        let t_next = (self.tick + 1) as f64 * self.dt_control_s;
        let ctx = TickContext {
            graph: &self.graph,
            exchange: self.exchange,
            published: &self.published,
            trajectory: &self.trajectory,
            dt_control_s: self.dt_control_s,
            plant_substeps: self.plant_substeps,
        };
        let (chunk, profiles, lanes_i) = (self.chunk, &self.profiles, &self.lanes_i[..]);
        let run = |(k, ((((agents, plants), inputs), scratch), next)): ChunkParts<'_>| {
            let c = Chunk {
                first: k * chunk,
                agents,
                plants,
                inputs,
                scratch,
                next,
            };
            tick_chunk(&ctx, profiles, lanes_i, (t, t_next), c);
        };
        if self.plants.len() >= PARALLEL_MIN_VEHICLES {
            self.agents
                .par_chunks_mut(chunk)
                .zip(self.plants.par_chunks_mut(chunk))
                .zip(self.inputs.par_chunks_mut(chunk))
                .zip(self.scratch.par_iter_mut())
                .zip(self.next_published.par_chunks_mut(chunk))
                .enumerate()
                .for_each(run);
        } else {
            self.agents
                .chunks_mut(chunk)
                .zip(self.plants.chunks_mut(chunk))
                .zip(self.inputs.chunks_mut(chunk))
                .zip(self.scratch.iter_mut())
                .zip(self.next_published.chunks_mut(chunk))
                .enumerate()
                .for_each(run);
        }
        std::mem::swap(&mut self.published, &mut self.next_published);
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
                let mut controller = self.agents[i].controller.clone();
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

    /// The metrics of the true state now, and the lowest true speed. Reuses buffers: this
    /// runs at every control tick.
    pub fn sample_metrics(&mut self) -> (MetricSample, f64) {
        self.truth_pos.clear();
        self.truth_pos
            .extend(self.plants.iter().map(|p| p.state.pos_neu_m));
        let sample = metrics::sample_at(
            self.time_s(),
            &self.trajectory,
            &self.graph,
            &self.offsets_m,
            &self.truth_pos,
            &mut self.truth_e1,
        );
        let min_speed = self
            .plants
            .iter()
            .map(|p| p.state.vel_neu_mps.norm())
            .fold(f64::INFINITY, f64::min);
        (sample, min_speed)
    }

    fn divergence(&self, sample: &MetricSample, bound_m: f64) -> Option<String> {
        for (k, (p, a)) in self.plants.iter().zip(&self.agents).enumerate() {
            if !p.state.is_finite() || !a.controller.is_finite() {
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
    let mut trace = options.record_trace.then(|| Trace::new(scenario.vehicles.len()));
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
        for i in 0..sim.len() {
            let o = sim.output(i);
            recorder.record_force(t, &o.applied_n, o.saturated);
        }
        if let (Some(trace), true) = (trace.as_mut(), keep) {
            trace.push(t, &sim);
        }
    }
    let metrics = recorder.finish(scenario, duration_s, seed, divergence);
    SimResult {
        metrics,
        series: recorder.series,
        trace,
    }
}
