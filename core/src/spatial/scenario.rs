//! 3-D teleoperation scenario files (TOML): a spatial master and slave, the law in n = 3, a
//! spatial assist field, the operator and the slave's virtual environment. A file is one when
//! it says `task = "teleop-3d"`; see `scenarios/umif-3d-circle.toml`.

use crate::laws::{SpatialContour, SpatialField};
use crate::sim::scenario::{RecordConfig, ScenarioError, MAX_DURATION_S, MAX_RATE_HZ};
use serde::{Deserialize, Serialize};
use teleop_plants::spatial::environment::Environment3;
use teleop_plants::spatial::operator::Operator3;
use teleop_plants::{CoulombModel, Integrator};

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario3 {
    /// Always "teleop-3d".
    pub task: String,
    pub name: String,
    #[serde(default)]
    pub description: String,
    pub run: Run3,
    pub law: Law3Config,
    pub field: SpatialField,
    #[serde(default = "Arm3Config::default_master")]
    pub master: Arm3Config,
    #[serde(default = "Arm3Config::default_slave")]
    pub slave: Arm3Config,
    #[serde(default)]
    pub operator: Operator3,
    #[serde(default)]
    pub environment: Environment3,
    #[serde(default)]
    pub record: RecordConfig,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Run3 {
    pub duration: f64,
    pub rate_hz: f64,
    /// The final window (s) the summary's tail figures cover.
    #[serde(default = "Run3::default_tail")]
    pub tail: f64,
    #[serde(default)]
    pub integrator: Integrator,
    #[serde(default)]
    pub coulomb: CoulombModel,
    #[serde(default = "Run3::default_substeps")]
    pub plant_substeps: u32,
}

impl Run3 {
    fn default_tail() -> f64 {
        5.0
    }
    fn default_substeps() -> u32 {
        1
    }
    pub fn step_config(&self) -> teleop_plants::StepConfig {
        teleop_plants::StepConfig { integrator: self.integrator, coulomb: self.coulomb }
    }
}

/// The law in n = 3: diagonals of 3 (MIF) or 2n = 6 (UMIF) entries.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Law3Config {
    /// (4.26), (4.34) with the target (4.20)–(4.21).
    Mif { assist: bool, ks: f64, beta: f64, alpha1: f64, alpha2: f64, m_t: [f64; 3], b_t: [f64; 3], k_t: [f64; 3] },
    /// (4.54), (4.57), (4.61) with the target (4.48)–(4.49).
    Umif { assist: bool, ks: f64, beta: f64, alpha: f64, m_t: [f64; 6], b_t: [f64; 6], k_t: [f64; 6] },
}

impl Law3Config {
    /// Whether the assist (γ = 1) is on.
    pub fn assist(&self) -> bool {
        match *self {
            Law3Config::Mif { assist, .. } | Law3Config::Umif { assist, .. } => assist,
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            Law3Config::Mif { .. } => "MIF",
            Law3Config::Umif { .. } => "UMIF",
        }
    }
}

/// The spatial models a 3-D session can use (`plants/models/`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpatialModel {
    /// The 4-DOF Barrett WAM (the slave).
    Wam4,
    /// The 3-DOF desktop haptic device (the master).
    Touch3,
}

impl SpatialModel {
    pub fn joints(self) -> usize {
        match self {
            SpatialModel::Wam4 => 4,
            SpatialModel::Touch3 => 3,
        }
    }
}

/// A null-space posture term for a redundant slave: τ₀ = −K_p (q − q₀) − K_d q̇, projected
/// by (I − Jᵀ J̄ᵀ) so that it moves the joints and never the tool (see docs/DESIGN.md).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Posture {
    /// N·m/rad
    pub stiffness: f64,
    /// N·m·s/rad
    pub damping: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Arm3Config {
    pub model: SpatialModel,
    /// Where the arm's base sits in the task frame (m): both tools are compared in one frame,
    /// and the desk device's workspace is not the WAM's.
    #[serde(default)]
    pub base: [f64; 3],
    /// Start pose (degrees), one per joint.
    pub q0_deg: Vec<f64>,
    /// Viscous friction per joint (N·m·s/rad); none if absent.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub viscous: Vec<f64>,
    /// Coulomb friction per joint (N·m); none if absent.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub coulomb: Vec<f64>,
    /// The arm's own controller compensates its weight exactly, as Barrett's WAM driver and a
    /// desk device's counterbalance do: the law then moves an arm without gravity (the chain
    /// simulated and modelled with g = 0). Off (the default), gravity acts and only a law with a
    /// model (UMIF's N_x) accounts for it.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub gravity_compensation: bool,
    /// Redundant arms only: the null-space posture term (none if absent: the self-motion is
    /// then free, and gravity's share of it unresisted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub posture: Option<Posture>,
}

