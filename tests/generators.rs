//! Stage `generators` end to end on a tiny prior built by the pipeline: train all three models
//! (a few steps), resume, determinism for a seed, validate on a split, sample into an MCAP that
//! reads back, and clear errors for bad checkpoints and configs.

use hoiprior_datasets::mcap_io::write_episode_file;
use hoiprior_datasets::synth::{SynthConfig, generate};
use hoiprior_generators::run::{ValidateOptions, train, validate};
use hoiprior_jobs::pipeline::{Objects, Settings, prior_episode};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A prior of 4 synthetic episodes, built once for every test of this file.
fn prior() -> &'static PathBuf {
    static P: OnceLock<PathBuf> = OnceLock::new();
    P.get_or_init(|| {
        let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("gen-prior-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let root = dir.join("prior");
        let cfg = SynthConfig { render: false, ..SynthConfig::default() };
        for i in 0..4 {
            let ep = generate(21, i, &cfg);
            let path = dir.join(format!("{}.mcap", ep.truth.id));
            write_episode_file(&ep.loaded, &path).unwrap();
            prior_episode(&path, &Objects::Episode, &Settings::default(), &root).unwrap();
        }
        root
    })
}

fn config(dir: &Path, steps: usize, seed: u64) -> PathBuf {
    let text = format!(
        "[data]\ndataset = {:?}\ntrain_splits = [\"train\", \"val\", \"test\"]\n\
         [train]\nmodels = [\"flow\", \"ddpm\", \"sns\"]\nout = \"ckpt\"\nbatch = 4\ncheckpoint_every = 3\nseed = {seed}\n\
         [flow]\nsteps = {steps}\nhidden = 64\n[ddpm]\nsteps = {steps}\nhidden = 64\ndiffusion_steps = 20\n\
         [sns]\nsteps = {steps}\nhidden = 64\ndiffusion_steps = 10\nrecognizer_steps = {steps}\n",
        prior()
    );
    let p = dir.join("train.toml");
    std::fs::write(&p, text).unwrap();
    p
}

/// Per model, SHA-256 of every tensor's bytes by name (the file's header order is not fixed).
fn weights(dir: &Path) -> Vec<std::collections::BTreeMap<String, String>> {
    use sha2::Digest as _;
    ["flow", "ddpm", "sns", "recognizer"]
        .iter()
        .map(|m| {
            let bytes = std::fs::read(dir.join(format!("ckpt/{m}.safetensors"))).unwrap();
            let st = safetensors::SafeTensors::deserialize(&bytes).unwrap();
            st.tensors().into_iter().map(|(n, t)| (n, hex::encode(sha2::Sha256::digest(t.data())))).collect()
        })
        .collect()
}

