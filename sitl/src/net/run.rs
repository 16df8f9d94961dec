//! One task drives every vehicle: it advances simulated time at `speedup` × real time,
//! steps the vehicles, sends what they emit, and hands them what arrives.
//!
//! Links, as PX4 SITL: vehicle k (sysid k) sends to `udpout:127.0.0.1:{14539+k}` from its
//! own socket, and replies go back to that socket; an optional shared GCS link sends every
//! vehicle's messages to one address (default `127.0.0.1:14550`), so that one ground station
//! sees the fleet, and routes what comes back by target system.
//!
//! Vehicles that name the same UDP address share one socket, as a fleet behind a MAVLink
//! router or one ground radio does: what arrives is routed by target system. Each vehicle
//! still sends its own datagrams, so the far end reads the same datagrams either way; a
//! fleet's socket holds up to [`HOLD`] of them and sends runs of equal length as one
//! segmented message (UDP GSO through [`SendBatch`]): one trip through the kernel's
//! stack, where one per datagram was about half of the SITL's CPU at a thousand vehicles.
//! The hold is short on purpose. (Batching a whole pass's datagrams into one `sendmmsg`
//! was tried: the bridge then met each burst as one batch and answered its first vehicle
//! last; in one window, pinned p99 at 250 vehicles went from 0.12–0.14 ms to 0.55–1.27 ms.)
//! A fleet's socket also reads a run of setpoints in one read (`UDP_GRO`).

use std::future::Future;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, Message};
use tokio::net::UdpSocket;
use tokio::time::Instant;

use super::impair::{ImpairedQueue, Impairment};
use super::tcp::TcpSide;
use crate::seed::{self, Direction};
use crate::vehicle::Vehicle;
use skein_protocol::codec::{decode_datagram_raw, encode, DecodeStats};
use skein_protocol::connection::Connection;
use skein_protocol::mode::Mode;
use skein_udp::SendBatch;

/// How to run the SITL.
#[derive(Debug, Clone)]
pub struct SitlOptions {
    /// Simulated seconds per real second.
    pub speedup: f64,
    /// Stop after this much simulated time.
    pub duration: Option<Duration>,
    /// Optional shared ground-station link (`udpout`).
    pub gcs: Option<SocketAddr>,
    /// Per-vehicle impairments of its own link, both directions (missing = perfect). The
    /// shared GCS link is an observer's and stays perfect.
    pub impairments: Vec<Impairment>,
    /// Seed of the impairments' random streams.
    pub seed: u64,
    /// Benchmarks: record telemetry-to-setpoint latency (perfect links only).
    pub probe: Option<std::sync::Arc<std::sync::Mutex<super::probe::LatencyProbe>>>,
}

struct Link {
    /// A UDP link's socket (an index into the run's [`Port`]s), or `None` for TCP.
    port: Option<usize>,
    tcp: Option<TcpSide>,
    /// Where to send: the configured peer, or the last sender for `udpin`.
    peer: Option<SocketAddr>,
    /// Impairments towards the vehicle (`up`) and from it (`down`); `None` when perfect.
    up: Option<ImpairedQueue>,
    down: Option<ImpairedQueue>,
    /// A scripted link cut: nothing passes either way.
    cut: bool,
    /// The vehicle is lost: silent, deaf and no longer simulated.
    off: bool,
    /// The vehicle's index in this run (the latency probe's key: sysids repeat across
    /// links); `usize::MAX` for the shared GCS link.
    index: usize,
}

/// What an observer may do to the running SITL between ticks: read and act on the
/// vehicles, and cut or impair their own links — a scripted mission's events.
pub struct Fleet<'a> {
    vehicles: &'a mut [Vehicle],
    links: &'a mut [Link],
    seed: u64,
}

