//! Can the airframe fly this path? The forces a reference needs, from Eq. (3) inverted, held
//! against the force bounds (Eq. 8–9), the stall limit and the attitude limits.
//!
//! Eq. (3) is m·p̈ = α + β·F + m·ε with α = −D·e_v (Eq. 4) and ε = [0, 0, −g] (erratum E1).
//! Solved for the wind-axes force F = [T, L sin φ, L cos φ]:
//!
//!   F = βᵀ·m(p̈ − ε) + [D(V, L), 0, 0],
//!
//! so T = m·a_t + m·g·sin γ + D(V, L), the paper's Eq. (2) for V̇ solved for the thrust
//! (a_t the acceleration along the path), and the lift needs no drag: L = √(F₂² + F₃²), with
//! D the parabolic polar of erratum E6. From F:
//! - bank φ = atan2(F₂, F₃), upright as the setpoint mapping flies it (a downward F₃ is
//!   negative lift); in a level coordinated turn this is tan φ = v²/(R·g);
//! - load factor n = L/(m·g);
//! - C_L = L/(q̄·S), q̄ = ½ρV², against `cl_max`: the stall speed at this lift is
//!   V_s = √(2L/(ρ·S·C_Lmax));
//! - pitch: the body attitude the setpoint mapping would command for this φ and
//!   α = C_L/C_Lα (`skein_sitl::mapping::body_attitude`, ≈ γ + α·cos φ for small angles),
//!   so that the check and the bridge share one physics.
//!
//! The airspeed is the ground speed: the check knows no wind. The fastest sustainable level
//! speed solves D(V, m·g) = T_max, a quadratic in V²: ½ρS·C_D0·V⁴ − T·V² + 2k_d·k_n²(mg)²/(ρS) = 0.
//!
//! The formation's offsets p_i^F are constant in NEU, so every slot's reference p_o + p_i^F
//! has the centre's ṗ and p̈: slots differ only in their vehicle's mass. The check still runs
//! per slot, naming the binding vehicle, and would cover offsets that rotate with the track.

use skein_sitl::aircraft::{Airframe, WindAxes, GRAVITY_MPS2, GRAVITY_NEU};
use skein_sitl::mapping::{body_attitude, upright_lift_and_bank, AirframeLimits, FlightPath};

use super::{Reference, Trajectory};
use crate::control::{ForceBounds, Vec3};

/// What the airframe can do: the envelope a path is checked against.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightEnvelope {
    /// Drag polar, wing area, air density.
    pub airframe: Airframe,
    /// The mass used by [`Trajectory::check_feasible`] (a scenario's heaviest vehicle).
    pub mass_kg: f64,
    /// The per-component force bounds in wind axes (Eq. 8–9); T ∈ [lo.x, hi.x].
    pub bounds: ForceBounds,
    /// Bank, pitch and C_L limits (its `max_thrust_n` is not used: thrust comes from
    /// `bounds`).
    pub limits: AirframeLimits,
    /// The share of `bounds.hi_n.x` the propulsion can give, in (0, 1]: 1 when healthy,
    /// lower for a lasting thrust fault.
    pub available_thrust_fraction: f64,
}

/// One vehicle's reference for the check: p_o^d + `offset_neu_m`, flown with `mass_kg`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Slot {
    /// The vehicle, from 1, for messages; `None` for the formation centre.
    pub vehicle: Option<usize>,
    pub offset_neu_m: Vec3,
    pub mass_kg: f64,
}

/// Which limit a path exceeds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Limit {
    /// T above the available thrust: too fast, climbing too steeply or accelerating too hard.
    Thrust,
    /// T below the thrust floor: descending or decelerating faster than drag allows.
    ThrustFloor,
    /// L sin φ outside its force bound.
    SideForce,
    /// L cos φ outside its force bound.
    NormalForce,
    /// |C_L| above `cl_max`: below the stall speed for the lift needed.
    Stall,
    /// |φ| above the bank limit.
    Bank,
    /// Pitch outside the pitch limits.
    Pitch,
}

