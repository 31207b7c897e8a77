//! The send thread: woken after every servo tick, it takes each session's outputs from its
//! outbox, records them, tells the events they imply, offers teleoperation ticks to the ROS 2
//! bridge and sends every observer its sample under its own key, and the master (or the
//! supervisor) its sample when the servo thread has handed that over (`servo_net::SendPolicy`).

use super::registry::{SessionRecorder, Stream};
use super::samples::{server_sample, server_sample3, task_sample};
use super::server::State;
use super::servo::OutTick;
use std::sync::atomic::Ordering;
use std::time::Duration;
use teleop_core::events::{self, Flags};
use teleop_protocol::{SERVER_LEN, TASK_LEN};

/// An event seen in the ticks: the tick, its name, its detail.
pub type Seen = (u64, &'static str, String);

pub fn run(st: &State) {
    let mut buf = [0u8; SERVER_LEN];
    let mut task_buf = [0u8; TASK_LEN];
    let mut seen: Vec<(u64, Seen)> = Vec::new();
    let mut failed: Vec<u64> = Vec::new();
    let mut over_budget: Vec<(u64, u64)> = Vec::new();
    while !st.shared.stop.load(Ordering::Relaxed) {
        std::thread::park_timeout(Duration::from_millis(5));
        {
            let mut registry = st.registry.lock().expect("registry lock");
            let mut ros2 = st.ros2.lock().expect("ros2 lock");
            ros2.kick();
            for (&id, s) in registry.iter_mut() {
                let slot = &st.shared.slots[s.slot];
                if slot.failed.swap(false, Ordering::Relaxed) {
                    s.failed = true;
                    failed.push(id);
                }
                match slot.over_budget_ns.swap(0, Ordering::Acquire) {
                    0 => {}
                    took => {
                        s.failed = true;
                        over_budget.push((id, took));
                    }
                }
                while let Some(out) = slot.outbox.pop() {
                    let mut events = Vec::new();
                    record_and_tell(id, s, &out.tick, &mut events);
                    seen.extend(events.into_iter().map(|e| (id, e)));
                    if let OutTick::Teleop(t) = &out.tick {
                        ros2.offer(id, t, out.servo_ns);
                    }
                    // One encoding per receiver (each has its own key).
                    let mut send = |key: &teleop_protocol::SessionKey, seq: u64, to| -> bool {
                        let send_time_ns = st.clock_ns();
                        let bytes: &[u8] = match &out.tick {
                            OutTick::Teleop(t) => {
                                server_sample(id, seq, send_time_ns, s.dim, t, &out).encode(key, &mut buf);
                                &buf
                            }
                            OutTick::Teleop3(t) => {
                                server_sample3(id, seq, send_time_ns, t, &out).encode(key, &mut buf);
                                &buf
                            }
                            OutTick::Task { tick, state, .. } => {
                                task_sample(id, seq, send_time_ns, &tick.frame(), *state).encode(key, &mut task_buf);
                                &task_buf
                            }
                        };
                        st.udp.send_to(bytes, to).is_ok()
                    };
                    // Numbered by the servo thread, for every receiver alike: an observer's sample
                    // is the master's, under its own key.
                    if out.seq == 0 {
                        continue;
                    }
                    // The master's (or supervisor's), unless the servo thread has sent it.
                    if let (false, Some(peer)) = (out.sent, s.peer) {
                        if send(&s.key, out.seq, peer) {
                            st.counters.sent.fetch_add(1, Ordering::Relaxed);
                            slot.sent.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                    for o in &s.observers {
                        if send(&o.key, out.seq, o.addr) {
                            st.counters.observed.fetch_add(1, Ordering::Relaxed);
                        }
                    }
                }
                if let Some(t) = &mut s.ticks {
                    t.notify();
                }
            }
        }
        if !seen.is_empty() || !failed.is_empty() || !over_budget.is_empty() {
            st.with_plane(|p| {
                for (id, (k, what, detail)) in seen.drain(..) {
                    p.stream_event(id, k, what, detail);
                }
                for id in failed.drain(..) {
                    p.failed(id);
                }
                for (id, took) in over_budget.drain(..) {
                    p.over_budget(id, took);
                }
            });
        }
    }
}

/// Records a tick's output and collects the events it implies (recorded here, in tick order):
/// the part of sending that also runs for the outputs still queued when a session ends.
pub fn record_and_tell(id: u64, s: &mut Stream, out: &OutTick, seen: &mut Vec<Seen>) {
    let mut tell = |s: &mut Stream, k: u64, what: &'static str, detail: &str| {
        let event = crate::record::Event { tick: k, what: what.to_string(), detail: detail.to_string() };
        s.recorder.send_event(event);
        if let Some((feed, _)) = &s.live {
            feed.event(id, k, what, detail);
        }
        seen.push((k, what, detail.to_string()));
    };
    match out {
        OutTick::Teleop(t) => {
            if let SessionRecorder::Teleop(rec, summary) = &mut s.recorder {
                let tick = t.to_tick();
                summary.add(&tick, 0);
                rec.send(tick);
            }
            if let Some((feed, super::live::Drawing::Teleop(scene))) = &s.live {
                feed.offer(id, t.k, || t.to_tick(), scene);
            }
            if let Some(p) = &mut s.ticks {
                p.send(id, t, &s.claims);
            }
            let flags = Flags::of(t);
            for (what, detail) in events::changes(s.flags, flags) {
                tell(s, t.k, what, detail);
            }
            (s.flags, s.last_k, s.last_e12) = (flags, t.k, Some([t.e12[0], t.e12[1], 0.0]));
        }
        OutTick::Teleop3(t) => {
            // Recorded and drawn as the served 3-D task is (`/teleop/teleop3`, the task scene).
            let tick = teleop_core::task::TaskTick::Teleop3(t.tick);
            if let SessionRecorder::Task(rec) = &mut s.recorder {
                rec.send(&tick);
            }
            if let Some((feed, super::live::Drawing::Task(scene))) = &s.live {
                feed.offer_task(id, t.tick.k, &tick, scene);
            }
            let flags = t.flags();
            for (what, detail) in events::changes(s.flags, flags) {
                tell(s, t.tick.k, what, detail);
            }
            (s.flags, s.last_k, s.last_e12) = (flags, t.tick.k, Some(t.tick.e12));
        }
        OutTick::Task { tick, advanced, state } => {
            if *advanced {
                if let SessionRecorder::Task(rec) = &mut s.recorder {
                    rec.send(tick);
                }
            }
            let k = tick.frame().k;
            if let (true, Some((feed, super::live::Drawing::Task(scene)))) = (*advanced, &s.live) {
                feed.offer_task(id, k, tick, scene);
            }
            for (what, detail) in events::task_changes(s.task_state, *state) {
                tell(s, k, what, detail);
            }
            (s.task_state, s.last_k) = (*state, k);
        }
    }
}
