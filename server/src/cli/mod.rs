//! The `teleop-server` command line: the parser and the dispatch here, one module per
//! subcommand, and what they all share: how a command fails (its exit code), the figures'
//! format and the progress bars.

pub mod bench_servo;
#[cfg(feature = "shm")]
pub mod bench_shm;
pub mod credential;
pub mod logs;
pub mod plot;
pub mod recover;
pub mod scenarios;
pub mod serve;
#[cfg(feature = "shm")]
pub mod shm_observe;
pub mod simulate;
pub mod sweep;
pub mod task;
pub mod tls_cert;

use clap::{Parser, Subcommand, ValueEnum};

/// The exit codes and the logs, as `--help` shows them below the options.
const AFTER_LONG_HELP: &str = "\
Exit codes:
  0  success
  1  any other failure (a file that cannot be written, a damaged recording, the local path or
     DDS failing, ...)
  2  usage: an unknown flag, a bad value of an option or argument, a scenario or `--set` that
     does not load, a server setting `serve` refuses, a missing input file
  3  a simulated run diverged or did not complete its goal (the summary says which)
  4  network: an address cannot be resolved or bound (it is named)

Logs:
  Log lines go to stderr, program output (summaries, tables, --json) to stdout. --log-format
  json writes one JSON object per line; --log-filter (or RUST_LOG; default info,rustdds=warn)
  picks them, e.g. `warn` or `info,iceoryx2=debug`: RustDDS (targets rustdds::...) and
  iceoryx2 (target iceoryx2) log through it too.";

#[derive(Parser)]
#[command(
    name = "teleop-server",
    version,
    about = "Networked teleoperation server — Chapter 4 MIF/UMIF coordination laws",
    after_long_help = AFTER_LONG_HELP
)]
pub struct Cli {
    /// How log lines are written on stderr.
    #[arg(long, global = true, value_enum, default_value_t = logs::LogFormat::Text, help_heading = "Logs")]
    pub log_format: logs::LogFormat,
    /// Which log lines are written: a RUST_LOG-style filter (`warn`, `debug,rustdds=info`, …).
    /// The default keeps RustDDS's own chatter (every socket and matched endpoint) out.
    #[arg(long, global = true, env = "RUST_LOG", default_value = "info,rustdds=warn", value_name = "FILTER", help_heading = "Logs",
          value_parser = logs::parse_filter)]
    pub log_filter: String,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run a scenario headless — a master+slave session or a slave-side task — record it to
    /// MCAP, draw its figures from the recording and print a summary.
    Simulate(simulate::Args),
    /// Draw a recording's figures: the thesis' 4.2–4.16 for teleoperation, the task's own for
    /// task recordings.
    Plot(plot::Args),
    /// Recover a recording cut short (a killed server, a crash, a full disk) or damaged: write
    /// what reads of it as a complete MCAP file with its summary section rebuilt.
    Recover(recover::Args),
    /// Run teleoperation scenarios at several servo rates and print the stability table.
    Sweep(sweep::Args),
    /// Serve sessions to remote masters: control over TCP, streaming over UDP, one servo thread.
    Serve(Box<serve::Args>),
    /// Measure the servo loop: period jitter and overruns with N sessions at each rate, beside a
    /// naive relative-sleep loop, and the most sessions stepped without overruns.
    BenchServo(bench_servo::Args),
    /// Simulate an arm and its driver on the local path: the scenario's slave arm in its
    /// environment, in a process and on a clock of its own, measured like a real arm (joints
    /// and a wrist force sensor) and driven by the server's torque commands.
    #[cfg(feature = "shm")]
    DriverSim {
        #[command(flatten)]
        args: teleop_server::shm::sim::SimArgs,
    },
    /// Simulate a haptic device and its operator on the local path: the scenario's master arm
    /// pushed by its simulated hand, rendering the force the server sends.
    #[cfg(feature = "shm")]
    DeviceSim {
        #[command(flatten)]
        args: teleop_server::shm::sim::SimArgs,
    },
    /// Watch a session's ticks on the local path, as a local observer (a monitor or an extra
    /// recorder would subscribe the same way); never disturbs the servo loop.
    #[cfg(feature = "shm")]
    ShmObserve(shm_observe::Args),
    /// Measure the local path: round trips between two processes over a bare iceoryx2
    /// publish–subscribe and blackboard ping-pong (the baselines), the servo side's driver
    /// ports, and the same messages over loopback UDP; then servo period jitter with an arm
    /// driver and a device attached, beside a naive sleep loop and the servo loop alone.
    #[cfg(feature = "shm")]
    BenchShm(bench_shm::Args),
    /// The echoing side of `bench-shm` (started by it).
    #[cfg(feature = "shm")]
    #[command(hide = true)]
    BenchShmPeer(bench_shm::PeerArgs),
    /// List the built-in scenarios of every kind, or print one as TOML.
    Scenarios(scenarios::Args),
    /// Manage a credentials file for `serve --credentials`: verifiers, never secrets.
    Credential(credential::Args),
    /// Make a self-signed TLS certificate and key for `serve --tls-cert/--tls-key`, which
    /// clients pin with --server-ca.
    TlsCert(tls_cert::Args),
}

