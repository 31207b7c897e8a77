use super::*;
use crate::sim::{self, scenario, Tick};

fn builtin(name: &str) -> Scenario {
    Scenario::from_toml(scenario::builtin(name).unwrap()).unwrap()
}

fn headless(sc: &Scenario) -> Vec<Tick> {
    let mut ticks = Vec::new();
    let s = sim::run(sc, |t| ticks.push(*t), |_| {});
    assert!(s.completed());
    ticks
}

fn input(t: &Tick) -> MasterInput {
    MasterInput {
        seq: t.k,
        x: t.x_m.into(),
        xd: t.xd_m.into(),
        f_h: t.f_h.into(),
        report: Default::default(),
        buttons: Default::default(),
        renders_force: true,
    }
}

/// Fed the master samples of a headless run, tick for tick, the remote session computes the
/// same law: the same force for the master (to 1e-9 N — the inverse kinematics round-trip is
/// the only difference) and the same slave motion.
#[test]
fn remote_core_reproduces_the_headless_session() {
    for name in ["umif-assist", "mif-assist"] {
        let mut sc = builtin(name);
        sc.run.duration = 5.0;
        let ticks = headless(&sc);
        let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
        let (mut df, mut dx) = (0.0f64, 0.0f64);
        for t in &ticks {
            let r = remote.tick(Some(input(t))).unwrap();
            df = df.max((Vector2::from(r.force) - Vector2::from(t.t1)).norm());
            dx = dx.max((Vector2::from(r.x_s) - Vector2::from(t.x_s)).norm());
            // What the recorder gets from a served session matches the headless tick.
            let rt = r.to_tick();
            dx = dx.max((Vector2::from(rt.xi) - Vector2::from(t.xi)).norm());
            dx = dx.max((Vector2::from(rt.q_m) - Vector2::from(t.q_m)).norm());
            dx = dx.max((Vector2::from(rt.q_s) - Vector2::from(t.q_s)).norm());
            df = df.max((Vector2::from(rt.tau_s) - Vector2::from(t.tau_s)).norm());
            assert!(!r.held && !r.safe_state);
        }
        assert!(df < 1e-9, "{name}: force differs by {df:e} N");
        assert!(dx < 1e-9, "{name}: slave differs by {dx:e} m");
    }
}

/// τ_m, the joint torque a master arm needs to render the force (the recording's `tau_m`),
/// is Jᵀ(q_m) F to the bit in every mode: from the law's own task model while it runs (one
/// Jacobian less a tick), from J afresh in the safe state, on a held sample and before the
/// law resumes.
#[test]
fn the_masters_joint_torque_is_its_jacobians_transpose_times_the_force_to_the_bit() {
    for name in ["umif-assist", "mif-assist"] {
        let mut sc = builtin(name);
        sc.run.duration = 2.0;
        let ticks = headless(&sc);
        let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
        let arm = sc.master.arm();
        let (mut safe, mut running) = (0, 0);
        for (i, t) in ticks.iter().enumerate() {
            // Silent from 0.5 s to 0.6 s: the watchdog trips, the force ramps down, the law
            // resumes after.
            let silent = (500..600).contains(&i);
            let r = remote.tick((!silent).then(|| input(t))).unwrap();
            let want =
                teleop_plants::Arm::chain(&arm).jacobian(&Vector2::from(r.q_m)).transpose() * Vector2::from(r.force);
            assert_eq!(r.tau_m, <[f64; 2]>::from(want), "{name}: tick {i}");
            if r.safe_state {
                safe += 1
            } else {
                running += 1
            }
        }
        assert!(safe > 10 && running > 1500, "{name}: {safe} safe, {running} running ticks");
    }
}

