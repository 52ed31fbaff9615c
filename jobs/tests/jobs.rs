//! The job runner end to end through `hoi run`: incremental reprocessing, crash safety under
//! SIGKILL, quarantine of bad inputs, exit codes, plan / status / gc.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

fn hoi() -> Command {
    // See cli.rs: children must not take HDF5 file locks inherited across fork.
    let mut c = Command::new(env!("CARGO_BIN_EXE_hoi"));
    c.env("HDF5_USE_FILE_LOCKING", "FALSE");
    c
}

/// `hoi run JOB --json`: (exit code, summary).
fn run(job: &Path, extra: &[&str]) -> (i32, Value) {
    let out = hoi().arg("run").arg(job).arg("--json").args(extra).output().expect("run hoi");
    let code = out.status.code().unwrap_or(-1);
    let v = serde_json::from_slice(&out.stdout)
        .unwrap_or_else(|e| panic!("no summary ({e}); exit {code}; stderr: {}", String::from_utf8_lossy(&out.stderr)));
    (code, v)
}

fn write_job(dir: &Path, extra: &str) -> PathBuf {
    write_job_as(dir, "job.toml", extra)
}

fn write_job_as(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let job = dir.join(name);
    let text = format!(
        "[job]\nname = \"t\"\ndescription = \"test\"\n[inputs]\nroot = \"in\"\nkind = \"mcap\"\n[output]\ndataset = \"out\"\nstore = \"store\"\n[execution]\nworkers = 2\n{extra}"
    );
    std::fs::write(&job, text).unwrap();
    job
}

fn synth(dir: &Path, seed: u64, episodes: usize) {
    let cfg = hoiprior_datasets::synth::SynthConfig { render: false, ..Default::default() };
    for i in 0..episodes {
        hoiprior_jobs::job::write_synthetic(dir, seed, i, &cfg).unwrap();
    }
}

/// Every file of a dataset folder (relative path → bytes), hidden files included.
fn files(root: &Path) -> BTreeMap<String, Vec<u8>> {
    fn walk(root: &Path, d: &Path, out: &mut BTreeMap<String, Vec<u8>>) {
        for e in std::fs::read_dir(d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else {
                out.insert(p.strip_prefix(root).unwrap().display().to_string(), std::fs::read(&p).unwrap());
            }
        }
    }
    let mut m = BTreeMap::new();
    if root.exists() {
        walk(root, root, &mut m);
    }
    m
}

fn stage_runs(v: &Value) -> BTreeMap<String, u64> {
    v["stages"].as_object().unwrap().iter().map(|(k, c)| (k.clone(), c["run"].as_u64().unwrap())).collect()
}

