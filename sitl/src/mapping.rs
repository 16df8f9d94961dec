//! The force ↔ attitude-setpoint mapping shared by the bridge (force → SET_ATTITUDE_TARGET)
//! and the SITL (SET_ATTITUDE_TARGET → force), so that each is the exact inverse of the
//! other for the same flight path.
//!
//! Forward (ARCHITECTURE.md, "Mapping"): T = F1, L = √(F2² + F3²), φ = atan2(F2, F3),
//! except that the vehicle stays upright: for F3 < 0 it takes L < 0 and φ = atan2(−F2, −F3)
//! (a push-over rather than inverted flight); C_L = L/(q̄S) and α = C_L/C_Lα; the body
//! attitude is the wind axes banked by φ about the velocity and pitched by α above it,
//! R_nb = R_z(χ)·R_y(γ)·R_x(φ)·R_y(α), so that roll ≈ φ, pitch ≈ γ + α·cos φ and yaw ≈ χ
//! for small angles; throttle = T/T_max. Each is clamped to the airframe's limits (a
//! clipped bank keeps the vertical force L cos φ; a pitch beyond its limit gives up α).
//! Inverse: T = throttle·T_max; φ and α from R_x(φ)·R_y(α) = (R_z(χ)·R_y(γ))ᵀ·R_nb, well
//! defined at any bank (pitch alone carries no α at φ = 90°); C_L = C_Lα·α, L = q̄S·C_L,
//! F = [T, L sin φ, L cos φ].
//!
//! Calibrated airframes (issue #15): a cambered wing's lift at zero α, C_L = C_L0 + C_Lα·α,
//! gives α = (C_L − C_L0)/C_Lα; a measured thrust table (throttle × airspeed →
//! thrust, [`ThrustCurve`]) replaces throttle = T/T_max with its exact inverse. With
//! C_L0 = 0 and no table both reduce to the paper's mapping, operation for operation.
//!
//! Attitude follows MAVLink: Euler angles of the FRD body in NED (roll right-wing-down
//! positive, pitch nose-up positive, yaw from north towards east), quaternions w-first.

use crate::aircraft::thrust::ThrustCurve;
use crate::aircraft::{Airframe, Vec3, WindAxes};
use skein_protocol::setpoint::{euler_from_quaternion, quaternion_from_euler, AttitudeSetpoint};

/// The airframe's control limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AirframeLimits {
    /// Thrust at full throttle, N.
    pub max_thrust_n: f64,
    pub max_bank_rad: f64,
    pub min_pitch_rad: f64,
    pub max_pitch_rad: f64,
    /// Lift-curve slope C_Lα, per radian.
    pub cl_alpha_per_rad: f64,
    /// |C_L| limit (stall).
    pub cl_max: f64,
    /// C_L at zero angle of attack (a cambered wing's); 0 for the paper's lift line.
    pub cl0: f64,
    /// Thrust by throttle and airspeed; `None`: thrust = throttle · `max_thrust_n`.
    pub thrust_curve: Option<ThrustCurve>,
    /// The least lift the mapping commands, N (`-inf`: none, push-overs allowed). A real
    /// wing is never asked for less: see [`force_to_setpoint`].
    pub min_lift_n: f64,
}

impl AirframeLimits {
    /// Generous limits for the paper's abstract point mass, whose Section IV transients ask
    /// for any force direction and climb at up to 45°: 300 N of thrust, 90° of bank, ±85°
    /// of pitch, C_Lα = 5 /rad, |C_L| ≤ 1.4.
    pub const PAPER: AirframeLimits = AirframeLimits {
        max_thrust_n: 300.0,
        max_bank_rad: std::f64::consts::FRAC_PI_2,
        min_pitch_rad: -85.0 * std::f64::consts::PI / 180.0,
        max_pitch_rad: 85.0 * std::f64::consts::PI / 180.0,
        cl_alpha_per_rad: 5.0,
        cl_max: 1.4,
        cl0: 0.0,
        thrust_curve: None,
        min_lift_n: f64::NEG_INFINITY,
    };

    /// The throttle for `thrust_n` at `airspeed_mps`, clamped to [0, 1] (flagged in
    /// `clipped`).
    fn throttle_for(&self, thrust_n: f64, airspeed_mps: f64, clipped: &mut bool) -> f64 {
        match &self.thrust_curve {
            None => clamp_flag(thrust_n / self.max_thrust_n, 0.0, 1.0, clipped),
            Some(c) => {
                let (d, c) = c.throttle_for(thrust_n, airspeed_mps);
                *clipped |= c;
                d
            }
        }
    }

