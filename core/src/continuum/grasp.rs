//! The continuum whole-arm grasp the thesis planned for OCTARM VI and never ran (§3, "Grasping
//! Experiment Description"): the planner (3.11)–(3.20) with the round object of (3.37)–(3.38),
//! fused with the RISE-type law and its network feedforward (3.25)–(3.34), on the OCTARM-like
//! plant, pushed by the object wherever it touches it (the controller never sees the contact).
//!
//! A run has two phases. **Approach**: from rest at the minimum lengths the joint law brings
//! the arm to the scenario's start pose along q_d = q_rest + (q_start − q_rest)(1 − e^{−a t})
//! (analytic derivatives; the planner's actuators need stroke both ways, and at rest they have
//! none below). **Grasp**: the planner's filter starts at rest where the approach's trajectory
//! ended, and its q_d drives the same joint law (the network keeps what it learnt). The run
//! ends `settle` seconds after the stop rule fires, or at `duration`.

use super::controller::{Controller, Desired, NnGains, RiseGains, Q};
use super::planner::{Planner, PlannerError, PlannerGains};
use crate::sim::scenario::ScenarioError;
use serde::{Deserialize, Serialize};
use teleop_plants::continuum::contact::{self, RoundObject};
use teleop_plants::continuum::kinematics::ContinuumKinematics;
use teleop_plants::continuum::{ContinuumState, Octarm, L_MAX, L_MIN};

/// A continuum grasp scenario file (`task = "continuum-grasp"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspScenario {
    /// Always "continuum-grasp".
    pub task: String,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub run: GraspRun,
    /// The start pose's nine actuator lengths (cm), within each section's stroke.
    pub start: [f64; 9],
    pub object: RoundObject,
    pub goal: GraspGoal,
    pub planner: PlannerGains,
    #[serde(default)]
    pub arm: Octarm,
    #[serde(default)]
    pub rise: RiseGains,
    #[serde(default)]
    pub nn: NnGains,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspRun {
    pub rate_hz: f64,
    /// The run's longest duration (s).
    pub duration: f64,
    /// The approach phase (s) and its rate a (1/s).
    pub approach: f64,
    pub approach_rate: f64,
    /// How long the grasp is held after the stop rule fires (s).
    pub settle: f64,
    pub plant_substeps: u32,
}

/// When a grasp counts as completed: the stop rule fired with the body along at least
/// `wrap_deg` of the object (within `gap` cm of its contact radius, [`contact::enclosure`]),
/// never having gone more than `max_depth` cm into it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspGoal {
    pub wrap_deg: f64,
    pub gap: f64,
    pub max_depth: f64,
}

fn invalid(field: &'static str, why: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid { field, why: why.into() }
}

fn all(field: &'static str, v: &[f64], ok: impl Fn(f64) -> bool, what: &str) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite() && ok(*x)) {
        Ok(())
    } else {
        Err(invalid(field, format!("every value must be finite and {what}")))
    }
}

/// The shipped scenario.
pub const BUILTIN: &str = include_str!("../../../scenarios/continuum-grasp.toml");

/// The shipped scenario by name (`continuum-grasp`).
pub fn builtin(name: &str) -> Option<&'static str> {
    (name == "continuum-grasp").then_some(BUILTIN)
}

/// Whether a file's text is a continuum grasp scenario (says `task = "continuum-grasp"`).
pub fn is_continuum_grasp(text: &str) -> bool {
    crate::sim::scenario::declares_task(text, "continuum-grasp")
}

