//! The operator's side of a served session, end to end on real sockets: the dead-man and the
//! clutch as the server honours them, and devices on the client's host.
//!
//! Real time (seconds each, one at a time); they assert states, events and counts, never times.

use nalgebra::Vector2;
use teleop_client::device::{Device, Read};
use teleop_client::{Connection, SimDevice};
use teleop_core::sim::{scenario, Scenario};
use teleop_protocol::control::ScenarioRequest;
use teleop_protocol::ServerSample;
use teleop_server::serve::{Server, ServerConfig};

const SECRET: &[u8] = b"test-secret";

fn with_buttons(name: &str, script: &str) -> Scenario {
    let text = format!("{}\n[buttons]\n{script}\n", scenario::builtin(name).unwrap());
    let sc = Scenario::from_toml(&text).unwrap();
    sc.validate().unwrap();
    sc
}

fn recording_server(dir: &std::path::Path) -> Server {
    Server::start(ServerConfig {
        record_dir: Some(dir.to_path_buf()),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .expect("server starts")
}

use teleop_tests::served::Served;

/// Streams `device` for `seconds` into a session of `sc`, as `teleop-client run` does, keeping
/// every server sample.
fn serve(srv: &Server, sc: &Scenario, device: &mut dyn Device, seconds: f64) -> Served {
    serve_with(srv, sc, device, seconds, &mut |_| {})
}

/// As [`serve`], calling `hook(t)` at every client tick.
fn serve_with(srv: &Server, sc: &Scenario, device: &mut dyn Device, seconds: f64, hook: &mut dyn FnMut(f64)) -> Served {
    let request = ScenarioRequest::Toml { text: sc.to_toml() };
    let conn = Connection::join(srv.control_addr, "test", SECRET, request).expect("join");
    teleop_tests::served::drive(conn, device, seconds, hook)
}

/// The first master sequence number whose buttons satisfy `pred`.
fn first_sent(s: &Served, pred: impl Fn(&teleop_core::buttons::Buttons) -> bool) -> u64 {
    s.sent.iter().find(|(_, b)| pred(b)).expect("no such sample sent").0
}

fn finish(s: Served, srv: Server, dir: &std::path::Path) -> (Vec<String>, teleop_server::record::Recording) {
    let Served { mut conn, .. } = s;
    let events: Vec<String> = conn.events().unwrap().into_iter().map(|e| e.what).collect();
    let session = conn.session;
    conn.finish().unwrap();
    srv.stop();
    let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).expect("recording");
    (events, rec)
}

/// A trainee releases the dead-man switch at 2 s and presses it at 2.5 s, served: the server
/// sample of the first tick that took a sample sent after the release is in the safe state and
/// says why (no earlier one does), the samples of the released time carry no force once the
/// ramp is down, and the session resumes after it. Both edges are events on the client's
/// connection and in the recording.
#[test]
fn a_served_dead_man_is_the_safe_state_from_the_tick_that_takes_it_and_is_recorded() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("served-deadman");
    let srv = recording_server(&dir);
    let sc = with_buttons("umif-trainee-assist", "deadman_released = [[2.0, 2.5]]");
    let mut device = SimDevice::of(&sc);
    let s = serve(&srv, &sc, &mut device, 4.0);
    let released = first_sent(&s, |b| !b.deadman);
    let pressed = s.sent.iter().find(|(q, b)| *q > released && b.deadman).unwrap().0;
    let first = s.samples.iter().find(|x| x.echo_seq >= released).expect("a sample after the release");
    // The server takes the newest sample each tick: the first tick to take one sent after the
    // release (two may arrive in one tick) is in the safe state.
    assert!(
        first.state.deadman_released && first.state.safe_state,
        "the tick that took seq {released} (echo {}): {:?}",
        first.echo_seq,
        first.state
    );
    assert!(s
        .samples
        .iter()
        .filter(|x| x.echo_seq < released)
        .all(|x| !x.state.deadman_released && !x.state.safe_state));
    let during: Vec<_> = s.samples.iter().filter(|x| x.echo_seq >= released + 35 && x.echo_seq < pressed).collect();
    assert!(during.len() > 400, "{} samples while released", during.len());
    assert!(during.iter().all(|x| x.state.safe_state && x.force[..2] == [0.0, 0.0]), "a force on an absent hand");
    let tail = &s.samples[s.samples.len() - 500..];
    assert!(tail.iter().all(|x| !x.state.safe_state), "never resumed");
    let (events, rec) = finish(s, srv, &dir);
    let order = ["deadman_released", "safe_state", "deadman_pressed", "resumed"];
    let seen: Vec<&str> = events.iter().map(String::as_str).filter(|e| order.contains(e)).collect();
    assert_eq!(seen, order, "the client's events: {events:?}");
    let recorded: Vec<&str> = rec.events.iter().map(|e| e.what.as_str()).filter(|e| order.contains(e)).collect();
    assert_eq!(recorded, order, "the recording's events");
}

