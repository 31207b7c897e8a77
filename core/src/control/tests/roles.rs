//! Credential roles (operator, observer, trainer) and the session list each may see.

use super::*;

/// An observer's credential proves itself and is then refused a join and a resume, with its
/// role named (and counted): it may still observe, on the same connection.
#[test]
fn an_observer_credential_is_refused_a_join_and_a_resume_with_the_reason_named() {
    let (mut p, mut shell, id) = joined("umif-assist");
    p.closed(1, 0); // the session waits to be resumed
    p.open(2, LOOPBACK);
    let refused = "credential \"watcher\" (observer) may not join or resume a session, only observe";
    for resume in [None, Some(id)] {
        send(&mut p, &mut shell, 2, &join_msg("watcher", b"watcher-secret", builtin("umif-assist"), resume, None), 0);
        assert_eq!(refusal(shell.last_to(2)), (refused, None), "{resume:?}");
        let r = shell.refusals.last().unwrap();
        assert_eq!((r.0, r.1, r.2.as_str(), r.3.as_str()), (2, "join", "watcher", refused), "for the log");
    }
    let a = p.auth_counters();
    assert_eq!((a.accepted, a.failed, a.forbidden), (3, 0, 2), "the proofs were good; the role forbade");
    assert_eq!((shell.admitted.len(), shell.rekeyed.len()), (1, 0), "no session, no resume");
    assert!(p.session(id).unwrap().orphaned && !shell.closed.contains(&2), "the connection stays open");
    send(&mut p, &mut shell, 2, &observe_as("watcher", b"watcher-secret", id, 9100), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Observing { .. }), "{:?}", shell.last_to(2));
    send(&mut p, &mut shell, 2, &ClientMsg::Task { action: TaskAction::Start }, 0);
    assert_eq!(refusal(shell.last_to(2)).0, "observers cannot start or stop the task");
}

/// An operator observes and reconfigures its own sessions only: another operator's session
/// is refused with the reason named, and alike a session that does not exist (an operator
/// learns nothing of the others' sessions); its own it may observe from a second connection
/// and reconfigure from there.
#[test]
fn an_operator_observes_and_reconfigures_only_its_own_sessions() {
    let (mut p, mut shell, mine) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("other", b"other-secret", builtin("umif-assist"), None, None), 0);
    let &ServerMsg::Joined { session: theirs, .. } = shell.last_to(2) else { panic!("{:?}", shell.sent) };
    p.open(3, LOOPBACK);
    let not_mine =
        ("credential \"demo\" (operator) may observe only its own sessions; it has none with this id", Some("session"));
    for session in [theirs, theirs ^ mine ^ 1] {
        send(&mut p, &mut shell, 3, &observe_as("demo", SECRET, session, 9100), 0);
        assert_eq!(refusal(shell.last_to(3)), not_mine, "{session:x}");
        assert_eq!(shell.refusals.last().unwrap().1, "observe");
    }
    assert!(shell.observers.is_empty() && !shell.closed.contains(&3));
    assert_eq!(p.auth_counters().forbidden, 2);
    // Its master's connection cannot name another's session either.
    send(&mut p, &mut shell, 1, &reconfigure(&["law.ks=3"], Some(theirs)), 0);
    let not_mine = (
        "credential \"demo\" (operator) may reconfigure only its own sessions; it has none with this id",
        Some("session"),
    );
    assert_eq!(refusal(shell.last_to(1)), not_mine);
    assert!(shell.servo.is_empty() && shell.events.iter().all(|e| e.2 != events::RECONFIGURED));
    // Its own: observed from connection 3, reconfigured from there and named from its master's.
    send(&mut p, &mut shell, 3, &observe_as("demo", SECRET, mine, 9100), 0);
    let &ServerMsg::Observing { session, .. } = shell.last_to(3) else { panic!("{:?}", shell.last_to(3)) };
    assert_eq!((session, shell.observers.len()), (mine, 1));
    shell.acks = vec![Ack::At(21), Ack::At(22)];
    send(&mut p, &mut shell, 3, &reconfigure(&["law.ks=7"], None), 0);
    assert_eq!(shell.last_to(3), &ServerMsg::Reconfigured { tick: 21 });
    send(&mut p, &mut shell, 1, &reconfigure(&["law.beta=4"], Some(mine)), 0);
    assert_eq!(shell.last_to(1), &ServerMsg::Reconfigured { tick: 22 });
    let slot = p.session(mine).unwrap().slot;
    let ServoCommand::Retune(LawConfig::Umif { ks, beta, .. }) = shell.servo[1].2 else { panic!() };
    assert_eq!((shell.servo[1].1, ks, beta), (slot, 7.0, 4.0));
    let details: Vec<&str> =
        shell.events.iter().filter(|e| e.2 == events::RECONFIGURED).map(|e| e.3.as_str()).collect();
    assert_eq!(details, ["law.ks=7", "law.beta=4"], "its own changes name nobody");
    assert_eq!(p.auth_counters().forbidden, 3);
}

