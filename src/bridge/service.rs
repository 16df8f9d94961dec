//! The bridge service: opens the links, feeds the fleet core every frame as it arrives,
//! wakes it at the deadline it asks for ([`Core::poll_timeout`]), sends what it emits under
//! the bridge's own header (and what it relays, byte for byte), records every frame in
//! (its bytes as received) and out to the `.tlog`, and stops when the core says it is
//! done (it decides the run's end and the shutdown bound).
//!
//! One task owns the core, so a step never waits on a lock. It reads the UDP links itself,
//! a batch of datagrams per system call, and answers each batch (one `sendmmsg` per link)
//! before it reads the next: a sample waits behind at most one batch, never behind a
//! reader task's whole backlog. Stream links (TCP, serial) have reader tasks.
//! Bridge time is the host's monotonic clock × `speedup`, so that the session's timers
//! (pre-stream, retries, staleness) keep their meaning against a sped-up SITL.

use std::future::Future;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use mavlink::MavHeader;
use skein_protocol::codec::{decode_datagram_raw, encode, DecodeStats, RawDecoded};
use skein_udp::{RecvBatch, SendBatch};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::Instant;

use super::alerts::AlertBoard;
use super::core::{Core, Frame, LinkId, Outgoing, Relayed};
use super::noise::{Noise, NoiseWarner};
use super::security::{parse_state, state_text, Admission, Security};
use super::step_log::StepLog;
use super::tlog::Tlog;
use super::transport::{self, Input, Peers, Sender, Source};
use super::view::Refusal;
use crate::console::Request;
use crate::keyfile::signing_time_now;
use crate::link::Event;
use skein_protocol::connection::Connection;

/// Inputs handled per wake-up at most, so timers and sends are never starved.
const MAX_BATCH: usize = 4096;
/// Datagrams per UDP read: about one fleet tick's worth at 250 vehicles, so a sample waits
/// behind at most this many others before its setpoint goes out.
const READ_SLOTS: usize = 32;
/// UDP reads per wake-up, before the loop looks at its timers again.
const READS_PER_WAKE: usize = 16;
/// The longest the loop sleeps when the core has nothing scheduled (it always has its
/// HEARTBEAT, so this only bounds a surprise).
const MAX_SLEEP: Duration = Duration::from_secs(1);

#[derive(Debug, Clone)]
pub struct ServiceOptions {
    /// Bridge seconds per host second (match the SITL's `--speedup`).
    pub speedup: f64,
    /// Shut down after this much bridge time.
    pub duration: Option<Duration>,
    pub tlog: Option<PathBuf>,
    /// Shut down once a commanded vehicle reaches this mission time, s.
    pub mission_duration_s: Option<f64>,
    /// Call the status callback this often (bridge time).
    pub status_every: Duration,
    /// Where the core's relayed frames go (`skein fly --only`: the other bridges' peer
    /// ports); which frames, and over which link, is the core's [`super::core::RelayRule`].
    pub relay_to: Vec<SocketAddr>,
    /// Where to publish the mission epoch (µs, the vehicles' time base) once the clock has
    /// one, for the SITL director of `skein run`; `i64::MIN` until then.
    pub epoch_sink: Option<std::sync::Arc<std::sync::atomic::AtomicI64>>,
    /// MAVLink 2 signing: sign every frame sent and admit only signed ones
    /// ([`super::security`]).
    pub signing: Option<SigningOptions>,
    /// The scenario's feasibility findings, the console's first alerts.
    pub infeasible: Vec<String>,
    /// Where the controller steps are kept for the report (bounded; see
    /// [`super::step_log`]); `None`: not kept.
    pub step_log: Option<StepLog>,
}

/// The service's signing keys and where it keeps its timestamps.
#[derive(Debug, Clone)]
pub struct SigningOptions {
    /// Each link's key (`None`: that link is unsigned).
    pub keys: Vec<Option<skein_protocol::signing::SecretKey>>,
    /// Files of every link's last signing timestamp, one beside each key file: read at
    /// start (each link starts above the largest it finds) and all written every
    /// [`STATE_EVERY`] and at the end, so that a restarted bridge is not a replay.
    pub state_files: Vec<PathBuf>,
}

