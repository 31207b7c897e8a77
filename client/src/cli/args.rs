//! The command line: subcommands, the connection arguments they share, and the parsers of the
//! values that are more than a number.

use clap::builder::TypedValueParser;
use clap::{Args, Parser, Subcommand};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;
use teleop_client::impair::{Impairment, MAX_MS};
use teleop_client::ServerAddr;
use teleop_core::credential::Credential;

pub const EXIT_CODES: &str = "\
Exit codes:
  0  success
  1  any other failure (a scenario that cannot be loaded, the simulated master diverged, the
     local path failing, no TLS session: the server's certificate is not --server-ca's, …)
  2  usage error (a bad flag or value; plaintext to a server that is not on loopback)
  3  the server refused: authentication failed, or the scenario, session or setting was refused
     (its reason and the field at fault are printed)
  4  the server cannot be reached: host not found, connection refused or timed out, no answer
     to the join (the address is named)
  5  the session was lost while running: the server died or went silent, closed the control
     connection, or the session failed or ended on the server's side

Round trips (µs):
  total RTT  a master sample sent → the server sample computed from it received (includes the
             sample's wait in the server for its servo tick)
  net RTT    total RTT minus the time the sample waited in the server: the network's share";

#[derive(Parser, Debug)]
#[command(
    name = "teleop-client",
    version,
    about = "Remote master client for a teleop server: joins sessions with a simulated master, observes them, supervises tasks, measures latency, impairs the stream, simulates a local haptic device",
    after_long_help = EXIT_CODES
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Join a session and drive it from a simulated master
    #[command(
        long_about = "Joins a session with a scenario and streams its simulated master (the scenario's master arm, \
                      at its start pose, pushed by the scenario's operator) at the server's rate, renders the \
                      returned force, and prints the coordination error, the round trips and the master's hand \
                      once a second, and the session's events as they happen.",
        after_long_help = EXIT_CODES
    )]
    Run(RunArgs),
    /// Watch a running session: your own, or any with an observer's or a trainer's credential
    #[command(after_long_help = EXIT_CODES)]
    Observe(ObserveArgs),
    /// List the running sessions your credential may observe (your own; every one with an
    /// observer's or a trainer's credential): id, credential, scenario, law, state, observers,
    /// ticks, round trip
    #[command(after_long_help = EXIT_CODES)]
    Sessions(SessionsArgs),
    /// Open, start and watch a slave-side task session (the grasp, the continuum robot, a 3-D session)
    #[command(
        long_about = "Opens a task session (the whole-arm grasp, `grasp` or `grasp-seed`; the continuum experiment, \
                      `continuum-table`, or the continuum grasp, `continuum-grasp`, on a server run with --rate 500; \
                      a 3-D teleoperation session with its simulated master, `umif-3d-circle`, `mif-3d-surface` or \
                      `trainee-3d`), starts it and watches it once a second until it finishes, or for --duration \
                      seconds.",
        after_long_help = EXIT_CODES
    )]
    Task(TaskArgs),
    /// Run many clients at once and report their round trips, one-way estimates, jitter and loss
    #[command(
        long_about = "Runs --clients clients at once (threads; with --processes P, spread over P processes) and \
                      reports per client and overall: total RTT and net RTT percentiles, the uplink's one-way \
                      estimate (half the net RTT), jitter, lost and late samples and the tail's coordination \
                      error, as a table or, with --json, as JSON lines at full precision.",
        after_long_help = EXIT_CODES
    )]
    Latency(LatencyArgs),
    /// Relay the stream through an impaired link: delay, jitter, loss, duplicates, reordering
    #[command(
        long_about = "Relays the UDP stream between one client and a server's stream port, delaying, jittering, \
                      losing, duplicating and reordering datagrams as told, each direction with its own seeded \
                      draws (the same --seed, the same fates for the same traffic). Only the stream goes through \
                      it, one client's at a time (whoever sent last): point the client's --stream-via at the address it prints, and its --server at the \
                      server as usual. The flags without up- or down- set both directions; --up-… (client → \
                      server) and --down-… (server → client) override them. Each datagram's delay is drawn on \
                      its own, uniformly in delay ± jitter: jitter may exceed the delay (a draw below zero is \
                      taken as zero), and jitter wider than the datagrams' spacing reorders them, as netem's \
                      does (the reordered count is --reorder's only). Every \
                      second it prints per direction, since the start, the datagrams forwarded, dropped (lost \
                      by the link), duplicated and reordered, those in flight, and those discarded (too many in \
                      flight, too large, or failed to send); on Ctrl-C or after --duration a summary, and exit 0.",
        after_long_help = EXIT_CODES
    )]
    Proxy(ProxyArgs),
    /// Simulate a haptic device and its operator on this host's local path (shared memory)
    #[command(
        long_about = "Simulates a haptic device and its operator on this host's local path (iceoryx2 shared \
                      memory): the scenario's master arm pushed by its simulated hand, rendering the newest force \
                      it is sent, in a process and on a clock of its own. It is the simulated haptic device for \
                      `teleop-client run --device shm:NAME` on the same host (NAME is its --name, under the \
                      same iceoryx2 root and prefix), and the same simulator as `teleop-server device-sim`. \
                      Its operator holds the handle throughout: the dead-man switch pressed, the clutch \
                      released. Without a new force for --watchdog-ms it renders none; SIGINT or SIGTERM stop it \
                      cleanly, removing its services.",
        after_long_help = EXIT_CODES
    )]
    DeviceSim(teleop_shm::sim::SimArgs),
    /// One process's share of `latency --processes`: raw figures as JSON lines for the parent
    #[command(hide = true)]
    LatencyWorker(ClientsArgs),
}

