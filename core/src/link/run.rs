//! A headless run across a link: the scenario's simulated master (its arm and operator) with
//! the master's half of the compensation, the link's two directions, and the served core
//! ([`RemoteSession`], the code a served session runs on the servo thread) — one deterministic
//! loop, so every delay figure has a command.
//!
//! Each tick k, in the order a served session runs:
//! 1. the master takes the newest server sample that has arrived, renders its force through its
//!    port (held over the tick) and sends its sample (x_m, ẋ_m, F_H and its port's report);
//! 2. the session takes the newest master sample that has arrived and ticks;
//! 3. its force and report go down; both arms move one tick.
//!
//! With no delay this is a served session on a perfect network: the master renders the force
//! of the tick before (the client's loop always does), which the plain headless loop does not.

use super::config::LinkConfig;
use super::energy::PortEnergy;
use super::line::{Line, LineStats, SplitMix};
use super::port::{MasterNow, MasterPort, PortReport};
use crate::remote::{MasterInput, RemoteSession, WatchdogConfig};
use crate::sim::session::{SimError, Tick, RUNAWAY_JOINT_SPEED};
use crate::sim::{Scenario, Summary, SummaryBuilder};
use nalgebra::Vector2;
use serde::Serialize;

/// What a run across a link adds to the summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct LinkSummary {
    pub compensation: String,
    pub up_delay_ms: f64,
    pub down_delay_ms: f64,
    pub up_jitter_ms: f64,
    pub down_jitter_ms: f64,
    pub up_loss: f64,
    pub down_loss: f64,
    /// `converged`, `bounded` or `diverged` (see [`LinkSummary::verdict`]).
    pub verdict: String,
    /// max ‖x_m(t − T_up) − x_s(t)‖ over the tail: the slave against the master as the server
    /// last knew it (how delayed-tracking research judges coordination, Chopra and Spong).
    pub coordination_max_tail: f64,
    /// max ‖x_m(t) − x_s(t)‖ over the tail, at the same instant: at least speed × delay unless
    /// both ends follow a shared target.
    pub same_time_max_tail: f64,
    /// max ‖e₁₁‖ over the tail as the law computed it (m).
    pub e11_max_tail: f64,
    /// The channel's energy E_in(master) + E_in(server) − E_out(master) − E_out(server), J:
    /// its least value over the run (passive: never below 0, the initial energy) and its last.
    pub channel_energy_min: f64,
    pub channel_energy_final: f64,
    pub master_port: PortEnergy,
    pub server_port: PortEnergy,
    /// What the compensation took out of the loop (both ports), J.
    pub dissipated: f64,
    /// What the operator feels: the largest rendered force of the run (N) and the RMS of the
    /// rendered force above ≈8 Hz over the tail (its deviation from a 20 ms low-pass), N.
    pub peak_force: f64,
    pub force_ripple_tail: f64,
    /// Ticks of the tail spent in the safe state, and watchdog trips over the run.
    pub safe_ticks_tail: u64,
    pub watchdog_trips: u64,
    /// Gaps between new master samples the base watchdog timeout would not cover, told apart
    /// (see [`crate::remote::WatchdogConfig`]), and the longest gap (ticks).
    pub delay_spikes: u64,
    pub loss_bursts: u64,
    pub longest_gap: u64,
    pub up: LineStats,
    pub down: LineStats,
}

/// Tail coordination error (m) below which a run across a link counts as converged.
pub const LINK_CONVERGED_TOL: f64 = 0.01;

impl LinkSummary {
    /// `diverged`: stopped early, or most of the tail in the safe state (the session lost its
    /// master); `converged`: tail coordination and ‖e₁₁‖ under [`LINK_CONVERGED_TOL`];
    /// else `bounded`.
    pub fn verdict(&self, completed: bool, tail_ticks: u64) -> &'static str {
        if !completed || self.safe_ticks_tail * 2 > tail_ticks {
            "diverged"
        } else if self.coordination_max_tail < LINK_CONVERGED_TOL && self.e11_max_tail < LINK_CONVERGED_TOL {
            "converged"
        } else {
            "bounded"
        }
    }
}

/// The two directions' seeds, independent streams of the link's one seed.
fn seeds(seed: u64) -> (u64, u64) {
    let mut g = SplitMix::new(seed);
    (g.next_u64(), g.next_u64())
}

