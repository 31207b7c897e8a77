//! `latency`: many clients at once, in threads or spread over worker processes of this binary,
//! and their figures per client and overall.

use super::args::{ClientsArgs, LatencyArgs};
use super::exit::{WorkerFailed, FAILURE};
use super::figures::{mm, percentile, us};
use super::scenario::Teleop;
use anyhow::Context;
use serde::{Deserialize, Serialize};
use std::process::{Command, Stdio};
use teleop_client::{drive, Exchange, SessionLost};
use teleop_core::clock::{ClockEstimator, Quad, Side};

/// One client's raw figures: what a worker hands its parent, so that the parent's overall row
/// pools every client's round trips (percentiles of percentiles would not be percentiles).
#[derive(Debug, Serialize, Deserialize)]
struct ClientRun {
    session: u64,
    sent: u64,
    received: u64,
    lost: u64,
    late: u64,
    /// Per exchange, in arrival order (ns).
    total_rtt_ns: Vec<i64>,
    net_rtt_ns: Vec<i64>,
    /// How long each sample waited in the server for its tick, as the server said (ns).
    wait_ns: Vec<i64>,
    /// The phase lock at the end ("off" without one).
    lock: String,
    e12_tail_m: f64,
    /// Σ‖e₁₂‖² over the tail's samples (m²) and their count, for the pooled RMS.
    e12_tail_sq_m2: f64,
    e12_tail_n: u64,
    /// The client's clock against the server's at the end; `None` without an exchange.
    clock: Option<Clock>,
}

/// A client's clock estimate at the end of its run (ns unless named otherwise).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
struct Clock {
    /// Client − server; each client's clock starts at its join, so only its own row has one.
    offset_ns: f64,
    offset_bound_ns: f64,
    drift_ppm: Option<f64>,
    /// Either way, under the symmetric-path assumption.
    one_way_ns: f64,
    up_jitter_ns: f64,
    down_jitter_ns: f64,
}

impl Clock {
    fn of(exchanges: &[Exchange]) -> Option<Self> {
        let mut c = ClockEstimator::new(Side::Client);
        for e in exchanges {
            let _ = c.feed(Quad { t1: e.t1, t2: e.t2, t3: e.t3, t4: e.t4 });
        }
        c.estimate().map(|e| Self {
            offset_ns: e.offset_ns,
            offset_bound_ns: e.offset_bound_ns,
            drift_ppm: e.drift_ppm,
            one_way_ns: e.up_ns,
            up_jitter_ns: e.up_jitter_ns,
            down_jitter_ns: e.down_jitter_ns,
        })
    }
}

pub fn main(a: &LatencyArgs) -> anyhow::Result<()> {
    let chosen = Teleop::load(&a.clients.scenario)?;
    if a.baseline {
        baseline(chosen.scenario.run.rate_hz, a.clients.duration.min(5.0), usize::from(a.clients.clients), a.json)?;
    }
    let runs = if a.processes > 1 { in_workers(a)? } else { in_threads(&a.clients, &chosen)? };
    let rows: Vec<Row> = runs
        .iter()
        .map(|r| Row::of(format!("{:016x}", r.session), std::slice::from_ref(r)))
        .chain(std::iter::once(Row::of(format!("overall ({} clients)", runs.len()), &runs)))
        .collect();
    if a.json {
        for row in &rows {
            println!("{}", row.json());
        }
    } else {
        println!(
            "| session | sent | received | lost | late | total RTT p50 | p90 | p99 | p99.9 | max (µs) | net RTT p50 | p99 (µs) | wait in server p50 | p99 (µs) | phase lock | uplink p50 (µs) | jitter (µs) | tail ‖e12‖ max (mm) | clock offset (ms) | drift (ppm) | one way, symmetric (µs) | jitter up | down (µs) |"
        );
        println!(
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"
        );
        for row in &rows {
            println!("{}", row.table());
        }
    }
    Ok(())
}

/// A worker: runs its share of the clients and prints their raw figures, one JSON line each.
pub fn worker(a: &ClientsArgs) -> anyhow::Result<()> {
    let chosen = Teleop::load(&a.scenario)?;
    for run in in_threads(a, &chosen)? {
        println!("{}", serde_json::to_string(&run)?);
    }
    Ok(())
}

