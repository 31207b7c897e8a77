use super::framing::{Framed, LineBuffer};
use crate::catalog::{self, Named};
use crate::events;
use crate::names::{self, Claim, Role};
use crate::remote::{RemoteSession, WatchdogConfig};
use crate::sim::scenario::{LawConfig, Scenario};
use crate::task::HostedTask;
use std::collections::{HashMap, VecDeque};
use std::net::{IpAddr, SocketAddr};
use teleop_protocol::auth::KEY_LEN;
use teleop_protocol::control::{self, ClientMsg, ControlError, ScenarioRequest, ServerMsg, TaskAction, NONCE_LEN};

/// A control connection, as the shell numbers them.
pub type ConnId = u64;
/// A session's id (random, as the wire carries it).
pub type SessionId = u64;

/// Where the control plane's random ids and nonces come from (the OS in the server, a seeded
/// sequence in tests).
pub trait Entropy: Send {
    fn fill(&mut self, buf: &mut [u8]);
}

/// What the server offers, beyond simulated slaves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Offers {
    /// The local zero-copy path is on: sessions may name local drivers and devices (and ROS 2
    /// arms and devices, whose gateways use it).
    pub local_path: bool,
    /// Arm drivers a remote master's scenario may name as its slave (`slave.driver`):
    /// hardware is offered to the network only by name.
    pub drivers: Vec<String>,
    /// The ROS 2 bridge is on.
    pub ros2: bool,
    /// ROS 2 arms (namespaces) a remote master's scenario may name (`slave.ros2`).
    pub ros2_arms: Vec<String>,
}

/// How the control plane is set up.
#[derive(Clone, Debug)]
pub struct ControlConfig {
    pub rate_hz: f64,
    /// The streaming port `joined` tells masters to send to.
    pub udp_port: u16,
    /// Sessions at most (the servo thread's slots).
    pub slots: usize,
    pub watchdog: WatchdogConfig,
    /// How long a session whose control connection was lost (without `leave`) waits, in the
    /// safe state, to be resumed (ns).
    pub grace_ns: u64,
    /// Credentials clients may join with: id → shared secret.
    pub credentials: Vec<(String, Vec<u8>)>,
    pub max_observers: usize,
    pub offers: Offers,
}

/// Observers one session accepts by default.
pub const MAX_OBSERVERS: usize = 8;

/// What a session hosts, as admission hands it to the servo thread.
pub enum Hosted {
    Teleop(Box<RemoteSession>),
    Task(Box<HostedTask>),
}

/// A session to admit: what the shell registers, records and hands to the servo thread.
pub struct Admission {
    pub session: SessionId,
    pub slot: usize,
    /// The streaming key both ends derived ([`control::session_key`]).
    pub key: [u8; KEY_LEN],
    pub credential_id: String,
    pub scenario: Named,
    pub hosted: Hosted,
    /// Task-space dimension (teleoperation) or joints (a task) its samples carry.
    pub dim: u8,
    /// Where its stream goes before any datagram names it: a task's supervisor.
    pub peer: Option<SocketAddr>,
    /// The local drivers and devices it uses (its ROS 2 arm or device under its gateway's name).
    pub claims: Vec<Claim>,
    /// Its master's control connection; `None` for a session the server started itself.
    pub conn: Option<ConnId>,
}

/// A command for the servo thread, acknowledged with the tick it took effect at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ServoCommand {
    /// New law settings (the same law) from the next tick on.
    Retune(LawConfig),
    /// Start (`true`) or stop a task.
    Task(bool),
}

/// What came of a [`ServoCommand`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ack {
    /// Applied from this (session or task) tick on.
    At(u64),
    /// The session was no longer there, or refused it.
    Gone,
    /// Not confirmed in time (it applies when the servo loop catches up).
    TimedOut,
    /// The servo thread's command queue was full: not queued.
    Busy,
}

/// The tick an event is stamped with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum At {
    Tick(u64),
    /// The tick after the last one sent (for what happens between ticks).
    Next,
}

/// Something for the shell to do.
pub enum Effect {
    /// Send a message on a control connection.
    Send {
        conn: ConnId,
        msg: ServerMsg,
    },
    /// Close a control connection once everything sent on it before is written.
    Close {
        conn: ConnId,
    },
    /// Register, record and start a session; answer with [`ControlPlane::admitted`].
    Admit(Box<Admission>),
    /// A resumed session's fresh key (its replay window starts over) and, for a task, its
    /// supervisor's new address (a master's comes with its first datagram).
    Rekey {
        session: SessionId,
        key: [u8; KEY_LEN],
        peer: Option<SocketAddr>,
    },
    /// Send the session's server samples to an observer too, under its own key.
    AddObserver {
        session: SessionId,
        observer: u64,
        key: [u8; KEY_LEN],
        addr: SocketAddr,
    },
    RemoveObserver {
        session: SessionId,
        observer: u64,
    },
    /// Hand the servo thread a command for the session in `slot`; answer with
    /// [`ControlPlane::acked`] under `ticket`.
    Servo {
        ticket: u64,
        session: SessionId,
        slot: usize,
        command: ServoCommand,
    },
    /// End a session: take it off the servo thread, record and tell its last ticks; then
    /// answer with [`ControlPlane::ended`] and close its recording.
    End {
        session: SessionId,
        slot: usize,
    },
    /// An event: into the session's recording, and to these connections (its master's and its
    /// observers').
    Event {
        session: SessionId,
        at: At,
        what: &'static str,
        detail: String,
        conns: Vec<ConnId>,
    },
    /// The answer to a request made with [`ControlPlane::reconfigure_request`]: the tick the
    /// settings took effect at, or why not.
    Answer {
        request: u64,
        result: Result<u64, String>,
    },
}

