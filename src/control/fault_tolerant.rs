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

use super::{
    apply_limits, CommonConfig, ControlOutput, NominalModel, Prologue, SignSmoothing, StepInput, Vec3,
};
use skein_sitl::aircraft::GRAVITY_NEU;

/// The fault-tolerant law's own settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FaultTolerantOptions {
    /// γ_i⁽ʲ⁾ of Eq. (31).
    pub gamma: Vec3,
    /// κ_i of Eq. (32) (the paper's δ_i).
    pub kappa: f64,
    pub sign: SignSmoothing,
}

/// One vehicle's controller (26).
#[derive(Debug, Clone)]
pub struct FaultTolerant {
    common: CommonConfig,
    options: FaultTolerantOptions,
    m_hat_kg: f64,
    theta_hat_n: Vec3,
    theta_hat0_n: Vec3,
    d_hat_n: f64,
    d_hat0_n: f64,
    nominal: NominalModel,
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
            m_hat_kg: m_hat0_kg,
            theta_hat_n: theta_hat0_n,
            theta_hat0_n,
            d_hat_n: d_hat0_n,
            d_hat0_n,
            nominal: NominalModel::new(&common.airframe),
        }
    }

    pub fn mass_estimate_kg(&self) -> f64 {
        self.m_hat_kg
    }

    pub fn theta_hat_n(&self) -> Vec3 {
        self.theta_hat_n
    }

    pub fn d_hat_n(&self) -> f64 {
        self.d_hat_n
    }

    pub fn step(&mut self, input: &StepInput<'_>) -> ControlOutput {
        let g = self.common.gains;
        let Prologue {
            errors,
            r,
            r_dot,
            beta,
            alpha,
        } = Prologue::new(&mut self.nominal, input);
        let (e1, e2) = (errors.e1_m, errors.e2_mps);

        let z2 = e2 + g.k1 * e1 + r;
        let y = GRAVITY_NEU - input.reference.acc_neu_mps2 + g.k1 * e2 + r_dot;
        let sg = self.options.sign.apply(&z2);
        // Eq. (27) + (28) + (29), all through βᵀ.
        let f1 = -alpha - self.m_hat_kg * y - g.k3 * z2 - e1 - r;
        let f2 = -self.theta_hat_n.component_mul(&sg);
        let f3 = -self.d_hat_n * sg;
        let designed = beta.to_wind(&(f1 + f2 + f3));
        let (applied, saturated, stall_guard) =
            apply_limits(&self.common, &designed, input.own.vel_neu_mps.norm());
        self.nominal.remember(&applied);

        let adapt = &self.common.adaptation;
        if !(saturated && adapt.freeze_while_saturated) {
            // Eq. (30).
            self.m_hat_kg = adapt.integrate_mass(self.m_hat_kg, g.lambda * z2.dot(&y), input.dt_s);
            let grow = z2.amax() >= adapt.dead_zone_mps;
            let z_abs = if grow { z2.abs() } else { Vec3::zeros() };
            // Eq. (31) and (32), with optional σ-leakage towards the initial estimate.
            let theta_dot = self.options.gamma.component_mul(&z_abs)
                - adapt.leakage_sigma * (self.theta_hat_n - self.theta_hat0_n);
            let d_dot =
                self.options.kappa * z_abs.sum() - adapt.leakage_sigma * (self.d_hat_n - self.d_hat0_n);
            self.theta_hat_n += theta_dot * input.dt_s;
            self.d_hat_n += d_dot * input.dt_s;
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
}
