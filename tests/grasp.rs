//! Whole-arm grasping (the thesis' Chapter 2) on the simulated three-link WAM: the shipped
//! scenario completes its grasp within bounds, the printed configuration's failure is what
//! docs/DESIGN.md reports, and the recording is read by an independent reader.

use teleop_core::grasp::{self, GraspScenario, GraspSummary};

fn builtin(name: &str) -> GraspScenario {
    GraspScenario::from_toml(grasp::scenario::builtin(name).unwrap()).unwrap()
}

fn run(sc: &GraspScenario) -> GraspSummary {
    let s = grasp::run(sc, |_| {}, |_| {});
    println!("{s}");
    s
}

/// The shipped `grasp`: the end effector approaches and circles the object counter-clockwise
/// (at least 90° round its centre; measured 140°); the stop rule fires within 15 s (measured
/// 10.4 s), no link's centre line comes within the contact radius (measured: 2.5 mm clear),
/// and the joints track their desired trajectory to 0.01 rad (measured 0.0023 rad).
#[test]
fn the_grasp_completes_without_penetrating_and_tracks_its_joints() {
    let sc = builtin("grasp");
    let c = sc.object.centre;
    let mut angles = Vec::new();
    let s = grasp::run(&sc, |t| angles.push((t.x_ee[1] - c[1]).atan2(t.x_ee[0] - c[0])), |_| {});
    println!("{s}");
    // Unwrapped angle of the end effector round the centre, from start to end.
    let sweep: f64 = angles
        .windows(2)
        .map(|w| {
            let d = w[1] - w[0];
            (d + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI
        })
        .sum();
    println!("the end effector went {:.0}° round the object", sweep.to_degrees());
    assert!(sweep.to_degrees() > 90.0, "it went only {:.0}° round (counter-clockwise positive)", sweep.to_degrees());
    assert!(s.completed(), "the stop rule never fired: {s:?}");
    let stop = s.stop_time_s.unwrap();
    assert!(stop < 15.0, "the grasp took {stop} s");
    let deepest = s.max_depth_m.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    assert!(deepest <= 1e-3, "a link went {:.1} mm into the contact radius", deepest * 1e3);
    assert!(s.max_abs_e1 < 0.01, "joint tracking error up to {} rad", s.max_abs_e1);
    assert!(s.beta_norm_final <= 0.1 && s.beta_norm_final > 0.07, "‖β‖ at the end {}", s.beta_norm_final);
}

/// The thesis' claim that the self-motion keeps the body off the object until the end
/// effector has wrapped it does not hold here. With the printed configuration (`grasp-seed`)
/// the self-motion drives the upper arm into the object at t ≈ 7.4 s; the same run with the
/// self-motion off (k_m = 0) first touches later (8.7 s), not with the upper arm, and no
/// deeper (or not at all). While the
/// upper arm is held by the object the RISE law winds up to the actuators' limit (60 N·m).
#[test]
fn the_printed_self_motion_drives_the_upper_arm_into_the_object() {
    let seed = builtin("grasp-seed");
    let with = run(&seed);
    let mut off = seed.clone();
    off.controller.k_m = 0.0;
    let without = run(&off);
    let first = |s: &GraspSummary| {
        s.first_contact_s.iter().enumerate().filter_map(|(i, t)| t.map(|t| (t, i + 1))).fold(
            None,
            |a: Option<(f64, usize)>, b| match a {
                Some(a) if a.0 <= b.0 => Some(a),
                _ => Some(b),
            },
        )
    };
    let (t_with, link_with) = first(&with).expect("the printed run never touched the object");
    println!("first contact: with self-motion link {link_with} at {t_with:.2} s; without: {:?}", first(&without));
    assert_eq!(link_with, 1, "the upper arm is the first to touch");
    assert!(t_with < 8.0, "first contact at {t_with} s");
    assert!(with.max_depth_m[0] > 5e-3, "the upper arm went only {} m in", with.max_depth_m[0]);
    assert!(
        (with.max_abs_tau[0] - seed.arm.torque_limit[0]).abs() < 1e-9,
        "joint 1 did not saturate: {:?}",
        with.max_abs_tau
    );
    match first(&without) {
        None => {}
        Some((t, link)) => {
            assert!(t > t_with, "without self-motion the first contact came earlier ({t} s)");
            assert!(link != 1, "without self-motion the upper arm touched first too");
            let deepest = without.max_depth_m.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            assert!(deepest <= with.max_depth_m[0], "without self-motion a link went deeper ({deepest} m)");
        }
    }
}

/// A grasp recording is decoded by the Python `mcap` + `mcap-ros2-support` readers tick for
/// tick, and agrees with this project's reader.
#[test]
fn grasp_recordings_are_read_by_the_independent_reader() {
    let dir = teleop_tests::scratch("grasp-recording");
    let path = dir.join("grasp.mcap");
    let mut sc = builtin("grasp");
    sc.run.duration = 3.0;
    let rec =
        teleop_server::record::Recorder::<grasp::GraspTick>::create_for(&path, &sc.to_toml(), sc.run.rate_hz).unwrap();
    let thread = teleop_server::record::RecorderThread::start(rec).unwrap();
    let summary = grasp::run(&sc, |t| thread.send(*t), |_| {});
    assert_eq!(thread.finish(&summary).unwrap(), 3000);
    let ours = teleop_server::record::grasp::read(&path).unwrap();
    assert_eq!(ours.ticks.len(), 3000);
    assert!(ours.ticks.iter().enumerate().all(|(i, t)| t.k == i as u64));
    let out = std::process::Command::new(teleop_tests::python())
        .arg(teleop_tests::workspace_root().join("tests/py/check_grasp.py"))
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "python reader: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["count"], 3000);
    assert_eq!(report["summary_ticks"], 3000);
    let last = ours.ticks.last().unwrap();
    assert_eq!(report["last_beta_norm_bits"].as_u64(), Some(last.beta_norm.to_bits()));
    let q: Vec<u64> = serde_json::from_value(report["last_q_bits"].clone()).unwrap();
    assert_eq!(q, last.q.map(f64::to_bits));
}
