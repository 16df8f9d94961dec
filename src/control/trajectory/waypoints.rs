//! `kind = "waypoints"`: a polyline of 3-D waypoints flown at constant horizontal ground
//! speed, its corners replaced by curvature-limited turns, its altitude changes blended.
//!
//! **Turns.** Heading θ (from north towards east) changes at a turn rate θ̇ that rolls in
//! from 0 to ω = v/R with the smoothstep s(u) = 3u² − 2u³ over `roll_in_s`, holds ω on a
//! circular arc, and rolls out the same way. The curvature κ = θ̇/v therefore never exceeds
//! 1/R and is C¹ along the path, so p̈ = v·θ̇·n (n the unit normal) is continuous — no force
//! step at the tangent points, which matters because the controller feeds p̈ forward
//! (Y = ε − p̈ᵈ − γ̇_v). It is the smoothstep analogue of a clothoid (whose κ is linear in
//! arc length). A turn too small to reach ω rolls in and out at a lower peak rate.
//! `roll_in_s = 0` gives classical circular-arc fillets: then p̈ jumps by v²/R at each
//! tangent point (ṗ stays continuous).
//!
//! **Exactness.** ṗ = v[cos θ, sin θ] and p̈ = v·θ̇[−sin θ, cos θ] are closed forms. On arcs
//! and straights so is p. In a roll-in or roll-out θ is a quartic in time and p = p₀ +
//! v∫[cos θ, sin θ] has no elementary antiderivative, so it is evaluated by 16-point
//! Gauss–Legendre quadrature, exact for polynomials of degree ≤ 31 and, for these integrands
//! (θ varies by less than π/2 over a roll-in), exact to rounding: the tests check it against
//! the derivative and the continuity at every join to 1e-9 m. Sampling allocates nothing and
//! costs a binary search plus, inside a roll-in, 16 sin/cos pairs.
//!
//! **Geometry.** A turn is symmetric about the corner's bisector, so it starts and ends the
//! same tangent distance d from the corner; d follows from the turn's own displacement
//! (X, Y) in the entry frame, d = X − Y·cot δ for a heading change δ (for a circular arc
//! this is R·tan(δ/2)). Every straight starts exactly on its leg; each leg must be long
//! enough for the turns at both its ends.
//!
//! **Altitude** is a function of time (see [`super::vertical`]): each waypoint's altitude is
//! a knot at the waypoint's closest pass (a turn's midpoint), the altitude is linear between
//! knots, and each rate change is blended over a window whose peak vertical acceleration is
//! `vertical_accel_mps2` (narrowed, with a higher peak, where the legs are too short).
//!
//! **Time.** Without `loop`, t = 0 is at the first waypoint heading for the second, and
//! after the last waypoint the path continues straight and level along the last leg, for
//! ever. With `loop = true` the polyline closes back to the first waypoint and repeats with
//! period P; t = 0 is the closest pass of the first waypoint (the middle of its turn).

use std::sync::{Arc, OnceLock};

use serde::{Deserialize, Serialize};

use super::vertical::{self, Knot};
use super::{BuildError, Reference};
use crate::control::Vec3;
use skein_sitl::aircraft::GRAVITY_MPS2;

type Vec2 = nalgebra::Vector2<f64>;

/// The `[trajectory]` fields of `kind = "waypoints"`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WaypointsSpec {
    /// The waypoints, NEU metres, in flying order: at least 2, or 3 with `loop`. Messages
    /// number them from 1, as they do vehicles.
    pub waypoints: Vec<[f64; 3]>,
    /// Horizontal ground speed, m/s, held everywhere (|ṗ| = √(v² + ż²) while climbing).
    pub speed_mps: f64,
    /// The smallest turn radius R, m. Default v²/(g·tan φ) with φ = `turn_bank_deg` (the
    /// coordinated level turn, tan φ = v²/(R·g)).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turn_radius_m: Option<f64>,
    /// The bank the turns are planned for when `turn_radius_m` is not given, degrees
    /// (default 30).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub turn_bank_deg: Option<f64>,
    /// Roll-in (and roll-out) time of each turn, s (default 3). 0 gives circular fillets,
    /// whose p̈ jumps at the tangent points.
    #[serde(default = "default_roll_in")]
    pub roll_in_s: f64,
    /// Peak vertical acceleration of the altitude blends, m/s² (default 1).
    #[serde(default = "super::default_vertical_accel")]
    pub vertical_accel_mps2: f64,
    /// After the last waypoint: `false` (default) flies on straight and level along the last
    /// leg; `true` turns back to the first waypoint and repeats.
    #[serde(default, rename = "loop")]
    pub looped: bool,
}

