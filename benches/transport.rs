//! The control channel's transport, measured: TLS 1.3 over TCP (rustls) and QUIC (quinn) beside
//! today's plaintext TCP line and a bare UDP echo, all in the same run, on loopback.
//!
//!     cargo run --release -p teleop-benches --features transport-eval --bin transport-eval -- [ROUND_TRIPS] [CONNECTS]
//!
//! (defaults 20000 and 200; with `--features transport-eval-tls` only the UDP, TCP and TLS cases
//! are built and run). Prints two Markdown tables for BENCHMARKS.md.
//!
//! Round trips, each end a thread of its own (the client is this thread):
//!
//! * bare UDP echo of a 200-byte datagram, blocking std sockets: the floor;
//! * the servo stream's shape over bare UDP — a 272-byte master sample up, a 480-byte server
//!   sample down — and the same with today's AES-256-GCM: each end opens what it receives and
//!   seals what it sends (`MasterSample` / `ServerSample` decode and encode);
//! * plaintext TCP line echo (a 200-byte line, TCP_NODELAY, blocking): today's control path;
//! * TLS 1.3 line echo over TCP: rustls `StreamOwned` over std `TcpStream`, blocking, TCP_NODELAY;
//! * QUIC line echo on one long-lived bidirectional stream (quinn);
//! * QUIC unreliable datagrams (quinn `send_datagram` / `read_datagram`): a 200-byte echo, and
//!   the servo stream's shape, 272 bytes up and 480 down.
//!
//! quinn runs on a current-thread tokio runtime at each end (the server's on a thread of its
//! own), so that every case has one thread per end. The cases run interleaved, in rounds, so that
//! a spell of CPU stolen by the host falls on all of them; each case has a warm-up first and a
//! time cap. A datagram not answered within 200 ms counts as lost.
//!
//! Set-up, each connect timed until its handshake is complete at the client, and until a first
//! line has been echoed on it: TCP connect, TCP connect + TLS 1.3 full handshake (no resumption:
//! the server sends no tickets and the client keeps none), QUIC connect (no 0-RTT). TLS and QUIC
//! each twice: with the provider's default key exchange groups, which rustls 0.23.49 settles on
//! secp384r1, and with X25519 alone. The server is idle between connects. One self-signed
//! ECDSA P-256 certificate (rcgen) at start; the same rustls provider (ring), TLS 1.3 only, for
//! TLS and QUIC.
//!
//! Loopback only; bounded in count and time (a watchdog ends the process after 15 minutes).

use anyhow::{ensure, Context, Result};
use rustls::pki_types::{CertificateDer, PrivateKeyDer, PrivatePkcs8KeyDer, ServerName};
use rustls::{ClientConfig, ClientConnection, RootCertStore, ServerConfig, ServerConnection, StreamOwned};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{Ipv4Addr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_benches::{master_sample, server_sample};
use teleop_protocol::{MasterSample, ServerSample, SessionKey, MASTER_LEN, SERVER_LEN};

/// The control line's size, newline included (a `hello` or `challenge` line is of this order).
const LINE_LEN: usize = 200;
/// The bare echo's datagram size.
const DGRAM_LEN: usize = 200;
/// Round trips before each case's first measured one (connections warm, caches and branch
/// predictors too).
const WARMUP: usize = 2_000;
const CONNECT_WARMUP: usize = 10;
/// The measured round trips (and connects) of each case are split into this many rounds, the
/// cases taking turns.
const ROUNDS: usize = 20;
/// The most time one case may spend measuring, over all rounds.
const CASE_CAP: Duration = Duration::from_secs(20);
const DGRAM_TIMEOUT: Duration = Duration::from_millis(200);
const IO_TIMEOUT: Duration = Duration::from_secs(5);
/// The pause between two connects (not timed): the server is back waiting when the next comes.
const SETTLE: Duration = Duration::from_millis(2);
const WATCHDOG: Duration = Duration::from_secs(15 * 60);
const SERVER_NAME: &str = "localhost";

fn loopback() -> SocketAddr {
    SocketAddr::from((Ipv4Addr::LOCALHOST, 0))
}

/// A 200-byte JSON line with the sequence number in 16 hex digits at `SEQ_AT`.
fn control_line() -> Vec<u8> {
    let head = br#"{"type":"task","seq":"0000000000000000","pad":""#;
    let mut l = head.to_vec();
    l.resize(LINE_LEN - 3, b'x');
    l.extend_from_slice(b"\"}\n");
    l
}
const SEQ_AT: usize = 22;

fn stamp_line(l: &mut [u8], seq: u64) {
    for (i, b) in l[SEQ_AT..SEQ_AT + 16].iter_mut().enumerate() {
        *b = b"0123456789abcdef"[((seq >> (60 - 4 * i)) & 0xf) as usize];
    }
}

fn stamp(d: &mut [u8], seq: u64) {
    d[..8].copy_from_slice(&seq.to_le_bytes());
}

fn seq_of(d: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(d.get(..8)?.try_into().ok()?))
}

