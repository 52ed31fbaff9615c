//! The one place Rust errors become Python exceptions.
//!
//! Every error type of the crates the bindings call implements [`ToPyErr`], which picks the
//! Python class (`HoipriorError` or one of its subclasses, or a builtin `OSError` /
//! `FileNotFoundError` for file-system failures); bindings write `.map_err(py_err)`. The few
//! errors the bindings raise themselves (a bad argument) go through [`invalid`] and
//! [`fixture_err`], so that every exception is built here.

use crate::{CorruptFileError, HoipriorError, InvalidInputError, NeedsInputError, UnknownSourceError};
use hoiprior_datasets::DatasetError;
use pyo3::PyErr;
use pyo3::exceptions::{PyFileNotFoundError, PyOSError};
use std::fmt::Display;
use std::path::Path;

/// A Rust error that knows which Python exception it raises (its message unchanged).
pub(crate) trait ToPyErr {
    /// The Python exception for this error.
    fn to_py(self) -> PyErr;
}

/// `.map_err(py_err)`: any [`ToPyErr`] error as its Python exception.
pub(crate) fn py_err<E: ToPyErr>(e: E) -> PyErr {
    e.to_py()
}

/// `InvalidInputError` with `msg`: an argument the binding itself rejects.
pub(crate) fn invalid(msg: impl Into<String>) -> PyErr {
    InvalidInputError::new_err(msg.into())
}

/// `OSError` naming `path` for a fixture that could not be written (any error type).
pub(crate) fn fixture_err<E: Display>(path: &Path) -> impl FnOnce(E) -> PyErr + '_ {
    move |e| PyOSError::new_err(format!("{}: cannot write fixture: {e}", path.display()))
}

/// Dataset errors: a missing file is `FileNotFoundError`, other I/O `OSError`; bad fields,
/// corrupt containers, unknown sources and missing user files each have their own class.
impl ToPyErr for DatasetError {
    fn to_py(self) -> PyErr {
        let msg = self.to_string();
        match self {
            DatasetError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => PyFileNotFoundError::new_err(msg),
            DatasetError::Io { .. } => PyOSError::new_err(msg),
            DatasetError::Invalid { .. } => InvalidInputError::new_err(msg),
            DatasetError::Corrupt { .. } => CorruptFileError::new_err(msg),
            DatasetError::UnknownSource { .. } => UnknownSourceError::new_err(msg),
            DatasetError::NeedsInput { .. } => NeedsInputError::new_err(msg),
        }
    }
}

/// Transitions-stage errors are invalid input (a bad config field or mismatched arrays).
impl ToPyErr for hoiprior_transitions::Error {
    fn to_py(self) -> PyErr {
        InvalidInputError::new_err(self.to_string())
    }
}

/// Hand-model errors (unknown model, bad parameters) are invalid input.
impl ToPyErr for hoiprior_core::CoreError {
    fn to_py(self) -> PyErr {
        InvalidInputError::new_err(self.to_string())
    }
}

/// Lift errors: dataset errors keep their class; config and provider problems are invalid
/// input; missing frames need input; an episode that cannot be lifted raises the base class.
impl ToPyErr for hoiprior_lift::LiftError {
    fn to_py(self) -> PyErr {
        use hoiprior_lift::LiftError as L;
        match self {
            L::Dataset(d) => d.to_py(),
            L::Config(_) | L::Provider { .. } => InvalidInputError::new_err(self.to_string()),
            L::Frames { .. } => NeedsInputError::new_err(self.to_string()),
            L::Episode { .. } | L::Object(_) | L::NoDepthAt { .. } | L::NothingLifted { .. } => HoipriorError::new_err(self.to_string()),
        }
    }
}

/// Align errors: config problems are invalid input, unreadable files need input; the rest
/// raise the base class.
impl ToPyErr for hoiprior_align::AlignError {
    fn to_py(self) -> PyErr {
        use hoiprior_align::AlignError as A;
        match self {
            A::Config(_) | A::Contact(hoiprior_core::contact::ContactError::Config(_)) => InvalidInputError::new_err(self.to_string()),
            A::Dataset(d) => d.to_py(),
            A::Input { .. } => NeedsInputError::new_err(self.to_string()),
            A::Contact(_) | A::Episode { .. } => HoipriorError::new_err(self.to_string()),
        }
    }
}

