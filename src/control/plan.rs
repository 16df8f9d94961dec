//! The mission's reference for every slot: p_i^d(t) = p_o^d(t) + p_i^F(t) (paper §II.B),
//! where the centre path p_o^d may switch to a new trajectory at event times, and the
//! formation offsets p_i^F may change shape in flight.
//!
//! A shape change blends each offset from its old to its new value with the quintic
//! smoothstep s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = (t − t₀)/T: s, s′ and s″ are 0 at τ = 0 and
//! s = 1, s′ = s″ = 0 at τ = 1, so p_i^F, ṗ_i^F and p̈_i^F are all continuous — the
//! controller's feed-forward p̈_i^d never jumps because of a shape change.

use super::trajectory::{Reference, Trajectory};
use super::Vec3;

/// One leg of the centre path: from `start_s` on, the trajectory is sampled at
/// t − `start_s` (its own time starts when the leg begins).
#[derive(Debug, Clone, PartialEq)]
pub struct Leg {
    pub start_s: f64,
    pub trajectory: Trajectory,
}

/// A timed change of shape: from `start_s`, over `duration_s`, every slot's offset blends
/// to `offsets_m` (already permuted for any slot reassignment).
#[derive(Debug, Clone, PartialEq)]
pub struct ShapeChange {
    pub start_s: f64,
    pub duration_s: f64,
    pub offsets_m: Vec<Vec3>,
}

/// Centre legs and formation shapes over the mission, by slot (0-based).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    legs: Vec<Leg>,
    initial_offsets_m: Vec<Vec3>,
    changes: Vec<ShapeChange>,
}

/// s(τ), s′(τ), s″(τ) of the quintic smoothstep, τ clamped to [0, 1].
#[inline]
pub fn smoothstep5(tau: f64) -> (f64, f64, f64) {
    if tau <= 0.0 {
        return (0.0, 0.0, 0.0);
    }
    if tau >= 1.0 {
        return (1.0, 0.0, 0.0);
    }
    let t2 = tau * tau;
    let s = t2 * tau * (10.0 + tau * (-15.0 + 6.0 * tau));
    let ds = 30.0 * t2 * (1.0 - tau) * (1.0 - tau);
    let dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau);
    (s, ds, dds)
}

impl Plan {
    /// A plan with one leg and a fixed shape: the paper's setting.
    pub fn fixed(trajectory: Trajectory, offsets_m: Vec<Vec3>) -> Self {
        Self {
            legs: vec![Leg {
                start_s: 0.0,
                trajectory,
            }],
            initial_offsets_m: offsets_m,
            changes: Vec::new(),
        }
    }

    /// Adds a leg; legs must come in time order (validation sorts them).
    pub fn push_leg(&mut self, leg: Leg) {
        debug_assert!(self.legs.last().is_none_or(|l| l.start_s <= leg.start_s));
        self.legs.push(leg);
    }

    /// Adds a shape change; changes must come in time order and not overlap.
    pub fn push_change(&mut self, change: ShapeChange) {
        debug_assert_eq!(change.offsets_m.len(), self.initial_offsets_m.len());
        self.changes.push(change);
    }

    pub fn slots(&self) -> usize {
        self.initial_offsets_m.len()
    }

    pub fn legs(&self) -> &[Leg] {
        &self.legs
    }

    pub fn changes(&self) -> &[ShapeChange] {
        &self.changes
    }

    /// Whether the formation still has its initial shape at `t_s` (no change begun).
    pub fn initial_shape_at(&self, t_s: f64) -> bool {
        self.changes.first().is_none_or(|c| t_s < c.start_s)
    }

    /// The centre path's leg in force at `t_s`.
    #[inline]
    fn leg_at(&self, t_s: f64) -> &Leg {
        // Few legs: a backwards scan is cheaper than a search.
        self.legs
            .iter()
            .rev()
            .find(|l| l.start_s <= t_s)
            .unwrap_or(&self.legs[0])
    }

    /// p_o^d, ṗ_o^d, p̈_o^d at `t_s`.
    #[inline]
    pub fn centre(&self, t_s: f64) -> Reference {
        let leg = self.leg_at(t_s);
        leg.trajectory.sample(t_s - leg.start_s)
    }

    /// p_i^F, ṗ_i^F, p̈_i^F of `slot` at `t_s`.
    #[inline]
    pub fn offset(&self, slot: usize, t_s: f64) -> (Vec3, Vec3, Vec3) {
        let mut from = self.initial_offsets_m[slot];
        for c in &self.changes {
            if t_s < c.start_s {
                break;
            }
            let to = c.offsets_m[slot];
            let tau = (t_s - c.start_s) / c.duration_s;
            if tau >= 1.0 {
                from = to;
                continue;
            }
            let (s, ds, dds) = smoothstep5(tau);
            let d = to - from;
            return (
                from + d * s,
                d * (ds / c.duration_s),
                d * (dds / (c.duration_s * c.duration_s)),
            );
        }
        (from, Vec3::zeros(), Vec3::zeros())
    }

    /// Every slot's offset, when the shape never changes.
    pub fn fixed_offsets(&self) -> Option<&[Vec3]> {
        self.changes.is_empty().then_some(&self.initial_offsets_m[..])
    }

