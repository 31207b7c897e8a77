//! The `teleop-client` binary as its users run it: its help, its exit codes and messages, and
//! what it shows of sessions on an in-process server on loopback. Every wait is bounded.

use std::io::{BufRead, BufReader, Read};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};
use teleop_client::{Connection, SimMaster};
use teleop_protocol::control::{ScenarioRequest, ServerMsg};
use teleop_protocol::shm::{device_buttons, DeviceForceMsg, DeviceStateMsg};
use teleop_server::serve::{Server, ServerConfig};

const CREDENTIAL: &str = "demo:demo-secret";

/// Plays a server's side of the credential handshake for `demo:demo-secret` on a stand-in
/// server's connection: the request line that follows, and the signature its reply carries.
fn stand_in_handshake(conn: &std::net::TcpStream) -> (String, String) {
    use std::io::Write;
    use teleop_protocol::control::{self, ClientMsg};
    use teleop_protocol::handshake::{parse_hex, Kdf, Verifier};
    let mut r = BufReader::new(conn.try_clone().unwrap());
    let mut hello = String::new();
    r.read_line(&mut hello).unwrap();
    let Ok(ClientMsg::Hello { credential_id, nonce, .. }) = control::parse_client(hello.trim_end()) else {
        panic!("not a hello: {hello}")
    };
    let (cn, sn) = (parse_hex(&nonce).unwrap(), [5u8; 16]);
    let v = Verifier::derive(b"demo-secret", [6; 16], Kdf::DEFAULT).unwrap();
    let challenge = ServerMsg::Challenge { nonce: control::hex(&sn), salt: control::hex(&v.salt), kdf: v.kdf };
    (&*conn).write_all(control::to_line(&challenge).as_bytes()).unwrap();
    let mut request = String::new();
    r.read_line(&mut request).unwrap();
    (request, control::hex(&v.signature(&credential_id, &cn, &sn)))
}

/// A server for two operators, `demo` and `other`, and a trainer, `coach`.
fn with_roles() -> Server {
    let credentials = ["demo:demo-secret", "trainer@coach:coach-secret", "other:other-secret"];
    let credentials: Vec<_> = credentials.iter().map(|c| c.parse().unwrap()).collect();
    Server::start(ServerConfig::loopback(1000.0, Vec::new()).with_credentials(&credentials)).unwrap()
}

fn server() -> Server {
    Server::start(ServerConfig::loopback(1000.0, vec![("demo".into(), b"demo-secret".to_vec())])).expect("a server")
}

fn client(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_teleop-client"));
    c.args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::piped());
    c
}

/// A finished run: its status, stdout, stderr, and how long it took.
struct Ran {
    status: ExitStatus,
    out: String,
    err: String,
    took: Duration,
}

impl Ran {
    fn code(&self) -> Option<i32> {
        self.status.code()
    }
}

/// Reads a child's pipe to its end on a thread of its own, so that neither pipe fills.
fn drain(pipe: impl Read + Send + 'static) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut text = String::new();
        let _ = BufReader::new(pipe).read_to_string(&mut text);
        text
    })
}