/// The largest tick-to-tick change of T₁ and of T₂ in recorded ticks [from, to) (session ticks).
fn steps(ticks: &[teleop_core::sim::Tick], from: u64, to: u64) -> (f64, f64) {
    ticks.windows(2).filter(|w| w[1].k >= from && w[1].k < to).fold((0.0f64, 0.0f64), |(a, b), w| {
        let d = |x: [f64; 2], y: [f64; 2]| (Vector2::from(x) - Vector2::from(y)).norm();
        (a.max(d(w[1].t1, w[0].t1)), b.max(d(w[1].t2, w[0].t2)))
    })
}

/// The clutch pressed over [2, 3) s of a served trainee session: the master moves, the slave
/// holds within 1 mm of where its stop ends, the session is never in the safe state, the
/// master is re-indexed onto the slave at the release (‖e₁₂‖ < 0.5 mm there), and over the 10
/// ticks after each switch no change of T₁ or T₂ (from the recording) is larger than the
/// largest of the same served session without the clutch while its law runs.
#[test]
fn a_served_clutch_holds_the_slave_and_re_indexes_without_a_step() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("served-clutch");
    let base = {
        let srv = recording_server(&dir);
        let sc = scenario::builtin("umif-trainee-assist").map(|t| Scenario::from_toml(t).unwrap()).unwrap();
        let s = serve(&srv, &sc, &mut SimDevice::of(&sc), 5.0);
        finish(s, srv, &dir).1
    };
    // Its steady operation: after the first half second (where the law takes over from the
    // slave's hold when the first master sample arrives), and with the law running — a client
    // woken late on a busy machine can trip the watchdog, and the re-synchronisation after it
    // is another switch, not this one.
    let running: Vec<_> = base.ticks.iter().filter(|t| t.k >= 500 && !t.safe_state).copied().collect();
    let (b1, b2) = running.windows(2).filter(|w| w[1].k == w[0].k + 1).fold((0.0f64, 0.0f64), |(a, b), w| {
        let d = |x: [f64; 2], y: [f64; 2]| (Vector2::from(x) - Vector2::from(y)).norm();
        (a.max(d(w[1].t1, w[0].t1)), b.max(d(w[1].t2, w[0].t2)))
    });
    let srv = recording_server(&dir);
    let sc = with_buttons("umif-trainee-assist", "clutch = [[2.0, 3.0]]");
    let s = serve(&srv, &sc, &mut SimDevice::of(&sc), 5.0);
    // A safe state here can only be the watchdog's (a client woken late on a busy machine).
    let unexplained = s.samples.iter().filter(|x| x.state.safe_state && !x.state.watchdog).count();
    assert_eq!(unexplained, 0, "the clutch is not a safe state");
    assert!(s.samples.iter().any(|x| x.state.clutched), "no sample says clutched");
    let (events, rec) = finish(s, srv, &dir);
    let tick_of = |what: &str| rec.events.iter().find(|e| e.what == what).unwrap_or_else(|| panic!("no {what}")).tick;
    let (press, release) = (tick_of("clutch_pressed"), tick_of("clutch_released"));
    assert!(events.contains(&"clutch_pressed".to_string()) && events.contains(&"clutch_released".to_string()));
    let at = |k: u64| *rec.ticks.iter().find(|t| t.k == k).unwrap();
    let (p, r) = (at(press), at(release - 1));
    let hold = Vector2::from(p.x_s) + Vector2::from(p.xd_s) * 0.1;
    let master_moved = (Vector2::from(r.x_m) - Vector2::from(p.x_m)).norm();
    let slave_off = (Vector2::from(r.x_s) - hold).norm();
    let reindexed = Vector2::from(at(release).e12).norm();
    println!(
        "clutch ticks {press}..{release}: master moved {:.1} mm, slave {:.2} mm off its hold, ‖e12‖ {:.3} mm at the release",
        master_moved * 1e3,
        slave_off * 1e3,
        reindexed * 1e3
    );
    assert!(master_moved > 5e-3, "the master moved {master_moved} m");
    assert!(slave_off < 1e-3, "the slave is {slave_off} m off its hold");
    assert!(reindexed < 0.5e-3, "‖e12‖ {reindexed} m at the release");
    for (what, k) in [("press", press), ("release", release)] {
        let (s1, s2) = steps(&rec.ticks, k, k + 10);
        println!("{what}: largest steps T1 {s1:.3} N, T2 {s2:.3} N; without the clutch {b1:.3}, {b2:.3}");
        assert!(s1 <= b1 && s2 <= b2, "the {what} kicks: {s1} N, {s2} N against {b1} N, {b2} N");
    }
}

