//! The control plane's rules, without a socket: lines in, effects out, the shell played by the
//! test (it admits, acknowledges servo commands and ends sessions as told).

use super::requests::NOT_VALID;
use super::*;
use crate::catalog;
use crate::credential::{self, Stored};
use crate::events;
use crate::names::{Claim, Role};
use crate::remote::WatchdogConfig;
use crate::sim::scenario::LawConfig;
use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg, TaskAction, NONCE_LEN};
use teleop_protocol::handshake::{parse_hex, parse_hex32, ClientProof, Kdf, Verifier};

const SECRET: &[u8] = b"demo-secret";
const LOOPBACK: IpAddr = IpAddr::V4(Ipv4Addr::LOCALHOST);
const SECOND: u64 = 1_000_000_000;

/// A deterministic source of ids and nonces.
struct Counter(u8);

impl Entropy for Counter {
    fn fill(&mut self, buf: &mut [u8]) {
        for b in buf {
            self.0 = self.0.wrapping_add(1);
            *b = self.0;
        }
    }
}

/// Cheap enough for debug builds: the exchange is the same at any cost.
const CHEAP: Kdf = Kdf { m_kib: 64, t: 1, p: 1 };

fn verifier(secret: &[u8], salt: u8) -> Verifier {
    Verifier::derive(secret, [salt; 16], CHEAP).unwrap()
}

fn stored(id: &str, secret: &[u8], salt: u8, role: credential::Role) -> Stored {
    Stored { id: id.into(), verifier: verifier(secret, salt), role }
}

fn config() -> ControlConfig {
    ControlConfig {
        rate_hz: 1000.0,
        udp_port: 7701,
        slots: 2,
        servo_threads: 1,
        watchdog: WatchdogConfig::default_for(1000.0),
        grace_ns: 10 * SECOND,
        credentials: vec![
            stored("demo", SECRET, 1, credential::Role::Operator),
            stored("trainer", b"trainer-secret", 2, credential::Role::Trainer),
            stored("coach", b"coach-secret", 3, credential::Role::Trainer),
            stored("watcher", b"watcher-secret", 4, credential::Role::Observer),
            stored("other", b"other-secret", 5, credential::Role::Operator),
        ],
        throttle: (throttle::ThrottleConfig::ADDRESS, throttle::ThrottleConfig::CREDENTIAL),
        limits: ConnLimits::default(),
        budget: None,
        max_observers: 2,
        offers: Offers::default(),
    }
}

