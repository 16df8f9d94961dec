//! A recorded flight played back (`skein replay`): the fleet as its `.tlog` saw it, at any
//! instant of the log, as the same [`FleetView`] the live console shows. Pure: it is given
//! the log's frames and a time, and knows nothing of files, clocks or HTTP.
//!
//! What a tlog holds is telemetry, so that is what a replay shows: each vehicle's position
//! and course (LOCAL_POSITION_NED), mode and arming (HEARTBEAT), and the thrust and bank
//! Skein commanded it (SET_ATTITUDE_TARGET). A vehicle flown in OFFBOARD/GUIDED is shown
//! engaged, otherwise handed back; its link is lost after [`LINK_LOST`] without a frame.
//! The controller's own state (errors, m̂, saturation) is not in the log and is not shown;
//! μ2, which needs only positions, is.

use mavlink::dialects::common::{MavAutopilot, MavMessage, MavModeFlag};
use skein_protocol::mode::{Flavour, Mode};

use crate::bridge::view::{EdgeView, FleetMetrics, FleetView, VehicleView};

/// A vehicle silent this long is shown with its link lost (the bridge's default
/// `heartbeat_timeout_s`).
pub const LINK_LOST_S: f64 = 1.5;
/// [`LINK_LOST_S`] in µs.
const LINK_LOST: u64 = 1_500_000;

/// A flight's log, in order, and the vehicles in it.
#[derive(Debug, Clone)]
pub struct Recording {
    /// (stamp µs, sender sysid, message), by stamp.
    frames: Vec<(u64, u8, MavMessage)>,
    /// The vehicles' system ids, in slot order.
    pub sysids: Vec<u8>,
    /// The graph's edges (0-based slots), if the scenario is known.
    pub edges: Vec<(usize, usize)>,
    /// Where each vehicle's local frame sits in the mission frame, NED m: its first
    /// GPS_GLOBAL_ORIGIN in the log from the first one (zero without one), as the bridge
    /// placed it (`link::origin`).
    placements_ned_m: Vec<[f64; 3]>,
    start_us: u64,
    end_us: u64,
}

impl Recording {
    /// The log's frames; the vehicles are those that sent a LOCAL_POSITION_NED, in the
    /// order of `order` (the scenario's system ids; others follow, ascending).
    pub fn new(
        mut frames: Vec<(u64, u8, MavMessage)>,
        order: &[u8],
        edges: Vec<(usize, usize)>,
    ) -> Result<Self, String> {
        frames.sort_by_key(|f| f.0);
        let mut seen: Vec<u8> = frames
            .iter()
            .filter(|(_, _, m)| matches!(m, MavMessage::LOCAL_POSITION_NED(_)))
            .map(|f| f.1)
            .collect();
        seen.sort_unstable();
        seen.dedup();
        if seen.is_empty() {
            return Err("no vehicle's LOCAL_POSITION_NED in the log: nothing to replay".into());
        }
        let mut sysids: Vec<u8> = order.iter().copied().filter(|s| seen.contains(s)).collect();
        sysids.extend(seen.iter().filter(|s| !order.contains(s)));
        let (start_us, end_us) = (frames[0].0, frames[frames.len() - 1].0);
        let mut origins: Vec<Option<crate::link::origin::GeoPoint>> = vec![None; sysids.len()];
        let mut anchor = None;
        for (_, from, m) in &frames {
            if let (MavMessage::GPS_GLOBAL_ORIGIN(o), Some(k)) = (m, sysids.iter().position(|s| s == from)) {
                if let (None, Ok(origin)) = (origins[k], crate::link::origin::GeoPoint::from_message(o)) {
                    origins[k] = Some(origin);
                    anchor.get_or_insert(origin);
                }
            }
        }
        let placements_ned_m = origins
            .iter()
            .map(|o| match (o, anchor) {
                (Some(o), Some(a)) => {
                    let neu = a.neu_of(o);
                    [neu.x, neu.y, -neu.z]
                }
                _ => [0.0; 3],
            })
            .collect();
        // Edges are only kept when the slots are the scenario's.
        let edges = if sysids.len() == order.len() && sysids == order {
            edges
        } else {
            Vec::new()
        };
        Ok(Self {
            frames,
            sysids,
            edges,
            placements_ned_m,
            start_us,
            end_us,
        })
    }

    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// From the first frame to the last, s.
    pub fn duration_s(&self) -> f64 {
        (self.end_us - self.start_us) as f64 * 1e-6
    }
}

