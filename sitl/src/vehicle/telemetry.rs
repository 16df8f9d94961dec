//! Telemetry streams and the messages the vehicle sends: rates, SET_MESSAGE_INTERVAL, and
//! the NEU → NED / geodetic conversion (which happens only here).

use std::time::Duration;

use mavlink::dialects::common::{
    GpsFixType, MavAutopilot, MavLandedState, MavMessage, MavModeFlag, MavProtocolCapability, MavResult,
    MavState, MavSysStatusSensor, MavSysStatusSensorExtended, MavType, MavVtolState, ATTITUDE_DATA,
    ATTITUDE_QUATERNION_DATA, AUTOPILOT_VERSION_DATA, EXTENDED_SYS_STATE_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_GLOBAL_ORIGIN_DATA, GPS_RAW_INT_DATA, HEARTBEAT_DATA, HOME_POSITION_DATA, LOCAL_POSITION_NED_DATA,
    SYSTEM_TIME_DATA, SYS_STATUS_DATA, VFR_HUD_DATA,
};
use serde::{Deserialize, Serialize};

use super::Vehicle;
use crate::aircraft::Vec3;
use crate::mapping::{force_to_setpoint, FlightPath};
use skein_protocol::command::{self, Interval};
use skein_protocol::mode::{Flavour, Mode};
use skein_protocol::setpoint::quaternion_from_euler;

/// Mean Earth radius for the flat-Earth conversion, m.
const EARTH_RADIUS_M: f64 = 6_371_000.0;

pub const HEARTBEAT: u32 = 0;
pub const SYS_STATUS: u32 = 1;
pub const SYSTEM_TIME: u32 = 2;
pub const GPS_RAW_INT: u32 = 24;
pub const ATTITUDE_QUATERNION: u32 = 31;
pub const VFR_HUD: u32 = 74;
pub const EXTENDED_SYS_STATE: u32 = 245;
/// Simulated UTC at boot: 2026-01-01T00:00:00Z, µs since the Unix epoch.
pub const BOOT_UTC_USEC: u64 = 1_767_225_600_000_000;
pub const ATTITUDE: u32 = 30;
pub const LOCAL_POSITION_NED: u32 = 32;
pub const GLOBAL_POSITION_INT: u32 = 33;
pub const AUTOPILOT_VERSION: u32 = 148;
pub const HOME_POSITION: u32 = 242;
pub const GPS_GLOBAL_ORIGIN: u32 = 49;

/// The geodetic origin of the local NEU frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeoOrigin {
    pub lat_deg: f64,
    pub lon_deg: f64,
    /// Altitude AMSL of z = 0, m.
    pub alt_m: f64,
}

impl Default for GeoOrigin {
    /// PX4 SITL's default home (Zurich).
    fn default() -> Self {
        Self {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        }
    }
}

impl GeoOrigin {
    /// Latitude and longitude (degrees) of a local NEU position, flat-Earth about the origin
    /// (accurate to centimetres over a few kilometres).
    pub fn to_geodetic(&self, pos_neu_m: &Vec3) -> (f64, f64) {
        let lat = self.lat_deg + (pos_neu_m.x / EARTH_RADIUS_M).to_degrees();
        let lon =
            self.lon_deg + (pos_neu_m.y / (EARTH_RADIUS_M * self.lat_deg.to_radians().cos())).to_degrees();
        (lat, lon)
    }

    /// The inverse of [`Self::to_geodetic`] for north and east.
    pub fn to_local(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        let north = (lat_deg - self.lat_deg).to_radians() * EARTH_RADIUS_M;
        let east = (lon_deg - self.lon_deg).to_radians() * EARTH_RADIUS_M * self.lat_deg.to_radians().cos();
        (north, east)
    }
}

/// One periodic message and its schedule.
#[derive(Debug, Clone, PartialEq)]
pub struct Stream {
    pub message_id: u32,
    interval: Option<Duration>,
    default_interval: Option<Duration>,
    next: Duration,
}

impl Stream {
    fn new(message_id: u32, rate_hz: f64) -> Self {
        let interval = (rate_hz > 0.0).then(|| Duration::from_secs_f64(1.0 / rate_hz));
        Self {
            message_id,
            interval,
            default_interval: interval,
            next: Duration::ZERO,
        }
    }

