//! The operator's device: what the client reads the master from and renders the session's force
//! on. One trait, [`Device`], for every kind — the simulated master ([`SimDevice`]), a device
//! process on this host over shared memory ([`ShmDevice`]), a CRTK device on ROS 2 — and for a
//! user's own program: implement `read` and `render`, hand it to [`crate::drive`].
//!
//! A device is read once per client tick and never blocks the loop. A tick whose read is not a
//! new, plausible sample sends no master sample: the server holds the last one and, past its
//! watchdog, goes to the safe state — a device that falls silent, sends NaN, jumps, or stops
//! taking its force is, to the session, a lost master, and it resumes when the device comes
//! back (the server re-synchronises). [`teleop_core::device::Health`] judges the samples.

pub mod gamepad;
#[cfg(feature = "ros2")]
mod ros2;
mod shm;
mod sim;

pub use gamepad::{GamepadDevice, StickSource, StickState};
#[cfg(feature = "ros2")]
pub use ros2::Ros2Device;
pub use shm::{ShmDevice, RETRY_TICKS};
pub use sim::SimDevice;

use teleop_core::buttons::Buttons;
pub use teleop_core::device::{DeviceStats, Fault};

/// Which device a client's master is, as `--device` names it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DeviceSpec {
    /// The scenario's simulated master, its operator and its button script.
    Sim,
    /// A device process on this host publishing over shared memory (`teleop-client device-sim
    /// --name NAME` simulates one).
    Shm { name: String },
    /// A CRTK device on ROS 2 under this namespace.
    Ros2 { namespace: String },
    /// A gamepad steering the scenario's simulated master (no force rendered).
    Gamepad,
}

impl std::str::FromStr for DeviceSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s == "sim" {
            return Ok(Self::Sim);
        }
        if s == "gamepad" {
            return Ok(Self::Gamepad);
        }
        if let Some(name) = s.strip_prefix("shm:") {
            teleop_core::names::check_name(name).map_err(|e| format!("shm:{name}: {e}"))?;
            return Ok(Self::Shm { name: name.into() });
        }
        if let Some(ns) = s.strip_prefix("ros2:") {
            teleop_core::names::check_ros2_namespace(ns).map_err(|e| format!("ros2:{ns}: {e}"))?;
            return Ok(Self::Ros2 { namespace: ns.into() });
        }
        Err(format!(
            "{s:?} is not a device: use sim, shm:NAME (a device process on this host), ros2:/NAMESPACE or gamepad"
        ))
    }
}

impl std::fmt::Display for DeviceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Sim => write!(f, "sim"),
            Self::Shm { name } => write!(f, "shm:{name}"),
            Self::Ros2 { namespace } => write!(f, "ros2:{namespace}"),
            Self::Gamepad => write!(f, "gamepad"),
        }
    }
}

/// One sample of the operator's handle, in the task frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HandleSample {
    /// x_m, ẋ_m and the hand's force F_H (m, m/s, N).
    pub x: [f64; 2],
    pub xd: [f64; 2],
    pub f_h: [f64; 2],
    /// F_H is a force-sensor reading (MIF may use it), not an estimate.
    pub wrench_measured: bool,
    pub buttons: Buttons,
}

/// What one read of a device gave.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Read {
    /// A new, plausible sample.
    Fresh(HandleSample),
    /// Nothing new since the last read.
    Nothing,
    /// The device sent something not to be used (counted).
    Fault(Fault),
}

/// Why a device cannot go on.
#[derive(Debug, thiserror::Error)]
pub enum DeviceError {
    #[error("the simulated master diverged")]
    Diverged,
    #[error("the device {name}: {why}")]
    Failed { name: String, why: String },
}

/// An operator's device as a session's master.
pub trait Device {
    /// A name for messages (`sim`, `shm:omega`, …).
    fn name(&self) -> String;

    /// Whether it renders force (a haptic device) or only gives a position (a gamepad, a
    /// pointer): the session is then marked as one whose operator feels nothing.
    fn renders_force(&self) -> bool {
        true
    }

    /// The handle's newest sample, at session time `t` (s). Never blocks.
    fn read(&mut self, t: f64) -> Read;

    /// Renders `force` (task frame, N) until the next call; `safe`: the session is in its safe
    /// state (the force is ramping to zero). A simulated device advances by `h` seconds here.
    fn render(&mut self, force: [f64; 2], safe: bool, h: f64) -> Result<(), DeviceError>;

    /// What it sent and what was not used.
    fn stats(&self) -> DeviceStats;

    /// For a device that renders no force: ‖T₁‖ of the last force the session sent (N), to show
    /// the operator what they do not feel.
    fn indicator(&self) -> Option<f64> {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn device_specs_parse_and_bad_ones_say_what_to_write() {
        assert_eq!("sim".parse(), Ok(DeviceSpec::Sim));
        assert_eq!("shm:omega-1".parse(), Ok(DeviceSpec::Shm { name: "omega-1".into() }));
        assert_eq!("ros2:/touch".parse(), Ok(DeviceSpec::Ros2 { namespace: "/touch".into() }));
        assert_eq!("gamepad".parse(), Ok(DeviceSpec::Gamepad));
        for bad in ["gamepad0", "shm:", "shm:a b", "ros2:touch", ""] {
            let e = bad.parse::<DeviceSpec>().unwrap_err();
            assert!(e.contains("shm:") || e.contains("ros2:"), "{bad:?}: {e}");
        }
        assert_eq!(DeviceSpec::Shm { name: "x".into() }.to_string(), "shm:x");
    }
}
