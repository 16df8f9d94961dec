//! What a run reads off the fleet: the paper's metrics of the true state, the mission's
//! samples for its expectations, and divergence.

use super::Simulation;
use crate::control::fault_tolerant::lanes as ft_lanes;
use crate::mission::MissionRecorder;
use crate::report::metrics::{self, MetricSample};
use crate::report::separation::SeparationRecorder;

impl Simulation {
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
        let members = if self.program.is_empty() {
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

    /// Records the fleet's true positions and modes for the separation report.
    pub fn record_separation(&mut self, recorder: &mut SeparationRecorder) {
        self.collect_truth_positions();
        self.modes.clear();
        self.modes.extend(self.agents.iter().map(|a| a.autonomy.mode()));
        recorder.record_positions(self.time_s(), &self.truth_pos, &self.modes);
    }

    pub(super) fn divergence(&self, sample: &MetricSample, bound_m: f64) -> Option<String> {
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
