//! A grasp run tick by tick: read the arm's joints, step the controller, hold its torques over
//! the tick while the arm, pushed by the object wherever it touches it, is integrated (RK4, a
//! few substeps: the contact is stiff). Deterministic; the controller never sees the contact.

use super::controller::{GraspController, GraspError};
use super::scenario::GraspScenario;
use nalgebra::Vector3;
use teleop_plants::integrate::{step, StepInput};
use teleop_plants::wam3::{self, DiscObject};
use teleop_plants::{ArmState, PlanarArm, StepConfig};

/// One tick as recorded. Joint quantities in the thesis' convention (q = S θ).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspTick {
    pub k: u64,
    pub t: f64,
    pub q: [f64; 3],
    pub qd: [f64; 3],
    pub q_d: [f64; 3],
    pub qd_d: [f64; 3],
    /// e₁ = q_d − q.
    pub e1: [f64; 3],
    pub tau: [f64; 3],
    pub x_ee: [f64; 2],
    pub x_d: [f64; 2],
    /// The six points in the scenario's point order (`controller.points`), as [x₁, y₁, …].
    pub points: [f64; 12],
    pub beta: [f64; 6],
    pub beta_norm: f64,
    pub y_a: f64,
    /// Per link: how deep its centre line is inside the contact radius (m, ≤ 0: free), and the
    /// normal force on it (N).
    pub depth: [f64; 3],
    pub contact_force: [f64; 3],
    pub stopped: bool,
}

/// Why a run stopped early.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum GraspRunError {
    #[error(transparent)]
    Controller(#[from] GraspError),
    #[error("the arm's simulation diverged at t = {0} s")]
    Diverged(f64),
}

#[derive(Clone)]
pub struct GraspSession {
    arm: PlanarArm<3>,
    object: DiscObject,
    controller: GraspController,
    state: ArmState<3>,
    h: f64,
    substeps: u32,
    k: u64,
    stopped_at: Option<u64>,
    settle_ticks: u64,
    max_ticks: u64,
    torque_limit: Vector3<f64>,
}

impl GraspSession {
    pub fn new(sc: &GraspScenario) -> Self {
        let a = &sc.arm;
        let arm = wam3::arm_with(a.lengths, a.masses, a.viscous);
        let theta0 = wam3::to_chain(&Vector3::from(a.q0_deg.map(f64::to_radians)));
        let h = 1.0 / sc.run.rate_hz;
        Self {
            arm,
            object: sc.object,
            controller: GraspController::new(sc.controller, arm.chain, h, &theta0),
            state: ArmState::at_rest(theta0),
            h,
            substeps: sc.run.plant_substeps,
            k: 0,
            stopped_at: None,
            settle_ticks: (sc.run.settle * sc.run.rate_hz).round() as u64,
            max_ticks: (sc.run.duration * sc.run.rate_hz).round() as u64,
            torque_limit: Vector3::from(a.torque_limit),
        }
    }

    pub fn time(&self) -> f64 {
        self.k as f64 * self.h
    }

    /// The tick the next `tick` call computes.
    pub fn tick_index(&self) -> u64 {
        self.k
    }

    /// The tick at which the stop rule fired, if it has.
    pub fn stopped_at(&self) -> Option<u64> {
        self.stopped_at
    }

    /// The run is over: its duration is up, or it has held the grasp for `settle` seconds.
    pub fn finished(&self) -> bool {
        self.k >= self.max_ticks || self.stopped_at.is_some_and(|s| self.k >= s.saturating_add(self.settle_ticks))
    }

    pub fn tick(&mut self) -> Result<GraspTick, GraspRunError> {
        let t = self.time();
        let s = self.state;
        let out = self.controller.step(&s.q, &s.qd)?;
        if !out.is_finite() {
            return Err(GraspRunError::Diverged(t));
        }
        if out.stopped && self.stopped_at.is_none() {
            self.stopped_at = Some(self.k);
        }
        let (_, contacts) = wam3::contact_torque(&self.arm, &self.object, &s.q, &s.qd);
        let lim = self.torque_limit;
        let applied = Vector3::from_fn(|i, _| out.tau[i].clamp(-lim[i], lim[i]));
        let dt = self.h / self.substeps as f64;
        let (arm, object) = (&self.arm, &self.object);
        for i in 0..self.substeps {
            let ext = |_: f64, st: &ArmState<3>| wam3::contact_torque(arm, object, &st.q, &st.qd).0;
            self.state =
                step(arm, StepConfig::default(), &self.state, t + i as f64 * dt, dt, &StepInput { tau: applied }, ext)
                    .ok_or(GraspRunError::Diverged(t))?;
        }
        let q = |v: &Vector3<f64>| -> [f64; 3] { wam3::to_thesis(v).into() };
        let mut points = [0.0; 12];
        for (i, p) in out.body.points.iter().enumerate() {
            points[2 * i] = p[0];
            points[2 * i + 1] = p[1];
        }
        let tick = GraspTick {
            k: self.k,
            t,
            q: q(&s.q),
            qd: q(&s.qd),
            q_d: q(&out.theta_d),
            qd_d: q(&out.theta_d_dot),
            e1: q(&out.e1),
            tau: q(&applied),
            x_ee: out.x_ee.into(),
            x_d: out.x_d.into(),
            points,
            beta: out.body.beta,
            beta_norm: out.beta_norm,
            y_a: out.body.y_a,
            depth: contacts.map(|c| c.depth),
            contact_force: contacts.map(|c| c.force),
            stopped: out.stopped,
        };
        self.k += 1;
        Ok(tick)
    }
}

