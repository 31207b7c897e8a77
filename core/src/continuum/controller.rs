//! The joint controllers of Chapter 3, pure: the continuous RISE-type law (3.25) with the
//! two-layer neural-network feedforward (3.26)–(3.34), the same law without it, and a PID
//! baseline. Units are the experiment's (cm, psi, s; see `teleop_plants::continuum`).
//!
//! Readings of the thesis, each a setting:
//!
//! * (3.25) adds the network's output **integrated**, ∫ f̂ dτ, as printed; in the RISE-with-NN
//!   literature it builds on (Patre et al.) the feedforward enters directly, u = f̂ + …
//!   ([`NnEntry`]).
//! * The saturation in (3.31)–(3.32) acts on the 9-vector e₂ + ζ (the text says ℝ¹⁵ → ℝ¹⁵, which
//!   cannot be: the product with σ̄ᵀ needs nine entries) and its limits are not given: ±`sat`
//!   cm, 1 by default.
//! * The network's input (3.27) lists q_d and three derivatives after the 1: 1 + 4·9 = 37 entries
//!   (the printed fourth symbol is a fourth derivative, which would make 46).
//! * The PID baseline's gains are not given. The one shipped is (3.25)'s own linear part: with
//!   e₂ = ė₁ + λ₁e₁, (K_s + I)(e₂ − e₂(0)) + ∫λ₂(K_s + I)e₂ is K_d ė₁ + K_p e₁ + K_i ∫e₁ with
//!   K_d = K_s + I, K_p = (K_s + I)(λ₁ + λ₂), K_i = λ₁λ₂(K_s + I) — (2, 4, 2) for the seed — so
//!   that the table compares what the sign term and the network add, not two tunings.

use nalgebra::{SMatrix, SVector};
use serde::{Deserialize, Serialize};

pub type Q = SVector<f64, 9>;
/// Hidden neurons (experiment section).
pub const HIDDEN: usize = 15;
/// Network inputs (3.27): 1, q_d, q̇_d, q̈_d, q⃛_d.
pub const INPUTS: usize = 37;

/// The desired trajectory and its first three derivatives at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Desired {
    pub q: Q,
    pub qd: Q,
    pub qdd: Q,
    pub qddd: Q,
}

/// Gains of (3.25) (experiment section: K_s = I, β = diag(1,…,1, 0.5, 0.5, 0.5), λ₁ = λ₂ = 1).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RiseGains {
    pub ks: [f64; 9],
    pub beta: [f64; 9],
    pub lambda1: f64,
    pub lambda2: f64,
}

impl Default for RiseGains {
    fn default() -> Self {
        Self { ks: [1.0; 9], beta: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 0.5], lambda1: 1.0, lambda2: 1.0 }
    }
}

/// How the network's output enters (3.25).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum NnEntry {
    /// ∫ f̂ dτ, as (3.25) is printed.
    #[default]
    Integrated,
    /// u = f̂ + the RISE terms (Patre et al.).
    Direct,
}

/// Gains of (3.31)–(3.34) (experiment section: γ₁ = 10, γ₂ = 500, α_ω = α_v = 0.001, ε = 0.01).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NnGains {
    pub gamma1: f64,
    pub gamma2: f64,
    pub alpha_w: f64,
    pub alpha_v: f64,
    /// The dirty derivative's time constant (3.33)–(3.34) (s).
    pub eps: f64,
    /// Limit of the saturation in (3.31)–(3.32) (cm; not given).
    pub sat: f64,
    pub entry: NnEntry,
}

impl Default for NnGains {
    fn default() -> Self {
        Self {
            gamma1: 10.0,
            gamma2: 500.0,
            alpha_w: 0.001,
            alpha_v: 0.001,
            eps: 0.01,
            sat: 1.0,
            entry: NnEntry::Integrated,
        }
    }
}

/// PID gains (diagonal, the same for every actuator).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PidGains {
    pub kp: f64,
    pub ki: f64,
    pub kd: f64,
}

impl Default for PidGains {
    /// (3.25)'s linear part with the seed's gains (see the module documentation).
    fn default() -> Self {
        Self::linear_part_of(&RiseGains::default())
    }
}

impl PidGains {
    /// K_d = K_s + I, K_p = (K_s + I)(λ₁ + λ₂), K_i = λ₁λ₂(K_s + I), for K_s's first entry.
    pub fn linear_part_of(g: &RiseGains) -> Self {
        let k = g.ks[0] + 1.0;
        Self { kp: k * (g.lambda1 + g.lambda2), ki: k * g.lambda1 * g.lambda2, kd: k }
    }
}

