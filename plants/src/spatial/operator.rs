//! The simulated operator on a spatial master's handle: the force F_H a hand applies, in the
//! master's base frame.
//!
//! The same models as the planar [`crate::operator`] — no hand, a spring–damper hand pulling
//! the handle toward where it wants it to be, or a scripted force — in three dimensions. They
//! are separate types because serde cannot derive for arrays of a generic length.

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;

/// An orthonormal basis (u, v) of the plane through the origin with normal `normal` (any
/// nonzero length), such that (u, v, n̂) is right-handed: turning from u to v is
/// counter-clockwise seen from the normal's tip.
///
/// u = normalize(n̂ × e), with e the base axis least aligned with n̂ (the first on a tie), so
/// that the cross product is never near zero and u depends only on the normal: the same circle
/// is drawn from the same starting point wherever it is computed. v = n̂ × u.
pub fn plane_basis(normal: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    let n = normal.normalize();
    let a = n.abs();
    let e = if a.x <= a.y && a.x <= a.z {
        Vector3::x()
    } else if a.y <= a.z {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let u = n.cross(&e).normalize();
    (u, n.cross(&u))
}

/// Where the hand wants the handle to be.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum HandTarget3 {
    /// A fixed point (m).
    Fixed { point: [f64; 3] },
    /// The handle's position at t = 0 (a hand that just holds on).
    Hold,
    /// A point moving on a circle of `radius` (m) about `centre` (m), in the plane with normal
    /// `normal`, once per `period` (s) counter-clockwise seen from the normal's tip (negative:
    /// the other way), starting `phase` (rad) from the u of [`plane_basis`]:
    /// centre + r (cos a · u + sin a · v), a = phase + 2π t / period.
    Circle {
        centre: [f64; 3],
        normal: [f64; 3],
        radius: f64,
        period: f64,
        #[serde(default)]
        phase: f64,
    },
}

/// A scripted force profile (N), zero before `start` (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ForceProfile3 {
    /// A constant force from `start` to `end` (forever if absent), ramped in over `ramp` seconds
    /// (a step if zero) so that Assumption 1 (bounded Ḟ) holds when asked to.
    Constant {
        force: [f64; 3],
        #[serde(default)]
        start: f64,
        #[serde(default)]
        end: Option<f64>,
        #[serde(default)]
        ramp: f64,
    },
}

impl ForceProfile3 {
    pub fn at(&self, t: f64) -> Vector3<f64> {
        match *self {
            ForceProfile3::Constant { force, start, end, ramp } => {
                Vector3::from(force) * crate::operator::constant_weight(t, start, end, ramp)
            }
        }
    }

    fn validate(&self, at: &str) -> Result<(), String> {
        match *self {
            ForceProfile3::Constant { force, start, end, ramp } => {
                if !force.iter().all(|f| f.is_finite()) {
                    return Err(format!("{at}.force must be finite, got {force:?}"));
                }
                if !start.is_finite() {
                    return Err(format!("{at}.start must be finite, got {start}"));
                }
                if let Some(e) = end.filter(|e| !e.is_finite()) {
                    return Err(format!("{at}.end must be finite, got {e}"));
                }
                if !(ramp.is_finite() && ramp >= 0.0) {
                    return Err(format!("{at}.ramp must be ≥ 0, got {ramp}"));
                }
                Ok(())
            }
        }
    }
}

/// The operator model as configured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Operator3 {
    /// Nobody holds the handle: F_H = 0.
    #[default]
    HandsOff,
    /// F_H = K_h (x_h(t) − x_m) − B_h ẋ_m (+ an optional scripted push).
    SpringDamper {
        /// N/m
        stiffness: f64,
        /// N·s/m
        damping: f64,
        target: HandTarget3,
        #[serde(default)]
        push: Option<ForceProfile3>,
    },
    /// F_H is the scripted profile, whatever the handle does.
    Force { profile: ForceProfile3 },
}

