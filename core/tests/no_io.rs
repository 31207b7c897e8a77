//! The core stays pure: nothing in its dependency tree does IO of its own. The shells' crates
//! (shared memory, DDS, plotting, event loops, the C library's bindings) must never creep in
//! through a dependency, or the client and every test of the laws would build them too.

use std::process::Command;

#[test]
fn the_core_builds_on_no_io_crate() {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "-p", "teleop-core", "-e", "normal,build", "--prefix", "none", "--offline"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo runs");
    let tree = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    let crates: Vec<&str> = tree.lines().filter_map(|l| l.split_whitespace().next()).collect();
    assert!(crates.contains(&"teleop-core") && crates.contains(&"nalgebra"), "not a tree of teleop-core: {tree}");
    let forbidden = ["iceoryx2", "ros2-client", "rustdds", "plotters", "mio", "libc", "mcap", "tokio"];
    let found: Vec<&&str> =
        crates.iter().filter(|c| forbidden.iter().any(|f| c == &f || c.starts_with(&format!("{f}-")))).collect();
    assert!(found.is_empty(), "teleop-core depends on IO crates: {found:?}");
}
