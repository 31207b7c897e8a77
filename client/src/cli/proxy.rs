//! `proxy`: an impairment proxy in front of a server's stream port, until Ctrl-C or
//! --duration, with each direction's counts once a second.

use super::args::ProxyArgs;
use anyhow::{bail, Context};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, Ordering::Relaxed};
use std::time::{Duration, Instant};
use teleop_client::impair::{Counts, Impairment, Proxy, ProxyConfig};

pub fn main(args: &ProxyArgs) -> anyhow::Result<()> {
    let upstream = upstream(args)?;
    let (up, down) = args.impairments();
    let cfg = ProxyConfig {
        listen: args.listen,
        upstream,
        up,
        down,
        seed: args.seed,
        max_in_flight: args.max_in_flight as usize,
    };
    let proxy = Proxy::with_config(cfg).with_context(|| format!("cannot listen on {}", args.listen))?;
    let addr = proxy.addr;
    println!("listening on {addr}, relaying to {upstream}: point the client at it with --stream-via {addr}");
    println!("up   (client → server): {}", describe(&up));
    println!("down (server → client): {}", describe(&down));
    stop_on_signals();
    let start = Instant::now();
    let end = args.duration.map(|d| start + Duration::from_secs_f64(d));
    let mut second = 1u64;
    let why = loop {
        let next = start + Duration::from_secs(second);
        let until = end.map_or(next, |e| e.min(next));
        // Slept in short steps, so that Ctrl-C is answered at once.
        while !STOP.load(Relaxed) && Instant::now() < until {
            std::thread::sleep(until.saturating_duration_since(Instant::now()).min(Duration::from_millis(50)));
        }
        if STOP.load(Relaxed) {
            break "stopped";
        }
        if end.is_some_and(|e| Instant::now() >= e) {
            break "--duration is up";
        }
        for (name, c) in [("up", proxy.stats.up.counts()), ("down", proxy.stats.down.counts())] {
            println!("t {second:5} s  {}", status(name, &c));
        }
        second += 1;
    };
    let stats = proxy.stats.clone();
    // Stops the relay thread, so that the counts below are final.
    drop(proxy);
    println!("done after {:.1} s ({why}); what was in flight is not delivered", start.elapsed().as_secs_f64());
    for (name, c) in [("up", stats.up.counts()), ("down", stats.down.counts())] {
        println!("  {}", status(name, &c));
    }
    Ok(())
}

/// The first of the server's addresses in the family of --listen: a socket relays within one.
fn upstream(args: &ProxyArgs) -> anyhow::Result<SocketAddr> {
    let all = args.to.resolve()?;
    match all.iter().find(|a| a.is_ipv4() == args.listen.is_ipv4()) {
        Some(a) => Ok(*a),
        None => {
            let family = if args.listen.is_ipv4() { "IPv4" } else { "IPv6" };
            bail!("--to {} has no {family} address, as --listen {} would need", args.to, args.listen)
        }
    }
}

/// A number as people write it: up to three decimals, no trailing zeros.
fn num(x: f64) -> String {
    let s = format!("{x:.3}");
    s.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// One direction's settings, e.g. `delay 50 ± 10 ms, loss 1 %, duplicate 0 %, reorder 0 %`.
fn describe(imp: &Impairment) -> String {
    let pc = |p: f64| format!("{} %", num(p * 100.0));
    let reorder =
        if imp.reorder > 0.0 { format!("{} by {} ms", pc(imp.reorder), num(imp.reorder_ms)) } else { pc(0.0) };
    format!(
        "delay {} ± {} ms, loss {}, duplicate {}, reorder {reorder}",
        num(imp.delay_ms),
        num(imp.jitter_ms),
        pc(imp.loss),
        pc(imp.duplicate)
    )
}

/// One direction's counts since the start.
fn status(name: &str, c: &Counts) -> String {
    format!(
        "{name:<4}  forwarded {}  dropped {}  duplicated {}  reordered {}  in flight {}  discarded {}",
        c.forwarded, c.dropped, c.duplicated, c.reordered, c.in_flight, c.discarded
    )
}

/// Set by SIGINT or SIGTERM while `proxy` runs.
static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, Relaxed);
}

fn stop_on_signals() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_stop_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_stop_signal as *const () as libc::sighandler_t);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_and_counts_read_as_people_write_them() {
        let imp = Impairment { delay_ms: 50.0, jitter_ms: 10.0, loss: 0.07, duplicate: 0.0, ..Impairment::default() };
        assert_eq!(describe(&imp), "delay 50 ± 10 ms, loss 7 %, duplicate 0 %, reorder 0 %");
        let imp = Impairment { delay_ms: 0.25, reorder: 0.125, reorder_ms: 3.0, ..imp };
        assert_eq!(describe(&imp), "delay 0.25 ± 10 ms, loss 7 %, duplicate 0 %, reorder 12.5 % by 3 ms");
        let c = Counts { forwarded: 990, dropped: 10, duplicated: 1, reordered: 2, discarded: 0, in_flight: 50 };
        assert_eq!(
            status("up", &c),
            "up    forwarded 990  dropped 10  duplicated 1  reordered 2  in flight 50  discarded 0"
        );
    }
}
