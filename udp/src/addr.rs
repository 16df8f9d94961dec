//! `SocketAddr` ↔ the C socket address a system call reads or fills.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr, SocketAddrV4, SocketAddrV6};

/// The address the kernel wrote into `storage`; `None` for a family that is not IP.
pub fn from_storage(storage: &libc::sockaddr_storage) -> Option<SocketAddr> {
    match i32::from(storage.ss_family) {
        libc::AF_INET => {
            // SAFETY: the family says the storage holds a sockaddr_in, which it is large
            // enough and aligned for.
            let a = unsafe { &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in>() };
            Some(SocketAddr::V4(SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(a.sin_addr.s_addr)),
                u16::from_be(a.sin_port),
            )))
        }
        libc::AF_INET6 => {
            // SAFETY: as above, for sockaddr_in6.
            let a = unsafe { &*(storage as *const libc::sockaddr_storage).cast::<libc::sockaddr_in6>() };
            Some(SocketAddr::V6(SocketAddrV6::new(
                Ipv6Addr::from(a.sin6_addr.s6_addr),
                u16::from_be(a.sin6_port),
                a.sin6_flowinfo,
                a.sin6_scope_id,
            )))
        }
        _ => None,
    }
}

/// The local address a socket that sends to `peer` binds: an ephemeral port on loopback for
/// a loopback peer (so that nothing else can reach it), on every interface otherwise.
pub fn ephemeral_for(peer: &SocketAddr) -> SocketAddr {
    let ip = match peer.ip() {
        IpAddr::V4(a) if a.is_loopback() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V4(_) => IpAddr::V4(Ipv4Addr::UNSPECIFIED),
        IpAddr::V6(a) if a.is_loopback() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        IpAddr::V6(_) => IpAddr::V6(Ipv6Addr::UNSPECIFIED),
    };
    SocketAddr::new(ip, 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What socket2 encodes for the kernel decodes back to the same address, both families.
    #[test]
    fn round_trip_through_the_c_form() {
        for a in ["127.0.0.1:14550", "[::1]:5760", "[fe80::1%3]:9"] {
            let a: SocketAddr = a.parse().unwrap();
            let c = socket2::SockAddr::from(a);
            // SAFETY: SockAddrStorage is a transparent sockaddr_storage.
            let storage = unsafe { *c.as_ptr().cast::<libc::sockaddr_storage>() };
            assert_eq!(from_storage(&storage), Some(a));
        }
    }

    #[test]
    fn a_loopback_peer_is_sent_to_from_loopback() {
        let bind = |p: &str| ephemeral_for(&p.parse().unwrap()).to_string();
        assert_eq!(bind("127.0.0.1:14550"), "127.0.0.1:0");
        assert_eq!(bind("[::1]:14550"), "[::1]:0");
        assert_eq!(bind("192.0.2.7:14550"), "0.0.0.0:0");
        assert_eq!(bind("[2001:db8::1]:14550"), "[::]:0");
    }
}
