//! The local zero-copy path on real iceoryx2 shared memory, with the driver and device
//! simulators as processes of their own (own clocks): the four master/slave combinations, a
//! killed driver, a burst of late driver samples, corrupt values. Each test has its own
//! iceoryx2 root path and prefix, so that tests run in parallel and leave nothing behind.
//! The tests across processes are judged in up to three runs (`teleop_tests::in_up_to_runs`),
//! each on fresh shared memory: the simulators keep their own clocks, so a stall of the
//! machine within one run is indistinguishable from a fault of the path; a claim that fails
//! every run still fails.

use std::time::{Duration, Instant};
use teleop_core::remote::WatchdogConfig;
use teleop_core::sim::Scenario;
use teleop_protocol::shm::{tick_flags as f, ArmStateMsg, SessionTickMsg};
use teleop_server::serve::{LocalConfig, Server, ServerConfig};
use teleop_server::shm::{DriverEnd, DriverPort, ShmConfig, TickObserver};
use teleop_tests::{bound, delayed_core, headless_between, Delays};

const SECRET: &[u8] = b"shm-test-secret";

fn isolated(name: &str) -> ShmConfig {
    teleop_tests::local::isolated(name)
}

fn assert_clean(cfg: &ShmConfig) {
    teleop_tests::local::assert_clean(cfg)
}

/// A simulator process of the tests' own binary (the code of `driver-sim` and `device-sim`).
struct Sim;

impl Sim {
    fn start(kind: &str, cfg: &ShmConfig, name: &str, scenario: &str, extra: &[&str]) -> teleop_tests::local::Sim {
        teleop_tests::local::Sim::start(env!("CARGO_BIN_EXE_teleop-shm-sim"), kind, cfg, name, scenario, extra)
    }
}