/// A device that gives a position and renders nothing (a gamepad, a pointer).
struct PositionOnly(SimDevice);

impl Device for PositionOnly {
    fn name(&self) -> String {
        "position-only".into()
    }
    fn renders_force(&self) -> bool {
        false
    }
    fn read(&mut self, t: f64) -> Read {
        self.0.read(t)
    }
    fn render(&mut self, force: [f64; 2], safe: bool, h: f64) -> Result<(), teleop_client::DeviceError> {
        self.0.render(force, safe, h)
    }
    fn stats(&self) -> teleop_core::device::DeviceStats {
        self.0.stats()
    }
}

/// A session whose master renders no force is marked so: in every server sample's state from
/// the first tick that took one of its samples, and as a `no_force` event on the connection
/// and in the recording — a trainer reading either knows the trainee felt nothing.
#[test]
fn a_position_only_master_marks_its_session_and_recording() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("position-only");
    let srv = recording_server(&dir);
    let sc = Scenario::from_toml(scenario::builtin("umif-trainee-assist").unwrap()).unwrap();
    let s = serve(&srv, &sc, &mut PositionOnly(SimDevice::of(&sc)), 1.5);
    let marked = s.samples.iter().filter(|x| x.echo_seq > 0 && x.state.force_not_rendered).count();
    let with_echo = s.samples.iter().filter(|x| x.echo_seq > 0).count();
    assert!(with_echo > 1000 && marked == with_echo, "{marked} of {with_echo} samples marked");
    let (events, rec) = finish(s, srv, &dir);
    assert!(events.iter().any(|e| e == "no_force"), "{events:?}");
    let e = rec.events.iter().find(|e| e.what == "no_force").expect("recorded");
    assert_eq!(e.detail, "on");
}

// ---- Devices on the client's host, over shared memory (the device simulator in its own process).

const SIM: &str = env!("CARGO_BIN_EXE_teleop-shm-sim");

fn shm_device(cfg: &teleop_server::shm::ShmConfig, name: &str) -> teleop_client::device::ShmDevice {
    teleop_client::device::ShmDevice::open(cfg, name, Default::default(), 1000.0, 30).expect("the client's node")
}

/// Max ‖e₁₂‖ of the server samples of session ticks [a, b) s (the server's sample seq counts
/// its ticks from 1).
fn e12_over(samples: &[ServerSample], a: f64, b: f64) -> f64 {
    samples
        .iter()
        .filter(|s| (a..b).contains(&(s.seq as f64 * 1e-3)) && !s.state.safe_state)
        .map(|s| Vector2::new(s.e12[0], s.e12[1]).norm())
        .fold(0.0, f64::max)
}

