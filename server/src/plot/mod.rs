//! Figures from recordings (interface; implementation pending).

use crate::record::Recording;
use std::path::{Path, PathBuf};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    Png,
    Svg,
}

/// Draws the thesis' figures for the recording's law into `out_dir`; returns the files.
pub fn figures(_rec: &Recording, _compare: Option<&Recording>, _out_dir: &Path, _format: Format) -> anyhow::Result<Vec<PathBuf>> {
    anyhow::bail!("plotting is not implemented yet")
}
