//! The bridge's fleet core, sans-IO: every slot's session and controller, the routing of
//! frames to slots, the neighbour table and the mission clock. The tokio service feeds it
//! frames and ticks and sends what it emits; tests drive it with simulated time.
//!
//! Control is event-driven (ARCHITECTURE.md, "Data flow"): each validated own-state sample
//! of slot i runs one controller step, with dt from the vehicle's own time stamps and the
//! reference evaluated at the sample's mission time. Before the vehicle confirms external
//! control the step is a *preview* on a copy of the controller, so its setpoint streams
//! (PX4's pre-stream) while its adaptive states wait for the vehicle to actually obey.
//!
//! Routing: slots are keyed by (link, sysid). The first source that speaks for a key owns
//! it; another source claiming the same sysid on that link is refused and counted (a
//! duplicate sysid), until the owner's link is declared lost.

use std::collections::{BTreeSet, HashMap, VecDeque};
use std::time::Duration;

use mavlink::dialects::common::{MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA};
use mavlink::MavHeader;
use skein_protocol::codec::RawFrame;
use skein_protocol::mode::Mode;
use skein_protocol::setpoint::AttitudeSetpoint;
use skein_sitl::aircraft::{acceleration_neu, Airframe, WindAxes};
use skein_sitl::mapping::{force_to_setpoint, AirframeLimits, FlightPath};

use crate::trim::TrimEstimator;

use super::clock::MissionClock;
use super::view::{CommandView, EdgeView, FleetView, OperatorAction, Refusal, VehicleView};
use crate::control::exchange::{ExchangePolicy, Gathered, NeighbourTable, Published};
use crate::control::factory;
use crate::control::safety::{self, Activity, Grid, Heard, SafetyConfig};
use crate::control::{
    ControlOutput, Controller, Estimates, Graph, NeighbourErrors, Plan, StepInput, TrackingErrors, Vec3,
};
use crate::guard::{Breach, Guard};
use crate::link::failsafe::{self, LossPlan};
use crate::link::origin::{GeoPoint, MAX_ORIGIN_DISTANCE_M};
use crate::link::{Event, Phase, Session, SessionConfig};
use crate::mission::{Program, Side, Step};
use crate::scenario::Scenario;
use skein_protocol::connection::Connection;

/// Index of a transport.
pub type LinkId = usize;
/// A source on a link (a UDP address or a TCP client), numbered by the transport.
pub type PeerId = u64;

/// Controller steps use dt from the vehicle's time stamps, clamped to this range, s: a
/// repeated stamp cannot divide by zero, and a gap cannot make one giant Euler step.
const DT_RANGE_S: (f64, f64) = (1.0e-4, 0.1);
const HEARTBEAT_PERIOD: Duration = Duration::from_secs(1);
/// Bridge time allowed past the sessions' own shutdown bound before the core says it is
/// done, whatever state they are in.
pub const SHUTDOWN_GRACE: Duration = Duration::from_millis(250);
/// How long a session that is still due after running waits before it runs again.
const TIMER_FLOOR: Duration = Duration::from_millis(1);
/// The longest flight-path prediction the mapping makes, s.
const MAX_PREDICTION_S: f64 = 0.3;

/// A message for a transport to send, under the bridge's own header.
#[derive(Debug, Clone, PartialEq)]
pub struct Outgoing {
    pub link: LinkId,
    /// The peer to send to; `None` for every peer on the link (heartbeats).
    pub peer: Option<PeerId>,
    pub message: MavMessage,
}

/// Which vehicles this core knows, and which of them it commands.
#[derive(Debug, Clone, PartialEq)]
pub struct SlotSpec {
    pub link: LinkId,
    pub system_id: u8,
    pub commanded: bool,
}

/// One controller step, for the trace.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepRecord {
    pub slot: usize,
    /// Mission time of the sample, s.
    pub t_s: f64,
    pub time_boot_ms: u32,
    pub pos_neu_m: Vec3,
    /// The sample's velocity, NEU m/s (the report carries the position to its instants).
    pub vel_neu_mps: Vec3,
    pub output: ControlOutput,
    pub estimates: Estimates,
    pub setpoint: AttitudeSetpoint,
    /// Whether the step advanced the controller (engaged) or only previewed it.
    pub committed: bool,
    pub sent: bool,
    pub neighbours: Gathered,
    /// The vehicle's mode from its latest HEARTBEAT, if any.
    pub mode: Option<Mode>,
    /// What the safety filter did at this step.
    pub safety: Activity,
}

/// Counters of what the core refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CoreStats {
    /// Frames from a (link, sysid) that is no slot and no ground station.
    pub unknown_system: u64,
    /// Frames from ground stations heard on a vehicle's link: PX4 forwards its GCS link's
    /// traffic (QGroundControl's HEARTBEAT and commands) onto the offboard link. Heard, not
    /// noise.
    pub ground_station_frames: u64,
    /// Frames claiming a slot's sysid from a second source.
    pub duplicate_system: u64,
    /// Controller steps that produced a non-finite force and were withheld.
    pub non_finite_steps: u64,
    /// Sessions still due right after running their timers (re-run a millisecond later).
    pub timer_stalls: u64,
    /// Own-state samples skipped because a newer one of the same vehicle came in the same
    /// batch ([`Core::handle_frames`]).
    pub coalesced: u64,
    /// Vehicles the envelope guard released.
    pub guard_trips: u64,
    /// Controller steps the safety filter judged, and the wall time it took in them
    /// (the grid's rebuilds included), ns.
    pub safety_steps: u64,
    pub safety_ns: u64,
}

/// One frame as it arrived: on `link`, from `peer`, with its bytes as received.
#[derive(Debug, Clone)]
pub struct Frame {
    pub link: LinkId,
    pub peer: PeerId,
    pub header: MavHeader,
    pub message: MavMessage,
    pub raw: RawFrame,
    /// Signed with the link's key (or signing is off). An unsigned frame that the signing
    /// policy let through (a HEARTBEAT) proves the link alive and nothing more.
    pub authenticated: bool,
}

/// What a status line shows of a slot.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlotStatus {
    pub phase: Phase,
    pub mode: Option<Mode>,
    pub link_lost: bool,
    pub own_stale: bool,
    pub last_t_s: Option<f64>,
    pub e1_m: Option<f64>,
    pub neighbours_used: usize,
    pub neighbours_dropped: usize,
}

struct Slot {
    spec: SlotSpec,
    session: Session,
    /// `None` for a slot only listened to.
    controller: Option<Controller>,
    peer: Option<PeerId>,
    prev_time_boot_ms: Option<u32>,
    /// Time-base stamp of the latest sample, µs.
    last_stamp_us: Option<i64>,
    axes: WindAxes,
    last: Option<StepRecord>,
    neighbour_buf: Vec<NeighbourErrors>,
    /// A non-finite controller state: the slot is never commanded again.
    faulted: bool,
    /// It left the formation (a mission event): held, and no longer a neighbour.
    left: bool,
    /// Its telemetry or link went silent, and no HEARTBEAT has shown external control
    /// since: not a neighbour meanwhile.
    suspect: bool,
    /// The envelope guard, and the breach that ended Skein's command of it, if one did.
    guard: Guard,
    tripped: Option<Breach>,
    /// The online trim of the mapping (`[limits.trim]`), when configured.
    trim: Option<TrimEstimator>,
    /// The operator's last command on it: what, when (bridge time), and whether its
    /// hold was acknowledged (`None` until the session closed).
    command: Option<(OperatorAction, Duration, Option<bool>)>,
    /// The safety filter's shares, kept between steps.
    halves: Vec<safety::HalfSpace>,
    /// What it does if Skein stops, from its parameters (`None`: not read yet).
    loss_plan: Option<LossPlan>,
    /// Where it was when it last entered external control, mission frame.
    entry_neu_m: Option<[f64; 3]>,
}

