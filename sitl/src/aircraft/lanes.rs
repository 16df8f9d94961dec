//! [`Plant::step`](super::Plant::step) for up to [`LANES`] plants at once, stored by
//! component (structure of arrays), so that the compiler turns each line into one vector
//! instruction across plants.
//!
//! One vehicle's RK4 is a serial chain of square roots and divisions; across vehicles the
//! same chain is independent, so one vector instruction carries four of them (AVX2) or
//! eight (AVX-512). **Eight lanes**, measured on an AVX2 machine (AMD EPYC, Zen 3), 60 000
//! steps of the bare kernel: four lanes 17 ms, eight 12.4 ms, sixteen 25.8 ms, against
//! 26 ms for four plants interleaved in scalar code. Eight are two AVX2 registers per
//! value, two independent chains for the core to overlap; sixteen were throughput-bound
//! at the same cost per plant (the 1000-vehicle ring ran alike with eight and sixteen,
//! ratio 0.99). Eight also let a group half full, the paper's four vehicles, fly in the
//! lanes (see `skein::sim`'s lane groups). On an AVX-512 machine sixteen had been 11–12 %
//! faster for the ring than eight. The kernel is compiled three times (AVX-512, AVX2, the
//! baseline) and picked at each call by run-time CPU detection (a cached flag).
//!
//! **Bit for bit the scalar step.** Every expression keeps the scalar code's operations in
//! its order (Rust never fuses a multiply and an add on its own), and the scalar branches
//! (the low-speed rule of [`WindAxes`](super::WindAxes)) become selects between values both
//! computed the same way. `plant::tests` holds the two to equality, including low-speed,
//! vertical and faulted plants. Gusts need the airspeed form of the drag and are left to
//! the scalar step.

use super::wind_axes::{MIN_HORIZONTAL_SPEED_MPS, WIND_AXES_MIN_SPEED_MPS};
use super::GRAVITY_NEU;

/// Plants per kernel call: two AVX2 registers of f64 (see the module doc).
pub const LANES: usize = 8;

/// One value per lane.
pub type Lanes = [f64; LANES];

/// The lanes' state and everything held over one step, by component.
#[derive(Debug, Clone, Copy, Default)]
pub struct Batch {
    pub pos_neu_m: [Lanes; 3],
    pub vel_neu_mps: [Lanes; 3],
    /// The wind axes as (cos χ, sin χ, cos γ, sin γ): the step's start on entry (the
    /// low-speed rule's fallback), its end on return.
    pub axes: [Lanes; 4],
    pub force_wind_n: [Lanes; 3],
    pub effectiveness: [Lanes; 3],
    pub disturbance_n: [Lanes; 3],
    pub inv_mass: Lanes,
    /// The folded drag polar (see `aero::DragPolar`).
    pub parasitic: Lanes,
    pub induced: Lanes,
    pub min_airspeed_mps: Lanes,
    pub inv_min_airspeed: Lanes,
}

/// Fills lanes `k..` with copies of lanes `0..k` (lane `l` copies lane `l mod k`), so that
/// a batch of `k` plants spends its spare lanes on their steps again rather than on
/// whatever the lanes held: every lane then computes a real plant's step, never a NaN or
/// a subnormal of its own.
#[inline]
pub fn mirror<T: Copy>(x: &mut [T; LANES], k: usize) {
    // Lane l − k already holds lane (l mod k)'s copy: no division per lane (at every
    // tick, `%` made the copies cost 9 % of the paper run).
    for l in k.max(1)..LANES {
        x[l] = x[l - k];
    }
}

/// [`mirror`] for every component of `x`.
#[inline]
pub fn mirror_all<T: Copy, const C: usize>(x: &mut [[T; LANES]; C], k: usize) {
    for x in x {
        mirror(x, k);
    }
}

/// Whether every value in `rows` is finite, by one sum in vectors: a NaN or an infinity
/// makes the sum non-finite. `false` can also mean that the sum overflowed; a caller that
/// must know then checks the values one by one.
#[inline]
pub fn all_finite<'a>(rows: impl IntoIterator<Item = &'a Lanes>) -> bool {
    let mut sum = [0.0; LANES];
    for x in rows {
        for (s, x) in sum.iter_mut().zip(x) {
            *s += x;
        }
    }
    sum.iter().sum::<f64>().is_finite()
}

