//! One session seen from the client: a master's [`Connection`], or an [`Observer`]'s
//! read-only subscription.

use crate::control_link::{ControlLink, Event};
use crate::downlink::{grow_receive_buffer, Downlink};
use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;
use teleop_protocol::control::TaskAction;
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg};
use teleop_protocol::{MasterSample, ServerSample, SessionKey, TaskSample, MASTER_LEN};

/// How long a join or a request waits for the server's answer.
const REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// Why a join failed.
#[derive(Debug)]
pub enum JoinError {
    Io(std::io::Error),
    /// The server refused, with its reason and the offending field.
    Refused {
        reason: String,
        field: Option<String>,
    },
    Protocol(String),
}

impl std::fmt::Display for JoinError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            JoinError::Io(e) => write!(f, "cannot reach the server: {e}"),
            JoinError::Refused { reason, field: Some(field) } => write!(f, "refused ({field}): {reason}"),
            JoinError::Refused { reason, field: None } => write!(f, "refused: {reason}"),
            JoinError::Protocol(e) => write!(f, "unexpected answer from the server: {e}"),
        }
    }
}

impl std::error::Error for JoinError {}

impl From<std::io::Error> for JoinError {
    fn from(e: std::io::Error) -> Self {
        JoinError::Io(e)
    }
}

/// A joined session: the control connection (closing it ends the session), the UDP socket, the
/// key and the sequence state of both directions.
pub struct Connection {
    link: ControlLink,
    /// The server → client stream and its counters.
    pub down: Downlink,
    pub session: u64,
    pub rate_hz: f64,
    key: SessionKey,
    seq: u64,
    last_sent: [u8; MASTER_LEN],
}

fn fresh_nonce() -> Result<[u8; control::NONCE_LEN], JoinError> {
    let mut nonce = [0u8; control::NONCE_LEN];
    getrandom::fill(&mut nonce).map_err(|e| JoinError::Protocol(e.to_string()))?;
    Ok(nonce)
}

fn unspecified_like(server: SocketAddr) -> SocketAddr {
    if server.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" }.parse().expect("literal")
}

fn server_nonce(hex: &str) -> Result<[u8; control::NONCE_LEN], JoinError> {
    control::parse_nonce("server nonce", hex).map_err(|e| JoinError::Protocol(e.to_string()))
}

impl Connection {
    /// Joins `server` (its control address) with a credential and a scenario.
    pub fn join(
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
    ) -> Result<Self, JoinError> {
        Self::join_via(server, credential_id, secret, scenario, None)
    }