impl Command {
    /// A daemon keeps SIGPIPE ignored (a peer gone away is an error on that socket, never the
    /// death of the server); every other command ends quietly when its output is cut short.
    pub fn is_daemon(&self) -> bool {
        matches!(self, Command::Serve(_))
    }
}

pub fn run(command: Command) -> Result<(), Error> {
    match command {
        Command::Simulate(a) => simulate::run(a),
        Command::Plot(a) => plot::run(a),
        Command::Recover(a) => recover::run(a),
        Command::Sweep(a) => sweep::run(a),
        Command::Serve(a) => serve::run(*a),
        Command::BenchServo(a) => bench_servo::run(a),
        #[cfg(feature = "shm")]
        Command::DriverSim { args } => Ok(teleop_server::shm::sim::run_driver(&args).map(drop)?),
        #[cfg(feature = "shm")]
        Command::DeviceSim { args } => Ok(teleop_server::shm::sim::run_device(&args).map(drop)?),
        #[cfg(feature = "shm")]
        Command::ShmObserve(a) => shm_observe::run(a),
        #[cfg(feature = "shm")]
        Command::BenchShm(a) => bench_shm::run(a),
        #[cfg(feature = "shm")]
        Command::BenchShmPeer(a) => bench_shm::peer(a),
        Command::Scenarios(a) => scenarios::run(a),
        Command::Credential(a) => credential::run(a),
        Command::TlsCert(a) => tls_cert::run(a),
    }
}

/// How a command ended other than in success: its exit code.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    Failure = 1,
    Usage = 2,
    /// A simulated run diverged or did not reach its goal.
    Incomplete = 3,
    /// An address could not be resolved or bound.
    Network = 4,
}

/// A failed command: why, and the exit code it ends the process with.
#[derive(Debug)]
pub struct Error {
    pub exit: Exit,
    pub error: anyhow::Error,
}

impl Error {
    pub fn new(exit: Exit, error: impl Into<anyhow::Error>) -> Self {
        Self { exit, error: error.into() }
    }

    pub fn usage(msg: impl std::fmt::Display) -> Self {
        Self::new(Exit::Usage, anyhow::anyhow!("{msg}"))
    }
}

/// Anything the library reports goes out as a failure (1), unless it is about what the user
/// asked for: a scenario or a server setting refused is a usage error (2), wherever in the
/// chain it sits (the local-path simulators load scenarios inside the library).
impl From<anyhow::Error> for Error {
    fn from(error: anyhow::Error) -> Self {
        use teleop_core::{catalog::LoadError, sim::scenario::ScenarioError, sim::scenario::SetError};
        use teleop_server::serve::ConfigError;
        let usage = error
            .chain()
            .any(|c| c.is::<LoadError>() || c.is::<ScenarioError>() || c.is::<SetError>() || c.is::<ConfigError>());
        Self { exit: if usage { Exit::Usage } else { Exit::Failure }, error }
    }
}

