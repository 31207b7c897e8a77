//! The slave side of a 3-D session, shared by the headless session (master simulated beside
//! it) and the served one (master remote): the 4-DOF WAM at its base, its null-space posture
//! term, and the 3-D environment it works in.
//!
//! * **read**: its task model ([`SpatialTaskModel`], redundancy resolved by the dynamically
//!   consistent inverse) in the task frame, and F_E at the tool (what a wrist sensor reads);
//! * **write**: τ_s = J_sᵀ T₂ + (I − J_sᵀ J̄_sᵀ) τ₀, held over the tick while the arm is
//!   integrated under the environment's force and its joints' end stops
//!   ([`SpatialChain::limit_torque`]).

use super::scenario::{Posture, Scenario3};
use crate::sim::SimError;
use nalgebra::{SMatrix, SVector, Vector3};
use teleop_plants::integrate::{step_with, StepInput};
use teleop_plants::spatial::environment::Environment3;
use teleop_plants::spatial::{SpatialChain, SpatialTaskModel};
use teleop_plants::{ArmState, StepConfig};

/// Joints of the slave.
pub const SLAVE_JOINTS: usize = 4;

/// Bandwidth (rad/s) of the slave's hold while the law is not running: a computed-torque
/// task-space PD through the slave's own model, critically damped (as the planar served
/// session's, `crate::remote`).
pub const HOLD_BANDWIDTH: f64 = 20.0;

#[derive(Clone, Debug)]
pub struct SpatialSlave {
    pub chain: SpatialChain<SLAVE_JOINTS>,
    pub state: ArmState<SLAVE_JOINTS>,
    q0: SVector<f64, SLAVE_JOINTS>,
    base: Vector3<f64>,
    posture: Option<Posture>,
    pub env: Environment3,
    step_cfg: StepConfig,
    substeps: u32,
}

impl SpatialSlave {
    /// The scenario's slave at its start pose, at rest.
    pub fn of(sc: &Scenario3) -> Result<Self, SimError> {
        let chain = sc.slave.chain::<SLAVE_JOINTS>();
        let state = ArmState::at_rest(sc.slave.q0::<SLAVE_JOINTS>());
        SpatialTaskModel::of(&chain, &state).ok_or(SimError::Singular("slave", 0.0))?;
        Ok(Self {
            chain,
            q0: state.q,
            state,
            base: Vector3::from(sc.slave.base),
            posture: sc.slave.posture,
            env: sc.environment.clone(),
            step_cfg: sc.run.step_config(),
            substeps: sc.run.plant_substeps,
        })
    }

    /// Read: the task model now, in the task frame (`t` names the time in the error).
    pub fn model(&self, t: f64) -> Result<SpatialTaskModel<SLAVE_JOINTS>, SimError> {
        let mut m = SpatialTaskModel::of(&self.chain, &self.state).ok_or(SimError::Singular("slave", t))?;
        m.x += self.base;
        Ok(m)
    }

    /// F_E on the tool at the model's position and velocity.
    pub fn environment_force(&self, m: &SpatialTaskModel<SLAVE_JOINTS>) -> Vector3<f64> {
        self.env.force(&m.x, &m.xd)
    }

    /// The tool's deepest penetration into the environment (m).
    pub fn depth(&self, x: &Vector3<f64>) -> f64 {
        self.env.depth(x)
    }

    /// T₂ that holds the tool at `target` (moving at `target_v`): M₂(ω²(x* − x) + 2ω(ẋ* − ẋ)) + N₂.
    pub fn hold_force(
        m: &SpatialTaskModel<SLAVE_JOINTS>,
        target: &Vector3<f64>,
        target_v: &Vector3<f64>,
    ) -> Vector3<f64> {
        let w = HOLD_BANDWIDTH;
        m.m_x * ((target - m.x) * (w * w) + (target_v - m.xd) * (2.0 * w)) + m.n_x
    }

    /// τ_s for the task force `t2`: J_sᵀ T₂ plus the posture torque τ₀ = −K_p (q − q₀) − K_d q̇
    /// in the null space.
    pub fn joint_torque(&self, m: &SpatialTaskModel<SLAVE_JOINTS>, t2: &Vector3<f64>) -> SVector<f64, SLAVE_JOINTS> {
        let posture = match self.posture {
            Some(p) => m.null_space_torque(&(-(self.state.q - self.q0) * p.stiffness - self.state.qd * p.damping)),
            None => SVector::zeros(),
        };
        m.joint_torque(t2) + posture
    }

    /// Write: holds `tau` over [t, t + h) and integrates the arm under the environment's force;
    /// `f_e` is the force read at t (the first stage's, known).
    pub fn step(
        &mut self,
        m: &SpatialTaskModel<SLAVE_JOINTS>,
        f_e: &Vector3<f64>,
        tau: &SVector<f64, SLAVE_JOINTS>,
        t: f64,
        h: f64,
    ) -> Result<(), SimError> {
        let dt = h / self.substeps as f64;
        let (env, chain, base) = (&self.env, &self.chain, self.base);
        // Past a joint limit the first stage's force is not known: the end stop needs M.
        let mut first = (!chain.past_a_limit(&self.state.q)).then(|| m.jacobian.transpose() * f_e);
        for i in 0..self.substeps {
            let ti = t + i as f64 * dt;
            let ext = |_: f64, st: &ArmState<SLAVE_JOINTS>, mass: &SMatrix<f64, SLAVE_JOINTS, SLAVE_JOINTS>| {
                let (x, j) = chain.tool_position_and_jacobian(&st.q);
                let tool = j.transpose() * env.force(&(base + x), &(j * st.qd));
                if chain.past_a_limit(&st.q) {
                    tool + chain.limit_torque(&st.q, &st.qd, mass)
                } else {
                    tool
                }
            };
            self.state =
                step_with(chain, self.step_cfg, &self.state, ti, dt, &StepInput { tau: *tau }, ext, first.take())
                    .ok_or(SimError::Diverged(ti))?;
        }
        if self.state.qd.amax() > crate::sim::session::RUNAWAY_JOINT_SPEED {
            return Err(SimError::Diverged(t));
        }
        Ok(())
    }
}
