//! The server's metrics in the Prometheus text exposition format (version 0.0.4), for
//! `serve --metrics ADDR` (`GET /metrics`). Pure: a [`Snapshot`] in, text out; the network
//! shell takes the snapshot and serves it.

use super::registry::SessionCounters;
use std::fmt::Write;
use teleop_core::clock::{Estimate, Rejected};
use teleop_core::metrics::Histogram;

/// One session's figures.
pub struct SessionSnapshot {
    pub id: u64,
    pub counters: SessionCounters,
    /// Server → client → server round trips (ns).
    pub rtt: Histogram,
    /// The client's clock and the delays each way; `None` before the first exchange.
    pub clock: Option<Estimate>,
    /// Exchanges the clock estimator refused, by reason.
    pub clock_rejected: [(Rejected, u64); Rejected::ALL.len()],
    pub observers: usize,
    /// Waiting, in the safe state, for a resume.
    pub orphaned: bool,
    /// The local path, for a session with a device or a driver.
    pub local: Option<LocalSnapshot>,
}

/// A session's shared-memory ports.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LocalSnapshot {
    pub driver_attached: bool,
    pub device_attached: bool,
    /// New, valid values taken from the driver and the device.
    pub driver_fresh: u64,
    pub device_fresh: u64,
    /// Values refused (invalid, stale, or not this session's shape).
    pub refused: u64,
}

/// Everything exported, read at one moment.
pub struct ThreadSnapshot {
    /// Sessions it runs now.
    pub sessions: u64,
    pub overruns: u64,
    /// Work per tick (ns).
    pub compute: Histogram,
}