    /// No more of it, until SET_MESSAGE_INTERVAL asks.
    pub fn stop(&mut self) {
        self.interval = None;
    }

    /// Delays the first message to `at`.
    pub fn start_at(&mut self, at: Duration) {
        self.next = at;
    }

    pub fn due(&self, now: Duration) -> bool {
        self.interval.is_some() && self.next <= now
    }

    pub fn next_due(&self) -> Option<Duration> {
        self.interval.map(|_| self.next)
    }

    /// Schedules the next send one interval after the last slot, skipping slots missed.
    pub fn advance(&mut self, now: Duration) {
        if let Some(i) = self.interval {
            self.next += i;
            if self.next <= now {
                self.next = now + i;
            }
        }
    }
}

pub fn default_streams(telemetry_rate_hz: f64) -> Vec<Stream> {
    vec![
        Stream::new(HEARTBEAT, 1.0),
        Stream::new(SYS_STATUS, 1.0),
        Stream::new(SYSTEM_TIME, 1.0),
        Stream::new(EXTENDED_SYS_STATE, 1.0),
        Stream::new(HOME_POSITION, 0.5),
        Stream::new(GPS_GLOBAL_ORIGIN, 1.0),
        Stream::new(GPS_RAW_INT, 5.0),
        Stream::new(VFR_HUD, 10.0),
        Stream::new(GLOBAL_POSITION_INT, telemetry_rate_hz),
        Stream::new(LOCAL_POSITION_NED, telemetry_rate_hz),
        Stream::new(ATTITUDE, telemetry_rate_hz),
        Stream::new(ATTITUDE_QUATERNION, telemetry_rate_hz),
    ]
}

/// `MAV_CMD_SET_MESSAGE_INTERVAL`: param1 the message id, param2 the interval in µs
/// (−1 disables, 0 restores the default).
pub fn set_interval(
    streams: &mut [Stream],
    param1: f32,
    param2: f32,
    _default_rate_hz: f64,
    now: Duration,
) -> MavResult {
    let (Some(id), Some(interval)) = (command::message_id(param1), Interval::from_param2(param2)) else {
        return MavResult::MAV_RESULT_DENIED;
    };
    let Some(stream) = streams.iter_mut().find(|s| s.message_id == id) else {
        return MavResult::MAV_RESULT_DENIED;
    };
    stream.interval = match interval {
        Interval::Disabled => None,
        Interval::Default => stream.default_interval,
        // Faster than 1 kHz is refused rather than silently flooding the link.
        Interval::Micros(us) if us < 1000 => return MavResult::MAV_RESULT_DENIED,
        Interval::Micros(us) => Some(Duration::from_micros(us)),
    };
    stream.next = now;
    MavResult::MAV_RESULT_ACCEPTED
}

/// The reply to `MAV_CMD_REQUEST_MESSAGE` for message `param1`, if the vehicle has one.
pub fn requested(v: &Vehicle, param1: f32) -> Option<MavMessage> {
    match command::message_id(param1)? {
        AUTOPILOT_VERSION => Some(autopilot_version(v)),
        id => build(v, id),
    }
}

