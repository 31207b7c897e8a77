//! The network shell's side of the local zero-copy path: the tick publishers local observers
//! subscribe to, and the supervisor thread that attaches the ports of the drivers and devices
//! sessions use ([`super::local::Supervisor`]). Without the `shm` feature it is empty: no
//! session can name a local driver or device (the control plane refuses them, since the
//! configuration then offers no local path), and nothing is published.

use super::servo::Shared;
use std::sync::Arc;
use teleop_core::names::Claim;
use teleop_core::remote::RemoteTick;

/// A port a session wants: the supervisor attaches it when its process is up.
#[derive(Clone, Debug)]
#[cfg_attr(not(feature = "shm"), allow(dead_code))]
pub struct Wanted {
    pub slot: usize,
    /// The slot's generation while the session was in it: a port opened for it is refused by
    /// the servo thread if the slot has moved on by the time it arrives.
    pub generation: u64,
    pub claim: Claim,
}

/// A session's ticks for local observers.
#[cfg(feature = "shm")]
pub struct Ticks(crate::shm::TickPublisher);
#[cfg(not(feature = "shm"))]
pub struct Ticks(std::convert::Infallible);

/// The server's node on the local path, if the path is on.
#[derive(Default)]
pub struct LocalPath {
    #[cfg(feature = "shm")]
    node: Option<iceoryx2::prelude::Node<crate::shm::Ipc>>,
}

impl LocalPath {
    /// The path of `config.local`, if there is one.
    pub fn open(config: &super::ServerConfig) -> std::io::Result<Self> {
        #[cfg(feature = "shm")]
        {
            let node = match &config.local {
                None => None,
                Some(l) => Some(l.shm.node("teleop-server-tx").map_err(std::io::Error::other)?),
            };
            Ok(Self { node })
        }
        #[cfg(not(feature = "shm"))]
        {
            let _ = config;
            Ok(Self {})
        }
    }

    /// A publisher of session `id`'s ticks for local observers, if the path is on (a failure
    /// costs only the local observers, and is logged).
    pub fn ticks(&self, id: u64) -> Option<Ticks> {
        #[cfg(feature = "shm")]
        {
            let node = self.node.as_ref()?;
            crate::shm::TickPublisher::new(node, id)
                .inspect_err(|e| tracing::warn!(session = %format_args!("{id:016x}"), "no local observers: {e:#}"))
                .ok()
                .map(Ticks)
        }
        #[cfg(not(feature = "shm"))]
        {
            let _ = id;
            None
        }
    }
}

impl Ticks {
    /// Publishes a teleoperation tick of session `id`, which uses the local `claims`.
    pub fn send(&mut self, id: u64, t: &RemoteTick, claims: &[Claim]) {
        #[cfg(feature = "shm")]
        self.0.send(super::samples::tick_msg(id, t, claims));
        #[cfg(not(feature = "shm"))]
        {
            let _ = (id, t, claims);
            match self.0 {}
        }
    }

    /// Wakes the local observers after a batch.
    pub fn notify(&mut self) {
        #[cfg(feature = "shm")]
        self.0.notify();
    }
}

/// Starts the supervisor thread that attaches the local ports sessions want (`wanted` says
/// which, each round), if the path is on.
#[cfg(feature = "shm")]
pub fn supervise(
    config: &super::ServerConfig,
    shared: Arc<Shared>,
    wanted: impl Fn() -> Vec<Wanted> + Send + 'static,
) -> std::io::Result<Option<std::thread::JoinHandle<()>>> {
    use std::sync::atomic::Ordering;
    let Some(l) = &config.local else { return Ok(None) };
    let mut sup = super::local::Supervisor::new(l.shm.clone()).map_err(std::io::Error::other)?;
    let thread = std::thread::Builder::new().name("teleop-shm".into()).spawn(move || {
        while !shared.stop.load(Ordering::Relaxed) {
            std::thread::sleep(super::local::PERIOD);
            for line in sup.round(&shared, &wanted()) {
                tracing::info!(target: "teleop::local", "{line}");
            }
        }
    })?;
    Ok(Some(thread))
}

#[cfg(not(feature = "shm"))]
pub fn supervise(
    _: &super::ServerConfig,
    _: Arc<Shared>,
    _: impl Fn() -> Vec<Wanted> + Send + 'static,
) -> std::io::Result<Option<std::thread::JoinHandle<()>>> {
    Ok(None)
}
