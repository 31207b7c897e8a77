//! A teleoperation tick as CRTK messages, once, for both places that show it in ROS 2 terms:
//! the bridge publishes these ten messages live, and the recorder writes the same messages, in
//! the same CDR bytes (the `cdr-encoding` crate RustDDS itself serialises with), to MCAP
//! channels whose `ros2msg` schemas are the [`RosMessage`] definitions. A recording opened in
//! Foxglove or read with `mcap-ros2-support` therefore shows a session exactly as the live
//! topics did.
//!
//! Positions are the plane's (x, y) with z = 0, in metres; stamps are the session's time.

/// The messages (crate `teleop-ros2-gateway`, shared with the gateways).
pub use teleop_ros2_gateway::msgs;

use msgs::*;
use teleop_core::sim::Tick;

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

/// [`side`] written over `s` (its frame ids and joint names kept).
fn set_side(s: &mut SideMessages, stamp: Time, (x, xd, f, q, qd, tau): Side) {
    s.cp.header.stamp = stamp;
    s.cp.pose = Pose { position: Vector3::planar(x), orientation: Quaternion::IDENTITY };
    s.cv.header.stamp = stamp;
    s.cv.twist = Twist { linear: Vector3::planar(xd), angular: Vector3::default() };
    s.cf.header.stamp = stamp;
    s.cf.wrench = Wrench { force: Vector3::planar(f), torque: Vector3::default() };
    s.js.header.stamp = stamp;
    for (v, a) in [(&mut s.js.position, q), (&mut s.js.velocity, qd), (&mut s.js.effort, tau)] {
        v.clear();
        v.extend_from_slice(&a);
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

    /// What [`of`](Self::of) gives, written over `self` in place: its strings and vectors are
    /// kept, so that a recorder builds every view tick after the first without allocating.
    pub fn set(&mut self, t: &Tick, servo_ns: u64) {
        let stamp = Time::from_secs(t.t);
        set_side(&mut self.master, stamp, (t.x_m, t.xd_m, t.f_h, t.q_m, t.qd_m, t.tau_m));
        set_side(&mut self.slave, stamp, (t.x_s, t.xd_s, t.f_e, t.q_s, t.qd_s, t.tau_s));
        self.servo_cf.header.stamp = stamp;
        self.servo_cf.wrench = Wrench { force: Vector3::planar(t.t1), torque: Vector3::default() };
        let c = &mut self.coordination;
        c.header.stamp = stamp;
        (c.e11, c.e12, c.f_hat, c.passivity) = (Vector3::planar(t.e11), Vector3::planar(t.e12), t.f_hat, t.passivity);
        (c.assist, c.watchdog, c.safe_state, c.servo_stamp_ns) = (t.assist, t.watchdog, t.safe_state, servo_ns);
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

    fn back<M: serde::de::DeserializeOwned>(payload: &[u8]) -> M {
        assert_eq!(payload[..4], crate::record::cdr::HEADER_LE);
        cdr_encoding::from_bytes::<M, byteorder::LittleEndian>(&payload[4..]).unwrap().0
    }

    #[test]
    fn every_payload_decodes_back_to_its_message_in_topic_order() {
        // Every field distinct, so that a message on the wrong topic or a field from the wrong
        // side shows.
        let t = Tick {
            k: 7,
            t: 0.007,
            x_m: [0.5, -0.2],
            xd_m: [0.01, 0.02],
            f_h: [1.0, 2.0],
            q_m: [0.1, 0.2],
            qd_m: [0.3, 0.4],
            tau_m: [5.0, 6.0],
            x_s: [0.6, -0.3],
            xd_s: [0.03, 0.04],
            f_e: [3.0, 4.0],
            q_s: [0.5, 0.6],
            qd_s: [0.7, 0.8],
            tau_s: [7.0, 8.0],
            t1: [9.0, 10.0],
            e11: [1e-3, 2e-3],
            e12: [3e-3, -4e-3],
            f_hat: [1.5, 2.5, 3.5, 4.5],
            passivity: 0.25,
            assist: true,
            ..Default::default()
        };
        let m = CrtkMessages::of(&t, 42);
        // Written over another tick's messages, the same bytes.
        let mut over =
            CrtkMessages::of(&Tick { k: 3, t: 1.5, x_m: [9.0, 9.0], q_s: [7.0, 7.0], ..Default::default() }, 1);
        over.set(&t, 42);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        m.encode_each(&mut Vec::new(), |i, payload| a.push((i, payload.to_vec())));
        over.encode_each(&mut Vec::new(), |i, payload| b.push((i, payload.to_vec())));
        assert_eq!(a, b);
        let mut p = Vec::new();
        m.encode_each(&mut Vec::new(), |i, payload| p.push((i, payload.to_vec())));
        assert_eq!(p.iter().map(|p| p.0).collect::<Vec<_>>(), (0..10).collect::<Vec<_>>());
        for (s, side) in [&m.master, &m.slave].into_iter().enumerate() {
            assert_eq!(back::<PoseStamped>(&p[4 * s].1), side.cp);
            assert_eq!(back::<TwistStamped>(&p[4 * s + 1].1), side.cv);
            assert_eq!(back::<WrenchStamped>(&p[4 * s + 2].1), side.cf);
            assert_eq!(back::<JointState>(&p[4 * s + 3].1), side.js);
        }
        assert_eq!(back::<WrenchStamped>(&p[8].1), m.servo_cf);
        assert_eq!(back::<Coordination>(&p[9].1), m.coordination);
        // And the messages say what the tick says, on the topics TOPICS names.
        assert_eq!((m.master.cp.pose.position.x, m.slave.cp.pose.position.y), (0.5, -0.3));
        assert_eq!((m.master.cv.twist.linear.y, m.slave.cv.twist.linear.x), (0.02, 0.03));
        assert_eq!((m.master.cf.wrench.force.x, m.slave.cf.wrench.force.y), (1.0, 4.0));
        assert_eq!((m.master.js.effort.clone(), m.slave.js.position.clone()), (vec![5.0, 6.0], vec![0.5, 0.6]));
        assert_eq!(m.servo_cf.wrench.force.y, 10.0);
        let c = &m.coordination;
        assert_eq!(
            (c.e11.y, c.e12.y, c.f_hat[3], c.passivity, c.assist, c.servo_stamp_ns),
            (2e-3, -4e-3, 4.5, 0.25, true, 42)
        );
        assert_eq!(m.master.cp.header.stamp, Time { sec: 0, nanosec: 7_000_000 });
        let names: Vec<&str> = TOPICS.iter().map(|t| t.name).collect();
        assert_eq!(
            names[0..4],
            ["master/measured_cp", "master/measured_cv", "master/measured_cf", "master/measured_js"]
        );
        assert_eq!((names[4], names[8], names[9]), ("slave/measured_cp", "master/servo_cf", "coordination"));
        assert_eq!(
            (TOPICS[3].type_name, TOPICS[9].type_name, TOPICS[8].type_name),
            ("JointState", "Coordination", "WrenchStamped")
        );
    }
}