impl GraspScenario {
    pub fn builtin() -> Self {
        Self::from_toml(BUILTIN).expect("the shipped continuum grasp scenario is valid")
    }

    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let sc: Self = toml::from_str(text)?;
        sc.validate()?;
        Ok(sc)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serializes")
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.task != "continuum-grasp" {
            return Err(invalid("task", "must be \"continuum-grasp\""));
        }
        let r = &self.run;
        if !(r.rate_hz.is_finite() && (10.0..=100_000.0).contains(&r.rate_hz)) {
            return Err(invalid("run.rate_hz", "must be in [10, 100000] Hz"));
        }
        if !(r.duration.is_finite() && r.duration > 0.0 && r.duration <= 3600.0) {
            return Err(invalid("run.duration", "must be in (0, 3600] s"));
        }
        all("run.approach/settle", &[r.approach, r.settle], |x| x >= 0.0, "≥ 0")?;
        all("run.approach_rate", &[r.approach_rate], |x| x > 0.0, "> 0")?;
        if r.plant_substeps == 0 || r.plant_substeps > 1000 {
            return Err(invalid("run.plant_substeps", "must be in 1..=1000"));
        }
        for (j, l) in self.start.iter().enumerate() {
            let s = teleop_plants::continuum::section(j);
            if !(l.is_finite() && (L_MIN[s]..=L_MAX[s]).contains(l)) {
                return Err(invalid("start", format!("actuator {} must be in [{}, {}] cm", j + 1, L_MIN[s], L_MAX[s])));
            }
        }
        self.object.validate().map_err(|why| invalid("object", why))?;
        let g = &self.goal;
        all("goal.wrap_deg", &[g.wrap_deg], |x| (0.0..=360.0).contains(&x), "in [0, 360]")?;
        all("goal.gap/max_depth", &[g.gap, g.max_depth], |x| x >= 0.0, "≥ 0")?;
        let p = &self.planner;
        all("planner.centre", &p.centre, |_| true, "")?;
        all(
            "planner.r_repulsion/filter_eps/kappa/sat",
            &[p.r_repulsion, p.filter_eps, p.kappa, p.sat],
            |x| x > 0.0,
            "> 0",
        )?;
        all("planner.k_e", &p.k_e, |x| x > 0.0, "> 0")?;
        all("planner.k_n/v_gain/k_m/eta0", &[p.k_n, p.v_gain, p.k_m, p.eta0], |x| x >= 0.0, "≥ 0")?;
        all("planner.k_h/alpha", &[p.k_h, p.alpha].concat(), |x| x >= 0.0, "≥ 0")?;
        all("planner.stroke_margin", &[p.stroke_margin], |x| (0.0..0.25).contains(&x), "in [0, 0.25)")?;
        let f = &p.field;
        all("planner.field", &[f.k0, f.eps, f.c0, f.mu], |x| x >= 0.0, "≥ 0")?;
        if p.kappa * 1.0 / r.rate_hz > 50.0 {
            return Err(invalid("planner.kappa", "κ·h must stay below 50 (the filter's discretisation)"));
        }
        all("rise.ks/beta", &[self.rise.ks, self.rise.beta].concat(), |x| x >= 0.0, "≥ 0")?;
        all("rise.lambda1/lambda2", &[self.rise.lambda1, self.rise.lambda2], |x| x > 0.0, "> 0")?;
        let n = &self.nn;
        all("nn.gamma1/gamma2/alpha_w/alpha_v", &[n.gamma1, n.gamma2, n.alpha_w, n.alpha_v], |x| x >= 0.0, "≥ 0")?;
        all("nn.eps/sat", &[n.eps, n.sat], |x| x > 0.0, "> 0")
    }
}

/// One tick of a grasp run, for the summary, the recording and the plots.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspTick {
    pub k: u64,
    pub t: f64,
    /// false during the approach.
    pub grasping: bool,
    pub q: Q,
    pub qd: Q,
    pub q_d: Q,
    pub e1: Q,
    /// The pressures the valves delivered (psi).
    pub u: Q,
    pub w_norm: f64,
    /// End effector and X_d in the grasp plane (cm).
    pub x_ee: [f64; 2],
    pub x_d: [f64; 2],
    /// The six points of (3.37), [y₁, z₁, …] (cm), and their β (cm²).
    pub points: [f64; 12],
    pub beta: [f64; 6],
    pub beta_norm: f64,
    pub y_a: f64,
    /// The deepest backbone sample inside the contact radius (cm; ≤ 0: clear by that much),
    /// the samples touching, how far the body wraps round the object within the goal's gap
    /// (rad, [`contact::enclosure`]) and the total normal force (psi·cm²).
    pub depth: f64,
    pub touching: u32,
    pub wrap: f64,
    pub contact_force: f64,
    /// Out of the grasp plane: the largest |x| of the six points (cm).
    pub out_of_plane: f64,
    pub saturated: u32,
    pub stopped: bool,
    /// The valves limited at least one commanded pressure (to 0 or 130 psi).
    pub limited: bool,
}

