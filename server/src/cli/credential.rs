//! `credential`: the server's credentials file — add (or replace) an id's verifier and role,
//! remove one, list the ids and their roles. The secret is read from `TELEOP_SECRET` or the
//! first line of stdin, never from the command line (where `ps` and shell histories would keep
//! it), and is not written anywhere: the file holds SCRAM verifiers over Argon2id.

use super::{ensure_usage, Error, Exit, OrExit};
use anyhow::Context;
use std::io::BufRead;
use std::path::{Path, PathBuf};
use teleop_core::credential::{self, Role, Stored, MIN_SECRET};
use teleop_protocol::handshake::{Kdf, Verifier, SALT_LEN};

#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub action: Action,
}

#[derive(clap::Subcommand)]
pub enum Action {
    /// Add ID to FILE (created if missing), or replace its verifier: the secret comes from
    /// TELEOP_SECRET, else the first line of stdin.
    Add {
        file: PathBuf,
        id: String,
        /// What the credential may do: operator (join sessions; observe and reconfigure its
        /// own), observer (observe any session; nothing else), trainer (join; observe and
        /// reconfigure any session). Default: operator for a new ID, its role for one replaced.
        #[arg(long, value_name = "operator|observer|trainer", value_parser = parse_role)]
        role: Option<Role>,
        /// Argon2id memory (KiB): the client derives with it at every join.
        #[arg(long, default_value_t = Kdf::DEFAULT.m_kib)]
        m_kib: u32,
        /// Argon2id passes.
        #[arg(long, default_value_t = Kdf::DEFAULT.t)]
        passes: u32,
    },
    /// Remove ID from FILE.
    Remove { file: PathBuf, id: String },
    /// List the ids in FILE, their Argon2id cost and their role.
    List { file: PathBuf },
}

fn parse_role(text: &str) -> Result<Role, String> {
    text.parse().map_err(|e: credential::CredentialError| e.to_string())
}

/// A credentials file's verifiers and roles; a missing file is none (for `add`).
pub fn read(path: &Path, missing_ok: bool) -> Result<Vec<Stored>, Error> {
    match std::fs::read_to_string(path) {
        Ok(text) => credential::parse_file(&text)
            .with_context(|| {
                format!("{}: fix the file, or write it again with `teleop-server credential add`", path.display())
            })
            .usage(),
        Err(e) if missing_ok && e.kind() == std::io::ErrorKind::NotFound => Ok(Vec::new()),
        Err(e) => Err(e).with_context(|| format!("cannot read the credentials file {}", path.display())).usage(),
    }
}

/// Writes the file whole, through a temporary beside it, so that a crash leaves the old one.
fn write(path: &Path, entries: &[Stored]) -> Result<(), Error> {
    let tmp = path.with_extension("tmp");
    let text = credential::render_file(entries);
    let write = || -> std::io::Result<()> {
        use std::io::Write;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(text.as_bytes())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    };
    write().with_context(|| format!("cannot write the credentials file {}", path.display())).or_exit(Exit::Failure)
}

fn secret() -> Result<Vec<u8>, Error> {
    let secret = match std::env::var("TELEOP_SECRET") {
        Ok(s) => s,
        Err(_) => {
            let mut line = String::new();
            std::io::stdin()
                .lock()
                .read_line(&mut line)
                .context("cannot read the secret from stdin")
                .or_exit(Exit::Failure)?;
            line.trim_end_matches(['\n', '\r']).to_string()
        }
    };
    ensure_usage(secret.len() >= MIN_SECRET, || {
        format!(
            "the secret has {} bytes; at least {MIN_SECRET} are needed (set TELEOP_SECRET or give it on stdin)",
            secret.len()
        )
    })?;
    Ok(secret.into_bytes())
}

pub fn run(a: Args) -> Result<(), Error> {
    match a.action {
        Action::Add { file, id, role, m_kib, passes } => {
            credential::check_id(&id).map_err(|e| Error::usage(format_args!("ID: {e}")))?;
            let kdf = Kdf { m_kib, t: passes, p: 1 };
            kdf.acceptable_to_client()
                .map_err(|e| Error::usage(format_args!("--m-kib/--passes: clients would refuse it: {e}")))?;
            let mut entries = read(&file, true)?;
            let secret = secret()?;
            let mut salt = [0u8; SALT_LEN];
            getrandom::fill(&mut salt).context("the OS random source").or_exit(Exit::Failure)?;
            let verifier = Verifier::derive(&secret, salt, kdf).map_err(Error::usage)?;
            let replaced = entries.iter().position(|e| e.id == id);
            let role = match replaced {
                Some(k) => {
                    let role = role.unwrap_or(entries[k].role);
                    entries[k] = Stored { id: id.clone(), verifier, role };
                    role
                }
                None => {
                    let role = role.unwrap_or_default();
                    entries.push(Stored { id: id.clone(), verifier, role });
                    role
                }
            };
            write(&file, &entries)?;
            let what = if replaced.is_some() { "replaced" } else { "added" };
            println!("{what} {id:?} ({role}) in {} ({} credentials)", file.display(), entries.len());
        }
        Action::Remove { file, id } => {
            let mut entries = read(&file, false)?;
            let before = entries.len();
            entries.retain(|e| e.id != id);
            ensure_usage(entries.len() < before, || format!("{}: no credential {id:?}", file.display()))?;
            write(&file, &entries)?;
            println!("removed {id:?} from {} ({} credentials)", file.display(), entries.len());
        }
        Action::List { file } => {
            for Stored { id, verifier: v, role } in read(&file, false)? {
                println!("{id}\targon2id m={} KiB t={} p={}\t{role}", v.kdf.m_kib, v.kdf.t, v.kdf.p);
            }
        }
    }
    Ok(())
}
