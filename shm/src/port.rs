//! Blackboard ports of the local path: an [`Inlet`] reads the newest value another process
//! wrote (skipping what it already saw, validating the rest), an [`Outlet`] publishes the
//! newest value. Both are a few atomic operations on a mapped segment — what the servo thread
//! may call. The process side ([`DriverEnd`], [`DeviceEnd`]) creates the services; the servo
//! side ([`DriverPort`], [`DevicePort`]) opens them.

use super::{service_name, Ipc, Role};
use super::{Result, ShmError};
use iceoryx2::port::reader::EntryHandle;
use iceoryx2::port::writer::EntryHandleMut;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::blackboard::{BlackboardCreateError, BlackboardOpenError};
use teleop_protocol::shm::{ArmStateMsg, DeviceForceMsg, DeviceStateMsg, JointCommandMsg};
use teleop_protocol::DecodeError;

/// A message of the local path: plain data with a sequence number (0: nothing written yet) and
/// field-by-field validation.
pub trait ShmMsg: Copy + core::fmt::Debug + ZeroCopySend + Send + 'static {
    fn seq(&self) -> u64;
    fn validate(&self) -> Result<(), DecodeError>;
    /// The value a blackboard starts with (`seq` 0).
    fn empty() -> Self;
}

macro_rules! shm_msg {
    ($t:ty, $empty:expr) => {
        impl ShmMsg for $t {
            fn seq(&self) -> u64 {
                self.seq
            }
            fn validate(&self) -> Result<(), DecodeError> {
                <$t>::validate(self)
            }
            fn empty() -> Self {
                $empty
            }
        }
    };
}

shm_msg!(ArmStateMsg, ArmStateMsg { joints: 0, ..ArmStateMsg::at(0, 0, &[]) });
shm_msg!(JointCommandMsg, JointCommandMsg { seq: 0, stamp_ns: 0, echo_seq: 0, joints: 0, safe: 0, tau: [0.0; 7] });
shm_msg!(
    DeviceStateMsg,
    DeviceStateMsg { dim: 0, has_f_h: 0, buttons: 0, ..DeviceStateMsg::planar(0, 0, [0.0; 2], [0.0; 2], [0.0; 2]) }
);
shm_msg!(DeviceForceMsg, DeviceForceMsg { seq: 0, stamp_ns: 0, echo_seq: 0, dim: 0, safe: 0, force: [0.0; 6] });

/// The one key of every blackboard here.
const KEY: u64 = 0;

/// Reads the newest value of one blackboard entry.
pub struct Inlet<T: ShmMsg> {
    entry: EntryHandle<Ipc, u64, T>,
    last_seq: u64,
    /// Values refused by validation (each counted once).
    pub invalid: u64,
    /// Values whose `seq` went backwards (dropped).
    pub stale: u64,
    /// Values read that were new and valid.
    pub fresh: u64,
}

impl<T: ShmMsg> Inlet<T> {
    /// The newest value if it is new since the last call and valid; None if nothing new
    /// arrived (the caller holds the last one and counts it). A value whose `seq` went
    /// backwards is dropped and counted, and becomes the base the next is compared with (a
    /// writer that restarted its count). Never blocks, never allocates; a writer that updates
    /// without pause can make the read retry (iceoryx2's cell is lock-free, not wait-free):
    /// local processes are trusted not to.
    pub fn read(&mut self) -> Option<T> {
        let v = *self.entry.get();
        let seq = v.seq();
        if seq == 0 || seq == self.last_seq {
            return None;
        }
        if seq < self.last_seq {
            self.stale += 1;
            self.last_seq = seq;
            return None;
        }
        self.last_seq = seq;
        if v.validate().is_err() {
            self.invalid += 1;
            return None;
        }
        self.fresh += 1;
        Some(v)
    }

    /// The `seq` of the newest value seen.
    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }
}

/// Writes the newest value of one blackboard entry.
pub struct Outlet<T: ShmMsg> {
    entry: EntryHandleMut<Ipc, u64, T>,
}

impl<T: ShmMsg> Outlet<T> {
    /// Never blocks, never allocates.
    pub fn write(&self, v: T) {
        self.entry.update_with_copy(v);
    }
}

/// Why a process could not create its services.
#[derive(Debug)]
pub enum EndError {
    /// They exist already: a previous instance's are still held (by a server that has not yet
    /// noticed its death, or by a second instance of this process). Retry.
    Busy,
    Other(ShmError),
}

