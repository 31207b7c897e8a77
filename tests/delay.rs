//! Remote operation across distance: the link model, the delay compensation and served sessions
//! through a real impairment proxy. docs/DELAY.md is the whole table; these tests hold the
//! claims it makes.

use nalgebra::Vector2;
use std::time::Duration;
use teleop_client::impair::{Impairment, Proxy};
use teleop_client::Connection;
use teleop_core::link::{Compensation, LinkConfig, LinkSummary};
use teleop_core::sim::{self, scenario, Scenario, Summary};
use teleop_plants::{SimMaster, StepConfig};
use teleop_protocol::control::ScenarioRequest;
use teleop_server::serve::{Server, ServerConfig};

const SECRET: &[u8] = b"delay-test-secret";

fn builtin(name: &str) -> Scenario {
    Scenario::from_toml(scenario::builtin(name).unwrap()).unwrap()
}

fn across(name: &str, link: LinkConfig) -> Summary {
    let mut sc = builtin(name);
    sc.link = Some(link);
    sim::run(&sc, |_| {}, |_| {})
}

fn link(delay_ms: f64, compensation: Compensation) -> LinkConfig {
    LinkConfig { delay_ms, compensation, ..LinkConfig::default() }
}

fn jittery(delay_ms: f64, compensation: Compensation) -> LinkConfig {
    LinkConfig { jitter_ms: 0.2 * delay_ms, loss: 0.05, seed: 1, ..link(delay_ms, compensation) }
}

fn of(s: &Summary) -> &LinkSummary {
    s.link.as_ref().expect("a run across a link reports it")
}

/// At 100 ms one way, the uncompensated channel makes energy (hundreds of joules) and UMIF
/// diverges; with the time-domain passivity approach the channel never holds less than it
/// started with, and the session coordinates within 10 mm.
#[test]
fn tdpa_keeps_the_channel_passive_where_the_bare_channel_makes_energy() {
    let _cpu = teleop_tests::cpu_bound();
    let none = across("umif-assist", link(100.0, Compensation::None));
    assert!(!none.completed(), "UMIF across 100 ms without compensation: {none:?}");
    assert!(of(&none).channel_energy_min < -10.0, "{:?}", of(&none));
    let tdpa = across("umif-assist", link(100.0, Compensation::Tdpa));
    let l = of(&tdpa);
    println!("UMIF, 100 ms, tdpa: {l:?}");
    assert!(tdpa.completed() && l.verdict == "converged", "{l:?}");
    assert!(l.channel_energy_min > -1e-9, "the channel made {} J", -l.channel_energy_min);
    assert!(l.coordination_max_tail < 10e-3, "coordination {} m", l.coordination_max_tail);
    assert!(l.dissipated > 0.5, "the controllers had nothing to do: {l:?}");
}

/// UMIF with the time-domain passivity approach against the targets, with ±20 %
/// jitter and 5 % loss each way, over six link seeds: ≤ 10 mm at 100 ms holds for every seed
/// (measured 5.9–7.4 mm); at 20 ms the 2 mm target holds on a steady link (1.5 mm) and for four
/// of the six seeds with jitter and loss (1.3–2.2 mm; docs/DELAY.md). Every run keeps the
/// channel passive.
#[test]
fn umif_with_tdpa_coordinates_across_20_and_100_ms() {
    let _cpu = teleop_tests::cpu_bound();
    let steady = across("umif-assist", link(20.0, Compensation::Tdpa));
    assert!(of(&steady).coordination_max_tail < 2e-3, "{:?}", of(&steady));
    for (ms, bound) in [(20.0, 3e-3), (100.0, 10e-3)] {
        let mut within_2mm = 0;
        for seed in 0..6 {
            let s = across("umif-assist", LinkConfig { seed, ..jittery(ms, Compensation::Tdpa) });
            let l = of(&s);
            println!(
                "UMIF, {ms} ms ± 20 %, 5 % loss, seed {seed}, tdpa: coordination {:.2} mm, channel min {:.2e} J",
                l.coordination_max_tail * 1e3,
                l.channel_energy_min
            );
            assert!(s.completed(), "{ms} ms, seed {seed}: {s:?}");
            assert!(
                l.coordination_max_tail < bound,
                "{ms} ms, seed {seed}: coordination {} m",
                l.coordination_max_tail
            );
            assert!(l.channel_energy_min > -1e-9, "{ms} ms, seed {seed}: the channel made {} J", -l.channel_energy_min);
            assert!(l.up.lost > 0 && l.down.lost > 0 && l.up.stale > 0, "the link did nothing: {l:?}");
            within_2mm += usize::from(l.coordination_max_tail < 2e-3);
        }
        if ms == 20.0 {
            assert!(within_2mm >= 4, "only {within_2mm} of 6 seeds within 2 mm at 20 ms");
        }
    }
}

