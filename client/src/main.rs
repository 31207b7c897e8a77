//! `teleop-client`: joins a session on a teleop server and drives it from a simulated master
//! device (the WAM model of the thesis, with the scenario's simulated operator).

use std::net::SocketAddr;
use std::process::ExitCode;
use std::time::{Duration, Instant};
use teleop_client::{Connection, SimMaster};
use teleop_plants::operator::Operator;
use teleop_plants::{StepConfig, Wam2};
use teleop_protocol::control::ScenarioRequest;

const USAGE: &str = "usage: teleop-client run [--server ADDR] --credential ID:SECRET [--scenario NAME] [--duration S]

Joins a session on a teleop server (its control address, default 127.0.0.1:7700) with a built-in
scenario (default umif-assist), streams a simulated WAM master at the server's rate, renders the
returned force, and prints the coordination error and round-trip times once a second.";

struct Args {
    server: SocketAddr,
    credential: (String, Vec<u8>),
    scenario: String,
    duration: f64,
}

fn parse(args: &[String]) -> Result<Args, String> {
    if args.first().map(String::as_str) != Some("run") {
        return Err(USAGE.into());
    }
    let mut a = Args {
        server: "127.0.0.1:7700".parse().expect("literal"),
        credential: (String::new(), Vec::new()),
        scenario: "umif-assist".into(),
        duration: 10.0,
    };
    let mut it = args[1..].iter();
    while let Some(flag) = it.next() {
        let mut value = || it.next().cloned().ok_or_else(|| format!("{flag} needs a value\n\n{USAGE}"));
        match flag.as_str() {
            "--server" => a.server = value()?.parse().map_err(|e| format!("--server: {e}"))?,
            "--credential" => {
                let v = value()?;
                let (id, secret) = v.split_once(':').ok_or("--credential: expected ID:SECRET")?;
                a.credential = (id.into(), secret.as_bytes().to_vec());
            }
            "--scenario" => a.scenario = value()?,
            "--duration" => {
                a.duration = value()?.parse().map_err(|e| format!("--duration: {e}"))?;
                if !(a.duration > 0.0 && a.duration <= 3600.0) {
                    return Err("--duration must be in (0, 3600] s".into());
                }
            }
            "-h" | "--help" => return Err(USAGE.into()),
            other => return Err(format!("unknown option {other}\n\n{USAGE}")),
        }
    }
    if a.credential.0.is_empty() {
        return Err(format!("--credential is required\n\n{USAGE}"));
    }
    Ok(a)
}

fn percentile(sorted: &[u64], q: f64) -> u64 {
    if sorted.is_empty() {
        return 0;
    }
    sorted[((q * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1]
}

fn main() -> ExitCode {
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let args = match parse(&argv) {
        Ok(a) => a,
        Err(msg) => {
            eprintln!("{msg}");
            return ExitCode::from(2);
        }
    };
    let mut conn = match Connection::join(
        args.server,
        &args.credential.0,
        &args.credential.1,
        ScenarioRequest::Builtin { name: args.scenario.clone() },
    ) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    println!("joined session {:016x} at {} Hz", conn.session, conn.rate_hz);
    // The simulated master is the master of the shipped scenarios: the WAM model with its viscous
    // friction, no Coulomb friction, at the thesis' start pose (−45°, 100°), nobody at the handle.
    let q0 = Wam2::start_pose();
    let mut master = SimMaster::new(Wam2::thesis().without_coulomb(), q0, Operator::HandsOff, StepConfig::default());
    let h = 1.0 / conn.rate_hz;
    let mut force = [0.0; 2];
    let mut rtts: Vec<u64> = Vec::with_capacity((args.duration * conn.rate_hz) as usize);
    let start = Instant::now();
    let (mut e12_max, mut last_print, mut safe) = (0.0f64, 0.0, false);
    for k in 0..(args.duration * conn.rate_hz) as u64 {
        let (x, xd, f) = master.sample();
        if let Err(e) = conn.send(x, xd, f) {
            eprintln!("error: send failed: {e}");
            return ExitCode::from(1);
        }
        if let Some((s, at)) = conn.receive() {
            force = [s.force[0], s.force[1]];
            rtts.push(at.saturating_sub(s.echo_send_time_ns));
            e12_max = e12_max.max((s.e12[0] * s.e12[0] + s.e12[1] * s.e12[1]).sqrt());
            safe = s.state.safe_state;
        }
        if !master.step(force, h) {
            eprintln!("error: the simulated master diverged");
            return ExitCode::from(1);
        }
        let t = (k + 1) as f64 * h;
        if t - last_print >= 1.0 {
            let mut recent = rtts[rtts.len().saturating_sub(1000)..].to_vec();
            recent.sort_unstable();
            println!(
                "t {t:5.1} s  max ‖e12‖ {e12_max:.2e} m  RTT p50 {:6.1} µs p99 {:6.1} µs  {}",
                percentile(&recent, 0.5) as f64 / 1e3,
                percentile(&recent, 0.99) as f64 / 1e3,
                if safe { "SAFE STATE" } else { "running" }
            );
            e12_max = 0.0;
            last_print = t;
        }
        let deadline = start + Duration::from_secs_f64(t);
        if let Some(wait) = deadline.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
    }
    rtts.sort_unstable();
    println!(
        "done: {} server samples, RTT p50 {:.1} µs p99 {:.1} µs max {:.1} µs, refused {}, late {}",
        rtts.len(),
        percentile(&rtts, 0.5) as f64 / 1e3,
        percentile(&rtts, 0.99) as f64 / 1e3,
        rtts.last().copied().unwrap_or(0) as f64 / 1e3,
        conn.refused,
        conn.late
    );
    let _ = conn.leave();
    ExitCode::SUCCESS
}
