//! Continuum scenario files (TOML): `task = "continuum-table"`, the run, the trajectory, the
//! plant and the three controllers' gains; see `scenarios/continuum-table.toml`.

use super::controller::{NnGains, PidGains, RiseGains};
use crate::sim::scenario::ScenarioError;
use serde::{Deserialize, Serialize};
use teleop_plants::continuum::Octarm;

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ContinuumScenario {
    /// Always "continuum-table".
    pub task: String,
    pub name: String,
    #[serde(default)]
    pub description: String,
    #[serde(default)]
    pub run: ContinuumRun,
    #[serde(default)]
    pub trajectory: TrajectoryConfig,
    #[serde(default)]
    pub arm: Octarm,
    #[serde(default)]
    pub rise: RiseGains,
    #[serde(default)]
    pub nn: NnGains,
    #[serde(default)]
    pub pid: PidGains,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContinuumRun {
    /// The experiment's 500 Hz.
    pub rate_hz: f64,
    /// Seconds: two periods of the trajectory's 32 s (the thesis does not say; see DESIGN.md).
    pub duration: f64,
    /// The window at the end whose largest error the summary reports (s).
    pub tail: f64,
    pub plant_substeps: u32,
    /// The controller a served task runs (`simulate` runs all three): `pid`, `rise` or
    /// `rise_nn`.
    pub controller: super::experiment::Which,
}

impl Default for ContinuumRun {
    fn default() -> Self {
        Self { rate_hz: 500.0, duration: 64.0, tail: 16.0, plant_substeps: 4, controller: Default::default() }
    }
}

/// The experiment section's trajectory.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryConfig {
    /// l₀ (cm).
    pub l0: f64,
    /// The sine's amplitude (cm).
    pub amplitude: f64,
    /// ω (rad/s): 0.0625π.
    pub omega: f64,
    /// The start's rate a in 1 − e^{−a t} (1/s).
    pub rise: f64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        Self { l0: 7.0, amplitude: 2.0, omega: 0.0625 * std::f64::consts::PI, rise: 0.5 }
    }
}

fn invalid(field: &'static str, why: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid { field, why: why.into() }
}

fn positive(field: &'static str, v: &[f64]) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(invalid(field, "every value must be finite and > 0"))
    }
}

fn nonnegative(field: &'static str, v: &[f64]) -> Result<(), ScenarioError> {
    if v.iter().all(|x| x.is_finite() && *x >= 0.0) {
        Ok(())
    } else {
        Err(invalid(field, "every value must be finite and ≥ 0"))
    }
}

/// The shipped scenarios.
pub const BUILTIN: &[(&str, &str)] = &[("continuum-table", include_str!("../../../scenarios/continuum-table.toml"))];

pub fn builtin(name: &str) -> Option<&'static str> {
    BUILTIN.iter().find(|(n, _)| *n == name).map(|(_, t)| *t)
}

/// Whether a file's text is a continuum scenario (says `task = "continuum-table"`).
pub fn is_continuum(text: &str) -> bool {
    crate::sim::scenario::declares_task(text, "continuum-table")
}

impl ContinuumScenario {
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let sc: Self = toml::from_str(text)?;
        sc.validate()?;
        Ok(sc)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("a scenario always serializes")
    }

    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.task != "continuum-table" {
            return Err(invalid("task", "must be \"continuum-table\""));
        }
        let r = &self.run;
        if !(r.rate_hz.is_finite() && (10.0..=100_000.0).contains(&r.rate_hz)) {
            return Err(invalid("run.rate_hz", "must be in [10, 100000] Hz"));
        }
        if !(r.duration.is_finite() && r.duration > 0.0 && r.duration <= 3600.0) {
            return Err(invalid("run.duration", "must be in (0, 3600] s"));
        }
        positive("run.tail", &[r.tail])?;
        if r.plant_substeps == 0 || r.plant_substeps > 1000 {
            return Err(invalid("run.plant_substeps", "must be in 1..=1000"));
        }
        let tr = &self.trajectory;
        nonnegative("trajectory.l0/amplitude", &[tr.l0, tr.amplitude])?;
        positive("trajectory.omega/rise", &[tr.omega, tr.rise])?;
        let a = &self.arm;
        positive("arm.mass", &a.mass)?;
        nonnegative("arm.mass_growth/mass_coupling", &[a.mass_growth, a.mass_coupling])?;
        positive("arm.damping/friction_velocity", &[a.damping, a.friction_velocity])?;
        nonnegative("arm.friction/bending", &[a.friction, a.bending])?;
        if !(a.linear_share.is_finite() && (0.0..=1.0).contains(&a.linear_share) && a.linear_share > 0.0) {
            return Err(invalid("arm.linear_share", "must be in (0, 1]"));
        }
        nonnegative("rise.ks", &self.rise.ks)?;
        nonnegative("rise.beta", &self.rise.beta)?;
        positive("rise.lambda1/lambda2", &[self.rise.lambda1, self.rise.lambda2])?;
        let n = &self.nn;
        nonnegative("nn.gamma1/gamma2/alpha_w/alpha_v", &[n.gamma1, n.gamma2, n.alpha_w, n.alpha_v])?;
        positive("nn.eps/sat", &[n.eps, n.sat])?;
        nonnegative("pid.kp/ki/kd", &[self.pid.kp, self.pid.ki, self.pid.kd])
    }
}
