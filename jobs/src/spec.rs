//! Job specs: a TOML file naming the inputs, the stages with their configs, the output dataset,
//! the artifact store and how to execute. Every table refuses unknown keys; every error names
//! the file, the line and the key.
//!
//! Relative paths are taken from the job file's folder, so a job means the same thing from any
//! working directory.

use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// A bad job file: the path, the line (1-based; 0 when unknown), the key and what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{path}:{line}: {key}: {reason}", path = path.display())]
pub struct SpecError {
    pub path: PathBuf,
    pub line: usize,
    pub key: String,
    pub reason: String,
}

/// Where a job's episodes come from.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Inputs {
    /// The dataset root (relative to the job file).
    pub root: PathBuf,
    /// `auto` (every supported source), `mcap`, `egodex`, `hot3d` or `grab`.
    #[serde(default = "default_kind")]
    pub kind: String,
    /// Globs relative to `root` (default: the kind's own, e.g. `**/*.mcap`).
    #[serde(default)]
    pub globs: Vec<String>,
    /// Generate synthetic episodes into `root` first (files already there are kept).
    #[serde(default)]
    pub synthetic: Option<SyntheticInputs>,
}

fn default_kind() -> String {
    "auto".into()
}

/// Synthetic episodes a job generates as its inputs (`hoi synth` with these settings).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SyntheticInputs {
    pub episodes: usize,
    #[serde(default)]
    pub seed: u64,
    #[serde(default = "default_frames")]
    pub frames: usize,
    /// Ray-cast RGB, depth and masks (needed by `lift`; slower).
    #[serde(default)]
    pub render: bool,
    /// Scale range of the grasped object against its kind as built, drawn per episode
    /// (`[1, 1]`, the default: objects as built).
    #[serde(default = "default_size_range")]
    pub size_range: [f64; 2],
}

fn default_size_range() -> [f64; 2] {
    [1.0, 1.0]
}

fn default_frames() -> usize {
    150
}

/// Where results go.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Output {
    /// The prior dataset folder.
    pub dataset: PathBuf,
    /// The artifact store and run catalog (a folder; any path a cluster shares).
    pub store: PathBuf,
}

/// How tasks run.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Execution {
    /// `local` or `ray`.
    #[serde(default = "default_executor")]
    pub executor: String,
    /// Parallel episodes (local threads or Ray tasks in flight); 0 = all cores.
    #[serde(default)]
    pub workers: usize,
    /// Ray cluster address (`auto`, `ray://host:10001`); empty starts a local Ray.
    #[serde(default)]
    pub ray_address: String,
}

fn default_executor() -> String {
    "local".into()
}

impl Default for Execution {
    fn default() -> Self {
        Execution { executor: default_executor(), workers: 0, ray_address: String::new() }
    }
}

/// The hand model of every stage.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Hand {
    /// `open`, `mano:PATH.npz[,pca=N]` or `umetrack:PATH.json` (paths relative to the job file).
    #[serde(default = "default_model")]
    pub model: String,
}

fn default_model() -> String {
    "open".into()
}

impl Default for Hand {
    fn default() -> Self {
        Hand { model: default_model() }
    }
}

/// The stages and their configs. `ingest`, `transitions`, `align`, `propagate` and `export`
/// always run; `lift` runs when its table is present (the objects then come from `lift`, not
/// from the episode's own meshes).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Stages {
    pub transitions: hoiprior_transitions::Config,
    pub lift: Option<hoiprior_lift::Config>,
    pub align: hoiprior_align::Config,
    pub propagate: hoiprior_propagate::Config,
    pub export: hoiprior_export::Config,
}

/// The QA report a job writes after its run (stage `qa` over the whole dataset).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QaJob {
    /// The report folder (relative to the job file).
    pub out: PathBuf,
    /// Another prior dataset to compare with.
    #[serde(default)]
    pub against: Option<PathBuf>,
    /// Gates (`penetration_depth_cm.p95>0.5`): a run whose report fails one exits with 4.
    #[serde(default)]
    pub fail_on: Vec<String>,
    /// The report's settings (thresholds, views, image size; the hand model is the job's).
    #[serde(default)]
    pub config: hoiprior_qa::Config,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JobInfo {
    pub name: String,
    #[serde(default)]
    pub description: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct JobFile {
    job: JobInfo,
    inputs: Inputs,
    output: Output,
    #[serde(default)]
    execution: Execution,
    #[serde(default)]
    hand: Hand,
    #[serde(default)]
    stages: Stages,
    #[serde(default)]
    qa: Option<QaJob>,
}

/// A loaded job: paths resolved against the job file's folder.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct JobSpec {
    /// The job file.
    pub path: PathBuf,
    pub job: JobInfo,
    pub inputs: Inputs,
    pub output: Output,
    pub execution: Execution,
    pub hand: Hand,
    pub stages: Stages,
    pub qa: Option<QaJob>,
}

