//! The local zero-copy path: iceoryx2 publish–subscribe between the servo loop and processes
//! on its host. This first part carries an arm driver's measurements to the servo side and its
//! torque commands back ([`DriverLink`] on the servo side, [`DriverEnd`] in the driver), under
//! an iceoryx2 configuration of its own (root path and prefix, [`ShmConfig`]) so that servers
//! — and tests — on one host do not meet each other's services.
//!
//! Everything read from shared memory is validated like a datagram: an invalid message is
//! counted and dropped, never used.

use anyhow::{anyhow, Context};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use teleop_protocol::shm::{ArmStateMsg, JointCommandMsg};

/// Where the iceoryx2 files of one server live.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShmConfig {
    /// Directory of iceoryx2's management files.
    pub root: std::path::PathBuf,
    /// Prefix of every shared-memory object and file (one per server instance).
    pub prefix: String,
}

impl ShmConfig {
    fn iceoryx(&self) -> anyhow::Result<Config> {
        let mut c = Config::default();
        let root = self.root.to_str().context("the iceoryx2 root path must be UTF-8")?;
        let root = if root.ends_with('/') { root.to_string() } else { format!("{root}/") };
        c.global.set_root_path(&Path::new(root.as_bytes()).map_err(|e| anyhow!("iceoryx2 root path {root}: {e:?}"))?);
        c.global.prefix =
            FileName::new(self.prefix.as_bytes()).map_err(|e| anyhow!("iceoryx2 prefix {:?}: {e:?}", self.prefix))?;
        Ok(c)
    }

    /// A node of this configuration, named for logs and liveness checks.
    pub fn node(&self, name: &str) -> anyhow::Result<Node<ipc::Service>> {
        std::fs::create_dir_all(&self.root).with_context(|| format!("cannot create {}", self.root.display()))?;
        let name = NodeName::new(name).map_err(|e| anyhow!("node name {name:?}: {e:?}"))?;
        NodeBuilder::new()
            .config(&self.iceoryx()?)
            .name(&name)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("cannot create the iceoryx2 node: {e:?}"))
    }
}

fn service_name(session: &str, what: &str) -> anyhow::Result<ServiceName> {
    let s = format!("teleop/{session}/arm/{what}");
    ServiceName::new(&s).map_err(|e| anyhow!("service name {s:?}: {e:?}"))
}

fn pubsub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &ServiceName,
) -> anyhow::Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>> {
    node.service_builder(name)
        .publish_subscribe::<T>()
        // The newest sample is what counts; a slow reader loses old ones, never blocks a writer.
        .enable_safe_overflow(true)
        .subscriber_max_buffer_size(4)
        .history_size(1)
        .open_or_create()
        .map_err(|e| anyhow!("cannot open the iceoryx2 service {name:?}: {e:?}"))
}

/// The servo side of one session's arm driver.
pub struct DriverLink {
    state: Subscriber<ipc::Service, ArmStateMsg, ()>,
    command: Publisher<ipc::Service, JointCommandMsg, ()>,
    /// Driver messages refused by validation.
    pub invalid: u64,
    /// Driver messages superseded by a newer one before the servo loop read them.
    pub superseded: u64,
}

impl DriverLink {
    pub fn open(node: &Node<ipc::Service>, session: &str) -> anyhow::Result<Self> {
        let state = pubsub::<ArmStateMsg>(node, &service_name(session, "state")?)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("cannot subscribe to the driver's state: {e:?}"))?;
        let command = pubsub::<JointCommandMsg>(node, &service_name(session, "command")?)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("cannot publish commands to the driver: {e:?}"))?;
        Ok(Self { state, command, invalid: 0, superseded: 0 })
    }

    /// The newest valid measurement waiting, if any (never blocks).
    pub fn newest(&mut self) -> Option<ArmStateMsg> {
        let mut newest: Option<ArmStateMsg> = None;
        while let Ok(Some(sample)) = self.state.receive() {
            let m = *sample.payload();
            if m.validate().is_err() {
                self.invalid += 1;
                continue;
            }
            if newest.replace(m).is_some() {
                self.superseded += 1;
            }
        }
        newest
    }

    pub fn send(&self, cmd: JointCommandMsg) -> anyhow::Result<()> {
        self.command.send_copy(cmd).map(|_| ()).map_err(|e| anyhow!("cannot send the command: {e:?}"))
    }
}

/// The driver's side: publishes measurements, takes commands.
pub struct DriverEnd {
    state: Publisher<ipc::Service, ArmStateMsg, ()>,
    command: Subscriber<ipc::Service, JointCommandMsg, ()>,
    pub invalid: u64,
}

impl DriverEnd {
    pub fn open(node: &Node<ipc::Service>, session: &str) -> anyhow::Result<Self> {
        let state = pubsub::<ArmStateMsg>(node, &service_name(session, "state")?)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow!("cannot publish the state: {e:?}"))?;
        let command = pubsub::<JointCommandMsg>(node, &service_name(session, "command")?)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow!("cannot subscribe to commands: {e:?}"))?;
        Ok(Self { state, command, invalid: 0 })
    }

    pub fn publish(&self, m: ArmStateMsg) -> anyhow::Result<()> {
        self.state.send_copy(m).map(|_| ()).map_err(|e| anyhow!("cannot publish: {e:?}"))
    }

    /// The newest valid command waiting, if any.
    pub fn newest_command(&mut self) -> Option<JointCommandMsg> {
        let mut newest = None;
        while let Ok(Some(sample)) = self.command.receive() {
            let c = *sample.payload();
            if c.validate().is_ok() {
                newest = Some(c);
            } else {
                self.invalid += 1;
            }
        }
        newest
    }
}
