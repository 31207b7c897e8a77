//! Kinematics of a planar revolute chain: positions of every joint and of any point along a
//! link, their Jacobians and the Jacobians' time derivatives, all in closed form.
//!
//! Joint `i` rotates link `i`; the absolute angle of link `i` is θᵢ = q₀ + … + qᵢ. This is the
//! convention of (4.69)–(4.70): x = l₁cos q₁ + l₄cos(q₁+q₄), y = l₁sin q₁ + l₄sin(q₁+q₄).
//! (The thesis prints l₂ in (4.69) and l₄ in (4.70); both mean the second link, l₄ = 0.32 m.)

use crate::Real;
use nalgebra::{SMatrix, SVector, Vector2};

/// cos θᵢ and sin θᵢ of a chain's absolute link angles at one configuration
/// ([`PlanarChain::angles`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinkAngles<D, const N: usize> {
    pub cos: [D; N],
    pub sin: [D; N],
}

/// A planar chain of `N` revolute joints, link `i` of length `lengths[i]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarChain<const N: usize> {
    pub lengths: [f64; N],
}

impl<const N: usize> PlanarChain<N> {
    pub fn new(lengths: [f64; N]) -> Self {
        Self { lengths }
    }

    /// Absolute link angles θᵢ = Σ_{k≤i} q_k.
    pub fn absolute_angles<D: Real>(q: &SVector<D, N>) -> [D; N] {
        let mut th = [D::zero(); N];
        let mut acc = D::zero();
        for i in 0..N {
            acc += q[i];
            th[i] = acc;
        }
        th
    }

    /// Cosines and sines of the absolute link angles at `q`: what every point, Jacobian and J̇
    /// of the chain is built of. Computing them once per state, not once per term, is most of
    /// the cost of a two-link model (each θᵢ appears in every column of J up to link i).
    pub fn angles<D: Real>(q: &SVector<D, N>) -> LinkAngles<D, N> {
        let th = Self::absolute_angles(q);
        LinkAngles { cos: th.map(|t| t.cos()), sin: th.map(|t| t.sin()) }
    }

    /// Position of the point at fraction `s ∈ [0, 1]` along link `link` (0 = its joint,
    /// 1 = the next joint or the end effector).
    pub fn point<D: Real>(&self, q: &SVector<D, N>, link: usize, s: f64) -> Vector2<D> {
        self.point_at(&Self::angles(q), link, s)
    }

    /// [`Self::point`] from the angles' cosines and sines.
    pub fn point_at<D: Real>(&self, a: &LinkAngles<D, N>, link: usize, s: f64) -> Vector2<D> {
        let mut p = Vector2::new(D::zero(), D::zero());
        for i in 0..=link {
            let l = if i == link { self.lengths[i] * s } else { self.lengths[i] };
            p[0] += a.cos[i] * l;
            p[1] += a.sin[i] * l;
        }
        p
    }

    /// Jacobian ∂p/∂q of the point at fraction `s` along link `link` (columns beyond the link
    /// are zero: those joints do not move it).
    pub fn point_jacobian<D: Real>(&self, q: &SVector<D, N>, link: usize, s: f64) -> SMatrix<D, 2, N> {
        self.point_jacobian_at(&Self::angles(q), link, s)
    }

    /// [`Self::point_jacobian`] from the angles' cosines and sines.
    pub fn point_jacobian_at<D: Real>(&self, a: &LinkAngles<D, N>, link: usize, s: f64) -> SMatrix<D, 2, N> {
        let mut j = SMatrix::<D, 2, N>::zeros();
        for k in 0..=link {
            for i in k..=link {
                let l = if i == link { self.lengths[i] * s } else { self.lengths[i] };
                j[(0, k)] -= a.sin[i] * l;
                j[(1, k)] += a.cos[i] * l;
            }
        }
        j
    }

    /// J̇ = d/dt ∂p/∂q along q̇, in closed form.
    pub fn point_jacobian_dot(
        &self,
        q: &SVector<f64, N>,
        qd: &SVector<f64, N>,
        link: usize,
        s: f64,
    ) -> SMatrix<f64, 2, N> {
        self.point_jacobian_dot_at(&Self::angles(q), qd, link, s)
    }

    /// [`Self::point_jacobian_dot`] from the angles' cosines and sines.
    pub fn point_jacobian_dot_at(
        &self,
        a: &LinkAngles<f64, N>,
        qd: &SVector<f64, N>,
        link: usize,
        s: f64,
    ) -> SMatrix<f64, 2, N> {
        let thd = Self::absolute_angles(qd);
        let mut jd = SMatrix::<f64, 2, N>::zeros();
        for k in 0..=link {
            for (i, &w) in thd.iter().enumerate().take(link + 1).skip(k) {
                let l = if i == link { self.lengths[i] * s } else { self.lengths[i] };
                jd[(0, k)] -= a.cos[i] * w * l;
                jd[(1, k)] -= a.sin[i] * w * l;
            }
        }
        jd
    }

