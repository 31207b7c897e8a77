//! Sessions through the plane: admission, resume, leave, observers, reconfiguration,
//! tasks, bad lines, the order of requests, and the end of the server.

use super::*;

#[test]
fn a_connection_holds_one_session_and_requests_need_one() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.ks=3".into()], session: None }, 0);
    assert_eq!(refusal(shell.last_to(1)).0, "join first");
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(refusal(shell.last_to(1)).0, "join first");
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert_eq!(refusal(shell.last_to(1)).0, "this connection already has a session");
    send(&mut p, &mut shell, 1, &observe_msg(1, 9000), 0);
    assert_eq!(refusal(shell.last_to(1)).0, "this connection already has a session");
    assert_eq!(shell.admitted.len(), 1);
}

#[test]
fn a_full_server_refuses_and_a_failed_admission_frees_its_slot() {
    let (mut p, mut shell, _) = joined("umif-assist");
    p.open(2, LOOPBACK);
    shell.refuse_admission = Some("cannot record the session: disk full".into());
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("mif-assist"), None, None), 0);
    assert_eq!(refusal(shell.last_to(2)).0, "cannot record the session: disk full");
    assert_eq!(p.sessions().len(), 1, "the refused session is gone");
    shell.refuse_admission = None;
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("mif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Joined { .. }), "its slot was free again");
    p.open(3, LOOPBACK);
    send(&mut p, &mut shell, 3, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert_eq!(refusal(shell.last_to(3)).0, "the server is full");
}

#[test]
fn what_a_scenario_asks_for_is_checked_before_admission() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    let text = |from: &str, to: &str| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen(from, to, 1),
    };
    let cases = [
        (builtin("nope"), "scenario.name", "no built-in scenario \"nope\""),
        (text("rate_hz = 1000", "rate_hz = 2000"), "run.rate_hz", "servo loop runs at 1000 Hz"),
        (text("[master]", "[master]\ndevice = \"d0\""), "master.device", "started by the server"),
        (text("[slave]", "[slave]\ndriver = \"wam\""), "slave.driver", "no local path"),
        (text("[run]", "[run]\nbogus = 1"), "scenario", "bogus"),
        (builtin("grasp"), "watch_port", "give watch_port"),
    ];
    for (scenario, field, why) in cases {
        send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, scenario, None, None), 0);
        let (reason, f) = refusal(shell.last_to(1));
        assert_eq!(f, Some(field), "{reason}");
        assert!(reason.contains(why), "{field}: {reason}");
    }
    assert!(shell.admitted.is_empty());
}

#[test]
fn hardware_is_offered_to_remote_masters_by_name_and_used_by_one_session_at_a_time() {
    let offers = Offers { local_path: true, drivers: vec!["wam".into()], ros2: false, ros2_arms: vec![] };
    let mut p = ControlPlane::new(ControlConfig { offers, slots: 4, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let with_slave = |line: &str| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen("[slave]", &format!("[slave]\n{line}"), 1),
    };
    for c in 1..=4 {
        p.open(c, LOOPBACK);
    }
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, with_slave("driver = \"other\""), None, None), 0);
    assert_eq!(
        refusal(shell.last_to(1)),
        ("this server offers no arm driver \"other\" to remote masters", Some("slave.driver"))
    );
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, with_slave("ros2 = \"/wam\""), None, None), 0);
    assert_eq!(refusal(shell.last_to(1)).1, Some("slave.ros2"));
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, with_slave("driver = \"wam\""), None, None), 0);
    let &ServerMsg::Joined { session, .. } = shell.last_to(1) else { panic!("{:?}", shell.sent) };
    assert_eq!(shell.admitted[0].claims, vec![Claim { role: Role::Driver, name: "wam".into() }]);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, with_slave("driver = \"wam\""), None, None), 0);
    let (reason, field) = refusal(shell.last_to(2));
    assert!(reason.contains(&format!("in use by session {session:016x}")) && field == Some("slave.driver"));
    // The server's own session may use a driver it does not offer, and names a device.
    let mut own = catalog::load_teleop("umif-assist", &[], &|_| Err(std::io::ErrorKind::NotFound.into())).unwrap();
    (own.master.device, own.slave.driver) = (Some("d0".into()), Some("bench-arm".into()));
    let id = p.start_local(own.clone()).unwrap();
    shell.run(&mut p);
    assert_eq!(p.session(id).unwrap().claims.len(), 2);
    assert!(p.start_local(own).unwrap_err().contains("in use"), "its device and driver are taken");
    // Leaving frees the arm for the next master.
    send(&mut p, &mut shell, 1, &ClientMsg::Leave {}, 0);
    send(&mut p, &mut shell, 3, &join_msg("demo", SECRET, with_slave("driver = \"wam\""), None, None), 0);
    assert!(matches!(shell.last_to(3), ServerMsg::Joined { .. }));
}

