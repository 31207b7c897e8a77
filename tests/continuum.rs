//! Chapter 3's joint-tracking experiment on the OCTARM-like plant: the comparison of Table 3.1,
//! the network's boundedness over a long run, and the band the tracking error settles in.

use teleop_core::continuum::{run, ContinuumScenario, RunSummary, Which};

fn scenario(sets: &[&str]) -> ContinuumScenario {
    let text = teleop_core::continuum::scenario::builtin("continuum-table").unwrap();
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    ContinuumScenario::from_toml(&teleop_core::sim::scenario::apply_sets(text, &sets).unwrap()).unwrap()
}

fn table(sc: &ContinuumScenario) -> Vec<RunSummary> {
    Which::ALL.iter().map(|&w| run(sc, w, |_| {})).collect()
}

/// Table 3.1's ordering holds on the plant: M_e(with f̂) < M_e(without f̂) < M_e(PID), for the
/// network entering (3.25) integrated (as printed) and directly (Patre et al.). The PID is
/// (3.25)'s own linear part, so the first ratio is what the sign term adds and the second what
/// the network adds.
#[test]
fn table_3_1_ordering_holds() {
    let _cpu = teleop_tests::cpu_bound();
    for entry in ["integrated", "direct"] {
        let sc = scenario(&[&format!("nn.entry=\"{entry}\"")]);
        let r = table(&sc);
        assert!(r.iter().all(|s| s.failed.is_none()), "{r:?}");
        let (pid, rise, nn) = (&r[0], &r[1], &r[2]);
        println!(
            "nn.entry = {entry}: M_e PID {:.1}, without f̂ {:.1}, with f̂ {:.2} cm²·s (thesis 2835.7, 256.2, 58.2); ratios {:.2} (thesis 11.07) and {:.2} (thesis 4.40); M_u {:.3e}, {:.3e}, {:.3e} psi²·s (thesis 1.369e6, 2.046e6, 2.069e6)",
            pid.m_e,
            rise.m_e,
            nn.m_e,
            pid.m_e / rise.m_e,
            rise.m_e / nn.m_e,
            pid.m_u,
            rise.m_u,
            nn.m_u
        );
        assert!(nn.m_e < rise.m_e && rise.m_e < pid.m_e, "the ordering of Table 3.1 does not hold");
    }
}

/// Over ten minutes (almost nineteen periods of the trajectory) the network's weights and
/// output stay bounded — far inside the bound the leakage guarantees, ‖Ŵ‖ ≤ γ₁ ‖σ̄‖ ‖sat‖ / α_ω
/// — and stop growing once learned: the second half's largest ‖Ŵ‖, ‖V̂‖, ‖f̂‖ are no larger
/// than the first half's (within 1 %). No error accumulates after the first period either.
#[test]
fn the_network_stays_bounded_over_a_long_run() {
    let _cpu = teleop_tests::cpu_bound();
    let sc = scenario(&["run.duration=600.0"]);
    let half = 300.0;
    let (mut first, mut second) = ([0.0f64; 3], [0.0f64; 3]);
    let mut m_e_after_64 = 0.0;
    let h = 1.0 / sc.run.rate_hz;
    let s = run(&sc, Which::RiseNn, |t| {
        let v = [t.w_norm, t.v_norm, t.f_hat.norm()];
        let into = if t.t < half { &mut first } else { &mut second };
        for i in 0..3 {
            into[i] = into[i].max(v[i]);
        }
        if t.t >= 64.0 {
            m_e_after_64 += t.e1.norm_squared() * h;
        }
    });
    let g = sc.nn;
    let w_bound = g.gamma1 * (teleop_core::continuum::controller::HIDDEN as f64).sqrt() * g.sat * 3.0 / g.alpha_w;
    println!(
        "max ‖Ŵ‖ {:.3} / {:.3}, ‖V̂‖ {:.3} / {:.3}, ‖f̂‖ {:.2} / {:.2} psi (first / second five minutes); leakage bound on ‖Ŵ‖ {w_bound:.3e}; M_e {:.3} cm²·s, of which {:.4} after 64 s",
        first[0], second[0], first[1], second[1], first[2], second[2], s.m_e, m_e_after_64
    );
    assert!(s.failed.is_none());
    assert!(second.iter().all(|v| v.is_finite()));
    assert!(first[0] < w_bound && second[0] < w_bound);
    for i in 0..3 {
        assert!(second[i] <= first[i] * 1.01, "grew in the second half: {:?} vs {:?}", second, first);
    }
    assert!(m_e_after_64 < 0.01 * s.m_e, "error keeps accumulating after the first periods: {m_e_after_64}");
}

