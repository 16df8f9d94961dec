//! One control tick of the whole fleet: chunks of whole lane groups, stepped in parallel
//! when the fleet is large, each running controllers, plants and measurements in turn.

use rayon::prelude::*;
use skein_sitl::aircraft::{Plant, PlantInputs, PointMassState};

use super::agent::{publication, Agent};
use super::context::TickContext;
use super::lane_group::LaneGroup;
use super::profiles::{Profiles, Scratch};
use super::{Simulation, PARALLEL_MIN_VEHICLES};
use crate::control::exchange::{ExchangePolicy, Published};
use crate::control::fault_tolerant::lanes as ft_lanes;
use crate::control::Vec3;

/// What zipping the column chunks yields, before it becomes a [`Chunk`].
pub(super) type ChunkParts<'a> = (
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
pub(super) struct Chunk<'a> {
    pub(super) first: usize,
    pub(super) agents: &'a mut [Agent],
    pub(super) plants: &'a mut [Plant],
    pub(super) inputs: &'a mut [PlantInputs],
    pub(super) scratch: &'a mut Scratch,
    /// Where this chunk publishes its errors for the next tick.
    pub(super) next: &'a mut [Published],
    /// The chunk's lane groups (chunks start on whole groups).
    pub(super) groups: &'a mut [LaneGroup],
}

/// One tick for a chunk: controllers at t, the plants to t_next with F held (profiles
/// sampled at each sub-step's midpoint, held across its RK4 stages), then measurements at
/// t_next.
pub(super) fn tick_chunk(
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
                fly_airframes(
                    &mut c.agents[range(g)],
                    &c.plants[range(g)],
                    &mut c.inputs[range(g)],
                    h,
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
    /// One control tick: every vehicle's controller on the errors published at t_k, its
    /// plant to t_{k+1}, then its measurement at t_{k+1} (published for the next tick).
    /// One parallel region per tick: measuring right after flying needs only the vehicle's
    /// own plant, and the errors are double-buffered so no task reads what another writes.
    pub fn step(&mut self) {
        let t = self.time_s();
        let t_next = (self.tick + 1) as f64 * self.dt_control_s;
        if !self.program.is_empty() {
            self.apply_events(t);
            self.recheck_groups = true;
        }
        if let Some(cfg) = self.safety {
            self.refresh_heard(t, cfg.range_m);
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
            safety: self.safety.as_ref().map(|c| (c, &self.heard[..], &self.grid)),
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
}

/// The airframe plant's force for this plant step, for the vehicles that fly one (a lost
/// vehicle applies nothing).
fn fly_airframes(agents: &mut [Agent], plants: &[Plant], inputs: &mut [PlantInputs], dt_s: f64) {
    for ((agent, plant), input) in agents.iter_mut().zip(plants).zip(inputs) {
        if agent.autonomy.is_lost() {
            continue;
        }
        if let Some(a) = agent.airframe.as_mut() {
            input.force_wind_n = a.fly(plant, &input.wind_neu_mps, dt_s);
        }
    }
}

/// The plant inputs of `agents` from [`Profiles::sample`]'s values for the same vehicles
/// (Γ, d and the gust), field by field: building each input whole and copying it stalled
/// on the stores.
pub(super) fn fill_inputs(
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
