//! API notes for burn 0.22, exercised end to end (small model). Every snippet in NOTES.md is copied from here.
use burn::module::Module;
use burn::nn::activation::SiLU;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, AdamWConfig, GradientsParams};
use burn::store::{ModuleSnapshot, SafetensorsStore};
use burn::tensor::activation::{log_softmax, softmax};
use burn::tensor::{Device, Tensor, TensorData};

#[derive(Module, Debug)]
pub struct Mlp {
    l1: Linear,
    l2: Linear,
    act: SiLU,
}

impl Mlp {
    pub fn new(d_in: usize, d_hidden: usize, d_out: usize, device: &Device) -> Self {
        Self {
            l1: LinearConfig::new(d_in, d_hidden).init(device),
            l2: LinearConfig::new(d_hidden, d_out).init(device),
            act: SiLU::new(),
        }
    }
    pub fn forward(&self, x: Tensor<2>) -> Tensor<2> {
        self.l2.forward(self.act.forward(self.l1.forward(x)))
    }
}

/// Vec<f32> + shape -> tensor
fn tensor2(v: Vec<f32>, shape: [usize; 2], device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, shape), device)
}
/// tensor -> Vec<f32>
fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap()
}

fn weights_vec(m: &Mlp) -> Vec<f32> {
    let mut v = to_vec(m.l1.weight.val());
    v.extend(to_vec(m.l2.weight.val()));
    v
}

/// InfoNCE over a [N,d] x [N,d] batch (positives on the diagonal).
fn info_nce(a: Tensor<2>, b: Tensor<2>, tau: f32) -> Tensor<1> {
    let n = a.dims()[0];
    let device = a.device();
    let an = a.clone() / (a.powi_scalar(2).sum_dim(1).sqrt() + 1e-8); // L2 normalize
    let bn = b.clone() / (b.powi_scalar(2).sum_dim(1).sqrt() + 1e-8);
    let logits = an.matmul(bn.transpose()) / tau; // [N,N]
    let logp = log_softmax(logits, 1);
    let eye = Tensor::<2>::eye(n, &device);
    (logp * eye).sum_dim(1).mean().neg() // -mean(diag(log_softmax))
}

fn train_run(seed: u64, steps: usize) -> Vec<f32> {
    let device = Device::flex().autodiff();
    device.seed(seed);
    let mut model = Mlp::new(8, 16, 4, &device);
    let mut optim = AdamConfig::new().init();
    let x = tensor2((0..32).map(|i| i as f32 / 32.0).collect(), [4, 8], &device);
    let y = tensor2(vec![0.5; 16], [4, 4], &device);
    for _ in 0..steps {
        let loss = (model.forward(x.clone()) - y.clone()).powi_scalar(2).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-2, model, grads);
    }
    weights_vec(&model)
}

fn main() {
    // (a) device: Flex CPU backend, wrapped in autodiff
    let device = Device::flex().autodiff();
    device.seed(42);

    // (b) module + forward
    let mut model = Mlp::new(8, 16, 4, &device);
    println!("num_params = {}", model.num_params());

    // (c) Vec<f32> <-> tensor
    let x = tensor2((0..32).map(|i| i as f32 / 32.0).collect(), [4, 8], &device);
    let y = tensor2(vec![0.5; 16], [4, 4], &device);
    let out = model.forward(x.clone());
    println!("out dims {:?}, first = {:?}", out.dims(), &to_vec(out.clone())[..4]);

    // (d) one Adam step (lr is passed to every step call)
    let mut optim = AdamConfig::new().with_epsilon(1e-8).init();
    let lr = 1e-3;
    let loss = (model.forward(x.clone()) - y.clone()).powi_scalar(2).mean();
    let grads = loss.backward();
    let grads = GradientsParams::from_grads(grads, &model);
    model = optim.step(lr, model, grads);
    println!("loss before step = {}", loss.into_scalar::<f32>());
    // AdamW variant
    let _adamw = AdamWConfig::new().with_weight_decay(1e-2).init();

    // (e) save / load weights as safetensors; optimizer state as burnpack
    let path = "/tmp/burn_notes_model.safetensors";
    model.save_into(&mut SafetensorsStore::from_file(path).overwrite(true)).unwrap(); // default refuses to overwrite
    let mut loaded = Mlp::new(8, 16, 4, &device); // fresh init, then overwrite
    let res = loaded.load_from(&mut SafetensorsStore::from_file(path)).unwrap();
    println!("safetensors load: applied={} missing={:?}", res.applied.len(), res.missing);
    assert_eq!(weights_vec(&model), weights_vec(&loaded));
    optim.save("/tmp/burn_notes_optim.bpk").unwrap();
    let optim2 = AdamConfig::new().with_epsilon(1e-8).init().load("/tmp/burn_notes_optim.bpk").unwrap();
    let _ = optim2;
    println!("model + optimizer save/load OK");

    // (f) gradient w.r.t. an INPUT tensor
    let xin = tensor2(vec![0.1; 32], [4, 8], &device).require_grad();
    let s = model.forward(xin.clone()).sum();
    let g = s.backward();
    let gx: Tensor<2> = xin.grad(&g).expect("input grad");
    println!("dL/dx dims {:?} first {:?}", gx.dims(), &to_vec(gx)[..3]);

    // (g) determinism
    let a = train_run(7, 20);
    let b = train_run(7, 20);
    let c = train_run(8, 20);
    println!("same seed bit-identical after 20 steps: {}", a == b);
    println!("different seed differs: {}", a != c);
    let h: u64 = a.iter().fold(0xcbf29ce484222325u64, |h, v| (h ^ v.to_bits() as u64).wrapping_mul(0x100000001b3));
    println!("weights hash (compare across processes) = {h:016x}");

    // (h) inference without autodiff
    let infer = model.valid();
    let x_plain = tensor2((0..32).map(|i| i as f32 / 32.0).collect(), [4, 8], &device.clone().inner());
    let o1 = to_vec(infer.forward(x_plain));
    let o2 = to_vec(model.forward(x.clone()));
    println!("valid() forward matches autodiff forward: {}", o1 == o2);

    // (i) ops for InfoNCE
    let za = tensor2((0..24).map(|i| ((i * 7) % 5) as f32 - 2.0).collect(), [4, 6], &device).require_grad();
    let zb = tensor2((0..24).map(|i| ((i * 3) % 7) as f32 - 3.0).collect(), [4, 6], &device);
    let cat = Tensor::cat(vec![za.clone(), zb.clone()], 1); // [4,12]
    let sl = cat.clone().slice([0..2, 6..12]); // rows 0..2, cols 6..12
    let nar = cat.narrow(1, 0, 6); // same as slice_dim
    let p = softmax(za.clone().matmul(zb.clone().transpose()), 1);
    let e = za.clone().exp().log(); // == za
    println!("slice {:?} narrow {:?} softmax row0 {:?} explog ok {}", sl.dims(), nar.dims(), &to_vec(p)[..4],
        to_vec(e).iter().zip(to_vec(za.clone())).all(|(a, b)| (a - b).abs() < 1e-5));
    let l = info_nce(za.clone(), zb, 0.1);
    let gz = za.grad(&l.backward()).unwrap();
    println!("info_nce = {} grad dims {:?}", l.into_scalar::<f32>(), gz.dims());
}
