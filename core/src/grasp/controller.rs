//! The whole-arm grasping controller of the thesis' Chapter 2 for a planar three-link arm, as
//! a pure state machine stepped once per servo tick: measured joints in, joint torques out.
//!
//! Per tick, from the measured θ, θ̇ (nothing else: the controller knows the kinematics and the
//! object's geometry, not the arm's dynamics nor the contact forces):
//!
//! 1. **Kinematic control** (2.9): v = J⁺ U_e + (I − J⁺J) U_m, with the right pseudo-inverse
//!    J⁺ = Jᵀ(JJᵀ)⁻¹ (2.5) of the end-effector Jacobian and its null-space projector (2.8).
//! 2. **End effector** (2.10)–(2.12): U_e = G(X₆) + K_e e + k_n ‖∂V/∂X_d‖² ρ² e, e = X_d − X₆,
//!    Ẋ_d = G(X₆), with the velocity field (2.35)–(2.36) round the object — the same field as
//!    Chapter 4's (4.76)–(4.77) ([`crate::laws::VelocityField`]); V(X_d) = 4‖X_d‖², ρ = 1
//!    (experiment section).
//! 3. **Body self-motion** (2.17)–(2.21), (2.34): U_m = −k_m [J_s P]ᵀ y_a, y_a = Σ h_i,
//!    h_i = k_hi exp(−α_i β_i²), β_i = ‖X_i − X_c‖² − r², J_s = ∂y_a/∂θ over six points: the
//!    middle and the end of each link, proximal to distal, X₆ the end effector.
//! 4. **Desired trajectory** (2.29): θ_d = 1/((s/ε + 1)(s/κ + 1)³) · sat(v), per joint,
//!    discretised exactly (zero-order hold on sat(v)); θ̇_d is read from the filter's state,
//!    not differenced.
//! 5. **Joint control**, the continuous RISE law (2.33): e₁ = θ_d − θ, e₂ = ė₁ + γ₁e₁,
//!    τ = (K_s + I)(e₂ − e₂(t₀) + γ₂∫e₂) + ∫Γ sgn(e₂).
//! 6. **Stop rule**: once ‖β‖ ≤ η₀, Ẋ_d = 0 from then on (latched).
//!
//! # Readings of the text (documented choices; see docs/DESIGN.md "Whole-arm grasping")
//!
//! * **(2.29)'s first factor** is printed 1/(s/ε + 1) = ε/(s + ε): a leaky integrator of gain
//!   ε = 0.01 ([`FilterReading::Printed`], the default). Read as an integrator 1/(s + ε)
//!   ([`FilterReading::Integrator`]), the continuous-time kinematic loop with the printed
//!   K_e = 800 s⁻¹ against κ = 500 s⁻¹ has poles in the right half-plane; sampled at 1 kHz with
//!   the exact discretisation it runs, and fails the grasp the same way (docs/DESIGN.md).
//! * **γ₁, γ₂** (printed as diag{1,1,1}, diag{2,2,2}) are per-joint vectors; the printed
//!   "β = diag{5,5,2}" of the experiment is the signum gain Γ of (2.33).
//! * **0.16 m vs 0.12 m**: the thesis uses 0.16 m "in the implementation of the repulsion";
//!   the field's contour is a separate setting (0.16 m by default; the shipped `grasp`
//!   scenario circles at 0.20 m, see docs/DESIGN.md).
//! * **The stop threshold** η₀ = 0.01 m² cannot be reached by this arm: the elbow alone keeps
//!   ‖β‖ above (l₁ − ‖X_c‖)² − r² ≈ 0.024 m² ([`beta_norm_floor`]). The scenario sets η₀
//!   from what a grasp reaches.
//! * **The saturation** limits of sat(·) are not given; they are parameters (±100 per joint:
//!   through the printed filter's gain ε, at most 1 rad/s of joint-rate command).

use crate::laws::trajectory_filter::{FilterState, TrajectoryFilter};
use crate::laws::VelocityField;
use nalgebra::{Matrix2, Matrix3, SMatrix, Vector2, Vector3};
use serde::{Deserialize, Serialize};
use teleop_plants::PlanarChain;

pub use crate::laws::FilterReading;

/// The order of the six points of (2.18), which the per-point gains k_h, α follow. The thesis
/// names them "each joint and the mid-point of each link" with X₆ the end effector but shows
/// the order only in its (lost) Figure 2.2.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointOrder {
    /// Proximal to distal: mid 1, elbow, mid 2, wrist, mid 3, end effector.
    #[default]
    Alternating,
    /// The midpoints first: mid 1, mid 2, mid 3, elbow, wrist, end effector.
    MidpointsFirst,
}

impl PointOrder {
    /// (link, fraction along it) of each point.
    pub fn points(self) -> [(usize, f64); 6] {
        match self {
            PointOrder::Alternating => [(0, 0.5), (0, 1.0), (1, 0.5), (1, 1.0), (2, 0.5), (2, 1.0)],
            PointOrder::MidpointsFirst => [(0, 0.5), (1, 0.5), (2, 0.5), (0, 1.0), (1, 1.0), (2, 1.0)],
        }
    }
}

