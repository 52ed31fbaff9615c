//! The shape every stage shares: a reporter for warnings and the run key (hash of stage name,
//! stage version, config and inputs) used for incremental reprocessing.
//!
//! A stage crate exposes `NAME`, `VERSION`, a serde `Config` with documented defaults, typed
//! inputs and outputs, and `run(&Config, inputs, &mut dyn Reporter) -> Result<Output, Error>`:
//! pure (no files, no logging); warnings go to the reporter.

use hoiprior_schemas::Side;
use hoiprior_schemas::stage::{Severity, StageWarning};
use serde::Serialize;
use sha2::{Digest, Sha256};

/// Where a stage sends its warnings.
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
