//! The teleop wire protocol, sans-IO (like `quinn-proto` beside `quinn`): pure encode and
//! decode of the streaming messages, their authentication and replay protection, with no
//! sockets, threads, clocks or heap allocation. The byte layout is documented in PROTOCOL.md.
//!
//! * [`stream::MasterSample`] — master → server at servo rate: pose/position, velocity, handle
//!   wrench (flagged measured or not), clutch and dead-man buttons.
//! * [`stream::ServerSample`] — server → master: the echoed sequence and send time, server
//!   receive and send times, the force to render (T₁), slave pose and velocity, e₁₁, e₁₂, F̂,
//!   the passivity integral and the session state.
//! * [`control`] — session control over a reliable stream (TCP): hello and challenge, join,
//!   reconfigure, observe, leave, as JSON lines.
//! * [`handshake`] — the credential's proof (SCRAM with Argon2id): it answers the server's
//!   challenge, so nothing captured can be replayed; the server stores no secret; the session
//!   key is derived from the proof's key and both nonces, and never sent.
//! * [`auth`] — every datagram is sealed with AES-256-GCM under the session key agreed
//!   at join (header authenticated, payload encrypted, a 128-bit tag);
//!   [`auth::ReplayWindow`] rejects replayed and stale sequence numbers.
//!
//! ITP, the historical anchor, had sequence numbers but no timestamps and a disabled checksum;
//! every message here is versioned, timestamped by its sender, length-exact, validated field by
//! field and authenticated.

pub mod auth;
pub mod control;
pub mod error;
pub mod handshake;
pub mod shm;
pub mod stream;
mod wire;

pub use auth::{ReplayWindow, SeqVerdict, SessionKey, TAG_LEN};
pub use error::DecodeError;
pub use stream::{
    Header, Kind, LinkReport, MasterSample, ServerSample, TaskSample, TaskState, MASTER_LEN, SERVER_LEN, TASK_LEN,
};

/// Version of the wire format; bumped on any change of layout.
pub const PROTOCOL_VERSION: u16 = 5;

/// The first four bytes of every teleop datagram.
pub const MAGIC: [u8; 4] = *b"TLOP";

/// Largest task-space dimension a master or slave may have (a full pose: 3 position + 3
/// orientation coordinates).
pub const MAX_TASK_DIM: usize = 6;