fn server(cfg: &ShmConfig, drivers: &[&str]) -> Server {
    let local = LocalConfig { shm: cfg.clone(), drivers: drivers.iter().map(|d| d.to_string()).collect() };
    Server::start(ServerConfig {
        max_sessions: 8,
        local: Some(local),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .expect("the server starts")
}

fn scenario(file: &str) -> Scenario {
    teleop_server::scenarios::load(teleop_tests::workspace_root().join("scenarios").join(file).to_str().unwrap(), &[])
        .unwrap()
}

/// Every tick of `session` for `seconds`, as a local observer sees it.
fn observe(cfg: &ShmConfig, session: u64, seconds: f64) -> Vec<SessionTickMsg> {
    let node = cfg.node("test-observer").unwrap();
    let mut obs = TickObserver::open(&node, session).unwrap();
    let mut ticks = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        obs.wait(Duration::from_millis(100), |t| ticks.push(*t)).unwrap();
    }
    assert_eq!(obs.invalid, 0, "invalid ticks observed");
    ticks
}

fn norm(v: [f64; 2]) -> f64 {
    v[0].hypot(v[1])
}

/// What a stretch of observed ticks shows.
struct Seen {
    /// Ticks from the first one running the law (not in the safe state) on.
    running: Vec<SessionTickMsg>,
    safe_after_start: usize,
    x_m_span: f64,
}

fn seen(ticks: &[SessionTickMsg]) -> Seen {
    let first = ticks.iter().position(|t| t.flags & f::SAFE_STATE == 0).expect("the law never ran");
    let running = ticks[first..].to_vec();
    let safe_after_start = running.iter().filter(|t| t.flags & f::SAFE_STATE != 0).count();
    let xs: Vec<f64> = running.iter().map(|t| t.x_m[0]).collect();
    let span = xs.iter().cloned().fold(f64::MIN, f64::max) - xs.iter().cloned().fold(f64::MAX, f64::min);
    Seen { running, safe_after_start, x_m_span: span }
}

/// max ‖e₁₂‖ of the running ticks from `a` to `b` s after the law started.
fn e12_between(s: &Seen, a: f64, b: f64) -> f64 {
    let t0 = s.running[0].t;
    s.running.iter().filter(|t| (a..b).contains(&(t.t - t0))).map(|t| norm(t.e12)).fold(0.0, f64::max)
}

/// The served core with a driven slave and no delay is the headless run (to round-off); a tick
/// of delay anywhere in the slave loop (measurement or command) quadruples the steady
/// coordination error, while the master's side barely matters — where a deployment must spend
/// its effort (phase-locking the arm driver to the servo loop), shown with numbers.
#[test]
fn the_law_is_sensitive_to_the_slave_loops_delay() {
    // Pure, but a second of both cores: run alone, not beside a real-time test whose
    // simulators it would starve (that is what one CI run measured: 13.8 mm).
    let _rt = teleop_tests::real_time();
    let sc = scenario("local-device-driver.toml");
    let d = |master, slave, command, force, carried| {
        delayed_core(&sc, Delays { master, slave, command, force, carried }, 3.0, 7.5)
    };
    let headless = headless_between(&sc, 3.0, 7.5);
    // The rows of docs/DESIGN.md's delay table, printed as they are computed.
    let rows = [
        ("none", d(0, 0, 0, 0, false)),
        ("master sample and rendered force, 3 each", d(3, 0, 0, 3, false)),
        ("master sample and rendered force, 5 each", d(5, 0, 0, 5, false)),
        ("slave measurement, 1", d(0, 1, 0, 0, false)),
        ("slave measurement, 1, carried forward", d(0, 1, 0, 0, true)),
        ("torque command, 1", d(0, 0, 1, 0, false)),
        ("slave measurement and command, 1 each", d(0, 1, 1, 0, false)),
        ("every hop, 1", d(1, 1, 1, 1, false)),
        ("every hop, 1, measurement carried forward", d(1, 1, 1, 1, true)),
        ("slave measurement and command, 2 each", d(0, 2, 2, 0, false)),
    ];
    println!("max |e12| over 3–7.5 s: headless {:.3} mm", headless * 1e3);
    for (what, e) in &rows {
        println!("  delay: {what:45} {:.3} mm", e * 1e3);
    }
    let [none, master, _, slave, _, command, _, all, ..] = rows.map(|r| r.1);
    assert!((none - headless).abs() <= 1e-9 * headless.max(1e-3), "the driven core is not the headless run");
    assert!(master < 1.5 * headless, "master-side delay mattered: {master}");
    assert!(slave > 3.0 * headless && command > 3.0 * headless, "slave-loop delay: {slave} {command}");
    assert!(all > slave, "{all}");
}

/// Ticks that ran on a held master sample and on a held slave measurement.
fn held(s: &Seen) -> (usize, usize) {
    let n = |bit| s.running.iter().filter(|t| t.flags & bit != 0).count();
    (n(f::HELD), n(f::SLAVE_HELD))
}

/// Combination local device → arm driver: both simulators in processes of their own, on
/// their own 1 kHz clocks, over shared memory. Once the assist's pull-in is over (from 3 s
/// after the law started) the session holds the coordination of the headless run of the same
/// scenario over the same window up to the path's delay (`bound`: no worse than the served core
/// with two ticks of delay at every hop) — while the assist moves the master along
/// the circle (over 0.15 m), never falling into the safe state once started. The pull-in's
/// own maximum is printed, not asserted: it is where a descheduled simulator shows.
#[test]
fn a_local_device_and_an_arm_driver_reach_the_headless_coordination() {
    let _rt = teleop_tests::real_time();
    let mut run = 0;
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = isolated(&format!("device-driver-{run}"));
        let sc = scenario("local-device-driver.toml");
        let driver = Sim::start("driver-sim", &cfg, "arm0", "local-device-driver.toml", &["--seconds", "12"]);
        let device = Sim::start("device-sim", &cfg, "device0", "local-device-driver.toml", &["--seconds", "12"]);
        let srv = server(&cfg, &[]);
        let id = srv.start_local(sc.clone()).unwrap();
        let ticks = observe(&cfg, id, 8.0);
        srv.stop();
        let s = seen(&ticks);
        let (served, headless) = (e12_between(&s, 3.0, 7.5), bound(&sc, 3.0, 7.5));
        let (transient, headless_transient) = (e12_between(&s, 0.0, 3.0), headless_between(&sc, 0.0, 3.0));
        let driven = s.running.iter().filter(|t| t.flags & f::DRIVER != 0).count();
        let t0 = s.running[0].t;
        let speed = |a: f64, b: f64| {
            s.running.iter().filter(|t| (a..b).contains(&(t.t - t0))).map(|t| norm(t.xd_m)).fold(0.0, f64::max)
        };
        println!("served top master speed 0–3 s {:.3} m/s, 3–7.5 s {:.3} m/s", speed(0.0, 3.0), speed(3.0, 7.5));
        println!(
        "{} ticks observed, {} running, held master {} slave {}; max |e12| 3–7.5 s: served {:.3} mm, headless {:.3} mm; 0–3 s: served {:.3} mm, headless {:.3} mm; x_m span {:.3} m",
        ticks.len(),
        s.running.len(),
        held(&s).0,
        held(&s).1,
        served * 1e3,
        headless * 1e3,
        transient * 1e3,
        headless_transient * 1e3,
        s.x_m_span
    );
        assert!(s.running.len() > 5000, "the law ran only {} ticks", s.running.len());
        assert_eq!(driven, s.running.len(), "ticks not marked as driven");
        assert_eq!(s.safe_after_start, 0, "the running session fell into the safe state");
        assert!(
            s.x_m_span > 0.15,
            "the master hardly moved ({:.3} m): the device did not render the assist",
            s.x_m_span
        );
        assert!(served <= headless, "served coordination {served:.2e} m vs the headless run's bound {headless:.2e} m");
        drop((driver, device));
        assert_clean(&cfg);
    });
}