/// The thesis (Figure 3.7): with the network the tracking error settles out to ±0.5 cm. On the
/// plant it settles well inside that band (every actuator over the last 16 s of the 64 s run),
/// while without the network it does not.
#[test]
fn with_the_network_the_error_settles_within_half_a_centimetre() {
    let _cpu = teleop_tests::cpu_bound();
    let r = table(&scenario(&[]));
    println!(
        "max |e₁| over the last {} s: PID {:.3} cm, without f̂ {:.3} cm, with f̂ {:.4} cm",
        r[2].tail, r[0].e1_max_tail, r[1].e1_max_tail, r[2].e1_max_tail
    );
    assert!(r[2].e1_max_tail <= 0.5, "with f̂: {} cm", r[2].e1_max_tail);
    assert!(r[1].e1_max_tail > 0.5 && r[0].e1_max_tail > 0.5, "without the network the band is met too");
}

/// Bad scenario values are refused with the field named, never a panic or a NaN run.
#[test]
fn bad_values_are_refused_with_the_field() {
    let _cpu = teleop_tests::cpu_bound();
    let text = teleop_core::continuum::scenario::builtin("continuum-table").unwrap();
    for (set, field) in [
        ("run.rate_hz=0.0", "run.rate_hz"),
        ("nn.eps=0.0", "nn.eps/sat"),
        ("arm.mass=[0.05, -1.0, 0.01]", "arm.mass"),
        ("rise.lambda1=nan", "rise.lambda1/lambda2"),
        ("arm.linear_share=2.0", "arm.linear_share"),
    ] {
        let t = teleop_core::sim::scenario::apply_sets(text, &[set.to_string()]).unwrap();
        let e = ContinuumScenario::from_toml(&t).expect_err(set).to_string();
        assert!(e.starts_with(field), "{set}: {e}");
    }
}

/// A run recorded to MCAP reads back tick for tick, bit for bit, with its scenario and summary;
/// the independent Python reader (`mcap` + `mcap-ros2-support`) decodes every tick, finds the
/// pressures within the valves' range and recomputes M_e and M_u from the ticks to the
/// summary's figures; figures 3.6–3.8 are drawn from the file.
#[test]
fn a_recorded_run_is_read_back_by_an_independent_reader_and_plotted() {
    let _cpu = teleop_tests::cpu_bound();
    use teleop_server::record::continuum;
    let sc = scenario(&["run.duration=8.0"]);
    let dir = teleop_tests::scratch("continuum-record");
    let path = dir.join("rise-nn.mcap");
    let rec = teleop_server::record::Recorder::<teleop_core::continuum::ContinuumTick>::create_for(
        &path,
        &sc.to_toml(),
        sc.run.rate_hz,
    )
    .unwrap();
    let thread = teleop_server::record::RecorderThread::start(rec).unwrap();
    let mut live = Vec::new();
    let summary = run(&sc, Which::RiseNn, |t| {
        thread.send(*t);
        live.push(*t);
    });
    assert_eq!(thread.finish(&summary).unwrap(), 4000);
    let back = continuum::read(&path).unwrap();
    assert_eq!(back.ticks, live, "the recording is not the run, tick for tick");
    assert_eq!(back.summary.as_ref(), Some(&summary));
    assert_eq!(back.scenario, sc);
    let out = std::process::Command::new(teleop_tests::python())
        .arg(teleop_tests::workspace_root().join("tests/py/check_continuum.py"))
        .arg(&path)
        .output()
        .unwrap();
    assert!(out.status.success(), "python reader: {}", String::from_utf8_lossy(&out.stderr));
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    println!("python: {report}");
    assert_eq!(report["count"], 4000);
    assert_eq!(report["controller"], "rise_nn");
    let rel = |a: f64, b: f64| (a - b).abs() / b.abs();
    assert!(rel(report["m_e"].as_f64().unwrap(), summary.m_e) < 1e-9);
    assert!(rel(report["m_u"].as_f64().unwrap(), summary.m_u) < 1e-9);
    let q: Vec<u64> = serde_json::from_value(report["last_q_bits"].clone()).unwrap();
    assert_eq!(q, live.last().unwrap().q.iter().map(|v| v.to_bits()).collect::<Vec<_>>());
    let files =
        teleop_server::plot::continuum::figures(&back, &dir.join("figures"), teleop_server::plot::Format::Svg).unwrap();
    let names: Vec<String> = files.iter().map(|f| f.file_name().unwrap().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["fig3_06_lengths.svg", "fig3_07_tracking_error.svg", "fig3_08_pressure.svg"]);
    assert!(files.iter().all(|f| std::fs::metadata(f).unwrap().len() > 10_000), "empty figures");
}