impl Operator3 {
    /// Refuses what would make F_H non-finite or the hand a source of energy (negative gains),
    /// and a circle without a plane or a period, naming the offending field.
    pub fn validate(&self) -> Result<(), String> {
        match self {
            Operator3::HandsOff => Ok(()),
            Operator3::SpringDamper { stiffness, damping, target, push } => {
                for (name, v) in [("stiffness", *stiffness), ("damping", *damping)] {
                    if !(v.is_finite() && v >= 0.0) {
                        return Err(format!("operator.{name} must be ≥ 0, got {v}"));
                    }
                }
                validate_target(target)?;
                push.map_or(Ok(()), |p| p.validate("operator.push"))
            }
            Operator3::Force { profile } => profile.validate("operator.profile"),
        }
    }
}

fn validate_target(target: &HandTarget3) -> Result<(), String> {
    let finite3 = |name: &str, v: &[f64; 3]| {
        if v.iter().all(|c| c.is_finite()) {
            Ok(())
        } else {
            Err(format!("operator.target.{name} must be finite, got {v:?}"))
        }
    };
    match target {
        HandTarget3::Hold => Ok(()),
        HandTarget3::Fixed { point } => finite3("point", point),
        HandTarget3::Circle { centre, normal, radius, period, phase } => {
            finite3("centre", centre)?;
            finite3("normal", normal)?;
            if Vector3::from(*normal).norm() == 0.0 {
                return Err("operator.target.normal must be nonzero".into());
            }
            if !(radius.is_finite() && *radius >= 0.0) {
                return Err(format!("operator.target.radius must be ≥ 0, got {radius}"));
            }
            if !(period.is_finite() && *period != 0.0) {
                return Err(format!("operator.target.period must be finite and nonzero, got {period}"));
            }
            if !phase.is_finite() {
                return Err(format!("operator.target.phase must be finite, got {phase}"));
            }
            Ok(())
        }
    }
}

/// An operator bound to a session: `Hold` resolved to the handle's start position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hand3 {
    model: Operator3,
    start: Vector3<f64>,
    /// A circle target's (u, v), found once: the hand's force is evaluated at every integrator
    /// stage on the servo thread.
    circle_basis: (Vector3<f64>, Vector3<f64>),
}

impl Hand3 {
    pub fn new(model: Operator3, handle_start: Vector3<f64>) -> Self {
        let circle_basis = match model {
            Operator3::SpringDamper { target: HandTarget3::Circle { normal, .. }, .. } => {
                plane_basis(&Vector3::from(normal))
            }
            _ => (Vector3::x(), Vector3::y()),
        };
        Self { model, start: handle_start, circle_basis }
    }

    /// The operator model it was made from.
    pub fn model(&self) -> Operator3 {
        self.model
    }

    /// The handle's position at the start (what `Hold` holds).
    pub fn start(&self) -> Vector3<f64> {
        self.start
    }

    /// Where the hand wants the handle at time t (None when no hand holds it).
    pub fn target(&self, t: f64) -> Option<Vector3<f64>> {
        match self.model {
            Operator3::SpringDamper { target, .. } => Some(match target {
                HandTarget3::Fixed { point } => Vector3::from(point),
                HandTarget3::Hold => self.start,
                HandTarget3::Circle { centre, radius, period, phase, .. } => {
                    let (u, v) = self.circle_basis;
                    let a = phase + 2.0 * PI * t / period;
                    Vector3::from(centre) + (u * a.cos() + v * a.sin()) * radius
                }
            }),
            _ => None,
        }
    }

