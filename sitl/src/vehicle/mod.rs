//! A sans-IO autopilot emulator for one vehicle, in PX4 or ArduPlane flavour.
//!
//! Shaped like quinn-proto: [`Vehicle::handle_message`] takes a decoded MAVLink message,
//! [`Vehicle::step`] advances simulated time, [`Vehicle::poll_transmit`] yields what to
//! send and [`Vehicle::poll_timeout`] says when it next needs attention. It never reads a
//! clock or touches a socket, so tests drive it with simulated time.
//!
//! What it emulates (see `sitl/README.md` for differences from the real autopilots):
//! - HEARTBEAT with the flavour's type, autopilot and custom-mode encoding, at 1 Hz;
//! - modes: external control (PX4 OFFBOARD / ArduPlane GUIDED), hold/loiter, RTL, AUTO;
//! - PX4 accepts OFFBOARD as soon as an attitude setpoint is recent (younger than
//!   `COM_OF_LOSS_T`), and drops to hold when they stop for `COM_OF_LOSS_T` (its
//!   commander's `OffboardChecks`: the same recency makes offboard available and its loss
//!   is the failsafe; no pre-stream is required, whatever the docs advise);
//! - ArduPlane accepts SET_ATTITUDE_TARGET only in GUIDED and returns to loiter after the
//!   guided timeout;
//! - SET_ATTITUDE_TARGET → F through the shared [`crate::mapping`] and an optional
//!   first-order inner loop;
//! - a COMMAND_ACK addressed to the sender for every COMMAND_LONG.

mod hold;
pub mod protocols;
mod signing;
mod telemetry;

use std::collections::VecDeque;
use std::time::Duration;

use mavlink::dialects::common::{
    MavCmd, MavMessage, MavResult, COMMAND_ACK_DATA, COMMAND_LONG_DATA, SET_ATTITUDE_TARGET_DATA,
};
use mavlink::MavHeader;

use crate::aircraft::airframe_plant::{air_path, setpoint_on_air_path, AirframeDynamics, AirframeModel};
use crate::aircraft::{Airframe, FaultPlacement, Plant, PlantInputs, PointMassState, SensorNoise, Vec3};
use crate::mapping::{setpoint_to_force, AirframeLimits, DecodedSetpoint, FlightPath};
use crate::profile::BoundProfile;
pub use hold::Loiter;
pub use signing::VehicleSigning;
use skein_protocol::command;
use skein_protocol::mode::{Flavour, Mode};
use skein_protocol::setpoint::{self, AttitudeSetpoint, Rejected};
pub use telemetry::{GeoOrigin, Stream, BOOT_UTC_USEC};

/// How one vehicle is set up.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleConfig {
    pub system_id: u8,
    pub component_id: u8,
    pub flavour: Flavour,
    pub mass_kg: f64,
    pub airframe: Airframe,
    pub limits: AirframeLimits,
    pub placement: FaultPlacement,
    pub initial: PointMassState,
    pub origin: GeoOrigin,
    /// Plant integration step.
    pub plant_dt: Duration,
    /// PX4 `COM_OF_LOSS_T`.
    pub offboard_loss: Duration,
    /// PX4 `COM_OBL_RC_ACT` and `NAV_RCL_ACT` (the SITL has no RC): what offboard loss
    /// leads to (`protocols::Param`).
    pub offboard_loss_action: u8,
    pub rc_loss_action: u8,
    /// ArduPlane's guided attitude timeout.
    pub guided_timeout: Duration,
    pub loiter_radius_m: f64,
    /// Inner attitude-loop time constant; zero applies the commanded force at once.
    pub inner_loop_tau: Duration,
    /// Position and attitude stream rate (GLOBAL_POSITION_INT, LOCAL_POSITION_NED, ATTITUDE).
    pub telemetry_rate_hz: f64,
    /// Start already in external control (offboard-ready), rather than in hold.
    pub start_external: bool,
    /// When the periodic streams first fire: autopilots that boot at different times
    /// stream out of phase with each other (a fleet's telemetry does not arrive in bursts).
    pub telemetry_phase: Duration,
    /// The airframe plant (issue #15): a lift curve, thrust table, engine lag and attitude
    /// loop between the setpoint and the force. `None`: the paper's plant, which makes
    /// the force the mapping meant at once.
    pub airframe_model: Option<AirframeModel>,
}

