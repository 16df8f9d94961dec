//! The small protocols ground stations and MAVSDK expect an answer to: PING, TIMESYNC, the
//! parameter protocol for a real (small) parameter set, and the mission protocol's list
//! request with an empty mission, so that clients never hang waiting.

use std::time::Duration;

// PING is deprecated in the dialect (superseded by TIMESYNC), but clients still send it.
#[allow(deprecated)]
use mavlink::dialects::common::PING_DATA;
use mavlink::dialects::common::{
    MavMessage, MavParamType, MISSION_COUNT_DATA, MISSION_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA,
    PARAM_SET_DATA, PARAM_VALUE_DATA, TIMESYNC_DATA,
};
use mavlink::MavHeader;

use super::VehicleConfig;

/// The parameters the SITL exposes, by PX4 name, with their setters.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Param {
    /// PX4 `COM_OF_LOSS_T`: offboard loss timeout, s.
    OffboardLoss,
    /// PX4 `NAV_LOITER_RAD`: loiter radius, m.
    LoiterRadius,
    /// PX4 `FW_R_LIM`: bank limit, degrees.
    BankLimit,
    /// PX4 `FW_P_LIM_MAX`, `FW_P_LIM_MIN`: pitch limits, degrees.
    PitchMax,
    PitchMin,
    /// Thrust at full throttle, N (Skein's own: PX4 has no such parameter).
    ThrustMax,
    /// PX4 `COM_OBL_RC_ACT` (INT32): the action when offboard is lost. The SITL defaults
    /// to 5 (Hold), what it always did; PX4's default is 0 (Position), which with no RC
    /// (as here) falls to NAV_RCL_ACT.
    OffboardLossAction,
    /// PX4 `NAV_RCL_ACT` (INT32): the RC-loss action, 2 (Return) by default.
    RcLossAction,
    /// PX4 `RTL_RETURN_ALT`: return height above home, m (informative: the SITL's RTL
    /// circles home at its present height).
    ReturnAlt,
}

pub const PARAMS: [(Param, &str); 9] = [
    (Param::OffboardLoss, "COM_OF_LOSS_T"),
    (Param::LoiterRadius, "NAV_LOITER_RAD"),
    (Param::BankLimit, "FW_R_LIM"),
    (Param::PitchMax, "FW_P_LIM_MAX"),
    (Param::PitchMin, "FW_P_LIM_MIN"),
    (Param::ThrustMax, "SK_THR_MAX_N"),
    (Param::OffboardLossAction, "COM_OBL_RC_ACT"),
    (Param::RcLossAction, "NAV_RCL_ACT"),
    (Param::ReturnAlt, "RTL_RETURN_ALT"),
];

impl Param {
    pub fn get(self, cfg: &VehicleConfig) -> f32 {
        (match self {
            Param::OffboardLoss => cfg.offboard_loss.as_secs_f64(),
            Param::LoiterRadius => cfg.loiter_radius_m,
            Param::BankLimit => cfg.limits.max_bank_rad.to_degrees(),
            Param::PitchMax => cfg.limits.max_pitch_rad.to_degrees(),
            Param::PitchMin => cfg.limits.min_pitch_rad.to_degrees(),
            Param::ThrustMax => cfg.limits.max_thrust_n,
            Param::OffboardLossAction => f64::from(cfg.offboard_loss_action),
            Param::RcLossAction => f64::from(cfg.rc_loss_action),
            Param::ReturnAlt => 60.0,
        }) as f32
    }

    /// PX4's INT32 parameters, whose PARAM_VALUE and PARAM_SET carry the integer's bits in
    /// the float field (`mavlink_parameters.cpp`).
    pub fn is_int32(self) -> bool {
        matches!(self, Param::OffboardLossAction | Param::RcLossAction)
    }

