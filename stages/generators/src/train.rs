//! Training: the three generators and the intent recognizer, with resumable checkpoints.
//!
//! Checkpoint folder (`train.out`):
//! - `checkpoint.json`: [`CheckpointMeta`] (the config, the dataset and its hash, the
//!   normalizers, the intent rules, the text embedding of every instruction, per model the
//!   steps done and the loss curve);
//! - `<model>.safetensors` (weights) and `<model>.optim.bpk` (Adam state, burn's format) for
//!   `flow`, `ddpm`, `sns`, `recognizer`;
//! - `curves.svg`: the loss curves.
//!
//! Every file is written to a temporary name and renamed. Batches and noise come from the
//! core generator seeded by (seed, model, step), so a run resumed from a checkpoint draws what
//! the uninterrupted run would have drawn; model initialisation is seeded per model; and a
//! resumed model takes back the parameter ids that key Adam's saved moments, so a resumed
//! run is the uninterrupted one, bit for bit.

use crate::config::{FlowConfig, TrainConfig, flow_input_scale};
use crate::data::{Normalizer, Sample};
use crate::diffusion::{Prediction, Schedule};
use crate::nn::{self, Recognizer, SnsNet, WindowNet};
use crate::repr::{FRAME_DIM, GRASP_DIM};
use crate::{GenError, IntentRules};
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::{Device, Tensor};
use hoiprior_core::rng::Lcg;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Names of the checkpoint's files.
pub const META: &str = "checkpoint.json";

/// Progress and loss curve of one model.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelState {
    pub steps_done: usize,
    pub steps: usize,
    /// Mean loss of every `curve_every` steps.
    pub curve: Vec<f32>,
    pub curve_every: usize,
    pub parameters: usize,
    pub train_seconds: f64,
    /// The ids of the model's parameters when it was saved, in visiting order: Adam's state in
    /// `<model>.optim.bpk` is keyed by them, and a resumed model takes them back.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub param_ids: Vec<u64>,
}

/// `checkpoint.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointMeta {
    pub schema_version: String,
    pub format: String,
    pub config: TrainConfig,
    pub dataset: PathBuf,
    pub dataset_hash: String,
    pub window: usize,
    pub bps: usize,
    /// The dataset's BPS basis parameters (to encode new objects at sampling time).
    pub bps_basis: hoiprior_schemas::prior::BpsInfo,
    pub intents: IntentRules,
    pub window_norm: Normalizer,
    pub init_norm: Normalizer,
    pub grasp_norm: Normalizer,
    /// Instruction → MiniLM embedding (384, L2-normalised), sorted.
    pub text_embeddings: BTreeMap<String, Vec<f32>>,
    pub models: BTreeMap<String, ModelState>,
    /// Grasps trained on, the objects they hold (sorted) and files skipped (path: reason).
    pub train_grasps: usize,
    pub train_objects: std::collections::BTreeSet<String>,
    pub skipped: Vec<String>,
}

pub const FORMAT: &str = "hoiprior-generators-checkpoint";

/// Write `bytes` to `path` atomically (the datasets crate's temp file, fsync and rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), GenError> {
    hoiprior_datasets::write_atomic(path, bytes).map_err(|e| GenError::checkpoint(path, e.to_string()))
}

impl CheckpointMeta {
    pub fn load(dir: &Path) -> Result<Self, GenError> {
        let p = dir.join(META);
        let text = std::fs::read_to_string(&p).map_err(|e| GenError::checkpoint(&p, format!("cannot read: {e}")))?;
        let m: CheckpointMeta = serde_json::from_str(&text).map_err(|e| GenError::checkpoint(&p, format!("not a checkpoint: {e}")))?;
        if m.format != FORMAT {
            return Err(GenError::checkpoint(&p, format!("format {:?}, expected {FORMAT:?}", m.format)));
        }
        if m.schema_version != hoiprior_schemas::SCHEMA_VERSION {
            return Err(GenError::checkpoint(
                &p,
                format!("schema version {} but this build reads {}", m.schema_version, hoiprior_schemas::SCHEMA_VERSION),
            ));
        }
        Ok(m)
    }
    pub fn save(&self, dir: &Path) -> Result<(), GenError> {
        let text = serde_json::to_string_pretty(self).expect("serializable");
        write_atomic(&dir.join(META), text.as_bytes())
    }
    /// The embedding of an instruction (cached; `None` when it was not seen in training).
    pub fn text(&self, instruction: &str) -> Option<&[f32]> {
        self.text_embeddings.get(instruction).map(Vec::as_slice)
    }
}