/// One way of making a round trip.
trait Case {
    fn name(&self) -> String;
    /// Up to `n` round trips, each one's time (µs) pushed to `out`, stopping at `deadline`;
    /// returns how many got no answer (datagrams only).
    fn run(&mut self, n: usize, out: &mut Vec<f64>, deadline: Instant) -> Result<usize>;
    /// What the case's transport counted, if it counts anything.
    fn note(&self) -> Option<String> {
        None
    }
}

/// `n` blocking round trips, `rt(seq)` answering whether its answer came.
fn timed(
    n: usize,
    seq: &mut u64,
    out: &mut Vec<f64>,
    deadline: Instant,
    mut rt: impl FnMut(u64) -> Result<bool>,
) -> Result<usize> {
    let mut lost = 0;
    for _ in 0..n {
        *seq += 1;
        let t0 = Instant::now();
        let answered = rt(*seq)?;
        let t1 = Instant::now();
        if answered {
            out.push((t1 - t0).as_secs_f64() * 1e6);
        } else {
            lost += 1;
        }
        if t1 >= deadline {
            break;
        }
    }
    Ok(lost)
}

// ---- UDP ----------------------------------------------------------------------------------

/// A blocking UDP echo thread: a datagram of `up` bytes is answered with `down` bytes that
/// begin with its first 8 (its sequence number); any other size is echoed whole.
fn udp_echo_server(up: usize, down: usize) -> Result<SocketAddr> {
    let sock = UdpSocket::bind(loopback())?;
    let addr = sock.local_addr()?;
    std::thread::spawn(move || {
        let (mut buf, mut reply) = (vec![0u8; 2048], vec![0u8; down]);
        while let Ok((n, from)) = sock.recv_from(&mut buf) {
            let out = if n == up && n >= 8 {
                reply[..8].copy_from_slice(&buf[..8]);
                &reply[..]
            } else {
                &buf[..n]
            };
            let _ = sock.send_to(out, from);
        }
    });
    Ok(addr)
}

/// A blocking UDP thread playing the server's end of the stream: opens each master sample and
/// answers it with a sealed server sample that echoes its sequence number.
fn udp_aead_server(key: SessionKey) -> Result<SocketAddr> {
    let sock = UdpSocket::bind(loopback())?;
    let addr = sock.local_addr()?;
    std::thread::spawn(move || {
        let (mut buf, mut out) = (vec![0u8; 2048], [0u8; SERVER_LEN]);
        let mut s = server_sample();
        while let Ok((n, from)) = sock.recv_from(&mut buf) {
            let Ok(m) = MasterSample::decode(&buf[..n], &key) else { continue };
            s.seq += 1;
            s.echo_seq = m.seq;
            s.echo_send_time_ns = m.send_time_ns;
            s.encode(&key, &mut out);
            let _ = sock.send_to(&out, from);
        }
    });
    Ok(addr)
}

fn udp_client(server: SocketAddr) -> Result<UdpSocket> {
    let sock = UdpSocket::bind(loopback())?;
    sock.connect(server)?;
    sock.set_read_timeout(Some(DGRAM_TIMEOUT))?;
    Ok(sock)
}

/// Waits for the answer to `seq` (earlier, late answers are skipped); false when none came.
fn udp_await(sock: &UdpSocket, buf: &mut [u8], mut is_answer: impl FnMut(&[u8]) -> bool) -> Result<bool> {
    loop {
        match sock.recv(buf) {
            Ok(n) if is_answer(&buf[..n]) => return Ok(true),
            Ok(_) => continue,
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {
                return Ok(false)
            }
            Err(e) => return Err(e.into()),
        }
    }
}

struct UdpEcho {
    name: String,
    sock: UdpSocket,
    up: Vec<u8>,
    down: usize,
    buf: Vec<u8>,
    seq: u64,
}

impl UdpEcho {
    fn new(name: &str, up: usize, down: usize) -> Result<Self> {
        let sock = udp_client(udp_echo_server(up, down)?)?;
        Ok(Self { name: name.into(), sock, up: vec![0x5a; up], down, buf: vec![0; 2048], seq: 0 })
    }
}

impl Case for UdpEcho {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn run(&mut self, n: usize, out: &mut Vec<f64>, deadline: Instant) -> Result<usize> {
        let Self { sock, up, down, buf, seq, .. } = self;
        timed(n, seq, out, deadline, |s| {
            stamp(up, s);
            sock.send(up)?;
            udp_await(sock, buf, |d| d.len() == *down && seq_of(d) == Some(s))
        })
    }
}

struct UdpAead {
    sock: UdpSocket,
    key: SessionKey,
    m: MasterSample,
    out: [u8; MASTER_LEN],
    buf: Vec<u8>,
    seq: u64,
}

