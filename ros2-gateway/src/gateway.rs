//! Arms and haptic devices that speak only ROS 2: a gateway stands in for their driver process
//! on the local path. For each one a session uses, it creates the driver's or device's
//! shared-memory blackboards (`DriverEnd`, `DeviceEnd` of `teleop-shm`) under an iceoryx2
//! configuration — the server's own, or a client's private one for a device on the client's
//! host — writes every ROS 2 measurement into them, and publishes every command written back
//! (by the server's servo loop, or by the client for its master). The servo loop therefore sees
//! a ROS 2 arm exactly as it sees a local driver — the same allocation-free port, the same
//! validation, and the same rules for late and missing samples (held and counted, the
//! watchdog's safe state after 30 ms, re-synchronisation when they return) — and the server's
//! supervisor attaches it like any driver; a client reads a ROS 2 device as it reads a device
//! process on its host. (It never detaches a gateway as stale, as it does a local driver that published
//! nothing for a second: a gateway's end lives for its whole session, so it cannot be a dead
//! predecessor's, and a silent ROS 2 arm is the watchdog's business.)
//!
//! CRTK topics, under the namespace the scenario gives (`slave.ros2`, `master.ros2`) or the
//! client's `--device ros2:/NAMESPACE`:
//!
//! | who | subscribed | published |
//! |---|---|---|
//! | arm | `measured_js` (sensor_msgs/JointState: position, velocity), `measured_cf` (geometry_msgs/WrenchStamped, optional: a wrist sensor's F_E) | `servo_jf` (sensor_msgs/JointState: effort = the joint torques) |
//! | device | `measured_cp` (geometry_msgs/PoseStamped: x_m), `measured_cv` (TwistStamped: ẋ_m, optional), `measured_cf` (WrenchStamped: F_H, optional) | `servo_cf` (WrenchStamped: the force to render) |
//!
//! A device's sample is its `measured_cp`; it carries the newest `measured_cv` and
//! `measured_cf` received before it, if they are at most [`SIDE_MAX_AGE_NS`] old (else zero
//! velocity and no force); so does an arm's `measured_js` its `measured_cf`. Planar sessions
//! use x and y.
//! Each message is checked before it is written (lengths, finite values within the local
//! path's bounds); a refused one is counted and never reaches the servo loop, which checks
//! again what it reads. Measurements are stamped with this host's CLOCK_MONOTONIC on arrival:
//! the servo loop carries them forward from then to its tick.
//!
//! Commands are published as they are written (the server's sender thread wakes the bridge
//! after every servo tick; the client wakes its gateway's thread after every render), stamped
//! with the wall clock as ROS tools expect. In the safe state `servo_jf` carries the server's
//! holding torque (a computed-torque PD about the held pose) and `servo_cf` the force ramping to
//! zero; `<session>/coordination` says `safe_state`.

use crate::msgs::{Header, JointState, PoseStamped, Time, TwistStamped, Vector3, Wrench, WrenchStamped};
use teleop_core::names::Role;
use teleop_protocol::shm::{ArmStateMsg, DeviceForceMsg, DeviceStateMsg, JointCommandMsg, SHM_MAX_JOINTS};
use teleop_protocol::stream::{MAX_FORCE, MAX_POSITION, MAX_VELOCITY};

/// What a gateway stands in for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kind {
    Arm,
    Device,
}

impl Kind {
    pub fn role(self) -> Role {
        match self {
            Kind::Arm => Role::Driver,
            Kind::Device => Role::Device,
        }
    }
}

pub use teleop_core::names::{check_ros2_namespace as check_namespace, gateway_name as local_name, is_gateway};

/// Why a ROS 2 message was not written to the local path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Refusal {
    /// No joints, more than the local path carries, or velocities of another length.
    Joints,
    /// A value that is not finite or out of the local path's bounds.
    Value,
}

fn within(v: &[f64], bound: f64) -> bool {
    v.iter().all(|x| x.is_finite() && x.abs() <= bound)
}

