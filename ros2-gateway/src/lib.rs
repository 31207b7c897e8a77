//! CRTK devices and arms on ROS 2 as ends of teleop's local path: what both the server's ROS 2
//! bridge and the client need to stand in for a device or driver process that speaks only ROS 2.
//!
//! * [`msgs`]: the ROS 2 messages teleop speaks (geometry_msgs, sensor_msgs, teleop_msgs), as
//!   serde structs in their `.msg` field order with their definitions (ros2-client ships none).
//! * [`gateway`]: the pure conversions between CRTK messages and the local path's payloads, and
//!   the checks every message passes before it is written.
//! * `io` (feature `io`): the gateways' ros2-client IO — DDS subscriptions in, local-path
//!   blackboards written; commands read, DDS publications out — either driven by a thread the
//!   caller owns (the server's bridge) or on a thread of its own (`io::GatewayThread`, the
//!   client's ROS 2 device).
//!
//! **Features.** `io` (default) is the gateway itself (ros2-client, iceoryx2). Without it the
//! crate is only the messages and the conversions, plain data: what a server built without ROS 2
//! still records its sessions' CRTK view with.

pub mod gateway;
#[cfg(feature = "io")]
pub mod io;
pub mod msgs;