const KINDS: [&str; 5] = ["auto", "mcap", "egodex", "hot3d", "grab"];

impl JobSpec {
    /// Read and check the job file at `path`.
    pub fn load(path: &Path) -> Result<JobSpec, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|e| SpecError {
            path: path.into(),
            line: 0,
            key: "(file)".into(),
            reason: format!("cannot read: {e}"),
        })?;
        Self::parse(path, &text)
    }

    /// Parse job `text` (from the file `path`, used in errors and to resolve relative paths).
    pub fn parse(path: &Path, text: &str) -> Result<JobSpec, SpecError> {
        let f: JobFile = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1).unwrap_or(0);
            let msg = e.message();
            let key = if msg.starts_with("unknown field") || msg.starts_with("missing field") {
                msg.split('`').nth(1).map(str::to_string)
            } else {
                // A bad value: the key written on the error's line.
                text.lines().nth(line.saturating_sub(1)).and_then(|l| l.split_once('=')).map(|(k, _)| k.trim().to_string())
            }
            .unwrap_or_else(|| "(toml)".into());
            SpecError { path: path.into(), line, key, reason: e.message().trim().to_string() }
        })?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let resolve = |p: &Path| normalize(&if p.is_absolute() { p.to_path_buf() } else { base.join(p) });
        let bad = |section: &str, key: &str, reason: String| SpecError {
            path: path.into(),
            line: line_of(text, section, key),
            key: if key.is_empty() { section.to_string() } else { format!("{section}.{key}") },
            reason,
        };
        if !KINDS.contains(&f.inputs.kind.as_str()) {
            return Err(bad("inputs", "kind", format!("{:?}: expected one of {}", f.inputs.kind, KINDS.join(", "))));
        }
        if !["local", "ray"].contains(&f.execution.executor.as_str()) {
            return Err(bad("execution", "executor", format!("{:?}: expected local or ray", f.execution.executor)));
        }
        if f.job.name.is_empty() || !f.job.name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c)) {
            return Err(bad("job", "name", format!("{:?}: expected letters, digits, '-', '_' or '.'", f.job.name)));
        }
        if let Some(s) = &f.inputs.synthetic
            && s.episodes == 0
        {
            return Err(bad("inputs.synthetic", "episodes", "must be at least 1".into()));
        }
        if let Some(s) = &f.inputs.synthetic
            && let Some(reason) = hoiprior_datasets::synth::check_size_range(s.size_range)
        {
            return Err(bad("inputs.synthetic", "size_range", reason));
        }
        for g in &f.inputs.globs {
            glob::Pattern::new(g).map_err(|e| bad("inputs", "globs", format!("{g:?}: {e}")))?;
        }
        let st = &f.stages;
        st.transitions.validate().map_err(|e| bad("stages.transitions", "", e.to_string()))?;
        if let Some(l) = &st.lift {
            l.validate().map_err(|e| bad("stages.lift", "", e.to_string()))?;
        }
        st.align.validate().map_err(|e| bad("stages.align", "", e.to_string()))?;
        st.propagate.validate().map_err(|e| bad("stages.propagate", "", e.to_string()))?;
        st.export.validate().map_err(|e| bad("stages.export", "", e.to_string()))?;
        let mut hand = f.hand.clone();
        if let Some((kind, rest)) = hand.model.split_once(':') {
            let (file, opts) = rest.split_once(',').map(|(a, b)| (a, Some(b))).unwrap_or((rest, None));
            let file = resolve(Path::new(file)).display().to_string();
            hand.model = format!("{kind}:{file}{}", opts.map(|o| format!(",{o}")).unwrap_or_default());
        }
        hoiprior_core::hand::ModelSpec::parse(&hand.model).map_err(|e| bad("hand", "model", e.to_string()))?;
        let qa = match f.qa {
            Some(mut q) => {
                q.config.model = hand.model.clone();
                q.config.validate().map_err(|e| bad("qa.config", "", e.to_string()))?;
                for g in &q.fail_on {
                    hoiprior_qa::gates::Gate::parse(g).map_err(|e| bad("qa", "fail_on", e.to_string()))?;
                }
                q.out = resolve(&q.out);
                q.against = q.against.as_deref().map(resolve);
                Some(q)
            }
            None => None,
        };
        Ok(JobSpec {
            path: path.into(),
            job: f.job,
            inputs: Inputs { root: resolve(&f.inputs.root), ..f.inputs },
            output: Output { dataset: resolve(&f.output.dataset), store: resolve(&f.output.store) },
            execution: f.execution,
            hand,
            stages: f.stages,
            qa,
        })
    }

    /// The globs to match under the inputs root.
    pub fn globs(&self) -> Vec<String> {
        if !self.inputs.globs.is_empty() {
            return self.inputs.globs.clone();
        }
        let of = |k: &str| -> Vec<&str> {
            match k {
                "mcap" => vec!["**/*.mcap"],
                "egodex" => vec!["**/*.hdf5"],
                "hot3d" => vec!["**/metadata.json"],
                "grab" => vec!["**/*.npz"],
                _ => vec!["**/*.mcap", "**/*.hdf5", "**/metadata.json", "**/*.npz"],
            }
        };
        of(&self.inputs.kind).into_iter().map(str::to_string).collect()
    }
}

