//! The point-mass translational dynamics, Eq. (1)–(3): ṗ = v, m·v̇ = α + m·ε + βF.

use super::{Airframe, Vec3, WindAxes};

/// Gravitational acceleration g, m/s² (erratum E7: the unit is m/s², not kg/m²).
pub const GRAVITY_MPS2: f64 = 9.81;

/// ε of Eq. (5) in the NEU frame. **Erratum E1:** the printed [0, 0, +g] is wrong;
/// differentiating Eq. (1) with Eq. (2) gives ε = [0, 0, −g].
pub const GRAVITY_NEU: Vec3 = Vec3::new(0.0, 0.0, -GRAVITY_MPS2);

/// Translational state of one vehicle, NEU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PointMassState {
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
}

impl PointMassState {
    pub fn new(pos_neu_m: Vec3, vel_neu_mps: Vec3) -> Self {
        Self {
            pos_neu_m,
            vel_neu_mps,
        }
    }

    pub fn is_finite(&self) -> bool {
        self.pos_neu_m.iter().all(|x| x.is_finite()) && self.vel_neu_mps.iter().all(|x| x.is_finite())
    }
}

/// v̇ of Eq. (3): (α + f_inertial)/m + ε, where `drag_force_n` is α (Eq. 4) and
/// `applied_force_n` is every other inertial force (βF after faults, plus d_i).
#[inline]
pub fn acceleration_neu(mass_kg: f64, drag_force_n: &Vec3, applied_force_n: &Vec3) -> Vec3 {
    (drag_force_n + applied_force_n) / mass_kg + GRAVITY_NEU
}

/// Eq. (3) read backwards: the force F = [T, L sin φ, L cos φ] (wind axes `axes`, β of
/// Eq. 6) that a vehicle of `mass_kg` made to accelerate at `accel_neu_mps2`, with its
/// drag (Eq. 4 at `airspeed_mps` and the lift found, |(F_y, F_z)|) put back into T:
/// βᵀ·m(v̇ − ε) + [D, 0, 0]. What `skein calibrate` fits and the online trim measures.
pub fn force_from_acceleration(
    mass_kg: f64,
    accel_neu_mps2: &Vec3,
    axes: &WindAxes,
    airspeed_mps: f64,
    airframe: &Airframe,
) -> Vec3 {
    let mut f = axes.to_wind(&((accel_neu_mps2 - GRAVITY_NEU) * mass_kg));
    f.x += airframe.drag_n(airspeed_mps, f.y.hypot(f.z));
    f
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aircraft::WindAxes;

    /// A round trip: the force Eq. (3) turns into an acceleration comes back.
    #[test]
    fn force_from_acceleration_inverts_eq3() {
        let a = Airframe::PAPER;
        let vel = Vec3::new(3.0, 40.0, -2.0);
        let axes = WindAxes::from_velocity(&vel, &WindAxes::default());
        let force = Vec3::new(12.0, -30.0, 20.0);
        let drag = a.drag_n(vel.norm(), force.y.hypot(force.z));
        let accel = acceleration_neu(1.8, &(-drag * axes.e_v()), &axes.to_inertial(&force));
        let back = force_from_acceleration(1.8, &accel, &axes, vel.norm(), &a);
        assert!((back - force).norm() < 1e-9, "{back:?}");
    }

    /// The printed kinematics and dynamics, Eq. (1)–(2), as (V̇, χ̇, γ̇) for a force in wind
    /// axes. Used by tests to check Eq. (3) against the paper's scalar form.
    fn eq2_rates(
        speed_mps: f64,
        gamma_rad: f64,
        mass_kg: f64,
        thrust_n: f64,
        drag_n: f64,
        lift_n: f64,
        bank_rad: f64,
    ) -> (f64, f64, f64) {
        let v_dot = (thrust_n - drag_n) / mass_kg - GRAVITY_MPS2 * gamma_rad.sin();
        let chi_dot = lift_n * bank_rad.sin() / (mass_kg * speed_mps * gamma_rad.cos());
        let gamma_dot =
            (lift_n * bank_rad.cos() - mass_kg * GRAVITY_MPS2 * gamma_rad.cos()) / (mass_kg * speed_mps);
        (v_dot, chi_dot, gamma_dot)
    }

    /// Velocity from (V, χ, γ), Eq. (1).
    fn eq1_velocity(speed_mps: f64, chi_rad: f64, gamma_rad: f64) -> Vec3 {
        Vec3::new(
            speed_mps * chi_rad.cos() * gamma_rad.cos(),
            speed_mps * chi_rad.sin() * gamma_rad.cos(),
            speed_mps * gamma_rad.sin(),
        )
    }

    /// Convenience: the full v̇ of Eq. (3) for a wind-axes force `force_wind_n`, with drag D.
    fn eq3_acceleration(mass_kg: f64, vel_neu_mps: &Vec3, force_wind_n: &Vec3, drag_n: f64) -> Vec3 {
        let axes = WindAxes::from_velocity(vel_neu_mps, &WindAxes::default());
        acceleration_neu(mass_kg, &(-drag_n * axes.e_v()), &axes.to_inertial(force_wind_n))
    }

    /// Differentiating Eq. (1) with the rates of Eq. (2) must equal Eq. (3) — which holds only
    /// with ε = [0, 0, −g] (erratum E1).
    #[test]
    fn eq3_equals_derivative_of_eq1_with_eq2() {
        let cases = [
            (80.0, 0.4, 0.1, 1.8, 200.0, 150.0, 30.0, 0.5),
            (30.0, -2.0, -0.3, 1.5, 10.0, 3.0, 20.0, -0.8),
            (120.0, 3.0, 0.6, 2.0, 0.0, 250.0, 5.0, 1.2),
        ];
        for (v, chi, gamma, m, t, d, l, phi) in cases {
            let (v_dot, chi_dot, gamma_dot) = eq2_rates(v, gamma, m, t, d, l, phi);
            // d/dt of Eq. (1) by the chain rule, evaluated analytically.
            let (cc, sc, cg, sg) = (f64::cos(chi), f64::sin(chi), f64::cos(gamma), f64::sin(gamma));
            let expected = Vec3::new(
                v_dot * cc * cg - v * sc * cg * chi_dot - v * cc * sg * gamma_dot,
                v_dot * sc * cg + v * cc * cg * chi_dot - v * sc * sg * gamma_dot,
                v_dot * sg + v * cg * gamma_dot,
            );
            let vel = eq1_velocity(v, chi, gamma);
            let f = Vec3::new(t, l * phi.sin(), l * phi.cos());
            let got = eq3_acceleration(m, &vel, &f, d);
            assert!(
                (got - expected).norm() < 1e-9,
                "got {got:?}, expected {expected:?}"
            );
        }
    }
}
