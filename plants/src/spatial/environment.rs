//! The spatial slave's environment: the force F_E that virtual objects, friction and a held
//! payload exert on the tool point, in the base frame of the slave.
//!
//! Each object is a penalty contact: a spring–damper along the outward normal of the surface
//! nearest the tool, acting only while the tool is inside. The normal force
//! f_n = max(0, k d − b ẋ·n) is clamped at zero, as in Hunt–Crossley, so that a tool leaving
//! a surface fast is never pulled back in by the damper. Friction is Coulomb's, tangential and
//! opposing the sliding velocity with magnitude up to μ f_n, regularised below a slip speed.
//!
//! The sign convention is that of a wrist force sensor: the result is the force the
//! environment exerts on the tool, the F in M_x ẍ + N_x = T + F.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// A static virtual object; solid on one side of its surface.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Object3 {
    /// The half-space {x : (x − point)·normal < 0} is solid; `normal` points into free space
    /// and need not be a unit vector (it is normalised where used).
    Plane { point: [f64; 3], normal: [f64; 3], stiffness: f64, damping: f64 },
    /// A solid ball.
    Sphere { centre: [f64; 3], radius: f64, stiffness: f64, damping: f64 },
    /// A solid box aligned with the base frame's axes.
    Box { centre: [f64; 3], half_extents: [f64; 3], stiffness: f64, damping: f64 },
}

impl Object3 {
    /// Spring stiffness (N/m) and damping (N·s/m) of the contact.
    pub fn stiffness_damping(&self) -> (f64, f64) {
        match *self {
            Object3::Plane { stiffness, damping, .. }
            | Object3::Sphere { stiffness, damping, .. }
            | Object3::Box { stiffness, damping, .. } => (stiffness, damping),
        }
    }

    /// Penetration depth d > 0 (m) and outward unit normal n at `x`, None when `x` is not
    /// inside. For a box, n is the normal of the face nearest from inside, the one the tool
    /// would leave through soonest, so that the contact pushes it out the shortest way.
    pub fn contact(&self, x: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        let (d, n) = match *self {
            Object3::Plane { point, normal, .. } => {
                let n = Vector3::from(normal).normalize();
                (-(x - Vector3::from(point)).dot(&n), n)
            }
            Object3::Sphere { centre, radius, .. } => {
                let p = x - Vector3::from(centre);
                let r = p.norm();
                // At the very centre every direction is as near; up is as good as any.
                let n = if r > 1e-12 { p / r } else { Vector3::z() };
                (radius - r, n)
            }
            Object3::Box { centre, half_extents, .. } => {
                let p = x - Vector3::from(centre);
                let mut k = 0;
                let mut d = f64::INFINITY;
                for i in 0..3 {
                    let di = half_extents[i] - p[i].abs();
                    if di < d {
                        d = di;
                        k = i;
                    }
                }
                let mut n = Vector3::zeros();
                n[k] = if p[k] < 0.0 { -1.0 } else { 1.0 };
                (d, n)
            }
        };
        (d > 0.0).then_some((d, n))
    }

    fn validate(&self, i: usize) -> Result<(), String> {
        let field = |name: &str| format!("environment.objects[{i}].{name}");
        let finite3 = |name: &str, v: &[f64; 3]| {
            if v.iter().all(|c| c.is_finite()) {
                Ok(())
            } else {
                Err(format!("{} must be finite, got {v:?}", field(name)))
            }
        };
        let (k, b) = self.stiffness_damping();
        for (name, v) in [("stiffness", k), ("damping", b)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{} must be ≥ 0, got {v}", field(name)));
            }
        }
        match self {
            Object3::Plane { point, normal, .. } => {
                finite3("point", point)?;
                finite3("normal", normal)?;
                if Vector3::from(*normal).norm() == 0.0 {
                    return Err(format!("{} must be nonzero", field("normal")));
                }
            }
            Object3::Sphere { centre, radius, .. } => {
                finite3("centre", centre)?;
                if !(radius.is_finite() && *radius > 0.0) {
                    return Err(format!("{} must be > 0, got {radius}", field("radius")));
                }
            }
            Object3::Box { centre, half_extents, .. } => {
                finite3("centre", centre)?;
                if !half_extents.iter().all(|h| h.is_finite() && *h > 0.0) {
                    return Err(format!("{} must be > 0 on every axis, got {half_extents:?}", field("half_extents")));
                }
            }
        }
        Ok(())
    }
}

