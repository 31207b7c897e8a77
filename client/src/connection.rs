//! One session seen from the client: a master's [`Connection`], or an [`Observer`]'s
//! read-only subscription.

use crate::control_link::{ControlLink, Event};
use crate::downlink::{grow_receive_buffer, Downlink};
use crate::endpoint::{ConnectError, ControlStream, Endpoint};
use crate::lost::LOST_AFTER;
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;
use teleop_protocol::control::TaskAction;
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg};
use teleop_protocol::handshake::{self, ClientProof};
use teleop_protocol::{MasterSample, ServerSample, SessionKey, TaskSample, MASTER_LEN};

/// How long a join or a request waits for the server's answer, and a TCP connection for its
/// handshake (an address that drops packets would otherwise hold a join for minutes).
const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// Why a join (or an observer's or a supervisor's subscription) failed. Every variant names the
/// server; the underlying I/O error, where there is one, is the [`source`](std::error::Error::source).
#[derive(Debug, thiserror::Error)]
pub enum JoinError {
    /// The address names no host (see [`ServerAddr::resolve`](crate::ServerAddr::resolve)).
    #[error("cannot resolve the server address {addr}")]
    Resolve {
        addr: String,
        #[source]
        source: std::io::Error,
    },
    /// No control connection: refused, timed out, no route.
    #[error("cannot connect to {server}")]
    Unreachable {
        server: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    /// Connected, but the connection broke or went silent before the server answered.
    #[error("no answer to the join from {server}")]
    Io {
        server: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    /// The server refused, with its reason and the offending field.
    #[error("{server} refused: {reason}{}", field.as_ref().map(|f| format!(" (field {f})")).unwrap_or_default())]
    Refused { server: SocketAddr, reason: String, field: Option<String> },
    /// Connected, but no TLS session: the server's certificate is not the one trusted
    /// (`--server-ca`), or is for another name (`--server-name`), or the server serves
    /// plaintext.
    #[error("no TLS session with {server}")]
    Tls {
        server: SocketAddr,
        #[source]
        source: std::io::Error,
    },
    /// Not attempted: the channel would be plaintext to an address other than loopback.
    #[error(
        "{server} is not loopback, and the control channel would be plaintext: give the server's certificate \
         (--server-ca FILE, or TELEOP_SERVER_CA), or say --insecure-plaintext for a network you trust"
    )]
    Plaintext { server: SocketAddr },
    #[error("unexpected answer from {server}: {what}")]
    Protocol { server: SocketAddr, what: String },
}

impl JoinError {
    /// The server did not answer at this address (so another address of the same host may).
    pub fn is_unreachable(&self) -> bool {
        matches!(self, JoinError::Unreachable { .. })
    }
}

/// Maps the I/O errors of one join to [`JoinError::Io`] for `server`.
fn io_at(server: SocketAddr) -> impl Fn(std::io::Error) -> JoinError {
    move |source| JoinError::Io { server, source }
}

fn connect_control(to: &Endpoint) -> Result<ControlLink, JoinError> {
    let server = to.addr;
    let stream = ControlStream::connect(to, REPLY_TIMEOUT).map_err(|e| match e {
        ConnectError::Tcp(source) => JoinError::Unreachable { server, source },
        ConnectError::Tls(source) => JoinError::Tls { server, source },
        ConnectError::Plaintext => JoinError::Plaintext { server },
    })?;
    ControlLink::new(stream).map_err(io_at(server))
}