/// What a control connection is for, once its first message was accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum ConnRole {
    Master(SessionId),
    Observer { session: SessionId, observer: u64 },
}

struct Conn {
    peer_ip: IpAddr,
    lines: LineBuffer,
    role: Option<ConnRole>,
    /// Closed by us, or asked to leave: nothing it sends is read any more.
    closing: bool,
    /// It asked to leave: its session ends with it (a lost connection's waits to be resumed).
    left: bool,
}

enum Kind {
    /// The scenario as currently configured (reconfiguration edits it).
    Teleop(Box<Scenario>),
    Task {
        finished: bool,
    },
}

struct Session {
    slot: usize,
    credential_id: String,
    kind: Kind,
    dim: u8,
    /// The server's nonce of the join (for the `joined` reply once admitted).
    server_nonce: [u8; NONCE_LEN],
    /// The master's connection (None while orphaned, or for a session of the server's own).
    master: Option<ConnId>,
    /// When its master's connection was lost (ns), while it waits to be resumed.
    orphaned_since: Option<u64>,
    /// The shell is admitting it: not yet joinable, observable or resumable.
    admitting: bool,
    /// Its end has begun: no resume, no observer, no second end.
    ending: bool,
    /// The servo thread stopped it (its law diverged or its arm went singular).
    failed: bool,
    observers: Vec<(u64, ConnId)>,
    claims: Vec<Claim>,
}

impl Session {
    /// The connections its events go to.
    fn audience(&self) -> Vec<ConnId> {
        self.master.into_iter().chain(self.observers.iter().map(|(_, c)| *c)).collect()
    }
}

/// Who asked for a servo command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Origin {
    Conn(ConnId),
    Request(u64),
}

enum Waiting {
    /// With the scenario before the change, restored if the command could not be queued.
    Reconfigure {
        set: String,
        before: Box<Scenario>,
    },
    Task {
        run: bool,
    },
}

struct Pending {
    origin: Origin,
    session: SessionId,
    what: Waiting,
}

/// A session as the shell may look at it (metrics, the local path's supervisor).
#[derive(Clone, Debug, PartialEq)]
pub struct SessionView {
    pub id: SessionId,
    pub slot: usize,
    pub credential_id: String,
    pub is_task: bool,
    pub orphaned: bool,
    pub ending: bool,
    pub observers: usize,
    pub claims: Vec<Claim>,
}

/// The authentication every join and observe carries.
struct Auth<'a> {
    version: u16,
    credential_id: &'a str,
    nonce: &'a str,
    proof: &'a str,
}

fn refuse(reason: impl Into<String>, field: Option<&str>) -> ServerMsg {
    ServerMsg::Refused { reason: reason.into(), field: field.map(str::to_string) }
}

/// A refusal as one line: the field it names (unless the reason starts with it), then why.
pub fn refusal_text(m: &ServerMsg) -> String {
    match m {
        ServerMsg::Refused { reason, field: Some(f) } if !reason.starts_with(f.as_str()) => format!("{f}: {reason}"),
        ServerMsg::Refused { reason, .. } => reason.clone(),
        other => format!("{other:?}"),
    }
}

/// The control plane: see the [module](super) documentation.
pub struct ControlPlane {
    cfg: ControlConfig,
    entropy: Box<dyn Entropy>,
    conns: HashMap<ConnId, Conn>,
    sessions: HashMap<SessionId, Session>,
    free: Vec<usize>,
    claims: HashMap<Claim, SessionId>,
    pending: HashMap<u64, Pending>,
    tickets: u64,
    effects: VecDeque<Effect>,
    /// The latest time given (ns).
    now_ns: u64,
}

impl ControlPlane {
    pub fn new(cfg: ControlConfig, entropy: Box<dyn Entropy>) -> Self {
        let free = (0..cfg.slots).rev().collect();
        Self {
            cfg,
            entropy,
            conns: HashMap::new(),
            sessions: HashMap::new(),
            free,
            claims: HashMap::new(),
            pending: HashMap::new(),
            tickets: 0,
            effects: VecDeque::new(),
            now_ns: 0,
        }
    }

    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    /// The next thing for the shell to do.
    pub fn poll_effect(&mut self) -> Option<Effect> {
        self.effects.pop_front()
    }

    /// Everything there is to do, in order.
    pub fn drain(&mut self) -> Vec<Effect> {
        self.effects.drain(..).collect()
    }

