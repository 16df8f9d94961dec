//! A vehicle's state wherever it lives: in its lane group while the group flies in vector
//! lanes, in its own plant and controller otherwise.

use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::aircraft::PointMassState;

use super::lane_group::LaneGroup;
use super::Simulation;
use crate::control::fault_tolerant::lanes as ft_lanes;
use crate::control::{ControlOutput, Estimates, Vec3};
use crate::trim::TrimEstimate;

impl Simulation {
    /// Vehicle `i`'s lane group, when its state lives there.
    pub(super) fn group_of(&self, i: usize) -> Option<(&LaneGroup, usize)> {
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

    /// The attitude setpoint vehicle `i`'s airframe plant flies now (`None` on the paper's
    /// point mass, which takes the force itself).
    pub fn airframe_setpoint(&self, i: usize) -> Option<AttitudeSetpoint> {
        self.agents[i].airframe.as_ref().map(|a| a.setpoint())
    }

    /// Vehicle `i`'s online trim corrections, when `[limits.trim]` is configured and it
    /// flies the airframe plant.
    pub fn trim_estimate(&self, i: usize) -> Option<TrimEstimate> {
        self.agents[i].airframe.as_ref().and_then(|a| a.trim_estimate())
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
    pub(super) fn to_plant_n(&self, i: usize) -> Vec3 {
        match self.group_of(i) {
            Some((g, l)) => g.output(l).applied_n,
            None => self.agents[i].to_plant_n,
        }
    }
}
