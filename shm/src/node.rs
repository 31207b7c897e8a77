//! Nodes of one configuration: the iceoryx2 configuration a [`ShmConfig`] stands for, a node
//! under it, and which of its nodes are alive or dead.

use crate::config::{ShmConfig, MAX_ROOT_AND_PREFIX};
use crate::Role;
use iceoryx2::node::NodeView;
use iceoryx2::prelude::*;

/// The iceoryx2 service flavour of every port here: thread-safe handles, so that a port opened
/// by a control thread can be handed to the servo thread.
pub type Ipc = ipc_threadsafe::Service;

/// Why something on the local path could not be done: what, and what iceoryx2 (or the system)
/// said.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{what}: {why}")]
pub struct ShmError {
    pub what: String,
    pub why: String,
}

impl ShmError {
    /// `what` failed for the reason `e` (iceoryx2's errors say why only in their `Debug`).
    pub fn new(what: impl Into<String>, e: impl std::fmt::Debug) -> Self {
        Self { what: what.into(), why: format!("{e:?}") }
    }

    fn config(why: String) -> Self {
        Self { what: "the iceoryx2 configuration".into(), why }
    }
}

/// The local path's results.
pub type Result<T, E = ShmError> = std::result::Result<T, E>;

impl ShmConfig {
    pub fn iceoryx(&self) -> Result<Config> {
        let mut c = Config::default();
        let root = self.root.to_str().ok_or_else(|| ShmError::config("the iceoryx2 root path must be UTF-8".into()))?;
        let root = if root.ends_with('/') { root.to_string() } else { format!("{root}/") };
        let len = root.len() + self.prefix.len();
        if len > MAX_ROOT_AND_PREFIX {
            return Err(ShmError::config(format!(
                "the iceoryx2 root path {root:?} and prefix {:?} are {len} bytes together, more than the \
                 {MAX_ROOT_AND_PREFIX} that leave room for iceoryx2's socket names (Unix socket paths hold 107 \
                 bytes); choose a shorter --shm-root or --shm-prefix",
                self.prefix
            )));
        }
        c.global.set_root_path(
            &Path::new(root.as_bytes()).map_err(|e| ShmError::new(format!("iceoryx2 root path {root}"), e))?,
        );
        c.global.prefix = FileName::new(self.prefix.as_bytes())
            .map_err(|e| ShmError::new(format!("iceoryx2 prefix {:?}", self.prefix), e))?;
        Ok(c)
    }

    /// A node of this configuration, named for logs and liveness checks.
    pub fn node(&self, name: &str) -> Result<Node<Ipc>> {
        std::fs::create_dir_all(&self.root)
            .map_err(|e| ShmError { what: format!("cannot create {}", self.root.display()), why: e.to_string() })?;
        let name = NodeName::new(name).map_err(|e| ShmError::new(format!("node name {name:?}"), e))?;
        NodeBuilder::new()
            .config(&self.iceoryx()?)
            .name(&name)
            // `serve` and the simulators handle SIGINT/SIGTERM themselves (they stop cleanly).
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<Ipc>()
            .map_err(|e| ShmError::new("cannot create the iceoryx2 node", e))
    }

    /// Removes what every dead node of this configuration left behind (a driver killed in the
    /// middle of its work); returns their names.
    pub fn reap_dead_nodes(&self) -> Vec<String> {
        let mut dead = Vec::new();
        let Ok(cfg) = self.iceoryx() else { return dead };
        let _ = Node::<Ipc>::list(&cfg, |state| {
            if let NodeState::Dead(view) = state {
                let name = view.details().as_ref().map(|d| d.name().to_string()).unwrap_or_default();
                if view.try_remove_stale_resources().is_ok() {
                    dead.push(name);
                }
            }
            CallbackProgression::Continue
        });
        dead
    }

    /// Names of the living nodes of this configuration.
    pub fn alive_nodes(&self) -> Vec<String> {
        let mut alive = Vec::new();
        let Ok(cfg) = self.iceoryx() else { return alive };
        let _ = Node::<Ipc>::list(&cfg, |state| {
            if let NodeState::Alive(view) = state {
                if let Some(d) = view.details() {
                    alive.push(d.name().to_string());
                }
            }
            CallbackProgression::Continue
        });
        alive
    }
}

pub(crate) fn service_name(role: Role, name: &str, what: &str) -> Result<ServiceName> {
    let s = format!("teleop/{}/{name}/{what}", role.word());
    ServiceName::new(&s).map_err(|e| ShmError::new(format!("service name {s:?}"), e))
}

/// This host's CLOCK_MONOTONIC (ns): the clock every stamp on the local path is on (the
/// server carries a measurement forward from its stamp to the tick that uses it).
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_root_and_prefix_too_long_for_socket_names_is_refused_with_the_fix_named() {
        let at = |root: &str, prefix: &str| ShmConfig { root: root.into(), prefix: prefix.into() }.iceoryx();
        assert!(at("/tmp/iceoryx2", "teleop_").is_ok());
        // 61 bytes with the trailing slash, plus a 1-byte prefix: exactly the limit.
        let root = format!("/{}", "r".repeat(MAX_ROOT_AND_PREFIX - 3));
        assert!(at(&root, "p").is_ok());
        let err = at(&root, "pp").unwrap_err().to_string();
        assert!(err.contains("63 bytes") && err.contains("--shm-root"), "{err}");
    }
}
