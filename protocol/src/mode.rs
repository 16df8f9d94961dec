//! Flight modes and how each autopilot flavour encodes them in HEARTBEAT.
//!
//! PX4 packs `custom_mode` as {u16 reserved, u8 main_mode, u8 sub_mode}: OFFBOARD is
//! main 6 (`6 << 16`), AUTO is main 4 with sub LOITER 3 or RTL 5. ArduPlane uses plain mode
//! numbers: GUIDED 15, LOITER 12, RTL 11, AUTO 10.

use serde::{Deserialize, Serialize};

/// Which autopilot a SITL vehicle behaves like.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Flavour {
    #[default]
    Px4,
    ArduPlane,
}

/// What the vehicle is doing, independent of flavour.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// External attitude control: PX4 OFFBOARD, ArduPlane GUIDED.
    External,
    /// Circle the point where the mode was entered: PX4 AUTO.LOITER (hold), ArduPlane LOITER.
    Hold,
    /// Return to launch: circle home.
    Rtl,
    /// ArduPlane AUTO with an empty mission behaves as a loiter here.
    Auto,
}

const PX4_MAIN_AUTO: u32 = 4;
const PX4_MAIN_OFFBOARD: u32 = 6;
const PX4_SUB_LOITER: u32 = 3;
const PX4_SUB_MISSION: u32 = 4;
const PX4_SUB_RTL: u32 = 5;

const PLANE_AUTO: u32 = 10;
const PLANE_RTL: u32 = 11;
const PLANE_LOITER: u32 = 12;
const PLANE_GUIDED: u32 = 15;

impl Flavour {
    /// HEARTBEAT `custom_mode` for `mode`.
    pub fn custom_mode(self, mode: Mode) -> u32 {
        match self {
            Flavour::Px4 => match mode {
                Mode::External => PX4_MAIN_OFFBOARD << 16,
                Mode::Hold => (PX4_MAIN_AUTO << 16) | (PX4_SUB_LOITER << 24),
                Mode::Rtl => (PX4_MAIN_AUTO << 16) | (PX4_SUB_RTL << 24),
                Mode::Auto => (PX4_MAIN_AUTO << 16) | (PX4_SUB_MISSION << 24),
            },
            Flavour::ArduPlane => match mode {
                Mode::External => PLANE_GUIDED,
                Mode::Hold => PLANE_LOITER,
                Mode::Rtl => PLANE_RTL,
                Mode::Auto => PLANE_AUTO,
            },
        }
    }

    /// The mode a `MAV_CMD_DO_SET_MODE` asks for: param2 is PX4's main mode (param3 its sub
    /// mode) or ArduPlane's mode number. `None` for modes this SITL does not fly.
    pub fn requested_mode(self, param2: f32, param3: f32) -> Option<Mode> {
        // A saturating cast: NaN (which real clients send) becomes 0, an unknown mode.
        let (main, sub) = (param2 as u32, param3 as u32);
        match self {
            Flavour::Px4 => match (main, sub) {
                (PX4_MAIN_OFFBOARD, _) => Some(Mode::External),
                (PX4_MAIN_AUTO, PX4_SUB_LOITER) => Some(Mode::Hold),
                (PX4_MAIN_AUTO, PX4_SUB_RTL) => Some(Mode::Rtl),
                (PX4_MAIN_AUTO, PX4_SUB_MISSION) => Some(Mode::Auto),
                _ => None,
            },
            Flavour::ArduPlane => match main {
                PLANE_GUIDED => Some(Mode::External),
                PLANE_LOITER => Some(Mode::Hold),
                PLANE_RTL => Some(Mode::Rtl),
                PLANE_AUTO => Some(Mode::Auto),
                _ => None,
            },
        }
    }

    /// `MAV_CMD_DO_SET_MODE` (param2, param3) that ask for `mode`: the inverse of
    /// [`Flavour::requested_mode`]. param1 is always 1, MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
    pub fn command_params(self, mode: Mode) -> (f32, f32) {
        let custom = self.custom_mode(mode);
        match self {
            Flavour::Px4 => (((custom >> 16) & 0xff) as f32, (custom >> 24) as f32),
            Flavour::ArduPlane => (custom as f32, 0.0),
        }
    }

