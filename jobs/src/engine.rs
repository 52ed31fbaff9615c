//! The job engine, generic over what its stages do: stages as tasks per episode, the pure
//! planner, and unit execution.
//!
//! * A [`Stage`] names its inputs (upstream stages), its version and the config it reads, and
//!   turns its inputs' artifact folders into its own artifact folder, raising structured
//!   warnings.
//! * [`plan`] is pure: from the episodes (with content hashes), the stages and the catalog's last
//!   state it gives each (episode, stage) task its key and whether and why it runs.
//! * [`execute_unit`] runs one episode's stale tasks in order against the store; executors (local
//!   threads, Ray tasks) call it, anywhere the store is reachable.
//!
//! The driver ([`crate::driver`]) plans, hands out units and records their results.

use crate::store::Store;
pub use crate::task::{EpisodeInput, PlannedTask, Prev, Reason, Recorded, Status, TaskResult, Unit, UnitResult};
use hoiprior_schemas::stage::StageWarning;
use std::any::Any;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Instant;

/// Why a task failed: the message names the file and the reason.
pub type TaskError = Box<dyn std::error::Error + Send + Sync>;

/// One value the tasks of a unit share, made by the first task that asks for it (the pipeline's
/// loaded episode: every stage of an episode reads the same one).
#[derive(Debug, Default)]
pub struct UnitCache(OnceLock<Result<Box<dyn Any + Send + Sync>, String>>);

impl UnitCache {
    /// The shared value, made by `make` on first use. Asking for a different type than the
    /// first task made is an error.
    pub fn get_or_init<T: Any + Send + Sync>(&self, make: impl FnOnce() -> Result<T, String>) -> Result<&T, String> {
        let v = self.0.get_or_init(|| make().map(|v| Box::new(v) as Box<dyn Any + Send + Sync>));
        match v {
            Ok(b) => b.downcast_ref::<T>().ok_or_else(|| "unit cache: a task asked for another type than was stored".to_string()),
            Err(e) => Err(e.clone()),
        }
    }
}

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
    /// Warnings for the catalog, the run summary and the report, structured.
    pub warnings: Vec<StageWarning>,
    /// What the unit's tasks share.
    pub cache: &'a UnitCache,
}

impl TaskCtx<'_> {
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
    /// Write the artifact into `ctx.out`; warnings go to `ctx.warnings`.
    fn run(&self, ctx: &mut TaskCtx<'_>) -> Result<(), TaskError>;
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

fn panic_message(p: &(dyn Any + Send)) -> String {
    p.downcast_ref::<&str>().map(|s| s.to_string()).or_else(|| p.downcast_ref::<String>().cloned()).unwrap_or_else(|| "(no message)".into())
}

/// Run a unit's tasks in order against `store`: the tasks marked to run are executed (a panic is
/// caught and reported as the task's failure); after a failure the rest are blocked.
pub fn execute_unit(pipeline: &Pipeline, store: &Store, unit: &Unit) -> UnitResult {
    let cache = UnitCache::default();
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
        let r = (|| -> Result<(u64, Vec<StageWarning>), String> {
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
                cache: &cache,
            };
            let run = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| stage.run(&mut ctx).map_err(|e| e.to_string())))
                .unwrap_or_else(|p| {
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
