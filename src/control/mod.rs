//! The pure control core: formation graph, centre trajectory, saturation (Eq. 8–9), the
//! adaptive backstepping controller with command filter (Eq. 12–21, compensated form of
//! PAPER.md) and the robust fault-tolerant controller (Eq. 26–32, corrected z2 and Y).
//!
//! **Locality by construction.** A controller step receives a [`StepInput`]: its own
//! measured state, its own reference, and a slice of [`NeighbourErrors`] — each only a
//! weight c_ij and the neighbour's tracking errors (e_j1, e_j2). There is no way to reach
//! another vehicle's state, mass or controller through it.
//!
//! No I/O, no clock: time enters only as `dt_s` and the reference sample.

pub mod adaptation;
pub mod backstepping;
pub mod envelope;
pub mod exchange;
pub mod factory;
pub mod fault_tolerant;
pub mod graph;
pub mod lyapunov;
pub mod plan;
pub mod safety;
pub mod saturation;
pub mod trajectory;

pub use adaptation::{AdaptationOptions, SignSmoothing};
pub use backstepping::{Backstepping, BacksteppingVariant};
pub use fault_tolerant::{FaultTolerant, FaultTolerantOptions};
pub use graph::{Graph, GraphError};
pub use plan::{Leg, Plan, ShapeChange};
pub use saturation::ForceBounds;
pub use trajectory::{FlightEnvelope, Reference, Trajectory, TrajectorySpec};

use skein_sitl::aircraft::aero::DragPolar;
pub use skein_sitl::aircraft::Vec3;
use skein_sitl::aircraft::{Airframe, PointMassState, WindAxes, GRAVITY_NEU};

/// What vehicle i knows of itself: its measured NEU position and velocity.
pub type OwnState = PointMassState;

/// Tracking errors e_i1 = p_i − p_i^d and e_i2 = v_i − v_i^d (§III.A).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TrackingErrors {
    pub e1_m: Vec3,
    pub e2_mps: Vec3,
}

impl TrackingErrors {
    pub fn new(own: &OwnState, reference: &Reference) -> Self {
        Self {
            e1_m: own.pos_neu_m - reference.pos_neu_m,
            e2_mps: own.vel_neu_mps - reference.vel_neu_mps,
        }
    }
}

/// What a neighbour j publishes to i, with the edge weight c_ij: only its errors.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct NeighbourErrors {
    pub weight: f64,
    pub errors: TrackingErrors,
}

/// Eq. (14): r_i = Σ_j c_ij (e_i1 − e_j1), and its derivative ṙ_i = Σ_j c_ij (e_i2 − e_j2).
/// Takes the neighbours as a slice or any iterator, in their order (the sums' rounding
/// depends on it).
#[inline]
pub fn consensus_terms(
    own: &TrackingErrors,
    neighbours: impl IntoIterator<Item = impl std::borrow::Borrow<NeighbourErrors>>,
) -> (Vec3, Vec3) {
    let mut r = Vec3::zeros();
    let mut r_dot = Vec3::zeros();
    for n in neighbours {
        let n = n.borrow();
        r += n.weight * (own.e1_m - n.errors.e1_m);
        r_dot += n.weight * (own.e2_mps - n.errors.e2_mps);
    }
    (r, r_dot)
}

/// One controller step's input. See the module doc: this is all a step can see.
#[derive(Debug, Clone, Copy)]
pub struct StepInput<'a> {
    /// Time since the previous step, s.
    pub dt_s: f64,
    /// Own measured state.
    pub own: OwnState,
    /// Own reference p_i^d, ṗ_i^d, p̈_i^d at the measurement's time.
    pub reference: Reference,
    /// N_i with weights; empty when information exchange is off (c_ij = 0).
    pub neighbours: &'a [NeighbourErrors],
    /// The mapping the force goes through after the step, when there is one (the bridge,
    /// an airframe plant) and the law asks for it ([`Controller::sees_delivered_force`]):
    /// its anti-windup and adaptation freeze then act on the force the mapping delivers
    /// ([`envelope`]). `None`: the box of Eq. (8) only, the paper's law.
    pub envelope: Option<&'a envelope::Envelope>,
}

