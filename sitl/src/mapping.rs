//! The force ↔ attitude-setpoint mapping shared by the bridge (force → SET_ATTITUDE_TARGET)
//! and the SITL (SET_ATTITUDE_TARGET → force), so that each is the exact inverse of the
//! other for the same flight path.
//!
//! Forward (ARCHITECTURE.md, "Mapping"): T = F1, L = √(F2² + F3²), φ = atan2(F2, F3);
//! C_L = L/(q̄S) and α = C_L/C_Lα; pitch θ = γ + α·cos φ (the angle of attack seen through
//! the bank); yaw ψ = χ; throttle = T/T_max. Each is clamped to the airframe's limits (a
//! clipped bank keeps the vertical force L cos φ).
//! Inverse: T = throttle·T_max, α = (θ − γ)/cos φ, C_L = C_Lα·α, L = q̄S·C_L,
//! F = [T, L sin φ, L cos φ].
//!
//! Attitude follows MAVLink: Euler angles of the FRD body in NED (roll right-wing-down
//! positive, pitch nose-up positive, yaw from north towards east), quaternions w-first.

use crate::aircraft::{Airframe, Vec3, WindAxes};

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
}

impl AirframeLimits {
    /// Generous limits for the paper's airframe: 300 N of thrust, 60° of bank, ±45° of pitch,
    /// C_Lα = 5 /rad, |C_L| ≤ 1.4.
    pub const PAPER: AirframeLimits = AirframeLimits {
        max_thrust_n: 300.0,
        max_bank_rad: std::f64::consts::FRAC_PI_3,
        min_pitch_rad: -std::f64::consts::FRAC_PI_4,
        max_pitch_rad: std::f64::consts::FRAC_PI_4,
        cl_alpha_per_rad: 5.0,
        cl_max: 1.4,
    };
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
    fn qbar_s(&self, airframe: &Airframe) -> f64 {
        let va = self.airspeed_mps.max(airframe.min_airspeed_mps);
        0.5 * airframe.rho_kgpm3 * va * va * airframe.wing_area_m2
    }
}

/// An attitude and thrust setpoint as SET_ATTITUDE_TARGET carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Throttle, 0..1.
    pub thrust: f64,
}

/// Which limits the forward mapping applied.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Clipped {
    pub thrust: bool,
    pub bank: bool,
    pub lift: bool,
    pub pitch: bool,
}

