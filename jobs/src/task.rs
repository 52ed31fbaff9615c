//! The records the planner, the executors, the driver and the run catalog exchange: input
//! episodes, planned tasks and why they run, task results, and the catalog's last state of a task.

use hoiprior_schemas::stage::StageWarning;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// One input episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeInput {
    /// Its path relative to the inputs root, without extension (`task/0`, `synth-1-0000`).
    pub id: String,
    pub path: PathBuf,
    /// SHA-256 of its content (every file of it).
    pub hash: String,
    /// Total size of its files (bytes): executors start the largest first.
    #[serde(default)]
    pub bytes: u64,
}

/// Why a task runs, or why not.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Reason {
    New,
    InputChanged,
    CodeVersionChanged,
    ConfigChanged,
    UpstreamChanged,
    PreviouslyFailed,
    ArtifactMissing,
    /// Skipped: the artifact of this key is in the store and the catalog has it as the last result.
    UpToDate,
    /// Skipped: the artifact of this key is in the store (made by another run or job).
    Cached,
    /// Skipped: `hoi retry --failed` runs only what failed.
    NotRequested,
}

impl Reason {
    pub fn as_str(self) -> &'static str {
        match self {
            Reason::New => "new",
            Reason::InputChanged => "input changed",
            Reason::CodeVersionChanged => "code version changed",
            Reason::ConfigChanged => "config changed",
            Reason::UpstreamChanged => "upstream changed",
            Reason::PreviouslyFailed => "previously failed",
            Reason::ArtifactMissing => "artifact missing",
            Reason::UpToDate => "up to date",
            Reason::Cached => "cached",
            Reason::NotRequested => "not requested",
        }
    }
}

/// One planned (episode, stage) task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PlannedTask {
    pub stage: String,
    pub key: String,
    pub version: String,
    pub config_hash: String,
    /// Upstream stage → key.
    pub upstream: BTreeMap<String, String>,
    pub run: bool,
    pub reason: Reason,
}

/// One episode's tasks: what a worker executes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Unit {
    pub episode: EpisodeInput,
    pub tasks: Vec<PlannedTask>,
}

impl Unit {
    pub fn runs(&self) -> bool {
        self.tasks.iter().any(|t| t.run)
    }
}

/// How a task ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Failed,
    /// Not run because a stage before it failed.
    Blocked,
    Skipped,
}

impl Status {
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Ok => "ok",
            Status::Failed => "failed",
            Status::Blocked => "blocked",
            Status::Skipped => "skipped",
        }
    }
}

/// One task's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskResult {
    pub stage: String,
    pub status: Status,
    pub seconds: f64,
    pub error: Option<String>,
    /// The stage's warnings, structured as it raised them.
    pub warnings: Vec<StageWarning>,
    pub bytes: u64,
}

/// One unit's results, in task order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct UnitResult {
    pub episode: String,
    pub tasks: Vec<TaskResult>,
}

/// A task and its result as the catalog records them.
#[derive(Debug)]
pub struct Recorded<'a> {
    pub episode: &'a str,
    pub input_hash: &'a str,
    pub task: &'a PlannedTask,
    pub result: &'a TaskResult,
}

/// The last result of one (job, episode, stage): what the planner compares against.
#[derive(Debug, Clone, PartialEq)]
pub struct Prev {
    pub key: String,
    pub status: String,
    pub version: String,
    pub config_hash: String,
    pub input_hash: String,
    /// Upstream stage → its key.
    pub upstream: BTreeMap<String, String>,
}
