//! `hoi qa`: the QA report of a prior dataset (printing around [`hoiprior_qa::run`]).

use anyhow::{Context, Result};
use hoiprior_core::stage::Collect;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug, Clone)]
pub struct QaArgs {
    /// The prior dataset folder (`hoi export` / `hoi run` output).
    pub dataset: PathBuf,
    /// The report folder: index.html, report.json, episodes/, images/.
    #[arg(long)]
    pub out: PathBuf,
    /// Another prior dataset to compare with (what got better or worse, which episodes changed).
    #[arg(long)]
    pub against: Option<PathBuf>,
    /// A gate, e.g. 'penetration_depth_cm.p95>0.5' (repeatable); exit code 4 when one fails.
    #[arg(long = "fail-on")]
    pub fail_on: Vec<String>,
    /// JSON config of the report (thresholds, views, image_size, metrics, sim; every field optional).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// The hand model the dataset was exported with.
    #[arg(long, default_value = "open")]
    pub model: String,
    /// Print report.json's summary, figures, flagged and gates as JSON.
    #[arg(long)]
    pub json: bool,
}

fn config(path: Option<&Path>, model: &str) -> Result<hoiprior_qa::Config> {
    let mut c: hoiprior_qa::Config = match path {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            serde_json::from_str(&text).with_context(|| format!("{}: bad qa config", p.display()))?
        }
        None => hoiprior_qa::Config::default(),
    };
    c.model = model.to_string();
    c.validate()?;
    Ok(c)
}

/// Run `hoi qa`; the exit code (0, or 4 when a gate failed).
pub fn qa(a: &QaArgs) -> Result<u8> {
    let cfg = config(a.config.as_deref(), &a.model)?;
    let mut rep = Collect::default();
    let r = hoiprior_qa::write_report(&a.dataset, &a.out, &cfg, a.against.as_deref(), &a.fail_on, &mut rep)?;
    for w in &rep.0 {
        eprintln!("warning: qa [{}]: {}", w.code, w.message);
    }
    if a.json {
        let v = serde_json::json!({
            "report": a.out.join("index.html"),
            "summary": r.summary,
            "figures": r.figures,
            "flagged": r.flagged,
            "gates": r.gates,
            "comparison": r.comparison,
        });
        println!("{}", serde_json::to_string_pretty(&v).expect("serializes"));
    } else {
        let s = &r.summary;
        println!(
            "{}: {} episodes in, {} exported, {} quarantined; {} grasps, {} flagged; simulation success {:.0} %",
            a.dataset.display(),
            s.episodes_in,
            s.exported,
            s.quarantined,
            s.grasps,
            s.flagged,
            100.0 * s.sim_success_rate
        );
        for (name, f) in &r.figures {
            println!("  {name:<34} mean {:>9.3}  p95 {:>9.3}  max {:>9.3}  (n {})", f.mean, f.p95, f.max, f.count);
        }
        for id in &r.flagged {
            println!("  flagged {id}");
        }
        for g in &r.gates {
            println!("  gate {} = {:.3}: {}", g.gate, g.value, if g.failed { "FAILED" } else { "passed" });
        }
        println!("report: {}", a.out.join("index.html").display());
    }
    Ok(if r.gates.iter().any(|g| g.failed) { hoiprior_jobs::driver::EXIT_GATE } else { 0 })
}
