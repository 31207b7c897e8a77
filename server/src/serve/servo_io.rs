//! The servo thread's shared-memory ports: a session's arm driver and local haptic device, on
//! blackboards ([`crate::shm`]) that the servo thread reads and writes itself — a few atomic
//! operations, no system call. Ports arrive and leave like sessions, boxed, through the command
//! queue and the graveyard.
//!
//! Without the `shm` feature there are no ports: [`Port`] has no values, [`LocalIo`] reads
//! nothing and writes nowhere, and the servo loop is the same code.

use super::servo::Slot;
use teleop_core::remote::{MasterInput, RemoteTick, SlaveMeasurement};
#[cfg(feature = "shm")]
use teleop_protocol::shm::device_buttons;

#[cfg(feature = "shm")]
pub use with_shm::*;
#[cfg(not(feature = "shm"))]
pub use without_shm::*;

#[cfg(feature = "shm")]
mod with_shm {
    use super::*;
    use crate::shm::{DevicePort, DriverPort};
    use nalgebra::Vector2;
    use std::sync::atomic::{AtomicU64, Ordering};
    use teleop_protocol::shm::{DeviceForceMsg, JointCommandMsg};

    /// A shared-memory port of a slot.
    pub enum Port {
        Driver(DriverPort),
        Device(DevicePort),
    }

    impl Port {
        pub fn is_driver(&self) -> bool {
            matches!(self, Port::Driver(_))
        }
    }

    /// The shared-memory ports of one slot, and what it sent them.
    #[derive(Default)]
    pub struct LocalIo {
        pub(in crate::serve) driver: Option<Box<Port>>,
        pub(in crate::serve) device: Option<Box<Port>>,
        seq_out: u64,
    }

    impl LocalIo {
        fn driver(&mut self) -> Option<&mut DriverPort> {
            match self.driver.as_deref_mut() {
                Some(Port::Driver(d)) => Some(d),
                _ => None,
            }
        }

        fn device(&mut self) -> Option<&mut DevicePort> {
            match self.device.as_deref_mut() {
                Some(Port::Device(d)) => Some(d),
                _ => None,
            }
        }

        /// The device's newest sample, if a device is attached (`Some(None)`: attached, nothing
        /// new or nothing valid); `None` without a device, when the network's sample counts.
        pub fn read_master(&mut self, slot: &Slot) -> Option<Option<MasterInput>> {
            self.device().map(|dev| read_device(dev, slot))
        }

        /// The driver's newest measurement carried to `now_ns`, if a driver is attached.
        pub fn read_slave(&mut self, slot: &Slot, now_ns: u64) -> Option<SlaveMeasurement> {
            self.driver().and_then(|d| read_driver(d, slot, now_ns))
        }

        /// This tick's outputs to the slot's device and driver.
        pub fn write(&mut self, t: &RemoteTick, stamp_ns: u64) {
            self.seq_out += 1;
            let seq = self.seq_out;
            if let Some(dev) = self.device() {
                let echo_seq = dev.state.last_seq();
                let mut force = [0.0; 6];
                force[..2].copy_from_slice(&t.force);
                dev.force.write(DeviceForceMsg { seq, stamp_ns, echo_seq, dim: 2, safe: t.safe_state as u32, force });
            }
            if let Some(d) = self.driver() {
                let mut tau = [0.0; 7];
                tau[..2].copy_from_slice(&t.tau_s);
                let echo_seq = d.state.last_seq();
                d.command.write(JointCommandMsg { seq, stamp_ns, echo_seq, joints: 2, safe: t.holding as u32, tau });
            }
        }
    }

    /// The newest new value of an inlet whose message `fits` this session; refusals (invalid,
    /// stale, or not fitting) are counted on the slot, fresh values too.
    fn take<T: crate::shm::ShmMsg>(
        inlet: &mut crate::shm::Inlet<T>,
        slot: &Slot,
        fresh: &AtomicU64,
        fits: impl Fn(&T) -> bool,
    ) -> Option<T> {
        let before = inlet.invalid + inlet.stale;
        let m = inlet.read();
        let refused = inlet.invalid + inlet.stale != before || m.as_ref().is_some_and(|m| !fits(m));
        if refused {
            slot.shm_invalid.fetch_add(1, Ordering::Relaxed);
            return None;
        }
        fresh.fetch_add(u64::from(m.is_some()), Ordering::Relaxed);
        m
    }

    /// The device's newest sample as a master input (a device of another dimension cannot be
    /// this planar session's master).
    fn read_device(dev: &mut DevicePort, slot: &Slot) -> Option<MasterInput> {
        let m = take(&mut dev.state, slot, &slot.device_fresh, |m| m.dim == 2)?;
        let v = |a: [f64; 6]| Vector2::new(a[0], a[1]);
        Some(MasterInput {
            seq: m.seq,
            x: v(m.x),
            xd: v(m.xd),
            f_h: v(m.f_h),
            report: Default::default(),
            buttons: teleop_core::buttons::Buttons {
                clutch: m.buttons & device_buttons::CLUTCH != 0,
                deadman: m.buttons & device_buttons::DEADMAN != 0,
            },
            renders_force: true,
        })
    }

    /// Oldest measurement age that is carried forward to the tick (older ones are used as they
    /// are: the driver's clock is not this host's, or the value is stale anyway).
    const MAX_CARRIED_AGE_NS: u64 = 50_000_000;

    /// The driver's newest measurement, of a two-joint arm, carried forward from its stamp (the
    /// host's CLOCK_MONOTONIC) to this tick's start `now_ns`.
    fn read_driver(d: &mut DriverPort, slot: &Slot, now_ns: u64) -> Option<SlaveMeasurement> {
        // Faster than any arm moves: a bad sensor or a bad driver, refused rather than fail
        // the session as diverged.
        let sane = |m: &teleop_protocol::shm::ArmStateMsg| {
            m.joints == 2 && m.qd[..2].iter().all(|v| v.abs() <= teleop_core::sim::session::RUNAWAY_JOINT_SPEED)
        };
        let m = take(&mut d.state, slot, &slot.driver_fresh, sane)?;
        let f_e = (m.has_f_e == 1).then(|| Vector2::new(m.f_e[0], m.f_e[1]));
        let measured =
            SlaveMeasurement { seq: m.seq, q: Vector2::new(m.q[0], m.q[1]), qd: Vector2::new(m.qd[0], m.qd[1]), f_e };
        let age = now_ns.checked_sub(m.stamp_ns).filter(|&a| m.stamp_ns != 0 && a <= MAX_CARRIED_AGE_NS).unwrap_or(0);
        Some(measured.at_age(age as f64 * 1e-9))
    }
}

#[cfg(not(feature = "shm"))]
mod without_shm {
    use super::*;

    /// No port exists without the local path.
    pub enum Port {}

    impl Port {
        pub fn is_driver(&self) -> bool {
            match *self {}
        }
    }

    /// A slot's ports: none.
    #[derive(Default)]
    pub struct LocalIo {
        pub(in crate::serve) driver: Option<Box<Port>>,
        pub(in crate::serve) device: Option<Box<Port>>,
    }

    impl LocalIo {
        pub fn read_master(&mut self, _: &Slot) -> Option<Option<MasterInput>> {
            None
        }

        pub fn read_slave(&mut self, _: &Slot, _: u64) -> Option<SlaveMeasurement> {
            None
        }

        pub fn write(&mut self, _: &RemoteTick, _: u64) {}
    }
}
