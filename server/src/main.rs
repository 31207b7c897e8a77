//! `teleop-server`: headless simulation, plots and stability sweeps of the Chapter 4 laws.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use teleop_core::sim::{self, scenario, Scenario};

#[derive(Parser)]
#[command(name = "teleop-server", version, about = "Networked teleoperation server — Chapter 4 MIF/UMIF coordination laws", long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum ImageFormat {
    Png,
    Svg,
}

impl From<ImageFormat> for teleop_server::plot::Format {
    fn from(f: ImageFormat) -> Self {
        match f {
            ImageFormat::Png => teleop_server::plot::Format::Png,
            ImageFormat::Svg => teleop_server::plot::Format::Svg,
        }
    }
}

#[derive(Subcommand)]
enum Command {
    /// Run a master+slave session headless from a scenario, record it to MCAP, plot it and
    /// print a summary.
    Simulate {
        /// A scenario file (.toml) or the name of a built-in one (see `scenarios`).
        #[arg(default_value = scenario::DEFAULT_SCENARIO)]
        scenario: String,
        /// Override the servo rate (Hz).
        #[arg(long)]
        rate: Option<f64>,
        /// Override the duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Recording path (default: the scenario's, else out/<name>.mcap).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Do not write a recording.
        #[arg(long)]
        no_record: bool,
        /// Directory for the figures (default: out/<name>/).
        #[arg(long)]
        plots: Option<PathBuf>,
        /// Do not draw figures.
        #[arg(long)]
        no_plots: bool,
        #[arg(long, value_enum, default_value_t = ImageFormat::Png)]
        format: ImageFormat,
        /// Print the summary as JSON instead of text.
        #[arg(long)]
        json: bool,
        /// Override any scenario value, e.g. `--set law.ks=30 --set run.coulomb=sgn`
        /// (repeatable; values are TOML).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
        /// No progress bar.
        #[arg(long, short)]
        quiet: bool,
    },
    /// Draw the thesis' figures (4.2–4.16) from a recording.
    Plot {
        /// The recording (.mcap) written by `simulate`.
        recording: PathBuf,
        /// A second recording to overlay on the desired-path figure (e.g. assist off vs on).
        #[arg(long)]
        compare: Option<PathBuf>,
        /// Output directory (default: next to the recording, named after it).
        #[arg(long)]
        out: Option<PathBuf>,
        #[arg(long, value_enum, default_value_t = ImageFormat::Png)]
        format: ImageFormat,
    },
    /// Run scenarios at several servo rates and print the stability table.
    Sweep {
        /// Scenario files or built-in names (default: every built-in).
        scenarios: Vec<String>,
        /// Servo rates (Hz), comma-separated.
        #[arg(long, value_delimiter = ',', default_values_t = vec![1000.0, 2000.0, 5000.0, 10000.0, 20000.0])]
        rates: Vec<f64>,
        /// Override the duration (s).
        #[arg(long)]
        duration: Option<f64>,
        /// Print JSON lines instead of a Markdown table.
        #[arg(long)]
        json: bool,
        /// Override any scenario value (repeatable; see `simulate --help`).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        sets: Vec<String>,
    },
    /// Serve sessions to remote masters: control over TCP, streaming over UDP, one servo thread.
    Serve {
        /// Control (TCP) address.
        #[arg(long, default_value = "127.0.0.1:7700")]
        control: std::net::SocketAddr,
        /// Streaming (UDP) address.
        #[arg(long, default_value = "127.0.0.1:7701")]
        stream: std::net::SocketAddr,
        /// Servo rate (Hz); sessions' scenarios must run at it.
        #[arg(long, default_value_t = 1000.0)]
        rate: f64,
        #[arg(long, default_value_t = 64)]
        max_sessions: usize,
        /// Watchdog timeout (ms) without master input before the safe state.
        #[arg(long, default_value_t = 30.0)]
        watchdog_ms: f64,
        /// A credential clients may join with, ID:SECRET (repeatable; needed unless only
        /// `--local` sessions are served).
        #[arg(long = "credential", value_name = "ID:SECRET", required_unless_present = "locals")]
        credentials: Vec<String>,
        /// Turn on the local zero-copy path (iceoryx2 shared memory): arm drivers, local
        /// haptic devices and local observers on this host.
        #[arg(long)]
        shm: bool,
        #[command(flatten)]
        shm_args: teleop_server::shm::sim::ShmArgs,
        /// An arm driver remote masters may name as their slave (`slave.driver`); repeatable;
        /// implies --shm.
        #[arg(long = "driver", value_name = "NAME")]
        drivers: Vec<String>,
        /// Start a session from this scenario (file or built-in name) whose master is a local
        /// device (`master.device`), its slave simulated or an arm driver; repeatable; implies
        /// --shm.
        #[arg(long = "local", value_name = "SCENARIO")]
        locals: Vec<String>,
        /// Try real-time scheduling, CPU affinity and locked memory for the servo thread.
        #[arg(long)]
        realtime: bool,
        /// Stop after this many seconds (default: run until killed).
        #[arg(long)]
        duration: Option<f64>,
        /// Record every session to DIR/session-<id>.mcap.
        #[arg(long, value_name = "DIR")]
        record: Option<PathBuf>,
        /// Seconds a session whose connection was lost waits (in the safe state) to be resumed.
        #[arg(long, default_value_t = 10.0)]
        grace_s: f64,
        /// Serve metrics in the Prometheus text format at http://ADDR/metrics (e.g. 127.0.0.1:9700).
        #[arg(long, value_name = "ADDR")]
        metrics: Option<std::net::SocketAddr>,
        /// Spin this many µs before each servo deadline instead of sleeping (a busy core for
        /// that long every period; absorbs wake-up latency — for a core given to the server).
        #[arg(long, default_value_t = 0.0)]
        spin_us: f64,
        /// Publish every session's state on ROS 2 (CRTK topics) in this DDS domain
        /// (ROS_DOMAIN_ID, 0..=232); off without it.
        #[arg(long, value_name = "ID")]
        ros2_domain: Option<u16>,
        /// Samples per second per ROS 2 topic.
        #[arg(long, default_value_t = 100.0, value_name = "HZ")]
        ros2_rate: f64,
        /// The ROS 2 namespace the sessions' topics go under.
        #[arg(long, default_value = "/teleop", value_name = "NS")]
        ros2_namespace: String,
        /// A ROS 2 arm (its CRTK namespace, e.g. /wam) remote masters may name as their slave
        /// (`slave.ros2`); repeatable; needs --ros2-domain, implies --shm.
        #[arg(long = "ros2-arm", value_name = "NS", requires = "ros2_domain")]
        ros2_arms: Vec<String>,
        /// Offer session control as ROS 2 services (set_assist, reconfigure), mapped onto DDS
        /// as the RMW of your ROS 2 nodes expects (enhanced: rmw_fastrtps_cpp, ROS 2's
        /// default; cyclone: rmw_cyclonedds_cpp). Off without it: DDS has no access control of
        /// its own, so anyone on the domain could change any session's law.
        #[arg(long, value_enum, value_name = "MAPPING", requires = "ros2_domain")]
        ros2_services: Option<teleop_server::ros2::control::ServiceMapping>,
    },
    /// Measure the servo loop: period jitter and overruns with N sessions at each rate, beside a
    /// naive relative-sleep loop, and the most sessions stepped without overruns.
    BenchServo {
        #[arg(long, value_delimiter = ',', default_values_t = vec![1000.0, 10000.0])]
        rates: Vec<f64>,
        #[arg(long, value_delimiter = ',', default_values_t = vec![1usize, 16, 64, 256])]
        sessions: Vec<usize>,
        /// Seconds per measurement.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Also search for the most sessions without overruns at each rate.
        #[arg(long)]
        find_max: bool,
        #[arg(long)]
        realtime: bool,
        /// Spin this many µs before each deadline (as `serve --spin-us`); 0 sleeps.
        #[arg(long, default_value_t = 0.0)]
        spin_us: f64,
    },
    /// Simulate an arm and its driver on the local path: the scenario's slave arm in its
    /// environment, in a process and on a clock of its own, measured like a real arm (joints
    /// and a wrist force sensor) and driven by the server's torque commands.
    DriverSim {
        #[command(flatten)]
        args: teleop_server::shm::sim::SimArgs,
    },
    /// Simulate a haptic device and its operator on the local path: the scenario's master arm
    /// pushed by its simulated hand, rendering the force the server sends.
    DeviceSim {
        #[command(flatten)]
        args: teleop_server::shm::sim::SimArgs,
    },
    /// Watch a session's ticks on the local path, as a local observer (a monitor or an extra
    /// recorder would subscribe the same way); never disturbs the servo loop.
    ShmObserve {
        /// The session's id (hex, as `serve` prints it).
        #[arg(long)]
        session: String,
        /// Stop after this many seconds.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Print every Nth tick.
        #[arg(long, default_value_t = 100)]
        every: u64,
        #[command(flatten)]
        shm_args: teleop_server::shm::sim::ShmArgs,
    },
    /// Measure the local path: round trips between two processes over a bare iceoryx2
    /// publish–subscribe and blackboard ping-pong (the baselines), the servo side's driver
    /// ports, and the same messages over loopback UDP; then servo period jitter with an arm
    /// driver and a device attached, beside a naive sleep loop and the servo loop alone.
    BenchShm {
        /// Timed round trips per exchange (after 1000 to warm up).
        #[arg(long, default_value_t = 20000)]
        round_trips: u64,
        /// Servo rates for the jitter runs (Hz); none: skip them.
        #[arg(long, value_delimiter = ',', default_values_t = vec![1000.0, 10000.0])]
        rates: Vec<f64>,
        /// Seconds per jitter run.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
        /// Directory of iceoryx2's management files (the bench uses a prefix of its own).
        #[arg(long, default_value = "/tmp/iceoryx2")]
        shm_root: PathBuf,
    },
    /// The echoing side of `bench-shm` (started by it).
    #[command(hide = true)]
    BenchShmPeer {
        #[arg(long, value_enum)]
        kind: teleop_server::shm::bench::Exchange,
        #[arg(long)]
        udp_port: Option<u16>,
        #[command(flatten)]
        shm_args: teleop_server::shm::sim::ShmArgs,
    },
    /// List the built-in scenarios, or print one as TOML.
    Scenarios {
        /// Print this scenario's TOML.
        #[arg(long)]
        show: Option<String>,
    },
}

