//! The one error type of the dataset readers and writers. Every variant names the file.

use std::path::PathBuf;

/// An error reading or writing an episode source. Messages always start with the path.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The file or folder could not be read or written.
    #[error("{path}: {op}: {source}")]
    Io { path: PathBuf, op: &'static str, source: std::io::Error },
    /// A field is missing or has a wrong shape, type or value.
    #[error("{path}: field `{field}`: {reason}")]
    Invalid { path: PathBuf, field: String, reason: String },
    /// The container is corrupt or truncated (HDF5, MCAP, npz, JSON).
    #[error("{path}: corrupt or truncated {format}: {reason}")]
    Corrupt { path: PathBuf, format: &'static str, reason: String },
    /// The path is not a source we can read.
    #[error("{path}: not a supported episode source: {reason}")]
    UnknownSource { path: PathBuf, reason: String },
    /// The source needs something the user has to supply (a MANO model file).
    #[error("{path}: {reason}")]
    NeedsInput { path: PathBuf, reason: String },
}

impl DatasetError {
    /// The path the error is about.
    pub fn path(&self) -> &std::path::Path {
        match self {
            DatasetError::Io { path, .. }
            | DatasetError::Invalid { path, .. }
            | DatasetError::Corrupt { path, .. }
            | DatasetError::UnknownSource { path, .. }
            | DatasetError::NeedsInput { path, .. } => path,
        }
    }

    /// Short machine-readable kind: `io`, `invalid`, `corrupt`, `unknown_source`, `needs_input`.
    pub fn kind(&self) -> &'static str {
        match self {
            DatasetError::Io { .. } => "io",
            DatasetError::Invalid { .. } => "invalid",
            DatasetError::Corrupt { .. } => "corrupt",
            DatasetError::UnknownSource { .. } => "unknown_source",
            DatasetError::NeedsInput { .. } => "needs_input",
        }
    }

    pub(crate) fn io(path: impl Into<PathBuf>, op: &'static str, source: std::io::Error) -> Self {
        DatasetError::Io { path: path.into(), op, source }
    }

    pub(crate) fn invalid(path: impl Into<PathBuf>, field: impl Into<String>, reason: impl Into<String>) -> Self {
        DatasetError::Invalid { path: path.into(), field: field.into(), reason: reason.into() }
    }

    pub(crate) fn corrupt(path: impl Into<PathBuf>, format: &'static str, reason: impl ToString) -> Self {
        DatasetError::Corrupt { path: path.into(), format, reason: reason.to_string() }
    }
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, DatasetError>;
