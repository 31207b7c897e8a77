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
mod run3;
mod scenario;
mod sessions;
mod task;

use anyhow::Context;
use args::{Command, ConnectArgs};
use std::net::SocketAddr;
use teleop_client::{ClientTls, Connection, Endpoint, Event, JoinError};
use teleop_protocol::control::ScenarioRequest;

/// Runs the parsed command.
pub fn main(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Run(a) => run::main(&a),
        Command::Observe(a) => observe::main(&a),
        Command::Sessions(a) => sessions::main(&a),
        Command::Task(a) => task::main(&a),
        Command::Latency(a) => latency::main(&a),
        Command::Proxy(a) => proxy::main(&a),
        Command::DeviceSim(a) => device_sim::main(&a),
        Command::LatencyWorker(a) => latency::worker(&a),
    }
}

impl ConnectArgs {
    /// Connects with `f` to the first of the server's addresses that answers, over TLS if
    /// --server-ca is given.
    pub fn connect_with<T>(&self, mut f: impl FnMut(Endpoint) -> Result<T, JoinError>) -> anyhow::Result<T> {
        let tls =
            match &self.server_ca {
                None => None,
                Some(path) => {
                    let pem = std::fs::read(path).with_context(|| {
                        format!("cannot read the server's certificate (--server-ca) {}", path.display())
                    })?;
                    let name = self.server_name.clone().unwrap_or_else(|| self.server.host().to_string());
                    Some(ClientTls::pinned(&pem, &name).map_err(|e| {
                        anyhow::anyhow!("the server's certificate (--server-ca) {}: {e}", path.display())
                    })?)
                }
            };
        let insecure_plaintext = self.insecure_plaintext;
        Ok(self.server.join_with(|addr| f(Endpoint { addr, tls: tls.clone(), insecure_plaintext }))?)
    }

    /// Joins a session at the first of the server's addresses that answers.
    fn join(&self, request: &ScenarioRequest) -> anyhow::Result<Connection> {
        self.join_via(request, None)
    }

    /// As [`join`](Self::join), streaming to `via` (a proxy) when given.
    fn join_via(&self, request: &ScenarioRequest, via: Option<SocketAddr>) -> anyhow::Result<Connection> {
        let (id, secret) = (&self.credential.id, &self.credential.secret);
        let mut conn = self.connect_with(|to| Connection::join_via(to, id, secret, request.clone(), via))?;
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