    /// End-effector position (end of the last link).
    pub fn end_effector<D: Real>(&self, q: &SVector<D, N>) -> Vector2<D> {
        self.point(q, N - 1, 1.0)
    }

    pub fn jacobian<D: Real>(&self, q: &SVector<D, N>) -> SMatrix<D, 2, N> {
        self.point_jacobian(q, N - 1, 1.0)
    }

    pub fn jacobian_dot(&self, q: &SVector<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, 2, N> {
        self.point_jacobian_dot(q, qd, N - 1, 1.0)
    }

    pub fn end_effector_at<D: Real>(&self, a: &LinkAngles<D, N>) -> Vector2<D> {
        self.point_at(a, N - 1, 1.0)
    }

    pub fn jacobian_at<D: Real>(&self, a: &LinkAngles<D, N>) -> SMatrix<D, 2, N> {
        self.point_jacobian_at(a, N - 1, 1.0)
    }

    pub fn jacobian_dot_at(&self, a: &LinkAngles<f64, N>, qd: &SVector<f64, N>) -> SMatrix<f64, 2, N> {
        self.point_jacobian_dot_at(a, qd, N - 1, 1.0)
    }

    /// Positions of the base, every joint and the end effector: `N + 1` points after the base.
    /// Index 0 is the base (origin), index `i` the far end of link `i - 1`.
    pub fn joint_positions(&self, q: &SVector<f64, N>) -> [Vector2<f64>; 8] {
        assert!(N < 8, "joint_positions supports chains of up to 7 links");
        let mut out = [Vector2::zeros(); 8];
        for (i, o) in out.iter_mut().enumerate().skip(1).take(N) {
            *o = self.point(q, i - 1, 1.0);
        }
        out
    }

    /// Midpoint of every link.
    pub fn link_midpoints(&self, q: &SVector<f64, N>) -> [Vector2<f64>; N] {
        let mut out = [Vector2::zeros(); N];
        for (i, o) in out.iter_mut().enumerate() {
            *o = self.point(q, i, 0.5);
        }
        out
    }

    /// Joint torques τ = J_pᵀ F of a planar force `f` (N) applied at the point at fraction `s`
    /// along link `link`: how an external task-space wrench at any point of the arm (a hand on
    /// the handle, a contact on a link) enters the joint-space dynamics.
    pub fn wrench_torque(&self, q: &SVector<f64, N>, link: usize, s: f64, f: &Vector2<f64>) -> SVector<f64, N> {
        self.point_jacobian(q, link, s).transpose() * f
    }

    /// Longest reach of the chain, Σ lᵢ.
    pub fn reach(&self) -> f64 {
        self.lengths.iter().sum()
    }
}

impl PlanarChain<2> {
    /// Inverse kinematics of a two-link chain: the joint angles that put the end effector at
    /// `x`, on the elbow branch whose q₂ has the sign of `elbow` (the branch a session started
    /// on). None when `x` is out of reach.
    pub fn inverse(&self, x: &Vector2<f64>, elbow: f64) -> Option<SVector<f64, 2>> {
        let [l1, l2] = self.lengths;
        let c2 = (x.norm_squared() - l1 * l1 - l2 * l2) / (2.0 * l1 * l2);
        if !(-1.0..=1.0).contains(&c2) {
            return None;
        }
        let q2 = c2.acos().copysign(if elbow < 0.0 { -1.0 } else { 1.0 });
        let q1 = x[1].atan2(x[0]) - (l2 * q2.sin()).atan2(l1 + l2 * q2.cos());
        Some(SVector::<f64, 2>::new(q1, q2))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2 as V2;

    #[test]
    fn two_link_matches_thesis_4_69_and_4_70() {
        let c = PlanarChain::new([0.558, 0.32]);
        let q = SVector::<f64, 2>::new(-45f64.to_radians(), 100f64.to_radians());
        let (q1, q4) = (q[0], q[1]);
        let x = V2::new(0.558 * q1.cos() + 0.32 * (q1 + q4).cos(), 0.558 * q1.sin() + 0.32 * (q1 + q4).sin());
        assert!((c.end_effector(&q) - x).norm() < 1e-15);
        let j = c.jacobian(&q);
        let jt = SMatrix::<f64, 2, 2>::new(
            -0.558 * q1.sin() - 0.32 * (q1 + q4).sin(),
            -0.32 * (q1 + q4).sin(),
            0.558 * q1.cos() + 0.32 * (q1 + q4).cos(),
            0.32 * (q1 + q4).cos(),
        );
        assert!((j - jt).norm() < 1e-15);
    }

    #[test]
    fn two_link_inverse_kinematics_inverts_the_forward() {
        let c = PlanarChain::new([0.558, 0.32]);
        for &(q1, q2) in &[(-0.785, 1.745), (0.3, -1.2), (2.5, 0.4), (-3.0, -2.9)] {
            let q = SVector::<f64, 2>::new(q1, q2);
            let back = c.inverse(&c.end_effector(&q), q2).unwrap();
            assert!((c.end_effector(&back) - c.end_effector(&q)).norm() < 1e-12);
            assert!((back[1] - q2).abs() < 1e-9, "wrong elbow branch");
        }
        assert!(c.inverse(&Vector2::new(1.0, 0.0), 1.0).is_none(), "beyond reach");
        assert!(c.inverse(&Vector2::new(0.1, 0.0), 1.0).is_none(), "inside the inner hole");
    }

    /// Virtual work: a force at a point does work F·ṗ = F·J q̇ = τ·q̇.
    #[test]
    fn wrench_torque_does_the_same_work_as_the_force() {
        let c = PlanarChain::new([0.4, 0.3, 0.2]);
        let q = SVector::<f64, 3>::new(0.3, -0.7, 1.1);
        let qd = SVector::<f64, 3>::new(0.5, 1.5, -2.0);
        let f = Vector2::new(2.0, -1.0);
        for link in 0..3 {
            let tau = c.wrench_torque(&q, link, 0.5, &f);
            let pdot = c.point_jacobian(&q, link, 0.5) * qd;
            assert!((tau.dot(&qd) - f.dot(&pdot)).abs() < 1e-12);
            // Joints beyond the link feel nothing.
            for k in link + 1..3 {
                assert_eq!(tau[k], 0.0);
            }
        }
    }

    /// Sines and cosines once per angle give every term the same bits as one sine or cosine per
    /// term (the formulation before), so a session's outputs do not move.
    #[test]
    fn shared_angles_give_the_per_term_bits() {
        fn per_term<const N: usize>(
            c: &PlanarChain<N>,
            q: &SVector<f64, N>,
            qd: &SVector<f64, N>,
            link: usize,
            s: f64,
        ) -> (Vector2<f64>, SMatrix<f64, 2, N>, SMatrix<f64, 2, N>) {
            let th = PlanarChain::<N>::absolute_angles(q);
            let thd = PlanarChain::<N>::absolute_angles(qd);
            let len = |i: usize| if i == link { c.lengths[i] * s } else { c.lengths[i] };
            let mut p = Vector2::zeros();
            let (mut j, mut jd) = (SMatrix::<f64, 2, N>::zeros(), SMatrix::<f64, 2, N>::zeros());
            for (i, t) in th.iter().enumerate().take(link + 1) {
                p[0] += t.cos() * len(i);
                p[1] += t.sin() * len(i);
            }
            for k in 0..=link {
                for i in k..=link {
                    j[(0, k)] -= th[i].sin() * len(i);
                    j[(1, k)] += th[i].cos() * len(i);
                    jd[(0, k)] -= th[i].cos() * thd[i] * len(i);
                    jd[(1, k)] -= th[i].sin() * thd[i] * len(i);
                }
            }
            (p, j, jd)
        }
        let c = PlanarChain::new([0.4, 0.3, 0.2]);
        for &(q, qd) in &[([0.3, -0.7, 1.1], [0.5, 1.5, -2.0]), ([-2.9, 3.1, -0.01], [-4.0, 0.0, 7.5])] {
            let (q, qd) = (SVector::<f64, 3>::from(q), SVector::<f64, 3>::from(qd));
            for link in 0..3 {
                for &s in &[0.5, 1.0] {
                    let shared =
                        (c.point(&q, link, s), c.point_jacobian(&q, link, s), c.point_jacobian_dot(&q, &qd, link, s));
                    assert_eq!(format!("{shared:?}"), format!("{:?}", per_term(&c, &q, &qd, link, s)));
                }
            }
        }
    }

    #[test]
    fn jacobian_and_its_derivative_agree_with_dual_numbers() {
        use num_dual::Dual64;
        let c = PlanarChain::new([0.4, 0.3, 0.2]);
        let q = SVector::<f64, 3>::new(0.3, -0.7, 1.1);
        let qd = SVector::<f64, 3>::new(0.5, 1.5, -2.0);
        for link in 0..3 {
            for &s in &[0.5, 1.0] {
                // dp/dt along q̇ with duals must equal J q̇.
                let qdual = SVector::<Dual64, 3>::from_fn(|i, _| Dual64::new(q[i], qd[i]));
                let p = c.point(&qdual, link, s);
                let jqd = c.point_jacobian(&q, link, s) * qd;
                assert!((p[0].eps - jqd[0]).abs() < 1e-12 && (p[1].eps - jqd[1]).abs() < 1e-12);
                // dJ/dt along q̇ with duals must equal the closed-form J̇.
                let jd = c.point_jacobian(&qdual, link, s).map(|d| d.eps);
                let jd_closed = c.point_jacobian_dot(&q, &qd, link, s);
                assert!((jd - jd_closed).norm() < 1e-12);
            }
        }
    }
}