    // ---- inputs -------------------------------------------------------------------------

    /// A control connection from `peer_ip` was accepted.
    pub fn open(&mut self, conn: ConnId, peer_ip: IpAddr) {
        // An IPv4 client on a dual-stack socket appears as ::ffff:a.b.c.d; the streaming socket
        // may be IPv4-only.
        let c = Conn {
            peer_ip: peer_ip.to_canonical(),
            lines: LineBuffer::default(),
            role: None,
            closing: false,
            left: false,
        };
        self.conns.insert(conn, c);
    }

    /// Bytes from a control connection, at `now_ns`.
    pub fn receive(&mut self, conn: ConnId, bytes: &[u8], now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        let mut framed = Vec::new();
        match self.conns.get_mut(&conn) {
            Some(c) if !c.closing => c.lines.push(bytes, |f| framed.push(f)),
            _ => return,
        }
        for f in framed {
            if self.conns.get(&conn).is_none_or(|c| c.closing) {
                break;
            }
            match f {
                Framed::Line(line) => self.line(conn, &line),
                Framed::NotUtf8 => {
                    self.reply(conn, refuse(ControlError::Malformed("the line is not UTF-8".into()).to_string(), None))
                }
                Framed::TooLong(n) => {
                    // The rest of the line would read as more lines: say why and close.
                    self.reply(conn, refuse(format!("{}; closing the connection", ControlError::TooLong(n)), None));
                    self.close(conn);
                }
            }
        }
    }

    /// A control connection is gone (its peer closed it, or it failed, or the shell closed it
    /// after an [`Effect::Close`]), at `now_ns`. A master's session that did not `leave`
    /// waits in the safe state for the grace period, to be resumed.
    pub fn closed(&mut self, conn: ConnId, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        let Some(c) = self.conns.remove(&conn) else { return };
        match c.role {
            Some(ConnRole::Master(id)) => {
                let grace = std::time::Duration::from_nanos(self.cfg.grace_ns);
                let Some(s) = self.sessions.get_mut(&id).filter(|s| s.master == Some(conn)) else { return };
                s.master = None;
                if !s.ending && !c.left {
                    s.orphaned_since = Some(now_ns);
                    self.event(id, At::Next, events::CONNECTION_LOST, format!("waiting {grace:?} to be resumed"));
                }
            }
            Some(ConnRole::Observer { session, observer }) => self.drop_observer(session, observer),
            None => {}
        }
    }

    /// What came of an [`Effect::Admit`]: the session runs, or the shell could not start it
    /// (its recording could not be opened…), for this reason.
    pub fn admitted(&mut self, id: SessionId, result: Result<(), String>) {
        let Some(s) = self.sessions.get_mut(&id).filter(|s| s.admitting) else { return };
        match result {
            Ok(()) => {
                s.admitting = false;
                let reply = ServerMsg::Joined {
                    session: id,
                    nonce: control::hex(&s.server_nonce),
                    udp_port: self.cfg.udp_port,
                    rate_hz: self.cfg.rate_hz,
                    dim: s.dim,
                };
                let Some(conn) = s.master else { return };
                match self.conns.get_mut(&conn) {
                    Some(c) => {
                        c.role = Some(ConnRole::Master(id));
                        self.reply(conn, reply);
                    }
                    // The master left while it was admitted: the session waits to be resumed.
                    None => (s.master, s.orphaned_since) = (None, Some(self.now_ns)),
                }
            }
            Err(why) => {
                let s = self.sessions.remove(&id).expect("looked up above");
                self.release(&s);
                if let Some(conn) = s.master {
                    self.reply(conn, refuse(why, None));
                }
            }
        }
    }

    /// What came of an [`Effect::Servo`].
    pub fn acked(&mut self, ticket: u64, ack: Ack) {
        let Some(p) = self.pending.remove(&ticket) else { return };
        let busy = || refuse("the servo loop is busy; try again", None);
        // The reply with the tick it names, or the refusal; and the event it causes.
        let (outcome, event) = match (p.what, ack) {
            (Waiting::Reconfigure { set, .. }, Ack::At(tick)) => {
                (Ok((ServerMsg::Reconfigured { tick }, tick)), Some((tick, events::RECONFIGURED, set)))
            }
            (Waiting::Reconfigure { before, .. }, Ack::Busy) => {
                if let Some(Session { kind: Kind::Teleop(sc), .. }) = self.sessions.get_mut(&p.session) {
                    *sc = before;
                }
                (Err(busy()), None)
            }
            (Waiting::Reconfigure { .. }, Ack::Gone) => (Err(refuse("the session is no longer running", None)), None),
            (Waiting::Reconfigure { .. }, Ack::TimedOut) => {
                (Err(refuse("the change is queued but the servo loop did not confirm it within 0.5 s", None)), None)
            }
            (Waiting::Task { run }, Ack::At(tick)) => {
                let what = if run { events::STARTED } else { events::PAUSED };
                (Ok((ServerMsg::TaskAck { running: run, tick }, tick)), Some((tick, what, String::new())))
            }
            (Waiting::Task { .. }, Ack::Busy) => (Err(busy()), None),
            (Waiting::Task { .. }, Ack::Gone) => (Err(refuse("the task is no longer running", None)), None),
            (Waiting::Task { .. }, Ack::TimedOut) => (
                Err(refuse("the task did not confirm within 0.5 s; it applies when the servo loop catches up", None)),
                None,
            ),
        };
        match p.origin {
            Origin::Conn(conn) => self.reply(conn, outcome.map_or_else(|r| r, |(msg, _)| msg)),
            Origin::Request(request) => {
                let result = outcome.map(|(_, tick)| tick).map_err(|r| refusal_text(&r));
                self.effects.push_back(Effect::Answer { request, result });
            }
        }
        if let Some((tick, what, detail)) = event {
            self.event(p.session, At::Tick(tick), what, detail);
        }
    }

