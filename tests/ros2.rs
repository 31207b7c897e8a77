//! The ROS 2 bridge against an independent DDS implementation: Python `cyclonedds` (Eclipse
//! Cyclone DDS, sharing no code with the server's RustDDS) subscribes to a served session's CRTK
//! topics and must hear every one of them, at the configured rate, with the session's values.

use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
use teleop_client::{Connection, SimMaster};
use teleop_protocol::control::ScenarioRequest;
use teleop_server::ros2::Ros2Config;
use teleop_server::serve::{Server, ServerConfig};

const SECRET: &[u8] = b"ros2-test-secret";

/// A DDS domain of this test run's and this test's own (`test` 0..=5), so that tests and
/// parallel runs on one host don't hear each other: 10..=231 (232 is the last valid one).
fn domain(test: u16) -> u16 {
    10 + (std::process::id() % 37) as u16 + 37 * test
}

/// A server on loopback with this bridge, recording to `dir`, and a remote master's session of
/// `umif-assist` on it, with the simulated WAM that will drive it.
fn served(ros2: &Ros2Config, dir: &std::path::Path) -> (Server, Connection, SimMaster) {
    let srv = Server::start(ServerConfig {
        record_dir: Some(dir.to_path_buf()),
        ros2: Some(ros2.clone()),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .expect("the server starts");
    let sc = teleop_server::scenarios::load("umif-assist", &[]).unwrap();
    let conn =
        Connection::join(srv.control_addr, "test", SECRET, ScenarioRequest::Builtin { name: "umif-assist".into() })
            .expect("join");
    let q0 = nalgebra::Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
    let master = SimMaster::new(sc.master.arm(), q0, sc.operator, sc.run.step_config());
    (srv, conn, master)
}

/// A Python peer, killed if the test stops before waiting for it (a failed run must not leave
/// it publishing into the next one's domain).
struct Peer(Option<std::process::Child>);

impl Peer {
    fn try_wait(&mut self) -> std::io::Result<Option<std::process::ExitStatus>> {
        self.0.as_mut().expect("running").try_wait()
    }

    fn wait_with_output(mut self) -> std::io::Result<std::process::Output> {
        self.0.take().expect("waited once").wait_with_output()
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// Starts `tests/py/<script>` with `args`, its output captured.
fn python(script: &str, args: &[String]) -> Peer {
    Peer(Some(
        std::process::Command::new(teleop_tests::python())
            .arg(teleop_tests::workspace_root().join("tests/py").join(script))
            .args(args)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap_or_else(|e| panic!("start {script}: {e}")),
    ))
}

/// A server on loopback with this bridge and a local path of its own (`name` tells its iceoryx2
/// files apart), recording to `dir`.
fn with_local_path(ros2: Ros2Config, dir: &std::path::Path, name: &str) -> (Server, teleop_server::shm::ShmConfig) {
    let shm = teleop_server::shm::ShmConfig {
        root: teleop_tests::shm_scratch(name),
        prefix: format!("t{}_{}_", std::process::id(), name.replace('-', "_")),
    };
    let srv = Server::start(ServerConfig {
        record_dir: Some(dir.to_path_buf()),
        ros2: Some(ros2),
        local: Some(teleop_server::serve::LocalConfig { shm: shm.clone(), drivers: vec![] }),
        ..ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])
    })
    .expect("the server starts");
    (srv, shm)
}

/// The shipped scenario whose master and slave speak only ROS 2.
fn ros2_scenario_text() -> String {
    std::fs::read_to_string(teleop_tests::workspace_root().join("scenarios/ros2-device-arm.toml")).unwrap()
}

/// The torques `ros2_peer.py` received that the session did not compute (bit for bit), and how
/// many it received.
fn foreign_torques(peer: &serde_json::Value, ticks: &[teleop_core::sim::Tick]) -> (usize, usize) {
    let computed: std::collections::HashSet<[u64; 2]> =
        ticks.iter().map(|t| [t.tau_s[0].to_bits(), t.tau_s[1].to_bits()]).collect();
    let commands = peer["commands"].as_array().unwrap();
    let bits = |c: &serde_json::Value| [c[1][0].as_f64().unwrap().to_bits(), c[1][1].as_f64().unwrap().to_bits()];
    (commands.iter().filter(|c| !computed.contains(&bits(c))).count(), commands.len())
}

#[test]
fn a_cyclonedds_subscriber_hears_every_crtk_topic_with_the_sessions_values() {
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("ros2-session");
    let ros2 =
        Ros2Config { domain_id: domain(0), rate_hz: 50.0, namespace: "/teleop_test".into(), ..Default::default() };
    let (srv, mut conn, mut master) = served(&ros2, &dir);
    let ns = ros2.session_namespace(conn.session);
    // The listener first: it listens while the master drives (discovery takes about a second).
    let listener = python("ros2_listen.py", &[ros2.domain_id.to_string(), ns.clone(), "9".into()]);
    teleop_client::drive(&mut conn, &mut master, 10.0).expect("drive");
    let session = conn.session;
    conn.finish().unwrap();
    std::thread::sleep(Duration::from_millis(200));
    let stats = srv.ros2_stats().expect("the bridge is on");
    srv.stop();
    let (published, dropped, failed) =
        (stats.published.load(Relaxed), stats.dropped.load(Relaxed), stats.failed.load(Relaxed));
    println!("bridge: {published} ticks published, {dropped} dropped, {failed} failed publications");
    assert!(dropped == 0 && failed == 0, "the bridge dropped {dropped} ticks, {failed} publications failed");
    let out = listener.wait_with_output().expect("the listener ran");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the listener failed: {stderr}");
    let heard: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the listener's JSON");

    let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
    // Every 1/50 s of the recorded session handed over and published.
    let span = rec.ticks.last().unwrap().t - rec.ticks[0].t;
    let expected = (span * ros2.rate_hz).floor() as u64 + 1;
    assert!(published.abs_diff(expected) <= 1, "{published} ticks published over {span} s at {} Hz", ros2.rate_hz);
    let at = |stamp: f64| {
        rec.ticks.iter().find(|t| (t.t - stamp).abs() < 0.5e-3).unwrap_or_else(|| panic!("no tick at {stamp} s"))
    };
    let topics = ["measured_cp", "measured_cv", "measured_cf", "measured_js"]
        .iter()
        .flat_map(|n| ["master", "slave"].map(|s| format!("{ns}/{s}/{n}")))
        .chain([format!("{ns}/master/servo_cf"), format!("{ns}/coordination")]);
    for topic in topics {
        let h = &heard[&topic];
        let count = h["count"].as_u64().unwrap();
        let (first, last) = (h["first_stamp"].as_f64().unwrap_or(0.0), h["last_stamp"].as_f64().unwrap_or(0.0));
        let arrival = h["arrival_hz"].as_f64().unwrap();
        println!("{topic}: {count} samples, stamps {first:.3}..{last:.3} s, arriving at {arrival:.1} Hz");
        // Heard for at least 5 of the 9 s (discovery takes some), the stamps 1/50 s apart: the
        // listener subscribes best effort (as a plotting tool would), so a datagram its
        // starved reader's socket overflowed is lost by that contract (one CI run: one of
        // 445), but no more than 1 %.
        assert!(count >= 250, "{topic}: only {count} samples");
        let expected = ((last - first) * ros2.rate_hz).round() as u64 + 1;
        assert!(
            count <= expected && count + expected / 100 >= expected,
            "{topic}: {count} samples over stamps {first}..{last} at {} Hz",
            ros2.rate_hz
        );
        assert!((arrival - ros2.rate_hz).abs() < 0.3 * ros2.rate_hz, "{topic}: arriving at {arrival} Hz");
        let tick = at(last);
        let v = &h["last"];
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + b.abs());
        let side_is_master = topic.contains("/master/");
        if topic.ends_with("measured_cp") {
            let x = if side_is_master { tick.x_m } else { tick.x_s };
            assert!(
                close(v[0].as_f64().unwrap(), x[0]) && close(v[1].as_f64().unwrap(), x[1]),
                "{topic}: {v} vs {x:?}"
            );
            assert_eq!((v[2].as_f64(), v[3].as_f64()), (Some(0.0), Some(1.0)));
        } else if topic.ends_with("measured_cv") {
            let xd = if side_is_master { tick.xd_m } else { tick.xd_s };
            assert!(
                close(v[0].as_f64().unwrap(), xd[0]) && close(v[1].as_f64().unwrap(), xd[1]),
                "{topic}: {v} vs {xd:?}"
            );
        } else if topic.ends_with("measured_cf") {
            let f = if side_is_master { tick.f_h } else { tick.f_e };
            assert!(
                close(v[0].as_f64().unwrap(), f[0]) && close(v[1].as_f64().unwrap(), f[1]),
                "{topic}: {v} vs {f:?}"
            );
        } else if topic.ends_with("servo_cf") {
            assert!(close(v[0].as_f64().unwrap(), tick.t1[0]) || tick.safe_state, "{topic}: {v} vs {:?}", tick.t1);
        } else if topic.ends_with("measured_js") {
            let q = if side_is_master { tick.q_m } else { tick.q_s };
            let p: Vec<f64> = v["position"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert!(p.len() == 2 && close(p[0], q[0]) && close(p[1], q[1]), "{topic}: {p:?} vs {q:?}");
            assert_eq!(v["name"], serde_json::json!(["joint1", "joint2"]));
        } else {
            let e12: Vec<f64> = v["e12"].as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect();
            assert!(close(e12[0], tick.e12[0]) && close(e12[1], tick.e12[1]), "{topic}: {e12:?} vs {:?}", tick.e12);
            assert!(close(v["passivity"].as_f64().unwrap(), tick.passivity));
            assert_eq!(v["assist"].as_bool(), Some(tick.assist));
        }
    }
}

/// The subscribing side: Python `cyclonedds` plays a haptic device and a torque-driven WAM that
/// speak only ROS 2 (`tests/py/ros2_peer.py`), and they are the master and slave of a session
/// the server starts from `scenarios/ros2-device-arm.toml`. The session must use exactly their
/// values (every recorded master position is one the device published; every torque the arm
/// was sent is one the session recorded), coordinate the arm with the device, refuse and count
/// malformed measurements without being disturbed, and treat the arm's silence as the local
/// path treats a silent driver: the safe state after the watchdog's 30 ms, then
/// re-synchronisation and the law again.
#[test]
fn a_cyclonedds_device_and_arm_are_a_sessions_master_and_slave() {
    let _rt = teleop_tests::real_time();
    // End to end across DDS peers on their own clocks: a claim judged in up to three runs.
    teleop_tests::in_up_to_runs(3, || {
        let dir = teleop_tests::scratch("ros2-peer");
        let domain = domain(1);
        let ros2 =
            Ros2Config { domain_id: domain, rate_hz: 50.0, namespace: "/teleop_test".into(), ..Default::default() };
        let (srv, shm) = with_local_path(ros2, &dir, "ros2-peer");
        let sc = teleop_core::sim::Scenario::from_toml(&ros2_scenario_text()).unwrap();
        let (dev_ns, arm_ns) = (sc.master.ros2.clone().unwrap(), sc.slave.ros2.clone().unwrap());
        let (bad, silent_for) = (6u64, 0.3);
        let args = [domain.to_string(), dev_ns, arm_ns, "20".into(), bad.to_string(), silent_for.to_string()];
        let peer = python("ros2_peer.py", &args);
        let id = srv.start_local(sc).expect("the session starts");
        let out = peer.wait_with_output().expect("the peer ran");
        let gateways = srv.ros2_gateways();
        srv.stop();
        assert!(out.status.success(), "the peer failed: {}", String::from_utf8_lossy(&out.stderr));
        let peer: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the peer's JSON");
        let closed = peer["closed"].as_f64().expect("the loop never closed: the arm's torques never changed");
        println!("the peer's own stalls over 20 ms (start, length in s): {}", peer["gaps"]);
        println!(
            "loop closed {closed:.2} s after the peer started; device published {} samples, arm {} measurements, {} torques and {} forces received",
            peer["cp_sent"], peer["js_sent"], peer["commands"].as_array().unwrap().len(), peer["forces"]
        );
        let (arm, device) = {
            let find = |k| gateways.iter().find(|g| g.kind == k).expect("a gateway").stats.clone();
            (find(teleop_server::ros2::gateway::Kind::Arm), find(teleop_server::ros2::gateway::Kind::Device))
        };
        let n = |c: &std::sync::atomic::AtomicU64| c.load(Relaxed);
        println!(
            "arm gateway: {} measured, {} refused, {} commanded, {} failed; device gateway: {} measured, {} refused, {} commanded, {} failed",
            n(&arm.measured), n(&arm.refused), n(&arm.commanded), n(&arm.failed),
            n(&device.measured), n(&device.refused), n(&device.commanded), n(&device.failed)
        );
        assert_eq!(n(&arm.refused), bad, "each malformed measured_js refused and counted, nothing else");
        assert_eq!(n(&device.refused), 0);
        assert!(n(&arm.failed) == 0 && n(&device.failed) == 0);

        let rec = teleop_server::record::read(&dir.join(format!("session-{id:016x}.mcap"))).unwrap();
        let ticks = &rec.ticks;
        // Every master position the session saw is one the device published, to the bit.
        let published: std::collections::HashSet<[u64; 2]> = peer["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap().to_bits(), p[1].as_f64().unwrap().to_bits()])
            .collect();
        let fresh: Vec<_> = ticks.iter().filter(|t| !t.held && t.x_m != [0.0, 0.0]).collect();
        assert!(fresh.len() > 5000, "only {} ticks on a fresh device sample", fresh.len());
        let foreign = fresh.iter().filter(|t| !published.contains(&[t.x_m[0].to_bits(), t.x_m[1].to_bits()])).count();
        assert_eq!(foreign, 0, "{foreign} of {} master positions were never published by the device", fresh.len());
        // Every torque the arm received is one the session computed, to the bit.
        let (unknown, received) = foreign_torques(&peer, ticks);
        let commands = peer["commands"].as_array().unwrap();
        assert!(received > 5000, "the arm received only {received} torques");
        assert_eq!(unknown, 0, "{unknown} torques the arm received were not the session's");
        assert_eq!(
            commands.last().unwrap()[2],
            serde_json::json!(["shoulder", "elbow"]),
            "servo_jf names the arm's joints"
        );

        // The silence: one safe-state episode after the law first ran, at least as long as the
        // silence less the 30 ms watchdog.
        let first_run = ticks.iter().position(|t| !t.safe_state).expect("the law never ran");
        let mut episodes = Vec::new();
        let mut start = None;
        for t in &ticks[first_run..] {
            match (t.safe_state, start) {
                (true, None) => start = Some(t.t),
                (false, Some(s)) => {
                    episodes.push((s, t.t));
                    start = None;
                }
                _ => {}
            }
        }
        println!("safe-state episodes after the law first ran: {episodes:?}");
        // The silence is the one long episode. A stall of the DDS path on a loaded host can trip the
        // 30 ms watchdog too: such an episode is allowed if it is short — under half the silence,
        // re-synchronisation included (one of 118 ms was seen on a clean CI run) — and shown above.
        let (long, short): (Vec<_>, Vec<_>) = episodes.iter().partition(|(a, b)| b - a >= silent_for - 0.03 - 0.01);
        assert_eq!(long.len(), 1, "expected one safe-state episode as long as the arm's silence: {episodes:?}");
        assert!(
            short.iter().all(|(a, b)| b - a < silent_for / 2.0),
            "a long safe-state episode besides the silence: {episodes:?}"
        );
        let (from, to) = long[0];
        // Coordination: the arm follows the moving device, before the silence and after it (a
        // second after any short episode's re-synchronisation excepted).
        let settled = |t: f64| short.iter().all(|(_, b)| !(*b..b + 1.0).contains(&t));
        let running_e12 = |a: f64, b: f64| {
            ticks
                .iter()
                .filter(|t| (a..b).contains(&t.t) && !t.safe_state && settled(t.t))
                .map(|t| (t.e12[0].hypot(t.e12[1]), (t.x_m[0] - fresh[0].x_m[0]).hypot(t.x_m[1] - fresh[0].x_m[1])))
                .fold((0.0f64, 0.0f64), |(e, s), (e2, s2)| (e.max(e2), s.max(s2)))
        };
        let law_from = ticks[first_run].t;
        let (before, moved) = running_e12(law_from + 3.0, from - 0.05);
        let (after, _) = running_e12(to + 2.0, ticks.last().unwrap().t);
        println!(
            "max |e12| with the law running: {:.2} mm before the silence (master moved {:.1} cm), {:.2} mm from 2 s after it",
            before * 1e3,
            moved * 1e2,
            after * 1e3
        );
        assert!(moved > 0.02, "the device hardly moved ({moved} m)");
        assert!(before < 5e-3 && after < 5e-3, "coordination {before} m before the silence, {after} m after");
        teleop_tests::remove_shm_scratch(&shm.root);
    });
}

/// A remote master may only have a ROS 2 arm the server offers (`--ros2-arm`), a server needs
/// its bridge for ROS 2 arms at all, and a ROS 2 device's session is started by the server,
/// not joined: each refusal names the scenario's field and what to do.
#[test]
fn ros2_arms_are_offered_by_name_and_refusals_say_what_to_do() {
    let _cpu = teleop_tests::cpu_bound();
    use teleop_client::JoinError;
    let text = ros2_scenario_text();
    let remote_arm = text.replace("ros2 = \"/teleop_device\"\n", "");
    let join = |srv: &Server, text: &str| {
        Connection::join(srv.control_addr, "test", SECRET, ScenarioRequest::Toml { text: text.to_string() }).err()
    };
    let refused = |e: Option<JoinError>| match e {
        Some(JoinError::Refused { reason, field, .. }) => (reason, field.unwrap_or_default()),
        other => panic!("expected a refusal, got {other:?}"),
    };
    let shm = teleop_server::shm::ShmConfig {
        root: teleop_tests::shm_scratch("ros2-offer"),
        prefix: format!("t{}_offer_", std::process::id()),
    };
    let local = Some(teleop_server::serve::LocalConfig { shm: shm.clone(), drivers: vec![] });
    let creds = vec![("test".into(), SECRET.to_vec())];

    let no_bridge =
        Server::start(ServerConfig { local: local.clone(), ..ServerConfig::loopback(1000.0, creds.clone()) })
            .expect("the server starts");
    let (reason, field) = refused(join(&no_bridge, &remote_arm));
    assert_eq!(field, "slave.ros2");
    assert!(reason.contains("--ros2-domain"), "{reason}");
    no_bridge.stop();

    let ros2 = Ros2Config { domain_id: domain(2), arms: vec!["/other_arm".into()], ..Default::default() };
    let srv = Server::start(ServerConfig { local, ros2: Some(ros2), ..ServerConfig::loopback(1000.0, creds) })
        .expect("the server starts");
    let (reason, field) = refused(join(&srv, &remote_arm));
    assert_eq!(field, "slave.ros2");
    assert!(reason.contains("offers no ROS 2 arm \"/teleop_arm\""), "{reason}");
    let (reason, field) = refused(join(&srv, &text));
    assert_eq!(field, "master.ros2");
    assert!(reason.contains("serve --local"), "{reason}");
    let both = text.replace("ros2 = \"/teleop_arm\"", "ros2 = \"/teleop_arm\"\ndriver = \"arm0\"");
    let (reason, _) = refused(join(&srv, &both));
    assert!(reason.contains("keep one"), "{reason}");
    // The offered arm: the remote master's session gets it, its gateway stands in for it on the
    // local path (attached by the supervisor), one session at a time, and it goes with the
    // session.
    let offered = remote_arm.replace("/teleop_arm", "/other_arm");
    let req = || ScenarioRequest::Toml { text: offered.clone() };
    let mut conn = Connection::join(srv.control_addr, "test", SECRET, req()).expect("the offered arm is granted");
    let g = srv.ros2_gateways();
    assert_eq!(g.len(), 1, "{g:?}");
    assert_eq!((g[0].kind, g[0].namespace.as_str()), (teleop_server::ros2::gateway::Kind::Arm, "/other_arm"));
    let attached = (0..200).any(|_| {
        std::thread::sleep(Duration::from_millis(10));
        srv.snapshot().sessions.iter().any(|s| s.local.as_ref().is_some_and(|l| l.driver_attached))
    });
    assert!(attached, "the supervisor never attached the gateway's end");
    let (reason, field) = refused(join(&srv, &offered));
    assert_eq!(field, "slave.ros2");
    assert!(reason.contains("in use by session"), "{reason}");
    conn.finish().unwrap();
    std::thread::sleep(Duration::from_millis(100));
    assert!(srv.ros2_gateways().is_empty(), "the gateway outlived its session");
    let mut again = Connection::join(srv.control_addr, "test", SECRET, req()).expect("the arm is free again");
    again.finish().unwrap();
    srv.stop();
    teleop_tests::remove_shm_scratch(&shm.root);
}

/// Session control as ROS 2 services, called by Python `cyclonedds` with rmw_cyclonedds_cpp's
/// request/reply layout (`tests/py/ros2_call.py`) while a remote master drives the session:
/// `set_assist` (std_srvs/SetBool) turns the assist off and on again, exactly from the ticks its
/// replies name (the recording says so tick by tick); `reconfigure` (teleop_msgs/Reconfigure)
/// changes the target stiffness live and refuses what cannot change live, saying why.
#[test]
fn session_services_toggle_the_assist_and_retune_the_law_from_the_tick_they_name() {
    use teleop_server::ros2::control::ServiceMapping;
    let _rt = teleop_tests::real_time();
    let dir = teleop_tests::scratch("ros2-services");
    let ros2 = Ros2Config {
        domain_id: domain(3),
        rate_hz: 10.0,
        namespace: "/teleop_test".into(),
        services: Some(ServiceMapping::Cyclone),
        ..Default::default()
    };
    let (srv, mut conn, mut master) = served(&ros2, &dir);
    let ns = ros2.session_namespace(conn.session);
    let calls =
        ["set_assist=false", "reconfigure=law.kind=mif", "reconfigure=law.k_t=[12,12,12,12]", "set_assist=true"];
    let args: Vec<String> =
        [ros2.domain_id.to_string(), ns.clone()].into_iter().chain(calls.map(String::from)).collect();
    let caller = python("ros2_call.py", &args);
    // Until the caller is done (discovery takes some seconds), and one more second.
    let mut driven = 0.0;
    let mut caller = Some(caller);
    let mut out = None;
    while driven < 40.0 {
        teleop_client::drive(&mut conn, &mut master, 1.0).expect("drive");
        driven += 1.0;
        if let Some(c) = caller.as_mut() {
            if c.try_wait().unwrap().is_some() {
                out = Some(caller.take().unwrap().wait_with_output().unwrap());
            }
        } else {
            break;
        }
    }
    let session = conn.session;
    conn.finish().unwrap();
    let stats = srv.ros2_stats().unwrap();
    srv.stop();
    let out = out.expect("the caller finished within 40 s");
    println!(
        "bridge: {} service requests answered, {} failed",
        stats.requests.load(Relaxed),
        stats.requests_failed.load(Relaxed)
    );
    assert!(out.status.success(), "the caller failed: {}", String::from_utf8_lossy(&out.stderr));
    let replies: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the caller's JSON");
    println!("replies: {replies:#}");
    let r = replies.as_array().unwrap();
    assert_eq!(r.len(), calls.len());
    assert_eq!(stats.requests.load(Relaxed), calls.len() as u64);
    assert_eq!(stats.requests_failed.load(Relaxed), 0);
    let ok = |i: usize| r[i]["success"].as_bool().unwrap();
    let msg = |i: usize| r[i]["message"].as_str().unwrap().to_string();
    let tick_in = |m: &str| m.rsplit("tick ").next().and_then(|n| n.parse::<u64>().ok()).expect("a tick in the reply");
    let (off_ok, off) = (ok(0), msg(0));
    assert!(off_ok && off.starts_with("assist off from tick"), "{off}");
    let (kind_ok, kind) = (ok(1), msg(1));
    assert!(!kind_ok && kind.contains("law.kind") && kind.contains("new session"), "{kind}");
    assert_eq!(r[1]["tick"].as_u64(), Some(0));
    assert!(ok(2), "{}", msg(2));
    let k_t_at = r[2]["tick"].as_u64().unwrap();
    let (on_ok, on) = (ok(3), msg(3));
    assert!(on_ok && on.starts_with("assist on from tick"), "{on}");
    let (off_at, on_at) = (tick_in(&off), tick_in(&on));
    assert!(off_at < k_t_at && k_t_at < on_at, "ticks {off_at}, {k_t_at}, {on_at}");
    let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
    let wrong: Vec<u64> =
        rec.ticks.iter().filter(|t| t.assist == (off_at..on_at).contains(&t.k)).map(|t| t.k).take(5).collect();
    assert!(wrong.is_empty(), "ticks whose assist is not as the replies say (off from {off_at} to {on_at}): {wrong:?}");
    assert!(rec.ticks.last().unwrap().k > on_at, "the recording ends before the assist came back");
    // Each change recorded as the control channel's are, at the tick its reply named.
    let reconfigured: Vec<(u64, String)> =
        rec.events.iter().filter(|e| e.what == "reconfigured").map(|e| (e.tick, e.detail.clone())).collect();
    assert_eq!(
        reconfigured,
        vec![
            (off_at, "law.assist=false".to_string()),
            (k_t_at, "law.k_t=[12,12,12,12]".to_string()),
            (on_at, "law.assist=true".to_string())
        ],
        "the recorded reconfigurations"
    );
}

/// The deployment most users want: the operator remote, over UDP, and the slave an arm that
/// speaks only ROS 2, offered by the server (`--ros2-arm`). Python `cyclonedds` plays the
/// torque-driven WAM (`tests/py/ros2_peer.py`; its device topics go unheard); the assist moves
/// the master along the circle and the arm must follow it as closely as a local driver must
/// (the served core with two ticks of delay at every hop) on 99 % of the ticks, every torque it
/// receives being the session's, with nothing refused.
#[test]
fn a_remote_master_drives_a_ros2_arm() {
    let _rt = teleop_tests::real_time();
    // End to end across DDS peers on their own clocks: a claim judged in up to three runs.
    teleop_tests::in_up_to_runs(3, || {
        let dir = teleop_tests::scratch("ros2-remote-arm");
        let domain = domain(4);
        let text =
            ros2_scenario_text().replace("ros2 = \"/teleop_device\"\n", "").replace("assist = false", "assist = true");
        let sc = teleop_core::sim::Scenario::from_toml(&text).unwrap();
        let arm_ns = sc.slave.ros2.clone().unwrap();
        let ros2 = Ros2Config {
            domain_id: domain,
            namespace: "/teleop_test".into(),
            arms: vec![arm_ns.clone()],
            ..Default::default()
        };
        let (srv, shm) = with_local_path(ros2, &dir, "ros2-remote");
        let peer = python(
            "ros2_peer.py",
            &[domain.to_string(), "/unused_device".into(), arm_ns, "14".into(), "0".into(), "0".into()],
        );
        let mut conn =
            Connection::join(srv.control_addr, "test", SECRET, ScenarioRequest::Toml { text }).expect("join");
        let q0 = nalgebra::Vector2::new(sc.master.q0_deg[0].to_radians(), sc.master.q0_deg[1].to_radians());
        let mut master = SimMaster::new(sc.master.arm(), q0, sc.operator, sc.run.step_config());
        teleop_client::drive(&mut conn, &mut master, 13.0).expect("drive");
        let session = conn.session;
        let arm = srv.ros2_gateways();
        conn.finish().unwrap();
        let out = peer.wait_with_output().expect("the peer ran");
        srv.stop();
        assert!(out.status.success(), "the peer failed: {}", String::from_utf8_lossy(&out.stderr));
        let peer: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the peer's JSON");
        let closed = peer["closed"].as_f64().expect("the loop never closed: the arm's torques never changed");
        let rec = teleop_server::record::read(&dir.join(format!("session-{session:016x}.mcap"))).unwrap();
        let (unknown, received) = foreign_torques(&peer, &rec.ticks);
        let law_from = rec.ticks.iter().find(|t| !t.safe_state).expect("the law never ran").t;
        let (a, b) = (3.0, 9.5);
        let running: Vec<_> =
            rec.ticks.iter().filter(|t| (law_from + a..law_from + b).contains(&t.t) && !t.safe_state).collect();
        let (e12, at) =
            running
                .iter()
                .map(|t| (t.e12[0].hypot(t.e12[1]), t.t))
                .fold((0.0, 0.0), |m, e| if e.0 > m.0 { e } else { m });
        let mut sorted: Vec<f64> = running.iter().map(|t| t.e12[0].hypot(t.e12[1])).collect();
        sorted.sort_by(f64::total_cmp);
        let p99 = sorted.get(sorted.len() * 99 / 100).copied().unwrap_or(f64::INFINITY);
        let moved = running
            .iter()
            .map(|t| (t.x_m[0] - running[0].x_m[0]).hypot(t.x_m[1] - running[0].x_m[1]))
            .fold(0.0, f64::max);
        let safe_after =
            rec.ticks.iter().filter(|t| (law_from + a..law_from + b).contains(&t.t) && t.safe_state).count();
        // Held to what a local driver is held to: the served core with two ticks of delay at every
        // hop (a tick of phase between unsynchronised clocks and one of wake-up, per hop).
        let limit = teleop_tests::bound(&sc, a, b);
        println!(
            "loop closed {closed:.2} s into the peer; {} torques received, {unknown} not the session's; {} ticks with the law running {a}–{b} s after it started: max |e12| {:.2} mm, master moved {:.1} cm; {safe_after} ticks of the window in the safe state",
            received,
            running.len(),
            e12 * 1e3,
            moved * 1e2
        );
        let g = arm.first().expect("the arm's gateway");
        let n = |c: &std::sync::atomic::AtomicU64| c.load(Relaxed);
        println!(
            "arm gateway: {} measured, {} refused, {} commanded",
            n(&g.stats.measured),
            n(&g.stats.refused),
            n(&g.stats.commanded)
        );
        assert_eq!(unknown, 0, "torques the arm received were not the session's");
        assert_eq!(n(&g.stats.refused), 0);
        assert!(
            running.len() > 5000 && moved > 0.05,
            "the law ran {} ticks, the master moved {moved} m",
            running.len()
        );
        // The bound on 99 % of the window's ticks, the maximum printed: the arm is a Python
        // process at 1 kHz on this shared host, whose scheduling stalls show as brief spikes (one
        // run in about fifteen exceeded the bound at its maximum).
        println!("|e12| p99 {:.2} mm, max {:.2} mm at {at:.3} s, bound {:.2} mm", p99 * 1e3, e12 * 1e3, limit * 1e3);
        assert!(
            p99 <= limit,
            "the ROS 2 arm followed the remote master to {p99} m at p99 (max {e12} m at {at:.3} s), the bound is {limit} m; the peer's own stalls over 20 ms (peer time, length): {}",
            peer["gaps"]
        );
        teleop_tests::remove_shm_scratch(&shm.root);
    });
}

/// A CRTK device on ROS 2 at the client (`teleop-client run --device ros2:/NAMESPACE`): the
/// gateway runs in the client's process under a private local-path configuration, and the
/// server has no ROS 2 at all. The device is `tests/py/ros2_peer.py`'s cyclonedds handle (a
/// hand moving it along a 4 cm circle; its arm's topics go unheard); the session's slave is
/// the server's simulated WAM. The session coordinates within the bound the same device is held
/// to when the server's own bridge stands in for it (5 mm; there the slave, too, crossed DDS,
/// and the law is far more sensitive to the slave loop's delay than to the master's, so the
/// bound is generous here), never falls into the safe state once the device is heard, and the
/// device hears `servo_cf` at the client's rate. Dropped, the device leaves nothing behind.
#[test]
fn a_ros2_device_at_the_client_is_a_served_sessions_master() {
    use teleop_client::device::{Device, Ros2Device};
    let _rt = teleop_tests::real_time();
    // End to end across DDS peers on their own clocks: a claim judged in up to three runs.
    teleop_tests::in_up_to_runs(3, || {
        let domain = domain(5);
        let ns = "/teleop_client_device";
        let text =
            ros2_scenario_text().replace("ros2 = \"/teleop_device\"\n", "").replace("ros2 = \"/teleop_arm\"\n", "");
        let sc = teleop_core::sim::Scenario::from_toml(&text).unwrap();
        let seconds = 10.0;
        let peer = python(
            "ros2_peer.py",
            &[domain.to_string(), ns.into(), "/unused_arm".into(), "16".into(), "0".into(), "0".into()],
        );
        let srv = Server::start(ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])).unwrap();
        let mut device = Ros2Device::open(domain, ns, sc.mapping, 1000.0, 30).expect("the client's gateway");
        assert_eq!(device.name(), format!("ros2:{ns}"));
        let heard_by = std::time::Instant::now() + Duration::from_secs(10);
        while !device.heard() && std::time::Instant::now() < heard_by {
            std::thread::sleep(Duration::from_millis(10));
        }
        assert!(device.heard(), "no measured_cp from the peer within 10 s");

        // As `teleop-client run` drives it: read, send, render, receive until the next tick.
        let conn = Connection::join(srv.control_addr, "test", SECRET, ScenarioRequest::Toml { text }).expect("join");
        let (rate, h) = (conn.rate_hz, 1.0 / conn.rate_hz);
        let teleop_tests::served::Served { samples, ticks: rendered, mut conn, .. } =
            teleop_tests::served::drive(conn, &mut device, seconds, &mut |_| {});
        let stats = device.stats();
        let n = |c: &std::sync::atomic::AtomicU64| c.load(Relaxed);
        let g = device.gateway_stats();
        let (measured, refused, commanded, failed) = (n(&g.measured), n(&g.refused), n(&g.commanded), n(&g.failed));
        conn.finish().unwrap();
        srv.stop();
        let cfg = device.shm_config().clone();
        drop(device);
        let out = peer.wait_with_output().expect("the peer ran");
        assert!(out.status.success(), "the peer failed: {}", String::from_utf8_lossy(&out.stderr));
        let peer: serde_json::Value = serde_json::from_slice(&out.stdout).expect("the peer's JSON");

        let started =
            samples.iter().position(|x| x.echo_seq > 0).expect("the device's samples never reached the server");
        let safe_after = samples[started..].iter().filter(|x| x.state.safe_state).count();
        let (a, b) = (3.0, seconds - 0.5);
        let window: Vec<_> = samples.iter().filter(|s| (a..b).contains(&(s.seq as f64 * h))).collect();
        let e12 = window.iter().map(|s| s.e12[0].hypot(s.e12[1])).fold(0.0, f64::max);
        let p0 = window[0].slave_position;
        let moved =
            window.iter().map(|s| (s.slave_position[0] - p0[0]).hypot(s.slave_position[1] - p0[1])).fold(0.0, f64::max);
        let (forces, first, last) = (
            peer["forces"].as_u64().unwrap(),
            peer["force_first"].as_f64().expect("the peer heard no servo_cf"),
            peer["force_last"].as_f64().unwrap(),
        );
        let heard_hz = forces as f64 / (last - first);
        println!(
            "ROS 2 device at the client: {} server samples, {} in the window {a}–{b} s: max |e12| {:.3} mm, slave moved {:.1} cm; {safe_after} safe-state samples after the first master sample",
            samples.len(),
            window.len(),
            e12 * 1e3,
            moved * 1e2
        );
        println!(
            "gateway: {measured} measured, {refused} refused, {commanded} servo_cf published, {failed} failed; client rendered {rendered}; peer heard {forces} servo_cf over {:.2} s ({heard_hz:.0} Hz, longest gap {:.1} ms), published {} measured_cp; the peer's stalls over 20 ms: {}; {stats:?}",
            last - first,
            peer["force_gap"].as_f64().unwrap() * 1e3,
            peer["cp_sent"],
            peer["gaps"]
        );
        assert_eq!((refused, failed), (0, 0));
        assert_eq!(safe_after, 0, "the session fell into the safe state once running");
        assert!(
            window.len() > 6000 && moved > 0.05,
            "{} samples in the window, the slave moved {moved} m",
            window.len()
        );
        assert!(e12 > 0.0 && e12 < 5e-3, "coordination {e12} m with the device at the client");
        // Every render is published at once: the client kicks the gateway's thread after it. What
        // the peer misses are renders that came while that thread waited for a core (a blackboard
        // keeps the newest: two renders before it runs are one publication) and best-effort DDS's
        // losses: on a loaded two-core host 955, 767 and 763 Hz were seen,
        // and 534 Hz with another test run beside it, less than 500 beside a build. So: more than every
        // fourth render, and — the guarantee that matters — never a gap in the force stream the
        // device's own watchdog would notice (30 ms; unless the peer itself stalled 20 ms or more,
        // as printed above).
        assert!(commanded as f64 >= 0.25 * rendered as f64, "{commanded} servo_cf published for {rendered} renders");
        assert!(heard_hz >= 0.25 * rate, "the peer heard servo_cf at {heard_hz} Hz");
        let gap = peer["force_gap"].as_f64().unwrap();
        let stalled = peer["gaps"].as_array().unwrap().iter().any(|g| g[1].as_f64().unwrap() >= 0.02);
        assert!(gap < 0.03 || stalled, "the peer went {gap} s without a servo_cf");
        assert!(!cfg.root.exists(), "the private configuration's root is left: {cfg:?}");
        let left: Vec<_> = std::fs::read_dir("/dev/shm")
            .map(|d| {
                d.flatten()
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .filter(|f| f.starts_with(&cfg.prefix))
                    .collect()
            })
            .unwrap_or_default();
        assert!(left.is_empty(), "left in /dev/shm: {left:?}");
    });
}
