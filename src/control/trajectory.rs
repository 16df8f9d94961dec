//! The formation centre's desired path p_o^d(t) with analytic ṗ and p̈, and each vehicle's
//! reference p_i^d = p_o^d + p_i^F (paper §II.B).
//!
//! Kinds (`[trajectory] kind = …`, fields in [`TrajectorySpec`]):
//! - `line`: p = p₀ + v·t (the paper's [0, 100t, 500]).
//! - `circle`: a horizontal circle, or a helix with `climb_mps`.
//! - `climb`: a straight track at constant ground speed, level → steady climb or descent →
//!   level, the rate changes blended so that p is C² ([`climb`], [`vertical`]).
//! - `waypoints`: a 3-D polyline at constant ground speed with curvature-limited turns whose
//!   turn rate rolls in smoothly, and blended altitude changes ([`waypoints`]).
//!
//! The controller feeds p̈ forward (Y = ε − p̈ᵈ − γ̇_v, PAPER.md), so every kind keeps p and
//! ṗ continuous and p̈ bounded and, except for `roll_in_s = 0` fillets, continuous.
//!
//! **Spec and path.** [`TrajectorySpec`] is the TOML schema; [`TrajectorySpec::build`]
//! checks it (errors name the sub-field) and precomputes what sampling needs, giving a
//! [`Trajectory`]. A `Trajectory` is cheap to clone (a waypoint path is shared behind an
//! `Arc`), so schedules can hold and switch several, and [`Trajectory::sample`] allocates
//! nothing.
//!
//! **Time.** `sample` is defined for every t: any t ≥ 0 (the paths continue for ever, see
//! each kind), and t < 0 (or NaN) holds the t = 0 sample — position, velocity and
//! acceleration of the start — so a reference asked for before mission time zero waits at
//! the start.
//!
//! **Feasibility.** [`feasibility`] checks a path against the airframe's envelope: thrust,
//! lift, C_L, bank and pitch needed along it, by inverting Eq. (3).

mod climb;
pub mod feasibility;
mod vertical;
mod waypoints;

use std::sync::Arc;

use super::Vec3;
use serde::{Deserialize, Serialize};

pub use climb::{ClimbPath, ClimbSpec};
pub use feasibility::{FlightEnvelope, Infeasibility, Limit, Slot};
pub use waypoints::{WaypointPath, WaypointsSpec, DEFAULT_TURN_BANK_DEG};

/// Desired position, velocity and acceleration at one instant, NEU.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    pub pos_neu_m: Vec3,
    pub vel_neu_mps: Vec3,
    pub acc_neu_mps2: Vec3,
}

impl Reference {
    /// p_i^d = p_o^d + p_i^F for a constant offset.
    pub fn offset_by(&self, offset_neu_m: &Vec3) -> Reference {
        Reference {
            pos_neu_m: self.pos_neu_m + offset_neu_m,
            ..*self
        }
    }
}

/// The `[trajectory]` table as written. Every variant rejects unknown fields.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum TrajectorySpec {
    /// p(t) = start + v·t.
    Line {
        /// p(0), NEU m.
        start_m: [f64; 3],
        /// v, NEU m/s.
        velocity_mps: [f64; 3],
    },
    /// A horizontal circle (or helix with `climb_mps`), flown clockwise seen from above
    /// when `clockwise` (a right turn, positive bank), else counter-clockwise.
    Circle {
        /// Centre at t = 0, NEU m.
        centre_m: [f64; 3],
        radius_m: f64,
        /// Horizontal speed, m/s.
        speed_mps: f64,
        /// Angle of p(0) about the centre, from north towards east, rad (default 0).
        #[serde(default)]
        phase_rad: f64,
        /// Default true.
        #[serde(default = "default_true")]
        clockwise: bool,
        /// Vertical speed, m/s (default 0).
        #[serde(default)]
        climb_mps: f64,
    },
    /// Level → climb or descent → level along a straight track.
    Climb(ClimbSpec),
    /// A polyline of waypoints with smooth turns.
    Waypoints(WaypointsSpec),
}

