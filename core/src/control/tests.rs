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

#[test]
fn a_join_with_a_good_proof_is_admitted_under_the_key_the_client_derives() {
    let (p, shell, id) = joined("umif-assist");
    let [a] = &shell.admitted[..] else { panic!("one admission") };
    let ServerMsg::Joined { session, signature, udp_port, rate_hz, dim, .. } = shell.last_to(1) else { unreachable!() };
    assert_eq!((*session, *udp_port, *rate_hz, *dim), (a.session, 7701, 1000.0, 2));
    assert_eq!(a.key, shell.client_key(1, id), "the client's key");
    assert!(shell.clients[&1].0.server_proved(&parse_hex(signature).unwrap()), "the server proved itself");
    assert_eq!(p.auth_counters(), AuthCounters { challenged: 1, accepted: 1, ..Default::default() });
    assert!(matches!(*a.hosted, Hosted::Teleop(_)) && a.conn == Some(1) && a.peer.is_none());
    assert_eq!(a.credential_id, "demo");
    assert_eq!(p.sessions().len(), 1);
}

#[test]
fn bad_hellos_and_proofs_are_refused_alike_for_unknown_ids_and_wrong_secrets_and_close_the_connection() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    let mut conn = 0;
    let mut next = |p: &mut ControlPlane| {
        conn += 1;
        p.open(conn, LOOPBACK);
        conn
    };
    // Hellos the server cannot take: the field named, the connection closed.
    let bad_hellos = [
        (ClientMsg::Hello { version: 3, credential_id: "demo".into(), nonce: control::hex(&nonce(1)) }, "version"),
        (ClientMsg::Hello { version: 4, credential_id: "demo".into(), nonce: "zz".into() }, "nonce"),
        (
            ClientMsg::Hello { version: 4, credential_id: "x".repeat(65), nonce: control::hex(&nonce(1)) },
            "credential_id",
        ),
    ];
    for (msg, field) in bad_hellos {
        let c = next(&mut p);
        send(&mut p, &mut shell, c, &msg, 0);
        assert_eq!(refusal(shell.last_to(c)).1, Some(field));
        assert!(shell.closed.contains(&c), "{field}: the connection is closed");
    }
    // An unknown id gets a challenge like a known one's: the same salt every time (as a
    // stored one), the default cost; a proof for it is refused as a wrong secret is.
    let challenge = |p: &mut ControlPlane, shell: &mut Shell, c, id: &str| {
        send(p, shell, c, &hello(id, 7), 0);
        match shell.last_to(c).clone() {
            ServerMsg::Challenge { salt, kdf, .. } => (salt, kdf),
            other => panic!("no challenge: {other:?}"),
        }
    };
    let (c1, c2) = (next(&mut p), next(&mut p));
    let (salt1, kdf1) = challenge(&mut p, &mut shell, c1, "mallory");
    let (salt2, _) = challenge(&mut p, &mut shell, c2, "mallory");
    assert_eq!((salt1.len(), &salt1, kdf1), (32, &salt2, Kdf::DEFAULT));
    let guess = ClientMsg::Join {
        client: "x".into(),
        proof: "00".repeat(32),
        scenario: builtin("umif-assist"),
        resume: None,
        watch_port: None,
    };
    send(&mut p, &mut shell, c1, &guess, 0);
    let unknown = refusal(shell.last_to(c1)).clone_owned();
    let c3 = next(&mut p);
    send(&mut p, &mut shell, c3, &join_msg("demo", b"wrong-secret", builtin("umif-assist"), None, None), 0);
    let wrong = refusal(shell.last_to(c3)).clone_owned();
    assert_eq!(unknown, wrong, "one refusal for an unknown id and a wrong secret");
    assert_eq!(wrong, (NOT_VALID.to_string(), Some("proof".to_string())));
    assert!(shell.closed.contains(&c1) && shell.closed.contains(&c3));
    // Each refusal is reported for the log with the id it named, never the proof.
    let r = shell.refusals.iter().find(|r| r.0 == c3).unwrap();
    assert_eq!((r.1, r.2.as_str()), ("join", "demo"));
    assert!(!r.3.contains(&"00".repeat(8)));
    assert!(shell.admitted.is_empty() && p.sessions().is_empty());
    assert_eq!(p.auth_counters(), AuthCounters { challenged: 3, failed: 2, ..Default::default() });
    // A closed connection reads nothing more; a fresh one with the right secret joins.
    let told = shell.to(c3).len();
    send(&mut p, &mut shell, c3, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert_eq!(shell.to(c3).len(), told, "nothing after the refusal");
    let c4 = next(&mut p);
    send(&mut p, &mut shell, c4, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(c4), ServerMsg::Joined { .. }));
}

trait Owned {
    fn clone_owned(&self) -> (String, Option<String>);
}

impl Owned for (&str, Option<&str>) {
    fn clone_owned(&self) -> (String, Option<String>) {
        (self.0.to_string(), self.1.map(str::to_string))
    }
}

