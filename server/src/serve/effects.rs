//! Carrying out what the control plane decided ([`Effect`]s), and telling it what came of
//! each: the one place the sans-IO control plane meets the sockets, the registry, the servo
//! thread and the recordings.

use super::registry::{ObserverOut, Stream};
use super::server::State;
use super::servo::Command;
use std::collections::VecDeque;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use teleop_core::clock::{ClockEstimator, Side};
use teleop_core::control::{Ack, At, Effect, ServoCommand};
use teleop_protocol::control::ServerMsg;
use teleop_protocol::{ReplayWindow, SessionKey};

/// What came of the effects carried out, for callers that asked for something.
#[derive(Debug, Default)]
pub struct Outcome {
    /// Admissions, by session: started, or why not.
    admissions: Vec<(u64, Result<(), String>)>,
    /// Answers to requests ([`teleop_core::control::ControlPlane::reconfigure_request`]).
    answers: Vec<(u64, Result<u64, String>)>,
}

impl Outcome {
    pub fn admission(&self, id: u64) -> Option<Result<(), String>> {
        self.admissions.iter().find(|(s, _)| *s == id).map(|(_, r)| r.clone())
    }

    pub fn answer(&self, request: u64) -> Option<Result<u64, String>> {
        self.answers.iter().find(|(r, _)| *r == request).map(|(_, a)| a.clone())
    }
}

/// Carries out `effects` in order, and everything the control plane decides on hearing how
/// they went — each reaction before the effects after the one it answers, so that what a
/// request causes comes out before what the next request causes.
pub fn execute(st: &State, effects: Vec<Effect>) -> Outcome {
    let mut work: VecDeque<Effect> = effects.into();
    let mut out = Outcome::default();
    while let Some(e) = work.pop_front() {
        for m in step(st, e, &mut out, None).into_iter().rev() {
            work.push_front(m);
        }
    }
    out
}

/// Carries out one effect; what the control plane decided next. `ending` is the stream of a
/// session being ended, already out of the registry: its events are recorded there.
pub(super) fn step(st: &State, e: Effect, out: &mut Outcome, ending: Option<(u64, &mut Stream)>) -> Vec<Effect> {
    let plane = |f: &mut dyn FnMut(&mut teleop_core::control::ControlPlane)| {
        let mut p = st.plane();
        f(&mut p);
        p.drain()
    };
    match e {
        Effect::Send { conn, msg } => st.outboxes.reply(conn, msg),
        Effect::Close { conn } => st.outboxes.close(conn),
        Effect::Admit(a) => {
            let id = a.session;
            return match super::admission::admit(st, *a) {
                Ok(ready) => {
                    out.admissions.push((id, Ok(())));
                    // `joined` is queued before the servo thread steps the session: no event of
                    // its first ticks can reach the master ahead of it.
                    let (sends, rest): (Vec<_>, Vec<_>) = plane(&mut |p| p.admitted(id, Ok(())))
                        .into_iter()
                        .partition(|e| matches!(e, Effect::Send { .. }));
                    for e in sends {
                        step(st, e, out, None);
                    }
                    super::admission::start(st, ready);
                    rest
                }
                Err(why) => {
                    out.admissions.push((id, Err(why.clone())));
                    plane(&mut |p| p.admitted(id, Err(why.clone())))
                }
            };
        }
        Effect::Rekey { session, key, peer } => {
            let slot = st.registry.lock().expect("registry lock").get_mut(&session).map(|s| {
                (s.key, s.window, s.peer) = (SessionKey::new(&key), ReplayWindow::new(), peer);
                // The new connection's clock starts at its resume: what the estimator holds was
                // another clock's, and its drift blocks would read the jump as a rate.
                s.clock = ClockEstimator::new(Side::Server);
                (s.slot, s.dim)
            });
            // The servo thread seals and sends the session's samples itself: it needs the new
            // key and address too, or the resumed master hears nothing it can open.
            if let Some((slot, dim)) = slot {
                let wire = super::servo_net::Wire { session, key: SessionKey::new(&key), dim, peer, seq: 0 };
                super::admission::push(st, Command::Rekey { slot, wire: Box::new(wire) });
            }
            tracing::info!(session = %hex(session), "resumed under a fresh key");
        }
        Effect::AddObserver { session, observer, key, addr } => {
            if let Some(s) = st.registry.lock().expect("registry lock").get_mut(&session) {
                s.observers.push(ObserverOut { id: observer, key: SessionKey::new(&key), addr });
            }
        }
        Effect::RemoveObserver { session, observer } => {
            if let Some(s) = st.registry.lock().expect("registry lock").get_mut(&session) {
                s.observers.retain(|o| o.id != observer);
            }
        }
        Effect::Servo { ticket, slot, command, .. } => {
            // (A reconfiguration that applied is logged as its `reconfigured` event.)
            let ack = servo_command(st, slot, ticket, command);
            return plane(&mut |p| p.acked(ticket, ack));
        }
        Effect::End { session, slot } => return super::admission::end(st, session, slot, out),
        Effect::Event { session, at, what, detail, conns, record } => {
            let record_in = |s: &mut Stream| {
                let tick = match at {
                    At::Tick(k) => k,
                    At::Next => s.last_k + 1,
                };
                if record {
                    let event = crate::record::Event { tick, what: what.to_string(), detail: detail.clone() };
                    s.recorder.send_event(event);
                    // The live views get what the recording gets (the stream side's own events
                    // reach them where it records them).
                    if let Some((feed, _)) = &s.live {
                        feed.event(session, tick, what, &detail);
                    }
                }
                tick
            };
            let tick = match ending {
                Some((id, s)) if id == session => record_in(s),
                // A stream already gone (the session ended meanwhile) records nothing; a tick
                // named stays the tick.
                _ => st.registry.lock().expect("registry lock").get_mut(&session).map_or(
                    match at {
                        At::Tick(k) => k,
                        At::Next => 0,
                    },
                    record_in,
                ),
            };
            if what == teleop_core::events::ENDED {
                // (The end is logged with the session's counters.)
            } else if detail.is_empty() {
                tracing::info!(session = %hex(session), tick, event = what, "{what}");
            } else {
                tracing::info!(session = %hex(session), tick, event = what, "{what}: {detail}");
            }
            let msg = ServerMsg::Event { what: what.to_string(), tick, detail };
            for conn in conns {
                st.outboxes.event(conn, msg.clone());
            }
        }
        Effect::Answer { request, result } => out.answers.push((request, result)),
        Effect::List { conn, mut sessions, signature } => {
            add_live_figures(st, &mut sessions);
            st.outboxes.reply(conn, ServerMsg::Sessions { sessions, signature });
        }
        Effect::Refused { conn, request, credential_id, reason } => {
            let peer = st.outboxes.peer(conn).map(|p| p.to_string()).unwrap_or_default();
            tracing::warn!(conn, %peer, credential = %credential_id, request, "{request} refused: {reason}");
        }
    }
    Vec::new()
}