impl VehicleConfig {
    /// A PX4-flavoured vehicle with sysid `system_id` at `initial`: PX4's COM_OF_LOSS_T
    /// (1 s), 50 Hz telemetry, an ideal inner loop and a 200 m loiter radius.
    pub fn px4(system_id: u8, mass_kg: f64, initial: PointMassState) -> Self {
        Self {
            system_id,
            component_id: 1,
            flavour: Flavour::Px4,
            mass_kg,
            airframe: Airframe::PAPER,
            limits: AirframeLimits::PAPER,
            placement: FaultPlacement::Paper,
            initial,
            origin: GeoOrigin::default(),
            plant_dt: Duration::from_millis(1),
            offboard_loss: Duration::from_secs(1),
            offboard_loss_action: 5,
            rc_loss_action: 2,
            guided_timeout: Duration::from_secs(3),
            loiter_radius_m: 200.0,
            inner_loop_tau: Duration::ZERO,
            telemetry_rate_hz: 50.0,
            start_external: false,
            telemetry_phase: Duration::ZERO,
            airframe_model: None,
        }
    }
}

/// The slowest speed the vehicle's own guidance holds: 1.3 × the 1 g stall speed
/// V_s = √(2mg / (ρ S C_L,max)).
fn min_hold_speed_mps(cfg: &VehicleConfig) -> f64 {
    hold_speed_floor_mps(cfg.mass_kg, &cfg.airframe, &cfg.limits)
}

/// 1.3 × the 1 g stall speed V_s = √(2mg / (ρ S C_L,max)): the slowest a hold flies.
pub fn hold_speed_floor_mps(mass_kg: f64, airframe: &Airframe, limits: &AirframeLimits) -> f64 {
    1.3 * stall_speed_mps(mass_kg, airframe, limits)
}

/// The 1 g stall speed V_s = √(2mg / (ρ S C_L,max)), m/s.
pub fn stall_speed_mps(mass_kg: f64, airframe: &Airframe, limits: &AirframeLimits) -> f64 {
    (2.0 * mass_kg * crate::aircraft::GRAVITY_MPS2
        / (airframe.rho_kgpm3 * airframe.wing_area_m2 * limits.cl_max))
        .sqrt()
}

/// The wind-axes force the autopilot's own hold/loiter/RTL guidance applies from the true
/// `state`, through the same limits a setpoint meets. The headless simulator flies a
/// vehicle that has left external control with exactly this.
pub fn hold_force(
    loiter: &Loiter,
    state: &PointMassState,
    axes: &crate::aircraft::WindAxes,
    mass_kg: f64,
    airframe: &Airframe,
    limits: &AirframeLimits,
) -> Vec3 {
    let path = FlightPath::from_velocity(&state.vel_neu_mps, axes);
    let f = loiter.force(&state.pos_neu_m, &state.vel_neu_mps, axes, mass_kg, airframe);
    let (sp, _) = crate::mapping::force_to_setpoint(&f, &path, airframe, limits);
    setpoint_to_force(&sp, &path, airframe, limits)
}