/// Builds periodic message `id` from the vehicle's current state.
pub fn build(v: &Vehicle, id: u32) -> Option<MavMessage> {
    let s = v.reported;
    let time_boot_ms = v.time_since_boot().as_millis() as u32;
    let vel_ned = Vec3::new(s.vel_neu_mps.x, s.vel_neu_mps.y, -s.vel_neu_mps.z);
    Some(match id {
        HEARTBEAT => heartbeat(v),
        GLOBAL_POSITION_INT => {
            let (lat, lon) = v.cfg.origin.to_geodetic(&s.pos_neu_m);
            let hdg = v.plant.axes().chi_rad().to_degrees().rem_euclid(360.0);
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms,
                lat: (lat * 1e7).round() as i32,
                lon: (lon * 1e7).round() as i32,
                alt: ((v.cfg.origin.alt_m + s.pos_neu_m.z) * 1000.0).round() as i32,
                relative_alt: ((s.pos_neu_m.z - v.home_neu_m.z) * 1000.0).round() as i32,
                vx: (vel_ned.x * 100.0).round() as i16,
                vy: (vel_ned.y * 100.0).round() as i16,
                vz: (vel_ned.z * 100.0).round() as i16,
                hdg: ((hdg * 100.0).round() as u16) % 36000,
            })
        }
        LOCAL_POSITION_NED => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            time_boot_ms,
            x: s.pos_neu_m.x as f32,
            y: s.pos_neu_m.y as f32,
            z: -s.pos_neu_m.z as f32,
            vx: vel_ned.x as f32,
            vy: vel_ned.y as f32,
            vz: vel_ned.z as f32,
        }),
        ATTITUDE => {
            let (roll, pitch, yaw) = attitude(v);
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms,
                roll: roll as f32,
                pitch: pitch as f32,
                yaw: yaw as f32,
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
            })
        }
        HOME_POSITION => home_position(v),
        // The local frame's origin, as PX4 (`streams/GPS_GLOBAL_ORIGIN.hpp`) and
        // ArduPilot (`GCS_MAVLINK::send_gps_global_origin`) answer a request for it.
        GPS_GLOBAL_ORIGIN => MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
            latitude: (v.cfg.origin.lat_deg * 1e7).round() as i32,
            longitude: (v.cfg.origin.lon_deg * 1e7).round() as i32,
            altitude: (v.cfg.origin.alt_m * 1e3).round() as i32,
            time_usec: 0,
        }),
        SYS_STATUS => MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: MavSysStatusSensor::empty(),
            onboard_control_sensors_enabled: MavSysStatusSensor::empty(),
            onboard_control_sensors_health: MavSysStatusSensor::empty(),
            load: 0,
            voltage_battery: 12_600,
            current_battery: -1,
            drop_rate_comm: 0,
            errors_comm: 0,
            errors_count1: 0,
            errors_count2: 0,
            errors_count3: 0,
            errors_count4: 0,
            battery_remaining: 100,
            onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
            onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
            onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
        }),
        SYSTEM_TIME => MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
            time_unix_usec: BOOT_UTC_USEC + v.now.as_micros() as u64,
            time_boot_ms,
        }),
        EXTENDED_SYS_STATE => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }),
        GPS_RAW_INT => {
            let (lat, lon) = v.cfg.origin.to_geodetic(&s.pos_neu_m);
            let ground = s.vel_neu_mps.x.hypot(s.vel_neu_mps.y);
            MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: v.time_since_boot().as_micros() as u64,
                lat: (lat * 1e7).round() as i32,
                lon: (lon * 1e7).round() as i32,
                alt: ((v.cfg.origin.alt_m + s.pos_neu_m.z) * 1000.0).round() as i32,
                eph: 100,
                epv: 150,
                vel: (ground * 100.0).round().min(f64::from(u16::MAX - 1)) as u16,
                cog: ((s
                    .vel_neu_mps
                    .y
                    .atan2(s.vel_neu_mps.x)
                    .to_degrees()
                    .rem_euclid(360.0)
                    * 100.0)
                    .round() as u16)
                    % 36000,
                fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                satellites_visible: 12,
                alt_ellipsoid: 0,
                h_acc: 1000,
                v_acc: 1500,
                vel_acc: 100,
                hdg_acc: 0,
                yaw: 0,
            })
        }
        VFR_HUD => {
            let speed = s.vel_neu_mps.norm();
            let heading = v.plant.axes().chi_rad().to_degrees().rem_euclid(360.0);
            MavMessage::VFR_HUD(VFR_HUD_DATA {
                airspeed: speed as f32,
                groundspeed: s.vel_neu_mps.x.hypot(s.vel_neu_mps.y) as f32,
                alt: (v.cfg.origin.alt_m + s.pos_neu_m.z) as f32,
                climb: s.vel_neu_mps.z as f32,
                heading: heading.round() as i16 % 360,
                throttle: (v.throttle() * 100.0).clamp(0.0, 100.0).round() as u16,
            })
        }
        ATTITUDE_QUATERNION => {
            let (roll, pitch, yaw) = attitude(v);
            let q = quaternion_from_euler(roll, pitch, yaw).map(|c| c as f32);
            MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms,
                q1: q[0],
                q2: q[1],
                q3: q[2],
                q4: q[3],
                rollspeed: 0.0,
                pitchspeed: 0.0,
                yawspeed: 0.0,
                repr_offset_q: [0.0; 4],
            })
        }
        _ => return None,
    })
}

