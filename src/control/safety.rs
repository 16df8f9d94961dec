//! Collision avoidance as a force-level safety filter (issue #18), the same code in `sim`
//! and the bridge.
//!
//! Between the formation controller (Eq. 20 or 26) and the saturation (Eq. 8–9), vehicle
//! i's designed force f is changed as little as possible, F = argmin ‖F − f‖² over the box
//! of Eq. (9), so that for every other vehicle j in range the pairwise barrier of Wang,
//! Ames and Egerstedt ("Safety barrier certificates for collisions-free multirobot
//! systems", IEEE T-RO 33(3), 2017) stays non-negative:
//!
//! - Δp = p_i − p_j, Δv = v_i − v_j, d = ‖Δp‖, n = Δp/d, ā = α_i + α_j (the two vehicles'
//!   braking authorities);
//! - h_ij = √(2ā(d − D_s)) + nᵀΔv, the distance margin less what braking at ā needs;
//! - ḣ_ij ≥ −γ·h_ij³, where ḣ_ij = ā·nᵀΔv/√(2ā(d − D_s)) + (‖Δv‖² − (nᵀΔv)²)/d + nᵀΔa.
//!
//! That is −nᵀa_i + nᵀa_j ≤ b_ij, with b_ij = γh³ + ā·nᵀΔv/√(2ā(d − D_s)) +
//! (‖Δv‖² − (nᵀΔv)²)/d; each vehicle takes its share α_i/ā of it, −nᵀa_i ≤ (α_i/ā)·b_ij, so
//! that the pair's constraint holds when both do, and neither needs the other's force.
//! With Eq. (3), a_i = (α + βF)/m + ε = βF/m + drift, each share is a half-space in F:
//! (−βᵀn/m)·F ≤ (α_i/ā)·b_ij + nᵀ·drift.
//!
//! - The braking authority is the radius of the largest ball about zero inside the
//!   accelerations F can make, {βF/m + drift : F in the box}: the nearest face of that
//!   box in wind axes ([`braking_authority`]). With thrust that cannot reverse, the drag
//!   in the drift is what brakes along the path.
//! - Without the shares the QP's answer is sat(f): when the saturated force keeps every
//!   share the filter is inert and returns it bit for bit. The filtered force is inside
//!   the box, so Eq. (9) holds.
//! - A stale position widens D_s by the other's speed × its data's age; data older than
//!   `max_age_s` is left out.
//! - One violated constraint whose projection lands in the box is solved in closed form;
//!   otherwise Dykstra's alternating projections onto the box and the half-spaces, at most
//!   [`MAX_ITERATIONS`], converge to the same minimiser.
//! - No feasible force (a fixed-wing aircraft cannot stop, or a pair is already inside
//!   D_s): the fallback is a turn-away at full authority along the sum of the normals,
//!   clamped to the box, and it is counted ([`Filtered::infeasible`]).
//! - [`filter_among`] is what `sim` and the bridge call: every vehicle heard, each assumed
//!   to brake as well as this one, found through a [`Grid`].
//!
//! Pure: no clock, no I/O. A neighbour whose data is not finite is ignored; the force is
//! always finite and inside the box.

use nalgebra::Matrix3;

use super::saturation::ForceBounds;
use super::Vec3;

/// Dykstra's iterations at most (each is one projection onto every set).
pub const MAX_ITERATIONS: usize = 200;

/// How far inside a half-space the solution must be, relative to the force scale.
const FEASIBLE_TOL: f64 = 1e-9;

/// The filter's settings (`[safety]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetyConfig {
    /// D_s, m.
    pub min_separation_m: f64,
    /// γ of ḣ ≥ −γh³, s/m².
    pub gamma: f64,
    /// Vehicles farther than this are not considered, m.
    pub range_m: f64,
    /// Data older than this is not considered, s: a vehicle not heard for that long is
    /// lost to this one (its margin, speed × age, would soon cover the whole sky).
    pub max_age_s: f64,
}

/// Vehicle i, as its own controller knows it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Own {
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
    /// m̂, kg (the controller's estimate: the mass it believes F acts on).
    pub mass_kg: f64,
    /// β of Eq. (6): wind axes to inertial.
    pub beta: Matrix3<f64>,
    /// The acceleration with F = 0: α/m + ε (drag and gravity), m/s².
    pub drift_mps2: Vec3,
    pub bounds: ForceBounds,
}

/// Another vehicle, as heard (own telemetry, a neighbour's publication, or a relay).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Other {
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
    /// How old its data is, s.
    pub age_s: f64,
    /// Its braking authority α_j, m/s².
    pub braking_mps2: f64,
}

/// What the filter did at one step, without the force: what a step's record keeps.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Activity {
    /// The saturated force sat(f) broke a share, and F changed.
    pub active: bool,
    /// ‖F − sat(f)‖, N.
    pub change_n: f64,
    /// No force kept every share: the turn-away fallback was used.
    pub infeasible: bool,
    /// Vehicles in range.
    pub considered: usize,
}

