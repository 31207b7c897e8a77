//! `bench-shm` (and its hidden peer): round trips over the local path beside bare iceoryx2 and
//! loopback UDP, then servo period jitter with an arm driver and a device attached.

mod exchange;

use super::bench_servo::{bench_scenario, timing_cells};
use super::{ensure_usage, Error};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use teleop_core::sim::Scenario;

#[derive(clap::Args)]
pub struct Args {
    /// Timed round trips per exchange (after 1000 to warm up).
    #[arg(long, default_value_t = 20000)]
    pub round_trips: u64,
    /// Servo rates for the jitter runs (Hz), comma-separated; none: skip them.
    #[arg(long, value_delimiter = ',', default_value = "1000,10000", value_name = "HZ,…")]
    pub rates: Vec<f64>,
    /// Seconds per jitter run.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
    /// Directory of iceoryx2's management files (the bench uses a prefix of its own).
    #[arg(long, default_value = "/tmp/iceoryx2")]
    pub shm_root: PathBuf,
}

#[derive(clap::Args)]
pub struct PeerArgs {
    #[arg(long, value_enum)]
    pub kind: exchange::Exchange,
    #[arg(long)]
    pub udp_port: Option<u16>,
    #[command(flatten)]
    pub shm_args: teleop_server::shm::sim::ShmArgs,
}

pub fn peer(a: PeerArgs) -> Result<(), Error> {
    Ok(exchange::peer(a.kind, &a.shm_args.config(), a.udp_port)?)
}

pub fn run(a: Args) -> Result<(), Error> {
    let Args { round_trips, rates, seconds, shm_root } = a;
    let sane = (1..=10_000_000).contains(&round_trips) && seconds > 0.0 && seconds <= 600.0;
    ensure_usage(sane && rates.iter().all(|r| (10.0..=100_000.0).contains(r)), || {
        "--round-trips in 1..=10000000, --seconds in (0, 600], --rates in [10, 100000] Hz".into()
    })?;
    Ok(bench(round_trips, &rates, seconds, shm_root)?)
}

/// A child process of this binary, stopped (SIGTERM) when dropped.
struct ChildProc(std::process::Child);

impl ChildProc {
    fn start(args: &[String]) -> Result<Self> {
        let exe = std::env::current_exe().context("cannot find this binary")?;
        let child = std::process::Command::new(exe)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .context("cannot start a child process")?;
        Ok(Self(child))
    }

