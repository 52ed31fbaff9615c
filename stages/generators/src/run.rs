//! The stage's entry points: [`train`], [`validate`] and [`sample`] (what `hoi train`,
//! `hoi validate` and `hoi sample` and the Python functions call).

use crate::GenError;
use crate::config::TrainConfig;
use crate::data::{self, Normalizer, Sample};
use crate::diffusion::Condition;
use crate::generate::{Generators, points_row};
use crate::repr::{FRAME_DIM, GRASP_DIM, pose_of_grasp, window_last_pose};
use crate::score::{self, GraspScore, ModelReport};
use crate::text::{TextEncoder, locate_model_dir};
use crate::train::{self, CheckpointMeta, FORMAT, Tables};
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::metrics::MetricsConfig;
use hoiprior_core::sim::SimConfig;
use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage};
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The text encoder of a config (the configured folder, else the Python package's).
pub fn text_encoder(dir: Option<&Path>) -> Result<TextEncoder, GenError> {
    let dir = match dir {
        Some(d) => d.to_path_buf(),
        None => locate_model_dir().map_err(|e| GenError::Text { path: PathBuf::from("all-MiniLM-L6-v2"), reason: e.to_string() })?,
    };
    TextEncoder::load(&dir).map_err(|e| GenError::Text { path: dir.clone(), reason: e.to_string() })
}

/// The text embedding of each instruction: the checkpoint's cached one for a training
/// instruction, else encoded with the config's text model (loaded once, when first needed).
pub fn instruction_embeddings(g: &Generators, instructions: &[&str]) -> Result<Vec<Vec<f32>>, GenError> {
    let mut enc: Option<TextEncoder> = None;
    let mut out = Vec::with_capacity(instructions.len());
    for text in instructions {
        out.push(match g.meta.text(text) {
            Some(e) => e.to_vec(),
            None => {
                if enc.is_none() {
                    enc = Some(text_encoder(g.meta.config.data.text_model.as_deref())?);
                }
                enc.as_ref().expect("loaded").embed(text)
            }
        });
    }
    Ok(out)
}

/// Recognizer inputs of samples: the hand at the transition (object frame) and the object
/// points.
pub fn recognizer_points(samples: &[Sample], hand: &dyn HandModel, ids: &[u32]) -> Vec<Vec<f32>> {
    samples
        .iter()
        .map(|s| {
            let pose = pose_of_grasp(&s.grasp, &Isometry3::identity()).expect("exported grasps have valid rotations");
            points_row(&hand.vertices_of(&pose, ids), &s.object_points)
        })
        .collect()
}

/// What `train` did.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct TrainSummary {
    pub checkpoint: PathBuf,
    pub dataset_hash: String,
    pub train_grasps: usize,
    pub skipped: Vec<String>,
    pub models: BTreeMap<String, train::ModelState>,
    pub resumed: bool,
}

/// Train (or resume) the models of the config at `config_path` (paths in it are relative to
/// the file), through [`Train`].
pub fn train(config_path: &Path, progress: train::Progress<'_>) -> Result<TrainSummary, GenError> {
    let cfg = TrainConfig::load(config_path)?;
    Train::run(&cfg, &mut TrainInput { progress }, &mut hoiprior_core::stage::Collect::default())
}

/// What training reads besides its config (which names the dataset and the checkpoint folder):
/// where progress goes.
pub struct TrainInput<'a> {
    pub progress: train::Progress<'a>,
}

impl std::fmt::Debug for TrainInput<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TrainInput").finish_non_exhaustive()
    }
}

/// Stage `generators`: train (or resume) the grasp generators on a whole prior dataset
/// ([`Scope::Dataset`]). Training is resumable, so the checkpoint folder of the config is both
/// read and written; its output is the summary of what was trained.
#[derive(Debug, Clone, Copy, Default)]
pub struct Train;

impl Stage for Train {
    const NAME: &'static str = crate::NAME;
    const VERSION: &'static str = crate::VERSION;
    const SCOPE: Scope = Scope::Dataset;
    type Config = TrainConfig;
    type Input<'a> = TrainInput<'a>;
    type Output = TrainSummary;
    type Error = GenError;

