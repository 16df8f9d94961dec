//! SET_ATTITUDE_TARGET as Skein sends it and as the SITL reads it: an attitude (MAVLink
//! Euler angles of the FRD body in NED, quaternions w-first) and a throttle in 0..1.
//!
//! What a setpoint *means* for the aircraft (force ↔ attitude) is physics and lives with
//! the airframe (`skein_sitl::mapping`); this module only says how it goes on the wire.

use mavlink::dialects::common::{AttitudeTargetTypemask, SET_ATTITUDE_TARGET_DATA};

use crate::mode::Flavour;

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

/// The type mask Skein sends to `flavour`, so that each autopilot takes roll, pitch and
/// throttle from the message and nothing else. The two read the same bits differently.
///
/// - **PX4** (main at 02e73e3b, `src/modules/mavlink/mavlink_receiver.cpp`,
///   `handle_message_set_attitude_target`, L1636–1683): `attitude = !(mask &
///   ATTITUDE_IGNORE)` copies `q` into `vehicle_attitude_setpoint` (in OFFBOARD);
///   `body_rates` needs both the roll- and pitch-rate bits clear, so with them set no
///   rate setpoint competes; THROTTLE_IGNORE clear puts `thrust` on `thrust_body[0]` for
///   MAV_TYPE fixed wing (`fill_thrust`). `fw_att_control/FixedwingAttitudeControl.cpp`
///   (L299–311) takes only φ and θ from the quaternion; its yaw controller coordinates the
///   turn, so the quaternion's yaw is never flown. Mask: the three body-rate bits (0x07).
/// - **ArduPlane 4.5.7** (`ArduPlane/GCS_Mavlink.cpp`, `GCS_MAVLINK_Plane::handle_message`,
///   case SET_ATTITUDE_TARGET, L1260–1325; GUIDED only): the mask is inverted
///   (`type_mask ^ 0xFF`) and `attitude_mask = inverted & 0b10000111`. Roll is forced
///   when `attitude_mask & 0b10000001`, pitch when `& 0b10000010`, yaw when
///   `& 0b10000100`: *any* message whose attitude is not ignored forces all three, each
///   from the quaternion's Euler angle. A forced yaw is then the rudder command itself,
///   in centidegrees (`Attitude.cpp`, `Plane::calc_nav_yaw_coordinated`, L481–484:
///   `commanded_rudder = guided_state.forced_rpy_cd.z` for 3 s, constrained to ±4500),
///   so a heading of 90° is full right rudder. Mask 0x07 therefore put the course on the rudder, and real
///   ArduPlanes spiralled down. Mask: ATTITUDE_IGNORE and BODY_YAW_RATE_IGNORE (0x84),
///   which forces roll and pitch (still read from the quaternion, not from the rate
///   fields) and leaves the rudder to ArduPlane's own yaw controller; throttle is forced
///   while THROTTLE_IGNORE is clear.
pub fn type_mask_for(flavour: Flavour) -> AttitudeTargetTypemask {
    use AttitudeTargetTypemask as M;
    match flavour {
        Flavour::Px4 => {
            M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        }
        Flavour::ArduPlane => {
            M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        }
    }
}

/// The SET_ATTITUDE_TARGET Skein streams to `flavour`: attitude and throttle with the
/// mask that autopilot reads as roll, pitch and throttle ([`type_mask_for`]), body rates
/// zero, throttle clamped to 0..1. The quaternion carries the setpoint's yaw (the path's
/// course) for logs and tools; neither autopilot flies it.
pub fn encode(
    sp: &AttitudeSetpoint,
    flavour: Flavour,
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
        type_mask: type_mask_for(flavour),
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

/// What one SET_ATTITUDE_TARGET asks of an autopilot. An axis the autopilot does not take
/// from it is `None`; so is one that cannot be flown, and `rejected` says why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    pub roll_rad: Option<f64>,
    pub pitch_rad: Option<f64>,
    /// PX4: the attitude's yaw (its fixed-wing controller coordinates yaw itself).
    /// ArduPlane: the forced yaw, which it flies as the rudder command.
    pub yaw_rad: Option<f64>,
    /// Throttle, clamped to 0..1: `thrust`, or `thrust_body[0]` when THRUST_BODY_SET (PX4).
    pub thrust: Option<f64>,
    pub rejected: Option<Rejected>,
}

impl Decoded {
    const NONE: Self = Self {
        roll_rad: None,
        pitch_rad: None,
        yaw_rad: None,
        thrust: None,
        rejected: None,
    };
}

