//! What an operator sees of the fleet and may do to it, as data: a snapshot of the fleet
//! core (`Core::view`) and the commands it takes (`Core::operate`). Pure: the console
//! serves these, and nothing here knows of HTTP.

use serde::Serialize;

use crate::mission::live::LiveMission;

/// One snapshot of the fleet.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct FleetView {
    /// Bridge time, s.
    pub bridge_s: f64,
    /// Mission time, s, once the mission clock has an epoch.
    pub mission_s: Option<f64>,
    pub vehicles: Vec<VehicleView>,
    /// The graph's edges (1-based slots) and the age of the neighbour data on them.
    pub edges: Vec<EdgeView>,
    /// The alerts not dismissed (filled by the service from its alert board).
    pub alerts: Vec<Alert>,
    /// The fleet's metrics now, over the vehicles under formation control (filled by the
    /// service from its live mission).
    pub metrics: Option<FleetMetrics>,
    /// The mission's timeline and the live verdict of each expectation.
    pub mission: Option<MissionView>,
    /// Where a replay stands (`skein replay`); `None` live.
    pub replay: Option<ReplayView>,
    /// The formation's centre on its trajectory from now on (north-east-down, m), every
    /// [`CENTRE_AHEAD_STEP_S`] for [`CENTRE_AHEAD_S`] of mission time.
    pub centre_ahead_ned_m: Vec<[f64; 3]>,
}

/// How far ahead the map draws the centre trajectory, mission s.
pub const CENTRE_AHEAD_S: f64 = 30.0;
/// Its spacing, mission s.
pub const CENTRE_AHEAD_STEP_S: f64 = 2.0;

/// A replay's position in its log.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct ReplayView {
    /// Log time, s since its first frame.
    pub t_s: f64,
    pub duration_s: f64,
    pub playing: bool,
    /// Log seconds per second.
    pub speed: f64,
}

/// The paper's metrics at one instant (`mission::record::MissionSample`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct FleetMetrics {
    pub t_s: f64,
    /// μ1 (Section IV), m; `None` with no vehicle under formation control.
    pub mu1_m: Option<f64>,
    /// μ2 (Section IV), m; only with the paper's four vehicles under formation control.
    pub mu2_m: Option<f64>,
    pub formation_error_m: Option<f64>,
}

/// The mission as the console shows it.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct MissionView {
    pub duration_s: f64,
    pub events: Vec<TimelineEvent>,
    pub expectations: Vec<LiveExpectation>,
}

/// One mission event on the timeline (mission time, s).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct TimelineEvent {
    pub name: String,
    pub kind: &'static str,
    pub at_s: f64,
    pub end_s: Option<f64>,
}

/// One `[[expect]]` as it stands: `pending`, `pass` or `fail`, and what was measured.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LiveExpectation {
    pub text: String,
    pub state: &'static str,
    #[serde(skip_serializing_if = "String::is_empty")]
    pub detail: String,
}

/// One vehicle's row and marker.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct VehicleView {
    /// 1-based.
    pub slot: usize,
    pub sysid: u8,
    pub flavour: String,
    /// The session's phase (`Engaged`, `Released`, …).
    pub phase: String,
    /// The mode its last HEARTBEAT reported.
    pub mode: Option<String>,
    pub armed: bool,
    pub commanded: bool,
    /// Skein flies it, or is on its way to: what a hold or RTL acts on.
    pub under_control: bool,
    pub link_lost: bool,
    pub own_stale: bool,
    /// Age of its latest own-state sample, s.
    pub sample_age_s: Option<f64>,
    pub rtt_ms: Option<f64>,
    /// Own-state samples a second, and the fraction of the autopilot's frames lost (from
    /// their sequence numbers), over the last second.
    pub telemetry_hz: Option<f64>,
    pub loss: Option<f64>,
    /// From its VFR_HUD, m/s.
    pub airspeed_mps: Option<f64>,
    /// Its last STATUSTEXT.
    pub status_text: Option<String>,
    /// Its position and its slot (reference plus offset), north-east-down, m.
    pub pos_ned_m: Option<[f64; 3]>,
    pub slot_ned_m: Option<[f64; 3]>,
    /// Its course over the ground, degrees clockwise from north.
    pub heading_deg: Option<f64>,
    pub e1_m: Option<f64>,
    pub e2_mps: Option<f64>,
    pub saturated: bool,
    /// Its safety filter changed F at its last step (`[safety]`).
    pub avoiding: bool,
    /// The distance to the nearest other vehicle heard, m, while its filter acts.
    pub nearest_m: Option<f64>,
    pub thrust: Option<f64>,
    pub bank_deg: Option<f64>,
    pub mass_estimate_kg: Option<f64>,
    pub samples: u64,
    pub setpoints_sent: u64,
    /// Why Skein's command ended, when the envelope guard ended it.
    pub tripped: Option<String>,
    /// The operator's last command on it, and where it stands.
    pub command: Option<CommandView>,
}

