//! MIF — the coordination law for measurable input forces, (4.26) with (4.34).
//!
//! x = S[x_m; x_s]  (4.7),  x_d = [ξ_d; 0]  (4.19),  e₁ = x_d − x  (4.17),
//! e₂ = ė₁ + α₂ e₁  (4.16),
//! ū = (k_s + 1)[e₂(t) − e₂(t₀) + α₁ ∫e₂] + (β₁ + β₂) ∫sgn(e₂)   (4.34)
//! T̄ = ū − F̄  (4.26),   [T₁; T₂] = Sᵀ T̄  (from (4.12)).
//!
//! The law needs no model of either arm (it is robust to parametric uncertainty, Theorem 1);
//! it cancels the measured F_H and F_E and drives the combined error with a continuous,
//! RISE-type integral feedback. See [`super`] for the discretization.

use super::field::{AssistField, VelocityField};
use super::target::{Target, TargetParams};
use super::transform::{s_mul, split, st_mul, st_mul_stacked, stack};
use super::{LawOutput, Measured, RiseIntegrals};
use nalgebra::SVector;

/// The gains of (4.16) and (4.34).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MifGains {
    pub ks: f64,
    /// β₁ + β₂ (only their sum enters the law; β₁ alone appears in the condition (4.39)).
    pub beta: f64,
    pub alpha1: f64,
    pub alpha2: f64,
}

impl MifGains {
    /// The experiment's gains: k_s = 10, β₁ + β₂ = 3, α₁ = 1.5, α₂ = 1.
    pub const THESIS: Self = Self { ks: 10.0, beta: 3.0, alpha1: 1.5, alpha2: 1.0 };
}

/// `F`: the assist field, the thesis' planar one by default.
#[derive(Clone, Copy, Debug)]
pub struct Mif<const N: usize, const N2: usize, F = VelocityField> {
    pub gains: MifGains,
    pub target: Target<N, F>,
    rise: RiseIntegrals<N2>,
}

impl<const N: usize, const N2: usize, F: AssistField<N>> Mif<N, N2, F> {
    /// A law whose target starts at `xi0` (normally the master's start position).
    pub fn new(gains: MifGains, target: TargetParams<N, F>, xi0: SVector<f64, N>) -> Self {
        let () = super::Dims::<N, N2>::OK;
        Self { gains, target: Target::new(target, xi0), rise: RiseIntegrals::new() }
    }

    /// Sets γ at a tick boundary (live reconfiguration).
    pub fn set_assist(&mut self, on: bool) {
        self.target.set_assist(on);
    }

    /// One servo tick of length `h`: outputs for tick k, states advanced to t_{k+1}.
    pub fn step(&mut self, m: &Measured<N>, h: f64) -> LawOutput<N, N2> {
        let g = self.gains;
        let xi = self.target.xi;
        let now = self.target.now();
        let xi_dot = now.xi_dot;
        let x: SVector<f64, N2> = s_mul(&m.x_m, &m.x_s);
        let xd: SVector<f64, N2> = s_mul(&m.xd_m, &m.xd_s);
        let zero = SVector::<f64, N>::zeros();
        let e1 = stack::<N, N2>(&xi, &zero) - x;
        let e1_dot = stack::<N, N2>(&xi_dot, &zero) - xd;
        let e2 = e1_dot + e1 * g.alpha2;

        let r = self.rise.update(&e2, h);
        let u_bar = (r.e2_rel + r.int_e2 * g.alpha1) * (g.ks + 1.0) + r.int_sgn * g.beta;
        let f_bar: SVector<f64, N2> = st_mul(&m.f_h, &m.f_e);
        let t_bar = u_bar - f_bar;
        let (t1, t2) = split::<N, N2>(&st_mul_stacked::<N, N2>(&t_bar));

        // The target is driven by the measured F = F_H + F_E (4.21), held over the tick.
        self.target.advance_at(&now, &(m.f_h + m.f_e), h);

        let (e11, e12) = split::<N, N2>(&e1);
        LawOutput { t1, t2, e11, e12, xi, xi_dot, xi_d: stack::<N, N2>(&xi, &zero), f_hat: SVector::zeros(), e2 }
    }
}
