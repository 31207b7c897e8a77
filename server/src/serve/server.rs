//! A running server: what its threads share ([`State`]), how they start, and how it stops.
//!
//! Threads: the control channel's event loop (every control socket) and its few workers (which
//! hand each connection's bytes to the control plane and reap sessions past their grace), one
//! receives datagrams ([`super::rx`]), one sends the servo thread's outputs and records them
//! ([`super::tx`]), one serves the metrics (if asked, [`super::metrics_http`]), one supervises the
//! local path (if on), and the servo thread itself. Only the servo thread is real-time; the
//! others may lock and allocate. Locks are never nested but in this order: the control plane,
//! then the registry, then the ROS 2 bridge.

use super::bridge::Ros2;
use super::clock::now_ns;
use super::config::ServerConfig;
use super::control::{EventLoop, Outboxes};
use super::effects::{execute, Outcome};
use super::local_path::LocalPath;
use super::registry::{NetCounters, Registry, SessionCounters};
use super::servo::{self, Shared};
use std::net::{SocketAddr, TcpListener, UdpSocket};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;
use teleop_core::control::throttle::ThrottleConfig;
use teleop_core::control::{ControlConfig, ControlPlane, Entropy};
use teleop_core::metrics::AtomicHistogram;
use teleop_core::sim::Scenario;
use teleop_protocol::handshake::{Kdf, Verifier, SALT_LEN};

/// The OS's random source, for session ids, observer ids and nonces.
struct OsEntropy;

impl Entropy for OsEntropy {
    fn fill(&mut self, buf: &mut [u8]) {
        getrandom::fill(buf).expect("the OS random source is available");
    }
}

/// Every credential as the control plane checks it: the file's verifiers, and one derived
/// now (a fresh salt, the default Argon2id cost) for each secret given; the secrets are not
/// kept. Each with its role.
fn verifiers(config: &ServerConfig) -> std::io::Result<Vec<teleop_core::credential::Stored>> {
    let mut out = config.verifiers.clone();
    for (id, secret) in &config.credentials {
        let mut salt = [0u8; SALT_LEN];
        OsEntropy.fill(&mut salt);
        let v = Verifier::derive(secret, salt, Kdf::DEFAULT)
            .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        out.push(teleop_core::credential::Stored { id: id.clone(), verifier: v, role: config.role_of(id) });
    }
    Ok(out)
}

/// Everything the server's threads share.
pub(super) struct State {
    pub config: ServerConfig,
    pub shared: Arc<Shared>,
    /// Who may do what (sans-IO): fed by the control connections, the send thread and the
    /// reaper; its effects are carried out by [`execute`].
    pub plane: Mutex<ControlPlane>,
    /// Every running session's streaming state.
    pub registry: Mutex<Registry>,
    /// Each control connection's queue of lines to write.
    pub outboxes: Outboxes,
    /// The control channel's TLS configuration; None: plaintext.
    pub tls: Option<Arc<rustls::ServerConfig>>,
    pub counters: Arc<NetCounters>,
    /// Sessions that ended, with their counters (for the shutdown report and tests).
    pub ended: Mutex<Vec<(u64, SessionCounters)>>,
    pub udp: UdpSocket,
    /// The server clock's origin (CLOCK_MONOTONIC, ns): stamps on the wire count from it.
    pub epoch_ns: u64,
    /// Every session's net round trips, server-measured (for the live line).
    pub rtt: AtomicHistogram,
    /// One servo command with an acknowledgement at a time per slot: the servo thread
    /// acknowledges through one register per slot.
    pub servo_commands: Vec<Mutex<()>>,
    pub local_path: LocalPath,
    pub ros2: Mutex<Ros2>,
    /// The live views' end of the send thread (`--foxglove`, `--http`).
    pub live: Option<Arc<super::live::Feed>>,
    pub(super) next_request: AtomicU64,
}

impl State {
    /// The control plane. A panic while it was held (a bug, never input: the plane refuses bad
    /// input) must not stop every other thread with it: the plane is used as it was left.
    pub fn plane(&self) -> std::sync::MutexGuard<'_, ControlPlane> {
        self.plane.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The server clock (ns since the server started).
    pub fn clock_ns(&self) -> u64 {
        now_ns() - self.epoch_ns
    }

