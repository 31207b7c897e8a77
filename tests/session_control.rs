//! Session control on a running server, on loopback with real sockets: live reconfiguration at
//! a tick boundary, the session's events on the control channel and in the recording,
//! observers (subscribers to a session's stream) and what each credential's role lets it do.

use nalgebra::Vector2;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use teleop_client::{Connection, JoinError, Observer, SimMaster};
use teleop_core::credential::Role;
use teleop_core::sim::{scenario, Scenario};
use teleop_plants::StepConfig;
use teleop_protocol::control::{ScenarioRequest, ServerMsg};
use teleop_protocol::ServerSample;
use teleop_server::serve::{Server, ServerConfig};
use teleop_tests::{http_get, metric};

const SECRET: &[u8] = b"test-secret";
const TRAINER: &[u8] = b"trainer-secret";
const WATCHER: &[u8] = b"watcher-secret";

fn server(record_dir: Option<std::path::PathBuf>) -> Server {
    server_with(record_dir, None)
}

fn server_with(record_dir: Option<std::path::PathBuf>, metrics: Option<SocketAddr>) -> Server {
    let credentials = vec![
        ("test".into(), SECRET.to_vec()),
        ("trainer".into(), TRAINER.to_vec()),
        ("watcher".into(), WATCHER.to_vec()),
    ];
    let roles = vec![("trainer".into(), Role::Trainer), ("watcher".into(), Role::Observer)];
    let config =
        ServerConfig { max_sessions: 8, record_dir, metrics, roles, ..ServerConfig::loopback(1000.0, credentials) };
    Server::start(config).expect("server starts")
}

fn umif() -> Scenario {
    Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap()
}

/// A simulated master at 1 kHz in real time, rendering the force it gets back.
struct Master {
    conn: Connection,
    device: SimMaster,
    force: [f64; 2],
    k: u64,
    got: Vec<ServerSample>,
}

impl Master {
    fn join(addr: SocketAddr) -> Self {
        let sc = umif();
        let conn = Connection::join(addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
            .expect("join");
        let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
        let device = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
        Self { conn, device, force: [0.0; 2], k: 0, got: Vec::new() }
    }

    /// Runs `ticks` ticks, sending only when `send` says so.
    fn run(&mut self, ticks: u64, send: bool) {
        let start = Instant::now();
        for i in 0..ticks {
            let (x, xd, f) = self.device.sample();
            if send {
                self.conn.send(x, xd, f).expect("send");
            }
            if let Some((s, _)) = self.conn.receive() {
                self.force = [s.force[0], s.force[1]];
                self.got.push(s);
            }
            assert!(self.device.step(self.force, 1e-3), "the master plant diverged");
            self.k += 1;
            let deadline = start + Duration::from_micros(1000 * (i + 1));
            if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
                std::thread::sleep(wait);
            }
        }
    }
}