/// Combination local device → simulated slave, and remote master → arm driver: the two mixed
/// cases coordinate like the headless run (up to the path's delay, `bound`), a remote master
/// may only have a driver the server offers, and a device serves one session at a time. Each
/// combination has its own server and simulator, and is judged in up to three runs
/// (`in_up_to_runs`): the simulator is a process on its own clock, so a stall of the machine
/// within one run is indistinguishable from a fault of the path.
#[test]
fn mixed_combinations_coordinate_and_drivers_are_offered_by_name() {
    let _rt = teleop_tests::real_time();
    let mut run = 0;
    // Local device, simulated slave.
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = isolated(&format!("mixed-device-{run}"));
        let srv = server(&cfg, &[]);
        let device = Sim::start("device-sim", &cfg, "device0", "local-device.toml", &["--seconds", "7"]);
        let sc = scenario("local-device.toml");
        let id = srv.start_local(sc.clone()).unwrap();
        let s = seen(&observe(&cfg, id, 5.0));
        srv.stop();
        drop(device);
        assert_clean(&cfg);
        let (served, headless) = (e12_between(&s, 2.5, 4.5), bound(&sc, 2.5, 4.5));
        println!(
            "device → virtual slave: max |e12| 2.5–4.5 s {:.3} mm (headless {:.3} mm)",
            served * 1e3,
            headless * 1e3
        );
        assert!(s.running.iter().all(|t| t.flags & (f::DRIVER | f::SAFE_STATE) == 0), "driven or safe-state ticks");
        assert!(s.x_m_span > 0.1 && served <= headless, "span {} e12 {served} bound {headless}", s.x_m_span);
    });

    // Remote master, arm driver.
    let text = std::fs::read_to_string(teleop_tests::workspace_root().join("scenarios/remote-driver.toml")).unwrap();
    let mut run = 0;
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = isolated(&format!("mixed-driver-{run}"));
        let srv = server(&cfg, &["arm0"]);
        let driver = Sim::start("driver-sim", &cfg, "arm0", "remote-driver.toml", &["--seconds", "9"]);
        let req = teleop_protocol::control::ScenarioRequest::Toml { text: text.clone() };
        let mut conn = teleop_client::Connection::join(srv.control_addr, "test", SECRET, req).unwrap();
        let sc = scenario("remote-driver.toml");
        let mut master = teleop_client::SimMaster::new(
            sc.master.arm(),
            nalgebra::Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians()),
            sc.operator,
            sc.run.step_config(),
        );
        let report = teleop_client::drive(&mut conn, &mut master, 6.0).unwrap();
        conn.finish().unwrap();
        srv.stop();
        drop(driver);
        assert_clean(&cfg);
        let headless = bound(&sc, 3.0, 6.0);
        println!(
            "remote master → driver: max |e12| over the last quarter {:.3} mm (headless {:.3} mm), safe-state samples {}, client overruns {}",
            report.e12_max_tail * 1e3,
            headless * 1e3,
            report.safe_tail,
            report.client_overruns
        );
        assert_eq!(report.safe_tail, 0, "safe-state samples in the last quarter");
        assert!(report.e12_max_tail <= headless, "{} vs bound {headless}", report.e12_max_tail);
    });

    // A driver the server does not offer, and a device in use.
    let cfg = isolated("mixed-refusals");
    let srv = server(&cfg, &["arm0"]);
    let other = text.replace("driver = \"arm0\"", "driver = \"arm9\"");
    let req = teleop_protocol::control::ScenarioRequest::Toml { text: other };
    match teleop_client::Connection::join(srv.control_addr, "test", SECRET, req) {
        Err(teleop_client::JoinError::Refused { field, reason, .. }) => {
            assert_eq!(field.as_deref(), Some("slave.driver"), "{reason}");
            assert!(reason.contains("arm9"), "{reason}");
        }
        other => panic!("an unoffered driver was not refused: {:?}", other.map(|_| ())),
    }
    srv.start_local(scenario("local-device.toml")).expect("a session on a free device");
    let twice = srv.start_local(scenario("local-device.toml")).expect_err("a device already in use");
    assert!(twice.starts_with("master.device") && twice.contains("in use"), "{twice}");
    srv.stop();
    assert_clean(&cfg);
}

