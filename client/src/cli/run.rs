//! `run`: joins a session with a scenario and drives it from a device: the scenario's simulated
//! master (its arm, operator and button script) by default, or the operator's own (`--device`).

use super::args::{Reconfiguration, RunArgs};
use super::figures::{mm, norm, percentile, us};
use super::print_events;
use super::scenario::Teleop;
use anyhow::bail;
use std::time::Duration;
use teleop_client::device::Read;
use teleop_client::{Connection, Exchange, SessionLost};
use teleop_core::clock::{ClockEstimator, Quad, Side};
use teleop_plants::operator::{Hand, Operator};
use teleop_protocol::control::ServerMsg;
use teleop_protocol::stream::SessionState;

pub fn main(args: &RunArgs) -> anyhow::Result<()> {
    if let Some(spatial) = super::scenario::Spatial::load(&args.scenario) {
        return super::run3::main(args, spatial);
    }
    let chosen = Teleop::load(&args.scenario)?;
    let mut conn = args.connect.join_via(&chosen.request, args.stream_via)?;
    conn.phase_margin = args.phase.margin();
    println!(
        "joined session {:016x} at {} Hz on {} ({})",
        conn.session, conn.rate_hz, conn.server, chosen.scenario.name
    );
    if let Some(via) = args.stream_via {
        println!("streaming via {via}");
    }
    if let Some(l) = conn.compensation {
        println!("delay compensation {} (its master half runs here)", format!("{:?}", l.method).to_lowercase());
    }
    // The master half of the session's delay compensation (passes the force through without one).
    let mut port = conn.master_port();
    let mut report = teleop_core::link::PortReport::default();
    let mut device = super::device::open(args, &chosen.scenario, &conn)?;
    println!("device: {}", device.name());
    let simulated = args.device == teleop_client::device::DeviceSpec::Sim;
    let operator = if simulated { chosen.scenario.operator } else { Operator::HandsOff };
    let mut hand: Option<HandTrack> = None;
    let h = 1.0 / conn.rate_hz;
    let ticks = (args.duration * conn.rate_hz) as u64;
    let silent_ticks = (conn.lost_after.as_secs_f64() * conn.rate_hz).ceil() as u64;
    let server = conn.server;
    let stream_failed = |source| SessionLost::Stream { server, source };
    // Every figure's storage is allocated here, before streaming: the loop only fills it.
    let mut total: Vec<i64> = Vec::with_capacity(ticks as usize);
    let mut net: Vec<i64> = Vec::with_capacity(ticks as usize);
    let mut waits: Vec<i64> = Vec::with_capacity(ticks as usize);
    let mut sorted: Vec<i64> = Vec::with_capacity(2 * conn.rate_hz.ceil() as usize + 16);
    let mut clock = ClockEstimator::new(Side::Client);
    let mut plan: Vec<&Reconfiguration> = args.at.iter().collect();
    plan.sort_by(|a, b| a.at.total_cmp(&b.at));
    let mut plan = plan.into_iter().peekable();
    let (mut force, mut last_echo, mut received, mut heard_at) = ([0.0; 2], 0, 0u64, 0u64);
    let (mut last, mut safe, mut sent) = (None, false, 0u64);
    let mut second = Second::default();
    let (mut last_print, mut shown) = (0.0, 0usize);
    let mut pacer = teleop_client::Pacer::new(conn.rate_hz, conn.phase_margin);
    for k in 0..ticks {
        if let Some(r) = plan.next_if(|r| r.at <= k as f64 * h) {
            reconfigure(&mut conn, &r.sets)?;
        }
        // A tick without a new, plausible sample sends nothing: the server holds, then goes to
        // its safe state, as for a lost master.
        if let Read::Fresh(s) = device.read(k as f64 * h) {
            last = Some(s);
            hand.get_or_insert_with(|| HandTrack::new(operator, simulated, s.x)).sample(k as f64 * h, s.x, s.f_h);
            conn.send_sample(&s, device.renders_force(), &port.report()).map_err(stream_failed)?;
            sent += 1;
        }
        let rendered = last.map_or([0.0; 2], |s| {
            let now = teleop_core::link::MasterNow { x: s.x.into(), xd: s.xd.into(), f_h: s.f_h.into() };
            port.render(force.into(), &report, &now, h).into()
        });
        if let Err(e) = device.render(rendered, safe, h) {
            bail!("{e}");
        }
        if let Some(f) = device.indicator() {
            second.unfelt_max = Some(second.unfelt_max.unwrap_or(0.0).max(f));
        }
        // Wait for the next tick while receiving, so that every arrival time is exact.
        let deadline = pacer.deadline(k);
        let before = received;
        conn.receive_until(deadline, |s, t4| {
            received += 1;
            force = [s.force[0], s.force[1]];
            report = teleop_client::Connection::server_report(&s);
            // A tick without a new master sample repeats the last echo: no new round trip.
            if s.echo_seq != last_echo {
                last_echo = s.echo_seq;
                pacer.observe(s.wait_ns);
                let e = Exchange {
                    t1: s.echo_send_time_ns,
                    t2: s.recv_time_ns,
                    t3: s.send_time_ns,
                    t4,
                    wait_ns: s.wait_ns.into(),
                };
                total.push(e.total_rtt());
                net.push(e.network_rtt());
                waits.push(e.wait_ns);
                let _ = clock.feed(Quad { t1: e.t1, t2: e.t2, t3: e.t3, t4: e.t4 });
            }
            second.e12_max = second.e12_max.max(norm([s.e12[0], s.e12[1]]));
            second.state = Some(s.state);
            safe = s.state.safe_state;
        })
        .map_err(stream_failed)?;
        if received > before {
            heard_at = k;
        } else if k - heard_at >= silent_ticks {
            let silent = Duration::from_secs_f64((k - heard_at) as f64 * h);
            return Err(SessionLost::Silent { server, silent }.into());
        }
        let t = (k + 1) as f64 * h;
        if t - last_print >= 1.0 {
            check_alive(&mut conn)?;
            let window = |all: &[i64], sorted: &mut Vec<i64>, q: f64| {
                sorted.clear();
                sorted.extend_from_slice(&all[shown.min(all.len())..]);
                sorted.sort_unstable();
                percentile(sorted, q)
            };
            let push = hand.as_mut().map_or(0.0, HandTrack::take_second_max);
            let unfelt =
                second.unfelt_max.map_or(String::new(), |f| format!("  T1 (not felt) max {f:.2} N {}", force_bar(f)));
            if second.state.is_none() {
                println!("t {t:5.1} s  {}", state_text(None));
            } else {
                let (total_p50, total_p99) = (window(&total, &mut sorted, 0.5), percentile(&sorted, 0.99));
                let net_p50 = window(&net, &mut sorted, 0.5);
                println!(
                    "t {t:5.1} s  ‖e12‖ max {} mm  total RTT p50 {} µs p99 {} µs  net RTT p50 {} µs  ‖F_H‖ max {:.2} N  {}{unfelt}",
                    mm(second.e12_max),
                    us(total_p50),
                    us(total_p99),
                    us(net_p50),
                    push,
                    state_text(second.state)
                );
            }
            (second, last_print, shown) = (Second::default(), t, total.len());
        }
    }
    check_alive(&mut conn)?;
    total.sort_unstable();
    net.sort_unstable();
    waits.sort_unstable();
    println!(
        "done: {} master samples sent, {received} server samples received (lost {}, late {}, refused {}); \
         total RTT p50 {} µs p99 {} µs max {} µs; net RTT p50 {} µs p99 {} µs; wait in the server p50 {} µs \
         p99 {} µs; phase lock {}",
        sent,
        conn.down.skipped,
        conn.down.late,
        conn.down.refused,
        us(percentile(&total, 0.5)),
        us(percentile(&total, 0.99)),
        us(percentile(&total, 1.0)),
        us(percentile(&net, 0.5)),
        us(percentile(&net, 0.99)),
        us(percentile(&waits, 0.5)),
        us(percentile(&waits, 0.99)),
        pacer.lock().map_or("off".to_string(), |l| l.state().to_string()),
    );
    match clock.estimate() {
        Some(e) => println!("clock (client - server): {e}; {} exchanges refused", clock.rejected()),
        None => println!("clock: no exchange to estimate it from"),
    }
    match &hand {
        Some(hand) => println!("{}", hand.summary()),
        None => println!("master: the device gave no sample"),
    }
    let d = device.stats();
    if !simulated {
        println!(
            "device stats: {} samples used, {} ticks without one (nothing new {}, invalid {}, implausible {}), {} outages",
            d.fresh.saturating_sub(d.implausible),
            d.withheld,
            d.held,
            d.invalid,
            d.implausible,
            d.outages
        );
    }
    // Leaving is best effort: the session is over for this client either way.
    let _ = conn.leave();
    Ok(())
}

