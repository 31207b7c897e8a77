//! Payloads of the local zero-copy path: processes on the server's host (an arm driver, a
//! local haptic device, a monitor) exchange these with the servo loop through iceoryx2 shared
//! memory. `#[repr(C)]`, fixed-size and plain data, so that every process maps the same bytes;
//! like the datagrams, every field is validated on arrival (`validate`).
//!
//! `seq` 0 means "nothing written yet": a reader skips it without counting it invalid.

use crate::error::DecodeError;
use crate::stream::check_vec as check;
// With the `zero-copy` feature the payloads are iceoryx2's `ZeroCopySend`, for the processes
// that map them; without it (the pure core, a server without its local path) nothing of
// iceoryx2 is built.
#[cfg(feature = "zero-copy")]
use iceoryx2_bb_derive_macros::ZeroCopySend;
#[cfg(feature = "zero-copy")]
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Joints a shared-memory arm message carries (a seven-axis WAM).
pub const SHM_MAX_JOINTS: usize = 7;

/// An arm driver's measurement, once per driver tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("teleop::ArmStateMsg"))]
pub struct ArmStateMsg {
    /// +1 per message from this driver.
    pub seq: u64,
    /// When it measured: the host's CLOCK_MONOTONIC (ns), which the server shares and uses to
    /// carry the measurement forward to its tick; 0 if the driver cannot stamp on it.
    pub stamp_ns: u64,
    /// The [`JointCommandMsg::seq`] the driver was applying when it measured (0 before the
    /// first): the servo side's round trip to the driver.
    pub echo_seq: u64,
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
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("teleop::JointCommandMsg"))]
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
        let mut m = Self {
            seq,
            stamp_ns,
            echo_seq: 0,
            joints: q.len() as u32,
            has_f_e: 0,
            q: [0.0; 7],
            qd: [0.0; 7],
            f_e: [0.0; 6],
        };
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

/// Task-space coordinates a device message carries (a 6-DOF handle; planar sessions use 2).
pub const SHM_MAX_DIM: usize = 6;

/// A local haptic device's sample, once per device tick: the operator's handle.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("teleop::DeviceStateMsg"))]
pub struct DeviceStateMsg {
    pub seq: u64,
    /// When it sampled: the host's CLOCK_MONOTONIC (ns), or 0.
    pub stamp_ns: u64,
    /// The [`DeviceForceMsg::seq`] it was rendering (0 before the first).
    pub echo_seq: u64,
    /// Coordinates used, 1..=6.
    pub dim: u32,
    /// 1 when `f_h` is a force-sensor reading of the operator's hand, 0 otherwise.
    pub has_f_h: u32,
    /// The handle's buttons ([`device_buttons`]), the bits a master sample carries on the wire.
    pub buttons: u32,
    /// Must be 0. With `buttons` it keeps the numbers 8-byte aligned: the struct has no
    /// padding, so every byte another process writes is a field that is validated.
    pub reserved: u32,
    /// Handle position x_m (m), velocity ẋ_m (m/s) and the hand's force F_H (N).
    pub x: [f64; SHM_MAX_DIM],
    pub xd: [f64; SHM_MAX_DIM],
    pub f_h: [f64; SHM_MAX_DIM],
}

/// Bits of [`DeviceStateMsg::buttons`]; the rest must be 0.
pub mod device_buttons {
    /// The clutch is pressed.
    pub const CLUTCH: u32 = crate::stream::BUTTON_CLUTCH as u32;
    /// The dead-man switch is pressed: an operator holds the handle.
    pub const DEADMAN: u32 = crate::stream::BUTTON_DEADMAN as u32;
    pub const ALL: u32 = CLUTCH | DEADMAN;
}

/// The force the servo loop wants a local device to render, once per servo tick.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("teleop::DeviceForceMsg"))]
pub struct DeviceForceMsg {
    pub seq: u64,
    pub stamp_ns: u64,
    /// The device `seq` it was computed from (0 before the first).
    pub echo_seq: u64,
    pub dim: u32,
    /// 1 in the safe state (the force is ramping to zero), 0 otherwise.
    pub safe: u32,
    pub force: [f64; SHM_MAX_DIM],
}

fn dims(n: u32) -> Result<usize, DecodeError> {
    if (1..=SHM_MAX_DIM as u32).contains(&n) {
        Ok(n as usize)
    } else {
        Err(DecodeError::BadDimension(n.min(255) as u8))
    }
}

impl DeviceStateMsg {
    /// A sample of the first `x.len()` coordinates, held by an operator: the dead-man switch
    /// pressed, the clutch released (what a remote master sends by default).
    pub fn planar(seq: u64, stamp_ns: u64, x: [f64; 2], xd: [f64; 2], f_h: [f64; 2]) -> Self {
        let pad = |v: [f64; 2]| [v[0], v[1], 0.0, 0.0, 0.0, 0.0];
        Self {
            seq,
            stamp_ns,
            echo_seq: 0,
            dim: 2,
            has_f_h: 1,
            buttons: device_buttons::DEADMAN,
            reserved: 0,
            x: pad(x),
            xd: pad(xd),
            f_h: pad(f_h),
        }
    }