#[test]
fn a_lost_master_waits_to_be_resumed_by_its_credential_within_the_grace_period() {
    let (mut p, mut shell, id) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &observe_msg(id, 9100), 0);
    p.closed(1, SECOND);
    shell.run(&mut p);
    let lost = shell.events.last().unwrap();
    assert_eq!((lost.2, &lost.4), (events::CONNECTION_LOST, &vec![2]), "told to the observer");
    assert!(p.session(id).unwrap().orphaned);
    // Another credential cannot take it over.
    p.open(3, LOOPBACK);
    let other = join_msg("trainer", b"trainer-secret", builtin("umif-assist"), Some(id), None);
    send(&mut p, &mut shell, 3, &other, 2 * SECOND);
    assert_eq!(refusal(shell.last_to(3)).1, Some("resume"));
    // Its own credential can, under a fresh key.
    p.open(4, LOOPBACK);
    send(&mut p, &mut shell, 4, &join_msg("demo", SECRET, builtin("ignored"), Some(id), None), 3 * SECOND);
    let ServerMsg::Joined { session, .. } = shell.last_to(4) else { panic!("{:?}", shell.sent) };
    assert_eq!(*session, id);
    let key = shell.client_key(4, id);
    assert_eq!(shell.rekeyed, vec![(id, key, None)]);
    assert_ne!(key, shell.admitted[0].key, "a fresh key");
    let back = shell.events.last().unwrap();
    assert_eq!((back.2, back.4.clone()), (events::REATTACHED, vec![4, 2]));
    // Lost again, and not resumed within the grace: ended.
    p.closed(4, 4 * SECOND);
    p.poll(13 * SECOND);
    shell.run(&mut p);
    assert!(shell.ended.is_empty(), "still within the grace period");
    p.poll(15 * SECOND);
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![id]);
    assert_eq!(shell.events.last().unwrap().2, events::ENDED);
    assert!(shell.closed.contains(&2), "the observer's connection closes after `ended`");
    p.open(5, LOOPBACK);
    send(&mut p, &mut shell, 5, &join_msg("demo", SECRET, builtin("umif-assist"), Some(id), None), 16 * SECOND);
    assert_eq!(refusal(shell.last_to(5)).1, Some("resume"));
}

#[test]
fn leaving_ends_the_session_and_closes_after_ended() {
    let (mut p, mut shell, id) = joined("umif-assist");
    send(&mut p, &mut shell, 1, &ClientMsg::Leave {}, 0);
    assert_eq!(shell.ended, vec![id]);
    assert_eq!(shell.events.last().map(|e| (e.2, e.4.clone())), Some((events::ENDED, vec![1])));
    assert_eq!(shell.closed, vec![1]);
    p.closed(1, SECOND);
    p.poll(100 * SECOND);
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![id], "ended once");
    assert!(p.sessions().is_empty());
}

