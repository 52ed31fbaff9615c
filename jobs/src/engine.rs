//! The job engine: stages as tasks per episode, a pure planner, unit execution, and the driver
//! that owns the catalog and the output dataset.
//!
//! * A [`Stage`] names its inputs (upstream stages), its version and the config it reads, and
//!   turns its inputs' artifact folders into its own artifact folder.
//! * [`plan`] is pure: from the episodes (with content hashes), the stages and the catalog's last
//!   state it gives each (episode, stage) task its key and whether and why it runs.
//! * [`execute_unit`] runs one episode's stale tasks in order against the store; executors (local
//!   threads, Ray tasks) call it, anywhere the store is reachable.
//! * The [`Driver`] plans, hands out units, records results (the catalog's one writer),
//!   publishes exported episodes into the dataset, and writes the summary.

use crate::JobError;
use crate::catalog::{Catalog, Prev};
use crate::store::Store;
use hoiprior_datasets::LoadedEpisode;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

/// What a stage's `run` sees.
#[derive(Debug)]
pub struct TaskCtx<'a> {
    /// The episode's source (file or clip folder).
    pub source: &'a Path,
    /// Artifact folders of the upstream stages, by stage name.
    pub inputs: BTreeMap<String, PathBuf>,
    /// Task keys of the upstream stages, by stage name.
    pub input_keys: BTreeMap<String, String>,
    /// This task's key.
    pub key: &'a str,
    /// The (empty) folder to write the artifact into.
    pub out: PathBuf,
    /// Warnings for the catalog and the report.
    pub warnings: Vec<String>,
    loaded: &'a OnceLock<Result<LoadedEpisode, String>>,
}

impl<'a> TaskCtx<'a> {
    /// The episode, loaded once per unit (every stage of an episode shares it).
    pub fn episode(&self) -> Result<&'a LoadedEpisode, String> {
        let (loaded, source): (&'a OnceLock<_>, &'a Path) = (self.loaded, self.source);
        loaded.get_or_init(|| hoiprior_datasets::load_episode(source).map_err(|e| e.to_string())).as_ref().map_err(Clone::clone)
    }

    /// The artifact folder of upstream stage `name`.
    pub fn input(&self, name: &str) -> Result<&Path, String> {
        self.inputs.get(name).map(PathBuf::as_path).ok_or_else(|| format!("stage input {name} missing"))
    }
}

/// One stage of a job.
pub trait Stage: Send + Sync + std::fmt::Debug {
    fn name(&self) -> &'static str;
    /// The stage's code version: a change re-runs it.
    fn version(&self) -> String;
    /// The config the stage reads (a change re-runs it and what is downstream).
    fn config(&self) -> serde_json::Value;
    /// Upstream stages whose artifacts it reads.
    fn inputs(&self) -> Vec<&'static str>;
    /// Write the artifact into `ctx.out`. The message of an error names the file and the reason.
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), String>;
}

/// The stages of a job, in dependency order.
#[derive(Debug)]
pub struct Pipeline {
    pub stages: Vec<Box<dyn Stage>>,
}

/// A stage as the planner sees it.
#[derive(Debug, Clone)]
pub struct StageInfo {
    pub name: String,
    pub version: String,
    pub config_hash: String,
    pub config: serde_json::Value,
    pub inputs: Vec<String>,
}

impl Pipeline {
    pub fn infos(&self) -> Vec<StageInfo> {
        self.stages
            .iter()
            .map(|s| {
                let config = s.config();
                StageInfo {
                    name: s.name().into(),
                    version: s.version(),
                    config_hash: hoiprior_datasets::sha256_hex(config.to_string().as_bytes()),
                    config,
                    inputs: s.inputs().into_iter().map(str::to_string).collect(),
                }
            })
            .collect()
    }

    fn get(&self, name: &str) -> Option<&dyn Stage> {
        self.stages.iter().find(|s| s.name() == name).map(|s| s.as_ref())
    }
}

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

/// Which tasks a run does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Everything stale (new, changed, failed before).
    All,
    /// Only the episodes with a task that failed last time (`hoi retry --failed`).
    FailedOnly,
}

