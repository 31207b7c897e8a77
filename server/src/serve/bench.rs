//! Measuring the servo loop itself: period jitter with N sessions streaming (a feeder thread
//! plays the network side) on one or more servo threads, against a naive relative-sleep loop
//! as the baseline, and the most sessions the threads step within budget.

use super::clock::{now_ns, sleep_until};
use super::servo::{self, Command, Inbound, Shared};
use nalgebra::Vector2;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use teleop_core::metrics::Histogram;
use teleop_core::remote::{MasterInput, RemoteSession, WatchdogConfig};
use teleop_core::sim::Scenario;

/// What one servo-loop run measured.
pub struct ServoBench {
    pub rate_hz: f64,
    pub sessions: usize,
    pub threads: usize,
    pub ticks: u64,
    pub overruns: u64,
    /// Wake-up lateness past each absolute deadline (ns), all threads.
    pub wake_late: Histogram,
    /// Work per tick (ns), all threads' ticks.
    pub compute: Histogram,
    /// Samples that reached the loopback socket (0 without sends).
    pub received: u64,
}

/// How the benchmarked servo loop sends its sessions' samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Send {
    /// Not at all: the loop alone.
    None,
    /// To a loopback socket a thread drains, a batch sent once its oldest datagram is this old
    /// (ns; 0: each at once, as the server does; `u64::MAX`: all at the end of the tick).
    Loopback { max_queued_ns: u64 },
}

/// Where the benchmark's samples go, drained by a thread of its own while it runs.
struct Drain {
    addr: std::net::SocketAddr,
    received: Arc<std::sync::atomic::AtomicU64>,
    thread: std::thread::JoinHandle<()>,
}

fn drain(stop: Arc<Shared>) -> std::io::Result<Drain> {
    let socket = std::net::UdpSocket::bind("127.0.0.1:0")?;
    socket.set_read_timeout(Some(std::time::Duration::from_millis(20)))?;
    let addr = socket.local_addr()?;
    let received = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let count = received.clone();
    let thread = std::thread::spawn(move || {
        let mut buf = [0u8; 2048];
        while !stop.stop.load(Ordering::Relaxed) {
            if socket.recv(&mut buf).is_ok() {
                count.fetch_add(1, Ordering::Relaxed);
            }
        }
    });
    Ok(Drain { addr, received, thread })
}

/// One servo-loop measurement.
#[derive(Clone, Copy, Debug)]
pub struct Run {
    pub rate_hz: f64,
    pub sessions: usize,
    pub seconds: f64,
    /// Servo threads, the sessions dealt round them in turn (as admission places equal ones).
    pub threads: usize,
    /// SCHED_FIFO, and servo thread i pinned to the i-th CPU allowed.
    pub realtime: bool,
    pub spin_ns: u64,
    pub send: Send,
}

impl Run {
    /// `sessions` at `rate_hz` for `seconds` on one servo thread, sending nothing, no
    /// real-time settings, no spin.
    pub fn new(rate_hz: f64, sessions: usize, seconds: f64) -> Self {
        Self { rate_hz, sessions, seconds, threads: 1, realtime: false, spin_ns: 0, send: Send::None }
    }
}