/// An eavesdropper on the plaintext control channel captures every line of a master's and an
/// observer's connection, and replays them on connections of its own: none of it gains a
/// session, an observer, a resume, a reconfiguration or a task action.
#[test]
fn replaying_captured_control_lines_gains_nothing() {
    let (mut p, mut shell, id) = joined("umif-assist");
    let (join_line, hello_line) = {
        let captured = |c: ConnId, shell: &Shell| -> ClientMsg {
            let (proof, cn, _) = &shell.clients[&c];
            let _ = cn;
            ClientMsg::Join {
                client: "test".into(),
                proof: control::hex(&proof.proof),
                scenario: builtin("umif-assist"),
                resume: None,
                watch_port: Some(9000),
            }
        };
        (captured(1, &shell), hello("demo", 7))
    };
    p.open(2, LOOPBACK);
    let observe = handshake(&mut p, &mut shell, 2, &observe_msg(id, 9100), 0).unwrap();
    send(&mut p, &mut shell, 2, &observe, 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Observing { .. }));
    let before = (shell.admitted.len(), shell.observers.len(), shell.rekeyed.len(), shell.servo.len());
    let resume = match &join_line {
        ClientMsg::Join { client, proof, scenario, .. } => ClientMsg::Join {
            client: client.clone(),
            proof: proof.clone(),
            scenario: scenario.clone(),
            resume: Some(id),
            watch_port: None,
        },
        _ => unreachable!(),
    };
    p.closed(1, SECOND); // the master's connection is lost: its session could be resumed
    shell.run(&mut p);
    let replays: Vec<(&str, Vec<ClientMsg>)> = vec![
        ("join, as captured", vec![join_line.clone()]),
        ("hello and join, as captured", vec![hello_line.clone(), join_line.clone()]),
        ("hello and observe, as captured", vec![hello("trainer", 9), observe.clone()]),
        ("hello and a resume made of the captured proof", vec![hello_line.clone(), resume]),
        ("reconfigure", vec![ClientMsg::Reconfigure { set: vec!["law.ks=1".into()], session: None }]),
        ("task", vec![ClientMsg::Task { action: TaskAction::Start }]),
    ];
    for (i, (what, lines)) in replays.into_iter().enumerate() {
        let c = 10 + i as ConnId;
        p.open(c, LOOPBACK);
        for l in &lines {
            send(&mut p, &mut shell, c, l, 2 * SECOND);
        }
        let last = shell.last_to(c).clone();
        assert!(matches!(last, ServerMsg::Refused { .. }), "{what}: {last:?}");
        println!("{what}: {}", refusal(&last).0);
    }
    assert_eq!(
        (shell.admitted.len(), shell.observers.len(), shell.rekeyed.len(), shell.servo.len()),
        before,
        "no session, observer, key or servo command came of a replay"
    );
    // A captured leave on a connection of its own closes that connection, nothing else.
    p.open(20, LOOPBACK);
    send(&mut p, &mut shell, 20, &ClientMsg::Leave {}, 2 * SECOND);
    assert!(shell.to(20).is_empty() && shell.closed.contains(&20) && shell.ended.is_empty());
    assert!(p.session(id).unwrap().orphaned, "the session still waits for its owner");
    // The owner resumes it.
    p.open(30, LOOPBACK);
    send(&mut p, &mut shell, 30, &join_msg("demo", SECRET, builtin("umif-assist"), Some(id), None), 3 * SECOND);
    assert!(matches!(shell.last_to(30), ServerMsg::Joined { .. }), "{:?}", shell.last_to(30));
}

/// Failed proofs are throttled per address (5 free, then 1 s, 2 s, …) and per id (20 free):
/// a locked-out address is refused before any challenge, others are not affected, and the
/// lock-out passes.
#[test]
fn failed_proofs_lock_out_their_address_and_then_their_id_for_growing_times() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    let attacker = IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2));
    let wrong = join_msg("demo", b"wrong-secret", builtin("umif-assist"), None, None);
    for c in 1..=6 {
        p.open(c, attacker);
        send(&mut p, &mut shell, c, &wrong, 0);
        assert_eq!(refusal(shell.last_to(c)).0, NOT_VALID, "attempt {c}");
    }
    p.open(7, attacker);
    send(&mut p, &mut shell, 7, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    let (why, _) = refusal(shell.last_to(7));
    assert!(why.starts_with("too many failed proofs") && why.ends_with("1 s"), "{why}");
    assert!(shell.closed.contains(&7));
    // Another address is not affected; after the lock-out the right secret goes through.
    p.open(8, LOOPBACK);
    send(&mut p, &mut shell, 8, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(8), ServerMsg::Joined { .. }));
    p.open(9, attacker);
    send(&mut p, &mut shell, 9, &join_msg("demo", SECRET, builtin("mif-assist"), None, None), SECOND);
    assert!(matches!(shell.last_to(9), ServerMsg::Joined { .. }), "{:?}", shell.last_to(9));
    // A guesser spread over addresses locks the id it guesses at out (from the 21st failure).
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    for c in 1..=21u8 {
        p.open(100 + c as u64, IpAddr::V4(Ipv4Addr::new(10, 0, 0, c)));
        send(&mut p, &mut shell, 100 + c as u64, &wrong, 0);
    }
    p.open(200, LOOPBACK);
    send(&mut p, &mut shell, 200, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert!(refusal(shell.last_to(200)).0.starts_with("too many failed proofs"));
    p.open(201, LOOPBACK);
    send(&mut p, &mut shell, 201, &observe_msg(1, 9000), 0);
    assert_eq!(refusal(shell.last_to(201)).0, "no such session", "another id is not locked out");
    let a = p.auth_counters();
    assert_eq!((a.failed, a.throttled, a.challenged), (21, 1, 22));
}

#[test]
fn a_connection_holds_one_session_and_requests_need_one() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.ks=3".into()], session: None }, 0);
    assert_eq!(refusal(shell.last_to(1)).0, "join first");
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(refusal(shell.last_to(1)).0, "join first");
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert_eq!(refusal(shell.last_to(1)).0, "this connection already has a session");
    send(&mut p, &mut shell, 1, &observe_msg(1, 9000), 0);
    assert_eq!(refusal(shell.last_to(1)).0, "this connection already has a session");
    assert_eq!(shell.admitted.len(), 1);
}

#[test]
fn a_full_server_refuses_and_a_failed_admission_frees_its_slot() {
    let (mut p, mut shell, _) = joined("umif-assist");
    p.open(2, LOOPBACK);
    shell.refuse_admission = Some("cannot record the session: disk full".into());
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("mif-assist"), None, None), 0);
    assert_eq!(refusal(shell.last_to(2)).0, "cannot record the session: disk full");
    assert_eq!(p.sessions().len(), 1, "the refused session is gone");
    shell.refuse_admission = None;
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("mif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Joined { .. }), "its slot was free again");
    p.open(3, LOOPBACK);
    send(&mut p, &mut shell, 3, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert_eq!(refusal(shell.last_to(3)).0, "the server is full");
}

#[test]
fn what_a_scenario_asks_for_is_checked_before_admission() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    let text = |from: &str, to: &str| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen(from, to, 1),
    };
    let cases = [
        (builtin("nope"), "scenario.name", "no built-in scenario \"nope\""),
        (text("rate_hz = 1000", "rate_hz = 2000"), "run.rate_hz", "servo loop runs at 1000 Hz"),
        (text("[master]", "[master]\ndevice = \"d0\""), "master.device", "started by the server"),
        (text("[slave]", "[slave]\ndriver = \"wam\""), "slave.driver", "no local path"),
        (text("[run]", "[run]\nbogus = 1"), "scenario", "bogus"),
        (builtin("grasp"), "watch_port", "give watch_port"),
    ];
    for (scenario, field, why) in cases {
        send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, scenario, None, None), 0);
        let (reason, f) = refusal(shell.last_to(1));
        assert_eq!(f, Some(field), "{reason}");
        assert!(reason.contains(why), "{field}: {reason}");
    }
    assert!(shell.admitted.is_empty());
}

