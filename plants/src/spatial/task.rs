//! The task-space model of a spatial arm whose task coordinates are its tool's position,
//! x = f(q) ∈ ℝ³: (4.1)–(4.2), M_x(x) ẍ + N_x(x, ẋ) = T + F, for any number N ≥ 3 of joints.
//!
//! With more joints than task coordinates the inverse of J is not unique. The model uses the
//! dynamically consistent one (Khatib 1987), J̄ = M⁻¹ Jᵀ (J M⁻¹ Jᵀ)⁻¹, the inverse under which a
//! torque in J's null space, (I − Jᵀ J̄ᵀ) τ₀, moves the joints and never the tool. Then
//!
//! * M_x = (J M⁻¹ Jᵀ)⁻¹,
//! * N_x = J̄ᵀ (C q̇ + g + F_v q̇ + F_c sgn q̇) − M_x J̇ q̇,
//! * Ṁ_x = −M_x (d/dt J M⁻¹ Jᵀ) M_x, with d/dt M⁻¹ = −M⁻¹ Ṁ M⁻¹ (exact: J̇ and Ṁ from dual
//!   numbers),
//!
//! and a joint torque τ = Jᵀ T + (I − Jᵀ J̄ᵀ) τ₀ gives the tool exactly the acceleration
//! M_x⁻¹ (T + F − N_x), whatever τ₀. For N = 3 and J invertible, J̄ = J⁻¹ and these are the
//! planar task model's formulas, J⁻ᵀ M J⁻¹ and the rest. Chapter 2 resolves the same
//! redundancy at the velocity level (the pseudo-inverse with a null-space self-motion, (2.9));
//! here it is resolved at the torque level, which the laws' force-based form needs.
//!
//! Near a singularity J M⁻¹ Jᵀ loses rank and M_x grows without bound: the model is refused
//! (None) when the smallest singular value of J falls below [`SINGULAR_SIGMA`] times its
//! largest, so that a session stops instead of commanding unbounded forces. The margin is
//! measured, not guessed: the desk device pulled out straight by a 1 N/m hand under UMIF
//! commands 1.5 N at σ ratio 0.05, 8 N (past the device's 3.3 N) at 0.035 and 578 N at 0.012,
//! where its joints run away (> 200 rad/s) before a 1e-3 margin is ever reached.

use super::chain::SpatialChain;
use crate::arm::ArmState;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// J's smallest singular value over its largest below which the task model is refused.
pub const SINGULAR_SIGMA: f64 = 0.05;

/// J's smallest singular value over its largest (from the eigenvalues of the 3×3 J Jᵀ, σ²);
/// NaN for a non-finite J.
pub fn sigma_ratio<const N: usize>(j: &SMatrix<f64, 3, N>) -> f64 {
    let e = (j * j.transpose()).symmetric_eigenvalues();
    (e.min().max(0.0) / e.max()).sqrt()
}

/// The tool's task-space model at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialTaskModel<const N: usize> {
    pub x: Vector3<f64>,
    pub xd: Vector3<f64>,
    pub jacobian: SMatrix<f64, 3, N>,
    /// J̄, the dynamically consistent inverse.
    pub jacobian_inv: SMatrix<f64, N, 3>,
    pub m_x: Matrix3<f64>,
    pub m_x_dot: Matrix3<f64>,
    pub n_x: Vector3<f64>,
}

impl<const N: usize> SpatialTaskModel<N> {
    /// None within [`SINGULAR_SIGMA`] of a singularity.
    pub fn of(arm: &SpatialChain<N>, s: &ArmState<N>) -> Option<Self> {
        let (x, j) = arm.tool_position_and_jacobian(&s.q);
        let ratio = sigma_ratio(&j);
        if ratio.is_nan() || ratio < SINGULAR_SIGMA {
            return None;
        }
        let m = arm.mass_matrix_generic(&s.q);
        let m_inv = crate::linalg::spd_inverse(&m)?;
        let jd = arm.position_jacobian_dot(&s.q, &s.qd);
        let mdot = arm.mass_matrix_dot(&s.q, &s.qd);
        let lambda_inv = j * m_inv * j.transpose();
        let m_x = crate::linalg::spd_inverse(&crate::linalg::sym(&lambda_inv))?;
        let j_bar = m_inv * j.transpose() * m_x;
        let m_inv_dot = -m_inv * mdot * m_inv;
        let lambda_inv_dot = jd * m_inv * j.transpose() + j * m_inv_dot * j.transpose() + j * m_inv * jd.transpose();
        let m_x_dot = -m_x * lambda_inv_dot * m_x;
        let fr = &arm.friction;
        let h = arm.bias_torque(&s.q, &s.qd) + fr.viscous_torque(&s.qd) + fr.coulomb_torque(&s.qd);
        let n_x = j_bar.transpose() * h - m_x * (jd * s.qd);
        Some(Self {
            x,
            xd: j * s.qd,
            jacobian: j,
            jacobian_inv: j_bar,
            m_x: crate::linalg::sym(&m_x),
            m_x_dot: crate::linalg::sym(&m_x_dot),
            n_x,
        })
    }

