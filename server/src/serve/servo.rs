//! The servo thread: every tick, against absolute deadlines, it steps every session — newest
//! master sample in, law and slave plant, output out — through preallocated lock-free queues.
//! On this thread: no allocation, no locks, no logging; the only blocking call is the sleep to
//! the next deadline. Sessions arrive boxed (allocated by the control thread) and leave through
//! a graveyard queue so that they are freed elsewhere.
//!
//! A session's master may be a local device and its slave an arm driver, both on shared-memory
//! blackboards ([`crate::shm`]) that this thread reads and writes itself — a few atomic
//! operations, no system call. Per tick, read → update → write: every input first (network
//! inbox or device, driver), then the law, then every output (device force, driver command,
//! the outbox for the network and the recorder). Ports arrive and leave like sessions, boxed,
//! through the command queue and the graveyard.

use super::clock::{now_ns, sleep_then_spin_until};
use crate::shm::{DevicePort, DriverPort, Role};
use nalgebra::Vector2;
use teleop_core::continuum::task::ContinuumTask;
use teleop_core::continuum::ContinuumTick;
use teleop_core::grasp::task::GraspTask;
use teleop_core::grasp::GraspTick;
use teleop_core::remote::{MasterInput, RemoteSession, RemoteTick, SlaveMeasurement};
use teleop_protocol::shm::{DeviceForceMsg, JointCommandMsg};
use teleop_protocol::TaskState;

/// What a slot hosts: a teleoperation session whose master streams in, or a slave-side task
/// that a supervisor starts, stops and watches.
#[allow(clippy::large_enum_variant)]
pub enum Hosted {
    Teleop(RemoteSession),
    Grasp(GraspTask),
    Continuum(ContinuumTask),
    ContinuumGrasp(teleop_core::continuum::grasp::GraspTask),
}

/// One tick's output of a slot.
#[derive(Clone, Copy, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum OutTick {
    Teleop(RemoteTick),
    /// `advanced`: a new task tick (not the paused task's last one again).
    Grasp {
        tick: GraspTick,
        advanced: bool,
        state: TaskState,
    },
    Continuum {
        tick: ContinuumTick,
        advanced: bool,
        state: TaskState,
    },
    ContinuumGrasp {
        tick: teleop_core::continuum::grasp::GraspTick,
        advanced: bool,
        state: TaskState,
    },
}
use crossbeam_queue::ArrayQueue;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;

/// A master sample as it arrived, with the times the server sample will echo.
#[derive(Clone, Copy, Debug)]
pub struct Inbound {
    pub input: MasterInput,
    pub client_send_ns: u64,
    pub server_recv_ns: u64,
}

/// What the servo thread hands the network thread per session and tick.
#[derive(Clone, Copy, Debug)]
pub struct Outbound {
    pub tick: OutTick,
    pub echo_send_ns: u64,
    pub echo_recv_ns: u64,
    /// When the tick that computed it started (CLOCK_MONOTONIC, ns): where latencies to the
    /// network, DDS and local observers start.
    pub servo_ns: u64,
}

/// The lock-free exchange of one session slot between the network and servo threads.
pub struct Slot {
    /// Network → servo. The servo thread drains it and uses the newest sample.
    pub inbox: ArrayQueue<Inbound>,
    /// Servo → network. When full (the network thread stalled), the oldest sample is dropped
    /// and counted: a stale server sample is worth nothing to the master.
    pub outbox: ArrayQueue<Outbound>,
    pub outbox_dropped: AtomicU64,
    /// The last [`Command::Retune`] ticket applied, and the session tick it took effect at
    /// (`u64::MAX` when the session refused it).
    pub retuned: AtomicU64,
    pub retuned_at: AtomicU64,
    /// Set by the servo thread when it stopped the session (diverged or singular).
    pub failed: AtomicBool,
    /// Whether a driver or device port is attached to the slot (set by the servo thread when
    /// it applied the attach or moved the port to the graveyard).
    pub driver_attached: AtomicBool,
    pub device_attached: AtomicBool,
    /// New, valid messages read from the driver and the device so far.
    pub driver_fresh: AtomicU64,
    pub device_fresh: AtomicU64,
    /// Shared-memory messages refused by validation, or whose sequence went backwards.
    pub shm_invalid: AtomicU64,
    /// +1 each time the slot's session changes (added, removed, failed): a port opened for one
    /// session is never attached to the next.
    pub generation: AtomicU64,
}