    /// Stage, version, config and the dataset's hash.
    fn run_key(config: &TrainConfig, _input: &TrainInput<'_>) -> String {
        let mut k = RunKey::new(crate::NAME, crate::VERSION, config);
        k.bytes(data::dataset_hash(&config.data.dataset).unwrap_or_default().as_bytes());
        k.finish()
    }

    fn run(config: &TrainConfig, input: &mut TrainInput<'_>, _reporter: &mut dyn Reporter) -> Result<TrainSummary, GenError> {
        train_with(config, &mut *input.progress)
    }
}

fn train_with(cfg: &TrainConfig, progress: train::Progress<'_>) -> Result<TrainSummary, GenError> {
    let dir = cfg.train.out.clone();
    std::fs::create_dir_all(&dir).map_err(|e| GenError::checkpoint(&dir, format!("cannot create: {e}")))?;
    let splits: Vec<&str> = cfg.data.train_splits.iter().map(String::as_str).collect();
    let (samples, skipped) = data::load(&cfg.data.dataset, &splits, &cfg.intents)?;
    if samples.is_empty() {
        return Err(GenError::data(&cfg.data.dataset, format!("no grasps in the splits {splits:?}")));
    }
    let hash = data::dataset_hash(&cfg.data.dataset)?;
    let existing = dir.join(train::META).exists().then(|| CheckpointMeta::load(&dir)).transpose()?;
    let resumed = existing.is_some();
    let mut meta = match existing {
        Some(m) => {
            if m.dataset_hash != hash {
                return Err(GenError::checkpoint(&dir, "was trained on a different dataset (hash differs): use another train.out"));
            }
            let strip = |c: &TrainConfig| {
                let mut c = c.clone();
                c.train.models.clear();
                (c.flow.steps, c.ddpm.steps, c.sns.steps, c.sns.recognizer_steps) = (0, 0, 0, 0);
                // Where the dataset and the folder are is not part of the training: the
                // dataset's hash is checked above, and a moved checkpoint resumes.
                c.data.dataset = Default::default();
                c.train.out = Default::default();
                c
            };
            if strip(&m.config) != strip(cfg) {
                return Err(GenError::checkpoint(
                    &dir,
                    "was trained with a different config (only models and step counts may change on resume): use another train.out",
                ));
            }
            CheckpointMeta { config: cfg.clone(), ..m }
        }
        None => {
            let enc = text_encoder(cfg.data.text_model.as_deref())?;
            let mut text = BTreeMap::new();
            for s in &samples {
                text.entry(s.instruction.clone()).or_insert_with(|| enc.embed(&s.instruction));
            }
            let fit = |rows: Vec<&[f32]>, dim: usize| Normalizer::fit(&rows, dim, 1e-2);
            let mut frames: Vec<&[f32]> = Vec::new();
            for s in &samples {
                for (f, v) in s.valid.iter().enumerate() {
                    if *v > 0.5 {
                        frames.push(&s.window[f * FRAME_DIM..(f + 1) * FRAME_DIM]);
                    }
                }
            }
            CheckpointMeta {
                schema_version: hoiprior_schemas::SCHEMA_VERSION.into(),
                format: FORMAT.into(),
                dataset: cfg.data.dataset.clone(),
                dataset_hash: hash.clone(),
                window: samples[0].valid.len(),
                bps: samples[0].bps.len(),
                bps_basis: hoiprior_datasets::prior::dataset::read_info(&cfg.data.dataset)
                    .map_err(|e| GenError::data(&cfg.data.dataset, e.to_string()))?
                    .bps,
                intents: cfg.intents.clone(),
                window_norm: fit(frames, FRAME_DIM),
                init_norm: fit(samples.iter().map(|s| s.init.as_slice()).collect(), FRAME_DIM),
                grasp_norm: fit(samples.iter().map(|s| s.grasp.as_slice()).collect(), GRASP_DIM),
                text_embeddings: text,
                models: BTreeMap::new(),
                train_grasps: samples.len(),
                train_objects: samples.iter().map(|s| s.object.clone()).collect(),
                skipped: skipped.clone(),
                config: cfg.clone(),
            }
        }
    };
    if let Some(s) = samples.iter().find(|s| s.valid.len() != meta.window || s.bps.len() != meta.bps) {
        return Err(GenError::data(&cfg.data.dataset, format!("{}: window or BPS size differs from the first grasp's", s.episode)));
    }
    meta.save(&dir)?;
    let hand =
        hoiprior_core::hand::ModelSpec::Open.load(hoiprior_schemas::Side::Right).map_err(|e| GenError::checkpoint(&dir, e.to_string()))?;
    let ids = data::hand_point_ids(&hand);
    let tables: Tables = train::tables(&samples, &meta, &recognizer_points(&samples, &hand, &ids));
    train::train_models(&mut meta, &tables, &dir, progress)?;
    meta.save(&dir)?;
    train::write_atomic(&dir.join("curves.svg"), train::curves_svg(&meta).as_bytes())?;
    Ok(TrainSummary { checkpoint: dir, dataset_hash: hash, train_grasps: samples.len(), skipped, models: meta.models, resumed })
}