/// The ticks from the one after `k` on.
fn after(ticks: &[SessionTickMsg], k: u64) -> impl Iterator<Item = &SessionTickMsg> {
    ticks.iter().filter(move |t| t.k > k)
}

/// A driver killed with SIGKILL (no clean-up): the session is in the safe state within the
/// watchdog's 30 ticks of the driver's last measurement, the master's force ramps to zero;
/// a restarted driver is re-attached (its dead predecessor's services reaped), the law
/// resumes on it, and once its pull-in is over the session coordinates as the first run does
/// (`bound`).
#[test]
fn a_killed_driver_means_the_safe_state_within_the_watchdog_and_a_restart_reattaches() {
    let _rt = teleop_tests::real_time();
    let mut run = 0;
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = isolated(&format!("kill-{run}"));
        let sc = scenario("local-device-driver.toml");
        let device = Sim::start("device-sim", &cfg, "device0", "local-device-driver.toml", &["--seconds", "20"]);
        let driver = Sim::start("driver-sim", &cfg, "arm0", "local-device-driver.toml", &[]);
        let srv = server(&cfg, &[]);
        let id = srv.start_local(sc).unwrap();
        let node = cfg.node("test-observer").unwrap();
        let mut obs = TickObserver::open(&node, id).unwrap();
        let mut ticks = Vec::new();
        let mut watch = |secs: f64, ticks: &mut Vec<SessionTickMsg>| {
            let start = Instant::now();
            while start.elapsed().as_secs_f64() < secs {
                obs.wait(Duration::from_millis(50), |t| ticks.push(*t)).unwrap();
            }
        };
        watch(3.0, &mut ticks);
        assert!(ticks.iter().any(|t| t.flags & f::SAFE_STATE == 0), "the law never ran before the kill");
        driver.kill();
        watch(1.5, &mut ticks);
        let restarted = Sim::start("driver-sim", &cfg, "arm0", "local-device-driver.toml", &[]);
        // Long enough for the restarted law's 3 s pull-in and then some.
        watch(6.5, &mut ticks);
        srv.stop();
        drop((obs, node));

        let timeout = WatchdogConfig::default_for(1000.0).timeout as u64;
        // The driver's last measurement before the kill: the last tick before the long gap.
        let gap = ticks.windows(2).position(|w| {
            w[1].slave_seq == w[0].slave_seq && after(&ticks, w[0].k).take(500).all(|t| t.slave_seq == w[0].slave_seq)
        });
        let final_seq = ticks[gap.expect("the driver's measurements never stopped")].slave_seq;
        let last = ticks.iter().find(|t| t.slave_seq == final_seq).unwrap();
        let safe = after(&ticks, last.k).find(|t| t.flags & f::SAFE_STATE != 0).expect("no safe state after the kill");
        let ticks_to_safe = safe.k - last.k;
        println!(
            "driver's last measurement used at tick {}, safe state at tick {} ({ticks_to_safe} ticks)",
            last.k, safe.k
        );
        assert!(ticks_to_safe <= timeout, "the safe state came {ticks_to_safe} ticks after the last measurement");
        assert!(ticks_to_safe >= timeout - 1, "the safe state came early ({ticks_to_safe} ticks): not the watchdog");
        let ramp = WatchdogConfig::default_for(1000.0).ramp as u64;
        let quiet = after(&ticks, safe.k + ramp).take(500).map(|t| norm(t.force)).fold(0.0, f64::max);
        assert!(quiet < 1e-9, "the master force did not ramp to zero: {quiet} N");
        // Restarted: new measurements (a new sequence from 1), the law running again.
        let back = after(&ticks, safe.k)
            .find(|t| t.slave_seq != last.slave_seq)
            .expect("the restarted driver was never re-attached");
        let resumed = after(&ticks, back.k).find(|t| t.flags & f::SAFE_STATE == 0).expect("the law never resumed");
        println!("re-attached at tick {} (seq {}), law resumed at tick {}", back.k, back.slave_seq, resumed.k);
        assert!(back.slave_seq < last.slave_seq, "not the restarted driver's sequence");
        // The law restarts from the master with its assist, so its pull-in comes again (about
        // 12 mm at its peak); coordination is judged after it, as in the first run.
        let tail: Vec<_> = after(&ticks, resumed.k + 3000).collect();
        let tail_e12 = tail.iter().map(|t| norm(t.e12)).fold(0.0, f64::max);
        let limit = bound(&scenario("local-device-driver.toml"), 3.0, 7.5);
        println!(
            "{} ticks from 3 s after the law resumed: max |e12| {:.3} mm (bound {:.3} mm)",
            tail.len(),
            tail_e12 * 1e3,
            limit * 1e3
        );
        assert!(tail.len() > 500 && tail.iter().all(|t| t.flags & f::SAFE_STATE == 0));
        assert!(tail_e12 <= limit, "coordination not regained after the restart: {tail_e12}");
        drop((restarted, device));
        assert_clean(&cfg);
    });
}

