//! `serve`: the flags become a [`ServerConfig`], which `ServerConfig::validate` checks (the
//! CLI checks only what it parses itself: addresses, times, credentials); then the server runs
//! until its duration is up or a signal stops it, with a status event every second.

use super::{ensure_usage, Error, Exit, OrExit};
use anyhow::Context;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::Duration;
use teleop_core::credential::Credential;
use teleop_core::remote::WatchdogConfig;
use teleop_core::sim::Scenario;
use teleop_server::serve::config::ServiceMapping;
use teleop_server::serve::{LocalConfig, Ros2Config, Server, ServerConfig, ShmConfig, TlsIdentity};

#[derive(clap::Args)]
pub struct Args {
    /// Control (TCP) address, HOST:PORT; HOST an IP address or a name (localhost:7700), bound
    /// at the first IPv4 address it resolves to, else its first.
    #[arg(long, default_value = "127.0.0.1:7700", value_name = "HOST:PORT")]
    pub control: String,
    /// Streaming (UDP) address, HOST:PORT, as --control.
    #[arg(long, default_value = "127.0.0.1:7701", value_name = "HOST:PORT")]
    pub stream: String,
    /// Servo rate (Hz); sessions' scenarios must run at it.
    #[arg(long, default_value_t = 1000.0)]
    pub rate: f64,
    #[arg(long, default_value_t = 64)]
    pub max_sessions: usize,
    /// Servo threads the sessions are spread over, each session on the least loaded one at
    /// admission (default: one per CPU this process may run on; with --realtime, thread i is
    /// pinned to the i-th of those CPUs).
    #[arg(long, value_name = "N")]
    pub servo_threads: Option<usize>,
    /// Control connections at most, all clients together (one beyond is told so and closed).
    #[arg(long, default_value_t = 512)]
    pub max_connections: usize,
    /// Control connections at most from one address (an IPv6 address's /64).
    #[arg(long, default_value_t = 64)]
    pub max_connections_per_address: usize,
    /// Admit sessions whatever their work per tick (by default a session that would take the
    /// servo thread past 60 % of its period, or one credential's sessions past half of that,
    /// is refused).
    #[arg(long)]
    pub no_compute_budget: bool,
    /// A token scrapers of --metrics must send (`Authorization: Bearer TOKEN`); from the
    /// environment, not the command line.
    #[arg(long = "metrics-token-env", env = "TELEOP_METRICS_TOKEN", hide = true, hide_env_values = true)]
    pub metrics_token: Option<String>,
    /// The control channel's TLS 1.3 certificate chain (PEM), with --tls-key: needed to serve
    /// on an address other than loopback (`teleop-server tls-cert` makes a self-signed one;
    /// clients pin it with --server-ca).
    #[arg(long, value_name = "FILE", requires = "tls_key")]
    pub tls_cert: Option<PathBuf>,
    /// The private key of --tls-cert (PEM), readable by the server's user only.
    #[arg(long, value_name = "FILE", requires = "tls_cert")]
    pub tls_key: Option<PathBuf>,
    /// Serve the control channel in plaintext on an address other than loopback. Anyone on
    /// the path then reads scenarios, session ids and events, and can hijack a joined
    /// connection by injecting lines into it (samples stay encrypted). For a trusted network
    /// (a VPN) only.
    #[arg(long, conflicts_with = "tls_cert")]
    pub insecure_plaintext: bool,
    /// Seconds a control connection has to join or observe before it is closed.
    #[arg(long, default_value_t = 10.0)]
    pub handshake_timeout_s: f64,
    /// Watchdog timeout (ms) without master input before the safe state.
    #[arg(long, default_value_t = 30.0)]
    pub watchdog_ms: f64,
    /// The credentials clients may join with: a file of verifiers written by `teleop-server
    /// credential add` (the server never sees their secrets). Credentials are needed unless
    /// only `--local` sessions are served: this file, TELEOP_CREDENTIALS, or --credential.
    /// Each id has a role there (`credential add --role`): operator, observer or trainer.
    #[arg(long = "credentials", value_name = "FILE")]
    pub credentials_file: Option<PathBuf>,
    /// Credentials as ID:SECRET (or ROLE@ID:SECRET) lines, one per line (kept out of the
    /// command line, where `ps` shows it).
    #[arg(long = "credentials-env", env = "TELEOP_CREDENTIALS", hide = true, hide_env_values = true)]
    pub credentials_env: Option<String>,
    /// A credential clients may join with, ID:SECRET (repeatable): for trying things on one
    /// machine; anyone who can list processes can read it. Prefer --credentials FILE. An
    /// operator; ROLE@ID:SECRET gives another role: observer@ID:SECRET observes any session and
    /// does nothing else, trainer@ID:SECRET also reconfigures any session (the same prefix in
    /// TELEOP_CREDENTIALS).
    #[arg(long = "credential", value_name = "[ROLE@]ID:SECRET")]
    pub credentials: Vec<String>,
    /// Turn on the local zero-copy path (iceoryx2 shared memory): arm drivers, local
    /// haptic devices and local observers on this host.
    #[arg(long)]
    pub shm: bool,
    /// Directory of iceoryx2's management files (with the prefix, at most 62 bytes: iceoryx2
    /// puts Unix sockets there).
    #[arg(long = "shm-root", default_value = "/tmp/iceoryx2")]
    pub shm_root: PathBuf,
    /// Prefix of every iceoryx2 object of this server.
    #[arg(long = "shm-prefix", default_value = "teleop_")]
    pub shm_prefix: String,
    /// An arm driver remote masters may name as their slave (`slave.driver`); repeatable;
    /// implies --shm.
    #[arg(long = "driver", value_name = "NAME")]
    pub drivers: Vec<String>,
    /// Start a session from this scenario (file or built-in name) whose master is a local
    /// device (`master.device`), its slave simulated or an arm driver; repeatable; implies
    /// --shm.
    #[arg(long = "local", value_name = "SCENARIO")]
    pub locals: Vec<String>,
    /// Try real-time scheduling, CPU affinity (each servo thread its own CPU) and locked memory
    /// for the servo threads.
    #[arg(long)]
    pub realtime: bool,
    /// Stop after this many seconds (default: run until killed).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Record every session to DIR/session-<id>.mcap. A server killed mid-session leaves each
    /// readable up to its last 100 ms (without its summary section: `recover` rebuilds it).
    #[arg(long, value_name = "DIR")]
    pub record: Option<PathBuf>,
    /// Seconds a session whose connection was lost waits (in the safe state) to be resumed.
    #[arg(long, default_value_t = 10.0)]
    pub grace_s: f64,
    /// Serve metrics in the Prometheus text format at http://HOST:PORT/metrics (e.g.
    /// 127.0.0.1:9700; HOST as for --control).
    #[arg(long, value_name = "HOST:PORT")]
    pub metrics: Option<String>,
    /// Serve every teleoperation session live to Foxglove at ws://HOST:PORT (its WebSocket
    /// protocol: in Foxglove, open a connection, Foxglove WebSocket, that URL): each session's
    /// scene for the 3D panel and its tick for plots, at 30 Hz. Loopback only (the protocol has
    /// no authentication): tunnel to it from elsewhere (ssh -L 8765:127.0.0.1:8765 HOST).
    #[arg(long, value_name = "HOST:PORT")]
    pub foxglove: Option<String>,
    /// Serve the live web page at http://HOST:PORT/ (https:// with --tls-cert): the session
    /// list, each session drawn with its error charts and events, a classroom view of several
    /// side by side, and trainer controls. Log in with a credential of this server. Plaintext
    /// only on loopback unless --insecure-plaintext (the login carries the secret).
    #[arg(long, value_name = "HOST:PORT")]
    pub http: Option<String>,
    /// Spin this many µs before each servo deadline instead of sleeping (a busy core for
    /// that long every period; absorbs wake-up latency — for a core given to the server).
    #[arg(long, default_value_t = 0.0)]
    pub spin_us: f64,
    /// Publish every session's state on ROS 2 (CRTK topics) in this DDS domain
    /// (ROS_DOMAIN_ID, 0..=232); off without it.
    #[arg(long, value_name = "ID")]
    pub ros2_domain: Option<u16>,
    /// Samples per second per ROS 2 topic.
    #[arg(long, default_value_t = 100.0, value_name = "HZ")]
    pub ros2_rate: f64,
    /// The ROS 2 namespace the sessions' topics go under.
    #[arg(long, default_value = "/teleop", value_name = "NS")]
    pub ros2_namespace: String,
    /// A ROS 2 arm (its CRTK namespace, e.g. /wam) remote masters may name as their slave
    /// (`slave.ros2`); repeatable; needs --ros2-domain, implies --shm.
    #[arg(long = "ros2-arm", value_name = "NS", requires = "ros2_domain")]
    pub ros2_arms: Vec<String>,
    /// Offer session control as ROS 2 services (set_assist, reconfigure), mapped onto DDS
    /// as the RMW of your ROS 2 nodes expects (enhanced: rmw_fastrtps_cpp, ROS 2's
    /// default; cyclone: rmw_cyclonedds_cpp). Off without it: DDS has no access control of
    /// its own, so anyone on the domain could change any session's law.
    #[arg(long, value_enum, value_name = "MAPPING", requires = "ros2_domain")]
    pub ros2_services: Option<ServiceMapping>,
}

