//! A credential as people write it, `ID:SECRET`: one parser for the server (`serve
//! --credential`, `TELEOP_CREDENTIALS`) and the client (`--credential`, `TELEOP_CREDENTIAL`), so
//! both take the same text; and the server's credentials file, which holds a verifier per id
//! (`teleop_protocol::handshake`) and never a secret.

use serde::{Deserialize, Serialize};
use teleop_protocol::control::hex;
use teleop_protocol::handshake::{parse_hex, Kdf, Verifier, SALT_LEN};

/// A credential: its id (named in logs and metrics) and its shared secret (never shown).
#[derive(Clone, PartialEq, Eq)]
pub struct Credential {
    pub id: String,
    pub secret: Vec<u8>,
}

/// Shortest secret accepted (bytes).
pub const MIN_SECRET: usize = 8;

/// Why a credential's text was refused (the secret itself is never repeated).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CredentialError {
    #[error("expected ID:SECRET, e.g. demo:demo-secret")]
    NoColon,
    #[error("the id before ':' is empty")]
    EmptyId,
    #[error("the id {0:?} may hold letters, digits, '-', '_' and '.' only, at most 64 of them")]
    BadId(String),
    #[error("the secret of {id:?} has {len} bytes; at least {MIN_SECRET} are needed")]
    ShortSecret { id: String, len: usize },
}

/// Longest id (bytes), as a `hello` may name it.
pub const MAX_ID: usize = 64;

/// Checks an id: letters, digits, '-', '_' and '.', 1 to [`MAX_ID`] bytes.
pub fn check_id(id: &str) -> Result<(), CredentialError> {
    if id.is_empty() {
        return Err(CredentialError::EmptyId);
    }
    if id.len() > MAX_ID || !id.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')) {
        return Err(CredentialError::BadId(id.to_string()));
    }
    Ok(())
}

impl std::str::FromStr for Credential {
    type Err = CredentialError;
    fn from_str(s: &str) -> Result<Self, CredentialError> {
        let (id, secret) = s.split_once(':').ok_or(CredentialError::NoColon)?;
        check_id(id)?;
        // Bytes, as the server's configuration counts them (a secret is bytes on both ends).
        let len = secret.len();
        if len < MIN_SECRET {
            return Err(CredentialError::ShortSecret { id: id.to_string(), len });
        }
        Ok(Self { id: id.to_string(), secret: secret.as_bytes().to_vec() })
    }
}

/// Shows the id only.
impl std::fmt::Debug for Credential {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Credential({:?}, secret: …)", self.id)
    }
}

/// Several credentials in one text (`TELEOP_CREDENTIALS`): `ID:SECRET` entries separated by
/// newlines (a secret may hold anything else, commas and spaces included).
pub fn parse_list(text: &str) -> Result<Vec<Credential>, CredentialError> {
    text.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::parse).collect()
}

/// The credentials file: one `[[credential]]` table per id.
#[derive(Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct FileToml {
    #[serde(default)]
    credential: Vec<EntryToml>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct EntryToml {
    id: String,
    /// 16 bytes, hex.
    salt: String,
    kdf: Kdf,
    /// SHA-256(ClientKey), 32 bytes, hex.
    stored_key: String,
    /// 32 bytes, hex.
    server_key: String,
}

/// Why a credentials file was refused: the entry and the field at fault.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FileError {
    #[error("not a credentials file: {0}")]
    Toml(String),
    #[error("credential {index} ({id:?}): {what}")]
    Entry { index: usize, id: String, what: String },
}

/// The verifiers a credentials file holds, checked: ids valid and distinct, salts, keys and
/// costs well-formed.
pub fn parse_file(text: &str) -> Result<Vec<(String, Verifier)>, FileError> {
    let file: FileToml = toml::from_str(text).map_err(|e| FileError::Toml(e.to_string()))?;
    let mut out: Vec<(String, Verifier)> = Vec::with_capacity(file.credential.len());
    for (index, e) in file.credential.into_iter().enumerate() {
        let bad = |what: String| FileError::Entry { index, id: e.id.clone(), what };
        check_id(&e.id).map_err(|err| bad(err.to_string()))?;
        if out.iter().any(|(id, _)| *id == e.id) {
            return Err(bad("the id is given twice".into()));
        }
        let salt = parse_hex::<SALT_LEN>(&e.salt).ok_or_else(|| bad("salt: expected 16 bytes of hex".into()))?;
        let stored_key = parse_hex(&e.stored_key).ok_or_else(|| bad("stored_key: expected 32 bytes of hex".into()))?;
        let server_key = parse_hex(&e.server_key).ok_or_else(|| bad("server_key: expected 32 bytes of hex".into()))?;
        if !e.kdf.is_valid() {
            return Err(bad(format!("kdf: Argon2id cannot run with {:?}", e.kdf)));
        }
        out.push((e.id.clone(), Verifier { salt, kdf: e.kdf, stored_key, server_key }));
    }
    Ok(out)
}

