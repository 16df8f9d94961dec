//! Online trim estimation (issue #15, item 3): learn, in flight, how far the airframe's
//! force departs from what the force→setpoint mapping believes, and correct the mapping —
//! so that a mis-calibrated airframe costs neither the mass estimate m̂ nor the formation.
//!
//! **What is estimated.** Two bounded terms of the mapping's calibration:
//! - ΔC_L0, a correction to the lift at zero angle of attack: the mapping flies
//!   C_L0 + ΔC_L0 (a cambered wing whose C_L0 is missing from `[limits]` has ΔC_L0 → C_L0);
//! - k_T, the thrust gain: the engine makes k_T times the thrust the mapping's curve says
//!   at the same throttle, so the mapping is asked for T/k_T.
//!
//! **What is measured.** The force the airframe actually made, in the paper's sense
//! (F = [T, L sin φ, L cos φ], drag removed). From two velocity samples,
//! a = Δv/Δt, and Eq. (3) solved for F with the configured mass m₀:
//! F_meas = βᵀ·m₀(a + g ẑ) + [D(V, L_meas), 0, 0]   (β of Eq. 6, D of Eq. 4).
//! The prediction F_pred is what the believed model, with the present corrections, says
//! the setpoint flown over that interval makes on this path (clipping included, thrust
//! through the believed engine lag `engine_tau_s`). It goes through the same low-pass
//! filter as the measurement, so the residual r = F_meas − F_pred compares like with like.
//!
//! **The update** is integral action on r, in the units of each term:
//! - dΔC_L0/dt = (r·n_L)/(q̄S·τ_L), n_L = (0, sin φ, cos φ) the predicted lift's
//!   direction; frozen while the mapping clips C_L at stall;
//! - d ln k_T/dt = r_x·T_pred/((T_pred² + T_f²)·τ_T), a normalised gradient whose
//!   regressor is the predicted thrust (T_f = 10 % of full thrust): where no thrust is
//!   made, no gain can be seen, and the update fades;
//!
//! each projected onto its box (|ΔC_L0| ≤ `max_cl0_correction`, k_T in `thrust_gain`).
//! A saturated channel does not wind up: the prediction is of the clipped setpoint.
//!
//! **Why m̂ survives.** The estimator anchors the force on the configured mass m₀, not on
//! the controller's m̂. Once r → 0 the airframe delivers the asked F, and Eq. (3) with
//! mass m₀ holds again: the controller's regressor (gravity is always in it) sees the
//! plant it was designed for, and m̂ returns to m₀ instead of absorbing the lift offset
//! (the JSBSim flight: m̂ fell from 1000 kg to 320–440 kg).
//!
//! **Stability and its limits.** Each channel is an integrator closed around a static,
//! monotone map (∂L/∂ΔC_L0 = −q̄S·C_Lα,true/C_Lα,believed < 0; ∂T/∂ln k_T = −T < 0) seen
//! through the airframe's lags (attitude loop, engine τ, the filter). With τ_L and τ_T
//! several times those lags the loop is a slow integrator around a fast stable system
//! (singular perturbation): it converges, and the controller's Lyapunov argument holds on
//! the slow manifold where F_delivered = F_asked. The limits, stated plainly:
//! - ΔC_L0 is one constant: a lift-curve slope error shows as a ΔC_L0 that moves with α;
//! - k_T is one gain: a curve with the wrong shape is right only near the thrust flown;
//! - with τ near the airframe's lags the integrators can ring, and far above them the
//!   trim is too slow for a fast airframe's transient (the small UAV, whose missing C_L0
//!   is more than its weight, dives to its floor with τ = 1 s); the defaults scale with
//!   the engine lag ([`TrimConfig::for_engine`]).
//! - a wrong configured mass *and* a missing C_L0 are one error in steady flight: the
//!   trim takes it all, and m̂ settles at m₀, not at the true mass. (A joint Kalman
//!   filter on [m, k_T, ΔC_L0], tried, learnt mostly from the closing transients, where
//!   the unmodelled attitude lag dominates, and ran to its bounds within 2 s.)
//!
//! Pure: the caller brings the samples and their times.

