//! The master–slave coordination laws of the thesis' Chapter 4, as pure code.
//!
//! Every law here is a deterministic state machine stepped once per servo tick: it reads the
//! sampled measurements of tick k, returns the task-space forces T₁ (master) and T₂ (slave) to
//! hold until tick k + 1, and advances its own states (the target system and the integrals)
//! to t_{k+1}. Nothing allocates; sizes are static (`N` = task dimension n, `N2` = 2n).
//!
//! # Discrete-time formulation
//!
//! The thesis states its laws in continuous time. We implement them as a sampled-data
//! controller with zero-order hold, the way they ran on the QNX/Qmotor target at 1 kHz:
//!
//! * **Outputs at tick k** use only the samples of tick k and states integrated up to t_k, so
//!   there is no one-step delay inside the law.
//! * **The integrals** ∫e₂ and ∫sgn(e₂) of (4.34) and (4.61) use the trapezoidal (Tustin) rule
//!   I_k = I_{k−1} + h/2 (v_{k−1} + v_k). It is exact for ramps, adds no delay (v_k is known at
//!   tick k), and its phase error is O(h²) where the rectangle rule's is O(h).
//! * **The target systems** (4.20)–(4.21) and (4.48)–(4.49) are ODEs with known right-hand
//!   sides; they are integrated by RK4 from t_k to t_{k+1} with their drive (F, or M̄ and F̂)
//!   held, so the desired trajectory is smooth to integrator precision and its derivatives
//!   ξ̇_d, ξ̈_d (needed by (4.54)) are evaluated *exactly* from the right-hand sides rather than
//!   by differencing.
//! * **Time derivatives** of model terms — Ṁ̄ in (4.57), d/dt φ in (4.54) — are exact: Ṁ from
//!   dual numbers along q̇ (see `teleop_plants::arm`), d/dt φ = (∂φ/∂ξ) ξ̇ with ∂φ/∂ξ from dual
//!   numbers (see [`field`]).
//!
//! How this discretization behaves across servo rates is measured, not assumed: see
//! `docs/STABILITY.md` and `teleop-server sweep`.

pub mod field;
pub mod field3;
pub mod mif;
pub mod passivity;
pub mod path;
pub mod target;
pub mod trajectory_filter;
pub mod transform;
pub mod umif;

pub use field::{AssistField, Contour, VelocityField};
pub use field3::{SpatialContour, SpatialField};
pub use mif::{Mif, MifGains};
pub use passivity::PassivityIntegral;
pub use target::{Target, TargetParams};
pub use trajectory_filter::{FilterReading, TrajectoryFilter};
pub use umif::{Umif, UmifGains};

use nalgebra::{SMatrix, SVector};

/// What the laws read each tick: task-space positions, velocities and forces of both sides.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Measured<const N: usize> {
    pub x_m: SVector<f64, N>,
    pub xd_m: SVector<f64, N>,
    pub x_s: SVector<f64, N>,
    pub xd_s: SVector<f64, N>,
    /// User force F_H on the master (MIF: measured; UMIF: unused by the law).
    pub f_h: SVector<f64, N>,
    /// Environment force F_E on the slave (MIF: measured; UMIF: unused by the law).
    pub f_e: SVector<f64, N>,
}

/// The task-space models the UMIF assumes known, (4.1)–(4.2): M_i, Ṁ_i and N_i.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Models<const N: usize> {
    pub m1: SMatrix<f64, N, N>,
    pub m1_dot: SMatrix<f64, N, N>,
    pub n1: SVector<f64, N>,
    pub m2: SMatrix<f64, N, N>,
    pub m2_dot: SMatrix<f64, N, N>,
    pub n2: SVector<f64, N>,
}

/// What a law produces each tick, with the signals worth recording.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawOutput<const N: usize, const N2: usize> {
    /// Master control force T₁ (task space).
    pub t1: SVector<f64, N>,
    /// Slave control force T₂ (task space).
    pub t2: SVector<f64, N>,
    /// Master tracking error e₁₁ = ξ − x_m.
    pub e11: SVector<f64, N>,
    /// Coordination error e₁₂ = x_s − x_m.
    pub e12: SVector<f64, N>,
    /// The master's desired trajectory (ξ_d of (4.20) for MIF, ξ₁ of (4.48) for UMIF).
    pub xi: SVector<f64, N>,
    pub xi_dot: SVector<f64, N>,
    /// The whole desired trajectory: [ξ_d; 0] for MIF, [ξ₁; ξ₂] for UMIF.
    pub xi_d: SVector<f64, N2>,
    /// Force observer F̂ (4.61); zero for MIF.
    pub f_hat: SVector<f64, N2>,
    /// The auxiliary signal e₂ (4.16) / (4.45).
    pub e2: SVector<f64, N2>,
}

impl<const N: usize, const N2: usize> LawOutput<N, N2> {
    pub fn is_finite(&self) -> bool {
        self.t1.iter().chain(self.t2.iter()).chain(self.xi.iter()).all(|v| v.is_finite())
    }
}

/// The integral part shared by the RISE-type terms of MIF (4.34), the UMIF observer (4.61) and
/// the joint controller of Chapter 2's grasp (2.33):
/// e₂(t₀), ∫e₂ and ∫sgn(e₂), integrated by the trapezoidal rule from tick to tick.
#[derive(Clone, Copy, Debug)]
pub(crate) struct RiseIntegrals<const N2: usize> {
    e2_0: SVector<f64, N2>,
    int_e2: SVector<f64, N2>,
    int_sgn: SVector<f64, N2>,
    prev_e2: SVector<f64, N2>,
    started: bool,
}

/// What the RISE terms need at tick k.
pub(crate) struct RiseTerms<const N2: usize> {
    /// e₂(t) − e₂(t₀): zero at the first tick, so that ū(t₀) = 0 and F̂(t₀) = 0.
    pub e2_rel: SVector<f64, N2>,
    /// ∫_{t₀}^{t} e₂ dτ.
    pub int_e2: SVector<f64, N2>,
    /// ∫_{t₀}^{t} sgn(e₂) dτ, with sgn(0) = 0.
    pub int_sgn: SVector<f64, N2>,
}

impl<const N2: usize> RiseIntegrals<N2> {
    pub(crate) fn new() -> Self {
        Self {
            e2_0: SVector::zeros(),
            int_e2: SVector::zeros(),
            int_sgn: SVector::zeros(),
            prev_e2: SVector::zeros(),
            started: false,
        }
    }

    /// Takes the sample e₂(t_k), advances both integrals from t_{k−1} (trapezoid) and returns
    /// the terms at t_k.
    pub(crate) fn update(&mut self, e2: &SVector<f64, N2>, h: f64) -> RiseTerms<N2> {
        use teleop_plants::linalg::sgn_vec;
        if self.started {
            self.int_e2 += (self.prev_e2 + e2) * (h / 2.0);
            self.int_sgn += (sgn_vec(&self.prev_e2) + sgn_vec(e2)) * (h / 2.0);
        } else {
            self.e2_0 = *e2;
            self.started = true;
        }
        self.prev_e2 = *e2;
        RiseTerms { e2_rel: e2 - self.e2_0, int_e2: self.int_e2, int_sgn: self.int_sgn }
    }
}

/// Compile-time check that `N2 == 2 N` (stable Rust cannot write `2 * N` in a type).
pub(crate) struct Dims<const N: usize, const N2: usize>;
impl<const N: usize, const N2: usize> Dims<N, N2> {
    pub(crate) const OK: () = assert!(N2 == 2 * N, "N2 must be 2N");
}
