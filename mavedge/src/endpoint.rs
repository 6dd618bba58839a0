//! Endpoint strings, parsed once for both sides.
//!
//! The forms are pymavlink's and MAVProxy's (`mavutil.mavlink_connection`): `udpin:ADDR:PORT`
//! binds and listens, `udpout:HOST:PORT` sends to a fixed address, and the legacy `udp:` is
//! taken as `udpin:` (mavlink_connection's default `input=True`; MAVProxy's `--master udp:`
//! listens). IPv6 addresses go in brackets (`udpin:[::1]:14550`); a hostname is resolved,
//! IPv4 preferred when it has both (BlueOS and ArduPilot speak IPv4). An empty host in
//! `udpin::14550` means every interface, as in pymavlink.

use std::fmt;
use std::net::{IpAddr, Ipv4Addr, SocketAddr, ToSocketAddrs};
use std::str::FromStr;

/// How an endpoint uses its UDP socket.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EndpointKind {
    /// Bind the address and wait for a peer; reply to the peer locked on (see
    /// [`crate::peer::PeerLock`]). Nothing is sent before the first datagram arrives.
    UdpIn,
    /// Bind an ephemeral port of the same address family and send to a fixed address;
    /// only datagrams from that address are accepted.
    UdpOut,
}

impl EndpointKind {
    pub fn as_str(self) -> &'static str {
        match self {
            EndpointKind::UdpIn => "udpin",
            EndpointKind::UdpOut => "udpout",
        }
    }
}

/// One endpoint: what to do with the socket, and the address.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Endpoint {
    pub kind: EndpointKind,
    pub addr: SocketAddr,
}

impl Endpoint {
    pub fn udpin(addr: SocketAddr) -> Self {
        Endpoint {
            kind: EndpointKind::UdpIn,
            addr,
        }
    }

    pub fn udpout(addr: SocketAddr) -> Self {
        Endpoint {
            kind: EndpointKind::UdpOut,
            addr,
        }
    }

    /// The address to bind: the endpoint's own (udpin), or an ephemeral port on the
    /// unspecified address of the destination's family (udpout).
    pub fn bind_addr(&self) -> SocketAddr {
        match self.kind {
            EndpointKind::UdpIn => self.addr,
            EndpointKind::UdpOut if self.addr.is_ipv4() => {
                SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), 0)
            }
            EndpointKind::UdpOut => SocketAddr::new(IpAddr::V6(std::net::Ipv6Addr::UNSPECIFIED), 0),
        }
    }
}

/// A malformed endpoint string; every variant names the string given.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EndpointError {
    #[error("endpoint {0:?}: expected udpin:ADDR:PORT, udpout:HOST:PORT or udp:ADDR:PORT")]
    Syntax(String),
    #[error("endpoint {0:?}: unknown transport {1:?} (udpin, udpout, or udp = udpin)")]
    Transport(String, String),
    #[error("endpoint {0:?}: the port is missing (e.g. {1}:127.0.0.1:14550)")]
    MissingPort(String, &'static str),
    #[error("endpoint {0:?}: port {1:?} is not a number from 0 to 65535")]
    BadPort(String, String),
    #[error("endpoint {0:?}: udpout needs a destination port other than 0")]
    ZeroPort(String),
    #[error("endpoint {0:?}: udpout needs a host to send to")]
    MissingHost(String),
    #[error("endpoint {0:?}: an IPv6 address goes in brackets, e.g. udpin:[::1]:14550")]
    Ipv6Brackets(String),
    #[error("endpoint {0:?}: cannot resolve host {1:?}: {2}")]
    Resolve(String, String, String),
}

impl FromStr for Endpoint {
    type Err = EndpointError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let syntax = || EndpointError::Syntax(s.to_string());
        let (transport, rest) = s.trim().split_once(':').ok_or_else(syntax)?;
        let kind = match transport.to_ascii_lowercase().as_str() {
            "udpin" | "udp" => EndpointKind::UdpIn,
            "udpout" => EndpointKind::UdpOut,
            "" => return Err(syntax()),
            other => return Err(EndpointError::Transport(s.to_string(), other.to_string())),
        };
        let (host, port) = if let Some(r) = rest.strip_prefix('[') {
            let (h, after) = r
                .split_once(']')
                .ok_or_else(|| EndpointError::Ipv6Brackets(s.to_string()))?;
            let port = after
                .strip_prefix(':')
                .ok_or(EndpointError::MissingPort(s.to_string(), kind.as_str()))?;
            (h, port)
        } else {
            let (h, p) = rest
                .rsplit_once(':')
                .ok_or(EndpointError::MissingPort(s.to_string(), kind.as_str()))?;
            if h.contains(':') {
                return Err(EndpointError::Ipv6Brackets(s.to_string()));
            }
            (h, p)
        };
        if port.is_empty() {
            return Err(EndpointError::MissingPort(s.to_string(), kind.as_str()));
        }
        let port: u16 = port
            .parse()
            .map_err(|_| EndpointError::BadPort(s.to_string(), port.to_string()))?;
        if kind == EndpointKind::UdpOut && port == 0 {
            return Err(EndpointError::ZeroPort(s.to_string()));
        }
        let addr = if host.is_empty() {
            if kind == EndpointKind::UdpOut {
                return Err(EndpointError::MissingHost(s.to_string()));
            }
            SocketAddr::new(IpAddr::V4(Ipv4Addr::UNSPECIFIED), port)
        } else if let Ok(ip) = host.parse::<IpAddr>() {
            SocketAddr::new(ip, port)
        } else {
            resolve(host, port)
                .map_err(|e| EndpointError::Resolve(s.to_string(), host.to_string(), e))?
        };
        Ok(Endpoint { kind, addr })
    }
}

