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

/// Room for one run of datagrams that a sender segmented (UDP GSO) and the kernel handed
/// over whole (`UDP_GRO`): at most a maximal UDP payload. Only the bytes a read writes are
/// touched, so a slot costs what its runs fill.
pub const RUN_SLOT_BYTES: usize = 65_536;

/// One datagram read.
#[derive(Debug, Clone, Copy)]
pub struct Datagram<'a> {
    pub bytes: &'a [u8],
    pub from: SocketAddr,
    /// The datagram was longer than [`SLOT_BYTES`]; `bytes` holds its start.
    pub truncated: bool,
}

/// Buffers for up to `slots` datagrams (or runs of them) per read, allocated once.
pub struct RecvBatch {
    buf: Vec<u8>,
    slot_bytes: usize,
    lens: Vec<usize>,
    /// The length of each datagram in a slot's run (the last may be shorter); the slot's
    /// length when it holds one datagram.
    segment: Vec<usize>,
    from: Vec<Option<SocketAddr>>,
    truncated: Vec<bool>,
    count: usize,
}

impl RecvBatch {
    /// Buffers for `slots` datagrams (1 to [`MAX_SLOTS`]).
    pub fn new(slots: usize) -> Self {
        Self::with_slot_bytes(slots, SLOT_BYTES)
    }

    /// Buffers for `slots` runs of datagrams, for sockets that take runs whole
    /// ([`accept_runs`]): a read of `slots` may then bring many times as many datagrams.
    pub fn for_runs(slots: usize) -> Self {
        Self::with_slot_bytes(slots, RUN_SLOT_BYTES)
    }

    fn with_slot_bytes(slots: usize, slot_bytes: usize) -> Self {
        let slots = slots.clamp(1, MAX_SLOTS);
        Self {
            buf: vec![0; slots * slot_bytes],
            slot_bytes,
            lens: vec![0; slots],
            segment: vec![0; slots],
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

    /// The datagrams of the last read, in arrival order, a run cut back into its
    /// datagrams (a datagram from a non-IP source, which a UDP socket cannot have, is
    /// skipped).
    pub fn iter(&self) -> impl Iterator<Item = Datagram<'_>> + '_ {
        (0..self.count)
            .filter_map(|i| Some((i, self.from[i]?)))
            .flat_map(move |(i, from)| {
                let start = i * self.slot_bytes;
                let slot = &self.buf[start..start + self.lens[i].min(self.slot_bytes)];
                let truncated = self.truncated[i];
                let segment = if self.segment[i] == 0 {
                    slot.len()
                } else {
                    self.segment[i]
                };
                // An empty datagram is one datagram, not none.
                let pieces = slot.len().div_ceil(segment.max(1)).max(1);
                (0..pieces).map(move |p| {
                    let at = (p * segment).min(slot.len());
                    Datagram {
                        bytes: &slot[at..(at + segment).min(slot.len())],
                        from,
                        truncated: truncated && p + 1 == pieces,
                    }
                })
            })
    }
}

/// Asks the kernel to hand `socket` a sender's segmented run of datagrams whole, one
/// read for the run (`UDP_GRO`, Linux): read it with [`RecvBatch::for_runs`]. Returns
/// whether the socket agreed (elsewhere, never; each datagram is then read alone).
pub fn accept_runs(socket: &UdpSocket) -> bool {
    imp::accept_runs(socket)
}

/// The length of each datagram in a run that `recvmsg` or `recvmmsg` filled `msg` with
/// (its UDP_GRO control message, on a socket that [`accept_runs`]); `None` when the read
/// was one datagram. For readers with their own `recvmsg` (the SITL's stamped reads).
#[cfg(target_os = "linux")]
pub fn run_datagram_len(msg: &libc::msghdr) -> Option<usize> {
    imp::run_datagram_len(msg)
}

#[cfg(target_os = "linux")]
mod imp {
    use super::*;
    use std::os::fd::AsRawFd;

    pub fn accept_runs(socket: &UdpSocket) -> bool {
        let on: libc::c_int = 1;
        // SAFETY: a valid socket descriptor and a c_int option value of the stated size.
        let rc = unsafe {
            libc::setsockopt(
                socket.as_raw_fd(),
                libc::SOL_UDP,
                libc::UDP_GRO,
                (&on as *const libc::c_int).cast(),
                std::mem::size_of::<libc::c_int>() as libc::socklen_t,
            )
        };
        rc == 0
    }

    /// Room for one control message carrying an int (UDP_GRO's datagram length).
    type Control = [u64; 4];

    pub fn recv(socket: &UdpSocket, batch: &mut RecvBatch) -> io::Result<usize> {
        let slots = batch.slots();
        // SAFETY: zeroed sockaddr_storage, iovec and mmsghdr are valid initial values.
        let mut names: [libc::sockaddr_storage; MAX_SLOTS] = unsafe { std::mem::zeroed() };
        let mut iovs: [libc::iovec; MAX_SLOTS] = unsafe { std::mem::zeroed() };
        let mut msgs: [libc::mmsghdr; MAX_SLOTS] = unsafe { std::mem::zeroed() };
        let mut controls = [Control::default(); MAX_SLOTS];
        for (iov, chunk) in iovs.iter_mut().zip(batch.buf.chunks_exact_mut(batch.slot_bytes)) {
            iov.iov_base = chunk.as_mut_ptr().cast();
            iov.iov_len = chunk.len();
        }
        for (((m, iov), name), control) in msgs
            .iter_mut()
            .zip(iovs.iter_mut())
            .zip(names.iter_mut())
            .zip(controls.iter_mut())
            .take(slots)
        {
            m.msg_hdr.msg_name = (name as *mut libc::sockaddr_storage).cast();
            m.msg_hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
            m.msg_hdr.msg_iov = iov;
            m.msg_hdr.msg_iovlen = 1;
            m.msg_hdr.msg_control = control.as_mut_ptr().cast();
            m.msg_hdr.msg_controllen = std::mem::size_of::<Control>() as _;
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
            batch.segment[i] = run_datagram_len(&m.msg_hdr).unwrap_or(batch.lens[i]);
            batch.from[i] = crate::addr::from_storage(&names[i]);
            batch.truncated[i] = m.msg_hdr.msg_flags & libc::MSG_TRUNC != 0;
        }
        Ok(n)
    }

    /// The UDP_GRO control message's datagram length, if the read was a run.
    pub fn run_datagram_len(msg: &libc::msghdr) -> Option<usize> {
        // SAFETY: msg was filled by recvmmsg; the CMSG_* walk stays inside msg_control.
        unsafe {
            let mut c = libc::CMSG_FIRSTHDR(msg);
            while !c.is_null() {
                if (*c).cmsg_level == libc::SOL_UDP && (*c).cmsg_type == libc::UDP_GRO {
                    let size = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast::<libc::c_int>());
                    return usize::try_from(size).ok().filter(|&s| s > 0);
                }
                c = libc::CMSG_NXTHDR(msg, c);
            }
        }
        None
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::*;

    pub fn accept_runs(_socket: &UdpSocket) -> bool {
        false
    }

    pub fn recv(socket: &UdpSocket, batch: &mut RecvBatch) -> io::Result<usize> {
        let mut n = 0;
        while n < batch.slots() {
            let slot = &mut batch.buf[n * batch.slot_bytes..(n + 1) * batch.slot_bytes];
            match socket.try_recv_from(slot) {
                Ok((len, from)) => {
                    batch.lens[n] = len;
                    batch.segment[n] = len;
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
