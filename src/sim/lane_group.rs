//! [`LANES`] vehicles whose controllers (26) and plants step together in vector lanes, with
//! their state kept by component from one tick to the next.
//!
//! Moving every vehicle's estimates and plant into the lanes and back out at every tick
//! cost more than the kernels themselves (each lane is written as a scalar and read back
//! as part of a vector). A group whose vehicles all stay eligible — controller (26) with
//! one law's settings, under formation control, over a perfect link, no gusts — keeps its
//! state in the lanes instead, and hands it back to its agents and plants the tick it
//! stops being eligible. The arithmetic is the same either way (the kernels are the scalar
//! steps'), so a fleet gives the same bits with the groups on or off; tests hold it to that.
//!
//! While a group is in the lanes, its tick reads no agent: whether it may stay there is
//! decided again only when a mission event could have changed that, and it holds its
//! vehicles' sensor noise, measurements and references itself (in a profile of the
//! 1000-vehicle ring, the three loads from the agents' 912-byte records took about 10 %
//! of the run).

use skein_sitl::aircraft::lanes::{self as plant_lanes, mirror_all, Batch};
use skein_sitl::aircraft::{Plant, PlantInputs, PointMassState, SensorNoise};
use skein_sitl::profile::Interval;

use super::agent::{neighbours_of, Agent};
use super::context::TickContext;
use crate::control::exchange::Published;
use crate::control::fault_tolerant::lanes::{same_law, LaneInputs, LaneState, Lanes, LANES};
use crate::control::{
    consensus_terms, ControlOutput, Controller, Estimates, FaultTolerant, OwnState, Reference,
    TrackingErrors, Vec3,
};

/// The fewest vehicles a group may have and still fly in the lanes: a fleet's last group
/// may be partial (the paper's four vehicles are one group of four), and its spare lanes
/// then step copies of its vehicles. With four of eight lanes real, the plant's kernel
/// took 12.4 ms for the paper's 60 000 steps against 26 ms for the four interleaved in
/// scalar code; fewer real vehicles would spend most of the lanes on copies.
pub const MIN_VEHICLES: usize = LANES / 2;

/// One aligned group of up to [`LANES`] vehicles (fleet indices `LANES·k ..`).
#[derive(Debug, Clone)]
pub(super) struct LaneGroup {
    /// The group's controllers and plants live here, not in its agents and plants.
    active: bool,
    /// Its vehicles, in lanes `0..len`; lanes `len..` mirror them (lane `l` is a copy of
    /// lane `l mod len`), so that they only ever compute real vehicles' steps.
    len: usize,
    law: LaneState,
    /// The next step's inputs: the own part is set when the vehicles measure, the
    /// neighbour sums just before the step.
    inputs: LaneInputs,
    plant: Batch,
    /// The vehicles' sensor noise while active (swapped with the agents': each stream
    /// stays with its vehicle), and their last measurements and references.
    noise: [SensorNoise; LANES],
    measured: [OwnState; LANES],
    reference: [Reference; LANES],
    /// Every lane's noise is silent.
    silent: bool,
    /// The slots' offsets p_i^F by component, when the plan's shape never changes.
    offsets_m: Option<[Lanes; 3]>,
    /// `Some(p_o^d)` when the last measurement was taken in vectors: each measurement
    /// is the plant's state, each reference p_o^d offset by the slot's p_i^F, and
    /// `measured`, `reference` are stale.
    vector_measured: Option<Reference>,
    /// For Γ and d (in that order): the samples of the profile interval `input_k`, by
    /// component with the copies, which [`Self::interpolate_input`] interpolates in
    /// vectors (`CONSTANT_K` for a constant profile).
    input_k: [Option<i64>; 2],
    input_left: [[Lanes; 3]; 2],
    input_right: [[Lanes; 3]; 2],
}

/// [`LaneGroup::input_k`] of a constant profile's value.
const CONSTANT_K: i64 = i64::MIN;

impl Default for LaneGroup {
    fn default() -> Self {
        Self {
            active: false,
            len: 0,
            law: LaneState::default(),
            inputs: LaneInputs::default(),
            plant: Batch::default(),
            // Placeholders, never drawn from: they stand in the agents while active.
            noise: std::array::from_fn(|_| SensorNoise::new(0.0, 0.0, 0, 0)),
            measured: [OwnState::default(); LANES],
            reference: [Reference::default(); LANES],
            silent: false,
            offsets_m: None,
            vector_measured: None,
            input_k: [None; 2],
            input_left: [[[0.0; LANES]; 3]; 2],
            input_right: [[[0.0; LANES]; 3]; 2],
        }
    }
}

