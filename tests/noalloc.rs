//! The servo path allocates nothing: a counting global allocator watches whole session ticks
//! (read → law update → plant integration) of every built-in scenario, and single law steps.
//!
//! Only allocations made by the counting thread itself are counted (a thread-local switch), so
//! the test harness's own threads cannot disturb the count.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};
use teleop_core::remote::{MasterInput, RemoteSession, WatchdogConfig};
use teleop_core::sim::{scenario, Scenario, Session};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static COUNTING: Cell<bool> = const { Cell::new(false) };
}

fn counting() -> bool {
    COUNTING.try_with(|c| c.get()).unwrap_or(false)
}

fn on_servo_thread() -> bool {
    IS_SERVO.try_with(|c| c.get()).unwrap_or(false)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        if on_servo_thread() {
            SERVO_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if counting() {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        if on_servo_thread() {
            SERVO_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, u64) {
    ALLOCATIONS.store(0, Ordering::SeqCst);
    COUNTING.with(|c| c.set(true));
    let r = f();
    COUNTING.with(|c| c.set(false));
    (r, ALLOCATIONS.load(Ordering::SeqCst))
}

#[test]
fn session_ticks_allocate_nothing() {
    // The counter itself works: one Vec is one allocation.
    let (v, n) = count(|| std::hint::black_box(vec![1u8; 10]));
    assert_eq!((v.len(), n), (10, 1), "the counting allocator missed an allocation");

    for (name, text) in scenario::BUILTIN {
        let mut sc = Scenario::from_toml(text).unwrap();
        // Contacts exercise the environment's loop too.
        sc.environment.contacts.push(teleop_plants::environment::Contact::Disc {
            centre: [0.5, -0.2],
            radius: 0.05,
            stiffness: 2000.0,
            damping: 20.0,
        });
        let mut session = Session::new(&sc).unwrap();
        // Warm up outside the counted region (first-touch paths, lazy statics).
        for _ in 0..10 {
            session.tick().unwrap();
        }
        let (ok, allocs) = count(|| (0..5000).all(|_| session.tick().is_ok()));
        assert!(ok, "{name}: the session stopped while counting");
        assert_eq!(allocs, 0, "{name}: {allocs} heap allocations in 5000 ticks");
    }
}

static SERVO_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static IS_SERVO: Cell<bool> = const { Cell::new(false) };
}

fn mark_servo_thread() {
    IS_SERVO.with(|c| c.set(true));
}

/// A local device and an arm driver in threads of this process (the servo thread's side of the
/// blackboards is the same whichever process writes them), for `seconds`: both at 1 kHz, the
/// driver integrating the slave under the commands. The device goes silent for 100 ms (the
/// safe state), then away altogether for 300 ms and back (its port detached, a new one
/// attached). Returns the driver commands taken, and the device forces taken after it came
/// back.
fn local_peers(cfg: teleop_server::shm::ShmConfig, seconds: f64) -> std::thread::JoinHandle<(u64, u64)> {
    use teleop_server::shm::{DeviceEnd, DriverEnd, EndError};
    std::thread::spawn(move || {
        let mut drv = DriverEnd::create(&cfg, "na-arm").unwrap();
        let mut dev = Some(DeviceEnd::create(&cfg, "na-dev").unwrap());
        let arm = teleop_plants::Wam2::thesis().without_coulomb();
        let mut s = teleop_plants::ArmState::at_rest(teleop_plants::Wam2::start_pose());
        let x0 = arm.chain.end_effector(&s.q);
        let (mut tau, mut commands, mut forces_after) = (nalgebra::Vector2::zeros(), 0, 0);
        let h = 1e-3;
        for k in 1..=(seconds / h) as u64 {
            if k == 1200 {
                dev = None;
            }
            if k >= 1500 && dev.is_none() {
                // The server lets go of the old services once it has seen the device gone.
                match DeviceEnd::create(&cfg, "na-dev") {
                    Ok(d) => dev = Some(d),
                    Err(EndError::Busy) => {}
                    Err(e) => panic!("{e}"),
                }
            }
            if let Some(c) = drv.command.read() {
                tau = nalgebra::Vector2::new(c.tau[0], c.tau[1]);
                commands += 1;
            }
            let mut m = teleop_protocol::shm::ArmStateMsg::at(k, 0, &[s.q[0], s.q[1]]);
            m.qd[..2].copy_from_slice(&[s.qd[0], s.qd[1]]);
            drv.state.write(m);
            if let Some(dev) = dev.as_mut() {
                forces_after += u64::from(dev.force.read().is_some() && k > 1500);
                if !(900..1000).contains(&k) {
                    let x = [x0[0], x0[1] + 0.02 * (k as f64 * h).sin()];
                    dev.state.write(teleop_protocol::shm::DeviceStateMsg::planar(k, 0, x, [0.0; 2], [0.0; 2]));
                }
            }
            let input = teleop_plants::StepInput { tau };
            s = teleop_plants::integrate::step(
                &arm,
                teleop_plants::StepConfig::default(),
                &s,
                0.0,
                h,
                &input,
                |_, _| nalgebra::Vector2::zeros(),
            )
            .unwrap();
            std::thread::sleep(std::time::Duration::from_secs_f64(h));
        }
        (commands, forces_after)
    })
}

/// The running server's two servo threads, with four remote masters streaming to it over loopback
/// UDP (one going silent into the safe state, one reconfigured live), a grasp task started
/// and paused beside them, and a local session whose master is a device and whose slave is an
/// arm driver on shared memory (attached by the supervisor, its master silent for a while,
/// then gone and back: its port detached and a new one attached, on the servo thread), with a
/// Foxglove viewer subscribed to every session's scene and tick all along, and a web page
/// logged in and watching every session it may (their frames and events), the masters' samples
/// sealed and sent by the servo threads themselves: not one allocation
/// on either thread after its loop starts. (The network, control and
/// supervisor threads may allocate; they are not the servo loop.)
#[test]
fn servo_thread_allocates_nothing_while_sessions_run() {
    use teleop_client::{Connection, SimMaster};
    let shm = teleop_server::shm::ShmConfig {
        root: teleop_tests::shm_scratch("noalloc-servo"),
        prefix: format!("t{}_nas_", std::process::id()),
    };
    let peers = local_peers(shm.clone(), 2.5);
    let srv = teleop_server::serve::Server::start(teleop_server::serve::ServerConfig {
        max_sessions: 8,
        // Two servo threads, whatever the machine: the sessions are spread over both.
        servo_threads: 2,
        servo_thread_hook: Some(mark_servo_thread),
        // Every master's sample sealed and sent by the servo thread, however loaded the machine
        // (the default hands the sends over when they would not fit the period).
        send_policy: teleop_server::serve::servo_net::SendPolicy::always(),
        local: Some(teleop_server::serve::LocalConfig { shm: shm.clone(), drivers: vec![] }),
        foxglove: Some("127.0.0.1:0".parse().unwrap()),
        http: Some("127.0.0.1:0".parse().unwrap()),
        ..teleop_server::serve::ServerConfig::loopback(1000.0, vec![("t".into(), b"secret-secret".to_vec())])
    })
    .unwrap();
    let page = web_page(srv.http_addr.unwrap(), 2.5);
    let mut local = Scenario::from_toml(scenario::builtin("umif-assist").unwrap()).unwrap();
    (local.master.device, local.slave.driver) = (Some("na-dev".into()), Some("na-arm".into()));
    srv.start_local(local).unwrap();
    let viewer = foxglove_viewer(srv.foxglove_addr.unwrap(), 2.5);
    let addr = srv.control_addr;
    let clients: Vec<_> = (0..4)
        .map(|i| {
            std::thread::spawn(move || {
                let req = teleop_protocol::control::ScenarioRequest::Builtin { name: "umif-assist".into() };
                let mut conn = Connection::join(addr, "t", b"secret-secret", req).unwrap();
                let mut master = SimMaster::new(
                    teleop_plants::Wam2::thesis().without_coulomb(),
                    teleop_plants::Wam2::start_pose(),
                    teleop_plants::operator::Operator::HandsOff,
                    teleop_plants::StepConfig::default(),
                );
                let seconds = if i == 0 { 1.0 } else { 2.0 };
                teleop_client::drive(&mut conn, &mut master, seconds).unwrap();
                if i == 1 {
                    // A live reconfiguration is applied by the servo thread too.
                    let reply = conn.reconfigure(&["law.assist=false", "law.ks=25"]).unwrap();
                    assert!(matches!(reply, teleop_protocol::control::ServerMsg::Reconfigured { .. }), "{reply:?}");
                    teleop_client::drive(&mut conn, &mut master, 0.5).unwrap();
                }
                if i == 0 {
                    std::thread::sleep(std::time::Duration::from_millis(500)); // silent: safe state
                }
                conn.finish().unwrap();
            })
        })
        .collect();
    // A 3-D session with a remote master (n = 3 samples in, its server samples sealed on the
    // servo thread), silent for a while mid-run: held, safe state, re-synchronised.
    let spatial = std::thread::spawn(move || {
        let req = teleop_protocol::control::ScenarioRequest::Builtin { name: "umif-3d-circle".into() };
        let mut conn = Connection::join(addr, "t", b"secret-secret", req).unwrap();
        let sc = teleop_core::spatial::Scenario3::from_toml(teleop_core::spatial::scenario::BUILTIN[0].1).unwrap();
        let base = nalgebra::Vector3::from(sc.master.base);
        let mut master =
            teleop_client::SimMaster3::new(sc.master.chain(), base, sc.master.q0(), sc.operator, sc.run.step_config());
        teleop_client::drive3(&mut conn, &mut master, 1.0).unwrap();
        std::thread::sleep(std::time::Duration::from_millis(100));
        let r = teleop_client::drive3(&mut conn, &mut master, 1.0).unwrap();
        assert!(r.safe_state_seen, "the silence was not a safe state");
        conn.finish().unwrap();
    });
    // A grasp task session on the same servo thread, started, paused and run on.
    let supervisor = std::thread::spawn(move || {
        let req = teleop_protocol::control::ScenarioRequest::Builtin { name: "grasp".into() };
        let mut sup = teleop_client::Supervisor::join(addr, "t", b"secret-secret", req).unwrap();
        use teleop_protocol::control::ServerMsg;
        let mut ticks = Vec::new();
        assert!(matches!(sup.start().unwrap(), ServerMsg::TaskAck { running: true, .. }));
        sup.receive_until(std::time::Instant::now() + std::time::Duration::from_millis(700), |s, _| ticks.push(s.tick))
            .unwrap();
        assert!(matches!(sup.stop().unwrap(), ServerMsg::TaskAck { running: false, .. }));
        assert!(matches!(sup.start().unwrap(), ServerMsg::TaskAck { running: true, .. }));
        sup.receive_until(std::time::Instant::now() + std::time::Duration::from_millis(700), |s, _| ticks.push(s.tick))
            .unwrap();
        assert!(ticks.last().copied().unwrap_or(0) > 1000, "the task hardly ran: {:?}", ticks.last());
        sup.finish().unwrap();
    });
    for c in clients {
        c.join().unwrap();
    }
    supervisor.join().unwrap();
    spatial.join().unwrap();
    let (commands, forces) = peers.join().unwrap();
    let viewed = viewer.join().unwrap();
    let (page_frames, page_events) = page.join().unwrap();
    let ticks = srv.servo_stats().ticks_per_thread();
    // The masters' samples were sealed and sent from the servo thread itself (sendmmsg,
    // `SendPolicy::always`): that path is among what allocated nothing.
    let sent_by_servo = srv.servo_stats().sent_here;
    let sent_by_each: Vec<u64> = srv.servo_thread_stats().iter().map(|t| t.sent_here).collect();
    srv.stop();
    assert!(sent_by_servo > 1000, "the servo threads sent only {sent_by_servo} samples themselves");
    assert!(sent_by_each.iter().all(|&n| n > 100), "a servo thread hardly sent: {sent_by_each:?}");
    println!("local peers took {commands} driver commands, and {forces} device forces after the device came back");
    assert!(ticks > 1500, "the servo loop ran only {ticks} ticks");
    assert!(commands > 1000, "the local session hardly ran: {commands} commands");
    assert!(forces > 200, "the device was not re-attached: {forces} forces after it came back");
    assert!(viewed > 100, "the Foxglove viewer got only {viewed} messages");
    assert!(page_frames > 50, "the web page got only {page_frames} frames");
    assert!(page_events > 0, "the web page saw no event (a safe state, a reconfiguration)");
    assert_eq!(SERVO_ALLOCATIONS.load(Ordering::SeqCst), 0, "allocations on the servo thread");
    remove_prefix(&shm.prefix);
    teleop_tests::remove_shm_scratch(&shm.root);
}

/// A web page for `seconds`: logged in as the masters' credential, it watches every session
/// the list shows and returns the frames and events it got.
fn web_page(addr: std::net::SocketAddr, seconds: f64) -> std::thread::JoinHandle<(u64, u64)> {
    std::thread::spawn(move || {
        let mut page = teleop_tests::browser::PageClient::connect(addr);
        page.send(&serde_json::json!({"op": "login", "id": "t", "secret": "secret-secret"}));
        let (mut frames, mut events) = (0, 0);
        let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
        while std::time::Instant::now() < end {
            let Some(m) = page.next_op(&["sessions", "frame", "event"], std::time::Duration::from_millis(100)) else {
                continue;
            };
            match m["op"].as_str() {
                Some("sessions") => {
                    let ids: Vec<serde_json::Value> =
                        m["sessions"].as_array().unwrap().iter().map(|s| s["session"].clone()).collect();
                    page.send(&serde_json::json!({"op": "watch", "sessions": ids}));
                }
                Some("frame") => frames += 1,
                _ => events += 1,
            }
        }
        (frames, events)
    })
}

/// A Foxglove viewer for `seconds`: it subscribes to every channel advertised and returns the
/// data messages it got.
fn foxglove_viewer(addr: std::net::SocketAddr, seconds: f64) -> std::thread::JoinHandle<u64> {
    use tungstenite::client::IntoClientRequest;
    std::thread::spawn(move || {
        let mut req = format!("ws://{addr}").into_client_request().unwrap();
        req.headers_mut().insert("Sec-WebSocket-Protocol", "foxglove.websocket.v1".parse().unwrap());
        let stream = std::net::TcpStream::connect(addr).unwrap();
        stream.set_read_timeout(Some(std::time::Duration::from_millis(50))).unwrap();
        let (mut ws, _) = tungstenite::client(req, stream).unwrap();
        let (mut data, mut next_sub) = (0u64, 0u32);
        let end = std::time::Instant::now() + std::time::Duration::from_secs_f64(seconds);
        while std::time::Instant::now() < end {
            match ws.read() {
                Ok(tungstenite::Message::Text(t)) => {
                    let m: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                    if m["op"] == "advertise" {
                        let subs: Vec<serde_json::Value> = m["channels"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|c| {
                                next_sub += 1;
                                serde_json::json!({"id": next_sub, "channelId": c["id"]})
                            })
                            .collect();
                        let sub = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(tungstenite::Message::Text(sub.to_string().into())).unwrap();
                    }
                }
                Ok(tungstenite::Message::Binary(_)) => data += 1,
                Ok(_) => {}
                Err(tungstenite::Error::Io(e))
                    if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => {}
                Err(e) => panic!("the viewer's connection: {e}"),
            }
        }
        data
    })
}

/// Every /dev/shm object of an iceoryx2 prefix (its global segment outlives the nodes).
fn remove_prefix(prefix: &str) {
    for f in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if f.file_name().to_string_lossy().starts_with(prefix) {
            let _ = std::fs::remove_file(f.path());
        }
    }
}

/// The remote-master session (what the networked servo loop steps): normal ticks, held
/// samples, the safe state and re-synchronisation allocate nothing either — without delay
/// compensation and with each method's server half.
#[test]
fn remote_session_ticks_allocate_nothing() {
    for method in ["none", "tdpa", "wave", "model"] {
        let sc = Scenario::from_toml(scenario::builtin("umif-assist").unwrap())
            .unwrap()
            .with_sets(&[format!("link.compensation={method:?}")])
            .unwrap();
        let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
        let x0 = nalgebra::Vector2::new(0.5781, -0.1324);
        let sample = |k: u64| MasterInput {
            seq: k,
            x: x0 + nalgebra::Vector2::new(0.0, 1e-5 * k as f64),
            xd: nalgebra::Vector2::new(0.0, 0.01),
            f_h: nalgebra::Vector2::zeros(),
            // The wave a master moving at ẋ would send with nothing coming back: √(2b) ẋ.
            report: teleop_core::link::PortReport {
                energy: 1e-3 * k as f64,
                wave: nalgebra::Vector2::new(0.0, 0.01 * (2.0 * 100.0f64).sqrt()),
                safe: false,
                echo_seq: 0,
            },
            buttons: Default::default(),
            renders_force: true,
        };
        for k in 1..10 {
            remote.tick(Some(sample(k))).unwrap();
        }
        let (ok, allocs) = count(|| {
            (10..3000u64).all(|k| {
                let input = (!(1000..1500).contains(&k) && k % 7 != 0).then(|| sample(k));
                remote.tick(input).is_ok()
            })
        });
        assert!(ok, "{method}: the remote session stopped while counting");
        assert!(remote.stats.watchdog_trips == 1 && remote.stats.held > 500, "{method}: {:?}", remote.stats);
        assert_eq!(allocs, 0, "{method}: {allocs} heap allocations in the remote session");
    }
}

/// What the servo thread calls on the local path allocates nothing: reading a blackboard
/// entry (`Inlet::read`, validation included) and writing one (`Outlet::write`). The reason the
/// servo path uses blackboards at all is asserted beside it: iceoryx2 0.10's publish–subscribe
/// allocates once per message sent (each loaned sample gets a reference-counted shared state,
/// `ChunkMutSharedState::new`); receiving allocates nothing. Exact counts, so that a change in
/// iceoryx2 shows here (docs/DESIGN.md, "Local zero-copy path").
#[test]
fn blackboards_allocate_nothing_and_publish_subscribe_sends_once() {
    use iceoryx2::prelude::*;
    use teleop_protocol::shm::{ArmStateMsg, JointCommandMsg};
    use teleop_server::shm::{DriverEnd, DriverPort, ShmConfig};
    let cfg =
        ShmConfig { root: teleop_tests::shm_scratch("noalloc"), prefix: format!("t{}_noalloc_", std::process::id()) };
    let mut end = DriverEnd::create(&cfg, "na").unwrap();
    let node = cfg.node("pubsub").unwrap();
    let node2 = cfg.node("servo").unwrap();
    let mut port = DriverPort::open(&node2, "na").unwrap().expect("the driver's services exist");
    let cmd = JointCommandMsg { seq: 1, stamp_ns: 0, echo_seq: 0, joints: 2, safe: 0, tau: [0.0; 7] };
    let (mut got, mut allocs) = (0, 0);
    for i in 1..=1000 {
        allocs += count(|| end.state.write(ArmStateMsg::at(i, 0, &[0.1, 0.2]))).1;
        let (m, n) = count(|| port.state.read());
        allocs += n;
        let mut c = cmd;
        c.seq = i;
        allocs += count(|| port.command.write(c)).1;
        let (r, n) = count(|| end.command.read());
        allocs += n;
        got += u64::from(m.is_some()) + u64::from(r.is_some());
    }
    println!("1000 blackboard exchanges: {allocs} allocations");
    assert_eq!(got, 2000, "values lost in a same-thread exchange");
    assert_eq!(allocs, 0, "the servo path's blackboard reads or writes allocated");

    let name = ServiceName::new("teleop/noalloc/pubsub").unwrap();
    let svc = node.service_builder(&name).publish_subscribe::<u64>().open_or_create().unwrap();
    let publisher = svc.publisher_builder().create().unwrap();
    let subscriber = svc.subscriber_builder().create().unwrap();
    for i in 0..10 {
        publisher.send_copy(i).unwrap();
        while subscriber.receive().unwrap().is_some() {}
    }
    let (mut n_send, mut n_recv, mut received) = (0, 0, 0);
    for i in 0..1000u64 {
        n_send += count(|| publisher.send_copy(i).unwrap()).1;
        let (r, n) = count(|| subscriber.receive().unwrap().map(|s| *s.payload()));
        n_recv += n;
        received += u64::from(r == Some(i));
    }
    println!("1000 publish–subscribe messages: {n_send} allocations sending, {n_recv} receiving");
    assert_eq!(received, 1000);
    assert_eq!(n_recv, 0, "receiving allocated");
    assert_eq!(n_send, 1000, "iceoryx2's send no longer allocates once per message: revisit the design");
    drop((publisher, subscriber, svc, port, end, node, node2));
    remove_prefix(&cfg.prefix);
    teleop_tests::remove_shm_scratch(&cfg.root);
}

/// The continuum experiment as a served task (what the servo thread steps for it): controller,
/// network and plant ticks, started, paused and run on, allocate nothing.
#[test]
fn continuum_task_ticks_allocate_nothing() {
    let text = teleop_core::continuum::scenario::builtin("continuum-table").unwrap();
    let sc = teleop_core::continuum::ContinuumScenario::from_toml(text).unwrap();
    let mut task = teleop_core::continuum::task::ContinuumTask::new(&sc);
    task.set_running(true);
    for _ in 0..10 {
        task.tick().unwrap();
    }
    let (ok, allocs) = count(|| {
        (0..3000).all(|k| {
            if k == 1000 || k == 1500 {
                task.set_running(k == 1500);
            }
            task.tick().is_ok()
        })
    });
    assert!(ok, "the task stopped while counting");
    assert_eq!(allocs, 0, "{allocs} heap allocations in the continuum task");
}

/// The continuum grasp as a served task (what the servo thread steps for it): the approach,
/// the planner taking over (its filter built on the servo thread), contact, the stop rule and
/// the hold — started, paused and run on — allocate nothing.
#[test]
fn continuum_grasp_task_ticks_allocate_nothing() {
    use teleop_core::continuum::grasp::{GraspScenario, GraspTask};
    let sc = GraspScenario::builtin();
    let mut task = GraspTask::new(&sc);
    task.set_running(true);
    task.tick().unwrap();
    let ticks = (sc.run.duration * sc.run.rate_hz) as u64;
    let (ok, allocs) = count(|| {
        (0..ticks).all(|k| {
            if k == 1000 || k == 1500 {
                task.set_running(k == 1500);
            }
            task.tick().is_ok()
        })
    });
    assert!(ok, "the task stopped while counting");
    assert!(
        task.state().finished && task.state().completed,
        "the counted run did not reach the hold: {:?}",
        task.state()
    );
    assert_eq!(allocs, 0, "{allocs} heap allocations in the continuum grasp task");
}

/// A 3-D session with a remote master, tick by tick as the servo thread runs it: the device's
/// inverse kinematics and task model from each sample, the law, the WAM — through held samples,
/// the watchdog's safe state and the re-synchronisation — allocates nothing.
#[test]
fn remote_3d_session_ticks_allocate_nothing() {
    use teleop_core::spatial::{MasterInput3, RemoteSession3, Scenario3};
    let sc = Scenario3::from_toml(teleop_core::spatial::scenario::BUILTIN[0].1).unwrap();
    let mut s = RemoteSession3::new(&sc, teleop_core::remote::WatchdogConfig::default_for(1000.0)).unwrap();
    let (chain, base) = (sc.master.chain::<3>(), nalgebra::Vector3::from(sc.master.base));
    let x0 = base + chain.tool_position(&sc.master.q0::<3>());
    let sample = |k: u64| {
        let a = k as f64 * 1e-3;
        MasterInput3 {
            seq: k + 1,
            x: x0 + nalgebra::Vector3::new(0.01 * a.sin(), 0.01 * (1.0 - a.cos()), 0.0),
            xd: nalgebra::Vector3::new(0.01 * a.cos(), 0.01 * a.sin(), 0.0),
            f_h: nalgebra::Vector3::zeros(),
            report: Default::default(),
            buttons: teleop_core::buttons::Buttons::PRESENT,
            renders_force: true,
        }
    };
    for k in 0..10 {
        s.tick(Some(sample(k))).unwrap();
    }
    let (safe, allocs) = count(|| {
        (10..3000u64).fold(0u64, |safe, k| {
            let input = (!(1000..1100).contains(&k)).then(|| sample(k));
            safe + u64::from(s.tick(input).expect("the session runs").safe_state)
        })
    });
    assert!(safe > 50, "the silence was no safe state ({safe} ticks)");
    assert_eq!(s.stats.resumes, 1, "the session did not resume: {:?}", s.stats);
    assert_eq!(allocs, 0, "{allocs} heap allocations in 2990 ticks");
}

/// Every built-in 3-D teleoperation session as a served task: both spatial task models (the
/// WAM's dynamically consistent inverse, Newton–Euler by dual numbers), the law in n = 3, the
/// posture term and the 3-D environment's contact and friction — started, paused and run on —
/// allocate nothing.
#[test]
fn spatial_session_ticks_allocate_nothing() {
    use teleop_core::task::TaskScenario;
    for (name, text) in teleop_core::spatial::scenario::BUILTIN {
        let sc = TaskScenario::parse(text, &[]).expect("a task").expect("valid");
        let mut task = sc.hosted();
        task.set_running(true);
        for _ in 0..10 {
            task.tick().unwrap();
        }
        let (ok, allocs) = count(|| {
            (0..3000).all(|k| {
                if k == 1000 || k == 1500 {
                    task.set_running(k == 1500);
                }
                task.tick().is_ok()
            })
        });
        assert!(ok, "{name}: the task stopped while counting");
        assert_eq!(allocs, 0, "{name}: {allocs} heap allocations in 3000 ticks");
    }
}