/// Gains, impedance and the assist change live: the server answers with the session tick the
/// change took effect at, the server samples show it from that tick on (assist flag), the
/// session stays coordinated, and the change is an event on the control channel and in the
/// recording. Settings that cannot change live, bad values and the other law are refused
/// with the setting named, and the session carries on untouched.
#[test]
fn live_reconfiguration_applies_at_a_tick_boundary() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("live-reconfiguration");
    let srv = server(Some(dir.clone()));
    let mut m = Master::join(srv.control_addr);
    m.run(1500, true);
    let tick = match m.conn.reconfigure(&["law.assist=false", "law.k_t=[12,12,12,12]", "law.ks=25"]).unwrap() {
        ServerMsg::Reconfigured { tick } => tick,
        other => panic!("reconfigure refused: {other:?}"),
    };
    assert!((1000..3000).contains(&tick), "took effect at session tick {tick}");
    for (set, field) in [
        (&["run.rate_hz=2000"][..], "run.rate_hz"),
        (&["law.kind=\"mif\""][..], "law.kind"),
        (&["slave.coulomb=[1,1]"][..], "slave.coulomb"),
        (&["law.ks=-3"][..], "set"),
        (&["law.alpha1=2"][..], "set"),
        (&["law.k_t=[1,2]"][..], "set"),
        (&[][..], "set"),
    ] {
        match m.conn.reconfigure(set).unwrap() {
            ServerMsg::Refused { field: Some(f), reason } => {
                assert_eq!(f, field, "{set:?}: {reason}");
                println!("{set:?} refused: {reason}");
            }
            other => panic!("{set:?} was not refused: {other:?}"),
        }
    }
    m.run(2500, true);
    let events = m.conn.events().unwrap();
    let reconf: Vec<_> = events.iter().filter(|e| e.what == "reconfigured").collect();
    assert_eq!(reconf.len(), 1, "events: {events:?}");
    assert_eq!(reconf[0].tick, tick);
    assert!(reconf[0].detail.contains("law.k_t"), "{:?}", reconf[0]);
    let assist_off = events.iter().find(|e| e.what == "assist").expect("no assist event");
    assert_eq!((assist_off.tick, assist_off.detail.as_str()), (tick, "off"));
    // Server samples carry no tick index, but the assist flag switches exactly once.
    let switches = m.got.windows(2).filter(|w| w[0].state.assist != w[1].state.assist).count();
    assert_eq!(switches, 1);
    assert!(m.got.first().unwrap().state.assist && !m.got.last().unwrap().state.assist);
    let tail = &m.got[m.got.len() - 1000..];
    let e12 = tail.iter().map(|s| (s.e12[0].powi(2) + s.e12[1].powi(2)).sqrt()).fold(0.0, f64::max);
    println!("after reconfiguring at tick {tick}: tail ‖e12‖ {e12:.3e} m");
    assert!(e12 < 5e-3, "not coordinated after the reconfiguration: ‖e12‖ {e12}");
    let session = m.conn.session;
    m.conn.finish().unwrap();
    let last = m.conn.events().unwrap();
    assert_eq!(last.last().map(|e| e.what.as_str()), Some("ended"), "the master was not told: {last:?}");
    srv.stop();
    let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
    let t = &rec.ticks;
    assert!(t[tick as usize - 1].assist && !t[tick as usize].assist, "the recording switches at another tick");
    let names: Vec<_> = rec.events.iter().map(|e| (e.what.as_str(), e.tick)).collect();
    assert!(names.contains(&("reconfigured", tick)) && names.contains(&("assist", tick)), "{names:?}");
    assert_eq!(rec.events.last().unwrap().what, "ended");
}

/// A master that falls silent: the client is told `safe_state` (within the 30 ms watchdog,
/// which the tick stamps show), then `master_back` and `resumed` when it streams again; the
/// recording holds the same events and the per-tick flags.
#[test]
fn watchdog_events_reach_the_client_and_the_recording() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("watchdog-events");
    let srv = server(Some(dir.clone()));
    let mut m = Master::join(srv.control_addr);
    m.run(1000, true);
    m.run(300, false);
    let safe = m.conn.wait_event("safe_state", Duration::from_secs(2)).unwrap().expect("no safe_state event");
    m.run(2000, true);
    let back = m.conn.wait_event("master_back", Duration::from_secs(2)).unwrap().expect("no master_back event");
    let resumed = m.conn.wait_event("resumed", Duration::from_secs(2)).unwrap().expect("no resumed event");
    assert!(safe.tick < back.tick && back.tick <= resumed.tick, "{safe:?} {back:?} {resumed:?}");
    let session = m.conn.session;
    m.conn.finish().unwrap();
    srv.stop();
    let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
    let t = &rec.ticks;
    let k = safe.tick as usize;
    assert!(!t[k - 1].safe_state && t[k].safe_state && t[k].watchdog, "the recorded flags switch elsewhere");
    // 30 ticks without a sample trip it: exactly the 30 up to it were held.
    assert!(t[k - 29..=k].iter().all(|x| x.held), "the watchdog tripped without 30 held ticks");
    assert!(!t[k - 30].held, "the watchdog tripped later than 30 ticks without a sample");
    assert!(!t[resumed.tick as usize].safe_state && t[resumed.tick as usize - 1].safe_state);
    // (From tick 500 on: a machine slow enough to start streaming 30 ms after the join would
    // add a safe state at the start.)
    let names: Vec<_> = rec.events.iter().filter(|e| e.tick > 500).map(|e| e.what.as_str()).collect();
    assert_eq!(names, ["safe_state", "master_back", "resumed", "ended"], "{:?}", rec.events);
    assert_eq!(rec.events.iter().find(|e| e.tick > 500).unwrap().tick, safe.tick);
    // The independent reader sees the same flags and events.
    let path = dir.join(format!("session-{session:016x}.mcap"));
    let out = std::process::Command::new(teleop_tests::python())
        .arg(teleop_tests::workspace_root().join("tests/py/check_recording.py"))
        .arg(&path)
        .arg(t.len().to_string())
        .output()
        .unwrap();
    assert!(out.status.success(), "python reader: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["safe_state_ticks"], t.iter().filter(|x| x.safe_state).count());
    let py_events: Vec<(String, u64)> = serde_json::from_value(report["events"].clone()).unwrap();
    let ours: Vec<(String, u64)> = rec.events.iter().map(|e| (e.what.clone(), e.tick)).collect();
    assert!(!ours.is_empty());
    assert_eq!(py_events, ours);
}

