//! The control plane's state and the inputs from the shell: connections opening, bytes
//! arriving, connections closing, what came of admissions and servo commands, events the stream
//! side saw, the time passing; and what the shell may look at.

use super::effect::*;
use super::framing::{Framed, LineBuffer};
use super::throttle::Throttle;
use crate::credential::Role;
use crate::events;
use crate::names::Claim;
use crate::sim::scenario::Scenario;
use std::collections::{HashMap, VecDeque};
use std::net::IpAddr;
use teleop_protocol::control::{self, ControlError, ServerMsg, NONCE_LEN};
use teleop_protocol::handshake::{Verifier, PROOF_LEN};

/// What a control connection is for, once its first message was accepted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum ConnRole {
    Master(SessionId),
    Observer { session: SessionId, observer: u64 },
}

/// Where a connection's credential handshake stands: a connection proves one credential once.
pub(super) enum Handshake {
    /// No `hello` yet.
    Fresh,
    /// `challenge` sent: the next `join` or `observe` answers it.
    Challenged { id: String, client_nonce: [u8; NONCE_LEN], server_nonce: [u8; NONCE_LEN], verifier: Box<Verifier> },
    /// A proof was checked (accepted or not): there is no second one on this connection.
    Spent,
}

/// What came of the handshakes so far (the metrics' `teleop_auth_total`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AuthCounters {
    /// Challenges sent.
    pub challenged: u64,
    /// Proofs accepted.
    pub accepted: u64,
    /// Proofs refused: a wrong secret or an unknown id (the client is told the same for both).
    pub failed: u64,
    /// Hellos refused while their address or id was locked out after failed proofs.
    pub throttled: u64,
    /// Joins and observes without a challenge to answer (a replayed line, or a client that
    /// skipped `hello`).
    pub unchallenged: u64,
    /// Requests of proven credentials their role does not allow: an observer's join, an
    /// operator's observe or reconfigure of another's session, an observer's reconfigure.
    pub forbidden: u64,
    /// Connections refused at once: the server's or the address's cap was reached.
    pub over_cap: u64,
    /// Connections closed for not joining within the handshake timeout.
    pub timed_out: u64,
}

pub(super) struct Conn {
    pub(super) peer_ip: IpAddr,
    /// When it opened (ns: the latest time the plane had been given).
    pub(super) opened_ns: u64,
    pub(super) handshake: Handshake,
    /// The credential its last accepted proof proved, and that credential's role: what its
    /// requests are allowed by once it has joined or observed.
    pub(super) credential: Option<(String, Role)>,
    pub(super) lines: LineBuffer,
    pub(super) role: Option<ConnRole>,
    /// Closed by us, or asked to leave: nothing it sends is read any more.
    pub(super) closing: bool,
    /// It asked to leave: its session ends with it (a lost connection's waits to be resumed).
    pub(super) left: bool,
    /// Lines received but not yet handled: a connection's requests are handled one after
    /// another, each once the one before it has its answer (a join its admission, a task
    /// action or a reconfiguration its acknowledgement), so replies come in request order and
    /// a request always sees what the one before it did.
    pub(super) backlog: VecDeque<Framed>,
    /// A request of this connection waits for the shell's answer.
    pub(super) waiting: bool,
}

/// Lines a connection may have waiting behind an unanswered request; beyond, it is closed.
pub(super) const MAX_BACKLOG: usize = 64;

pub(super) enum Kind {
    /// The scenario as currently configured (reconfiguration edits it).
    Teleop(Box<Scenario>),
    Task {
        finished: bool,
    },
    /// A 3-D teleoperation session (its scenario a `teleop-3d` one, its master remote): not
    /// reconfigured live yet.
    Teleop3 {
        name: String,
        law: &'static str,
    },
}

