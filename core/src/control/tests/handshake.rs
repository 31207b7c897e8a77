//! The credential handshake: proofs, refusals alike for unknown ids and wrong secrets,
//! replays, and the lock-out of failed proofs.

use super::*;

#[test]
fn a_join_with_a_good_proof_is_admitted_under_the_key_the_client_derives() {
    let (p, shell, id) = joined("umif-assist");
    let [a] = &shell.admitted[..] else { panic!("one admission") };
    let ServerMsg::Joined { session, signature, udp_port, rate_hz, dim, .. } = shell.last_to(1) else { unreachable!() };
    assert_eq!((*session, *udp_port, *rate_hz, *dim), (a.session, 7701, 1000.0, 2));
    assert_eq!(a.key, shell.client_key(1, id), "the client's key");
    assert!(shell.clients[&1].0.server_proved(&parse_hex(signature).unwrap()), "the server proved itself");
    assert_eq!(p.auth_counters(), AuthCounters { challenged: 1, accepted: 1, ..Default::default() });
    assert!(matches!(*a.hosted, Hosted::Teleop(_)) && a.conn == Some(1) && a.peer.is_none());
    assert_eq!(a.credential_id, "demo");
    assert_eq!(p.sessions().len(), 1);
}

#[test]
fn bad_hellos_and_proofs_are_refused_alike_for_unknown_ids_and_wrong_secrets_and_close_the_connection() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    let mut conn = 0;
    let mut next = |p: &mut ControlPlane| {
        conn += 1;
        p.open(conn, LOOPBACK);
        conn
    };
    // Hellos the server cannot take: the field named, the connection closed.
    let bad_hellos = [
        (ClientMsg::Hello { version: 3, credential_id: "demo".into(), nonce: control::hex(&nonce(1)) }, "version"),
        (
            ClientMsg::Hello {
                version: teleop_protocol::PROTOCOL_VERSION,
                credential_id: "demo".into(),
                nonce: "zz".into(),
            },
            "nonce",
        ),
        (
            ClientMsg::Hello {
                version: teleop_protocol::PROTOCOL_VERSION,
                credential_id: "x".repeat(65),
                nonce: control::hex(&nonce(1)),
            },
            "credential_id",
        ),
    ];
    for (msg, field) in bad_hellos {
        let c = next(&mut p);
        send(&mut p, &mut shell, c, &msg, 0);
        assert_eq!(refusal(shell.last_to(c)).1, Some(field));
        assert!(shell.closed.contains(&c), "{field}: the connection is closed");
    }
    // An unknown id gets a challenge like a known one's: the same salt every time (as a
    // stored one), the default cost; a proof for it is refused as a wrong secret is.
    let challenge = |p: &mut ControlPlane, shell: &mut Shell, c, id: &str| {
        send(p, shell, c, &hello(id, 7), 0);
        match shell.last_to(c).clone() {
            ServerMsg::Challenge { salt, kdf, .. } => (salt, kdf),
            other => panic!("no challenge: {other:?}"),
        }
    };
    let (c1, c2) = (next(&mut p), next(&mut p));
    let (salt1, kdf1) = challenge(&mut p, &mut shell, c1, "mallory");
    let (salt2, _) = challenge(&mut p, &mut shell, c2, "mallory");
    assert_eq!((salt1.len(), &salt1, kdf1), (32, &salt2, Kdf::DEFAULT));
    let guess = ClientMsg::Join {
        client: "x".into(),
        proof: "00".repeat(32),
        scenario: builtin("umif-assist"),
        resume: None,
        watch_port: None,
    };
    send(&mut p, &mut shell, c1, &guess, 0);
    let unknown = refusal(shell.last_to(c1)).clone_owned();
    let c3 = next(&mut p);
    send(&mut p, &mut shell, c3, &join_msg("demo", b"wrong-secret", builtin("umif-assist"), None, None), 0);
    let wrong = refusal(shell.last_to(c3)).clone_owned();
    assert_eq!(unknown, wrong, "one refusal for an unknown id and a wrong secret");
    assert_eq!(wrong, (NOT_VALID.to_string(), Some("proof".to_string())));
    assert!(shell.closed.contains(&c1) && shell.closed.contains(&c3));
    // Each refusal is reported for the log with the id it named, never the proof.
    let r = shell.refusals.iter().find(|r| r.0 == c3).unwrap();
    assert_eq!((r.1, r.2.as_str()), ("join", "demo"));
    assert!(!r.3.contains(&"00".repeat(8)));
    assert!(shell.admitted.is_empty() && p.sessions().is_empty());
    assert_eq!(p.auth_counters(), AuthCounters { challenged: 3, failed: 2, ..Default::default() });
    // A closed connection reads nothing more; a fresh one with the right secret joins.
    let told = shell.to(c3).len();
    send(&mut p, &mut shell, c3, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert_eq!(shell.to(c3).len(), told, "nothing after the refusal");
    let c4 = next(&mut p);
    send(&mut p, &mut shell, c4, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(c4), ServerMsg::Joined { .. }));
}

trait Owned {
    fn clone_owned(&self) -> (String, Option<String>);
}

impl Owned for (&str, Option<&str>) {
    fn clone_owned(&self) -> (String, Option<String>) {
        (self.0.to_string(), self.1.map(str::to_string))
    }
}

