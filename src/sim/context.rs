//! What every vehicle's step reads during one tick, and the autopilot hold's model.

use skein_sitl::aircraft::Airframe;
use skein_sitl::mapping::AirframeLimits;

use crate::control::exchange::{ExchangePolicy, Published};
use crate::control::safety::{Grid, Heard, SafetyConfig};
use crate::control::{Graph, Plan, Reference, Vec3};

/// What the autopilot's own hold needs.
#[derive(Debug, Clone)]
pub(super) struct HoldModel {
    pub(super) airframe: Airframe,
    pub(super) limits: AirframeLimits,
    pub(super) radius_m: f64,
    pub(super) masses_kg: Vec<f64>,
    pub(super) homes_neu_m: Vec<Vec3>,
}

pub(super) struct TickContext<'a> {
    pub(super) graph: &'a Graph,
    pub(super) policy: ExchangePolicy,
    pub(super) published: &'a [Published],
    pub(super) plan: &'a Plan,
    /// p_o^d at the next tick, sampled once for the fleet.
    pub(super) centre_next: Reference,
    pub(super) hold: &'a HoldModel,
    pub(super) tick: u64,
    pub(super) t_s: f64,
    pub(super) dt_control_s: f64,
    pub(super) plant_substeps: usize,
    /// [`lane_laws`] of the fleet (all false with the lanes off).
    pub(super) lane_laws: &'a [bool],
    pub(super) plant_lanes: bool,
    pub(super) paper_placement: bool,
    /// Γ and d, when the same for every vehicle at all times.
    pub(super) constant_plant_inputs: Option<(Vec3, Vec3)>,
    /// Decide again which groups may be in the lanes (see [`Simulation::recheck_groups`]).
    pub(super) recheck_groups: bool,
    /// The safety filter's settings and every vehicle as heard at `t_s`, when it acts.
    pub(super) safety: Option<(&'a SafetyConfig, &'a [Option<Heard>], &'a Grid)>,
}
