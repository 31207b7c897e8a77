//! The dynamic target systems that generate the desired trajectory:
//! MIF (4.20)–(4.23), n-dimensional, and UMIF (4.48)–(4.50), 2n-dimensional.
//!
//! ξ̇_d = γ [φ(ξ_p); 0] + η_d                                   (4.20) / (4.48)
//! M_T η̇_d + B_T η_d + K_T λ_d = u                              (4.21) / (4.49)
//! λ_d = ξ_d − ξ_d(t₀) − γ [∫φ(ξ_p) dτ; 0]                       (4.23) / (4.50), anchored
//!
//! with u = F = F_H + F_E for MIF and u = (M̄ M_T⁻¹)⁻¹ F̂ = M_T M̄⁻¹ F̂ for UMIF. The field acts
//! on the position part of ξ_d, its first [`AssistField::DIM`] components (ξ_p, or ξ_{1p} of
//! ξ₁ for UMIF): two for the thesis' planar field, three for a spatial one
//! ([`super::field3::SpatialField`]).
//!
//! # The anchor ξ_d(t₀) (a documented deviation)
//!
//! As printed, (4.23) has no rest position: with γ = 0 it is M_T ξ̈ + B_T ξ̇ + K_T ξ = F (4.25),
//! whose spring pulls the desired trajectory — and so the master handle — to the origin of the
//! task frame, i.e. into the robot's base (where the WAM of (4.69) cannot even reach, since
//! l₁ > l₄). The experiments evidently started at rest where they were. We therefore anchor
//! the spring at the start: λ_d(t₀) = 0. Nothing in the analysis changes (it is a constant
//! shift of coordinates, Appendices A, C, F), and with γ = 1 and no force, η_d stays zero and
//! ξ_d flows exactly along φ.

use super::field::{AssistField, VelocityField};
use nalgebra::SVector;

/// Diagonal target impedance and the assist switch γ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetParams<const K: usize, F = VelocityField> {
    pub m_t: SVector<f64, K>,
    pub b_t: SVector<f64, K>,
    pub k_t: SVector<f64, K>,
    /// γ = 1 when true (assist on), γ = 0 when false.
    pub assist: bool,
    pub field: F,
}

/// The target system's state: ξ_d, η_d and Φ = ∫ φ(ξ_p) dτ (Φ padded with zeros beyond the
/// field's position part, as φ is).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target<const K: usize, F = VelocityField> {
    pub params: TargetParams<K, F>,
    pub xi: SVector<f64, K>,
    pub eta: SVector<f64, K>,
    pub phi_int: SVector<f64, K>,
    pub anchor: SVector<f64, K>,
}

#[derive(Clone, Copy)]
struct Rates<const K: usize> {
    xi: SVector<f64, K>,
    eta: SVector<f64, K>,
    phi: SVector<f64, K>,
}

impl<const K: usize, F: AssistField<K>> Target<K, F> {
    pub fn new(params: TargetParams<K, F>, xi0: SVector<f64, K>) -> Self {
        assert!(K >= F::DIM, "the velocity field needs a position part of {} components", F::DIM);
        Self { params, xi: xi0, eta: SVector::zeros(), phi_int: SVector::zeros(), anchor: xi0 }
    }

    fn gamma(&self) -> f64 {
        if self.params.assist {
            1.0
        } else {
            0.0
        }
    }

    /// γ [φ(ξ_p); 0] (zero with γ = 0): φ once for both ξ̇_d and ∫φ.
    fn field_at(&self, xi: &SVector<f64, K>) -> SVector<f64, K> {
        if !self.params.assist {
            return SVector::zeros();
        }
        self.params.field.phi_of(xi)
    }

    fn lambda_of(&self, xi: &SVector<f64, K>, phi_int: &SVector<f64, K>) -> SVector<f64, K> {
        let mut l = xi - self.anchor;
        for i in 0..F::DIM {
            l[i] -= self.gamma() * phi_int[i];
        }
        l
    }

    fn rates(
        &self,
        xi: &SVector<f64, K>,
        eta: &SVector<f64, K>,
        phi_int: &SVector<f64, K>,
        u: &SVector<f64, K>,
    ) -> Rates<K> {
        let phi = self.field_at(xi);
        let eta_dot = self.eta_rate(xi, eta, phi_int, u);
        Rates { xi: phi + eta, eta: eta_dot, phi }
    }

    /// Switches γ at a tick boundary without a jump in λ_d: the integral γ∫φ accumulated so far
    /// is folded into the anchor and restarted, so that the target's spring force K_T λ_d is
    /// continuous. (ξ̇_d still changes by φ(ξ_p): the assist's velocity appears or vanishes.)
    pub fn set_assist(&mut self, on: bool) {
        if self.params.assist == on {
            return;
        }
        if self.params.assist {
            for i in 0..F::DIM {
                self.anchor[i] += self.phi_int[i];
            }
        }
        self.phi_int = SVector::zeros();
        self.params.assist = on;
    }

    /// λ_d now.
    pub fn lambda(&self) -> SVector<f64, K> {
        self.lambda_of(&self.xi, &self.phi_int)
    }

    /// φ(ξ_p) and ξ̇_d at the current state (ξ̇_d exact, from (4.20)/(4.48)), for a tick that
    /// needs them several times (ξ̇_d, d/dt φ, the first RK4 stage): φ is most of the target's
    /// cost, so a law evaluates it once a tick through this and passes it on.
    pub fn now(&self) -> TargetNow<K> {
        let phi = self.field_at(&self.xi);
        TargetNow { phi, xi_dot: phi + self.eta }
    }

