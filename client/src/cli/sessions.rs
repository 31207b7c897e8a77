//! `sessions`: the running sessions a credential may observe, as a table or JSON lines.

use super::args::SessionsArgs;
use teleop_client::list_sessions;

pub fn main(args: &SessionsArgs) -> anyhow::Result<()> {
    let (id, secret) = (&args.connect.credential.id, &args.connect.credential.secret);
    let sessions = args.connect.connect_with(|to| list_sessions(to, id, secret))?;
    if args.json {
        for s in &sessions {
            println!("{}", serde_json::to_string(s)?);
        }
        return Ok(());
    }
    if sessions.is_empty() {
        println!("no session this credential may observe is running");
        return Ok(());
    }
    println!(
        "{:<16}  {:<16}  {:<20}  {:<4}  {:<8}  {:>9}  {:>10}  {:>8}  {:>9}",
        "session", "credential", "scenario", "law", "state", "observers", "ticks", "RTT µs", "‖e12‖ mm"
    );
    for s in &sessions {
        let owner = if s.credential_id.is_empty() { "(server)" } else { &s.credential_id };
        let rtt = s.rtt_p50_us.map_or_else(|| "-".to_string(), |r| format!("{r:.0}"));
        let e12 = s.e12_m.map_or_else(|| "-".to_string(), |e| format!("{:.3}", e * 1e3));
        println!(
            "{:016x}  {owner:<16}  {:<20}  {:<4}  {:<8}  {:>9}  {:>10}  {rtt:>8}  {e12:>9}",
            s.session, s.scenario, s.law, s.state, s.observers, s.ticks
        );
    }
    Ok(())
}