#[test]
fn observers_subscribe_with_their_own_key_up_to_the_cap_and_cannot_steer() {
    let (mut p, mut shell, id) = joined("umif-assist");
    for c in 2..=5 {
        p.open(c, LOOPBACK);
    }
    let watch = |session, port| observe_as("watcher", b"watcher-secret", session, port);
    send(&mut p, &mut shell, 2, &watch(id + 1, 9100), 0);
    assert_eq!(refusal(shell.last_to(2)), ("no such session", Some("session")));
    send(&mut p, &mut shell, 2, &watch(id, 0), 0);
    assert_eq!(refusal(shell.last_to(2)).1, Some("udp_port"));
    send(&mut p, &mut shell, 2, &watch(id, 9100), 0);
    let ServerMsg::Observing { session, observer, dim, .. } = shell.last_to(2) else { panic!() };
    assert_eq!((*session, *dim), (id, 2));
    let key = shell.client_key(2, *observer);
    assert_eq!(shell.observers, vec![(id, *observer, key, SocketAddr::new(LOOPBACK, 9100))]);
    let ev = shell.events.last().unwrap();
    assert_eq!(
        (ev.2, ev.3.as_str(), ev.4.clone()),
        (events::OBSERVER, "watcher observes from 127.0.0.1:9100", vec![1, 2])
    );
    send(&mut p, &mut shell, 3, &observe_msg(id, 9101), 0);
    send(&mut p, &mut shell, 4, &observe_msg(id, 9102), 0);
    assert_eq!(refusal(shell.last_to(4)).0, "the session already has 2 observers");
    for session in [None, Some(id)] {
        send(&mut p, &mut shell, 2, &reconfigure(&["law.ks=3"], session), 0);
        let refused = ("credential \"watcher\" (observer) may not reconfigure a session", Some("session"));
        assert_eq!(refusal(shell.last_to(2)), refused, "{session:?}");
    }
    assert_eq!(p.auth_counters().forbidden, 2);
    send(&mut p, &mut shell, 2, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(refusal(shell.last_to(2)).0, "observers cannot start or stop the task");
    assert!(shell.servo.is_empty());
    // One leaves, one is lost: both stop receiving, and a place is free again.
    send(&mut p, &mut shell, 2, &ClientMsg::Leave {}, 0);
    p.closed(3, 0);
    shell.run(&mut p);
    assert_eq!(shell.removed.len(), 2);
    assert!(shell.closed.contains(&2));
    send(&mut p, &mut shell, 4, &observe_msg(id, 9102), 0);
    assert!(matches!(shell.last_to(4), ServerMsg::Observing { .. }));
    assert_eq!(p.session(id).unwrap().observers, 1);
}

#[test]
fn reconfiguration_changes_only_the_law_at_the_tick_the_servo_thread_names() {
    let (mut p, mut shell, id) = joined("umif-assist");
    let reconf = |set: &[&str]| reconfigure(set, None);
    for (set, field) in [
        (&[][..], "set"),
        (&["run.rate_hz=2000"][..], "run.rate_hz"),
        (&["law.kind=\"mif\""][..], "law.kind"),
        (&["law.ks=-1"][..], "set"),
    ] {
        send(&mut p, &mut shell, 1, &reconf(set), 0);
        assert_eq!(refusal(shell.last_to(1)).1, Some(field), "{set:?}");
    }
    shell.acks = vec![Ack::At(17), Ack::At(18)];
    send(&mut p, &mut shell, 1, &reconf(&["law.assist=false", "law.ks=25"]), 0);
    assert_eq!(shell.last_to(1), &ServerMsg::Reconfigured { tick: 17 });
    let ev = shell.events.last().unwrap();
    assert_eq!((ev.1, ev.2, ev.3.as_str()), (At::Tick(17), events::RECONFIGURED, "law.assist=false law.ks=25"));
    // The next change starts from the last one.
    send(&mut p, &mut shell, 1, &reconf(&["law.beta=9"]), 0);
    let ServoCommand::Retune(LawConfig::Umif { assist, ks, beta, .. }) = shell.servo[1].2 else { panic!() };
    assert_eq!((assist, ks, beta), (false, 25.0, 9.0));
    // A change the servo thread could not take is undone.
    shell.acks = vec![Ack::Busy, Ack::At(30)];
    send(&mut p, &mut shell, 1, &reconf(&["law.ks=99"]), 0);
    assert_eq!(refusal(shell.last_to(1)).0, "the servo loop is busy; try again");
    send(&mut p, &mut shell, 1, &reconf(&["law.alpha=5"]), 0);
    let ServoCommand::Retune(LawConfig::Umif { ks, alpha, .. }) = shell.servo[3].2 else { panic!() };
    assert_eq!((ks, alpha), (25.0, 5.0), "built on the last change that applied");
    // A change waiting for its acknowledgement when the session ends.
    shell.hold_servo = true;
    send(&mut p, &mut shell, 1, &reconf(&["law.ks=30"]), 0);
    let ticket = shell.servo[4].0;
    p.acked(ticket, Ack::Gone);
    shell.run(&mut p);
    assert_eq!(refusal(shell.last_to(1)).0, "the session is no longer running");
    // The ROS 2 services take the same path, answered by request.
    shell.hold_servo = false;
    shell.acks = vec![Ack::At(50)];
    p.reconfigure_request(77, id, &["law.assist=true".into()]);
    p.reconfigure_request(78, id, &["master.p=[1,1,1]".into()]);
    shell.run(&mut p);
    let answer = |r: u64| shell.answers.iter().find(|(q, _)| *q == r).map(|(_, a)| a.clone());
    assert_eq!(answer(77), Some(Ok(50)));
    let Some(Err(why)) = answer(78) else { panic!("{:?}", shell.answers) };
    assert!(why.starts_with("master.p:"), "{why}");
}

#[test]
fn a_task_session_streams_to_its_supervisor_and_is_started_and_stopped() {
    let (mut p, mut shell, id) = joined("grasp");
    let a = &shell.admitted[0];
    assert!(matches!(*a.hosted, Hosted::Task(_)) && a.dim == 3);
    assert_eq!(a.peer, Some(SocketAddr::new(LOOPBACK, 9000)));
    shell.acks = vec![Ack::At(0), Ack::At(120)];
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(shell.last_to(1), &ServerMsg::TaskAck { running: true, tick: 0 });
    assert_eq!(shell.servo[0].2, ServoCommand::Task(true));
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Stop }, 0);
    assert_eq!(shell.last_to(1), &ServerMsg::TaskAck { running: false, tick: 120 });
    let names: Vec<_> = shell.events.iter().map(|e| (e.1, e.2)).collect();
    assert_eq!(names, vec![(At::Tick(0), events::STARTED), (At::Tick(120), events::PAUSED)]);
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.ks=3".into()], session: None }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("a task session takes start and stop"));
    // Once finished it cannot be started again.
    p.stream_event(id, 5000, events::FINISHED, String::new());
    let Some(Effect::Event { at, conns, record, .. }) = p.poll_effect() else { panic!("not told") };
    assert_eq!((at, conns, record), (At::Tick(5000), vec![1], false), "told, not recorded twice");
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("finished its run"));
    // A teleoperation session has no task to start; a resumed task names its port again.
    p.closed(1, 0);
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), Some(id), None), 0);
    assert_eq!(refusal(shell.last_to(2)).1, Some("watch_port"));
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), Some(id), Some(9300)), 0);
    assert_eq!(shell.rekeyed.last().unwrap().2, Some(SocketAddr::new(LOOPBACK, 9300)));
    let (mut p, mut shell, _) = joined("umif-assist");
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("not a task session"));
}

