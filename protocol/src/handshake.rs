//! Proving a credential without sending it, against a server that does not store it: SCRAM
//! (RFC 5802, RFC 7677's SHA-256 profile) with Argon2id (RFC 9106) as its key derivation.
//!
//! The server keeps, per credential, a [`Verifier`]: a salt, the derivation's cost, and two
//! keys derived from the secret — never the secret, nor anything that lets whoever reads the
//! file join (the stored key is a hash of the key a client proves). A join runs
//!
//! 1. client → server: its credential id and a fresh nonce (`hello`);
//! 2. server → client: its own fresh nonce, the credential's salt and cost (`challenge`);
//! 3. client → server: `proof` = ClientKey ⊕ HMAC(StoredKey, AuthMessage);
//! 4. server → client: HMAC(ServerKey, AuthMessage), proving the server holds the verifier,
//!
//! with AuthMessage = "teleop v4 auth" ‖ id length (u16 LE) ‖ id ‖ client nonce ‖ server nonce.
//! The server recovers ClientKey from the proof and checks SHA-256(ClientKey) = StoredKey. A
//! proof answers one server nonce, so nothing captured can be replayed; the session's streaming
//! key is derived from ClientKey and both nonces ([`session_key`]), which an eavesdropper
//! never sees.

use crate::auth::KEY_LEN;
use crate::control::NONCE_LEN;
use hmac::{Hmac, KeyInit, Mac};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

/// Salt length (bytes).
pub const SALT_LEN: usize = 16;

/// Length of every key, proof and signature here (SHA-256).
pub const PROOF_LEN: usize = 32;

/// Argon2id's cost: memory (KiB), passes, lanes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kdf {
    pub m_kib: u32,
    pub t: u32,
    pub p: u32,
}

impl Kdf {
    /// OWASP's first recommendation for Argon2id (19 MiB, 2 passes, 1 lane): tens of ms per
    /// derivation on one core, once per join on the client, never on the server's join path.
    pub const DEFAULT: Kdf = Kdf { m_kib: 19_456, t: 2, p: 1 };

    /// The cheapest cost a client derives with: a server (or whoever pretends to be one) that
    /// asks for less would get a proof it could test password guesses against cheaply.
    pub const CLIENT_MIN: Kdf = Kdf { m_kib: 19_456, t: 2, p: 1 };

    /// The dearest a client accepts: 1 GiB, 16 passes, 16 lanes (a hostile server cannot make
    /// a client exhaust its memory).
    pub const CLIENT_MAX: Kdf = Kdf { m_kib: 1 << 20, t: 16, p: 16 };

    /// Whether Argon2id can run with it at all.
    pub fn is_valid(&self) -> bool {
        (1..=16).contains(&self.p) && self.t >= 1 && self.m_kib >= 8 * self.p && self.m_kib <= Self::CLIENT_MAX.m_kib
    }

    /// Whether a client should derive with it: valid, no cheaper than [`Kdf::CLIENT_MIN`] in
    /// memory and passes, and no dearer than [`Kdf::CLIENT_MAX`].
    pub fn acceptable_to_client(&self) -> Result<(), String> {
        let (lo, hi) = (Self::CLIENT_MIN, Self::CLIENT_MAX);
        if !self.is_valid() {
            return Err(format!("the server asked for an impossible Argon2id cost {self:?}"));
        }
        if self.m_kib < lo.m_kib || self.t < lo.t {
            return Err(format!(
                "the server asked for an Argon2id cost below {} KiB and {} passes ({self:?}): a proof that cheap to test guesses against is not sent",
                lo.m_kib, lo.t
            ));
        }
        if self.m_kib > hi.m_kib || self.t > hi.t || self.p > hi.p {
            return Err(format!("the server asked for an Argon2id cost above {hi:?} ({self:?})"));
        }
        Ok(())
    }
}

/// Why a derivation could not run.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HandshakeError {
    #[error("Argon2id cannot run with {0:?}")]
    BadKdf(Kdf),
}

/// Argon2id(secret, salt) under `kdf`: SCRAM's SaltedPassword.
pub fn salted(secret: &[u8], salt: &[u8; SALT_LEN], kdf: Kdf) -> Result<[u8; PROOF_LEN], HandshakeError> {
    if !kdf.is_valid() {
        return Err(HandshakeError::BadKdf(kdf));
    }
    let params =
        argon2::Params::new(kdf.m_kib, kdf.t, kdf.p, Some(PROOF_LEN)).map_err(|_| HandshakeError::BadKdf(kdf))?;
    let a = argon2::Argon2::new(argon2::Algorithm::Argon2id, argon2::Version::V0x13, params);
    let mut out = [0u8; PROOF_LEN];
    a.hash_password_into(secret, salt, &mut out).map_err(|_| HandshakeError::BadKdf(kdf))?;
    Ok(out)
}

