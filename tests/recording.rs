//! A session's recording holds exactly what the session computed, and readers that share no
//! code with the server (Python `mcap` + `mcap-ros2-support`) decode it.

use std::path::{Path, PathBuf};
use std::process::Command;
use teleop_core::sim::scenario::builtin;
use teleop_core::sim::{Scenario, Summary, Tick};
use teleop_server::record::{self, Recorder};
use teleop_tests as support;

const TICKS: usize = 4000;

fn scenario() -> Scenario {
    let mut sc = Scenario::from_toml(builtin("umif-assist").expect("built-in umif-assist")).unwrap();
    sc.run.duration = 2.0;
    sc.run.rate_hz = 2000.0;
    sc
}

/// Runs the scenario, recording every tick through `Recorder`, and keeps the ticks in memory.
fn record_run(sc: &Scenario, path: &Path) -> (Vec<Tick>, Summary) {
    let mut rec = Recorder::create(path, sc).unwrap();
    let mut ticks = Vec::new();
    let summary = teleop_core::sim::run(
        sc,
        |t| {
            rec.write(t).unwrap();
            ticks.push(*t);
        },
        |_| {},
    );
    assert!(summary.completed(), "{summary}");
    assert_eq!(rec.finish(&summary).unwrap(), ticks.len() as u64);
    (ticks, summary)
}

/// Unique per process, so the debug and release test binaries may run at the same time.
fn scratch(name: &str) -> PathBuf {
    support::scratch(&format!("{name}-{}", std::process::id()))
}

fn bits(t: &Tick) -> Vec<u64> {
    let mut v = vec![t.k, t.t.to_bits(), t.assist as u64, t.passivity.to_bits()];
    for a in [
        &t.q_m, &t.qd_m, &t.q_s, &t.qd_s, &t.x_m, &t.xd_m, &t.x_s, &t.xd_s, &t.f_h, &t.f_e, &t.t1, &t.t2, &t.tau_m,
        &t.tau_s, &t.e11, &t.e12, &t.xi,
    ] {
        v.extend(a.iter().map(|x| x.to_bits()));
    }
    v.extend(t.xi_full.iter().chain(&t.f_hat).map(|x| x.to_bits()));
    v
}

#[test]
fn a_recorded_session_reads_back_bit_for_bit_here_and_in_python() {
    let sc = scenario();
    let dir = scratch("recording");
    let path = dir.join("umif-assist.mcap");
    let before = record::wall_clock_ns();
    let (ticks, summary) = record_run(&sc, &path);
    let after = record::wall_clock_ns();
    assert_eq!(ticks.len(), TICKS);

    // (a) our reader
    let rec = record::read(&path).unwrap();
    assert_eq!(rec.ticks.len(), TICKS);
    for (a, b) in ticks.iter().zip(&rec.ticks) {
        assert_eq!(bits(a), bits(b), "tick {} differs after the round trip", a.k);
    }
    assert_eq!(rec.scenario.as_ref(), Some(&sc), "the scenario does not round-trip");
    let json: serde_json::Value = serde_json::from_str(rec.summary_json.as_deref().unwrap()).unwrap();
    assert_eq!(json["ticks"], summary.ticks);

    // (b) an independent reader
    let script = support::workspace_root().join("tests/py/check_recording.py");
    let out = Command::new(support::python())
        .arg(&script)
        .arg(&path)
        .arg(TICKS.to_string())
        .output()
        .expect("run the Python checker");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "check_recording.py failed ({}):\n{stderr}{stdout}", out.status);
    let report: serde_json::Value = serde_json::from_str(stdout.trim())
        .unwrap_or_else(|e| panic!("the checker's report is not JSON ({e}): {stdout}"));
    assert_eq!(report["count"], TICKS);
    assert_eq!(report["first_tick"], 0);
    assert_eq!(report["last_tick"], TICKS - 1);
    // Python's floats are the same doubles: equal, not close.
    assert_eq!(report["first_x_m"], serde_json::json!(ticks[0].x_m));
    assert_eq!(report["last_e12"], serde_json::json!(ticks[TICKS - 1].e12));
    // The CRTK view, at the scenario's record.crtk_hz (100 Hz by default), each message equal to
    // its tick (the checker compares them field by field).
    let every = sc.record.view_every(sc.run.rate_hz) as usize;
    assert_eq!(every as f64, (sc.run.rate_hz / 100.0).round());
    let views = report["views"].as_object().expect("the view counts");
    assert_eq!(views.len(), 10, "{views:?}");
    for (topic, n) in views {
        assert_eq!(n.as_u64(), Some(TICKS.div_ceil(every) as u64), "{topic}");
    }
    // Log times on the wall clock: the recording began while this test ran (the checker has
    // checked every log time against that origin plus its tick's session time).
    let origin = report["origin_unix_ns"].as_u64().expect("the clock's origin");
    assert!((before..=after).contains(&origin), "origin {origin} ns outside the run's [{before}, {after}] ns");
    // The scene for Foxglove's 3D panel at record.scene_hz (30 Hz: every 67th tick at 2 kHz), each
    // drawing its tick (the checker compares the arms, arrows and target with it).
    let scene_every = sc.record.scene_every(sc.run.rate_hz) as usize;
    assert_eq!(scene_every, 67);
    for topic in ["/teleop/scene", "/teleop/tf"] {
        assert_eq!(report["scene"][topic].as_u64(), Some(TICKS.div_ceil(scene_every) as u64), "{topic}");
    }

    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_truncated_recording_is_an_error_not_a_panic() {
    let mut sc = scenario();
    sc.run.duration = 0.5;
    let dir = scratch("recording-truncated");
    let path = dir.join("whole.mcap");
    record_run(&sc, &path);
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.join("half.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();

    let err = record::read(&cut).expect_err("half a recording was read as a whole one");
    let msg = format!("{err:#}");
    assert!(msg.contains("half.mcap"), "the error does not name the file: {msg}");

    let _ = std::fs::remove_dir_all(&dir);
}
