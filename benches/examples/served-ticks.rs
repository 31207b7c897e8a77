//! A served session ticked N times with the servo bench's master and nothing else: the program
//! to profile a session's tick with (BENCHMARKS.md, "Sharing trigonometry within a tick").
//!
//! `valgrind --tool=callgrind target/release/examples/served-ticks [SCENARIO] [TICKS]`
//! (defaults `umif-assist`, 5000).

use anyhow::{bail, Context};
use std::hint::black_box;
use teleop_core::remote::{RemoteSession, WatchdogConfig};
use teleop_core::sim::{scenario, Scenario};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let name = args.next().unwrap_or_else(|| "umif-assist".into());
    let ticks: u64 = match args.next() {
        Some(s) => s.parse().context("TICKS: a whole number")?,
        None => 5000,
    };
    let Some(text) = scenario::builtin(&name) else { bail!("no built-in scenario {name:?}") };
    let sc = Scenario::from_toml(text)?;
    let mut session = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz))?;
    for k in 0..ticks {
        let input = teleop_server::serve::bench::master_input(k, sc.run.rate_hz);
        black_box(session.tick(Some(black_box(input)))?);
    }
    Ok(())
}
