//! Job-engine benchmark (`cargo bench -p hoiprior-jobs --bench jobs [-- EPISODES] [overhead|scaling|memory]`):
//!
//! 1. engine overhead per task: a pipeline of five empty stages over 200 episodes, against the
//!    same stage calls made directly (the baseline, same run);
//! 2. end-to-end episodes per minute of the demo pipeline with 1 and 2 workers (scaling
//!    efficiency = rate(2) / (2 × rate(1)));
//! 3. peak memory of `hoi run` against the number of episodes (2, 4, 8 by default).

use hoiprior_jobs::JobError;
use hoiprior_jobs::driver::{self, Driver, Publisher};
use hoiprior_jobs::engine::{EpisodeInput, Mode, Pipeline, Stage, TaskCtx};
use std::collections::BTreeSet;
use std::path::Path;
use std::time::Instant;

#[derive(Debug)]
struct Empty(&'static str, Vec<&'static str>);

impl Stage for Empty {
    fn name(&self) -> &'static str {
        self.0
    }
    fn version(&self) -> String {
        "1".into()
    }
    fn config(&self) -> serde_json::Value {
        serde_json::json!({})
    }
    fn inputs(&self) -> Vec<&'static str> {
        self.1.clone()
    }
    fn run(&self, _ctx: &mut TaskCtx<'_>) -> Result<(), hoiprior_jobs::engine::TaskError> {
        Ok(())
    }
}

#[derive(Debug)]
struct Nothing;

impl Publisher for Nothing {
    fn publish(&mut self, _: &EpisodeInput, _: &Path) -> Result<(), JobError> {
        Ok(())
    }
    fn finish(&mut self, _: &BTreeSet<String>, _: bool) -> Result<Vec<String>, JobError> {
        Ok(vec![])
    }
}