/// The filtered force, and what the filter did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Filtered {
    pub force_n: Vec3,
    pub activity: Activity,
}

/// F ↦ wᵀF ≤ c.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HalfSpace {
    pub w: Vec3,
    pub c: f64,
}

impl HalfSpace {
    fn violation(&self, f: &Vec3) -> f64 {
        self.w.dot(f) - self.c
    }

    /// The closest point of the half-space to `f`.
    fn project(&self, f: &Vec3) -> Vec3 {
        let over = self.violation(f);
        let ww = self.w.norm_squared();
        if over <= 0.0 || ww == 0.0 {
            *f
        } else {
            f - self.w * (over / ww)
        }
    }
}

/// The braking authority of a vehicle with `bounds` and mass `mass_kg`, wind axes `beta`
/// (β of Eq. 6), whose acceleration without force is `drift_mps2`: the radius of the
/// largest ball about zero inside the accelerations it can make, {βF/m + drift : F in the
/// box of Eq. 9}. In wind axes that set is the box [lo/m + βᵀdrift, hi/m + βᵀdrift] (β is
/// orthonormal), so the radius is the distance from zero to its nearest face; never
/// negative. A fixed-wing aircraft's thrust cannot reverse (lo = 0 on the thrust axis):
/// its drag is then what brakes it along its path.
pub fn braking_authority(bounds: &ForceBounds, mass_kg: f64, beta: &Matrix3<f64>, drift_mps2: &Vec3) -> f64 {
    if mass_kg.is_nan() || mass_kg <= 0.0 {
        return 0.0;
    }
    let drift_wind = beta.transpose() * drift_mps2;
    let r = (0..3)
        .map(|j| {
            let lo = bounds.lo_n[j] / mass_kg + drift_wind[j];
            let hi = bounds.hi_n[j] / mass_kg + drift_wind[j];
            (-lo).min(hi)
        })
        .fold(f64::INFINITY, f64::min);
    if r.is_nan() {
        0.0
    } else {
        r.max(0.0)
    }
}

/// The barrier h_ij for a relative position `dp`, velocity `dv`, summed authority
/// `a_sum` and separation `d_s`; `None` once d ≤ D_s (no margin left to brake in).
pub fn barrier(dp: &Vec3, dv: &Vec3, a_sum: f64, d_s: f64) -> Option<f64> {
    let d = dp.norm();
    (d > d_s).then(|| (2.0 * a_sum * (d - d_s)).sqrt() + dp.dot(dv) / d)
}

/// Vehicle i's share of the pair constraint with `other`, as a half-space in F, or
/// `None` when `other` is out of range or its data not finite. Inside D_s (or with no
/// authority to share) the share asks for the full authority away from the other.
pub fn share(cfg: &SafetyConfig, own: &Own, other: &Other) -> Option<HalfSpace> {
    let alpha_i = braking_authority(&own.bounds, own.mass_kg, &own.beta, &own.drift_mps2);
    share_with(cfg, own, alpha_i, other)
}

/// [`share`] with own's braking authority `alpha_i` already worked out.
fn share_with(cfg: &SafetyConfig, own: &Own, alpha_i: f64, other: &Other) -> Option<HalfSpace> {
    let finite = other
        .pos_neu_m
        .iter()
        .chain(other.vel_neu_mps.iter())
        .all(|x| x.is_finite())
        && other.age_s.is_finite()
        && other.braking_mps2.is_finite();
    if !finite || other.age_s > cfg.max_age_s {
        return None;
    }
    let dp = own.pos_neu_m - other.pos_neu_m;
    let d = dp.norm();
    if d.is_nan() || d > cfg.range_m || d == 0.0 {
        return None;
    }
    let dv = own.vel_neu_mps - other.vel_neu_mps;
    let n = dp / d;
    let a_sum = alpha_i + other.braking_mps2.max(0.0);
    // A stale position: the other may have moved by its speed × age since.
    let d_s = cfg.min_separation_m + other.vel_neu_mps.norm() * other.age_s.max(0.0);
    let w = -(own.beta.transpose() * n) / own.mass_kg;
    let ndv = n.dot(&dv);
    let b = match barrier(&dp, &dv, a_sum, d_s) {
        Some(h) if a_sum > 0.0 => {
            let root = (2.0 * a_sum * (d - d_s)).sqrt().max(1e-9);
            let share = alpha_i / a_sum;
            share * (cfg.gamma * h * h * h + a_sum * ndv / root + (dv.norm_squared() - ndv * ndv) / d)
        }
        // Neither can brake (drift beyond the box): the barrier's limit ā → 0 is h = nᵀΔv,
        // "do not close", with ḣ = nᵀΔa + (‖Δv‖² − (nᵀΔv)²)/d; an equal share each.
        Some(_) => {
            let h = ndv;
            0.5 * (cfg.gamma * h * h * h + (dv.norm_squared() - ndv * ndv) / d)
        }
        // No margin: push apart with everything it has.
        None => -alpha_i,
    };
    Some(HalfSpace {
        w,
        c: b + n.dot(&own.drift_mps2),
    })
}

