//! The grasp as a slave-side task of a served session (supervisory mode): the supervisor
//! starts and stops it; stopped, its simulated world is frozen. Allocation-free per tick, like
//! every servo-thread session.

use super::scenario::GraspScenario;
use super::session::{GraspRunError, GraspSession, GraspTick};
use teleop_protocol::TaskState;

#[derive(Clone)]
pub struct GraspTask {
    session: GraspSession,
    running: bool,
    last: Option<GraspTick>,
}

impl GraspTask {
    /// A task at its start pose, not running.
    pub fn new(sc: &GraspScenario) -> Self {
        Self { session: GraspSession::new(sc), running: false, last: None }
    }

    /// Starts or stops it; returns the task tick the change applies from.
    pub fn set_running(&mut self, on: bool) -> u64 {
        self.running = on;
        self.session.tick_index()
    }

    pub fn state(&self) -> TaskState {
        TaskState {
            running: self.running && !self.session.finished(),
            completed: self.session.stopped_at().is_some(),
            finished: self.session.finished(),
        }
    }

    /// One servo tick: a new task tick while running (`true`), else the last one again
    /// (`false`; none before the first start).
    pub fn tick(&mut self) -> Result<Option<(GraspTick, bool)>, GraspRunError> {
        if self.running && !self.session.finished() {
            let t = self.session.tick()?;
            self.last = Some(t);
            return Ok(Some((t, true)));
        }
        Ok(self.last.map(|t| (t, false)))
    }
}

/// The figures a grasp's task samples carry in their `metrics` (PROTOCOL.md).
pub fn metrics(t: &GraspTick) -> [f64; teleop_protocol::stream::TASK_METRICS] {
    let deepest = t.depth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let force: f64 = t.contact_force.iter().sum();
    [t.beta_norm, t.y_a, t.x_ee[0], t.x_ee[1], t.x_d[0], t.x_d[1], deepest, force]
}