/// How to reach the server, shared by every subcommand.
#[derive(Args, Clone, Debug, PartialEq)]
pub struct ConnectArgs {
    /// The server's control address: a host name, an IPv4 address or an [IPv6] address, and the port
    #[arg(long, value_name = "HOST:PORT", default_value = "127.0.0.1:7700")]
    pub server: ServerAddr,
    /// The credential, as the server was given it (the secret has at least 8 bytes); better
    /// in TELEOP_CREDENTIAL than on the command line, where `ps` shows it
    #[arg(long, value_name = "ID:SECRET", value_parser = CredentialParser, env = "TELEOP_CREDENTIAL", hide_env_values = true)]
    pub credential: Credential,
    /// Seconds without a server sample before the session counts as lost (exit 5)
    #[arg(long, value_name = "SECONDS", default_value = "2", value_parser = lost_after)]
    pub lost_after: Duration,
    /// The server's TLS certificate (PEM; `teleop-server tls-cert` makes one), or the
    /// authority that signed it: the control channel goes over TLS 1.3 to a server proving it.
    /// Needed for a server that is not on loopback
    #[arg(long, value_name = "FILE", env = "TELEOP_SERVER_CA")]
    pub server_ca: Option<PathBuf>,
    /// The name the server's certificate must carry (default: the host of --server)
    #[arg(long, value_name = "NAME", requires = "server_ca")]
    pub server_name: Option<String>,
    /// Talk plaintext to a server that is not on loopback: anyone on the path reads the
    /// control channel (scenarios, events) and can hijack it. For a network you trust only
    #[arg(long, conflicts_with = "server_ca")]
    pub insecure_plaintext: bool,
}

/// The phase lock of a streaming master (`teleop_client::phase`).
#[derive(Args, Clone, Copy, Debug, PartialEq, Eq)]
pub struct PhaseArgs {
    /// Send each sample to arrive this long before the server's servo tick reads it (phase
    /// lock; at most a quarter of the period), so that the force coming back was computed from
    /// the sample just sent. It must cover the jitter of the link and of both hosts' wake-ups:
    /// waits that spread more than it release the lock
    #[arg(long, value_name = "MICROSECONDS", default_value = "150", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub phase_margin_us: u64,
    /// No phase lock: tick at the server's rate from the join, at whatever phase (each sample
    /// then waits up to a period in the server, half of one on average)
    #[arg(long)]
    pub no_phase_lock: bool,
}