/// The closest force to `f_nom` inside `bounds` and every half-space, by Dykstra's
/// alternating projections; `None` if it does not converge to a feasible point.
pub fn project(f_nom: &Vec3, bounds: &ForceBounds, halves: &[HalfSpace]) -> Option<Vec3> {
    let scale = bounds.max_abs_n().max().max(1.0);
    let tol = FEASIBLE_TOL * scale;
    let feasible = |f: &Vec3| {
        bounds.contains(f)
            && halves
                .iter()
                .all(|h| h.violation(f) <= tol * h.w.norm().max(1e-12))
    };
    // Closed form: one violated half-space, whose projection is in the box and keeps the
    // others.
    let violated: Vec<&HalfSpace> = halves.iter().filter(|h| h.violation(f_nom) > 0.0).collect();
    if violated.len() == 1 {
        let f = violated[0].project(f_nom);
        if feasible(&f) {
            return Some(f);
        }
    }
    // Dykstra: x ← P_k(x + y_k), y_k ← x_old + y_k − x, over the box and each half-space.
    let sets = halves.len() + 1;
    let mut increments = vec![Vec3::zeros(); sets];
    let mut x = *f_nom;
    for _ in 0..MAX_ITERATIONS {
        let before = x;
        for (k, y) in increments.iter_mut().enumerate() {
            let z = x + *y;
            let p = if k == 0 {
                bounds.saturate(&z).0
            } else {
                halves[k - 1].project(&z)
            };
            *y = z - p;
            x = p;
        }
        if (x - before).norm() <= tol && feasible(&x) {
            return Some(x);
        }
    }
    feasible(&x).then_some(x)
}

/// Filters vehicle i's force against every other vehicle in range: `designed_n` is the
/// controller's f (Eq. 20 or 26), `applied_n` what the saturation and stall guard made of
/// it. The QP is min ‖F − f‖² over the box of Eq. (9) and every share; without the shares
/// its answer is sat(f), so when `applied_n` keeps every share the filter is inert and
/// returns it bit for bit. Otherwise the projection of f (or of 0, if f is not finite).
pub fn filter(
    cfg: &SafetyConfig,
    own: &Own,
    others: &[Other],
    designed_n: &Vec3,
    applied_n: &Vec3,
) -> Filtered {
    let alpha_i = braking_authority(&own.bounds, own.mass_kg, &own.beta, &own.drift_mps2);
    let mut halves = Vec::with_capacity(others.len());
    halves.extend(others.iter().filter_map(|o| share_with(cfg, own, alpha_i, o)));
    filter_halves(own, &halves, designed_n, applied_n)
}

/// A vehicle as last heard: where, how fast, and at what mission time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Heard {
    pub t_s: f64,
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
}

/// Which vehicles of a fleet can be in range of a point: the heard positions binned into
/// cubes of a side at least the range, so that every vehicle within range of a point is in
/// one of the 27 cubes around it. Built once a tick for the whole fleet (sorting N keys),
/// it turns the filter's search for vehicles in range from N per vehicle into the few in
/// its neighbourhood.
#[derive(Debug, Clone, Default)]
pub struct Grid {
    cell_m: f64,
    /// (packed cube, vehicle index), sorted: x, y and z in 21 bits each, z lowest, so that
    /// the cubes of one (x, y) column are one run.
    keys: Vec<(u64, usize)>,
}

/// Cube coordinates kept to 21 bits (±2^20 cubes): positions beyond share the edge cubes,
/// which only adds candidates.
const CUBE_BITS: u32 = 21;
const CUBE_HALF: i64 = 1 << (CUBE_BITS - 1);

impl Grid {
    fn cube(&self, p: &Vec3) -> [i64; 3] {
        // `as` saturates (an infinite position was refused before), then the clamp.
        [0, 1, 2].map(|j| ((p[j] / self.cell_m).floor() as i64).clamp(-CUBE_HALF, CUBE_HALF - 1))
    }

    fn pack([x, y, z]: [i64; 3]) -> u64 {
        let bits = |c: i64| (c + CUBE_HALF) as u64;
        (bits(x) << (2 * CUBE_BITS)) | (bits(y) << CUBE_BITS) | bits(z)
    }

    /// Bins every vehicle of `heard` with a finite position into cubes of side `cell_m`.
    pub fn rebuild(&mut self, cell_m: f64, heard: &[Option<Heard>]) {
        self.cell_m = cell_m;
        self.keys.clear();
        for (k, h) in heard.iter().enumerate() {
            if let Some(h) = h.filter(|h| h.pos_neu_m.iter().all(|x| x.is_finite())) {
                let key = Self::pack(self.cube(&h.pos_neu_m));
                self.keys.push((key, k));
            }
        }
        self.keys.sort_unstable();
    }

