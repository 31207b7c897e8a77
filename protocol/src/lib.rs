//! The teleop wire protocol, sans-IO.
//!
//! This crate will hold the streaming (UDP) and session-control message layouts; the
//! networked-server issue fills it in. For now it fixes the protocol version and the limits
//! every other crate must agree on.

/// Version of the wire format; bumped on any change of layout.
pub const PROTOCOL_VERSION: u16 = 1;

/// Largest task-space dimension a master or slave may have (a full pose: 3 position + 3
/// orientation coordinates).
pub const MAX_TASK_DIM: usize = 6;

/// Largest joint count of a plant (the continuum robot of Chapter 3 has nine actuators).
pub const MAX_JOINTS: usize = 9;
