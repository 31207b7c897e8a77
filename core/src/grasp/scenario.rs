//! Grasp scenario files (TOML): the arm, the object, the controller's gains and the run.
//! A file is a grasp scenario when it says `task = "grasp"`; see `scenarios/grasp.toml`.

use super::controller::GraspGains;
use serde::{Deserialize, Serialize};
use teleop_plants::wam3::{self, DiscObject};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspScenario {
    /// Always "grasp".
    pub task: String,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub run: GraspRun,
    #[serde(default)]
    pub arm: GraspArm,
    #[serde(default = "GraspScenario::thesis_object")]
    pub object: DiscObject,
    #[serde(default)]
    pub controller: GraspGains,
    #[serde(default)]
    pub record: crate::sim::scenario::RecordConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GraspRun {
    pub rate_hz: f64,
    /// Longest run (s); it ends earlier, `settle` seconds after the stop rule fires.
    pub duration: f64,
    /// Seconds the run goes on after the stop rule fired (the arm holds its grasp).
    #[serde(default = "GraspRun::default_settle")]
    pub settle: f64,
    /// Plant steps per servo tick (the contact is stiff).
    #[serde(default = "GraspRun::default_substeps")]
    pub plant_substeps: u32,
}

impl GraspRun {
    fn default_settle() -> f64 {
        2.0
    }
    fn default_substeps() -> u32 {
        4
    }
}

/// The three-link arm: start pose in the thesis' convention, and its (invented) dynamics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspArm {
    pub q0_deg: [f64; 3],
    pub lengths: [f64; 3],
    pub masses: [f64; 3],
    pub viscous: [f64; 3],
    /// The actuators' torque limits (N·m): what the controller commands is clipped to them.
    pub torque_limit: [f64; 3],
}

impl Default for GraspArm {
    fn default() -> Self {
        Self {
            q0_deg: wam3::START_DEG,
            lengths: wam3::LENGTHS,
            masses: [2.5, 2.4, 0.6],
            viscous: [1.0, 0.5, 0.2],
            torque_limit: [60.0, 30.0, 10.0],
        }
    }
}

fn invalid(field: &'static str, why: impl Into<String>) -> crate::sim::scenario::ScenarioError {
    crate::sim::scenario::ScenarioError::Invalid { field, why: why.into() }
}

fn positive(field: &'static str, v: &[f64]) -> Result<(), crate::sim::scenario::ScenarioError> {
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(invalid(field, format!("must be finite and > 0, got {v:?}")))
    }
}

impl GraspScenario {
    fn thesis_object() -> DiscObject {
        DiscObject::THESIS
    }

    pub fn from_toml(text: &str) -> Result<Self, crate::sim::scenario::ScenarioError> {
        let sc: Self = toml::from_str(text)?;
        sc.validate()?;
        Ok(sc)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serializes")
    }

    pub fn validate(&self) -> Result<(), crate::sim::scenario::ScenarioError> {
        if self.task != "grasp" {
            return Err(invalid("task", format!("must be \"grasp\", got {:?}", self.task)));
        }
        let r = &self.run;
        if !(r.rate_hz.is_finite() && (100.0..=crate::sim::scenario::MAX_RATE_HZ).contains(&r.rate_hz)) {
            return Err(invalid("run.rate_hz", "must be in [100, 100000] Hz"));
        }
        if !(r.duration.is_finite() && r.duration > 0.0 && r.duration <= crate::sim::scenario::MAX_DURATION_S) {
            return Err(invalid("run.duration", "must be in (0, 3600] s"));
        }
        if !(r.settle.is_finite() && (0.0..=crate::sim::scenario::MAX_DURATION_S).contains(&r.settle)) {
            return Err(invalid("run.settle", "must be in [0, 3600] s"));
        }
        if !(1..=64).contains(&r.plant_substeps) {
            return Err(invalid("run.plant_substeps", "must be in 1..=64"));
        }
        let a = &self.arm;
        if !a.q0_deg.iter().all(|v| v.is_finite()) {
            return Err(invalid("arm.q0_deg", "must be finite"));
        }
        positive("arm.lengths", &a.lengths)?;
        positive("arm.masses", &a.masses)?;
        positive("arm.torque_limit", &a.torque_limit)?;
        // What task samples can carry (and a WAM is nowhere near).
        if a.torque_limit.iter().any(|t| *t > 1.0e3) || a.lengths.iter().any(|l| *l > 10.0) {
            return Err(invalid("arm", "torque_limit ≤ 1000 N·m and lengths ≤ 10 m"));
        }
        if !a.viscous.iter().all(|v| v.is_finite() && *v >= 0.0) {
            return Err(invalid("arm.viscous", "must be ≥ 0"));
        }
        let o = &self.object;
        positive("object.radius/stiffness", &[o.radius, o.stiffness])?;
        let finite_nonneg = |v: f64| v.is_finite() && v >= 0.0;
        if !(o.centre.iter().all(|v| v.is_finite()) && finite_nonneg(o.half_width) && finite_nonneg(o.damping)) {
            return Err(invalid("object", "centre finite, half_width and damping ≥ 0"));
        }
        let g = &self.controller;
        positive("controller.k_e", &g.k_e)?;
        positive("controller.k_s", &g.k_s)?;
        positive("controller.gamma1/gamma2", &[g.gamma1, g.gamma2].concat())?;
        positive("controller.filter_eps/kappa/r_repulsion", &[g.filter_eps, g.kappa, g.r_repulsion])?;
        // The filter is discretised by a matrix exponential of A·h: keep A·h a number it can take.
        let h = 1.0 / r.rate_hz;
        if g.kappa * h > 1.0e3 || g.filter_eps * h > 1.0e3 {
            return Err(invalid("controller.kappa/filter_eps", "kappa and filter_eps times the tick must be ≤ 1000"));
        }
        crate::sim::scenario::validate_contour(&g.field.contour)
            .map_err(|e| invalid("controller.field.contour", e.to_string()))?;
        positive("controller.sat", &g.sat)?;
        positive("controller.field (k0, eps)", &[g.field.k0, g.field.eps])?;
        let nonneg = [g.k_n, g.v_gain, g.k_m, g.eta0, g.field.c0, g.field.mu]
            .iter()
            .chain(&g.k_h)
            .chain(&g.alpha)
            .chain(&g.gamma_sgn)
            .all(|v| v.is_finite() && *v >= 0.0);
        if !nonneg {
            return Err(invalid("controller", "k_n, v_gain, k_m, eta0, c0, mu, k_h, alpha, gamma_sgn must be ≥ 0"));
        }
        if !g.centre.iter().all(|v| v.is_finite()) {
            return Err(invalid("controller.centre", "must be finite"));
        }
        Ok(())
    }

    pub fn record_path(&self) -> std::path::PathBuf {
        self.record.path_for(&self.name)
    }
}

/// The grasp scenarios shipped with the binary (also in `scenarios/`).
pub const BUILTIN: &[(&str, &str)] = &[
    ("grasp", include_str!("../../../scenarios/grasp.toml")),
    ("grasp-seed", include_str!("../../../scenarios/grasp-seed.toml")),
];

pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Whether a scenario file's text is a grasp scenario (`task = "grasp"` at the top level).
pub fn is_grasp(text: &str) -> bool {
    crate::sim::scenario::declares_task(text, "grasp")
}