fn default_true() -> bool {
    true
}

/// Default peak vertical acceleration of the altitude blends, m/s² (about 0.1 g).
pub(crate) fn default_vertical_accel() -> f64 {
    1.0
}

/// Why a trajectory spec does not describe a path: the sub-field of `[trajectory]` (empty
/// for the table as a whole) and the reason.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{reason}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
pub struct BuildError {
    pub field: String,
    pub reason: String,
}

impl BuildError {
    fn at(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl TrajectorySpec {
    /// Checks the spec and precomputes the path.
    pub fn build(&self) -> Result<Trajectory, BuildError> {
        let finite = |name: &str, xs: &[f64]| match xs.iter().position(|x| !x.is_finite()) {
            Some(k) if xs.len() > 1 => Err(BuildError::at(
                format!("{name}[{k}]"),
                format!("{} is not a finite number", xs[k]),
            )),
            Some(_) => Err(BuildError::at(name, format!("{} is not a finite number", xs[0]))),
            None => Ok(()),
        };
        match *self {
            TrajectorySpec::Line {
                start_m,
                velocity_mps,
            } => {
                finite("start_m", &start_m)?;
                finite("velocity_mps", &velocity_mps)?;
                Ok(Trajectory::Line {
                    start_m,
                    velocity_mps,
                })
            }
            TrajectorySpec::Circle {
                centre_m,
                radius_m,
                speed_mps,
                phase_rad,
                clockwise,
                climb_mps,
            } => {
                finite("centre_m", &centre_m)?;
                finite("radius_m", &[radius_m])?;
                finite("speed_mps", &[speed_mps])?;
                finite("phase_rad", &[phase_rad])?;
                finite("climb_mps", &[climb_mps])?;
                if radius_m <= 0.0 {
                    return Err(BuildError::at("radius_m", format!("{radius_m} must be > 0")));
                }
                if speed_mps <= 0.0 {
                    return Err(BuildError::at("speed_mps", format!("{speed_mps} must be > 0")));
                }
                Ok(Trajectory::Circle {
                    centre_m,
                    radius_m,
                    speed_mps,
                    phase_rad,
                    clockwise,
                    climb_mps,
                })
            }
            TrajectorySpec::Climb(ref c) => c.build().map(Trajectory::Climb),
            TrajectorySpec::Waypoints(ref w) => w.build().map(Trajectory::Waypoints),
        }
    }
}

/// A centre path, ready to sample. Build one from a [`TrajectorySpec`] (or deserialize it,
/// which builds it); construct `Line` and `Circle` directly if you like.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "TrajectorySpec", into = "TrajectorySpec")]
pub enum Trajectory {
    /// p(t) = start + v·t (the paper's [0, 100t, 500]).
    Line {
        start_m: [f64; 3],
        velocity_mps: [f64; 3],
    },
    /// See [`TrajectorySpec::Circle`].
    Circle {
        centre_m: [f64; 3],
        radius_m: f64,
        speed_mps: f64,
        phase_rad: f64,
        clockwise: bool,
        climb_mps: f64,
    },
    Climb(ClimbPath),
    Waypoints(Arc<WaypointPath>),
}

impl TryFrom<TrajectorySpec> for Trajectory {
    type Error = BuildError;
    fn try_from(spec: TrajectorySpec) -> Result<Self, BuildError> {
        spec.build()
    }
}

impl From<Trajectory> for TrajectorySpec {
    fn from(t: Trajectory) -> Self {
        match t {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => TrajectorySpec::Line {
                start_m,
                velocity_mps,
            },
            Trajectory::Circle {
                centre_m,
                radius_m,
                speed_mps,
                phase_rad,
                clockwise,
                climb_mps,
            } => TrajectorySpec::Circle {
                centre_m,
                radius_m,
                speed_mps,
                phase_rad,
                clockwise,
                climb_mps,
            },
            Trajectory::Climb(c) => TrajectorySpec::Climb(*c.spec()),
            Trajectory::Waypoints(w) => TrajectorySpec::Waypoints(w.spec().clone()),
        }
    }
}

impl Trajectory {
    /// p_o^d(t), ṗ_o^d(t) and p̈_o^d(t); t < 0 (and NaN) hold the t = 0 sample.
    #[inline]
    pub fn sample(&self, t_s: f64) -> Reference {
        // `max` maps NaN to 0 too.
        let t_s = t_s.max(0.0);
        match self {
            Trajectory::Line {
                start_m,
                velocity_mps,
            } => {
                let v = Vec3::from(*velocity_mps);
                Reference {
                    pos_neu_m: Vec3::from(*start_m) + v * t_s,
                    vel_neu_mps: v,
                    acc_neu_mps2: Vec3::zeros(),
                }
            }
            &Trajectory::Circle {
                centre_m,
                radius_m,
                speed_mps,
                phase_rad,
                clockwise,
                climb_mps,
            } => {
                // Angle measured from north towards east: clockwise seen from above is
                // increasing angle in the (north, east) plane.
                let dir = if clockwise { 1.0 } else { -1.0 };
                let omega = dir * speed_mps / radius_m;
                let a = phase_rad + omega * t_s;
                let (s, c) = a.sin_cos();
                Reference {
                    pos_neu_m: Vec3::from(centre_m) + Vec3::new(radius_m * c, radius_m * s, climb_mps * t_s),
                    vel_neu_mps: Vec3::new(-radius_m * omega * s, radius_m * omega * c, climb_mps),
                    acc_neu_mps2: Vec3::new(
                        -radius_m * omega * omega * c,
                        -radius_m * omega * omega * s,
                        0.0,
                    ),
                }
            }
            Trajectory::Climb(c) => c.sample(t_s),
            Trajectory::Waypoints(w) => w.sample(t_s),
        }
    }

    /// The kind's name as written in `[trajectory] kind`.
    pub fn kind_name(&self) -> &'static str {
        match self {
            Trajectory::Line { .. } => "line",
            Trajectory::Circle { .. } => "circle",
            Trajectory::Climb(_) => "climb",
            Trajectory::Waypoints(_) => "waypoints",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> TrajectorySpec {
        toml::from_str(text).unwrap_or_else(|e| panic!("{e}"))
    }

    fn build(text: &str) -> Trajectory {
        spec(text).build().unwrap_or_else(|e| panic!("{e}"))
    }

    fn climb() -> Trajectory {
        build(
            r#"
            kind = "climb"
            start_m = [0.0, 0.0, 500.0]
            heading_deg = 90.0
            speed_mps = 100.0
            end_altitude_m = 700.0
            climb_rate_mps = 5.0
            climb_start_s = 10.0
            "#,
        )
    }

    /// Open: four waypoints, a left turn, a climbing right turn, a descending leg, then
    /// straight on. Looped: a quadrilateral flown with four left turns, climbing and
    /// descending.
    fn waypoints(roll_in_s: f64, looped: bool) -> Trajectory {
        let points = if looped {
            "[[0, 0, 500], [0, 6000, 500], [4000, 7000, 600], [5000, 1000, 550]]"
        } else {
            "[[0, 0, 500], [0, 3000, 500], [2500, 4500, 650], [3000, 8000, 550]]"
        };
        build(&format!(
            r#"
            kind = "waypoints"
            waypoints = {points}
            speed_mps = 100.0
            turn_radius_m = 800.0
            roll_in_s = {roll_in_s}
            loop = {looped}
            "#
        ))
    }

    fn all_paths() -> Vec<Trajectory> {
        vec![
            Trajectory::Line {
                start_m: [0.0, 0.0, 500.0],
                velocity_mps: [0.0, 100.0, 0.0],
            },
            Trajectory::Circle {
                centre_m: [10.0, -5.0, 100.0],
                radius_m: 300.0,
                speed_mps: 25.0,
                phase_rad: 0.3,
                clockwise: false,
                climb_mps: 1.5,
            },
            climb(),
            waypoints(3.0, false),
            waypoints(3.0, true),
            waypoints(0.0, false),
        ]
    }

    /// Where p̈ may jump: the tangent points of `roll_in_s = 0` fillets.
    fn has_acc_jumps(p: &Trajectory) -> bool {
        matches!(p, Trajectory::Waypoints(w) if w.spec().roll_in_s == 0.0)
    }

    /// ṗ and p̈ match central differences of p, densely along each path (for fillets,
    /// away from their tangent points, where p̈ jumps as documented).
    #[test]
    fn derivatives_match_central_differences() {
        let h = 1e-4;
        for p in all_paths() {
            let mut t = h;
            // Past the end of the open paths' last blend, and over a whole lap of the loop.
            while t < 260.0 {
                let r = p.sample(t);
                let (a, b) = (p.sample(t - h), p.sample(t + h));
                let vel = (b.pos_neu_m - a.pos_neu_m) / (2.0 * h);
                let acc = (b.vel_neu_mps - a.vel_neu_mps) / (2.0 * h);
                assert!(
                    (vel - r.vel_neu_mps).norm() < 1e-5,
                    "{} t = {t}: ṗ {:?} vs {vel:?}",
                    p.kind_name(),
                    r.vel_neu_mps
                );
                let jump = (b.acc_neu_mps2 - a.acc_neu_mps2).norm() > 1e-3;
                if !(has_acc_jumps(&p) && jump) {
                    assert!(
                        (acc - r.acc_neu_mps2).norm() < 1e-5,
                        "{} t = {t}: p̈ {:?} vs {acc:?}",
                        p.kind_name(),
                        r.acc_neu_mps2
                    );
                }
                t += 0.0731;
            }
        }
    }

    /// p and ṗ are continuous everywhere — checked across every piece join and blend edge
    /// of the waypoint and climb paths — and p̈ is too, except at fillet tangent points.
    #[test]
    fn position_and_velocity_are_continuous_across_joins() {
        let eps = 1e-7;
        for p in all_paths() {
            let joins = match &p {
                Trajectory::Waypoints(w) => w.breakpoints(),
                Trajectory::Climb(c) => c.breakpoints().collect(),
                _ => vec![1.0, 50.0],
            };
            assert!(!joins.is_empty());
            for t in joins.into_iter().filter(|t| *t > eps) {
                let (a, b) = (p.sample(t - eps), p.sample(t + eps));
                let dp = (b.pos_neu_m - a.pos_neu_m - a.vel_neu_mps * 2.0 * eps).norm();
                assert!(dp < 1e-9, "{} p jumps by {dp} at t = {t}", p.kind_name());
                let dv = (b.vel_neu_mps - a.vel_neu_mps).norm();
                assert!(dv < 1e-5, "{} ṗ jumps by {dv} at t = {t}", p.kind_name());
                if !has_acc_jumps(&p) {
                    let da = (b.acc_neu_mps2 - a.acc_neu_mps2).norm();
                    assert!(da < 1e-4, "{} p̈ jumps by {da} at t = {t}", p.kind_name());
                }
            }
        }
    }

    #[test]
    fn fillets_jump_in_acceleration_by_v2_over_r_and_smooth_turns_do_not() {
        let jumps = |p: &Trajectory| {
            let mut worst: f64 = 0.0;
            let mut t = 0.0;
            while t < 120.0 {
                let (a, b) = (p.sample(t), p.sample(t + 0.001));
                worst = worst.max((b.acc_neu_mps2 - a.acc_neu_mps2).norm());
                t += 0.001;
            }
            worst
        };
        assert!((jumps(&waypoints(0.0, false)) - 100.0 * 100.0 / 800.0).abs() < 0.1);
        assert!(jumps(&waypoints(3.0, false)) < 0.05);
    }

    /// The horizontal curvature never exceeds 1/R, and the horizontal speed is v exactly.
    #[test]
    fn waypoint_turns_respect_the_minimum_radius_at_constant_speed() {
        for p in [waypoints(3.0, false), waypoints(0.0, true), waypoints(3.0, true)] {
            let Trajectory::Waypoints(w) = &p else {
                unreachable!()
            };
            let mut worst: f64 = 0.0;
            let mut t = 0.0;
            while t < w.span_s() + 50.0 {
                let r = p.sample(t);
                let (v, a) = (r.vel_neu_mps, r.acc_neu_mps2);
                let speed_h = v.x.hypot(v.y);
                assert!((speed_h - 100.0).abs() < 1e-9, "t = {t}: {speed_h}");
                let kappa = (v.x * a.y - v.y * a.x).abs() / speed_h.powi(3);
                worst = worst.max(kappa);
                t += 0.05;
            }
            assert!(worst <= 1.0 / 800.0 * (1.0 + 1e-9), "κ = {worst}");
            // And the turns use that radius.
            assert!(worst > 0.999 / 800.0, "κ = {worst}");
        }
    }

    #[test]
    fn waypoint_path_passes_its_waypoints_and_continues_straight() {
        let p = waypoints(3.0, false);
        let Trajectory::Waypoints(w) = &p else {
            unreachable!()
        };
        let start = p.sample(0.0);
        assert!((start.pos_neu_m - Vec3::new(0.0, 0.0, 500.0)).norm() < 1e-9);
        assert!((start.vel_neu_mps - Vec3::new(0.0, 100.0, 0.0)).norm() < 1e-9);
        // The last waypoint is on the final straight: reached exactly, horizontally.
        let last = Vec3::new(3000.0, 8000.0, 550.0);
        let closest = (0..200_000)
            .map(|k| p.sample(k as f64 * 0.001))
            .map(|r| (r.pos_neu_m.xy() - last.xy()).norm())
            .fold(f64::INFINITY, f64::min);
        assert!(closest < 0.1, "closest {closest}");
        // After the last blend: straight and level at the last altitude, on the last leg.
        let far = p.sample(w.span_s() + 100.0);
        assert!((far.pos_neu_m.z - 550.0).abs() < 1e-9);
        assert!(far.acc_neu_mps2.norm() < 1e-12 && far.vel_neu_mps.z.abs() < 1e-12);
        let leg = Vec3::new(500.0, 3500.0, 0.0).normalize() * 100.0;
        assert!((far.vel_neu_mps - leg).norm() < 1e-9);
        let off_leg = (far.pos_neu_m.xy() - last.xy()).perp(&leg.xy().normalize());
        assert!(off_leg.abs() < 1e-6, "{off_leg}");
        // Corner altitudes: the blends cut each corner only slightly, and legs between
        // blends climb linearly through the waypoint altitudes.
        assert_eq!(w.nearest_waypoint(0.0), 0);
        assert_eq!(w.nearest_waypoint(1e6), 3);
    }

    #[test]
    fn loop_is_periodic_and_starts_at_the_first_waypoint() {
        let p = waypoints(3.0, true);
        let Trajectory::Waypoints(w) = &p else {
            unreachable!()
        };
        let period = w.period_s().unwrap();
        for t in [0.0, 13.7, 200.0] {
            let (a, b) = (p.sample(t), p.sample(t + 3.0 * period));
            assert!((a.pos_neu_m - b.pos_neu_m).norm() < 1e-6);
            assert!((a.vel_neu_mps - b.vel_neu_mps).norm() < 1e-9);
        }
        // t = 0 is the closest pass of waypoint 1: the middle of its turn, near it.
        let start = p.sample(0.0).pos_neu_m;
        assert!((start.xy() - Vec3::zeros().xy()).norm() < 800.0, "{start:?}");
        assert_eq!(w.nearest_waypoint(0.0), 0);
        // The lap wraps smoothly.
        let (a, b) = (p.sample(period - 1e-6), p.sample(period + 1e-6));
        assert!((a.pos_neu_m - b.pos_neu_m).norm() < 1e-3);
        assert!((a.acc_neu_mps2 - b.acc_neu_mps2).norm() < 1e-4);
    }

    #[test]
    fn climb_reaches_the_target_altitude_smoothly_at_constant_ground_speed() {
        let p = climb();
        let Trajectory::Climb(c) = &p else { unreachable!() };
        assert_eq!(c.rate_mps(), 5.0);
        // Level before the climb starts, at the start altitude.
        for t in [0.0, 5.0, 10.0] {
            let r = p.sample(t);
            assert!((r.pos_neu_m.z - 500.0).abs() < 1e-12 && r.vel_neu_mps.z == 0.0);
        }
        let mut top_rate: f64 = 0.0;
        let mut top_acc: f64 = 0.0;
        let mut t = 0.0;
        while t < c.end_s() + 20.0 {
            let r = p.sample(t);
            assert!((r.vel_neu_mps.xy() - Vec3::new(0.0, 100.0, 0.0).xy()).norm() < 1e-9);
            assert!(r.pos_neu_m.z >= 500.0 - 1e-9 && r.pos_neu_m.z <= 700.0 + 1e-9);
            top_rate = top_rate.max(r.vel_neu_mps.z);
            top_acc = top_acc.max(r.acc_neu_mps2.z.abs());
            t += 0.01;
        }
        assert!((top_rate - 5.0).abs() < 1e-9);
        // Peak vertical acceleration: the default 1 m/s².
        assert!((top_acc - 1.0).abs() < 1e-3, "{top_acc}");
        let end = p.sample(c.end_s() + 1.0);
        assert!((end.pos_neu_m.z - 700.0).abs() < 1e-9 && end.vel_neu_mps.z.abs() < 1e-12);
        // Δz / w = 40 s of climbing plus one blend: the level-off ends at 10 + 7.5 + 40.
        assert!((c.end_s() - (10.0 + 7.5 + 40.0)).abs() < 1e-9, "{}", c.end_s());
    }

    #[test]
    fn climb_by_flight_path_angle_and_short_descent() {
        let p = build(
            r#"
            kind = "climb"
            start_m = [0.0, 0.0, 300.0]
            heading_deg = 0.0
            speed_mps = 20.0
            end_altitude_m = 296.0
            flight_path_angle_deg = 10.0
            "#,
        );
        let Trajectory::Climb(c) = &p else { unreachable!() };
        // 20·tan 10° = 3.5 m/s would need 2·0.75·3.5 = 5.3 s of blends, 18.6 m: a 4 m descent
        // peaks at √(1·4/1.5) = 1.63 m/s instead.
        assert!((c.rate_mps() - (4.0f64 / 1.5).sqrt()).abs() < 1e-12);
        let end = p.sample(c.end_s() + 0.1);
        assert!((end.pos_neu_m.z - 296.0).abs() < 1e-9);
        assert!(p.sample(0.5 * c.end_s()).vel_neu_mps.z < 0.0);
    }

    #[test]
    fn negative_time_holds_the_start() {
        for p in all_paths() {
            let start = p.sample(0.0);
            assert_eq!(p.sample(-5.0), start);
            assert_eq!(p.sample(f64::NAN), start);
        }
    }

    #[test]
    fn clockwise_circle_turns_right() {
        let c = Trajectory::Circle {
            centre_m: [0.0; 3],
            radius_m: 100.0,
            speed_mps: 20.0,
            phase_rad: -std::f64::consts::FRAC_PI_2,
            clockwise: true,
            climb_mps: 0.0,
        };
        let r = c.sample(0.0);
        // Heading north at the west-most point; centripetal acceleration points east (right).
        assert!(r.vel_neu_mps.x > 19.99 && r.acc_neu_mps2.y > 0.0);
        assert!((r.acc_neu_mps2.norm() - 20.0 * 20.0 / 100.0).abs() < 1e-9);
    }

    #[test]
    fn right_turn_in_a_waypoint_path_banks_right() {
        // North then east: a right turn, so the lateral acceleration points right (east).
        let p = build(
            r#"
            kind = "waypoints"
            waypoints = [[0, 0, 100], [1000, 0, 100], [1000, 1000, 100]]
            speed_mps = 20.0
            "#,
        );
        let Trajectory::Waypoints(w) = &p else {
            unreachable!()
        };
        // R = 20²/(9.81·tan 30°) = 70.6 m.
        assert!((w.turn_radius_m() - 400.0 / (9.81 * 30f64.to_radians().tan())).abs() < 1e-9);
        let apex = p.sample(1000.0 / 20.0 - 2.0);
        assert!(apex.acc_neu_mps2.y > 0.0 && apex.vel_neu_mps.x > 0.0);
    }

    #[test]
    fn clones_share_the_waypoint_path() {
        let p = waypoints(3.0, false);
        let q = p.clone();
        let (Trajectory::Waypoints(a), Trajectory::Waypoints(b)) = (&p, &q) else {
            unreachable!()
        };
        assert!(Arc::ptr_eq(a, b));
        assert_eq!(p, q);
    }

    #[test]
    fn spec_round_trips_through_toml() {
        for p in all_paths() {
            let text = toml::to_string(&p).unwrap();
            let back: Trajectory = toml::from_str(&text).unwrap();
            assert_eq!(
                TrajectorySpec::from(back),
                TrajectorySpec::from(p.clone()),
                "{text}"
            );
        }
    }

    #[test]
    fn bad_specs_name_the_field() {
        let cases = [
            (
                r#"kind = "waypoints"
                   waypoints = [[0, 0, 100]]
                   speed_mps = 20.0"#,
                "waypoints",
                "at least 2",
            ),
            (
                r#"kind = "waypoints"
                   waypoints = [[0, 0, 100], [0, 0, 200]]
                   speed_mps = 20.0"#,
                "waypoints[2]",
                "same horizontal position",
            ),
            (
                r#"kind = "waypoints"
                   waypoints = [[0, 0, 100], [1000, 0, 100], [0, 0, 100]]
                   speed_mps = 20.0"#,
                "waypoints[2]",
                "doubles back",
            ),
            (
                r#"kind = "waypoints"
                   waypoints = [[0, 0, 100], [300, 0, 100], [300, 300, 100], [0, 300, 100]]
                   speed_mps = 100.0"#,
                "waypoints[2]",
                "the turns at its ends take",
            ),
            (
                r#"kind = "waypoints"
                   waypoints = [[0, 0, 100], [1000, 0, 100]]
                   speed_mps = 20.0
                   turn_radius_m = 100.0
                   turn_bank_deg = 30.0"#,
                "turn_bank_deg",
                "not both",
            ),
            (
                r#"kind = "climb"
                   start_m = [0, 0, 100]
                   heading_deg = 0
                   speed_mps = 20
                   end_altitude_m = 200"#,
                "",
                "exactly one of",
            ),
            (
                r#"kind = "circle"
                   centre_m = [0, 0, 100]
                   radius_m = -1
                   speed_mps = 20"#,
                "radius_m",
                "must be > 0",
            ),
        ];
        for (text, field, reason) in cases {
            let e = spec(text).build().expect_err(text);
            assert_eq!(e.field, field, "{e}");
            assert!(e.reason.contains(reason), "{e}");
        }
        let unknown = toml::from_str::<TrajectorySpec>(
            r#"kind = "waypoints"
               waypoints = [[0, 0, 100], [1000, 0, 100]]
               speed_mps = 20.0
               radius = 3"#,
        );
        assert!(unknown
            .unwrap_err()
            .to_string()
            .contains("unknown field `radius`"));
    }
}
