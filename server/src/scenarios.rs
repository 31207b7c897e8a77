//! Scenario arguments as the command line gives them (a file or a built-in name), read from the
//! file system: the server's one place where the core's pure [`catalog`] is handed `std::fs`
//! (the local path's simulators, in `teleop-shm`, hand it the same).

use std::path::Path;
use teleop_core::catalog::{self, LoadError, Named};
use teleop_core::sim::Scenario;

/// Reads a scenario file's text.
pub fn read(path: &Path) -> std::io::Result<String> {
    std::fs::read_to_string(path)
}

/// A teleoperation scenario from a file or a built-in name, with `--set` overrides, validated.
pub fn load(arg: &str, sets: &[String]) -> Result<Scenario, LoadError> {
    catalog::load_teleop(arg, sets, &read)
}

/// A scenario of any kind from a file or a built-in name, with `--set` overrides, validated.
pub fn load_any(arg: &str, sets: &[String]) -> Result<Named, LoadError> {
    catalog::load(arg, sets, &read)
}