/// The recording of a run on its own thread (its directory created), if there is to be one.
fn open_recording<M: teleop_server::record::Recorded>(
    record: bool,
    path: &Path,
    scenario_toml: &str,
    rate_hz: f64,
) -> Result<Option<teleop_server::record::RecorderThread<M>>> {
    if !record {
        return Ok(None);
    }
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let rec = teleop_server::record::Recorder::<M>::create_for(path, scenario_toml, rate_hz)
        .with_context(|| format!("cannot record to {}", path.display()))?;
    Ok(Some(teleop_server::record::RecorderThread::start(rec)?))
}

/// The task recordings `plot` knows, told by their main topic.
#[derive(Clone, Copy)]
enum TaskRecording {
    Grasp,
    Continuum,
    ContinuumGrasp,
}

impl TaskRecording {
    fn of(path: &Path) -> Option<Self> {
        use teleop_server::record;
        if record::continuum::is_continuum_recording(path) {
            Some(Self::Continuum)
        } else if record::continuum_grasp::is_continuum_grasp_recording(path) {
            Some(Self::ContinuumGrasp)
        } else {
            record::grasp::is_grasp_recording(path).then_some(Self::Grasp)
        }
    }

    /// Reads the recording and draws its figures into `dir`.
    fn figures(self, path: &Path, dir: &Path, format: ImageFormat) -> Result<Vec<PathBuf>> {
        use teleop_server::{plot, record};
        let format = format.into();
        match self {
            Self::Grasp => plot::grasp::figures(&record::grasp::read(path)?, dir, format),
            Self::Continuum => plot::continuum::figures(&record::continuum::read(path)?, dir, format),
            Self::ContinuumGrasp => plot::continuum_grasp::figures(&record::continuum_grasp::read(path)?, dir, format),
        }
    }
}

/// A task's scenario argument: one of its built-ins, or a file its `is_task` recognises.
struct TaskKind {
    builtin: fn(&str) -> Option<&'static str>,
    is_task: fn(&str) -> bool,
}

const GRASP: TaskKind =
    TaskKind { builtin: teleop_core::grasp::scenario::builtin, is_task: teleop_core::grasp::scenario::is_grasp };
const CONTINUUM: TaskKind = TaskKind {
    builtin: teleop_core::continuum::scenario::builtin,
    is_task: teleop_core::continuum::scenario::is_continuum,
};

const CONTINUUM_GRASP: TaskKind = TaskKind {
    builtin: teleop_core::continuum::grasp::builtin,
    is_task: teleop_core::continuum::grasp::is_continuum_grasp,
};

