//! One vehicle's MAVLink session, sans-IO: discovery, message rates, the OFFBOARD or GUIDED
//! handshake, failsafes, pilot override and shutdown. Its timers are data: the driver calls
//! [`Session::handle_message`] and [`Session::handle_timeout`] with the current time, sends
//! what [`Session::poll_transmit`] yields, sleeps until [`Session::poll_timeout`], and reads
//! what happened from [`Session::poll_event`]. Time is any monotonic [`Duration`]; the
//! tests drive it by hand.
//!
//! The rules, as PX4 and ArduPlane expect of an offboard controller (MAVLINK.md):
//! - **Discovery.** The first HEARTBEAT from the target system's autopilot (not from a GCS
//!   or companion sharing its sysid) fixes its component id and flavour. Skein then asks for
//!   LOCAL_POSITION_NED at the telemetry rate, SYSTEM_TIME at 1 Hz and AUTOPILOT_VERSION,
//!   each retried until acknowledged, at most [`SETUP_ATTEMPTS`] times.
//! - **Placement.** With [`Placement::ByOrigin`] (the default) Skein also asks for the
//!   vehicle's GPS_GLOBAL_ORIGIN, every [`ORIGIN_RETRY`] until it comes and every
//!   [`ORIGIN_REFRESH`] after (ArduPilot reports it only when asked; a re-origin must be
//!   seen). The fleet core places that origin in the mission frame ([`Session::place`]);
//!   until then no sample is used and nothing is commanded (`super::origin`).
//! - **Engage.** PX4: setpoints must have streamed at ≥ 2 Hz for longer than
//!   [`SessionConfig::prestream`] before `MAV_CMD_DO_SET_MODE` OFFBOARD. ArduPlane: GUIDED
//!   as soon as a setpoint is flowing. Only HEARTBEAT's custom_mode confirms the change; the
//!   request is repeated with doubling backoff capped at `retry_max`, and after
//!   `max_engage_attempts` the session gives up ([`Phase::Failed`]).
//! - **Commanding stops** while own telemetry is older than `own_stale_after`, while the link
//!   is lost (nothing from the autopilot for `heartbeat_timeout`), and in every phase that
//!   is not ours. Like QGroundControl's communication-lost timer, any message from the
//!   discovered autopilot component proves the link alive, not only HEARTBEAT: at 1 Hz, a
//!   radio losing 20 % of its frames drops three heartbeats in a row every ~2 min while its
//!   50 Hz telemetry flows on, and calling that a lost link would hand the vehicle to its
//!   failsafe for nothing.
//!   Stopping is the failsafe: the autopilot's offboard-loss or guided timeout takes over.
//! - **Release.** A vehicle that leaves external control without Skein asking (a pilot
//!   switch, or the autopilot's own failsafe) is released and never commanded again, unless
//!   `reengage` allows it; then it goes back through the whole handshake.
//! - **Shutdown.** An engaged vehicle is commanded to hold (PX4 AUTO.LOITER, ArduPlane
//!   LOITER), repeatedly, until the command is acknowledged or the vehicle reports a mode
//!   that is not external, or `shutdown_timeout` passes. A vehicle Skein does not control
//!   is left alone.

use std::collections::VecDeque;
use std::time::Duration;

use mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavResult, MavType, AUTOPILOT_VERSION_DATA, COMMAND_ACK_DATA,
    COMMAND_LONG_DATA, GLOBAL_POSITION_INT_DATA, GPS_GLOBAL_ORIGIN_DATA, GPS_RAW_INT_DATA, HEARTBEAT_DATA,
    LOCAL_POSITION_NED_DATA, SYSTEM_TIME_DATA, TIMESYNC_DATA, VFR_HUD_DATA,
};
use mavlink::dialects::common::{ATTITUDE_DATA, ATTITUDE_QUATERNION_DATA};
use mavlink::{MavHeader, MessageData};
use skein_protocol::command::{self, Interval};
use skein_protocol::mode::{Flavour, Mode};
use skein_protocol::setpoint::{self, AttitudeSetpoint};

use super::failsafe;
use super::origin::GeoPoint;
use super::quality::LinkQuality;
use super::reboot::{BootWatch, Verdict};
use super::telemetry::{check_values, status, Decoded, StateSample, TelemetryDecoder};

/// The streams a vehicle sends by default that Skein does not read (`quiet_streams`).
const UNUSED_STREAM_IDS: [u32; 5] = [
    GLOBAL_POSITION_INT_DATA::ID,
    ATTITUDE_DATA::ID,
    ATTITUDE_QUATERNION_DATA::ID,
    VFR_HUD_DATA::ID,
    GPS_RAW_INT_DATA::ID,
];
/// How often GPS_GLOBAL_ORIGIN is asked for until it comes: an autopilot without a fix
/// yet has none to send.
pub const ORIGIN_RETRY: Duration = Duration::from_secs(2);
/// How often it is asked for again once known: ArduPilot never streams it, and a
/// re-origin (an estimator reset) must move the vehicle's placement with it; the answers
/// also reach the other bridges of a distributed deployment through the relay.
pub const ORIGIN_REFRESH: Duration = Duration::from_secs(10);
/// A setpoint stream with a gap longer than this is no longer PX4's "≥ 2 Hz".
const MAX_STREAM_GAP: Duration = Duration::from_millis(500);
/// A session's timers, in the order `handle_timeout` fires them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Timer {
    /// No HEARTBEAT for `heartbeat_timeout`: the link is lost.
    LinkLoss,
    /// No own-state sample for `own_stale_after`.
    OwnStale,
    /// A setup request (rates, AUTOPILOT_VERSION) is due to be sent or retried.
    Setup,
    Timesync,
    /// PX4's pre-stream has lasted long enough: ask for OFFBOARD.
    Engage,
    /// No acknowledged engagement yet: ask again, or give up.
    EngageRetry,
    /// Shutdown's bound: close, acknowledged or not.
    ShutdownDeadline,
    /// Ask for hold again.
    HoldRetry,
    /// A mode change heard after a silence, held back in case the vehicle rebooted, is
    /// believed after all.
    PendingMode,
    /// The discovery deadline: a commanded vehicle not yet engaged (or, if it joins
    /// later, not yet heard) is given up, with the reason.
    Discovery,
    /// Ask for GPS_GLOBAL_ORIGIN (again).
    Origin,
    /// Read the loss parameters (again), or write the failsafe one (again).
    Params,
}

const TIMERS: [Timer; 12] = [
    Timer::LinkLoss,
    Timer::OwnStale,
    Timer::Setup,
    Timer::Timesync,
    Timer::Engage,
    Timer::EngageRetry,
    Timer::ShutdownDeadline,
    Timer::HoldRetry,
    Timer::PendingMode,
    Timer::Discovery,
    Timer::Origin,
    Timer::Params,
];

/// A HEARTBEAT after this long without a word from the autopilot may be its first after a
/// reboot: a mode change it reports waits for the boot clock's verdict.
const REBOOT_SILENCE: Duration = Duration::from_millis(500);
/// How long such a mode change waits for the verdict before it is believed.
const REBOOT_VERDICT_WAIT: Duration = Duration::from_secs(1);

/// How often each setup request is tried before it is given up.
pub const SETUP_ATTEMPTS: u32 = 3;
const SETUP_RETRY: Duration = Duration::from_secs(1);
/// How often the round trip to the vehicle is measured with TIMESYNC.
const TIMESYNC_PERIOD: Duration = Duration::from_secs(1);
/// Round trips longer than this are not believed (a reply to a long-lost request).
const MAX_RTT: Duration = Duration::from_secs(2);

