//! `hoi run`, `hoi retry`, `hoi plan`, `hoi status` and `hoi gc`: options and printing around
//! [`hoiprior_jobs::job`].

use crate::render::{Render, emit};
use anyhow::{Context, Result, bail};
use hoiprior_jobs::driver::{EXIT_FATAL, Summary};
use hoiprior_jobs::engine::Mode;
use hoiprior_jobs::job::{self, GcReport, PlanReport, RunOptions, StatusReport};
use hoiprior_jobs::spec::JobSpec;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};

/// Options shared by `hoi run` and `hoi retry`.
#[derive(clap::Args, Debug, Clone)]
pub struct RunArgs {
    /// The job file (TOML).
    pub job: PathBuf,
    /// `local` or `ray` (default: the job's `execution.executor`).
    #[arg(long)]
    pub executor: Option<String>,
    /// Ray address (`auto`, `ray://HOST:10001`); default: the job's, else a local Ray.
    #[arg(long)]
    pub address: Option<String>,
    /// Parallel episodes (default: the job's `execution.workers`; 0 = all cores).
    #[arg(long)]
    pub workers: Option<usize>,
    /// Print the summary as one JSON object (keys run_id, tasks_run, tasks_skipped,
    /// tasks_failed, episodes_ok, episodes_failed, quarantined, stages, ...).
    #[arg(long)]
    pub json: bool,
}

/// `hoi run` / `hoi retry --failed`: the exit code (0 ok, 3 some episodes quarantined).
pub fn run(a: &RunArgs, mode: Mode) -> Result<u8> {
    let spec = JobSpec::load(&a.job)?;
    let executor = a.executor.clone().unwrap_or_else(|| spec.execution.executor.clone());
    let workers = a.workers.unwrap_or(spec.execution.workers);
    match executor.as_str() {
        "local" => {}
        "ray" => return run_ray(a, &spec, mode, workers),
        other => bail!("--executor {other:?}: expected local or ray"),
    }
    let o = RunOptions { mode, executor, workers, progress: !a.json && std::io::stderr().is_terminal() };
    let s = job::run_local(&spec, &o)?;
    emit(&s, a.json);
    Ok(s.exit_code())
}

/// The Ray executor lives in the Python package (`python -m hoiprior.ray_executor`): the same
/// tasks as Ray tasks, this crate's driver (through the bindings) owning the catalog.
fn run_ray(a: &RunArgs, spec: &JobSpec, mode: Mode, workers: usize) -> Result<u8> {
    let python = std::env::var("HOI_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut cmd = std::process::Command::new(&python);
    cmd.args(["-m", "hoiprior.ray_executor"]).arg(&a.job).args(["--workers", &workers.to_string()]);
    let address = a.address.clone().unwrap_or_else(|| spec.execution.ray_address.clone());
    if !address.is_empty() {
        cmd.args(["--address", &address]);
    }
    if mode == Mode::FailedOnly {
        cmd.arg("--failed");
    }
    if a.json {
        cmd.arg("--json");
    }
    let status =
        cmd.status().with_context(|| format!("cannot start {python} for the Ray executor (set HOI_PYTHON to the venv's python)"))?;
    Ok(status.code().map(|c| c as u8).unwrap_or(EXIT_FATAL))
}

impl Render for Summary {
    fn text(&self) {
        let s = self;
        println!(
            "run {} of job {} ({} executor, {} workers): {} episodes, {} ok, {} quarantined; tasks run {}, skipped {}, failed {}, blocked {} in {:.1} s",
            s.run_id,
            s.job,
            s.executor,
            s.workers,
            s.episodes,
            s.episodes_ok,
            s.episodes_failed,
            s.tasks_run,
            s.tasks_skipped,
            s.tasks_failed,
            s.tasks_blocked,
            s.seconds
        );
        println!("{:<12} {:>6} {:>8} {:>7} {:>8} {:>9}", "stage", "run", "skipped", "failed", "blocked", "seconds");
        for name in &s.stage_order {
            let c = &s.stages[name];
            println!("{:<12} {:>6} {:>8} {:>7} {:>8} {:>9.1}", name, c.run, c.skipped, c.failed, c.blocked, c.seconds);
        }
        for q in &s.quarantined {
            println!("quarantined {} (stage {}): {}", q.episode, q.stage, q.error);
        }
        for r in &s.removed {
            println!("removed {r} (no longer exported)");
        }
        println!("dataset: {}   store: {}", s.dataset.display(), s.store.display());
        if let Some(q) = &s.qa {
            println!("qa report: {} ({} flagged episodes; {:.0} % of grasps hold)", q.report.display(), q.flagged, 100.0 * q.held_fraction);
            for g in &q.gates_failed {
                println!("qa gate FAILED: {g}");
            }
        }
    }
}

/// `hoi plan JOB [--failed]`: what `hoi run` (or `hoi retry --failed`) would do.
pub fn plan(job_path: &Path, failed: bool) -> Result<PlanReport> {
    let spec = JobSpec::load(job_path)?;
    Ok(job::plan(&spec, if failed { Mode::FailedOnly } else { Mode::All })?)
}

impl Render for PlanReport {
    fn text(&self) {
        let r = self;
        println!("job {}: {} episodes, {} of {} tasks would run", r.job, r.episodes, r.tasks_to_run, r.tasks);
        for stage in &r.stage_order {
            let Some(reasons) = r.by_stage.get(stage) else { continue };
            let list: Vec<String> = reasons.iter().map(|(k, v)| format!("{v} {k}")).collect();
            println!("  {stage:<12} {}", list.join(", "));
        }
        for row in r.rows.iter().filter(|r| r.run) {
            println!("  run {:<40} {:<12} {}", row.episode, row.stage, row.reason);
        }
    }
}

/// The store of `--job` or `--store`.
pub fn store_of(job: Option<&Path>, store: Option<&Path>) -> Result<PathBuf> {
    match (job, store) {
        (_, Some(s)) => Ok(s.to_path_buf()),
        (Some(j), None) => Ok(JobSpec::load(j)?.output.store),
        (None, None) => match std::env::var_os("HOI_STORE") {
            Some(s) => Ok(PathBuf::from(s)),
            None => bail!("give the job (--job JOB.toml) or its store (--store DIR, or HOI_STORE)"),
        },
    }
}

impl Render for StatusReport {
    fn text(&self) {
        let r = self;
        println!("run {} of job {} ({}, {}): {}", r.run.run_id, r.run.job, r.run.mode, r.run.executor, r.run.status);
        let mut by: std::collections::BTreeMap<(&str, &str), usize> = Default::default();
        for t in &r.tasks {
            *by.entry((t.stage.as_str(), t.status.as_str())).or_default() += 1;
        }
        for ((stage, status), n) in by {
            println!("  {stage:<12} {status:<8} {n}");
        }
        for t in r.tasks.iter().filter(|t| t.status == "failed") {
            println!("  failed {} {}: {}", t.episode, t.stage, t.error.as_deref().unwrap_or(""));
        }
    }
}

impl Render for GcReport {
    fn text(&self) {
        let r = self;
        println!(
            "{} {} unreferenced artifacts ({:.1} MiB), kept {}",
            if r.dry_run { "would remove" } else { "removed" },
            r.removed,
            r.bytes_freed as f64 / 1048576.0,
            r.kept
        );
    }
}
