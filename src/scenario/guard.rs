//! Each vehicle's envelope for the guard (`[guard]`), from the scenario: its stall speed,
//! and a geofence around the whole mission.

use crate::control::Vec3;
use crate::guard::{Envelope, Fence};
use skein_sitl::vehicle::stall_speed_mps;

use super::Scenario;

/// Samples of the centre path the fence's box is taken over.
const FENCE_SAMPLES: usize = 400;

impl Scenario {
    /// Every vehicle's envelope, in vehicle order: `[guard]`'s floor, sink rate and
    /// divergence rule, its stall margin at its true mass, and the fence. The fence is one
    /// box for the whole mission, so it is taken once (it walks every slot's path: taken
    /// per vehicle, a fleet of 1000 cost 4·10⁸ path samples to build).
    pub fn guard_envelopes(&self) -> Vec<Envelope> {
        let g = &self.guard;
        let fence = g.fence_margin_m.map(|m| self.fence(m));
        let limits = self.airframe_limits();
        self.vehicles
            .iter()
            .map(|v| {
                let stall = stall_speed_mps(v.mass_kg, &self.plant.airframe, &limits);
                Envelope {
                    floor_m: g.altitude_floor_m,
                    max_sink_mps: g.max_sink_mps,
                    min_speed_mps: g.stall_margin.map(|m| m * stall),
                    fence,
                    divergence: g.divergence,
                }
            })
            .collect()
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

#[cfg(test)]
mod tests {
    const LIGHT: &str = include_str!("../../configs/airframes/light-aircraft.toml");

    #[test]
    fn every_vehicle_gets_its_own_stall_margin_and_the_one_fence() {
        // Vehicle 2 at 1.21 times the mass: its stall speed, √(2mg / ρSC_L,max), is 1.1 times.
        let marker = "[[vehicle]]\nmass_kg = 1000.0";
        let second = LIGHT.match_indices(marker).nth(1).unwrap().0;
        let text = format!(
            "{}[[vehicle]]\nmass_kg = 1210.0{}\n[guard]\nstall_margin = 1.3\nfence_margin_m = 200.0\n",
            &LIGHT[..second],
            &LIGHT[second + marker.len()..],
        );
        let s = crate::scenario::parse(&text, "light-aircraft.toml").unwrap();
        assert_eq!(s.vehicles[1].mass_kg, 1210.0);
        let envelopes = s.guard_envelopes();
        assert_eq!(envelopes.len(), s.vehicles.len());
        let v_min = |k: usize| envelopes[k].min_speed_mps.unwrap();
        assert!(
            (v_min(1) / v_min(0) - 1.1).abs() < 1e-12,
            "{} {}",
            v_min(1),
            v_min(0)
        );
        assert_eq!(v_min(0), v_min(2));
        let fence = envelopes[0].fence.unwrap();
        assert!(envelopes.iter().all(|e| e.fence == Some(fence)));
        // Every start, and every slot's path at the start and the end, lie 200 m inside it.
        let inside = |p: crate::control::Vec3| {
            (p - fence.min_neu_m).min() >= 200.0 - 1e-9 && (fence.max_neu_m - p).min() >= 200.0 - 1e-9
        };
        assert!(s.vehicles.iter().all(|v| inside(v.initial.pos_neu_m)));
        for t in [0.0, s.duration_s] {
            let centre = s.plan.centre(t).pos_neu_m;
            assert!((0..s.plan.slots()).all(|slot| inside(centre + s.plan.offset(slot, t).0)));
        }
    }
}