fn in_threads(a: &ClientsArgs, chosen: &Teleop) -> anyhow::Result<Vec<ClientRun>> {
    std::thread::scope(|s| {
        let clients: Vec<_> = (0..a.clients).map(|_| s.spawn(|| one_client(a, chosen))).collect();
        clients
            .into_iter()
            .map(|c| c.join().unwrap_or_else(|_| Err(anyhow::anyhow!("a client thread panicked"))))
            .collect()
    })
}

fn in_workers(a: &LatencyArgs) -> anyhow::Result<Vec<ClientRun>> {
    let exe = std::env::current_exe().context("cannot find this executable to start client processes")?;
    let (clients, processes) = (a.clients.clients, a.processes);
    let mut workers = Vec::new();
    for p in 0..processes {
        let share = clients / processes + u16::from(p < clients % processes);
        let worker = Command::new(&exe)
            .args(a.clients.worker_args(share))
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("cannot start a client process ({})", exe.display()))?;
        workers.push(worker);
    }
    let mut runs = Vec::new();
    let mut failed = None;
    // Wait for every worker, even after one failed: none is left running.
    for w in workers {
        let out = w.wait_with_output().context("a client process")?;
        if !out.status.success() {
            let code = out.status.code().and_then(|c| u8::try_from(c).ok()).unwrap_or(FAILURE);
            failed.get_or_insert(WorkerFailed { code, status: out.status });
            continue;
        }
        for line in String::from_utf8_lossy(&out.stdout).lines() {
            let run = serde_json::from_str(line).with_context(|| format!("a client process wrote {line:?}"))?;
            runs.push(run);
        }
    }
    match failed {
        Some(f) => Err(f.into()),
        None => Ok(runs),
    }
}

fn one_client(a: &ClientsArgs, chosen: &Teleop) -> anyhow::Result<ClientRun> {
    let mut conn = a.connect.join(&chosen.request)?;
    conn.phase_margin = a.phase.margin();
    let mut master = chosen.master();
    let mut r = drive(&mut conn, &mut master, a.duration)?;
    let server = conn.server;
    let control_failed = |source| SessionLost::Control { server, source };
    // Samples may have kept coming while the server ended or failed the session.
    let events = conn.events().map_err(control_failed)?;
    if let Some(lost) = SessionLost::in_events(server, &events) {
        return Err(lost.into());
    }
    if conn.control_closed() {
        return Err(SessionLost::Closed { server }.into());
    }
    r.received += conn.finish().map_err(control_failed)?;
    Ok(ClientRun {
        session: conn.session,
        sent: r.sent,
        received: r.received,
        lost: conn.down.skipped,
        late: conn.down.late,
        total_rtt_ns: r.exchanges.iter().map(|e| e.total_rtt()).collect(),
        net_rtt_ns: r.exchanges.iter().map(|e| e.network_rtt()).collect(),
        wait_ns: r.exchanges.iter().map(|e| e.wait_ns).collect(),
        lock: r.lock.map_or("off".to_string(), |l| l.state().to_string()),
        e12_tail_m: r.e12_max_tail,
        e12_tail_sq_m2: r.e12_sq_tail,
        e12_tail_n: r.e12_n_tail,
        clock: Clock::of(&r.exchanges),
    })
}

const QUANTILES: [f64; 5] = [0.5, 0.9, 0.99, 0.999, 1.0];

/// One row of the report: a client's, or every client's pooled (ns unless named otherwise).
struct Row {
    session: String,
    clients: usize,
    sent: u64,
    received: u64,
    lost: u64,
    late: u64,
    total: [i64; 5],
    net: [i64; 5],
    wait: [i64; 5],
    /// The clients' phase locks at the end: one's state, or how many of them were locked.
    lock: String,
    /// The mean change of the total RTT from one exchange to the next.
    jitter: f64,
    e12_tail_m: f64,
    /// The RMS of ‖e₁₂‖ over every client's tail samples pooled (m).
    e12_rms_tail_m: f64,
    /// A single client's; the clients' clocks start at their joins, so none is pooled.
    clock: Option<Clock>,
}