/// A joined session: the control connection (closing it ends the session), the UDP socket, the
/// key and the sequence state of both directions.
pub struct Connection {
    link: ControlLink,
    /// The server → client stream and its counters.
    pub down: Downlink,
    pub session: u64,
    pub rate_hz: f64,
    /// The session's task dimension, as `joined` said: 2 (planar, [`send_sample`](Self::send_sample))
    /// or 3 (a 3-D session, [`send3`](Self::send3)).
    pub dim: u8,
    /// The server's control address.
    pub server: SocketAddr,
    /// How long without a valid server sample before the session counts as lost
    /// ([`drive`](crate::drive) gives up then; [`LOST_AFTER`] unless set).
    pub lost_after: Duration,
    /// The session's delay compensation, whose master half this client runs (None: none).
    pub compensation: Option<control::LinkSetting>,
    /// How long before the server's tick this client's samples should arrive
    /// ([`crate::phase`]; [`crate::phase::DEFAULT_MARGIN`] unless set); None: no phase lock,
    /// the client ticks from its join at the server's rate.
    pub phase_margin: Option<Duration>,
    /// The teleoperation scenario this client asked for, as it reads it (the model-mediated
    /// mode runs its law here); None for a task's or one it cannot read.
    scenario: Option<Box<teleop_core::sim::Scenario>>,
    key: SessionKey,
    seq: u64,
    last_sent: [u8; MASTER_LEN],
}

fn fresh_nonce(server: SocketAddr) -> Result<[u8; control::NONCE_LEN], JoinError> {
    let mut nonce = [0u8; control::NONCE_LEN];
    getrandom::fill(&mut nonce).map_err(|e| JoinError::Io { server, source: std::io::Error::other(e.to_string()) })?;
    Ok(nonce)
}

fn unspecified_like(server: SocketAddr) -> SocketAddr {
    if server.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }.parse().expect("literal")
}

/// The client's side of a connection's credential handshake, once the server's challenge is
/// answered.
struct Proof {
    proof: ClientProof,
    client_nonce: [u8; control::NONCE_LEN],
    server_nonce: [u8; control::NONCE_LEN],
}

impl Proof {
    /// `hello`, the server's challenge, and the proof that answers it
    /// ([`teleop_protocol::handshake`]): Argon2id at the cost the server names, within the
    /// bounds a client accepts.
    fn answer(
        link: &mut ControlLink,
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
    ) -> Result<Self, JoinError> {
        let client_nonce = fresh_nonce(server)?;
        link.send(&ClientMsg::Hello {
            version: teleop_protocol::PROTOCOL_VERSION,
            credential_id: credential_id.into(),
            nonce: control::hex(&client_nonce),
        })
        .map_err(io_at(server))?;
        let bad = |what: String| JoinError::Protocol { server, what };
        let (sn, salt, kdf) = match link.reply(REPLY_TIMEOUT).map_err(io_at(server))? {
            ServerMsg::Challenge { nonce, salt, kdf } => (nonce, salt, kdf),
            ServerMsg::Refused { reason, field } => return Err(JoinError::Refused { server, reason, field }),
            other => return Err(bad(format!("{other:?} instead of a challenge"))),
        };
        let server_nonce =
            handshake::parse_hex(&sn).ok_or_else(|| bad("a challenge nonce that is not 16 bytes of hex".into()))?;
        let salt = handshake::parse_hex(&salt).ok_or_else(|| bad("a salt that is not 16 bytes of hex".into()))?;
        kdf.acceptable_to_client().map_err(bad)?;
        let proof = ClientProof::new(secret, credential_id, &salt, kdf, &client_nonce, &server_nonce)
            .map_err(|e| bad(e.to_string()))?;
        Ok(Self { proof, client_nonce, server_nonce })
    }

    fn hex(&self) -> String {
        control::hex(&self.proof.proof)
    }

    /// The stream's key for `key_id`, once the server's `signature` showed it holds the
    /// credential's verifier (not whoever relayed the challenge).
    fn key(&self, server: SocketAddr, key_id: u64, signature: &str) -> Result<SessionKey, JoinError> {
        self.server_proved(server, signature)?;
        Ok(SessionKey::new(&self.proof.session_key(key_id, &self.client_nonce, &self.server_nonce)))
    }

    /// Whether the server's `signature` shows it holds the credential's verifier.
    fn server_proved(&self, server: SocketAddr, signature: &str) -> Result<(), JoinError> {
        if handshake::parse_hex32(signature).is_some_and(|s| self.proof.server_proved(&s)) {
            return Ok(());
        }
        Err(JoinError::Protocol { server, what: "the server did not prove it holds the credential".into() })
    }
}

