//! The network shells around the servo thread: session control over TCP (JSON lines, see
//! `teleop_protocol::control`) and streaming over UDP (authenticated fixed-size datagrams).
//!
//! Threads: one accepts control connections (and one per connection reads its lines and writes
//! its replies and events), one receives datagrams, one sends the servo thread's outputs, one
//! serves the metrics (if asked), and the servo thread itself. Only the servo thread is
//! real-time; the others may lock and allocate.

use super::clock::now_ns;
use super::local::Claim;
use super::servo::{self, Command, Hosted, Inbound, OutTick, Outbound, Shared};
use crate::shm::Role as LocalRole;
use nalgebra::Vector2;
use std::collections::HashMap;
use std::io::{BufRead, BufReader, Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use teleop_core::continuum::grasp::GraspTick as ContinuumGraspTick;
use teleop_core::continuum::{ContinuumScenario, ContinuumTick};
use teleop_core::events::{self, Flags};
use teleop_core::grasp::{GraspScenario, GraspTick};
use teleop_core::remote::RemoteTick;
use teleop_core::remote::{MasterInput, RemoteSession};
use teleop_core::sim::scenario::{self, Scenario};
use teleop_protocol::control::{self, ClientMsg, ScenarioRequest, ServerMsg};
use teleop_protocol::stream::SessionState;
use teleop_protocol::{
    DecodeError, MasterSample, ReplayWindow, ServerSample, SessionKey, TaskSample, TaskState, SERVER_LEN, TASK_LEN,
};

pub use super::config::ServerConfig;

/// Drops and arrivals counted by the network threads.
#[derive(Default)]
pub struct NetCounters {
    pub received: AtomicU64,
    pub accepted: AtomicU64,
    pub late: AtomicU64,
    pub skipped: AtomicU64,
    pub sent: AtomicU64,
    /// Server samples sent to observers.
    pub observed: AtomicU64,
    /// Refused datagrams by reason (`DecodeError::reason`), and `unknown_session`.
    pub dropped: Mutex<HashMap<&'static str, u64>>,
}

impl NetCounters {
    fn drop_reason(&self, reason: &'static str) {
        *self.dropped.lock().expect("counter lock").entry(reason).or_insert(0) += 1;
    }

    pub fn dropped(&self, reason: &str) -> u64 {
        self.dropped.lock().expect("counter lock").get(reason).copied().unwrap_or(0)
    }
}

/// The streaming state of one session, on the network side.
struct NetSession {
    slot: usize,
    key: SessionKey,
    window: ReplayWindow,
    peer: Option<SocketAddr>,
    seq_out: u64,
    dim: u8,
    recorder: Recorders,
    /// A task session's state at the last tick sent (to tell its events).
    task_state: TaskState,
    stats: SessionCounters,
    credential_id: String,
    /// When its control connection was lost (None while attached).
    orphaned: Option<std::time::Instant>,
    /// The scenario as currently configured (live reconfiguration edits it).
    scenario: Scenario,
    /// The flags of the last tick sent, to tell events.
    flags: Flags,
    /// The last session tick sent (events between ticks are stamped with the next one).
    last_k: u64,
    /// Round trips server → client → server (ns, the server's clock, without the client's
    /// hold), from the echo in every master sample.
    rtt: teleop_core::metrics::Histogram,
    /// Messages for the master's control connection (None while orphaned).
    control: Option<SyncSender<ServerMsg>>,
    /// `end_session` has begun: no resume, no observer, no second end.
    ending: bool,
    /// The servo thread stopped the session (its law diverged or went singular).
    failed: bool,
    /// When it started (server clock, ns): older round-trip echoes are not this session's.
    created_ns: u64,
    /// It hosts a slave-side task (started and stopped by its supervisor) rather than a
    /// teleoperation law.
    is_task: bool,
    observers: Vec<Observer>,
    /// Its ticks for local observers (teleoperation sessions of a server with the local path).
    ticks: Option<crate::shm::TickPublisher>,
    /// The local driver and device it uses (released when it ends).
    claims: Vec<Claim>,
}

/// A read-only subscriber to a session's stream.
struct Observer {
    id: u64,
    key: SessionKey,
    addr: SocketAddr,
    control: SyncSender<ServerMsg>,
}

/// Events waiting for a control connection's thread; beyond this, events for a connection that
/// does not read them are dropped (its thread is stuck in a write and will time out).
const EVENT_QUEUE: usize = 256;
/// A control connection whose peer does not take our bytes for this long is closed.
const CONTROL_WRITE_TIMEOUT: Duration = Duration::from_secs(2);

/// Observers one session accepts.
pub const MAX_OBSERVERS: usize = 8;

/// A session's recording, by what it hosts.
enum Recorders {
    None,
    Teleop(crate::record::RecorderThread, teleop_core::sim::SummaryBuilder),
    Grasp(crate::record::RecorderThread<GraspTick>, teleop_core::grasp::GraspSummary),
    /// With the tick length, for the summary.
    Continuum(crate::record::RecorderThread<ContinuumTick>, teleop_core::continuum::RunSummary, f64),
    ContinuumGrasp(crate::record::RecorderThread<ContinuumGraspTick>, teleop_core::continuum::grasp::GraspSummary),
}

impl Recorders {
    fn send_event(&self, event: crate::record::Event) {
        match self {
            Recorders::None => {}
            Recorders::Teleop(r, _) => r.send_event(event),
            Recorders::Grasp(r, _) => r.send_event(event),
            Recorders::Continuum(r, ..) => r.send_event(event),
            Recorders::ContinuumGrasp(r, _) => r.send_event(event),
        }
    }

    /// Closes the file with its summary (and why the session failed, if it did).
    fn finish(self, failed: bool) {
        let why = failed.then(|| "the servo thread stopped the session (diverged or singular)".to_string());
        match self {
            Recorders::None => {}
            Recorders::Teleop(r, s) => {
                let _ = r.finish(&s.finish(None));
            }
            Recorders::Grasp(r, mut s) => {
                s.error = why;
                let _ = r.finish(&s);
            }
            Recorders::Continuum(r, mut s, _) => {
                s.failed = why;
                let _ = r.finish(&s);
            }
            Recorders::ContinuumGrasp(r, mut s) => {
                s.failed = why;
                let _ = r.finish(&s);
            }
        }
    }
}

impl NetSession {
    /// Reports an event to the master, the observers and the recording.
    fn emit(&mut self, tick: u64, what: &'static str, detail: String) {
        self.recorder.send_event(crate::record::Event { tick, what: what.to_string(), detail: detail.clone() });
        let msg = ServerMsg::Event { what: what.to_string(), tick, detail };
        if let Some(c) = &self.control {
            let _ = c.try_send(msg.clone());
        }
        for o in &self.observers {
            let _ = o.control.try_send(msg.clone());
        }
    }
}

/// Per-session streaming counters, reported when the session ends.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SessionCounters {
    pub accepted: u64,
    pub late: u64,
    /// Master sequence numbers never received.
    pub lost: u64,
    pub refused: u64,
    pub sent: u64,
}

struct State {
    /// The ROS 2 bridge, if on: the sender thread offers it every teleoperation tick.
    ros2: Mutex<Option<crate::ros2::Bridge>>,
    shared: Arc<Shared>,
    sessions: Mutex<HashMap<u64, NetSession>>,
    free: Mutex<Vec<usize>>,
    counters: NetCounters,
    /// Sessions that ended, with their counters (for the shutdown report and tests).
    ended: Mutex<Vec<(u64, SessionCounters)>>,
    config: ServerConfig,
    udp: UdpSocket,
    udp_addr: SocketAddr,
    epoch_ns: u64,
    /// Tickets for reconfiguration commands (acknowledged by the servo thread).
    tickets: AtomicU64,
    /// Every session's round trips (see `NetSession::rtt`), for the live line.
    rtt: teleop_core::metrics::AtomicHistogram,
    /// The local path's node (for the tick publishers), if it is on.
    shm_node: Option<iceoryx2::prelude::Node<crate::shm::Ipc>>,
    /// Which session uses which local driver or device.
    claims: Mutex<HashMap<Claim, u64>>,
    /// One reconfiguration at a time: the control channel and the ROS 2 services may change the
    /// same session at once, and each reads the running scenario, changes it and waits for the
    /// servo thread's acknowledgement of its own ticket.
    reconfiguring: Mutex<()>,
}