/// ‖a − b‖ / ‖b‖ over every tensor of two weight files.
fn relative_difference(a: &Path, b: &Path) -> f64 {
    let (ba, bb) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    let (sa, sb) = (safetensors::SafeTensors::deserialize(&ba).unwrap(), safetensors::SafeTensors::deserialize(&bb).unwrap());
    let (mut num, mut den) = (0f64, 0f64);
    for (name, ta) in sa.tensors() {
        let tb = sb.tensor(&name).unwrap();
        let f = |d: &[u8]| d.chunks(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect::<Vec<_>>();
        for (x, y) in f(ta.data()).iter().zip(f(tb.data())) {
            num += (x - y).powi(2);
            den += y * y;
        }
    }
    (num / den.max(1e-30)).sqrt()
}

#[track_caller]
fn same_weights(a: &Path, b: &Path) {
    let ma = hoiprior_generators::train::CheckpointMeta::load(&a.join("ckpt")).unwrap();
    let mb = hoiprior_generators::train::CheckpointMeta::load(&b.join("ckpt")).unwrap();
    assert_eq!(ma.window_norm, mb.window_norm);
    assert_eq!(ma.grasp_norm, mb.grasp_norm);
    assert_eq!(ma.text_embeddings, mb.text_embeddings);
    assert_eq!(ma.models["flow"].curve, mb.models["flow"].curve);
    let (wa, wb) = (weights(a), weights(b));
    let differ: Vec<String> = ["flow", "ddpm", "sns", "recognizer"]
        .iter()
        .zip(wa.iter().zip(&wb))
        .flat_map(|(m, (x, y))| x.iter().filter(|(k, v)| y.get(*k) != Some(v)).map(move |(k, _)| format!("{m}.{k}")))
        .collect();
    assert!(differ.is_empty(), "tensors differ between {} and {}: {differ:?}", a.display(), b.display());
}

#[test]
fn trains_resumes_and_is_deterministic_for_a_seed() {
    let a = tempfile::tempdir().unwrap();
    let s = train(&config(a.path(), 6, 3), &mut |_, _, _, _| {}).unwrap();
    assert!(!s.resumed);
    assert_eq!(s.models.len(), 4, "{:?}", s.models.keys());
    assert!(s.models.values().all(|m| m.steps_done == 6 && m.parameters > 0));
    assert!(a.path().join("ckpt/curves.svg").exists() && a.path().join("ckpt/checkpoint.json").exists());
    // Same seed, same weights, bit for bit.
    let b = tempfile::tempdir().unwrap();
    train(&config(b.path(), 6, 3), &mut |_, _, _, _| {}).unwrap();
    same_weights(a.path(), b.path());
    // Another seed, other weights.
    let c = tempfile::tempdir().unwrap();
    train(&config(c.path(), 6, 4), &mut |_, _, _, _| {}).unwrap();
    assert_ne!(weights(a.path())[0], weights(c.path())[0]);
    // Resume: 6 more steps from the checkpoint, against 12 steps in one go.
    let r = train(&config(a.path(), 12, 3), &mut |_, _, _, _| {}).unwrap();
    assert!(r.resumed && r.models.values().all(|m| m.steps_done == 12));
    let d = tempfile::tempdir().unwrap();
    train(&config(d.path(), 12, 3), &mut |_, _, _, _| {}).unwrap();
    // Adam's moments come back from `<model>.optim.bpk` (the resumed model takes back its saved
    // parameter ids, which key them): the resumed run is the uninterrupted one, bit for bit.
    same_weights(a.path(), d.path());
    // A checkpoint without the ids (written before they were kept) still resumes, with fresh
    // moments: close to the uninterrupted run, not identical.
    let e = tempfile::tempdir().unwrap();
    train(&config(e.path(), 6, 3), &mut |_, _, _, _| {}).unwrap();
    let meta = e.path().join("ckpt/checkpoint.json");
    let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&meta).unwrap()).unwrap();
    for m in v["models"].as_object_mut().unwrap().values_mut() {
        assert!(m.as_object_mut().unwrap().remove("param_ids").is_some(), "the ids are kept: {m}");
    }
    std::fs::write(&meta, serde_json::to_vec(&v).unwrap()).unwrap();
    assert!(train(&config(e.path(), 12, 3), &mut |_, _, _, _| {}).unwrap().resumed);
    let rel = relative_difference(&e.path().join("ckpt/flow.safetensors"), &d.path().join("ckpt/flow.safetensors"));
    assert!(rel > 0.0 && rel < 0.05, "fresh moments after a resume: relative L2 difference {rel}");
    // A changed config on the same checkpoint folder is refused, naming the folder.
    let bad = config(a.path(), 12, 3);
    let text = std::fs::read_to_string(&bad).unwrap().replace("hidden = 64\n[ddpm]", "hidden = 32\n[ddpm]");
    std::fs::write(&bad, text).unwrap();
    let e = train(&bad, &mut |_, _, _, _| {}).unwrap_err().to_string();
    assert!(e.contains("ckpt") && e.contains("different config"), "{e}");
    // Paths are not compared: the folder moved elsewhere, named by an absolute path from a
    // config in another folder, resumes.
    let m = tempfile::tempdir().unwrap();
    let moved = m.path().join("moved");
    std::fs::rename(a.path().join("ckpt"), &moved).unwrap();
    let p = config(m.path(), 12, 3);
    let text = std::fs::read_to_string(&p).unwrap().replace("out = \"ckpt\"", &format!("out = {moved:?}"));
    std::fs::write(&p, text).unwrap();
    assert!(train(&p, &mut |_, _, _, _| {}).unwrap().resumed);
}