/// What the server samples of the current second showed.
#[derive(Default)]
struct Second {
    e12_max: f64,
    state: Option<SessionState>,
    /// The largest force a device that renders none was sent (N).
    unfelt_max: Option<f64>,
}

/// ‖T₁‖ as a bar of up to 20 cells (one per 0.5 N), for an operator who cannot feel it.
fn force_bar(f: f64) -> String {
    let cells = ((f / 0.5).round() as usize).min(20);
    format!("▕{}{}▏", "█".repeat(cells), " ".repeat(20 - cells))
}

/// The session's state as the server's flags say it.
pub fn state_text(state: Option<SessionState>) -> String {
    match state {
        None => "no server sample this second".into(),
        Some(st) => format!(
            "{}, assist {}{}",
            if st.deadman_released {
                "SAFE STATE (dead-man released)"
            } else if st.safe_state {
                "SAFE STATE"
            } else if st.clutched {
                "CLUTCHED"
            } else {
                "running"
            },
            if st.assist { "on" } else { "off" },
            if st.force_not_rendered { ", no force rendered" } else { "" }
        ),
    }
}

/// Prints the events so far; a session that ended or failed on the server's side, or whose
/// control connection is gone, is lost.
fn check_alive(conn: &mut Connection) -> Result<(), SessionLost> {
    let server = conn.server;
    let events = conn.events().map_err(|source| SessionLost::Control { server, source })?;
    print_events(&events);
    if let Some(lost) = SessionLost::in_events(server, &events) {
        return Err(lost);
    }
    if conn.control_closed() {
        return Err(SessionLost::Closed { server });
    }
    Ok(())
}