    pub fn validate(&self) -> Result<(), DecodeError> {
        let n = dims(self.dim)?;
        if self.has_f_h > 1 || self.buttons & !device_buttons::ALL != 0 || self.reserved != 0 {
            return Err(DecodeError::ReservedNotZero);
        }
        check("x", &self.x, n, crate::stream::MAX_POSITION)?;
        check("xd", &self.xd, n, crate::stream::MAX_VELOCITY)?;
        check("f_h", &self.f_h, if self.has_f_h == 1 { n } else { 0 }, crate::stream::MAX_FORCE)
    }
}

impl DeviceForceMsg {
    pub fn validate(&self) -> Result<(), DecodeError> {
        let n = dims(self.dim)?;
        if self.safe > 1 {
            return Err(DecodeError::ReservedNotZero);
        }
        check("force", &self.force, n, crate::stream::MAX_FORCE)
    }
}

/// Bits of [`SessionTickMsg::flags`].
pub mod tick_flags {
    pub const ASSIST: u32 = 1;
    /// The master sample was held (no new one this tick).
    pub const HELD: u32 = 2;
    pub const WATCHDOG: u32 = 4;
    pub const SAFE_STATE: u32 = 8;
    /// The slave measurement was held (an arm driver's sample missed this tick).
    pub const SLAVE_HELD: u32 = 16;
    /// The session's slave is an arm driver.
    pub const DRIVER: u32 = 32;
    /// The session's master is a local device.
    pub const DEVICE: u32 = 64;
    pub const ALL: u32 = 127;
}

/// One servo tick of a teleoperation session, for local observers (a monitor, an extra
/// recorder); published off the servo thread, so a slow observer cannot disturb the loop.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("teleop::SessionTickMsg"))]
pub struct SessionTickMsg {
    pub session: u64,
    /// Session tick and time (s).
    pub k: u64,
    pub t: f64,
    /// The newest master and slave sequence numbers used.
    pub master_seq: u64,
    pub slave_seq: u64,
    pub flags: u32,
    pub reserved: u32,
    pub x_m: [f64; 2],
    pub xd_m: [f64; 2],
    pub f_h: [f64; 2],
    pub x_s: [f64; 2],
    pub xd_s: [f64; 2],
    pub f_e: [f64; 2],
    /// The force rendered on the master, and the slave's joint torques.
    pub force: [f64; 2],
    pub tau_s: [f64; 2],
    pub e11: [f64; 2],
    pub e12: [f64; 2],
    pub passivity: f64,
}

