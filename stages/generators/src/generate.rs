//! Sampling from a checkpoint: the flow model's Euler sampler, the DDPM baseline's ancestral
//! sampler, and SNS-Grasp (DDPM proposal → semantic-guided noise scaling from the intent
//! recognizer's gradients → second denoising pass from the same `x_T` → refinement).

use crate::GenError;
use crate::config::flow_input_scale;
use crate::data::{HAND_POINTS, OBJECT_POINTS, hand_point_ids};
use crate::diffusion::{Condition, Network, Schedule, ddim_sample, ddpm_sample, flow_sample, gaussian};
use crate::nn::{self, RECOGNIZER_SCALE, Recognizer, SnsNet, WindowNet};
use crate::repr::{FINGER_JOINTS, FRAME_DIM, GRASP_DIM, joint_columns, pose_of_grasp};
use crate::train::{CheckpointMeta, load_module};
use burn::tensor::{Device, Tensor, TensorData};
use hoiprior_core::hand::{HandModel, HandPose, SkinnedHand};
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::Side;
use nalgebra::{DVector, Isometry3, Vector3};
use std::path::Path;

/// The window network as a [`Network`] (flow: `t ∈ [0, 1]`, embedded as `1000·t`; DDPM: the
/// step index).
#[derive(Debug)]
pub struct WindowModel {
    pub net: WindowNet,
    pub dim: usize,
    pub bps: usize,
    pub time_scale: f32,
    /// Flow only: the input scaled by [`flow_input_scale`] at each t.
    pub input_scaling: bool,
    pub device: Device,
}

impl Network for WindowModel {
    fn dim(&self) -> usize {
        self.dim
    }
    fn predict(&self, x: &[f32], t: &[f32], c: &Condition) -> Vec<f32> {
        let b = c.batch;
        let time = nn::sinusoidal(&t.iter().map(|v| v * self.time_scale).collect::<Vec<_>>(), nn::TIME_DIM);
        let d = &self.device;
        let x: Vec<f32> = if self.input_scaling {
            x.iter().enumerate().map(|(i, v)| v * flow_input_scale(true, t[i / self.dim])).collect()
        } else {
            x.to_vec()
        };
        nn::values(self.net.forward(
            nn::tensor2(x, b, self.dim, d),
            nn::tensor2(time, b, nn::TIME_DIM, d),
            nn::tensor2(c.bps.clone(), b, self.bps, d),
            nn::tensor2(c.text.clone(), b, nn::TEXT_DIM, d),
            nn::tensor2(c.init.clone(), b, FRAME_DIM, d),
        ))
    }
}

/// SNS-Grasp's denoiser as a [`Network`].
#[derive(Debug)]
pub struct SnsModel {
    pub net: SnsNet,
    pub intents: usize,
    pub bps: usize,
    pub device: Device,
}

impl Network for SnsModel {
    fn dim(&self) -> usize {
        GRASP_DIM
    }
    fn predict(&self, x: &[f32], t: &[f32], c: &Condition) -> Vec<f32> {
        let b = c.batch;
        let d = &self.device;
        nn::values(self.net.forward(
            nn::tensor2(x.to_vec(), b, GRASP_DIM, d),
            nn::tensor2(nn::sinusoidal(t, nn::SNS_COND), b, nn::SNS_COND, d),
            nn::tensor2(nn::one_hot(&c.intent, self.intents), b, self.intents, d),
            nn::tensor2(c.bps.clone(), b, self.bps, d),
        ))
    }
}

/// Everything loaded from a checkpoint folder.
#[derive(Debug)]
pub struct Generators {
    pub meta: CheckpointMeta,
    pub flow: Option<WindowModel>,
    pub ddpm: Option<WindowModel>,
    pub sns: Option<SnsModel>,
    /// On an autodiff device (its input gradients drive the noise scaling).
    pub recognizer: Option<Recognizer>,
    pub recognizer_device: Device,
    pub hand: SkinnedHand,
    pub hand_ids: Vec<u32>,
}

