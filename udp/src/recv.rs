//! Reading every queued datagram with one system call.

use std::io;
use std::net::SocketAddr;

use tokio::net::UdpSocket;

/// Room for one datagram. MAVLink senders pack frames into datagrams below a path MTU
/// (PX4's network buffer is 1500 bytes); a longer datagram is cut here and flagged
/// [`Datagram::truncated`], so the loss is counted rather than silent.
pub const SLOT_BYTES: usize = 4096;

/// The most datagrams one read takes (the headers for them live on the stack).
pub const MAX_SLOTS: usize = 64;

/// One datagram read.
#[derive(Debug, Clone, Copy)]
pub struct Datagram<'a> {
    pub bytes: &'a [u8],
    pub from: SocketAddr,
    /// The datagram was longer than [`SLOT_BYTES`]; `bytes` holds its start.
    pub truncated: bool,
}

/// Buffers for up to `slots` datagrams per read, allocated once.
pub struct RecvBatch {
    buf: Vec<u8>,
    lens: Vec<usize>,
    from: Vec<Option<SocketAddr>>,
    truncated: Vec<bool>,
    count: usize,
}

impl RecvBatch {
    /// Buffers for `slots` datagrams (1 to [`MAX_SLOTS`]).
    pub fn new(slots: usize) -> Self {
        let slots = slots.clamp(1, MAX_SLOTS);
        Self {
            buf: vec![0; slots * SLOT_BYTES],
            lens: vec![0; slots],
            from: vec![None; slots],
            truncated: vec![false; slots],
            count: 0,
        }
    }

    pub fn slots(&self) -> usize {
        self.lens.len()
    }

    /// Reads what `socket` has queued, up to [`RecvBatch::slots`] datagrams, without
    /// waiting: `Ok(0)` when nothing is (tokio's readiness is then cleared, so awaiting
    /// it again sleeps until the next datagram). An error (an ICMP port unreachable
    /// reported on the socket) consumes that error only; the next read goes on.
    pub fn recv(&mut self, socket: &UdpSocket) -> io::Result<usize> {
        self.count = 0;
        match socket.try_io(tokio::io::Interest::READABLE, || imp::recv(socket, self)) {
            Ok(n) => {
                self.count = n;
                Ok(n)
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(0),
            Err(e) => Err(e),
        }
    }

    /// The datagrams of the last read, in arrival order (a datagram from a non-IP source,
    /// which a UDP socket cannot have, is skipped).
    pub fn iter(&self) -> impl Iterator<Item = Datagram<'_>> + '_ {
        (0..self.count).filter_map(|i| {
            Some(Datagram {
                bytes: &self.buf[i * SLOT_BYTES..i * SLOT_BYTES + self.lens[i].min(SLOT_BYTES)],
                from: self.from[i]?,
                truncated: self.truncated[i],
            })
        })
    }
}

#[cfg(target_os = "linux")]
mod imp {
    use super::*;
    use std::os::fd::AsRawFd;

    pub fn recv(socket: &UdpSocket, batch: &mut RecvBatch) -> io::Result<usize> {
        let slots = batch.slots();
        // SAFETY: zeroed sockaddr_storage, iovec and mmsghdr are valid initial values.
        let mut names: [libc::sockaddr_storage; MAX_SLOTS] = unsafe { std::mem::zeroed() };
        let mut iovs: [libc::iovec; MAX_SLOTS] = unsafe { std::mem::zeroed() };
        let mut msgs: [libc::mmsghdr; MAX_SLOTS] = unsafe { std::mem::zeroed() };
        for (iov, chunk) in iovs.iter_mut().zip(batch.buf.chunks_exact_mut(SLOT_BYTES)) {
            iov.iov_base = chunk.as_mut_ptr().cast();
            iov.iov_len = chunk.len();
        }
        for ((m, iov), name) in msgs
            .iter_mut()
            .zip(iovs.iter_mut())
            .zip(names.iter_mut())
            .take(slots)
        {
            m.msg_hdr.msg_name = (name as *mut libc::sockaddr_storage).cast();
            m.msg_hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            m.msg_hdr.msg_iov = iov;
            m.msg_hdr.msg_iovlen = 1;
        }
        // SAFETY: every mmsghdr points at live buffers of the lengths it states, and
        // `slots` is their number.
        let n = unsafe {
            libc::recvmmsg(
                socket.as_raw_fd(),
                msgs.as_mut_ptr(),
                slots as libc::c_uint,
                libc::MSG_DONTWAIT,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            return Err(io::Error::last_os_error());
        }
        let n = n as usize;
        for (i, m) in msgs.iter().take(n).enumerate() {
            batch.lens[i] = m.msg_len as usize;
            batch.from[i] = crate::addr::from_storage(&names[i]);
            batch.truncated[i] = m.msg_hdr.msg_flags & libc::MSG_TRUNC != 0;
        }
        Ok(n)
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::*;

    pub fn recv(socket: &UdpSocket, batch: &mut RecvBatch) -> io::Result<usize> {
        let mut n = 0;
        while n < batch.slots() {
            let slot = &mut batch.buf[n * SLOT_BYTES..(n + 1) * SLOT_BYTES];
            match socket.try_recv_from(slot) {
                Ok((len, from)) => {
                    batch.lens[n] = len;
                    batch.from[n] = Some(from);
                    batch.truncated[n] = false;
                    n += 1;
                }
                Err(e) if n > 0 && e.kind() == io::ErrorKind::WouldBlock => break,
                Err(e) => return Err(e),
            }
        }
        Ok(n)
    }
}
