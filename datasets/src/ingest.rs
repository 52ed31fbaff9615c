//! Stage `ingest`: a source read into the episode model (the adapters check units and frames),
//! its kind checked against the one a job expects, and its summary ([`InspectReport`]).

use crate::{DatasetError, LoadedEpisode, detect_source, inspect};
use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage, Warn};
use hoiprior_schemas::stage::Severity;
use hoiprior_schemas::{InspectReport, SourceKind};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Stage name.
pub const NAME: &str = "ingest";
/// Stage version (the job runner appends the episode model's schema version).
pub const VERSION: &str = "1.1.0";

const WARN: Warn = Warn { stage: NAME };

/// Settings of `ingest`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct IngestConfig {
    /// The source kind the job reads: `auto`, `egodex`, `hot3d`, `grab` or `mcap` (which also
    /// takes synthetic recordings).
    pub kind: String,
}

impl Default for IngestConfig {
    fn default() -> Self {
        IngestConfig { kind: "auto".into() }
    }
}

/// One source, its kind ([`source_kind`]) and its loaded episode.
#[derive(Debug, Clone, Copy)]
pub struct IngestInput<'a> {
    pub source: &'a Path,
    pub kind: SourceKind,
    pub loaded: &'a LoadedEpisode,
}

/// The kind of `source`, checked against the one `config` expects. Cheap (no file is read
/// beyond what recognizing the source needs): callers check it before loading the episode.
pub fn source_kind(config: &IngestConfig, source: &Path) -> Result<SourceKind, IngestError> {
    let kind = detect_source(source)?;
    let k = kind.as_str();
    if config.kind != "auto" && k != config.kind && !(config.kind == "mcap" && k == "synthetic") {
        return Err(IngestError::Kind { path: source.into(), found: k.into(), expected: config.kind.clone() });
    }
    Ok(kind)
}

/// Errors of `ingest` (the source's path first).
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    #[error("{path}: a {found} source, but the job reads {expected} inputs")]
    Kind { path: PathBuf, found: String, expected: String },
    #[error("{path}: the episode has no frames")]
    Empty { path: PathBuf },
}

/// Stage `ingest`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Ingest;

impl Stage for Ingest {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Episode;
    type Config = IngestConfig;
    type Input<'a> = IngestInput<'a>;
    type Output = InspectReport;
    type Error = IngestError;

    fn run_key(config: &IngestConfig, input: &IngestInput<'_>) -> String {
        let mut k = RunKey::new(NAME, VERSION, config);
        k.bytes(input.source.display().to_string().as_bytes()).bytes(input.loaded.episode.meta.id.as_bytes());
        k.finish()
    }

    /// The summary of the episode; `input.kind` is [`source_kind`]'s (checked by the caller
    /// before loading).
    fn run(_config: &IngestConfig, input: &mut IngestInput<'_>, reporter: &mut dyn Reporter) -> Result<InspectReport, IngestError> {
        if input.loaded.episode.is_empty() {
            return Err(IngestError::Empty { path: input.source.into() });
        }
        let report = inspect::summarize(input.loaded, input.source, input.kind);
        for w in &report.warnings {
            reporter.report(WARN.make(Severity::Warning, "source", w.clone(), None, None));
        }
        Ok(report)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_kind_is_checked_before_anything_is_read() {
        let d = tempfile::tempdir().unwrap();
        let path = d.path().join("e.mcap");
        std::fs::write(&path, b"not read").unwrap();
        let cfg = |kind: &str| IngestConfig { kind: kind.into() };
        assert_eq!(source_kind(&cfg("auto"), &path).unwrap(), SourceKind::Mcap);
        assert_eq!(source_kind(&cfg("mcap"), &path).unwrap(), SourceKind::Mcap);
        let e = source_kind(&cfg("egodex"), &path).unwrap_err().to_string();
        assert!(e.contains("e.mcap") && e.contains("a mcap source, but the job reads egodex inputs"), "{e}");
        let missing = source_kind(&cfg("auto"), &d.path().join("gone.mcap")).unwrap_err().to_string();
        assert!(missing.contains("gone.mcap"), "{missing}");
    }
}
