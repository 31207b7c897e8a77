//! `plot`: a recording's figures, whatever it is a recording of — a task kind's (told by its
//! main topic, `record::task::figures`) or a teleoperation session's.

use super::{ensure_usage, Error, ImageFormat};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (.mcap) written by `simulate` or `serve --record`.
    pub recording: PathBuf,
    /// A second teleoperation recording to overlay (e.g. assist off vs on): drawn in vermillion
    /// beside this one's blue on the desired path and on the overview's errors.
    #[arg(long, value_name = "FILE")]
    pub compare: Option<PathBuf>,
    /// Draw the error figures (e11, e12) as magnitudes on a log scale, where the
    /// sub-millimetre tail shows (on a linear scale it is a flat line at 0).
    #[arg(long)]
    pub log_errors: bool,
    /// Output directory (default: the recording's path without its extension, or with
    /// `-figures` if it has none).
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    #[arg(long, value_enum, default_value_t = ImageFormat::Png)]
    pub format: ImageFormat,
}

pub fn run(a: Args) -> Result<(), Error> {
    for f in std::iter::once(&a.recording).chain(&a.compare) {
        ensure_usage(f.is_file(), || format!("{}: no such recording", f.display()))?;
    }
    ensure_usage(cfg!(feature = "plot"), || {
        "plot needs a teleop-server built with the `plot` feature (cargo build --features plot)".into()
    })?;
    let dir = a.out.clone().unwrap_or_else(|| super::figures_dir(&a.recording));
    for f in figures(&a, &dir)? {
        println!("{}", f.display());
    }
    Ok(())
}

#[cfg(feature = "plot")]
fn figures(a: &Args, dir: &std::path::Path) -> Result<Vec<PathBuf>, Error> {
    use teleop_server::record;
    let format = a.format.into();
    if let Some(task) = record::task::kind_of_recording(&a.recording) {
        ensure_usage(a.compare.is_none(), || {
            format!("--compare overlays teleoperation recordings; {} is a {task} recording", a.recording.display())
        })?;
        ensure_usage(!a.log_errors, || {
            format!(
                "--log-errors draws a teleoperation session's errors; {} is a {task} recording",
                a.recording.display()
            )
        })?;
    }
    if let Some(drawn) = record::task::figures(&a.recording, dir, format) {
        return Ok(drawn?);
    }
    let rec = record::read(&a.recording)?;
    let cmp = a.compare.as_deref().map(record::read).transpose()?;
    let options = teleop_server::plot::Options { log_errors: a.log_errors };
    Ok(teleop_server::plot::figures_with(&rec, cmp.as_ref(), dir, format, options)?)
}

#[cfg(not(feature = "plot"))]
fn figures(_: &Args, _: &std::path::Path) -> Result<Vec<PathBuf>, Error> {
    Ok(Vec::new())
}