impl Arm3Config {
    fn default_master() -> Self {
        Self {
            model: SpatialModel::Touch3,
            base: [0.475, 0.0, 0.037],
            q0_deg: vec![0.0, 40.0, -70.0],
            viscous: vec![],
            coulomb: vec![],
            gravity_compensation: false,
            posture: None,
        }
    }
    fn default_slave() -> Self {
        Self {
            model: SpatialModel::Wam4,
            base: [0.0; 3],
            q0_deg: vec![0.0, 40.0, 0.0, 90.0],
            viscous: vec![],
            coulomb: vec![],
            gravity_compensation: false,
            posture: Some(Posture { stiffness: 10.0, damping: 2.0 }),
        }
    }

    /// The start pose (rad) as an N-vector (validated to have N entries).
    pub fn q0<const N: usize>(&self) -> nalgebra::SVector<f64, N> {
        nalgebra::SVector::from_fn(|i, _| self.q0_deg.get(i).copied().unwrap_or(0.0).to_radians())
    }

    /// The model as a chain, with this configuration's friction (N: the model's joints, as
    /// validation checks).
    pub fn chain<const N: usize>(&self) -> teleop_plants::spatial::SpatialChain<N> {
        use teleop_plants::spatial::models as m;
        let (urdf, tip) = match self.model {
            SpatialModel::Wam4 => (m::WAM4_URDF, m::WAM4_TIP),
            SpatialModel::Touch3 => (m::TOUCH3_URDF, m::TOUCH3_TIP),
        };
        let mut chain = teleop_plants::spatial::chain_from_urdf::<N>(urdf, tip, m::GRAVITY)
            .expect("a shipped model with the joint count validation checked")
            .chain;
        if self.gravity_compensation {
            chain.gravity = nalgebra::Vector3::zeros();
        }
        for i in 0..N {
            chain.friction.viscous[i] = self.viscous.get(i).copied().unwrap_or(0.0);
            chain.friction.coulomb[i] = self.coulomb.get(i).copied().unwrap_or(0.0);
        }
        chain
    }

    fn validate(&self, side: &'static str, joints: usize) -> Result<(), ScenarioError> {
        let named = |what: &str, why: String| ScenarioError::Named(format!("{side}.{what}: {why}"));
        if self.model.joints() != joints {
            return Err(named(
                "model",
                format!("a 3-D session's {side} has {joints} joints; {:?} has {}", self.model, self.model.joints()),
            ));
        }
        for (what, v) in [("q0_deg", &self.q0_deg), ("viscous", &self.viscous), ("coulomb", &self.coulomb)] {
            let optional = what != "q0_deg";
            if !(v.len() == joints || optional && v.is_empty()) {
                return Err(named(what, format!("needs {joints} entries, one per joint (got {})", v.len())));
            }
            if v.iter().any(|x| !x.is_finite()) || optional && v.iter().any(|x| *x < 0.0) {
                return Err(named(what, "every entry must be finite (and friction ≥ 0)".into()));
            }
        }
        if self.base.iter().any(|x| !x.is_finite()) {
            return Err(named("base", "must be finite".into()));
        }
        if let Some(p) = self.posture {
            if !(p.stiffness.is_finite() && p.damping.is_finite() && p.stiffness >= 0.0 && p.damping >= 0.0) {
                return Err(named("posture", "stiffness and damping must be finite and ≥ 0".into()));
            }
        }
        Ok(())
    }
}

/// Built-in 3-D scenarios (also in `scenarios/`).
pub const BUILTIN: &[(&str, &str)] = &[
    ("umif-3d-circle", include_str!("../../../scenarios/umif-3d-circle.toml")),
    ("mif-3d-surface", include_str!("../../../scenarios/mif-3d-surface.toml")),
    ("trainee-3d", include_str!("../../../scenarios/trainee-3d.toml")),
];