fn default_roll_in() -> f64 {
    3.0
}

/// The bank turns are planned for by default, degrees.
pub const DEFAULT_TURN_BANK_DEG: f64 = 30.0;

/// How the heading changes along a piece.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Shape {
    Straight,
    /// θ̇ = ω.
    Arc,
    /// θ̇ = ω·s(u), u = τ/T.
    RollIn,
    /// θ̇ = ω·(1 − s(u)).
    RollOut,
}

/// One piece of the horizontal path.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece {
    /// Lap time at its start, s.
    t0_s: f64,
    /// +∞ for the straight after the last waypoint.
    duration_s: f64,
    start_m: Vec2,
    heading_rad: f64,
    shape: Shape,
    /// ω, rad/s, positive turning right (clockwise seen from above).
    rate_rps: f64,
}

impl Piece {
    /// θ and θ̇ at τ seconds into the piece.
    #[inline]
    fn heading(&self, tau_s: f64) -> (f64, f64) {
        let (w, big_t) = (self.rate_rps, self.duration_s);
        match self.shape {
            Shape::Straight => (self.heading_rad, 0.0),
            Shape::Arc => (self.heading_rad + w * tau_s, w),
            Shape::RollIn => {
                let (s, big_s, _) = vertical::smoothstep(tau_s / big_t);
                (self.heading_rad + w * big_t * big_s, w * s)
            }
            Shape::RollOut => {
                let u = tau_s / big_t;
                let (s, big_s, _) = vertical::smoothstep(u);
                (self.heading_rad + w * big_t * (u - big_s), w * (1.0 - s))
            }
        }
    }

    /// Horizontal position, θ and θ̇ at τ seconds into the piece, at ground speed `v`.
    #[inline]
    fn eval(&self, tau_s: f64, v: f64) -> (Vec2, f64, f64) {
        let (theta, rate) = self.heading(tau_s);
        let pos = match self.shape {
            Shape::Straight => self.start_m + v * tau_s * dir(self.heading_rad),
            // p = p₀ + (v/ω)[sin θ − sin θ₀, cos θ₀ − cos θ], as a chord of length
            // (2v/ω)·sin(ωτ/2) along the mean heading (no cancellation for small τ).
            Shape::Arc => {
                let half = 0.5 * self.rate_rps * tau_s;
                let chord = if half == 0.0 {
                    v * tau_s
                } else {
                    2.0 * v / self.rate_rps * half.sin()
                };
                self.start_m + chord * dir(self.heading_rad + half)
            }
            Shape::RollIn | Shape::RollOut => {
                let mut sum = Vec2::zeros();
                for &(x, w) in gauss_legendre() {
                    sum += w * dir(self.heading(0.5 * tau_s * (1.0 + x)).0);
                }
                self.start_m + 0.5 * v * tau_s * sum
            }
        };
        (pos, theta, rate)
    }

    fn end(&self, v: f64) -> (Vec2, f64) {
        let (p, theta, _) = self.eval(self.duration_s, v);
        (p, theta)
    }
}

/// The unit vector of heading θ in (north, east).
#[inline]
fn dir(theta_rad: f64) -> Vec2 {
    let (s, c) = theta_rad.sin_cos();
    Vec2::new(c, s)
}

const GL_POINTS: usize = 16;

/// Nodes and weights of the 16-point Gauss–Legendre rule on [−1, 1], by Newton's method on
/// the Legendre polynomial P₁₆ (computed once).
fn gauss_legendre() -> &'static [(f64, f64); GL_POINTS] {
    static RULE: OnceLock<[(f64, f64); GL_POINTS]> = OnceLock::new();
    RULE.get_or_init(|| {
        let n = GL_POINTS;
        // P_n(x) and P_n'(x) by the three-term recurrence.
        let legendre = |x: f64| {
            let (mut p0, mut p1) = (1.0, x);
            for j in 2..=n {
                let jf = j as f64;
                let p2 = ((2.0 * jf - 1.0) * x * p1 - (jf - 1.0) * p0) / jf;
                p0 = p1;
                p1 = p2;
            }
            (p1, n as f64 * (x * p1 - p0) / (x * x - 1.0))
        };
        let mut rule = [(0.0, 0.0); GL_POINTS];
        for (i, node) in rule.iter_mut().enumerate() {
            let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
            for _ in 0..100 {
                let (p, dp) = legendre(x);
                let step = p / dp;
                x -= step;
                if step.abs() < 1e-16 {
                    break;
                }
            }
            let (_, dp) = legendre(x);
            *node = (x, 2.0 / ((1.0 - x * x) * dp * dp));
        }
        rule
    })
}