pub struct Snapshot {
    pub rate_hz: f64,
    pub ticks: u64,
    pub overruns: u64,
    pub sessions_failed: u64,
    pub sessions_over_budget: u64,
    /// Wake-up lateness past each deadline (ns).
    pub wake_late: Histogram,
    /// Work per tick (ns).
    pub compute: Histogram,
    /// Each servo thread's own figures.
    pub servo_threads: Vec<ThreadSnapshot>,
    pub received: u64,
    pub accepted: u64,
    pub late: u64,
    pub skipped: u64,
    pub sent: u64,
    /// Of `sent`, by the servo thread itself (the rest by the send thread).
    pub sent_by_servo: u64,
    /// Datagrams to masters the kernel refused.
    pub send_failed: u64,
    /// From each datagram's arrival (the kernel's stamp) to the receive thread's read (ns).
    pub rx_wake: Histogram,
    pub observed: u64,
    pub outbox_dropped: u64,
    /// Refused datagrams by reason.
    pub dropped: Vec<(&'static str, u64)>,
    /// What came of the credential handshakes.
    pub auth: teleop_core::control::AuthCounters,
    /// Control connections closed by the shell: their TLS failed, their peers did not read.
    pub tls_failed: u64,
    pub not_reading: u64,
    pub sessions: Vec<SessionSnapshot>,
}

const QUANTILES: [f64; 5] = [0.5, 0.9, 0.99, 0.999, 1.0];

fn header(out: &mut String, name: &str, kind: &str, help: &str) {
    let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
}

fn sample(out: &mut String, name: &str, labels: &str, v: impl std::fmt::Display) {
    if labels.is_empty() {
        let _ = writeln!(out, "{name} {v}");
    } else {
        let _ = writeln!(out, "{name}{{{labels}}} {v}");
    }
}

fn counter(out: &mut String, name: &str, help: &str, v: u64) {
    header(out, name, "counter", help);
    sample(out, name, "", v);
}

/// A histogram of nanoseconds as a summary in seconds (quantile 1.0 is the maximum).
fn summary_body(out: &mut String, name: &str, labels: &str, h: &Histogram) {
    let sep = if labels.is_empty() { "" } else { "," };
    for q in QUANTILES {
        let v = if q == 1.0 { h.max() } else { h.quantile(q) };
        sample(out, name, &format!("{labels}{sep}quantile=\"{q}\""), v as f64 * 1e-9);
    }
    sample(out, &format!("{name}_sum"), labels, h.mean() * h.count() as f64 * 1e-9);
    sample(out, &format!("{name}_count"), labels, h.count());
}

pub fn render(s: &Snapshot) -> String {
    let mut o = String::with_capacity(4096 + 1024 * s.sessions.len());
    header(&mut o, "teleop_servo_rate_hz", "gauge", "Servo loop rate.");
    sample(&mut o, "teleop_servo_rate_hz", "", s.rate_hz);
    counter(&mut o, "teleop_servo_ticks_total", "Servo ticks run.", s.ticks);
    counter(&mut o, "teleop_servo_overruns_total", "Ticks whose work ended after the next deadline.", s.overruns);
    counter(
        &mut o,
        "teleop_sessions_failed_total",
        "Sessions stopped by their law (diverged or singular).",
        s.sessions_failed,
    );
    counter(
        &mut o,
        "teleop_sessions_over_budget_total",
        "Sessions ended for taking more of each servo tick than their limit.",
        s.sessions_over_budget,
    );
    header(&mut o, "teleop_servo_wake_late_seconds", "summary", "Servo wake-up lateness past each deadline (jitter).");
    summary_body(&mut o, "teleop_servo_wake_late_seconds", "", &s.wake_late);
    header(&mut o, "teleop_servo_tick_work_seconds", "summary", "Work per servo tick, all sessions.");
    summary_body(&mut o, "teleop_servo_tick_work_seconds", "", &s.compute);
    let thread = |i: usize| format!("thread=\"{i}\"");
    header(&mut o, "teleop_servo_thread_sessions", "gauge", "Sessions each servo thread runs.");
    for (i, t) in s.servo_threads.iter().enumerate() {
        sample(&mut o, "teleop_servo_thread_sessions", &thread(i), t.sessions);
    }
    header(
        &mut o,
        "teleop_servo_thread_overruns_total",
        "counter",
        "Each servo thread's ticks whose work ended after the next deadline.",
    );
    for (i, t) in s.servo_threads.iter().enumerate() {
        sample(&mut o, "teleop_servo_thread_overruns_total", &thread(i), t.overruns);
    }
    header(&mut o, "teleop_servo_thread_tick_work_seconds", "summary", "Work per tick of each servo thread.");
    for (i, t) in s.servo_threads.iter().enumerate() {
        summary_body(&mut o, "teleop_servo_thread_tick_work_seconds", &thread(i), &t.compute);
    }
    counter(&mut o, "teleop_datagrams_received_total", "UDP datagrams received.", s.received);
    counter(&mut o, "teleop_master_samples_accepted_total", "Master samples accepted.", s.accepted);
    counter(
        &mut o,
        "teleop_master_samples_late_total",
        "Master samples older than the newest: counted, not used.",
        s.late,
    );
    counter(
        &mut o,
        "teleop_master_samples_lost_total",
        "Master sequence numbers skipped (lost or not yet arrived).",
        s.skipped,
    );
    counter(&mut o, "teleop_server_samples_sent_total", "Server samples sent to masters.", s.sent);
    counter(
        &mut o,
        "teleop_server_samples_sent_by_servo_total",
        "Of those, sent by the servo thread itself right after the session's tick (the rest by the send thread).",
        s.sent_by_servo,
    );
    counter(
        &mut o,
        "teleop_server_samples_send_failed_total",
        "Server samples the kernel refused to send.",
        s.send_failed,
    );
    header(
        &mut o,
        "teleop_rx_wakeup_seconds",
        "summary",
        "From a datagram's arrival (the kernel's stamp) to the receive thread's read of it.",
    );
    summary_body(&mut o, "teleop_rx_wakeup_seconds", "", &s.rx_wake);
    counter(&mut o, "teleop_server_samples_observed_total", "Server samples sent to observers.", s.observed);
    counter(
        &mut o,
        "teleop_outbox_dropped_total",
        "Server samples dropped because the send thread stalled.",
        s.outbox_dropped,
    );
    header(&mut o, "teleop_datagrams_dropped_total", "counter", "Refused datagrams, by reason.");
    for (reason, n) in &s.dropped {
        sample(&mut o, "teleop_datagrams_dropped_total", &format!("reason=\"{reason}\""), n);
    }
    header(&mut o, "teleop_auth_total", "counter", "Credential handshakes, by outcome.");
    let a = &s.auth;
    for (outcome, n) in [
        ("challenged", a.challenged),
        ("accepted", a.accepted),
        ("failed", a.failed),
        ("throttled", a.throttled),
        ("unchallenged", a.unchallenged),
        ("forbidden", a.forbidden),
    ] {
        sample(&mut o, "teleop_auth_total", &format!("outcome=\"{outcome}\""), n);
    }
    header(
        &mut o,
        "teleop_control_connections_closed_total",
        "counter",
        "Control connections the server closed, by reason.",
    );
    for (reason, n) in [
        ("over_cap", a.over_cap),
        ("no_join_in_time", a.timed_out),
        ("tls_failed", s.tls_failed),
        ("not_reading", s.not_reading),
    ] {
        sample(&mut o, "teleop_control_connections_closed_total", &format!("reason=\"{reason}\""), n);
    }
    header(&mut o, "teleop_sessions", "gauge", "Sessions on the server.");
    sample(&mut o, "teleop_sessions", "", s.sessions.len());
    type Field = fn(&SessionCounters) -> u64;
    let per_session: [(&str, &str, Field); 5] = [
        ("teleop_session_accepted_total", "Master samples accepted, per session.", |c| c.accepted),
        ("teleop_session_late_total", "Late master samples, per session.", |c| c.late),
        ("teleop_session_lost_total", "Master samples never received, per session.", |c| c.lost),
        ("teleop_session_refused_total", "Refused datagrams claiming the session.", |c| c.refused),
        ("teleop_session_sent_total", "Server samples sent, per session.", |c| c.sent),
    ];
    for (name, help, get) in per_session {
        header(&mut o, name, "counter", help);
        for ss in &s.sessions {
            sample(&mut o, name, &format!("session=\"{:016x}\"", ss.id), get(&ss.counters));
        }
    }
    header(&mut o, "teleop_session_observers", "gauge", "Observers subscribed, per session.");
    for ss in &s.sessions {
        sample(&mut o, "teleop_session_observers", &format!("session=\"{:016x}\"", ss.id), ss.observers);
    }
    header(&mut o, "teleop_session_orphaned", "gauge", "1 while a session waits, in the safe state, to be resumed.");
    for ss in &s.sessions {
        sample(&mut o, "teleop_session_orphaned", &format!("session=\"{:016x}\"", ss.id), u8::from(ss.orphaned));
    }
    let locals: Vec<(u64, LocalSnapshot)> = s.sessions.iter().filter_map(|ss| ss.local.map(|l| (ss.id, l))).collect();
    if !locals.is_empty() {
        type Get = fn(&LocalSnapshot) -> u64;
        let gauges: [(&str, &str, Get); 2] = [
            ("teleop_local_driver_attached", "1 while the session's arm driver is attached.", |l| {
                u64::from(l.driver_attached)
            }),
            ("teleop_local_device_attached", "1 while the session's local device is attached.", |l| {
                u64::from(l.device_attached)
            }),
        ];
        let counters: [(&str, &str, Get); 3] = [
            ("teleop_local_driver_samples_total", "New, valid arm-driver measurements taken.", |l| l.driver_fresh),
            ("teleop_local_device_samples_total", "New, valid local-device samples taken.", |l| l.device_fresh),
            ("teleop_local_refused_total", "Shared-memory values refused: invalid, stale, or of another shape.", |l| {
                l.refused
            }),
        ];
        for (kind, list) in [("gauge", &gauges[..]), ("counter", &counters[..])] {
            for (name, help, get) in list {
                header(&mut o, name, kind, help);
                for (id, l) in &locals {
                    sample(&mut o, name, &format!("session=\"{id:016x}\""), get(l));
                }
            }
        }
    }
    let rtt = "teleop_session_rtt_seconds";
    header(&mut o, rtt, "summary", "Net RTT, server-measured: server sample sent -> the master sample echoing it received, without the client's hold, per session.");
    for ss in &s.sessions {
        summary_body(&mut o, rtt, &format!("session=\"{:016x}\"", ss.id), &ss.rtt);
    }
    clocks(&mut o, &s.sessions);
    o
}

/// The clock estimator's figures, per session that has had an exchange (seconds unless named).
fn clocks(o: &mut String, sessions: &[SessionSnapshot]) {
    type Get = fn(&Estimate) -> Option<f64>;
    // A division, not a product with 1e-9: whole milliseconds stay exact in the text.
    fn s(ns: f64) -> Option<f64> {
        Some(ns / 1e9)
    }
    let gauges: [(&str, &str, Get); 7] = [
        ("teleop_session_clock_offset_seconds", "Client clock minus server clock: NTP's minimum-delay filter over the last 1024 exchanges, biased by (down - up)/2 on an asymmetric path.", |e| s(e.offset_ns)),
        ("teleop_session_clock_offset_bound_seconds", "Half the round trip of the exchange the offset comes from: the true offset is within this of it, whatever the paths.", |e| s(e.offset_bound_ns)),
        ("teleop_session_clock_drift_ppm", "Client clock rate relative to the server's (ppm, positive: the client's is fast): the offset's slope over up to a minute.", |e| e.drift_ppm),
        ("teleop_session_one_way_up_seconds", "Client -> server delay, a symmetric estimate: half the median net RTT of the last 1024 exchanges (without synchronised clocks only the sum of the two ways is observable).", |e| s(e.up_ns)),
        ("teleop_session_one_way_down_seconds", "Server -> client delay, a symmetric estimate: half the median net RTT of the last 1024 exchanges (without synchronised clocks only the sum of the two ways is observable).", |e| s(e.down_ns)),
        ("teleop_session_up_jitter_seconds", "Client -> server interarrival jitter (RFC 3550), measured: it needs no synchronised clocks.", |e| s(e.up_jitter_ns)),
        ("teleop_session_down_jitter_seconds", "Server -> client interarrival jitter (RFC 3550), measured: it needs no synchronised clocks.", |e| s(e.down_jitter_ns)),
    ];
    let with: Vec<(u64, Estimate)> = sessions.iter().filter_map(|ss| ss.clock.map(|e| (ss.id, e))).collect();
    for (name, help, get) in gauges {
        header(o, name, "gauge", help);
        for (id, e) in &with {
            if let Some(v) = get(e) {
                sample(o, name, &format!("session=\"{id:016x}\""), v);
            }
        }
    }
    type Var = fn(&Estimate) -> teleop_core::clock::Variation;
    let variations: [(&str, &str, Var); 2] = [
        ("teleop_session_up_delay_variation_seconds", "Client -> server delay above its minimum over the last 1024 exchanges (queueing), measured: it needs no synchronised clocks.", |e| e.up_variation),
        ("teleop_session_down_delay_variation_seconds", "Server -> client delay above its minimum over the last 1024 exchanges (queueing), measured: it needs no synchronised clocks.", |e| e.down_variation),
    ];
    for (name, help, get) in variations {
        header(o, name, "gauge", help);
        for (id, e) in &with {
            let v = get(e);
            for (q, ns) in [("0.5", v.p50_ns), ("0.99", v.p99_ns)] {
                sample(o, name, &format!("session=\"{id:016x}\",quantile=\"{q}\""), ns / 1e9);
            }
        }
    }
    let rejected = "teleop_session_clock_rejected_total";
    header(
        o,
        rejected,
        "counter",
        "Exchanges the clock estimator refused as impossible (or without an echo), by reason.",
    );
    for ss in sessions {
        for (why, n) in ss.clock_rejected {
            sample(o, rejected, &format!("session=\"{:016x}\",reason=\"{}\"", ss.id, why.reason()), n);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A client 3.7 s ahead over a path of 30–32 ms up and 10 ms down, as the estimator sees it.
    fn estimate() -> Estimate {
        let mut e = teleop_core::clock::ClockEstimator::new(teleop_core::clock::Side::Server);
        for k in 1..=5_000u64 {
            let t1 = k * 1_000_000;
            let t2 = t1 + 3_700_000_000 + 10_000_000;
            let up = 30_000_000 + k % 3 * 1_000_000;
            e.feed_held(t1, t2 + 500_000, 500_000, t1 + 10_500_000 + up).unwrap();
        }
        e.estimate().unwrap()
    }

    fn snapshot() -> Snapshot {
        let mut h = Histogram::new();
        for v in [1_000u64, 2_000, 3_000, 40_000] {
            h.record(v);
        }
        Snapshot {
            rate_hz: 1000.0,
            ticks: 12,
            overruns: 1,
            sessions_failed: 0,
            sessions_over_budget: 0,
            wake_late: h.clone(),
            compute: Histogram::new(),
            servo_threads: vec![
                ThreadSnapshot { sessions: 1, overruns: 1, compute: h.clone() },
                ThreadSnapshot { sessions: 0, overruns: 0, compute: Histogram::new() },
            ],
            received: 10,
            accepted: 8,
            late: 1,
            skipped: 2,
            sent: 9,
            sent_by_servo: 7,
            send_failed: 0,
            rx_wake: h.clone(),
            observed: 0,
            outbox_dropped: 0,
            dropped: vec![("bad_tag", 3)],
            auth: teleop_core::control::AuthCounters { failed: 4, forbidden: 5, ..Default::default() },
            tls_failed: 2,
            not_reading: 0,
            sessions: vec![SessionSnapshot {
                id: 0xab,
                counters: SessionCounters { accepted: 8, late: 1, lost: 2, refused: 3, sent: 9 },
                rtt: h,
                clock: Some(estimate()),
                clock_rejected: Rejected::ALL.map(|r| (r, u64::from(r == Rejected::NoEcho) * 2)),
                observers: 1,
                orphaned: false,
                local: Some(LocalSnapshot { driver_attached: true, driver_fresh: 7, refused: 1, ..Default::default() }),
            }],
        }
    }

    /// Every sample line is `name{labels} value` with a number for the value, every name has
    /// its HELP and TYPE first, and the figures are the snapshot's.
    #[test]
    fn the_text_is_well_formed_and_carries_the_figures() {
        let text = render(&snapshot());
        let mut typed = std::collections::HashSet::new();
        for line in text.lines() {
            if let Some(rest) = line.strip_prefix("# TYPE ") {
                typed.insert(rest.split(' ').next().unwrap().to_string());
                continue;
            }
            if line.starts_with('#') {
                continue;
            }
            let (name_labels, value) = line.rsplit_once(' ').unwrap();
            assert!(value.parse::<f64>().is_ok(), "{line}");
            let name = name_labels.split('{').next().unwrap();
            let base = name.trim_end_matches("_sum").trim_end_matches("_count");
            assert!(typed.contains(name) || typed.contains(base), "{name} has no TYPE before it");
        }
        assert!(text.contains("teleop_datagrams_dropped_total{reason=\"bad_tag\"} 3\n"));
        assert!(text.contains("teleop_auth_total{outcome=\"failed\"} 4\n"));
        assert!(text.contains("teleop_control_connections_closed_total{reason=\"tls_failed\"} 2\n"));
        assert!(text.contains("teleop_auth_total{outcome=\"forbidden\"} 5\n"));
        assert!(text.contains("teleop_session_lost_total{session=\"00000000000000ab\"} 2\n"));
        assert!(
            text.contains("teleop_session_rtt_seconds{session=\"00000000000000ab\",quantile=\"1\"} 0.00004"),
            "{text}"
        );
        assert!(text.contains("teleop_session_rtt_seconds_count{session=\"00000000000000ab\"} 4\n"));
        assert!(text.contains("teleop_servo_overruns_total 1\n"));
        assert!(text.contains("teleop_servo_thread_sessions{thread=\"0\"} 1\n"));
        assert!(text.contains("teleop_servo_thread_sessions{thread=\"1\"} 0\n"));
        assert!(text.contains("teleop_servo_thread_tick_work_seconds_count{thread=\"0\"} 4\n"), "{text}");
        assert!(text.contains("teleop_local_driver_attached{session=\"00000000000000ab\"} 1\n"));
        assert!(text.contains("teleop_local_refused_total{session=\"00000000000000ab\"} 1\n"));
        // The minimum-delay exchanges (10 ms down, 30 ms up): θ̂ = 3.7 s − (30 − 10)/2 ms.
        assert!(text.contains("teleop_session_clock_offset_seconds{session=\"00000000000000ab\"} 3.69\n"), "{text}");
        assert!(text.contains("teleop_session_clock_drift_ppm{session=\"00000000000000ab\"} 0\n"), "{text}");
        assert!(text.contains(
            "teleop_session_up_delay_variation_seconds{session=\"00000000000000ab\",quantile=\"0.99\"} 0.002\n"
        ));
        assert!(
            text.contains("teleop_session_clock_rejected_total{session=\"00000000000000ab\",reason=\"no_echo\"} 2\n")
        );
    }
}