/// Every gain and constant of the controller, with the experiment section's values as defaults.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspGains {
    /// The field round the object (2.35)–(2.36): contour centre and radius, k₀, ε₀, c₀, μ₀.
    pub field: VelocityField,
    /// Object centre X_c and the radius r of β_i (2.34) (m).
    pub centre: [f64; 2],
    pub r_repulsion: f64,
    /// K_e = diag{800, 800} (1/s).
    pub k_e: [f64; 2],
    pub k_n: f64,
    /// V(X_d) = v_gain ‖X_d‖² (the thesis: 4).
    pub v_gain: f64,
    pub k_m: f64,
    /// Which point each entry of `k_h` and `alpha` belongs to.
    pub points: PointOrder,
    /// Per point, in the order of `points`.
    pub k_h: [f64; 6],
    pub alpha: [f64; 6],
    pub k_s: [f64; 3],
    /// Γ, the signum gain of (2.33) (printed "β = diag{5,5,2}").
    pub gamma_sgn: [f64; 3],
    pub gamma1: [f64; 3],
    pub gamma2: [f64; 3],
    /// ε and κ of (2.29).
    pub filter_eps: f64,
    pub kappa: f64,
    pub filter_reading: FilterReading,
    /// |sat(v)_i| ≤ sat_i.
    pub sat: [f64; 3],
    /// The stop rule's η₀ (m²).
    pub eta0: f64,
}

impl Default for GraspGains {
    fn default() -> Self {
        let centre = [0.307, -0.117];
        Self {
            field: VelocityField {
                contour: crate::laws::Contour::Circle { centre, radius: 0.16 },
                k0: 0.1,
                eps: 0.005,
                c0: 0.1,
                mu: 20.0,
                clockwise: false,
            },
            centre,
            r_repulsion: 0.16,
            k_e: [800.0, 800.0],
            k_n: 1.0,
            v_gain: 4.0,
            k_m: 100.0,
            points: PointOrder::Alternating,
            k_h: [0.001, 0.01, 0.01, 0.05, 8.5, 8.0],
            alpha: [3.0, 3.0, 3.0, 3.0, 5.0, 5.0],
            k_s: [16.0, 9.0, 6.0],
            gamma_sgn: [5.0, 5.0, 2.0],
            gamma1: [1.0, 1.0, 1.0],
            gamma2: [2.0, 2.0, 2.0],
            filter_eps: 0.01,
            kappa: 500.0,
            filter_reading: FilterReading::Printed,
            sat: [100.0, 100.0, 100.0],
            eta0: 0.01,
        }
    }
}

/// The lower bound of ‖β‖ for any pose: the elbow is l₁ from the base, so at least
/// |l₁ − ‖X_c‖| from the centre.
pub fn beta_norm_floor(l1: f64, centre: [f64; 2], r: f64) -> f64 {
    let d = (l1 - Vector2::from(centre).norm()).abs();
    (d * d - r * r).max(0.0)
}

/// The geometry of the body against the object at a pose: what (2.17)–(2.21) and (2.34) need.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    pub points: [Vector2<f64>; 6],
    pub beta: [f64; 6],
    pub y_a: f64,
    /// J_s = ∂y_a/∂θ (1×3).
    pub j_s: SMatrix<f64, 1, 3>,
}

/// β, y_a and J_s at θ.
pub fn body(chain: &PlanarChain<3>, g: &GraspGains, theta: &Vector3<f64>) -> Body {
    let c = Vector2::from(g.centre);
    let r2 = g.r_repulsion * g.r_repulsion;
    let mut out = Body { points: [Vector2::zeros(); 6], beta: [0.0; 6], y_a: 0.0, j_s: SMatrix::zeros() };
    for (i, &(link, s)) in g.points.points().iter().enumerate() {
        let x = chain.point(theta, link, s);
        let d = x - c;
        let beta = d.norm_squared() - r2;
        let h = g.k_h[i] * (-g.alpha[i] * beta * beta).exp();
        // ∂h/∂x = −2αβh ∂β/∂x = −4αβh (x − X_c)ᵀ.
        let dh_dx = d.transpose() * (-4.0 * g.alpha[i] * beta * h);
        out.j_s += dh_dx * chain.point_jacobian(theta, link, s);
        out.points[i] = x;
        out.beta[i] = beta;
        out.y_a += h;
    }
    out
}

/// What one tick produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspOutput {
    /// Joint torques to hold over the tick (chain coordinates).
    pub tau: Vector3<f64>,
    pub theta_d: Vector3<f64>,
    pub theta_d_dot: Vector3<f64>,
    /// e₁ = θ_d − θ.
    pub e1: Vector3<f64>,
    pub x_d: Vector2<f64>,
    /// End effector X₆ and e = X_d − X₆.
    pub x_ee: Vector2<f64>,
    pub e: Vector2<f64>,
    pub body: Body,
    pub beta_norm: f64,
    /// The right-hand side of (2.9) before saturation, and which joints saturated.
    pub v: Vector3<f64>,
    pub saturated: [bool; 3],
    pub stopped: bool,
}