/// How often the signing state file is written (host time).
const STATE_EVERY: std::time::Duration = std::time::Duration::from_millis(500);
/// The state file holds timestamps this far ahead of the last sent (1 s, in 10 µs
/// units): more than a write period, so a kill between writes cannot reuse one.
const STATE_AHEAD: u64 = 100_000;

impl Default for ServiceOptions {
    fn default() -> Self {
        Self {
            speedup: 1.0,
            duration: None,
            tlog: None,
            mission_duration_s: None,
            status_every: Duration::from_secs(1),
            relay_to: Vec::new(),
            epoch_sink: None,
            signing: None,
            infeasible: Vec::new(),
            step_log: None,
        }
    }
}

/// Counters of one service run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ServiceStats {
    pub frames_in: u64,
    pub frames_out: u64,
    /// Byte runs that were not valid frames.
    pub rejected: u64,
    /// Datagrams the socket would not take (full buffer): dropped, as UDP may.
    pub send_dropped: u64,
    pub tlog_frames: u64,
    /// Datagrams longer than a read's slot (`skein_udp::RUN_SLOT_BYTES`, which no UDP
    /// datagram is: kept for a reader with smaller slots): their tail is lost.
    pub truncated: u64,
    /// Times the loop woke (a frame batch, a deadline, a status line, a signal).
    pub wakeups: u64,
    /// With signing on: the frames refused, by reason.
    pub signing: Option<skein_protocol::signing::RejectCounts>,
    /// Frames from a new source on a link that already knows
    /// [`super::transport::MAX_PEERS_PER_LINK`] of them: refused.
    pub sources_refused: u64,
    /// CPU time of this thread spent building the console's views (the snapshot, the live
    /// mission, the alerts), ns: the console's cost to the control loop, measured in place.
    pub console_cpu_ns: u64,
}

/// What a finished service hands back.
pub struct ServiceReport {
    pub core: Core,
    /// The controller steps as the report needs them (if [`ServiceOptions::step_log`]).
    pub log: Option<StepLog>,
    pub events: Vec<(Duration, usize, Event)>,
    pub stats: ServiceStats,
}

struct Io {
    senders: Vec<Sender>,
    /// Datagrams to send, per link, until the next flush.
    outbox: Vec<SendBatch>,
    peers: Vec<Peers>,
    sequence: Vec<u8>,
    header_ids: (u8, u8),
    tlog: Option<Tlog>,
    stats: ServiceStats,
    relay_to: Vec<SocketAddr>,
    security: Option<Security>,
    state_files: Vec<PathBuf>,
    state_written: std::time::Instant,
    /// File errors of this wake-up, logged at most once a second.
    io_errors: String,
    /// Frames signing refused since the last [`Io::drain`]: (link, header, why).
    refused: Vec<(LinkId, MavHeader, skein_protocol::signing::Rejection)>,
}

impl Io {
    /// Writes the signing state file if it is due (or `now_anyway`); a failure warns once
    /// a write and never stops the flight.
    fn save_signing_state(&mut self, now_anyway: bool) {
        let Some(sec) = &self.security else {
            return;
        };
        if self.state_files.is_empty() || (!now_anyway && self.state_written.elapsed() < STATE_EVERY) {
            return;
        }
        self.state_written = std::time::Instant::now();
        let text = state_text(&sec.timestamps(), STATE_AHEAD);
        for path in &self.state_files {
            if let Err(e) = std::fs::write(path, &text) {
                note_io_error(
                    &mut self.io_errors,
                    format!("{}: cannot save the signing timestamps: {e}", path.display()),
                );
            }
        }
    }