/// The forces and attitude one reference sample needs (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Needs {
    pub speed_mps: f64,
    /// γ, rad.
    pub gamma_rad: f64,
    /// F = [T, L sin φ, L cos φ], N.
    pub force_wind_n: Vec3,
    /// D(V, L), N.
    pub drag_n: f64,
    /// m·g·sin γ, N.
    pub climb_n: f64,
    /// m·a_t, N.
    pub accel_n: f64,
    /// Lift, signed (negative for a push-over), N.
    pub lift_n: f64,
    pub bank_rad: f64,
    pub load_factor: f64,
    pub cl: f64,
    pub pitch_rad: f64,
}

/// A limit a path exceeds: where, by how much, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Infeasibility {
    pub limit: Limit,
    /// Mission time of the worst sample, s.
    pub t_s: f64,
    /// The vehicle (from 1) whose slot it is; `None` for the centre.
    pub vehicle: Option<usize>,
    pub mass_kg: f64,
    /// The sub-field of `[trajectory]` nearest to it (`waypoints[3]`), or empty.
    pub field: String,
    /// Needed and allowed, in the limit's unit (N, degrees, or C_L).
    pub needed: f64,
    pub allowed: f64,
    /// What is needed, what is allowed, and what to change.
    pub reason: String,
}

impl std::fmt::Display for Infeasibility {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "at t = {:.2} s", self.t_s)?;
        if !self.field.is_empty() {
            write!(f, " near {}", self.field)?;
        }
        if let Some(v) = self.vehicle {
            write!(f, ", vehicle {v} ({:.2} kg)", self.mass_kg)?;
        }
        write!(f, ": {}", self.reason)
    }
}

impl FlightEnvelope {
    /// The envelope with full thrust.
    pub fn new(airframe: Airframe, mass_kg: f64, bounds: ForceBounds, limits: AirframeLimits) -> Self {
        Self {
            airframe,
            mass_kg,
            bounds,
            limits,
            available_thrust_fraction: 1.0,
        }
    }

    /// The same envelope with only `fraction` of the maximum thrust (a lasting thrust fault).
    pub fn with_thrust_fraction(self, fraction: f64) -> Self {
        Self {
            available_thrust_fraction: fraction,
            ..self
        }
    }

    /// T_max × the available fraction, N.
    pub fn available_thrust_n(&self) -> f64 {
        self.available_thrust_fraction * self.bounds.hi_n.x
    }

    /// The fastest level speed the available thrust sustains at `mass_kg`: the larger root
    /// of D(V, m·g) = T (module doc); `None` if no level speed is sustainable, +∞ without
    /// parasitic drag.
    pub fn max_level_speed_mps(&self, mass_kg: f64) -> Option<f64> {
        let a = &self.airframe;
        let rho_s = a.rho_kgpm3 * a.wing_area_m2;
        let parasitic = 0.5 * rho_s * a.cd0;
        let weight = mass_kg * GRAVITY_MPS2;
        let induced = 2.0 * a.k_d * a.k_n * a.k_n * weight * weight / rho_s;
        let thrust = self.available_thrust_n();
        if parasitic == 0.0 {
            return (thrust > 0.0).then_some(f64::INFINITY);
        }
        let disc = thrust * thrust - 4.0 * parasitic * induced;
        (thrust > 0.0 && disc >= 0.0).then(|| ((thrust + disc.sqrt()) / (2.0 * parasitic)).sqrt())
    }

    /// The stall speed at lift `lift_n`: V_s = √(2|L|/(ρ·S·C_Lmax)).
    pub fn stall_speed_mps(&self, lift_n: f64) -> f64 {
        let a = &self.airframe;
        (2.0 * lift_n.abs() / (a.rho_kgpm3 * a.wing_area_m2 * self.limits.cl_max)).sqrt()
    }

