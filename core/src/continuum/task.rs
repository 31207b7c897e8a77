//! The continuum experiment as a kind of slave-side task ([`crate::task`]): served, the
//! supervisor starts and stops it and it runs the scenario's `run.controller`; headless,
//! `simulate` runs it once per controller and prints Table 3.1. Allocation-free per tick, like
//! every servo-thread session.

use super::experiment::{table, ContinuumTick, RunSummary, Which, THESIS_TABLE};
use super::scenario::ContinuumScenario;
use super::session::{ContinuumSession, Diverged};
use crate::sim::scenario::ScenarioError;
use crate::task::{Stepped, Task, TaskFrame, TaskKind};

impl Stepped for ContinuumSession {
    type Tick = ContinuumTick;
    type Error = Diverged;
    fn tick(&mut self) -> Result<ContinuumTick, Diverged> {
        ContinuumSession::tick(self)
    }
    fn tick_index(&self) -> u64 {
        ContinuumSession::tick_index(self)
    }
    fn finished(&self) -> bool {
        ContinuumSession::finished(self)
    }
    /// The experiment has no goal short of its end: completed and finished together.
    fn completed(&self) -> bool {
        ContinuumSession::finished(self)
    }
}

pub type ContinuumTask = Task<ContinuumSession>;

impl ContinuumTask {
    /// A task at rest, not running, with the scenario's `run.controller`.
    pub fn new(sc: &ContinuumScenario) -> Self {
        Task::of(ContinuumSession::new(sc, sc.run.controller))
    }
}

/// Chapter 3's joint-tracking experiment on the continuum plant (Table 3.1).
pub struct ContinuumTable;

impl TaskKind for ContinuumTable {
    const TASK: &'static str = "continuum-table";
    const WHAT: &'static str =
        "continuum robot tracking: PID vs the controller without and with its network (Table 3.1)";
    const JOINTS: u8 = 9;
    const BUILTIN: &'static [(&'static str, &'static str)] = super::scenario::BUILTIN;
    type Scenario = ContinuumScenario;
    type Session = ContinuumSession;
    type Tick = ContinuumTick;
    type Summary = RunSummary;

    fn validate(sc: &ContinuumScenario) -> Result<(), ScenarioError> {
        sc.validate()
    }
    fn name(sc: &ContinuumScenario) -> &str {
        &sc.name
    }
    fn description(sc: &ContinuumScenario) -> &str {
        &sc.description
    }
    fn rate_hz(sc: &ContinuumScenario) -> f64 {
        sc.run.rate_hz
    }
    fn set_timing(sc: &mut ContinuumScenario, rate_hz: Option<f64>, duration: Option<f64>) {
        sc.run.rate_hz = rate_hz.unwrap_or(sc.run.rate_hz);
        sc.run.duration = duration.unwrap_or(sc.run.duration);
    }
    fn session(sc: &ContinuumScenario) -> ContinuumSession {
        ContinuumSession::new(sc, sc.run.controller)
    }
    fn summary(sc: &ContinuumScenario) -> RunSummary {
        RunSummary::new(sc, sc.run.controller)
    }
    fn add(summary: &mut RunSummary, sc: &ContinuumScenario, t: &ContinuumTick) {
        summary.add(t, 1.0 / sc.run.rate_hz)
    }
    fn fail(summary: &mut RunSummary, why: String) {
        summary.failed = Some(why);
    }
    /// The experiment has no goal but its end: a run that did not fail completed.
    fn completed(_: &ContinuumScenario, summary: &RunSummary) -> bool {
        summary.failed.is_none()
    }
    /// The figures a continuum task's samples carry in their `metrics` (PROTOCOL.md): max |e₁|
    /// (cm), ‖e₁‖, ‖u‖ (psi), ‖f̂‖ (psi), ‖Ŵ‖, ‖V̂‖, then zeros; `tau` carries the delivered
    /// pressures (psi).
    fn frame(t: &ContinuumTick) -> TaskFrame {
        let metrics = [t.e1.amax(), t.e1.norm(), t.u.norm(), t.f_hat.norm(), t.w_norm, t.v_norm, 0.0, 0.0];
        TaskFrame::of(t.k, [t.q.as_slice(), t.qd.as_slice(), t.q_d.as_slice(), t.u.as_slice()], metrics)
    }

    /// Table 3.1 compares the three controllers: one run each.
    fn headless_runs(sc: &ContinuumScenario) -> Vec<(Option<&'static str>, ContinuumScenario)> {
        Which::ALL
            .iter()
            .map(|&w| {
                let mut s = sc.clone();
                s.run.controller = w;
                (Some(w.slug()), s)
            })
            .collect()
    }

    /// Table 3.1 beside the thesis', the ratios the thesis' ordering rests on, and each run's
    /// tracking and saturation.
    fn report(sc: &ContinuumScenario, runs: &[RunSummary]) -> String {
        use std::fmt::Write;
        let mut s = format!("{} — {} s at {} Hz\n\n{}\n", sc.name, sc.run.duration, sc.run.rate_hz, table(runs));
        let find = |w: Which| runs.iter().find(|r| r.controller == w);
        if let (Some(pid), Some(rise), Some(nn)) = (find(Which::Pid), find(Which::Rise), find(Which::RiseNn)) {
            let [(pid_t, _), (rise_t, _), (nn_t, _)] = THESIS_TABLE;
            let _ = writeln!(
                s,
                "ratios M_e: PID / without f̂ = {:.2} (thesis {:.2}), without / with f̂ = {:.2} (thesis {:.2})",
                pid.m_e / rise.m_e,
                pid_t / rise_t,
                rise.m_e / nn.m_e,
                rise_t / nn_t
            );
        }
        for r in runs {
            let _ = writeln!(
                s,
                "{:18} max |e₁| over the last {} s {:.3} cm; valves at a limit on {} ticks; max ‖Ŵ‖ {:.3e}, ‖V̂‖ {:.3e}, ‖f̂‖ {:.3e}{}",
                r.controller.label(),
                r.tail,
                r.e1_max_tail,
                r.saturated_ticks,
                r.w_norm_max,
                r.v_norm_max,
                r.f_hat_max,
                r.failed.as_ref().map(|f| format!("; FAILED: {f}")).unwrap_or_default()
            );
        }
        s
    }
}