/// The lanes `l, l + len, l + 2·len, …` below [`LANES`]. Not `step_by`: its iterator
/// divides to count its steps, once per call, and it was called for every lane at every
/// tick (about 2 % of the paper run).
struct Copies {
    next: usize,
    step: usize,
}

impl Iterator for Copies {
    type Item = usize;

    #[inline]
    fn next(&mut self) -> Option<usize> {
        let m = self.next;
        (m < LANES).then(|| {
            self.next = m + self.step;
            m
        })
    }
}

/// Γ (`j` = 0) or d (`j` = 1) of `plant`'s lanes.
fn input_of(plant: &mut Batch, j: usize) -> &mut [Lanes; 3] {
    match j {
        0 => &mut plant.effectiveness,
        _ => &mut plant.disturbance_n,
    }
}

/// Vehicle `a`'s controller (26), if it flies that law.
pub(super) fn fault_tolerant(a: &Agent) -> Option<&FaultTolerant> {
    match &a.controller {
        Controller::FaultTolerant(c) => Some(c),
        Controller::Backstepping(_) => None,
    }
}

impl LaneGroup {
    pub(super) fn is_active(&self) -> bool {
        self.active
    }

    /// Moves the state of the group's vehicles (`first..`) into the lanes or out of them,
    /// so that it lives there exactly when `eligible`. A group that becomes eligible must
    /// have at least [`MIN_VEHICLES`] vehicles, all flying (26).
    pub(super) fn settle(
        &mut self,
        eligible: bool,
        agents: &mut [Agent],
        plants: &mut [Plant],
        ctx: &TickContext<'_>,
        first: usize,
    ) {
        match (self.active, eligible) {
            (false, true) => {
                self.activate(agents, plants, ctx.constant_plant_inputs);
                self.offsets_m = ctx.plan.fixed_offsets().map(|offsets| {
                    let mut by_component = [[0.0; LANES]; 3];
                    for (l, o) in offsets[first..first + self.len].iter().enumerate() {
                        for (c, x) in by_component.iter_mut().enumerate() {
                            x[l] = o[c];
                        }
                    }
                    mirror_all(&mut by_component, self.len);
                    by_component
                });
            }
            (true, false) => self.deactivate(agents, plants),
            _ => {}
        }
    }

    fn activate(&mut self, agents: &mut [Agent], plants: &[Plant], constant: Option<(Vec3, Vec3)>) {
        let len = agents.len();
        assert!(
            (MIN_VEHICLES..=LANES).contains(&len),
            "a group of {len} takes no lanes"
        );
        let inputs = match constant {
            Some((effectiveness, disturbance_n)) => PlantInputs {
                effectiveness,
                disturbance_n,
                ..PlantInputs::nominal(Vec3::zeros())
            },
            None => PlantInputs::nominal(Vec3::zeros()),
        };
        self.len = len;
        for (l, (a, p)) in agents.iter_mut().zip(plants).enumerate() {
            self.law
                .load(l, fault_tolerant(a).expect("a lane group flies controller (26)"));
            p.load_lane(&inputs, &mut self.plant, l);
            let errors = TrackingErrors::new(&a.measured, &a.reference);
            for m in self.copies(l) {
                self.inputs
                    .set_measured(m, &errors, &a.measured.vel_neu_mps, &a.reference.acc_neu_mps2);
            }
            std::mem::swap(&mut self.noise[l], &mut a.noise);
            (self.measured[l], self.reference[l]) = (a.measured, a.reference);
        }
        self.law.mirror(len);
        self.plant.mirror(len);
        self.silent = self.noise[..len].iter().all(SensorNoise::is_silent);
        self.vector_measured = None;
        self.input_k = [None; 2];
        self.active = true;
    }

    /// Lane `l` (one of `0..len`) and its copies: a value set lane by lane is written to
    /// all of them at once (copying the lanes afterwards read back what had just been
    /// stored, and stalled on it: 5 % of the paper run).
    #[inline]
    fn copies(&self, l: usize) -> Copies {
        Copies {
            next: l,
            step: self.len,
        }
    }