/// Everything the core needs from a scenario.
#[derive(Debug, Clone)]
pub struct CoreConfig {
    pub slots: Vec<SlotSpec>,
    pub links: usize,
    pub system_id: u8,
    pub component_id: u8,
    pub sessions: Vec<SessionConfig>,
    pub policy: ExchangePolicy,
    pub epoch: crate::scenario::Epoch,
    pub record_steps: bool,
    /// The distributed deployment's relay (`skein fly --only`), if this bridge is one.
    pub relay: Option<RelayRule>,
}

/// What a bridge of the distributed deployment forwards of its own vehicle to the other
/// bridges: every HEARTBEAT, SYSTEM_TIME, LOCAL_POSITION_NED and GPS_GLOBAL_ORIGIN that `system_id` sends on
/// link `from`, byte for byte, over link `via`. A router on the companion computer
/// does this in a real deployment; here the bridge does it itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RelayRule {
    pub system_id: u8,
    pub from: LinkId,
    pub via: LinkId,
}

impl RelayRule {
    /// Whether a frame from `system_id` on `link` is one to forward.
    pub fn forwards(&self, link: LinkId, header: &MavHeader, message: &MavMessage) -> bool {
        link == self.from
            && header.system_id == u32::from(self.system_id)
            && matches!(
                message,
                MavMessage::HEARTBEAT(_)
                    | MavMessage::SYSTEM_TIME(_)
                    | MavMessage::LOCAL_POSITION_NED(_)
                    | MavMessage::GPS_GLOBAL_ORIGIN(_)
            )
    }
}

/// A frame to forward byte for byte as it was received (a signed frame keeps its
/// signature), over link `via`.
#[derive(Debug, Clone)]
pub struct Relayed {
    pub via: LinkId,
    pub raw: RawFrame,
}

/// Where an operator's command stands, from the session it acted on: a hold or RTL is
/// done when the autopilot acknowledged it (or reported the mode), an engagement when the
/// vehicle is engaged.
fn command_state(action: OperatorAction, phase: Phase, acknowledged: Option<bool>) -> &'static str {
    match (action, phase, acknowledged) {
        (OperatorAction::Engage, Phase::Engaged, _) => "done",
        (OperatorAction::Engage, Phase::Failed, _) => "failed: never took external control",
        (OperatorAction::Engage, Phase::Streaming | Phase::Engaging, _) => "pending",
        (OperatorAction::Engage, _, _) => "superseded",
        (_, _, Some(true)) => "acknowledged",
        (_, _, Some(false)) => "failed: no acknowledgement within the shutdown bound",
        (_, Phase::ShuttingDown, None) => "pending",
        (_, _, None) => "superseded",
    }
}

/// Drops every LOCAL_POSITION_NED of `frames` that a later one of the same (link, source,
/// sysid, authentication) supersedes; returns how many. Everything else keeps its order.
/// `handle_frames` refuses a second source's claims before this; the source stays in the
/// key for the frames it cannot refuse yet (a batch before any owner is known, or while the
/// owner's link is lost), so that none of them supersedes another source's sample.
fn coalesce(frames: &mut Vec<Frame>) -> u64 {
    let key = |f: &Frame| {
        matches!(f.message, MavMessage::LOCAL_POSITION_NED(_)).then_some((
            f.link,
            f.peer,
            f.header.system_id,
            f.authenticated,
        ))
    };
    // A wake-up usually brings one frame: nothing to coalesce, nothing to allocate.
    if frames.len() < 2 {
        return 0;
    }
    let mut counts: HashMap<(LinkId, PeerId, u32, bool), usize> = HashMap::new();
    for f in frames.iter() {
        if let Some(k) = key(f) {
            *counts.entry(k).or_insert(0) += 1;
        }
    }
    if counts.values().all(|&c| c == 1) {
        return 0;
    }
    let before = frames.len();
    frames.retain(|f| match key(f) {
        Some(k) => {
            let left = counts.get_mut(&k).expect("counted");
            *left -= 1;
            *left == 0
        }
        None => true,
    });
    (before - frames.len()) as u64
}

/// When a run ends on its own.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct RunEnd {
    mission_s: Option<f64>,
    bridge: Option<Duration>,
}

/// One deadline per session, kept in a min-heap so that the core finds the due sessions
/// without looking at the others. A session's deadline mostly moves *later* (each frame
/// heard pushes its link timeout on); such a move is only recorded, and the heap entry
/// is put back at the new time when it comes due, so the heap holds about one entry per
/// session however fast frames arrive.
#[derive(Debug, Clone)]
struct Timers {
    heap: std::collections::BinaryHeap<std::cmp::Reverse<(Duration, usize)>>,
    /// Each session's current deadline.
    deadline: Vec<Option<Duration>>,
    /// The time of each session's live heap entry (older entries are stale).
    queued: Vec<Option<Duration>>,
}

impl Timers {
    fn new(n: usize) -> Self {
        Self {
            heap: std::collections::BinaryHeap::with_capacity(n),
            deadline: vec![None; n],
            queued: vec![None; n],
        }
    }

    fn deadline(&self, k: usize) -> Option<Duration> {
        self.deadline[k]
    }

    /// Session `k`'s deadline is now `at`.
    fn schedule(&mut self, k: usize, at: Option<Duration>) {
        self.deadline[k] = at;
        if let Some(t) = at {
            if self.queued[k].is_none_or(|q| t < q) {
                self.queued[k] = Some(t);
                self.heap.push(std::cmp::Reverse((t, k)));
            }
        }
    }

    /// The earliest live entry (it may be a deadline that has since moved later: waking
    /// for it early is harmless).
    fn next(&self) -> Option<Duration> {
        self.heap.peek().map(|std::cmp::Reverse((t, _))| *t)
    }

    /// A session whose deadline has come by `now`, if any; call until `None`.
    fn pop_due(&mut self, now: Duration) -> Option<usize> {
        while let Some(&std::cmp::Reverse((t, k))) = self.heap.peek() {
            if t > now {
                return None;
            }
            self.heap.pop();
            if self.queued[k] != Some(t) {
                continue; // superseded by an earlier entry
            }
            self.queued[k] = None;
            match self.deadline[k] {
                Some(d) if d <= now => return Some(k),
                // Moved later since it was queued: queue it at its time now.
                Some(d) => {
                    self.queued[k] = Some(d);
                    self.heap.push(std::cmp::Reverse((d, k)));
                }
                None => {}
            }
        }
        None
    }

    /// Heap entries, live and stale (bounded: about one per session).
    fn entries(&self) -> usize {
        self.heap.len()
    }
}

/// Which slot flies (link, sysid): a table per link indexed by sysid, since every frame
/// is looked up (several times) and links are few.
#[derive(Debug, Clone, Default)]
struct Routes {
    by_link: Vec<[Option<u32>; 256]>,
}

impl Routes {
    /// Slot k is `keys[k]` (validation refuses a key named twice; the last would win).
    fn new(keys: impl Iterator<Item = (LinkId, u8)>) -> Self {
        let mut r = Self::default();
        for (k, (link, sysid)) in keys.enumerate() {
            if r.by_link.len() <= link {
                r.by_link.resize(link + 1, [None; 256]);
            }
            r.by_link[link][usize::from(sysid)] = Some(k as u32);
        }
        r
    }

    fn get(&self, link: LinkId, sysid: u8) -> Option<usize> {
        self.by_link.get(link)?[usize::from(sysid)].map(|k| k as usize)
    }
}

