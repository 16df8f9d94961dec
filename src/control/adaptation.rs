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
    /// Controller (20): keep m̂ held after a saturation until the auxiliary system has let
    /// it go, three of ξ's time constants m̂/k2 (5 % of ξ left). Once ΔF is 0, Eq. (18)
    /// gives m̂ξ̇ = −k2ξ, so the regressor Y − ξ̇ of m̂'s update is mostly k2ξ/m̂, the
    /// saturation's residue rather than a mass error: after a long saturation at the bank
    /// limit it drove m̂ to its bound within a second. Off: the freeze ends with the
    /// saturation, as before.
    pub hold_while_xi_decays: bool,
    /// Count what the mapping clips (bank, lift, pitch, throttle) as saturation: the law
    /// is given the force the setpoint really makes ([`super::envelope`]) wherever a
    /// mapping follows it. Off: the force bound of Eq. (8) only. Off by default because on
    /// real PX4 SIH it flew worse (formation error 17.7 and 6.7 m after 90 s, against 3.0
    /// and 3.8 m off): ξ then carries the whole deficit, and the formation overshoots.
    pub see_delivered_force: bool,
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
            hold_while_xi_decays: false,
            see_delivered_force: false,
            leakage_sigma: 0.0,
            dead_zone_mps: 0.0,
        }
    }
}

