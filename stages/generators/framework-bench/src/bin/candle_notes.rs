//! API notes for candle 0.11, exercised end to end (small model). Snippets in NOTES.md are copied from here.
use candle_core::{DType, Device, Result, Tensor, Var, D};
use candle_nn::{linear, AdamW, Linear, Module, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Mlp {
    l1: Linear,
    l2: Linear,
}
impl Mlp {
    fn new(vb: VarBuilder) -> Result<Self> {
        Ok(Self { l1: linear(8, 16, vb.pp("l1"))?, l2: linear(16, 4, vb.pp("l2"))? })
    }
    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        self.l2.forward(&self.l1.forward(x)?.silu()?)
    }
}

/// Candle's CPU RNG cannot be seeded (Device::Cpu.set_seed errors), so re-initialise every
/// VarMap entry from a seeded RNG (sorted by name for a stable order).
fn reseed_varmap(varmap: &VarMap, seed: u64) -> Result<()> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let data = varmap.data().lock().unwrap();
    let mut names: Vec<&String> = data.keys().collect();
    names.sort();
    for name in names {
        let var = &data[name];
        let dims = var.dims().to_vec();
        let fan_in = *dims.last().unwrap() as f32; // weight is [out, in]; bias uses its own len
        let bound = 1.0 / fan_in.sqrt();
        let v: Vec<f32> = (0..var.elem_count()).map(|_| (rng.random::<f32>() * 2.0 - 1.0) * bound).collect();
        var.set(&Tensor::from_vec(v, dims, var.device())?)?;
    }
    Ok(())
}

fn train_run(seed: u64) -> Result<Vec<f32>> {
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let model = Mlp::new(VarBuilder::from_varmap(&varmap, DType::F32, &dev))?;
    reseed_varmap(&varmap, seed)?;
    let mut opt = AdamW::new(varmap.all_vars(), ParamsAdamW { lr: 1e-2, weight_decay: 0.0, ..Default::default() })?;
    let x = Tensor::from_vec((0..32).map(|i| i as f32 / 32.0).collect::<Vec<f32>>(), (4, 8), &dev)?;
    let y = Tensor::full(0.5f32, (4, 4), &dev)?;
    for _ in 0..20 {
        let loss = (model.forward(&x)? - &y)?.sqr()?.mean_all()?;
        opt.backward_step(&loss)?;
    }
    model.l1.weight().flatten_all()?.to_vec1::<f32>()
}

fn main() -> Result<()> {
    let dev = Device::Cpu;
    let varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    let model = Mlp::new(vb)?;
    reseed_varmap(&varmap, 42)?;

    // Vec<f32> <-> tensor
    let x = Tensor::from_vec((0..32).map(|i| i as f32 / 32.0).collect::<Vec<f32>>(), (4, 8), &dev)?;
    let y = Tensor::full(0.5f32, (4, 4), &dev)?;
    let out: Vec<f32> = model.forward(&x)?.flatten_all()?.to_vec1::<f32>()?;
    let out2: Vec<Vec<f32>> = model.forward(&x)?.to_vec2::<f32>()?;
    println!("out[..4] {:?} rows {}", &out[..4], out2.len());

    // one AdamW step (weight_decay 0 => Adam); lr via params or set_learning_rate
    let mut opt = AdamW::new(varmap.all_vars(), ParamsAdamW { lr: 1e-3, weight_decay: 0.0, ..Default::default() })?;
    opt.set_learning_rate(1e-3);
    let loss = (model.forward(&x)? - &y)?.sqr()?.mean_all()?;
    let grads = loss.backward()?; // GradStore
    opt.step(&grads)?;
    println!("loss {}", loss.to_scalar::<f32>()?);

    // safetensors save/load of the VarMap
    varmap.save("/tmp/candle_notes.safetensors")?;
    let mut varmap2 = VarMap::new();
    let model2 = Mlp::new(VarBuilder::from_varmap(&varmap2, DType::F32, &dev))?; // creates vars
    varmap2.load("/tmp/candle_notes.safetensors")?; // overwrites values in place
    let same = model2.forward(&x)?.flatten_all()?.to_vec1::<f32>()? == model.forward(&x)?.flatten_all()?.to_vec1::<f32>()?;
    println!("safetensors roundtrip same output: {same}");
    // inference-only model from file (plain tensors, no Var => no graph tracking)
    let vb_inf = unsafe { VarBuilder::from_mmaped_safetensors(&["/tmp/candle_notes.safetensors"], DType::F32, &dev)? };
    let model_inf = Mlp::new(vb_inf)?;
    println!("inference model same: {}", model_inf.forward(&x)?.to_vec2::<f32>()? == model.forward(&x)?.to_vec2::<f32>()?);

    // gradient w.r.t. an input: make the input a Var
    let xin = Var::from_tensor(&Tensor::full(0.1f32, (4, 8), &dev)?)?;
    let s = model.forward(xin.as_tensor())?.sum_all()?;
    let g = s.backward()?;
    let gx = g.get(xin.as_tensor()).expect("input grad");
    println!("dL/dx dims {:?}", gx.dims());

    // determinism
    let a = train_run(7)?;
    let b = train_run(7)?;
    println!("same seed bit-identical after 20 steps: {}", a == b);

    // InfoNCE ops
    let za = Var::from_tensor(&Tensor::from_vec((0..24).map(|i| ((i * 7) % 5) as f32 - 2.0).collect::<Vec<f32>>(), (4, 6), &dev)?)?;
    let zb = Tensor::from_vec((0..24).map(|i| ((i * 3) % 7) as f32 - 3.0).collect::<Vec<f32>>(), (4, 6), &dev)?;
    let cat = Tensor::cat(&[za.as_tensor(), &zb], 1)?; // [4,12]
    let sl = cat.narrow(0, 0, 2)?.narrow(1, 6, 6)?; // rows 0..2, cols 6..12
    let sl2 = cat.i((0..2, 6..12))?; // same via IndexOp
    let an = za.as_tensor().broadcast_div(&(za.as_tensor().sqr()?.sum_keepdim(1)?.sqrt()? + 1e-8)?)?;
    let bn = zb.broadcast_div(&(zb.sqr()?.sum_keepdim(1)?.sqrt()? + 1e-8)?)?;
    let logits = (an.matmul(&bn.t()?)? / 0.1)?;
    let p = candle_nn::ops::softmax(&logits, D::Minus1)?;
    let logp = candle_nn::ops::log_softmax(&logits, D::Minus1)?;
    let eye = Tensor::eye(4, DType::F32, &dev)?;
    let nce = (logp * eye)?.sum(1)?.mean_all()?.neg()?;
    let gz = nce.backward()?.get(za.as_tensor()).unwrap().dims().to_vec();
    let el = za.as_tensor().exp()?.log()?;
    println!("slice {:?} {:?} p {:?} exp/log {:?} info_nce {} grad {:?}", sl.dims(), sl2.dims(), p.dims(), el.dims(), nce.to_scalar::<f32>()?, gz);
    Ok(())
}
use candle_core::IndexOp;