/// What a grasp run did.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct GraspSummary {
    pub duration: f64,
    /// When the stop rule fired (s), and the wrap, the samples touching and ‖β‖ at the end.
    pub stopped_at: Option<f64>,
    pub wrap_deg: f64,
    pub touching: u32,
    pub beta_norm: f64,
    /// When the arm first touched the object (s).
    pub first_contact: Option<f64>,
    /// The deepest penetration of the contact radius over the run (cm).
    pub max_depth: f64,
    /// Largest |e₁| component during the approach and the grasp (cm).
    pub e1_max_approach: f64,
    pub e1_max_grasp: f64,
    /// Largest |x| of a point out of the grasp plane (cm).
    pub out_of_plane_max: f64,
    pub w_norm_max: f64,
    /// Ticks at which a valve was at a limit, and at which sat(U) clipped.
    pub limited_ticks: u64,
    pub saturated_ticks: u64,
    /// Why the run stopped early, if it did.
    pub failed: Option<String>,
}

impl GraspSummary {
    /// Adds one tick (the served task's recorder rebuilds the summary from the ticks).
    pub fn add(&mut self, t: &GraspTick) {
        self.duration = t.t;
        if t.stopped && self.stopped_at.is_none() {
            self.stopped_at = Some(t.t);
        }
        if t.touching > 0 && self.first_contact.is_none() {
            self.first_contact = Some(t.t);
        }
        (self.wrap_deg, self.touching, self.beta_norm) = (t.wrap.to_degrees(), t.touching, t.beta_norm);
        self.max_depth = if t.k == 0 { t.depth } else { self.max_depth.max(t.depth) };
        let e1 = t.e1.amax();
        if t.grasping {
            self.e1_max_grasp = self.e1_max_grasp.max(e1);
        } else {
            self.e1_max_approach = self.e1_max_approach.max(e1);
        }
        self.out_of_plane_max = self.out_of_plane_max.max(t.out_of_plane);
        self.w_norm_max = self.w_norm_max.max(t.w_norm);
        self.limited_ticks += u64::from(t.limited);
        self.saturated_ticks += u64::from(t.saturated > 0);
    }

    /// Whether the grasp completed ([`GraspGoal`]).
    pub fn completed(&self, goal: &GraspGoal) -> bool {
        self.failed.is_none()
            && self.stopped_at.is_some()
            && self.wrap_deg >= goal.wrap_deg
            && self.max_depth <= goal.max_depth
    }
}

impl std::fmt::Display for GraspSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let at = |v: Option<f64>| v.map_or("never".to_string(), |t| format!("at {t:.2} s"));
        writeln!(f, "stop rule     {}", at(self.stopped_at))?;
        writeln!(f, "first contact {}", at(self.first_contact))?;
        writeln!(
            f,
            "at the end    along {:.0}° of the object, {} samples touching, ‖β‖ = {:.1} cm²",
            self.wrap_deg, self.touching, self.beta_norm
        )?;
        writeln!(f, "deepest       {:.2} cm into the contact radius", self.max_depth)?;
        writeln!(f, "max |e1|      {:.3} cm approaching, {:.3} cm grasping", self.e1_max_approach, self.e1_max_grasp)?;
        writeln!(f, "planarity     {:.1e} cm out of the grasp plane at most", self.out_of_plane_max)?;
        writeln!(f, "network       ‖W‖ ≤ {:.2}", self.w_norm_max)?;
        write!(
            f,
            "limits        valves at a limit {} ticks, sat(U) clipping {} ticks",
            self.limited_ticks, self.saturated_ticks
        )?;
        if let Some(why) = &self.failed {
            write!(f, "\nfailed        {why}")?;
        }
        Ok(())
    }
}

/// Why a run stopped early.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum GraspRunError {
    #[error(transparent)]
    Planner(#[from] PlannerError),
    #[error("the plant diverged at {0:.3} s")]
    Diverged(f64),
}

/// A grasp run tick by tick: what the headless run loops over and a served task steps.
#[derive(Clone, Debug)]
pub struct GraspSession {
    sc: GraspScenario,
    kin: ContinuumKinematics,
    ctl: Controller,
    planner: Option<Planner>,
    state: ContinuumState,
    k: u64,
    h: f64,
    approach_ticks: u64,
    max_ticks: u64,
    settle_ticks: u64,
    stopped_at: Option<u64>,
    summary: GraspSummary,
}

impl GraspSession {
    pub fn new(sc: &GraspScenario) -> Self {
        let h = 1.0 / sc.run.rate_hz;
        Self {
            sc: sc.clone(),
            kin: ContinuumKinematics::octarm(),
            ctl: Controller::rise(sc.rise, Some(sc.nn)),
            planner: None,
            state: ContinuumState { q: Octarm::rest(), qd: Q::zeros() },
            k: 0,
            h,
            approach_ticks: (sc.run.approach * sc.run.rate_hz).round() as u64,
            max_ticks: (sc.run.duration * sc.run.rate_hz).round() as u64,
            settle_ticks: (sc.run.settle * sc.run.rate_hz).round() as u64,
            stopped_at: None,
            summary: GraspSummary::default(),
        }
    }

