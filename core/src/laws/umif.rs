//! UMIF — the coordination law for unmeasurable input forces, (4.54) with (4.57) and the
//! nonlinear force observer (4.61).
//!
//! x = S[x_m; x_s] + [0; ξ₂]  (4.42),  e₁ = ξ_d − x  (4.46),  e₂ = M̄(ė₁ + α e₁)  (4.45),
//! F̂ = −(k_s + 1)[e₂(t) − e₂(t₀) + ∫e₂] − (β₁ + β₂) ∫sgn(e₂)                    (4.61)
//! T̄₁ = Ṁ̄ ė₁ + α Ṁ̄ e₁ + α M̄ ė₁                                                 (4.57)
//! T̄ = T̄₁ − (M̄ M_T⁻¹)(B_T η_d + K_T λ_d) − M̄ [0; ξ̈₂] + N̄ + γ M̄ d/dt[φ(ξ_{1p}); 0]   (4.54)
//!
//! The target (4.48)–(4.50) is driven by u = (M̄ M_T⁻¹)⁻¹ F̂ = M_T M̄⁻¹ F̂, so its
//! acceleration η̇_d = M̄⁻¹F̂ − M_T⁻¹(B_T η_d + K_T λ_d), and ξ̈₂ = η̇_{d,2} (the field acts
//! on ξ₁ only). The law assumes exact knowledge of M_i, Ṁ_i and N_i (including friction).

use super::field::{AssistField, VelocityField};
use super::target::{Target, TargetParams};
use super::transform::{congruence, inverse_congruence, s_mul, split, st_mul, st_mul_stacked, stack};
use super::{LawOutput, Measured, Models, RiseIntegrals};
use nalgebra::{SMatrix, SVector};
use teleop_plants::linalg::spd_inverse;

/// The gains of (4.45) and (4.61).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct UmifGains {
    pub ks: f64,
    /// β₁ + β₂.
    pub beta: f64,
    pub alpha: f64,
}

impl UmifGains {
    /// The experiment's gains: k_s = 20, β₁ + β₂ = 8, α = 22.
    pub const THESIS: Self = Self { ks: 20.0, beta: 8.0, alpha: 22.0 };
}

/// `F`: the assist field, the thesis' planar one by default.
#[derive(Clone, Copy, Debug)]
pub struct Umif<const N: usize, const N2: usize, F = VelocityField> {
    pub gains: UmifGains,
    pub target: Target<N2, F>,
    rise: RiseIntegrals<N2>,
}

/// Why a UMIF tick could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum UmifError {
    #[error("a task-space inertia is not positive definite (arm at a singularity?)")]
    SingularInertia,
}

impl<const N: usize, const N2: usize, F: AssistField<N2>> Umif<N, N2, F> {
    /// A law whose master target ξ₁ starts at `xi1_0` (normally x_m(t₀)); ξ₂ starts at zero,
    /// its value being eliminated from the error system (Remark 6).
    pub fn new(gains: UmifGains, target: TargetParams<N2, F>, xi1_0: SVector<f64, N>) -> Self {
        let () = super::Dims::<N, N2>::OK;
        let xi0 = stack::<N, N2>(&xi1_0, &SVector::zeros());
        Self { gains, target: Target::new(target, xi0), rise: RiseIntegrals::new() }
    }

    pub fn set_assist(&mut self, on: bool) {
        self.target.set_assist(on);
    }

    /// One servo tick of length `h`. `m.f_h` and `m.f_e` are not used: UMIF observes them.
    pub fn step(&mut self, m: &Measured<N>, models: &Models<N>, h: f64) -> Result<LawOutput<N, N2>, UmifError> {
        let g = self.gains;
        let m1_inv = spd_inverse(&models.m1).ok_or(UmifError::SingularInertia)?;
        let m2_inv = spd_inverse(&models.m2).ok_or(UmifError::SingularInertia)?;
        let mbar: SMatrix<f64, N2, N2> = congruence(&models.m1, &models.m2);
        let mbar_dot: SMatrix<f64, N2, N2> = congruence(&models.m1_dot, &models.m2_dot);
        let mbar_inv: SMatrix<f64, N2, N2> = inverse_congruence(&m1_inv, &m2_inv);
        let nbar: SVector<f64, N2> = st_mul(&models.n1, &models.n2);

        let xi_d = self.target.xi;
        let now = self.target.now();
        let xi_d_dot = now.xi_dot;
        let (xi1, xi2) = split::<N, N2>(&xi_d);
        let (xi1_dot, xi2_dot) = split::<N, N2>(&xi_d_dot);
        let zero = SVector::<f64, N>::zeros();
        let x = s_mul::<N, N2>(&m.x_m, &m.x_s) + stack::<N, N2>(&zero, &xi2);
        let xd = s_mul::<N, N2>(&m.xd_m, &m.xd_s) + stack::<N, N2>(&zero, &xi2_dot);
        let e1 = xi_d - x;
        let e1_dot = xi_d_dot - xd;
        let e2 = mbar * (e1_dot + e1 * g.alpha);

        let r = self.rise.update(&e2, h);
        let f_hat = -(r.e2_rel + r.int_e2) * (g.ks + 1.0) - r.int_sgn * g.beta;

        let p = &self.target.params;
        let impedance = p.b_t.component_mul(&self.target.eta) + p.k_t.component_mul(&self.target.lambda());
        // u = M_T M̄⁻¹ F̂, so that M_T η̇ = u − B_T η − K_T λ  ⇔  η̇ = M̄⁻¹F̂ − M_T⁻¹(B_T η + K_T λ).
        let u = p.m_t.component_mul(&(mbar_inv * f_hat));
        let field_dot = self.target.field_term_dot(&now);
        let xi_ddot = field_dot + self.target.eta_dot(&u);
        let (_, xi2_ddot) = split::<N, N2>(&xi_ddot);

        let t1_bar = mbar_dot * e1_dot + mbar_dot * e1 * g.alpha + mbar * e1_dot * g.alpha;
        let t_bar = t1_bar - mbar * impedance.component_div(&p.m_t) - mbar * stack::<N, N2>(&zero, &xi2_ddot)
            + nbar
            + mbar * field_dot;
        let (t1, t2) = split::<N, N2>(&st_mul_stacked::<N, N2>(&t_bar));

        self.target.advance_at(&now, &u, h);

        let (e11, e12) = split::<N, N2>(&e1);
        Ok(LawOutput { t1, t2, e11, e12, xi: xi1, xi_dot: xi1_dot, xi_d, f_hat, e2 })
    }
}