fn hmac(key: &[u8], parts: &[&[u8]]) -> [u8; PROOF_LEN] {
    let mut m = <Hmac<Sha256> as KeyInit>::new_from_slice(key).expect("HMAC takes any key length");
    for p in parts {
        m.update(p);
    }
    m.finalize().into_bytes().into()
}

fn sha256(data: &[u8]) -> [u8; PROOF_LEN] {
    Sha256::digest(data).into()
}

/// The client's two keys from its salted secret: (ClientKey, ServerKey).
pub fn keys(salted: &[u8; PROOF_LEN]) -> ([u8; PROOF_LEN], [u8; PROOF_LEN]) {
    (hmac(salted, &[b"Client Key"]), hmac(salted, &[b"Server Key"]))
}

/// What the server stores for a credential.
#[derive(Clone, PartialEq, Eq)]
pub struct Verifier {
    pub salt: [u8; SALT_LEN],
    pub kdf: Kdf,
    /// SHA-256(ClientKey).
    pub stored_key: [u8; PROOF_LEN],
    pub server_key: [u8; PROOF_LEN],
}

impl Verifier {
    /// The verifier of `secret` under a fresh `salt`.
    pub fn derive(secret: &[u8], salt: [u8; SALT_LEN], kdf: Kdf) -> Result<Self, HandshakeError> {
        let (client_key, server_key) = keys(&salted(secret, &salt, kdf)?);
        Ok(Self { salt, kdf, stored_key: sha256(&client_key), server_key })
    }

    /// A verifier no proof matches, for an id the server does not know: the same for the
    /// same id (as a real one would be), from the server's own `secret`, so that a `challenge`
    /// does not tell which ids exist.
    pub fn decoy(secret: &[u8], id: &str) -> Self {
        let salt_full = hmac(secret, &[b"teleop decoy salt", id.as_bytes()]);
        let mut salt = [0u8; SALT_LEN];
        salt.copy_from_slice(&salt_full[..SALT_LEN]);
        Self {
            salt,
            kdf: Kdf::DEFAULT,
            stored_key: hmac(secret, &[b"teleop decoy stored key", id.as_bytes()]),
            server_key: hmac(secret, &[b"teleop decoy server key", id.as_bytes()]),
        }
    }

    /// Whether `secret` is the credential's, checked from its salted form in constant time:
    /// how a server checks a secret typed into a page (the web view's login), where the
    /// challenge–response of the control channel is not available. Costs one Argon2id.
    pub fn accepts_secret(&self, secret: &[u8]) -> bool {
        let Ok(salted) = salted(secret, &self.salt, self.kdf) else { return false };
        let h = sha256(&keys(&salted).0);
        h.iter().zip(&self.stored_key).fold(0u8, |d, (a, b)| d | (a ^ b)) == 0
    }

    /// The ClientKey `proof` carries, if it is the credential's answer to this exchange.
    pub fn check(
        &self,
        id: &str,
        client_nonce: &[u8; NONCE_LEN],
        server_nonce: &[u8; NONCE_LEN],
        proof: &[u8; PROOF_LEN],
    ) -> Option<[u8; PROOF_LEN]> {
        let signature = hmac(&self.stored_key, &[&auth_message(id, client_nonce, server_nonce)]);
        let mut client_key = [0u8; PROOF_LEN];
        for i in 0..PROOF_LEN {
            client_key[i] = proof[i] ^ signature[i];
        }
        let h = sha256(&client_key);
        // Constant time: how much of the hash matched tells nothing.
        let diff = h.iter().zip(&self.stored_key).fold(0u8, |d, (a, b)| d | (a ^ b));
        (diff == 0).then_some(client_key)
    }

    /// The server's answer to a proof it accepted.
    pub fn signature(
        &self,
        id: &str,
        client_nonce: &[u8; NONCE_LEN],
        server_nonce: &[u8; NONCE_LEN],
    ) -> [u8; PROOF_LEN] {
        hmac(&self.server_key, &[&auth_message(id, client_nonce, server_nonce)])
    }
}

/// Shows nothing of the keys.
impl std::fmt::Debug for Verifier {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Verifier({:?}, keys: …)", self.kdf)
    }
}