impl PhaseArgs {
    /// The margin, or None without a phase lock.
    pub fn margin(&self) -> Option<Duration> {
        (!self.no_phase_lock).then(|| Duration::from_micros(self.phase_margin_us))
    }
}

/// A teleoperation scenario and its overrides.
#[derive(Args, Clone, Debug, PartialEq)]
pub struct TeleopScenarioArgs {
    /// A built-in teleoperation scenario (`teleop-server scenarios` lists them) or a TOML file;
    /// a 3-D one (`task = "teleop-3d"`, e.g. umif-3d-circle) makes this client the master of a
    /// 3-D session, streaming the scenario's simulated desk device
    #[arg(long, value_name = "NAME|FILE", default_value = "umif-assist")]
    pub scenario: String,
    /// Override a scenario setting before joining, as `teleop-server simulate --set` does (repeatable)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

/// A task scenario and its overrides.
#[derive(Args, Clone, Debug, PartialEq)]
pub struct TaskScenarioArgs {
    /// A built-in task scenario (grasp, grasp-seed, continuum-table, continuum-grasp) or a TOML file
    #[arg(long, value_name = "NAME|FILE", default_value = "grasp")]
    pub scenario: String,
    /// Override a scenario setting before opening the task (repeatable)
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
}

#[derive(Args, Debug)]
pub struct RunArgs {
    #[command(flatten)]
    pub connect: ConnectArgs,
    #[command(flatten)]
    pub scenario: TeleopScenarioArgs,
    #[command(flatten)]
    pub phase: PhaseArgs,
    /// Seconds to stream
    #[arg(long, value_name = "SECONDS", default_value = "10", value_parser = seconds)]
    pub duration: f64,
    /// Reconfigure the session live T seconds in (law settings only: law.assist, law.ks, law.beta,
    /// law.alpha…, law.m_t, law.b_t, law.k_t), e.g. 5:law.assist=false; repeatable
    #[arg(long = "at", value_name = "T:KEY=VALUE[,KEY=VALUE…]", value_parser = reconfiguration)]
    pub at: Vec<Reconfiguration>,
    /// Stream to this address instead of the server's stream port: an impairment proxy
    /// (`teleop-client proxy`) in front of it. The control connection still goes to --server
    #[arg(long, value_name = "IP:PORT")]
    pub stream_via: Option<SocketAddr>,
    /// The operator's device: `sim` (the scenario's simulated master, its operator and its
    /// [buttons]), `shm:NAME` (a device process on this host over shared memory, e.g.
    /// `teleop-client device-sim --name NAME`), `ros2:/NAMESPACE` (a CRTK device on ROS 2)
    #[arg(long, value_name = "sim|shm:NAME|ros2:/NAMESPACE", default_value = "sim")]
    pub device: teleop_client::device::DeviceSpec,
    /// Where a `shm:` device's blackboards are (its process's --shm-root and --shm-prefix)
    #[command(flatten)]
    pub shm: teleop_shm::sim::ShmArgs,
    /// The DDS domain (ROS_DOMAIN_ID, 0..=232) of a `ros2:` device, as the server's --ros2-domain
    #[arg(long, value_name = "ID", default_value = "0", value_parser = clap::value_parser!(u16).range(0..=232))]
    pub ros2_domain: u16,
}

#[derive(Args, Debug)]
pub struct ObserveArgs {
    #[command(flatten)]
    pub connect: ConnectArgs,
    /// The session to watch: its id in hex, as `run` prints it
    #[arg(long, value_name = "ID", value_parser = session_id)]
    pub session: u64,
    /// Seconds to watch
    #[arg(long, value_name = "SECONDS", default_value = "10", value_parser = seconds)]
    pub duration: f64,
    /// Reconfigure the watched session T seconds in, as `run --at` does its own: with a
    /// trainer's credential (any session) or the session's own; repeatable
    #[arg(long = "at", value_name = "T:KEY=VALUE[,KEY=VALUE…]", value_parser = reconfiguration)]
    pub at: Vec<Reconfiguration>,
}

#[derive(Args, Debug)]
pub struct SessionsArgs {
    #[command(flatten)]
    pub connect: ConnectArgs,
    /// One JSON object per session instead of the table (for programs)
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct TaskArgs {
    #[command(flatten)]
    pub connect: ConnectArgs,
    #[command(flatten)]
    pub scenario: TaskScenarioArgs,
    /// Seconds to watch [default: until the task finishes]
    #[arg(long, value_name = "SECONDS", value_parser = seconds)]
    pub duration: Option<f64>,
    /// Pause the task T seconds in for SECONDS, then start it again, e.g. 3:1
    #[arg(long, value_name = "T:SECONDS", value_parser = pause)]
    pub pause: Option<Pause>,
}

/// What one process of clients needs: `latency` runs it in threads, or hands it to workers.
#[derive(Args, Clone, Debug, PartialEq)]
pub struct ClientsArgs {
    #[command(flatten)]
    pub connect: ConnectArgs,
    #[command(flatten)]
    pub scenario: TeleopScenarioArgs,
    #[command(flatten)]
    pub phase: PhaseArgs,
    /// Seconds every client streams
    #[arg(long, value_name = "SECONDS", default_value = "10", value_parser = seconds)]
    pub duration: f64,
    /// Clients at once (1 to 1024)
    #[arg(long, value_name = "N", default_value = "1", value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub clients: u16,
}

impl ClientsArgs {
    /// The arguments of a worker process that runs `clients` of these clients: built from the
    /// parsed values, so the worker sees exactly what this process parsed.
    pub fn worker_args(&self, clients: u16) -> Vec<String> {
        let ConnectArgs { server, credential, lost_after, server_ca, server_name, insecure_plaintext } = &self.connect;
        let mut args = vec![
            "latency-worker".to_string(),
            "--server".into(),
            server.to_string(),
            // The secret came in as text on this process's command line: it is valid UTF-8.
            "--credential".into(),
            format!("{}:{}", credential.id, String::from_utf8_lossy(&credential.secret)),
            "--lost-after".into(),
            lost_after.as_secs_f64().to_string(),
            "--scenario".into(),
            self.scenario.scenario.clone(),
        ];
        if let Some(ca) = server_ca {
            args.extend(["--server-ca".to_string(), ca.display().to_string()]);
        }
        if let Some(name) = server_name {
            args.extend(["--server-name".to_string(), name.clone()]);
        }
        if *insecure_plaintext {
            args.push("--insecure-plaintext".into());
        }
        for set in &self.scenario.sets {
            args.extend(["--set".to_string(), set.clone()]);
        }
        args.extend(["--phase-margin-us".to_string(), self.phase.phase_margin_us.to_string()]);
        if self.phase.no_phase_lock {
            args.push("--no-phase-lock".into());
        }
        args.extend(["--duration".into(), self.duration.to_string(), "--clients".into(), clients.to_string()]);
        args
    }
}

#[derive(Args, Debug)]
pub struct LatencyArgs {
    #[command(flatten)]
    pub clients: ClientsArgs,
    /// Processes to spread the clients over (1 to 64, at most one per client)
    #[arg(long, value_name = "P", default_value = "1", value_parser = clap::value_parser!(u16).range(1..=64))]
    pub processes: u16,
    /// JSON lines at full precision instead of the table
    #[arg(long)]
    pub json: bool,
    /// First measure a bare UDP echo on loopback at the same rate with as many clients at once
    /// (threads of this process), in the same run: the floor for the server path
    #[arg(long)]
    pub baseline: bool,
}

#[derive(Args, Debug)]
pub struct ProxyArgs {
    /// The server's stream address, as `teleop-server serve` prints it (stream udp://HOST:PORT)
    #[arg(long, value_name = "HOST:PORT")]
    pub to: ServerAddr,
    /// Where the client's stream comes in (give it to `run --stream-via`); port 0 picks a free one
    #[arg(long, value_name = "IP:PORT", default_value = "127.0.0.1:7702")]
    pub listen: SocketAddr,
    /// One-way delay, both directions (0 to 10000 ms)
    #[arg(long, value_name = "MS", default_value = "0", allow_negative_numbers = true, value_parser = millis)]
    pub delay_ms: f64,
    /// Jitter: each datagram's delay drawn uniformly in delay ± MS, both directions (0 to 10000 ms;
    /// may exceed the delay, a draw below zero is taken as zero)
    #[arg(long, value_name = "MS", default_value = "0", allow_negative_numbers = true, value_parser = millis)]
    pub jitter_ms: f64,
    /// Probability that a datagram is lost, both directions (0 to 1)
    #[arg(long, value_name = "P", default_value = "0", allow_negative_numbers = true, value_parser = probability)]
    pub loss: f64,
    /// Probability that a datagram is sent on twice, both directions (0 to 1)
    #[arg(long, value_name = "P", default_value = "0", allow_negative_numbers = true, value_parser = probability)]
    pub duplicate: f64,
    /// Probability that a datagram is held back --reorder-ms longer, so that later ones overtake
    /// it, both directions (0 to 1)
    #[arg(long, value_name = "P", default_value = "0", allow_negative_numbers = true, value_parser = probability, requires = "reorder_ms")]
    pub reorder: f64,
    /// How much longer a reordered datagram is held (above 0, up to 10000 ms)
    #[arg(long, value_name = "MS", allow_negative_numbers = true, value_parser = reorder_millis)]
    pub reorder_ms: Option<f64>,
    /// One-way delay client → server, instead of --delay-ms
    #[arg(long, value_name = "MS", allow_negative_numbers = true, value_parser = millis)]
    pub up_delay_ms: Option<f64>,
    /// One-way delay server → client, instead of --delay-ms
    #[arg(long, value_name = "MS", allow_negative_numbers = true, value_parser = millis)]
    pub down_delay_ms: Option<f64>,
    /// Jitter client → server, instead of --jitter-ms
    #[arg(long, value_name = "MS", allow_negative_numbers = true, value_parser = millis)]
    pub up_jitter_ms: Option<f64>,
    /// Jitter server → client, instead of --jitter-ms
    #[arg(long, value_name = "MS", allow_negative_numbers = true, value_parser = millis)]
    pub down_jitter_ms: Option<f64>,
    /// Loss client → server, instead of --loss
    #[arg(long, value_name = "P", allow_negative_numbers = true, value_parser = probability)]
    pub up_loss: Option<f64>,
    /// Loss server → client, instead of --loss
    #[arg(long, value_name = "P", allow_negative_numbers = true, value_parser = probability)]
    pub down_loss: Option<f64>,
    /// Seed of both directions' draws
    #[arg(long, value_name = "N", default_value = "1", allow_negative_numbers = true)]
    pub seed: u64,
    /// Seconds to relay [default: until Ctrl-C]
    #[arg(long, value_name = "SECONDS", value_parser = seconds)]
    pub duration: Option<f64>,
    /// Datagrams held at once, both directions together (1 to 65536); more are discarded, counted
    #[arg(long, value_name = "N", default_value = "65536", value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub max_in_flight: u32,
}

impl ProxyArgs {
    /// Client → server and server → client: the flags for both, overridden per direction.
    pub fn impairments(&self) -> (Impairment, Impairment) {
        let both = Impairment {
            delay_ms: self.delay_ms,
            jitter_ms: self.jitter_ms,
            loss: self.loss,
            duplicate: self.duplicate,
            reorder: self.reorder,
            reorder_ms: self.reorder_ms.unwrap_or(0.0),
        };
        let one = |delay_ms: Option<f64>, jitter_ms: Option<f64>, loss: Option<f64>| Impairment {
            delay_ms: delay_ms.unwrap_or(both.delay_ms),
            jitter_ms: jitter_ms.unwrap_or(both.jitter_ms),
            loss: loss.unwrap_or(both.loss),
            ..both
        };
        (
            one(self.up_delay_ms, self.up_jitter_ms, self.up_loss),
            one(self.down_delay_ms, self.down_jitter_ms, self.down_loss),
        )
    }
}

/// A live reconfiguration: at `at` seconds, these settings.
#[derive(Clone, Debug, PartialEq)]
pub struct Reconfiguration {
    pub at: f64,
    pub sets: Vec<String>,
}

/// `task --pause`: at `at` seconds, for `seconds`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pause {
    pub at: f64,
    pub seconds: f64,
}

/// Parses a credential without ever repeating its text: clap's own message for a bad value
/// quotes the value, and this one holds a secret.
#[derive(Clone)]
struct CredentialParser;

impl TypedValueParser for CredentialParser {
    type Value = Credential;