/// One vehicle as the log has shown it so far.
#[derive(Debug, Clone, Default)]
struct Seen {
    pos_ned_m: Option<[f64; 3]>,
    heading_deg: Option<f64>,
    position_at_us: Option<u64>,
    last_frame_us: Option<u64>,
    mode: Option<Mode>,
    flavour: Option<Flavour>,
    armed: bool,
    thrust: Option<f64>,
    bank_deg: Option<f64>,
    samples: u64,
    setpoints: u64,
    /// Where it was when Skein sent it its last setpoint: the end of formation control.
    at_last_setpoint_ned_m: Option<[f64; 3]>,
    /// Its latest `time_boot_ms`, s.
    boot_s: Option<f64>,
    /// Its last position at or before the mission's end (with a [`MissionTime`]).
    at_mission_end_ned_m: Option<[f64; 3]>,
}

/// How the log's vehicle clocks map to mission time: the run's `metrics.json` says when
/// the mission started on the vehicles' boot clock (`mission_start_s`) and when its last
/// sample was (`final_t_s`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionTime {
    /// Vehicle boot time at mission time 0, s.
    pub start_boot_s: f64,
    /// Mission time of the run's end, s.
    pub end_s: f64,
}

/// The log played up to a time.
#[derive(Debug, Clone)]
pub struct Player {
    recording: Recording,
    /// Frames applied so far.
    cursor: usize,
    /// Log time, µs since its first frame.
    at_us: u64,
    seen: Vec<Seen>,
    mission: Option<MissionTime>,
}

/// Roll of a unit quaternion [w, x, y, z], rad (the aerospace 3-2-1 sequence).
fn roll_of(q: [f32; 4]) -> f64 {
    let [w, x, y, z] = q.map(f64::from);
    (2.0 * (w * x + y * z)).atan2(1.0 - 2.0 * (x * x + y * y))
}

/// One frame's news about the vehicles `sysids` (in slot order).
fn apply(
    sysids: &[u8],
    placements_ned_m: &[[f64; 3]],
    seen: &mut [Seen],
    mission: Option<MissionTime>,
    stamp: u64,
    from: u8,
    message: &MavMessage,
) {
    if let MavMessage::SET_ATTITUDE_TARGET(sp) = message {
        if let Some(k) = sysids.iter().position(|s| *s == sp.target_system) {
            let v = &mut seen[k];
            v.thrust = Some(f64::from(sp.thrust)).filter(|t| t.is_finite());
            v.bank_deg = Some(roll_of(sp.q).to_degrees()).filter(|r| r.is_finite());
            v.setpoints += 1;
            v.at_last_setpoint_ned_m = v.pos_ned_m;
        }
        return;
    }
    let Some(k) = sysids.iter().position(|s| *s == from) else {
        return;
    };
    let v = &mut seen[k];
    v.last_frame_us = Some(stamp);
    match message {
        MavMessage::LOCAL_POSITION_NED(p) => {
            let local = [p.x, p.y, p.z].map(f64::from);
            let pos = [0, 1, 2].map(|a| local[a] + placements_ned_m[k][a]);
            if pos.iter().all(|c| c.is_finite()) {
                v.pos_ned_m = Some(pos);
                v.position_at_us = Some(stamp);
                v.samples += 1;
                let boot_s = f64::from(p.time_boot_ms) * 1e-3;
                v.boot_s = Some(boot_s);
                if mission.is_some_and(|m| boot_s - m.start_boot_s <= m.end_s + 1e-9) {
                    v.at_mission_end_ned_m = Some(pos);
                }
                let (vn, ve) = (f64::from(p.vx), f64::from(p.vy));
                if vn.hypot(ve) > 0.5 {
                    v.heading_deg = Some(ve.atan2(vn).to_degrees().rem_euclid(360.0));
                }
            }
        }
        MavMessage::HEARTBEAT(h) => {
            let flavour = match h.autopilot {
                MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Flavour::Px4),
                MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Flavour::ArduPlane),
                _ => None,
            };
            if let Some(f) = flavour {
                v.flavour = Some(f);
                v.mode = f.mode_of(h.custom_mode);
                v.armed = h.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            }
        }
        _ => {}
    }
}

impl Player {
    pub fn new(recording: Recording, mission: Option<MissionTime>) -> Self {
        let n = recording.sysids.len();
        Self {
            recording,
            cursor: 0,
            at_us: 0,
            seen: vec![Seen::default(); n],
            mission,
        }
    }

    /// Mission time now, from the vehicles' boot clocks (with a [`MissionTime`]).
    pub fn mission_s(&self) -> Option<f64> {
        let m = self.mission?;
        let boot = self
            .seen
            .iter()
            .filter_map(|v| v.boot_s)
            .fold(None, |a: Option<f64>, b| Some(a.map_or(b, |a| a.max(b))))?;
        Some(boot - m.start_boot_s)
    }

    pub fn mission(&self) -> Option<MissionTime> {
        self.mission
    }