#[test]
fn hardware_is_offered_to_remote_masters_by_name_and_used_by_one_session_at_a_time() {
    let offers = Offers { local_path: true, drivers: vec!["wam".into()], ros2: false, ros2_arms: vec![] };
    let mut p = ControlPlane::new(ControlConfig { offers, slots: 4, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let with_slave = |line: &str| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen("[slave]", &format!("[slave]\n{line}"), 1),
    };
    for c in 1..=4 {
        p.open(c, LOOPBACK);
    }
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, with_slave("driver = \"other\""), None, None), 0);
    assert_eq!(
        refusal(shell.last_to(1)),
        ("this server offers no arm driver \"other\" to remote masters", Some("slave.driver"))
    );
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, with_slave("ros2 = \"/wam\""), None, None), 0);
    assert_eq!(refusal(shell.last_to(1)).1, Some("slave.ros2"));
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, with_slave("driver = \"wam\""), None, None), 0);
    let &ServerMsg::Joined { session, .. } = shell.last_to(1) else { panic!("{:?}", shell.sent) };
    assert_eq!(shell.admitted[0].claims, vec![Claim { role: Role::Driver, name: "wam".into() }]);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, with_slave("driver = \"wam\""), None, None), 0);
    let (reason, field) = refusal(shell.last_to(2));
    assert!(reason.contains(&format!("in use by session {session:016x}")) && field == Some("slave.driver"));
    // The server's own session may use a driver it does not offer, and names a device.
    let mut own = catalog::load_teleop("umif-assist", &[], &|_| Err(std::io::ErrorKind::NotFound.into())).unwrap();
    (own.master.device, own.slave.driver) = (Some("d0".into()), Some("bench-arm".into()));
    let id = p.start_local(own.clone()).unwrap();
    shell.run(&mut p);
    assert_eq!(p.session(id).unwrap().claims.len(), 2);
    assert!(p.start_local(own).unwrap_err().contains("in use"), "its device and driver are taken");
    // Leaving frees the arm for the next master.
    send(&mut p, &mut shell, 1, &ClientMsg::Leave {}, 0);
    send(&mut p, &mut shell, 3, &join_msg("demo", SECRET, with_slave("driver = \"wam\""), None, None), 0);
    assert!(matches!(shell.last_to(3), ServerMsg::Joined { .. }));
}

#[test]
fn a_lost_master_waits_to_be_resumed_by_its_credential_within_the_grace_period() {
    let (mut p, mut shell, id) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &observe_msg(id, 9100), 0);
    p.closed(1, SECOND);
    shell.run(&mut p);
    let lost = shell.events.last().unwrap();
    assert_eq!((lost.2, &lost.4), (events::CONNECTION_LOST, &vec![2]), "told to the observer");
    assert!(p.session(id).unwrap().orphaned);
    // Another credential cannot take it over.
    p.open(3, LOOPBACK);
    let other = join_msg("trainer", b"trainer-secret", builtin("umif-assist"), Some(id), None);
    send(&mut p, &mut shell, 3, &other, 2 * SECOND);
    assert_eq!(refusal(shell.last_to(3)).1, Some("resume"));
    // Its own credential can, under a fresh key.
    p.open(4, LOOPBACK);
    send(&mut p, &mut shell, 4, &join_msg("demo", SECRET, builtin("ignored"), Some(id), None), 3 * SECOND);
    let ServerMsg::Joined { session, .. } = shell.last_to(4) else { panic!("{:?}", shell.sent) };
    assert_eq!(*session, id);
    let key = shell.client_key(4, id);
    assert_eq!(shell.rekeyed, vec![(id, key, None)]);
    assert_ne!(key, shell.admitted[0].key, "a fresh key");
    let back = shell.events.last().unwrap();
    assert_eq!((back.2, back.4.clone()), (events::REATTACHED, vec![4, 2]));
    // Lost again, and not resumed within the grace: ended.
    p.closed(4, 4 * SECOND);
    p.poll(13 * SECOND);
    shell.run(&mut p);
    assert!(shell.ended.is_empty(), "still within the grace period");
    p.poll(15 * SECOND);
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![id]);
    assert_eq!(shell.events.last().unwrap().2, events::ENDED);
    assert!(shell.closed.contains(&2), "the observer's connection closes after `ended`");
    p.open(5, LOOPBACK);
    send(&mut p, &mut shell, 5, &join_msg("demo", SECRET, builtin("umif-assist"), Some(id), None), 16 * SECOND);
    assert_eq!(refusal(shell.last_to(5)).1, Some("resume"));
}

#[test]
fn leaving_ends_the_session_and_closes_after_ended() {
    let (mut p, mut shell, id) = joined("umif-assist");
    send(&mut p, &mut shell, 1, &ClientMsg::Leave {}, 0);
    assert_eq!(shell.ended, vec![id]);
    assert_eq!(shell.events.last().map(|e| (e.2, e.4.clone())), Some((events::ENDED, vec![1])));
    assert_eq!(shell.closed, vec![1]);
    p.closed(1, SECOND);
    p.poll(100 * SECOND);
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![id], "ended once");
    assert!(p.sessions().is_empty());
}