/// Validation settings (every field optional in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ValidateOptions {
    pub split: String,
    /// Test grasps used as conditions (the first ones in id order; 0 = all).
    pub max_conditions: usize,
    /// Samples drawn per condition (diversity needs ≥ 2).
    pub samples_per_condition: usize,
    pub seed: u64,
    /// Models to score (empty: every model of the checkpoint): `flow`, `ddpm`, `ddim` (the
    /// DDPM network with `ddim_steps` steps), `sns`. A name the checkpoint lacks is an error.
    pub models: Vec<String>,
    /// Also score the DDPM baseline's network sampled with this many deterministic DDIM steps
    /// (a row `ddim`; 0: none).
    pub ddim_steps: usize,
    /// Samples per model that also run the strict simulation protocol (about 40× the
    /// GraspTTA one for a grasp that holds), a seeded choice shared by every model
    /// ([`score::strict_sample`]); 0: none, at least the number of samples: all.
    pub strict_samples: usize,
}

impl Default for ValidateOptions {
    fn default() -> Self {
        ValidateOptions {
            split: "test".into(),
            max_conditions: 48,
            samples_per_condition: 4,
            seed: 0,
            models: vec![],
            ddim_steps: 0,
            strict_samples: 64,
        }
    }
}

/// `hoi validate`'s report.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ValidationReport {
    pub checkpoint: PathBuf,
    pub dataset: PathBuf,
    pub split: String,
    /// Whether the dataset is the one the checkpoint was trained on.
    pub same_dataset: bool,
    pub conditions: usize,
    pub samples_per_condition: usize,
    /// Objects of the split and whether any was seen in training.
    pub objects: Vec<String>,
    pub unseen_objects: bool,
    pub models: Vec<ModelReport>,
    /// The split's own grasps scored with the same code (what the data achieves).
    pub reference: ModelReport,
    /// SNS-Grasp intent accuracy without and with the semantic-guided noise scaling (both
    /// before refinement), and the mean γ.
    pub sns_ablation: Option<SnsAblation>,
    /// Units and parameters of every figure.
    pub units: BTreeMap<String, String>,
}

