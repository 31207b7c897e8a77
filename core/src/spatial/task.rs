//! A 3-D teleoperation session as a kind of task ([`crate::task`]): `simulate` runs it
//! headless, a served session hosts it on the servo thread (started and stopped by its
//! supervisor), and the server records and draws it. Its master is simulated (the scenario's
//! operator on the desktop device's model). Joined as a master instead, the same scenario is
//! served to the client ([`super::remote`]), recorded and drawn as this kind is.

use super::scenario::{Scenario3, BUILTIN};
use super::session::{Session3, Tick3};
use super::summary::Summary3;
use crate::sim::scenario::ScenarioError;
use crate::sim::SimError;
use crate::task::{Stepped, TaskFrame, TaskKind};

impl Stepped for Session3 {
    type Tick = Tick3;
    type Error = SimError;
    fn tick(&mut self) -> Result<Tick3, SimError> {
        Session3::tick(self)
    }
    fn tick_index(&self) -> u64 {
        Session3::tick_index(self)
    }
    fn finished(&self) -> bool {
        Session3::finished(self)
    }
    /// A teleoperation run has no goal but its end.
    fn completed(&self) -> bool {
        Session3::finished(self)
    }
}

/// The Chapter 4 laws in three dimensions.
pub struct Teleop3;

impl TaskKind for Teleop3 {
    const TASK: &'static str = "teleop-3d";
    const WHAT: &'static str =
        "MIF/UMIF teleoperation in 3-D: a 3-DOF desktop device as master, the 4-DOF WAM as slave (Chapter 4, n = 3)";
    const JOINTS: u8 = 4;
    const BUILTIN: &'static [(&'static str, &'static str)] = BUILTIN;
    type Scenario = Scenario3;
    type Session = Session3;
    type Tick = Tick3;
    type Summary = Summary3;

    fn validate(sc: &Scenario3) -> Result<(), ScenarioError> {
        sc.validate()
    }
    fn name(sc: &Scenario3) -> &str {
        &sc.name
    }
    fn description(sc: &Scenario3) -> &str {
        &sc.description
    }
    fn rate_hz(sc: &Scenario3) -> f64 {
        sc.run.rate_hz
    }
    fn set_timing(sc: &mut Scenario3, rate_hz: Option<f64>, duration: Option<f64>) {
        sc.run.rate_hz = rate_hz.unwrap_or(sc.run.rate_hz);
        sc.run.duration = duration.unwrap_or(sc.run.duration);
    }
    fn session(sc: &Scenario3) -> Session3 {
        // Validation refuses a start pose at a singularity, the one way `new` fails.
        Session3::new(sc).expect("a validated 3-D scenario starts away from singularities")
    }
    fn summary(sc: &Scenario3) -> Summary3 {
        Summary3::new(sc)
    }
    fn add(summary: &mut Summary3, sc: &Scenario3, t: &Tick3) {
        summary.add(sc, t)
    }
    fn fail(summary: &mut Summary3, why: String) {
        summary.error = Some(why);
    }
    fn completed(_: &Scenario3, summary: &Summary3) -> bool {
        summary.completed()
    }
    /// Task samples carry the slave's joints, and as metrics ‖e₁₁‖, ‖e₁₂‖, the slave's tool
    /// position, P(t) and ‖F_E‖ (PROTOCOL.md).
    fn frame(t: &Tick3) -> TaskFrame {
        let norm = |v: [f64; 3]| nalgebra::Vector3::from(v).norm();
        let metrics = [norm(t.e11), norm(t.e12), t.x_s[0], t.x_s[1], t.x_s[2], t.passivity, norm(t.f_e), t.depth];
        let mut q_d = [0.0; 4];
        q_d[..3].copy_from_slice(&t.q_m);
        TaskFrame::of(t.k, [&t.q_s, &t.qd_s, &q_d, &t.tau_s], metrics)
    }
}