impl UdpAead {
    fn new() -> Result<Self> {
        let key = [0x42; 32];
        let sock = udp_client(udp_aead_server(SessionKey::new(&key))?)?;
        let m = master_sample();
        Ok(Self { sock, key: SessionKey::new(&key), m, out: [0; MASTER_LEN], buf: vec![0; 2048], seq: 0 })
    }
}

impl Case for UdpAead {
    fn name(&self) -> String {
        format!("UDP + AES-256-GCM, today's stream: {MASTER_LEN} B sealed up, {SERVER_LEN} B sealed down, each opened")
    }
    fn run(&mut self, n: usize, out: &mut Vec<f64>, deadline: Instant) -> Result<usize> {
        let Self { sock, key, m, out: sealed, buf, seq } = self;
        timed(n, seq, out, deadline, |s| {
            m.seq = s;
            m.send_time_ns = s;
            m.encode(key, sealed);
            sock.send(&sealed[..])?;
            udp_await(sock, buf, |d| ServerSample::decode(d, key).is_ok_and(|r| r.echo_seq == s))
        })
    }
}

// ---- TCP and TLS over TCP -----------------------------------------------------------------

/// Echoes lines until the peer closes.
fn serve_lines<S: Read + Write>(s: S) -> std::io::Result<()> {
    let mut r = BufReader::new(s);
    let mut line = Vec::with_capacity(LINE_LEN);
    loop {
        line.clear();
        if r.read_until(b'\n', &mut line)? == 0 {
            return Ok(());
        }
        let s = r.get_mut();
        s.write_all(&line)?;
        s.flush()?;
    }
}

/// A blocking line-echo server thread taking one connection at a time, in TLS when `tls` is
/// given.
fn tcp_echo_server(tls: Option<Arc<ServerConfig>>) -> Result<SocketAddr> {
    let listener = TcpListener::bind(loopback())?;
    let addr = listener.local_addr()?;
    std::thread::spawn(move || {
        for sock in listener.incoming() {
            let Ok(sock) = sock else { continue };
            let _ = sock.set_nodelay(true);
            // A peer's error ends its connection only.
            let _ = match &tls {
                None => serve_lines(sock),
                Some(cfg) => match ServerConnection::new(cfg.clone()) {
                    Ok(conn) => serve_lines(StreamOwned::new(conn, sock)),
                    Err(_) => continue,
                },
            };
        }
    });
    Ok(addr)
}

fn tcp_connect(addr: SocketAddr) -> Result<TcpStream> {
    let sock = TcpStream::connect(addr)?;
    sock.set_nodelay(true)?;
    sock.set_read_timeout(Some(IO_TIMEOUT))?;
    Ok(sock)
}

/// The client's TLS 1.3 handshake on a connected socket, to completion.
fn tls_handshake(cfg: &Arc<ClientConfig>, mut sock: TcpStream) -> Result<StreamOwned<ClientConnection, TcpStream>> {
    let mut conn = ClientConnection::new(cfg.clone(), ServerName::try_from(SERVER_NAME)?)?;
    while conn.is_handshaking() {
        conn.complete_io(&mut sock)?;
    }
    Ok(StreamOwned::new(conn, sock))
}

/// One line written, its echo read back and checked.
fn line_round_trip<S: Read + Write>(r: &mut BufReader<S>, line: &[u8], got: &mut Vec<u8>) -> Result<()> {
    let s = r.get_mut();
    s.write_all(line)?;
    s.flush()?;
    got.clear();
    r.read_until(b'\n', got)?;
    ensure!(got[..] == line[..], "the echo is not the line sent");
    Ok(())
}

struct LineEcho<S: Read + Write> {
    name: String,
    r: BufReader<S>,
    line: Vec<u8>,
    got: Vec<u8>,
    seq: u64,
}

impl<S: Read + Write> LineEcho<S> {
    fn new(name: &str, s: S) -> Self {
        Self { name: name.into(), r: BufReader::new(s), line: control_line(), got: Vec::new(), seq: 0 }
    }
}

impl<S: Read + Write> Case for LineEcho<S> {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn run(&mut self, n: usize, out: &mut Vec<f64>, deadline: Instant) -> Result<usize> {
        let Self { r, line, got, seq, .. } = self;
        timed(n, seq, out, deadline, |s| {
            stamp_line(line, s);
            line_round_trip(r, line, got)?;
            Ok(true)
        })
    }
}

// ---- TLS configuration --------------------------------------------------------------------

struct Tls {
    server: Arc<ServerConfig>,
    client: Arc<ClientConfig>,
    /// How the key exchange group is chosen, for the rows' names.
    kx: &'static str,
}

/// A self-signed certificate for `localhost` (ECDSA P-256, rcgen's default).
fn certificate() -> Result<(CertificateDer<'static>, PrivatePkcs8KeyDer<'static>)> {
    let ck = rcgen::generate_simple_self_signed(vec![SERVER_NAME.to_string()])?;
    Ok((ck.cert.der().clone(), PrivatePkcs8KeyDer::from(ck.key_pair.serialize_der())))
}

