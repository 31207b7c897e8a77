//! The local zero-copy path: iceoryx2 shared memory between a servo loop and processes on its
//! host — arm drivers ([`DriverEnd`] in the driver, [`DriverPort`] on the servo side), haptic
//! devices ([`DeviceEnd`], [`DevicePort`]) and local observers ([`TickObserver`]) — and the
//! simulators of a driver and a device ([`sim`]).
//!
//! **Who uses what.** A device or driver process owns its hardware, so it creates its two
//! blackboards: its measurements and the commands it takes ([`DeviceEnd::create`],
//! [`DriverEnd::create`]). The servo side opens them when a session wants them
//! ([`DevicePort::open`], [`DriverPort::open`]) from a node of its own under the same
//! configuration: the server's servo loop for its arm drivers and its local devices, or the
//! client for a haptic device on the client's host. Every process of one host's path uses the
//! same [`ShmConfig`] (iceoryx2 root path and prefix). The simulators ([`sim`]) are the process
//! side: `teleop-server driver-sim` and `device-sim`, and `teleop-client device-sim` for a
//! client host.
//!
//! **Why blackboards for the servo path.** The servo thread reads and writes these ports itself,
//! so they must cost it no allocation, no lock and no system call. iceoryx2 0.10's
//! publish–subscribe allocates once per message sent (a reference-counted state per loaned
//! sample), and a subscriber maps a new publisher's data segment inside `receive()`. A
//! blackboard entry is one lock-free single-producer cell in a segment mapped when the port is
//! opened: `update_with_copy` and `get` are a few atomic operations and a copy
//! (`tests/noalloc.rs` counts them). Its semantics are also the servo loop's: the newest value
//! counts, a slow reader never blocks a writer, and a value that was not renewed is visible as
//! such (its `seq` did not advance), which is how a late or dead driver is noticed.
//!
//! **Dead writers.** A writer that dies leaves its entry's producer claimed, so a dead driver's
//! blackboards are not reused: the servo side detaches from them, removes the dead node's
//! resources ([`ShmConfig::reap_dead_nodes`], iceoryx2 node liveness), and the restarted driver
//! creates them afresh (the server's supervisor re-attaches it).
//!
//! **Observers.** Every tick of a session is published (off the servo thread, by the sender)
//! on a publish–subscribe service with an event, so a monitor or an extra recorder can block
//! in a WaitSet until ticks arrive; a slow one loses old ticks and never disturbs the loop.
//!
//! Everything read from shared memory is validated like a datagram: an invalid message is
//! counted and dropped, never used.
//!
//! **Features.** `ipc` (default) is the path itself. Without it the crate is only
//! [`ShmConfig`] and [`MAX_ROOT_AND_PREFIX`], plain data and no iceoryx2: what a server built
//! without its local path still needs to take and check the setting.

mod config;
#[cfg(feature = "ipc")]
mod node;
#[cfg(feature = "ipc")]
mod observe;
#[cfg(feature = "ipc")]
mod port;
#[cfg(feature = "ipc")]
pub mod sim;

pub use config::{ShmConfig, MAX_ROOT_AND_PREFIX};
#[cfg(feature = "ipc")]
pub use node::{monotonic_ns, Ipc, Result, ShmError};
/// A process's iceoryx2 node under a [`ShmConfig`] (what [`ShmConfig::node`] makes).
#[cfg(feature = "ipc")]
pub type ShmNode = iceoryx2::node::Node<Ipc>;
#[cfg(feature = "ipc")]
pub use observe::{TickObserver, TickPublisher};
#[cfg(feature = "ipc")]
pub use port::{DeviceEnd, DevicePort, DriverEnd, DriverPort, EndError, Inlet, Outlet, ShmMsg};
#[cfg(feature = "ipc")]
pub use teleop_core::names::{check_name, Role};

#[cfg(feature = "ipc")]
use node::service_name;
