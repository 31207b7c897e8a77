//! The requests a control connection makes — join (a teleoperation session, a task, a
//! resume), observe, start and stop a task, reconfigure, leave — and the admission they lead
//! to: the rules, each refusal with the field it names.

use super::effect::*;
use super::plane::*;
use crate::catalog::{self, Named};
use crate::events;
use crate::names::{self, Claim, Role};
use crate::remote::RemoteSession;
use crate::sim::scenario::Scenario;
use std::net::SocketAddr;
use teleop_protocol::auth::KEY_LEN;
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg, TaskAction, NONCE_LEN};

/// The authentication every join and observe carries.
struct Auth<'a> {
    version: u16,
    credential_id: &'a str,
    nonce: &'a str,
    proof: &'a str,
}

impl ControlPlane {
    pub(super) fn line(&mut self, conn: ConnId, line: &str) {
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
                    self.refused(conn, "join", credential_id, r);
                }
            }
            ClientMsg::Observe { version, credential_id, nonce, proof, session, udp_port } => {
                if role.is_some() {
                    return self.reply(conn, taken());
                }
                let auth = Auth { version, credential_id: &credential_id, nonce: &nonce, proof: &proof };
                if let Err(r) = self.observe(conn, auth, session, udp_port) {
                    self.refused(conn, "observe", credential_id, r);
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
                let hosted = Box::new(Hosted::Task(task.hosted()));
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
            link: s.link_setting(),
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

    pub(super) fn reconfigure(&mut self, origin: Origin, session: SessionId, set: &[String]) -> Result<(), ServerMsg> {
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
    pub(super) fn admit_teleop(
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
