//! A serial chain of revolute joints in space: the tool point's position and Jacobian, and the
//! joint-space dynamics M(q) q̈ + C(q, q̇) q̇ + g(q) = τ by the recursive Newton–Euler algorithm
//! (Luh, Walker and Paul 1980; Craig, *Introduction to Robotics*, §6.5), generic over the scalar
//! as the planar arms are, so that Ṁ, J̇ and ∂M/∂q come exactly from dual numbers.
//!
//! M is built column by column from inverse dynamics at unit accelerations, without velocity or
//! gravity (Walker and Orin 1982, method 1): n + 1 passes for M and the bias, O(n²). For the
//! n ≤ 7 of an arm that is a few microseconds, and it leaves one algorithm to check (against
//! Pinocchio's CRBA and RNEA in `tests/pinocchio.rs`) instead of two.
//!
//! Frames: link i's frame is where joint i's rotation leaves it (URDF's convention): link i's
//! pose in its parent's frame is `origin · Rot(axis, qᵢ)`. The base is fixed; gravity is given
//! in the base frame.

use crate::arm::Friction;
use crate::Real;
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// A rigid body: its mass, centre of mass and rotational inertia about the centre of mass, both
/// in its link's frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    pub mass: f64,
    pub com: Vector3<f64>,
    pub inertia: Matrix3<f64>,
}

impl Body {
    pub fn none() -> Self {
        Self { mass: 0.0, com: Vector3::zeros(), inertia: Matrix3::zeros() }
    }

    /// This body as seen from a frame in which its own frame sits at (`rot`, `pos`).
    pub fn moved(&self, rot: &Matrix3<f64>, pos: &Vector3<f64>) -> Self {
        Self { mass: self.mass, com: rot * self.com + pos, inertia: rot * self.inertia * rot.transpose() }
    }

    /// The rigid union of two bodies in one frame (parallel-axis theorem about the common
    /// centre of mass).
    pub fn joined(&self, other: &Self) -> Self {
        let mass = self.mass + other.mass;
        if mass <= 0.0 {
            return Self::none();
        }
        let com = (self.com * self.mass + other.com * other.mass) / mass;
        let shifted = |b: &Self| {
            let d = b.com - com;
            b.inertia + (Matrix3::identity() * d.norm_squared() - d * d.transpose()) * b.mass
        };
        Self { mass, com, inertia: shifted(self) + shifted(other) }
    }
}

/// Joint i: where it sits in its parent link's frame, the axis it turns about (a unit vector in
/// that frame, after `origin`), the body it moves and its position limits (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RevoluteJoint {
    pub origin_rot: Matrix3<f64>,
    pub origin_pos: Vector3<f64>,
    pub axis: Vector3<f64>,
    pub body: Body,
    pub limits: (f64, f64),
}

/// A fixed-base serial chain of `N` revolute joints with a tool point on its last link.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpatialChain<const N: usize> {
    pub joints: [RevoluteJoint; N],
    /// The tool frame in the last link's frame.
    pub tool_rot: Matrix3<f64>,
    pub tool_pos: Vector3<f64>,
    /// Gravity in the base frame (m/s²).
    pub gravity: Vector3<f64>,
    pub friction: Friction<N>,
}

/// Rotation by `angle` about the unit vector `axis` (Rodrigues).
fn rotation<D: Real>(axis: &Vector3<f64>, angle: D) -> Matrix3<D> {
    let (s, c) = (angle.sin(), angle.cos());
    let k = axis.map(D::from);
    let kx = Matrix3::new(D::zero(), -k[2], k[1], k[2], D::zero(), -k[0], -k[1], k[0], D::zero());
    Matrix3::identity() + kx * s + kx * kx * (D::one() - c)
}

fn lift3<D: Real>(v: &Vector3<f64>) -> Vector3<D> {
    v.map(D::from)
}

fn lift33<D: Real>(m: &Matrix3<f64>) -> Matrix3<D> {
    m.map(D::from)
}