impl Row {
    fn of(session: String, runs: &[ClientRun]) -> Self {
        let pooled = |f: fn(&ClientRun) -> &Vec<i64>| {
            let mut all: Vec<i64> = runs.iter().flat_map(|r| f(r).iter().copied()).collect();
            all.sort_unstable();
            QUANTILES.map(|q| percentile(&all, q))
        };
        let (steps, pairs) = runs.iter().fold((0.0, 0usize), |(sum, n), r| {
            let d = r.total_rtt_ns.windows(2).map(|w| (w[1] - w[0]).abs() as f64).sum::<f64>();
            (sum + d, n + r.total_rtt_ns.len().saturating_sub(1))
        });
        Self {
            session,
            clients: runs.len(),
            sent: runs.iter().map(|r| r.sent).sum(),
            received: runs.iter().map(|r| r.received).sum(),
            lost: runs.iter().map(|r| r.lost).sum(),
            late: runs.iter().map(|r| r.late).sum(),
            total: pooled(|r| &r.total_rtt_ns),
            net: pooled(|r| &r.net_rtt_ns),
            wait: pooled(|r| &r.wait_ns),
            lock: match runs {
                [one] => one.lock.clone(),
                _ => format!("{} of {} locked", runs.iter().filter(|r| r.lock == "locked").count(), runs.len()),
            },
            jitter: if pairs > 0 { steps / pairs as f64 } else { 0.0 },
            e12_tail_m: runs.iter().map(|r| r.e12_tail_m).fold(0.0, f64::max),
            e12_rms_tail_m: {
                let (sq, n) = runs.iter().fold((0.0, 0u64), |(sq, n), r| (sq + r.e12_tail_sq_m2, n + r.e12_tail_n));
                if n > 0 {
                    (sq / n as f64).sqrt()
                } else {
                    0.0
                }
            },
            clock: match runs {
                [one] => one.clock,
                _ => None,
            },
        }
    }

    /// The uplink's one-way estimate: half the net RTT (a symmetric path).
    fn uplink_p50(&self) -> f64 {
        self.net[0] as f64 / 2.0
    }

    fn json(&self) -> serde_json::Value {
        let q = |v: [i64; 5]| {
            let us = v.map(|ns| ns as f64 / 1e3);
            serde_json::json!({ "p50": us[0], "p90": us[1], "p99": us[2], "p999": us[3], "max": us[4] })
        };
        serde_json::json!({
            "session": self.session,
            "clients": self.clients,
            "sent": self.sent,
            "received": self.received,
            "lost": self.lost,
            "late": self.late,
            "total_rtt_us": q(self.total),
            "net_rtt_us": q(self.net),
            "wait_in_server_us": q(self.wait),
            "phase_lock": self.lock,
            "uplink_p50_us": self.uplink_p50() / 1e3,
            "jitter_us": self.jitter / 1e3,
            "e12_tail_m": self.e12_tail_m,
            "e12_rms_tail_m": self.e12_rms_tail_m,
            "clock": self.clock.map(|c| serde_json::json!({
                "offset_ms": c.offset_ns / 1e6,
                "offset_bound_us": c.offset_bound_ns / 1e3,
                "drift_ppm": c.drift_ppm,
                "one_way_symmetric_us": c.one_way_ns / 1e3,
                "up_jitter_us": c.up_jitter_ns / 1e3,
                "down_jitter_us": c.down_jitter_ns / 1e3,
            })),
        })
    }

    fn table(&self) -> String {
        let t = self.total.map(us);
        let clock = match self.clock {
            None => "| — | — | — | — | — |".to_string(),
            Some(c) => format!(
                "| {:.3} | {} | {} | {} | {} |",
                c.offset_ns / 1e6,
                c.drift_ppm.map_or("—".to_string(), |d| format!("{d:.1}")),
                us(c.one_way_ns.round() as i64),
                us(c.up_jitter_ns.round() as i64),
                us(c.down_jitter_ns.round() as i64)
            ),
        };
        format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} {clock}",
            self.session,
            self.sent,
            self.received,
            self.lost,
            self.late,
            t[0],
            t[1],
            t[2],
            t[3],
            t[4],
            us(self.net[0]),
            us(self.net[2]),
            us(self.wait[0]),
            us(self.wait[2]),
            self.lock,
            us(self.uplink_p50().round() as i64),
            us(self.jitter.round() as i64),
            mm(self.e12_tail_m)
        )
    }
}