impl AdaptationOptions {
    /// One explicit-Euler step of m̂ with the optional projection.
    #[inline(always)]
    pub fn integrate_mass(&self, m_hat_kg: f64, rate: f64, dt_s: f64) -> f64 {
        let next = m_hat_kg + rate * dt_s;
        match self.mass_bounds_kg {
            // Selects, not `clamp` (a panic path is a call the lanes cannot vectorize).
            Some((lo, hi)) => {
                if next < lo {
                    lo
                } else if next > hi {
                    hi
                } else {
                    next
                }
            }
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
    /// Component-wise, as selects and arithmetic only (the controller lanes vectorize it).
    #[inline(always)]
    pub fn apply(&self, z: &Vec3) -> Vec3 {
        let each = |x: f64| match *self {
            SignSmoothing::Sgn => {
                if x > 0.0 {
                    1.0
                } else if x < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            SignSmoothing::Tanh { width_mps } => fast_tanh(x / width_mps),
            // Constant bounds: `clamp`'s bound check folds away, and NaN stays NaN.
            SignSmoothing::Sat { width_mps } => (x / width_mps).clamp(-1.0, 1.0),
        };
        Vec3::new(each(z.x), each(z.y), each(z.z))
    }
}

/// A switching function fixed at compile time: [`SignSmoothing`] itself (the variant
/// chosen at run time), or one variant alone, for loops that must not branch on it.
pub trait Smoothing: Copy {
    fn apply(self, z: &Vec3) -> Vec3;
}

impl Smoothing for SignSmoothing {
    #[inline(always)]
    fn apply(self, z: &Vec3) -> Vec3 {
        SignSmoothing::apply(&self, z)
    }
}

/// [`SignSmoothing::Sgn`] as a type.
#[derive(Debug, Clone, Copy)]
pub struct SgnOnly;

/// [`SignSmoothing::Tanh`] as a type, with its width.
#[derive(Debug, Clone, Copy)]
pub struct TanhOnly(pub f64);

/// [`SignSmoothing::Sat`] as a type, with its width.
#[derive(Debug, Clone, Copy)]
pub struct SatOnly(pub f64);

impl Smoothing for SgnOnly {
    #[inline(always)]
    fn apply(self, z: &Vec3) -> Vec3 {
        SignSmoothing::Sgn.apply(z)
    }
}

impl Smoothing for TanhOnly {
    #[inline(always)]
    fn apply(self, z: &Vec3) -> Vec3 {
        SignSmoothing::Tanh { width_mps: self.0 }.apply(z)
    }
}

impl Smoothing for SatOnly {
    #[inline(always)]
    fn apply(self, z: &Vec3) -> Vec3 {
        SignSmoothing::Sat { width_mps: self.0 }.apply(z)
    }
}

/// tanh(x) as 1 − 2/(e^{2x} + 1): one exponential instead of libm's `tanh`, and that one
/// [`exp_bounded`], plain arithmetic, so that a loop over vehicles vectorizes. Beyond
/// |x| = 20, tanh x rounds to ±1 in f64 and so does this (the clamp keeps e^{2x} in range);
/// NaN stays NaN. The absolute error stays within a few ulps of 1.
#[inline(always)]
pub fn fast_tanh(x: f64) -> f64 {
    // NaN passes through `clamp`; its bound check folds away on constants.
    let x = x.clamp(-20.0, 20.0);
    1.0 - 2.0 / (exp_bounded(2.0 * x) + 1.0)
}

/// e^x for |x| ≤ 700 (callers clamp), within 2 ulps of libm, in arithmetic and integer
/// bit operations only: a call to libm's `exp` is opaque to the vectorizer.
///
/// x = k·ln 2 + r with k = round(x / ln 2) and |r| ≤ ln 2 / 2 (Cody–Waite, ln 2 split in
/// two so that k·ln2_hi is exact), e^r by its Taylor series to r¹³ (truncation below
/// 5·10⁻¹⁸, summed by Estrin's scheme), and 2^k written straight into the exponent bits.
#[inline(always)]
pub fn exp_bounded(x: f64) -> f64 {
    // fdlibm's split of ln 2: the high part has 32 significant bits.
    const LN2_HI: f64 = 0.693_147_180_369_123_8;
    const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
    // 1.5·2⁵²: adding it rounds to an integer held in the low mantissa bits.
    const SHIFTER: f64 = 6_755_399_441_055_744.0;
    let t = x * std::f64::consts::LOG2_E + SHIFTER;
    let k = t - SHIFTER;
    let k_bits = t.to_bits().wrapping_sub(SHIFTER.to_bits());
    let r = (x - k * LN2_HI) - k * LN2_LO;
    // 1/n! for n = 0..=13, summed by Estrin's scheme: eight operations deep instead of
    // Horner's 26, which matters where one vehicle's step waits on its exponentials.
    const C: [f64; 14] = [
        1.0,
        1.0,
        0.5,
        1.0 / 6.0,
        1.0 / 24.0,
        1.0 / 120.0,
        1.0 / 720.0,
        1.0 / 5_040.0,
        1.0 / 40_320.0,
        1.0 / 362_880.0,
        1.0 / 3_628_800.0,
        1.0 / 39_916_800.0,
        1.0 / 479_001_600.0,
        1.0 / 6_227_020_800.0,
    ];
    let (r2, pair) = (r * r, |k: usize| C[k] + C[k + 1] * r);
    let (r4, quad) = (r2 * r2, |k: usize| pair(k) + pair(k + 2) * r2);
    let r8 = r4 * r4;
    let low = quad(0) + quad(4) * r4;
    let high = quad(8) + pair(12) * r4;
    let p = low + high * r8;
    p * f64::from_bits(k_bits.wrapping_add(1023) << 52)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_bounded_is_within_two_ulps_of_libm() {
        let mut worst = 0.0f64;
        for k in -70_000..=70_000 {
            // An irrational step, so that r covers its whole range.
            let x = k as f64 * 0.010_000_000_3;
            let (ours, libm) = (exp_bounded(x), x.exp());
            let ulp = f64::from_bits(libm.to_bits() + 1) - libm;
            worst = worst.max((ours - libm).abs() / ulp);
        }
        assert!(worst <= 2.0, "{worst} ulps");
        assert_eq!(exp_bounded(0.0), 1.0);
        assert!((exp_bounded(1.0) - std::f64::consts::E).abs() <= f64::EPSILON * 2.0);
        assert!(exp_bounded(f64::NAN).is_nan());
        // e^{a+b} = e^a·e^b, away from libm.
        for (a, b) in [(0.3, 0.4), (-5.0, 2.5), (40.0, -39.0)] {
            let (lhs, rhs) = (exp_bounded(a + b), exp_bounded(a) * exp_bounded(b));
            assert!((lhs - rhs).abs() <= 4.0 * f64::EPSILON * lhs, "{a} {b}");
        }
    }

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
