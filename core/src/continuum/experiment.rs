//! The joint-tracking experiment of Chapter 3 and its measures: the sinusoidal length
//! trajectory of the experiment section, each controller run on the continuum plant, and
//! M_e (3.35), M_u (3.36) — the comparison of Table 3.1.

use super::controller::{Controller, Desired, Q};
use super::scenario::{ContinuumScenario, TrajectoryConfig};
use serde::Serialize;
use teleop_plants::continuum::{section, L_MIN};

/// Table 3.1 as printed: (M_e, M_u) for PID, without f̂, with f̂.
pub const THESIS_TABLE: [(f64, f64); 3] = [(2.8357e3, 1.3689e6), (256.2135, 2.0459e6), (58.2223, 2.069e6)];

/// q_dik = l_min,i + (1 − e^{−a t}) [l₀ + A sin(ω t + 2πk/3)], k = 1, 2, 3 (experiment
/// section: a = 0.5 s⁻¹, l₀ = 7 cm, A = 2 cm, ω = 0.0625π rad/s), with its first three
/// derivatives, exactly.
pub fn desired(tr: &TrajectoryConfig, t: f64) -> Desired {
    let a = tr.rise;
    let e = (-a * t).exp();
    let (g, g1, g2, g3) = (1.0 - e, a * e, -a * a * e, a * a * a * e);
    let mut d = Desired { q: Q::zeros(), qd: Q::zeros(), qdd: Q::zeros(), qddd: Q::zeros() };
    for j in 0..9 {
        let k = (j % 3 + 1) as f64;
        let ph = tr.omega * t + 2.0 * std::f64::consts::PI * k / 3.0;
        let w = tr.omega;
        let (s, c) = ph.sin_cos();
        let (h0, h1, h2, h3) =
            (tr.l0 + tr.amplitude * s, tr.amplitude * w * c, -tr.amplitude * w * w * s, -tr.amplitude * w * w * w * c);
        d.q[j] = L_MIN[section(j)] + g * h0;
        d.qd[j] = g1 * h0 + g * h1;
        d.qdd[j] = g2 * h0 + 2.0 * g1 * h1 + g * h2;
        d.qddd[j] = g3 * h0 + 3.0 * g2 * h1 + 3.0 * g1 * h2 + g * h3;
    }
    d
}

/// Which of the three controllers of Table 3.1.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Which {
    Pid,
    Rise,
    #[default]
    RiseNn,
}

impl Which {
    pub const ALL: [Which; 3] = [Which::Pid, Which::Rise, Which::RiseNn];

    /// For file names.
    pub fn slug(self) -> &'static str {
        match self {
            Which::Pid => "pid",
            Which::Rise => "rise",
            Which::RiseNn => "rise-nn",
        }
    }

    pub fn label(self) -> &'static str {
        match self {
            Which::Pid => "PID",
            Which::Rise => "u(t) without f̂(t)",
            Which::RiseNn => "u(t) with f̂(t)",
        }
    }

    pub fn controller(self, sc: &ContinuumScenario) -> Controller {
        match self {
            Which::Pid => Controller::pid(sc.pid),
            Which::Rise => Controller::rise(sc.rise, None),
            Which::RiseNn => Controller::rise(sc.rise, Some(sc.nn)),
        }
    }
}

/// One tick of a run, for plots and recordings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContinuumTick {
    pub k: u64,
    pub t: f64,
    pub q: Q,
    pub qd: Q,
    pub q_d: Q,
    pub e1: Q,
    /// The pressures the valves delivered (psi).
    pub u: Q,
    pub f_hat: Q,
    /// ‖Ŵ‖_F and ‖V̂‖_F (zero without a network).
    pub w_norm: f64,
    pub v_norm: f64,
    /// The valves limited at least one commanded pressure (to 0 or 130 psi).
    pub limited: bool,
}

/// What a run measured.
#[derive(Clone, Debug, PartialEq, Serialize, serde::Deserialize)]
pub struct RunSummary {
    pub controller: Which,
    pub duration: f64,
    /// (3.35): ∫‖e₁‖² dt (cm²·s).
    pub m_e: f64,
    /// (3.36): ∫‖u‖² dt of the delivered pressures (psi²·s).
    pub m_u: f64,
    /// max |e₁| component over the last `tail` seconds (cm).
    pub e1_max_tail: f64,
    pub tail: f64,
    /// Largest ‖Ŵ‖_F, ‖V̂‖_F and ‖f̂‖ seen (zero without a network).
    pub w_norm_max: f64,
    pub v_norm_max: f64,
    pub f_hat_max: f64,
    /// Ticks at which a valve was at a limit (0 or 130 psi) for at least one actuator.
    pub saturated_ticks: u64,
    /// Why the run stopped early (the plant diverged), if it did.
    pub failed: Option<String>,
}