/// The key of a task.
pub fn task_key(stage: &StageInfo, upstream: &BTreeMap<String, String>, input_hash: &str) -> String {
    let v = serde_json::json!({
        "stage": stage.name, "version": stage.version, "config": stage.config, "inputs": upstream, "source": input_hash,
    });
    hoiprior_datasets::sha256_hex(v.to_string().as_bytes())
}

/// Plan every (episode, stage) task: its key, and whether and why it runs. Pure: `prev` is the
/// catalog's last state of (episode, stage), `has` whether the store holds an artifact.
pub fn plan(
    stages: &[StageInfo],
    episodes: &[EpisodeInput],
    prev: &dyn Fn(&str, &str) -> Option<Prev>,
    has: &dyn Fn(&str) -> bool,
    mode: Mode,
) -> Vec<Unit> {
    episodes
        .iter()
        .map(|ep| {
            let failed_before = stages.iter().any(|s| prev(&ep.id, &s.name).is_some_and(|p| p.status != "ok" && p.status != "skipped"));
            let mut keys: BTreeMap<String, String> = BTreeMap::new();
            let mut rerun: BTreeSet<String> = BTreeSet::new();
            let mut tasks = Vec::new();
            for s in stages {
                let upstream: BTreeMap<String, String> = s.inputs.iter().filter_map(|i| Some((i.clone(), keys.get(i)?.clone()))).collect();
                let key = task_key(s, &upstream, &ep.hash);
                let p = prev(&ep.id, &s.name);
                let upstream_runs = s.inputs.iter().any(|i| rerun.contains(i));
                let (run, reason) = if has(&key) && !upstream_runs {
                    (false, if p.as_ref().is_some_and(|p| p.key == key && p.status == "ok") { Reason::UpToDate } else { Reason::Cached })
                } else {
                    let reason = match &p {
                        None => Reason::New,
                        Some(p) if p.key == key => {
                            if p.status == "ok" {
                                if upstream_runs { Reason::UpstreamChanged } else { Reason::ArtifactMissing }
                            } else {
                                Reason::PreviouslyFailed
                            }
                        }
                        Some(p) if p.input_hash != ep.hash => Reason::InputChanged,
                        Some(p) if p.version != s.version => Reason::CodeVersionChanged,
                        Some(p) if p.config_hash != s.config_hash => Reason::ConfigChanged,
                        Some(_) => Reason::UpstreamChanged,
                    };
                    if mode == Mode::FailedOnly && !failed_before { (false, Reason::NotRequested) } else { (true, reason) }
                };
                if run {
                    rerun.insert(s.name.clone());
                }
                keys.insert(s.name.clone(), key.clone());
                tasks.push(PlannedTask {
                    stage: s.name.clone(),
                    key,
                    version: s.version.clone(),
                    config_hash: s.config_hash.clone(),
                    upstream,
                    run,
                    reason,
                });
            }
            Unit { episode: ep.clone(), tasks }
        })
        .collect()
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
    pub warnings: Vec<String>,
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

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_else(|| "(no message)".into())
}

