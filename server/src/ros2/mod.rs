//! The ROS 2 bridge: every teleoperation session's state on ROS 2 topics through `ros2-client`
//! (RustDDS), with CRTK names and standard message types ([`crate::crtk`]), under a namespace per
//! session, at a decimated rate; session control as ROS 2 services ([`control`]); and arms and
//! haptic devices that speak only ROS 2 as a session's slave or master ([`gateway`]).
//!
//! The servo thread never sees it: the server's sender thread offers each session tick to
//! [`Bridge::offer`], which decimates and hands it over a bounded queue (a full queue drops
//! the tick and counts it), and wakes the bridge after every servo tick ([`Bridge::kick`]) to
//! publish the gateways' commands; the bridge's own thread owns the DDS participant.
//!
//! Topics of session `<id>` (16 hex digits) under the namespace `<ns>` (default `/teleop`):
//!
//! | topic | type | what |
//! |---|---|---|
//! | `<ns>/session_<id>/master/measured_cp` | geometry_msgs/PoseStamped | x_m |
//! | `…/master/measured_cv` | geometry_msgs/TwistStamped | ẋ_m |
//! | `…/master/measured_cf` | geometry_msgs/WrenchStamped | F_H |
//! | `…/master/measured_js` | sensor_msgs/JointState | q_m, q̇_m, τ_m |
//! | `…/master/servo_cf` | geometry_msgs/WrenchStamped | the force rendered on the master |
//! | `…/slave/measured_cp`, `measured_cv`, `measured_cf`, `measured_js` | as the master's | x_s, ẋ_s, F_E, q_s, q̇_s, τ_s |
//! | `…/coordination` | teleop_msgs/Coordination | e₁₁, e₁₂, F̂, passivity, state |
//!
//! Positions are the plane's (x, y) with z = 0, in metres; stamps are the session's time.

pub mod control;
pub use crate::crtk;
/// The conversions and checks of the gateways (crate `teleop-ros2-gateway`, shared with the
/// client's ROS 2 device).
pub use teleop_ros2_gateway::gateway;
pub mod msgs;

use crate::shm::ShmConfig;
use msgs::*;
use ros2_client::{Context, ContextOptions, Node, NodeName, NodeOptions, Publisher};
use std::collections::HashMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use teleop_core::remote::RemoteTick;

pub use crate::serve::config::{Ros2Config, ServiceMapping};
use teleop_ros2_gateway::io::publisher;
pub use teleop_ros2_gateway::io::{GatewayInfo, Result, Ros2Error};

/// Ticks waiting for the bridge's thread; beyond, ticks are dropped and counted.
const QUEUE: usize = 4096;

/// The sender thread's handle on the bridge.
pub struct Bridge {
    tx: Option<mio_extras::channel::SyncSender<Item>>,
    /// Control items (gateways, ends, the control function): never dropped, never blocking —
    /// the control thread may send them while holding locks the bridge's thread waits for.
    ctl: Option<mio_extras::channel::Sender<Item>>,
    period: f64,
    /// Per session, the session time of the last tick offered on.
    last: HashMap<u64, f64>,
    pub stats: Arc<BridgeStats>,
    /// The gateways asked for, by session: what `serve` reports.
    gateways: HashMap<u64, Vec<GatewayInfo>>,
    /// A wake-up for the gateways' commands is on its way (not yet handled).
    kicked: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

/// What the bridge did.
#[derive(Debug, Default)]
pub struct BridgeStats {
    pub published: AtomicU64,
    /// Ticks the queue had no room for.
    pub dropped: AtomicU64,
    /// Publications DDS refused.
    pub failed: AtomicU64,
    /// Service requests answered (set_assist, reconfigure), and those that could not be
    /// decoded or answered.
    pub requests: AtomicU64,
    pub requests_failed: AtomicU64,
}

enum Item {
    /// Session id, tick, and when its servo tick started (CLOCK_MONOTONIC, ns).
    Tick(u64, Box<RemoteTick>, u64),
    Ended(u64),
    Gateway {
        session: u64,
        info: GatewayInfo,
        shm: ShmConfig,
    },
    /// Commands may have been written: publish them.
    Kick,
    /// The worker that applies service requests.
    Worker(std::sync::mpsc::Sender<control::Job>),
    /// The worker's answer to a request.
    Answer(control::Answer),
}

impl Bridge {
    /// Creates the DDS participant and starts the bridge's thread.
    pub fn start(cfg: Ros2Config) -> Result<Self> {
        cfg.validate().map_err(|why| Ros2Error { what: "the ROS 2 configuration".into(), why })?;
        let ctx = Context::with_options(ContextOptions::new().domain_id(cfg.domain_id))
            .map_err(|e| Ros2Error::new(format!("cannot join DDS domain {}", cfg.domain_id), e))?;
        let node = ctx
            .new_node(NodeName::new("/teleop", "teleop_server").expect("a valid node name"), NodeOptions::new())
            .map_err(|e| Ros2Error::new("cannot create the ROS 2 node", e))?;
        let (tx, rx) = mio_extras::channel::sync_channel(QUEUE);
        let (ctl, ctl_rx) = mio_extras::channel::channel();
        let stats = Arc::new(BridgeStats::default());
        let kicked = Arc::new(AtomicBool::new(false));
        let (st, k) = (stats.clone(), kicked.clone());
        let period = 1.0 / cfg.rate_hz;
        let thread = std::thread::Builder::new()
            .name("teleop-ros2".into())
            .spawn(move || {
                if let Err(e) = run(ctx, node, cfg, [rx, ctl_rx], &st, &k) {
                    tracing::error!(target: "teleop::ros2", "the bridge stopped: {e}");
                }
            })
            .map_err(|e| Ros2Error { what: "cannot start the ROS 2 thread".into(), why: e.to_string() })?;
        Ok(Self {
            tx: Some(tx),
            ctl: Some(ctl),
            period,
            last: HashMap::new(),
            stats,
            gateways: HashMap::new(),
            kicked,
            thread: Some(thread),
        })
    }

