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
//!
//! A mission's events act at the start of the tick they fall in: plant events are already
//! in the profiles, plan events in the [`Plan`]; link cuts, pilot switches, losses, leaves
//! and gain changes go through each vehicle's [`Autonomy`], which hands a vehicle to its
//! autopilot's own hold (the SITL's [`hold_force`]) when it leaves formation control.
//! Neighbours older than `bridge.neighbour_max_age_s` drop out of r_i, as in the bridge.
//! An impaired link (a vehicle's `link`, or a `link_impair` event) loses samples and
//! setpoints and delays the force by its round trip ([`LinkModel`]).

mod lane_group;

use lane_group::LaneGroup;
/// The fewest vehicles a lane group may fly in the lanes with (see the group's docs).
pub use lane_group::MIN_VEHICLES as LANE_GROUP_MIN_VEHICLES;
use rayon::prelude::*;
use skein_protocol::mode::{Flavour, Mode};
use skein_sitl::aircraft::{Airframe, FaultPlacement, Plant, PlantInputs, PointMassState, SensorNoise};
use skein_sitl::mapping::AirframeLimits;
use skein_sitl::profile::{FleetProfile, LanePool, ProfileSampler};
use skein_sitl::vehicle::{hold_force, hold_speed_floor_mps, Loiter};

use crate::control::exchange::{self, ExchangePolicy, Published};
use crate::control::factory;
use crate::control::fault_tolerant::lanes as ft_lanes;
use crate::control::{
    ControlOutput, Controller, Estimates, Graph, NeighbourErrors, OwnState, Plan, Reference, StepInput,
    TrackingErrors, Vec3,
};
use crate::mission::autonomy::{Autonomy, AutonomyConfig};
use crate::mission::link::LinkModel;
use crate::mission::{self, Action, Edge, MissionRecorder, MissionSample, Timeline, VehicleMode};
use crate::report::metrics::{self, MetricSample, Metrics, MetricsRecorder, SampleScratch};
use crate::report::trace::Trace;
use crate::scenario::Scenario;
use skein_sitl::net::impair::Impairment;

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
    measured: OwnState,
    reference: Reference,
    output: ControlOutput,
    neighbour_buf: Vec<NeighbourErrors>,
    /// Who flies it: the formation controller or its autopilot's hold.
    autonomy: Autonomy,
    /// The autopilot's hold, set when it takes over.
    loiter: Loiter,
    /// Its link, when impaired.
    link: Option<LinkModel>,
    /// The force its autopilot applies (the controller's, through the link).
    to_plant_n: Vec3,
}

/// What the autopilot's own hold needs.
#[derive(Debug, Clone)]
struct HoldModel {
    airframe: Airframe,
    limits: AirframeLimits,
    radius_m: f64,
    masses_kg: Vec<f64>,
    homes_neu_m: Vec<Vec3>,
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
    /// `values` of a constant profile, filled once.
    constant_filled: [bool; 3],
    pool: LanePool,
}

impl Profiles {
    /// Samples every profile at `t_s` for vehicles with 1-based indices `lanes_i` into
    /// `sc.values`.
    fn sample(&self, t_s: f64, lanes_i: &[f64], sc: &mut Scratch) {
        let profiles = [&self.effectiveness, &self.disturbance_n, &self.gust_neu_mps];
        for (j, profile) in profiles.into_iter().enumerate() {
            let values = &mut sc.values[j];
            if profile.is_constant() && sc.constant_filled[j] && values.len() == lanes_i.len() {
                continue;
            }
            values.resize(lanes_i.len(), Vec3::zeros());
            sc.samplers[j].values(profile, self.rate_hz, t_s, lanes_i, values, &mut sc.pool);
            sc.constant_filled[j] = profile.is_constant();
        }
    }

    /// Γ and d at `t_s` straight into `groups` (all in the lanes; the chunk's vehicles
    /// are `lanes_i`), interpolated there in vectors. `false` when either must be
    /// evaluated exactly at `t_s` (an interval with a jump, or no sampling rate): then
    /// [`Self::sample`] and [`LaneGroup::set_plant_inputs`] must set both.
    fn sample_into_groups(
        &self,
        t_s: f64,
        lanes_i: &[f64],
        sc: &mut Scratch,
        groups: &mut [LaneGroup],
    ) -> bool {
        for (j, profile) in [&self.effectiveness, &self.disturbance_n].into_iter().enumerate() {
            if let Some(value) = profile.constant() {
                groups.iter_mut().for_each(|g| g.constant_input(j, value));
                continue;
            }
            let Some(iv) = sc.samplers[j].interval(profile, self.rate_hz, t_s, lanes_i, &mut sc.pool) else {
                return false;
            };
            for (g, group) in groups.iter_mut().enumerate() {
                group.interpolate_input(j, &iv, g * ft_lanes::LANES);
            }
        }
        true
    }

