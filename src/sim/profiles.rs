//! The plant side's time-varying inputs (Γ, d and the gust), sampled for a chunk of
//! vehicles at once, into scalars or straight into the lane groups.

use skein_sitl::profile::{FleetProfile, LanePool, ProfileSampler};

use super::lane_group::LaneGroup;
use crate::control::fault_tolerant::lanes as ft_lanes;
use crate::control::Vec3;

/// The plant side's time-varying inputs, evaluated for a range of vehicles at once.
#[derive(Debug, Clone)]
pub(super) struct Profiles {
    pub(super) effectiveness: FleetProfile,
    pub(super) disturbance_n: FleetProfile,
    pub(super) gust_neu_mps: FleetProfile,
    pub(super) rate_hz: Option<f64>,
}

/// Per-chunk sampling state and buffers for profile evaluation, reused every tick.
#[derive(Debug, Clone, Default)]
pub(super) struct Scratch {
    pub(super) samplers: [ProfileSampler; 3],
    pub(super) values: [Vec<Vec3>; 3],
    /// `values` of a constant profile, filled once.
    pub(super) constant_filled: [bool; 3],
    pub(super) pool: LanePool,
}

impl Profiles {
    /// Samples every profile at `t_s` for vehicles with 1-based indices `lanes_i` into
    /// `sc.values`.
    pub(super) fn sample(&self, t_s: f64, lanes_i: &[f64], sc: &mut Scratch) {
        let profiles = [&self.effectiveness, &self.disturbance_n, &self.gust_neu_mps];
        for (j, profile) in profiles.into_iter().enumerate() {
            let values = &mut sc.values[j];
            if profile.is_constant() && sc.constant_filled[j] && values.len() == lanes_i.len() {
                continue;
            }
            values.resize(lanes_i.len(), Vec3::zeros());
            sc.samplers[j].values(profile, self.rate_hz, t_s, lanes_i, values, &mut sc.pool);
            sc.constant_filled[j] = profile.is_constant();
        }
    }

    /// Γ and d at `t_s` straight into `groups` (all in the lanes; the chunk's vehicles
    /// are `lanes_i`), interpolated there in vectors. `false` when either must be
    /// evaluated exactly at `t_s` (an interval with a jump, or no sampling rate): then
    /// [`Self::sample`] and [`LaneGroup::set_plant_inputs`] must set both.
    pub(super) fn sample_into_groups(
        &self,
        t_s: f64,
        lanes_i: &[f64],
        sc: &mut Scratch,
        groups: &mut [LaneGroup],
    ) -> bool {
        for (j, profile) in [&self.effectiveness, &self.disturbance_n].into_iter().enumerate() {
            if let Some(value) = profile.constant() {
                groups.iter_mut().for_each(|g| g.constant_input(j, value));
                continue;
            }
            let Some(iv) = sc.samplers[j].interval(profile, self.rate_hz, t_s, lanes_i, &mut sc.pool) else {
                return false;
            };
            for (g, group) in groups.iter_mut().enumerate() {
                group.interpolate_input(j, &iv, g * ft_lanes::LANES);
            }
        }
        true
    }

    /// Γ and d when neither depends on `t` or `i`.
    pub(super) fn constant_plant_inputs(&self) -> Option<(Vec3, Vec3)> {
        Some((self.effectiveness.constant()?, self.disturbance_n.constant()?))
    }
}
