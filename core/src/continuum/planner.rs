//! The high-level path planner of the continuum whole-arm grasp (thesis §3, "High Level Path
//! Planning" and "Fusing the Planner with the Controller"), pure: measured actuator lengths in,
//! the desired trajectory of the joint controller (3.25) out, with the derivatives its network
//! input (3.27) needs.
//!
//! Per tick, in the grasp plane (cm; see `teleop_plants::continuum::contact`):
//!
//! 1. **Kinematic planner** (3.11): U = J⁺U_e + (I₉ − J⁺J)U_m with the right pseudo-inverse
//!    J⁺ = Jᵀ(JJᵀ)⁻¹ (3.7) of the end effector's 2×9 plane Jacobian J (3.2) and its null-space
//!    projector (3.10).
//! 2. **End effector** (3.12)–(3.13): U_e = G(X₆) + K_e e + k_n ‖∂V/∂X_d‖² ρ² e, e = X_d − X₆,
//!    Ẋ_d = G(X₆), with the velocity field (3.38) round the object (the field of Chapter 2's
//!    (2.35)–(2.36) and Chapter 4's (4.76)–(4.77), [`crate::laws::VelocityField`]),
//!    V(X_d) = v_gain ‖X_d‖², ρ = 1.
//! 3. **Body self-motion** (3.15)–(3.17), (3.37): U_m = −k_m [J_s(I₉ − J⁺J)]ᵀ y_a,
//!    y_a = Σ h_i, h_i = k_hi exp(−α_i β_i²), β_i = ‖X_i − X_c‖² − r_o² over the six points of
//!    (3.37) — the midpoint and the end of each section, base to tip, X₆ the end effector — and
//!    J_s = ∂y_a/∂q through each point's exact Jacobian.
//! 4. **Desired trajectory** (3.20): q_d = 1/((s/ε + 1)(s/κ + 1)³) · sat(U), per actuator,
//!    exactly discretised ([`TrajectoryFilter`]); q̇_d, q̈_d, q⃛_d read from the filter's state.
//! 5. **Stop rule** (Chapter 2's, which §3 inherits): once ‖β‖ ≤ η₀, Ẋ_d = 0 from then on
//!    ([`StopRule::Field`]), or the whole trajectory holds ([`StopRule::Trajectory`]).
//!
//! (3.16) sums over "the number of sections m" while (3.37) defines six β_i; the six points are
//! used (three sections could not tell a wrapped body from a straight one). The thesis gives
//! none of the grasp's gains nor its object: they are the scenario's, chosen and documented in
//! docs/DESIGN.md ("Continuum whole-arm grasp"), with what this planner adds to make the
//! grasp run on an arm of extensible actuators:
//!
//! * **planar coordinates** q = T r ([`planar_basis`]): (3.7)–(3.15) act on actuator 1 and on
//!   actuators 2 and 3 together, because the unrestricted in-plane pseudo-inverse drives the arm
//!   out of its plane;
//! * **the stroke**: q_d is kept within each actuator's usable stroke by clamping the filter's
//!   stages (an anti-windup), and optionally J⁺ is weighted by the stroke
//!   ([`stroke_weights`], Chan & Dubey 1995);
//! * **what the stop rule stops** ([`StopRule`]).

use super::controller::{Desired, Q};
use crate::laws::trajectory_filter::{FilterReading, FilterState, TrajectoryFilter};
use crate::laws::VelocityField;
use nalgebra::{Matrix2, SMatrix, SVector, Vector2};
use serde::{Deserialize, Serialize};
use teleop_plants::continuum::contact::in_plane;
use teleop_plants::continuum::kinematics::ContinuumKinematics;
use teleop_plants::continuum::{L_MAX, L_MIN};

/// Metres of the kinematics per centimetre of the plant.
const M_PER_CM: f64 = 0.01;