/// The fleet core.
pub struct Core {
    slots: Vec<Slot>,
    /// The (link, sysid) of every ground station heard (a HEARTBEAT of MAV_TYPE_GCS from a
    /// system that is no slot); at most 256 per link.
    ground_stations: BTreeSet<(LinkId, u8)>,
    /// What a guard's breach hands the vehicle to (`[guard] action`).
    guard_release_mode: Mode,
    routes: Routes,
    table: NeighbourTable,
    graph: Graph,
    plan: Plan,
    /// The bridge's steps of the mission (gains, leave, join) still to come.
    program: Program,
    airframe: Airframe,
    limits: AirframeLimits,
    telemetry_period_s: Vec<f64>,
    policy: ExchangePolicy,
    clock: MissionClock,
    links: usize,
    system_id: u8,
    component_id: u8,
    next_heartbeat: Duration,
    /// When shutdown began, bridge time.
    shutdown_since: Option<Duration>,
    /// Every session's next deadline, in one place (see [`Timers`]).
    timers: Timers,
    /// When the run ends on its own: a mission time, and a bridge time.
    end: RunEnd,
    out: VecDeque<Outgoing>,
    relay: Option<RelayRule>,
    relayed: VecDeque<Relayed>,
    events: VecDeque<(usize, Event)>,
    records: Option<Vec<StepRecord>>,
    stats: CoreStats,
    /// The safety filter's settings when it acts (`[safety]`), and every vehicle as last
    /// heard (own telemetry, or a relay's), in mission time.
    safety: Option<SafetyConfig>,
    heard: Vec<Option<Heard>>,
    /// `heard` binned for the filter's search, and when (bridge time) it was binned.
    grid: Grid,
    grid_at: Option<Duration>,
    near: Vec<usize>,
    /// The mission frame's origin, and the slot whose origin it is (`None`: configured,
    /// `[bridge] origin`); unset until the first origin is heard.
    anchor: Option<(GeoPoint, Option<usize>)>,
    /// Groups of slots already warned of as failsafing to one point.
    converging_warned: BTreeSet<Vec<usize>>,
}

impl CoreConfig {
    /// The scenario's bridge: vehicles with the same connection string share one link
    /// (returned in link order). With `only`, that slot alone is commanded and the others
    /// are listened to, as neighbours.
    pub fn for_scenario(s: &Scenario, only: Option<usize>) -> (Self, Vec<Connection>) {
        let mut links: Vec<Connection> = Vec::new();
        let mut slots = Vec::with_capacity(s.vehicles.len());
        for (k, v) in s.vehicles.iter().enumerate() {
            let link = match links.iter().position(|c| *c == v.connection) {
                Some(l) => l,
                None => {
                    links.push(v.connection.clone());
                    links.len() - 1
                }
            };
            slots.push(SlotSpec {
                link,
                system_id: v.system_id,
                commanded: only.is_none_or(|o| o == k),
            });
        }
        let cfg = CoreConfig {
            sessions: slots
                .iter()
                .enumerate()
                .map(|(k, spec)| session_config(s, k, spec.commanded))
                .collect(),
            slots,
            links: links.len(),
            system_id: s.bridge.system_id,
            component_id: s.bridge.component_id,
            policy: ExchangePolicy {
                exchange: s.controller.information_exchange,
                max_age_s: s.bridge.neighbour_max_age_s,
                extrapolate: s.bridge.extrapolate_neighbours,
            },
            epoch: s.bridge.epoch,
            record_steps: true,
            relay: None,
        };
        (cfg, links)
    }
}

/// The session settings `[bridge]` gives vehicle `k`.
pub fn session_config(s: &Scenario, k: usize, commanded: bool) -> SessionConfig {
    let b = &s.bridge;
    let v = &s.vehicles[k];
    let secs = Duration::from_secs_f64;
    SessionConfig {
        target_system: v.system_id,
        flavour: v.flavour,
        commanded,
        telemetry_rate_hz: s.sitl.telemetry_rate_hz,
        quiet_streams: b.quiet_streams,
        own_stale_after: secs(b.own_stale_s),
        heartbeat_timeout: secs(b.heartbeat_timeout_s),
        prestream: secs(b.prestream_s),
        retry_initial: secs(b.retry_initial_s),
        retry_max: secs(b.retry_max_s),
        max_engage_attempts: b.max_engage_attempts,
        reengage: b.reengage,
        hold_engage: s.joins_later(k),
        shutdown_timeout: secs(b.shutdown_timeout_s),
        discovery_timeout: Some(secs(b.discovery_timeout_s)),
        shutdown_retry: Duration::from_millis(500),
        placement: b.frame,
        failsafe_hold: false,
    }
}

/// How often the safety filter's grid is rebuilt, and the margin its cubes have beyond the
/// range: 100 m in 10 ms is 10 km/s, beyond anything that flies.
const GRID_PERIOD: Duration = Duration::from_millis(10);
const GRID_MARGIN_M: f64 = 100.0;

impl Core {
    pub fn new(scenario: &Scenario, cfg: CoreConfig) -> Self {
        let common = scenario.live_common();
        let n = scenario.vehicles.len();
        assert_eq!(cfg.slots.len(), n, "one slot spec per vehicle");
        let envelopes = scenario.guard_envelopes();
        let slots: Vec<Slot> = cfg
            .slots
            .iter()
            .enumerate()
            .map(|(k, spec)| Slot {
                spec: spec.clone(),
                session: Session::new(cfg.sessions[k].clone()),
                controller: spec.commanded.then(|| {
                    let v = &scenario.vehicles[k];
                    factory::controller(&scenario.controller.law, common, v.mass_estimate_kg, v.d_hat0_n)
                }),
                peer: None,
                prev_time_boot_ms: None,
                last_stamp_us: None,
                axes: WindAxes::default(),
                last: None,
                neighbour_buf: Vec::with_capacity(scenario.graph.neighbours(k).len()),
                faulted: false,
                left: false,
                suspect: false,
                guard: Guard::new(envelopes[k]),
                tripped: None,
                trim: scenario
                    .trim
                    .map(|c| TrimEstimator::new(c, scenario.vehicles[k].mass_estimate_kg)),
                command: None,
                halves: Vec::new(),
                loss_plan: None,
                entry_neu_m: None,
            })
            .collect();
        let routes = Routes::new(slots.iter().map(|s| (s.spec.link, s.spec.system_id)));
        // Deadlines a session has before it hears anything (the discovery deadline).
        let mut timers = Timers::new(n);
        for (k, slot) in slots.iter().enumerate() {
            timers.schedule(k, slot.session.poll_timeout());
        }
        Self {
            telemetry_period_s: cfg.sessions.iter().map(|s| 1.0 / s.telemetry_rate_hz).collect(),
            guard_release_mode: scenario.guard.release_mode,
            slots,
            routes,
            table: NeighbourTable::new(n),
            graph: scenario.graph.clone(),
            plan: scenario.plan.clone(),
            program: scenario.program_for(Some(Side::Bridge)),
            airframe: common.airframe,
            limits: scenario.airframe_limits(),
            policy: cfg.policy,
            clock: MissionClock::new(cfg.epoch, n),
            links: cfg.links,
            system_id: cfg.system_id,
            component_id: cfg.component_id,
            next_heartbeat: Duration::ZERO,
            shutdown_since: None,
            timers,
            end: RunEnd::default(),
            out: VecDeque::new(),
            relay: cfg.relay,
            relayed: VecDeque::new(),
            events: VecDeque::new(),
            records: cfg.record_steps.then(Vec::new),
            stats: CoreStats::default(),
            ground_stations: BTreeSet::new(),
            safety: scenario.safety.and_then(|s| s.active()),
            heard: vec![None; n],
            grid: Grid::default(),
            grid_at: None,
            near: Vec::new(),
            anchor: scenario.bridge.origin.map(|o| (o, None)),
            converging_warned: BTreeSet::new(),
        }
    }