    /// Each vehicle's last position at or before the mission's end.
    pub fn at_mission_end_ned_m(&self) -> Vec<Option<[f64; 3]>> {
        self.seen.iter().map(|v| v.at_mission_end_ned_m).collect()
    }

    pub fn recording(&self) -> &Recording {
        &self.recording
    }

    /// Log time now, s since its first frame.
    pub fn t_s(&self) -> f64 {
        self.at_us as f64 * 1e-6
    }

    pub fn at_end(&self) -> bool {
        self.cursor == self.recording.frames.len()
    }

    /// Plays to log time `t_s` (clamped to the log; NaN is its start), forwards or back: a step back
    /// starts again from the first frame.
    pub fn seek(&mut self, t_s: f64) {
        let t_s = if t_s.is_nan() {
            0.0
        } else {
            t_s.clamp(0.0, self.recording.duration_s())
        };
        let target = (t_s * 1e6).round() as u64;
        if target < self.at_us {
            self.cursor = 0;
            self.seen = vec![Seen::default(); self.seen.len()];
        }
        self.at_us = target;
        let until = self.recording.start_us + target;
        while let Some((stamp, from, message)) = self.recording.frames.get(self.cursor) {
            if *stamp > until {
                break;
            }
            apply(
                &self.recording.sysids,
                &self.recording.placements_ned_m,
                &mut self.seen,
                self.mission,
                *stamp,
                *from,
                message,
            );
            self.cursor += 1;
        }
    }

    /// Each vehicle's position when Skein last commanded it (`None`: never commanded).
    pub fn at_last_setpoint_ned_m(&self) -> Vec<Option<[f64; 3]>> {
        self.seen.iter().map(|v| v.at_last_setpoint_ned_m).collect()
    }

    /// The fleet at the current log time, as the console shows it.
    pub fn view(&self) -> FleetView {
        let now = self.recording.start_us + self.at_us;
        let age = |at: Option<u64>| at.map(|t| now.saturating_sub(t) as f64 * 1e-6);
        let vehicles: Vec<VehicleView> = self
            .seen
            .iter()
            .enumerate()
            .map(|(k, v)| {
                let engaged = v.mode == Some(Mode::External);
                let lost = v.last_frame_us.is_none_or(|t| now.saturating_sub(t) > LINK_LOST);
                VehicleView {
                    slot: k + 1,
                    sysid: self.recording.sysids[k],
                    flavour: v.flavour.map_or("unknown".into(), |f| format!("{f:?}")),
                    phase: if engaged { "Engaged" } else { "Closed" }.into(),
                    mode: v.mode.map(|m| format!("{m:?}")),
                    armed: v.armed,
                    commanded: v.setpoints > 0,
                    under_control: engaged,
                    link_lost: lost,
                    sample_age_s: age(v.position_at_us),
                    pos_ned_m: v.pos_ned_m,
                    heading_deg: v.heading_deg,
                    thrust: v.thrust,
                    bank_deg: v.bank_deg,
                    samples: v.samples,
                    setpoints_sent: v.setpoints,
                    ..Default::default()
                }
            })
            .collect();
        let edges = self
            .recording
            .edges
            .iter()
            .map(|&(a, b)| EdgeView {
                a: a + 1,
                b: b + 1,
                age_s: age(self.seen[a].position_at_us)
                    .zip(age(self.seen[b].position_at_us))
                    .map(|(x, y)| x.max(y)),
            })
            .collect();
        // μ2 needs only the four positions, and all four under formation control.
        let positions: Option<Vec<crate::control::Vec3>> = vehicles
            .iter()
            .map(|v| {
                v.pos_ned_m
                    .filter(|_| v.under_control)
                    .map(|p| crate::control::Vec3::new(p[0], p[1], -p[2]))
            })
            .collect();
        let mu2_m = positions.and_then(|p| crate::report::metrics::mu2(&p));
        FleetView {
            bridge_s: self.t_s(),
            mission_s: self.mission_s(),
            vehicles,
            edges,
            alerts: Vec::new(),
            metrics: mu2_m.map(|m| FleetMetrics {
                t_s: self.t_s(),
                mu1_m: None,
                mu2_m: Some(m),
                formation_error_m: None,
            }),
            mission: None,
            replay: None,
            centre_ahead_ned_m: Vec::new(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        MavState, MavType, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA, SET_ATTITUDE_TARGET_DATA,
    };

    fn position(x: f32, vx: f32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
            x,
            y: -2.0,
            z: -100.0,
            vx,
            vy: vx,
            ..Default::default()
        })
    }

