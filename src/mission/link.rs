//! The headless simulator's model of an impaired MAVLink link, so that a mission's
//! `link_impair` (and a vehicle's configured `link`) acts in `skein sim` as it does on the
//! SITL's links: each control tick, the own-state sample going up and the setpoint coming
//! back are each lost with probability `loss` (seeded, per vehicle and tick), and each
//! arrives `latency_ms` late.
//!
//! A lost sample means no controller step that tick (the last F stays commanded); a lost
//! setpoint means the autopilot keeps the last one it received. Latency is modelled as the
//! round trip on the actuation path: the force computed now reaches the plant 2·latency
//! later (rounded to control ticks), which is the loop delay the controller sees. Jitter,
//! duplication and reordering are not modelled (they need datagrams).

use skein_sitl::seed::{self, splitmix64, unit};
use std::collections::VecDeque;

use skein_sitl::net::impair::Impairment;

use crate::control::Vec3;

/// One vehicle's link, headless.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkModel {
    loss: f64,
    delay_ticks: usize,
    seed: u64,
    /// Setpoints in flight: `None` for one that was lost.
    in_flight: VecDeque<Option<Vec3>>,
    /// What the autopilot applies: the last setpoint that arrived.
    delivered_n: Vec3,
}

impl LinkModel {
    /// `None` for a perfect link. `applied_n` is what the autopilot applies now.
    pub fn new(
        imp: &Impairment,
        dt_control_s: f64,
        seed: u64,
        vehicle: usize,
        applied_n: Vec3,
    ) -> Option<Self> {
        if imp.loss <= 0.0 && imp.latency_ms <= 0.0 {
            return None;
        }
        Some(Self {
            loss: imp.loss,
            delay_ticks: (2.0 * imp.latency_ms * 1e-3 / dt_control_s).round() as usize,
            seed: seed::sim_link(seed, vehicle),
            in_flight: VecDeque::new(),
            delivered_n: applied_n,
        })
    }

    fn lost(&self, tick: u64, direction: u64) -> bool {
        // A hash of (vehicle, tick, direction): draws independent of thread scheduling.
        let u = splitmix64(self.seed ^ splitmix64(tick.wrapping_mul(2).wrapping_add(direction)));
        unit(u) < self.loss
    }

    /// Whether this tick's own-state sample reaches the controller.
    #[inline]
    pub fn sample_arrives(&self, tick: u64) -> bool {
        !self.lost(tick, 0)
    }

    /// Sends this tick's setpoint `commanded_n` and returns what the autopilot applies.
    pub fn actuate(&mut self, tick: u64, commanded_n: Vec3) -> Vec3 {
        let arrives = !self.lost(tick, 1);
        self.in_flight.push_back(arrives.then_some(commanded_n));
        while self.in_flight.len() > self.delay_ticks {
            if let Some(Some(f)) = self.in_flight.pop_front() {
                self.delivered_n = f;
            }
        }
        self.delivered_n
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn imp(loss: f64, latency_ms: f64) -> Impairment {
        Impairment {
            loss,
            latency_ms,
            ..Impairment::default()
        }
    }

    #[test]
    fn a_perfect_link_is_no_model() {
        assert!(LinkModel::new(&imp(0.0, 0.0), 0.02, 1, 0, Vec3::zeros()).is_none());
    }

    #[test]
    fn latency_delays_the_force_by_the_round_trip() {
        // 50 ms each way at 50 Hz: 100 ms = 5 ticks.
        let mut l = LinkModel::new(&imp(0.0, 50.0), 0.02, 1, 0, Vec3::zeros()).unwrap();
        let out: Vec<f64> = (0..10)
            .map(|k| l.actuate(k, Vec3::new(k as f64 + 1.0, 0.0, 0.0)).x)
            .collect();
        assert_eq!(out, vec![0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn loss_drops_about_its_share_deterministically() {
        let l = LinkModel::new(&imp(0.2, 0.0), 0.02, 7, 3, Vec3::zeros()).unwrap();
        let lost = (0..100_000).filter(|&k| !l.sample_arrives(k)).count();
        assert!((19_000..21_000).contains(&lost), "{lost}");
        let again = LinkModel::new(&imp(0.2, 0.0), 0.02, 7, 3, Vec3::zeros()).unwrap();
        assert!((0..1000).all(|k| l.sample_arrives(k) == again.sample_arrives(k)));
        // A lost setpoint leaves the last one applied.
        let mut a = again;
        let mut last = Vec3::zeros();
        for k in 0..1000 {
            let f = a.actuate(k, Vec3::new(k as f64, 0.0, 0.0));
            assert!(f.x == k as f64 || f == last);
            last = f;
        }
    }
}
