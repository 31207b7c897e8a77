//! `teleop-server`: headless simulation, plots and stability sweeps of the thesis' laws and
//! tasks, and the networked server. Parsing and the exit code here; each subcommand in `cli/`.

mod cli;

use clap::Parser;
use std::process::ExitCode;

fn main() -> ExitCode {
    // clap prints its own usage errors and exits 2 (0 for --help and --version).
    let cli = cli::Cli::parse();
    if !cli.command.is_daemon() {
        // Piped into `head` or `grep -m1`, end quietly like any Unix tool instead of panicking
        // on the broken pipe at the next line of output.
        // SAFETY: restoring the default disposition of SIGPIPE, before any thread starts.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    if let Err(e) = cli::logs::init(cli.log_format, &cli.log_filter) {
        eprintln!("error: {e:#}");
        return ExitCode::from(cli::Exit::Failure as u8);
    }
    match cli::run(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            let code = e.exit as u8;
            let as_event = cli.log_format == cli::logs::LogFormat::Json && tracing::enabled!(tracing::Level::ERROR);
            match (as_event, e.exit) {
                // Log collectors get the reason as an event like any other (unless the filter
                // would swallow it: the reason is always said).
                (true, _) => tracing::error!(exit_code = code, "{:#}", e.error),
                // A run that did not complete is a result, not an error: its summary is on stdout.
                (_, cli::Exit::Incomplete) => eprintln!("{:#} (exit 3)", e.error),
                _ => eprintln!("error: {:#}", e.error),
            }
            ExitCode::from(code)
        }
    }
}
