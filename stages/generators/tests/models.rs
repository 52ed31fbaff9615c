//! The networks and their training: overfitting a tiny dataset, determinism of sampling for a
//! seed, checkpoint round trips, and the recognizer's gradients (input and pose parameters)
//! against finite differences.

use burn::optim::AdamConfig;
use burn::tensor::{Device, Tensor, TensorData};
use hoiprior_core::hand::{HandModel, HandPose, ModelSpec};
use hoiprior_core::rng::Lcg;
use hoiprior_generators::config::{FlowConfig, FlowTime};
use hoiprior_generators::data::{HAND_POINTS, OBJECT_POINTS, hand_point_ids};
use hoiprior_generators::diffusion::{Condition, Prediction, Schedule, ddpm_sample, flow_sample, gaussian};
use hoiprior_generators::generate::{SnsModel, WindowModel, points_row};
use hoiprior_generators::nn::{self, Recognizer, SnsNet, WindowNet};
use hoiprior_generators::repr::{FRAME_DIM, GRASP_DIM};
use hoiprior_generators::train::{self, Tables};
use hoiprior_schemas::Side;

const W: usize = 4;
const P: usize = 16;

/// A tiny table: `n` samples with random windows, distinct conditions, two intents.
fn tiny(n: usize, seed: u64) -> Tables {
    let mut r = Lcg::new(seed);
    let d = W * FRAME_DIM;
    let pts = HAND_POINTS + OBJECT_POINTS;
    let mut g = |k: usize| -> Vec<f32> { (0..k).map(|_| r.gauss(1.0) as f32).collect() };
    Tables {
        n,
        window: g(n * d),
        mask: vec![1.0; n * d],
        init: g(n * FRAME_DIM),
        grasp: g(n * GRASP_DIM),
        bps: g(n * P),
        text: g(n * nn::TEXT_DIM),
        intent: (0..n).map(|i| i % 2).collect(),
        points: (0..n)
            .flat_map(|i| {
                // Intent 0: hand points near +x, intent 1: near −x.
                let sign = if i % 2 == 0 { 1.0 } else { -1.0 };
                (0..pts).flat_map(move |p| [sign * (0.5 + 0.001 * p as f32), 0.1, 0.0, if p < HAND_POINTS { 1.0 } else { 0.0 }])
            })
            .collect(),
        w: W,
        p: P,
    }
}

/// `steps` Adam steps (lr 1e-3) on `loss(model, step)`: the model and every step's loss.
fn fit<M: burn::module::Module>(mut model: M, steps: u64, loss: impl Fn(&M, u64) -> Tensor<1>) -> (M, Vec<f32>) {
    let mut opt = AdamConfig::new().init();
    let mut losses = Vec::new();
    for s in 0..steps {
        let value = loss(&model, s);
        let l;
        (model, l) = train::step(model, &mut opt, 1e-3, value);
        losses.push(l);
    }
    (model, losses)
}

fn mean(v: &[f32]) -> f32 {
    v.iter().sum::<f32>() / v.len() as f32
}

fn device(seed: u64) -> Device {
    let d = Device::flex().autodiff();
    d.seed(seed);
    d
}

#[test]
fn flow_model_overfits_a_tiny_dataset() {
    // With uniform times and plain inputs, and with cosmap times and scaled inputs.
    for (time_sampling, input_scaling) in [(FlowTime::Uniform, false), (FlowTime::Cosmap, true)] {
        let t = tiny(4, 1);
        let dev = device(3);
        let net = WindowNet::new(W * FRAME_DIM, P, FRAME_DIM, 128, &dev);
        let ids: Vec<usize> = (0..4).collect();
        let cfg = FlowConfig { infonce_weight: 0.0, time_sampling, input_scaling, ..FlowConfig::default() };
        let (_, losses) = fit(net, 400, |m, step| train::flow_loss(m, &t, &ids, &mut Lcg::new(step), &dev, &cfg));
        let (a, b) = (mean(&losses[..10]), mean(&losses[380..]));
        assert!(b < 0.02 * a && b < 0.03, "{time_sampling:?}, input scaling {input_scaling}: loss {a} → {b}");
    }
}