    /// Offers session `id`'s tick: passed on if a period has gone by since the last one.
    pub fn offer(&mut self, id: u64, t: &RemoteTick, servo_ns: u64) {
        let due = self.last.get(&id).is_none_or(|&last| t.t - last >= self.period - 1e-9);
        if !due {
            return;
        }
        self.last.insert(id, t.t);
        self.send(Item::Tick(id, Box::new(*t), servo_ns));
    }

    /// Session `id` ended: its publishers and gateways go.
    pub fn ended(&mut self, id: u64) {
        self.last.remove(&id);
        self.gateways.remove(&id);
        // Not dropped like a tick: a gateway left standing would hold its arm's name.
        self.control(Item::Ended(id));
    }

    /// Stands in, for `session`, for the driver (`Kind::Arm`) or device whose ROS 2 topics are
    /// under `namespace`: its local-path end is created under `shm` by the bridge's thread, and
    /// the server's supervisor attaches it as it would a driver's.
    pub fn gateway(&mut self, session: u64, kind: gateway::Kind, namespace: &str, shm: &ShmConfig) -> GatewayInfo {
        let info = GatewayInfo::new(kind, namespace);
        self.gateways.entry(session).or_default().push(info.clone());
        self.control(Item::Gateway { session, info: info.clone(), shm: shm.clone() });
        info
    }

    /// Lets the sessions' services (`set_assist`, `reconfigure`) change their laws through
    /// `apply` (until then they answer that the server is starting).
    pub fn set_control(&self, apply: control::ControlFn) {
        let Some(ctl) = self.ctl.clone() else { return };
        let done = std::sync::Mutex::new(ctl);
        let jobs = control::worker(apply, move |a| {
            let _ = done.lock().map(|c| c.send(Item::Answer(a)));
        });
        self.control(Item::Worker(jobs));
    }

    /// Every gateway of the running sessions.
    pub fn gateways(&self) -> Vec<GatewayInfo> {
        self.gateways.values().flatten().cloned().collect()
    }

    /// Called by the sender thread after every servo tick's outputs: wakes the bridge to
    /// publish the gateways' new commands (at most one wake-up waiting at a time).
    pub fn kick(&self) {
        if self.gateways.is_empty() || self.kicked.swap(true, Ordering::AcqRel) {
            return;
        }
        if let Some(tx) = &self.tx {
            if tx.try_send(Item::Kick).is_err() {
                self.kicked.store(false, Ordering::Release);
            }
        }
    }

    fn control(&self, item: Item) {
        if let Some(ctl) = &self.ctl {
            let _ = ctl.send(item);
        }
    }