impl RunSummary {
    /// Nothing measured yet.
    pub fn new(sc: &ContinuumScenario, controller: Which) -> Self {
        Self {
            controller,
            duration: sc.run.duration,
            m_e: 0.0,
            m_u: 0.0,
            e1_max_tail: 0.0,
            tail: sc.run.tail.min(sc.run.duration),
            w_norm_max: 0.0,
            v_norm_max: 0.0,
            f_hat_max: 0.0,
            saturated_ticks: 0,
            failed: None,
        }
    }

    /// Adds one tick of `h` s.
    pub fn add(&mut self, t: &ContinuumTick, h: f64) {
        self.saturated_ticks += u64::from(t.limited);
        self.m_e += t.e1.norm_squared() * h;
        self.m_u += t.u.norm_squared() * h;
        if t.t >= self.duration - self.tail {
            self.e1_max_tail = self.e1_max_tail.max(t.e1.amax());
        }
        (self.w_norm_max, self.v_norm_max) = (self.w_norm_max.max(t.w_norm), self.v_norm_max.max(t.v_norm));
        self.f_hat_max = self.f_hat_max.max(t.f_hat.norm());
    }
}

impl std::fmt::Display for RunSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}: M_e {:.4e} cm²·s, M_u {:.4e} psi²·s, max |e₁| over the last {} s {:.3} cm{}",
            self.controller.label(),
            self.m_e,
            self.m_u,
            self.tail,
            self.e1_max_tail,
            self.failed.as_ref().map(|f| format!("; FAILED: {f}")).unwrap_or_default()
        )
    }
}

/// Runs one controller on the plant for the scenario's duration; `sink` sees every tick.
pub fn run(sc: &ContinuumScenario, which: Which, sink: impl FnMut(&ContinuumTick)) -> RunSummary {
    let mut sc = sc.clone();
    sc.run.controller = which;
    crate::task::run::<super::task::ContinuumTable>(&sc, sink)
}

/// Table 3.1 reproduced: each controller's measures beside the thesis'.
pub fn table(runs: &[RunSummary]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "| | {} |", runs.iter().map(|r| r.controller.label()).collect::<Vec<_>>().join(" | "));
    let _ = writeln!(s, "|---|{}", "---:|".repeat(runs.len()));
    let row = |name: &str, v: &dyn Fn(&RunSummary) -> f64, thesis: &dyn Fn(usize) -> f64| {
        let cells: Vec<String> = runs
            .iter()
            .map(|r| {
                let i = Which::ALL.iter().position(|w| *w == r.controller).unwrap_or(0);
                format!("{:.4e} (thesis {:.4e})", v(r), thesis(i))
            })
            .collect();
        format!("| {name} | {} |\n", cells.join(" | "))
    };
    s += &row("M_e (cm²·s)", &|r| r.m_e, &|i| THESIS_TABLE[i].0);
    s += &row("M_u (psi²·s)", &|r| r.m_u, &|i| THESIS_TABLE[i].1);
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The trajectory starts at the minimum lengths at rest, and its derivatives are the
    /// derivatives (central differences agree to 1e-6).
    #[test]
    fn the_trajectory_and_its_derivatives() {
        let tr = TrajectoryConfig::default();
        let d0 = desired(&tr, 0.0);
        assert!((d0.q - teleop_plants::continuum::Octarm::rest()).amax() < 1e-12);
        let e = 1e-4;
        for t in [0.3, 5.0, 17.0, 40.0] {
            let (a, b, c) = (desired(&tr, t - e), desired(&tr, t), desired(&tr, t + e));
            assert!(((c.q - a.q) / (2.0 * e) - b.qd).amax() < 1e-6);
            assert!(((c.qd - a.qd) / (2.0 * e) - b.qdd).amax() < 1e-6);
            assert!(((c.qdd - a.qdd) / (2.0 * e) - b.qddd).amax() < 1e-6);
        }
        // The actuators of a section are 120° apart: their extensions sum to 3 l₀ (1 − e^{−at}).
        let d = desired(&tr, 10.0);
        let sum: f64 = (0..3).map(|j| d.q[j] - L_MIN[0]).sum();
        assert!((sum - 3.0 * 7.0 * (1.0 - (-5.0f64).exp())).abs() < 1e-9);
    }
}
