//! The grasp's recording: every tick on `/teleop/grasp` as `teleop_msgs/msg/GraspTick`
//! (`ros2msg` schema, CDR payloads), beside the scenario and the summary as metadata — the same
//! container as the teleoperation recordings, so the same readers decode it.

use crate::record::cdr::{self, CdrError};
use std::path::Path;
use teleop_core::grasp::session::GraspTick;

pub const TOPIC: &str = "/teleop/grasp";
pub const SCHEMA_NAME: &str = "teleop_msgs/msg/GraspTick";
/// From `ros2/teleop_msgs/msg/GraspTick.msg` ([`super::schema_text`]). Field order is the CDR order
/// (see [`encode`]). ASCII only.
pub const SCHEMA_TEXT: &str = super::schema_text!("GraspTick");

pub fn encode(t: &GraspTick, buf: &mut Vec<u8>) {
    buf.clear();
    let mut w = cdr::Writer::new(buf);
    crate::record::msg::write_stamp(&mut w, t.t);
    w.u64(t.k);
    for v in [&t.q, &t.qd, &t.q_d, &t.qd_d, &t.e1, &t.tau] {
        w.f64s(v);
    }
    w.f64s(&t.x_ee);
    w.f64s(&t.x_d);
    w.f64s(&t.points);
    w.f64s(&t.beta);
    w.f64(t.beta_norm);
    w.f64(t.y_a);
    w.f64s(&t.depth);
    w.f64s(&t.contact_force);
    w.bool(t.stopped);
}

pub fn decode(data: &[u8], rate_hz: f64) -> Result<GraspTick, CdrError> {
    let mut r = cdr::Reader::new(data)?;
    let (_sec, _nanosec) = (r.i32()?, r.u32()?);
    let k = r.u64()?;
    let t = GraspTick {
        k,
        // The session's own clock, t_k = k·(1/rate), so a read-back tick equals the live one.
        t: k as f64 * (1.0 / rate_hz),
        q: r.f64s()?,
        qd: r.f64s()?,
        q_d: r.f64s()?,
        qd_d: r.f64s()?,
        e1: r.f64s()?,
        tau: r.f64s()?,
        x_ee: r.f64s()?,
        x_d: r.f64s()?,
        points: r.f64s()?,
        beta: r.f64s()?,
        beta_norm: r.f64()?,
        y_a: r.f64()?,
        depth: r.f64s()?,
        contact_force: r.f64s()?,
        stopped: r.bool()?,
    };
    r.finish()?;
    Ok(t)
}

crate::record::recorded_task!(GraspTick, Grasp);

/// A grasp recording read back.
pub type GraspRecording =
    crate::record::TaskRecording<teleop_core::grasp::GraspScenario, teleop_core::grasp::GraspSummary, GraspTick>;

pub fn read(path: &Path) -> crate::record::Result<GraspRecording> {
    crate::record::read_task_file(path, "grasp", teleop_core::grasp::GraspScenario::from_toml, |d, sc| {
        decode(d, sc.run.rate_hz)
    })
}

pub fn read_bytes(bytes: &[u8]) -> crate::record::Result<GraspRecording> {
    crate::record::read_task(bytes, teleop_core::grasp::GraspScenario::from_toml, |d, sc| decode(d, sc.run.rate_hz))
}

/// Whether a recording file holds a grasp (its main topic is [`TOPIC`]).
pub fn is_grasp_recording(path: &Path) -> bool {
    crate::record::has_topic(path, TOPIC)
}
