//! The control plane's vocabulary: how it is set up, what it asks of the shell ([`Effect`])
//! and what the shell tells it back.

use super::throttle::ThrottleConfig;
use crate::catalog::Named;
use crate::credential::Stored;
use crate::names::Claim;
use crate::remote::{RemoteSession, WatchdogConfig};
use crate::sim::scenario::LawConfig;
use crate::task::HostedTask;
use std::net::SocketAddr;
use teleop_protocol::auth::KEY_LEN;
use teleop_protocol::control::ServerMsg;

/// A control connection, as the shell numbers them.
pub type ConnId = u64;
/// A session's id (random, as the wire carries it).
pub type SessionId = u64;

/// Where the control plane's random ids and nonces come from (the OS in the server, a seeded
/// sequence in tests).
pub trait Entropy: Send {
    fn fill(&mut self, buf: &mut [u8]);
}

/// What the server offers, beyond simulated slaves.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Offers {
    /// The local zero-copy path is on: sessions may name local drivers and devices (and ROS 2
    /// arms and devices, whose gateways use it).
    pub local_path: bool,
    /// Arm drivers a remote master's scenario may name as its slave (`slave.driver`):
    /// hardware is offered to the network only by name.
    pub drivers: Vec<String>,
    /// The ROS 2 bridge is on.
    pub ros2: bool,
    /// ROS 2 arms (namespaces) a remote master's scenario may name (`slave.ros2`).
    pub ros2_arms: Vec<String>,
}

/// How the control plane is set up.
#[derive(Clone, Debug)]
pub struct ControlConfig {
    pub rate_hz: f64,
    /// The streaming port `joined` tells masters to send to.
    pub udp_port: u16,
    /// Sessions at most (the servo threads' slots, shared by all of them).
    pub slots: usize,
    /// Servo threads sessions are placed on (at least one): the least loaded one at admission,
    /// by the budget's estimates, or by how many sessions each runs without a budget.
    pub servo_threads: usize,
    pub watchdog: WatchdogConfig,
    /// How long a session whose control connection was lost (without `leave`) waits, in the
    /// safe state, to be resumed (ns).
    pub grace_ns: u64,
    /// Credentials clients may join or observe with: each id's verifier (never the secret)
    /// and role.
    pub credentials: Vec<Stored>,
    /// Back-off of failed proofs per address and per credential id.
    pub throttle: (ThrottleConfig, ThrottleConfig),
    pub limits: ConnLimits,
    /// The servo threads' compute budget at admission (its `threads` as `servo_threads`); None: none (every session admitted
    /// while a slot is free).
    pub budget: Option<super::budget::Budget>,
    pub max_observers: usize,
    pub offers: Offers,
}

/// How many control connections the plane keeps, and for how long one may stay without a
/// session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ConnLimits {
    /// Connections at most, all addresses together.
    pub total: usize,
    /// Connections at most from one address (an IPv6 address's /64).
    pub per_address: usize,
    /// A connection that has not joined or observed this long after it opened is closed (ns).
    pub handshake_ns: u64,
}

impl Default for ConnLimits {
    /// 512 in all, 64 per address (32 clients of a latency test on one host fit twice), 10 s
    /// to join.
    fn default() -> Self {
        Self { total: 512, per_address: 64, handshake_ns: 10_000_000_000 }
    }
}

/// Observers one session accepts by default.
pub const MAX_OBSERVERS: usize = 8;

/// What a session hosts, as admission hands it to the servo thread.
#[allow(clippy::large_enum_variant)]
pub enum Hosted {
    Teleop(RemoteSession),
    /// A 3-D teleoperation session whose master streams in (n = 3).
    Teleop3(Box<crate::spatial::RemoteSession3>),
    Task(HostedTask),
}