/// The experiment as a served task: a supervisor opens it (stopped, at rest), starts it, pauses
/// it and lets it finish; every task sample it received is the headless run's tick, bit for
/// bit (lengths, rates, desired lengths, pressures), the session's recording is the headless
/// run tick for tick with the same summary, and its events are started, paused, started,
/// completed, finished, ended.
#[test]
fn the_experiment_served_as_a_task_is_the_headless_run() {
    let _rt = teleop_tests::real_time();
    let sc = scenario(&["run.duration=3.0"]);
    let teleop_tests::ServedTask { seen, paused_at, finished, recording } =
        teleop_tests::serve_task("continuum-task", &sc.to_toml(), 500.0);

    let mut headless = Vec::new();
    let summary = run(&sc, Which::RiseNn, |t| headless.push(*t));
    assert_eq!(finished, headless.len() as u64 - 1);
    let moving: Vec<_> = seen.iter().filter(|s| s.state.running).collect();
    assert!(moving.len() > 500, "only {} task samples while running", moving.len());
    for s in &moving {
        let h = &headless[s.tick as usize];
        let same = |a: &[f64; 9], b: &teleop_core::continuum::controller::Q| {
            a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits())
        };
        assert!(
            s.joints == 9 && same(&s.q, &h.q) && same(&s.qd, &h.qd) && same(&s.q_d, &h.q_d) && same(&s.tau, &h.u),
            "tick {} differs",
            s.tick
        );
    }
    let rec = teleop_server::record::continuum::read(&recording).unwrap();
    assert_eq!(rec.ticks, headless, "the served recording is not the headless run");
    assert_eq!(rec.summary.as_ref(), Some(&summary));
    let events: Vec<(&str, u64)> = rec.events.iter().map(|e| (e.what.as_str(), e.tick)).collect();
    let names: Vec<&str> = events.iter().map(|e| e.0).collect();
    assert_eq!(names, ["started", "paused", "started", "completed", "finished", "ended"], "{events:?}");
    println!(
        "{} samples while running, paused at tick {paused_at}, finished at tick {}; events {events:?}",
        moving.len(),
        finished
    );
}

fn grasp_scenario(sets: &[&str]) -> teleop_core::continuum::grasp::GraspScenario {
    let text = teleop_core::continuum::grasp::BUILTIN;
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    teleop_core::continuum::grasp::GraspScenario::from_toml(
        &teleop_core::sim::scenario::apply_sets(text, &sets).unwrap(),
    )
    .unwrap()
}

/// A grasp run: its summary and its last tick.
fn grasp(sets: &[&str]) -> (teleop_core::continuum::grasp::GraspSummary, teleop_core::continuum::grasp::GraspTick) {
    let sc = grasp_scenario(sets);
    let mut last = None;
    let s = teleop_core::continuum::grasp::run(&sc, |t| last = Some(*t));
    println!("{sets:?}\n{s}");
    (s, last.expect("the run ticked"))
}