    /// The thrust of `throttle` (already in [0, 1]) at `airspeed_mps`, N.
    #[inline]
    fn thrust_n(&self, throttle: f64, airspeed_mps: f64) -> f64 {
        match &self.thrust_curve {
            None => throttle * self.max_thrust_n,
            Some(c) => c.thrust_n(throttle, airspeed_mps),
        }
    }

    /// α for lift coefficient `cl`: (C_L − C_L0)/C_Lα.
    #[inline]
    fn alpha_for(&self, cl: f64) -> f64 {
        if self.cl0 == 0.0 {
            cl / self.cl_alpha_per_rad
        } else {
            (cl - self.cl0) / self.cl_alpha_per_rad
        }
    }

    /// C_L at angle of attack `alpha_rad`, unclamped: C_L0 + C_Lα·α.
    #[inline]
    fn cl_at(&self, alpha_rad: f64) -> f64 {
        if self.cl0 == 0.0 {
            self.cl_alpha_per_rad * alpha_rad
        } else {
            self.cl0 + self.cl_alpha_per_rad * alpha_rad
        }
    }
}

/// The flight path a mapping is evaluated on: airspeed and the wind axes (χ, γ).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlightPath {
    pub airspeed_mps: f64,
    pub axes: WindAxes,
}

impl FlightPath {
    /// From a NEU velocity (airspeed taken as ground speed, floored by the airframe).
    pub fn from_velocity(vel_neu_mps: &Vec3, previous: &WindAxes) -> Self {
        let (axes, speed, _) = WindAxes::from_velocity_with_speed(vel_neu_mps, previous);
        Self {
            airspeed_mps: speed,
            axes,
        }
    }

    /// q̄·S, N per unit C_L, with the airframe's airspeed floor.
    pub fn qbar_s(&self, airframe: &Airframe) -> f64 {
        let va = self.airspeed_mps.max(airframe.min_airspeed_mps);
        0.5 * airframe.rho_kgpm3 * va * va * airframe.wing_area_m2
    }
}

/// Which limits the forward mapping applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clipped {
    pub thrust: bool,
    pub bank: bool,
    /// C_L at its stall limit.
    pub lift: bool,
    /// The vertical demand raised to `min_lift_n`.
    pub lift_floor: bool,
    pub pitch: bool,
}

impl Clipped {
    pub fn any(&self) -> bool {
        self.thrust || self.bank || self.lift || self.lift_floor || self.pitch
    }
}

fn clamp_flag(x: f64, lo: f64, hi: f64, flag: &mut bool) -> f64 {
    if x.is_nan() {
        *flag = true;
        return lo.max(0.0).min(hi);
    }
    let y = x.clamp(lo, hi);
    *flag |= y != x;
    y
}

/// The lift and bank that give the wind-axes side and vertical forces (F₂, F₃) = (L sin φ,
/// L cos φ), upright (|φ| ≤ 90°): a downward F₃ is negative lift (a push-over), not
/// inverted flight, since (L, φ) and (−L, φ + π) give the same force. A zero or NaN force
/// has bank 0.
pub fn upright_lift_and_bank(fy: f64, fz: f64) -> (f64, f64) {
    let magnitude = fy.hypot(fz);
    if magnitude == 0.0 || magnitude.is_nan() {
        (magnitude, 0.0)
    } else if fz >= 0.0 {
        (magnitude, fy.atan2(fz))
    } else {
        (-magnitude, (-fy).atan2(-fz))
    }
}