/// What the shell saw: every message per connection, closes, and the other effects.
#[derive(Default)]
struct Shell {
    sent: Vec<(ConnId, ServerMsg)>,
    closed: Vec<ConnId>,
    admitted: Vec<Admission>,
    servo: Vec<(u64, usize, ServoCommand)>,
    rekeyed: Vec<(SessionId, [u8; 32], Option<SocketAddr>)>,
    observers: Vec<(SessionId, u64, [u8; 32], SocketAddr)>,
    removed: Vec<(SessionId, u64)>,
    ended: Vec<SessionId>,
    events: Vec<(SessionId, At, &'static str, String, Vec<ConnId>)>,
    answers: Vec<(u64, Result<u64, String>)>,
    refusals: Vec<(ConnId, &'static str, String, String)>,
    /// Servo acknowledgements to give, in order (default: `At(42)`).
    acks: Vec<Ack>,
    /// Leave servo commands unanswered (the test acknowledges them).
    hold_servo: bool,
    /// Refuse admissions with this reason.
    refuse_admission: Option<String>,
    /// The client's side of each connection's last handshake: its proof and the two nonces.
    clients: HashMap<ConnId, (ClientProof, [u8; NONCE_LEN], [u8; NONCE_LEN])>,
}

impl Shell {
    /// Carries out every effect the plane has, answering as a working shell would.
    fn run(&mut self, p: &mut ControlPlane) {
        while let Some(e) = p.poll_effect() {
            match e {
                Effect::Send { conn, msg } => self.sent.push((conn, msg)),
                Effect::Close { conn } => self.closed.push(conn),
                Effect::Admit(a) => {
                    let (id, why) = (a.session, self.refuse_admission.clone());
                    self.admitted.push(*a);
                    p.admitted(id, why.map_or(Ok(()), Err));
                }
                Effect::Rekey { session, key, peer } => self.rekeyed.push((session, key, peer)),
                Effect::AddObserver { session, observer, key, addr } => {
                    self.observers.push((session, observer, key, addr))
                }
                Effect::RemoveObserver { session, observer } => self.removed.push((session, observer)),
                Effect::Servo { ticket, slot, command, .. } => {
                    self.servo.push((ticket, slot, command));
                    if !self.hold_servo {
                        let ack = if self.acks.is_empty() { Ack::At(42) } else { self.acks.remove(0) };
                        p.acked(ticket, ack);
                    }
                }
                Effect::End { session, .. } => {
                    self.ended.push(session);
                    p.ended(session);
                }
                Effect::Event { session, at, what, detail, conns, record } => {
                    assert!(record, "the plane\'s own events are recorded");
                    self.events.push((session, at, what, detail, conns))
                }
                Effect::Answer { request, result } => self.answers.push((request, result)),
                Effect::List { conn, sessions, signature } => {
                    self.sent.push((conn, ServerMsg::Sessions { sessions, signature }))
                }
                Effect::Refused { conn, request, credential_id, reason } => {
                    self.refusals.push((conn, request, credential_id, reason))
                }
            }
        }
    }

    fn to(&self, conn: ConnId) -> Vec<&ServerMsg> {
        self.sent.iter().filter(|(c, _)| *c == conn).map(|(_, m)| m).collect()
    }

    fn last_to(&self, conn: ConnId) -> &ServerMsg {
        self.to(conn).last().copied().unwrap_or_else(|| panic!("nothing sent to {conn}"))
    }

    fn event_names(&self) -> Vec<&'static str> {
        self.events.iter().map(|e| e.2).collect()
    }

    /// The streaming key the client of `conn` derives for `key_id`.
    fn client_key(&self, conn: ConnId, key_id: u64) -> [u8; 32] {
        let (proof, cn, sn) = &self.clients[&conn];
        proof.session_key(key_id, cn, sn)
    }
}

fn line(msg: &ClientMsg) -> Vec<u8> {
    control::to_line(msg).into_bytes()
}

fn nonce(n: u8) -> [u8; NONCE_LEN] {
    [n; NONCE_LEN]
}

/// A join or an observe as a client makes it: `hello`, then the request with the proof that
/// answers the server's challenge.
#[derive(Clone)]
enum Req {
    Join {
        credential: &'static str,
        secret: &'static [u8],
        scenario: ScenarioRequest,
        resume: Option<u64>,
        watch: Option<u16>,
    },
    List {
        credential: &'static str,
        secret: &'static [u8],
    },
    Observe {
        credential: &'static str,
        secret: &'static [u8],
        session: u64,
        udp_port: u16,
    },
}

fn join_msg(
    credential: &'static str,
    secret: &'static [u8],
    scenario: ScenarioRequest,
    resume: Option<u64>,
    watch: Option<u16>,
) -> Req {
    Req::Join { credential, secret, scenario, resume, watch }
}

fn builtin(name: &str) -> ScenarioRequest {
    ScenarioRequest::Builtin { name: name.into() }
}

/// An observe by the trainer's credential.
fn observe_msg(session: u64, udp_port: u16) -> Req {
    observe_as("trainer", b"trainer-secret", session, udp_port)
}

fn observe_as(credential: &'static str, secret: &'static [u8], session: u64, udp_port: u16) -> Req {
    Req::Observe { credential, secret, session, udp_port }
}

fn hello(credential: &str, client_nonce: u8) -> ClientMsg {
    ClientMsg::Hello {
        version: teleop_protocol::PROTOCOL_VERSION,
        credential_id: credential.into(),
        nonce: control::hex(&nonce(client_nonce)),
    }
}

/// Says `hello` on `conn` and answers the challenge: the request's line, or None when the
/// hello was refused.
fn handshake(p: &mut ControlPlane, shell: &mut Shell, conn: ConnId, req: &Req, now: u64) -> Option<ClientMsg> {
    let (credential, secret, cn): (&str, &[u8], u8) = match req {
        Req::Join { credential, secret, .. } => (credential, secret, 7),
        Req::Observe { credential, secret, .. } => (credential, secret, 9),
        Req::List { credential, secret } => (credential, secret, 11),
    };
    send(p, shell, conn, &hello(credential, cn), now);
    let ServerMsg::Challenge { nonce: sn, salt, kdf } = shell.last_to(conn).clone() else { return None };
    let sn: [u8; NONCE_LEN] = parse_hex(&sn).unwrap();
    let salt = parse_hex(&salt).unwrap();
    let proof = ClientProof::new(secret, credential, &salt, kdf, &nonce(cn), &sn).unwrap();
    let hex_proof = control::hex(&proof.proof);
    shell.clients.insert(conn, (proof, nonce(cn), sn));
    Some(match req.clone() {
        Req::Join { scenario, resume, watch, .. } => {
            ClientMsg::Join { client: "test".into(), proof: hex_proof, scenario, resume, watch_port: watch }
        }
        Req::Observe { session, udp_port, .. } => ClientMsg::Observe { proof: hex_proof, session, udp_port },
        Req::List { .. } => ClientMsg::List { proof: Some(hex_proof) },
    })
}

/// What a test sends on a connection: a line, or a request with its handshake.
trait Sendable {
    fn send_on(&self, p: &mut ControlPlane, shell: &mut Shell, conn: ConnId, now: u64);
}

impl Sendable for ClientMsg {
    fn send_on(&self, p: &mut ControlPlane, shell: &mut Shell, conn: ConnId, now: u64) {
        p.receive(conn, &line(self), now);
        shell.run(p);
    }
}

impl Sendable for Req {
    fn send_on(&self, p: &mut ControlPlane, shell: &mut Shell, conn: ConnId, now: u64) {
        if let Some(m) = handshake(p, shell, conn, self, now) {
            m.send_on(p, shell, conn, now);
        }
    }
}

fn send(p: &mut ControlPlane, shell: &mut Shell, conn: ConnId, msg: &dyn Sendable, now: u64) {
    msg.send_on(p, shell, conn, now);
}

/// A plane and a shell with a master joined on connection 1; the session's id.
fn joined(scenario: &str) -> (ControlPlane, Shell, SessionId) {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin(scenario), None, Some(9000)), 0);
    let ServerMsg::Joined { session, .. } = shell.last_to(1) else { panic!("not joined: {:?}", shell.sent) };
    let id = *session;
    (p, shell, id)
}

fn reconfigure(set: &[&str], session: Option<SessionId>) -> ClientMsg {
    ClientMsg::Reconfigure { set: set.iter().map(|s| s.to_string()).collect(), session }
}

fn refusal(m: &ServerMsg) -> (&str, Option<&str>) {
    match m {
        ServerMsg::Refused { reason, field } => (reason.as_str(), field.as_deref()),
        other => panic!("not a refusal: {other:?}"),
    }
}

mod handshake;
mod limits;
mod roles;
mod sessions;
mod web;
