//! Connection strings, in the `mavlink` crate's syntax (MAVLINK.md): `udpin:HOST:PORT`,
//! `udpout:HOST:PORT`, `tcpin:HOST:PORT`, `tcpout:HOST:PORT` and `serial:PATH:BAUD`.
//!
//! The bridge's `connection` and the SITL's `sitl_connection` are both of this type (the
//! SITL flies UDP and TCP only). `skein run` gives its SITL the mirror of each bridge side: the bridge listening on `udpin:0.0.0.0:14541` means the SITL vehicle sends to
//! `udpout:127.0.0.1:14541`, as PX4 SITL does; `tcpout` to a port means the SITL listens
//! there, as ArduPilot SITL does on 5760.

use std::fmt;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};

/// One transport endpoint of the bridge.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Connection {
    /// Listen; replies go to each system's own source address.
    UdpIn(SocketAddr),
    /// Send to a fixed address from an ephemeral port.
    UdpOut(SocketAddr),
    /// Accept any number of TCP clients.
    TcpIn(SocketAddr),
    /// Connect out, reconnecting when the peer goes away.
    TcpOut(SocketAddr),
    /// A serial device at a baud rate.
    Serial { path: String, baud: u32 },
}

impl Connection {
    pub fn parse(s: &str) -> Result<Self, String> {
        let (scheme, rest) = s
            .split_once(':')
            .ok_or_else(|| format!("`{s}` has no scheme (udpin:, udpout:, tcpin:, tcpout:, serial:)"))?;
        if scheme == "serial" {
            let (path, baud) = rest
                .rsplit_once(':')
                .ok_or_else(|| format!("`{s}` is not serial:PATH:BAUD"))?;
            let baud: u32 = baud.parse().map_err(|_| format!("`{baud}` is not a baud rate"))?;
            if path.is_empty() || baud == 0 {
                return Err(format!("`{s}` is not serial:PATH:BAUD"));
            }
            return Ok(Connection::Serial {
                path: path.to_string(),
                baud,
            });
        }
        let addr: SocketAddr = rest
            .parse()
            .map_err(|e| format!("`{rest}` is not HOST:PORT: {e}"))?;
        match scheme {
            "udpin" => Ok(Connection::UdpIn(addr)),
            "udpout" => Ok(Connection::UdpOut(addr)),
            "tcpin" => Ok(Connection::TcpIn(addr)),
            "tcpout" => Ok(Connection::TcpOut(addr)),
            other => Err(format!(
                "unsupported scheme `{other}:` (udpin:, udpout:, tcpin:, tcpout:, serial:)"
            )),
        }
    }

    /// The other end of this connection, over loopback; `None` for serial.
    pub fn mirror(&self) -> Option<Connection> {
        let loopback = |a: &SocketAddr| {
            if a.ip().is_unspecified() {
                SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), a.port())
            } else {
                *a
            }
        };
        match self {
            Connection::UdpIn(a) => Some(Connection::UdpOut(loopback(a))),
            Connection::UdpOut(a) => Some(Connection::UdpIn(*a)),
            Connection::TcpIn(a) => Some(Connection::TcpOut(loopback(a))),
            Connection::TcpOut(a) => Some(Connection::TcpIn(*a)),
            Connection::Serial { .. } => None,
        }
    }
}

impl fmt::Display for Connection {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Connection::UdpIn(a) => write!(f, "udpin:{a}"),
            Connection::UdpOut(a) => write!(f, "udpout:{a}"),
            Connection::TcpIn(a) => write!(f, "tcpin:{a}"),
            Connection::TcpOut(a) => write!(f, "tcpout:{a}"),
            Connection::Serial { path, baud } => write!(f, "serial:{path}:{baud}"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_scheme_round_trips_through_its_string() {
        for s in [
            "udpin:0.0.0.0:14540",
            "udpout:127.0.0.1:14550",
            "tcpin:127.0.0.1:5760",
            "tcpout:127.0.0.1:5770",
            "serial:/dev/ttyACM0:57600",
        ] {
            assert_eq!(Connection::parse(s).unwrap().to_string(), s);
        }
        for bad in [
            "udp:1.2.3.4:5",
            "udpin:nowhere",
            "serial:/dev/x",
            "serial::9600",
            "14540",
        ] {
            assert!(Connection::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn the_sitl_mirror_faces_the_bridge() {
        let m = |s: &str| Connection::parse(s).unwrap().mirror();
        assert_eq!(
            m("udpin:0.0.0.0:14541"),
            Some(Connection::parse("udpout:127.0.0.1:14541").unwrap())
        );
        assert_eq!(
            m("tcpout:127.0.0.1:5760"),
            Some(Connection::parse("tcpin:127.0.0.1:5760").unwrap())
        );
        assert_eq!(m("serial:/dev/ttyUSB0:921600"), None);
    }
}
