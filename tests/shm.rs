//! The local zero-copy path on real iceoryx2 shared memory: an arm driver (a simulated WAM in
//! its own thread, on its own clock) and the servo side exchange measurements and torque
//! commands, each test under its own iceoryx2 root path and prefix so that tests run in
//! parallel and leave nothing behind.

use nalgebra::Vector2;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use teleop_plants::integrate::{step, StepInput};
use teleop_plants::{Arm, ArmState, StepConfig, Wam2};
use teleop_protocol::shm::{ArmStateMsg, JointCommandMsg};
use teleop_server::shm::{DriverEnd, DriverLink, ShmConfig};

fn isolated(name: &str) -> ShmConfig {
    ShmConfig {
        root: teleop_tests::scratch(&format!("iox-{name}")),
        prefix: format!("t{}_{}_", std::process::id(), name.replace('-', "_")),
    }
}

/// Files in /dev/shm under this configuration's prefix.
fn shm_files(cfg: &ShmConfig) -> Vec<String> {
    std::fs::read_dir("/dev/shm")
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&cfg.prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Removes what iceoryx2 keeps on purpose once every node is gone: the prefix's global
/// management segment (it outlives nodes so that the next one finds the others).
fn remove_global_segment(cfg: &ShmConfig) {
    for f in shm_files(cfg) {
        if f.ends_with(".global_mgmt") {
            let _ = std::fs::remove_file(std::path::Path::new("/dev/shm").join(f));
        }
    }
}

/// A driver standing in for the arm: integrates the WAM model under the newest command, and
/// publishes its joints every millisecond of its own clock, for `seconds`.
fn driver(cfg: ShmConfig, session: &'static str, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let node = cfg.node("driver").unwrap();
        let mut end = DriverEnd::open(&node, session).unwrap();
        let arm = Wam2::thesis().without_coulomb();
        let mut s = ArmState::at_rest(Wam2::start_pose());
        let mut tau = Vector2::zeros();
        let (h, start) = (1e-3, Instant::now());
        let mut seq = 0;
        while !stop.load(Ordering::Relaxed) {
            if let Some(c) = end.newest_command() {
                tau = Vector2::new(c.tau[0], c.tau[1]);
            }
            s = step(&arm, StepConfig::default(), &s, 0.0, h, &StepInput { tau }, |_, _| Vector2::zeros()).unwrap();
            seq += 1;
            let mut m = ArmStateMsg::at(seq, start.elapsed().as_nanos() as u64, &[s.q[0], s.q[1]]);
            m.qd[..2].copy_from_slice(&[s.qd[0], s.qd[1]]);
            end.publish(m).unwrap();
            std::thread::sleep(Duration::from_micros(1000));
        }
        seq
    })
}

/// The servo side closes a computed-torque loop on the driver over shared memory and brings
/// the arm from the start pose to a joint target 0.3 rad away (within 1 mrad after 3 s); every
/// measurement it uses passed validation, and a corrupt one that a third process writes onto
/// the same service is counted and never used.
#[test]
fn a_servo_loop_drives_an_arm_driver_over_shared_memory() {
    let cfg = isolated("servo-driver");
    let stop = Arc::new(AtomicBool::new(false));
    let drv = driver(cfg.clone(), "s1", stop.clone());
    let node = cfg.node("servo").unwrap();
    let mut link = DriverLink::open(&node, "s1").unwrap();
    let model = Wam2::thesis().without_coulomb();
    let target = Wam2::start_pose() + Vector2::new(0.3, -0.3);
    let (mut last, mut used, mut seen_seq) = (None::<ArmStateMsg>, 0u64, 0u64);
    let start = Instant::now();
    let mut k = 0u64;
    let mut rogue = None;
    while start.elapsed() < Duration::from_secs(3) {
        if k == 1000 {
            // Another writer on the same service, which will send a corrupt measurement.
            let node = cfg.node("rogue").unwrap();
            let end = DriverEnd::open(&node, "s1").unwrap();
            rogue = Some((node, end));
        }
        if k == 1050 {
            let bad = ArmStateMsg::at(1, 0, &[f64::NAN, 0.0]);
            rogue.as_ref().unwrap().1.publish(bad).unwrap();
        }
        if let Some(m) = link.newest() {
            assert!(m.q.iter().all(|v| v.is_finite()));
            if m.seq > seen_seq {
                seen_seq = m.seq;
            }
            last = Some(m);
            used += 1;
        }
        if let Some(m) = last {
            let q = Vector2::new(m.q[0], m.q[1]);
            let qd = Vector2::new(m.qd[0], m.qd[1]);
            let w = 10.0;
            let tau = model.mass_matrix(&q) * ((target - q) * (w * w) - qd * (2.0 * w))
                + model.bias_torque(&q, &qd)
                + model.friction().viscous_torque(&qd);
            let mut cmd =
                JointCommandMsg { seq: k + 1, stamp_ns: 0, echo_seq: m.seq, joints: 2, safe: 0, tau: [0.0; 7] };
            cmd.tau[..2].copy_from_slice(&[tau[0], tau[1]]);
            link.send(cmd).unwrap();
        }
        k += 1;
        std::thread::sleep(Duration::from_micros(1000));
    }
    stop.store(true, Ordering::Relaxed);
    let published = drv.join().unwrap();
    let m = last.expect("no measurement ever arrived");
    let err = (Vector2::new(m.q[0], m.q[1]) - target).norm();
    println!(
        "driver published {published}, servo used {used} (superseded {}, invalid {}), final joint error {err:.2e} rad",
        link.superseded, link.invalid
    );
    assert!(err < 1e-3, "the arm is {err} rad from the target");
    assert_eq!(link.invalid, 1, "the corrupt measurement was not counted once");
    assert!(used > 1000, "only {used} measurements used in 3 s");
    assert!(seen_seq + 5 >= published, "the newest measurement was never read");
    drop((rogue, link, node));
    remove_global_segment(&cfg);
    assert!(shm_files(&cfg).is_empty(), "left behind: {:?}", shm_files(&cfg));
}

/// Dropping every node and port leaves no iceoryx2 file of this prefix behind but the
/// prefix's global management segment, which iceoryx2 keeps by design (removed here).
#[test]
fn nothing_is_left_behind() {
    let cfg = isolated("cleanup");
    {
        let node = cfg.node("servo").unwrap();
        let _link = DriverLink::open(&node, "s2").unwrap();
        let node2 = cfg.node("driver").unwrap();
        let end = DriverEnd::open(&node2, "s2").unwrap();
        end.publish(ArmStateMsg::at(1, 0, &[0.0])).unwrap();
    }
    let stale: Vec<_> = std::fs::read_dir(&cfg.root)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(&cfg.prefix))
        .collect();
    let shm: Vec<_> = shm_files(&cfg).into_iter().filter(|n| !n.ends_with(".global_mgmt")).collect();
    assert!(stale.is_empty() && shm.is_empty(), "left behind: {stale:?} {shm:?}");
    remove_global_segment(&cfg);
    assert!(shm_files(&cfg).is_empty());
}