/// An eavesdropper on the plaintext control channel captures every line of a master's and an
/// observer's connection, and replays them on connections of its own: none of it gains a
/// session, an observer, a resume, a reconfiguration or a task action.
#[test]
fn replaying_captured_control_lines_gains_nothing() {
    let (mut p, mut shell, id) = joined("umif-assist");
    let (join_line, hello_line) = {
        let captured = |c: ConnId, shell: &Shell| -> ClientMsg {
            let (proof, cn, _) = &shell.clients[&c];
            let _ = cn;
            ClientMsg::Join {
                client: "test".into(),
                proof: control::hex(&proof.proof),
                scenario: builtin("umif-assist"),
                resume: None,
                watch_port: Some(9000),
            }
        };
        (captured(1, &shell), hello("demo", 7))
    };
    p.open(2, LOOPBACK);
    let observe = handshake(&mut p, &mut shell, 2, &observe_msg(id, 9100), 0).unwrap();
    send(&mut p, &mut shell, 2, &observe, 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Observing { .. }));
    let before = (shell.admitted.len(), shell.observers.len(), shell.rekeyed.len(), shell.servo.len());
    let resume = match &join_line {
        ClientMsg::Join { client, proof, scenario, .. } => ClientMsg::Join {
            client: client.clone(),
            proof: proof.clone(),
            scenario: scenario.clone(),
            resume: Some(id),
            watch_port: None,
        },
        _ => unreachable!(),
    };
    p.closed(1, SECOND); // the master's connection is lost: its session could be resumed
    shell.run(&mut p);
    let replays: Vec<(&str, Vec<ClientMsg>)> = vec![
        ("join, as captured", vec![join_line.clone()]),
        ("hello and join, as captured", vec![hello_line.clone(), join_line.clone()]),
        ("hello and observe, as captured", vec![hello("trainer", 9), observe.clone()]),
        ("hello and a resume made of the captured proof", vec![hello_line.clone(), resume]),
        ("reconfigure", vec![ClientMsg::Reconfigure { set: vec!["law.ks=1".into()], session: None }]),
        ("task", vec![ClientMsg::Task { action: TaskAction::Start }]),
    ];
    for (i, (what, lines)) in replays.into_iter().enumerate() {
        let c = 10 + i as ConnId;
        p.open(c, LOOPBACK);
        for l in &lines {
            send(&mut p, &mut shell, c, l, 2 * SECOND);
        }
        let last = shell.last_to(c).clone();
        assert!(matches!(last, ServerMsg::Refused { .. }), "{what}: {last:?}");
        println!("{what}: {}", refusal(&last).0);
    }
    assert_eq!(
        (shell.admitted.len(), shell.observers.len(), shell.rekeyed.len(), shell.servo.len()),
        before,
        "no session, observer, key or servo command came of a replay"
    );
    // A captured leave on a connection of its own closes that connection, nothing else.
    p.open(20, LOOPBACK);
    send(&mut p, &mut shell, 20, &ClientMsg::Leave {}, 2 * SECOND);
    assert!(shell.to(20).is_empty() && shell.closed.contains(&20) && shell.ended.is_empty());
    assert!(p.session(id).unwrap().orphaned, "the session still waits for its owner");
    // The owner resumes it.
    p.open(30, LOOPBACK);
    send(&mut p, &mut shell, 30, &join_msg("demo", SECRET, builtin("umif-assist"), Some(id), None), 3 * SECOND);
    assert!(matches!(shell.last_to(30), ServerMsg::Joined { .. }), "{:?}", shell.last_to(30));
}

/// Failed proofs are throttled per address (5 free, then 1 s, 2 s, …) and per id (20 free):
/// a locked-out address is refused before any challenge, others are not affected, and the
/// lock-out passes.
#[test]
fn failed_proofs_lock_out_their_address_and_then_their_id_for_growing_times() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let mut shell = Shell::default();
    let attacker = IpAddr::V4(Ipv4Addr::new(127, 0, 0, 2));
    let wrong = join_msg("demo", b"wrong-secret", builtin("umif-assist"), None, None);
    for c in 1..=6 {
        p.open(c, attacker);
        send(&mut p, &mut shell, c, &wrong, 0);
        assert_eq!(refusal(shell.last_to(c)).0, NOT_VALID, "attempt {c}");
    }
    p.open(7, attacker);
    send(&mut p, &mut shell, 7, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    let (why, _) = refusal(shell.last_to(7));
    assert!(why.starts_with("too many failed proofs") && why.ends_with("1 s"), "{why}");
    assert!(shell.closed.contains(&7));
    // Another address is not affected; after the lock-out the right secret goes through.
    p.open(8, LOOPBACK);
    send(&mut p, &mut shell, 8, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(8), ServerMsg::Joined { .. }));
    p.open(9, attacker);
    send(&mut p, &mut shell, 9, &join_msg("demo", SECRET, builtin("mif-assist"), None, None), SECOND);
    assert!(matches!(shell.last_to(9), ServerMsg::Joined { .. }), "{:?}", shell.last_to(9));
    // A guesser spread over addresses locks the id it guesses at out (from the 21st failure).
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    for c in 1..=21u8 {
        p.open(100 + c as u64, IpAddr::V4(Ipv4Addr::new(10, 0, 0, c)));
        send(&mut p, &mut shell, 100 + c as u64, &wrong, 0);
    }
    p.open(200, LOOPBACK);
    send(&mut p, &mut shell, 200, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 0);
    assert!(refusal(shell.last_to(200)).0.starts_with("too many failed proofs"));
    p.open(201, LOOPBACK);
    send(&mut p, &mut shell, 201, &observe_msg(1, 9000), 0);
    assert_eq!(refusal(shell.last_to(201)).0, "no such session", "another id is not locked out");
    let a = p.auth_counters();
    assert_eq!((a.failed, a.throttled, a.challenged), (21, 1, 22));
}
