//! The simulated master device: the two-link WAM model of (4.69)–(4.71), pushed by a simulated
//! operator's hand and by the force the server sends back. Used by the remote client and by
//! the local device simulator alike.

use crate::integrate::{step, StepInput};
use crate::operator::{Hand, HandTarget, Operator};
use crate::{ArmState, PlanarChain, StepConfig, Wam2};
use nalgebra::{SVector, Vector2};

pub struct SimMaster {
    pub arm: Wam2,
    pub state: ArmState<2>,
    hand: Hand,
    cfg: StepConfig,
    t: f64,
}

impl SimMaster {
    pub fn new(arm: Wam2, q0: Vector2<f64>, operator: Operator, cfg: StepConfig) -> Self {
        let x0 = arm.chain.end_effector(&q0);
        Self { arm, state: ArmState::at_rest(q0), hand: Hand::new(operator, x0), cfg, t: 0.0 }
    }

    /// Moves where the hand wants the handle to `point` (m) from now on: a hand steered from
    /// outside (a gamepad's stick). A hand without a spring (hands off, a scripted force) gets
    /// a firm grip, 50 N/m and 10 N·s/m.
    pub fn steer(&mut self, point: Vector2<f64>) {
        let target = HandTarget::Fixed { point: point.into() };
        let model = match self.hand.model() {
            Operator::SpringDamper { stiffness, damping, push, .. } => {
                Operator::SpringDamper { stiffness, damping, target, push }
            }
            _ => Operator::SpringDamper { stiffness: 50.0, damping: 10.0, target, push: None },
        };
        self.hand = Hand::new(model, self.hand.start());
    }

    /// Handle position, velocity and the hand's force on it now.
    pub fn sample(&self) -> ([f64; 2], [f64; 2], [f64; 2]) {
        let x = self.arm.chain.end_effector(&self.state.q);
        let xd = self.arm.chain.jacobian(&self.state.q) * self.state.qd;
        let f = self.hand.force(self.t, &x, &xd);
        (x.into(), xd.into(), f.into())
    }

    /// Applies the rendered task force `t1` (held) for `h` seconds, the hand acting throughout.
    pub fn step(&mut self, t1: [f64; 2], h: f64) -> bool {
        let j = self.arm.chain.jacobian(&self.state.q);
        let tau = j.transpose() * Vector2::from(t1);
        let (arm, hand) = (&self.arm, &self.hand);
        let ext = |tt: f64, st: &ArmState<2>| -> SVector<f64, 2> {
            let angles = PlanarChain::angles(&st.q);
            let j = arm.chain.jacobian_at(&angles);
            j.transpose() * hand.force(tt, &arm.chain.end_effector_at(&angles), &(j * st.qd))
        };
        match step(&self.arm, self.cfg, &self.state, self.t, h, &StepInput { tau }, ext) {
            Some(s) => {
                self.state = s;
                self.t += h;
                true
            }
            None => false,
        }
    }
}
