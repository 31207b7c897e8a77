//! The servo threads: every tick, against absolute deadlines, each steps every session placed
//! on it — newest master sample in, law and slave plant, output out — through preallocated
//! lock-free queues, and sends each session's sample to its master itself while it has time
//! (`servo_net`). Admission places a session on the least loaded thread (by the budget's
//! estimates, `teleop_core::control::budget`); its state is that thread's alone. The slots
//! are shared (the network and control threads find a session by its slot whichever thread
//! runs it); each thread has its own command queue, counters and socket. On a servo thread:
//! no allocation, no locks, no logging; the only blocking call is the sleep to the next
//! deadline (its sends are `sendmmsg` with `MSG_DONTWAIT`: what the kernel cannot take at
//! once is counted, not waited for). Sessions arrive boxed (allocated by the control thread)
//! and leave through a graveyard queue so that they are freed elsewhere.
//!
//! A session's master may be a local device and its slave an arm driver, both on shared-memory
//! blackboards (`crate::shm`, through `servo_io`) that this thread reads and writes itself — a few atomic
//! operations, no system call. Per tick, read → update → write: every input first (network
//! inbox or device, driver), then the law, then every output (device force, driver command,
//! the outbox for the network and the recorder). Ports arrive and leave like sessions, boxed,
//! through the command queue and the graveyard.

use super::clock::{now_ns, sleep_then_spin_until};
use super::servo_io::{LocalIo, Port};
use super::servo_net::{Outgoing, Wire};
use teleop_core::names::Role;
use teleop_core::remote::{MasterInput, RemoteTick};
use teleop_core::spatial::RemoteTick3;
use teleop_core::task::TaskTick;
use teleop_protocol::TaskState;

/// What a slot hosts: a teleoperation session whose master streams in, or a slave-side task
/// that a supervisor starts, stops and watches (as admission hands it over).
pub use teleop_core::control::Hosted;

/// One tick's output of a slot.
#[derive(Clone, Copy, Debug)]
#[allow(clippy::large_enum_variant)]
pub enum OutTick {
    Teleop(RemoteTick),
    Teleop3(RemoteTick3),
    /// `advanced`: a new task tick (not the paused task's last one again).
    Task {
        tick: TaskTick,
        advanced: bool,
        state: TaskState,
    },
}
use crossbeam_queue::ArrayQueue;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

/// A master sample as it arrived, with the times the server sample will echo.
#[derive(Clone, Copy, Debug)]
pub struct Inbound {
    /// In three task coordinates: a planar session takes the first two (the wire checked that
    /// a sample's coordinates past its dimension are zero, and the receive thread that its
    /// dimension is its session's).
    pub input: MasterInput<3>,
    pub client_send_ns: u64,
    /// Its arrival (server clock, ns): the kernel's stamp.
    pub server_recv_ns: u64,
    /// Where it came from: where the session's samples go from then on.
    pub from: std::net::SocketAddr,
}

/// What the servo thread hands the network thread per session and tick.
#[derive(Clone, Copy, Debug)]
pub struct Outbound {
    pub tick: OutTick,
    pub echo_send_ns: u64,
    pub echo_recv_ns: u64,
    /// How long that sample waited in the server before this tick read it (ns).
    pub wait_ns: i32,
    /// Its sequence number, for the master (or supervisor) and every observer alike (0: a
    /// session without a wire, as in the servo bench).
    pub seq: u64,
    /// The servo thread has sent it to the master or supervisor (else the send thread does).
    pub sent: bool,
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
    /// Server samples the servo thread sent the session's master or supervisor.
    pub sent: AtomicU64,
    /// The last [`Command::Retune`] ticket applied, and the session tick it took effect at
    /// (`u64::MAX` when the session refused it).
    pub retuned: AtomicU64,
    pub retuned_at: AtomicU64,
    /// Set by the servo thread when it stopped the session (diverged or singular).
    pub failed: AtomicBool,
    /// The work per tick (ns) past which the slot's session is ended (0: no limit), set before
    /// the session is added; read by the servo thread when it adds it.
    pub tick_limit_ns: AtomicU64,
    /// Set by the servo thread when it ended the session for passing its limit: the least
    /// work per tick it measured over the stretch that decided (ns; 0: not ended so).
    pub over_budget_ns: AtomicU64,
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
    /// The servo thread the slot's session is placed on (set by the shell before its
    /// [`Command::Add`]): every command for the slot goes to that thread's queue.
    pub thread: AtomicUsize,
    /// The servo thread that holds a session in this slot, plus one (0: none). Set by that
    /// thread when it adds the session and cleared when it lets it go, so that a slot is
    /// placed on another thread only once the last one let go of it.
    pub held_by: AtomicUsize,
}