/// Every 10th sample lost (10 % loss): the law runs on the held, extrapolated sample, each
/// hold is counted, and coordination degrades but stays within 5 mm (measured 2.7 mm, against
/// 0.14 mm with no loss, over t > 2 s).
#[test]
fn lost_samples_are_held_and_counted() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 5.0;
    let ticks = headless(&sc);
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    let mut worst: f64 = 0.0;
    for t in &ticks {
        let r = remote.tick((t.k % 10 != 9).then(|| input(t))).unwrap();
        assert_eq!(r.held, t.k % 10 == 9);
        if t.t > 2.0 {
            worst = worst.max((Vector2::from(r.x_s) - Vector2::from(t.x_m)).norm());
        }
    }
    assert_eq!(remote.stats.held, ticks.len() as u64 / 10);
    assert_eq!(remote.stats.watchdog_trips, 0);
    assert!(worst < 5e-3, "slave off the master by {worst} m");
}

/// The master goes silent at t = 2 s: within the 30 ms timeout the session is in the safe
/// state, the master force ramps to exactly zero within the 30 ms ramp, and the slave holds
/// (it stops within 3 cm of where it was — it was moving at 0.2 m/s — and then stays put to
/// 0.5 mm). When samples return, the slave is walked back to
/// the master at ≤ 0.1 m/s, the law restarts, and coordination is regained.
#[test]
fn watchdog_enters_the_safe_state_and_resumes() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 6.0;
    let ticks = headless(&sc);
    let wd = WatchdogConfig::default_for(sc.run.rate_hz);
    assert_eq!((wd.timeout, wd.ramp), (30, 30));
    let mut remote = RemoteSession::new(&sc, wd).unwrap();
    let silent = 2000..3000;
    let mut out = Vec::new();
    for t in &ticks {
        out.push(remote.tick((!silent.contains(&(t.k as usize))).then(|| input(t))).unwrap());
    }
    let trip = out.iter().position(|r| r.safe_state).expect("never entered the safe state");
    assert_eq!(trip, 2000 + 30 - 1, "tripped at tick {trip}");
    assert!(out[trip + 30].force == [0.0, 0.0], "force not ramped to zero: {:?}", out[trip + 30].force);
    assert!(out[trip - 1].force != [0.0, 0.0]);
    let hold = Vector2::from(out[trip].x_s);
    let stop = out[trip..3000].iter().map(|r| (Vector2::from(r.x_s) - hold).norm()).fold(0.0, f64::max);
    assert!(stop < 0.03, "slave ran {stop} m past the hold point");
    let settled = Vector2::from(out[trip + 300].x_s);
    let drift = out[trip + 300..3000].iter().map(|r| (Vector2::from(r.x_s) - settled).norm()).fold(0.0, f64::max);
    assert!(drift < 5e-4, "slave drifted {drift} m while holding");
    let resumed = out[3000..].iter().position(|r| !r.safe_state).expect("never resumed") + 3000;
    let walk: f64 = out[3000..resumed]
        .windows(2)
        .map(|w| (Vector2::from(w[1].x_s) - Vector2::from(w[0].x_s)).norm())
        .fold(0.0, f64::max);
    // The setpoint moves with the master (≈ 0.2 m/s) plus the 0.2 m/s closing speed.
    assert!(walk < 0.5e-3, "slave moved {walk} m in one tick while re-synchronising");
    assert_eq!((remote.stats.watchdog_trips, remote.stats.resumes), (1, 1));
    let last = out.last().unwrap();
    assert!(
        last.force != [0.0, 0.0] && Vector2::from(last.e12).norm() < 2e-3,
        "not coordinated after resuming: {last:?}"
    );
}

/// A sample the master arm could not produce (out of reach) is treated as missing, counted,
/// and never reaches the law.
#[test]
fn unreachable_master_positions_are_refused() {
    let sc = builtin("umif-assist");
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(1000.0)).unwrap();
    let bad = MasterInput {
        seq: 1,
        x: Vector2::new(5.0, 0.0),
        xd: Vector2::zeros(),
        f_h: Vector2::zeros(),
        report: Default::default(),
        buttons: Default::default(),
        renders_force: true,
    };
    let r = remote.tick(Some(bad)).unwrap();
    assert!(r.held);
    assert_eq!(remote.stats.unreachable, 1);
    assert!(r.force.iter().all(|f| f.is_finite()));
}