/// One controller step's result.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlOutput {
    pub errors: TrackingErrors,
    /// z2 (Eq. 13) for controller (26); the compensated error s = z2 − ξ for (20).
    pub z_mps: Vec3,
    /// The designed control f_i, wind axes, N.
    pub designed_n: Vec3,
    /// The applied control F_i = sat(f_i), wind axes, N.
    pub applied_n: Vec3,
    /// Any component of f_i was clipped (or the stall guard overrode thrust).
    pub saturated: bool,
    /// The stall guard commanded full thrust this step.
    pub stall_guard: bool,
}

/// The gains shared by both laws.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub k1: f64,
    pub k2: f64,
    pub k3: f64,
    /// λ_i, the mass-adaptation gain.
    pub lambda: f64,
    /// Controller (20) only: k2 and k3 per wind axis (thrust, lateral, vertical), in place
    /// of the scalars, so each channel is tuned to its own authority. `None`: the scalars
    /// on every axis (the paper's law, bit for bit).
    pub per_axis: Option<AxisGains>,
}

/// k2 and k3 as diagonal gains in wind axes: K = β·diag(k)·βᵀ in the inertial frame (β of
/// Eq. 6). K is symmetric positive definite whenever every k > 0, with least eigenvalue
/// min(k), so every term −kᵀ|x|² of the Lyapunov derivative (Eq. 23) becomes −xᵀKx ≤
/// −min(k)|x|²: the argument holds with the least gain in place of the scalar. K turns
/// with the flight path, but neither gain is differentiated (k3 multiplies the speed
/// error, k2 the auxiliary system's state), so its rate does not enter V̇. k1 stays a
/// scalar: the virtual control's derivative (Eq. 14) would need β̇.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisGains {
    pub k2_wind: Vec3,
    pub k3_wind: Vec3,
}

impl AxisGains {
    /// β·diag(`k_wind`)·βᵀ·`v`.
    #[inline]
    pub fn apply(k_wind: &Vec3, beta: &WindAxes, v: &Vec3) -> Vec3 {
        beta.to_inertial(&beta.to_wind(v).component_mul(k_wind))
    }
}

impl Gains {
    /// The paper's Section IV gains.
    pub const PAPER: Gains = Gains {
        k1: 0.2,
        k2: 8.0,
        k3: 150.0,
        lambda: 0.001,
        per_axis: None,
    };

    /// k2·`xi`, per axis when configured.
    #[inline]
    pub fn k2_times(&self, beta: &WindAxes, xi: &Vec3) -> Vec3 {
        match &self.per_axis {
            None => self.k2 * xi,
            Some(a) => AxisGains::apply(&a.k2_wind, beta, xi),
        }
    }

    /// k3·`s`, per axis when configured.
    #[inline]
    pub fn k3_times(&self, beta: &WindAxes, s: &Vec3) -> Vec3 {
        match &self.per_axis {
            None => self.k3 * s,
            Some(a) => AxisGains::apply(&a.k3_wind, beta, s),
        }
    }
}

/// Settings every vehicle's controller shares, whatever its law.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommonConfig {
    pub gains: Gains,
    pub bounds: ForceBounds,
    /// The controller's nominal aerodynamic model, for α_i (Eq. 4).
    pub airframe: Airframe,
    pub adaptation: AdaptationOptions,
    /// Stall guard (PAPER.md, "Sampled data"): command full thrust while the measured speed
    /// is below this floor, m/s. `None` is the paper's behaviour.
    pub stall_guard_mps: Option<f64>,
}

/// The state both laws keep about the airframe between steps.
#[derive(Debug, Clone, Copy, PartialEq)]
struct NominalModel {
    axes: WindAxes,
    polar: DragPolar,
    /// L = √(F2² + F3²) of the previous applied force: the controller only has the previous
    /// step's lift when it evaluates the drag (PAPER.md, drag).
    last_lift_n: f64,
}

impl NominalModel {
    /// Before the first step the axes are level north; the first measurement replaces them
    /// (unless it is below the low-speed rule's floor).
    fn new(airframe: &Airframe) -> Self {
        Self {
            axes: WindAxes::default(),
            polar: airframe.polar(),
            last_lift_n: 0.0,
        }
    }

