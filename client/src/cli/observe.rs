//! `observe`: a view of a running session, once a second; with `--at`, a trainer's live
//! changes of its law.

use super::args::ObserveArgs;
use super::figures::mm;
use super::print_events;
use super::run::state_text;
use std::time::{Duration, Instant};
use teleop_client::{Observer, SessionLost};
use teleop_protocol::control::ServerMsg;
use teleop_protocol::ServerSample;

pub fn main(args: &ObserveArgs) -> anyhow::Result<()> {
    let (id, secret) = (&args.connect.credential.id, &args.connect.credential.secret);
    let mut obs = args.connect.connect_with(|to| Observer::<ServerSample>::connect(to, id, secret, args.session))?;
    obs.lost_after = args.connect.lost_after;
    let server = obs.server;
    println!("observing session {:016x} at {} Hz on {server}", args.session, obs.rate_hz);
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(args.duration);
    let mut plan: Vec<_> = args.at.iter().collect();
    plan.sort_by(|a, b| a.at.total_cmp(&b.at));
    let mut plan = plan.into_iter().peekable();
    let mut heard = Instant::now();
    while Instant::now() < end {
        while let Some(r) = plan.next_if(|r| start + Duration::from_secs_f64(r.at) <= Instant::now()) {
            let sets: Vec<&str> = r.sets.iter().map(String::as_str).collect();
            match obs.reconfigure(&sets).map_err(|source| SessionLost::Control { server, source })? {
                ServerMsg::Reconfigured { tick } => println!("reconfigured from tick {tick}: {}", sets.join(" ")),
                ServerMsg::Refused { reason, field: Some(field) } => {
                    eprintln!("reconfiguration refused: {reason} (field {field})")
                }
                ServerMsg::Refused { reason, field: None } => eprintln!("reconfiguration refused: {reason}"),
                other => eprintln!("unexpected answer to a reconfiguration: {other:?}"),
            }
        }
        let (mut n, mut e12_max, mut state) = (0u64, 0.0f64, None);
        // A second, cut short by the next planned change.
        let next = plan.peek().map(|r| start + Duration::from_secs_f64(r.at));
        let second = (Instant::now() + Duration::from_secs(1)).min(end).min(next.unwrap_or(end));
        obs.receive_until(second, |s, _| {
            n += 1;
            // Every component the sample carries (zero past its dimension): a 3-D session's too.
            e12_max = e12_max.max(s.e12.iter().map(|e| e * e).sum::<f64>().sqrt());
            state = Some(s.state);
        })
        .map_err(|source| SessionLost::Stream { server, source })?;
        let events = obs.events().map_err(|source| SessionLost::Control { server, source })?;
        print_events(&events);
        if n > 0 {
            heard = Instant::now();
            println!("{n:5} samples  ‖e12‖ max {} mm  {}", mm(e12_max), state_text(state));
        } else {
            println!("    0 samples");
        }
        match SessionLost::in_events(server, &events) {
            // The session an observer watches ends when its master leaves: the watch is over.
            Some(SessionLost::Ended { tick, .. }) => {
                println!("the session ended at tick {tick}");
                return Ok(());
            }
            Some(lost) => return Err(lost.into()),
            None if obs.control_closed() => return Err(SessionLost::Closed { server }.into()),
            None if heard.elapsed() >= obs.lost_after => {
                return Err(SessionLost::Silent { server, silent: heard.elapsed() }.into())
            }
            None => {}
        }
    }
    Ok(())
}