    /// Hands everything back: estimates, last outputs, plants, noise, measurements.
    fn deactivate(&mut self, agents: &mut [Agent], plants: &mut [Plant]) {
        if let (Some(centre), Some(offsets)) = (self.vector_measured.take(), self.offsets_m) {
            for (l, (measured, reference)) in self.measured.iter_mut().zip(&mut self.reference).enumerate() {
                *measured = self.plant.state(l);
                *reference = centre.offset_by(&Vec3::new(offsets[0][l], offsets[1][l], offsets[2][l]));
            }
        }
        for (l, (a, p)) in agents.iter_mut().zip(plants).enumerate() {
            if let Controller::FaultTolerant(c) = &mut a.controller {
                self.law.store(l, c);
            }
            a.output = self.law.output(l);
            a.to_plant_n = a.output.applied_n;
            p.store_lane(&self.plant, l);
            std::mem::swap(&mut self.noise[l], &mut a.noise);
            (a.measured, a.reference) = (self.measured[l], self.reference[l]);
        }
        self.active = false;
    }

    /// Phase 2a, first half, for vehicles `first..` (the group's): each one's neighbour
    /// sums r_i, ṙ_i (Eq. 14).
    pub(super) fn sum_neighbours(&mut self, ctx: &TickContext<'_>, first: usize) {
        for l in 0..self.len {
            let errors = self.inputs.errors(l);
            let neighbours = neighbours_of(ctx.graph, ctx.policy, first + l, ctx.t_s, ctx.published);
            let sums = consensus_terms(&errors, neighbours);
            for m in self.copies(l) {
                self.inputs.set_sums(m, sums);
            }
        }
    }

    /// Phase 2a, second half: one step of every controller (the group's `agents` carry
    /// the law's settings); F goes straight to the plants' lanes.
    pub(super) fn control(&mut self, agents: &[Agent], dt_s: f64) {
        let law = fault_tolerant(&agents[0]).expect("a lane group flies controller (26)");
        self.law.step(law, &self.inputs, dt_s);
        self.plant.force_wind_n = *self.law.applied_n();
    }

    /// The profiles' Γ and d for the group's vehicles, for the next [`Self::fly`].
    pub(super) fn set_plant_inputs(&mut self, effectiveness: &[Vec3], disturbance_n: &[Vec3]) {
        for (l, (e, d)) in effectiveness.iter().zip(disturbance_n).enumerate() {
            for m in self.copies(l) {
                for c in 0..3 {
                    self.plant.effectiveness[c][m] = e[c];
                    self.plant.disturbance_n[c][m] = d[c];
                }
            }
        }
    }

    /// Γ (`j` = 0) or d (`j` = 1) for the next [`Self::fly`], interpolated in vectors in
    /// `iv`, the profile's interval for the chunk whose vehicles `first..` are the group's:
    /// [`ProfileSampler::values`](skein_sitl::profile::ProfileSampler::values)' operations,
    /// without transposing its values lane by lane at every step (the samples are
    /// transposed once per interval).
    pub(super) fn interpolate_input(&mut self, j: usize, iv: &Interval<'_>, first: usize) {
        if self.input_k[j] != Some(iv.k) {
            let range = first..first + self.len;
            for (l, (a, b)) in iv.left[range.clone()].iter().zip(&iv.right[range]).enumerate() {
                for m in self.copies(l) {
                    for c in 0..3 {
                        self.input_left[j][c][m] = a[c];
                        self.input_right[j][c][m] = b[c];
                    }
                }
            }
            self.input_k[j] = Some(iv.k);
        }
        let (left, right, w) = (&self.input_left[j], &self.input_right[j], iv.w);
        let out = input_of(&mut self.plant, j);
        for c in 0..3 {
            for l in 0..LANES {
                out[c][l] = left[c][l] + (right[c][l] - left[c][l]) * w;
            }
        }
    }

    /// Γ (`j` = 0) or d (`j` = 1) of a constant profile, `value`, for every lane.
    pub(super) fn constant_input(&mut self, j: usize, value: Vec3) {
        if self.input_k[j] != Some(CONSTANT_K) {
            for (c, x) in input_of(&mut self.plant, j).iter_mut().enumerate() {
                *x = [value[c]; LANES];
            }
            self.input_k[j] = Some(CONSTANT_K);
        }
    }

    /// One plant sub-step of `dt_s`.
    pub(super) fn fly(&mut self, paper: bool, dt_s: f64) {
        plant_lanes::step(&mut self.plant, paper, dt_s);
    }