    /// β_i and α_i (Eq. 4, 6) from the measured velocity, with the low-speed rule, and the
    /// measured speed (for the stall guard).
    #[inline]
    fn update(&mut self, vel_neu_mps: &Vec3) -> (WindAxes, Vec3, f64) {
        let (axes, speed, inv_speed) = WindAxes::from_velocity_with_speed(vel_neu_mps, &self.axes);
        self.axes = axes;
        // The controller knows no wind: its airspeed is the measured ground speed.
        let alpha = -self.polar.drag_n(speed, inv_speed, self.last_lift_n) * axes.e_v();
        (axes, alpha, speed)
    }

    fn remember(&mut self, applied_n: &Vec3) {
        self.last_lift_n = (applied_n.y * applied_n.y + applied_n.z * applied_n.z).sqrt();
    }

    /// The acceleration with F = 0, α/m̂ + ε (Eq. 3–5), after a step: the drag (Eq. 4) at
    /// the measured speed and that step's applied lift, along −e_v of its axes, plus
    /// gravity.
    fn drift_mps2(&self, vel_neu_mps: &Vec3, mass_kg: f64) -> Vec3 {
        let speed = vel_neu_mps.norm();
        let inv_speed = if speed > 0.0 { 1.0 / speed } else { f64::INFINITY };
        let drag_n = self.polar.drag_n(speed, inv_speed, self.last_lift_n);
        -drag_n / mass_kg * self.axes.e_v() + GRAVITY_NEU
    }
}

/// What both laws compute first from a step's input: the errors, r_i and ṙ_i (Eq. 14),
/// β_i and α_i (Eq. 4, 6).
struct Prologue {
    errors: TrackingErrors,
    r: Vec3,
    r_dot: Vec3,
    beta: WindAxes,
    alpha: Vec3,
    speed_mps: f64,
}

impl Prologue {
    #[inline]
    fn new(nominal: &mut NominalModel, input: &StepInput<'_>) -> Self {
        let errors = TrackingErrors::new(&input.own, &input.reference);
        let (r, r_dot) = consensus_terms(&errors, input.neighbours);
        let (beta, alpha, speed_mps) = nominal.update(&input.own.vel_neu_mps);
        Self {
            errors,
            r,
            r_dot,
            beta,
            alpha,
            speed_mps,
        }
    }
}

/// Applies saturation (Eq. 8), the optional stall guard, and then what the mapping
/// delivers of the result (`envelope`, given when `see_delivered_force` is on): a force it
/// clips counts as saturated, so that Eq. (18)'s ΔF = f − F and the adaptation freeze see
/// every limit, not only the box.
#[inline]
fn apply_limits(
    common: &CommonConfig,
    designed_n: &Vec3,
    speed_mps: f64,
    envelope: Option<&envelope::Envelope>,
) -> (Vec3, bool, bool) {
    let (mut applied, mut saturated) = common.bounds.saturate(designed_n);
    let guard = matches!(common.stall_guard_mps, Some(floor) if speed_mps < floor);
    if guard {
        applied.x = common.bounds.hi_n.x;
        saturated = true;
    }
    if let Some(env) = envelope {
        let (delivered, clipped) = env.clip(&applied, common.bounds.max_abs_n().max());
        // The round trip rounds: a component the box held at its bound can come back an
        // ulp outside it.
        applied = common.bounds.saturate(&delivered).0;
        saturated |= clipped;
    }
    (applied, saturated, guard)
}

/// Either of the paper's laws, chosen per scenario.
#[derive(Debug, Clone)]
pub enum Controller {
    Backstepping(Backstepping),
    FaultTolerant(FaultTolerant),
}

/// The adaptive estimates, for traces.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Estimates {
    pub xi_n: Vec3,
    pub mass_kg: f64,
    pub theta_n: Vec3,
    pub d_hat_n: f64,
}

impl Controller {
    pub fn step(&mut self, input: &StepInput<'_>) -> ControlOutput {
        match self {
            Controller::Backstepping(c) => c.step(input),
            Controller::FaultTolerant(c) => c.step(input),
        }
    }

    /// Retunes the law in flight (a mission's gains event); its states carry on.
    pub fn set_gains(&mut self, gains: Gains) {
        match self {
            Controller::Backstepping(c) => c.set_gains(gains),
            Controller::FaultTolerant(c) => c.set_gains(gains),
        }
    }

