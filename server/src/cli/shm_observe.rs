//! `shm-observe`: a session's ticks on the local path, as a local observer sees them.

use super::{ensure_usage, Error, OrExit};
use anyhow::Context;

#[derive(clap::Args)]
pub struct Args {
    /// The session's id (hex, as `serve` prints it).
    #[arg(long)]
    pub session: String,
    /// Stop after this many seconds.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Print every Nth tick.
    #[arg(long, default_value_t = 100)]
    pub every: u64,
    #[command(flatten)]
    pub shm_args: teleop_server::shm::sim::ShmArgs,
}

pub fn run(a: Args) -> Result<(), Error> {
    use teleop_protocol::shm::tick_flags as f;
    let Args { session, seconds, every, shm_args } = a;
    let id = u64::from_str_radix(session.trim_start_matches("0x"), 16)
        .with_context(|| format!("--session {session:?}: expected the hex id `serve` printed"))
        .usage()?;
    ensure_usage(seconds > 0.0 && seconds <= 86_400.0 && every > 0, || {
        "--seconds in (0, 86400] and --every ≥ 1".into()
    })?;
    let cfg = shm_args.config();
    let node = cfg.node("teleop-observer")?;
    let mut obs = teleop_server::shm::TickObserver::open(&node, id)?;
    let start = std::time::Instant::now();
    let (mut n, mut last_k) = (0u64, None::<u64>);
    let mut missed = 0u64;
    while start.elapsed().as_secs_f64() < seconds {
        obs.wait(std::time::Duration::from_millis(200), |t| {
            if let Some(l) = last_k {
                missed += t.k.saturating_sub(l + 1);
            }
            last_k = Some(t.k);
            if n % every == 0 {
                let e = (t.e12[0].hypot(t.e12[1])) * 1e3;
                let flag = |b: u32, s: &'static str| if t.flags & b != 0 { s } else { "" };
                println!(
                    "k {:8} t {:8.3} s  x_m ({:+.4}, {:+.4})  x_s ({:+.4}, {:+.4}) m  |e12| {:7.3} mm  force ({:+7.3}, {:+7.3}) N  {}{}{}{}",
                    t.k, t.t, t.x_m[0], t.x_m[1], t.x_s[0], t.x_s[1], e, t.force[0], t.force[1],
                    flag(f::SAFE_STATE, "safe "), flag(f::HELD, "master-held "), flag(f::SLAVE_HELD, "slave-held "), flag(f::DRIVER, "driven"),
                );
            }
            n += 1;
        })?;
    }
    println!("{n} ticks observed, {missed} missed (overwritten before read), {} invalid", obs.invalid);
    Ok(())
}
