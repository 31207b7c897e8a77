//! What the live web view (`serve --http`) costs a server with many sessions: a real server in
//! this process, `--sessions` remote masters streaming to it over loopback UDP, and first no
//! page, then `--pages` pages (WebSocket clients speaking the page's protocol, as a browser
//! does) each watching its share of the sessions. The CPU time of each of the server's threads
//! is read from the kernel (`/proc/self/task/*/schedstat`) over `--seconds` in both phases, so
//! the view's cost stands beside the servo and send threads' measured in the same run.
//!
//! The masters run at `--rate` (100 Hz by default: 64 masters at 1 kHz in one process would
//! starve two cores and measure the scheduler). The view draws 30 frames a second per session
//! at any servo rate, so its cost is the same at 1 kHz; the servo thread's is not (a tenth).
//!
//! `cargo run --release -p teleop-benches --bin web-load -- --sessions 64 --pages 4`

use nalgebra::Vector2;
use std::collections::HashMap;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_client::{Connection, SimMaster};
use teleop_core::credential::Role;
use teleop_core::sim::{scenario, Scenario};
use teleop_plants::StepConfig;
use teleop_protocol::control::ScenarioRequest;
use teleop_server::serve::{Server, ServerConfig};
use tungstenite::Message;

struct Args {
    sessions: usize,
    pages: usize,
    seconds: f64,
    rate: f64,
}

fn args() -> Args {
    let mut a = Args { sessions: 64, pages: 4, seconds: 10.0, rate: 250.0 };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().unwrap_or_else(|| panic!("{flag} takes a value"));
        match flag.as_str() {
            "--sessions" => a.sessions = value().parse().expect("--sessions N"),
            "--pages" => a.pages = value().parse().expect("--pages N"),
            "--seconds" => a.seconds = value().parse().expect("--seconds S"),
            "--rate" => a.rate = value().parse().expect("--rate HZ"),
            "--help" | "-h" => {
                println!("web-load [--sessions 64] [--pages 4] [--seconds 10] [--rate 250]");
                std::process::exit(0);
            }
            other => panic!("unknown flag {other} (--help)"),
        }
    }
    assert!((1..=256).contains(&a.sessions) && (1..=16).contains(&a.pages), "1..=256 sessions, 1..=16 pages");
    assert!(a.sessions.div_ceil(a.pages) <= 16, "a page watches at most 16 sessions: give more --pages");
    a
}

/// CPU time on each of this process's threads so far (ns), by thread name.
fn cpu_by_thread() -> HashMap<String, u64> {
    let mut out = HashMap::new();
    for task in std::fs::read_dir("/proc/self/task").expect("/proc/self/task").flatten() {
        let name = std::fs::read_to_string(task.path().join("comm")).unwrap_or_default().trim().to_string();
        let ns: u64 = std::fs::read_to_string(task.path().join("schedstat"))
            .ok()
            .and_then(|s| s.split_whitespace().next().and_then(|n| n.parse().ok()))
            .unwrap_or(0);
        *out.entry(name).or_insert(0) += ns;
    }
    out
}

/// CPU a second (ms) of each group of threads over `seconds`.
fn measure(seconds: f64) -> HashMap<&'static str, f64> {
    let groups = |m: &HashMap<String, u64>| {
        let mut g: HashMap<&'static str, u64> = HashMap::new();
        for (name, ns) in m {
            let group = match name.as_str() {
                "teleop-web-hub" => "web: hub (draws each frame once)",
                "teleop-web-page" => "web: page threads (send)",
                "teleop-web" => "web: accept",
                "teleop-servo" => "servo thread",
                "teleop-tx" => "send thread",
                "teleop-rx" => "receive thread",
                _ => continue,
            };
            *g.entry(group).or_insert(0) += ns;
        }
        g
    };
    let before = groups(&cpu_by_thread());
    std::thread::sleep(Duration::from_secs_f64(seconds));
    let after = groups(&cpu_by_thread());
    after.iter().map(|(k, v)| (*k, (v - before.get(k).copied().unwrap_or(0)) as f64 / 1e6 / seconds)).collect()
}