/// A recording that cannot be written or read is a failure (1): a full disk, a damaged or
/// foreign file, metadata that does not parse.
impl From<teleop_server::record::RecordError> for Error {
    fn from(error: teleop_server::record::RecordError) -> Self {
        Self::new(Exit::Failure, error)
    }
}

/// Figures that cannot be drawn are a failure (1), as is the recording they are drawn from
/// when it cannot be read.
#[cfg(feature = "plot")]
impl From<teleop_server::plot::PlotError> for Error {
    fn from(error: teleop_server::plot::PlotError) -> Self {
        Self::new(Exit::Failure, error)
    }
}

/// The local path failing is a failure (1).
#[cfg(feature = "shm")]
impl From<teleop_server::shm::ShmError> for Error {
    fn from(error: teleop_server::shm::ShmError) -> Self {
        Self::new(Exit::Failure, error)
    }
}

/// A simulator's bad flag or scenario is a usage error (2); anything else a failure (1).
#[cfg(feature = "shm")]
impl From<teleop_server::shm::sim::SimError> for Error {
    fn from(error: teleop_server::shm::sim::SimError) -> Self {
        use teleop_server::shm::sim::SimError;
        let exit = match error {
            SimError::Usage(_) | SimError::Scenario(_) => Exit::Usage,
            _ => Exit::Failure,
        };
        Self::new(exit, error)
    }
}

/// Gives a result's error an exit code.
pub trait OrExit<T> {
    fn or_exit(self, exit: Exit) -> Result<T, Error>;
    /// The error is about what the user asked for (exit 2).
    fn usage(self) -> Result<T, Error>
    where
        Self: Sized,
    {
        self.or_exit(Exit::Usage)
    }
}

impl<T, E: Into<anyhow::Error>> OrExit<T> for Result<T, E> {
    fn or_exit(self, exit: Exit) -> Result<T, Error> {
        self.map_err(|e| Error::new(exit, e))
    }
}

/// Returns a usage error (exit 2) unless `ok`.
pub fn ensure_usage(ok: bool, msg: impl FnOnce() -> String) -> Result<(), Error> {
    if ok {
        Ok(())
    } else {
        Err(Error::usage(msg()))
    }
}

#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum ImageFormat {
    Png,
    Svg,
}

#[cfg(feature = "plot")]
impl From<ImageFormat> for teleop_server::plot::Format {
    fn from(f: ImageFormat) -> Self {
        match f {
            ImageFormat::Png => teleop_server::plot::Format::Png,
            ImageFormat::Svg => teleop_server::plot::Format::Svg,
        }
    }
}

/// A progress bar of `total` ticks labelled `label`, hidden when `quiet` (and by indicatif
/// when stderr is no terminal).
pub fn progress_bar(total: u64, quiet: bool, label: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = styled_bar(total, "{msg} [{bar:40.cyan/blue}] {pos}/{len} ticks ({eta})");
    pb.set_message(label.to_string());
    pb
}

/// A progress bar of `total` steps drawn by `template` (the project's one bar style).
pub fn styled_bar(total: u64, template: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(total);
    pb.set_style(indicatif::ProgressStyle::with_template(template).expect("a valid template").progress_chars("=> "));
    pb
}

/// Where a recording's figures go unless told: beside it, named after it (out/run.mcap →
/// out/run/; a recording without an extension, out/run → out/run-figures/).
pub fn figures_dir(recording: &std::path::Path) -> std::path::PathBuf {
    match recording.extension() {
        Some(_) => recording.with_extension(""),
        None => {
            let mut name = recording.file_name().unwrap_or_default().to_os_string();
            name.push("-figures");
            recording.with_file_name(name)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::figures_dir;
    use std::path::Path;

    #[test]
    fn figures_go_beside_the_recording_never_onto_it() {
        assert_eq!(figures_dir(Path::new("out/umif-assist.mcap")), Path::new("out/umif-assist"));
        assert_eq!(figures_dir(Path::new("out/run")), Path::new("out/run-figures"));
        assert_eq!(figures_dir(Path::new("run")), Path::new("run-figures"));
    }
}