    /// Phase 3 for vehicles `first..`: measure at `t_next_s`, keep the own part of the
    /// next step's inputs, and publish into `next` (a group in the lanes is heard).
    pub(super) fn measure(
        &mut self,
        ctx: &TickContext<'_>,
        first: usize,
        t_next_s: f64,
        next: &mut [Published],
    ) {
        if let (true, Some(offsets)) = (self.silent, &self.offsets_m) {
            // The scalar path's operations, in vectors: measured = truth, p_i^d = p_o^d + p_i^F.
            let (x, centre) = (&mut self.inputs, &ctx.centre_next);
            let (pos, vel) = (&self.plant.pos_neu_m, &self.plant.vel_neu_mps);
            for c in 0..3 {
                for l in 0..LANES {
                    x.e1_m[c][l] = pos[c][l] - (centre.pos_neu_m[c] + offsets[c][l]);
                    x.e2_mps[c][l] = vel[c][l] - centre.vel_neu_mps[c];
                    x.vel_neu_mps[c][l] = vel[c][l];
                    x.ref_acc_neu_mps2[c][l] = centre.acc_neu_mps2[c];
                }
            }
            for (l, out) in next.iter_mut().enumerate() {
                *out = Published {
                    t_s: t_next_s,
                    errors: x.errors(l),
                };
            }
            self.vector_measured = Some(*centre);
            return;
        }
        for (l, out) in next.iter_mut().enumerate() {
            let measured = self.noise[l].measure(&self.plant.state(l));
            let reference = ctx.plan.offset_reference(&ctx.centre_next, first + l, t_next_s);
            let errors = TrackingErrors::new(&measured, &reference);
            for m in self.copies(l) {
                self.inputs
                    .set_measured(m, &errors, &measured.vel_neu_mps, &reference.acc_neu_mps2);
            }
            (self.measured[l], self.reference[l]) = (measured, reference);
            *out = Published {
                t_s: t_next_s,
                errors,
            };
        }
    }

    /// Lane `l`'s true plant state.
    pub(super) fn plant_state(&self, l: usize) -> PointMassState {
        self.plant.state(l)
    }

    /// Lane `l`'s last controller output.
    pub(super) fn output(&self, l: usize) -> ControlOutput {
        self.law.output(l)
    }

    /// Lane `l`'s last applied F, and whether it was saturated.
    pub(super) fn applied(&self, l: usize) -> (Vec3, bool) {
        self.law.applied(l)
    }

    /// Whether every plant state and estimate in the lanes is finite (`false` may also
    /// mean an overflow of the sums: then ask vehicle by vehicle).
    pub(super) fn finite(&self) -> bool {
        self.plant.state_finite() && self.law.estimates_finite()
    }

    /// Gives controller `c` lane `l`'s estimates (`c` is a copy of the lane's agent's).
    pub(super) fn store_estimates(&self, l: usize, c: &mut FaultTolerant) {
        self.law.store(l, c);
    }

    /// Lane `l`'s estimates.
    pub(super) fn estimates(&self, l: usize) -> Estimates {
        self.law.estimates(l)
    }

    /// Makes lane `l`'s plant velocity `value` (a test's NaN or overflow).
    #[cfg(test)]
    pub(super) fn set_velocity_x(&mut self, l: usize, value: f64) {
        self.plant.vel_neu_mps[0][l] = value;
    }

    /// Whether every spare lane `l` holds, bit for bit, lane `l mod len`'s plant, last
    /// output, estimates and next step's own inputs (of an active group).
    #[cfg(test)]
    pub(super) fn spare_lanes_copy_their_vehicles(&self) -> bool {
        let lane = |l: usize| {
            format!(
                "{:?}",
                (
                    self.plant.state(l),
                    self.plant.axes.map(|a| a[l]),
                    self.law.output(l),
                    self.law.estimates(l),
                    self.inputs.errors(l),
                )
            )
        };
        self.active && (self.len..LANES).all(|l| lane(l) == lane(l % self.len))
    }
}

/// Which groups of [`LANES`] vehicles (fleet index / LANES) fly controller (26)
/// with one law's settings, so that their steps may share the lanes; the last group,
/// when partial, needs [`MIN_VEHICLES`].
pub(super) fn lane_laws(agents: &[Agent]) -> Vec<bool> {
    agents
        .chunks(LANES)
        .map(|group| {
            group.len() >= MIN_VEHICLES
                && fault_tolerant(&group[0]).is_some_and(|first| {
                    group
                        .iter()
                        .all(|a| fault_tolerant(a).is_some_and(|c| same_law(c, first)))
                })
        })
        .collect()
}