/// Save a module's weights atomically.
pub fn save_module<M: Module>(m: &M, path: &Path) -> Result<(), GenError> {
    let tmp = path.with_extension("safetensors.tmp");
    let _ = std::fs::remove_file(&tmp);
    m.save_into(&mut SafetensorsStore::from_file(&tmp).overwrite(true))
        .map_err(|e| GenError::checkpoint(path, format!("cannot save weights: {e}")))?;
    std::fs::rename(&tmp, path).map_err(|e| GenError::checkpoint(path, format!("cannot rename into place: {e}")))
}

/// Load a module's weights (every tensor must be present).
pub fn load_module<M: Module>(mut m: M, path: &Path) -> Result<M, GenError> {
    let res =
        m.load_from(&mut SafetensorsStore::from_file(path)).map_err(|e| GenError::checkpoint(path, format!("cannot load weights: {e}")))?;
    if !res.missing.is_empty() {
        return Err(GenError::checkpoint(path, format!("missing tensors: {:?}", res.missing)));
    }
    Ok(m)
}

/// The ids of `m`'s float parameters in visiting order.
pub fn param_ids<M: Module>(m: &M) -> Vec<u64> {
    struct Ids(Vec<u64>);
    impl ModuleVisitor for Ids {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            self.0.push(param.id.val());
        }
    }
    let mut ids = Ids(Vec::new());
    m.visit(&mut ids);
    ids.0
}

/// `m` with its float parameters' ids set to `ids` (visiting order; `m` rebuilt with the
/// structure the ids were taken from). burn keys Adam's saved moments by parameter id and a
/// rebuilt model draws new ids, so without this a resumed run would restart Adam's moments.
/// Parameters past the end of `ids` keep theirs (callers check the counts match).
pub fn with_param_ids<M: Module>(m: M, ids: &[u64]) -> M {
    struct SetIds<'a>(&'a [u64], usize);
    impl ModuleMapper for SetIds<'_> {
        fn map_float<const D: usize>(&mut self, mut param: Param<Tensor<D>>) -> Param<Tensor<D>> {
            if let Some(&id) = self.0.get(self.1) {
                param.id = ParamId::from(id);
            }
            self.1 += 1;
            param
        }
    }
    m.map(&mut SetIds(ids, 0))
}

/// The training tensors of the prepared samples.
#[derive(Debug, Clone)]
pub struct Tables {
    pub n: usize,
    pub window: Vec<f32>,
    pub mask: Vec<f32>,
    pub init: Vec<f32>,
    pub grasp: Vec<f32>,
    pub bps: Vec<f32>,
    pub text: Vec<f32>,
    pub intent: Vec<usize>,
    pub points: Vec<f32>,
    pub w: usize,
    pub p: usize,
}

/// Build the (normalized) tables of `samples`.
pub fn tables(samples: &[Sample], meta: &CheckpointMeta, points: &[Vec<f32>]) -> Tables {
    let w = meta.window;
    let mut t = Tables {
        n: samples.len(),
        window: Vec::new(),
        mask: Vec::new(),
        init: Vec::new(),
        grasp: Vec::new(),
        bps: Vec::new(),
        text: Vec::new(),
        intent: Vec::new(),
        points: Vec::new(),
        w,
        p: meta.bps,
    };
    for (s, pts) in samples.iter().zip(points) {
        let mut x = s.window.clone();
        meta.window_norm.apply(&mut x);
        t.window.extend(x);
        for v in &s.valid {
            t.mask.extend(std::iter::repeat_n(*v, FRAME_DIM));
        }
        let mut i = s.init.clone();
        meta.init_norm.apply(&mut i);
        t.init.extend(i);
        let mut g = s.grasp.clone();
        meta.grasp_norm.apply(&mut g);
        t.grasp.extend(g);
        t.bps.extend(&s.bps);
        t.text.extend(meta.text(&s.instruction).map(<[f32]>::to_vec).unwrap_or_else(|| vec![0.0; nn::TEXT_DIM]));
        t.intent.push(s.intent);
        t.points.extend(pts);
    }
    t
}