/// A server that holds the certificate and a client that trusts it; TLS 1.3 only, ring, no
/// resumption. Key exchange: the provider's default groups, or X25519 alone, the same at both
/// ends. (A rustls 0.23.49 server ranks the groups itself, secp384r1 above X25519 whatever its
/// order: offered X25519 first, it answers with a HelloRetryRequest for secp384r1.)
fn tls_configs(cert: &CertificateDer<'static>, key: &PrivatePkcs8KeyDer<'static>, x25519_only: bool) -> Result<Tls> {
    // The provider the server will use. rustls deprecated it in 0.23.48 for its want of
    // post-quantum key exchange (X25519MLKEM768 comes with aws-lc-rs only).
    #[allow(deprecated)]
    let mut provider = rustls::crypto::ring::default_provider();
    if x25519_only {
        provider.kx_groups = vec![rustls::crypto::ring::kx_group::X25519];
    }
    let kx = if x25519_only { "X25519 only" } else { "default groups" };
    let provider = Arc::new(provider);
    let mut server = ServerConfig::builder_with_provider(provider.clone())
        .with_protocol_versions(&[&rustls::version::TLS13])?
        .with_no_client_auth()
        .with_single_cert(vec![cert.clone()], PrivateKeyDer::Pkcs8(key.clone_key()))?;
    server.send_tls13_tickets = 0;
    let mut roots = RootCertStore::empty();
    roots.add(cert.clone())?;
    let mut client = ClientConfig::builder_with_provider(provider)
        .with_protocol_versions(&[&rustls::version::TLS13])?
        .with_root_certificates(roots)
        .with_no_client_auth();
    client.resumption = rustls::client::Resumption::disabled();
    Ok(Tls { server: Arc::new(server), client: Arc::new(client), kx })
}

// ---- QUIC ---------------------------------------------------------------------------------

#[cfg(feature = "transport-eval")]
mod quic {
    use super::*;
    use anyhow::anyhow;
    use quinn::crypto::rustls::{QuicClientConfig, QuicServerConfig};
    use quinn::{Connection, Endpoint, RecvStream, SendStream};
    use tokio::runtime::Runtime;

    /// Long enough that a connection outlives the other cases' turns, during which its client
    /// end is not polled.
    const IDLE: Duration = Duration::from_secs(120);

    fn transport() -> Result<Arc<quinn::TransportConfig>> {
        let mut t = quinn::TransportConfig::default();
        t.max_idle_timeout(Some(IDLE.try_into()?));
        Ok(Arc::new(t))
    }

    pub(super) fn runtime() -> Result<Runtime> {
        Ok(tokio::runtime::Builder::new_current_thread().enable_all().build()?)
    }

