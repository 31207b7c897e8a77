//! Payloads of the local zero-copy path: processes on the server's host (an arm driver, a
//! local haptic device) exchange these with the servo loop through iceoryx2 shared memory.
//! `#[repr(C)]`, fixed-size and plain data, so that every process maps the same bytes; like
//! the datagrams, every field is validated on arrival ([`ArmStateMsg::validate`]).

use crate::error::DecodeError;
use crate::stream::check_vec as check;
use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Joints a shared-memory arm message carries (a seven-axis WAM).
pub const SHM_MAX_JOINTS: usize = 7;

/// An arm driver's measurement, once per driver tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("teleop::ArmStateMsg")]
pub struct ArmStateMsg {
    /// +1 per message from this driver.
    pub seq: u64,
    /// The driver's clock when it measured (ns, its own epoch).
    pub stamp_ns: u64,
    /// Joints used, 1..=7.
    pub joints: u32,
    /// 1 when `f_e` is a force-sensor reading, 0 otherwise.
    pub has_f_e: u32,
    pub q: [f64; SHM_MAX_JOINTS],
    pub qd: [f64; SHM_MAX_JOINTS],
    /// The environment's wrench on the end effector (N, N·m), when measured.
    pub f_e: [f64; 6],
}

/// The servo loop's torque command to an arm driver, once per servo tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, ZeroCopySend)]
#[type_name("teleop::JointCommandMsg")]
pub struct JointCommandMsg {
    pub seq: u64,
    /// The server's clock when it was computed (ns).
    pub stamp_ns: u64,
    /// The arm-state `seq` it was computed from (0 before the first).
    pub echo_seq: u64,
    pub joints: u32,
    /// 1 in the safe state (hold), 0 otherwise.
    pub safe: u32,
    pub tau: [f64; SHM_MAX_JOINTS],
}

fn joints(n: u32) -> Result<usize, DecodeError> {
    if (1..=SHM_MAX_JOINTS as u32).contains(&n) {
        Ok(n as usize)
    } else {
        Err(DecodeError::BadDimension(n.min(255) as u8))
    }
}

impl ArmStateMsg {
    /// A message at rest with `q` for its first joints.
    pub fn at(seq: u64, stamp_ns: u64, q: &[f64]) -> Self {
        let mut m =
            Self { seq, stamp_ns, joints: q.len() as u32, has_f_e: 0, q: [0.0; 7], qd: [0.0; 7], f_e: [0.0; 6] };
        m.q[..q.len()].copy_from_slice(q);
        m
    }

    /// Every field within its bounds: what the servo loop checks before using a message that
    /// another process wrote.
    pub fn validate(&self) -> Result<(), DecodeError> {
        let n = joints(self.joints)?;
        if self.has_f_e > 1 {
            return Err(DecodeError::ReservedNotZero);
        }
        check("q", &self.q, n, crate::stream::MAX_JOINT)?;
        check("qd", &self.qd, n, crate::stream::MAX_VELOCITY)?;
        check("f_e", &self.f_e, if self.has_f_e == 1 { 6 } else { 0 }, crate::stream::MAX_FORCE)
    }
}

impl JointCommandMsg {
    pub fn validate(&self) -> Result<(), DecodeError> {
        let n = joints(self.joints)?;
        if self.safe > 1 {
            return Err(DecodeError::ReservedNotZero);
        }
        check("tau", &self.tau, n, crate::stream::MAX_FORCE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_are_validated_field_by_field() {
        let ok = ArmStateMsg::at(1, 2, &[0.5, -0.3]);
        assert_eq!(ok.validate(), Ok(()));
        assert_eq!(ArmStateMsg { joints: 0, ..ok }.validate(), Err(DecodeError::BadDimension(0)));
        assert_eq!(ArmStateMsg { joints: 99, ..ok }.validate(), Err(DecodeError::BadDimension(99)));
        let mut nan = ok;
        nan.qd[1] = f64::NAN;
        assert_eq!(nan.validate(), Err(DecodeError::NonFinite { field: "qd", index: 1 }));
        let mut stray = ok;
        stray.q[4] = 1.0;
        assert_eq!(stray.validate(), Err(DecodeError::UnusedNotZero { field: "q", index: 4 }));
        let mut f = ok;
        f.f_e[0] = 3.0;
        assert_eq!(f.validate(), Err(DecodeError::UnusedNotZero { field: "f_e", index: 0 }), "a force without has_f_e");
        assert_eq!(ArmStateMsg { has_f_e: 1, ..f }.validate(), Ok(()));
        let cmd = JointCommandMsg {
            seq: 1,
            stamp_ns: 0,
            echo_seq: 0,
            joints: 2,
            safe: 0,
            tau: [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        };
        assert_eq!(cmd.validate(), Ok(()));
        assert_eq!(JointCommandMsg { safe: 2, ..cmd }.validate(), Err(DecodeError::ReservedNotZero));
        assert!(matches!(JointCommandMsg { tau: [1e9; 7], ..cmd }.validate(), Err(DecodeError::OutOfRange { .. })));
    }

    #[test]
    fn the_layout_is_fixed() {
        assert_eq!(std::mem::size_of::<ArmStateMsg>(), 8 + 8 + 4 + 4 + 7 * 8 * 2 + 6 * 8);
        assert_eq!(std::mem::size_of::<JointCommandMsg>(), 8 * 3 + 4 + 4 + 7 * 8);
    }
}
