//! Helpers shared by the integration tests.

use std::path::{Path, PathBuf};

/// The workspace root (tests run with the crate directory as cwd).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ has a parent").to_path_buf()
}

/// The Python interpreter with the independent checkers (`mcap`, `mcap-ros2-support`, `pin`):
/// `$TELEOP_PYTHON`, else the workspace's `.venv` made by `scripts/setup-python`.
/// Panics with the fix if neither exists — these tests must not silently pass.
pub fn python() -> PathBuf {
    if let Ok(p) = std::env::var("TELEOP_PYTHON") {
        return p.into();
    }
    let venv = workspace_root().join(".venv/bin/python");
    assert!(venv.exists(), "no Python with the checkers: run `scripts/setup-python` (or set TELEOP_PYTHON) first");
    venv
}

/// A fresh scratch directory under the target directory, unique per test name.
pub fn scratch(name: &str) -> PathBuf {
    let dir = workspace_root().join("target").join("test-scratch").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Serialises the real-time tests of one test binary: they stream at 1 kHz on real sockets and
/// judge coordination, so running several at once on a 2-core machine measures the scheduler,
/// not the server. Hold the guard for the whole test.
pub fn real_time() -> std::sync::MutexGuard<'static, ()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    // A test that panicked while holding it does not make the others fail.
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}