/// A running server.
pub struct Server {
    state: Arc<State>,
    pub control_addr: SocketAddr,
    pub stream_addr: SocketAddr,
    /// Where the metrics are served, if they are.
    pub metrics_addr: Option<SocketAddr>,
    threads: Vec<JoinHandle<()>>,
    /// What the servo thread could not get (real-time scheduling etc.).
    pub realtime_refused: Vec<String>,
}

fn random_u64() -> u64 {
    getrandom::u64().expect("the OS random source is available")
}

fn random_nonce() -> [u8; control::NONCE_LEN] {
    let mut n = [0u8; control::NONCE_LEN];
    getrandom::fill(&mut n).expect("the OS random source is available");
    n
}

impl Server {
    pub fn start(config: ServerConfig) -> std::io::Result<Self> {
        config.validate().map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        // Everything that can fail is bound before any thread starts.
        let metrics_listener = match config.metrics {
            None => None,
            Some(addr) => {
                let l = TcpListener::bind(addr)?;
                l.set_nonblocking(true)?;
                Some(l)
            }
        };
        let shared = Arc::new(Shared { spin_ns: config.spin_ns, ..Shared::new(config.max_sessions, config.rate_hz) });
        let listener = TcpListener::bind(config.control)?;
        let udp = UdpSocket::bind(config.stream)?;
        udp.set_read_timeout(Some(Duration::from_millis(20)))?;
        super::clock::grow_receive_buffer(std::os::fd::AsRawFd::as_raw_fd(&udp), 8 << 20);
        let (control_addr, stream_addr) = (listener.local_addr()?, udp.local_addr()?);
        let (shm_node, supervisor) = match &config.local {
            None => (None, None),
            Some(l) => {
                let node = l.shm.node("teleop-server-tx").map_err(std::io::Error::other)?;
                let sup = super::local::Supervisor::new(l.shm.clone()).map_err(std::io::Error::other)?;
                (Some(node), Some(sup))
            }
        };
        let ros2 = match &config.ros2 {
            None => None,
            Some(c) => Some(crate::ros2::Bridge::start(c.clone()).map_err(std::io::Error::other)?),
        };
        let state = Arc::new(State {
            ros2: Mutex::new(ros2),
            shared: shared.clone(),
            sessions: Mutex::new(HashMap::new()),
            free: Mutex::new((0..config.max_sessions).rev().collect()),
            counters: NetCounters::default(),
            ended: Mutex::new(Vec::new()),
            udp: udp.try_clone()?,
            udp_addr: stream_addr,
            config: config.clone(),
            epoch_ns: now_ns(),
            tickets: AtomicU64::new(0),
            rtt: teleop_core::metrics::AtomicHistogram::new(),
            shm_node,
            claims: Mutex::new(HashMap::new()),
            reconfiguring: Mutex::new(()),
        });
        if let Some(b) = state.ros2.lock().expect("ros2 lock").as_ref() {
            // Weak: the bridge lives in the state it reaches back into.
            let weak = Arc::downgrade(&state);
            b.set_control(Box::new(move |session, set| {
                let st = weak.upgrade().ok_or("the server is stopping")?;
                let slot = st.sessions.lock().expect("sessions lock").get(&session).map(|ns| ns.slot);
                let slot = slot.ok_or("the session has ended")?;
                match reconfigure(&st, session, slot, set) {
                    ServerMsg::Reconfigured { tick } => Ok(tick),
                    other => Err(refusal_text(other)),
                }
            }));
        }
        let mut threads = Vec::new();
        if let Some(mut sup) = supervisor {
            let sup_state = state.clone();
            threads.push(std::thread::Builder::new().name("teleop-shm".into()).spawn(move || {
                while !sup_state.shared.stop.load(Ordering::Relaxed) {
                    std::thread::sleep(super::local::PERIOD);
                    let wanted = wanted_ports(&sup_state);
                    for line in sup.round(&sup_state.shared, &wanted) {
                        eprintln!("{line}");
                    }
                }
            })?);
        }

        let tx_state = state.clone();
        let sender = std::thread::Builder::new().name("teleop-tx".into()).spawn(move || send_loop(&tx_state))?;
        let sender_thread = sender.thread().clone();
        threads.push(sender);

        let (rt_tx, rt_rx) = std::sync::mpsc::channel();
        let servo_shared = shared.clone();
        let realtime = config.realtime;
        let hook = config.servo_thread_hook;
        threads.push(std::thread::Builder::new().name("teleop-servo".into()).spawn(move || {
            let refused = if realtime { super::clock::try_realtime(80, None) } else { vec!["not requested".into()] };
            let _ = rt_tx.send(refused);
            servo::run(servo_shared, || sender_thread.unpark(), || hook.into_iter().for_each(|h| h()));
        })?);
        let realtime_refused = rt_rx.recv().unwrap_or_default();

        let rx_state = state.clone();
        threads.push(std::thread::Builder::new().name("teleop-rx".into()).spawn(move || receive_loop(&rx_state))?);

        let ctl_state = state.clone();
        listener.set_nonblocking(true)?;
        threads.push(std::thread::Builder::new().name("teleop-control".into()).spawn(move || {
            while !ctl_state.shared.stop.load(Ordering::Relaxed) {
                while ctl_state.shared.graveyard.pop().is_some() {}
                match listener.accept() {
                    Ok((stream, _)) => {
                        let st = ctl_state.clone();
                        let _ = std::thread::Builder::new().name("teleop-conn".into()).spawn(move || {
                            let _ = serve_connection(&st, stream);
                        });
                    }
                    Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                        std::thread::sleep(Duration::from_millis(5));
                        reap_orphans(&ctl_state);
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        })?);
        let metrics_addr = match metrics_listener {
            None => None,
            Some(listener) => {
                let local = listener.local_addr()?;
                let m_state = state.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("teleop-metrics".into())
                        .spawn(move || serve_metrics(&m_state, &listener))?,
                );
                Some(local)
            }
        };
        Ok(Self { state, control_addr, stream_addr, metrics_addr, threads, realtime_refused })
    }

    /// Starts a session of this server's own (`serve --local`): its master is the local device
    /// the scenario names (`master.device`), its slave simulated or an arm driver
    /// (`slave.driver`). It runs until the server stops; its id names it to observers.
    pub fn start_local(&self, sc: Scenario) -> Result<u64, String> {
        let st = &self.state;
        let why = refusal_text;
        if !sc.has_local_master() {
            return Err("master.device: a session the server starts needs a local or ROS 2 device as its master (master.device or master.ros2; a remote master joins over the network)".into());
        }
        if (sc.run.rate_hz - st.config.rate_hz).abs() > 1e-9 {
            return Err(format!(
                "run.rate_hz: the scenario runs at {} Hz; this server at {} Hz",
                sc.run.rate_hz, st.config.rate_hz
            ));
        }
        let (events_tx, _) = std::sync::mpsc::sync_channel(1);
        let secret = random_nonce();
        let id = random_u64();
        let admission =
            Admission { id, secret: &secret, client_nonce: &random_nonce(), credential_id: "local", events_tx };
        let (_, id, _) = admit_teleop(st, sc, &admission, false).map_err(why)?;
        if let Some(ns) = st.sessions.lock().expect("sessions lock").get_mut(&id) {
            ns.control = None;
        }
        Ok(id)
    }

    /// Every metric at this moment (what `GET /metrics` renders).
    pub fn snapshot(&self) -> super::prometheus::Snapshot {
        snapshot(&self.state)
    }

    /// Round trips server → client → server of every session so far (ns).
    pub fn rtt(&self) -> teleop_core::metrics::Histogram {
        self.state.rtt.snapshot()
    }

    pub fn counters(&self) -> &NetCounters {
        &self.state.counters
    }

    pub fn servo_stats(&self) -> &servo::ServoStats {
        &self.state.shared.stats
    }

    /// What the ROS 2 bridge published, dropped (its queue full) and failed to publish; None
    /// with the bridge off.
    pub fn ros2_stats(&self) -> Option<Arc<crate::ros2::BridgeStats>> {
        self.state.ros2.lock().expect("ros2 lock").as_ref().map(|b| b.stats.clone())
    }

    /// The ROS 2 arms and devices of the running sessions, with their gateways' counters.
    pub fn ros2_gateways(&self) -> Vec<crate::ros2::GatewayInfo> {
        self.state.ros2.lock().expect("ros2 lock").as_ref().map(|b| b.gateways()).unwrap_or_default()
    }

    /// Server samples the servo thread dropped because a session's outbox was full (the send
    /// thread stalled), summed over all slots.
    pub fn outbox_dropped(&self) -> u64 {
        self.state.shared.slots.iter().map(|s| s.outbox_dropped.load(Ordering::Relaxed)).sum()
    }

    /// The sessions that have ended, with their streaming counters.
    pub fn ended_sessions(&self) -> Vec<(u64, SessionCounters)> {
        self.state.ended.lock().expect("ended lock").clone()
    }

    pub fn active_sessions(&self) -> usize {
        self.state.sessions.lock().expect("sessions lock").len()
    }

    /// Ends every session (their recordings closed, `ended` told), then stops every thread and
    /// waits for them.
    pub fn stop(mut self) {
        let ids: Vec<(u64, usize)> =
            self.state.sessions.lock().expect("sessions lock").iter().map(|(&id, ns)| (id, ns.slot)).collect();
        for (id, slot) in ids {
            end_session(&self.state, id, slot);
        }
        self.state.shared.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            t.thread().unpark();
            let _ = t.join();
        }
        // The bridge stops here, on this thread (outside its lock): were the state's last
        // reference let go by the bridge's service worker, the bridge would be dropped there.
        let bridge = self.state.ros2.lock().expect("ros2 lock").take();
        drop(bridge);
    }
}

