//! The metrics endpoint: a minimal HTTP/1.0 responder for `GET /metrics` (the Prometheus
//! text format, [`super::prometheus`]), and the snapshot it renders.

use super::prometheus::{LocalSnapshot, SessionSnapshot, Snapshot};
use super::registry::SessionCounters;
use super::server::State;
use std::io::{Read, Write};
use std::net::TcpListener;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};
use teleop_core::clock::{ClockEstimator, Rejected};

/// Every metric at this moment.
pub fn snapshot(st: &State) -> Snapshot {
    let shared = &st.shared;
    let servo = shared.totals();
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
                counters: SessionCounters { sent: load(&slot.sent), ..s.stats },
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
        ticks: servo.ticks,
        overruns: servo.overruns,
        sessions_failed: servo.sessions_failed,
        sessions_over_budget: servo.sessions_over_budget,
        wake_late: servo.wake_late,
        compute: servo.compute,
        servo_threads: shared
            .threads
            .iter()
            .map(|t| super::prometheus::ThreadSnapshot {
                sessions: load(&t.sessions),
                overruns: load(&t.stats.overruns),
                compute: t.stats.compute.snapshot(),
            })
            .collect(),
        received: load(&c.received),
        accepted: load(&c.accepted),
        late: load(&c.late),
        skipped: load(&c.skipped),
        sent: load(&c.sent),
        sent_by_servo: servo.sent_here,
        send_failed: load(&c.send_failed),
        rx_wake: c.rx_wake.snapshot(),
        observed: load(&c.observed),
        outbox_dropped: shared.slots.iter().map(|s| load(&s.outbox_dropped)).sum(),
        dropped,
        auth: st.plane().auth_counters(),
        tls_failed: load(&c.tls_failed),
        not_reading: load(&c.not_reading),
        sessions,
    }
}

/// Serves `GET /metrics` (anything else: a 404) until the server stops. One connection at a
/// time, each with 8 KiB and one second to send its request and one second per write to take
/// the answer: a slow or stuck client costs the scraper a second.
/// Scrapes answered at once; a scraper beyond them is told 503 and closed.
const MAX_SCRAPERS: usize = 64;

/// What a request is answered with.
#[derive(Debug, PartialEq, Eq)]
enum Route {
    Metrics,
    Unauthorized,
    NotFound,
}

/// The route of a request's head: `GET /metrics`, with `Authorization: Bearer TOKEN` when the
/// server has a token (compared in constant time).
fn route(req: &[u8], token: Option<&str>) -> Route {
    let text = String::from_utf8_lossy(req);
    let mut lines = text.split("\r\n").flat_map(|l| l.split('\n'));
    let first = lines.next().unwrap_or_default();
    if !(first.starts_with("GET /metrics ") || first.starts_with("GET /metrics?")) {
        return Route::NotFound;
    }
    let Some(token) = token else { return Route::Metrics };
    let given = lines
        .filter_map(|l| l.split_once(':'))
        .find(|(k, _)| k.trim().eq_ignore_ascii_case("authorization"))
        .and_then(|(_, v)| v.trim().strip_prefix("Bearer ").map(str::trim));
    let same = given.is_some_and(|g| {
        g.len() == token.len() && g.bytes().zip(token.bytes()).fold(0u8, |d, (a, b)| d | (a ^ b)) == 0
    });
    if same {
        Route::Metrics
    } else {
        Route::Unauthorized
    }
}

/// Answers scrapers until the server stops, each on a thread of its own (at most
/// [`MAX_SCRAPERS`] at once), so that an idle or slow one does not delay the others.
pub fn serve(st: &std::sync::Arc<State>, listener: &TcpListener) {
    let busy = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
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
        if busy.fetch_add(1, Ordering::AcqRel) >= MAX_SCRAPERS {
            busy.fetch_sub(1, Ordering::AcqRel);
            let _ =
                stream.write_all(b"HTTP/1.0 503 Service Unavailable\r\nContent-Length: 0\r\nConnection: close\r\n\r\n");
            continue;
        }
        let (st, busy) = (st.clone(), busy.clone());
        let spawned = std::thread::Builder::new().name("teleop-scrape".into()).spawn(move || {
            answer(&st, stream);
            busy.fetch_sub(1, Ordering::AcqRel);
        });
        if spawned.is_err() {
            tracing::warn!("cannot start a thread for a metrics scrape");
        }
    }
}

/// Whether a scrape from `peer` gets the per-session series (session ids, their peers'
/// figures): with a token, every scrape that passed it; without one, scrapes from this host
/// only. Everyone else gets the servo loop's and the server's totals.
fn shows_sessions(token: Option<&str>, peer: std::net::IpAddr) -> bool {
    token.is_some() || peer.to_canonical().is_loopback()
}

fn answer(st: &State, mut stream: std::net::TcpStream) {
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
    let token = st.config.metrics_token.as_deref();
    let peer = stream.peer_addr().map(|a| a.ip());
    let (status, body) = match route(&req, token) {
        Route::Metrics => {
            let mut snap = snapshot(st);
            if !peer.is_ok_and(|ip| shows_sessions(token, ip)) {
                snap.sessions.clear();
            }
            ("200 OK", super::prometheus::render(&snap))
        }
        Route::Unauthorized => {
            ("401 Unauthorized", "send Authorization: Bearer <the server's metrics token>\n".to_string())
        }
        Route::NotFound => ("404 Not Found", "only GET /metrics is served here\n".to_string()),
    };
    let head = format!(
        "HTTP/1.0 {status}\r\nContent-Type: text/plain; version=0.0.4; charset=utf-8\r\nContent-Length: {}\r\nConnection: close\r\n\r\n",
        body.len()
    );
    let _ = stream.write_all(head.as_bytes()).and_then(|_| stream.write_all(body.as_bytes()));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scrape_needs_the_token_when_there_is_one() {
        let get = b"GET /metrics HTTP/1.0\r\nHost: x\r\n\r\n";
        assert_eq!(route(get, None), Route::Metrics);
        assert_eq!(route(get, Some("s3cret-token")), Route::Unauthorized);
        let with = |h: &str| format!("GET /metrics HTTP/1.1\r\n{h}\r\n\r\n").into_bytes();
        assert_eq!(route(&with("Authorization: Bearer s3cret-token"), Some("s3cret-token")), Route::Metrics);
        assert_eq!(route(&with("authorization:Bearer s3cret-token "), Some("s3cret-token")), Route::Metrics);
        assert_eq!(route(&with("Authorization: Bearer s3cret-tokex"), Some("s3cret-token")), Route::Unauthorized);
        assert_eq!(route(&with("Authorization: Bearer s3cret"), Some("s3cret-token")), Route::Unauthorized);
        assert_eq!(route(&with("Authorization: Basic czNjcmV0"), Some("s3cret-token")), Route::Unauthorized);
        assert_eq!(route(b"GET /secrets HTTP/1.0\r\n\r\n", Some("t")), Route::NotFound);
        assert_eq!(route(&[0xff; 300], Some("t")), Route::NotFound);
    }

    #[test]
    fn session_ids_go_to_scrapers_with_the_token_or_on_this_host_only() {
        let (here, far): (std::net::IpAddr, std::net::IpAddr) =
            ("127.0.0.1".parse().unwrap(), "10.0.0.9".parse().unwrap());
        assert!(shows_sessions(None, here) && shows_sessions(None, "::1".parse().unwrap()));
        assert!(!shows_sessions(None, far), "without a token, a scraper beyond this host sees totals only");
        assert!(shows_sessions(Some("s3cret-token-16ch"), far), "a scrape that passed the token sees everything");
    }
}
