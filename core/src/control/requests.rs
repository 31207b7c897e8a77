//! The requests a control connection makes — join (a teleoperation session, a task, a
//! resume), observe, start and stop a task, reconfigure, leave — and the admission they lead
//! to: the rules, each refusal with the field it names.

use super::effect::*;
use super::plane::*;
use super::throttle::addr_key;
use crate::catalog::{self, Named};
use crate::credential::{self, MAX_ID};
use crate::events;
use crate::names::{self, Claim, Role};
use crate::remote::RemoteSession;
use crate::sim::scenario::Scenario;
use crate::task::TaskScenario;
use std::net::SocketAddr;
use teleop_protocol::auth::KEY_LEN;
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg, TaskAction, NONCE_LEN};
use teleop_protocol::handshake::{self, Verifier, PROOF_LEN};

/// The one refusal of a proof, whether the id is unknown or the secret wrong: it does not
/// tell which ids exist.
pub const NOT_VALID: &str = "the credential or its proof is not valid";

/// A credential that proved itself on a connection: what its session's key and the server's
/// signature are derived from.
pub(super) struct Proven {
    pub(super) id: String,
    /// Its role, looked up only once the proof succeeded.
    pub(super) role: credential::Role,
    pub(super) client_key: [u8; PROOF_LEN],
    pub(super) client_nonce: [u8; NONCE_LEN],
    pub(super) server_nonce: [u8; NONCE_LEN],
    pub(super) signature: [u8; PROOF_LEN],
}

impl Proven {
    /// The streaming key of `key_id` (a session, or an observer).
    pub(super) fn key(&self, key_id: u64) -> [u8; KEY_LEN] {
        handshake::session_key(&self.client_key, key_id, &self.client_nonce, &self.server_nonce)
    }
}

