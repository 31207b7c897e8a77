//! Session control: one JSON object per line over a reliable stream (TCP).
//!
//! A client joins with the protocol version, its credential's id, a fresh 16-byte nonce, a
//! proof that it holds the credential, and the scenario it asks for (a built-in's name or a
//! whole TOML scenario, validated by the server with reasons on refusal). The server answers
//! with the session id, its own nonce and where to stream. Both then derive the session's
//! streaming key
//!
//! key = HMAC-SHA-256(credential, "teleop v1 session key" ‖ session id (LE) ‖ client nonce ‖ server nonce)
//!
//! so the key never crosses the wire, differs per session, and cannot be computed by whoever
//! only watched the join. Lines longer than [`MAX_LINE`] bytes, unknown fields and unknown
//! message types are refused with a named reason.

use crate::auth::KEY_LEN;
use hmac::{Hmac, KeyInit, Mac};
use serde::{Deserialize, Serialize};
use sha2::Sha256;

/// Longest control line accepted (a scenario file fits with room to spare).
pub const MAX_LINE: usize = 64 * 1024;

/// Nonce length (bytes) on both sides of a join.
pub const NONCE_LEN: usize = 16;

/// Client → server.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMsg {
    Join {
        version: u16,
        /// Free text naming the client (logs, metrics).
        client: String,
        /// Which credential the server should check the proof against.
        credential_id: String,
        /// 16 bytes, hex.
        nonce: String,
        /// HMAC-SHA-256(credential, "teleop v1 join" ‖ nonce), hex: proves the credential.
        proof: String,
        /// The scenario (ignored when resuming).
        scenario: ScenarioRequest,
        /// Re-attach to this session, whose connection was lost less than the server's grace
        /// period ago, instead of starting one. The same credential must prove itself; the
        /// session gets a fresh key and replay window.
        #[serde(default)]
        resume: Option<u64>,
        /// For a slave-side task (a scenario with `task = ...`): the UDP port, on the control
        /// connection's host, that task samples are sent to. Masters stream from their own port
        /// instead and leave this out.
        #[serde(default)]
        watch_port: Option<u16>,
    },
    /// Start or stop a slave-side task session (supervisory mode).
    Task {
        action: TaskAction,
    },
    /// Change the running session at the next tick boundary: the same KEY=VALUE overrides as
    /// `teleop-server simulate --set` (e.g. `law.assist=false`, `law.k_t=[2.0,2.0]`).
    Reconfigure {
        set: Vec<String>,
    },
    /// Subscribe read-only to a session's stream, instead of joining: the server sends this
    /// connection's client every server sample of `session` (to `udp_port` on the control
    /// connection's host), authenticated under the observer's own key, and the session's
    /// events. Observing needs a credential but not the session's: trainers watch trainees.
    Observe {
        version: u16,
        credential_id: String,
        /// 16 bytes, hex.
        nonce: String,
        /// As for `join`.
        proof: String,
        session: u64,
        /// The UDP port the observer receives on, on the control connection's host.
        udp_port: u16,
    },
    Leave {},
}

/// What a supervisor tells its task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TaskAction {
    /// Run (from where it is).
    Start,
    /// Pause: the task's simulated world is frozen until started again.
    Stop,
}

/// The scenario a client asks for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ScenarioRequest {
    Builtin { name: String },
    Toml { text: String },
}

/// A delay compensation method whose master half runs on the client (PROTOCOL.md, "Delay
/// compensation").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LinkMethod {
    /// The time-domain passivity approach: each sample carries its port's input energy.
    Tdpa,
    /// Wave variables: each sample carries its port's wave.
    Wave,
    /// Model-mediated: the client runs the session's law on its own master; each server sample
    /// carries the environment's force the server's law used (in `link_wave`).
    Model,
}

/// The compensation a session runs, as a join tells its master.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkSetting {
    pub method: LinkMethod,
    /// Wave impedance b (N·s/m), in (0, 10⁴].
    pub wave_impedance: f64,
    /// The server port's drift correction rate (1/s), in [0, 10³] (informative for the client).
    pub drift_rate: f64,
}

impl LinkSetting {
    /// Whether the values are ones a session can run with (a join carrying others is refused).
    pub fn is_valid(&self) -> bool {
        self.wave_impedance.is_finite()
            && self.wave_impedance > 0.0
            && self.wave_impedance <= 1e4
            && self.drift_rate.is_finite()
            && (0.0..=1e3).contains(&self.drift_rate)
    }
}

