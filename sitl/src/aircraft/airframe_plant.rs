//! The airframe plant (issue #15): an emulated aircraft that is *not* the controller's
//! model, so that the tests can see what a real wing and engine do to the paper's law.
//!
//! The paper's plant turns a setpoint into the force the mapping meant, at once. This one
//! flies it through what a light aircraft has in between:
//! - an attitude loop: roll and pitch follow their setpoints as second-order systems
//!   (natural frequency ω, damping ζ) with rate limits, as PX4's fixed-wing attitude
//!   controller and the airframe's inertia give them; yaw is coordinated (no sideslip: the
//!   body is the flight path's axes banked by φ and pitched by α, R_x(φ)·R_y(α), and its
//!   yaw is whatever that makes it), as PX4 flies a fixed wing, whatever yaw was asked;
//! - a lift curve C_L = C_L0 + C_Lα·α up to the stall at C_L,max, and beyond it a lift that
//!   falls with α (`post_stall_cl_per_rad`) to half of C_L,max;
//! - thrust from a throttle × airspeed table ([`ThrustCurve`]), reached through a
//!   first-order engine lag τ (or several in series, `engine_stages`).
//!
//! The translational dynamics stay Eq. (3): the force computed here, F = [T, L sin φ,
//! L cos φ] in wind axes, enters [`super::Plant`] exactly as the paper's does (with its drag
//! polar, faults, disturbances and gusts).

use super::thrust::ThrustCurve;
use super::{Airframe, Vec3};
use crate::mapping::{bank_and_alpha, body_attitude, AirframeLimits, FlightPath};
use skein_protocol::setpoint::{quaternion_from_euler, AttitudeSetpoint};

/// The attitude loop's response: per axis ẍ = ω²(x_cmd − x) − 2ζω·ẋ, |ẋ| ≤ the rate limit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeLoop {
    pub omega_rad_s: f64,
    pub zeta: f64,
    pub max_roll_rate_rad_s: f64,
    pub max_pitch_rate_rad_s: f64,
}

/// What the real aircraft is: its lift curve, thrust, engine lag and attitude loop.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirframeModel {
    pub cl0: f64,
    pub cl_alpha_per_rad: f64,
    /// Stall C_L (positive stall; the negative stall is at −C_L,max).
    pub cl_max: f64,
    /// dC_L/dα beyond the stall, per radian (≤ 0: lift falls as α grows).
    pub post_stall_cl_per_rad: f64,
    pub thrust: ThrustCurve,
    /// Engine (and propeller) lag: with one stage, thrust reaches 63 % of a step in this
    /// time, s; with more, each stage's time constant.
    pub engine_tau_s: f64,
    /// The engine lag as this many equal first-order lags in series (1 to
    /// [`MAX_ENGINE_STAGES`]). A real engine is often more than one: JSBSim's Cessna 172P
    /// follows two of 0.7 s (10 % of a step in 0.4 s, 63 % in 1.5 s, 95 % in 3.0 s).
    pub engine_stages: usize,
    pub attitude: AttitudeLoop,
}

/// The most first-order lags the engine model chains.
pub const MAX_ENGINE_STAGES: usize = 4;

impl AirframeModel {
    /// C_L at angle of attack `alpha_rad`: linear to the stall, then falling, never below
    /// half the stall C_L in magnitude.
    pub fn cl(&self, alpha_rad: f64) -> f64 {
        let linear = self.cl0 + self.cl_alpha_per_rad * alpha_rad;
        let stall_pos = (self.cl_max - self.cl0) / self.cl_alpha_per_rad;
        let stall_neg = (-self.cl_max - self.cl0) / self.cl_alpha_per_rad;
        if alpha_rad > stall_pos {
            (self.cl_max + self.post_stall_cl_per_rad * (alpha_rad - stall_pos)).max(0.5 * self.cl_max)
        } else if alpha_rad < stall_neg {
            (-self.cl_max - self.post_stall_cl_per_rad * (alpha_rad - stall_neg)).min(-0.5 * self.cl_max)
        } else {
            linear
        }
    }

    /// The mapping an autopilot that knows this airframe would use: its own lift curve and
    /// thrust table, with `base`'s attitude limits.
    pub fn true_limits(&self, base: &AirframeLimits) -> AirframeLimits {
        AirframeLimits {
            cl0: self.cl0,
            cl_alpha_per_rad: self.cl_alpha_per_rad,
            cl_max: self.cl_max,
            thrust_curve: Some(self.thrust),
            ..*base
        }
    }
}