    /// η̇_d under drive `u` from (4.21)/(4.49) (φ does not enter it).
    fn eta_rate(
        &self,
        xi: &SVector<f64, K>,
        eta: &SVector<f64, K>,
        phi_int: &SVector<f64, K>,
        u: &SVector<f64, K>,
    ) -> SVector<f64, K> {
        let p = &self.params;
        let lambda = self.lambda_of(xi, phi_int);
        (u - p.b_t.component_mul(eta) - p.k_t.component_mul(&lambda)).component_div(&p.m_t)
    }

    /// η̇_d now under drive `u` (exact, from (4.21)/(4.49)).
    pub fn eta_dot(&self, u: &SVector<f64, K>) -> SVector<f64, K> {
        self.eta_rate(&self.xi, &self.eta, &self.phi_int, u)
    }

    /// γ d/dt [φ(ξ_p); 0] now (exact), given [`Self::now`].
    pub fn field_term_dot(&self, now: &TargetNow<K>) -> SVector<f64, K> {
        if !self.params.assist {
            return SVector::zeros();
        }
        self.params.field.phi_dot_of(&self.xi, &now.xi_dot)
    }

    /// Advances the target from t_k to t_k + h with the drive `u` held (RK4).
    pub fn advance(&mut self, u: &SVector<f64, K>, h: f64) {
        self.advance_at(&self.now(), u, h)
    }

    /// [`Self::advance`] given [`Self::now`], the first stage's φ and ξ̇_d.
    pub fn advance_at(&mut self, now: &TargetNow<K>, u: &SVector<f64, K>, h: f64) {
        let (x0, e0, p0) = (self.xi, self.eta, self.phi_int);
        let k1 = Rates { xi: now.xi_dot, eta: self.eta_rate(&x0, &e0, &p0, u), phi: now.phi };
        let k2 = self.rates(&(x0 + k1.xi * (h / 2.0)), &(e0 + k1.eta * (h / 2.0)), &(p0 + k1.phi * (h / 2.0)), u);
        let k3 = self.rates(&(x0 + k2.xi * (h / 2.0)), &(e0 + k2.eta * (h / 2.0)), &(p0 + k2.phi * (h / 2.0)), u);
        let k4 = self.rates(&(x0 + k3.xi * h), &(e0 + k3.eta * h), &(p0 + k3.phi * h), u);
        self.xi = x0 + (k1.xi + k2.xi * 2.0 + k3.xi * 2.0 + k4.xi) * (h / 6.0);
        self.eta = e0 + (k1.eta + k2.eta * 2.0 + k3.eta * 2.0 + k4.eta) * (h / 6.0);
        self.phi_int = p0 + (k1.phi + k2.phi * 2.0 + k3.phi * 2.0 + k4.phi) * (h / 6.0);
    }
}

/// γ [φ(ξ_p); 0] and ξ̇_d of a target at one state ([`Target::now`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TargetNow<const K: usize> {
    pub phi: SVector<f64, K>,
    pub xi_dot: SVector<f64, K>,
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2 as V2;

    fn params(assist: bool) -> TargetParams<2> {
        TargetParams {
            m_t: V2::new(1.0, 1.0),
            b_t: V2::new(1.0, 1.0),
            k_t: V2::new(1.0, 1.0),
            assist,
            field: VelocityField::thesis(),
        }
    }

    /// γ = 0: a constant force F displaces the target by K_T⁻¹ F at rest, and the transient is
    /// the mass–spring–damper M_T, B_T, K_T predict (overshoot exp(−ζπ/√(1−ζ²)) for ζ = ½).
    #[test]
    fn impedance_steady_state_and_overshoot() {
        let xi0 = V2::new(0.578, -0.1325);
        let mut t = Target::new(params(false), xi0);
        let f = V2::new(0.1, -0.05);
        let mut peak: f64 = 0.0;
        for _ in 0..30_000 {
            t.advance(&f, 1e-3);
            peak = peak.max((t.xi - xi0)[0]);
        }
        assert!(((t.xi - xi0) - f).norm() < 1e-6);
        let zeta: f64 = 0.5;
        let overshoot = (-zeta * std::f64::consts::PI / (1.0 - zeta * zeta).sqrt()).exp();
        assert!((peak / 0.1 - 1.0 - overshoot).abs() < 1e-3, "peak {peak}");
    }

    /// Toggling γ mid-run (live reconfiguration) leaves λ_d, and so the spring force, continuous.
    #[test]
    fn toggling_the_assist_keeps_lambda_continuous() {
        let mut t = Target::new(params(true), V2::new(0.578, -0.1325));
        let f = V2::new(0.02, 0.01);
        for _ in 0..3000 {
            t.advance(&f, 1e-3);
        }
        for on in [false, true, false] {
            let before = t.lambda();
            t.set_assist(on);
            assert!((t.lambda() - before).norm() < 1e-15, "λ jumped by {}", t.lambda() - before);
            for _ in 0..2000 {
                t.advance(&f, 1e-3);
            }
        }
    }

    /// γ = 1 and no force: η_d stays 0 and ξ_d flows along φ onto the circle.
    #[test]
    fn assist_alone_settles_on_the_circle() {
        let mut t = Target::new(params(true), V2::new(0.578, -0.1325));
        for _ in 0..20_000 {
            t.advance(&V2::zeros(), 1e-3);
        }
        assert!(t.eta.norm() < 1e-12, "η drifted: {}", t.eta);
        let r = (V2::new(t.xi[0], t.xi[1]) - V2::new(0.5, -0.2)).norm();
        assert!((r - 0.2).abs() < 1e-4, "radius {r}");
    }
}