    /// An event the stream side saw in a session's ticks (`events::changes`,
    /// `events::task_changes`): told to its master and observers, and recorded.
    pub fn event(&mut self, id: SessionId, at: At, what: &'static str, detail: String) {
        let Some(s) = self.sessions.get_mut(&id) else { return };
        if what == events::FINISHED {
            if let Kind::Task { finished } = &mut s.kind {
                *finished = true;
            }
        }
        let conns = s.audience();
        self.effects.push_back(Effect::Event { session: id, at, what, detail, conns });
    }

    /// The servo thread stopped a session (its law diverged, its arm went singular): told, and
    /// ended at the next [`poll`](Self::poll).
    pub fn failed(&mut self, id: SessionId) {
        let Some(s) = self.sessions.get_mut(&id).filter(|s| !s.failed) else { return };
        s.failed = true;
        self.event(id, At::Next, events::FAILED, "the law diverged or the arm went singular; the session ends".into());
    }

    /// Ends the sessions whose connection was lost longer than the grace period before
    /// `now_ns`, and those the servo thread stopped.
    pub fn poll(&mut self, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        let grace = self.cfg.grace_ns;
        let expired: Vec<SessionId> = self
            .sessions
            .iter()
            .filter(|(_, s)| {
                !s.ending
                    && !s.admitting
                    && (s.failed || s.orphaned_since.is_some_and(|t| now_ns.saturating_sub(t) > grace))
            })
            .map(|(&id, _)| id)
            .collect();
        for id in expired {
            self.end(id);
        }
    }

    /// Ends every session (the server is stopping).
    pub fn end_all(&mut self) {
        let ids: Vec<SessionId> = self.sessions.iter().filter(|(_, s)| !s.admitting).map(|(&id, _)| id).collect();
        for id in ids {
            self.end(id);
        }
    }

    /// The shell has taken a session off the servo thread and told its last ticks
    /// ([`Effect::End`]): its slot and claims are free; `ended` goes to its master and
    /// observers, whose connections then close, as does a master's that left.
    pub fn ended(&mut self, id: SessionId) {
        self.event(id, At::Next, events::ENDED, String::new());
        let Some(s) = self.sessions.remove(&id) else { return };
        self.release(&s);
        for (_, conn) in &s.observers {
            self.close(*conn);
        }
        if let Some(conn) = s.master.filter(|c| self.conns.get(c).is_some_and(|c| c.left)) {
            self.effects.push_back(Effect::Close { conn });
        }
    }

    /// Starts a session of the server's own (`serve --local`): its master is the local or
    /// ROS 2 device the scenario names, its slave simulated, a driver or a ROS 2 arm. It
    /// runs until the server stops. Refused with a line that names the field at fault.
    pub fn start_local(&mut self, sc: Scenario) -> Result<SessionId, String> {
        if !sc.has_local_master() {
            return Err("master.device: a session the server starts needs a local or ROS 2 device as its master (master.device or master.ros2; a remote master joins over the network)".into());
        }
        if (sc.run.rate_hz - self.cfg.rate_hz).abs() > 1e-9 {
            return Err(format!(
                "run.rate_hz: the scenario runs at {} Hz; this server at {} Hz",
                sc.run.rate_hz, self.cfg.rate_hz
            ));
        }
        let (secret, client_nonce) = (self.nonce().to_vec(), self.nonce());
        let id = self.random_id();
        self.admit_teleop(None, id, "local", &secret, &client_nonce, sc, false).map_err(|r| refusal_text(&r))?;
        Ok(id)
    }

    /// A reconfiguration from outside the control connections (the ROS 2 services): the same
    /// rules and path as a connection's `reconfigure`; the outcome comes as an
    /// [`Effect::Answer`] for `request`.
    pub fn reconfigure_request(&mut self, request: u64, session: SessionId, set: &[String]) {
        if let Err(r) = self.reconfigure(Origin::Request(request), session, set) {
            self.effects.push_back(Effect::Answer { request, result: Err(refusal_text(&r)) });
        }
    }

    // ---- queries ------------------------------------------------------------------------

