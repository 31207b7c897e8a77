//! The gateways' IO: DDS subscriptions in, local-path blackboards written; local-path commands
//! read, DDS publications out (see [`crate::gateway`] for what goes where and why).
//!
//! [`Gateways`] is driven by a thread its owner runs (the server's ROS 2 bridge sweeps it on
//! every wake-up, beside its own topics); [`GatewayThread`] is one gateway on a DDS participant
//! and a thread of its own (the client's ROS 2 device).

use crate::gateway::{self, Kind, Latest};
use crate::msgs::{JointState, PoseStamped, RosMessage, TwistStamped, WrenchStamped};
use ros2_client::{
    Context, ContextOptions, MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, Subscription,
};
use std::sync::atomic::Ordering::Relaxed;
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_shm::{DeviceEnd, DriverEnd, EndError, ShmConfig};

/// Why something on ROS 2 could not be done: what, and what ros2-client, RustDDS or the system
/// said.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {why}")]
pub struct Ros2Error {
    pub what: String,
    pub why: String,
}

impl Ros2Error {
    /// `what` failed for the reason `e` (ros2-client's errors say why only in their `Debug`).
    pub fn new(what: impl Into<String>, e: impl std::fmt::Debug) -> Self {
        Self { what: what.into(), why: format!("{e:?}") }
    }
}

impl From<std::io::Error> for Ros2Error {
    fn from(e: std::io::Error) -> Self {
        Self { what: "the ROS 2 thread's event loop".into(), why: e.to_string() }
    }
}

/// The ROS 2 side's results.
pub type Result<T, E = Ros2Error> = std::result::Result<T, E>;

/// A ROS 2 arm or device a session uses, and what its gateway did.
#[derive(Clone, Debug)]
pub struct GatewayInfo {
    pub kind: Kind,
    pub namespace: String,
    pub stats: Arc<gateway::GatewayStats>,
}

impl GatewayInfo {
    /// A gateway for the arm or device under `namespace`, nothing done yet.
    pub fn new(kind: Kind, namespace: &str) -> Self {
        Self { kind, namespace: namespace.to_string(), stats: Default::default() }
    }
}

/// The local end a gateway writes to.
pub enum LocalEnd {
    Arm(DriverEnd),
    Device(DeviceEnd),
}

impl LocalEnd {
    pub fn create(cfg: &ShmConfig, kind: Kind, namespace: &str) -> Result<Self, EndError> {
        let name = gateway::local_name(namespace);
        Ok(match kind {
            Kind::Arm => LocalEnd::Arm(DriverEnd::create(cfg, &name)?),
            Kind::Device => LocalEnd::Device(DeviceEnd::create(cfg, &name)?),
        })
    }
}

/// Nanoseconds on CLOCK_MONOTONIC: the clock the local path's stamps share.
pub use teleop_shm::monotonic_ns as now_ns;

/// Reliable (so that ROS 2's default, reliable subscriptions match), the newest sample kept,
/// and a publication that finds the send window full fails (and is counted) at once rather
/// than stall the publishing thread for a slow subscriber.
pub const PUBLISHER_QOS: ros2_client::QosProfile =
    ros2_client::QosProfile::publisher_default().reliability_reliable(ros2_client::qos::WhenFull::Fail);

/// A publisher of `M` on `<ns>/<name>` with [`PUBLISHER_QOS`].
pub fn publisher<M: RosMessage + serde::Serialize>(node: &mut Node, ns: &str, name: &str) -> Result<Publisher<M>> {
    let name = Name::new(ns, name).map_err(|e| Ros2Error::new(format!("topic {ns}/{name}"), e))?;
    let topic = node
        .create_topic(&name, MessageTypeName::new(M::PACKAGE, M::NAME), &PUBLISHER_QOS)
        .map_err(|e| Ros2Error::new(format!("topic {name:?}"), e))?;
    node.create_publisher::<M>(&topic, None).map_err(|e| Ros2Error::new(format!("publisher on {name:?}"), e))
}