    /// Runs `f` on the control plane and carries out what it decided.
    pub fn with_plane(&self, f: impl FnOnce(&mut ControlPlane)) -> Outcome {
        let effects = {
            let mut p = self.plane();
            f(&mut p);
            p.drain()
        };
        execute(self, effects)
    }
}

/// A running server.
pub struct Server {
    state: Arc<State>,
    pub control_addr: SocketAddr,
    pub stream_addr: SocketAddr,
    /// Where the metrics are served, if they are.
    pub metrics_addr: Option<SocketAddr>,
    /// Where Foxglove live is served, if it is, and what it counted.
    pub foxglove_addr: Option<SocketAddr>,
    pub foxglove_counters: Option<Arc<super::live::ViewCounters>>,
    /// The web view's address (`--http`), once bound, and what it counted.
    pub http_addr: Option<SocketAddr>,
    pub web_counters: Option<Arc<super::live::ViewCounters>>,
    threads: Vec<JoinHandle<()>>,
    /// What the servo thread could not get (real-time scheduling etc.).
    pub realtime_refused: Vec<String>,
}

impl Server {
    /// Checks the configuration, binds every address and starts every thread.
    pub fn start(config: ServerConfig) -> std::io::Result<Self> {
        config.validate().map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
        // Everything that can fail is bound before any thread starts.
        let metrics_listener = config.metrics.map(TcpListener::bind).transpose()?;
        let foxglove_listener = config.foxglove.map(TcpListener::bind).transpose()?;
        let foxglove_addr = foxglove_listener.as_ref().map(TcpListener::local_addr).transpose()?;
        let http_listener = config.http.map(TcpListener::bind).transpose()?;
        let http_addr = http_listener.as_ref().map(TcpListener::local_addr).transpose()?;
        let listener = TcpListener::bind(config.control)?;
        let udp = UdpSocket::bind(config.stream)?;
        udp.set_read_timeout(Some(Duration::from_millis(20)))?;
        super::clock::grow_receive_buffer(std::os::fd::AsRawFd::as_raw_fd(&udp), 8 << 20);
        if !super::servo_net::stamp_arrivals(std::os::fd::AsRawFd::as_raw_fd(&udp)) {
            tracing::warn!("the kernel does not stamp arrivals (SO_TIMESTAMPNS): they are stamped when read");
        }
        let (control_addr, stream_addr) = (listener.local_addr()?, udp.local_addr()?);
        let tls = super::tls::from_config(&config)?;
        let event_loop = EventLoop::new(listener)?;
        let shared = Arc::new(Shared {
            spin_ns: config.spin_ns,
            ..Shared::new(config.max_sessions, config.rate_hz, config.servo_threads)
        });
        let mut feed = super::live::Feed::new(config.rate_hz);
        let foxglove_frames = foxglove_listener.as_ref().map(|_| feed.view(false));
        let web_frames = http_listener.as_ref().map(|_| feed.view(true));
        let live = (foxglove_frames.is_some() || web_frames.is_some()).then(|| Arc::new(feed));
        let plane = ControlPlane::new(
            ControlConfig {
                rate_hz: config.rate_hz,
                udp_port: stream_addr.port(),
                slots: config.max_sessions,
                servo_threads: config.servo_threads,
                watchdog: config.watchdog,
                grace_ns: config.grace.as_nanos() as u64,
                credentials: verifiers(&config)?,
                throttle: (ThrottleConfig::ADDRESS, ThrottleConfig::CREDENTIAL),
                limits: config.limits,
                budget: config.compute_budget.then(|| {
                    let model = config.cost_model.unwrap_or_else(|| super::budget::measure(config.rate_hz));
                    tracing::info!(
                        base_us = model.base_ns / 1e3,
                        per_substep_us = model.per_substep_ns / 1e3,
                        task_us = ?teleop_core::task::TASK_KINDS
                            .iter()
                            .zip(model.task_ns)
                            .map(|((kind, ..), ns)| format!("{kind} {:.1}", ns / 1e3))
                            .collect::<Vec<_>>(),
                        threads = config.servo_threads,
                        "compute budget: sessions may take 60 % of each servo period on each servo thread, one credential half of all of it"
                    );
                    teleop_core::control::budget::Budget::for_threads(1e9 / config.rate_hz, config.servo_threads, model)
                }),
                max_observers: teleop_core::control::MAX_OBSERVERS,
                offers: config.offers(),
            },
            Box::new(OsEntropy),
        );
        let state = Arc::new(State {
            local_path: LocalPath::open(&config)?,
            ros2: Mutex::new(Ros2::start(&config)?),
            config,
            shared: shared.clone(),
            plane: Mutex::new(plane),
            registry: Mutex::new(Registry::new()),
            outboxes: event_loop.outboxes(),
            tls,
            counters: Arc::new(NetCounters::default()),
            ended: Mutex::new(Vec::new()),
            udp: udp.try_clone()?,
            epoch_ns: now_ns(),
            rtt: AtomicHistogram::new(),
            servo_commands: (0..shared.slots.len()).map(|_| Mutex::new(())).collect(),
            live,
            next_request: AtomicU64::new(0),
        });
        {
            // Weak: the bridge lives in the state it reaches back into.
            let weak = Arc::downgrade(&state);
            state.ros2.lock().expect("ros2 lock").set_control(Box::new(move |session, set| {
                let st = weak.upgrade().ok_or("the server is stopping")?;
                let request = st.next_request.fetch_add(1, Ordering::Relaxed);
                let out = st.with_plane(|p| p.reconfigure_request(request, session, set));
                out.answer(request).unwrap_or_else(|| Err("the request was not answered".into()))
            }));
        }
        let mut threads = Vec::new();
        let foxglove_counters = match (foxglove_listener, foxglove_frames) {
            (Some(listener), Some(frames)) => {
                let (counters, thread) = super::foxglove::spawn(listener, frames, shared.clone())?;
                threads.push(thread);
                Some(counters)
            }
            _ => None,
        };
        let web_counters = match (http_listener, web_frames) {
            (Some(listener), Some(frames)) => {
                let tls = state.tls.as_ref().map(super::tls::http_config);
                let (counters, web_threads) = super::web::spawn(state.clone(), listener, frames, tls)?;
                threads.extend(web_threads);
                Some(counters)
            }
            _ => None,
        };
        let sup_state = state.clone();
        threads.extend(super::local_path::supervise(&state.config, shared.clone(), move || {
            super::admission::wanted_ports(&sup_state)
        })?);

        let tx_state = state.clone();
        let sender = std::thread::Builder::new().name("teleop-tx".into()).spawn(move || super::tx::run(&tx_state))?;
        let sender_thread = sender.thread().clone();
        threads.push(sender);

        let (rt_tx, rt_rx) = std::sync::mpsc::channel::<Vec<String>>();
        let cpus = super::clock::allowed_cpus();
        for thread in 0..shared.threads.len() {
            let servo_shared = shared.clone();
            let outgoing = super::servo_net::Outgoing::new(
                udp.try_clone()?,
                state.epoch_ns,
                state.counters.clone(),
                super::servo_net::MAX_QUEUED_NS,
                state.config.send_policy,
            );
            let realtime = state.config.realtime;
            // Servo thread i on the i-th CPU allowed: two never share a core while there are
            // cores enough.
            let cpu = (!cpus.is_empty()).then(|| cpus[thread % cpus.len()]);
            let hook = state.config.servo_thread_hook;
            let (rt_tx, sender) = (rt_tx.clone(), sender_thread.clone());
            threads.push(std::thread::Builder::new().name(format!("teleop-servo-{thread}")).spawn(move || {
                let refused = if realtime { super::clock::try_realtime(80, cpu) } else { vec!["not requested".into()] };
                let _ = rt_tx.send(refused.into_iter().map(|r| format!("servo thread {thread}: {r}")).collect());
                servo::run(
                    servo_shared,
                    thread,
                    Some(outgoing),
                    || sender.unpark(),
                    || hook.into_iter().for_each(|h| h()),
                );
            })?);
        }
        drop(rt_tx);
        let mut realtime_refused: Vec<String> = rt_rx.iter().take(shared.threads.len()).flatten().collect();
        realtime_refused.sort();

        let rx_state = state.clone();
        threads.push(std::thread::Builder::new().name("teleop-rx".into()).spawn(move || super::rx::run(&rx_state))?);

        let ctl_state = state.clone();
        threads.push(
            std::thread::Builder::new()
                .name("teleop-control".into())
                .spawn(move || super::control::run(&ctl_state, event_loop))?,
        );
        let metrics_addr = match metrics_listener {
            None => None,
            Some(listener) => {
                listener.set_nonblocking(true)?;
                let local = listener.local_addr()?;
                let m_state = state.clone();
                threads.push(
                    std::thread::Builder::new()
                        .name("teleop-metrics".into())
                        .spawn(move || super::metrics_http::serve(&m_state, &listener))?,
                );
                Some(local)
            }
        };
        tracing::info!(
            control = %control_addr, stream = %stream_addr, rate_hz = state.config.rate_hz,
            "serving: control tcp://{control_addr}, stream udp://{stream_addr}"
        );
        Ok(Self {
            state,
            control_addr,
            stream_addr,
            metrics_addr,
            foxglove_addr,
            foxglove_counters,
            http_addr,
            web_counters,
            threads,
            realtime_refused,
        })
    }

