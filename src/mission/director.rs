//! The SITL's share of a mission in `skein run`: it watches simulated time and, at each
//! event's mission time, cuts or impairs a vehicle's link, switches its mode as a pilot
//! would, or powers it off. Plant events need nothing here (they are in the profiles,
//! whose t = 0 the director moves to mission zero), and the bridge carries out gains,
//! leave and join itself: the director plays the mission program's [`Side::World`] steps.
//!
//! Mission zero is the bridge's: with `bridge.epoch = "engage"`, the epoch the bridge's
//! clock publishes; with "boot", the SITL's boot; with a Unix time, that instant of the
//! SITL's simulated UTC.

use std::sync::atomic::{AtomicI64, Ordering};
use std::sync::Arc;
use std::time::Duration;

use skein_sitl::net::Fleet;
use skein_sitl::vehicle::BOOT_UTC_USEC;

use super::{Program, Side, Step, VehicleMode};
use crate::scenario::{Epoch, Scenario};

/// Carries out a mission's SITL-side events.
#[derive(Debug, Clone)]
pub struct Director {
    /// The world's steps of the mission (links, power, the pilot).
    program: Program,
    epoch: Epoch,
    /// SITL time of mission zero, s, once known.
    start_s: Option<f64>,
    lost: Vec<bool>,
    /// The bridge's mission epoch (µs of SITL UTC, `i64::MIN` until known): with "engage",
    /// events then act at the very mission time the bridge's trajectory uses.
    bridge_epoch: Arc<AtomicI64>,
}

impl Director {
    /// `bridge_epoch` is the bridge's published epoch (see `ServiceOptions::epoch_sink`).
    pub fn new(s: &Scenario, bridge_epoch: Arc<AtomicI64>) -> Self {
        Self {
            program: s.program_for(Some(Side::World)),
            epoch: s.bridge.epoch,
            start_s: None,
            lost: vec![false; s.vehicles.len()],
            bridge_epoch,
        }
    }

    /// Mission time at SITL time `now`, once mission zero is known.
    pub fn mission_s(&self, now: Duration) -> Option<f64> {
        self.start_s.map(|s| now.as_secs_f64() - s)
    }

    /// Each vehicle's mode as the expectations see it.
    pub fn modes(&self, fleet: &Fleet<'_>) -> Vec<VehicleMode> {
        fleet
            .vehicles()
            .iter()
            .zip(&self.lost)
            .map(|(v, &lost)| {
                if lost {
                    VehicleMode::Lost
                } else {
                    VehicleMode::Flying(v.mode())
                }
            })
            .collect()
    }

    /// Call after every SITL tick.
    pub fn observe(&mut self, now: Duration, fleet: &mut Fleet<'_>) {
        if self.start_s.is_none() {
            self.start_s = match self.epoch {
                Epoch::Boot => Some(0.0),
                Epoch::UnixS(unix_s) => Some(unix_s - BOOT_UTC_USEC as f64 * 1e-6),
                Epoch::Engage => {
                    let us = self.bridge_epoch.load(Ordering::Relaxed);
                    (us != i64::MIN).then(|| (us - BOOT_UTC_USEC as i64) as f64 * 1e-6)
                }
            };
            let Some(start) = self.start_s else { return };
            for k in 0..fleet.vehicles().len() {
                fleet.vehicle_mut(k).set_profile_epoch(start);
            }
        }
        let Some(t) = self.mission_s(now) else { return };
        while let Some(step) = self.program.pop_due(t) {
            match step {
                Step::LinkCut { vehicle, cut } => fleet.set_link_cut(vehicle, cut),
                Step::Impair {
                    vehicle, impairment, ..
                } => fleet.set_impairment(vehicle, &impairment),
                Step::Lose { vehicle } => {
                    self.lost[vehicle] = true;
                    fleet.power_off(vehicle);
                }
                Step::Pilot { vehicle, mode } => fleet.vehicle_mut(vehicle).pilot_switch(now, mode),
                Step::Reboot { vehicle, gap_s } => fleet
                    .vehicle_mut(vehicle)
                    .reboot(now, Duration::from_secs_f64(gap_s)),
                // Not the world's: the bridge carries these out (`Side::Bridge`).
                Step::Leave { .. }
                | Step::Join { .. }
                | Step::Gains { .. }
                | Step::Release { .. }
                | Step::Engage { .. } => {}
            }
        }
    }
}