/// The continuum whole-arm grasp, headless: recorded to `out/<name>.mcap`, figures drawn from
/// the recording into `out/<name>/`, the summary printed; false unless the grasp completed
/// (the scenario's `goal`).
fn simulate_continuum_grasp(
    arg: &str,
    sets: &[String],
    rate: Option<f64>,
    duration: Option<f64>,
    json: bool,
    quiet: bool,
    o: ContinuumOutputs,
) -> Result<bool> {
    use teleop_core::continuum::grasp::{run, GraspScenario, GraspTick};
    use teleop_server::record::continuum_grasp::{self as grasp_record, GraspRecording};
    let text = CONTINUUM_GRASP.text(arg, sets)?;
    let mut sc = GraspScenario::from_toml(&text).with_context(|| format!("scenario {arg}"))?;
    if let Some(r) = rate {
        sc.run.rate_hz = r;
    }
    if let Some(d) = duration {
        sc.run.duration = d;
    }
    sc.validate().context("with --rate/--duration")?;
    let ticks = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let bar = (!quiet && !json).then(|| styled_bar(ticks, "grasp (at most) [{bar:40}] {percent:>3}% {eta}"));
    let out_dir = o.out.clone().unwrap_or_else(|| PathBuf::from("out"));
    let path = out_dir.join(format!("{}.mcap", sc.name));
    let rec = open_recording::<GraspTick>(!o.no_record, &path, &sc.to_toml(), sc.run.rate_hz)?;
    let mut kept = Vec::new();
    let summary = run(&sc, |t| {
        if t.k % 500 == 0 {
            if let Some(b) = &bar {
                b.set_position(t.k);
            }
        }
        match &rec {
            Some(r) => r.send(*t),
            None if !o.no_plots => kept.push(*t),
            None => {}
        }
    });
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    let mut written = Vec::new();
    let recording = match rec {
        Some(r) => {
            r.finish(&summary)?;
            written.push(path.clone());
            // The figures come from the file, as `plot` would draw them.
            (!o.no_plots).then(|| grasp_record::read(&path)).transpose()?
        }
        None => (!o.no_plots).then(|| GraspRecording {
            scenario: sc.clone(),
            summary: Some(summary.clone()),
            ticks: kept,
            events: Vec::new(),
        }),
    };
    if let Some(recording) = recording {
        let dir = o.plots.clone().unwrap_or_else(|| out_dir.join(&sc.name));
        written.extend(teleop_server::plot::continuum_grasp::figures(&recording, &dir, o.format.into())?);
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!("{}: {}", sc.name, sc.description);
        println!("{summary}");
        println!("completed     {}", if summary.completed(&sc.goal) { "yes" } else { "no" });
        if !written.is_empty() {
            println!("wrote {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
        }
    }
    Ok(summary.completed(&sc.goal))
}

impl TaskKind {
    fn names(&self, arg: &str) -> bool {
        (self.builtin)(arg).is_some() || std::fs::read_to_string(arg).is_ok_and(|t| (self.is_task)(&t))
    }

    /// The scenario's text with the `--set` overrides applied.
    fn text(&self, arg: &str, sets: &[String]) -> Result<String> {
        let text = match (self.builtin)(arg) {
            Some(t) => t.to_string(),
            None => std::fs::read_to_string(arg).with_context(|| format!("cannot read scenario file {arg}"))?,
        };
        scenario::apply_sets(&text, sets).with_context(|| format!("scenario {arg} with --set overrides"))
    }
}

/// A grasp scenario: a built-in grasp name, or a file that says `task = "grasp"`.
fn is_grasp_scenario(arg: &str) -> bool {
    GRASP.names(arg)
}

/// A continuum scenario: a built-in name, or a file that says `task = "continuum-table"`.
fn is_continuum_scenario(arg: &str) -> bool {
    CONTINUUM.names(arg)
}

fn load_continuum(arg: &str, sets: &[String]) -> Result<teleop_core::continuum::ContinuumScenario> {
    teleop_core::continuum::ContinuumScenario::from_toml(&CONTINUUM.text(arg, sets)?)
        .with_context(|| format!("scenario {arg}"))
}

/// Where a continuum run's recordings and figures go.
struct ContinuumOutputs {
    /// The recordings' directory (default `out/`): `<name>-<controller>.mcap` each.
    out: Option<PathBuf>,
    no_record: bool,
    plots: Option<PathBuf>,
    no_plots: bool,
    format: ImageFormat,
}

/// Table 3.1: the three controllers on the continuum plant, their measures beside the thesis';
/// each run recorded to MCAP, figures 3.3–3.8 drawn from the recordings.
fn simulate_continuum(
    arg: &str,
    sets: &[String],
    rate: Option<f64>,
    duration: Option<f64>,
    json: bool,
    quiet: bool,
    o: ContinuumOutputs,
) -> Result<()> {
    use teleop_core::continuum::{run, table, ContinuumTick, Which};
    use teleop_server::record::continuum::ContinuumRecording;
    let mut sc = load_continuum(arg, sets)?;
    if let Some(r) = rate {
        sc.run.rate_hz = r;
    }
    if let Some(d) = duration {
        sc.run.duration = d;
    }
    sc.validate().context("with --rate/--duration")?;
    let ticks = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let bar = (!quiet && !json).then(|| styled_bar(3 * ticks, "{msg:24} [{bar:40}] {percent:>3}% {eta}"));
    let out_dir = o.out.clone().unwrap_or_else(|| PathBuf::from("out"));
    let plot_dir = o.plots.clone().unwrap_or_else(|| out_dir.join(&sc.name));
    let mut runs = Vec::new();
    let mut written = Vec::new();
    for which in Which::ALL {
        if let Some(b) = &bar {
            b.set_message(which.label());
        }
        let path = out_dir.join(format!("{}-{}.mcap", sc.name, which.slug()));
        let rec = open_recording::<ContinuumTick>(!o.no_record, &path, &sc.to_toml(), sc.run.rate_hz)?;
        let mut kept = Vec::new();
        let summary = run(&sc, which, |t| {
            if t.k % 500 == 0 {
                if let Some(b) = &bar {
                    b.inc(500);
                }
            }
            match &rec {
                Some(r) => r.send(*t),
                None if !o.no_plots => kept.push(*t),
                None => {}
            }
        });
        let recording = match rec {
            Some(r) => {
                r.finish(&summary)?;
                written.push(path.clone());
                // The figures come from the file, as `plot` would draw them.
                (!o.no_plots).then(|| teleop_server::record::continuum::read(&path)).transpose()?
            }
            None => (!o.no_plots).then(|| ContinuumRecording {
                scenario: sc.clone(),
                summary: Some(summary.clone()),
                ticks: kept,
                events: Vec::new(),
            }),
        };
        if let Some(recording) = recording {
            written.extend(teleop_server::plot::continuum::figures(&recording, &plot_dir, o.format.into())?);
        }
        runs.push(summary);
    }
    if let Some(b) = bar {
        b.finish_and_clear();
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&runs)?);
        return Ok(());
    }
    println!(
        "{} — {} s at {} Hz
",
        sc.name, sc.run.duration, sc.run.rate_hz
    );
    print!("{}", table(&runs));
    println!();
    let (pid, rise, nn) = (&runs[0], &runs[1], &runs[2]);
    println!(
        "ratios M_e: PID / without f̂ = {:.2} (thesis {:.2}), without / with f̂ = {:.2} (thesis {:.2})",
        pid.m_e / rise.m_e,
        2.8357e3 / 256.2135,
        rise.m_e / nn.m_e,
        256.2135 / 58.2223
    );
    if !written.is_empty() {
        println!("wrote {}", written.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", "));
    }
    for r in &runs {
        println!(
            "{:18} max |e₁| over the last {} s {:.3} cm; valves at a limit on {} ticks; max ‖Ŵ‖ {:.3e}, ‖V̂‖ {:.3e}, ‖f̂‖ {:.3e}{}",
            r.controller.label(),
            r.tail,
            r.e1_max_tail,
            r.saturated_ticks,
            r.w_norm_max,
            r.v_norm_max,
            r.f_hat_max,
            r.failed.as_ref().map(|f| format!("; FAILED: {f}")).unwrap_or_default()
        );
    }
    Ok(())
}

