//! Scenario files: one TOML format for `sim` (and later `sitl`, `fly`, `run`).
//!
//! [`load`] reads and validates a file. Every error names the file, the field (as a dotted
//! path, vehicles 1-based: `vehicle[2].mass_kg`) and the reason.

mod check;
pub mod describe;
mod envelope;
mod feasibility;
mod guard;
mod mission;
mod raw;
mod sitl;
mod validate;
pub mod work;

use std::path::Path;

use crate::mission::{Program, Side};
use crate::report::metrics::RunHeader;
use skein_protocol::mode::Flavour;
use skein_sitl::aircraft::airframe_plant::AirframeModel;
use skein_sitl::aircraft::{Airframe, FaultPlacement, PointMassState};
use skein_sitl::mapping::AirframeLimits;
use skein_sitl::net::impair::Impairment;
use skein_sitl::profile::VectorProfile;
use std::net::SocketAddr;
use thiserror::Error;

use crate::control::{BacksteppingVariant, CommonConfig, ForceBounds, Gains, Graph, Plan, Trajectory, Vec3};
use crate::mission::{Event, Expect};
use skein_protocol::connection::Connection;

/// A scenario problem: which file, which field, and why.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{file}: {}{reason}", if field.is_empty() { String::new() } else { format!("{field}: ") })]
pub struct ScenarioError {
    pub file: String,
    /// Dotted path of the offending field; empty for whole-file problems.
    pub field: String,
    pub reason: String,
}

pub use crate::control::factory::LawConfig;

/// Controller settings shared by the formation.
#[derive(Debug, Clone, PartialEq)]
pub struct ControllerConfig {
    pub law: LawConfig,
    pub common: CommonConfig,
    /// Off means c_ij = 0 for every pair (Remark 3).
    pub information_exchange: bool,
}

impl ControllerConfig {
    pub fn kind_name(&self) -> &'static str {
        match self.law {
            LawConfig::Backstepping {
                variant: BacksteppingVariant::Compensated,
                ..
            } => "backstepping (20), compensated",
            LawConfig::Backstepping {
                variant: BacksteppingVariant::Literal,
                ..
            } => "backstepping (20), literal",
            LawConfig::FaultTolerant { .. } => "fault-tolerant (26)",
        }
    }
}

/// The true plant's settings.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfig {
    pub airframe: Airframe,
    /// The airframe plant the SITL flies instead of the paper's (`plant.model =
    /// "airframe"`); `None`: the paper's point mass, the controller's own model.
    pub airframe_model: Option<AirframeModel>,
    pub placement: FaultPlacement,
    /// Profile sampling rate; `None` evaluates exactly at every plant step.
    pub profile_rate_hz: Option<f64>,
    pub pos_sigma_m: f64,
    pub vel_sigma_mps: f64,
    pub effectiveness: VectorProfile,
    pub disturbance_n: VectorProfile,
    pub gust_neu_mps: VectorProfile,
}

/// `[guard]`: the flight envelope a scenario is held to before flight (each `None` is
/// off), and what a failed rehearsal does.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GuardConfig {
    /// Lowest altitude above home, m (default 20).
    pub altitude_floor_m: Option<f64>,
    /// Slowest speed as a multiple of the 1 g stall speed (default 1.1).
    pub stall_margin: Option<f64>,
    /// Closest two vehicles may pass, m (default 5).
    pub min_separation_m: Option<f64>,
    /// Fastest descent, m/s (default 25).
    pub max_sink_mps: Option<f64>,
    /// The geofence's margin around the mission, m (default 500).
    pub fence_margin_m: Option<f64>,
    /// Formation error bound, m, and how long it may be exceeded, s (default 250 m, 10 s).
    pub divergence: Option<(f64, f64)>,
    /// A failed rehearsal refuses the flight (default) or only warns.
    pub refuse: bool,
    /// The mode a breach hands the vehicle to: hold (default) or RTL.
    pub release_mode: skein_protocol::mode::Mode,
}

impl Default for GuardConfig {
    fn default() -> Self {
        Self {
            altitude_floor_m: Some(20.0),
            stall_margin: Some(1.1),
            min_separation_m: Some(5.0),
            max_sink_mps: Some(25.0),
            fence_margin_m: Some(500.0),
            divergence: Some((250.0, 10.0)),
            refuse: true,
            release_mode: skein_protocol::mode::Mode::Hold,
        }
    }
}