/// F (wind axes) → attitude and thrust, clamped to `limits`. Never returns a NaN.
pub fn force_to_setpoint(
    force_wind_n: &Vec3,
    path: &FlightPath,
    airframe: &Airframe,
    limits: &AirframeLimits,
) -> (AttitudeSetpoint, Clipped) {
    let mut c = Clipped::default();
    let thrust = limits.throttle_for(force_wind_n.x, path.airspeed_mps, &mut c.thrust);
    // The vehicle stays upright (|φ| ≤ 90°): a downward force is negative lift (a push
    // over, α < 0), not inverted flight. (L, φ) and (−L, φ + π) give the same force.
    //
    // With a lift floor, a vertical demand below it is raised to it (flagged as clipped
    // lift). Without one, the bank jumps by 2·φ_max as F₃ crosses zero with any side
    // force, and under negative lift the side force is L sin φ with L < 0: a wing whose
    // real lift is more than the mapping believes (a C_L0 not yet learnt, a gust) then
    // pushes the other way from the demand. On the small UAV mis-calibrated, with a
    // rate-limited roll loop, that sign flip grew into a ±30 N lateral limit cycle.
    let fy = force_wind_n.y;
    let fz = if force_wind_n.z < limits.min_lift_n {
        c.lift_floor = true;
        limits.min_lift_n
    } else {
        force_wind_n.z
    };
    let (lift_raw, bank_raw) = upright_lift_and_bank(fy, fz);
    let bank = clamp_flag(bank_raw, -limits.max_bank_rad, limits.max_bank_rad, &mut c.bank);
    // When the bank is clipped, keep the vertical component L cos φ and give up lateral
    // force: clipping must never turn a turn demand into a climb or a dive.
    let lift = if c.bank { fz / bank.cos() } else { lift_raw };
    let cl = clamp_flag(
        lift / path.qbar_s(airframe),
        -limits.cl_max,
        limits.cl_max,
        &mut c.lift,
    );
    let mut alpha = limits.alpha_for(cl);
    let mut euler = body_attitude(path, bank, alpha);
    if !(limits.min_pitch_rad..=limits.max_pitch_rad).contains(&euler.1) {
        // Give up angle of attack until the pitch fits: bisection on the share of α kept.
        c.pitch = true;
        let (mut keep, mut give) = (0.0, 1.0);
        for _ in 0..40 {
            let mid = 0.5 * (keep + give);
            let pitch = body_attitude(path, bank, alpha * mid).1;
            if (limits.min_pitch_rad..=limits.max_pitch_rad).contains(&pitch) {
                keep = mid;
            } else {
                give = mid;
            }
        }
        alpha *= keep;
        euler = body_attitude(path, bank, alpha);
        // A path steeper than the pitch limit itself: the attitude is clamped as a whole.
        euler.1 = euler.1.clamp(limits.min_pitch_rad, limits.max_pitch_rad);
    }
    (
        AttitudeSetpoint {
            roll_rad: euler.0,
            pitch_rad: euler.1,
            yaw_rad: euler.2,
            thrust,
        },
        c,
    )
}

/// The bank φ and angle of attack α of a body with Euler roll and pitch `roll_rad`,
/// `pitch_rad` that flies `path` without sideslip: R_z(ψ)·R_y(θ)·R_x(φₑ) =
/// R_z(χ)·R_y(γ)·R_x(φ)·R_y(α) for some yaw ψ. The third row of both sides is free of
/// yaw and course: [−sin θ, cos θ sin φₑ, cos θ cos φₑ] = [−sin γ cos α − cos γ cos φ sin α,
/// cos γ sin φ, −sin γ sin α + cos γ cos φ cos α], so sin φ = cos θ sin φₑ / cos γ, and
/// with c = cos γ cos φ, ρ sin(α + δ) = sin θ for ρ = √(sin²γ + c²), δ = atan2(sin γ, c).
/// A roll no bank can give on this path (|sin φ| > 1) is clamped to the nearest.
pub fn coordinated_bank_and_alpha(path: &FlightPath, roll_rad: f64, pitch_rad: f64) -> (f64, f64) {
    let e_v = path.axes.e_v();
    let (sin_g, cos_g) = (e_v.z, e_v.x.hypot(e_v.y));
    let sin_bank = (pitch_rad.cos() * roll_rad.sin() / cos_g.max(1e-9)).clamp(-1.0, 1.0);
    let bank = sin_bank.asin();
    let c = cos_g * bank.cos();
    let rho = sin_g.hypot(c);
    let alpha = (pitch_rad.sin() / rho.max(1e-9)).clamp(-1.0, 1.0).asin() - sin_g.atan2(c);
    (bank, alpha)
}

/// The body attitude (roll, pitch, yaw) of flying `path` banked by φ about the velocity
/// and pitched by α above it: R_nb = R_z(χ)·R_y(γ)·R_x(φ)·R_y(α).
pub fn body_attitude(path: &FlightPath, bank_rad: f64, alpha_rad: f64) -> (f64, f64, f64) {
    let q = q_mul(
        path_quaternion(path),
        q_mul(q_axis(0, bank_rad), q_axis(1, alpha_rad)),
    );
    euler_from_quaternion(q).unwrap_or((0.0, 0.0, 0.0))
}

/// The wind axes' attitude in NED: R_z(χ)·R_y(γ), from the axes' half angles (no
/// trigonometry: the SITL evaluates this at every plant step).
#[inline]
fn path_quaternion(path: &FlightPath) -> [f64; 4] {
    let ((cc, sc), (cg, sg)) = path.axes.half_angles();
    q_mul([cc, 0.0, 0.0, sc], [cg, 0.0, sg, 0.0])
}

/// A rotation by `angle` about body axis `axis` (0 = x, 1 = y, 2 = z), w-first.
fn q_axis(axis: usize, angle_rad: f64) -> [f64; 4] {
    let (s, c) = (0.5 * angle_rad).sin_cos();
    let mut q = [c, 0.0, 0.0, 0.0];
    q[axis + 1] = s;
    q
}