#[test]
fn incremental_runs_redo_exactly_what_is_stale() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    synth(&d.join("in"), 21, 3);
    let job = write_job(d, "[stages.propagate]\nrelease_frames = 3\n");
    let (code, first) = run(&job, &[]);
    assert_eq!(code, 0, "{first}");
    for k in ["run_id", "tasks_run", "tasks_skipped", "tasks_failed", "episodes_ok", "episodes_failed"] {
        assert!(first.get(k).is_some(), "summary key {k} missing");
    }
    assert_eq!((first["tasks_run"].as_u64(), first["episodes_ok"].as_u64()), (Some(15), Some(3)), "{first}");
    let rows = hoiprior_datasets::prior::dataset::read_manifest(&d.join("out")).unwrap();
    assert_eq!(rows.len(), 3);
    let reference = files(&d.join("out"));

    // Nothing changed: nothing runs.
    let (code, again) = run(&job, &[]);
    assert_eq!((code, again["tasks_run"].as_u64(), again["tasks_skipped"].as_u64()), (0, Some(0), Some(15)), "{again}");
    // `hoi plan` agrees, and says why.
    let out = hoi().arg("plan").arg(&job).arg("--json").output().unwrap();
    let plan: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(plan["tasks_to_run"], 0, "{plan}");
    // Touching a file without changing its bytes: rehashed, nothing runs.
    let victim = d.join("in/synth-21-0001.mcap");
    let bytes = std::fs::read(&victim).unwrap();
    std::fs::write(&victim, &bytes).unwrap();
    assert_eq!(run(&job, &[]).1["tasks_run"], 0);
    // Unrelated keys (description, worker count, an explicit default) change nothing.
    let job2 = write_job_as(d, "job2.toml", "[stages.propagate]\nrelease_frames = 3\n[stages.export]\nwindow_frames = 50\n");
    std::fs::write(&job2, std::fs::read_to_string(&job2).unwrap().replace("\"test\"", "\"other\"").replace("workers = 2", "workers = 1"))
        .unwrap();
    assert_eq!(run(&job2, &[]).1["tasks_run"], 0);

    // New content for one episode: only its five tasks run.
    let other = tempfile::tempdir().unwrap();
    synth(other.path(), 22, 2);
    std::fs::copy(other.path().join("synth-22-0001.mcap"), &victim).unwrap();
    let out = hoi().arg("plan").arg(&job).arg("--json").output().unwrap();
    let plan: Value = serde_json::from_slice(&out.stdout).unwrap();
    let reasons: Vec<(&str, &str)> = plan["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["run"] == true)
        .map(|r| (r["episode"].as_str().unwrap(), r["reason"].as_str().unwrap()))
        .collect();
    assert_eq!(reasons, vec![("synth-21-0001", "input changed"); 5], "{plan}");
    let (code, changed) = run(&job, &[]);
    assert_eq!((code, changed["tasks_run"].as_u64()), (0, Some(5)), "{changed}");

    // One stage's config: that stage and the ones downstream of it, on every episode.
    let job3 = write_job_as(d, "job3.toml", "[stages.propagate]\nrelease_frames = 4\n");
    let (code, cfg) = run(&job3, &[]);
    assert_eq!(code, 0);
    let runs = stage_runs(&cfg);
    assert_eq!(
        runs,
        BTreeMap::from([
            ("ingest".into(), 0),
            ("transitions".into(), 0),
            ("align".into(), 0),
            ("propagate".into(), 3),
            ("export".into(), 3)
        ]),
        "{cfg}"
    );
    // Back to the first config: the earlier artifacts are still in the store; nothing runs
    // and the dataset is the first one again (for the unchanged episodes).
    let (_, back) = run(&job, &[]);
    assert_eq!(back["tasks_run"], 0, "{back}");
    let now = files(&d.join("out"));
    for (k, v) in &reference {
        if !k.contains("synth-21-0001") && k != "manifest.jsonl" {
            assert!(now.get(k) == Some(v), "{k} differs");
        }
    }

    // status and gc: the config-4 artifacts are unreferenced now.
    let out = hoi().args(["status", "--job"]).arg(&job).arg("--json").output().unwrap();
    let st: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(st["run"]["status"], "ok");
    assert_eq!(st["tasks"].as_array().unwrap().len(), 15);
    let out = hoi().args(["gc", "--job"]).arg(&job).arg("--json").output().unwrap();
    let gc: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(gc["removed"].as_u64().unwrap() >= 6, "{gc}");
    assert_eq!(gc["kept"], 15, "{gc}");
    assert_eq!(run(&job, &[]).1["tasks_run"], 0);
}

#[test]
fn bad_episodes_are_quarantined_and_the_rest_finish() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    let input = d.join("in");
    synth(&input, 23, 2);
    let good = std::fs::read(input.join("synth-23-0000.mcap")).unwrap();
    std::fs::write(input.join("truncated.mcap"), &good[..good.len() / 3]).unwrap();
    std::fs::write(input.join("corrupt.mcap"), (0..4096u32).map(|i| (i.wrapping_mul(2654435761) >> 13) as u8).collect::<Vec<u8>>())
        .unwrap();
    // An EgoDex file written in millimetres.
    let ep = hoiprior_datasets::synth::generate(24, 0, &hoiprior_datasets::synth::SynthConfig { render: false, ..Default::default() });
    std::fs::create_dir_all(input.join("egodex")).unwrap();
    hoiprior_datasets::egodex_export::write_hdf5_with(
        &ep.loaded.episode,
        &input.join("egodex/mm.hdf5"),
        Some(hoiprior_datasets::egodex_export::Mistake::Millimetres),
    )
    .unwrap();
    let job = write_job(d, "");
    std::fs::write(&job, std::fs::read_to_string(&job).unwrap().replace("kind = \"mcap\"", "kind = \"auto\"")).unwrap();
    let (code, s) = run(&job, &[]);
    assert_eq!(code, 3, "quarantine exit code: {s}");
    assert_eq!((s["episodes_ok"].as_u64(), s["episodes_failed"].as_u64()), (Some(2), Some(3)), "{s}");
    let q: BTreeMap<String, String> = s["quarantined"]
        .as_array()
        .unwrap()
        .iter()
        .map(|q| (q["episode"].as_str().unwrap().to_string(), q["error"].as_str().unwrap().to_string()))
        .collect();
    assert!(q["corrupt"].contains("corrupt.mcap") && q["corrupt"].contains("MCAP"), "{}", q["corrupt"]);
    assert!(q["truncated"].contains("truncated.mcap") && q["truncated"].contains("truncated"), "{}", q["truncated"]);
    assert!(q["egodex/mm"].contains("mm.hdf5") && q["egodex/mm"].contains("millimetres"), "{}", q["egodex/mm"]);
    // The good ones are in the dataset; the quarantine is in the catalog and the dataset's meta.
    assert_eq!(hoiprior_datasets::prior::dataset::read_manifest(&d.join("out")).unwrap().len(), 2);
    let meta: Value = serde_json::from_slice(&std::fs::read(d.join("out/meta/quarantine.json")).unwrap()).unwrap();
    assert_eq!(meta.as_array().unwrap().len(), 3);
    let out = hoi().args(["status", "--store"]).arg(d.join("store")).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("quarantined") && text.contains("failed corrupt ingest"), "{text}");
    // Fix one input (another good episode in its place): `hoi retry --failed` runs only it.
    let fixed = tempfile::tempdir().unwrap();
    synth(fixed.path(), 26, 1);
    std::fs::copy(fixed.path().join("synth-26-0000.mcap"), input.join("truncated.mcap")).unwrap();
    let out = hoi().args(["retry", "--failed"]).arg(&job).arg("--json").output().unwrap();
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(stage_runs(&r)["ingest"], 1, "{r}");
    assert_eq!(r["tasks_run"], 5, "{r}");
    assert_eq!(r["episodes_failed"], 2, "{r}");
    assert_eq!(out.status.code(), Some(3));
    // A bad job file is a fatal error naming the file, line and key.
    std::fs::write(&job, "[job]\nname = \"t\"\nbogus = 1\n").unwrap();
    let out = hoi().arg("run").arg(&job).output().unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("job.toml:3: bogus: unknown field"), "{err}");
}