impl Fleet<'_> {
    pub fn vehicles(&self) -> &[Vehicle] {
        self.vehicles
    }

    pub fn vehicle_mut(&mut self, k: usize) -> &mut Vehicle {
        &mut self.vehicles[k]
    }

    /// Cuts (or restores) vehicle `k`'s own link both ways; the shared GCS link, an
    /// observer's, keeps hearing it.
    pub fn set_link_cut(&mut self, k: usize, cut: bool) {
        self.links[k].cut = cut;
    }

    /// Replaces vehicle `k`'s own link impairment (UDP links only; queued datagrams of
    /// the old one are dropped, as a radio that changes conditions would).
    pub fn set_impairment(&mut self, k: usize, imp: &Impairment) {
        let link = &mut self.links[k];
        if link.port.is_none() {
            return;
        }
        if imp.is_perfect() {
            link.up = None;
            link.down = None;
        } else {
            let rng = |d| seed::link_impairment(self.seed, k, d);
            link.up = Some(ImpairedQueue::new(imp.clone(), rng(Direction::Up)));
            link.down = Some(ImpairedQueue::new(imp.clone(), rng(Direction::Down)));
        }
    }

    /// Vehicle `k` is lost: it stops flying, sending and listening for the rest of the run.
    pub fn power_off(&mut self, k: usize) {
        self.links[k].off = true;
    }

    pub fn is_off(&self, k: usize) -> bool {
        self.links[k].off
    }
}

/// A UDP socket of the SITL's and the vehicles behind it.
struct Port {
    socket: Arc<UdpSocket>,
    /// The address its members named (`None` for the shared GCS link): the next vehicle
    /// that names it joins them.
    address: Option<Connection>,
    /// The vehicles on this socket, in run order (empty for the shared GCS link).
    members: Vec<usize>,
    /// The members by system id (shared sockets only: a socket of one vehicle hands it
    /// everything, and the vehicle judges what is addressed to it).
    by_sysid: Vec<Vec<usize>>,
    /// A fleet's `udpout` socket is connected to its one peer: each send then skips the
    /// route lookup (3.4 % of the SITL's profile at a thousand vehicles; the gain was not
    /// told apart from the host's noise), and nothing but that peer is heard on it, as
    /// behind a router.
    connected: Option<SocketAddr>,
    /// A fleet's datagrams waiting to leave together (at most [`HOLD`], and never past the
    /// pass that made them): runs of equal length go as one segmented message, one trip
    /// through the kernel's stack instead of one per vehicle, and the peer reads the same
    /// datagrams it would have read one by one.
    held: SendBatch,
}

/// The most datagrams a fleet's socket holds before they leave: the first waits while the
/// next fifteen vehicles are stepped and encoded (tens of µs), and the probe's clock runs
/// from when a datagram is made, so that wait is in the latency it measures.
const HOLD: usize = 16;

impl Port {
    fn new(socket: UdpSocket, address: Option<Connection>) -> Self {
        Self {
            connected: None,
            address,
            socket: Arc::new(socket),
            members: Vec::new(),
            by_sysid: Vec::new(),
            held: SendBatch::default(),
        }
    }

    fn shared(&self) -> bool {
        self.members.len() > 1
    }

    /// Sends one datagram to `peer` (dropped, as UDP may, if the socket refuses it): now
    /// on a vehicle's own socket, with the next few on a fleet's ([`Port::held`]).
    fn send(&mut self, datagram: &[u8], peer: SocketAddr) {
        if self.shared() {
            self.held.push(datagram, peer);
            if self.held.len() >= HOLD {
                self.flush();
            }
            return;
        }
        let _ = match self.connected {
            Some(to) if to == peer => self.socket.try_send(datagram),
            _ => self.socket.try_send_to(datagram, peer),
        };
    }

    /// Sends what the socket holds.
    fn flush(&mut self) {
        if !self.held.is_empty() {
            self.held.flush(&self.socket);
        }
    }

    /// The members a frame for `target` goes to: on a shared socket the vehicle with that
    /// system id (all of them for broadcast, 0); on a socket of one, that one.
    fn recipients(&self, target: u8) -> &[usize] {
        if !self.shared() || target == 0 {
            &self.members
        } else {
            self.by_sysid.get(usize::from(target)).map_or(&[], Vec::as_slice)
        }
    }
}