    /// The ingress totals the operator is told about ([`NoiseWarner`]).
    fn noise(&self, core: &Core) -> Noise {
        let (samples_refused, inconsistent_heartbeats) = (0..core.len()).fold((0, 0), |(a, b), k| {
            let x = core.session(k).stats();
            (a + x.refused, b + x.inconsistent_heartbeats)
        });
        Noise {
            junk: self.stats.rejected,
            unknown_system: core.stats().unknown_system,
            second_source: core.stats().duplicate_system,
            sources_refused: self.stats.sources_refused,
            signing_refused: self.security.as_ref().map_or(0, |s| s.rejected().total()),
            samples_refused,
            inconsistent_heartbeats,
        }
    }

    /// Forwards a frame byte for byte to every relay address over link `via`.
    fn relay(&mut self, r: Relayed) {
        if !matches!(self.senders[r.via], Sender::Udp { .. }) {
            return;
        }
        for a in &self.relay_to {
            self.outbox[r.via].push(r.raw.as_bytes(), *a);
        }
    }

    /// Sends every link's queued datagrams.
    fn flush(&mut self) {
        for (batch, sender) in self.outbox.iter_mut().zip(&self.senders) {
            if let (false, Sender::Udp { socket, .. }) = (batch.is_empty(), sender) {
                self.stats.send_dropped += batch.flush(socket) as u64;
            }
        }
    }

    /// Everything the core has to send or relay, sent; the frames signing refused, told.
    fn drain(&mut self, core: &mut Core) {
        for (link, header, why) in self.refused.drain(..) {
            core.handle_refused(link, &header, why);
        }
        while let Some(o) = core.poll_transmit() {
            self.send(o);
        }
        while let Some(r) = core.poll_relay() {
            self.relay(r);
        }
        self.flush();
    }

    /// A frame as it came in, logged, judged by the signing policy if signing is on, and
    /// handed on for the core; `None` when refused.
    fn take_frame(&mut self, link: LinkId, source: Source, decoded: RawDecoded) -> Option<Frame> {
        let (header, message, raw) = decoded;
        self.stats.frames_in += 1;
        if let Some(t) = self.tlog.as_mut() {
            let _ = t.write_now(raw.as_bytes());
        }
        let authenticated = match self
            .security
            .as_mut()
            .map(|s| s.admit(link, raw.as_bytes(), signing_time_now()))
        {
            None | Some(Admission::Authenticated) => true,
            Some(Admission::LivenessOnly) => false,
            Some(Admission::Refused(why)) => {
                // The core counts it against the vehicle it names, for the discovery
                // deadline's reason (`Core::handle_refused`).
                self.refused.push((link, header, why));
                return None;
            }
        };
        let Some(peer) = self.peers[link].id(source) else {
            self.stats.sources_refused += 1;
            return None;
        };
        Some(Frame {
            link,
            peer,
            header,
            message,
            raw,
            authenticated,
        })
    }

    /// Reads UDP link `link` into `recv` until it is empty or the wake-up's share is used,
    /// handing each batch to the core and sending its answers before the next read.
    fn read_udp(
        &mut self,
        link: LinkId,
        socket: &UdpSocket,
        recv: &mut RecvBatch,
        core: &mut Core,
        clock: impl Fn() -> Duration,
    ) {
        let mut frames = Vec::with_capacity(READ_SLOTS * 4);
        for _ in 0..READS_PER_WAKE {
            match recv.recv(socket) {
                Ok(0) => break,
                Ok(_) => {}
                // An ICMP error reported on the socket (a peer not listening yet).
                Err(_) => continue,
            }
            for d in recv.iter() {
                let mut stats = DecodeStats::default();
                for f in decode_datagram_raw(d.bytes, &mut stats) {
                    frames.extend(self.take_frame(link, Source::Udp(d.from), f));
                }
                self.stats.rejected += stats.rejected;
                self.stats.truncated += u64::from(d.truncated);
            }
            core.handle_frames(clock(), &mut frames);
            self.drain(core);
        }
    }

