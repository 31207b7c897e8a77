//! The continuum experiment's recording: one file per controller, every tick on
//! `/teleop/continuum` as `teleop_msgs/msg/ContinuumTick` (`ros2msg` schema, CDR payloads),
//! beside the scenario and the run's summary (which controller, M_e, M_u) as metadata — the
//! same container as every other recording, so the same readers decode it.

use crate::record::cdr::{self, CdrError};
use std::path::Path;
use teleop_core::continuum::controller::Q;
use teleop_core::continuum::experiment::{ContinuumTick, RunSummary};

pub const TOPIC: &str = "/teleop/continuum";
pub const SCHEMA_NAME: &str = "teleop_msgs/msg/ContinuumTick";
/// From `ros2/teleop_msgs/msg/ContinuumTick.msg` ([`super::schema_text`]). Field order is the CDR order
/// (see [`encode`]). ASCII only.
pub const SCHEMA_TEXT: &str = super::schema_text!("ContinuumTick");

pub fn encode(t: &ContinuumTick, buf: &mut Vec<u8>) {
    buf.clear();
    let mut w = cdr::Writer::new(buf);
    crate::record::msg::write_stamp(&mut w, t.t);
    w.u64(t.k);
    for v in [&t.q, &t.qd, &t.q_d, &t.e1, &t.u, &t.f_hat] {
        w.f64s(v.as_slice());
    }
    w.f64(t.w_norm);
    w.f64(t.v_norm);
    w.bool(t.limited);
}

pub fn decode(data: &[u8], rate_hz: f64) -> Result<ContinuumTick, CdrError> {
    let mut r = cdr::Reader::new(data)?;
    let (_sec, _nanosec) = (r.i32()?, r.u32()?);
    let k = r.u64()?;
    let mut v = || r.f64s::<9>().map(Q::from);
    let (q, qd, q_d, e1, u, f_hat) = (v()?, v()?, v()?, v()?, v()?, v()?);
    let t = ContinuumTick {
        k,
        // The run's own clock, t_k = k·(1/rate), so a read-back tick equals the live one.
        t: k as f64 * (1.0 / rate_hz),
        q,
        qd,
        q_d,
        e1,
        u,
        f_hat,
        w_norm: r.f64()?,
        v_norm: r.f64()?,
        limited: r.bool()?,
    };
    r.finish()?;
    Ok(t)
}

crate::record::recorded_task!(ContinuumTick, Continuum);

/// A continuum recording read back.
pub type ContinuumRecording =
    crate::record::TaskRecording<teleop_core::continuum::ContinuumScenario, RunSummary, ContinuumTick>;

pub fn read(path: &Path) -> crate::record::Result<ContinuumRecording> {
    crate::record::read_task_file(path, "continuum", teleop_core::continuum::ContinuumScenario::from_toml, |d, sc| {
        decode(d, sc.run.rate_hz)
    })
}

pub fn read_bytes(bytes: &[u8]) -> crate::record::Result<ContinuumRecording> {
    crate::record::read_task(bytes, teleop_core::continuum::ContinuumScenario::from_toml, |d, sc| {
        decode(d, sc.run.rate_hz)
    })
}

/// Whether a recording file holds a continuum run (its main topic is [`TOPIC`]).
pub fn is_continuum_recording(path: &Path) -> bool {
    crate::record::has_topic(path, TOPIC)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_round_trips_bit_for_bit_and_bad_payloads_are_errors() {
        let q = |s: f64| Q::from_fn(|j, _| s + j as f64 * 0.1);
        let t = ContinuumTick {
            k: 250,
            t: 0.5,
            q: q(23.0),
            qd: q(0.2),
            q_d: q(23.1),
            e1: q(0.1),
            u: q(40.0),
            f_hat: q(-1.0),
            w_norm: 2.5,
            v_norm: 0.7,
            limited: true,
        };
        let mut buf = Vec::new();
        encode(&t, &mut buf);
        assert_eq!(decode(&buf, 500.0).unwrap(), t);
        assert!(decode(&buf[..buf.len() - 3], 500.0).is_err(), "a truncated payload");
        let mut long = buf.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(decode(&long, 500.0).is_err(), "trailing bytes");
    }
}
