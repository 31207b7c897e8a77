//! A session's start and end as the shell carries them out, once the control plane has decided
//! them: its recording opened, its stream registered, its core handed to the servo thread; and
//! at the end, taken off the servo thread, its last ticks recorded and told, its recording
//! closed.

use super::effects::{hex, step, Outcome};
use super::local_path::Wanted;
use super::registry::{SessionCounters, SessionRecorder, Stream};
use super::server::State;
use super::servo::{Command, Hosted};
use crate::error::Chain;
use crate::record::RecordError;
use std::sync::atomic::Ordering;
use std::time::Duration;
use teleop_core::catalog::Named;
use teleop_core::clock::{ClockEstimator, Side};
use teleop_core::control::{Admission, Effect};
use teleop_core::events::Flags;
use teleop_core::metrics::Histogram;
use teleop_protocol::{ReplayWindow, SessionKey, TaskState};

/// A session ready for the servo thread: what [`admit`] prepared, for [`start`].
pub struct Ready {
    slot: usize,
    hosted: Box<Hosted>,
    wire: Box<super::servo_net::Wire>,
    tick_limit_ns: u64,
    thread: usize,
}

/// Prepares an admitted session: its recording (if the server records), its local observers'
/// publisher, its ROS 2 gateways and its stream. Only the recording can fail, and does so
/// before anything else started. The servo thread gets it with [`start`], once its `joined` is
/// queued, so that no event of its first ticks reaches the master before it.
pub fn admit(st: &State, a: Admission) -> Result<Ready, String> {
    let id = a.session;
    let recorder =
        open_recorder(st, id, &a.scenario).map_err(|e| format!("cannot record the session: {}", Chain(&e)))?;
    let (ticks, assist, live) = match &a.scenario {
        Named::Teleop(sc) => {
            // The gateways first: DDS discovery announces endpoints one after another, and
            // theirs are what the session waits for (its published topics can come later).
            st.ros2.lock().expect("ros2 lock").gateways(id, sc, st.config.local.as_ref());
            let drawing = || super::live::Drawing::Teleop(std::sync::Arc::new(crate::scene::Scene::new(sc)));
            let live = st.live.as_ref().map(|f| (f.clone(), drawing()));
            (st.local_path.ticks(id), sc.law.assist(), live)
        }
        Named::Task(t) => {
            let drawing = || super::live::Drawing::Task(std::sync::Arc::new(crate::scene::task::TaskScene::new(t)));
            // A 3-D session with a remote master tells its assist's switches as a planar one does.
            let assist = match (t, &*a.hosted) {
                (teleop_core::task::TaskScenario::Teleop3(sc), Hosted::Teleop3(_)) => sc.law.assist(),
                _ => false,
            };
            (None, assist, st.live.as_ref().map(|f| (f.clone(), drawing())))
        }
    };
    let wire = Box::new(super::servo_net::Wire {
        session: id,
        key: SessionKey::new(&a.key),
        dim: a.dim,
        peer: a.peer,
        seq: 0,
    });
    let stream = Stream {
        slot: a.slot,
        key: SessionKey::new(&a.key),
        window: ReplayWindow::new(),
        peer: a.peer,
        dim: a.dim,
        recorder,
        stats: SessionCounters::default(),
        flags: Flags { assist, ..Flags::default() },
        task_state: TaskState::default(),
        last_k: 0,
        last_e12: None,
        rtt: Histogram::new(),
        created_ns: st.clock_ns(),
        clock: ClockEstimator::new(Side::Server),
        observers: Vec::new(),
        ticks,
        claims: a.claims,
        failed: false,
        live,
    };
    st.registry.lock().expect("registry lock").insert(id, stream);
    let peer = a.conn.and_then(|c| st.outboxes.peer(c)).map_or_else(|| "local".to_string(), |p| p.to_string());
    tracing::info!(
        session = %hex(id), credential = %a.credential_id, %peer, scenario = a.scenario.name(), slot = a.slot,
        "session {} joined by {} from {peer}", hex(id), a.credential_id
    );
    Ok(Ready { slot: a.slot, hosted: a.hosted, wire, tick_limit_ns: a.tick_limit_ns, thread: a.thread })
}

/// Hands a prepared session to the servo thread.
pub fn start(st: &State, r: Ready) {
    st.shared.slots[r.slot].tick_limit_ns.store(r.tick_limit_ns, Ordering::Release);
    st.shared.place(r.slot, r.thread);
    push(st, Command::Add { slot: r.slot, session: r.hosted, wire: Some(r.wire) });
}

fn open_recorder(st: &State, id: u64, sc: &Named) -> Result<SessionRecorder, RecordError> {
    let Some(dir) = &st.config.record_dir else { return Ok(SessionRecorder::None) };
    std::fs::create_dir_all(dir).map_err(|source| RecordError::Io {
        what: "cannot create",
        path: dir.clone(),
        source,
    })?;
    let path = dir.join(format!("session-{id:016x}.mcap"));
    Ok(match sc {
        Named::Teleop(sc) => SessionRecorder::Teleop(
            crate::record::RecorderThread::spawn(&path, sc)?,
            teleop_core::sim::SummaryBuilder::new(sc),
        ),
        Named::Task(t) => SessionRecorder::Task(crate::record::task::TaskRecorder::create(&path, t)?),
    })
}

