//! The true plant of one vehicle: Eq. (3) with the actuator effectiveness Γ_i(t) and
//! disturbance d_i(t) of Eq. (25), gusts, and a fixed-step RK4 integrator.
//!
//! The wind-axes force F is held constant over a step (the controller's zero-order hold);
//! β is re-evaluated at every RK4 stage from that stage's velocity. Profile values
//! (Γ, d, gust) are sampled once per plant step by the caller and held across its stages:
//! they vary over seconds, a step is a millisecond.

use super::aero::DragPolar;
use super::lanes::{self, Batch, LANES};
use super::{Airframe, PointMassState, Vec3, WindAxes, GRAVITY_NEU};
use serde::{Deserialize, Serialize};

/// Plants interleaved at most in scalar code: eight is what the interleaving was measured
/// with (and the lanes' width).
const INTERLEAVED: usize = 8;

/// Where the actuator effectiveness Γ_i acts (erratum E9).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FaultPlacement {
    /// As printed in Eq. (25): Γ_i·β_i·F_i, a loss applied in the inertial frame.
    #[default]
    Paper,
    /// β_i·Γ_i·F_i: the loss acts on thrust and lift in wind axes, as a real actuator's does.
    Actuator,
}

/// Everything outside the state that drives one plant step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlantInputs {
    /// F = [T, L sin φ, L cos φ] in wind axes, N.
    pub force_wind_n: Vec3,
    /// diag(Γ_i) = [δ⁽¹⁾, δ⁽²⁾, δ⁽³⁾], each in (0, 1].
    pub effectiveness: Vec3,
    /// d_i, N, inertial frame.
    pub disturbance_n: Vec3,
    /// Gust V_w, NEU m/s; enters the drag through the airspeed.
    pub wind_neu_mps: Vec3,
}

impl PlantInputs {
    /// A force with no fault, disturbance or gust.
    pub fn nominal(force_wind_n: Vec3) -> Self {
        Self {
            force_wind_n,
            effectiveness: Vec3::new(1.0, 1.0, 1.0),
            disturbance_n: Vec3::zeros(),
            wind_neu_mps: Vec3::zeros(),
        }
    }
}

/// One vehicle's true dynamics.
#[derive(Debug, Clone)]
pub struct Plant {
    pub state: PointMassState,
    mass_kg: f64,
    inv_mass: f64,
    airframe: Airframe,
    polar: DragPolar,
    pub placement: FaultPlacement,
    /// The last valid wind axes (low-speed rule of [`WindAxes`]).
    axes: WindAxes,
}

impl Plant {
    /// Plants [`Plant::step_batch`] steps together in vector lanes: a batch whose length is
    /// a multiple of this takes the lanes throughout, unless a group of them has a gust or
    /// mixes fault placements.
    pub const LANES: usize = LANES;

    pub fn new(state: PointMassState, mass_kg: f64, airframe: Airframe, placement: FaultPlacement) -> Self {
        let axes = WindAxes::from_velocity(&state.vel_neu_mps, &WindAxes::default());
        Self {
            state,
            mass_kg,
            inv_mass: 1.0 / mass_kg,
            airframe,
            polar: airframe.polar(),
            placement,
            axes,
        }
    }

    pub fn mass_kg(&self) -> f64 {
        self.mass_kg
    }

    pub fn airframe(&self) -> &Airframe {
        &self.airframe
    }

    /// The wind axes at the current state.
    pub fn axes(&self) -> WindAxes {
        self.axes
    }

    /// The wind-axes force the airframe really produces, for the induced drag: Γ·F in
    /// actuator placement, βᵀ·Γ·β·F in the paper's (evaluated at the step's start axes;
    /// β turns by far less than a degree within a step).
    fn effective_lift_n(&self, u: &PlantInputs) -> f64 {
        let eff = match self.placement {
            FaultPlacement::Paper => self.axes.to_wind(
                &self
                    .axes
                    .to_inertial(&u.force_wind_n)
                    .component_mul(&u.effectiveness),
            ),
            FaultPlacement::Actuator => u.force_wind_n.component_mul(&u.effectiveness),
        };
        (eff.y * eff.y + eff.z * eff.z).sqrt()
    }

