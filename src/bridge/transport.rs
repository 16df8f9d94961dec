//! The bridge's transports, tokio side. A UDP link's socket is read by the service loop
//! itself, many datagrams per system call (`skein_udp`), so a sample is handled and
//! answered before the next batch is read; a reader task per TCP client or serial device
//! feeds one channel of [`Input`]. The service owns the send halves.
//!
//! Skein opens its own sockets rather than the `mavlink` crate's connections (MAVLINK.md):
//! one `udpin` port may serve many vehicles, so replies must go to each system's own source
//! address, not the last sender's; `tcpin` must take any number of clients. Every datagram
//! and byte stream is parsed with the SITL's CRC-checked codec, so garbage is dropped and
//! counted, never trusted.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use mavlink::dialects::common::MavMessage;
use mavlink::MavHeader;
use skein_protocol::codec::{DecodeStats, RawDecoded, RawFrame, StreamDecoder};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;

use super::core::{LinkId, PeerId};
use skein_protocol::connection::Connection;

/// Where a frame came from on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    Udp(SocketAddr),
    /// A TCP client or a serial device, numbered by its link.
    Stream(u64),
}

/// What the reader tasks report.
// Frames are nearly every input, so boxing them would only add an allocation per message.
#[allow(clippy::large_enum_variant)]
#[derive(Debug)]
pub enum Input {
    Frame {
        link: LinkId,
        source: Source,
        header: MavHeader,
        message: MavMessage,
        /// The frame's bytes as they came, for the tlog.
        raw: RawFrame,
    },
    /// A stream peer (TCP client, serial device) is ready; bytes for it go to `tx`.
    StreamOpened {
        link: LinkId,
        id: u64,
        tx: mpsc::UnboundedSender<Vec<u8>>,
    },
    StreamClosed {
        link: LinkId,
        id: u64,
    },
    /// Bytes that were not valid MAVLink 2 frames.
    Rejected {
        link: LinkId,
        count: u64,
    },
}

/// The send side of one link.
pub enum Sender {
    Udp {
        socket: Arc<UdpSocket>,
        /// `udpout`'s fixed peer.
        fixed: Option<SocketAddr>,
    },
    Stream,
}

/// Per-link peer bookkeeping: stable [`PeerId`]s for sources, and where to send.
#[derive(Debug, Default)]
pub struct Peers {
    ids: HashMap<Source, PeerId>,
    addrs: Vec<Source>,
    streams: HashMap<u64, mpsc::UnboundedSender<Vec<u8>>>,
}

/// The most sources one link remembers. A flood of well-formed frames from ever new
/// source ports would otherwise grow the table without bound (and every HEARTBEAT goes
/// to each source heard); beyond this, frames from new sources are refused and counted.
pub const MAX_PEERS_PER_LINK: usize = 1024;

impl Peers {
    /// The id of `source`, registering it if new; `None` when the link already knows
    /// [`MAX_PEERS_PER_LINK`] sources.
    pub fn id(&mut self, source: Source) -> Option<PeerId> {
        if let Some(&id) = self.ids.get(&source) {
            return Some(id);
        }
        if self.addrs.len() >= MAX_PEERS_PER_LINK {
            return None;
        }
        let id = self.addrs.len() as PeerId;
        self.ids.insert(source, id);
        self.addrs.push(source);
        Some(id)
    }

    pub fn source(&self, id: PeerId) -> Option<Source> {
        self.addrs.get(id as usize).copied()
    }

    pub fn sources(&self) -> impl Iterator<Item = Source> + '_ {
        self.addrs.iter().copied()
    }

    pub fn open_stream(&mut self, id: u64, tx: mpsc::UnboundedSender<Vec<u8>>) {
        self.id(Source::Stream(id));
        self.streams.insert(id, tx);
    }

    pub fn close_stream(&mut self, id: u64) {
        self.streams.remove(&id);
    }

    /// Sends `bytes` to one source (a stream may have closed: then nothing happens).
    pub fn send_stream(&self, id: u64, bytes: &[u8]) {
        if let Some(tx) = self.streams.get(&id) {
            let _ = tx.send(bytes.to_vec());
        }
    }

    pub fn stream_ids(&self) -> impl Iterator<Item = u64> + '_ {
        self.streams.keys().copied()
    }
}