/// The continuum whole-arm grasp the thesis planned and never ran completes: the end effector
/// goes over the object and round it, the body follows, the stop rule fires, and the arm holds
/// its body along more than half the object (within 2 cm of the contact radius) for the
/// settle time, never more than 0.5 cm into it, in its plane to round-off.
#[test]
fn the_continuum_grasp_completes() {
    let _rt = teleop_tests::real_time(); // seconds of both cores beside the served task test
    let sc = grasp_scenario(&[]);
    let (s, last) = grasp(&[]);
    assert!(s.completed(&sc.goal), "the grasp did not complete: {s:?}");
    let stop = s.stopped_at.unwrap();
    assert!((last.t - stop - sc.run.settle).abs() < 0.01, "the run ended at {} s, not settle after the stop", last.t);
    assert!(
        s.wrap_deg >= 180.0 && last.touching >= 2,
        "the body lies along {}°, {} samples touching",
        s.wrap_deg,
        last.touching
    );
    assert!(s.max_depth < sc.goal.max_depth, "the backbone went {} cm into the contact radius", s.max_depth);
    assert!(s.out_of_plane_max < 1e-9, "the arm left the grasp plane by {} cm", s.out_of_plane_max);
    assert!(s.e1_max_approach < 5.0, "the approach tracked to {} cm", s.e1_max_approach);
    assert!(last.beta_norm <= sc.planner.eta0 * 1.05, "the grasp loosened after the stop: ‖β‖ = {}", last.beta_norm);
}

/// Finding: the leak −εw of (3.20)'s first stage pulls every length towards zero, in the null
/// space too where nothing opposes it. With ε = 0.01 (the Chapter 2 experiment's value), about
/// 0.3 cm/s at these lengths, it outruns the planner: every q_d ends at the bottom of its stroke
/// and the arm sits straight at its shortest while X_d circles on. ε = 10⁻⁴ ("very close to
/// zero", as the text asks) does not.
#[test]
fn a_filter_leak_of_one_percent_collapses_the_arm() {
    let _rt = teleop_tests::real_time();
    let sets = ["planner.filter_eps=0.01"];
    let (s, last) = grasp(&sets);
    assert!(s.stopped_at.is_none() && s.wrap_deg < 1.0, "the grasp went on: {s:?}");
    let sc = grasp_scenario(&sets);
    for j in 0..9 {
        let lo = sc.planner.stroke(teleop_plants::continuum::section(j)).0;
        assert!(last.q_d[j] <= lo + 1e-9, "actuator {} kept q_d = {} above its lowest {lo}", j + 1, last.q_d[j]);
    }
}

/// Finding: (3.20) as printed, ε/(s + ε) with ε = 0.01 and the gains scaled by 1/ε so that the
/// loop is the shipped one, wraps the body round the object but never brings ‖β‖ down to η₀:
/// the stop rule does not fire and the grasp is not completed.
#[test]
fn the_printed_filter_reading_never_reaches_the_stop() {
    let _rt = teleop_tests::real_time();
    let printed = [
        "planner.filter_reading=\"printed\"",
        "planner.filter_eps=0.01",
        "planner.k_e=[200.0, 200.0]",
        "planner.sat=300.0",
        "planner.k_m=200.0",
        "planner.k_n=1.0e-2",
    ];
    let sc = grasp_scenario(&printed);
    let (s, _) = grasp(&printed);
    assert!(s.first_contact.is_some() && s.stopped_at.is_none() && !s.completed(&sc.goal), "{s:?}");
}

/// Finding: stopping only the field (Ẋ_d = 0, Chapter 2's rule) leaves X_d where the tip, held
/// by the object, cannot go; the planner keeps pushing and the grasp loosens after the stop.
#[test]
fn stopping_only_the_field_loosens_the_grasp() {
    let _rt = teleop_tests::real_time();
    let (held, held_last) = grasp(&[]);
    let (field, field_last) = grasp(&["planner.stop=\"field\""]);
    assert!(field.stopped_at.is_some());
    assert!(
        field_last.beta_norm > 1.5 * held_last.beta_norm && field.e1_max_grasp > 1.5 * held.e1_max_grasp,
        "field-only stop: ‖β‖ {} vs {}, max |e1| {} vs {}",
        field_last.beta_norm,
        held_last.beta_norm,
        field.e1_max_grasp,
        held.e1_max_grasp
    );
}