impl Generators {
    /// Load every trained model of the checkpoint at `dir`.
    pub fn load(dir: &Path) -> Result<Self, GenError> {
        let meta = CheckpointMeta::load(dir)?;
        let device = Device::flex();
        let done = |m: &str| meta.models.get(m).is_some_and(|s| s.steps_done > 0);
        let d = meta.window * FRAME_DIM;
        let intents = meta.intents.names.len();
        let path = |m: &str| dir.join(format!("{m}.safetensors"));
        let window = |m: &str, hidden: usize, time_scale: f32, input_scaling: bool| -> Result<Option<WindowModel>, GenError> {
            if !done(m) {
                return Ok(None);
            }
            let net = load_module(WindowNet::new(d, meta.bps, FRAME_DIM, hidden, &device), &path(m))?;
            Ok(Some(WindowModel { net, dim: d, bps: meta.bps, time_scale, input_scaling, device: device.clone() }))
        };
        let flow = window("flow", meta.config.flow.hidden, 1000.0, meta.config.flow.input_scaling)?;
        let ddpm = window("ddpm", meta.config.ddpm.hidden, 1.0, false)?;
        let sns = if done("sns") {
            let net = load_module(SnsNet::new(GRASP_DIM, intents, meta.bps, meta.config.sns.hidden, &device), &path("sns"))?;
            Some(SnsModel { net, intents, bps: meta.bps, device: device.clone() })
        } else {
            None
        };
        let recognizer_device = Device::flex().autodiff();
        let recognizer =
            if done("recognizer") { Some(load_module(Recognizer::new(intents, &recognizer_device), &path("recognizer"))?) } else { None };
        let hand = hoiprior_core::hand::ModelSpec::Open.load(Side::Right).map_err(|e| GenError::checkpoint(dir, e.to_string()))?;
        let hand_ids = hand_point_ids(&hand);
        Ok(Generators { meta, flow, ddpm, sns, recognizer, recognizer_device, hand, hand_ids })
    }

    /// Condition rows for the window models (normalized initial state, text embedding).
    pub fn window_condition(&self, rows: &[(Vec<f32>, Vec<f32>, Vec<f32>)]) -> Condition {
        let mut c = Condition { batch: rows.len(), ..Default::default() };
        for (bps, text, init) in rows {
            c.bps.extend(bps);
            c.text.extend(text);
            let mut i = init.clone();
            self.meta.init_norm.apply(&mut i);
            c.init.extend(i);
        }
        c
    }

    /// Flow samples (un-normalized windows, `W × FRAME_DIM` each) from noise drawn with `seed`.
    pub fn sample_flow(&self, c: &Condition, seed: u64) -> Option<Vec<Vec<f32>>> {
        let m = self.flow.as_ref()?;
        let x0 = gaussian(&mut Lcg::new(seed), c.batch * m.dim);
        let x = flow_sample(m, c, x0, self.meta.config.flow.sample_steps);
        Some(self.unwindow(x, m.dim))
    }

    /// DDPM-baseline samples (un-normalized windows).
    pub fn sample_ddpm(&self, c: &Condition, seed: u64) -> Option<Vec<Vec<f32>>> {
        let m = self.ddpm.as_ref()?;
        let sched = Schedule::cosine(self.meta.config.ddpm.diffusion_steps);
        let x = ddpm_sample(m, self.meta.config.ddpm.prediction, &sched, c, &mut Lcg::new(seed), None);
        Some(self.unwindow(x, m.dim))
    }

    /// The DDPM baseline's network sampled with `steps` deterministic DDIM steps instead of
    /// its ancestral sampler (un-normalized windows).
    pub fn sample_ddim(&self, c: &Condition, seed: u64, steps: usize) -> Option<Vec<Vec<f32>>> {
        let m = self.ddpm.as_ref()?;
        let sched = Schedule::cosine(self.meta.config.ddpm.diffusion_steps);
        let x = ddim_sample(m, self.meta.config.ddpm.prediction, &sched, c, &mut Lcg::new(seed), steps);
        Some(self.unwindow(x, m.dim))
    }