/// A refusal as one line: the field it names (unless the reason starts with it), then why.
fn refusal_text(m: ServerMsg) -> String {
    match m {
        ServerMsg::Refused { reason, field: Some(f) } if !reason.starts_with(f.as_str()) => format!("{f}: {reason}"),
        ServerMsg::Refused { reason, .. } => reason,
        other => format!("{other:?}"),
    }
}

fn snapshot(st: &State) -> super::prometheus::Snapshot {
    let shared = &st.shared;
    let c = &st.counters;
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let mut dropped: Vec<(&'static str, u64)> =
        c.dropped.lock().expect("counter lock").iter().map(|(k, v)| (*k, *v)).collect();
    dropped.sort();
    let mut sessions: Vec<super::prometheus::SessionSnapshot> = st
        .sessions
        .lock()
        .expect("sessions lock")
        .iter()
        .map(|(&id, ns)| super::prometheus::SessionSnapshot {
            id,
            counters: ns.stats,
            rtt: ns.rtt.clone(),
            observers: ns.observers.len(),
            orphaned: ns.orphaned.is_some(),
            local: (!ns.claims.is_empty()).then(|| {
                let slot = &shared.slots[ns.slot];
                super::prometheus::LocalSnapshot {
                    driver_attached: slot.driver_attached.load(Ordering::Relaxed),
                    device_attached: slot.device_attached.load(Ordering::Relaxed),
                    driver_fresh: load(&slot.driver_fresh),
                    device_fresh: load(&slot.device_fresh),
                    refused: load(&slot.shm_invalid),
                }
            }),
        })
        .collect();
    sessions.sort_by_key(|s| s.id);
    super::prometheus::Snapshot {
        rate_hz: st.config.rate_hz,
        ticks: load(&shared.stats.ticks),
        overruns: load(&shared.stats.overruns),
        sessions_failed: load(&shared.stats.sessions_failed),
        wake_late: shared.stats.wake_late.snapshot(),
        compute: shared.stats.compute.snapshot(),
        received: load(&c.received),
        accepted: load(&c.accepted),
        late: load(&c.late),
        skipped: load(&c.skipped),
        sent: load(&c.sent),
        observed: load(&c.observed),
        outbox_dropped: shared.slots.iter().map(|s| load(&s.outbox_dropped)).sum(),
        dropped,
        sessions,
    }
}

/// A minimal HTTP/1.0 responder: `GET /metrics` gets the text format, anything else a 404.
/// One connection at a time, each with 8 KiB and one second to send its request and one
/// second per write to take the answer: a slow or stuck client costs the scraper a second.
fn serve_metrics(st: &State, listener: &TcpListener) {
    while !st.shared.stop.load(Ordering::Relaxed) {
        let mut stream = match listener.accept() {
            Ok((s, _)) => s,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        };
        let _ = stream.set_nonblocking(false);
        let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
        let give_up = std::time::Instant::now() + Duration::from_secs(1);
        let mut req = Vec::new();
        let mut buf = [0u8; 1024];
        while req.len() < 8192 && !req.windows(4).any(|w| w == b"\r\n\r\n") {
            let left = give_up.saturating_duration_since(std::time::Instant::now());
            if left.is_zero() || stream.set_read_timeout(Some(left)).is_err() {
                break;
            }
            match stream.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => req.extend_from_slice(&buf[..n]),
            }
        }
        let first = req.split(|&b| b == b'\n').next().unwrap_or_default();
        let (status, body) = if first.starts_with(b"GET /metrics ") || first.starts_with(b"GET /metrics?") {
            ("200 OK", super::prometheus::render(&snapshot(st)))
        } else {
            ("404 Not Found", "only GET /metrics is served here\n".to_string())
        };
        let head = format!(
            "HTTP/1.0 {status}\r\nContent-Type: text/plain; version=0.0.4; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            body.len()
        );
        let _ = stream.write_all(head.as_bytes()).and_then(|_| stream.write_all(body.as_bytes()));
    }
}

fn receive_loop(st: &State) {
    let mut buf = [0u8; 2048];
    while !st.shared.stop.load(Ordering::Relaxed) {
        let (n, from) = match st.udp.recv_from(&mut buf) {
            Ok(r) => r,
            Err(_) => continue,
        };
        let recv_ns = now_ns() - st.epoch_ns;
        st.counters.received.fetch_add(1, Ordering::Relaxed);
        let data = &buf[..n];
        let header = match teleop_protocol::stream::peek(data) {
            Ok(h) => h,
            Err(e) => {
                st.counters.drop_reason(e.reason());
                continue;
            }
        };
        let mut sessions = st.sessions.lock().expect("sessions lock");
        let Some(ns) = sessions.get_mut(&header.session) else {
            drop(sessions);
            st.counters.drop_reason("unknown_session");
            continue;
        };
        let verdict = MasterSample::decode(data, &ns.key).and_then(|m| ns.window.accept(m.seq).map(|v| (m, v)));
        match verdict {
            Ok((m, v)) => {
                ns.peer = Some(from);
                match v {
                    teleop_protocol::SeqVerdict::Late { .. } => {
                        // Older than what the law already has: counted, not used.
                        st.counters.late.fetch_add(1, Ordering::Relaxed);
                        ns.stats.late += 1;
                        ns.stats.lost = ns.stats.lost.saturating_sub(1);
                        continue;
                    }
                    teleop_protocol::SeqVerdict::Newest { skipped } => {
                        st.counters.skipped.fetch_add(skipped, Ordering::Relaxed);
                        ns.stats.lost += skipped;
                    }
                }
                st.counters.accepted.fetch_add(1, Ordering::Relaxed);
                ns.stats.accepted += 1;
                // Only echoes of this session's own server samples (a master could send any).
                if m.echo_server_send_ns >= ns.created_ns {
                    if let Some(rtt) = m.echo_server_send_ns.checked_add(m.hold_ns).and_then(|t| recv_ns.checked_sub(t))
                    {
                        ns.rtt.record(rtt);
                        st.rtt.record(rtt);
                    }
                }
                let input = MasterInput {
                    seq: m.seq,
                    x: Vector2::new(m.position[0], m.position[1]),
                    xd: Vector2::new(m.velocity[0], m.velocity[1]),
                    f_h: Vector2::new(m.wrench[0], m.wrench[1]),
                };
                let inbound = Inbound { input, client_send_ns: m.send_time_ns, server_recv_ns: recv_ns };
                let _ = st.shared.slots[ns.slot].inbox.force_push(inbound);
            }
            Err(e) => {
                ns.stats.refused += 1;
                drop(sessions);
                let reason: &'static str = match e {
                    DecodeError::BadTag => "bad_tag",
                    other => other.reason(),
                };
                st.counters.drop_reason(reason);
            }
        }
    }
}