/// Wave variables keep the channel passive by construction, and MIF runs bounded across
/// 100 ms with them (b = 100 N·s/m); UMIF, whose master loop is stiffer than any wave
/// impedance the sampled master can take, diverges (docs/DESIGN.md, "Delay compensation").
#[test]
fn wave_variables_keep_the_channel_passive_and_carry_mif_across_100_ms() {
    let _cpu = teleop_tests::cpu_bound();
    let wave = |name| across(name, LinkConfig { wave_impedance: 100.0, ..link(100.0, Compensation::Wave) });
    let mif = wave("mif-assist");
    let l = of(&mif);
    println!("MIF, 100 ms, wave: {l:?}");
    assert!(mif.completed(), "{mif:?}");
    assert!(l.channel_energy_min > -1e-9, "the channel made {} J", -l.channel_energy_min);
    let umif = wave("umif-assist");
    assert!(!umif.completed(), "UMIF with waves was expected to diverge (the documented finding): {:?}", of(&umif));
    assert!(of(&umif).channel_energy_min > -1e-9, "even so the channel stays passive");
}

/// The model-mediated mode (both ends run the target): both laws converge at every delay of
/// the table up to 250 ms, with ±20 % jitter and 5 % loss, over three link seeds — UMIF within
/// the 2 mm at 20 ms, 10 mm at 100 ms and 30 mm at 250 ms (measured 1.2–1.4, 3.4–4.2
/// and 4.4–5.9 mm), MIF within 1 cm everywhere (its target: 5 cm at 100 ms) — while the
/// same-time error is the master's motion over the delay (the slave follows the master as
/// last known).
#[test]
fn the_model_mediated_mode_coordinates_both_laws_up_to_250_ms() {
    let _cpu = teleop_tests::cpu_bound();
    for (name, bounds) in [("umif-assist", [2e-3, 10e-3, 30e-3]), ("mif-assist", [10e-3; 3])] {
        for seed in 0..3 {
            for (ms, bound) in [20.0, 100.0, 250.0].into_iter().zip(bounds) {
                let s = across(name, LinkConfig { seed, ..jittery(ms, Compensation::Model) });
                let l = of(&s);
                println!(
                    "{name}, {ms} ms ± 20 %, 5 % loss, seed {seed}, model: coordination {:.2} mm, same time {:.1} mm, ‖e11‖ {:.2} mm",
                    l.coordination_max_tail * 1e3,
                    l.same_time_max_tail * 1e3,
                    l.e11_max_tail * 1e3
                );
                assert_eq!(l.verdict, "converged", "{name}, {ms} ms, seed {seed}: {l:?}");
                assert!(l.coordination_max_tail < bound, "{name}, {ms} ms, seed {seed}: {} m", l.coordination_max_tail);
                assert!(
                    l.same_time_max_tail > 0.1 * ms * 1e-3,
                    "{name}, {ms} ms: the slave cannot be where the master is now"
                );
                assert_eq!(l.watchdog_trips, 0, "{name}, {ms} ms, seed {seed}");
            }
        }
    }
}

/// A 300 ms outage both ways at t = 8 s on a 100 ms link: the server's watchdog trips once and
/// counts a loss burst, the session resumes, and by the tail it coordinates again: the
/// model-mediated mode within 1 cm (6.7 mm, against 0.5 mm without the outage: its copy
/// replays its law from the sample the server restarted from, but UMIF's observer then sees
/// a slave just re-synchronised on the server and a modelled one on the client, and the two
/// targets keep the difference), TDPA within 2 cm (11 mm, against 4.0 mm).
#[test]
fn an_outage_trips_the_watchdog_once_and_the_session_comes_back() {
    let _cpu = teleop_tests::cpu_bound();
    for (method, bound) in [(Compensation::Tdpa, 20e-3), (Compensation::Model, 10e-3)] {
        let s = across("umif-assist", LinkConfig { outage_s: Some([8.0, 8.3]), ..link(100.0, method) });
        let l = of(&s);
        println!("{}: coordination {:.2} mm, {l:?}", method.name(), l.coordination_max_tail * 1e3);
        assert!(s.completed(), "{}: {s:?}", method.name());
        assert_eq!((l.watchdog_trips, l.loss_bursts, l.delay_spikes), (1, 1, 0), "{}: {l:?}", method.name());
        assert_eq!(l.safe_ticks_tail, 0, "{}: still in the safe state in the tail", method.name());
        assert!(l.coordination_max_tail < bound, "{}: {} m", method.name(), l.coordination_max_tail);
    }
}

/// The link is seeded: the same seed gives the same run to the bit, another seed another run.
#[test]
fn a_link_is_reproducible_from_its_seed() {
    let _cpu = teleop_tests::cpu_bound();
    let a = of(&across("umif-assist", jittery(50.0, Compensation::Tdpa))).clone();
    let b = of(&across("umif-assist", jittery(50.0, Compensation::Tdpa))).clone();
    assert_eq!(a, b);
    let c = of(&across("umif-assist", LinkConfig { seed: 2, ..jittery(50.0, Compensation::Tdpa) })).clone();
    assert_ne!(a.coordination_max_tail, c.coordination_max_tail);
}