use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::aircraft::{force_from_acceleration, Airframe};
use skein_sitl::mapping::{
    force_to_setpoint, setpoint_to_force, upright_lift_and_bank, AirframeLimits, Clipped, FlightPath,
};

use crate::control::envelope::Envelope;
use crate::control::Vec3;

/// The mapping a force goes through on `path`: `limits` with the trim's C_L0 correction
/// and its thrust gain when there is a trim, else `limits` as they are.
pub fn envelope(
    trim: Option<&TrimEstimator>,
    path: &FlightPath,
    airframe: &Airframe,
    limits: &AirframeLimits,
) -> Envelope {
    Envelope {
        path: *path,
        airframe: *airframe,
        limits: trim.map_or(*limits, |t| t.corrected_limits(limits)),
        thrust_gain: trim.map_or(1.0, |t| t.estimate().thrust_gain),
    }
}

/// Samples further apart than this restart the estimator's difference (a gap in
/// telemetry is not an acceleration).
pub const MAX_SAMPLE_GAP_S: f64 = 0.5;

/// A differenced acceleration above this (10 g) is not flight: the sample is skipped.
pub const MAX_ACCEL_MPS2: f64 = 100.0;

/// The thrust gain's regressor floor, as a share of full thrust: below it the gain's
/// update fades (at zero thrust no gain can be seen).
pub const THRUST_REGRESSOR_FLOOR: f64 = 0.1;

/// How the estimator adapts (`[limits.trim]`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrimConfig {
    /// Time constant of the ΔC_L0 integrator, s.
    pub lift_tau_s: f64,
    /// Time constant of the thrust-gain integrator, s.
    pub thrust_tau_s: f64,
    /// The low-pass on the differenced velocity and on the predicted force, s.
    pub filter_tau_s: f64,
    /// |ΔC_L0| bound.
    pub max_cl0_correction: f64,
    /// [min, max] of k_T.
    pub thrust_gain: [f64; 2],
    /// The engine's lag as the mapping believes it, s (`calibrate` measures it).
    pub engine_tau_s: f64,
}

impl Default for TrimConfig {
    /// For an engine of 0.5 s.
    fn default() -> Self {
        Self::for_engine(0.5)
    }
}

impl TrimConfig {
    /// The defaults for an engine lag of `engine_tau_s`: the integrators at 2× (lift) and
    /// 4× (thrust) of it, never faster than 0.2 s and 0.4 s (the light aircraft's 1.5 s
    /// engine gives 3 s and 6 s; the small UAV's 0.15 s motor 0.3 s and 0.6 s).
    pub fn for_engine(engine_tau_s: f64) -> Self {
        Self {
            lift_tau_s: (2.0 * engine_tau_s).max(0.2),
            thrust_tau_s: (4.0 * engine_tau_s).max(0.4),
            filter_tau_s: 0.2,
            max_cl0_correction: 0.6,
            thrust_gain: [0.25, 4.0],
            engine_tau_s,
        }
    }
}

/// The current corrections.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrimEstimate {
    pub delta_cl0: f64,
    pub thrust_gain: f64,
}

/// One vehicle's estimator.
#[derive(Debug, Clone, PartialEq)]
pub struct TrimEstimator {
    config: TrimConfig,
    /// m₀, kg: the configured mass the measured force is anchored on.
    mass_kg: f64,
    delta_cl0: f64,
    ln_gain: f64,
    /// The last velocity sample (time, NEU velocity).
    last_sample: Option<(f64, Vec3)>,
    /// Filtered acceleration (NEU) and predicted force (wind axes); `None` before the
    /// first difference.
    filtered: Option<(Vec3, Vec3)>,
    /// The setpoint flown over the interval that ends at the next sample, and what the
    /// mapping clipped to make it.
    sent: Option<(AttitudeSetpoint, Clipped)>,
    /// The believed engine's thrust, N: the predicted thrust through `engine_tau_s`.
    engine_thrust_n: Option<f64>,
}

