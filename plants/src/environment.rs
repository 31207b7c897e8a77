//! The slave's environment: the force F_E it exerts on the slave's end effector, in task space.
//!
//! * [`ThesisForce`] — the time-varying signal (4.75), F_E = 0.1 M₂ [−sin t, −cos t]ᵀ.
//! * [`Contact`] — penalty contact with virtual objects: a stiff wall (half-plane) and a
//!   circular object, each a spring–damper that only pushes.
//!
//! # Which space (4.75) lives in (SPEC trap 2)
//!
//! The thesis calls (4.75) a *joint-space* force and builds it from the joint inertia M₂ of
//! (4.71), while its laws (4.1)–(4.2) are task-space and its circle is in metres. We read it
//! literally ([`ForceSpace::Joint`], the default): the environment applies the joint torque
//! τ_E = 0.1 M₂(q_s)[−sin t, −cos t]ᵀ, which in the task-space model is F_E = J⁻ᵀ τ_E
//! (up to 0.17 N at the start pose, 0.31 N round the circle). [`ForceSpace::Task`] instead uses the task inertia,
//! F_E = 0.1 M_x [−sin t, −cos t]ᵀ (up to 0.28 N at the start, 1.1 N round the circle). Either way, with the MIF target K_T = 1 N/m
//! the forcing, at the target's resonance (1 rad/s with M_T = B_T = K_T = I), moves the desired
//! trajectory by tens of centimetres — comparable to the 0.2 m circle. See docs/DESIGN.md.

use crate::arm::ContactModel;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ForceSpace {
    #[default]
    Joint,
    Task,
}

/// (4.75) with its scale (0.1 in the thesis) and the reading of its space.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ThesisForce {
    #[serde(default = "ThesisForce::default_scale")]
    pub scale: f64,
    #[serde(default)]
    pub space: ForceSpace,
}

impl ThesisForce {
    fn default_scale() -> f64 {
        0.1
    }

    /// F_E at time `t` for the slave state `at` describes.
    pub fn force(&self, t: f64, at: &ContactModel) -> Vector2<f64> {
        let w = Vector2::new(-t.sin(), -t.cos()) * self.scale;
        match self.space {
            ForceSpace::Joint => at.jacobian_inv.transpose() * (at.mass * w),
            ForceSpace::Task => at.m_x * w,
        }
    }
}

/// A penalty contact between the slave's end effector and a virtual object.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Contact {
    /// The half-plane {x : (x − point)·normal < 0} is solid; `normal` points into free space.
    Wall { point: [f64; 2], normal: [f64; 2], stiffness: f64, damping: f64 },
    /// A solid disc.
    Disc { centre: [f64; 2], radius: f64, stiffness: f64, damping: f64 },
}

impl Contact {
    /// Penetration depth (m, > 0 inside) and the outward unit normal at `x`.
    pub fn penetration(&self, x: &Vector2<f64>) -> (f64, Vector2<f64>) {
        match *self {
            Contact::Wall { point, normal, .. } => {
                let n = Vector2::from(normal).normalize();
                (-(x - Vector2::from(point)).dot(&n), n)
            }
            Contact::Disc { centre, radius, .. } => {
                let d = x - Vector2::from(centre);
                let r = d.norm();
                let n = if r > 1e-12 { d / r } else { Vector2::new(1.0, 0.0) };
                (radius - r, n)
            }
        }
    }

    /// Spring–damper along the normal while penetrating; never pulls (Hunt–Crossley-style
    /// clamping at zero).
    pub fn force(&self, x: &Vector2<f64>, xd: &Vector2<f64>) -> Vector2<f64> {
        let (k, b) = match *self {
            Contact::Wall { stiffness, damping, .. } | Contact::Disc { stiffness, damping, .. } => (stiffness, damping),
        };
        let (depth, n) = self.penetration(x);
        if depth <= 0.0 {
            return Vector2::zeros();
        }
        n * (k * depth - b * xd.dot(&n)).max(0.0)
    }
}

/// Everything the environment does to the slave.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Environment {
    /// The (4.75) signal, if present.
    #[serde(default)]
    pub thesis_force: Option<ThesisForce>,
    #[serde(default)]
    pub contacts: Vec<Contact>,
}

impl Environment {
    /// F_E at time t for the slave state `at` describes.
    pub fn force(&self, t: f64, at: &ContactModel) -> Vector2<f64> {
        let mut f = self.thesis_force.map_or(Vector2::zeros(), |e| e.force(t, at));
        for c in &self.contacts {
            f += c.force(&at.x, &at.xd);
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::arm::{Arm, ArmState};
    use crate::wam2::Wam2;

    #[test]
    fn wall_pushes_only_when_penetrated() {
        let wall = Contact::Wall { point: [0.6, 0.0], normal: [-1.0, 0.0], stiffness: 1000.0, damping: 100.0 };
        assert_eq!(wall.force(&Vector2::new(0.59, 0.0), &Vector2::zeros()), Vector2::zeros());
        let f = wall.force(&Vector2::new(0.61, 0.0), &Vector2::zeros());
        assert!((f - Vector2::new(-10.0, 0.0)).norm() < 1e-9);
        // Moving out fast: the damper would pull, the clamp forbids it.
        assert_eq!(wall.force(&Vector2::new(0.601, 0.0), &Vector2::new(-10.0, 0.0)), Vector2::zeros());
    }

    #[test]
    fn disc_pushes_radially_out() {
        let disc = Contact::Disc { centre: [0.0, 0.0], radius: 0.1, stiffness: 500.0, damping: 0.0 };
        let f = disc.force(&Vector2::new(0.0, 0.09), &Vector2::zeros());
        assert!((f - Vector2::new(0.0, 5.0)).norm() < 1e-9);
    }

    #[test]
    fn thesis_force_joint_reading_maps_through_the_jacobian() {
        let arm = Wam2::thesis();
        let s = ArmState::at_rest(Wam2::start_pose());
        let tm = crate::TaskModel::of(&arm, &s).unwrap();
        let e = ThesisForce { scale: 0.1, space: ForceSpace::Joint };
        let t = 0.7;
        let fe = e.force(t, &tm.contact());
        // Jᵀ F_E must give back the printed joint torque 0.1 M₂ [−sin t, −cos t]ᵀ.
        let tau = arm.mass_matrix(&s.q) * Vector2::new(-t.sin(), -t.cos()) * 0.1;
        assert!((tm.jacobian.transpose() * fe - tau).norm() < 1e-12);
    }
}