    /// F_H on the handle at position `x` moving at `xd`.
    pub fn force(&self, t: f64, x: &Vector3<f64>, xd: &Vector3<f64>) -> Vector3<f64> {
        match self.model {
            Operator3::HandsOff => Vector3::zeros(),
            Operator3::SpringDamper { stiffness, damping, push, .. } => {
                let xh = self.target(t).unwrap_or(*x);
                (xh - x) * stiffness - xd * damping + push.map_or(Vector3::zeros(), |p| p.at(t))
            }
            Operator3::Force { profile } => profile.at(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn circle(normal: [f64; 3], period: f64) -> HandTarget3 {
        HandTarget3::Circle { centre: [0.4, -0.1, 0.3], normal, radius: 0.15, period, phase: 0.3 }
    }

    fn spring(target: HandTarget3) -> Operator3 {
        Operator3::SpringDamper { stiffness: 100.0, damping: 5.0, target, push: None }
    }

    #[test]
    fn spring_damper_pulls_toward_the_target() {
        let hand = Hand3::new(spring(HandTarget3::Hold), Vector3::new(0.5, -0.1, 0.2));
        let f = hand.force(1.0, &Vector3::new(0.51, -0.1, 0.18), &Vector3::new(0.2, 0.0, -0.4));
        // 100 · (−0.01, 0, 0.02) − 5 · (0.2, 0, −0.4)
        assert!((f - Vector3::new(-2.0, 0.0, 4.0)).norm() < 1e-12, "{f}");
        let push = ForceProfile3::Constant { force: [0.0, 1.5, 0.0], start: 0.0, end: None, ramp: 0.0 };
        let op = Operator3::SpringDamper {
            stiffness: 50.0,
            damping: 0.0,
            target: HandTarget3::Fixed { point: [0.0, 0.0, 0.1] },
            push: Some(push),
        };
        let f = Hand3::new(op, Vector3::zeros()).force(2.0, &Vector3::zeros(), &Vector3::x());
        assert!((f - Vector3::new(0.0, 1.5, 5.0)).norm() < 1e-12, "{f}");
        let hands_off = Hand3::new(Operator3::HandsOff, Vector3::zeros());
        assert_eq!(hands_off.force(1.0, &Vector3::x(), &Vector3::y()), Vector3::zeros());
        assert_eq!(hands_off.target(1.0), None);
    }

    #[test]
    fn plane_basis_is_orthonormal_and_right_handed() {
        for n in [[0.0, 0.0, 1.0], [0.0, 0.0, -3.0], [1.0, 0.0, 0.0], [0.3, -0.7, 0.2], [1.0, 1.0, 1.0]] {
            let n = Vector3::from(n);
            let (u, v) = plane_basis(&n);
            assert!((u.norm() - 1.0).abs() < 1e-12 && (v.norm() - 1.0).abs() < 1e-12);
            assert!(u.dot(&n).abs() < 1e-12 && v.dot(&n).abs() < 1e-12 && u.dot(&v).abs() < 1e-12);
            assert!((u.cross(&v) - n.normalize()).norm() < 1e-12);
        }
        // About +z the least aligned axis is x: u = z × x = y.
        assert_eq!(plane_basis(&Vector3::z()), (Vector3::y(), -Vector3::x()));
    }

    #[test]
    fn circle_stays_in_its_plane_at_its_radius_and_turns_counter_clockwise() {
        for normal in [[0.0, 0.0, 1.0], [0.3, -0.7, 0.2], [-1.0, 0.0, 0.0]] {
            let n = Vector3::from(normal).normalize();
            let c = Vector3::new(0.4, -0.1, 0.3);
            for period in [4.0, -4.0] {
                let hand = Hand3::new(spring(circle(normal, period)), Vector3::zeros());
                for k in 0..20 {
                    let t1 = 0.37 * k as f64;
                    let p1 = hand.target(t1).unwrap() - c;
                    assert!(p1.dot(&n).abs() < 1e-12, "out of plane at t = {t1}");
                    assert!((p1.norm() - 0.15).abs() < 1e-12, "off radius at t = {t1}");
                    let p2 = hand.target(t1 + 0.01).unwrap() - c;
                    assert!(p1.cross(&p2).dot(&n) * period.signum() > 0.0, "wrong way at t = {t1}");
                }
            }
        }
        // At t = 0 with no phase the point is centre + r u.
        let target =
            HandTarget3::Circle { centre: [0.0; 3], normal: [0.0, 0.0, 2.0], radius: 0.2, period: 3.0, phase: 0.0 };
        let p0 = Hand3::new(spring(target), Vector3::zeros()).target(0.0).unwrap();
        assert!((p0 - plane_basis(&Vector3::z()).0 * 0.2).norm() < 1e-15);
    }

    #[test]
    fn constant_profile_ramps_and_ends() {
        let p = ForceProfile3::Constant { force: [2.0, -1.0, 4.0], start: 1.0, end: Some(3.0), ramp: 0.5 };
        assert_eq!(p.at(0.5), Vector3::zeros());
        assert!((p.at(1.25) - Vector3::new(1.0, -0.5, 2.0)).norm() < 1e-12);
        assert!((p.at(2.0) - Vector3::new(2.0, -1.0, 4.0)).norm() < 1e-12);
        assert_eq!(p.at(3.0), Vector3::zeros());
        let step = ForceProfile3::Constant { force: [0.0, 0.0, -1.0], start: 0.5, end: None, ramp: 0.0 };
        assert_eq!(step.at(0.5), Vector3::new(0.0, 0.0, -1.0));
        assert_eq!(step.at(1e6), Vector3::new(0.0, 0.0, -1.0));
        let hand = Hand3::new(Operator3::Force { profile: p }, Vector3::zeros());
        assert_eq!(hand.force(2.0, &Vector3::x(), &Vector3::y()), Vector3::new(2.0, -1.0, 4.0));
    }

    #[test]
    fn validate_names_the_field() {
        assert_eq!(Operator3::HandsOff.validate(), Ok(()));
        assert_eq!(spring(circle([0.0, 1.0, 0.0], -2.0)).validate(), Ok(()));
        let err = |op: Operator3| op.validate().unwrap_err();
        let bad = Operator3::SpringDamper { stiffness: -1.0, damping: 0.0, target: HandTarget3::Hold, push: None };
        assert!(err(bad).starts_with("operator.stiffness must be ≥ 0"));
        let bad = Operator3::SpringDamper { stiffness: 1.0, damping: f64::NAN, target: HandTarget3::Hold, push: None };
        assert!(err(bad).starts_with("operator.damping must be ≥ 0"));
        assert!(
            err(spring(circle([0.0, 0.0, 1.0], 0.0))).starts_with("operator.target.period must be finite and nonzero")
        );
        assert_eq!(err(spring(circle([0.0; 3], 1.0))), "operator.target.normal must be nonzero");
        let bad =
            HandTarget3::Circle { centre: [0.0; 3], normal: [0.0, 0.0, 1.0], radius: -0.1, period: 1.0, phase: 0.0 };
        assert!(err(spring(bad)).starts_with("operator.target.radius"));
        assert!(
            err(spring(HandTarget3::Fixed { point: [0.0, f64::INFINITY, 0.0] })).starts_with("operator.target.point")
        );
        let ramp = ForceProfile3::Constant { force: [0.0; 3], start: 0.0, end: None, ramp: -1.0 };
        assert!(err(Operator3::Force { profile: ramp }).starts_with("operator.profile.ramp must be ≥ 0"));
        let end = ForceProfile3::Constant { force: [0.0; 3], start: 0.0, end: Some(f64::NAN), ramp: 0.0 };
        let bad = Operator3::SpringDamper { stiffness: 1.0, damping: 1.0, target: HandTarget3::Hold, push: Some(end) };
        assert!(err(bad).starts_with("operator.push.end"));
    }

    #[test]
    fn serde_round_trip_and_defaults() {
        let ops = [
            Operator3::HandsOff,
            spring(circle([0.3, -0.7, 0.2], -6.0)),
            Operator3::SpringDamper {
                stiffness: 80.0,
                damping: 3.0,
                target: HandTarget3::Fixed { point: [0.5, 0.0, 0.25] },
                push: Some(ForceProfile3::Constant { force: [0.0, 0.0, -2.0], start: 1.0, end: Some(4.0), ramp: 0.2 }),
            },
            spring(HandTarget3::Hold),
            Operator3::Force {
                profile: ForceProfile3::Constant { force: [1.0, 2.0, 3.0], start: 0.0, end: None, ramp: 0.0 },
            },
        ];
        for op in ops {
            let text = serde_json::to_string(&op).unwrap();
            assert_eq!(serde_json::from_str::<Operator3>(&text).unwrap(), op, "{text}");
        }
        let op: Operator3 = serde_json::from_str(
            r#"{"kind":"spring_damper","stiffness":50,"damping":2,
                "target":{"kind":"circle","centre":[0.5,0,0.2],"normal":[0,0,1],"radius":0.1,"period":6}}"#,
        )
        .unwrap();
        let Operator3::SpringDamper { target: HandTarget3::Circle { phase, .. }, push: None, .. } = op else {
            panic!("{op:?}")
        };
        assert_eq!(phase, 0.0);
        assert!(serde_json::from_str::<Operator3>(
            r#"{"kind":"force","profile":{"kind":"constant","force":[0,0,1],"rampp":1}}"#
        )
        .is_err());
        assert!(serde_json::from_str::<Operator3>(r#"{"kind":"force","profile":{"kind":"constant","force":[0,1]}}"#)
            .is_err());
    }
}
