//! A teleoperation tick as CRTK messages, once, for both places that show it in ROS 2 terms:
//! the bridge publishes these ten messages live, and the recorder writes the same messages, in
//! the same CDR bytes (the `cdr-encoding` crate RustDDS itself serialises with), to MCAP
//! channels whose `ros2msg` schemas are the [`RosMessage`] definitions. A recording opened in
//! Foxglove or read with `mcap-ros2-support` therefore shows a session exactly as the live
//! topics did.
//!
//! Positions are the plane's (x, y) with z = 0, in metres; stamps are the session's time.

use super::msgs::*;
use crate::sim::Tick;

/// One side's CRTK state.
pub struct SideMessages {
    pub cp: PoseStamped,
    pub cv: TwistStamped,
    pub cf: WrenchStamped,
    pub js: JointState,
}

/// A tick's ten CRTK messages.
pub struct CrtkMessages {
    pub master: SideMessages,
    pub slave: SideMessages,
    pub servo_cf: WrenchStamped,
    pub coordination: Coordination,
}

/// A topic of the view: its name under the session's namespace, and its type.
pub struct Topic {
    pub name: &'static str,
    pub package: &'static str,
    pub type_name: &'static str,
    pub definition: &'static str,
}

const fn topic<M: RosMessage>(name: &'static str) -> Topic {
    Topic { name, package: M::PACKAGE, type_name: M::NAME, definition: M::DEFINITION }
}

/// The ten topics, in the order [`CrtkMessages::encode_each`] gives them.
pub const TOPICS: [Topic; 10] = [
    topic::<PoseStamped>("master/measured_cp"),
    topic::<TwistStamped>("master/measured_cv"),
    topic::<WrenchStamped>("master/measured_cf"),
    topic::<JointState>("master/measured_js"),
    topic::<PoseStamped>("slave/measured_cp"),
    topic::<TwistStamped>("slave/measured_cv"),
    topic::<WrenchStamped>("slave/measured_cf"),
    topic::<JointState>("slave/measured_js"),
    topic::<WrenchStamped>("master/servo_cf"),
    topic::<Coordination>("coordination"),
];

fn header(t: f64, frame: &str) -> Header {
    Header { stamp: Time::from_secs(t), frame_id: frame.to_string() }
}

fn wrench(t: f64, f: [f64; 2]) -> WrenchStamped {
    WrenchStamped {
        header: header(t, "world"),
        wrench: Wrench { force: Vector3::planar(f), torque: Vector3::default() },
    }
}

/// (x, ẋ, F, q, q̇, τ) of one side.
type Side = ([f64; 2], [f64; 2], [f64; 2], [f64; 2], [f64; 2], [f64; 2]);

fn side(t: f64, (x, xd, f, q, qd, tau): Side) -> SideMessages {
    SideMessages {
        cp: PoseStamped {
            header: header(t, "world"),
            pose: Pose { position: Vector3::planar(x), orientation: Quaternion::IDENTITY },
        },
        cv: TwistStamped {
            header: header(t, "world"),
            twist: Twist { linear: Vector3::planar(xd), angular: Vector3::default() },
        },
        cf: wrench(t, f),
        js: JointState {
            header: header(t, ""),
            name: vec!["joint1".into(), "joint2".into()],
            position: q.to_vec(),
            velocity: qd.to_vec(),
            effort: tau.to_vec(),
        },
    }
}

impl CrtkMessages {
    /// Tick `t`, computed by the servo tick that started at `servo_ns` (CLOCK_MONOTONIC; 0
    /// where there was none, as in a headless simulation).
    pub fn of(t: &Tick, servo_ns: u64) -> Self {
        Self {
            master: side(t.t, (t.x_m, t.xd_m, t.f_h, t.q_m, t.qd_m, t.tau_m)),
            slave: side(t.t, (t.x_s, t.xd_s, t.f_e, t.q_s, t.qd_s, t.tau_s)),
            servo_cf: wrench(t.t, t.t1),
            coordination: Coordination {
                header: header(t.t, ""),
                e11: Vector3::planar(t.e11),
                e12: Vector3::planar(t.e12),
                f_hat: t.f_hat,
                passivity: t.passivity,
                assist: t.assist,
                watchdog: t.watchdog,
                safe_state: t.safe_state,
                servo_stamp_ns: servo_ns,
            },
        }
    }