/// Records a tick's output and tells the events it implies: the part of sending that also
/// runs for the outputs still queued when a session ends.
/// A teleoperation tick for local observers of a session that uses the local `claims`.
fn tick_msg(session: u64, t: &RemoteTick, claims: &[Claim]) -> teleop_protocol::shm::SessionTickMsg {
    let uses = |role| claims.iter().any(|c| c.role == role);
    use teleop_protocol::shm::tick_flags as f;
    let flags = [
        (t.assist, f::ASSIST),
        (t.held, f::HELD),
        (t.watchdog, f::WATCHDOG),
        (t.safe_state, f::SAFE_STATE),
        (t.slave_held, f::SLAVE_HELD),
        (uses(LocalRole::Driver), f::DRIVER),
        (uses(LocalRole::Device), f::DEVICE),
    ]
    .iter()
    .filter(|(on, _)| *on)
    .fold(0, |acc, (_, bit)| acc | bit);
    teleop_protocol::shm::SessionTickMsg {
        session,
        k: t.k,
        t: t.t,
        master_seq: t.echo_seq,
        slave_seq: t.slave_seq,
        flags,
        reserved: 0,
        x_m: t.x_m,
        xd_m: t.xd_m,
        f_h: t.f_h,
        x_s: t.x_s,
        xd_s: t.xd_s,
        f_e: t.f_e,
        force: t.force,
        tau_s: t.tau_s,
        e11: t.e11,
        e12: t.e12,
        passivity: t.passivity,
    }
}

/// The local ports each session wants: slot, the slot's generation, what. The generation is
/// read under the sessions lock, while the session is in its slot: a session cannot leave the
/// map — nor another take its slot — meanwhile, so a port opened for it is refused by the servo
/// thread if the slot has moved on by the time it arrives.
fn wanted_ports(st: &State) -> Vec<super::local::Wanted> {
    let claims: Vec<(Claim, u64)> =
        st.claims.lock().expect("claims lock").iter().map(|(c, id)| (c.clone(), *id)).collect();
    let sessions = st.sessions.lock().expect("sessions lock");
    claims
        .into_iter()
        .filter_map(|(claim, id)| {
            sessions.get(&id).filter(|ns| !ns.ending).map(|ns| super::local::Wanted {
                slot: ns.slot,
                generation: st.shared.slots[ns.slot].generation.load(Ordering::Acquire),
                claim,
            })
        })
        .collect()
}

fn record_and_tell(id: u64, ns: &mut NetSession, out: &OutTick) {
    match out {
        OutTick::Teleop(t) => {
            if let Recorders::Teleop(rec, summary) = &mut ns.recorder {
                let tick = t.to_tick();
                summary.add(&tick, 0);
                rec.send(tick);
            }
            if let Some(p) = &mut ns.ticks {
                p.send(tick_msg(id, t, &ns.claims));
            }
            let flags = Flags::of(t);
            for (what, detail) in events::changes(ns.flags, flags) {
                ns.emit(t.k, what, detail.to_string());
            }
            (ns.flags, ns.last_k) = (flags, t.k);
        }
        OutTick::Grasp { tick, advanced, state } => {
            if *advanced {
                if let Recorders::Grasp(rec, summary) = &mut ns.recorder {
                    summary.add(tick);
                    rec.send(*tick);
                }
            }
            for (what, detail) in events::task_changes(ns.task_state, *state) {
                ns.emit(tick.k, what, detail.to_string());
            }
            (ns.task_state, ns.last_k) = (*state, tick.k);
        }
        OutTick::Continuum { tick, advanced, state } => {
            if *advanced {
                if let Recorders::Continuum(rec, summary, h) = &mut ns.recorder {
                    summary.add(tick, *h);
                    rec.send(*tick);
                }
            }
            for (what, detail) in events::task_changes(ns.task_state, *state) {
                ns.emit(tick.k, what, detail.to_string());
            }
            (ns.task_state, ns.last_k) = (*state, tick.k);
        }
        OutTick::ContinuumGrasp { tick, advanced, state } => {
            if *advanced {
                if let Recorders::ContinuumGrasp(rec, summary) = &mut ns.recorder {
                    summary.add(tick);
                    rec.send(*tick);
                }
            }
            for (what, detail) in events::task_changes(ns.task_state, *state) {
                ns.emit(tick.k, what, detail.to_string());
            }
            (ns.task_state, ns.last_k) = (*state, tick.k);
        }
    }
}

fn send_loop(st: &State) {
    let mut buf = [0u8; SERVER_LEN];
    let mut task_buf = [0u8; TASK_LEN];
    while !st.shared.stop.load(Ordering::Relaxed) {
        std::thread::park_timeout(Duration::from_millis(5));
        let mut sessions = st.sessions.lock().expect("sessions lock");
        let mut bridge = st.ros2.lock().expect("ros2 lock");
        // First, for their latency: the servo thread has written the ROS 2 gateways' commands.
        if let Some(b) = bridge.as_ref() {
            b.kick();
        }
        for (&id, ns) in sessions.iter_mut() {
            let slot = &st.shared.slots[ns.slot];
            if slot.failed.swap(false, Ordering::Relaxed) {
                ns.failed = true;
                let at = ns.last_k + 1;
                ns.emit(at, events::FAILED, "the law diverged or the arm went singular; the session ends".into());
            }
            while let Some(out) = slot.outbox.pop() {
                record_and_tell(id, ns, &out.tick);
                if let (Some(b), OutTick::Teleop(t)) = (bridge.as_mut(), &out.tick) {
                    b.offer(id, t, out.servo_ns);
                }
                if ns.peer.is_none() && ns.observers.is_empty() {
                    continue;
                }
                ns.seq_out += 1;
                let send_time_ns = now_ns() - st.epoch_ns;
                // One encoding per receiver (each has its own key); the master's first.
                let mut send = |key: &SessionKey, to: SocketAddr| -> bool {
                    let bytes: &[u8] = match &out.tick {
                        OutTick::Teleop(t) => {
                            server_sample(id, ns.seq_out, send_time_ns, ns.dim, t, &out).encode(key, &mut buf);
                            &buf
                        }
                        OutTick::Grasp { tick, state, .. } => {
                            task_sample(id, ns.seq_out, send_time_ns, tick, *state).encode(key, &mut task_buf);
                            &task_buf
                        }
                        OutTick::Continuum { tick, state, .. } => {
                            let t = (&tick.q, &tick.qd, &tick.q_d, &tick.u);
                            let m =
                                <teleop_core::continuum::task::ContinuumTable as teleop_core::task::TaskKind>::frame(
                                    tick,
                                )
                                .metrics;
                            nine_joint_sample(id, ns.seq_out, send_time_ns, tick.k, t, m, *state)
                                .encode(key, &mut task_buf);
                            &task_buf
                        }
                        OutTick::ContinuumGrasp { tick, state, .. } => {
                            let t = (&tick.q, &tick.qd, &tick.q_d, &tick.u);
                            let m = teleop_core::continuum::grasp::metrics(tick);
                            nine_joint_sample(id, ns.seq_out, send_time_ns, tick.k, t, m, *state)
                                .encode(key, &mut task_buf);
                            &task_buf
                        }
                    };
                    st.udp.send_to(bytes, to).is_ok()
                };
                if let Some(peer) = ns.peer {
                    if send(&ns.key, peer) {
                        st.counters.sent.fetch_add(1, Ordering::Relaxed);
                        ns.stats.sent += 1;
                    }
                }
                for o in &ns.observers {
                    if send(&o.key, o.addr) {
                        st.counters.observed.fetch_add(1, Ordering::Relaxed);
                    }
                }
            }
            if let Some(p) = &mut ns.ticks {
                p.notify();
            }
        }
    }
}

fn server_sample(session: u64, seq: u64, send_time_ns: u64, dim: u8, t: &RemoteTick, out: &Outbound) -> ServerSample {
    let pad = |v: [f64; 2]| [v[0], v[1], 0.0, 0.0, 0.0, 0.0];
    let mut f_hat = [0.0; 12];
    f_hat[..4].copy_from_slice(&t.f_hat);
    ServerSample {
        session,
        seq,
        send_time_ns,
        echo_seq: t.echo_seq,
        echo_send_time_ns: out.echo_send_ns,
        recv_time_ns: out.echo_recv_ns,
        dim,
        state: SessionState { running: true, assist: t.assist, watchdog: t.watchdog, safe_state: t.safe_state },
        force: pad(t.force),
        slave_position: pad(t.x_s),
        slave_velocity: pad(t.xd_s),
        e11: pad(t.e11),
        e12: pad(t.e12),
        f_hat,
        passivity: t.passivity,
    }
}

/// The four joint vectors of a nine-actuator task sample: lengths, rates, desired lengths, and
/// the delivered pressures (psi, in `tau`).
type NineJoints<'a> = (&'a Q9, &'a Q9, &'a Q9, &'a Q9);
type Q9 = teleop_core::continuum::controller::Q;