impl TrimEstimator {
    pub fn new(config: TrimConfig, mass_kg: f64) -> Self {
        Self {
            config,
            mass_kg,
            delta_cl0: 0.0,
            ln_gain: 0.0,
            last_sample: None,
            filtered: None,
            sent: None,
            engine_thrust_n: None,
        }
    }

    pub fn estimate(&self) -> TrimEstimate {
        TrimEstimate {
            delta_cl0: self.delta_cl0,
            thrust_gain: self.ln_gain.exp(),
        }
    }

    /// Takes the velocity sample at `t_s` (NEU), updates the estimate from the interval
    /// since the last one, then maps `asked_wind_n` through the corrected calibration on
    /// `path` (the path the setpoint will act on, which the caller may predict ahead).
    /// `sample: None` (no new telemetry) maps without learning. Never returns a NaN: a
    /// non-finite sample is ignored and the mapping clamps as it always does.
    pub fn map(
        &mut self,
        sample: Option<(f64, Vec3)>,
        asked_wind_n: &Vec3,
        path: &FlightPath,
        airframe: &Airframe,
        limits: &AirframeLimits,
    ) -> (AttitudeSetpoint, Clipped) {
        if let Some((t_s, vel)) = sample.filter(|(t, v)| t.is_finite() && v.iter().all(|x| x.is_finite())) {
            let measured_path = FlightPath::from_velocity(&vel, &path.axes);
            self.observe(t_s, &vel, &measured_path, airframe, limits);
        }
        let out = self.map_only(asked_wind_n, path, airframe, limits);
        self.sent = Some(out);
        out
    }

    /// Maps through the corrected calibration without learning, and forgets the interval
    /// under way: for a setpoint the vehicle will not fly (a preview before it obeys).
    pub fn map_without_learning(
        &mut self,
        asked_wind_n: &Vec3,
        path: &FlightPath,
        airframe: &Airframe,
        limits: &AirframeLimits,
    ) -> (AttitudeSetpoint, Clipped) {
        self.last_sample = None;
        self.filtered = None;
        self.sent = None;
        self.engine_thrust_n = None;
        self.map_only(asked_wind_n, path, airframe, limits)
    }

    fn map_only(
        &self,
        asked_wind_n: &Vec3,
        path: &FlightPath,
        airframe: &Airframe,
        limits: &AirframeLimits,
    ) -> (AttitudeSetpoint, Clipped) {
        let gain = self.ln_gain.exp();
        let to_map = Vec3::new(asked_wind_n.x / gain, asked_wind_n.y, asked_wind_n.z);
        force_to_setpoint(&to_map, path, airframe, &self.corrected_limits(limits))
    }

    /// `limits` with C_L0 + ΔC_L0.
    pub fn corrected_limits(&self, limits: &AirframeLimits) -> AirframeLimits {
        AirframeLimits {
            cl0: limits.cl0 + self.delta_cl0,
            ..*limits
        }
    }