/// A session to admit: what the shell registers, records and hands to the servo thread.
pub struct Admission {
    pub session: SessionId,
    pub slot: usize,
    /// The streaming key both ends derived ([`teleop_protocol::handshake::session_key`]).
    pub key: [u8; KEY_LEN],
    pub credential_id: String,
    pub scenario: Named,
    /// Boxed, as the servo thread takes it.
    pub hosted: Box<Hosted>,
    /// Task-space dimension (teleoperation) or joints (a task) its samples carry.
    pub dim: u8,
    /// Where its stream goes before any datagram names it: a task's supervisor.
    pub peer: Option<SocketAddr>,
    /// The local drivers and devices it uses (its ROS 2 arm or device under its gateway's name).
    pub claims: Vec<Claim>,
    /// Its master's control connection; `None` for a session the server started itself.
    pub conn: Option<ConnId>,
    /// The work per tick (ns) past which the servo thread ends it
    /// ([`super::budget::Budget::running_limit`]); 0: no limit (the budget is off, or a task
    /// session, whose estimate is its kind's, measured on one built-in, not its own scenario's).
    pub tick_limit_ns: u64,
    /// The servo thread it runs on, in `0..servo_threads`.
    pub thread: usize,
}

/// A command for the servo thread, acknowledged with the tick it took effect at.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ServoCommand {
    /// New law settings (the same law) from the next tick on.
    Retune(LawConfig),
    /// Start (`true`) or stop a task.
    Task(bool),
}

/// What came of a [`ServoCommand`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ack {
    /// Applied from this (session or task) tick on.
    At(u64),
    /// The session was no longer there, or refused it.
    Gone,
    /// Not confirmed in time (it applies when the servo loop catches up).
    TimedOut,
    /// The servo thread's command queue was full: not queued.
    Busy,
}

/// The tick an event is stamped with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum At {
    Tick(u64),
    /// The tick after the last one sent (for what happens between ticks).
    Next,
}

/// Something for the shell to do.
pub enum Effect {
    /// Send a message on a control connection.
    Send {
        conn: ConnId,
        msg: ServerMsg,
    },
    /// Close a control connection once everything sent on it before is written.
    Close {
        conn: ConnId,
    },
    /// Register, record and start a session; answer with [`ControlPlane::admitted`].
    Admit(Box<Admission>),
    /// A resumed session's fresh key (its replay window starts over) and, for a task, its
    /// supervisor's new address (a master's comes with its first datagram).
    Rekey {
        session: SessionId,
        key: [u8; KEY_LEN],
        peer: Option<SocketAddr>,
    },
    /// Send the session's server samples to an observer too, under its own key.
    AddObserver {
        session: SessionId,
        observer: u64,
        key: [u8; KEY_LEN],
        addr: SocketAddr,
    },
    RemoveObserver {
        session: SessionId,
        observer: u64,
    },
    /// Hand the servo thread a command for the session in `slot`; answer with
    /// [`ControlPlane::acked`] under `ticket`.
    Servo {
        ticket: u64,
        session: SessionId,
        slot: usize,
        command: ServoCommand,
    },
    /// End a session: take it off the servo thread, record and tell its last ticks; then
    /// answer with [`ControlPlane::ended`] and close its recording.
    End {
        session: SessionId,
        slot: usize,
    },
    /// An event: to these connections (its master's and its observers'), and into the
    /// session's recording unless the stream side recorded it already (`record: false`).
    Event {
        session: SessionId,
        at: At,
        what: &'static str,
        detail: String,
        conns: Vec<ConnId>,
        record: bool,
    },
    /// Answer a `list` on `conn` with these sessions (`sessions`), once the shell has added
    /// what only it knows of each (ticks run, the master's round trip).
    List {
        conn: ConnId,
        sessions: Vec<teleop_protocol::control::SessionInfo>,
        signature: Option<String>,
    },
    /// A join or an observe was refused (the refusal itself is a [`Effect::Send`] before this):
    /// for the log, with the credential id the request named.
    Refused {
        conn: ConnId,
        request: &'static str,
        credential_id: String,
        reason: String,
    },
    /// The answer to a request made with [`ControlPlane::reconfigure_request`]: the tick the
    /// settings took effect at, or why not.
    Answer {
        request: u64,
        result: Result<u64, String>,
    },
}

/// A session as the shell may look at it (metrics, the local path's supervisor).
#[derive(Clone, Debug, PartialEq)]
pub struct SessionView {
    pub id: SessionId,
    pub slot: usize,
    pub credential_id: String,
    pub is_task: bool,
    pub orphaned: bool,
    pub ending: bool,
    pub observers: usize,
    pub claims: Vec<Claim>,
    /// The servo thread it runs on.
    pub thread: usize,
}