impl ValidationReport {
    /// The report as a text table (what `hoi validate` prints): the split, a row per model and
    /// the reference, and the SNS ablation.
    pub fn table(&self) -> String {
        use std::fmt::Write as _;
        let mut out = String::new();
        let seen = if self.unseen_objects { "unseen in training" } else { "some seen in training" };
        let _ = writeln!(
            out,
            "{} split: {} conditions × {} samples, objects {:?} ({seen})",
            self.split, self.conditions, self.samples_per_condition, self.objects
        );
        let _ = writeln!(
            out,
            "{:<7} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}",
            "model", "pen cm", "vol cm³", "contact", "c.rate", "disp cm", "sim ok", "strict", "div cm", "intent", "s/sample"
        );
        for m in self.models.iter().chain(std::iter::once(&self.reference)) {
            let _ = writeln!(
                out,
                "{:<7} {:>8.3} {:>9.3} {:>8.3} {:>8.2} {:>8.2} {:>8.2} {:>8} {:>8.2} {:>8} {:>10.4}",
                m.model,
                m.penetration_depth_cm,
                m.intersection_volume_cm3,
                m.contact_ratio,
                m.contact_rate,
                m.sim_displacement_cm,
                m.sim_success_rate,
                m.strict_success_rate.map_or("-".into(), |r| format!("{r:.2}")),
                m.diversity_cm,
                m.intent_accuracy.map_or("-".into(), |a| format!("{a:.3}")),
                m.inference_s_per_sample
            );
        }
        if let Some(a) = &self.sns_ablation {
            let _ = writeln!(
                out,
                "SNS ablation (intent accuracy before refinement): no scaling {:.3}, scaling {:.3} (mean γ {:.3})",
                a.intent_accuracy_no_scaling, a.intent_accuracy_scaling, a.mean_gamma
            );
        }
        out
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SnsAblation {
    pub intent_accuracy_no_scaling: f64,
    pub intent_accuracy_scaling: f64,
    pub mean_gamma: f64,
}

struct Scorer<'a> {
    g: &'a Generators,
    parts: Vec<u32>,
    metrics: MetricsConfig,
    sim: SimConfig,
    /// Per (condition, draw): whether that sample runs the strict protocol too.
    strict: Vec<bool>,
}

impl Scorer<'_> {
    /// Score object-frame poses, one per (condition, draw); returns scores, failures, diversity
    /// and intent accuracy.
    fn score(&self, conds: &[&Sample], poses: &[Option<HandPose>], k: usize) -> (Vec<GraspScore>, usize, f64, Option<f64>) {
        let mut scores = Vec::new();
        let mut failed = 0;
        let mut div = Vec::new();
        let mut rec_items = Vec::new();
        for (ci, s) in conds.iter().enumerate() {
            let mut kps = Vec::new();
            for draw in 0..k {
                let Some(p) = &poses[ci * k + draw] else {
                    failed += 1;
                    continue;
                };
                let world = world_pose(p, &s.world_from_object);
                let strict = self.strict.get(ci * k + draw).copied().unwrap_or(false);
                match score::score_pose(&world, s, &self.g.hand, &self.parts, &self.metrics, &self.sim, strict) {
                    Ok(sc) => scores.push(sc),
                    Err(_) => failed += 1,
                }
                kps.push(self.g.hand.keypoints(p));
                rec_items.push((p.clone(), s.object_points.as_slice(), s.intent));
            }
            div.push(score::diversity_cm(&kps));
        }
        let acc = self.g.recognize(&rec_items.iter().map(|(p, o, _)| (p.clone(), *o)).collect::<Vec<_>>()).map(|probs| {
            let ok = probs.iter().zip(&rec_items).filter(|(p, (_, _, want))| argmax(p) == *want).count();
            ok as f64 / rec_items.len().max(1) as f64
        });
        (scores, failed, div.iter().sum::<f64>() / div.len().max(1) as f64, acc)
    }
}

fn argmax(p: &[f32]) -> usize {
    p.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1)).map_or(0, |(i, _)| i)
}

/// An object-frame pose placed with the object at `world_from_object`.
pub fn world_pose(p: &HandPose, world_from_object: &Isometry3<f64>) -> HandPose {
    let w = world_from_object * p.world_from_wrist();
    HandPose { global: w.rotation.scaled_axis(), translation: w.translation.vector, articulation: p.articulation.clone() }
}

/// An exported (world) pose in the object frame.
pub fn object_pose(p: &HandPose, world_from_object: &Isometry3<f64>) -> HandPose {
    world_pose(p, &world_from_object.inverse())
}

/// Refine an object-frame pose with the alignment solver (object fixed at the origin, hand
/// corrected); left as is when the solver finds no contact to make.
pub fn refine_pose(g: &Generators, p: &mut HandPose, object: &hoiprior_core::metrics::Solid) {
    let cfg = hoiprior_core::contact::Config::default();
    if let Ok(r) = hoiprior_core::contact::align_grasp(&cfg, &g.hand, p, object, Some(nalgebra::Vector3::zeros()))
        && r.aligned
    {
        *p = r.pose;
    }
}

/// Refine object-frame poses (`k` per condition) against their conditions' objects.
pub fn refine(poses: &mut [HandPose], conds: &[&Sample], k: usize, g: &Generators) {
    for (i, p) in poses.iter_mut().enumerate() {
        if let Ok(solid) = hoiprior_core::metrics::Solid::new(&conds[i / k].mesh, Isometry3::identity()) {
            refine_pose(g, p, &solid);
        }
    }
}

