//! `teleop-client`: joins sessions on a teleop server and drives them from a simulated master
//! device (the scenario's master arm and operator), observes sessions, supervises slave-side
//! tasks, measures latency, relays the stream through an impaired link and simulates a haptic
//! device on the client's host (`device-sim`, for the local path). Exit codes: `--help`.

mod cli;

use clap::{CommandFactory, Parser};
use std::process::ExitCode;

fn main() -> ExitCode {
    // Piped into `head` or `grep -m1`, end quietly like any Unix tool instead of panicking on
    // the broken pipe at the next line of output.
    // SAFETY: restoring the default disposition of SIGPIPE, before any thread starts.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let cli = cli::args::Cli::parse();
    if let cli::args::Command::Latency(l) = &cli.command {
        if l.processes > l.clients.clients {
            let why = format!(
                "--processes {} is more than --clients {}: at most one process per client",
                l.processes, l.clients.clients
            );
            usage_error("latency", why);
        }
    }
    if let cli::args::Command::Proxy(p) = &cli.command {
        // A name is resolved when the proxy starts; two addresses can be checked now.
        let to = p.to.to_string().parse::<std::net::SocketAddr>();
        if to.is_ok_and(|to| to.is_ipv4() != p.listen.is_ipv4()) {
            usage_error("proxy", format!("--to {} and --listen {} are not of one address family", p.to, p.listen));
        }
    }
    match cli::main(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            cli::exit::exit_code(&e)
        }
    }
}

/// Exits as clap does for a usage error (code 2), with the subcommand's usage.
fn usage_error(subcommand: &str, why: String) -> ! {
    let mut cmd = cli::args::Cli::command();
    cmd.build();
    match cmd.find_subcommand_mut(subcommand) {
        Some(sub) => sub.error(clap::error::ErrorKind::ArgumentConflict, why).exit(),
        None => cmd.error(clap::error::ErrorKind::ArgumentConflict, why).exit(),
    }
}
