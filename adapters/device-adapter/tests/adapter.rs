//! The adapter as a reader sees it: its own process on real shared memory, a 3-DOF handle with
//! the operator present, and the force it is sent echoed back.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use teleop_protocol::shm::{device_buttons, DeviceForceMsg};
use teleop_shm::{DevicePort, ShmConfig};

#[test]
fn the_adapter_publishes_its_handle_and_takes_its_force() {
    let root = std::env::temp_dir().join(format!("tiox-adapter-{}", std::process::id()));
    std::fs::create_dir_all(&root).unwrap();
    let cfg = ShmConfig { root: root.clone(), prefix: format!("ta{}_", std::process::id()) };
    let mut child = Command::new(env!("CARGO_BIN_EXE_teleop-device-adapter"))
        .args(["--name", "demo0", "--seconds", "3", "--shm-root"])
        .arg(&root)
        .args(["--shm-prefix", &cfg.prefix])
        .stdout(Stdio::null())
        .spawn()
        .expect("the adapter starts");
    let node = cfg.node("reader").unwrap();
    let start = Instant::now();
    let mut port = loop {
        if let Some(p) = DevicePort::open(&node, "demo0").unwrap() {
            break p;
        }
        assert!(start.elapsed() < Duration::from_secs(5), "the adapter never created its blackboards");
        std::thread::sleep(Duration::from_millis(20));
    };
    let (mut samples, mut echoed, mut seq) = (0, 0u64, 0u64);
    let (mut lo, mut hi, mut x_moved) = (f64::MAX, f64::MIN, 0.0f64);
    while start.elapsed() < Duration::from_secs(2) {
        if let Some(m) = port.state.read() {
            assert_eq!((m.dim, m.has_f_h), (3, 1));
            assert_eq!(m.buttons, device_buttons::DEADMAN, "operator present, not clutched");
            (lo, hi) = (lo.min(m.x[1]), hi.max(m.x[1]));
            x_moved = x_moved.max((m.x[0] - 0.5781).abs());
            echoed = echoed.max(m.echo_seq);
            samples += 1;
        }
        seq += 1;
        port.force.write(DeviceForceMsg {
            seq,
            stamp_ns: 0,
            echo_seq: 0,
            dim: 3,
            safe: 0,
            force: [0.5, 0.0, 0.0, 0.0, 0.0, 0.0],
        });
        std::thread::sleep(Duration::from_millis(1));
    }
    let _ = child.wait();
    drop((port, node));
    let _ = std::fs::remove_dir_all(&root);
    println!("{samples} samples, newest force echoed {echoed} of {seq}");
    assert!(samples > 500, "only {samples} samples in 2 s");
    assert!(x_moved > 0.01, "the force moved the handle {x_moved} m");
    assert!(echoed > seq / 2, "the adapter took forces up to {echoed} of {seq}");
    // Nobody at umif-assist's handle: the force sent (0.5 N along x) is what moves it.
    assert!(hi - lo < 0.05, "y from {lo} to {hi} m");
}