/// Run a unit's tasks in order against `store`: the tasks marked to run are executed (a panic is
/// caught and reported as the task's failure); after a failure the rest are blocked.
pub fn execute_unit(pipeline: &Pipeline, store: &Store, unit: &Unit) -> UnitResult {
    let loaded = OnceLock::new();
    let mut failed: Option<String> = None;
    let mut results = Vec::new();
    for t in &unit.tasks {
        let skipped = |status, error| TaskResult { stage: t.stage.clone(), status, seconds: 0.0, error, warnings: vec![], bytes: 0 };
        if let Some(stage) = &failed {
            results.push(skipped(Status::Blocked, Some(format!("not run: stage {stage} failed"))));
            continue;
        }
        if !t.run {
            results.push(skipped(Status::Skipped, None));
            continue;
        }
        let t0 = Instant::now();
        let r = (|| -> Result<(u64, Vec<String>), String> {
            let stage = pipeline.get(&t.stage).ok_or_else(|| format!("unknown stage {}", t.stage))?;
            let mut inputs = BTreeMap::new();
            for (name, key) in &t.upstream {
                if !store.has(key) {
                    return Err(format!("input artifact of stage {name} ({key}) is not in the store {}", store.root().display()));
                }
                inputs.insert(name.clone(), store.path(key));
            }
            let out = store.staging(&t.key).map_err(|e| e.to_string())?;
            let mut ctx = TaskCtx {
                source: &unit.episode.path,
                inputs,
                input_keys: t.upstream.clone(),
                key: &t.key,
                out: out.clone(),
                warnings: vec![],
                loaded: &loaded,
            };
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stage.run(&mut ctx))).unwrap_or_else(|p| {
                Err(format!("{}: stage {} panicked: {}", unit.episode.path.display(), t.stage, panic_message(p.as_ref())))
            });
            if let Err(e) = run {
                store.discard(&out);
                return Err(e);
            }
            let bytes = store.commit(&out, &t.key).map_err(|e| e.to_string())?;
            Ok((bytes, ctx.warnings))
        })();
        let seconds = t0.elapsed().as_secs_f64();
        match r {
            Ok((bytes, warnings)) => {
                results.push(TaskResult { stage: t.stage.clone(), status: Status::Ok, seconds, error: None, warnings, bytes })
            }
            Err(e) => {
                failed = Some(t.stage.clone());
                results.push(TaskResult {
                    stage: t.stage.clone(),
                    status: Status::Failed,
                    seconds,
                    error: Some(e),
                    warnings: vec![],
                    bytes: 0,
                });
            }
        }
    }
    UnitResult { episode: unit.episode.id.clone(), tasks: results }
}

/// Per-stage counts of a run.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct StageCounts {
    pub run: usize,
    pub skipped: usize,
    pub failed: usize,
    pub blocked: usize,
    pub seconds: f64,
}

/// One quarantined episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quarantined {
    pub episode: String,
    pub path: PathBuf,
    pub stage: String,
    pub error: String,
}

/// What `hoi run --json` prints.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Summary {
    pub run_id: String,
    pub job: String,
    pub mode: String,
    pub executor: String,
    pub workers: usize,
    pub dataset: PathBuf,
    pub store: PathBuf,
    pub episodes: usize,
    pub episodes_ok: usize,
    pub episodes_failed: usize,
    pub tasks_planned: usize,
    pub tasks_run: usize,
    pub tasks_skipped: usize,
    pub tasks_failed: usize,
    pub tasks_blocked: usize,
    pub stages: BTreeMap<String, StageCounts>,
    /// The stage names in pipeline order.
    pub stage_order: Vec<String>,
    pub quarantined: Vec<Quarantined>,
    /// Dataset files of episodes this run no longer exports (removed).
    pub removed: Vec<String>,
    pub seconds: f64,
    pub episodes_per_minute: f64,
    /// Peak resident memory of the driver process (MiB; local workers are threads of it).
    pub peak_rss_mib: f64,
    /// Warnings of the tasks that ran, `episode: message`.
    pub warnings: Vec<String>,
    /// The QA report written after the run, when the job has one.
    pub qa: Option<QaOutcome>,
}

/// The QA report of a run.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct QaOutcome {
    pub report: PathBuf,
    pub flagged: usize,
    pub gates_failed: Vec<String>,
}

/// Exit code when every episode went through.
pub const EXIT_OK: u8 = 0;
/// Exit code of a fatal error (bad job file, unreadable store, ...).
pub const EXIT_FATAL: u8 = 2;
/// Exit code when the run finished but some episodes were quarantined.
pub const EXIT_QUARANTINED: u8 = 3;
/// Exit code when a QA gate (`fail_on`) failed (before the quarantine code).
pub const EXIT_GATE: u8 = 4;

impl Summary {
    pub fn exit_code(&self) -> u8 {
        if self.qa.as_ref().is_some_and(|q| !q.gates_failed.is_empty()) {
            EXIT_GATE
        } else if self.episodes_failed > 0 {
            EXIT_QUARANTINED
        } else {
            EXIT_OK
        }
    }
}

/// Peak resident set size of this process in MiB (Linux `VmHWM`; 0 elsewhere).
pub fn peak_rss_mib() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM:")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok()))
        .map(|kb| kb / 1024.0)
        .unwrap_or(0.0)
}

