//! A credential as people write it on a command line, `ID:SECRET`: one parser for the server
//! (`serve --credential`) and the client (`--credential`), so both take the same text.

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
    #[error("the id {0:?} may hold letters, digits, '-', '_' and '.' only")]
    BadId(String),
    #[error("the secret of {id:?} has {len} bytes; at least {MIN_SECRET} are needed")]
    ShortSecret { id: String, len: usize },
}

impl std::str::FromStr for Credential {
    type Err = CredentialError;
    fn from_str(s: &str) -> Result<Self, CredentialError> {
        let (id, secret) = s.split_once(':').ok_or(CredentialError::NoColon)?;
        if id.is_empty() {
            return Err(CredentialError::EmptyId);
        }
        if !id.chars().all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.')) {
            return Err(CredentialError::BadId(id.to_string()));
        }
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
    }
}