    /// Slot `k`'s loss parameters came: its plan, and a warning for any vehicles whose
    /// plans now send them to one point.
    fn judge_loss(
        &mut self,
        k: usize,
        values: &std::collections::BTreeMap<String, f32>,
        missing: &[&'static str],
    ) -> Vec<Event> {
        let flavour = self.slots[k].session.flavour();
        let plan = failsafe::loss_plan(flavour, values, self.system_id).map_err(|why| {
            if missing.is_empty() {
                why
            } else {
                format!("{why} (not answered: {})", missing.join(", "))
            }
        });
        self.slots[k].loss_plan = plan.clone().ok();
        let mut out = vec![Event::Failsafe { plan }];
        out.extend(self.converging_alerts(k));
        out
    }

    /// Alerts for the groups, with slot `k` in them, whose plans would send them to one
    /// point if Skein stopped, each told once.
    fn converging_alerts(&mut self, k: usize) -> Vec<Event> {
        let mut out = Vec::new();
        let plans: Vec<(usize, &LossPlan, failsafe::LossPoints)> = self
            .slots
            .iter()
            .enumerate()
            .filter_map(|(j, s)| {
                let at = failsafe::LossPoints {
                    home_neu_m: s.session.placement().map(|p| [p.x, p.y, p.z]),
                    entry_neu_m: s.entry_neu_m,
                };
                s.loss_plan.as_ref().map(|p| (j, p, at))
            })
            .collect();
        for group in failsafe::converging(&plans) {
            if group.contains(&k) && self.converging_warned.insert(group.clone()) {
                let sysids: Vec<String> = group
                    .iter()
                    .map(|&j| self.slots[j].spec.system_id.to_string())
                    .collect();
                let ardu = matches!(
                    self.slots[k].loss_plan.as_ref().map(|p| &p.action),
                    Some(failsafe::LossAction::LoiterAtEntry { .. })
                );
                let text = if ardu {
                    format!(
                        "if Skein stops, vehicles {} circle the points where they entered GUIDED, close enough \
                         for their circles to cross at one height: ArduPlane has no parameter for another \
                         action; spread the formation's entry, or stop it with a hold (Ctrl-C) rather than a crash",
                        sysids.join(", ")
                    )
                } else {
                    format!(
                        "if Skein stops, vehicles {} all return to one home at one altitude: set their loss \
                         action to hold (`skein fly --failsafe hold`)",
                        sysids.join(", ")
                    )
                };
                out.push(Event::Alert {
                    kind: "failsafe_converges",
                    text,
                });
            }
        }
        out
    }

    /// Slot `k` reported `origin`: it is placed in the mission frame, which the first
    /// origin heard anchors unless `[bridge] origin` did.
    fn place(&mut self, k: usize, origin: GeoPoint) -> Event {
        let (anchor, anchored_by) = *self.anchor.get_or_insert((origin, Some(k)));
        let neu_m = anchor.neu_of(&origin);
        let placed = if neu_m.norm() > MAX_ORIGIN_DISTANCE_M {
            Err("more than 100 km from the mission frame's origin")
        } else {
            Ok(neu_m)
        };
        self.slots[k].session.place(placed);
        Event::Placed {
            origin,
            neu_m: placed.ok(),
            anchored_by: anchored_by.map(|a| self.slots[a].spec.system_id),
        }
    }

    pub fn len(&self) -> usize {
        self.slots.len()
    }
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }
    /// Entries in the timer table, live and stale: about one per session.
    pub fn timer_entries(&self) -> usize {
        self.timers.entries()
    }

    pub fn stats(&self) -> CoreStats {
        self.stats
    }
    pub fn session(&self, k: usize) -> &Session {
        &self.slots[k].session
    }
    pub fn clock(&self) -> &MissionClock {
        &self.clock
    }
    /// The bridge's own header ids.
    pub fn ids(&self) -> (u8, u8) {
        (self.system_id, self.component_id)
    }

    pub fn status(&self, k: usize) -> SlotStatus {
        let s = &self.slots[k];
        SlotStatus {
            phase: s.session.phase(),
            mode: s.session.mode(),
            link_lost: s.session.link_lost(),
            own_stale: s.session.own_stale(),
            last_t_s: s.last.map(|r| r.t_s),
            e1_m: s.last.map(|r| r.output.errors.e1_m.norm()),
            neighbours_used: s.last.map_or(0, |r| r.neighbours.used),
            neighbours_dropped: s.last.map_or(0, |r| r.neighbours.dropped),
        }
    }

    /// The fleet's mission time at bridge time `now`, s, once the mission clock has an
    /// epoch: the mission clock's, which no one vehicle's frames can move
    /// ([`MissionClock`]).
    pub fn mission_time_s(&self, now: Duration) -> Option<f64> {
        self.clock.mission_now_s(now)
    }

    /// A batch of frames that arrived together (a backlog), in order, emptying `frames`.
    /// Own state has latest-value semantics: when the batch holds several
    /// LOCAL_POSITION_NED of one vehicle, only the newest runs a controller step; the
    /// older, already stale, are dropped and counted. Under overload the bridge then does
    /// work per vehicle rather than per message, and never answers old samples while newer
    /// ones wait.
    /// Frames the [`RelayRule`] names are queued for [`Core::poll_relay`] first, every one
    /// of them (a neighbour's bridge coalesces for itself).
    pub fn handle_frames(&mut self, now: Duration, frames: &mut Vec<Frame>) {
        if let Some(r) = self.relay {
            for f in frames
                .iter()
                .filter(|f| r.forwards(f.link, &f.header, &f.message))
            {
                self.relayed.push_back(Relayed {
                    via: r.via,
                    raw: f.raw,
                });
            }
        }
        // A second source's claims are refused before coalescing, so that each is counted
        // as what it is (and none is taken for a newer sample).
        // The same pass, one slot lookup a frame, counts every authenticated frame towards
        // its link's health (coalesced ones too: a superseded sample arrived).
        let before = frames.len();
        frames.retain(|f| {
            let Some(k) = self.slot_of(f.link, &f.header) else {
                return true;
            };
            if self.speaks_for_another_owner(k, f.peer) {
                return false;
            }
            if f.authenticated {
                let sample = matches!(f.message, MavMessage::LOCAL_POSITION_NED(_));
                self.slots[k].session.count_frame(now, &f.header, sample);
            }
            true
        });
        self.stats.duplicate_system += (before - frames.len()) as u64;
        self.stats.coalesced += coalesce(frames);
        for f in frames.drain(..) {
            if f.authenticated {
                self.handle_frame(now, f.link, f.peer, &f.header, &f.message);
            } else {
                self.handle_liveness(now, f.link, &f.header);
            }
        }
    }

    /// A frame on `link` that signing refused: counted against the vehicle whose system it
    /// names (for the discovery deadline's reason), and nothing else. It proves nothing
    /// (anybody can write a header), so it never makes a vehicle heard.
    pub fn handle_refused(
        &mut self,
        link: LinkId,
        header: &MavHeader,
        rejection: skein_protocol::signing::Rejection,
    ) {
        if let Some(k) = self.slot_of(link, header) {
            self.slots[k].session.refused(rejection);
        }
    }

    /// Whether every commanded vehicle has failed (given up at the discovery deadline, or
    /// out of engage attempts) without ever being engaged: the mission has no one to fly.
    fn nothing_left_to_fly(&self) -> bool {
        let mut commanded = self.slots.iter().filter(|s| s.spec.commanded).peekable();
        commanded.peek().is_some()
            && commanded.all(|s| s.session.phase() == Phase::Failed && !s.session.ever_engaged())
    }

    /// An unauthenticated frame (unsigned on a signed link, of a message allowed so): the
    /// vehicle's link is alive, and nothing else changes.
    pub fn handle_liveness(&mut self, now: Duration, link: LinkId, header: &MavHeader) {
        let Some(k) = self.route(link, header) else { return };
        self.slots[k].session.heard_unauthenticated(now, header);
        self.drain_slot(now, k);
    }

    /// The slot whose vehicle `header` names on `link`, if any.
    fn slot_of(&self, link: LinkId, header: &MavHeader) -> Option<usize> {
        u8::try_from(header.system_id)
            .ok()
            .and_then(|sysid| self.routes.get(link, sysid))
    }

    /// [`Core::slot_of`], an unknown system counted.
    fn route(&mut self, link: LinkId, header: &MavHeader) -> Option<usize> {
        let k = self.slot_of(link, header);
        if k.is_none() {
            self.stats.unknown_system += 1;
        }
        k
    }