pub(super) struct Session {
    pub(super) slot: usize,
    pub(super) credential_id: String,
    /// The server started it (`serve --local`): no credential owns it.
    pub(super) local: bool,
    pub(super) kind: Kind,
    pub(super) dim: u8,
    /// The server's signature of the join's handshake (for the `joined` reply once admitted).
    pub(super) signature: [u8; PROOF_LEN],
    /// The master's connection (None while orphaned, or for a session of the server's own).
    pub(super) master: Option<ConnId>,
    /// When its master's connection was lost (ns), while it waits to be resumed.
    pub(super) orphaned_since: Option<u64>,
    /// The shell is admitting it: not yet joinable, observable or resumable.
    pub(super) admitting: bool,
    /// Its end has begun: no resume, no observer, no second end.
    pub(super) ending: bool,
    /// The servo thread stopped it (its law diverged or its arm went singular).
    pub(super) failed: bool,
    pub(super) observers: Vec<(u64, ConnId)>,
    pub(super) claims: Vec<Claim>,
    /// Its estimated work per servo tick (ns; [`super::budget`]).
    pub(super) cost_ns: f64,
    /// The servo thread it runs on.
    pub(super) thread: usize,
}

impl Session {
    /// Whether credential `id` started it (the server's own sessions are nobody's).
    pub(super) fn owned_by(&self, id: &str) -> bool {
        !self.local && self.credential_id == id
    }

    /// The delay compensation whose master half the session's remote master runs, if any (a
    /// local device's session has none: see [`crate::remote::RemoteSession::new`]).
    pub(super) fn link_setting(&self) -> Option<control::LinkSetting> {
        use crate::link::Compensation;
        let Kind::Teleop(sc) = &self.kind else { return None };
        let link = sc.link.as_ref().filter(|_| !sc.has_local_master())?;
        let method = match link.compensation {
            Compensation::None => return None,
            Compensation::Tdpa => control::LinkMethod::Tdpa,
            Compensation::Wave => control::LinkMethod::Wave,
            Compensation::Model => control::LinkMethod::Model,
        };
        Some(control::LinkSetting { method, wave_impedance: link.wave_impedance, drift_rate: link.drift_rate })
    }

    /// The connections its events go to.
    pub(super) fn audience(&self) -> Vec<ConnId> {
        self.master.into_iter().chain(self.observers.iter().map(|(_, c)| *c)).collect()
    }
}

/// Who asked for a servo command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Origin {
    Conn(ConnId),
    Request(u64),
}

pub(super) enum Waiting {
    /// With the scenario before the change, restored if the command could not be queued.
    Reconfigure {
        set: String,
        before: Box<Scenario>,
    },
    Task {
        run: bool,
    },
}

pub(super) struct Pending {
    pub(super) origin: Origin,
    pub(super) session: SessionId,
    pub(super) what: Waiting,
}

pub(super) fn refuse(reason: impl Into<String>, field: Option<&str>) -> ServerMsg {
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
    pub(super) cfg: ControlConfig,
    pub(super) entropy: Box<dyn Entropy>,
    pub(super) conns: HashMap<ConnId, Conn>,
    pub(super) sessions: HashMap<SessionId, Session>,
    pub(super) free: Vec<usize>,
    pub(super) claims: HashMap<Claim, SessionId>,
    pub(super) pending: HashMap<u64, Pending>,
    pub(super) tickets: u64,
    pub(super) effects: VecDeque<Effect>,
    /// The latest time given (ns).
    pub(super) now_ns: u64,
    /// The server is stopping: a session admitted now ends at once.
    pub(super) stopping: bool,
    pub(super) throttle_addr: Throttle<IpAddr>,
    pub(super) throttle_id: Throttle<String>,
    /// The server's own secret the decoy verifiers of unknown ids are derived from.
    pub(super) decoy_secret: [u8; 32],
    pub(super) auth: AuthCounters,
}

