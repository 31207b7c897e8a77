//! The rigid-arm abstraction: joint-space dynamics
//!
//! M(q) q̈ + C(q, q̇) q̇ + g(q) + F_v q̇ + F_c sgn(q̇) = τ + Jᵀ(q) F_ext
//!
//! and its task-space form (4.1)–(4.2), M_x(x) ẍ + N_x(x, ẋ) = T + F, with x the end-effector
//! position of a planar arm.

use crate::kinematics::{LinkAngles, PlanarChain};
use crate::linalg::{seed, sgn_vec};
use crate::Real;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};

/// Joint positions and velocities.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ArmState<const N: usize> {
    pub q: SVector<f64, N>,
    pub qd: SVector<f64, N>,
}

impl<const N: usize> ArmState<N> {
    pub fn at_rest(q: SVector<f64, N>) -> Self {
        Self { q, qd: SVector::zeros() }
    }

    pub fn is_finite(&self) -> bool {
        self.q.iter().chain(self.qd.iter()).all(|v| v.is_finite())
    }
}

/// Joint friction: viscous F_v q̇ and Coulomb F_c sgn(q̇) (diagonal), as in (4.71).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Friction<const N: usize> {
    pub viscous: [f64; N],
    pub coulomb: [f64; N],
}

impl<const N: usize> Friction<N> {
    pub const NONE: Self = Self { viscous: [0.0; N], coulomb: [0.0; N] };

    pub fn viscous_torque(&self, qd: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::from_fn(|i, _| self.viscous[i] * qd[i])
    }

    /// Coulomb torque F_c sgn(q̇), with sgn(0) = 0 — the model a controller can cancel. The
    /// simulated plant instead treats Coulomb friction as set-valued (it sticks); see
    /// [`crate::integrate`].
    pub fn coulomb_torque(&self, qd: &SVector<f64, N>) -> SVector<f64, N> {
        let s = sgn_vec(qd);
        SVector::from_fn(|i, _| self.coulomb[i] * s[i])
    }

    pub fn has_coulomb(&self) -> bool {
        self.coulomb.iter().any(|&c| c != 0.0)
    }
}

/// A planar rigid arm of `N` revolute joints.
///
/// Implementors give the inertia matrix generically over the scalar type, so that every time
/// derivative the laws need (Ṁ, ∂M/∂q_k) is computed exactly by forward-mode dual numbers.
/// The Coriolis matrix defaults to the Christoffel symbols of M, which makes Ṁ − 2C skew
/// symmetric by construction.
pub trait Arm<const N: usize> {
    fn chain(&self) -> &PlanarChain<N>;

    /// M(q), symmetric positive definite.
    fn mass_matrix_generic<D: Real>(&self, q: &SVector<D, N>) -> SMatrix<D, N, N>;

    fn friction(&self) -> &Friction<N>;

    fn mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.mass_matrix_generic(q)
    }

    /// Ṁ(q, q̇) = Σ_k ∂M/∂q_k q̇_k, exact.
    fn mass_matrix_dot(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.mass_matrix_generic(&seed(q, qd)).map(|d| d.eps)
    }

    /// C(q, q̇) such that C q̇ is the Coriolis/centripetal torque.
    fn coriolis_matrix(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        christoffel_coriolis(self, q, qd)
    }

    /// Gravity torque g(q). The planar arms of the thesis move in a horizontal plane, so the
    /// default is zero.
    fn gravity(&self, _q: &SVector<f64, N>) -> SVector<f64, N> {
        SVector::zeros()
    }

    /// C(q, q̇) q̇ + g(q): the smooth bias torques without friction.
    fn bias_torque(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        self.coriolis_matrix(q, qd) * qd + self.gravity(q)
    }

    /// M(q), Ṁ(q, q̇) and C(q, q̇) q̇ + g(q) at one state: each the same to the bit as from
    /// its own method. An arm whose terms share trigonometry (all of them are functions of the
    /// same sines and cosines) overrides this and [`Arm::mass_and_bias`] to compute it once: the
    /// task model asks for all three of each state, every integrator stage for two.
    fn inertia_and_bias(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
    ) -> (SMatrix<f64, N, N>, SMatrix<f64, N, N>, SVector<f64, N>) {
        (self.mass_matrix(q), self.mass_matrix_dot(q, qd), self.bias_torque(q, qd))
    }

    /// M(q) and C(q, q̇) q̇ + g(q), what the integrator needs of a state: [`Arm::inertia_and_bias`]
    /// without Ṁ.
    fn mass_and_bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
        (self.mass_matrix(q), self.bias_torque(q, qd))
    }

    fn kinetic_energy(&self, s: &ArmState<N>) -> f64 {
        0.5 * s.qd.dot(&(self.mass_matrix(&s.q) * s.qd))
    }
}

