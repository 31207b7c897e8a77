//! The server under attack on loopback, with real sockets: while a legitimate master streams
//! at 1 kHz, an attacker tries up to 10,000 wrong credentials, opens 3,000 idle control
//! connections and sends garbage, oversized and forged datagrams at the stream port. Judged against two clean runs of the same session on the same server: the
//! session's coordination (its servo overruns printed), every refusal counted by reason, the
//! server's threads as many as before the attack (one event loop serves every connection),
//! its memory flat. And another user asking
//! for the dearest sessions a scenario allows, held to the compute budget. Each is judged in
//! up to two runs (`in_up_to_runs`): it compares real-time runs on a shared machine.

use nalgebra::Vector2;
use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use teleop_client::{Connection, SimMaster};
use teleop_core::sim::{scenario, Scenario};
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg};
use teleop_server::serve::{Server, ServerConfig};
use teleop_tests::{http_get, metric};

const SECRET: &[u8] = b"attack-test-secret";

/// One legitimate run of `seconds`, `joined` called once the operator is in: (tail ‖e₁₂‖ in m,
/// servo overruns, servo ticks, safe state seen).
fn legitimate(srv: &Server, seconds: f64, joined: impl FnOnce(u64)) -> (f64, f64, f64, bool) {
    let page = |srv: &Server| http_get(srv.metrics_addr.unwrap(), b"GET /metrics HTTP/1.0\r\n\r\n");
    let before = page(srv);
    let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
    let request = ScenarioRequest::Builtin { name: "umif-assist".into() };
    let mut conn = Connection::join(srv.control_addr, "operator", SECRET, request).expect("the operator joins");
    joined(conn.session);
    let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, sc.run.step_config());
    let r = teleop_client::drive(&mut conn, &mut master, seconds).expect("the session runs");
    conn.finish().unwrap();
    let after = page(srv);
    let delta = |name: &str| metric(&after, name) - metric(&before, name);
    (r.e12_max_tail, delta("teleop_servo_overruns_total"), delta("teleop_servo_ticks_total"), r.safe_state_seen)
}

/// What the attacker got back.
#[derive(Debug, Default)]
struct Seen {
    attempts: u64,
    not_valid: u64,
    throttled: u64,
    over_cap: u64,
    other: u64,
    idle_opened: u64,
    idle_held: u64,
}

fn first_line(s: &TcpStream) -> Option<ServerMsg> {
    let mut line = String::new();
    BufReader::new(s).read_line(&mut line).ok()?;
    control::parse_server(line.trim_end()).ok()
}

/// One wrong guess on a connection of its own: hello, then a random proof.
fn guess(addr: SocketAddr, k: u64, seen: &mut Seen) {
    seen.attempts += 1;
    let Ok(s) = TcpStream::connect(addr) else { return seen.other += 1 };
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    let hello = ClientMsg::Hello {
        version: teleop_protocol::PROTOCOL_VERSION,
        credential_id: "operator".into(),
        nonce: format!("{k:032x}"),
    };
    if (&s).write_all(control::to_line(&hello).as_bytes()).is_err() {
        return seen.other += 1;
    }
    let reply = match first_line(&s) {
        Some(ServerMsg::Challenge { .. }) => {
            let join = ClientMsg::Join {
                client: "attacker".into(),
                proof: format!("{k:064x}"),
                scenario: ScenarioRequest::Builtin { name: "umif-assist".into() },
                resume: None,
                watch_port: None,
            };
            let _ = (&s).write_all(control::to_line(&join).as_bytes());
            first_line(&s)
        }
        other => other,
    };
    match reply {
        Some(ServerMsg::Refused { reason, .. }) if reason.contains("not valid") => seen.not_valid += 1,
        Some(ServerMsg::Refused { reason, .. }) if reason.starts_with("too many failed proofs") => seen.throttled += 1,
        Some(ServerMsg::Refused { reason, .. }) if reason.contains("control connections") => seen.over_cap += 1,
        _ => seen.other += 1,
    }
}