/// The credentials file of `entries`, as [`parse_file`] reads it.
pub fn render_file(entries: &[(String, Verifier)]) -> String {
    let file = FileToml {
        credential: entries
            .iter()
            .map(|(id, v)| EntryToml {
                id: id.clone(),
                salt: hex(&v.salt),
                kdf: v.kdf,
                stored_key: hex(&v.stored_key),
                server_key: hex(&v.server_key),
            })
            .collect(),
    };
    let body = toml::to_string(&file).expect("a credentials file always serializes");
    format!(
        "# teleop credentials: one verifier per id (SCRAM-SHA-256 over Argon2id), never a secret.\n\
         # Written by `teleop-server credential add`; read by `teleop-server serve --credentials`.\n\n{body}"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn id_colon_secret_parses_and_bad_forms_say_what_is_wrong_without_the_secret() {
        let c: Credential = "demo:demo-secret:with-colon".parse().unwrap();
        assert_eq!((c.id.as_str(), c.secret.as_slice()), ("demo", &b"demo-secret:with-colon"[..]));
        assert!(!format!("{c:?}").contains("secret:with"), "the secret is never shown");
        assert_eq!("demo".parse::<Credential>(), Err(CredentialError::NoColon));
        assert_eq!(":abcdefgh".parse::<Credential>(), Err(CredentialError::EmptyId));
        assert!(matches!("a b:abcdefgh".parse::<Credential>(), Err(CredentialError::BadId(_))));
        let e = "demo:short".parse::<Credential>().unwrap_err().to_string();
        assert!(e.contains("5 bytes") && !e.contains("short"), "{e}");
        assert!(matches!(format!("{}:abcdefgh", "a".repeat(65)).parse::<Credential>(), Err(CredentialError::BadId(_))));
        let list = parse_list("a:first secret, with commas\n\n  b:second-secret  \n").unwrap();
        assert_eq!(list.iter().map(|c| c.id.as_str()).collect::<Vec<_>>(), ["a", "b"]);
        assert_eq!(list[0].secret, b"first secret, with commas");
    }

    const CHEAP: Kdf = Kdf { m_kib: 64, t: 1, p: 1 };

    #[test]
    fn a_credentials_file_round_trips_and_holds_no_secret() {
        let v = Verifier::derive(b"the-secret-itself", [9; SALT_LEN], CHEAP).unwrap();
        let text = render_file(&[("alice".into(), v.clone())]);
        assert!(!text.contains("the-secret-itself"));
        assert!(!text.contains(&hex(b"the-secret-itself")));
        assert_eq!(parse_file(&text).unwrap(), vec![("alice".to_string(), v)]);
        assert_eq!(parse_file("").unwrap(), vec![], "an empty file is no credentials");
    }

    #[test]
    fn a_bad_credentials_file_names_the_entry_and_field() {
        let v = Verifier::derive(b"secret-secret", [9; SALT_LEN], CHEAP).unwrap();
        let good = render_file(&[("alice".into(), v.clone()), ("bob".into(), v)]);
        let err = |text: &str| parse_file(text).unwrap_err().to_string();
        assert!(err(&good.replace("\"bob\"", "\"alice\"")).contains("given twice"));
        assert!(err(&good.replace("\"bob\"", "\"b b\"")).contains("credential 1"));
        let short_salt = good.replacen(&hex(&[9; SALT_LEN]), "09", 1);
        assert!(err(&short_salt).contains("credential 0 (\"alice\"): salt"), "{}", err(&short_salt));
        assert!(err(&good.replacen("m_kib = 64", "m_kib = 2", 1)).contains("kdf"));
        assert!(err("[[credential]]\nid = \"x\"\n").starts_with("not a credentials file"));
        assert!(err("secret = \"oops\"\n").contains("unknown field"), "unknown keys are refused");
    }
}