/// An operator's command and its outcome: `pending`, `acknowledged` (the autopilot's
/// COMMAND_ACK, or the mode in its HEARTBEAT), `done` (engaged), `failed: …`, or
/// `superseded` (something else changed the vehicle since).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct CommandView {
    pub action: &'static str,
    /// When it was given, bridge time, s.
    pub t_s: f64,
    pub state: &'static str,
}

/// A graph edge, and how old the neighbour's data is (the older of the two ends), s.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct EdgeView {
    pub a: usize,
    pub b: usize,
    pub age_s: Option<f64>,
}

/// What an operator may ask of one vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OperatorAction {
    /// Hand it back to its autopilot's hold (PX4 AUTO.LOITER, ArduPlane LOITER) and out
    /// of the formation: a release and a hold are one command, since releasing means
    /// handing over to the hold.
    Hold,
    /// Hand it back in RTL.
    Rtl,
    /// Take it (back) under formation control: the whole handshake, PX4's pre-stream
    /// first.
    Engage,
}

impl OperatorAction {
    pub fn name(self) -> &'static str {
        match self {
            Self::Hold => "hold",
            Self::Rtl => "rtl",
            Self::Engage => "engage",
        }
    }

    /// The action a URL names (`hold`, `release`, `loiter`, `rtl`, `engage`).
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "hold" | "release" | "loiter" => Some(Self::Hold),
            "rtl" => Some(Self::Rtl),
            "engage" => Some(Self::Engage),
            _ => None,
        }
    }
}

/// Why a command was not carried out: the field it concerns, and the reason.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct Refusal {
    pub field: &'static str,
    pub reason: String,
}

/// One alert.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Alert {
    pub id: u64,
    /// When it started, bridge time, s.
    pub t_s: f64,
    /// 1-based; `None` for the fleet.
    pub slot: Option<usize>,
    /// `link_lost`, `offboard_lost`, `pilot_override`, `failsafe`, `neighbour_stale`,
    /// `infeasible`, `saturated`, `engage_failed`, `rebooted`.
    pub kind: &'static str,
    pub text: String,
    /// Still the case (it ends when its cause does; a released vehicle's stays).
    pub active: bool,
    pub dismissed: bool,
}

/// The metrics of the live mission's latest sample (NaN, undefined, becomes `None`).
pub fn fleet_metrics(live: &LiveMission) -> Option<FleetMetrics> {
    let s = live.latest()?;
    let finite = |x: f64| x.is_finite().then_some(x);
    Some(FleetMetrics {
        t_s: s.t_s,
        mu1_m: finite(s.mu1_m),
        mu2_m: s.mu2_m.and_then(finite),
        formation_error_m: finite(s.formation_error_m),
    })
}

/// The centre trajectory ahead of mission time `t_s`, north-east-down.
pub fn centre_ahead(live: &LiveMission, t_s: f64) -> Vec<[f64; 3]> {
    let steps = (CENTRE_AHEAD_S / CENTRE_AHEAD_STEP_S) as usize;
    (0..=steps)
        .map(|k| {
            let p = live
                .mission
                .plan
                .centre(t_s + k as f64 * CENTRE_AHEAD_STEP_S)
                .pos_neu_m;
            [p.x, p.y, -p.z]
        })
        .collect()
}

/// The mission's timeline and where each expectation stands at mission time `t_s`.
pub fn mission_view(live: &LiveMission, t_s: f64) -> MissionView {
    let m = &live.mission;
    let ended = t_s >= m.duration_s - 1e-9;
    MissionView {
        duration_s: m.duration_s,
        events: m
            .events
            .iter()
            .map(|e| TimelineEvent {
                name: e.name.clone(),
                kind: e.kind,
                at_s: e.at_s,
                end_s: e.end_s,
            })
            .collect(),
        expectations: live
            .standings(t_s, ended)
            .into_iter()
            .map(|(e, standing)| LiveExpectation {
                text: e.text,
                state: standing.name(),
                detail: e.detail,
            })
            .collect(),
    }
}