    /// Starts a session of this server's own (`serve --local`): its master is the local device
    /// the scenario names (`master.device`, or a ROS 2 device), its slave simulated or an arm
    /// driver (`slave.driver`, or a ROS 2 arm). It runs until the server stops; its id names
    /// it to observers.
    pub fn start_local(&self, sc: Scenario) -> Result<u64, String> {
        let mut started = Err(String::new());
        let out = self.state.with_plane(|p| started = p.start_local(sc));
        let id = started?;
        match out.admission(id) {
            Some(Err(why)) => Err(why),
            _ => Ok(id),
        }
    }

    /// Every metric at this moment (what `GET /metrics` renders).
    pub fn snapshot(&self) -> super::prometheus::Snapshot {
        super::metrics_http::snapshot(&self.state)
    }

    /// The server's clock (ns since it started): what its samples are stamped with.
    pub fn clock_ns(&self) -> u64 {
        self.state.clock_ns()
    }

    /// Net round trips (server → client → server, the client's hold left out) of every
    /// session so far, server-measured (ns).
    pub fn rtt(&self) -> teleop_core::metrics::Histogram {
        self.state.rtt.snapshot()
    }

    /// What came of the credential handshakes and logins so far.
    pub fn auth_counters(&self) -> teleop_core::control::AuthCounters {
        self.state.plane().auth_counters()
    }

