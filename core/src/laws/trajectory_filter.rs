//! The desired-trajectory generator of the whole-arm grasps, (2.29) and its copy (3.20):
//! q_d = 1/((s/ε + 1)(s/κ + 1)³) · sat(U), per joint, so that q_d and its derivatives up to the
//! fourth are bounded (what the RISE-type joint laws (2.33) and (3.25) need).
//!
//! Realised per joint as four first-order stages with state [w, z₁, z₂, z₃]:
//! ẇ = −ε w + g·sat(U), żₖ = κ (z_{k−1} − zₖ), q_d = z₃, and discretised exactly for a command
//! held over each tick (zero-order hold): [w, z]_{k+1} = Φ [w, z]_k + Γ sat(U_k), with Φ = e^{Ah}
//! and Γ = ∫₀ʰ e^{As} ds B from one matrix exponential. The derivatives are read from the state,
//! never differenced: q̇_d = κ(z₂ − z₃), q̈_d = κ²(z₁ − 2z₂ + z₃), q⃛_d = κ³(w − 3z₁ + 3z₂ − z₃).
//!
//! **The first factor's gain g** is the thesis' inconsistency: printed 1/(s/ε + 1) = ε/(s + ε),
//! a leaky integrator of gain ε ([`FilterReading::Printed`], g = ε, the default); read as the
//! integrator the text calls it, 1/(s + ε) ([`FilterReading::Integrator`], g = 1). See
//! docs/DESIGN.md ("Whole-arm grasping").

use nalgebra::{Matrix4, SMatrix, Vector4};
use serde::{Deserialize, Serialize};

/// Which of the two readings of (2.29)'s and (3.20)'s first factor.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FilterReading {
    /// ε/(s + ε), as printed: a leaky integrator of gain ε.
    #[default]
    Printed,
    /// 1/(s + ε): a unit-gain leaky integrator.
    Integrator,
}

/// One joint's filter state [w, z₁, z₂, z₃].
pub type FilterState = Vector4<f64>;

/// The exact discretisation of the filter for one tick of `h` seconds (the same for every
/// joint).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrajectoryFilter {
    pub phi: Matrix4<f64>,
    pub gam: Vector4<f64>,
    kappa: f64,
}

impl TrajectoryFilter {
    pub fn new(eps: f64, kappa: f64, reading: FilterReading, h: f64) -> Self {
        #[rustfmt::skip]
        let a = Matrix4::new(
            -eps,   0.0,    0.0,    0.0,
            kappa, -kappa,  0.0,    0.0,
            0.0,    kappa, -kappa,  0.0,
            0.0,    0.0,    kappa, -kappa,
        );
        let g = match reading {
            FilterReading::Printed => eps,
            FilterReading::Integrator => 1.0,
        };
        // exp of the augmented [[A, B], [0, 0]] h gives Φ = e^{Ah} and Γ = ∫₀ʰ e^{As} ds B.
        let mut aug = SMatrix::<f64, 5, 5>::zeros();
        aug.fixed_view_mut::<4, 4>(0, 0).copy_from(&(a * h));
        aug[(0, 4)] = g * h;
        let e = aug.exp();
        Self { phi: e.fixed_view::<4, 4>(0, 0).into_owned(), gam: e.fixed_view::<4, 1>(0, 4).into_owned(), kappa }
    }

    /// A joint at rest at `q`: q_d = q, every derivative zero.
    pub fn at_rest(q: f64) -> FilterState {
        Vector4::repeat(q)
    }

    /// Advances one joint's state over the tick with `input` (sat(U) of that joint) held.
    pub fn advance(&self, s: &mut FilterState, input: f64) {
        *s = self.phi * *s + self.gam * input;
    }

    /// q_d and q̇_d of one joint.
    pub fn position_rate(&self, s: &FilterState) -> (f64, f64) {
        (s[3], self.kappa * (s[2] - s[3]))
    }

    /// [q_d, q̇_d, q̈_d, q⃛_d] of one joint.
    pub fn derivatives(&self, s: &FilterState) -> [f64; 4] {
        let k = self.kappa;
        let (w, z1, z2, z3) = (s[0], s[1], s[2], s[3]);
        [z3, k * (z2 - z3), k * k * (z1 - 2.0 * z2 + z3), k * k * k * (w - 3.0 * z1 + 3.0 * z2 - z3)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The derivatives read from the state are those of q_d: each matches the difference
    /// quotient of the one below it over a tick, on a response to a ramped command.
    #[test]
    fn the_derivatives_read_from_the_state_are_those_of_the_trajectory() {
        let h = 1e-4;
        let f = TrajectoryFilter::new(0.5, 50.0, FilterReading::Integrator, h);
        let mut s = TrajectoryFilter::at_rest(1.0);
        assert_eq!(f.derivatives(&s), [1.0, 0.0, 0.0, 0.0]);
        let mut prev = f.derivatives(&s);
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            // A smooth command (the third derivative is continuous only for a continuous input).
            let u = (k as f64 * h).sin();
            f.advance(&mut s, u);
            let now = f.derivatives(&s);
            for d in 0..3 {
                let quotient = (now[d] - prev[d]) / h;
                let mid = 0.5 * (now[d + 1] + prev[d + 1]);
                // From the second tick: at t₀ the leak −εw starts a transient whose fourth
                // derivative steps, which a one-tick difference quotient cannot follow.
                if k > 0 {
                    worst = worst.max((quotient - mid).abs() / (1.0 + mid.abs()));
                }
            }
            prev = now;
        }
        assert!(worst < 1e-3, "the state's derivatives disagree with the trajectory by {worst}");
    }
}