fn retuned(sc: &Scenario, sets: &[&str]) -> Scenario {
    sc.with_sets(&sets.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap()
}

/// Retuning at tick 0 is the same as starting with those settings, bit for bit, for both laws:
/// every gain and impedance entry reaches the law.
#[test]
fn a_retune_before_the_first_tick_equals_starting_with_the_settings() {
    for (name, sets) in [
        (
            "umif-assist",
            &[
                "law.ks=25",
                "law.beta=6",
                "law.alpha=18",
                "law.m_t=[0.4,0.6,0.5,0.7]",
                "law.b_t=[6,7,8,9]",
                "law.k_t=[5,6,7,8]",
                "law.assist=false",
            ][..],
        ),
        (
            "mif-assist",
            &[
                "law.ks=12",
                "law.beta=150",
                "law.alpha1=2.5",
                "law.alpha2=3.5",
                "law.m_t=[1.5,2]",
                "law.b_t=[3,4]",
                "law.k_t=[2,3]",
                "law.assist=false",
            ][..],
        ),
    ] {
        let mut sc = builtin(name);
        sc.run.duration = 1.0;
        let ticks = headless(&sc);
        let target = retuned(&sc, sets);
        let wd = WatchdogConfig::default_for(sc.run.rate_hz);
        let mut fresh = RemoteSession::new(&target, wd).unwrap();
        let mut live = RemoteSession::new(&sc, wd).unwrap();
        assert_eq!(live.retune(&target.law), Some(0));
        for t in &ticks {
            let (a, b) = (fresh.tick(Some(input(t))).unwrap(), live.tick(Some(input(t))).unwrap());
            assert_eq!(a.force.map(f64::to_bits), b.force.map(f64::to_bits), "{name}: tick {}", t.k);
            assert_eq!(a.x_s.map(f64::to_bits), b.x_s.map(f64::to_bits), "{name}: tick {}", t.k);
        }
    }
}

/// A retune mid-run keeps the law's state: the desired trajectory does not jump at the switch
/// (ξ at the switch tick is the unretuned session's, bit for bit), the outputs change from that
/// tick on, and a retune to the other law is refused without touching anything.
#[test]
fn a_retune_mid_run_keeps_the_state_and_changes_the_outputs() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 3.0;
    let ticks = headless(&sc);
    let wd = WatchdogConfig::default_for(sc.run.rate_hz);
    let mut a = RemoteSession::new(&sc, wd).unwrap();
    for t in &ticks[..1500] {
        a.tick(Some(input(t))).unwrap();
    }
    let mut b = a.clone();
    assert_eq!(b.retune(&builtin("mif-assist").law), None, "a UMIF session took MIF settings");
    let (ra, rb) = (a.tick(Some(input(&ticks[1500]))).unwrap(), b.tick(Some(input(&ticks[1500]))).unwrap());
    assert_eq!(format!("{ra:?}"), format!("{rb:?}"), "a refused retune changed the session");
    assert_eq!(b.retune(&retuned(&sc, &["law.ks=30", "law.k_t=[16,16,16,16]"]).law), Some(1501));
    let (ra, rb) = (a.tick(Some(input(&ticks[1501]))).unwrap(), b.tick(Some(input(&ticks[1501]))).unwrap());
    assert_eq!(ra.xi.map(f64::to_bits), rb.xi.map(f64::to_bits), "ξ jumped at the retune");
    let df = (Vector2::from(ra.force) - Vector2::from(rb.force)).norm();
    assert!(df > 1e-6, "the new gains did not reach the law (force differs by {df:e} N)");
}

/// Settings changed live survive a safe state: the law restarted after the watchdog runs with
/// them (here: the assist switched off stays off), not with the scenario's originals.
#[test]
fn retuned_settings_survive_a_safe_state_and_resume() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 5.0;
    let ticks = headless(&sc);
    let mut s = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    let mut out = Vec::new();
    for t in &ticks {
        if t.k == 500 {
            assert_eq!(s.retune(&retuned(&sc, &["law.assist=false"]).law), Some(500));
        }
        out.push(s.tick((!(1000..1500).contains(&t.k)).then(|| input(t))).unwrap());
    }
    assert_eq!((s.stats.watchdog_trips, s.stats.resumes), (1, 1));
    assert!(out[499].assist && !out[500].assist);
    assert!(out[1500..].iter().all(|r| !r.assist), "the assist came back on after the resume");
}

