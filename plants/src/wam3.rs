//! The three-link planar Barrett WAM of the thesis' whole-arm grasping experiment (Chapter 2,
//! experiment section), and contact of its whole body with a circular object.
//!
//! # Link lengths and the angle convention (documented choices)
//!
//! The thesis gives q(0) = (98°, 45.8°, 31°) with the end effector at (0.368, −0.883) m, and no
//! link lengths. With the usual relative convention (link k at Σ_{j≤k} q_j from +x) no
//! plausible lengths reproduce that pair. With joint 1 measured clockwise from +x and joints 2
//! and 3 counter-clockwise relative to the previous link,
//!
//! φ₁ = −q₁,   φ₂ = −q₁ + q₂,   φ₃ = −q₁ + q₂ + q₃,
//!
//! the WAM's upper arm and forearm (0.55 m and 0.30 m, its DH d₃ and d₅) and a 0.28 m wrist
//! and hand give (0.3684, −0.8829) m: 0.4 mm from the printed pair, within its rounding. We
//! simulate in the chain's standard coordinates θ = S q with S = diag(−1, 1, 1) (θ₁ = −q₁), and
//! report joint angles in the thesis' q. Every controller of Chapter 2 is diagonal per joint,
//! so it is the same law in either coordinates.
//!
//! # Dynamics (invented: the thesis gives none)
//!
//! Masses 2.5, 2.4 and 0.6 kg (upper arm; elbow and forearm; wrist and hand — of the order of
//! the WAM's published link masses), centres of mass mid-link, slender-rod inertias, viscous
//! joint friction 1.0, 0.5 and 0.2 N·m·s, no Coulomb friction (Chapter 4's finding: the
//! RISE-type laws assume smooth dynamics), horizontal plane (no gravity). The controller
//! knows none of this.

use crate::arm::Friction;
use crate::planar::{LinkParams, PlanarArm};
use nalgebra::{SVector, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// The thesis' start pose q(0), degrees, in its own convention.
pub const START_DEG: [f64; 3] = [98.0, 45.8, 31.0];
/// The end effector the thesis prints for q(0) (m).
pub const START_END_EFFECTOR: [f64; 2] = [0.368, -0.883];
/// Link lengths chosen to reproduce that pair (see the module docs).
pub const LENGTHS: [f64; 3] = [0.55, 0.30, 0.28];
const MASSES: [f64; 3] = [2.5, 2.4, 0.6];
const VISCOUS: [f64; 3] = [1.0, 0.5, 0.2];

/// The sign map between the thesis' joint angles q and the chain's θ: θ = S q, q = S θ.
pub const SIGNS: [f64; 3] = [-1.0, 1.0, 1.0];

pub fn to_chain(q: &Vector3<f64>) -> Vector3<f64> {
    q.component_mul(&Vector3::from(SIGNS))
}

pub fn to_thesis(theta: &Vector3<f64>) -> Vector3<f64> {
    theta.component_mul(&Vector3::from(SIGNS))
}

/// The arm with the default (documented) parameters.
pub fn arm() -> PlanarArm<3> {
    arm_with(LENGTHS, MASSES, VISCOUS)
}

/// The arm with other lengths, masses and viscous friction (slender rods, mid-link centres).
pub fn arm_with(lengths: [f64; 3], masses: [f64; 3], viscous: [f64; 3]) -> PlanarArm<3> {
    let links = [0, 1, 2].map(|i| LinkParams {
        length: lengths[i],
        mass: masses[i],
        com: lengths[i] / 2.0,
        inertia: masses[i] * lengths[i] * lengths[i] / 12.0,
    });
    PlanarArm::new(links).with_friction(Friction { viscous, coulomb: [0.0; 3] })
}

/// The start pose in chain coordinates (rad).
pub fn start_theta() -> Vector3<f64> {
    to_chain(&Vector3::from(START_DEG.map(f64::to_radians)))
}

/// A rigid disc the whole arm can touch, seen by the arm's links as a penalty contact: a link
/// whose centre line comes closer to the centre than `radius + half_width` is pushed out along
/// the normal with `stiffness · depth + damping · (rate of penetration)` (never pulled), at its
/// point nearest the centre. Frictionless. Unknown to the controller.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DiscObject {
    pub centre: [f64; 2],
    /// The object's radius (m).
    pub radius: f64,
    /// Half the arm's thickness (m): contact begins when a link's centre line is this close to
    /// the object's surface.
    pub half_width: f64,
    /// N/m.
    pub stiffness: f64,
    /// N·s/m.
    pub damping: f64,
}

impl DiscObject {
    /// The thesis' object: centre (0.307, −0.117) m, radius 0.12 m; with a 4 cm half-width
    /// arm, contact at 0.16 m from the centre — the radius the thesis uses for its repulsion
    /// "to take into account the width of the arm".
    pub const THESIS: Self =
        Self { centre: [0.307, -0.117], radius: 0.12, half_width: 0.04, stiffness: 2.0e4, damping: 100.0 };

    pub fn contact_radius(&self) -> f64 {
        self.radius + self.half_width
    }
}