    fn send(&self, item: Item) {
        if let Some(tx) = &self.tx {
            if let Err(mio_extras::channel::TrySendError::Full(_)) = tx.try_send(item) {
                self.stats.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl Drop for Bridge {
    fn drop(&mut self) {
        (self.tx, self.ctl) = (None, None);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One side's CRTK publishers.
struct Side {
    cp: Publisher<PoseStamped>,
    cv: Publisher<TwistStamped>,
    cf: Publisher<WrenchStamped>,
    js: Publisher<JointState>,
}

struct SessionTopics {
    master: Side,
    slave: Side,
    servo_cf: Publisher<WrenchStamped>,
    coordination: Publisher<Coordination>,
}

impl SessionTopics {
    fn create(node: &mut Node, ns: &str) -> Result<Self> {
        let mut side = |s: &str| -> Result<Side> {
            let ns = format!("{ns}/{s}");
            Ok(Side {
                cp: publisher(node, &ns, "measured_cp")?,
                cv: publisher(node, &ns, "measured_cv")?,
                cf: publisher(node, &ns, "measured_cf")?,
                js: publisher(node, &ns, "measured_js")?,
            })
        };
        let (master, slave) = (side("master")?, side("slave")?);
        Ok(Self {
            master,
            slave,
            servo_cf: publisher(node, &format!("{ns}/master"), "servo_cf")?,
            coordination: publisher(node, ns, "coordination")?,
        })
    }
}

fn publish_side(p: &Side, m: crtk::SideMessages) -> u64 {
    let ok = [
        p.cp.publish(m.cp).is_ok(),
        p.cv.publish(m.cv).is_ok(),
        p.cf.publish(m.cf).is_ok(),
        p.js.publish(m.js).is_ok(),
    ];
    ok.iter().filter(|o| !**o).count() as u64
}

const QUEUE_TOKEN: mio::Token = mio::Token(0);

/// The bridge's thread. It sleeps on its two queues only: with ros2-client 0.12 neither a
/// subscription's nor a service's mio-0.6 readiness woke this poll in our tests (the gateways
/// heard nothing until they were also swept), so the gateways are swept on every wake-up —
/// after every servo tick while gateways run, which is also when the servo loop has written
/// their commands and before it next reads their measurements — and the services every SWEEP.
fn run(
    _ctx: Context,
    mut node: Node,
    cfg: Ros2Config,
    queues: [mio_extras::channel::Receiver<Item>; 2],
    stats: &BridgeStats,
    kicked: &AtomicBool,
) -> Result<()> {
    let poll = mio::Poll::new()?;
    for q in &queues {
        poll.register(q, QUEUE_TOKEN, mio::Ready::readable(), mio::PollOpt::edge())?;
    }
    let mut events = mio::Events::with_capacity(4);
    let mut sessions: HashMap<u64, SessionTopics> = HashMap::new();
    let mut gateways = teleop_ros2_gateway::io::Gateways::default();
    // Session services (None: they could not be created, and are not retried).
    let mut services: HashMap<u64, Option<control::SessionServices>> = HashMap::new();
    let mut worker: Option<std::sync::mpsc::Sender<control::Job>> = None;
    let mut jobs = Vec::new();
    // Sessions that have ended while ticks of theirs may still be queued. A session's ticks are
    // all queued before its end is sent (the sender offers none once the session is gone), so
    // once the tick queue has been seen empty, none of theirs is left.
    let mut ended: std::collections::HashSet<u64> = std::collections::HashSet::new();
    let mut last_sweep = std::time::Instant::now();
    // Takes the waiting requests of `s` and hands them to the worker (or refuses them while
    // there is none yet).
    let mut take_requests =
        |id: u64, s: &control::SessionServices, worker: &Option<std::sync::mpsc::Sender<control::Job>>| {
            let failed = s.take(id, &mut jobs);
            stats.requests_failed.fetch_add(failed, Ordering::Relaxed);
            for job in jobs.drain(..) {
                let refused = |job: control::Job, why: &str| control::Answer {
                    session: job.session,
                    which: job.which,
                    id: job.id,
                    result: Err(why.to_string()),
                };
                let unsent = match worker {
                    Some(w) => w.send(job).err().map(|e| refused(e.0, "the server is stopping")),
                    None => Some(refused(job, "the server is starting; try again")),
                };
                if let Some(a) = unsent {
                    let ok = s.reply(a);
                    let counter = if ok { &stats.requests } else { &stats.requests_failed };
                    counter.fetch_add(1, Ordering::Relaxed);
                }
            }
        };
    loop {
        // Woken by an item (a kick after every servo tick while gateways run), or every SWEEP.
        poll.poll(&mut events, Some(SWEEP))?;
        for n in 0.. {
            // The gateways first, and again every GATEWAY_EVERY items of a long queue: a
            // backlog of ticks to publish must not delay an arm's measurements or commands.
            if n % GATEWAY_EVERY == 0 {
                gateways.measure_all();
                gateways.forward_commands();
            }
            // Control items first (a session's gateway before its ticks); a tick that was still
            // queued when its session ended is dropped (`ended`), not published anew. The bridge
            // stops when the sender's queue is closed.
            let item = match queues[1].try_recv().or_else(|_| queues[0].try_recv()) {
                Ok(item) => item,
                Err(std::sync::mpsc::TryRecvError::Empty) => {
                    ended.clear();
                    break;
                }
                Err(std::sync::mpsc::TryRecvError::Disconnected) => return Ok(()),
            };
            match item {
                Item::Ended(id) => {
                    ended.insert(id);
                    sessions.remove(&id);
                    services.remove(&id);
                    gateways.remove_session(id);
                }
                Item::Worker(w) => worker = Some(w),
                Item::Answer(a) => {
                    if let Some(Some(s)) = services.get(&a.session) {
                        let counter = if s.reply(a) { &stats.requests } else { &stats.requests_failed };
                        counter.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Item::Gateway { session, info, shm } => {
                    if let Err(e) = gateways.add(&mut node, session, info.clone(), shm) {
                        info.stats.failed.fetch_add(1, Ordering::Relaxed);
                        tracing::warn!(target: "teleop::ros2", namespace = %info.namespace, "cannot stand in for it: {e}");
                    }
                }
                Item::Kick => kicked.store(false, Ordering::Release),
                Item::Tick(id, ..) if ended.contains(&id) => {}
                Item::Tick(id, t, servo_ns) => {
                    // The services first: discovery announces endpoints one after another.
                    if let (std::collections::hash_map::Entry::Vacant(v), Some(mapping)) =
                        (services.entry(id), cfg.services)
                    {
                        let ns = cfg.session_namespace(id);
                        v.insert(
                            control::SessionServices::create(&mut node, mapping, &ns)
                                .inspect_err(|e| tracing::warn!(target: "teleop::ros2", session = %format_args!("{id:016x}"), "no services for the session: {e}"))
                                .ok(),
                        );
                    }
                    publish_tick(&mut node, &cfg, &mut sessions, id, &t, servo_ns, stats)
                }
            }
        }
        gateways.retry_ends();
        if last_sweep.elapsed() >= SWEEP {
            last_sweep = std::time::Instant::now();
            for (&id, s) in &services {
                if let Some(s) = s {
                    take_requests(id, s, &worker);
                }
            }
        }
    }
}

/// Queue items between two looks at the gateways.
const GATEWAY_EVERY: usize = 16;

/// The longest the bridge's thread sleeps without looking at its gateways and services.
const SWEEP: std::time::Duration = std::time::Duration::from_millis(10);

fn publish_tick(
    node: &mut Node,
    cfg: &Ros2Config,
    sessions: &mut HashMap<u64, SessionTopics>,
    id: u64,
    t: &RemoteTick,
    servo_ns: u64,
    stats: &BridgeStats,
) {
    if let std::collections::hash_map::Entry::Vacant(v) = sessions.entry(id) {
        match SessionTopics::create(node, &cfg.session_namespace(id)) {
            Ok(topics) => {
                v.insert(topics);
            }
            Err(_) => {
                stats.failed.fetch_add(1, Ordering::Relaxed);
                return;
            }
        }
    }
    let topics = &sessions[&id];
    let m = crtk::CrtkMessages::of(&t.to_tick(), servo_ns);
    let mut failed = publish_side(&topics.master, m.master) + publish_side(&topics.slave, m.slave);
    failed += u64::from(topics.servo_cf.publish(m.servo_cf).is_err());
    let c = m.coordination;
    failed += u64::from(topics.coordination.publish(c).is_err());
    stats.failed.fetch_add(failed, Ordering::Relaxed);
    stats.published.fetch_add(1, Ordering::Relaxed);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_bridge_settings_are_refused_with_the_setting_named() {
        assert!(Ros2Config::default().validate().is_ok());
        let bad = |c: Ros2Config| c.validate().unwrap_err().to_string();
        assert!(bad(Ros2Config { domain_id: 233, ..Default::default() }).contains("domain id 233"));
        assert!(bad(Ros2Config { rate_hz: 0.0, ..Default::default() }).contains("rate"));
        assert!(bad(Ros2Config { rate_hz: f64::NAN, ..Default::default() }).contains("rate"));
        assert!(bad(Ros2Config { namespace: "no spaces".into(), ..Default::default() }).contains("namespace"));
        let c = Ros2Config { namespace: "/lab/".into(), ..Default::default() };
        assert_eq!(c.session_namespace(0xab), "/lab/session_00000000000000ab");
    }
}