/// Rows `ids` of a table of width `width`.
pub fn rows(v: &[f32], ids: &[usize], width: usize) -> Vec<f32> {
    ids.iter().flat_map(|&i| v[i * width..(i + 1) * width].iter().copied()).collect()
}

fn model_seed(seed: u64, model: &str) -> u64 {
    let h = model.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x100_0000_01b3));
    seed ^ h
}

/// The batch and the random draws of `step`.
fn step_rng(seed: u64, model: &str, step: usize) -> Lcg {
    Lcg::new(model_seed(seed, model).wrapping_mul(6_364_136_223_846_793_005).wrapping_add(step as u64))
}

fn batch_ids(rng: &mut Lcg, n: usize, b: usize) -> Vec<usize> {
    (0..b).map(|_| (rng.next_u64() % n as u64) as usize).collect()
}

/// Build a module on a training device seeded for `model`. burn's initialiser draws from one
/// process-wide generator, so seeding and construction hold a lock: trainings running at the
/// same time in one process (tests, Python threads) cannot interleave their draws.
pub fn seeded<M: Module>(seed: u64, model: &str, build: impl FnOnce(&Device) -> M) -> (M, Device) {
    static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = INIT.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
    let device = Device::flex().autodiff();
    device.seed(model_seed(seed, model));
    let m = build(&device);
    // Parameters are initialised lazily, at first use: materialise them here, in order, while
    // the generator is ours.
    m.visit(&mut Materialize);
    (m, device)
}

/// Touches every float parameter (forcing burn's lazy initialisation).
struct Materialize;

impl burn::module::ModuleVisitor for Materialize {
    fn visit_float<const D: usize>(&mut self, param: &burn::module::Param<Tensor<D>>) {
        let _ = param.val();
    }
}

/// Progress callback: (model, step, steps, loss).
pub type Progress<'a> = &'a mut dyn FnMut(&str, usize, usize, f32);

struct Loop<'a> {
    dir: &'a Path,
    name: &'a str,
    steps: usize,
    every: usize,
    seed: u64,
    /// Rows per batch, drawn from `0..rows`.
    batch: usize,
    rows: usize,
    lr: f64,
}

/// One optimizer step: the gradients of `value` (a loss of `model`), then `optim`'s update at
/// `lr`. Returns the updated model and the loss.
pub fn step<M: Module>(model: M, optim: &mut ModuleOptimizer, lr: f64, value: Tensor<1>) -> (M, f32) {
    let loss = scalar(value.clone());
    let grads = GradientsParams::from_grads(value.backward(), &model);
    (optim.step(lr, model, grads), loss)
}