/// After an accepted mode request, how long to wait for the HEARTBEAT that confirms it.
const ACCEPTED_CONFIRM_WAIT: Duration = Duration::from_millis(1500);

/// How a vehicle's local positions become mission-frame positions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Placement {
    /// By its GPS_GLOBAL_ORIGIN, placed in the mission frame by the fleet core: vehicles
    /// that booted in different places fly one formation.
    #[default]
    ByOrigin,
    /// Its local frame is the mission frame: every vehicle shares one origin (motion
    /// capture, or a simulator that starts them all at one point).
    SharedLocal,
}

/// How one session behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionConfig {
    pub target_system: u8,
    /// The flavour expected; the vehicle's HEARTBEAT `autopilot` field overrides it.
    pub flavour: Flavour,
    /// Commanded by this bridge, or only listened to as somebody's neighbour.
    pub commanded: bool,
    /// LOCAL_POSITION_NED rate to request, Hz.
    pub telemetry_rate_hz: f64,
    pub placement: Placement,
    /// `skein fly --failsafe hold`: on PX4, set COM_OBL_RC_ACT to Hold (5) if it is not.
    pub failsafe_hold: bool,
    /// Also switch off the high-rate streams the bridge does not use (GLOBAL_POSITION_INT,
    /// ATTITUDE, ATTITUDE_QUATERNION, VFR_HUD, GPS_RAW_INT): for a link that is the bridge's
    /// alone, where they only cost parsing. Off by default: a GCS may share the link.
    pub quiet_streams: bool,
    pub own_stale_after: Duration,
    pub heartbeat_timeout: Duration,
    /// PX4's pre-stream: how long setpoints must have flowed before OFFBOARD is requested.
    pub prestream: Duration,
    pub retry_initial: Duration,
    pub retry_max: Duration,
    pub max_engage_attempts: u32,
    /// Take a released vehicle back (the operator's `--reengage`).
    pub reengage: bool,
    /// Stream, but request external control only after [`Session::allow_engage`]: a
    /// vehicle that joins the formation later in the mission.
    pub hold_engage: bool,
    pub shutdown_timeout: Duration,
    pub shutdown_retry: Duration,
    /// Bridge time by which a commanded vehicle must have engaged (one that joins later:
    /// been heard), or be given up with [`Event::NotEngaged`]; `None`: wait for ever.
    pub discovery_timeout: Option<Duration>,
}

impl SessionConfig {
    /// Defaults for vehicle `target_system`: 50 Hz telemetry, stale after 0.5 s (half of
    /// PX4's COM_OF_LOSS_T), link lost after 3.5 s (QGroundControl's rule), 1.2 s of
    /// pre-stream, retries after 0.5, 1, 2, 4, 4… s for 8 attempts, 3 s to shut down.
    pub fn new(target_system: u8, flavour: Flavour) -> Self {
        Self {
            target_system,
            flavour,
            commanded: true,
            telemetry_rate_hz: 50.0,
            placement: Placement::ByOrigin,
            failsafe_hold: false,
            quiet_streams: false,
            own_stale_after: Duration::from_millis(500),
            heartbeat_timeout: Duration::from_millis(3500),
            prestream: Duration::from_millis(1200),
            retry_initial: Duration::from_millis(500),
            retry_max: Duration::from_secs(4),
            max_engage_attempts: 8,
            reengage: false,
            hold_engage: false,
            shutdown_timeout: Duration::from_secs(3),
            shutdown_retry: Duration::from_millis(500),
            discovery_timeout: None,
        }
    }

    /// The wait after engage attempt `attempt` (1-based): doubling, capped at `retry_max`.
    pub fn backoff(&self, attempt: u32) -> Duration {
        let factor = 1u32 << attempt.saturating_sub(1).min(16);
        self.retry_initial.saturating_mul(factor).min(self.retry_max)
    }
}

/// Where a session is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// No autopilot HEARTBEAT heard yet.
    Searching,
    /// A neighbour's session: decoded, never commanded.
    Listening,
    /// Setpoints flow (or will, with the first sample); the mode request is not yet due.
    Streaming,
    /// The mode request is out; waiting for HEARTBEAT to confirm it.
    Engaging,
    /// The vehicle reports external control and takes Skein's setpoints.
    Engaged,
    /// It left external control without Skein asking; hands off.
    Released,
    /// Engage attempts exhausted; hands off.
    Failed,
    /// Hold was requested at shutdown; waiting for the acknowledgement.
    ShuttingDown,
    /// Nothing more to do.
    Closed,
}

/// Why a commanded vehicle was given up at the discovery deadline
/// ([`SessionConfig::discovery_timeout`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum NotEngaged {
    /// Nothing at all was heard from its system.
    NotHeard { after_s: f64 },
    /// Its system was heard, but only unsigned, on a link that admits only signed frames.
    Unsigned { frames: u64 },
    /// Its system was heard signing with another key (or its frames were changed).
    WrongKey { frames: u64 },
    /// Correctly signed, but every one a replay or too old.
    Replayed { frames: u64 },
    /// Heard and discovered, but never under external control by the deadline.
    NeverEngaged { phase: Phase, attempts: u32 },
    /// Heard, but its GPS_GLOBAL_ORIGIN never came, so it has no place in the mission frame.
    NoOrigin { requests: u32 },
    /// Its origin came, but the mission frame could not take it.
    OriginRefused { why: &'static str },
}

impl std::fmt::Display for NotEngaged {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NotHeard { after_s } => write!(f, "not heard in {after_s:.0} s (check its connection and system id)"),
            Self::Unsigned { frames } => write!(
                f,
                "heard but unsigned: {frames} unsigned frames refused (the vehicle does not sign: provision it \
                 with `skein keys setup`, or fly without a key)"
            ),
            Self::WrongKey { frames } => write!(
                f,
                "wrong key: {frames} frames with a bad signature refused (the vehicle signs with another key)"
            ),
            Self::Replayed { frames } => write!(
                f,
                "{frames} signed frames refused as replayed or stale (its signing clock is behind the link's)"
            ),
            Self::NeverEngaged { phase, attempts } => write!(
                f,
                "heard, but never under external control ({phase:?} after {attempts} engage request(s))"
            ),
            Self::NoOrigin { requests } => write!(
                f,
                "heard, but its origin (GPS_GLOBAL_ORIGIN, asked for {requests} time(s)) never came: it has no \
                 GPS fix yet, or does not report one; vehicles that share one local frame can fly with \
                 `[bridge] frame = \"shared_local\"`"
            ),
            Self::OriginRefused { why } => write!(f, "its origin has no place in the mission frame: {why}"),
        }
    }
}

/// Frames of one vehicle's system that the link's signing refused, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
struct Refusals {
    unsigned: u64,
    bad_signature: u64,
    /// Replayed or stale.
    replayed: u64,
}