    /// Every slot's offset at `t_s` (positions only), into `out`.
    pub fn offsets_into(&self, t_s: f64, out: &mut Vec<Vec3>) {
        out.clear();
        if self.changes.is_empty() {
            // The metrics call this at every tick; most plans never change shape.
            out.extend_from_slice(&self.initial_offsets_m);
            return;
        }
        out.extend((0..self.slots()).map(|k| self.offset(k, t_s).0));
    }

    /// p_i^d(t) with its derivatives: the centre plus the slot's offset.
    #[inline]
    pub fn reference(&self, slot: usize, t_s: f64) -> Reference {
        let c = self.centre(t_s);
        self.offset_reference(&c, slot, t_s)
    }

    /// [`Self::reference`] for a centre already sampled at `t_s` (one centre sample per
    /// tick serves the whole fleet).
    #[inline]
    pub fn offset_reference(&self, centre: &Reference, slot: usize, t_s: f64) -> Reference {
        if self.changes.is_empty() {
            return centre.offset_by(&self.initial_offsets_m[slot]);
        }
        let (p, v, a) = self.offset(slot, t_s);
        Reference {
            pos_neu_m: centre.pos_neu_m + p,
            vel_neu_mps: centre.vel_neu_mps + v,
            acc_neu_mps2: centre.acc_neu_mps2 + a,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line() -> Trajectory {
        Trajectory::Line {
            start_m: [0.0, 0.0, 500.0],
            velocity_mps: [0.0, 100.0, 0.0],
        }
    }

    fn square() -> Vec<Vec3> {
        vec![
            Vec3::new(-60.0, -60.0, 85.0),
            Vec3::new(60.0, 60.0, 85.0),
            Vec3::new(-60.0, -60.0, -85.0),
            Vec3::new(60.0, 60.0, -85.0),
        ]
    }

    fn in_line() -> Vec<Vec3> {
        (0..4)
            .map(|k| Vec3::new(0.0, 0.0, 60.0 * k as f64 - 90.0))
            .collect()
    }

    #[test]
    fn smoothstep_meets_its_boundary_conditions_and_integrates() {
        assert_eq!(smoothstep5(0.0), (0.0, 0.0, 0.0));
        assert_eq!(smoothstep5(1.0), (1.0, 0.0, 0.0));
        // s′ and s″ are the derivatives of s (central differences), and s is monotone.
        let h = 1e-6;
        let mut last = 0.0;
        for k in 1..100 {
            let tau = k as f64 / 100.0;
            let (s, ds, dds) = smoothstep5(tau);
            let (a, b) = (smoothstep5(tau - h), smoothstep5(tau + h));
            assert!(((b.0 - a.0) / (2.0 * h) - ds).abs() < 1e-6);
            assert!(((b.1 - a.1) / (2.0 * h) - dds).abs() < 1e-5);
            assert!(s >= last);
            last = s;
        }
        // Continuity at both ends: the one-sided limits equal the clamped values.
        let (s, ds, dds) = smoothstep5(1e-9);
        assert!(s.abs() < 1e-20 && ds.abs() < 1e-15 && dds.abs() < 1e-6);
        let (s, ds, dds) = smoothstep5(1.0 - 1e-9);
        assert!((s - 1.0).abs() < 1e-12 && ds.abs() < 1e-12 && dds.abs() < 1e-6);
    }

    #[test]
    fn a_shape_change_is_smooth_and_lands_on_the_new_shape() {
        let mut plan = Plan::fixed(line(), square());
        plan.push_change(ShapeChange {
            start_s: 10.0,
            duration_s: 8.0,
            offsets_m: in_line(),
        });
        for k in 0..4 {
            assert_eq!(plan.offset(k, 9.9).0, square()[k]);
            assert!((plan.offset(k, 18.0).0 - in_line()[k]).norm() < 1e-12);
            assert!((plan.offset(k, 30.0).0 - in_line()[k]).norm() < 1e-12);
        }
        // ṗ and p̈ of the reference match central differences across the whole change,
        // including its two ends.
        let h = 1e-4;
        for step in 0..=200 {
            let t = 9.0 + step as f64 * 0.05;
            for k in 0..4 {
                let r = plan.reference(k, t);
                let (a, b) = (plan.reference(k, t - h), plan.reference(k, t + h));
                let vel = (b.pos_neu_m - a.pos_neu_m) / (2.0 * h);
                let acc = (b.vel_neu_mps - a.vel_neu_mps) / (2.0 * h);
                assert!((vel - r.vel_neu_mps).norm() < 1e-5, "t={t} k={k}");
                assert!((acc - r.acc_neu_mps2).norm() < 1e-3, "t={t} k={k}");
            }
        }
    }

    #[test]
    fn a_new_leg_samples_its_trajectory_from_its_own_start() {
        let mut plan = Plan::fixed(line(), square());
        plan.push_leg(Leg {
            start_s: 20.0,
            trajectory: Trajectory::Line {
                start_m: [0.0, 2000.0, 500.0],
                velocity_mps: [100.0, 0.0, 0.0],
            },
        });
        assert_eq!(plan.centre(19.0).pos_neu_m, Vec3::new(0.0, 1900.0, 500.0));
        assert_eq!(plan.centre(25.0).pos_neu_m, Vec3::new(500.0, 2000.0, 500.0));
        assert_eq!(plan.centre(25.0).vel_neu_mps, Vec3::new(100.0, 0.0, 0.0));
    }
}
