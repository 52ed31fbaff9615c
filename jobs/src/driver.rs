//! The run's driver: it plans through [`crate::engine`], hands units to an executor (local
//! threads, or Ray through the Python package), records their results in the run catalog (its
//! one writer), publishes finished episodes, and writes the run summary.

use crate::JobError;
use crate::catalog::Catalog;
use crate::engine::{EpisodeInput, Mode, Pipeline, Recorded, StageInfo, Status, TaskResult, Unit, UnitResult, execute_unit, plan};
use crate::store::Store;
use hoiprior_schemas::stage::StageWarning;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A warning of one episode's task, as the run summary lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeWarning {
    /// The episode (empty for a stage over the whole dataset: the QA report).
    pub episode: String,
    #[serde(flatten)]
    pub warning: StageWarning,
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
    /// Warnings of the tasks that ran, with their episode.
    pub warnings: Vec<EpisodeWarning>,
    /// The QA report written after the run, when the job has one.
    pub qa: Option<QaOutcome>,
}

/// The QA report of a run.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct QaOutcome {
    pub report: PathBuf,
    pub flagged: usize,
    /// Share of the grasps that hold (the report's `summary.held_fraction`).
    #[serde(default)]
    pub held_fraction: f64,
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
            self.summary.warnings.extend(x.warnings.iter().map(|w| EpisodeWarning { episode: r.episode.clone(), warning: w.clone() }));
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