    fn unwindow(&self, x: Vec<f32>, d: usize) -> Vec<Vec<f32>> {
        x.chunks(d)
            .map(|r| {
                let mut r = r.to_vec();
                self.meta.window_norm.invert(&mut r);
                r
            })
            .collect()
    }

    /// Recognizer input of a hand pose (object frame) and object points: `[N, 4]` rows.
    pub fn recognizer_points(&self, pose: &HandPose, object_points: &[f32]) -> Vec<f32> {
        let verts = self.hand.vertices_of(pose, &self.hand_ids);
        points_row(&verts, object_points)
    }

    /// Intent probabilities of each (pose in the object frame, object points).
    pub fn recognize(&self, items: &[(HandPose, &[f32])]) -> Option<Vec<Vec<f32>>> {
        let r = self.recognizer.as_ref()?;
        if items.is_empty() {
            return Some(vec![]);
        }
        let n = HAND_POINTS + OBJECT_POINTS;
        let v: Vec<f32> = items.iter().flat_map(|(p, o)| self.recognizer_points(p, o)).collect();
        let x = Tensor::<3>::from_data(TensorData::new(v, [items.len(), n, 4]), &self.recognizer_device);
        let p = burn::tensor::activation::softmax(r.forward(x), 1);
        let k = self.meta.intents.names.len();
        Some(nn::values(p).chunks(k).map(<[f32]>::to_vec).collect())
    }

    /// SNS-Grasp's semantic-guided noise scales of proposals (object frame poses): for joint
    /// `j`, `γ_j = ‖∂L_int/∂θ_j‖₂ · σ(z)` (L_int the recognizer's cross-entropy of the requested
    /// intent, θ_j the joint's pose parameters through the hand's vertex Jacobian, z the
    /// requested intent's logit), and the scale `1/(1 + γ_j)` on the joint's grasp values.
    /// Returns `(scales [B × GRASP_DIM], γ [B × 17])`.
    pub fn noise_scales(&self, proposals: &[HandPose], intents: &[usize], object_points: &[&[f32]]) -> Option<(Vec<f32>, Vec<f32>)> {
        let r = self.recognizer.as_ref()?;
        let k = self.meta.intents.names.len();
        let n = HAND_POINTS + OBJECT_POINTS;
        let mut rows = Vec::new();
        let mut jacobians = Vec::new();
        for (p, o) in proposals.iter().zip(object_points) {
            let (verts, jac) = self.hand.vertices_jacobian(p, &self.hand_ids);
            rows.extend(points_row(&verts, o));
            jacobians.push(jac);
        }
        let b = proposals.len();
        let x = Tensor::<3>::from_data(TensorData::new(rows, [b, n, 4]), &self.recognizer_device).require_grad();
        let logits = r.forward(x.clone());
        let target = nn::tensor2(nn::one_hot(intents, k), b, k, &self.recognizer_device);
        // Sum over the batch so each row's gradient is its own loss's gradient.
        let loss = (burn::tensor::activation::log_softmax(logits.clone(), 1) * target.clone()).sum().neg();
        let grads = loss.backward();
        let gx = nn::values(x.grad(&grads)?);
        let z = nn::values((logits * target).sum_dim(1));
        let mut scales = vec![1f32; b * GRASP_DIM];
        let mut gammas = vec![0f32; b * (FINGER_JOINTS + 2)];
        for i in 0..b {
            let mut gv = DVector::zeros(3 * HAND_POINTS);
            for p in 0..HAND_POINTS {
                for a in 0..3 {
                    // Inputs are decimetres: ∂L/∂v = RECOGNIZER_SCALE · ∂L/∂input.
                    gv[3 * p + a] = (gx[(i * n + p) * 4 + a] * RECOGNIZER_SCALE) as f64;
                }
            }
            let gtheta = jacobians[i].transpose() * gv;
            let sig = 1.0 / (1.0 + (-z[i] as f64).exp());
            for j in 0..FINGER_JOINTS + 2 {
                let g = joint_columns(j).iter().map(|&c| gtheta[c] * gtheta[c]).sum::<f64>().sqrt();
                let gamma = g * sig;
                gammas[i * (FINGER_JOINTS + 2) + j] = gamma as f32;
                let s = (1.0 / (1.0 + gamma)) as f32;
                let dims: Vec<usize> = if j == FINGER_JOINTS + 1 { (96..99).collect() } else { (6 * j..6 * j + 6).collect() };
                for dd in dims {
                    scales[i * GRASP_DIM + dd] = s;
                }
            }
        }
        Some((scales, gammas))
    }

