//! The web page's path into the control plane: logins with a typed secret under the control
//! channel's back-off, the list and the reconfiguration under its roles.

use super::*;

/// Logs `id` in with `secret` as the server's page does: the verifier, the Argon2id, the
/// outcome.
fn login(p: &mut ControlPlane, ip: IpAddr, id: &str, secret: &[u8], now: u64) -> Result<credential::Role, String> {
    let v = p.login_verifier(ip, id, now)?;
    let ok = v.accepts_secret(secret);
    p.login_checked(ip, id, ok, now)
}

/// The right secret logs in with its role; a wrong one and an unknown id are refused alike,
/// and six failures from one address lock it out (five are free) (another address is not), as failed proofs
/// on the control channel do — the two share their back-off.
#[test]
fn a_page_login_takes_the_secret_and_shares_the_control_channels_back_off() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    assert_eq!(login(&mut p, LOOPBACK, "trainer", b"trainer-secret", 0), Ok(credential::Role::Trainer));
    assert_eq!(login(&mut p, LOOPBACK, "watcher", b"watcher-secret", 0), Ok(credential::Role::Observer));
    let wrong = login(&mut p, LOOPBACK, "trainer", b"trainer-secreT", 0);
    let unknown = login(&mut p, LOOPBACK, "nobody", b"trainer-secret", 0);
    assert_eq!((wrong.clone(), unknown), (Err(NOT_VALID.into()), Err(NOT_VALID.into())), "told alike");
    for _ in 0..4 {
        assert_eq!(login(&mut p, LOOPBACK, "demo", b"nope", 0), Err(NOT_VALID.into()));
    }
    let locked = login(&mut p, LOOPBACK, "demo", SECRET, 0).unwrap_err();
    assert!(locked.starts_with("too many failed logins") && locked.ends_with("try again in 1 s"), "{locked}");
    let elsewhere = IpAddr::V4(Ipv4Addr::new(10, 0, 0, 7));
    assert_eq!(login(&mut p, elsewhere, "demo", SECRET, 0), Ok(credential::Role::Operator));
    assert_eq!(login(&mut p, LOOPBACK, "demo", SECRET, 2 * SECOND), Ok(credential::Role::Operator), "after the wait");
    // The control channel's hello from the locked address is refused too.
    for _ in 0..6 {
        let _ = login(&mut p, LOOPBACK, "demo", b"nope", 3 * SECOND);
    }
    p.open(9, LOOPBACK);
    let mut shell = Shell::default();
    send(&mut p, &mut shell, 9, &join_msg("demo", SECRET, builtin("umif-assist"), None, None), 3 * SECOND);
    assert!(refusal(shell.last_to(9)).0.starts_with("too many failed proofs"), "{:?}", shell.last_to(9));
    let a = p.auth_counters();
    assert_eq!((a.accepted, a.failed), (4, 12));
    assert!(login(&mut p, LOOPBACK, "", b"x", 0).unwrap_err().contains("1 to"));
}

/// Logins racing from one address (each past the check before any outcome is known) meet the
/// back-off as sequential ones would: five are free, the sixth locks, the seventh is refused.
#[test]
fn racing_logins_from_one_address_meet_the_back_off() {
    let mut p = ControlPlane::new(config(), Box::new(Counter(0)));
    let started: Vec<_> = (0..6).map(|_| p.login_verifier(LOOPBACK, "demo", 0)).collect();
    assert!(started.iter().all(Result::is_ok), "six under way");
    assert!(p.login_verifier(LOOPBACK, "demo", 0).unwrap_err().starts_with("too many failed logins"));
    for _ in 0..6 {
        assert!(p.login_checked(LOOPBACK, "demo", false, 0).is_err());
    }
    assert_eq!(p.auth_counters().failed, 6);
}

/// A page sees the sessions its credential may observe, and reconfigures as the control
/// channel allows: a trainer anyone's (named in the event), an operator its own only, an
/// observer none (each refusal counted as forbidden, nothing reaching the servo thread).
#[test]
fn a_page_lists_and_reconfigures_under_the_credentials_role() {
    let (mut p, mut shell, demo_s) = joined("umif-assist");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("other", b"other-secret", builtin("mif-assist"), None, None), 0);
    let &ServerMsg::Joined { session: other_s, .. } = shell.last_to(2) else { panic!("{:?}", shell.sent) };
    let listed = |p: &ControlPlane, id, role| p.list_for(id, role).iter().map(|s| s.session).collect::<Vec<_>>();
    let mut both = vec![demo_s, other_s];
    both.sort();
    assert_eq!(listed(&p, "trainer", credential::Role::Trainer), both);
    assert_eq!(listed(&p, "watcher", credential::Role::Observer), both);
    assert_eq!(listed(&p, "demo", credential::Role::Operator), vec![demo_s]);
    assert!(p.may_reconfigure_as("trainer", credential::Role::Trainer, other_s));
    assert!(p.may_reconfigure_as("demo", credential::Role::Operator, demo_s));
    assert!(!p.may_reconfigure_as("demo", credential::Role::Operator, other_s));
    assert!(!p.may_reconfigure_as("watcher", credential::Role::Observer, demo_s));

    shell.acks = vec![Ack::At(64)];
    p.reconfigure_as(1, demo_s, &["law.assist=false".into()], "trainer", credential::Role::Trainer);
    p.reconfigure_as(2, demo_s, &["law.assist=true".into()], "watcher", credential::Role::Observer);
    p.reconfigure_as(3, demo_s, &["law.assist=true".into()], "other", credential::Role::Operator);
    p.reconfigure_as(4, demo_s, &["master.p=[1,1,1]".into()], "trainer", credential::Role::Trainer);
    shell.run(&mut p);
    let answer = |r: u64| shell.answers.iter().find(|(q, _)| *q == r).map(|(_, a)| a.clone()).unwrap();
    assert_eq!(answer(1), Ok(64));
    assert_eq!(answer(2), Err("credential \"watcher\" (observer) may not reconfigure a session".into()));
    assert_eq!(answer(3), Err("credential \"other\" (operator) may reconfigure only its own sessions".into()));
    assert!(answer(4).unwrap_err().starts_with("master.p: only law settings"));
    assert_eq!(shell.servo.len(), 1, "only the trainer's change reached the servo thread");
    let event = shell.events.iter().find(|e| e.2 == events::RECONFIGURED).unwrap();
    assert_eq!(event.3, "law.assist=false (by trainer trainer)");
    assert_eq!(p.auth_counters().forbidden, 2);
}