/// The planner's gains and constants (cm, s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlannerGains {
    /// The field (3.38) round the object: contour, k₀ (cm/s), ε₀ (cm³), c₀ (cm/s), μ₀ (1/cm²).
    pub field: VelocityField,
    /// X_c and r_o of (3.37) (cm).
    pub centre: [f64; 2],
    pub r_repulsion: f64,
    /// K_e (1/s).
    pub k_e: [f64; 2],
    /// k_n (1/(s·cm²)) and V(X_d) = v_gain ‖X_d‖².
    pub k_n: f64,
    pub v_gain: f64,
    pub k_m: f64,
    /// Per point of (3.37), base to tip: k_h and α (1/cm⁴).
    pub k_h: [f64; 6],
    pub alpha: [f64; 6],
    /// ε and κ of (3.20) (1/s) and the reading of its first factor.
    pub filter_eps: f64,
    pub kappa: f64,
    #[serde(default)]
    pub filter_reading: FilterReading,
    /// |sat(U)_j| ≤ sat (cm/s, the same for every actuator).
    pub sat: f64,
    /// The stop rule's η₀ (cm²).
    pub eta0: f64,
    /// Weight the pseudo-inverse (3.7) by the actuators' stroke ([`stroke_weights`]); false
    /// is the thesis' unweighted J⁺.
    #[serde(default)]
    pub stroke_weighting: bool,
    /// The share of each actuator's stroke kept in reserve at both ends: q_d stays within
    /// [l_min + m, l_max − m] (m = share × stroke), where the valves can still hold the arm
    /// against its bending coupling (130 psi only just holds l_max alone).
    #[serde(default)]
    pub stroke_margin: f64,
    /// What the stop rule stops.
    #[serde(default)]
    pub stop: StopRule,
}

/// What stops once ‖β‖ ≤ η₀.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StopRule {
    /// Ẋ_d = 0, as Chapter 2's experiment does (X_d holds, the planner runs on).
    #[default]
    Field,
    /// The whole desired trajectory: the filter's input is zero from then on, so q_d settles
    /// within the κ stages and holds ("we stop the trajectory generation").
    Trajectory,
}

impl PlannerGains {
    /// The lengths q_d is kept within, per section.
    pub fn stroke(&self, section: usize) -> (f64, f64) {
        let m = self.stroke_margin * (L_MAX[section] - L_MIN[section]);
        (L_MIN[section] + m, L_MAX[section] - m)
    }
}

/// T of the planar restriction q = T r: per section, actuator 1 alone and actuators 2 and 3
/// together, with orthonormal columns (so that the pseudo-inverse in r is the least-norm
/// command of the actuators within the plane).
pub fn planar_basis() -> SMatrix<f64, 9, 6> {
    let mut t = SMatrix::<f64, 9, 6>::zeros();
    let half = std::f64::consts::FRAC_1_SQRT_2;
    for s in 0..3 {
        t[(3 * s, 2 * s)] = 1.0;
        t[(3 * s + 1, 2 * s + 1)] = half;
        t[(3 * s + 2, 2 * s + 1)] = half;
    }
    t
}

/// The weights of the stroke-weighted pseudo-inverse in the planar coordinates, after Chan &
/// Dubey ("A weighted least-norm solution based scheme for avoiding joint limits for
/// redundant joint manipulators", IEEE Trans. Robotics and Automation 11(2), 1995):
/// w = 1 + |∂H/∂l| with H(l) = (l_max − l_min)² / (4 (l_max − l)(l − l_min)), which is 1 at
/// mid-stroke and grows without bound at either end of the usable stroke
/// ([`PlannerGains::stroke`]), so that an actuator near an end is asked to move less and the
/// others take over. Per section: actuator 1, and
/// actuators 2 and 3 together (their mean length).
pub fn stroke_weights(g: &PlannerGains, q: &Q) -> SVector<f64, 6> {
    SVector::from_fn(|i, _| {
        let sec = i / 2;
        let l = if i % 2 == 0 { q[3 * sec] } else { 0.5 * (q[3 * sec + 1] + q[3 * sec + 2]) };
        let (lo, hi) = g.stroke(sec);
        // A measured length past an end counts as just inside it.
        let margin = 1e-3 * (hi - lo);
        let l = l.clamp(lo + margin, hi - margin);
        let range = hi - lo;
        let dh = range * range * (2.0 * l - hi - lo) / (4.0 * (hi - l).powi(2) * (l - lo).powi(2));
        1.0 + dh.abs()
    })
}

/// The geometry of the body against the object at a pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Body {
    /// The six points of (3.37) in the grasp plane (cm).
    pub points: [Vector2<f64>; 6],
    pub beta: [f64; 6],
    pub y_a: f64,
    /// J_s = ∂y_a/∂q (1×9).
    pub j_s: SMatrix<f64, 1, 9>,
}