fn sigmoid(s: f64) -> f64 {
    1.0 / (1.0 + (-s).exp())
}

/// The network (3.26) with its update laws (3.31)–(3.32) and the dirty derivative (3.33)–(3.34).
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    pub gains: NnGains,
    /// Ŵ ∈ ℝ¹⁵ˣ⁹ and V̂ ∈ ℝ³⁷ˣ¹⁵, zero at the start (no training period, as in the experiment).
    pub w: SMatrix<f64, HIDDEN, 9>,
    pub v: SMatrix<f64, INPUTS, HIDDEN>,
    /// η of (3.34).
    eta: Q,
}

impl Network {
    pub fn new(gains: NnGains) -> Self {
        Self { gains, w: SMatrix::zeros(), v: SMatrix::zeros(), eta: Q::zeros() }
    }

    /// x of (3.27).
    pub fn input(d: &Desired) -> SVector<f64, INPUTS> {
        let mut x = SVector::<f64, INPUTS>::zeros();
        x[0] = 1.0;
        for j in 0..9 {
            (x[1 + j], x[10 + j], x[19 + j], x[28 + j]) = (d.q[j], d.qd[j], d.qdd[j], d.qddd[j]);
        }
        x
    }

    /// f̂ = Ŵᵀ σ̄(V̂ᵀ x) (3.26) with the current weights; then the weights move one tick of `h`
    /// along (3.31)–(3.32) (explicit Euler) and η along (3.34) (exactly, e₂ held over the tick).
    pub fn step(&mut self, d: &Desired, e2: &Q, h: f64) -> Q {
        let g = self.gains;
        let x = Self::input(d);
        let sig = (self.v.transpose() * x).map(sigmoid);
        let f_hat = self.w.transpose() * sig;
        // ζ = (e₂ − η)/ε (3.33), a surrogate for ė₂.
        let zeta = (e2 - self.eta) / g.eps;
        let s = (e2 + zeta).map(|v| v.clamp(-g.sat, g.sat));
        // σ̄′ = diag(σ̄)(I − diag(σ̄)) (3.30), applied to Ŵ sat(·) without forming the matrix.
        let back = (self.w * s).component_mul(&sig.map(|v| v * (1.0 - v)));
        let w_dot = -self.w * g.alpha_w + sig * s.transpose() * g.gamma1;
        let v_dot = -self.v * g.alpha_v + x * back.transpose() * g.gamma2;
        self.w += w_dot * h;
        self.v += v_dot * h;
        self.eta = e2 + (self.eta - e2) * (-h / g.eps).exp();
        f_hat
    }
}

/// Which controller, with its state (the network boxed: its weights are 700 numbers).
#[derive(Clone, Debug, PartialEq)]
#[allow(clippy::large_enum_variant)]
pub enum Controller {
    Pid {
        gains: PidGains,
        integral: Q,
    },
    /// (3.25) without (`nn` None) or with the network.
    Rise {
        gains: RiseGains,
        nn: Option<Box<Network>>,
        e2_0: Option<Q>,
        integral: Q,
    },
}

/// What one tick of a controller computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlOutput {
    /// The commanded pressures (psi), before the valves' limits.
    pub u: Q,
    pub e1: Q,
    pub e2: Q,
    /// The network's output f̂ (zero without one).
    pub f_hat: Q,
}

impl Controller {
    pub fn pid(gains: PidGains) -> Self {
        Self::Pid { gains, integral: Q::zeros() }
    }

    pub fn rise(gains: RiseGains, nn: Option<NnGains>) -> Self {
        Self::Rise { gains, nn: nn.map(|g| Box::new(Network::new(g))), e2_0: None, integral: Q::zeros() }
    }

    /// One tick of `h` s: the command for the measured q, q̇ against the desired trajectory.
    /// Integrals advance by the left rectangle (the command uses them as they were).
    pub fn step(&mut self, d: &Desired, q: &Q, qd: &Q, h: f64) -> ControlOutput {
        let e1 = d.q - q;
        let e1_dot = d.qd - qd;
        match self {
            Controller::Pid { gains, integral } => {
                let u = e1 * gains.kp + e1_dot * gains.kd + *integral * gains.ki;
                *integral += e1 * h;
                ControlOutput { u, e1, e2: e1_dot + e1, f_hat: Q::zeros() }
            }
            Controller::Rise { gains, nn, e2_0, integral } => {
                // (3.22)–(3.23).
                let e2 = e1_dot + e1 * gains.lambda1;
                let e2_0 = *e2_0.get_or_insert(e2);
                let k = Q::from(gains.ks).add_scalar(1.0);
                let f_hat = nn.as_mut().map_or(Q::zeros(), |n| n.step(d, &e2, h));
                let direct = match nn.as_ref().map(|n| n.gains.entry) {
                    Some(NnEntry::Direct) => f_hat,
                    _ => Q::zeros(),
                };
                // (3.25).
                let u = k.component_mul(&(e2 - e2_0)) + *integral + direct;
                let sgn = teleop_plants::linalg::sgn_vec(&e2);
                let mut rate = k.component_mul(&e2) * gains.lambda2 + Q::from(gains.beta).component_mul(&sgn);
                if matches!(nn.as_ref().map(|n| n.gains.entry), Some(NnEntry::Integrated)) {
                    rate += f_hat;
                }
                *integral += rate * h;
                ControlOutput { u, e1, e2, f_hat }
            }
        }
    }