/// Everything the environment does to the spatial slave's tool.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Environment3 {
    pub objects: Vec<Object3>,
    /// Coulomb friction coefficient μ at every contact (0 = frictionless).
    pub friction: f64,
    /// Slip speed (m/s) below which friction grows linearly with the sliding speed instead of
    /// jumping to μ f_n: a true sgn(v_t) would flip sign at every servo step while the tool
    /// sticks, and the chatter would be felt at the master.
    pub slip_speed: f64,
    /// Mass (kg) of a payload held at the tool, whose weight m·g acts on the tool. Only its
    /// weight is modelled: its inertia is not added to the slave's, so accelerating a heavy
    /// payload takes less force here than it would on a real arm.
    pub payload_kg: f64,
    /// Gravity (m/s²) in the slave's base frame, for the payload's weight.
    pub gravity: [f64; 3],
}

impl Default for Environment3 {
    /// No objects, no friction, no payload; gravity down the base's z, as for the arms.
    fn default() -> Self {
        Self { objects: Vec::new(), friction: 0.0, slip_speed: 1e-3, payload_kg: 0.0, gravity: [0.0, 0.0, -9.81] }
    }
}

impl Environment3 {
    /// Refuses what would make the force meaningless (non-finite or negative gains, an empty
    /// ball or box, a plane without a normal), naming the offending field.
    pub fn validate(&self) -> Result<(), String> {
        for (i, o) in self.objects.iter().enumerate() {
            o.validate(i)?;
        }
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(format!("environment.friction must be ≥ 0, got {}", self.friction));
        }
        if !(self.slip_speed.is_finite() && self.slip_speed > 0.0) {
            return Err(format!("environment.slip_speed must be > 0, got {}", self.slip_speed));
        }
        if !(self.payload_kg.is_finite() && self.payload_kg >= 0.0) {
            return Err(format!("environment.payload_kg must be ≥ 0, got {}", self.payload_kg));
        }
        if !self.gravity.iter().all(|g| g.is_finite()) {
            return Err(format!("environment.gravity must be finite, got {:?}", self.gravity));
        }
        Ok(())
    }

    /// F_E on the tool at `x` moving at `xd`, as a wrist force sensor would read it (the force
    /// the environment exerts on the tool).
    pub fn force(&self, x: &Vector3<f64>, xd: &Vector3<f64>) -> Vector3<f64> {
        let mut f = Vector3::from(self.gravity) * self.payload_kg;
        for o in &self.objects {
            let Some((d, n)) = o.contact(x) else { continue };
            let (k, b) = o.stiffness_damping();
            let vn = xd.dot(&n);
            let f_n = (k * d - b * vn).max(0.0);
            let v_t = xd - n * vn;
            f += n * f_n - v_t * (self.friction * f_n / v_t.norm().max(self.slip_speed));
        }
        f
    }

    /// Deepest penetration (m) into any object at `x`, 0 when free.
    pub fn depth(&self, x: &Vector3<f64>) -> f64 {
        self.objects.iter().filter_map(|o| o.contact(x)).fold(0.0, |m, (d, _)| m.max(d))
    }

    /// Object `i`'s contact at `x` (see [`Object3::contact`]); None also when there is no
    /// object `i`.
    pub fn contact(&self, i: usize, x: &Vector3<f64>) -> Option<(f64, Vector3<f64>)> {
        self.objects.get(i).and_then(|o| o.contact(x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn floor(k: f64, b: f64) -> Object3 {
        Object3::Plane { point: [0.0, 0.0, 0.1], normal: [0.0, 0.0, 2.0], stiffness: k, damping: b }
    }

    fn env(objects: Vec<Object3>, friction: f64) -> Environment3 {
        Environment3 { objects, friction, ..Environment3::default() }
    }

    fn close(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        (a - b).norm() < 1e-9
    }

    #[test]
    fn free_space_gives_exactly_zero() {
        let e = env(
            vec![
                floor(1000.0, 10.0),
                Object3::Sphere { centre: [0.5, 0.0, 0.5], radius: 0.1, stiffness: 1000.0, damping: 10.0 },
                Object3::Box {
                    centre: [0.0, 0.5, 0.5],
                    half_extents: [0.1, 0.1, 0.1],
                    stiffness: 1000.0,
                    damping: 10.0,
                },
            ],
            0.5,
        );
        let x = Vector3::new(0.0, 0.0, 0.5);
        assert_eq!(e.force(&x, &Vector3::new(0.3, -0.2, 0.1)), Vector3::zeros());
        assert_eq!(e.depth(&x), 0.0);
        for i in 0..4 {
            assert_eq!(e.contact(i, &x), None);
        }
    }

    #[test]
    fn plane_pushed_one_millimetre_at_rest_gives_k_times_depth_along_the_normal() {
        let e = env(vec![floor(2000.0, 50.0)], 0.0);
        let f = e.force(&Vector3::new(0.3, -0.4, 0.099), &Vector3::zeros());
        assert!(close(&f, &Vector3::new(0.0, 0.0, 2.0)), "{f}");
        assert!((e.depth(&Vector3::new(0.3, -0.4, 0.099)) - 1e-3).abs() < 1e-12);
        // A tilted plane: the force is along its unit normal.
        let n = Vector3::new(1.0, 1.0, 1.0).normalize();
        let tilted = Object3::Plane { point: [0.0; 3], normal: [1.0, 1.0, 1.0], stiffness: 1000.0, damping: 0.0 };
        let f = env(vec![tilted], 0.0).force(&(-n * 0.002), &Vector3::zeros());
        assert!(close(&f, &(n * 2.0)), "{f}");
    }

    #[test]
    fn never_pulls_when_leaving_fast() {
        let e = env(vec![floor(2000.0, 50.0)], 0.8);
        // k d = 2 N, b ẋ·n = 50 N: the damper alone would pull with 48 N.
        let f = e.force(&Vector3::new(0.0, 0.0, 0.099), &Vector3::new(0.5, 0.0, 1.0));
        assert_eq!(f, Vector3::zeros());
        // Entering, the damper adds: 2 + 50 · 0.1 = 7 N.
        let f = e.force(&Vector3::new(0.0, 0.0, 0.099), &Vector3::new(0.0, 0.0, -0.1));
        assert!(close(&f, &Vector3::new(0.0, 0.0, 7.0)), "{f}");
    }

    #[test]
    fn friction_opposes_sliding_and_saturates_at_mu_f_n() {
        let mu = 0.4;
        let e = env(vec![floor(2000.0, 0.0)], mu);
        let x = Vector3::new(0.0, 0.0, 0.099);
        let f_n = 2.0;
        // Sliding at 0.1 m/s ≫ slip speed (1 mm/s): full Coulomb friction μ f_n = 0.8 N.
        let v = Vector3::new(0.06, -0.08, 0.0);
        let f = e.force(&x, &v);
        let f_t = Vector3::new(f.x, f.y, 0.0);
        assert!((f.z - f_n).abs() < 1e-12);
        assert!((f_t.norm() - mu * f_n).abs() < 1e-12, "{f_t}");
        assert!(close(&f_t, &(-v.normalize() * mu * f_n)));
        // Creeping at half the slip speed: half of it, still opposing, never above μ f_n.
        let slow = Vector3::new(0.0, 5e-4, 0.0);
        let f = e.force(&x, &slow);
        assert!(close(&f, &Vector3::new(0.0, -0.5 * mu * f_n, f_n)), "{f}");
        for s in [0.0, 1e-5, 1e-4, 1e-3, 1e-2, 1.0, 100.0] {
            let f = e.force(&x, &Vector3::new(s, 0.0, 0.0));
            assert!(f.x.abs() <= mu * f_n + 1e-15 && f.x <= 0.0, "{s}: {f}");
        }
        // No normal force, no friction.
        let e = env(vec![floor(0.0, 0.0)], mu);
        assert_eq!(e.force(&x, &v), Vector3::zeros());
    }

    #[test]
    fn sphere_pushes_radially_out() {
        let s = Object3::Sphere { centre: [0.5, 0.0, 0.2], radius: 0.1, stiffness: 500.0, damping: 0.0 };
        let dir = Vector3::new(2.0, -1.0, 2.0) / 3.0;
        let x = Vector3::new(0.5, 0.0, 0.2) + dir * 0.09;
        let (d, n) = s.contact(&x).unwrap();
        assert!((d - 0.01).abs() < 1e-12);
        assert!(close(&n, &dir));
        let f = env(vec![s], 0.0).force(&x, &Vector3::zeros());
        assert!(close(&f, &(dir * 5.0)), "{f}");
        assert_eq!(s.contact(&(Vector3::new(0.5, 0.0, 0.2) + dir * 0.11)), None);
    }

    #[test]
    fn box_pushes_out_through_the_nearest_face() {
        let b =
            Object3::Box { centre: [1.0, 2.0, 3.0], half_extents: [0.1, 0.2, 0.3], stiffness: 1000.0, damping: 0.0 };
        let c = Vector3::new(1.0, 2.0, 3.0);
        // 0.02 from the −y face, 0.07 from the +x face, 0.25 from the ±z faces.
        let x = c + Vector3::new(0.03, -0.18, 0.05);
        let (d, n) = b.contact(&x).unwrap();
        assert!((d - 0.02).abs() < 1e-12, "{d}");
        assert_eq!(n, Vector3::new(0.0, -1.0, 0.0));
        let x = c + Vector3::new(0.0, 0.0, 0.29);
        let (d, n) = b.contact(&x).unwrap();
        assert!((d - 0.01).abs() < 1e-12, "{d}");
        assert_eq!(n, Vector3::new(0.0, 0.0, 1.0));
        let f = env(vec![b], 0.0).force(&x, &Vector3::zeros());
        assert!(close(&f, &Vector3::new(0.0, 0.0, 10.0)), "{f}");
        assert_eq!(b.contact(&(c + Vector3::new(0.11, 0.0, 0.0))), None);
    }

    #[test]
    fn depth_is_the_deepest_penetration() {
        let e = env(
            vec![
                floor(1000.0, 0.0),
                Object3::Sphere { centre: [0.0, 0.0, 0.0], radius: 0.2, stiffness: 1000.0, damping: 0.0 },
            ],
            0.0,
        );
        // 0.03 below the floor, 0.2 − |x| ≈ 0.0345 inside the ball.
        let x = Vector3::new(0.0, 0.15, 0.07);
        let r = x.norm();
        assert!((e.depth(&x) - (0.2 - r).max(0.03)).abs() < 1e-12);
        assert!((e.depth(&Vector3::new(0.0, 0.0, 0.095)) - 0.105).abs() < 1e-12);
        assert_eq!(e.depth(&Vector3::new(0.0, 0.5, 0.5)), 0.0);
    }

    #[test]
    fn payload_weighs_on_the_tool() {
        let e = Environment3 { payload_kg: 2.0, ..Environment3::default() };
        let f = e.force(&Vector3::new(0.4, 0.0, 0.5), &Vector3::new(1.0, 0.0, 0.0));
        assert!(close(&f, &Vector3::new(0.0, 0.0, -19.62)), "{f}");
        // Resting on the floor, the contact carries it: 19.62 N at 9.81 mm with k = 2000.
        let e = Environment3 { objects: vec![floor(2000.0, 0.0)], payload_kg: 2.0, ..Environment3::default() };
        assert!(e.force(&Vector3::new(0.0, 0.0, 0.1 - 9.81e-3), &Vector3::zeros()).norm() < 1e-9);
    }

    #[test]
    fn validate_names_the_object_and_field() {
        assert_eq!(Environment3::default().validate(), Ok(()));
        let e = env(
            vec![floor(1.0, 1.0), Object3::Sphere { centre: [0.0; 3], radius: -0.1, stiffness: 1.0, damping: 0.0 }],
            0.0,
        );
        let err = e.validate().unwrap_err();
        assert!(err.starts_with("environment.objects[1].radius must be > 0"), "{err}");
        let e = env(vec![Object3::Plane { point: [0.0; 3], normal: [0.0; 3], stiffness: 1.0, damping: 0.0 }], 0.0);
        assert_eq!(e.validate().unwrap_err(), "environment.objects[0].normal must be nonzero");
        let e = env(
            vec![Object3::Box { centre: [0.0; 3], half_extents: [0.1, 0.0, 0.1], stiffness: 1.0, damping: 0.0 }],
            0.0,
        );
        assert!(e.validate().unwrap_err().starts_with("environment.objects[0].half_extents must be > 0"));
        let e = env(vec![floor(1.0, -1.0)], 0.0);
        assert!(e.validate().unwrap_err().starts_with("environment.objects[0].damping must be ≥ 0"));
        let e = env(vec![floor(f64::NAN, 1.0)], 0.0);
        assert!(e.validate().unwrap_err().starts_with("environment.objects[0].stiffness"));
        assert!(env(vec![], -0.1).validate().unwrap_err().starts_with("environment.friction"));
        let e = Environment3 { slip_speed: 0.0, ..Environment3::default() };
        assert!(e.validate().unwrap_err().starts_with("environment.slip_speed must be > 0"));
        let e = Environment3 { payload_kg: -1.0, ..Environment3::default() };
        assert!(e.validate().unwrap_err().starts_with("environment.payload_kg"));
    }

    #[test]
    fn serde_round_trip_and_defaults() {
        let e = Environment3 {
            objects: vec![
                floor(1500.0, 20.0),
                Object3::Sphere { centre: [0.5, -0.1, 0.3], radius: 0.05, stiffness: 800.0, damping: 5.0 },
                Object3::Box {
                    centre: [0.4, 0.2, 0.1],
                    half_extents: [0.1, 0.05, 0.1],
                    stiffness: 3000.0,
                    damping: 30.0,
                },
            ],
            friction: 0.3,
            slip_speed: 2e-3,
            payload_kg: 0.5,
            gravity: [0.0, 0.0, -9.80665],
        };
        let text = serde_json::to_string(&e).unwrap();
        assert_eq!(serde_json::from_str::<Environment3>(&text).unwrap(), e);
        assert!(text.contains(r#""kind":"box""#), "{text}");
        let e: Environment3 = serde_json::from_str(
            r#"{"objects":[{"kind":"sphere","centre":[0,0,0],"radius":0.1,"stiffness":1,"damping":0}]}"#,
        )
        .unwrap();
        assert_eq!(e.slip_speed, 1e-3);
        assert_eq!(e.gravity, [0.0, 0.0, -9.81]);
        assert_eq!(e.friction, 0.0);
        assert!(serde_json::from_str::<Environment3>(r#"{"frction":0.1}"#).is_err());
        assert!(serde_json::from_str::<Object3>(
            r#"{"kind":"sphere","centre":[0,0,0],"radius":0.1,"stiffness":1,"damping":0,"mass":1}"#
        )
        .is_err());
    }
}
