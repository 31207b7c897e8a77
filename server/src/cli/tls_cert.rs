//! `tls-cert`: a self-signed certificate and key for `serve --tls-cert/--tls-key`. Clients
//! pin the certificate (`--server-ca`): without a certificate authority in between, the one
//! file is both the server's identity and what its clients trust.

use super::{ensure_usage, Error};
use anyhow::Context;
use std::io::Write;
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// The names clients reach the server by: DNS names or IP addresses (each becomes a
    /// subject alternative name; a client's --server-name, or its host, must be one).
    #[arg(required = true, value_name = "NAME")]
    pub names: Vec<String>,
    /// Where the certificate goes (PEM): give it to the server and to every client.
    #[arg(long, default_value = "teleop-cert.pem")]
    pub cert: PathBuf,
    /// Where the private key goes (PEM, created readable by its owner only): the server's alone.
    #[arg(long, default_value = "teleop-key.pem")]
    pub key: PathBuf,
    /// Replace files that exist.
    #[arg(long)]
    pub force: bool,
}

pub fn run(a: Args) -> Result<(), Error> {
    for name in &a.names {
        ensure_usage(!name.is_empty() && name.len() <= 253 && !name.contains(char::is_whitespace), || {
            format!("{name:?} is not a DNS name or an IP address")
        })?;
    }
    for p in [&a.cert, &a.key] {
        ensure_usage(a.force || !p.exists(), || format!("{} exists; say --force to replace it", p.display()))?;
    }
    let (cert, key) = teleop_server::serve::tls::self_signed(&a.names).map_err(Error::usage)?;
    write(&a.key, key.as_bytes(), true)?;
    write(&a.cert, cert.as_bytes(), false)?;
    println!(
        "wrote {} (give it to the server and its clients) and {} (the server's alone), for {}",
        a.cert.display(),
        a.key.display(),
        a.names.join(", ")
    );
    Ok(())
}

fn write(path: &Path, bytes: &[u8], private: bool) -> Result<(), Error> {
    use std::os::unix::fs::OpenOptionsExt;
    let mut o = std::fs::OpenOptions::new();
    o.write(true).create(true).truncate(true);
    if private {
        o.mode(0o600);
    }
    let mut f = o.open(path).with_context(|| format!("cannot write {}", path.display()))?;
    if private {
        // A file that existed keeps its mode at open.
        use std::os::unix::fs::PermissionsExt;
        f.set_permissions(std::fs::Permissions::from_mode(0o600))
            .with_context(|| format!("cannot make {} private", path.display()))?;
    }
    f.write_all(bytes).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}