/// Something the vehicle did that its driver may want to log or count.
#[derive(Debug, Clone, PartialEq)]
pub enum VehicleEvent {
    ModeChanged {
        from: Mode,
        to: Mode,
        reason: ModeChangeReason,
    },
    /// A message was ignored: wrong target, malformed, or not valid in this mode.
    Ignored { reason: &'static str },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ModeChangeReason {
    Commanded,
    /// PX4 offboard loss or ArduPlane guided timeout.
    SetpointTimeout,
    /// The pilot's mode switch on the RC transmitter (a scripted mission's override).
    Pilot,
    /// The autopilot rebooted and came up in its hold.
    Reboot,
}

/// One vehicle's time-varying plant inputs (the `i` of the expressions already bound).
#[derive(Debug, Clone)]
pub struct VehicleProfiles {
    /// The vehicle time (s since boot) that is the profiles' t = 0: a mission's events are
    /// written in mission time, which starts when the vehicles engage.
    pub epoch_s: f64,
    pub effectiveness: BoundProfile,
    pub disturbance_n: BoundProfile,
    pub gust_neu_mps: BoundProfile,
}

/// One message to send, with the header it goes out under.
#[derive(Debug, Clone, PartialEq)]
pub struct Transmit {
    pub header: MavHeader,
    pub message: MavMessage,
}

/// One emulated autopilot and its airframe.
#[derive(Debug, Clone)]
pub struct Vehicle {
    cfg: VehicleConfig,
    plant: Plant,
    /// Simulated time since the run began: the plant has been integrated up to here.
    now: Duration,
    /// When the current boot began (zero until a reboot): `time_boot_ms` counts from it.
    boot_at: Duration,
    /// Rebooting: silent and deaf until then, while the airframe flies on.
    rebooting_until: Option<Duration>,
    mode: Mode,
    armed: bool,
    /// When the last setpoint arrived.
    last_setpoint: Option<Duration>,
    setpoint: AttitudeSetpoint,
    /// `setpoint` decoded once per SET_ATTITUDE_TARGET for the plant steps that fly it.
    decoded: DecodedSetpoint,
    /// ArduPlane: the rudder a forced yaw commands (−1 full left … 1 full right), and when
    /// it was last forced; ArduPlane's own yaw controller has the rudder otherwise.
    forced_rudder: Option<(f64, Duration)>,
    loiter: Loiter,
    /// Home is the local frame's origin on the ground, as PX4's EKF origin; so
    /// LOCAL_POSITION_NED and GLOBAL_POSITION_INT.relative_alt agree.
    home_neu_m: Vec3,
    /// The force the inner loop is tracking, and the force applied.
    commanded_n: Vec3,
    applied_n: Vec3,
    /// The airframe plant's state, and the mapping its own autopilot flies a hold with
    /// (the airframe's true lift curve and thrust table).
    airframe: Option<(AirframeDynamics, AirframeLimits)>,
    /// The throttle being flown, 0–1.
    throttle: f64,
    environment: PlantInputs,
    /// Faults, disturbances and gusts over time, if the scenario sets any.
    profiles: Option<Box<VehicleProfiles>>,
    /// Sensor noise on reported position and velocity; the true state stays exact.
    noise: Option<SensorNoise>,
    /// What the telemetry reports now: the true state plus one noise draw per instant,
    /// so that every message of one instant agrees.
    reported: PointMassState,
    reported_at: Option<Duration>,
    streams: Vec<Stream>,
    outbox: VecDeque<MavMessage>,
    events: VecDeque<VehicleEvent>,
    sequence: u8,
    /// MAVLink 2 signing as PX4 does it; `None`: off (`sitl.signing = false`).
    signing: Option<VehicleSigning>,
}

/// How long ArduPlane flies a forced yaw as its rudder after the last one
/// (`Plane::calc_nav_yaw_coordinated`: `millis() - last_forced_rpy_ms.z < 3000`).
const FORCED_YAW_HOLD: Duration = Duration::from_secs(3);
/// The emulated side-force and drag coefficients of full rudder: a skid at the sideslip a
/// fin of a small UAV holds at full deflection (about 10°). Not identified from any
/// airframe: enough that full rudder fights a banked turn and bleeds speed, as the real
/// ArduPlane SITL's spirals showed.
const RUDDER_SIDE_FORCE_COEFF: f64 = 0.1;
const RUDDER_DRAG_COEFF: f64 = 0.05;

/// The wind-axes force of flying with `rudder` (−1 … 1) held against coordination: a side
/// force towards the rudder, and the drag of the skid.
fn rudder_force_n(rudder: f64, path: &FlightPath, airframe: &Airframe) -> Vec3 {
    if rudder == 0.0 {
        return Vec3::zeros();
    }
    let qbar_s = path.qbar_s(airframe);
    Vec3::new(
        -qbar_s * RUDDER_DRAG_COEFF * rudder * rudder,
        qbar_s * RUDDER_SIDE_FORCE_COEFF * rudder,
        0.0,
    )
}

impl Vehicle {
    pub fn new(cfg: VehicleConfig) -> Self {
        let plant = Plant::new(cfg.initial, cfg.mass_kg, cfg.airframe, cfg.placement);
        let speed = cfg.initial.vel_neu_mps.norm();
        let loiter = Loiter {
            centre_neu_m: cfg.initial.pos_neu_m,
            radius_m: cfg.loiter_radius_m,
            speed_mps: speed.max(min_hold_speed_mps(&cfg)),
            clockwise: true,
        };
        let setpoint = AttitudeSetpoint {
            roll_rad: 0.0,
            pitch_rad: 0.0,
            yaw_rad: 0.0,
            thrust: 0.0,
        };
        let mut streams = telemetry::default_streams(cfg.telemetry_rate_hz);
        for s in streams.iter_mut() {
            s.start_at(cfg.telemetry_phase);
        }
        Self {
            mode: if cfg.start_external {
                Mode::External
            } else {
                Mode::Hold
            },
            armed: true,
            last_setpoint: None,
            setpoint,
            decoded: DecodedSetpoint::new(&setpoint, &cfg.limits),
            forced_rudder: None,
            loiter,
            home_neu_m: Vec3::zeros(),
            commanded_n: Vec3::zeros(),
            applied_n: Vec3::zeros(),
            airframe: cfg
                .airframe_model
                .map(|m| (AirframeDynamics::new(m), m.true_limits(&cfg.limits))),
            throttle: 0.0,
            environment: PlantInputs::nominal(Vec3::zeros()),
            profiles: None,
            noise: None,
            reported: cfg.initial,
            reported_at: None,
            streams,
            outbox: VecDeque::new(),
            events: VecDeque::new(),
            sequence: 0,
            signing: None,
            now: Duration::ZERO,
            boot_at: Duration::ZERO,
            rebooting_until: None,
            plant,
            cfg,
        }
    }