    /// Γ and d when neither depends on `t` or `i`.
    fn constant_plant_inputs(&self) -> Option<(Vec3, Vec3)> {
        Some((self.effectiveness.constant()?, self.disturbance_n.constant()?))
    }
}

/// The plant inputs of `agents` from [`Profiles::sample`]'s values for the same vehicles
/// (Γ, d and the gust), field by field: building each input whole and copying it stalled
/// on the stores.
fn fill_inputs(
    agents: &[Agent],
    [effectiveness, disturbance_n, wind_neu_mps]: [&[Vec3]; 3],
    inputs: &mut [PlantInputs],
) {
    for (k, (input, agent)) in inputs.iter_mut().zip(agents).enumerate() {
        input.force_wind_n = agent.to_plant_n;
        input.effectiveness = effectiveness[k];
        input.disturbance_n = disturbance_n[k];
        input.wind_neu_mps = wind_neu_mps[k];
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
    published: Vec<Published>,
    /// Errors measured at the next tick's time, written during this tick.
    next_published: Vec<Published>,
    graph: Graph,
    exchange: bool,
    plan: Plan,
    /// p_o^d at the current tick's time (the last tick's `centre_next`).
    centre_now: Reference,
    /// The mission's run-time events and what is left of their timeline.
    events: Vec<mission::Event>,
    timeline: Timeline,
    neighbour_max_age_s: f64,
    extrapolate: bool,
    hold: HoldModel,
    /// Each vehicle's configured link, restored when an impairment event ends.
    configured_links: Vec<Impairment>,
    seed: u64,
    dt_control_s: f64,
    plant_substeps: usize,
    tick: u64,
    /// Scratch for [`Self::sample_metrics`]: true positions and true errors.
    truth_pos: Vec<Vec3>,
    metric_scratch: SampleScratch,
    members: Vec<bool>,
    modes: Vec<VehicleMode>,
    /// Step controller (26) [`ft_lanes::LANES`] vehicles at a time where [`lane_laws`] allows.
    controller_lanes: bool,
    lane_laws: Vec<bool>,
    /// One per aligned group of [`ft_lanes::LANES`] vehicles (the last may be partial).
    groups: Vec<LaneGroup>,
    /// No gusts: the plants' vector lanes apply (they have no airspeed form of the drag).
    plant_lanes: bool,
    /// Γ placed as printed (ΓβF) rather than in actuator axes.
    paper_placement: bool,
    /// Γ and d, when the same for every vehicle at all times.
    constant_plant_inputs: Option<(Vec3, Vec3)>,
    /// Something that decides whether a group may be in the lanes (a vehicle's mode,
    /// link or law) may have changed since the groups were last settled. Only events
    /// and the controls of this type change those.
    recheck_groups: bool,
}

/// Fills `out` with N_i's published errors at `t_s` by the one age rule
/// ([`exchange::as_heard`]; empty without information exchange).
#[inline]
fn gather_neighbours(
    graph: &Graph,
    policy: ExchangePolicy,
    i: usize,
    t_s: f64,
    published: &[Published],
    out: &mut Vec<NeighbourErrors>,
) {
    out.clear();
    // A plain loop: through a filter's iterator, each vehicle's neighbours took a call.
    for &(j, weight) in exchange::heard_of(graph, policy, i) {
        if let Some(n) = exchange::as_heard(policy, t_s, weight, published[j]) {
            out.push(n);
        }
    }
}

/// N_i's published errors at `t_s` as [`gather_neighbours`] keeps them.
#[inline]
fn neighbours_of<'a>(
    graph: &'a Graph,
    policy: ExchangePolicy,
    i: usize,
    t_s: f64,
    published: &'a [Published],
) -> impl Iterator<Item = NeighbourErrors> + 'a {
    exchange::heard_of(graph, policy, i)
        .iter()
        .filter_map(move |&(j, weight)| exchange::as_heard(policy, t_s, weight, published[j]))
}

impl Agent {
    /// Phase 1: measure and publish errors at `t_s` (`centre` is p_o^d there).
    #[inline]
    fn measure(
        &mut self,
        truth: &PointMassState,
        plan: &Plan,
        centre: &Reference,
        i: usize,
        t_s: f64,
    ) -> TrackingErrors {
        self.measured = self.noise.measure(truth);
        self.reference = plan.offset_reference(centre, i, t_s);
        TrackingErrors::new(&self.measured, &self.reference)
    }

