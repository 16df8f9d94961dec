//! The simulator's side of a mission: the run-time events due at a tick, carried out on
//! each vehicle's [`Autonomy`](crate::mission::autonomy::Autonomy), and the autopilot's
//! hold that takes a vehicle leaving formation control.

use skein_protocol::mode::Mode;
use skein_sitl::vehicle::{hold_speed_floor_mps, Loiter};

use super::Simulation;
use crate::control::Vec3;
use crate::mission::link::LinkModel;
use crate::mission::{Step, VehicleMode};

impl Simulation {
    /// Carries out the run-time events due by `t_s`, then runs every vehicle's
    /// [`Autonomy`] timers; a vehicle handed to its autopilot starts its hold where it is.
    pub(super) fn apply_events(&mut self, t_s: f64) {
        while let Some(step) = self.program.pop_due(t_s) {
            match step {
                Step::LinkCut { vehicle, cut: true } => self.agents[vehicle].autonomy.on_link_cut(t_s),
                Step::LinkCut { vehicle, cut: false } => self.agents[vehicle].autonomy.on_link_restored(t_s),
                Step::Lose { vehicle } => self.agents[vehicle].autonomy.on_loss(),
                Step::Reboot { vehicle, gap_s } => {
                    if self.agents[vehicle].autonomy.on_reboot(t_s, gap_s) {
                        self.start_hold(vehicle, Mode::Hold);
                    }
                }
                Step::Pilot { vehicle, mode } => {
                    self.agents[vehicle].autonomy.on_pilot(t_s, mode);
                    self.start_hold(vehicle, mode);
                }
                Step::Leave { vehicle } => {
                    self.agents[vehicle].autonomy.on_leave();
                    self.start_hold(vehicle, Mode::Hold);
                }
                Step::Join { vehicle } | Step::Engage { vehicle } => {
                    self.agents[vehicle].autonomy.on_join(t_s)
                }
                Step::Release { vehicle, mode } => {
                    self.agents[vehicle].autonomy.on_hand_over(mode);
                    self.start_hold(vehicle, mode);
                }
                Step::Gains { vehicle, gains } => {
                    self.agents[vehicle].controller.set_gains(gains);
                    self.refresh_lane_laws();
                }
                Step::Impair {
                    vehicle,
                    impairment,
                    event,
                } => {
                    let last_n = self.to_plant_n(vehicle);
                    self.agents[vehicle].link = LinkModel::new(
                        &impairment,
                        self.dt_control_s,
                        self.seed ^ event as u64,
                        vehicle,
                        last_n,
                    );
                }
            }
        }
        for k in 0..self.agents.len() {
            if let Some(VehicleMode::Flying(m)) = self.agents[k].autonomy.advance(t_s) {
                if m != Mode::External {
                    self.start_hold(k, m);
                }
            }
        }
    }

    /// The autopilot's own guidance takes vehicle `k` in mode `m`, as the SITL starts it:
    /// circle here (home, for RTL) at the current speed, no slower than the hold floor.
    pub(super) fn start_hold(&mut self, k: usize, m: Mode) {
        let s = self.plant_state(k);
        let h = &self.hold;
        let centre = match m {
            Mode::Rtl => Vec3::new(h.homes_neu_m[k].x, h.homes_neu_m[k].y, s.pos_neu_m.z),
            _ => s.pos_neu_m,
        };
        self.agents[k].loiter = Loiter {
            centre_neu_m: centre,
            radius_m: h.radius_m,
            speed_mps: s
                .vel_neu_mps
                .norm()
                .max(hold_speed_floor_mps(h.masses_kg[k], &h.airframe, &h.limits)),
            clockwise: true,
        };
    }
}
