//! A gamepad for people without a haptic device: its left stick steers where a simulated hand
//! holds the scenario's simulated master (position control: the stick's deflection is an
//! offset from the master's start, up to `reach`), so a trainee joins a session from a laptop.
//! The force the session sends acts on that simulated master — the handle lags the stick where
//! the assist or the slave's environment pushes back, which `run` shows beside a bar of ‖T₁‖ —
//! and the person feels nothing, so the session is marked as one without rendered force.
//!
//! Buttons are held, as a dead-man must be: the right bumper (or trigger) is the dead-man (let
//! go: the safe state), the left one the clutch. A gamepad that is unplugged is a lost master.
//!
//! [`StickSource`] is the IO: [`GilrsSource`] reads a real gamepad (feature `gamepad`, which needs
//! libudev), and a test or a user's program can script one.

use super::{Device, DeviceError, DeviceStats, HandleSample, Read};
use nalgebra::Vector2;
use teleop_core::buttons::Buttons;
use teleop_core::sim::Scenario;
use teleop_plants::SimMaster;

/// One poll of a gamepad: the left stick (x right, y up; each in [−1, 1]) and the held buttons.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StickState {
    pub axes: [f64; 2],
    pub deadman: bool,
    pub clutch: bool,
}

/// Where stick states come from.
pub trait StickSource {
    fn name(&self) -> String;
    /// The gamepad's state now, or None while none is connected.
    fn poll(&mut self) -> Option<StickState>;
}

/// Deflections below this are the stick at rest (sticks do not centre exactly).
pub const DEAD_ZONE: f64 = 0.08;

/// How far full deflection moves the hand from the master's start (m).
pub const DEFAULT_REACH: f64 = 0.25;

/// The stick's deflection with the dead zone taken out and rescaled, clamped to the unit disc.
pub fn deflection(axes: [f64; 2]) -> Vector2<f64> {
    let d = Vector2::new(axes[0], axes[1]);
    let n = d.norm();
    if !n.is_finite() || n <= DEAD_ZONE {
        return Vector2::zeros();
    }
    d * ((n.min(1.0) - DEAD_ZONE) / (1.0 - DEAD_ZONE) / n)
}

pub struct GamepadDevice<S: StickSource> {
    source: S,
    master: SimMaster,
    centre: Vector2<f64>,
    reach: f64,
    stats: DeviceStats,
    /// ‖T₁‖ of the last force the session sent, for the indicator.
    pub last_force: f64,
}

impl<S: StickSource> GamepadDevice<S> {
    /// `source` steering the scenario's master from its start pose.
    pub fn new(source: S, sc: &Scenario, reach: f64) -> Self {
        let master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
        let centre = Vector2::from(master.sample().0);
        Self { source, master, centre, reach, stats: DeviceStats::default(), last_force: 0.0 }
    }

    /// The simulated master it steers.
    pub fn master(&self) -> &SimMaster {
        &self.master
    }
}

impl<S: StickSource> Device for GamepadDevice<S> {
    fn name(&self) -> String {
        format!("gamepad ({})", self.source.name())
    }

    fn renders_force(&self) -> bool {
        false
    }

    fn read(&mut self, _t: f64) -> Read {
        let Some(s) = self.source.poll() else {
            self.stats.held += 1;
            self.stats.withheld += 1;
            return Read::Nothing;
        };
        self.stats.fresh += 1;
        self.master.steer(self.centre + deflection(s.axes) * self.reach);
        let (x, xd, f_h) = self.master.sample();
        // The simulated hand's force: what a sensor between it and the handle would read.
        Read::Fresh(HandleSample {
            x,
            xd,
            f_h,
            wrench_measured: true,
            buttons: Buttons { clutch: s.clutch, deadman: s.deadman },
        })
    }

    fn render(&mut self, force: [f64; 2], _safe: bool, h: f64) -> Result<(), DeviceError> {
        self.last_force = Vector2::from(force).norm();
        super::sim::step(&mut self.master, force, h)
    }

    fn stats(&self) -> DeviceStats {
        self.stats
    }

    fn indicator(&self) -> Option<f64> {
        Some(self.last_force)
    }
}

/// A real gamepad, through gilrs (SDL's controller database: Xbox, PlayStation, Switch Pro
/// and most others): the first one connected.
#[cfg(feature = "gamepad")]
pub struct GilrsSource {
    gilrs: gilrs::Gilrs,
    active: Option<gilrs::GamepadId>,
}

#[cfg(feature = "gamepad")]
impl GilrsSource {
    pub fn open() -> Result<Self, DeviceError> {
        let gilrs = gilrs::Gilrs::new()
            .map_err(|e| DeviceError::Failed { name: "gamepad".into(), why: format!("cannot read gamepads: {e}") })?;
        let active = gilrs.gamepads().next().map(|(id, _)| id);
        Ok(Self { gilrs, active })
    }
}

#[cfg(feature = "gamepad")]
impl StickSource for GilrsSource {
    fn name(&self) -> String {
        self.active.map_or("none connected".into(), |id| self.gilrs.gamepad(id).name().to_string())
    }

    fn poll(&mut self) -> Option<StickState> {
        use gilrs::{Axis, Button, EventType};
        while let Some(e) = self.gilrs.next_event() {
            match e.event {
                EventType::Connected if self.active.is_none() => self.active = Some(e.id),
                EventType::Disconnected if self.active == Some(e.id) => self.active = None,
                _ => {}
            }
        }
        let pad = self.gilrs.connected_gamepad(self.active?)?;
        let held = |a: Button, b: Button| pad.is_pressed(a) || pad.is_pressed(b);
        Some(StickState {
            axes: [f64::from(pad.value(Axis::LeftStickX)), f64::from(pad.value(Axis::LeftStickY))],
            deadman: held(Button::RightTrigger, Button::RightTrigger2),
            clutch: held(Button::LeftTrigger, Button::LeftTrigger2),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_dead_zone_is_taken_out_and_full_deflection_is_one() {
        assert_eq!(deflection([0.05, -0.05]), Vector2::zeros());
        assert!((deflection([1.0, 0.0]) - Vector2::new(1.0, 0.0)).norm() < 1e-12);
        assert!((deflection([3.0, 4.0]).norm() - 1.0).abs() < 1e-12, "clamped to the unit disc");
        let half = deflection([0.54, 0.0]).x;
        assert!((half - 0.5).abs() < 1e-12, "{half}");
        assert_eq!(deflection([f64::NAN, 0.0]), Vector2::zeros());
    }
}