    /// Waits for its first line of output (its "ready" or "up" line).
    fn ready(&mut self) -> Result<()> {
        use std::io::BufRead;
        let out = self.0.stdout.take().context("no stdout")?;
        let mut line = String::new();
        std::io::BufReader::new(out).read_line(&mut line)?;
        if line.is_empty() {
            bail!("the child process ended before it was ready");
        }
        Ok(())
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

fn bench(round_trips: u64, rates: &[f64], seconds: f64, shm_root: PathBuf) -> Result<()> {
    use exchange::{ping, Exchange};
    let cfg =
        teleop_server::serve::ShmConfig { root: shm_root, prefix: format!("teleop_bench{}_", std::process::id()) };
    let shm_flags = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        v.extend(["--shm-root".into(), cfg.root.display().to_string(), "--shm-prefix".into(), cfg.prefix.clone()]);
        v
    };
    let us = |ns: u64| ns as f64 / 1e3;
    println!("Round trips between two processes, both sides busy-polling, {round_trips} each after 1000 to warm up:");
    println!();
    println!("| exchange | p50 | p90 | p99 | p99.9 | max (µs) | p99 ÷ bare publish–subscribe p99 |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let mut bare_p99 = None;
    for (kind, what) in [
        (Exchange::PubSub, "bare iceoryx2 publish–subscribe, u64 (baseline)"),
        (Exchange::Blackboard, "bare iceoryx2 blackboard, u64"),
        (Exchange::Driver, "servo ↔ driver ports: 88 B command, 192 B state, validated"),
        (Exchange::Udp, "the same two messages over loopback UDP"),
    ] {
        let name = format!("{kind:?}").to_lowercase().replace("pubsub", "pub-sub");
        let udp = (kind == Exchange::Udp).then(|| std::net::UdpSocket::bind("127.0.0.1:0")).transpose()?;
        let mut extra = vec!["bench-shm-peer".to_string(), "--kind".into(), name];
        if let Some(u) = &udp {
            extra.extend(["--udp-port".into(), u.local_addr()?.port().to_string()]);
        }
        let extra: Vec<&str> = extra.iter().map(|s| s.as_str()).collect();
        let mut peer = ChildProc::start(&shm_flags(&extra))?;
        peer.ready()?;
        if let Some(u) = &udp {
            u.set_read_timeout(Some(std::time::Duration::from_secs(5)))?;
            let mut hello = [0u8; 8];
            let (_, from) = u.recv_from(&mut hello).context("the UDP peer never said hello")?;
            u.connect(from)?;
        }
        let h = ping(kind, &cfg, round_trips, 1000, udp.as_ref())?;
        let _ = peer.0.wait();
        let p99 = h.quantile(0.99);
        let bare = *bare_p99.get_or_insert(p99);
        println!(
            "| {what} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.2} |",
            us(h.quantile(0.5)),
            us(h.quantile(0.9)),
            us(p99),
            us(h.quantile(0.999)),
            us(h.max()),
            p99 as f64 / bare as f64
        );
    }
    if rates.is_empty() {
        return Ok(());
    }
    println!();
    println!("Servo period jitter, {seconds} s per run: a naive sleep loop, the servo loop with one session fed by a thread, and with a local session whose master is a device and whose slave an arm driver (simulators in processes of their own at 1 kHz):");
    println!();
    println!("| loop | rate (Hz) | ticks | overruns | wake-up late p50 / p99 / p99.9 / max (µs) | work per tick p50 / p99 (µs) |");
    println!("|---|---:|---:|---:|---|---|");
    let sc = bench_scenario()?;
    let local = {
        let mut l = sc.clone();
        (l.name, l.master.device, l.slave.driver) =
            ("bench-local".into(), Some("bench-dev".into()), Some("bench-arm".into()));
        l
    };
    for &rate in rates {
        let (late, _) = teleop_server::serve::bench::naive_sleep_loop(rate, seconds);
        println!(
            "| naive sleep (baseline; lateness is its drift) | {rate} | {} | — | {:.1} / {:.1} / {:.1} / {:.1} | — |",
            late.count(),
            us(late.quantile(0.5)),
            us(late.quantile(0.99)),
            us(late.quantile(0.999)),
            us(late.max())
        );
        let b = teleop_server::serve::bench::servo(&sc, &teleop_server::serve::bench::Run::new(rate, 1, seconds));
        println!(
            "| servo, one session, no local process | {rate} | {} | {} | {} |",
            b.ticks,
            b.overruns,
            timing_cells(&b.wake_late, &b.compute)
        );
        let (ticks, overruns, late, work) = servo_with_driver(&cfg, &local, rate, seconds, &shm_flags)?;
        println!(
            "| servo, local device → arm driver attached | {rate} | {ticks} | {overruns} | {} |",
            timing_cells(&late, &work)
        );
    }
    cfg.reap_dead_nodes();
    for f in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
        if f.file_name().to_string_lossy().starts_with(&cfg.prefix) {
            let _ = std::fs::remove_file(f.path());
        }
    }
    Ok(())
}

type JitterRun = (u64, u64, teleop_core::metrics::Histogram, teleop_core::metrics::Histogram);

/// A server with one local session (device and driver simulators as child processes), measured
/// from the moment both are attached, for `seconds`.
fn servo_with_driver(
    cfg: &teleop_server::serve::ShmConfig,
    local: &Scenario,
    rate: f64,
    seconds: f64,
    shm_flags: &dyn Fn(&[&str]) -> Vec<String>,
) -> Result<JitterRun> {
    use teleop_server::serve::{LocalConfig, Server, ServerConfig};
    let mut sc = local.clone();
    sc.run.rate_hz = rate;
    let scenario_file = std::env::temp_dir().join(format!("teleop-bench-{}.toml", std::process::id()));
    std::fs::write(&scenario_file, local.to_toml())?;
    let file = scenario_file.display().to_string();
    let sim = |kind: &str, name: &str| {
        shm_flags(&[kind, "--name", name, "--scenario", &file, "--seconds", &format!("{}", seconds + 5.0)])
    };
    let mut driver = ChildProc::start(&sim("driver-sim", "bench-arm"))?;
    let mut device = ChildProc::start(&sim("device-sim", "bench-dev"))?;
    driver.ready()?;
    device.ready()?;
    let srv = Server::start(ServerConfig {
        max_sessions: 4,
        // One session's jitter: on one servo thread, as the bare loop it is compared with.
        servo_threads: 1,
        grace: std::time::Duration::from_secs(1),
        local: Some(LocalConfig { shm: cfg.clone(), drivers: vec![] }),
        ..ServerConfig::loopback(rate, vec![])
    })?;
    srv.start_local(sc).map_err(anyhow::Error::msg)?;
    std::thread::sleep(std::time::Duration::from_millis(500));
    let before = srv.servo_stats();
    std::thread::sleep(std::time::Duration::from_secs_f64(seconds));
    let after = srv.servo_stats();
    let out = (
        after.ticks - before.ticks,
        after.overruns - before.overruns,
        after.wake_late.since(&before.wake_late),
        after.compute.since(&before.compute),
    );
    srv.stop();
    drop((driver, device));
    let _ = std::fs::remove_file(scenario_file);
    Ok(out)
}