/// A burst of late driver samples (three 15 ms silences, half the watchdog's timeout): each
/// is held — the law runs on the extrapolated measurement, and each held tick is counted —
/// without a safe state, and the loop is undisturbed: no tick is missing from the observed
/// stream and, from half a second after the burst, the coordination is the headless run's (up
/// to the path's delay, `bound`).
#[test]
fn late_driver_samples_are_held_and_counted() {
    let _rt = teleop_tests::real_time();
    let mut run = 0;
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = isolated(&format!("late-{run}"));
        let sc = scenario("local-device-driver.toml");
        let stalls = ["--stall", "3.0:15", "--stall", "3.5:15", "--stall", "4.0:15", "--seconds", "9"];
        let driver = Sim::start("driver-sim", &cfg, "arm0", "local-device-driver.toml", &stalls);
        let device = Sim::start("device-sim", &cfg, "device0", "local-device-driver.toml", &["--seconds", "9"]);
        let srv = server(&cfg, &[]);
        let id = srv.start_local(sc.clone()).unwrap();
        let ticks = observe(&cfg, id, 7.0);
        srv.stop();
        let s = seen(&ticks);
        // Runs of consecutive held slave measurements.
        // Runs of consecutive held measurements: (length, session time of their first tick).
        let (mut runs, mut run) = (Vec::new(), 0u32);
        for (i, t) in s.running.iter().enumerate() {
            if t.flags & f::SLAVE_HELD != 0 {
                run += 1;
            } else if run > 0 {
                runs.push((run, s.running[i - run as usize].t));
                run = 0;
            }
        }
        // The injected stalls: 15 ms each (give or take the two clocks' phase and a wake-up),
        // 0.5 s apart. A loaded host may add a hiccup of its own; it is held the same way, and
        // printed, but it is not one of the three.
        let stalls: Vec<(u32, f64)> = runs.iter().copied().filter(|&(r, _)| (13..=25).contains(&r)).collect();
        let spaced = stalls
            .windows(3)
            .find(|w| (0.45..0.55).contains(&(w[1].1 - w[0].1)) && (0.45..0.55).contains(&(w[2].1 - w[1].1)));
        let last_stall = spaced.map_or(f64::INFINITY, |w| w[2].1);
        let held: u32 = runs.iter().map(|r| r.0).sum();
        let other: Vec<u32> = runs.iter().map(|r| r.0).filter(|&r| r >= 5 && !(13..=25).contains(&r)).collect();
        let missing = s.running.windows(2).filter(|w| w[1].k != w[0].k + 1).count();
        let during = e12_between(&s, 0.0, f64::INFINITY);
        let after_burst = s.running.iter().filter(|t| t.t > last_stall + 0.5).map(|t| norm(t.e12)).fold(0.0, f64::max);
        let headless = bound(&sc, 3.0, 7.5);
        println!(
        "held runs of 13–25 ticks (length, start): {stalls:?}; other runs of ≥ 5: {other:?}; {held} held ticks in all; {missing} gaps; max |e12| {:.3} mm with the burst, {:.3} mm from 0.5 s after it (bound {:.3} mm)",
        during * 1e3,
        after_burst * 1e3,
        headless * 1e3
    );
        assert!(spaced.is_some(), "no three held runs of 13–25 ticks 0.5 s apart for the three 15 ms stalls: {runs:?}");
        assert_eq!(s.safe_after_start, 0, "a stall shorter than the watchdog put the session in the safe state");
        assert_eq!(missing, 0, "ticks missing from the stream");
        assert!(after_burst <= headless, "coordination after the burst {after_burst} vs bound {headless}");
        let mut driver = driver;
        assert!(driver.wait(), "the driver simulator failed");
        drop(device);
        assert_clean(&cfg);
    });
}