    /// The server's end on a thread of its own with its own current-thread runtime: every
    /// connection echoes lines on each stream the client opens and answers datagrams as
    /// `udp_echo_server` does.
    pub(super) fn server(tls: &Tls) -> Result<SocketAddr> {
        let mut cfg = quinn::ServerConfig::with_crypto(Arc::new(QuicServerConfig::try_from(tls.server.clone())?));
        cfg.transport_config(transport()?);
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let rt = match runtime() {
                Ok(rt) => rt,
                Err(e) => return drop(tx.send(Err(e))),
            };
            rt.block_on(async move {
                let endpoint = match Endpoint::server(cfg, loopback()) {
                    Ok(e) => e,
                    Err(e) => return drop(tx.send(Err(e.into()))),
                };
                let _ = tx.send(endpoint.local_addr().map_err(Into::into));
                while let Some(incoming) = endpoint.accept().await {
                    tokio::spawn(async move {
                        if let Ok(conn) = incoming.await {
                            serve(conn).await;
                        }
                    });
                }
            });
        });
        rx.recv()?
    }

    async fn serve(conn: Connection) {
        let c = conn.clone();
        tokio::spawn(async move {
            while let Ok(d) = c.read_datagram().await {
                let reply = if d.len() == MASTER_LEN {
                    let mut r = vec![0u8; SERVER_LEN];
                    r[..8].copy_from_slice(&d[..8]);
                    r.into()
                } else {
                    d
                };
                if c.send_datagram(reply).is_err() {
                    break;
                }
            }
        });
        while let Ok((send, recv)) = conn.accept_bi().await {
            tokio::spawn(async move {
                let _ = serve_lines(send, recv).await;
            });
        }
    }

    async fn serve_lines(mut send: SendStream, mut recv: RecvStream) -> Result<()> {
        let (mut pending, mut buf) = (Vec::new(), vec![0u8; 4096]);
        while let Some(n) = recv.read(&mut buf).await? {
            pending.extend_from_slice(&buf[..n]);
            while let Some(end) = pending.iter().position(|&b| b == b'\n') {
                send.write_all(&pending[..=end]).await?;
                pending.drain(..=end);
            }
        }
        Ok(())
    }

    /// The client's end: an endpoint on `rt` (this thread's), trusting the server's certificate.
    pub(super) fn client(rt: &Runtime, tls: &Tls) -> Result<Endpoint> {
        let _in = rt.enter();
        let mut endpoint = Endpoint::client(loopback())?;
        let mut cfg = quinn::ClientConfig::new(Arc::new(QuicClientConfig::try_from(tls.client.clone())?));
        cfg.transport_config(transport()?);
        endpoint.set_default_client_config(cfg);
        Ok(endpoint)
    }

    pub(super) async fn connect(endpoint: &Endpoint, server: SocketAddr) -> Result<Connection> {
        Ok(endpoint.connect(server, SERVER_NAME)?.await?)
    }

    /// One line written on the stream, its echo read back and checked.
    pub(super) async fn line_round_trip(
        send: &mut SendStream,
        recv: &mut RecvStream,
        line: &[u8],
        got: &mut Vec<u8>,
    ) -> Result<()> {
        send.write_all(line).await?;
        got.clear();
        let mut buf = [0u8; LINE_LEN];
        while got.len() < line.len() {
            let n = recv.read(&mut buf[..line.len() - got.len()]).await?.ok_or_else(|| anyhow!("the stream ended"))?;
            got.extend_from_slice(&buf[..n]);
        }
        ensure!(got[..] == line[..], "the echo is not the line sent");
        Ok(())
    }

    /// What the client's end sent, per round trip (warm-up and set-up included).
    fn client_sent(conn: &Connection, round_trips: u64) -> String {
        let s = conn.stats();
        let per = |n: u64| n as f64 / round_trips.max(1) as f64;
        format!(
            "the client sent {:.2} UDP datagrams and received {:.2} per round trip; packets lost: {}",
            per(s.udp_tx.datagrams),
            per(s.udp_rx.datagrams),
            s.path.lost_packets
        )
    }

    pub(super) struct StreamEcho {
        rt: Arc<Runtime>,
        conn: Connection,
        send: SendStream,
        recv: RecvStream,
        line: Vec<u8>,
        got: Vec<u8>,
        seq: u64,
    }

    impl StreamEcho {
        pub(super) fn new(rt: Arc<Runtime>, endpoint: &Endpoint, server: SocketAddr) -> Result<Self> {
            let (conn, send, recv) = rt.block_on(async {
                let conn = connect(endpoint, server).await?;
                let (send, recv) = conn.open_bi().await?;
                anyhow::Ok((conn, send, recv))
            })?;
            Ok(Self { rt, conn, send, recv, line: control_line(), got: Vec::new(), seq: 0 })
        }
    }

    impl Case for StreamEcho {
        fn name(&self) -> String {
            format!("QUIC line echo, one bidirectional stream, {LINE_LEN} B")
        }
        fn note(&self) -> Option<String> {
            Some(client_sent(&self.conn, self.seq))
        }
        fn run(&mut self, n: usize, out: &mut Vec<f64>, deadline: Instant) -> Result<usize> {
            let Self { rt, send, recv, line, got, seq, .. } = self;
            rt.block_on(async {
                for _ in 0..n {
                    *seq += 1;
                    stamp_line(line, *seq);
                    let t0 = Instant::now();
                    line_round_trip(send, recv, line, got).await?;
                    let t1 = Instant::now();
                    out.push((t1 - t0).as_secs_f64() * 1e6);
                    if t1 >= deadline {
                        break;
                    }
                }
                anyhow::Ok(0)
            })
        }
    }

    pub(super) struct DatagramEcho {
        name: String,
        rt: Arc<Runtime>,
        conn: Connection,
        up: Vec<u8>,
        down: usize,
        seq: u64,
    }

    impl DatagramEcho {
        pub(super) fn new(
            name: &str,
            rt: Arc<Runtime>,
            endpoint: &Endpoint,
            server: SocketAddr,
            up: usize,
            down: usize,
        ) -> Result<Self> {
            let conn = rt.block_on(connect(endpoint, server))?;
            let max = conn.max_datagram_size().ok_or_else(|| anyhow!("the peer takes no datagrams"))?;
            ensure!(up <= max, "a {up}-byte datagram is over the path's {max}");
            Ok(Self { name: name.into(), rt, conn, up: vec![0x5a; up], down, seq: 0 })
        }
    }

    impl Case for DatagramEcho {
        fn name(&self) -> String {
            self.name.clone()
        }
        fn note(&self) -> Option<String> {
            Some(client_sent(&self.conn, self.seq))
        }
        fn run(&mut self, n: usize, out: &mut Vec<f64>, deadline: Instant) -> Result<usize> {
            let Self { rt, conn, up, down, seq, .. } = self;
            rt.block_on(async {
                let mut lost = 0;
                for _ in 0..n {
                    *seq += 1;
                    stamp(up, *seq);
                    let t0 = Instant::now();
                    conn.send_datagram(up.clone().into())?;
                    let answered = loop {
                        match tokio::time::timeout(DGRAM_TIMEOUT, conn.read_datagram()).await {
                            Err(_) => break false,
                            Ok(d) => {
                                let d = d?;
                                if d.len() == *down && seq_of(&d) == Some(*seq) {
                                    break true;
                                }
                            }
                        }
                    };
                    let t1 = Instant::now();
                    if answered {
                        out.push((t1 - t0).as_secs_f64() * 1e6);
                    } else {
                        lost += 1;
                    }
                    if t1 >= deadline {
                        break;
                    }
                }
                anyhow::Ok(lost)
            })
        }
    }
}