/// Round trips of a bare UDP echo on loopback at the clients' rate, with as many clients at
/// once (each a thread of this process, one echo thread answering them all): the floor any
/// server path is compared with, on the same CPUs under the same load of client wake-ups.
fn baseline(rate_hz: f64, seconds: f64, clients: usize, json: bool) -> anyhow::Result<()> {
    let rtts = bare_echo(rate_hz, seconds, clients).context("the bare UDP echo baseline")?;
    let p = QUANTILES.map(|q| percentile(&rtts, q));
    if json {
        let us = p.map(|ns| ns as f64 / 1e3);
        let line = serde_json::json!({
            "baseline": "bare UDP echo on loopback",
            "clients": clients,
            "round_trips": rtts.len(),
            "rtt_us": { "p50": us[0], "p90": us[1], "p99": us[2], "p999": us[3], "max": us[4] },
        });
        println!("{line}");
    } else {
        println!(
            "baseline: bare UDP echo on loopback, {clients} client{} at once, {} round trips: p50 {} µs, p90 {}, p99 {}, p99.9 {}, max {}",
            if clients == 1 { "" } else { "s" },
            rtts.len(),
            us(p[0]),
            us(p[1]),
            us(p[2]),
            us(p[3]),
            us(p[4])
        );
    }
    Ok(())
}

