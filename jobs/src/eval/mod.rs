//! The evaluation harnesses: each stage run on synthetic episodes with ground truth
//! (`hoi synth`) and scored against it. `hoi eval <stage>`, Python and the tests call these; the
//! command line only renders their reports.
//!
//! One bad episode never stops an evaluation: its error is kept in the report's `errors`.

pub mod align;
pub mod lift;
pub mod propagate;
pub mod transitions;

use hoiprior_datasets::synth::Truth;
use std::fmt::Display;
use std::path::{Path, PathBuf};

/// Why an evaluation could not run at all: its folder (missing, unlistable, without episodes
/// with truth) or an option. A failure on one episode is not one of these: it is kept in the
/// report's `errors`. The message names the folder, file or option.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct EvalError(pub String);

impl EvalError {
    pub fn msg(m: impl Display) -> Self {
        EvalError(m.to_string())
    }
}

/// `?` on the pipeline's errors keeps their message.
macro_rules! from_errors {
    ($($t:ty),* $(,)?) => {$(
        impl From<$t> for EvalError {
            fn from(e: $t) -> Self {
                EvalError(e.to_string())
            }
        }
    )*};
}
from_errors!(
    hoiprior_datasets::DatasetError,
    crate::pipeline::PipelineError,
    hoiprior_align::AlignError,
    hoiprior_lift::LiftError,
    hoiprior_transitions::Error,
    hoiprior_core::CoreError,
    std::io::Error,
);

/// What `Result` and `Option` gain here: an error message with what was being done in front.
pub trait Context<T> {
    fn context(self, what: impl Display) -> Result<T, EvalError>;
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T, EvalError>;
}

impl<T, E: Display> Context<T> for Result<T, E> {
    fn context(self, what: impl Display) -> Result<T, EvalError> {
        self.map_err(|e| EvalError(format!("{what}: {e}")))
    }
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T, EvalError> {
        self.map_err(|e| EvalError(format!("{}: {e}", what())))
    }
}

impl<T> Context<T> for Option<T> {
    fn context(self, what: impl Display) -> Result<T, EvalError> {
        self.ok_or_else(|| EvalError(what.to_string()))
    }
    fn with_context<D: Display>(self, what: impl FnOnce() -> D) -> Result<T, EvalError> {
        self.ok_or_else(|| EvalError(what().to_string()))
    }
}

/// Return an [`EvalError`] with a formatted message.
macro_rules! bail {
    ($($t:tt)*) => {
        return Err($crate::eval::EvalError(format!($($t)*)))
    };
}
pub(crate) use bail;

pub(crate) type Result<T, E = EvalError> = std::result::Result<T, E>;

/// The ground truth of a synthetic episode (`<id>.truth.json`).
pub fn read_truth(path: &Path) -> Result<Truth> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}: cannot read", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{}: not a truth file", path.display()))
}

/// Episodes with ground truth in `dir`: `<stem>.truth.json` next to `<stem>.mcap` or
/// `<stem>.hdf5` (the `hoi synth` layouts), searched one folder deep too.
pub fn truth_pairs(dir: &Path) -> Result<Vec<(PathBuf, PathBuf)>> {
    let mut out = Vec::new();
    let mut dirs = vec![dir.to_path_buf()];
    let rd = std::fs::read_dir(dir).with_context(|| format!("{}: cannot list", dir.display()))?;
    for e in rd.flatten() {
        if e.path().is_dir() {
            dirs.push(e.path());
        }
    }
    for d in dirs {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            let Some(stem) = p.file_name().and_then(|n| n.to_str()).and_then(|n| n.strip_suffix(".truth.json")) else { continue };
            let ep = ["mcap", "hdf5"].iter().map(|x| d.join(format!("{stem}.{x}"))).find(|c| c.exists());
            if let Some(ep) = ep {
                out.push((ep, p));
            }
        }
    }
    out.sort();
    Ok(out)
}
