//! The scenario's flight envelope, and the feasibility of a centre path for its formation.
//!
//! The envelope is the plant's airframe (drag polar, wing area, ρ), the force bounds of
//! `[limits]` (T ∈ [lo, hi] from `force_bound_n` and `thrust_range_n`, y0 on L sin φ and
//! L cos φ), and the mapping's bank, pitch and C_L limits. Each vehicle is checked on its own
//! slot p_o^d + p_i^F with the larger of its true and estimated mass, so that neither the
//! plant nor the controller's initial model lacks the force.

use crate::control::trajectory::{FlightEnvelope, Infeasibility, Slot};
use crate::control::Trajectory;

use super::Scenario;

impl Scenario {
    /// The envelope with full thrust and the heaviest vehicle's mass (true or estimated).
    pub fn flight_envelope(&self) -> FlightEnvelope {
        let heaviest = self
            .vehicles
            .iter()
            .map(|v| v.mass_kg.max(v.mass_estimate_kg))
            .fold(0.0, f64::max);
        FlightEnvelope::new(
            self.plant.airframe,
            heaviest,
            self.bounds(),
            self.airframe_limits(),
        )
    }

    /// Each vehicle's slot for the check: its offset p_i^F and the larger of its true and
    /// estimated mass.
    pub fn feasibility_slots(&self) -> Vec<Slot> {
        self.vehicles
            .iter()
            .zip(&self.offsets_m)
            .enumerate()
            .map(|(k, (v, o))| Slot {
                vehicle: Some(k + 1),
                offset_neu_m: *o,
                mass_kg: v.mass_kg.max(v.mass_estimate_kg),
            })
            .collect()
    }

    /// Whether every vehicle can fly `trajectory` (this scenario's, or one to switch to) in
    /// its slot with only `available_thrust_fraction` of the thrust bound: 1 when healthy,
    /// e.g. 0.5 for a lasting thrust fault. `Err` says why and where, per limit exceeded.
    pub fn check_trajectory(
        &self,
        trajectory: &Trajectory,
        available_thrust_fraction: f64,
    ) -> Result<(), Vec<Infeasibility>> {
        let envelope = self
            .flight_envelope()
            .with_thrust_fraction(available_thrust_fraction);
        trajectory.check_feasible_slots(&envelope, &self.feasibility_slots())
    }
}