    fn send(&mut self, o: Outgoing) {
        let seq = &mut self.sequence[o.link];
        let header = MavHeader {
            system_id: u32::from(self.header_ids.0),
            component_id: self.header_ids.1,
            sequence: *seq,
        };
        *seq = seq.wrapping_add(1);
        let mut bytes = encode(header, &o.message);
        if let Some(sec) = self.security.as_mut() {
            bytes = sec.seal(o.link, bytes, signing_time_now());
        }
        if let Some(t) = self.tlog.as_mut() {
            let _ = t.write_now(&bytes);
        }
        self.stats.frames_out += 1;
        let peers = &self.peers[o.link];
        match &self.senders[o.link] {
            Sender::Udp { fixed, .. } => {
                let outbox = &mut self.outbox[o.link];
                let mut send_to = |a: SocketAddr| outbox.push(&bytes, a);
                match (o.peer.and_then(|p| peers.source(p)), fixed) {
                    (Some(Source::Udp(a)), _) => send_to(a),
                    (_, Some(a)) => send_to(*a),
                    // Heartbeats on a listening link: every source heard on it.
                    _ => peers.sources().for_each(|s| {
                        if let Source::Udp(a) = s {
                            send_to(a)
                        }
                    }),
                }
            }
            Sender::Stream => match o.peer.and_then(|p| peers.source(p)) {
                Some(Source::Stream(id)) => peers.send_stream(id, &bytes),
                _ => {
                    for id in peers.stream_ids() {
                        peers.send_stream(id, &bytes);
                    }
                }
            },
        }
    }
}

/// Runs the bridge until `shutdown` resolves (or the duration passes), then commands hold
/// on every engaged vehicle, waits for their acknowledgements within the sessions' bound,
/// flushes the log and returns. `on_status` is called every `status_every`.
pub async fn serve(
    core: Core,
    links: &[Connection],
    options: &ServiceOptions,
    shutdown: impl Future<Output = ()>,
    on_status: impl FnMut(&Core, Duration),
) -> Result<ServiceReport> {
    serve_with_console(core, links, options, None, shutdown, on_status).await
}

/// How often the console's view of the fleet is refreshed (host time).
const VIEW_EVERY: std::time::Duration = std::time::Duration::from_millis(100);