/// A master 100 ms away: its first sample arrives at tick 100, then one every tick. That is a
/// late start, not silence: no watchdog trip, no safe state, and the law runs from the first
/// sample on.
#[test]
fn a_long_steady_delay_is_not_silence() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 3.0;
    let ticks = headless(&sc);
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    for k in 0..ticks.len() {
        let r = remote.tick(k.checked_sub(100).map(|j| input(&ticks[j]))).unwrap();
        assert!(!r.safe_state && !r.watchdog, "tick {k}: {r:?}");
    }
    assert_eq!((remote.stats.watchdog_trips, remote.stats.delay_spikes, remote.stats.loss_bursts), (0, 0, 0));
}

/// Samples in bunches, a new one every 45 ticks (a jittery long link, newest first): after the
/// first gap, which trips the 30 ms watchdog, the timeout grows to cover them (twice the
/// longest recent gap) and no later bunch trips it; a silence of 300 ms still does (the
/// growth stops at 250 ms).
#[test]
fn a_jittery_link_earns_a_longer_timeout_but_silence_still_trips() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 6.0;
    let ticks = headless(&sc);
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    let mut trips_at = Vec::new();
    for (k, t) in ticks.iter().enumerate() {
        let bunch = k < 4000 && k % 45 == 0;
        let silent = (4000..4300).contains(&k);
        let input = if bunch || (!silent && k >= 4000) { Some(input(t)) } else { None };
        let before = remote.stats.watchdog_trips;
        remote.tick(input).unwrap();
        if remote.stats.watchdog_trips > before {
            trips_at.push(k);
        }
    }
    assert_eq!(trips_at.len(), 2, "trips at {trips_at:?}");
    assert!(trips_at[0] < 45, "the first gap trips the base timeout: {trips_at:?}");
    assert!((4000..4300).contains(&trips_at[1]), "the silence trips: {trips_at:?}");
    // From the last bunch before the silence (tick 3960) to the first sample after it.
    assert_eq!(remote.stats.longest_gap, 4300 - 3960, "{:?}", remote.stats);
}

/// Two gaps of 60 ticks: after the first the next sample is the one sent just after the last
/// (the path was slow: a delay spike); after the second it is 60 newer (the ones between were
/// lost: a loss burst).
#[test]
fn delay_spikes_and_loss_bursts_are_told_apart() {
    let mut sc = builtin("umif-assist");
    sc.run.duration = 3.0;
    let ticks = headless(&sc);
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    // Sequence numbers a path that stalls 1000..1060 (then delivers what it held, one a tick,
    // 60 behind) and loses 2000..2060 would show.
    for (k, t) in ticks.iter().enumerate() {
        let input = match k {
            1000..1060 | 2000..2060 => None,
            1060..2000 => Some(input(&ticks[k - 60])),
            _ => Some(input(t)),
        };
        remote.tick(input).unwrap();
    }
    assert_eq!((remote.stats.delay_spikes, remote.stats.loss_bursts), (1, 1), "{:?}", remote.stats);
}

/// A scenario whose `[link]` says `compensation = "none"` is served exactly as one without a
/// link section: the same forces, slave motion and errors, bit for bit (the link's delays are a
/// headless run's business; the served session only reads its compensation).
#[test]
fn no_compensation_is_todays_session_to_the_bit() {
    for name in ["umif-assist", "mif-assist"] {
        let mut sc = builtin(name);
        sc.run.duration = 3.0;
        let ticks = headless(&sc);
        let mut linked = sc.clone();
        linked.link = Some(crate::link::LinkConfig { delay_ms: 50.0, jitter_ms: 5.0, ..Default::default() });
        let wd = WatchdogConfig::default_for(sc.run.rate_hz);
        let (mut plain, mut with_link) =
            (RemoteSession::new(&sc, wd).unwrap(), RemoteSession::new(&linked, wd).unwrap());
        for t in &ticks {
            let input = (t.k % 7 != 3).then(|| input(t));
            let (a, b) = (plain.tick(input).unwrap(), with_link.tick(input).unwrap());
            assert_eq!(a, b, "{name}: tick {} differs", t.k);
        }
    }
}