/// Opens vehicle `index`'s link; a UDP address already open for another vehicle (in
/// `ports`) is shared.
async fn open(
    spec: &Connection,
    index: usize,
    system_id: u8,
    ports: &mut Vec<Port>,
) -> std::io::Result<Link> {
    let link = |port, tcp, peer| Link {
        port,
        tcp,
        peer,
        up: None,
        down: None,
        cut: false,
        off: false,
        index,
    };
    let (peer, bind) = match spec {
        Connection::UdpOut(peer) => (Some(*peer), skein_udp::addr::ephemeral_for(peer)),
        Connection::UdpIn(addr) => (None, *addr),
        Connection::TcpIn(addr) => return Ok(link(None, Some(TcpSide::listen(*addr)?), None)),
        Connection::TcpOut(addr) => return Ok(link(None, Some(TcpSide::connect(*addr)), None)),
        Connection::Serial { path, .. } => {
            return Err(std::io::Error::new(
                std::io::ErrorKind::Unsupported,
                format!("`serial:{path}`: the SITL flies UDP and TCP links only"),
            ))
        }
    };
    let p = match ports.iter().position(|p| p.address.as_ref() == Some(spec)) {
        Some(p) => p,
        None => {
            ports.push(Port::new(UdpSocket::bind(bind).await?, Some(spec.clone())));
            ports.len() - 1
        }
    };
    let port = &mut ports[p];
    port.members.push(index);
    let sysid = usize::from(system_id);
    if port.by_sysid.len() <= sysid {
        port.by_sysid.resize(sysid + 1, Vec::new());
    }
    port.by_sysid[sysid].push(index);
    if port.members.len() == 2 {
        // A fleet's socket: room for a burst of every member's datagrams.
        skein_udp::buffers::enlarge(&port.socket);
        if let Some(peer) = peer {
            port.socket.connect(peer).await?;
            port.connected = Some(peer);
        }
    }
    Ok(link(Some(p), None, peer))
}

/// Real time between loop iterations; the vehicles step in simulated plant steps inside.
const TICK: Duration = Duration::from_millis(1);