impl SessionTickMsg {
    pub fn validate(&self) -> Result<(), DecodeError> {
        use crate::stream::{MAX_ENERGY, MAX_FORCE, MAX_POSITION, MAX_VELOCITY};
        if self.flags & !tick_flags::ALL != 0 || self.reserved != 0 {
            return Err(DecodeError::ReservedNotZero);
        }
        check("t", &[self.t], 1, 1e9)?;
        for (name, v, limit) in [
            ("x_m", &self.x_m, MAX_POSITION),
            ("xd_m", &self.xd_m, MAX_VELOCITY),
            ("f_h", &self.f_h, MAX_FORCE),
            ("x_s", &self.x_s, MAX_POSITION),
            ("xd_s", &self.xd_s, MAX_VELOCITY),
            ("f_e", &self.f_e, MAX_FORCE),
            ("force", &self.force, MAX_FORCE),
            ("tau_s", &self.tau_s, MAX_FORCE),
            ("e11", &self.e11, MAX_POSITION),
            ("e12", &self.e12, MAX_POSITION),
        ] {
            check(name, v, 2, limit)?;
        }
        check("passivity", &[self.passivity], 1, MAX_ENERGY)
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
    fn device_messages_are_validated_field_by_field() {
        let ok = DeviceStateMsg::planar(1, 2, [0.4, -0.1], [0.0, 0.1], [1.0, 0.0]);
        assert_eq!(ok.validate(), Ok(()));
        assert_eq!(DeviceStateMsg { dim: 7, ..ok }.validate(), Err(DecodeError::BadDimension(7)));
        let mut far = ok;
        far.x[0] = 1e3;
        assert!(matches!(far.validate(), Err(DecodeError::OutOfRange { field: "x", .. })));
        let mut stray = ok;
        stray.xd[2] = 0.5;
        assert_eq!(stray.validate(), Err(DecodeError::UnusedNotZero { field: "xd", index: 2 }));
        assert_eq!(
            DeviceStateMsg { has_f_h: 0, ..ok }.validate(),
            Err(DecodeError::UnusedNotZero { field: "f_h", index: 0 }),
            "a hand force without has_f_h"
        );
        assert_eq!(ok.buttons, device_buttons::DEADMAN, "planar: an operator present, the clutch released");
        assert_eq!(DeviceStateMsg { buttons: device_buttons::ALL, ..ok }.validate(), Ok(()));
        assert_eq!(DeviceStateMsg { buttons: 4, ..ok }.validate(), Err(DecodeError::ReservedNotZero), "unknown");
        assert_eq!(DeviceStateMsg { reserved: 1, ..ok }.validate(), Err(DecodeError::ReservedNotZero));
        let f =
            DeviceForceMsg { seq: 1, stamp_ns: 0, echo_seq: 1, dim: 2, safe: 0, force: [1.0, 2.0, 0.0, 0.0, 0.0, 0.0] };
        assert_eq!(f.validate(), Ok(()));
        let mut nan = f;
        nan.force[1] = f64::INFINITY;
        assert_eq!(nan.validate(), Err(DecodeError::NonFinite { field: "force", index: 1 }));
    }

    #[test]
    fn tick_messages_refuse_unknown_flags_and_bad_numbers() {
        let ok = SessionTickMsg {
            session: 1,
            k: 2,
            t: 0.002,
            master_seq: 3,
            slave_seq: 0,
            flags: tick_flags::ASSIST | tick_flags::DEVICE,
            reserved: 0,
            x_m: [0.4, -0.1],
            xd_m: [0.0; 2],
            f_h: [0.0; 2],
            x_s: [0.4, -0.1],
            xd_s: [0.0; 2],
            f_e: [0.0; 2],
            force: [0.0; 2],
            tau_s: [0.0; 2],
            e11: [0.0; 2],
            e12: [0.0; 2],
            passivity: 0.0,
        };
        assert_eq!(ok.validate(), Ok(()));
        assert_eq!(SessionTickMsg { flags: 128, ..ok }.validate(), Err(DecodeError::ReservedNotZero));
        assert_eq!(
            SessionTickMsg { passivity: f64::NAN, ..ok }.validate(),
            Err(DecodeError::NonFinite { field: "passivity", index: 0 })
        );
    }

    /// A message made of arbitrary bytes: every field is a u32, u64 or f64 and there is no
    /// padding (`the_layout_is_fixed`), so every bit pattern is a value.
    fn from_bytes<T: Copy>(bytes: &[u8]) -> T {
        assert!(bytes.len() >= std::mem::size_of::<T>());
        // SAFETY: plain-data T (see above); unaligned read within `bytes`.
        unsafe { std::ptr::read_unaligned(bytes.as_ptr() as *const T) }
    }

    proptest::proptest! {
        /// What another process writes into a blackboard can be any bit pattern: validation
        /// refuses or accepts it, never panics, and accepts only finite numbers.
        #[test]
        fn any_bytes_validate_without_panicking(bytes in proptest::collection::vec(proptest::prelude::any::<u8>(), 256)) {
            let arm: ArmStateMsg = from_bytes(&bytes);
            if arm.validate().is_ok() {
                proptest::prop_assert!(arm.q.iter().chain(&arm.qd).chain(&arm.f_e).all(|v| v.is_finite()));
            }
            let _ = from_bytes::<JointCommandMsg>(&bytes).validate();
            let dev: DeviceStateMsg = from_bytes(&bytes);
            if dev.validate().is_ok() {
                proptest::prop_assert!(dev.x.iter().chain(&dev.xd).chain(&dev.f_h).all(|v| v.is_finite()));
                proptest::prop_assert!(dev.buttons & !device_buttons::ALL == 0 && dev.reserved == 0);
            }
            let _ = from_bytes::<DeviceForceMsg>(&bytes).validate();
            let _ = from_bytes::<SessionTickMsg>(&bytes).validate();
        }
    }

    #[test]
    fn the_layout_is_fixed() {
        assert_eq!(std::mem::size_of::<ArmStateMsg>(), 8 * 3 + 4 + 4 + 7 * 8 * 2 + 6 * 8);
        assert_eq!(std::mem::size_of::<DeviceStateMsg>(), 8 * 3 + 4 * 4 + 6 * 8 * 3);
        assert_eq!(std::mem::offset_of!(DeviceStateMsg, buttons), 32);
        assert_eq!(std::mem::offset_of!(DeviceStateMsg, reserved), 36);
        assert_eq!(std::mem::offset_of!(DeviceStateMsg, x), 40);
        assert_eq!(std::mem::size_of::<DeviceForceMsg>(), 8 * 3 + 4 + 4 + 6 * 8);
        assert_eq!(std::mem::size_of::<SessionTickMsg>(), 8 * 5 + 4 + 4 + 10 * 16 + 8);
        assert_eq!(std::mem::size_of::<JointCommandMsg>(), 8 * 3 + 4 + 4 + 7 * 8);
    }
}