/// A continuum task's sample (the experiment or the grasp): the nine actuator lengths, their
/// rates, the desired lengths, and the delivered pressures in `tau` (psi).
fn nine_joint_sample(
    session: u64,
    seq: u64,
    send_time_ns: u64,
    tick: u64,
    (q, qd, q_d, u): NineJoints,
    metrics: [f64; teleop_protocol::stream::TASK_METRICS],
    state: TaskState,
) -> TaskSample {
    let arr = |v: &Q9| {
        let mut o = [0.0; teleop_protocol::stream::MAX_JOINTS];
        o.copy_from_slice(v.as_slice());
        o
    };
    TaskSample {
        session,
        seq,
        send_time_ns,
        tick,
        joints: 9,
        state,
        q: arr(q),
        qd: arr(qd),
        q_d: arr(q_d),
        tau: arr(u),
        metrics,
    }
}

fn task_sample(session: u64, seq: u64, send_time_ns: u64, t: &GraspTick, state: TaskState) -> TaskSample {
    let pad = |v: [f64; 3]| {
        let mut o = [0.0; teleop_protocol::stream::MAX_JOINTS];
        o[..3].copy_from_slice(&v);
        o
    };
    TaskSample {
        session,
        seq,
        send_time_ns,
        tick: t.k,
        joints: 3,
        state,
        q: pad(t.q),
        qd: pad(t.qd),
        q_d: pad(t.q_d),
        tau: pad(t.tau),
        metrics: <teleop_core::grasp::task::Grasp as teleop_core::task::TaskKind>::frame(t).metrics,
    }
}

fn refuse(reason: impl Into<String>, field: Option<&str>) -> ServerMsg {
    ServerMsg::Refused { reason: reason.into(), field: field.map(str::to_string) }
}

/// What a control connection is for, once its first message was accepted.
#[derive(Clone, Copy)]
enum Role {
    Master { session: u64, slot: usize },
    Observer { session: u64, observer: u64 },
}

/// How long a control connection waits for a line before passing on the session's events.
const CONTROL_POLL: Duration = Duration::from_millis(10);

/// Handles one control connection: a master's (the session it created ends with it) or an
/// observer's. Events for it arrive on a channel and are written between lines.
fn serve_connection(st: &State, stream: TcpStream) -> std::io::Result<()> {
    stream.set_read_timeout(Some(CONTROL_POLL))?;
    stream.set_write_timeout(Some(CONTROL_WRITE_TIMEOUT))?;
    // An IPv4 client on a dual-stack control socket appears as ::ffff:a.b.c.d; the UDP socket
    // may be IPv4-only.
    let peer_ip = stream.peer_addr()?.ip().to_canonical();
    let mut writer = stream.try_clone()?;
    let mut reader = BufReader::new(stream.take(u64::MAX));
    let (events_tx, events_rx): (SyncSender<ServerMsg>, Receiver<ServerMsg>) =
        std::sync::mpsc::sync_channel(EVENT_QUEUE);
    let mut role: Option<Role> = None;
    let mut left = false;
    // A line may arrive over several reads (and poll timeouts): kept, as bytes (a read may
    // end inside a UTF-8 character), until its newline.
    let mut line: Vec<u8> = Vec::new();
    let result = 'conn: loop {
        if st.shared.stop.load(Ordering::Relaxed) {
            break Ok(());
        }
        for msg in events_rx.try_iter() {
            let ended = matches!(&msg, ServerMsg::Event { what, .. } if what == events::ENDED);
            if let Err(e) = writer.write_all(control::to_line(&msg).as_bytes()) {
                break 'conn Err(e);
            }
            if ended && matches!(role, Some(Role::Observer { .. })) {
                break 'conn Ok(());
            }
        }
        // Bound the line: read at most MAX_LINE + 1 bytes of it.
        reader.get_mut().set_limit((control::MAX_LINE as u64 + 2).saturating_sub(line.len() as u64));
        match reader.read_until(b'\n', &mut line) {
            Ok(0) if line.is_empty() => break Ok(()),
            // No newline: either the line is too long (the limit stopped the read; refused
            // below) or the peer closed in the middle of it.
            Ok(_) if !line.ends_with(b"\n") && reader.get_ref().limit() > 0 => break Ok(()),
            Ok(_) => {}
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => continue,
            Err(e) => break Err(e),
        }
        let bytes = std::mem::take(&mut line);
        let parsed = match std::str::from_utf8(&bytes) {
            Ok(text) => control::parse_client(text.trim_end()),
            Err(_) => Err(control::ControlError::Malformed("the line is not UTF-8".into())),
        };
        let reply = match parsed {
            Err(e @ control::ControlError::TooLong(_)) => {
                // The rest of the line would read as more lines: say why and close.
                let msg = refuse(format!("{e}; closing the connection"), None);
                let _ = writer.write_all(control::to_line(&msg).as_bytes());
                break Ok(());
            }
            Err(e) => refuse(e.to_string(), None),
            Ok(ClientMsg::Join { version, credential_id, nonce, proof, scenario, resume, watch_port, .. }) => {
                match role {
                    Some(_) => refuse("this connection already has a session", None),
                    None => {
                        let auth = Auth { version, credential_id: &credential_id, nonce: &nonce, proof: &proof };
                        match join(st, auth, scenario, resume, watch_port, peer_ip, events_tx.clone()) {
                            Ok((reply, session, slot)) => {
                                role = Some(Role::Master { session, slot });
                                reply
                            }
                            Err(reply) => reply,
                        }
                    }
                }
            }
            Ok(ClientMsg::Observe { version, credential_id, nonce, proof, session, udp_port }) => match role {
                Some(_) => refuse("this connection already has a session", None),
                None => {
                    let auth = Auth { version, credential_id: &credential_id, nonce: &nonce, proof: &proof };
                    let addr = SocketAddr::new(peer_ip, udp_port);
                    match observe(st, auth, session, addr, events_tx.clone()) {
                        Ok((reply, observer)) => {
                            role = Some(Role::Observer { session, observer });
                            reply
                        }
                        Err(reply) => reply,
                    }
                }
            },
            Ok(ClientMsg::Task { action }) => match role {
                Some(Role::Master { session, slot }) => {
                    let run = action == control::TaskAction::Start;
                    let reply = task_action(st, session, slot, run);
                    if let ServerMsg::TaskAck { tick, .. } = reply {
                        if let Some(ns) = st.sessions.lock().expect("sessions lock").get_mut(&session) {
                            ns.emit(tick, if run { events::STARTED } else { events::PAUSED }, String::new());
                        }
                    }
                    reply
                }
                Some(Role::Observer { .. }) => refuse("observers cannot start or stop the task", None),
                None => refuse("join first", None),
            },
            Ok(ClientMsg::Reconfigure { set }) => match role {
                Some(Role::Master { session, slot }) => reconfigure(st, session, slot, &set),
                Some(Role::Observer { .. }) => refuse("observers cannot reconfigure the session", None),
                None => refuse("join first", None),
            },
            Ok(ClientMsg::Leave {}) => {
                left = true;
                break Ok(());
            }
        };
        if let Err(e) = writer.write_all(control::to_line(&reply).as_bytes()) {
            break Err(e);
        }
    };
    match role {
        Some(Role::Master { session, slot }) => {
            if left || st.shared.stop.load(Ordering::Relaxed) {
                end_session(st, session, slot);
                // The last events (`ended` among them) go out before the connection closes.
                for msg in events_rx.try_iter() {
                    if writer.write_all(control::to_line(&msg).as_bytes()).is_err() {
                        break;
                    }
                }
            } else if let Some(ns) = st.sessions.lock().expect("sessions lock").get_mut(&session) {
                // Lost, not left: keep the session (the watchdog has it in the safe state) for
                // the grace period, for a resume.
                ns.orphaned = Some(std::time::Instant::now());
                ns.control = None;
                let at = ns.last_k + 1;
                ns.emit(at, events::CONNECTION_LOST, format!("waiting {:?} to be resumed", st.config.grace));
            }
        }
        Some(Role::Observer { session, observer }) => {
            if let Some(ns) = st.sessions.lock().expect("sessions lock").get_mut(&session) {
                ns.observers.retain(|o| o.id != observer);
            }
        }
        None => {}
    }
    result
}