fn load_grasp(arg: &str, sets: &[String]) -> Result<teleop_core::grasp::GraspScenario> {
    teleop_core::grasp::GraspScenario::from_toml(&GRASP.text(arg, sets)?).with_context(|| format!("scenario {arg}"))
}

struct GraspOptions {
    rate: Option<f64>,
    duration: Option<f64>,
    out: Option<PathBuf>,
    no_record: bool,
    plots: Option<PathBuf>,
    no_plots: bool,
    format: ImageFormat,
    json: bool,
    quiet: bool,
}

/// `simulate` for a grasp scenario: the run, its recording, figures 2.3–2.6 and the summary.
fn simulate_grasp(arg: &str, sets: &[String], o: GraspOptions) -> Result<bool> {
    use teleop_core::grasp;
    let mut sc = load_grasp(arg, sets)?;
    if let Some(r) = o.rate {
        sc.run.rate_hz = r;
    }
    if let Some(d) = o.duration {
        sc.run.duration = d;
    }
    sc.validate().context("after the command-line overrides")?;
    let record = sc.record.enabled && !o.no_record;
    let path = o.out.unwrap_or_else(|| sc.record_path());
    let total = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let pb = progress_bar(total, o.quiet || o.json, &sc.name);
    let recorder = open_recording::<grasp::GraspTick>(record, &path, &sc.to_toml(), sc.run.rate_hz)?;
    let summary = grasp::run(
        &sc,
        |t| {
            if let Some(r) = &recorder {
                r.send(*t);
            }
        },
        |k| pb.set_position(k),
    );
    pb.finish_and_clear();
    if let Some(r) = recorder {
        let n = r.finish(&summary).context("finishing the recording")?;
        if !o.json {
            println!("recording     {} ({n} ticks on {})", path.display(), teleop_server::record::grasp::TOPIC);
        }
        if !o.no_plots {
            let dir = o.plots.unwrap_or_else(|| path.with_extension(""));
            let rec = teleop_server::record::grasp::read(&path)?;
            let files = teleop_server::plot::grasp::figures(&rec, &dir, o.format.into())?;
            if !o.json {
                println!("figures       {} files in {}", files.len(), dir.display());
            }
        }
    }
    if o.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{summary}");
    }
    Ok(summary.completed())
}

fn load_scenario_with(arg: &str, sets: &[String]) -> Result<Scenario> {
    Ok(teleop_server::scenarios::load(arg, sets)?)
}

fn load_scenario(arg: &str) -> Result<Scenario> {
    Ok(teleop_server::scenarios::load(arg, &[])?)
}

fn apply_overrides(sc: &mut Scenario, rate: Option<f64>, duration: Option<f64>) -> Result<()> {
    if let Some(r) = rate {
        sc.run.rate_hz = r;
    }
    if let Some(d) = duration {
        sc.run.duration = d;
        sc.run.tail = sc.run.tail.min(d / 2.0);
    }
    sc.validate().context("after the command-line overrides")?;
    Ok(())
}

fn progress_bar(total: u64, quiet: bool, label: &str) -> indicatif::ProgressBar {
    if quiet {
        return indicatif::ProgressBar::hidden();
    }
    let pb = styled_bar(total, "{msg} [{bar:40.cyan/blue}] {pos}/{len} ticks ({eta})");
    pb.set_message(label.to_string());
    pb
}

/// A progress bar of `total` steps drawn by `template` (the project's one bar style).
fn styled_bar(total: u64, template: &str) -> indicatif::ProgressBar {
    let pb = indicatif::ProgressBar::new(total);
    pb.set_style(indicatif::ProgressStyle::with_template(template).expect("a valid template").progress_chars("=> "));
    pb
}

#[allow(clippy::too_many_arguments)]
fn simulate(
    arg: &str,
    rate: Option<f64>,
    duration: Option<f64>,
    out: Option<PathBuf>,
    no_record: bool,
    plots: Option<PathBuf>,
    no_plots: bool,
    format: ImageFormat,
    json: bool,
    quiet: bool,
    sets: &[String],
) -> Result<bool> {
    let mut sc = load_scenario_with(arg, sets)?;
    apply_overrides(&mut sc, rate, duration)?;
    let record = sc.record.enabled && !no_record;
    let path = out.unwrap_or_else(|| sc.record_path());
    let total = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let pb = progress_bar(total, quiet || json, &sc.name);

    let recorder = open_recording::<sim::Tick>(record, &path, &sc.to_toml(), sc.run.rate_hz)?;
    let summary = sim::run(
        &sc,
        |t| {
            if let Some(r) = &recorder {
                r.send(*t);
            }
        },
        |k| pb.set_position(k),
    );
    pb.finish_and_clear();
    if let Some(r) = recorder {
        let n = r.finish(&summary).context("finishing the recording")?;
        if !json {
            println!("recording     {} ({n} ticks on {})", path.display(), teleop_server::record::TICK_TOPIC);
        }
        if !no_plots {
            let dir = plots.unwrap_or_else(|| path.with_extension(""));
            let rec = teleop_server::record::read(&path)?;
            let files = teleop_server::plot::figures(&rec, None, &dir, format.into())?;
            if !json {
                println!("figures       {} files in {}", files.len(), dir.display());
            }
        }
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{summary}");
    }
    Ok(summary.completed())
}

fn sweep(args: &[String], rates: &[f64], duration: Option<f64>, json: bool, sets: &[String]) -> Result<()> {
    let names: Vec<String> =
        if args.is_empty() { scenario::BUILTIN.iter().map(|(n, _)| n.to_string()).collect() } else { args.to_vec() };
    if !json {
        println!("| scenario | rate (Hz) | result | max ‖e11‖ tail (m) | max ‖e12‖ tail (m) | min ∫passivity (J) | ξ₁ radius mean ± std (m) | master travel (m) |");
        println!("|---|---:|---|---:|---:|---:|---:|---:|");
    }
    for name in &names {
        for &rate in rates {
            let mut sc = load_scenario_with(name, sets)?;
            apply_overrides(&mut sc, Some(rate), duration)?;
            let s = sim::run(&sc, |_| {}, |_| {});
            if json {
                println!("{}", serde_json::to_string(&s)?);
            } else {
                let result = match &s.stopped_early {
                    None => s.verdict().to_string(),
                    Some(why) => format!("**diverged**: {why}"),
                };
                let radius = if s.xi_radius_mean_tail.is_finite() {
                    format!("{:.4} ± {:.4}", s.xi_radius_mean_tail, s.xi_radius_std_tail)
                } else {
                    "—".to_string()
                };
                let err = |v: f64| if v.is_finite() { format!("{v:.2e}") } else { "—".to_string() };
                println!(
                    "| {} | {} | {} | {} | {} | {:.3e} | {} | {:.2} |",
                    s.scenario,
                    rate,
                    result,
                    err(s.e11_max_tail),
                    err(s.e12_max_tail),
                    s.passivity_min,
                    radius,
                    s.master_travel
                );
            }
        }
    }
    Ok(())
}

