//! The wind-axes rotation β of Eq. (6) and its inverse βᵀ of Eq. (7).
//!
//! β has columns [e_v, e_l, e_v × e_l]: the unit velocity, the horizontal unit vector to the
//! right of it, and the "up" vector normal to both. A force F = [T, L sin φ, L cos φ] in wind
//! axes becomes βF in the inertial frame. β is a rotation, so β⁻¹ = βᵀ (the paper's Eq. 7
//! is exactly βᵀ).
//!
//! **Low-speed rule.** β is undefined at V = 0, and below a small speed it flips between
//! samples (the paper's own start passes UAV1 through 0.1–0.6 m/s). Below
//! [`WIND_AXES_MIN_SPEED_MPS`] we keep the last valid axes, as a real airframe keeps its
//! attitude. When the horizontal speed alone vanishes (vertical flight) we keep the last
//! heading χ and still take γ from the velocity.

use super::Vec3;

/// Below this ground speed the wind axes are held at their last valid value.
pub const WIND_AXES_MIN_SPEED_MPS: f64 = 0.5;

/// Horizontal speeds below this keep the previous heading χ.
pub(crate) const MIN_HORIZONTAL_SPEED_MPS: f64 = 1e-6;

/// β (Eq. 6), stored as cos/sin of χ and γ so that building it needs no trigonometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindAxes {
    cos_chi: f64,
    sin_chi: f64,
    cos_gamma: f64,
    sin_gamma: f64,
}

impl Default for WindAxes {
    /// Level flight heading north: β = I.
    fn default() -> Self {
        Self::from_angles(0.0, 0.0)
    }
}

impl WindAxes {
    /// β for heading `chi_rad` and flight-path angle `gamma_rad`.
    pub fn from_angles(chi_rad: f64, gamma_rad: f64) -> Self {
        Self {
            cos_chi: chi_rad.cos(),
            sin_chi: chi_rad.sin(),
            cos_gamma: gamma_rad.cos(),
            sin_gamma: gamma_rad.sin(),
        }
    }

    /// β from the NEU velocity, applying the low-speed rule against `previous`.
    #[inline]
    pub fn from_velocity(vel_neu_mps: &Vec3, previous: &WindAxes) -> Self {
        Self::from_velocity_with_speed(vel_neu_mps, previous).0
    }

    /// β and the speed |v| with its reciprocal (1/|v| is +∞ at rest). Below the minimum
    /// speed the previous axes are returned, but the speed is still the true one.
    #[inline]
    pub fn from_velocity_with_speed(vel_neu_mps: &Vec3, previous: &WindAxes) -> (Self, f64, f64) {
        let horizontal_sq = vel_neu_mps.x * vel_neu_mps.x + vel_neu_mps.y * vel_neu_mps.y;
        let speed_sq = horizontal_sq + vel_neu_mps.z * vel_neu_mps.z;
        let speed = speed_sq.sqrt();
        let horizontal = horizontal_sq.sqrt();
        let fast_enough = speed_sq >= WIND_AXES_MIN_SPEED_MPS * WIND_AXES_MIN_SPEED_MPS;
        let level = horizontal > MIN_HORIZONTAL_SPEED_MPS;
        // One division for every case: 1/(V·V_h) when both reciprocals are needed, else
        // 1/V exactly (V·1 = V). Vector lanes compute every case, so a second division
        // for 1/V would cost them one more in each of the plant's five axis updates.
        let inv = 1.0 / (speed * if fast_enough && level { horizontal } else { 1.0 });
        if !fast_enough {
            // Also catches NaN: a non-finite velocity never produces a non-finite β.
            return (*previous, speed, inv);
        }
        let (cos_chi, sin_chi, inv_speed) = if level {
            let inv_h = speed * inv;
            (vel_neu_mps.x * inv_h, vel_neu_mps.y * inv_h, horizontal * inv)
        } else {
            (previous.cos_chi, previous.sin_chi, inv)
        };
        let axes = Self {
            cos_chi,
            sin_chi,
            cos_gamma: horizontal * inv_speed,
            sin_gamma: vel_neu_mps.z * inv_speed,
        };
        (axes, speed, inv_speed)
    }