/// An observer (another credential, an observer's: a supervisor watching an operator) gets the
/// session's stream under its own key — the same server samples the master gets — and its
/// events, cannot reconfigure it, and is told when it ends. Bad observe requests are refused
/// with the field.
#[test]
fn observers_watch_a_session_read_only() {
    let _rt = teleop_tests::real_time();
    let srv = server(None);
    let mut m = Master::join(srv.control_addr);
    m.run(300, true);
    match Observer::<ServerSample>::connect(srv.control_addr, "watcher", b"wrong", m.conn.session) {
        Err(JoinError::Refused { field: Some(f), .. }) => assert_eq!(f, "proof"),
        other => panic!("a bad proof observed: {:?}", other.err()),
    }
    match Observer::<ServerSample>::connect(srv.control_addr, "watcher", WATCHER, m.conn.session ^ 1) {
        Err(JoinError::Refused { field: Some(f), .. }) => assert_eq!(f, "session"),
        other => panic!("observed a session that does not exist: {:?}", other.err()),
    }
    let mut obs =
        Observer::<ServerSample>::connect(srv.control_addr, "watcher", WATCHER, m.conn.session).expect("observe");
    assert_eq!(obs.session, m.conn.session);
    let watcher = std::thread::spawn(move || {
        let mut seen = Vec::new();
        obs.receive_until(Instant::now() + Duration::from_millis(2500), |s, _| seen.push(s)).unwrap();
        (obs, seen)
    });
    m.run(2000, true);
    m.run(200, false); // a safe state the observer should hear of
    let (mut obs, seen) = watcher.join().unwrap();
    assert!(seen.len() > 1500, "the observer got only {} samples", seen.len());
    assert_eq!(obs.down.refused, 0, "observer samples failed to authenticate");
    // The observer's samples are the master's, field for field, numbered alike; only the send
    // time is the observer's own (the servo thread sends the master's as soon as the tick has
    // computed it, the send thread the observers' after).
    let by_seq: std::collections::HashMap<u64, &ServerSample> = m.got.iter().map(|s| (s.seq, s)).collect();
    let mut same = 0;
    for s in &seen {
        if let Some(g) = by_seq.get(&s.seq) {
            assert!(s.send_time_ns >= g.send_time_ns, "sample {}: observed before it was sent to the master", s.seq);
            let as_sent_to_master = ServerSample { send_time_ns: g.send_time_ns, ..*s };
            assert_eq!(format!("{as_sent_to_master:?}"), format!("{g:?}"), "sample {} differs", s.seq);
            same += 1;
        }
    }
    assert!(same > 1000, "only {same} samples seen by both");
    match obs.try_reconfigure(&["law.assist=false"]).unwrap() {
        ServerMsg::Refused { reason, .. } => {
            assert_eq!(reason, "credential \"watcher\" (observer) may not reconfigure a session")
        }
        other => panic!("an observer reconfigured the session: {other:?}"),
    }
    assert!(obs.wait_event("safe_state", Duration::from_secs(1)).unwrap().is_some(), "observer missed safe_state");
    let master_events = m.conn.events().unwrap();
    assert!(master_events.iter().any(|e| e.what == "observer" && e.detail.contains("watcher")), "{master_events:?}");
    m.conn.finish().unwrap();
    assert!(obs.wait_event("ended", Duration::from_secs(2)).unwrap().is_some(), "observer not told the session ended");
    assert!(srv.counters().observed.load(std::sync::atomic::Ordering::Relaxed) >= seen.len() as u64);
    srv.stop();
}

