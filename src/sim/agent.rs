//! One vehicle's controller side ([`Agent`]): what it measures, who it hears (the one
//! neighbour rule, [`exchange::as_heard`]), its law's step or its autopilot's hold, and
//! what it publishes.

use skein_sitl::aircraft::{PointMassState, SensorNoise};
use skein_sitl::vehicle::{hold_force, Loiter};

use super::airframe::AirframeFlight;
use super::context::TickContext;
use crate::control::exchange::{self, ExchangePolicy, Published};
use crate::control::safety::{self, Activity};
use crate::control::{
    ControlOutput, Controller, Graph, NeighbourErrors, OwnState, Plan, Reference, StepInput, TrackingErrors,
    Vec3,
};
use crate::mission::autonomy::Autonomy;
use crate::mission::link::LinkModel;
use skein_sitl::aircraft::Plant;

/// The controller side of one vehicle: what it senses, its law, its last output.
#[derive(Debug, Clone)]
pub(super) struct Agent {
    pub(super) controller: Controller,
    pub(super) noise: SensorNoise,
    pub(super) measured: OwnState,
    pub(super) reference: Reference,
    pub(super) output: ControlOutput,
    pub(super) neighbour_buf: Vec<NeighbourErrors>,
    /// Who flies it: the formation controller or its autopilot's hold.
    pub(super) autonomy: Autonomy,
    /// The autopilot's hold, set when it takes over.
    pub(super) loiter: Loiter,
    /// Its link, when impaired.
    pub(super) link: Option<LinkModel>,
    /// The force its autopilot applies (the controller's, through the link).
    pub(super) to_plant_n: Vec3,
    /// The airframe plant between that force and the plant (`plant.model = "airframe"`).
    pub(super) airframe: Option<Box<AirframeFlight>>,
    /// What the safety filter did at the last step, and its shares' buffer.
    pub(super) safety: Activity,
    pub(super) halves: Vec<safety::HalfSpace>,
    pub(super) near: Vec<usize>,
}

/// Fills `out` with N_i's published errors at `t_s` by the one age rule
/// ([`exchange::as_heard`]; empty without information exchange).
#[inline]
pub(super) fn gather_neighbours(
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
pub(super) fn neighbours_of<'a>(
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
    pub(super) fn measure(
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
    pub(super) fn control(&mut self, ctx: &TickContext<'_>, plant: &Plant, i: usize) {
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
            if let Some(a) = self.airframe.as_mut() {
                a.command(&applied_n, plant, false, None);
            }
            return;
        }
        // A sample lost on the way up: no step, the last F stays commanded.
        if let Some(l) = self.link.as_mut() {
            if !l.sample_arrives(ctx.tick) {
                self.to_plant_n = l.actuate(ctx.tick, self.output.applied_n);
                if let Some(a) = self.airframe.as_mut() {
                    a.command(&self.to_plant_n, plant, true, None);
                }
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
        // An airframe plant flies the force through the mapping: the law sees what that
        // delivers. The paper's point mass takes F as it is.
        let envelope = self
            .airframe
            .as_ref()
            .filter(|_| self.controller.sees_delivered_force())
            .map(|a| a.envelope(&self.measured.vel_neu_mps, plant));
        let input = StepInput {
            dt_s: ctx.dt_control_s,
            own: self.measured,
            reference: self.reference,
            neighbours: &self.neighbour_buf,
            envelope: envelope.as_ref(),
        };
        self.output = self.controller.step(&input);
        if let Some((cfg, heard, grid)) = ctx.safety {
            let own = self.controller.safety_own(&self.measured);
            grid.near(&own.pos_neu_m, &mut self.near);
            let f = safety::filter_among(
                cfg,
                &own,
                heard,
                Some(&self.near),
                i,
                ctx.t_s,
                &self.output.designed_n,
                &self.output.applied_n,
                &mut self.halves,
            );
            self.output.applied_n = f.force_n;
            self.safety = f.activity;
        }
        self.to_plant_n = match self.link.as_mut() {
            Some(l) => l.actuate(ctx.tick, self.output.applied_n),
            None => self.output.applied_n,
        };
        if let Some(a) = self.airframe.as_mut() {
            a.command(
                &self.to_plant_n,
                plant,
                true,
                Some((ctx.t_s, self.measured.vel_neu_mps)),
            );
        }
    }
}

/// What a vehicle publishes after measuring `errors` at `t_s`: nobody hears a cut or lost
/// vehicle, so its `previous` publication ages in place.
#[inline]
pub(super) fn publication(agent: &Agent, errors: TrackingErrors, t_s: f64, previous: Published) -> Published {
    if agent.autonomy.heard() {
        Published { t_s, errors }
    } else {
        previous
    }
}