    /// The sessions running (admitted), in no particular order.
    pub fn sessions(&self) -> Vec<SessionView> {
        self.sessions
            .iter()
            .filter(|(_, s)| !s.admitting)
            .map(|(&id, s)| SessionView {
                id,
                slot: s.slot,
                credential_id: s.credential_id.clone(),
                is_task: matches!(s.kind, Kind::Task { .. }),
                orphaned: s.orphaned_since.is_some(),
                ending: s.ending,
                observers: s.observers.len(),
                claims: s.claims.clone(),
            })
            .collect()
    }

    pub fn session(&self, id: SessionId) -> Option<SessionView> {
        self.sessions().into_iter().find(|s| s.id == id)
    }

    // ---- the requests -------------------------------------------------------------------

    fn line(&mut self, conn: ConnId, line: &str) {
        let role = self.conns.get(&conn).and_then(|c| c.role);
        let msg = match control::parse_client(line.trim_end()) {
            Ok(m) => m,
            Err(e) => return self.reply(conn, refuse(e.to_string(), None)),
        };
        let taken = || refuse("this connection already has a session", None);
        match msg {
            ClientMsg::Join { version, credential_id, nonce, proof, scenario, resume, watch_port, .. } => {
                if role.is_some() {
                    return self.reply(conn, taken());
                }
                let auth = Auth { version, credential_id: &credential_id, nonce: &nonce, proof: &proof };
                if let Err(r) = self.join(conn, auth, scenario, resume, watch_port) {
                    self.reply(conn, r);
                }
            }
            ClientMsg::Observe { version, credential_id, nonce, proof, session, udp_port } => {
                if role.is_some() {
                    return self.reply(conn, taken());
                }
                let auth = Auth { version, credential_id: &credential_id, nonce: &nonce, proof: &proof };
                if let Err(r) = self.observe(conn, auth, session, udp_port) {
                    self.reply(conn, r);
                }
            }
            ClientMsg::Task { action } => match role {
                Some(ConnRole::Master(session)) => {
                    if let Err(r) = self.task_action(conn, session, action == TaskAction::Start) {
                        self.reply(conn, r);
                    }
                }
                Some(ConnRole::Observer { .. }) => {
                    self.reply(conn, refuse("observers cannot start or stop the task", None))
                }
                None => self.reply(conn, refuse("join first", None)),
            },
            ClientMsg::Reconfigure { set } => match role {
                Some(ConnRole::Master(session)) => {
                    if let Err(r) = self.reconfigure(Origin::Conn(conn), session, &set) {
                        self.reply(conn, r);
                    }
                }
                Some(ConnRole::Observer { .. }) => {
                    self.reply(conn, refuse("observers cannot reconfigure the session", None))
                }
                None => self.reply(conn, refuse("join first", None)),
            },
            ClientMsg::Leave {} => self.leave(conn, role),
        }
    }

    /// Checks the version and the proof; the credential's secret and the client's nonce.
    fn authenticate(&self, auth: &Auth) -> Result<(Vec<u8>, [u8; NONCE_LEN]), ServerMsg> {
        if auth.version != teleop_protocol::PROTOCOL_VERSION {
            return Err(refuse(
                format!("protocol version {}; this server speaks {}", auth.version, teleop_protocol::PROTOCOL_VERSION),
                Some("version"),
            ));
        }
        let client_nonce =
            control::parse_nonce("nonce", auth.nonce).map_err(|e| refuse(e.to_string(), Some("nonce")))?;
        let secret = self
            .cfg
            .credentials
            .iter()
            .find(|(id, _)| id == auth.credential_id)
            .map(|(_, s)| s.clone())
            .ok_or_else(|| refuse("unknown credential", Some("credential_id")))?;
        if !control::verify_join_proof(&secret, &client_nonce, auth.proof) {
            return Err(refuse("the proof does not match the credential", Some("proof")));
        }
        Ok((secret, client_nonce))
    }

