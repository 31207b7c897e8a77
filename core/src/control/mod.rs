//! The server's control plane as a sans-IO state machine, the way `quinn-proto` is QUIC's:
//! bytes from control connections and the time come in ([`ControlPlane::receive`]), replies
//! and [`Effect`]s go out ([`ControlPlane::poll_effect`]); the shell that owns the sockets,
//! the servo thread and the recordings carries the effects out and reports back what came of
//! them ([`ControlPlane::admitted`], [`ControlPlane::acked`], [`ControlPlane::ended`]).
//!
//! It decides everything a control connection can ask for — join (a teleoperation session, a
//! slave-side task, or a resume), observe, reconfigure, start and stop a task, leave — and
//! owns what those decisions rest on: the credentials and their roles (each connection's
//! handshake, the back-off of failed proofs: [`throttle`]; what an operator, an observer or a
//! trainer may do: [`crate::credential::Role`]), the session slots, which session uses
//! which local driver or device, each session's master and observers, the grace period of a
//! session whose connection was lost. It holds no socket, file, thread or clock, so every rule
//! is unit-tested with bytes and times made up by the test (`tests.rs`).
//!
//! Replies go out before the events they cause (a master reads `joined` first, then
//! `reattached`), in the order the requests came; a connection's lines are handled in order.

pub mod budget;
mod effect;
pub mod framing;
mod plane;
mod requests;
#[cfg(test)]
mod tests;
pub mod throttle;
mod web;

pub use effect::*;
pub use plane::{refusal_text, AuthCounters, ControlPlane};