/// A 3-D scenario joined without a supervisor's port is a teleoperation session with the
/// client as its master (n = 3, no peer before its first datagram): not a task to start, its
/// law not reconfigured live (yet), listed under its own name and law. With a port, the same
/// scenario is the served task it always was.
#[test]
fn a_3d_scenario_joined_without_a_watch_port_has_the_client_as_its_master() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-3d-circle"), None, None), 0);
    assert!(matches!(shell.last_to(1), ServerMsg::Joined { dim: 3, link: None, .. }), "{:?}", shell.last_to(1));
    let a = &shell.admitted[0];
    assert!(matches!(*a.hosted, Hosted::Teleop3(_)) && a.dim == 3 && a.peer.is_none());
    send(&mut p, &mut shell, 1, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert!(refusal(shell.last_to(1)).0.contains("not a task session"));
    send(&mut p, &mut shell, 1, &reconfigure(&["law.ks=25"], None), 0);
    assert!(refusal(shell.last_to(1)).0.contains("not reconfigured live yet"));
    let listed = p.visible("demo", credential::Role::Operator);
    assert_eq!((listed[0].scenario.as_str(), listed[0].law.as_str()), ("umif-3d-circle", "umif"));
    let (_, shell, _) = joined("umif-3d-circle");
    assert!(matches!(*shell.admitted[0].hosted, Hosted::Task(_)), "with a watch port: the served task");
}

#[test]
fn a_session_the_servo_thread_stopped_is_told_and_ended() {
    let (mut p, mut shell, id) = joined("umif-assist");
    p.failed(id);
    p.failed(id);
    shell.run(&mut p);
    assert_eq!(shell.event_names(), vec![events::FAILED], "told once");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &observe_msg(id, 9100), 0);
    assert_eq!(refusal(shell.last_to(2)).0, "no such session");
    p.poll(0);
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![id]);
    assert_eq!(shell.event_names(), vec![events::FAILED, events::ENDED]);
    assert!(shell.closed.is_empty(), "the master's connection stays, to read why");
}

#[test]
fn bad_lines_are_refused_and_a_line_too_long_closes_the_connection() {
    let (mut p, mut shell, _) = joined("umif-assist");
    p.receive(1, b"{\"type\":\"dance\"}\n\xff\xfe\n", 0);
    shell.run(&mut p);
    let got: Vec<_> = shell.to(1)[2..].iter().map(|m| refusal(m).0.to_string()).collect();
    assert!(got[0].starts_with("control line is not a valid message"), "{got:?}");
    assert!(got[1].contains("not UTF-8"), "{got:?}");
    assert!(shell.closed.is_empty());
    let long = vec![b'x'; control::MAX_LINE + 10];
    p.receive(1, &long, 0);
    p.receive(1, b"\n{\"type\":\"leave\"}\n", 0);
    shell.run(&mut p);
    assert!(refusal(shell.last_to(1)).0.contains("exceeds"));
    assert_eq!(shell.closed, vec![1]);
    assert!(shell.ended.is_empty(), "nothing after the long line was read: no leave");
    // Closed by the server, not left: the session waits to be resumed.
    p.closed(1, 0);
    assert!(p.sessions()[0].orphaned);
}