/// The address a `HOST:PORT` flag names. Text that is no `HOST:PORT` is a usage error; a
/// host that does not resolve, a network one (exit 4).
pub fn resolve(flag: &str, text: &str) -> Result<SocketAddr, Error> {
    let port_ok = text.rsplit_once(':').is_some_and(|(host, port)| !host.is_empty() && port.parse::<u16>().is_ok());
    ensure_usage(port_ok, || format!("{flag} {text:?}: expected HOST:PORT, e.g. 127.0.0.1:7700 or localhost:7700"))?;
    let addrs: Vec<SocketAddr> = text
        .to_socket_addrs()
        .with_context(|| format!("{flag} {text}: cannot resolve the host"))
        .or_exit(Exit::Network)?
        .collect();
    let first = addrs.iter().find(|a| a.is_ipv4()).or(addrs.first()).copied();
    first.ok_or_else(|| Error::new(Exit::Network, anyhow::anyhow!("{flag} {text}: the host has no address")))
}

/// The server's configuration from the flags, validated.
fn config(a: &Args, locals: &[Scenario]) -> Result<ServerConfig, Error> {
    let control = resolve("--control", &a.control)?;
    let stream = resolve("--stream", &a.stream)?;
    let metrics = a.metrics.as_deref().map(|m| resolve("--metrics", m)).transpose()?;
    let foxglove = a.foxglove.as_deref().map(|m| resolve("--foxglove", m)).transpose()?;
    let http = a.http.as_deref().map(|m| resolve("--http", m)).transpose()?;
    let credentials = a
        .credentials
        .iter()
        .enumerate()
        .map(|(i, c)| {
            // Named by position: the text holds the secret, which is not repeated.
            c.parse::<Credential>().map_err(|e| Error::usage(format_args!("--credential (#{}): {e}", i + 1)))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let mut credentials = credentials;
    if let Some(text) = &a.credentials_env {
        let list = teleop_core::credential::parse_list(text)
            .map_err(|e| Error::usage(format_args!("TELEOP_CREDENTIALS: {e} (one [ROLE@]ID:SECRET per line)")))?;
        credentials.extend(list);
    }
    let verifiers =
        a.credentials_file.as_deref().map(|f| super::credential::read(f, false)).transpose()?.unwrap_or_default();
    ensure_usage(!credentials.is_empty() || !verifiers.is_empty() || !locals.is_empty(), || {
        "no credentials: give --credentials FILE (write it with `teleop-server credential add FILE ID`), \
         TELEOP_CREDENTIALS (ID:SECRET lines), or --credential ID:SECRET; only a server of --local sessions needs none"
            .to_string()
    })?;
    ensure_usage(
        a.metrics_token.as_ref().is_none_or(|t| t.len() >= 16 && t.is_ascii() && !t.contains(char::is_whitespace)),
        || "TELEOP_METRICS_TOKEN must be at least 16 printable ASCII characters without spaces".to_string(),
    )?;
    if let (Some(m), None) = (&metrics, &a.metrics_token) {
        if !m.ip().is_loopback() {
            tracing::warn!(
                metrics = %m,
                "the metrics are served beyond this host without a token: scrapers elsewhere get the totals, not the sessions; set TELEOP_METRICS_TOKEN"
            );
        }
    }
    ensure_usage(a.handshake_timeout_s.is_finite() && a.handshake_timeout_s >= 0.1, || {
        format!("--handshake-timeout-s must be a number of seconds ≥ 0.1, got {}", a.handshake_timeout_s)
    })?;
    ensure_usage(a.max_connections >= 1 && a.max_connections_per_address >= 1, || {
        "--max-connections and --max-connections-per-address must be at least 1".to_string()
    })?;
    ensure_usage(a.watchdog_ms.is_finite(), || format!("--watchdog-ms must be a number of ms, got {}", a.watchdog_ms))?;
    let grace = Duration::try_from_secs_f64(a.grace_s)
        .map_err(|_| Error::usage(format_args!("--grace-s must be a number of seconds ≥ 0, got {}", a.grace_s)))?;
    ensure_usage(a.spin_us.is_finite() && a.spin_us >= 0.0, || format!("--spin-us must be ≥ 0, got {}", a.spin_us))?;
    ensure_usage(a.duration.is_none_or(|d| d.is_finite() && d > 0.0), || {
        format!("--duration must be a number of seconds > 0, got {}", a.duration.unwrap_or_default())
    })?;
    // A watchdog shorter than half a tick rounds to none, which `validate` refuses.
    let ticks = (a.watchdog_ms * 1e-3 * a.rate).round() as u32;
    // ROS 2 arms and devices reach the servo loop through the local path.
    let local =
        (a.shm || !a.drivers.is_empty() || !a.ros2_arms.is_empty() || !locals.is_empty()).then(|| LocalConfig {
            shm: ShmConfig { root: a.shm_root.clone(), prefix: a.shm_prefix.clone() },
            drivers: a.drivers.clone(),
        });
    let ros2 = a.ros2_domain.map(|domain_id| Ros2Config {
        domain_id,
        rate_hz: a.ros2_rate,
        namespace: a.ros2_namespace.clone(),
        arms: a.ros2_arms.clone(),
        services: a.ros2_services,
    });
    let tls = match (&a.tls_cert, &a.tls_key) {
        (Some(cert), Some(key)) => {
            let read = |p: &PathBuf, what: &str| {
                std::fs::read(p).with_context(|| format!("cannot read the TLS {what} {}", p.display())).usage()
            };
            Some(TlsIdentity {
                cert_pem: read(cert, "certificate (--tls-cert)")?,
                key_pem: read(key, "key (--tls-key)")?,
            })
        }
        _ => None,
    };
    let cfg = ServerConfig {
        control,
        stream,
        rate_hz: a.rate,
        max_sessions: a.max_sessions,
        servo_threads: a.servo_threads.unwrap_or_else(teleop_server::serve::default_servo_threads),
        watchdog: WatchdogConfig::with_timeout(ticks, a.rate),
        credentials: Vec::new(),
        roles: Vec::new(),
        verifiers,
        limits: teleop_core::control::ConnLimits {
            total: a.max_connections,
            per_address: a.max_connections_per_address,
            handshake_ns: (a.handshake_timeout_s * 1e9) as u64,
        },
        compute_budget: !a.no_compute_budget,
        cost_model: None,
        realtime: a.realtime,
        grace,
        record_dir: a.record.clone(),
        servo_thread_hook: None,
        send_policy: Default::default(),
        spin_ns: (a.spin_us * 1e3).round() as u64,
        metrics,
        foxglove,
        http,
        metrics_token: a.metrics_token.clone(),
        tls,
        insecure_plaintext: a.insecure_plaintext,
        local,
        ros2,
    }
    .with_credentials(&credentials);
    cfg.validate().usage()?;
    Ok(cfg)
}

/// Why `Server::start` failed: an address that cannot be bound is named (exit 4). The server
/// says only the OS error, so on failure each address is tried alone to find the one at fault.
fn start_error(cfg: &ServerConfig, e: std::io::Error) -> Error {
    let tcp = |a: SocketAddr| std::net::TcpListener::bind(a).err();
    let binds = [
        ("--control", Some(cfg.control), tcp(cfg.control)),
        ("--stream", Some(cfg.stream), std::net::UdpSocket::bind(cfg.stream).err()),
        ("--metrics", cfg.metrics, cfg.metrics.and_then(tcp)),
        ("--foxglove", cfg.foxglove, cfg.foxglove.and_then(tcp)),
        ("--http", cfg.http, cfg.http.and_then(tcp)),
    ];
    for (flag, addr, err) in binds {
        if let (Some(addr), Some(err)) = (addr, err) {
            return Error::new(Exit::Network, anyhow::anyhow!("{flag} {addr}: cannot bind: {err}"));
        }
    }
    let network = matches!(e.kind(), std::io::ErrorKind::AddrInUse | std::io::ErrorKind::AddrNotAvailable);
    Error::new(if network { Exit::Network } else { Exit::Failure }, anyhow::anyhow!("cannot start the server: {e}"))
}

pub fn run(a: Args) -> Result<(), Error> {
    let locals =
        a.locals.iter().map(|l| teleop_server::scenarios::load(l, &[])).collect::<Result<Vec<_>, _>>().usage()?;
    let cfg = config(&a, &locals)?;
    let srv = Server::start(cfg.clone()).map_err(|e| start_error(&cfg, e))?;
    if let Some(r) = &cfg.ros2 {
        println!("ROS 2: DDS domain {}, topics under {}/session_<id>/ at {} Hz", r.domain_id, r.namespace, r.rate_hz);
    }
    println!("serving: control tcp://{} stream udp://{} at {} Hz", srv.control_addr, srv.stream_addr, cfg.rate_hz);
    if let Some(l) = &cfg.local {
        println!(
            "local path: iceoryx2 root {} prefix {}; drivers offered to remote masters: {}",
            l.shm.root.display(),
            l.shm.prefix,
            if l.drivers.is_empty() { "none".to_string() } else { l.drivers.join(", ") }
        );
    }
    for sc in locals {
        let what = describe_local(&sc);
        let name = sc.name.clone();
        match srv.start_local(sc) {
            Ok(id) => println!("local session {id:016x} ({name}): {what}"),
            Err(e) => {
                srv.stop();
                return Err(anyhow::anyhow!("cannot start the local session {name}: {e}").into());
            }
        }
    }
    if let Some(m) = srv.metrics_addr {
        println!("metrics: http://{m}/metrics");
    }
    if let Some(f) = srv.foxglove_addr {
        println!("Foxglove live: ws://{f} (Foxglove: open a connection, Foxglove WebSocket)");
    }
    if let Some(h) = srv.http_addr {
        let scheme = if cfg.tls.is_some() { "https" } else { "http" };
        println!("web view: {scheme}://{h}/ (log in with a credential of this server)");
    }
    if cfg.realtime && !srv.realtime_refused.is_empty() {
        tracing::warn!(refused = %srv.realtime_refused.join(", "), "the servo thread runs without real-time settings (carrying on)");
    }
    watch(&srv, a.duration);
    let dropped: Vec<String> =
        srv.counters().dropped.lock().expect("lock").iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("dropped: {}", if dropped.is_empty() { "none".to_string() } else { dropped.join(", ") });
    srv.stop();
    Ok(())
}

fn describe_local(sc: &Scenario) -> String {
    let master = match (&sc.master.device, &sc.master.ros2) {
        (Some(d), _) => format!("device {d}"),
        (_, Some(ns)) => format!("ROS 2 device {ns}"),
        _ => "?".into(),
    };
    let slave = match (&sc.slave.driver, &sc.slave.ros2) {
        (Some(d), _) => format!("driver {d}"),
        (_, Some(ns)) => format!("ROS 2 arm {ns}"),
        _ => "simulated".into(),
    };
    format!("master {master}, slave {slave}")
}

/// Set by SIGINT or SIGTERM while `serve` runs.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, Relaxed);
}

fn stop_on_signals() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_stop_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_stop_signal as *const () as libc::sighandler_t);
    }
}