    /// Re-attaches to `session` after its connection was lost (within the server's grace
    /// period); the session continues with a fresh key.
    pub fn resume(server: SocketAddr, credential_id: &str, secret: &[u8], session: u64) -> Result<Self, JoinError> {
        Self::connect(
            server,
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
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
        via: Option<SocketAddr>,
    ) -> Result<Self, JoinError> {
        Self::connect(server, credential_id, secret, scenario, via, None)
    }

    fn connect(
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
        via: Option<SocketAddr>,
        resume: Option<u64>,
    ) -> Result<Self, JoinError> {
        let mut link = ControlLink::new(std::net::TcpStream::connect(server)?)?;
        let nonce = fresh_nonce()?;
        link.send(&ClientMsg::Join {
            version: teleop_protocol::PROTOCOL_VERSION,
            client: "teleop-client".into(),
            credential_id: credential_id.into(),
            nonce: control::hex(&nonce),
            proof: control::hex(&control::join_proof(secret, &nonce)),
            scenario,
            resume,
            watch_port: None,
        })?;
        match link.reply(REPLY_TIMEOUT)? {
            ServerMsg::Joined { session, nonce: theirs, udp_port, rate_hz, .. } => {
                let key = SessionKey::new(&control::session_key(secret, session, &nonce, &server_nonce(&theirs)?));
                let udp = UdpSocket::bind(unspecified_like(server))?;
                udp.connect(via.unwrap_or(SocketAddr::new(server.ip(), udp_port)))?;
                udp.set_nonblocking(true)?;
                grow_receive_buffer(&udp, 1 << 20);
                Ok(Self {
                    link,
                    down: Downlink::new(udp, key.clone()),
                    session,
                    rate_hz,
                    key,
                    seq: 0,
                    last_sent: [0; MASTER_LEN],
                })
            }
            ServerMsg::Refused { reason, field } => Err(JoinError::Refused { reason, field }),
            other => Err(JoinError::Protocol(format!("{other:?}"))),
        }
    }

    /// The client's clock (ns since the join).
    pub fn now_ns(&self) -> u64 {
        self.down.now_ns()
    }

    /// Sends one master sample (planar: the first two components).
    pub fn send(&mut self, x: [f64; 2], xd: [f64; 2], f_h: [f64; 2]) -> std::io::Result<u64> {
        self.seq += 1;
        let pad = |v: [f64; 2]| [v[0], v[1], 0.0, 0.0, 0.0, 0.0];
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
            dim: 2,
            position: pad(x),
            velocity: pad(xd),
            wrench: pad(f_h),
            wrench_measured: true,
            clutch: false,
            deadman: true,
            echo_server_send_ns,
            hold_ns,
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
        self.link.send(&ClientMsg::Reconfigure { set: set.iter().map(|s| s.to_string()).collect() })?;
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
}

impl<S: crate::downlink::Sample> Watch<S> {
    /// Binds the receiving socket, connects, sends `request(port, nonce)` and hands the reply to
    /// `accept`, which names the id the stream's key is derived with (the session, or the
    /// observer) — or refuses.
    fn open<T>(
        server: SocketAddr,
        secret: &[u8],
        request: impl FnOnce(u16, &[u8; control::NONCE_LEN]) -> ClientMsg,
        accept: impl FnOnce(&ServerMsg) -> Option<(u64, String, T)>,
    ) -> Result<(Self, T), JoinError> {
        let udp = UdpSocket::bind(unspecified_like(server))?;
        let port = udp.local_addr()?.port();
        let mut link = ControlLink::new(std::net::TcpStream::connect(server)?)?;
        let nonce = fresh_nonce()?;
        link.send(&request(port, &nonce))?;
        let reply = link.reply(REPLY_TIMEOUT)?;
        match (accept(&reply), reply) {
            (Some((key_id, theirs, extra)), _) => {
                let key = SessionKey::new(&control::session_key(secret, key_id, &nonce, &server_nonce(&theirs)?));
                udp.set_nonblocking(true)?;
                grow_receive_buffer(&udp, 1 << 20);
                Ok((Self { link, down: Downlink::new(udp, key) }, extra))
            }
            (None, ServerMsg::Refused { reason, field }) => Err(JoinError::Refused { reason, field }),
            (None, other) => Err(JoinError::Protocol(format!("{other:?}"))),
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

    /// Asks for a reconfiguration (which the server refuses to observers and task sessions).
    pub fn try_reconfigure(&mut self, set: &[&str]) -> std::io::Result<ServerMsg> {
        self.request(&ClientMsg::Reconfigure { set: set.iter().map(|s| s.to_string()).collect() })
    }

    fn request(&mut self, msg: &ClientMsg) -> std::io::Result<ServerMsg> {
        self.link.send(msg)?;
        self.link.reply(REPLY_TIMEOUT)
    }
}

/// A read-only subscription to a running session: its server samples (under the observer's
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
    pub fn connect(server: SocketAddr, credential_id: &str, secret: &[u8], session: u64) -> Result<Self, JoinError> {
        let (watch, (observer, rate_hz)) = Watch::open(
            server,
            secret,
            |udp_port, nonce| ClientMsg::Observe {
                version: teleop_protocol::PROTOCOL_VERSION,
                credential_id: credential_id.into(),
                nonce: control::hex(nonce),
                proof: control::hex(&control::join_proof(secret, nonce)),
                session,
                udp_port,
            },
            |reply| match reply {
                ServerMsg::Observing { observer, nonce, rate_hz, .. } => {
                    Some((*observer, nonce.clone(), (*observer, *rate_hz)))
                }
                _ => None,
            },
        )?;
        Ok(Self { watch, session, observer, rate_hz })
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
        server: SocketAddr,
        credential_id: &str,
        secret: &[u8],
        scenario: ScenarioRequest,
    ) -> Result<Self, JoinError> {
        let (watch, (session, rate_hz)) = Watch::open(
            server,
            secret,
            |watch_port, nonce| ClientMsg::Join {
                version: teleop_protocol::PROTOCOL_VERSION,
                client: "teleop-client supervisor".into(),
                credential_id: credential_id.into(),
                nonce: control::hex(nonce),
                proof: control::hex(&control::join_proof(secret, nonce)),
                scenario,
                resume: None,
                watch_port: Some(watch_port),
            },
            |reply| match reply {
                ServerMsg::Joined { session, nonce, rate_hz, .. } => {
                    Some((*session, nonce.clone(), (*session, *rate_hz)))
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