/// Validate every model of the checkpoint at `ckpt` on `split` of the dataset at `data_dir`.
pub fn validate(ckpt: &Path, data_dir: &Path, opts: &ValidateOptions) -> Result<ValidationReport, GenError> {
    let g = Generators::load(ckpt)?;
    // A model asked for by name is one this checkpoint has (`ddim`: the DDPM network with
    // `ddim_steps` deterministic steps, without its ancestral row unless `ddpm` is asked too).
    let has: Vec<&str> = [("flow", g.flow.is_some()), ("ddpm", g.ddpm.is_some()), ("sns", g.sns.is_some())]
        .into_iter()
        .filter(|h| h.1)
        .map(|h| h.0)
        .collect();
    for m in &opts.models {
        let needs = match m.as_str() {
            "flow" | "ddpm" | "sns" => m.as_str(),
            "ddim" if opts.ddim_steps == 0 => {
                return Err(GenError::config(ckpt, "model ddim: give the number of DDIM steps (--ddim-steps N)"));
            }
            "ddim" => "ddpm",
            other => return Err(GenError::config(ckpt, format!("unknown model {other:?} (flow, ddpm, ddim, sns)"))),
        };
        if !has.contains(&needs) {
            return Err(GenError::config(ckpt, format!("no {needs} model in this checkpoint (it has: {})", has.join(", "))));
        }
    }
    let (mut samples, _) = data::load(data_dir, &[opts.split.as_str()], &g.meta.intents)?;
    if samples.is_empty() {
        return Err(GenError::data(data_dir, format!("no grasps in split {:?}", opts.split)));
    }
    if opts.max_conditions > 0 {
        // An even spread over the split (id order), not its first episodes.
        let ids = data::even_subsample(samples.len(), opts.max_conditions.min(samples.len()));
        samples = ids.into_iter().map(|i| samples[i].clone()).collect();
    }
    let same_dataset = data::dataset_hash(data_dir).ok().as_deref() == Some(g.meta.dataset_hash.as_str());
    let mut objects: Vec<String> = samples.iter().map(|s| s.object.clone()).collect();
    objects.sort();
    objects.dedup();
    let unseen_objects = objects.iter().all(|o| !g.meta.train_objects.contains(o));
    let k = opts.samples_per_condition.max(1);
    let conds: Vec<&Sample> = samples.iter().collect();
    let scorer = Scorer {
        g: &g,
        parts: hoiprior_core::sim::skinned_parts(&g.hand),
        metrics: MetricsConfig::default(),
        sim: SimConfig::default(),
        strict: score::strict_sample(conds.len() * k, opts.strict_samples, opts.seed),
    };
    let texts = instruction_embeddings(&g, &conds.iter().map(|s| s.instruction.as_str()).collect::<Vec<_>>())?;
    let rows: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> =
        conds.iter().zip(&texts).flat_map(|(s, t)| std::iter::repeat_n((s.bps.clone(), t.clone(), s.init.clone()), k)).collect();
    let wc = g.window_condition(&rows);
    let want = |m: &str| opts.models.is_empty() || opts.models.iter().any(|x| x == m);
    let mut models = Vec::new();
    // The `ddim` row comes with the DDPM baseline when asked for (`ddim_steps`).
    for (name, run) in [
        ("flow", g.flow.is_some() && want("flow")),
        ("ddpm", g.ddpm.is_some() && want("ddpm")),
        ("ddim", g.ddpm.is_some() && (want("ddpm") || want("ddim")) && opts.ddim_steps > 0),
    ] {
        if !run {
            continue;
        }
        let t0 = std::time::Instant::now();
        let windows = match name {
            "flow" => g.sample_flow(&wc, opts.seed),
            "ddpm" => g.sample_ddpm(&wc, opts.seed),
            _ => g.sample_ddim(&wc, opts.seed, opts.ddim_steps),
        }
        .expect("model loaded");
        let secs = t0.elapsed().as_secs_f64() / windows.len() as f64;
        let poses: Vec<Option<HandPose>> = windows.iter().map(|w| window_last_pose(w, &Isometry3::identity())).collect();
        let (scores, failed, div, acc) = scorer.score(&conds, &poses, k);
        models.push(score::summarize(name, conds.len(), &scores, div, acc, secs, failed));
    }
    let mut sns_ablation = None;
    if g.sns.is_some() && want("sns") {
        let mut c = Condition { batch: conds.len() * k, ..Default::default() };
        let mut pts: Vec<&[f32]> = Vec::new();
        for s in &conds {
            for _ in 0..k {
                c.bps.extend(&s.bps);
                c.intent.push(s.intent);
                pts.push(&s.object_points);
            }
        }
        let t0 = std::time::Instant::now();
        let scaling = g.meta.config.sns.noise_scaling && g.recognizer.is_some();
        let sns = g.sample_sns(&c, &pts, opts.seed, scaling).expect("model loaded");
        let sampled = t0.elapsed().as_secs_f64();
        let acc_of = |ps: &[HandPose]| -> Option<f64> {
            let probs = g.recognize(&ps.iter().zip(&pts).map(|(p, o)| (p.clone(), *o)).collect::<Vec<_>>())?;
            Some(probs.iter().zip(&c.intent).filter(|(p, w)| argmax(p) == **w).count() as f64 / ps.len().max(1) as f64)
        };
        let (scaled, gammas): (&[HandPose], &[f32]) = match &sns.scaled {
            Some((p, g)) => (p, g),
            None => (&sns.proposals, &[]),
        };
        if let (Some(a0), Some(a1)) = (acc_of(&sns.proposals), acc_of(scaled)) {
            let mean_gamma = gammas.iter().map(|v| *v as f64).sum::<f64>() / gammas.len().max(1) as f64;
            sns_ablation = Some(SnsAblation { intent_accuracy_no_scaling: a0, intent_accuracy_scaling: a1, mean_gamma });
        }
        let mut poses = sns.result();
        let t1 = std::time::Instant::now();
        if g.meta.config.sns.refine == "align" {
            refine(&mut poses, &conds, k, &g);
        }
        let secs = (sampled + t1.elapsed().as_secs_f64()) / poses.len() as f64;
        let opt: Vec<Option<HandPose>> = poses.into_iter().map(Some).collect();
        let (scores, failed, div, acc) = scorer.score(&conds, &opt, k);
        models.push(score::summarize("sns", conds.len(), &scores, div, acc, secs, failed));
    }
    // The split's own grasps (one per condition).
    let own: Vec<Option<HandPose>> = conds.iter().map(|s| Some(object_pose(&s.pose, &s.world_from_object))).collect();
    let (scores, failed, _, acc) = scorer.score(&conds, &own, 1);
    let reference = score::summarize("prior", conds.len(), &scores, 0.0, acc, 0.0, failed);
    let units = BTreeMap::from([
        ("penetration_depth_cm".into(), "deepest hand vertex inside the object (cm), mean over samples".into()),
        ("intersection_volume_cm3".into(), "voxels inside hand and object at 5 mm pitch (cm³)".into()),
        ("contact_ratio".into(), "share of hand vertices within 5 mm of the object".into()),
        ("contact_rate".into(), "share of samples with any hand vertex within 5 mm".into()),
        (
            "sim_displacement_cm".into(),
            "object centre-of-mass displacement, hand fixed, gravity, 35 steps of 1/240 s, friction 3, 1 kg (cm)".into(),
        ),
        ("sim_success_rate".into(), "share of samples with displacement < 3 cm".into()),
        (
            "strict_displacement_cm".into(),
            "strict protocol: largest displacement over gravity along ±x, ±y, ±z, 240 steps of 1/240 s each, friction 0.5, 1 kg (cm)"
                .into(),
        ),
        (
            "strict_success_rate".into(),
            "share of the strict sample (strict_samples per model, seeded) that holds (< 3 cm) under all six strict directions".into(),
        ),
        ("diversity_cm".into(), "mean pairwise mean-keypoint distance between samples of one condition (cm)".into()),
        ("intent_accuracy".into(), "share of samples the intent recognizer reads as the requested intent".into()),
        ("inference_s_per_sample".into(), "sampling wall time per sample, batched over all conditions (s)".into()),
    ]);
    Ok(ValidationReport {
        checkpoint: ckpt.into(),
        dataset: data_dir.into(),
        split: opts.split.clone(),
        same_dataset,
        conditions: conds.len(),
        samples_per_condition: k,
        objects,
        unseen_objects,
        models,
        reference,
        sns_ablation,
        units,
    })
}
