//! `recover`: a recording cut short (a killed server, a crash, a full disk) or damaged, written
//! again as a complete MCAP file with its summary section (`record::recover`).

use super::{ensure_usage, Error, Exit};
use std::path::{Path, PathBuf};
use teleop_server::record::recover::{recover_file, RecoverError};

/// Recordings survive `kill -9` up to their last 100 ms and read as they are, but without a
/// summary section (no index, no statistics) until they are recovered.
const AFTER_HELP: &str = "\
A recording whose server was killed reads as it is, up to its last checkpoint (at most 100 ms
before the kill), but has no summary section: readers then scan it from the start, and its
message counts and indexes are missing. recover reads the recording record by record, stops
cleanly at the first that is incomplete or damaged (a file cut short by a crash, a full disk or
a bad copy), and writes everything before it to OUT as a complete MCAP file: the same schemas,
channels, messages, metadata and attachments, with the summary rebuilt. The input is never
changed. It prints what it recovered: the messages per channel, their time span, and the bytes
at the tail it could not read.

Example:
  teleop-server recover recordings/session-00c0ffee00c0ffee.mcap
  (writes recordings/session-00c0ffee00c0ffee.recovered.mcap)";

#[derive(clap::Args)]
#[command(after_long_help = AFTER_HELP)]
pub struct Args {
    /// The recording to recover (.mcap), e.g. one `serve --record DIR` wrote as
    /// DIR/session-<id>.mcap.
    pub file: PathBuf,
    /// Where to write the recovered recording (default: beside FILE, as NAME.recovered.mcap).
    #[arg(short, long, value_name = "OUT")]
    pub out: Option<PathBuf>,
    /// Replace OUT if it exists.
    #[arg(long)]
    pub force: bool,
}

/// FILE's default output: `run.mcap` → `run.recovered.mcap`, `run` → `run.recovered.mcap`.
fn default_out(file: &Path) -> PathBuf {
    let stem = file.file_stem().unwrap_or_default().to_string_lossy();
    file.with_file_name(format!("{stem}.recovered.mcap"))
}

pub fn run(a: Args) -> Result<(), Error> {
    ensure_usage(a.file.is_file(), || {
        format!(
            "{}: no such file (give the path of a recording, e.g. DIR/session-<id>.mcap of serve --record DIR)",
            a.file.display()
        )
    })?;
    let out = a.out.clone().unwrap_or_else(|| default_out(&a.file));
    let same = std::fs::canonicalize(&out).ok().is_some_and(|o| std::fs::canonicalize(&a.file).ok() == Some(o));
    ensure_usage(!same, || {
        format!("-o {}: that is FILE itself; recover never changes its input, write elsewhere", out.display())
    })?;
    ensure_usage(a.force || !out.exists(), || {
        format!("{} exists: pass --force to replace it, or -o to write elsewhere", out.display())
    })?;
    let rec = recover_file(&a.file, &out).map_err(|e| {
        let exit = match &e {
            RecoverError::Read { source, .. } if source.kind() == std::io::ErrorKind::NotFound => Exit::Usage,
            _ => Exit::Failure,
        };
        Error::new(exit, e)
    })?;
    println!("recovered {} into {}: {rec}", a.file.display(), out.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::default_out;
    use std::path::Path;

    #[test]
    fn the_output_goes_beside_the_input_never_onto_it() {
        assert_eq!(default_out(Path::new("rec/session-1.mcap")), Path::new("rec/session-1.recovered.mcap"));
        assert_eq!(default_out(Path::new("run")), Path::new("run.recovered.mcap"));
    }
}
