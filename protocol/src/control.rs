//! Session control: one JSON object per line over a reliable stream (TCP).
//!
//! A connection begins with the credential handshake ([`crate::handshake`]): the client's
//! `hello` (protocol version, credential id, a fresh 16-byte nonce), the server's `challenge`
//! (its own nonce, the credential's salt and Argon2id cost), then one `join` or `observe`
//! carrying the proof that answers that challenge, and the scenario it asks for (a built-in's
//! name or a whole TOML scenario, validated by the server with reasons on refusal). The server
//! answers with the session id, its signature (it holds the credential's verifier) and where
//! to stream; both derive the session's streaming key from the proof's ClientKey and the two
//! nonces ([`crate::handshake::session_key`]), so the key never crosses the wire, differs per
//! session, and cannot be computed by whoever only watched the join. Lines longer than
//! [`MAX_LINE`] bytes, unknown fields and unknown message types are refused with a named
//! reason.

use crate::handshake::Kdf;
use serde::{Deserialize, Serialize};

/// Longest control line accepted (a scenario file fits with room to spare).
pub const MAX_LINE: usize = 64 * 1024;

/// Nonce length (bytes) on both sides of a join.
pub const NONCE_LEN: usize = 16;

/// The control channel's ALPN protocol name under TLS: the protocol's major version, so that
/// a client and a server of different versions fail at the TLS handshake, saying why.
pub const TLS_ALPN: &[u8] = b"teleop/4";

/// Client → server.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ClientMsg {
    /// The first line of a connection: which credential will prove itself, and the client's
    /// nonce. The server answers `challenge` (or `refused`, e.g. while failed proofs from the
    /// address or for the id are being throttled).
    Hello {
        version: u16,
        credential_id: String,
        /// 16 bytes, hex.
        nonce: String,
    },
    Join {
        /// Free text naming the client (logs, metrics).
        client: String,
        /// The answer to this connection's `challenge` ([`crate::handshake::ClientProof`]),
        /// 32 bytes of hex.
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
        /// The session to change; absent: the connection's own (the one it joined or
        /// observes). A trainer's credential may name any session, an operator's only its
        /// own. Left out of the line when absent, so a client that does not name one sends
        /// what it always did.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        session: Option<u64>,
    },
    /// Subscribe read-only to a session's stream, instead of joining: the server sends this
    /// connection's client every server sample of `session` (to `udp_port` on the control
    /// connection's host), authenticated under the observer's own key, and the session's
    /// events. An operator's credential observes its own sessions only, an observer's or a
    /// trainer's any (trainers watch trainees; PROTOCOL.md, "Roles").
    Observe {
        /// As for `join`.
        proof: String,
        session: u64,
        /// The UDP port the observer receives on, on the control connection's host.
        udp_port: u16,
    },
    Leave {},
    /// The sessions this connection's credential may observe (an operator's own; every one for
    /// an observer or a trainer), answered with `sessions`. On a connection that has proven
    /// no credential yet it carries the proof, as `join` does, and the connection may then
    /// say `hello` again; on a joined or observing connection it carries none.
    List {
        #[serde(default, skip_serializing_if = "Option::is_none")]
        proof: Option<String>,
    },
}