/// Most messages taken from one subscription per wake-up (the rest wait for the next).
const TAKE_MAX: usize = 1024;
/// How often a gateway whose local name is still held retries creating its end.
const RETRY: Duration = Duration::from_millis(100);

fn subscription<M: RosMessage + serde::de::DeserializeOwned + 'static>(
    node: &mut Node,
    ns: &str,
    name: &str,
) -> Result<Subscription<M>> {
    let name = Name::new(ns, name).map_err(|e| Ros2Error::new(format!("topic {ns}/{name}"), e))?;
    // Best effort matches a reliable publisher and a best-effort one; the newest sample is what
    // counts, a few are kept so that a burst is not cut to one before it is looked at.
    let qos = ros2_client::QosProfile::subscription_default()
        .reliability_best_effort()
        .history(ros2_client::qos::History::KeepLast { depth: 8 });
    let topic = node
        .create_topic(&name, MessageTypeName::new(M::PACKAGE, M::NAME), &qos)
        .map_err(|e| Ros2Error::new(format!("topic {name:?}"), e))?;
    node.create_subscription::<M>(&topic, Some(qos)).map_err(|e| Ros2Error::new(format!("subscription to {name:?}"), e))
}

/// Takes what arrived on `sub`, counting what failed to deserialise; the newest value.
fn drain<M: serde::de::DeserializeOwned + 'static>(sub: &Subscription<M>, info: &GatewayInfo, mut each: impl FnMut(M)) {
    for _ in 0..TAKE_MAX {
        match sub.take() {
            Ok(Some((m, _))) => each(m),
            Ok(None) => return,
            Err(_) => {
                info.stats.refused.fetch_add(1, Relaxed);
            }
        }
    }
}

/// What arrived on `sub`, each message checked (a refused one counted): the newest accepted.
fn newest_valid<M: serde::de::DeserializeOwned + 'static, T>(
    sub: &Subscription<M>,
    info: &GatewayInfo,
    check: impl Fn(M) -> Result<T, gateway::Refusal>,
) -> Option<T> {
    let mut newest = None;
    drain(sub, info, |m| match check(m) {
        Ok(v) => newest = Some(v),
        Err(_) => {
            info.stats.refused.fetch_add(1, Relaxed);
        }
    });
    newest
}

// One per gateway, held for the session: the size difference does not matter.
#[allow(clippy::large_enum_variant)]
enum Topics {
    Arm {
        js: Subscription<JointState>,
        cf: Subscription<WrenchStamped>,
        servo_jf: Publisher<JointState>,
    },
    Device {
        cp: Subscription<PoseStamped>,
        cv: Subscription<TwistStamped>,
        cf: Subscription<WrenchStamped>,
        servo_cf: Publisher<WrenchStamped>,
    },
}

struct Gateway {
    session: u64,
    info: GatewayInfo,
    shm: ShmConfig,
    topics: Topics,
    /// None until created (its name may still be held by a predecessor not yet reaped).
    end: Option<LocalEnd>,
    tried: Instant,
    latest: Latest,
}

/// Every gateway of a ROS 2 node, by the session (or any key of its owner's) each serves.
#[derive(Default)]
pub struct Gateways {
    all: Vec<Gateway>,
}

impl Gateways {
    /// Subscribes to and publishes on the topics of `info`'s arm or device on `node`, and creates
    /// its local end under `shm` (now, or as soon as its name is free: [`Self::retry_ends`]).
    pub fn add(&mut self, node: &mut Node, session: u64, info: GatewayInfo, shm: ShmConfig) -> Result<()> {
        let ns = info.namespace.as_str();
        let topics = match info.kind {
            Kind::Arm => Topics::Arm {
                js: subscription(node, ns, "measured_js")?,
                cf: subscription(node, ns, "measured_cf")?,
                servo_jf: publisher(node, ns, "servo_jf")?,
            },
            Kind::Device => Topics::Device {
                cp: subscription(node, ns, "measured_cp")?,
                cv: subscription(node, ns, "measured_cv")?,
                cf: subscription(node, ns, "measured_cf")?,
                servo_cf: publisher(node, ns, "servo_cf")?,
            },
        };
        let mut g =
            Gateway { session, info, shm, topics, end: None, tried: Instant::now() - RETRY, latest: Latest::default() };
        g.try_end();
        self.all.push(g);
        Ok(())
    }