#[test]
fn ddpm_baseline_overfits_a_tiny_dataset() {
    let t = tiny(4, 5);
    let dev = device(6);
    let sched = Schedule::cosine(50);
    let net = WindowNet::new(W * FRAME_DIM, P, FRAME_DIM, 128, &dev);
    let ids: Vec<usize> = (0..4).collect();
    let (_, losses) = fit(net, 400, |m, step| train::ddpm_loss(m, &t, &ids, &sched, Prediction::Sample, &mut Lcg::new(step), &dev));
    let (a, b) = (mean(&losses[..10]), mean(&losses[380..]));
    assert!(b < 0.02 * a && b < 0.03, "loss {a} → {b}");
}

#[test]
fn sns_denoiser_and_recognizer_losses_fall_on_a_tiny_dataset() {
    let t = tiny(4, 2);
    let dev = device(4);
    let sched = Schedule::cosine(20);
    let net = SnsNet::new(GRASP_DIM, 2, P, 256, &dev);
    let ids: Vec<usize> = (0..4).collect();
    let (_, losses) = fit(net, 600, |m, step| train::sns_loss(m, &t, &ids, 2, &sched, Prediction::Sample, &mut Lcg::new(step), &dev));
    let (a, b) = (mean(&losses[..10]), mean(&losses[580..]));
    assert!(b < 0.02 * a && b < 0.03, "loss {a} → {b}");
    let (_, losses) = fit(Recognizer::new(2, &dev), 60, |m, step| train::recognizer_loss(m, &t, &ids, 2, &mut Lcg::new(step), &dev));
    let last = losses[59];
    assert!(last < 0.05, "recognizer loss {last}");
}

#[test]
fn recognizer_has_about_the_papers_parameter_count() {
    use burn::module::Module;
    let n = Recognizer::new(2, &device(0)).num_params();
    assert!((380_000..460_000).contains(&n), "{n} parameters");
}

fn window_model(seed: u64) -> WindowModel {
    let dev = Device::flex();
    dev.seed(seed);
    WindowModel {
        net: WindowNet::new(W * FRAME_DIM, P, FRAME_DIM, 64, &dev),
        dim: W * FRAME_DIM,
        bps: P,
        time_scale: 1000.0,
        input_scaling: false,
        device: dev,
    }
}

fn condition(b: usize) -> Condition {
    let mut r = Lcg::new(11);
    Condition {
        batch: b,
        bps: gaussian(&mut r, b * P),
        text: gaussian(&mut r, b * nn::TEXT_DIM),
        init: gaussian(&mut r, b * FRAME_DIM),
        intent: vec![1; b],
    }
}

#[test]
fn sampling_is_deterministic_for_a_seed_and_differs_across_seeds() {
    let m = window_model(5);
    let c = condition(3);
    let draw = |seed| flow_sample(&m, &c, gaussian(&mut Lcg::new(seed), 3 * m.dim), 5);
    assert_eq!(draw(1), draw(1));
    assert_ne!(draw(1), draw(2));
    let dev = Device::flex();
    let sns = SnsModel { net: SnsNet::new(GRASP_DIM, 2, P, 64, &dev), intents: 2, bps: P, device: dev };
    let sched = Schedule::cosine(10);
    let a = ddpm_sample(&sns, Prediction::Sample, &sched, &c, &mut Lcg::new(4), None);
    let b = ddpm_sample(&sns, Prediction::Sample, &sched, &c, &mut Lcg::new(4), None);
    assert_eq!(a, b);
}

#[test]
fn a_checkpoint_round_trips_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let m = window_model(6);
    let path = dir.path().join("flow.safetensors");
    train::save_module(&m.net, &path).unwrap();
    let other = window_model(7);
    assert_ne!(flow_sample(&m, &condition(2), vec![0.1; 2 * m.dim], 3), flow_sample(&other, &condition(2), vec![0.1; 2 * m.dim], 3));
    let loaded = WindowModel { net: train::load_module(other.net, &path).unwrap(), ..other };
    let c = condition(2);
    assert_eq!(flow_sample(&m, &c, vec![0.1; 2 * m.dim], 3), flow_sample(&loaded, &c, vec![0.1; 2 * m.dim], 3));
    // A wrong file is a clear error naming it.
    std::fs::write(dir.path().join("bad.safetensors"), b"not a safetensors file").unwrap();
    let e = train::load_module(window_model(8).net, &dir.path().join("bad.safetensors")).unwrap_err().to_string();
    assert!(e.contains("bad.safetensors"), "{e}");
}