    /// The network, if the controller has one.
    pub fn network(&self) -> Option<&Network> {
        match self {
            Controller::Rise { nn: Some(n), .. } => Some(n),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn still(q: f64) -> Desired {
        Desired { q: Q::repeat(q), qd: Q::zeros(), qdd: Q::zeros(), qddd: Q::zeros() }
    }

    /// The PID baseline is (3.25)'s linear part: with β = 0 and no network the two laws give
    /// the same command along a motion (up to (3.25)'s constant −(K_s + I)e₂(t₀), and the
    /// integration rule: ∫ė₁ summed from velocities is e₁ − e₁(t₀) only as h → 0).
    #[test]
    fn the_pid_baseline_is_the_rise_laws_linear_part() {
        let g = RiseGains { beta: [0.0; 9], ..RiseGains::default() };
        let (mut rise, mut pid) = (Controller::rise(g, None), Controller::pid(PidGains::linear_part_of(&g)));
        let h = 1e-4;
        let motion = |t: f64| (Q::repeat(1.0 + 0.1 * (3.0 * t).sin()), Q::repeat(0.3 * (3.0 * t).cos()));
        let (q, qd) = motion(0.0);
        let (r0, p0) = (rise.step(&still(2.0), &q, &qd, h).u, pid.step(&still(2.0), &q, &qd, h).u);
        let mut worst = 0.0f64;
        for k in 1..10_000 {
            let (q, qd) = motion(k as f64 * h);
            let (r, p) = (rise.step(&still(2.0), &q, &qd, h).u, pid.step(&still(2.0), &q, &qd, h).u);
            worst = worst.max(((r - r0) - (p - p0)).amax());
        }
        // The commands themselves are of order 4 psi; the rules differ by O(h).
        assert!(worst < 1e-3, "the PID departs from (3.25)'s linear part by {worst} psi");
    }

    /// The network starts at zero (f̂ = 0), and its weights follow (3.31)–(3.32): with V̂ = 0
    /// the hidden layer is ½ everywhere, so Ŵ's first step is γ₁ h · ½ · sat(e₂ + ζ)ᵀ.
    #[test]
    fn the_network_starts_at_zero_and_learns_by_its_laws() {
        let mut n = Network::new(NnGains::default());
        let e2 = Q::from_fn(|j, _| 0.1 * j as f64 - 0.4);
        let h = 2e-3;
        let f0 = n.step(&still(30.0), &e2, h);
        assert_eq!(f0, Q::zeros());
        let zeta = e2 / 0.01;
        let s = (e2 + zeta).map(|v| v.clamp(-1.0, 1.0));
        for i in 0..HIDDEN {
            for j in 0..9 {
                assert!((n.w[(i, j)] - 10.0 * h * 0.5 * s[j]).abs() < 1e-12);
            }
        }
        // V̂ moves only once Ŵ is non-zero: not on the first tick.
        assert_eq!(n.v, SMatrix::<f64, INPUTS, HIDDEN>::zeros());
    }

    /// The sign term drives a constant error to zero where the linear part alone leaves it:
    /// on a static offset the RISE integral grows by at least β per second.
    #[test]
    fn the_sign_term_integrates_beta() {
        let mut c = Controller::rise(RiseGains::default(), None);
        let h = 2e-3;
        let q = Q::repeat(1.0);
        let u0 = c.step(&still(1.5), &q, &Q::zeros(), h).u;
        let mut u = u0;
        for _ in 0..500 {
            u = c.step(&still(1.5), &q, &Q::zeros(), h).u;
        }
        // One second: λ₂(K_s + I)e₂ = 2·0.5 = 1 and β = 1 (0.5 for section 3) per second.
        let du = u - u0;
        assert!((du[0] - 2.0).abs() < 0.01 && (du[8] - 1.5).abs() < 0.01, "{du}");
    }
}
