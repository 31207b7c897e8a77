//! Every tick of every built-in two-link scenario, headless and served, of the grasp
//! scenarios and of the 3-D sessions, printed in full (`{:?}`, which tells −0.0 from 0.0): run it on the tree before a
//! change that must not move a session's outputs and on the tree after, and compare the files.
//!
//! `cargo run --release -p teleop-benches --example tick-dump -- OUT.txt [SECONDS]`
//!
//! The served sessions get the servo bench's master, a sample every tick, with two stretches
//! without samples: 20 ticks held (k = 500…519) and 100 that trip the watchdog (k = 1200…1299).

use anyhow::{bail, Context};
use std::io::Write;
use teleop_core::remote::{RemoteSession, WatchdogConfig};
use teleop_core::sim::{scenario, Scenario, Session};

fn main() -> anyhow::Result<()> {
    let mut args = std::env::args().skip(1);
    let Some(path) = args.next() else { bail!("usage: tick-dump OUT.txt [SECONDS] (default 2 s a scenario)") };
    let seconds: f64 = match args.next() {
        Some(s) => s.parse().ok().filter(|v: &f64| v.is_finite() && *v > 0.0).context("SECONDS: a positive number")?,
        None => 2.0,
    };
    let mut out = std::io::BufWriter::new(std::fs::File::create(&path).with_context(|| format!("creating {path}"))?);
    let silent = |k: u64| (500..520).contains(&k) || (1200..1300).contains(&k);
    for (name, text) in scenario::BUILTIN {
        let sc = Scenario::from_toml(text)?;
        let n = (seconds * sc.run.rate_hz) as u64;
        let mut s = Session::new(&sc)?;
        for _ in 0..n {
            match s.tick() {
                Ok(t) => writeln!(out, "{name} headless {t:?}")?,
                Err(e) => {
                    writeln!(out, "{name} headless stopped: {e}")?;
                    break;
                }
            }
        }
        let mut r = RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz))?;
        for k in 0..n {
            let input = (!silent(k)).then(|| teleop_server::serve::bench::master_input(k, sc.run.rate_hz));
            match r.tick(input) {
                Ok(t) => writeln!(out, "{name} served {t:?}")?,
                Err(e) => {
                    writeln!(out, "{name} served stopped: {e}")?;
                    break;
                }
            }
        }
    }
    for (name, text) in teleop_core::grasp::scenario::BUILTIN {
        let sc = teleop_core::grasp::GraspScenario::from_toml(text)?;
        let mut g = teleop_core::grasp::GraspSession::new(&sc);
        for _ in 0..(seconds * sc.run.rate_hz) as u64 {
            match g.tick() {
                Ok(t) => writeln!(out, "{name} grasp {t:?}")?,
                Err(e) => {
                    writeln!(out, "{name} grasp stopped: {e:?}")?;
                    break;
                }
            }
        }
    }
    // Last, so that the lines above compare with a dump from before the 3-D sessions.
    for (name, text) in teleop_core::spatial::scenario::BUILTIN {
        let sc = teleop_core::spatial::Scenario3::from_toml(text)?;
        let mut s = teleop_core::spatial::Session3::new(&sc)?;
        for _ in 0..(seconds * sc.run.rate_hz) as u64 {
            match s.tick() {
                Ok(t) => writeln!(out, "{name} 3d {t:?}")?,
                Err(e) => {
                    writeln!(out, "{name} 3d stopped: {e}")?;
                    break;
                }
            }
        }
    }
    out.flush()?;
    Ok(())
}
