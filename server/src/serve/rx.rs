//! The receive thread: every datagram on the streaming socket is peeked for its session,
//! authenticated under that session's key, checked against its replay window, and the master
//! sample handed to the servo thread through the session's inbox. Everything refused is
//! counted by reason; nothing a datagram says can stall or disturb the servo loop.

use super::server::State;
use super::servo::Inbound;
use nalgebra::{Vector2, Vector3};
use std::sync::atomic::Ordering;
use teleop_core::buttons::Buttons;
use teleop_core::link::PortReport;
use teleop_core::remote::MasterInput;
use teleop_protocol::{DecodeError, MasterSample, SeqVerdict};

pub fn run(st: &State) {
    let mut buf = [0u8; 2048];
    let fd = std::os::fd::AsRawFd::as_raw_fd(&st.udp);
    while !st.shared.stop.load(Ordering::Relaxed) {
        let Ok(arrival) = super::servo_net::receive(fd, &mut buf, super::clock::now_ns) else { continue };
        let (n, from) = (arrival.len, arrival.from);
        // The kernel's arrival stamp: this thread's wake-up is the sample's wait in the server,
        // not the network's share of its round trip.
        let recv_ns = arrival.at_ns.saturating_sub(st.epoch_ns);
        if arrival.woke_after_ns > 0 {
            st.counters.rx_wake.record(arrival.woke_after_ns);
        }
        st.counters.received.fetch_add(1, Ordering::Relaxed);
        let data = &buf[..n];
        let header = match teleop_protocol::stream::peek(data) {
            Ok(h) => h,
            Err(e) => {
                st.counters.drop_reason(e.reason());
                continue;
            }
        };
        let mut registry = st.registry.lock().expect("registry lock");
        let Some(s) = registry.get_mut(&header.session) else {
            drop(registry);
            st.counters.drop_reason("unknown_session");
            continue;
        };
        // A sample of another dimension than its session's is no sample of it: refused before
        // the replay window, which it must not advance.
        let session_dim = s.dim;
        let verdict = MasterSample::decode(data, &s.key)
            .and_then(|m| match m.dim == session_dim {
                true => Ok(m),
                false => Err(DecodeError::WrongDimension { got: m.dim, session: session_dim }),
            })
            .and_then(|m| s.window.accept(m.seq).map(|v| (m, v)));
        let (m, v) = match verdict {
            Ok(mv) => mv,
            Err(e) => {
                s.stats.refused += 1;
                drop(registry);
                let reason: &'static str = match e {
                    DecodeError::BadTag => "bad_tag",
                    other => other.reason(),
                };
                st.counters.drop_reason(reason);
                continue;
            }
        };
        s.peer = Some(from);
        match v {
            SeqVerdict::Late { .. } => {
                // Older than what the law already has: counted, not used; and no longer lost.
                st.counters.late.fetch_add(1, Ordering::Relaxed);
                s.stats.late += 1;
                if s.stats.lost > 0 {
                    s.stats.lost -= 1;
                    st.counters.skipped.fetch_sub(1, Ordering::Relaxed);
                }
                continue;
            }
            SeqVerdict::Newest { skipped } => {
                st.counters.skipped.fetch_add(skipped, Ordering::Relaxed);
                s.stats.lost += skipped;
            }
        }
        st.counters.accepted.fetch_add(1, Ordering::Relaxed);
        s.stats.accepted += 1;
        // Only echoes of this session's own server samples (a master could send any).
        if m.echo_server_send_ns >= s.created_ns {
            if let Some(rtt) = m.echo_server_send_ns.checked_add(m.hold_ns).and_then(|t| recv_ns.checked_sub(t)) {
                s.rtt.record(rtt);
                st.rtt.record(rtt);
            }
        }
        // An echo from before the session is another's exchange, not an impossible one; a
        // missing echo (0) is counted by the estimator as such.
        if m.echo_server_send_ns >= s.created_ns || m.echo_server_send_ns == 0 {
            let _ = s.clock.feed_held(m.echo_server_send_ns, m.send_time_ns, m.hold_ns, recv_ns);
        }
        let input = MasterInput {
            seq: m.seq,
            x: Vector3::new(m.position[0], m.position[1], m.position[2]),
            xd: Vector3::new(m.velocity[0], m.velocity[1], m.velocity[2]),
            f_h: Vector3::new(m.wrench[0], m.wrench[1], m.wrench[2]),
            report: PortReport {
                energy: m.link.energy,
                wave: Vector2::new(m.link.wave[0], m.link.wave[1]),
                ..PortReport::default()
            },
            buttons: Buttons { clutch: m.clutch, deadman: m.deadman },
            renders_force: !m.force_not_rendered,
        };
        let inbound = Inbound { input, client_send_ns: m.send_time_ns, server_recv_ns: recv_ns, from };
        let _ = st.shared.slots[s.slot].inbox.force_push(inbound);
    }
}