impl Slot {
    fn new() -> Self {
        Self {
            inbox: ArrayQueue::new(64),
            // Two seconds at 1 kHz: the send thread drains it every tick.
            outbox: ArrayQueue::new(2048),
            outbox_dropped: AtomicU64::new(0),
            retuned: AtomicU64::new(0),
            retuned_at: AtomicU64::new(0),
            failed: AtomicBool::new(false),
            driver_attached: AtomicBool::new(false),
            device_attached: AtomicBool::new(false),
            driver_fresh: AtomicU64::new(0),
            device_fresh: AtomicU64::new(0),
            shm_invalid: AtomicU64::new(0),
            generation: AtomicU64::new(0),
        }
    }
}

/// Commands from the control thread, applied at a tick boundary.
pub enum Command {
    Add {
        slot: usize,
        session: Box<Hosted>,
    },
    Remove {
        slot: usize,
    },
    /// New law settings (same law) from the next tick on; acknowledged through the slot's
    /// `retuned`/`retuned_at` under `ticket`.
    Retune {
        slot: usize,
        law: teleop_core::sim::scenario::LawConfig,
        ticket: u64,
    },
    /// Start (`run`) or stop a task; acknowledged like `Retune`, with the task's tick.
    Task {
        slot: usize,
        run: bool,
        ticket: u64,
    },
    /// A driver or device port for the slot's session (replacing any it had), opened while the
    /// slot's `generation` was `generation`: if the session has changed since, or does not use
    /// such a port, the port goes straight to the graveyard.
    Attach {
        slot: usize,
        generation: u64,
        port: Box<Port>,
    },
    /// Drop the slot's driver or device port (its process died).
    Detach {
        slot: usize,
        role: Role,
    },
}

/// A shared-memory port of a slot.
pub enum Port {
    Driver(DriverPort),
    Device(DevicePort),
}

/// What the servo thread hands back to be freed elsewhere.
pub enum Garbage {
    Session(Box<Hosted>),
    Port(Box<Port>),
}

/// The shared-memory ports of one slot, and what it sent them.
#[derive(Default)]
struct LocalIo {
    driver: Option<Box<Port>>,
    device: Option<Box<Port>>,
    seq_out: u64,
}

/// Hands `g` to the graveyard to be freed off the servo thread; should the graveyard be full
/// (nobody drained it for thousands of ticks), leaks it rather than free it here, and counts it.
fn bury(graveyard: &ArrayQueue<Garbage>, leaked: &AtomicU64, g: Garbage) {
    if let Err(g) = graveyard.push(g) {
        std::mem::forget(g);
        leaked.fetch_add(1, Ordering::Relaxed);
    }
}

impl LocalIo {
    /// Buries both ports and starts the slot's next generation.
    fn clear(&mut self, shared: &Shared, slot: &Slot) {
        for p in [self.driver.take(), self.device.take()].into_iter().flatten() {
            bury(&shared.graveyard, &shared.stats.leaked, Garbage::Port(p));
        }
        slot.driver_attached.store(false, Ordering::Release);
        slot.device_attached.store(false, Ordering::Release);
        slot.generation.fetch_add(1, Ordering::Release);
    }

    fn driver(&mut self) -> Option<&mut DriverPort> {
        match self.driver.as_deref_mut() {
            Some(Port::Driver(d)) => Some(d),
            _ => None,
        }
    }

    fn device(&mut self) -> Option<&mut DevicePort> {
        match self.device.as_deref_mut() {
            Some(Port::Device(d)) => Some(d),
            _ => None,
        }
    }
}

/// Servo-loop counters, readable from any thread.
#[derive(Default)]
pub struct ServoStats {
    pub ticks: AtomicU64,
    /// Ticks whose work finished after the next deadline.
    pub overruns: AtomicU64,
    pub compute_ns_max: AtomicU64,
    pub compute_ns_sum: AtomicU64,
    /// Largest lateness of a wake-up past its deadline (ns).
    pub wake_late_ns_max: AtomicU64,
    /// Sessions stopped by their law (diverged or singular).
    pub sessions_failed: AtomicU64,
    /// Distribution of wake-up lateness past each deadline (ns): the loop's jitter.
    pub wake_late: teleop_core::metrics::AtomicHistogram,
    /// Distribution of the work per tick (ns).
    pub compute: teleop_core::metrics::AtomicHistogram,
    /// Sessions or ports leaked instead of freed on the servo thread (the graveyard was full).
    pub leaked: AtomicU64,
}