/// [`serve`], with the operator's console: a [`FleetView`](super::view::FleetView) is
/// published every [`VIEW_EVERY`], and each operator command goes to
/// [`Core::operate`] as it comes, its answer back to the console.
pub async fn serve_with_console(
    mut core: Core,
    links: &[Connection],
    options: &ServiceOptions,
    console: Option<crate::console::ServiceEnds>,
    shutdown: impl Future<Output = ()>,
    mut on_status: impl FnMut(&Core, Duration),
) -> Result<ServiceReport> {
    let (views, mut commands, mut live) = match console {
        Some(c) => (Some(c.views), Some(c.commands), c.mission),
        None => (None, None, None),
    };
    let mut next_view = Instant::now();
    let mut alerts = AlertBoard::new(core.len(), &options.infeasible);
    let (tx, mut rx) = mpsc::unbounded_channel::<Input>();
    let mut senders = Vec::with_capacity(links.len());
    for (k, c) in links.iter().enumerate() {
        senders.push(
            transport::open(k, c, tx.clone())
                .await
                .with_context(|| format!("opening {c}"))?,
        );
    }
    // The stream readers hold their own senders; this one keeps the channel open (and its
    // arm asleep) when every link is UDP.
    let _keep_open = tx;
    let udp: Vec<(LinkId, Arc<UdpSocket>)> = senders
        .iter()
        .enumerate()
        .filter_map(|(k, s)| match s {
            Sender::Udp { socket, .. } => Some((k, socket.clone())),
            Sender::Stream => None,
        })
        .collect();
    // A fleet's SITL (or router) may send runs of datagrams segmented; the sockets take
    // them whole (`accept_runs`), a slot per run.
    let mut recv = RecvBatch::for_runs(READ_SLOTS);
    let mut next_udp = 0;
    let tlog = match &options.tlog {
        Some(p) => Some(Tlog::create(p).with_context(|| format!("creating {}", p.display()))?),
        None => None,
    };
    let security = options.signing.as_ref().map(|o| {
        let mut starts = vec![0u64; links.len()];
        for text in o
            .state_files
            .iter()
            .filter_map(|p| std::fs::read_to_string(p).ok())
        {
            for (s, t) in starts.iter_mut().zip(parse_state(&text)) {
                *s = (*s).max(t);
            }
        }
        let mut keys = o.keys.clone();
        keys.resize(links.len(), None);
        Security::new(&keys, &starts)
    });
    let mut io = Io {
        security,
        state_files: options
            .signing
            .as_ref()
            .map_or(Vec::new(), |o| o.state_files.clone()),
        state_written: std::time::Instant::now(),
        io_errors: String::new(),
        refused: Vec::new(),
        outbox: links.iter().map(|_| SendBatch::default()).collect(),
        senders,
        peers: links.iter().map(|_| Peers::default()).collect(),
        sequence: vec![0; links.len()],
        header_ids: core.ids(),
        tlog,
        stats: ServiceStats::default(),
        relay_to: options.relay_to.clone(),
    };
    let start = Instant::now();
    let speedup = options.speedup.max(1e-6);
    let clock = move || Duration::from_secs_f64(start.elapsed().as_secs_f64() * speedup);
    // The host instant of bridge time `t`.
    let host = move |t: Duration| start + Duration::from_secs_f64(t.as_secs_f64() / speedup);
    core.end_at(options.mission_duration_s, options.duration);
    let mut status = tokio::time::interval(Duration::from_secs_f64(
        options.status_every.as_secs_f64() / speedup,
    ));
    status.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    status.tick().await; // the first tick is immediate
    let mut log = options.step_log.clone();
    let mut events = Vec::new();
    let mut batch = Vec::with_capacity(MAX_BATCH);
    let mut frames = Vec::with_capacity(MAX_BATCH);
    tokio::pin!(shutdown);
    let mut signalled = false;
    let mut noise = NoiseWarner::default();
    let mut errors_told: Option<std::time::Instant> = None;
    loop {
        let mut wake = core.poll_timeout().map_or(Instant::now() + MAX_SLEEP, &host);
        // The tlog's buffer is bounded in age, so a SIGKILL loses little (`tlog`).
        if let Some(due) = io.tlog.as_ref().and_then(Tlog::flush_due) {
            wake = wake.min(Instant::from_std(due));
        }
        if views.is_some() {
            wake = wake.min(next_view);
        }
        tokio::select! {
            biased;
            _ = &mut shutdown, if !signalled => {
                signalled = true;
                core.begin_shutdown(clock());
            }
            _ = status.tick() => on_status(&core, clock()),
            command = async { commands.as_mut().expect("guarded").recv().await }, if commands.is_some() => {
                match command {
                    Some(c) => {
                        let answer = match c.request {
                            Request::Operate { slot, action } => core.operate(clock(), slot, action),
                            Request::Dismiss { id } => alerts.dismiss(id).then_some(()).ok_or(Refusal {
                                field: "id",
                                reason: format!("no alert {id}"),
                            }),
                            Request::Replay(_) => Err(crate::console::not_a_replay()),
                        };
                        let _ = c.reply.send(answer);
                    }
                    None => commands = None,
                }
            }
            _ = tokio::time::sleep_until(wake) => {}
            k = readable(&udp, next_udp) => {
                // The next wake-up looks at the next socket first: a busy link cannot
                // starve the others.
                next_udp = (k + 1) % udp.len();
                let (link, socket) = &udp[k];
                io.read_udp(*link, socket, &mut recv, &mut core, clock);
            }
            input = rx.recv() => {
                let Some(input) = input else { break };
                let now = clock();
                // Everything already queued, before flushing: one batch per wake-up.
                batch.push(input);
                while batch.len() < MAX_BATCH {
                    match rx.try_recv() {
                        Ok(input) => batch.push(input),
                        Err(_) => break,
                    }
                }
                for input in batch.drain(..) {
                    if let Some(f) = handle_input(&mut io, input) {
                        frames.push(f);
                    }
                }
                core.handle_frames(now, &mut frames);
            }
        }
        io.stats.wakeups += 1;
        // Whatever woke the loop, due timers run (a steady stream of input cannot starve
        // them).
        let now = clock();
        if core.poll_timeout().is_some_and(|t| t <= now) {
            core.handle_timeout(now);
        }
        io.drain(&mut core);
        io.save_signing_state(false);
        if let Some(t) = io.tlog.as_mut() {
            if let Err(e) = t.flush_if_due() {
                note_io_error(&mut io.io_errors, format!("writing the tlog: {e}"));
            }
        }
        if let Some(v) = &views {
            if Instant::now() >= next_view {
                next_view = Instant::now() + VIEW_EVERY;
                let cpu0 = crate::cpu::thread_cpu_s();
                let mut view = core.view(clock());
                if let Some(l) = live.as_mut() {
                    if let Some(t_s) = view.mission_s {
                        l.observe(t_s, &core.fleet_state());
                        view.metrics = super::view::fleet_metrics(l);
                        view.mission = Some(super::view::mission_view(l, t_s));
                        view.centre_ahead_ned_m = super::view::centre_ahead(l, t_s);
                    }
                }
                alerts.on_view(&view);
                view.alerts = alerts.shown();
                v.send_replace(Arc::new(view));
                io.stats.console_cpu_ns += ((crate::cpu::thread_cpu_s() - cpu0).max(0.0) * 1e9) as u64;
            }
            // The event log has every alert about a vehicle (the fleet's are the pre-flight
            // findings, printed already).
            for a in alerts.take_new() {
                if let Some(slot) = a.slot {
                    let e = Event::Alert {
                        kind: a.kind,
                        text: a.text,
                    };
                    log_event(&core, slot - 1, &e);
                    events.push((clock(), slot - 1, e));
                }
            }
        }
        let host_now = std::time::Instant::now();
        if noise.due(host_now) {
            if let Some(line) = noise.poll(host_now, io.noise(&core)) {
                tracing::warn!("{line}");
            }
        }
        // A failing disk would fail every wake-up: its errors share the same bound.
        if !io.io_errors.is_empty() {
            if errors_told.is_none_or(|t| host_now.duration_since(t) >= super::noise::EVERY) {
                tracing::warn!("{}", io.io_errors);
                errors_told = Some(host_now);
            }
            io.io_errors.clear();
        }
        let now = clock();
        while let Some((k, e)) = core.poll_event() {
            if views.is_some() {
                alerts.on_event(now, k, &e);
            }
            log_event(&core, k, &e);
            events.push((now, k, e));
        }
        let fresh = core.take_records();
        if let Some(l) = live.as_mut() {
            for r in fresh.iter().filter(|r| r.committed) {
                l.record_force(&r.output.applied_n);
            }
        }
        if let Some(log) = log.as_mut() {
            for r in &fresh {
                log.push(r);
            }
        }
        if let (Some(sink), Some(epoch)) = (&options.epoch_sink, core.clock().epoch_us()) {
            sink.store(epoch, std::sync::atomic::Ordering::Relaxed);
        }
        if core.is_done(now) {
            if !core.is_closed() {
                tracing::warn!("shutdown: sessions still open at the core's bound; stopping anyway");
            }
            break;
        }
    }
    io.save_signing_state(true);
    io.stats.signing = io.security.as_ref().map(Security::rejected);
    if let Some(t) = io.tlog.as_mut() {
        t.flush().context("flushing the tlog")?;
        io.stats.tlog_frames = t.frames();
    }
    Ok(ServiceReport {
        core,
        log,
        events,
        stats: io.stats,
    })
}

