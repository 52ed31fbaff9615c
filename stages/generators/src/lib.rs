//! Stage `generators`: train, sample and validate grasp generators on the prior dataset.
//!
//! Three models, trained on the CPU with burn (Flex backend) from the exported prior
//! (`hoiprior-export`'s HDF5 files and manifest), nothing downloaded:
//! - `flow`: FlowHOI's grasp generator, conditional flow matching with x-prediction over the
//!   grasp-phase window (linear path, Euler sampler), conditioned on the object's BPS, the
//!   instruction's all-MiniLM-L6-v2 embedding ([`text`], run in plain Rust) and the initial
//!   hand-object state, with a symmetric InfoNCE motion-text term;
//! - `ddpm`: the DDPM baseline on exactly that representation and conditioning;
//! - `sns`: SNS-Grasp, DDPM over single-frame grasps conditioned on intent and object, with the
//!   intent recognizer, semantic-guided noise scaling and the alignment solver as refinement.
//!
//! Inputs: a training config ([`config::TrainConfig`]) naming a prior dataset; a checkpoint
//! folder; object meshes and instructions for sampling. Outputs: checkpoints (safetensors, the
//! config, the dataset hash, loss curves), validation reports ([`run::ValidationReport`],
//! scored with `core`'s metrics and simulation as QA scores the data), sampled grasps (arrays and
//! canonical MCAP recordings).
//!
//! It does not train on a GPU (burn's CUDA backend is not built), does not read raw recordings
//! (only the prior dataset), and does not tune hyperparameters.
pub mod config;
pub mod data;
pub mod diffusion;
pub mod generate;
pub mod nn;
pub mod repr;
pub mod run;
pub mod sample;
pub mod score;
pub mod text;
pub mod train;

pub use config::{IntentRules, TrainConfig};
pub use run::{Train, TrainInput};

/// Stage name (run keys, provenance).
pub const NAME: &str = "generators";
/// Stage version: bump when trained models change for the same config and dataset.
pub const VERSION: &str = "1.1.0";

/// Errors of the generators stage; messages start with the path involved.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{path}: {reason}")]
    Config { path: std::path::PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Data { path: std::path::PathBuf, reason: String },
    #[error("{path}: {reason}")]
    Checkpoint { path: std::path::PathBuf, reason: String },
    #[error("{path}: text model: {reason}")]
    Text { path: std::path::PathBuf, reason: String },
}

impl GenError {
    pub fn config(path: &std::path::Path, reason: impl Into<String>) -> Self {
        GenError::Config { path: path.into(), reason: reason.into() }
    }
    pub fn data(path: &std::path::Path, reason: impl Into<String>) -> Self {
        GenError::Data { path: path.into(), reason: reason.into() }
    }
    pub fn checkpoint(path: &std::path::Path, reason: impl Into<String>) -> Self {
        GenError::Checkpoint { path: path.into(), reason: reason.into() }
    }
}