    /// Phase 2a: one controller step on own measurement and neighbours' errors — or, off
    /// formation control, the autopilot's hold (a lost vehicle applies nothing).
    #[inline]
    fn control(&mut self, ctx: &TickContext<'_>, plant: &Plant, i: usize) {
        if !self.autonomy.commanded() {
            let applied_n = if self.autonomy.is_lost() {
                Vec3::zeros()
            } else {
                let h = ctx.hold;
                hold_force(
                    &self.loiter,
                    &plant.state,
                    &plant.axes(),
                    h.masses_kg[i],
                    &h.airframe,
                    &h.limits,
                )
            };
            self.output = ControlOutput {
                designed_n: applied_n,
                applied_n,
                ..Default::default()
            };
            self.to_plant_n = applied_n;
            return;
        }
        // A sample lost on the way up: no step, the last F stays commanded.
        if let Some(l) = self.link.as_mut() {
            if !l.sample_arrives(ctx.tick) {
                self.to_plant_n = l.actuate(ctx.tick, self.output.applied_n);
                return;
            }
        }
        gather_neighbours(
            ctx.graph,
            ctx.policy,
            i,
            ctx.t_s,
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
        self.to_plant_n = match self.link.as_mut() {
            Some(l) => l.actuate(ctx.tick, self.output.applied_n),
            None => self.output.applied_n,
        };
    }
}

/// Which groups of [`ft_lanes::LANES`] vehicles (fleet index / LANES) fly controller (26)
/// with one law's settings, so that their steps may share the lanes; the last group,
/// when partial, needs [`lane_group::MIN_VEHICLES`].
fn lane_laws(agents: &[Agent]) -> Vec<bool> {
    agents
        .chunks(ft_lanes::LANES)
        .map(|group| {
            group.len() >= lane_group::MIN_VEHICLES
                && lane_group::fault_tolerant(&group[0]).is_some_and(|first| {
                    group
                        .iter()
                        .all(|a| lane_group::fault_tolerant(a).is_some_and(|c| ft_lanes::same_law(c, first)))
                })
        })
        .collect()
}

/// What a vehicle publishes after measuring `errors` at `t_s`: nobody hears a cut or lost
/// vehicle, so its `previous` publication ages in place.
#[inline]
fn publication(agent: &Agent, errors: TrackingErrors, t_s: f64, previous: Published) -> Published {
    if agent.autonomy.heard() {
        Published { t_s, errors }
    } else {
        previous
    }
}

struct TickContext<'a> {
    graph: &'a Graph,
    policy: ExchangePolicy,
    published: &'a [Published],
    plan: &'a Plan,
    /// p_o^d at the next tick, sampled once for the fleet.
    centre_next: Reference,
    hold: &'a HoldModel,
    tick: u64,
    t_s: f64,
    dt_control_s: f64,
    plant_substeps: usize,
    /// [`lane_laws`] of the fleet (all false with the lanes off).
    lane_laws: &'a [bool],
    plant_lanes: bool,
    paper_placement: bool,
    /// Γ and d, when the same for every vehicle at all times.
    constant_plant_inputs: Option<(Vec3, Vec3)>,
    /// Decide again which groups may be in the lanes (see [`Simulation::recheck_groups`]).
    recheck_groups: bool,
}

