//! Where a control connection goes and how: a socket address, and TLS 1.3 with the server's
//! pinned certificate (`--server-ca`), or plaintext. The credential handshake runs inside
//! either; TLS keeps the channel's lines from being read or rewritten on the path.

use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, ServerName};
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::time::Duration;
use teleop_protocol::control::TLS_ALPN;

/// TLS toward one server: whom to trust (its certificate, or the authority that signed it)
/// and the name it must prove.
#[derive(Clone)]
pub struct ClientTls {
    config: Arc<rustls::ClientConfig>,
    name: ServerName<'static>,
}

impl std::fmt::Debug for ClientTls {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "ClientTls({:?})", self.name)
    }
}

impl ClientTls {
    /// Trusts the certificates in `ca_pem` (a self-signed server certificate from
    /// `teleop-server tls-cert`, or an authority's), for a server that proves `name` (a DNS
    /// name or an IP address in its certificate).
    // ring's provider: see the server's `tls` module for why not aws-lc-rs.
    #[allow(deprecated)]
    pub fn pinned(ca_pem: &[u8], name: &str) -> Result<Self, String> {
        let mut roots = rustls::RootCertStore::empty();
        for cert in CertificateDer::pem_slice_iter(ca_pem) {
            let cert = cert.map_err(|e| format!("the certificate file is not PEM: {e}"))?;
            roots.add(cert).map_err(|e| format!("a certificate that cannot be trusted: {e}"))?;
        }
        if roots.is_empty() {
            return Err("the certificate file holds no certificate (-----BEGIN CERTIFICATE-----)".into());
        }
        // X25519 alone, as the server: no round trip lost to a retry for another group.
        let mut provider = rustls::crypto::ring::default_provider();
        provider.kx_groups = vec![rustls::crypto::ring::kx_group::X25519];
        let mut config = rustls::ClientConfig::builder_with_provider(Arc::new(provider))
            .with_protocol_versions(&[&rustls::version::TLS13])
            .map_err(|e| e.to_string())?
            .with_root_certificates(roots)
            .with_no_client_auth();
        config.alpn_protocols = vec![TLS_ALPN.to_vec()];
        let name = ServerName::try_from(name.to_string())
            .map_err(|_| format!("{name:?} is neither a DNS name nor an IP address (--server-name)"))?;
        Ok(Self { config: Arc::new(config), name })
    }
}

/// A server's control address, and TLS toward it if any.
#[derive(Clone, Debug)]
pub struct Endpoint {
    pub addr: SocketAddr,
    pub tls: Option<ClientTls>,
    /// Plaintext to an address other than loopback (`--insecure-plaintext`); refused otherwise.
    pub insecure_plaintext: bool,
}

/// Plaintext, which only a loopback address gets.
impl From<SocketAddr> for Endpoint {
    fn from(addr: SocketAddr) -> Self {
        Self { addr, tls: None, insecure_plaintext: false }
    }
}

impl Endpoint {
    /// TLS to `addr`.
    pub fn tls(addr: SocketAddr, tls: ClientTls) -> Self {
        Self { addr, tls: Some(tls), insecure_plaintext: false }
    }

    /// Whether a connection may go to this endpoint as it is set: TLS, loopback, or insisted on.
    pub fn allowed(&self) -> bool {
        self.tls.is_some() || self.addr.ip().to_canonical().is_loopback() || self.insecure_plaintext
    }
}

/// One control connection's byte stream.
pub enum ControlStream {
    Plain(TcpStream),
    Tls(Box<rustls::StreamOwned<rustls::ClientConnection, TcpStream>>),
}

impl ControlStream {
    /// Connects to `to` within `timeout`, and completes the TLS handshake within it too.
    pub fn connect(to: &Endpoint, timeout: Duration) -> Result<Self, ConnectError> {
        if !to.allowed() {
            return Err(ConnectError::Plaintext);
        }
        let sock = TcpStream::connect_timeout(&to.addr, timeout).map_err(ConnectError::Tcp)?;
        sock.set_nodelay(true).map_err(ConnectError::Tcp)?;
        // A server that takes none of our lines for this long is as good as gone.
        sock.set_write_timeout(Some(timeout)).map_err(ConnectError::Tcp)?;
        let Some(tls) = &to.tls else { return Ok(Self::Plain(sock)) };
        let conn = rustls::ClientConnection::new(tls.config.clone(), tls.name.clone())
            .map_err(|e| ConnectError::Tls(std::io::Error::other(e)))?;
        let mut s = rustls::StreamOwned::new(conn, sock);
        s.sock.set_read_timeout(Some(timeout)).map_err(ConnectError::Tcp)?;
        s.sock.set_write_timeout(Some(timeout)).map_err(ConnectError::Tcp)?;
        while s.conn.is_handshaking() {
            s.conn.complete_io(&mut s.sock).map_err(ConnectError::Tls)?;
        }
        Ok(Self::Tls(Box::new(s)))
    }

    pub fn tcp(&self) -> &TcpStream {
        match self {
            Self::Plain(s) => s,
            Self::Tls(s) => &s.sock,
        }
    }
}

/// Why a control connection did not come up.
#[derive(Debug)]
pub enum ConnectError {
    /// No TCP connection (refused, timed out, no route).
    Tcp(std::io::Error),
    /// TCP, but no TLS session: the server's certificate is not the one trusted, or not for
    /// the name asked, or the server does not speak TLS.
    Tls(std::io::Error),
    /// Plaintext to an address other than loopback, not insisted on.
    Plaintext,
}

impl Read for ControlStream {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        match self {
            Self::Plain(s) => s.read(buf),
            Self::Tls(s) => s.read(buf),
        }
    }
}

impl Write for ControlStream {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Self::Plain(s) => s.write(buf),
            Self::Tls(s) => s.write(buf),
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Self::Plain(s) => s.flush(),
            Self::Tls(s) => s.flush(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plaintext_goes_to_loopback_only_unless_insisted_on() {
        let at = |a: &str| Endpoint::from(a.parse::<SocketAddr>().unwrap());
        assert!(at("127.0.0.1:7700").allowed() && at("[::1]:7700").allowed() && at("127.3.2.1:1").allowed());
        assert!(at("[::ffff:127.0.0.1]:7700").allowed(), "an IPv4 loopback address written as IPv6");
        for far in ["0.0.0.0:7700", "10.0.0.1:7700", "[2001:db8::1]:7700"] {
            assert!(!at(far).allowed(), "{far}");
            assert!(Endpoint { insecure_plaintext: true, ..at(far) }.allowed());
        }
        assert!(matches!(
            ControlStream::connect(&at("10.0.0.1:7700"), Duration::from_secs(1)),
            Err(ConnectError::Plaintext)
        ));
    }

    #[test]
    fn a_pin_needs_a_certificate_and_a_name() {
        assert!(ClientTls::pinned(b"", "localhost").unwrap_err().contains("no certificate"));
        assert!(
            ClientTls::pinned(b"-----BEGIN CERTIFICATE-----\nnot base64\n-----END CERTIFICATE-----\n", "x").is_err()
        );
    }
}