    /// Every vehicle binned in the 27 cubes around `p`, into `out` (cleared first), in
    /// index order.
    pub fn near(&self, p: &Vec3, out: &mut Vec<usize>) {
        out.clear();
        if self.cell_m.is_nan() || self.cell_m <= 0.0 || !p.iter().all(|x| x.is_finite()) {
            return;
        }
        let c = self.cube(p);
        let edge = |v: i64| v.clamp(-CUBE_HALF, CUBE_HALF - 1);
        let (z0, z1) = (edge(c[2] - 1), edge(c[2] + 1));
        let (mut xs, mut ys) = ([0i64; 3], [0i64; 3]);
        for d in 0..3 {
            xs[d] = edge(c[0] + d as i64 - 1);
            ys[d] = edge(c[1] + d as i64 - 1);
        }
        for (dx, &x) in xs.iter().enumerate() {
            // An edge cube clamped onto its neighbour is the same column: once is enough.
            if dx > 0 && x == xs[dx - 1] {
                continue;
            }
            for (dy, &y) in ys.iter().enumerate() {
                if dy > 0 && y == ys[dy - 1] {
                    continue;
                }
                let (lo, hi) = (Self::pack([x, y, z0]), Self::pack([x, y, z1]));
                let from = self.keys.partition_point(|&(k, _)| k < lo);
                out.extend(
                    self.keys[from..]
                        .iter()
                        .take_while(|&&(k, _)| k <= hi)
                        .map(|&(_, i)| i),
                );
            }
        }
        // In index order, as a full scan would visit them: the same shares in the same
        // order, so the same force to the bit.
        out.sort_unstable();
    }
}

/// [`filter`] against every vehicle of `heard` but `own_index` (`None`: never heard, or
/// gone), at mission time `t_s`: each one's age is `t_s` less the time it was heard, and
/// each is assumed to brake as well as `own` can now (a fleet of one airframe and one
/// bound; each vehicle then takes half of every pair's constraint). What `sim` and the
/// bridge both call; `scratch` keeps the shares' allocation between steps.
/// `candidates`, when given, are the only indices looked at (a [`Grid`]'s neighbourhood).
#[allow(clippy::too_many_arguments)]
pub fn filter_among(
    cfg: &SafetyConfig,
    own: &Own,
    heard: &[Option<Heard>],
    candidates: Option<&[usize]>,
    own_index: usize,
    t_s: f64,
    designed_n: &Vec3,
    applied_n: &Vec3,
    scratch: &mut Vec<HalfSpace>,
) -> Filtered {
    let braking_mps2 = braking_authority(&own.bounds, own.mass_kg, &own.beta, &own.drift_mps2);
    scratch.clear();
    let all = 0..heard.len();
    let indices: &mut dyn Iterator<Item = usize> = match candidates {
        Some(c) => &mut c.iter().copied(),
        None => &mut all.into_iter(),
    };
    for j in indices {
        let Some(h) = heard.get(j).copied().flatten().filter(|_| j != own_index) else {
            continue;
        };
        let other = Other {
            pos_neu_m: h.pos_neu_m,
            vel_neu_mps: h.vel_neu_mps,
            age_s: t_s - h.t_s,
            braking_mps2,
        };
        if let Some(half) = share_with(cfg, own, braking_mps2, &other) {
            scratch.push(half);
        }
    }
    filter_halves(own, scratch, designed_n, applied_n)
}

/// [`filter`] on shares already made.
fn filter_halves(own: &Own, halves: &[HalfSpace], designed_n: &Vec3, applied_n: &Vec3) -> Filtered {
    let considered = halves.len();
    if halves.iter().all(|h| h.violation(applied_n) <= 0.0) {
        return Filtered {
            force_n: *applied_n,
            activity: Activity {
                considered,
                ..Activity::default()
            },
        };
    }
    let f_start = if designed_n.iter().all(|x| x.is_finite()) {
        *designed_n
    } else {
        Vec3::zeros()
    };
    let (force_n, infeasible) = match project(&f_start, &own.bounds, halves) {
        Some(f) => (f, false),
        None => (turn_away(&own.bounds, halves), true),
    };
    Filtered {
        force_n,
        activity: Activity {
            active: true,
            change_n: (force_n - applied_n).norm(),
            infeasible,
            considered,
        },
    }
}

/// The fallback when no force keeps every share (a fixed-wing aircraft cannot stop, or a
/// pair is already inside D_s): full authority along the sum of the directions away from
/// each conflicting vehicle (each w points towards its vehicle, so −w is away), clamped to
/// the box. Finite whatever the shares.
fn turn_away(bounds: &ForceBounds, halves: &[HalfSpace]) -> Vec3 {
    let away: Vec3 = halves.iter().map(|h| -h.w / h.w.norm().max(1e-12)).sum();
    let r = bounds.max_abs_n().max();
    let dir = if away.norm() > 1e-12 && away.iter().all(|x| x.is_finite()) {
        away / away.norm()
    } else {
        Vec3::zeros()
    };
    bounds.saturate(&(dir * r)).0
}