    fn join(
        &mut self,
        conn: ConnId,
        auth: Auth,
        request: ScenarioRequest,
        resume: Option<SessionId>,
        watch_port: Option<u16>,
    ) -> Result<(), ServerMsg> {
        let (secret, client_nonce) = self.authenticate(&auth)?;
        let credential_id = auth.credential_id;
        let peer_ip = self.conns[&conn].peer_ip;
        if let Some(id) = resume {
            return self.resume(conn, id, credential_id, &secret, &client_nonce, watch_port);
        }
        let scenario = match &request {
            ScenarioRequest::Builtin { name } => {
                let b = catalog::builtin(name)
                    .ok_or_else(|| refuse(format!("no built-in scenario {name:?}"), Some("scenario.name")))?;
                catalog::parse(b.text, &[])
            }
            ScenarioRequest::Toml { text } => catalog::parse(text, &[]),
        }
        .map_err(|e| refuse(e.to_string(), Some("scenario")))?;
        let id = self.random_id();
        match scenario {
            Named::Task(task) => {
                let watch = watch_port.filter(|&p| p != 0).map(|p| SocketAddr::new(peer_ip, p)).ok_or_else(|| {
                    refuse(
                        "a task session streams to the supervisor: give watch_port, the UDP port to send to",
                        Some("watch_port"),
                    )
                })?;
                if (task.rate_hz() - self.cfg.rate_hz).abs() > 1e-9 {
                    return Err(refuse(
                        format!(
                            "the task runs at {} Hz; this server's servo loop runs at {} Hz",
                            task.rate_hz(),
                            self.cfg.rate_hz
                        ),
                        Some("run.rate_hz"),
                    ));
                }
                let hosted = Hosted::Task(Box::new(task.hosted()));
                let dim = task.joints();
                let a = self.admission(Some(conn), id, credential_id, &secret, &client_nonce, Named::Task(task));
                self.admit(a, hosted, dim, Some(watch), Vec::new())
            }
            Named::Teleop(sc) => {
                if (sc.run.rate_hz - self.cfg.rate_hz).abs() > 1e-9 {
                    return Err(refuse(
                        format!(
                            "the scenario runs at {} Hz; this server's servo loop runs at {} Hz",
                            sc.run.rate_hz, self.cfg.rate_hz
                        ),
                        Some("run.rate_hz"),
                    ));
                }
                if sc.has_local_master() {
                    let field = if sc.master.device.is_some() { "master.device" } else { "master.ros2" };
                    return Err(refuse(
                        "a session whose master is a local or ROS 2 device is started by the server (serve --local FILE), not joined",
                        Some(field),
                    ));
                }
                self.admit_teleop(Some(conn), id, credential_id, &secret, &client_nonce, sc, true)
            }
        }
    }

    fn resume(
        &mut self,
        conn: ConnId,
        id: SessionId,
        credential_id: &str,
        secret: &[u8],
        client_nonce: &[u8; NONCE_LEN],
        watch_port: Option<u16>,
    ) -> Result<(), ServerMsg> {
        let peer_ip = self.conns[&conn].peer_ip;
        let server_nonce = self.nonce();
        let s = self
            .sessions
            .get_mut(&id)
            .filter(|s| s.credential_id == credential_id && s.orphaned_since.is_some() && !s.ending && !s.admitting)
            .ok_or_else(|| {
                refuse("no session of this credential is waiting to be resumed under that id", Some("resume"))
            })?;
        // A master's new address comes with its first datagram; a supervisor sends none, so it
        // names its port again.
        let peer = match (&s.kind, watch_port) {
            (Kind::Teleop(_), _) => None,
            (Kind::Task { .. }, Some(p)) if p != 0 => Some(SocketAddr::new(peer_ip, p)),
            (Kind::Task { .. }, _) => {
                return Err(refuse("resuming a task session needs watch_port", Some("watch_port")))
            }
        };
        (s.orphaned_since, s.master) = (None, Some(conn));
        let reply = ServerMsg::Joined {
            session: id,
            nonce: control::hex(&server_nonce),
            udp_port: self.cfg.udp_port,
            rate_hz: self.cfg.rate_hz,
            dim: s.dim,
        };
        let key = control::session_key(secret, id, client_nonce, &server_nonce);
        self.conns.get_mut(&conn).expect("the requesting connection").role = Some(ConnRole::Master(id));
        self.effects.push_back(Effect::Rekey { session: id, key, peer });
        self.reply(conn, reply);
        self.event(id, At::Next, events::REATTACHED, String::new());
        Ok(())
    }

    fn observe(&mut self, conn: ConnId, auth: Auth, session: SessionId, udp_port: u16) -> Result<(), ServerMsg> {
        let (secret, client_nonce) = self.authenticate(&auth)?;
        let addr = SocketAddr::new(self.conns[&conn].peer_ip, udp_port);
        if udp_port == 0 {
            return Err(refuse("udp_port must be the port the observer receives on", Some("udp_port")));
        }
        let (observer, server_nonce) = (self.random_id(), self.nonce());
        let max = self.cfg.max_observers;
        let s = self
            .sessions
            .get_mut(&session)
            .filter(|s| !s.ending && !s.failed && !s.admitting)
            .ok_or_else(|| refuse("no such session", Some("session")))?;
        if s.observers.len() >= max {
            return Err(refuse(format!("the session already has {max} observers"), Some("session")));
        }
        s.observers.push((observer, conn));
        let reply = ServerMsg::Observing {
            session,
            observer,
            nonce: control::hex(&server_nonce),
            rate_hz: self.cfg.rate_hz,
            dim: s.dim,
        };
        let key = control::session_key(&secret, observer, &client_nonce, &server_nonce);
        self.conns.get_mut(&conn).expect("the requesting connection").role =
            Some(ConnRole::Observer { session, observer });
        self.effects.push_back(Effect::AddObserver { session, observer, key, addr });
        self.reply(conn, reply);
        self.event(session, At::Next, events::OBSERVER, format!("{} observes from {addr}", auth.credential_id));
        Ok(())
    }