/// Runs `sc` across `link` (its slave simulated whatever the scenario names: a headless run has
/// no driver or device), handing every tick to `sink`; `now_ns` times the session's tick.
pub fn run(
    sc: &Scenario,
    link: &LinkConfig,
    mut sink: impl FnMut(&Tick),
    mut progress: impl FnMut(u64),
    mut now_ns: impl FnMut() -> u64,
) -> Summary {
    let mut sc = sc.clone();
    (sc.master.device, sc.master.ros2, sc.slave.driver, sc.slave.ros2) = (None, None, None, None);
    let mut summary = SummaryBuilder::new(&sc);
    let h = 1.0 / sc.run.rate_hz;
    let ticks = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let tail_from = (sc.run.duration - sc.run.tail).max(0.0);
    let up_dir = link.up();
    let down_dir = link.down();
    let mut ls = LinkSummary {
        compensation: link.compensation.name().into(),
        up_delay_ms: up_dir.delay * 1e3,
        down_delay_ms: down_dir.delay * 1e3,
        up_jitter_ms: up_dir.jitter * 1e3,
        down_jitter_ms: down_dir.jitter * 1e3,
        up_loss: up_dir.loss,
        down_loss: down_dir.loss,
        channel_energy_min: 0.0,
        ..Default::default()
    };
    let mut session = match RemoteSession::new(&sc, WatchdogConfig::default_for(sc.run.rate_hz)) {
        Ok(s) => s,
        Err(e) => return finish(summary, ls, Some(e), 0),
    };
    let mut master = teleop_plants::SimMaster::new(sc.master.arm(), sc.master.q0(), sc.operator, sc.run.step_config());
    let mut port = MasterPort::new(link, Some(&sc));
    let (up_seed, down_seed) = seeds(link.seed);
    let mut up: Line<MasterInput> = Line::new(up_dir, h, up_seed).with_outage(link.outage_s);
    let mut down: Line<(Vector2<f64>, PortReport)> = Line::new(down_dir, h, down_seed).with_outage(link.outage_s);
    let (mut force, mut report) = (Vector2::zeros(), PortReport::default());
    let mut low_pass: Option<Vector2<f64>> = None;
    let blend = h / (0.020 + h);
    let (mut ripple_sum, mut tail_ticks) = (0.0, 0u64);
    let mut stopped = None;
    for k in 0..ticks {
        let t = k as f64 * h;
        if let Some((f, r)) = down.receive(k) {
            (force, report) = (f, r);
        }
        let (x, xd, f_h) = master.sample();
        let (x, xd) = (Vector2::from(x), Vector2::from(xd));
        let f_r = port.render(force, &report, &MasterNow { x, xd, f_h: f_h.into() }, h);
        let buttons = sc.buttons.at(t);
        up.send(
            k,
            k + 1,
            MasterInput { seq: k + 1, x, xd, f_h: f_h.into(), report: port.report(), buttons, renders_force: true },
        );
        let input = up.receive(k);
        let t0 = now_ns();
        let out = session.tick(input);
        let ns = now_ns().saturating_sub(t0);
        let out = match out {
            Ok(o) => o,
            Err(e) => {
                stopped = Some(e);
                break;
            }
        };
        down.send(k, k + 1, (Vector2::from(out.force), out.link));
        let tick = out.to_tick();
        summary.add(&tick, ns);
        sink(&tick);

        let (mp, sp) = (port.energy(), out.port_energy);
        let channel = mp.input + sp.input - mp.output - sp.output;
        ls.channel_energy_min = ls.channel_energy_min.min(channel);
        ls.channel_energy_final = channel;
        ls.peak_force = ls.peak_force.max(f_r.norm());
        let lp = low_pass.map_or(f_r, |l| l + (f_r - l) * blend);
        low_pass = Some(lp);
        if t >= tail_from {
            tail_ticks += 1;
            ripple_sum += (f_r - lp).norm_squared();
            if out.safe_state {
                ls.safe_ticks_tail += 1;
            } else {
                let x_s = Vector2::from(out.x_s);
                ls.coordination_max_tail = ls.coordination_max_tail.max((Vector2::from(out.x_m) - x_s).norm());
                ls.same_time_max_tail = ls.same_time_max_tail.max((x - x_s).norm());
                ls.e11_max_tail = ls.e11_max_tail.max(Vector2::from(out.e11).norm());
            }
        }
        if k % 1024 == 0 {
            progress(k);
        }
        if !master.step(f_r.into(), h) || master.state.qd.amax() > RUNAWAY_JOINT_SPEED {
            stopped = Some(SimError::Diverged(t));
            break;
        }
    }
    ls.master_port = port.energy();
    ls.server_port = session.port_energy();
    ls.dissipated = ls.master_port.dissipated + ls.server_port.dissipated;
    let st = session.stats;
    (ls.watchdog_trips, ls.delay_spikes, ls.loss_bursts, ls.longest_gap) =
        (st.watchdog_trips, st.delay_spikes, st.loss_bursts, st.longest_gap);
    ls.force_ripple_tail = if tail_ticks > 0 { (ripple_sum / tail_ticks as f64).sqrt() } else { 0.0 };
    (ls.up, ls.down) = (up.stats, down.stats);
    finish(summary, ls, stopped, tail_ticks)
}

fn finish(summary: SummaryBuilder, mut ls: LinkSummary, stopped: Option<SimError>, tail_ticks: u64) -> Summary {
    let completed = stopped.is_none();
    if !completed {
        (ls.coordination_max_tail, ls.same_time_max_tail, ls.e11_max_tail) =
            (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    }
    ls.verdict = ls.verdict(completed, tail_ticks).into();
    let mut s = summary.finish(stopped);
    s.link = Some(ls);
    s
}
