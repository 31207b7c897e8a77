//! A credential as people write it, `ID:SECRET` (the server's also `ROLE@ID:SECRET`): one
//! parser for the server (`serve --credential`, `TELEOP_CREDENTIALS`) and the client
//! (`--credential`, `TELEOP_CREDENTIAL`), so both take the same text; the roles a server gives
//! its credentials ([`Role`]); and the server's credentials file, which holds a verifier and a
//! role per id (`teleop_protocol::handshake`) and never a secret.

use serde::{Deserialize, Serialize};
use teleop_protocol::control::hex;
use teleop_protocol::handshake::{parse_hex, Kdf, Verifier, SALT_LEN};

/// A credential: its id (named in logs and metrics), its shared secret (never shown) and, on
/// the server, its role.
#[derive(Clone, PartialEq, Eq)]
pub struct Credential {
    pub id: String,
    pub secret: Vec<u8>,
    /// What the server lets it do: `ROLE@` before the id, operator without.
    pub role: Role,
}

/// What a credential may do on a server, decided once its proof has succeeded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Joins (starts and resumes) sessions; observes and reconfigures its own only.
    #[default]
    Operator,
    /// Observes any session; joins, resumes, reconfigures and starts tasks of none.
    Observer,
    /// Joins as an operator does; observes and reconfigures any session (a trainer adjusting
    /// a trainee's assist, gains or impedance). Ends none but its own.
    Trainer,
}

impl Role {
    pub const ALL: [Role; 3] = [Role::Operator, Role::Observer, Role::Trainer];

    pub fn name(self) -> &'static str {
        match self {
            Role::Operator => "operator",
            Role::Observer => "observer",
            Role::Trainer => "trainer",
        }
    }

    /// Whether it may start or resume a session.
    pub fn may_join(self) -> bool {
        self != Role::Observer
    }

    /// Whether it may observe a session; `own`: the session was started by the same
    /// credential id.
    pub fn may_observe(self, own: bool) -> bool {
        own || self != Role::Operator
    }

    /// Whether it may reconfigure a session; `own` as for [`may_observe`](Self::may_observe).
    pub fn may_reconfigure(self, own: bool) -> bool {
        match self {
            Role::Operator => own,
            Role::Observer => false,
            Role::Trainer => true,
        }
    }
}

impl std::fmt::Display for Role {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Role {
    type Err = CredentialError;
    fn from_str(s: &str) -> Result<Self, CredentialError> {
        Role::ALL.into_iter().find(|r| r.name() == s).ok_or_else(|| CredentialError::BadRole(s.to_string()))
    }
}

/// Shortest secret accepted (bytes).
pub const MIN_SECRET: usize = 8;

/// Why a credential's text was refused (the secret itself is never repeated).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum CredentialError {
    #[error("expected ID:SECRET (or ROLE@ID:SECRET), e.g. demo:demo-secret")]
    NoColon,
    #[error("the id before ':' is empty")]
    EmptyId,
    #[error("the id {0:?} may hold letters, digits, '-', '_' and '.' only, at most 64 of them")]
    BadId(String),
    #[error("the secret of {id:?} has {len} bytes; at least {MIN_SECRET} are needed")]
    ShortSecret { id: String, len: usize },
    #[error("the role {0:?} is none of operator, observer, trainer")]
    BadRole(String),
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

/// `ID:SECRET`, or `ROLE@ID:SECRET`: the role is read before the first ':' only, where an id
/// cannot hold '@', so a secret may hold ':' and '@' as it likes and `ID:SECRET` means what it
/// always did (an operator).
impl std::str::FromStr for Credential {
    type Err = CredentialError;
    fn from_str(s: &str) -> Result<Self, CredentialError> {
        let (name, secret) = s.split_once(':').ok_or(CredentialError::NoColon)?;
        let (role, id) = match name.split_once('@') {
            Some((role, id)) => (role.parse()?, id),
            None => (Role::Operator, name),
        };
        check_id(id)?;
        // Bytes, as the server's configuration counts them (a secret is bytes on both ends).
        let len = secret.len();
        if len < MIN_SECRET {
            return Err(CredentialError::ShortSecret { id: id.to_string(), len });
        }
        Ok(Self { id: id.to_string(), secret: secret.as_bytes().to_vec(), role })
    }
}

/// Shows the id and role only.
impl std::fmt::Debug for Credential {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Credential({:?}, {}, secret: …)", self.id, self.role)
    }
}