    /// A frame of no slot: a ground station's (its HEARTBEAT says MAV_TYPE_GCS, and then
    /// whatever else it sends) or an unknown system's, counted apart.
    fn unrouted(&mut self, link: LinkId, header: &MavHeader, message: &MavMessage) {
        let sysid = u8::try_from(header.system_id).ok();
        let station = matches!(message, MavMessage::HEARTBEAT(h) if h.mavtype == MavType::MAV_TYPE_GCS);
        match sysid {
            Some(id) if station => {
                self.ground_stations.insert((link, id));
                self.stats.ground_station_frames += 1;
            }
            Some(id) if self.ground_stations.contains(&(link, id)) => {
                self.stats.ground_station_frames += 1;
            }
            _ => self.stats.unknown_system += 1,
        }
    }

    /// Whether `peer` speaks for slot `k` from another source than the one that owns it
    /// (while the owner's link is alive): refused, as a duplicate sysid.
    fn speaks_for_another_owner(&self, k: usize, peer: PeerId) -> bool {
        let s = &self.slots[k];
        s.peer.is_some_and(|owner| owner != peer) && !s.session.link_lost()
    }

    /// One frame that arrived on `link` from `peer`.
    pub fn handle_frame(
        &mut self,
        now: Duration,
        link: LinkId,
        peer: PeerId,
        header: &MavHeader,
        message: &MavMessage,
    ) {
        let Some(k) = self.slot_of(link, header) else {
            self.unrouted(link, header, message);
            return;
        };
        if self.speaks_for_another_owner(k, peer) {
            self.stats.duplicate_system += 1;
            return;
        }
        let slot = &mut self.slots[k];
        slot.peer = Some(peer);
        slot.session.handle_message(now, header, message);
        // After a silence, only a HEARTBEAT showing external control makes the vehicle a
        // neighbour again: its autopilot may have failed safe into hold meanwhile.
        if matches!(message, MavMessage::HEARTBEAT(_)) && slot.session.mode() == Some(Mode::External) {
            slot.suspect = false;
        }
        self.drain_slot(now, k);
    }

    /// Ends the run on its own once the fleet's mission clock reaches
    /// `mission_s`, or at bridge time `bridge`: the core then begins shutdown itself.
    pub fn end_at(&mut self, mission_s: Option<f64>, bridge: Option<Duration>) {
        self.end = RunEnd { mission_s, bridge };
    }

    /// When the core next needs [`Core::handle_timeout`], bridge time: the earliest of its
    /// own HEARTBEAT, the run's end, the shutdown bound and every session's deadline (one
    /// timer table, [`Timers`]). `None`: nothing is scheduled.
    pub fn poll_timeout(&self) -> Option<Duration> {
        let heartbeat = self.shutdown_since.is_none().then_some(self.next_heartbeat);
        [
            heartbeat,
            self.end_check_at(),
            self.shutdown_bound(),
            self.timers.next(),
        ]
        .into_iter()
        .flatten()
        .min()
    }

    /// Runs what is due at `now`: the HEARTBEAT, the run's end, and the sessions whose
    /// deadlines have come (only those: the others are not looked at).
    pub fn handle_timeout(&mut self, now: Duration) {
        if now >= self.next_heartbeat && self.shutdown_since.is_none() {
            self.next_heartbeat = now + HEARTBEAT_PERIOD;
            for link in 0..self.links {
                self.out.push_back(Outgoing {
                    link,
                    peer: None,
                    message: self.heartbeat(),
                });
            }
        }
        self.check_end(now);
        // Each due session runs once per call; one that is still due after running (it
        // should not be: a session's deadlines move past `now` when it acts) waits a
        // millisecond rather than spinning the loop.
        let mut due = Vec::new();
        while let Some(k) = self.timers.pop_due(now) {
            due.push(k);
        }
        for k in due {
            self.slots[k].session.handle_timeout(now);
            self.drain_slot(now, k);
            if self.timers.deadline(k).is_some_and(|t| t <= now) {
                self.stats.timer_stalls += 1;
                self.timers.schedule(k, Some(now + TIMER_FLOOR));
            }
        }
    }

    /// Whether the service may stop: shutdown has begun, and every session has closed or
    /// the sessions' bound (plus [`SHUTDOWN_GRACE`]) has passed, whatever state they are in.
    pub fn is_done(&self, now: Duration) -> bool {
        self.shutdown_since.is_some() && (self.is_closed() || self.shutdown_bound().is_some_and(|b| now >= b))
    }

    /// The bridge time by which shutdown ends, once it has begun.
    fn shutdown_bound(&self) -> Option<Duration> {
        self.shutdown_since
            .map(|t| t + self.shutdown_timeout() + SHUTDOWN_GRACE)
    }

    /// Begins shutdown when the run's end has come.
    fn check_end(&mut self, now: Duration) {
        if self.end_check_at().is_some_and(|t| now >= t) {
            self.begin_shutdown(now);
        }
    }

    /// When the run ends on its own, bridge time: its bridge time, or the instant the
    /// mission clock reaches its mission end at the clock's current skew (the clock only
    /// slews, by at most 1000 ppm, so this is asked again at every wake-up).
    fn end_check_at(&self) -> Option<Duration> {
        if self.shutdown_since.is_some() {
            return None;
        }
        let at_mission_end = self.end.mission_s.and_then(|d| self.clock.bridge_time_at(d));
        [self.end.bridge, at_mission_end].into_iter().flatten().min()
    }

    fn heartbeat(&self) -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// Whether slot `k` still counts as a neighbour: not left, not released to its pilot or
    /// failsafe (a vehicle flying its own hold would drag the formation after it through
    /// the consensus terms), and, for a vehicle only listened to, not seen to leave
    /// external control.
    fn in_formation(&self, k: usize) -> bool {
        let slot = &self.slots[k];
        if slot.left || slot.suspect {
            return false;
        }
        match slot.session.phase() {
            Phase::Released | Phase::Failed | Phase::ShuttingDown | Phase::Closed => false,
            Phase::Listening => slot.session.mode().is_none_or(|m| m == Mode::External),
            _ => true,
        }
    }

    /// Carries out the bridge's share of the mission's events due by mission time `t_s`:
    /// new gains, and vehicles leaving the formation (commanded to hold, as at shutdown,
    /// and no longer published to their neighbours). The SITL carries out the rest.
    fn apply_events(&mut self, now: Duration, t_s: f64) {
        while let Some(step) = self.program.pop_due(t_s) {
            self.apply_step(now, step);
        }
    }

    /// One step of the bridge's, from the mission or from the operator
    /// ([`Core::operate`]): one way to act on a vehicle.
    fn apply_step(&mut self, now: Duration, step: Step) {
        match step {
            Step::Gains { vehicle, gains } => {
                if let Some(c) = self.slots[vehicle].controller.as_mut() {
                    c.set_gains(gains);
                }
            }
            Step::Join { vehicle } => {
                self.slots[vehicle].session.allow_engage(now);
                self.drain_slot(now, vehicle);
            }
            Step::Leave { vehicle } => self.hand_over(now, vehicle, Mode::Hold),
            Step::Release { vehicle, mode } => self.hand_over(now, vehicle, mode),
            Step::Engage { vehicle } => {
                let slot = &mut self.slots[vehicle];
                if slot.session.take_back(now).is_ok() {
                    slot.left = false;
                }
                self.drain_slot(now, vehicle);
            }
            // Not the bridge's: the world (the SITL, or the real one) does these.
            Step::LinkCut { .. }
            | Step::Impair { .. }
            | Step::Lose { .. }
            | Step::Reboot { .. }
            | Step::Pilot { .. } => {}
        }
    }

    /// Vehicle `k` leaves the formation: its autopilot is asked for `mode` (hold or RTL),
    /// as at shutdown, and its neighbours stop counting it.
    fn hand_over(&mut self, now: Duration, k: usize, mode: Mode) {
        self.slots[k].left = true;
        self.table.forget(k);
        self.slots[k].session.begin_release(now, mode);
        self.drain_slot(now, k);
    }

