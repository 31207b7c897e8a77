//! `simulate`: a scenario of any kind, headless. Teleoperation scenarios run through their own
//! pipeline here (one run, CRTK views in the recording, the law's compute time measured); every
//! task kind through the one generic pipeline of [`super::task`]. Both record to MCAP, draw the
//! figures from the file just written, and print a summary (or JSON).

use super::{ensure_usage, progress_bar, Error, Exit, ImageFormat, OrExit};
use anyhow::Context;
use std::path::{Path, PathBuf};
use teleop_core::catalog::Named;
use teleop_core::sim::{self, scenario, Scenario};

#[derive(clap::Args)]
pub struct Args {
    /// A scenario file (.toml) or the name of a built-in one (see `scenarios`).
    #[arg(default_value = scenario::DEFAULT_SCENARIO)]
    pub scenario: String,
    /// Override the servo rate (Hz).
    #[arg(long)]
    pub rate: Option<f64>,
    /// Override the duration (s; a task that reaches its goal may stop sooner).
    #[arg(long)]
    pub duration: Option<f64>,
    /// The recording, an MCAP file (default: the scenario's `record.path`, else
    /// out/<name>.mcap). A scenario run several times (continuum-table: once per controller)
    /// records each run beside it, the run's name before the extension:
    /// `--out out/table.mcap` writes out/table-pid.mcap, out/table-rise.mcap, ….
    #[arg(long, value_name = "FILE", conflicts_with = "no_record")]
    pub out: Option<PathBuf>,
    /// Do not write a recording (and so draw no figures: they are drawn from it).
    #[arg(long)]
    pub no_record: bool,
    /// The figures' directory (default: the recording's path without its extension, e.g.
    /// out/umif-assist/, or with `-figures` if it has none; every run draws into it).
    #[arg(long, value_name = "DIR", conflicts_with_all = ["no_plots", "no_record"])]
    pub plots: Option<PathBuf>,
    /// Do not draw figures.
    #[arg(long)]
    pub no_plots: bool,
    #[arg(long, value_enum, default_value_t = ImageFormat::Png)]
    pub format: ImageFormat,
    /// Print the summary as JSON instead of text (a scenario run several times: an array of
    /// summaries, one per run).
    #[arg(long)]
    pub json: bool,
    /// Override any scenario value, e.g. `--set law.ks=30 --set run.coulomb=sgn`
    /// (repeatable; values are TOML).
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// No progress bar.
    #[arg(long, short)]
    pub quiet: bool,
}

pub fn run(a: Args) -> Result<(), Error> {
    match teleop_server::scenarios::load_any(&a.scenario, &a.sets).usage()? {
        Named::Teleop(sc) => teleop(sc, &a),
        Named::Task(sc) => teleop_server::record::task::visit(sc, super::task::Simulate(&a)),
    }
}

/// Where a run's recording and figures go, as the flags and the scenario's `[record]` say.
pub struct Outputs {
    /// The recording (of the first run, or the base name of several); None: not recorded.
    pub recording: Option<PathBuf>,
    /// The figures' directory; None: no figures.
    pub plots: Option<PathBuf>,
}

impl Outputs {
    /// `record`: the scenario's `record.enabled`; `default`: its recording path.
    pub fn of(a: &Args, record: bool, default: PathBuf) -> Result<Self, Error> {
        if !record && !a.no_record {
            let why = match (&a.out, &a.plots) {
                (Some(_), _) => Some("--out:"),
                (None, Some(_)) => Some("--plots: figures are drawn from the recording, and"),
                (None, None) => None,
            };
            if let Some(why) = why {
                return Err(Error::usage(format_args!(
                    "{why} the scenario does not record (record.enabled = false); --set record.enabled=true records it"
                )));
            }
        }
        let path = a.out.clone().unwrap_or(default);
        ensure_usage(!path.is_dir(), || {
            format!("--out {}: is a directory; --out names the recording file, e.g. out/run.mcap", path.display())
        })?;
        let recording = (record && !a.no_record).then_some(path);
        let plots = match &recording {
            Some(path) if !a.no_plots => Some(a.plots.clone().unwrap_or_else(|| super::figures_dir(path))),
            _ => None,
        };
        if plots.is_some() && !cfg!(feature = "plot") {
            if a.plots.is_some() {
                return Err(Error::usage(
                    "--plots: figures need a teleop-server built with the `plot` feature (cargo build --features plot)",
                ));
            }
            return Ok(Self { recording, plots: None });
        }
        Ok(Self { recording, plots })
    }
}