/// A trainer's credential observes another credential's session and reconfigures it from its
/// observer's connection: the answer names the tick, the master and the trainer are told
/// (`reconfigured`, naming the trainer), and the recording holds it, as for the master's own
/// change. An observer's credential may not join.
#[test]
fn a_trainer_reconfigures_the_session_it_observes_and_an_observer_may_not_join() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("trainer-reconfigures");
    let srv = server(Some(dir.clone()));
    let mut m = Master::join(srv.control_addr);
    m.run(300, true);
    let session = m.conn.session;
    let mut coach = Observer::<ServerSample>::connect(srv.control_addr, "trainer", TRAINER, session).expect("observe");
    match coach.reconfigure(&["law.ks=-1"]).unwrap() {
        ServerMsg::Refused { field: Some(f), .. } => assert_eq!(f, "set", "the master's validation"),
        other => panic!("a bad value was taken: {other:?}"),
    }
    let tick = match coach.reconfigure(&["law.assist=false", "law.ks=25"]).unwrap() {
        ServerMsg::Reconfigured { tick } => tick,
        other => panic!("the trainer's change was refused: {other:?}"),
    };
    let detail = "law.assist=false law.ks=25 (by trainer trainer)";
    for (who, got) in [
        ("master", m.conn.wait_event("reconfigured", Duration::from_secs(2)).unwrap()),
        ("trainer", coach.wait_event("reconfigured", Duration::from_secs(2)).unwrap()),
    ] {
        let e = got.unwrap_or_else(|| panic!("the {who} was not told"));
        assert_eq!((e.tick, e.detail.as_str()), (tick, detail), "{who}");
    }
    match Connection::join(
        srv.control_addr,
        "watcher",
        WATCHER,
        ScenarioRequest::Builtin { name: "umif-assist".into() },
    ) {
        Err(JoinError::Refused { reason, .. }) => {
            assert_eq!(reason, "credential \"watcher\" (observer) may not join or resume a session, only observe")
        }
        other => panic!("an observer joined: {:?}", other.map(|c| c.session)),
    }
    m.run(300, true);
    m.conn.finish().unwrap();
    srv.stop();
    let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
    let recorded: Vec<_> =
        rec.events.iter().filter(|e| e.what == "reconfigured").map(|e| (e.tick, &e.detail)).collect();
    assert_eq!(recorded, [(tick, &detail.to_string())], "{:?}", rec.events);
}