/// Run a training loop: each step draws a batch of row ids, evaluates `loss(model, ids, rng)`
/// and takes one Adam step; checkpoints every `every` steps and at the end.
fn run_loop<M: Module>(
    l: Loop<'_>,
    meta: &mut CheckpointMeta,
    mut model: M,
    mut optim: ModuleOptimizer,
    progress: Progress<'_>,
    loss: impl Fn(&M, &[usize], &mut Lcg) -> Tensor<1>,
) -> Result<M, GenError> {
    let weights = l.dir.join(format!("{}.safetensors", l.name));
    let opt_path = l.dir.join(format!("{}.optim.bpk", l.name));
    let mut state = meta.models.get(l.name).cloned().unwrap_or_default();
    if state.steps_done > 0 && weights.exists() && opt_path.exists() {
        model = load_module(model, &weights)?;
        // The saved ids, so that Adam's moments attach (a checkpoint from before they were
        // kept resumes with fresh moments).
        if param_ids(&model).len() == state.param_ids.len() {
            model = with_param_ids(model, &state.param_ids);
        }
        optim = optim.load(&opt_path).map_err(|e| GenError::checkpoint(&opt_path, format!("cannot load optimizer: {e}")))?;
    } else {
        state = ModelState::default();
    }
    state.steps = l.steps;
    state.curve_every = 25;
    state.parameters = model.num_params();
    let started = std::time::Instant::now();
    let t0 = state.train_seconds;
    let mut acc = (0.0f64, 0usize);
    while state.steps_done < l.steps {
        let mut rng = step_rng(l.seed, l.name, state.steps_done);
        let ids = batch_ids(&mut rng, l.rows, l.batch);
        let value = loss(&model, &ids, &mut rng);
        let loss;
        (model, loss) = step(model, &mut optim, l.lr, value);
        state.steps_done += 1;
        acc.0 += loss as f64;
        acc.1 += 1;
        if state.steps_done % state.curve_every == 0 {
            state.curve.push((acc.0 / acc.1 as f64) as f32);
            acc = (0.0, 0);
        }
        progress(l.name, state.steps_done, l.steps, loss);
        if state.steps_done % l.every == 0 || state.steps_done == l.steps {
            save_module(&model, &weights)?;
            state.param_ids = param_ids(&model);
            let tmp = opt_path.with_extension("bpk.tmp");
            optim.save(&tmp).map_err(|e| GenError::checkpoint(&opt_path, format!("cannot save optimizer: {e}")))?;
            std::fs::rename(&tmp, &opt_path).map_err(|e| GenError::checkpoint(&opt_path, e.to_string()))?;
            state.train_seconds = t0 + started.elapsed().as_secs_f64();
            meta.models.insert(l.name.to_string(), state.clone());
            meta.save(l.dir)?;
        }
    }
    Ok(model)
}

/// Flow-matching step: x-prediction on the linear path, masked MSE plus the InfoNCE term.
pub fn flow_loss(net: &WindowNet, t: &Tables, ids: &[usize], rng: &mut Lcg, device: &Device, cfg: &FlowConfig) -> Tensor<1> {
    let (weight, tau) = (cfg.infonce_weight as f32, cfg.temperature as f32);
    let (b, d) = (ids.len(), t.w * FRAME_DIM);
    let x1 = rows(&t.window, ids, d);
    let eps = crate::diffusion::gaussian(rng, b * d);
    let ts: Vec<f32> = (0..b).map(|_| cfg.time_sampling.time(rng.uniform()) as f32).collect();
    let scale: Vec<f32> = ts.iter().map(|&v| flow_input_scale(cfg.input_scaling, v)).collect();
    let xt: Vec<f32> = (0..b * d).map(|i| scale[i / d] * ((1.0 - ts[i / d]) * eps[i] + ts[i / d] * x1[i])).collect();
    let time = nn::sinusoidal(&ts.iter().map(|v| 1000.0 * v).collect::<Vec<_>>(), nn::TIME_DIM);
    let text = nn::tensor2(rows(&t.text, ids, nn::TEXT_DIM), b, nn::TEXT_DIM, device);
    let pred = net.forward(
        nn::tensor2(xt, b, d, device),
        nn::tensor2(time, b, nn::TIME_DIM, device),
        nn::tensor2(rows(&t.bps, ids, t.p), b, t.p, device),
        text.clone(),
        nn::tensor2(rows(&t.init, ids, FRAME_DIM), b, FRAME_DIM, device),
    );
    let mask = nn::tensor2(rows(&t.mask, ids, d), b, d, device);
    let target = nn::tensor2(x1, b, d, device);
    let rec = ((pred.clone() - target).powi_scalar(2) * mask.clone()).sum() / (mask.sum() + 1e-6);
    if weight > 0.0 {
        // Rows with the same instruction (identical cached embeddings) are positives.
        let text_of = |row: usize| &t.text[ids[row] * nn::TEXT_DIM..(ids[row] + 1) * nn::TEXT_DIM];
        let same: Vec<bool> = (0..b * b).map(|k| text_of(k / b) == text_of(k % b)).collect();
        let (m, s) = net.embed(pred, text);
        rec + nn::info_nce(m, s, &same, tau) * weight
    } else {
        rec
    }
}

