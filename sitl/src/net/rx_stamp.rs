//! When a datagram reached the vehicle's socket: the kernel's receive timestamp
//! (`SO_TIMESTAMPNS`, Linux), not the moment the SITL's loop got round to reading it.
//!
//! The latency probe measures the bridge, so a setpoint counts from its arrival at the
//! socket; how soon the emulator then acts on it is the emulator's business (a real
//! autopilot's MAVLink receiver thread reads it at once). Elsewhere, on sockets that did not
//! ask, and if the option is refused, the time of the read stands in. (Seen here: the first
//! datagrams after the first socket asks may carry the read's time; the test lets one
//! through first.)
//!
//! A socket may also take a sender's segmented run of datagrams (UDP GSO, as the bridge's
//! batches send a fleet's setpoints) in one read (`UDP_GRO`, [`skein_udp::accept_runs`]): the read then says the
//! datagrams' length, and the caller cuts the bytes back into them.

use std::io;
use std::net::SocketAddr;
use std::time::Instant;

use tokio::io::Interest;
use tokio::net::UdpSocket;

/// Asks the kernel to timestamp every datagram `socket` receives.
pub fn enable(socket: &UdpSocket) -> io::Result<()> {
    imp::enable(socket)
}

/// What one read took.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Read {
    /// Bytes read: one datagram, or a run of them.
    pub len: usize,
    /// The length of each datagram in the run (the last may be shorter); `len` for one.
    pub datagram_len: usize,
    pub from: SocketAddr,
    /// When it reached the socket.
    pub at: Instant,
}

impl Read {
    /// The datagrams in `buf[..len]`.
    pub fn datagrams<'a>(&self, buf: &'a [u8]) -> impl Iterator<Item = &'a [u8]> {
        buf[..self.len].chunks(self.datagram_len.max(1))
    }
}

/// Receives one datagram, or one run of them: see [`Read`].
pub async fn recv_from(socket: &UdpSocket, buf: &mut [u8]) -> io::Result<Read> {
    socket
        .async_io(Interest::READABLE, || imp::try_recv_from(socket, buf))
        .await
}

#[cfg(target_os = "linux")]
mod imp {
    use super::*;
    use std::os::fd::AsRawFd;
    use std::time::{Duration, SystemTime, UNIX_EPOCH};

