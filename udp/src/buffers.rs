//! Socket buffers sized for a fleet.

use tokio::net::UdpSocket;

/// Socket buffers for links that carry a fleet: 4 MiB absorbs a burst of a thousand
/// vehicles' datagrams while the reader is busy. Best effort: the kernel may cap it.
const FLEET_BUFFER_BYTES: libc::c_int = 4 << 20;

/// Asks for fleet-sized receive and send buffers on `socket` (best effort).
pub fn enlarge(socket: &UdpSocket) {
    imp::enlarge(socket, FLEET_BUFFER_BYTES);
}

#[cfg(unix)]
mod imp {
    use super::*;
    use std::os::fd::AsRawFd;

    pub fn enlarge(socket: &UdpSocket, bytes: libc::c_int) {
        let fd = socket.as_raw_fd();
        for option in [libc::SO_RCVBUF, libc::SO_SNDBUF] {
            // SAFETY: a valid socket descriptor and a pointer to a c_int of the given size.
            unsafe {
                libc::setsockopt(
                    fd,
                    libc::SOL_SOCKET,
                    option,
                    (&bytes as *const libc::c_int).cast(),
                    std::mem::size_of::<libc::c_int>() as libc::socklen_t,
                );
            }
        }
    }
}

#[cfg(not(unix))]
mod imp {
    use super::*;

    pub fn enlarge(_socket: &UdpSocket, _bytes: libc::c_int) {}
}