impl ControlPlane {
    pub fn new(cfg: ControlConfig, mut entropy: Box<dyn Entropy>) -> Self {
        let free = (0..cfg.slots).rev().collect();
        let mut decoy_secret = [0u8; 32];
        entropy.fill(&mut decoy_secret);
        Self {
            throttle_addr: Throttle::new(cfg.throttle.0),
            throttle_id: Throttle::new(cfg.throttle.1),
            decoy_secret,
            auth: AuthCounters::default(),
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
            stopping: false,
        }
    }

    pub fn config(&self) -> &ControlConfig {
        &self.cfg
    }

    /// What came of the credential handshakes so far.
    pub fn auth_counters(&self) -> AuthCounters {
        self.auth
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

    /// A connection the shell closed at accept, before the plane heard of it: the shell holds
    /// only so many sockets beyond the plane's cap (counted as refused over the cap).
    pub fn refused_at_accept(&mut self) {
        self.auth.over_cap += 1;
    }

    /// A control connection from `peer_ip` was accepted. Beyond the server's or the
    /// address's cap ([`ConnLimits`]) it is told so and closed at once.
    pub fn open(&mut self, conn: ConnId, peer_ip: IpAddr) {
        // An IPv4 client on a dual-stack socket appears as ::ffff:a.b.c.d; the streaming socket
        // may be IPv4-only.
        let peer_ip = peer_ip.to_canonical();
        let limits = self.cfg.limits;
        let key = super::throttle::addr_key(peer_ip);
        let from_here = self.conns.values().filter(|c| super::throttle::addr_key(c.peer_ip) == key).count();
        let why = if self.conns.len() >= limits.total {
            Some(format!("the server has {} control connections, its most; try again later", limits.total))
        } else if from_here >= limits.per_address {
            Some(format!("{} control connections from this address already, the most it may have", limits.per_address))
        } else {
            None
        };
        if let Some(why) = why {
            self.auth.over_cap += 1;
            self.reply(conn, refuse(why, None));
            self.effects.push_back(Effect::Close { conn });
            return;
        }
        let c = Conn {
            peer_ip,
            opened_ns: self.now_ns,
            handshake: Handshake::Fresh,
            credential: None,
            lines: LineBuffer::default(),
            role: None,
            closing: false,
            left: false,
            backlog: VecDeque::new(),
            waiting: false,
        };
        self.conns.insert(conn, c);
    }

    /// Bytes from a control connection, at `now_ns`.
    pub fn receive(&mut self, conn: ConnId, bytes: &[u8], now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        let Some(c) = self.conns.get_mut(&conn).filter(|c| !c.closing) else { return };
        let backlog = &mut c.backlog;
        c.lines.push(bytes, |f| backlog.push_back(f));
        self.pump(conn);
        // What could not be handled waits behind an unanswered request: a bounded few.
        let Some(c) = self.conns.get_mut(&conn).filter(|c| c.backlog.len() > MAX_BACKLOG) else { return };
        c.backlog.clear();
        let why = format!("more than {MAX_BACKLOG} requests wait for an answer; closing the connection");
        self.reply(conn, refuse(why, None));
        self.close(conn);
    }

    /// Handles a connection's waiting lines, in order, until one waits for the shell.
    pub(super) fn pump(&mut self, conn: ConnId) {
        loop {
            let Some(c) = self.conns.get_mut(&conn).filter(|c| !c.closing && !c.waiting) else { return };
            let Some(f) = c.backlog.pop_front() else { return };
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

    /// The connection's request has its answer: on to its next line.
    fn answered(&mut self, conn: ConnId) {
        if let Some(c) = self.conns.get_mut(&conn) {
            c.waiting = false;
        }
        self.pump(conn);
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
        let master = s.master;
        match result {
            Ok(()) => {
                s.admitting = false;
                let reply = ServerMsg::Joined {
                    session: id,
                    signature: control::hex(&s.signature),
                    udp_port: self.cfg.udp_port,
                    rate_hz: self.cfg.rate_hz,
                    dim: s.dim,
                    link: s.link_setting(),
                };
                if let Some(conn) = master {
                    match self.conns.get_mut(&conn) {
                        Some(c) => {
                            c.role = Some(ConnRole::Master(id));
                            self.reply(conn, reply);
                        }
                        // The master went while it was admitted: the session waits to be resumed.
                        None => (s.master, s.orphaned_since) = (None, Some(self.now_ns)),
                    }
                }
                if self.stopping {
                    self.end(id);
                }
            }
            Err(why) => {
                let s = self.sessions.remove(&id).expect("looked up above");
                self.release(&s);
                if let Some(conn) = master {
                    self.refused(conn, "join", s.credential_id.clone(), refuse(why, None));
                    self.rechallenge(conn);
                }
            }
        }
        if let Some(conn) = master {
            self.answered(conn);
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
                // Not queued: undone, unless a later change of the session (which started from
                // this one, and carries it) is queued.
                let later = self.pending.iter().any(|(&t, q)| {
                    t > ticket && q.session == p.session && matches!(q.what, Waiting::Reconfigure { .. })
                });
                if let (false, Some(Session { kind: Kind::Teleop(sc), .. })) =
                    (later, self.sessions.get_mut(&p.session))
                {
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
        if let Origin::Conn(conn) = p.origin {
            self.answered(conn);
        }
    }

    /// An event the stream side saw in a session's ticks and recorded itself
    /// (`events::changes`, `events::task_changes`): told to its master and observers.
    pub fn stream_event(&mut self, id: SessionId, at: u64, what: &'static str, detail: String) {
        if let Some(Session { kind: Kind::Task { finished }, .. }) = self.sessions.get_mut(&id) {
            *finished |= what == events::FINISHED;
        }
        self.tell(id, At::Tick(at), what, detail, false);
    }

    /// An event of the control plane's own: told to the session's master and observers, and
    /// recorded.
    pub(super) fn event(&mut self, id: SessionId, at: At, what: &'static str, detail: String) {
        self.tell(id, at, what, detail, true);
    }

    pub(super) fn tell(&mut self, id: SessionId, at: At, what: &'static str, detail: String, record: bool) {
        let Some(s) = self.sessions.get(&id) else { return };
        let conns = s.audience();
        self.effects.push_back(Effect::Event { session: id, at, what, detail, conns, record });
    }

    /// The servo thread stopped a session (its law diverged, its arm went singular): told, and
    /// ended at the next [`poll`](Self::poll).
    pub fn failed(&mut self, id: SessionId) {
        let Some(s) = self.sessions.get_mut(&id).filter(|s| !s.failed) else { return };
        s.failed = true;
        self.event(id, At::Next, events::FAILED, "the law diverged or the arm went singular; the session ends".into());
    }

    /// The servo thread stopped session `id` for taking more than its limit a tick: at least
    /// `took_ns` each tick for a stretch of ticks (the least of them, so that a preemption is
    /// not counted).
    pub fn over_budget(&mut self, id: SessionId, took_ns: u64) {
        let budget = self.cfg.budget;
        let Some(s) = self.sessions.get_mut(&id).filter(|s| !s.failed) else { return };
        s.failed = true;
        let us = |ns: f64| ns / 1e3;
        let limit = budget.map_or(0.0, |b| b.running_limit(s.cost_ns));
        let detail = format!(
            "over its compute budget: its ticks took at least {:.0} µs of the servo thread each, past its limit of {:.0} µs (about {:.0} µs were estimated at admission); the session ends",
            us(took_ns as f64),
            us(limit),
            us(s.cost_ns)
        );
        self.event(id, At::Next, events::FAILED, detail);
    }

    /// Ends the sessions whose connection was lost longer than the grace period before
    /// `now_ns`, and those the servo thread stopped.
    pub fn poll(&mut self, now_ns: u64) {
        self.now_ns = self.now_ns.max(now_ns);
        // Connections that never joined: a slow or idle client holds no place for long.
        let limit = self.cfg.limits.handshake_ns;
        let idle: Vec<ConnId> = self
            .conns
            .iter()
            .filter(|(_, c)| c.role.is_none() && !c.closing && !c.waiting && now_ns.saturating_sub(c.opened_ns) > limit)
            .map(|(&id, _)| id)
            .collect();
        for conn in idle {
            self.auth.timed_out += 1;
            let why = format!("no join or observe within {} s of connecting; closing", limit / 1_000_000_000);
            self.reply(conn, refuse(why, None));
            self.close(conn);
        }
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

    /// Ends every session (the server is stopping), and any admitted from now on.
    pub fn end_all(&mut self) {
        self.stopping = true;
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
        // No client derives its key: a random one (the session's stream has no remote end).
        let mut client_key = [0u8; PROOF_LEN];
        self.entropy.fill(&mut client_key);
        let proven = super::requests::Proven {
            id: "local".into(),
            role: Role::Operator,
            client_key,
            client_nonce: self.nonce(),
            server_nonce: self.nonce(),
            signature: [0; PROOF_LEN],
        };
        let id = self.random_id();
        self.admit_teleop(None, id, &proven, sc, false).map_err(|r| refusal_text(&r))?;
        Ok(id)
    }

    /// A reconfiguration from outside the control connections (the ROS 2 services): the same
    /// rules and path as a connection's `reconfigure`; the outcome comes as an
    /// [`Effect::Answer`] for `request`.
    pub fn reconfigure_request(&mut self, request: u64, session: SessionId, set: &[String]) {
        if let Err(r) = self.reconfigure(Origin::Request(request), session, set, None) {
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
                thread: s.thread,
            })
            .collect()
    }

    pub fn session(&self, id: SessionId) -> Option<SessionView> {
        self.sessions().into_iter().find(|s| s.id == id)
    }

    // ---- helpers ------------------------------------------------------------------------

    pub(super) fn end(&mut self, id: SessionId) {
        let Some(s) = self.sessions.get_mut(&id).filter(|s| !s.ending && !s.admitting) else { return };
        s.ending = true;
        let slot = s.slot;
        self.effects.push_back(Effect::End { session: id, slot });
    }

    /// Frees a session's slot and claims.
    pub(super) fn release(&mut self, s: &Session) {
        self.free.push(s.slot);
        for c in &s.claims {
            self.claims.remove(c);
        }
    }

    pub(super) fn drop_observer(&mut self, session: SessionId, observer: u64) {
        if let Some(s) = self.sessions.get_mut(&session) {
            let before = s.observers.len();
            s.observers.retain(|(o, _)| *o != observer);
            if s.observers.len() != before {
                self.effects.push_back(Effect::RemoveObserver { session, observer });
            }
        }
    }

    /// Refuses a join or an observe, and says so for the server's log (and whoever counts
    /// refusals): the credential id it named, never its proof.
    pub(super) fn refused(&mut self, conn: ConnId, request: &'static str, credential_id: String, msg: ServerMsg) {
        let reason = refusal_text(&msg);
        self.reply(conn, msg);
        self.effects.push_back(Effect::Refused { conn, request, credential_id, reason });
    }

    pub(super) fn reply(&mut self, conn: ConnId, msg: ServerMsg) {
        self.effects.push_back(Effect::Send { conn, msg });
    }

    pub(super) fn close(&mut self, conn: ConnId) {
        if let Some(c) = self.conns.get_mut(&conn) {
            c.closing = true;
        }
        self.effects.push_back(Effect::Close { conn });
    }

    pub(super) fn random_id(&mut self) -> u64 {
        let mut b = [0u8; 8];
        self.entropy.fill(&mut b);
        u64::from_le_bytes(b)
    }

    pub(super) fn nonce(&mut self) -> [u8; NONCE_LEN] {
        let mut n = [0u8; NONCE_LEN];
        self.entropy.fill(&mut n);
        n
    }
}