    /// What flying `reference` needs with mass `mass_kg` (Eq. 3 inverted, module doc).
    pub fn needs(&self, reference: &Reference, mass_kg: f64) -> Needs {
        let path = FlightPath::from_velocity(&reference.vel_neu_mps, &WindAxes::default());
        let (axes, speed) = (path.axes, path.airspeed_mps);
        // βF + α = m(p̈ − ε), in wind axes; its first component is m·a_t + m·g·sin γ.
        let inertial = mass_kg * (reference.acc_neu_mps2 - GRAVITY_NEU);
        let wind = axes.to_wind(&inertial);
        let gamma = axes.gamma_rad();
        let climb_n = mass_kg * GRAVITY_MPS2 * gamma.sin();
        let lift = wind.y.hypot(wind.z);
        let drag_n = self.airframe.drag_n(speed, lift);
        let force = Vec3::new(wind.x + drag_n, wind.y, wind.z);
        // Lift, bank and attitude as the setpoint mapping flies them, unclipped.
        let (lift_n, bank_rad) = upright_lift_and_bank(wind.y, wind.z);
        let cl = lift_n / path.qbar_s(&self.airframe);
        let alpha = cl / self.limits.cl_alpha_per_rad;
        Needs {
            speed_mps: speed,
            gamma_rad: gamma,
            force_wind_n: force,
            drag_n,
            climb_n,
            accel_n: wind.x - climb_n,
            lift_n,
            bank_rad,
            load_factor: lift_n / (mass_kg * GRAVITY_MPS2),
            cl,
            pitch_rad: body_attitude(&path, bank_rad, alpha).1,
        }
    }

    /// How far each limit is exceeded (> 0) for `needs`, in the limit's unit.
    fn excesses(&self, n: &Needs) -> [(Limit, f64); 7] {
        let (lo, hi, l) = (&self.bounds.lo_n, &self.bounds.hi_n, &self.limits);
        let f = &n.force_wind_n;
        [
            (Limit::Thrust, f.x - self.available_thrust_n()),
            (Limit::ThrustFloor, lo.x - f.x),
            (Limit::SideForce, (f.y - hi.y).max(lo.y - f.y)),
            (Limit::NormalForce, (f.z - hi.z).max(lo.z - f.z)),
            (Limit::Stall, n.cl.abs() - l.cl_max),
            (Limit::Bank, (n.bank_rad.abs() - l.max_bank_rad).to_degrees()),
            (
                Limit::Pitch,
                (n.pitch_rad - l.max_pitch_rad)
                    .max(l.min_pitch_rad - n.pitch_rad)
                    .to_degrees(),
            ),
        ]
    }

    /// The explanation of `limit` exceeded at `n` for mass `mass_kg`.
    fn explain(&self, limit: Limit, n: &Needs, mass_kg: f64) -> (f64, f64, String) {
        let (lo, hi, l) = (&self.bounds.lo_n, &self.bounds.hi_n, &self.limits);
        let f = &n.force_wind_n;
        let v = n.speed_mps;
        match limit {
            Limit::Thrust => {
                let avail = self.available_thrust_n();
                let fastest = match self.max_level_speed_mps(mass_kg) {
                    Some(s) if s.is_finite() => format!("; the fastest sustainable level speed is {s:.1} m/s"),
                    Some(_) => String::new(),
                    None => "; no level speed is sustainable".into(),
                };
                (
                    f.x,
                    avail,
                    format!(
                        "the thrust needed at {v:.1} m/s is {:.1} N (drag {:.1} N, climb {:.1} N, acceleration {:.1} N) \
                         > available {avail:.1} N ({} × {:.1} N){fastest}",
                        f.x, n.drag_n, n.climb_n, n.accel_n, self.available_thrust_fraction, hi.x
                    ),
                )
            }
            Limit::ThrustFloor => (
                f.x,
                lo.x,
                format!(
                    "the thrust needed at {v:.1} m/s is {:.1} N — a descent or deceleration its {:.1} N of drag \
                     cannot absorb — below the thrust floor of {:.1} N (limits.thrust_range_n)",
                    f.x, n.drag_n, lo.x
                ),
            ),
            Limit::SideForce => (
                f.y,
                if f.y > hi.y { hi.y } else { lo.y },
                format!(
                    "the path needs a side force L·sin φ = {:.1} N ({:.1} m/s² across the track), outside the \
                     force bound [{:.1}, {:.1}] N (limits.force_bound_n)",
                    f.y,
                    f.y / mass_kg,
                    lo.y,
                    hi.y
                ),
            ),
            Limit::NormalForce => (
                f.z,
                if f.z > hi.z { hi.z } else { lo.z },
                format!(
                    "the path needs L·cos φ = {:.1} N (load factor n = L/(m·g) = {:.2}), outside the force bound \
                     [{:.1}, {:.1}] N (limits.force_bound_n)",
                    f.z, n.load_factor, lo.z, hi.z
                ),
            ),
            Limit::Stall => (
                n.cl.abs(),
                l.cl_max,
                format!(
                    "the path needs C_L = {:.2} at {v:.1} m/s (load factor {:.2}), above limits.cl_max = {}: \
                     at this lift the airframe stalls below {:.1} m/s",
                    n.cl.abs(),
                    n.load_factor,
                    l.cl_max,
                    self.stall_speed_mps(n.lift_n)
                ),
            ),
            Limit::Bank => {
                let hint = if l.max_bank_rad < std::f64::consts::FRAC_PI_2 - 1e-9 {
                    // Coordinated level turn: tan φ = v²/(R·g), so R ≥ v²/(g·tan φ_max).
                    let v_h = v * n.gamma_rad.cos();
                    let r = v_h * v_h / (GRAVITY_MPS2 * l.max_bank_rad.tan());
                    format!(" (raise the turn radius to ≥ {r:.0} m)")
                } else {
                    String::new()
                };
                (
                    n.bank_rad.abs().to_degrees(),
                    l.max_bank_rad.to_degrees(),
                    format!(
                        "the turn needs {:.1}° of bank at {v:.1} m/s; the airframe allows {:.1}° \
                         (limits.max_bank_deg){hint}",
                        n.bank_rad.abs().to_degrees(),
                        l.max_bank_rad.to_degrees()
                    ),
                )
            }
            Limit::Pitch => {
                let alpha = n.cl / l.cl_alpha_per_rad;
                (
                    n.pitch_rad.to_degrees(),
                    if n.pitch_rad > l.max_pitch_rad {
                        l.max_pitch_rad.to_degrees()
                    } else {
                        l.min_pitch_rad.to_degrees()
                    },
                    format!(
                        "the path needs a pitch of {:.1}° (flight-path angle {:.1}°, angle of attack {:.1}°); \
                         limits.max_pitch_deg allows [{:.1}°, {:.1}°]",
                        n.pitch_rad.to_degrees(),
                        n.gamma_rad.to_degrees(),
                        alpha.to_degrees(),
                        l.min_pitch_rad.to_degrees(),
                        l.max_pitch_rad.to_degrees()
                    ),
                )
            }
        }
    }
}

