//! The scenario file as written: serde structs that mirror the TOML, every table with
//! `deny_unknown_fields` so that a typo is an error, not a silent default.

use serde::Deserialize;
use skein_protocol::mode::Flavour;
use skein_sitl::aircraft::FaultPlacement;
use skein_sitl::net::impair::Impairment;

use crate::control::TrajectorySpec;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub scenario: RawMeta,
    pub trajectory: TrajectorySpec,
    pub formation: RawFormation,
    pub graph: RawGraph,
    pub controller: RawController,
    pub limits: RawLimits,
    #[serde(default)]
    pub plant: RawPlant,
    #[serde(rename = "vehicle")]
    pub vehicles: Vec<RawVehicle>,
    #[serde(default)]
    pub sitl: RawSitl,
    #[serde(default)]
    pub bridge: RawBridge,
    #[serde(default)]
    pub guard: RawGuard,
    #[serde(default)]
    pub security: RawSecurity,
    pub safety: Option<RawSafety>,
    #[serde(default, rename = "event")]
    pub events: Vec<RawEvent>,
    #[serde(default, rename = "expect")]
    pub expects: Vec<RawExpect>,
}

/// `[[event]]`: one table for every kind; which fields a kind takes is checked in
/// `scenario::mission`, so a stray field is named there.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawEvent {
    pub id: Option<String>,
    pub kind: String,
    /// Mission time of the start, s; or relative to an earlier event:
    pub at_s: Option<f64>,
    pub after: Option<String>,
    /// "start" (default) or "end" of the `after` event.
    pub from: Option<String>,
    pub delay_s: Option<f64>,
    pub duration_s: Option<f64>,
    /// 1-based slots.
    pub vehicle: Option<usize>,
    pub vehicles: Option<Vec<usize>>,
    pub effectiveness: Option<RawProfile>,
    pub disturbance: Option<RawProfile>,
    pub gust: Option<RawProfile>,
    pub loss: Option<f64>,
    pub latency_ms: Option<f64>,
    pub jitter_ms: Option<f64>,
    pub mode: Option<String>,
    pub trajectory: Option<TrajectorySpec>,
    pub offsets_m: Option<Vec<[f64; 3]>>,
    /// New slot (1-based, into `offsets_m` or the current shape) of each vehicle.
    pub assign: Option<Vec<usize>>,
    pub transition_s: Option<f64>,
    pub leave: Option<Vec<usize>>,
    pub join: Option<Vec<usize>>,
    pub k1: Option<f64>,
    pub k2: Option<f64>,
    pub k3: Option<f64>,
    pub lambda: Option<f64>,
}

/// `[[expect]]`: exactly one of `metric`, `mode`, `setpoints` or `feasible` says which.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawExpect {
    pub metric: Option<String>,
    pub below: Option<f64>,
    pub above: Option<f64>,
    pub after_s: Option<f64>,
    pub during_s: Option<[f64; 2]>,
    pub vehicle: Option<usize>,
    pub mode: Option<String>,
    /// The event a mode expectation is timed from, and which edge of it.
    pub of: Option<String>,
    pub from: Option<String>,
    pub within_s: Option<f64>,
    #[serde(default)]
    pub never: bool,
    /// "valid": no NaN or out-of-limit setpoint.
    pub setpoints: Option<String>,
    pub feasible: Option<bool>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMeta {
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub duration_s: f64,
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_rate")]
    pub plant_rate_hz: f64,
    #[serde(default = "default_rate")]
    pub control_rate_hz: f64,
    #[serde(default = "default_trace_rate")]
    pub trace_rate_hz: f64,
    #[serde(default = "default_divergence")]
    pub divergence_bound_m: f64,
}