#[test]
fn observers_subscribe_with_their_own_key_up_to_the_cap_and_cannot_steer() {
    let (mut p, mut shell, id) = joined("umif-assist");
    for c in 2..=5 {
        p.open(c, LOOPBACK);
    }
    let watch = |session, port| observe_as("watcher", b"watcher-secret", session, port);
    send(&mut p, &mut shell, 2, &watch(id + 1, 9100), 0);
    assert_eq!(refusal(shell.last_to(2)), ("no such session", Some("session")));
    send(&mut p, &mut shell, 2, &watch(id, 0), 0);
    assert_eq!(refusal(shell.last_to(2)).1, Some("udp_port"));
    send(&mut p, &mut shell, 2, &watch(id, 9100), 0);
    let ServerMsg::Observing { session, observer, dim, .. } = shell.last_to(2) else { panic!() };
    assert_eq!((*session, *dim), (id, 2));
    let key = shell.client_key(2, *observer);
    assert_eq!(shell.observers, vec![(id, *observer, key, SocketAddr::new(LOOPBACK, 9100))]);
    let ev = shell.events.last().unwrap();
    assert_eq!(
        (ev.2, ev.3.as_str(), ev.4.clone()),
        (events::OBSERVER, "watcher observes from 127.0.0.1:9100", vec![1, 2])
    );
    send(&mut p, &mut shell, 3, &observe_msg(id, 9101), 0);
    send(&mut p, &mut shell, 4, &observe_msg(id, 9102), 0);
    assert_eq!(refusal(shell.last_to(4)).0, "the session already has 2 observers");
    for session in [None, Some(id)] {
        send(&mut p, &mut shell, 2, &reconfigure(&["law.ks=3"], session), 0);
        let refused = ("credential \"watcher\" (observer) may not reconfigure a session", Some("session"));
        assert_eq!(refusal(shell.last_to(2)), refused, "{session:?}");
    }
    assert_eq!(p.auth_counters().forbidden, 2);
    send(&mut p, &mut shell, 2, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(refusal(shell.last_to(2)).0, "observers cannot start or stop the task");
    assert!(shell.servo.is_empty());
    // One leaves, one is lost: both stop receiving, and a place is free again.
    send(&mut p, &mut shell, 2, &ClientMsg::Leave {}, 0);
    p.closed(3, 0);
    shell.run(&mut p);
    assert_eq!(shell.removed.len(), 2);
    assert!(shell.closed.contains(&2));
    send(&mut p, &mut shell, 4, &observe_msg(id, 9102), 0);
    assert!(matches!(shell.last_to(4), ServerMsg::Observing { .. }));
    assert_eq!(p.session(id).unwrap().observers, 1);
}

#[test]
fn reconfiguration_changes_only_the_law_at_the_tick_the_servo_thread_names() {
    let (mut p, mut shell, id) = joined("umif-assist");
    let reconf = |set: &[&str]| reconfigure(set, None);
    for (set, field) in [
        (&[][..], "set"),
        (&["run.rate_hz=2000"][..], "run.rate_hz"),
        (&["law.kind=\"mif\""][..], "law.kind"),
        (&["law.ks=-1"][..], "set"),
    ] {
        send(&mut p, &mut shell, 1, &reconf(set), 0);
        assert_eq!(refusal(shell.last_to(1)).1, Some(field), "{set:?}");
    }
    shell.acks = vec![Ack::At(17), Ack::At(18)];
    send(&mut p, &mut shell, 1, &reconf(&["law.assist=false", "law.ks=25"]), 0);
    assert_eq!(shell.last_to(1), &ServerMsg::Reconfigured { tick: 17 });
    let ev = shell.events.last().unwrap();
    assert_eq!((ev.1, ev.2, ev.3.as_str()), (At::Tick(17), events::RECONFIGURED, "law.assist=false law.ks=25"));
    // The next change starts from the last one.
    send(&mut p, &mut shell, 1, &reconf(&["law.beta=9"]), 0);
    let ServoCommand::Retune(LawConfig::Umif { assist, ks, beta, .. }) = shell.servo[1].2 else { panic!() };
    assert_eq!((assist, ks, beta), (false, 25.0, 9.0));
    // A change the servo thread could not take is undone.
    shell.acks = vec![Ack::Busy, Ack::At(30)];
    send(&mut p, &mut shell, 1, &reconf(&["law.ks=99"]), 0);
    assert_eq!(refusal(shell.last_to(1)).0, "the servo loop is busy; try again");
    send(&mut p, &mut shell, 1, &reconf(&["law.alpha=5"]), 0);
    let ServoCommand::Retune(LawConfig::Umif { ks, alpha, .. }) = shell.servo[3].2 else { panic!() };
    assert_eq!((ks, alpha), (25.0, 5.0), "built on the last change that applied");
    // A change waiting for its acknowledgement when the session ends.
    shell.hold_servo = true;
    send(&mut p, &mut shell, 1, &reconf(&["law.ks=30"]), 0);
    let ticket = shell.servo[4].0;
    p.acked(ticket, Ack::Gone);
    shell.run(&mut p);
    assert_eq!(refusal(shell.last_to(1)).0, "the session is no longer running");
    // The ROS 2 services take the same path, answered by request.
    shell.hold_servo = false;
    shell.acks = vec![Ack::At(50)];
    p.reconfigure_request(77, id, &["law.assist=true".into()]);
    p.reconfigure_request(78, id, &["master.p=[1,1,1]".into()]);
    shell.run(&mut p);
    let answer = |r: u64| shell.answers.iter().find(|(q, _)| *q == r).map(|(_, a)| a.clone());
    assert_eq!(answer(77), Some(Ok(50)));
    let Some(Err(why)) = answer(78) else { panic!("{:?}", shell.answers) };
    assert!(why.starts_with("master.p:"), "{why}");
}

#[test]
fn a_task_session_streams_to_its_supervisor_and_is_started_and_stopped() {
    let (mut p, mut shell, id) = joined("grasp");
    let a = &shell.admitted[0];
    assert!(matches!(*a.hosted, Hosted::Task(_)) && a.dim == 3);
    assert_eq!(a.peer, Some(SocketAddr::new(LOOPBACK, 9000)));
    shell.acks = vec![Ack::At(0), Ack::At(120)];
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(shell.last_to(1), &ServerMsg::TaskAck { running: true, tick: 0 });
    assert_eq!(shell.servo[0].2, ServoCommand::Task(true));
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Stop }, 0);
    assert_eq!(shell.last_to(1), &ServerMsg::TaskAck { running: false, tick: 120 });
    let names: Vec<_> = shell.events.iter().map(|e| (e.1, e.2)).collect();
    assert_eq!(names, vec![(At::Tick(0), events::STARTED), (At::Tick(120), events::PAUSED)]);
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.ks=3".into()], session: None }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("a task session takes start and stop"));
    // Once finished it cannot be started again.
    p.stream_event(id, 5000, events::FINISHED, String::new());
    let Some(Effect::Event { at, conns, record, .. }) = p.poll_effect() else { panic!("not told") };
    assert_eq!((at, conns, record), (At::Tick(5000), vec![1], false), "told, not recorded twice");
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("finished its run"));
    // A teleoperation session has no task to start; a resumed task names its port again.
    p.closed(1, 0);
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), Some(id), None), 0);
    assert_eq!(refusal(shell.last_to(2)).1, Some("watch_port"));
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), Some(id), Some(9300)), 0);
    assert_eq!(shell.rekeyed.last().unwrap().2, Some(SocketAddr::new(LOOPBACK, 9300)));
    let (mut p, mut shell, _) = joined("umif-assist");
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("not a task session"));
}

