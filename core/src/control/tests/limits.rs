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
    let model =
        CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns: [20_000.0; crate::task::TASK_KIND_COUNT] };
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
    // A task's estimate is its kind's (one built-in measured), not its own scenario's: it gets none.
    p.open(5, LOOPBACK);
    send(&mut p, &mut shell, 5, &join_msg("other", b"other-secret", builtin("grasp"), None, Some(9200)), 0);
    assert!(matches!(shell.last_to(5), ServerMsg::Joined { .. }), "{:?}", shell.last_to(5));
    assert_eq!(shell.admitted.last().unwrap().tick_limit_ns, 0);
}

/// A task is charged its own kind's cost: with the 3-D session's tick measured at 400 µs and
/// the grasp's at 20 µs, the 3-D task is refused as more than one credential's 300 µs share
/// while the grasp is admitted.
#[test]
fn each_task_kind_is_charged_its_own_cost() {
    use super::budget::{Budget, CostModel};
    use crate::task::TASK_KINDS;
    let mut task_ns = [20_000.0; crate::task::TASK_KIND_COUNT];
    task_ns[TASK_KINDS.iter().position(|(t, ..)| *t == "teleop-3d").unwrap()] = 400_000.0;
    let model = CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns };
    let budget = Some(Budget::for_period(1e6, model));
    let mut p = ControlPlane::new(ControlConfig { budget, slots: 16, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    p.open(1, LOOPBACK);
    send(&mut p, &mut shell, 1, &join_msg("demo", SECRET, builtin("umif-3d-circle"), None, Some(9200)), 0);
    let (why, _) = refusal(shell.last_to(1));
    assert!(why.contains("more than one credential's share"), "{why}");
    p.open(2, LOOPBACK);
    send(&mut p, &mut shell, 2, &join_msg("demo", SECRET, builtin("grasp"), None, Some(9200)), 0);
    assert!(matches!(shell.last_to(2), ServerMsg::Joined { .. }), "{:?}", shell.last_to(2));
}

/// With two servo threads, each session goes to the thread with the least estimated work (by
/// its scenario's cost), a session ended frees its thread's share, and a credential's share
/// spans both threads; without a budget, sessions alternate by count.
#[test]
fn sessions_are_placed_on_the_least_loaded_servo_thread() {
    use super::budget::{Budget, CostModel};
    let model =
        CostModel { base_ns: 5_000.0, per_substep_ns: 500.0, task_ns: [20_000.0; crate::task::TASK_KIND_COUNT] };
    let budget = Some(Budget::for_threads(1e6, 2, model));
    let mut p =
        ControlPlane::new(ControlConfig { budget, servo_threads: 2, slots: 16, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    let substeps = |n: u32| ScenarioRequest::Toml {
        text: catalog::builtin("umif-assist").unwrap().text.replacen(
            "[run]",
            &format!("[run]\nplant_substeps = {n}"),
            1,
        ),
    };
    let join = |p: &mut ControlPlane, shell: &mut Shell, c: ConnId, who: (&'static str, &'static [u8]), n: u32| {
        p.open(c, LOOPBACK);
        send(p, shell, c, &join_msg(who.0, who.1, substeps(n), None, None), 0);
        shell.last_to(c).clone()
    };
    let demo = ("demo", SECRET);
    let other = ("other", &b"other-secret"[..]);
    // 400 substeps (205 µs) on thread 0, then 10 (10 µs) on the idle thread 1, then another
    // 10 on thread 1 (10 µs < 205 µs), then 400 on thread 1 (20 µs < 205 µs).
    for (c, who, n, thread) in [(1, demo, 400, 0), (2, other, 10, 1), (3, other, 10, 1), (4, demo, 400, 1)] {
        assert!(matches!(join(&mut p, &mut shell, c, who, n), ServerMsg::Joined { .. }), "{:?}", shell.last_to(c));
        assert_eq!(shell.admitted.last().unwrap().thread, thread, "connection {c}");
    }
    // Thread 0: 205 µs, thread 1: 225 µs. Demo has 410 µs of its 600 µs share: 400 more
    // substeps (205 µs) would pass it, though thread 0 has room.
    assert!(refusal(&join(&mut p, &mut shell, 5, demo, 400)).0.contains("end one first"));
    // The other credential's 700 substeps (355 µs) goes to thread 0, the least loaded.
    assert!(matches!(join(&mut p, &mut shell, 6, other, 700), ServerMsg::Joined { .. }));
    assert_eq!(shell.admitted.last().unwrap().thread, 0);
    // Now thread 0 takes 560 µs, thread 1 225 µs: 300 substeps (155 µs) go to thread 1, and
    // then 500 (255 µs) fit on neither (560 and 380 µs taken of 600), though 260 µs are free
    // in all.
    assert!(matches!(join(&mut p, &mut shell, 7, other, 300), ServerMsg::Joined { .. }));
    assert_eq!(shell.admitted.last().unwrap().thread, 1);
    assert!(refusal(&join(&mut p, &mut shell, 8, ("trainer", b"trainer-secret"), 500))
        .0
        .contains("servo threads are busy"));
    // Connection 6's session (thread 0) leaves: thread 0 is the least loaded again.
    send(&mut p, &mut shell, 6, &ClientMsg::Leave {}, 0);
    assert!(matches!(join(&mut p, &mut shell, 9, ("trainer", b"trainer-secret"), 500), ServerMsg::Joined { .. }));
    assert_eq!(shell.admitted.last().unwrap().thread, 0);
    let threads: Vec<usize> = p.sessions().iter().map(|s| s.thread).collect();
    assert_eq!(threads.iter().filter(|&&t| t == 0).count(), 2, "{threads:?}");

    // No budget: by how many sessions each thread runs.
    let mut p = ControlPlane::new(ControlConfig { servo_threads: 3, slots: 16, ..config() }, Box::new(Counter(0)));
    let mut shell = Shell::default();
    for c in 1..=7 {
        assert!(matches!(join(&mut p, &mut shell, c, demo, 1), ServerMsg::Joined { .. }));
    }
    let placed: Vec<usize> = shell.admitted.iter().map(|a| a.thread).collect();
    assert_eq!(placed, vec![0, 1, 2, 0, 1, 2, 0]);
}