    /// Drops the gateways of `session`: their local ends and topics go.
    pub fn remove_session(&mut self, session: u64) {
        self.all.retain(|g| g.session != session);
    }

    /// Writes every gateway's newest measurement.
    pub fn measure_all(&mut self) {
        for g in &mut self.all {
            g.measure();
        }
    }

    /// Publishes every command written since the last call.
    pub fn forward_commands(&mut self) {
        for g in &mut self.all {
            g.command();
        }
    }

    /// Tries again, at most every 100 ms, to create the local ends whose names were held.
    pub fn retry_ends(&mut self) {
        for g in &mut self.all {
            if g.end.is_none() && g.tried.elapsed() >= RETRY {
                g.try_end();
            }
        }
    }
}

impl Gateway {
    fn try_end(&mut self) {
        self.tried = Instant::now();
        match LocalEnd::create(&self.shm, self.info.kind, &self.info.namespace) {
            Ok(end) => self.end = Some(end),
            Err(EndError::Busy) => {}
            Err(e) => tracing::warn!(target: "teleop::ros2", namespace = %self.info.namespace, "{e}"),
        }
    }

    /// Takes the new ROS 2 messages and writes the newest measurement.
    fn measure(&mut self) {
        let (info, latest) = (&self.info, &mut self.latest);
        let stamped = |v| Some((v, now_ns()));
        match &self.topics {
            Topics::Arm { js, cf, .. } => {
                if let Some(f) = newest_valid(cf, info, |w| gateway::planar_force(&w)) {
                    latest.force = stamped(f);
                }
                let Some(m) = newest_valid(js, info, |m| gateway::arm_state(&m, None, 0, 0).map(|_| m)) else { return };
                let now = now_ns();
                latest.name_joints(&m.name);
                latest.seq += 1;
                if let (Ok(state), Some(LocalEnd::Arm(end))) =
                    (gateway::arm_state(&m, latest.force_at(now), latest.seq, now), &self.end)
                {
                    end.state.write(state);
                    info.stats.measured.fetch_add(1, Relaxed);
                }
            }
            Topics::Device { cp, cv, cf, .. } => {
                if let Some(v) = newest_valid(cv, info, |t| gateway::planar_velocity(&t)) {
                    latest.velocity = stamped(v);
                }
                if let Some(f) = newest_valid(cf, info, |w| gateway::planar_force(&w)) {
                    latest.force = stamped(f);
                }
                let check = |m: PoseStamped| gateway::device_state(&m, [0.0; 2], None, 0, 0).map(|_| m);
                let Some(m) = newest_valid(cp, info, check) else { return };
                let now = now_ns();
                latest.seq += 1;
                if let (Ok(state), Some(LocalEnd::Device(end))) = (
                    gateway::device_state(&m, latest.velocity_at(now), latest.force_at(now), latest.seq, now),
                    &self.end,
                ) {
                    end.state.write(state);
                    info.stats.measured.fetch_add(1, Relaxed);
                }
            }
        }
    }