/// One vehicle's starting point and the truths only the plant knows.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    pub mass_kg: f64,
    pub mass_estimate_kg: f64,
    pub initial: PointMassState,
    pub d_hat0_n: f64,
    pub system_id: u8,
    /// The bridge's connection to it.
    pub connection: Connection,
    /// The SITL's side of that link (`skein sitl` and `skein run`); `None` for serial.
    pub sitl_link: Option<Connection>,
    /// Where its own bridge hears neighbours in `skein fly --only`.
    pub peer: SocketAddr,
    pub flavour: Flavour,
    pub impairment: Impairment,
    /// Its own signing key (`key_file`), instead of `[security]`'s; the bridge keeps that
    /// link's signing timestamps beside the file.
    pub key_file: Option<std::path::PathBuf>,
    pub key: Option<skein_protocol::signing::SecretKey>,
    /// Its home (its local frame's origin) in the mission frame, NEU m.
    pub home_m: Vec3,
}

/// `[sitl]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct SitlConfig {
    pub gcs: Option<SocketAddr>,
    pub telemetry_rate_hz: f64,
    pub inner_loop_tau_s: f64,
    pub loiter_radius_m: f64,
    pub offboard_loss_s: f64,
    pub guided_timeout_s: f64,
    pub start_offboard_ready: bool,
    /// The SITL's vehicles sign and require signing (PX4's rules), with the scenario's key.
    pub signing: bool,
    /// With `signing`, whether they start with the key or await SETUP_SIGNING.
    pub signing_provisioned: bool,
}

/// MAVLink 2 signing (`[security]`).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SecurityConfig {
    /// Where the key came from; the bridge keeps its signing timestamps beside it.
    pub key_file: Option<std::path::PathBuf>,
    /// The key (never printed: its Debug is redacted).
    pub key: Option<skein_protocol::signing::SecretKey>,
}

/// A validated scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// Where it was read from (for messages).
    pub source: String,
    pub duration_s: f64,
    pub seed: u64,
    pub plant_rate_hz: f64,
    pub control_rate_hz: f64,
    pub trace_rate_hz: f64,
    pub divergence_bound_m: f64,
    /// The `[trajectory]` and `[formation]` as written; [`Self::plan`] is what flies.
    pub trajectory: Trajectory,
    pub offsets_m: Vec<Vec3>,
    /// The centre path and formation shape over the mission, with its events' changes.
    pub plan: Plan,
    pub graph: Graph,
    pub controller: ControllerConfig,
    pub plant: PlantConfig,
    pub vehicles: Vec<VehicleConfig>,
    pub sitl: SitlConfig,
    pub bridge: BridgeConfig,
    pub guard: GuardConfig,
    pub security: SecurityConfig,
    /// `[safety]`; `None`: no filter, and no separation record.
    pub safety: Option<SafetySection>,
    /// Attitude and lift limits of the setpoint mapping (thrust from the force bound).
    pub attitude_limits: AirframeLimits,
    /// Online trim estimation of the mapping (`[limits.trim]`); `None`: off.
    pub trim: Option<crate::trim::TrimConfig>,
    /// `[[event]]`, in file order, times resolved.
    pub events: Vec<Event>,
    /// `[[expect]]`.
    pub expects: Vec<Expect>,
    /// What the feasibility analysis found the vehicles cannot fly (empty: feasible).
    pub infeasible: Vec<String>,
}

/// `[safety]`, validated.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafetySection {
    pub config: crate::control::safety::SafetyConfig,
    /// Off: the filter is not applied, but separation and closest approaches are still
    /// recorded, so that a run with it and one without compare.
    pub enabled: bool,
}

impl SafetySection {
    /// The filter's settings when it acts.
    pub fn active(&self) -> Option<crate::control::safety::SafetyConfig> {
        self.enabled.then_some(self.config)
    }
}

/// `[bridge]`, validated.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    pub system_id: u8,
    pub component_id: u8,
    pub own_stale_s: f64,
    pub neighbour_max_age_s: f64,
    pub extrapolate_neighbours: bool,
    pub heartbeat_timeout_s: f64,
    pub prestream_s: f64,
    pub retry_initial_s: f64,
    pub retry_max_s: f64,
    pub max_engage_attempts: u32,
    pub shutdown_timeout_s: f64,
    /// Bridge time by which a commanded vehicle must have engaged, s.
    pub discovery_timeout_s: f64,
    pub reengage: bool,
    pub quiet_streams: bool,
    /// `None`: off.
    pub stall_guard_mps: Option<f64>,
    pub epoch: Epoch,
    /// How local positions become mission-frame positions (`[bridge] frame`).
    pub frame: crate::link::Placement,
    /// The mission frame's origin (`[bridge] origin`); `None`: the first origin heard.
    pub origin: Option<crate::link::origin::GeoPoint>,
}

/// Where mission time (the centre trajectory's t) starts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Epoch {
    /// When the first vehicle confirms external control.
    Engage,
    /// The vehicles' boot, from their SYSTEM_TIME: the same for every bridge process.
    Boot,
    /// Unix seconds (UTC).
    UnixS(f64),
}