#[test]
fn a_session_the_servo_thread_stopped_is_told_and_ended() {
    let (mut p, mut shell, id) = joined("umif-assist");
    p.failed(id);
    p.failed(id);
    shell.run(&mut p);
    assert_eq!(shell.event_names(), vec![events::FAILED], "told once");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &observe_msg(id, 9100), 0);
    assert_eq!(refusal(shell.last_to(2)).0, "no such session");
    p.poll(0);
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![id]);
    assert_eq!(shell.event_names(), vec![events::FAILED, events::ENDED]);
    assert!(shell.closed.is_empty(), "the master's connection stays, to read why");
}

#[test]
fn bad_lines_are_refused_and_a_line_too_long_closes_the_connection() {
    let (mut p, mut shell, _) = joined("umif-assist");
    p.receive(1, b"{\"type\":\"dance\"}\n\xff\xfe\n", 0);
    shell.run(&mut p);
    let got: Vec<_> = shell.to(1)[2..].iter().map(|m| refusal(m).0.to_string()).collect();
    assert!(got[0].starts_with("control line is not a valid message"), "{got:?}");
    assert!(got[1].contains("not UTF-8"), "{got:?}");
    assert!(shell.closed.is_empty());
    let long = vec![b'x'; control::MAX_LINE + 10];
    p.receive(1, &long, 0);
    p.receive(1, b"\n{\"type\":\"leave\"}\n", 0);
    shell.run(&mut p);
    assert!(refusal(shell.last_to(1)).0.contains("exceeds"));
    assert_eq!(shell.closed, vec![1]);
    assert!(shell.ended.is_empty(), "nothing after the long line was read: no leave");
    // Closed by the server, not left: the session waits to be resumed.
    p.closed(1, 0);
    assert!(p.sessions()[0].orphaned);
}

#[test]
fn stopping_the_server_ends_every_session() {
    let (mut p, mut shell, _) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), None, Some(9200)), 0);
    p.end_all();
    shell.run(&mut p);
    assert_eq!(shell.ended.len(), 2);
    assert!(p.sessions().is_empty());
}

#[test]
fn requests_in_one_read_are_handled_in_order_each_after_the_answer_to_the_one_before() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    // A join, a second join and a leave in one read: the second is refused, as the connection
    // already has the first's session, and the leave ends that session.
    let join = handshake(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    let mut bytes = line(join.as_ref().unwrap());
    bytes.extend(line(join.as_ref().unwrap()));
    bytes.extend(line(&ClientMsg::Leave {}));
    p.receive(1, &bytes, 0);
    shell.run(&mut p);
    let to1 = &shell.to(1)[1..];
    assert!(matches!(to1[0], ServerMsg::Joined { .. }), "{to1:?}");
    assert_eq!(refusal(to1[1]).0, "this connection already has a session");
    assert_eq!(shell.admitted.len(), 1);
    assert_eq!(shell.ended.len(), 1, "the leave ended the session");
    assert!(p.sessions().is_empty() && shell.closed == vec![1]);
    // A task start and a bad line: the acknowledgement, then the refusal.
    let (mut p, mut shell, _) = joined("grasp");
    shell.hold_servo = true;
    let mut bytes = line(&ClientMsg::Task { action: TaskAction::Start });
    bytes.extend(b"nonsense\n");
    p.receive(1, &bytes, 0);
    shell.run(&mut p);
    assert_eq!(shell.to(1).len(), 2, "the bad line waits behind the unanswered start");
    p.acked(shell.servo[0].0, Ack::At(0));
    shell.run(&mut p);
    let to1 = shell.to(1);
    assert_eq!(to1[2], &ServerMsg::TaskAck { running: true, tick: 0 });
    assert!(refusal(to1[3]).0.starts_with("control line is not a valid message"));
}

#[test]
fn a_connection_piling_up_requests_behind_an_unanswered_one_is_closed() {
    let (mut p, mut shell, _) = joined("grasp");
    shell.hold_servo = true;
    let mut bytes = line(&ClientMsg::Task { action: TaskAction::Start });
    bytes.extend(b"x\n".repeat(super::plane::MAX_BACKLOG + 1));
    p.receive(1, &bytes, 0);
    shell.run(&mut p);
    assert!(refusal(shell.last_to(1)).0.contains("wait for an answer"), "{:?}", shell.sent);
    assert_eq!(shell.closed, vec![1]);
}

