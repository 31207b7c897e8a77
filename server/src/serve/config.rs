//! How a server is set up: plain data, whatever features the server was built with, checked
//! by [`ServerConfig::validate`] before anything is bound or started, with errors that name
//! the setting (and the `serve` flag that sets it).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use teleop_core::credential::{Credential, Role, Stored, MIN_SECRET};
use teleop_core::remote::WatchdogConfig;
use teleop_core::sim::scenario::MAX_RATE_HZ;
// The local path's own crate, whose configuration part is built with or without the path.
pub use teleop_shm::{ShmConfig, MAX_ROOT_AND_PREFIX};

/// How the server is set up.
#[derive(Clone, Debug)]
pub struct ServerConfig {
    /// Control (TCP) address; port 0 picks one.
    pub control: SocketAddr,
    /// Streaming (UDP) address; port 0 picks one.
    pub stream: SocketAddr,
    pub rate_hz: f64,
    pub max_sessions: usize,
    /// Servo threads the sessions are spread over (`--servo-threads`; default: the CPUs this
    /// process may run on), each session on one of them.
    pub servo_threads: usize,
    pub watchdog: WatchdogConfig,
    /// Credentials clients may join with, as secrets (`--credential`, `TELEOP_CREDENTIALS`):
    /// id → secret. The server keeps only their verifiers, derived at start.
    pub credentials: Vec<(String, Vec<u8>)>,
    /// The roles of those of `credentials` that are not operators (`ROLE@ID:SECRET`).
    pub roles: Vec<(String, Role)>,
    /// Credentials as verifiers, each with its role (`--credentials FILE`): the server never
    /// sees their secrets.
    pub verifiers: Vec<Stored>,
    /// Control connections at most (in all, per address) and the time one has to join.
    pub limits: teleop_core::control::ConnLimits,
    /// Admit a session only while its estimated work per tick fits a servo thread's budget
    /// (60 % of the period each; half of all threads per credential), measured on this
    /// machine at start.
    pub compute_budget: bool,
    /// The cost model the budget uses; None: measured on this machine at start (what a
    /// server does; tests give one to admit sessions dearer than they are).
    pub cost_model: Option<teleop_core::control::budget::CostModel>,
    /// Try SCHED_FIFO, affinity (servo thread i on the i-th CPU allowed) and mlockall on the
    /// servo threads.
    pub realtime: bool,
    /// How long a session whose control connection was lost (without `leave`) stays, in the
    /// safe state, for a `join` with `resume` to re-attach it.
    pub grace: Duration,
    /// Record every tick of every session to `<dir>/session-<id>.mcap` (off the servo thread).
    pub record_dir: Option<PathBuf>,
    /// Called on each servo thread just before its first tick, after its set-up (tests use it
    /// to watch those threads' allocations).
    pub servo_thread_hook: Option<fn()>,
    /// Who sends the masters' samples (`SendPolicy::default()`: the servo thread while it has
    /// time; tests that must exercise the servo thread's sends whatever the machine's load use
    /// `SendPolicy::always()`).
    pub send_policy: super::servo_net::SendPolicy,
    /// Spin this long before each servo deadline instead of sleeping through it (0: sleep):
    /// for a core given to the servo loop, it absorbs the wake-up latency.
    pub spin_ns: u64,
    /// Serve the metrics in the Prometheus text format at `GET /metrics` on this TCP address.
    pub metrics: Option<SocketAddr>,
    /// Serve every teleoperation session live to Foxglove (its WebSocket protocol) on this TCP
    /// address: loopback only, the protocol has no authentication ([`super::foxglove`]).
    pub foxglove: Option<SocketAddr>,
    /// Serve the live web page (sessions, arms, charts, trainer controls) on this TCP address,
    /// behind the control channel's credentials ([`super::web`]); over TLS with the control
    /// channel's identity when it has one, and in plaintext only on loopback unless
    /// `insecure_plaintext` says otherwise (a page's login carries its secret).
    pub http: Option<SocketAddr>,
    /// When set, a scrape must send `Authorization: Bearer <token>` (session ids, addresses
    /// and counters are for the operator of the server, not whoever reaches the port).
    pub metrics_token: Option<String>,
    /// The control channel's TLS 1.3 identity; None: plaintext, which only a loopback control
    /// address gets unless `insecure_plaintext` says otherwise.
    pub tls: Option<TlsIdentity>,
    /// Serve the control channel in plaintext on a non-loopback address (`--insecure-plaintext`):
    /// anyone on the path reads scenarios and events and can hijack a joined connection.
    pub insecure_plaintext: bool,
    /// The local zero-copy path (arm drivers, local devices, local observers); None: off.
    pub local: Option<LocalConfig>,
    /// Publish every teleoperation session's state on ROS 2; None: off.
    pub ros2: Option<Ros2Config>,
}