/// One link's contact at a state.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LinkContact {
    /// How far the link's centre line is inside the contact radius (m; ≤ 0: no contact).
    pub depth: f64,
    /// The normal force on the link (N, ≥ 0).
    pub force: f64,
    /// Where on the link (fraction of its length from its joint).
    pub at: f64,
}

/// The fraction along segment a→b of the point nearest `c`, and that point.
fn nearest_on_segment(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>) -> (f64, Vector2<f64>) {
    let ab = b - a;
    let len2 = ab.norm_squared();
    let s = if len2 > 0.0 { ((c - a).dot(&ab) / len2).clamp(0.0, 1.0) } else { 0.0 };
    (s, a + ab * s)
}

/// The joint torque the object exerts on the arm at (θ, θ̇), and each link's contact.
pub fn contact_torque<const N: usize>(
    arm: &PlanarArm<N>,
    object: &DiscObject,
    theta: &SVector<f64, N>,
    theta_dot: &SVector<f64, N>,
) -> (SVector<f64, N>, [LinkContact; N]) {
    let c = Vector2::from(object.centre);
    let r = object.contact_radius();
    let mut tau = SVector::<f64, N>::zeros();
    let mut links = [LinkContact::default(); N];
    let mut base = Vector2::zeros();
    let mut prev_at_tip = false;
    for (i, link) in links.iter_mut().enumerate() {
        let tip = arm.chain.point(theta, i, 1.0);
        let (s, p) = nearest_on_segment(base, tip, c);
        base = tip;
        // A joint nearest to the object belongs to both links that meet there: push it once.
        let shared_joint = prev_at_tip && s == 0.0;
        prev_at_tip = s == 1.0;
        let d = p - c;
        let dist = d.norm();
        let depth = r - dist;
        *link = LinkContact { depth, force: 0.0, at: s };
        if depth <= 0.0 || dist == 0.0 || shared_joint {
            continue;
        }
        let n = d / dist;
        let j = arm.chain.point_jacobian(theta, i, s);
        let depth_rate = -n.dot(&(j * theta_dot));
        let force = (object.stiffness * depth + object.damping * depth_rate).max(0.0);
        link.force = force;
        tau += j.transpose() * (n * force);
    }
    (tau, links)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::Arm;

    #[test]
    fn the_start_pose_puts_the_end_effector_where_the_thesis_says() {
        let x = arm().chain.end_effector(&start_theta());
        let err = (x - Vector2::from(START_END_EFFECTOR)).norm();
        assert!(err < 1e-3, "end effector at {x:?}, {err:e} m from the thesis' (0.368, −0.883)");
        assert_eq!(
            to_thesis(&start_theta())
                .map(f64::to_degrees)
                .iter()
                .map(|v| (v * 10.0).round() / 10.0)
                .collect::<Vec<_>>(),
            START_DEG
        );
    }

    #[test]
    fn the_object_pushes_out_along_the_normal_and_never_pulls() {
        let arm = arm();
        // A straight arm along +x, object centred 0.1 m below link 1's middle.
        let theta = Vector3::zeros();
        let obj = DiscObject { centre: [0.275, -0.1], ..DiscObject::THESIS };
        let (tau, links) = contact_torque(&arm, &obj, &theta, &Vector3::zeros());
        assert!((links[0].depth - 0.06).abs() < 1e-12 && (links[0].at - 0.5).abs() < 1e-12);
        assert!((links[0].force - 0.06 * obj.stiffness).abs() < 1e-9);
        // The force pushes link 1 up (+y) at 0.275 m: τ₁ = 0.275 · F.
        assert!((tau[0] - 0.275 * links[0].force).abs() < 1e-9 && tau[1] == 0.0 && tau[2] == 0.0);
        // Moving out of the object fast enough: the damper would pull, so the force is zero.
        let (tau, links) = contact_torque(&arm, &obj, &theta, &Vector3::new(100.0, 0.0, 0.0));
        assert_eq!((tau, links[0].force), (Vector3::zeros(), 0.0));
        // Far away: nothing.
        let far = DiscObject { centre: [5.0, 5.0], ..obj };
        assert_eq!(contact_torque(&arm, &far, &theta, &Vector3::zeros()).0, Vector3::zeros());
        assert!(arm.mass_matrix(&theta).cholesky().is_some());
        // The elbow nearest to the object: pushed once (by link 1), not by both links.
        let theta = Vector3::new(0.0, 1.2, 0.0);
        let elbow = arm.chain.point(&theta, 0, 1.0);
        // Outside the bend: beyond link 1's end and behind link 2's start.
        let obj = DiscObject { centre: [elbow[0] + 0.15 * 0.301, elbow[1] - 0.15 * 0.954], ..DiscObject::THESIS };
        let (_, links) = contact_torque(&arm, &obj, &theta, &Vector3::zeros());
        assert!(links[0].force > 0.0 && links[0].at == 1.0 && links[1].at == 0.0, "{links:?}");
        assert!((links[0].depth - 0.01).abs() < 1e-4, "{links:?}");
        assert_eq!(links[1].force, 0.0, "the elbow was pushed twice: {links:?}");
    }
}
