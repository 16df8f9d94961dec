//! One task drives every vehicle: it advances simulated time at `speedup` × real time,
//! steps the vehicles, sends what they emit, and hands them what arrives.
//!
//! Links, as PX4 SITL: vehicle k (sysid k) sends to `udpout:127.0.0.1:{14539+k}` from its
//! own socket, and replies go back to that socket; an optional shared GCS link sends every
//! vehicle's messages to one address (default `127.0.0.1:14550`), so that one ground station
//! sees the fleet, and routes what comes back by target system.

use std::future::Future;
use std::net::SocketAddr;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::Message;
use tokio::net::UdpSocket;
use tokio::time::Instant;

use super::codec::{decode_datagram, encode, DecodeStats};
use super::impair::{ImpairedQueue, Impairment};
use super::tcp::TcpSide;
use crate::vehicle::Vehicle;

/// Where a vehicle's own link sends.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinkSpec {
    /// `udpout:HOST:PORT`: send to the peer from an ephemeral local socket.
    UdpOut(SocketAddr),
    /// `udpin:HOST:PORT`: listen, and answer whoever spoke last.
    UdpIn(SocketAddr),
    /// `tcpin:HOST:PORT`: accept any number of clients; messages go to all of them.
    TcpIn(SocketAddr),
    /// `tcpout:HOST:PORT`: connect out (and reconnect), as to ArduPilot SITL's 5760.
    TcpOut(SocketAddr),
}

impl LinkSpec {
    /// Parses `udpout:127.0.0.1:14540`, `udpin:0.0.0.0:14540`, `tcpin:…` or `tcpout:…`.
    pub fn parse(s: &str) -> Result<Self, String> {
        let (scheme, addr) = s
            .split_once(':')
            .ok_or_else(|| format!("`{s}` has no scheme (udpin:, udpout:, tcpin:, tcpout:)"))?;
        let addr: SocketAddr = addr
            .parse()
            .map_err(|e| format!("`{addr}` is not HOST:PORT: {e}"))?;
        match scheme {
            "udpout" => Ok(LinkSpec::UdpOut(addr)),
            "udpin" => Ok(LinkSpec::UdpIn(addr)),
            "tcpin" => Ok(LinkSpec::TcpIn(addr)),
            "tcpout" => Ok(LinkSpec::TcpOut(addr)),
            other => Err(format!(
                "unsupported scheme `{other}:` (udpin:, udpout:, tcpin:, tcpout:)"
            )),
        }
    }
}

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
}

struct Link {
    /// A UDP link's socket, or `None` for TCP.
    socket: Option<UdpSocket>,
    tcp: Option<TcpSide>,
    /// Where to send: the configured peer, or the last sender for `udpin`.
    peer: Option<SocketAddr>,
    /// Impairments towards the vehicle (`up`) and from it (`down`); `None` when perfect.
    up: Option<ImpairedQueue>,
    down: Option<ImpairedQueue>,
}

async fn open(spec: &LinkSpec) -> std::io::Result<Link> {
    Ok(match spec {
        LinkSpec::UdpOut(peer) => {
            let local: SocketAddr = if peer.is_ipv4() { "127.0.0.1:0" } else { "[::1]:0" }
                .parse()
                .expect("literal");
            Link {
                socket: Some(UdpSocket::bind(local).await?),
                tcp: None,
                peer: Some(*peer),
                up: None,
                down: None,
            }
        }
        LinkSpec::UdpIn(addr) => Link {
            socket: Some(UdpSocket::bind(addr).await?),
            tcp: None,
            peer: None,
            up: None,
            down: None,
        },
        LinkSpec::TcpIn(addr) => Link {
            socket: None,
            tcp: Some(TcpSide::listen(*addr)?),
            peer: None,
            up: None,
            down: None,
        },
        LinkSpec::TcpOut(addr) => Link {
            socket: None,
            tcp: Some(TcpSide::connect(*addr)),
            peer: None,
            up: None,
            down: None,
        },
    })
}

/// Real time between loop iterations; the vehicles step in simulated plant steps inside.
const TICK: Duration = Duration::from_millis(1);