/// The server's certificate chain and private key, PEM (`--tls-cert`, `--tls-key`).
#[derive(Clone)]
pub struct TlsIdentity {
    pub cert_pem: Vec<u8>,
    pub key_pem: Vec<u8>,
}

/// Never shows the key.
impl std::fmt::Debug for TlsIdentity {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "TlsIdentity({} bytes of certificates, key: …)", self.cert_pem.len())
    }
}

/// The local side of a server.
#[derive(Clone, Debug)]
pub struct LocalConfig {
    pub shm: ShmConfig,
    /// Arm drivers a remote master's scenario may name as its slave (`slave.driver`): hardware
    /// is offered to the network only by name. Sessions the server starts itself (`--local`)
    /// may name any.
    pub drivers: Vec<String>,
}

/// How requests and replies of the ROS 2 services travel (ros2-client's mappings).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, clap::ValueEnum)]
pub enum ServiceMapping {
    /// The RTPS related-sample identity carries the request id (rmw_fastrtps_cpp, ROS 2's
    /// default RMW).
    #[default]
    Enhanced,
    /// The request id is a header in the payload (rmw_cyclonedds_cpp).
    Cyclone,
    /// The DDS-RPC basic mapping (rmw_connextdds with `RMW_CONNEXT_REQUEST_REPLY_MAPPING=basic`).
    Basic,
}

/// The ROS 2 bridge's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Ros2Config {
    /// The DDS domain (ROS_DOMAIN_ID), 0..=232.
    pub domain_id: u16,
    /// Samples per second per topic (the servo rate is decimated to it).
    pub rate_hz: f64,
    /// The namespace every session's topics go under.
    pub namespace: String,
    /// Namespaces of the ROS 2 arms a remote master's scenario may name as its slave
    /// (`slave.ros2`): as with arm drivers, hardware is offered to the network only by name.
    pub arms: Vec<String>,
    /// Session services (set_assist, reconfigure) and how they map onto DDS (the RMW of the
    /// clients that call them); None: none (DDS has no access control of its own).
    pub services: Option<ServiceMapping>,
}

impl Default for Ros2Config {
    fn default() -> Self {
        Self { domain_id: 0, rate_hz: 100.0, namespace: "/teleop".into(), arms: Vec::new(), services: None }
    }
}

/// Why a server configuration is refused: the setting, what it must be, and what it was.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("rate_hz (--rate) must be in [10, {MAX_RATE_HZ}] Hz, got {0}")]
    Rate(f64),
    #[error("max_sessions (--max-sessions) must be in 1..=4096, got {0}")]
    MaxSessions(usize),
    #[error("servo_threads (--servo-threads) must be in 1..={MAX_SERVO_THREADS}, got {0}")]
    ServoThreads(usize),
    #[error("the watchdog (--watchdog-ms) must time out after at least one tick")]
    Watchdog,
    #[error("grace (--grace-s) must be at most 3600 s, got {0:?}")]
    Grace(Duration),
    #[error("spin (--spin-us) must fit in one period of {period_us:.0} µs, got {spin_us:.0} µs")]
    Spin { spin_us: f64, period_us: f64 },
    #[error("credential {id:?} (--credential): {why}")]
    Credential { id: String, why: String },
    #[error("arm driver {name:?} (--driver): {why}")]
    Driver { name: String, why: String },
    #[error("{0}")]
    Local(String),
    #[error("{0}")]
    Ros2(String),
    #[error(
        "the control address {0} is not loopback, and its channel would be plaintext: give the server a certificate \
         (--tls-cert FILE --tls-key FILE; `teleop-server tls-cert` makes one), or say --insecure-plaintext to serve \
         it readable and hijackable by anyone on the path"
    )]
    Plaintext(SocketAddr),
    #[error("the TLS identity (--tls-cert, --tls-key): {0}")]
    Tls(String),
    #[error(
        "the Foxglove view (--foxglove) at {0} is not loopback: its protocol has no authentication, so every \
         session would be shown to anyone who reaches the port; serve it on 127.0.0.1 and tunnel to it \
         (ssh -L 8765:127.0.0.1:8765 HOST)"
    )]
    FoxglovePublic(SocketAddr),
    #[error(
        "the web view (--http) at {0} is not loopback, and it would be plaintext: its login carries the \
         credential's secret. Give the server a certificate (--tls-cert FILE --tls-key FILE) to serve it over \
         HTTPS, serve it on 127.0.0.1 and tunnel to it (ssh -L 8080:127.0.0.1:8080 HOST), or say \
         --insecure-plaintext"
    )]
    HttpPlaintext(SocketAddr),
    #[error("{what} needs a teleop-server built with the `{feature}` feature (cargo build --features {feature})")]
    Feature { what: &'static str, feature: &'static str },
}

