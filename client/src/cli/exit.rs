//! Exit codes (the table is in `--help`): what failed decides, found anywhere in the chain of
//! an error.

use std::process::ExitCode;
use teleop_client::{DriveError, JoinError, SessionLost};
use teleop_shm::sim::SimError;

pub const FAILURE: u8 = 1;
pub const USAGE: u8 = 2;
pub const REFUSED: u8 = 3;
pub const UNREACHABLE: u8 = 4;
pub const LOST: u8 = 5;

/// Options that cannot go together (found after clap, which cannot know them): exit 2.
#[derive(Debug)]
pub struct Usage(pub String);

impl std::fmt::Display for Usage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Usage {}

/// A worker process of `latency` failed: the parent fails as it did (the worker has said why).
#[derive(Debug)]
pub struct WorkerFailed {
    pub code: u8,
    pub status: std::process::ExitStatus,
}

impl std::fmt::Display for WorkerFailed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "a client process failed ({})", self.status)
    }
}

impl std::error::Error for WorkerFailed {}

pub fn code(e: &anyhow::Error) -> u8 {
    for cause in e.chain() {
        if let Some(j) = cause.downcast_ref::<JoinError>() {
            return match j {
                JoinError::Refused { .. } => REFUSED,
                JoinError::Resolve { .. } | JoinError::Unreachable { .. } | JoinError::Io { .. } => UNREACHABLE,
                JoinError::Protocol { .. } | JoinError::Tls { .. } => FAILURE,
                JoinError::Plaintext { .. } => USAGE,
            };
        }
        if cause.is::<SessionLost>() || matches!(cause.downcast_ref::<DriveError>(), Some(DriveError::Lost(_))) {
            return LOST;
        }
        if cause.is::<Usage>() {
            return USAGE;
        }
        if let Some(w) = cause.downcast_ref::<WorkerFailed>() {
            return w.code;
        }
        // The simulator checks its flags' ranges itself, after clap: still a bad value (a
        // scenario that does not load stays a failure, as for every other subcommand).
        if matches!(cause.downcast_ref::<SimError>(), Some(SimError::Usage(_))) {
            return USAGE;
        }
    }
    FAILURE
}

pub fn exit_code(e: &anyhow::Error) -> ExitCode {
    ExitCode::from(code(e))
}