    pub fn enable(socket: &UdpSocket) -> io::Result<()> {
        let on: libc::c_int = 1;
        // SAFETY: a valid socket descriptor and a c_int option value of the stated size.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_SOCKET,
                libc::SO_TIMESTAMPNS,
                (&on as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        if rc == 0 {
            Ok(())
        } else {
            Err(io::Error::last_os_error())
        }
    }

    /// One non-blocking `recvmsg`; `WouldBlock` when nothing is queued.
    pub fn try_recv_from(socket: &UdpSocket, buf: &mut [u8]) -> io::Result<Read> {
        // SAFETY: zeroed sockaddr_storage, iovec and msghdr are valid initial values.
        let mut addr: libc::sockaddr_storage = unsafe { std::mem::zeroed() };
        // Room for a cmsghdr carrying a timespec and one carrying an int, 8-byte aligned.
        let mut control = [0u64; 12];
        let mut iov = libc::iovec {
            iov_base: buf.as_mut_ptr().cast(),
            iov_len: buf.len(),
        };
        let mut msg: libc::msghdr = unsafe { std::mem::zeroed() };
        msg.msg_name = (&mut addr as *mut libc::sockaddr_storage).cast();
        msg.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        msg.msg_iov = &mut iov;
        msg.msg_iovlen = 1;
        msg.msg_control = control.as_mut_ptr().cast();
        msg.msg_controllen = std::mem::size_of_val(&control) as _;
        // SAFETY: msg points at live buffers of the lengths it states.
        let n = unsafe { libc::recvmsg(socket.as_raw_fd(), &mut msg, libc::MSG_DONTWAIT) };
        let read_at = Instant::now();
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        let from = skein_udp::addr::from_storage(&addr)
            .ok_or_else(|| io::Error::other("datagram from a non-IP address"))?;
        let len = n as usize;
        Ok(Read {
            len,
            datagram_len: skein_udp::run_datagram_len(&msg).unwrap_or(len),
            from,
            at: kernel_stamp(&msg).map_or(read_at, |t| to_instant(t, read_at)),
        })
    }

    /// The SCM_TIMESTAMPNS control message's time, if the kernel attached one.
    fn kernel_stamp(msg: &libc::msghdr) -> Option<SystemTime> {
        // SAFETY: msg was filled by recvmsg; the CMSG_* walk stays inside msg_control.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                    let ts = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::timespec>());
                    return Some(UNIX_EPOCH + Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32));
                }
                c = libc::CMSG_NXTHDR(msg, c);
            }
        }
        None
    }

    /// A wall-clock stamp as the monotonic instant it names: `read_at` less the wall time
    /// elapsed since the stamp (never later than `read_at`).
    fn to_instant(stamp: SystemTime, read_at: Instant) -> Instant {
        let waited = SystemTime::now().duration_since(stamp).unwrap_or_default();
        read_at.checked_sub(waited).unwrap_or(read_at)
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::*;

    pub fn enable(_socket: &UdpSocket) -> io::Result<()> {
        Ok(())
    }

    pub fn try_recv_from(socket: &UdpSocket, buf: &mut [u8]) -> io::Result<Read> {
        let (len, from) = socket.try_recv_from(buf)?;
        Ok(Read {
            len,
            datagram_len: len,
            from,
            at: Instant::now(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A datagram that waited in the socket while nobody read is stamped with its
    /// arrival, not with the read; the source address comes through intact.
    #[tokio::test]
    async fn a_queued_datagram_keeps_its_arrival_time() {
        let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        enable(&rx).unwrap();
        let tx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
        // The first datagrams after the option is set may be stamped at the read (seen
        // on this kernel): let one through first.
        let mut buf = [0u8; 64];
        tx.send_to(b"warm-up", rx.local_addr().unwrap()).unwrap();
        recv_from(&rx, &mut buf).await.unwrap();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let sent_at = Instant::now();
        tx.send_to(b"setpoint", rx.local_addr().unwrap()).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(30));
        let Read { len, from, at, .. } = recv_from(&rx, &mut buf).await.unwrap();
        let read_at = Instant::now();
        assert_eq!(&buf[..len], b"setpoint");
        assert_eq!(from, tx.local_addr().unwrap());
        assert!(at >= sent_at.checked_sub(std::time::Duration::from_millis(2)).unwrap());
        if cfg!(target_os = "linux") {
            assert!(
                read_at.duration_since(at) >= std::time::Duration::from_millis(25),
                "stamped {:?} before the read",
                read_at.duration_since(at)
            );
        }
    }

    /// A sender's segmented run comes in one read where the socket asked for runs, and
    /// cuts back into exactly the datagrams sent; datagrams sent one by one still read
    /// one by one.
    #[tokio::test]
    async fn a_segmented_run_reads_as_its_datagrams() {
        let rx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        skein_udp::accept_runs(&rx);
        let tx = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        let to = rx.local_addr().unwrap();
        let sent: Vec<Vec<u8>> = (0..10u8).map(|k| vec![k; if k == 9 { 20 } else { 53 }]).collect();
        let mut batch = skein_udp::SendBatch::default();
        for d in &sent {
            batch.push(d, to);
        }
        assert_eq!(batch.flush(&tx), 0);
        tx.send_to(b"alone", to).await.unwrap();
        let mut buf = vec![0u8; 65_536];
        let mut got = Vec::new();
        let mut reads = 0;
        while got.len() < sent.len() + 1 {
            let read = tokio::time::timeout(std::time::Duration::from_secs(5), recv_from(&rx, &mut buf))
                .await
                .expect("datagrams within 5 s")
                .unwrap();
            assert_eq!(read.from, tx.local_addr().unwrap());
            got.extend(read.datagrams(&buf).map(<[u8]>::to_vec));
            reads += 1;
        }
        assert_eq!(&got[..sent.len()], &sent[..]);
        assert_eq!(got[sent.len()], b"alone");
        if cfg!(target_os = "linux") {
            assert_eq!(reads, 2, "the run in one read, the lone datagram in another");
        }
    }
}