/// Servo threads at most: more than the cores would only take turns on them.
pub const MAX_SERVO_THREADS: usize = 64;

/// One servo thread per CPU this process may run on (at least one, at most
/// [`MAX_SERVO_THREADS`]).
pub fn default_servo_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()).clamp(1, MAX_SERVO_THREADS)
}

impl ServerConfig {
    /// A server on loopback with ports picked by the system, `rate_hz`, 64 sessions on one servo
    /// thread per CPU, the default 30 ms watchdog, a 10 s grace, no recording, no metrics, no local path: what tests and
    /// benches start from (`ServerConfig { record_dir: …, ..ServerConfig::loopback(…) }`).
    pub fn loopback(rate_hz: f64, credentials: Vec<(String, Vec<u8>)>) -> Self {
        let any: SocketAddr = "127.0.0.1:0".parse().expect("a loopback address");
        Self {
            control: any,
            stream: any,
            rate_hz,
            max_sessions: 64,
            servo_threads: default_servo_threads(),
            watchdog: WatchdogConfig::default_for(rate_hz),
            credentials,
            roles: Vec::new(),
            verifiers: Vec::new(),
            limits: Default::default(),
            compute_budget: true,
            cost_model: None,
            realtime: false,
            grace: Duration::from_secs(10),
            record_dir: None,
            servo_thread_hook: None,
            send_policy: Default::default(),
            spin_ns: 0,
            metrics: None,
            foxglove: None,
            http: None,
            metrics_token: None,
            tls: None,
            insecure_plaintext: false,
            local: None,
            ros2: None,
        }
    }

    /// The credentials as `ID:SECRET` (or `ROLE@ID:SECRET`) gives them.
    pub fn with_credentials(mut self, credentials: &[Credential]) -> Self {
        self.credentials = credentials.iter().map(|c| (c.id.clone(), c.secret.clone())).collect();
        self.roles = credentials.iter().filter(|c| c.role != Role::Operator).map(|c| (c.id.clone(), c.role)).collect();
        self
    }

    /// The role of credential `id` of [`credentials`](Self::credentials): operator unless
    /// [`roles`](Self::roles) says otherwise.
    pub fn role_of(&self, id: &str) -> Role {
        self.roles.iter().find(|(i, _)| i == id).map_or(Role::Operator, |&(_, r)| r)
    }