/// What the integrator needs of an arm: M(q), M(q) with the bias C(q, q̇) q̇ + g(q), and the
/// joint friction. Every planar [`Arm`] has it; a spatial chain
/// ([`crate::spatial::SpatialChain`]) has it without being planar.
pub trait JointDynamics<const N: usize> {
    fn joint_mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N>;
    fn joint_mass_and_bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> (SMatrix<f64, N, N>, SVector<f64, N>);
    fn joint_friction(&self) -> &Friction<N>;
}

impl<A: Arm<N>, const N: usize> JointDynamics<N> for A {
    fn joint_mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.mass_matrix(q)
    }

    fn joint_mass_and_bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
        self.mass_and_bias(q, qd)
    }

    fn joint_friction(&self) -> &Friction<N> {
        self.friction()
    }
}

/// Coriolis matrix from the Christoffel symbols of the first kind,
/// C_ij = Σ_k ½(∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i) q̇_k
///      = ½ Ṁ_ij + ½ (∂M/∂q_j · q̇)_i − ½ (∂M/∂q_i · q̇)_j.
pub fn christoffel_coriolis<A: Arm<N> + ?Sized, const N: usize>(
    arm: &A,
    q: &SVector<f64, N>,
    qd: &SVector<f64, N>,
) -> SMatrix<f64, N, N> {
    christoffel_from(|dir| arm.mass_matrix_dot(q, dir), qd)
}

/// [`christoffel_coriolis`] from `dm(v)` = Σ_k ∂M/∂q_k v_k at the state's q, the directional
/// derivative of M (Ṁ along v = q̇, ∂M/∂q_j along the unit vector e_j): for an arm that has
/// it cheaper than by dual numbers.
pub fn christoffel_from<const N: usize>(
    dm: impl Fn(&SVector<f64, N>) -> SMatrix<f64, N, N>,
    qd: &SVector<f64, N>,
) -> SMatrix<f64, N, N> {
    let mdot = dm(qd);
    // g[:, j] = ∂M/∂q_j · q̇
    let mut g = SMatrix::<f64, N, N>::zeros();
    for j in 0..N {
        let mut e = SVector::<f64, N>::zeros();
        e[j] = 1.0;
        let col = dm(&e) * qd;
        g.set_column(j, &col);
    }
    (mdot + g - g.transpose()) * 0.5
}

/// The task-space model of a two-joint planar arm whose task coordinates are the end-effector
/// position, x = f(q) ∈ ℝ²: (4.1)–(4.2) with
///
/// * M_x = J⁻ᵀ M J⁻¹,
/// * N_x = J⁻ᵀ (C q̇ + g + F_v q̇ + F_c sgn q̇) − M_x J̇ q̇,
/// * Ṁ_x = Ȧᵀ M A + Aᵀ Ṁ A + Aᵀ M Ȧ with A = J⁻¹, Ȧ = −A J̇ A (exact),
///
/// so that M_x ẍ + N_x = T + F_ext with joint torque τ = Jᵀ T.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TaskModel {
    /// M(q), the joint-space inertia the task model was built from.
    pub mass: Matrix2<f64>,
    pub x: Vector2<f64>,
    pub xd: Vector2<f64>,
    pub jacobian: Matrix2<f64>,
    pub jacobian_inv: Matrix2<f64>,
    pub m_x: Matrix2<f64>,
    pub m_x_dot: Matrix2<f64>,
    /// N_x including both friction terms (the full model the UMIF assumes known).
    pub n_x: Vector2<f64>,
}

/// Below this |det J| / (l₁ l₂) — |sin q₂| for a two-link chain — the task-space model is
/// refused: the arm is at or near its elbow singularity, where M_x grows as 1/sin² q₂ (at 1e-3
/// already a million times M).
pub const SINGULAR_SIN: f64 = 1e-3;

/// `j` (the arm's J at some q) and its inverse, or None within [`SINGULAR_SIN`] of the elbow
/// singularity.
fn inverse_if_regular<A: Arm<2> + ?Sized>(arm: &A, j: Matrix2<f64>) -> Option<(Matrix2<f64>, Matrix2<f64>)> {
    let [l1, l2] = arm.chain().lengths;
    if j.determinant().abs() < SINGULAR_SIN * l1 * l2 {
        return None;
    }
    Some((j, j.try_inverse()?))
}

/// What an environment's force needs of the slave at one state ((4.75) and the contacts): the
/// end effector's position and velocity, J, J⁻¹ and M_x — a [`TaskModel`] without Ṁ_x and N_x,
/// whose J̇, Ṁ and Christoffel terms are most of its cost. The integrator evaluates F_E at
/// every stage, where nothing else of the task model is used; its fields are bit for bit those
/// of the task model of the same state (unit-tested), so a session's outputs do not change.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ContactModel {
    /// M(q) (joint space): the thesis' F_E (4.75) is built of it.
    pub mass: Matrix2<f64>,
    pub x: Vector2<f64>,
    pub xd: Vector2<f64>,
    pub jacobian: Matrix2<f64>,
    pub jacobian_inv: Matrix2<f64>,
    pub m_x: Matrix2<f64>,
}

