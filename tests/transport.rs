//! The control channel's transport on loopback with real sockets: TLS 1.3 that an on-path
//! recorder cannot read, clients that refuse a server they do not trust, and the event loop
//! that serves hundreds of connections on a fixed few threads.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use teleop_client::{ClientTls, Connection, Endpoint, JoinError};
use teleop_protocol::control::{ScenarioRequest, ServerMsg};
use teleop_server::serve::tls::self_signed;
use teleop_server::serve::{Server, ServerConfig, TlsIdentity};
use teleop_tests::{http_get, metric};

const SECRET: &[u8] = b"transport-secret";

/// The tests here count the process's threads: one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

fn serialised() -> std::sync::MutexGuard<'static, ()> {
    ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn identity() -> (String, TlsIdentity) {
    let (cert, key) = self_signed(&["localhost".into(), "127.0.0.1".into()]).expect("a certificate");
    (cert.clone(), TlsIdentity { cert_pem: cert.into_bytes(), key_pem: key.into_bytes() })
}

fn server(tls: Option<TlsIdentity>) -> Server {
    let metrics = Some("127.0.0.1:0".parse().unwrap());
    let credentials = vec![("operator-7".into(), SECRET.to_vec())];
    Server::start(ServerConfig { tls, metrics, max_sessions: 4, ..ServerConfig::loopback(1000.0, credentials) })
        .expect("server starts")
}

fn request() -> ScenarioRequest {
    ScenarioRequest::Builtin { name: "umif-assist".into() }
}

/// A recorder on the path: forwards one connection to `to` and keeps every byte of both
/// directions.
struct Tap {
    addr: SocketAddr,
    seen: Arc<Mutex<Vec<u8>>>,
}

impl Tap {
    fn to(to: SocketAddr) -> Self {
        let listener = TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = listener.local_addr().unwrap();
        let seen = Arc::new(Mutex::new(Vec::new()));
        let keep = seen.clone();
        std::thread::spawn(move || {
            let Ok((client, _)) = listener.accept() else { return };
            let server = TcpStream::connect(to).unwrap();
            let pump = |mut from: TcpStream, mut into: TcpStream, keep: Arc<Mutex<Vec<u8>>>| {
                let mut buf = [0u8; 4096];
                while let Ok(n @ 1..) = from.read(&mut buf) {
                    keep.lock().unwrap().extend_from_slice(&buf[..n]);
                    if into.write_all(&buf[..n]).is_err() {
                        break;
                    }
                }
                let _ = into.shutdown(std::net::Shutdown::Write);
            };
            let (c2, s2) = (client.try_clone().unwrap(), server.try_clone().unwrap());
            let k2 = keep.clone();
            let up = std::thread::spawn(move || pump(c2, s2, k2));
            pump(server, client, keep);
            let _ = up.join();
        });
        Self { addr, seen }
    }