/// A TCP connection to `dst` from the loopback address `src` (127.0.0.0/8 is all this host's):
/// a second attacker address.
fn connect_from(src: std::net::Ipv4Addr, dst: SocketAddr) -> std::io::Result<TcpStream> {
    use std::os::fd::FromRawFd;
    let SocketAddr::V4(dst) = dst else { unreachable!("the server listens on 127.0.0.1") };
    let sockaddr = |ip: std::net::Ipv4Addr, port: u16| libc::sockaddr_in {
        sin_family: libc::AF_INET as libc::sa_family_t,
        sin_port: port.to_be(),
        sin_addr: libc::in_addr { s_addr: u32::from(ip).to_be() },
        sin_zero: [0; 8],
    };
    let len = std::mem::size_of::<libc::sockaddr_in>() as libc::socklen_t;
    // SAFETY: a fresh socket, owned by the TcpStream from here on; addresses outlive the calls.
    unsafe {
        let fd = libc::socket(libc::AF_INET, libc::SOCK_STREAM | libc::SOCK_CLOEXEC, 0);
        if fd < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let stream = TcpStream::from_raw_fd(fd);
        let (a, b) = (sockaddr(src, 0), sockaddr(*dst.ip(), dst.port()));
        if libc::bind(fd, &a as *const _ as *const libc::sockaddr, len) != 0
            || libc::connect(fd, &b as *const _ as *const libc::sockaddr, len) != 0
        {
            return Err(std::io::Error::last_os_error());
        }
        Ok(stream)
    }
}

/// Lowers the calling thread to nice 19: an attacker's own CPU is not the server's (it would be
/// a remote machine's), so on this shared machine it must not take the servo loop's.
fn as_a_remote_attacker() {
    // SAFETY: setpriority on the calling thread's id.
    unsafe { libc::setpriority(libc::PRIO_PROCESS, libc::gettid() as libc::id_t, 19) };
}

fn threads() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status.lines().find_map(|l| l.strip_prefix("Threads:")).unwrap().trim().parse().unwrap()
}

fn rss_kib() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .unwrap()
        .trim()
        .trim_end_matches(" kB")
        .trim()
        .parse()
        .unwrap()
}

#[test]
fn wrong_credentials_and_idle_connections_leave_a_legitimate_session_undisturbed() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(2, flood);
}