/// Runs the servo loop as `run` says with `run.sessions` copies of `sc`, each fed a master
/// sample per tick moving round the assist's circle.
pub fn servo(sc: &Scenario, run: &Run) -> ServoBench {
    let Run { rate_hz, sessions, seconds, threads, realtime, spin_ns, send } = *run;
    let mut sc = sc.clone();
    sc.run.rate_hz = rate_hz;
    let shared = Arc::new(Shared { spin_ns, ..Shared::new(sessions, rate_hz, threads) });
    let threads = shared.threads.len();
    let drain = match send {
        Send::None => None,
        Send::Loopback { .. } => Some(drain(shared.clone()).expect("a loopback socket to send to")),
    };
    // Each thread its own socket, as in the server.
    let net = |_| match (send, &drain) {
        (Send::Loopback { max_queued_ns }, Some(_)) => {
            let socket = std::net::UdpSocket::bind("127.0.0.1:0").expect("a loopback socket to send from");
            // Every sample sent here, whatever it costs: that cost is what is measured.
            let always = super::servo_net::SendPolicy::always();
            Some(super::servo_net::Outgoing::new(socket, now_ns(), Default::default(), max_queued_ns, always))
        }
        _ => None,
    };
    for slot in 0..sessions {
        let session = RemoteSession::new(&sc, WatchdogConfig::default_for(rate_hz)).expect("scenario starts");
        let wire = drain.as_ref().map(|d| {
            Box::new(super::servo_net::Wire {
                session: slot as u64 + 1,
                key: teleop_protocol::SessionKey::new(&[7; 32]),
                dim: 2,
                peer: Some(d.addr),
                seq: 0,
            })
        });
        shared.place(slot, slot % threads);
        let mut cmd = Command::Add { slot, session: Box::new(servo::Hosted::Teleop(session)), wire };
        while let Err(back) = shared.push(cmd) {
            cmd = back;
        }
    }
    let cpus = super::clock::allowed_cpus();
    let servos: Vec<_> = (0..threads)
        .map(|thread| {
            let (servo_shared, net) = (shared.clone(), net(thread));
            let cpu = (!cpus.is_empty()).then(|| cpus[thread % cpus.len()]);
            std::thread::spawn(move || {
                if realtime {
                    let _ = super::clock::try_realtime(80, cpu);
                }
                servo::run(servo_shared, thread, net, || {}, || {})
            })
        })
        .collect();
    // The feeder: what the receive thread would do, one sample per session per tick.
    let period = shared.period_ns;
    let start = now_ns();
    let ticks = (seconds * rate_hz) as u64;
    for k in 0..ticks {
        let input = master_input(k, rate_hz);
        for slot in &shared.slots {
            let from = drain.as_ref().map_or(([127, 0, 0, 1], 9).into(), |d| d.addr);
            let _ =
                slot.inbox.force_push(Inbound { input: input.resized(), client_send_ns: 0, server_recv_ns: 0, from });
            while slot.outbox.pop().is_some() {}
        }
        sleep_until(start + (k + 1) * period);
    }
    shared.stop.store(true, Ordering::Relaxed);
    for s in servos {
        s.join().expect("servo thread");
    }
    let received = drain.map_or(0, |d| {
        let _ = d.thread.join();
        d.received.load(Ordering::Relaxed)
    });
    let t = shared.totals();
    ServoBench {
        received,
        rate_hz,
        sessions,
        threads,
        ticks: t.ticks,
        overruns: t.overruns,
        wake_late: t.wake_late,
        compute: t.compute,
    }
}

/// The machine's own ceiling for servo threads: `threads` threads, each ticking its own
/// `sessions` copies of `sc` round and round as fast as it can for `seconds` (no deadlines, no
/// queues, no feeder), the session ticks per second of all of them together. Two cores that
/// are really one (hyperthreads of one core behind a virtual machine's two CPUs) or a host
/// that takes turns shows here as less than twice one thread's figure.
pub fn flat_out_ticks_per_s(sc: &Scenario, threads: usize, sessions: usize, seconds: f64) -> f64 {
    let start = std::sync::Barrier::new(threads);
    let total: u64 = std::thread::scope(|scope| {
        let workers: Vec<_> = (0..threads)
            .map(|_| {
                scope.spawn(|| {
                    let mut all: Vec<RemoteSession> = (0..sessions)
                        .map(|_| {
                            RemoteSession::new(sc, WatchdogConfig::default_for(sc.run.rate_hz))
                                .expect("scenario starts")
                        })
                        .collect();
                    start.wait();
                    let until = now_ns() + (seconds * 1e9) as u64;
                    let mut ticks = 0u64;
                    while now_ns() < until {
                        let input = master_input(ticks / sessions as u64, sc.run.rate_hz);
                        for s in &mut all {
                            let _ = std::hint::black_box(s.tick(Some(input)));
                        }
                        ticks += sessions as u64;
                    }
                    ticks
                })
            })
            .collect();
        workers.into_iter().map(|w| w.join().expect("a worker")).sum()
    });
    total as f64 / seconds
}

/// The baseline: `loop { work; sleep(period) }` with a relative sleep, as naive loops are
/// written. Returns the lateness of each iteration against the ideal schedule k·period (ns) —
/// it drifts by the work and the wake-up latency of every iteration — and the error of each
/// period, |Δt − period| (ns).
pub fn naive_sleep_loop(rate_hz: f64, seconds: f64) -> (Histogram, Histogram) {
    let period = (1e9 / rate_hz) as u64;
    let (mut late, mut period_err) = (Histogram::new(), Histogram::new());
    let start = now_ns();
    let mut prev = start;
    for k in 1..=(seconds * rate_hz) as u64 {
        std::thread::sleep(std::time::Duration::from_nanos(period));
        let now = now_ns();
        late.record(now.saturating_sub(start + k * period));
        period_err.record((now - prev).abs_diff(period));
        prev = now;
    }
    (late, period_err)
}

/// The benchmarks' master: its sample of tick `k` at `rate_hz` (numbered `k + 1`), moving slowly
/// near the `umif-assist` start pose.
pub fn master_input(k: u64, rate_hz: f64) -> MasterInput {
    let x0 = Vector2::new(0.578, -0.1324);
    let a = k as f64 / rate_hz;
    MasterInput {
        seq: k + 1,
        x: x0 + Vector2::new(0.0, 0.01 * a.sin()),
        xd: Vector2::new(0.0, 0.01 * a.cos()),
        f_h: Vector2::zeros(),
        report: Default::default(),
        buttons: Default::default(),
        renders_force: true,
    }
}
