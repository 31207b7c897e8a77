//! The two-link planar Barrett WAM of the thesis' Chapter 4 experiments, (4.69)–(4.71):
//! joints 1 and 4 of the WAM with joints 2 and 3 locked, l₁ = 0.558 m, l₄ = 0.32 m,
//! p₁ = 0.6786, p₂ = 0.1539, p₃ = 0.0668 kg·m², f_d = f_s = 8, no gravity (planar).
//!
//! # The Coriolis terms of (4.71) (SPEC trap 1)
//!
//! (4.71) prints the inertia
//!
//! M = [p₁ + 2p₂ sin q₄, p₃ + p₂ sin q₄; p₃ + p₂ sin q₄, p₃]
//!
//! but Coriolis terms −p₂ sin(q₄)[q̇₄, q̇₁+q̇₄; −q̇₁, 0], which are the Christoffel terms of an
//! inertia in **cos** q₄. With the printed pair, Ṁ − 2C is not skew symmetric and the
//! unforced, frictionless arm gains or loses energy (tested below). We keep the printed
//! inertia, whose shape the identified parameters belong to, and derive C from it:
//!
//! C = p₂ cos(q₄) [q̇₄, q̇₁ + q̇₄; −q̇₁, 0]   ([`CoriolisForm::Christoffel`], the default).
//!
//! The printed C stays available as [`CoriolisForm::Printed`] to show the failure.
//! The printed inertia is the standard two-link inertia with the elbow angle measured 90° away
//! from the kinematic zero of (4.69); it is positive definite for every q₄
//! (det M = p₁p₃ − p₃² − p₂² sin² q₄ ≥ 0.0171 kg²m⁴).

use crate::arm::{Arm, Friction};
use crate::kinematics::PlanarChain;
use crate::Real;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};

/// Which Coriolis/centripetal terms the model uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CoriolisForm {
    /// Derived from the printed inertia by Christoffel symbols (energy consistent).
    #[default]
    Christoffel,
    /// As printed in (4.71): inconsistent with the printed inertia; for comparison only.
    Printed,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Wam2 {
    pub chain: PlanarChain<2>,
    pub p1: f64,
    pub p2: f64,
    pub p3: f64,
    pub friction: Friction<2>,
    pub coriolis: CoriolisForm,
}

impl Wam2 {
    pub const L1: f64 = 0.558;
    pub const L4: f64 = 0.32;
    pub const P1: f64 = 0.6786;
    pub const P2: f64 = 0.1539;
    pub const P3: f64 = 0.0668;
    pub const FRICTION: f64 = 8.0;

    /// The identified model of the thesis, friction included.
    pub fn thesis() -> Self {
        Self {
            chain: PlanarChain::new([Self::L1, Self::L4]),
            p1: Self::P1,
            p2: Self::P2,
            p3: Self::P3,
            friction: Friction { viscous: [Self::FRICTION; 2], coulomb: [Self::FRICTION; 2] },
            coriolis: CoriolisForm::Christoffel,
        }
    }

    pub fn without_friction(mut self) -> Self {
        self.friction = Friction::NONE;
        self
    }

    /// The thesis' model with its viscous friction but no Coulomb friction (the plant of the
    /// shipped non-seed scenarios).
    pub fn without_coulomb(mut self) -> Self {
        self.friction.coulomb = [0.0; 2];
        self
    }

    pub fn with_coriolis(mut self, form: CoriolisForm) -> Self {
        self.coriolis = form;
        self
    }

    /// The thesis' start pose (4.68) for joints 1 and 4: q = (−45°, 100°).
    pub fn start_pose() -> SVector<f64, 2> {
        Vector2::new((-45f64).to_radians(), 100f64.to_radians())
    }