    pub fn config(&self) -> &VehicleConfig {
        &self.cfg
    }

    pub fn mode(&self) -> Mode {
        self.mode
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// The true state (for metrics; telemetry may be noisier).
    pub fn state(&self) -> &PointMassState {
        &self.plant.state
    }

    /// The force applied to the airframe now, wind axes.
    pub fn applied_force_n(&self) -> Vec3 {
        self.applied_n
    }

    pub fn time(&self) -> Duration {
        self.now
    }

    /// Time since the current boot: what `time_boot_ms` reports.
    pub fn time_since_boot(&self) -> Duration {
        self.now - self.boot_at
    }

    /// The autopilot reboots in flight at `now` (a brown-out or a watchdog): it is silent
    /// and deaf for `gap`, its boot time, then comes up with its clock (`time_boot_ms`),
    /// its message sequence and its stream rates restarted, armed and in its hold, as
    /// ArduPilot's in-flight watchdog recovery does (PX4 would come up disarmed; a SITL
    /// that dropped the airframe would teach nothing). Its signing key and UTC survive.
    /// Meanwhile the airframe flies on in that hold.
    pub fn reboot(&mut self, now: Duration, gap: Duration) {
        self.step(now);
        self.set_mode(Mode::Hold, ModeChangeReason::Reboot);
        self.last_setpoint = None;
        self.outbox.clear();
        self.rebooting_until = Some(self.now + gap);
    }

    /// Whether the autopilot is rebooting (silent and deaf).
    pub fn rebooting(&self) -> bool {
        self.rebooting_until.is_some()
    }

    /// The end of a reboot: a new boot at `at`.
    fn boot(&mut self, at: Duration) {
        self.rebooting_until = None;
        self.boot_at = at;
        self.sequence = 0;
        self.streams = telemetry::default_streams(self.cfg.telemetry_rate_hz);
        for s in self.streams.iter_mut() {
            s.start_at(at + self.cfg.telemetry_phase);
        }
    }

    /// Drives the plant with time-varying faults, disturbances and gusts (Eq. 25), sampled
    /// at each plant step's midpoint.
    pub fn set_profiles(&mut self, profiles: VehicleProfiles) {
        self.profiles = Some(Box::new(profiles));
    }

    /// Moves the profiles' t = 0 to vehicle time `epoch_s` (see [`VehicleProfiles::epoch_s`]).
    pub fn set_profile_epoch(&mut self, epoch_s: f64) {
        if let Some(p) = self.profiles.as_mut() {
            p.epoch_s = epoch_s;
        }
    }

    /// The pilot flips the mode switch: the vehicle changes mode at once, whatever the
    /// offboard controller streams (both autopilots give the RC switch priority).
    pub fn pilot_switch(&mut self, now: Duration, to: Mode) {
        self.step(now);
        self.set_mode(to, ModeChangeReason::Pilot);
    }

    /// Adds seeded Gaussian noise to the reported position and velocity.
    pub fn set_noise(&mut self, noise: SensorNoise) {
        self.noise = Some(noise);
    }

    /// The state the telemetry reports at the current instant.
    fn refresh_reported(&mut self) {
        if self.reported_at != Some(self.now) {
            self.reported = match self.noise.as_mut() {
                Some(n) => n.measure(&self.plant.state),
                None => self.plant.state,
            };
            self.reported_at = Some(self.now);
        }
    }

    /// Sets the faults, disturbance and gust acting from now on (the force is ignored).
    pub fn set_environment(&mut self, effectiveness: Vec3, disturbance_n: Vec3, wind_neu_mps: Vec3) {
        self.environment = PlantInputs {
            force_wind_n: Vec3::zeros(),
            effectiveness,
            disturbance_n,
            wind_neu_mps,
        };
    }

    pub fn poll_event(&mut self) -> Option<VehicleEvent> {
        self.events.pop_front()
    }

    /// Handles one decoded message received at `now` from `header`'s sender.
    pub fn handle_message(&mut self, now: Duration, header: &MavHeader, message: &MavMessage) {
        self.step(now);
        if self.rebooting() {
            return; // deaf until it is up
        }
        let reply = match message {
            MavMessage::SET_ATTITUDE_TARGET(sp) => {
                self.handle_setpoint(now, sp);
                None
            }
            MavMessage::COMMAND_LONG(cmd) => {
                self.handle_command(now, header, cmd);
                None
            }
            MavMessage::COMMAND_INT(c) => {
                self.handle_command(now, header, &command::as_command_long(c));
                None
            }
            #[allow(deprecated)]
            MavMessage::PING(p) => protocols::pong(header, p),
            MavMessage::TIMESYNC(t) => protocols::timesync(now, header, t),
            MavMessage::PARAM_REQUEST_LIST(r)
                if self.addressed_to_me(r.target_system, r.target_component) =>
            {
                for k in 0..protocols::PARAMS.len() {
                    self.outbox.push_back(protocols::param_value(&self.cfg, k));
                }
                None
            }
            MavMessage::PARAM_REQUEST_READ(r)
                if self.addressed_to_me(r.target_system, r.target_component) =>
            {
                protocols::read(&self.cfg, r)
            }
            MavMessage::PARAM_SET(p) if self.addressed_to_me(p.target_system, p.target_component) => {
                protocols::set(&mut self.cfg, p)
            }
            MavMessage::MISSION_REQUEST_LIST(r)
                if self.addressed_to_me(r.target_system, r.target_component) =>
            {
                Some(protocols::mission_count(header, r))
            }
            _ => None,
        };
        if let Some(reply) = reply {
            self.outbox.push_back(reply);
        }
    }

    fn addressed_to_me(&self, target_system: u8, target_component: u8) -> bool {
        (target_system == 0 || target_system == self.cfg.system_id)
            && (target_component == 0 || target_component == self.cfg.component_id)
    }

    fn ignore(&mut self, reason: &'static str) {
        self.events.push_back(VehicleEvent::Ignored { reason });
    }

    fn handle_setpoint(&mut self, now: Duration, sp: &SET_ATTITUDE_TARGET_DATA) {
        if !self.addressed_to_me(sp.target_system, sp.target_component) {
            return self.ignore("SET_ATTITUDE_TARGET for another vehicle");
        }
        // PX4 notes the setpoint even before OFFBOARD (it makes offboard available) but
        // does not act on it; ArduPlane ignores it.
        self.last_setpoint = Some(now);
        if self.mode != Mode::External {
            if self.cfg.flavour == Flavour::ArduPlane {
                self.ignore("SET_ATTITUDE_TARGET outside GUIDED");
            }
            return;
        }
        let flavour = self.cfg.flavour;
        let decoded = setpoint::decode(sp, flavour);
        if decoded.rejected == Some(Rejected::Quaternion) {
            return self.ignore(Rejected::Quaternion.reason());
        }
        if let Some(roll) = decoded.roll_rad {
            self.setpoint.roll_rad = roll;
        }
        if let Some(pitch) = decoded.pitch_rad {
            self.setpoint.pitch_rad = pitch;
        }
        match (flavour, decoded.yaw_rad) {
            (Flavour::Px4, Some(yaw)) => self.setpoint.yaw_rad = yaw,
            // ArduPlane flies a forced yaw as the rudder command itself, in centidegrees
            // clamped to ±4500 (`Plane::calc_nav_yaw_coordinated`), for 3 s.
            (Flavour::ArduPlane, Some(yaw)) => {
                self.forced_rudder = Some(((yaw.to_degrees() * 100.0).clamp(-4500.0, 4500.0) / 4500.0, now));
            }
            _ => {}
        }
        if let Some(thrust) = decoded.thrust {
            self.setpoint.thrust = thrust;
        }
        if let Some(why) = decoded.rejected {
            self.ignore(why.reason());
        }
        self.decoded = match flavour {
            Flavour::Px4 => DecodedSetpoint::new(&self.setpoint, &self.cfg.limits),
            // ArduPlane holds the forced roll and pitch; its yaw is coordinated.
            Flavour::ArduPlane => DecodedSetpoint::coordinated(&self.setpoint, &self.cfg.limits),
        };
    }

    /// The rudder ArduPlane is flying from a forced yaw now (−1 … 1), or 0 while its own yaw
    /// controller has it (no forced yaw in the last 3 s, or not in GUIDED).
    pub fn forced_rudder(&self) -> f64 {
        match self.forced_rudder {
            Some((rudder, at))
                if self.mode == Mode::External && self.now.saturating_sub(at) < FORCED_YAW_HOLD =>
            {
                rudder
            }
            _ => 0.0,
        }
    }

    fn ack(&mut self, header: &MavHeader, command: MavCmd, result: MavResult) {
        self.outbox.push_back(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result,
            progress: 0,
            result_param2: 0,
            // A sender beyond the 8-bit sysid range can only be answered by broadcast.
            target_system: u8::try_from(header.system_id).unwrap_or(0),
            target_component: header.component_id,
        }));
    }

