//! The one error type of the recording layer.

use std::path::PathBuf;

/// Everything that can go wrong while recording, reading, recovering, exporting or plotting.
///
/// Every variant names the file involved, so a message printed to a lab engineer says which
/// recording (or output) is at fault.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// Opening, reading, writing or syncing a file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The MCAP library rejected a record (on write) or the file's structure (on read).
    #[error("{}: MCAP: {source}", path.display())]
    Mcap {
        /// The file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: mcap::McapError,
    },
    /// A message could not be encoded as JSON, or a recorded payload is not valid JSON.
    #[error("{}: channel {channel}: JSON: {source}", path.display())]
    Json {
        /// The file concerned.
        path: PathBuf,
        /// The channel (topic) of the message.
        channel: String,
        /// The underlying error.
        #[source]
        source: serde_json::Error,
    },
    /// Writing a CSV file failed.
    #[error("{}: CSV: {source}", path.display())]
    Csv {
        /// The CSV file concerned.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: csv::Error,
    },
    /// Drawing the plot failed (backend or font error).
    #[error("{}: plot: {message}", path.display())]
    Plot {
        /// The image file concerned.
        path: PathBuf,
        /// What the drawing backend reported.
        message: String,
    },
    /// The requested channel does not occur in the recording.
    #[error("{}: no channel named {channel:?} (channels: {available})", path.display())]
    UnknownChannel {
        /// The recording.
        path: PathBuf,
        /// The channel asked for.
        channel: String,
        /// The channels present, comma-separated.
        available: String,
    },
    /// The recording holds no data of the kind the command needs.
    #[error("{}: {what}", path.display())]
    NoData {
        /// The recording.
        path: PathBuf,
        /// What is missing.
        what: String,
    },
    /// The input is not an MCAP recording at all (empty, or no MCAP magic), or holds nothing
    /// readable.
    #[error("{}: unreadable: {reason}", path.display())]
    Unreadable {
        /// The file given.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// The output file name cannot be used (e.g. an unknown image extension).
    #[error("{}: {reason}", path.display())]
    BadOutput {
        /// The output path given.
        path: PathBuf,
        /// Why it cannot be used.
        reason: String,
    },
}

impl RecordError {
    /// The process exit code (the CLI contract): every recording-tool error is about a file or
    /// an argument the user gave (unreadable input, unusable output path, unknown channel), so
    /// 2.
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Io { .. }
            | Self::Mcap { .. }
            | Self::Json { .. }
            | Self::Csv { .. }
            | Self::Plot { .. }
            | Self::UnknownChannel { .. }
            | Self::NoData { .. }
            | Self::Unreadable { .. }
            | Self::BadOutput { .. } => 2,
        }
    }

    /// Wraps an I/O error with the file it concerns.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// Wraps an MCAP error with the file it concerns; I/O errors stay I/O errors.
    pub(crate) fn mcap(path: impl Into<PathBuf>, source: mcap::McapError) -> Self {
        match source {
            mcap::McapError::Io(source) => Self::Io {
                path: path.into(),
                source,
            },
            source => Self::Mcap {
                path: path.into(),
                source,
            },
        }
    }
}