/// The airframe's state beyond the point mass: attitude, rates and engine thrust.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirframeDynamics {
    pub model: AirframeModel,
    roll_rad: f64,
    roll_rate_rad_s: f64,
    pitch_rad: f64,
    pitch_rate_rad_s: f64,
    thrust_n: f64,
    /// The engine's stages before the last (`thrust_n`), N: only the first
    /// `engine_stages − 1` are used.
    stage_n: [f64; MAX_ENGINE_STAGES - 1],
    /// Bank and angle of attack relative to the flight path at the last step: the
    /// coordinated yaw of the next step starts from them.
    bank_rad: f64,
    alpha_rad: f64,
    started: bool,
}

impl AirframeDynamics {
    pub fn new(model: AirframeModel) -> Self {
        Self {
            model,
            roll_rad: 0.0,
            roll_rate_rad_s: 0.0,
            pitch_rad: 0.0,
            pitch_rate_rad_s: 0.0,
            thrust_n: 0.0,
            stage_n: [0.0; MAX_ENGINE_STAGES - 1],
            bank_rad: 0.0,
            alpha_rad: 0.0,
            started: false,
        }
    }

    /// The attitude flown now (roll, pitch), rad.
    pub fn attitude_rad(&self) -> (f64, f64) {
        (self.roll_rad, self.pitch_rad)
    }

    /// The whole attitude flown now on `path` (roll, pitch, and the coordinated yaw), rad.
    pub fn euler_rad(&self, path: &FlightPath) -> (f64, f64, f64) {
        let (_, _, yaw) = body_attitude(path, self.bank_rad, self.alpha_rad);
        (self.roll_rad, self.pitch_rad, yaw)
    }

    pub fn thrust_n(&self) -> f64 {
        self.thrust_n
    }

    /// One step of `dt_s` towards roll, pitch (rad) and throttle (0–1) on `path`; returns
    /// the wind-axes force the aircraft makes over the step. Inputs that are not finite
    /// read as level, idle. The first step starts trimmed at its command (the aircraft was
    /// flying it before the run).
    pub fn step(
        &mut self,
        roll_rad: f64,
        pitch_rad: f64,
        throttle: f64,
        path: &FlightPath,
        airframe: &Airframe,
        dt_s: f64,
    ) -> Vec3 {
        let finite = |x: f64| if x.is_finite() { x } else { 0.0 };
        let (roll_cmd, pitch_cmd, throttle) = (
            finite(roll_rad),
            finite(pitch_rad),
            finite(throttle).clamp(0.0, 1.0),
        );
        let airspeed = path.airspeed_mps;
        let target_n = self.model.thrust.thrust_n(throttle, airspeed);
        if !self.started {
            self.started = true;
            (self.roll_rad, self.pitch_rad, self.thrust_n) = (roll_cmd, pitch_cmd, target_n);
            self.stage_n = [target_n; MAX_ENGINE_STAGES - 1];
            for _ in 0..20 {
                self.coordinate(path);
            }
        }
        let a = self.model.attitude;
        let axis = |x: &mut f64, rate: &mut f64, cmd: f64, max_rate: f64| {
            // Semi-implicit Euler: the rate first, then the angle from the new rate (stable
            // for ω·dt ≪ 1, which a millisecond plant step is).
            let accel = a.omega_rad_s * a.omega_rad_s * (cmd - *x) - 2.0 * a.zeta * a.omega_rad_s * *rate;
            *rate = (*rate + accel * dt_s).clamp(-max_rate, max_rate);
            *x += *rate * dt_s;
        };
        axis(
            &mut self.roll_rad,
            &mut self.roll_rate_rad_s,
            roll_cmd,
            a.max_roll_rate_rad_s,
        );
        axis(
            &mut self.pitch_rad,
            &mut self.pitch_rate_rad_s,
            pitch_cmd,
            a.max_pitch_rate_rad_s,
        );
        let lag = if self.model.engine_tau_s > 0.0 {
            1.0 - (-dt_s / self.model.engine_tau_s).exp()
        } else {
            1.0
        };
        let stages = self.model.engine_stages.clamp(1, MAX_ENGINE_STAGES);
        let mut input_n = target_n;
        for stage in self.stage_n.iter_mut().take(stages - 1) {
            *stage += (input_n - *stage) * lag;
            input_n = *stage;
        }
        self.thrust_n += (input_n - self.thrust_n) * lag;
        self.coordinate(path);
        let lift = path.qbar_s(airframe) * self.model.cl(self.alpha_rad);
        Vec3::new(
            self.thrust_n,
            lift * self.bank_rad.sin(),
            lift * self.bank_rad.cos(),
        )
    }

