//! Stage `generators`: train and validate grasp generators on the prior dataset.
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