#[cfg(test)]
mod tests {
    use super::*;

    const CFG: SafetyConfig = SafetyConfig {
        min_separation_m: 10.0,
        gamma: 1e-4,
        range_m: 200.0,
        max_age_s: 2.0,
    };

    /// A double integrator (β = I, no drift) of mass 2 kg and |F_j| ≤ 40 N: α = 20 m/s².
    fn agent(p: Vec3, v: Vec3) -> Own {
        Own {
            pos_neu_m: p,
            vel_neu_mps: v,
            mass_kg: 2.0,
            beta: Matrix3::identity(),
            drift_mps2: Vec3::zeros(),
            bounds: ForceBounds::symmetric(40.0),
        }
    }

    fn seen(o: &Own) -> Other {
        Other {
            pos_neu_m: o.pos_neu_m,
            vel_neu_mps: o.vel_neu_mps,
            age_s: 0.0,
            braking_mps2: braking_authority(&o.bounds, o.mass_kg, &o.beta, &o.drift_mps2),
        }
    }

    #[test]
    fn with_no_conflict_the_filter_is_inert_bit_for_bit() {
        let a = agent(Vec3::new(0.0, 0.0, 100.0), Vec3::new(0.0, 20.0, 0.0));
        let b = agent(Vec3::new(50.0, 0.0, 100.0), Vec3::new(0.0, 20.0, 0.0));
        let f_nom = Vec3::new(3.25, -1.0 / 3.0, 7.0);
        let out = filter(&CFG, &a, &[seen(&b)], &f_nom, &f_nom);
        assert!(!out.activity.active && !out.activity.infeasible);
        assert_eq!(out.force_n, f_nom);
        assert_eq!(out.activity.considered, 1);
        // Out of range: not even considered.
        let far = agent(Vec3::new(500.0, 0.0, 100.0), Vec3::zeros());
        assert_eq!(
            filter(&CFG, &a, &[seen(&far)], &f_nom, &f_nom)
                .activity
                .considered,
            0
        );
    }

    #[test]
    fn one_constraint_is_an_orthogonal_projection_onto_its_plane() {
        let a = agent(Vec3::new(0.0, 0.0, 100.0), Vec3::new(10.0, 0.0, 0.0));
        let b = agent(Vec3::new(30.0, 0.0, 100.0), Vec3::new(-10.0, 0.0, 0.0));
        let h = share(&CFG, &a, &seen(&b)).unwrap();
        // Closing at 20 m/s from 30 m: pushing on towards b must be refused.
        let f_nom = Vec3::new(30.0, 5.0, 0.0);
        assert!(h.violation(&f_nom) > 0.0);
        let out = filter(&CFG, &a, &[seen(&b)], &f_nom, &f_nom);
        assert!(out.activity.active && !out.activity.infeasible);
        // On the plane, and moved along its normal only: F − F_nom ∥ w.
        assert!(
            h.violation(&out.force_n).abs() < 1e-9,
            "{}",
            h.violation(&out.force_n)
        );
        let moved = out.force_n - f_nom;
        assert!(moved.cross(&h.w).norm() < 1e-9 * moved.norm().max(1.0));
        assert!((out.activity.change_n - moved.norm()).abs() < 1e-12);
    }

