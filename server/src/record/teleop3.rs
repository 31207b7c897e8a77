//! A 3-D teleoperation session's recording: every tick on `/teleop/teleop3` as
//! `teleop_msgs/msg/Teleop3Tick` (`ros2msg` schema, CDR payloads), beside the scenario and the
//! summary as metadata, in the container every task recording uses.

use crate::record::cdr::{self, CdrError};
use teleop_core::spatial::Tick3;

pub const TOPIC: &str = "/teleop/teleop3";
pub const SCHEMA_NAME: &str = "teleop_msgs/msg/Teleop3Tick";
/// From `ros2/teleop_msgs/msg/Teleop3Tick.msg`; field order is the CDR order ([`encode`]).
pub const SCHEMA_TEXT: &str = super::schema_text!("Teleop3Tick");

pub fn encode(t: &Tick3, buf: &mut Vec<u8>) {
    buf.clear();
    let mut w = cdr::Writer::new(buf);
    crate::record::msg::write_stamp(&mut w, t.t);
    w.u64(t.k);
    w.f64s(&t.q_m);
    w.f64s(&t.qd_m);
    w.f64s(&t.q_s);
    w.f64s(&t.qd_s);
    for v in [&t.x_m, &t.xd_m, &t.x_s, &t.xd_s, &t.f_h, &t.f_e, &t.t1, &t.t2] {
        w.f64s(v);
    }
    w.f64s(&t.tau_m);
    w.f64s(&t.tau_s);
    w.f64s(&t.e11);
    w.f64s(&t.e12);
    w.f64s(&t.xi);
    w.f64(t.passivity);
    w.f64(t.depth);
    w.bool(t.assist);
}

pub fn decode(data: &[u8], rate_hz: f64) -> Result<Tick3, CdrError> {
    let mut r = cdr::Reader::new(data)?;
    let (_sec, _nanosec) = (r.i32()?, r.u32()?);
    let k = r.u64()?;
    let t = Tick3 {
        k,
        // The session's own clock, t_k = k·(1/rate), so a read-back tick equals the live one.
        t: k as f64 * (1.0 / rate_hz),
        q_m: r.f64s()?,
        qd_m: r.f64s()?,
        q_s: r.f64s()?,
        qd_s: r.f64s()?,
        x_m: r.f64s()?,
        xd_m: r.f64s()?,
        x_s: r.f64s()?,
        xd_s: r.f64s()?,
        f_h: r.f64s()?,
        f_e: r.f64s()?,
        t1: r.f64s()?,
        t2: r.f64s()?,
        tau_m: r.f64s()?,
        tau_s: r.f64s()?,
        e11: r.f64s()?,
        e12: r.f64s()?,
        xi: r.f64s()?,
        passivity: r.f64()?,
        depth: r.f64()?,
        assist: r.bool()?,
    };
    r.finish()?;
    Ok(t)
}

crate::record::recorded_task!(Tick3, Teleop3);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_round_trips_through_cdr_and_a_cut_one_is_refused() {
        let sc = teleop_core::spatial::Scenario3::from_toml(teleop_core::spatial::scenario::BUILTIN[1].1).unwrap();
        let mut s = teleop_core::spatial::Session3::new(&sc).unwrap();
        let mut tick = s.tick().unwrap();
        for _ in 0..900 {
            tick = s.tick().unwrap();
        }
        let mut buf = Vec::new();
        encode(&tick, &mut buf);
        assert_eq!(decode(&buf, sc.run.rate_hz).unwrap(), tick);
        assert!(decode(&buf[..buf.len() - 3], sc.run.rate_hz).is_err(), "a cut tick decodes");
    }
}