/// Runs `vehicles` on `links` (one per vehicle) until `shutdown` completes or the duration
/// is reached. Returns the vehicles, for inspection, and the decode statistics.
pub async fn run(
    vehicles: Vec<Vehicle>,
    links: &[Connection],
    options: &SitlOptions,
    shutdown: impl Future<Output = ()>,
) -> std::io::Result<(Vec<Vehicle>, DecodeStats)> {
    run_observed(vehicles, links, options, shutdown, |_, _: &mut Fleet<'_>| {}).await
}

/// [`run`], calling `observe(sim_now, fleet)` after every tick: how `skein run` samples
/// the true state for its metrics and carries out a mission's events.
pub async fn run_observed(
    mut vehicles: Vec<Vehicle>,
    links: &[Connection],
    options: &SitlOptions,
    shutdown: impl Future<Output = ()>,
    mut observe: impl FnMut(Duration, &mut Fleet<'_>),
) -> std::io::Result<(Vec<Vehicle>, DecodeStats)> {
    assert_eq!(vehicles.len(), links.len(), "one link per vehicle");
    // Signing clocks run from the host's clock at boot (simulated time after that: under a
    // speed-up they run ahead of the host's).
    let host_unix_us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as u64);
    for v in vehicles.iter_mut() {
        v.set_signing_clock(host_unix_us);
    }
    let mut own = Vec::with_capacity(links.len());
    let mut ports = Vec::new();
    for (k, spec) in links.iter().enumerate() {
        let sysid = vehicles[k].config().system_id;
        let mut link = open(spec, k, sysid, &mut ports).await?;
        // Impairments act on datagrams, so on UDP links only.
        if let Some(imp) = options
            .impairments
            .get(k)
            .filter(|i| !i.is_perfect() && link.port.is_some())
        {
            let rng = |d| seed::link_impairment(options.seed, k, d);
            link.up = Some(ImpairedQueue::new(imp.clone(), rng(Direction::Up)));
            link.down = Some(ImpairedQueue::new(imp.clone(), rng(Direction::Down)));
        }
        own.push(link);
    }
    let gcs = match options.gcs {
        Some(peer) => {
            let socket = UdpSocket::bind(skein_udp::addr::ephemeral_for(&peer)).await?;
            ports.push(Port::new(socket, None));
            Some((ports.len() - 1, peer))
        }
        None => None,
    };
    // One reader task per UDP socket stamps each datagram as it lands and hands it over:
    // a setpoint acts at the simulated time it arrives, even under a speed-up, at a cost
    // per datagram rather than per vehicle. Kernel receive stamps serve only the latency
    // probe; without them (or without a probe) an arrival carries the time it was read.
    let (tx, mut arrivals) = tokio::sync::mpsc::unbounded_channel::<Arrival>();
    let mut readers = Vec::new();
    for (p, port) in ports.iter().enumerate() {
        if options.probe.is_some() && Some(p) != gcs.map(|g| g.0) {
            let _ = super::rx_stamp::enable(&port.socket);
        }
        // A run of setpoints for a fleet is one read, not one per vehicle.
        skein_udp::accept_runs(&port.socket);
        readers.push(tokio::spawn(read_udp(port.socket.clone(), p, tx.clone())));
    }
    drop(tx);
    let start = Instant::now();
    let speedup = options.speedup.max(1e-6);
    let mut stats = DecodeStats::default();
    let mut buf = vec![0u8; 65_536];
    let mut datagram = Vec::with_capacity(MAX_DATAGRAM);
    let mut samples = Vec::new();
    let mut interval = tokio::time::interval(TICK);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let probe = options.probe.as_deref();
    let mut batch = Vec::new();
    tokio::pin!(shutdown);
    loop {
        let mut tick = false;
        tokio::select! {
            _ = &mut shutdown => break,
            _ = interval.tick() => tick = true,
            a = arrivals.recv() => {
                batch.extend(a);
                while let Ok(a) = arrivals.try_recv() {
                    batch.push(a);
                }
            }
        }
        let sim_now = Duration::from_secs_f64(start.elapsed().as_secs_f64() * speedup);
        if options.duration.is_some_and(|d| sim_now >= d) {
            break;
        }
        let mut out = Out {
            ports: &mut ports,
            gcs,
            datagram: &mut datagram,
            samples: &mut samples,
            probe,
        };
        if tick {
            // Telemetry due up to now goes out first, each message at its own simulated
            // time; only then is input handled at `sim_now`. (Handling first would advance
            // a vehicle past telemetry it still owes, and stamp it all with one time.)
            for (v, link) in vehicles.iter_mut().zip(own.iter_mut()) {
                out.emit(v, link, sim_now);
            }
            out.ports.iter_mut().for_each(Port::flush);
            for (k, link) in own.iter_mut().enumerate() {
                let deaf = link.cut || link.off;
                if let Some(tcp) = link.tcp.as_mut() {
                    for (header, message, raw) in tcp.poll(&mut buf, &mut stats) {
                        if !deaf {
                            vehicles[k].handle_frame(sim_now, &header, &message, raw.as_bytes());
                        }
                    }
                }
                if let Some(q) = link.up.as_mut() {
                    while let Some(d) = q.pop_due(sim_now) {
                        for (header, message, raw) in decode_datagram_raw(&d, &mut stats) {
                            if !deaf {
                                vehicles[k].handle_frame(sim_now, &header, &message, raw.as_bytes());
                            }
                        }
                    }
                }
            }
        }
        for a in batch.drain(..) {
            if Some(a.port) == gcs.map(|g| g.0) {
                for (header, message, raw) in decode_datagram_raw(&a.bytes, &mut stats) {
                    let target = target_system(&message);
                    for (v, link) in vehicles.iter_mut().zip(own.iter_mut()) {
                        let own_id = v.config().system_id;
                        if (target == 0 || target == own_id) && !link.off {
                            out.emit(v, link, sim_now);
                            v.handle_frame(sim_now, &header, &message, raw.as_bytes());
                            out.emit(v, link, sim_now);
                        }
                        // PX4 forwards what its GCS link hears onto its offboard link (both
                        // started with `-f`, `px4-rc.mavlink`; `Mavlink::forward_message`
                        // passes on what is not for this system alone), and ArduPilot routes
                        // alike: the ground station's HEARTBEAT reaches the bridge.
                        if target != own_id {
                            out.forward(link, raw.as_bytes(), sim_now);
                        }
                    }
                }
                continue;
            }
            if !out.ports[a.port].shared() {
                let k = out.ports[a.port].members[0];
                out.arrive(
                    &mut vehicles[k],
                    &mut own[k],
                    &a,
                    Received::Datagram(&a.bytes),
                    sim_now,
                    &mut stats,
                );
                continue;
            }
            // A fleet's socket: each frame to the vehicle it is for (its own impairment
            // then sees it as that vehicle's radio would).
            for (header, message, raw) in decode_datagram_raw(&a.bytes, &mut stats) {
                let target = target_system(&message);
                for i in 0..out.ports[a.port].recipients(target).len() {
                    let k = out.ports[a.port].recipients(target)[i];
                    let frame = (&header, &message, raw.as_bytes());
                    out.arrive(
                        &mut vehicles[k],
                        &mut own[k],
                        &a,
                        Received::Frame(frame),
                        sim_now,
                        &mut stats,
                    );
                }
            }
        }
        if tick {
            let mut fleet = Fleet {
                vehicles: &mut vehicles,
                links: &mut own,
                seed: options.seed,
            };
            observe(sim_now, &mut fleet);
        }
        // Nothing waits past the pass that made it.
        ports.iter_mut().for_each(Port::flush);
    }
    for r in readers {
        r.abort();
    }
    Ok((vehicles, stats))
}

/// A datagram from a UDP socket, stamped when it landed in the socket (the kernel's
/// receive timestamp, with a latency probe) or when it was read.
struct Arrival {
    /// The socket it arrived on (an index into the run's [`Port`]s).
    port: usize,
    from: SocketAddr,
    at: std::time::Instant,
    bytes: Vec<u8>,
}

async fn read_udp(socket: Arc<UdpSocket>, port: usize, tx: tokio::sync::mpsc::UnboundedSender<Arrival>) {
    let mut buf = vec![0u8; 65_536];
    loop {
        // Errors (an ICMP port unreachable from a peer not listening yet) are skipped.
        if let Ok(read) = super::rx_stamp::recv_from(&socket, &mut buf).await {
            for datagram in read.datagrams(&buf) {
                let arrival = Arrival {
                    port,
                    from: read.from,
                    at: read.at,
                    bytes: datagram.to_vec(),
                };
                if tx.send(arrival).is_err() {
                    return;
                }
            }
        } else if tx.is_closed() {
            return;
        }
    }
}

/// What arrived for one vehicle: a datagram of its own socket, or one frame, already
/// decoded, of a fleet's datagram.
enum Received<'a> {
    Datagram(&'a [u8]),
    Frame((&'a MavHeader, &'a MavMessage, &'a [u8])),
}

/// Where vehicles' messages go out.
struct Out<'a> {
    ports: &'a mut [Port],
    /// The shared GCS link's port and where it sends.
    gcs: Option<(usize, SocketAddr)>,
    datagram: &'a mut Vec<u8>,
    /// The probe's LOCAL_POSITION_NED samples in `datagram`: their time_boot_ms, and
    /// whether the vehicle was under offboard control (owed a setpoint) when it sent them.
    samples: &'a mut Vec<(u32, bool)>,
    probe: Option<&'a std::sync::Mutex<super::probe::LatencyProbe>>,
}

impl Out<'_> {
    /// Steps `v` to `sim_now` and sends what it emits on the way: everything in one tick
    /// goes out as one datagram (frames are self-delimiting, and MAVLink parsers read
    /// datagrams as byte streams), one datagram per vehicle and link instead of one per
    /// message, each message still made at its own simulated time.
    fn emit(&mut self, v: &mut Vehicle, link: &mut Link, sim_now: Duration) {
        if link.off {
            return;
        }
        self.datagram.clear();
        self.samples.clear();
        loop {
            let due = v.poll_timeout().min(sim_now);
            v.step(due);
            while let Some(t) = v.poll_transmit(due) {
                let frame = v.seal(encode(t.header, &t.message));
                if self.datagram.len() + frame.len() > MAX_DATAGRAM {
                    self.send(link, due);
                    self.datagram.clear();
                    self.samples.clear();
                }
                if let (Some(_), MavMessage::LOCAL_POSITION_NED(l)) = (self.probe, &t.message) {
                    self.samples.push((l.time_boot_ms, v.mode() == Mode::External));
                }
                self.datagram.extend_from_slice(&frame);
            }
            if due >= sim_now {
                break;
            }
        }
        if !self.datagram.is_empty() {
            self.send(link, sim_now);
        }
        self.flush_due(link, sim_now);
        while v.poll_event().is_some() {}
    }

    /// What arrived for vehicle `v` on its own link: through the link's impairment if it
    /// has one (as bytes, decoded when they come out), else handled now.
    fn arrive(
        &mut self,
        v: &mut Vehicle,
        link: &mut Link,
        a: &Arrival,
        received: Received<'_>,
        sim_now: Duration,
        stats: &mut DecodeStats,
    ) {
        if link.cut || link.off {
            return;
        }
        self.emit(v, link, sim_now);
        if link.peer.is_none() {
            link.peer = Some(a.from);
        }
        match (link.up.as_mut(), received) {
            (Some(q), Received::Datagram(bytes)) => q.push(sim_now, bytes),
            (Some(q), Received::Frame((_, _, bytes))) => q.push(sim_now, bytes),
            (None, Received::Datagram(bytes)) => {
                for (header, message, raw) in decode_datagram_raw(bytes, stats) {
                    self.note_setpoint(link.index, &message, a.at);
                    v.handle_frame(sim_now, &header, &message, raw.as_bytes());
                }
            }
            (None, Received::Frame((header, message, bytes))) => {
                self.note_setpoint(link.index, message, a.at);
                v.handle_frame(sim_now, header, message, bytes);
            }
        }
        // Replies (acknowledgements, requested messages) go out now.
        self.emit(v, link, sim_now);
    }

    /// The latency probe's end: a setpoint for vehicle `k` landed at `at`.
    fn note_setpoint(&self, k: usize, message: &MavMessage, at: std::time::Instant) {
        if let (Some(p), MavMessage::SET_ATTITUDE_TARGET(sp)) = (self.probe, message) {
            p.lock().expect("probe").on_setpoint(k, sp.time_boot_ms, at);
        }
    }

    /// Sends the datagram on the vehicle's own link (through its impairment) and the shared
    /// GCS link; the probe's samples in it are stamped as it is handed to its socket (a
    /// fleet's may hold it a few µs more: inside the measured latency). A full socket buffer or
    /// an absent peer drops the datagram, as UDP would; it never stops the other vehicles.
    fn send(&mut self, own: &mut Link, now: Duration) {
        let datagram = &self.datagram[..];
        if !own.cut {
            if let Some(tcp) = own.tcp.as_mut() {
                tcp.send(datagram);
            }
            match own.down.as_mut() {
                Some(q) => q.push(now, datagram),
                None => {
                    if let (Some(p), Some(peer)) = (own.port, own.peer) {
                        if let Some(probe) = self.probe.filter(|_| !self.samples.is_empty()) {
                            let at = std::time::Instant::now();
                            let mut probe = probe.lock().expect("probe");
                            for &(t, commanded) in self.samples.iter() {
                                probe.on_sample_sent(own.index, t, commanded, at);
                            }
                        }
                        self.ports[p].send(datagram, peer);
                    }
                }
            }
        }
        if let Some((g, peer)) = self.gcs {
            let _ = self.ports[g].socket.try_send_to(datagram, peer);
        }
    }

    /// Passes a ground station's frame, byte for byte, onto the vehicle's own link (never
    /// back to the GCS link).
    fn forward(&mut self, own: &mut Link, bytes: &[u8], now: Duration) {
        if own.cut || own.off {
            return;
        }
        if let Some(tcp) = own.tcp.as_mut() {
            tcp.send(bytes);
        }
        match own.down.as_mut() {
            Some(q) => q.push(now, bytes),
            None => {
                if let (Some(p), Some(peer)) = (own.port, own.peer) {
                    self.ports[p].send(bytes, peer);
                }
            }
        }
    }

    /// Sends what an impaired link has let through by `now`.
    fn flush_due(&mut self, own: &mut Link, now: Duration) {
        if let (Some(q), Some(p), Some(peer)) = (own.down.as_mut(), own.port, own.peer) {
            while let Some(d) = q.pop_due(now) {
                self.ports[p].send(&d, peer);
            }
        }
    }
}

/// Datagrams stay below a typical path MTU.
const MAX_DATAGRAM: usize = 1200;

/// The target system of a message, 0 (broadcast) when it has none.
fn target_system(message: &MavMessage) -> u8 {
    message.target_system_id().unwrap_or(0)
}