    /// Sets the parameter if `value` is sensible for it; returns whether it did.
    pub fn set(self, cfg: &mut VehicleConfig, value: f32) -> bool {
        let v = f64::from(value);
        if !v.is_finite() {
            return false;
        }
        match self {
            Param::OffboardLoss if v > 0.0 && v <= 60.0 => cfg.offboard_loss = Duration::from_secs_f64(v),
            Param::LoiterRadius if v >= 10.0 => cfg.loiter_radius_m = v,
            Param::BankLimit if v > 0.0 && v < 85.0 => cfg.limits.max_bank_rad = v.to_radians(),
            Param::PitchMax if v > 0.0 && v < 85.0 => cfg.limits.max_pitch_rad = v.to_radians(),
            Param::PitchMin if v < 0.0 && v > -85.0 => cfg.limits.min_pitch_rad = v.to_radians(),
            Param::ThrustMax if v > 0.0 => cfg.limits.max_thrust_n = v,
            Param::OffboardLossAction if (0.0..=7.0).contains(&v) && v.fract() == 0.0 => {
                cfg.offboard_loss_action = v as u8
            }
            Param::RcLossAction if (1.0..=6.0).contains(&v) && v.fract() == 0.0 => {
                cfg.rc_loss_action = v as u8
            }
            _ => return false,
        }
        true
    }
}

fn name_of(id: &[u8]) -> String {
    let end = id.iter().position(|b| *b == 0).unwrap_or(id.len());
    String::from_utf8_lossy(&id[..end]).into_owned()
}

pub fn param_value(cfg: &VehicleConfig, index: usize) -> MavMessage {
    let (param, name) = PARAMS[index];
    let (param_value, param_type) = if param.is_int32() {
        (
            f32::from_le_bytes((param.get(cfg) as i32).to_le_bytes()),
            MavParamType::MAV_PARAM_TYPE_INT32,
        )
    } else {
        (param.get(cfg), MavParamType::MAV_PARAM_TYPE_REAL32)
    };
    MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
        param_value,
        param_count: PARAMS.len() as u16,
        param_index: index as u16,
        param_id: name.into(),
        param_type,
    })
}

/// PARAM_REQUEST_READ by index (≥ 0) or by name.
pub fn read(cfg: &VehicleConfig, r: &PARAM_REQUEST_READ_DATA) -> Option<MavMessage> {
    let index = if r.param_index >= 0 {
        usize::try_from(r.param_index)
            .ok()
            .filter(|i| *i < PARAMS.len())?
    } else {
        let name = name_of(&r.param_id[..]);
        PARAMS.iter().position(|(_, n)| *n == name)?
    };
    Some(param_value(cfg, index))
}

/// PARAM_SET: sets and echoes the (possibly unchanged) value, as PX4 does.
pub fn set(cfg: &mut VehicleConfig, s: &PARAM_SET_DATA) -> Option<MavMessage> {
    let name = name_of(&s.param_id[..]);
    let index = PARAMS.iter().position(|(_, n)| *n == name)?;
    let param = PARAMS[index].0;
    // PX4 refuses a type that is not the parameter's, and reads an INT32's bits.
    let value = match (param.is_int32(), s.param_type) {
        (true, MavParamType::MAV_PARAM_TYPE_INT32) => i32::from_le_bytes(s.param_value.to_le_bytes()) as f32,
        (false, MavParamType::MAV_PARAM_TYPE_REAL32) => s.param_value,
        _ => return Some(param_value(cfg, index)),
    };
    param.set(cfg, value);
    Some(param_value(cfg, index))
}

pub fn mission_count(header: &MavHeader, r: &MISSION_REQUEST_LIST_DATA) -> MavMessage {
    MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
        count: 0,
        target_system: u8::try_from(header.system_id).unwrap_or(0),
        target_component: header.component_id,
        mission_type: r.mission_type,
        opaque_id: 0,
    })
}

#[allow(deprecated)]
pub fn pong(header: &MavHeader, p: &PING_DATA) -> Option<MavMessage> {
    // A ping addressed to someone (non-zero target) is a reply, not a request.
    (p.target_system == 0).then(|| {
        MavMessage::PING(PING_DATA {
            time_usec: p.time_usec,
            seq: p.seq,
            target_system: u8::try_from(header.system_id).unwrap_or(0),
            target_component: header.component_id,
        })
    })
}

/// TIMESYNC: a request (tc1 = 0) is answered with our time in ns, in simulated time.
pub fn timesync(now: Duration, header: &MavHeader, t: &TIMESYNC_DATA) -> Option<MavMessage> {
    (t.tc1 == 0).then(|| {
        MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1: i64::try_from(now.as_nanos()).unwrap_or(i64::MAX),
            ts1: t.ts1,
            target_system: u8::try_from(header.system_id).unwrap_or(0),
            target_component: header.component_id,
        })
    })
}