    /// The operator's `action` on slot `k` (0-based), through the same steps as the
    /// mission's; or why it cannot be done now, with nothing changed.
    pub fn operate(&mut self, now: Duration, k: usize, action: OperatorAction) -> Result<(), Refusal> {
        let refuse = |field, reason: &str| {
            Err(Refusal {
                field,
                reason: reason.to_string(),
            })
        };
        let Some(slot) = self.slots.get(k) else {
            return refuse(
                "slot",
                &format!("no vehicle {} (the fleet has 1..={})", k + 1, self.slots.len()),
            );
        };
        if self.shutdown_since.is_some() {
            return refuse("action", "the bridge is shutting down");
        }
        if let Some(breach) = slot.tripped {
            return refuse(
                "action",
                &format!("the envelope guard released it ({breach}); it stays released"),
            );
        }
        let step = match action {
            OperatorAction::Hold | OperatorAction::Rtl => {
                if !slot.session.under_control() {
                    return refuse(
                        "action",
                        "it is not under formation control: its autopilot has it",
                    );
                }
                let mode = if action == OperatorAction::Rtl {
                    Mode::Rtl
                } else {
                    Mode::Hold
                };
                Step::Release { vehicle: k, mode }
            }
            OperatorAction::Engage => {
                if slot.faulted {
                    return refuse("action", "its controller faulted; it is never commanded again");
                }
                if let Some(reason) = slot.session.take_back_refusal() {
                    return refuse("action", reason);
                }
                Step::Engage { vehicle: k }
            }
        };
        self.slots[k].command = Some((action, now, None));
        self.apply_step(now, step);
        self.events.push_back((
            k,
            Event::Operator {
                action: action.name(),
            },
        ));
        Ok(())
    }

    /// What an operator sees of the fleet at bridge time `now`.
    pub fn view(&self, now: Duration) -> FleetView {
        let age = |at: Option<Duration>| at.map(|t| now.saturating_sub(t).as_secs_f64());
        let ned = |v: Vec3| [v.x, v.y, -v.z];
        let vehicles: Vec<VehicleView> = self
            .slots
            .iter()
            .enumerate()
            .map(|(k, slot)| {
                let s = &slot.session;
                let last = slot.last.as_ref();
                VehicleView {
                    slot: k + 1,
                    sysid: s.target().0,
                    flavour: format!("{:?}", s.flavour()),
                    phase: format!("{:?}", s.phase()),
                    mode: s.mode().map(|m| format!("{m:?}")),
                    armed: s.armed(),
                    commanded: s.config().commanded,
                    under_control: s.under_control(),
                    link_lost: s.link_lost(),
                    own_stale: s.own_stale(),
                    sample_age_s: age(s.last_sample_at()),
                    rtt_ms: s.rtt().map(|d| d.as_secs_f64() * 1e3),
                    telemetry_hz: s.quality().telemetry_hz(),
                    loss: s.quality().loss(),
                    airspeed_mps: s.airspeed_mps(),
                    status_text: s.status_text().map(str::to_string),
                    pos_ned_m: last.map(|r| ned(r.pos_neu_m)),
                    slot_ned_m: last.map(|r| ned(r.pos_neu_m - r.output.errors.e1_m)),
                    heading_deg: last.map(|_| slot.axes.chi_rad().to_degrees().rem_euclid(360.0)),
                    e1_m: last.map(|r| r.output.errors.e1_m.norm()),
                    e2_mps: last.map(|r| r.output.errors.e2_mps.norm()),
                    saturated: last.is_some_and(|r| r.output.saturated),
                    avoiding: last.is_some_and(|r| r.safety.active),
                    // Searched only while the filter acts: it is O(N) a vehicle.
                    nearest_m: last
                        .is_some_and(|r| r.safety.active)
                        .then(|| self.nearest_m(k))
                        .flatten(),
                    thrust: last.map(|r| r.setpoint.thrust),
                    bank_deg: last.map(|r| r.setpoint.roll_rad.to_degrees()),
                    mass_estimate_kg: last.map(|r| r.estimates.mass_kg),
                    samples: s.stats().samples,
                    setpoints_sent: s.stats().setpoints_sent,
                    tripped: slot.tripped.map(|b| b.to_string()),
                    command: slot.command.map(|(action, at, ack)| CommandView {
                        action: action.name(),
                        t_s: at.as_secs_f64(),
                        state: command_state(action, s.phase(), ack),
                    }),
                }
            })
            .collect();
        let edges = self
            .graph
            .edges()
            .map(|(a, b, _)| {
                let ages = [a, b].map(|k| age(self.slots[k].session.last_sample_at()));
                EdgeView {
                    a: a + 1,
                    b: b + 1,
                    age_s: ages[0].zip(ages[1]).map(|(x, y)| x.max(y)),
                }
            })
            .collect();
        FleetView {
            bridge_s: now.as_secs_f64(),
            mission_s: self.mission_time_s(now),
            vehicles,
            edges,
            alerts: Vec::new(),
            metrics: None,
            mission: None,
            replay: None,
            centre_ahead_ned_m: Vec::new(),
        }
    }

    /// The distance from vehicle `k` to the nearest other vehicle heard, by their latest
    /// samples, m.
    fn nearest_m(&self, k: usize) -> Option<f64> {
        let own = self.heard[k]?;
        self.heard
            .iter()
            .enumerate()
            .filter(|&(j, _)| j != k)
            .filter_map(|(_, h)| h.map(|h| (h.pos_neu_m - own.pos_neu_m).norm()))
            .filter(|d| d.is_finite())
            .min_by(f64::total_cmp)
    }

    /// Each vehicle's latest measured position (north-east-up) and its mode as the
    /// mission judges it: under formation control while engaged or while its HEARTBEAT
    /// shows OFFBOARD/GUIDED (a vehicle another bridge commands), lost once its link is.
    /// `None` before its first sample.
    pub fn fleet_state(&self) -> Vec<Option<(Vec3, crate::mission::VehicleMode)>> {
        use crate::mission::VehicleMode;
        self.slots
            .iter()
            .map(|slot| {
                let r = slot.last.as_ref()?;
                let mode = if slot.session.link_lost() {
                    VehicleMode::Lost
                } else if slot.session.phase() == Phase::Engaged || r.mode == Some(Mode::External) {
                    VehicleMode::Flying(Mode::External)
                } else {
                    VehicleMode::Flying(slot.session.mode().or(r.mode).unwrap_or(Mode::Hold))
                };
                Some((r.pos_neu_m, mode))
            })
            .collect()
    }

    /// The envelope guard's breach on slot `k`: Skein's command of it ends for the run. It
    /// is handed back to its autopilot's hold (as a vehicle leaving the formation is) and
    /// dropped from the graph, and the breach is told.
    fn trip(&mut self, now: Duration, k: usize, breach: Breach) {
        let slot = &mut self.slots[k];
        slot.tripped = Some(breach);
        slot.left = true;
        self.table.forget(k);
        self.stats.guard_trips += 1;
        self.events.push_back((k, Event::GuardTripped { breach }));
        let mode = self.guard_release_mode;
        self.slots[k].session.begin_release(now, mode);
        self.drain_slot(now, k);
    }

    /// The breach that ended Skein's command of slot `k`, if one did.
    pub fn tripped(&self, k: usize) -> Option<Breach> {
        self.slots[k].tripped
    }

    /// Starts shutdown on every slot.
    pub fn begin_shutdown(&mut self, now: Duration) {
        if self.shutdown_since.is_some() {
            return;
        }
        self.shutdown_since = Some(now);
        for k in 0..self.slots.len() {
            self.slots[k].session.begin_shutdown(now);
            self.drain_slot(now, k);
        }
    }

