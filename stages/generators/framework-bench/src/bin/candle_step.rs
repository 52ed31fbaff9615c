//! One training step of the x-prediction conditional flow model, candle 0.11 (CPU).
use candle_core::{DType, Device, Result, Tensor, D};
use candle_nn::{linear, AdamW, Linear, Module, Optimizer, ParamsAdamW, VarBuilder, VarMap};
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

pub struct FlowModel {
    bps: Linear,
    text: Linear,
    init: Linear,
    time: Linear,
    l1: Linear,
    l2: Linear,
    l3: Linear,
    out: Linear,
}

impl FlowModel {
    pub fn new(vb: VarBuilder) -> Result<Self> {
        Ok(Self {
            bps: linear(DBPS, 256, vb.pp("bps"))?,
            text: linear(DTEXT, 256, vb.pp("text"))?,
            init: linear(DINIT, 128, vb.pp("init"))?,
            time: linear(DT, 128, vb.pp("time"))?,
            l1: linear(DX + 256 + 256 + 128 + 128, H, vb.pp("l1"))?,
            l2: linear(H, H, vb.pp("l2"))?,
            l3: linear(H, H, vb.pp("l3"))?,
            out: linear(H, DX, vb.pp("out"))?,
        })
    }

    /// x [B,2700], t [B], bps [B,1024], text [B,384], init [B,54] -> [B,2700]
    pub fn forward(&self, x: &Tensor, t: &Tensor, bps: &Tensor, text: &Tensor, init: &Tensor) -> Result<Tensor> {
        let t_emb = timestep_embedding(t)?;
        let bps_e = self.bps.forward(bps)?.silu()?;
        let text_e = self.text.forward(text)?.silu()?;
        let init_e = self.init.forward(init)?.silu()?;
        let t_e = self.time.forward(&t_emb)?.silu()?;
        let h = Tensor::cat(&[x, &bps_e, &text_e, &init_e, &t_e], 1)?;
        let h = self.l1.forward(&h)?.silu()?;
        let h = self.l2.forward(&h)?.silu()?;
        let h = self.l3.forward(&h)?.silu()?;
        self.out.forward(&h)
    }
}

/// Sinusoidal embedding of size 128: [sin(t*f_k), cos(t*f_k)], f_k = exp(-ln(10000)*k/64), k=0..63.
fn timestep_embedding(t: &Tensor) -> Result<Tensor> {
    let half = DT / 2;
    let freqs = (Tensor::arange(0u32, half as u32, t.device())?.to_dtype(DType::F32)?
        * (-(10000f64).ln() / half as f64))?
        .exp()?;
    let args = t.unsqueeze(1)?.broadcast_mul(&freqs.unsqueeze(0)?)?; // [B,64]
    Tensor::cat(&[args.sin()?, args.cos()?], D::Minus1)
}

fn rand_tensor(rng: &mut ChaCha8Rng, shape: &[usize], uniform01: bool, dev: &Device) -> Result<Tensor> {
    let n: usize = shape.iter().product();
    let v: Vec<f32> = (0..n)
        .map(|_| if uniform01 { rng.random::<f32>() } else { rng.random::<f32>() * 2.0 - 1.0 })
        .collect();
    Tensor::from_vec(v, shape, dev)
}

fn main() -> Result<()> {
    let warmup: usize = std::env::var("WARMUP").ok().and_then(|s| s.parse().ok()).unwrap_or(5);
    let steps: usize = std::env::var("STEPS").ok().and_then(|s| s.parse().ok()).unwrap_or(30);
    let threads = std::env::var("RAYON_NUM_THREADS").unwrap_or_else(|_| "unset".into());
    println!(
        "candle 0.11 / CPU; RAYON_NUM_THREADS={threads}; candle get_num_threads()={}; mkl={} accelerate={}",
        candle_core::utils::get_num_threads(),
        candle_core::utils::has_mkl(),
        candle_core::utils::has_accelerate()
    );
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let model = FlowModel::new(vb)?;
    let n_params: usize = varmap.all_vars().iter().map(|v| v.elem_count()).sum();
    println!("params: {n_params}");
    let params = ParamsAdamW { lr: 1e-4, weight_decay: 0.0, ..Default::default() }; // = Adam
    let mut opt = AdamW::new(varmap.all_vars(), params)?;

    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let x1 = rand_tensor(&mut rng, &[B, DX], false, &dev)?;
    let x0 = rand_tensor(&mut rng, &[B, DX], false, &dev)?;
    let t = rand_tensor(&mut rng, &[B], true, &dev)?;
    let bps = rand_tensor(&mut rng, &[B, DBPS], false, &dev)?;
    let text = rand_tensor(&mut rng, &[B, DTEXT], false, &dev)?;
    let init = rand_tensor(&mut rng, &[B, DINIT], false, &dev)?;
    let tt = t.unsqueeze(1)?;
    let xt = (x0.broadcast_mul(&tt.affine(-1.0, 1.0)?)? + x1.broadcast_mul(&tt)?)?;

    let mut times = Vec::with_capacity(steps);
    for i in 0..warmup + steps {
        let start = Instant::now();
        let pred = model.forward(&xt, &t, &bps, &text, &init)?;
        let loss = (pred - &x1)?.sqr()?.mean_all()?;
        let grads = loss.backward()?;
        opt.step(&grads)?;
        let loss_v: f32 = loss.to_scalar()?;
        let ms = start.elapsed().as_secs_f64() * 1e3;
        if i >= warmup {
            times.push(ms);
        }
        if i < 3 || i + 1 == warmup + steps {
            println!("step {i}: loss={loss_v:.6} {ms:.1} ms");
        }
    }
    times.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let n = times.len();
    let median = if n % 2 == 1 { times[n / 2] } else { (times[n / 2 - 1] + times[n / 2]) / 2.0 };
    println!("RESULT candle steps={n} median_ms={median:.2} min_ms={:.2} max_ms={:.2}", times[0], times[n - 1]);
    Ok(())
}