fn auth_message(id: &str, client_nonce: &[u8; NONCE_LEN], server_nonce: &[u8; NONCE_LEN]) -> Vec<u8> {
    let id = id.as_bytes();
    let mut m = Vec::with_capacity(14 + 2 + id.len() + 2 * NONCE_LEN);
    m.extend_from_slice(b"teleop v4 auth");
    m.extend_from_slice(&(id.len().min(u16::MAX as usize) as u16).to_le_bytes());
    m.extend_from_slice(id);
    m.extend_from_slice(client_nonce);
    m.extend_from_slice(server_nonce);
    m
}

/// The client's side of one exchange, once it has the server's challenge.
pub struct ClientProof {
    pub proof: [u8; PROOF_LEN],
    client_key: [u8; PROOF_LEN],
    expected_signature: [u8; PROOF_LEN],
}

impl ClientProof {
    /// Derives the proof for `secret` (the Argon2id cost is the caller's to have checked with
    /// [`Kdf::acceptable_to_client`]).
    pub fn new(
        secret: &[u8],
        id: &str,
        salt: &[u8; SALT_LEN],
        kdf: Kdf,
        client_nonce: &[u8; NONCE_LEN],
        server_nonce: &[u8; NONCE_LEN],
    ) -> Result<Self, HandshakeError> {
        let (client_key, server_key) = keys(&salted(secret, salt, kdf)?);
        let am = auth_message(id, client_nonce, server_nonce);
        let signature = hmac(&sha256(&client_key), &[&am]);
        let mut proof = [0u8; PROOF_LEN];
        for i in 0..PROOF_LEN {
            proof[i] = client_key[i] ^ signature[i];
        }
        Ok(Self { proof, client_key, expected_signature: hmac(&server_key, &[&am]) })
    }

    /// Whether the server's signature shows it holds the credential's verifier.
    pub fn server_proved(&self, signature: &[u8; PROOF_LEN]) -> bool {
        let diff = signature.iter().zip(&self.expected_signature).fold(0u8, |d, (a, b)| d | (a ^ b));
        diff == 0
    }

    /// The streaming key of `key_id` (a session or an observer) in this exchange.
    pub fn session_key(
        &self,
        key_id: u64,
        client_nonce: &[u8; NONCE_LEN],
        server_nonce: &[u8; NONCE_LEN],
    ) -> [u8; KEY_LEN] {
        session_key(&self.client_key, key_id, client_nonce, server_nonce)
    }
}

/// A streaming key: HMAC-SHA-256(ClientKey, "teleop v4 session key" ‖ key id (u64 LE) ‖ client
/// nonce ‖ server nonce), computed by the client and by the server from the ClientKey it
/// recovered from the proof.
pub fn session_key(
    client_key: &[u8; PROOF_LEN],
    key_id: u64,
    client_nonce: &[u8; NONCE_LEN],
    server_nonce: &[u8; NONCE_LEN],
) -> [u8; KEY_LEN] {
    hmac(client_key, &[b"teleop v4 session key", &key_id.to_le_bytes(), client_nonce, server_nonce])
}

/// 32 bytes of hex, as proofs and signatures travel.
pub fn parse_hex32(s: &str) -> Option<[u8; PROOF_LEN]> {
    parse_hex(s)
}