impl ContactModel {
    /// None where [`TaskModel::of`] is None: at or near the elbow singularity.
    pub fn of<A: Arm<2> + ?Sized>(arm: &A, s: &ArmState<2>) -> Option<Self> {
        Self::with_inertia(arm, s, arm.mass_matrix(&s.q))
    }

    /// [`ContactModel::of`] given M(`s.q`), for the integrator, whose stage has it already.
    pub fn with_inertia<A: Arm<2> + ?Sized>(arm: &A, s: &ArmState<2>, mass: Matrix2<f64>) -> Option<Self> {
        let angles = PlanarChain::angles(&s.q);
        let (j, a) = inverse_if_regular(arm, arm.chain().jacobian_at(&angles))?;
        let m_x = a.transpose() * mass * a;
        Some(Self {
            mass,
            x: arm.chain().end_effector_at(&angles),
            xd: j * s.qd,
            jacobian: j,
            jacobian_inv: a,
            m_x: crate::linalg::sym(&m_x),
        })
    }
}

impl TaskModel {
    pub fn of<A: Arm<2> + ?Sized>(arm: &A, s: &ArmState<2>) -> Option<Self> {
        let angles = PlanarChain::angles(&s.q);
        Self::with_jacobian_at(arm, s, &angles, arm.chain().jacobian_at(&angles))
    }

    /// [`TaskModel::of`] given the link angles at `s.q` and J built of them, for a caller that
    /// has both already (the served master's inverse kinematics needs J for q̇): the same
    /// model, one evaluation of each less.
    pub fn with_jacobian_at<A: Arm<2> + ?Sized>(
        arm: &A,
        s: &ArmState<2>,
        angles: &LinkAngles<f64, 2>,
        j: Matrix2<f64>,
    ) -> Option<Self> {
        let chain = arm.chain();
        let (j, a) = inverse_if_regular(arm, j)?;
        let jd = chain.jacobian_dot_at(angles, &s.qd);
        let (m, mdot, bias) = arm.inertia_and_bias(&s.q, &s.qd);
        let ad = -a * jd * a;
        let m_x = a.transpose() * m * a;
        let m_x_dot = ad.transpose() * m * a + a.transpose() * mdot * a + a.transpose() * m * ad;
        let fr = arm.friction();
        let h = bias + fr.viscous_torque(&s.qd) + fr.coulomb_torque(&s.qd);
        let n_x = a.transpose() * h - m_x * (jd * s.qd);
        Some(Self {
            mass: m,
            x: chain.end_effector_at(angles),
            xd: j * s.qd,
            jacobian: j,
            jacobian_inv: a,
            m_x: crate::linalg::sym(&m_x),
            m_x_dot: crate::linalg::sym(&m_x_dot),
            n_x,
        })
    }

    /// Joint torque that realises the task-space force `t`: τ = Jᵀ T.
    pub fn joint_torque(&self, t: &Vector2<f64>) -> Vector2<f64> {
        self.jacobian.transpose() * t
    }

    /// What an environment's force needs of this state.
    pub fn contact(&self) -> ContactModel {
        ContactModel {
            mass: self.mass,
            x: self.x,
            xd: self.xd,
            jacobian: self.jacobian,
            jacobian_inv: self.jacobian_inv,
            m_x: self.m_x,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wam2::Wam2;
    use proptest::prelude::*;

    proptest! {
        /// The integrator's F_E comes from the contact model: it must be the task model's own
        /// fields to the bit, or every session's outputs (and a replay of its recording) change.
        #[test]
        fn the_contact_model_is_the_task_models_to_the_bit(
            q1 in -3.0f64..3.0, q2 in -3.0f64..3.0, qd1 in -5.0f64..5.0, qd2 in -5.0f64..5.0,
        ) {
            for arm in [Wam2::thesis(), Wam2::thesis().without_coulomb()] {
                let s = ArmState { q: Vector2::new(q1, q2), qd: Vector2::new(qd1, qd2) };
                match (TaskModel::of(&arm, &s), ContactModel::of(&arm, &s)) {
                    (Some(tm), Some(c)) => prop_assert_eq!(tm.contact(), c),
                    (None, None) => {}
                    (tm, c) => prop_assert!(false, "singular for one only: {:?} vs {:?}", tm.is_some(), c.is_some()),
                }
            }
        }
    }

    #[test]
    fn the_contact_model_refuses_the_elbow_singularity_as_the_task_model_does() {
        let s = ArmState::at_rest(Vector2::new(0.3, 0.0));
        assert!(TaskModel::of(&Wam2::thesis(), &s).is_none());
        assert!(ContactModel::of(&Wam2::thesis(), &s).is_none());
    }
}
