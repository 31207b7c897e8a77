//! The continuum grasp's recording: every tick on `/teleop/continuum_grasp` as
//! `teleop_msgs/msg/ContinuumGraspTick` (`ros2msg` schema, CDR payloads), beside the scenario
//! and the run's summary as metadata — the same container as every other recording.

use crate::record::cdr::{self, CdrError};
use std::path::Path;
use teleop_core::continuum::controller::Q;
use teleop_core::continuum::grasp::{GraspScenario, GraspSummary, GraspTick};

pub const TOPIC: &str = "/teleop/continuum_grasp";
pub const SCHEMA_NAME: &str = "teleop_msgs/msg/ContinuumGraspTick";
/// From `ros2/teleop_msgs/msg/ContinuumGraspTick.msg` ([`super::schema_text`]). Field order is the CDR order
/// (see [`encode`]). ASCII only.
pub const SCHEMA_TEXT: &str = super::schema_text!("ContinuumGraspTick");

pub fn encode(t: &GraspTick, buf: &mut Vec<u8>) {
    buf.clear();
    let mut w = cdr::Writer::new(buf);
    crate::record::msg::write_stamp(&mut w, t.t);
    w.u64(t.k);
    w.bool(t.grasping);
    for v in [&t.q, &t.qd, &t.q_d, &t.e1, &t.u] {
        w.f64s(v.as_slice());
    }
    w.f64(t.w_norm);
    w.f64s(&t.x_ee);
    w.f64s(&t.x_d);
    w.f64s(&t.points);
    w.f64s(&t.beta);
    for v in [t.beta_norm, t.y_a, t.depth] {
        w.f64(v);
    }
    w.u32(t.touching);
    for v in [t.wrap, t.contact_force, t.out_of_plane] {
        w.f64(v);
    }
    w.u32(t.saturated);
    w.bool(t.stopped);
    w.bool(t.limited);
}

pub fn decode(data: &[u8], rate_hz: f64) -> Result<GraspTick, CdrError> {
    let mut r = cdr::Reader::new(data)?;
    let (_sec, _nanosec) = (r.i32()?, r.u32()?);
    let k = r.u64()?;
    let grasping = r.bool()?;
    let mut v = || r.f64s::<9>().map(Q::from);
    let (q, qd, q_d, e1, u) = (v()?, v()?, v()?, v()?, v()?);
    let t = GraspTick {
        k,
        // The run's own clock, t_k = k·(1/rate), so a read-back tick equals the live one.
        t: k as f64 * (1.0 / rate_hz),
        grasping,
        q,
        qd,
        q_d,
        e1,
        u,
        w_norm: r.f64()?,
        x_ee: r.f64s()?,
        x_d: r.f64s()?,
        points: r.f64s()?,
        beta: r.f64s()?,
        beta_norm: r.f64()?,
        y_a: r.f64()?,
        depth: r.f64()?,
        touching: r.u32()?,
        wrap: r.f64()?,
        contact_force: r.f64()?,
        out_of_plane: r.f64()?,
        saturated: r.u32()?,
        stopped: r.bool()?,
        limited: r.bool()?,
    };
    r.finish()?;
    Ok(t)
}

crate::record::recorded_task!(GraspTick, ContinuumGrasp);

/// A continuum grasp recording read back.
pub type GraspRecording = crate::record::TaskRecording<GraspScenario, GraspSummary, GraspTick>;

pub fn read(path: &Path) -> crate::record::Result<GraspRecording> {
    crate::record::read_task_file(path, "continuum grasp", GraspScenario::from_toml, |d, sc| decode(d, sc.run.rate_hz))
}

pub fn read_bytes(bytes: &[u8]) -> crate::record::Result<GraspRecording> {
    crate::record::read_task(bytes, GraspScenario::from_toml, |d, sc| decode(d, sc.run.rate_hz))
}

/// Whether a recording file holds a continuum grasp (its main topic is [`TOPIC`]).
pub fn is_continuum_grasp_recording(path: &Path) -> bool {
    crate::record::has_topic(path, TOPIC)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_round_trips_bit_for_bit_and_bad_payloads_are_errors() {
        let q = |s: f64| Q::from_fn(|j, _| s + j as f64 * 0.1);
        let t = GraspTick {
            k: 31_000,
            t: 31_000.0 * (1.0 / 500.0),
            grasping: true,
            q: q(23.0),
            qd: q(0.2),
            q_d: q(23.1),
            e1: q(0.1),
            u: q(40.0),
            w_norm: 12.5,
            x_ee: [20.0, 15.0],
            x_d: [19.0, 14.0],
            points: std::array::from_fn(|i| i as f64 * 1.5),
            beta: [300.0, 60.0, 20.0, 5.0, 1.0, 0.5],
            beta_norm: 310.0,
            y_a: 2.5,
            depth: 0.12,
            touching: 4,
            wrap: 4.5,
            contact_force: 30.0,
            out_of_plane: 2e-14,
            saturated: 1,
            stopped: true,
            limited: false,
        };
        let mut buf = Vec::new();
        encode(&t, &mut buf);
        assert_eq!(decode(&buf, 500.0).unwrap(), t);
        assert!(decode(&buf[..buf.len() - 3], 500.0).is_err(), "a cut payload");
        let mut longer = buf.clone();
        longer.extend_from_slice(&[0; 8]);
        assert!(decode(&longer, 500.0).is_err(), "trailing bytes");
        assert!(SCHEMA_TEXT.is_ascii());
    }
}