#[test]
fn a_refused_change_is_undone_unless_a_later_one_carries_it() {
    let (mut p, mut shell, id) = joined("umif-assist");
    shell.hold_servo = true;
    // Two changes in flight (from the connection and the ROS 2 services); the first finds the
    // servo queue full, the second is taken: the second carried the first, so it stays.
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.ks=30".into()], session: None }, 0);
    p.reconfigure_request(5, id, &["law.beta=9".into()]);
    shell.run(&mut p);
    let (first, second) = (shell.servo[0].0, shell.servo[1].0);
    p.acked(first, Ack::Busy);
    p.acked(second, Ack::At(10));
    shell.hold_servo = false;
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.alpha=5".into()], session: None }, 0);
    let ServoCommand::Retune(LawConfig::Umif { ks, beta, alpha, .. }) = shell.servo[2].2 else { panic!() };
    assert_eq!((ks, beta, alpha), (30.0, 9.0, 5.0), "the plane's scenario is the servo thread's");
}

#[test]
fn a_session_admitted_while_the_server_stops_is_ended_too() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    let join = handshake(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    p.receive(1, &line(&join.unwrap()), 0);
    let Some(Effect::Admit(a)) = p.poll_effect() else { panic!("no admission") };
    p.end_all();
    p.admitted(a.session, Ok(()));
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![a.session]);
}

/// Connections beyond the caps are told so and closed at once, the others unaffected; a
/// connection that has not joined within the handshake timeout is closed, a joined one stays.
#[test]
fn connections_are_capped_per_address_and_in_all_and_must_join_in_time() {
    let limits = ConnLimits { total: 8, per_address: 4, handshake_ns: 10 * SECOND };
    let mut p = ControlPlane::new(ControlConfig { limits, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, Some(9000)), 0);
    let &ServerMsg::Joined { session: id, .. } = shell.last_to(1) else { panic!("not joined: {:?}", shell.sent) };
    let other = |n: u8| IpAddr::V4(Ipv4Addr::new(10, 0, 0, n));
    // Connection 1 (joined) and three more from loopback: the fifth from loopback is one too many.
    for c in 2..=5 {
        p.open(c, LOOPBACK);
    }
    shell.run(&mut p);
    assert!(refusal(shell.last_to(5)).0.contains("from this address already"));
    assert_eq!(shell.closed, vec![5]);
    // Other addresses, up to 8 in all.
    for c in 6..=10 {
        p.open(c, other(c as u8));
    }
    shell.run(&mut p);
    assert!(refusal(shell.last_to(10)).0.contains("its most"), "{:?}", shell.to(10));
    assert_eq!(shell.closed, vec![5, 10]);
    assert!(shell.to(9).is_empty(), "the eighth connection is served");
    // The idle ones are closed after 10 s; the master's connection and its session stay.
    p.poll(9 * SECOND);
    shell.run(&mut p);
    assert_eq!(shell.closed.len(), 2, "not yet");
    p.poll(11 * SECOND);
    shell.run(&mut p);
    let mut closed = shell.closed.clone();
    closed.sort();
    assert_eq!(closed, vec![2, 3, 4, 5, 6, 7, 8, 9, 10]);
    assert!(refusal(shell.last_to(2)).0.starts_with("no join or observe within 10 s"));
    assert!(p.session(id).is_some_and(|s| !s.orphaned));
    let a = p.auth_counters();
    assert_eq!((a.over_cap, a.timed_out), (2, 7));
    // Closed, they free their places.
    for c in 2..=9 {
        p.closed(c, 11 * SECOND);
    }
    p.open(11, LOOPBACK);
    send(&mut p, &mut shell, 11, &observe_msg(id, 9100), 11 * SECOND);
    assert!(matches!(shell.last_to(11), ServerMsg::Observing { .. }));
}

/// Sessions are admitted while their estimated work fits the servo thread's budget: one
/// credential's heavy sessions take at most its share, and the others' sessions still fit.
#[test]
fn admission_keeps_the_servo_threads_budget_and_each_credentials_share() {
    use super::budget::{Budget, CostModel};
    let model = CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns: 20_000.0 };
    let budget = Some(Budget::for_period(1e6, model));
    let mut p = ControlPlane::new(ControlConfig { budget, slots: 16, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let heavy = |substeps: u32| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen(
            "[run]",
            &format!("[run]\nplant_substeps = {substeps}"),
            1,
        ),
    };
    // 1000 substeps: 505 µs a tick, more than one credential's 300 µs share.
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, heavy(1000), None, None), 0);
    let (why, field) = refusal(shell.last_to(1));
    assert!(why.contains("more than one credential's share") && field == Some("run.plant_substeps"), "{why}");
    // 500 substeps (255 µs) fits once; a second is past the share.
    for c in 2..=3 {
        p.open(c, LOOPBACK);
        send(&mut p, &mut shell, c, &join_msg("demo", SECRET, heavy(500), None, None), 0);
    }
    assert!(matches!(shell.last_to(2), ServerMsg::Joined { .. }));
    assert!(refusal(shell.last_to(3)).0.contains("end one first"));
    // Another credential still has its share: its light session is admitted.
    p.open(4, LOOPBACK);
    send(&mut p, &mut shell, 4, &join_msg("trainer", b"trainer-secret", builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(4), ServerMsg::Joined { .. }), "{:?}", shell.last_to(4));
    assert_eq!(shell.admitted.len(), 2);
    // A refused join leaves the connection open for another try with fewer substeps.
    send(&mut p, &mut shell, 3, &join_msg("demo", SECRET, heavy(50), None, None), 0);
    assert!(matches!(shell.last_to(3), ServerMsg::Joined { .. }), "{:?}", shell.last_to(3));
}

