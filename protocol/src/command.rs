//! COMMAND_LONG as Skein sends it and as the SITL reads it: the message-interval and
//! request-message commands, DO_SET_MODE in each flavour's encoding, and COMMAND_INT read
//! as the same command.

use mavlink::dialects::common::{MavCmd, COMMAND_INT_DATA, COMMAND_LONG_DATA};

use crate::mode::{Flavour, Mode};

/// A COMMAND_LONG to `target` with params 1..=7 (confirmation 0: a first transmission;
/// PX4 and ArduPilot both ignore the field for deduplication).
pub fn command_long(target: (u8, u8), command: MavCmd, params: [f32; 7]) -> COMMAND_LONG_DATA {
    let [param1, param2, param3, param4, param5, param6, param7] = params;
    COMMAND_LONG_DATA {
        param1,
        param2,
        param3,
        param4,
        param5,
        param6,
        param7,
        command,
        target_system: target.0,
        target_component: target.1,
        confirmation: 0,
    }
}

/// What MAV_CMD_SET_MESSAGE_INTERVAL's param2 asks for (MAVLink: µs; 0 the default rate;
/// −1 off).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interval {
    Default,
    Disabled,
    Micros(u64),
}

impl Interval {
    /// The interval of a `rate_hz` stream, to the nearest microsecond.
    pub fn of_rate_hz(rate_hz: f64) -> Self {
        Interval::Micros((1.0e6 / rate_hz).round() as u64)
    }

    pub fn param2(self) -> f32 {
        match self {
            Interval::Default => 0.0,
            Interval::Disabled => -1.0,
            Interval::Micros(us) => us as f32,
        }
    }

    /// The interval param2 asks for; `None` if it is not finite. Any negative value is
    /// "off", as in PX4's `MavlinkReceiver::set_message_interval`.
    pub fn from_param2(param2: f32) -> Option<Self> {
        if !param2.is_finite() {
            None
        } else if param2 < 0.0 {
            Some(Interval::Disabled)
        } else if param2 == 0.0 {
            Some(Interval::Default)
        } else {
            Some(Interval::Micros(param2 as u64))
        }
    }
}

/// MAV_CMD_SET_MESSAGE_INTERVAL for message `message_id`.
pub fn set_message_interval(target: (u8, u8), message_id: u32, interval: Interval) -> COMMAND_LONG_DATA {
    let p = [message_id as f32, interval.param2(), 0.0, 0.0, 0.0, 0.0, 0.0];
    command_long(target, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, p)
}

/// MAV_CMD_REQUEST_MESSAGE for one message `message_id`.
pub fn request_message(target: (u8, u8), message_id: u32) -> COMMAND_LONG_DATA {
    let p = [message_id as f32, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    command_long(target, MavCmd::MAV_CMD_REQUEST_MESSAGE, p)
}

/// The message id a MAV_CMD_REQUEST_MESSAGE or SET_MESSAGE_INTERVAL's param1 names;
/// `None` if it is not finite.
pub fn message_id(param1: f32) -> Option<u32> {
    param1.is_finite().then_some(param1 as u32)
}

/// MAV_CMD_DO_SET_MODE for `mode` in `flavour`'s encoding; param1 = 1,
/// MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.
pub fn set_mode(target: (u8, u8), flavour: Flavour, mode: Mode) -> COMMAND_LONG_DATA {
    let (p2, p3) = flavour.command_params(mode);
    command_long(
        target,
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, p2, p3, 0.0, 0.0, 0.0, 0.0],
    )
}

/// A COMMAND_INT read as the same COMMAND_LONG, params 5–7 being x, y, z. (Lossy for
/// latitudes and longitudes in 1e7 degrees, which none of the commands Skein reads carry.)
pub fn as_command_long(c: &COMMAND_INT_DATA) -> COMMAND_LONG_DATA {
    let p = [
        c.param1, c.param2, c.param3, c.param4, c.x as f32, c.y as f32, c.z,
    ];
    command_long((c.target_system, c.target_component), c.command, p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{MavFrame, LOCAL_POSITION_NED_DATA};
    use mavlink::MessageData;

    #[test]
    fn intervals_round_trip_through_param2() {
        for i in [Interval::Default, Interval::Disabled, Interval::Micros(20_000)] {
            assert_eq!(Interval::from_param2(i.param2()), Some(i));
        }
        assert_eq!(Interval::of_rate_hz(50.0), Interval::Micros(20_000));
        assert_eq!(Interval::of_rate_hz(3.0), Interval::Micros(333_333));
        assert_eq!(Interval::from_param2(f32::NAN), None);
        assert_eq!(Interval::from_param2(-7.0), Some(Interval::Disabled));
        let c = set_message_interval((3, 1), LOCAL_POSITION_NED_DATA::ID, Interval::of_rate_hz(50.0));
        assert_eq!(
            (c.param1, c.param2, c.target_system, c.target_component),
            (32.0, 20_000.0, 3, 1)
        );
        assert_eq!(message_id(c.param1), Some(32));
        assert_eq!(message_id(f32::INFINITY), None);
    }

    #[test]
    fn set_mode_is_read_back_as_the_same_mode() {
        for f in [Flavour::Px4, Flavour::ArduPlane] {
            for m in [Mode::External, Mode::Hold, Mode::Rtl, Mode::Auto] {
                let c = set_mode((1, 1), f, m);
                assert_eq!((c.command, c.param1), (MavCmd::MAV_CMD_DO_SET_MODE, 1.0));
                assert_eq!(f.requested_mode(c.param2, c.param3), Some(m));
            }
        }
    }

    #[test]
    fn command_int_keeps_every_param() {
        let c = COMMAND_INT_DATA {
            param1: 1.0,
            param2: 2.0,
            param3: 3.0,
            param4: 4.0,
            x: 5,
            y: 6,
            z: 7.0,
            command: MavCmd::MAV_CMD_DO_SET_MODE,
            target_system: 9,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL,
            current: 0,
            autocontinue: 0,
        };
        let l = as_command_long(&c);
        let got = [
            l.param1, l.param2, l.param3, l.param4, l.param5, l.param6, l.param7,
        ];
        assert_eq!(got, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        assert_eq!(
            (l.command, l.target_system, l.target_component),
            (c.command, 9, 1)
        );
    }
}