    pub fn estimates(&self) -> Estimates {
        match self {
            Controller::Backstepping(c) => Estimates {
                xi_n: c.xi(),
                mass_kg: c.mass_estimate_kg(),
                ..Default::default()
            },
            Controller::FaultTolerant(c) => Estimates {
                xi_n: Vec3::zeros(),
                mass_kg: c.mass_estimate_kg(),
                theta_n: c.theta_hat_n(),
                d_hat_n: c.d_hat_n(),
            },
        }
    }

    /// Whether every internal state is a finite number.
    pub fn is_finite(&self) -> bool {
        self.estimates().is_finite()
    }

    /// Whether the law wants the mapping's [`envelope::Envelope`] in its [`StepInput`]
    /// (`see_delivered_force`): callers build one only then.
    pub fn sees_delivered_force(&self) -> bool {
        let common = match self {
            Controller::Backstepping(c) => c.common(),
            Controller::FaultTolerant(c) => c.common(),
        };
        common.adaptation.see_delivered_force
    }

    /// The vehicle as the safety filter sees it after a step on `own`: its position and
    /// velocity, m̂, β, the drift α/m̂ + ε of Eq. (3) and the bounds of Eq. (9).
    pub fn safety_own(&self, own: &OwnState) -> safety::Own {
        let (common, nominal, mass_kg) = match self {
            Controller::Backstepping(c) => (c.common(), c.nominal(), c.mass_estimate_kg()),
            Controller::FaultTolerant(c) => (c.common(), c.nominal(), c.mass_estimate_kg()),
        };
        safety::Own {
            pos_neu_m: own.pos_neu_m,
            vel_neu_mps: own.vel_neu_mps,
            mass_kg,
            beta: nominal.axes.matrix(),
            drift_mps2: nominal.drift_mps2(&own.vel_neu_mps, mass_kg),
            bounds: common.bounds,
        }
    }
}

impl Estimates {
    pub fn is_finite(&self) -> bool {
        // Checked at every tick of a simulation: plain loops, no iterator chain.
        self.xi_n.iter().all(|x| x.is_finite())
            && self.theta_n.iter().all(|x| x.is_finite())
            && self.mass_kg.is_finite()
            && self.d_hat_n.is_finite()
    }
}

#[cfg(test)]
mod axis_gain_tests {
    use super::*;

    fn axes() -> [WindAxes; 3] {
        [
            WindAxes::default(),
            WindAxes::from_angles(0.7, 0.2),
            WindAxes::from_angles(-2.5, -0.6),
        ]
    }

    #[test]
    fn equal_axis_gains_are_the_scalar() {
        let v = Vec3::new(1.5, -2.0, 0.25);
        for b in axes() {
            let k = AxisGains::apply(&Vec3::repeat(3.0), &b, &v);
            assert!((k - 3.0 * v).norm() < 1e-12, "{k:?}");
        }
    }

    #[test]
    fn the_axis_gain_is_symmetric_positive_definite_with_the_least_gain_as_its_floor() {
        let k = Vec3::new(0.5, 4.0, 9.0);
        let (a, b) = (Vec3::new(1.0, -2.0, 0.3), Vec3::new(-0.4, 0.9, 2.0));
        for beta in axes() {
            // Symmetric: aᵀKb = bᵀKa.
            let (ka, kb) = (AxisGains::apply(&k, &beta, &a), AxisGains::apply(&k, &beta, &b));
            assert!((b.dot(&ka) - a.dot(&kb)).abs() < 1e-12);
            // vᵀKv between min(k)|v|² and max(k)|v|².
            for v in [a, b, a + b] {
                let q = v.dot(&AxisGains::apply(&k, &beta, &v));
                assert!(q >= 0.5 * v.norm_squared() - 1e-12 && q <= 9.0 * v.norm_squared() + 1e-12);
            }
            // The thrust axis (the velocity) is an eigenvector with the thrust gain.
            let e_v = beta.e_v();
            assert!((AxisGains::apply(&k, &beta, &e_v) - 0.5 * e_v).norm() < 1e-12);
        }
    }
}