/// A page: logs in as the trainer, watches `sessions`, counts the frames it gets.
fn page(addr: SocketAddr, sessions: Vec<String>, stop: Arc<AtomicBool>, frames: Arc<AtomicU64>) {
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    let (mut ws, _) = tungstenite::client(format!("ws://{addr}/ws"), stream).unwrap();
    let send = |ws: &mut tungstenite::WebSocket<TcpStream>, v: serde_json::Value| {
        ws.send(Message::Text(v.to_string().into())).unwrap();
    };
    send(&mut ws, serde_json::json!({"op": "login", "id": "coach", "secret": "coach-secret"}));
    let mut watching = false;
    while !stop.load(Ordering::Relaxed) {
        match ws.read() {
            Ok(Message::Text(t)) => {
                let m: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                match m["op"].as_str() {
                    Some("frame") => {
                        frames.fetch_add(1, Ordering::Relaxed);
                    }
                    Some("sessions") if !watching => {
                        send(&mut ws, serde_json::json!({"op": "watch", "sessions": sessions}));
                        watching = true;
                    }
                    Some("refused") => panic!("the page was refused: {m}"),
                    _ => {}
                }
            }
            Ok(_) => {}
            Err(tungstenite::Error::Io(e))
                if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
            Err(e) => panic!("the page's connection: {e}"),
        }
    }
}

fn main() {
    let a = args();
    let config = ServerConfig {
        http: Some("127.0.0.1:0".parse().unwrap()),
        max_sessions: a.sessions,
        compute_budget: false,
        roles: vec![("coach".into(), Role::Trainer)],
        limits: teleop_core::control::ConnLimits { per_address: a.sessions + 16, ..Default::default() },
        ..ServerConfig::loopback(
            a.rate,
            vec![("op".into(), b"op-secret-123".to_vec()), ("coach".into(), b"coach-secret".to_vec())],
        )
    };
    let srv = Server::start(config).expect("the server starts");
    let (control, http) = (srv.control_addr, srv.http_addr.unwrap());
    let drive_for = 2.0 + 2.0 * a.seconds + 3.0;
    let (tx, rx) = std::sync::mpsc::channel();
    let rate = a.rate;
    let masters: Vec<_> = (0..a.sessions)
        .map(|_| {
            let tx = tx.clone();
            std::thread::spawn(move || {
                let mut sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
                sc.run.rate_hz = rate;
                let req = ScenarioRequest::Toml { text: sc.to_toml() };
                let mut conn = Connection::join(control, "op", b"op-secret-123", req).expect("join");
                // Many clients in one process: the coarse wait (Downlink::precise_wait).
                conn.down.precise_wait = false;
                tx.send(conn.session).unwrap();
                let q0 = Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
                let mut m = SimMaster::new(sc.master.arm(), q0, sc.operator, StepConfig::default());
                let r = teleop_client::drive(&mut conn, &mut m, drive_for).expect("drive");
                let _ = conn.finish();
                r
            })
        })
        .collect();
    let ids: Vec<u64> = (0..a.sessions).map(|_| rx.recv_timeout(Duration::from_secs(30)).expect("joined")).collect();
    std::thread::sleep(Duration::from_secs(2));
    println!("{} sessions at {} Hz, {} pages, {} s a phase", a.sessions, a.rate, a.pages, a.seconds);
    let idle = measure(a.seconds);

    let stop = Arc::new(AtomicBool::new(false));
    let frames = Arc::new(AtomicU64::new(0));
    let per_page = a.sessions.div_ceil(a.pages.max(1));
    let pages: Vec<_> = ids
        .chunks(per_page)
        .take(a.pages)
        .map(|chunk| {
            let sessions: Vec<String> = chunk.iter().map(|id| format!("{id:016x}")).collect();
            let (stop, frames) = (stop.clone(), frames.clone());
            std::thread::spawn(move || page(http, sessions, stop, frames))
        })
        .collect();
    std::thread::sleep(Duration::from_secs(1));
    let f0 = frames.load(Ordering::Relaxed);
    let t0 = Instant::now();
    let viewed = measure(a.seconds);
    let frames_per_s = (frames.load(Ordering::Relaxed) - f0) as f64 / t0.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    for p in pages {
        p.join().expect("a page");
    }
    let counters = srv.web_counters.clone().unwrap();
    let sessions_watched = a.sessions.min(per_page * a.pages);
    println!(
        "frames delivered: {frames_per_s:.0}/s to {} pages ({sessions_watched} sessions watched: {:.1} per session)",
        a.pages,
        frames_per_s / sessions_watched.max(1) as f64
    );
    println!(
        "view counters: dropped {} (the view's queue full), unsent {} (a page's queue full)",
        counters.dropped.load(Ordering::Relaxed),
        counters.unsent.load(Ordering::Relaxed)
    );
    println!("\n| threads | no page (ms/s) | {} pages watching {sessions_watched} sessions (ms/s) |", a.pages);
    println!("|---|---:|---:|");
    let mut names: Vec<&&str> = idle.keys().chain(viewed.keys()).collect();
    names.sort();
    names.dedup();
    for n in names {
        println!(
            "| {n} | {:.2} | {:.2} |",
            idle.get(*n).copied().unwrap_or(0.0),
            viewed.get(*n).copied().unwrap_or(0.0)
        );
    }
    for m in masters {
        let _ = m.join();
    }
    srv.stop();
}