/// Opens `connection` as link `link`, spawning its stream reader tasks on the current
/// runtime (a UDP socket is the service loop's to read).
pub async fn open(
    link: LinkId,
    connection: &Connection,
    inputs: mpsc::UnboundedSender<Input>,
) -> std::io::Result<Sender> {
    match connection {
        Connection::UdpIn(addr) => {
            let socket = Arc::new(UdpSocket::bind(addr).await?);
            skein_udp::buffers::enlarge(&socket);
            skein_udp::accept_runs(&socket);
            Ok(Sender::Udp { socket, fixed: None })
        }
        Connection::UdpOut(peer) => {
            let socket = Arc::new(UdpSocket::bind(skein_udp::addr::ephemeral_for(peer)).await?);
            skein_udp::buffers::enlarge(&socket);
            skein_udp::accept_runs(&socket);
            Ok(Sender::Udp {
                socket,
                fixed: Some(*peer),
            })
        }
        Connection::TcpIn(addr) => {
            let listener = TcpListener::bind(addr).await?;
            tokio::spawn(async move {
                let mut next_id = 0u64;
                while let Ok((stream, _)) = listener.accept().await {
                    let _ = stream.set_nodelay(true);
                    tokio::spawn(serve_stream(link, next_id, stream, inputs.clone()));
                    next_id += 1;
                }
            });
            Ok(Sender::Stream)
        }
        Connection::TcpOut(addr) => {
            let addr = *addr;
            tokio::spawn(async move {
                // Reconnect forever, as a GCS does to ArduPilot SITL's 5760.
                let mut id = 0u64;
                loop {
                    match TcpStream::connect(addr).await {
                        Ok(stream) => {
                            let _ = stream.set_nodelay(true);
                            serve_stream(link, id, stream, inputs.clone()).await;
                            id += 1;
                        }
                        Err(_) => tokio::time::sleep(Duration::from_millis(250)).await,
                    }
                    if inputs.is_closed() {
                        return;
                    }
                }
            });
            Ok(Sender::Stream)
        }
        Connection::Serial { path, baud } => {
            let stream = super::serial::open(path, *baud)?;
            tokio::spawn(serve_stream(link, 0, stream, inputs));
            Ok(Sender::Stream)
        }
    }
}

/// Hands decoded frames (and the count of rejected bytes) to the service; false once the
/// service has gone.
fn forward(
    link: LinkId,
    source: Source,
    frames: Vec<RawDecoded>,
    stats: &DecodeStats,
    inputs: &mpsc::UnboundedSender<Input>,
) -> bool {
    for (header, message, raw) in frames {
        let frame = Input::Frame {
            link,
            source,
            header,
            message,
            raw,
        };
        if inputs.send(frame).is_err() {
            return false;
        }
    }
    if stats.rejected > 0 {
        let _ = inputs.send(Input::Rejected {
            link,
            count: stats.rejected,
        });
    }
    true
}

/// Reads frames from a byte stream and writes what the service queues for it.
pub(crate) async fn serve_stream<S>(link: LinkId, id: u64, stream: S, inputs: mpsc::UnboundedSender<Input>)
where
    S: tokio::io::AsyncRead + tokio::io::AsyncWrite + Unpin + Send + 'static,
{
    let (mut reader, mut writer) = tokio::io::split(stream);
    let (tx, mut rx) = mpsc::unbounded_channel::<Vec<u8>>();
    if inputs.send(Input::StreamOpened { link, id, tx }).is_err() {
        return;
    }
    let write = tokio::spawn(async move {
        while let Some(bytes) = rx.recv().await {
            if writer.write_all(&bytes).await.is_err() {
                return;
            }
        }
    });
    let mut decoder = StreamDecoder::default();
    let mut buf = vec![0u8; 16_384];
    loop {
        let n = match reader.read(&mut buf).await {
            Ok(0) | Err(_) => break,
            Ok(n) => n,
        };
        let mut stats = DecodeStats::default();
        let frames = decoder.push_raw(&buf[..n], &mut stats);
        if !forward(link, Source::Stream(id), frames, &stats, &inputs) {
            break;
        }
    }
    write.abort();
    let _ = inputs.send(Input::StreamClosed { link, id });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_link_remembers_a_bounded_number_of_sources() {
        let mut p = Peers::default();
        let source = |k: usize| Source::Udp(SocketAddr::from(([127, 0, 0, 1], 10_000 + k as u16)));
        for k in 0..MAX_PEERS_PER_LINK {
            assert_eq!(p.id(source(k)), Some(k as PeerId));
        }
        // A new one beyond the bound is refused; known ones keep their ids.
        assert_eq!(p.id(source(MAX_PEERS_PER_LINK)), None);
        assert_eq!(p.id(source(7)), Some(7));
        assert_eq!(p.sources().count(), MAX_PEERS_PER_LINK);
    }
}