fn reconfigure(conn: &mut Connection, sets: &[String]) -> Result<(), SessionLost> {
    let sets: Vec<&str> = sets.iter().map(String::as_str).collect();
    match conn.reconfigure(&sets) {
        Ok(ServerMsg::Reconfigured { tick }) => println!("reconfigured from tick {tick}: {}", sets.join(" ")),
        Ok(ServerMsg::Refused { reason, field }) => match field {
            Some(field) => eprintln!("reconfiguration refused: {reason} (field {field})"),
            None => eprintln!("reconfiguration refused: {reason}"),
        },
        Ok(other) => eprintln!("unexpected answer to a reconfiguration: {other:?}"),
        Err(_) if conn.control_closed() => return Err(SessionLost::Closed { server: conn.server }),
        Err(e) => eprintln!("reconfiguration {} unanswered: {e}", sets.join(" ")),
    }
    Ok(())
}

/// The simulated operator's hand: how far it travelled and how hard it pushed the handle, and
/// how far the handle travelled.
struct HandTrack {
    hand: Option<Hand>,
    simulated: bool,
    at: Option<nalgebra::Vector2<f64>>,
    handle_at: [f64; 2],
    travelled: f64,
    handle_travelled: f64,
    push_max: f64,
    second_max: f64,
}

impl HandTrack {
    fn new(operator: Operator, simulated: bool, handle: [f64; 2]) -> Self {
        let hand = (operator != Operator::HandsOff).then(|| Hand::new(operator, handle.into()));
        let at = hand.and_then(|h| h.target(0.0));
        Self {
            hand,
            simulated,
            at,
            handle_at: handle,
            travelled: 0.0,
            handle_travelled: 0.0,
            push_max: 0.0,
            second_max: 0.0,
        }
    }

    fn sample(&mut self, t: f64, handle: [f64; 2], f_h: [f64; 2]) {
        self.handle_travelled += norm([handle[0] - self.handle_at[0], handle[1] - self.handle_at[1]]);
        self.handle_at = handle;
        if let (Some(now), Some(before)) = (self.hand.and_then(|h| h.target(t)), self.at) {
            self.travelled += (now - before).norm();
            self.at = Some(now);
        }
        let push = norm(f_h);
        self.push_max = self.push_max.max(push);
        self.second_max = self.second_max.max(push);
    }

    fn take_second_max(&mut self) -> f64 {
        std::mem::take(&mut self.second_max)
    }

    fn summary(&self) -> String {
        let handle = format!("master: the handle travelled {} mm", mm(self.handle_travelled));
        match self.hand {
            None if !self.simulated => format!("{handle}; ‖F_H‖ max {:.2} N", self.push_max),
            None => format!("{handle}; no hand on it (hands off)"),
            Some(_) => {
                format!("{handle}; the hand travelled {} mm, ‖F_H‖ max {:.2} N", mm(self.travelled), self.push_max)
            }
        }
    }
}
