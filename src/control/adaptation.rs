//! Engineering additions to the paper's adaptive laws (erratum E10, Remark 4, erratum E8),
//! each switchable: m̂ projection, freezing while saturated, sign smoothing, and leakage or a
//! dead zone against the drift of θ̂ and D̂ under noise.

use super::Vec3;

/// Options for the adaptive laws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptationOptions {
    /// Project m̂ onto [lo, hi] kg (E10). `None` lets m̂ run free, as printed.
    pub mass_bounds_kg: Option<(f64, f64)>,
    /// Hold every adaptive estimate while f_i is saturated (E10).
    pub freeze_while_saturated: bool,
    /// σ-modification: θ̂̇ and D̂̇ get −σ·(x̂ − x̂(0)). 0 is off.
    pub leakage_sigma: f64,
    /// No θ̂/D̂ growth while ‖z2‖∞ is below this, m/s. 0 is off.
    pub dead_zone_mps: f64,
}

impl Default for AdaptationOptions {
    fn default() -> Self {
        Self {
            mass_bounds_kg: Some((0.5, 5.0)),
            freeze_while_saturated: true,
            leakage_sigma: 0.0,
            dead_zone_mps: 0.0,
        }
    }
}

impl AdaptationOptions {
    /// One explicit-Euler step of m̂ with the optional projection.
    #[inline]
    pub fn integrate_mass(&self, m_hat_kg: f64, rate: f64, dt_s: f64) -> f64 {
        let next = m_hat_kg + rate * dt_s;
        match self.mass_bounds_kg {
            Some((lo, hi)) => next.clamp(lo, hi),
            None => next,
        }
    }
}

/// The switching function in Eq. (28)–(29), or a continuous replacement (Remark 4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SignSmoothing {
    /// sgn(z), as printed: chatters like bang-bang at high gains.
    Sgn,
    /// tanh(z/ε_t).
    Tanh { width_mps: f64 },
    /// sat(z/ε_t), i.e. clamp(z/ε_t, −1, 1).
    Sat { width_mps: f64 },
}

impl SignSmoothing {
    #[inline]
    pub fn apply(&self, z: &Vec3) -> Vec3 {
        match *self {
            SignSmoothing::Sgn => z.map(|x| {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }),
            SignSmoothing::Tanh { width_mps } => z.map(|x| fast_tanh(x / width_mps)),
            SignSmoothing::Sat { width_mps } => z.map(|x| (x / width_mps).clamp(-1.0, 1.0)),
        }
    }
}

/// tanh(x) as 1 − 2/(e^{2x} + 1): one `exp` instead of libm's `tanh`, which costs three
/// times as much here. Exact at the limits (e^{2x} = ∞ gives 1, 0 gives −1); the absolute
/// error stays within a few ulps of 1.
#[inline]
pub fn fast_tanh(x: f64) -> f64 {
    1.0 - 2.0 / ((2.0 * x).exp() + 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_matches_libm() {
        for k in -4000..=4000 {
            let x = k as f64 * 0.01;
            assert!((fast_tanh(x) - x.tanh()).abs() < 1e-15, "x = {x}");
        }
        assert_eq!(fast_tanh(1e6), 1.0);
        assert_eq!(fast_tanh(-1e6), -1.0);
        assert_eq!(fast_tanh(0.0), 0.0);
        assert!(fast_tanh(f64::NAN).is_nan());
    }

    #[test]
    fn smoothing_approaches_sgn_and_stays_in_unit_box() {
        let z = Vec3::new(0.3, -0.02, 0.0);
        assert_eq!(SignSmoothing::Sgn.apply(&z), Vec3::new(1.0, -1.0, 0.0));
        let t = SignSmoothing::Tanh { width_mps: 0.05 }.apply(&z);
        assert!(t.x > 0.99 && t.y < 0.0 && t.y > -1.0 && t.z == 0.0);
        let s = SignSmoothing::Sat { width_mps: 0.05 }.apply(&z);
        assert!((s - Vec3::new(1.0, -0.4, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn projection_keeps_mass_in_bounds() {
        let o = AdaptationOptions::default();
        assert_eq!(o.integrate_mass(0.6, -1000.0, 1e-3), 0.5);
        assert_eq!(o.integrate_mass(4.9, 1000.0, 1e-3), 5.0);
        let free = AdaptationOptions {
            mass_bounds_kg: None,
            ..o
        };
        assert!(free.integrate_mass(0.6, -1000.0, 1e-3) < 0.0);
    }
}