/// A trainer observes another credential's session and reconfigures it — from its observer's
/// connection, or naming it from the connection of a session of its own — through the owner's
/// path: the same validation, the servo command for the session's slot, the `reconfigured`
/// event to the master and every observer (naming the trainer), the next change built on it.
#[test]
fn a_trainer_observes_and_reconfigures_another_credentials_session_through_the_owners_path() {
    let (mut p, mut shell, trainee) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &observe_as("coach", b"coach-secret", trainee, 9100), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Observing { .. }), "{:?}", shell.last_to(2));
    // The same validation as the master's.
    for (set, field) in [(&["run.rate_hz=2000"][..], "run.rate_hz"), (&["law.ks=-1"][..], "set"), (&[][..], "set")] {
        send(&mut p, &mut shell, 2, &reconfigure(set, None), 0);
        assert_eq!(refusal(shell.last_to(2)).1, Some(field), "{set:?}");
    }
    shell.acks = vec![Ack::At(130), Ack::At(140)];
    send(&mut p, &mut shell, 2, &reconfigure(&["law.assist=false", "law.k_t=[12,12,12,12]"], None), 0);
    assert_eq!(shell.last_to(2), &ServerMsg::Reconfigured { tick: 130 });
    let slot = p.session(trainee).unwrap().slot;
    let [(_, at_slot, ServoCommand::Retune(LawConfig::Umif { assist: false, .. }))] = shell.servo[..] else {
        panic!("{:?}", shell.servo)
    };
    assert_eq!(at_slot, slot, "the trainee's session's slot");
    let ev = shell.events.last().unwrap();
    assert_eq!(
        (ev.0, ev.1, ev.2, ev.3.as_str(), ev.4.clone()),
        (
            trainee,
            At::Tick(130),
            events::RECONFIGURED,
            "law.assist=false law.k_t=[12,12,12,12] (by trainer coach)",
            vec![1, 2]
        ),
        "told to the master and the observers, and recorded"
    );
    // From the connection of its own session, naming the trainee's; the master's next change
    // starts from the trainer's.
    p.open(3, LOOPBACK);
    send(&mut p, &mut shell, 3, &join_msg("coach", b"coach-secret", builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(3), ServerMsg::Joined { .. }));
    send(&mut p, &mut shell, 3, &reconfigure(&["law.ks=25"], Some(trainee)), 0);
    assert_eq!(shell.last_to(3), &ServerMsg::Reconfigured { tick: 140 });
    send(&mut p, &mut shell, 1, &reconfigure(&["law.beta=9"], None), 0);
    let ServoCommand::Retune(LawConfig::Umif { assist, ks, beta, k_t, .. }) = shell.servo[2].2 else { panic!() };
    assert_eq!((assist, ks, beta, k_t[0]), (false, 25.0, 9.0, 12.0), "one scenario, whoever changed it");
    assert!(shell.servo.iter().all(|s| s.1 == slot), "the trainer's own session was not touched");
    // A session that does not exist is named so; a trainer ends nothing but its own.
    send(&mut p, &mut shell, 2, &reconfigure(&["law.ks=3"], Some(trainee ^ 1)), 0);
    assert_eq!(refusal(shell.last_to(2)), ("no such session", Some("session")));
    send(&mut p, &mut shell, 2, &ClientMsg::Leave {}, 0);
    assert!(shell.ended.is_empty() && p.session(trainee).unwrap().observers == 0, "only its subscription ended");
    assert_eq!(p.auth_counters().forbidden, 0);
}