#[allow(clippy::too_many_arguments)]
struct ServeOptions {
    local: Option<teleop_server::serve::LocalConfig>,
    locals: Vec<Scenario>,
    realtime: bool,
    duration: Option<f64>,
    record: Option<PathBuf>,
    grace: std::time::Duration,
    metrics: Option<std::net::SocketAddr>,
    spin_ns: u64,
    ros2: Option<teleop_server::ros2::Ros2Config>,
}

/// `--spin-us` checked against the period it must fit in.
fn spin_ns(spin_us: f64, rate: f64) -> Result<u64> {
    if !(spin_us >= 0.0 && spin_us * 1e-6 * rate <= 1.0) {
        bail!("--spin-us must be in [0, one period = {:.0} µs]", 1e6 / rate);
    }
    Ok((spin_us * 1e3).round() as u64)
}

fn serve(
    control: std::net::SocketAddr,
    stream: std::net::SocketAddr,
    rate: f64,
    max_sessions: usize,
    watchdog_ms: f64,
    credentials: &[String],
    opts: ServeOptions,
) -> Result<()> {
    let ServeOptions { local, locals, realtime, duration, record, grace, metrics, spin_ns, ros2 } = opts;
    use std::sync::atomic::Ordering::Relaxed;
    use teleop_core::remote::WatchdogConfig;
    use teleop_server::serve::{Server, ServerConfig};
    if !(10.0..=scenario::MAX_RATE_HZ).contains(&rate) {
        bail!("--rate must be in [10, {}] Hz", scenario::MAX_RATE_HZ);
    }
    if !(watchdog_ms > 0.0 && watchdog_ms.is_finite()) {
        bail!("--watchdog-ms must be > 0");
    }
    if max_sessions == 0 || max_sessions > 4096 {
        bail!("--max-sessions must be in 1..=4096");
    }
    let credentials = credentials
        .iter()
        .map(|c| {
            c.split_once(':')
                .filter(|(id, secret)| !id.is_empty() && secret.len() >= 8)
                .map(|(id, secret)| (id.to_string(), secret.as_bytes().to_vec()))
                .with_context(|| {
                    format!("--credential {c:?}: expected ID:SECRET with a secret of at least 8 characters")
                })
        })
        .collect::<Result<Vec<_>>>()?;
    let ticks = ((watchdog_ms * 1e-3 * rate).round() as u32).max(1);
    let srv = Server::start(ServerConfig {
        control,
        stream,
        rate_hz: rate,
        max_sessions,
        watchdog: WatchdogConfig { timeout: ticks, ramp: ticks },
        credentials,
        realtime,
        grace,
        record_dir: record,
        servo_thread_hook: None,
        metrics,
        spin_ns,
        local: local.clone(),
        ros2: ros2.clone(),
    })
    .context("cannot start the server")?;
    if let Some(r) = &ros2 {
        println!("ROS 2: DDS domain {}, topics under {}/session_<id>/ at {} Hz", r.domain_id, r.namespace, r.rate_hz);
    }
    println!("serving: control tcp://{} stream udp://{} at {rate} Hz", srv.control_addr, srv.stream_addr);
    if let Some(l) = &local {
        println!(
            "local path: iceoryx2 root {} prefix {}; drivers offered to remote masters: {}",
            l.shm.root.display(),
            l.shm.prefix,
            if l.drivers.is_empty() { "none".to_string() } else { l.drivers.join(", ") }
        );
    }
    for sc in locals {
        let master = match (&sc.master.device, &sc.master.ros2) {
            (Some(d), _) => format!("device {d}"),
            (_, Some(ns)) => format!("ROS 2 device {ns}"),
            _ => "?".into(),
        };
        let slave = match (&sc.slave.driver, &sc.slave.ros2) {
            (Some(d), _) => format!("driver {d}"),
            (_, Some(ns)) => format!("ROS 2 arm {ns}"),
            _ => "simulated".into(),
        };
        let what = format!("master {master}, slave {slave}");
        let name = sc.name.clone();
        match srv.start_local(sc) {
            Ok(id) => println!("local session {id:016x} ({name}): {what}"),
            Err(e) => {
                srv.stop();
                bail!("cannot start the local session {name}: {e}");
            }
        }
    }
    if let Some(m) = srv.metrics_addr {
        println!("metrics: http://{m}/metrics");
    }
    if realtime && !srv.realtime_refused.is_empty() {
        eprintln!("warning: the servo thread runs without {} (carrying on)", srv.realtime_refused.join(", "));
    }
    let start = std::time::Instant::now();
    let mut last_ticks = 0;
    stop_on_signals();
    loop {
        // A second between live lines, cut short by SIGINT or SIGTERM: the server then stops
        // properly — every session ended, every recording closed, every port let go.
        for _ in 0..10 {
            if STOP.load(std::sync::atomic::Ordering::Relaxed) {
                break;
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        if STOP.load(std::sync::atomic::Ordering::Relaxed) {
            eprintln!("stopping");
            break;
        }
        let st = srv.servo_stats();
        let ticks = st.ticks.load(Relaxed);
        let c = srv.counters();
        let rtt = srv.rtt();
        println!(
            "sessions {:3} (failed {})  ticks/s {:6}  overruns {:5}  work mean {:6.0} max {:7} ns  wake-up late p99 {:6} max {:7} ns  rx {:8} accepted {:8} late {:5} lost {:5} tx {:8} outbox drops {}  client RTT (since start) p50 {:.1} p99 {:.1} µs",
            srv.active_sessions(),
            st.sessions_failed.load(Relaxed),
            ticks - last_ticks,
            st.overruns.load(Relaxed),
            st.compute_ns_sum.load(Relaxed) as f64 / ticks.max(1) as f64,
            st.compute_ns_max.load(Relaxed),
            st.wake_late.snapshot().quantile(0.99),
            st.wake_late_ns_max.load(Relaxed),
            c.received.load(Relaxed),
            c.accepted.load(Relaxed),
            c.late.load(Relaxed),
            c.skipped.load(Relaxed),
            c.sent.load(Relaxed),
            srv.outbox_dropped(),
            rtt.quantile(0.5) as f64 / 1e3,
            rtt.quantile(0.99) as f64 / 1e3,
        );
        if let Some(r) = srv.ros2_stats() {
            println!(
                "ros2: ticks published {}  dropped (queue full) {}  failed publications {}  service requests {} (failed {})",
                r.published.load(Relaxed),
                r.dropped.load(Relaxed),
                r.failed.load(Relaxed),
                r.requests.load(Relaxed),
                r.requests_failed.load(Relaxed)
            );
            for g in srv.ros2_gateways() {
                let s = &g.stats;
                println!(
                    "ros2 {} {}: measurements {}  refused {}  commands {}  failed {}",
                    if g.kind == teleop_server::ros2::gateway::Kind::Arm { "arm" } else { "device" },
                    g.namespace,
                    s.measured.load(Relaxed),
                    s.refused.load(Relaxed),
                    s.commanded.load(Relaxed),
                    s.failed.load(Relaxed)
                );
            }
        }
        last_ticks = ticks;
        if duration.is_some_and(|d| start.elapsed().as_secs_f64() >= d) {
            break;
        }
    }
    let dropped: Vec<String> =
        srv.counters().dropped.lock().expect("lock").iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!("dropped: {}", if dropped.is_empty() { "none".to_string() } else { dropped.join(", ") });
    srv.stop();
    Ok(())
}

fn bench_servo(
    rates: &[f64],
    sessions: &[usize],
    seconds: f64,
    find_max: bool,
    realtime: bool,
    spin_us: f64,
) -> Result<()> {
    use teleop_server::serve::bench;
    if !(seconds > 0.0 && seconds <= 600.0)
        || rates.iter().any(|r| !(10.0..=100_000.0).contains(r))
        || sessions.iter().any(|&n| n == 0 || n > 4096)
    {
        bail!("--seconds in (0, 600], --rates in [10, 100000] Hz, --sessions in 1..=4096");
    }
    let sc = load_scenario("umif-assist")?;
    let us = |ns: u64| ns as f64 / 1e3;
    println!("| loop | rate (Hz) | sessions | ticks | overruns | wake-up late p50 / p99 / p99.9 / max (µs) | work per tick p50 / p99 (µs) |");
    println!("|---|---:|---:|---:|---:|---|---|");
    for &rate in rates {
        let (late, perr) = bench::naive_sleep_loop(rate, seconds);
        println!(
            "| naive sleep (baseline) | {rate} | 0 | {} | — | drift: {:.1} / {:.1} / {:.1} / {:.1}; period error p50 {:.1}, p99 {:.1}, max {:.1} | — |",
            late.count(),
            us(late.quantile(0.5)),
            us(late.quantile(0.99)),
            us(late.quantile(0.999)),
            us(late.max()),
            us(perr.quantile(0.5)),
            us(perr.quantile(0.99)),
            us(perr.max())
        );
        let spin = spin_ns(spin_us, rate)?;
        for &n in sessions {
            let b = bench::servo(&sc, rate, n, seconds, realtime, spin);
            println!(
                "| servo (absolute deadlines) | {rate} | {n} | {} | {} | {:.1} / {:.1} / {:.1} / {:.1} | {:.1} / {:.1} |",
                b.ticks,
                b.overruns,
                us(b.wake_late.quantile(0.5)),
                us(b.wake_late.quantile(0.99)),
                us(b.wake_late.quantile(0.999)),
                us(b.wake_late.max()),
                us(b.compute.quantile(0.5)),
                us(b.compute.quantile(0.99))
            );
        }
        if find_max {
            // Doubling, then bisection, on "the work of 99 % of ticks fits in 90 % of the
            // period": the loop's capacity. Overruns are not the criterion: on a shared machine
            // the host stalls the thread for milliseconds now and then, whatever it runs, so
            // even one session overruns a few ticks; they are reported at the count found.
            let budget = 0.9e9 / rate;
            let fits = |n: usize| {
                bench::servo(&sc, rate, n, seconds.min(2.0), realtime, spin).compute.quantile(0.99) as f64 <= budget
            };
            let (mut lo, mut hi) = (0usize, 1usize);
            while hi <= 65536 && fits(hi) {
                lo = hi;
                hi *= 2;
            }
            while hi - lo > 1 && hi - lo > lo / 20 {
                let mid = (lo + hi) / 2;
                if fits(mid) {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            let at = bench::servo(&sc, rate, lo.max(1), seconds, realtime, spin);
            println!(
                "| most sessions with p99 work ≤ 90 % of the period | {rate} | {lo} | {} | {} ({:.2} %) | {:.1} / {:.1} / {:.1} / {:.1} | {:.1} / {:.1} |",
                at.ticks,
                at.overruns,
                100.0 * at.overruns as f64 / at.ticks.max(1) as f64,
                us(at.wake_late.quantile(0.5)),
                us(at.wake_late.quantile(0.99)),
                us(at.wake_late.quantile(0.999)),
                us(at.wake_late.max()),
                us(at.compute.quantile(0.5)),
                us(at.compute.quantile(0.99))
            );
        }
    }
    Ok(())
}

fn run() -> Result<ExitCode> {
    match Cli::parse().command {
        Command::Simulate { scenario, rate, duration, out, no_record, plots, no_plots, format, json, sets, quiet }
            if CONTINUUM_GRASP.names(&scenario) =>
        {
            let outputs = ContinuumOutputs { out, no_record, plots, no_plots, format };
            let ok = simulate_continuum_grasp(&scenario, &sets, rate, duration, json, quiet, outputs)?;
            Ok(if ok { ExitCode::SUCCESS } else { ExitCode::from(3) })
        }
        Command::Simulate { scenario, rate, duration, out, no_record, plots, no_plots, format, json, sets, quiet }
            if is_continuum_scenario(&scenario) =>
        {
            let outputs = ContinuumOutputs { out, no_record, plots, no_plots, format };
            simulate_continuum(&scenario, &sets, rate, duration, json, quiet, outputs)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Simulate { scenario, rate, duration, out, no_record, plots, no_plots, format, json, sets, quiet }
            if is_grasp_scenario(&scenario) =>
        {
            let opts = GraspOptions { rate, duration, out, no_record, plots, no_plots, format, json, quiet };
            let ok = simulate_grasp(&scenario, &sets, opts)?;
            Ok(if ok { ExitCode::SUCCESS } else { ExitCode::from(3) })
        }
        Command::Simulate { scenario, rate, duration, out, no_record, plots, no_plots, format, json, sets, quiet } => {
            let ok = simulate(&scenario, rate, duration, out, no_record, plots, no_plots, format, json, quiet, &sets)?;
            Ok(if ok { ExitCode::SUCCESS } else { ExitCode::from(3) })
        }
        Command::Plot { recording, out, format, .. } if TaskRecording::of(&recording).is_some() => {
            let dir = out.unwrap_or_else(|| recording.with_extension(""));
            let kind = TaskRecording::of(&recording).expect("checked in the guard");
            for f in kind.figures(&recording, &dir, format)? {
                println!("{}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Plot { recording, compare, out, format } => {
            let rec = teleop_server::record::read(&recording)
                .with_context(|| format!("cannot read {}", recording.display()))?;
            let cmp = match &compare {
                Some(p) => {
                    Some(teleop_server::record::read(p).with_context(|| format!("cannot read {}", p.display()))?)
                }
                None => None,
            };
            let dir = out.unwrap_or_else(|| recording.with_extension(""));
            let files = teleop_server::plot::figures(&rec, cmp.as_ref(), &dir, format.into())?;
            for f in files {
                println!("{}", f.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Command::Sweep { scenarios, rates, duration, json, sets } => {
            sweep(&scenarios, &rates, duration, json, &sets)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Serve {
            control,
            stream,
            rate,
            max_sessions,
            watchdog_ms,
            credentials,
            shm,
            shm_args,
            drivers,
            locals,
            realtime,
            duration,
            record,
            grace_s,
            metrics,
            spin_us,
            ros2_domain,
            ros2_rate,
            ros2_namespace,
            ros2_arms,
            ros2_services,
        } => {
            if !(0.0..=3600.0).contains(&grace_s) {
                bail!("--grace-s must be in [0, 3600]");
            }
            for d in &drivers {
                teleop_server::shm::check_name(d).map_err(anyhow::Error::msg).context("--driver")?;
                if teleop_server::ros2::gateway::is_gateway(d) {
                    bail!("--driver {d}: names starting with \"ros2-\" are the ROS 2 bridge's; offer a ROS 2 arm with --ros2-arm NS");
                }
            }
            let locals = locals.iter().map(|l| load_scenario(l)).collect::<Result<Vec<_>>>()?;
            // ROS 2 arms and devices reach the servo loop through the local path.
            let local = (shm || !drivers.is_empty() || !ros2_arms.is_empty() || !locals.is_empty())
                .then(|| teleop_server::serve::LocalConfig { shm: shm_args.config(), drivers });
            let grace = std::time::Duration::from_secs_f64(grace_s);
            let opts = ServeOptions {
                local,
                locals,
                realtime,
                duration,
                record,
                grace,
                metrics,
                spin_ns: spin_ns(spin_us, rate)?,
                ros2: ros2_domain.map(|domain_id| teleop_server::ros2::Ros2Config {
                    domain_id,
                    rate_hz: ros2_rate,
                    namespace: ros2_namespace,
                    arms: ros2_arms,
                    services: ros2_services,
                }),
            };
            if let Some(r) = &opts.ros2 {
                r.validate().map_err(anyhow::Error::msg)?;
            }
            serve(control, stream, rate, max_sessions, watchdog_ms, &credentials, opts)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchServo { rates, sessions, seconds, find_max, realtime, spin_us } => {
            bench_servo(&rates, &sessions, seconds, find_max, realtime, spin_us)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::DriverSim { args } => {
            teleop_server::shm::sim::run_driver(&args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::DeviceSim { args } => {
            teleop_server::shm::sim::run_device(&args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::ShmObserve { session, seconds, every, shm_args } => {
            shm_observe(&session, seconds, every, &shm_args)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchShm { round_trips, rates, seconds, shm_root } => {
            bench_shm(round_trips, &rates, seconds, shm_root)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::BenchShmPeer { kind, udp_port, shm_args } => {
            teleop_server::shm::bench::peer(kind, &shm_args.config(), udp_port)?;
            Ok(ExitCode::SUCCESS)
        }
        Command::Scenarios { show } => {
            match show {
                Some(name) if is_grasp_scenario(&name) => print!("{}", load_grasp(&name, &[])?.to_toml()),
                Some(name) if is_continuum_scenario(&name) => print!("{}", load_continuum(&name, &[])?.to_toml()),
                Some(name) => print!("{}", load_scenario(&name)?.to_toml()),
                None => {
                    for (name, text) in scenario::BUILTIN {
                        let sc = Scenario::from_toml(text)?;
                        println!("{name:20} {}", sc.description);
                    }
                    for (name, text) in teleop_core::grasp::scenario::BUILTIN {
                        let sc = teleop_core::grasp::GraspScenario::from_toml(text)?;
                        println!("{name:20} {}", sc.description);
                    }
                    for (name, text) in teleop_core::continuum::scenario::BUILTIN {
                        let sc = teleop_core::continuum::ContinuumScenario::from_toml(text)?;
                        println!("{name:20} {}", sc.description);
                    }
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Set by SIGINT or SIGTERM while `serve` runs.
static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_stop_signal(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

fn stop_on_signals() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_stop_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_stop_signal as *const () as libc::sighandler_t);
    }
}

/// A child process of this binary, stopped (SIGTERM) when dropped.
struct ChildProc(std::process::Child);

impl ChildProc {
    fn start(args: &[String]) -> Result<Self> {
        let exe = std::env::current_exe().context("cannot find this binary")?;
        let child = std::process::Command::new(exe)
            .args(args)
            .stdout(std::process::Stdio::piped())
            .spawn()
            .context("cannot start a child process")?;
        Ok(Self(child))
    }

    /// Waits for its first line of output (its "ready" or "up" line).
    fn ready(&mut self) -> Result<()> {
        use std::io::BufRead;
        let out = self.0.stdout.take().context("no stdout")?;
        let mut line = String::new();
        std::io::BufReader::new(out).read_line(&mut line)?;
        if line.is_empty() {
            bail!("the child process ended before it was ready");
        }
        Ok(())
    }
}

impl Drop for ChildProc {
    fn drop(&mut self) {
        // SAFETY: signalling our own child.
        unsafe { libc::kill(self.0.id() as i32, libc::SIGTERM) };
        let _ = self.0.wait();
    }
}

fn bench_shm(round_trips: u64, rates: &[f64], seconds: f64, shm_root: PathBuf) -> Result<()> {
    use teleop_server::shm::bench::{ping, Exchange};
    let sane = (1..=10_000_000).contains(&round_trips) && seconds > 0.0 && seconds <= 600.0;
    if !sane || rates.iter().any(|r| !(10.0..=100_000.0).contains(r)) {
        bail!("--round-trips in 1..=10000000, --seconds in (0, 600], --rates in [10, 100000] Hz");
    }
    let cfg = teleop_server::shm::ShmConfig { root: shm_root, prefix: format!("teleop_bench{}_", std::process::id()) };
    let shm_flags = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
        v.extend(["--shm-root".into(), cfg.root.display().to_string(), "--shm-prefix".into(), cfg.prefix.clone()]);
        v
    };
    let us = |ns: u64| ns as f64 / 1e3;
    println!("Round trips between two processes, both sides busy-polling, {round_trips} each after 1000 to warm up:");
    println!();
    println!("| exchange | p50 | p90 | p99 | p99.9 | max (µs) | p99 ÷ bare publish–subscribe p99 |");
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let mut bare_p99 = None;
    for (kind, what) in [
        (Exchange::PubSub, "bare iceoryx2 publish–subscribe, u64 (baseline)"),
        (Exchange::Blackboard, "bare iceoryx2 blackboard, u64"),
        (Exchange::Driver, "servo ↔ driver ports: 88 B command, 192 B state, validated"),
        (Exchange::Udp, "the same two messages over loopback UDP"),
    ] {
        let name = format!("{kind:?}").to_lowercase().replace("pubsub", "pub-sub");
        let udp = (kind == Exchange::Udp).then(|| std::net::UdpSocket::bind("127.0.0.1:0")).transpose()?;
        let mut extra = vec!["bench-shm-peer".to_string(), "--kind".into(), name];
        if let Some(u) = &udp {
            extra.extend(["--udp-port".into(), u.local_addr()?.port().to_string()]);
        }
        let extra: Vec<&str> = extra.iter().map(|s| s.as_str()).collect();
        let mut peer = ChildProc::start(&shm_flags(&extra))?;
        peer.ready()?;
        if let Some(u) = &udp {
            u.set_read_timeout(Some(std::time::Duration::from_secs(5)))?;
            let mut hello = [0u8; 8];
            let (_, from) = u.recv_from(&mut hello).context("the UDP peer never said hello")?;
            u.connect(from)?;
        }
        let h = ping(kind, &cfg, round_trips, 1000, udp.as_ref())?;
        let _ = peer.0.wait();
        let p99 = h.quantile(0.99);
        let bare = *bare_p99.get_or_insert(p99);
        println!(
            "| {what} | {:.2} | {:.2} | {:.2} | {:.2} | {:.1} | {:.2} |",
            us(h.quantile(0.5)),
            us(h.quantile(0.9)),
            us(p99),
            us(h.quantile(0.999)),
            us(h.max()),
            p99 as f64 / bare as f64
        );
    }
    if rates.is_empty() {
        return Ok(());
    }
    println!();
    println!("Servo period jitter, {seconds} s per run: a naive sleep loop, the servo loop with one session fed by a thread, and with a local session whose master is a device and whose slave an arm driver (simulators in processes of their own at 1 kHz):");
    println!();
    println!("| loop | rate (Hz) | ticks | overruns | wake-up late p50 / p99 / p99.9 / max (µs) | work per tick p50 / p99 (µs) |");
    println!("|---|---:|---:|---:|---|---|");
    let sc = load_scenario("umif-assist")?;
    let local = {
        let path = teleop_core::sim::scenario::builtin("umif-assist").unwrap();
        let mut l = Scenario::from_toml(path)?;
        (l.name, l.master.device, l.slave.driver) =
            ("bench-local".into(), Some("bench-dev".into()), Some("bench-arm".into()));
        l
    };
    for &rate in rates {
        let (late, _) = teleop_server::serve::bench::naive_sleep_loop(rate, seconds);
        println!(
            "| naive sleep (baseline; lateness is its drift) | {rate} | {} | — | {:.1} / {:.1} / {:.1} / {:.1} | — |",
            late.count(),
            us(late.quantile(0.5)),
            us(late.quantile(0.99)),
            us(late.quantile(0.999)),
            us(late.max())
        );
        let b = teleop_server::serve::bench::servo(&sc, rate, 1, seconds, false, 0);
        println!(
            "| servo, one session, no local process | {rate} | {} | {} | {:.1} / {:.1} / {:.1} / {:.1} | {:.1} / {:.1} |",
            b.ticks,
            b.overruns,
            us(b.wake_late.quantile(0.5)),
            us(b.wake_late.quantile(0.99)),
            us(b.wake_late.quantile(0.999)),
            us(b.wake_late.max()),
            us(b.compute.quantile(0.5)),
            us(b.compute.quantile(0.99))
        );
        let (ticks, overruns, late, work) = servo_with_driver(&cfg, &local, rate, seconds, &shm_flags)?;
        println!(
            "| servo, local device → arm driver attached | {rate} | {ticks} | {overruns} | {:.1} / {:.1} / {:.1} / {:.1} | {:.1} / {:.1} |",
            us(late.quantile(0.5)),
            us(late.quantile(0.99)),
            us(late.quantile(0.999)),
            us(late.max()),
            us(work.quantile(0.5)),
            us(work.quantile(0.99))
        );
    }
    cfg.reap_dead_nodes();
    for f in std::fs::read_dir("/dev/shm").into_iter().flatten().flatten() {
        if f.file_name().to_string_lossy().starts_with(&cfg.prefix) {
            let _ = std::fs::remove_file(f.path());
        }
    }
    Ok(())
}

type JitterRun = (u64, u64, teleop_core::metrics::Histogram, teleop_core::metrics::Histogram);

/// A server with one local session (device and driver simulators as child processes), measured
/// from the moment both are attached, for `seconds`.
fn servo_with_driver(
    cfg: &teleop_server::shm::ShmConfig,
    local: &Scenario,
    rate: f64,
    seconds: f64,
    shm_flags: &dyn Fn(&[&str]) -> Vec<String>,
) -> Result<JitterRun> {
    use std::sync::atomic::Ordering::Relaxed;
    use teleop_server::serve::{LocalConfig, Server, ServerConfig};
    let mut sc = local.clone();
    sc.run.rate_hz = rate;
    let scenario_file = std::env::temp_dir().join(format!("teleop-bench-{}.toml", std::process::id()));
    std::fs::write(&scenario_file, local.to_toml())?;
    let file = scenario_file.display().to_string();
    let sim = |kind: &str, name: &str| {
        shm_flags(&[kind, "--name", name, "--scenario", &file, "--seconds", &format!("{}", seconds + 5.0)])
    };
    let mut driver = ChildProc::start(&sim("driver-sim", "bench-arm"))?;
    let mut device = ChildProc::start(&sim("device-sim", "bench-dev"))?;
    driver.ready()?;
    device.ready()?;
    let srv = Server::start(ServerConfig {
        max_sessions: 4,
        grace: std::time::Duration::from_secs(1),
        local: Some(LocalConfig { shm: cfg.clone(), drivers: vec![] }),
        ..ServerConfig::loopback(rate, vec![])
    })?;
    srv.start_local(sc).map_err(anyhow::Error::msg)?;
    std::thread::sleep(std::time::Duration::from_millis(500));
    let st = srv.servo_stats();
    let (t0, o0, l0, w0) =
        (st.ticks.load(Relaxed), st.overruns.load(Relaxed), st.wake_late.snapshot(), st.compute.snapshot());
    std::thread::sleep(std::time::Duration::from_secs_f64(seconds));
    let out = (
        st.ticks.load(Relaxed) - t0,
        st.overruns.load(Relaxed) - o0,
        st.wake_late.snapshot().since(&l0),
        st.compute.snapshot().since(&w0),
    );
    srv.stop();
    drop((driver, device));
    let _ = std::fs::remove_file(scenario_file);
    Ok(out)
}

fn shm_observe(session: &str, seconds: f64, every: u64, shm: &teleop_server::shm::sim::ShmArgs) -> Result<()> {
    use teleop_protocol::shm::tick_flags as f;
    let id = u64::from_str_radix(session.trim_start_matches("0x"), 16)
        .with_context(|| format!("--session {session:?}: expected the hex id `serve` printed"))?;
    if !(seconds > 0.0 && seconds <= 86_400.0) || every == 0 {
        bail!("--seconds in (0, 86400] and --every ≥ 1");
    }
    let cfg = shm.config();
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

fn main() -> ExitCode {
    // Piped into `head` or `grep -m1`, end quietly like any Unix tool instead of panicking on
    // the broken pipe at the next line of output.
    // Not for `serve`: a daemon keeps SIGPIPE ignored, so that a peer gone away is an error on
    // that socket, never the death of the server.
    if std::env::args().nth(1).as_deref() != Some("serve") {
        // SAFETY: restoring the default disposition of SIGPIPE, before any thread starts.
        unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    }
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
