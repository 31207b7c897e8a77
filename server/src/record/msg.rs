//! The `teleop_msgs/msg/CoordinationTick` message: its ROS 2 definition (the MCAP schema) and
//! the CDR layout of a [`Tick`] that follows it field for field.
//!
//! A ROS 2 definition rather than JSON or a custom schema so that Foxglove, `ros2 bag` and the
//! Python `mcap-ros2-support` decoder read recordings without anything from this project.

use super::cdr::{self, CdrError};
use teleop_core::sim::Tick;

pub const SCHEMA_NAME: &str = "teleop_msgs/msg/CoordinationTick";
pub const SCHEMA_ENCODING: &str = "ros2msg";
pub const MESSAGE_ENCODING: &str = "cdr";

/// The definition as ROS 2 tooling stores it, from `ros2/teleop_msgs/msg/CoordinationTick.msg`
/// ([`super::schema_text`]). Field order is the CDR order and must match [`encode`]. ASCII
/// only, because not every consumer of `ros2msg` text decodes UTF-8.
pub const SCHEMA_TEXT: &str = super::schema_text!("CoordinationTick");

/// Why a tick payload was refused.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error(transparent)]
    Cdr(#[from] CdrError),
    #[error("stamp {sec} s + {nanosec} ns is not a valid non-negative time")]
    Stamp { sec: i32, nanosec: u32 },
}

/// Tick time in integer nanoseconds, the unit of MCAP log times and ROS stamps. Rounded, not
/// truncated, so that t = k h lands on the nearest nanosecond rather than one below it.
pub fn time_ns(t: f64) -> u64 {
    // `as` saturates (and maps NaN to 0), so a corrupt time cannot panic here.
    (t * 1e9).round() as u64
}

/// Writes a `builtin_interfaces/Time` stamp of `t` seconds.
pub fn write_stamp(w: &mut cdr::Writer, t: f64) {
    let ns = time_ns(t);
    w.i32((ns / 1_000_000_000).min(i32::MAX as u64) as i32);
    w.u32((ns % 1_000_000_000) as u32);
}

/// Serializes a tick into `buf` (cleared first, so one buffer serves a whole recording).
pub fn encode(tick: &Tick, buf: &mut Vec<u8>) {
    buf.clear();
    let mut w = cdr::Writer::new(buf);
    write_stamp(&mut w, tick.t);
    w.u64(tick.k);
    for v in [
        &tick.q_m,
        &tick.qd_m,
        &tick.q_s,
        &tick.qd_s,
        &tick.x_m,
        &tick.xd_m,
        &tick.x_s,
        &tick.xd_s,
        &tick.f_h,
        &tick.f_e,
        &tick.t1,
        &tick.t2,
        &tick.tau_m,
        &tick.tau_s,
        &tick.e11,
        &tick.e12,
        &tick.xi,
    ] {
        w.f64s(v);
    }
    w.f64s(&tick.xi_full);
    w.f64s(&tick.f_hat);
    w.f64(tick.passivity);
    w.bool(tick.assist);
    w.bool(tick.held);
    w.bool(tick.watchdog);
    w.bool(tick.safe_state);
}

/// Parses a payload back into its stamp (ns) and a tick whose `t` is the stamp in seconds;
/// the caller may replace `t` with a more exact value (see `record::read`).
pub fn decode(data: &[u8]) -> Result<(u64, Tick), DecodeError> {
    let mut r = cdr::Reader::new(data)?;
    let (sec, nanosec) = (r.i32()?, r.u32()?);
    if sec < 0 || nanosec >= 1_000_000_000 {
        return Err(DecodeError::Stamp { sec, nanosec });
    }
    let ns = sec as u64 * 1_000_000_000 + nanosec as u64;
    let k = r.u64()?;
    let tick = Tick {
        k,
        t: ns as f64 / 1e9,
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
        xi_full: r.f64s()?,
        f_hat: r.f64s()?,
        passivity: r.f64()?,
        assist: r.bool()?,
        held: false,
        watchdog: false,
        safe_state: false,
    };
    // Recordings made before the three served-session flags existed end at `assist`.
    let mut tick = tick;
    if r.remaining() > 0 {
        (tick.held, tick.watchdog, tick.safe_state) = (r.bool()?, r.bool()?, r.bool()?);
    }
    r.finish()?;
    Ok((ns, tick))
}

#[cfg(test)]
pub(crate) fn synthetic_tick(k: u64, h: f64) -> Tick {
    // Distinct, awkward values per field (irrational-ish, signed, tiny and huge) so a swapped
    // or shifted field cannot go unnoticed.
    let x = k as f64;
    let v2 = |i: f64| [(x * 0.37 + i).sin() * 10f64.powi((i as i32 % 7) - 3), -(x + i).sqrt() / 3.0];
    Tick {
        k,
        t: x * h,
        q_m: v2(1.0),
        qd_m: v2(2.0),
        q_s: v2(3.0),
        qd_s: v2(4.0),
        x_m: v2(5.0),
        xd_m: v2(6.0),
        x_s: v2(7.0),
        xd_s: v2(8.0),
        f_h: v2(9.0),
        f_e: v2(10.0),
        t1: v2(11.0),
        t2: v2(12.0),
        tau_m: v2(13.0),
        tau_s: v2(14.0),
        e11: v2(15.0),
        e12: v2(16.0),
        xi: v2(17.0),
        xi_full: [x.cos(), -x.sin(), 1e-300 * x, -1e300],
        f_hat: [f64::EPSILON * x, x.ln_1p(), -0.0, 1.0 / (x + 3.0)],
        passivity: -x.exp2().recip(),
        assist: k % 3 == 0,
        held: k % 5 == 1,
        watchdog: k % 7 == 2,
        safe_state: k % 2 == 1,
    }
}