/// `p` with `.` and `dir/..` removed, lexically (no file system access).
fn normalize(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir if matches!(out.components().next_back(), Some(Component::Normal(_))) => {
                out.pop();
            }
            c => out.push(c),
        }
    }
    if out.as_os_str().is_empty() { PathBuf::from(".") } else { out }
}

/// The 1-based line of `key` in table `[section]` of `text` (the table's header when the key is
/// empty or not written; 0 when neither is found).
fn line_of(text: &str, section: &str, key: &str) -> usize {
    let mut in_section = false;
    let mut header = 0;
    for (i, line) in text.lines().enumerate() {
        let t = line.trim();
        if t.starts_with('[') {
            in_section = t.trim_matches(|c| c == '[' || c == ']').trim() == section;
            if in_section {
                header = i + 1;
            }
            continue;
        }
        if in_section && !key.is_empty() && t.split('=').next().is_some_and(|k| k.trim() == key) {
            return i + 1;
        }
    }
    header
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "[job]\nname = \"t\"\n[inputs]\nroot = \"in\"\n[output]\ndataset = \"out\"\nstore = \"store\"\n";

    #[test]
    fn the_ready_made_jobs_parse() {
        let dir = PathBuf::from(std::env::var_os("CARGO_MANIFEST_DIR").expect("cargo test sets CARGO_MANIFEST_DIR"));
        for name in ["demo", "egodex", "hot3d", "hot3d-window", "qa"] {
            let s = JobSpec::load(&dir.join(format!("{name}.toml"))).unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(s.stages.lift.is_some(), name == "egodex", "{name}");
            assert_eq!(s.qa.is_some(), name == "demo" || name == "qa", "{name}");
        }
    }

    #[test]
    fn paths_resolve_against_the_job_file() {
        let s = JobSpec::parse(Path::new("/jobs/x.toml"), GOOD).unwrap();
        assert_eq!(s.inputs.root, Path::new("/jobs/in"));
        assert_eq!(s.output.store, Path::new("/jobs/store"));
        assert_eq!(s.execution.executor, "local");
        assert_eq!(s.globs().len(), 4);
    }

    #[test]
    fn unknown_key_names_file_line_and_key() {
        let text = format!("{GOOD}[stages.align]\nmax_iterations = 3\nbogus_key = 1\n");
        let e = JobSpec::parse(Path::new("j.toml"), &text).unwrap_err();
        assert_eq!(e.line, 10, "{e}");
        assert_eq!(e.key, "bogus_key");
        assert!(e.to_string().starts_with("j.toml:10: bogus_key: unknown field"), "{e}");
    }

    #[test]
    fn bad_values_name_their_key() {
        let text = GOOD.replace("[inputs]\n", "[inputs]\nkind = \"video\"\n");
        let e = JobSpec::parse(Path::new("j.toml"), &text).unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (4, "inputs.kind"), "{e}");
        let text = format!("{GOOD}[stages.export]\nwindow_frames = 0\n");
        let e = JobSpec::parse(Path::new("j.toml"), &text).unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (8, "stages.export"), "{e}");
        assert!(e.reason.contains("window_frames"), "{e}");
        let e = JobSpec::parse(Path::new("j.toml"), "[job]\nname = \"t\"\n").unwrap_err();
        assert!(e.reason.contains("missing field `inputs`"), "{e}");
        let e = JobSpec::parse(Path::new("j.toml"), &GOOD.replace("\"in\"", "3")).unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (4, "root"), "{e}");
        let sized = format!("{GOOD}[inputs.synthetic]\nepisodes = 2\nsize_range = [0.95, 1.25]\n");
        assert_eq!(JobSpec::parse(Path::new("j.toml"), &sized).unwrap().inputs.synthetic.unwrap().size_range, [0.95, 1.25]);
        let plain = format!("{GOOD}[inputs.synthetic]\nepisodes = 2\n");
        assert_eq!(JobSpec::parse(Path::new("j.toml"), &plain).unwrap().inputs.synthetic.unwrap().size_range, [1.0, 1.0]);
        let e = JobSpec::parse(Path::new("j.toml"), &sized.replace("[0.95, 1.25]", "[1.3, 1.1]")).unwrap_err();
        assert_eq!(e.key, "inputs.synthetic.size_range", "{e}");
        assert!(e.to_string().starts_with("j.toml:") && e.reason.contains("lo ≤ hi"), "{e}");
    }
}
