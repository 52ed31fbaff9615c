//! Flow sampler vs the DDPM baseline, in one run: time per sample (batch 1, one condition at a
//! time; and batched over the conditions), and the quality figures of both on the same test
//! conditions (penetration, intersection volume, contact, simulation), from a trained
//! checkpoint.
//!
//! `cargo bench -p hoiprior-generators --bench sampling --profile dev` (defaults:
//! `gen-out/checkpoint`, `gen-out/prior`; or `HOI_CHECKPOINT`, `HOI_DATASET`).

use hoiprior_generators::generate::Generators;
use hoiprior_generators::run::{ValidateOptions, validate};
use std::path::PathBuf;
use std::time::Instant;

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let ckpt = std::env::var_os("HOI_CHECKPOINT").map(PathBuf::from).unwrap_or_else(|| root.join("gen-out/checkpoint"));
    let data = std::env::var_os("HOI_DATASET").map(PathBuf::from).unwrap_or_else(|| root.join("gen-out/prior"));
    let g = match Generators::load(&ckpt) {
        Ok(g) => g,
        Err(e) => {
            eprintln!("{e}\n(train first: hoi run jobs/generators.toml && hoi train jobs/train-generators.toml)");
            std::process::exit(2);
        }
    };
    let (samples, _) = hoiprior_generators::data::load(&data, &["test"], &g.meta.intents).expect("dataset");
    let conds: Vec<_> =
        hoiprior_generators::data::even_subsample(samples.len(), 8.min(samples.len())).into_iter().map(|i| &samples[i]).collect();
    let text = |s: &hoiprior_generators::data::Sample| {
        g.meta.text(&s.instruction).map(<[f32]>::to_vec).unwrap_or_else(|| {
            hoiprior_generators::run::text_encoder(g.meta.config.data.text_model.as_deref()).expect("text model").embed(&s.instruction)
        })
    };
    let rows: Vec<_> = conds.iter().map(|s| (s.bps.clone(), text(s), s.init.clone())).collect();
    println!("checkpoint {}  ({} test conditions, batch 1)", ckpt.display(), conds.len());
    let mut per = Vec::new();
    // `ddim`: the DDPM baseline's own network with as many deterministic (DDIM) steps as the
    // flow sampler takes Euler steps.
    let steps = g.meta.config.flow.sample_steps;
    for name in ["flow", "ddpm", "ddim"] {
        let t0 = Instant::now();
        for (i, r) in rows.iter().enumerate() {
            let c = g.window_condition(std::slice::from_ref(r));
            let out = match name {
                "flow" => g.sample_flow(&c, i as u64),
                "ddpm" => g.sample_ddpm(&c, i as u64),
                _ => g.sample_ddim(&c, i as u64, steps),
            };
            assert!(out.is_some(), "the checkpoint has no {name} model");
        }
        let s = t0.elapsed().as_secs_f64() / rows.len() as f64;
        println!("{name:>5}: {:.4} s per sample (batch 1)", s);
        per.push(s);
    }
    println!("flow is {:.1}x faster per sample than the DDPM baseline (batch 1)", per[1] / per[0]);
    println!("the baseline's network with {steps} DDIM steps is {:.1}x faster than with its ancestral sampler (batch 1)", per[1] / per[2]);
    // The README's validation table uses the same conditions and draws (24 × 4).
    let opts = ValidateOptions {
        models: vec!["flow".into(), "ddpm".into()],
        max_conditions: 24,
        samples_per_condition: 4,
        ddim_steps: steps,
        ..Default::default()
    };
    let r = validate(&ckpt, &data, &opts).expect("validation");
    println!("quality (same conditions and seeds for both):");
    print!("{}", r.table());
    if let [f, d, i] = r.models.as_slice() {
        println!(
            "batched: flow {:.1}x faster per sample than the baseline, DDIM {:.1}x",
            d.inference_s_per_sample / f.inference_s_per_sample,
            d.inference_s_per_sample / i.inference_s_per_sample
        );
    }
}