/// The servo side of a driver's blackboard takes only new, valid values: a corrupt one is
/// counted once and never used, one whose sequence goes backwards is dropped and counted, a
/// value already there when the port opens is not new; an unknown driver is simply not there
/// yet, and a second instance of a driver is refused as busy.
#[test]
fn corrupt_and_stale_values_are_counted_and_dropped() {
    let _cpu = teleop_tests::cpu_bound();
    let cfg = isolated("corrupt");
    let servo = cfg.node("servo").unwrap();
    assert!(DriverPort::open(&servo, "nobody").unwrap().is_none(), "a driver that never started");
    let end = DriverEnd::create(&cfg, "c0").unwrap();
    assert!(matches!(DriverEnd::create(&cfg, "c0"), Err(teleop_server::shm::EndError::Busy)), "a second instance");
    end.state.write(ArmStateMsg::at(7, 0, &[0.5, 0.5]));
    let mut port = DriverPort::open(&servo, "c0").unwrap().unwrap();
    assert_eq!(port.state.read(), None, "a value written before the port opened");
    end.state.write(ArmStateMsg::at(8, 0, &[0.1, 0.2]));
    assert_eq!(port.state.read().map(|m| m.q[1]), Some(0.2));
    assert_eq!(port.state.read(), None, "the same value twice");
    end.state.write(ArmStateMsg::at(9, 0, &[f64::NAN, 0.2]));
    assert_eq!(port.state.read(), None);
    assert_eq!(port.state.read(), None, "counted once");
    end.state.write(ArmStateMsg { joints: 9, ..ArmStateMsg::at(10, 0, &[0.1, 0.2]) });
    assert_eq!(port.state.read(), None);
    end.state.write(ArmStateMsg::at(2, 0, &[0.3, 0.2]));
    assert_eq!(port.state.read(), None, "a sequence going backwards");
    end.state.write(ArmStateMsg::at(3, 0, &[0.4, 0.2]));
    assert_eq!(port.state.read().map(|m| m.q[0]), Some(0.4), "followed from its next value");
    assert_eq!((port.state.invalid, port.state.stale, port.state.fresh), (2, 1, 2));
    drop((port, end, servo));
    assert_clean(&cfg);
}

/// A local device's operator releases the dead-man for 0.5 s (the device's `[buttons]`
/// script, published with every sample): the servo loop takes it from the device's payload —
/// the session goes to the safe state, one episode of about that length, and runs again after.
#[test]
fn a_local_devices_dead_man_is_honoured_by_the_servo_loop() {
    let _rt = teleop_tests::real_time();
    let mut run = 0;
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = isolated(&format!("local-deadman-{run}"));
        let srv = server(&cfg, &[]);
        let script = ["--set", "buttons.deadman_released=[[3.0, 3.5]]", "--seconds", "8"];
        let device = Sim::start("device-sim", &cfg, "device0", "local-device.toml", &script);
        let id = srv.start_local(scenario("local-device.toml")).unwrap();
        let ticks = observe(&cfg, id, 6.0);
        srv.stop();
        drop(device);
        let s = seen(&ticks);
        let safe: Vec<&SessionTickMsg> = s.running.iter().filter(|t| t.flags & f::SAFE_STATE != 0).collect();
        let span = safe.last().map_or(0.0, |l| l.t - safe[0].t);
        println!("{} safe-state ticks over {span:.3} s", safe.len());
        // Released for 500 ms, then the re-synchronisation (the slave held near the master).
        assert!((450..700).contains(&safe.len()) && span < 0.7, "{} safe ticks over {span} s", safe.len());
        assert!(s.running.last().is_some_and(|t| t.flags & f::SAFE_STATE == 0), "not running again");
        assert_clean(&cfg);
    });
}
