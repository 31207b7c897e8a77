//! MCAP recording of sessions: every tick on one topic, in a `ros2msg` schema with CDR
//! payloads, so that Foxglove and the Python `mcap` + `mcap-ros2-support` readers decode it.
//!
//! (The writer and reader are being built; the types below are the agreed interface.)

use crate::sim::{Scenario, Tick};

/// A recording read back: the scenario it was made from (stored as MCAP metadata), the
/// summary JSON (metadata), and every tick.
#[derive(Clone, Debug, Default)]
pub struct Recording {
    pub scenario: Option<Scenario>,
    pub summary_json: Option<String>,
    pub ticks: Vec<Tick>,
}

/// The topic every tick is published on.
pub const TICK_TOPIC: &str = "/teleop/tick";

/// Writes recordings on its own thread (interface; implementation pending).
pub struct RecorderThread {
    _private: (),
}

impl RecorderThread {
    pub fn spawn(_path: &std::path::Path, _scenario: &Scenario) -> anyhow::Result<Self> {
        anyhow::bail!("recording is not implemented yet")
    }

    /// Queues a tick; blocks when the queue is full (a headless run never drops ticks).
    pub fn send(&self, _tick: Tick) {}

    /// Flushes, writes the summary metadata and returns the number of ticks written.
    pub fn finish(self, _summary: &crate::sim::Summary) -> anyhow::Result<u64> {
        anyhow::bail!("recording is not implemented yet")
    }
}

pub fn read(_path: &std::path::Path) -> anyhow::Result<Recording> {
    anyhow::bail!("reading recordings is not implemented yet")
}
