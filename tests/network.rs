//! The networked server on loopback, with real sockets: a remote simulated master joins over
//! TCP, streams over UDP at 1 kHz, and renders the force the server sends back.
//!
//! These tests run in real time (a few seconds each) and assert errors and counts, never times.

use nalgebra::Vector2;
use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};
use teleop_client::{Connection, JoinError, SimMaster};
use teleop_core::sim::{scenario, Scenario};
use teleop_plants::StepConfig;
use teleop_protocol::control::ScenarioRequest;
use teleop_protocol::ServerSample;
use teleop_server::serve::{Server, ServerConfig};

const SECRET: &[u8] = b"test-secret";

fn server() -> Server {
    Server::start(ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])).expect("server starts")
}

fn builtin(name: &str) -> Scenario {
    Scenario::from_toml(scenario::builtin(name).unwrap()).unwrap()
}

/// Runs a simulated master for `seconds` against the server, sending for the first
/// `send_for` seconds only; returns every server sample received.
fn run_master(addr: SocketAddr, name: &str, seconds: f64, send_for: f64) -> (Vec<ServerSample>, Connection) {
    run_master_with(addr, name, seconds, send_for, |_, _| {})
}

/// As [`run_master`], calling `hook(k, connection)` after each tick's send.
fn run_master_with(
    addr: SocketAddr,
    name: &str,
    seconds: f64,
    send_for: f64,
    mut hook: impl FnMut(u64, &Connection),
) -> (Vec<ServerSample>, Connection) {
    let sc = builtin(name);
    let mut conn =
        Connection::join(addr, "test", SECRET, ScenarioRequest::Builtin { name: name.into() }).expect("join");
    let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let mut master = SimMaster::new(
        sc.master.arm(),
        q0,
        sc.operator,
        StepConfig { integrator: sc.run.integrator, coulomb: sc.run.coulomb },
    );
    let h = 1.0 / sc.run.rate_hz;
    let mut force = [0.0; 2];
    let mut got = Vec::new();
    let start = Instant::now();
    for k in 0..(seconds * sc.run.rate_hz) as u64 {
        let (x, xd, f) = master.sample();
        if (k as f64) * h < send_for {
            conn.send(x, xd, f).expect("send");
        }
        hook(k, &conn);
        if let Some((s, _)) = conn.receive() {
            force = [s.force[0], s.force[1]];
            got.push(s);
        }
        assert!(master.step(force, h), "the master plant diverged");
        let deadline = start + Duration::from_secs_f64((k + 1) as f64 * h);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    (got, conn)
}

fn norm2(v: &[f64; 6]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// A remote simulated master reaches the coordination of the headless run. Headless (same
/// scenario): tail ‖e₁₂‖ 0.24 mm. Over the network the law sees each master sample 1–2 ticks
/// late and its force returns a tick later (2–3 ms of loop delay at 1 kHz, plus scheduling
/// jitter on a shared machine), so the bound is 5 mm; the slave must also be on the assist's
/// circle (within 5 mm of 0.2 m from its centre).
/// Judged in up to three runs (`in_up_to_runs`): a real-time claim on a shared machine.
#[test]
fn remote_master_coordinates_through_the_server() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(3, || {
        let srv = server();
        let (got, conn) = run_master(srv.control_addr, "umif-assist", 8.0, 8.0);
        teleop_tests::servo_deadlines_missed(&srv);
        assert!(got.len() > 6000, "only {} server samples in 8 s", got.len());
        let tail = &got[got.len() - 1500..];
        let e12 = tail.iter().map(|s| norm2(&s.e12)).fold(0.0, f64::max);
        let radius: Vec<f64> = tail
            .iter()
            .map(|s| (Vector2::new(s.slave_position[0], s.slave_position[1]) - Vector2::new(0.5, -0.2)).norm())
            .collect();
        let mean = radius.iter().sum::<f64>() / radius.len() as f64;
        println!("network: tail max ‖e12‖ {e12:.3e} m, slave radius {mean:.4} m, {} samples", got.len());
        assert!(e12 < 5e-3, "coordination over the network: ‖e12‖ up to {e12} m");
        assert!((mean - 0.2).abs() < 5e-3, "slave not on the circle: radius {mean}");
        assert_eq!(conn.down.refused, 0);
        // The server echoes the client's clock: RTTs are measurable and positive.
        assert!(tail.iter().all(|s| s.echo_seq > 0 && s.echo_send_time_ns > 0));
        drop(conn);
        srv.stop();
    });
}

/// Phase lock: a master that steers its sends by the waits the server reports has each sample
/// wait the margin for the servo tick that takes it, so the law uses the operator's hand as it
/// was a margin ago, not as it was up to a period ago at whatever phase the join gave, and the
/// force computed from it is back before the master's next tick. Over the second half of 6 s
/// at 1 kHz, holding the lock: the median wait in the server is the margin (150 µs) to within
/// 50 µs, and at least 90 % of the exchanges come back within the period. Should the machine's
/// jitter exceed the margin, the lock lets go as it should, to the middle of the period: then
/// the median wait is half a period to within 150 µs, and still 90 % come back in time. A
/// master without the lock is driven beside it, for the figures (its wait is wherever its phase
/// fell). Judged in up to three runs (`in_up_to_runs`): a real-time claim on a shared machine.
#[test]
fn a_phase_locked_masters_samples_wait_the_margin_for_the_servo_tick() {
    let _rt = teleop_tests::real_time();
    let margin = Duration::from_micros(150);
    teleop_tests::in_up_to_runs(3, || {
        let srv = server();
        let sc = builtin("umif-assist");
        let drive = |lock: Option<Duration>| {
            let mut conn = Connection::join(
                srv.control_addr,
                "test",
                SECRET,
                ScenarioRequest::Builtin { name: "umif-assist".into() },
            )
            .expect("join");
            conn.phase_margin = lock;
            let mut master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
            teleop_client::drive(&mut conn, &mut master, 6.0).expect("drive")
        };
        let unlocked = drive(None);
        let locked = drive(Some(margin));
        teleop_tests::servo_deadlines_missed(&srv);
        srv.stop();
        let period = 1_000_000i64;
        let figures = |r: &teleop_client::DriveReport| {
            let tail = &r.exchanges[r.exchanges.len() / 2..];
            let mut waits: Vec<i64> = tail.iter().map(|e| e.wait_ns).collect();
            waits.sort_unstable();
            let within = tail.iter().filter(|e| e.total_rtt() < period).count() as f64 / tail.len() as f64;
            let mut totals: Vec<i64> = tail.iter().map(|e| e.total_rtt()).collect();
            totals.sort_unstable();
            (within, waits[waits.len() / 2], totals[totals.len() / 2], tail.len())
        };
        let (within, wait, total, n) = figures(&locked);
        let (u_within, u_wait, u_total, _) = figures(&unlocked);
        let state = locked.lock.as_ref().map(|l| l.state());
        println!(
            "phase locked ({state:?}): {:.1} % of {n} exchanges back within the period, median wait {:.1} µs, \
             median total RTT {:.1} µs; unlocked: {:.1} %, {:.1} µs, {:.1} µs",
            within * 100.0,
            wait as f64 / 1e3,
            total as f64 / 1e3,
            u_within * 100.0,
            u_wait as f64 / 1e3,
            u_total as f64 / 1e3
        );
        assert!(unlocked.lock.is_none(), "a master without a margin runs without a lock");
        assert!(within >= 0.9, "only {:.1} % of the exchanges came back before the next tick", within * 100.0);
        match state {
            Some(teleop_client::LockState::Released { spread_ns }) => {
                assert!(spread_ns * 2 > margin.as_nanos() as i64, "released for a spread of {spread_ns} ns");
                assert!((wait - period / 2).abs() <= 150_000, "released, yet the median wait is {wait} ns");
            }
            Some(_) => {
                assert!(
                    (wait - margin.as_nanos() as i64).abs() <= 50_000,
                    "median wait {wait} ns against a margin of 150 µs"
                )
            }
            None => panic!("a master given a margin ran without a lock"),
        }
    });
}

/// A client that stops sending (killed, cable pulled) puts its session in the safe state: the
/// server's samples say so, and the force they carry ramps to exactly zero.
#[test]
fn silent_master_goes_to_the_safe_state() {
    let _rt = teleop_tests::real_time();
    let srv = server();
    let (got, conn) = run_master(srv.control_addr, "umif-assist", 3.0, 2.0);
    let safe_at = got.iter().position(|s| s.state.safe_state).expect("never reported the safe state");
    let after = &got[safe_at..];
    assert!(after.len() > 500, "too few samples after the trip");
    let last = after.last().unwrap();
    assert!(last.state.watchdog && last.state.safe_state);
    assert_eq!([last.force[0], last.force[1]], [0.0, 0.0], "force not ramped to zero");
    assert!(srv.servo_stats().ticks_per_thread() > 2500);
    drop(conn);
    srv.stop();
}

/// The clock estimates of a served session over loopback, from both ends, against the truth
/// this process can read. The two clocks are the same CLOCK_MONOTONIC counted from different
/// moments (the server's start, the client's join), so the true offset is whatever lies between
/// those and exactly constant; read here from both clocks back to back, it is known to a few µs.
/// Each end's estimate is within a millisecond of it, and within the bound it states: half the
/// round trip it came from (tens of µs on loopback), which holds whatever the paths since every
/// send is stamped before it happens and every arrival after. The server's round trips are what
/// the client measured: the floor each end's offset comes from within half of the other's, the
/// median its one-way estimates halve within the client's range. A drift is that of a clock
/// against itself: none, give or take the noise of a few seconds' offsets. No real exchange is
/// impossible.
#[test]
fn both_ends_estimate_the_clock_offset_and_the_delays() {
    let _rt = teleop_tests::real_time();
    use teleop_core::clock::{ClockEstimator, Quad, Side};
    use teleop_tests::{http_get, metric};
    let config = ServerConfig {
        metrics: Some("127.0.0.1:0".parse().unwrap()),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    };
    let srv = Server::start(config).expect("server starts");
    let sc = builtin("umif-assist");
    let mut conn =
        Connection::join(srv.control_addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
            .expect("join");
    let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
    // Six seconds: five drift blocks closed, one more than a drift needs.
    let report = teleop_client::drive(&mut conn, &mut master, 6.0).expect("drive");
    let (a, client_now, b) = (srv.clock_ns(), conn.now_ns(), srv.clock_ns());
    let truth_ns = client_now as f64 - (a as f64 + b as f64) / 2.0;
    let page = http_get(srv.metrics_addr.expect("metrics served"), b"GET /metrics HTTP/1.0\r\n\r\n");
    let id = format!("session=\"{:016x}\"", conn.session);
    let get = |name: &str| metric(&page, &format!("{name}{{{id}}}"));
    let server_offset_ns = get("teleop_session_clock_offset_seconds") * 1e9;
    let server_bound_ns = get("teleop_session_clock_offset_bound_seconds") * 1e9;
    let (up_ns, down_ns) =
        (get("teleop_session_one_way_up_seconds") * 1e9, get("teleop_session_one_way_down_seconds") * 1e9);
    let mut client = ClockEstimator::new(Side::Client);
    for e in &report.exchanges {
        client.feed(Quad { t1: e.t1, t2: e.t2, t3: e.t3, t4: e.t4 }).expect("a real exchange is possible");
    }
    let c = client.estimate().expect("the client had exchanges");
    println!(
        "true offset {:.3} ms (read to ±{:.1} µs); server: {:+.1} µs off, ±{:.1} µs, one way {:.1} µs each; client: {:+.1} µs off, {c}",
        truth_ns / 1e6,
        (b - a) as f64 / 2e3,
        (server_offset_ns - truth_ns) / 1e3,
        server_bound_ns / 1e3,
        up_ns / 1e3,
        (c.offset_ns - truth_ns) / 1e3,
    );
    assert!((server_offset_ns - truth_ns).abs() < 1e6, "server's offset {server_offset_ns} ns, truth {truth_ns} ns");
    assert!((c.offset_ns - truth_ns).abs() < 1e6, "client's offset {} ns, truth {truth_ns} ns", c.offset_ns);
    let read_to = (b - a) as f64 / 2.0;
    assert!((server_offset_ns - truth_ns).abs() <= server_bound_ns + read_to, "outside the server's bound");
    assert!((c.offset_ns - truth_ns).abs() <= c.offset_bound_ns + read_to, "outside the client's bound");
    assert_eq!(up_ns, down_ns, "the one-way figures are the symmetric estimate");
    let mut net: Vec<i64> = report.exchanges.iter().map(|e| e.network_rtt()).collect();
    let p = teleop_client::drive::percentiles(&mut net, &[0.0, 0.5, 1.0]);
    let [client_min, client_p50, client_max] = [p[0], p[1], p[2]].map(|ns| ns as f64);
    let server_p50 = metric(&page, &format!("teleop_session_rtt_seconds{{{id},quantile=\"0.5\"}}")) * 1e9;
    let (server_floor, client_floor) = (2.0 * server_bound_ns, 2.0 * c.offset_bound_ns);
    let last_second = up_ns + down_ns;
    println!(
        "net RTT, client-measured: p50 {:.1} µs, min {:.1}, max {:.1}, its estimator's floor {:.1}; \
         server-measured: p50 {:.1} µs, its estimator's floor {:.1}, median {:.1}",
        client_p50 / 1e3,
        client_min / 1e3,
        client_max / 1e3,
        client_floor / 1e3,
        server_p50 / 1e3,
        server_floor / 1e3,
        last_second / 1e3
    );
    // Each estimator's floor: the round trip its offset comes from, the least-queued of its
    // last second's — no shorter than half the shortest round trip the client measured (the
    // server stamps its own exchanges), no longer than the run's median. (The two floors come from different seconds: on a machine whose host takes CPU
    // in bursts one second's least-queued exchange can be half again another's, as a CI run
    // measured, 25.6 µs against 17.0 µs; their ratio is printed.)
    println!("floors: the server's / the client's {:.2}", server_floor / client_floor);
    for (who, floor) in [("server", server_floor), ("client", client_floor)] {
        assert!(
            (0.5 * client_min..=client_p50).contains(&floor),
            "the {who}'s floor {floor} ns outside the run's round trips [min {client_min}, p50 {client_p50}] ns"
        );
    }
    // A second's median on a shared machine is that second's load: only the range is the path's.
    assert!((client_min..=client_max).contains(&last_second), "the server's last second: {last_second} ns");
    for drift in [metric(&page, &format!("teleop_session_clock_drift_ppm{{{id}}}")), c.drift_ppm.expect("five blocks")]
    {
        assert!(drift.abs() < 100.0, "a clock against itself drifts {drift} ppm");
    }
    for reason in ["backwards", "hold_exceeds_round_trip", "out_of_range"] {
        assert_eq!(
            metric(&page, &format!("teleop_session_clock_rejected_total{{{id},reason=\"{reason}\"}}")),
            0.0,
            "{reason}"
        );
    }
    conn.finish().expect("leave");
    srv.stop();
}

/// Malformed, truncated, oversized, wrong-version, unknown-session, unauthenticated, forged
/// and replayed datagrams are dropped and counted by reason; the session streaming beside them
/// is not disturbed.
#[test]
fn bad_datagrams_are_dropped_and_counted() {
    let _rt = teleop_tests::real_time();
    let srv = server();
    let stream = srv.stream_addr;
    let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
    let sample = |session: u64| teleop_protocol::MasterSample {
        session,
        seq: 1_000_000,
        send_time_ns: 1,
        dim: 2,
        position: [0.5, -0.2, 0.0, 0.0, 0.0, 0.0],
        velocity: [0.0; 6],
        wrench: [0.0; 6],
        wrench_measured: false,
        force_not_rendered: false,
        clutch: false,
        deadman: true,
        echo_server_send_ns: 0,
        hold_ns: 0,
        link: Default::default(),
    };
    let mut rounds = 0u64;
    let (got, conn) = run_master_with(srv.control_addr, "umif-assist", 4.0, 4.0, |k, conn| {
        if k < 500 || k % 50 != 0 || rounds == 40 {
            return;
        }
        rounds += 1;
        let mut forged = [0u8; teleop_protocol::MASTER_LEN];
        sample(conn.session).encode(&teleop_protocol::SessionKey::new(&[9; 32]), &mut forged);
        let mut unsigned = forged;
        unsigned[teleop_protocol::MASTER_LEN - 16..].fill(0);
        let mut junk = [0x55u8; teleop_protocol::MASTER_LEN];
        junk[..4].copy_from_slice(b"XXXX");
        let mut other_version = forged;
        other_version[4] = 2; // a version-2 client
        let mut stranger = [0u8; teleop_protocol::MASTER_LEN];
        sample(42).encode(&teleop_protocol::SessionKey::new(&[9; 32]), &mut stranger);
        let mut oversized = [0u8; teleop_protocol::MASTER_LEN + 100];
        oversized[..teleop_protocol::MASTER_LEN].copy_from_slice(&forged);
        for d in [
            &junk[..],
            b"garbage",
            &forged[..100],
            &oversized[..],
            &other_version[..],
            &stranger[..],
            &forged[..],
            &unsigned[..],
        ] {
            sock.send_to(d, stream).unwrap();
        }
        conn.resend_last().unwrap(); // a replay of the session's own last datagram
    });
    // Let the receive thread drain before reading the counters.
    std::thread::sleep(Duration::from_millis(100));
    let c = srv.counters();
    for (reason, n) in [
        ("bad_magic", 40),
        ("bad_length", 120),
        ("unsupported_version", 40),
        ("unknown_session", 40),
        ("bad_tag", 80),
        ("replayed", 40),
    ] {
        assert_eq!(c.dropped(reason), n, "{reason}");
    }
    let tail = &got[got.len() - 1000..];
    let e12 = tail.iter().map(|s| norm2(&s.e12)).fold(0.0, f64::max);
    assert!(e12 < 5e-3, "the honest session was disturbed: ‖e12‖ {e12}");
    drop(conn);
    srv.stop();
}

/// Joining with a wrong secret or an unknown credential is refused alike (the refusal does not
/// tell which ids exist), an unknown scenario or a scenario at another servo rate with the
/// reason and the field; /metrics counts the failed proofs.
#[test]
fn bad_joins_are_refused_with_reasons() {
    let _rt = teleop_tests::real_time();
    let srv = Server::start(ServerConfig {
        metrics: Some("127.0.0.1:0".parse().unwrap()),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .unwrap();
    let a = srv.control_addr;
    let refusal = |id: &str, secret: &[u8]| match Connection::join(
        a,
        id,
        secret,
        ScenarioRequest::Builtin { name: "umif-assist".into() },
    ) {
        Err(JoinError::Refused { field, reason, .. }) => (field, reason),
        other => panic!("{id}: not refused: {:?}", other.err()),
    };
    let wrong = refusal("test", b"wrong-secret");
    assert_eq!(wrong, (Some("proof".to_string()), "the credential or its proof is not valid".to_string()));
    assert_eq!(refusal("nobody", SECRET), wrong, "an unknown id is refused as a wrong secret is");
    let page = teleop_tests::http_get(srv.metrics_addr.unwrap(), b"GET /metrics HTTP/1.0\r\n\r\n");
    assert_eq!(teleop_tests::metric(&page, "teleop_auth_total{outcome=\"failed\"}"), 2.0);
    match Connection::join(a, "test", SECRET, ScenarioRequest::Builtin { name: "nope".into() }) {
        Err(JoinError::Refused { field: Some(f), .. }) => assert_eq!(f, "scenario.name"),
        other => panic!("unknown scenario: {:?}", other.err()),
    }
    let text = scenario::builtin("umif-assist").unwrap().replace("rate_hz = 1000", "rate_hz = 2000");
    match Connection::join(a, "test", SECRET, ScenarioRequest::Toml { text }) {
        Err(JoinError::Refused { field: Some(f), reason, .. }) => assert_eq!(f, "run.rate_hz", "{reason}"),
        other => panic!("other rate: {:?}", other.err()),
    }
    srv.stop();
}

/// 32 clients at 1 kHz for 10 s, each with its own session: every session stays coordinated
/// (tail ‖e₁₂‖ < 1 cm even with 32 real-time client threads sharing two cores with the server),
/// every client's round trips are measured, and no datagram is unaccounted for — what the
/// clients sent, the server received and accepted (or counted as late); what the server sent,
/// the clients received.
/// Judged in up to three runs (`in_up_to_runs`): a real-time claim on a shared machine.
#[test]
fn thirty_two_clients_at_1khz_for_10s() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(3, || {
        use std::sync::atomic::Ordering::Relaxed;
        let srv = server();
        let addr = srv.control_addr;
        let kernel_drops_before = udp_receive_buffer_errors();
        let clients: Vec<_> = (0..32)
            .map(|_| {
                std::thread::spawn(move || {
                    let sc = builtin("umif-assist");
                    let mut conn =
                        Connection::join(addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
                            .expect("join");
                    // 32 clients in one process on two cores: the wait that wakes once a tick
                    // (`Downlink::precise_wait`), or their second wake-ups starve the server.
                    conn.down.precise_wait = false;
                    let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
                    let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
                    let mut report = teleop_client::drive(&mut conn, &mut master, 10.0).expect("drive");
                    report.received += conn.finish().expect("leave");
                    (report.refused, report.late) = (conn.down.refused, conn.down.late);
                    (report, conn.session)
                })
            })
            .collect();
        let results: Vec<_> = clients.into_iter().map(|c| c.join().expect("client thread")).collect();
        std::thread::sleep(Duration::from_millis(100));
        let c = srv.counters();
        let sent: u64 = results.iter().map(|(r, _)| r.sent).sum();
        teleop_tests::servo_deadlines_missed(&srv);
        let received: u64 = results.iter().map(|(r, _)| r.received + r.refused + r.late).sum();
        let dropped: u64 = c.dropped.lock().unwrap().values().sum();
        println!(
            "32 clients: sent {sent}, server rx {} (accepted {}, late {}, dropped {dropped}), server tx {}, clients rx {received}, servo overruns {}",
            c.received.load(Relaxed),
            c.accepted.load(Relaxed),
            c.late.load(Relaxed),
            c.sent.load(Relaxed),
            srv.servo_stats().overruns
        );
        // Loopback loses nothing in flight; a datagram the kernel could not queue (a receiver
        // descheduled too long) is counted by the kernel as a receive-buffer error.
        let kernel_drops = udp_receive_buffer_errors() - kernel_drops_before;
        println!("kernel UDP receive-buffer drops: {kernel_drops}");
        assert_eq!(
            sent - c.received.load(Relaxed) + c.sent.load(Relaxed) - received,
            kernel_drops,
            "datagrams unaccounted for"
        );
        assert_eq!(c.accepted.load(Relaxed) + c.late.load(Relaxed) + dropped, c.received.load(Relaxed));
        assert_eq!(dropped, 0);
        assert!(kernel_drops * 1000 < sent, "more than 0.1 % dropped by the kernel: {kernel_drops}");
        let mut all_rtt: Vec<i64> = Vec::new();
        for (i, (r, session)) in results.iter().enumerate() {
            assert_eq!(r.refused, 0, "client {i}");
            // A server tick that finds two new samples from a client uses (and echoes) only the
            // newest, so not every sample gets its own round trip; at least half do.
            assert!(
                r.exchanges.len() as f64 > 0.5 * r.sent as f64,
                "client {i}: only {} RTTs for {} samples",
                r.exchanges.len(),
                r.sent
            );
            assert!(
                r.e12_max_tail < 1e-2,
                "client {i} (session {session:x}) lost coordination: ‖e12‖ {}",
                r.e12_max_tail
            );
            all_rtt.extend(r.exchanges.iter().map(|e| e.total_rtt()));
        }
        let p = teleop_client::drive::percentiles(&mut all_rtt, &[0.5, 0.99, 1.0]);
        println!(
            "RTT over {} exchanges: p50 {} µs, p99 {} µs, max {} µs",
            all_rtt.len(),
            p[0] / 1000,
            p[1] / 1000,
            p[2] / 1000
        );
        drop(results);
        srv.stop();
    });
}

/// The kernel's count of UDP datagrams dropped for lack of receive-buffer space (all sockets).
fn udp_receive_buffer_errors() -> u64 {
    let snmp = std::fs::read_to_string("/proc/net/snmp").expect("/proc/net/snmp");
    let mut udp = snmp.lines().filter(|l| l.starts_with("Udp:"));
    let (names, values) = (udp.next().expect("Udp header"), udp.next().expect("Udp values"));
    let col = names.split_whitespace().position(|n| n == "RcvbufErrors").expect("RcvbufErrors column");
    values.split_whitespace().nth(col).and_then(|v| v.parse().ok()).expect("RcvbufErrors value")
}

/// Through an impairment proxy — 2 ± 1 ms delay each way, 5 % loss, 2 % duplicates, 5 %
/// reordered by an extra 3 ms, both directions — coordination degrades but stays bounded
/// (tail ‖e₁₂‖ below 2 cm), and the server names what it saw: duplicates refused as replays,
/// reordered samples counted late, losses counted as skipped sequence numbers.
#[test]
fn impaired_link_degrades_coordination_boundedly() {
    let _rt = teleop_tests::real_time();
    use std::sync::atomic::Ordering::Relaxed;
    use teleop_client::impair::{Impairment, Proxy};
    let srv = server();
    let imp = Impairment { delay_ms: 2.0, jitter_ms: 1.0, loss: 0.05, duplicate: 0.02, reorder: 0.05, reorder_ms: 3.0 };
    let proxy = Proxy::symmetric(srv.stream_addr, imp, 7).unwrap();
    let sc = builtin("umif-assist");
    let mut conn = Connection::join_via(
        srv.control_addr,
        "test",
        SECRET,
        ScenarioRequest::Builtin { name: "umif-assist".into() },
        Some(proxy.addr),
    )
    .expect("join");
    let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
    let r = teleop_client::drive(&mut conn, &mut master, 8.0).expect("drive");
    conn.finish().unwrap();
    let c = srv.counters();
    let proxied = proxy.stats.total();
    let mut rtt: Vec<i64> = r.exchanges.iter().map(|e| e.total_rtt()).collect();
    let p = teleop_client::drive::percentiles(&mut rtt, &[0.5, 0.99]);
    println!(
        "impaired: tail ‖e12‖ {:.3e} m; server: replayed {}, late {}, skipped {}; proxy dropped {}, duplicated {}, reordered {}; RTT p50 {} µs p99 {} µs; client late {}",
        r.e12_max_tail,
        c.dropped("replayed"),
        c.late.load(Relaxed),
        c.skipped.load(Relaxed),
        proxied.dropped,
        proxied.duplicated,
        proxied.reordered,
        p[0] / 1000,
        p[1] / 1000,
        r.late,
    );
    assert!(r.e12_max_tail < 2e-2, "coordination lost: ‖e12‖ {}", r.e12_max_tail);
    assert!(!r.safe_state_seen, "a 2 ms link should never trip the 30 ms watchdog");
    assert!(
        c.dropped("replayed") > 0 && c.late.load(Relaxed) > 0 && c.skipped.load(Relaxed) > 0,
        "impairments not seen"
    );
    assert!(p[0] > 4_000_000, "RTT p50 {} ns does not include the 2 × 2 ms delay", p[0]);
    std::thread::sleep(Duration::from_millis(50));
    let ended = srv.ended_sessions();
    let (_, per) = ended.iter().find(|(id, _)| *id == conn.session).expect("the session's own counters");
    println!("session counters: {per:?}");
    assert!(per.late > 0 && per.lost > 0 && per.refused > 0, "per-session counters missed the impairments: {per:?}");
    // Every datagram sent is accepted, late or counted lost — except trailing ones the proxy
    // dropped (5 % each): a receiver sees a loss only when a later datagram arrives, and none
    // follows the last. Three trailing losses in a row are a 1-in-160 000 event.
    let counted = per.accepted + per.late + per.lost;
    assert!(counted <= r.sent && r.sent - counted <= 3, "per-session accounting: {per:?} for {} sent", r.sent);
    // The server's totals are the sum of its sessions' (here one): a late sample that was
    // counted lost is taken off both.
    let totals = (c.accepted.load(Relaxed), c.late.load(Relaxed), c.skipped.load(Relaxed));
    assert_eq!(totals, (per.accepted, per.late, per.lost), "global (accepted, late, lost) vs the session's");
    drop(proxy);
    srv.stop();
}

/// Every tick of a served session is recorded, off the servo thread, without a gap: the
/// recording's ticks are 0, 1, …, N−1 for the whole session, their slave states are those the
/// client was sent, and the independent Python reader decodes all N.
#[test]
fn served_sessions_are_recorded_without_dropped_ticks() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("served-recording");
    let srv = Server::start(ServerConfig {
        max_sessions: 4,
        record_dir: Some(dir.clone()),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .unwrap();
    let (got, mut conn) = run_master(srv.control_addr, "umif-assist", 3.0, 3.0);
    let session = conn.session;
    conn.finish().unwrap();
    srv.stop();
    let path = dir.join(format!("session-{session:016x}.mcap"));
    let rec = teleop_server::record::read(&path).expect("recording readable");
    let n = rec.ticks.len();
    assert!(n >= 2900, "only {n} ticks recorded");
    assert!(rec.ticks.iter().enumerate().all(|(i, t)| t.k == i as u64), "the recording has gaps");
    // Everything the client was sent is in the recording, bit for bit.
    let recorded: std::collections::HashSet<[u64; 2]> = rec.ticks.iter().map(|t| t.x_s.map(f64::to_bits)).collect();
    let mut checked = 0;
    for s in &got {
        let x = [s.slave_position[0].to_bits(), s.slave_position[1].to_bits()];
        assert!(recorded.contains(&x), "server sample {} is not in the recording", s.seq);
        checked += 1;
    }
    // The client keeps the newest sample of each of its ticks, so a client loop woken late
    // skips some (one CI run kept 2,146 of 3,000); this only guards against a vacuous check.
    assert!(checked > 1000, "only {checked} samples matched to recorded ticks");
    let out = std::process::Command::new(teleop_tests::python())
        .arg(teleop_tests::workspace_root().join("tests/py/check_recording.py"))
        .arg(&path)
        .arg(n.to_string())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "python reader: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A master whose connection is lost (the process killed: no `leave`) can resume its session
/// within the grace period from a new connection: the server had it in the safe state, takes
/// the new key, walks the slave back and restarts the law, and coordination is regained; its
/// clock estimate is of the new connection's clock alone. The old key no longer works, and a
/// resume of a session nobody lost is refused.
/// Judged in up to three runs (`in_up_to_runs`): a real-time claim on a shared machine.
#[test]
fn a_lost_session_resumes_from_a_new_connection() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(3, || {
        let srv = server();
        let sc = builtin("umif-assist");
        let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
        let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
        let mut first =
            Connection::join(srv.control_addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
                .unwrap();
        let session = first.session;
        teleop_client::drive(&mut first, &mut master, 2.0).unwrap();
        match Connection::resume(srv.control_addr, "test", SECRET, session) {
            Err(JoinError::Refused { field: Some(f), .. }) => assert_eq!(f, "resume", "resumed a live session"),
            other => panic!("resume of a live session: {:?}", other.err()),
        }
        drop(first); // the connection is lost, not left
        std::thread::sleep(Duration::from_millis(300));
        let mut second =
            Connection::resume(srv.control_addr, "test", SECRET, session).expect("resume within the grace period");
        assert_eq!(second.session, session);
        // The law restarts from the master with its assist, so its 3 s pull-in comes again (a max
        // ‖e₁₂‖ of about 12 mm, DESIGN.md); the tail (the last quarter) must start after it even
        // when the re-synchronisation takes a while on a loaded machine: 8 s, the tail from 6 s.
        let r = teleop_client::drive(&mut second, &mut master, 8.0).unwrap();
        teleop_tests::servo_deadlines_missed(&srv);
        println!(
            "after resuming: tail max ‖e12‖ {:.3e} m while running, {} server samples, {} of the tail's in the safe state",
            r.e12_max_tail, r.received, r.safe_tail
        );
        assert!(r.safe_state_seen, "the lost session was not in the safe state when resumed");
        assert!(r.e12_max_tail < 5e-3, "coordination not regained after resuming: ‖e12‖ {}", r.e12_max_tail);
        // The new connection's clock starts at the resume: the server's estimate is of it alone.
        let (a, now, b) = (srv.clock_ns(), second.now_ns(), srv.clock_ns());
        let truth_ns = now as f64 - (a as f64 + b as f64) / 2.0;
        let snapshot = srv.snapshot();
        let clock = snapshot.sessions.iter().find(|s| s.id == session).and_then(|s| s.clock).expect("a clock estimate");
        let drift = clock.drift_ppm.expect("8 s of blocks");
        println!(
            "after resuming: clock offset {:+.1} µs off the truth, drift {drift:+.1} ppm",
            (clock.offset_ns - truth_ns) / 1e3
        );
        assert!((clock.offset_ns - truth_ns).abs() < 1e6, "offset {} ns, truth {truth_ns} ns", clock.offset_ns);
        assert!(drift.abs() < 100.0, "the old connection's clock is in the drift: {drift} ppm");
        second.finish().unwrap();
        std::thread::sleep(Duration::from_millis(50));
        assert!(srv.active_sessions() == 0, "a left session lingers");
        srv.stop();
    });
}

/// Reads a control connection's lines until the server closes it (at most `secs` seconds).
fn lines_until_closed(stream: &mut std::net::TcpStream, secs: u64) -> Vec<String> {
    use std::io::Read;
    stream.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
    let (mut got, mut buf) = (Vec::new(), [0u8; 4096]);
    let give_up = Instant::now() + Duration::from_secs(secs);
    while Instant::now() < give_up {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => got.extend_from_slice(&buf[..n]),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(_) => break,
        }
    }
    assert!(Instant::now() < give_up, "the server did not close the connection within {secs} s");
    String::from_utf8_lossy(&got).lines().map(str::to_string).collect()
}

/// Hundreds of requests in one write — nonsense, then `leave` — are each answered, in order,
/// and the connection closes; two joins and a leave in one write give one session, refuse the
/// second join and end the first: nothing a client pipelines can hang its connection's thread
/// or leave a session behind.
#[test]
fn pipelined_requests_are_answered_in_order_and_leave_nothing_behind() {
    use std::io::Write;
    use teleop_protocol::control::{self, ClientMsg, ServerMsg};
    use teleop_protocol::handshake;
    let _rt = teleop_tests::real_time();
    let srv = server();
    let mut c = std::net::TcpStream::connect(srv.control_addr).unwrap();
    let mut bytes = b"x\n".repeat(300);
    bytes.extend(control::to_line(&ClientMsg::Leave {}).as_bytes());
    c.write_all(&bytes).unwrap();
    let lines = lines_until_closed(&mut c, 10);
    assert_eq!(lines.len(), 300, "one refusal per nonsense line, none lost");
    assert!(lines.iter().all(|l| l.contains("not a valid message")), "{:?}", &lines[..3]);

    // The handshake takes a round trip (the proof answers the server's challenge); what
    // follows it is pipelined.
    let mut c = std::net::TcpStream::connect(srv.control_addr).unwrap();
    let cn = [3u8; control::NONCE_LEN];
    let hello = ClientMsg::Hello {
        version: teleop_protocol::PROTOCOL_VERSION,
        credential_id: "test".into(),
        nonce: control::hex(&cn),
    };
    c.write_all(control::to_line(&hello).as_bytes()).unwrap();
    let mut challenge = String::new();
    std::io::BufRead::read_line(&mut std::io::BufReader::new(c.try_clone().unwrap()), &mut challenge).unwrap();
    let Ok(ServerMsg::Challenge { nonce, salt, kdf }) = control::parse_server(challenge.trim_end()) else {
        panic!("no challenge: {challenge}")
    };
    let (sn, salt) = (handshake::parse_hex(&nonce).unwrap(), handshake::parse_hex(&salt).unwrap());
    let proof = handshake::ClientProof::new(SECRET, "test", &salt, kdf, &cn, &sn).unwrap();
    let join = || {
        control::to_line(&ClientMsg::Join {
            client: "test".into(),
            proof: control::hex(&proof.proof),
            scenario: ScenarioRequest::Builtin { name: "umif-assist".into() },
            resume: None,
            watch_port: None,
        })
    };
    let pipelined = join() + &join() + &control::to_line(&ClientMsg::Leave {});
    c.write_all(pipelined.as_bytes()).unwrap();
    let lines = lines_until_closed(&mut c, 10);
    let msgs: Vec<ServerMsg> = lines.iter().map(|l| control::parse_server(l).unwrap()).collect();
    let ServerMsg::Joined { session, .. } = msgs[0] else { panic!("{msgs:?}") };
    assert!(matches!(&msgs[1], ServerMsg::Refused { reason, .. } if reason == "this connection already has a session"));
    assert!(matches!(&msgs[2], ServerMsg::Event { what, .. } if what == "ended"), "{msgs:?}");
    assert_eq!(srv.active_sessions(), 0, "the session left with its connection");
    // The session's counters join the ended list after its `ended` event is told (the end's
    // last step): on a loaded machine the client can read the event first.
    let until = Instant::now() + Duration::from_secs(2);
    while srv.ended_sessions().is_empty() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(srv.ended_sessions().iter().map(|(id, _)| *id).collect::<Vec<_>>(), vec![session]);
    srv.stop();
}

/// A simulated master driven for `seconds` on a thread of its own, returned once it has joined.
fn spawn_master(addr: SocketAddr, seconds: f64) -> std::thread::JoinHandle<teleop_client::DriveReport> {
    let (joined, wait) = std::sync::mpsc::channel();
    let master = std::thread::spawn(move || {
        let sc = builtin("umif-assist");
        let mut conn = Connection::join(addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
            .expect("join");
        joined.send(()).unwrap();
        let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
        let mut m = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
        let mut r = teleop_client::drive(&mut conn, &mut m, seconds).expect("drive");
        r.refused = conn.down.refused;
        conn.finish().expect("leave");
        r
    });
    wait.recv().expect("the master joined");
    master
}

/// Sessions spread over two servo threads: four masters join one after another and go two to
/// each thread (admission puts each on the least loaded); two of them leave, from different
/// threads, and the two who join next take their slots, each on the thread the other's slot
/// was on (the free slots are handed out last freed first, the threads by load): the servo
/// thread a slot left lets go of it before the slot is handed on. Every session coordinates
/// as on one thread (tail ‖e₁₂‖ < 5 mm, the bound of the one-master test), both threads tick
/// all along, and once all have left neither runs a session.
/// Judged in up to three runs (`in_up_to_runs`): a real-time claim on a shared machine.
#[test]
fn sessions_spread_over_two_servo_threads_and_each_coordinates() {
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(3, || {
        let srv = Server::start(ServerConfig {
            servo_threads: 2,
            ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
        })
        .expect("server starts");
        let addr = srv.control_addr;
        // Joined one after another, so that each admission sees the ones before it: threads
        // 0, 1, 0, 1. The third (thread 0) leaves first, the fourth (thread 1) after it.
        let mut running: Vec<_> = [6.0, 6.0, 2.0, 2.5].into_iter().map(|s| spawn_master(addr, s)).collect();
        std::thread::sleep(Duration::from_millis(1000));
        let four = srv.servo_thread_sessions();
        std::thread::sleep(Duration::from_millis(2000));
        let two = srv.servo_thread_sessions();
        running.extend((0..2).map(|_| spawn_master(addr, 2.5)));
        std::thread::sleep(Duration::from_millis(1000));
        let again = srv.servo_thread_sessions();
        let reports: Vec<_> = running.into_iter().map(|t| t.join().unwrap()).collect();
        std::thread::sleep(Duration::from_millis(100));
        let after = srv.servo_thread_sessions();
        let ticks: Vec<u64> = srv.servo_thread_stats().iter().map(|t| t.ticks).collect();
        teleop_tests::servo_deadlines_missed(&srv);
        srv.stop();
        let tails: Vec<String> = reports.iter().map(|r| format!("{:.3}", r.e12_max_tail * 1e3)).collect();
        println!(
            "sessions per servo thread: four {four:?}, two {two:?}, four again {again:?}, after {after:?}; \
             ticks {ticks:?}; tail max ‖e12‖ (mm) {tails:?}"
        );
        assert_eq!(four, vec![2, 2], "four sessions, two per thread");
        assert_eq!(two, vec![1, 1], "one left each thread");
        assert_eq!(again, vec![2, 2], "the two who joined next went one to each thread");
        assert_eq!(after, vec![0, 0]);
        assert!(ticks.iter().all(|&t| t > 5000), "a servo thread did not tick all along: {ticks:?}");
        for (i, r) in reports.iter().enumerate() {
            assert_eq!(r.refused, 0, "master {i}");
            assert!(r.e12_max_tail < 5e-3, "master {i} lost coordination: ‖e12‖ {} m", r.e12_max_tail);
        }
    });
}
