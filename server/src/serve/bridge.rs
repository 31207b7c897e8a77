//! The network shell's side of the ROS 2 bridge ([`crate::ros2`]): the sender thread offers it
//! every teleoperation tick, admission starts the gateways of a session's ROS 2 arm and device,
//! the end of a session ends them. Without the `ros2` feature it is empty (a configuration that
//! asks for ROS 2 is refused by `ServerConfig::validate`).

use teleop_core::remote::RemoteTick;
use teleop_core::sim::Scenario;

/// Applies `law.*` settings to a session for the ROS 2 services: the tick they took effect at,
/// or why not.
pub type ControlFn = Box<dyn Fn(u64, &[String]) -> Result<u64, String> + Send>;

/// The bridge, if it is on.
#[derive(Default)]
pub struct Ros2 {
    #[cfg(feature = "ros2")]
    pub(super) bridge: Option<crate::ros2::Bridge>,
}

impl Ros2 {
    pub fn start(config: &super::ServerConfig) -> std::io::Result<Self> {
        #[cfg(feature = "ros2")]
        {
            let bridge = match &config.ros2 {
                None => None,
                Some(c) => Some(crate::ros2::Bridge::start(c.clone()).map_err(std::io::Error::other)?),
            };
            Ok(Self { bridge })
        }
        #[cfg(not(feature = "ros2"))]
        {
            let _ = config;
            Ok(Self {})
        }
    }

    /// Where the ROS 2 services' requests go.
    pub fn set_control(&self, apply: ControlFn) {
        #[cfg(feature = "ros2")]
        if let Some(b) = &self.bridge {
            b.set_control(apply);
        }
        #[cfg(not(feature = "ros2"))]
        let _ = apply;
    }

    /// The servo thread has written the gateways' commands: wake the bridge first, for their
    /// latency.
    pub fn kick(&self) {
        #[cfg(feature = "ros2")]
        if let Some(b) = &self.bridge {
            b.kick();
        }
    }

    pub fn offer(&mut self, id: u64, t: &RemoteTick, servo_ns: u64) {
        #[cfg(feature = "ros2")]
        if let Some(b) = &mut self.bridge {
            b.offer(id, t, servo_ns);
        }
        #[cfg(not(feature = "ros2"))]
        let _ = (id, t, servo_ns);
    }

    /// Starts the stand-ins for the ROS 2 arm and device session `id`'s scenario names.
    pub fn gateways(&mut self, id: u64, sc: &Scenario, local: Option<&super::LocalConfig>) {
        #[cfg(feature = "ros2")]
        {
            use crate::ros2::gateway::Kind;
            let (Some(b), Some(local)) = (&mut self.bridge, local) else { return };
            for (kind, ns) in [(Kind::Arm, &sc.slave.ros2), (Kind::Device, &sc.master.ros2)] {
                if let Some(ns) = ns {
                    b.gateway(id, kind, ns, &local.shm);
                }
            }
        }
        #[cfg(not(feature = "ros2"))]
        let _ = (id, sc, local);
    }

    /// Session `id` ended: its topics and gateways go.
    pub fn ended(&mut self, id: u64) {
        #[cfg(feature = "ros2")]
        if let Some(b) = &mut self.bridge {
            b.ended(id);
        }
        #[cfg(not(feature = "ros2"))]
        let _ = id;
    }
}
