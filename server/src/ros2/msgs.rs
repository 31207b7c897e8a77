//! The messages of the ROS 2 bridge: the CRTK view's topic messages ([`crate::crtk::msgs`],
//! shared with the recordings), and the session services' requests and replies, as serde
//! structs in their `.srv` field order.

pub use crate::crtk::msgs::*;
use serde::{Deserialize, Serialize};

/// A ROS 2 service type: its package, name and `.srv` definition.
pub trait RosService {
    type Request: ros2_client::Message + Clone + 'static;
    type Response: ros2_client::Message + 'static;
    const PACKAGE: &'static str;
    const NAME: &'static str;
    const DEFINITION: &'static str;
}

/// std_srvs/SetBool's request.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetBoolRequest {
    pub data: bool,
}

/// std_srvs/SetBool's response.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SetBoolResponse {
    pub success: bool,
    pub message: String,
}

/// std_srvs/SetBool: a session's `set_assist`.
pub struct SetBool;

impl RosService for SetBool {
    type Request = SetBoolRequest;
    type Response = SetBoolResponse;
    const PACKAGE: &'static str = "std_srvs";
    const NAME: &'static str = "SetBool";
    const DEFINITION: &'static str = "bool data\n---\nbool success\nstring message\n";
}

/// teleop_msgs/Reconfigure's request: `law.*` settings as `serve`'s control channel takes them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReconfigureRequest {
    pub set: Vec<String>,
}

/// teleop_msgs/Reconfigure's response.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReconfigureResponse {
    pub success: bool,
    /// The session tick the settings took effect at (0 when refused).
    pub tick: u64,
    pub message: String,
}

/// teleop_msgs/Reconfigure: a session's `reconfigure`.
pub struct Reconfigure;

impl RosService for Reconfigure {
    type Request = ReconfigureRequest;
    type Response = ReconfigureResponse;
    const PACKAGE: &'static str = "teleop_msgs";
    const NAME: &'static str = "Reconfigure";
    /// The `.srv` of the ROS 2 package `ros2/teleop_msgs` (what ROS 2 tools are built with).
    const DEFINITION: &'static str = include_str!("../../../ros2/teleop_msgs/srv/Reconfigure.srv");
}

impl ros2_client::Message for SetBoolRequest {}
impl ros2_client::Message for SetBoolResponse {}
impl ros2_client::Message for ReconfigureRequest {}
impl ros2_client::Message for ReconfigureResponse {}