fn default_rate() -> f64 {
    1000.0
}
fn default_trace_rate() -> f64 {
    100.0
}
fn default_divergence() -> f64 {
    1000.0
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFormation {
    /// p_i^F, NEU metres, one per vehicle in order.
    pub offsets_m: Vec<[f64; 3]>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGraph {
    /// Full symmetric matrix C.
    pub weights: Option<Vec<Vec<f64>>>,
    /// Undirected edges [i, j, c_ij], 1-based.
    pub edges: Option<Vec<(usize, usize, f64)>>,
    /// "ring", "complete" or "none", with `weight`.
    pub topology: Option<String>,
    pub weight: Option<f64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawKind {
    Backstepping,
    FaultTolerant,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawVariant {
    #[default]
    Compensated,
    Literal,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawSign {
    Sgn,
    #[default]
    Tanh,
    Sat,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawController {
    pub kind: RawKind,
    #[serde(default)]
    pub variant: RawVariant,
    pub k1: f64,
    #[serde(default)]
    pub k2: Option<f64>,
    pub k3: f64,
    pub lambda: f64,
    /// Controller (20): k2 and k3 per wind axis [thrust, lateral, vertical], in place of
    /// the scalars on those axes (issue #15).
    #[serde(default)]
    pub k2_axes: Option<[f64; 3]>,
    #[serde(default)]
    pub k3_axes: Option<[f64; 3]>,
    #[serde(default = "default_true")]
    pub information_exchange: bool,
    /// ξ_i(0) for controller (20).
    #[serde(default)]
    pub xi0_n: Option<[f64; 3]>,
    #[serde(default)]
    pub stall_guard_mps: Option<f64>,
    #[serde(default)]
    pub adaptation: RawAdaptation,
    #[serde(default)]
    pub fault_tolerant: Option<RawFaultTolerant>,
}

fn default_true() -> bool {
    true
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAdaptation {
    #[serde(default = "default_mass_bounds")]
    pub mass_bounds_kg: [f64; 2],
    #[serde(default = "default_true")]
    pub mass_projection: bool,
    #[serde(default = "default_true")]
    pub freeze_while_saturated: bool,
    #[serde(default)]
    pub hold_while_xi_decays: bool,
    #[serde(default)]
    pub see_delivered_force: bool,
    #[serde(default)]
    pub leakage_sigma: f64,
    #[serde(default)]
    pub dead_zone_mps: f64,
}

fn default_mass_bounds() -> [f64; 2] {
    [0.5, 5.0]
}

impl Default for RawAdaptation {
    fn default() -> Self {
        Self {
            mass_bounds_kg: default_mass_bounds(),
            mass_projection: true,
            freeze_while_saturated: true,
            hold_while_xi_decays: false,
            see_delivered_force: false,
            leakage_sigma: 0.0,
            dead_zone_mps: 0.0,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFaultTolerant {
    #[serde(default = "default_gamma")]
    pub gamma: [f64; 3],
    #[serde(default = "default_kappa")]
    pub kappa: f64,
    #[serde(default)]
    pub sign: RawSign,
    #[serde(default = "default_width")]
    pub sign_width_mps: f64,
    #[serde(default = "default_theta0")]
    pub theta0_n: [f64; 3],
}

fn default_gamma() -> [f64; 3] {
    [0.1; 3]
}
fn default_kappa() -> f64 {
    0.1
}
fn default_width() -> f64 {
    0.05
}
fn default_theta0() -> [f64; 3] {
    [1.0; 3]
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLimits {
    /// y0 of Eq. (9), N.
    pub force_bound_n: f64,
    /// Optional [T_min, T_max] for the thrust component; default ±y0 (the paper's).
    #[serde(default)]
    pub thrust_range_n: Option<[f64; 2]>,
    /// Attitude limits of the setpoint mapping (SITL and bridge); defaults are the paper's
    /// abstract airframe: 90° of bank about the flight path, ±85° of pitch.
    #[serde(default)]
    pub max_bank_deg: Option<f64>,
    #[serde(default)]
    pub max_pitch_deg: Option<f64>,
    /// |C_L| limit (stall) and lift-curve slope of the mapping; defaults 1.4 and 5 /rad.
    #[serde(default)]
    pub cl_max: Option<f64>,
    #[serde(default)]
    pub cl_alpha_per_rad: Option<f64>,
    /// The mapping's calibration (issue #15): C_L at zero angle of attack (default 0) and
    /// a measured thrust table (default thrust = throttle · T_max).
    #[serde(default)]
    pub cl0: Option<f64>,
    #[serde(default)]
    pub thrust_curve: Option<RawThrustCurve>,
    /// The least lift the mapping commands, N (default: none; the paper's point mass
    /// pushes over freely). A real wing's mapping should set one.
    #[serde(default)]
    pub min_lift_n: Option<f64>,
    /// Online trim estimation (issue #15): learn C_L0 and the thrust gain in flight.
    /// Absent: off, the mapping flies its calibration as written.
    #[serde(default)]
    pub trim: Option<RawTrim>,
    /// Reject a `[trajectory]` the envelope cannot fly (thrust, lift, C_L, bank, pitch along
    /// every slot's path; default true). `false` flies it anyway, e.g. to study saturation.
    #[serde(default = "default_true")]
    pub check_trajectory: bool,
}

/// `[limits.trim]`: every field optional, defaults in `crate::trim::TrimConfig`.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTrim {
    #[serde(default)]
    pub lift_tau_s: Option<f64>,
    #[serde(default)]
    pub thrust_tau_s: Option<f64>,
    #[serde(default)]
    pub filter_tau_s: Option<f64>,
    #[serde(default)]
    pub max_cl0_correction: Option<f64>,
    #[serde(default)]
    pub thrust_gain: Option<[f64; 2]>,
    #[serde(default)]
    pub engine_tau_s: Option<f64>,
}

/// Thrust by throttle and airspeed: `thrust_n[j][i]` at `throttle[i]` and
/// `airspeed_mps[j]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawThrustCurve {
    pub throttle: Vec<f64>,
    pub airspeed_mps: Vec<f64>,
    pub thrust_n: Vec<Vec<f64>>,
}

/// `[guard]`: the envelope the headless rehearsal holds a scenario to before flight.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGuard {
    #[serde(default)]
    pub altitude_floor_m: Option<RawBound>,
    #[serde(default)]
    pub stall_margin: Option<RawBound>,
    #[serde(default)]
    pub min_separation_m: Option<RawBound>,
    #[serde(default)]
    pub max_sink_mps: Option<RawBound>,
    /// The geofence: the box around the mission (every slot's path and start) grown by
    /// this much, m.
    #[serde(default)]
    pub fence_margin_m: Option<RawBound>,
    /// The divergence rule: a vehicle's formation error above `divergence_m` for
    /// `divergence_s` in a row.
    #[serde(default)]
    pub divergence_m: Option<RawBound>,
    #[serde(default)]
    pub divergence_s: Option<f64>,
    /// "refuse" (default): a failed rehearsal stops `check`, `fly` and `run` (unless
    /// `--force`); "warn": it is printed and the flight goes on, for missions that fly a
    /// failure on purpose.
    #[serde(default)]
    pub rehearsal: Option<String>,
    /// What a breach does to the vehicle: "hold" (default, the autopilot's loiter where
    /// it is) or "rtl" (its return to launch).
    #[serde(default)]
    pub action: Option<String>,
}

/// A bound, or `false` for none.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(untagged)]
pub enum RawBound {
    Value(f64),
    Off(bool),
}

/// A profile is a preset name or three expressions.
#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum RawProfile {
    Preset(String),
    Expressions([String; 3]),
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    /// What the SITL flies: "paper" (the controller's own point mass, the default) or
    /// "airframe" (a lift curve, thrust table, engine lag and attitude loop of its own).
    #[serde(default)]
    pub model: RawPlantModel,
    #[serde(default)]
    pub fault_placement: FaultPlacement,
    /// Profiles are evaluated at this rate and interpolated (exactly across jumps); at or
    /// above the plant rate they are evaluated exactly at every plant step.
    #[serde(default = "default_profile_rate")]
    pub profile_rate_hz: f64,
    pub effectiveness: Option<RawProfile>,
    pub disturbance: Option<RawProfile>,
    pub gust: Option<RawProfile>,
    #[serde(default)]
    pub airframe: RawAirframe,
    #[serde(default)]
    pub noise: RawNoise,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RawPlantModel {
    #[default]
    Paper,
    Airframe,
}

fn default_profile_rate() -> f64 {
    100.0
}

impl Default for RawPlant {
    fn default() -> Self {
        Self {
            model: RawPlantModel::Paper,
            fault_placement: FaultPlacement::Paper,
            profile_rate_hz: default_profile_rate(),
            effectiveness: None,
            disturbance: None,
            gust: None,
            airframe: RawAirframe::default(),
            noise: RawNoise::default(),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAirframe {
    #[serde(default = "paper_rho")]
    pub rho_kgpm3: f64,
    #[serde(default = "paper_s")]
    pub wing_area_m2: f64,
    #[serde(default = "paper_cd0")]
    pub cd0: f64,
    #[serde(default = "paper_kd")]
    pub k_d: f64,
    #[serde(default = "paper_kn")]
    pub k_n: f64,
    /// The airframe plant's truths (`plant.model = "airframe"` only): its lift curve,
    /// thrust table, engine lag and attitude loop. What the mapping believes is `[limits]`.
    #[serde(default)]
    pub cl0: Option<f64>,
    #[serde(default)]
    pub cl_alpha_per_rad: Option<f64>,
    #[serde(default)]
    pub cl_max: Option<f64>,
    #[serde(default)]
    pub post_stall_cl_per_rad: Option<f64>,
    #[serde(default)]
    pub thrust_curve: Option<RawThrustCurve>,
    #[serde(default)]
    pub engine_tau_s: Option<f64>,
    #[serde(default)]
    pub engine_stages: Option<i64>,
    #[serde(default)]
    pub attitude_omega_rad_s: Option<f64>,
    #[serde(default)]
    pub attitude_zeta: Option<f64>,
    #[serde(default)]
    pub max_roll_rate_deg_s: Option<f64>,
    #[serde(default)]
    pub max_pitch_rate_deg_s: Option<f64>,
}

fn paper_rho() -> f64 {
    1.225
}
fn paper_s() -> f64 {
    1.37
}
fn paper_cd0() -> f64 {
    0.02
}
fn paper_kd() -> f64 {
    0.1
}
fn paper_kn() -> f64 {
    1.0
}

impl Default for RawAirframe {
    fn default() -> Self {
        Self {
            rho_kgpm3: paper_rho(),
            wing_area_m2: paper_s(),
            cd0: paper_cd0(),
            k_d: paper_kd(),
            k_n: paper_kn(),
            cl0: None,
            cl_alpha_per_rad: None,
            cl_max: None,
            post_stall_cl_per_rad: None,
            thrust_curve: None,
            engine_tau_s: None,
            engine_stages: None,
            attitude_omega_rad_s: None,
            attitude_zeta: None,
            max_roll_rate_deg_s: None,
            max_pitch_rate_deg_s: None,
        }
    }
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawNoise {
    #[serde(default)]
    pub pos_sigma_m: f64,
    #[serde(default)]
    pub vel_sigma_mps: f64,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawVehicle {
    /// True mass m_i (plant only).
    pub mass_kg: f64,
    /// m̂_i(0).
    pub mass_estimate_kg: f64,
    pub pos_m: [f64; 3],
    pub vel_mps: [f64; 3],
    /// D̂_i(0) for controller (26).
    #[serde(default)]
    pub d_hat0_n: Option<f64>,
    /// MAVLink system id; default: the slot number (1-based).
    #[serde(default)]
    pub sysid: Option<u8>,
    /// The bridge's connection to the vehicle; default `udpin:0.0.0.0:{14539 + sysid}`,
    /// where PX4 SITL instance sysid−1 sends its offboard link (14549 for sysids above 10,
    /// which PX4 instances above 9 all share).
    #[serde(default)]
    pub connection: Option<String>,
    /// The SITL's side of the link; default the mirror of `connection`.
    #[serde(default)]
    pub sitl_connection: Option<String>,
    /// Where this vehicle's own bridge listens for its neighbours' state in the distributed
    /// deployment (`skein fly --only`); default `127.0.0.1:{15000 + slot}`.
    #[serde(default)]
    pub peer: Option<String>,
    /// Autopilot flavour the SITL emulates: "px4" or "ardu_plane".
    #[serde(default)]
    pub autopilot: Flavour,
    /// Impairments of the vehicle's own link in the SITL (loss, latency_ms, jitter_ms,
    /// duplicate, reorder, cuts_s).
    #[serde(default)]
    pub link: Impairment,
    /// This vehicle's own MAVLink 2 signing key, relative to the scenario file; default
    /// `[security] key_file`'s.
    #[serde(default)]
    pub key_file: Option<String>,
    /// Where its home (its own local frame's origin) is in the mission frame, NEU m
    /// (the SITL boots it there); default [0, 0, 0], the mission frame's origin.
    #[serde(default)]
    pub home_m: Option<[f64; 3]>,
}

/// `[sitl]`: how `skein sitl` (and later `skein run`) emulates the vehicles.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSitl {
    /// Shared ground-station link, or "none".
    #[serde(default = "default_gcs")]
    pub gcs: String,
    #[serde(default = "default_telemetry_rate")]
    pub telemetry_rate_hz: f64,
    #[serde(default)]
    pub inner_loop_tau_s: f64,
    #[serde(default = "default_loiter_radius")]
    pub loiter_radius_m: f64,
    /// PX4 `COM_OF_LOSS_T`, s.
    #[serde(default = "default_offboard_loss")]
    pub offboard_loss_s: f64,
    /// ArduPlane guided timeout, s.
    #[serde(default = "default_guided_timeout")]
    pub guided_timeout_s: f64,
    /// Start in external control ("offboard_ready") instead of "hold".
    #[serde(default)]
    pub start_offboard_ready: bool,
    /// MAVLink 2 signing as PX4 does it, keyed with `[security]`'s key (as if provisioned
    /// before flight).
    #[serde(default)]
    pub signing: bool,
    /// With `signing`: the vehicles start with the key (default), or with none, awaiting
    /// SETUP_SIGNING (`skein keys setup`).
    #[serde(default = "default_true")]
    pub signing_provisioned: bool,
}

/// `[security]`: MAVLink 2 signing.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSecurity {
    /// The signing key file (64 hex digits or 32 bytes, mode 0600), relative to the
    /// scenario file. With it, the bridge signs every frame and admits only signed ones.
    pub key_file: Option<String>,
}

/// `[safety]`: the collision-avoidance filter (`control::safety`).
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSafety {
    /// D_s, m.
    pub min_separation_m: Option<f64>,
    /// γ of ḣ ≥ −γh³, s/m².
    pub gamma: Option<f64>,
    /// Vehicles farther than this are left out, m.
    pub range_m: Option<f64>,
    /// Data older than this is left out, s.
    pub max_age_s: Option<f64>,
    /// false: the filter does nothing, but separation is still recorded (to compare).
    pub enabled: Option<bool>,
}

fn default_gcs() -> String {
    "udpout:127.0.0.1:14550".into()
}
fn default_telemetry_rate() -> f64 {
    50.0
}
fn default_loiter_radius() -> f64 {
    200.0
}
fn default_offboard_loss() -> f64 {
    1.0
}
fn default_guided_timeout() -> f64 {
    3.0
}

impl Default for RawSitl {
    fn default() -> Self {
        Self {
            gcs: default_gcs(),
            telemetry_rate_hz: default_telemetry_rate(),
            inner_loop_tau_s: 0.0,
            loiter_radius_m: default_loiter_radius(),
            offboard_loss_s: default_offboard_loss(),
            guided_timeout_s: default_guided_timeout(),
            start_offboard_ready: false,
            signing: false,
            signing_provisioned: true,
        }
    }
}

/// `[bridge]`: how `skein fly` and `skein run` talk to the vehicles.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawBridge {
    /// The bridge's own MAVLink system and component ids.
    pub sysid: u8,
    pub compid: u8,
    /// Own telemetry older than this stops commanding the vehicle, s.
    pub own_stale_s: f64,
    /// A neighbour older than this drops out of r_i, s.
    pub neighbour_max_age_s: f64,
    pub extrapolate_neighbours: bool,
    /// Nothing from the autopilot (any message, as QGroundControl counts) for this long:
    /// the link is lost, s. The name keeps the setting everyone knows.
    pub heartbeat_timeout_s: f64,
    /// PX4 pre-stream before OFFBOARD is requested, s (must exceed 1 s).
    pub prestream_s: f64,
    pub retry_initial_s: f64,
    pub retry_max_s: f64,
    pub max_engage_attempts: u32,
    pub shutdown_timeout_s: f64,
    /// Bridge time by which every commanded vehicle must have engaged (one that joins
    /// later: been heard), or the run fails with the reason, s.
    pub discovery_timeout_s: f64,
    /// Take back vehicles that left external control without Skein asking.
    pub reengage: bool,
    /// Switch off the high-rate streams the bridge does not use (dedicated links only).
    pub quiet_streams: bool,
    /// Full thrust below this measured speed in live flight (PAPER.md); 0 turns it off.
    /// `controller.stall_guard_mps`, when given, wins.
    pub stall_guard_mps: f64,
    /// Mission time zero: "engage" (the first vehicle engaged), "boot" (the vehicles'
    /// boot, from SYSTEM_TIME), or Unix seconds.
    pub epoch: RawEpoch,
    /// How vehicles' local positions become mission-frame positions: "origins" (each by
    /// its GPS_GLOBAL_ORIGIN) or "shared_local" (every vehicle's local frame is the
    /// mission frame).
    pub frame: String,
    /// The mission frame's origin, [latitude °, longitude °, altitude m AMSL]; default the
    /// first origin heard.
    pub origin: Option<[f64; 3]>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(untagged)]
pub enum RawEpoch {
    Named(String),
    UnixS(f64),
}

impl Default for RawBridge {
    fn default() -> Self {
        Self {
            sysid: 250,
            compid: 191,
            own_stale_s: 0.5,
            neighbour_max_age_s: 0.5,
            extrapolate_neighbours: false,
            heartbeat_timeout_s: 3.5,
            prestream_s: 1.2,
            retry_initial_s: 0.5,
            retry_max_s: 4.0,
            max_engage_attempts: 8,
            shutdown_timeout_s: 3.0,
            discovery_timeout_s: 30.0,
            reengage: false,
            quiet_streams: false,
            stall_guard_mps: 20.0,
            epoch: RawEpoch::Named("engage".into()),
            frame: "origins".into(),
            origin: None,
        }
    }
}