/// What zipping the column chunks yields, before it becomes a [`Chunk`].
type ChunkParts<'a> = (
    usize,
    (
        (
            (
                ((&'a mut [Agent], &'a mut [Plant]), &'a mut [PlantInputs]),
                &'a mut Scratch,
            ),
            &'a mut [Published],
        ),
        &'a mut [LaneGroup],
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
    next: &'a mut [Published],
    /// The chunk's lane groups (chunks start on whole groups).
    groups: &'a mut [LaneGroup],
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
    const L: usize = ft_lanes::LANES;
    let n = c.agents.len();
    let range = |g: usize| g * L..((g + 1) * L).min(n);
    // Each phase runs over all of the chunk's groups before the next: a lane's inputs are
    // written as scalars and read by the kernel as vectors, and reading them right after
    // writing them stalls until the stores complete.
    for (g, group) in c.groups.iter_mut().enumerate() {
        let first = c.first + g * L;
        let (agents, plants) = (&mut c.agents[range(g)], &mut c.plants[range(g)]);
        if ctx.recheck_groups {
            // Heard implies under formation control (and neither cut nor left).
            let eligible = ctx.plant_lanes
                && ctx.lane_laws.get(first / L) == Some(&true)
                && agents.iter().all(|a| a.autonomy.heard() && a.link.is_none());
            group.settle(eligible, agents, plants, ctx, first);
        }
        if group.is_active() {
            group.sum_neighbours(ctx, first);
        } else {
            for (k, (agent, plant)) in agents.iter_mut().zip(plants.iter()).enumerate() {
                agent.control(ctx, plant, first + k);
            }
        }
    }
    for (g, group) in c.groups.iter_mut().enumerate() {
        if group.is_active() {
            group.control(&c.agents[range(g)], ctx.dt_control_s);
        }
    }
    // A lost vehicle's plant stops where it was lost (it is never in a lane group).
    let frozen: Vec<(usize, PointMassState)> = (0..c.groups.len())
        .filter(|&g| !c.groups[g].is_active())
        .flat_map(range)
        .filter(|&k| c.agents[k].autonomy.is_lost())
        .map(|k| (k, c.plants[k].state))
        .collect();
    let lanes = &lanes_i[c.first..c.first + n];
    let h = ctx.dt_control_s / ctx.plant_substeps as f64;
    for s in 0..ctx.plant_substeps {
        let t_mid = t + (s as f64 + 0.5) * h;
        // With every group in the lanes, Γ and d go straight into them (no gust: the
        // groups have none); otherwise every vehicle's value is sampled and handed out.
        let in_lanes = ctx.constant_plant_inputs.is_none()
            && c.groups.iter().all(LaneGroup::is_active)
            && profiles.sample_into_groups(t_mid, lanes, c.scratch, c.groups);
        if !in_lanes {
            profiles.sample(t_mid, lanes, c.scratch);
        }
        let values = &c.scratch.values;
        for (g, group) in c.groups.iter_mut().enumerate().filter(|_| !in_lanes) {
            let [effectiveness, disturbance_n, gust] = values.each_ref().map(|v| &v[range(g)]);
            if !group.is_active() {
                fill_inputs(
                    &c.agents[range(g)],
                    [effectiveness, disturbance_n, gust],
                    &mut c.inputs[range(g)],
                );
            } else if ctx.constant_plant_inputs.is_none() {
                group.set_plant_inputs(effectiveness, disturbance_n);
            }
        }
        for (g, group) in c.groups.iter_mut().enumerate() {
            if group.is_active() {
                group.fly(ctx.paper_placement, h);
            } else {
                Plant::step_batch(&mut c.plants[range(g)], &c.inputs[range(g)], h);
            }
        }
    }
    for (k, state) in frozen {
        c.plants[k].state = state;
    }
    for (g, group) in c.groups.iter_mut().enumerate() {
        let first = c.first + g * L;
        let (agents, next) = (&mut c.agents[range(g)], &mut c.next[range(g)]);
        if group.is_active() {
            group.measure(ctx, first, t_next, next);
            continue;
        }
        for (k, ((agent, plant), out)) in agents
            .iter_mut()
            .zip(&c.plants[range(g)])
            .zip(next.iter_mut())
            .enumerate()
        {
            let i = first + k;
            let errors = agent.measure(&plant.state, ctx.plan, &ctx.centre_next, i, t_next);
            *out = publication(agent, errors, t_next, ctx.published[i]);
        }
    }
}

impl Simulation {
    pub fn new(scenario: &Scenario, seed: u64) -> Self {
        let p = &scenario.plant;
        let n = scenario.vehicles.len();
        let agents = (0..n)
            .map(|k| {
                let v = &scenario.vehicles[k];
                let autonomy_cfg = AutonomyConfig {
                    setpoint_timeout_s: match v.flavour {
                        Flavour::Px4 => scenario.sitl.offboard_loss_s,
                        Flavour::ArduPlane => scenario.sitl.guided_timeout_s,
                    },
                    prestream_s: match v.flavour {
                        Flavour::Px4 => scenario.bridge.prestream_s,
                        Flavour::ArduPlane => 0.0,
                    },
                    reengage: scenario.bridge.reengage,
                };
                let autonomy = if scenario.joins_later(k) {
                    Autonomy::outside(autonomy_cfg)
                } else {
                    Autonomy::new(autonomy_cfg)
                };
                Agent {
                    controller: factory::controller(
                        &scenario.controller.law,
                        scenario.controller.common,
                        v.mass_estimate_kg,
                        v.d_hat0_n,
                    ),
                    noise: SensorNoise::new(p.pos_sigma_m, p.vel_sigma_mps, seed, k as u64),
                    measured: v.initial,
                    reference: Reference::default(),
                    output: ControlOutput::default(),
                    neighbour_buf: Vec::with_capacity(scenario.graph.neighbours(k).len()),
                    autonomy,
                    link: LinkModel::new(
                        &v.impairment,
                        1.0 / scenario.control_rate_hz,
                        seed,
                        k,
                        Vec3::zeros(),
                    ),
                    to_plant_n: Vec3::zeros(),
                    loiter: Loiter {
                        centre_neu_m: v.initial.pos_neu_m,
                        radius_m: scenario.sitl.loiter_radius_m,
                        speed_mps: v.initial.vel_neu_mps.norm(),
                        clockwise: true,
                    },
                }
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
        let constant_plant_inputs = profiles.constant_plant_inputs();
        // One chunk per thread, of whole groups of the vector lanes (so that only the
        // fleet's last group may be partial). The 1000-vehicle ring on two threads, in
        // alternating runs: one chunk per thread 397 and 445 ms (medians of six), two per
        // thread 472, four per thread 423 and 493; every chunk and task costs its share
        // of the tick's fixed work and of the fork and join.
        let chunk = if n >= PARALLEL_MIN_VEHICLES {
            n.div_ceil(rayon::current_num_threads())
                .max(16)
                .next_multiple_of(Plant::LANES)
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
            published: vec![Published::default(); n],
            next_published: vec![Published::default(); n],
            graph: scenario.graph.clone(),
            exchange: scenario.controller.information_exchange,
            plan: scenario.plan.clone(),
            centre_now: scenario.plan.centre(0.0),
            events: scenario.events.clone(),
            timeline: Timeline::new(&scenario.events),
            neighbour_max_age_s: scenario.bridge.neighbour_max_age_s,
            extrapolate: scenario.bridge.extrapolate_neighbours,
            configured_links: scenario.vehicles.iter().map(|v| v.impairment.clone()).collect(),
            seed,
            hold: HoldModel {
                airframe: p.airframe,
                limits: scenario.airframe_limits(),
                radius_m: scenario.sitl.loiter_radius_m,
                masses_kg: scenario.vehicles.iter().map(|v| v.mass_kg).collect(),
                homes_neu_m: scenario.vehicles.iter().map(|v| v.initial.pos_neu_m).collect(),
            },
            dt_control_s: 1.0 / scenario.control_rate_hz,
            plant_substeps: scenario.plant_steps_per_control(),
            tick: 0,
            truth_pos: Vec::with_capacity(n),
            metric_scratch: SampleScratch::default(),
            members: vec![true; n],
            modes: vec![VehicleMode::Flying(Mode::External); n],
            controller_lanes: true,
            lane_laws: Vec::new(),
            groups: vec![LaneGroup::default(); n.div_ceil(ft_lanes::LANES)],
            plant_lanes: p.gust_neu_mps.for_fleet().constant() == Some(Vec3::zeros()),
            paper_placement: p.placement == FaultPlacement::Paper,
            constant_plant_inputs,
            recheck_groups: true,
        };
        sim.lane_laws = lane_laws(&sim.agents);
        // A vehicle that joins later starts in its autopilot's hold where it is.
        for k in 0..n {
            if scenario.joins_later(k) {
                sim.start_hold(k, Mode::Hold);
            }
        }
        // Phase 1 of the first tick: everyone measures at t = 0.
        let centre = sim.plan.centre(0.0);
        for (i, ((a, p), out)) in sim
            .agents
            .iter_mut()
            .zip(&sim.plants)
            .zip(sim.published.iter_mut())
            .enumerate()
        {
            *out = Published {
                t_s: 0.0,
                errors: a.measure(&p.state, &sim.plan, &centre, i, 0.0),
            };
        }
        sim
    }

    /// Steps controller (26) in vector lanes where it can (the default), or every vehicle on
    /// its own: the same bits either way, which tests check; benchmarks compare the two.
    pub fn set_controller_lanes(&mut self, on: bool) {
        self.controller_lanes = on;
        self.refresh_lane_laws();
    }

    /// How many lane groups ([`ft_lanes::LANES`] vehicles each) may step their controllers in lanes.
    pub fn controller_lane_groups(&self) -> usize {
        self.lane_laws.iter().filter(|&&b| b).count()
    }

    /// How many lane groups keep their state in the lanes now.
    pub fn groups_in_lanes(&self) -> usize {
        self.groups.iter().filter(|g| g.is_active()).count()
    }

    fn refresh_lane_laws(&mut self) {
        self.recheck_groups = true;
        self.lane_laws = if self.controller_lanes {
            lane_laws(&self.agents)
        } else {
            Vec::new()
        };
    }

    /// Carries out the run-time events due by `t_s`, then runs every vehicle's
    /// [`Autonomy`] timers; a vehicle handed to its autopilot starts its hold where it is.
    fn apply_events(&mut self, t_s: f64) {
        while let Some((k, edge)) = self.timeline.pop_due(t_s) {
            let action = self.events[k].action.clone();
            match (&action, edge) {
                (Action::LinkCut { vehicle }, Edge::Start) => self.agents[*vehicle].autonomy.on_link_cut(t_s),
                (Action::LinkCut { vehicle }, Edge::End) => {
                    self.agents[*vehicle].autonomy.on_link_restored(t_s)
                }
                (Action::VehicleLoss { vehicle }, Edge::Start) => self.agents[*vehicle].autonomy.on_loss(),
                (Action::PilotMode { vehicle, mode }, Edge::Start) => {
                    self.agents[*vehicle].autonomy.on_pilot(t_s, *mode);
                    self.start_hold(*vehicle, *mode);
                }
                (Action::Leave { vehicles }, Edge::Start) => {
                    for &v in vehicles {
                        self.agents[v].autonomy.on_leave();
                        self.start_hold(v, Mode::Hold);
                    }
                }
                (Action::Join { vehicles }, Edge::Start) => {
                    for &v in vehicles {
                        self.agents[v].autonomy.on_join(t_s);
                    }
                }
                (Action::Gains { vehicles, gains }, Edge::Start) => {
                    for &v in vehicles {
                        self.agents[v].controller.set_gains(*gains);
                    }
                    self.refresh_lane_laws();
                }
                (Action::LinkImpair { vehicle, impairment }, edge) => {
                    let imp = if edge == Edge::Start {
                        impairment.clone()
                    } else {
                        self.configured_links[*vehicle].clone()
                    };
                    let last_n = self.to_plant_n(*vehicle);
                    self.agents[*vehicle].link =
                        LinkModel::new(&imp, self.dt_control_s, self.seed ^ k as u64, *vehicle, last_n);
                }
                (Action::Compiled, _) | (_, Edge::End) => {}
            }
        }
        for k in 0..self.agents.len() {
            if let Some(VehicleMode::Flying(m)) = self.agents[k].autonomy.advance(t_s) {
                if m != Mode::External {
                    self.start_hold(k, m);
                }
            }
        }
    }

    /// The autopilot's own guidance takes vehicle `k` in mode `m`, as the SITL starts it:
    /// circle here (home, for RTL) at the current speed, no slower than the hold floor.
    fn start_hold(&mut self, k: usize, m: Mode) {
        let s = self.plant_state(k);
        let h = &self.hold;
        let centre = match m {
            Mode::Rtl => Vec3::new(h.homes_neu_m[k].x, h.homes_neu_m[k].y, s.pos_neu_m.z),
            _ => s.pos_neu_m,
        };
        self.agents[k].loiter = Loiter {
            centre_neu_m: centre,
            radius_m: h.radius_m,
            speed_mps: s
                .vel_neu_mps
                .norm()
                .max(hold_speed_floor_mps(h.masses_kg[k], &h.airframe, &h.limits)),
            clockwise: true,
        };
    }

    /// Each vehicle's mode now.
    pub fn modes(&self) -> impl Iterator<Item = VehicleMode> + '_ {
        self.agents.iter().map(|a| a.autonomy.mode())
    }

    /// Whether vehicle `i`'s formation controller is flying it.
    pub fn commanded(&self, i: usize) -> bool {
        self.agents[i].autonomy.commanded()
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

    /// Vehicle `i`'s lane group, when its state lives there.
    fn group_of(&self, i: usize) -> Option<(&LaneGroup, usize)> {
        let g = &self.groups[i / ft_lanes::LANES];
        g.is_active().then_some((g, i % ft_lanes::LANES))
    }

    /// Vehicle `i`'s true plant state.
    pub fn plant_state(&self, i: usize) -> PointMassState {
        match self.group_of(i) {
            Some((g, l)) => g.plant_state(l),
            None => self.plants[i].state,
        }
    }

    /// Vehicle `i`'s controller estimates.
    pub fn estimates(&self, i: usize) -> Estimates {
        match self.group_of(i) {
            Some((g, l)) => g.estimates(l),
            None => self.agents[i].controller.estimates(),
        }
    }

    /// Vehicle `i`'s last controller output.
    pub fn output(&self, i: usize) -> ControlOutput {
        match self.group_of(i) {
            Some((g, l)) => g.output(l),
            None => self.agents[i].output,
        }
    }

    /// Vehicle `i`'s last applied F and whether it was saturated: [`Self::output`]'s two
    /// fields that a run records at every tick, without gathering the rest from the lanes.
    pub fn applied(&self, i: usize) -> (Vec3, bool) {
        match self.group_of(i) {
            Some((g, l)) => g.applied(l),
            None => (self.agents[i].output.applied_n, self.agents[i].output.saturated),
        }
    }

    /// The force vehicle `i`'s autopilot applies now.
    fn to_plant_n(&self, i: usize) -> Vec3 {
        match self.group_of(i) {
            Some((g, l)) => g.output(l).applied_n,
            None => self.agents[i].to_plant_n,
        }
    }

    /// One control tick: every vehicle's controller on the errors published at t_k, its
    /// plant to t_{k+1}, then its measurement at t_{k+1} (published for the next tick).
    /// One parallel region per tick: measuring right after flying needs only the vehicle's
    /// own plant, and the errors are double-buffered so no task reads what another writes.
    pub fn step(&mut self) {
        let t = self.time_s();
        let t_next = (self.tick + 1) as f64 * self.dt_control_s;
        if !self.timeline.is_empty() {
            self.apply_events(t);
            self.recheck_groups = true;
        }
        let ctx = TickContext {
            graph: &self.graph,
            policy: ExchangePolicy {
                exchange: self.exchange,
                max_age_s: self.neighbour_max_age_s,
                extrapolate: self.extrapolate,
            },
            published: &self.published,
            plan: &self.plan,
            centre_next: self.plan.centre(t_next),
            hold: &self.hold,
            tick: self.tick,
            t_s: t,
            dt_control_s: self.dt_control_s,
            plant_substeps: self.plant_substeps,
            lane_laws: &self.lane_laws,
            plant_lanes: self.plant_lanes,
            paper_placement: self.paper_placement,
            constant_plant_inputs: self.constant_plant_inputs,
            recheck_groups: self.recheck_groups,
        };
        let (chunk, profiles, lanes_i) = (self.chunk, &self.profiles, &self.lanes_i[..]);
        // Parallel chunks are whole groups; a single chunk holds every group.
        let groups_per_chunk = chunk.div_ceil(ft_lanes::LANES);
        let run = |(k, (((((agents, plants), inputs), scratch), next), groups)): ChunkParts<'_>| {
            let c = Chunk {
                first: k * chunk,
                agents,
                plants,
                inputs,
                scratch,
                next,
                groups,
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
                .zip(self.groups.par_chunks_mut(groups_per_chunk))
                .enumerate()
                .for_each(run);
        } else if let Some(scratch) = self.scratch.first_mut() {
            // Below the parallel size, one chunk holds the whole fleet.
            let c = Chunk {
                first: 0,
                agents: &mut self.agents,
                plants: &mut self.plants,
                inputs: &mut self.inputs,
                scratch,
                next: &mut self.next_published,
                groups: &mut self.groups,
            };
            tick_chunk(&ctx, profiles, lanes_i, (t, t_next), c);
        }
        self.centre_now = ctx.centre_next;
        std::mem::swap(&mut self.published, &mut self.next_published);
        self.tick += 1;
        self.recheck_groups = false;
    }

    /// [`Self::step`] `ticks` times, on a pool worker (see [`on_pool_worker`]).
    pub fn advance(&mut self, ticks: u64) {
        on_pool_worker(self.len(), || {
            for _ in 0..ticks {
                self.step();
            }
        })
    }

    /// What every vehicle's controller would output for the given measured states at time
    /// `t_s`, without advancing anything. Uses the same neighbour path as [`Self::step`].
    pub fn preview(&self, measured: &[PointMassState], t_s: f64) -> Vec<ControlOutput> {
        let refs: Vec<Reference> = (0..measured.len()).map(|i| self.plan.reference(i, t_s)).collect();
        let published: Vec<Published> = measured
            .iter()
            .zip(&refs)
            .map(|(m, r)| Published {
                t_s,
                errors: TrackingErrors::new(m, r),
            })
            .collect();
        let policy = ExchangePolicy {
            exchange: self.exchange,
            max_age_s: f64::INFINITY,
            extrapolate: false,
        };
        let mut buf = Vec::new();
        (0..measured.len())
            .map(|i| {
                gather_neighbours(&self.graph, policy, i, t_s, &published, &mut buf);
                let mut controller = self.agents[i].controller.clone();
                if let (Some((g, l)), Controller::FaultTolerant(c)) = (self.group_of(i), &mut controller) {
                    g.store_estimates(l, c);
                }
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

    /// Every vehicle's true position into `truth_pos`.
    fn collect_truth_positions(&mut self) {
        self.truth_pos.clear();
        for i in 0..self.len() {
            let p = self.plant_state(i).pos_neu_m;
            self.truth_pos.push(p);
        }
    }

    /// The metrics of the true state now, and the lowest true speed. Reuses buffers: this
    /// runs at every control tick.
    pub fn sample_metrics(&mut self) -> (MetricSample, f64) {
        self.truth_pos.clear();
        // The slowest by squared speed: the square root is monotonic and correctly
        // rounded, so one at the end gives the bits of the least of the norms.
        let mut min_speed_sq = f64::INFINITY;
        for i in 0..self.len() {
            let s = self.plant_state(i);
            self.truth_pos.push(s.pos_neu_m);
            if !self.agents[i].autonomy.is_lost() {
                min_speed_sq = min_speed_sq.min(s.vel_neu_mps.norm_squared());
            }
        }
        // With a mission, only the vehicles under formation control count.
        let members = if self.timeline.is_empty() {
            None
        } else {
            for (m, a) in self.members.iter_mut().zip(&self.agents) {
                *m = a.autonomy.member();
            }
            Some(&self.members[..])
        };
        let sample = metrics::sample_at(
            self.time_s(),
            self.centre_now.pos_neu_m,
            &self.plan,
            &self.graph,
            &self.truth_pos,
            members,
            &mut self.metric_scratch,
        );
        (sample, min_speed_sq.sqrt())
    }

    /// Records the fleet's true state and modes for the mission's expectations.
    pub fn record_mission(&mut self, recorder: &mut MissionRecorder) {
        self.collect_truth_positions();
        self.modes.clear();
        self.modes.extend(self.agents.iter().map(|a| a.autonomy.mode()));
        for (m, a) in self.members.iter_mut().zip(&self.agents) {
            *m = a.autonomy.member();
        }
        recorder.record(
            self.time_s(),
            &self.plan,
            &self.graph,
            &self.truth_pos,
            &self.modes,
            &self.members,
        );
    }

    fn divergence(&self, sample: &MetricSample, bound_m: f64) -> Option<String> {
        const L: usize = ft_lanes::LANES;
        for (g, group) in self.groups.iter().enumerate() {
            // A group in the lanes checks all of its vehicles at once.
            if group.is_active() && group.finite() {
                continue;
            }
            for k in g * L..((g + 1) * L).min(self.len()) {
                if self.agents[k].autonomy.is_lost() {
                    continue;
                }
                if !self.plant_state(k).is_finite() || !self.estimates(k).is_finite() {
                    return Some(format!(
                        "vehicle {} state became non-finite at t = {:.3} s",
                        k + 1,
                        sample.t_s
                    ));
                }
            }
        }
        // μ1 is NaN when no vehicle is under formation control: nothing to diverge.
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
    /// The fleet at the trace rate, as the expectations saw it (empty without a mission:
    /// the separation metric is quadratic in the fleet, and nothing would read it).
    pub mission: Vec<MissionSample>,
}

/// Runs `job` on one of the thread pool's workers when a fleet of `vehicles` steps in
/// parallel: from a thread outside the pool, every tick is handed to the pool and waited
/// for, two context switches per tick.
fn on_pool_worker<R: Send>(vehicles: usize, job: impl FnOnce() -> R + Send) -> R {
    if vehicles >= PARALLEL_MIN_VEHICLES {
        rayon::scope(|_| job())
    } else {
        job()
    }
}

/// Runs `scenario` to completion (or divergence).
pub fn run(scenario: &Scenario, options: &RunOptions) -> SimResult {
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
) -> SimResult {
    on_pool_worker(scenario.vehicles.len(), || run_here(scenario, options, progress))
}

/// [`run_reporting`] on the calling thread.
fn run_here(scenario: &Scenario, options: &RunOptions, mut progress: impl FnMut(f64)) -> SimResult {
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
        if let (Some(trace), true) = (trace.as_mut(), keep) {
            trace.push_rows(
                t,
                (0..sim.len()).map(|i| (sim.output(i), sim.estimates(i), sim.plant_state(i).pos_neu_m)),
            );
        }
    }
    let mut metrics = recorder.finish(scenario, duration_s, seed, divergence);
    let cx = mission::expect::Context {
        events: &scenario.events,
        setpoints: (bad_forces, forces),
        infeasible: &scenario.infeasible,
    };
    metrics.expectations = mission::evaluate(&scenario.expects, &mission_rec.samples, &cx);
    SimResult {
        metrics,
        series: recorder.series,
        trace,
        mission: mission_rec.samples,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A non-finite state in a lane group names its vehicle, whether it is a NaN or an
    /// infinity; values whose sum overflows are finite, and no divergence.
    #[test]
    fn a_non_finite_state_in_the_lanes_names_its_vehicle() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-fault-tolerant.toml");
        let scenario = crate::scenario::load(&path).unwrap();
        let mut sim = Simulation::new(&scenario, 5);
        sim.advance(10);
        assert_eq!(sim.groups_in_lanes(), 1);
        let sample = MetricSample {
            t_s: sim.time_s(),
            mu1_m: 1.0,
            mu2_m: None,
            formation_error_m: 1.0,
        };
        assert_eq!(sim.divergence(&sample, 1e3), None);
        for (lane, bad) in [(2, f64::NAN), (1, f64::INFINITY), (3, f64::NEG_INFINITY)] {
            let mut poisoned = sim.clone();
            poisoned.groups[0].set_velocity_x(lane, bad);
            let reason = poisoned.divergence(&sample, 1e3).expect("a non-finite state");
            assert!(
                reason.starts_with(&format!("vehicle {} state became non-finite", lane + 1)),
                "{reason}"
            );
        }
        let mut huge = sim.clone();
        for lane in 0..ft_lanes::LANES {
            huge.groups[0].set_velocity_x(lane, f64::MAX);
        }
        assert_eq!(huge.divergence(&sample, 1e3), None);
    }

    /// The paper's four vehicles fly one partial group, and its spare lanes stay exact
    /// copies of the four through faults, disturbances and noise (so they never hold
    /// values of their own, such as a NaN, that could slow the lanes).
    #[test]
    fn a_partial_groups_spare_lanes_stay_copies_of_its_vehicles() {
        let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/paper-fault-tolerant.toml");
        let scenario = crate::scenario::load(&path).unwrap();
        assert_eq!(scenario.vehicles.len(), 4);
        let mut sim = Simulation::new(&scenario, 5);
        for tick in 0..20_000 {
            sim.step();
            if tick % 500 == 0 {
                assert!(sim.groups[0].spare_lanes_copy_their_vehicles(), "tick {tick}");
            }
        }
    }
}