impl Scenario {
    /// Replaces the signing key with the one at `path` (`--key-file`), warning of a
    /// loose mode; or says why it cannot be used.
    pub fn use_key_file(&mut self, path: &Path) -> Result<(), String> {
        let loaded = crate::keyfile::load(path)?;
        if let Some(w) = loaded.warning {
            tracing::warn!("--key-file: {w}");
        }
        self.security.key_file = Some(path.to_path_buf());
        self.security.key = Some(loaded.key);
        self.check_link_keys().map_err(|(_, reason)| reason)
    }

    /// The key vehicle `k` signs with: its own, else `[security]`'s.
    pub fn vehicle_key(&self, k: usize) -> Option<&skein_protocol::signing::SecretKey> {
        self.vehicles[k].key.as_ref().or(self.security.key.as_ref())
    }

    /// The key of the vehicles on each of `links` (one key per link; `None`: unsigned).
    pub fn link_keys(&self, links: &[Connection]) -> Vec<Option<skein_protocol::signing::SecretKey>> {
        links
            .iter()
            .map(|l| {
                (0..self.vehicles.len())
                    .find(|&k| self.vehicles[k].connection == *l)
                    .and_then(|k| self.vehicle_key(k).cloned())
            })
            .collect()
    }

    /// Every key file in use, for the bridge's signing state files.
    pub fn key_files(&self) -> Vec<std::path::PathBuf> {
        let mut files: Vec<std::path::PathBuf> = self.security.key_file.iter().cloned().collect();
        for v in &self.vehicles {
            if let Some(f) = v.key_file.as_ref().filter(|f| !files.contains(f)) {
                files.push(f.clone());
            }
        }
        files
    }

    /// One link, one key: vehicles that share a connection must sign with the same key
    /// (the bridge signs and checks per link). The field and the reason otherwise.
    pub fn check_link_keys(&self) -> Result<(), (String, String)> {
        for (k, v) in self.vehicles.iter().enumerate() {
            if let Some(j) = (0..k).find(|&j| self.vehicles[j].connection == v.connection) {
                if self.vehicle_key(j) != self.vehicle_key(k) {
                    return Err((
                        format!("vehicle[{}].key_file", k + 1),
                        format!(
                            "vehicle[{}] shares its link {} with another key: one link signs with one key",
                            j + 1,
                            v.connection
                        ),
                    ));
                }
            }
        }
        Ok(())
    }

    /// Plant steps per control step (an integer by validation).
    pub fn plant_steps_per_control(&self) -> usize {
        (self.plant_rate_hz / self.control_rate_hz).round() as usize
    }

    /// The header of a run of this scenario for `duration_s` with `seed`, for its metrics.
    pub fn run_header(&self, duration_s: f64, seed: u64) -> RunHeader {
        RunHeader {
            scenario: self.name.clone(),
            controller: self.controller.kind_name().to_string(),
            seed,
            duration_s,
            vehicles: self.vehicles.len(),
            plant_rate_hz: self.plant_rate_hz,
            control_rate_hz: self.control_rate_hz,
            force_bound_n: self.bounds().max_abs_n(),
            infeasible: self.infeasible.clone(),
        }
    }

    /// The mission's run-time steps that `side` carries out (all of them for `None`, as
    /// `skein sim` does), with each vehicle's configured link to restore after an
    /// impairment event.
    pub fn program_for(&self, side: Option<Side>) -> Program {
        let configured: Vec<Impairment> = self.vehicles.iter().map(|v| v.impairment.clone()).collect();
        Program::for_side(&self.events, &configured, side)
    }

    /// What the figures and the HTML report show of this scenario.
    pub fn report_header(&self) -> crate::report::header::ReportHeader {
        use crate::report::header::{Law, ReportHeader};
        ReportHeader {
            name: self.name.clone(),
            source: self.source.clone(),
            description: self.description.clone(),
            duration_s: self.duration_s,
            trace_rate_hz: self.trace_rate_hz,
            law: match self.controller.law {
                LawConfig::Backstepping { .. } => Law::Backstepping,
                LawConfig::FaultTolerant { .. } => Law::FaultTolerant,
            },
            information_exchange: self.controller.information_exchange,
            bounds: self.bounds(),
            graph: self.graph.clone(),
            configuration: describe::describe(self),
        }
    }

    /// The y0 bound actually in force on each component.
    pub fn bounds(&self) -> ForceBounds {
        self.controller.common.bounds
    }

    pub fn gains(&self) -> Gains {
        self.controller.common.gains
    }

    /// The airframe limits of the setpoint mapping, shared by the SITL and the bridge:
    /// `[limits]`' attitude limits, with full throttle giving the thrust bound.
    pub fn airframe_limits(&self) -> AirframeLimits {
        AirframeLimits {
            max_thrust_n: self.bounds().hi_n.x,
            ..self.attitude_limits
        }
    }