/// `serve --metrics`: a Prometheus scrape shows the servo loop, the drop counters by reason
/// and, per session, its counters and its round trip as the server measures it from the echo
/// in every master sample (server → client → server, the client's hold taken out). Anything
/// but `GET /metrics` gets a 404, and a client that sends its request a byte at a time is cut
/// off after a second rather than holding the endpoint.
#[test]
fn metrics_are_served_in_the_prometheus_text_format() {
    let _rt = teleop_tests::real_time();
    let srv = server_with(None, Some("127.0.0.1:0".parse().unwrap()));
    let addr = srv.metrics_addr.expect("metrics served");
    let mut m = Master::join(srv.control_addr);
    m.run(1500, true);
    let forged = [0u8; teleop_protocol::MASTER_LEN];
    let sock = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    sock.send_to(&forged, srv.stream_addr).unwrap();
    std::thread::sleep(Duration::from_millis(50));
    assert!(http_get(addr, b"GET /secrets HTTP/1.0\r\n\r\n").starts_with("HTTP/1.0 404"));
    assert!(http_get(addr, b"\x00\xff garbage\r\n\r\n").starts_with("HTTP/1.0 404"));
    let slow = Instant::now();
    let mut dribble = std::net::TcpStream::connect(addr).unwrap();
    for _ in 0..30 {
        use std::io::Write;
        if dribble.write_all(b"G").is_err() {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    drop(dribble);
    let page = http_get(addr, b"GET /metrics HTTP/1.0\r\n\r\n");
    assert!(page.starts_with("HTTP/1.0 200"), "the endpoint did not recover from a slow client");
    println!("a slow client held the endpoint for at most {:?}", slow.elapsed());
    let page = http_get(addr, b"GET /metrics HTTP/1.1\r\nHost: x\r\n\r\n");
    assert!(page.starts_with("HTTP/1.0 200 OK\r\n"), "{page}");
    assert!(page.contains("Content-Type: text/plain; version=0.0.4"));
    let id = format!("session=\"{:016x}\"", m.conn.session);
    assert!(metric(&page, "teleop_servo_ticks_total") >= 1500.0);
    assert_eq!(metric(&page, "teleop_datagrams_dropped_total{reason=\"bad_magic\"}"), 1.0);
    assert_eq!(metric(&page, "teleop_sessions"), 1.0);
    let accepted = metric(&page, &format!("teleop_session_accepted_total{{{id}}}"));
    assert!(accepted > 1000.0, "{accepted} accepted");
    let n = metric(&page, &format!("teleop_session_rtt_seconds_count{{{id}}}"));
    let p50 = metric(&page, &format!("teleop_session_rtt_seconds{{{id},quantile=\"0.5\"}}"));
    let max = metric(&page, &format!("teleop_session_rtt_seconds{{{id},quantile=\"1\"}}"));
    println!("server-side RTT of the session: {n} round trips, p50 {:.1} µs, max {:.1} µs", p50 * 1e6, max * 1e6);
    // Every accepted sample after the first server sample carries an echo.
    assert!(n > 0.9 * accepted && n <= accepted, "{n} round trips for {accepted} samples");
    assert!(p50 > 0.0 && p50 <= max && max < 1.0, "p50 {p50} s, max {max} s");
    m.conn.finish().unwrap();
    srv.stop();
}

/// Thirty idle connections to the metrics endpoint do not delay a scrape (each scraper has a
/// thread of its own), and with a token a scrape without it is refused 401, with it served.
#[test]
fn scrapes_are_served_beside_idle_connections_and_need_the_token_when_there_is_one() {
    let _cpu = teleop_tests::cpu_bound();
    let srv = Server::start(ServerConfig {
        metrics: Some("127.0.0.1:0".parse().unwrap()),
        metrics_token: Some("a-long-metrics-token".into()),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .unwrap();
    let addr = srv.metrics_addr.unwrap();
    let idle: Vec<_> = (0..30).map(|_| std::net::TcpStream::connect(addr).unwrap()).collect();
    // Served while the thirty still hold their connections (each is cut after its second).
    let page = http_get(addr, b"GET /metrics HTTP/1.0\r\nAuthorization: Bearer a-long-metrics-token\r\n\r\n");
    assert!(page.starts_with("HTTP/1.0 200 OK"), "{page}");
    assert!(metric(&page, "teleop_servo_ticks_total") > 0.0);
    let idle_still_open = idle
        .iter()
        .filter(|s| {
            s.set_nonblocking(true).unwrap();
            let mut b = [0u8; 16];
            matches!(std::io::Read::read(&mut &**s, &mut b), Err(ref e) if e.kind() == std::io::ErrorKind::WouldBlock)
        })
        .count();
    println!("served with {idle_still_open} of 30 idle connections still open");
    assert!(idle_still_open > 0, "the idle connections were gone before the scrape: nothing was shown");
    let denied = http_get(addr, b"GET /metrics HTTP/1.0\r\n\r\n");
    assert!(denied.starts_with("HTTP/1.0 401") && !denied.contains("teleop_"), "{denied}");
    let wrong = http_get(addr, b"GET /metrics HTTP/1.0\r\nAuthorization: Bearer a-long-metrics-tokex\r\n\r\n");
    assert!(wrong.starts_with("HTTP/1.0 401"), "{wrong}");
    drop(idle);
    srv.stop();
}

/// The grasp as a slave-side task (supervisory mode): a supervisor opens it (it waits, sending
/// nothing, at its start pose), starts it, watches its task samples, pauses it (the samples
/// keep coming with the tick frozen), starts it again and lets it run out. The recording holds
/// every task tick once, 0 … N−1, and they are the headless run's, bit for bit; the events say
/// what happened and when. A master-only request (reconfigure) is refused on it.
#[test]
fn a_grasp_task_is_started_stopped_and_watched() {
    let _rt = teleop_tests::real_time();
    use teleop_client::Supervisor;
    let dir = teleop_tests::scratch("grasp-task");
    let srv = server(Some(dir.clone()));
    let mut sc =
        teleop_core::grasp::GraspScenario::from_toml(teleop_core::grasp::scenario::builtin("grasp").unwrap()).unwrap();
    sc.run.duration = 2.5;
    let text = sc.to_toml();
    match Supervisor::join(srv.control_addr, "test", SECRET, ScenarioRequest::Toml { text: text.clone() }) {
        Ok(_) => {}
        Err(e) => panic!("join: {e}"),
    }
    // (That supervisor left at once by dropping; a new one runs the test.)
    let mut sup = Supervisor::join(srv.control_addr, "test", SECRET, ScenarioRequest::Toml { text }).expect("join");
    let mut seen = Vec::new();
    sup.receive_until(Instant::now() + Duration::from_millis(200), |s, _| seen.push(s)).unwrap();
    assert!(seen.is_empty(), "{} samples before the start", seen.len());
    let start = match sup.start().unwrap() {
        ServerMsg::TaskAck { running: true, tick } => tick,
        other => panic!("start: {other:?}"),
    };
    assert_eq!(start, 0);
    sup.receive_until(Instant::now() + Duration::from_millis(800), |s, _| seen.push(s)).unwrap();
    let paused_at = match sup.stop().unwrap() {
        ServerMsg::TaskAck { running: false, tick } => tick,
        other => panic!("stop: {other:?}"),
    };
    let mut paused = Vec::new();
    sup.receive_until(Instant::now() + Duration::from_millis(300), |s, _| paused.push(s)).unwrap();
    let frozen: Vec<_> = paused.iter().filter(|s| !s.state.running).collect();
    assert!(frozen.len() > 100, "only {} samples while paused", frozen.len());
    assert!(frozen.iter().all(|s| s.tick + 1 == paused_at), "the task moved while paused");
    assert!(matches!(sup.start().unwrap(), ServerMsg::TaskAck { running: true, tick } if tick == paused_at));
    let mut obs = Observer::<teleop_protocol::TaskSample>::connect(srv.control_addr, "trainer", TRAINER, sup.session)
        .expect("observe the task");
    let mut watched = Vec::new();
    obs.receive_until(Instant::now() + Duration::from_millis(300), |s, _| watched.push(s)).unwrap();
    assert!(
        watched.len() > 100 && watched.iter().all(|s| s.joints == 3),
        "the observer got {} task samples",
        watched.len()
    );
    assert_eq!(obs.down.refused, 0);
    match sup.try_reconfigure(&["law.ks=3"]).unwrap() {
        ServerMsg::Refused { reason, .. } => assert!(reason.contains("task session"), "{reason}"),
        other => panic!("a task session took a reconfiguration: {other:?}"),
    }
    let finished = sup.wait_event("finished", Duration::from_secs(10)).unwrap().expect("the task never finished");
    assert_eq!(finished.tick, 2499);
    match sup.start().unwrap() {
        ServerMsg::Refused { reason, .. } => assert!(reason.contains("finished"), "{reason}"),
        other => panic!("a finished task started again: {other:?}"),
    }
    let session = sup.session;
    sup.finish().unwrap();
    let events: Vec<String> = sup.events().unwrap().into_iter().map(|e| e.what).collect();
    srv.stop();
    assert!(seen.iter().all(|s| s.joints == 3 && s.state.running), "samples while running");
    assert!(seen.windows(2).all(|w| w[1].tick > w[0].tick), "task ticks go backwards");
    let rec = teleop_server::record::grasp::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
    assert_eq!(rec.ticks.len(), 2500, "recorded {} ticks", rec.ticks.len());
    assert!(rec.ticks.iter().enumerate().all(|(i, t)| t.k == i as u64), "the recording has gaps or repeats");
    let mut headless = Vec::new();
    teleop_core::grasp::run(&sc, |t| headless.push(*t), |_| {});
    assert_eq!(headless.len(), rec.ticks.len());
    for (a, b) in rec.ticks.iter().zip(&headless) {
        // Debug prints every float in full: equal text is equal bits here (no NaN, no −0).
        assert_eq!(format!("{a:?}"), format!("{b:?}"), "tick {}", a.k);
    }
    assert_eq!(rec.events.iter().filter(|e| e.what == "observer").count(), 1, "{:?}", rec.events);
    let recorded: Vec<(&str, u64)> =
        rec.events.iter().filter(|e| e.what != "observer").map(|e| (e.what.as_str(), e.tick)).collect();
    println!("recorded events: {recorded:?}");
    assert_eq!(
        recorded,
        [("started", 0), ("paused", paused_at), ("started", paused_at), ("finished", 2499), ("ended", 2500)],
    );
    assert!(events.ends_with(&["ended".to_string()]), "{events:?}");
}