/// A turn's pieces (shape, ω, duration), in the order flown.
#[derive(Debug, Clone, Copy, PartialEq)]
struct TurnPlan {
    pieces: [(Shape, f64, f64); 3],
    n: usize,
    duration_s: f64,
    /// Distance from the corner to where the turn starts (and ends), m.
    tangent_m: f64,
}

/// Below this heading change a corner is flown straight through.
const MIN_TURN_RAD: f64 = 1e-9;

/// Plans a turn of δ = `delta_rad` (positive right) at ground speed `v` with minimum
/// radius `radius_m` and roll-in time `roll_in_s`; `None` for no turn.
fn plan_turn(delta_rad: f64, v: f64, radius_m: f64, roll_in_s: f64) -> Option<TurnPlan> {
    if delta_rad.abs() < MIN_TURN_RAD {
        return None;
    }
    let omega = delta_rad.signum() * v / radius_m;
    let mut pieces = [(Shape::Straight, 0.0, 0.0); 3];
    let n = if roll_in_s == 0.0 {
        pieces[0] = (Shape::Arc, omega, delta_rad / omega);
        1
    } else if omega.abs() * roll_in_s >= delta_rad.abs() {
        // Rolling in and out turns ω·T in all: reach only δ/T.
        let peak = delta_rad / roll_in_s;
        pieces[0] = (Shape::RollIn, peak, roll_in_s);
        pieces[1] = (Shape::RollOut, peak, roll_in_s);
        2
    } else {
        let hold = (delta_rad - omega * roll_in_s) / omega;
        pieces[0] = (Shape::RollIn, omega, roll_in_s);
        pieces[1] = (Shape::Arc, omega, hold);
        pieces[2] = (Shape::RollOut, omega, roll_in_s);
        3
    };
    // The turn's displacement (X, Y) from the origin heading north (x forward, y right).
    let mut start = Vec2::zeros();
    let mut heading = 0.0;
    let mut duration = 0.0;
    for &(shape, rate, dur) in &pieces[..n] {
        let p = Piece {
            t0_s: 0.0,
            duration_s: dur,
            start_m: start,
            heading_rad: heading,
            shape,
            rate_rps: rate,
        };
        (start, heading) = p.end(v);
        duration += dur;
    }
    // The exit line through (X, Y) with direction (cos δ, sin δ) meets the entry line y = 0
    // at x = X − Y·cos δ/sin δ: the corner.
    let tangent_m = start.x - start.y * delta_rad.cos() / delta_rad.sin();
    Some(TurnPlan {
        pieces,
        n,
        duration_s: duration,
        tangent_m,
    })
}

/// A built waypoint path. Cheap to share: [`super::Trajectory`] holds it behind an `Arc`.
#[derive(Clone, PartialEq)]
pub struct WaypointPath {
    spec: WaypointsSpec,
    speed_mps: f64,
    turn_radius_m: f64,
    /// Sorted by `t0_s`, the first at lap time 0.
    pieces: Vec<Piece>,
    knots: Vec<Knot>,
    /// (lap time, waypoint index from 0) of each waypoint's closest pass, sorted.
    passes: Vec<(f64, usize)>,
    /// The lap period P with `loop`.
    period_s: Option<f64>,
    /// The lap time at t = 0.
    origin_s: f64,
}

impl std::fmt::Debug for WaypointPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("WaypointPath")
            .field("waypoints", &self.spec.waypoints)
            .field("speed_mps", &self.speed_mps)
            .field("turn_radius_m", &self.turn_radius_m)
            .field("roll_in_s", &self.spec.roll_in_s)
            .field("loop", &self.period_s.is_some())
            .field("pieces", &self.pieces.len())
            .finish()
    }
}