/// A recording's directory, created.
pub fn create_parent(path: &Path) -> anyhow::Result<()> {
    match path.parent() {
        Some(dir) if !dir.as_os_str().is_empty() => {
            std::fs::create_dir_all(dir).with_context(|| format!("cannot create the directory {}", dir.display()))
        }
        _ => Ok(()),
    }
}

/// `--rate` and `--duration` on a teleoperation scenario, validated (the summary's tail window
/// shrinks to half a shorter run); `flags` names them in the error.
pub fn apply_overrides(sc: &mut Scenario, rate: Option<f64>, duration: Option<f64>, flags: &str) -> Result<(), Error> {
    if let Some(r) = rate {
        sc.run.rate_hz = r;
    }
    if let Some(d) = duration {
        sc.run.duration = d;
        sc.run.tail = sc.run.tail.min(d / 2.0);
    }
    sc.validate().with_context(|| format!("with {flags}")).usage()
}

/// A monotonic clock in ns since its first reading: the shell's clock for the core's compute
/// times (the core reads none).
pub fn monotonic_ns() -> impl FnMut() -> u64 {
    let start = std::time::Instant::now();
    move || start.elapsed().as_nanos() as u64
}

fn teleop(mut sc: Scenario, a: &Args) -> Result<(), Error> {
    use teleop_server::record::{self, RecorderThread};
    apply_overrides(&mut sc, a.rate, a.duration, "--rate/--duration")?;
    let out = Outputs::of(a, sc.record.enabled, sc.record_path())?;
    let total = (sc.run.duration * sc.run.rate_hz).round() as u64;
    let pb = progress_bar(total, a.quiet || a.json, &sc.name);
    // `RecorderThread::spawn` opens the file as `Recorder::create`: with the CRTK view at the
    // scenario's `record.crtk_hz`.
    let recorder = match &out.recording {
        Some(path) => {
            create_parent(path)?;
            Some(RecorderThread::spawn(path, &sc).with_context(|| format!("cannot record to {}", path.display()))?)
        }
        None => None,
    };
    let summary = sim::run_timed(
        &sc,
        |t| {
            if let Some(r) = &recorder {
                r.send(*t);
            }
        },
        |k| pb.set_position(k),
        monotonic_ns(),
    );
    pb.finish_and_clear();
    let mut lines = Vec::new();
    if let (Some(r), Some(path)) = (recorder, &out.recording) {
        let n = r.finish(&summary).with_context(|| format!("finishing the recording {}", path.display()))?;
        lines.push(format!("recording     {} ({n} ticks on {})", path.display(), record::TICK_TOPIC));
        if let Some(dir) = &out.plots {
            let files = figures(path, dir, a.format)?;
            lines.push(format!("figures       {} files in {}", files, dir.display()));
        }
    }
    if a.json {
        println!("{}", serde_json::to_string_pretty(&summary).context("the summary as JSON")?);
    } else {
        for l in &lines {
            println!("{l}");
        }
        print!("{summary}");
    }
    match &summary.stopped_early {
        None => Ok(()),
        Some(why) => Err(Error::new(Exit::Incomplete, anyhow::anyhow!("{}: the run stopped early: {why}", sc.name))),
    }
}

/// The figures of the teleoperation recording just written, drawn from the file as `plot`
/// draws them; how many.
#[cfg(feature = "plot")]
fn figures(path: &Path, dir: &Path, format: ImageFormat) -> anyhow::Result<usize> {
    let rec = teleop_server::record::read(path)?;
    Ok(teleop_server::plot::figures(&rec, None, dir, format.into())?.len())
}

#[cfg(not(feature = "plot"))]
fn figures(_: &Path, _: &Path, _: ImageFormat) -> anyhow::Result<usize> {
    anyhow::bail!("figures need a teleop-server built with the `plot` feature")
}