/// The sessions a credential may observe on `server` (an operator's own; every one for an
/// observer or a trainer), by id: the credential proves itself for it, and the server proves
/// itself back, as for a join.
pub fn list_sessions(
    server: impl Into<Endpoint>,
    credential_id: &str,
    secret: &[u8],
) -> Result<Vec<control::SessionInfo>, JoinError> {
    let to: Endpoint = server.into();
    let server = to.addr;
    let mut link = connect_control(&to)?;
    let proof = Proof::answer(&mut link, server, credential_id, secret)?;
    link.send(&ClientMsg::List { proof: Some(proof.hex()) }).map_err(io_at(server))?;
    match link.reply(REPLY_TIMEOUT).map_err(io_at(server))? {
        ServerMsg::Sessions { sessions, signature: Some(signature) } => {
            proof.server_proved(server, &signature)?;
            Ok(sessions)
        }
        ServerMsg::Refused { reason, field } => Err(JoinError::Refused { server, reason, field }),
        other => Err(JoinError::Protocol { server, what: format!("{other:?} instead of the sessions") }),
    }
}

impl Connection {
    /// Joins `server` (its control address) with a credential and a scenario.
    pub fn join(
        server: impl Into<Endpoint>,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
    ) -> Result<Self, JoinError> {
        Self::join_via(server, credential_id, secret, scenario, None)
    }

    /// Re-attaches to `session` after its connection was lost (within the server's grace
    /// period); the session continues with a fresh key.
    pub fn resume(
        server: impl Into<Endpoint>,
        credential_id: &str,
        secret: &[u8],
        session: u64,
    ) -> Result<Self, JoinError> {
        Self::connect(
            server.into(),
            credential_id,
            secret,
            ScenarioRequest::Builtin { name: String::new() },
            None,
            Some(session),
        )
    }

    /// As [`Connection::join`], streaming through `via` (e.g. an impairment proxy) instead of
    /// straight to the server's UDP port.
    pub fn join_via(
        server: impl Into<Endpoint>,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
        via: Option<SocketAddr>,
    ) -> Result<Self, JoinError> {
        Self::connect(server.into(), credential_id, secret, scenario, via, None)
    }

    fn connect(
        to: Endpoint,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
        via: Option<SocketAddr>,
        resume: Option<u64>,
    ) -> Result<Self, JoinError> {
        let server = to.addr;
        let io = io_at(server);
        let asked = match &scenario {
            ScenarioRequest::Builtin { name } => teleop_core::sim::scenario::builtin(name),
            ScenarioRequest::Toml { text } => Some(text.as_str()),
        }
        .and_then(|text| teleop_core::sim::Scenario::from_toml(text).ok())
        .map(Box::new);
        let mut link = connect_control(&to)?;
        let proof = Proof::answer(&mut link, server, credential_id, secret)?;
        link.send(&ClientMsg::Join {
            client: "teleop-client".into(),
            proof: proof.hex(),
            scenario,
            resume,
            watch_port: None,
        })
        .map_err(&io)?;
        match link.reply(REPLY_TIMEOUT).map_err(&io)? {
            ServerMsg::Joined { session, signature, udp_port, rate_hz, dim, link: setting } => {
                let key = proof.key(server, session, &signature)?;
                if let Some(l) = setting.filter(|l| !l.is_valid()) {
                    return Err(JoinError::Protocol {
                        server,
                        what: format!("a delay compensation out of range: {l:?}"),
                    });
                }
                let stream_to = via.unwrap_or(SocketAddr::new(server.ip(), udp_port));
                // Of the family of where the stream goes, which a proxy's address may not share
                // with the control address.
                let udp = UdpSocket::bind(unspecified_like(stream_to)).map_err(&io)?;
                udp.connect(stream_to).map_err(&io)?;
                udp.set_nonblocking(true).map_err(&io)?;
                grow_receive_buffer(&udp, 1 << 20);
                Ok(Self {
                    link,
                    down: Downlink::new(udp, key.clone()),
                    session,
                    rate_hz,
                    dim,
                    server,
                    lost_after: LOST_AFTER,
                    compensation: setting,
                    phase_margin: Some(crate::phase::DEFAULT_MARGIN),
                    scenario: asked,
                    key,
                    seq: 0,
                    last_sent: [0; MASTER_LEN],
                })
            }
            ServerMsg::Refused { reason, field } => Err(JoinError::Refused { server, reason, field }),
            other => Err(JoinError::Protocol { server, what: format!("{other:?}") }),
        }
    }