/// Runs until `duration` is up or a signal comes, with a status event every second.
fn watch(srv: &Server, duration: Option<f64>) {
    let start = std::time::Instant::now();
    let mut last_ticks = 0;
    stop_on_signals();
    loop {
        // A second between status events, cut short by SIGINT or SIGTERM: the server then
        // stops properly — every session ended, every recording closed, every port let go.
        for _ in 0..10 {
            if STOP.load(Relaxed) {
                break;
            }
            std::thread::sleep(Duration::from_millis(100));
        }
        if STOP.load(Relaxed) {
            tracing::info!("stopping (signal)");
            break;
        }
        last_ticks = status(srv, last_ticks);
        if duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
            break;
        }
    }
}

/// One status event (and the ROS 2 bridge's); the servo ticks so far.
fn status(srv: &Server, last_ticks: u64) -> u64 {
    let st = srv.servo_stats();
    let ticks = st.ticks_per_thread();
    let c = srv.counters();
    let rtt = srv.rtt();
    let us = |ns: u64| (ns as f64 / 100.0).round() / 10.0;
    tracing::info!(
        sessions = srv.active_sessions(),
        per_servo_thread = ?srv.servo_thread_sessions(),
        sessions_failed = st.sessions_failed,
        ticks_per_s = ticks.saturating_sub(last_ticks),
        overruns = st.overruns,
        work_mean_ns = (st.compute_ns_sum as f64 / st.ticks.max(1) as f64).round() as u64,
        work_max_ns = st.compute_ns_max,
        late_p99_ns = st.wake_late.quantile(0.99),
        late_max_ns = st.wake_late_ns_max,
        rx = c.received.load(Relaxed),
        accepted = c.accepted.load(Relaxed),
        late = c.late.load(Relaxed),
        lost = c.skipped.load(Relaxed),
        tx = c.sent.load(Relaxed),
        tx_by_servo = st.sent_here,
        rx_wakeup_p50_us = us(c.rx_wake.snapshot().quantile(0.5)),
        rx_wakeup_p99_us = us(c.rx_wake.snapshot().quantile(0.99)),
        outbox_drops = srv.outbox_dropped(),
        net_rtt_p50_us = us(rtt.quantile(0.5)),
        net_rtt_p99_us = us(rtt.quantile(0.99)),
        "servo status; net RTT (server-measured, since start)"
    );
    for s in srv.snapshot().sessions {
        let Some(e) = s.clock else { continue };
        tracing::info!(
            session = %format!("{:016x}", s.id), offset_ms = e.offset_ns / 1e6, offset_bound_ms = e.offset_bound_ns / 1e6,
            drift_ppm = e.drift_ppm, up_ms = e.up_ns / 1e6, down_ms = e.down_ns / 1e6,
            up_jitter_ms = e.up_jitter_ns / 1e6, down_jitter_ms = e.down_jitter_ns / 1e6,
            "session {:016x} clock (client - server): {e}", s.id
        );
    }
    #[cfg(feature = "ros2")]
    ros2_status(srv);
    ticks
}