    fn observe(
        &mut self,
        t_s: f64,
        vel: &Vec3,
        path: &FlightPath,
        airframe: &Airframe,
        limits: &AirframeLimits,
    ) {
        let previous = self.last_sample.replace((t_s, *vel));
        let Some((t0, v0)) = previous else { return };
        let dt_s = t_s - t0;
        if !(dt_s > 0.0 && dt_s <= MAX_SAMPLE_GAP_S) {
            self.filtered = None;
            return;
        }
        let Some((sent, clipped)) = self.sent else { return };
        let gain = self.ln_gain.exp();
        // What the believed (corrected) model says the setpoint flown makes on this path,
        // its thrust through the believed engine lag: clipping is in it, so a saturated
        // channel is compared with what it could make and nothing winds up.
        let mut predicted = setpoint_to_force(&sent, path, airframe, &self.corrected_limits(limits));
        predicted.x *= gain;
        let engine = 1.0 - (-dt_s / self.config.engine_tau_s.max(1e-9)).exp();
        let thrust_n = self
            .engine_thrust_n
            .map_or(predicted.x, |t| t + (predicted.x - t) * engine);
        self.engine_thrust_n = Some(thrust_n);
        predicted.x = thrust_n;
        let accel = (vel - v0) / dt_s;
        let plausible = accel.norm() <= MAX_ACCEL_MPS2; // false for a NaN too
        if !plausible {
            // No airframe does this (or a sample lies): learn nothing from it.
            self.filtered = None;
            return;
        }
        let blend = 1.0 - (-dt_s / self.config.filter_tau_s.max(1e-9)).exp();
        let (accel_f, predicted_f) = match self.filtered {
            None => (accel, predicted),
            Some((a, f)) => (a + (accel - a) * blend, f + (predicted - f) * blend),
        };
        self.filtered = Some((accel_f, predicted_f));
        let measured =
            force_from_acceleration(self.mass_kg, &accel_f, &path.axes, path.airspeed_mps, airframe);
        let residual = measured - predicted_f;
        if !(residual.iter().all(|x| x.is_finite()) && predicted_f.x.is_finite()) {
            self.filtered = None;
            return;
        }
        let qbar_s = path.qbar_s(airframe);
        if !clipped.lift && qbar_s > 0.0 {
            let (_, bank) = upright_lift_and_bank(predicted_f.y, predicted_f.z);
            let along_lift = residual.y * bank.sin() + residual.z * bank.cos();
            let bound = self.config.max_cl0_correction;
            self.delta_cl0 =
                (self.delta_cl0 + dt_s * along_lift / (qbar_s * self.config.lift_tau_s)).clamp(-bound, bound);
        }
        // Normalised gradient on ln k_T: the regressor is the predicted thrust itself, so
        // near zero thrust (where the gain cannot be seen) the update fades out.
        let floor_n = THRUST_REGRESSOR_FLOOR * limits.max_thrust_n;
        let step = residual.x * predicted_f.x / (predicted_f.x * predicted_f.x + floor_n * floor_n);
        let [lo, hi] = self.config.thrust_gain;
        self.ln_gain = (self.ln_gain + dt_s * step / self.config.thrust_tau_s).clamp(lo.ln(), hi.ln());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use skein_sitl::aircraft::WindAxes;
    use skein_sitl::aircraft::GRAVITY_MPS2;

    const MASS_KG: f64 = 1000.0;

    fn airframe() -> Airframe {
        Airframe {
            rho_kgpm3: 1.225,
            wing_area_m2: 16.2,
            cd0: 0.027,
            k_d: 0.054,
            k_n: 1.0,
            min_airspeed_mps: 1.0,
        }
    }

    fn believed() -> AirframeLimits {
        AirframeLimits {
            max_thrust_n: 2200.0,
            max_bank_rad: 35f64.to_radians(),
            min_pitch_rad: -15f64.to_radians(),
            max_pitch_rad: 15f64.to_radians(),
            cl_alpha_per_rad: 4.92,
            cl_max: 1.5,
            cl0: 0.0,
            thrust_curve: None,
            min_lift_n: f64::NEG_INFINITY,
        }
    }

    /// Flies a point mass by Eq. (3) for `seconds` at 1 kHz, the trim mapping at 50 Hz
    /// the force of level flight at 50 m/s ([D, 0, m g], a speed hold and a climb damper),
    /// the truth making C_L0 = `true_cl0` and `true_gain` times the believed thrust.
    /// Returns the estimator and the final velocity.
    fn fly(true_cl0: f64, true_gain: f64, seconds: f64) -> (TrimEstimator, Vec3) {
        let a = airframe();
        let truth = AirframeLimits {
            cl0: true_cl0,
            max_thrust_n: 2200.0 * true_gain,
            ..believed()
        };
        let config = TrimConfig {
            engine_tau_s: 1e-3,
            ..TrimConfig::default()
        };
        let mut trim = TrimEstimator::new(config, MASS_KG);
        let mut vel = Vec3::new(0.0, 50.0, 0.0);
        let mut axes = WindAxes::default();
        let mut sp = None;
        let dt_s = 1e-3;
        for tick in 0..(seconds / dt_s) as usize {
            let path = FlightPath::from_velocity(&vel, &axes);
            axes = path.axes;
            if tick % 20 == 0 {
                let weight_n = MASS_KG * GRAVITY_MPS2;
                // Level flight at 50 m/s: the drag and the weight, with a speed hold and a
                // climb-rate damper (0.2 /s and 0.5 /s) so the point mass has no phugoid.
                let hold_n = MASS_KG * 0.2 * (50.0 - path.airspeed_mps);
                let damp_n = -MASS_KG * 0.5 * vel.z;
                let asked = Vec3::new(
                    a.drag_n(path.airspeed_mps, weight_n) + hold_n,
                    0.0,
                    weight_n + damp_n,
                );
                sp = Some(
                    trim.map(Some((tick as f64 * dt_s, vel)), &asked, &path, &a, &believed())
                        .0,
                );
            }
            let f = setpoint_to_force(&sp.unwrap(), &path, &a, &truth);
            let drag = a.drag_n(path.airspeed_mps, f.y.hypot(f.z));
            let accel = (path.axes.to_inertial(&f) - path.axes.e_v() * drag) / MASS_KG
                - Vec3::new(0.0, 0.0, GRAVITY_MPS2);
            vel += accel * dt_s;
        }
        (trim, vel)
    }

    #[test]
    fn learns_a_missing_cl0_and_a_doubled_thrust() {
        let (trim, vel) = fly(0.28, 2.0, 60.0);
        let e = trim.estimate();
        assert!((e.delta_cl0 - 0.28).abs() < 0.01, "{e:?}");
        assert!((e.thrust_gain - 2.0).abs() < 0.02, "{e:?}");
        // And the airframe then makes the asked force: level flight at 50 m/s again.
        assert!(vel.z.abs() < 0.05 && (vel.norm() - 50.0).abs() < 0.5, "{vel:?}");
    }

    #[test]
    fn learns_a_weaker_engine_and_a_lift_surplus_of_the_other_sign() {
        let (trim, _) = fly(-0.1, 0.6, 60.0);
        let e = trim.estimate();
        assert!((e.delta_cl0 + 0.1).abs() < 0.01, "{e:?}");
        assert!((e.thrust_gain - 0.6).abs() < 0.01, "{e:?}");
    }

    #[test]
    fn a_calibrated_mapping_learns_nothing() {
        let (trim, vel) = fly(0.0, 1.0, 30.0);
        let e = trim.estimate();
        assert!(e.delta_cl0.abs() < 1e-3, "{e:?}");
        assert!((e.thrust_gain - 1.0).abs() < 1e-3, "{e:?}");
        assert!(vel.z.abs() < 1e-3, "{vel:?}");
    }

    #[test]
    fn the_corrections_stay_in_their_box() {
        let (trim, _) = fly(1.2, 10.0, 60.0);
        let e = trim.estimate();
        let c = TrimConfig::default();
        assert!(e.delta_cl0 <= c.max_cl0_correction, "{e:?}");
        assert!(e.thrust_gain <= c.thrust_gain[1] * (1.0 + 1e-12), "{e:?}");
    }

    #[test]
    fn hostile_samples_never_make_a_nan() {
        let a = airframe();
        let mut trim = TrimEstimator::new(TrimConfig::default(), MASS_KG);
        let path = FlightPath::from_velocity(&Vec3::new(0.0, 50.0, 0.0), &WindAxes::default());
        let asked = Vec3::new(800.0, 0.0, 9810.0);
        let samples = [
            Some((0.0, Vec3::new(0.0, 50.0, 0.0))),
            Some((0.02, Vec3::new(f64::NAN, 50.0, 0.0))),
            Some((0.04, Vec3::new(0.0, 1e300, -1e300))),
            Some((f64::INFINITY, Vec3::zeros())),
            Some((0.06, Vec3::new(0.0, -1e300, 1e300))),
            Some((0.05, Vec3::new(0.0, 50.0, 0.0))),
        ];
        for s in samples {
            let (sp, _) = trim.map(s, &asked, &path, &a, &believed());
            for x in [sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust] {
                assert!(x.is_finite(), "{sp:?}");
            }
            assert!((0.0..=1.0).contains(&sp.thrust));
            let e = trim.estimate();
            assert!(e.delta_cl0.is_finite() && e.thrust_gain.is_finite(), "{e:?}");
        }
    }
}
