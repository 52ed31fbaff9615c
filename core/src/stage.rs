//! The stage contract ([`Stage`]) every pipeline stage implements, the reporter its warnings go
//! to, and the run key (hash of stage name, stage version, config and inputs) used for
//! incremental reprocessing.

use hoiprior_schemas::Side;
use hoiprior_schemas::stage::{Severity, StageWarning};
use serde::Serialize;
use serde::de::DeserializeOwned;
use sha2::{Digest, Sha256};

/// What a stage runs over.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scope {
    /// One episode at a time (the unit of parallelism, caching and failure of a job).
    Episode,
    /// A whole prior dataset at once (the QA report, training the generators).
    Dataset,
}

/// The contract of a pipeline stage: a named, versioned, pure function of a typed config and a
/// typed input to a typed output, its warnings sent to a [`Reporter`].
///
/// `run` reads and writes no files and logs nothing (I/O is the caller's: the job engine, the
/// command line, Python); the same config and input give the same output. [`Stage::run_key`] is
/// the SHA-256 of the stage name, version, config and input that identifies a result.
pub trait Stage {
    /// Stage name (run keys, warnings, provenance, the run catalog).
    const NAME: &'static str;
    /// Stage version: bumped when the output changes for the same config and input.
    const VERSION: &'static str;
    /// Per episode, or over a whole dataset.
    const SCOPE: Scope;
    /// Settings, with documented defaults; unknown fields are refused.
    type Config: Serialize + DeserializeOwned + schemars::JsonSchema + Clone + std::fmt::Debug;
    /// What one run reads (borrowed).
    type Input<'a>;
    /// What one run produces.
    type Output;
    /// Why a run failed (the message names the file, field or frame).
    type Error: std::error::Error + Send + Sync + 'static;

    /// The key of this config and input (equal keys: equal outputs).
    fn run_key(config: &Self::Config, input: &Self::Input<'_>) -> String;

    /// Run the stage on one input; warnings go to `reporter`.
    fn run(config: &Self::Config, input: &mut Self::Input<'_>, reporter: &mut dyn Reporter) -> Result<Self::Output, Self::Error>;
}

/// Where a stage sends its warnings (structured: stage, severity, code, message, hand, frame).
pub trait Reporter {
    fn report(&mut self, warning: StageWarning);
}

/// A reporter that keeps every warning, in the order raised.
#[derive(Debug, Default, Clone)]
pub struct Collect(pub Vec<StageWarning>);

impl Reporter for Collect {
    fn report(&mut self, warning: StageWarning) {
        self.0.push(warning);
    }
}

/// Builds warnings for one stage.
#[derive(Debug, Clone, Copy)]
pub struct Warn {
    pub stage: &'static str,
}

impl Warn {
    /// A warning with `severity`, `code` and `message`, about `hand` from `frame` on.
    pub fn make(&self, severity: Severity, code: &str, message: String, hand: Option<Side>, frame: Option<usize>) -> StageWarning {
        StageWarning { stage: self.stage.to_string(), severity, code: code.to_string(), message, hand, frame }
    }
}

/// Incremental hashing of a stage run: feed the stage identity and config, then the inputs.
#[derive(Debug, Clone)]
pub struct RunKey(Sha256);

impl RunKey {
    /// Start with the stage name, its version and its config (serialized as JSON; configs are
    /// plain structs, so the field order is the declaration order and the text is stable).
    pub fn new<C: Serialize>(stage: &str, version: &str, config: &C) -> Self {
        let mut h = Sha256::new();
        for part in [stage, version, &serde_json::to_string(config).expect("stage configs serialize")] {
            h.update((part.len() as u64).to_le_bytes());
            h.update(part.as_bytes());
        }
        RunKey(h)
    }

    /// One key for several runs (the run keys of one stage over several grasps), in order.
    pub fn combine(keys: &[String]) -> String {
        let mut k = RunKey::new("combined", "", &());
        for key in keys {
            k.bytes(key.as_bytes());
        }
        k.finish()
    }

    /// Add raw input bytes.
    pub fn bytes(&mut self, b: &[u8]) -> &mut Self {
        self.0.update((b.len() as u64).to_le_bytes());
        self.0.update(b);
        self
    }

    /// Add numbers (bit patterns, so -0.0 and NaN payloads are distinguished, deterministically).
    pub fn f64s(&mut self, v: &[f64]) -> &mut Self {
        self.0.update((v.len() as u64).to_le_bytes());
        for x in v {
            self.0.update(x.to_bits().to_le_bytes());
        }
        self
    }

    /// The key as 64 hex characters.
    pub fn finish(self) -> String {
        hex::encode(self.0.finalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Serialize)]
    struct Cfg {
        a: f64,
    }

    #[test]
    fn run_key_changes_with_every_part() {
        let base = {
            let mut k = RunKey::new("s", "1", &Cfg { a: 1.0 });
            k.f64s(&[1.0, 2.0]);
            k.finish()
        };
        let again = {
            let mut k = RunKey::new("s", "1", &Cfg { a: 1.0 });
            k.f64s(&[1.0, 2.0]);
            k.finish()
        };
        assert_eq!(base, again);
        let variants =
            [RunKey::new("t", "1", &Cfg { a: 1.0 }), RunKey::new("s", "2", &Cfg { a: 1.0 }), RunKey::new("s", "1", &Cfg { a: 1.5 })];
        for mut k in variants {
            k.f64s(&[1.0, 2.0]);
            assert_ne!(k.finish(), base);
        }
        let mut k = RunKey::new("s", "1", &Cfg { a: 1.0 });
        k.f64s(&[1.0, 2.5]);
        assert_ne!(k.finish(), base);
    }
}