/// What publishes a finished episode's final artifact (the job's output dataset).
pub trait Publisher: std::fmt::Debug + Send {
    /// The final stage's artifact of `episode` is at `artifact`: publish it.
    fn publish(&mut self, episode: &EpisodeInput, artifact: &Path) -> Result<(), JobError>;
    /// The run is over; `ok` are the episodes whose final artifact exists (`complete`: every
    /// episode of the job was planned). Returns what was removed.
    fn finish(&mut self, ok: &BTreeSet<String>, complete: bool) -> Result<Vec<String>, JobError>;
}

/// Live progress: one bar per stage (done / failed / skipped, rate, ETA).
#[derive(Debug)]
struct Progress {
    _multi: indicatif::MultiProgress,
    bars: BTreeMap<String, indicatif::ProgressBar>,
}

impl Progress {
    fn new(stages: &[StageInfo], episodes: usize) -> Progress {
        let multi = indicatif::MultiProgress::new();
        let style = indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] {pos}/{len} {msg} {per_sec} ETA {eta}")
            .expect("template")
            .progress_chars("=> ");
        let bars = stages
            .iter()
            .map(|s| {
                let b = multi.add(indicatif::ProgressBar::new(episodes as u64));
                b.set_style(style.clone());
                b.set_prefix(s.name.clone());
                (s.name.clone(), b)
            })
            .collect();
        Progress { _multi: multi, bars }
    }

    fn update(&self, stage: &str, c: &StageCounts) {
        if let Some(b) = self.bars.get(stage) {
            b.set_position((c.run + c.skipped + c.failed + c.blocked) as u64);
            b.set_message(format!("done {} failed {} skipped {}", c.run, c.failed + c.blocked, c.skipped));
        }
    }

    fn finish(&self) {
        for b in self.bars.values() {
            b.finish();
        }
    }
}

/// The run's driver: the catalog's one writer.
#[derive(Debug)]
pub struct Driver {
    pub job: String,
    pub run_id: String,
    pub mode: Mode,
    pub store: Store,
    catalog: Catalog,
    units: Vec<Unit>,
    publisher: Box<dyn Publisher>,
    summary: Summary,
    ok: BTreeSet<String>,
    progress: Option<Progress>,
    started: Instant,
    _lock: std::fs::File,
}

impl Driver {
    /// Lock the store, open the catalog, plan the run, and publish what is already up to date.
    #[allow(clippy::too_many_arguments)]
    pub fn start(
        job: &str,
        job_path: &Path,
        store_root: &Path,
        pipeline: &Pipeline,
        episodes: &dyn Fn(&Catalog) -> Result<Vec<EpisodeInput>, JobError>,
        publisher: Box<dyn Publisher>,
        mode: Mode,
        executor: &str,
        workers: usize,
        progress: bool,
    ) -> Result<Driver, JobError> {
        let store = Store::open(store_root)?;
        let lock = store.lock("another run holds this store (one driver per store at a time); wait for it or use another store")?;
        store.clean_staging();
        let catalog = Catalog::open(&store_root.join("catalog.sqlite"))?;
        catalog.close_interrupted()?;
        let episodes = episodes(&catalog)?;
        let states = catalog.states(job)?;
        let stages = pipeline.infos();
        let units = plan(&stages, &episodes, &|e, s| states.get(&(e.to_string(), s.to_string())).cloned(), &|k| store.has(k), mode);
        let now = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        let run_id = format!("{}-{:06}-{}", now.as_secs(), now.subsec_micros(), std::process::id());
        catalog.begin_run(&run_id, job, job_path, if mode == Mode::All { "all" } else { "retry-failed" }, executor)?;
        let summary = Summary {
            run_id: run_id.clone(),
            job: job.into(),
            mode: if mode == Mode::All { "all" } else { "retry-failed" }.into(),
            executor: executor.into(),
            workers,
            store: store_root.into(),
            episodes: episodes.len(),
            tasks_planned: units.iter().map(|u| u.tasks.len()).sum(),
            stages: stages.iter().map(|s| (s.name.clone(), StageCounts::default())).collect(),
            stage_order: stages.iter().map(|s| s.name.clone()).collect(),
            ..Summary::default()
        };
        let mut d = Driver {
            job: job.into(),
            run_id,
            mode,
            store,
            catalog,
            progress: progress.then(|| Progress::new(&stages, episodes.len())),
            units,
            publisher,
            summary,
            ok: BTreeSet::new(),
            started: Instant::now(),
            _lock: lock,
        };
        // Units with nothing to run are recorded (as skipped) and published now.
        let idle: Vec<Unit> = d.units.iter().filter(|u| !u.runs()).cloned().collect();
        for u in idle {
            let r = UnitResult {
                episode: u.episode.id.clone(),
                tasks: u
                    .tasks
                    .iter()
                    .map(|t| TaskResult {
                        stage: t.stage.clone(),
                        status: Status::Skipped,
                        seconds: 0.0,
                        error: None,
                        warnings: vec![],
                        bytes: 0,
                    })
                    .collect(),
            };
            d.record(&r)?;
        }
        Ok(d)
    }