/// A `device-sim` process on the client's host — its own process and clock, over shared memory
/// to `teleop-client`'s device, then over UDP to the server — is a session's master: it
/// coordinates over 3–7.5 s within the bound `tests/shm.rs` holds a local device on the
/// server's host to (the served core with two ticks of delay at every hop), and never falls
/// into the safe state once started. Judged in up to three runs (`in_up_to_runs`): a stall of
/// the machine within one run is indistinguishable from a fault of the path.
#[test]
fn a_device_process_on_the_client_host_coordinates_within_the_local_bound() {
    let _rt = teleop_tests::real_time();
    let mut run = 0;
    teleop_tests::in_up_to_runs(3, || {
        run += 1;
        let cfg = teleop_tests::local::isolated(&format!("client-device-{run}"));
        let sim =
            teleop_tests::local::Sim::start(SIM, "device-sim", &cfg, "hand0", "umif-assist", &["--seconds", "12"]);
        let srv = Server::start(ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])).unwrap();
        let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
        let mut device = shm_device(&cfg, "hand0");
        let mut s = serve(&srv, &sc, &mut device, 8.0);
        let s_ticks = s.ticks;
        let (served, bound) = (e12_over(&s.samples, 3.0, 7.5), teleop_tests::bound(&sc, 3.0, 7.5));
        let stats = device.stats();
        let started = s.samples.iter().position(|x| x.echo_seq > 0).expect("the device never sent");
        let safe_after = s.samples[started..].iter().filter(|x| x.state.safe_state).count();
        println!(
            "client-side device: max ‖e12‖ 3–7.5 s {:.3} mm (bound {:.3} mm); {stats:?}",
            served * 1e3,
            bound * 1e3
        );
        s.conn.finish().unwrap();
        srv.stop();
        drop((sim, device));
        // The two clocks beat: a tick now and then finds no new sample (the next comes just after
        // the read), and the server holds the last one over it — on a quiet machine 1 % of the
        // ticks, on a loaded one 40 %: the claim is the coordination, this guards against a
        // device that was hardly there.
        assert!(stats.fresh * 2 > s_ticks, "{stats:?}");
        assert_eq!(safe_after, 0, "the session fell into the safe state");
        assert!(served > 0.0 && served <= bound, "served {served} m against the local bound {bound} m");
        teleop_tests::local::assert_clean(&cfg);
    });
}

/// Safe-state episodes among the server samples after the device first sent: (first, last)
/// sample seq of each.
fn episodes(samples: &[ServerSample]) -> Vec<(u64, u64)> {
    let mut out: Vec<(u64, u64)> = Vec::new();
    let mut prev = false;
    for s in samples.iter().skip_while(|x| x.echo_seq == 0) {
        match (prev, s.state.safe_state) {
            (false, true) => out.push((s.seq, s.seq)),
            (true, true) => out.last_mut().unwrap().1 = s.seq,
            _ => {}
        }
        prev = s.state.safe_state;
    }
    out
}

/// A client-side device that sends NaN for 400 ms, falls silent for 400 ms, stops taking its
/// force for 400 ms, and is frozen (SIGSTOP) for 400 ms: each fault is one safe-state episode on
/// the server (past the watchdog's longest allowance, 250 ms), each followed by the session
/// running again once the device is back; the client counts each kind. Killed (SIGKILL) and
/// restarted, the device is found again and the session resumes.
#[test]
fn a_faulty_device_is_a_lost_master_and_the_session_resumes_when_it_is_back() {
    let _rt = teleop_tests::real_time();
    let cfg = teleop_tests::local::isolated("faulty-device");
    let faults = ["--nan", "2:400", "--stall", "4:400", "--deaf", "6:400", "--seconds", "30"];
    let mut sim = Some(teleop_tests::local::Sim::start(SIM, "device-sim", &cfg, "hand0", "umif-assist", &faults));
    let srv = Server::start(ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])).unwrap();
    let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
    let mut device = shm_device(&cfg, "hand0");
    // The device's own clock runs from its start: the session sees its faults at about the
    // same seconds. The freeze and the kill come from here, by the session's clock.
    let signal = |sim: &teleop_tests::local::Sim, sig| unsafe { libc::kill(sim.0.id() as i32, sig) };
    let mut plan = vec![(8.0, "stop"), (8.4, "cont"), (10.0, "kill"), (10.5, "restart")].into_iter().peekable();
    let mut hook = |t: f64| {
        while let Some((_, what)) = plan.next_if(|(at, _)| *at <= t) {
            match what {
                // SAFETY: signalling our own child.
                "stop" => signal(sim.as_ref().unwrap(), libc::SIGSTOP),
                "cont" => signal(sim.as_ref().unwrap(), libc::SIGCONT),
                "kill" => {
                    sim.take().unwrap().kill();
                    0
                }
                _ => {
                    sim = Some(teleop_tests::local::Sim::start(
                        SIM,
                        "device-sim",
                        &cfg,
                        "hand0",
                        "umif-assist",
                        &["--seconds", "30"],
                    ));
                    0
                }
            };
        }
    };
    let mut s = serve_with(&srv, &sc, &mut device, 16.0, &mut hook);
    let stats = device.stats();
    let e = episodes(&s.samples);
    println!("safe-state episodes (server ticks): {e:?}; {stats:?}");
    let back = s.samples[s.samples.len() - 1000..].iter().all(|x| !x.state.safe_state);
    s.conn.finish().unwrap();
    srv.stop();
    drop((sim, device));
    // One episode per fault, starting within half a second of it (the device's own clock
    // started a moment before the session's); an episode elsewhere would be a stall of this
    // machine, not the device's, and is only printed.
    for (what, t) in [("NaN", 2.0), ("silence", 4.0), ("deaf", 6.0), ("frozen", 8.0), ("killed", 10.0)] {
        let starts = e.iter().filter(|(a, _)| (*a as f64 * 1e-3 - t).abs() < 0.5).count();
        assert_eq!(starts, 1, "{what} at {t} s: {starts} safe-state episodes begin near it: {e:?}");
    }
    assert!(back, "not back after the restart");
    // Each fault's samples are counted as such: of the 400 ms, those the client read (two
    // free-running clocks beat: on a loaded machine a third of its ticks find nothing new).
    assert!(stats.invalid >= 100, "NaN samples counted: {stats:?}");
    assert!(stats.force_not_taken >= 100, "samples of a deaf device counted: {stats:?}");
    assert!(stats.outages >= 4, "{stats:?}");
    teleop_tests::local::assert_clean(&cfg);
}

