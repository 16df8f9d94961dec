//! TCP links: `tcpin:` accepts any number of clients (every vehicle message goes to all of
//! them), `tcpout:` connects out and reconnects once a second when the peer goes away.
//! Non-blocking std sockets, polled by the SITL loop each tick.

use std::io::{ErrorKind, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::time::{Duration, Instant};

use skein_protocol::codec::{DecodeStats, RawDecoded, StreamDecoder};

/// A slow client may fall this far behind before it is dropped.
const MAX_PENDING: usize = 1 << 20;
const RECONNECT: Duration = Duration::from_secs(1);

struct Client {
    stream: TcpStream,
    decoder: StreamDecoder,
    pending: Vec<u8>,
}

impl Client {
    fn new(stream: TcpStream) -> std::io::Result<Self> {
        stream.set_nonblocking(true)?;
        let _ = stream.set_nodelay(true);
        Ok(Self {
            stream,
            decoder: StreamDecoder::default(),
            pending: Vec::new(),
        })
    }

    /// Reads what is there; `false` when the connection is gone.
    fn read(&mut self, buf: &mut [u8], out: &mut Vec<RawDecoded>, stats: &mut DecodeStats) -> bool {
        loop {
            match self.stream.read(buf) {
                Ok(0) => return false,
                Ok(n) => out.extend(self.decoder.push_raw(&buf[..n], stats)),
                Err(e) if e.kind() == ErrorKind::WouldBlock => return true,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => return false,
            }
        }
    }

    /// Writes what it can; `false` when the connection is gone or hopelessly behind.
    fn flush(&mut self) -> bool {
        while !self.pending.is_empty() {
            match self.stream.write(&self.pending) {
                Ok(0) => return false,
                Ok(n) => {
                    self.pending.drain(..n);
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => return false,
            }
        }
        self.pending.len() <= MAX_PENDING
    }
}

/// One vehicle's TCP link.
pub struct TcpSide {
    listener: Option<TcpListener>,
    connect_to: Option<SocketAddr>,
    next_connect: Instant,
    clients: Vec<Client>,
}

impl TcpSide {
    /// `tcpin:ADDR`.
    pub fn listen(addr: SocketAddr) -> std::io::Result<Self> {
        let listener = TcpListener::bind(addr)?;
        listener.set_nonblocking(true)?;
        Ok(Self {
            listener: Some(listener),
            connect_to: None,
            next_connect: Instant::now(),
            clients: Vec::new(),
        })
    }

    /// `tcpout:ADDR`.
    pub fn connect(addr: SocketAddr) -> Self {
        Self {
            listener: None,
            connect_to: Some(addr),
            next_connect: Instant::now(),
            clients: Vec::new(),
        }
    }

    pub fn local_addr(&self) -> Option<SocketAddr> {
        self.listener.as_ref().and_then(|l| l.local_addr().ok())
    }

    /// Accepts or (re)connects, then reads every client. Returns the frames received.
    pub fn poll(&mut self, buf: &mut [u8], stats: &mut DecodeStats) -> Vec<RawDecoded> {
        if let Some(listener) = &self.listener {
            while let Ok((stream, _)) = listener.accept() {
                if let Ok(c) = Client::new(stream) {
                    self.clients.push(c);
                }
            }
        }
        if let Some(addr) = self.connect_to {
            if self.clients.is_empty() && Instant::now() >= self.next_connect {
                self.next_connect = Instant::now() + RECONNECT;
                if let Ok(c) =
                    TcpStream::connect_timeout(&addr, Duration::from_millis(100)).and_then(Client::new)
                {
                    self.clients.push(c);
                }
            }
        }
        let mut out = Vec::new();
        self.clients.retain_mut(|c| c.read(buf, &mut out, stats));
        out
    }

    /// Queues bytes for every client and writes what the sockets take.
    pub fn send(&mut self, bytes: &[u8]) {
        for c in &mut self.clients {
            c.pending.extend_from_slice(bytes);
        }
        self.clients.retain_mut(Client::flush);
    }
}