impl Batch {
    /// Makes lanes `k..` copies of lanes `0..k`, everything included (see [`mirror`]).
    pub fn mirror(&mut self, k: usize) {
        mirror_all(&mut self.pos_neu_m, k);
        mirror_all(&mut self.vel_neu_mps, k);
        mirror_all(&mut self.axes, k);
        mirror_all(&mut self.force_wind_n, k);
        mirror_all(&mut self.effectiveness, k);
        mirror_all(&mut self.disturbance_n, k);
        for x in [
            &mut self.inv_mass,
            &mut self.parasitic,
            &mut self.induced,
            &mut self.min_airspeed_mps,
            &mut self.inv_min_airspeed,
        ] {
            mirror(x, k);
        }
    }

    /// Whether every lane's position and velocity are finite ([`all_finite`]).
    #[inline]
    pub fn state_finite(&self) -> bool {
        all_finite(self.pos_neu_m.iter().chain(&self.vel_neu_mps))
    }

    /// Lane `l`'s state.
    #[inline]
    pub fn state(&self, l: usize) -> crate::aircraft::PointMassState {
        let v = |x: &[Lanes; 3]| crate::aircraft::Vec3::new(x[0][l], x[1][l], x[2][l]);
        crate::aircraft::PointMassState::new(v(&self.pos_neu_m), v(&self.vel_neu_mps))
    }
}