/// A leg between consecutive waypoints, horizontally.
struct Leg {
    from: Vec2,
    dir: Vec2,
    heading_rad: f64,
    length_m: f64,
}

impl WaypointsSpec {
    pub(super) fn build(&self) -> Result<Arc<WaypointPath>, BuildError> {
        let wp = |k: usize| format!("waypoints[{}]", k + 1);
        let n = self.waypoints.len();
        let least = if self.looped { 3 } else { 2 };
        if n < least {
            return Err(BuildError::at(
                "waypoints",
                format!(
                    "has {n} waypoint(s); {}a path needs at least {least}",
                    if self.looped { "with `loop`, " } else { "" }
                ),
            ));
        }
        for (k, p) in self.waypoints.iter().enumerate() {
            if let Some(x) = p.iter().find(|x| !x.is_finite()) {
                return Err(BuildError::at(wp(k), format!("{x} is not a finite number")));
            }
        }
        let positive = |name: &str, x: f64| {
            if x.is_finite() && x > 0.0 {
                Ok(x)
            } else {
                Err(BuildError::at(name, format!("{x} must be a finite number > 0")))
            }
        };
        let v = positive("speed_mps", self.speed_mps)?;
        let accel = positive("vertical_accel_mps2", self.vertical_accel_mps2)?;
        if !(self.roll_in_s.is_finite() && self.roll_in_s >= 0.0) {
            return Err(BuildError::at(
                "roll_in_s",
                format!("{} must be ≥ 0", self.roll_in_s),
            ));
        }
        let radius = match (self.turn_radius_m, self.turn_bank_deg) {
            (Some(_), Some(_)) => {
                return Err(BuildError::at(
                    "turn_bank_deg",
                    "give `turn_radius_m` or `turn_bank_deg`, not both",
                ))
            }
            (Some(r), None) => positive("turn_radius_m", r)?,
            (None, bank) => {
                let bank = bank.unwrap_or(DEFAULT_TURN_BANK_DEG);
                if !(bank.is_finite() && bank > 0.0 && bank < 90.0) {
                    return Err(BuildError::at(
                        "turn_bank_deg",
                        format!("{bank}° must lie in (0°, 90°)"),
                    ));
                }
                // Coordinated level turn: tan φ = v²/(R·g).
                v * v / (GRAVITY_MPS2 * bank.to_radians().tan())
            }
        };

        let horizontal = |k: usize| Vec2::new(self.waypoints[k][0], self.waypoints[k][1]);
        let n_legs = if self.looped { n } else { n - 1 };
        let mut legs = Vec::with_capacity(n_legs);
        for k in 0..n_legs {
            let (a, b) = (horizontal(k), horizontal((k + 1) % n));
            let d = b - a;
            let length_m = d.norm();
            if length_m < 1e-6 {
                return Err(BuildError::at(
                    wp((k + 1) % n),
                    format!(
                        "lies at the same horizontal position as {}: a fixed-wing needs a horizontal leg between them",
                        wp(k)
                    ),
                ));
            }
            legs.push(Leg {
                from: a,
                dir: d / length_m,
                heading_rad: d.y.atan2(d.x),
                length_m,
            });
        }
        // The turn at each waypoint, between the leg arriving and the leg leaving.
        let mut turns: Vec<Option<TurnPlan>> = vec![None; n];
        for (k, turn) in turns.iter_mut().enumerate() {
            let corner = self.looped || (1..n - 1).contains(&k);
            if !corner {
                continue;
            }
            let (inbound, outbound) = (&legs[(k + n_legs - 1) % n_legs], &legs[k % n_legs]);
            let delta = wrap_pi(outbound.heading_rad - inbound.heading_rad);
            if delta.abs() > std::f64::consts::PI - 1e-3 {
                return Err(BuildError::at(
                    wp(k),
                    "the path doubles back on itself here (a 180° turn has no corner to round); add a waypoint to one side",
                ));
            }
            *turn = plan_turn(delta, v, radius, self.roll_in_s);
        }
        let tangent = |k: usize| turns[k].map_or(0.0, |t| t.tangent_m);
        for (k, leg) in legs.iter().enumerate() {
            let end = (k + 1) % n;
            let need = tangent(k) + tangent(end);
            if need > leg.length_m * (1.0 + 1e-12) {
                return Err(BuildError::at(
                    wp(end),
                    format!(
                        "the leg from {} is {:.1} m long, but the turns at its ends take {:.1} m and {:.1} m of it \
                         (turn radius {:.1} m, roll-in {} s); move the waypoints apart, or lower turn_radius_m or roll_in_s",
                        wp(k),
                        leg.length_m,
                        tangent(k),
                        tangent(end),
                        radius,
                        self.roll_in_s
                    ),
                ));
            }
        }

        // The pieces of one lap, from the first waypoint (or, for a loop, from the end of
        // its turn) on.
        let mut pieces = Vec::new();
        let mut passes = Vec::with_capacity(n + 1);
        let mut t = 0.0;
        if !self.looped {
            passes.push((0.0, 0));
        }
        for (k, leg) in legs.iter().enumerate() {
            let end = (k + 1) % n;
            let start_m = leg.from + leg.dir * tangent(k);
            let straight = (leg.length_m - tangent(k) - tangent(end)).max(0.0);
            let last = !self.looped && k + 1 == n_legs;
            if last {
                pieces.push(Piece {
                    t0_s: t,
                    duration_s: f64::INFINITY,
                    start_m,
                    heading_rad: leg.heading_rad,
                    shape: Shape::Straight,
                    rate_rps: 0.0,
                });
                passes.push((t + straight / v, end));
                break;
            }
            if straight > 0.0 {
                pieces.push(Piece {
                    t0_s: t,
                    duration_s: straight / v,
                    start_m,
                    heading_rad: leg.heading_rad,
                    shape: Shape::Straight,
                    rate_rps: 0.0,
                });
                t += straight / v;
            }
            match turns[end] {
                None => passes.push((t, end)),
                Some(plan) => {
                    passes.push((t + 0.5 * plan.duration_s, end));
                    let mut start = horizontal(end) - leg.dir * plan.tangent_m;
                    let mut heading = leg.heading_rad;
                    for &(shape, rate, dur) in &plan.pieces[..plan.n] {
                        let p = Piece {
                            t0_s: t,
                            duration_s: dur,
                            start_m: start,
                            heading_rad: heading,
                            shape,
                            rate_rps: rate,
                        };
                        (start, heading) = p.end(v);
                        pieces.push(p);
                        t += dur;
                    }
                }
            }
        }
        let period_s = self.looped.then_some(t);
        let origin_s = if self.looped { passes[n - 1].0 } else { 0.0 };
        let z = |k: usize| self.waypoints[k][2];
        let knots = if let Some(period) = period_s {
            // Periodic: the knots of one lap, with the neighbours across the lap's ends.
            let time = |j: isize| {
                let m = n as isize;
                passes[j.rem_euclid(m) as usize].0 + period * j.div_euclid(m) as f64
            };
            let height = |j: isize| z(passes[j.rem_euclid(n as isize) as usize].1);
            let rate = |j: isize| (height(j + 1) - height(j)) / (time(j + 1) - time(j));
            let knot = |j: isize, shift: f64| {
                let (before, after) = (rate(j - 1), rate(j));
                let half_window_s = vertical::half_window_for(after - before, accel)
                    .min(0.5 * (time(j) - time(j - 1)))
                    .min(0.5 * (time(j + 1) - time(j)));
                Knot {
                    t_s: time(j) + shift,
                    z_m: height(j),
                    rate_before_mps: before,
                    rate_after_mps: after,
                    half_window_s,
                }
            };
            let m = n as isize;
            std::iter::once(knot(m - 1, -period))
                .chain((0..m).map(|j| knot(j, 0.0)))
                .chain(std::iter::once(knot(0, period)))
                .collect()
        } else {
            let m = passes.len();
            let rate = |j: usize| (z(passes[j + 1].1) - z(passes[j].1)) / (passes[j + 1].0 - passes[j].0);
            (0..m)
                .map(|j| {
                    let before = if j == 0 { rate(0) } else { rate(j - 1) };
                    let after = if j + 1 == m { 0.0 } else { rate(j) };
                    let mut half_window_s = if j == 0 {
                        0.0
                    } else {
                        vertical::half_window_for(after - before, accel)
                            .min(0.5 * (passes[j].0 - passes[j - 1].0))
                    };
                    if j + 1 < m {
                        half_window_s = half_window_s.min(0.5 * (passes[j + 1].0 - passes[j].0));
                    }
                    Knot {
                        t_s: passes[j].0,
                        z_m: z(passes[j].1),
                        rate_before_mps: before,
                        rate_after_mps: after,
                        half_window_s,
                    }
                })
                .collect()
        };
        // Pushed in time order; `origin_s` and the knots index that order.
        debug_assert!(passes.is_sorted_by(|a, b| a.0 <= b.0));
        Ok(Arc::new(WaypointPath {
            spec: self.clone(),
            speed_mps: v,
            turn_radius_m: radius,
            pieces,
            knots,
            passes,
            period_s,
            origin_s,
        }))
    }
}