/// Something the driver may act on, log or display.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Discovered {
        component_id: u8,
        flavour: Flavour,
    },
    /// A validated own-state sample: run one controller step. (A refused one is only
    /// counted: an event per frame would let a flood grow whatever keeps the events.)
    Sample(StateSample),
    /// The vehicle's GPS_GLOBAL_ORIGIN, new or changed: the fleet core places it in the
    /// mission frame ([`Session::place`]).
    Origin {
        origin: GeoPoint,
    },
    /// The fleet core placed the vehicle's origin at `neu_m` in the mission frame (`None`:
    /// it could not), anchored by vehicle `anchored_by`'s origin (`None`: by
    /// `[bridge] origin`).
    Placed {
        origin: GeoPoint,
        neu_m: Option<skein_sitl::aircraft::Vec3>,
        anchored_by: Option<u8>,
    },
    /// The loss parameters as read (after any change Skein made), `missing` those never
    /// answered: what the vehicle does if Skein stops ([`super::failsafe`]).
    LossParams {
        values: std::collections::BTreeMap<String, f32>,
        missing: Vec<&'static str>,
    },
    /// What the vehicle will do if Skein stops (raised by the fleet core from
    /// [`Event::LossParams`]), or why that is not known.
    Failsafe {
        plan: Result<super::failsafe::LossPlan, String>,
    },
    /// A parameter Skein wrote, read back (`ok`, e.g. "COM_OBL_RC_ACT 0 → 5 (read back)")
    /// or not.
    ParamChanged {
        what: String,
        ok: bool,
    },
    /// The answer to Skein's AUTOPILOT_VERSION request (once; unrequested copies are
    /// ignored, for the same reason).
    AutopilotVersion {
        uid: u64,
    },
    /// A setup request was refused or never answered.
    SetupFailed {
        command: MavCmd,
    },
    EngageRequested {
        attempt: u32,
    },
    /// The vehicle acknowledged the mode request (HEARTBEAT has yet to confirm it).
    ModeAccepted,
    Engaged {
        attempts: u32,
    },
    EngageFailed,
    /// Left external control without Skein asking; `mode` is what it reports now.
    Released {
        mode: Option<Mode>,
        will_reengage: bool,
    },
    OwnTelemetryStale,
    OwnTelemetryFresh,
    LinkLost,
    LinkRestored,
    /// The autopilot's SYSTEM_TIME: a claim for the mission clock to judge.
    SystemTime {
        unix_us: u64,
        time_boot_ms: u32,
    },
    /// The mission clock refused a SYSTEM_TIME of this vehicle (raised by the fleet core,
    /// the first time only): its UTC disagreed with the fleet's by this much, µs.
    ClockRefused {
        disagreement_us: i64,
    },
    /// Shutdown finished: `acknowledged` if the hold was confirmed within the bound.
    Closed {
        acknowledged: bool,
    },
    /// The autopilot rebooted (its boot clock restarted, [`super::reboot`]): the session
    /// starts over with it as a new vehicle, except that one released stays released.
    Rebooted {
        /// The newest `time_boot_ms` of the old boot, and the first of the new.
        old_ms: u32,
        new_ms: u32,
    },
    /// The discovery deadline passed before this commanded vehicle engaged (or, joining
    /// later, was heard): it is given up (Failed, hands off).
    NotEngaged {
        why: NotEngaged,
    },
    /// The envelope guard released this vehicle (raised by the fleet core).
    GuardTripped {
        breach: crate::guard::Breach,
    },
    /// The operator's command on this vehicle was carried out (raised by the fleet core):
    /// `hold`, `rtl` or `engage`.
    Operator {
        action: &'static str,
    },
    /// An alert for the operator about this vehicle (raised by the console's alert board,
    /// for the event log).
    Alert {
        kind: &'static str,
        text: String,
    },
}

/// Counters for status lines and reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SessionStats {
    pub samples: u64,
    pub refused: u64,
    pub setpoints_sent: u64,
    /// Setpoints the driver offered while commanding was not allowed.
    pub setpoints_withheld: u64,
    pub engage_requests: u32,
    /// HEARTBEATs from the autopilot that contradicted its discovered autopilot, type or
    /// mode encoding: ignored.
    pub inconsistent_heartbeats: u64,
    /// Valid samples not used because the vehicle had no place in the mission frame yet.
    pub unplaced: u64,
}

/// A command retried until it is acknowledged.
#[derive(Debug, Clone)]
struct Pending {
    command: COMMAND_LONG_DATA,
    next_at: Duration,
    attempts: u32,
}

impl Pending {
    /// A command first sent at `now`.
    fn new(now: Duration, command: COMMAND_LONG_DATA) -> Self {
        Self {
            command,
            next_at: now,
            attempts: 0,
        }
    }
}

/// What the parameter exchange is doing: reading the loss parameters, or writing one and
/// waiting for its echo (PARAM_VALUE is the acknowledgement of a PARAM_SET).
#[derive(Debug, Clone)]
enum ParamsJob {
    Reading {
        next_at: Duration,
        attempts: u32,
    },
    Writing {
        name: &'static str,
        value: f32,
        was: f32,
        next_at: Duration,
        attempts: u32,
    },
}

/// How often a parameter request or write is sent before it is given up.
const PARAM_ATTEMPTS: u32 = 3;
const PARAM_RETRY: Duration = Duration::from_secs(1);

/// One vehicle's session.
#[derive(Debug, Clone)]
pub struct Session {
    cfg: SessionConfig,
    phase: Phase,
    flavour: Flavour,
    component_id: u8,
    decoder: TelemetryDecoder,
    /// When the discovered autopilot was last heard from (any message but RADIO_STATUS).
    last_heard_at: Option<Duration>,
    /// False until [`Self::allow_engage`] for a `hold_engage` session.
    engage_allowed: bool,
    link_lost: bool,
    mode: Option<Mode>,
    armed: bool,
    last_sample_at: Option<Duration>,
    /// The link's rate and loss, from the autopilot's frames.
    quality: LinkQuality,
    /// The airspeed its VFR_HUD reported last, m/s.
    airspeed_mps: Option<f64>,
    /// Its last STATUSTEXT, printable characters only.
    status_text: Option<String>,
    own_stale: bool,
    stream_since: Option<Duration>,
    last_setpoint_at: Option<Duration>,
    engage_attempts: u32,
    next_engage_at: Option<Duration>,
    /// The current engage request was acknowledged as accepted.
    accepted: bool,
    setup: Vec<Pending>,
    shutdown_deadline: Option<Duration>,
    next_hold_at: Option<Duration>,
    hold_attempts: u32,
    /// The mode shutdown hands the vehicle to: hold, or RTL for a guard that says so.
    release_mode: Mode,
    /// What discovery fixed: a HEARTBEAT from the autopilot that contradicts it is refused.
    autopilot: Option<(MavAutopilot, MavType)>,
    next_timesync_at: Option<Duration>,
    /// Smoothed round trip to the vehicle, from TIMESYNC.
    rtt: Option<Duration>,
    /// The autopilot's boot clock, watched for a reboot.
    boot: BootWatch,
    /// A mode reported after a silence while engaged, and when: not yet obeyed.
    pending_mode: Option<(Option<Mode>, Duration)>,
    /// Whether it was ever under external control, and whether the discovery deadline has
    /// fired (it judges once: a later join or reboot is not judged again).
    ever_engaged: bool,
    discovery_judged: bool,
    /// Its system's frames that signing refused.
    refusals: Refusals,
    /// Its reported origin, and where the fleet core placed it in the mission frame
    /// (`Err`: why it could not).
    origin: Option<GeoPoint>,
    placed: Option<Result<skein_sitl::aircraft::Vec3, &'static str>>,
    next_origin_request_at: Option<Duration>,
    origin_requests: u32,
    /// The loss parameters read so far, and the reading's (or the write's) progress.
    params: std::collections::BTreeMap<String, f32>,
    params_job: Option<ParamsJob>,
    outbox: VecDeque<MavMessage>,
    events: VecDeque<Event>,
    stats: SessionStats,
}