    #[test]
    fn several_constraints_give_the_closest_feasible_force() {
        // Boxed in by three vehicles: the answer is feasible and no random feasible force
        // is closer to F_nom.
        let a = agent(Vec3::new(0.0, 0.0, 100.0), Vec3::new(8.0, 8.0, 0.0));
        let others = [
            agent(Vec3::new(25.0, 0.0, 100.0), Vec3::new(-5.0, 0.0, 0.0)),
            agent(Vec3::new(0.0, 25.0, 100.0), Vec3::new(0.0, -5.0, 0.0)),
            agent(Vec3::new(18.0, 18.0, 104.0), Vec3::zeros()),
        ];
        let seen: Vec<Other> = others.iter().map(seen).collect();
        let halves: Vec<HalfSpace> = seen.iter().filter_map(|o| share(&CFG, &a, o)).collect();
        let f_nom = Vec3::new(35.0, 35.0, 0.0);
        let out = filter(&CFG, &a, &seen, &f_nom, &f_nom);
        assert!(out.activity.active && !out.activity.infeasible, "{out:?}");
        assert!(a.bounds.contains(&out.force_n));
        for h in &halves {
            assert!(h.violation(&out.force_n) <= 1e-6, "{}", h.violation(&out.force_n));
        }
        let best = (out.force_n - f_nom).norm();
        let mut rng: u64 = 0x9E37_79B9_7F4A_7C15;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            (rng >> 11) as f64 / (1u64 << 53) as f64 * 80.0 - 40.0
        };
        for _ in 0..100_000 {
            let f = Vec3::new(next(), next(), next());
            if halves.iter().all(|h| h.violation(&f) <= 0.0) {
                assert!(
                    (f - f_nom).norm() >= best - 1e-6,
                    "{f} is closer than {}",
                    out.force_n
                );
            }
        }
    }

    /// Two agents head-on at 20 m/s closing speed each way, both filtering, never come
    /// within D_s; without the filter they collide. The barrier's invariance, flown.
    #[test]
    fn a_head_on_pass_keeps_its_separation_only_with_the_filter() {
        let fly = |filtered: bool| {
            let mut a = agent(Vec3::new(0.0, 0.0, 100.0), Vec3::new(20.0, 0.0, 0.0));
            let mut b = agent(Vec3::new(200.0, 0.5, 100.0), Vec3::new(-20.0, 0.0, 0.0));
            let dt = 0.01;
            let mut closest = f64::INFINITY;
            for _ in 0..2000 {
                // Each holds its speed towards the other's start (F_nom keeps the course).
                let nom_a = (Vec3::new(20.0, 0.0, 0.0) - a.vel_neu_mps) * 2.0 * a.mass_kg;
                let nom_b = (Vec3::new(-20.0, 0.0, 0.0) - b.vel_neu_mps) * 2.0 * b.mass_kg;
                let (fa, fb) = if filtered {
                    (
                        filter(&CFG, &a, &[seen(&b)], &nom_a, &a.bounds.saturate(&nom_a).0).force_n,
                        filter(&CFG, &b, &[seen(&a)], &nom_b, &b.bounds.saturate(&nom_b).0).force_n,
                    )
                } else {
                    (nom_a, nom_b)
                };
                for (x, f) in [(&mut a, fa), (&mut b, fb)] {
                    let f = x.bounds.saturate(&f).0;
                    x.vel_neu_mps += f / x.mass_kg * dt;
                    x.pos_neu_m += x.vel_neu_mps * dt;
                }
                closest = closest.min((a.pos_neu_m - b.pos_neu_m).norm());
            }
            closest
        };
        let (with, without) = (fly(true), fly(false));
        assert!(without < CFG.min_separation_m, "unfiltered they meet: {without}");
        assert!(with >= CFG.min_separation_m - 0.05, "filtered: closest {with} m");
    }

    #[test]
    fn a_stale_position_widens_the_margin() {
        let a = agent(Vec3::new(0.0, 0.0, 100.0), Vec3::new(10.0, 0.0, 0.0));
        let b = agent(Vec3::new(40.0, 0.0, 100.0), Vec3::new(-10.0, 0.0, 0.0));
        let fresh = share(&CFG, &a, &seen(&b)).unwrap();
        let stale = share(
            &CFG,
            &a,
            &Other {
                age_s: 1.0,
                ..seen(&b)
            },
        )
        .unwrap();
        assert!(
            stale.c < fresh.c,
            "less room when its data is a second old: {} vs {}",
            stale.c,
            fresh.c
        );
    }

    #[test]
    fn hostile_data_never_makes_a_bad_force() {
        let a = agent(Vec3::new(0.0, 0.0, 100.0), Vec3::new(10.0, 0.0, 0.0));
        let nan = Other {
            pos_neu_m: Vec3::new(f64::NAN, 0.0, 0.0),
            ..seen(&a)
        };
        let out = filter(
            &CFG,
            &a,
            &[nan],
            &Vec3::new(1.0, 2.0, 3.0),
            &Vec3::new(1.0, 2.0, 3.0),
        );
        assert_eq!(
            (out.activity.considered, out.force_n),
            (0, Vec3::new(1.0, 2.0, 3.0))
        );
        // Already inside D_s, closing: away from it with everything it has.
        let b = agent(Vec3::new(3.0, 0.0, 100.0), Vec3::new(-10.0, 0.0, 0.0));
        let out = filter(
            &CFG,
            &a,
            &[seen(&b)],
            &Vec3::new(40.0, 0.0, 0.0),
            &Vec3::new(40.0, 0.0, 0.0),
        );
        assert!(out.activity.active && !out.activity.infeasible, "{out:?}");
        assert!(
            (out.force_n.x + 40.0).abs() < 1e-6,
            "full authority away from b: {}",
            out.force_n
        );
        // Squeezed between two inside D_s: no force does both; the fallback turns away
        // (sideways, the normals' sum), inside the box, and says so.
        let c = agent(Vec3::new(-3.0, 1.0, 100.0), Vec3::new(10.0, 0.0, 0.0));
        let out = filter(
            &CFG,
            &a,
            &[seen(&b), seen(&c)],
            &Vec3::new(40.0, 0.0, 0.0),
            &Vec3::new(40.0, 0.0, 0.0),
        );
        assert!(
            out.activity.infeasible && a.bounds.contains(&out.force_n),
            "{out:?}"
        );
        assert!(out.force_n.y < 0.0, "away from c's side: {}", out.force_n);
        // A NaN nominal force with a conflict: finite and in the box.
        let out = filter(
            &CFG,
            &a,
            &[seen(&b)],
            &Vec3::new(f64::NAN, 0.0, 0.0),
            &Vec3::zeros(),
        );
        assert!(a.bounds.contains(&out.force_n));
    }

    #[test]
    fn the_braking_authority_is_the_distance_to_the_nearest_face_of_the_reachable_box() {
        let one_sided = ForceBounds {
            lo_n: Vec3::new(0.0, -300.0, -300.0),
            hi_n: Vec3::new(300.0, 300.0, 300.0),
        };
        let level = Matrix3::identity();
        // No reverse thrust and no drag: nothing along the path.
        assert_eq!(braking_authority(&one_sided, 2.0, &level, &Vec3::zeros()), 0.0);
        // Drag of 40 m/s² along −e_v (e_v = x in level flight) brakes it that much.
        let drag = Vec3::new(-40.0, 0.0, -9.81);
        assert!((braking_authority(&one_sided, 2.0, &level, &drag) - 40.0).abs() < 1e-12);
        // Symmetric: y0/m less the largest drift component (here gravity, on the lift axis).
        let sym = ForceBounds::symmetric(300.0);
        let g = Vec3::new(0.0, 0.0, -9.81);
        assert!((braking_authority(&sym, 2.0, &level, &g) - (150.0 - 9.81)).abs() < 1e-12);
        assert_eq!(braking_authority(&sym, 0.0, &level, &g), 0.0);
        // Climbing at 30°: gravity has a component against the thrust axis as well, and
        // the ball is the same whichever frame it is computed in. Checked by sampling the
        // box's faces in inertial axes: the nearest is at the radius.
        let beta = skein_sitl::aircraft::WindAxes::from_angles(0.4, 30f64.to_radians()).matrix();
        let drift = Vec3::new(-10.0, 5.0, -9.81);
        let r = braking_authority(&one_sided, 2.0, &beta, &drift);
        let mut nearest = f64::INFINITY;
        for j in 0..3 {
            for face in [one_sided.lo_n[j], one_sided.hi_n[j]] {
                for a in 0..=20 {
                    for b in 0..=20 {
                        let mut f = Vec3::zeros();
                        let (k, l) = ((j + 1) % 3, (j + 2) % 3);
                        f[j] = face;
                        f[k] = one_sided.lo_n[k] + (one_sided.hi_n[k] - one_sided.lo_n[k]) * a as f64 / 20.0;
                        f[l] = one_sided.lo_n[l] + (one_sided.hi_n[l] - one_sided.lo_n[l]) * b as f64 / 20.0;
                        nearest = nearest.min((beta * f / 2.0 + drift).norm());
                    }
                }
            }
        }
        assert!(r > 0.0 && nearest >= r - 1e-9, "{nearest} vs {r}");
    }

    /// The grid only narrows the search: every vehicle in range of a point is in its
    /// neighbourhood, so filtering with it gives the full scan's force to the bit.
    #[test]
    fn the_grid_finds_everyone_in_range_and_changes_nothing() {
        let mut rng: u64 = 0x2545_F491_4F6C_DD1D;
        let mut next = |r: f64| {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            ((rng >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0) * r
        };
        let heard: Vec<Option<Heard>> = (0..300)
            .map(|k| {
                (k % 17 != 3).then(|| Heard {
                    t_s: 0.0,
                    pos_neu_m: Vec3::new(next(600.0), next(600.0), 100.0 + next(60.0)),
                    vel_neu_mps: Vec3::new(next(30.0), next(30.0), next(3.0)),
                })
            })
            .collect();
        let mut grid = Grid::default();
        grid.rebuild(CFG.range_m, &heard);
        let (mut near, mut a, mut b) = (Vec::new(), Vec::new(), Vec::new());
        let mut active = 0;
        for (i, h) in heard.iter().enumerate() {
            let Some(h) = h else { continue };
            grid.near(&h.pos_neu_m, &mut near);
            for (j, o) in heard.iter().enumerate() {
                if let Some(o) = o.filter(|o| (o.pos_neu_m - h.pos_neu_m).norm() <= CFG.range_m) {
                    assert!(
                        near.contains(&j),
                        "{i} misses {j} at {}",
                        (o.pos_neu_m - h.pos_neu_m).norm()
                    );
                }
            }
            let own = agent(h.pos_neu_m, h.vel_neu_mps);
            let f_nom = Vec3::new(next(40.0), next(40.0), next(40.0));
            let full = filter_among(&CFG, &own, &heard, None, i, 0.0, &f_nom, &f_nom, &mut a);
            let fast = filter_among(&CFG, &own, &heard, Some(&near), i, 0.0, &f_nom, &f_nom, &mut b);
            assert_eq!(full, fast);
            active += usize::from(full.activity.active);
        }
        assert!(active > 10, "the case exercises the filter: {active} active");
    }

    mod properties {
        use super::*;
        use proptest::prelude::*;

        fn vec3(r: f64) -> impl Strategy<Value = Vec3> {
            (-r..r, -r..r, -r..r).prop_map(|(x, y, z)| Vec3::new(x, y, z))
        }

        /// A vehicle with a random state, mass, attitude, drift and box (thrust one-sided
        /// or symmetric, lateral and vertical bounds of their own).
        fn vehicle() -> impl Strategy<Value = Own> {
            (
                vec3(150.0),
                vec3(120.0),
                0.5..20.0f64,
                (-3.2..3.2f64, -1.2..1.2f64),
                vec3(60.0),
                (any::<bool>(), 5.0..1000.0f64, 5.0..1000.0f64, 5.0..1000.0f64),
            )
                .prop_map(|(p, v, m, (chi, gamma), drift, (one_sided, t, l, n))| Own {
                    pos_neu_m: p,
                    vel_neu_mps: v,
                    mass_kg: m,
                    beta: skein_sitl::aircraft::WindAxes::from_angles(chi, gamma).matrix(),
                    drift_mps2: drift,
                    bounds: ForceBounds {
                        lo_n: Vec3::new(if one_sided { 0.0 } else { -t }, -l, -n),
                        hi_n: Vec3::new(t, l, n),
                    },
                })
        }

        fn others(n: std::ops::Range<usize>) -> impl Strategy<Value = Vec<Other>> {
            prop::collection::vec(
                (vec3(150.0), vec3(120.0), 0.0..0.5f64, 0.0..100.0f64).prop_map(|(p, v, age, a)| Other {
                    pos_neu_m: p,
                    vel_neu_mps: v,
                    age_s: age,
                    braking_mps2: a,
                }),
                n,
            )
        }

        fn config() -> impl Strategy<Value = SafetyConfig> {
            (1.0..40.0f64, 1e-5..1e-1f64).prop_map(|(d, g)| SafetyConfig {
                min_separation_m: d,
                gamma: g,
                range_m: 250.0,
                max_age_s: 1.0,
            })
        }

        proptest! {
            #![proptest_config(ProptestConfig::with_cases(2000))]

            /// Pairs and triples: the filtered force keeps every share (to the solver's
            /// tolerance), or the fallback is reported; it is finite and inside the box
            /// of Eq. (9) whenever the filter acted, and F_nom's saturation otherwise.
            #[test]
            fn the_filtered_force_keeps_every_share_or_says_it_fell_back(
                cfg in config(),
                own in vehicle(),
                others in others(1..3),
                f_nom in vec3(3000.0),
            ) {
                let applied = own.bounds.saturate(&f_nom).0;
                let out = filter(&cfg, &own, &others, &f_nom, &applied);
                prop_assert!(own.bounds.contains(&out.force_n), "{out:?}");
                prop_assert!(out.activity.change_n.is_finite());
                let halves: Vec<HalfSpace> = others.iter().filter_map(|o| share(&cfg, &own, o)).collect();
                prop_assert_eq!(out.activity.considered, halves.len());
                if !out.activity.active {
                    prop_assert_eq!(out.force_n, applied);
                }
                if !out.activity.infeasible {
                    let scale = own.bounds.max_abs_n().max();
                    for h in &halves {
                        let slack = 1e-6 * scale * h.w.norm().max(1e-12) + 1e-9;
                        prop_assert!(h.violation(&out.force_n) <= slack, "{} over, {out:?}", h.violation(&out.force_n));
                    }
                }
            }

            /// Hostile numbers (NaN, infinities, huge values) never make a bad force.
            #[test]
            fn hostile_numbers_never_make_a_bad_force(
                cfg in config(),
                own in vehicle(),
                bad in prop::sample::select(vec![f64::NAN, f64::INFINITY, f64::NEG_INFINITY, 1e300, -1e300, 0.0]),
                which in 0usize..5,
                f_nom in vec3(3000.0),
            ) {
                let mut o = Other { pos_neu_m: own.pos_neu_m + Vec3::new(20.0, 0.0, 0.0), vel_neu_mps: Vec3::new(-50.0, 0.0, 0.0), age_s: 0.0, braking_mps2: 20.0 };
                match which {
                    0 => o.pos_neu_m.x = bad,
                    1 => o.vel_neu_mps.y = bad,
                    2 => o.age_s = bad,
                    3 => o.braking_mps2 = bad,
                    _ => o.pos_neu_m = own.pos_neu_m,
                }
                let applied = own.bounds.saturate(&f_nom).0;
                let out = filter(&cfg, &own, &[o], &f_nom, &applied);
                prop_assert!(own.bounds.contains(&out.force_n), "{out:?}");
                prop_assert!(out.activity.change_n.is_finite());
            }
        }
    }
}