    /// What a server sample tells the master half of the session's compensation.
    pub fn server_report(s: &ServerSample) -> teleop_core::link::PortReport {
        teleop_core::link::PortReport {
            energy: s.link.energy,
            wave: [s.link.wave[0], s.link.wave[1]].into(),
            safe: s.state.safe_state,
            echo_seq: s.echo_seq,
        }
    }

    /// The master half of the session's compensation, fresh (`none` without one).
    pub fn master_port(&self) -> teleop_core::link::MasterPort {
        use teleop_core::link::{Compensation, LinkConfig, MasterPort};
        let Some(l) = self.compensation else { return MasterPort::none() };
        let compensation = match l.method {
            control::LinkMethod::Tdpa => Compensation::Tdpa,
            control::LinkMethod::Wave => Compensation::Wave,
            control::LinkMethod::Model => Compensation::Model,
        };
        let cfg = LinkConfig {
            compensation,
            wave_impedance: l.wave_impedance,
            drift_rate: l.drift_rate,
            ..LinkConfig::default()
        };
        MasterPort::new(&cfg, self.scenario.as_deref())
    }

    /// The client's clock (ns since the join).
    pub fn now_ns(&self) -> u64 {
        self.down.now_ns()
    }

    /// Sends one master sample (planar: the first two components), without a compensation report.
    pub fn send(&mut self, x: [f64; 2], xd: [f64; 2], f_h: [f64; 2]) -> std::io::Result<u64> {
        self.send_reported(x, xd, f_h, &teleop_core::link::PortReport::default())
    }

    /// Sends one master sample with the master half's report of the session's compensation
    /// (the operator present, the master not clutched, a measured F_H).
    pub fn send_reported(
        &mut self,
        x: [f64; 2],
        xd: [f64; 2],
        f_h: [f64; 2],
        report: &teleop_core::link::PortReport,
    ) -> std::io::Result<u64> {
        let s = crate::device::HandleSample { x, xd, f_h, wrench_measured: true, buttons: Default::default() };
        self.send_sample(&s, true, report)
    }

    /// Sends one device sample (with its buttons) and the compensation's report; `renders_force`
    /// false marks the master as one whose operator feels no force.
    pub fn send_sample(
        &mut self,
        s: &crate::device::HandleSample,
        renders_force: bool,
        report: &teleop_core::link::PortReport,
    ) -> std::io::Result<u64> {
        let pad = |v: [f64; 2]| [v[0], v[1], 0.0, 0.0, 0.0, 0.0];
        let link = teleop_protocol::LinkReport::planar(report.energy, report.wave.into());
        let handle = (pad(s.x), pad(s.xd), pad(s.f_h));
        self.send_padded(2, handle, s.wrench_measured, renders_force, s.buttons, link)
    }

    /// Sends one sample of a 3-D session's master (n = 3: the handle's position, velocity and
    /// the operator's force in the task frame); a 3-D session has no delay compensation.
    pub fn send3(
        &mut self,
        x: [f64; 3],
        xd: [f64; 3],
        f_h: [f64; 3],
        buttons: teleop_core::buttons::Buttons,
    ) -> std::io::Result<u64> {
        let pad = |v: [f64; 3]| [v[0], v[1], v[2], 0.0, 0.0, 0.0];
        let link = teleop_protocol::LinkReport::default();
        self.send_padded(3, (pad(x), pad(xd), pad(f_h)), true, true, buttons, link)
    }