    /// The scenario's timed events as (mission time s, label), for markers on every time
    /// axis of the figures and the report. (Filled in by the mission timeline.)
    pub fn event_markers(&self) -> Vec<(f64, String)> {
        let mut out = Vec::new();
        for e in &self.events {
            out.push((e.at_s, e.label()));
            if let Some(end) = e.end_s {
                out.push((end, format!("{} ends", e.name)));
            }
        }
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        out
    }

    /// Whether vehicle `k` starts outside the formation, held by its autopilot until a
    /// `formation` event's `join`.
    pub fn joins_later(&self, k: usize) -> bool {
        self.events
            .iter()
            .any(|e| matches!(&e.action, crate::mission::Action::Join { vehicles } if vehicles.contains(&k)))
    }

    /// Controller settings for live flight (PAPER.md, "Sampled data"): thrust never below
    /// zero, since a fixed-wing has no reverse thrust and throttle stops at 0; and the
    /// stall guard of `[bridge]` unless the controller sets its own.
    pub fn live_common(&self) -> CommonConfig {
        let mut common = self.controller.common;
        common.bounds.lo_n.x = common.bounds.lo_n.x.max(0.0);
        if common.stall_guard_mps.is_none() {
            common.stall_guard_mps = self.bridge.stall_guard_mps;
        }
        common
    }
}

/// Reads and validates the scenario at `path`. A file may start from another with
/// `extends = "base.toml"` (relative to its own folder): its tables are merged over the
/// base's, key by key, except `[trajectory]` and `[graph]`, which replace the base's whole,
/// as do arrays (such as `[[vehicle]]` or `[[event]]`). Missions in `tests/missions/` extend the paper's configs this way.
pub fn load(path: &Path) -> Result<Scenario, ScenarioError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioError {
        file: file.clone(),
        field: String::new(),
        reason: format!("cannot read: {e}"),
    })?;
    if !text.contains("extends") {
        return parse(&text, &file);
    }
    let merged = load_table(path, 0)?;
    if merged.1 == 0 {
        return parse(&text, &file);
    }
    let flat = toml::to_string(&merged.0).map_err(|e| ScenarioError {
        file: file.clone(),
        field: String::new(),
        reason: format!("cannot merge with its base: {e}"),
    })?;
    parse_merged(&flat, &file)
}

/// How deep `extends` may nest.
const MAX_EXTENDS: usize = 8;

/// The file's table with its `extends` chain merged in, and how many bases it had.
pub fn load_table(path: &Path, depth: usize) -> Result<(toml::Table, usize), ScenarioError> {
    let file = path.display().to_string();
    let err = |field: &str, reason: String| ScenarioError {
        file: file.clone(),
        field: field.to_string(),
        reason,
    };
    let text = std::fs::read_to_string(path).map_err(|e| err("", format!("cannot read: {e}")))?;
    let mut table: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| err("", e.message().to_string()))?;
    let Some(base) = table.remove("extends") else {
        return Ok((table, 0));
    };
    let base = base
        .as_str()
        .ok_or_else(|| err("extends", "must be a path (a string)".into()))?;
    if depth >= MAX_EXTENDS {
        return Err(err(
            "extends",
            format!("more than {MAX_EXTENDS} levels of `extends` (a cycle?)"),
        ));
    }
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    let (mut merged, levels) = load_table(&base_path, depth + 1).map_err(|e| {
        err(
            "extends",
            format!(
                "{base}: {}{}",
                if e.field.is_empty() {
                    String::new()
                } else {
                    format!("{}: ", e.field)
                },
                e.reason
            ),
        )
    })?;
    merge(&mut merged, table);
    Ok((merged, levels + 1))
}

/// Tables a file gives whole: each is one choice of form (a trajectory kind, a graph as
/// weights, edges or a topology), so merging keys of two forms would make neither.
const REPLACED_WHOLE: [&str; 2] = ["trajectory", "graph"];

/// Merges `over` into `base`: tables key by key (except [`REPLACED_WHOLE`] at the top),
/// anything else replaced.
fn merge(base: &mut toml::Table, over: toml::Table) {
    merge_at(base, over, true);
}

fn merge_at(base: &mut toml::Table, over: toml::Table, top: bool) {
    for (k, v) in over {
        let whole = top && REPLACED_WHOLE.contains(&k.as_str());
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) if !whole => merge_at(b, o, false),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Validates scenario `text`; `file` names it in errors.
pub fn parse(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
    validate::parse(text, file)
}

/// [`parse`] for generated text (a merge of `extends`, an edited document): errors name the
/// field but no line, which would point nowhere in the user's file.
pub fn parse_merged(text: &str, file: &str) -> Result<Scenario, ScenarioError> {
    validate::parse_merged(text, file)
}