/// How long the send thread may stall before a slot's outbox drops its oldest output: a
/// quarter of a second, as long as the longest watchdog. The send thread is woken every tick
/// and parks 5 ms at most; what stalls it longer is the recorder's queue filling (its own
/// second of ticks, `record::QUEUE_TICKS`). A server sample that old is worth nothing to the
/// master, and the recording has lost nothing until both are full.
const OUTBOX_STALL_S: f64 = 0.25;

impl Slot {
    /// A slot whose outbox holds `outbox` outputs. Every slot is allocated at start, so this is
    /// most of an idle server's memory: 2048 outputs were 1.36 MB a slot.
    fn new(outbox: usize) -> Self {
        Self {
            inbox: ArrayQueue::new(64),
            outbox: ArrayQueue::new(outbox),
            outbox_dropped: AtomicU64::new(0),
            sent: AtomicU64::new(0),
            retuned: AtomicU64::new(0),
            retuned_at: AtomicU64::new(0),
            failed: AtomicBool::new(false),
            tick_limit_ns: AtomicU64::new(0),
            over_budget_ns: AtomicU64::new(0),
            driver_attached: AtomicBool::new(false),
            device_attached: AtomicBool::new(false),
            driver_fresh: AtomicU64::new(0),
            device_fresh: AtomicU64::new(0),
            shm_invalid: AtomicU64::new(0),
            generation: AtomicU64::new(0),
            thread: AtomicUsize::new(0),
            held_by: AtomicUsize::new(0),
        }
    }
}