    fn send_padded(
        &mut self,
        dim: u8,
        (position, velocity, wrench): ([f64; 6], [f64; 6], [f64; 6]),
        wrench_measured: bool,
        renders_force: bool,
        buttons: teleop_core::buttons::Buttons,
        link: teleop_protocol::LinkReport,
    ) -> std::io::Result<u64> {
        self.seq += 1;
        let now = self.now_ns();
        // No echo for a server sample held longer than the protocol allows: a clamped hold
        // would give the server a wrong round trip.
        let (echo_server_send_ns, hold_ns) = match self.down.newest {
            Some((sent, arrived))
                if sent > 0 && now.saturating_sub(arrived) <= teleop_protocol::stream::MAX_HOLD_NS =>
            {
                (sent, now.saturating_sub(arrived))
            }
            _ => (0, 0),
        };
        let m = MasterSample {
            session: self.session,
            seq: self.seq,
            send_time_ns: now,
            dim,
            position,
            velocity,
            wrench,
            wrench_measured,
            force_not_rendered: !renders_force,
            clutch: buttons.clutch,
            deadman: buttons.deadman,
            echo_server_send_ns,
            hold_ns,
            link,
        };
        m.encode(&self.key, &mut self.last_sent);
        self.down.udp.send(&self.last_sent)?;
        Ok(self.seq)
    }

    /// Sends the last datagram again, byte for byte (a network duplicate, or a replay attack:
    /// the server must refuse it).
    pub fn resend_last(&self) -> std::io::Result<()> {
        self.down.udp.send(&self.last_sent).map(|_| ())
    }

    /// The next valid server sample waiting, with its arrival time on the client clock, if any.
    pub fn receive_one(&mut self) -> Option<(ServerSample, u64)> {
        self.down.receive_one()
    }

    /// See [`Downlink::receive_until`].
    pub fn receive_until(
        &mut self,
        deadline: std::time::Instant,
        on_sample: impl FnMut(ServerSample, u64),
    ) -> std::io::Result<()> {
        self.down.receive_until(deadline, on_sample)
    }

    /// The newest valid server sample that arrived since the last call, if any.
    pub fn receive(&mut self) -> Option<(ServerSample, u64)> {
        self.down.receive()
    }

    /// Asks for live changes (e.g. `law.assist=false`, `law.k_t=[4,4,4,4]`); returns the
    /// server's answer (`Reconfigured` with the tick they took effect at, or `Refused`).
    pub fn reconfigure(&mut self, set: &[&str]) -> std::io::Result<ServerMsg> {
        self.link.send(&ClientMsg::Reconfigure { set: set.iter().map(|s| s.to_string()).collect(), session: None })?;
        self.link.reply(REPLY_TIMEOUT)
    }

    /// The session's events received so far, oldest first.
    pub fn events(&mut self) -> std::io::Result<Vec<Event>> {
        self.link.events()
    }

    /// Waits up to `timeout` for the event `what` (e.g. `safe_state`).
    pub fn wait_event(&mut self, what: &str, timeout: Duration) -> std::io::Result<Option<Event>> {
        self.link.wait_event(what, timeout)
    }

    /// Whether the server has closed the control connection (seen by the last read of it:
    /// [`events`](Self::events), a request).
    pub fn control_closed(&self) -> bool {
        self.link.is_closed()
    }

    /// Drops the control connection without leaving (as a crash or a cut cable would): the
    /// server keeps the session for its grace period.
    pub fn lose_control_connection(&self) -> std::io::Result<()> {
        self.link.shutdown()
    }

    /// Leaves the session, waits until the server has closed it (so that it sends nothing
    /// more), and returns how many valid server samples were still waiting; the downlink's
    /// counters then hold the final counts, and [`events`](Self::events) ends with `ended`.
    pub fn finish(&mut self) -> std::io::Result<u64> {
        self.link.send(&ClientMsg::Leave {})?;
        self.link.drain_until_closed(REPLY_TIMEOUT)?;
        let mut n = 0;
        while self.receive_one().is_some() {
            n += 1;
        }
        Ok(n)
    }