    /// v̇ at velocity `vel` (Eq. 3 with Eq. 25's Γ and d).
    #[inline(always)]
    fn accel(&self, vel: &Vec3, u: &PlantInputs, lift_n: f64) -> Vec3 {
        let (axes, speed, inv_speed) = WindAxes::from_velocity_with_speed(vel, &self.axes);
        let applied = match self.placement {
            FaultPlacement::Paper => axes.to_inertial(&u.force_wind_n).component_mul(&u.effectiveness),
            FaultPlacement::Actuator => axes.to_inertial(&u.force_wind_n.component_mul(&u.effectiveness)),
        };
        let drag_n = if u.wind_neu_mps == Vec3::zeros() {
            self.polar.drag_n(speed, inv_speed, lift_n)
        } else {
            self.airframe.drag_n((vel - u.wind_neu_mps).norm(), lift_n)
        };
        // Eq. (3): v̇ = (α + ΓβF + d)/m + ε, with α = −D·e_v (Eq. 4).
        (applied + u.disturbance_n - drag_n * axes.e_v()) * self.inv_mass + GRAVITY_NEU
    }

    /// Advances the state by `dt_s` with classic RK4, F and the profiles held.
    ///
    /// The same operations in the same order as [`Plant::step_batch`], without its batch
    /// buffers: the SITL steps its vehicles one at a time.
    pub fn step(&mut self, u: &PlantInputs, dt_s: f64) {
        let (half, sixth) = (0.5 * dt_s, dt_s / 6.0);
        let lift = self.effective_lift_n(u);
        let v0 = self.state.vel_neu_mps;
        let a1 = self.accel(&v0, u, lift);
        let v1 = v0 + a1 * half;
        let a2 = self.accel(&v1, u, lift);
        let v2 = v0 + a2 * half;
        let a3 = self.accel(&v2, u, lift);
        let v3 = v0 + a3 * dt_s;
        let a4 = self.accel(&v3, u, lift);
        self.state.pos_neu_m += (v0 + 2.0 * v1 + 2.0 * v2 + v3) * sixth;
        self.state.vel_neu_mps = v0 + (a1 + 2.0 * a2 + 2.0 * a3 + a4) * sixth;
        self.axes = WindAxes::from_velocity(&self.state.vel_neu_mps, &self.axes);
    }

    /// [`Plant::step`] for many plants at once, `plants[k]` driven by `inputs[k]`.
    ///
    /// The result is bit-for-bit that of stepping each plant alone. Full groups of
    /// [`LANES`] plants go through the vector lane kernel ([`lanes`]); a smaller group, or
    /// one with a gust or with both fault placements in it, is interleaved in scalar code
    /// instead. Measured side by side: the lanes make 1000 vehicles 11–16 % faster, while
    /// the paper's four plants, padded into eight lanes here, were no faster than
    /// interleaved: moving each plant into the lanes and back at every step costs what
    /// the lanes save. A caller that keeps its plants in a [`Batch`] from step to step
    /// (`skein::sim`'s lane groups) saves it.
    pub fn step_batch(plants: &mut [Plant], inputs: &[PlantInputs], dt_s: f64) {
        assert_eq!(plants.len(), inputs.len(), "one input per plant");
        for (ps, us) in plants.chunks_mut(LANES).zip(inputs.chunks(LANES)) {
            let placement = ps[0].placement;
            let lanes_apply = ps.len() == LANES
                && ps.iter().all(|p| p.placement == placement)
                && us.iter().all(|u| u.wind_neu_mps == Vec3::zeros());
            if lanes_apply {
                let mut batch = Batch::default();
                for (l, (p, u)) in ps.iter().zip(us).enumerate() {
                    p.load_lane(u, &mut batch, l);
                }
                lanes::step(&mut batch, placement == FaultPlacement::Paper, dt_s);
                for (l, p) in ps.iter_mut().enumerate() {
                    p.store_lane(&batch, l);
                }
            } else {
                for (ps, us) in ps.chunks_mut(INTERLEAVED).zip(us.chunks(INTERLEAVED)) {
                    Self::step_interleaved(ps, us, dt_s);
                }
            }
        }
    }

