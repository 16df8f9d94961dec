//! Aerodynamics of the point-mass model: the parabolic drag polar (erratum E6) and the drag
//! force α_i of Eq. (4).

use super::{Vec3, WindAxes};
use serde::{Deserialize, Serialize};

/// Airframe aerodynamic constants. The defaults are the paper's Section IV values.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Airframe {
    /// Air density ρ, kg/m³.
    pub rho_kgpm3: f64,
    /// Wing area S, m².
    pub wing_area_m2: f64,
    /// Zero-lift drag coefficient C_D0.
    pub cd0: f64,
    /// Induced drag coefficient k_d.
    pub k_d: f64,
    /// Load-factor effectiveness k_n.
    pub k_n: f64,
    /// Airspeed floor used in the polar, m/s; keeps the induced term finite near V_a = 0.
    pub min_airspeed_mps: f64,
}

impl Default for Airframe {
    fn default() -> Self {
        Self::PAPER
    }
}

impl Airframe {
    /// The paper's airframe (Section IV): ρ = 1.225, S = 1.37 m², C_D0 = 0.02, k_d = 0.1, k_n = 1.
    pub const PAPER: Airframe = Airframe {
        rho_kgpm3: 1.225,
        wing_area_m2: 1.37,
        cd0: 0.02,
        k_d: 0.1,
        k_n: 1.0,
        min_airspeed_mps: 1.0,
    };

    /// Drag polar (erratum E6 form of the paper's Section IV formula):
    /// D = ½ρV_a²S·C_D0 + 2·k_d·k_n²·L²/(ρV_a²S), with V_a clamped to at least
    /// `min_airspeed_mps`.
    #[inline]
    pub fn drag_n(&self, airspeed_mps: f64, lift_n: f64) -> f64 {
        let va = airspeed_mps.max(self.min_airspeed_mps);
        let q_s = self.rho_kgpm3 * va * va * self.wing_area_m2; // 2·q̄·S
        0.5 * q_s * self.cd0 + 2.0 * self.k_d * self.k_n * self.k_n * lift_n * lift_n / q_s
    }

    /// α_i of Eq. (4): the drag force −D·e_v in the inertial frame. The magnitude uses the
    /// airspeed |v − V_w|; the direction is the ground-velocity axis e_v, as printed.
    #[inline]
    pub fn drag_accel_force(
        &self,
        vel_neu_mps: &Vec3,
        wind_neu_mps: &Vec3,
        axes: &WindAxes,
        lift_n: f64,
    ) -> Vec3 {
        let airspeed = (vel_neu_mps - wind_neu_mps).norm();
        -self.drag_n(airspeed, lift_n) * axes.e_v()
    }

    /// The polar with its constants folded, for hot loops (see [`DragPolar`]).
    pub fn polar(&self) -> DragPolar {
        let rho_s = self.rho_kgpm3 * self.wing_area_m2;
        DragPolar {
            parasitic: 0.5 * rho_s * self.cd0,
            induced: 2.0 * self.k_d * self.k_n * self.k_n / rho_s,
            min_airspeed_mps: self.min_airspeed_mps,
            inv_min_airspeed: 1.0 / self.min_airspeed_mps,
        }
    }
}

/// [`Airframe::drag_n`] with its constants folded: D = c_p·V_a² + c_i·L²/V_a², taking V_a
/// and 1/V_a so that the plant, which already has 1/V from the wind axes, divides nothing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DragPolar {
    /// ½ρS·C_D0.
    pub(crate) parasitic: f64,
    /// 2·k_d·k_n²/(ρS).
    pub(crate) induced: f64,
    pub(crate) min_airspeed_mps: f64,
    pub(crate) inv_min_airspeed: f64,
}

impl DragPolar {
    #[inline]
    pub fn drag_n(&self, airspeed_mps: f64, inv_airspeed: f64, lift_n: f64) -> f64 {
        let va = airspeed_mps.max(self.min_airspeed_mps);
        let inv_va = inv_airspeed.min(self.inv_min_airspeed);
        self.parasitic * va * va + self.induced * lift_n * lift_n * inv_va * inv_va
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aircraft::GRAVITY_MPS2;

    #[test]
    fn drag_at_100_mps_level_flight_is_about_168_n() {
        for mass in [1.5, 1.6, 1.8, 2.0] {
            let d = Airframe::PAPER.drag_n(100.0, mass * GRAVITY_MPS2);
            assert!((d - 168.0).abs() < 0.5, "mass {mass}: drag {d}");
        }
        // The parasitic term alone: ½·1.225·100²·1.37·0.02.
        let parasitic = 0.5 * 1.225 * 1.0e4 * 1.37 * 0.02;
        assert!((Airframe::PAPER.drag_n(100.0, 0.0) - parasitic).abs() < 1e-9);
    }

    #[test]
    fn induced_drag_grows_with_lift_squared_and_falls_with_speed() {
        let a = Airframe::PAPER;
        let induced = |v: f64, l: f64| a.drag_n(v, l) - a.drag_n(v, 0.0);
        assert!((induced(50.0, 40.0) / induced(50.0, 20.0) - 4.0).abs() < 1e-9);
        assert!((induced(25.0, 20.0) / induced(50.0, 20.0) - 4.0).abs() < 1e-9);
        assert!(a.drag_n(0.0, 100.0).is_finite());
        for (v, l) in [
            (0.0, 100.0),
            (0.3, 5.0),
            (1.0, 20.0),
            (37.0, 19.6),
            (100.0, 300.0),
        ] {
            let d = a.polar().drag_n(v, 1.0 / v, l);
            assert!((d - a.drag_n(v, l)).abs() <= 1e-12 * d, "v = {v}");
        }
    }
}
