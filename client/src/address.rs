//! A server's control address as people write it: `HOST:PORT`, the host a name (`localhost`),
//! an IPv4 address or an IPv6 address in brackets (`[::1]:7700`).

use crate::JoinError;
use std::net::{SocketAddr, ToSocketAddrs};

/// `HOST:PORT`, checked for its form when parsed and resolved only when used (a name's
/// addresses may change, and a name that resolves to nothing is no usage error).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ServerAddr(String);

/// Why a text is no `HOST:PORT`.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum AddrError {
    #[error("expected HOST:PORT, e.g. 127.0.0.1:7700, localhost:7700 or [::1]:7700")]
    NoPort,
    #[error("the host before ':' is empty")]
    EmptyHost,
    #[error("the port {0:?} is not a number in 1..=65535")]
    BadPort(String),
    #[error("an IPv6 address goes in brackets: [{0}]:PORT")]
    BareIpv6(String),
}

impl std::str::FromStr for ServerAddr {
    type Err = AddrError;
    fn from_str(s: &str) -> Result<Self, AddrError> {
        let (host, port) = s.rsplit_once(':').ok_or(AddrError::NoPort)?;
        if host.is_empty() || host == "[]" {
            return Err(AddrError::EmptyHost);
        }
        if host.contains(':') && !(host.starts_with('[') && host.ends_with(']')) {
            return Err(AddrError::BareIpv6(host.to_string()));
        }
        match port.parse::<u16>() {
            Ok(p) if p > 0 => Ok(Self(s.to_string())),
            _ => Err(AddrError::BadPort(port.to_string())),
        }
    }
}

impl std::fmt::Display for ServerAddr {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl From<SocketAddr> for ServerAddr {
    fn from(a: SocketAddr) -> Self {
        Self(a.to_string())
    }
}

impl ServerAddr {
    /// The host as written (an IPv6 address without its brackets): the name a TLS
    /// certificate must carry unless told otherwise.
    pub fn host(&self) -> &str {
        let host = self.0.rsplit_once(':').map_or(self.0.as_str(), |(h, _)| h);
        host.strip_prefix('[').and_then(|h| h.strip_suffix(']')).unwrap_or(host)
    }

    /// Every address the host has, in the resolver's order.
    pub fn resolve(&self) -> Result<Vec<SocketAddr>, JoinError> {
        let addrs: Vec<SocketAddr> =
            self.0.to_socket_addrs().map_err(|source| JoinError::Resolve { addr: self.0.clone(), source })?.collect();
        if addrs.is_empty() {
            let source = std::io::Error::new(std::io::ErrorKind::NotFound, "the name has no address");
            return Err(JoinError::Resolve { addr: self.0.clone(), source });
        }
        Ok(addrs)
    }

    /// Resolves the host and joins at its first address that answers (`localhost` may be
    /// `::1` and `127.0.0.1`, and a server listen on one of them only). Any answer other than
    /// no answer — a refusal too — is final; when none answers, the last address's error.
    pub fn join_with<T>(&self, mut join: impl FnMut(SocketAddr) -> Result<T, JoinError>) -> Result<T, JoinError> {
        let mut last = None;
        for addr in self.resolve()? {
            match join(addr) {
                Err(e) if e.is_unreachable() => last = Some(e),
                done => return done,
            }
        }
        Err(last.expect("resolve returns at least one address"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_and_port_forms_parse_and_bad_ones_say_what_is_wrong() {
        for ok in ["127.0.0.1:7700", "localhost:7700", "[::1]:7700", "server.example.org:1"] {
            assert_eq!(ok.parse::<ServerAddr>().map(|a| a.to_string()), Ok(ok.to_string()));
        }
        assert_eq!("localhost".parse::<ServerAddr>(), Err(AddrError::NoPort));
        assert_eq!(":7700".parse::<ServerAddr>(), Err(AddrError::EmptyHost));
        assert_eq!("localhost:0".parse::<ServerAddr>(), Err(AddrError::BadPort("0".into())));
        assert_eq!("localhost:http".parse::<ServerAddr>(), Err(AddrError::BadPort("http".into())));
        assert_eq!("::1:7700".parse::<ServerAddr>(), Err(AddrError::BareIpv6("::1".into())));
        // The name a TLS certificate is checked for.
        for (addr, host) in [("localhost:7700", "localhost"), ("[::1]:7700", "::1"), ("10.1.2.3:1", "10.1.2.3")] {
            assert_eq!(addr.parse::<ServerAddr>().unwrap().host(), host);
        }
    }

    #[test]
    fn addresses_resolve_and_an_unknown_host_is_named() {
        let v4: ServerAddr = "127.0.0.1:7700".parse().unwrap();
        assert_eq!(v4.resolve().unwrap(), ["127.0.0.1:7700".parse::<SocketAddr>().unwrap()]);
        let v6: ServerAddr = "[::1]:7700".parse().unwrap();
        assert_eq!(v6.resolve().unwrap(), ["[::1]:7700".parse::<SocketAddr>().unwrap()]);
        // `.invalid` never resolves (RFC 6761).
        let nowhere: ServerAddr = "nosuch.invalid:7700".parse().unwrap();
        let e = nowhere.resolve().unwrap_err();
        assert!(matches!(e, JoinError::Resolve { .. }), "{e:?}");
        assert_eq!(e.to_string(), "cannot resolve the server address nosuch.invalid:7700");
    }

    #[test]
    fn joining_moves_on_from_an_address_that_does_not_answer_only() {
        let addr: ServerAddr = "127.0.0.1:7700".parse().unwrap();
        let unreachable =
            |server| JoinError::Unreachable { server, source: std::io::ErrorKind::ConnectionRefused.into() };
        let mut tried = 0;
        let e = addr.join_with(|a| -> Result<(), _> {
            tried += 1;
            Err(unreachable(a))
        });
        assert!(e.unwrap_err().is_unreachable());
        assert_eq!(tried, 1);
        let refused = addr.join_with(|server| -> Result<(), _> {
            Err(JoinError::Refused { server, reason: "no".into(), field: None })
        });
        assert_eq!(refused.unwrap_err().to_string(), "127.0.0.1:7700 refused: no");
    }
}
