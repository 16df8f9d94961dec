//! Altitude as a function of time, shared by the `climb` and `waypoints` kinds.
//!
//! The altitude follows straight lines z_lin(t) between knots (t_k, z_k), each with a constant
//! vertical rate. At each knot the rate changes from w_before to w_after, and that change is
//! blended over a window [t_k − h_k, t_k + h_k] with the smoothstep s(u) = 3u² − 2u³:
//!
//!   ż(t) = w_before + (w_after − w_before)·s(u),   u = (t − t_k + h_k)/(2h_k) ∈ [0, 1].
//!
//! s is C¹ with s′(0) = s′(1) = 0, so ż is C¹ and z̈ = Δw·s′(u)/(2h) = Δw·6u(1 − u)/(2h) is
//! continuous and peaks at 1.5·|Δw|/(2h) at the knot; z is C² (z⃛ steps at the window edges).
//! Because s(u) − ½ is odd about u = ½, the blend has the same area as the rate step it
//! replaces: outside the windows z is exactly z_lin, and at the knot itself it is off by
//! Δw·2h·3/32 — the vertical analogue of a turn cutting a corner. Windows never overlap (the
//! builders keep h_k + h_{k+1} ≤ t_{k+1} − t_k), so at most one blend is active at any t.

/// The smoothstep s(u) = 3u² − 2u³ and its integral S(u) = u³ − u⁴/2 and derivative
/// s′(u) = 6u(1 − u), for u ∈ [0, 1].
#[inline]
pub(super) fn smoothstep(u: f64) -> (f64, f64, f64) {
    let u2 = u * u;
    (
        3.0 * u2 - 2.0 * u2 * u,
        u2 * u - 0.5 * u2 * u2,
        6.0 * u * (1.0 - u),
    )
}

/// One change of vertical rate: z_lin passes through (t_s, z_m), with rate
/// `rate_before_mps` before it and `rate_after_mps` after it, blended over ±`half_window_s`.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(super) struct Knot {
    pub t_s: f64,
    pub z_m: f64,
    pub rate_before_mps: f64,
    pub rate_after_mps: f64,
    pub half_window_s: f64,
}

impl Knot {
    /// The blend's correction to z_lin and its first two derivatives, for t inside the window.
    #[inline]
    fn blend(&self, t_s: f64) -> (f64, f64, f64) {
        let h = self.half_window_s;
        let width = 2.0 * h;
        let u = ((t_s - self.t_s + h) / width).clamp(0.0, 1.0);
        let dw = self.rate_after_mps - self.rate_before_mps;
        let (s, big_s, ds) = smoothstep(u);
        let (step, ramp) = if u >= 0.5 { (1.0, u - 0.5) } else { (0.0, 0.0) };
        (dw * width * (big_s - ramp), dw * (s - step), dw * ds / width)
    }
}

/// Blend windows of at least this half-width; narrower ones are rate steps of zero size.
const MIN_HALF_WINDOW_S: f64 = 1e-9;

/// z, ż and z̈ at `t_s` on the profile through `knots` (sorted by time, at least one):
/// before the first knot and after the last, z_lin continues at their outer rates.
#[inline]
pub(super) fn sample(knots: &[Knot], t_s: f64) -> (f64, f64, f64) {
    let after = knots.partition_point(|k| k.t_s <= t_s);
    let (mut z, mut rate) = if after == 0 {
        let k = &knots[0];
        (k.z_m + k.rate_before_mps * (t_s - k.t_s), k.rate_before_mps)
    } else {
        let k = &knots[after - 1];
        (k.z_m + k.rate_after_mps * (t_s - k.t_s), k.rate_after_mps)
    };
    let mut acc = 0.0;
    let window = [after.checked_sub(1), Some(after)]
        .into_iter()
        .flatten()
        .filter_map(|i| knots.get(i))
        .find(|k| k.half_window_s > MIN_HALF_WINDOW_S && (t_s - k.t_s).abs() < k.half_window_s);
    if let Some(k) = window {
        let (dz, dr, da) = k.blend(t_s);
        z += dz;
        rate += dr;
        acc = da;
    }
    (z, rate, acc)
}

/// Half-width of the blend that changes the rate by `delta_rate_mps` with peak vertical
/// acceleration `accel_mps2`: 1.5·|Δw|/(2h) = a ⇒ h = 0.75·|Δw|/a.
pub(super) fn half_window_for(delta_rate_mps: f64, accel_mps2: f64) -> f64 {
    0.75 * delta_rate_mps.abs() / accel_mps2
}

#[cfg(test)]
mod tests {
    use super::*;

    fn level_climb_level() -> [Knot; 2] {
        // 0 → 5 m/s at t = 10 s (±3 s), 5 → 0 m/s at t = 30 s (±3 s), from z = 100 m.
        [
            Knot {
                t_s: 10.0,
                z_m: 100.0,
                rate_before_mps: 0.0,
                rate_after_mps: 5.0,
                half_window_s: 3.0,
            },
            Knot {
                t_s: 30.0,
                z_m: 200.0,
                rate_before_mps: 5.0,
                rate_after_mps: 0.0,
                half_window_s: 3.0,
            },
        ]
    }

    #[test]
    fn blends_leave_the_straight_segments_exact() {
        let k = level_climb_level();
        for t in [0.0, 6.99, 13.0, 20.0, 27.0, 33.0, 100.0] {
            let (z, w, a) = sample(&k, t);
            let expected = if t <= 10.0 {
                100.0
            } else if t >= 30.0 {
                200.0
            } else {
                100.0 + 5.0 * (t - 10.0)
            };
            if !(7.0..=13.0).contains(&t) && !(27.0..=33.0).contains(&t) {
                assert!((z - expected).abs() < 1e-12, "t = {t}: z = {z}");
                assert!(a == 0.0);
            }
            assert!(w.abs() <= 5.0 + 1e-12);
        }
        // At the knot the blend cuts the corner by Δw·2h·3/32.
        let (z, w, a) = sample(&k, 10.0);
        assert!((z - (100.0 + 5.0 * 6.0 * 3.0 / 32.0)).abs() < 1e-12);
        assert!((w - 2.5).abs() < 1e-12);
        // Peak vertical acceleration 1.5·Δw/(2h).
        assert!((a - 1.5 * 5.0 / 6.0).abs() < 1e-12);
        assert!((half_window_for(5.0, 1.25) - 3.0).abs() < 1e-12);
    }

    #[test]
    fn profile_is_c2() {
        let k = level_climb_level();
        let h = 1e-5;
        let mut t = 0.0;
        while t < 40.0 {
            let (z, w, a) = sample(&k, t);
            let (z0, w0, _) = sample(&k, t - h);
            let (z1, w1, _) = sample(&k, t + h);
            assert!(((z1 - z0) / (2.0 * h) - w).abs() < 1e-6, "ż at {t}");
            assert!(((w1 - w0) / (2.0 * h) - a).abs() < 1e-5, "z̈ at {t}");
            assert!((z1 - z).abs() < 6.0 * h && (w1 - w).abs() < 2.0 * h);
            t += 0.01;
        }
    }
}