    fn heartbeat(custom_mode: u32) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_FIXED_WING,
            autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
            base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    fn log() -> Recording {
        let offboard = Flavour::Px4.custom_mode(Mode::External);
        let hold = Flavour::Px4.custom_mode(Mode::Hold);
        // A 30° bank, level: q = [cos 15°, sin 15°, 0, 0].
        let (c, s) = (15f32.to_radians().cos(), 15f32.to_radians().sin());
        let setpoint = MavMessage::SET_ATTITUDE_TARGET(SET_ATTITUDE_TARGET_DATA {
            target_system: 2,
            q: [c, s, 0.0, 0.0],
            thrust: 0.6,
            ..Default::default()
        });
        let frames = vec![
            (1_000_000, 2, heartbeat(offboard)),
            (1_000_000, 3, heartbeat(offboard)),
            (1_100_000, 2, position(10.0, 10.0)),
            (1_100_000, 3, position(20.0, 0.0)),
            (1_150_000, 255, setpoint),
            (2_000_000, 2, position(20.0, 10.0)),
            (2_500_000, 2, heartbeat(hold)),
            (5_000_000, 2, position(50.0, 10.0)),
        ];
        Recording::new(frames, &[3, 2], vec![(0, 1)]).unwrap()
    }

    #[test]
    fn the_log_at_an_instant_is_what_its_frames_said_by_then() {
        let mut p = Player::new(log(), None);
        assert_eq!(p.recording().sysids, [3, 2], "the scenario's order");
        assert!((p.recording().duration_s() - 4.0).abs() < 1e-12);
        p.seek(0.2);
        let v = p.view();
        assert_eq!(v.vehicles[1].pos_ned_m, Some([10.0, -2.0, -100.0]));
        assert_eq!(v.vehicles[1].phase, "Engaged");
        assert!(
            (v.vehicles[1].heading_deg.unwrap() - 45.0).abs() < 1e-9,
            "north-east"
        );
        assert!((v.vehicles[1].bank_deg.unwrap() - 30.0).abs() < 1e-4);
        assert_eq!(v.vehicles[1].thrust, Some(0.6f32 as f64));
        assert_eq!(p.at_last_setpoint_ned_m(), [None, Some([10.0, -2.0, -100.0])]);
        assert!(v.vehicles[0].heading_deg.is_none(), "too slow for a course");
        assert_eq!(v.edges[0].age_s.map(|a| (a * 1e3).round()), Some(100.0));
        p.seek(1.7);
        let v = p.view();
        assert_eq!(v.vehicles[1].phase, "Closed", "handed back to hold");
        assert!(v.vehicles[0].link_lost, "vehicle 3 silent for 1.6 s");
        assert!(!v.vehicles[1].link_lost);
        // Back in time: as it was, not as it ended.
        p.seek(0.5);
        let back = p.view();
        assert_eq!(back.vehicles[1].phase, "Engaged");
        assert_eq!(back.vehicles[1].pos_ned_m, Some([10.0, -2.0, -100.0]));
        p.seek(1e9);
        assert!(p.at_end());
        assert_eq!(p.view().vehicles[1].pos_ned_m, Some([50.0, -2.0, -100.0]));
        p.seek(f64::NAN);
        assert_eq!(p.t_s(), 0.0);
    }

    /// Vehicles whose origins differ are replayed where the bridge placed them: in the
    /// frame of the first origin in the log.
    #[test]
    fn each_vehicle_is_replayed_in_the_mission_frame_of_its_origin() {
        use crate::link::origin::GeoPoint;
        let first = GeoPoint {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        };
        let second = first.offset_by(&skein_sitl::aircraft::Vec3::new(-300.0, 200.0, 5.0));
        let frames = vec![
            (1_000_000, 2, MavMessage::GPS_GLOBAL_ORIGIN(first.to_message())),
            (1_000_000, 3, MavMessage::GPS_GLOBAL_ORIGIN(second.to_message())),
            (1_100_000, 2, position(10.0, 10.0)),
            (1_100_000, 3, position(10.0, 10.0)),
        ];
        let mut p = Player::new(Recording::new(frames, &[2, 3], Vec::new()).unwrap(), None);
        p.seek(1.0);
        let v = p.view();
        let [a, b] = [0, 1].map(|k| v.vehicles[k].pos_ned_m.unwrap());
        assert_eq!(a, [10.0, -2.0, -100.0]);
        // 300 m south, 200 m east, on ground 5 m higher; the message's units are 1e-7° (1 cm).
        let want = [10.0 - 300.0, -2.0 + 200.0, -100.0 - 5.0];
        assert!((0..3).all(|k| (b[k] - want[k]).abs() < 0.02), "{b:?} vs {want:?}");
    }

    #[test]
    fn a_log_without_vehicles_is_refused() {
        let err = Recording::new(vec![(0, 1, heartbeat(0))], &[], Vec::new()).unwrap_err();
        assert!(err.contains("LOCAL_POSITION_NED"), "{err}");
    }
}
