//! `run` with a 3-D scenario (`task = "teleop-3d"`): this client is the session's master — the
//! scenario's simulated desk device at its base, pushed by the scenario's operator, streaming
//! n = 3 samples and rendering T₁ through Jᵀ — while the server runs the law, the 4-DOF WAM and
//! its environment. (`task` with the same scenario has the server simulate the master too.)

use super::args::RunArgs;
use super::exit::Usage;
use super::figures::{mm, percentile, us};
use super::print_events;
use super::scenario::Spatial;
use anyhow::bail;
use nalgebra::Vector3;
use teleop_client::device::DeviceSpec;
use teleop_client::{SessionLost, SimMaster3};

pub fn main(args: &RunArgs, chosen: Spatial) -> anyhow::Result<()> {
    let sc = &chosen.scenario;
    if args.device != DeviceSpec::Sim {
        return Err(Usage(format!(
            "--device {}: a 3-D session's master is the scenario's simulated desk device for now \
             (--device sim); the shared-memory, ROS 2 and gamepad devices are planar",
            args.device
        ))
        .into());
    }
    if !args.at.is_empty() {
        let why = "--at: a 3-D session's law is not reconfigured live yet; start a new session with --set";
        return Err(Usage(why.into()).into());
    }
    let mut conn = args.connect.join_via(&chosen.request, args.stream_via)?;
    conn.phase_margin = args.phase.margin();
    if conn.dim != 3 {
        bail!("the server joined a session of dimension {}, not a 3-D one: is it an older server?", conn.dim);
    }
    println!(
        "joined 3-D session {:016x} at {} Hz on {} ({}, {} with a {:?} master)",
        conn.session,
        conn.rate_hz,
        conn.server,
        sc.name,
        sc.law.name(),
        sc.master.model
    );
    if let Some(via) = args.stream_via {
        println!("streaming via {via}");
    }
    let mut master = SimMaster3::new(
        sc.master.chain(),
        Vector3::from(sc.master.base),
        sc.master.q0(),
        sc.operator,
        sc.run.step_config(),
    );
    println!("device: sim (the scenario's desk device and operator), streaming for {} s", args.duration);
    let r = teleop_client::drive3(&mut conn, &mut master, args.duration)?;
    let server = conn.server;
    let events = conn.events().map_err(|source| SessionLost::Control { server, source })?;
    print_events(&events);
    if let Some(lost) = SessionLost::in_events(server, &events) {
        return Err(lost.into());
    }
    let mut total: Vec<i64> = r.exchanges.iter().map(|e| e.total_rtt()).collect();
    let mut net: Vec<i64> = r.exchanges.iter().map(|e| e.network_rtt()).collect();
    total.sort_unstable();
    net.sort_unstable();
    let rms = if r.e12_n_tail > 0 { (r.e12_sq_tail / r.e12_n_tail as f64).sqrt() } else { 0.0 };
    println!(
        "done: {} master samples sent, {} server samples received (lost {}, late {}, refused {}); \
         total RTT p50 {} µs p99 {} µs; net RTT p50 {} µs p99 {} µs",
        r.sent,
        r.received,
        conn.down.skipped,
        r.late,
        r.refused,
        us(percentile(&total, 0.5)),
        us(percentile(&total, 0.99)),
        us(percentile(&net, 0.5)),
        us(percentile(&net, 0.99)),
    );
    println!(
        "coordination ‖x_s − x_m‖ over the last quarter: max {} mm, RMS {} mm ({} samples; {} in the safe state)",
        mm(r.e12_max_tail),
        mm(rms),
        r.e12_n_tail,
        r.safe_tail
    );
    if r.client_overruns > 0 {
        println!("{} client ticks finished after their deadline", r.client_overruns);
    }
    // Leaving is best effort: the session is over for this client either way.
    let _ = conn.leave();
    Ok(())
}