impl ControlPlane {
    pub(super) fn line(&mut self, conn: ConnId, line: &str) {
        let role = self.conns.get(&conn).and_then(|c| c.role);
        let msg = match control::parse_client(line.trim_end()) {
            Ok(m) => m,
            Err(e) => return self.reply(conn, refuse(e.to_string(), None)),
        };
        let taken = || refuse("this connection already has a session", None);
        // A refused hello, or a proof that failed (or answered no challenge), closes the
        // connection: a guess costs a connection. A request refused for what it asked (a
        // scenario, a full server) leaves it open for another hello and a new challenge.
        match msg {
            ClientMsg::Hello { version, credential_id, nonce } => {
                if role.is_some() {
                    return self.reply(conn, taken());
                }
                if let Err(r) = self.hello(conn, version, &credential_id, &nonce) {
                    self.refused(conn, "hello", credential_id, r);
                    self.close(conn);
                }
            }
            ClientMsg::Join { proof, scenario, resume, watch_port, .. } => {
                if role.is_some() {
                    return self.reply(conn, taken());
                }
                match self.prove(conn, &proof) {
                    Err((id, r)) => {
                        self.refused(conn, "join", id, r);
                        self.close(conn);
                    }
                    Ok(p) if !p.role.may_join() => {
                        self.auth.forbidden += 1;
                        let why = format!(
                            "credential {:?} ({}) may not join or resume a session, only observe",
                            p.id, p.role
                        );
                        self.refused(conn, "join", p.id, refuse(why, None));
                        self.rechallenge(conn);
                    }
                    Ok(p) => {
                        if let Err(r) = self.join(conn, &p, scenario, resume, watch_port) {
                            self.refused(conn, "join", p.id, r);
                            self.rechallenge(conn);
                        }
                    }
                }
            }
            ClientMsg::Observe { proof, session, udp_port } => {
                if role.is_some() {
                    return self.reply(conn, taken());
                }
                match self.prove(conn, &proof) {
                    Err((id, r)) => {
                        self.refused(conn, "observe", id, r);
                        self.close(conn);
                    }
                    Ok(p) => {
                        if let Err(r) = self.observe(conn, &p, session, udp_port) {
                            self.refused(conn, "observe", p.id, r);
                            self.rechallenge(conn);
                        }
                    }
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
            ClientMsg::Reconfigure { set, session } => {
                // The session named, else the connection's own (its master's, or the one it
                // observes).
                let target = match (session, role) {
                    (_, None) => return self.reply(conn, refuse("join first", None)),
                    (Some(s), _) => s,
                    (None, Some(ConnRole::Master(s) | ConnRole::Observer { session: s, .. })) => s,
                };
                let by = match self.may_reconfigure(conn, target) {
                    Ok(by) => by,
                    Err((id, r)) => return self.refused(conn, "reconfigure", id, r),
                };
                if let Err(r) = self.reconfigure(Origin::Conn(conn), target, &set, by.as_deref()) {
                    self.reply(conn, r);
                }
            }
            ClientMsg::Leave {} => self.leave(conn, role),
            ClientMsg::List { proof } => match (role, proof) {
                (None, Some(proof)) => match self.prove(conn, &proof) {
                    Err((id, r)) => {
                        self.refused(conn, "list", id, r);
                        self.close(conn);
                    }
                    Ok(p) => {
                        let sessions = self.visible(&p.id, p.role);
                        let signature = Some(control::hex(&p.signature));
                        self.effects.push_back(Effect::List { conn, sessions, signature });
                        self.rechallenge(conn);
                    }
                },
                (None, None) => self.reply(
                    conn,
                    refuse(
                        "list answers this connection's challenge: send hello, then list with the proof",
                        Some("proof"),
                    ),
                ),
                (Some(_), _) => {
                    let (id, role) =
                        self.conns[&conn].credential.clone().expect("a connection with a role proved a credential");
                    let sessions = self.visible(&id, role);
                    self.effects.push_back(Effect::List { conn, sessions, signature: None });
                }
            },
        }
    }

    /// The sessions credential `id` of `role` may observe, as `list` shows them (the shell adds
    /// their ticks and round trips), by id.
    pub(super) fn visible(&self, id: &str, role: credential::Role) -> Vec<control::SessionInfo> {
        let mut out: Vec<control::SessionInfo> = self
            .sessions
            .iter()
            .filter(|(_, s)| !s.admitting && role.may_observe(s.owned_by(id)))
            .map(|(&session, s)| {
                let (scenario, law) = match &s.kind {
                    Kind::Teleop(sc) => (sc.name.clone(), sc.law.name().to_ascii_lowercase()),
                    Kind::Task { .. } => ("task".to_string(), "task".to_string()),
                    Kind::Teleop3 { name, law } => (name.clone(), law.to_ascii_lowercase()),
                };
                let state = if s.ending || s.failed {
                    "ending"
                } else if s.orphaned_since.is_some() {
                    "orphaned"
                } else {
                    "running"
                };
                control::SessionInfo {
                    session,
                    credential_id: if s.local { String::new() } else { s.credential_id.clone() },
                    scenario,
                    law,
                    state: state.into(),
                    observers: s.observers.len() as u32,
                    ticks: 0,
                    rtt_p50_us: None,
                    e12_m: None,
                }
            })
            .collect();
        out.sort_by_key(|i| i.session);
        out
    }

    /// A connection's `hello`: the challenge for its credential — a decoy's for an id the
    /// server does not know, alike in every way — unless failed proofs from its address or
    /// for its id have locked them out.
    fn hello(&mut self, conn: ConnId, version: u16, id: &str, nonce: &str) -> Result<(), ServerMsg> {
        let c = &self.conns[&conn];
        if !matches!(c.handshake, Handshake::Fresh) {
            return Err(refuse("hello comes once, first on a connection", None));
        }
        if version != teleop_protocol::PROTOCOL_VERSION {
            return Err(refuse(
                format!("protocol version {version}; this server speaks {}", teleop_protocol::PROTOCOL_VERSION),
                Some("version"),
            ));
        }
        let client_nonce = control::parse_nonce("nonce", nonce).map_err(|e| refuse(e.to_string(), Some("nonce")))?;
        if id.is_empty() || id.len() > MAX_ID {
            return Err(refuse(format!("credential_id must have 1 to {MAX_ID} bytes"), Some("credential_id")));
        }
        let (addr, now) = (addr_key(c.peer_ip), self.now_ns);
        let wait = [self.throttle_addr.check(&addr, now), self.throttle_id.check(&id.to_string(), now)]
            .into_iter()
            .filter_map(Result::err)
            .max();
        if let Some(ns) = wait {
            self.auth.throttled += 1;
            return Err(refuse(
                format!(
                    "too many failed proofs from this address or for this credential; try again in {} s",
                    ns.div_ceil(1_000_000_000)
                ),
                None,
            ));
        }
        let verifier = match self.cfg.credentials.iter().find(|known| known.id == id) {
            Some(known) => known.verifier.clone(),
            None => Verifier::decoy(&self.decoy_secret, id),
        };
        let server_nonce = self.nonce();
        let reply = ServerMsg::Challenge {
            nonce: control::hex(&server_nonce),
            salt: control::hex(&verifier.salt),
            kdf: verifier.kdf,
        };
        self.conns.get_mut(&conn).expect("looked up above").handshake =
            Handshake::Challenged { id: id.to_string(), client_nonce, server_nonce, verifier: Box::new(verifier) };
        self.auth.challenged += 1;
        self.reply(conn, reply);
        Ok(())
    }

    /// A proven request was refused for what it asked: the connection may say `hello` again.
    pub(super) fn rechallenge(&mut self, conn: ConnId) {
        if let Some(c) = self.conns.get_mut(&conn).filter(|c| c.role.is_none()) {
            c.handshake = Handshake::Fresh;
        }
    }

    /// Checks the proof a `join` or `observe` carries against the connection's challenge,
    /// which it spends: accepted or not, there is no second proof on the connection. A failed
    /// one counts against its address and its id. `Err`: the id it named, and the refusal.
    fn prove(&mut self, conn: ConnId, proof: &str) -> Result<Proven, (String, ServerMsg)> {
        let c = self.conns.get_mut(&conn).expect("a line's connection");
        let peer = addr_key(c.peer_ip);
        let Handshake::Challenged { id, client_nonce, server_nonce, verifier } =
            std::mem::replace(&mut c.handshake, Handshake::Spent)
        else {
            self.auth.unchallenged += 1;
            let why = "a join or observe answers this connection's challenge: send hello first, and one join or observe per connection";
            return Err((String::new(), refuse(why, Some("proof"))));
        };
        let client_key =
            handshake::parse_hex32(proof).and_then(|p| verifier.check(&id, &client_nonce, &server_nonce, &p));
        let Some(client_key) = client_key else {
            let now = self.now_ns;
            self.throttle_addr.failed(&peer, now);
            self.throttle_id.failed(&id, now);
            self.auth.failed += 1;
            return Err((id, refuse(NOT_VALID, Some("proof"))));
        };
        self.throttle_addr.succeeded(&peer);
        self.throttle_id.succeeded(&id);
        self.auth.accepted += 1;
        let signature = verifier.signature(&id, &client_nonce, &server_nonce);
        // Only now, the proof good: what the id may do is never told to whoever has not proven it.
        let role = self.cfg.credentials.iter().find(|c| c.id == id).map_or_else(Default::default, |c| c.role);
        self.conns.get_mut(&conn).expect("a line's connection").credential = Some((id.clone(), role));
        Ok(Proven { id, role, client_key, client_nonce, server_nonce, signature })
    }

    /// Whether the credential a connection proved may reconfigure `session`: its own, or
    /// anyone's for a trainer; never for an observer. `Ok`: who to name in the `reconfigured`
    /// event (a trainer changing another's session); `Err`: the credential's id and the
    /// refusal.
    fn may_reconfigure(&mut self, conn: ConnId, session: SessionId) -> Result<Option<String>, (String, ServerMsg)> {
        let (id, role) = self.conns[&conn].credential.clone().expect("a connection with a role proved a credential");
        let own = self.sessions.get(&session).is_some_and(|s| s.owned_by(&id));
        if !role.may_reconfigure(own) {
            self.auth.forbidden += 1;
            let why = match role {
                credential::Role::Observer => format!("credential {id:?} (observer) may not reconfigure a session"),
                _ => format!(
                    "credential {id:?} ({role}) may reconfigure only its own sessions; it has none with this id"
                ),
            };
            return Err((id, refuse(why, Some("session"))));
        }
        if !self.sessions.contains_key(&session) {
            return Err((id, refuse("no such session", Some("session"))));
        }
        Ok((!own).then(|| format!("{role} {id}")))
    }

    /// A session of `what` at `rate_hz` runs on this server only at its servo rate.
    fn servo_rate_is(&self, what: &str, rate_hz: f64) -> Result<(), ServerMsg> {
        if (rate_hz - self.cfg.rate_hz).abs() > 1e-9 {
            let why =
                format!("the {what} runs at {rate_hz} Hz; this server's servo loop runs at {} Hz", self.cfg.rate_hz);
            return Err(refuse(why, Some("run.rate_hz")));
        }
        Ok(())
    }

    fn join(
        &mut self,
        conn: ConnId,
        proven: &Proven,
        request: ScenarioRequest,
        resume: Option<SessionId>,
        watch_port: Option<u16>,
    ) -> Result<(), ServerMsg> {
        let peer_ip = self.conns[&conn].peer_ip;
        if let Some(id) = resume {
            return self.resume(conn, id, proven, watch_port);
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
            // A 3-D teleoperation scenario joined without a supervisor's port: the client is its
            // master (with a port, the server simulates the master and the client supervises).
            Named::Task(TaskScenario::Teleop3(sc)) if watch_port.filter(|&p| p != 0).is_none() => {
                self.servo_rate_is("scenario", sc.run.rate_hz)?;
                let core = crate::spatial::RemoteSession3::new(&sc, self.cfg.watchdog)
                    .map_err(|e| refuse(e.to_string(), Some("scenario")))?;
                let a = self.admission(Some(conn), id, proven, Named::Task(TaskScenario::Teleop3(sc)));
                self.admit(a, Box::new(Hosted::Teleop3(Box::new(core))), 3, None, Vec::new())
            }
            Named::Task(task) => {
                let watch = watch_port.filter(|&p| p != 0).map(|p| SocketAddr::new(peer_ip, p)).ok_or_else(|| {
                    refuse(
                        "a task session streams to the supervisor: give watch_port, the UDP port to send to",
                        Some("watch_port"),
                    )
                })?;
                self.servo_rate_is("task", task.rate_hz())?;
                let hosted = Box::new(Hosted::Task(task.hosted()));
                let dim = task.joints();
                let a = self.admission(Some(conn), id, proven, Named::Task(task));
                self.admit(a, hosted, dim, Some(watch), Vec::new())
            }
            Named::Teleop(sc) => {
                self.servo_rate_is("scenario", sc.run.rate_hz)?;
                if sc.has_local_master() {
                    let field = if sc.master.device.is_some() { "master.device" } else { "master.ros2" };
                    return Err(refuse(
                        "a session whose master is a local or ROS 2 device is started by the server (serve --local FILE), not joined",
                        Some(field),
                    ));
                }
                self.admit_teleop(Some(conn), id, proven, sc, true)
            }
        }
    }

    fn resume(
        &mut self,
        conn: ConnId,
        id: SessionId,
        proven: &Proven,
        watch_port: Option<u16>,
    ) -> Result<(), ServerMsg> {
        let peer_ip = self.conns[&conn].peer_ip;
        let s = self
            .sessions
            .get_mut(&id)
            .filter(|s| s.credential_id == proven.id && s.orphaned_since.is_some() && !s.ending && !s.admitting)
            .ok_or_else(|| {
                refuse("no session of this credential is waiting to be resumed under that id", Some("resume"))
            })?;
        // A master's new address comes with its first datagram; a supervisor sends none, so it
        // names its port again.
        let peer = match (&s.kind, watch_port) {
            (Kind::Teleop(_) | Kind::Teleop3 { .. }, _) => None,
            (Kind::Task { .. }, Some(p)) if p != 0 => Some(SocketAddr::new(peer_ip, p)),
            (Kind::Task { .. }, _) => {
                return Err(refuse("resuming a task session needs watch_port", Some("watch_port")))
            }
        };
        (s.orphaned_since, s.master) = (None, Some(conn));
        let reply = ServerMsg::Joined {
            session: id,
            signature: control::hex(&proven.signature),
            udp_port: self.cfg.udp_port,
            rate_hz: self.cfg.rate_hz,
            dim: s.dim,
            link: s.link_setting(),
        };
        let key = proven.key(id);
        self.conns.get_mut(&conn).expect("the requesting connection").role = Some(ConnRole::Master(id));
        self.effects.push_back(Effect::Rekey { session: id, key, peer });
        self.reply(conn, reply);
        self.event(id, At::Next, events::REATTACHED, String::new());
        Ok(())
    }

    fn observe(&mut self, conn: ConnId, proven: &Proven, session: SessionId, udp_port: u16) -> Result<(), ServerMsg> {
        let addr = SocketAddr::new(self.conns[&conn].peer_ip, udp_port);
        if udp_port == 0 {
            return Err(refuse("udp_port must be the port the observer receives on", Some("udp_port")));
        }
        let observer = self.random_id();
        let max = self.cfg.max_observers;
        // An operator is told the same whether the session is another's or none: it learns
        // nothing of the others' sessions.
        let own = self.sessions.get(&session).is_some_and(|s| s.owned_by(&proven.id));
        if !proven.role.may_observe(own) {
            self.auth.forbidden += 1;
            let why = format!(
                "credential {:?} ({}) may observe only its own sessions; it has none with this id",
                proven.id, proven.role
            );
            return Err(refuse(why, Some("session")));
        }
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
            signature: control::hex(&proven.signature),
            rate_hz: self.cfg.rate_hz,
            dim: s.dim,
        };
        let key = proven.key(observer);
        self.conns.get_mut(&conn).expect("the requesting connection").role =
            Some(ConnRole::Observer { session, observer });
        self.effects.push_back(Effect::AddObserver { session, observer, key, addr });
        self.reply(conn, reply);
        self.event(session, At::Next, events::OBSERVER, format!("{} observes from {addr}", proven.id));
        Ok(())
    }

    fn task_action(&mut self, conn: ConnId, session: SessionId, run: bool) -> Result<(), ServerMsg> {
        let s = self.sessions.get(&session).filter(|s| !s.ending);
        match s.map(|s| &s.kind) {
            None => return Err(refuse("the session has ended", None)),
            Some(Kind::Teleop(_) | Kind::Teleop3 { .. }) => {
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

    /// Reconfigures `session`, for its master, a trainer (`by`: named in the event) or the
    /// ROS 2 services: one path, whoever asks.
    pub(super) fn reconfigure(
        &mut self,
        origin: Origin,
        session: SessionId,
        set: &[String],
        by: Option<&str>,
    ) -> Result<(), ServerMsg> {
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
        let current = match &mut s.kind {
            Kind::Teleop(current) => current,
            Kind::Teleop3 { .. } => {
                return Err(refuse(
                    "a 3-D session's law is not reconfigured live yet; start a new session with the settings",
                    None,
                ))
            }
            Kind::Task { .. } => {
                return Err(refuse(
                    "a task session takes start and stop; reconfiguration is for teleoperation laws",
                    None,
                ))
            }
        };
        let updated = current.with_sets(set).map_err(|e| refuse(e.to_string(), Some("set")))?;
        let law = updated.law;
        // Queued, it will apply: the next reconfiguration starts from it even if the
        // acknowledgement comes late.
        let before = std::mem::replace(current, Box::new(updated));
        let slot = s.slot;
        let detail = match by {
            Some(by) => format!("{} (by {by})", set.join(" ")),
            None => set.join(" "),
        };
        let what = Waiting::Reconfigure { set: detail, before };
        self.servo(origin, session, slot, ServoCommand::Retune(law), what);
        Ok(())
    }

    fn servo(&mut self, origin: Origin, session: SessionId, slot: usize, command: ServoCommand, what: Waiting) {
        if let Origin::Conn(conn) = origin {
            if let Some(c) = self.conns.get_mut(&conn) {
                c.waiting = true;
            }
        }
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
    fn admission(&mut self, conn: Option<ConnId>, id: SessionId, proven: &Proven, scenario: Named) -> Draft {
        Draft { conn, id, credential_id: proven.id.clone(), key: proven.key(id), signature: proven.signature, scenario }
    }

    /// A teleoperation session for `sc`: its local driver and device claimed (`remote`: only
    /// those the server offers), its core built.
    pub(super) fn admit_teleop(
        &mut self,
        conn: Option<ConnId>,
        id: SessionId,
        proven: &Proven,
        sc: Scenario,
        remote: bool,
    ) -> Result<(), ServerMsg> {
        let core = RemoteSession::new(&sc, self.cfg.watchdog).map_err(|e| refuse(e.to_string(), Some("scenario")))?;
        let claims = self.claims_for(&sc, remote)?;
        let a = self.admission(conn, id, proven, Named::Teleop(sc));
        self.admit(a, Box::new(Hosted::Teleop(core)), 2, None, claims)
    }

    /// Takes a slot and the claims and hands the session to the shell to start.
    fn admit(
        &mut self,
        d: Draft,
        hosted: Box<Hosted>,
        dim: u8,
        peer: Option<SocketAddr>,
        claims: Vec<Claim>,
    ) -> Result<(), ServerMsg> {
        let (cost_ns, thread) = self.afford(&d)?;
        let slot = self.free.pop().ok_or_else(|| refuse("the server is full", None))?;
        for c in &claims {
            self.claims.insert(c.clone(), d.id);
        }
        let is_task = matches!(d.scenario, Named::Task(_));
        let kind = match (&d.scenario, &*hosted) {
            (Named::Teleop(sc), _) => Kind::Teleop(Box::new(sc.clone())),
            (Named::Task(TaskScenario::Teleop3(sc)), Hosted::Teleop3(_)) => {
                Kind::Teleop3 { name: sc.name.clone(), law: sc.law.name() }
            }
            (Named::Task(_), _) => Kind::Task { finished: false },
        };
        self.sessions.insert(
            d.id,
            Session {
                slot,
                credential_id: d.credential_id.clone(),
                local: d.conn.is_none(),
                kind,
                dim,
                signature: d.signature,
                master: d.conn,
                orphaned_since: None,
                admitting: true,
                ending: false,
                failed: false,
                observers: Vec::new(),
                claims: claims.clone(),
                cost_ns,
                thread,
            },
        );
        if let Some(c) = d.conn.and_then(|c| self.conns.get_mut(&c)) {
            c.waiting = true;
        }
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
            // A planar teleoperation session only: its estimate comes from its own scenario. A
            // task's (and a 3-D session's) is its kind's, measured on one built-in, which
            // another scenario of the kind may pass on a loaded machine (a CI run ended one).
            tick_limit_ns: match (&self.cfg.budget, is_task) {
                (Some(b), false) => b.running_limit(cost_ns) as u64,
                _ => 0,
            },
            thread,
        })));
        Ok(())
    }

    /// The session's estimated work per tick and the servo thread it goes to, if the budget
    /// has room for it beside the sessions admitted (or being admitted) and its credential's
    /// own. Without a budget, the thread running the fewest sessions.
    fn afford(&self, d: &Draft) -> Result<(f64, usize), ServerMsg> {
        let threads = self.cfg.servo_threads.max(1);
        let live = || self.sessions.values().filter(|s| !s.ending);
        let Some(budget) = self.cfg.budget else {
            let mut count = vec![0.0; threads];
            live().for_each(|s| count[s.thread.min(threads - 1)] += 1.0);
            return Ok((0.0, super::budget::least_loaded(&count).0));
        };
        let (cost, field) = match &d.scenario {
            Named::Teleop(sc) => (budget.model.teleop(sc), Some("run.plant_substeps")),
            Named::Task(t) => (budget.model.task(t), None),
        };
        let mut used = vec![0.0; threads];
        let mut mine = 0.0;
        for s in live() {
            used[s.thread.min(threads - 1)] += s.cost_ns;
            if s.credential_id == d.credential_id {
                mine += s.cost_ns;
            }
        }
        budget.place(cost, &used, mine).map(|t| (cost, t)).map_err(|why| refuse(why, field))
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
}

/// An admission before its slot is taken.
struct Draft {
    conn: Option<ConnId>,
    id: SessionId,
    credential_id: String,
    key: [u8; KEY_LEN],
    signature: [u8; PROOF_LEN],
    scenario: Named,
}
