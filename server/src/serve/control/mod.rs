//! The control channel's IO: one event-loop thread owns every control socket (accepting,
//! reading, writing, TLS), and a fixed pool of workers hands each connection's bytes to the
//! control plane in order and carries out what it decides, which may wait (on the servo
//! thread's acknowledgement, a recording's file). The plane decides everything else
//! (`teleop_core::control`). However many connections are open, the control channel is
//! `1 + WORKERS` threads.

mod event_loop;
mod outboxes;
mod transport;
mod workers;

pub use event_loop::{run, EventLoop};
pub use outboxes::Outboxes;
