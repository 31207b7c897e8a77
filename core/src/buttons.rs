//! The operator's two buttons, as every teleoperation console has them (dVRK: the clutch and
//! operator-present pedals), and the scenario's script of them for headless runs.
//!
//! * **Dead-man** (operator present): released, the session goes to its safe state at the tick
//!   that takes the sample saying so — the law frozen, the master's force ramped to zero, the
//!   slave holding — and pressed again, it resumes through the watchdog's re-synchronisation.
//! * **Clutch**: pressed, the master moves without moving the slave (the law frozen, the slave
//!   holding, the force ramped to zero); released, the master's position there is the new
//!   origin (re-indexing): the law restarts with the master mapped onto the slave, so neither
//!   arm is pulled back to where the other was.
//!
//! See [`crate::remote`] for how the served core honours them.

use serde::{Deserialize, Serialize};

/// The buttons with one master sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Buttons {
    pub clutch: bool,
    pub deadman: bool,
}

impl Buttons {
    /// An operator present with the master coupled: what a device without buttons sends.
    pub const PRESENT: Self = Self { clutch: false, deadman: true };
}

impl Default for Buttons {
    fn default() -> Self {
        Self::PRESENT
    }
}

/// A scenario's button timeline: windows `[from, to)` of session time (s). Outside every
/// window the operator is present and the master coupled.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ButtonScript {
    /// Windows in which the dead-man switch is released.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub deadman_released: Vec<[f64; 2]>,
    /// Windows in which the clutch is pressed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub clutch: Vec<[f64; 2]>,
}

fn within(windows: &[[f64; 2]], t: f64) -> bool {
    windows.iter().any(|&[a, b]| t >= a && t < b)
}

impl ButtonScript {
    pub fn is_empty(&self) -> bool {
        self.deadman_released.is_empty() && self.clutch.is_empty()
    }

    /// The buttons at session time `t`.
    pub fn at(&self, t: f64) -> Buttons {
        Buttons { clutch: within(&self.clutch, t), deadman: !within(&self.deadman_released, t) }
    }

    /// Every window finite, non-negative and non-empty; the error names the table's key.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        for (key, windows) in [("buttons.deadman_released", &self.deadman_released), ("buttons.clutch", &self.clutch)] {
            for &[a, b] in windows {
                if !(a.is_finite() && b.is_finite() && a >= 0.0 && b > a) {
                    return Err((
                        key,
                        format!("the window [{a}, {b}] must be [from, to) seconds with 0 ≤ from < to, both finite"),
                    ));
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_script_presses_and_releases_at_its_window_edges() {
        let s = ButtonScript { deadman_released: vec![[1.0, 2.0]], clutch: vec![[3.0, 3.5], [5.0, 6.0]] };
        assert_eq!(s.at(0.999), Buttons::PRESENT);
        assert_eq!(s.at(1.0), Buttons { clutch: false, deadman: false });
        assert_eq!(s.at(2.0), Buttons::PRESENT, "windows are half-open");
        assert!(s.at(3.2).clutch && s.at(5.5).clutch && !s.at(4.0).clutch);
        assert!(ButtonScript::default().is_empty() && ButtonScript::default().at(7.0) == Buttons::PRESENT);
    }

    #[test]
    fn bad_windows_are_refused_with_the_key() {
        for bad in [[2.0, 1.0], [1.0, 1.0], [-1.0, 1.0], [0.0, f64::NAN], [0.0, f64::INFINITY]] {
            let (key, why) = ButtonScript { clutch: vec![bad], ..Default::default() }.validate().unwrap_err();
            assert_eq!(key, "buttons.clutch", "{why}");
        }
        let (key, why) =
            ButtonScript { deadman_released: vec![[3.0, 2.0]], ..Default::default() }.validate().unwrap_err();
        assert_eq!(key, "buttons.deadman_released");
        assert!(why.contains("[3, 2]"), "{why}");
    }
}