    /// τ = Jᵀ T: the joint torque that realises the task-space force `t`.
    pub fn joint_torque(&self, t: &Vector3<f64>) -> SVector<f64, N> {
        self.jacobian.transpose() * t
    }

    /// (I − Jᵀ J̄ᵀ) τ₀: the part of `tau0` that moves the joints without moving the tool (a
    /// posture or damping term for a redundant arm; zero for N = 3).
    pub fn null_space_torque(&self, tau0: &SVector<f64, N>) -> SVector<f64, N> {
        tau0 - self.jacobian.transpose() * (self.jacobian_inv.transpose() * tau0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::models::{touch3, wam4};
    use proptest::prelude::*;

    /// The joint acceleration under `tau` (no external force).
    fn qdd<const N: usize>(arm: &SpatialChain<N>, s: &ArmState<N>, tau: &SVector<f64, N>) -> SVector<f64, N> {
        let fr = &arm.friction;
        let h = arm.bias_torque(&s.q, &s.qd) + fr.viscous_torque(&s.qd) + fr.coulomb_torque(&s.qd);
        arm.mass_matrix_generic(&s.q).cholesky().unwrap().solve(&(tau - h))
    }

    fn check<const N: usize>(
        arm: &SpatialChain<N>,
        q: [f64; 4],
        v: [f64; 4],
        t: [f64; 3],
        t0: [f64; 4],
    ) -> Result<(), TestCaseError> {
        let s = ArmState { q: SVector::from_fn(|i, _| q[i]), qd: SVector::from_fn(|i, _| v[i]) };
        let Some(tm) = SpatialTaskModel::of(arm, &s) else { return Ok(()) };
        let t = Vector3::from(t);
        let tau0 = SVector::<f64, N>::from_fn(|i, _| t0[i]);
        // The tool's acceleration under τ = Jᵀ T + (I − Jᵀ J̄ᵀ) τ₀ is the model's, whatever τ₀.
        let a = qdd(arm, &s, &(tm.joint_torque(&t) + tm.null_space_torque(&tau0)));
        let xdd = tm.jacobian * a + arm.position_jacobian_dot(&s.q, &s.qd) * s.qd;
        let want = tm.m_x.cholesky().unwrap().solve(&(t - tm.n_x));
        prop_assert!((xdd - want).norm() < 1e-8 * (1.0 + want.norm()), "ẍ {xdd} vs model {want}");
        // Ṁ_x is the derivative of M_x along the motion (central differences, away from the
        // singularities where differences of a near-singular M_x lose their digits).
        if sigma_ratio(&tm.jacobian) < 0.05 {
            return Ok(());
        }
        let h = 1e-6;
        let at =
            |sign: f64| SpatialTaskModel::of(arm, &ArmState { q: s.q + s.qd * (sign * h), qd: s.qd }).map(|m| m.m_x);
        if let (Some(p), Some(m)) = (at(1.0), at(-1.0)) {
            let fd = (p - m) / (2.0 * h);
            prop_assert!((tm.m_x_dot - fd).norm() < 1e-5 * (1.0 + fd.norm()), "Ṁ_x {} vs {fd}", tm.m_x_dot);
        }
        Ok(())
    }

    fn arrays() -> impl Strategy<Value = ([f64; 4], [f64; 4], [f64; 3], [f64; 4])> {
        (
            prop::array::uniform4(-2.0..2.0f64),
            prop::array::uniform4(-2.0..2.0f64),
            prop::array::uniform3(-5.0..5.0f64),
            prop::array::uniform4(-3.0..3.0f64),
        )
    }

    proptest! {
        /// The redundant WAM: four joints, three task coordinates.
        #[test]
        fn the_wams_task_model_predicts_the_tools_acceleration((q, v, t, t0) in arrays()) {
            check(&wam4().chain, q, v, t, t0)?;
        }

        /// The square desktop device: J̄ is J⁻¹ and the null space is empty.
        #[test]
        fn the_devices_task_model_predicts_the_tools_acceleration((q, v, t, t0) in arrays()) {
            let q = [q[0] * 0.4, 0.6 + q[1] * 0.2, -1.4 + q[2] * 0.3, 0.0];
            check(&touch3().chain, q, v, t, t0)?;
        }
    }

    #[test]
    fn a_stretched_arm_is_refused_as_singular() {
        // The WAM straight up: the tool cannot move along the arm.
        let s = ArmState::at_rest(SVector::<f64, 4>::new(0.0, 0.0, 0.0, 0.0));
        assert!(SpatialTaskModel::of(&wam4().chain, &s).is_none());
        let bent = ArmState::at_rest(SVector::<f64, 4>::new(0.0, 0.4, 0.0, 1.2));
        assert!(SpatialTaskModel::of(&wam4().chain, &bent).is_some());
    }
}