/// Logs a frame as it came in and hands it on for the core; takes care of the
/// transport's other news itself.
fn handle_input(io: &mut Io, input: Input) -> Option<Frame> {
    match input {
        Input::Frame {
            link,
            source,
            header,
            message,
            raw,
        } => io.take_frame(link, source, (header, message, raw)),
        Input::StreamOpened { link, id, tx } => {
            io.peers[link].open_stream(id, tx);
            None
        }
        Input::StreamClosed { link, id } => {
            io.peers[link].close_stream(id);
            None
        }
        Input::Rejected { count, .. } => {
            io.stats.rejected += count;
            None
        }
    }
}

/// Which of `sockets` has a datagram waiting (starting the search at `first`); pending
/// while none has, or forever when there are none.
fn readable(sockets: &[(LinkId, Arc<UdpSocket>)], first: usize) -> impl Future<Output = usize> + '_ {
    std::future::poll_fn(move |cx| {
        let n = sockets.len();
        (0..n)
            .map(|i| (first + i) % n)
            .find(|&k| sockets[k].1.poll_recv_ready(cx).is_ready())
            .map_or(std::task::Poll::Pending, std::task::Poll::Ready)
    })
}

/// Adds a file error of this wake-up to `errors`, for the once-a-second warning.
fn note_io_error(errors: &mut String, e: String) {
    if !errors.is_empty() {
        errors.push_str("; ");
    }
    errors.push_str(&e);
}