    pub fn tick_index(&self) -> u64 {
        self.k
    }

    pub fn finished(&self) -> bool {
        self.k >= self.max_ticks || self.stopped_at.is_some_and(|s| self.k >= s.saturating_add(self.settle_ticks))
    }

    pub fn summary(&self) -> &GraspSummary {
        &self.summary
    }

    /// The approach's desired trajectory at `t` (analytic).
    fn approach(&self, t: f64) -> Desired {
        let a = self.sc.run.approach_rate;
        let span = Q::from(self.sc.start) - Octarm::rest();
        let e = (-a * t).exp();
        Desired {
            q: Octarm::rest() + span * (1.0 - e),
            qd: span * (a * e),
            qdd: span * (-a * a * e),
            qddd: span * (a * a * a * e),
        }
    }

    pub fn tick(&mut self) -> Result<GraspTick, GraspRunError> {
        let (h, t) = (self.h, self.k as f64 * self.h);
        let s = self.state;
        let grasping = self.k >= self.approach_ticks;
        if grasping && self.planner.is_none() {
            let q0 = self.approach(t).q;
            self.planner = Some(Planner::new(self.sc.planner, self.kin, h, &q0));
        }
        let (d, plan) = match self.planner.as_mut() {
            Some(p) => {
                let out = p.step(&s.q).inspect_err(|e| self.summary.failed = Some(e.to_string()))?;
                (out.desired, Some(out))
            }
            None => (self.approach(t), None),
        };
        let c = self.ctl.step(&d, &s.q, &s.qd, h);
        let u = Octarm::applied(&c.u);
        let touch = contact::contact(&self.kin, &self.sc.object, &s);
        let body = plan.map_or_else(|| super::planner::body(&self.kin, &self.sc.planner, &s.q), |p| p.body);
        let q_m = s.q * 0.01;
        let out_of_plane = self.kin.points(&q_m).iter().map(|p| (p[0] * 100.0).abs()).fold(0.0, f64::max);
        let mut points = [0.0; 12];
        for (i, p) in body.points.iter().enumerate() {
            (points[2 * i], points[2 * i + 1]) = (p[0], p[1]);
        }
        let beta_norm = body.beta.iter().map(|x| x * x).sum::<f64>().sqrt();
        let stopped = plan.is_some_and(|p| p.stopped);
        if stopped && self.stopped_at.is_none() {
            self.stopped_at = Some(self.k);
        }
        let x_ee = [points[10], points[11]];
        let tick = GraspTick {
            k: self.k,
            t,
            grasping,
            q: s.q,
            qd: s.qd,
            q_d: d.q,
            e1: c.e1,
            u,
            w_norm: self.ctl.network().map_or(0.0, |n| n.w.norm()),
            x_ee,
            x_d: plan.map_or(x_ee, |p| p.x_d.into()),
            points,
            beta: body.beta,
            beta_norm,
            y_a: body.y_a,
            depth: touch.depth,
            touching: touch.touching as u32,
            wrap: contact::enclosure(&self.kin, &self.sc.object, &s.q, self.sc.goal.gap),
            contact_force: touch.total_normal,
            out_of_plane,
            saturated: plan.map_or(0, |p| p.saturated as u32),
            stopped,
            limited: u != c.u,
        };
        self.summary.add(&tick);
        let dt = h / self.sc.run.plant_substeps as f64;
        let (kin, object, arm) = (&self.kin, &self.sc.object, &self.sc.arm);
        for i in 0..self.sc.run.plant_substeps {
            let ext = |st: &ContinuumState| contact::contact(kin, object, st).force;
            match arm.step_with(&self.state, &u, dt, ext) {
                Some(next) => self.state = next,
                None => {
                    let at = t + i as f64 * dt;
                    self.summary.failed = Some(GraspRunError::Diverged(at).to_string());
                    return Err(GraspRunError::Diverged(at));
                }
            }
        }
        self.k += 1;
        Ok(tick)
    }
}

/// Runs the scenario to its end; `sink` sees every tick.
pub fn run(sc: &GraspScenario, sink: impl FnMut(&GraspTick)) -> GraspSummary {
    crate::task::run::<ContinuumGrasp>(sc, sink)
}

