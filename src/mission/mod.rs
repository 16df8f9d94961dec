//! Scripted missions: a timeline of events and the expectations that make a flight a test.
//!
//! The scenario file's `[[event]]` and `[[expect]]` entries are validated into these types
//! by `scenario` (with errors naming the field). Events act in mission time t (the centre
//! trajectory's time), identically in the headless simulator and the SITL:
//! - plant events (actuator fault, disturbance, gust) are compiled into the plant's own
//!   profiles at validation, so both evaluate the very same expressions;
//! - plan events (trajectory, formation) are compiled into the [`crate::control::Plan`];
//! - the rest are [`Action`]s, compiled once into a [`Program`] of per-vehicle [`Step`]s
//!   and carried out when their time comes: by `skein sim` (all of them), and in
//!   `skein run` by the SITL director (the [`Side::World`] steps: link, vehicle loss,
//!   pilot mode) and the bridge's core (the [`Side::Bridge`] steps: gains, leave, join).

pub mod autonomy;
pub mod director;
pub mod expect;
pub mod link;
pub mod live;
pub mod program;
pub mod record;

use skein_protocol::mode::Mode;
use skein_sitl::net::impair::Impairment;

use crate::control::Gains;

pub use expect::{evaluate, Bound, Expect, Expectation, MetricKind, Window};
pub use program::{Program, Side, Step};
pub use record::{MissionRecorder, MissionSample};

/// A validated event: when it starts, when it ends (if it lasts), and what it does.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// The `id` it was given, or `event[k]`.
    pub name: String,
    /// Its kind as written (`link_cut`, …).
    pub kind: &'static str,
    pub at_s: f64,
    pub end_s: Option<f64>,
    pub action: Action,
}

/// What happens when an event's time comes; plant and plan events have been compiled away.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Compiled into the plant's profiles or the plan: nothing left to do at run time.
    Compiled,
    /// Vehicle (0-based slot) hears nothing and is heard by nobody until the end.
    LinkCut { vehicle: usize },
    /// The vehicle's link gets this impairment until the end, then its configured one.
    LinkImpair { vehicle: usize, impairment: Impairment },
    /// The vehicle is lost for good: it stops flying, sending and listening.
    VehicleLoss { vehicle: usize },
    /// Its autopilot reboots in flight: silent for `gap_s`, then up afresh in its hold.
    Reboot { vehicle: usize, gap_s: f64 },
    /// The pilot switches the vehicle's mode.
    PilotMode { vehicle: usize, mode: Mode },
    /// The vehicles leave the formation: the bridge commands them to hold, and their
    /// neighbours stop counting them.
    Leave { vehicles: Vec<usize> },
    /// The vehicles, held by their autopilots since the start, join the formation: the
    /// bridge engages them (after PX4's pre-stream).
    Join { vehicles: Vec<usize> },
    /// New gains for these vehicles' controllers.
    Gains { vehicles: Vec<usize>, gains: Gains },
}

impl Event {
    /// A short label for figures and logs: `link_cut v3`, `formation`, …
    pub fn label(&self) -> String {
        let who = match &self.action {
            Action::LinkCut { vehicle }
            | Action::LinkImpair { vehicle, .. }
            | Action::VehicleLoss { vehicle }
            | Action::Reboot { vehicle, .. }
            | Action::PilotMode { vehicle, .. } => format!(" v{}", vehicle + 1),
            Action::Leave { vehicles } | Action::Join { vehicles } | Action::Gains { vehicles, .. } => {
                let v: Vec<String> = vehicles.iter().map(|k| format!("v{}", k + 1)).collect();
                format!(" {}", v.join(","))
            }
            Action::Compiled => String::new(),
        };
        format!("{}{who}", self.name)
    }
}

/// Parses a mode name as a mission writes it.
pub fn parse_mode(name: &str) -> Option<Mode> {
    Some(match name {
        "offboard" | "guided" | "external" => Mode::External,
        "hold" | "loiter" => Mode::Hold,
        "rtl" => Mode::Rtl,
        "auto" | "mission" => Mode::Auto,
        _ => return None,
    })
}

/// Mode names [`parse_mode`] knows.
pub const MODE_NAMES: &str = "offboard, guided, external, hold, loiter, rtl, auto";

/// The state of a vehicle as expectations see it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VehicleMode {
    /// Flying its autopilot's mode (External is under formation control).
    Flying(Mode),
    Lost,
}

impl VehicleMode {
    pub fn name(self) -> &'static str {
        match self {
            VehicleMode::Flying(Mode::External) => "external",
            VehicleMode::Flying(Mode::Hold) => "hold",
            VehicleMode::Flying(Mode::Rtl) => "rtl",
            VehicleMode::Flying(Mode::Auto) => "auto",
            VehicleMode::Lost => "lost",
        }
    }
}