    /// [`Self::step`] in a steady wind `wind_neu_mps`: the attitude loop, the lift and the
    /// thrust act on the air-relative path (v − w, at the airspeed), and the force comes
    /// back in the ground path's wind axes, which Eq. (3) takes: F_ground = β_gᵀ·β_a·F_air
    /// (both rotations, so |F| is kept). With no wind it is [`Self::step`], bit for bit.
    /// (The plant's drag already takes its magnitude from the airspeed.)
    #[allow(clippy::too_many_arguments)]
    pub fn step_in_wind(
        &mut self,
        roll_rad: f64,
        pitch_rad: f64,
        throttle: f64,
        ground: &FlightPath,
        vel_neu_mps: &Vec3,
        wind_neu_mps: &Vec3,
        airframe: &Airframe,
        dt_s: f64,
    ) -> Vec3 {
        let air = air_path(ground, vel_neu_mps, wind_neu_mps);
        let f_air = self.step(roll_rad, pitch_rad, throttle, &air, airframe, dt_s);
        change_path_axes(&air, ground, &f_air)
    }

    /// Bank and α of the flown roll and pitch with no sideslip. The coordinated yaw is that
    /// of R_z(χ)·R_y(γ)·R_x(φ)·R_y(α) for the last (φ, α); one refinement per millisecond
    /// step converges on the fixed point as the attitude settles (and exactly at rest).
    fn coordinate(&mut self, path: &FlightPath) {
        let (_, _, yaw) = body_attitude(path, self.bank_rad, self.alpha_rad);
        let (bank, alpha) = bank_and_alpha(path, quaternion_from_euler(self.roll_rad, self.pitch_rad, yaw));
        (self.bank_rad, self.alpha_rad) = (bank, alpha);
    }
}

/// The air-relative flight path of velocity `vel_neu_mps` in wind `wind_neu_mps` (the
/// ground path's axes where the air velocity is too slow to give its own).
pub fn air_path(ground: &FlightPath, vel_neu_mps: &Vec3, wind_neu_mps: &Vec3) -> FlightPath {
    if *wind_neu_mps == Vec3::zeros() {
        return *ground;
    }
    FlightPath::from_velocity(&(vel_neu_mps - wind_neu_mps), &ground.axes)
}

/// A force in the wind axes of path `from` as the same force in those of path `to`:
/// β_toᵀ·β_from·F (ground to air path, or back). The identity, bit for bit, when the two
/// paths are one (calm air).
pub fn change_path_axes(from: &FlightPath, to: &FlightPath, force_wind_n: &Vec3) -> Vec3 {
    if from == to {
        return *force_wind_n;
    }
    to.axes.to_wind(&from.axes.to_inertial(force_wind_n))
}