/// Runs `vehicles` on `links` (one per vehicle) until `shutdown` completes or the duration
/// is reached. Returns the vehicles, for inspection, and the decode statistics.
pub async fn run(
    vehicles: Vec<Vehicle>,
    links: &[LinkSpec],
    options: &SitlOptions,
    shutdown: impl Future<Output = ()>,
) -> std::io::Result<(Vec<Vehicle>, DecodeStats)> {
    run_observed(vehicles, links, options, shutdown, |_, _| {}).await
}

/// [`run`], calling `observe(sim_now, vehicles)` after every tick: how `skein run` samples
/// the true state for its metrics.
pub async fn run_observed(
    mut vehicles: Vec<Vehicle>,
    links: &[LinkSpec],
    options: &SitlOptions,
    shutdown: impl Future<Output = ()>,
    mut observe: impl FnMut(Duration, &[Vehicle]),
) -> std::io::Result<(Vec<Vehicle>, DecodeStats)> {
    assert_eq!(vehicles.len(), links.len(), "one link per vehicle");
    let mut own = Vec::with_capacity(links.len());
    for (k, spec) in links.iter().enumerate() {
        let mut link = open(spec).await?;
        // Impairments act on datagrams, so on UDP links only.
        if let Some(imp) = options
            .impairments
            .get(k)
            .filter(|i| !i.is_perfect() && link.socket.is_some())
        {
            let seed = |dir: u64| options.seed ^ (k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (dir << 63);
            link.up = Some(ImpairedQueue::new(imp.clone(), seed(0)));
            link.down = Some(ImpairedQueue::new(imp.clone(), seed(1)));
        }
        own.push(link);
    }
    let gcs = match options.gcs {
        Some(peer) => open(&LinkSpec::UdpOut(peer)).await?.socket,
        None => None,
    };
    let start = Instant::now();
    let speedup = options.speedup.max(1e-6);
    let mut stats = DecodeStats::default();
    let mut buf = vec![0u8; 65_536];
    let mut datagram = Vec::with_capacity(MAX_DATAGRAM);
    let mut interval = tokio::time::interval(TICK);
    interval.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            _ = interval.tick() => {}
            // A datagram is handled as soon as it lands, not at the next tick: under a
            // speed-up, one tick is several simulated milliseconds of added latency.
            _ = any_readable(&own, gcs.as_ref()) => {}
        }
        let sim_now = Duration::from_secs_f64(start.elapsed().as_secs_f64() * speedup);
        if options.duration.is_some_and(|d| sim_now >= d) {
            break;
        }
        // Telemetry due up to now goes out first, each message at its own simulated time;
        // only then is what arrived handled at `sim_now`. (Handling first would advance a
        // vehicle past telemetry it still owes, and stamp it all with the same time.)
        emit_all(
            &mut vehicles,
            &mut own,
            gcs.as_ref(),
            options.gcs,
            &mut datagram,
            sim_now,
        );
        // Receive everything waiting, per link; each datagram is parsed on its own.
        for (k, link) in own.iter_mut().enumerate() {
            if let Some(tcp) = link.tcp.as_mut() {
                for (header, message) in tcp.poll(&mut buf, &mut stats) {
                    vehicles[k].handle_message(sim_now, &header, &message);
                }
            }
            let Some(socket) = link.socket.as_ref() else {
                continue;
            };
            while let Some((n, from)) = recv_one(socket, &mut buf) {
                if link.peer.is_none() {
                    link.peer = Some(from);
                }
                match link.up.as_mut() {
                    Some(q) => q.push(sim_now, &buf[..n]),
                    None => {
                        for (header, message) in decode_datagram(&buf[..n], &mut stats) {
                            vehicles[k].handle_message(sim_now, &header, &message);
                        }
                    }
                }
            }
            if let Some(q) = link.up.as_mut() {
                while let Some(d) = q.pop_due(sim_now) {
                    for (header, message) in decode_datagram(&d, &mut stats) {
                        vehicles[k].handle_message(sim_now, &header, &message);
                    }
                }
            }
        }
        if let Some(socket) = &gcs {
            while let Some((n, _)) = recv_one(socket, &mut buf) {
                for (header, message) in decode_datagram(&buf[..n], &mut stats) {
                    let target = target_system(&message);
                    for v in vehicles.iter_mut() {
                        if target == 0 || target == v.config().system_id {
                            v.handle_message(sim_now, &header, &message);
                        }
                    }
                }
            }
        }
        emit_all(
            &mut vehicles,
            &mut own,
            gcs.as_ref(),
            options.gcs,
            &mut datagram,
            sim_now,
        );
        observe(sim_now, &vehicles);
    }
    Ok((vehicles, stats))
}