/// Compares by bits, because `Tick: PartialEq` treats -0.0 and 0.0 as equal and NaN as unequal.
#[cfg(test)]
pub(crate) fn assert_bits_eq(a: &Tick, b: &Tick) {
    let flat = |t: &Tick| {
        let mut v = vec![t.t];
        for a in [
            &t.q_m, &t.qd_m, &t.q_s, &t.qd_s, &t.x_m, &t.xd_m, &t.x_s, &t.xd_s, &t.f_h, &t.f_e, &t.t1, &t.t2, &t.tau_m,
            &t.tau_s, &t.e11, &t.e12, &t.xi,
        ] {
            v.extend_from_slice(a);
        }
        v.extend_from_slice(&t.xi_full);
        v.extend_from_slice(&t.f_hat);
        v.push(t.passivity);
        v.into_iter().map(f64::to_bits).collect::<Vec<_>>()
    };
    assert_eq!((a.k, a.assist, a.held, a.watchdog, a.safe_state), (b.k, b.assist, b.held, b.watchdog, b.safe_state));
    assert_eq!(flat(a), flat(b), "tick {}", a.k);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_tick_round_trips_and_has_the_documented_layout() {
        let tick = synthetic_tick(12_345, 1e-3);
        let mut buf = Vec::new();
        encode(&tick, &mut buf);
        // header 4 + Time 8 + uint64 8 + 43 float64 + 4 bool
        assert_eq!(buf.len(), 4 + 8 + 8 + 43 * 8 + 4);
        assert_eq!(&buf[4..12], &[12, 0, 0, 0, 0x40, 0x48, 0x90, 0x14], "12.345 s");
        assert_eq!(u64::from_le_bytes(buf[12..20].try_into().unwrap()), 12_345);
        assert_eq!(f64::from_le_bytes(buf[20..28].try_into().unwrap()).to_bits(), tick.q_m[0].to_bits());
        let (ns, back) = decode(&buf).unwrap();
        assert_eq!(ns, 12_345_000_000);
        assert_bits_eq(&back, &Tick { t: 12.345, ..tick });
    }

    /// A payload of the schema before `held`, `watchdog` and `safe_state` were added (it ends
    /// at `assist`) still decodes, with the three flags false.
    #[test]
    fn recordings_without_the_served_session_flags_still_decode() {
        let tick = Tick { held: true, watchdog: true, safe_state: true, ..synthetic_tick(3, 1e-3) };
        let mut buf = Vec::new();
        encode(&tick, &mut buf);
        buf.truncate(buf.len() - 3);
        let (_, back) = decode(&buf).unwrap();
        assert!(!back.held && !back.watchdog && !back.safe_state);
        assert_bits_eq(&back, &Tick { held: false, watchdog: false, safe_state: false, t: back.t, ..tick });
    }

    #[test]
    fn truncated_and_bad_payloads_are_errors_not_panics() {
        let mut buf = Vec::new();
        encode(&synthetic_tick(7, 1e-3), &mut buf);
        for cut in (0..buf.len()).filter(|&c| c != buf.len() - 3) {
            assert!(decode(&buf[..cut]).is_err(), "decoded a payload cut to {cut} bytes");
        }
        // Cut just after `assist` it is a complete payload of the earlier schema.
        assert!(decode(&buf[..buf.len() - 3]).is_ok());
        let mut long = buf.clone();
        long.extend_from_slice(&[0; 8]);
        assert!(matches!(decode(&long), Err(DecodeError::Cdr(CdrError::TrailingBytes { extra: 8 }))));
        let mut neg = buf.clone();
        neg[4..8].copy_from_slice(&(-1i32).to_le_bytes());
        assert!(matches!(decode(&neg), Err(DecodeError::Stamp { sec: -1, .. })));
    }

    #[test]
    fn the_schema_lists_one_field_per_tick_field_and_the_time_dependency() {
        let fields: Vec<&str> = SCHEMA_TEXT
            .split("\n=====")
            .next()
            .unwrap()
            .lines()
            .filter(|l| !l.trim().is_empty() && !l.starts_with('#'))
            .collect();
        assert_eq!(fields.len(), 26, "{fields:#?}");
        assert_eq!(fields[0], "builtin_interfaces/Time stamp");
        assert_eq!(fields[22..], ["bool assist", "bool held", "bool watchdog", "bool safe_state"]);
        let sep = format!("\n{}\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n", "=".repeat(80));
        assert!(SCHEMA_TEXT.ends_with(&sep));
        assert!(SCHEMA_TEXT.is_ascii());
        // Every field has a comment line right above it.
        let lines: Vec<&str> = SCHEMA_TEXT.lines().collect();
        for (i, l) in lines.iter().enumerate().take_while(|(_, l)| !l.starts_with("====")) {
            if !l.is_empty() && !l.starts_with('#') {
                assert!(lines[i - 1].starts_with('#'), "field `{l}` has no comment");
            }
        }
    }
}