/// Ends a session ([`Effect::End`]): off the servo thread, its last outputs recorded and their
/// events told, then `ended` (recorded too), then its recording closed; what the control
/// plane decided meanwhile is carried out here, before the recording closes.
pub fn end(st: &State, id: u64, slot: usize, out: &mut Outcome) -> Vec<Effect> {
    push(st, Command::Remove { slot });
    // Let the servo thread apply the removal, so that its last outputs are in the outbox and
    // the slot is free for a session on any thread.
    let_go(st, slot);
    let stream = st.registry.lock().expect("registry lock").remove(&id);
    st.ros2.lock().expect("ros2 lock").ended(id);
    let mut seen = Vec::new();
    let effects;
    if let Some(mut s) = stream {
        while let Some(o) = st.shared.slots[slot].outbox.pop() {
            super::tx::record_and_tell(id, &mut s, &o.tick, &mut seen);
        }
        let decided = {
            let mut p = st.plane();
            for (k, what, detail) in seen {
                p.stream_event(id, k, what, detail);
            }
            p.ended(id);
            p.drain()
        };
        // Carried out with the stream in hand, so that `ended` is in the recording.
        let mut rest = Vec::new();
        for e in decided {
            rest.extend(step(st, e, out, Some((id, &mut s))));
        }
        effects = rest;
        let c = SessionCounters { sent: st.shared.slots[slot].sent.load(Ordering::Relaxed), ..s.stats };
        tracing::info!(
            session = %hex(id), accepted = c.accepted, late = c.late, lost = c.lost, refused = c.refused, sent = c.sent,
            "session {} ended: master samples accepted {}, late {}, lost {}, refused {}; server samples sent {}",
            hex(id), c.accepted, c.late, c.lost, c.refused, c.sent
        );
        match s.clock.estimate() {
            Some(e) => tracing::info!(
                session = %hex(id), offset_ms = e.offset_ns / 1e6, offset_bound_ms = e.offset_bound_ns / 1e6,
                drift_ppm = e.drift_ppm, up_ms = e.up_ns / 1e6, down_ms = e.down_ns / 1e6,
                rejected = s.clock.rejected(), "session {} clock (client - server): {e}", hex(id)
            ),
            None => tracing::info!(session = %hex(id), "session {}: no exchange to estimate its clock from", hex(id)),
        }
        st.ended.lock().expect("ended lock").push((id, c));
        let failed = s.failed;
        if let Err(e) = std::mem::replace(&mut s.recorder, SessionRecorder::None).finish(failed) {
            tracing::error!(session = %hex(id), "the recording could not be closed: {}", Chain(&e));
        }
    } else {
        while st.shared.slots[slot].outbox.pop().is_some() {}
        let mut p = st.plane();
        p.ended(id);
        effects = p.drain();
    }
    // The slot is free from `ended` on: what its outbox holds now is the next session's.
    effects
}

/// Waits until no servo thread holds a session in `slot` (three ticks and 5 ms, then up to a
/// second more of a stalled servo thread). Past that, the slot is freed anyway, with a
/// warning: the stalled thread removes the session when it wakes, and until then a next
/// session in the slot on another thread could share the slot's queues with it.
fn let_go(st: &State, slot: usize) {
    std::thread::sleep(Duration::from_nanos(3 * st.shared.period_ns) + Duration::from_millis(5));
    let s = &st.shared.slots[slot];
    let give_up = std::time::Instant::now() + Duration::from_secs(1);
    while s.held_by.load(Ordering::Acquire) != 0 {
        if std::time::Instant::now() > give_up {
            tracing::warn!(
                slot,
                "servo thread {} has not let go of slot {slot} after a second",
                s.held_by.load(Ordering::Relaxed).saturating_sub(1)
            );
            return;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// Hands the servo thread a command that must not be lost (waits for room).
pub(super) fn push(st: &State, mut cmd: Command) {
    while let Err(back) = st.shared.push(cmd) {
        cmd = back;
        std::thread::sleep(Duration::from_millis(1));
    }
}

/// The local ports each running session wants: slot, the slot's generation, what. The
/// generation is read under the control plane's lock, while the session is in its slot and
/// not ending: a port opened for it is refused by the servo thread if the slot has moved on by
/// the time it arrives.
pub fn wanted_ports(st: &State) -> Vec<Wanted> {
    let p = st.plane();
    p.sessions()
        .into_iter()
        .filter(|s| !s.ending)
        .flat_map(|s| {
            let generation = st.shared.slots[s.slot].generation.load(Ordering::Acquire);
            s.claims.into_iter().map(move |claim| Wanted { slot: s.slot, generation, claim })
        })
        .collect()
}
