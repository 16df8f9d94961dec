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
//! autopilot's own hold (the SITL's [`skein_sitl::vehicle::hold_force`]) when it leaves
//! formation control.
//! Neighbours older than `bridge.neighbour_max_age_s` drop out of r_i, as in the bridge.
//! An impaired link (a vehicle's `link`, or a `link_impair` event) loses samples and
//! setpoints and delays the force by its round trip ([`LinkModel`]).
//!
//! The modules, one job each:
//! - `agent`: one vehicle's controller side — measure, hear its neighbours (the one rule
//!   of [`crate::control::exchange`]), step its law or its autopilot's hold, publish;
//! - `profiles`: Γ, d and the gust, sampled for a chunk of vehicles at once;
//! - `tick`: one control tick of the fleet, in parallel chunks of whole lane groups;
//! - `lane_group`: eight vehicles' plants and controllers (26) in vector lanes;
//! - `state`: a vehicle's state wherever it lives (its lane group or its own);
//! - `events`: the mission's run-time events, carried out at the tick they fall in;
//! - `record`: the metrics, mission samples and divergence read off the fleet;
//! - `run`: a whole run, with its recording and expectations, and its result.
//!
//! This file builds the [`Simulation`] and holds what the modules share.

mod agent;
mod airframe;
mod context;
mod events;
mod guard;
mod lane_group;
mod profiles;
mod record;
pub mod rehearsal;
mod run;
mod state;
mod tick;
pub mod tune;

use agent::{gather_neighbours, Agent};
use context::HoldModel;
/// The fewest vehicles a lane group may fly in the lanes with (see the group's docs).
pub use lane_group::MIN_VEHICLES as LANE_GROUP_MIN_VEHICLES;
use lane_group::{lane_laws, LaneGroup};
use profiles::{Profiles, Scratch};
use run::on_pool_worker;
pub use run::{run, run_reporting, RunOptions};
use skein_protocol::mode::{Flavour, Mode};
use skein_sitl::aircraft::{FaultPlacement, Plant, PlantInputs, PointMassState, SensorNoise};
use skein_sitl::vehicle::Loiter;

use crate::control::exchange::{ExchangePolicy, Published};
use crate::control::factory;
use crate::control::fault_tolerant::lanes as ft_lanes;
use crate::control::safety::{Activity, Grid, Heard, SafetyConfig};
use crate::control::{ControlOutput, Controller, Graph, Plan, Reference, StepInput, TrackingErrors, Vec3};
use crate::mission::autonomy::{Autonomy, AutonomyConfig};
use crate::mission::link::LinkModel;
use crate::mission::{Program, VehicleMode};
use crate::report::metrics::SampleScratch;
use crate::scenario::Scenario;

/// Fleets at least this large step their vehicles in parallel.
const PARALLEL_MIN_VEHICLES: usize = 64;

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
    /// The mission's run-time steps, and how far it has got.
    program: Program,
    neighbour_max_age_s: f64,
    extrapolate: bool,
    hold: HoldModel,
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
    /// The envelope guard per vehicle, and every breach.
    guards: Vec<crate::guard::Guard>,
    /// What a breach hands the vehicle to (`[guard] action`).
    guard_release_mode: Mode,
    trips: Vec<(usize, f64, crate::guard::Breach)>,
    /// The safety filter's settings when it acts (`[safety]`), and every vehicle as last
    /// heard (its measurement), for it.
    safety: Option<SafetyConfig>,
    heard: Vec<Option<Heard>>,
    /// `heard` binned for the filter's search of who is in range.
    grid: Grid,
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
                    airframe: p.airframe_model.map(|m| {
                        Box::new(airframe::AirframeFlight::new(
                            m,
                            p.airframe,
                            scenario.airframe_limits(),
                            scenario.trim.map(|t| (t, v.mass_estimate_kg)),
                        ))
                    }),
                    safety: Activity::default(),
                    halves: Vec::new(),
                    near: Vec::new(),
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
            program: scenario.program_for(None),
            neighbour_max_age_s: scenario.bridge.neighbour_max_age_s,
            extrapolate: scenario.bridge.extrapolate_neighbours,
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
            // The airframe plant recomputes each vehicle's force at every plant step, which
            // the lanes (F held over the tick) cannot.
            plant_lanes: p.gust_neu_mps.for_fleet().constant() == Some(Vec3::zeros())
                && p.airframe_model.is_none(),
            paper_placement: p.placement == FaultPlacement::Paper,
            constant_plant_inputs,
            recheck_groups: true,
            guards: scenario
                .guard_envelopes()
                .into_iter()
                .map(crate::guard::Guard::new)
                .collect(),
            guard_release_mode: scenario.guard.release_mode,
            trips: Vec::new(),
            safety: scenario.safety.and_then(|s| s.active()),
            heard: vec![None; n],
            grid: Grid::default(),
        };
        // The filter steps each vehicle on its own (the lanes have no place for it).
        sim.controller_lanes = sim.safety.is_none();
        sim.refresh_lane_laws();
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
        self.controller_lanes = on && self.safety.is_none();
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

    pub(super) fn refresh_lane_laws(&mut self) {
        self.recheck_groups = true;
        self.lane_laws = if self.controller_lanes {
            lane_laws(&self.agents)
        } else {
            Vec::new()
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

    /// What vehicle `i`'s safety filter did at the last tick.
    pub fn filter_step(&self, i: usize) -> Activity {
        self.agents[i].safety
    }

    /// Every vehicle as heard at `t_s` for the safety filter: its measurement while it is
    /// heard; a cut or lost vehicle's last one ages in place, and a lost vehicle is gone.
    /// Binned into cubes of `cell_m` (the range).
    pub(super) fn refresh_heard(&mut self, t_s: f64, cell_m: f64) {
        for (h, a) in self.heard.iter_mut().zip(&self.agents) {
            if a.autonomy.is_lost() {
                *h = None;
            } else if a.autonomy.heard() {
                *h = Some(Heard {
                    t_s,
                    pos_neu_m: a.measured.pos_neu_m,
                    vel_neu_mps: a.measured.vel_neu_mps,
                });
            }
        }
        self.grid.rebuild(cell_m, &self.heard);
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
                    envelope: None,
                };
                controller.step(&input)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::report::metrics::MetricSample;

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
