//! Profiles sampled at a fixed rate and interpolated, exactly across discontinuities.
//!
//! Faults, disturbances and gusts vary over seconds, while the plant steps at up to a kHz;
//! evaluating expressions at every plant step would cost more than the physics. A
//! [`ProfileSampler`] evaluates at t_k = k/R and interpolates linearly in between, which is
//! second-order accurate: the error is at most h²/8·max|f''| (h = 1/R; for the paper's
//! profiles at R = 100 Hz, below 10⁻⁵). Interpolating across a jump would smear it, so when
//! any discontinuous operation (an `if` branch, a comparison, `step`, `floor`, `%`…) has a
//! different outcome at t_k and t_{k+1}, that interval is evaluated exactly at every
//! query. A feature that starts and ends within one interval (a pulse shorter than h) is
//! not seen; raise the rate for such profiles. `rate_hz = None` evaluates exactly
//! everywhere.

use super::{FleetProfile, LanePool};
use crate::aircraft::Vec3;

/// One fleet profile's sampling state for one range of vehicles.
#[derive(Debug, Clone, Default)]
pub struct ProfileSampler {
    /// Index k of the left sample, once started.
    k: Option<i64>,
    left: Vec<Vec3>,
    right: Vec<Vec3>,
    key_left: u64,
    key_right: u64,
    scratch: Vec<f64>,
}

/// The samples either side of a query and its weight: the value is `left + (right − left)·w`
/// per vehicle and component.
#[derive(Debug, Clone, Copy)]
pub struct Interval<'a> {
    /// Index k of the left sample, at t_k = k/R: the same k always has the same samples.
    pub k: i64,
    pub left: &'a [Vec3],
    pub right: &'a [Vec3],
    pub w: f64,
}

impl ProfileSampler {
    /// The profile's values at `t_s` for vehicles `lanes_i` into `out`. Queries need not
    /// be monotone, but monotone ones reuse the previous sample.
    #[allow(clippy::too_many_arguments)]
    pub fn values(
        &mut self,
        profile: &FleetProfile,
        rate_hz: Option<f64>,
        t_s: f64,
        lanes_i: &[f64],
        out: &mut [Vec3],
        pool: &mut LanePool,
    ) {
        match self.interval(profile, rate_hz, t_s, lanes_i, pool) {
            Some(Interval { left, right, w, .. }) => {
                for ((o, a), b) in out.iter_mut().zip(left).zip(right) {
                    *o = a + (b - a) * w;
                }
            }
            None => {
                profile.eval_into(t_s, lanes_i, out, &mut self.scratch, pool);
            }
        }
    }

    /// The samples around `t_s` for vehicles `lanes_i`, taking new ones as needed (what
    /// [`Self::values`] interpolates between), or `None` where `t_s` must be evaluated
    /// exactly: without a rate, for a constant profile, or in an interval with a jump.
    pub fn interval(
        &mut self,
        profile: &FleetProfile,
        rate_hz: Option<f64>,
        t_s: f64,
        lanes_i: &[f64],
        pool: &mut LanePool,
    ) -> Option<Interval<'_>> {
        let rate = rate_hz.filter(|_| !profile.is_constant())?;
        let h = 1.0 / rate;
        let k = (t_s * rate).floor() as i64;
        if self.k != Some(k) || self.left.len() != lanes_i.len() {
            let n = lanes_i.len();
            if self.k == Some(k - 1) && self.right.len() == n {
                std::mem::swap(&mut self.left, &mut self.right);
                self.key_left = self.key_right;
            } else {
                self.left.resize(n, Vec3::zeros());
                self.key_left =
                    profile.eval_into(k as f64 * h, lanes_i, &mut self.left, &mut self.scratch, pool);
            }
            self.right.resize(n, Vec3::zeros());
            self.key_right = profile.eval_into(
                (k + 1) as f64 * h,
                lanes_i,
                &mut self.right,
                &mut self.scratch,
                pool,
            );
            self.k = Some(k);
        }
        (self.key_left == self.key_right).then(|| Interval {
            k,
            left: &self.left,
            right: &self.right,
            w: t_s * rate - k as f64,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::profile::{presets, VectorProfile};

    fn fleet(table: &[(&'static str, [&'static str; 3], &'static str)], name: &str) -> FleetProfile {
        VectorProfile::parse(&presets::find(table, name).unwrap())
            .unwrap()
            .for_fleet()
    }

    /// Over the paper's 60 s at 1 kHz midpoints, the sampled profiles stay within 10⁻⁵ of
    /// exact evaluation, including across the faults' onsets.
    #[test]
    fn paper_profiles_sampled_at_100_hz_stay_within_1e_5() {
        let lanes = [1.0, 2.0, 3.0, 4.0];
        let mut pool = LanePool::default();
        for profile in [
            fleet(presets::EFFECTIVENESS, "paper"),
            fleet(presets::DISTURBANCE, "paper"),
        ] {
            let mut sampler = ProfileSampler::default();
            let (mut got, mut want, mut scratch) = ([Vec3::zeros(); 4], [Vec3::zeros(); 4], Vec::new());
            let mut worst: f64 = 0.0;
            for step in 0..60_000 {
                let t = (step as f64 + 0.5) * 1e-3;
                sampler.values(&profile, Some(100.0), t, &lanes, &mut got, &mut pool);
                profile.eval_into(t, &lanes, &mut want, &mut scratch, &mut pool);
                for (g, w) in got.iter().zip(&want) {
                    worst = worst.max((g - w).amax());
                }
            }
            assert!(worst < 1e-5, "worst interpolation error {worst}");
        }
    }

    #[test]
    fn jumps_are_exact_not_smeared() {
        let p = VectorProfile::parse(&[
            "if(t < 10.004, 1, 0.2)".into(),
            "step(t - 3.3333)".into(),
            "t".into(),
        ])
        .unwrap()
        .for_fleet();
        let mut sampler = ProfileSampler::default();
        let mut pool = LanePool::default();
        let mut out = [Vec3::zeros()];
        for (t, x, y) in [
            (10.003, 1.0, 1.0),
            (10.0045, 0.2, 1.0),
            (3.3332, 1.0, 0.0),
            (3.3334, 1.0, 1.0),
        ] {
            sampler.values(&p, Some(100.0), t, &[1.0], &mut out, &mut pool);
            assert_eq!((out[0].x, out[0].y), (x, y), "t = {t}");
            assert!((out[0].z - t).abs() < 1e-12);
        }
    }

    #[test]
    fn exact_mode_and_constants() {
        let p = fleet(presets::DISTURBANCE, "paper");
        let mut sampler = ProfileSampler::default();
        let mut pool = LanePool::default();
        let (mut a, mut b, mut scratch) = ([Vec3::zeros(); 2], [Vec3::zeros(); 2], Vec::new());
        sampler.values(&p, None, 7.77, &[1.0, 3.0], &mut a, &mut pool);
        p.eval_into(7.77, &[1.0, 3.0], &mut b, &mut scratch, &mut pool);
        assert_eq!(a, b);
        let none = fleet(presets::EFFECTIVENESS, "none");
        sampler.values(&none, Some(100.0), 3.0, &[1.0, 3.0], &mut a, &mut pool);
        assert_eq!(a, [Vec3::new(1.0, 1.0, 1.0); 2]);
    }
}