/// Cross-entropy of the requested intent for recognizer inputs `x` (`[1, N, 4]` rows).
fn ce(rec: &Recognizer, x: &[f32], intent: usize, dev: &Device) -> f64 {
    let n = x.len() / 4;
    let logits = rec.forward(Tensor::<3>::from_data(TensorData::new(x.to_vec(), [1, n, 4]), dev));
    let t = nn::tensor2(nn::one_hot(&[intent], 2), 1, 2, dev);
    nn::cross_entropy(logits, t).into_scalar::<f32>() as f64
}

#[test]
fn recognizer_gradients_match_finite_differences() {
    let dev = device(9);
    let rec = Recognizer::new(2, &dev);
    let hand = ModelSpec::Open.load(Side::Right).unwrap();
    let ids = hand_point_ids(&hand);
    let pose = HandPose {
        global: nalgebra::Vector3::new(0.2, -0.1, 0.3),
        translation: nalgebra::Vector3::new(-0.06, 0.01, 0.05),
        articulation: (0..45).map(|i| 0.01 * (i % 7) as f64).collect(),
    };
    let object: Vec<f32> =
        (0..OBJECT_POINTS).flat_map(|i| [0.03 * (i as f32 * 0.37).sin(), 0.03 * (i as f32 * 0.91).cos(), 0.001 * i as f32]).collect();
    let x = points_row(&hand.vertices_of(&pose, &ids), &object);
    let n = x.len() / 4;
    // Autodiff input gradient.
    let xt = Tensor::<3>::from_data(TensorData::new(x.clone(), [1, n, 4]), &dev).require_grad();
    let loss = nn::cross_entropy(rec.forward(xt.clone()), nn::tensor2(nn::one_hot(&[0], 2), 1, 2, &dev));
    let g = nn::values(xt.grad(&loss.backward()).unwrap());
    // Central differences on a spread of input coordinates (f32 forward: h = 1e-2 dm).
    let h = 1e-2;
    let mut checked = 0;
    for i in (0..HAND_POINTS * 4).filter(|i| i % 4 != 3) {
        let (mut a, mut b) = (x.clone(), x.clone());
        a[i] += h;
        b[i] -= h;
        let fd = (ce(&rec, &a, 0, &dev) - ce(&rec, &b, 0, &dev)) / (2.0 * h as f64);
        let tol = 2e-3 + 0.05 * fd.abs().max(g[i].abs() as f64);
        assert!((fd - g[i] as f64).abs() < tol, "input {i}: finite difference {fd}, autodiff {}", g[i]);
        checked += usize::from(g[i].abs() > 1e-4);
    }
    // Max-pooling routes the gradient to the points that win a channel: enough of them must
    // carry a non-zero gradient for the comparison to mean something.
    assert!(checked > 10, "only {checked} non-zero input gradients");
    // The chain to the pose parameters, Jᵀ·(∂L/∂v), against central differences in f64 of the
    // first-order model L(θ) ≈ Σ ∂L/∂v · v(θ) (the recognizer itself is f32 and max-pooled, so
    // differencing it through the hand model mostly measures rounding and pooling switches).
    let (v0, jac) = hand.vertices_jacobian(&pose, &ids);
    let mut gv = nalgebra::DVector::zeros(3 * HAND_POINTS);
    for p in 0..HAND_POINTS {
        for a in 0..3 {
            gv[3 * p + a] = (g[p * 4 + a] * nn::RECOGNIZER_SCALE) as f64;
        }
    }
    let gtheta = jac.transpose() * &gv;
    let lin = |q: &HandPose| -> f64 {
        hand.vertices_of(q, &ids).iter().zip(&v0).enumerate().map(|(p, (v, _))| (0..3).map(|a| gv[3 * p + a] * v[a]).sum::<f64>()).sum()
    };
    let base = pose.to_vec();
    for c in 0..base.len() {
        let eps = 1e-6;
        let (mut a, mut b) = (base.clone(), base.clone());
        a[c] += eps;
        b[c] -= eps;
        let fd = (lin(&HandPose::from_slice(a.as_slice())) - lin(&HandPose::from_slice(b.as_slice()))) / (2.0 * eps);
        let tol = 1e-6 + 1e-4 * fd.abs().max(gtheta[c].abs());
        assert!((fd - gtheta[c]).abs() < tol, "pose parameter {c}: finite difference {fd}, chain rule {}", gtheta[c]);
    }
}