/// An arm's `measured_js` (with the newest `measured_cf` force, if any) as a local-path
/// measurement. Velocities are required: the law needs q̇ and a difference quotient of
/// positions over DDS arrival times would be noise.
pub fn arm_state(js: &JointState, f_e: Option<[f64; 2]>, seq: u64, stamp_ns: u64) -> Result<ArmStateMsg, Refusal> {
    let n = js.position.len();
    if n == 0 || n > SHM_MAX_JOINTS || js.velocity.len() != n {
        return Err(Refusal::Joints);
    }
    let force_ok = f_e.is_none_or(|f| within(&f, MAX_FORCE));
    if !(within(&js.position, teleop_protocol::stream::MAX_JOINT) && within(&js.velocity, MAX_VELOCITY) && force_ok) {
        return Err(Refusal::Value);
    }
    let mut m = ArmStateMsg::at(seq, stamp_ns, &js.position);
    m.qd[..n].copy_from_slice(&js.velocity);
    if let Some(f) = f_e {
        m.has_f_e = 1;
        m.f_e[..2].copy_from_slice(&f);
    }
    Ok(m)
}

/// A wrench's planar force, if it is usable.
pub fn planar_force(w: &WrenchStamped) -> Result<[f64; 2], Refusal> {
    let f = [w.wrench.force.x, w.wrench.force.y];
    if within(&f, MAX_FORCE) {
        Ok(f)
    } else {
        Err(Refusal::Value)
    }
}

/// A twist's planar linear velocity, if it is usable.
pub fn planar_velocity(t: &TwistStamped) -> Result<[f64; 2], Refusal> {
    let v = [t.twist.linear.x, t.twist.linear.y];
    if within(&v, MAX_VELOCITY) {
        Ok(v)
    } else {
        Err(Refusal::Value)
    }
}

/// A device's `measured_cp` with the newest velocity and hand force as a local-path sample
/// (`f_h` None: the device has no force sensor).
pub fn device_state(
    cp: &PoseStamped,
    xd: [f64; 2],
    f_h: Option<[f64; 2]>,
    seq: u64,
    stamp_ns: u64,
) -> Result<DeviceStateMsg, Refusal> {
    let x = [cp.pose.position.x, cp.pose.position.y];
    let force_ok = f_h.is_none_or(|f| within(&f, MAX_FORCE));
    if !(within(&x, MAX_POSITION) && within(&xd, MAX_VELOCITY) && force_ok) {
        return Err(Refusal::Value);
    }
    let mut m = DeviceStateMsg::planar(seq, stamp_ns, x, xd, f_h.unwrap_or_default());
    m.has_f_h = u32::from(f_h.is_some());
    Ok(m)
}

/// A header stamped with the wall clock, as ROS tools expect of commands.
pub fn header_now() -> Header {
    let t = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
    Header {
        stamp: Time { sec: t.as_secs().min(i32::MAX as u64) as i32, nanosec: t.subsec_nanos() },
        frame_id: String::new(),
    }
}

/// A torque command as CRTK `servo_jf`, naming the joints as the arm names them.
pub fn servo_jf(cmd: &JointCommandMsg, names: &[String], header: Header) -> JointState {
    let n = (cmd.joints as usize).min(SHM_MAX_JOINTS);
    JointState {
        header,
        name: if names.len() == n { names.to_vec() } else { (1..=n).map(|i| format!("joint{i}")).collect() },
        position: Vec::new(),
        velocity: Vec::new(),
        effort: cmd.tau[..n].to_vec(),
    }
}

/// A force command as CRTK `servo_cf`.
pub fn servo_cf(cmd: &DeviceForceMsg, header: Header) -> WrenchStamped {
    let f = |i: usize| if i < cmd.dim as usize { cmd.force[i] } else { 0.0 };
    WrenchStamped {
        header,
        wrench: Wrench { force: Vector3 { x: f(0), y: f(1), z: f(2) }, torque: Vector3::default() },
    }
}