/// Uniform diffusion steps (1..=T) per row and the rows noised to them.
fn noisy_batch(sched: &Schedule, x0: &[f32], eps: &[f32], d: usize, rng: &mut Lcg) -> (Vec<usize>, Vec<f32>) {
    let b = x0.len() / d;
    let steps: Vec<usize> = (0..b).map(|_| 1 + (rng.next_u64() % sched.steps() as u64) as usize).collect();
    let mut xt = Vec::with_capacity(b * d);
    for r in 0..b {
        xt.extend(sched.noisy(&x0[r * d..(r + 1) * d], &eps[r * d..(r + 1) * d], steps[r]));
    }
    (steps, xt)
}

/// The regression target of a DDPM step: the clean rows or the noise.
fn ddpm_target(prediction: Prediction, x0: Vec<f32>, eps: Vec<f32>) -> Vec<f32> {
    match prediction {
        Prediction::Sample => x0,
        Prediction::Epsilon => eps,
    }
}

/// DDPM step on the window representation (the baseline), x₀- or ε-prediction.
pub fn ddpm_loss(
    net: &WindowNet,
    t: &Tables,
    ids: &[usize],
    sched: &Schedule,
    prediction: Prediction,
    rng: &mut Lcg,
    device: &Device,
) -> Tensor<1> {
    let (b, d) = (ids.len(), t.w * FRAME_DIM);
    let x0 = rows(&t.window, ids, d);
    let eps = crate::diffusion::gaussian(rng, b * d);
    let (steps, xt) = noisy_batch(sched, &x0, &eps, d, rng);
    let time = nn::sinusoidal(&steps.iter().map(|s| *s as f32).collect::<Vec<_>>(), nn::TIME_DIM);
    let pred = net.forward(
        nn::tensor2(xt, b, d, device),
        nn::tensor2(time, b, nn::TIME_DIM, device),
        nn::tensor2(rows(&t.bps, ids, t.p), b, t.p, device),
        nn::tensor2(rows(&t.text, ids, nn::TEXT_DIM), b, nn::TEXT_DIM, device),
        nn::tensor2(rows(&t.init, ids, FRAME_DIM), b, FRAME_DIM, device),
    );
    let mask = nn::tensor2(rows(&t.mask, ids, d), b, d, device);
    let target = nn::tensor2(ddpm_target(prediction, x0, eps), b, d, device);
    ((pred - target).powi_scalar(2) * mask.clone()).sum() / (mask.sum() + 1e-6)
}

/// SNS-Grasp denoiser step (single-frame grasps), x₀- or ε-prediction.
#[allow(clippy::too_many_arguments)]
pub fn sns_loss(
    net: &SnsNet,
    t: &Tables,
    ids: &[usize],
    intents: usize,
    sched: &Schedule,
    prediction: Prediction,
    rng: &mut Lcg,
    device: &Device,
) -> Tensor<1> {
    let (b, d) = (ids.len(), GRASP_DIM);
    let x0 = rows(&t.grasp, ids, d);
    let eps = crate::diffusion::gaussian(rng, b * d);
    let (steps, xt) = noisy_batch(sched, &x0, &eps, d, rng);
    let time = nn::sinusoidal(&steps.iter().map(|s| *s as f32).collect::<Vec<_>>(), nn::SNS_COND);
    let intent: Vec<usize> = ids.iter().map(|&i| t.intent[i]).collect();
    let pred = net.forward(
        nn::tensor2(xt, b, d, device),
        nn::tensor2(time, b, nn::SNS_COND, device),
        nn::tensor2(nn::one_hot(&intent, intents), b, intents, device),
        nn::tensor2(rows(&t.bps, ids, t.p), b, t.p, device),
    );
    (pred - nn::tensor2(ddpm_target(prediction, x0, eps), b, d, device)).powi_scalar(2).mean()
}

/// Recognizer points `[B, N, 4]` of rows `ids` with a small jitter (training augmentation).
fn recognizer_batch(t: &Tables, ids: &[usize], rng: &mut Lcg, jitter: f64, device: &Device) -> Tensor<3> {
    let n = crate::data::HAND_POINTS + crate::data::OBJECT_POINTS;
    let mut v = rows(&t.points, ids, n * 4);
    for (i, x) in v.iter_mut().enumerate() {
        if i % 4 != 3 {
            *x += rng.gauss(jitter) as f32;
        }
    }
    Tensor::from_data(burn::tensor::TensorData::new(v, [ids.len(), n, 4]), device)
}