// ---- A gamepad (its stick scripted: no gamepad on this machine) steering the simulated master.

/// A trainee's gamepad: the stick pushed half right from 0.5 s, let go at 2.5 s; the dead-man
/// bumper held throughout but for [3.0, 3.5) s.
struct ScriptedStick {
    k: u64,
}

impl teleop_client::device::StickSource for ScriptedStick {
    fn name(&self) -> String {
        "scripted".into()
    }
    fn poll(&mut self) -> Option<teleop_client::device::StickState> {
        let t = self.k as f64 * 1e-3;
        self.k += 1;
        let x = if (0.5..2.5).contains(&t) { 0.54 } else { 0.0 };
        Some(teleop_client::device::StickState { axes: [x, 0.0], deadman: !(3.0..3.5).contains(&t), clutch: false })
    }
}

/// The gamepad steers the session's master: half deflection for 2 s takes the simulated hand
/// half the reach (12.5 cm) to the right and the master (and, coordinated, the slave) follows
/// most of the way; letting go of the dead-man bumper is the safe state; the session is marked
/// as one whose operator feels no force, and the force the session sent is there to be shown.
/// Judged in up to three runs (`in_up_to_runs`): a real-time claim on a shared machine.
#[test]
fn a_gamepad_steers_the_master_and_its_session_is_marked_without_force() {
    use teleop_client::device::gamepad::{GamepadDevice, DEFAULT_REACH};
    let _rt = teleop_tests::real_time();
    teleop_tests::in_up_to_runs(3, || {
        let srv = Server::start(ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])).unwrap();
        let sc = Scenario::from_toml(scenario::builtin("umif-noassist").unwrap()).unwrap();
        let mut pad = GamepadDevice::new(ScriptedStick { k: 0 }, &sc, DEFAULT_REACH);
        let x0 = Vector2::from(pad.master().sample().0);
        let mut s = serve(&srv, &sc, &mut pad, 4.5);
        let at = |t: f64| *s.samples.iter().find(|x| x.seq as f64 * 1e-3 >= t).unwrap();
        let moved = at(2.4).slave_position[0] - x0.x;
        let safe_during =
            s.samples.iter().filter(|x| (3.05..3.5).contains(&(x.seq as f64 * 1e-3))).all(|x| x.state.safe_state);
        let marked = s.samples.iter().filter(|x| x.echo_seq > 0).all(|x| x.state.force_not_rendered);
        println!(
            "the slave moved {:.1} mm right of the start; the last force shown {:.2} N",
            moved * 1e3,
            pad.last_force
        );
        s.conn.finish().unwrap();
        srv.stop();
        assert!(moved > 0.06 && moved < 0.13, "the slave moved {moved} m toward a hand 0.125 m right");
        assert!(safe_during, "the dead-man bumper let go, and no safe state");
        assert!(marked, "a session without rendered force not marked");
        assert!(pad.last_force.is_finite());
    });
}