    pub fn counters(&self) -> &NetCounters {
        &self.state.counters
    }

    /// Every servo thread's counters together.
    pub fn servo_stats(&self) -> servo::ServoTotals {
        self.state.shared.totals()
    }

    /// Each servo thread's own counters.
    pub fn servo_thread_stats(&self) -> Vec<servo::ServoTotals> {
        self.state.shared.threads.iter().map(|t| t.stats.totals()).collect()
    }

    /// How many sessions each servo thread runs now.
    pub fn servo_thread_sessions(&self) -> Vec<u64> {
        self.state.shared.threads.iter().map(|t| t.sessions.load(Ordering::Relaxed)).collect()
    }

    /// What the ROS 2 bridge published, dropped (its queue full) and failed to publish; None
    /// with the bridge off.
    #[cfg(feature = "ros2")]
    pub fn ros2_stats(&self) -> Option<Arc<crate::ros2::BridgeStats>> {
        self.state.ros2.lock().expect("ros2 lock").bridge.as_ref().map(|b| b.stats.clone())
    }

    /// The ROS 2 arms and devices of the running sessions, with their gateways' counters.
    #[cfg(feature = "ros2")]
    pub fn ros2_gateways(&self) -> Vec<crate::ros2::GatewayInfo> {
        self.state.ros2.lock().expect("ros2 lock").bridge.as_ref().map(|b| b.gateways()).unwrap_or_default()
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
        self.state.plane().sessions().len()
    }

    /// Ends every session (their recordings closed, `ended` told), then stops every thread and
    /// waits for them.
    pub fn stop(mut self) {
        self.state.with_plane(|p| p.end_all());
        self.join_threads();
        // The bridge stops here, on this thread (outside its lock): were the state's last
        // reference let go by the bridge's service worker, the bridge would be dropped there.
        let _bridge = std::mem::take(&mut *self.state.ros2.lock().expect("ros2 lock"));
        tracing::info!("stopped");
    }

    fn join_threads(&mut self) {
        self.state.shared.stop.store(true, Ordering::Relaxed);
        for t in self.threads.drain(..) {
            t.thread().unpark();
            let _ = t.join();
        }
    }
}

/// A server dropped without [`Server::stop`] (its owner panicked: a failed test) still stops
/// its threads, so that they do not run on beside whatever comes next; its sessions are not
/// ended one by one (the control plane's lock may be the panic's).
impl Drop for Server {
    fn drop(&mut self) {
        self.join_threads();
    }
}
