//! The control channel's TLS 1.3 (rustls, ring): the server's configuration from its PEM
//! identity, and a self-signed identity for `teleop-server tls-cert` and tests. The credential
//! handshake runs inside it as it does in plaintext: TLS keeps the channel's lines from being
//! read or rewritten on the path, the handshake decides who may do what.

use super::config::TlsIdentity;
use rustls::pki_types::pem::PemObject;
use rustls::pki_types::{CertificateDer, PrivateKeyDer};
use std::sync::Arc;
use teleop_protocol::control::TLS_ALPN;

/// The server's TLS configuration: TLS 1.3 only, this protocol's ALPN only.
///
/// On ring's provider, whose key exchanges (X25519, P-256, P-384) are not post-quantum:
/// aws-lc-rs's hybrid X25519MLKEM768 would be, at the cost of a C library built with every
/// clean build. What the channel carries is worth less in ten years than that build now.
#[allow(deprecated)]
pub fn server_config(id: &TlsIdentity) -> Result<Arc<rustls::ServerConfig>, String> {
    let certs = CertificateDer::pem_slice_iter(&id.cert_pem)
        .collect::<Result<Vec<_>, _>>()
        .map_err(|e| format!("the certificate file is not PEM: {e}"))?;
    if certs.is_empty() {
        return Err("the certificate file holds no certificate (-----BEGIN CERTIFICATE-----)".into());
    }
    let key = PrivateKeyDer::from_pem_slice(&id.key_pem)
        .map_err(|e| format!("the key file holds no private key (PKCS#8, PKCS#1 or SEC1 PEM): {e}"))?;
    let mut config = rustls::ServerConfig::builder_with_provider(Arc::new(provider()))
        .with_protocol_versions(&[&rustls::version::TLS13])
        .map_err(|e| e.to_string())?
        .with_no_client_auth()
        .with_single_cert(certs, key)
        .map_err(|e| format!("the certificate and the key do not go together: {e}"))?;
    config.alpn_protocols = vec![TLS_ALPN.to_vec()];
    Ok(Arc::new(config))
}

/// The web view's HTTPS configuration: the control channel's identity and TLS 1.3, with
/// HTTP/1.1's ALPN in place of this protocol's.
pub fn http_config(control: &Arc<rustls::ServerConfig>) -> Arc<rustls::ServerConfig> {
    let mut c = (**control).clone();
    c.alpn_protocols = vec![b"http/1.1".to_vec()];
    Arc::new(c)
}

/// ring's provider with X25519 alone for the key exchange: with ring's default groups rustls
/// settles on P-384, whose handshake took 2.3–2.9 ms here against 0.6–0.7 ms (BENCHMARKS.md,
/// "Control channel transport"), and every TLS client worth the name offers X25519.
#[allow(deprecated)]
pub fn provider() -> rustls::crypto::CryptoProvider {
    let mut p = rustls::crypto::ring::default_provider();
    p.kx_groups = vec![rustls::crypto::ring::kx_group::X25519];
    p
}

/// The configuration [`super::Server::start`] uses: None for a plaintext channel.
pub(super) fn from_config(config: &super::ServerConfig) -> std::io::Result<Option<Arc<rustls::ServerConfig>>> {
    config
        .tls
        .as_ref()
        .map(server_config)
        .transpose()
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))
}

/// A self-signed certificate for `names` (DNS names or IP addresses) and its key, PEM: the
/// certificate is what clients pin (`--server-ca`).
pub fn self_signed(names: &[String]) -> Result<(String, String), String> {
    let key = rcgen::generate_simple_self_signed(names.to_vec()).map_err(|e| e.to_string())?;
    Ok((key.cert.pem(), key.key_pair.serialize_pem()))
}
