//! What a 3-D run concluded, accumulated tick by tick: the coordination and tracking errors
//! over the run and over its tail, the passivity integral's minimum, how far the master's
//! desired trajectory ξ stayed from the assist contour, and the contact.

use super::scenario::Scenario3;
use super::session::Tick3;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::fmt;

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary3 {
    pub name: String,
    pub law: String,
    pub ticks: u64,
    /// Simulated seconds run.
    pub duration: f64,
    /// The tail window's length (s).
    pub tail: f64,
    /// max ‖e₁₂‖ = ‖x_s − x_m‖ over the run and over the tail (m).
    pub max_coordination: f64,
    pub tail_max_coordination: f64,
    /// max ‖e₁₁‖ = ‖ξ − x_m‖ over the tail (m).
    pub tail_max_tracking: f64,
    /// The tail's largest distance of ξ from the assist contour (m), with the assist on.
    pub tail_max_contour_distance: f64,
    /// min over the run of P(t) = ∫(ẋ_mᵀF_H + ẋ_sᵀF_E) (J).
    pub passivity_min: f64,
    /// The deepest penetration into the environment (m) and the largest ‖F_E‖ (N).
    pub max_depth: f64,
    pub max_f_e: f64,
    /// Why the run stopped early, if it did.
    pub error: Option<String>,
    /// The tail's first tick.
    #[serde(default)]
    pub tail_from: u64,
}

impl Summary3 {
    pub fn new(sc: &Scenario3) -> Self {
        let ticks = (sc.run.duration * sc.run.rate_hz).round() as u64;
        let tail_ticks = (sc.run.tail.min(sc.run.duration) * sc.run.rate_hz).round() as u64;
        Self {
            name: sc.name.clone(),
            law: sc.law.name().into(),
            tail: sc.run.tail.min(sc.run.duration),
            tail_from: ticks.saturating_sub(tail_ticks),
            ..Self::default()
        }
    }

    pub fn add(&mut self, sc: &Scenario3, t: &Tick3) {
        let e12 = Vector3::from(t.e12).norm();
        let e11 = Vector3::from(t.e11).norm();
        self.ticks += 1;
        self.duration = self.ticks as f64 / sc.run.rate_hz;
        self.max_coordination = self.max_coordination.max(e12);
        if t.k >= self.tail_from {
            self.tail_max_coordination = self.tail_max_coordination.max(e12);
            self.tail_max_tracking = self.tail_max_tracking.max(e11);
            if t.assist {
                let d = sc.contour().distance(&Vector3::from(t.xi));
                self.tail_max_contour_distance = self.tail_max_contour_distance.max(d);
            }
        }
        self.passivity_min = self.passivity_min.min(t.passivity);
        self.max_depth = self.max_depth.max(t.depth);
        self.max_f_e = self.max_f_e.max(Vector3::from(t.f_e).norm());
    }

    pub fn completed(&self) -> bool {
        self.error.is_none() && self.ticks > 0
    }
}

impl fmt::Display for Summary3 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mm = 1e3;
        writeln!(f, "  {} in 3-D, {} ticks ({:.2} s)", self.law, self.ticks, self.duration)?;
        writeln!(
            f,
            "  coordination ‖x_s − x_m‖: max {:.3} mm, tail ({:.1} s) max {:.3} mm",
            self.max_coordination * mm,
            self.tail,
            self.tail_max_coordination * mm
        )?;
        writeln!(
            f,
            "  tracking ‖ξ − x_m‖ tail max {:.3} mm; ξ from the contour tail max {:.3} mm",
            self.tail_max_tracking * mm,
            self.tail_max_contour_distance * mm
        )?;
        write!(
            f,
            "  passivity min {:.4} J; contact: deepest {:.3} mm, max ‖F_E‖ {:.3} N",
            self.passivity_min,
            self.max_depth * mm,
            self.max_f_e
        )?;
        if let Some(e) = &self.error {
            write!(f, "\n  stopped early: {e}")?;
        }
        Ok(())
    }
}
