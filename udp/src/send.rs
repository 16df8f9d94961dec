//! Sending many datagrams with one system call.

use std::net::SocketAddr;
use std::ops::Range;

use socket2::SockAddr;

use tokio::net::UdpSocket;

/// Datagrams queued for one socket, each with its destination; sent together by
/// [`SendBatch::flush`]. The bytes are copied in, so a caller may encode into a scratch
/// buffer and queue it.
#[derive(Debug)]
pub struct SendBatch {
    bytes: Vec<u8>,
    queued: Vec<(Range<usize>, SockAddr)>,
    /// Runs of equal-length datagrams to one destination go as one segmented message (UDP
    /// GSO, Linux) until a socket refuses it.
    segmenting: bool,
}

impl Default for SendBatch {
    fn default() -> Self {
        Self {
            bytes: Vec::new(),
            queued: Vec::new(),
            segmenting: true,
        }
    }
}

impl SendBatch {
    pub fn push(&mut self, datagram: &[u8], to: SocketAddr) {
        let start = self.bytes.len();
        self.bytes.extend_from_slice(datagram);
        self.queued.push((start..self.bytes.len(), to.into()));
    }

    pub fn len(&self) -> usize {
        self.queued.len()
    }

    pub fn is_empty(&self) -> bool {
        self.queued.is_empty()
    }

    /// Whether runs still go as segmented messages (false once a socket has refused it,
    /// and always off Linux).
    pub fn segmenting(&self) -> bool {
        cfg!(target_os = "linux") && self.segmenting
    }

    /// Sends every queued datagram, in order, and empties the batch. Returns how many the
    /// socket refused (a full buffer, an error left by an absent peer): those are dropped,
    /// as UDP may, and the rest still go.
    pub fn flush(&mut self, socket: &UdpSocket) -> usize {
        let refused = imp::send(socket, &self.bytes, &self.queued, &mut self.segmenting);
        self.bytes.clear();
        self.queued.clear();
        refused
    }
}

#[cfg(target_os = "linux")]
mod imp {
    use super::*;
    use std::os::fd::AsRawFd;

    /// The most messages one `sendmmsg` takes (their headers live on the stack).
    const CHUNK: usize = 64;

    /// Sends `queued` (spans of `bytes`, in order): runs of equal-length datagrams to one
    /// destination go as one segmented message each ([`segment_runs`]) while `segmenting`
    /// holds. A socket that refuses segmentation (a device without checksum offload, an
    /// old kernel) clears `segmenting` and its run goes datagram by datagram.
    pub fn send(
        socket: &UdpSocket,
        bytes: &[u8],
        queued: &[(Range<usize>, SockAddr)],
        segmenting: &mut bool,
    ) -> usize {
        if !*segmenting {
            return send_each(socket, bytes, queued);
        }
        let mut refused = 0;
        let mut runs: [Range<usize>; CHUNK] = std::array::from_fn(|_| 0..0);
        let mut at = 0;
        while at < queued.len() {
            // Up to CHUNK runs, each one message.
            let mut n = 0;
            while n < CHUNK && at < queued.len() {
                let end = at + segment_runs(&queued[at..]);
                runs[n] = at..end;
                (n, at) = (n + 1, end);
            }
            // SAFETY: zeroed iovec, mmsghdr and control words are valid initial values.
            let mut iovs: [libc::iovec; CHUNK] = unsafe { std::mem::zeroed() };
            let mut msgs: [libc::mmsghdr; CHUNK] = unsafe { std::mem::zeroed() };
            let mut controls = [[0u64; 4]; CHUNK];
            for k in 0..n {
                let run = &queued[runs[k].clone()];
                let (first, name) = &run[0];
                let span = first.start..run[run.len() - 1].0.end;
                iovs[k].iov_base = bytes[span.clone()].as_ptr() as *mut libc::c_void;
                iovs[k].iov_len = span.len();
                let m = &mut msgs[k].msg_hdr;
                m.msg_name = name.as_ptr() as *mut libc::c_void;
                m.msg_namelen = name.len();
                m.msg_iov = &mut iovs[k];
                m.msg_iovlen = 1;
                if run.len() > 1 {
                    set_segment_size(m, &mut controls[k], first.len() as u16);
                }
            }
            let mut sent = 0;
            while sent < n {
                // SAFETY: msgs[sent..n] point at live buffers, addresses and control
                // messages of the lengths they state; the kernel only reads them.
                let rc = unsafe {
                    libc::sendmmsg(
                        socket.as_raw_fd(),
                        msgs[sent..].as_mut_ptr(),
                        (n - sent) as libc::c_uint,
                        libc::MSG_DONTWAIT,
                    )
                };
                if rc > 0 {
                    sent += rc as usize;
                    continue;
                }
                // The message at `sent` was refused.
                let run = &queued[runs[sent].clone()];
                let errno = std::io::Error::last_os_error().raw_os_error();
                if run.len() > 1 && matches!(errno, Some(libc::EIO | libc::EINVAL | libc::ENOPROTOOPT)) {
                    *segmenting = false;
                    refused += send_each(socket, bytes, run);
                } else {
                    // Dropped, as UDP may; the rest still go.
                    refused += run.len();
                }
                sent += 1;
            }
            if !*segmenting {
                return refused + send_each(socket, bytes, &queued[at..]);
            }
        }
        refused
    }

    /// The most segments in one message (the kernel's UDP_MAX_SEGMENTS is 64 before
    /// Linux 6.5, 128 after) and the most bytes (below IPv4's 65 507).
    const MAX_SEGMENTS: usize = 64;
    const MAX_RUN_BYTES: usize = 60_000;