    fn parse_ref(
        &self,
        cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<Credential, clap::Error> {
        let name = arg.map_or_else(|| "--credential".to_string(), |a| a.to_string());
        let refuse = |why: String| {
            let mut cmd = cmd.clone();
            cmd.error(clap::error::ErrorKind::ValueValidation, format!("invalid value for '{name}': {why}"))
        };
        let text = value.to_str().ok_or_else(|| refuse("not valid UTF-8".into()))?;
        // A role is the server's to give (its credentials file or ROLE@ID:SECRET), not the client's
        // to claim: the same text on both ends would suggest it is.
        if text.split_once(':').is_some_and(|(name, _)| name.contains('@')) {
            return Err(refuse(
                "a role (ROLE@) is given by the server's credentials, not claimed by the client: give ID:SECRET".into(),
            ));
        }
        text.parse().map_err(|e: teleop_core::credential::CredentialError| refuse(e.to_string()))
    }
}

fn seconds(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(s) if s > 0.0 && s <= 3600.0 => Ok(s),
        Ok(_) => Err("must be in (0, 3600] seconds".into()),
        Err(e) => Err(e.to_string()),
    }
}

fn lost_after(text: &str) -> Result<Duration, String> {
    match text.parse::<f64>() {
        Ok(s) if (0.01..=600.0).contains(&s) => Ok(Duration::from_secs_f64(s)),
        Ok(_) => Err("must be in [0.01, 600] seconds".into()),
        Err(e) => Err(e.to_string()),
    }
}

fn millis(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(ms) if (0.0..=MAX_MS).contains(&ms) => Ok(ms),
        Ok(_) => Err(format!("must be in [0, {MAX_MS}] ms")),
        Err(e) => Err(e.to_string()),
    }
}