    /// Leaves the session (also done by dropping the connection).
    pub fn leave(mut self) -> std::io::Result<()> {
        self.link.send(&ClientMsg::Leave {})
    }
}

/// What an observer and a supervisor share: a control connection and a stream the server
/// sends to a UDP port of theirs (they stream nothing themselves).
pub struct Watch<S: crate::downlink::Sample> {
    link: ControlLink,
    pub down: Downlink<S>,
    /// The server's control address.
    pub server: SocketAddr,
    /// As [`Connection::lost_after`].
    pub lost_after: Duration,
}

impl<S: crate::downlink::Sample> Watch<S> {
    /// Binds the receiving socket, connects, answers the server's challenge for
    /// `credential_id`, sends `request(port, proof)` and hands the reply to `accept`, which
    /// names the id the stream's key is derived with (the session, or the observer) and the
    /// server's signature — or refuses.
    fn open<T>(
        to: Endpoint,
        credential_id: &str,
        secret: &[u8],
        request: impl FnOnce(u16, String) -> ClientMsg,
        accept: impl FnOnce(&ServerMsg) -> Option<(u64, String, T)>,
    ) -> Result<(Self, T), JoinError> {
        let server = to.addr;
        let io = io_at(server);
        let udp = UdpSocket::bind(unspecified_like(server)).map_err(&io)?;
        let port = udp.local_addr().map_err(&io)?.port();
        let mut link = connect_control(&to)?;
        let proof = Proof::answer(&mut link, server, credential_id, secret)?;
        link.send(&request(port, proof.hex())).map_err(&io)?;
        let reply = link.reply(REPLY_TIMEOUT).map_err(&io)?;
        match (accept(&reply), reply) {
            (Some((key_id, signature, extra)), _) => {
                let key = proof.key(server, key_id, &signature)?;
                udp.set_nonblocking(true).map_err(&io)?;
                grow_receive_buffer(&udp, 1 << 20);
                Ok((Self { link, down: Downlink::new(udp, key), server, lost_after: LOST_AFTER }, extra))
            }
            (None, ServerMsg::Refused { reason, field }) => Err(JoinError::Refused { server, reason, field }),
            (None, other) => Err(JoinError::Protocol { server, what: format!("{other:?}") }),
        }
    }

    /// See [`Downlink::receive_until`].
    pub fn receive_until(
        &mut self,
        deadline: std::time::Instant,
        on_sample: impl FnMut(S, u64),
    ) -> std::io::Result<()> {
        self.down.receive_until(deadline, on_sample)
    }

    pub fn events(&mut self) -> std::io::Result<Vec<Event>> {
        self.link.events()
    }

    pub fn wait_event(&mut self, what: &str, timeout: Duration) -> std::io::Result<Option<Event>> {
        self.link.wait_event(what, timeout)
    }

    /// As [`Connection::control_closed`].
    pub fn control_closed(&self) -> bool {
        self.link.is_closed()
    }

    /// Asks for a reconfiguration of the connection's session (which the server refuses to
    /// observers' credentials, to operators' for others' sessions, and for task sessions).
    pub fn try_reconfigure(&mut self, set: &[&str]) -> std::io::Result<ServerMsg> {
        self.request(&ClientMsg::Reconfigure { set: set.iter().map(|s| s.to_string()).collect(), session: None })
    }

    fn request(&mut self, msg: &ClientMsg) -> std::io::Result<ServerMsg> {
        self.link.send(msg)?;
        self.link.reply(REPLY_TIMEOUT)
    }
}

/// A subscription to a running session (read-only, but for a trainer's
/// [`reconfigure`](Observer::reconfigure)): its server samples (under the observer's
/// own key) and its events. Dropping it unsubscribes.
pub struct Observer<S: crate::downlink::Sample = ServerSample> {
    watch: Watch<S>,
    pub session: u64,
    pub observer: u64,
    pub rate_hz: f64,
}