/// Several credentials in one text (`TELEOP_CREDENTIALS`): `ID:SECRET` (or `ROLE@ID:SECRET`)
/// entries separated by newlines (a secret may hold anything else, commas and spaces
/// included).
pub fn parse_list(text: &str) -> Result<Vec<Credential>, CredentialError> {
    text.lines().map(str::trim).filter(|l| !l.is_empty()).map(str::parse).collect()
}

/// A credential as the server keeps it: its id, its verifier (never the secret) and its role.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Stored {
    pub id: String,
    pub verifier: Verifier,
    pub role: Role,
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
    /// Absent: an operator (files written before roles read as they did).
    #[serde(default, skip_serializing_if = "is_operator")]
    role: Role,
    /// 16 bytes, hex.
    salt: String,
    kdf: Kdf,
    /// SHA-256(ClientKey), 32 bytes, hex.
    stored_key: String,
    /// 32 bytes, hex.
    server_key: String,
}

fn is_operator(r: &Role) -> bool {
    *r == Role::Operator
}

/// Why a credentials file was refused: the entry and the field at fault.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FileError {
    #[error("not a credentials file: {0}")]
    Toml(String),
    #[error("credential {index} ({id:?}): {what}")]
    Entry { index: usize, id: String, what: String },
}

/// The verifiers and roles a credentials file holds, checked: ids valid and distinct, salts,
/// keys and costs well-formed, roles known.
pub fn parse_file(text: &str) -> Result<Vec<Stored>, FileError> {
    let file: FileToml = toml::from_str(text).map_err(|e| FileError::Toml(e.to_string()))?;
    let mut out: Vec<Stored> = Vec::with_capacity(file.credential.len());
    for (index, e) in file.credential.into_iter().enumerate() {
        let bad = |what: String| FileError::Entry { index, id: e.id.clone(), what };
        check_id(&e.id).map_err(|err| bad(err.to_string()))?;
        if out.iter().any(|s| s.id == e.id) {
            return Err(bad("the id is given twice".into()));
        }
        let salt = parse_hex::<SALT_LEN>(&e.salt).ok_or_else(|| bad("salt: expected 16 bytes of hex".into()))?;
        let stored_key = parse_hex(&e.stored_key).ok_or_else(|| bad("stored_key: expected 32 bytes of hex".into()))?;
        let server_key = parse_hex(&e.server_key).ok_or_else(|| bad("server_key: expected 32 bytes of hex".into()))?;
        if !e.kdf.is_valid() {
            return Err(bad(format!("kdf: Argon2id cannot run with {:?}", e.kdf)));
        }
        let verifier = Verifier { salt, kdf: e.kdf, stored_key, server_key };
        out.push(Stored { id: e.id.clone(), verifier, role: e.role });
    }
    Ok(out)
}

