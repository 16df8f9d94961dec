//! The names the console answers to: its defence against DNS rebinding.
//!
//! A page on any site can rebind its own name to 127.0.0.1 and then call the console from
//! the operator's browser: the browser sends that name in both `Host` and `Origin`, so an
//! Origin-equals-Host check passes it. The console instead admits a request only if its
//! `Host` is one of the names it serves (the bound address, `localhost` on loopback, the
//! names given with `--console-name`), on its own port, and an `Origin`, when sent, must
//! be `http://` and one of the same.

use std::fmt;
use std::net::{IpAddr, SocketAddr};

/// The hosts (with the console's port) a request may name.
#[derive(Debug, Clone)]
pub struct ServedNames {
    port: u16,
    /// Lower-case host names and address literals (IPv6 in brackets), without the port.
    names: Vec<String>,
    /// Bound to every address (0.0.0.0 or ::): any address literal is a name of its own
    /// (a rebinding page sends a domain name, never an address).
    any_address: bool,
}

impl ServedNames {
    /// The names of a console bound at `addr`, with `extra` names (a host name each, no
    /// port) for a console reached through DNS or `/etc/hosts`.
    pub fn new(addr: SocketAddr, extra: &[String]) -> anyhow::Result<Self> {
        let mut names = vec![address_name(addr.ip())];
        if addr.ip().is_loopback() {
            names.push("localhost".into());
        }
        for name in extra {
            let valid = !name.is_empty()
                && name.len() <= 253
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '.');
            anyhow::ensure!(
                valid,
                "--console-name `{name}`: a host name (letters, digits, `-` and `.`), without a port"
            );
            names.push(name.to_ascii_lowercase());
        }
        Ok(Self {
            port: addr.port(),
            names,
            any_address: addr.ip().is_unspecified(),
        })
    }

    /// Whether a `Host` header (`name[:port]`) names this console.
    pub fn admits_host(&self, host: &str) -> bool {
        let Some((name, port)) = split_port(host) else {
            return false;
        };
        port.unwrap_or(80) == self.port && self.is_name(&name)
    }

    /// Whether an `Origin` header (`http://name[:port]`) is a page of this console.
    pub fn admits_origin(&self, origin: &str) -> bool {
        origin
            .strip_prefix("http://")
            .is_some_and(|host| self.admits_host(host))
    }

    fn is_name(&self, name: &str) -> bool {
        self.names.iter().any(|n| *n == name)
            || (self.any_address
                && name
                    .trim_start_matches('[')
                    .trim_end_matches(']')
                    .parse::<IpAddr>()
                    .is_ok())
    }
}

impl fmt::Display for ServedNames {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let names: Vec<String> = self.names.iter().map(|n| format!("{n}:{}", self.port)).collect();
        write!(f, "{}", names.join(", "))?;
        if self.any_address {
            write!(f, " and any address on port {}", self.port)?;
        }
        Ok(())
    }
}

/// An address as a Host header spells it: IPv6 in brackets.
fn address_name(ip: IpAddr) -> String {
    match ip {
        IpAddr::V4(v4) => v4.to_string(),
        IpAddr::V6(v6) => format!("[{v6}]"),
    }
}

/// `name[:port]` as (lower-case name, port); None if the port is not a number. A bracketed
/// IPv6 literal keeps its brackets.
fn split_port(host: &str) -> Option<(String, Option<u16>)> {
    let host = host.trim();
    let (name, port) = if let Some(rest) = host.strip_prefix('[') {
        let (inner, after) = rest.split_once(']')?;
        let port = match after {
            "" => None,
            p => Some(p.strip_prefix(':')?),
        };
        (format!("[{}]", inner), port)
    } else {
        match host.rsplit_once(':') {
            Some((n, p)) => (n.to_string(), Some(p)),
            None => (host.to_string(), None),
        }
    };
    let port = match port {
        Some(p) => Some(p.parse::<u16>().ok()?),
        None => None,
    };
    // An IPv6 literal's canonical spelling, so that `[0:0::1]` is `[::1]`.
    let name = match name
        .strip_prefix('[')
        .and_then(|n| n.strip_suffix(']'))
        .and_then(|n| n.parse::<std::net::Ipv6Addr>().ok())
    {
        Some(v6) => format!("[{v6}]"),
        None => name.to_ascii_lowercase(),
    };
    Some((name, port))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn loopback() -> ServedNames {
        ServedNames::new("127.0.0.1:8470".parse().unwrap(), &[]).unwrap()
    }

    #[test]
    fn a_loopback_console_answers_to_its_address_and_localhost_on_its_port() {
        let n = loopback();
        for host in ["127.0.0.1:8470", "localhost:8470", "LOCALHOST:8470"] {
            assert!(n.admits_host(host), "{host}");
        }
        for host in [
            "evil.example:8470",
            "127.0.0.1:8471",
            "localhost",
            "127.0.0.2:8470",
            "",
            ":8470",
        ] {
            assert!(!n.admits_host(host), "{host}");
        }
    }

    #[test]
    fn a_rebound_origin_is_refused_even_when_it_matches_its_host() {
        let n = loopback();
        assert!(!n.admits_host("evil.example:8470"));
        assert!(!n.admits_origin("http://evil.example:8470"));
        assert!(n.admits_origin("http://localhost:8470"));
        assert!(n.admits_origin("http://127.0.0.1:8470"));
        for origin in [
            "null",
            "https://127.0.0.1:8470",
            "http://127.0.0.1:8470.evil.example",
            "127.0.0.1:8470",
        ] {
            assert!(!n.admits_origin(origin), "{origin}");
        }
    }

    #[test]
    fn given_names_and_ipv6_literals_are_admitted() {
        let n = ServedNames::new("[::1]:8470".parse().unwrap(), &["GCS.local".into()]).unwrap();
        for host in ["[::1]:8470", "[0:0::1]:8470", "localhost:8470", "gcs.local:8470"] {
            assert!(n.admits_host(host), "{host}");
        }
        assert!(!n.admits_host("[::2]:8470"));
        let port80 = ServedNames::new("127.0.0.1:80".parse().unwrap(), &[]).unwrap();
        assert!(port80.admits_host("localhost"), "no port means 80");
    }

    #[test]
    fn a_console_on_every_address_admits_address_literals_but_not_names() {
        let n = ServedNames::new("0.0.0.0:8470".parse().unwrap(), &[]).unwrap();
        assert!(n.admits_host("192.0.2.7:8470"));
        assert!(n.admits_host("[2001:db8::1]:8470"));
        assert!(!n.admits_host("evil.example:8470"));
        assert!(!n.admits_host("localhost:8470"), "0.0.0.0 is not loopback");
    }

    #[test]
    fn a_bad_name_is_refused_naming_the_flag() {
        let e = ServedNames::new("127.0.0.1:8470".parse().unwrap(), &["gcs:80".into()]).unwrap_err();
        assert!(e.to_string().contains("--console-name `gcs:80`"), "{e}");
    }
}