/// A served session across a proxy of `delay_ms` each way with `method`: the client runs the
/// master's half; tail ‖e₁₂‖ is within twice the worst headless figure of the same link with
/// the jitter a served session's own ticking adds ([`headless_envelope`]) — of 1 mm where that
/// is less — and the session never enters the safe state (the link is long, not silent).
///
/// The claim is about the product, not about a starved machine: it is judged in up to three
/// runs (`in_up_to_runs`), a run not counted when the kernel shows the machine starved or the
/// servo thread missed more than a tenth of its deadlines (one CI run measured
/// 17 mm against a 14 mm bound with a neighbour on the cores; another, 4–13 mm against 2 mm
/// with two thirds of the client's ticks overrun and a third of the host's CPU time stolen).
fn served_across(delay_ms: f64, method: Compensation) {
    let _rt = teleop_tests::real_time();
    let headless = headless_envelope(delay_ms, method);
    let bound = 2.0 * headless.max(1e-3);
    let mut attempt = 0;
    teleop_tests::in_up_to_runs(3, || {
        attempt += 1;
        let (r, server_overruns, ticks) = served_once(delay_ms, method);
        println!(
            "{} across {delay_ms} ms each way, run {attempt}: served tail ‖e12‖ {:.2} mm, headless up to {:.2} mm; \
             safe-state samples in the tail {}; overruns client {}, server {} of {ticks} ticks",
            method.name(),
            r.e12_max_tail * 1e3,
            headless * 1e3,
            r.safe_tail,
            r.client_overruns,
            server_overruns
        );
        assert!(!r.safe_state_seen, "a steady {delay_ms} ms link tripped the watchdog");
        assert!(r.e12_max_tail > 0.0 && r.e12_max_tail <= bound, "served {} m against {bound} m", r.e12_max_tail);
    });
}

/// The largest tail ‖e12‖ of the headless session across the same link with the timing a
/// served session has: each way's delay steady or with ±1 or ±2 ms of jitter, four seeds each
/// (a shared machine's client, proxy and servo threads miss a tenth of their deadlines and wake
/// up to milliseconds late). One steady run is not the figure to judge against: TDPA across
/// 150 ms gives 7.0 mm steady but 4.7–10.5 mm with ±1 ms and 5.0–26.3 mm with ±2 ms
/// (docs/DELAY.md), the model-mediated mode 0.54 mm steady and 0.94–1.02 mm with ±2 ms.
fn headless_envelope(delay_ms: f64, method: Compensation) -> f64 {
    let mut worst = 0.0f64;
    for jitter_ms in [0.0, 1.0, 2.0] {
        for seed in 1..=4 {
            let s = across("umif-assist", LinkConfig { jitter_ms, seed, ..link(delay_ms, method) });
            assert!(s.completed(), "headless across {delay_ms} ms ± {jitter_ms} ms, seed {seed}");
            worst = worst.max(s.e12_max_tail);
        }
    }
    worst
}

/// One served run: what the client saw, the server's servo overruns, and the ticks driven.
fn served_once(delay_ms: f64, method: Compensation) -> (teleop_client::DriveReport, u64, u64) {
    let srv = Server::start(ServerConfig::loopback(1000.0, vec![("test".into(), SECRET.to_vec())])).unwrap();
    let imp = Impairment { delay_ms, jitter_ms: 0.0, loss: 0.0, duplicate: 0.0, reorder: 0.0, reorder_ms: 0.0 };
    let proxy = Proxy::symmetric(srv.stream_addr, imp, 3).unwrap();
    let sc = builtin("umif-assist").with_sets(&[format!("link.compensation={:?}", method.name())]).unwrap();
    let request = ScenarioRequest::Toml { text: sc.to_toml() };
    let mut conn = Connection::join_via(srv.control_addr, "test", SECRET, request, Some(proxy.addr)).expect("join");
    assert!(conn.compensation.is_some(), "the join did not tell the client its half");
    let mut master = SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, StepConfig::default());
    let r = teleop_client::drive(&mut conn, &mut master, sc.run.duration).expect("drive");
    conn.finish().unwrap();
    std::thread::sleep(Duration::from_millis(20));
    let x0 = Vector2::from(master.sample().0);
    assert!(x0.iter().all(|v| v.is_finite()));
    let overruns = srv.servo_stats().overruns;
    teleop_tests::servo_deadlines_missed(&srv);
    drop(proxy);
    srv.stop();
    (r, overruns, (sc.run.duration * sc.run.rate_hz) as u64)
}

#[test]
fn a_served_session_across_50_ms_each_way_with_tdpa_stays_within_twice_the_headless_figure() {
    served_across(50.0, Compensation::Tdpa);
}

#[test]
fn a_served_session_across_150_ms_each_way_with_tdpa_stays_within_twice_the_headless_figure() {
    served_across(150.0, Compensation::Tdpa);
}

#[test]
fn a_served_session_across_150_ms_each_way_model_mediated_stays_within_twice_the_headless_figure() {
    served_across(150.0, Compensation::Model);
}