/// The attitude the applied force implies, through the shared mapping (the airframe
/// plant reports the attitude it flies).
fn attitude(v: &Vehicle) -> (f64, f64, f64) {
    if let Some(a) = v.flown_attitude() {
        return a;
    }
    let s = v.plant.state;
    let path = FlightPath::from_velocity(&s.vel_neu_mps, &v.plant.axes());
    let (sp, _) = force_to_setpoint(&v.applied_n, &path, &v.cfg.airframe, &v.cfg.limits);
    (sp.roll_rad, sp.pitch_rad, sp.yaw_rad)
}

fn heartbeat(v: &Vehicle) -> MavMessage {
    let mut base =
        MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
    if v.armed {
        base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
    }
    base |= match v.mode {
        Mode::External => MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED,
        Mode::Hold | Mode::Rtl | Mode::Auto => {
            MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
        }
    };
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: v.cfg.flavour.custom_mode(v.mode),
        mavtype: MavType::MAV_TYPE_FIXED_WING,
        autopilot: match v.cfg.flavour {
            Flavour::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
            Flavour::ArduPlane => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
        },
        base_mode: base,
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

fn autopilot_version(v: &Vehicle) -> MavMessage {
    MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
        // Only what this SITL implements today.
        capabilities: MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
        // Unique per vehicle, so ground stations never merge two SITL instances.
        uid: 0x5345_494E_0000_0000 | u64::from(v.cfg.system_id),
        flight_sw_version: 0x0001_0000,
        middleware_sw_version: 0,
        os_sw_version: 0,
        board_version: 0,
        vendor_id: 0,
        product_id: 0,
        flight_custom_version: [0; 8],
        middleware_custom_version: [0; 8],
        os_custom_version: [0; 8],
        uid2: [0; 18],
    })
}

fn home_position(v: &Vehicle) -> MavMessage {
    let (lat, lon) = v.cfg.origin.to_geodetic(&v.home_neu_m);
    MavMessage::HOME_POSITION(HOME_POSITION_DATA {
        latitude: (lat * 1e7).round() as i32,
        longitude: (lon * 1e7).round() as i32,
        altitude: ((v.cfg.origin.alt_m + v.home_neu_m.z) * 1000.0).round() as i32,
        x: v.home_neu_m.x as f32,
        y: v.home_neu_m.y as f32,
        z: -v.home_neu_m.z as f32,
        q: quaternion_from_euler(0.0, 0.0, 0.0).map(|c| c as f32),
        approach_x: 0.0,
        approach_y: 0.0,
        approach_z: 0.0,
        time_usec: v.time_since_boot().as_micros() as u64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn geodetic_round_trip_and_units() {
        let o = GeoOrigin::default();
        let (lat, lon) = o.to_geodetic(&Vec3::new(1000.0, -500.0, 0.0));
        assert!(lat > o.lat_deg && lon < o.lon_deg);
        let (n, e) = o.to_local(lat, lon);
        assert!((n - 1000.0).abs() < 1e-6 && (e + 500.0).abs() < 1e-6);
        // One degree of latitude is about 111.2 km.
        let (lat1, _) = o.to_geodetic(&Vec3::new(111_195.0, 0.0, 0.0));
        assert!((lat1 - o.lat_deg - 1.0).abs() < 1e-4);
    }

    #[test]
    fn message_interval_rules() {
        let mut streams = default_streams(50.0);
        let local = streams
            .iter()
            .position(|s| s.message_id == LOCAL_POSITION_NED)
            .unwrap();
        let now = Duration::from_secs(3);
        assert_eq!(
            set_interval(&mut streams, 32.0, 4000.0, 50.0, now),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(streams[local].interval, Some(Duration::from_micros(4000)));
        assert_eq!(
            set_interval(&mut streams, 32.0, -1.0, 50.0, now),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert!(!streams[local].due(now));
        assert_eq!(
            set_interval(&mut streams, 32.0, 0.0, 50.0, now),
            MavResult::MAV_RESULT_ACCEPTED
        );
        assert_eq!(streams[local].interval, Some(Duration::from_secs_f64(0.02)));
        assert_eq!(
            set_interval(&mut streams, 999.0, 1e5, 50.0, now),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(
            set_interval(&mut streams, f32::NAN, 1e5, 50.0, now),
            MavResult::MAV_RESULT_DENIED
        );
        assert_eq!(
            set_interval(&mut streams, 33.0, 10.0, 50.0, now),
            MavResult::MAV_RESULT_DENIED
        );
    }
}