impl std::fmt::Display for EndError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndError::Busy => write!(f, "the services exist already (another instance, or a dead one not yet reaped)"),
            EndError::Other(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for EndError {}

fn create<T: ShmMsg>(
    node: &Node<Ipc>,
    name: &ServiceName,
) -> Result<iceoryx2::service::port_factory::blackboard::PortFactory<Ipc, u64>, EndError> {
    node.service_builder(name).blackboard_creator::<u64>().add::<T>(KEY, T::empty()).create().map_err(|e| match e {
        BlackboardCreateError::AlreadyExists | BlackboardCreateError::IsBeingCreatedByAnotherInstance => EndError::Busy,
        e => EndError::Other(ShmError::new(format!("cannot create the blackboard {name:?}"), e)),
    })
}

fn open(
    node: &Node<Ipc>,
    name: &ServiceName,
) -> Result<Option<iceoryx2::service::port_factory::blackboard::PortFactory<Ipc, u64>>> {
    match node.service_builder(name).blackboard_opener::<u64>().open() {
        Ok(f) => Ok(Some(f)),
        Err(BlackboardOpenError::DoesNotExist) => Ok(None),
        Err(e) => Err(ShmError::new(format!("cannot open the blackboard {name:?}"), e)),
    }
}

fn inlet<T: ShmMsg>(f: &iceoryx2::service::port_factory::blackboard::PortFactory<Ipc, u64>) -> Result<Inlet<T>> {
    let reader = f.reader_builder().create().map_err(|e| ShmError::new("cannot create a blackboard reader", e))?;
    let entry = reader.entry::<T>(&KEY).map_err(|e| ShmError::new("the blackboard has no entry of this type", e))?;
    // What is there already was written before we looked: not new (a stalled writer's last
    // value must not pass for a fresh one on a re-attach).
    let last_seq = entry.get().seq();
    Ok(Inlet { entry, last_seq, invalid: 0, stale: 0, fresh: 0 })
}

fn outlet<T: ShmMsg>(f: &iceoryx2::service::port_factory::blackboard::PortFactory<Ipc, u64>) -> Result<Outlet<T>> {
    let writer = f.writer_builder().create().map_err(|e| ShmError::new("cannot create a blackboard writer", e))?;
    let entry = writer.entry::<T>(&KEY).map_err(|e| ShmError::new("cannot write the blackboard's entry", e))?;
    Ok(Outlet { entry })
}

/// A process's two blackboards: what it measures (`up`) and what it is told (`down`).
fn end<Up: ShmMsg, Down: ShmMsg>(
    node: &Node<Ipc>,
    role: Role,
    name: &str,
    up: &str,
    down: &str,
) -> Result<(Outlet<Up>, Inlet<Down>), EndError> {
    let other = EndError::Other;
    let up_f = create::<Up>(node, &service_name(role, name, up).map_err(other)?)?;
    let down_f = create::<Down>(node, &service_name(role, name, down).map_err(other)?)?;
    Ok((outlet(&up_f).map_err(other)?, inlet(&down_f).map_err(other)?))
}

/// The servo side of a process's blackboards, or None if the process has not created them.
fn port<Up: ShmMsg, Down: ShmMsg>(
    node: &Node<Ipc>,
    role: Role,
    name: &str,
    up: &str,
    down: &str,
) -> Result<Option<(Inlet<Up>, Outlet<Down>)>> {
    let Some(up_f) = open(node, &service_name(role, name, up)?)? else { return Ok(None) };
    let Some(down_f) = open(node, &service_name(role, name, down)?)? else { return Ok(None) };
    Ok(Some((inlet(&up_f)?, outlet(&down_f)?)))
}

/// An arm driver's side: publishes measurements, takes torque commands.
pub struct DriverEnd {
    pub state: Outlet<ArmStateMsg>,
    pub command: Inlet<JointCommandMsg>,
    /// Named [`Role::node_name`]: how the server tells this process alive or dead.
    _node: Node<Ipc>,
}

impl DriverEnd {
    /// Creates the node and the services of the driver `name` (`teleop/arm/<name>/state` and
    /// `…/command`) under `cfg`.
    pub fn create(cfg: &super::ShmConfig, name: &str) -> Result<Self, EndError> {
        let node = cfg.node(&Role::Driver.node_name(name)).map_err(EndError::Other)?;
        let (state, command) = end(&node, Role::Driver, name, "state", "command")?;
        Ok(Self { state, command, _node: node })
    }
}

/// The servo side of an arm driver.
pub struct DriverPort {
    pub state: Inlet<ArmStateMsg>,
    pub command: Outlet<JointCommandMsg>,
}

impl DriverPort {
    /// Opens the driver `name`'s services; None while the driver has not created them.
    pub fn open(node: &Node<Ipc>, name: &str) -> Result<Option<Self>> {
        Ok(port(node, Role::Driver, name, "state", "command")?.map(|(state, command)| Self { state, command }))
    }
}

/// A local haptic device's side: publishes the handle's state, takes the force to render.
pub struct DeviceEnd {
    pub state: Outlet<DeviceStateMsg>,
    pub force: Inlet<DeviceForceMsg>,
    _node: Node<Ipc>,
}

impl DeviceEnd {
    /// Creates the node and the services of the device `name` (`teleop/device/<name>/state`
    /// and `…/force`) under `cfg`.
    pub fn create(cfg: &super::ShmConfig, name: &str) -> Result<Self, EndError> {
        let node = cfg.node(&Role::Device.node_name(name)).map_err(EndError::Other)?;
        let (state, force) = end(&node, Role::Device, name, "state", "force")?;
        Ok(Self { state, force, _node: node })
    }
}

/// The servo side of a local haptic device.
pub struct DevicePort {
    pub state: Inlet<DeviceStateMsg>,
    pub force: Outlet<DeviceForceMsg>,
}

impl DevicePort {
    /// Opens the device `name`'s services; None while the device has not created them. Any
    /// process may: the server's supervisor for a local device, or a client for a device on
    /// its own host.
    ///
    /// ```no_run
    /// # fn main() -> Result<(), teleop_shm::ShmError> {
    /// let node = teleop_shm::ShmConfig::default().node("client")?;
    /// if let Some(mut device) = teleop_shm::DevicePort::open(&node, "omega0")? {
    ///     let _newest = device.state.read();
    /// }
    /// # Ok(())
    /// # }
    /// ```
    pub fn open(node: &Node<Ipc>, name: &str) -> Result<Option<Self>> {
        Ok(port(node, Role::Device, name, "state", "force")?.map(|(state, force)| Self { state, force }))
    }
}