    /// Up to [`INTERLEAVED`] plants in scalar code, stage by stage across them: one
    /// vehicle's RK4 is a serial chain of square roots and divisions, and interleaving
    /// independent vehicles lets the CPU overlap them instead of waiting on each.
    fn step_interleaved(ps: &mut [Plant], us: &[PlantInputs], dt_s: f64) {
        let half = 0.5 * dt_s;
        let sixth = dt_s / 6.0;
        let n = ps.len();
        let zero = [Vec3::zeros(); INTERLEAVED];
        let (mut v0, mut v1, mut v2, mut v3) = (zero, zero, zero, zero);
        let (mut a1, mut a2, mut a3, mut a4) = (zero, zero, zero, zero);
        let mut lift = [0.0; INTERLEAVED];
        for k in 0..n {
            lift[k] = ps[k].effective_lift_n(&us[k]);
            v0[k] = ps[k].state.vel_neu_mps;
        }
        for k in 0..n {
            a1[k] = ps[k].accel(&v0[k], &us[k], lift[k]);
            v1[k] = v0[k] + a1[k] * half;
        }
        for k in 0..n {
            a2[k] = ps[k].accel(&v1[k], &us[k], lift[k]);
            v2[k] = v0[k] + a2[k] * half;
        }
        for k in 0..n {
            a3[k] = ps[k].accel(&v2[k], &us[k], lift[k]);
            v3[k] = v0[k] + a3[k] * dt_s;
        }
        for k in 0..n {
            a4[k] = ps[k].accel(&v3[k], &us[k], lift[k]);
        }
        for (k, p) in ps.iter_mut().enumerate() {
            p.state.pos_neu_m += (v0[k] + 2.0 * v1[k] + 2.0 * v2[k] + v3[k]) * sixth;
            p.state.vel_neu_mps = v0[k] + (a1[k] + 2.0 * a2[k] + 2.0 * a3[k] + a4[k]) * sixth;
            p.axes = WindAxes::from_velocity(&p.state.vel_neu_mps, &p.axes);
        }
    }

    /// Puts this plant and its inputs into lane `l` of `b`, for [`lanes::step`].
    pub fn load_lane(&self, u: &PlantInputs, b: &mut Batch, l: usize) {
        for c in 0..3 {
            b.pos_neu_m[c][l] = self.state.pos_neu_m[c];
            b.vel_neu_mps[c][l] = self.state.vel_neu_mps[c];
            b.force_wind_n[c][l] = u.force_wind_n[c];
            b.effectiveness[c][l] = u.effectiveness[c];
            b.disturbance_n[c][l] = u.disturbance_n[c];
        }
        for (c, x) in self.axes.parts().into_iter().enumerate() {
            b.axes[c][l] = x;
        }
        b.inv_mass[l] = self.inv_mass;
        b.parasitic[l] = self.polar.parasitic;
        b.induced[l] = self.polar.induced;
        b.min_airspeed_mps[l] = self.polar.min_airspeed_mps;
        b.inv_min_airspeed[l] = self.polar.inv_min_airspeed;
    }

