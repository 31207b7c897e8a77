//! Shared set-up for the benchmarks: sessions and law inputs at the seed's start pose.

use teleop_core::laws::{Measured, Models};
use teleop_core::sim::{scenario, Scenario, Session};

/// A built-in scenario by name.
pub fn scenario(name: &str) -> Scenario {
    Scenario::from_toml(scenario::builtin(name).expect("built-in scenario")).expect("valid scenario")
}

/// A session of the scenario advanced `warmup` ticks (so that the law is mid-run, with its
/// integrals and target moving), and the inputs it samples next.
pub fn session_at(name: &str, warmup: usize) -> (Session, Measured<2>, Models<2>) {
    let mut s = Session::new(&scenario(name)).expect("session starts");
    for _ in 0..warmup {
        s.tick().expect("tick");
    }
    let sampled = s.read().expect("read");
    (s, sampled.measured, sampled.models)
}
