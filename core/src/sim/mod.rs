//! Headless sessions: scenarios, the tick loop and its summary.

pub mod scenario;
pub mod session;
pub mod summary;

pub use scenario::{LawConfig, Scenario, ScenarioError};
pub use session::{Law, Session, SimError, Tick};
pub use summary::{Summary, SummaryBuilder};

/// Runs a scenario to the end (or until it stops), handing every tick to `sink`; no clock, so
/// the summary's compute times are zero (see [`run_timed`]).
pub fn run<F: FnMut(&Tick)>(sc: &Scenario, sink: F, progress: impl FnMut(u64)) -> Summary {
    run_timed(sc, sink, progress, || 0)
}

/// [`run`] with the law's compute time measured around `Session::update` only, by `now_ns`
/// (a monotonic clock in ns, given by the shell: the core reads no clock of its own).
pub fn run_timed<F: FnMut(&Tick)>(
    sc: &Scenario,
    mut sink: F,
    mut progress: impl FnMut(u64),
    mut now_ns: impl FnMut() -> u64,
) -> Summary {
    if let Some(link) = &sc.link {
        return crate::link::run::run(sc, link, sink, progress, now_ns);
    }
    // Buttons are the served core's: a scripted run is a served session on a perfect network.
    if !sc.buttons.is_empty() {
        return crate::link::run::run(sc, &crate::link::LinkConfig::default(), sink, progress, now_ns);
    }
    let mut summary = SummaryBuilder::new(sc);
    let ticks = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let mut session = match Session::new(sc) {
        Ok(s) => s,
        Err(e) => return summary.finish(Some(e)),
    };
    let mut stopped = None;
    for k in 0..ticks {
        let sampled = match session.read() {
            Ok(s) => s,
            Err(e) => {
                stopped = Some(e);
                break;
            }
        };
        let t0 = now_ns();
        let out = session.update(&sampled);
        let ns = now_ns().saturating_sub(t0);
        let tick = match out.and_then(|o| session.write(&sampled, &o)) {
            Ok(t) => t,
            Err(e) => {
                stopped = Some(e);
                break;
            }
        };
        summary.add(&tick, ns);
        sink(&tick);
        if k % 1024 == 0 {
            progress(k);
        }
    }
    summary.finish(stopped)
}