    /// Name the output dataset in the summary.
    pub fn set_dataset(&mut self, dataset: &Path) {
        self.summary.dataset = dataset.into();
    }

    /// The units that have tasks to run, largest input first (a longest-first schedule: a big
    /// episode started last would keep one worker busy after the others finish), then by id.
    pub fn pending(&self) -> Vec<Unit> {
        let mut v: Vec<Unit> = self.units.iter().filter(|u| u.runs()).cloned().collect();
        v.sort_by(|a, b| b.episode.bytes.cmp(&a.episode.bytes).then_with(|| a.episode.id.cmp(&b.episode.id)));
        v
    }

    /// The full plan.
    pub fn plan(&self) -> &[Unit] {
        &self.units
    }

    /// Record a unit's results (one catalog transaction) and publish the episode when its last
    /// stage's artifact exists.
    pub fn record(&mut self, r: &UnitResult) -> Result<(), JobError> {
        let unit = self
            .units
            .iter()
            .find(|u| u.episode.id == r.episode)
            .ok_or_else(|| JobError::Protocol(format!("result for episode {} that is not in the plan", r.episode)))?
            .clone();
        if unit.tasks.len() != r.tasks.len() || unit.tasks.iter().zip(&r.tasks).any(|(t, x)| t.stage != x.stage) {
            return Err(JobError::Protocol(format!("result for episode {} does not match its tasks", r.episode)));
        }
        let rec: Vec<Recorded<'_>> = unit
            .tasks
            .iter()
            .zip(&r.tasks)
            .map(|(task, result)| Recorded { episode: &r.episode, input_hash: &unit.episode.hash, task, result })
            .collect();
        self.catalog.record(&self.run_id, &self.job, &rec)?;
        let mut failure = None;
        for (t, x) in unit.tasks.iter().zip(&r.tasks) {
            let c = self.summary.stages.entry(t.stage.clone()).or_default();
            c.seconds += x.seconds;
            match x.status {
                Status::Ok => {
                    c.run += 1;
                    self.summary.tasks_run += 1;
                }
                Status::Skipped => {
                    c.skipped += 1;
                    self.summary.tasks_skipped += 1;
                }
                Status::Failed => {
                    c.failed += 1;
                    self.summary.tasks_failed += 1;
                    failure = Some((t.stage.clone(), x.error.clone().unwrap_or_default()));
                }
                Status::Blocked => {
                    c.blocked += 1;
                    self.summary.tasks_blocked += 1;
                }
            }
            self.summary.warnings.extend(x.warnings.iter().map(|w| format!("{}: {w}", r.episode)));
            if let Some(p) = &self.progress {
                p.update(&t.stage, c);
            }
        }
        let last = unit.tasks.last().expect("a pipeline has stages");
        match failure {
            Some((stage, error)) => {
                self.summary.quarantined.push(Quarantined { episode: r.episode.clone(), path: unit.episode.path.clone(), stage, error });
            }
            None if self.store.has(&last.key) => {
                self.publisher.publish(&unit.episode, &self.store.path(&last.key))?;
                self.ok.insert(r.episode.clone());
            }
            None => {
                // Retry mode leaves episodes that had no failure alone; a previous failure of
                // theirs is still their state.
                if self.mode == Mode::All {
                    return Err(JobError::Protocol(format!("episode {}: no failure reported but its last artifact is missing", r.episode)));
                }
            }
        }
        Ok(())
    }