    /// Takes this plant's state (and wind axes) back from lane `l` of `b`.
    pub fn store_lane(&mut self, b: &Batch, l: usize) {
        for c in 0..3 {
            self.state.pos_neu_m[c] = b.pos_neu_m[c][l];
            self.state.vel_neu_mps[c] = b.vel_neu_mps[c][l];
        }
        self.axes = WindAxes::from_parts([b.axes[0][l], b.axes[1][l], b.axes[2][l], b.axes[3][l]]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aircraft::GRAVITY_MPS2;

    fn trimmed(mass: f64, speed: f64) -> (Plant, PlantInputs) {
        let plant = Plant::new(
            PointMassState::new(Vec3::new(0.0, 0.0, 500.0), Vec3::new(0.0, speed, 0.0)),
            mass,
            Airframe::PAPER,
            FaultPlacement::Paper,
        );
        let lift = mass * GRAVITY_MPS2;
        let drag = Airframe::PAPER.drag_n(speed, lift);
        (plant, PlantInputs::nominal(Vec3::new(drag, 0.0, lift)))
    }

    /// Erratum E1 pinned: T = D, L = mg, φ = 0 flies level and straight.
    #[test]
    fn trimmed_level_flight_stays_level() {
        let (mut plant, u) = trimmed(1.8, 100.0);
        for _ in 0..60_000 {
            plant.step(&u, 1e-3);
        }
        let s = plant.state;
        assert!((s.pos_neu_m.z - 500.0).abs() < 1e-6, "altitude {}", s.pos_neu_m.z);
        assert!((s.vel_neu_mps - Vec3::new(0.0, 100.0, 0.0)).norm() < 1e-9);
        assert!((s.pos_neu_m.y - 6000.0).abs() < 1e-6);
    }

    #[test]
    fn rk4_is_fourth_order_on_a_coordinated_turn() {
        // Constant-speed level turn: T = D, L cos φ = mg. The exact path is a circle of
        // radius V²/(g tan φ); compare end positions with halved steps.
        let (m, v, phi) = (2.0, 50.0, 0.5_f64);
        let lift = m * GRAVITY_MPS2 / phi.cos();
        let drag = Airframe::PAPER.drag_n(v, lift);
        let u = PlantInputs::nominal(Vec3::new(drag, lift * phi.sin(), lift * phi.cos()));
        let run = |dt: f64| {
            let mut p = Plant::new(
                PointMassState::new(Vec3::zeros(), Vec3::new(v, 0.0, 0.0)),
                m,
                Airframe::PAPER,
                FaultPlacement::Paper,
            );
            for _ in 0..(10.0 / dt).round() as usize {
                p.step(&u, dt);
            }
            p.state.pos_neu_m
        };
        let radius = v * v / (GRAVITY_MPS2 * phi.tan());
        let omega = v / radius;
        let exact = Vec3::new(
            radius * (omega * 10.0).sin(),
            radius * (1.0 - (omega * 10.0).cos()),
            0.0,
        );
        let e1 = (run(0.02) - exact).norm();
        let e2 = (run(0.01) - exact).norm();
        assert!(e1 < 1e-3, "error {e1}");
        assert!(e1 / e2 > 12.0, "convergence ratio {}", e1 / e2);
    }

    #[test]
    fn fault_placements_differ_only_when_gamma_is_not_uniform() {
        let vel = Vec3::new(60.0, 30.0, 10.0);
        let mk = |placement, eff: Vec3| {
            let mut p = Plant::new(
                PointMassState::new(Vec3::zeros(), vel),
                2.0,
                Airframe::PAPER,
                placement,
            );
            let mut u = PlantInputs::nominal(Vec3::new(100.0, 20.0, 40.0));
            u.effectiveness = eff;
            p.step(&u, 0.01);
            p.state.vel_neu_mps
        };
        let half = Vec3::new(0.5, 0.5, 0.5);
        assert!((mk(FaultPlacement::Paper, half) - mk(FaultPlacement::Actuator, half)).norm() < 1e-9);
        let thrust_loss = Vec3::new(0.5, 1.0, 1.0);
        assert!(
            (mk(FaultPlacement::Paper, thrust_loss) - mk(FaultPlacement::Actuator, thrust_loss)).norm()
                > 1e-3
        );
    }

    #[test]
    fn batch_stepping_equals_stepping_alone() {
        let mk = |k: usize| {
            let kf = k as f64;
            Plant::new(
                PointMassState::new(
                    Vec3::new(kf, 2.0 * kf, 100.0),
                    Vec3::new(30.0 + kf, 5.0 - kf, 0.3 * kf),
                ),
                1.5 + 0.05 * kf,
                Airframe::PAPER,
                if k.is_multiple_of(2) {
                    FaultPlacement::Paper
                } else {
                    FaultPlacement::Actuator
                },
            )
        };
        let inputs: Vec<PlantInputs> = (0..11)
            .map(|k| {
                let mut u = PlantInputs::nominal(Vec3::new(20.0 + k as f64, 3.0, 15.0));
                u.effectiveness = Vec3::new(0.9, 1.0, 0.8);
                u.wind_neu_mps = Vec3::new(0.0, k as f64 * 0.5, 0.0);
                u
            })
            .collect();
        let mut alone: Vec<Plant> = (0..11).map(mk).collect();
        let mut batch = alone.clone();
        for _ in 0..100 {
            for (p, u) in alone.iter_mut().zip(&inputs) {
                p.step(u, 1e-3);
            }
            Plant::step_batch(&mut batch, &inputs, 1e-3);
        }
        for (a, b) in alone.iter().zip(&batch) {
            assert_eq!(a.state, b.state);
        }
    }

    /// The lane kernel and the interleaved path against the scalar step, bit for bit: each
    /// placement, with faults and disturbances, and plants that exercise
    /// the low-speed rule (nearly at rest, straight up, straight down).
    #[test]
    fn lane_kernel_equals_the_scalar_step_bit_for_bit() {
        let velocities = [
            Vec3::new(3.0, 100.0, 1.0),
            Vec3::new(-60.0, 20.0, -15.0),
            Vec3::new(0.2, 0.1, 0.05),
            Vec3::new(0.0, 0.0, 20.0),
            Vec3::new(0.0, 0.0, -20.0),
            Vec3::new(1e-7, 0.0, 5.0),
            Vec3::new(40.0, -40.0, 0.0),
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(90.0, 5.0, -30.0),
            Vec3::new(-1.0, -99.0, 2.0),
            Vec3::new(0.4, 0.0, 0.0),
        ];
        let bits = |p: &Plant| {
            let (s, a) = (p.state, p.axes.parts());
            s.pos_neu_m
                .iter()
                .chain(s.vel_neu_mps.iter())
                .chain(a.iter())
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
        };
        // Eleven plants: a full group takes the lanes, the other three are interleaved.
        for (placement, n) in [
            (FaultPlacement::Paper, 11),
            (FaultPlacement::Actuator, 11),
            (FaultPlacement::Paper, 3),
        ] {
            let mut alone: Vec<Plant> = velocities[..n]
                .iter()
                .enumerate()
                .map(|(k, v)| {
                    let kf = k as f64;
                    Plant::new(
                        PointMassState::new(Vec3::new(kf, -kf, 300.0 + kf), *v),
                        1.5 + 0.1 * kf,
                        Airframe::PAPER,
                        placement,
                    )
                })
                .collect();
            let inputs: Vec<PlantInputs> = (0..n)
                .map(|k| {
                    let kf = k as f64;
                    let mut u = PlantInputs::nominal(Vec3::new(150.0 - 9.0 * kf, 20.0 - 4.0 * kf, 17.0 + kf));
                    u.effectiveness = Vec3::new(0.5 + 0.04 * kf, 1.0, 0.7);
                    u.disturbance_n = Vec3::new(0.3 * kf, -1.0, 0.5);
                    u
                })
                .collect();
            let mut batch = alone.clone();
            for _ in 0..200 {
                for (p, u) in alone.iter_mut().zip(&inputs) {
                    p.step(u, 1e-3);
                }
                Plant::step_batch(&mut batch, &inputs, 1e-3);
            }
            for (k, (a, b)) in alone.iter().zip(&batch).enumerate() {
                assert_eq!(bits(a), bits(b), "{placement:?} plant {k}");
            }
        }
    }

    #[test]
    fn disturbance_acts_as_an_inertial_force() {
        let (mut plant, mut u) = trimmed(2.0, 100.0);
        u.disturbance_n = Vec3::new(0.0, 0.0, 4.0);
        plant.step(&u, 1e-3);
        // 4 N up on 2 kg for 1 ms.
        assert!((plant.state.vel_neu_mps.z - 2e-3).abs() < 1e-7);
    }
}