impl<const N: usize> SpatialChain<N> {
    /// Every link's pose in the base frame: (rotation, origin).
    pub fn link_poses<D: Real>(&self, q: &SVector<D, N>) -> [(Matrix3<D>, Vector3<D>); N] {
        let mut out = [(Matrix3::<D>::identity(), Vector3::<D>::zeros()); N];
        let (mut r, mut p) = (Matrix3::<D>::identity(), Vector3::<D>::zeros());
        for (i, j) in self.joints.iter().enumerate() {
            p += r * lift3::<D>(&j.origin_pos);
            r = r * lift33::<D>(&j.origin_rot) * rotation(&j.axis, q[i]);
            out[i] = (r, p);
        }
        out
    }

    /// The tool frame's pose in the base frame.
    pub fn tool_pose<D: Real>(&self, q: &SVector<D, N>) -> (Matrix3<D>, Vector3<D>) {
        let (r, p) = self.link_poses(q)[N - 1];
        (r * lift33::<D>(&self.tool_rot), p + r * lift3::<D>(&self.tool_pos))
    }

    /// The tool point's position x = f(q) in the base frame.
    pub fn tool_position<D: Real>(&self, q: &SVector<D, N>) -> Vector3<D> {
        self.tool_pose(q).1
    }

    /// ∂x/∂q of the tool point: column i is zᵢ × (x − pᵢ), zᵢ joint i's axis in the base frame.
    pub fn position_jacobian<D: Real>(&self, q: &SVector<D, N>) -> SMatrix<D, 3, N> {
        self.tool_position_and_jacobian(q).1
    }

    /// x and ∂x/∂q from one pass over the links (a simulated tool force needs both at every
    /// integrator stage).
    pub fn tool_position_and_jacobian<D: Real>(&self, q: &SVector<D, N>) -> (Vector3<D>, SMatrix<D, 3, N>) {
        let poses = self.link_poses(q);
        let (r, p) = poses[N - 1];
        let x = p + r * lift3::<D>(&self.tool_pos);
        let mut j = SMatrix::<D, 3, N>::zeros();
        for (i, (ri, pi)) in poses.iter().enumerate() {
            // The axis is the same before and after the joint's own rotation.
            let z = ri * lift3::<D>(&self.joints[i].axis);
            j.set_column(i, &z.cross(&(x - pi)));
        }
        (x, j)
    }