#[test]
fn stopping_the_server_ends_every_session() {
    let (mut p, mut shell, _) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), None, Some(9200)), 0);
    p.end_all();
    shell.run(&mut p);
    assert_eq!(shell.ended.len(), 2);
    assert!(p.sessions().is_empty());
}

#[test]
fn requests_in_one_read_are_handled_in_order_each_after_the_answer_to_the_one_before() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    // A join, a second join and a leave in one read: the second is refused, as the connection
    // already has the first's session, and the leave ends that session.
    let join = handshake(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    let mut bytes = line(join.as_ref().unwrap());
    bytes.extend(line(join.as_ref().unwrap()));
    bytes.extend(line(&ClientMsg::Leave {}));
    p.receive(1, &bytes, 0);
    shell.run(&mut p);
    let to1 = &shell.to(1)[1..];
    assert!(matches!(to1[0], ServerMsg::Joined { .. }), "{to1:?}");
    assert_eq!(refusal(to1[1]).0, "this connection already has a session");
    assert_eq!(shell.admitted.len(), 1);
    assert_eq!(shell.ended.len(), 1, "the leave ended the session");
    assert!(p.sessions().is_empty() && shell.closed == vec![1]);
    // A task start and a bad line: the acknowledgement, then the refusal.
    let (mut p, mut shell, _) = joined("grasp");
    shell.hold_servo = true;
    let mut bytes = line(&ClientMsg::Task { action: TaskAction::Start });
    bytes.extend(b"nonsense\n");
    p.receive(1, &bytes, 0);
    shell.run(&mut p);
    assert_eq!(shell.to(1).len(), 2, "the bad line waits behind the unanswered start");
    p.acked(shell.servo[0].0, Ack::At(0));
    shell.run(&mut p);
    let to1 = shell.to(1);
    assert_eq!(to1[2], &ServerMsg::TaskAck { running: true, tick: 0 });
    assert!(refusal(to1[3]).0.starts_with("control line is not a valid message"));
}

#[test]
fn a_connection_piling_up_requests_behind_an_unanswered_one_is_closed() {
    let (mut p, mut shell, _) = joined("grasp");
    shell.hold_servo = true;
    let mut bytes = line(&ClientMsg::Task { action: TaskAction::Start });
    bytes.extend(b"x\n".repeat(super::plane::MAX_BACKLOG + 1));
    p.receive(1, &bytes, 0);
    shell.run(&mut p);
    assert!(refusal(shell.last_to(1)).0.contains("wait for an answer"), "{:?}", shell.sent);
    assert_eq!(shell.closed, vec![1]);
}

#[test]
fn a_refused_change_is_undone_unless_a_later_one_carries_it() {
    let (mut p, mut shell, id) = joined("umif-assist");
    shell.hold_servo = true;
    // Two changes in flight (from the connection and the ROS 2 services); the first finds the
    // servo queue full, the second is taken: the second carried the first, so it stays.
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.ks=30".into()], session: None }, 0);
    p.reconfigure_request(5, id, &["law.beta=9".into()]);
    shell.run(&mut p);
    let (first, second) = (shell.servo[0].0, shell.servo[1].0);
    p.acked(first, Ack::Busy);
    p.acked(second, Ack::At(10));
    shell.hold_servo = false;
    send(&mut p, &mut shell, 1, &ClientMsg::Reconfigure { set: vec!["law.alpha=5".into()], session: None }, 0);
    let ServoCommand::Retune(LawConfig::Umif { ks, beta, alpha, .. }) = shell.servo[2].2 else { panic!() };
    assert_eq!((ks, beta, alpha), (30.0, 9.0, 5.0), "the plane's scenario is the servo thread's");
}

#[test]
fn a_session_admitted_while_the_server_stops_is_ended_too() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    let join = handshake(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    p.receive(1, &line(&join.unwrap()), 0);
    let Some(Effect::Admit(a)) = p.poll_effect() else { panic!("no admission") };
    p.end_all();
    p.admitted(a.session, Ok(()));
    shell.run(&mut p);
    assert_eq!(shell.ended, vec![a.session]);
}