/// `N` bytes of hex.
pub fn parse_hex<const N: usize>(s: &str) -> Option<[u8; N]> {
    let b = s.as_bytes();
    if b.len() != 2 * N {
        return None;
    }
    let mut out = [0u8; N];
    for (i, o) in out.iter_mut().enumerate() {
        let pair = std::str::from_utf8(&b[2 * i..2 * i + 2]).ok()?;
        *o = u8::from_str_radix(pair, 16).ok()?;
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Cheap enough for a debug-build test; the exchange is the same at any cost.
    const CHEAP: Kdf = Kdf { m_kib: 64, t: 1, p: 1 };
    const CN: [u8; NONCE_LEN] = [1; NONCE_LEN];
    const SN: [u8; NONCE_LEN] = [2; NONCE_LEN];

    fn exchange(secret: &[u8], v: &Verifier, sn: &[u8; NONCE_LEN]) -> ClientProof {
        ClientProof::new(secret, "alice", &v.salt, v.kdf, &CN, sn).unwrap()
    }

    #[test]
    fn the_right_secret_proves_itself_both_ways_and_both_sides_derive_one_key() {
        let v = Verifier::derive(b"correct horse", [7; SALT_LEN], CHEAP).unwrap();
        let c = exchange(b"correct horse", &v, &SN);
        let client_key = v.check("alice", &CN, &SN, &c.proof).expect("the proof is accepted");
        assert!(c.server_proved(&v.signature("alice", &CN, &SN)), "the server's signature");
        assert_eq!(session_key(&client_key, 9, &CN, &SN), c.session_key(9, &CN, &SN), "one key on both sides");
        assert_ne!(c.session_key(9, &CN, &SN), c.session_key(10, &CN, &SN), "per session");
        assert_ne!(v.stored_key, client_key, "the verifier does not hold the key a client proves");
    }

    /// A page's login: the secret itself is accepted, any other (one byte off, empty, the
    /// salted form) is not, nor is anything by an unknown id's decoy.
    #[test]
    fn a_typed_secret_is_checked_against_the_verifier() {
        let v = Verifier::derive(b"correct horse", [7; SALT_LEN], CHEAP).unwrap();
        assert!(v.accepts_secret(b"correct horse"));
        let salted = salted(b"correct horse", &v.salt, CHEAP).unwrap();
        for wrong in [&b"correct horsf"[..], b"", b"correct horse ", &salted[..]] {
            assert!(!v.accepts_secret(wrong), "{wrong:?}");
        }
        assert!(!Verifier::decoy(b"server", "nobody").accepts_secret(b"correct horse"));
    }

    #[test]
    fn a_wrong_secret_another_id_or_another_challenge_is_refused() {
        let v = Verifier::derive(b"correct horse", [7; SALT_LEN], CHEAP).unwrap();
        assert!(v.check("alice", &CN, &SN, &exchange(b"wrong horse", &v, &SN).proof).is_none(), "wrong secret");
        let c = exchange(b"correct horse", &v, &SN);
        assert!(v.check("mallory", &CN, &SN, &c.proof).is_none(), "bound to the id");
        assert!(v.check("alice", &CN, &[3; NONCE_LEN], &c.proof).is_none(), "a replay under a new challenge");
        assert!(v.check("alice", &[4; NONCE_LEN], &SN, &c.proof).is_none(), "bound to the client nonce");
        let mut flipped = c.proof;
        flipped[31] ^= 1;
        assert!(v.check("alice", &CN, &SN, &flipped).is_none(), "one bit off");
        assert!(
            !c.server_proved(&Verifier::derive(b"other", [7; SALT_LEN], CHEAP).unwrap().signature("alice", &CN, &SN))
        );
    }

    #[test]
    fn a_decoy_is_stable_per_id_and_accepts_nothing() {
        let (a, b) = (Verifier::decoy(b"server secret", "ghost"), Verifier::decoy(b"server secret", "ghost"));
        assert!(a == b && a.kdf == Kdf::DEFAULT, "the same challenge for the same unknown id");
        assert_ne!(a.salt, Verifier::decoy(b"server secret", "other").salt);
        let c = ClientProof::new(b"anything", "ghost", &a.salt, CHEAP, &CN, &SN).unwrap();
        assert!(a.check("ghost", &CN, &SN, &c.proof).is_none());
    }

    #[test]
    fn a_client_derives_only_with_a_cost_in_its_bounds() {
        assert_eq!(Kdf::DEFAULT.acceptable_to_client(), Ok(()));
        assert!(CHEAP.acceptable_to_client().unwrap_err().contains("below"));
        assert!(Kdf { m_kib: 4 << 20, t: 2, p: 1 }.acceptable_to_client().is_err(), "4 GiB");
        assert!(Kdf { m_kib: 19_456, t: 0, p: 1 }.acceptable_to_client().is_err());
        assert_eq!(
            salted(b"x", &[0; SALT_LEN], Kdf { m_kib: 4, t: 1, p: 1 }),
            Err(HandshakeError::BadKdf(Kdf { m_kib: 4, t: 1, p: 1 }))
        );
    }

    /// RFC 9106's construction, checked against the `argon2` crate's own PHC string for the
    /// same inputs: the derivation is the standard one, not a look-alike.
    #[test]
    fn salted_is_standard_argon2id() {
        use argon2::password_hash::{PasswordHasher, SaltString};
        let salt = [5u8; SALT_LEN];
        let ours = salted(b"pw", &salt, CHEAP).unwrap();
        let params = argon2::Params::new(CHEAP.m_kib, CHEAP.t, CHEAP.p, Some(PROOF_LEN)).unwrap();
        let a = argon2::Argon2::new(argon2::Algorithm::Argon2id, argon2::Version::V0x13, params);
        let salt_string = SaltString::encode_b64(&salt).unwrap();
        let phc = a.hash_password(b"pw", &salt_string).unwrap();
        assert_eq!(phc.hash.unwrap().as_bytes(), &ours[..]);
    }
}