fn reorder_millis(text: &str) -> Result<f64, String> {
    match millis(text) {
        Ok(ms) if ms <= 0.0 => {
            Err(format!("must be above 0 (a datagram held back no longer is not reordered), at most {MAX_MS} ms"))
        }
        other => other,
    }
}

fn probability(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(p) if (0.0..=1.0).contains(&p) => Ok(p),
        Ok(_) => Err("must be a probability in [0, 1]".into()),
        Err(e) => Err(e.to_string()),
    }
}

fn session_id(text: &str) -> Result<u64, String> {
    u64::from_str_radix(text.trim_start_matches("0x"), 16).map_err(|e| format!("expected the session id in hex: {e}"))
}

fn reconfiguration(text: &str) -> Result<Reconfiguration, String> {
    let (t, sets) = text.split_once(':').ok_or("expected T:KEY=VALUE, e.g. 5:law.assist=false")?;
    let at: f64 = t.parse().map_err(|e| format!("the time {t:?}: {e}"))?;
    if !(at.is_finite() && at >= 0.0) {
        return Err("the time must be ≥ 0 s".into());
    }
    let sets = split_settings(sets);
    if let Some(bad) = sets.iter().find(|s| !s.contains('=')) {
        return Err(format!("{bad:?} is not KEY=VALUE"));
    }
    Ok(Reconfiguration { at, sets })
}

