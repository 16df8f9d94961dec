//! A UDP relay between one SITL vehicle and the bridge, on loopback, that can inject frames
//! of its own towards the bridge: the hostile radio in the middle.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// What the relay did.
#[derive(Debug, Default, Clone, Copy)]
pub struct RelayStats {
    pub up: u64,
    pub down: u64,
    pub injected: u64,
}

pub struct Relay {
    /// The port the SITL vehicle sends to.
    pub port: u16,
    stop: Arc<AtomicBool>,
    handle: Option<JoinHandle<RelayStats>>,
}

impl Relay {
    /// Relays between the SITL (which sends to [`Relay::port`]) and the bridge at `bridge`,
    /// for at most `limit`. Every loop, `inject(elapsed)` returns the frames to send to the
    /// bridge now, from the relay's own socket: the same source address the vehicle's
    /// frames come from, as an attacker on the radio link would be.
    pub fn start(
        bridge: SocketAddr,
        limit: Duration,
        mut inject: impl FnMut(Duration) -> Vec<Vec<u8>> + Send + 'static,
    ) -> Self {
        let sitl_side = UdpSocket::bind("127.0.0.1:0").unwrap();
        let bridge_side = UdpSocket::bind("127.0.0.1:0").unwrap();
        sitl_side.set_nonblocking(true).unwrap();
        bridge_side.set_nonblocking(true).unwrap();
        let port = sitl_side.local_addr().unwrap().port();
        let stop = Arc::new(AtomicBool::new(false));
        let stopped = stop.clone();
        let handle = std::thread::spawn(move || {
            let start = Instant::now();
            let mut stats = RelayStats::default();
            let mut sitl: Option<SocketAddr> = None;
            let mut buf = [0u8; 2048];
            while !stopped.load(Ordering::Relaxed) && start.elapsed() < limit {
                let mut busy = false;
                while let Ok((n, from)) = sitl_side.recv_from(&mut buf) {
                    sitl = Some(from);
                    let _ = bridge_side.send_to(&buf[..n], bridge);
                    stats.up += 1;
                    busy = true;
                }
                while let Ok((n, _)) = bridge_side.recv_from(&mut buf) {
                    if let Some(to) = sitl {
                        let _ = sitl_side.send_to(&buf[..n], to);
                        stats.down += 1;
                    }
                    busy = true;
                }
                for frame in inject(start.elapsed()) {
                    let _ = bridge_side.send_to(&frame, bridge);
                    stats.injected += 1;
                }
                if !busy {
                    std::thread::sleep(Duration::from_micros(200));
                }
            }
            stats
        });
        Self {
            port,
            stop,
            handle: Some(handle),
        }
    }

    pub fn finish(mut self) -> RelayStats {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