/// Ends the sessions whose connection was lost longer than the grace period ago, and those the
/// servo thread stopped.
fn reap_orphans(st: &State) {
    let expired: Vec<(u64, usize)> = st
        .sessions
        .lock()
        .expect("sessions lock")
        .iter()
        .filter(|(_, ns)| !ns.ending && (ns.failed || ns.orphaned.is_some_and(|t| t.elapsed() > st.config.grace)))
        .map(|(&id, ns)| (id, ns.slot))
        .collect();
    for (id, slot) in expired {
        end_session(st, id, slot);
    }
}

fn end_session(st: &State, session: u64, slot: usize) {
    // Claim the end once: a resume or a second end (reaper and `leave` racing) then sees it.
    match st.sessions.lock().expect("sessions lock").get_mut(&session) {
        Some(ns) if !ns.ending => ns.ending = true,
        _ => return,
    }
    let mut cmd = Command::Remove { slot };
    while let Err(back) = st.shared.commands.push(cmd) {
        cmd = back;
        std::thread::sleep(Duration::from_millis(1));
    }
    // Let the servo thread apply the removal, so that its last outputs are in the outbox.
    std::thread::sleep(Duration::from_nanos(3 * st.shared.period_ns) + Duration::from_millis(5));
    let ns = st.sessions.lock().expect("sessions lock").remove(&session);
    if let Some(b) = st.ros2.lock().expect("ros2 lock").as_mut() {
        b.ended(session);
    }
    if let Some(mut ns) = ns {
        let c = ns.stats;
        eprintln!(
            "session {session:016x} ended: master samples accepted {}, late {}, lost {}, refused {}; server samples sent {}",
            c.accepted, c.late, c.lost, c.refused, c.sent
        );
        st.ended.lock().expect("ended lock").push((session, c));
        // The session's last outputs: recorded, and their events told, before `ended`.
        while let Some(out) = st.shared.slots[slot].outbox.pop() {
            record_and_tell(session, &mut ns, &out.tick);
        }
        let mut claims = st.claims.lock().expect("claims lock");
        for c in &ns.claims {
            claims.remove(c);
        }
        drop(claims);
        let at = ns.last_k + 1;
        ns.emit(at, events::ENDED, String::new());
        std::mem::replace(&mut ns.recorder, Recorders::None).finish(ns.failed);
    }
    while st.shared.slots[slot].outbox.pop().is_some() {}
    st.free.lock().expect("free lock").push(slot);
}

/// Applies `law.*` overrides to a running session at a tick boundary and answers with the
/// session tick they took effect at. Anything else needs a new session, and says so.
fn reconfigure(st: &State, session: u64, slot: usize, set: &[String]) -> ServerMsg {
    if set.is_empty() {
        return refuse("nothing to change: give KEY=VALUE settings, e.g. law.assist=false", Some("set"));
    }
    for kv in set {
        let key = kv.split_once('=').map_or(kv.as_str(), |(k, _)| k).trim();
        if !key.starts_with("law.") || key == "law.kind" {
            return refuse(
                format!(
                    "{key}: only law settings (assist, gains, target impedance) change live; \
                     start a new session to change this one"
                ),
                Some(key),
            );
        }
    }
    let _one_at_a_time = st.reconfiguring.lock().unwrap_or_else(|e| e.into_inner());
    let current = match st.sessions.lock().expect("sessions lock").get(&session) {
        Some(ns) if ns.is_task => {
            return refuse("a task session takes start and stop; reconfiguration is for teleoperation laws", None)
        }
        Some(ns) => ns.scenario.clone(),
        None => return refuse("the session has ended", None),
    };
    let updated = match current.with_sets(set) {
        Ok(sc) => sc,
        Err(e) => return refuse(e.to_string(), Some("set")),
    };
    let ticket = st.tickets.fetch_add(1, Ordering::Relaxed) + 1;
    if st.shared.commands.push(Command::Retune { slot, law: updated.law, ticket }).is_err() {
        return refuse("the servo loop is busy; try again", None);
    }
    // Queued: it will apply, so the next reconfiguration must start from it even if the
    // acknowledgement below comes late.
    if let Some(ns) = st.sessions.lock().expect("sessions lock").get_mut(&session) {
        ns.scenario = updated;
    }
    // The servo thread applies it at its next tick boundary.
    let at = match await_ack(st, slot, ticket) {
        None => return refuse("the change is queued but the servo loop did not confirm it within 0.5 s", None),
        Some(u64::MAX) => return refuse("the session is no longer running", None),
        Some(at) => at,
    };
    if let Some(ns) = st.sessions.lock().expect("sessions lock").get_mut(&session) {
        ns.emit(at, events::RECONFIGURED, set.join(" "));
    }
    ServerMsg::Reconfigured { tick: at }
}