    /// The longest any session takes to shut down, bridge time.
    pub fn shutdown_timeout(&self) -> Duration {
        self.slots
            .iter()
            .map(|s| s.session.config().shutdown_timeout)
            .max()
            .unwrap_or_default()
    }

    /// Every session has finished shutting down.
    pub fn is_closed(&self) -> bool {
        self.slots.iter().all(|s| s.session.phase() == Phase::Closed)
    }

    pub fn poll_transmit(&mut self) -> Option<Outgoing> {
        self.out.pop_front()
    }

    /// The next frame to forward as received ([`RelayRule`]).
    pub fn poll_relay(&mut self) -> Option<Relayed> {
        self.relayed.pop_front()
    }

    /// Session events, with their slot, for logs and status.
    pub fn poll_event(&mut self) -> Option<(usize, Event)> {
        self.events.pop_front()
    }

    /// The controller steps recorded since the last call.
    pub fn take_records(&mut self) -> Vec<StepRecord> {
        self.records.as_mut().map(std::mem::take).unwrap_or_default()
    }

    fn drain_slot(&mut self, now: Duration, k: usize) {
        while let Some(e) = self.slots[k].session.poll_event() {
            match &e {
                Event::Sample(s) => self.on_sample(now, k, s.time_boot_ms, s.state),
                Event::Origin { origin } => {
                    let placed = self.place(k, *origin);
                    self.events.push_back((k, placed));
                }
                Event::LossParams { values, missing } => {
                    let judged = self.judge_loss(k, values, missing);
                    self.events.extend(judged.into_iter().map(|e| (k, e)));
                }
                Event::Engaged { .. } | Event::ModeAccepted => {
                    if let Some(stamp) = self.slots[k].last_stamp_us {
                        self.clock.engaged_at(stamp);
                    }
                    let engaged = matches!(e, Event::Engaged { .. });
                    self.events.push_back((k, e));
                    // ArduPlane's GUIDED lapse circles this point: judged with the others'.
                    if let (true, Some(h)) = (engaged, self.heard[k]) {
                        self.slots[k].entry_neu_m = Some([h.pos_neu_m.x, h.pos_neu_m.y, h.pos_neu_m.z]);
                        let alerts = self.converging_alerts(k);
                        self.events.extend(alerts.into_iter().map(|a| (k, a)));
                    }
                }
                Event::SystemTime {
                    unix_us,
                    time_boot_ms,
                } => {
                    let claim = self.clock.observe_system_time(k, *unix_us, *time_boot_ms, now);
                    // Counted by the clock; told for the vehicle's first refusal only, so a
                    // flood cannot fill the log.
                    if let super::clock::Claim::Refused { disagreement_us } = claim {
                        if self.clock.claims_refused(k) == 1 {
                            self.events
                                .push_back((k, Event::ClockRefused { disagreement_us }));
                        }
                    }
                }
                Event::OwnTelemetryStale | Event::LinkLost => {
                    self.slots[k].suspect = true;
                    self.events.push_back((k, e));
                }
                Event::Closed { acknowledged } => {
                    if let Some((_, _, ack)) = self.slots[k].command.as_mut() {
                        *ack = Some(*acknowledged);
                    }
                    self.events.push_back((k, e));
                }
                // Given up at the discovery deadline, or out of engage attempts: when no
                // commanded vehicle is left to fly, the run ends here (those engaged are
                // held, the logs written), rather than waiting for a mission clock that
                // will never start.
                Event::NotEngaged { .. } | Event::EngageFailed => {
                    self.events.push_back((k, e));
                    if self.nothing_left_to_fly() && self.shutdown_since.is_none() {
                        self.begin_shutdown(now);
                    }
                }
                // A new boot: its samples start a new series, and it is no neighbour
                // until it is back under formation control.
                Event::Rebooted { .. } => {
                    let slot = &mut self.slots[k];
                    slot.prev_time_boot_ms = None;
                    slot.suspect = true;
                    self.events.push_back((k, e));
                }
                _ => self.events.push_back((k, e)),
            }
        }
        let slot = &mut self.slots[k];
        while let Some(message) = slot.session.poll_transmit() {
            self.out.push_back(Outgoing {
                link: slot.spec.link,
                peer: slot.peer,
                message,
            });
        }
        self.timers.schedule(k, slot.session.poll_timeout());
    }