/// The server's own sessions (`serve --local`) are no credential's, not even one named
/// "local": an operator may not observe or reconfigure them; a trainer and an observer may
/// observe them.
#[test]
fn the_servers_own_sessions_belong_to_no_credential() {
    let offers = Offers { local_path: true, ..Offers::default() };
    let mut cfg = ControlConfig { offers, ..config() };
    cfg.credentials.push(stored("local", b"local-secret", 6, credential::Role::Operator));
    let mut p = ControlPlane::new(cfg, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let mut own = catalog::load_teleop("umif-assist", &[], &|_| Err(std::io::ErrorKind::NotFound.into())).unwrap();
    own.master.device = Some("d0".into());
    let id = p.start_local(own).unwrap();
    shell.run(&mut p);
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &observe_as("local", b"local-secret", id, 9100), 0);
    assert!(refusal(shell.last_to(1)).0.contains("(operator) may observe only its own sessions"));
    let others: [(ConnId, &'static str, &'static [u8]); 2] =
        [(2, "coach", b"coach-secret"), (3, "watcher", b"watcher-secret")];
    for (c, who, secret) in others {
        p.open(c, LOOPBACK);
        send(&mut p, &mut shell, c, &observe_as(who, secret, id, 9100 + c as u16), 0);
        assert!(matches!(shell.last_to(c), ServerMsg::Observing { .. }), "{who}: {:?}", shell.last_to(c));
    }
    assert_eq!(p.session(id).unwrap().observers, 2);
}

/// The sessions a `list` names, and whether the server signed it (a list that answered a proof).
fn listed(m: &ServerMsg) -> (Vec<SessionId>, bool) {
    let ServerMsg::Sessions { sessions, signature } = m else { panic!("not a list: {m:?}") };
    (sessions.iter().map(|s| s.session).collect(), signature.is_some())
}

/// `list` names the sessions a credential may observe — an operator's own, every one for an
/// observer or a trainer — with what each is; answering a challenge it is signed by the
/// server as a join is, and the connection may then say hello again; on a joined connection
/// it needs no proof; without one elsewhere it is refused, and a wrong secret closes the
/// connection as a failed join does.
#[test]
fn a_list_names_the_sessions_the_credential_may_observe() {
    let (mut p, mut shell, mine) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("other", b"other-secret", builtin("mif-assist"), None, None), 0);
    let &ServerMsg::Joined { session: theirs, .. } = shell.last_to(2) else { panic!("{:?}", shell.sent) };
    let both = {
        let mut b = vec![mine, theirs];
        b.sort();
        b
    };
    p.open(3, LOOPBACK);
    send(&mut p, &mut shell, 3, &Req::List { credential: "demo", secret: SECRET }, 0);
    assert_eq!(listed(shell.last_to(3)), (vec![mine], true), "an operator sees its own only");
    let ServerMsg::Sessions { sessions, signature: Some(sig) } = shell.last_to(3).clone() else { unreachable!() };
    let info = &sessions[0];
    assert_eq!(
        (info.credential_id.as_str(), info.scenario.as_str(), info.law.as_str(), info.state.as_str(), info.observers),
        ("demo", "umif-assist", "umif", "running", 0)
    );
    assert!(shell.clients[&3].0.server_proved(&parse_hex32(&sig).unwrap()), "the server's signature");
    assert!(!shell.closed.contains(&3));
    // The connection may prove itself again, and then list as a trainer.
    send(&mut p, &mut shell, 3, &Req::List { credential: "trainer", secret: b"trainer-secret" }, 0);
    assert_eq!(listed(shell.last_to(3)), (both.clone(), true), "a trainer sees every session");
    p.open(4, LOOPBACK);
    send(&mut p, &mut shell, 4, &Req::List { credential: "watcher", secret: b"watcher-secret" }, 0);
    assert_eq!(listed(shell.last_to(4)), (both, true), "an observer sees every session");
    // On a joined connection: no proof, the same rule, no signature.
    send(&mut p, &mut shell, 2, &ClientMsg::List { proof: None }, 0);
    assert_eq!(listed(shell.last_to(2)), (vec![theirs], false));
    // No proof and no credential proven: refused, the connection stays for a hello.
    p.open(5, LOOPBACK);
    send(&mut p, &mut shell, 5, &ClientMsg::List { proof: None }, 0);
    assert_eq!(refusal(shell.last_to(5)).1, Some("proof"));
    assert!(!shell.closed.contains(&5));
    // A wrong secret: the same refusal as a join's, and the connection is closed.
    send(&mut p, &mut shell, 5, &Req::List { credential: "demo", secret: b"not-the-secret" }, 0);
    assert_eq!(refusal(shell.last_to(5)), (NOT_VALID, Some("proof")));
    assert!(shell.closed.contains(&5));
}