    /// How many of `queued`'s first datagrams make one segmented message (UDP GSO): the
    /// kernel cuts it back into datagrams of the first's length, so each must have that
    /// length but the last, which may be shorter, and all go to one destination. One
    /// pass through the stack then carries the run, and the receiver reads the very
    /// datagrams it would have read one by one.
    pub fn segment_runs(queued: &[(Range<usize>, SockAddr)]) -> usize {
        let (first, to) = &queued[0];
        let size = first.len();
        if size == 0 {
            return 1;
        }
        let mut n = 1;
        while n < queued.len() && n < MAX_SEGMENTS && (n + 1) * size <= MAX_RUN_BYTES {
            let (span, dest) = &queued[n];
            if dest != to || span.len() > size || span.is_empty() {
                break;
            }
            n += 1;
            if span.len() < size {
                break;
            }
        }
        n
    }

    /// Attaches a UDP_SEGMENT control message of `size` to `m`, in `control`.
    fn set_segment_size(m: &mut libc::msghdr, control: &mut [u64; 4], size: u16) {
        // SAFETY: CMSG_SPACE(2) is 24 bytes on LP64 (20 on 32-bit), within `control`'s 32;
        // CMSG_FIRSTHDR of a msghdr with that buffer and length points at its start, and
        // CMSG_DATA at the two bytes after the header, inside the buffer.
        unsafe {
            let space = libc::CMSG_SPACE(std::mem::size_of::<u16>() as u32) as usize;
            debug_assert!(space <= std::mem::size_of_val(control));
            m.msg_control = control.as_mut_ptr() as *mut libc::c_void;
            m.msg_controllen = space as _;
            let c = libc::CMSG_FIRSTHDR(m);
            (*c).cmsg_level = libc::SOL_UDP;
            (*c).cmsg_type = libc::UDP_SEGMENT;
            (*c).cmsg_len = libc::CMSG_LEN(std::mem::size_of::<u16>() as u32) as _;
            std::ptr::write_unaligned(libc::CMSG_DATA(c) as *mut u16, size);
        }
    }

    /// Sends each of `queued` as a message of its own.
    fn send_each(socket: &UdpSocket, bytes: &[u8], queued: &[(Range<usize>, SockAddr)]) -> usize {
        let mut refused = 0;
        for chunk in queued.chunks(CHUNK) {
            // SAFETY: zeroed iovec and mmsghdr are valid initial values.
            let mut iovs: [libc::iovec; CHUNK] = unsafe { std::mem::zeroed() };
            let mut msgs: [libc::mmsghdr; CHUNK] = unsafe { std::mem::zeroed() };
            for ((m, iov), (span, name)) in msgs.iter_mut().zip(iovs.iter_mut()).zip(chunk) {
                iov.iov_base = bytes[span.clone()].as_ptr() as *mut libc::c_void;
                iov.iov_len = span.len();
                m.msg_hdr.msg_name = name.as_ptr() as *mut libc::c_void;
                m.msg_hdr.msg_namelen = name.len();
                m.msg_hdr.msg_iov = iov;
                m.msg_hdr.msg_iovlen = 1;
            }
            let mut at = 0;
            while at < chunk.len() {
                // SAFETY: msgs[at..chunk.len()] point at live buffers and addresses of the
                // lengths they state; the kernel only reads them.
                let n = unsafe {
                    libc::sendmmsg(
                        socket.as_raw_fd(),
                        msgs[at..].as_mut_ptr(),
                        (chunk.len() - at) as libc::c_uint,
                        libc::MSG_DONTWAIT,
                    )
                };
                if n > 0 {
                    at += n as usize;
                } else {
                    // The datagram at `at` was refused: drop it and go on with the next.
                    refused += 1;
                    at += 1;
                }
            }
        }
        refused
    }

    #[cfg(test)]
    mod tests {
        use super::*;

        fn queue(sizes: &[(usize, u16)]) -> Vec<(Range<usize>, SockAddr)> {
            let mut at = 0;
            sizes
                .iter()
                .map(|&(len, port)| {
                    let span = at..at + len;
                    at += len;
                    (span, SocketAddr::from(([127, 0, 0, 1], port)).into())
                })
                .collect()
        }

        fn runs(sizes: &[(usize, u16)]) -> Vec<usize> {
            let q = queue(sizes);
            let mut out = Vec::new();
            let mut at = 0;
            while at < q.len() {
                let n = segment_runs(&q[at..]);
                out.push(n);
                at += n;
            }
            out
        }

        #[test]
        fn a_run_is_equal_lengths_to_one_destination_with_a_shorter_last() {
            // Equal, then a shorter one closes the run; a longer one starts a new run.
            assert_eq!(runs(&[(50, 1), (50, 1), (40, 1), (50, 1)]), vec![3, 1]);
            assert_eq!(runs(&[(50, 1), (60, 1), (60, 1)]), vec![1, 2]);
            // Another destination starts a new run.
            assert_eq!(runs(&[(50, 1), (50, 2), (50, 2)]), vec![1, 2]);
            // An empty datagram is never in a run.
            assert_eq!(runs(&[(0, 1), (0, 1), (50, 1), (0, 1)]), vec![1, 1, 1, 1]);
        }

        #[test]
        fn a_run_is_bounded_in_segments_and_bytes() {
            assert_eq!(runs(&[(10, 1); 150]), vec![64, 64, 22]);
            assert_eq!(runs(&[(1500, 1); 50]), vec![40, 10]);
        }
    }
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::*;

    pub fn send(
        socket: &UdpSocket,
        bytes: &[u8],
        queued: &[(Range<usize>, SockAddr)],
        _segmenting: &mut bool,
    ) -> usize {
        queued
            .iter()
            .filter(|(span, to)| {
                to.as_socket()
                    .is_none_or(|to| socket.try_send_to(&bytes[span.clone()], to).is_err())
            })
            .count()
    }
}