/// Sample spacing of the check, s, and the most samples it takes of one path.
const CHECK_STEP_S: f64 = 0.05;
const CHECK_MAX_SAMPLES: usize = 200_000;

impl Trajectory {
    /// Mission times that cover every distinct condition of the path: a fine grid over its
    /// span (after which nothing changes, or it repeats) plus its breakpoints.
    fn check_times(&self) -> Vec<f64> {
        let (span, extra) = match self {
            Trajectory::Line { .. } => (0.0, Vec::new()),
            Trajectory::Circle {
                radius_m, speed_mps, ..
            } => (std::f64::consts::TAU * radius_m / speed_mps, Vec::new()),
            Trajectory::Climb(c) => (c.end_s() + 1.0, c.breakpoints().collect()),
            Trajectory::Waypoints(w) => {
                let tail = if w.period_s().is_some() { 0.0 } else { 1.0 };
                (w.span_s() + tail, w.breakpoints())
            }
        };
        let n = ((span / CHECK_STEP_S).ceil() as usize).clamp(1, CHECK_MAX_SAMPLES);
        let mut times: Vec<f64> = (0..=n).map(|k| span * k as f64 / n as f64).collect();
        times.extend(extra.into_iter().filter(|t| (0.0..=span).contains(t)));
        times
    }

    /// The sub-field of `[trajectory]` a problem at `t_s` concerns.
    fn field_at(&self, t_s: f64) -> String {
        match self {
            Trajectory::Waypoints(w) => format!("waypoints[{}]", w.nearest_waypoint(t_s) + 1),
            _ => String::new(),
        }
    }

    /// Checks the centre path with the envelope's mass. `Err` lists each limit exceeded, at
    /// its worst sample, in time order.
    pub fn check_feasible(&self, envelope: &FlightEnvelope) -> Result<(), Vec<Infeasibility>> {
        self.check_feasible_slots(
            envelope,
            &[Slot {
                vehicle: None,
                offset_neu_m: Vec3::zeros(),
                mass_kg: envelope.mass_kg,
            }],
        )
    }