/// Advances every lane by `dt_s` with RK4; `paper` places Γ as printed (ΓβF), otherwise in
/// actuator axes (βΓF).
pub fn step(b: &mut Batch, paper: bool, dt_s: f64) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has just been shown to support AVX-512F.
            return unsafe { step_avx512(b, paper, dt_s) };
        }
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU has just been shown to support AVX2.
            return unsafe { step_avx2(b, paper, dt_s) };
        }
    }
    step_lanes(b, paper, dt_s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn step_avx512(b: &mut Batch, paper: bool, dt_s: f64) {
    step_lanes(b, paper, dt_s)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn step_avx2(b: &mut Batch, paper: bool, dt_s: f64) {
    step_lanes(b, paper, dt_s)
}

/// The wind axes, speed and 1/speed of `vel` (`WindAxes::from_velocity_with_speed`), with
/// `previous` for the low-speed rule.
#[inline(always)]
fn axes_of(vel: &[Lanes; 3], previous: &[Lanes; 4]) -> ([Lanes; 4], Lanes, Lanes) {
    let mut axes = [[0.0; LANES]; 4];
    let (mut speed, mut inv_speed) = ([0.0; LANES], [0.0; LANES]);
    for l in 0..LANES {
        let (vx, vy, vz) = (vel[0][l], vel[1][l], vel[2][l]);
        let horizontal_sq = vx * vx + vy * vy;
        let speed_sq = horizontal_sq + vz * vz;
        let v = speed_sq.sqrt();
        let horizontal = horizontal_sq.sqrt();
        let fast_enough = speed_sq >= WIND_AXES_MIN_SPEED_MPS * WIND_AXES_MIN_SPEED_MPS;
        let level_ok = horizontal > MIN_HORIZONTAL_SPEED_MPS;
        // 1/(V·V_h), or exactly 1/V where that is what the low-speed rule needs.
        let both = fast_enough && level_ok;
        let inv_product = 1.0 / (v * if both { horizontal } else { 1.0 });
        let inv_h = v * inv_product;
        let cos_chi = if both { vx * inv_h } else { previous[0][l] };
        let sin_chi = if both { vy * inv_h } else { previous[1][l] };
        let inv = if both {
            horizontal * inv_product
        } else {
            inv_product
        };
        let (cos_gamma, sin_gamma) = (horizontal * inv, vz * inv);
        axes[0][l] = cos_chi;
        axes[1][l] = sin_chi;
        axes[2][l] = if fast_enough { cos_gamma } else { previous[2][l] };
        axes[3][l] = if fast_enough { sin_gamma } else { previous[3][l] };
        speed[l] = v;
        inv_speed[l] = inv;
    }
    (axes, speed, inv_speed)
}

/// βw (`WindAxes::to_inertial`) in lane `l`.
#[inline(always)]
fn to_inertial(a: &[Lanes; 4], l: usize, w: (f64, f64, f64)) -> (f64, f64, f64) {
    let (cc, sc, cg, sg) = (a[0][l], a[1][l], a[2][l], a[3][l]);
    (
        cc * cg * w.0 - sc * w.1 - sg * cc * w.2,
        sc * cg * w.0 + cc * w.1 - sc * sg * w.2,
        sg * w.0 + cg * w.2,
    )
}

/// The lift the airframe really produces, for the induced drag (`Plant::effective_lift_n`).
#[inline(always)]
fn effective_lift(b: &Batch, paper: bool) -> Lanes {
    let mut lift = [0.0; LANES];
    for (l, lift) in lift.iter_mut().enumerate() {
        let f = (b.force_wind_n[0][l], b.force_wind_n[1][l], b.force_wind_n[2][l]);
        let e = (
            b.effectiveness[0][l],
            b.effectiveness[1][l],
            b.effectiveness[2][l],
        );
        let (y, z) = if paper {
            // βᵀ(Γ(βF)): only the lift components of the wind-axes result are needed.
            let i = to_inertial(&b.axes, l, f);
            let i = (i.0 * e.0, i.1 * e.1, i.2 * e.2);
            let (cc, sc, cg, sg) = (b.axes[0][l], b.axes[1][l], b.axes[2][l], b.axes[3][l]);
            (-sc * i.0 + cc * i.1, -sg * cc * i.0 - sc * sg * i.1 + cg * i.2)
        } else {
            (f.1 * e.1, f.2 * e.2)
        };
        *lift = (y * y + z * z).sqrt();
    }
    lift
}

/// v̇ at `vel` in every lane (`Plant::accel` without gusts).
#[inline(always)]
fn accel(b: &Batch, vel: &[Lanes; 3], lift: &Lanes, paper: bool) -> [Lanes; 3] {
    let (axes, speed, inv_speed) = axes_of(vel, &b.axes);
    let mut out = [[0.0; LANES]; 3];
    for l in 0..LANES {
        let f = (b.force_wind_n[0][l], b.force_wind_n[1][l], b.force_wind_n[2][l]);
        let e = (
            b.effectiveness[0][l],
            b.effectiveness[1][l],
            b.effectiveness[2][l],
        );
        let applied = if paper {
            let i = to_inertial(&axes, l, f);
            (i.0 * e.0, i.1 * e.1, i.2 * e.2)
        } else {
            to_inertial(&axes, l, (f.0 * e.0, f.1 * e.1, f.2 * e.2))
        };
        let va = speed[l].max(b.min_airspeed_mps[l]);
        let inv_va = inv_speed[l].min(b.inv_min_airspeed[l]);
        let drag_n = b.parasitic[l] * va * va + b.induced[l] * lift[l] * lift[l] * inv_va * inv_va;
        let (cc, sc, cg, sg) = (axes[0][l], axes[1][l], axes[2][l], axes[3][l]);
        let e_v = (cc * cg, sc * cg, sg);
        let m = b.inv_mass[l];
        out[0][l] = (applied.0 + b.disturbance_n[0][l] - drag_n * e_v.0) * m + GRAVITY_NEU.x;
        out[1][l] = (applied.1 + b.disturbance_n[1][l] - drag_n * e_v.1) * m + GRAVITY_NEU.y;
        out[2][l] = (applied.2 + b.disturbance_n[2][l] - drag_n * e_v.2) * m + GRAVITY_NEU.z;
    }
    out
}

/// `v0 + a·h` per component and lane.
#[inline(always)]
fn advance(v0: &[Lanes; 3], a: &[Lanes; 3], h: f64) -> [Lanes; 3] {
    let mut out = [[0.0; LANES]; 3];
    for c in 0..3 {
        for l in 0..LANES {
            out[c][l] = v0[c][l] + a[c][l] * h;
        }
    }
    out
}

#[inline(always)]
fn step_lanes(b: &mut Batch, paper: bool, dt_s: f64) {
    let (half, sixth) = (0.5 * dt_s, dt_s / 6.0);
    let lift = effective_lift(b, paper);
    let v0 = b.vel_neu_mps;
    let a1 = accel(b, &v0, &lift, paper);
    let v1 = advance(&v0, &a1, half);
    let a2 = accel(b, &v1, &lift, paper);
    let v2 = advance(&v0, &a2, half);
    let a3 = accel(b, &v2, &lift, paper);
    let v3 = advance(&v0, &a3, dt_s);
    let a4 = accel(b, &v3, &lift, paper);
    for c in 0..3 {
        for l in 0..LANES {
            b.pos_neu_m[c][l] += (v0[c][l] + 2.0 * v1[c][l] + 2.0 * v2[c][l] + v3[c][l]) * sixth;
            b.vel_neu_mps[c][l] = v0[c][l] + (a1[c][l] + 2.0 * a2[c][l] + 2.0 * a3[c][l] + a4[c][l]) * sixth;
        }
    }
    b.axes = axes_of(&b.vel_neu_mps, &b.axes).0;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch() -> Batch {
        let mut b = Batch::default();
        for l in 0..LANES {
            let x = l as f64;
            (b.pos_neu_m[0][l], b.pos_neu_m[1][l], b.pos_neu_m[2][l]) = (x, -x, 500.0);
            b.vel_neu_mps[0][l] = [3.0, 0.0, 0.2, -50.0, 0.0, 1e-7, 70.0, 0.0][l % 8];
            b.vel_neu_mps[1][l] = [100.0, 0.0, 0.1, 40.0, 0.0, 0.0, -70.0, 0.0][l % 8];
            b.vel_neu_mps[2][l] = [1.0, 20.0, 0.05, -10.0, -20.0, 5.0, 3.0, 0.0][l % 8];
            b.axes[0][l] = 1.0;
            b.axes[2][l] = 1.0;
            b.force_wind_n[0][l] = 160.0 - 10.0 * x;
            b.force_wind_n[1][l] = 5.0 * x - 20.0;
            b.force_wind_n[2][l] = 17.0 + x;
            b.effectiveness[0][l] = 0.6 + 0.05 * x;
            b.effectiveness[1][l] = 1.0;
            b.effectiveness[2][l] = 0.8;
            b.disturbance_n[0][l] = 0.5 * x;
            b.inv_mass[l] = 1.0 / (1.5 + 0.1 * x);
            b.parasitic[l] = 0.01;
            b.induced[l] = 0.2;
            b.min_airspeed_mps[l] = 1.0;
            b.inv_min_airspeed[l] = 1.0;
        }
        b
    }

    fn bits(b: &Batch) -> Vec<u64> {
        let state = b.pos_neu_m.iter().chain(&b.vel_neu_mps).chain(&b.axes);
        state.flat_map(|c| c.iter().map(|x| x.to_bits())).collect()
    }

    /// A NaN or an infinity in any lane of any row is seen; an overflowing sum reads as
    /// not finite too (callers then check value by value), and finite rows pass.
    #[test]
    fn all_finite_sees_every_lane() {
        let b = batch();
        assert!(b.state_finite());
        for (row, lane, bad) in [
            (0, 3, f64::NAN),
            (4, 0, f64::INFINITY),
            (5, LANES - 1, f64::NEG_INFINITY),
        ] {
            let mut rows = [b.pos_neu_m, b.vel_neu_mps].concat();
            rows[row][lane] = bad;
            assert!(!all_finite(&rows), "row {row}, lane {lane}");
        }
        assert!(!all_finite(&[[f64::MAX; LANES]]));
        assert!(all_finite(&[[1e300; LANES], [-1e300; LANES]]));
    }

    /// Every compiled variant this CPU can run gives the same bits as the baseline one
    /// (the plant's tests compare whichever [`step`] picks with the scalar step).
    #[test]
    fn every_variant_gives_the_same_bits() {
        for paper in [true, false] {
            let mut baseline = batch();
            for _ in 0..100 {
                step_lanes(&mut baseline, paper, 1e-3);
            }
            #[cfg(target_arch = "x86_64")]
            {
                if std::arch::is_x86_feature_detected!("avx2") {
                    let mut b = batch();
                    for _ in 0..100 {
                        // SAFETY: AVX2 was just detected.
                        unsafe { step_avx2(&mut b, paper, 1e-3) };
                    }
                    assert_eq!(bits(&b), bits(&baseline), "AVX2, paper = {paper}");
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    let mut b = batch();
                    for _ in 0..100 {
                        // SAFETY: AVX-512F was just detected.
                        unsafe { step_avx512(&mut b, paper, 1e-3) };
                    }
                    assert_eq!(bits(&b), bits(&baseline), "AVX-512, paper = {paper}");
                }
            }
        }
    }
}