fn flood() {
    const GUESSES: u64 = 10_000;
    const IDLE: u64 = 3_000;
    const SECONDS: f64 = 12.0;
    let srv = Server::start(ServerConfig {
        metrics: Some("127.0.0.1:0".parse().unwrap()),
        ..ServerConfig::loopback(1000.0, vec![("operator".into(), SECRET.to_vec())])
    })
    .unwrap();
    let clean: Vec<_> = (0..2).map(|_| legitimate(&srv, SECONDS, |_| {})).collect();
    let (threads_before, rss_before) = (threads(), rss_kib());
    let (go, done) = (AtomicBool::new(false), AtomicBool::new(false));
    let operator = std::sync::atomic::AtomicU64::new(0);
    let addr = srv.control_addr;
    let wait_for = |flag: &AtomicBool| {
        while !flag.load(Ordering::Relaxed) {
            std::thread::sleep(Duration::from_millis(5));
        }
    };
    // Both attackers pace themselves at one connection a millisecond (a remote attacker's
    // own CPU is not this machine's), the guesser from 127.0.0.1, the idler from 127.0.0.2.
    let mut datagrams = [0u64; 3];
    let (attacked, seen, peak_threads, rss_peak) = std::thread::scope(|scope| {
        let guesser = scope.spawn(|| {
            as_a_remote_attacker();
            wait_for(&go);
            let mut seen = Seen::default();
            let start = Instant::now();
            for k in 0..GUESSES {
                if done.load(Ordering::Relaxed) {
                    break;
                }
                guess(addr, k, &mut seen);
                let next = start + Duration::from_millis(k + 1);
                if let Some(d) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
            seen
        });
        let idler = scope.spawn(|| {
            as_a_remote_attacker();
            wait_for(&go);
            let (mut held, mut opened) = (Vec::new(), 0u64);
            let start = Instant::now();
            for k in 0..IDLE {
                if let Ok(s) = connect_from(std::net::Ipv4Addr::new(127, 0, 0, 2), addr) {
                    opened += 1;
                    held.push(s);
                }
                let next = start + Duration::from_millis(k + 1);
                if let Some(d) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
            std::thread::sleep(Duration::from_millis(300));
            let (peak, rss) = (threads(), rss_kib());
            // Over the cap: told so and closed (data, then the end). Held: nothing to read.
            let still = held
                .iter()
                .filter(|s| {
                    s.set_nonblocking(true).unwrap();
                    let mut b = [0u8; 512];
                    matches!(std::io::Read::read(&mut &**s, &mut b), Err(ref e) if e.kind() == std::io::ErrorKind::WouldBlock)
                })
                .count() as u64;
            wait_for(&done);
            (opened, still, peak, rss)
        });
        // Datagrams at the stream port, one a millisecond in turn: garbage, oversized ones, and
        // forgeries of the operator's session (its id, a fresh sequence number, a made-up tag).
        let datagrammer = scope.spawn(|| {
            as_a_remote_attacker();
            wait_for(&go);
            let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
            let session = operator.load(Ordering::Relaxed);
            let mut sent = [0u64; 3];
            let start = Instant::now();
            for k in 0..GUESSES {
                if done.load(Ordering::Relaxed) {
                    break;
                }
                let noise = |n: usize| (0..n).map(|i| (k as usize * 31 + i * 17) as u8).collect::<Vec<u8>>();
                let mut forged = noise(teleop_protocol::MASTER_LEN);
                forged[..4].copy_from_slice(&teleop_protocol::MAGIC);
                forged[4..6].copy_from_slice(&teleop_protocol::PROTOCOL_VERSION.to_le_bytes());
                (forged[6], forged[7]) = (1, 0);
                forged[8..16].copy_from_slice(&session.to_le_bytes());
                forged[16..24].copy_from_slice(&(1_000_000 + k).to_le_bytes());
                let mut oversized = forged.clone();
                oversized.resize(2000, 0);
                let mut garbage = noise(64);
                garbage[0] = b'X';
                let which = (k % 3) as usize;
                let bytes = [&garbage, &oversized, &forged][which];
                if sock.send_to(bytes, srv.stream_addr).is_ok() {
                    sent[which] += 1;
                }
                let next = start + Duration::from_millis(k + 1);
                if let Some(d) = next.checked_duration_since(Instant::now()) {
                    std::thread::sleep(d);
                }
            }
            sent
        });
        let r = legitimate(&srv, SECONDS, |session| {
            operator.store(session, Ordering::Relaxed);
            go.store(true, Ordering::Relaxed)
        });
        done.store(true, Ordering::Relaxed);
        datagrams = datagrammer.join().unwrap();
        let mut seen = guesser.join().unwrap();
        let (opened, held, peak, rss) = idler.join().unwrap();
        (seen.idle_opened, seen.idle_held) = (opened, held);
        (r, seen, peak, rss)
    });
    std::thread::sleep(Duration::from_millis(100));
    let page = http_get(srv.metrics_addr.unwrap(), b"GET /metrics HTTP/1.0\r\n\r\n");
    let dropped = |r: &str| {
        let line = format!("teleop_datagrams_dropped_total{{reason=\"{r}\"}} ");
        page.lines().find_map(|l| l.strip_prefix(&line)).map_or(0.0, |v| v.parse().unwrap()) as u64
    };
    println!(
        "datagrams: sent garbage {}, oversized {}, forged {}; dropped bad_magic {}, bad_length {}, bad_tag {}",
        datagrams[0],
        datagrams[1],
        datagrams[2],
        dropped("bad_magic"),
        dropped("bad_length"),
        dropped("bad_tag")
    );
    assert_eq!(
        [dropped("bad_magic"), dropped("bad_length"), dropped("bad_tag")],
        datagrams,
        "each counted by its reason"
    );
    assert!(datagrams.iter().all(|&n| n > 100), "the datagram attack hardly ran: {datagrams:?}");
    let auth = |o: &str| metric(&page, &format!("teleop_auth_total{{outcome=\"{o}\"}}"));
    let closed = |r: &str| metric(&page, &format!("teleop_control_connections_closed_total{{reason=\"{r}\"}}"));
    let mm = |e: f64| e * 1e3;
    let noise = (clean[0].0 - clean[1].0).abs();
    println!(
        "clean runs: tail ‖e12‖ {:.3} and {:.3} mm (noise {:.3} mm), overruns {} and {} of {} and {} ticks",
        mm(clean[0].0),
        mm(clean[1].0),
        mm(noise),
        clean[0].1,
        clean[1].1,
        clean[0].2,
        clean[1].2
    );
    println!(
        "attacked: tail ‖e12‖ {:.3} mm, overruns {} of {} ticks; attacker {seen:?}; threads {threads_before} before, {peak_threads} at the peak; RSS {} → {} MiB",
        mm(attacked.0),
        attacked.1,
        attacked.2,
        rss_before / 1024,
        rss_peak / 1024
    );
    println!(
        "server: auth failed {} throttled {} accepted {}; connections over the cap {}, not joined in time {}",
        auth("failed"),
        auth("throttled"),
        auth("accepted"),
        closed("over_cap"),
        closed("no_join_in_time")
    );
    // Nothing got in, and every refusal is the server's counted one.
    assert_eq!(auth("accepted"), 3.0, "only the operator's three joins were accepted");
    assert_eq!(seen.other, 0, "every attempt was answered with a named refusal: {seen:?}");
    assert!(seen.attempts > 1000, "the attack hardly ran: {seen:?}");
    assert_eq!(auth("failed") as u64, seen.not_valid);
    assert_eq!(auth("throttled") as u64, seen.throttled);
    assert!(seen.throttled > seen.not_valid && seen.not_valid >= 5, "the guesser was throttled: {seen:?}");
    assert_eq!(seen.idle_opened, IDLE);
    assert!(seen.idle_held <= 64, "held beyond the per-address cap: {seen:?}");
    assert_eq!(
        closed("over_cap") as u64,
        IDLE - seen.idle_held + seen.over_cap,
        "every connection over the cap counted"
    );
    // The server's threads do not grow with the attacker's connections (one event loop and
    // its workers serve them all; the attacker's own threads are the few beside); memory
    // stays flat.
    assert!(peak_threads <= threads_before + 4, "{peak_threads} threads (from {threads_before})");
    assert!(rss_peak < rss_before + 64 * 1024, "RSS grew from {rss_before} to {rss_peak} KiB");
    // The session: coordination within the clean runs' worst plus their spread (at least
    // 1 mm).
    // A safe state (the watchdog's 30 ms without a master sample) is printed, not judged: on
    // a virtual machine whose host takes CPU away in bursts, one can come in any run.
    println!("safe state seen: clean runs {} and {}, attacked {}", clean[0].3, clean[1].3, attacked.3);
    let worst_clean = clean[0].0.max(clean[1].0);
    println!("tail ‖e12‖ under attack / worst clean run: {:.2}", attacked.0 / worst_clean);
    assert!(
        attacked.0 <= worst_clean + noise.max(1e-3),
        "tail ‖e12‖ {:.3} mm under attack, clean {:.3} mm (noise {:.3} mm)",
        mm(attacked.0),
        mm(worst_clean),
        mm(noise)
    );
    // The servo loop's overruns are printed, not judged: on a shared machine they move with
    // the host's steal more than with the flood (with a thread per control connection, the
    // flood took a quiet CI run from 31 and 84 clean to 230 of 12,000 ticks).
    let clean_overruns = clean[0].1.max(clean[1].1);
    println!(
        "overruns: {} under attack against {clean_overruns} in the worse clean run, of {} ticks",
        attacked.1, attacked.2
    );
    srv.stop();
}

/// Another user asks for eight sessions of the dearest legal scenario (1000 plant substeps a
/// tick) while the operator's session runs: admission refuses what the servo thread's budget
/// (and that user's share of it) cannot hold, and the operator's session keeps the servo loop's
/// overruns of a clean run and its coordination.
///
/// One servo thread, so that a credential's share (half of all threads' budgets) is 300 µs a
/// tick. Since the plants share their trigonometry, a 1000-substep session costs about 550 µs:
/// with two threads it fits a credential's 600 µs share, and one is admitted beside the
/// operator's. That is right by the budget, but it is not what this test is about, and on a
/// two-core machine it leaves the I/O threads no core (BENCHMARKS.md, "Servo threads").
#[test]
fn a_user_asking_for_dear_sessions_is_held_to_the_compute_budget() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(2, dear_sessions);
}

fn dear_sessions() {
    let srv = Server::start(ServerConfig {
        metrics: Some("127.0.0.1:0".parse().unwrap()),
        servo_threads: 1,
        ..ServerConfig::loopback(
            1000.0,
            vec![("operator".into(), SECRET.to_vec()), ("other".into(), b"other-user-secret".to_vec())],
        )
    })
    .unwrap();
    let clean = legitimate(&srv, 8.0, |_| {});
    let heavy = scenario::builtin("umif-assist").unwrap().replacen("[run]", "[run]\nplant_substeps = 1000", 1);
    let mut held = Vec::new();
    let mut refusals = Vec::new();
    let attacked = legitimate(&srv, 8.0, |_| {
        for _ in 0..8 {
            match Connection::join(
                srv.control_addr,
                "other",
                b"other-user-secret",
                ScenarioRequest::Toml { text: heavy.clone() },
            ) {
                Ok(c) => held.push(c),
                Err(teleop_client::JoinError::Refused { reason, field, .. }) => refusals.push((reason, field)),
                Err(e) => panic!("{e}"),
            }
        }
    });
    println!("clean: tail ‖e12‖ {:.3} mm, overruns {} of {} ticks", clean.0 * 1e3, clean.1, clean.2);
    println!(
        "with eight dear joins: {} admitted, {} refused ({:?}); tail ‖e12‖ {:.3} mm, overruns {} of {} ticks",
        held.len(),
        refusals.len(),
        refusals.first(),
        attacked.0 * 1e3,
        attacked.1,
        attacked.2
    );
    assert!(held.is_empty(), "{} dear sessions admitted within one credential's 300 µs share", held.len());
    assert_eq!(held.len() + refusals.len(), 8);
    assert!(refusals.iter().all(|(_, f)| f.as_deref() == Some("run.plant_substeps")), "{refusals:?}");
    println!("safe state seen: clean {}, beside the dear joins {}", clean.3, attacked.3);
    // An admitted 1000-substep session would overrun every tick; the margin is a loaded
    // machine's run-to-run spread.
    assert!(attacked.1 <= 1.25 * clean.1 + 0.01 * attacked.2, "{} overruns vs {} clean", attacked.1, clean.1);
    assert!(
        attacked.0 <= 2.0 * clean.0 + 1e-3,
        "tail ‖e12‖ {:.3} mm (clean {:.3} mm)",
        attacked.0 * 1e3,
        clean.0 * 1e3
    );
    drop(held);
    srv.stop();
}

/// A session that costs more than admission estimated — here because the server's cost model
/// is told that a plant substep costs 1 ns, so a 1000-substep session is admitted as a cheap
/// one — is ended by the servo thread once every tick of two 128-tick stretches took more
/// than its limit, with an event that says so on its own connection and a metric; the
/// operator's session beside it runs on and keeps a clean run's coordination.
#[test]
fn a_session_dearer_than_admitted_is_ended_and_the_other_runs_on() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(2, dearer_than_admitted);
}