    fn seen(&self) -> Vec<u8> {
        self.seen.lock().unwrap().clone()
    }
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

/// Joins through `to`, streams a few hundred samples, reconfigures once and leaves: what a
/// session puts on its control channel.
fn session(to: Endpoint) -> Vec<ServerMsg> {
    let mut conn = Connection::join(to, "operator-7", SECRET, request()).expect("join");
    let (mut got, start) = (0, Instant::now());
    while got < 200 && start.elapsed() < Duration::from_secs(10) {
        conn.send([0.5, -0.2], [0.0; 2], [0.0; 2]).unwrap();
        std::thread::sleep(Duration::from_millis(1));
        got += usize::from(conn.receive().is_some());
    }
    assert!(got >= 200, "{got} server samples in 10 s");
    let answer = conn.reconfigure(&["law.assist=false"]).unwrap();
    conn.finish().unwrap();
    vec![answer]
}

/// Over TLS a session runs as in plaintext (join, stream, reconfigure, leave), and a recorder
/// on the path sees none of what the plaintext channel shows it: not the credential's id, not
/// the scenario, not one JSON line. The same recorder on a plaintext channel reads all three
/// (so the recorder does record).
#[test]
fn over_tls_an_on_path_recorder_reads_nothing_of_the_control_channel() {
    let _one = serialised();
    let (cert, id) = identity();
    // Each long enough that ciphertext cannot hold it by chance: a two-byte `{"` turned up in
    // one CI run's few kilobytes of TLS records (a few per cent of runs at that length).
    let secret_words: [&[u8]; 5] = [b"operator-7", b"umif-assist", b"\"join\"", b"law.assist", b"{\"type\":"];

    let srv = server(Some(id));
    let tap = Tap::to(srv.control_addr);
    let tls = ClientTls::pinned(cert.as_bytes(), "localhost").unwrap();
    let answers = session(Endpoint::tls(tap.addr, tls));
    assert!(matches!(answers[0], ServerMsg::Reconfigured { .. }), "{answers:?}");
    let seen = tap.seen();
    assert!(seen.len() > 1000, "the recorder saw {} bytes", seen.len());
    for w in secret_words {
        assert!(!contains(&seen, w), "{:?} on the wire under TLS", String::from_utf8_lossy(w));
    }
    // A TLS 1.3 handshake record (content type 22, version 3.1 or 3.3) opened the stream.
    assert_eq!(seen[0], 22, "the first record is no TLS handshake");
    srv.stop();

    let srv = server(None);
    let tap = Tap::to(srv.control_addr);
    session(tap.addr.into());
    let seen = tap.seen();
    for w in secret_words {
        assert!(contains(&seen, w), "{:?} not seen in plaintext", String::from_utf8_lossy(w));
    }
    srv.stop();
}

/// A client refuses a server it was not told to trust (another certificate, or the right one
/// for another name), and a server that does not speak TLS; a TLS server refuses a plaintext
/// client before its first line reaches the control plane. Each failure is a TLS error, none
/// reaches the credential handshake, and the server then serves a good client as before.
#[test]
fn each_end_refuses_a_peer_it_cannot_trust() {
    let _one = serialised();
    let (cert, id) = identity();
    let (other_cert, _) = identity();
    let srv = server(Some(id));
    let at = srv.control_addr;
    let tls = |pem: &str, name: &str| Endpoint::tls(at, ClientTls::pinned(pem.as_bytes(), name).unwrap());
    for (what, to) in
        [("another certificate", tls(&other_cert, "localhost")), ("another name", tls(&cert, "teleop.example"))]
    {
        match Connection::join(to, "operator-7", SECRET, request()) {
            Err(JoinError::Tls { source, .. }) => println!("{what}: refused ({source})"),
            Err(e) => panic!("{what}: not a TLS refusal: {e}"),
            Ok(_) => panic!("{what}: joined"),
        }
    }
    match Connection::join(at, "operator-7", SECRET, request()) {
        Err(e @ (JoinError::Io { .. } | JoinError::Protocol { .. })) => println!("plaintext to TLS: {e}"),
        Err(e) => panic!("plaintext client: unexpected {e}"),
        Ok(_) => panic!("a plaintext client joined a TLS server"),
    }
    let page = || http_get(srv.metrics_addr.unwrap(), b"GET /metrics HTTP/1.0\r\n\r\n");
    // The server's side of the refused handshakes: the bad certificate's alert, the plaintext
    // hello that is no TLS record.
    let deadline = Instant::now() + Duration::from_secs(5);
    while metric(&page(), "teleop_control_connections_closed_total{reason=\"tls_failed\"}") < 2.0
        && Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(20));
    }
    let p = page();
    assert!(metric(&p, "teleop_control_connections_closed_total{reason=\"tls_failed\"}") >= 2.0, "{p}");
    assert_eq!(metric(&p, "teleop_auth_total{outcome=\"challenged\"}"), 0.0, "a refused peer reached the handshake");
    let answers = session(tls(&cert, "127.0.0.1"));
    assert!(matches!(answers[0], ServerMsg::Reconfigured { .. }));
    assert_eq!(metric(&page(), "teleop_auth_total{outcome=\"accepted\"}"), 1.0);
    srv.stop();

    let plain = server(None);
    match Connection::join(
        Endpoint::tls(plain.control_addr, ClientTls::pinned(cert.as_bytes(), "localhost").unwrap()),
        "operator-7",
        SECRET,
        request(),
    ) {
        Err(JoinError::Tls { source, .. }) => println!("TLS to a plaintext server: refused ({source})"),
        other => panic!("TLS to a plaintext server: {:?}", other.err()),
    }
    plain.stop();
}

fn threads() -> usize {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status.lines().find_map(|l| l.strip_prefix("Threads:")).unwrap().trim().parse().unwrap()
}

