//! `plot`: a recording's figures, whatever it is a recording of — a task kind's (told by its
//! main topic, `record::task::figures`) or a teleoperation session's.

use super::{ensure_usage, Error, ImageFormat};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// The recording (.mcap) written by `simulate` or `serve --record`.
    pub recording: PathBuf,
    /// A second teleoperation recording to overlay on the desired-path figure (e.g. assist off
    /// vs on).
    #[arg(long, value_name = "FILE")]
    pub compare: Option<PathBuf>,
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
    }
    if let Some(drawn) = record::task::figures(&a.recording, dir, format) {
        return Ok(drawn?);
    }
    let rec = record::read(&a.recording)?;
    let cmp = a.compare.as_deref().map(record::read).transpose()?;
    Ok(teleop_server::plot::figures(&rec, cmp.as_ref(), dir, format)?)
}

#[cfg(not(feature = "plot"))]
fn figures(_: &Args, _: &std::path::Path) -> Result<Vec<PathBuf>, Error> {
    Ok(Vec::new())
}
