//! Controller (26): robust fault-tolerant adaptive control (Eq. 26–32), with the corrected
//! z2 and Y of PAPER.md (erratum E5).
//!
//! - z2 = e2 − γ_v = e2 + k1·e1 + r, Y = ε − p̈ᵈ − γ̇_v (so m·ṙ is cancelled too)
//! - F(1) = βᵀ(−α − m̂·Y − k3·z2 − e1 − r) (Eq. 27)
//! - F(2) = −βᵀ·diag(θ̂)·sgn(z2) (Eq. 28), F(3) = −βᵀ·D̂·sgn(z2) (Eq. 29)
//! - F = sat(F(1) + F(2) + F(3)) (Eq. 26 with Eq. 8)
//! - m̂̇ = λ·z2ᵀY (Eq. 30), θ̂̇⁽ʲ⁾ = γ⁽ʲ⁾·|z2⁽ʲ⁾| (Eq. 31), D̂̇ = κ·‖z2‖₁ (Eq. 32)
//!
//! The paper names the D̂ gain δ_i, which clashes with the fault δ_i⁽ʲ⁾(t); here it is κ.

use super::adaptation::Smoothing;
use super::{
    apply_limits, consensus_terms, CommonConfig, ControlOutput, NominalModel, SignSmoothing, StepInput,
    TrackingErrors, Vec3,
};
use skein_sitl::aircraft::GRAVITY_NEU;

pub mod lanes;

/// The fault-tolerant law's own settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultTolerantOptions {
    /// γ_i⁽ʲ⁾ of Eq. (31).
    pub gamma: Vec3,
    /// κ_i of Eq. (32) (the paper's δ_i).
    pub kappa: f64,
    pub sign: SignSmoothing,
}

/// What (26) needs of a step once the neighbours are summed (Eq. 14).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct LawInput<'a> {
    dt_s: f64,
    errors: TrackingErrors,
    r: Vec3,
    r_dot: Vec3,
    vel_neu_mps: Vec3,
    ref_acc_neu_mps2: Vec3,
    /// See [`StepInput::envelope`]; the lanes have none.
    envelope: Option<&'a super::envelope::Envelope>,
}

/// What (26) carries from one step to the next: its estimates and its nominal model.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LawState {
    m_hat_kg: f64,
    theta_hat_n: Vec3,
    theta_hat0_n: Vec3,
    d_hat_n: f64,
    d_hat0_n: f64,
    nominal: NominalModel,
}

/// One vehicle's controller (26).
#[derive(Debug, Clone)]
pub struct FaultTolerant {
    common: CommonConfig,
    options: FaultTolerantOptions,
    state: LawState,
}

impl FaultTolerant {
    /// Replaces k1, k2, k3 and λ; the filter and estimates keep their values.
    pub fn set_gains(&mut self, gains: super::Gains) {
        self.common.gains = gains;
    }

    pub fn new(
        common: CommonConfig,
        options: FaultTolerantOptions,
        m_hat0_kg: f64,
        theta_hat0_n: Vec3,
        d_hat0_n: f64,
    ) -> Self {
        Self {
            common,
            options,
            state: LawState {
                m_hat_kg: m_hat0_kg,
                theta_hat_n: theta_hat0_n,
                theta_hat0_n,
                d_hat_n: d_hat0_n,
                d_hat0_n,
                nominal: NominalModel::new(&common.airframe),
            },
        }
    }

    pub(super) fn common(&self) -> &CommonConfig {
        &self.common
    }

    pub(super) fn nominal(&self) -> &super::NominalModel {
        &self.state.nominal
    }

    pub fn mass_estimate_kg(&self) -> f64 {
        self.state.m_hat_kg
    }

    pub fn theta_hat_n(&self) -> Vec3 {
        self.state.theta_hat_n
    }

    pub fn d_hat_n(&self) -> f64 {
        self.state.d_hat_n
    }

    pub fn step(&mut self, input: &StepInput<'_>) -> ControlOutput {
        let errors = TrackingErrors::new(&input.own, &input.reference);
        let (r, r_dot) = consensus_terms(&errors, input.neighbours);
        let input = LawInput {
            dt_s: input.dt_s,
            errors,
            r,
            r_dot,
            vel_neu_mps: input.own.vel_neu_mps,
            ref_acc_neu_mps2: input.reference.acc_neu_mps2,
            envelope: input.envelope,
        };
        law_step(
            &self.common,
            &self.options,
            &mut self.state,
            &input,
            self.options.sign,
        )
    }
}

/// The step once the neighbours are summed into r_i, ṙ_i: everything per vehicle that is
/// the same arithmetic for every vehicle, and so what [`lanes`] runs [`lanes::LANES`] at a
/// time. It is written for the vectorizer too: selects rather than early exits, no calls left after
/// inlining. `sign` is `options.sign` applied, passed in so that the lanes can fix its
/// variant outside their loop (a switch inside it stops the vectorizer).
#[inline(always)]
fn law_step(
    common: &CommonConfig,
    options: &FaultTolerantOptions,
    state: &mut LawState,
    input: &LawInput,
    sign: impl Smoothing,
) -> ControlOutput {
    let g = &common.gains;
    let LawInput { errors, r, r_dot, .. } = *input;
    let (beta, alpha, speed) = state.nominal.update(&input.vel_neu_mps);
    let (e1, e2) = (errors.e1_m, errors.e2_mps);

    let z2 = e2 + g.k1 * e1 + r;
    let y = GRAVITY_NEU - input.ref_acc_neu_mps2 + g.k1 * e2 + r_dot;
    let sg = sign.apply(&z2);
    // Eq. (27) + (28) + (29), all through βᵀ.
    let f1 = -alpha - state.m_hat_kg * y - g.k3 * z2 - e1 - r;
    let f2 = -state.theta_hat_n.component_mul(&sg);
    let f3 = -state.d_hat_n * sg;
    let designed = beta.to_wind(&(f1 + f2 + f3));
    let (applied, saturated, stall_guard) = apply_limits(common, &designed, speed, input.envelope);
    state.nominal.remember(&applied);

    let adapt = &common.adaptation;
    // Every update is computed and then kept or dropped, so that lanes need no branch.
    let adapting = !(saturated && adapt.freeze_while_saturated);
    // Eq. (30).
    let z2_dot_y = z2.x * y.x + z2.y * y.y + z2.z * y.z;
    let m_next = adapt.integrate_mass(state.m_hat_kg, g.lambda * z2_dot_y, input.dt_s);
    let z_abs = Vec3::new(z2.x.abs(), z2.y.abs(), z2.z.abs());
    let grow = z_abs.x.max(z_abs.y).max(z_abs.z) >= adapt.dead_zone_mps;
    let z_abs = if grow { z_abs } else { Vec3::zeros() };
    // Eq. (31) and (32), with optional σ-leakage towards the initial estimate.
    let theta_dot =
        options.gamma.component_mul(&z_abs) - adapt.leakage_sigma * (state.theta_hat_n - state.theta_hat0_n);
    let d_dot = options.kappa * (z_abs.x + z_abs.y + z_abs.z)
        - adapt.leakage_sigma * (state.d_hat_n - state.d_hat0_n);
    let theta_next = state.theta_hat_n + theta_dot * input.dt_s;
    let d_next = state.d_hat_n + d_dot * input.dt_s;
    if adapting {
        state.m_hat_kg = m_next;
        state.theta_hat_n = theta_next;
        state.d_hat_n = d_next;
    }

    ControlOutput {
        errors,
        z_mps: z2,
        designed_n: designed,
        applied_n: applied,
        saturated,
        stall_guard,
    }
}
