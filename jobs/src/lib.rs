//! # hoiprior-jobs
//!
//! The per-episode pipeline and the job runner shared by the `hoi` command line and the Python
//! package.
//!
//! * [`pipeline`]: transitions → align → propagate → export on one episode (`hoi export`).
//! * [`spec`]: job files (TOML). [`engine`]: stages as tasks, the pure planner, unit execution,
//!   the driver. [`store`]: the content-addressed artifact store. [`catalog`]: the SQLite run
//!   catalog. [`job_stages`]: the hoiprior stages as engine stages. [`job`]: a job end to end
//!   (run, plan, status, gc) with the prior dataset as its output.
//! * Inputs: episode files (any supported source), job specs, stage configs.
//! * Outputs: prior datasets, artifacts, the catalog, run summaries.
//! * Does not: print (the binary does), or schedule across machines itself (Ray does, through
//!   the Python package's executor, with this crate's driver owning the catalog).

pub mod catalog;
pub mod driver;
pub mod engine;
pub mod eval;
pub mod job;
pub mod job_stages;
pub mod pipeline;
pub mod reference;
pub mod spec;
pub mod store;
pub mod task;

use std::path::PathBuf;

/// Errors of the job runner. A stage's failure on one episode is not one of these: it is
/// recorded in the catalog and the episode quarantined.
#[derive(Debug, thiserror::Error)]
pub enum JobError {
    #[error(transparent)]
    Spec(#[from] spec::SpecError),
    #[error("{path}: {reason}")]
    Io { path: PathBuf, reason: String },
    #[error("{path}: run catalog: {reason}")]
    Catalog { path: PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Input { path: PathBuf, reason: String },
    #[error(transparent)]
    Dataset(#[from] hoiprior_datasets::DatasetError),
    #[error(transparent)]
    Prior(#[from] hoiprior_datasets::prior::PriorError),
    #[error("qa report: {0}")]
    Qa(#[from] hoiprior_qa::QaError),
    /// A result that does not fit the plan (an executor's bug).
    #[error("executor protocol: {0}")]
    Protocol(String),
}
