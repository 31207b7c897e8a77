//! The metrics endpoint: a minimal HTTP/1.0 responder for `GET /metrics` (the Prometheus
//! text format, [`super::prometheus`]), and the snapshot it renders.

use super::prometheus::{LocalSnapshot, SessionSnapshot, Snapshot};
use super::server::State;
use std::io::{Read, Write};
use std::net::TcpListener;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use teleop_core::clock::{ClockEstimator, Rejected};

/// Every metric at this moment.
pub fn snapshot(st: &State) -> Snapshot {
    let shared = &st.shared;
    let c = &st.counters;
    let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
    let mut dropped: Vec<(&'static str, u64)> =
        c.dropped.lock().expect("counter lock").iter().map(|(k, v)| (*k, *v)).collect();
    dropped.sort();
    let views = st.plane().sessions();
    let registry = st.registry.lock().expect("registry lock");
    let taken: Vec<(SessionSnapshot, ClockEstimator)> = views
        .into_iter()
        .filter_map(|v| {
            let s = registry.get(&v.id)?;
            let slot = &shared.slots[v.slot];
            let snapshot = SessionSnapshot {
                id: v.id,
                counters: s.stats,
                rtt: s.rtt.clone(),
                clock: None,
                clock_rejected: Rejected::ALL.map(|r| (r, s.clock.rejected_for(r))),
                observers: v.observers,
                orphaned: v.orphaned,
                local: (!v.claims.is_empty()).then(|| LocalSnapshot {
                    driver_attached: slot.driver_attached.load(Ordering::Relaxed),
                    device_attached: slot.device_attached.load(Ordering::Relaxed),
                    driver_fresh: load(&slot.driver_fresh),
                    device_fresh: load(&slot.device_fresh),
                    refused: load(&slot.shm_invalid),
                }),
            };
            Some((snapshot, s.clock.clone()))
        })
        .collect();
    drop(registry);
    // Estimated with the registry let go: the receive thread waits for it, and an estimate
    // sorts every session's window.
    let mut sessions: Vec<SessionSnapshot> =
        taken.into_iter().map(|(s, clock)| SessionSnapshot { clock: clock.estimate(), ..s }).collect();
    sessions.sort_by_key(|s| s.id);
    Snapshot {
        rate_hz: st.config.rate_hz,
        ticks: load(&shared.stats.ticks),
        overruns: load(&shared.stats.overruns),
        sessions_failed: load(&shared.stats.sessions_failed),
        wake_late: shared.stats.wake_late.snapshot(),
        compute: shared.stats.compute.snapshot(),
        received: load(&c.received),
        accepted: load(&c.accepted),
        late: load(&c.late),
        skipped: load(&c.skipped),
        sent: load(&c.sent),
        observed: load(&c.observed),
        outbox_dropped: shared.slots.iter().map(|s| load(&s.outbox_dropped)).sum(),
        dropped,
        auth: st.plane().auth_counters(),
        sessions,
    }
}

/// Serves `GET /metrics` (anything else: a 404) until the server stops. One connection at a
/// time, each with 8 KiB and one second to send its request and one second per write to take
/// the answer: a slow or stuck client costs the scraper a second.
pub fn serve(st: &State, listener: &TcpListener) {
    while !st.shared.stop.load(Ordering::Relaxed) {
        let mut stream = match listener.accept() {
            Ok((s, _)) => s,
            Err(_) => {
                std::thread::sleep(Duration::from_millis(20));
                continue;
            }
        };
        let _ = stream.set_nonblocking(false);
        let _ = stream.set_write_timeout(Some(Duration::from_secs(1)));
        let give_up = Instant::now() + Duration::from_secs(1);
        let mut req = Vec::new();
        let mut buf = [0u8; 1024];
        while req.len() < 8192 && !req.windows(4).any(|w| w == b"\r\n\r\n") {
            let left = give_up.saturating_duration_since(Instant::now());
            if left.is_zero() || stream.set_read_timeout(Some(left)).is_err() {
                break;
            }
            match stream.read(&mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => req.extend_from_slice(&buf[..n]),
            }
        }
        let first = req.split(|&b| b == b'\n').next().unwrap_or_default();
        let (status, body) = if first.starts_with(b"GET /metrics ") || first.starts_with(b"GET /metrics?") {
            ("200 OK", super::prometheus::render(&snapshot(st)))
        } else {
            ("404 Not Found", "only GET /metrics is served here\n".to_string())
        };
        let head = format!(
            "HTTP/1.0 {status}\r\nContent-Type: text/plain; version=0.0.4; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
            body.len()
        );
        let _ = stream.write_all(head.as_bytes()).and_then(|_| stream.write_all(body.as_bytes()));
    }
}
