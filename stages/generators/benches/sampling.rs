//! Flow sampler vs the DDPM baseline, in one run: time per sample (batch 1, one condition at a
//! time; and batched, 24 conditions × 4 draws), then the quality figures of both on the same
//! test conditions (penetration, intersection volume, contact, simulation), from one trained
//! checkpoint or from several (one per training seed), with each model's mean and standard
//! error over them and the verdict on the three figures.
//!
//! `cargo bench -p hoiprior-generators --bench sampling --profile dev`. Environment:
//! - `HOI_CHECKPOINTS`: checkpoint folders, `:`-separated (default `gen-out/checkpoint`; the
//!   older `HOI_CHECKPOINT` names one). A folder may hold either model or both, e.g. the
//!   `flow-N` and `ddpm-N` folders of `scripts/seed-study.sh`;
//! - `HOI_DATASET`: the prior (default `gen-out/prior`);
//! - `HOI_CONDITIONS`: test conditions scored per checkpoint, 4 samples each (default 24; 0 =
//!   every test condition).
//!
//! The timings come first, before the quality part, so that only they need a quiet machine;
//! the quality figures are deterministic.

use hoiprior_generators::data::Sample;
use hoiprior_generators::generate::Generators;
use hoiprior_generators::run::{ValidateOptions, instruction_embeddings, validate};
use hoiprior_generators::score::{MeanSe, ModelReport, compare_quality};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let ckpts: Vec<PathBuf> = match (std::env::var_os("HOI_CHECKPOINTS"), std::env::var_os("HOI_CHECKPOINT")) {
        (Some(list), _) => std::env::split_paths(&list).filter(|p| !p.as_os_str().is_empty()).collect(),
        (None, Some(one)) => vec![PathBuf::from(one)],
        (None, None) => vec![root.join("gen-out/checkpoint")],
    };
    let data = std::env::var_os("HOI_DATASET").map(PathBuf::from).unwrap_or_else(|| root.join("gen-out/prior"));
    let max_conditions: usize = match std::env::var("HOI_CONDITIONS") {
        Ok(v) => v.parse().unwrap_or_else(|_| fail(&format!("HOI_CONDITIONS={v:?}: not a count"))),
        Err(_) => 24,
    };
    let loaded: Vec<(PathBuf, Generators)> = ckpts
        .iter()
        .map(|c| match Generators::load(c) {
            Ok(g) => (c.clone(), g),
            Err(e) => fail(&format!("{e}\n(train first: hoi run jobs/generators.toml && hoi train jobs/train-generators.toml)")),
        })
        .collect();
    let flow_g = loaded.iter().map(|(_, g)| g).find(|g| g.flow.is_some()).unwrap_or_else(|| fail("no checkpoint has a flow model"));
    let ddpm_g = loaded.iter().map(|(_, g)| g).find(|g| g.ddpm.is_some()).unwrap_or_else(|| fail("no checkpoint has a DDPM model"));
    // `ddim`: the DDPM baseline's own network with as many deterministic (DDIM) steps as the
    // flow sampler takes Euler steps.
    let steps = flow_g.meta.config.flow.sample_steps;

    // Timing: the first flow checkpoint and the first DDPM checkpoint (their weights do not
    // change the work), on an even spread of the test split.
    let (samples, _) = hoiprior_generators::data::load(&data, &["test"], &flow_g.meta.intents).expect("dataset");
    let spread = |n: usize| -> Vec<&Sample> {
        hoiprior_generators::data::even_subsample(samples.len(), n.min(samples.len())).into_iter().map(|i| &samples[i]).collect()
    };
    let condition_rows = |conds: &[&Sample], draws: usize| -> Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> {
        let instructions: Vec<&str> = conds.iter().map(|s| s.instruction.as_str()).collect();
        let texts = instruction_embeddings(flow_g, &instructions).unwrap_or_else(|e| fail(&e.to_string()));
        conds.iter().zip(texts).flat_map(|(s, text)| std::iter::repeat_n((s.bps.clone(), text, s.init.clone()), draws)).collect()
    };
    let sample = |name: &str, rows: &[(Vec<f32>, Vec<f32>, Vec<f32>)], seed: u64| {
        let out = match name {
            "flow" => flow_g.sample_flow(&flow_g.window_condition(rows), seed),
            "ddpm" => ddpm_g.sample_ddpm(&ddpm_g.window_condition(rows), seed),
            _ => ddpm_g.sample_ddim(&ddpm_g.window_condition(rows), seed, steps),
        };
        assert!(out.is_some(), "the checkpoint has no {name} model");
    };
    let single = condition_rows(&spread(8), 1);
    let batched = condition_rows(&spread(24), 4);
    println!(
        "timing: {} test conditions at batch 1, then {} draws in one batch (flow from {}, ddpm from {})",
        single.len(),
        batched.len(),
        name_of(&loaded, |g| g.flow.is_some()),
        name_of(&loaded, |g| g.ddpm.is_some())
    );
    let mut per: BTreeMap<&str, (f64, f64)> = BTreeMap::new();
    for name in ["flow", "ddpm", "ddim"] {
        let t0 = Instant::now();
        for (i, r) in single.iter().enumerate() {
            sample(name, std::slice::from_ref(r), i as u64);
        }
        let one = t0.elapsed().as_secs_f64() / single.len() as f64;
        let t0 = Instant::now();
        sample(name, &batched, 0);
        let many = t0.elapsed().as_secs_f64() / batched.len() as f64;
        println!("{name:>5}: {one:.4} s per sample (batch 1), {many:.5} s per sample (batched)");
        per.insert(name, (one, many));
    }
    let (f, d, i) = (per["flow"], per["ddpm"], per["ddim"]);
    println!("flow is {:.1}x faster per sample than the DDPM baseline at batch 1, {:.1}x batched", d.0 / f.0, d.1 / f.1);
    println!(
        "the baseline's network with {steps} DDIM steps is {:.1}x faster than with its ancestral sampler at batch 1, {:.1}x batched",
        d.0 / i.0,
        d.1 / i.1
    );

    // Quality: every checkpoint on the same conditions and draws.
    let opts = ValidateOptions { max_conditions, samples_per_condition: 4, ddim_steps: steps, ..Default::default() };
    let mut by_model: BTreeMap<String, Vec<ModelReport>> = BTreeMap::new();
    println!("\nquality (same conditions and draws for every model and checkpoint):");
    println!(
        "{:<7} {:<24} {:>8} {:>9} {:>8} {:>8} {:>8} {:>8}",
        "model", "checkpoint", "pen cm", "vol cm³", "contact", "c.rate", "disp cm", "sim ok"
    );
    for (n, (path, g)) in loaded.iter().enumerate() {
        // The models this checkpoint has (a seed-study folder holds one).
        let models =
            [("flow", g.flow.is_some()), ("ddpm", g.ddpm.is_some())].into_iter().filter(|m| m.1).map(|m| m.0.to_string()).collect();
        let r = validate(path, &data, &ValidateOptions { models, ..opts.clone() }).unwrap_or_else(|e| fail(&e.to_string()));
        for m in &r.models {
            println!("{:<7} {:<24} {}", m.model, short(path), figures(m));
            by_model.entry(m.model.clone()).or_default().push(m.clone());
        }
        if n == 0 {
            println!(
                "        ({} conditions × {}; the test grasps themselves: {})",
                r.conditions,
                r.samples_per_condition,
                figures(&r.reference)
            );
        }
    }
    println!("\nmean ± standard error over checkpoints:");
    for (name, rs) in &by_model {
        let ms = |f: fn(&ModelReport) -> f64| MeanSe::of(&rs.iter().map(f).collect::<Vec<_>>());
        let cells = [
            (ms(|m| m.penetration_depth_cm), 3),
            (ms(|m| m.intersection_volume_cm3), 2),
            (ms(|m| m.contact_ratio), 4),
            (ms(|m| m.contact_rate), 3),
            (ms(|m| m.sim_displacement_cm), 2),
            (ms(|m| m.sim_success_rate), 3),
        ];
        let text: Vec<String> = cells.iter().map(|(c, p)| format!("{:.*} ± {:.*}", *p, c.mean, *p, c.se)).collect();
        println!(
            "{name:<5} ({} checkpoints): pen cm {} | vol cm³ {} | contact {} | in contact {} | disp cm {} | sim ok {}",
            rs.len(),
            text[0],
            text[1],
            text[2],
            text[3],
            text[4],
            text[5]
        );
    }
    let (Some(flow), Some(ddpm)) = (by_model.get("flow"), by_model.get("ddpm")) else { return };
    println!("\nflow against the DDPM baseline (1000 ancestral steps), means over {} and {} checkpoints:", flow.len(), ddpm.len());
    let cmp = compare_quality(flow, ddpm);
    for c in &cmp {
        println!(
            "  {:<22} flow {:.4} ddpm {:.4}  {} ({:+.2} standard errors of the difference, positive = flow better)",
            c.figure,
            c.model.mean,
            c.baseline.mean,
            if c.equal_or_better { "equal or better" } else { "WORSE" },
            c.better_by_se
        );
    }
    let all = cmp.iter().all(|c| c.equal_or_better);
    println!(
        "verdict: flow {:.1}x faster per sample at batch 1 ({:.1}x batched), {} on penetration, contact ratio and simulation success",
        d.0 / f.0,
        d.1 / f.1,
        if all { "equal or better" } else { "NOT equal or better" }
    );
}

fn figures(m: &ModelReport) -> String {
    format!(
        "{:>8.3} {:>9.3} {:>8.4} {:>8.2} {:>8.2} {:>8.3}",
        m.penetration_depth_cm, m.intersection_volume_cm3, m.contact_ratio, m.contact_rate, m.sim_displacement_cm, m.sim_success_rate
    )
}

fn short(p: &Path) -> String {
    p.file_name().map_or_else(|| p.display().to_string(), |n| n.to_string_lossy().into_owned())
}

fn name_of(loaded: &[(PathBuf, Generators)], has: impl Fn(&Generators) -> bool) -> String {
    loaded.iter().find(|(_, g)| has(g)).map(|(p, _)| short(p)).unwrap_or_default()
}

fn fail(msg: &str) -> ! {
    eprintln!("{msg}");
    std::process::exit(2);
}
