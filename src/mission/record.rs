//! What expectations are judged on: the fleet's true state at the trace rate, with each
//! vehicle's mode. `skein sim` and `skein run` fill it the same way.

use crate::control::{Graph, Plan, Vec3};
use crate::report::metrics::{self, SampleScratch};

use super::VehicleMode;

/// The fleet at one instant.
#[derive(Debug, Clone, PartialEq)]
pub struct MissionSample {
    pub t_s: f64,
    /// μ1 over the vehicles under formation control (NaN when there are none).
    pub mu1_m: f64,
    /// μ2 when exactly four vehicles are under formation control.
    pub mu2_m: Option<f64>,
    /// The formation-keeping error over the graph's edges between members.
    pub formation_error_m: f64,
    /// ‖e_i1‖ of every vehicle against its slot (NaN once lost).
    pub vehicle_error_m: Vec<f64>,
    /// The smallest distance between two vehicles still flying.
    pub min_separation_m: f64,
    /// The largest |F| component applied by a formation controller since the last sample.
    pub max_abs_force_n: [f64; 3],
    pub modes: Vec<VehicleMode>,
}

/// Collects [`MissionSample`]s, with the force maximum between them.
#[derive(Debug, Clone, Default)]
pub struct MissionRecorder {
    pub samples: Vec<MissionSample>,
    /// Leave out the smallest separation (NaN), an O(N²) search, when nothing judges it
    /// (the console's live mission of a large fleet with no separation expectation).
    pub skip_separation: bool,
    force_since_n: Vec3,
    scratch: SampleScratch,
}

impl MissionRecorder {
    /// Counts one applied force of a commanded vehicle towards the next sample.
    #[inline]
    pub fn record_force(&mut self, applied_n: &Vec3) {
        self.force_since_n = self.force_since_n.sup(&applied_n.abs());
    }

    /// Records the fleet at `t_s` from the true positions and modes; `member[k]` says
    /// whether vehicle k is under formation control.
    pub fn record(
        &mut self,
        t_s: f64,
        plan: &Plan,
        graph: &Graph,
        pos_neu_m: &[Vec3],
        modes: &[VehicleMode],
        member: &[bool],
    ) -> &MissionSample {
        let centre_m = plan.centre(t_s).pos_neu_m;
        let m = metrics::sample_at(
            t_s,
            centre_m,
            plan,
            graph,
            pos_neu_m,
            Some(member),
            &mut self.scratch,
        );
        let (centre_m, offsets) = (self.scratch.centre_m, &self.scratch.offsets);
        let vehicle_error_m = pos_neu_m
            .iter()
            .enumerate()
            .map(|(k, p)| {
                if modes[k] == VehicleMode::Lost {
                    f64::NAN
                } else {
                    (p - (centre_m + offsets[k])).norm()
                }
            })
            .collect();
        let mut min_separation_m = f64::INFINITY;
        if self.skip_separation {
            min_separation_m = f64::NAN;
        } else {
            for i in 0..pos_neu_m.len() {
                for j in i + 1..pos_neu_m.len() {
                    if modes[i] != VehicleMode::Lost && modes[j] != VehicleMode::Lost {
                        min_separation_m = min_separation_m.min((pos_neu_m[i] - pos_neu_m[j]).norm());
                    }
                }
            }
        }
        self.samples.push(MissionSample {
            t_s,
            mu1_m: m.mu1_m,
            mu2_m: m.mu2_m,
            formation_error_m: m.formation_error_m,
            vehicle_error_m,
            min_separation_m,
            max_abs_force_n: self.force_since_n.into(),
            modes: modes.to_vec(),
        });
        self.force_since_n = Vec3::zeros();
        self.samples.last().expect("just pushed")
    }
}
