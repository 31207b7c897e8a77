//! Connection caps and the handshake timeout; the servo thread's compute budget.

use super::*;

/// Connections beyond the caps are told so and closed at once, the others unaffected; a
/// connection that has not joined within the handshake timeout is closed, a joined one stays.
#[test]
fn connections_are_capped_per_address_and_in_all_and_must_join_in_time() {
    let limits = ConnLimits { total: 8, per_address: 4, handshake_ns: 10 * SECOND };
    let mut p = ControlPlane::new(ControlConfig { limits, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-assist"), None, Some(9000)), 0);
    let &ServerMsg::Joined { session: id, .. } = shell.last_to(1) else { panic!("not joined: {:?}", shell.sent) };
    let other = |n: u8| IpAddr::V4(Ipv4Addr::new(10, 0, 0, n));
    // Connection 1 (joined) and three more from loopback: the fifth from loopback is one too many.
    for c in 2..=5 {
        p.open(c, LOOPBACK);
    }
    shell.run(&mut p);
    assert!(refusal(shell.last_to(5)).0.contains("from this address already"));
    assert_eq!(shell.closed, vec![5]);
    // Other addresses, up to 8 in all.
    for c in 6..=10 {
        p.open(c, other(c as u8));
    }
    shell.run(&mut p);
    assert!(refusal(shell.last_to(10)).0.contains("its most"), "{:?}", shell.to(10));
    assert_eq!(shell.closed, vec![5, 10]);
    assert!(shell.to(9).is_empty(), "the eighth connection is served");
    // The idle ones are closed after 10 s; the master's connection and its session stay.
    p.poll(9 * SECOND);
    shell.run(&mut p);
    assert_eq!(shell.closed.len(), 2, "not yet");
    p.poll(11 * SECOND);
    shell.run(&mut p);
    let mut closed = shell.closed.clone();
    closed.sort();
    assert_eq!(closed, vec![2, 3, 4, 5, 6, 7, 8, 9, 10]);
    assert!(refusal(shell.last_to(2)).0.starts_with("no join or observe within 10 s"));
    assert!(p.session(id).is_some_and(|s| !s.orphaned));
    let a = p.auth_counters();
    assert_eq!((a.over_cap, a.timed_out), (2, 7));
    // Closed, they free their places.
    for c in 2..=9 {
        p.closed(c, 11 * SECOND);
    }
    p.open(11, LOOPBACK);
    send(&mut p, &mut shell, 11, &observe_msg(id, 9100), 11 * SECOND);
    assert!(matches!(shell.last_to(11), ServerMsg::Observing { .. }));
}

/// Sessions are admitted while their estimated work fits the servo thread's budget: one
/// credential's heavy sessions take at most its share, and the others' sessions still fit.
#[test]
fn admission_keeps_the_servo_threads_budget_and_each_credentials_share() {
    use super::budget::{Budget, CostModel};
    let model = CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns: 20_000.0 };
    let budget = Some(Budget::for_period(1e6, model));
    let mut p = ControlPlane::new(ControlConfig { budget, slots: 16, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let heavy = |substeps: u32| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen(
            "[run]",
            &format!("[run]\nplant_substeps = {substeps}"),
            1,
        ),
    };
    // 1000 substeps: 505 µs a tick, more than one credential's 300 µs share.
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, heavy(1000), None, None), 0);
    let (why, field) = refusal(shell.last_to(1));
    assert!(why.contains("more than one credential's share") && field == Some("run.plant_substeps"), "{why}");
    // 500 substeps (255 µs) fits once; a second is past the share.
    for c in 2..=3 {
        p.open(c, LOOPBACK);
        send(&mut p, &mut shell, c, &join_msg("demo", SECRET, heavy(500), None, None), 0);
    }
    assert!(matches!(shell.last_to(2), ServerMsg::Joined { .. }));
    assert!(refusal(shell.last_to(3)).0.contains("end one first"));
    // Another credential still has its share: its light session is admitted.
    p.open(4, LOOPBACK);
    send(&mut p, &mut shell, 4, &join_msg("trainer", b"trainer-secret", builtin("umif-assist"), None, None), 0);
    assert!(matches!(shell.last_to(4), ServerMsg::Joined { .. }), "{:?}", shell.last_to(4));
    assert_eq!(shell.admitted.len(), 2);
    // A refused join leaves the connection open for another try with fewer substeps.
    send(&mut p, &mut shell, 3, &join_msg("demo", SECRET, heavy(50), None, None), 0);
    assert!(matches!(shell.last_to(3), ServerMsg::Joined { .. }), "{:?}", shell.last_to(3));
    // Each teleoperation session carries its running limit: four times its estimate (255 µs
    // would be 1020 µs), at most one credential's 300 µs share.
    assert_eq!(shell.admitted[0].tick_limit_ns, 300_000);
    // A task's estimate is not its own (one figure for every task): it gets none.
    p.open(5, LOOPBACK);
    send(&mut p, &mut shell, 5, &join_msg("other", b"other-secret", builtin("grasp"), None, Some(9200)), 0);
    assert!(matches!(shell.last_to(5), ServerMsg::Joined { .. }), "{:?}", shell.last_to(5));
    assert_eq!(shell.admitted.last().unwrap().tick_limit_ns, 0);
}
