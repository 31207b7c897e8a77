//! Cost of one servo tick: the law alone (MIF, UMIF), the law with both plants (read → update →
//! write of a whole headless session), and a served session's tick (what the servo thread
//! steps for each remote master: the master from its sample, the law, the slave's plant), to
//! set against the 1 ms (1 kHz) and 100 µs (10 kHz) tick budgets. Figures and the command are
//! in BENCHMARKS.md.

use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use teleop_benches::session_at;
use teleop_core::sim::Law;

fn law_only(c: &mut Criterion) {
    let mut g = c.benchmark_group("law_step");
    for (name, scenario) in [("mif", "mif-assist"), ("umif", "umif-assist")] {
        let (session, measured, models) = session_at(scenario, 2000);
        let h = session.h;
        let mut law = session.law;
        g.bench_function(name, |b| {
            b.iter(|| match &mut law {
                Law::Mif(l) => black_box(l.step(black_box(&measured), h)),
                Law::Umif(l) => black_box(l.step(black_box(&measured), black_box(&models), h).expect("step")),
            })
        });
    }
    g.finish();
}

fn whole_tick(c: &mut Criterion) {
    let mut g = c.benchmark_group("session_tick");
    for (name, scenario) in [("mif", "mif-assist"), ("umif", "umif-assist")] {
        let (mut session, _, _) = session_at(scenario, 2000);
        // A tick integrates both arms (RK4, four stages each) and runs the law; restart the
        // session every 10 000 ticks so the measurement stays within the 20 s scenario.
        let start = session_at(scenario, 2000).0;
        let mut n = 0u32;
        g.bench_function(name, |b| {
            b.iter(|| {
                n += 1;
                if n == 10_000 {
                    n = 0;
                    session = start.clone();
                }
                black_box(session.tick().expect("tick"))
            })
        });
    }
    g.finish();
}

fn remote_tick(c: &mut Criterion) {
    use teleop_core::remote::{RemoteSession, WatchdogConfig};
    let mut g = c.benchmark_group("remote_tick");
    for (name, scenario) in [("mif", "mif-assist"), ("umif", "umif-assist")] {
        let sc = teleop_core::sim::Scenario::from_toml(teleop_core::sim::scenario::builtin(scenario).unwrap()).unwrap();
        let start = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)).expect("scenario starts");
        let mut session = start.clone();
        // The servo bench's master (`teleop-server bench-servo`): a sample every tick; the
        // session restarted every 10 000 ticks.
        let mut k = 0u64;
        g.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % 10_000;
                if k == 0 {
                    session = start.clone();
                }
                let input = teleop_server::serve::bench::master_input(k, sc.run.rate_hz);
                black_box(session.tick(Some(black_box(input))).expect("tick"))
            })
        });
    }
    g.finish();
}

fn task_model(c: &mut Criterion) {
    let (session, _, _) = session_at("umif-assist", 2000);
    c.bench_function("task_model_wam2", |b| {
        b.iter(|| black_box(teleop_plants::TaskModel::of(black_box(&session.master), black_box(&session.ms))))
    });
}

/// A 3-D session's tick (the desk device and the 4-DOF WAM, n = 3) beside the planar one,
/// headless and served to a remote master, and the spatial task models alone: what the
/// Newton–Euler dynamics by dual numbers cost.
fn spatial_tick(c: &mut Criterion) {
    use teleop_core::spatial::scenario::{Scenario3, BUILTIN};
    use teleop_core::spatial::Session3;
    let mut g = c.benchmark_group("spatial_tick");
    for (name, text) in BUILTIN.iter().take(2) {
        let sc = Scenario3::from_toml(text).unwrap();
        let mut start = Session3::new(&sc).unwrap();
        for _ in 0..2000 {
            start.tick().expect("tick");
        }
        let mut session = start.clone();
        let mut n = 0u32;
        g.bench_function(*name, |b| {
            b.iter(|| {
                n += 1;
                if n == 10_000 {
                    n = 0;
                    session = start.clone();
                }
                black_box(session.tick().expect("tick"))
            })
        });
    }
    // Served to a remote master: the inputs a simulated device streams (recorded in lockstep
    // first), through the device's inverse kinematics into the law — what the servo thread does
    // per 3-D session with a master on the network.
    for (name, text) in BUILTIN.iter().take(2) {
        let sc = Scenario3::from_toml(text).unwrap();
        let watchdog = teleop_core::remote::WatchdogConfig::default_for(sc.run.rate_hz);
        let mut dev = teleop_plants::spatial::SimMaster3::new(
            sc.master.chain(),
            nalgebra::Vector3::from(sc.master.base),
            sc.master.q0(),
            sc.operator,
            sc.run.step_config(),
        );
        let mut start = teleop_core::spatial::RemoteSession3::new(&sc, watchdog).unwrap();
        let mut inputs = Vec::with_capacity(12_000);
        for k in 0..12_000u64 {
            let (x, xd, f_h) = dev.sample();
            let input = teleop_core::spatial::MasterInput3 {
                seq: k + 1,
                x: x.into(),
                xd: xd.into(),
                f_h: f_h.into(),
                report: Default::default(),
                buttons: teleop_core::buttons::Buttons::PRESENT,
                renders_force: true,
            };
            let out = start.tick(Some(input)).expect("tick");
            assert!(dev.step(out.tick.t1, 1.0 / sc.run.rate_hz));
            inputs.push(input);
        }
        // From the state after 2 s, fed the inputs of the next 10 s round and round.
        let mut replay = teleop_core::spatial::RemoteSession3::new(&sc, watchdog).unwrap();
        for input in &inputs[..2000] {
            replay.tick(Some(*input)).expect("tick");
        }
        let mut session = replay.clone();
        let mut n = 2000usize;
        g.bench_function(format!("remote_{name}"), |b| {
            b.iter(|| {
                n += 1;
                if n == inputs.len() {
                    n = 2000;
                    session = replay.clone();
                }
                black_box(session.tick(Some(inputs[n])).expect("tick"))
            })
        });
    }
    let sc = Scenario3::from_toml(BUILTIN[0].1).unwrap();
    let (master, slave) = (sc.master.chain::<3>(), sc.slave.chain::<4>());
    let (ms, ss) =
        (teleop_plants::ArmState::at_rest(sc.master.q0::<3>()), teleop_plants::ArmState::at_rest(sc.slave.q0::<4>()));
    g.bench_function("task_model_touch3", |b| {
        b.iter(|| black_box(teleop_plants::spatial::SpatialTaskModel::of(black_box(&master), black_box(&ms))))
    });
    g.bench_function("task_model_wam4", |b| {
        b.iter(|| black_box(teleop_plants::spatial::SpatialTaskModel::of(black_box(&slave), black_box(&ss))))
    });
    g.finish();
}

criterion_group!(benches, law_only, whole_tick, remote_tick, task_model, spatial_tick);
criterion_main!(benches);
