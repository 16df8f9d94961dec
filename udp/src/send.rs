//! Sending many datagrams with one system call.

use std::net::SocketAddr;
use std::ops::Range;

use socket2::SockAddr;

use tokio::net::UdpSocket;

/// Datagrams queued for one socket, each with its destination; sent together by
/// [`SendBatch::flush`]. The bytes are copied in, so a caller may encode into a scratch
/// buffer and queue it.
#[derive(Debug, Default)]
pub struct SendBatch {
    bytes: Vec<u8>,
    queued: Vec<(Range<usize>, SockAddr)>,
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

    /// Sends every queued datagram, in order, and empties the batch. Returns how many the
    /// socket refused (a full buffer, an error left by an absent peer): those are dropped,
    /// as UDP may, and the rest still go.
    pub fn flush(&mut self, socket: &UdpSocket) -> usize {
        let refused = imp::send(socket, &self.bytes, &self.queued);
        self.bytes.clear();
        self.queued.clear();
        refused
    }
}

#[cfg(target_os = "linux")]
mod imp {
    use super::*;
    use std::os::fd::AsRawFd;

    /// The most datagrams one `sendmmsg` takes (its headers live on the stack).
    const CHUNK: usize = 64;

    pub fn send(socket: &UdpSocket, bytes: &[u8], queued: &[(Range<usize>, SockAddr)]) -> usize {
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
}

#[cfg(not(target_os = "linux"))]
mod imp {
    use super::*;

    pub fn send(socket: &UdpSocket, bytes: &[u8], queued: &[(Range<usize>, SockAddr)]) -> usize {
        queued
            .iter()
            .filter(|(span, to)| {
                to.as_socket()
                    .is_none_or(|to| socket.try_send_to(&bytes[span.clone()], to).is_err())
            })
            .count()
    }
}
