//! The web view's fan-out: the send thread's frames and events (one queue, [`super::super::live`])
//! drawn once per frame for every page watching its session, and handed to each page's own
//! bounded queue. A page that reads too slowly loses messages (counted as unsent), never the
//! others' or the session's.

use super::super::live::{Frame, Frames, Live, TaskFrame, ViewCounters};
use crate::scene::LiveTick;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, Receiver, RecvTimeoutError, SyncSender};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use teleop_core::task::TaskTick;

/// Messages a page may have waiting for its connection: two seconds of four sessions.
const PAGE_QUEUE: usize = 256;

/// A page's queue and what it watches.
struct Page {
    id: u64,
    watching: Vec<u64>,
    tx: SyncSender<Arc<str>>,
}

/// The pages connected, and what they watch.
pub struct Hub {
    pages: Mutex<Vec<Page>>,
    next: AtomicU64,
    /// Whether any page watches a session: the send thread offers nothing while none does.
    wanted: Arc<AtomicBool>,
}

impl Hub {
    /// The hub of the view whose queue says `wanted`.
    pub fn new(wanted: Arc<AtomicBool>) -> Self {
        wanted.store(false, Ordering::Relaxed);
        Self { pages: Mutex::new(Vec::new()), next: AtomicU64::new(0), wanted }
    }

    /// A new page: its id and the queue its connection reads.
    pub fn join(&self) -> (u64, Receiver<Arc<str>>) {
        let (tx, rx) = sync_channel(PAGE_QUEUE);
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        self.lock().push(Page { id, watching: Vec::new(), tx });
        (id, rx)
    }

    /// Page `id` watches `sessions` from now on (and no other).
    pub fn watch(&self, id: u64, sessions: Vec<u64>) {
        let mut pages = self.lock();
        if let Some(p) = pages.iter_mut().find(|p| p.id == id) {
            p.watching = sessions;
        }
        self.wanted.store(pages.iter().any(|p| !p.watching.is_empty()), Ordering::Relaxed);
    }

    pub fn leave(&self, id: u64) {
        let mut pages = self.lock();
        pages.retain(|p| p.id != id);
        self.wanted.store(pages.iter().any(|p| !p.watching.is_empty()), Ordering::Relaxed);
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Vec<Page>> {
        self.pages.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Hands `msg` of `session` to every page watching it.
    fn send(&self, session: u64, msg: impl FnOnce() -> String, counters: &ViewCounters) {
        let pages = self.lock();
        let mut watchers = pages.iter().filter(|p| p.watching.contains(&session)).peekable();
        if watchers.peek().is_none() {
            return;
        }
        let msg: Arc<str> = msg().into();
        for p in watchers {
            if p.tx.try_send(msg.clone()).is_err() {
                counters.unsent.fetch_add(1, Ordering::Relaxed);
            }
        }
    }

    /// Runs the fan-out until `stop`.
    pub fn run(&self, frames: Frames, stop: &AtomicBool) {
        let mut scene = Vec::new();
        while !stop.load(Ordering::Relaxed) {
            match frames.rx.recv_timeout(Duration::from_millis(50)) {
                Ok(Live::Frame(f)) => self.send(f.session, || frame_message(&f, &mut scene), &frames.counters),
                Ok(Live::Task(f)) => self.send(f.session, || task_message(&f, &mut scene), &frames.counters),
                Ok(Live::Event { session, k, what, detail }) => {
                    let msg = || {
                        serde_json::json!({
                            "op": "event", "session": session_hex(session), "tick": k, "what": what, "detail": detail,
                        })
                        .to_string()
                    };
                    self.send(session, msg, &frames.counters);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
        }
    }
}

/// A session id as the page names it: 16 hex digits (JavaScript's numbers hold 53 bits).
pub fn session_hex(id: u64) -> String {
    format!("{id:016x}")
}

/// A frame for the page: the session's Foxglove scene (drawn by the code that draws the
/// recordings' and Foxglove live's) and the tick's signals.
fn frame_message(f: &Frame, scene: &mut Vec<u8>) -> String {
    f.scene.encode(&f.tick, f.log_ns, scene);
    let tick = serde_json::to_string(&LiveTick::of(&f.tick, f.log_ns)).expect("a tick serializes");
    framed(f.session, scene, &tick)
}

/// The `frame` message of `session`: its scene's JSON and its tick's, as written.
fn framed(session: u64, scene: &[u8], tick: &str) -> String {
    let scene = std::str::from_utf8(scene).expect("serde_json writes UTF-8");
    format!(r#"{{"op":"frame","session":"{}","scene":{scene},"tick":{tick}}}"#, session_hex(session))
}

/// What a task's figures (its samples' `metrics`, PROTOCOL.md) are, by kind.
fn figure_names(tick: &TaskTick) -> &'static [&'static str] {
    match tick {
        TaskTick::Grasp(_) => {
            &["‖β‖", "y_a", "x_ee (m)", "y_ee (m)", "x_d (m)", "y_d (m)", "deepest link (m)", "contact force (N)"]
        }
        TaskTick::Continuum(_) => &["max |e₁| (cm)", "‖e₁‖ (cm)", "‖u‖ (psi)", "‖f̂‖ (psi)", "‖Ŵ‖", "‖V̂‖"],
        TaskTick::ContinuumGrasp(_) => {
            &["‖β‖", "depth (cm)", "wrap (°)", "touching", "max |e₁| (cm)", "‖Ŵ‖", "stopped"]
        }
        TaskTick::Teleop3(_) => {
            &["‖e₁₁‖ (m)", "‖e₁₂‖ (m)", "x_s (m)", "y_s (m)", "z_s (m)", "P (J)", "‖F_E‖ (N)", "depth (m)"]
        }
    }
}

/// A task's frame for the page: its scene and its figures, named.
fn task_message(f: &TaskFrame, scene: &mut Vec<u8>) -> String {
    f.scene.encode(&f.tick, f.log_ns, scene);
    let frame = f.tick.frame();
    let figures: Vec<(&str, f64)> = figure_names(&f.tick).iter().copied().zip(frame.metrics).collect();
    let tick = serde_json::json!({"k": frame.k, "task": true, "figures": figures});
    framed(f.session, scene, &tick.to_string())
}