impl Session {
    pub fn new(cfg: SessionConfig) -> Self {
        Self {
            phase: Phase::Searching,
            flavour: cfg.flavour,
            component_id: 1,
            decoder: TelemetryDecoder::default(),
            last_heard_at: None,
            engage_allowed: !cfg.hold_engage,
            link_lost: false,
            mode: None,
            armed: false,
            last_sample_at: None,
            quality: LinkQuality::default(),
            airspeed_mps: None,
            status_text: None,
            own_stale: false,
            stream_since: None,
            last_setpoint_at: None,
            engage_attempts: 0,
            next_engage_at: None,
            accepted: false,
            setup: Vec::new(),
            shutdown_deadline: None,
            next_hold_at: None,
            hold_attempts: 0,
            release_mode: Mode::Hold,
            autopilot: None,
            next_timesync_at: None,
            rtt: None,
            boot: BootWatch::default(),
            pending_mode: None,
            ever_engaged: false,
            discovery_judged: false,
            refusals: Refusals::default(),
            origin: None,
            placed: match cfg.placement {
                Placement::ByOrigin => None,
                Placement::SharedLocal => Some(Ok(skein_sitl::aircraft::Vec3::zeros())),
            },
            next_origin_request_at: None,
            origin_requests: 0,
            params: std::collections::BTreeMap::new(),
            params_job: None,
            outbox: VecDeque::new(),
            events: VecDeque::new(),
            stats: SessionStats::default(),
            cfg,
        }
    }

    pub fn config(&self) -> &SessionConfig {
        &self.cfg
    }

    /// Where its origin sits in the mission frame, NEU m, once placed.
    pub fn placement(&self) -> Option<skein_sitl::aircraft::Vec3> {
        self.placed.and_then(Result::ok)
    }

    /// The fleet core's placement of the reported origin: `Ok(offset)`, its NEU position
    /// in the mission frame (added to every local position from now on), or `Err(why)`,
    /// which keeps the vehicle out of the formation.
    pub fn place(&mut self, placed: Result<skein_sitl::aircraft::Vec3, &'static str>) {
        if self.cfg.placement == Placement::ByOrigin {
            self.placed = Some(placed);
        }
    }
    pub fn phase(&self) -> Phase {
        self.phase
    }
    pub fn flavour(&self) -> Flavour {
        self.flavour
    }
    /// The mode the vehicle's last HEARTBEAT reported, if it is one Skein knows.
    pub fn mode(&self) -> Option<Mode> {
        self.mode
    }
    pub fn armed(&self) -> bool {
        self.armed
    }
    pub fn link_lost(&self) -> bool {
        self.link_lost
    }
    pub fn own_stale(&self) -> bool {
        self.own_stale
    }
    pub fn stats(&self) -> SessionStats {
        self.stats
    }
    pub fn target(&self) -> (u8, u8) {
        (self.cfg.target_system, self.component_id)
    }

    /// When the latest own-state sample arrived.
    pub fn last_sample_at(&self) -> Option<Duration> {
        self.last_sample_at
    }

    pub fn quality(&self) -> &LinkQuality {
        &self.quality
    }

    pub fn airspeed_mps(&self) -> Option<f64> {
        self.airspeed_mps
    }

    pub fn status_text(&self) -> Option<&str> {
        self.status_text.as_deref()
    }