impl GraspOutput {
    pub fn is_finite(&self) -> bool {
        self.tau.iter().chain(self.theta_d.iter()).chain(self.x_d.iter()).all(|v| v.is_finite())
    }
}

/// Why a tick could not be computed.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum GraspError {
    #[error("the arm is singular (J Jᵀ not invertible): the pseudo-inverse (2.5) does not exist")]
    Singular,
}

#[derive(Clone, Copy, Debug)]
pub struct GraspController {
    pub gains: GraspGains,
    chain: PlanarChain<3>,
    h: f64,
    /// (2.29), exactly discretised, and each joint's state.
    filter: TrajectoryFilter,
    states: [FilterState; 3],
    x_d: Option<Vector2<f64>>,
    rise: crate::laws::RiseIntegrals<3>,
    stopped: bool,
}

impl GraspController {
    /// A controller for the arm with these kinematics, stepped every `h` seconds, whose
    /// desired trajectory starts at rest at `theta0` (so θ_d(0) = θ(0): no start-up jump).
    pub fn new(gains: GraspGains, chain: PlanarChain<3>, h: f64, theta0: &Vector3<f64>) -> Self {
        let filter = TrajectoryFilter::new(gains.filter_eps, gains.kappa, gains.filter_reading, h);
        let states = [0, 1, 2].map(|j| TrajectoryFilter::at_rest(theta0[j]));
        Self { gains, chain, h, filter, states, x_d: None, rise: crate::laws::RiseIntegrals::new(), stopped: false }
    }

    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// θ_d and θ̇_d now (from the filter's state).
    fn desired(&self) -> (Vector3<f64>, Vector3<f64>) {
        let pr = self.states.map(|s| self.filter.position_rate(&s));
        (Vector3::from_fn(|j, _| pr[j].0), Vector3::from_fn(|j, _| pr[j].1))
    }

    /// One tick: the measured joints of tick k in, the torques to hold until k + 1 out; the
    /// planner and the filter advance to t_{k+1}.
    pub fn step(&mut self, theta: &Vector3<f64>, theta_dot: &Vector3<f64>) -> Result<GraspOutput, GraspError> {
        let g = self.gains;
        let h = self.h;
        let j = self.chain.jacobian(theta);
        let jjt_inv = (j * j.transpose()).try_inverse().ok_or(GraspError::Singular)?;
        let j_pinv = j.transpose() * jjt_inv;
        let p = Matrix3::identity() - j_pinv * j;

        let b = body(&self.chain, &g, theta);
        let beta_norm = Vector3::new(b.beta[0], b.beta[1], b.beta[2]).norm_squared()
            + Vector3::new(b.beta[3], b.beta[4], b.beta[5]).norm_squared();
        let beta_norm = beta_norm.sqrt();
        if beta_norm <= g.eta0 {
            self.stopped = true;
        }
        let u_m: Vector3<f64> = -(p * b.j_s.transpose()) * (g.k_m * b.y_a);

        let x_ee = self.chain.end_effector(theta);
        let x_d = *self.x_d.get_or_insert(x_ee);
        let e = x_d - x_ee;
        let field = if self.stopped { Vector2::zeros() } else { g.field.phi(&x_ee) };
        let grad_v2 = (2.0 * g.v_gain) * (2.0 * g.v_gain) * x_d.norm_squared();
        let u_e = field + Matrix2::from_diagonal(&Vector2::from(g.k_e)) * e + e * (g.k_n * grad_v2);
        let v = j_pinv * u_e + p * u_m;
        let sat = Vector3::from_fn(|i, _| v[i].clamp(-g.sat[i], g.sat[i]));
        let saturated = [0, 1, 2].map(|i| v[i].abs() > g.sat[i]);

        // The joint law on the desired trajectory of t_k.
        let (theta_d, theta_d_dot) = self.desired();
        let e1 = theta_d - theta;
        let e2 = (theta_d_dot - theta_dot) + e1.component_mul(&Vector3::from(g.gamma1));
        let r = self.rise.update(&e2, h);
        let tau = (r.e2_rel + r.int_e2.component_mul(&Vector3::from(g.gamma2)))
            .component_mul(&(Vector3::from(g.k_s) + Vector3::repeat(1.0)))
            + r.int_sgn.component_mul(&Vector3::from(g.gamma_sgn));

        // Advance the planner and the filter to t_{k+1} with sat(v) and G(X₆) held.
        self.x_d = Some(x_d + field * h);
        for (jt, s) in self.states.iter_mut().enumerate() {
            self.filter.advance(s, sat[jt]);
        }
        Ok(GraspOutput {
            tau,
            theta_d,
            theta_d_dot,
            e1,
            x_d,
            x_ee,
            e,
            body: b,
            beta_norm,
            v,
            saturated,
            stopped: self.stopped,
        })
    }
}

#[cfg(test)]
mod tests;
