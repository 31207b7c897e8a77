//! 3-D teleoperation sessions (`teleop-3d`) outside the core: served as a task on a real
//! server over loopback, recorded, and read back by the independent Python reader.

use teleop_core::spatial::scenario::{Scenario3, BUILTIN};
use teleop_core::spatial::task::Teleop3;
use teleop_core::task::TaskKind;

fn builtin(name: &str, duration: f64) -> Scenario3 {
    let text = BUILTIN.iter().find(|(n, _)| *n == name).expect("a built-in").1;
    let mut sc = Scenario3::from_toml(text).unwrap();
    sc.run.duration = duration;
    sc
}

/// The 3-D UMIF session served as a task at 1 kHz: a supervisor starts it, pauses it for
/// 0.2 s and resumes it; every task sample it received is the headless run's tick to the bit
/// (the WAM's joints and torques, the device's joints, the metrics), the session's recording is
/// the headless run with its summary, and the samples' coordination metric ‖e₁₂‖ ends below
/// 1 mm (the bound for a served 3-D UMIF session, with the master simulated).
#[test]
fn the_3d_session_served_as_a_task_is_the_headless_run() {
    let _rt = teleop_tests::real_time();
    let sc = builtin("umif-3d-circle", 3.0);
    let toml = teleop_core::task::to_toml::<Teleop3>(&sc);
    let teleop_tests::ServedTask { seen, finished, recording, .. } =
        teleop_tests::serve_task("teleop3-task", &toml, 1000.0);

    let mut headless = Vec::new();
    let summary = teleop_core::task::run::<Teleop3>(&sc, |t| headless.push(*t));
    assert_eq!(finished, headless.len() as u64 - 1);
    let moving: Vec<_> = seen.iter().filter(|s| s.state.running).collect();
    assert!(moving.len() > 1000, "only {} task samples while running", moving.len());
    for s in &moving {
        let want = Teleop3::frame(&headless[s.tick as usize]);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert!(
            s.joints == 4
                && bits(&s.q) == bits(&want.q)
                && bits(&s.q_d) == bits(&want.q_d)
                && bits(&s.tau) == bits(&want.tau)
                && bits(&s.metrics) == bits(&want.metrics),
            "tick {} differs",
            s.tick
        );
    }
    let last = moving.last().unwrap();
    assert!(last.metrics[1] < 1e-3, "served ‖e12‖ at the end {} m", last.metrics[1]);
    let rec = teleop_server::record::task::read::<Teleop3>(&recording).unwrap();
    assert_eq!(rec.ticks, headless, "the served recording is not the headless run");
    assert_eq!(rec.summary.as_ref(), Some(&summary));
    let names: Vec<&str> = rec.events.iter().map(|e| e.what.as_str()).collect();
    assert_eq!(names, ["started", "paused", "started", "completed", "finished", "ended"], "{:?}", rec.events);
}