    /// The operator takes the vehicle (back) under formation control: from a release, a
    /// hold it was handed to, or given-up engagement, through the whole handshake again
    /// (PX4 needs a fresh pre-stream); a vehicle waiting to join may engage now. `Err`
    /// says why not: not yet discovered, not this bridge's, or already under control.
    pub fn take_back(&mut self, now: Duration) -> Result<(), &'static str> {
        if let Some(why) = self.take_back_refusal() {
            return Err(why);
        }
        if self.phase != Phase::Streaming {
            self.restart_handshake();
            self.shutdown_deadline = None;
            self.next_hold_at = None;
        }
        self.engage_allowed = true;
        self.handle_timeout(now);
        Ok(())
    }

    /// Why [`Session::take_back`] would refuse now, if it would.
    pub fn take_back_refusal(&self) -> Option<&'static str> {
        if !self.cfg.commanded {
            return Some("only listened to: another bridge commands it");
        }
        match self.phase {
            Phase::Searching => Some("not discovered yet"),
            Phase::Listening => Some("only listened to: another bridge commands it"),
            Phase::Engaging | Phase::Engaged => Some("already under formation control"),
            Phase::ShuttingDown => Some("its hold is being asked for; wait for it"),
            Phase::Streaming | Phase::Released | Phase::Failed | Phase::Closed => None,
        }
    }

    /// Whether Skein flies the vehicle, or is on its way to (streaming, engaging): what an
    /// operator's hold or RTL can act on.
    pub fn under_control(&self) -> bool {
        self.cfg.commanded && matches!(self.phase, Phase::Streaming | Phase::Engaging | Phase::Engaged)
    }

    /// Back to streaming, with the whole handshake ahead (PX4 needs a fresh pre-stream).
    fn restart_handshake(&mut self) {
        self.phase = Phase::Streaming;
        self.accepted = false;
        self.engage_attempts = 0;
        self.next_engage_at = None;
        self.stream_since = None;
        self.last_setpoint_at = None;
    }

    /// The smoothed round trip to the vehicle (TIMESYNC), once measured.
    pub fn rtt(&self) -> Option<Duration> {
        self.rtt
    }

    /// Whether the vehicle is taking Skein's setpoints: engaged, or its autopilot has
    /// acknowledged the mode request and HEARTBEAT has yet to confirm it (PX4 acknowledges
    /// DO_SET_MODE once the switch is made; MAVSDK treats that as started).
    pub fn obeying(&self) -> bool {
        self.phase == Phase::Engaged || (self.phase == Phase::Engaging && self.accepted)
    }

    /// Lets a session configured with `hold_engage` request external control (once its
    /// pre-stream is done).
    pub fn allow_engage(&mut self, now: Duration) {
        if !self.engage_allowed {
            self.engage_allowed = true;
            self.handle_timeout(now);
        }
    }

    /// Whether a setpoint offered now would be sent.
    pub fn commanding(&self) -> bool {
        self.cfg.commanded
            && matches!(self.phase, Phase::Streaming | Phase::Engaging | Phase::Engaged)
            && !self.link_lost
            && !self.own_stale
            && self.last_sample_at.is_some()
    }

    /// Counts a frame towards the link's rate and loss ([`LinkQuality`]): every
    /// authenticated frame of the discovered autopilot, before the driver coalesces
    /// samples (a superseded sample arrived; it was not lost). `sample`: a
    /// LOCAL_POSITION_NED.
    pub fn count_frame(&mut self, now: Duration, header: &MavHeader, sample: bool) {
        if header.system_id == u32::from(self.cfg.target_system)
            && self.phase != Phase::Searching
            && header.component_id == self.component_id
        {
            self.quality.on_frame(now, header.sequence, sample);
        }
    }

    /// A frame from the vehicle's system that proves only that the link is alive (unsigned
    /// on a signed link): once discovered, from the autopilot's component, it counts as
    /// heard; it never discovers, changes a mode, or anything else.
    pub fn heard_unauthenticated(&mut self, now: Duration, header: &MavHeader) {
        if header.system_id == u32::from(self.cfg.target_system)
            && self.phase != Phase::Searching
            && header.component_id == self.component_id
        {
            self.heard(now);
        }
    }

    /// One message from the vehicle's system (the driver routes by sysid; anything else is
    /// ignored here too).
    pub fn handle_message(&mut self, now: Duration, header: &MavHeader, message: &MavMessage) {
        if header.system_id != u32::from(self.cfg.target_system) {
            return;
        }
        // RADIO_STATUS comes from the local radio (QGroundControl's rule), so it says
        // nothing about the far end; before discovery nothing is the autopilot yet.
        let from_autopilot = self.phase != Phase::Searching && self.component_id == header.component_id;
        // One plausibility check, before anything believes the HEARTBEAT: the discovered
        // autopilot's, or (while searching) any autopilot's that could be discovered.
        if let MavMessage::HEARTBEAT(h) = message {
            let candidate =
                self.phase == Phase::Searching && h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID;
            if (from_autopilot || candidate) && !self.plausible(h) {
                self.stats.inconsistent_heartbeats += 1;
                return;
            }
        }
        let silent_for = self.last_heard_at.map(|t| now.saturating_sub(t));
        if from_autopilot && !matches!(message, MavMessage::RADIO_STATUS(_)) {
            self.heard(now);
        }
        // The autopilot's boot clock: a confirmed restart makes it a new vehicle; a stamp
        // that may be a new boot's is used for nothing until then.
        // A sample's values are checked once, here: only one the decoder could use speaks
        // for the clock (a poisoned one is refused below, whatever its stamp).
        let values = match message {
            MavMessage::LOCAL_POSITION_NED(l) => Some(check_values(l)),
            _ => None,
        };
        let boot_ms = match message {
            MavMessage::LOCAL_POSITION_NED(l) if values == Some(Ok(())) => Some(l.time_boot_ms),
            MavMessage::SYSTEM_TIME(t) => Some(t.time_boot_ms),
            _ => None,
        };
        if let (true, Some(t)) = (from_autopilot, boot_ms) {
            let old_ms = self.boot.newest().unwrap_or(0);
            match self.boot.observe(t) {
                Verdict::Maybe => {
                    if matches!(message, MavMessage::LOCAL_POSITION_NED(_)) {
                        self.stats.refused += 1;
                    }
                    return;
                }
                Verdict::Rebooted => self.rebooted(now, old_ms, t),
                // The old boot talks on: a mode held back was no reboot's.
                Verdict::Same => {
                    if let Some((mode, _)) = self.pending_mode.take() {
                        self.on_mode(mode);
                    }
                }
            }
        }
        match message {
            MavMessage::HEARTBEAT(h) => {
                // GCSs and companions may share the vehicle's sysid; only its autopilot counts,
                // and once discovered, only that component.
                if h.autopilot == MavAutopilot::MAV_AUTOPILOT_INVALID {
                    return;
                }
                if self.phase == Phase::Searching {
                    self.discover(now, header.component_id, h.autopilot, h.mavtype);
                } else if !from_autopilot {
                    return;
                }
                let s = status(h);
                self.armed = s.armed;
                let mode = self.flavour.mode_of(s.custom_mode);
                let after_silence = silent_for.is_some_and(|d| d >= REBOOT_SILENCE);
                if let Some((held, _)) = self.pending_mode.as_mut() {
                    // Still waiting for the boot clock's verdict: the newest mode waits too.
                    *held = mode;
                    self.mode = mode;
                } else if self.phase == Phase::Engaged && mode != Some(Mode::External) && after_silence {
                    // Perhaps a reboot's first word: its boot clock will say (a reboot
                    // never takes back a vehicle its pilot took, so holding back is safe).
                    self.mode = mode;
                    self.pending_mode = Some((mode, now));
                } else {
                    self.on_mode(mode);
                }
            }
            MavMessage::LOCAL_POSITION_NED(l) => {
                let decoded = match values.expect("checked above") {
                    Ok(()) => self.decoder.checked_position(l, now),
                    Err(why) => Decoded::Refused(why),
                };
                match decoded {
                    Decoded::Sample(mut s) => {
                        let Some(Ok(offset)) = self.placed else {
                            self.stats.unplaced += 1;
                            return;
                        };
                        s.state.pos_neu_m += offset;
                        self.stats.samples += 1;
                        self.last_sample_at = Some(now);
                        if self.own_stale {
                            self.own_stale = false;
                            self.events.push_back(Event::OwnTelemetryFresh);
                        }
                        self.events.push_back(Event::Sample(s));
                    }
                    Decoded::Refused(_) => self.stats.refused += 1,
                    _ => {}
                }
            }
            // The claim goes to the mission clock, which alone judges it.
            MavMessage::SYSTEM_TIME(t) if from_autopilot && t.time_unix_usec > 0 => {
                self.events.push_back(Event::SystemTime {
                    unix_us: t.time_unix_usec,
                    time_boot_ms: t.time_boot_ms,
                });
            }
            MavMessage::GPS_GLOBAL_ORIGIN(o) if from_autopilot => self.on_origin(o),
            MavMessage::PARAM_VALUE(v) if from_autopilot => self.on_param(now, v),
            MavMessage::COMMAND_ACK(a) => self.ack(now, a),
            MavMessage::TIMESYNC(t) => self.timesync(now, t),
            MavMessage::VFR_HUD(h) if from_autopilot => {
                self.airspeed_mps = Some(f64::from(h.airspeed)).filter(|v| v.is_finite() && *v >= 0.0);
            }
            MavMessage::STATUSTEXT(t) if from_autopilot => {
                let text: String = t
                    .text
                    .iter()
                    .take_while(|b| **b != 0)
                    .map(|b| {
                        if b.is_ascii_graphic() || *b == b' ' {
                            *b as char
                        } else {
                            '?'
                        }
                    })
                    .collect();
                self.status_text = Some(text);
            }
            MavMessage::AUTOPILOT_VERSION(v) => {
                let requested = self.setup.len();
                self.setup.retain(|p| {
                    !(p.command.command == MavCmd::MAV_CMD_REQUEST_MESSAGE
                        && command::message_id(p.command.param1) == Some(AUTOPILOT_VERSION_DATA::ID))
                });
                if self.setup.len() < requested {
                    self.events.push_back(Event::AutopilotVersion { uid: v.uid });
                }
            }
            _ => {}
        }
    }

    /// A PARAM_VALUE: a loss parameter read, or the echo of Skein's write.
    fn on_param(&mut self, now: Duration, v: &mavlink::dialects::common::PARAM_VALUE_DATA) {
        let end = v
            .param_id
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(v.param_id.len());
        let Ok(name) = std::str::from_utf8(&v.param_id[..end]) else {
            return;
        };
        let wanted = failsafe::loss_params(self.flavour);
        let Some(&name) = wanted.iter().find(|w| **w == name) else {
            return;
        };
        // PX4 carries an INT32's bits in the float (`mavlink_parameters.cpp`).
        let value = if self.flavour == Flavour::Px4
            && v.param_type == mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_INT32
        {
            i32::from_le_bytes(v.param_value.to_le_bytes()) as f32
        } else {
            v.param_value
        };
        if !value.is_finite() {
            return;
        }
        self.params.insert(name.to_string(), value);
        match self.params_job.clone() {
            Some(ParamsJob::Reading { .. }) if wanted.iter().all(|w| self.params.contains_key(*w)) => {
                self.params_read(now);
            }
            Some(ParamsJob::Writing {
                name: w,
                value: want,
                was,
                ..
            }) if w == name => {
                let ok = value == want;
                let what = if ok {
                    format!("{name} {was} → {value} (read back)")
                } else {
                    format!("{name} stayed {value} (asked {want})")
                };
                self.events.push_back(Event::ParamChanged { what, ok });
                self.params_job = None;
                self.report_params();
            }
            _ => {}
        }
    }

    /// Every loss parameter is read (or given up): write the failsafe one if asked to,
    /// else report.
    fn params_read(&mut self, now: Duration) {
        let obl = self.params.get("COM_OBL_RC_ACT").copied();
        match obl {
            Some(was)
                if self.cfg.failsafe_hold
                    && self.flavour == Flavour::Px4
                    && was as i32 != failsafe::PX4_HOLD =>
            {
                self.params_job = Some(ParamsJob::Writing {
                    name: "COM_OBL_RC_ACT",
                    value: failsafe::PX4_HOLD as f32,
                    was,
                    next_at: now,
                    attempts: 0,
                });
            }
            _ => {
                self.params_job = None;
                self.report_params();
            }
        }
    }

    fn report_params(&mut self) {
        let missing = failsafe::loss_params(self.flavour)
            .iter()
            .copied()
            .filter(|w| !self.params.contains_key(*w))
            .collect();
        self.events.push_back(Event::LossParams {
            values: self.params.clone(),
            missing,
        });
    }

    fn run_params(&mut self, now: Duration) {
        let to = self.target();
        match self.params_job.clone() {
            Some(ParamsJob::Reading { attempts, .. }) if attempts >= PARAM_ATTEMPTS => self.params_read(now),
            Some(ParamsJob::Reading { attempts, .. }) => {
                for name in failsafe::loss_params(self.flavour) {
                    if !self.params.contains_key(*name) {
                        self.outbox.push_back(MavMessage::PARAM_REQUEST_READ(
                            mavlink::dialects::common::PARAM_REQUEST_READ_DATA {
                                param_index: -1,
                                target_system: to.0,
                                target_component: to.1,
                                param_id: (*name).into(),
                            },
                        ));
                    }
                }
                self.params_job = Some(ParamsJob::Reading {
                    next_at: now + PARAM_RETRY,
                    attempts: attempts + 1,
                });
            }
            Some(ParamsJob::Writing {
                name,
                value,
                attempts,
                ..
            }) if attempts >= PARAM_ATTEMPTS => {
                self.events.push_back(Event::ParamChanged {
                    what: format!("{name} not set: no echo after {attempts} writes (asked {value})"),
                    ok: false,
                });
                self.params_job = None;
                self.report_params();
            }
            Some(ParamsJob::Writing {
                name,
                value,
                was,
                attempts,
                ..
            }) => {
                let int32 = failsafe::px4_int32(name);
                self.outbox
                    .push_back(MavMessage::PARAM_SET(mavlink::dialects::common::PARAM_SET_DATA {
                        // PX4 takes an INT32's bits from the float.
                        param_value: if int32 {
                            f32::from_le_bytes((value as i32).to_le_bytes())
                        } else {
                            value
                        },
                        target_system: to.0,
                        target_component: to.1,
                        param_id: name.into(),
                        param_type: if int32 {
                            mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_INT32
                        } else {
                            mavlink::dialects::common::MavParamType::MAV_PARAM_TYPE_REAL32
                        },
                    }));
                self.params_job = Some(ParamsJob::Writing {
                    name,
                    value,
                    was,
                    next_at: now + PARAM_RETRY,
                    attempts: attempts + 1,
                });
            }
            None => {}
        }
    }

    fn on_origin(&mut self, m: &GPS_GLOBAL_ORIGIN_DATA) {
        if self.cfg.placement != Placement::ByOrigin {
            return;
        }
        match GeoPoint::from_message(m) {
            Ok(origin) if self.origin != Some(origin) => {
                self.origin = Some(origin);
                self.events.push_back(Event::Origin { origin });
            }
            Ok(_) => {}
            // An unbelievable origin is no origin: the next request may bring a good one.
            Err(_) => {}
        }
    }

    /// The flavour a HEARTBEAT's `autopilot` field names; the configured one for others.
    fn flavour_of(&self, autopilot: MavAutopilot) -> Flavour {
        match autopilot {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Flavour::ArduPlane,
            MavAutopilot::MAV_AUTOPILOT_PX4 => Flavour::Px4,
            _ => self.cfg.flavour,
        }
    }

    /// Whether an autopilot HEARTBEAT is one its autopilot could send: a mode word its
    /// flavour encodes and, once discovered, the same autopilot and vehicle type. A real
    /// autopilot never changes either in flight, so a contradiction is a forgery or a
    /// corrupt frame, and obeying it would release the vehicle for nothing. A well-formed
    /// forgery (a plausible mode) cannot be told apart on an unsigned link.
    fn plausible(&self, h: &HEARTBEAT_DATA) -> bool {
        let flavour = match self.autopilot {
            Some((a, t)) if a != h.autopilot || t != h.mavtype => return false,
            Some(_) => self.flavour,
            None => self.flavour_of(h.autopilot),
        };
        flavour.is_valid_heartbeat_mode(h.base_mode.bits(), h.custom_mode)
    }

    /// A TIMESYNC reply (tc1 ≠ 0) to one of ours measures the round trip; a request from the
    /// vehicle (tc1 = 0) is answered, as a companion computer does for PX4.
    fn timesync(&mut self, now: Duration, t: &TIMESYNC_DATA) {
        let now_ns = i64::try_from(now.as_nanos()).unwrap_or(i64::MAX);
        if t.tc1 == 0 {
            if self.cfg.commanded {
                self.outbox.push_back(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: now_ns,
                    ts1: t.ts1,
                    target_system: self.cfg.target_system,
                    target_component: self.component_id,
                }));
            }
            return;
        }
        let Ok(sent_ns) = u64::try_from(t.ts1) else {
            return;
        };
        let Some(rtt) = now.checked_sub(Duration::from_nanos(sent_ns)) else {
            return;
        };
        if rtt > MAX_RTT {
            return;
        }
        self.rtt = Some(match self.rtt {
            Some(old) => (old * 7 + rtt) / 8,
            None => rtt,
        });
    }

    fn heard(&mut self, now: Duration) {
        self.last_heard_at = Some(now);
        if self.link_lost {
            self.link_lost = false;
            self.events.push_back(Event::LinkRestored);
        }
    }

    /// The first HEARTBEAT from the target system's autopilot: it is heard from, and its
    /// component and flavour are fixed.
    fn discover(&mut self, now: Duration, component_id: u8, autopilot: MavAutopilot, mavtype: MavType) {
        self.heard(now);
        self.component_id = component_id;
        self.flavour = self.flavour_of(autopilot);
        self.autopilot = Some((autopilot, mavtype));
        self.events.push_back(Event::Discovered {
            component_id,
            flavour: self.flavour,
        });
        if !self.cfg.commanded {
            self.phase = Phase::Listening;
            return;
        }
        self.phase = Phase::Streaming;
        self.start_setup(now);
    }

    /// The setup requests (stream rates, AUTOPILOT_VERSION) and TIMESYNC, from `now`.
    fn start_setup(&mut self, now: Duration) {
        self.next_timesync_at = Some(now);
        let to = self.target();
        let telemetry = Interval::of_rate_hz(self.cfg.telemetry_rate_hz);
        let mut commands = vec![
            command::set_message_interval(to, LOCAL_POSITION_NED_DATA::ID, telemetry),
            command::set_message_interval(to, SYSTEM_TIME_DATA::ID, Interval::of_rate_hz(1.0)),
            command::request_message(to, AUTOPILOT_VERSION_DATA::ID),
        ];
        if self.cfg.quiet_streams {
            let off = UNUSED_STREAM_IDS.map(|id| command::set_message_interval(to, id, Interval::Disabled));
            commands.extend(off);
        }
        self.setup = commands.into_iter().map(|c| Pending::new(now, c)).collect();
        if self.cfg.placement == Placement::ByOrigin {
            self.next_origin_request_at = Some(now);
        }
        if self.params_job.is_none() && self.params.is_empty() {
            self.params_job = Some(ParamsJob::Reading {
                next_at: now,
                attempts: 0,
            });
        }
    }

    /// A confirmed reboot: the vehicle is new to the session. Its telemetry is decoded
    /// afresh and its stream rates asked for again (a boot forgets them); one the session
    /// flew, was about to fly, or had given up on goes back through the whole handshake
    /// (PX4's pre-stream first). One released stays released: a reboot never takes back a
    /// vehicle its pilot (or its failsafe) took. Listening, shutting down and closed
    /// sessions only decode afresh.
    fn rebooted(&mut self, now: Duration, old_ms: u32, new_ms: u32) {
        self.events.push_back(Event::Rebooted { old_ms, new_ms });
        self.decoder = TelemetryDecoder::default();
        // A new boot may have a new origin (a new fix, or a new field): unplaced until
        // it reports one.
        if self.cfg.placement == Placement::ByOrigin {
            self.origin = None;
            self.placed = None;
        }
        if let Some((mode, _)) = self.pending_mode.take() {
            self.mode = mode;
        }
        if !self.cfg.commanded {
            return;
        }
        if matches!(
            self.phase,
            Phase::Streaming | Phase::Engaging | Phase::Engaged | Phase::Failed
        ) {
            self.restart_handshake();
            self.start_setup(now);
        }
    }

    fn mode_command(&self, mode: Mode) -> COMMAND_LONG_DATA {
        command::set_mode(self.target(), self.flavour, mode)
    }

    fn on_mode(&mut self, mode: Option<Mode>) {
        self.mode = mode;
        let external = mode == Some(Mode::External);
        match self.phase {
            Phase::Streaming if external && self.stream_since.is_some() => self.engaged(),
            Phase::Engaging if external => self.engaged(),
            Phase::Engaged if !external => {
                let will_reengage = self.cfg.reengage;
                self.events.push_back(Event::Released { mode, will_reengage });
                if will_reengage {
                    self.restart_handshake();
                } else {
                    self.phase = Phase::Released;
                }
            }
            Phase::ShuttingDown if !external => self.close(true),
            _ => {}
        }
    }

    fn engaged(&mut self) {
        self.phase = Phase::Engaged;
        self.ever_engaged = true;
        self.accepted = false;
        self.next_engage_at = None;
        self.events.push_back(Event::Engaged {
            attempts: self.engage_attempts,
        });
    }

    fn ack(&mut self, now: Duration, a: &COMMAND_ACK_DATA) {
        let accepted = a.result == MavResult::MAV_RESULT_ACCEPTED;
        match a.command {
            MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_REQUEST_MESSAGE => {
                // An ACK does not say which message it was for: settle the oldest pending
                // request of that command.
                if let Some(k) = self.setup.iter().position(|p| p.command.command == a.command) {
                    if a.command == MavCmd::MAV_CMD_REQUEST_MESSAGE && accepted {
                        return; // done when AUTOPILOT_VERSION itself arrives
                    }
                    let p = self.setup.remove(k);
                    if !accepted {
                        self.events.push_back(Event::SetupFailed {
                            command: p.command.command,
                        });
                    }
                }
            }
            MavCmd::MAV_CMD_DO_SET_MODE => match self.phase {
                Phase::ShuttingDown if accepted => self.close(true),
                // An acceptance still waits for HEARTBEAT, which comes at 1 Hz: give it that
                // long before asking again. A refusal waits for the next backoff slot.
                Phase::Engaging if accepted => {
                    self.next_engage_at = self.next_engage_at.map(|t| t.max(now + ACCEPTED_CONFIRM_WAIT));
                    if !self.accepted {
                        self.accepted = true;
                        self.events.push_back(Event::ModeAccepted);
                    }
                }
                _ => {}
            },
            _ => {}
        }
    }

    fn close(&mut self, acknowledged: bool) {
        self.phase = Phase::Closed;
        self.shutdown_deadline = None;
        self.next_hold_at = None;
        self.events.push_back(Event::Closed { acknowledged });
    }

    /// Offers the setpoint computed from the own sample stamped `time_boot_ms`. It is sent
    /// only while [`Session::commanding`]; returns whether it was.
    pub fn submit_setpoint(&mut self, now: Duration, time_boot_ms: u32, sp: &AttitudeSetpoint) -> bool {
        let finite = [sp.roll_rad, sp.pitch_rad, sp.yaw_rad, sp.thrust]
            .iter()
            .all(|x| x.is_finite());
        if !self.commanding() || !finite {
            self.stats.setpoints_withheld += 1;
            return false;
        }
        if self
            .last_setpoint_at
            .is_none_or(|last| now.saturating_sub(last) > MAX_STREAM_GAP)
        {
            self.stream_since = Some(now);
        }
        self.last_setpoint_at = Some(now);
        let (system, component) = self.target();
        self.outbox
            .push_back(MavMessage::SET_ATTITUDE_TARGET(setpoint::encode(
                sp,
                self.flavour,
                system,
                component,
                time_boot_ms,
            )));
        self.stats.setpoints_sent += 1;
        true
    }

    /// Starts shutdown: an engaged (or engaging) vehicle is asked to hold; any other is
    /// closed at once, untouched.
    pub fn begin_shutdown(&mut self, now: Duration) {
        self.begin_release(now, Mode::Hold);
    }

    /// [`Session::begin_shutdown`], handing the vehicle to `mode` (hold or RTL) instead
    /// of hold: the envelope guard's action.
    pub fn begin_release(&mut self, now: Duration, mode: Mode) {
        if self.phase != Phase::ShuttingDown {
            self.release_mode = mode;
        }
        match self.phase {
            Phase::Engaged | Phase::Engaging => {
                self.phase = Phase::ShuttingDown;
                self.shutdown_deadline = Some(now + self.cfg.shutdown_timeout);
                self.next_hold_at = Some(now);
                self.handle_timeout(now);
            }
            Phase::ShuttingDown | Phase::Closed => {}
            _ => self.close(true),
        }
    }

    /// Runs every timer that is due at `now`.
    pub fn handle_timeout(&mut self, now: Duration) {
        // One list of timers, read here and by `poll_timeout`: each fires once if due, in
        // this order, and a timer's firing can disarm those after it (a lost link stops
        // setup and TIMESYNC; a closed session holds no more).
        for timer in TIMERS {
            if self.deadline(timer).is_some_and(|d| now >= d) {
                self.fire(timer, now);
            }
        }
    }

    /// When `timer` fires, if it is armed.
    fn deadline(&self, timer: Timer) -> Option<Duration> {
        let commanded = self.cfg.commanded;
        match timer {
            Timer::LinkLoss if !self.link_lost => self.last_heard_at.map(|t| t + self.cfg.heartbeat_timeout),
            Timer::OwnStale if !self.own_stale => self.last_sample_at.map(|t| t + self.cfg.own_stale_after),
            Timer::Setup if commanded && !self.link_lost => self.setup.iter().map(|p| p.next_at).min(),
            Timer::Timesync
                if commanded
                    && !self.link_lost
                    && matches!(self.phase, Phase::Streaming | Phase::Engaging | Phase::Engaged) =>
            {
                self.next_timesync_at
            }
            // A vehicle not yet allowed to engage (it joins later) has no engagement
            // deadline, or the deadline would stay due while it is held.
            Timer::Engage
                if commanded
                    && self.phase == Phase::Streaming
                    && self.commanding()
                    && self.engage_allowed =>
            {
                self.stream_since.map(|s| s + self.prestream())
            }
            Timer::EngageRetry if commanded && self.phase == Phase::Engaging => self.next_engage_at,
            Timer::ShutdownDeadline if commanded && self.phase == Phase::ShuttingDown => {
                self.shutdown_deadline
            }
            Timer::HoldRetry if commanded && self.phase == Phase::ShuttingDown => self.next_hold_at,
            Timer::PendingMode => self.pending_mode.map(|(_, at)| at + REBOOT_VERDICT_WAIT),
            // Armed until it has fired once, whatever the phase: a vehicle it finds heard
            // and waiting to join is judged then, and never again when it joins later.
            Timer::Discovery if commanded && !self.discovery_judged => self.cfg.discovery_timeout,
            // After AUTOPILOT_VERSION's request is settled: an ACK does not say which
            // message it was for, and a refusal of this one must not settle that one.
            Timer::Origin
                if commanded
                    && !self.link_lost
                    && matches!(self.phase, Phase::Streaming | Phase::Engaging | Phase::Engaged)
                    && !self
                        .setup
                        .iter()
                        .any(|p| p.command.command == MavCmd::MAV_CMD_REQUEST_MESSAGE) =>
            {
                self.next_origin_request_at
            }
            Timer::Params
                if commanded
                    && !self.link_lost
                    && matches!(self.phase, Phase::Streaming | Phase::Engaging | Phase::Engaged) =>
            {
                match &self.params_job {
                    Some(ParamsJob::Reading { next_at, .. } | ParamsJob::Writing { next_at, .. }) => {
                        Some(*next_at)
                    }
                    None => None,
                }
            }
            _ => None,
        }
    }

    fn fire(&mut self, timer: Timer, now: Duration) {
        match timer {
            Timer::LinkLoss => {
                self.link_lost = true;
                self.events.push_back(Event::LinkLost);
            }
            Timer::OwnStale => {
                self.own_stale = true;
                self.events.push_back(Event::OwnTelemetryStale);
            }
            Timer::Setup => self.run_setup(now),
            Timer::Timesync => {
                self.next_timesync_at = Some(now + TIMESYNC_PERIOD);
                self.outbox.push_back(MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: 0,
                    ts1: i64::try_from(now.as_nanos()).unwrap_or(i64::MAX),
                    target_system: self.cfg.target_system,
                    target_component: self.component_id,
                }));
            }
            Timer::Engage => self.request_engage(now),
            Timer::EngageRetry => {
                if self.engage_attempts >= self.cfg.max_engage_attempts {
                    self.phase = Phase::Failed;
                    self.next_engage_at = None;
                    self.events.push_back(Event::EngageFailed);
                } else if self.commanding() {
                    self.request_engage(now);
                } else {
                    // The stream broke (stale telemetry or link): start the handshake over.
                    self.accepted = false;
                    self.phase = Phase::Streaming;
                    self.stream_since = None;
                    self.last_setpoint_at = None;
                    self.next_engage_at = None;
                }
            }
            Timer::ShutdownDeadline => self.close(false),
            Timer::Discovery => {
                self.discovery_judged = true;
                if self.awaits_discovery() {
                    let why = self.not_engaged_reason(now);
                    self.phase = Phase::Failed;
                    self.next_engage_at = None;
                    self.events.push_back(Event::NotEngaged { why });
                }
            }
            Timer::PendingMode => {
                if let Some((mode, _)) = self.pending_mode.take() {
                    self.on_mode(mode);
                }
            }
            Timer::Params => self.run_params(now),
            Timer::Origin => {
                self.origin_requests += 1;
                self.outbox
                    .push_back(MavMessage::COMMAND_LONG(command::request_message(
                        self.target(),
                        GPS_GLOBAL_ORIGIN_DATA::ID,
                    )));
                let wait = if self.origin.is_some() {
                    ORIGIN_REFRESH
                } else {
                    ORIGIN_RETRY
                };
                self.next_origin_request_at = Some(now + wait);
            }
            Timer::HoldRetry => {
                let mut hold = self.mode_command(self.release_mode);
                hold.confirmation = self.hold_attempts.min(255) as u8;
                self.hold_attempts += 1;
                self.outbox.push_back(MavMessage::COMMAND_LONG(hold));
                self.next_hold_at = Some(now + self.cfg.shutdown_retry);
            }
        }
    }

    fn prestream(&self) -> Duration {
        match self.flavour {
            Flavour::Px4 => self.cfg.prestream,
            Flavour::ArduPlane => Duration::ZERO,
        }
    }

    fn request_engage(&mut self, now: Duration) {
        self.accepted = false;
        self.engage_attempts += 1;
        self.stats.engage_requests += 1;
        let mut cmd = self.mode_command(Mode::External);
        cmd.confirmation = (self.engage_attempts - 1).min(255) as u8;
        self.outbox.push_back(MavMessage::COMMAND_LONG(cmd));
        self.phase = Phase::Engaging;
        self.next_engage_at = Some(now + self.cfg.backoff(self.engage_attempts));
        self.events.push_back(Event::EngageRequested {
            attempt: self.engage_attempts,
        });
    }

    fn run_setup(&mut self, now: Duration) {
        let mut k = 0;
        while k < self.setup.len() {
            let p = &mut self.setup[k];
            if now < p.next_at || self.link_lost {
                k += 1;
                continue;
            }
            if p.attempts >= SETUP_ATTEMPTS {
                let command = p.command.command;
                self.setup.remove(k);
                self.events.push_back(Event::SetupFailed { command });
                continue;
            }
            let mut cmd = p.command.clone();
            cmd.confirmation = p.attempts.min(255) as u8;
            p.attempts += 1;
            p.next_at = now + SETUP_RETRY;
            self.outbox.push_back(MavMessage::COMMAND_LONG(cmd));
            k += 1;
        }
    }

    /// Whether the discovery deadline gives the vehicle up: not heard, or (allowed to
    /// engage) heard and trying but never engaged. One that failed, was released or is
    /// shutting down has its own account already; one heard and waiting to join passes.
    fn awaits_discovery(&self) -> bool {
        !self.ever_engaged
            && match self.phase {
                Phase::Searching => true,
                Phase::Streaming | Phase::Engaging => self.engage_allowed,
                _ => false,
            }
    }

    /// Why the vehicle was not engaged by `now`: what was heard of it decides.
    fn not_engaged_reason(&self, now: Duration) -> NotEngaged {
        let r = self.refusals;
        if self.phase != Phase::Searching && self.origin.is_none() && self.placed.is_none() {
            NotEngaged::NoOrigin {
                requests: self.origin_requests,
            }
        } else if let (true, Some(Err(why))) = (self.phase != Phase::Searching, self.placed) {
            NotEngaged::OriginRefused { why }
        } else if self.phase != Phase::Searching {
            NotEngaged::NeverEngaged {
                phase: self.phase,
                attempts: self.engage_attempts,
            }
        } else if r.bad_signature > 0 {
            NotEngaged::WrongKey {
                frames: r.bad_signature,
            }
        } else if r.replayed > 0 {
            NotEngaged::Replayed { frames: r.replayed }
        } else if r.unsigned > 0 {
            NotEngaged::Unsigned { frames: r.unsigned }
        } else {
            NotEngaged::NotHeard {
                after_s: now.as_secs_f64(),
            }
        }
    }

    /// A frame of this vehicle's system that the link's signing refused, counted for the
    /// discovery deadline's reason; it changes nothing else.
    pub fn refused(&mut self, rejection: skein_protocol::signing::Rejection) {
        use skein_protocol::signing::Rejection;
        let r = &mut self.refusals;
        match rejection {
            Rejection::Unsigned => r.unsigned += 1,
            Rejection::BadSignature => r.bad_signature += 1,
            Rejection::Replay | Rejection::Stale => r.replayed += 1,
        }
    }

    /// Whether it was ever under external control in this session.
    pub fn ever_engaged(&self) -> bool {
        self.ever_engaged
    }

    /// The next message to send to the vehicle.
    pub fn poll_transmit(&mut self) -> Option<MavMessage> {
        self.outbox.pop_front()
    }

    pub fn poll_event(&mut self) -> Option<Event> {
        self.events.pop_front()
    }

    /// When [`Session::handle_timeout`] next has something to do.
    pub fn poll_timeout(&self) -> Option<Duration> {
        TIMERS.into_iter().filter_map(|t| self.deadline(t)).min()
    }
}