    fn task_action(&mut self, conn: ConnId, session: SessionId, run: bool) -> Result<(), ServerMsg> {
        let s = self.sessions.get(&session).filter(|s| !s.ending);
        match s.map(|s| &s.kind) {
            None => return Err(refuse("the session has ended", None)),
            Some(Kind::Teleop(_)) => {
                return Err(refuse("this session is not a task session: start and stop are for slave-side tasks", None))
            }
            Some(Kind::Task { finished: true }) => {
                return Err(refuse("the task has finished its run; leave and open a new one", None))
            }
            Some(Kind::Task { finished: false }) => {}
        }
        let slot = s.expect("matched above").slot;
        self.servo(Origin::Conn(conn), session, slot, ServoCommand::Task(run), Waiting::Task { run });
        Ok(())
    }

    fn reconfigure(&mut self, origin: Origin, session: SessionId, set: &[String]) -> Result<(), ServerMsg> {
        if set.is_empty() {
            return Err(refuse("nothing to change: give KEY=VALUE settings, e.g. law.assist=false", Some("set")));
        }
        for kv in set {
            let key = kv.split_once('=').map_or(kv.as_str(), |(k, _)| k).trim();
            if !key.starts_with("law.") || key == "law.kind" {
                return Err(refuse(
                    format!(
                        "{key}: only law settings (assist, gains, target impedance) change live; \
                         start a new session to change this one"
                    ),
                    Some(key),
                ));
            }
        }
        let s = self
            .sessions
            .get_mut(&session)
            .filter(|s| !s.ending && !s.admitting)
            .ok_or_else(|| refuse("the session has ended", None))?;
        let Kind::Teleop(current) = &mut s.kind else {
            return Err(refuse("a task session takes start and stop; reconfiguration is for teleoperation laws", None));
        };
        let updated = current.with_sets(set).map_err(|e| refuse(e.to_string(), Some("set")))?;
        let law = updated.law;
        // Queued, it will apply: the next reconfiguration starts from it even if the
        // acknowledgement comes late.
        let before = std::mem::replace(current, Box::new(updated));
        let slot = s.slot;
        let what = Waiting::Reconfigure { set: set.join(" "), before };
        self.servo(origin, session, slot, ServoCommand::Retune(law), what);
        Ok(())
    }

    fn servo(&mut self, origin: Origin, session: SessionId, slot: usize, command: ServoCommand, what: Waiting) {
        self.tickets += 1;
        let ticket = self.tickets;
        self.pending.insert(ticket, Pending { origin, session, what });
        self.effects.push_back(Effect::Servo { ticket, session, slot, command });
    }

    fn leave(&mut self, conn: ConnId, role: Option<ConnRole>) {
        if let Some(c) = self.conns.get_mut(&conn) {
            (c.closing, c.left) = (true, true);
        }
        match role {
            // Closed once `ended` is out (see `ended`).
            Some(ConnRole::Master(id)) if self.sessions.get(&id).is_some_and(|s| s.master == Some(conn)) => {
                if self.sessions.get(&id).is_some_and(|s| s.ending) {
                    return;
                }
                self.end(id)
            }
            Some(ConnRole::Observer { session, observer }) => {
                self.drop_observer(session, observer);
                self.effects.push_back(Effect::Close { conn });
            }
            _ => self.effects.push_back(Effect::Close { conn }),
        }
    }

    // ---- admission ----------------------------------------------------------------------

    /// What an admission of session `id` starts from, before its slot, hosted core and claims.
    fn admission(
        &mut self,
        conn: Option<ConnId>,
        id: SessionId,
        credential_id: &str,
        secret: &[u8],
        client_nonce: &[u8; NONCE_LEN],
        scenario: Named,
    ) -> Draft {
        let server_nonce = self.nonce();
        Draft {
            conn,
            id,
            credential_id: credential_id.to_string(),
            key: control::session_key(secret, id, client_nonce, &server_nonce),
            server_nonce,
            scenario,
        }
    }

    /// A teleoperation session for `sc`: its local driver and device claimed (`remote`: only
    /// those the server offers), its core built.
    #[allow(clippy::too_many_arguments)]
    fn admit_teleop(
        &mut self,
        conn: Option<ConnId>,
        id: SessionId,
        credential_id: &str,
        secret: &[u8],
        client_nonce: &[u8; NONCE_LEN],
        sc: Scenario,
        remote: bool,
    ) -> Result<(), ServerMsg> {
        let core = RemoteSession::new(&sc, self.cfg.watchdog).map_err(|e| refuse(e.to_string(), Some("scenario")))?;
        let claims = self.claims_for(&sc, remote)?;
        let a = self.admission(conn, id, credential_id, secret, client_nonce, Named::Teleop(sc));
        self.admit(a, Hosted::Teleop(Box::new(core)), 2, None, claims)
    }