/// Resolves a hostname, IPv4 first.
fn resolve(host: &str, port: u16) -> Result<SocketAddr, String> {
    let all: Vec<SocketAddr> = (host, port)
        .to_socket_addrs()
        .map_err(|e| e.to_string())?
        .collect();
    all.iter()
        .find(|a| a.is_ipv4())
        .or_else(|| all.first())
        .copied()
        .ok_or_else(|| "no address".to_string())
}

impl fmt::Display for Endpoint {
    /// The canonical form, which parses back to the same endpoint (`udp:` prints as
    /// `udpin:`; IPv6 in brackets).
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.kind.as_str(), self.addr)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<Endpoint, EndpointError> {
        s.parse()
    }

    #[test]
    fn parses_the_three_transports_and_prints_back() {
        let e = p("udpout:127.0.0.1:14550").unwrap();
        assert_eq!(e, Endpoint::udpout("127.0.0.1:14550".parse().unwrap()));
        let e = p("udpin:0.0.0.0:14551").unwrap();
        assert_eq!(e, Endpoint::udpin("0.0.0.0:14551".parse().unwrap()));
        assert_eq!(e.to_string(), "udpin:0.0.0.0:14551");
        // pymavlink / MAVProxy: udp: listens.
        assert_eq!(p("udp:127.0.0.1:14550").unwrap().kind, EndpointKind::UdpIn);
        assert_eq!(
            p("udp:127.0.0.1:14550").unwrap().to_string(),
            "udpin:127.0.0.1:14550"
        );
        // An empty host on udpin: every interface.
        assert_eq!(
            p("udpin::14555").unwrap().addr,
            "0.0.0.0:14555".parse().unwrap()
        );
        // Port 0 on udpin: an ephemeral port (tests, the embedded emulator).
        assert_eq!(p("udpin:127.0.0.1:0").unwrap().addr.port(), 0);
        for s in [
            "udpout:10.0.0.2:14550",
            "udpin:[::1]:14550",
            "udpout:[fe80::1]:5",
        ] {
            assert_eq!(p(&p(s).unwrap().to_string()).unwrap(), p(s).unwrap(), "{s}");
        }
    }

    #[test]
    fn ipv6_and_hostnames() {
        let e = p("udpin:[::1]:14550").unwrap();
        assert!(e.addr.is_ipv6() && e.addr.ip().is_loopback());
        assert_eq!(e.to_string(), "udpin:[::1]:14550");
        assert_eq!(e.bind_addr(), e.addr);
        let e = p("udpout:localhost:14550").unwrap();
        assert!(e.addr.ip().is_loopback());
        assert!(e.addr.is_ipv4(), "IPv4 preferred: {e}");
        assert!(e.bind_addr().ip().is_unspecified() && e.bind_addr().port() == 0);
        let e = p("udpout:[::1]:14550").unwrap();
        assert!(e.bind_addr().is_ipv6());
    }

    #[test]
    fn errors_name_the_string_and_the_fault() {
        type Case = (&'static str, fn(&EndpointError) -> bool, &'static str);
        let cases: &[Case] = &[
            (
                "tcp:1.2.3.4:5",
                |e| matches!(e, EndpointError::Transport(..)),
                "unknown transport",
            ),
            (
                "udpout:1.2.3.4",
                |e| matches!(e, EndpointError::MissingPort(..)),
                "port is missing",
            ),
            (
                "udpin:1.2.3.4:",
                |e| matches!(e, EndpointError::MissingPort(..)),
                "port is missing",
            ),
            (
                "udpin",
                |e| matches!(e, EndpointError::Syntax(_)),
                "expected udpin",
            ),
            (
                ":1.2.3.4:5",
                |e| matches!(e, EndpointError::Syntax(_)),
                "expected udpin",
            ),
            (
                "udpin:1.2.3.4:99999",
                |e| matches!(e, EndpointError::BadPort(..)),
                "not a number",
            ),
            (
                "udpin:1.2.3.4:-1",
                |e| matches!(e, EndpointError::BadPort(..)),
                "not a number",
            ),
            (
                "udpout:1.2.3.4:0",
                |e| matches!(e, EndpointError::ZeroPort(_)),
                "other than 0",
            ),
            (
                "udpout::14550",
                |e| matches!(e, EndpointError::MissingHost(_)),
                "needs a host",
            ),
            (
                "udpin:::1:14550",
                |e| matches!(e, EndpointError::Ipv6Brackets(_)),
                "brackets",
            ),
            (
                "udpin:[::1:14550",
                |e| matches!(e, EndpointError::Ipv6Brackets(_)),
                "brackets",
            ),
            (
                "udpin:[::1]14550",
                |e| matches!(e, EndpointError::MissingPort(..)),
                "port is missing",
            ),
            (
                "udpin:300.1.1.1:5",
                |e| matches!(e, EndpointError::Resolve(..)),
                "cannot resolve",
            ),
            (
                "udpout:no-such-host.invalid:5",
                |e| matches!(e, EndpointError::Resolve(..)),
                "cannot resolve",
            ),
        ];
        for (s, is, text) in cases {
            let e = p(s).unwrap_err();
            assert!(is(&e), "{s}: {e:?}");
            let msg = e.to_string();
            assert!(msg.contains(&format!("{s:?}")), "names the string: {msg}");
            assert!(msg.contains(text), "{s}: {msg}");
        }
    }
}