    /// Finish the run: the publisher's last write, the catalog's run row, the summary.
    pub fn finish(mut self) -> Result<Summary, JobError> {
        if let Some(p) = &self.progress {
            p.finish();
        }
        self.summary.removed = self.publisher.finish(&self.ok, self.mode == Mode::All)?;
        self.summary.quarantined.sort_by(|a, b| a.episode.cmp(&b.episode));
        let states = self.catalog.states(&self.job)?;
        let failed_eps: BTreeSet<&String> = states.iter().filter(|(_, p)| p.status == "failed").map(|((e, _), _)| e).collect();
        self.summary.episodes_failed = if self.mode == Mode::All { self.summary.quarantined.len() } else { failed_eps.len() };
        self.summary.episodes_ok = self.ok.len();
        self.summary.seconds = self.started.elapsed().as_secs_f64();
        let ran: usize = self.units.iter().filter(|u| u.runs()).count();
        self.summary.episodes_per_minute = if self.summary.seconds > 0.0 { ran as f64 * 60.0 / self.summary.seconds } else { 0.0 };
        self.summary.peak_rss_mib = peak_rss_mib();
        let status = if self.summary.episodes_failed > 0 { "quarantined" } else { "ok" };
        let v = serde_json::to_value(&self.summary).expect("summary serializes");
        self.catalog.finish_run(&self.run_id, status, &v)?;
        Ok(self.summary)
    }
}