/// β, y_a and J_s at the actuator lengths `q` (cm).
pub fn body(kin: &ContinuumKinematics, g: &PlannerGains, q: &Q) -> Body {
    let q_m = q * M_PER_CM;
    let c = Vector2::from(g.centre);
    let r2 = g.r_repulsion * g.r_repulsion;
    let mut out = Body { points: [Vector2::zeros(); 6], beta: [0.0; 6], y_a: 0.0, j_s: SMatrix::zeros() };
    let points = kin.points(&q_m);
    for (i, p) in points.iter().enumerate() {
        let x = in_plane(p);
        let d = x - c;
        let beta = d.norm_squared() - r2;
        let h = g.k_h[i] * (-g.alpha[i] * beta * beta).exp();
        // ∂h/∂x = −2αβh ∂β/∂x = −4αβh (x − X_c)ᵀ; the plane rows of the point's Jacobian.
        let dh_dx = d.transpose() * (-4.0 * g.alpha[i] * beta * h);
        out.j_s += dh_dx * kin.point_jacobian(&q_m, i).fixed_rows::<2>(1);
        out.points[i] = x;
        out.beta[i] = beta;
        out.y_a += h;
    }
    out
}

/// What one tick of the planner produced.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlannerOutput {
    /// The desired trajectory at this tick, for the joint controller.
    pub desired: Desired,
    pub x_d: Vector2<f64>,
    pub x_ee: Vector2<f64>,
    pub e: Vector2<f64>,
    pub body: Body,
    pub beta_norm: f64,
    /// U of (3.11) before saturation, and how many actuators saturated.
    pub u: Q,
    pub saturated: usize,
    pub stopped: bool,
}

/// Why a tick could not be planned.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum PlannerError {
    #[error("the arm is singular (J Jᵀ not invertible): the pseudo-inverse (3.7) does not exist")]
    Singular,
}

#[derive(Clone, Copy, Debug)]
pub struct Planner {
    pub gains: PlannerGains,
    kin: ContinuumKinematics,
    h: f64,
    filter: TrajectoryFilter,
    states: [FilterState; 9],
    x_d: Option<Vector2<f64>>,
    stopped: bool,
}

impl Planner {
    /// A planner stepped every `h` seconds whose trajectory starts at rest at `q0` (no jump).
    pub fn new(gains: PlannerGains, kin: ContinuumKinematics, h: f64, q0: &Q) -> Self {
        let filter = TrajectoryFilter::new(gains.filter_eps, gains.kappa, gains.filter_reading, h);
        let states = std::array::from_fn(|j| TrajectoryFilter::at_rest(q0[j]));
        Self { gains, kin, h, filter, states, x_d: None, stopped: false }
    }

    pub fn stopped(&self) -> bool {
        self.stopped
    }

    /// The desired trajectory now, from the filter's state.
    pub fn desired(&self) -> Desired {
        let d = self.states.map(|s| self.filter.derivatives(&s));
        Desired {
            q: Q::from_fn(|j, _| d[j][0]),
            qd: Q::from_fn(|j, _| d[j][1]),
            qdd: Q::from_fn(|j, _| d[j][2]),
            qddd: Q::from_fn(|j, _| d[j][3]),
        }
    }

