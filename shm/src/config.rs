//! Where the iceoryx2 files of one server live: plain data, built with or without the path
//! itself, so that a server without its local path still takes and checks the setting.

use std::path::PathBuf;

/// Where the iceoryx2 files of one server live.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ShmConfig {
    /// Directory of iceoryx2's management files.
    pub root: PathBuf,
    /// Prefix of every shared-memory object and file (one per server instance).
    pub prefix: String,
}

impl Default for ShmConfig {
    /// iceoryx2's own root path with the prefix `teleop_`.
    fn default() -> Self {
        Self { root: "/tmp/iceoryx2".into(), prefix: "teleop_".into() }
    }
}

/// The longest root path (with its trailing `/`) plus prefix iceoryx2 can use: it puts each
/// event listener's Unix socket at `<root><prefix><id><suffix>`, where the id is a `u128` in
/// decimal (up to 39 digits) and the suffix `.event`, and a socket path holds 107 bytes. A longer
/// root works for blackboards and publish–subscribe but fails the first listener, so it is
/// refused up front rather than when an observer subscribes.
pub const MAX_ROOT_AND_PREFIX: usize = 107 - 39 - ".event".len();