    /// C as printed in (4.71).
    pub fn printed_coriolis(&self, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> Matrix2<f64> {
        let s = self.p2 * q[1].sin();
        Matrix2::new(-s * qd[1], -s * (qd[0] + qd[1]), s * qd[0], 0.0)
    }

    /// The printed inertia from sin q₄ (what [`Arm::mass_matrix_generic`] computes for `f64`).
    fn inertia(&self, sin_q4: f64) -> Matrix2<f64> {
        let m12 = sin_q4 * self.p2 + self.p3;
        Matrix2::new(sin_q4 * (2.0 * self.p2) + self.p1, m12, m12, self.p3)
    }

    /// Σ_k ∂M/∂q_k v_k from cos q₄: the dual-number derivative of the printed inertia written
    /// out operation for operation (sin(q₄ + v₄ε) = sin q₄ + v₄ cos q₄ ε, then the same products),
    /// so that it is the generic path's Ṁ to the bit at the cost of one cosine.
    fn inertia_derivative(&self, cos_q4: f64, v: &SVector<f64, 2>) -> Matrix2<f64> {
        let e = v[1] * cos_q4;
        let m12 = e * self.p2;
        Matrix2::new(e * (2.0 * self.p2), m12, m12, 0.0)
    }

    /// C of the model's [`CoriolisForm`], given cos q₄.
    fn coriolis_given(&self, cos_q4: f64, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> Matrix2<f64> {
        match self.coriolis {
            CoriolisForm::Christoffel => crate::arm::christoffel_from(|v| self.inertia_derivative(cos_q4, v), qd),
            CoriolisForm::Printed => self.printed_coriolis(q, qd),
        }
    }

    /// M, Ṁ and C q̇ from one sine and cosine of q₄.
    fn terms(&self, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> (Matrix2<f64>, Matrix2<f64>, Vector2<f64>) {
        let (sin_q4, cos_q4) = q[1].sin_cos();
        let c = self.coriolis_given(cos_q4, q, qd);
        (self.inertia(sin_q4), self.inertia_derivative(cos_q4, qd), c * qd + self.gravity(q))
    }

    /// The Christoffel C of the printed inertia in closed form (cross-checks the generic
    /// derivation).
    pub fn consistent_coriolis_closed_form(&self, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> Matrix2<f64> {
        let c = self.p2 * q[1].cos();
        Matrix2::new(c * qd[1], c * (qd[0] + qd[1]), -c * qd[0], 0.0)
    }
}

impl Arm<2> for Wam2 {
    fn chain(&self) -> &PlanarChain<2> {
        &self.chain
    }

    fn mass_matrix_generic<D: Real>(&self, q: &SVector<D, 2>) -> SMatrix<D, 2, 2> {
        let s = q[1].sin();
        let m11 = s * (2.0 * self.p2) + self.p1;
        let m12 = s * self.p2 + self.p3;
        let m22 = D::from(self.p3);
        SMatrix::<D, 2, 2>::new(m11, m12, m12, m22)
    }

    fn friction(&self) -> &Friction<2> {
        &self.friction
    }

    fn mass_matrix_dot(&self, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> Matrix2<f64> {
        self.inertia_derivative(q[1].cos(), qd)
    }

    fn coriolis_matrix(&self, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> Matrix2<f64> {
        self.coriolis_given(q[1].cos(), q, qd)
    }

    fn inertia_and_bias(
        &self,
        q: &SVector<f64, 2>,
        qd: &SVector<f64, 2>,
    ) -> (Matrix2<f64>, Matrix2<f64>, Vector2<f64>) {
        self.terms(q, qd)
    }

    fn mass_and_bias(&self, q: &SVector<f64, 2>, qd: &SVector<f64, 2>) -> (Matrix2<f64>, Vector2<f64>) {
        let (m, _, bias) = self.terms(q, qd);
        (m, bias)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn skew_defect(arm: &Wam2, q: &Vector2<f64>, qd: &Vector2<f64>) -> f64 {
        let n = arm.mass_matrix_dot(q, qd) - 2.0 * arm.coriolis_matrix(q, qd);
        (n + n.transpose()).norm()
    }

    #[test]
    fn derived_coriolis_matches_its_closed_form() {
        let arm = Wam2::thesis();
        for &(q1, q4, w1, w4) in &[(0.1, 0.2, 1.0, -2.0), (-0.8, 1.7, 0.3, 0.9), (2.0, -1.0, -1.5, 0.4)] {
            let (q, qd) = (Vector2::new(q1, q4), Vector2::new(w1, w4));
            let d = arm.coriolis_matrix(&q, &qd) - arm.consistent_coriolis_closed_form(&q, &qd);
            assert!(d.norm() < 1e-14, "{d}");
        }
    }

    proptest! {
        #[test]
        fn christoffel_form_makes_mdot_minus_2c_skew(q1 in -3.2..3.2f64, q4 in -3.2..3.2f64,
                                                     w1 in -5.0..5.0f64, w4 in -5.0..5.0f64) {
            let arm = Wam2::thesis();
            prop_assert!(skew_defect(&arm, &Vector2::new(q1, q4), &Vector2::new(w1, w4)) < 1e-12);
        }

        /// The closed-form Ṁ, C and bias are the dual-number path's to the bit (the integrator
        /// and the task model use them; a session's outputs must not move by a bit).
        #[test]
        fn closed_form_terms_are_the_dual_number_paths_to_the_bit(q1 in -3.2..3.2f64, q4 in -10.0..10.0f64,
                                                                   w1 in -5.0..5.0f64, w4 in -5.0..5.0f64) {
            for form in [CoriolisForm::Christoffel, CoriolisForm::Printed] {
                let arm = Wam2::thesis().with_coriolis(form);
                let (q, qd) = (Vector2::new(q1, q4), Vector2::new(w1, w4));
                let dual_dm = |v: &Vector2<f64>| arm.mass_matrix_generic(&crate::linalg::seed(&q, v)).map(|d| d.eps);
                let c = match form {
                    CoriolisForm::Christoffel => crate::arm::christoffel_from(dual_dm, &qd),
                    CoriolisForm::Printed => arm.printed_coriolis(&q, &qd),
                };
                let (m, mdot, bias) = arm.inertia_and_bias(&q, &qd);
                // Compared as printed: -0.0 and 0.0 differ there, as their bits do.
                let bits = |x: &dyn std::fmt::Debug| format!("{x:?}");
                prop_assert_eq!(bits(&m), bits(&arm.mass_matrix_generic(&q)));
                prop_assert_eq!(bits(&mdot), bits(&dual_dm(&qd)));
                prop_assert_eq!(bits(&arm.mass_matrix_dot(&q, &qd)), bits(&dual_dm(&qd)));
                prop_assert_eq!(bits(&arm.coriolis_matrix(&q, &qd)), bits(&c));
                prop_assert_eq!(bits(&bias), bits(&(c * qd + arm.gravity(&q))));
                prop_assert_eq!(bits(&arm.mass_and_bias(&q, &qd)), bits(&(m, bias)));
            }
        }

        #[test]
        fn printed_inertia_is_positive_definite(q4 in -10.0..10.0f64) {
            let m = Wam2::thesis().mass_matrix(&Vector2::new(0.0, q4));
            prop_assert!(m[(0, 0)] > 0.0 && m.determinant() >= 0.0171);
        }
    }

    #[test]
    fn printed_coriolis_breaks_skew_symmetry() {
        let arm = Wam2::thesis().with_coriolis(CoriolisForm::Printed);
        // cos q₄ ≠ 0 and q̇ ≠ 0: the printed terms are those of a cos-inertia.
        let d = skew_defect(&arm, &Vector2::new(0.3, 1.0), &Vector2::new(1.0, 1.0));
        assert!(d > 0.1, "printed C unexpectedly consistent: defect {d}");
    }
}