/// The continuum grasp served as a task is the headless run bit for bit — samples, recording
/// and summary — while a supervisor starts, pauses and resumes it (3 s of it: the served task
/// runs in real time; the headless tests show where the whole run goes).
#[test]
fn the_grasp_served_as_a_task_is_the_headless_run() {
    let _rt = teleop_tests::real_time();
    let sc = grasp_scenario(&["run.duration=3.0"]);
    let teleop_tests::ServedTask { seen, finished, recording, .. } =
        teleop_tests::serve_task("continuum-grasp-task", &sc.to_toml(), 500.0);

    let mut headless = Vec::new();
    let summary = teleop_core::continuum::grasp::run(&sc, |t| headless.push(*t));
    assert_eq!(finished, headless.len() as u64 - 1);
    let moving: Vec<_> = seen.iter().filter(|s| s.state.running).collect();
    assert!(moving.len() > 400, "only {} task samples while running", moving.len());
    for s in &moving {
        let h = &headless[s.tick as usize];
        let same = |a: &[f64; 9], b: &teleop_core::continuum::controller::Q| {
            a.iter().zip(b.iter()).all(|(x, y)| x.to_bits() == y.to_bits())
        };
        let m = teleop_core::continuum::grasp::metrics(h);
        assert!(
            s.joints == 9 && same(&s.q, &h.q) && same(&s.q_d, &h.q_d) && same(&s.tau, &h.u) && s.metrics == m,
            "tick {} differs",
            s.tick
        );
    }
    assert!(teleop_server::record::continuum_grasp::is_continuum_grasp_recording(&recording));
    let rec = teleop_server::record::continuum_grasp::read(&recording).unwrap();
    assert_eq!(rec.ticks, headless, "the served recording is not the headless run");
    assert_eq!(rec.summary.as_ref(), Some(&summary));
    let names: Vec<&str> = rec.events.iter().map(|e| e.what.as_str()).collect();
    // 3 s is the approach only: the task finishes without completing the grasp.
    assert_eq!(names, ["started", "paused", "started", "finished", "ended"], "{:?}", rec.events);
}

/// A headless grasp recording is read back by the independent reader (Python `mcap`), which
/// finds every tick and recomputes the summary's stop time, first contact, deepest contact
/// and final wrap from the ticks; the figures are drawn from the recording.
#[test]
fn a_grasp_recording_is_read_back_by_an_independent_reader_and_plotted() {
    use teleop_core::continuum::grasp::GraspTick;
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("continuum-grasp-record");
    let sc = grasp_scenario(&[]);
    let path = dir.join("continuum-grasp.mcap");
    let rec = teleop_server::record::RecorderThread::start(
        teleop_server::record::Recorder::<GraspTick>::create_for(&path, &sc.to_toml(), sc.run.rate_hz).unwrap(),
    )
    .unwrap();
    let mut n = 0u64;
    let summary = teleop_core::continuum::grasp::run(&sc, |t| {
        rec.send(*t);
        n += 1;
    });
    rec.finish(&summary).unwrap();
    let back = teleop_server::record::continuum_grasp::read(&path).unwrap();
    assert_eq!(back.ticks.len() as u64, n);
    assert_eq!(back.summary.as_ref(), Some(&summary));
    let out = std::process::Command::new(teleop_tests::python())
        .arg(teleop_tests::workspace_root().join("tests/py/check_continuum_grasp.py"))
        .arg(&path)
        .output()
        .expect("run python");
    let stdout = String::from_utf8_lossy(&out.stdout);
    println!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "the independent reader disagreed");
    assert!(stdout.contains(&format!("ticks {n}")), "{stdout}");
    let figures =
        teleop_server::plot::continuum_grasp::figures(&back, &dir.join("plots"), teleop_server::plot::Format::Png)
            .unwrap();
    assert_eq!(figures.len(), 3);
    assert!(figures.iter().all(|f| std::fs::metadata(f).is_ok_and(|m| m.len() > 10_000)), "{figures:?}");
}