fn empty_pipeline() -> Pipeline {
    Pipeline {
        stages: vec![
            Box::new(Empty("a", vec![])),
            Box::new(Empty("b", vec!["a"])),
            Box::new(Empty("c", vec!["b"])),
            Box::new(Empty("d", vec!["c"])),
            Box::new(Empty("e", vec!["d"])),
        ],
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn overhead() {
    let n = 200;
    let p = empty_pipeline();
    let episodes: Vec<EpisodeInput> = (0..n)
        .map(|i| EpisodeInput { id: format!("ep{i:04}"), path: format!("ep{i}.mcap").into(), hash: format!("{i:064x}"), bytes: 0 })
        .collect();
    let (mut base, mut full, mut again) = (vec![], vec![], vec![]);
    // Five rounds, each on fresh folders, interleaved so disk noise (fsync) hits all alike.
    for round in 0..5 {
        let tmp = tempfile::tempdir().unwrap();
        // Baseline: what an empty task costs anyway, the artifact store's staging folder and
        // commit (mkdir, fsync, rename), done directly.
        let raw = hoiprior_jobs::store::Store::open(&tmp.path().join("raw")).unwrap();
        let t0 = Instant::now();
        for i in 0..n * 5 {
            let key = format!("{round}{i:063x}");
            let dir = raw.staging(&key).unwrap();
            raw.commit(&dir, &key).unwrap();
        }
        base.push(t0.elapsed().as_secs_f64() / (n * 5) as f64);
        for out in [&mut full, &mut again] {
            let t0 = Instant::now();
            let mut d = Driver::start(
                "bench",
                Path::new("bench.toml"),
                &tmp.path().join("engine"),
                &p,
                &|_| Ok(episodes.clone()),
                Box::new(Nothing),
                Mode::All,
                "local",
                1,
                false,
            )
            .unwrap();
            driver::run_local(&mut d, &p, 1).unwrap();
            d.finish().unwrap();
            out.push(t0.elapsed().as_secs_f64() / (n * 5) as f64);
        }
    }
    let (base, full, again) = (median(base), median(full), median(again));
    println!("engine overhead, 5 empty stages x {n} episodes, 1 worker (median of 5 rounds):");
    println!("  {:<38} {:>7.3} ms/task", "baseline: store staging + commit", base * 1e3);
    println!("  {:<38} {:>7.3} ms/task", "engine, first run (every task runs)", full * 1e3);
    println!("  {:<38} {:>7.3} ms/task", "engine, second run (every task skipped)", again * 1e3);
    println!(
        "  engine / baseline: {:.2}x; bookkeeping (plan, catalog, bars) about {:.3} ms per task",
        full / base,
        (full - base).max(again) * 1e3
    );
}

fn write_job(dir: &Path, episodes: usize, workers: usize, name: &str) -> std::path::PathBuf {
    let job = dir.join(format!("{name}.toml"));
    let text = format!(
        "[job]\nname = \"{name}\"\n[inputs]\nroot = \"in-{episodes}\"\nkind = \"mcap\"\n[inputs.synthetic]\nepisodes = {episodes}\nseed = 4\n[output]\ndataset = \"{name}-out\"\nstore = \"{name}-store\"\n[execution]\nworkers = {workers}\n"
    );
    std::fs::write(&job, text).unwrap();
    job
}

fn hoi_run(job: &Path) -> serde_json::Value {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_hoi")).arg("run").arg(job).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

fn end_to_end(episodes: usize) {
    let tmp = tempfile::tempdir().unwrap();
    // Inputs generated once, outside the timing.
    hoi_run(&write_job(tmp.path(), episodes, 1, "warm"));
    println!("end to end, demo pipeline (ingest → transitions → align → propagate → export), {episodes} synthetic episodes:");
    let mut rates = Vec::new();
    for w in [1, 2] {
        let s = hoi_run(&write_job(tmp.path(), episodes, w, &format!("w{w}")));
        let rate = s["episodes_per_minute"].as_f64().unwrap();
        println!(
            "  {w} worker(s): {:>6.1} episodes/min  ({:.1} s, peak RSS {:.0} MiB)",
            rate,
            s["seconds"].as_f64().unwrap(),
            s["peak_rss_mib"].as_f64().unwrap()
        );
        rates.push(rate);
    }
    println!("  scaling efficiency 1 → 2 workers: {:.0} %", 100.0 * rates[1] / (2.0 * rates[0]));
}

fn memory() {
    let tmp = tempfile::tempdir().unwrap();
    println!("peak memory of `hoi run` (1 worker) against the number of episodes:");
    // Each episode alone first: its own peak.
    hoi_run(&write_job(tmp.path(), 8, 1, "gen"));
    let mut alone = Vec::new();
    for i in 0..8 {
        let dir = tmp.path().join(format!("alone{i}"));
        std::fs::create_dir_all(dir.join("in")).unwrap();
        let id = hoiprior_datasets::synth::episode_id(4, i);
        std::fs::copy(tmp.path().join(format!("in-8/{id}.mcap")), dir.join(format!("in/{id}.mcap"))).unwrap();
        let job = dir.join("job.toml");
        std::fs::write(
            &job,
            "[job]\nname = \"a\"\n[inputs]\nroot = \"in\"\n[output]\ndataset = \"out\"\nstore = \"store\"\n[execution]\nworkers = 1\n",
        )
        .unwrap();
        alone.push(hoi_run(&job)["peak_rss_mib"].as_f64().unwrap());
    }
    for n in [2, 4, 8] {
        let s = hoi_run(&write_job(tmp.path(), n, 1, &format!("m{n}")));
        let rss = s["peak_rss_mib"].as_f64().unwrap();
        let largest = alone[..n].iter().cloned().fold(0.0, f64::max);
        println!("  {n} episodes: peak RSS {rss:>6.1} MiB; its largest episode alone {largest:>6.1} MiB ({:.2}x)", rss / largest);
    }
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with("--")).collect();
    let episodes = args.iter().find_map(|a| a.parse::<usize>().ok()).unwrap_or(8);
    let only: Vec<&str> = args.iter().map(String::as_str).filter(|a| ["overhead", "scaling", "memory"].contains(a)).collect();
    let want = |s: &str| only.is_empty() || only.contains(&s);
    if want("overhead") {
        overhead();
    }
    if want("scaling") {
        end_to_end(episodes);
    }
    if want("memory") {
        memory();
    }
}
