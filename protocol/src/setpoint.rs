//! SET_ATTITUDE_TARGET as Skein sends it and as the SITL reads it: an attitude (MAVLink
//! Euler angles of the FRD body in NED, quaternions w-first) and a throttle in 0..1.
//!
//! What a setpoint *means* for the aircraft (force ↔ attitude) is physics and lives with
//! the airframe (`skein_sitl::mapping`); this module only says how it goes on the wire.

use mavlink::dialects::common::{AttitudeTargetTypemask, SET_ATTITUDE_TARGET_DATA};

/// An attitude and thrust setpoint as SET_ATTITUDE_TARGET carries it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeSetpoint {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    pub yaw_rad: f64,
    /// Throttle, 0..1.
    pub thrust: f64,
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

/// The SET_ATTITUDE_TARGET Skein streams: attitude and throttle, body rates ignored (the
/// autopilot's own rate loop flies the attitude), throttle clamped to 0..1.
pub fn encode(
    sp: &AttitudeSetpoint,
    target_system: u8,
    target_component: u8,
    time_boot_ms: u32,
) -> SET_ATTITUDE_TARGET_DATA {
    let q = quaternion_from_euler(sp.roll_rad, sp.pitch_rad, sp.yaw_rad).map(|x| x as f32);
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        q,
        body_roll_rate: 0.0,
        body_pitch_rate: 0.0,
        body_yaw_rate: 0.0,
        thrust: sp.thrust.clamp(0.0, 1.0) as f32,
        target_system,
        target_component,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        thrust_body: [0.0; 3],
    }
}

/// Why a SET_ATTITUDE_TARGET field cannot be flown.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejected {
    /// Not finite, or far from unit length: the whole message is refused.
    Quaternion,
    /// Not finite: the attitude (if any) still applies.
    Thrust,
}

impl Rejected {
    pub fn reason(self) -> &'static str {
        match self {
            Rejected::Quaternion => "SET_ATTITUDE_TARGET with an invalid quaternion",
            Rejected::Thrust => "SET_ATTITUDE_TARGET with a non-finite thrust",
        }
    }
}

/// What one SET_ATTITUDE_TARGET asks for. A field the type mask ignores is `None`; so is
/// one that cannot be flown, and `rejected` says why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// (roll, pitch, yaw), rad.
    pub attitude_rad: Option<(f64, f64, f64)>,
    /// Throttle, clamped to 0..1: `thrust`, or `thrust_body[0]` when THRUST_BODY_SET.
    pub thrust: Option<f64>,
    pub rejected: Option<Rejected>,
}

/// Reads a SET_ATTITUDE_TARGET the way PX4 does for a fixed wing: the attitude unless
/// ATTITUDE_IGNORE, the throttle unless THROTTLE_IGNORE (from `thrust_body[0]` when
/// THRUST_BODY_SET). A quaternion that is not finite or far from unit length, or a
/// throttle that is not finite, is refused and keeps the previous value.
pub fn decode(sp: &SET_ATTITUDE_TARGET_DATA) -> Decoded {
    let mask = sp.type_mask;
    let mut out = Decoded {
        attitude_rad: None,
        thrust: None,
        rejected: None,
    };
    if !mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
        match euler_from_quaternion(sp.q.map(f64::from)) {
            Some(euler) => out.attitude_rad = Some(euler),
            None => {
                out.rejected = Some(Rejected::Quaternion);
                return out;
            }
        }
    }
    if !mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
        let thrust = if mask.contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
            sp.thrust_body[0]
        } else {
            sp.thrust
        };
        if thrust.is_finite() {
            out.thrust = Some(f64::from(thrust).clamp(0.0, 1.0));
        } else {
            out.rejected = Some(Rejected::Thrust);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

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

    proptest! {
        /// What Skein sends, the SITL reads back: the same attitude (to f32 precision) and
        /// throttle, every time.
        #[test]
        fn encode_then_decode_is_the_identity(
            roll in -1.5..1.5f64, pitch in -1.4..1.4f64, yaw in -3.1..3.1f64, thrust in 0.0..1.0f64,
        ) {
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, thrust };
            let wire = encode(&sp, 7, 1, 1234);
            prop_assert_eq!((wire.target_system, wire.target_component, wire.time_boot_ms), (7, 1, 1234));
            let d = decode(&wire);
            prop_assert!(d.rejected.is_none());
            let (r, p, y) = d.attitude_rad.unwrap();
            prop_assert!((r - roll).abs() < 1e-5 && (p - pitch).abs() < 1e-5);
            prop_assert!((y - yaw).abs() < 1e-5);
            prop_assert!((d.thrust.unwrap() - thrust).abs() < 1e-7);
        }
    }

    #[test]
    fn masks_and_hostile_fields() {
        let sp = AttitudeSetpoint {
            roll_rad: 0.1,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
            thrust: 2.0,
        };
        let mut wire = encode(&sp, 1, 1, 0);
        assert_eq!(wire.thrust, 1.0, "throttle is clamped on the way out");
        wire.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
        wire.thrust = 0.25;
        assert_eq!(decode(&wire).attitude_rad, None);
        assert_eq!(decode(&wire).thrust, Some(0.25));
        wire.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET;
        wire.thrust_body = [0.5, 0.0, 0.0];
        assert_eq!(decode(&wire).thrust, Some(0.5));
        wire.thrust_body = [f32::NAN, 0.0, 0.0];
        let d = decode(&wire);
        assert_eq!((d.thrust, d.rejected), (None, Some(Rejected::Thrust)));
        let mut bad = encode(&sp, 1, 1, 0);
        bad.q = [f32::INFINITY, 0.0, 0.0, 0.0];
        let d = decode(&bad);
        assert!(d.attitude_rad.is_none() && d.thrust.is_none());
        assert_eq!(d.rejected, Some(Rejected::Quaternion));
    }
}