/// Run every pending unit of `driver` on `workers` local threads (each holds one episode at a
/// time, so memory is bounded by the worker count, not the episode count).
pub fn run_local(driver: &mut Driver, pipeline: &Pipeline, workers: usize) -> Result<(), JobError> {
    let units = driver.pending();
    let workers = workers.max(1).min(units.len().max(1));
    let queue = std::sync::Mutex::new(units.into_iter());
    let (tx, rx) = std::sync::mpsc::channel::<UnitResult>();
    let store = driver.store.clone();
    std::thread::scope(|scope| {
        for _ in 0..workers {
            let tx = tx.clone();
            let (queue, store) = (&queue, &store);
            scope.spawn(move || {
                loop {
                    let next = queue.lock().map(|mut q| q.next()).unwrap_or(None);
                    let Some(u) = next else { break };
                    if tx.send(execute_unit(pipeline, store, &u)).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for r in rx {
            driver.record(&r)?;
        }
        Ok(())
    })
}

/// The number of workers for `requested` (0 = all cores).
pub fn workers(requested: usize) -> usize {
    if requested > 0 { requested } else { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stages() -> Vec<StageInfo> {
        let s = |name: &str, inputs: &[&str], cfg: i64| StageInfo {
            name: name.into(),
            version: "1".into(),
            config_hash: format!("c{cfg}"),
            config: serde_json::json!({ "v": cfg }),
            inputs: inputs.iter().map(|s| s.to_string()).collect(),
        };
        vec![s("a", &[], 1), s("b", &["a"], 2), s("c", &["b"], 3)]
    }

    fn ep(hash: &str) -> EpisodeInput {
        EpisodeInput { id: "e".into(), path: "e.mcap".into(), hash: hash.into(), bytes: 0 }
    }

    /// The catalog state after a successful run of `units`.
    fn done(units: &[Unit]) -> BTreeMap<(String, String), Prev> {
        units
            .iter()
            .flat_map(|u| {
                u.tasks.iter().map(|t| {
                    (
                        (u.episode.id.clone(), t.stage.clone()),
                        Prev {
                            key: t.key.clone(),
                            status: "ok".into(),
                            version: t.version.clone(),
                            config_hash: t.config_hash.clone(),
                            input_hash: u.episode.hash.clone(),
                            upstream: t.upstream.clone(),
                        },
                    )
                })
            })
            .collect()
    }

    fn reasons(u: &Unit) -> Vec<(bool, Reason)> {
        u.tasks.iter().map(|t| (t.run, t.reason)).collect()
    }

    #[test]
    fn plan_reruns_exactly_what_is_stale() {
        let st = stages();
        let none = |_: &str, _: &str| None;
        let first = plan(&st, &[ep("h1")], &none, &|_| false, Mode::All);
        assert!(first[0].tasks.iter().all(|t| t.run && t.reason == Reason::New));
        let state = done(&first);
        let keys: BTreeSet<String> = first[0].tasks.iter().map(|t| t.key.clone()).collect();
        let prev = |e: &str, s: &str| state.get(&(e.to_string(), s.to_string())).cloned();
        let has = |k: &str| keys.contains(k);
        // Nothing changed: nothing runs.
        let again = plan(&st, &[ep("h1")], &prev, &has, Mode::All);
        assert_eq!(reasons(&again[0]), vec![(false, Reason::UpToDate); 3]);
        // Input content changed: everything runs.
        let changed = plan(&st, &[ep("h2")], &prev, &has, Mode::All);
        assert_eq!(reasons(&changed[0]), vec![(true, Reason::InputChanged); 3]);
        // Stage b's config changed: b and c run, a does not.
        let mut st2 = st.clone();
        st2[1].config = serde_json::json!({ "v": 20 });
        st2[1].config_hash = "c20".into();
        let cfg = plan(&st2, &[ep("h1")], &prev, &has, Mode::All);
        assert_eq!(reasons(&cfg[0]), vec![(false, Reason::UpToDate), (true, Reason::ConfigChanged), (true, Reason::UpstreamChanged)]);
        // Stage c's code version changed: only c.
        let mut st3 = st.clone();
        st3[2].version = "2".into();
        let ver = plan(&st3, &[ep("h1")], &prev, &has, Mode::All);
        assert_eq!(reasons(&ver[0]), vec![(false, Reason::UpToDate), (false, Reason::UpToDate), (true, Reason::CodeVersionChanged)]);
        // A failed stage reruns (and what follows it); retry mode runs only such episodes.
        let mut failed = state.clone();
        failed.get_mut(&("e".into(), "b".into())).unwrap().status = "failed".into();
        failed.get_mut(&("e".into(), "c".into())).unwrap().status = "blocked".into();
        let fprev = |e: &str, s: &str| failed.get(&(e.to_string(), s.to_string())).cloned();
        let fhas = |k: &str| k == first[0].tasks[0].key;
        let retry = plan(&st, &[ep("h1")], &fprev, &fhas, Mode::FailedOnly);
        assert_eq!(reasons(&retry[0]), vec![(false, Reason::UpToDate), (true, Reason::PreviouslyFailed), (true, Reason::PreviouslyFailed)]);
        let other = EpisodeInput { id: "f".into(), ..ep("h1") };
        let retry = plan(&st, &[other], &fprev, &fhas, Mode::FailedOnly);
        // (Its first task's key equals e's: same content, same config. Keys are content addresses.)
        assert_eq!(reasons(&retry[0]), vec![(false, Reason::Cached), (false, Reason::NotRequested), (false, Reason::NotRequested)]);
        // An artifact deleted from the store reruns its task and, through it, nothing else
        // whose artifact is still there.
        let gone = first[0].tasks[1].key.clone();
        let has2 = |k: &str| keys.contains(k) && k != gone;
        let missing = plan(&st, &[ep("h1")], &prev, &has2, Mode::All);
        assert_eq!(reasons(&missing[0]), vec![(false, Reason::UpToDate), (true, Reason::ArtifactMissing), (true, Reason::UpstreamChanged)]);
    }

    #[test]
    fn keys_depend_on_stage_config_inputs_and_source() {
        let st = stages();
        let k = |s: &StageInfo, h: &str| task_key(s, &BTreeMap::new(), h);
        assert_ne!(k(&st[0], "h1"), k(&st[0], "h2"));
        assert_ne!(k(&st[0], "h1"), k(&st[1], "h1"));
        let up = BTreeMap::from([("a".to_string(), "x".to_string())]);
        assert_ne!(task_key(&st[1], &up, "h1"), k(&st[1], "h1"));
        assert_eq!(k(&st[0], "h1"), k(&st[0], "h1"));
    }
}