/// The setpoint an autopilot that knows its airspeed flies for `force_wind_n` (ground
/// path's wind axes) in wind `wind_neu_mps`: the force mapped on the air path, with its
/// own true calibration `limits`. How the SITL's and `sim`'s holds fly the airframe.
pub fn setpoint_on_air_path(
    force_wind_n: &Vec3,
    ground: &FlightPath,
    vel_neu_mps: &Vec3,
    wind_neu_mps: &Vec3,
    airframe: &Airframe,
    limits: &AirframeLimits,
) -> AttitudeSetpoint {
    let air = air_path(ground, vel_neu_mps, wind_neu_mps);
    let f_air = change_path_axes(ground, &air, force_wind_n);
    crate::mapping::force_to_setpoint(&f_air, &air, airframe, limits).0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aircraft::WindAxes;
    use crate::mapping::force_to_setpoint;

    fn model() -> AirframeModel {
        AirframeModel {
            cl0: 0.28,
            cl_alpha_per_rad: 4.92,
            cl_max: 1.5,
            post_stall_cl_per_rad: -2.0,
            thrust: ThrustCurve::new(
                &[0.0, 0.5, 0.7, 1.0],
                &[50.0],
                &[vec![0.0, 456.0, 1050.0, 2207.0]],
            )
            .unwrap(),
            engine_tau_s: 1.5,
            engine_stages: 1,
            attitude: AttitudeLoop {
                omega_rad_s: 4.0,
                zeta: 0.8,
                max_roll_rate_rad_s: 0.8,
                max_pitch_rate_rad_s: 0.5,
            },
        }
    }

    fn level(speed: f64) -> FlightPath {
        FlightPath::from_velocity(&Vec3::new(speed, 0.0, 0.0), &WindAxes::default())
    }

    #[test]
    fn the_lift_curve_stalls_and_falls() {
        let m = model();
        assert!((m.cl(0.0) - 0.28).abs() < 1e-12, "C_L0 at zero α");
        let stall = (m.cl_max - m.cl0) / m.cl_alpha_per_rad;
        assert!((m.cl(stall) - m.cl_max).abs() < 1e-12);
        assert!(m.cl(stall + 0.05) < m.cl_max, "past the stall lift falls");
        assert!(m.cl(stall + 10.0) >= 0.5 * m.cl_max - 1e-12);
        assert!(m.cl(-1.0) <= -0.5 * m.cl_max + 1e-12);
    }

    /// A mapping that knows the airframe gets, once the loops have settled, exactly the
    /// force it asked for: the steady state of the dynamics is the calibrated inverse.
    #[test]
    fn a_true_mapping_settles_on_the_asked_force() {
        let m = model();
        let airframe = Airframe {
            wing_area_m2: 16.2,
            ..Airframe::PAPER
        };
        let p = level(50.0);
        let want = Vec3::new(1050.0, 800.0, 9000.0);
        let limits = m.true_limits(&crate::mapping::AirframeLimits::PAPER);
        let (sp, clipped) = force_to_setpoint(&want, &p, &airframe, &limits);
        assert!(!clipped.any(), "{clipped:?}");
        let mut d = AirframeDynamics::new(m);
        // Start elsewhere: wings level, idle, then step to the command.
        d.step(0.0, 0.0, 0.0, &p, &airframe, 1e-3);
        let mut f = Vec3::zeros();
        for _ in 0..20_000 {
            f = d.step(sp.roll_rad, sp.pitch_rad, sp.thrust, &p, &airframe, 1e-3);
        }
        assert!((f - want).norm() < 1e-6 * want.norm(), "{f:?} vs {want:?}");
    }

    /// The engine lags: one τ after a throttle step, 63 % of the thrust change has come.
    #[test]
    fn thrust_follows_a_step_with_the_engine_lag() {
        let m = model();
        let p = level(50.0);
        let mut d = AirframeDynamics::new(m);
        d.step(0.0, 0.0, 0.5, &p, &Airframe::PAPER, 1e-3);
        let steps = (m.engine_tau_s / 1e-3).round() as usize;
        for _ in 0..steps {
            d.step(0.0, 0.0, 1.0, &p, &Airframe::PAPER, 1e-3);
        }
        let share = (d.thrust_n() - 456.0) / (2207.0 - 456.0);
        assert!((share - (1.0 - (-1.0f64).exp())).abs() < 1e-3, "{share}");
    }

    /// Two stages follow the closed form of two equal lags in series, 1 − (1 + t/τ)·e^(−t/τ):
    /// with τ = 0.7 s, 10.9 % of a throttle step at 0.4 s, 63.4 % at 1.5 s, 92.9 % at 3.0 s
    /// (JSBSim's c172p: 10 %, 63 %, 95 %).
    #[test]
    fn two_engine_stages_follow_two_lags_in_series() {
        let m = AirframeModel {
            engine_tau_s: 0.7,
            engine_stages: 2,
            ..model()
        };
        let p = level(50.0);
        let mut d = AirframeDynamics::new(m);
        d.step(0.0, 0.0, 0.5, &p, &Airframe::PAPER, 1e-4);
        let mut t_s = 0.0;
        for check_s in [0.4, 1.5, 3.0] {
            while t_s < check_s - 1e-9 {
                d.step(0.0, 0.0, 1.0, &p, &Airframe::PAPER, 1e-4);
                t_s += 1e-4;
            }
            let share = (d.thrust_n() - 456.0) / (2207.0 - 456.0);
            let x: f64 = check_s / 0.7;
            let want = 1.0 - (1.0 + x) * (-x).exp();
            assert!((share - want).abs() < 1e-3, "at {check_s} s: {share} vs {want}");
        }
    }

    /// The attitude loop obeys its rate limit: a 60° roll command takes at least 60°/rate.
    #[test]
    fn roll_is_rate_limited() {
        let m = model();
        let p = level(50.0);
        let mut d = AirframeDynamics::new(m);
        d.step(0.0, 0.0, 0.5, &p, &Airframe::PAPER, 1e-3);
        let target = 60f64.to_radians();
        let mut t = 0.0;
        while d.attitude_rad().0 < 0.99 * target && t < 10.0 {
            d.step(target, 0.0, 0.5, &p, &Airframe::PAPER, 1e-3);
            t += 1e-3;
        }
        assert!(
            t >= 0.99 * target / m.attitude.max_roll_rate_rad_s,
            "reached in {t} s"
        );
        assert!(t < 5.0, "but it gets there: {t} s");
        // Hostile input reads as level and idle, and stays finite.
        let f = d.step(f64::NAN, f64::INFINITY, f64::NAN, &p, &Airframe::PAPER, 1e-3);
        assert!(f.iter().all(|x| x.is_finite()));
    }
}