/// Everything the servo thread shares.
pub struct Shared {
    pub slots: Vec<Slot>,
    pub commands: ArrayQueue<Command>,
    pub graveyard: ArrayQueue<Garbage>,
    pub stop: AtomicBool,
    pub stats: ServoStats,
    pub period_ns: u64,
    /// How long before each deadline the servo thread stops sleeping and spins (0: it sleeps).
    pub spin_ns: u64,
}

impl Shared {
    pub fn new(capacity: usize, rate_hz: f64) -> Self {
        Self {
            slots: (0..capacity).map(|_| Slot::new()).collect(),
            commands: ArrayQueue::new(capacity * 2 + 16),
            graveyard: ArrayQueue::new(3 * capacity + 16),
            stop: AtomicBool::new(false),
            stats: ServoStats::default(),
            period_ns: (1e9 / rate_hz).round() as u64,
            spin_ns: 0,
        }
    }
}

/// Runs until `shared.stop`; `wake` is called after each tick (to unpark the sender thread),
/// `on_loop_start` once, after the thread's own set-up and just before the first tick.
pub fn run(shared: Arc<Shared>, wake: impl Fn(), on_loop_start: impl FnOnce()) {
    let mut sessions: Vec<Option<Box<Hosted>>> = (0..shared.slots.len()).map(|_| None).collect();
    // The newest sample's (client send, server receive) times per slot: echoed until a newer one.
    let mut echo: Vec<(u64, u64)> = vec![(0, 0); shared.slots.len()];
    let mut io: Vec<LocalIo> = (0..shared.slots.len()).map(|_| LocalIo::default()).collect();
    let bury_session = |s: Box<Hosted>| bury(&shared.graveyard, &shared.stats.leaked, Garbage::Session(s));
    let bury_port = |p: Box<Port>| bury(&shared.graveyard, &shared.stats.leaked, Garbage::Port(p));
    // Timer slack (50 µs by default for normal threads) would delay every wake-up by up to that
    // much; the servo thread wants its deadlines to the microsecond.
    // SAFETY: prctl on the calling thread with an integer argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    on_loop_start();
    let mut deadline = now_ns() + shared.period_ns;
    while !shared.stop.load(Ordering::Relaxed) {
        let start = now_ns();
        while let Some(cmd) = shared.commands.pop() {
            match cmd {
                Command::Add { slot, session } => {
                    let sl = &shared.slots[slot];
                    while sl.inbox.pop().is_some() {}
                    for c in [&sl.driver_fresh, &sl.device_fresh, &sl.shm_invalid] {
                        c.store(0, Ordering::Relaxed);
                    }
                    echo[slot] = (0, 0);
                    if let Some(old) = sessions[slot].replace(session) {
                        bury_session(old);
                    }
                    io[slot].clear(&shared, sl);
                }
                Command::Remove { slot } => {
                    if let Some(old) = sessions[slot].take() {
                        bury_session(old);
                    }
                    io[slot].clear(&shared, &shared.slots[slot]);
                }
                Command::Attach { slot, generation, port } => {
                    let sl = &shared.slots[slot];
                    let wanted = match (sessions[slot].as_deref(), &*port) {
                        (Some(Hosted::Teleop(s)), Port::Driver(_)) => s.is_driven(),
                        (Some(Hosted::Teleop(s)), Port::Device(_)) => s.has_local_master(),
                        _ => false,
                    };
                    if !wanted || generation != sl.generation.load(Ordering::Relaxed) {
                        bury_port(port);
                        continue;
                    }
                    let (place, flag) = match *port {
                        Port::Driver(_) => (&mut io[slot].driver, &sl.driver_attached),
                        Port::Device(_) => (&mut io[slot].device, &sl.device_attached),
                    };
                    if let Some(old) = place.replace(port) {
                        bury_port(old);
                    }
                    flag.store(true, Ordering::Release);
                }
                Command::Detach { slot, role } => {
                    let (place, flag) = match role {
                        Role::Driver => (&mut io[slot].driver, &shared.slots[slot].driver_attached),
                        Role::Device => (&mut io[slot].device, &shared.slots[slot].device_attached),
                    };
                    if let Some(old) = place.take() {
                        bury_port(old);
                    }
                    flag.store(false, Ordering::Release);
                }
                Command::Retune { slot, law, ticket } => {
                    let at = match sessions[slot].as_deref_mut() {
                        Some(Hosted::Teleop(s)) => s.retune(&law).unwrap_or(u64::MAX),
                        _ => u64::MAX,
                    };
                    shared.slots[slot].retuned_at.store(at, Ordering::Relaxed);
                    shared.slots[slot].retuned.store(ticket, Ordering::Release);
                }
                Command::Task { slot, run, ticket } => {
                    let at = match sessions[slot].as_deref_mut() {
                        Some(Hosted::Grasp(t)) => t.set_running(run),
                        Some(Hosted::Continuum(t)) => t.set_running(run),
                        Some(Hosted::ContinuumGrasp(t)) => t.set_running(run),
                        _ => u64::MAX,
                    };
                    shared.slots[slot].retuned_at.store(at, Ordering::Relaxed);
                    shared.slots[slot].retuned.store(ticket, Ordering::Release);
                }
            }
        }
        for (i, entry) in sessions.iter_mut().enumerate() {
            let Some(session) = entry.as_mut() else { continue };
            let slot = &shared.slots[i];
            let mut newest = None;
            while let Some(inb) = slot.inbox.pop() {
                newest = Some(inb);
            }
            if let Some(n) = newest {
                echo[i] = (n.client_send_ns, n.server_recv_ns);
            }
            let local = &mut io[i];
            let mut master = newest.map(|n| n.input);
            if let Some(dev) = local.device() {
                master = read_device(dev, slot);
            }
            let measured = local.driver().and_then(|d| read_driver(d, slot, start));
            // (Ports are attached only to sessions that use them: see `Command::Attach`.)
            let out = match &mut **session {
                Hosted::Teleop(s) => s.tick_driven(master, measured).map(|t| Some(OutTick::Teleop(t))).map_err(|_| ()),
                Hosted::Grasp(task) => task
                    .tick()
                    .map(|t| t.map(|(tick, advanced)| OutTick::Grasp { tick, advanced, state: task.state() }))
                    .map_err(|_| ()),
                Hosted::Continuum(task) => task
                    .tick()
                    .map(|t| t.map(|(tick, advanced)| OutTick::Continuum { tick, advanced, state: task.state() }))
                    .map_err(|_| ()),
                Hosted::ContinuumGrasp(task) => task
                    .tick()
                    .map(|t| t.map(|(tick, advanced)| OutTick::ContinuumGrasp { tick, advanced, state: task.state() }))
                    .map_err(|_| ()),
            };
            if let Ok(Some(OutTick::Teleop(t))) = &out {
                write_local(local, t);
            }
            match out {
                Ok(Some(tick)) => {
                    let (echo_send_ns, echo_recv_ns) = echo[i];
                    if slot.outbox.force_push(Outbound { tick, echo_send_ns, echo_recv_ns, servo_ns: start }).is_some()
                    {
                        slot.outbox_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Ok(None) => {}
                Err(()) => {
                    shared.stats.sessions_failed.fetch_add(1, Ordering::Relaxed);
                    slot.failed.store(true, Ordering::Relaxed);
                    if let Some(old) = entry.take() {
                        bury_session(old);
                    }
                    io[i].clear(&shared, slot);
                }
            }
        }
        let end = now_ns();
        let compute = end - start;
        let st = &shared.stats;
        st.ticks.fetch_add(1, Ordering::Relaxed);
        st.compute_ns_sum.fetch_add(compute, Ordering::Relaxed);
        st.compute_ns_max.fetch_max(compute, Ordering::Relaxed);
        st.compute.record(compute);
        if end > deadline {
            st.overruns.fetch_add(1, Ordering::Relaxed);
        }
        wake();
        sleep_then_spin_until(deadline, shared.spin_ns);
        let late = now_ns().saturating_sub(deadline);
        st.wake_late_ns_max.fetch_max(late, Ordering::Relaxed);
        st.wake_late.record(late);
        deadline += shared.period_ns;
        // After a long stall, skip missed deadlines rather than running a burst of late ticks.
        let now = now_ns();
        if now > deadline + 10 * shared.period_ns {
            deadline = now + shared.period_ns;
        }
    }
    for s in sessions.into_iter().flatten() {
        bury_session(s);
    }
    for (i, l) in io.iter_mut().enumerate() {
        l.clear(&shared, &shared.slots[i]);
    }
}

/// The newest new value of an inlet whose message `fits` this session; refusals (invalid,
/// stale, or not fitting) are counted on the slot, fresh values too.
fn take<T: crate::shm::ShmMsg>(
    inlet: &mut crate::shm::Inlet<T>,
    slot: &Slot,
    fresh: &AtomicU64,
    fits: impl Fn(&T) -> bool,
) -> Option<T> {
    let before = inlet.invalid + inlet.stale;
    let m = inlet.read();
    let refused = inlet.invalid + inlet.stale != before || m.as_ref().is_some_and(|m| !fits(m));
    if refused {
        slot.shm_invalid.fetch_add(1, Ordering::Relaxed);
        return None;
    }
    fresh.fetch_add(u64::from(m.is_some()), Ordering::Relaxed);
    m
}

/// The device's newest sample as a master input (a device of another dimension cannot be this
/// planar session's master).
fn read_device(dev: &mut DevicePort, slot: &Slot) -> Option<MasterInput> {
    let m = take(&mut dev.state, slot, &slot.device_fresh, |m| m.dim == 2)?;
    let v = |a: [f64; 6]| Vector2::new(a[0], a[1]);
    Some(MasterInput { seq: m.seq, x: v(m.x), xd: v(m.xd), f_h: v(m.f_h) })
}

/// Oldest measurement age that is carried forward to the tick (older ones are used as they are:
/// the driver's clock is not this host's, or the value is stale anyway).
const MAX_CARRIED_AGE_NS: u64 = 50_000_000;

/// The driver's newest measurement, of a two-joint arm, carried forward from its stamp (the
/// host's CLOCK_MONOTONIC) to this tick's start `now_ns`.
fn read_driver(d: &mut DriverPort, slot: &Slot, now_ns: u64) -> Option<SlaveMeasurement> {
    // Faster than any arm moves: a bad sensor or a bad driver, refused rather than fail the
    // session as diverged.
    let sane = |m: &teleop_protocol::shm::ArmStateMsg| {
        m.joints == 2 && m.qd[..2].iter().all(|v| v.abs() <= teleop_core::sim::session::RUNAWAY_JOINT_SPEED)
    };
    let m = take(&mut d.state, slot, &slot.driver_fresh, sane)?;
    let f_e = (m.has_f_e == 1).then(|| Vector2::new(m.f_e[0], m.f_e[1]));
    let measured =
        SlaveMeasurement { seq: m.seq, q: Vector2::new(m.q[0], m.q[1]), qd: Vector2::new(m.qd[0], m.qd[1]), f_e };
    let age = now_ns.checked_sub(m.stamp_ns).filter(|&a| m.stamp_ns != 0 && a <= MAX_CARRIED_AGE_NS).unwrap_or(0);
    Some(measured.at_age(age as f64 * 1e-9))
}

/// This tick's outputs to the slot's device and driver.
fn write_local(local: &mut LocalIo, t: &RemoteTick) {
    local.seq_out += 1;
    let (seq, stamp_ns) = (local.seq_out, now_ns());
    if let Some(dev) = local.device() {
        let echo_seq = dev.state.last_seq();
        let mut force = [0.0; 6];
        force[..2].copy_from_slice(&t.force);
        dev.force.write(DeviceForceMsg { seq, stamp_ns, echo_seq, dim: 2, safe: t.safe_state as u32, force });
    }
    if let Some(d) = local.driver() {
        let mut tau = [0.0; 7];
        tau[..2].copy_from_slice(&t.tau_s);
        let echo_seq = d.state.last_seq();
        d.command.write(JointCommandMsg { seq, stamp_ns, echo_seq, joints: 2, safe: t.holding as u32, tau });
    }
}