/// What one gateway did (readable from any thread).
#[derive(Debug, Default)]
pub struct GatewayStats {
    /// Measurements written to the local path.
    pub measured: std::sync::atomic::AtomicU64,
    /// ROS 2 messages refused (see [`Refusal`]) or that failed to deserialise.
    pub refused: std::sync::atomic::AtomicU64,
    /// Commands published.
    pub commanded: std::sync::atomic::AtomicU64,
    /// Commands DDS refused to publish.
    pub failed: std::sync::atomic::AtomicU64,
}

#[cfg(feature = "io")]
pub use crate::io::LocalEnd;

/// The newest inputs of a gateway between messages.
#[derive(Default)]
pub struct Latest {
    pub seq: u64,
    /// Arm: the wrist sensor's newest force. Device: the hand's. With when it arrived
    /// (CLOCK_MONOTONIC, ns).
    pub force: Option<([f64; 2], u64)>,
    /// Device: the newest velocity, with when it arrived.
    pub velocity: Option<([f64; 2], u64)>,
    /// Arm: the joint names of its newest measurement (at most [`SHM_MAX_JOINTS`], each
    /// at most 64 bytes, or none).
    pub names: Vec<String>,
}

/// The oldest force or velocity a sample still carries (ns): a sensor that fell silent must
/// not have its last reading felt for ever. Past it, a sample has no force (`has_f_e`/`has_f_h`
/// 0) and zero velocity.
pub const SIDE_MAX_AGE_NS: u64 = 100_000_000;

impl Latest {
    /// The force, if it is recent at `now_ns`.
    pub fn force_at(&self, now_ns: u64) -> Option<[f64; 2]> {
        self.force.filter(|(_, at)| now_ns.saturating_sub(*at) <= SIDE_MAX_AGE_NS).map(|(f, _)| f)
    }

    /// The velocity if it is recent at `now_ns`, else zero.
    pub fn velocity_at(&self, now_ns: u64) -> [f64; 2] {
        self.velocity.filter(|(_, at)| now_ns.saturating_sub(*at) <= SIDE_MAX_AGE_NS).map_or([0.0; 2], |(v, _)| v)
    }