// ---- set-up -------------------------------------------------------------------------------

/// One way of setting up a control connection: each connect timed to its handshake's end
/// (`setup`) and to a first line echoed on it (`first`).
trait Setup {
    fn name(&self) -> String;
    fn connect(&mut self, setup: &mut Vec<f64>, first: &mut Vec<f64>) -> Result<()>;
}

/// The key exchange group negotiated, and whether the server asked for another key share.
fn negotiated_group(c: &ClientConnection) -> Option<String> {
    let group = c.negotiated_key_exchange_group()?.name();
    let retried = matches!(c.handshake_kind(), Some(rustls::HandshakeKind::FullWithHelloRetryRequest));
    Some(format!("{group:?}{}", if retried { " after a HelloRetryRequest" } else { "" }))
}

fn us(d: Duration) -> f64 {
    d.as_secs_f64() * 1e6
}

struct TcpSetup {
    server: SocketAddr,
    line: Vec<u8>,
}

impl Setup for TcpSetup {
    fn name(&self) -> String {
        "TCP connect".into()
    }
    fn connect(&mut self, setup: &mut Vec<f64>, first: &mut Vec<f64>) -> Result<()> {
        let mut got = Vec::new();
        let t0 = Instant::now();
        let sock = tcp_connect(self.server)?;
        let t1 = Instant::now();
        let mut r = BufReader::new(sock);
        line_round_trip(&mut r, &self.line, &mut got)?;
        let t2 = Instant::now();
        setup.push(us(t1 - t0));
        first.push(us(t2 - t0));
        drop(r);
        std::thread::sleep(SETTLE);
        Ok(())
    }
}

struct TlsSetup {
    server: SocketAddr,
    cfg: Arc<ClientConfig>,
    kx: &'static str,
    /// The key exchange group the handshakes negotiated.
    group: Option<String>,
    line: Vec<u8>,
}

impl TlsSetup {
    fn new(tls: &Tls) -> Result<Self> {
        let server = tcp_echo_server(Some(tls.server.clone()))?;
        Ok(Self { server, cfg: tls.client.clone(), kx: tls.kx, group: None, line: control_line() })
    }
}

impl Setup for TlsSetup {
    fn name(&self) -> String {
        format!(
            "TCP connect + TLS 1.3 full handshake, key exchange {} (negotiated {})",
            self.kx,
            self.group.as_deref().unwrap_or("?")
        )
    }
    fn connect(&mut self, setup: &mut Vec<f64>, first: &mut Vec<f64>) -> Result<()> {
        let mut got = Vec::new();
        let t0 = Instant::now();
        let s = tls_handshake(&self.cfg, tcp_connect(self.server)?)?;
        let t1 = Instant::now();
        self.group = negotiated_group(&s.conn);
        let mut r = BufReader::new(s);
        line_round_trip(&mut r, &self.line, &mut got)?;
        let t2 = Instant::now();
        setup.push(us(t1 - t0));
        first.push(us(t2 - t0));
        let s = r.get_mut();
        s.conn.send_close_notify();
        s.flush()?;
        drop(r);
        std::thread::sleep(SETTLE);
        Ok(())
    }
}

#[cfg(feature = "transport-eval")]
struct QuicSetup {
    rt: Arc<tokio::runtime::Runtime>,
    endpoint: quinn::Endpoint,
    server: SocketAddr,
    kx: &'static str,
    line: Vec<u8>,
}

#[cfg(feature = "transport-eval")]
impl QuicSetup {
    /// A server of its own and a client endpoint of its own, reused for every connect.
    fn new(rt: Arc<tokio::runtime::Runtime>, tls: &Tls) -> Result<Self> {
        let (server, endpoint) = (quic::server(tls)?, quic::client(&rt, tls)?);
        Ok(Self { rt, endpoint, server, kx: tls.kx, line: control_line() })
    }
}

#[cfg(feature = "transport-eval")]
impl Setup for QuicSetup {
    fn name(&self) -> String {
        format!("QUIC connect, handshake complete, key exchange {}", self.kx)
    }
    fn connect(&mut self, setup: &mut Vec<f64>, first: &mut Vec<f64>) -> Result<()> {
        let Self { rt, endpoint, server, line, .. } = self;
        rt.block_on(async {
            let mut got = Vec::new();
            let t0 = Instant::now();
            let conn = quic::connect(endpoint, *server).await?;
            let t1 = Instant::now();
            let (mut send, mut recv) = conn.open_bi().await?;
            quic::line_round_trip(&mut send, &mut recv, line, &mut got).await?;
            let t2 = Instant::now();
            setup.push(us(t1 - t0));
            first.push(us(t2 - t0));
            conn.close(0u32.into(), b"done");
            tokio::time::sleep(SETTLE).await;
            anyhow::Ok(())
        })
    }
}