/// Server → client.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ServerMsg {
    Joined {
        session: u64,
        /// 16 bytes, hex.
        nonce: String,
        /// UDP port to stream master samples to (same host as the control connection).
        udp_port: u16,
        rate_hz: f64,
        dim: u8,
        /// The session's delay compensation, whose master half the client runs (absent: none).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        link: Option<LinkSetting>,
    },
    /// The request was refused; `field` names the offending setting when there is one.
    Refused { reason: String, field: Option<String> },
    /// An observer was subscribed; its streaming key is derived as for a join, with
    /// `observer` in place of the session id.
    Observing {
        session: u64,
        observer: u64,
        /// 16 bytes, hex.
        nonce: String,
        rate_hz: f64,
        dim: u8,
    },
    /// The settings took effect from session tick `tick` on.
    Reconfigured { tick: u64 },
    /// A task action took effect at the task's tick `tick`.
    TaskAck { running: bool, tick: u64 },
    /// Something happened to the session at session tick `tick`: `safe_state`,
    /// `master_back`, `resumed`, `assist`, `reconfigured`, `connection_lost`, `reattached`,
    /// `observer`, `started`, `paused`, `completed`, `finished`, `failed`, `ended`
    /// (PROTOCOL.md says when each is sent).
    Event {
        what: String,
        tick: u64,
        #[serde(default)]
        detail: String,
    },
}

/// Why a control line was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    #[error("control line of {0} bytes exceeds the {max} byte limit", max = MAX_LINE)]
    TooLong(usize),
    #[error("control line is not a valid message: {0}")]
    Malformed(String),
    #[error("{0} is not {len} bytes of hex", len = NONCE_LEN)]
    BadNonce(&'static str),
}

pub fn parse_client(line: &str) -> Result<ClientMsg, ControlError> {
    if line.len() > MAX_LINE {
        return Err(ControlError::TooLong(line.len()));
    }
    serde_json::from_str(line).map_err(|e| ControlError::Malformed(e.to_string()))
}

pub fn parse_server(line: &str) -> Result<ServerMsg, ControlError> {
    if line.len() > MAX_LINE {
        return Err(ControlError::TooLong(line.len()));
    }
    serde_json::from_str(line).map_err(|e| ControlError::Malformed(e.to_string()))
}

/// One line, newline included.
pub fn to_line<T: Serialize>(msg: &T) -> String {
    let mut s = serde_json::to_string(msg).expect("control messages always serialize");
    s.push('\n');
    s
}

pub fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub fn parse_nonce(what: &'static str, s: &str) -> Result<[u8; NONCE_LEN], ControlError> {
    let b = s.as_bytes();
    if b.len() != 2 * NONCE_LEN {
        return Err(ControlError::BadNonce(what));
    }
    let mut out = [0u8; NONCE_LEN];
    for (i, o) in out.iter_mut().enumerate() {
        let pair = std::str::from_utf8(&b[2 * i..2 * i + 2]).map_err(|_| ControlError::BadNonce(what))?;
        *o = u8::from_str_radix(pair, 16).map_err(|_| ControlError::BadNonce(what))?;
    }
    Ok(out)
}

fn mac(credential: &[u8]) -> Hmac<Sha256> {
    <Hmac<Sha256> as KeyInit>::new_from_slice(credential).expect("HMAC takes any key length")
}

/// The join proof for `nonce` under `credential`.
pub fn join_proof(credential: &[u8], nonce: &[u8; NONCE_LEN]) -> [u8; 32] {
    let mut m = mac(credential);
    m.update(b"teleop v1 join");
    m.update(nonce);
    m.finalize().into_bytes().into()
}

/// Checks a join proof (hex) in constant time.
pub fn verify_join_proof(credential: &[u8], nonce: &[u8; NONCE_LEN], proof_hex: &str) -> bool {
    let Ok(a) = parse_hex32(proof_hex) else { return false };
    let mut m = mac(credential);
    m.update(b"teleop v1 join");
    m.update(nonce);
    m.verify_slice(&a).is_ok()
}

fn parse_hex32(s: &str) -> Result<[u8; 32], ()> {
    let b = s.as_bytes();
    if b.len() != 64 {
        return Err(());
    }
    let mut out = [0u8; 32];
    for (i, o) in out.iter_mut().enumerate() {
        let pair = std::str::from_utf8(&b[2 * i..2 * i + 2]).map_err(|_| ())?;
        *o = u8::from_str_radix(pair, 16).map_err(|_| ())?;
    }
    Ok(out)
}

