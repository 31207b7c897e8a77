//! The ROS 2 messages the bridge publishes, as serde structs in their `.msg` field order (CDR
//! serialises fields in declaration order), each with its `.msg` definition so that an MCAP
//! `ros2msg` schema can be written from the same place. ros2-client ships none of them.

use serde::{Deserialize, Serialize};

/// A ROS 2 message type: its package, name and `.msg` definition (dependencies follow the
/// ros2msg convention: `===` separators and `MSG: pkg/Name` headers).
pub trait RosMessage {
    const PACKAGE: &'static str;
    const NAME: &'static str;
    const DEFINITION: &'static str;
}

macro_rules! ros_message {
    ($ty:ident, $pkg:literal, $name:literal, $def:expr) => {
        impl RosMessage for $ty {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const DEFINITION: &'static str = $def;
        }
    };
}

// The definitions every message depends on, as literals (for `concat!`), each written once.
macro_rules! time_def {
    () => {
        "int32 sec\nuint32 nanosec\n"
    };
}
macro_rules! header_def {
    () => {
        "builtin_interfaces/Time stamp\nstring frame_id\n"
    };
}
macro_rules! vector3_def {
    () => {
        "float64 x\nfloat64 y\nfloat64 z\n"
    };
}
const TIME: &str = time_def!();
const HEADER: &str = header_def!();
const VECTOR3: &str = vector3_def!();

/// builtin_interfaces/Time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// A time of `t` seconds (≥ 0, below 2³¹ s).
    pub fn from_secs(t: f64) -> Self {
        let ns = (t.max(0.0) * 1e9).round() as u64;
        Self { sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32, nanosec: (ns % 1_000_000_000) as u32 }
    }
}

/// std_msgs/Header.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// geometry_msgs/Vector3 (also Point's layout).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl Vector3 {
    /// A planar vector in the x–y plane.
    pub fn planar(v: [f64; 2]) -> Self {
        Self { x: v[0], y: v[1], z: 0.0 }
    }
}

/// geometry_msgs/Quaternion.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Quaternion {
    pub const IDENTITY: Self = Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 };
}

/// geometry_msgs/Pose (position is a geometry_msgs/Point, laid out as a Vector3).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// geometry_msgs/PoseStamped: CRTK `measured_cp`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}

/// geometry_msgs/Twist.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// geometry_msgs/TwistStamped: CRTK `measured_cv`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}

/// geometry_msgs/Wrench.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    pub force: Vector3,
    pub torque: Vector3,
}

/// geometry_msgs/WrenchStamped: CRTK `measured_cf` and `servo_cf`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    pub header: Header,
    pub wrench: Wrench,
}

/// sensor_msgs/JointState: CRTK `measured_js`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    pub header: Header,
    pub name: Vec<String>,
    pub position: Vec<f64>,
    pub velocity: Vec<f64>,
    pub effort: Vec<f64>,
}

/// teleop_msgs/Coordination: the coordination signals of a session's law (thesis Chapter 4):
/// the master's tracking error e₁₁, the coordination error e₁₂, the force estimate F̂, the
/// passivity integral (4.39)/(4.74), and the session's state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Coordination {
    pub header: Header,
    pub e11: Vector3,
    pub e12: Vector3,
    pub f_hat: [f64; 4],
    pub passivity: f64,
    pub assist: bool,
    pub watchdog: bool,
    pub safe_state: bool,
    /// When the servo tick that computed this started: this host's CLOCK_MONOTONIC (ns), for
    /// latency measurements on the host.
    pub servo_stamp_ns: u64,
}

ros_message!(Time, "builtin_interfaces", "Time", TIME);
ros_message!(Header, "std_msgs", "Header", HEADER);
ros_message!(Vector3, "geometry_msgs", "Vector3", VECTOR3);
ros_message!(Quaternion, "geometry_msgs", "Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n");
ros_message!(Pose, "geometry_msgs", "Pose", "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n");
ros_message!(PoseStamped, "geometry_msgs", "PoseStamped", POSE_STAMPED);
ros_message!(TwistStamped, "geometry_msgs", "TwistStamped", TWIST_STAMPED);
ros_message!(WrenchStamped, "geometry_msgs", "WrenchStamped", WRENCH_STAMPED);
ros_message!(JointState, "sensor_msgs", "JointState", JOINT_STATE);
ros_message!(Coordination, "teleop_msgs", "Coordination", COORDINATION);

/// The definitions with their dependencies, as an MCAP `ros2msg` schema would carry them.
macro_rules! with_deps {
    ($top:expr $(, $dep:literal => $def:expr)*) => {
        concat!($top $(, "================================================================================\nMSG: ", $dep, "\n", $def)*)
    };
}

const POSE_STAMPED: &str = with_deps!(
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "std_msgs/Header" => header_def!(),
    "builtin_interfaces/Time" => time_def!(),
    "geometry_msgs/Pose" => "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/Point" => vector3_def!(),
    "geometry_msgs/Quaternion" => "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n"
);
const TWIST_STAMPED: &str = with_deps!(
    "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    "std_msgs/Header" => header_def!(),
    "builtin_interfaces/Time" => time_def!(),
    "geometry_msgs/Twist" => "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/Vector3" => vector3_def!()
);
const WRENCH_STAMPED: &str = with_deps!(
    "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
    "std_msgs/Header" => header_def!(),
    "builtin_interfaces/Time" => time_def!(),
    "geometry_msgs/Wrench" => "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n",
    "geometry_msgs/Vector3" => vector3_def!()
);
const JOINT_STATE: &str = with_deps!(
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
    "std_msgs/Header" => header_def!(),
    "builtin_interfaces/Time" => time_def!()
);
// The `.msg` of the ROS 2 package `ros2/teleop_msgs` (what ROS 2 tools are built with).
const COORDINATION: &str = with_deps!(
    include_str!("../../ros2/teleop_msgs/msg/Coordination.msg"),
    "std_msgs/Header" => header_def!(),
    "builtin_interfaces/Time" => time_def!(),
    "geometry_msgs/Vector3" => vector3_def!()
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn times_round_to_the_nanosecond_and_definitions_name_their_dependencies() {
        assert_eq!(Time::from_secs(1.25), Time { sec: 1, nanosec: 250_000_000 });
        assert_eq!(Time::from_secs(-3.0), Time::default());
        for def in [POSE_STAMPED, TWIST_STAMPED, WRENCH_STAMPED, JOINT_STATE, COORDINATION] {
            assert!(
                def.is_ascii() && def.contains("MSG: std_msgs/Header") && def.contains("MSG: builtin_interfaces/Time")
            );
        }
    }
}
