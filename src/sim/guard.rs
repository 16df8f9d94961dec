//! The envelope guard in `skein sim`, as the bridge has it: a commanded vehicle that breaks
//! its envelope is handed to its autopilot's hold for the rest of the run and leaves the
//! formation, and the run fails (`mission::expect::guard_check`).
//!
//! The bridge judges each telemetry sample; the simulator judges the true state at the
//! trace rate (a guard acting within a telemetry period of the breach either way).

use super::Simulation;
use crate::guard::Breach;

impl Simulation {
    /// Judges every commanded vehicle at the current time; returns how many tripped now.
    /// Call it after [`Simulation::sample_metrics`] of the same tick: it reuses the true
    /// positions and slot offsets that sampling left (the error |p_i − (p_o^d + p_i^F)| is
    /// the same sum, bit for bit, as `plan.offset_reference` would give).
    pub fn check_guards(&mut self) -> usize {
        let t_s = self.time_s();
        let mut tripped = 0;
        for k in 0..self.agents.len() {
            // A released vehicle is never commanded again (`Autonomy::on_release`).
            if !self.agents[k].autonomy.commanded() {
                continue;
            }
            let s = self.plant_state(k);
            let slot_m = self.metric_scratch.centre_m + self.metric_scratch.offsets[k];
            let error_m = (self.truth_pos[k] - slot_m).norm();
            if let Some(b) = self.guards[k].check(t_s, &s.pos_neu_m, &s.vel_neu_mps, error_m) {
                self.trip(k, t_s, b);
                tripped += 1;
            }
        }
        tripped
    }

    fn trip(&mut self, k: usize, t_s: f64, breach: Breach) {
        self.trips.push((k, t_s, breach));
        let mode = self.guard_release_mode;
        self.agents[k].autonomy.on_release(mode);
        self.start_hold(k, mode);
        self.recheck_groups = true;
    }

    /// Every breach so far: (vehicle index, time, what broke).
    pub fn guard_trips(&self) -> &[(usize, f64, Breach)] {
        &self.trips
    }
}