// ---- The operator's buttons (see crate::buttons), headless through the served core.

fn with_buttons(name: &str, script: &str) -> Result<Scenario, crate::sim::ScenarioError> {
    let text = format!("{}\n[buttons]\n{script}\n", scenario::builtin(name).unwrap());
    let sc = Scenario::from_toml(&text)?;
    sc.validate().map(|_| sc)
}

/// The largest change of T₁ and of T₂ from one tick to the next over ticks [a, b) s.
fn steps(ticks: &[Tick], a: f64, b: f64) -> (f64, f64) {
    ticks.windows(2).filter(|w| w[1].t >= a && w[1].t < b).fold((0.0f64, 0.0f64), |(s1, s2), w| {
        let d = |x: [f64; 2], y: [f64; 2]| (Vector2::from(x) - Vector2::from(y)).norm();
        (s1.max(d(w[1].t1, w[0].t1)), s2.max(d(w[1].t2, w[0].t2)))
    })
}

fn e12_max(ticks: &[Tick], a: f64, b: f64) -> f64 {
    ticks.iter().filter(|t| t.t >= a && t.t < b).map(|t| Vector2::from(t.e12).norm()).fold(0.0, f64::max)
}

fn at(ticks: &[Tick], t: f64) -> Tick {
    *ticks.iter().find(|x| x.t >= t - 1e-9).unwrap()
}

/// The dead-man released at 4.0 s: the tick that takes that sample is in the safe state (the
/// one before is not), the master's force is ramped to zero over the watchdog's 30 ms ramp and
/// stays there; pressed again at 4.5 s, the session re-synchronises and the law restarts
/// within 0.2 s. The tail coordinates again: UMIF 0.26 mm (0.22 without the episode); MIF
/// 1.6 mm (0.24): its target restarts anchored at the master's new position, and its tail is
/// another orbit of the assist, not the law's failure.
#[test]
fn a_released_dead_man_is_the_safe_state_at_the_tick_that_takes_it_and_pressing_it_resumes() {
    for (name, tail_bound) in [("umif-trainee-assist", 0.5e-3), ("mif-trainee-assist", 2e-3)] {
        let ticks = headless(&with_buttons(name, "deadman_released = [[4.0, 4.5]]").unwrap());
        assert!(!at(&ticks, 3.999).safe_state, "{name}");
        assert!(ticks.iter().filter(|t| t.t >= 4.0 && t.t < 4.5).all(|t| t.safe_state), "{name}: out of it early");
        assert!(
            ticks.iter().filter(|t| t.t >= 4.031 && t.t < 4.5).all(|t| t.t1 == [0.0; 2]),
            "{name}: a force on the hand of an absent operator"
        );
        let resumed = ticks.iter().find(|t| t.t >= 4.5 && !t.safe_state).expect("never resumed").t;
        assert!(resumed < 4.7, "{name}: resumed at {resumed} s");
        let tail = e12_max(&ticks, 15.0, 20.0);
        println!("{name}: resumed at {resumed:.3} s, tail ‖e12‖ {:.3} mm", tail * 1e3);
        assert!(tail < tail_bound, "{name}: tail ‖e12‖ {tail} m");
    }
}

