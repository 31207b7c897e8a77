//! `bench-servo`: the servo loop's period jitter and overruns with N sessions at each rate, on
//! one or more servo threads, beside a naive relative-sleep loop, and the most sessions the
//! threads step within budget.

use super::{ensure_usage, Error};

#[derive(clap::Args)]
pub struct Args {
    /// Servo rates (Hz), comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1000,10000", value_name = "HZ,…")]
    pub rates: Vec<f64>,
    /// Sessions stepped per measurement, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "1,16,64,256", value_name = "N,…")]
    pub sessions: Vec<usize>,
    /// Seconds per measurement.
    #[arg(long, default_value_t = 3.0)]
    pub seconds: f64,
    /// Servo threads the sessions are dealt round, comma-separated to compare (`1,2`: does a
    /// second thread double what the loop holds?).
    #[arg(long, value_delimiter = ',', default_value = "1", value_name = "N,…")]
    pub servo_threads: Vec<usize>,
    /// Also search for the most sessions without overruns at each rate.
    #[arg(long)]
    pub find_max: bool,
    #[arg(long)]
    pub realtime: bool,
    /// Spin this many µs before each deadline (as `serve --spin-us`); 0 sleeps.
    #[arg(long, default_value_t = 0.0)]
    pub spin_us: f64,
    /// How the loop sends each session's sample, comma-separated to compare: `none` (the loop
    /// alone), `each` (sealed and sent at once, as the server does), `batch` (one `sendmmsg`
    /// per 5 µs of ticks), `tick` (one `sendmmsg` per 16 samples, the rest at the tick's end);
    /// the samples go to a loopback socket a thread drains (which may miss some on a busy
    /// machine: its socket's buffer then overflows)
    #[arg(long, value_delimiter = ',', default_value = "none", value_name = "MODE,…", value_parser = send_mode)]
    pub send: Vec<(&'static str, teleop_server::serve::bench::Send)>,
}

fn send_mode(s: &str) -> Result<(&'static str, teleop_server::serve::bench::Send), String> {
    use teleop_server::serve::bench::Send;
    Ok(match s {
        "none" => ("none", Send::None),
        "each" => ("each", Send::Loopback { max_queued_ns: 0 }),
        "batch" => ("batch", Send::Loopback { max_queued_ns: 5_000 }),
        "tick" => ("tick", Send::Loopback { max_queued_ns: u64::MAX }),
        other => return Err(format!("{other:?}: one of none, each, batch, tick")),
    })
}

/// The scenario every benchmarked session runs: the built-in `umif-assist` (never a file of
/// that name in the working directory).
pub fn bench_scenario() -> anyhow::Result<teleop_core::sim::Scenario> {
    let text = teleop_core::sim::scenario::builtin("umif-assist")
        .ok_or_else(|| anyhow::anyhow!("no built-in scenario umif-assist to benchmark"))?;
    Ok(teleop_core::sim::Scenario::from_toml(text)?)
}

/// `--spin-us` checked against the period it must fit in.
pub fn spin_ns(spin_us: f64, rate: f64) -> Result<u64, Error> {
    ensure_usage(spin_us >= 0.0 && spin_us * 1e-6 * rate <= 1.0, || {
        format!("--spin-us must be in [0, one period = {:.0} µs]", 1e6 / rate)
    })?;
    Ok((spin_us * 1e3).round() as u64)
}

pub fn run(a: Args) -> Result<(), Error> {
    use teleop_server::serve::bench;
    let Args { rates, sessions, seconds, servo_threads, find_max, realtime, spin_us, send } = a;
    let max_threads = teleop_server::serve::MAX_SERVO_THREADS;
    ensure_usage(
        seconds > 0.0
            && seconds <= 600.0
            && rates.iter().all(|r| (10.0..=100_000.0).contains(r))
            && sessions.iter().all(|&n| n > 0 && n <= 4096)
            && servo_threads.iter().all(|&t| (1..=max_threads).contains(&t)),
        || {
            format!("--seconds in (0, 600], --rates in [10, 100000] Hz, --sessions in 1..=4096, --servo-threads in 1..={max_threads}")
        },
    )?;
    let sc = bench_scenario()?;
    let us = |ns: u64| ns as f64 / 1e3;
    println!("| loop | sends | rate (Hz) | servo threads | sessions | ticks | overruns | wake-up late p50 / p99 / p99.9 / max (µs) | work per tick p50 / p99 (µs) | samples received |");
    println!("|---|---|---:|---:|---:|---:|---:|---|---|---:|");
    for &rate in &rates {
        let (late, perr) = bench::naive_sleep_loop(rate, seconds);
        println!(
            "| naive sleep (baseline) | — | {rate} | — | 0 | {} | — | drift: {:.1} / {:.1} / {:.1} / {:.1}; period error p50 {:.1}, p99 {:.1}, max {:.1} | — | — |",
            late.count(),
            us(late.quantile(0.5)),
            us(late.quantile(0.99)),
            us(late.quantile(0.999)),
            us(late.max()),
            us(perr.quantile(0.5)),
            us(perr.quantile(0.99)),
            us(perr.max())
        );
        let spin = spin_ns(spin_us, rate)?;
        let run = |threads: usize, n: usize, seconds: f64, send: bench::Send| bench::Run {
            threads,
            realtime,
            spin_ns: spin,
            send,
            ..bench::Run::new(rate, n, seconds)
        };
        for &threads in &servo_threads {
            for &n in &sessions {
                for &(mode, how) in &send {
                    let b = bench::servo(&sc, &run(threads, n, seconds, how));
                    println!(
                        "| servo (absolute deadlines) | {mode} | {rate} | {threads} | {n} | {} | {} | {} | {} |",
                        b.ticks,
                        b.overruns,
                        timing_cells(&b.wake_late, &b.compute),
                        b.received
                    );
                }
            }
        }
        let (mode, how) = send.first().copied().unwrap_or(("none", bench::Send::None));
        if find_max {
            let mut most = Vec::new();
            for &threads in &servo_threads {
                let lo = most_within_budget(|n| bench::servo(&sc, &run(threads, n, seconds.min(2.0), how)), rate);
                let at = bench::servo(&sc, &run(threads, lo.max(1), seconds, how));
                println!(
                    "| most sessions with p99 work ≤ 90 % of the period | {mode} | {rate} | {threads} | {lo} | {} | {} ({:.2} %) | {} | {} |",
                    at.ticks,
                    at.overruns,
                    100.0 * at.overruns as f64 / at.ticks.max(1) as f64,
                    timing_cells(&at.wake_late, &at.compute),
                    at.received
                );
                most.push((threads, lo));
            }
            if let Some(&(one, base)) = most.first() {
                // The baseline: the same sessions ticked flat out on as many threads, which
                // is what the machine itself gives a second thread.
                // With one session a thread (in its own core's caches) and with as many as one
                // thread held.
                let flat = |threads: usize, each: usize| bench::flat_out_ticks_per_s(&sc, threads, each, 2.0);
                let each = (base / one).max(1);
                let (small_one, many_one) = (flat(one, 1), flat(one, each));
                for &(threads, n) in &most[1..] {
                    println!(
                        "| scaling: {threads} servo threads hold {:.2}× what {one} holds; {threads} threads ticking sessions flat out (the machine's ceiling) do {:.2}× with one session each, {:.2}× with {each} each | {mode} | {rate} | {threads} | {n} | | | | | |",
                        n as f64 / base.max(1) as f64,
                        flat(threads, 1) / small_one,
                        flat(threads, each) / many_one
                    );
                }
            }
        }
    }
    Ok(())
}

/// The most sessions whose run keeps "the work of 99 % of the ticks within 90 % of the period":
/// doubling, then bisection to within 5 %. Overruns are not the criterion: on a shared machine
/// the host stalls a thread for milliseconds now and then, whatever it runs, so even one session
/// overruns a few ticks; they are reported at the count found. With several threads, the 99th
/// percentile is over all their ticks.
fn most_within_budget(measure: impl Fn(usize) -> teleop_server::serve::bench::ServoBench, rate: f64) -> usize {
    let budget = 0.9e9 / rate;
    let fits = |n: usize| measure(n).compute.quantile(0.99) as f64 <= budget;
    let (mut lo, mut hi) = (0usize, 1usize);
    while hi <= 65536 && fits(hi) {
        lo = hi;
        hi *= 2;
    }
    while hi - lo > 1 && hi - lo > lo / 20 {
        let mid = (lo + hi) / 2;
        if fits(mid) {
            lo = mid
        } else {
            hi = mid
        }
    }
    lo
}

/// A jitter table's last two cells: wake-up lateness p50 / p99 / p99.9 / max and work per tick
/// p50 / p99, in µs.
pub fn timing_cells(late: &teleop_core::metrics::Histogram, work: &teleop_core::metrics::Histogram) -> String {
    let us = |ns: u64| ns as f64 / 1e3;
    format!(
        "{:.1} / {:.1} / {:.1} / {:.1} | {:.1} / {:.1}",
        us(late.quantile(0.5)),
        us(late.quantile(0.99)),
        us(late.quantile(0.999)),
        us(late.max()),
        us(work.quantile(0.5)),
        us(work.quantile(0.99))
    )
}
