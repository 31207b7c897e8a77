//! The pure core of teleop: everything the server and the client both need, and nothing that
//! does IO. No sockets, files, threads or clocks: time and bytes come in as arguments, results
//! and effects go out as values, so every piece is deterministic and unit-testable alone (the
//! way `quinn-proto` sits beside `quinn`).
//!
//! * [`laws`]: the Chapter 4 coordination laws (MIF, UMIF), their target systems, velocity
//!   fields and the passivity integral;
//! * [`buttons`]: the operator's clutch and dead-man, and the scenario's script of them;
//! * [`catalog`]: every scenario a user can name (built-ins of every kind, files);
//! * [`clock`]: the clock offset, drift and one-way delays between a client and the server,
//!   from the timestamps on the wire;
//! * [`sim`]: scenarios and their TOML model, the headless session and its tick loop, the summary;
//! * [`link`]: the network between a remote master and the server (a seeded model for headless
//!   runs) and the delay compensation that keeps the channel passive, both halves;
//! * [`remote`]: one served session whose master arrives as samples, stepped once per servo tick;
//! * [`grasp`], [`continuum`]: the Chapter 2 and 3 controllers and their sessions, hosted as
//!   slave-side [`task`]s;
//! * [`control`]: the control plane (join, resume, observe, reconfigure, tasks) as a sans-IO
//!   state machine: bytes and time in, replies and effects out;
//! * [`credential`]: `ID:SECRET` as both command lines take it;
//! * [`device`]: a haptic device as a master: its frame mapped onto the task's, its health;
//! * [`events`]: what changed between two ticks of a served session, named;
//! * [`metrics`]: fixed-size histograms;
//! * [`names`]: the names a scenario may give local drivers, devices and ROS 2 namespaces.

pub mod buttons;
pub mod catalog;
pub mod clock;
pub mod continuum;
pub mod control;
pub mod credential;
pub mod device;
pub mod events;
pub mod grasp;
pub mod laws;
pub mod link;
pub mod metrics;
pub mod names;
pub mod remote;
pub mod sim;
pub mod spatial;
pub mod task;
