//! Each vehicle's envelope for the guard (`[guard]`), from the scenario: its stall speed,
//! and a geofence around the whole mission.

use crate::control::Vec3;
use crate::guard::{Envelope, Fence};
use skein_sitl::vehicle::stall_speed_mps;

use super::Scenario;

/// Samples of the centre path the fence's box is taken over.
const FENCE_SAMPLES: usize = 400;

impl Scenario {
    /// Vehicle `k`'s envelope: `[guard]`'s floor, sink rate and divergence rule, its stall
    /// margin at its true mass, and the fence.
    pub fn guard_envelope(&self, k: usize) -> Envelope {
        let g = &self.guard;
        let stall = stall_speed_mps(
            self.vehicles[k].mass_kg,
            &self.plant.airframe,
            &self.airframe_limits(),
        );
        Envelope {
            floor_m: g.altitude_floor_m,
            max_sink_mps: g.max_sink_mps,
            min_speed_mps: g.stall_margin.map(|m| m * stall),
            fence: g.fence_margin_m.map(|m| self.fence(m)),
            divergence: g.divergence,
        }
    }

    /// The box holding every slot's path over the run and every start, grown by
    /// `margin_m` on each side.
    fn fence(&self, margin_m: f64) -> Fence {
        let mut lo = Vec3::repeat(f64::INFINITY);
        let mut hi = Vec3::repeat(f64::NEG_INFINITY);
        let mut take = |p: Vec3| {
            lo = lo.inf(&p);
            hi = hi.sup(&p);
        };
        for i in 0..=FENCE_SAMPLES {
            let t = self.duration_s * i as f64 / FENCE_SAMPLES as f64;
            let centre = self.plan.centre(t).pos_neu_m;
            for slot in 0..self.plan.slots() {
                take(centre + self.plan.offset(slot, t).0);
            }
        }
        for v in &self.vehicles {
            take(v.initial.pos_neu_m);
        }
        let m = Vec3::repeat(margin_m);
        Fence {
            min_neu_m: lo - m,
            max_neu_m: hi + m,
        }
    }
}