impl Clipped {
    pub fn any(&self) -> bool {
        self.thrust || self.bank || self.lift || self.pitch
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

/// F (wind axes) → attitude and thrust, clamped to `limits`. Never returns a NaN.
pub fn force_to_setpoint(
    force_wind_n: &Vec3,
    path: &FlightPath,
    airframe: &Airframe,
    limits: &AirframeLimits,
) -> (AttitudeSetpoint, Clipped) {
    let mut c = Clipped::default();
    let thrust = clamp_flag(force_wind_n.x / limits.max_thrust_n, 0.0, 1.0, &mut c.thrust);
    let lift_raw = force_wind_n.y.hypot(force_wind_n.z);
    let bank_raw = if lift_raw > 0.0 {
        force_wind_n.y.atan2(force_wind_n.z)
    } else {
        0.0
    };
    let bank = clamp_flag(bank_raw, -limits.max_bank_rad, limits.max_bank_rad, &mut c.bank);
    // When the bank is clipped, keep the vertical component L cos φ and give up lateral
    // force: clipping must never turn a turn demand into a climb.
    let lift = if c.bank && force_wind_n.z > 0.0 {
        force_wind_n.z / bank.cos()
    } else {
        lift_raw
    };
    let cl = clamp_flag(
        lift / path.qbar_s(airframe),
        -limits.cl_max,
        limits.cl_max,
        &mut c.lift,
    );
    let alpha = cl / limits.cl_alpha_per_rad;
    let pitch_raw = path.axes.gamma_rad() + alpha * bank.cos();
    let pitch = clamp_flag(
        pitch_raw,
        limits.min_pitch_rad,
        limits.max_pitch_rad,
        &mut c.pitch,
    );
    let yaw = path.axes.chi_rad();
    (
        AttitudeSetpoint {
            roll_rad: bank,
            pitch_rad: pitch,
            yaw_rad: yaw,
            thrust,
        },
        c,
    )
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
    let mut ignore = false;
    let thrust = clamp_flag(sp.thrust, 0.0, 1.0, &mut ignore) * limits.max_thrust_n;
    let bank = clamp_flag(
        sp.roll_rad,
        -limits.max_bank_rad,
        limits.max_bank_rad,
        &mut ignore,
    );
    let pitch = clamp_flag(
        sp.pitch_rad,
        limits.min_pitch_rad,
        limits.max_pitch_rad,
        &mut ignore,
    );
    let alpha = (pitch - path.axes.gamma_rad()) / bank.cos();
    let cl = clamp_flag(
        limits.cl_alpha_per_rad * alpha,
        -limits.cl_max,
        limits.cl_max,
        &mut ignore,
    );
    let lift = path.qbar_s(airframe) * cl;
    Vec3::new(thrust, lift * bank.sin(), lift * bank.cos())
}

/// MAVLink quaternion [w, x, y, z] from roll, pitch, yaw (ZYX Euler, NED/FRD).
pub fn quaternion_from_euler(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> [f64; 4] {
    let (sr, cr) = (0.5 * roll_rad).sin_cos();
    let (sp, cp) = (0.5 * pitch_rad).sin_cos();
    let (sy, cy) = (0.5 * yaw_rad).sin_cos();
    [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]
}

/// Roll, pitch, yaw from a MAVLink quaternion [w, x, y, z]; `None` if it is not finite or
/// is far from unit length (a hostile or corrupt setpoint).
pub fn euler_from_quaternion(q: [f64; 4]) -> Option<(f64, f64, f64)> {
    let n2: f64 = q.iter().map(|x| x * x).sum();
    if !n2.is_finite() || (n2 - 1.0).abs() > 0.1 {
        return None;
    }
    let n = n2.sqrt();
    let [w, x, y, z] = q.map(|c| c / n);
    let roll = (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y));
    let pitch = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0).asin();
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    Some((roll, pitch, yaw))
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
        assert_eq!(sp.roll_rad, 0.0);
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
        assert!((sp.roll_rad - std::f64::consts::FRAC_PI_4).abs() < 1e-12);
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

        /// And the other way: a setpoint inside the limits survives force and back.
        #[test]
        fn force_round_trip_recovers_the_setpoint(
            roll in -1.0..1.0f64, dpitch in 0.0..0.1f64, thrust in 0.0..1.0f64,
            vx in -80.0..80.0f64, vy in 20.0..120.0f64, vz in -10.0..10.0f64,
        ) {
            let p = path(vx, vy, vz);
            let pitch = p.axes.gamma_rad() + dpitch;
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: p.axes.chi_rad(), thrust };
            let f = setpoint_to_force(&sp, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            let (back, clipped) = force_to_setpoint(&f, &p, &Airframe::PAPER, &AirframeLimits::PAPER);
            prop_assume!(!clipped.any());
            prop_assert!((back.roll_rad - roll).abs() < 1e-9 || f.y.hypot(f.z) < 1e-9);
            prop_assert!((back.pitch_rad - pitch).abs() < 1e-9);
            prop_assert!((back.thrust - thrust).abs() < 1e-12);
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
            prop_assert!(sp.roll_rad.abs() <= l.max_bank_rad && (0.0..=1.0).contains(&sp.thrust));
            let sp2 = AttitudeSetpoint { roll_rad: q0, pitch_rad: q1, yaw_rad: 0.0, thrust };
            let f = setpoint_to_force(&sp2, &p, &Airframe::PAPER, &l);
            prop_assert!(f.iter().all(|x| x.is_finite()));
            prop_assert!(f.x >= 0.0 && f.x <= l.max_thrust_n);
        }
    }

    #[test]
    fn quaternion_round_trip_and_rejection() {
        for (r, p, y) in [(0.3, -0.2, 2.0), (-1.0, 0.5, -3.0), (0.0, 0.0, 0.0)] {
            let q = quaternion_from_euler(r, p, y);
            let (r2, p2, y2) = euler_from_quaternion(q).unwrap();
            assert!((r - r2).abs() < 1e-12 && (p - p2).abs() < 1e-12 && (y - y2).abs() < 1e-12);
        }
        // Yaw 90° (east) is a rotation about +z (down) by +90°: q = [cos 45°, 0, 0, sin 45°].
        let q = quaternion_from_euler(0.0, 0.0, std::f64::consts::FRAC_PI_2);
        assert!((q[0] - q[3]).abs() < 1e-15 && q[1] == 0.0 && q[2] == 0.0);
        assert!(euler_from_quaternion([f64::NAN, 0.0, 0.0, 0.0]).is_none());
        assert!(euler_from_quaternion([0.0, 0.0, 0.0, 0.0]).is_none());
        assert!(euler_from_quaternion([2.0, 0.0, 0.0, 0.0]).is_none());
    }
}
