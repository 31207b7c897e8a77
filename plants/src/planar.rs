//! A generic n-link planar revolute arm built from its links' physical parameters.
//!
//! M(q) = Σᵢ mᵢ J_{cᵢ}ᵀ J_{cᵢ} + Iᵢ J_{ωᵢ}ᵀ J_{ωᵢ}, with J_{cᵢ} the Jacobian of link i's centre
//! of mass and J_{ωᵢ} = [1 … 1 0 … 0] (the first i + 1 joints turn link i). Coriolis terms come
//! from the Christoffel symbols ([`crate::arm::christoffel_coriolis`]); gravity from the
//! potential Σ mᵢ (−g·cᵢ) when the plane is not horizontal.

use crate::arm::{Arm, Friction};
use crate::kinematics::PlanarChain;
use crate::Real;
use nalgebra::{SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};

/// One link: length (m), mass (kg), centre of mass at `com` metres from its joint along the
/// link, and moment of inertia `inertia` (kg·m²) about its centre of mass, normal to the plane.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkParams {
    pub length: f64,
    pub mass: f64,
    pub com: f64,
    pub inertia: f64,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlanarArm<const N: usize> {
    pub chain: PlanarChain<N>,
    pub links: [LinkParams; N],
    pub friction: Friction<N>,
    /// Gravitational acceleration in the arm's plane (m/s²); zero for a horizontal plane.
    pub gravity: [f64; 2],
}

impl<const N: usize> PlanarArm<N> {
    pub fn new(links: [LinkParams; N]) -> Self {
        Self { chain: PlanarChain::new(links.map(|l| l.length)), links, friction: Friction::NONE, gravity: [0.0, 0.0] }
    }

    pub fn with_friction(mut self, friction: Friction<N>) -> Self {
        self.friction = friction;
        self
    }

    pub fn with_gravity(mut self, g: [f64; 2]) -> Self {
        self.gravity = g;
        self
    }

    fn com_fraction(&self, i: usize) -> f64 {
        self.links[i].com / self.links[i].length
    }

    /// Potential energy −Σ mᵢ g·cᵢ(q).
    pub fn potential_energy(&self, q: &SVector<f64, N>) -> f64 {
        let g = Vector2::new(self.gravity[0], self.gravity[1]);
        (0..N).map(|i| -self.links[i].mass * g.dot(&self.chain.point(q, i, self.com_fraction(i)))).sum()
    }
}

impl<const N: usize> Arm<N> for PlanarArm<N> {
    fn chain(&self) -> &PlanarChain<N> {
        &self.chain
    }

    fn mass_matrix_generic<D: Real>(&self, q: &SVector<D, N>) -> SMatrix<D, N, N> {
        let mut m = SMatrix::<D, N, N>::zeros();
        for i in 0..N {
            let l = &self.links[i];
            let jc = self.chain.point_jacobian(q, i, self.com_fraction(i));
            m += jc.transpose() * jc * D::from(l.mass);
            for r in 0..=i {
                for c in 0..=i {
                    m[(r, c)] += D::from(l.inertia);
                }
            }
        }
        m
    }

    fn friction(&self) -> &Friction<N> {
        &self.friction
    }

    fn gravity(&self, q: &SVector<f64, N>) -> SVector<f64, N> {
        let g = Vector2::new(self.gravity[0], self.gravity[1]);
        let mut tau = SVector::<f64, N>::zeros();
        for i in 0..N {
            let jc = self.chain.point_jacobian(q, i, self.com_fraction(i));
            tau -= jc.transpose() * g * self.links[i].mass;
        }
        tau
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix2, Vector2};

    fn link(length: f64, mass: f64, com: f64, inertia: f64) -> LinkParams {
        LinkParams { length, mass, com, inertia }
    }

    /// Hand-derived two-link closed form (Spong & Vidyasagar, §6.4).
    #[test]
    fn two_link_matches_the_textbook_closed_form() {
        let (l1, m1, c1, i1) = (0.5, 3.0, 0.2, 0.04);
        let (l2, m2, c2, i2) = (0.4, 1.5, 0.15, 0.02);
        let arm = PlanarArm::new([link(l1, m1, c1, i1), link(l2, m2, c2, i2)]).with_gravity([0.0, -9.81]);
        let q = Vector2::<f64>::new(0.4, -1.1);
        let qd = Vector2::new(1.3, -0.7);
        let cq = q[1].cos();
        let a = m1 * c1 * c1 + m2 * (l1 * l1 + c2 * c2) + i1 + i2;
        let b = m2 * l1 * c2;
        let d = m2 * c2 * c2 + i2;
        let m = Matrix2::new(a + 2.0 * b * cq, d + b * cq, d + b * cq, d);
        assert!((arm.mass_matrix(&q) - m).norm() < 1e-12);
        let h = -b * q[1].sin();
        let c = Matrix2::new(h * qd[1], h * (qd[0] + qd[1]), -h * qd[0], 0.0);
        assert!((arm.coriolis_matrix(&q, &qd) - c).norm() < 1e-12);
        let g = 9.81;
        let g1 = (m1 * c1 + m2 * l1) * g * q[0].cos() + m2 * c2 * g * (q[0] + q[1]).cos();
        let g2 = m2 * c2 * g * (q[0] + q[1]).cos();
        assert!((arm.gravity(&q) - Vector2::new(g1, g2)).norm() < 1e-12);
    }

    #[test]
    fn three_link_mass_matrix_matches_hand_derivation() {
        // For three links, M₃₃ = m₃c₃² + I₃ and M₂₃ = m₃(c₃² + l₂c₃ cos q₃) + I₃ (hand-derived).
        let links = [link(0.4, 2.0, 0.2, 0.03), link(0.35, 1.2, 0.15, 0.02), link(0.2, 0.5, 0.1, 0.004)];
        let arm = PlanarArm::new(links);
        let q = SVector::<f64, 3>::new(0.2, 0.9, -0.6);
        let m = arm.mass_matrix(&q);
        let (l2, m3, c3, i3) = (0.35, 0.5, 0.1, 0.004);
        assert!((m[(2, 2)] - (m3 * c3 * c3 + i3)).abs() < 1e-14);
        assert!((m[(1, 2)] - (m3 * (c3 * c3 + l2 * c3 * q[2].cos()) + i3)).abs() < 1e-14);
        // M₁₃ = m₃(c₃² + l₂c₃cos q₃ + l₁c₃cos(q₂+q₃)) + I₃
        let l1 = 0.4;
        let m13 = m3 * (c3 * c3 + l2 * c3 * q[2].cos() + l1 * c3 * (q[1] + q[2]).cos()) + i3;
        assert!((m[(0, 2)] - m13).abs() < 1e-14);
        assert!(m.symmetric_eigenvalues().min() > 0.0);
    }
}