fn bare_echo(rate_hz: f64, seconds: f64, clients: usize) -> std::io::Result<Vec<i64>> {
    use std::net::UdpSocket;
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::time::{Duration, Instant};
    let echo = UdpSocket::bind("127.0.0.1:0")?;
    let echo_addr = echo.local_addr()?;
    echo.set_read_timeout(Some(Duration::from_millis(200)))?;
    let stop = AtomicBool::new(false);
    std::thread::scope(|s| {
        s.spawn(|| {
            let mut buf = [0u8; 512];
            while !stop.load(Ordering::Relaxed) {
                if let Ok((n, from)) = echo.recv_from(&mut buf) {
                    let _ = echo.send_to(&buf[..n], from);
                }
            }
        });
        let one = || -> std::io::Result<Vec<i64>> {
            let sock = UdpSocket::bind("127.0.0.1:0")?;
            sock.connect(echo_addr)?;
            let payload = [0u8; teleop_protocol::MASTER_LEN];
            let mut rtts = Vec::with_capacity((seconds * rate_hz) as usize);
            let start = Instant::now();
            for k in 0..(seconds * rate_hz) as u64 {
                let sent = Instant::now();
                sock.send(&payload)?;
                let deadline = start + Duration::from_secs_f64((k + 1) as f64 / rate_hz);
                let wait = deadline.saturating_duration_since(Instant::now()).max(Duration::from_micros(10));
                sock.set_read_timeout(Some(wait))?;
                let mut buf = [0u8; 512];
                if sock.recv(&mut buf).is_ok() {
                    rtts.push(sent.elapsed().as_nanos() as i64);
                }
                if let Some(w) = deadline.checked_duration_since(Instant::now()) {
                    std::thread::sleep(w);
                }
            }
            Ok(rtts)
        };
        let threads: Vec<_> = (0..clients.max(1)).map(|_| s.spawn(one)).collect();
        let measured = threads.into_iter().try_fold(Vec::new(), |mut all, t| {
            all.extend(t.join().unwrap_or_else(|_| Err(std::io::Error::other("an echo client panicked")))?);
            Ok(all)
        });
        stop.store(true, Ordering::Relaxed);
        measured.map(|mut all: Vec<i64>| {
            all.sort_unstable();
            all
        })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(session: u64, total: Vec<i64>, net: Vec<i64>, e12: f64) -> ClientRun {
        let n = total.len() as u64;
        ClientRun {
            session,
            sent: n,
            received: n,
            lost: 1,
            late: 0,
            total_rtt_ns: total,
            net_rtt_ns: net,
            wait_ns: vec![150_000; n as usize],
            lock: "locked".into(),
            e12_tail_m: e12,
            // As if every tail sample had the max: n of them.
            e12_tail_sq_m2: e12 * e12 * n as f64,
            e12_tail_n: n,
            clock: None,
        }
    }

    #[test]
    fn the_overall_row_pools_every_clients_round_trips() {
        let a = run(1, vec![1000, 3000, 1000], vec![100, 300, 100], 2e-4);
        let b = run(2, vec![2000, 2000, 2000, 9000], vec![200, 200, 200, 900], 5e-4);
        let all = [a, b];
        let overall = Row::of("overall".into(), &all);
        assert_eq!((overall.clients, overall.sent, overall.lost), (2, 7, 2));
        // Pooled and sorted: 1000 1000 2000 2000 2000 3000 9000.
        assert_eq!(overall.total, [2000, 9000, 9000, 9000, 9000]);
        assert_eq!(overall.net[0], 200);
        // Steps |Δ|: a 2000, 2000; b 0, 0, 7000 → 11000 over 5 pairs.
        assert_eq!(overall.jitter, 2200.0);
        assert_eq!(overall.e12_tail_m, 5e-4);
        // RMS over all seven tail samples: √((3 · (2e-4)² + 4 · (5e-4)²) / 7) = 4e-4, not a
        // mean of the two clients' RMS (3.5e-4).
        assert!((overall.e12_rms_tail_m - 4e-4).abs() < 1e-15, "{}", overall.e12_rms_tail_m);
        let table = overall.table();
        assert!(table.contains("| 2.0 | 9.0 |") && table.ends_with("| 2.2 | 0.50 | — | — | — | — | — |"), "{table}");
        let json = overall.json();
        assert_eq!(json["total_rtt_us"]["p50"], 2.0);
        assert_eq!(json["e12_tail_m"], 5e-4, "full precision in JSON");
        assert_eq!(json["e12_rms_tail_m"].as_f64(), Some(overall.e12_rms_tail_m));
        assert_eq!(
            (json["wait_in_server_us"]["p50"].as_f64(), json["phase_lock"].as_str()),
            (Some(150.0), Some("2 of 2 locked"))
        );
        assert!(table.contains("| 150.0 | 150.0 | 2 of 2 locked |"), "{table}");
        assert!(json["clock"].is_null(), "each client's clock has its own epoch: none pooled");
    }

    /// A client's row carries its clock: from its exchanges, fed to the estimator as the client
    /// measured them (t₁, t₄ its clock; t₂, t₃ the server's, here 2.5 s ahead of it), over a
    /// path of 100 µs up and 300 µs down: the offset is off by (down − up)/2 = 100 µs.
    #[test]
    fn a_clients_row_carries_its_clock() {
        let exchanges: Vec<Exchange> = (1..=3_000u64)
            .map(|k| {
                let t1 = k * 1_000_000;
                let t2 = t1 + 2_500_000_000 + 100_000;
                Exchange { t1, t2, t3: t2 + 400_000, t4: t1 + 800_000, wait_ns: 150_000 }
            })
            .collect();
        let clock = Clock::of(&exchanges).unwrap();
        assert_eq!(
            (clock.offset_ns, clock.one_way_ns, clock.offset_bound_ns),
            (-2_499_900_000.0, 200_000.0, 200_000.0)
        );
        assert_eq!(clock.drift_ppm, None, "three seconds are too few blocks");
        let mut r = run(3, vec![1000], vec![400_000], 1e-4);
        r.clock = Some(clock);
        let row = Row::of("3".into(), std::slice::from_ref(&r));
        assert!(row.table().ends_with("| 0.10 | -2499.900 | — | 200.0 | 0.0 | 0.0 |"), "{}", row.table());
        assert_eq!(row.json()["clock"]["offset_ms"], -2499.9);
        let back: ClientRun = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back.clock, r.clock);
    }

    #[test]
    fn raw_figures_survive_the_trip_from_a_worker() {
        let r = run(0xdead_beef, vec![996_613, 1_000_001], vec![58_001, 61_999], 4.677_831_157_682_466_5e-4);
        let back: ClientRun = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!((back.session, back.total_rtt_ns, back.net_rtt_ns), (r.session, r.total_rtt_ns, r.net_rtt_ns));
        assert_eq!(back.e12_tail_m, r.e12_tail_m);
        assert_eq!((back.e12_tail_sq_m2, back.e12_tail_n), (r.e12_tail_sq_m2, r.e12_tail_n));
    }
}