/// The clutch pressed over [6, 7) s while the trainee's hand keeps moving: the master is free
/// (no force from 30 ms on) and moves; the slave stops where a critically damped stop from its
/// speed ends and holds there (within 1 mm); on release the master's position is mapped onto
/// the slave (‖e₁₂‖ restarts from zero) and both coordinate again. Neither switch kicks: over
/// the 10 ms after the press and after the release, no tick-to-tick change of T₁ or T₂ is
/// larger than the largest of the same run without the clutch. Over the 50 ms after the
/// release UMIF stays below it too (0.29 against 0.42 N); MIF's restarted law then raises T₂
/// by up to 0.35 N a tick against the 0.32 of its steady chatter, smoothly, from 0.02 N on the
/// first tick: the slave, at rest, must catch a master the trainee's hand keeps moving at
/// 0.1 m/s. The session is never in the safe state for it.
#[test]
fn the_clutch_frees_the_master_holds_the_slave_and_re_indexes_without_a_kick() {
    for name in ["umif-trainee-assist", "mif-trainee-assist"] {
        let base = headless(&builtin(name));
        let ticks = headless(&with_buttons(name, "clutch = [[6.0, 7.0]]").unwrap());
        let (press, before_release) = (at(&ticks, 6.0), at(&ticks, 6.999));
        let hold = Vector2::from(press.x_s) + Vector2::from(press.xd_s) * (2.0 / HOLD_BANDWIDTH);
        let master_moved = (Vector2::from(before_release.x_m) - Vector2::from(press.x_m)).norm();
        let slave_off = (Vector2::from(before_release.x_s) - hold).norm();
        assert!(master_moved > 5e-3, "{name}: the master moved only {master_moved} m");
        assert!(slave_off < 1e-3, "{name}: the slave is {slave_off} m from its hold");
        assert!(ticks.iter().filter(|t| t.t >= 6.031 && t.t < 7.0).all(|t| t.t1 == [0.0; 2]), "{name}: not free");
        assert!(ticks.iter().all(|t| !t.safe_state), "{name}: the clutch is not a safe state");
        let reindexed = Vector2::from(at(&ticks, 7.0).e12).norm();
        assert!(reindexed < 1e-4, "{name}: ‖e12‖ {reindexed} m at the release");
        let (b1, b2) = steps(&base, 0.0, f64::INFINITY);
        for (what, a) in [("press", 6.0), ("release", 7.0)] {
            let (s1, s2) = steps(&ticks, a, a + 0.01);
            let (w1, w2) = steps(&ticks, a, a + 0.05);
            println!(
                "{name} {what}: largest steps over 10 ms T1 {s1:.3} N, T2 {s2:.3} N (50 ms: {w1:.3}, {w2:.3}); \
                 without the clutch {b1:.3}, {b2:.3}"
            );
            assert!(s1 <= b1 && s2 <= b2, "{name}: the {what} kicks: {s1} N, {s2} N");
        }
        let after = e12_max(&ticks, 9.0, 12.0);
        println!(
            "{name}: master moved {:.1} mm, slave {:.2} mm off its hold, ‖e12‖ over 9–12 s {:.3} mm",
            master_moved * 1e3,
            slave_off * 1e3,
            after * 1e3
        );
        assert!(after < 2e-3, "{name}: ‖e12‖ {after} m after the release");
    }
    let bad = with_buttons("umif-trainee-assist", "clutch = [[2.0, 1.0]]").unwrap_err();
    assert!(matches!(bad, crate::sim::ScenarioError::Invalid { field: "buttons.clutch", .. }), "{bad}");
}

/// The model-mediated mode's client runs its own copy of the law on the master as it sends
/// it; a re-index on the server would leave that copy behind, so the server does not honour
/// the clutch there: it counts the press once and runs on. The dead-man is honoured.
#[test]
fn the_model_mediated_mode_counts_a_clutch_it_does_not_honour() {
    let sc = builtin("umif-assist").with_sets(&["link.compensation=\"model\"".into()]).unwrap();
    let mut remote = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).unwrap();
    let x = sc.master.arm().chain.end_effector(&sc.master.q0());
    let sample = |k: u64, buttons| MasterInput {
        seq: k,
        x,
        xd: Vector2::zeros(),
        f_h: Vector2::zeros(),
        report: Default::default(),
        buttons,
        renders_force: true,
    };
    let clutch = Buttons { clutch: true, deadman: true };
    for k in 1..20 {
        let r = remote.tick(Some(sample(k, clutch))).unwrap();
        assert!(!r.clutched && !r.safe_state);
    }
    assert_eq!((remote.stats.clutch_ignored, remote.stats.clutches), (1, 0));
    let r = remote.tick(Some(sample(20, Buttons { clutch: false, deadman: false }))).unwrap();
    assert!(r.safe_state && r.deadman_released);
    assert_eq!(remote.stats.deadman_releases, 1);
}
