//! Controller (20): adaptive backstepping with a command filter under input saturation
//! (Eq. 12–21), in the compensated-error form of PAPER.md (erratum E4).
//!
//! As printed, H_i contains ż_i1 = γ̇_i − ξ̇_i and ξ̇_i depends on f_i through ΔF_i, so (20)
//! is an algebraic loop that collapses to sat(f) = f₀ and has no solution while saturated.
//! The compensated form removes the loop:
//!
//! - γ_v = −k1·e1 − r (Eq. 14), γ̇_v = −k1·e2 − ṙ
//! - Y = ε − p̈ᵈ − γ̇_v, z2 = e2 − γ_v (Eq. 13), s = z2 − ξ
//! - f = βᵀ(−α − m̂·Y − k2·ξ − k3·s − e1 − r), F = sat(f) (Eq. 8)
//! - m̂·ξ̇ = −k2·ξ − β·ΔF (Eq. 18), m̂̇ = λ·sᵀ(Y − ξ̇) (the role of Eq. 21)
//!
//! With it, m·ṡ = m̃(Y − ξ̇) − k3·s − e1 − r, and V = ½Σ m sᵀs + V1 + Σ m̃²/(2λ) has
//! V̇ = −k3Σ|s|² − Σ(e1 + r)ᵀ(k1·e1 + r) + Σ(e1 + r)ᵀξ, non-increasing once ξ = 0.
//!
//! The `Literal` variant evaluates (20) as printed, breaking the loop with the previous
//! step's ξ̇. It winds up and diverges; it is kept to show that.

use super::{apply_limits, CommonConfig, ControlOutput, NominalModel, Prologue, StepInput, Vec3};
use skein_sitl::aircraft::GRAVITY_NEU;

/// Which form of (20) to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum BacksteppingVariant {
    /// The compensated-error command filter (PAPER.md). Bounded and convergent.
    #[default]
    Compensated,
    /// Eq. (20) as printed, with the previous ξ̇ in H. Diverges under saturation.
    Literal,
}

/// One vehicle's controller (20).
#[derive(Debug, Clone)]
pub struct Backstepping {
    common: CommonConfig,
    variant: BacksteppingVariant,
    /// Command-filter state ξ_i (Eq. 18).
    xi: Vec3,
    /// m̂_i.
    m_hat_kg: f64,
    /// ξ̇ of the previous step (the literal variant's loop breaker).
    last_xi_dot: Vec3,
    /// How much longer m̂ stays held after the last saturated step, s
    /// ([`super::AdaptationOptions::hold_while_xi_decays`]).
    hold_s: f64,
    nominal: NominalModel,
}

impl Backstepping {
    /// Replaces k1, k2, k3 and λ; the filter and estimates keep their values.
    pub fn set_gains(&mut self, gains: super::Gains) {
        self.common.gains = gains;
    }

    pub fn new(common: CommonConfig, variant: BacksteppingVariant, m_hat0_kg: f64, xi0: Vec3) -> Self {
        Self {
            common,
            variant,
            xi: xi0,
            m_hat_kg: m_hat0_kg,
            last_xi_dot: Vec3::zeros(),
            hold_s: 0.0,
            nominal: NominalModel::new(&common.airframe),
        }
    }

    pub fn xi(&self) -> Vec3 {
        self.xi
    }

    pub fn mass_estimate_kg(&self) -> f64 {
        self.m_hat_kg
    }

    pub(super) fn common(&self) -> &CommonConfig {
        &self.common
    }

    pub(super) fn nominal(&self) -> &NominalModel {
        &self.nominal
    }

    /// One step: computes F_i from the input and advances ξ_i and m̂_i by `dt_s`.
    pub fn step(&mut self, input: &StepInput<'_>) -> ControlOutput {
        let g = &self.common.gains;
        let Prologue {
            errors,
            r,
            r_dot,
            beta,
            alpha,
            speed_mps,
        } = Prologue::new(&mut self.nominal, input);
        let (e1, e2) = (errors.e1_m, errors.e2_mps);

        // Eq. (14) and its derivative.
        let gamma_v = -g.k1 * e1 - r;
        let gamma_v_dot = -g.k1 * e2 - r_dot;
        // Eq. (13).
        let z2 = e2 - gamma_v;
        let base = GRAVITY_NEU - input.reference.acc_neu_mps2;

        let (regressor, z, designed_inertial) = match self.variant {
            BacksteppingVariant::Compensated => {
                let y = base - gamma_v_dot;
                let s = z2 - self.xi;
                (
                    y,
                    s,
                    -alpha - self.m_hat_kg * y - g.k2_times(&beta, &self.xi) - g.k3_times(&beta, &s) - e1 - r,
                )
            }
            BacksteppingVariant::Literal => {
                // H = ε − p̈ᵈ − ż1 with ż1 = γ̇ − ξ̇ (Eq. 12, 19), ξ̇ from the last step.
                let h = base - (gamma_v_dot - self.last_xi_dot);
                (
                    h,
                    z2,
                    -alpha
                        - self.m_hat_kg * h
                        - g.k2_times(&beta, &self.xi)
                        - g.k3_times(&beta, &z2)
                        - e1
                        - r,
                )
            }
        };
        // Eq. (20): f = β⁻¹(…) = βᵀ(…).
        let designed = beta.to_wind(&designed_inertial);
        let (applied, saturated, stall_guard) =
            apply_limits(&self.common, &designed, speed_mps, input.envelope);
        self.nominal.remember(&applied);

        // Eq. (18): m̂·ξ̇ = −k2·ξ − β·ΔF.
        let delta_inertial = beta.to_inertial(&(designed - applied));
        let xi_dot = (-g.k2_times(&beta, &self.xi) - delta_inertial) / self.m_hat_kg;
        // Eq. (21)'s role: m̂̇ = λ·zᵀ(Y − ξ̇) (z = s; for the literal form, z2 and H).
        let adapt = &self.common.adaptation;
        if adapt.hold_while_xi_decays {
            self.hold_s = if saturated {
                // ξ's slowest decay, m̂/min(k2), three times over.
                let k2_min = g.per_axis.map_or(g.k2, |a| a.k2_wind.min());
                3.0 * self.m_hat_kg / k2_min.max(1e-9)
            } else {
                (self.hold_s - input.dt_s).max(0.0)
            };
        }
        let frozen = (saturated || self.hold_s > 0.0) && adapt.freeze_while_saturated;
        if !frozen {
            let rate = g.lambda * z.dot(&(regressor - xi_dot));
            self.m_hat_kg = self
                .common
                .adaptation
                .integrate_mass(self.m_hat_kg, rate, input.dt_s);
        }
        self.xi += xi_dot * input.dt_s;
        self.last_xi_dot = xi_dot;

        ControlOutput {
            errors,
            z_mps: z,
            designed_n: designed,
            applied_n: applied,
            saturated,
            stall_guard,
        }
    }
}