    /// Publishes the servo loop's newest command, if it is new.
    fn command(&mut self) {
        let ok = match (&mut self.end, &self.topics) {
            (Some(LocalEnd::Arm(end)), Topics::Arm { servo_jf, .. }) => match end.command.read() {
                Some(cmd) => {
                    servo_jf.publish(gateway::servo_jf(&cmd, &self.latest.names, gateway::header_now())).is_ok()
                }
                None => return,
            },
            (Some(LocalEnd::Device(end)), Topics::Device { servo_cf, .. }) => match end.force.read() {
                Some(cmd) => servo_cf.publish(gateway::servo_cf(&cmd, gateway::header_now())).is_ok(),
                None => return,
            },
            _ => return,
        };
        let counter = if ok { &self.info.stats.commanded } else { &self.info.stats.failed };
        counter.fetch_add(1, Relaxed);
    }
}

/// The longest a [`GatewayThread`] sleeps without looking at its topics and its end (its owner
/// wakes it sooner, [`GatewayThread::kick`], when it has written a command).
pub const SWEEP: Duration = Duration::from_millis(1);

/// One gateway on a DDS participant and a thread of its own: the arm or device under a
/// namespace, its local end created under a configuration the caller chose. Its thread takes the
/// ROS 2 measurements and publishes the commands whenever it is kicked (after every command
/// written) and at least every [`SWEEP`]. Dropping it stops the thread: the end's blackboards and
/// the DDS participant go.
pub struct GatewayThread {
    info: GatewayInfo,
    kick: Option<std::sync::mpsc::SyncSender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl GatewayThread {
    /// Joins DDS domain `domain_id`, subscribes to the topics of the `kind` under `namespace`,
    /// creates its local end under `shm` and starts the thread.
    pub fn start(domain_id: u16, kind: Kind, namespace: &str, shm: &ShmConfig) -> Result<Self> {
        gateway::check_namespace(namespace)
            .map_err(|why| Ros2Error { what: format!("the namespace {namespace:?}"), why })?;
        let ctx = Context::with_options(ContextOptions::new().domain_id(domain_id))
            .map_err(|e| Ros2Error::new(format!("cannot join DDS domain {domain_id}"), e))?;
        let node_name = format!("teleop_gateway_{}", std::process::id());
        let node = ctx
            .new_node(NodeName::new("/teleop", &node_name).expect("a valid node name"), NodeOptions::new())
            .map_err(|e| Ros2Error::new("cannot create the ROS 2 node", e))?;
        let info = GatewayInfo::new(kind, namespace);
        let (kick, kicked) = std::sync::mpsc::sync_channel(1);
        let (ready, started) = std::sync::mpsc::channel();
        let (i, shm) = (info.clone(), shm.clone());
        let thread = std::thread::Builder::new()
            .name("teleop-ros2-gw".into())
            .spawn(move || {
                let (_ctx, mut node) = (ctx, node);
                let mut gateways = Gateways::default();
                let added = gateways.add(&mut node, 0, i, shm);
                let ok = added.is_ok();
                let _ = ready.send(added);
                if !ok {
                    return;
                }
                loop {
                    match kicked.recv_timeout(SWEEP) {
                        Ok(()) | Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
                        Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => return,
                    }
                    gateways.forward_commands();
                    gateways.measure_all();
                    gateways.retry_ends();
                }
            })
            .map_err(|e| Ros2Error { what: "cannot start the gateway's thread".into(), why: e.to_string() })?;
        let mut g = Self { info, kick: Some(kick), thread: Some(thread) };
        match started.recv() {
            Ok(Ok(())) => Ok(g),
            Ok(Err(e)) => Err(e),
            Err(_) => {
                g.kick = None;
                Err(Ros2Error { what: "the gateway's thread".into(), why: "it stopped while starting".into() })
            }
        }
    }

    /// The arm or device it stands in for, and what it did.
    pub fn info(&self) -> &GatewayInfo {
        &self.info
    }

    /// A command has been written: publish it now. Never blocks.
    pub fn kick(&self) {
        if let Some(k) = &self.kick {
            let _ = k.try_send(());
        }
    }
}

impl Drop for GatewayThread {
    fn drop(&mut self) {
        self.kick = None;
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