    /// Checks every setting; [`Server::start`](super::Server::start) refuses what this
    /// refuses, before it binds anything. (A server without credentials is valid: it serves
    /// only the sessions it starts itself.)
    pub fn validate(&self) -> Result<(), ConfigError> {
        if !(self.rate_hz.is_finite() && (10.0..=MAX_RATE_HZ).contains(&self.rate_hz)) {
            return Err(ConfigError::Rate(self.rate_hz));
        }
        if !(1..=4096).contains(&self.max_sessions) {
            return Err(ConfigError::MaxSessions(self.max_sessions));
        }
        if !(1..=MAX_SERVO_THREADS).contains(&self.servo_threads) {
            return Err(ConfigError::ServoThreads(self.servo_threads));
        }
        if self.watchdog.timeout == 0 {
            return Err(ConfigError::Watchdog);
        }
        if self.grace > Duration::from_secs(3600) {
            return Err(ConfigError::Grace(self.grace));
        }
        let period_ns = 1e9 / self.rate_hz;
        if self.spin_ns as f64 > period_ns {
            return Err(ConfigError::Spin { spin_us: self.spin_ns as f64 / 1e3, period_us: period_ns / 1e3 });
        }
        for (i, (id, secret)) in self.credentials.iter().enumerate() {
            let why = if id.is_empty() {
                Some("the id is empty".to_string())
            } else if secret.len() < MIN_SECRET {
                Some(format!("the secret must have at least {MIN_SECRET} bytes"))
            } else if self.credentials[..i].iter().any(|(other, _)| other == id)
                || self.verifiers.iter().any(|v| v.id == *id)
            {
                Some("given twice".to_string())
            } else {
                None
            };
            if let Some(why) = why {
                return Err(ConfigError::Credential { id: id.clone(), why });
            }
        }
        if let Some((id, _)) = self.roles.iter().find(|(id, _)| !self.credentials.iter().any(|(c, _)| c == id)) {
            return Err(ConfigError::Credential { id: id.clone(), why: "has a role but no secret".into() });
        }
        match &self.tls {
            None if !self.control.ip().is_loopback() && !self.insecure_plaintext => {
                return Err(ConfigError::Plaintext(self.control));
            }
            Some(id) => {
                super::tls::server_config(id).map_err(ConfigError::Tls)?;
            }
            None => {}
        }
        if let Some(h) = self.http.filter(|h| !h.ip().is_loopback() && self.tls.is_none() && !self.insecure_plaintext) {
            return Err(ConfigError::HttpPlaintext(h));
        }
        if let Some(f) = self.foxglove.filter(|f| !f.ip().is_loopback()) {
            return Err(ConfigError::FoxglovePublic(f));
        }
        if let Some(l) = &self.local {
            if !cfg!(feature = "shm") {
                return Err(ConfigError::Feature { what: "the local path (--shm, --driver, --local)", feature: "shm" });
            }
            let len = l.shm.root.to_string_lossy().trim_end_matches('/').len() + 1 + l.shm.prefix.len();
            if len > MAX_ROOT_AND_PREFIX {
                return Err(ConfigError::Local(format!(
                    "the iceoryx2 root path {:?} and prefix {:?} (--shm-root, --shm-prefix) are {len} bytes together, \
                     more than the {MAX_ROOT_AND_PREFIX} that leave room for iceoryx2's socket names: choose a shorter root",
                    l.shm.root, l.shm.prefix
                )));
            }
            for name in &l.drivers {
                let why = teleop_core::names::check_name(name).err().or_else(|| {
                    teleop_core::names::is_gateway(name).then(|| {
                        "names starting with \"ros2-\" are the ROS 2 bridge's; offer a ROS 2 arm with --ros2-arm NS"
                            .to_string()
                    })
                });
                if let Some(why) = why {
                    return Err(ConfigError::Driver { name: name.clone(), why });
                }
            }
        }
        if let Some(r) = &self.ros2 {
            if !cfg!(feature = "ros2") {
                return Err(ConfigError::Feature { what: "the ROS 2 bridge (--ros2-domain)", feature: "ros2" });
            }
            r.validate().map_err(ConfigError::Ros2)?;
            if !r.arms.is_empty() && self.local.is_none() {
                return Err(ConfigError::Ros2(
                    "ROS 2 arms (--ros2-arm) reach the servo loop through the local path: turn it on (--shm)".into(),
                ));
            }
        }
        Ok(())
    }

    /// What the control plane offers remote masters, from this configuration.
    pub fn offers(&self) -> teleop_core::control::Offers {
        teleop_core::control::Offers {
            local_path: self.local.is_some(),
            drivers: self.local.as_ref().map(|l| l.drivers.clone()).unwrap_or_default(),
            ros2: self.ros2.is_some(),
            ros2_arms: self.ros2.as_ref().map(|r| r.arms.clone()).unwrap_or_default(),
        }
    }
}

impl Ros2Config {
    /// The namespace of session `id`'s topics.
    pub fn session_namespace(&self, id: u64) -> String {
        format!("{}/session_{id:016x}", self.namespace.trim_end_matches('/'))
    }