    /// Whether a HEARTBEAT's `base_mode` bits and `custom_mode` are an encoding this
    /// autopilot can send, whether or not Skein knows the mode. Both set
    /// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in every HEARTBEAT.
    /// - PX4 (`px4_custom_mode.h`): the low 16 bits are reserved (zero), the main mode is
    ///   1..=12 (MANUAL … ALTITUDE_CRUISE), the sub mode is 0 except in AUTO (1..=19: READY …
    ///   EXTERNAL8) and POSCTL (0..=2: POSCTL, ORBIT, SLOW).
    /// - ArduPlane (`mode.h`): one of its mode numbers, 0..=26 without the unused 9.
    pub fn is_valid_heartbeat_mode(self, base_mode: u8, custom_mode: u32) -> bool {
        const CUSTOM_MODE_ENABLED: u8 = 1;
        if base_mode & CUSTOM_MODE_ENABLED == 0 {
            return false;
        }
        match self {
            Flavour::Px4 => {
                let (reserved, main, sub) = (
                    custom_mode & 0xffff,
                    (custom_mode >> 16) & 0xff,
                    custom_mode >> 24,
                );
                const POSCTL: u32 = 3;
                reserved == 0
                    && (1..=12).contains(&main)
                    && match main {
                        PX4_MAIN_AUTO => (1..=19).contains(&sub),
                        POSCTL => sub <= 2,
                        _ => sub == 0,
                    }
            }
            Flavour::ArduPlane => custom_mode <= 26 && custom_mode != 9,
        }
    }

    /// Decodes a HEARTBEAT `custom_mode` (the bridge uses this to confirm mode changes).
    pub fn mode_of(self, custom_mode: u32) -> Option<Mode> {
        match self {
            Flavour::Px4 => {
                self.requested_mode(((custom_mode >> 16) & 0xff) as f32, (custom_mode >> 24) as f32)
            }
            Flavour::ArduPlane => self.requested_mode(custom_mode as f32, 0.0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn px4_offboard_is_six_shifted_sixteen() {
        assert_eq!(Flavour::Px4.custom_mode(Mode::External), 6 << 16);
        assert_eq!(Flavour::Px4.custom_mode(Mode::Hold), (4 << 16) | (3 << 24));
        assert_eq!(Flavour::ArduPlane.custom_mode(Mode::External), 15);
        assert_eq!(Flavour::ArduPlane.custom_mode(Mode::Hold), 12);
    }

    #[test]
    fn every_encoded_mode_is_a_valid_heartbeat_and_random_words_are_not() {
        const CUSTOM: u8 = 1;
        for f in [Flavour::Px4, Flavour::ArduPlane] {
            for m in [Mode::External, Mode::Hold, Mode::Rtl, Mode::Auto] {
                assert!(
                    f.is_valid_heartbeat_mode(CUSTOM | 0x80, f.custom_mode(m)),
                    "{f:?} {m:?}"
                );
                assert!(
                    !f.is_valid_heartbeat_mode(0x80, f.custom_mode(m)),
                    "needs CUSTOM_MODE_ENABLED"
                );
            }
        }
        // Modes Skein does not fly are still valid: a pilot's MANUAL (PX4 1 << 16, Plane 0)
        // and FBWA (Plane 5) must release the vehicle, not be ignored.
        assert!(Flavour::Px4.is_valid_heartbeat_mode(CUSTOM, 1 << 16));
        assert!(Flavour::Px4.is_valid_heartbeat_mode(CUSTOM, (3 << 16) | (1 << 24)));
        assert!(Flavour::ArduPlane.is_valid_heartbeat_mode(CUSTOM, 0));
        assert!(Flavour::ArduPlane.is_valid_heartbeat_mode(CUSTOM, 5));
        for word in [
            0,
            1,
            6 << 16 | 1,
            6 << 16 | 2 << 24,
            13 << 16,
            4 << 16,
            4 << 16 | 20 << 24,
        ] {
            assert!(!Flavour::Px4.is_valid_heartbeat_mode(CUSTOM, word), "{word:#x}");
        }
        for word in [9, 27, u32::MAX] {
            assert!(
                !Flavour::ArduPlane.is_valid_heartbeat_mode(CUSTOM, word),
                "{word}"
            );
        }
        // Of 100 000 random words (a fixed LCG), almost none pass for PX4.
        let mut x: u32 = 12345;
        let passed = (0..100_000)
            .filter(|_| {
                x = x.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                Flavour::Px4.is_valid_heartbeat_mode(CUSTOM, x)
            })
            .count();
        assert!(passed < 10, "{passed}");
    }

    #[test]
    fn encoding_round_trips_and_nan_is_unknown() {
        for f in [Flavour::Px4, Flavour::ArduPlane] {
            for m in [Mode::External, Mode::Hold, Mode::Rtl, Mode::Auto] {
                assert_eq!(f.mode_of(f.custom_mode(m)), Some(m));
                let (p2, p3) = f.command_params(m);
                assert_eq!(f.requested_mode(p2, p3), Some(m));
            }
            assert_eq!(f.requested_mode(f32::NAN, f32::NAN), None);
        }
        assert_eq!(Flavour::Px4.requested_mode(6.0, f32::NAN), Some(Mode::External));
    }
}