/// Waits (0.5 s and ten ticks at most) for the servo thread to acknowledge command `ticket` on
/// `slot`; the tick it reported (`u64::MAX`: the session was gone), or None on time-out.
fn await_ack(st: &State, slot: usize, ticket: u64) -> Option<u64> {
    let slot = &st.shared.slots[slot];
    let give_up =
        std::time::Instant::now() + Duration::from_millis(500) + Duration::from_nanos(10 * st.shared.period_ns);
    while slot.retuned.load(Ordering::Acquire) < ticket {
        if std::time::Instant::now() > give_up {
            return None;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    Some(slot.retuned_at.load(Ordering::Relaxed))
}

/// The authentication every join and observe carries.
struct Auth<'a> {
    version: u16,
    credential_id: &'a str,
    nonce: &'a str,
    proof: &'a str,
}

/// Checks the version and the proof; returns the credential's secret and the client's nonce.
fn authenticate(st: &State, auth: &Auth) -> Result<(Vec<u8>, [u8; control::NONCE_LEN]), ServerMsg> {
    if auth.version != teleop_protocol::PROTOCOL_VERSION {
        return Err(refuse(
            format!("protocol version {}; this server speaks {}", auth.version, teleop_protocol::PROTOCOL_VERSION),
            Some("version"),
        ));
    }
    let client_nonce = control::parse_nonce("nonce", auth.nonce).map_err(|e| refuse(e.to_string(), Some("nonce")))?;
    let secret = st
        .config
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

fn observe(
    st: &State,
    auth: Auth,
    session: u64,
    addr: SocketAddr,
    events_tx: SyncSender<ServerMsg>,
) -> Result<(ServerMsg, u64), ServerMsg> {
    let (secret, client_nonce) = authenticate(st, &auth)?;
    if addr.port() == 0 {
        return Err(refuse("udp_port must be the port the observer receives on", Some("udp_port")));
    }
    let mut sessions = st.sessions.lock().expect("sessions lock");
    let ns = sessions
        .get_mut(&session)
        .filter(|ns| !ns.ending && !ns.failed)
        .ok_or_else(|| refuse("no such session", Some("session")))?;
    if ns.observers.len() >= MAX_OBSERVERS {
        return Err(refuse(format!("the session already has {MAX_OBSERVERS} observers"), Some("session")));
    }
    let observer = random_u64();
    let server_nonce = random_nonce();
    let key = SessionKey::new(&control::session_key(&secret, observer, &client_nonce, &server_nonce));
    ns.observers.push(Observer { id: observer, key, addr, control: events_tx });
    let at = ns.last_k + 1;
    ns.emit(at, events::OBSERVER, format!("{} observes from {addr}", auth.credential_id));
    let reply = ServerMsg::Observing {
        session,
        observer,
        nonce: control::hex(&server_nonce),
        rate_hz: st.config.rate_hz,
        dim: ns.dim,
    };
    Ok((reply, observer))
}

fn join(
    st: &State,
    auth: Auth,
    request: ScenarioRequest,
    resume: Option<u64>,
    watch_port: Option<u16>,
    peer_ip: std::net::IpAddr,
    events_tx: SyncSender<ServerMsg>,
) -> Result<(ServerMsg, u64, usize), ServerMsg> {
    let (secret, client_nonce) = authenticate(st, &auth)?;
    let credential_id = auth.credential_id;
    if let Some(id) = resume {
        let mut sessions = st.sessions.lock().expect("sessions lock");
        let ns = sessions
            .get_mut(&id)
            .filter(|ns| ns.credential_id == credential_id && ns.orphaned.is_some() && !ns.ending)
            .ok_or_else(|| {
                refuse("no session of this credential is waiting to be resumed under that id", Some("resume"))
            })?;
        let server_nonce = random_nonce();
        ns.key = SessionKey::new(&control::session_key(&secret, id, &client_nonce, &server_nonce));
        ns.window = ReplayWindow::new();
        // A master's new address comes with its first datagram; a supervisor sends none, so it
        // names its port again.
        ns.peer = match (ns.is_task, watch_port) {
            (false, _) => None,
            (true, Some(p)) if p != 0 => Some(SocketAddr::new(peer_ip, p)),
            (true, _) => return Err(refuse("resuming a task session needs watch_port", Some("watch_port"))),
        };
        ns.orphaned = None;
        ns.control = Some(events_tx);
        let at = ns.last_k + 1;
        ns.emit(at, events::REATTACHED, String::new());
        let reply = ServerMsg::Joined {
            session: id,
            nonce: control::hex(&server_nonce),
            udp_port: st.udp_addr.port(),
            rate_hz: st.config.rate_hz,
            dim: ns.dim,
        };
        return Ok((reply, id, ns.slot));
    }
    if let Some(task) = task_request(&request) {
        let watch = watch_port.map(|p| SocketAddr::new(peer_ip, p));
        return join_task(st, &secret, &client_nonce, credential_id, task?, watch, events_tx);
    }
    let sc = match request {
        ScenarioRequest::Builtin { name } => scenario::builtin(&name)
            .ok_or_else(|| refuse(format!("no built-in scenario {name:?}"), Some("scenario.name")))
            .and_then(|t| Scenario::from_toml(t).map_err(|e| refuse(e.to_string(), Some("scenario"))))?,
        ScenarioRequest::Toml { text } => {
            Scenario::from_toml(&text).map_err(|e| refuse(e.to_string(), Some("scenario")))?
        }
    };
    if (sc.run.rate_hz - st.config.rate_hz).abs() > 1e-9 {
        return Err(refuse(
            format!(
                "the scenario runs at {} Hz; this server's servo loop runs at {} Hz",
                sc.run.rate_hz, st.config.rate_hz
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
    let id = random_u64();
    let admission = Admission { id, secret: &secret, client_nonce: &client_nonce, credential_id, events_tx };
    admit_teleop(st, sc, &admission, true)
}

/// Claims the local driver and device a scenario names for session `id` (a ROS 2 arm or device
/// is claimed under its gateway's local name); a remote master may only have the drivers and
/// ROS 2 arms the server offers.
fn claim(st: &State, sc: &Scenario, id: u64, remote: bool) -> Result<Vec<Claim>, ServerMsg> {
    let ros2 = |ns: &String| crate::ros2::gateway::local_name(ns);
    let wanted: Vec<(Claim, &'static str)> = [
        sc.slave.driver.as_ref().map(|n| (Claim { role: LocalRole::Driver, name: n.clone() }, "slave.driver")),
        sc.master.device.as_ref().map(|n| (Claim { role: LocalRole::Device, name: n.clone() }, "master.device")),
        sc.slave.ros2.as_ref().map(|n| (Claim { role: LocalRole::Driver, name: ros2(n) }, "slave.ros2")),
        sc.master.ros2.as_ref().map(|n| (Claim { role: LocalRole::Device, name: ros2(n) }, "master.ros2")),
    ]
    .into_iter()
    .flatten()
    .collect();
    if wanted.is_empty() {
        return Ok(Vec::new());
    }
    let Some(local) = &st.config.local else {
        return Err(refuse("this server has no local path: start it with --shm", Some(wanted[0].1)));
    };
    let uses_ros2 = sc.slave.ros2.is_some() || sc.master.ros2.is_some();
    if uses_ros2 && st.config.ros2.is_none() {
        let field = if sc.slave.ros2.is_some() { "slave.ros2" } else { "master.ros2" };
        return Err(refuse("this server has no ROS 2 bridge: start it with --ros2-domain", Some(field)));
    }
    let offered_arms = st.config.ros2.as_ref().map_or(&[][..], |r| &r.arms[..]);
    let mut claims = st.claims.lock().expect("claims lock");
    for (c, field) in &wanted {
        let offered = match *field {
            "slave.driver" => local.drivers.contains(&c.name),
            "slave.ros2" => offered_arms.iter().any(|ns| ros2(ns) == c.name),
            _ => true,
        };
        if remote && c.role == LocalRole::Driver && !offered {
            let what = if *field == "slave.ros2" { "ROS 2 arm" } else { "arm driver" };
            let name = if *field == "slave.ros2" { sc.slave.ros2.clone().unwrap_or_default() } else { c.name.clone() };
            return Err(refuse(format!("this server offers no {what} {name:?} to remote masters"), Some(field)));
        }
        if let Some(other) = claims.get(c) {
            return Err(refuse(format!("{:?} is in use by session {other:016x}", c.name), Some(field)));
        }
    }
    for (c, _) in &wanted {
        claims.insert(c.clone(), id);
    }
    Ok(wanted.into_iter().map(|(c, _)| c).collect())
}

/// Starts the ROS 2 bridge's stand-ins for the ROS 2 arm and device session `id` uses.
fn start_gateways(st: &State, sc: &Scenario, id: u64) {
    use crate::ros2::gateway::Kind;
    let Some(local) = &st.config.local else { return };
    let mut bridge = st.ros2.lock().expect("ros2 lock");
    let Some(b) = bridge.as_mut() else { return };
    for (kind, ns) in [(Kind::Arm, &sc.slave.ros2), (Kind::Device, &sc.master.ros2)] {
        if let Some(ns) = ns {
            b.gateway(id, kind, ns, &local.shm);
        }
    }
}

fn release(st: &State, claims: &[Claim]) {
    let mut map = st.claims.lock().expect("claims lock");
    for c in claims {
        map.remove(c);
    }
}

/// A teleoperation session for `sc` (its local driver and device claimed, its recording
/// opened), handed to the servo thread.
fn admit_teleop(
    st: &State,
    sc: Scenario,
    admission: &Admission,
    remote: bool,
) -> Result<(ServerMsg, u64, usize), ServerMsg> {
    let id = admission.id;
    let session = RemoteSession::new(&sc, st.config.watchdog).map_err(|e| refuse(e.to_string(), Some("scenario")))?;
    let claims = claim(st, &sc, id, remote)?;
    let recorder = match &st.config.record_dir {
        None => Ok(Recorders::None),
        Some(dir) => {
            let path = dir.join(format!("session-{id:016x}.mcap"));
            std::fs::create_dir_all(dir)
                .map_err(anyhow::Error::from)
                .and_then(|_| crate::record::RecorderThread::spawn(&path, &sc))
                .map(|rec| Recorders::Teleop(rec, teleop_core::sim::SummaryBuilder::new(&sc)))
                .map_err(|e| refuse(format!("cannot record the session: {e}"), None))
        }
    };
    let recorder = recorder.inspect_err(|_| release(st, &claims))?;
    let ticks = st.shm_node.as_ref().and_then(|node| {
        crate::shm::TickPublisher::new(node, id)
            .inspect_err(|e| eprintln!("session {id:016x}: no local observers: {e:#}"))
            .ok()
    });
    let flags = Flags { assist: sc.law.assist(), ..Flags::default() };
    let held = claims.clone();
    let sc_for_gateways = sc.clone();
    let ns = |slot, key| NetSession {
        flags,
        recorder,
        scenario: sc,
        ticks,
        claims,
        ..NetSession::new(st, slot, key, admission)
    };
    // The gateways first: DDS discovery announces endpoints one after another, and theirs are
    // what the session waits for (its published topics can come later).
    start_gateways(st, &sc_for_gateways, id);
    admit(st, id, 2, ns, Hosted::Teleop(session), admission).inspect_err(|_| {
        // The gateways go before the claims: the next session to claim the arm must find its
        // name free.
        if let Some(b) = st.ros2.lock().expect("ros2 lock").as_mut() {
            b.ended(id);
        }
        release(st, &held);
    })
}

/// A slave-side task a join may ask for.
#[allow(clippy::large_enum_variant)]
enum TaskScenario {
    Grasp(GraspScenario),
    Continuum(ContinuumScenario),
    ContinuumGrasp(teleop_core::continuum::grasp::GraspScenario),
}

impl TaskScenario {
    fn rate_hz(&self) -> f64 {
        match self {
            TaskScenario::Grasp(sc) => sc.run.rate_hz,
            TaskScenario::Continuum(sc) => sc.run.rate_hz,
            TaskScenario::ContinuumGrasp(sc) => sc.run.rate_hz,
        }
    }
}

/// The task scenario a join asks for, if it asks for one (a built-in grasp, continuum or
/// continuum grasp scenario, or a TOML with `task = "grasp"`, `"continuum-table"` or
/// `"continuum-grasp"`), parsed and validated.
fn task_request(request: &ScenarioRequest) -> Option<Result<TaskScenario, ServerMsg>> {
    use teleop_core::continuum::grasp as cgrasp;
    let bad = |e: String| refuse(e, Some("scenario"));
    let text = match request {
        ScenarioRequest::Builtin { name } => teleop_core::grasp::scenario::builtin(name)
            .or_else(|| teleop_core::continuum::scenario::builtin(name))
            .or_else(|| cgrasp::builtin(name))?,
        ScenarioRequest::Toml { text } => text.as_str(),
    };
    if teleop_core::grasp::scenario::is_grasp(text) {
        Some(GraspScenario::from_toml(text).map(TaskScenario::Grasp).map_err(|e| bad(e.to_string())))
    } else if teleop_core::continuum::scenario::is_continuum(text) {
        Some(ContinuumScenario::from_toml(text).map(TaskScenario::Continuum).map_err(|e| bad(e.to_string())))
    } else if cgrasp::is_continuum_grasp(text) {
        Some(cgrasp::GraspScenario::from_toml(text).map(TaskScenario::ContinuumGrasp).map_err(|e| bad(e.to_string())))
    } else {
        None
    }
}

/// The recording of task session `id`, if the server records: `<dir>/session-<id>.mcap`.
fn task_recorder<M: crate::record::Recorded>(
    st: &State,
    id: u64,
    scenario_toml: &str,
    rate_hz: f64,
) -> Result<Option<crate::record::RecorderThread<M>>, ServerMsg> {
    let Some(dir) = &st.config.record_dir else { return Ok(None) };
    let path = dir.join(format!("session-{id:016x}.mcap"));
    std::fs::create_dir_all(dir)
        .map_err(anyhow::Error::from)
        .and_then(|_| crate::record::Recorder::<M>::create_for(&path, scenario_toml, rate_hz))
        .and_then(crate::record::RecorderThread::start)
        .map(Some)
        .map_err(|e| refuse(format!("cannot record the session: {e}"), None))
}

/// A session hosting a slave-side task (the grasp, or the continuum experiment): created
/// stopped, at its start; its task samples go to `watch_port` on the supervisor's host.
fn join_task(
    st: &State,
    secret: &[u8],
    client_nonce: &[u8; control::NONCE_LEN],
    credential_id: &str,
    sc: TaskScenario,
    watch: Option<SocketAddr>,
    events_tx: SyncSender<ServerMsg>,
) -> Result<(ServerMsg, u64, usize), ServerMsg> {
    let watch = watch.filter(|a| a.port() != 0).ok_or_else(|| {
        refuse("a task session streams to the supervisor: give watch_port, the UDP port to send to", Some("watch_port"))
    })?;
    if (sc.rate_hz() - st.config.rate_hz).abs() > 1e-9 {
        return Err(refuse(
            format!("the task runs at {} Hz; this server's servo loop runs at {} Hz", sc.rate_hz(), st.config.rate_hz),
            Some("run.rate_hz"),
        ));
    }
    let id = random_u64();
    let (recorder, hosted, joints) = match sc {
        TaskScenario::Grasp(sc) => {
            let recorder = match task_recorder::<GraspTick>(st, id, &sc.to_toml(), sc.run.rate_hz)? {
                None => Recorders::None,
                Some(rec) => Recorders::Grasp(rec, teleop_core::grasp::GraspSummary::new(&sc)),
            };
            (recorder, Hosted::Grasp(teleop_core::grasp::task::GraspTask::new(&sc)), 3)
        }
        TaskScenario::Continuum(sc) => {
            let recorder = match task_recorder::<ContinuumTick>(st, id, &sc.to_toml(), sc.run.rate_hz)? {
                None => Recorders::None,
                Some(rec) => Recorders::Continuum(
                    rec,
                    teleop_core::continuum::RunSummary::new(&sc, sc.run.controller),
                    1.0 / sc.run.rate_hz,
                ),
            };
            (recorder, Hosted::Continuum(teleop_core::continuum::task::ContinuumTask::new(&sc)), 9)
        }
        TaskScenario::ContinuumGrasp(sc) => {
            let recorder = match task_recorder::<ContinuumGraspTick>(st, id, &sc.to_toml(), sc.run.rate_hz)? {
                None => Recorders::None,
                Some(rec) => Recorders::ContinuumGrasp(rec, Default::default()),
            };
            (recorder, Hosted::ContinuumGrasp(teleop_core::continuum::grasp::GraspTask::new(&sc)), 9)
        }
    };
    let admission = Admission { id, secret, client_nonce, credential_id, events_tx };
    let ns = |slot, key| NetSession {
        peer: Some(watch),
        dim: joints,
        recorder,
        is_task: true,
        ..NetSession::new(st, slot, key, &admission)
    };
    admit(st, id, joints, ns, hosted, &admission)
}

/// Who is being admitted, and how their key is derived.
struct Admission<'a> {
    id: u64,
    secret: &'a [u8],
    client_nonce: &'a [u8; control::NONCE_LEN],
    credential_id: &'a str,
    events_tx: SyncSender<ServerMsg>,
}

impl NetSession {
    /// A fresh session's network state; callers set what differs (peer, recorder…).
    fn new(st: &State, slot: usize, key: SessionKey, a: &Admission) -> Self {
        Self {
            slot,
            key,
            window: ReplayWindow::new(),
            peer: None,
            seq_out: 0,
            dim: 2,
            recorder: Recorders::None,
            task_state: TaskState::default(),
            stats: SessionCounters::default(),
            credential_id: a.credential_id.to_string(),
            orphaned: None,
            // Only teleoperation sessions use it (live reconfiguration); tasks refuse that.
            scenario: Scenario::from_toml(scenario::builtin(scenario::DEFAULT_SCENARIO).expect("built in"))
                .expect("the default scenario is valid"),
            flags: Flags::default(),
            last_k: 0,
            control: Some(a.events_tx.clone()),
            observers: Vec::new(),
            rtt: teleop_core::metrics::Histogram::new(),
            ending: false,
            failed: false,
            created_ns: now_ns() - st.epoch_ns,
            is_task: false,
            ticks: None,
            claims: Vec::new(),
        }
    }
}

/// Takes a slot, derives the key, registers the session and hands its core to the servo
/// thread; the `joined` reply.
fn admit(
    st: &State,
    id: u64,
    dim: u8,
    ns: impl FnOnce(usize, SessionKey) -> NetSession,
    hosted: Hosted,
    a: &Admission,
) -> Result<(ServerMsg, u64, usize), ServerMsg> {
    let slot = st.free.lock().expect("free lock").pop().ok_or_else(|| refuse("the server is full", None))?;
    let server_nonce = random_nonce();
    let key = SessionKey::new(&control::session_key(a.secret, id, a.client_nonce, &server_nonce));
    st.sessions.lock().expect("sessions lock").insert(id, ns(slot, key));
    let mut cmd = Command::Add { slot, session: Box::new(hosted) };
    while let Err(back) = st.shared.commands.push(cmd) {
        cmd = back;
        std::thread::sleep(Duration::from_millis(1));
    }
    let reply = ServerMsg::Joined {
        session: id,
        nonce: control::hex(&server_nonce),
        udp_port: st.udp_addr.port(),
        rate_hz: st.config.rate_hz,
        dim,
    };
    Ok((reply, id, slot))
}

/// Starts or stops a task session at the next tick; answers with the task tick it applies at.
fn task_action(st: &State, session: u64, slot: usize, run: bool) -> ServerMsg {
    let (is_task, finished) = st
        .sessions
        .lock()
        .expect("sessions lock")
        .get(&session)
        .map_or((false, false), |ns| (ns.is_task, ns.task_state.finished));
    if !is_task {
        return refuse("this session is not a task session: start and stop are for slave-side tasks", None);
    }
    if finished {
        return refuse("the task has finished its run; leave and open a new one", None);
    }
    let ticket = st.tickets.fetch_add(1, Ordering::Relaxed) + 1;
    if st.shared.commands.push(Command::Task { slot, run, ticket }).is_err() {
        return refuse("the servo loop is busy; try again", None);
    }
    match await_ack(st, slot, ticket) {
        None => refuse("the task did not confirm within 0.5 s; it applies when the servo loop catches up", None),
        Some(u64::MAX) => refuse("the task is no longer running", None),
        Some(tick) => ServerMsg::TaskAck { running: run, tick },
    }
}