/// A small deterministic generator for kill times.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Every visible (non-hidden) file of the dataset is whole: the manifest parses and each prior
/// file reads.
fn assert_no_partial_files(root: &Path) {
    for (rel, bytes) in files(root) {
        let name = Path::new(&rel).file_name().unwrap().to_string_lossy().to_string();
        if name.starts_with('.') {
            continue;
        }
        if rel.ends_with(".hdf5") {
            hoiprior_datasets::prior::read(&root.join(&rel)).unwrap_or_else(|e| panic!("partial file visible: {rel}: {e}"));
        } else if rel.ends_with(".jsonl") {
            for line in String::from_utf8(bytes).unwrap().lines() {
                serde_json::from_str::<Value>(line).unwrap_or_else(|e| panic!("partial manifest: {e}"));
            }
        } else if rel.ends_with(".json") {
            serde_json::from_slice::<Value>(&bytes).unwrap_or_else(|e| panic!("partial {rel}: {e}"));
        }
    }
}

#[test]
fn sigkill_at_random_points_then_rerun_gives_the_same_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path();
    synth(&d.join("in"), 25, 3);
    // The uninterrupted reference, in its own store and dataset.
    let reference_job = d.join("reference.toml");
    std::fs::write(
        &reference_job,
        std::fs::read_to_string(write_job(d, "")).unwrap().replace("\"out\"", "\"ref-out\"").replace("\"store\"", "\"ref-store\""),
    )
    .unwrap();
    let (code, _) = run(&reference_job, &[]);
    assert_eq!(code, 0);
    let reference = files(&d.join("ref-out"));
    let job = write_job(d, "");
    let mut rng = Lcg(7);
    let (mut kills, mut attempts) = (0, 0);
    while kills < 10 {
        attempts += 1;
        assert!(attempts < 60, "could not kill a running job 10 times");
        let mut child = hoi().arg("run").arg(&job).stdout(std::process::Stdio::null()).stderr(std::process::Stdio::null()).spawn().unwrap();
        std::thread::sleep(std::time::Duration::from_secs_f64(0.02 + 2.5 * rng.next()));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            kills += 1;
        }
        child.wait().unwrap();
        assert_no_partial_files(&d.join("out"));
        // When a run got through before the kill, take some finished work away (artifacts and
        // published files) so later kills land in every phase, publishing included.
        let store = hoiprior_jobs::store::Store::at(&d.join("store"));
        let keys = store.keys().unwrap();
        if !keys.is_empty() && rng.next() < 0.6 {
            for _ in 0..1 + (rng.next() * 3.0) as usize {
                let k = &keys[(rng.next() * keys.len() as f64) as usize % keys.len()];
                let _ = store.remove(k);
            }
        }
        if rng.next() < 0.2 {
            let _ = std::fs::remove_file(d.join("out/manifest.jsonl"));
        }
    }
    let (code, s) = run(&job, &[]);
    assert_eq!(code, 0, "{s}");
    let (_, s) = run(&job, &[]);
    assert_eq!(s["tasks_run"], 0, "{s}");
    let got = files(&d.join("out"));
    assert_eq!(got.keys().collect::<Vec<_>>(), reference.keys().collect::<Vec<_>>(), "same files");
    for (k, v) in &reference {
        assert!(got[k] == *v, "{k}: bytes differ from the uninterrupted run");
    }
    // The catalog saw the killed runs.
    let out = hoi().args(["status", "--store"]).arg(d.join("store")).arg("--json").output().unwrap();
    let st: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(st["run"]["status"], "ok");
}