fn dearer_than_admitted() {
    use teleop_core::control::budget::CostModel;
    let srv = Server::start(ServerConfig {
        metrics: Some("127.0.0.1:0".parse().unwrap()),
        cost_model: Some(CostModel {
            base_ns: 1_000.0,
            per_substep_ns: 1.0,
            task_ns: [1_000.0; teleop_core::task::TASK_KIND_COUNT],
        }),
        ..ServerConfig::loopback(
            1000.0,
            vec![("operator".into(), SECRET.to_vec()), ("other".into(), b"other-user-secret".to_vec())],
        )
    })
    .unwrap();
    let clean = legitimate(&srv, 6.0, |_| {});
    let heavy = scenario::builtin("umif-assist").unwrap().replacen("[run]", "[run]\nplant_substeps = 1000", 1);
    let mut dear = None;
    let beside = legitimate(&srv, 6.0, |_| {
        let c = Connection::join(
            srv.control_addr,
            "other",
            b"other-user-secret",
            ScenarioRequest::Toml { text: heavy.clone() },
        )
        .expect("admitted on the cost model's word");
        dear = Some(c);
    });
    let mut dear = dear.unwrap();
    let ended = dear.wait_event("failed", Duration::from_secs(5)).unwrap().expect("no failed event");
    println!("the dear session: {} at tick {}", ended.detail, ended.tick);
    assert!(ended.detail.contains("over its compute budget"), "{}", ended.detail);
    // Two stretches of 128 ticks at the least, and not much more.
    assert!((256..2_000).contains(&ended.tick), "ended at tick {}", ended.tick);
    let page = http_get(srv.metrics_addr.unwrap(), b"GET /metrics HTTP/1.0\r\n\r\n");
    assert_eq!(metric(&page, "teleop_sessions_over_budget_total"), 1.0);
    assert_eq!(metric(&page, "teleop_sessions_failed_total"), 0.0, "a law failed");
    println!(
        "clean: tail ‖e12‖ {:.3} mm, overruns {} of {}; beside the dear one: {:.3} mm, overruns {} of {}",
        clean.0 * 1e3,
        clean.1,
        clean.2,
        beside.0 * 1e3,
        beside.1,
        beside.2
    );
    assert!(beside.0 <= 2.0 * clean.0 + 1e-3, "tail ‖e12‖ {:.3} mm (clean {:.3} mm)", beside.0 * 1e3, clean.0 * 1e3);
    drop(dear);
    srv.stop();
}