#[cfg(feature = "ros2")]
fn ros2_status(srv: &Server) {
    let Some(r) = srv.ros2_stats() else { return };
    tracing::info!(
        published = r.published.load(Relaxed),
        dropped = r.dropped.load(Relaxed),
        failed = r.failed.load(Relaxed),
        requests = r.requests.load(Relaxed),
        requests_failed = r.requests_failed.load(Relaxed),
        "ROS 2 bridge status"
    );
    for g in srv.ros2_gateways() {
        let s = &g.stats;
        let kind = if g.kind == teleop_server::ros2::gateway::Kind::Arm { "arm" } else { "device" };
        tracing::info!(
            kind,
            namespace = %g.namespace,
            measured = s.measured.load(Relaxed),
            refused = s.refused.load(Relaxed),
            commanded = s.commanded.load(Relaxed),
            failed = s.failed.load(Relaxed),
            "ROS 2 gateway status"
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_names_resolve_and_bad_addresses_say_why() {
        assert_eq!(resolve("--control", "127.0.0.1:7700").unwrap(), "127.0.0.1:7700".parse().unwrap());
        assert_eq!(resolve("--control", "[::1]:7700").unwrap(), "[::1]:7700".parse().unwrap());
        let local = resolve("--control", "localhost:7700").unwrap();
        assert!(local.ip().is_loopback() && local.port() == 7700, "{local}");
        for bad in ["localhost", "localhost:", ":7700", "localhost:99999", "7700"] {
            let e = resolve("--stream", bad).unwrap_err();
            assert_eq!(e.exit, Exit::Usage, "{bad}");
            assert!(e.error.to_string().contains("HOST:PORT"), "{bad}: {}", e.error);
        }
        let e = resolve("--metrics", "no-such-host.invalid:9700").unwrap_err();
        assert_eq!(e.exit, Exit::Network);
        assert!(format!("{:#}", e.error).starts_with("--metrics no-such-host.invalid:9700: cannot resolve"));
    }
}