/// An angle wrapped into (−π, π].
fn wrap_pi(a: f64) -> f64 {
    let w = (a + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    if w <= -std::f64::consts::PI {
        w + std::f64::consts::TAU
    } else {
        w
    }
}

impl WaypointPath {
    /// The fields it was built from.
    pub fn spec(&self) -> &WaypointsSpec {
        &self.spec
    }

    /// The smallest turn radius R, m: the horizontal curvature never exceeds 1/R.
    pub fn turn_radius_m(&self) -> f64 {
        self.turn_radius_m
    }

    /// The lap period P, s, with `loop`.
    pub fn period_s(&self) -> Option<f64> {
        self.period_s
    }

    /// Lap time of mission time `t_s`.
    #[inline]
    fn lap_s(&self, t_s: f64) -> f64 {
        match self.period_s {
            Some(p) => (t_s + self.origin_s).rem_euclid(p),
            None => t_s,
        }
    }

    /// Mission time in [0, P) (or the lap time itself without `loop`) of lap time `lap_s`.
    fn mission_s(&self, lap_s: f64) -> f64 {
        match self.period_s {
            Some(p) => (lap_s - self.origin_s).rem_euclid(p),
            None => lap_s,
        }
    }

    #[inline]
    pub(super) fn sample(&self, t_s: f64) -> Reference {
        let lap = self.lap_s(t_s);
        let k = self.pieces.partition_point(|p| p.t0_s <= lap).max(1) - 1;
        let piece = &self.pieces[k];
        let tau = (lap - piece.t0_s).clamp(0.0, piece.duration_s);
        let v = self.speed_mps;
        let (pos, theta, rate) = piece.eval(tau, v);
        let (z, z_dot, z_ddot) = vertical::sample(&self.knots, lap);
        let (s, c) = theta.sin_cos();
        Reference {
            pos_neu_m: Vec3::new(pos.x, pos.y, z),
            vel_neu_mps: Vec3::new(v * c, v * s, z_dot),
            acc_neu_mps2: Vec3::new(-v * rate * s, v * rate * c, z_ddot),
        }
    }

    /// The waypoint (from 0) whose closest pass is nearest in time to `t_s`.
    pub fn nearest_waypoint(&self, t_s: f64) -> usize {
        let lap = self.lap_s(t_s);
        let distance = |a: f64| match self.period_s {
            Some(p) => {
                let d = (a - lap).rem_euclid(p);
                d.min(p - d)
            }
            None => (a - lap).abs(),
        };
        self.passes
            .iter()
            .min_by(|a, b| distance(a.0).total_cmp(&distance(b.0)))
            .map_or(0, |p| p.1)
    }

    /// The span of mission time that holds every distinct condition: one lap with `loop`,
    /// else until the last altitude blend ends (straight and level after it), s.
    pub fn span_s(&self) -> f64 {
        match self.period_s {
            Some(p) => p,
            None => {
                let last_piece = self.pieces.last().map_or(0.0, |p| p.t0_s);
                let last_knot = self.knots.last().map_or(0.0, |k| k.t_s + k.half_window_s);
                last_piece.max(last_knot)
            }
        }
    }

    /// Mission times where the path changes character: piece joins and the altitude blends'
    /// edges and centres.
    pub fn breakpoints(&self) -> Vec<f64> {
        let laps = self.pieces.iter().map(|p| p.t0_s).chain(
            self.knots
                .iter()
                .flat_map(|k| [k.t_s - k.half_window_s, k.t_s, k.t_s + k.half_window_s]),
        );
        laps.filter(|t| t.is_finite())
            .map(|t| self.mission_s(t))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gauss_legendre_is_exact_to_degree_31() {
        let rule = gauss_legendre();
        let weights: f64 = rule.iter().map(|r| r.1).sum();
        assert!((weights - 2.0).abs() < 1e-14);
        for deg in [2, 10, 30] {
            let q: f64 = rule.iter().map(|&(x, w)| w * x.powi(deg)).sum();
            assert!((q - 2.0 / (deg as f64 + 1.0)).abs() < 1e-14, "x^{deg}: {q}");
        }
    }

    #[test]
    fn circular_fillet_tangent_is_r_tan_half_delta() {
        for delta in [0.1, 1.0, -2.0, 3.0] {
            let plan = plan_turn(delta, 50.0, 300.0, 0.0).unwrap();
            let expected = 300.0 * (0.5 * f64::abs(delta)).tan();
            assert!((plan.tangent_m - expected).abs() < 1e-9, "δ = {delta}");
        }
        assert!(plan_turn(0.0, 50.0, 300.0, 3.0).is_none());
    }

    #[test]
    fn roll_in_quadrature_matches_fine_simpson() {
        // A roll-in of 3 s at 0.3 rad/s peak, integrated by composite Simpson with 20 000
        // intervals: the Gauss–Legendre position agrees to 1e-9 m.
        let p = Piece {
            t0_s: 0.0,
            duration_s: 3.0,
            start_m: Vec2::new(10.0, -20.0),
            heading_rad: 0.4,
            shape: Shape::RollIn,
            rate_rps: 0.3,
        };
        let v = 40.0;
        for tau in [0.7, 3.0] {
            let m = 20_000;
            let h = tau / m as f64;
            let mut sum = Vec2::zeros();
            for i in 0..=m {
                let w = if i == 0 || i == m {
                    1.0
                } else if i % 2 == 1 {
                    4.0
                } else {
                    2.0
                };
                sum += w * dir(p.heading(i as f64 * h).0);
            }
            let simpson = p.start_m + v * h / 3.0 * sum;
            assert!((p.eval(tau, v).0 - simpson).norm() < 1e-9, "τ = {tau}");
        }
    }

    /// The altitude passes each waypoint's knot with the documented corner cut Δw·2h·3/32,
    /// and is exactly linear between blends.
    #[test]
    fn altitude_knots_sit_at_the_closest_passes() {
        for looped in [false, true] {
            let spec = WaypointsSpec {
                waypoints: vec![
                    [0.0, 0.0, 100.0],
                    [0.0, 2000.0, 160.0],
                    [1500.0, 2500.0, 160.0],
                    [2000.0, 600.0, 90.0],
                ],
                speed_mps: 25.0,
                turn_radius_m: None,
                turn_bank_deg: Some(40.0),
                roll_in_s: 2.0,
                vertical_accel_mps2: 0.5,
                looped,
            };
            let path = spec.build().unwrap();
            for k in &path.knots {
                let t = path.mission_s(k.t_s);
                let z = path.sample(t).pos_neu_m.z;
                let cut = (k.rate_after_mps - k.rate_before_mps) * 2.0 * k.half_window_s * 3.0 / 32.0;
                assert!(
                    (z - (k.z_m + cut)).abs() < 1e-9,
                    "loop {looped}: {z} vs {}",
                    k.z_m
                );
                // Just outside the window, z is on the straight line through the knot.
                let edge = k.half_window_s + 1e-3;
                let after = path.sample(path.mission_s(k.t_s + edge)).pos_neu_m.z;
                assert!((after - (k.z_m + k.rate_after_mps * edge)).abs() < 1e-9);
            }
            // Each waypoint's knot is its closest horizontal pass.
            for &(lap, w) in &path.passes {
                let p = path.sample(path.mission_s(lap)).pos_neu_m;
                let corner = Vec2::new(spec.waypoints[w][0], spec.waypoints[w][1]);
                let near = |dt: f64| {
                    let q = path.sample(path.mission_s(lap + dt)).pos_neu_m;
                    (Vec2::new(q.x, q.y) - corner).norm()
                };
                let d = (Vec2::new(p.x, p.y) - corner).norm();
                assert!(d <= near(-0.5) && d <= near(0.5), "waypoint {w}: {d}");
            }
        }
    }

    #[test]
    fn wrap_pi_is_half_open() {
        assert!((wrap_pi(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
        assert!((wrap_pi(-0.5) + 0.5).abs() < 1e-15);
        assert!((wrap_pi(7.0) - (7.0 - std::f64::consts::TAU)).abs() < 1e-12);
    }
}