/// What a grasp run concluded.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct GraspSummary {
    pub name: String,
    pub ticks: u64,
    pub duration_s: f64,
    /// The stop rule fired (‖β‖ ≤ η₀), at this time.
    pub stop_time_s: Option<f64>,
    pub eta0: f64,
    pub beta_norm_final: f64,
    pub beta_norm_min: f64,
    /// Deepest any link's centre line went inside the contact radius (m; ≤ 0: never touched).
    pub max_depth_m: [f64; 3],
    /// When each link first touched the object.
    pub first_contact_s: [Option<f64>; 3],
    /// max |e₁| over the run, and before any link touched (rad).
    pub max_abs_e1: f64,
    pub max_abs_e1_free: f64,
    pub max_abs_tau: [f64; 3],
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
}

impl GraspSummary {
    pub fn completed(&self) -> bool {
        self.stop_time_s.is_some() && self.error.is_none()
    }
}

impl std::fmt::Display for GraspSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mm = |d: f64| if d > 0.0 { format!("{:.1} mm", d * 1e3) } else { "none".into() };
        let at = |t: Option<f64>| t.map_or("never".to_string(), |t| format!("{t:.2} s"));
        writeln!(f, "scenario      {} ({} ticks, {:.2} s)", self.name, self.ticks, self.duration_s)?;
        writeln!(f, "stop rule     {} (‖β‖ ≤ η₀ = {} m²)", at(self.stop_time_s), self.eta0)?;
        writeln!(f, "‖β‖           final {:.4} m², min {:.4} m²", self.beta_norm_final, self.beta_norm_min)?;
        for i in 0..3 {
            writeln!(
                f,
                "link {}        first contact {}, deepest {}",
                i + 1,
                at(self.first_contact_s[i]),
                mm(self.max_depth_m[i])
            )?;
        }
        writeln!(f, "max |e1|      {:.4} rad (before any contact {:.4} rad)", self.max_abs_e1, self.max_abs_e1_free)?;
        writeln!(
            f,
            "max |τ|       {:.1} / {:.1} / {:.1} N·m",
            self.max_abs_tau[0], self.max_abs_tau[1], self.max_abs_tau[2]
        )?;
        match &self.error {
            Some(e) => writeln!(f, "verdict       stopped early: {e}"),
            None if self.stop_time_s.is_some() => writeln!(f, "verdict       grasp completed"),
            None => writeln!(f, "verdict       the stop rule never fired"),
        }
    }
}

impl GraspSummary {
    /// Nothing measured yet (the headless run and a served task's recording build it tick by
    /// tick, the same way).
    pub fn new(sc: &GraspScenario) -> Self {
        Self {
            name: sc.name.clone(),
            ticks: 0,
            duration_s: 0.0,
            stop_time_s: None,
            eta0: sc.controller.eta0,
            beta_norm_final: f64::NAN,
            beta_norm_min: f64::INFINITY,
            max_depth_m: [f64::NEG_INFINITY; 3],
            first_contact_s: [None; 3],
            max_abs_e1: 0.0,
            max_abs_e1_free: 0.0,
            max_abs_tau: [0.0; 3],
            error: None,
        }
    }

    pub fn add(&mut self, t: &GraspTick) {
        let e1 = t.e1.iter().fold(0.0f64, |a, b| a.max(b.abs()));
        self.max_abs_e1 = self.max_abs_e1.max(e1);
        if self.first_contact_s.iter().all(Option::is_none) && t.depth.iter().all(|d| *d <= 0.0) {
            self.max_abs_e1_free = self.max_abs_e1_free.max(e1);
        }
        for i in 0..3 {
            self.max_depth_m[i] = self.max_depth_m[i].max(t.depth[i]);
            self.max_abs_tau[i] = self.max_abs_tau[i].max(t.tau[i].abs());
            if t.depth[i] > 0.0 && self.first_contact_s[i].is_none() {
                self.first_contact_s[i] = Some(t.t);
            }
        }
        if t.stopped && self.stop_time_s.is_none() {
            self.stop_time_s = Some(t.t);
        }
        self.beta_norm_min = self.beta_norm_min.min(t.beta_norm);
        self.beta_norm_final = t.beta_norm;
        self.ticks += 1;
        self.duration_s = t.t;
    }
}

/// Runs a grasp scenario to its end, handing every tick to `sink` and the tick count to
/// `progress` every thousand ticks.
pub fn run(sc: &GraspScenario, mut sink: impl FnMut(&GraspTick), mut progress: impl FnMut(u64)) -> GraspSummary {
    crate::task::run::<super::task::Grasp>(sc, |t| {
        sink(t);
        if (t.k + 1) % 1000 == 0 {
            progress(t.k + 1);
        }
    })
}
