//! Why a recording could not be written or read back.

use std::path::{Path, PathBuf};

/// Why a recording could not be written or read back.
///
/// Writing fails on the file or the disk under it ([`Io`](Self::Io), [`Mcap`](Self::Mcap), whose
/// sources say why) or on the recorder thread. Reading fails on bytes that are no recording of
/// the kind asked for ([`NotARecording`](Self::NotARecording)) or on metadata that does not parse
/// ([`Metadata`](Self::Metadata)); both name the file they were read from, when they were.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// A file or directory could not be created, read or flushed: `what` is done to `path`
    /// ("cannot create", "cannot read", "finishing").
    #[error("{what} {}", path.display())]
    Io {
        what: &'static str,
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The MCAP writer failed at `what` ("writing tick 12 to", "finishing", …) of `path`.
    #[error("{what} {}", path.display())]
    Mcap {
        what: String,
        path: PathBuf,
        #[source]
        source: mcap::McapError,
    },
    /// Bytes that are not (or no longer) a recording of the kind asked for: not MCAP, cut short,
    /// damaged (a chunk's CRC), or a channel or payload that is not that kind's. `why` says what
    /// and where: the message's index in the file, its channel and topic.
    #[error("{}{why}", in_file(.file))]
    NotARecording { file: Option<RecordingFile>, why: String },
    /// The scenario or summary a recording carries as metadata is missing or does not parse
    /// (`what`: which; `why`: the parser's reason).
    #[error("{}{what}: {why}", in_file(.file))]
    Metadata { file: Option<RecordingFile>, what: String, why: String },
    /// An event or the summary could not be written as JSON.
    #[error("{what}")]
    Json {
        what: &'static str,
        #[source]
        source: serde_json::Error,
    },
    /// The recorder thread could not be started.
    #[error("cannot start the recorder thread")]
    Thread(#[source] std::io::Error),
    /// The recorder thread panicked (what it had written is lost with it).
    #[error("the recorder thread panicked")]
    Panicked,
}

/// The file bytes that did not read came from, and the kind of recording it should have been
/// ("teleop", "grasp", a task kind's name).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RecordingFile {
    pub path: PathBuf,
    pub kind: &'static str,
}

/// "FILE is not a readable KIND recording: " before a reading error's reason, when it was read
/// from a file.
fn in_file(file: &Option<RecordingFile>) -> String {
    match file {
        Some(f) => format!("{} is not a readable {} recording: ", f.path.display(), f.kind),
        None => String::new(),
    }
}

impl RecordError {
    /// Bytes that are no recording, for this reason.
    pub(crate) fn not_a_recording(why: impl Into<String>) -> Self {
        Self::NotARecording { file: None, why: why.into() }
    }

    /// Metadata `what` that is missing or does not parse, for this reason.
    pub(crate) fn metadata(what: impl Into<String>, why: impl Into<String>) -> Self {
        Self::Metadata { file: None, what: what.into(), why: why.into() }
    }

    /// A reading error, as of the file `path` that should have held a `kind` recording.
    pub(crate) fn in_file(self, path: &Path, kind: &'static str) -> Self {
        let file = Some(RecordingFile { path: path.to_path_buf(), kind });
        match self {
            Self::NotARecording { file: None, why } => Self::NotARecording { file, why },
            Self::Metadata { file: None, what, why } => Self::Metadata { file, what, why },
            other => other,
        }
    }

    /// The file the error is about, if it is about one.
    pub fn path(&self) -> Option<&Path> {
        match self {
            Self::Io { path, .. } | Self::Mcap { path, .. } => Some(path),
            Self::NotARecording { file, .. } | Self::Metadata { file, .. } => file.as_ref().map(|f| f.path.as_path()),
            Self::Json { .. } | Self::Thread(_) | Self::Panicked => None,
        }
    }
}

/// What a recording's functions return.
pub type Result<T, E = RecordError> = std::result::Result<T, E>;
