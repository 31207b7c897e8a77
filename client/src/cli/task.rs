//! `task`: opens, starts and watches a slave-side task session.

use super::args::TaskArgs;
use super::print_events;
use super::scenario::Task;
use std::time::{Duration, Instant};
use teleop_client::{SessionLost, Supervisor};
use teleop_core::events::FINISHED;
use teleop_protocol::control::ServerMsg;
use teleop_protocol::TaskSample;

pub fn main(args: &TaskArgs) -> anyhow::Result<()> {
    let task = Task::load(&args.scenario)?;
    let (id, secret) = (&args.connect.credential.id, &args.connect.credential.secret);
    let mut sup = args.connect.connect_with(|to| Supervisor::join(to, id, secret, task.request.clone()))?;
    sup.lost_after = args.connect.lost_after;
    let server = sup.server;
    let name = task.scenario.name();
    println!("task session {:016x} ({name}) at {} Hz on {server}", sup.session, sup.rate_hz);
    let kind = task.scenario.task();
    command(&mut sup, Action::Start)?;
    let begun = Instant::now();
    let end = args.duration.map(|d| begun + Duration::from_secs_f64(d));
    // The --pause plan: not yet paused, paused since, or done.
    enum Pause {
        Pending,
        Since(Instant),
        Done,
    }
    let mut pause = if args.pause.is_some() { Pause::Pending } else { Pause::Done };
    let mut heard = Instant::now();
    loop {
        let second = Instant::now() + Duration::from_secs(1);
        let mut last = None;
        sup.receive_until(second, |s, _| last = Some(s)).map_err(|source| SessionLost::Stream { server, source })?;
        let events = sup.events().map_err(|source| SessionLost::Control { server, source })?;
        print_events(&events);
        match last {
            Some(s) => {
                heard = Instant::now();
                println!("tick {:6}  {}  {}", s.tick, figures(kind, &s), progress(&s));
            }
            None if heard.elapsed() >= sup.lost_after => {
                return Err(SessionLost::Silent { server, silent: heard.elapsed() }.into());
            }
            None => {}
        }
        // The task's own end is the normal one; any other end is the server's doing.
        if events.iter().any(|e| e.what == FINISHED) {
            break;
        }
        if let Some(lost) = SessionLost::in_events(server, &events) {
            return Err(lost.into());
        }
        if sup.control_closed() {
            return Err(SessionLost::Closed { server }.into());
        }
        if let Some(p) = args.pause {
            match pause {
                Pause::Pending if begun.elapsed().as_secs_f64() >= p.at => {
                    command(&mut sup, Action::Stop)?;
                    pause = Pause::Since(Instant::now());
                }
                Pause::Since(since) if since.elapsed().as_secs_f64() >= p.seconds => {
                    command(&mut sup, Action::StartAgain)?;
                    pause = Pause::Done;
                }
                _ => {}
            }
        }
        if end.is_some_and(|e| Instant::now() >= e) {
            break;
        }
    }
    // Ending is best effort: the task is over for this supervisor either way.
    let _ = sup.finish();
    Ok(())
}

#[derive(Clone, Copy)]
enum Action {
    Start,
    Stop,
    StartAgain,
}

/// Starts or stops the task, saying so; a refusal is printed, a dead server loses the session.
fn command(sup: &mut Supervisor, action: Action) -> Result<(), SessionLost> {
    let (reply, what) = match action {
        Action::Start => (sup.start(), "started"),
        Action::Stop => (sup.stop(), "paused"),
        Action::StartAgain => (sup.start(), "started again"),
    };
    match reply {
        Ok(ServerMsg::TaskAck { tick, .. }) => println!("{what} at task tick {tick}"),
        Ok(ServerMsg::Refused { reason, .. }) => eprintln!("not {what}: {reason}"),
        Ok(other) => eprintln!("not {what}: unexpected answer {other:?}"),
        Err(_) if sup.control_closed() => return Err(SessionLost::Closed { server: sup.server }),
        Err(e) => eprintln!("not {what}: {e}"),
    }
    Ok(())
}

/// What the metrics mean depends on the task (PROTOCOL.md).
fn figures(kind: &str, s: &TaskSample) -> String {
    let m = s.metrics;
    if kind == "continuum-grasp" {
        format!(
            "‖β‖ {:.0} cm²  deepest {:+.2} cm  along {:.0}° ({} touching)  max |e₁| {:.2} cm{}",
            m[0],
            m[1],
            m[2],
            m[3],
            m[4],
            if m[6] > 0.0 { "  stopped" } else { "" }
        )
    } else if kind == "teleop-3d" {
        format!(
            "‖x_s − x_m‖ {:.3} mm  ‖ξ − x_m‖ {:.3} mm  slave tool ({:.3}, {:.3}, {:.3}) m  ‖F_E‖ {:.2} N",
            m[1] * 1e3,
            m[0] * 1e3,
            m[2],
            m[3],
            m[4],
            m[6]
        )
    } else if s.joints == 9 {
        format!("max |e₁| {:.3} cm  ‖u‖ {:.1} psi  ‖f̂‖ {:.2} psi  ‖Ŵ‖ {:.2}", m[0], m[2], m[3], m[4])
    } else {
        format!("‖β‖ {:.4} m²  end effector ({:.3}, {:.3}) m  deepest contact {:+.1} mm", m[0], m[2], m[3], m[6] * 1e3)
    }
}

fn progress(s: &TaskSample) -> &'static str {
    if s.state.finished {
        "finished"
    } else if s.state.completed {
        "grasped"
    } else if s.state.running {
        "running"
    } else {
        "paused"
    }
}
