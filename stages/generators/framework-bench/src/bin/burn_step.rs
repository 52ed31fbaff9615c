//! One training step of the x-prediction conditional flow model, burn 0.22 (Flex CPU backend + autodiff).
use burn::module::Module;
use burn::nn::activation::SiLU;
use burn::nn::{Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::time::Instant;

const B: usize = 64;
const DX: usize = 2700;
const DT: usize = 128;
const DBPS: usize = 1024;
const DTEXT: usize = 384;
const DINIT: usize = 54;
const H: usize = 1024;

#[derive(Module, Debug)]
pub struct FlowModel {
    bps: Linear,
    text: Linear,
    init: Linear,
    time: Linear,
    l1: Linear,
    l2: Linear,
    l3: Linear,
    out: Linear,
    act: SiLU,
}

impl FlowModel {
    pub fn new(device: &Device) -> Self {
        Self {
            bps: LinearConfig::new(DBPS, 256).init(device),
            text: LinearConfig::new(DTEXT, 256).init(device),
            init: LinearConfig::new(DINIT, 128).init(device),
            time: LinearConfig::new(DT, 128).init(device),
            l1: LinearConfig::new(DX + 256 + 256 + 128 + 128, H).init(device),
            l2: LinearConfig::new(H, H).init(device),
            l3: LinearConfig::new(H, H).init(device),
            out: LinearConfig::new(H, DX).init(device),
            act: SiLU::new(),
        }
    }

    /// x [B,2700], t [B], bps [B,1024], text [B,384], init [B,54] -> [B,2700]
    pub fn forward(
        &self,
        x: Tensor<2>,
        t: Tensor<1>,
        bps: Tensor<2>,
        text: Tensor<2>,
        init: Tensor<2>,
    ) -> Tensor<2> {
        let t_emb = timestep_embedding(t);
        let bps_e = self.act.forward(self.bps.forward(bps));
        let text_e = self.act.forward(self.text.forward(text));
        let init_e = self.act.forward(self.init.forward(init));
        let t_e = self.act.forward(self.time.forward(t_emb));
        let h = Tensor::cat(vec![x, bps_e, text_e, init_e, t_e], 1);
        let h = self.act.forward(self.l1.forward(h));
        let h = self.act.forward(self.l2.forward(h));
        let h = self.act.forward(self.l3.forward(h));
        self.out.forward(h)
    }
}

/// Sinusoidal embedding of size 128: [sin(t*f_k), cos(t*f_k)], f_k = exp(-ln(10000)*k/64), k=0..63.
fn timestep_embedding(t: Tensor<1>) -> Tensor<2> {
    let device = t.device();
    let half = DT / 2;
    let k: Vec<f32> = (0..half).map(|k| k as f32).collect();
    let freqs = Tensor::<1>::from_data(TensorData::new(k, [half]), &device)
        .mul_scalar(-(10000f32).ln() / half as f32)
        .exp();
    let args = t.unsqueeze_dim::<2>(1) * freqs.unsqueeze_dim::<2>(0); // [B,64]
    Tensor::cat(vec![args.clone().sin(), args.cos()], 1)
}

fn rand_tensor<const D: usize>(rng: &mut ChaCha8Rng, shape: [usize; D], uniform01: bool, device: &Device) -> Tensor<D> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| if uniform01 { rng.random::<f32>() } else { rng.random::<f32>() * 2.0 - 1.0 })
        .collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

fn main() {
    let warmup: usize = std::env::var("WARMUP").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let steps: usize = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(30);
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into());
    println!(
        "burn 0.22 / Flex backend + Autodiff; RAYON_NUM_THREADS={threads}; rayon pool threads={}",
        rayon_threads()
    );

    let device = Device::flex().autodiff();
    device.seed(42);
    let mut model = FlowModel::new(&device);
    println!("params: {}", model.num_params());
    let mut optim = AdamConfig::new().init();
    let lr = 1e-4;

    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x1 = rand_tensor(&mut rng, [B, DX], false, &device); // data
    let x0 = rand_tensor(&mut rng, [B, DX], false, &device); // noise
    let t = rand_tensor(&mut rng, [B], true, &device);
    let bps = rand_tensor(&mut rng, [B, DBPS], false, &device);
    let text = rand_tensor(&mut rng, [B, DTEXT], false, &device);
    let init = rand_tensor(&mut rng, [B, DINIT], false, &device);
    // x_t = (1-t) x0 + t x1 ; model predicts x1 (x-prediction)
    let tt = t.clone().unsqueeze_dim::<2>(1);
    let xt = x0 * (tt.clone().neg() + 1.0) + x1.clone() * tt;

    let mut times = Vec::with_capacity(steps);
    for i in 0..warmup + steps {
        let start = Instant::now();
        let pred = model.forward(xt.clone(), t.clone(), bps.clone(), text.clone(), init.clone());
        let loss = (pred - x1.clone()).powi_scalar(2).mean();
        let grads = loss.backward();
        let grads = GradientsParams::from_grads(grads, &model);
        model = optim.step(lr, model, grads);
        let loss_v: f32 = loss.into_scalar(); // forces execution / sync
        device.sync().unwrap();
        let ms = start.elapsed().as_secs_f64() * 1e3;
        if i >= warmup {
            times.push(ms);
        }
        if i < 3 || i + 1 == warmup + steps {
            println!("step {i}: loss={loss_v:.6} {ms:.1} ms");
        }
    }
    report(&mut times);
}

fn rayon_threads() -> usize {
    rayon::current_num_threads()
}

fn report(times: &mut [f64]) {
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = times.len();
    let median = if n % 2 == 1 { times[n / 2] } else { (times[n / 2 - 1] + times[n / 2]) / 2.0 };
    println!(
        "RESULT burn steps={n} median_ms={median:.2} min_ms={:.2} max_ms={:.2}",
        times[0],
        times[n - 1]
    );
}
