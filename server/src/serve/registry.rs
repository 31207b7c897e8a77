//! The data plane: every running session's streaming state — its key and replay window, where
//! its samples go (its master, its observers), its recording, its counters and round trips —
//! as the receive and send threads use it. What a session is allowed (who may resume it,
//! observe it, reconfigure it) is the control plane's (`teleop_core::control`); this is what
//! carries its bytes.

use super::local_path::Ticks;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::atomic::AtomicU64;
use std::sync::Mutex;
use teleop_core::clock::ClockEstimator;
use teleop_core::events::Flags;
use teleop_core::metrics::Histogram;
use teleop_core::names::Claim;
use teleop_protocol::{ReplayWindow, SessionKey, TaskState};

/// Drops and arrivals counted by the network threads, over all sessions.
#[derive(Default)]
pub struct NetCounters {
    pub received: AtomicU64,
    pub accepted: AtomicU64,
    pub late: AtomicU64,
    /// Master sequence numbers never received (the sum of the sessions' `lost`).
    pub skipped: AtomicU64,
    /// Server samples sent to masters and supervisors (by the servo thread).
    pub sent: AtomicU64,
    /// Of those, datagrams the kernel refused (a full socket buffer, an unreachable peer):
    /// counted, never retried, never waited for.
    pub send_failed: AtomicU64,
    /// The servo thread's `sendmmsg` calls.
    pub send_batches: AtomicU64,
    /// Receive-thread wake-ups: from a datagram's arrival (the kernel's stamp) to its read (ns).
    pub rx_wake: teleop_core::metrics::AtomicHistogram,
    /// Server samples sent to observers.
    pub observed: AtomicU64,
    /// Refused datagrams by reason (`DecodeError::reason`), and `unknown_session`.
    pub dropped: Mutex<HashMap<&'static str, u64>>,
    /// Control connections closed because their TLS failed (no handshake, a bad record).
    pub tls_failed: AtomicU64,
    /// Control connections closed because their peers did not take what they were sent.
    pub not_reading: AtomicU64,
}

impl NetCounters {
    pub fn drop_reason(&self, reason: &'static str) {
        *self.dropped.lock().expect("counter lock").entry(reason).or_insert(0) += 1;
    }

    pub fn dropped(&self, reason: &str) -> u64 {
        self.dropped.lock().expect("counter lock").get(reason).copied().unwrap_or(0)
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

/// A session's recording, by what it hosts.
#[allow(clippy::large_enum_variant)]
pub enum SessionRecorder {
    None,
    Teleop(crate::record::RecorderThread, teleop_core::sim::SummaryBuilder),
    Task(crate::record::task::TaskRecorder),
}

impl SessionRecorder {
    pub fn send_event(&self, event: crate::record::Event) {
        match self {
            SessionRecorder::None => {}
            SessionRecorder::Teleop(r, _) => r.send_event(event),
            SessionRecorder::Task(r) => r.send_event(event),
        }
    }

    /// Closes the file with its summary (a task's says why it failed, if it did; a
    /// teleoperation session's failure is its recorded `failed` event).
    pub fn finish(self, failed: bool) -> crate::record::Result<u64> {
        match self {
            SessionRecorder::None => Ok(0),
            SessionRecorder::Teleop(r, s) => r.finish(&s.finish(None)),
            SessionRecorder::Task(r) => {
                r.finish(failed.then(|| "the servo thread stopped the session (diverged or singular)".to_string()))
            }
        }
    }
}

/// A read-only subscriber to a session's stream.
pub struct ObserverOut {
    pub id: u64,
    pub key: SessionKey,
    pub addr: SocketAddr,
}

/// One session's streaming state.
pub struct Stream {
    pub slot: usize,
    pub key: SessionKey,
    pub window: ReplayWindow,
    /// Where the master's (or the supervisor's) samples go; a master's comes with its first
    /// datagram.
    pub peer: Option<SocketAddr>,
    pub dim: u8,
    pub recorder: SessionRecorder,
    pub stats: SessionCounters,
    /// The flags of the last teleoperation tick sent (events are their changes).
    pub flags: Flags,
    /// A task's state at the last tick sent (to tell its events).
    pub task_state: TaskState,
    /// The last session tick sent (events between ticks are stamped with the next one).
    pub last_k: u64,
    /// e₁₂ at the last teleoperation tick sent (m; z zero for a planar session), for the
    /// session list (its norm taken there, not on every tick).
    pub last_e12: Option<[f64; 3]>,
    /// Round trips server → client → server (ns, the server's clock, without the client's
    /// hold), from the echo in every master sample: the net RTT, server-measured.
    pub rtt: Histogram,
    /// When it started (server clock, ns): older round-trip echoes are not this session's.
    pub created_ns: u64,
    /// The client's clock against the server's, and the delays each way, from the same echoes.
    pub clock: ClockEstimator,
    pub observers: Vec<ObserverOut>,
    /// Its ticks for local observers (teleoperation sessions of a server with the local path).
    pub ticks: Option<Ticks>,
    /// The local drivers and devices it uses.
    pub claims: Vec<Claim>,
    /// The servo thread stopped it.
    pub failed: bool,
    /// Its ticks for the live views (`--foxglove`, `--http`), with its drawing.
    pub live: Option<(std::sync::Arc<super::live::Feed>, super::live::Drawing)>,
}

/// Every running session's streaming state, by id.
pub type Registry = HashMap<u64, Stream>;