/// An observer's credential proves itself and is then refused a join and a resume, with its
/// role named (and counted): it may still observe, on the same connection.
#[test]
fn an_observer_credential_is_refused_a_join_and_a_resume_with_the_reason_named() {
    let (mut p, mut shell, id) = joined("umif-assist");
    p.closed(1, 0); // the session waits to be resumed
    p.open(2, LOOPBACK);
    let refused = "credential \"watcher\" (observer) may not join or resume a session, only observe";
    for resume in [None, Some(id)] {
        send(&mut p, &mut shell, 2, &join_msg("watcher", b"watcher-secret", builtin("umif-assist"), resume, None), 0);
        assert_eq!(refusal(shell.last_to(2)), (refused, None), "{resume:?}");
        let r = shell.refusals.last().unwrap();
        assert_eq!((r.0, r.1, r.2.as_str(), r.3.as_str()), (2, "join", "watcher", refused), "for the log");
    }
    let a = p.auth_counters();
    assert_eq!((a.accepted, a.failed, a.forbidden), (3, 0, 2), "the proofs were good; the role forbade");
    assert_eq!((shell.admitted.len(), shell.rekeyed.len()), (1, 0), "no session, no resume");
    assert!(p.session(id).unwrap().orphaned && !shell.closed.contains(&2), "the connection stays open");
    send(&mut p, &mut shell, 2, &observe_as("watcher", b"watcher-secret", id, 9100), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Observing { .. }), "{:?}", shell.last_to(2));
    send(&mut p, &mut shell, 2, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(refusal(shell.last_to(2)).0, "observers cannot start or stop the task");
}

/// An operator observes and reconfigures its own sessions only: another operator's session
/// is refused with the reason named, and alike a session that does not exist (an operator
/// learns nothing of the others' sessions); its own it may observe from a second connection
/// and reconfigure from there.
#[test]
fn an_operator_observes_and_reconfigures_only_its_own_sessions() {
    let (mut p, mut shell, mine) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("other", b"other-secret", builtin("umif-assist"), None, None), 0);
    let &ServerMsg::Joined { session: theirs, .. } = shell.last_to(2) else { panic!("{:?}", shell.sent) };
    p.open(3, LOOPBACK);
    let not_mine =
        ("credential \"demo\" (operator) may observe only its own sessions; it has none with this id", Some("session"));
    for session in [theirs, theirs ^ mine ^ 1] {
        send(&mut p, &mut shell, 3, &observe_as("demo", SECRET, session, 9100), 0);
        assert_eq!(refusal(shell.last_to(3)), not_mine, "{session:x}");
        assert_eq!(shell.refusals.last().unwrap().1, "observe");
    }
    assert!(shell.observers.is_empty() && !shell.closed.contains(&3));
    assert_eq!(p.auth_counters().forbidden, 2);
    // Its master's connection cannot name another's session either.
    send(&mut p, &mut shell, 1, &reconfigure(&["law.ks=3"], Some(theirs)), 0);
    let not_mine = (
        "credential \"demo\" (operator) may reconfigure only its own sessions; it has none with this id",
        Some("session"),
    );
    assert_eq!(refusal(shell.last_to(1)), not_mine);
    assert!(shell.servo.is_empty() && shell.events.iter().all(|e| e.2 != events::RECONFIGURED));
    // Its own: observed from connection 3, reconfigured from there and named from its master's.
    send(&mut p, &mut shell, 3, &observe_as("demo", SECRET, mine, 9100), 0);
    let &ServerMsg::Observing { session, .. } = shell.last_to(3) else { panic!("{:?}", shell.last_to(3)) };
    assert_eq!((session, shell.observers.len()), (mine, 1));
    shell.acks = vec![Ack::At(21), Ack::At(22)];
    send(&mut p, &mut shell, 3, &reconfigure(&["law.ks=7"], None), 0);
    assert_eq!(shell.last_to(3), &ServerMsg::Reconfigured { tick: 21 });
    send(&mut p, &mut shell, 1, &reconfigure(&["law.beta=4"], Some(mine)), 0);
    assert_eq!(shell.last_to(1), &ServerMsg::Reconfigured { tick: 22 });
    let slot = p.session(mine).unwrap().slot;
    let ServoCommand::Retune(LawConfig::Umif { ks, beta, .. }) = shell.servo[1].2 else { panic!() };
    assert_eq!((shell.servo[1].1, ks, beta), (slot, 7.0, 4.0));
    let details: Vec<&str> =
        shell.events.iter().filter(|e| e.2 == events::RECONFIGURED).map(|e| e.3.as_str()).collect();
    assert_eq!(details, ["law.ks=7", "law.beta=4"], "its own changes name nobody");
    assert_eq!(p.auth_counters().forbidden, 3);
}

/// A trainer observes another credential's session and reconfigures it — from its observer's
/// connection, or naming it from the connection of a session of its own — through the owner's
/// path: the same validation, the servo command for the session's slot, the `reconfigured`
/// event to the master and every observer (naming the trainer), the next change built on it.
#[test]
fn a_trainer_observes_and_reconfigures_another_credentials_session_through_the_owners_path() {
    let (mut p, mut shell, trainee) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &observe_as("coach", b"coach-secret", trainee, 9100), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Observing { .. }), "{:?}", shell.last_to(2));
    // The same validation as the master's.
    for (set, field) in [(&["run.rate_hz=2000"][..], "run.rate_hz"), (&["law.ks=-1"][..], "set"), (&[][..], "set")] {
        send(&mut p, &mut shell, 2, &reconfigure(set, None), 0);
        assert_eq!(refusal(shell.last_to(2)).1, Some(field), "{set:?}");
    }
    shell.acks = vec![Ack::At(130), Ack::At(140)];
    send(&mut p, &mut shell, 2, &reconfigure(&["law.assist=false", "law.k_t=[12,12,12,12]"], None), 0);
    assert_eq!(shell.last_to(2), &ServerMsg::Reconfigured { tick: 130 });
    let slot = p.session(trainee).unwrap().slot;
    let [(_, at_slot, ServoCommand::Retune(LawConfig::Umif { assist: false, .. }))] = shell.servo[..] else {
        panic!("{:?}", shell.servo)
    };
    assert_eq!(at_slot, slot, "the trainee's session's slot");
    let ev = shell.events.last().unwrap();
    assert_eq!(
        (ev.0, ev.1, ev.2, ev.3.as_str(), ev.4.clone()),
        (
            trainee,
            At::Tick(130),
            events::RECONFIGURED,
            "law.assist=false law.k_t=[12,12,12,12] (by trainer coach)",
            vec![1, 2]
        ),
        "told to the master and the observers, and recorded"
    );
    // From the connection of its own session, naming the trainee's; the master's next change
    // starts from the trainer's.
    p.open(3, LOOPBACK);
    send(&mut p, &mut shell, 3, &join_msg("coach", b"coach-secret", builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(3), ServerMsg::Joined { .. }));
    send(&mut p, &mut shell, 3, &reconfigure(&["law.ks=25"], Some(trainee)), 0);
    assert_eq!(shell.last_to(3), &ServerMsg::Reconfigured { tick: 140 });
    send(&mut p, &mut shell, 1, &reconfigure(&["law.beta=9"], None), 0);
    let ServoCommand::Retune(LawConfig::Umif { assist, ks, beta, k_t, .. }) = shell.servo[2].2 else { panic!() };
    assert_eq!((assist, ks, beta, k_t[0]), (false, 25.0, 9.0, 12.0), "one scenario, whoever changed it");
    assert!(shell.servo.iter().all(|s| s.1 == slot), "the trainer's own session was not touched");
    // A session that does not exist is named so; a trainer ends nothing but its own.
    send(&mut p, &mut shell, 2, &reconfigure(&["law.ks=3"], Some(trainee ^ 1)), 0);
    assert_eq!(refusal(shell.last_to(2)), ("no such session", Some("session")));
    send(&mut p, &mut shell, 2, &ClientMsg::Leave {}, 0);
    assert!(shell.ended.is_empty() && p.session(trainee).unwrap().observers == 0, "only its subscription ended");
    assert_eq!(p.auth_counters().forbidden, 0);
}

