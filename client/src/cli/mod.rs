//! The `teleop-client` command: one module per subcommand, the arguments they share, exit codes.

pub mod args;
mod device;
mod device_sim;
pub mod exit;
mod figures;
mod latency;
mod observe;
mod proxy;
mod run;
mod scenario;
mod task;

use args::{Command, ConnectArgs};
use std::net::SocketAddr;
use teleop_client::{Connection, Event, JoinError};
use teleop_protocol::control::ScenarioRequest;

/// Runs the parsed command.
pub fn main(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Run(a) => run::main(&a),
        Command::Observe(a) => observe::main(&a),
        Command::Task(a) => task::main(&a),
        Command::Latency(a) => latency::main(&a),
        Command::Proxy(a) => proxy::main(&a),
        Command::DeviceSim(a) => device_sim::main(&a),
        Command::LatencyWorker(a) => latency::worker(&a),
    }
}

impl ConnectArgs {
    /// Joins a session at the first of the server's addresses that answers.
    fn join(&self, request: &ScenarioRequest) -> Result<Connection, JoinError> {
        self.join_via(request, None)
    }

    /// As [`join`](Self::join), streaming to `via` (a proxy) when given.
    fn join_via(&self, request: &ScenarioRequest, via: Option<SocketAddr>) -> Result<Connection, JoinError> {
        let (id, secret) = (&self.credential.id, &self.credential.secret);
        let mut conn = self.server.join_with(|addr| Connection::join_via(addr, id, secret, request.clone(), via))?;
        conn.lost_after = self.lost_after;
        Ok(conn)
    }
}

fn print_events(events: &[Event]) {
    for e in events {
        if e.detail.is_empty() {
            println!("event at tick {}: {}", e.tick, e.what);
        } else {
            println!("event at tick {}: {} {}", e.tick, e.what, e.detail);
        }
    }
}