    /// Keeps the arm's joint names for its commands, if they are sensible.
    pub fn name_joints(&mut self, names: &[String]) {
        if names.len() <= SHM_MAX_JOINTS && names.iter().all(|n| n.len() <= 64) && self.names != names {
            self.names = names.to_vec();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msgs::{Pose, Quaternion};

    fn js(position: Vec<f64>, velocity: Vec<f64>) -> JointState {
        JointState { position, velocity, ..Default::default() }
    }

    #[test]
    fn namespaces_map_to_distinct_local_names_and_bad_ones_are_refused() {
        assert_eq!(local_name("/lab/wam"), "ros2-lab-wam");
        assert_eq!(local_name("/wam/"), "ros2-wam");
        assert_ne!(local_name("/a_b"), local_name("/a/b"));
        assert!(check_namespace("/lab/wam").is_ok());
        assert!(check_namespace("wam").unwrap_err().contains("absolute"));
        assert!(check_namespace("/").is_err());
        assert!(check_namespace("/no spaces").unwrap_err().contains("not a ROS 2 namespace"));
        assert!(check_namespace(&format!("/{}", "a".repeat(70))).unwrap_err().contains("too long"));
    }

    proptest::proptest! {
        /// The core checks namespaces without ros2-client; what it accepts, ros2-client names
        /// topics under, and what ros2-client refuses, the core refuses too.
        #[cfg(feature = "io")]
        #[test]
        fn the_cores_namespace_rules_are_ros2_clients(ns in "/?[a-zA-Z0-9_/ -]{0,12}") {
            let ours = check_namespace(&ns).is_ok();
            let theirs = ns.starts_with('/') && ns.len() > 1 && ros2_client::Name::new(&ns, "measured_js").is_ok();
            proptest::prop_assert_eq!(ours, theirs, "{:?}", ns);
        }
    }

    #[test]
    fn a_joint_state_becomes_a_measurement_only_when_whole_and_finite() {
        let m = arm_state(&js(vec![0.1, 0.2], vec![0.3, 0.4]), Some([1.0, -2.0]), 7, 99).unwrap();
        assert_eq!((m.seq, m.stamp_ns, m.joints, m.has_f_e), (7, 99, 2, 1));
        assert_eq!(
            (m.q[..2].to_vec(), m.qd[..2].to_vec(), m.f_e[..2].to_vec()),
            (vec![0.1, 0.2], vec![0.3, 0.4], vec![1.0, -2.0])
        );
        assert!(m.validate().is_ok());
        assert_eq!(arm_state(&js(vec![0.1, 0.2], vec![]), None, 1, 0), Err(Refusal::Joints));
        assert_eq!(arm_state(&js(vec![], vec![]), None, 1, 0), Err(Refusal::Joints));
        assert_eq!(arm_state(&js(vec![0.0; 8], vec![0.0; 8]), None, 1, 0), Err(Refusal::Joints));
        assert_eq!(arm_state(&js(vec![f64::NAN, 0.0], vec![0.0; 2]), None, 1, 0), Err(Refusal::Value));
        assert_eq!(arm_state(&js(vec![0.0; 2], vec![1e9, 0.0]), None, 1, 0), Err(Refusal::Value));
        let w = |x: f64| WrenchStamped {
            wrench: Wrench { force: Vector3 { x, y: 0.0, z: 0.0 }, ..Default::default() },
            header: Header::default(),
        };
        assert_eq!(planar_force(&w(3.0)), Ok([3.0, 0.0]));
        assert_eq!(planar_force(&w(f64::INFINITY)), Err(Refusal::Value));
    }

    #[test]
    fn a_pose_becomes_a_device_sample_with_the_newest_velocity_and_force() {
        let cp = |x: f64| PoseStamped {
            header: Header::default(),
            pose: Pose { position: Vector3 { x, y: -0.2, z: 5.0 }, orientation: Quaternion::IDENTITY },
        };
        let m = device_state(&cp(0.5), [0.1, 0.0], Some([2.0, 1.0]), 3, 4).unwrap();
        assert_eq!((m.dim, m.has_f_h, m.x[..2].to_vec(), m.xd[0], m.f_h[1]), (2, 1, vec![0.5, -0.2], 0.1, 1.0));
        assert!(m.validate().is_ok());
        assert_eq!(device_state(&cp(0.5), [0.0; 2], None, 3, 4).unwrap().has_f_h, 0);
        assert_eq!(device_state(&cp(f64::NAN), [0.0; 2], None, 3, 4), Err(Refusal::Value));
        assert_eq!(device_state(&cp(1e3), [0.0; 2], None, 3, 4), Err(Refusal::Value));
    }

    /// Any float a DDS peer can send, the awkward ones often.
    fn any_f64() -> impl proptest::strategy::Strategy<Value = f64> {
        use proptest::prelude::*;
        prop_oneof![
            Just(f64::NAN),
            Just(f64::INFINITY),
            Just(f64::NEG_INFINITY),
            Just(f64::MAX),
            Just(-0.0),
            -1e5..1e5f64,
            any::<f64>(),
        ]
    }

    proptest::proptest! {
        /// Whatever a ROS 2 arm or device sends, the gateway writes only what the servo loop's
        /// own validation accepts, or refuses it; it never panics.
        #[test]
        fn whatever_arrives_is_refused_or_valid_for_the_servo_loop(
            position in proptest::collection::vec(any_f64(), 0..10),
            velocity in proptest::collection::vec(any_f64(), 0..10),
            f in proptest::array::uniform2(any_f64()),
            x in proptest::array::uniform3(any_f64()),
            seq in 1..u64::MAX,
        ) {
            let js = JointState { position, velocity, ..Default::default() };
            if let Ok(m) = arm_state(&js, Some(f), seq, 0) {
                proptest::prop_assert!(m.validate().is_ok(), "{m:?}");
            }
            let cp = PoseStamped {
                header: Header::default(),
                pose: Pose { position: Vector3 { x: x[0], y: x[1], z: x[2] }, orientation: Quaternion::IDENTITY },
            };
            if let Ok(m) = device_state(&cp, [x[2], x[0]], Some(f), seq, 0) {
                proptest::prop_assert!(m.validate().is_ok(), "{m:?}");
            }
        }

        /// The CDR decoder RustDDS runs on what a peer sends (cdr-encoding) never panics on a
        /// hostile payload, nor allocates what a huge claimed length asks: it errs, or decodes
        /// a message the conversions then judge.
        #[test]
        fn hostile_payloads_are_errors_not_panics(
            bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..256),
            huge in proptest::prelude::any::<u32>(),
        ) {
            use byteorder::LittleEndian as LE;
            // A huge length where the frame id's length goes (after the 8-byte stamp), and where
            // the joint names' count goes (after an empty frame id: length 1, its NUL, padding).
            let mut at_frame = vec![0u8; 8];
            at_frame.extend_from_slice(&huge.to_le_bytes());
            at_frame.extend_from_slice(&bytes);
            let mut at_names = vec![0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0];
            at_names.extend_from_slice(&huge.to_le_bytes());
            at_names.extend_from_slice(&bytes);
            for b in [&bytes[..], &at_frame[..], &at_names[..]] {
                if let Ok((js, _)) = cdr_encoding::from_bytes::<JointState, LE>(b) {
                    let _ = arm_state(&js, None, 1, 0);
                }
                if let Ok((cp, _)) = cdr_encoding::from_bytes::<PoseStamped, LE>(b) {
                    let _ = device_state(&cp, [0.0; 2], None, 1, 0);
                }
                let _ = cdr_encoding::from_bytes::<WrenchStamped, LE>(b);
                let _ = cdr_encoding::from_bytes::<TwistStamped, LE>(b);
            }
        }
    }

    #[test]
    fn commands_carry_the_torques_under_the_arms_own_joint_names() {
        let mut cmd = JointCommandMsg { seq: 1, stamp_ns: 0, echo_seq: 0, joints: 2, safe: 0, tau: [0.0; 7] };
        cmd.tau[..2].copy_from_slice(&[1.5, -0.5]);
        let named = servo_jf(&cmd, &["shoulder".into(), "elbow".into()], Header::default());
        assert_eq!((named.name, named.effort), (vec!["shoulder".to_string(), "elbow".into()], vec![1.5, -0.5]));
        assert!(named.position.is_empty() && named.velocity.is_empty());
        assert_eq!(servo_jf(&cmd, &[], Header::default()).name, vec!["joint1", "joint2"]);
        let f =
            DeviceForceMsg { seq: 1, stamp_ns: 0, echo_seq: 0, dim: 2, safe: 0, force: [3.0, 4.0, 9.0, 0.0, 0.0, 0.0] };
        let w = servo_cf(&f, Header::default()).wrench.force;
        assert_eq!((w.x, w.y, w.z), (3.0, 4.0, 0.0));
        let mut l = Latest::default();
        l.name_joints(&["x".repeat(65)]);
        assert!(l.names.is_empty());
        // A silent sensor's last reading expires.
        l.force = Some(([1.0, 2.0], 1_000));
        l.velocity = Some(([0.5, 0.0], 1_000));
        assert_eq!(
            (l.force_at(1_000 + SIDE_MAX_AGE_NS), l.velocity_at(1_000 + SIDE_MAX_AGE_NS)),
            (Some([1.0, 2.0]), [0.5, 0.0])
        );
        assert_eq!((l.force_at(1_001 + SIDE_MAX_AGE_NS), l.velocity_at(1_001 + SIDE_MAX_AGE_NS)), (None, [0.0, 0.0]));
    }
}