    /// Each message's CDR payload (encapsulation header included), in [`TOPICS`] order, written
    /// into `buf` (cleared first) and handed to `f` with its topic's index.
    pub fn encode_each(&self, buf: &mut Vec<u8>, mut f: impl FnMut(usize, &[u8])) {
        for (s, side) in [&self.master, &self.slave].into_iter().enumerate() {
            if encode(buf, &side.cp) {
                f(4 * s, buf);
            }
            if encode(buf, &side.cv) {
                f(4 * s + 1, buf);
            }
            if encode(buf, &side.cf) {
                f(4 * s + 2, buf);
            }
            if encode(buf, &side.js) {
                f(4 * s + 3, buf);
            }
        }
        if encode(buf, &self.servo_cf) {
            f(8, buf);
        }
        if encode(buf, &self.coordination) {
            f(9, buf);
        }
    }
}

/// `m` as a CDR payload in `buf` (cleared first), as RustDDS puts it on the wire. Serialising
/// these plain structs into memory does not fail; should it, the message is left out.
fn encode<M: serde::Serialize>(buf: &mut Vec<u8>, m: &M) -> bool {
    buf.clear();
    buf.extend_from_slice(&crate::record::cdr::HEADER_LE);
    cdr_encoding::to_writer::<M, byteorder::LittleEndian, _>(&mut *buf, m).is_ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_payloads_decode_back_to_the_messages_and_follow_the_topic_order() {
        let t = Tick {
            k: 7,
            t: 0.007,
            x_m: [0.5, -0.2],
            e12: [1e-3, -2e-3],
            t1: [3.0, 4.0],
            passivity: 0.25,
            ..Default::default()
        };
        let m = CrtkMessages::of(&t, 42);
        let mut payloads = Vec::new();
        m.encode_each(&mut Vec::new(), |i, p| payloads.push((i, p.to_vec())));
        assert_eq!(payloads.iter().map(|p| p.0).collect::<Vec<_>>(), (0..10).collect::<Vec<_>>());
        let decode = |i: usize| &payloads[i].1[4..];
        let (cp, _) = cdr_encoding::from_bytes::<PoseStamped, byteorder::LittleEndian>(decode(0)).unwrap();
        assert_eq!(cp, m.master.cp);
        assert_eq!((cp.pose.position.x, cp.header.stamp), (0.5, Time { sec: 0, nanosec: 7_000_000 }));
        let (js, _) = cdr_encoding::from_bytes::<JointState, byteorder::LittleEndian>(decode(7)).unwrap();
        assert_eq!(js, m.slave.js);
        let (cf, _) = cdr_encoding::from_bytes::<WrenchStamped, byteorder::LittleEndian>(decode(8)).unwrap();
        assert_eq!((cf.wrench.force.x, cf.wrench.force.y), (3.0, 4.0));
        let (c, _) = cdr_encoding::from_bytes::<Coordination, byteorder::LittleEndian>(decode(9)).unwrap();
        assert_eq!((c.e12.y, c.passivity, c.servo_stamp_ns), (-2e-3, 0.25, 42));
        assert!(payloads.iter().all(|p| p.1[..4] == crate::record::cdr::HEADER_LE));
        for (topic, (i, _)) in TOPICS.iter().zip(&payloads) {
            assert!(topic.definition.starts_with("std_msgs/Header header") || topic.definition.starts_with('#'), "{i}");
        }
    }
}