    fn handle_command(&mut self, now: Duration, header: &MavHeader, cmd: &COMMAND_LONG_DATA) {
        if !self.addressed_to_me(cmd.target_system, cmd.target_component) {
            return self.ignore("COMMAND_LONG for another vehicle");
        }
        let result = match cmd.command {
            MavCmd::MAV_CMD_DO_SET_MODE => self.command_set_mode(now, cmd),
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                // A saturating cast: NaN disarms, as 0 would.
                self.armed = cmd.param1 as i32 == 1;
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => telemetry::set_interval(
                &mut self.streams,
                cmd.param1,
                cmd.param2,
                self.cfg.telemetry_rate_hz,
                now,
            ),
            // Deprecated in favour of REQUEST_MESSAGE, but ground stations still send it.
            #[allow(deprecated)]
            MavCmd::MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES => {
                let version = telemetry::requested(self, telemetry::AUTOPILOT_VERSION as f32);
                self.outbox.extend(version);
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_REQUEST_MESSAGE => match telemetry::requested(self, cmd.param1) {
                Some(message) => {
                    self.outbox.push_back(message);
                    MavResult::MAV_RESULT_ACCEPTED
                }
                None => MavResult::MAV_RESULT_DENIED,
            },
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        };
        self.ack(header, cmd.command, result);
    }

    fn command_set_mode(&mut self, now: Duration, cmd: &COMMAND_LONG_DATA) -> MavResult {
        // Only bit 0 (custom mode enabled) matters; MAVSDK sends 129.
        if (cmd.param1 as u32) & 1 == 0 {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        }
        let Some(requested) = self.cfg.flavour.requested_mode(cmd.param2, cmd.param3) else {
            return MavResult::MAV_RESULT_UNSUPPORTED;
        };
        if requested == Mode::External && self.cfg.flavour == Flavour::Px4 && !self.offboard_ready(now) {
            return MavResult::MAV_RESULT_DENIED;
        }
        self.set_mode(requested, ModeChangeReason::Commanded);
        MavResult::MAV_RESULT_ACCEPTED
    }

    /// PX4's rule (`OffboardChecks::checkAndReport`): offboard is available while the
    /// last setpoint is younger than `COM_OF_LOSS_T`. One setpoint is enough.
    fn offboard_ready(&self, now: Duration) -> bool {
        self.last_setpoint
            .is_some_and(|last| now.saturating_sub(last) < self.cfg.offboard_loss)
    }

    fn set_mode(&mut self, to: Mode, reason: ModeChangeReason) {
        let from = self.mode;
        if from == to {
            return;
        }
        let s = &self.plant.state;
        self.loiter.centre_neu_m = match to {
            // Return over home and circle there at the current altitude.
            Mode::Rtl => Vec3::new(self.home_neu_m.x, self.home_neu_m.y, s.pos_neu_m.z),
            _ => s.pos_neu_m,
        };
        self.loiter.speed_mps = s.vel_neu_mps.norm().max(min_hold_speed_mps(&self.cfg));
        self.mode = to;
        self.events
            .push_back(VehicleEvent::ModeChanged { from, to, reason });
    }

    /// Turns MAVLink 2 signing on, PX4's way ([`VehicleSigning`]), with `key` already
    /// provisioned or none yet (then SETUP_SIGNING sets one). `boot_unix_us` is the
    /// vehicle's idea of Unix time at its boot, µs: its signing clock.
    pub fn enable_signing(&mut self, key: Option<skein_protocol::signing::SecretKey>, boot_unix_us: u64) {
        self.signing = Some(VehicleSigning::new(key, boot_unix_us));
    }

    /// Sets the signing clock (Unix time at boot, µs), if signing is on: the net layer
    /// sets it from the host's clock, as a real autopilot's comes from GPS.
    pub fn set_signing_clock(&mut self, boot_unix_us: u64) {
        if let Some(s) = self.signing.as_mut() {
            s.set_boot_unix_us(boot_unix_us);
        }
    }

    pub fn signing(&self) -> Option<&VehicleSigning> {
        self.signing.as_ref()
    }

    /// One received frame, `raw` its bytes as they came: refused without an answer when
    /// signing is on and the frame does not pass it, SETUP_SIGNING taken here, anything
    /// else to [`Vehicle::handle_message`].
    pub fn handle_frame(&mut self, now: Duration, header: &MavHeader, message: &MavMessage, raw: &[u8]) {
        self.step(now);
        if self.rebooting() {
            return; // deaf until it is up
        }
        if let Some(s) = self.signing.as_mut() {
            if !s.admit(raw, now) {
                self.ignore("not signed with this vehicle's key (signing on)");
                return;
            }
        }
        if let MavMessage::SETUP_SIGNING(d) = message {
            if !self.addressed_to_me(d.target_system, d.target_component) {
                return;
            }
            let armed = self.armed;
            match self.signing.as_mut().map(|s| s.setup(d, armed)) {
                Some(true) => {}
                Some(false) => self.ignore("SETUP_SIGNING while armed"),
                None => self.ignore("SETUP_SIGNING with signing off"),
            }
            return;
        }
        self.handle_message(now, header, message);
    }

    /// `frame`, one of this vehicle's own, as it goes out: signed when signing is on and a
    /// key is set.
    pub fn seal(&mut self, frame: Vec<u8>) -> Vec<u8> {
        match self.signing.as_mut() {
            Some(s) => s.seal(frame, self.now),
            None => frame,
        }
    }

    /// Advances the vehicle to `now` in fixed plant steps (time never runs backwards).
    pub fn step(&mut self, now: Duration) {
        let dt = self.cfg.plant_dt;
        self.boot_if_due();
        while self.now + dt <= now {
            self.check_setpoint_timeout();
            self.update_force(dt.as_secs_f64());
            if let Some(p) = &self.profiles {
                let t_mid = (self.now + dt / 2).as_secs_f64() - p.epoch_s;
                self.environment.effectiveness = p.effectiveness.eval(t_mid);
                self.environment.disturbance_n = p.disturbance_n.eval(t_mid);
                self.environment.wind_neu_mps = p.gust_neu_mps.eval(t_mid);
            }
            let mut u = self.environment;
            u.force_wind_n = self.applied_n;
            self.plant.step(&u, dt.as_secs_f64());
            self.now += dt;
            self.boot_if_due();
        }
    }

    /// Ends a reboot whose time has come (so a driver that steps to
    /// [`Vehicle::poll_timeout`] always finds the vehicle up there).
    fn boot_if_due(&mut self) {
        if let Some(up) = self.rebooting_until.filter(|&up| self.now >= up) {
            self.boot(up);
        }
    }

    fn check_setpoint_timeout(&mut self) {
        if self.mode != Mode::External {
            return;
        }
        let limit = match self.cfg.flavour {
            Flavour::Px4 => self.cfg.offboard_loss,
            Flavour::ArduPlane => self.cfg.guided_timeout,
        };
        // Starting offboard-ready counts the start as the last setpoint.
        let last = self.last_setpoint.unwrap_or(Duration::ZERO);
        if self.now.saturating_sub(last) > limit {
            // PX4's `failsafe.cpp`: COM_OBL_RC_ACT 0–2 need an RC, and with none (the
            // SITL has none) NAV_RCL_ACT acts; Return is RTL, everything else the SITL
            // flies as its hold.
            let action = match (self.cfg.flavour, self.cfg.offboard_loss_action) {
                (Flavour::Px4, 0..=2) => match self.cfg.rc_loss_action {
                    2 => Mode::Rtl,
                    _ => Mode::Hold,
                },
                (Flavour::Px4, 3) => Mode::Rtl,
                _ => Mode::Hold,
            };
            self.set_mode(action, ModeChangeReason::SetpointTimeout);
        }
    }

    /// The commanded force for this plant step and the inner loop's response to it.
    fn update_force(&mut self, dt_s: f64) {
        let s = self.plant.state;
        let path = FlightPath::from_velocity(&s.vel_neu_mps, &self.plant.axes());
        if self.airframe.is_some() {
            self.fly_airframe(&path, dt_s);
            return;
        }
        self.commanded_n = match self.mode {
            Mode::External => self.decoded.force(&path, &self.cfg.airframe, &self.cfg.limits),
            Mode::Hold | Mode::Rtl | Mode::Auto => hold_force(
                &self.loiter,
                &s,
                &self.plant.axes(),
                self.cfg.mass_kg,
                &self.cfg.airframe,
                &self.cfg.limits,
            ),
        };
        if !self.armed {
            self.commanded_n.x = 0.0;
        }
        self.commanded_n += rudder_force_n(self.forced_rudder(), &path, &self.cfg.airframe);
        let tau = self.cfg.inner_loop_tau.as_secs_f64();
        self.applied_n = if tau <= 0.0 {
            self.commanded_n
        } else {
            self.applied_n + (self.commanded_n - self.applied_n) * (1.0 - (-dt_s / tau).exp())
        };
    }

    /// The airframe plant's step: the setpoint (or the autopilot's own hold, mapped with
    /// the airframe's true calibration) flown through its attitude loop, lift curve and
    /// engine.
    fn fly_airframe(&mut self, path: &FlightPath, dt_s: f64) {
        let Some((dynamics, true_limits)) = self.airframe.as_mut() else {
            return;
        };
        let limits = &self.cfg.limits;
        let (roll, pitch, throttle) = match self.mode {
            Mode::External => (
                self.setpoint
                    .roll_rad
                    .clamp(-limits.max_bank_rad, limits.max_bank_rad),
                self.setpoint
                    .pitch_rad
                    .clamp(limits.min_pitch_rad, limits.max_pitch_rad),
                self.setpoint.thrust,
            ),
            Mode::Hold | Mode::Rtl | Mode::Auto => {
                let s = self.plant.state;
                let axes = self.plant.axes();
                let f = self.loiter.force(
                    &s.pos_neu_m,
                    &s.vel_neu_mps,
                    &axes,
                    self.cfg.mass_kg,
                    &self.cfg.airframe,
                );
                let wind = self.environment.wind_neu_mps;
                let sp =
                    setpoint_on_air_path(&f, path, &s.vel_neu_mps, &wind, &self.cfg.airframe, true_limits);
                (sp.roll_rad, sp.pitch_rad, sp.thrust)
            }
        };
        let throttle = if self.armed && throttle.is_finite() {
            throttle.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.throttle = throttle;
        let (vel, wind) = (self.plant.state.vel_neu_mps, self.environment.wind_neu_mps);
        self.applied_n =
            dynamics.step_in_wind(roll, pitch, throttle, path, &vel, &wind, &self.cfg.airframe, dt_s);
        self.applied_n += rudder_force_n(self.forced_rudder(), path, &self.cfg.airframe);
        self.commanded_n = self.applied_n;
    }

    /// The attitude the airframe plant is flying (roll, pitch, and its coordinated yaw),
    /// or `None` for the paper's plant, whose attitude is implied by its force.
    pub(crate) fn flown_attitude(&self) -> Option<(f64, f64, f64)> {
        let (d, _) = self.airframe.as_ref()?;
        let s = self.plant.state;
        let ground = FlightPath::from_velocity(&s.vel_neu_mps, &self.plant.axes());
        Some(d.euler_rad(&air_path(&ground, &s.vel_neu_mps, &self.environment.wind_neu_mps)))
    }

    /// The throttle being flown, 0–1: the airframe plant's, or the paper plant's T/T_max.
    pub(crate) fn throttle(&self) -> f64 {
        match self.airframe {
            Some(_) => self.throttle,
            None => self.applied_n.x / self.cfg.limits.max_thrust_n,
        }
    }

    /// The next message to send at `now`: queued replies first, then due telemetry.
    pub fn poll_transmit(&mut self, now: Duration) -> Option<Transmit> {
        if self.rebooting() {
            return None;
        }
        self.refresh_reported();
        let message = match self.outbox.pop_front() {
            Some(m) => m,
            None => {
                let k = self.streams.iter().position(|s| s.due(now))?;
                let stream = &mut self.streams[k];
                stream.advance(now);
                let id = stream.message_id;
                if id == telemetry::GPS_GLOBAL_ORIGIN {
                    // Announced once, when the origin is set: PX4's stream sends it only
                    // when it changes, ArduPilot's AHRS once when the EKF origin is set.
                    stream.stop();
                }
                telemetry::build(self, id)?
            }
        };
        let header = MavHeader {
            system_id: u32::from(self.cfg.system_id),
            component_id: self.cfg.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        Some(Transmit { header, message })
    }

    /// When the vehicle next has telemetry due (replies are due at once). The driver steps
    /// the vehicle to each such instant and polls, so that at any speed-up every message
    /// is sent at its own simulated time.
    pub fn poll_timeout(&self) -> Duration {
        if let Some(up) = self.rebooting_until {
            return up;
        }
        if !self.outbox.is_empty() {
            return self.now;
        }
        self.streams
            .iter()
            .filter_map(|s| s.next_due())
            .fold(Duration::MAX, Duration::min)
    }
}