/// Hundreds of open control connections cost the server no thread each: 400 idle ones, over
/// TLS, leave the process's thread count where it was, are closed at the handshake timeout
/// with the reason counted, and a client joins beside them all along.
#[test]
fn four_hundred_connections_take_no_thread_of_their_own() {
    let _one = serialised();
    let (cert, id) = identity();
    let metrics = Some("127.0.0.1:0".parse().unwrap());
    let mut cfg = ServerConfig {
        tls: Some(id),
        metrics,
        ..ServerConfig::loopback(1000.0, vec![("operator-7".into(), SECRET.to_vec())])
    };
    cfg.limits.per_address = 512;
    cfg.limits.handshake_ns = 2_000_000_000;
    let srv = Server::start(cfg).unwrap();
    std::thread::sleep(Duration::from_millis(100));
    let before = threads();
    let idle: Vec<TcpStream> = (0..400).map(|_| TcpStream::connect(srv.control_addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(300));
    let during = threads();
    println!("threads: {before} before, {during} with 400 idle connections");
    assert!(during <= before + 1, "{} threads more with 400 connections", during - before);
    let tls = Endpoint::tls(srv.control_addr, ClientTls::pinned(cert.as_bytes(), "localhost").unwrap());
    let answers = session(tls);
    assert!(matches!(answers[0], ServerMsg::Reconfigured { .. }));
    // Past the handshake timeout every idle connection is closed, and counted.
    let page = || http_get(srv.metrics_addr.unwrap(), b"GET /metrics HTTP/1.0\r\n\r\n");
    let deadline = Instant::now() + Duration::from_secs(10);
    while metric(&page(), "teleop_control_connections_closed_total{reason=\"no_join_in_time\"}") < 400.0
        && Instant::now() < deadline
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert_eq!(metric(&page(), "teleop_control_connections_closed_total{reason=\"no_join_in_time\"}"), 400.0);
    let mut closed = 0;
    for mut s in idle {
        s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
        // (A TLS alert may come first: what counts is the end.)
        let mut rest = Vec::new();
        let open = matches!(s.read_to_end(&mut rest), Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut));
        closed += usize::from(!open);
    }
    assert_eq!(closed, 400, "connections still open past the handshake timeout");
    srv.stop();
}

/// A peer that sends its request and then ends its side (`nc -N`, a TLS client's
/// close_notify) still gets its answer before the server closes: in plaintext and over TLS.
/// And a refusal at open (the address's cap) reaches a TLS client as a refusal inside TLS,
/// not as a failed handshake.
#[test]
fn a_peer_that_stops_sending_gets_its_answer_and_a_refusal_at_open_arrives_inside_tls() {
    use teleop_protocol::control::{self, ClientMsg};
    let _one = serialised();
    let hello = control::to_line(&ClientMsg::Hello {
        version: teleop_protocol::PROTOCOL_VERSION,
        credential_id: "operator-7".into(),
        nonce: control::hex(&[3u8; 16]),
    });
    let srv = server(None);
    let mut s = TcpStream::connect(srv.control_addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    s.write_all(hello.as_bytes()).unwrap();
    s.shutdown(std::net::Shutdown::Write).unwrap();
    let mut answer = String::new();
    s.read_to_string(&mut answer).expect("the server closes after answering");
    assert!(answer.starts_with("{\"type\":\"challenge\""), "{answer:?}");
    srv.stop();

    let (cert, id) = identity();
    let tls = ClientTls::pinned(cert.as_bytes(), "localhost").unwrap();
    let mut cfg =
        ServerConfig { tls: Some(id), ..ServerConfig::loopback(1000.0, vec![("operator-7".into(), SECRET.to_vec())]) };
    cfg.limits.per_address = 2;
    let srv = Server::start(cfg).unwrap();
    let held: Vec<Connection> = (0..2)
        .map(|_| {
            Connection::join(Endpoint::tls(srv.control_addr, tls.clone()), "operator-7", SECRET, request()).unwrap()
        })
        .collect();
    match Connection::join(Endpoint::tls(srv.control_addr, tls.clone()), "operator-7", SECRET, request()) {
        Err(JoinError::Refused { reason, .. }) => {
            assert!(reason.contains("control connections from this address already"), "{reason}")
        }
        other => panic!("not a refusal: {:?}", other.err()),
    }
    drop(held);
    srv.stop();
}