    /// Checks every slot's reference p_o^d + p_i^F with its own mass (the envelope's mass is
    /// not used). `Err` lists each limit exceeded, at its worst sample over all slots.
    pub fn check_feasible_slots(
        &self,
        envelope: &FlightEnvelope,
        slots: &[Slot],
    ) -> Result<(), Vec<Infeasibility>> {
        // Per limit, in the order `excesses` gives them: (limit, excess, t, slot index, needs).
        type Worst = (Limit, f64, f64, usize, Needs);
        let mut worst: [Option<Worst>; 7] = [None; 7];
        for t in self.check_times() {
            let centre = self.sample(t);
            for (k, slot) in slots.iter().enumerate() {
                let needs = envelope.needs(&centre.offset_by(&slot.offset_neu_m), slot.mass_kg);
                for (i, (limit, excess)) in envelope.excesses(&needs).into_iter().enumerate() {
                    // NaN (a degenerate envelope) counts as exceeded.
                    let exceeded = excess > 1e-9 || excess.is_nan();
                    if exceeded && worst[i].is_none_or(|w| excess > w.1) {
                        worst[i] = Some((limit, excess, t, k, needs));
                    }
                }
            }
        }
        let mut problems: Vec<Infeasibility> = worst
            .iter()
            .filter_map(|w| {
                let (limit, _, t_s, k, needs) = (*w)?;
                let slot = &slots[k];
                let (needed, allowed, reason) = envelope.explain(limit, &needs, slot.mass_kg);
                Some(Infeasibility {
                    limit,
                    t_s,
                    vehicle: slot.vehicle,
                    mass_kg: slot.mass_kg,
                    field: self.field_at(t_s),
                    needed,
                    allowed,
                    reason,
                })
            })
            .collect();
        if problems.is_empty() {
            return Ok(());
        }
        problems.sort_by(|a, b| a.t_s.total_cmp(&b.t_s).then(a.limit.cmp(&b.limit)));
        Err(problems)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::trajectory::TrajectorySpec;

    fn paper_envelope() -> FlightEnvelope {
        // The paper's airframe and y0 = 300 N, the heaviest vehicle's estimate 2.2 kg.
        FlightEnvelope::new(
            Airframe::PAPER,
            2.2,
            ForceBounds::symmetric(300.0),
            AirframeLimits::PAPER,
        )
    }

    fn paper_line(speed_mps: f64) -> Trajectory {
        Trajectory::Line {
            start_m: [0.0, 0.0, 500.0],
            velocity_mps: [0.0, speed_mps, 0.0],
        }
    }

    fn only(r: Result<(), Vec<Infeasibility>>) -> Infeasibility {
        let mut problems = r.expect_err("must be infeasible");
        assert_eq!(problems.len(), 1, "{problems:?}");
        problems.remove(0)
    }

    /// The check and the bridge share one physics: the pitch the check says a climbing,
    /// turning reference needs is the pitch the setpoint mapping commands for the force
    /// it needs, and its small-angle form γ + α·cos φ is close to it.
    #[test]
    fn needed_pitch_is_what_the_mapping_commands() {
        let env = paper_envelope();
        let reference = Reference {
            pos_neu_m: Vec3::new(0.0, 0.0, 500.0),
            vel_neu_mps: Vec3::new(60.0, 50.0, 8.0),
            acc_neu_mps2: Vec3::new(-4.0, 5.0, 0.5),
        };
        let n = env.needs(&reference, 2.0);
        let path = FlightPath::from_velocity(&reference.vel_neu_mps, &WindAxes::default());
        let (sp, clipped) =
            skein_sitl::mapping::force_to_setpoint(&n.force_wind_n, &path, &env.airframe, &env.limits);
        assert!(!clipped.bank && !clipped.lift && !clipped.pitch, "{clipped:?}");
        assert!(
            (sp.pitch_rad - n.pitch_rad).abs() < 1e-12,
            "{} vs {}",
            sp.pitch_rad,
            n.pitch_rad
        );
        let small_angle = n.gamma_rad + n.cl / env.limits.cl_alpha_per_rad * n.bank_rad.cos();
        assert!(
            (small_angle - n.pitch_rad).abs() < 0.01,
            "{small_angle} vs {}",
            n.pitch_rad
        );
        assert!(
            n.bank_rad.abs() > 0.05 && n.gamma_rad > 0.05,
            "a real climbing turn: {n:?}"
        );
    }

    #[test]
    fn papers_line_is_feasible_with_168_n_of_thrust() {
        let env = paper_envelope();
        paper_line(100.0).check_feasible(&env).unwrap();
        let n = env.needs(&paper_line(100.0).sample(3.0), 2.0);
        assert!((n.force_wind_n.x - 168.0).abs() < 0.5, "{n:?}");
        assert!((n.lift_n - 2.0 * 9.81).abs() < 1e-9 && n.bank_rad == 0.0);
        assert!((n.load_factor - 1.0).abs() < 1e-12);
    }

    #[test]
    fn thrust_fraction_half_makes_100_mps_infeasible() {
        let env = paper_envelope().with_thrust_fraction(0.5);
        let p = only(paper_line(100.0).check_feasible(&env));
        assert_eq!(p.limit, Limit::Thrust);
        assert!((p.needed - 167.8).abs() < 0.5 && p.allowed == 150.0);
        let text = p.to_string();
        assert!(
            text.contains("the thrust needed at 100.0 m/s is 167.8 N"),
            "{text}"
        );
        assert!(text.contains("> available 150.0 N (0.5 × 300.0 N)"), "{text}");
        // D(V, mg) = 150 N: V² = (T + √(T² − 4ab))/(2a), about 94.5 m/s.
        let v_max = env.max_level_speed_mps(2.2).unwrap();
        assert!((v_max - 94.54).abs() < 0.01, "{v_max}");
        assert!(text.contains(&format!("{v_max:.1} m/s")), "{text}");
        paper_line(v_max - 0.1).check_feasible(&env).unwrap();
    }

    #[test]
    fn speed_above_v_max_is_rejected() {
        let env = paper_envelope();
        let v_max = env.max_level_speed_mps(2.2).unwrap();
        // ½·1.225·V²·1.37·0.02 = 300 N at V ≈ 133.7 m/s.
        assert!((v_max - 133.7).abs() < 0.1, "{v_max}");
        paper_line(v_max - 0.5).check_feasible(&env).unwrap();
        let p = only(paper_line(v_max + 5.0).check_feasible(&env));
        assert_eq!(p.limit, Limit::Thrust);
        assert!(p.needed > 300.0 && p.reason.contains("fastest sustainable level speed is 133.7 m/s"));
    }

    #[test]
    fn tight_turn_at_100_mps_needs_more_bank_than_allowed() {
        let env = FlightEnvelope {
            limits: AirframeLimits {
                max_bank_rad: 45f64.to_radians(),
                ..AirframeLimits::PAPER
            },
            ..paper_envelope()
        };
        let circle = Trajectory::Circle {
            centre_m: [0.0, 0.0, 500.0],
            radius_m: 500.0,
            speed_mps: 100.0,
            phase_rad: 0.0,
            clockwise: true,
            climb_mps: 0.0,
        };
        let p = only(circle.check_feasible(&env));
        assert_eq!(p.limit, Limit::Bank);
        // tan φ = v²/(R g) = 10⁴/(500·9.81): φ = 63.9°; R ≥ 10⁴/9.81 = 1019 m at 45°.
        let text = p.to_string();
        assert!(
            text.contains("the turn needs 63.9° of bank at 100.0 m/s"),
            "{text}"
        );
        assert!(text.contains("the airframe allows 45.0°"), "{text}");
        assert!(text.contains("raise the turn radius to ≥ 1019 m"), "{text}");
        let wide = Trajectory::Circle {
            centre_m: [0.0, 0.0, 500.0],
            radius_m: 1030.0,
            speed_mps: 100.0,
            phase_rad: 0.0,
            clockwise: true,
            climb_mps: 0.0,
        };
        wide.check_feasible(&env).unwrap();
    }

    #[test]
    fn waypoint_turn_too_tight_names_its_waypoint() {
        let spec: TrajectorySpec = toml::from_str(
            r#"
            kind = "waypoints"
            waypoints = [[0, 0, 500], [0, 5000, 500], [5000, 5000, 500], [9698.46, 6710.10, 500]]
            speed_mps = 100.0
            turn_radius_m = 600.0
            "#,
        )
        .unwrap();
        let path = spec.build().unwrap();
        let env = FlightEnvelope {
            limits: AirframeLimits {
                max_bank_rad: 45f64.to_radians(),
                ..AirframeLimits::PAPER
            },
            ..paper_envelope()
        };
        let p = only(path.check_feasible(&env));
        assert_eq!(p.limit, Limit::Bank);
        // The left turn at waypoint 2 holds 100/600 rad/s; the 20° right turn at waypoint 3
        // only reaches 20°/3 s. The worst sample is in the first.
        assert_eq!(p.field, "waypoints[2]");
        assert!(p.to_string().starts_with("at t = "), "{p}");
        assert!(
            p.to_string()
                .contains(" near waypoints[2]: the turn needs 59.5° of bank"),
            "{p}"
        );
    }

    #[test]
    fn slow_flight_stalls_and_steep_climbs_exceed_pitch() {
        let env = paper_envelope();
        // 1 g stall speed of 2.2 kg on 1.37 m² at C_L 1.4: √(2·21.58/(1.225·1.37·1.4)) = 4.3 m/s.
        let vs = env.stall_speed_mps(2.2 * 9.81);
        assert!((vs - 4.29).abs() < 0.01, "{vs}");
        let p = only(paper_line(3.0).check_feasible(&env));
        assert_eq!(p.limit, Limit::Stall);
        assert!(p.reason.contains("stalls below 4.3 m/s"), "{p}");
        let small = FlightEnvelope {
            limits: AirframeLimits {
                max_pitch_rad: 35f64.to_radians(),
                ..AirframeLimits::PAPER
            },
            ..env
        };
        let steep = Trajectory::Line {
            start_m: [0.0; 3],
            velocity_mps: [0.0, 20.0, 20.0],
        };
        let problems = steep.check_feasible(&small).unwrap_err();
        assert!(problems
            .iter()
            .any(|p| p.limit == Limit::Pitch && p.reason.contains("flight-path angle 45.0°")));
    }

    #[test]
    fn descent_below_the_thrust_floor_is_rejected() {
        let env = FlightEnvelope {
            bounds: ForceBounds {
                lo_n: Vec3::new(0.0, -300.0, -300.0),
                hi_n: Vec3::repeat(300.0),
            },
            ..paper_envelope()
        };
        // Descending at γ = −30°: m·g·sin γ = −10.8 N, but 20 m/s has only ~7 N of drag.
        let dive = Trajectory::Line {
            start_m: [0.0, 0.0, 500.0],
            velocity_mps: [0.0, 20.0 * 0.866, -10.0],
        };
        let p = only(dive.check_feasible(&env));
        assert_eq!(p.limit, Limit::ThrustFloor);
        assert!(p.reason.contains("below the thrust floor of 0.0 N"), "{p}");
    }

    #[test]
    fn slots_share_the_centres_derivatives_and_the_heaviest_binds() {
        let slots: Vec<Slot> = [(1.5, 10.0), (2.6, -30.0), (1.8, 0.0)]
            .iter()
            .enumerate()
            .map(|(k, &(m, dx))| Slot {
                vehicle: Some(k + 1),
                offset_neu_m: Vec3::new(dx, 0.0, 50.0),
                mass_kg: m,
            })
            .collect();
        let path = paper_line(100.0);
        // Offsets are constant in NEU: each slot has the centre's ṗ and p̈.
        let c = path.sample(4.0);
        let r = c.offset_by(&slots[1].offset_neu_m);
        assert_eq!((r.vel_neu_mps, r.acc_neu_mps2), (c.vel_neu_mps, c.acc_neu_mps2));
        // 167.83 N available: 1.5 and 1.8 kg need 167.828 and 167.829 N, 2.6 kg (more
        // induced drag) 167.833 N, so only vehicle 2 is named.
        let env = paper_envelope().with_thrust_fraction(167.83 / 300.0);
        let p = only(path.check_feasible_slots(&env, &slots));
        assert_eq!(p.vehicle, Some(2), "{p:?}");
        assert!(
            p.to_string().contains("at t = 0.00 s, vehicle 2 (2.60 kg): "),
            "{p}"
        );
    }
}