/// Recognizer step: cross-entropy of the intent.
pub fn recognizer_loss(net: &Recognizer, t: &Tables, ids: &[usize], intents: usize, rng: &mut Lcg, device: &Device) -> Tensor<1> {
    let x = recognizer_batch(t, ids, rng, 0.02, device);
    let intent: Vec<usize> = ids.iter().map(|&i| t.intent[i]).collect();
    let target = nn::tensor2(nn::one_hot(&intent, intents), ids.len(), intents, device);
    nn::cross_entropy(net.forward(x), target)
}

fn scalar(t: Tensor<1>) -> f32 {
    t.into_scalar::<f32>()
}

/// Train the configured models (resuming where the checkpoint left off).
pub fn train_models(meta: &mut CheckpointMeta, t: &Tables, dir: &Path, progress: Progress<'_>) -> Result<(), GenError> {
    let cfg = meta.config.clone();
    let (seed, batch, every) = (cfg.train.seed, cfg.train.batch, cfg.train.checkpoint_every.max(1));
    let intents = meta.intents.names.len();
    let d = meta.window * FRAME_DIM;
    let n = t.n;
    if n == 0 {
        return Err(GenError::data(&meta.dataset, "no training grasps"));
    }
    for name in &cfg.train.models {
        let l = |name, steps, lr| Loop { dir, name, steps, every, seed, batch, rows: n, lr };
        let adam = || AdamConfig::new().init();
        match name.as_str() {
            "flow" => {
                let (net, device) = seeded(seed, "flow", |dev| WindowNet::new(d, t.p, FRAME_DIM, cfg.flow.hidden, dev));
                run_loop(l("flow", cfg.flow.steps, cfg.flow.lr), meta, net, adam(), progress, |m, ids, rng| {
                    flow_loss(m, t, ids, rng, &device, &cfg.flow)
                })?;
            }
            "ddpm" => {
                let (net, device) = seeded(seed, "ddpm", |dev| WindowNet::new(d, t.p, FRAME_DIM, cfg.ddpm.hidden, dev));
                let sched = Schedule::cosine(cfg.ddpm.diffusion_steps);
                run_loop(l("ddpm", cfg.ddpm.steps, cfg.ddpm.lr), meta, net, adam(), progress, |m, ids, rng| {
                    ddpm_loss(m, t, ids, &sched, cfg.ddpm.prediction, rng, &device)
                })?;
            }
            "sns" => {
                let (rec, device) = seeded(seed, "recognizer", |dev| Recognizer::new(intents, dev));
                let lr = cfg.sns.recognizer_lr;
                run_loop(l("recognizer", cfg.sns.recognizer_steps, lr), meta, rec, adam(), progress, |m, ids, rng| {
                    recognizer_loss(m, t, ids, intents, rng, &device)
                })?;
                let (net, device) = seeded(seed, "sns", |dev| SnsNet::new(GRASP_DIM, intents, t.p, cfg.sns.hidden, dev));
                let sched = Schedule::cosine(cfg.sns.diffusion_steps);
                run_loop(l("sns", cfg.sns.steps, cfg.sns.lr), meta, net, adam(), progress, |m, ids, rng| {
                    sns_loss(m, t, ids, intents, &sched, cfg.sns.prediction, rng, &device)
                })?;
            }
            other => return Err(GenError::config(&meta.dataset, format!("unknown model {other}"))),
        }
    }
    Ok(())
}

/// The loss curves as one SVG (each model's curve on its own scale, log10 of the loss).
pub fn curves_svg(meta: &CheckpointMeta) -> String {
    let colors = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd"];
    let logs: Vec<(String, Vec<f64>)> = meta
        .models
        .iter()
        .map(|(k, s)| {
            (format!("{k} log10 loss (every {} steps)", s.curve_every), s.curve.iter().map(|v| (*v as f64).max(1e-12).log10()).collect())
        })
        .collect();
    let series: Vec<hoiprior_core::charts::Series<'_>> = logs
        .iter()
        .enumerate()
        .map(|(i, (n, v))| hoiprior_core::charts::Series { name: n, color: colors[i % colors.len()], values: v })
        .collect();
    hoiprior_core::charts::timeline("training loss", &series, &[])
}