/// The Hamilton product a ⊗ b (apply b, then a).
fn q_mul(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

/// The elements of R = (R_z(χ)·R_y(γ))ᵀ·R_nb = R_x(φ)·R_y(α) that carry the bank and the
/// angle of attack: [R₀₀, R₀₂, R₁₁, R₂₁] = [cos α, sin α, cos φ, sin φ] for an exact
/// R_x(φ)·R_y(α).
#[inline]
fn relative_rotation(path: &FlightPath, q_body: [f64; 4]) -> [f64; 4] {
    let p = path_quaternion(path);
    let [w, x, y, z] = q_mul([p[0], -p[1], -p[2], -p[3]], q_body);
    [
        1.0 - 2.0 * (y * y + z * z),
        2.0 * (x * z + w * y),
        1.0 - 2.0 * (x * x + z * z),
        2.0 * (y * z + w * x),
    ]
}

/// Bank φ and angle of attack α of an attitude relative to `path`: φ = atan2(R₂₁, R₁₁) and
/// α = atan2(R₀₂, R₀₀), well defined at any bank.
pub fn bank_and_alpha(path: &FlightPath, q_body: [f64; 4]) -> (f64, f64) {
    let [r00, r02, r11, r21] = relative_rotation(path, q_body);
    (r21.atan2(r11), r02.atan2(r00))
}

/// The attitude a decoded setpoint holds.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Attitude {
    /// The whole body attitude as commanded (PX4), pitch clamped to its limits.
    Body([f64; 4]),
    /// Euler roll and pitch only (ArduPlane without a forced yaw): at each step the body
    /// flies the path without sideslip at them ([`coordinated_bank_and_alpha`]).
    Coordinated { roll_rad: f64, pitch_rad: f64 },
}

/// A setpoint decoded once for every plant step that flies it: its [`Attitude`], the
/// thrust in N and the bank limit's sine and cosine. What varies per step — the flight
/// path — costs one arctangent and a square root in [`DecodedSetpoint::force`] for a body
/// attitude, and two arcsines and an arctangent for a coordinated one.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecodedSetpoint {
    attitude: Attitude,
    /// Throttle in [0, 1].
    throttle: f64,
    /// throttle · T_max, for the linear throttle (a thrust table reads the airspeed).
    thrust_n: f64,
    cos_max_bank: f64,
    sin_max_bank: f64,
}

impl DecodedSetpoint {
    /// Decodes `sp`, replacing what is not finite (roll, yaw → 0; pitch, thrust → clamped).
    pub fn new(sp: &AttitudeSetpoint, limits: &AirframeLimits) -> Self {
        Self::decode(sp, limits, false)
    }

    /// [`DecodedSetpoint::new`] for an autopilot that flies roll and pitch and coordinates
    /// its own yaw (ArduPlane sent no yaw): the setpoint's yaw is not used; at each step
    /// the body is the one that flies `path` without sideslip at that roll and pitch.
    pub fn coordinated(sp: &AttitudeSetpoint, limits: &AirframeLimits) -> Self {
        Self::decode(sp, limits, true)
    }

    fn decode(sp: &AttitudeSetpoint, limits: &AirframeLimits, coordinated: bool) -> Self {
        let mut ignore = false;
        let throttle = clamp_flag(sp.thrust, 0.0, 1.0, &mut ignore);
        let thrust_n = throttle * limits.max_thrust_n;
        let roll_rad = if sp.roll_rad.is_finite() { sp.roll_rad } else { 0.0 };
        let pitch_rad = clamp_flag(
            sp.pitch_rad,
            limits.min_pitch_rad,
            limits.max_pitch_rad,
            &mut ignore,
        );
        let yaw = if sp.yaw_rad.is_finite() { sp.yaw_rad } else { 0.0 };
        let (sin_max_bank, cos_max_bank) = limits.max_bank_rad.sin_cos();
        Self {
            attitude: if coordinated {
                Attitude::Coordinated { roll_rad, pitch_rad }
            } else {
                Attitude::Body(quaternion_from_euler(roll_rad, pitch_rad, yaw))
            },
            throttle,
            thrust_n,
            cos_max_bank,
            sin_max_bank,
        }
    }