fn pause(text: &str) -> Result<Pause, String> {
    let parsed = text.split_once(':').and_then(|(a, b)| Some((a.parse::<f64>().ok()?, b.parse::<f64>().ok()?)));
    match parsed {
        Some((at, seconds)) if at >= 0.0 && seconds > 0.0 && at.is_finite() && seconds.is_finite() => {
            Ok(Pause { at, seconds })
        }
        _ => Err("expected T:SECONDS, e.g. 3:1".into()),
    }
}

/// Splits `a=1,b=[2,3]` at the commas outside brackets: `["a=1", "b=[2,3]"]`.
fn split_settings(text: &str) -> Vec<String> {
    let (mut out, mut cur, mut depth) = (Vec::new(), String::new(), 0i32);
    for c in text.chars() {
        match c {
            '[' => depth += 1,
            ']' => depth -= 1,
            ',' if depth == 0 => {
                out.push(std::mem::take(&mut cur));
                continue;
            }
            _ => {}
        }
        cur.push(c);
    }
    out.push(cur);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(args: &[&str]) -> Result<Cli, clap::Error> {
        Cli::try_parse_from(std::iter::once("teleop-client").chain(args.iter().copied()))
    }

    #[test]
    fn settings_split_at_commas_outside_arrays_and_bad_times_are_refused() {
        assert_eq!(split_settings("law.k_t=[16,16,16,16],law.ks=25"), ["law.k_t=[16,16,16,16]", "law.ks=25"]);
        assert_eq!(split_settings("law.assist=false"), ["law.assist=false"]);
        let cli = parse(&["run", "--credential", "a:bbbbbbbb", "--at", "2:law.k_t=[1,2,3,4],law.ks=3"]).unwrap();
        let Command::Run(run) = cli.command else { panic!("not run") };
        assert_eq!(run.at, [Reconfiguration { at: 2.0, sets: vec!["law.k_t=[1,2,3,4]".into(), "law.ks=3".into()] }]);
        for bad in ["law.ks=3", "x:law.ks=3", "-1:law.ks=3", "1:law.ks", "NaN:law.ks=1"] {
            assert!(parse(&["run", "--credential", "a:bbbbbbbb", "--at", bad]).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_bad_credential_is_refused_without_repeating_it() {
        let e = parse(&["run", "--credential", "demo:hunter2"]).unwrap_err();
        assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation);
        let text = e.to_string();
        assert!(text.contains("--credential") && text.contains("7 bytes"), "{text}");
        assert!(!text.contains("hunter2"), "the secret is repeated: {text}");
    }

    #[test]
    fn a_worker_parses_back_exactly_what_the_parent_parsed() {
        let cli = parse(&[
            "latency",
            "--server",
            "localhost:7711",
            "--credential",
            "demo:demo:secret with spaces",
            "--lost-after",
            "0.75",
            "--scenario",
            "my scenarios/x.toml",
            "--set",
            "law.ks=25",
            "--set",
            "law.k_t=[1,2,3,4]",
            "--duration",
            "2.5",
            "--clients",
            "7",
            "--processes",
            "2",
        ])
        .unwrap();
        let Command::Latency(latency) = cli.command else { panic!("not latency") };
        let worker = parse(&latency.clients.worker_args(4).iter().map(String::as_str).collect::<Vec<_>>()).unwrap();
        let Command::LatencyWorker(share) = worker.command else { panic!("not a worker") };
        assert_eq!(share, ClientsArgs { clients: 4, ..latency.clients });
    }

    #[test]
    fn the_stream_goes_via_an_ip_address_and_port_only() {
        let cli = parse(&["run", "--credential", "a:bbbbbbbb", "--stream-via", "[::1]:7702"]).unwrap();
        let Command::Run(run) = cli.command else { panic!("not run") };
        assert_eq!(run.stream_via, Some("[::1]:7702".parse().unwrap()));
        let Command::Run(run) = parse(&["run", "--credential", "a:bbbbbbbb"]).unwrap().command else { panic!() };
        assert_eq!(run.stream_via, None, "straight to the server unless told");
        for bad in ["localhost:7702", "127.0.0.1", "127.0.0.1:70000"] {
            let e = parse(&["run", "--credential", "a:bbbbbbbb", "--stream-via", bad]).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation, "{bad}");
            assert!(e.to_string().contains("--stream-via"), "{e}");
        }
    }

    fn proxy(args: &[&str]) -> Result<ProxyArgs, clap::Error> {
        let cli = parse(&[&["proxy", "--to", "127.0.0.1:7701"], args].concat())?;
        let Command::Proxy(p) = cli.command else { panic!("not proxy") };
        Ok(p)
    }

    #[test]
    fn the_proxys_flags_set_both_directions_and_the_up_and_down_ones_override_them() {
        let p = proxy(&["--delay-ms", "50", "--jitter-ms", "10", "--loss", "0.01", "--duplicate", "0.02"]).unwrap();
        let both = Impairment { delay_ms: 50.0, jitter_ms: 10.0, loss: 0.01, duplicate: 0.02, ..Impairment::default() };
        assert_eq!(p.impairments(), (both, both));
        assert_eq!(
            (p.listen, p.seed, p.max_in_flight, p.duration),
            ("127.0.0.1:7702".parse().unwrap(), 1, 65536, None)
        );
        let p = proxy(&[
            "--delay-ms",
            "50",
            "--loss",
            "0.01",
            "--reorder",
            "0.1",
            "--reorder-ms",
            "5",
            "--up-delay-ms",
            "5",
            "--down-jitter-ms",
            "2.5",
            "--down-loss",
            "0",
        ])
        .unwrap();
        let both = Impairment { delay_ms: 50.0, loss: 0.01, reorder: 0.1, reorder_ms: 5.0, ..Impairment::default() };
        let (up, down) = p.impairments();
        assert_eq!(up, Impairment { delay_ms: 5.0, ..both });
        assert_eq!(down, Impairment { jitter_ms: 2.5, loss: 0.0, ..both });
    }

    #[test]
    fn the_proxys_bad_values_are_refused_naming_their_flag() {
        let cases: &[(&[&str], &str)] = &[
            (&["--loss", "2"], "--loss"),
            (&["--up-loss", "-0.1"], "--up-loss"),
            (&["--duplicate", "NaN"], "--duplicate"),
            (&["--delay-ms", "10000.1"], "--delay-ms"),
            (&["--down-delay-ms", "inf"], "--down-delay-ms"),
            (&["--jitter-ms", "-1"], "--jitter-ms"),
            (&["--up-jitter-ms", "x"], "--up-jitter-ms"),
            (&["--reorder", "0.1", "--reorder-ms", "0"], "--reorder-ms"),
            (&["--reorder", "0.1"], "--reorder-ms"),
            (&["--listen", "localhost:7702"], "--listen"),
            (&["--max-in-flight", "0"], "--max-in-flight"),
            (&["--max-in-flight", "65537"], "--max-in-flight"),
            (&["--duration", "0"], "--duration"),
            (&["--seed", "-1"], "--seed"),
        ];
        for (args, flag) in cases {
            let e = proxy(args).unwrap_err();
            assert!(e.to_string().contains(flag), "{args:?}: {e}");
        }
        assert!(proxy(&["--reorder-ms", "3"]).is_ok(), "a hold without a probability is harmless");
        let e = parse(&["proxy", "--to", "localhost"]).unwrap_err();
        assert!(e.to_string().contains("expected HOST:PORT"), "{e}");
        let e = parse(&["proxy", "--loss", "0.1"]).unwrap_err();
        assert!(e.to_string().contains("--to <HOST:PORT>"), "{e}");
    }

    #[test]
    fn server_addresses_are_checked_for_their_form_when_parsed() {
        for ok in ["localhost:7700", "[::1]:7700", "127.0.0.1:7700"] {
            assert!(parse(&["run", "--credential", "a:bbbbbbbb", "--server", ok]).is_ok(), "{ok}");
        }
        for bad in ["localhost", "::1:7700", "host:99999"] {
            let e = parse(&["run", "--credential", "a:bbbbbbbb", "--server", bad]).unwrap_err();
            assert_eq!(e.kind(), clap::error::ErrorKind::ValueValidation, "{bad}");
        }
    }
}
