//! `hoi train`, `hoi validate`, `hoi sample`: the grasp generators (options and printing around
//! `hoiprior_generators::run` and `::sample`).

use crate::render::Render;
use anyhow::{Context, Result};
use hoiprior_generators::run::{TrainSummary, ValidateOptions, ValidationReport};
use hoiprior_generators::sample::Sampled;
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct TrainArgs {
    /// The training config (TOML; see `generators/synthetic.toml`).
    pub config: PathBuf,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug, Clone)]
pub struct ValidateArgs {
    /// The checkpoint folder (`train.out`).
    pub checkpoint: PathBuf,
    /// The prior dataset to validate on.
    #[arg(long)]
    pub data: PathBuf,
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Conditions (grasps of the split, spread evenly; 0 = all).
    #[arg(long, default_value_t = 48)]
    pub max_conditions: usize,
    /// Samples per condition.
    #[arg(long, default_value_t = 4)]
    pub samples: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Only these models (repeatable): flow, ddpm, ddim (with --ddim-steps), sns; one the
    /// checkpoint lacks is an error.
    #[arg(long = "model")]
    pub models: Vec<String>,
    /// Also score the DDPM baseline's network sampled with this many deterministic DDIM steps
    /// (a row `ddim` next to `ddpm`; 0: none).
    #[arg(long, default_value_t = 0)]
    pub ddim_steps: usize,
    /// Samples per model that also run the strict simulation protocol (six gravity
    /// directions, 1 s each, μ 0.5), a seeded choice shared by every model; 0: none.
    #[arg(long, default_value_t = 64)]
    pub strict_samples: usize,
    /// Also write the report here (JSON).
    #[arg(long)]
    pub out: Option<PathBuf>,
    #[arg(long)]
    pub json: bool,
}

#[derive(clap::Args, Debug, Clone)]
pub struct SampleArgs {
    /// The checkpoint folder.
    pub checkpoint: PathBuf,
    /// The object mesh (object frame, metres; .ply, .obj or .glb).
    #[arg(long)]
    pub object: PathBuf,
    /// The grasp instruction.
    #[arg(long)]
    pub text: String,
    /// Intent (SNS-Grasp); default: the checkpoint's intent rules on the text.
    #[arg(long)]
    pub intent: Option<String>,
    /// flow, ddpm or sns.
    #[arg(long, default_value = "flow")]
    pub model: String,
    #[arg(long, default_value_t = 4)]
    pub samples: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// The output recording (.mcap).
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long)]
    pub json: bool,
}

/// `hoi train`: train with a progress bar on stderr.
pub fn train(a: &TrainArgs) -> Result<TrainSummary> {
    let bar = indicatif::ProgressBar::new(0);
    bar.set_style(indicatif::ProgressStyle::with_template("{prefix:>10} {bar:30} {pos}/{len} loss {msg}").expect("template"));
    let mut progress = |model: &str, step: usize, steps: usize, loss: f32| {
        if bar.length() != Some(steps as u64) || bar.prefix() != model {
            bar.set_prefix(model.to_string());
            bar.set_length(steps as u64);
        }
        bar.set_position(step as u64);
        if step.checked_rem(10) == Some(0) {
            bar.set_message(format!("{loss:.4}"));
        }
    };
    let s = hoiprior_generators::run::train(&a.config, &mut progress)?;
    bar.finish_and_clear();
    Ok(s)
}

impl Render for TrainSummary {
    fn text(&self) {
        let s = self;
        println!("checkpoint {} ({} training grasps{})", s.checkpoint.display(), s.train_grasps, if s.resumed { ", resumed" } else { "" });
        for (m, st) in &s.models {
            println!(
                "{m:>10}: {}/{} steps, {} parameters, final loss {:.4}, {:.0} s",
                st.steps_done,
                st.steps,
                st.parameters,
                st.curve.last().copied().unwrap_or(f32::NAN),
                st.train_seconds
            );
        }
        for w in &s.skipped {
            eprintln!("warning: skipped {w}");
        }
        println!("curves: {}", s.checkpoint.join("curves.svg").display());
    }
}

/// `hoi validate`: the report (also written to `--out`).
pub fn validate(a: &ValidateArgs) -> Result<ValidationReport> {
    let opts = ValidateOptions {
        split: a.split.clone(),
        max_conditions: a.max_conditions,
        samples_per_condition: a.samples,
        seed: a.seed,
        models: a.models.clone(),
        ddim_steps: a.ddim_steps,
        strict_samples: a.strict_samples,
    };
    let r = hoiprior_generators::run::validate(&a.checkpoint, &a.data, &opts)?;
    if let Some(out) = &a.out {
        let text = serde_json::to_string_pretty(&r)?;
        hoiprior_datasets::write_atomic(out, text.as_bytes()).with_context(|| format!("{}: cannot write", out.display()))?;
    }
    Ok(r)
}

impl Render for ValidationReport {
    fn text(&self) {
        print!("{}", self.table());
    }
}

/// `hoi sample`: the samples written to `--out`.
pub fn sample(a: &SampleArgs) -> Result<SampleOutput> {
    let req = hoiprior_generators::sample::SampleRequest {
        model: a.model.clone(),
        text: a.text.clone(),
        intent: a.intent.clone(),
        samples: a.samples,
        seed: a.seed,
    };
    let sampled = hoiprior_generators::sample::sample_file(&a.checkpoint, &a.object, &req, Some(&a.out))?;
    Ok(SampleOutput { out: a.out.clone(), sampled })
}

/// Sampled grasps and the recording they were written to; serializes as `{out, model, intent,
/// samples, frames_per_sample, keypoints}`.
pub struct SampleOutput {
    pub out: PathBuf,
    pub sampled: Sampled,
}

impl serde::Serialize for SampleOutput {
    fn serialize<S: serde::Serializer>(&self, ser: S) -> Result<S::Ok, S::Error> {
        let s = &self.sampled;
        let v = serde_json::json!({
            "out": self.out, "model": s.model, "intent": s.intent, "samples": s.poses.len(),
            "frames_per_sample": s.poses.first().map_or(0, Vec::len), "keypoints": s.keypoints,
        });
        serde::Serialize::serialize(&v, ser)
    }
}

impl Render for SampleOutput {
    fn text(&self) {
        let s = &self.sampled;
        println!("{} {} samples ({} intent) → {}", s.poses.len(), s.model, s.intent, self.out.display());
    }
}