/// Chapter 3's whole-arm grasp with the continuum robot, as a kind of slave-side task.
pub struct ContinuumGrasp;

impl crate::task::TaskKind for ContinuumGrasp {
    const TASK: &'static str = "continuum-grasp";
    const WHAT: &'static str = "whole-arm grasp of a disc by the continuum robot (Chapter 3)";
    const JOINTS: u8 = 9;
    const BUILTIN: &'static [(&'static str, &'static str)] = &[("continuum-grasp", BUILTIN)];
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
    fn summary(_: &GraspScenario) -> GraspSummary {
        GraspSummary::default()
    }
    fn add(summary: &mut GraspSummary, _: &GraspScenario, t: &GraspTick) {
        summary.add(t)
    }
    fn fail(summary: &mut GraspSummary, why: String) {
        summary.failed = Some(why);
    }
    fn completed(sc: &GraspScenario, summary: &GraspSummary) -> bool {
        summary.completed(&sc.goal)
    }
    fn frame(t: &GraspTick) -> crate::task::TaskFrame {
        let joints = [t.q.as_slice(), t.qd.as_slice(), t.q_d.as_slice(), t.u.as_slice()];
        crate::task::TaskFrame::of(t.k, joints, metrics(t))
    }
    fn report(sc: &GraspScenario, runs: &[GraspSummary]) -> String {
        let done = |r: &GraspSummary| if r.completed(&sc.goal) { "yes" } else { "no" };
        let head = format!("{}: {}\n", sc.name, sc.description);
        runs.iter().fold(head, |s, r| s + &format!("{r}\ncompleted     {}\n", done(r)))
    }
}

impl crate::task::Stepped for GraspSession {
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
    /// Completed once the run is over and met the scenario's goal.
    fn completed(&self) -> bool {
        GraspSession::finished(self) && self.summary.completed(&self.sc.goal)
    }
}

/// The grasp as a slave-side task of a served session ([`crate::task`]).
pub type GraspTask = crate::task::Task<GraspSession>;

impl GraspTask {
    /// A task at rest, not running.
    pub fn new(sc: &GraspScenario) -> Self {
        crate::task::Task::of(GraspSession::new(sc))
    }
}

/// The figures a continuum grasp's task samples carry in their `metrics` (PROTOCOL.md): ‖β‖
/// (cm²), the deepest sample (cm), how far the body lies along the object (deg), the samples
/// touching, max |e₁| (cm), ‖Ŵ‖, the stop rule (1 once fired), then a zero.
pub fn metrics(t: &GraspTick) -> [f64; teleop_protocol::stream::TASK_METRICS] {
    [
        t.beta_norm,
        t.depth,
        t.wrap.to_degrees(),
        f64::from(t.touching),
        t.e1.amax(),
        t.w_norm,
        f64::from(u8::from(t.stopped)),
        0.0,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_scenarios_are_refused_with_the_field_named() {
        let sc = GraspScenario::builtin();
        assert_eq!(GraspScenario::from_toml(&sc.to_toml()).unwrap(), sc, "round trip");
        let refused = |edit: &dyn Fn(&mut GraspScenario)| {
            let mut bad = sc.clone();
            edit(&mut bad);
            match bad.validate() {
                Err(ScenarioError::Invalid { field, .. }) => field,
                other => panic!("accepted: {other:?}"),
            }
        };
        assert_eq!(refused(&|s| s.start[4] = 40.0), "start");
        assert_eq!(refused(&|s| s.goal.wrap_deg = 400.0), "goal.wrap_deg");
        assert_eq!(refused(&|s| s.object.samples = 0), "object");
        assert_eq!(refused(&|s| s.planner.k_e[1] = f64::NAN), "planner.k_e");
        assert_eq!(refused(&|s| s.planner.stroke_margin = 0.3), "planner.stroke_margin");
        assert_eq!(refused(&|s| s.run.rate_hz = 5.0), "run.rate_hz");
        assert_eq!(refused(&|s| s.task = "grasp".into()), "task");
        let unknown = BUILTIN.replace("[goal]", "[goal]\nsqueeze = 1.0");
        assert!(matches!(GraspScenario::from_toml(&unknown), Err(ScenarioError::Parse(_))));
        assert!(is_continuum_grasp(BUILTIN) && !is_continuum_grasp("task = \"grasp\""));
    }
}