    /// SNS-Grasp samples: poses in the object frame. The first denoising pass gives the
    /// proposals; with `scaling` (and a recognizer), the semantic-guided second pass and the γ
    /// of each sample.
    pub fn sample_sns(&self, c: &Condition, object_points: &[&[f32]], seed: u64, scaling: bool) -> Option<SnsSamples> {
        let m = self.sns.as_ref()?;
        let sched = Schedule::cosine(self.meta.config.sns.diffusion_steps);
        let pred = self.meta.config.sns.prediction;
        let decode = |x: &[f32]| -> Vec<HandPose> {
            x.chunks(GRASP_DIM)
                .map(|r| {
                    let mut r = r.to_vec();
                    self.meta.grasp_norm.invert(&mut r);
                    pose_of_grasp(&r, &Isometry3::identity()).unwrap_or_else(|| fallback_pose(&r))
                })
                .collect()
        };
        let proposals = decode(&ddpm_sample(m, pred, &sched, c, &mut Lcg::new(seed), None));
        if !scaling || self.recognizer.is_none() {
            return Some(SnsSamples { proposals, scaled: None });
        }
        let (scales, gammas) = self.noise_scales(&proposals, &c.intent, object_points)?;
        // The same seed: the second pass restarts from the same x_T (and the same later draws),
        // each joint's noise scaled.
        let second = ddpm_sample(m, pred, &sched, c, &mut Lcg::new(seed), Some(&scales));
        Some(SnsSamples { proposals, scaled: Some((decode(&second), gammas)) })
    }
}

/// SNS-Grasp's two passes.
#[derive(Debug, Clone)]
pub struct SnsSamples {
    /// The first pass (no noise scaling).
    pub proposals: Vec<HandPose>,
    /// The semantic-guided second pass and the γ of each sample (`17` per sample).
    pub scaled: Option<(Vec<HandPose>, Vec<f32>)>,
}

impl SnsSamples {
    /// The result: the second pass when there is one.
    pub fn result(self) -> Vec<HandPose> {
        self.scaled.map_or(self.proposals, |(p, _)| p)
    }
}

/// A pose from a degenerate grasp vector (6D columns parallel): wrist translation only.
fn fallback_pose(g: &[f32]) -> HandPose {
    HandPose { global: Vector3::zeros(), translation: Vector3::new(g[96] as f64, g[97] as f64, g[98] as f64), articulation: vec![0.0; 45] }
}

/// Recognizer rows: hand points (flag 1) then object points (flag 0), decimetres.
pub fn points_row(hand: &[Vector3<f64>], object_points: &[f32]) -> Vec<f32> {
    let mut v = Vec::with_capacity((HAND_POINTS + OBJECT_POINTS) * 4);
    for p in hand {
        v.extend([p.x as f32 * RECOGNIZER_SCALE, p.y as f32 * RECOGNIZER_SCALE, p.z as f32 * RECOGNIZER_SCALE, 1.0]);
    }
    for p in object_points.chunks(3) {
        v.extend([p[0] * RECOGNIZER_SCALE, p[1] * RECOGNIZER_SCALE, p[2] * RECOGNIZER_SCALE, 0.0]);
    }
    v
}
