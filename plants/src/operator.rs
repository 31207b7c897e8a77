//! The simulated operator: the force F_H a hand applies to the master handle, in task space.
//!
//! A human hand is modelled, as usual in haptics, as a spring–damper between the handle and
//! where the hand "wants" to be; or as no hand at all; or as a scripted force (what a force
//! sensor would read from a hand that ignores the handle's motion).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// Where the hand wants the handle to be.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum HandTarget {
    /// A fixed point (m).
    Fixed { point: [f64; 2] },
    /// The handle's position at t = 0 (a hand that just holds on).
    Hold,
    /// A point moving on a circle: centre (m), radius (m), period (s, negative for clockwise),
    /// starting angle (rad).
    Circle {
        centre: [f64; 2],
        radius: f64,
        period: f64,
        #[serde(default)]
        phase: f64,
    },
}

/// A scripted force profile (N), zero before `start` (s).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum ForceProfile {
    /// A constant force from `start` to `end` (forever if absent), ramped in over `ramp` seconds
    /// (a step if zero) so that Assumption 1 (bounded Ḟ) holds when asked to.
    Constant {
        force: [f64; 2],
        #[serde(default)]
        start: f64,
        #[serde(default)]
        end: Option<f64>,
        #[serde(default)]
        ramp: f64,
    },
    /// offset + amplitude ⊙ sin(2π f t + phase), per axis.
    Sine {
        amplitude: [f64; 2],
        frequency: f64,
        #[serde(default)]
        phase: [f64; 2],
        #[serde(default)]
        offset: [f64; 2],
        #[serde(default)]
        start: f64,
    },
}

/// The share of a constant profile's force acting at `t`: 0 outside [`start`, `end`), ramped
/// from 0 to 1 over `ramp` seconds after `start` (a step if `ramp` is 0).
pub fn constant_weight(t: f64, start: f64, end: Option<f64>, ramp: f64) -> f64 {
    if t < start || end.is_some_and(|e| t >= e) {
        return 0.0;
    }
    if ramp > 0.0 {
        ((t - start) / ramp).min(1.0)
    } else {
        1.0
    }
}

impl ForceProfile {
    pub fn at(&self, t: f64) -> Vector2<f64> {
        match *self {
            ForceProfile::Constant { force, start, end, ramp } => {
                Vector2::from(force) * constant_weight(t, start, end, ramp)
            }
            ForceProfile::Sine { amplitude, frequency, phase, offset, start } => {
                if t < start {
                    return Vector2::zeros();
                }
                let w = 2.0 * std::f64::consts::PI * frequency * t;
                Vector2::new(
                    offset[0] + amplitude[0] * (w + phase[0]).sin(),
                    offset[1] + amplitude[1] * (w + phase[1]).sin(),
                )
            }
        }
    }
}

/// The operator model as configured.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Operator {
    /// Nobody holds the handle: F_H = 0.
    #[default]
    HandsOff,
    /// F_H = K_h (x_h(t) − x_m) − B_h ẋ_m (+ an optional scripted push).
    SpringDamper {
        /// N/m
        stiffness: f64,
        /// N·s/m
        damping: f64,
        target: HandTarget,
        #[serde(default)]
        push: Option<ForceProfile>,
    },
    /// F_H is the scripted profile, whatever the handle does.
    Force { profile: ForceProfile },
}

/// An operator bound to a session: `Hold` resolved to the handle's start position.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hand {
    model: Operator,
    start: Vector2<f64>,
}

impl Hand {
    pub fn new(model: Operator, handle_start: Vector2<f64>) -> Self {
        Self { model, start: handle_start }
    }

    /// The operator model it was made from.
    pub fn model(&self) -> Operator {
        self.model
    }

    /// The handle's position at the start (what `Hold` holds).
    pub fn start(&self) -> Vector2<f64> {
        self.start
    }

    /// Where the hand wants the handle at time t (None when no hand holds it).
    pub fn target(&self, t: f64) -> Option<Vector2<f64>> {
        match self.model {
            Operator::SpringDamper { target, .. } => Some(match target {
                HandTarget::Fixed { point } => Vector2::from(point),
                HandTarget::Hold => self.start,
                HandTarget::Circle { centre, radius, period, phase } => {
                    let a = phase + 2.0 * std::f64::consts::PI * t / period;
                    Vector2::new(centre[0] + radius * a.cos(), centre[1] + radius * a.sin())
                }
            }),
            _ => None,
        }
    }

    /// F_H on the handle at position `x` moving at `xd`.
    pub fn force(&self, t: f64, x: &Vector2<f64>, xd: &Vector2<f64>) -> Vector2<f64> {
        match self.model {
            Operator::HandsOff => Vector2::zeros(),
            Operator::SpringDamper { stiffness, damping, push, .. } => {
                let xh = self.target(t).unwrap_or(*x);
                (xh - x) * stiffness - xd * damping + push.map_or(Vector2::zeros(), |p| p.at(t))
            }
            Operator::Force { profile } => profile.at(t),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spring_damper_pulls_toward_the_held_start() {
        let op = Operator::SpringDamper { stiffness: 100.0, damping: 5.0, target: HandTarget::Hold, push: None };
        let hand = Hand::new(op, Vector2::new(0.5, -0.1));
        let f = hand.force(1.0, &Vector2::new(0.51, -0.1), &Vector2::new(0.2, 0.0));
        assert!((f - Vector2::new(-1.0 - 1.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn constant_profile_ramps_and_ends() {
        let p = ForceProfile::Constant { force: [2.0, -1.0], start: 1.0, end: Some(3.0), ramp: 0.5 };
        assert_eq!(p.at(0.5), Vector2::zeros());
        assert!((p.at(1.25) - Vector2::new(1.0, -0.5)).norm() < 1e-12);
        assert!((p.at(2.0) - Vector2::new(2.0, -1.0)).norm() < 1e-12);
        assert_eq!(p.at(3.0), Vector2::zeros());
    }

    #[test]
    fn scenario_syntax_parses() {
        let op: Operator = serde_json::from_str(
            r#"{"kind":"spring_damper","stiffness":50,"damping":2,"target":{"kind":"circle","centre":[0.5,-0.2],"radius":0.2,"period":6.0}}"#,
        )
        .unwrap();
        assert!(matches!(op, Operator::SpringDamper { .. }));
    }
}