    fn on_sample(&mut self, now: Duration, k: usize, time_boot_ms: u32, own: crate::control::OwnState) {
        let Some(stamp) = self.clock.stamp_us(k, time_boot_ms, now) else {
            return;
        };
        self.slots[k].last_stamp_us = Some(stamp);
        let t_s = self.clock.mission_s(stamp);
        if let Some(fleet_t_s) = self.clock.mission_now_s(now) {
            self.apply_events(now, fleet_t_s);
        }
        let reference = self.plan.reference(k, t_s);
        let errors = TrackingErrors::new(&own, &reference);
        // Safety is not a graph property: every vehicle heard is one to keep clear of.
        self.heard[k] = Some(Heard {
            t_s,
            pos_neu_m: own.pos_neu_m,
            vel_neu_mps: own.vel_neu_mps,
        });
        if self.in_formation(k) {
            self.table.publish(k, Published { t_s, errors });
        } else {
            self.table.forget(k);
        }
        // The envelope guard judges every sample of a vehicle Skein commands.
        let slot = &mut self.slots[k];
        let judged = slot.controller.is_some()
            && slot.session.obeying()
            && slot.tripped.is_none()
            && !slot.faulted
            && self.shutdown_since.is_none();
        if let Some(b) = judged
            .then(|| {
                slot.guard
                    .check(t_s, &own.pos_neu_m, &own.vel_neu_mps, errors.e1_m.norm())
            })
            .flatten()
        {
            self.trip(now, k, b);
            return;
        }
        let period = self.telemetry_period_s[k];
        let slot = &mut self.slots[k];
        let Some(controller) = slot.controller.as_mut() else {
            // A neighbour only heard: its position still goes into the report.
            if let Some(r) = self.records.as_mut() {
                r.push(StepRecord {
                    slot: k,
                    t_s,
                    time_boot_ms,
                    pos_neu_m: own.pos_neu_m,
                    vel_neu_mps: own.vel_neu_mps,
                    output: ControlOutput {
                        errors,
                        ..Default::default()
                    },
                    estimates: Estimates::default(),
                    setpoint: AttitudeSetpoint {
                        roll_rad: 0.0,
                        pitch_rad: 0.0,
                        yaw_rad: 0.0,
                        thrust: 0.0,
                    },
                    committed: false,
                    sent: false,
                    neighbours: Gathered::default(),
                    mode: slot.session.mode(),
                    safety: Activity::default(),
                });
            }
            return;
        };
        if slot.faulted || self.shutdown_since.is_some() {
            return;
        }
        let dt_s = slot
            .prev_time_boot_ms
            .map_or(period, |p| f64::from(time_boot_ms.wrapping_sub(p)) * 1e-3)
            .clamp(DT_RANGE_S.0, DT_RANGE_S.1);
        slot.prev_time_boot_ms = Some(time_boot_ms);
        let gathered = self
            .table
            .gather(&self.graph, k, t_s, &self.policy, &mut slot.neighbour_buf);
        // When the law asks, it sees what the mapping below will deliver of its force (on
        // the present path; the mapping itself looks a round trip ahead).
        let envelope = controller.sees_delivered_force().then(|| {
            crate::trim::envelope(
                slot.trim.as_ref(),
                &FlightPath::from_velocity(&own.vel_neu_mps, &slot.axes),
                &self.airframe,
                &self.limits,
            )
        });
        let input = StepInput {
            dt_s,
            own,
            reference,
            neighbours: &slot.neighbour_buf,
            envelope: envelope.as_ref(),
        };
        let committed = slot.session.obeying();
        let mut preview;
        let stepped = if committed {
            &mut *controller
        } else {
            preview = controller.clone();
            &mut preview
        };
        let mut output = stepped.step(&input);
        let estimates = stepped.estimates();
        let mut filter_step = Activity::default();
        if let Some(cfg) = &self.safety {
            let started = std::time::Instant::now();
            // Binned again every GRID_PERIOD, into cubes wider than the range by what any
            // vehicle can fly meanwhile, so that the neighbourhood still holds everyone
            // in range; the positions filtered on are always the latest.
            if self
                .grid_at
                .is_none_or(|at| now.saturating_sub(at) >= GRID_PERIOD)
            {
                self.grid.rebuild(cfg.range_m + GRID_MARGIN_M, &self.heard);
                self.grid_at = Some(now);
            }
            self.grid.near(&own.pos_neu_m, &mut self.near);
            let f = safety::filter_among(
                cfg,
                &stepped.safety_own(&own),
                &self.heard,
                Some(&self.near),
                k,
                t_s,
                &output.designed_n,
                &output.applied_n,
                &mut slot.halves,
            );
            output.applied_n = f.force_n;
            filter_step = f.activity;
            self.stats.safety_steps += 1;
            self.stats.safety_ns += started.elapsed().as_nanos() as u64;
        }
        // The setpoint acts a round trip after the sample was taken; by then the velocity
        // has turned, and an attitude meant for the old flight path would give another
        // force (lift moves by q̄S·C_Lα per radian of path change). Map onto the path
        // predicted for that instant by Eq. (3) on the controller's own model:
        // v + RTT·((α + βF)/m̂ + ε), α the drag (Eq. 4) at the lift F asks for.
        let horizon_s = slot
            .session
            .rtt()
            .map_or(0.0, |r| r.as_secs_f64().min(MAX_PREDICTION_S));
        let axes_now = WindAxes::from_velocity(&own.vel_neu_mps, &slot.axes);
        let lift_n = output.applied_n.y.hypot(output.applied_n.z);
        let drag_n = self
            .airframe
            .drag_accel_force(&own.vel_neu_mps, &Vec3::zeros(), &axes_now, lift_n);
        let accel = acceleration_neu(
            estimates.mass_kg.max(0.1),
            &drag_n,
            &axes_now.to_inertial(&output.applied_n),
        );
        let predicted = own.vel_neu_mps + accel * horizon_s;
        let path = FlightPath::from_velocity(&predicted, &axes_now);
        slot.axes = axes_now;
        let finite = output.applied_n.iter().all(|x| x.is_finite()) && controller.is_finite();
        if !finite {
            // Never reached in a sane run; if it is, the vehicle's autopilot takes over.
            self.stats.non_finite_steps += 1;
            slot.faulted = true;
            return;
        }
        let (setpoint, _) = match (slot.trim.as_mut(), committed) {
            (Some(trim), true) => trim.map(
                Some((t_s, own.vel_neu_mps)),
                &output.applied_n,
                &path,
                &self.airframe,
                &self.limits,
            ),
            (Some(trim), false) => {
                trim.map_without_learning(&output.applied_n, &path, &self.airframe, &self.limits)
            }
            (None, _) => force_to_setpoint(&output.applied_n, &path, &self.airframe, &self.limits),
        };
        let sent = slot.session.submit_setpoint(now, time_boot_ms, &setpoint);
        let record = StepRecord {
            slot: k,
            t_s,
            time_boot_ms,
            pos_neu_m: own.pos_neu_m,
            vel_neu_mps: own.vel_neu_mps,
            output,
            estimates,
            setpoint,
            committed,
            sent,
            neighbours: gathered,
            mode: slot.session.mode(),
            safety: filter_step,
        };
        slot.last = Some(record);
        if let Some(r) = self.records.as_mut() {
            r.push(record);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frame(link: usize, sysid: u32, message: MavMessage) -> Frame {
        let header = MavHeader {
            system_id: sysid,
            component_id: 1,
            sequence: 0,
        };
        let raw = RawFrame::new(&skein_protocol::codec::encode(header, &message)).unwrap();
        Frame {
            link,
            peer: 0,
            header,
            message,
            raw,
            authenticated: true,
        }
    }

    fn local(t: u32) -> MavMessage {
        MavMessage::LOCAL_POSITION_NED(mavlink::dialects::common::LOCAL_POSITION_NED_DATA {
            time_boot_ms: t,
            ..Default::default()
        })
    }

    #[test]
    fn a_backlog_keeps_only_each_vehicles_newest_sample_and_everything_else() {
        let mut batch = vec![
            frame(0, 1, local(10)),
            frame(0, 2, local(10)),
            frame(0, 1, MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())),
            frame(0, 1, local(20)),
            frame(1, 1, local(15)),
            frame(0, 1, local(30)),
        ];
        assert_eq!(coalesce(&mut batch), 2);
        let kept: Vec<(usize, u32, Option<u32>)> = batch
            .iter()
            .map(|f| {
                let t = match &f.message {
                    MavMessage::LOCAL_POSITION_NED(l) => Some(l.time_boot_ms),
                    _ => None,
                };
                (f.link, f.header.system_id, t)
            })
            .collect();
        assert_eq!(
            kept,
            vec![(0, 2, Some(10)), (0, 1, None), (1, 1, Some(15)), (0, 1, Some(30))]
        );
        // A second source's samples (refused later) never supersede the vehicle's own,
        // nor an unsigned one a signed one.
        let mut impostor = frame(0, 1, local(50));
        impostor.peer = 1;
        let mut unsigned = frame(0, 1, local(60));
        unsigned.authenticated = false;
        let mut batch = vec![frame(0, 1, local(40)), impostor, unsigned];
        assert_eq!(coalesce(&mut batch), 0);
        assert_eq!(batch.len(), 3);
        // A batch without repeats is left alone.
        let mut single = vec![frame(0, 1, local(1))];
        assert_eq!(coalesce(&mut single), 0);
        assert_eq!(single.len(), 1);
    }

    #[test]
    fn the_relay_forwards_only_its_own_vehicles_state_from_its_own_link() {
        let r = RelayRule {
            system_id: 3,
            from: 0,
            via: 1,
        };
        let own = |m: MavMessage| frame(0, 3, m);
        assert!(r.forwards(0, &own(local(1)).header, &local(1)));
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        assert!(r.forwards(0, &own(hb.clone()).header, &hb));
        let ack = MavMessage::COMMAND_ACK(mavlink::dialects::common::COMMAND_ACK_DATA::default());
        assert!(!r.forwards(0, &own(ack.clone()).header, &ack), "not state");
        assert!(
            !r.forwards(0, &frame(0, 4, local(1)).header, &local(1)),
            "another vehicle"
        );
        assert!(
            !r.forwards(1, &frame(1, 3, local(1)).header, &local(1)),
            "another link"
        );
    }

    #[test]
    fn the_timer_table_keeps_one_live_entry_per_session_however_often_it_moves_later() {
        let mut t = Timers::new(2);
        for k in 0..1000u64 {
            t.schedule(0, Some(Duration::from_millis(100 + k)));
        }
        t.schedule(1, Some(Duration::from_millis(50)));
        assert_eq!(t.entries(), 2, "a later deadline is only recorded");
        assert_eq!(t.next(), Some(Duration::from_millis(50)));
        assert_eq!(t.pop_due(Duration::from_millis(60)), Some(1));
        // Session 0's first entry comes due at 100 ms, but its deadline moved to 1099 ms.
        assert_eq!(t.pop_due(Duration::from_millis(500)), None);
        assert_eq!(t.next(), Some(Duration::from_millis(1099)));
        // An earlier deadline supersedes the queued one.
        t.schedule(0, Some(Duration::from_millis(700)));
        assert_eq!(t.pop_due(Duration::from_millis(800)), Some(0));
        assert_eq!(
            t.pop_due(Duration::from_secs(10)),
            None,
            "the stale 1099 ms entry is dropped"
        );
        t.schedule(0, None);
        assert_eq!(t.pop_due(Duration::from_secs(10)), None);
    }
}