    /// Takes a slot and the claims and hands the session to the shell to start.
    fn admit(
        &mut self,
        d: Draft,
        hosted: Hosted,
        dim: u8,
        peer: Option<SocketAddr>,
        claims: Vec<Claim>,
    ) -> Result<(), ServerMsg> {
        let slot = self.free.pop().ok_or_else(|| refuse("the server is full", None))?;
        for c in &claims {
            self.claims.insert(c.clone(), d.id);
        }
        let kind = match &d.scenario {
            Named::Teleop(sc) => Kind::Teleop(Box::new(sc.clone())),
            Named::Task(_) => Kind::Task { finished: false },
        };
        self.sessions.insert(
            d.id,
            Session {
                slot,
                credential_id: d.credential_id.clone(),
                kind,
                dim,
                server_nonce: d.server_nonce,
                master: d.conn,
                orphaned_since: None,
                admitting: true,
                ending: false,
                failed: false,
                observers: Vec::new(),
                claims: claims.clone(),
            },
        );
        self.effects.push_back(Effect::Admit(Box::new(Admission {
            session: d.id,
            slot,
            key: d.key,
            credential_id: d.credential_id,
            scenario: d.scenario,
            hosted,
            dim,
            peer,
            claims,
            conn: d.conn,
        })));
        Ok(())
    }

    /// The local drivers and devices `sc` names, claimed for nobody yet but checked: offered
    /// (to a `remote` master, an arm only if the server offers it by name) and free. A ROS 2
    /// arm or device is claimed under its gateway's local name.
    fn claims_for(&self, sc: &Scenario, remote: bool) -> Result<Vec<Claim>, ServerMsg> {
        let gw = |ns: &String| names::gateway_name(ns);
        let wanted: Vec<(Claim, &'static str)> = [
            sc.slave.driver.as_ref().map(|n| (Claim { role: Role::Driver, name: n.clone() }, "slave.driver")),
            sc.master.device.as_ref().map(|n| (Claim { role: Role::Device, name: n.clone() }, "master.device")),
            sc.slave.ros2.as_ref().map(|n| (Claim { role: Role::Driver, name: gw(n) }, "slave.ros2")),
            sc.master.ros2.as_ref().map(|n| (Claim { role: Role::Device, name: gw(n) }, "master.ros2")),
        ]
        .into_iter()
        .flatten()
        .collect();
        let offers = &self.cfg.offers;
        if let Some((_, field)) = wanted.first() {
            if !offers.local_path {
                return Err(refuse("this server has no local path: start it with --shm", Some(field)));
            }
        }
        if let Some((_, field)) = wanted.iter().find(|(_, f)| f.ends_with(".ros2")) {
            if !offers.ros2 {
                return Err(refuse("this server has no ROS 2 bridge: start it with --ros2-domain", Some(field)));
            }
        }
        for (c, field) in &wanted {
            let offered = match *field {
                "slave.driver" => offers.drivers.contains(&c.name),
                "slave.ros2" => offers.ros2_arms.iter().any(|ns| gw(ns) == c.name),
                _ => true,
            };
            if remote && c.role == Role::Driver && !offered {
                let (what, name) = match *field {
                    "slave.ros2" => ("ROS 2 arm", sc.slave.ros2.clone().unwrap_or_default()),
                    _ => ("arm driver", c.name.clone()),
                };
                return Err(refuse(format!("this server offers no {what} {name:?} to remote masters"), Some(field)));
            }
            if let Some(other) = self.claims.get(c) {
                return Err(refuse(format!("{:?} is in use by session {other:016x}", c.name), Some(field)));
            }
        }
        Ok(wanted.into_iter().map(|(c, _)| c).collect())
    }

    // ---- helpers ------------------------------------------------------------------------

    fn end(&mut self, id: SessionId) {
        let Some(s) = self.sessions.get_mut(&id).filter(|s| !s.ending && !s.admitting) else { return };
        s.ending = true;
        let slot = s.slot;
        self.effects.push_back(Effect::End { session: id, slot });
    }

    /// Frees a session's slot and claims.
    fn release(&mut self, s: &Session) {
        self.free.push(s.slot);
        for c in &s.claims {
            self.claims.remove(c);
        }
    }

    fn drop_observer(&mut self, session: SessionId, observer: u64) {
        if let Some(s) = self.sessions.get_mut(&session) {
            let before = s.observers.len();
            s.observers.retain(|(o, _)| *o != observer);
            if s.observers.len() != before {
                self.effects.push_back(Effect::RemoveObserver { session, observer });
            }
        }
    }

    fn reply(&mut self, conn: ConnId, msg: ServerMsg) {
        self.effects.push_back(Effect::Send { conn, msg });
    }

    fn close(&mut self, conn: ConnId) {
        if let Some(c) = self.conns.get_mut(&conn) {
            c.closing = true;
        }
        self.effects.push_back(Effect::Close { conn });
    }

    fn random_id(&mut self) -> u64 {
        let mut b = [0u8; 8];
        self.entropy.fill(&mut b);
        u64::from_le_bytes(b)
    }

    fn nonce(&mut self) -> [u8; NONCE_LEN] {
        let mut n = [0u8; NONCE_LEN];
        self.entropy.fill(&mut n);
        n
    }
}

/// An admission before its slot is taken.
struct Draft {
    conn: Option<ConnId>,
    id: SessionId,
    credential_id: String,
    key: [u8; KEY_LEN],
    server_nonce: [u8; NONCE_LEN],
    scenario: Named,
}