/// Prior-dataset errors: a bad config is invalid input, a missing file `FileNotFoundError`,
/// an unreadable file or a schema mismatch a corrupt file.
impl ToPyErr for hoiprior_datasets::prior::PriorError {
    fn to_py(self) -> PyErr {
        use hoiprior_datasets::prior::PriorError as X;
        match self {
            X::Config(_) => InvalidInputError::new_err(self.to_string()),
            X::File { ref reason, .. } if reason.contains("no such file") => PyFileNotFoundError::new_err(self.to_string()),
            X::File { .. } | X::SchemaVersion { .. } => CorruptFileError::new_err(self.to_string()),
        }
    }
}

/// Export errors: prior-file errors keep their class; a bad episode raises the base class.
impl ToPyErr for hoiprior_export::ExportError {
    fn to_py(self) -> PyErr {
        use hoiprior_export::ExportError as X;
        match self {
            X::Prior(p) => p.to_py(),
            X::Episode { .. } => HoipriorError::new_err(self.to_string()),
        }
    }
}

/// Per-episode chain errors: each stage's error keeps its class; a missing input needs input;
/// transitions and propagation failures raise the base class.
impl ToPyErr for hoiprior_jobs::pipeline::PipelineError {
    fn to_py(self) -> PyErr {
        use hoiprior_jobs::pipeline::PipelineError as P;
        match self {
            P::Dataset(d) => d.to_py(),
            P::Lift { source, .. } => source.to_py(),
            P::Align { source, .. } => source.to_py(),
            P::Export { source, .. } => source.to_py(),
            P::Input { .. } => NeedsInputError::new_err(self.to_string()),
            P::Transitions { .. } | P::Propagate { .. } => HoipriorError::new_err(self.to_string()),
        }
    }
}

/// Job-runner errors: a bad job file is invalid input; dataset errors keep their class; the
/// rest raise the base class.
impl ToPyErr for hoiprior_jobs::JobError {
    fn to_py(self) -> PyErr {
        match self {
            hoiprior_jobs::JobError::Spec(_) => InvalidInputError::new_err(self.to_string()),
            hoiprior_jobs::JobError::Dataset(d) => d.to_py(),
            _ => HoipriorError::new_err(self.to_string()),
        }
    }
}

/// A job file that cannot be loaded: as the job runner's error (invalid input).
impl ToPyErr for hoiprior_jobs::spec::SpecError {
    fn to_py(self) -> PyErr {
        hoiprior_jobs::JobError::from(self).to_py()
    }
}

/// QA errors: a bad config or gate is invalid input; the rest raise the base class.
impl ToPyErr for hoiprior_qa::QaError {
    fn to_py(self) -> PyErr {
        match self {
            hoiprior_qa::QaError::Config(_) | hoiprior_qa::QaError::Gate { .. } => InvalidInputError::new_err(self.to_string()),
            other => HoipriorError::new_err(other.to_string()),
        }
    }
}

/// Generator errors: bad config or data is invalid input, a bad checkpoint a corrupt file, a
/// missing text encoder needs input.
impl ToPyErr for hoiprior_generators::GenError {
    fn to_py(self) -> PyErr {
        use hoiprior_generators::GenError as G;
        match self {
            G::Config { .. } | G::Data { .. } => InvalidInputError::new_err(self.to_string()),
            G::Checkpoint { .. } => CorruptFileError::new_err(self.to_string()),
            G::Text { .. } => NeedsInputError::new_err(self.to_string()),
        }
    }
}

/// An evaluation that cannot run is always about its folder or an option (a failure on one
/// episode is in the report instead): invalid input.
impl ToPyErr for hoiprior_jobs::eval::EvalError {
    fn to_py(self) -> PyErr {
        InvalidInputError::new_err(self.to_string())
    }
}