/// A headless 3-D recording (`simulate`'s) is decoded by the Python `mcap` +
/// `mcap-ros2-support` readers tick for tick; the coordination error they recompute from the
/// recorded positions is the summary's, and the figures are drawn from the recording.
#[test]
fn a_3d_recording_is_read_back_by_the_independent_reader_and_plotted() {
    let dir = teleop_tests::scratch("teleop3-recording");
    let path = dir.join("mif-3d-surface.mcap");
    let sc = builtin("mif-3d-surface", 6.0);
    let rec = teleop_server::record::Recorder::<teleop_core::spatial::Tick3>::create_for(
        &path,
        &teleop_core::task::to_toml::<Teleop3>(&sc),
        sc.run.rate_hz,
    )
    .unwrap();
    let thread = teleop_server::record::RecorderThread::start(rec).unwrap();
    let summary = teleop_core::task::run::<Teleop3>(&sc, |t| thread.send(*t));
    assert_eq!(thread.finish(&summary).unwrap(), 6000);
    let back = teleop_server::record::task::read::<Teleop3>(&path).unwrap();
    assert_eq!(back.summary.as_ref(), Some(&summary));
    let tail_from = 6000 - (sc.run.tail.min(sc.run.duration) * sc.run.rate_hz) as u64;
    let out = std::process::Command::new(teleop_tests::python())
        .arg(teleop_tests::workspace_root().join("tests/py/check_teleop3.py"))
        .arg(&path)
        .arg(tail_from.to_string())
        .output()
        .unwrap();
    assert!(out.status.success(), "python reader: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!((report["count"].as_u64(), report["summary_ticks"].as_u64()), (Some(6000), Some(6000)));
    let theirs = report["tail_max_e12"].as_f64().unwrap();
    assert!((theirs - summary.tail_max_coordination).abs() < 1e-12, "{theirs} vs {}", summary.tail_max_coordination);
    assert!((report["max_e12"].as_f64().unwrap() - summary.max_coordination).abs() < 1e-12);
    let q: Vec<u64> = serde_json::from_value(report["last_q_s_bits"].clone()).unwrap();
    assert_eq!(q, back.ticks.last().unwrap().q_s.map(f64::to_bits));
    let figures = teleop_server::record::task::figures(&path, &dir.join("plots"), teleop_server::plot::Format::Png)
        .expect("a task recording")
        .unwrap();
    assert!(figures.len() >= 4, "{figures:?}");
    assert!(figures.iter().all(|f| std::fs::metadata(f).is_ok_and(|m| m.len() > 10_000)), "{figures:?}");
}

/// A served 3-D session whose master is remote: the client simulates the scenario's desk device
/// and its operator and streams it over real UDP on loopback at 1 kHz (n = 3 samples); the
/// server runs the law, the 4-DOF WAM and its environment, and sends T₁ back. UMIF coordinates
/// within 1 mm over the last quarter, MIF (tracing the table, pressing 1 N) within 5 mm — the
/// issue's bounds; the session list shows its ‖e₁₂‖, the recording holds every served tick
/// with the session's summary, and a planar master's sample sent to the 3-D session is refused
/// as `wrong_dimension`, the session undisturbed.
#[test]
fn a_3d_session_with_a_remote_master_coordinates_over_loopback() {
    use teleop_protocol::control::ScenarioRequest;
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("teleop3-remote");
    let srv = teleop_server::serve::Server::start(teleop_server::serve::ServerConfig {
        max_sessions: 4,
        record_dir: Some(dir.clone()),
        ..teleop_server::serve::ServerConfig::loopback(1000.0, vec![("test".into(), b"remote-3d".to_vec())])
    })
    .unwrap();
    for (name, bound) in [("umif-3d-circle", 1e-3), ("mif-3d-surface", 5e-3)] {
        let sc = builtin(name, 16.0);
        let request = ScenarioRequest::Builtin { name: name.into() };
        let mut conn = teleop_client::Connection::join(srv.control_addr, "test", b"remote-3d", request).unwrap();
        assert_eq!(conn.dim, 3, "{name}: joined as a 3-D session");
        let base = nalgebra::Vector3::from(sc.master.base);
        let mut master =
            teleop_client::SimMaster3::new(sc.master.chain(), base, sc.master.q0(), sc.operator, sc.run.step_config());
        let refused_before = srv.counters().dropped("wrong_dimension");
        conn.send([0.5, -0.2], [0.0; 2], [0.0; 2]).unwrap();
        let r = teleop_client::drive3(&mut conn, &mut master, sc.run.duration).expect("drive");
        assert!(r.received as f64 > 0.95 * r.sent as f64, "{name}: {} of {} samples back", r.received, r.sent);
        assert!(!r.safe_state_seen, "{name}: the session went to its safe state");
        assert!(r.e12_n_tail > 3000, "{name}: {} tail samples", r.e12_n_tail);
        assert!(r.e12_max_tail < bound, "{name}: served tail ‖e12‖ max {} m (bound {bound})", r.e12_max_tail);
        let session = conn.session;
        // The session list names it and shows its ‖e₁₂‖ (all three components): millimetres,
        // the stream over (the slave holding, the master's last sample extrapolated).
        let listed = teleop_client::list_sessions(srv.control_addr, "test", b"remote-3d").unwrap();
        let info = listed.iter().find(|i| i.session == session).expect("listed");
        assert_eq!(info.scenario, name);
        assert!(info.e12_m.is_some_and(|e| e > 0.0 && e < 0.01), "{name}: listed ‖e12‖ {:?}", info.e12_m);
        conn.leave().unwrap();
        assert_eq!(srv.counters().dropped("wrong_dimension"), refused_before + 1, "{name}: the planar sample");
        let path = dir.join(format!("session-{session:016x}.mcap"));
        let rec = (0..100)
            .find_map(|_| {
                std::thread::sleep(std::time::Duration::from_millis(50));
                teleop_server::record::task::read::<Teleop3>(&path).ok().filter(|r| r.summary.is_some())
            })
            .expect("the recording is closed with its summary");
        let summary = rec.summary.unwrap();
        assert!(rec.ticks.len() as f64 > 0.95 * sc.run.duration * sc.run.rate_hz, "{name}: {} ticks", rec.ticks.len());
        assert!(rec.ticks.windows(2).all(|w| w[1].k == w[0].k + 1), "{name}: ticks missing from the recording");
        assert!(summary.error.is_none(), "{name}: {summary}");
        let names: Vec<&str> = rec.events.iter().map(|e| e.what.as_str()).collect();
        assert_eq!(names.last(), Some(&"ended"), "{name}: {names:?}");
        println!("{name}: served tail ‖e12‖ max {:.3} mm; recorded {summary}", r.e12_max_tail * 1e3);
    }
    srv.stop();
}