/// The next waiting datagram, if any. Errors other than "nothing waiting" (an ICMP port
/// unreachable from a peer that is not listening yet) are consumed and skipped, so that the
/// socket's readiness clears instead of waking the loop forever.
fn recv_one(socket: &UdpSocket, buf: &mut [u8]) -> Option<(usize, SocketAddr)> {
    for _ in 0..64 {
        match socket.try_recv_from(buf) {
            Ok(x) => return Some(x),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => return None,
            Err(_) => continue,
        }
    }
    None
}

/// Resolves when any UDP socket has a datagram waiting.
async fn any_readable(own: &[Link], gcs: Option<&UdpSocket>) {
    std::future::poll_fn(|cx| {
        let sockets = own.iter().filter_map(|l| l.socket.as_ref()).chain(gcs);
        // Poll them all, so that every one registers its waker.
        let mut ready = false;
        for socket in sockets {
            ready |= socket.poll_recv_ready(cx).is_ready();
        }
        if ready {
            std::task::Poll::Ready(())
        } else {
            std::task::Poll::Pending
        }
    })
    .await
}

/// Steps every vehicle to `sim_now` and sends what it emits on the way.
fn emit_all(
    vehicles: &mut [Vehicle],
    own: &mut [Link],
    gcs: Option<&UdpSocket>,
    gcs_peer: Option<SocketAddr>,
    datagram: &mut Vec<u8>,
    sim_now: Duration,
) {
    for (k, v) in vehicles.iter_mut().enumerate() {
        // Everything a vehicle emits in one tick goes out as one datagram (frames are
        // self-delimiting, and MAVLink parsers read datagrams as byte streams): one
        // system call per vehicle and link per tick instead of one per message. Each
        // message is still made at its own simulated time.
        datagram.clear();
        loop {
            let due = v.poll_timeout().min(sim_now);
            v.step(due);
            while let Some(t) = v.poll_transmit(due) {
                let frame = encode(t.header, &t.message);
                if datagram.len() + frame.len() > MAX_DATAGRAM {
                    send(&mut own[k], gcs, gcs_peer, datagram, due);
                    datagram.clear();
                }
                datagram.extend_from_slice(&frame);
            }
            if due >= sim_now {
                break;
            }
        }
        if !datagram.is_empty() {
            send(&mut own[k], gcs, gcs_peer, datagram, sim_now);
        }
        flush_due(&mut own[k], sim_now);
        while v.poll_event().is_some() {}
    }
}

/// Datagrams stay below a typical path MTU.
const MAX_DATAGRAM: usize = 1200;

/// Sends on the vehicle's own link (through its impairment) and the shared GCS link. A full
/// socket buffer or an absent peer drops the datagram, as UDP would; it never stops the
/// other vehicles.
fn send(
    own: &mut Link,
    gcs: Option<&UdpSocket>,
    gcs_peer: Option<SocketAddr>,
    datagram: &[u8],
    now: Duration,
) {
    if let Some(tcp) = own.tcp.as_mut() {
        tcp.send(datagram);
    }
    match own.down.as_mut() {
        Some(q) => q.push(now, datagram),
        None => {
            if let (Some(socket), Some(peer)) = (&own.socket, own.peer) {
                let _ = socket.try_send_to(datagram, peer);
            }
        }
    }
    if let (Some(socket), Some(peer)) = (gcs, gcs_peer) {
        let _ = socket.try_send_to(datagram, peer);
    }
}

/// Sends what an impaired link has let through by `now`.
fn flush_due(own: &mut Link, now: Duration) {
    if let (Some(q), Some(socket), Some(peer)) = (own.down.as_mut(), &own.socket, own.peer) {
        while let Some(d) = q.pop_due(now) {
            let _ = socket.try_send_to(&d, peer);
        }
    }
}

/// The target system of a message, 0 (broadcast) when it has none.
fn target_system(message: &MavMessage) -> u8 {
    message.target_system_id().unwrap_or(0)
}