/// The server's own sessions (`serve --local`) are no credential's, not even one named
/// "local": an operator may not observe or reconfigure them; a trainer and an observer may
/// observe them.
#[test]
fn the_servers_own_sessions_belong_to_no_credential() {
    let offers = Offers { local_path: true, ..Offers::default() };
    let mut cfg = ControlConfig { offers, ..config() };
    cfg.credentials.push(stored("local", b"local-secret", 6, credential::Role::Operator));
    let mut p = ControlPlane::new(cfg, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let mut own = catalog::load_teleop("umif-assist", &[], &|_| Err(std::io::ErrorKind::NotFound.into())).unwrap();
    own.master.device = Some("d0".into());
    let id = p.start_local(own).unwrap();
    shell.run(&mut p);
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &observe_as("local", b"local-secret", id, 9100), 0);
    assert!(refusal(shell.last_to(1)).0.contains("(operator) may observe only its own sessions"));
    let others: [(ConnId, &'static str, &'static [u8]); 2] =
        [(2, "coach", b"coach-secret"), (3, "watcher", b"watcher-secret")];
    for (c, who, secret) in others {
        p.open(c, LOOPBACK);
        send(&mut p, &mut shell, c, &observe_as(who, secret, id, 9100 + c as u16), 0);
        assert!(matches!(shell.last_to(c), ServerMsg::Observing { .. }), "{who}: {:?}", shell.last_to(c));
    }
    assert_eq!(p.session(id).unwrap().observers, 2);
}

/// The sessions a `list` names, and whether the server signed it (a list that answered a proof).
fn listed(m: &ServerMsg) -> (Vec<SessionId>, bool) {
    let ServerMsg::Sessions { sessions, signature } = m else { panic!("not a list: {m:?}") };
    (sessions.iter().map(|s| s.session).collect(), signature.is_some())
}

/// `list` names the sessions a credential may observe — an operator's own, every one for an
/// observer or a trainer — with what each is; answering a challenge it is signed by the
/// server as a join is, and the connection may then say hello again; on a joined connection
/// it needs no proof; without one elsewhere it is refused, and a wrong secret closes the
/// connection as a failed join does.
#[test]
fn a_list_names_the_sessions_the_credential_may_observe() {
    let (mut p, mut shell, mine) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("other", b"other-secret", builtin("mif-assist"), None, None), 0);
    let &ServerMsg::Joined { session: theirs, .. } = shell.last_to(2) else { panic!("{:?}", shell.sent) };
    let both = {
        let mut b = vec![mine, theirs];
        b.sort();
        b
    };
    p.open(3, LOOPBACK);
    send(&mut p, &mut shell, 3, &Req::List { credential: "demo", secret: SECRET }, 0);
    assert_eq!(listed(shell.last_to(3)), (vec![mine], true), "an operator sees its own only");
    let ServerMsg::Sessions { sessions, signature: Some(sig) } = shell.last_to(3).clone() else { unreachable!() };
    let info = &sessions[0];
    assert_eq!(
        (info.credential_id.as_str(), info.scenario.as_str(), info.law.as_str(), info.state.as_str(), info.observers),
        ("demo", "umif-assist", "umif", "running", 0)
    );
    assert!(shell.clients[&3].0.server_proved(&parse_hex32(&sig).unwrap()), "the server's signature");
    assert!(!shell.closed.contains(&3));
    // The connection may prove itself again, and then list as a trainer.
    send(&mut p, &mut shell, 3, &Req::List { credential: "trainer", secret: b"trainer-secret" }, 0);
    assert_eq!(listed(shell.last_to(3)), (both.clone(), true), "a trainer sees every session");
    p.open(4, LOOPBACK);
    send(&mut p, &mut shell, 4, &Req::List { credential: "watcher", secret: b"watcher-secret" }, 0);
    assert_eq!(listed(shell.last_to(4)), (both, true), "an observer sees every session");
    // On a joined connection: no proof, the same rule, no signature.
    send(&mut p, &mut shell, 2, &ClientMsg::List { proof: None }, 0);
    assert_eq!(listed(shell.last_to(2)), (vec![theirs], false));
    // No proof and no credential proven: refused, the connection stays for a hello.
    p.open(5, LOOPBACK);
    send(&mut p, &mut shell, 5, &ClientMsg::List { proof: None }, 0);
    assert_eq!(refusal(shell.last_to(5)).1, Some("proof"));
    assert!(!shell.closed.contains(&5));
    // A wrong secret: the same refusal as a join's, and the connection is closed.
    send(&mut p, &mut shell, 5, &Req::List { credential: "demo", secret: b"not-the-secret" }, 0);
    assert_eq!(refusal(shell.last_to(5)), (NOT_VALID, Some("proof")));
    assert!(shell.closed.contains(&5));
}