/// Waits at most `limit` for `child`; one that overstays is killed and fails the test.
fn wait(mut child: Child, limit: Duration) -> ExitStatus {
    let give_up = Instant::now() + limit;
    loop {
        if let Some(status) = child.try_wait().expect("the child's status") {
            return status;
        }
        if Instant::now() >= give_up {
            let _ = child.kill();
            let _ = child.wait();
            panic!("teleop-client still running after {limit:?}");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn run(args: &[&str], limit: Duration) -> Ran {
    let begun = Instant::now();
    let mut child = client(args).spawn().expect("teleop-client starts");
    let (out, err) = (drain(child.stdout.take().unwrap()), drain(child.stderr.take().unwrap()));
    let status = wait(child, limit);
    let took = begun.elapsed();
    Ran { status, out: out.join().unwrap(), err: err.join().unwrap(), took }
}

/// A child whose stdout is read line by line as it comes.
struct Live {
    child: Option<Child>,
    lines: mpsc::Receiver<String>,
    err: Option<std::thread::JoinHandle<String>>,
    seen: Vec<String>,
}

impl Live {
    fn start(args: &[&str]) -> Self {
        let mut child = client(args).spawn().expect("teleop-client starts");
        let out = child.stdout.take().unwrap();
        let err = drain(child.stderr.take().unwrap());
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        Self { child: Some(child), lines, err: Some(err), seen: Vec::new() }
    }

    /// The first line (from now on) that satisfies `want`, waiting at most `limit`.
    fn line_where(&mut self, limit: Duration, want: impl Fn(&str) -> bool) -> String {
        let give_up = Instant::now() + limit;
        loop {
            let left = give_up.saturating_duration_since(Instant::now());
            match self.lines.recv_timeout(left) {
                Ok(line) => {
                    self.seen.push(line.clone());
                    if want(&line) {
                        return line;
                    }
                }
                Err(_) => panic!("no such line within {limit:?}; seen:\n{}", self.seen.join("\n")),
            }
        }
    }

    /// Sends `signal` to the child (as Ctrl-C sends SIGINT).
    fn signal(&self, signal: libc::c_int) {
        let pid = self.child.as_ref().expect("running").id() as libc::pid_t;
        // SAFETY: kill(2) on the pid of a child this test started and has not reaped.
        assert_eq!(unsafe { libc::kill(pid, signal) }, 0, "kill {pid}");
    }

    fn finish(mut self, limit: Duration) -> Ran {
        let begun = Instant::now();
        let status = wait(self.child.take().unwrap(), limit);
        let took = begun.elapsed();
        let mut out = self.seen.join("\n");
        for line in self.lines.try_iter() {
            out.push('\n');
            out.push_str(&line);
        }
        Ran { status, out, err: self.err.take().unwrap().join().unwrap(), took }
    }
}

impl Drop for Live {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// The number after `label` in `text` (e.g. "travelled" in "… the hand travelled 314.05 mm").
fn number_after(text: &str, label: &str) -> f64 {
    let at = text.find(label).unwrap_or_else(|| panic!("no {label:?} in:\n{text}")) + label.len();
    let rest = text[at..].trim_start();
    let end = rest.find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-')).unwrap_or(rest.len());
    rest[..end].parse().unwrap_or_else(|e| panic!("{label:?} followed by {rest:?}: {e}"))
}

const QUICK: Duration = Duration::from_secs(30);

/// For runs that are not about noticing a dead server: a machine shared with other work may
/// starve the in-process server's servo thread for a second or more.
const PATIENT: [&str; 2] = ["--lost-after", "10"];

#[test]
fn help_lists_the_commands_the_exit_codes_and_the_round_trips() {
    let r = run(&["--help"], QUICK);
    assert_eq!(r.code(), Some(0), "{}", r.err);
    for command in ["run", "observe", "task", "latency", "proxy", "device-sim"] {
        assert!(r.out.lines().any(|l| l.trim_start().starts_with(command)), "{command} is not listed:\n{}", r.out);
    }
    assert!(!r.out.contains("latency-worker"), "the worker role is for the binary itself:\n{}", r.out);
    for code in [
        "0  success",
        "2  usage error",
        "3  the server refused",
        "4  the server cannot be reached",
        "5  the session was lost",
    ] {
        assert!(r.out.contains(code), "exit code {code:?} is not explained:\n{}", r.out);
    }
    assert!(
        r.out.contains("total RTT  a master sample sent") && r.out.contains("net RTT    total RTT minus"),
        "{}",
        r.out
    );
    let r = run(&["run", "--help"], QUICK);
    assert_eq!(r.code(), Some(0));
    assert!(r.out.contains("[default: 127.0.0.1:7700]") && r.out.contains("[default: umif-assist]"), "{}", r.out);
}

#[test]
fn version_is_the_crates() {
    let r = run(&["--version"], QUICK);
    assert_eq!(r.code(), Some(0));
    assert_eq!(r.out, format!("teleop-client {}\n", env!("CARGO_PKG_VERSION")));
}

#[test]
fn usage_errors_exit_2_with_what_is_wrong() {
    let r = run(&["run", "--credential", CREDENTIAL, "--bogus"], QUICK);
    assert_eq!(r.code(), Some(2));
    assert!(r.err.contains("unexpected argument '--bogus'"), "{}", r.err);
    let r = run(&["run"], QUICK);
    assert_eq!(r.code(), Some(2));
    assert!(r.err.contains("--credential <ID:SECRET>"), "{}", r.err);
    let r = run(&["run", "--credential", CREDENTIAL, "--server", "localhost"], QUICK);
    assert_eq!(r.code(), Some(2));
    assert!(r.err.contains("expected HOST:PORT"), "{}", r.err);
    let r = run(&["latency", "--credential", CREDENTIAL, "--clients", "2", "--processes", "3"], QUICK);
    assert_eq!(r.code(), Some(2));
    assert!(r.err.contains("at most one process per client"), "{}", r.err);
}

#[test]
fn a_wrong_secret_and_an_unknown_id_are_refused_alike_with_the_servers_reason_and_field() {
    let srv = server();
    let addr = srv.control_addr.to_string();
    let r = run(&["run", "--server", &addr, "--credential", "demo:not-the-secret", "--duration", "1"], QUICK);
    assert_eq!(r.code(), Some(3), "{}", r.err);
    assert_eq!(r.err, format!("error: {addr} refused: the credential or its proof is not valid (field proof)\n"));
    // An unknown id: the same words, so that the refusal does not tell which ids exist.
    let r = run(&["observe", "--server", &addr, "--credential", "nobody:demo-secret", "--session", "1"], QUICK);
    assert_eq!(r.code(), Some(3), "{}", r.err);
    assert_eq!(r.err, format!("error: {addr} refused: the credential or its proof is not valid (field proof)\n"));
    srv.stop();
}

#[test]
fn nobody_listening_and_no_such_host_are_unreachable_and_named() {
    // A port that was just free: nobody listens there.
    let port = std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port();
    let addr = format!("127.0.0.1:{port}");
    let r = run(&["run", "--server", &addr, "--credential", CREDENTIAL], QUICK);
    assert_eq!(r.code(), Some(4), "{}", r.err);
    assert!(r.err.starts_with(&format!("error: cannot connect to {addr}: ")), "{}", r.err);
    assert_eq!(r.err.matches("cannot").count(), 1, "said twice: {}", r.err);
    assert!(r.took < Duration::from_secs(10), "took {:?}", r.took);
    // `.invalid` never resolves (RFC 6761).
    let r = run(&["run", "--server", "nosuch.invalid:7700", "--credential", CREDENTIAL], QUICK);
    assert_eq!(r.code(), Some(4), "{}", r.err);
    assert!(r.err.starts_with("error: cannot resolve the server address nosuch.invalid:7700"), "{}", r.err);
}

#[test]
fn a_missing_scenario_file_is_reported_as_a_missing_file() {
    let r = run(&["run", "--credential", CREDENTIAL, "--scenario", "no/such/scenario.toml"], QUICK);
    assert_eq!(r.code(), Some(1), "{}", r.err);
    assert_eq!(r.err, "error: no/such/scenario.toml: no such scenario file\n");
    let r = run(&["run", "--credential", CREDENTIAL, "--scenario", "umif-asist"], QUICK);
    assert_eq!(r.code(), Some(1));
    assert!(r.err.contains("no scenario file or built-in scenario named \"umif-asist\""), "{}", r.err);
}

/// Joins by host name, streams for a second at the server's rate and reports the round trips
/// by their names.
#[test]
fn a_host_name_reaches_the_server_and_the_figures_name_their_round_trip() {
    let srv = server();
    let addr = format!("localhost:{}", srv.control_addr.port());
    let args = ["run", "--server", &addr, "--credential", CREDENTIAL, "--duration", "1.5", PATIENT[0], PATIENT[1]];
    let r = run(&args, QUICK);
    srv.stop();
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    assert!(r.out.starts_with("joined session "), "{}", r.out);
    let done = r.out.lines().find(|l| l.starts_with("done: ")).unwrap_or_else(|| panic!("no summary:\n{}", r.out));
    assert_eq!(number_after(done, "done:"), 1500.0, "{done}");
    let received = number_after(done, "sent,");
    assert!(received > 0.0, "no server sample for 1500 master samples: {done}");
    // Rounded for people: µs to a tenth.
    let total = number_after(done, "total RTT p50");
    let net = number_after(done, "net RTT p50");
    assert!(0.0 < net && net < total, "net RTT {net} µs, total RTT {total} µs: {done}");
    let p50 = done.split("total RTT p50 ").nth(1).unwrap().split(' ').next().unwrap();
    assert_eq!(p50.split('.').nth(1).map(str::len), Some(1), "{p50}");
}

/// A trainee's hand, built from the scenario, pushes the served session's master round its
/// circle; nobody is at umif-assist's handle.
#[test]
fn a_trainees_hand_travels_and_umif_assists_stays_off_the_handle() {
    let srv = server();
    let addr = srv.control_addr.to_string();
    let trainee = ["run", "--server", &addr, "--credential", CREDENTIAL, "--duration", "3", PATIENT[0], PATIENT[1]];
    let r = run(&[&trainee[..], &["--scenario", "umif-trainee-assist"]].concat(), QUICK);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    let master = r.out.lines().find(|l| l.starts_with("master: ")).unwrap_or_else(|| panic!("{}", r.out));
    // The hand goes round a 0.1 m circle in 6 s: 2π · 100 mm · 3 s / 6 s = 314.16 mm.
    let hand = number_after(master, "the hand travelled");
    assert!((hand - 314.16).abs() < 5.0, "the hand travelled {hand} mm: {master}");
    let push = number_after(master, "‖F_H‖ max");
    assert!(push > 0.1, "the hand pushed {push} N at most: {master}");
    let r = run(&[&trainee[..], &["--scenario", "umif-assist"]].concat(), QUICK);
    srv.stop();
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    let master = r.out.lines().find(|l| l.starts_with("master: ")).unwrap_or_else(|| panic!("{}", r.out));
    assert!(master.ends_with("no hand on it (hands off)"), "{master}");
    let pushes: Vec<f64> =
        r.out.lines().filter(|l| l.contains("‖F_H‖")).map(|l| number_after(l, "‖F_H‖ max")).collect();
    assert!(!pushes.is_empty() && pushes.iter().all(|&f| f == 0.0), "umif-assist's F_H: {pushes:?}");
    // The assist alone moves the handle (the rendered force pulls it toward the circle).
    assert!(number_after(master, "the handle travelled") > 1.0, "{master}");
}

/// `run` with a 3-D scenario streams the scenario's simulated desk device to the server (dim 3)
/// and reports the coordination the server's samples showed: under 1 mm for UMIF on loopback.
/// A device that is not the simulated one is refused before joining, saying what to use.
#[test]
fn run_with_a_3d_scenario_is_the_master_of_a_3d_session() {
    let srv = server();
    let addr = srv.control_addr.to_string();
    let args = ["run", "--server", &addr, "--credential", CREDENTIAL, PATIENT[0], PATIENT[1], "--scenario"];
    let r = run(&[&args[..], &["umif-3d-circle", "--duration", "4"]].concat(), QUICK);
    srv.stop();
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    assert!(r.out.contains("joined 3-D session") && r.out.contains("UMIF with a Touch3 master"), "{}", r.out);
    let line = r.out.lines().find(|l| l.starts_with("coordination")).unwrap_or_else(|| panic!("{}", r.out));
    let e12 = number_after(line, "max");
    assert!(e12 > 0.0 && e12 < 1.0, "‖e12‖ max {e12} mm over the last quarter: {line}");
    assert!(number_after(r.out.lines().find(|l| l.starts_with("done")).unwrap(), "done:") > 3000.0, "{}", r.out);
    let r = run(&["run", "--credential", CREDENTIAL, "--scenario", "umif-3d-circle", "--device", "gamepad"], QUICK);
    assert_eq!(r.code(), Some(2), "{}\n{}", r.out, r.err);
    assert!(r.err.contains("--device sim"), "{}", r.err);
}

/// The server going away while the client streams: exit 5, soon, naming the server.
#[test]
fn a_dead_server_loses_the_session_with_exit_5() {
    let srv = server();
    let addr = srv.control_addr.to_string();
    // Patient: what is noticed is the server's going, not a silence.
    let run = ["run", "--server", &addr, "--credential", CREDENTIAL, "--duration", "30", PATIENT[0], PATIENT[1]];
    let mut live = Live::start(&run);
    live.line_where(QUICK, |l| l.starts_with("t ") && l.contains("running"));
    srv.stop();
    let r = live.finish(Duration::from_secs(10));
    assert_eq!(r.code(), Some(5), "{}\n{}", r.out, r.err);
    assert!(r.took < Duration::from_secs(5), "noticed after {:?}", r.took);
    assert!(r.err.starts_with("error: ") && r.err.contains(&addr), "{}", r.err);
    assert!(!r.out.contains("done:"), "a lost session is no finished run:\n{}", r.out);
}

/// A server that answers the join and then says nothing (a hung process, a link cut without a
/// word): after --lost-after the session is lost, exit 5, naming the server.
#[test]
fn a_silent_server_loses_the_session_after_lost_after() {
    use std::io::Write;
    let control = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    // Takes the master's samples and answers none (no ICMP error either).
    let stream = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let addr = control.local_addr().unwrap().to_string();
    let udp_port = stream.local_addr().unwrap().port();
    let stand_in = std::thread::spawn(move || {
        let (conn, _) = control.accept().unwrap();
        let (join, signature) = stand_in_handshake(&conn);
        assert!(join.contains("\"join\""), "{join}");
        let joined = ServerMsg::Joined { session: 7, signature, udp_port, rate_hz: 1000.0, dim: 2, link: None };
        (&conn).write_all(teleop_protocol::control::to_line(&joined).as_bytes()).unwrap();
        // Hold the connection open, silent, until the client has gone.
        let _ = BufReader::new(conn).read_to_end(&mut Vec::new());
        drop(stream);
    });
    let r =
        run(&["run", "--server", &addr, "--credential", CREDENTIAL, "--lost-after", "1", "--duration", "30"], QUICK);
    assert_eq!(r.code(), Some(5), "{}\n{}", r.out, r.err);
    assert_eq!(r.err, format!("error: no sample from {addr} for 1.0 s: the server is gone or the link is cut\n"));
    assert!(r.took < Duration::from_secs(5), "noticed after {:?}", r.took);
    stand_in.join().unwrap();
}

/// A join whose delay compensation a client cannot run (a wave impedance below zero) is
/// refused by the client, naming it, before any sample is sent.
#[test]
fn a_join_with_a_compensation_out_of_range_is_refused() {
    use std::io::Write;
    use teleop_protocol::control::{LinkMethod, LinkSetting};
    let control = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = control.local_addr().unwrap();
    let stand_in = std::thread::spawn(move || {
        let (conn, _) = control.accept().unwrap();
        let (_, signature) = stand_in_handshake(&conn);
        let link = Some(LinkSetting { method: LinkMethod::Wave, wave_impedance: -1.0, drift_rate: 2.0 });
        let joined = ServerMsg::Joined { session: 7, signature, udp_port: 9, rate_hz: 1000.0, dim: 2, link };
        (&conn).write_all(teleop_protocol::control::to_line(&joined).as_bytes()).unwrap();
        let _ = BufReader::new(conn).read_to_end(&mut Vec::new());
    });
    let request = ScenarioRequest::Builtin { name: "umif-assist".into() };
    match Connection::join(addr, "demo", b"demo-secret", request) {
        Err(teleop_client::JoinError::Protocol { what, .. }) => assert!(what.contains("delay compensation"), "{what}"),
        other => panic!("joined with a wave impedance of -1: {:?}", other.map(|c| c.session)),
    }
    stand_in.join().unwrap();
}

/// The observer's line follows the session's flags: "assist on", then "assist off" once the
/// master turned it off live.
#[test]
fn the_observer_shows_assist_off_when_the_assist_is_off() {
    let srv = server();
    let addr = srv.control_addr;
    let request = ScenarioRequest::Builtin { name: "umif-assist".into() };
    let mut conn = Connection::join(addr, "demo", b"demo-secret", request).unwrap();
    conn.lost_after = Duration::from_secs(10);
    let session = format!("{:x}", conn.session);
    let (stop, assist_off) = (AtomicBool::new(false), AtomicBool::new(false));
    std::thread::scope(|s| {
        let master = s.spawn(|| {
            let sc = teleop_core::catalog::load_teleop("umif-assist", &[], &|p| std::fs::read_to_string(p)).unwrap();
            let mut master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
            let give_up = Instant::now() + Duration::from_secs(30);
            while !stop.load(Ordering::Relaxed) && Instant::now() < give_up {
                teleop_client::drive(&mut conn, &mut master, 0.25).unwrap();
                if assist_off.swap(false, Ordering::Relaxed) {
                    let reply = conn.reconfigure(&["law.assist=false"]).unwrap();
                    assert!(matches!(reply, ServerMsg::Reconfigured { .. }), "{reply:?}");
                }
            }
            conn.finish().unwrap();
        });
        let watch = ["observe", "--server", &addr.to_string(), "--credential", CREDENTIAL, "--session", &session];
        let mut live = Live::start(&[&watch[..], &["--duration", "6"], &PATIENT[..]].concat());
        let on = live.line_where(QUICK, |l| l.contains("samples") && l.contains("assist"));
        assert!(on.ends_with("running, assist on"), "{on}");
        assist_off.store(true, Ordering::Relaxed);
        let off = live.line_where(QUICK, |l| l.contains("samples") && l.contains("assist off"));
        let n = number_after(&off, "");
        assert!(0.0 < n && n <= 1100.0, "a second of a 1 kHz session: {off}");
        stop.store(true, Ordering::Relaxed);
        let r = live.finish(QUICK);
        assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
        assert!(r.out.contains("event at tick") && r.out.contains("assist off"), "{}", r.out);
        let after: Vec<&str> =
            r.out.lines().skip_while(|l| !(l.contains("samples") && l.contains("assist off"))).collect();
        assert!(!after.iter().any(|l| l.contains("assist on")), "assist on after it was off:\n{}", r.out);
        master.join().unwrap();
    });
    srv.stop();
}

/// `observe --at` with a trainer's credential changes the watched session's law live, as the
/// master's `run --at` does its own: the answer's tick, the event naming the trainer, the
/// flags following. Another operator may not observe the session, and a client does not claim
/// a role.
#[test]
fn a_trainer_reconfigures_the_session_it_observes_and_another_operator_may_not_observe_it() {
    let srv = with_roles();
    let addr = srv.control_addr.to_string();
    let request = ScenarioRequest::Builtin { name: "umif-assist".into() };
    let mut conn = Connection::join(srv.control_addr, "demo", b"demo-secret", request).unwrap();
    conn.lost_after = Duration::from_secs(10);
    let session = format!("{:x}", conn.session);
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        let master = s.spawn(|| {
            let sc = teleop_core::catalog::load_teleop("umif-assist", &[], &|p| std::fs::read_to_string(p)).unwrap();
            let mut master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
            let give_up = Instant::now() + Duration::from_secs(30);
            while !stop.load(Ordering::Relaxed) && Instant::now() < give_up {
                teleop_client::drive(&mut conn, &mut master, 0.25).unwrap();
            }
            conn.finish().unwrap();
        });
        let watch = |credential: &'static str| {
            ["observe", "--server", addr.as_str(), "--credential", credential, "--session", session.as_str()]
        };
        let r = run(&watch("other:other-secret"), QUICK);
        assert_eq!(r.code(), Some(3), "{}", r.err);
        assert!(r.err.contains("credential \"other\" (operator) may observe only its own sessions"), "{}", r.err);
        let r = run(&watch("trainer@coach:coach-secret"), QUICK);
        assert_eq!(r.code(), Some(2), "{}", r.err);
        assert!(r.err.contains("a role (ROLE@) is given by the server's credentials"), "{}", r.err);
        let at = ["--at", "1:law.assist=false", "--duration", "3"];
        let r = run(&[&watch("coach:coach-secret")[..], &at[..], &PATIENT[..]].concat(), QUICK);
        stop.store(true, Ordering::Relaxed);
        assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
        assert!(r.out.contains("reconfigured from tick ") && r.out.contains(": law.assist=false\n"), "{}", r.out);
        assert!(r.out.contains(" reconfigured law.assist=false (by trainer coach)\n"), "{}", r.out);
        let after: Vec<&str> = r.out.lines().skip_while(|l| !l.starts_with("reconfigured from tick")).collect();
        assert!(after.iter().any(|l| l.contains("samples") && l.ends_with("assist off")), "{}", r.out);
        master.join().unwrap();
    });
    srv.stop();
}

/// `latency` over two worker processes: one row per client and the overall row, which pools
/// them (its counts are their sums).
#[test]
fn latency_reports_every_client_and_the_overall_row_from_its_workers() {
    let srv = server();
    let addr = srv.control_addr.to_string();
    let args = ["latency", "--server", &addr, "--credential", CREDENTIAL, "--duration", "1", PATIENT[0], PATIENT[1]];
    let r = run(&[&args[..], &["--clients", "2", "--processes", "2", "--json"]].concat(), QUICK);
    srv.stop();
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    let rows: Vec<serde_json::Value> = r.out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), 3, "{}", r.out);
    let (clients, overall) = (&rows[..2], &rows[2]);
    assert_eq!(overall["session"], "overall (2 clients)");
    assert_eq!(overall["clients"], 2);
    for key in ["sent", "received", "lost", "late"] {
        let sum: u64 = clients.iter().map(|c| c[key].as_u64().unwrap()).sum();
        assert_eq!(overall[key].as_u64(), Some(sum), "{key}: {}", r.out);
    }
    assert_eq!(overall["sent"], 2000);
    let p50 = |row: &serde_json::Value, rtt: &str| row[rtt]["p50"].as_f64().unwrap();
    let (lo, hi) =
        clients.iter().map(|c| p50(c, "total_rtt_us")).fold((f64::MAX, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    let pooled = p50(overall, "total_rtt_us");
    assert!(lo <= pooled && pooled <= hi, "the pooled median {pooled} lies outside the clients' {lo}..{hi}");
    assert!(p50(overall, "net_rtt_us") < pooled);
}

#[test]
fn the_proxys_bad_values_exit_2_naming_their_flag() {
    let to = ["proxy", "--to", "127.0.0.1:7701"];
    for (args, flag, why) in [
        (&["--loss", "2"][..], "--loss", "must be a probability in [0, 1]"),
        (&["--up-delay-ms", "10001"], "--up-delay-ms", "must be in [0, 10000] ms"),
        (&["--jitter-ms", "-1"], "--jitter-ms", "must be in [0, 10000] ms"),
        (&["--down-loss", "NaN"], "--down-loss", "must be a probability in [0, 1]"),
        (&["--reorder", "0.1"], "--reorder-ms", "required"),
        (&["--listen", "[::1]:0"], "--listen", "not of one address family"),
    ] {
        let r = run(&[&to[..], args].concat(), QUICK);
        assert_eq!(r.code(), Some(2), "{args:?}: {}", r.err);
        assert!(r.err.contains(flag) && r.err.contains(why), "{args:?}: {}", r.err);
        assert!(r.out.is_empty(), "{args:?} started: {}", r.out);
    }
    let r = run(&["proxy", "--to", "nosuch.invalid:7701"], QUICK);
    assert_eq!(r.code(), Some(4), "{}", r.err);
    assert!(r.err.starts_with("error: cannot resolve the server address nosuch.invalid:7701"), "{}", r.err);
}

#[test]
fn the_proxys_help_documents_its_flags() {
    let r = run(&["proxy", "--help"], QUICK);
    assert_eq!(r.code(), Some(0), "{}", r.err);
    for flag in [
        "--to <HOST:PORT>",
        "--listen <IP:PORT>",
        "--delay-ms <MS>",
        "--jitter-ms <MS>",
        "--loss <P>",
        "--duplicate <P>",
        "--reorder <P>",
        "--reorder-ms <MS>",
        "--up-delay-ms <MS>",
        "--down-delay-ms <MS>",
        "--up-jitter-ms <MS>",
        "--down-jitter-ms <MS>",
        "--up-loss <P>",
        "--down-loss <P>",
        "--seed <N>",
        "--duration <SECONDS>",
        "--max-in-flight <N>",
    ] {
        assert!(r.out.contains(flag), "{flag} is not documented:\n{}", r.out);
    }
    for says in ["a draw below zero is taken as zero", "--stream-via", "(0 to 1)", "[default: 127.0.0.1:7702]"] {
        assert!(r.out.contains(says), "the help does not say {says:?}:\n{}", r.out);
    }
    let r = run(&["run", "--help"], QUICK);
    assert!(r.out.contains("--stream-via <IP:PORT>"), "{}", r.out);
}

/// A session whose stream goes through `proxy` (the control connection straight to the
/// server): the client sees no more losses than the proxy dropped on the way down, every one
/// of its master samples reached the proxy, and Ctrl-C ends the proxy with exit 0 and its
/// summary.
#[test]
fn a_session_streams_through_the_proxy_and_loses_what_it_drops() {
    let srv = server();
    let stream = srv.stream_addr.to_string();
    let proxy_args =
        ["proxy", "--to", &stream, "--listen", "127.0.0.1:0", "--delay-ms", "2", "--down-loss", "0.05", "--seed", "3"];
    let mut proxy = Live::start(&[&proxy_args[..], &["--duration", "60"]].concat());
    let listening = proxy.line_where(QUICK, |l| l.starts_with("listening on "));
    let via = listening.rsplit(' ').next().unwrap().to_string();
    assert!(via.parse::<std::net::SocketAddr>().is_ok(), "{listening}");
    let down = proxy.line_where(QUICK, |l| l.starts_with("down "));
    assert_eq!(down, "down (server → client): delay 2 ± 0 ms, loss 5 %, duplicate 0 %, reorder 0 %");
    let addr = srv.control_addr.to_string();
    let args = ["run", "--server", &addr, "--credential", CREDENTIAL, "--stream-via", &via, "--duration", "1.5"];
    let r = run(&[&args[..], &PATIENT[..]].concat(), QUICK);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    assert!(r.out.contains(&format!("streaming via {via}")), "{}", r.out);
    let done = r.out.lines().find(|l| l.starts_with("done: ")).unwrap_or_else(|| panic!("no summary:\n{}", r.out));
    assert_eq!(number_after(done, "done:"), 1500.0, "{done}");
    let lost = number_after(done, "(lost");
    // A status line once a second, then Ctrl-C.
    proxy.line_where(QUICK, |l| l.starts_with("t ") && l.contains(" up "));
    proxy.signal(libc::SIGINT);
    let p = proxy.finish(QUICK);
    srv.stop();
    assert_eq!(p.code(), Some(0), "{}\n{}", p.out, p.err);
    let summary: Vec<&str> = p.out.lines().skip_while(|l| !l.starts_with("done after ")).collect();
    assert!(summary.len() == 3 && summary[0].contains("(stopped)"), "{}", p.out);
    let (up, down) = (summary[1].trim_start(), summary[2].trim_start());
    assert!(up.starts_with("up ") && down.starts_with("down "), "{}", p.out);
    // Nothing is lost going up: every master sample was forwarded or is still held.
    assert_eq!(number_after(up, "forwarded") + number_after(up, "in flight"), 1500.0, "{up}");
    assert_eq!(number_after(up, "dropped"), 0.0, "{up}");
    // A loss the client sees is a gap before a later sample: one the proxy dropped.
    let dropped = number_after(down, "dropped");
    assert!(0.0 < lost && lost <= dropped, "the client lost {lost}, the proxy dropped {dropped}: {down}");
    assert_eq!(number_after(down, "discarded"), 0.0, "{down}");
}

/// `device-sim` on a client host, and the servo side of a device in a process that is no
/// server: a node of its own and `DevicePort::open`, with nothing but teleop-shm. The handle's
/// samples come, a force sent is taken (the device echoes it), and SIGINT stops the simulator
/// cleanly: exit 0, its summary, its services removed.
#[test]
fn device_sim_is_a_device_a_client_process_opens_on_its_own_host() {
    // Short and outside the target directory: iceoryx2 puts Unix sockets under its root.
    let root = std::env::temp_dir().join(format!("tioc-{}", std::process::id()));
    let cfg = teleop_shm::ShmConfig { root: root.clone(), prefix: format!("t{}_client_", std::process::id()) };
    let root_arg = root.to_str().expect("a UTF-8 temporary directory");
    let mut sim = Live::start(&[
        "device-sim",
        "--name",
        "dev0",
        "--seconds",
        "60",
        "--shm-root",
        root_arg,
        "--shm-prefix",
        &cfg.prefix,
    ]);
    sim.line_where(QUICK, |l| l.starts_with("device dev0 up"));
    let node = cfg.node("client").expect("a node of the client's own");
    let mut port = teleop_shm::DevicePort::open(&node, "dev0").expect("the local path").expect("the device's services");
    let mut next = |what: &str, want: &dyn Fn(&DeviceStateMsg) -> bool| {
        let give_up = Instant::now() + QUICK;
        loop {
            match port.state.read() {
                Some(s) if want(&s) => return s,
                _ if Instant::now() > give_up => panic!("no device sample {what} within {QUICK:?}"),
                _ => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    };
    let first = next("at all", &|_| true);
    assert_eq!((first.dim, first.has_f_h, first.echo_seq), (2, 1, 0), "{first:?}");
    assert_eq!(first.buttons, device_buttons::DEADMAN, "an operator present, the clutch released");
    let force = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0];
    port.force.write(DeviceForceMsg { seq: 1, stamp_ns: 0, echo_seq: first.seq, dim: 2, safe: 0, force });
    next("echoing the force", &|s| s.echo_seq == 1);
    sim.signal(libc::SIGINT);
    let r = sim.finish(QUICK);
    assert_eq!(r.code(), Some(0), "{}\n{}", r.out, r.err);
    assert!(r.out.contains("1 forces taken (0 refused)"), "{}", r.out);
    drop(port);
    drop(node);
    // What is left is the prefix's global management segment (iceoryx2 keeps it on purpose).
    let shm: Vec<_> =
        std::fs::read_dir("/dev/shm").map(|d| d.flatten().map(|e| e.file_name()).collect()).unwrap_or_default();
    let ours: Vec<_> = shm.iter().filter_map(|n| n.to_str()).filter(|n| n.starts_with(&cfg.prefix)).collect();
    for f in &ours {
        let _ = std::fs::remove_file(std::path::Path::new("/dev/shm").join(f));
    }
    let _ = std::fs::remove_dir_all(&root);
    assert!(ours.iter().all(|n| n.ends_with(".global_mgmt")), "left behind: {ours:?}");
}

/// Over TLS from the command line: `--server-ca` with the server's certificate runs a session;
/// another certificate is no TLS session (exit 1, said so); plaintext to an address that is
/// not loopback is refused before connecting (exit 2, naming both ways out), and goes with
/// `--insecure-plaintext` (0.0.0.0 reaches this host's server).
#[test]
fn tls_from_the_command_line_and_no_plaintext_beyond_loopback_unasked() {
    let dir = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../target/test-scratch/client-tls");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (cert, key) = teleop_server::serve::tls::self_signed(&["localhost".into()]).unwrap();
    let (other, _) = teleop_server::serve::tls::self_signed(&["localhost".into()]).unwrap();
    let (ca, wrong) = (dir.join("cert.pem"), dir.join("other.pem"));
    std::fs::write(&ca, &cert).unwrap();
    std::fs::write(&wrong, &other).unwrap();
    let tls = teleop_server::serve::TlsIdentity { cert_pem: cert.into_bytes(), key_pem: key.into_bytes() };
    let credentials = vec![("demo".into(), b"demo-secret".to_vec())];
    let srv = Server::start(ServerConfig { tls: Some(tls), ..ServerConfig::loopback(1000.0, credentials) }).unwrap();
    let at = format!("localhost:{}", srv.control_addr.port());
    let r = run(
        &["run", "--server", &at, "--server-ca", ca.to_str().unwrap(), "--credential", CREDENTIAL, "--duration", "1"],
        QUICK,
    );
    assert_eq!(r.code(), Some(0), "{}", r.err);
    let r = run(
        &[
            "run",
            "--server",
            &at,
            "--server-ca",
            wrong.to_str().unwrap(),
            "--credential",
            CREDENTIAL,
            "--duration",
            "1",
        ],
        QUICK,
    );
    assert_eq!(r.code(), Some(1), "{}", r.err);
    assert!(r.err.contains("no TLS session with") && r.err.contains("invalid peer certificate"), "{}", r.err);
    srv.stop();

    let srv = server();
    let wildcard = format!("0.0.0.0:{}", srv.control_addr.port());
    let r = run(&["run", "--server", &wildcard, "--credential", CREDENTIAL, "--duration", "1"], QUICK);
    assert_eq!(r.code(), Some(2), "{}", r.err);
    assert!(r.err.contains("--server-ca FILE") && r.err.contains("--insecure-plaintext"), "{}", r.err);
    let r = run(
        &["run", "--server", &wildcard, "--insecure-plaintext", "--credential", CREDENTIAL, "--duration", "1"],
        QUICK,
    );
    assert_eq!(r.code(), Some(0), "{}", r.err);
    srv.stop();
}

/// `sessions` lists what the credential may observe: an operator its own, a trainer every
/// session, as a table or one JSON object a line, with the ticks each has run and its master's
/// round trip once it streams; a wrong secret is refused like a join.
#[test]
fn sessions_lists_what_the_credential_may_observe() {
    let srv = with_roles();
    let addr = srv.control_addr.to_string();
    let umif = ScenarioRequest::Builtin { name: "umif-assist".into() };
    let mif = ScenarioRequest::Builtin { name: "mif-assist".into() };
    let mut mine = Connection::join(srv.control_addr, "demo", b"demo-secret", umif).unwrap();
    let theirs = Connection::join(srv.control_addr, "other", b"other-secret", mif).unwrap();
    // A few hundred samples, so that the server has measured the master's round trip.
    let sc = teleop_core::catalog::load_teleop("umif-assist", &[], &|p| std::fs::read_to_string(p)).unwrap();
    let mut master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
    teleop_client::drive(&mut mine, &mut master, 0.5).unwrap();
    let list = |credential: &str, json: bool| {
        let mut args = vec!["sessions", "--server", addr.as_str(), "--credential", credential];
        if json {
            args.push("--json");
        }
        run(&args, QUICK)
    };
    let r = list("demo:demo-secret", true);
    assert_eq!(r.code(), Some(0), "{}", r.err);
    let rows: Vec<serde_json::Value> = r.out.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(rows.len(), 1, "an operator sees its own only: {}", r.out);
    assert_eq!(rows[0]["session"].as_u64(), Some(mine.session));
    assert_eq!((rows[0]["scenario"].as_str(), rows[0]["law"].as_str()), (Some("umif-assist"), Some("umif")));
    assert!(rows[0]["ticks"].as_u64().unwrap() >= 400, "{}", r.out);
    let rtt = rows[0]["rtt_p50_us"].as_f64().expect("a round trip");
    assert!(rtt > 0.0 && rtt < 1e6, "{rtt} µs");
    // Its coordination error at the last tick: the master is half a second in, still converging.
    let e12 = rows[0]["e12_m"].as_f64().expect("the coordination error");
    assert!(e12.is_finite() && (0.0..0.05).contains(&e12), "‖e12‖ {e12} m");
    let r = list("coach:coach-secret", false);
    assert_eq!(r.code(), Some(0), "{}", r.err);
    assert!(r.out.starts_with("session "), "{}", r.out);
    for s in [mine.session, theirs.session] {
        assert!(r.out.contains(&format!("{s:016x}")), "a trainer sees every session: {}", r.out);
    }
    assert!(r.out.contains("mif-assist") && r.out.contains(" other "), "{}", r.out);
    assert!(r.out.contains("‖e12‖ mm"), "{}", r.out);
    let r = list("demo:not-the-secret", false);
    assert_eq!(r.code(), Some(3), "{}", r.err);
    mine.finish().unwrap();
    drop(theirs);
    srv.stop();
}