    /// One tick: the measured lengths of tick k in, the desired trajectory of t_k out; the
    /// planner and the filter advance to t_{k+1}.
    pub fn step(&mut self, q: &Q) -> Result<PlannerOutput, PlannerError> {
        let g = self.gains;
        let q_m = q * M_PER_CM;
        // (3.7)–(3.10) in the planar coordinates r (q = T r): J_r = J T.
        let t = planar_basis();
        let j: SMatrix<f64, 2, 6> = self.kin.jacobian(&q_m).fixed_rows::<2>(1) * t;
        // (3.7), weighted by the stroke when asked: J⁺ = W⁻¹Jᵀ(JW⁻¹Jᵀ)⁻¹ (W = I: the thesis').
        let w_inv = if g.stroke_weighting { stroke_weights(&g, q).map(|w| 1.0 / w) } else { SVector::repeat(1.0) };
        let jw = SMatrix::<f64, 6, 2>::from_fn(|i, k| w_inv[i] * j[(k, i)]);
        let jjt_inv = (j * jw).try_inverse().ok_or(PlannerError::Singular)?;
        let j_pinv = jw * jjt_inv;
        let p = SMatrix::<f64, 6, 6>::identity() - j_pinv * j;

        let b = body(&self.kin, &g, q);
        let beta_norm = b.beta.iter().map(|x| x * x).sum::<f64>().sqrt();
        if beta_norm <= g.eta0 {
            self.stopped = true;
        }
        // (3.15): U_m = −k_m [J_s P]ᵀ y_a (P is symmetric only unweighted).
        let u_m = -((b.j_s * t) * p).transpose() * (g.k_m * b.y_a);

        let x_ee = b.points[5];
        let x_d = *self.x_d.get_or_insert(x_ee);
        let e = x_d - x_ee;
        let field = if self.stopped { Vector2::zeros() } else { g.field.phi(&x_ee) };
        // (3.12) with V = v_gain ‖X_d‖²: ‖∂V/∂X_d‖² = (2 v_gain)² ‖X_d‖², ρ = 1.
        let grad_v2 = (2.0 * g.v_gain) * (2.0 * g.v_gain) * x_d.norm_squared();
        let u_e = field + Matrix2::from_diagonal(&Vector2::from(g.k_e)) * e + e * (g.k_n * grad_v2);
        let u: Q =
            if self.stopped && g.stop == StopRule::Trajectory { Q::zeros() } else { t * (j_pinv * u_e + p * u_m) };
        let sat = u.map(|v| v.clamp(-g.sat, g.sat));
        let saturated = u.iter().filter(|v| v.abs() > g.sat).count();

        let desired = self.desired();
        self.x_d = Some(x_d + field * self.h);
        for (jt, s) in self.states.iter_mut().enumerate() {
            self.filter.advance(s, sat[jt]);
            // The actuators' stroke, which (3.11) does not know: every stage is kept within
            // it, so that q_d stays reachable and its derivatives are the clamped trajectory's
            // (an anti-windup of the filter; see the module documentation).
            let (lo, hi) = g.stroke(teleop_plants::continuum::section(jt));
            *s = s.map(|v| v.clamp(lo, hi));
        }
        Ok(PlannerOutput { desired, x_d, x_ee, e, body: b, beta_norm, u, saturated, stopped: self.stopped })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use teleop_plants::continuum::Octarm;

    fn gains() -> PlannerGains {
        super::super::grasp::GraspScenario::builtin().planner
    }

    fn bent() -> Q {
        // A planar pose bending towards +y (actuators 2 and 3 longer than 1).
        Q::from_column_slice(&[26.0, 31.0, 31.0, 25.0, 31.0, 31.0, 30.0, 40.0, 40.0])
    }

    /// (3.7)–(3.10) in the planar coordinates at a planar pose, and the self-motion (3.15)
    /// leaves the end effector where it is.
    #[test]
    fn the_self_motion_moves_the_body_not_the_end_effector() {
        let kin = ContinuumKinematics::octarm();
        let q = bent();
        let t = planar_basis();
        assert!((t.transpose() * t - SMatrix::<f64, 6, 6>::identity()).norm() < 1e-15, "orthonormal");
        let j: SMatrix<f64, 2, 6> = kin.jacobian(&(q * M_PER_CM)).fixed_rows::<2>(1) * t;
        let j_pinv = j.transpose() * (j * j.transpose()).try_inverse().unwrap();
        assert!((j * j_pinv - Matrix2::identity()).norm() < 1e-12, "(3.8)");
        let p = SMatrix::<f64, 6, 6>::identity() - j_pinv * j;
        assert!((p * p - p).norm() < 1e-12 && (j * p).norm() < 1e-12, "(3.10)");
        // A repulsion that reaches this pose (the shipped one fades within centimetres).
        let g = PlannerGains { alpha: [1e-7; 6], k_h: [1.0; 6], ..gains() };
        let b = body(&kin, &g, &q);
        let u_m: Q = t * (-(p * (b.j_s * t).transpose()) * (g.k_m * b.y_a));
        let j9: SMatrix<f64, 2, 9> = kin.jacobian(&(q * M_PER_CM)).fixed_rows::<2>(1).into_owned();
        assert!(u_m.norm() > 1e-6 && (j9 * u_m).norm() < 1e-9 * u_m.norm(), "{u_m}");
    }

    /// Chan & Dubey's weights: 1 at mid-stroke, growing without bound towards either end of
    /// the usable stroke, the same at the same distance from either end.
    #[test]
    fn stroke_weights_are_one_at_mid_stroke_and_grow_towards_the_ends() {
        let g = gains();
        let at = |share: f64| {
            Q::from_fn(|j, _| {
                let (lo, hi) = g.stroke(teleop_plants::continuum::section(j));
                lo + share * (hi - lo)
            })
        };
        let mid = stroke_weights(&g, &at(0.5));
        assert!(mid.iter().all(|w| (w - 1.0).abs() < 1e-12), "{mid}");
        let (near_lo, near_hi, nearer) =
            (stroke_weights(&g, &at(0.1)), stroke_weights(&g, &at(0.9)), stroke_weights(&g, &at(0.01)));
        for i in 0..6 {
            assert!(
                (near_lo[i] - near_hi[i]).abs() < 1e-9 * near_lo[i]
                    && near_lo[i] > 2.0
                    && nearer[i] > 10.0 * near_lo[i]
            );
        }
        // Past the ends (a measured length on the elastic end stop) they stay finite.
        assert!(stroke_weights(&g, &Octarm::rest()).iter().all(|w| w.is_finite() && *w > 1.0));
    }

    /// The stop rule: with `stop = trajectory` the filter's input is zero once ‖β‖ ≤ η₀, so
    /// q_d holds (but for the leak of rate ε); with `field` only Ẋ_d stops.
    #[test]
    fn the_stop_rule_holds_the_trajectory_or_the_field() {
        let kin = ContinuumKinematics::octarm();
        let q = bent();
        for (stop, holds) in [(StopRule::Trajectory, true), (StopRule::Field, false)] {
            let g = PlannerGains { eta0: f64::INFINITY, stop, ..gains() };
            let mut pl = Planner::new(g, kin, 0.002, &q);
            // X_d starts at the end effector of q; the arm then measures elsewhere: e ≠ 0.
            let out = pl.step(&q).unwrap();
            assert!(out.stopped);
            assert_eq!(pl.step(&(q + Q::repeat(0.5))).unwrap().u == Q::zeros(), holds, "{stop:?}");
            for _ in 0..499 {
                pl.step(&(q + Q::repeat(0.5))).unwrap();
            }
            // Held, q_d only leaks at the filter's rate ε over the second.
            let (moved, leak) = ((pl.desired().q - q).norm(), g.filter_eps * 1.002 * q.norm());
            assert_eq!(moved <= leak * 1.01, holds, "{stop:?}: q_d moved by {moved} (the leak alone: {leak})");
        }
    }

    /// J_s is the gradient of y_a: it matches finite differences.
    #[test]
    fn j_s_is_the_gradient_of_the_repulsion() {
        let kin = ContinuumKinematics::octarm();
        let g = gains();
        let q = bent();
        let b = body(&kin, &g, &q);
        for c in 0..9 {
            let (mut qp, mut qm) = (q, q);
            qp[c] += 1e-5;
            qm[c] -= 1e-5;
            let fd = (body(&kin, &g, &qp).y_a - body(&kin, &g, &qm).y_a) / 2e-5;
            assert!((fd - b.j_s[c]).abs() <= 1e-6 * (b.j_s.norm() + 1e-12), "actuator {c}: {fd} vs {}", b.j_s[c]);
        }
    }

    /// A planar arm's command is planar: actuators 2 and 3 of each section get the same U, so
    /// the desired trajectory never leaves the grasp plane (the planar restriction).
    #[test]
    fn a_planar_pose_gets_a_planar_command() {
        let kin = ContinuumKinematics::octarm();
        let q = bent();
        let mut pl = Planner::new(gains(), kin, 0.002, &q);
        for _ in 0..100 {
            let out = pl.step(&q).unwrap();
            for s in 0..3 {
                let (a, b) = (out.u[3 * s + 1], out.u[3 * s + 2]);
                assert!((a - b).abs() <= 1e-9 * (1.0 + a.abs()), "section {s}: {a} vs {b}");
            }
        }
        let d = pl.desired();
        for s in 0..3 {
            assert!((d.q[3 * s + 1] - d.q[3 * s + 2]).abs() < 1e-9);
        }
        // A straight arm has a singular plane Jacobian at no pose of the stroke.
        assert!(Planner::new(gains(), kin, 0.002, &Octarm::rest()).step(&Octarm::rest()).is_ok());
    }
}