impl<S: crate::downlink::Sample> std::ops::Deref for Observer<S> {
    type Target = Watch<S>;
    fn deref(&self) -> &Watch<S> {
        &self.watch
    }
}

impl<S: crate::downlink::Sample> std::ops::DerefMut for Observer<S> {
    fn deref_mut(&mut self) -> &mut Watch<S> {
        &mut self.watch
    }
}

impl<S: crate::downlink::Sample> Observer<S> {
    /// Subscribes to `session`: `Observer<ServerSample>` (the default) for a teleoperation
    /// session, `Observer<TaskSample>` for a task session.
    pub fn connect(
        server: impl Into<Endpoint>,
        credential_id: &str,
        secret: &[u8],
        session: u64,
    ) -> Result<Self, JoinError> {
        let (watch, (observer, rate_hz)) = Watch::open(
            server.into(),
            credential_id,
            secret,
            |udp_port, proof| ClientMsg::Observe { proof, session, udp_port },
            |reply| match reply {
                ServerMsg::Observing { observer, signature, rate_hz, .. } => {
                    Some((*observer, signature.clone(), (*observer, *rate_hz)))
                }
                _ => None,
            },
        )?;
        Ok(Self { watch, session, observer, rate_hz })
    }

    /// Changes the observed session's law live, as its master's
    /// [`Connection::reconfigure`] does: for a trainer's credential (or the session's own); the
    /// answer is `Reconfigured` with the tick, or `Refused` with the reason.
    pub fn reconfigure(&mut self, set: &[&str]) -> std::io::Result<ServerMsg> {
        let set = set.iter().map(|s| s.to_string()).collect();
        self.watch.request(&ClientMsg::Reconfigure { set, session: Some(self.session) })
    }
}

/// A slave-side task session (the grasp) seen from its supervisor: it starts and stops the
/// task, and watches it through the task samples the server streams to it.
pub struct Supervisor {
    watch: Watch<TaskSample>,
    pub session: u64,
    pub rate_hz: f64,
}

impl std::ops::Deref for Supervisor {
    type Target = Watch<TaskSample>;
    fn deref(&self) -> &Watch<TaskSample> {
        &self.watch
    }
}

impl std::ops::DerefMut for Supervisor {
    fn deref_mut(&mut self) -> &mut Watch<TaskSample> {
        &mut self.watch
    }
}

impl Supervisor {
    /// Opens a task session (`scenario`: a built-in task such as `grasp`, or a task's TOML).
    /// The task waits at its start pose until [`start`](Self::start).
    pub fn join(
        server: impl Into<Endpoint>,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
    ) -> Result<Self, JoinError> {
        let (watch, (session, rate_hz)) = Watch::open(
            server.into(),
            credential_id,
            secret,
            |watch_port, proof| ClientMsg::Join {
                client: "teleop-client supervisor".into(),
                proof,
                scenario,
                resume: None,
                watch_port: Some(watch_port),
            },
            |reply| match reply {
                ServerMsg::Joined { session, signature, rate_hz, .. } => {
                    Some((*session, signature.clone(), (*session, *rate_hz)))
                }
                _ => None,
            },
        )?;
        Ok(Self { watch, session, rate_hz })
    }

    /// Runs the task; the answer is `TaskAck` with the task tick it started from.
    pub fn start(&mut self) -> std::io::Result<ServerMsg> {
        self.watch.request(&ClientMsg::Task { action: TaskAction::Start })
    }

    /// Pauses it (its simulated world frozen).
    pub fn stop(&mut self) -> std::io::Result<ServerMsg> {
        self.watch.request(&ClientMsg::Task { action: TaskAction::Stop })
    }

    /// Ends the session and waits for the server to close it.
    pub fn finish(&mut self) -> std::io::Result<()> {
        self.watch.link.send(&ClientMsg::Leave {})?;
        self.watch.link.drain_until_closed(REPLY_TIMEOUT)
    }
}
