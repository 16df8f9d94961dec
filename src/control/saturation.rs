//! Input saturation, Eq. (8)–(9): F = sat(f), per component.
//!
//! Eq. (9) is the symmetric bound |F_j| ≤ y0. A fixed-wing cannot reverse its thrust, so a
//! box [lo_j, hi_j] is allowed too (for example T ∈ [0, T_max]); the symmetric box is the
//! paper's.

use super::Vec3;

/// Per-component force bounds in wind axes, N.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceBounds {
    pub lo_n: Vec3,
    pub hi_n: Vec3,
}

impl ForceBounds {
    /// Eq. (9): |F_j| ≤ y0 for every component.
    pub fn symmetric(y0_n: f64) -> Self {
        Self {
            lo_n: Vec3::repeat(-y0_n),
            hi_n: Vec3::repeat(y0_n),
        }
    }

    /// The largest magnitude any component may take.
    pub fn max_abs_n(&self) -> Vec3 {
        self.lo_n.abs().sup(&self.hi_n.abs())
    }

    /// Whether `f` is finite and inside the bounds (what an applied force must be).
    #[inline]
    pub fn contains(&self, f: &Vec3) -> bool {
        (0..3).all(|j| f[j].is_finite() && f[j] >= self.lo_n[j] && f[j] <= self.hi_n[j])
    }

    /// Eq. (8)–(9): clamps each component into its bound. Returns F and whether any
    /// component was clipped. A non-finite component becomes 0 and counts as clipped, so
    /// F is always finite and inside the bounds.
    ///
    /// Written as selects (no `clamp`, whose panic path is a call), so that a loop of
    /// controller steps over vehicles vectorizes.
    #[inline(always)]
    pub fn saturate(&self, f: &Vec3) -> (Vec3, bool) {
        let mut out = Vec3::zeros();
        let mut clipped = false;
        for j in 0..3 {
            let (lo, hi) = (self.lo_n[j], self.hi_n[j]);
            let x = f[j];
            // Zero pulled into the box: what a NaN component becomes.
            let zero = if 0.0 > hi {
                hi
            } else if 0.0 < lo {
                lo
            } else {
                0.0
            };
            let nan = x.is_nan();
            out[j] = if nan {
                zero
            } else if x > hi {
                hi
            } else if x < lo {
                lo
            } else {
                x
            };
            clipped |= nan | (x > hi) | (x < lo);
        }
        (out, clipped)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #[test]
        fn eq9_never_exceeds_the_bound(y0 in 1.0..1000.0f64, x in prop::num::f64::ANY, y in prop::num::f64::ANY, z in prop::num::f64::ANY) {
            let b = ForceBounds::symmetric(y0);
            let (out, clipped) = b.saturate(&Vec3::new(x, y, z));
            for j in 0..3 {
                prop_assert!(out[j].is_finite() && out[j].abs() <= y0);
            }
            // Eq. (9) literally, where defined: sgn(y)·min(y0, |y|).
            for (j, v) in [x, y, z].into_iter().enumerate() {
                if v.is_finite() {
                    prop_assert_eq!(out[j], v.signum() * y0.min(v.abs()));
                }
            }
            prop_assert_eq!(clipped, [x, y, z].iter().any(|v| v.is_nan() || v.abs() > y0));
        }
    }

    #[test]
    fn asymmetric_box_keeps_thrust_non_negative() {
        let b = ForceBounds {
            lo_n: Vec3::new(0.0, -30.0, -30.0),
            hi_n: Vec3::new(30.0, 30.0, 30.0),
        };
        assert_eq!(
            b.saturate(&Vec3::new(-5.0, 40.0, 1.0)),
            (Vec3::new(0.0, 30.0, 1.0), true)
        );
        assert_eq!(b.max_abs_n(), Vec3::new(30.0, 30.0, 30.0));
    }
}