    /// (cos χ, sin χ, cos γ, sin γ), for the lane kernels (plant and controller).
    #[inline]
    pub fn parts(&self) -> [f64; 4] {
        [self.cos_chi, self.sin_chi, self.cos_gamma, self.sin_gamma]
    }

    /// The inverse of [`Self::parts`].
    #[inline]
    pub fn from_parts([cos_chi, sin_chi, cos_gamma, sin_gamma]: [f64; 4]) -> Self {
        Self {
            cos_chi,
            sin_chi,
            cos_gamma,
            sin_gamma,
        }
    }

    /// Heading χ from north towards east, radians.
    pub fn chi_rad(&self) -> f64 {
        self.sin_chi.atan2(self.cos_chi)
    }

    /// Flight-path angle γ, radians, positive climbing.
    pub fn gamma_rad(&self) -> f64 {
        self.sin_gamma.atan2(self.cos_gamma)
    }

    /// (cos χ/2, sin χ/2) and (cos γ/2, sin γ/2): the half angles a quaternion of the
    /// wind axes needs, from the stored cosines and sines without trigonometry.
    #[inline]
    pub fn half_angles(&self) -> ((f64, f64), (f64, f64)) {
        (
            half_angle(self.cos_chi, self.sin_chi),
            half_angle(self.cos_gamma, self.sin_gamma),
        )
    }

    /// e_v, the unit vector along the velocity (β's first column).
    #[inline]
    pub fn e_v(&self) -> Vec3 {
        Vec3::new(
            self.cos_chi * self.cos_gamma,
            self.sin_chi * self.cos_gamma,
            self.sin_gamma,
        )
    }

    /// βF: wind axes to inertial (Eq. 6).
    #[inline]
    pub fn to_inertial(&self, wind: &Vec3) -> Vec3 {
        let (cc, sc, cg, sg) = (self.cos_chi, self.sin_chi, self.cos_gamma, self.sin_gamma);
        Vec3::new(
            cc * cg * wind.x - sc * wind.y - sg * cc * wind.z,
            sc * cg * wind.x + cc * wind.y - sc * sg * wind.z,
            sg * wind.x + cg * wind.z,
        )
    }

    /// βᵀv: inertial to wind axes (Eq. 7).
    #[inline]
    pub fn to_wind(&self, inertial: &Vec3) -> Vec3 {
        let (cc, sc, cg, sg) = (self.cos_chi, self.sin_chi, self.cos_gamma, self.sin_gamma);
        Vec3::new(
            cc * cg * inertial.x + sc * cg * inertial.y + sg * inertial.z,
            -sc * inertial.x + cc * inertial.y,
            -sg * cc * inertial.x - sc * sg * inertial.y + cg * inertial.z,
        )
    }

    /// β as a matrix, for tests and diagnostics.
    pub fn matrix(&self) -> nalgebra::Matrix3<f64> {
        let (cc, sc, cg, sg) = (self.cos_chi, self.sin_chi, self.cos_gamma, self.sin_gamma);
        nalgebra::Matrix3::new(cc * cg, -sc, -sg * cc, sc * cg, cc, -sc * sg, sg, 0.0, cg)
    }
}