#[test]
fn validates_every_model_and_samples_into_a_readable_recording() {
    let a = tempfile::tempdir().unwrap();
    train(&config(a.path(), 4, 0), &mut |_, _, _, _| {}).unwrap();
    let ckpt = a.path().join("ckpt");
    let rows = hoiprior_datasets::prior::dataset::read_manifest(prior()).unwrap();
    let split = rows[0].split.clone();
    let opts = ValidateOptions { split: split.clone(), max_conditions: 2, samples_per_condition: 2, ..Default::default() };
    let r = validate(&ckpt, prior(), &opts).unwrap();
    assert!(r.same_dataset);
    let names: Vec<&str> = r.models.iter().map(|m| m.model.as_str()).collect();
    assert_eq!(names, ["flow", "ddpm", "sns"]);
    for m in r.models.iter().chain([&r.reference]) {
        assert!(m.samples + m.failed == if m.model == "prior" { r.conditions } else { r.conditions * 2 }, "{m:?}");
        assert!(m.penetration_depth_cm >= 0.0 && (0.0..=1.0).contains(&m.contact_ratio) && m.sim_displacement_cm >= 0.0);
        assert!(m.intent_accuracy.is_some());
    }
    assert!(r.sns_ablation.is_some());
    assert!(r.models[0].inference_s_per_sample > 0.0);
    let bad = validate(&ckpt, prior(), &ValidateOptions { split: "nope".into(), ..Default::default() }).unwrap_err().to_string();
    assert!(bad.contains("nope"), "{bad}");
    // The baseline's network with 3 DDIM steps: a row `ddim` after `ddpm`, scored alike.
    let opts = ValidateOptions { models: vec!["ddpm".into()], ddim_steps: 3, ..opts };
    let r = validate(&ckpt, prior(), &opts).unwrap();
    let names: Vec<&str> = r.models.iter().map(|m| m.model.as_str()).collect();
    assert_eq!(names, ["ddpm", "ddim"]);
    assert!(r.models[1].samples + r.models[1].failed == r.conditions * 2 && r.models[1].inference_s_per_sample > 0.0);
    // `ddim` alone skips the ancestral sampler; it needs its step count, and a name that is
    // no model is refused, naming the checkpoint.
    let r = validate(&ckpt, prior(), &ValidateOptions { models: vec!["ddim".into()], ..opts.clone() }).unwrap();
    assert_eq!(r.models.iter().map(|m| m.model.as_str()).collect::<Vec<_>>(), ["ddim"]);
    for (models, steps, says) in [("ddim", 0, "--ddim-steps"), ("dpm", 3, "unknown model \"dpm\"")] {
        let e = validate(&ckpt, prior(), &ValidateOptions { models: vec![models.into()], ddim_steps: steps, ..opts.clone() }).unwrap_err();
        let e = e.to_string();
        assert!(e.contains(says) && e.contains(&ckpt.display().to_string()), "{e}");
    }

    // Sampling a mesh: arrays and an MCAP that the canonical reader opens.
    let g = hoiprior_generators::generate::Generators::load(&ckpt).unwrap();
    let mesh = hoiprior_datasets::objects::ObjectKind::Mug.mesh();
    for (model, frames) in [("flow", 50), ("sns", 1)] {
        let req = hoiprior_generators::sample::SampleRequest {
            model: model.into(),
            text: "pick up the mug by its handle".into(),
            intent: None,
            samples: 2,
            seed: 1,
        };
        let s = hoiprior_generators::sample::sample(&g, &mesh, Path::new("mug.obj"), &req).unwrap();
        assert_eq!(s.poses.len(), 2);
        assert!(s.poses.iter().all(|p| p.len() == frames), "{model}");
        let again = hoiprior_generators::sample::sample(&g, &mesh, Path::new("mug.obj"), &req).unwrap();
        assert_eq!(s.keypoints, again.keypoints, "{model} sampling is deterministic for a seed");
        let out = a.path().join(format!("{model}.mcap"));
        write_episode_file(&hoiprior_generators::sample::to_episode(&s, &mesh, &req.text, &ckpt), &out).unwrap();
        let back = hoiprior_datasets::load_episode(&out).unwrap();
        assert_eq!(back.episode.len(), 2 * frames);
        assert_eq!(back.episode.valid_frames(hoiprior_schemas::Side::Right), 2 * frames);
        assert_eq!(back.meshes.len(), 1);
    }
    // A folder that is not a checkpoint: a clear error naming the file.
    let e = hoiprior_generators::generate::Generators::load(a.path()).unwrap_err().to_string();
    assert!(e.contains("checkpoint.json"), "{e}");
}