    pub fn validate(&self) -> Result<(), String> {
        if self.domain_id > 232 {
            return Err(format!("ROS 2 domain id {} (--ros2-domain) is not in 0..=232", self.domain_id));
        }
        if !(self.rate_hz.is_finite() && (0.1..=10_000.0).contains(&self.rate_hz)) {
            return Err(format!("ROS 2 rate {} Hz (--ros2-rate) is not in [0.1, 10000]", self.rate_hz));
        }
        teleop_core::names::check_ros2_topic_namespace(&self.namespace)
            .map_err(|e| format!("ROS 2 namespace (--ros2-namespace): {e}"))?;
        for arm in &self.arms {
            teleop_core::names::check_ros2_namespace(arm).map_err(|e| format!("ROS 2 arm (--ros2-arm): {e}"))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_setting_out_of_range_is_refused_by_name() {
        let creds = vec![("demo".to_string(), b"demo-secret".to_vec())];
        let ok = ServerConfig::loopback(1000.0, creds.clone());
        assert_eq!(ok.validate(), Ok(()));
        let bad = |f: &dyn Fn(&mut ServerConfig)| {
            let mut c = ok.clone();
            f(&mut c);
            c.validate().unwrap_err().to_string()
        };
        assert!(bad(&|c| c.rate_hz = 5.0).contains("--rate"));
        assert!(bad(&|c| c.max_sessions = 0).contains("--max-sessions"));
        assert!(bad(&|c| c.servo_threads = 0).contains("--servo-threads"));
        assert!(bad(&|c| c.servo_threads = MAX_SERVO_THREADS + 1).contains("--servo-threads"));
        assert!(bad(&|c| c.watchdog.timeout = 0).contains("--watchdog-ms"));
        assert!(bad(&|c| c.grace = Duration::from_secs(4000)).contains("--grace-s"));
        assert!(bad(&|c| c.spin_ns = 2_000_000).contains("--spin-us"));
        assert!(bad(&|c| c.control = "0.0.0.0:0".parse().unwrap()).contains("--insecure-plaintext"));
        assert!(bad(&|c| c.foxglove = Some("0.0.0.0:8765".parse().unwrap())).contains("no authentication"));
        assert!(bad(&|c| c.http = Some("0.0.0.0:8080".parse().unwrap())).contains("carries the credential's secret"));
        let tls = |cert: &[u8], key: &[u8]| Some(TlsIdentity { cert_pem: cert.to_vec(), key_pem: key.to_vec() });
        assert!(bad(&|c| c.tls = tls(b"", b"")).contains("--tls-cert"));
        let (cert, key) = super::super::tls::self_signed(&["localhost".into()]).unwrap();
        assert!(bad(&|c| c.tls = tls(cert.as_bytes(), b"")).contains("no private key"));
        let mut open = ok.clone();
        open.control = "0.0.0.0:0".parse().unwrap();
        open.insecure_plaintext = true;
        assert_eq!(open.validate(), Ok(()));
        open.insecure_plaintext = false;
        open.tls = tls(cert.as_bytes(), key.as_bytes());
        assert_eq!(open.validate(), Ok(()));
        assert!(bad(&|c| c.credentials.push(creds[0].clone())).contains("given twice"));
        assert!(bad(&|c| c.credentials[0].1 = b"short".to_vec()).contains("at least 8"));
        assert!(bad(&|c| c.roles.push(("nobody".into(), Role::Trainer))).contains("has a role but no secret"));
        let local = |drivers: Vec<String>| Some(LocalConfig { shm: ShmConfig::default(), drivers });
        assert!(bad(&|c| c.local = local(vec!["ros2-wam".into()])).contains("--ros2-arm"));
        assert!(bad(&|c| c.local = local(vec!["a b".into()])).contains("--driver"));
        let ros2 = |f: &dyn Fn(&mut Ros2Config)| {
            let mut r = Ros2Config::default();
            f(&mut r);
            Some(r)
        };
        assert!(bad(&|c| c.ros2 = ros2(&|r| r.domain_id = 300)).contains("--ros2-domain"));
        assert!(bad(&|c| c.ros2 = ros2(&|r| r.namespace = "teleop".into())).contains("--ros2-namespace"));
        assert!(bad(&|c| c.ros2 = ros2(&|r| r.arms = vec!["/wam".into()])).contains("--shm"));
    }
}