impl Scenario3 {
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let sc: Self = toml::from_str(text)?;
        sc.validate()?;
        Ok(sc)
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        let named = |s: String| ScenarioError::Named(s);
        if self.task != "teleop-3d" {
            return Err(named(format!("task: must be \"teleop-3d\" (got {:?})", self.task)));
        }
        let r = &self.run;
        if !(r.duration.is_finite() && r.duration > 0.0 && r.duration <= MAX_DURATION_S) {
            return Err(named(format!("run.duration: must be in (0, {MAX_DURATION_S}] s, got {}", r.duration)));
        }
        if !(r.rate_hz.is_finite() && (10.0..=MAX_RATE_HZ).contains(&r.rate_hz)) {
            return Err(named(format!("run.rate_hz: must be in [10, {MAX_RATE_HZ}] Hz, got {}", r.rate_hz)));
        }
        if !(r.tail.is_finite() && r.tail > 0.0) {
            return Err(named(format!("run.tail: must be > 0 s, got {}", r.tail)));
        }
        if r.plant_substeps == 0 || r.plant_substeps > 1000 {
            return Err(named("run.plant_substeps: must be in 1..=1000".into()));
        }
        let positive = |what: &str, v: &[f64]| {
            if v.iter().all(|x| x.is_finite() && *x > 0.0) {
                Ok(())
            } else {
                Err(named(format!("law.{what}: every entry must be finite and > 0")))
            }
        };
        match &self.law {
            Law3Config::Mif { ks, beta, alpha1, alpha2, m_t, b_t, k_t, .. } => {
                positive("ks/beta/alpha1/alpha2", &[*ks, *beta, *alpha1, *alpha2])?;
                positive("m_t", m_t)?;
                positive("b_t", b_t)?;
                positive("k_t", k_t)?;
            }
            Law3Config::Umif { ks, beta, alpha, m_t, b_t, k_t, .. } => {
                positive("ks/beta/alpha", &[*ks, *beta, *alpha])?;
                positive("m_t", m_t)?;
                positive("b_t", b_t)?;
                positive("k_t", k_t)?;
            }
        }
        self.field.validate().map_err(named)?;
        self.master.validate("master", 3)?;
        self.slave.validate("slave", 4)?;
        use teleop_plants::spatial::task::SINGULAR_SIGMA;
        use teleop_plants::spatial::SpatialTaskModel;
        use teleop_plants::ArmState;
        if SpatialTaskModel::of(&self.master.chain::<3>(), &ArmState::at_rest(self.master.q0::<3>())).is_none() {
            return Err(named(format!(
                "master.q0_deg: the start pose is at (or within {SINGULAR_SIGMA} of) a singularity"
            )));
        }
        if SpatialTaskModel::of(&self.slave.chain::<4>(), &ArmState::at_rest(self.slave.q0::<4>())).is_none() {
            return Err(named(format!(
                "slave.q0_deg: the start pose is at (or within {SINGULAR_SIGMA} of) a singularity"
            )));
        }
        self.operator.validate().map_err(|e| named(format!("operator: {e}")))?;
        self.environment.validate().map_err(named)?;
        Ok(())
    }

    /// The assist contour (for summaries and drawings).
    pub fn contour(&self) -> SpatialContour {
        self.field.contour
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_built_in_3d_scenarios_parse_and_round_trip() {
        for (name, text) in BUILTIN {
            let sc = Scenario3::from_toml(text).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(sc.name, *name);
            let back = Scenario3::from_toml(&toml::to_string_pretty(&sc).unwrap()).unwrap();
            assert_eq!(back, sc, "{name} does not round-trip");
        }
    }

    #[test]
    fn a_wrong_arm_or_pose_is_named() {
        let text = BUILTIN[0].1;
        let bad = text.replace("model = \"wam4\"", "model = \"touch3\"");
        let err = Scenario3::from_toml(&bad).unwrap_err().to_string();
        assert!(err.starts_with("slave.model:") && err.contains("4 joints"), "{err}");
        let mut sc = Scenario3::from_toml(text).unwrap();
        sc.master.q0_deg.pop();
        assert!(sc.validate().unwrap_err().to_string().starts_with("master.q0_deg: needs 3 entries"));
        let mut sc = Scenario3::from_toml(text).unwrap();
        sc.run.rate_hz = f64::NAN;
        assert!(sc.validate().unwrap_err().to_string().starts_with("run.rate_hz"));
    }
}
