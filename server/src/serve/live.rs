//! The send thread's end of the live views (Foxglove live, `--foxglove`; the web page,
//! `--http`): each session's ticks offered at [`HZ`] a second, and its events as they happen,
//! to one bounded queue per view. Offering never blocks: a full queue drops the message and
//! counts it. Nothing of this reaches the servo thread, and a view's drawing happens on the
//! view's own thread.

use crate::scene::task::TaskScene;
use crate::scene::Scene;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, SyncSender};
use std::sync::Arc;
use teleop_core::sim::Tick;
use teleop_core::task::TaskTick;

/// Frames a second per session: a display's rate.
pub const HZ: f64 = 30.0;
/// Messages waiting for a view's thread, all sessions together.
const QUEUE: usize = 1024;

/// What a session is drawn with: a teleoperation session's scene or a task's.
#[derive(Clone)]
pub enum Drawing {
    Teleop(Arc<Scene>),
    Task(Arc<TaskScene>),
}

/// A session's tick, for a view to draw.
pub struct Frame {
    pub session: u64,
    pub tick: Tick,
    /// When the send thread offered it (ns since the Unix epoch).
    pub log_ns: u64,
    pub scene: Arc<Scene>,
}

/// A task session's tick, for a view to draw.
pub struct TaskFrame {
    pub session: u64,
    pub tick: TaskTick,
    pub log_ns: u64,
    pub scene: Arc<TaskScene>,
}

/// What the send thread hands a view. Frames are nearly all of it, so they go unboxed (no
/// allocation per frame on the send thread) and an event pays the size.
#[allow(clippy::large_enum_variant)]
pub enum Live {
    Frame(Frame),
    /// Only for views that take events (the web view): Foxglove live's channels are the
    /// teleoperation tick's.
    Task(Box<TaskFrame>),
    /// Something happened to a session at its tick `k` (the events the recording and the
    /// session's connections get: `assist`, `safe_state`, `reconfigured`, …).
    Event {
        session: u64,
        k: u64,
        what: &'static str,
        detail: String,
    },
}

/// What a view counted.
#[derive(Debug, Default)]
pub struct ViewCounters {
    /// Viewers whose handshake completed, since the start.
    pub viewers: AtomicU64,
    /// Messages the send thread offered that the view's queue had no room for.
    pub dropped: AtomicU64,
    /// Connections refused: over the cap, a failed or unfinished handshake.
    pub refused: AtomicU64,
    /// Messages a slow viewer did not get.
    pub unsent: AtomicU64,
    /// Requests that were not the view's protocol.
    pub bad_input: AtomicU64,
}

/// One view's queue.
struct Sink {
    tx: SyncSender<Live>,
    counters: Arc<ViewCounters>,
    /// Whether it takes events too.
    events: bool,
    wanted: Arc<AtomicBool>,
}

/// The send thread's end of every view's queue.
pub struct Feed {
    sinks: Vec<Sink>,
    every: u64,
}

/// A view's end of its queue, and what it counts.
pub struct Frames {
    pub rx: Receiver<Live>,
    pub counters: Arc<ViewCounters>,
    /// Whether the view wants anything now (true unless it says otherwise): while false,
    /// nothing is offered to it, so a view nobody watches costs the send thread nothing.
    pub wanted: Arc<AtomicBool>,
}

impl Feed {
    /// A feed for a server ticking at `rate_hz`, with no view yet.
    pub fn new(rate_hz: f64) -> Self {
        Self { sinks: Vec::new(), every: teleop_core::sim::scenario::every(HZ, rate_hz) }
    }

    /// Adds a view's queue; `events`: whether the view takes events as well as frames.
    pub fn view(&mut self, events: bool) -> Frames {
        let (tx, rx) = sync_channel(QUEUE);
        let counters = Arc::new(ViewCounters::default());
        let wanted = Arc::new(AtomicBool::new(true));
        self.sinks.push(Sink { tx, counters: counters.clone(), events, wanted: wanted.clone() });
        Frames { rx, counters, wanted }
    }

    /// Offers tick `k` of `session` (every `every`-th tick is kept, and only then made by
    /// `tick`); never blocks.
    pub fn offer(&self, session: u64, k: u64, tick: impl FnOnce() -> Tick, scene: &Arc<Scene>) {
        if k % self.every != 0 || !self.sinks.iter().any(Sink::wants) {
            return;
        }
        let (tick, log_ns) = (tick(), crate::record::wall_clock_ns());
        self.hand(Sink::wants, || Live::Frame(Frame { session, tick, log_ns, scene: scene.clone() }));
    }

    /// Offers task tick `tick` of `session` (its `k`-th) to the views that take events, as
    /// [`offer`](Self::offer) does a teleoperation tick.
    pub fn offer_task(&self, session: u64, k: u64, tick: &TaskTick, scene: &Arc<TaskScene>) {
        if k % self.every != 0 || !self.sinks.iter().any(Sink::wants_events) {
            return;
        }
        let log_ns = crate::record::wall_clock_ns();
        let frame = || TaskFrame { session, tick: *tick, log_ns, scene: scene.clone() };
        self.hand(Sink::wants_events, || Live::Task(Box::new(frame())));
    }

    /// Offers an event of `session` at its tick `k` to the views that take events.
    pub fn event(&self, session: u64, k: u64, what: &'static str, detail: &str) {
        self.hand(Sink::wants_events, || Live::Event { session, k, what, detail: detail.to_string() });
    }

    /// Hands a message made by `make` to every view `takes` says takes it, never blocking: a
    /// full queue drops it and counts it.
    fn hand(&self, takes: fn(&Sink) -> bool, make: impl Fn() -> Live) {
        for s in self.sinks.iter().filter(|s| takes(s)) {
            if s.tx.try_send(make()).is_err() {
                s.counters.dropped.fetch_add(1, Ordering::Relaxed);
            }
        }
    }
}

impl Sink {
    fn wants(&self) -> bool {
        self.wanted.load(Ordering::Relaxed)
    }

    fn wants_events(&self) -> bool {
        self.events && self.wants()
    }
}