/// Fills in what the stream side knows of each listed session: its ticks, its coordination
/// error at its last tick sent, its master's median round trip.
pub(super) fn add_live_figures(st: &State, sessions: &mut [teleop_protocol::control::SessionInfo]) {
    let registry = st.registry.lock().expect("registry lock");
    for info in sessions {
        if let Some(s) = registry.get(&info.session) {
            info.ticks = s.last_k;
            info.e12_m = s.last_e12.map(|[x, y, z]| x.hypot(y).hypot(z));
            info.rtt_p50_us = (s.rtt.count() > 0).then(|| s.rtt.quantile(0.5) as f64 / 1e3);
        }
    }
}

/// Hands the servo thread a command for `slot` and waits (0.5 s and ten ticks at most) for
/// its acknowledgement.
fn servo_command(st: &State, slot: usize, ticket: u64, command: ServoCommand) -> Ack {
    // The servo thread acknowledges through one register per slot: one command at a time per
    // slot (other sessions' commands go on meanwhile).
    let _one = st.servo_commands[slot].lock().unwrap_or_else(|e| e.into_inner());
    let cmd = match command {
        ServoCommand::Retune(law) => Command::Retune { slot, law, ticket },
        ServoCommand::Task(run) => Command::Task { slot, run, ticket },
    };
    if st.shared.push(cmd).is_err() {
        return Ack::Busy;
    }
    let s = &st.shared.slots[slot];
    let give_up = Instant::now() + Duration::from_millis(500) + Duration::from_nanos(10 * st.shared.period_ns);
    while s.retuned.load(Ordering::Acquire) < ticket {
        if Instant::now() > give_up {
            return Ack::TimedOut;
        }
        std::thread::sleep(Duration::from_micros(200));
    }
    match s.retuned_at.load(Ordering::Relaxed) {
        u64::MAX => Ack::Gone,
        at => Ack::At(at),
    }
}

/// A session id as people see it.
pub(super) fn hex(id: u64) -> String {
    format!("{id:016x}")
}