    /// J̇ along q̇, exact (dual numbers).
    pub fn position_jacobian_dot(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, 3, N> {
        self.position_jacobian(&crate::linalg::seed(q, qd)).map(|d| d.eps)
    }

    /// Inverse dynamics τ = M(q) q̈ + C(q, q̇) q̇ + g(q) (friction excluded), by recursive
    /// Newton–Euler; `with_gravity` false drops g.
    pub fn inverse_dynamics<D: Real>(
        &self,
        q: &SVector<D, N>,
        qd: &SVector<D, N>,
        qdd: &SVector<D, N>,
        with_gravity: bool,
    ) -> SVector<D, N> {
        // Outward: angular velocity and acceleration, and the acceleration of each link's
        // origin, in the link's own frame. Gravity enters as the base accelerating upward.
        let mut rot = [Matrix3::<D>::identity(); N];
        let mut w = [Vector3::<D>::zeros(); N];
        let mut wd = [Vector3::<D>::zeros(); N];
        let mut f = [Vector3::<D>::zeros(); N];
        let mut n = [Vector3::<D>::zeros(); N];
        let (mut w_prev, mut wd_prev) = (Vector3::<D>::zeros(), Vector3::<D>::zeros());
        let mut a_prev = if with_gravity { -lift3::<D>(&self.gravity) } else { Vector3::zeros() };
        for (i, j) in self.joints.iter().enumerate() {
            // rot[i]: link i's frame in its parent's.
            rot[i] = lift33::<D>(&j.origin_rot) * rotation(&j.axis, q[i]);
            let rt = rot[i].transpose();
            let p = lift3::<D>(&j.origin_pos);
            let z = lift3::<D>(&j.axis);
            let a = rt * (a_prev + wd_prev.cross(&p) + w_prev.cross(&w_prev.cross(&p)));
            let w_in = rt * w_prev;
            w[i] = w_in + z * qd[i];
            wd[i] = rt * wd_prev + w_in.cross(&(z * qd[i])) + z * qdd[i];
            let c = lift3::<D>(&j.body.com);
            let a_c = a + wd[i].cross(&c) + w[i].cross(&w[i].cross(&c));
            let inertia = lift33::<D>(&j.body.inertia);
            f[i] = a_c * D::from(j.body.mass);
            n[i] = inertia * wd[i] + w[i].cross(&(inertia * w[i])) + c.cross(&f[i]);
            (w_prev, wd_prev, a_prev) = (w[i], wd[i], a);
        }
        // Inward: each link carries the wrench of those beyond it; τᵢ is its moment about the axis.
        let mut tau = SVector::<D, N>::zeros();
        for i in (0..N).rev() {
            if i + 1 < N {
                let (r, p) = (rot[i + 1], lift3::<D>(&self.joints[i + 1].origin_pos));
                let f_next = r * f[i + 1];
                f[i] += f_next;
                n[i] = n[i] + r * n[i + 1] + p.cross(&f_next);
            }
            tau[i] = n[i].dot(&lift3::<D>(&self.joints[i].axis));
        }
        tau
    }

    /// M(q): column k is the inverse dynamics at q̈ = e_k, without velocity or gravity.
    pub fn mass_matrix_generic<D: Real>(&self, q: &SVector<D, N>) -> SMatrix<D, N, N> {
        let mut m = SMatrix::<D, N, N>::zeros();
        for k in 0..N {
            let mut e = SVector::<D, N>::zeros();
            e[k] = D::one();
            m.set_column(k, &self.inverse_dynamics(q, &SVector::zeros(), &e, false));
        }
        // Symmetric to rounding; make it exactly so.
        (m + m.transpose()) * D::from(0.5)
    }

    /// C(q, q̇) q̇ + g(q).
    pub fn bias_torque(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SVector<f64, N> {
        self.inverse_dynamics(q, qd, &SVector::zeros(), true)
    }

    /// Ṁ(q, q̇), exact.
    pub fn mass_matrix_dot(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.mass_matrix_generic(&crate::linalg::seed(q, qd)).map(|d| d.eps)
    }

    /// Kinetic plus potential energy, ½ q̇ᵀ M q̇ − Σ mᵢ g·cᵢ (cᵢ each body's centre in the base
    /// frame).
    pub fn energy(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> f64 {
        let potential: f64 = self
            .link_poses(q)
            .iter()
            .zip(&self.joints)
            .map(|((r, p), j)| -j.body.mass * self.gravity.dot(&(r * j.body.com + p)))
            .sum();
        0.5 * qd.dot(&(self.mass_matrix_generic(q) * qd)) + potential
    }
}

/// Bandwidth (rad/s) of a joint's end stop: past a limit the joint meets a critically damped
/// spring of stiffness ω² M_ii and damping 2ω M_ii (its own inertia), which only pushes back.
/// 200 rad/s keeps ω h at 0.2 at 1 kHz (RK4 is stable to about 2.8) and stops a joint arriving
/// at 10 rad/s within 0.05 rad.
pub const LIMIT_BANDWIDTH: f64 = 200.0;

impl<const N: usize> SpatialChain<N> {
    /// Whether a joint is past one of its limits at `q`.
    pub fn past_a_limit(&self, q: &SVector<f64, N>) -> bool {
        self.joints.iter().zip(q.iter()).any(|(j, &qi)| qi < j.limits.0 || qi > j.limits.1)
    }

    /// The end stops' torque at (q, q̇) with mass matrix `m` (zero within the limits): what a
    /// real arm's mechanical stops do, which the laws do not know of.
    pub fn limit_torque(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>, m: &SMatrix<f64, N, N>) -> SVector<f64, N> {
        let w = LIMIT_BANDWIDTH;
        SVector::from_fn(|i, _| {
            let (lo, hi) = self.joints[i].limits;
            let stop = |past: f64| -m[(i, i)] * (w * w * past + 2.0 * w * qd[i]);
            match q[i] {
                qi if qi > hi => stop(qi - hi).min(0.0),
                qi if qi < lo => stop(qi - lo).max(0.0),
                _ => 0.0,
            }
        })
    }
}

/// Newton steps the position inverse takes at most, the longest step (rad, norm) and the
/// residual (m) at which it stops.
const INVERSE_ITERATIONS: usize = 30;
const INVERSE_MAX_STEP: f64 = 0.3;
pub const INVERSE_TOLERANCE: f64 = 1e-12;

impl SpatialChain<3> {
    /// The joints that put the tool at `x` (base frame), found by Newton's method from `near`
    /// (a 3-joint arm has up to four branches: the one `near` is on is kept, as a served
    /// master's last pose keeps it). None when it does not converge within
    /// [`INVERSE_TOLERANCE`] (out of reach, or through a singularity). With the joints, J there
    /// (the last iteration's: a caller needs it, and it is the same bits afresh). Deterministic
    /// and allocation-free.
    pub fn inverse_position(
        &self,
        x: &Vector3<f64>,
        near: &SVector<f64, 3>,
    ) -> Option<(SVector<f64, 3>, SMatrix<f64, 3, 3>)> {
        let mut q = *near;
        for iteration in 0..=INVERSE_ITERATIONS {
            let (at, j) = self.tool_position_and_jacobian(&q);
            let e = x - at;
            if !e.iter().all(|v| v.is_finite()) {
                return None;
            }
            if e.norm() <= INVERSE_TOLERANCE {
                return Some((q, j));
            }
            if iteration == INVERSE_ITERATIONS {
                return None;
            }
            let dq = j.try_inverse()? * e;
            let n = dq.norm();
            q += if n > INVERSE_MAX_STEP { dq * (INVERSE_MAX_STEP / n) } else { dq };
        }
        None
    }
}

impl<const N: usize> crate::arm::JointDynamics<N> for SpatialChain<N> {
    fn joint_mass_matrix(&self, q: &SVector<f64, N>) -> SMatrix<f64, N, N> {
        self.mass_matrix_generic(q)
    }

    fn joint_mass_and_bias(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> (SMatrix<f64, N, N>, SVector<f64, N>) {
        (self.mass_matrix_generic(q), self.bias_torque(q, qd))
    }

    fn joint_friction(&self) -> &Friction<N> {
        &self.friction
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spatial::models::wam4;
    use proptest::prelude::*;

    /// Standard DH: Rz(θ) Tz(d) Tx(a) Rx(α), as 4×4.
    fn dh(theta: f64, d: f64, a: f64, alpha: f64) -> nalgebra::Matrix4<f64> {
        let (ct, st, ca, sa) = (theta.cos(), theta.sin(), alpha.cos(), alpha.sin());
        nalgebra::Matrix4::new(
            ct,
            -st * ca,
            st * sa,
            a * ct,
            st,
            ct * ca,
            -ct * sa,
            a * st,
            0.0,
            sa,
            ca,
            d,
            0.0,
            0.0,
            0.0,
            1.0,
        )
    }

    fn state() -> impl Strategy<Value = (SVector<f64, 4>, SVector<f64, 4>)> {
        (prop::array::uniform4(-3.0..3.0f64), prop::array::uniform4(-3.0..3.0f64))
            .prop_map(|(q, v)| (SVector::from(q), SVector::from(v)))
    }

    /// The unforced, frictionless WAM swinging under gravity for 5 s, integrated by the plants'
    /// RK4: its energy (kinetic plus potential) drifts by what RK4's truncation error allows and
    /// no more. The drift shrinks at RK4's order when the step halves (measured: 1.4e-5 J at
    /// 1 kHz, 4.3e-7 J at 2 kHz, of a 5.4 J total), which an inconsistent model (a bias that is
    /// not M's Christoffel terms, a gravity that is not the potential's gradient) cannot do.
    #[test]
    fn the_wam_swinging_under_gravity_conserves_energy_at_rk4s_order() {
        use crate::integrate::{step, Integrator, StepInput};
        use crate::ArmState;
        let w = wam4().chain;
        let start = ArmState {
            q: SVector::<f64, 4>::new(0.3, 0.9, -0.4, 1.4),
            qd: SVector::<f64, 4>::new(1.0, -0.5, 2.0, 0.0),
        };
        let e0 = w.energy(&start.q, &start.qd);
        let drift = |h: f64| {
            let (mut s, mut worst) = (start, 0.0f64);
            for k in 0..(5.0 / h).round() as usize {
                let zero = |_: f64, _: &ArmState<4>| SVector::<f64, 4>::zeros();
                s = step(&w, Integrator::Rk4, &s, k as f64 * h, h, &StepInput { tau: SVector::zeros() }, zero)
                    .expect("step");
                worst = worst.max((w.energy(&s.q, &s.qd) - e0).abs());
            }
            assert!(s.qd.norm() > 0.5, "the arm came to rest: nothing was tested");
            worst
        };
        let (coarse, fine) = (drift(1e-3), drift(5e-4));
        assert!(coarse < 5e-5, "energy drifted by {coarse:e} J of {e0} J at 1 kHz");
        // Fourth order would be 16×; at least 8× (third order) from a consistent model.
        assert!(
            fine < coarse / 8.0,
            "halving the step cut the drift only {:.1}× ({coarse:e} → {fine:e} J)",
            coarse / fine
        );
    }

    proptest! {
        /// The URDF model's tool is where Barrett's DH table puts it (libbarrett's wam4.conf).
        #[test]
        fn the_wam_urdf_is_barretts_dh_table((q, _) in state()) {
            let w = wam4().chain;
            let half = std::f64::consts::FRAC_PI_2;
            let t = dh(q[0], 0.0, 0.0, -half) * dh(q[1], 0.0, 0.0, half) * dh(q[2], 0.55, 0.045, -half)
                * dh(q[3], 0.0, -0.045, half) * dh(0.0, 0.36, 0.0, 0.0);
            let x = w.tool_position(&q);
            prop_assert!((x - Vector3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)])).norm() < 1e-12, "{x} vs {t}");
        }

        /// J is ∂x/∂q: each column is the dual-number derivative of the tool position, and J̇
        /// that of J along q̇.
        #[test]
        fn jacobian_is_the_derivative_of_the_tool_position((q, v) in state()) {
            let w = wam4().chain;
            let j = w.position_jacobian(&q);
            for k in 0..4 {
                let mut e = SVector::<f64, 4>::zeros();
                e[k] = 1.0;
                let dx = w.tool_position(&crate::linalg::seed(&q, &e)).map(|d| d.eps);
                prop_assert!((dx - j.column(k)).norm() < 1e-12);
            }
            let h = 1e-6;
            let fd = (w.position_jacobian(&(q + v * h)) - w.position_jacobian(&(q - v * h))) / (2.0 * h);
            prop_assert!((w.position_jacobian_dot(&q, &v) - fd).norm() < 1e-7);
        }

        /// M is positive definite, and the velocity terms do no work beyond what Ṁ says:
        /// q̇ᵀ C q̇ = ½ q̇ᵀ Ṁ q̇ (the skew symmetry of Ṁ − 2C along q̇, energy conservation).
        #[test]
        fn mass_matrix_is_positive_definite_and_the_bias_conserves_energy((q, v) in state()) {
            let w = wam4().chain;
            let m = w.mass_matrix_generic(&q);
            prop_assert!(m.symmetric_eigenvalues().min() > 1e-4);
            let c_qd = w.inverse_dynamics(&q, &v, &SVector::zeros(), false);
            let half_mdot = 0.5 * v.dot(&(w.mass_matrix_dot(&q, &v) * v));
            prop_assert!((v.dot(&c_qd) - half_mdot).abs() < 1e-10 * (1.0 + half_mdot.abs()));
        }

        /// Gravity is the gradient of the potential energy Σ mᵢ g·cᵢ (finite differences).
        #[test]
        fn gravity_torque_is_the_potential_energys_gradient((q, _) in state()) {
            let w = wam4().chain;
            let potential = |q: &SVector<f64, 4>| w.energy(q, &SVector::zeros());
            let g = w.bias_torque(&q, &SVector::zeros());
            let h = 1e-6;
            for k in 0..4 {
                let mut e = SVector::<f64, 4>::zeros();
                e[k] = h;
                let fd = (potential(&(q + e)) - potential(&(q - e))) / (2.0 * h);
                prop_assert!((g[k] - fd).abs() < 1e-6, "joint {k}: {} vs {fd}", g[k]);
            }
        }
    }

    /// The end stops hold a joint driven into its limit: the desk device's elbow, pushed toward
    /// straight by a constant torque from rest (the arm weightless, lightly damped), arrives at
    /// its −0.2 rad limit and stays within 0.05 rad past it for 6 s while the rest of the arm
    /// swings on the push's reaction, and the stop never adds energy: the arm's energy stays
    /// below the work the push did. Within the limits the stops add nothing.
    #[test]
    fn the_end_stops_hold_a_joint_driven_into_its_limit() {
        use crate::integrate::{step_with, StepInput};
        let mut touch = crate::spatial::models::touch3().chain;
        (touch.gravity, touch.friction.viscous) = (Vector3::zeros(), [0.002; 3]);
        let upper = touch.joints[2].limits.1;
        let mut s = crate::ArmState::at_rest(SVector::<f64, 3>::new(0.0, 0.5, upper - 0.3));
        let tau = SVector::<f64, 3>::new(0.0, 0.0, 0.02);
        let (h, mut deepest, mut arrived) = (1e-3, f64::NEG_INFINITY, None);
        let (mut work, e0) = (0.0, touch.energy(&s.q, &s.qd));
        for k in 0..6000 {
            let ext = |_: f64, st: &crate::ArmState<3>, m: &SMatrix<f64, 3, 3>| touch.limit_torque(&st.q, &st.qd, m);
            let before = s.q;
            s = step_with(&touch, crate::StepConfig::default(), &s, k as f64 * h, h, &StepInput { tau }, ext, None)
                .expect("finite");
            work += tau.dot(&(s.q - before));
            deepest = deepest.max(s.q[2] - upper);
            if s.q[2] > upper && arrived.is_none() {
                arrived = Some(k);
            }
            assert!(touch.energy(&s.q, &s.qd) - e0 <= work + 1e-12, "the stop added energy at tick {k}");
        }
        assert!(arrived.is_some_and(|k| k < 2000), "the elbow did not reach its stop: {arrived:?}");
        assert!(deepest < 0.05, "the elbow went {deepest} rad past its stop");
        let inside = SVector::<f64, 3>::new(0.0, 0.5, -1.0);
        assert!(!touch.past_a_limit(&inside));
        let none = touch.limit_torque(&inside, &SVector::<f64, 3>::repeat(1.0), &SMatrix::<f64, 3, 3>::identity());
        assert_eq!(none, SVector::<f64, 3>::zeros());
    }

    /// The desk device's position inverse finds the pose back from nearby starts (the last
    /// sample's pose, as a served master's is), on the branch it started on, to 1e-9 rad; and it
    /// refuses a point out of reach rather than returning a pose that is not there.
    #[test]
    fn the_desk_devices_inverse_finds_its_pose_back_and_refuses_the_unreachable() {
        let touch = crate::spatial::models::touch3().chain;
        let mut worst = 0.0f64;
        for i in 0..200 {
            let a = i as f64 * 0.37;
            let q = SVector::<f64, 3>::new(0.6 * a.sin(), 0.35 + 0.3 * (1.3 * a).cos(), -1.2 + 0.3 * (0.7 * a).sin());
            let near = q + SVector::<f64, 3>::new(0.05 * a.cos(), -0.04, 0.03 * (2.0 * a).sin());
            let (found, j) = touch.inverse_position(&touch.tool_position(&q), &near).expect("a reachable point");
            assert_eq!(j, touch.position_jacobian(&found), "J is not the found pose's");
            worst = worst.max((found - q).amax());
        }
        assert!(worst < 1e-9, "found poses off by {worst} rad");
        let q0 = SVector::<f64, 3>::new(0.0, 0.7, -1.2);
        assert_eq!(touch.inverse_position(&Vector3::new(2.0, 0.0, 0.0), &q0), None, "2 m is out of reach");
        assert_eq!(touch.inverse_position(&Vector3::new(f64::NAN, 0.0, 0.0), &q0), None);
    }
}
