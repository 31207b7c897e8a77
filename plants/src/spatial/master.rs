//! The simulated 3-D master device: a 3-joint spatial chain (the desk device) at its base,
//! stopped at its joint limits, pushed by a simulated operator's hand ([`Hand3`]) and by the force the server sends back —
//! what a client streams when it has no device of its own, as [`crate::SimMaster`] is for the
//! planar arm.

use super::chain::SpatialChain;
use super::operator::{Hand3, Operator3};
use crate::integrate::{step_with, StepInput};
use crate::{ArmState, StepConfig};
use nalgebra::{SMatrix, SVector, Vector3};

#[derive(Clone, Debug)]
pub struct SimMaster3 {
    pub chain: SpatialChain<3>,
    /// Where the device's base sits in the task frame (m).
    pub base: Vector3<f64>,
    pub state: ArmState<3>,
    hand: Hand3,
    cfg: StepConfig,
    /// Steps taken: the time is `k · h`, as a headless session counts it.
    k: u64,
    h: f64,
}

impl SimMaster3 {
    pub fn new(
        chain: SpatialChain<3>,
        base: Vector3<f64>,
        q0: SVector<f64, 3>,
        operator: Operator3,
        cfg: StepConfig,
    ) -> Self {
        let x0 = base + chain.tool_position(&q0);
        Self { chain, base, state: ArmState::at_rest(q0), hand: Hand3::new(operator, x0), cfg, k: 0, h: 0.0 }
    }

    fn time(&self) -> f64 {
        self.k as f64 * self.h
    }

    /// Handle position and velocity (task frame) and the hand's force on it now.
    pub fn sample(&self) -> ([f64; 3], [f64; 3], [f64; 3]) {
        let (x, j) = self.chain.tool_position_and_jacobian(&self.state.q);
        let (x, xd) = (self.base + x, j * self.state.qd);
        (x.into(), xd.into(), self.hand.force(self.time(), &x, &xd).into())
    }

    /// Applies the rendered task force `t1` (held, τ = Jᵀ T₁) for `h` seconds, the hand acting
    /// throughout. False when the integration diverged.
    pub fn step(&mut self, t1: [f64; 3], h: f64) -> bool {
        self.h = h;
        let t = self.time();
        let (x, j) = self.chain.tool_position_and_jacobian(&self.state.q);
        let tau = j.transpose() * Vector3::from(t1);
        let (chain, hand, base) = (&self.chain, &self.hand, self.base);
        let first = (!chain.past_a_limit(&self.state.q))
            .then(|| j.transpose() * hand.force(t, &(base + x), &(j * self.state.qd)));
        let ext = |tt: f64, st: &ArmState<3>, mass: &SMatrix<f64, 3, 3>| {
            let (x, j) = chain.tool_position_and_jacobian(&st.q);
            let push = j.transpose() * hand.force(tt, &(base + x), &(j * st.qd));
            if chain.past_a_limit(&st.q) {
                push + chain.limit_torque(&st.q, &st.qd, mass)
            } else {
                push
            }
        };
        match step_with(&self.chain, self.cfg, &self.state, t, h, &StepInput { tau }, ext, first) {
            Some(s) if s.qd.iter().all(|v| v.is_finite()) => {
                self.state = s;
                self.k += 1;
                true
            }
            _ => false,
        }
    }
}
