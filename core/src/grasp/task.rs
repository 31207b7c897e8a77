//! The whole-arm grasp as a kind of slave-side task ([`crate::task`]): served, the supervisor
//! starts and stops it; stopped, its simulated world is frozen. Allocation-free per tick, like
//! every servo-thread session.

use super::scenario::GraspScenario;
use super::session::{GraspRunError, GraspSession, GraspSummary, GraspTick};
use crate::sim::scenario::ScenarioError;
use crate::task::{Stepped, Task, TaskFrame, TaskKind};

impl Stepped for GraspSession {
    type Tick = GraspTick;
    type Error = GraspRunError;
    fn tick(&mut self) -> Result<GraspTick, GraspRunError> {
        GraspSession::tick(self)
    }
    fn tick_index(&self) -> u64 {
        GraspSession::tick_index(self)
    }
    fn finished(&self) -> bool {
        GraspSession::finished(self)
    }
    /// The stop rule has fired.
    fn completed(&self) -> bool {
        self.stopped_at().is_some()
    }
}

pub type GraspTask = Task<GraspSession>;

impl GraspTask {
    /// A task at its start pose, not running.
    pub fn new(sc: &GraspScenario) -> Self {
        Task::of(GraspSession::new(sc))
    }
}

/// Chapter 2's whole-arm grasp with the planar three-link WAM.
pub struct Grasp;

impl TaskKind for Grasp {
    const TASK: &'static str = "grasp";
    const WHAT: &'static str = "whole-arm grasp of a disc by a redundant three-link arm (Chapter 2)";
    const JOINTS: u8 = 3;
    const BUILTIN: &'static [(&'static str, &'static str)] = super::scenario::BUILTIN;
    type Scenario = GraspScenario;
    type Session = GraspSession;
    type Tick = GraspTick;
    type Summary = GraspSummary;

    fn validate(sc: &GraspScenario) -> Result<(), ScenarioError> {
        sc.validate()
    }
    fn name(sc: &GraspScenario) -> &str {
        &sc.name
    }
    fn description(sc: &GraspScenario) -> &str {
        &sc.description
    }
    fn rate_hz(sc: &GraspScenario) -> f64 {
        sc.run.rate_hz
    }
    fn set_timing(sc: &mut GraspScenario, rate_hz: Option<f64>, duration: Option<f64>) {
        sc.run.rate_hz = rate_hz.unwrap_or(sc.run.rate_hz);
        sc.run.duration = duration.unwrap_or(sc.run.duration);
    }
    fn session(sc: &GraspScenario) -> GraspSession {
        GraspSession::new(sc)
    }
    fn summary(sc: &GraspScenario) -> GraspSummary {
        GraspSummary::new(sc)
    }
    fn add(summary: &mut GraspSummary, _: &GraspScenario, t: &GraspTick) {
        summary.add(t)
    }
    fn fail(summary: &mut GraspSummary, why: String) {
        summary.error = Some(why);
    }
    fn completed(_: &GraspScenario, summary: &GraspSummary) -> bool {
        summary.completed()
    }
    /// The figures a grasp's task samples carry in their `metrics` (PROTOCOL.md): ‖β‖, y_a,
    /// the end effector and its desired position, the deepest link, the total contact force.
    fn frame(t: &GraspTick) -> TaskFrame {
        let deepest = t.depth.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let force: f64 = t.contact_force.iter().sum();
        let metrics = [t.beta_norm, t.y_a, t.x_ee[0], t.x_ee[1], t.x_d[0], t.x_d[1], deepest, force];
        TaskFrame::of(t.k, [&t.q, &t.qd, &t.q_d, &t.tau], metrics)
    }
}