/// The credentials file of `entries`, as [`parse_file`] reads it (an operator's role is left
/// out: absent is operator).
pub fn render_file(entries: &[Stored]) -> String {
    let file = FileToml {
        credential: entries
            .iter()
            .map(|Stored { id, verifier: v, role }| EntryToml {
                id: id.clone(),
                role: *role,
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
         # role: operator (absent), observer or trainer.\n\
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
        let alice = Stored { id: "alice".into(), verifier: v.clone(), role: Role::Operator };
        let text = render_file(std::slice::from_ref(&alice));
        assert!(!text.contains("the-secret-itself"));
        assert!(!text.contains(&hex(b"the-secret-itself")));
        assert_eq!(parse_file(&text).unwrap(), vec![alice]);
        assert_eq!(parse_file("").unwrap(), vec![], "an empty file is no credentials");
    }

    /// Each entry's role is written and read back; an operator's is left out of the file, and
    /// an entry without one (as every file written before roles) is an operator.
    #[test]
    fn a_credentials_file_round_trips_the_roles_and_absent_is_operator() {
        let v = Verifier::derive(b"secret-secret", [9; SALT_LEN], CHEAP).unwrap();
        let entries: Vec<Stored> = Role::ALL
            .iter()
            .zip(["op", "watcher", "coach"])
            .map(|(&role, id)| Stored { id: id.into(), verifier: v.clone(), role })
            .collect();
        let text = render_file(&entries);
        assert_eq!(parse_file(&text).unwrap(), entries);
        assert_eq!(text.matches("role = ").count(), 2, "only the two that are not operators:\n{text}");
        assert!(text.contains("role = \"observer\"") && text.contains("role = \"trainer\""), "{text}");
        let without = render_file(&entries[..1]);
        assert!(!without.contains("role ="), "{without}");
        let old = without.replace("# role: operator (absent), observer or trainer.\n", "");
        assert_eq!(parse_file(&old).unwrap()[0].role, Role::Operator);
        let err = parse_file(&text.replacen("\"trainer\"", "\"admin\"", 1)).unwrap_err().to_string();
        assert!(err.starts_with("not a credentials file") && err.contains("admin"), "{err}");
    }

    #[test]
    fn role_at_id_colon_secret_sets_the_role_and_id_colon_secret_stays_an_operator() {
        let c: Credential = "trainer@coach:a:secret@with:both".parse().unwrap();
        assert_eq!((c.id.as_str(), c.role, c.secret.as_slice()), ("coach", Role::Trainer, &b"a:secret@with:both"[..]));
        let c: Credential = "demo:observer@x:y".parse().unwrap();
        assert_eq!((c.id.as_str(), c.role), ("demo", Role::Operator), "an '@' in the secret is the secret's");
        assert_eq!("observer@w:abcdefgh".parse::<Credential>().unwrap().role, Role::Observer);
        assert_eq!("operator@w:abcdefgh".parse::<Credential>().unwrap().role, Role::Operator);
        assert_eq!("admin@w:abcdefgh".parse::<Credential>(), Err(CredentialError::BadRole("admin".into())));
        assert_eq!("@w:abcdefgh".parse::<Credential>(), Err(CredentialError::BadRole(String::new())));
        assert_eq!("trainer@:abcdefgh".parse::<Credential>(), Err(CredentialError::EmptyId));
        assert!(matches!("trainer@a@b:abcdefgh".parse::<Credential>(), Err(CredentialError::BadId(_))));
        assert!(!format!("{:?}", "trainer@coach:abcdefgh".parse::<Credential>().unwrap()).contains("abcdefgh"));
        let list = parse_list("demo:demo-secret\ntrainer@coach:coach-secret\n").unwrap();
        assert_eq!(list.iter().map(|c| c.role).collect::<Vec<_>>(), [Role::Operator, Role::Trainer]);
    }

    #[test]
    fn each_role_may_do_what_it_says() {
        use Role::*;
        let may = |r: Role| {
            (r.may_join(), r.may_observe(true), r.may_observe(false), r.may_reconfigure(true), r.may_reconfigure(false))
        };
        assert_eq!(may(Operator), (true, true, false, true, false));
        assert_eq!(may(Observer), (false, true, true, false, false));
        assert_eq!(may(Trainer), (true, true, true, true, true));
        assert_eq!(Role::default(), Operator);
        for r in Role::ALL {
            assert_eq!(r.to_string().parse::<Role>(), Ok(r));
        }
    }

    #[test]
    fn a_bad_credentials_file_names_the_entry_and_field() {
        let v = Verifier::derive(b"secret-secret", [9; SALT_LEN], CHEAP).unwrap();
        let stored = |id: &str| Stored { id: id.into(), verifier: v.clone(), role: Role::Operator };
        let good = render_file(&[stored("alice"), stored("bob")]);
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
