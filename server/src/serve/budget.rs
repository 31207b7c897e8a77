//! Measuring the compute budget's cost model on this machine, once at start, on the starting
//! thread (before the servo thread runs): a built-in teleoperation session's tick at 1 and at
//! 33 plant substeps, and each task kind's tick.

use std::time::Instant;
use teleop_core::catalog::{self, Named};
use teleop_core::control::budget::CostModel;
use teleop_core::remote::{RemoteSession, WatchdogConfig};

/// Ticks per batch, and batches: the cost of a tick is the smallest of the batches' medians,
/// so that a neighbour's load while the server starts does not inflate it (an inflated model
/// would refuse sessions that fit).
const TICKS: usize = 200;
const BATCHES: usize = 5;

fn median_ns(mut tick: impl FnMut()) -> f64 {
    let mut best = f64::INFINITY;
    let mut times = Vec::with_capacity(TICKS);
    for _ in 0..BATCHES {
        times.clear();
        for _ in 0..TICKS {
            let t = Instant::now();
            tick();
            times.push(t.elapsed().as_nanos() as f64);
        }
        times.sort_by(f64::total_cmp);
        best = best.min(times[TICKS / 2]);
    }
    best
}

fn teleop_tick_ns(substeps: u32, rate_hz: f64) -> f64 {
    let mut sc = catalog::load_teleop("umif-assist", &[], &|_| Err(std::io::ErrorKind::NotFound.into()))
        .expect("the built-in loads");
    sc.run.plant_substeps = substeps;
    let mut s = RemoteSession::new(&sc, WatchdogConfig::default_for(rate_hz)).expect("the built-in builds");
    // Without a master the session goes to its safe state, whose tick steps the plant as the
    // law's does.
    median_ns(|| {
        let _ = std::hint::black_box(s.tick(None));
    })
}

/// The cost model of this machine.
pub fn measure(rate_hz: f64) -> CostModel {
    const MANY: u32 = 33;
    let one = teleop_tick_ns(1, rate_hz);
    let many = teleop_tick_ns(MANY, rate_hz);
    let per_substep_ns = ((many - one) / (MANY - 1) as f64).max(1.0);
    let base_ns = (one - per_substep_ns).max(1.0);
    // Each kind's tick, from its first built-in: the kinds differ by an order of magnitude (a
    // planar arm's grasp, two spatial task models, a nine-actuator continuum arm).
    let task_ns = std::array::from_fn(|i| {
        let (_, _, builtins) = teleop_core::task::TASK_KINDS[i];
        match builtins.first().map(|(_, text)| catalog::parse(text, &[])) {
            Some(Ok(Named::Task(t))) => {
                let mut hosted = t.hosted();
                hosted.set_running(true);
                median_ns(|| {
                    let _ = std::hint::black_box(hosted.tick());
                })
            }
            _ => base_ns,
        }
    });
    CostModel { base_ns, per_substep_ns, task_ns }
}