// ---- figures ------------------------------------------------------------------------------

struct Figures {
    p50: f64,
    p90: f64,
    p99: f64,
    max: f64,
}

/// Nearest-rank percentiles.
fn figures(v: &mut [f64]) -> Figures {
    v.sort_by(f64::total_cmp);
    let at = |p: f64| v[((p * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    Figures { p50: at(0.50), p90: at(0.90), p99: at(0.99), max: v[v.len() - 1] }
}

struct Measured {
    case: Box<dyn Case>,
    /// The row, if any, this one is read against.
    baseline: Option<usize>,
    rtt: Vec<f64>,
    lost: usize,
    spent: Duration,
}

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let round_trips: usize = args.get(1).map_or(Ok(20_000), |s| s.parse()).context("ROUND_TRIPS")?;
    let connects: usize = args.get(2).map_or(Ok(200), |s| s.parse()).context("CONNECTS")?;
    ensure!(round_trips >= ROUNDS && connects >= ROUNDS, "at least {ROUNDS} round trips and connects");
    std::thread::spawn(|| {
        std::thread::sleep(WATCHDOG);
        eprintln!("transport-eval: still running after {WATCHDOG:?}: stopped");
        std::process::exit(2);
    });

    let (cert, key) = certificate()?;
    // Round trips do not depend on the key exchange: they use X25519.
    let (tls, tls_default) = (tls_configs(&cert, &key, true)?, tls_configs(&cert, &key, false)?);
    let tls_stream = tls_handshake(&tls.client, tcp_connect(tcp_echo_server(Some(tls.server.clone()))?)?)?;
    let suite = tls_stream.conn.negotiated_cipher_suite().map(|s| format!("{:?}", s.suite()));
    let group = negotiated_group(&tls_stream.conn);

    // The rows, and the row each is read against.
    let mut rows: Vec<Measured> = Vec::new();
    let mut add = |case: Box<dyn Case>, baseline: Option<usize>| {
        rows.push(Measured { case, baseline, rtt: Vec::with_capacity(round_trips), lost: 0, spent: Duration::ZERO });
        rows.len() - 1
    };
    let udp =
        add(Box::new(UdpEcho::new(&format!("bare UDP echo, {DGRAM_LEN} B (the floor)"), DGRAM_LEN, DGRAM_LEN)?), None);
    let udp_stream = add(
        Box::new(UdpEcho::new(
            &format!("bare UDP, the stream's sizes: {MASTER_LEN} B up, {SERVER_LEN} B down"),
            MASTER_LEN,
            SERVER_LEN,
        )?),
        Some(udp),
    );
    // The QUIC datagrams are read against it.
    #[cfg_attr(not(feature = "transport-eval"), allow(unused_variables))]
    let aead = add(Box::new(UdpAead::new()?), Some(udp_stream));
    let tcp = add(
        Box::new(LineEcho::new(
            &format!("plaintext TCP line echo, {LINE_LEN} B (today's control path)"),
            tcp_connect(tcp_echo_server(None)?)?,
        )),
        Some(udp),
    );
    add(Box::new(LineEcho::new(&format!("TLS 1.3 over TCP line echo, {LINE_LEN} B (rustls)"), tls_stream)), Some(tcp));

    let mut setups: Vec<Box<dyn Setup>> = vec![
        Box::new(TcpSetup { server: tcp_echo_server(None)?, line: control_line() }),
        Box::new(TlsSetup::new(&tls_default)?),
        Box::new(TlsSetup::new(&tls)?),
    ];

    #[cfg(feature = "transport-eval")]
    {
        let rt = Arc::new(quic::runtime()?);
        let server = quic::server(&tls)?;
        let endpoint = quic::client(&rt, &tls)?;
        add(Box::new(quic::StreamEcho::new(rt.clone(), &endpoint, server)?), Some(tcp));
        add(
            Box::new(quic::DatagramEcho::new(
                &format!("QUIC datagram echo, {DGRAM_LEN} B"),
                rt.clone(),
                &endpoint,
                server,
                DGRAM_LEN,
                DGRAM_LEN,
            )?),
            Some(udp),
        );
        add(
            Box::new(quic::DatagramEcho::new(
                &format!("QUIC datagrams, the stream's sizes: {MASTER_LEN} B up, {SERVER_LEN} B down"),
                rt.clone(),
                &endpoint,
                server,
                MASTER_LEN,
                SERVER_LEN,
            )?),
            Some(aead),
        );
        setups.push(Box::new(QuicSetup::new(rt.clone(), &tls_default)?));
        setups.push(Box::new(QuicSetup::new(rt, &tls)?));
    }

    // Round trips: a warm-up each, then the cases take turns.
    let mut scratch = Vec::new();
    for row in rows.iter_mut() {
        row.case
            .run(WARMUP, &mut scratch, Instant::now() + CASE_CAP)
            .with_context(|| format!("warm-up: {}", row.case.name()))?;
    }
    for round in 0..ROUNDS {
        let n = round_trips / ROUNDS + usize::from(round < round_trips % ROUNDS);
        for row in rows.iter_mut() {
            let Some(left) = CASE_CAP.checked_sub(row.spent) else { continue };
            let t0 = Instant::now();
            row.lost += row.case.run(n, &mut row.rtt, t0 + left).with_context(|| row.case.name())?;
            row.spent += t0.elapsed();
        }
    }

    // Set-up: a warm-up each, then the same turns.
    let mut timed_setups: Vec<(Vec<f64>, Vec<f64>, Duration)> =
        setups.iter().map(|_| (Vec::new(), Vec::new(), Duration::ZERO)).collect();
    for s in setups.iter_mut() {
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for _ in 0..CONNECT_WARMUP {
            s.connect(&mut a, &mut b).with_context(|| format!("warm-up: {}", s.name()))?;
        }
    }
    for round in 0..ROUNDS {
        let n = connects / ROUNDS + usize::from(round < connects % ROUNDS);
        for (s, (setup, first, spent)) in setups.iter_mut().zip(timed_setups.iter_mut()) {
            let t0 = Instant::now();
            for _ in 0..n {
                if *spent + t0.elapsed() >= CASE_CAP {
                    break;
                }
                s.connect(setup, first).with_context(|| s.name())?;
            }
            *spent += t0.elapsed();
        }
    }

    println!(
        "Loopback 127.0.0.1, {} CPUs; {round_trips} round trips per case after {WARMUP} of warm-up, in {ROUNDS} interleaved rounds, \
         at most {CASE_CAP:?} per case; one thread per end (quinn: a current-thread tokio runtime per end). \
         TLS and QUIC: rustls with ring, TLS 1.3 only, self-signed ECDSA P-256 certificate; \
         the round trips' TLS negotiated {} with {}.",
        std::thread::available_parallelism().map_or(0, |n| n.get()),
        suite.unwrap_or_else(|| "?".into()),
        group.unwrap_or_else(|| "?".into()),
    );
    println!();
    println!("| round trip | n | lost | p50 | p90 | p99 | max (µs) | baseline | p50 − baseline p50 (µs) | p99 ÷ baseline p99 |");
    println!("|---|---:|---:|---:|---:|---:|---:|---|---:|---:|");
    let mut figs: Vec<Option<Figures>> = Vec::new();
    for row in rows.iter_mut() {
        figs.push((!row.rtt.is_empty()).then(|| figures(&mut row.rtt)));
    }
    for (i, row) in rows.iter().enumerate() {
        let name = row.case.name();
        let Some(f) = &figs[i] else {
            println!("| {name} | 0 | {} | — | — | — | — | | | |", row.lost);
            continue;
        };
        let (base, d50, r99) = match row.baseline.and_then(|b| figs[b].as_ref().map(|bf| (b, bf))) {
            Some((b, bf)) => {
                (format!("row {}", b + 1), format!("{:+.1}", f.p50 - bf.p50), format!("{:.2}×", f.p99 / bf.p99))
            }
            None => ("—".into(), "—".into(), "—".into()),
        };
        println!(
            "| {}. {name} | {} | {} | {:.1} | {:.1} | {:.1} | {:.1} | {base} | {d50} | {r99} |",
            i + 1,
            row.rtt.len(),
            row.lost,
            f.p50,
            f.p90,
            f.p99,
            f.max
        );
    }
    let notes: Vec<String> = rows
        .iter()
        .enumerate()
        .filter_map(|(i, row)| Some(format!("* Row {}: {}.", i + 1, row.case.note()?)))
        .collect();
    if !notes.is_empty() {
        println!();
        println!("{}", notes.join("\n"));
    }
    println!();
    println!("{connects} connects per case after {CONNECT_WARMUP} of warm-up, in {ROUNDS} interleaved rounds; the server idle between connects.");
    println!();
    println!("| set-up | n | to handshake complete p50 | p90 | p99 | max (µs) | to first line echoed p50 | p99 (µs) |");
    println!("|---|---:|---:|---:|---:|---:|---:|---:|");
    for (s, (setup, first, _)) in setups.iter().zip(timed_setups.iter_mut()) {
        if setup.is_empty() {
            println!("| {} | 0 | — | — | — | — | — | — |", s.name());
            continue;
        }
        let n = setup.len();
        let (a, b) = (figures(setup), figures(first));
        println!(
            "| {} | {n} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} |",
            s.name(),
            a.p50,
            a.p90,
            a.p99,
            a.max,
            b.p50,
            b.p99
        );
    }
    Ok(())
}
