//! The server's side of the local path, off the servo thread: which driver or device each
//! session wants, attaching their ports when their processes are up, detaching them when their
//! processes die (iceoryx2 node liveness), and re-attaching restarted ones.
//!
//! The servo thread notices a silent driver or device by itself, within the watchdog timeout,
//! from the sequence numbers that stop advancing; this supervisor only manages the ports, at
//! [`PERIOD`], so its timing never decides the safe state.

use super::servo::{Command, Shared};
use super::servo_io::Port;
use crate::shm::{DevicePort, DriverPort, Ipc, Result, Role, ShmConfig};
use iceoryx2::prelude::Node;
use std::collections::HashMap;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// How often the supervisor looks at the processes.
pub const PERIOD: Duration = Duration::from_millis(10);
/// An attached port whose process published nothing new for this long is re-opened: it may be
/// a dead predecessor's service, opened in the moment before the restarted process made its own.
const STALE_PORT: Duration = Duration::from_secs(1);
/// After a detach, the old port is freed by the control thread before the name is re-opened.
const REOPEN_AFTER: Duration = Duration::from_millis(50);

pub use super::config::LocalConfig;

pub use teleop_core::names::Claim;

pub use super::local_path::Wanted;

#[derive(Default)]
struct Watch {
    /// The fresh-message count last seen, and when it last changed.
    fresh: u64,
    since: Option<Instant>,
    detached_at: Option<Instant>,
}

/// The supervisor's memory between rounds.
pub struct Supervisor {
    cfg: ShmConfig,
    node: Node<Ipc>,
    watch: HashMap<(usize, Role), Watch>,
}

impl Supervisor {
    pub fn new(cfg: ShmConfig) -> Result<Self> {
        let node = cfg.node("teleop-server")?;
        Ok(Self { cfg, node, watch: HashMap::new() })
    }

    /// One round over the `wanted` ports; returns lines for the log.
    pub fn round(&mut self, shared: &Shared, wanted: &[Wanted]) -> Vec<String> {
        let mut log = Vec::new();
        for name in self.cfg.reap_dead_nodes() {
            log.push(format!("local process {name} died; its resources are removed"));
        }
        // Detached ports and ended sessions are freed here too, not only by the control thread.
        while shared.graveyard.pop().is_some() {}
        let alive = self.cfg.alive_nodes();
        self.watch.retain(|key, _| wanted.iter().any(|w| (w.slot, w.claim.role) == *key));
        for Wanted { slot, generation, claim } in wanted {
            let s = &shared.slots[*slot];
            let (attached, fresh) = match claim.role {
                Role::Driver => (&s.driver_attached, &s.driver_fresh),
                Role::Device => (&s.device_attached, &s.device_fresh),
            };
            let (attached, fresh) = (attached.load(Ordering::Acquire), fresh.load(Ordering::Relaxed));
            let up = alive.iter().any(|n| *n == claim.role.node_name(&claim.name));
            let w = self.watch.entry((*slot, claim.role)).or_default();
            let now = Instant::now();
            if fresh != w.fresh || w.since.is_none() {
                (w.fresh, w.since) = (fresh, Some(now));
            }
            // A ROS 2 gateway's end lives in this process for the whole session: never a dead
            // predecessor's, so a silent ROS 2 arm is left to the servo loop's watchdog.
            let stale = !teleop_core::names::is_gateway(&claim.name) && w.since.is_some_and(|t| now - t > STALE_PORT);
            if attached && (!up || stale) {
                push(shared, Command::Detach { slot: *slot, role: claim.role });
                w.detached_at = Some(now);
                log.push(format!(
                    "{} {}: {}; detached",
                    word(claim.role),
                    claim.name,
                    if up { "nothing new for a second" } else { "its process is gone" }
                ));
            } else if !attached && up && w.detached_at.is_none_or(|t| now - t > REOPEN_AFTER) {
                match open(&self.node, claim) {
                    Ok(Some(port)) => {
                        push(shared, Command::Attach { slot: *slot, generation: *generation, port: Box::new(port) });
                        // Attached ports get a full STALE_PORT before they are judged.
                        (w.since, w.detached_at) = (Some(now), None);
                        log.push(format!("{} {}: attached", word(claim.role), claim.name));
                    }
                    Ok(None) => {}
                    Err(e) => log.push(format!("{} {}: {e:#}", word(claim.role), claim.name)),
                }
            }
        }
        log
    }
}

fn open(node: &Node<Ipc>, claim: &Claim) -> Result<Option<Port>> {
    Ok(match claim.role {
        Role::Driver => DriverPort::open(node, &claim.name)?.map(Port::Driver),
        Role::Device => DevicePort::open(node, &claim.name)?.map(Port::Device),
    })
}

fn word(role: Role) -> &'static str {
    match role {
        Role::Driver => "driver",
        Role::Device => "device",
    }
}

fn push(shared: &Shared, mut cmd: Command) {
    while let Err(back) = shared.push(cmd) {
        cmd = back;
        std::thread::sleep(Duration::from_millis(1));
    }
}