/// One session as `list` shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SessionInfo {
    pub session: u64,
    /// The credential that started it; empty for the server's own (`serve --local`).
    pub credential_id: String,
    /// Its scenario's name (a task's kind for a task session).
    pub scenario: String,
    /// `mif` or `umif` for teleoperation, `task` for a slave-side task.
    pub law: String,
    /// `running`, `orphaned` (its master's connection lost, within the grace period),
    /// `ending`.
    pub state: String,
    pub observers: u32,
    /// Ticks it has run.
    pub ticks: u64,
    /// Its master's round trip as the server measures it (median, µs), once there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rtt_p50_us: Option<f64>,
    /// A teleoperation session's coordination error ‖e₁₂‖ = ‖x_s − x_m‖ at its last tick sent
    /// (m), once it has ticked.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub e12_m: Option<f64>,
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
    /// The answer to `hello`: what the client derives its proof with.
    Challenge {
        /// The server's nonce, 16 bytes, hex: the proof answers it, once.
        nonce: String,
        /// The credential's salt, 16 bytes, hex.
        salt: String,
        kdf: Kdf,
    },
    Joined {
        session: u64,
        /// The server's signature of the exchange, 32 bytes of hex: it holds the credential's
        /// verifier (not whoever relayed the challenge).
        signature: String,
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
        /// As for `joined`.
        signature: String,
        rate_hz: f64,
        dim: u8,
    },
    /// The answer to `list`.
    Sessions {
        sessions: Vec<SessionInfo>,
        /// When the list answered a proof: the server's, as in `joined`.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        signature: Option<String>,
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

#[cfg(test)]
mod tests {
    use super::*;

    fn join() -> ClientMsg {
        ClientMsg::Join {
            client: "test".into(),
            proof: hex(&[3; 32]),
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
        let joined = ServerMsg::Joined {
            session: 5,
            signature: hex(&[9; 32]),
            udp_port: 4000,
            rate_hz: 1000.0,
            dim: 2,
            link: None,
        };
        assert_eq!(parse_server(to_line(&joined).trim_end()), Ok(joined));
        let link = Some(LinkSetting { method: LinkMethod::Tdpa, wave_impedance: 20.0, drift_rate: 2.0 });
        let joined =
            ServerMsg::Joined { session: 5, signature: hex(&[9; 32]), udp_port: 4000, rate_hz: 1000.0, dim: 2, link };
        let line = to_line(&joined);
        assert!(line.contains("\"method\":\"tdpa\""), "{line}");
        assert_eq!(parse_server(line.trim_end()), Ok(joined));
        let plain = ClientMsg::Reconfigure { set: vec!["law.ks=3".into()], session: None };
        assert_eq!(to_line(&plain), "{\"type\":\"reconfigure\",\"set\":[\"law.ks=3\"]}\n", "as before sessions");
        assert_eq!(parse_client(to_line(&plain).trim_end()), Ok(plain));
        let named = ClientMsg::Reconfigure { set: vec!["law.ks=3".into()], session: Some(u64::MAX) };
        assert!(to_line(&named).contains(&format!("\"session\":{}", u64::MAX)), "{}", to_line(&named));
        assert_eq!(parse_client(to_line(&named).trim_end()), Ok(named));
        let task = ClientMsg::Task { action: TaskAction::Start };
        assert_eq!(to_line(&task), "{\"type\":\"task\",\"action\":\"start\"}\n");
        assert_eq!(parse_client(to_line(&task).trim_end()), Ok(task));
        let list = ClientMsg::List { proof: None };
        assert_eq!(to_line(&list), "{\"type\":\"list\"}\n");
        assert_eq!(parse_client(to_line(&list).trim_end()), Ok(list));
        let info = SessionInfo {
            session: u64::MAX,
            credential_id: "demo".into(),
            scenario: "umif-assist".into(),
            law: "umif".into(),
            state: "running".into(),
            observers: 2,
            ticks: 1234,
            rtt_p50_us: Some(51.5),
            e12_m: Some(3.25e-4),
        };
        let sessions = ServerMsg::Sessions {
            sessions: vec![info.clone(), SessionInfo { rtt_p50_us: None, e12_m: None, ..info }],
            signature: None,
        };
        assert_eq!(parse_server(to_line(&sessions).trim_end()), Ok(sessions));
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
    fn the_handshake_lines_round_trip() {
        let hello = ClientMsg::Hello { version: 4, credential_id: "trainee-1".into(), nonce: hex(&[1; NONCE_LEN]) };
        assert_eq!(parse_client(to_line(&hello).trim_end()), Ok(hello));
        let challenge = ServerMsg::Challenge { nonce: hex(&[2; NONCE_LEN]), salt: hex(&[3; 16]), kdf: Kdf::DEFAULT };
        let line = to_line(&challenge);
        assert!(line.contains("\"kdf\":{\"m_kib\":19456,\"t\":2,\"p\":1}"), "{line}");
        assert_eq!(parse_server(line.trim_end()), Ok(challenge));
    }
}
