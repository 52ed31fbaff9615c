//! Records shared by every stage: warnings and the run identity used for incremental
//! reprocessing.

use crate::Side;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How bad a stage warning is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Severity {
    /// Worth knowing (e.g. a short gap was bridged); the result is complete.
    Info,
    /// Part of the result is missing or uncertain (e.g. a long gap was not bridged).
    Warning,
}

/// One warning a stage raised for one episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StageWarning {
    /// Stage name (`transitions`, `lift`, ...).
    pub stage: String,
    pub severity: Severity,
    /// Stable machine-readable code (`gap_not_bridged`, `glitch_rejected`, ...).
    pub code: String,
    /// What happened, for people.
    pub message: String,
    /// The hand it concerns, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hand: Option<Side>,
    /// First frame (0-based) it concerns, if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frame: Option<usize>,
}