/// Commands from the control thread, applied at a tick boundary by the servo thread the
/// slot is placed on.
pub enum Command {
    Add {
        slot: usize,
        session: Box<Hosted>,
        /// Where its samples go and under which key (`None`: nowhere, as in the servo bench).
        wire: Option<Box<Wire>>,
    },
    Remove {
        slot: usize,
    },
    /// The slot's session resumed from a new connection: its samples go under this key and to
    /// this peer from now on (numbered on from where the old wire was).
    Rekey {
        slot: usize,
        wire: Box<Wire>,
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

impl Command {
    /// The slot it is for.
    pub fn slot(&self) -> usize {
        match self {
            Command::Add { slot, .. }
            | Command::Remove { slot }
            | Command::Rekey { slot, .. }
            | Command::Retune { slot, .. }
            | Command::Task { slot, .. }
            | Command::Attach { slot, .. }
            | Command::Detach { slot, .. } => *slot,
        }
    }
}

/// What the servo thread hands back to be freed elsewhere.
pub enum Garbage {
    Session(Box<Hosted>),
    Port(Box<Port>),
    Wire(Box<Wire>),
}

/// Hands `g` to the graveyard to be freed off the servo thread; should the graveyard be full
/// (nobody drained it for thousands of ticks), leaks it rather than free it here, and counts it.
fn bury(graveyard: &ArrayQueue<Garbage>, leaked: &AtomicU64, g: Garbage) {
    if let Err(g) = graveyard.push(g) {
        std::mem::forget(g);
        leaked.fetch_add(1, Ordering::Relaxed);
    }
}

/// Buries both of a slot's ports and starts the slot's next generation.
fn bury_ports(io: &mut LocalIo, graveyard: &ArrayQueue<Garbage>, leaked: &AtomicU64, slot: &Slot) {
    for p in [io.driver.take(), io.device.take()].into_iter().flatten() {
        bury(graveyard, leaked, Garbage::Port(p));
    }
    slot.driver_attached.store(false, Ordering::Release);
    slot.device_attached.store(false, Ordering::Release);
    slot.generation.fetch_add(1, Ordering::Release);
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
    /// Sessions ended for taking more of each tick than their limit.
    pub sessions_over_budget: AtomicU64,
    /// Distribution of wake-up lateness past each deadline (ns): the loop's jitter.
    pub wake_late: teleop_core::metrics::AtomicHistogram,
    /// Distribution of the work per tick (ns).
    pub compute: teleop_core::metrics::AtomicHistogram,
    /// Sessions or ports leaked instead of freed on the servo thread (the graveyard was full).
    pub leaked: AtomicU64,
    /// Samples the servo thread sent its masters itself (the rest the send thread sent).
    pub sent_here: AtomicU64,
}

/// What all servo threads counted, summed (maxima and histograms over all of them): each
/// thread's ticks count, so `overruns / ticks` is the share of late ticks.
#[derive(Clone, Debug, Default)]
pub struct ServoTotals {
    pub threads: usize,
    pub ticks: u64,
    pub overruns: u64,
    pub compute_ns_max: u64,
    pub compute_ns_sum: u64,
    pub wake_late_ns_max: u64,
    pub sessions_failed: u64,
    pub sessions_over_budget: u64,
    pub leaked: u64,
    pub sent_here: u64,
    pub wake_late: teleop_core::metrics::Histogram,
    pub compute: teleop_core::metrics::Histogram,
}

/// One servo thread's own: its command queue and counters.
pub struct ServoThread {
    pub commands: ArrayQueue<Command>,
    pub stats: ServoStats,
    /// Sessions it runs now.
    pub sessions: AtomicU64,
}

/// Everything the servo threads share.
pub struct Shared {
    pub slots: Vec<Slot>,
    pub threads: Vec<ServoThread>,
    pub graveyard: ArrayQueue<Garbage>,
    pub stop: AtomicBool,
    pub period_ns: u64,
    /// How long before each deadline the servo threads stop sleeping and spin (0: they sleep).
    pub spin_ns: u64,
}

impl Shared {
    /// A slot's outbox at `rate_hz`: [`OUTBOX_STALL_S`] of ticks, 64 to 4096 of them.
    pub fn outbox_len(rate_hz: f64) -> usize {
        ((OUTBOX_STALL_S * rate_hz).ceil() as usize).clamp(64, 4096)
    }

    /// `capacity` slots served by `threads` servo threads (at least one).
    pub fn new(capacity: usize, rate_hz: f64, threads: usize) -> Self {
        Self {
            slots: (0..capacity).map(|_| Slot::new(Self::outbox_len(rate_hz))).collect(),
            threads: (0..threads.max(1))
                .map(|_| ServoThread {
                    commands: ArrayQueue::new(capacity * 2 + 16),
                    stats: ServoStats::default(),
                    sessions: AtomicU64::new(0),
                })
                .collect(),
            graveyard: ArrayQueue::new(3 * capacity + 16),
            stop: AtomicBool::new(false),
            period_ns: (1e9 / rate_hz).round() as u64,
            spin_ns: 0,
        }
    }

    /// Places `slot`'s next session on servo thread `thread` (clamped to the threads there
    /// are): its [`Command::Add`] and every command after it go there.
    pub fn place(&self, slot: usize, thread: usize) {
        self.slots[slot].thread.store(thread.min(self.threads.len() - 1), Ordering::Release);
    }

    /// Queues `cmd` for the servo thread its slot is placed on; gives it back when that queue
    /// is full (as the queue itself does: boxing it to make the error small would allocate).
    #[allow(clippy::result_large_err)]
    pub fn push(&self, cmd: Command) -> Result<(), Command> {
        let thread = self.slots[cmd.slot()].thread.load(Ordering::Acquire);
        self.threads[thread].commands.push(cmd)
    }

    /// Every servo thread's counters together.
    pub fn totals(&self) -> ServoTotals {
        let mut t = ServoTotals::default();
        for th in &self.threads {
            t.add(&th.stats.totals());
        }
        t
    }
}

impl ServoStats {
    /// This thread's counters as totals (of one thread).
    pub fn totals(&self) -> ServoTotals {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        ServoTotals {
            threads: 1,
            ticks: load(&self.ticks),
            overruns: load(&self.overruns),
            compute_ns_max: load(&self.compute_ns_max),
            compute_ns_sum: load(&self.compute_ns_sum),
            wake_late_ns_max: load(&self.wake_late_ns_max),
            sessions_failed: load(&self.sessions_failed),
            sessions_over_budget: load(&self.sessions_over_budget),
            leaked: load(&self.leaked),
            sent_here: load(&self.sent_here),
            wake_late: self.wake_late.snapshot(),
            compute: self.compute.snapshot(),
        }
    }
}

impl ServoTotals {
    /// Ticks a thread ran, on average (rounded up): they all tick at the same rate.
    pub fn ticks_per_thread(&self) -> u64 {
        self.ticks.div_ceil(self.threads.max(1) as u64)
    }

    /// Adds another thread's (or threads') totals.
    pub fn add(&mut self, o: &ServoTotals) {
        self.threads += o.threads;
        self.ticks += o.ticks;
        self.overruns += o.overruns;
        self.compute_ns_max = self.compute_ns_max.max(o.compute_ns_max);
        self.compute_ns_sum += o.compute_ns_sum;
        self.wake_late_ns_max = self.wake_late_ns_max.max(o.wake_late_ns_max);
        self.sessions_failed += o.sessions_failed;
        self.sessions_over_budget += o.sessions_over_budget;
        self.leaked += o.leaked;
        self.sent_here += o.sent_here;
        self.wake_late.merge(&o.wake_late);
        self.compute.merge(&o.compute);
    }
}

/// Ticks over which a session's least work per tick is taken: a preemption or a cache miss
/// makes one tick dear, not every tick of a stretch.
const BUDGET_WINDOW: u32 = 128;
/// Stretches in a row over its limit that end a session.
const BUDGET_STRIKES: u8 = 2;

/// A session's work per tick against its limit, on the servo thread.
#[derive(Clone, Copy, Default)]
struct Spend {
    limit_ns: u64,
    least_ns: u64,
    ticks: u32,
    strikes: u8,
}

impl Spend {
    fn new(limit_ns: u64) -> Self {
        Self { limit_ns, least_ns: u64::MAX, ticks: 0, strikes: 0 }
    }

    /// Counts one tick's work; the least of the stretch when it ends the session.
    fn add(&mut self, took_ns: u64) -> Option<u64> {
        if self.limit_ns == 0 {
            return None;
        }
        self.least_ns = self.least_ns.min(took_ns);
        self.ticks += 1;
        if self.ticks < BUDGET_WINDOW {
            return None;
        }
        let least = self.least_ns;
        self.strikes = if least > self.limit_ns { self.strikes + 1 } else { 0 };
        (self.ticks, self.least_ns) = (0, u64::MAX);
        (self.strikes >= BUDGET_STRIKES).then_some(least)
    }
}

/// How long a sample waited: from its arrival to the tick's read of it (server clock, ns).
fn waited(read_ns: u64, arrived_ns: u64) -> i32 {
    read_ns.saturating_sub(arrived_ns).min(i32::MAX as u64) as i32
}

/// Runs servo thread `thread` until `shared.stop`: the sessions placed on it. Sends each
/// session's output to its master or supervisor through `net` (see [`super::servo_net`]) as
/// soon as it is computed; `wake` is called after each tick (to unpark the send thread),
/// `on_loop_start` once, after the thread's own set-up and just before the first tick.
pub fn run(
    shared: Arc<Shared>,
    thread: usize,
    mut net: Option<Outgoing>,
    wake: impl Fn(),
    on_loop_start: impl FnOnce(),
) {
    let me = &shared.threads[thread];
    let st = &me.stats;
    let (graveyard, leaked) = (&shared.graveyard, &st.leaked);
    let clear_ports = |io: &mut LocalIo, slot: &Slot| bury_ports(io, graveyard, leaked, slot);
    // A session placed here arrives and leaves: the slot is held by this thread meanwhile.
    let hold = |slot: &Slot| {
        slot.held_by.store(thread + 1, Ordering::Release);
        me.sessions.fetch_add(1, Ordering::Relaxed);
    };
    let let_go = |slot: &Slot| {
        // Only if still this thread's (see `admission::let_go` for when it may not be).
        let _ = slot.held_by.compare_exchange(thread + 1, 0, Ordering::Release, Ordering::Relaxed);
        me.sessions.fetch_sub(1, Ordering::Relaxed);
    };
    let mut sessions: Vec<Option<Box<Hosted>>> = (0..shared.slots.len()).map(|_| None).collect();
    let mut wires: Vec<Option<Box<Wire>>> = (0..shared.slots.len()).map(|_| None).collect();
    // The newest sample's (client send, server receive) times per slot: echoed until a newer one.
    let mut echo: Vec<(u64, u64)> = vec![(0, 0); shared.slots.len()];
    let mut io: Vec<LocalIo> = (0..shared.slots.len()).map(|_| LocalIo::default()).collect();
    let mut spend: Vec<Spend> = vec![Spend::default(); shared.slots.len()];
    let bury_session = |s: Box<Hosted>| bury(graveyard, leaked, Garbage::Session(s));
    let bury_port = |p: Box<Port>| bury(graveyard, leaked, Garbage::Port(p));
    let bury_wire = |w: Option<Box<Wire>>| {
        if let Some(w) = w {
            bury(graveyard, leaked, Garbage::Wire(w));
        }
    };
    // Timer slack (50 µs by default for normal threads) would delay every wake-up by up to that
    // much; the servo thread wants its deadlines to the microsecond.
    // SAFETY: prctl on the calling thread with an integer argument.
    unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) };
    on_loop_start();
    let mut deadline = now_ns() + shared.period_ns;
    while !shared.stop.load(Ordering::Relaxed) {
        let start = now_ns();
        let sending_here = net.as_ref().is_some_and(|n| n.policy.here());
        let (mut send_ns, mut sent_here, mut receivers) = (0u64, 0u64, 0u64);
        while let Some(cmd) = me.commands.pop() {
            match cmd {
                Command::Add { slot, session, wire } => {
                    let sl = &shared.slots[slot];
                    while sl.inbox.pop().is_some() {}
                    bury_wire(std::mem::replace(&mut wires[slot], wire));
                    for c in [&sl.driver_fresh, &sl.device_fresh, &sl.shm_invalid, &sl.sent] {
                        c.store(0, Ordering::Relaxed);
                    }
                    echo[slot] = (0, 0);
                    spend[slot] = Spend::new(sl.tick_limit_ns.load(Ordering::Acquire));
                    sl.over_budget_ns.store(0, Ordering::Relaxed);
                    match sessions[slot].replace(session) {
                        Some(old) => bury_session(old),
                        None => hold(sl),
                    }
                    clear_ports(&mut io[slot], sl);
                }
                Command::Remove { slot } => {
                    bury_wire(wires[slot].take());
                    clear_ports(&mut io[slot], &shared.slots[slot]);
                    if let Some(old) = sessions[slot].take() {
                        bury_session(old);
                        let_go(&shared.slots[slot]);
                    }
                }
                Command::Rekey { slot, mut wire } => match wires[slot].as_deref() {
                    Some(old) => {
                        wire.seq = old.seq;
                        bury_wire(wires[slot].replace(wire));
                    }
                    None => bury_wire(Some(wire)),
                },
                Command::Attach { slot, generation, port } => {
                    let sl = &shared.slots[slot];
                    let wanted = match sessions[slot].as_deref() {
                        Some(Hosted::Teleop(s)) if port.is_driver() => s.is_driven(),
                        Some(Hosted::Teleop(s)) => s.has_local_master(),
                        _ => false,
                    };
                    if !wanted || generation != sl.generation.load(Ordering::Relaxed) {
                        bury_port(port);
                        continue;
                    }
                    let (place, flag) = if port.is_driver() {
                        (&mut io[slot].driver, &sl.driver_attached)
                    } else {
                        (&mut io[slot].device, &sl.device_attached)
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
                        Some(Hosted::Task(t)) => t.set_running(run),
                        _ => u64::MAX,
                    };
                    shared.slots[slot].retuned_at.store(at, Ordering::Relaxed);
                    shared.slots[slot].retuned.store(ticket, Ordering::Release);
                }
            }
        }
        // Each session's work is the time from the end of the one before it to its own end.
        let mut since = now_ns();
        for (i, entry) in sessions.iter_mut().enumerate() {
            let Some(session) = entry.as_mut() else { continue };
            let slot = &shared.slots[i];
            let mut newest = None;
            while let Some(inb) = slot.inbox.pop() {
                newest = Some(inb);
            }
            if let Some(n) = newest {
                echo[i] = (n.client_send_ns, n.server_recv_ns);
                if let Some(w) = wires[i].as_deref_mut() {
                    w.peer = Some(n.from);
                }
            }
            // The inbox was read now: what the sample's wait ends at.
            let read_ns = since;
            let local = &mut io[i];
            // (Ports are attached only to sessions that use them: see `Command::Attach`.)
            let out = match &mut **session {
                Hosted::Teleop(s) => {
                    // A local device, when attached, is the master; else the network's newest sample.
                    let master = local.read_master(slot).unwrap_or(newest.map(|n| n.input.resized()));
                    let measured = local.read_slave(slot, start);
                    s.tick_driven(master, measured).map(|t| Some(OutTick::Teleop(t))).map_err(|_| ())
                }
                Hosted::Teleop3(s) => {
                    s.tick(newest.map(|n| n.input)).map(|t| Some(OutTick::Teleop3(t))).map_err(|_| ())
                }
                Hosted::Task(task) => task
                    .tick()
                    .map(|t| t.map(|(tick, advanced)| OutTick::Task { tick, advanced, state: task.state() }))
                    .map_err(|_| ()),
            };
            // One clock read: the device's stamp, and the end of this session's work.
            let done = now_ns();
            if let Ok(Some(OutTick::Teleop(t))) = &out {
                local.write(t, done);
            }
            match out {
                Ok(Some(tick)) => {
                    let (echo_send_ns, echo_recv_ns) = echo[i];
                    let wait_ns = match &net {
                        Some(n) if echo_recv_ns != 0 => waited(n.server_ns(read_ns), echo_recv_ns),
                        _ => 0,
                    };
                    let mut out =
                        Outbound { tick, echo_send_ns, echo_recv_ns, wait_ns, seq: 0, sent: false, servo_ns: start };
                    if let Some(w) = wires[i].as_deref_mut() {
                        w.seq += 1;
                        out.seq = w.seq;
                        receivers += u64::from(w.peer.is_some());
                        if let (true, Some(n)) = (sending_here, &mut net) {
                            out.sent = n.queue(w, i, &out, done, &shared.slots);
                            sent_here += u64::from(out.sent);
                        }
                    }
                    if slot.outbox.force_push(out).is_some() {
                        slot.outbox_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                }
                Ok(None) => {}
                Err(()) => {
                    st.sessions_failed.fetch_add(1, Ordering::Relaxed);
                    slot.failed.store(true, Ordering::Relaxed);
                    bury_wire(wires[i].take());
                    clear_ports(&mut io[i], slot);
                    if let Some(old) = entry.take() {
                        bury_session(old);
                        let_go(slot);
                    }
                    since = done;
                    continue;
                }
            }
            if let Some(least) = spend[i].add(done - since) {
                st.sessions_over_budget.fetch_add(1, Ordering::Relaxed);
                slot.over_budget_ns.store(least.max(1), Ordering::Release);
                bury_wire(wires[i].take());
                clear_ports(&mut io[i], slot);
                if let Some(old) = entry.take() {
                    bury_session(old);
                    let_go(slot);
                }
            }
            since = done;
            if let (true, Some(n)) = (sending_here, &mut net) {
                // Sending is the servo thread's, not the session's: out of its work per tick.
                n.flush_if_due(done, &shared.slots);
                since = now_ns();
                send_ns += since - done;
            }
        }
        if let (true, Some(n)) = (sending_here, &mut net) {
            let before = now_ns();
            n.flush(&shared.slots);
            send_ns += now_ns() - before;
        }
        let end = now_ns();
        let compute = end - start;
        st.ticks.fetch_add(1, Ordering::Relaxed);
        st.compute_ns_sum.fetch_add(compute, Ordering::Relaxed);
        st.compute_ns_max.fetch_max(compute, Ordering::Relaxed);
        st.compute.record(compute);
        if end > deadline {
            st.overruns.fetch_add(1, Ordering::Relaxed);
        }
        st.sent_here.fetch_add(sent_here, Ordering::Relaxed);
        if let Some(n) = &mut net {
            n.policy.after_tick(compute, send_ns, sent_here, receivers, shared.period_ns);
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
    for w in wires {
        bury_wire(w);
    }
    for (i, l) in io.iter_mut().enumerate() {
        if let Some(s) = sessions[i].take() {
            clear_ports(l, &shared.slots[i]);
            bury_session(s);
            let_go(&shared.slots[i]);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn feed(s: &mut Spend, took: u64, ticks: u32) -> Option<u64> {
        (0..ticks).fold(None, |ended, _| ended.or(s.add(took)))
    }

    #[test]
    fn a_session_is_ended_only_when_every_tick_of_two_stretches_is_over_its_limit() {
        let mut s = Spend::new(100);
        assert_eq!(feed(&mut s, 150, BUDGET_WINDOW), None, "one stretch over: a strike, not the end");
        assert_eq!(feed(&mut s, 150, BUDGET_WINDOW - 1), None);
        assert_eq!(s.add(120), Some(120), "the second stretch ends it, with its least tick");
        // One cheap tick a stretch (the work really is within the limit, the rest preempted).
        let mut s = Spend::new(100);
        for _ in 0..10 {
            assert_eq!(feed(&mut s, 5_000, BUDGET_WINDOW - 1), None);
            assert_eq!(s.add(90), None);
        }
        // A stretch within the limit forgives the strike before it.
        let mut s = Spend::new(100);
        assert_eq!(feed(&mut s, 150, BUDGET_WINDOW), None);
        assert_eq!(feed(&mut s, 50, BUDGET_WINDOW), None);
        assert_eq!(feed(&mut s, 150, BUDGET_WINDOW), None);
        assert_eq!(feed(&mut s, 150, BUDGET_WINDOW), Some(150));
        // No limit: never.
        assert_eq!(feed(&mut Spend::new(0), u64::MAX / 2, 10 * BUDGET_WINDOW), None);
    }
}