/// The session's streaming key, computed identically by both sides after a join.
pub fn session_key(
    credential: &[u8],
    session: u64,
    client_nonce: &[u8; NONCE_LEN],
    server_nonce: &[u8; NONCE_LEN],
) -> [u8; KEY_LEN] {
    let mut m = mac(credential);
    m.update(b"teleop v1 session key");
    m.update(&session.to_le_bytes());
    m.update(client_nonce);
    m.update(server_nonce);
    m.finalize().into_bytes().into()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn join() -> ClientMsg {
        let nonce = [3u8; NONCE_LEN];
        ClientMsg::Join {
            version: crate::PROTOCOL_VERSION,
            client: "test".into(),
            credential_id: "trainee-1".into(),
            nonce: hex(&nonce),
            proof: hex(&join_proof(b"secret", &nonce)),
            scenario: ScenarioRequest::Builtin { name: "umif-assist".into() },
            resume: None,
            watch_port: None,
        }
    }

    #[test]
    fn messages_round_trip_as_single_lines() {
        let line = to_line(&join());
        assert!(line.ends_with('\n') && line.matches('\n').count() == 1);
        assert_eq!(parse_client(line.trim_end()), Ok(join()));
        let joined =
            ServerMsg::Joined { session: 5, nonce: hex(&[9; 16]), udp_port: 4000, rate_hz: 1000.0, dim: 2, link: None };
        assert_eq!(parse_server(to_line(&joined).trim_end()), Ok(joined));
        let link = Some(LinkSetting { method: LinkMethod::Tdpa, wave_impedance: 20.0, drift_rate: 2.0 });
        let joined =
            ServerMsg::Joined { session: 5, nonce: hex(&[9; 16]), udp_port: 4000, rate_hz: 1000.0, dim: 2, link };
        let line = to_line(&joined);
        assert!(line.contains("\"method\":\"tdpa\""), "{line}");
        assert_eq!(parse_server(line.trim_end()), Ok(joined));
        let task = ClientMsg::Task { action: TaskAction::Start };
        assert_eq!(to_line(&task), "{\"type\":\"task\",\"action\":\"start\"}\n");
        assert_eq!(parse_client(to_line(&task).trim_end()), Ok(task));
    }

    #[test]
    fn resume_is_optional_on_the_wire() {
        let line = to_line(&join());
        let without = line.replace(",\"resume\":null", "").replace(",\"watch_port\":null", "");
        assert_ne!(line, without, "the field is serialised");
        assert_eq!(parse_client(without.trim_end()), Ok(join()));
    }

    #[test]
    fn bad_lines_are_refused_with_reasons() {
        assert!(matches!(parse_client("{\"type\":\"join\"}"), Err(ControlError::Malformed(_))));
        assert!(
            matches!(parse_client("{\"type\":\"leave\",\"extra\":1}"), Err(ControlError::Malformed(m)) if m.contains("extra"))
        );
        assert!(matches!(parse_client("{\"type\":\"fly\"}"), Err(ControlError::Malformed(m)) if m.contains("fly")));
        assert!(matches!(parse_client("not json"), Err(ControlError::Malformed(_))));
        let long = "x".repeat(MAX_LINE + 1);
        assert_eq!(parse_client(&long), Err(ControlError::TooLong(MAX_LINE + 1)));
        assert_eq!(parse_nonce("nonce", "abcd"), Err(ControlError::BadNonce("nonce")));
        assert_eq!(parse_nonce("nonce", &"zz".repeat(16)), Err(ControlError::BadNonce("nonce")));
        assert_eq!(parse_nonce("nonce", &hex(&[0xa5; 16])), Ok([0xa5; 16]));
    }

    #[test]
    fn proof_and_key_need_the_credential() {
        let n = [3u8; NONCE_LEN];
        let proof = hex(&join_proof(b"secret", &n));
        assert!(verify_join_proof(b"secret", &n, &proof));
        assert!(!verify_join_proof(b"guess", &n, &proof));
        assert!(!verify_join_proof(b"secret", &[4; NONCE_LEN], &proof), "proof bound to its nonce");
        assert!(!verify_join_proof(b"secret", &n, "nothex"));
        let k = session_key(b"secret", 7, &n, &[8; NONCE_LEN]);
        assert_eq!(k, session_key(b"secret", 7, &n, &[8; NONCE_LEN]), "both sides agree");
        assert_ne!(k, session_key(b"guess", 7, &n, &[8; NONCE_LEN]));
        assert_ne!(k, session_key(b"secret", 8, &n, &[8; NONCE_LEN]), "per session");
        assert_ne!(k, session_key(b"secret", 7, &n, &[9; NONCE_LEN]), "per server nonce");
    }
}