    /// F (wind axes) on `path`: T = throttle·T_max (or the thrust table's at the path's
    /// airspeed); φ and α from the attitude relative to the path, φ clamped to the bank
    /// limit and C_L = C_L0 + C_Lα·α to ±C_L,max; L = q̄S·C_L; F = [T, L sin φ, L cos φ].
    #[inline]
    pub fn force(&self, path: &FlightPath, airframe: &Airframe, limits: &AirframeLimits) -> Vec3 {
        let (sin_b, cos_b, alpha) = match self.attitude {
            Attitude::Body(q_body) => {
                let [r00, r02, r11, r21] = relative_rotation(path, q_body);
                // sin φ and cos φ of φ = atan2(R₂₁, R₁₁) without the arctangent.
                let h = (r21 * r21 + r11 * r11).sqrt();
                let (sin_b, cos_b) = if h > 0.0 { (r21 / h, r11 / h) } else { (0.0, 1.0) };
                (sin_b, cos_b, r02.atan2(r00))
            }
            Attitude::Coordinated { roll_rad, pitch_rad } => {
                let (bank, alpha) = coordinated_bank_and_alpha(path, roll_rad, pitch_rad);
                let (sin_b, cos_b) = bank.sin_cos();
                (sin_b, cos_b, alpha)
            }
        };
        // |φ| ≤ φ_max exactly when cos φ ≥ cos φ_max (cos falls monotonically on [0, π]).
        let (sin_b, cos_b) = if cos_b >= self.cos_max_bank {
            (sin_b, cos_b)
        } else {
            (self.sin_max_bank.copysign(sin_b), self.cos_max_bank)
        };
        let mut ignore = false;
        let cl = clamp_flag(limits.cl_at(alpha), -limits.cl_max, limits.cl_max, &mut ignore);
        let lift = path.qbar_s(airframe) * cl;
        let thrust_n = match limits.thrust_curve {
            None => self.thrust_n,
            Some(_) => limits.thrust_n(self.throttle, path.airspeed_mps),
        };
        Vec3::new(thrust_n, lift * sin_b, lift * cos_b)
    }
}