/// Reads a SET_ATTITUDE_TARGET the way `flavour` does for a fixed wing ([`type_mask_for`]
/// cites both). A quaternion that is not finite or far from unit length refuses the whole
/// message (both autopilots would fly garbage; the SITL keeps the previous setpoint), and
/// a throttle that is not finite keeps the previous throttle.
pub fn decode(sp: &SET_ATTITUDE_TARGET_DATA, flavour: Flavour) -> Decoded {
    use AttitudeTargetTypemask as M;
    let mask = sp.type_mask;
    let (roll, pitch, yaw, throttle) = match flavour {
        // PX4: the attitude unless ATTITUDE_IGNORE, the throttle unless THROTTLE_IGNORE.
        Flavour::Px4 => {
            let attitude = !mask.contains(M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE);
            (
                attitude,
                attitude,
                attitude,
                !mask.contains(M::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE),
            )
        }
        // ArduPlane 4.5: the inverted mask, axis by axis, as `handle_set_attitude_target`.
        Flavour::ArduPlane => {
            let inverted = !mask.bits();
            let attitude_mask = inverted & 0b1000_0111;
            (
                attitude_mask & 0b1000_0001 != 0,
                attitude_mask & 0b1000_0010 != 0,
                attitude_mask & 0b1000_0100 != 0,
                inverted & 0b0100_0000 != 0,
            )
        }
    };
    let mut out = Decoded::NONE;
    if roll || pitch || yaw {
        let Some((r, p, y)) = euler_from_quaternion(sp.q.map(f64::from)) else {
            out.rejected = Some(Rejected::Quaternion);
            return out;
        };
        out.roll_rad = roll.then_some(r);
        out.pitch_rad = pitch.then_some(p);
        out.yaw_rad = yaw.then_some(y);
    }
    if throttle {
        let thrust = if flavour == Flavour::Px4 && mask.contains(M::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET)
        {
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
        /// What Skein sends, each autopilot reads back: PX4 the whole attitude, ArduPlane
        /// roll and pitch and never the yaw (to f32 precision), and the throttle.
        #[test]
        fn encode_then_decode_is_the_identity_each_autopilot_reads(
            roll in -1.5..1.5f64, pitch in -1.4..1.4f64, yaw in -3.1..3.1f64, thrust in 0.0..1.0f64,
        ) {
            let sp = AttitudeSetpoint { roll_rad: roll, pitch_rad: pitch, yaw_rad: yaw, thrust };
            for flavour in [Flavour::Px4, Flavour::ArduPlane] {
                let wire = encode(&sp, flavour, 7, 1, 1234);
                prop_assert_eq!((wire.target_system, wire.target_component, wire.time_boot_ms), (7, 1, 1234));
                let d = decode(&wire, flavour);
                prop_assert!(d.rejected.is_none());
                let (r, p) = (d.roll_rad.unwrap(), d.pitch_rad.unwrap());
                prop_assert!((r - roll).abs() < 1e-5 && (p - pitch).abs() < 1e-5);
                match flavour {
                    Flavour::Px4 => prop_assert!((d.yaw_rad.unwrap() - yaw).abs() < 1e-5),
                    Flavour::ArduPlane => prop_assert_eq!(d.yaw_rad, None, "the rudder is ArduPlane's"),
                }
                prop_assert!((d.thrust.unwrap() - thrust).abs() < 1e-7);
            }
        }
    }

    #[test]
    fn ardu_plane_reads_every_unignored_attitude_as_roll_pitch_and_yaw() {
        use AttitudeTargetTypemask as M;
        let sp = AttitudeSetpoint {
            roll_rad: 0.2,
            pitch_rad: 0.05,
            yaw_rad: 1.5,
            thrust: 0.6,
        };
        let mut wire = encode(&sp, Flavour::ArduPlane, 1, 1, 0);
        assert_eq!(wire.type_mask.bits(), 0x84);
        // Mask 0x07, what Skein once sent: ArduPlane forces the yaw too (its rudder).
        wire.type_mask = type_mask_for(Flavour::Px4);
        let d = decode(&wire, Flavour::ArduPlane);
        assert!((d.yaw_rad.unwrap() - 1.5).abs() < 1e-5, "{d:?}");
        // Every mask bit pattern: yaw is forced exactly when ATTITUDE_IGNORE or
        // YAW_RATE_IGNORE is clear; throttle exactly when THROTTLE_IGNORE is clear.
        for bits in 0..=255u8 {
            wire.type_mask = M::from_bits_truncate(bits);
            let d = decode(&wire, Flavour::ArduPlane);
            assert_eq!(
                d.yaw_rad.is_some(),
                bits & 0x80 == 0 || bits & 0x04 == 0,
                "{bits:#04x}"
            );
            assert_eq!(
                d.roll_rad.is_some(),
                bits & 0x80 == 0 || bits & 0x01 == 0,
                "{bits:#04x}"
            );
            assert_eq!(d.thrust.is_some(), bits & 0x40 == 0, "{bits:#04x}");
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
        let px4 = |w: &SET_ATTITUDE_TARGET_DATA| decode(w, Flavour::Px4);
        let mut wire = encode(&sp, Flavour::Px4, 1, 1, 0);
        assert_eq!(wire.thrust, 1.0, "throttle is clamped on the way out");
        wire.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
        wire.thrust = 0.25;
        assert_eq!(px4(&wire).roll_rad, None);
        assert_eq!(px4(&wire).thrust, Some(0.25));
        wire.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET;
        wire.thrust_body = [0.5, 0.0, 0.0];
        assert_eq!(px4(&wire).thrust, Some(0.5));
        wire.thrust_body = [f32::NAN, 0.0, 0.0];
        let d = px4(&wire);
        assert_eq!((d.thrust, d.rejected), (None, Some(Rejected::Thrust)));
        for flavour in [Flavour::Px4, Flavour::ArduPlane] {
            let mut bad = encode(&sp, flavour, 1, 1, 0);
            bad.q = [f32::INFINITY, 0.0, 0.0, 0.0];
            let d = decode(&bad, flavour);
            assert!(d.roll_rad.is_none() && d.thrust.is_none());
            assert_eq!(d.rejected, Some(Rejected::Quaternion));
        }
    }
}