/// Origins farther than this from the first one heard make which vehicle is heard first
/// matter, m: more than a field's parking area.
const FAR_ORIGIN_M: f64 = 50.0;

fn log_event(core: &Core, k: usize, e: &Event) {
    let sysid = core.session(k).target().0;
    match e {
        Event::Placed {
            origin,
            neu_m: Some(neu_m),
            anchored_by,
        } => {
            let at = format!("[{:.1}, {:.1}, {:.1}] m", neu_m.x, neu_m.y, neu_m.z);
            match anchored_by {
                Some(a) if *a != sysid && neu_m.norm() > FAR_ORIGIN_M => tracing::warn!(
                    slot = k + 1,
                    sysid,
                    "origin {origin} placed at {at} in the mission frame of vehicle {a}'s origin, the first \
                     heard: with homes this far apart, set `[bridge] origin` so the trajectory does not \
                     depend on which vehicle answers first"
                ),
                Some(a) => tracing::info!(slot = k + 1, sysid, "origin {origin}: at {at} from vehicle {a}'s"),
                None => tracing::info!(
                    slot = k + 1,
                    sysid,
                    "origin {origin}: at {at} in the mission frame"
                ),
            }
        }
        Event::Placed {
            origin, neu_m: None, ..
        } => {
            tracing::warn!(
                slot = k + 1,
                sysid,
                "origin {origin} has no place in the mission frame (over 100 km away)"
            )
        }
        Event::Failsafe { plan: Ok(plan) } => match plan.action {
            crate::link::failsafe::LossAction::Terminate => tracing::warn!(slot = k + 1, sysid, "{plan}"),
            _ => tracing::info!(slot = k + 1, sysid, "{plan}"),
        },
        Event::Failsafe { plan: Err(why) } => {
            tracing::warn!(
                slot = k + 1,
                sysid,
                "what it does if Skein stops is not known: {why}"
            )
        }
        Event::ParamChanged { what, ok: true } => tracing::info!(slot = k + 1, sysid, "set {what}"),
        Event::ParamChanged { what, ok: false } => tracing::warn!(slot = k + 1, sysid, "{what}"),
        Event::AutopilotVersion { .. } | Event::EngageRequested { .. } => {
            tracing::debug!(slot = k + 1, sysid, "{e:?}")
        }
        Event::Released { .. }
        | Event::LinkLost
        | Event::OwnTelemetryStale
        | Event::EngageFailed
        | Event::SetupFailed { .. }
        | Event::ClockRefused { .. }
        | Event::Rebooted { .. }
        | Event::Operator { .. }
        | Event::Alert { .. }
        | Event::Closed { acknowledged: false } => tracing::warn!(slot = k + 1, sysid, "{e:?}"),
        _ => tracing::info!(slot = k + 1, sysid, "{e:?}"),
    }
}