/// (cos θ/2, sin θ/2) for θ = atan2(sin, cos) ∈ (−π, π]. Each branch takes the square root
/// of the larger of (1 ± cos θ)/2, which is at least ½, so neither cancels nor divides by
/// a small number.
#[inline]
fn half_angle(cos: f64, sin: f64) -> (f64, f64) {
    if cos >= 0.0 {
        let c = (0.5 * (1.0 + cos)).sqrt();
        (c, sin / (2.0 * c))
    } else {
        let s = (0.5 * (1.0 - cos)).sqrt().copysign(sin);
        (sin / (2.0 * s), s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn eq6_beta_is_a_rotation(vx in -200.0..200.0f64, vy in -200.0..200.0f64, vz in -200.0..200.0f64) {
            let v = Vec3::new(vx, vy, vz);
            prop_assume!(v.norm() > 1.0);
            let b = WindAxes::from_velocity(&v, &WindAxes::default());
            let m = b.matrix();
            let err = (m.transpose() * m - nalgebra::Matrix3::identity()).abs().max();
            prop_assert!(err < 1e-12, "βᵀβ − I = {err}");
            prop_assert!((m.determinant() - 1.0).abs() < 1e-12);
            // e_v is the velocity direction.
            prop_assert!((b.e_v() - v / v.norm()).norm() < 1e-12);
        }

        #[test]
        fn eq7_inverse_round_trips(vx in -200.0..200.0f64, vy in -200.0..200.0f64, vz in -200.0..200.0f64,
                                   fx in -300.0..300.0f64, fy in -300.0..300.0f64, fz in -300.0..300.0f64) {
            let v = Vec3::new(vx, vy, vz);
            prop_assume!(v.norm() > 1.0);
            let b = WindAxes::from_velocity(&v, &WindAxes::default());
            let f = Vec3::new(fx, fy, fz);
            prop_assert!((b.to_wind(&b.to_inertial(&f)) - f).norm() < 1e-9);
            prop_assert!((b.matrix() * f - b.to_inertial(&f)).norm() < 1e-9);
            prop_assert!((b.matrix().transpose() * f - b.to_wind(&f)).norm() < 1e-9);
        }
    }

    #[test]
    fn eq6_matches_printed_trigonometric_form() {
        let (chi, gamma) = (0.7_f64, -0.3_f64);
        let b = WindAxes::from_angles(chi, gamma).matrix();
        let (cc, sc, cg, sg) = (chi.cos(), chi.sin(), gamma.cos(), gamma.sin());
        let printed = nalgebra::Matrix3::new(cc * cg, -sc, -sg * cc, sc * cg, cc, -sc * sg, sg, 0.0, cg);
        assert!((b - printed).abs().max() < 1e-15);
        let v = Vec3::new(cc * cg, sc * cg, sg) * 50.0;
        let from_v = WindAxes::from_velocity(&v, &WindAxes::default());
        assert!((from_v.chi_rad() - chi).abs() < 1e-12);
        assert!((from_v.gamma_rad() - gamma).abs() < 1e-12);
    }

    #[test]
    fn half_angles_match_trigonometry_all_round() {
        for k in -180..=180 {
            let chi = f64::from(k) * std::f64::consts::PI / 180.0;
            let gamma = (f64::from(k) * 0.5 * std::f64::consts::PI / 180.0).clamp(-1.5, 1.5);
            let ((cc, sc), (cg, sg)) = WindAxes::from_angles(chi, gamma).half_angles();
            // χ = ±180° are one heading; either half-angle pair is the same rotation.
            let chi = WindAxes::from_angles(chi, gamma).chi_rad();
            assert!((cc - (0.5 * chi).cos()).abs() < 1e-15, "cos χ/2 at {k}°");
            assert!((sc - (0.5 * chi).sin()).abs() < 1e-15, "sin χ/2 at {k}°");
            assert!((cg - (0.5 * gamma).cos()).abs() < 1e-15);
            assert!((sg - (0.5 * gamma).sin()).abs() < 1e-15);
        }
    }

    #[test]
    fn positive_side_force_points_right_of_track() {
        // Heading north, a positive F2 (L sin φ, right bank) pushes east.
        let b = WindAxes::from_velocity(&Vec3::new(100.0, 0.0, 0.0), &WindAxes::default());
        let f = b.to_inertial(&Vec3::new(0.0, 10.0, 0.0));
        assert!((f - Vec3::new(0.0, 10.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn low_speed_keeps_previous_axes() {
        let prev = WindAxes::from_angles(1.0, 0.2);
        for v in [
            Vec3::zeros(),
            Vec3::new(0.3, -0.2, 0.1),
            Vec3::new(f64::NAN, 0.0, 0.0),
        ] {
            assert_eq!(WindAxes::from_velocity(&v, &prev), prev);
        }
        // Vertical flight keeps the heading, takes γ = 90°.
        let up = WindAxes::from_velocity(&Vec3::new(0.0, 0.0, 10.0), &prev);
        assert!((up.chi_rad() - 1.0).abs() < 1e-12);
        assert!((up.gamma_rad() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