/// Attitude and thrust → F (wind axes): the exact inverse of [`force_to_setpoint`] on the
/// same flight path, for any setpoint inside the limits. Outside them it clamps the same
/// way, so a hostile setpoint never yields more than the airframe can do.
pub fn setpoint_to_force(
    sp: &AttitudeSetpoint,
    path: &FlightPath,
    airframe: &Airframe,
    limits: &AirframeLimits,
) -> Vec3 {
    DecodedSetpoint::new(sp, limits).force(path, airframe, limits)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::aircraft::GRAVITY_MPS2;
    use proptest::prelude::*;

    fn path(vx: f64, vy: f64, vz: f64) -> FlightPath {
        FlightPath::from_velocity(&Vec3::new(vx, vy, vz), &WindAxes::default())
    }

    #[test]
    fn trimmed_level_flight_maps_to_wings_level_nose_up() {
        let m = 1.8;
        let p = path(0.0, 100.0, 0.0);
        let lift = m * GRAVITY_MPS2;
        let f = Vec3::new(Airframe::PAPER.drag_n(100.0, lift), 0.0, lift);
        let (sp, c) = force_to_setpoint(&f, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
        assert!(!c.any());
        assert!(sp.roll_rad.abs() < 1e-12);
        assert!(
            sp.pitch_rad > 0.0 && sp.pitch_rad < 0.01,
            "pitch {}",
            sp.pitch_rad
        );
        assert!(
            (sp.yaw_rad - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "heading east"
        );
        assert!((sp.thrust - 168.0 / 300.0).abs() < 0.01);
    }

    #[test]
    fn right_turn_banks_right() {
        let (sp, _) = force_to_setpoint(
            &Vec3::new(50.0, 20.0, 20.0),
            &path(30.0, 0.0, 0.0),
            &Airframe::PAPER,
            &AirframeLimits::PAPER,
        );
        let (bank, alpha) = bank_and_alpha(
            &path(30.0, 0.0, 0.0),
            quaternion_from_euler(sp.roll_rad, sp.pitch_rad, sp.yaw_rad),
        );
        assert!((bank - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
        assert!(alpha > 0.0 && sp.roll_rad > 0.0);
    }

    proptest! {
        /// The SITL's inverse recovers the bridge's force exactly inside the limits.
        #[test]
        fn setpoint_round_trip_recovers_the_force(
            vx in -80.0..80.0f64, vy in 20.0..120.0f64, vz in -15.0..15.0f64,
            t in 0.0..300.0f64, ls in -40.0..40.0f64, lc in 5.0..80.0f64,
        ) {
            let p = path(vx, vy, vz);
            let f = Vec3::new(t, ls, lc);
            let (sp, clipped) = force_to_setpoint(&f, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            prop_assume!(!clipped.any());
            let back = setpoint_to_force(&sp, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            prop_assert!((back - f).norm() < 1e-9 * (1.0 + f.norm()), "{f:?} → {sp:?} → {back:?}");
        }

        /// And the other way: an attitude banked φ and pitched α about the flight path,
        /// inside the limits, survives force and back.
        #[test]
        fn force_round_trip_recovers_the_setpoint(
            bank in -1.5..1.5f64, alpha in -0.2..0.2f64, thrust in 0.0..1.0f64,
            vx in -80.0..80.0f64, vy in 20.0..120.0f64, vz in -10.0..10.0f64,
        ) {
            let p = path(vx, vy, vz);
            let (roll, pitch, yaw) = body_attitude(&p, bank, alpha);
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, thrust };
            let f = setpoint_to_force(&sp, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            let (back, clipped) = force_to_setpoint(&f, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            prop_assume!(!clipped.any() && alpha.abs() > 1e-6);
            let ang = |a: f64, b: f64| (a - b + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            prop_assert!(ang(back.roll_rad, roll).abs() < 1e-8, "{sp:?} → {f:?} → {back:?}");
            prop_assert!(ang(back.pitch_rad, pitch).abs() < 1e-8);
            prop_assert!(ang(back.yaw_rad, yaw).abs() < 1e-8);
            prop_assert!((back.thrust - thrust).abs() < 1e-12);
        }

        /// Any bank up to the limit is realisable, including a pure side force (φ = 90°),
        /// where pitch alone would carry no angle of attack.
        #[test]
        fn side_force_survives_the_round_trip(fy in -200.0..200.0f64, fz in -200.0..200.0f64) {
            let p = path(0.0, 100.0, 0.0);
            let f = Vec3::new(100.0, fy, fz);
            let (sp, clipped) = force_to_setpoint(&f, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            prop_assume!(!clipped.any());
            let back = setpoint_to_force(&sp, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            prop_assert!((back - f).norm() < 1e-6 * (1.0 + f.norm()), "{f:?} → {back:?}");
        }

        #[test]
        fn hostile_inputs_stay_finite_and_inside_limits(
            fx in prop::num::f64::ANY, fy in prop::num::f64::ANY, fz in prop::num::f64::ANY,
            q0 in prop::num::f64::ANY, q1 in prop::num::f64::ANY, thrust in prop::num::f64::ANY,
        ) {
            let p = path(10.0, 60.0, 1.0);
            let l = AirframeLimits::PAPER;
            let (sp, _) = force_to_setpoint(&Vec3::new(fx, fy, fz), &p, &Airframe::PAPER, &l);
            for x in [sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust] {
                prop_assert!(x.is_finite());
            }
            let (bank, _) = bank_and_alpha(&p, quaternion_from_euler(sp.roll_rad, sp.pitch_rad, sp.yaw_rad));
            prop_assert!(bank.abs() <= l.max_bank_rad + 1e-9 && (0.0..=1.0).contains(&sp.thrust));
            prop_assert!(sp.pitch_rad >= l.min_pitch_rad && sp.pitch_rad <= l.max_pitch_rad);
            let sp2 = AttitudeSetpoint { roll_rad: q0, pitch_rad: q1, yaw_rad: 0.0, thrust };
            let f = setpoint_to_force(&sp2, &p, &Airframe::PAPER, &l);
            prop_assert!(f.iter().all(|x| x.is_finite()));
            prop_assert!(f.x >= 0.0 && f.x <= l.max_thrust_n);
        }
    }

    /// A cambered wing (C_L0 = 0.28, as the Cessna 172P's) with a measured thrust table.
    fn calibrated() -> AirframeLimits {
        AirframeLimits {
            cl0: 0.28,
            thrust_curve: Some(
                ThrustCurve::new(
                    &[0.0, 0.5, 0.7, 1.0],
                    &[20.0, 60.0, 120.0],
                    &[
                        vec![0.0, 90.0, 170.0, 290.0],
                        vec![0.0, 40.0, 110.0, 250.0],
                        vec![0.0, 10.0, 60.0, 180.0],
                    ],
                )
                .unwrap(),
            ),
            ..AirframeLimits::PAPER
        }
    }

    #[test]
    fn a_cambered_wing_flies_level_at_less_alpha() {
        let p = path(0.0, 40.0, 0.0);
        let lift = 1.8 * GRAVITY_MPS2 * 20.0;
        let f = Vec3::new(100.0, 0.0, lift);
        let l = calibrated();
        let (sp, c) = force_to_setpoint(&f, &p, &Airframe::PAPER, &l);
        let (plain, _) = force_to_setpoint(&f, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
        assert!(!c.any());
        // α shrinks by C_L0/C_Lα: the pitch of level flight is α itself.
        let shift = plain.pitch_rad - sp.pitch_rad;
        assert!((shift - 0.28 / 5.0).abs() < 1e-9, "pitch lower by {shift} rad");
        // The throttle is the table's inverse at 40 m/s, not T/T_max.
        let t = l.thrust_curve.unwrap().thrust_n(sp.thrust, 40.0);
        assert!((t - 100.0).abs() < 1e-9 && (sp.thrust - 100.0 / 300.0).abs() > 0.05);
    }

    /// The side force a wing makes on the setpoint `sp` when its real lift is `extra_n`
    /// more than the mapping believes (a C_L0 not yet learnt): [`setpoint_to_force`]'s
    /// lift, plus `extra_n`, along the bank flown.
    fn side_force_with_extra_lift(
        sp: &AttitudeSetpoint,
        p: &FlightPath,
        l: &AirframeLimits,
        extra_n: f64,
    ) -> f64 {
        let f = setpoint_to_force(sp, p, &Airframe::PAPER, l);
        let (lift, bank) = upright_lift_and_bank(f.y, f.z);
        (lift + extra_n) * bank.sin()
    }

    #[test]
    fn a_lift_floor_keeps_the_side_force_on_the_demanded_side() {
        let p = path(0.0, 20.0, 0.0);
        let floored = AirframeLimits {
            min_lift_n: 3.0,
            max_bank_rad: 1.0,
            ..AirframeLimits::PAPER
        };
        let free = AirframeLimits {
            max_bank_rad: 1.0,
            ..AirframeLimits::PAPER
        };
        // A push-over with a side demand to the right, and 15 N of lift the mapping does
        // not know of (the small UAV's C_L0 at 16 m/s).
        let f = Vec3::new(5.0, 2.6, -3.7);
        let (sp, c) = force_to_setpoint(&f, &p, &Airframe::PAPER, &free);
        assert!(!c.lift_floor);
        assert!(
            side_force_with_extra_lift(&sp, &p, &free, 15.0) < 0.0,
            "without a floor it pushes left"
        );
        let (sp, c) = force_to_setpoint(&f, &p, &Airframe::PAPER, &floored);
        assert!(c.lift_floor && c.any());
        assert!(
            side_force_with_extra_lift(&sp, &p, &floored, 15.0) > 0.0,
            "with one it pushes right"
        );
        // What it flies is the demand with F₃ raised to the floor, exactly.
        let back = setpoint_to_force(&sp, &p, &Airframe::PAPER, &floored);
        assert!((back - Vec3::new(5.0, 2.6, 3.0)).norm() < 1e-9, "{back:?}");
    }

    #[test]
    fn with_a_lift_floor_the_bank_is_continuous_where_the_vertical_demand_crosses_zero() {
        let p = path(0.0, 20.0, 0.0);
        let bank = |l: &AirframeLimits, fz: f64| {
            let (sp, _) = force_to_setpoint(&Vec3::new(5.0, 2.0, fz), &p, &Airframe::PAPER, l);
            bank_and_alpha(&p, quaternion_from_euler(sp.roll_rad, sp.pitch_rad, sp.yaw_rad)).0
        };
        let free = AirframeLimits::PAPER;
        let floored = AirframeLimits {
            min_lift_n: 3.0,
            ..AirframeLimits::PAPER
        };
        // Without a floor the bank flips sign as F₃ crosses zero; with one it does not move.
        assert!(bank(&free, 1e-6) > 1.5 && bank(&free, -1e-6) < -1.5);
        assert!((bank(&floored, 1e-6) - bank(&floored, -1e-6)).abs() < 1e-12);
        assert!((bank(&floored, -50.0) - 2f64.atan2(3.0)).abs() < 1e-9);
    }

    proptest! {
        /// Above the floor the mapping is the one without it, bit for bit.
        #[test]
        fn above_the_lift_floor_nothing_changes(
            t in 0.0..300.0f64, ls in -40.0..40.0f64, lc in 3.0..80.0f64, vy in 15.0..60.0f64,
        ) {
            let p = path(0.0, vy, 0.0);
            let f = Vec3::new(t, ls, lc);
            let floored = AirframeLimits { min_lift_n: 3.0, ..calibrated() };
            prop_assert_eq!(
                force_to_setpoint(&f, &p, &Airframe::PAPER, &floored),
                force_to_setpoint(&f, &p, &Airframe::PAPER, &calibrated())
            );
        }
    }

    proptest! {
        /// With C_L0 and a thrust table, the SITL's inverse still recovers the bridge's
        /// force exactly inside the limits, at any airspeed the table spans or not.
        #[test]
        fn calibrated_round_trip_recovers_the_force(
            vx in -60.0..60.0f64, vy in 20.0..120.0f64, vz in -15.0..15.0f64,
            t in 1.0..170.0f64, ls in -40.0..40.0f64, lc in -20.0..80.0f64,
        ) {
            let (p, l) = (path(vx, vy, vz), calibrated());
            let f = Vec3::new(t, ls, lc);
            let (sp, clipped) = force_to_setpoint(&f, &p, &Airframe::PAPER, &l);
            prop_assume!(!clipped.any());
            let back = setpoint_to_force(&sp, &p, &Airframe::PAPER, &l);
            prop_assert!((back - f).norm() < 1e-9 * (1.0 + f.norm()), "{f:?} → {sp:?} → {back:?}");
        }

        /// And the setpoint survives force and back on the calibrated airframe.
        #[test]
        fn calibrated_round_trip_recovers_the_setpoint(
            bank in -1.2..1.2f64, alpha in -0.2..0.2f64, thrust in 0.01..0.99f64,
            vx in -60.0..60.0f64, vy in 20.0..120.0f64,
        ) {
            let (p, l) = (path(vx, vy, 0.0), calibrated());
            let (roll, pitch, yaw) = body_attitude(&p, bank, alpha);
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, thrust };
            let f = setpoint_to_force(&sp, &p, &Airframe::PAPER, &l);
            let (back, clipped) = force_to_setpoint(&f, &p, &Airframe::PAPER, &l);
            // C_L near zero leaves the bank undefined.
            prop_assume!(!clipped.any() && (l.cl0 + 5.0 * alpha).abs() > 1e-3);
            let ang = |a: f64, b: f64| (a - b + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
            prop_assert!(ang(back.roll_rad, roll).abs() < 1e-7, "{sp:?} → {f:?} → {back:?}");
            prop_assert!(ang(back.pitch_rad, pitch).abs() < 1e-7);
            prop_assert!((back.thrust - thrust).abs() < 1e-9);
        }
    }

    /// F from the angles themselves: φ = atan2(R₂₁, R₁₁) clamped, F = [T, L sin φ, L cos φ].
    fn force_by_trigonometry(sp: &AttitudeSetpoint, p: &FlightPath, l: &AirframeLimits) -> Vec3 {
        let d = DecodedSetpoint::new(sp, l);
        let Attitude::Body(q_body) = d.attitude else {
            unreachable!("`new` decodes the whole attitude")
        };
        let (bank, alpha) = bank_and_alpha(p, q_body);
        let bank = bank.clamp(-l.max_bank_rad, l.max_bank_rad);
        let lift = p.qbar_s(&Airframe::PAPER) * (l.cl_alpha_per_rad * alpha).clamp(-l.cl_max, l.cl_max);
        Vec3::new(d.thrust_n, lift * bank.sin(), lift * bank.cos())
    }

    proptest! {
        /// The trigonometry-free decoding equals the angles' own sines and cosines, inside
        /// and beyond the bank limit, on any heading and climb.
        #[test]
        fn decoded_force_equals_the_trigonometric_form(
            roll in -3.1..3.1f64, pitch in -1.4..1.4f64, yaw in -3.2..3.2f64, thrust in 0.0..1.0f64,
            vx in -100.0..100.0f64, vy in -100.0..100.0f64, vz in -60.0..60.0f64,
            max_bank in 0.2..1.57f64,
        ) {
            let p = path(vx, vy, vz);
            prop_assume!(p.airspeed_mps > 1.0);
            let l = AirframeLimits { max_bank_rad: max_bank, ..AirframeLimits::PAPER };
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, thrust };
            let fast = DecodedSetpoint::new(&sp, &l).force(&p, &Airframe::PAPER, &l);
            let slow = force_by_trigonometry(&sp, &p, &l);
            prop_assert!((fast - slow).norm() < 1e-9 * (1.0 + slow.norm()), "{fast:?} vs {slow:?}");
        }
    }

    proptest! {
        /// The bank and angle of attack of an attitude that flies its path without sideslip
        /// come back from its Euler roll and pitch alone (a round trip through
        /// `body_attitude`), whatever the course and climb.
        #[test]
        fn coordinated_bank_and_alpha_recover_those_of_a_coordinated_attitude(
            course in -3.1..3.1f64, gamma in -0.3..0.3f64, bank in -1.0..1.0f64, alpha in -0.1..0.25f64,
        ) {
            let vel = Vec3::new(20.0 * gamma.cos() * course.cos(), 20.0 * gamma.cos() * course.sin(), 20.0 * gamma.sin());
            let p = FlightPath::from_velocity(&vel, &WindAxes::default());
            let (roll, pitch, yaw) = body_attitude(&p, bank, alpha);
            let (got_bank, got_alpha) = coordinated_bank_and_alpha(&p, roll, pitch);
            prop_assert!((got_bank - bank).abs() < 1e-9 && (got_alpha - alpha).abs() < 1e-9,
                "({bank}, {alpha}) got ({got_bank}, {got_alpha})");
            // And the coordinated decoding flies the same force as the full attitude.
            let l = AirframeLimits::PAPER;
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: 0.0, thrust: 0.5 };
            let full = AttitudeSetpoint { yaw_rad: yaw, ..sp };
            let a = DecodedSetpoint::coordinated(&sp, &l).force(&p, &Airframe::PAPER, &l);
            let b = DecodedSetpoint::new(&full, &l).force(&p, &Airframe::PAPER, &l);
            prop_assert!((a - b).norm() < 1e-6 * (1.0 + b.norm()), "{a:?} vs {b:?}");
        }
    }
}
