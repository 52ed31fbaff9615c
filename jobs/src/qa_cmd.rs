//! `hoi qa`: the QA report of a prior dataset (options and printing around
//! [`hoiprior_qa::write_report`]).

use crate::render::Render;
use anyhow::{Context, Result};
use hoiprior_core::stage::Collect;
use hoiprior_schemas::qa::QaReport;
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
    /// A gate, e.g. 'penetration_depth_cm.p95>0.5' or 'held<0.9' (repeatable); exit code 4 when one fails.
    #[arg(long = "fail-on")]
    pub fail_on: Vec<String>,
    /// JSON config of the report (thresholds, views, image_size, metrics, sim, strict_sim, strict_sample, strict_seed, quality; every field optional).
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

/// `hoi qa DATASET --out DIR`: the report written; its warnings go to stderr.
pub fn qa(a: &QaArgs) -> Result<QaOutput> {
    let cfg = config(a.config.as_deref(), &a.model)?;
    let mut rep = Collect::default();
    let report = hoiprior_qa::write_report(&a.dataset, &a.out, &cfg, a.against.as_deref(), &a.fail_on, &mut rep)?;
    for w in &rep.0 {
        eprintln!("warning: qa [{}]: {}", w.code, w.message);
    }
    Ok(QaOutput { dataset: a.dataset.clone(), out: a.out.clone(), report })
}

/// A written QA report with its dataset and report folder; serializes as `{report, summary,
/// figures, flagged, gates, comparison, grasps}`, `grasps` one row per grasp: `{episode, hand,
/// epsilon, graspta_holds, graspta_displacement_cm, strict_holds, strict_max_displacement_cm,
/// does_not_hold}` (`strict_*` null outside the strict sample).
pub struct QaOutput {
    pub dataset: PathBuf,
    pub out: PathBuf,
    pub report: QaReport,
}

impl QaOutput {
    /// 0, or [`EXIT_GATE`](hoiprior_jobs::driver::EXIT_GATE) when a gate failed.
    pub fn exit_code(&self) -> u8 {
        if self.report.gates.iter().any(|g| g.failed) { hoiprior_jobs::driver::EXIT_GATE } else { 0 }
    }
}

impl serde::Serialize for QaOutput {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let r = &self.report;
        let v = serde_json::json!({
            "report": self.out.join("index.html"),
            "summary": r.summary,
            "figures": r.figures,
            "flagged": r.flagged,
            "gates": r.gates,
            "comparison": r.comparison,
            "grasps": grasp_rows(r),
        });
        serde::Serialize::serialize(&v, s)
    }
}

/// Per grasp: its episode, hand, ε and both simulation verdicts.
fn grasp_rows(r: &QaReport) -> Vec<serde_json::Value> {
    r.episodes
        .iter()
        .flat_map(|e| {
            e.grasps.iter().map(move |g| {
                serde_json::json!({
                    "episode": e.id,
                    "hand": g.hand,
                    "epsilon": g.epsilon,
                    "graspta_holds": g.sim.success,
                    "graspta_displacement_cm": g.sim.displacement_cm,
                    "strict_holds": g.sim_strict.as_ref().map(|s| s.holds),
                    "strict_max_displacement_cm": g.sim_strict.as_ref().map(|s| s.max_displacement_cm),
                    "does_not_hold": g.does_not_hold,
                })
            })
        })
        .collect()
}

impl Render for QaOutput {
    fn text(&self) {
        let r = &self.report;
        let s = &r.summary;
        println!(
            "{}: {} episodes in, {} exported, {} quarantined; {} grasps, {} flagged; simulation success {:.0} %",
            self.dataset.display(),
            s.episodes_in,
            s.exported,
            s.quarantined,
            s.grasps,
            s.flagged,
            100.0 * s.sim_success_rate
        );
        let strict = match s.strict_held_fraction {
            Some(f) => format!("{:.0} % of {} sampled", 100.0 * f, s.strict_simulated),
            None => "not simulated".into(),
        };
        println!(
            "  held {:.0} % of grasps (GraspTTA protocol {:.0} %, strict protocol {strict})",
            100.0 * s.held_fraction,
            100.0 * s.sim_success_rate
        );
        for e in &r.episodes {
            for g in &e.grasps {
                let strict = g.sim_strict.as_ref().map_or("not sampled", |s| if s.holds { "holds" } else { "falls" });
                println!(
                    "  grasp {} {}: ε {:.4}, GraspTTA {} ({:.2} cm), strict {strict}{}",
                    e.id,
                    g.hand,
                    g.epsilon,
                    if g.sim.success { "holds" } else { "falls" },
                    g.sim.displacement_cm,
                    if g.does_not_hold { " — does not hold" } else { "" }
                );
            }
        }
        for (name, f) in &r.figures {
            println!("  {name:<34} mean {:>9.3}  p95 {:>9.3}  max {:>9.3}  (n {})", f.mean, f.p95, f.max, f.count);
        }
        for id in &r.flagged {
            println!("  flagged {id}");
        }
        for g in &r.gates {
            println!("  gate {} = {:.3}: {}", g.gate, g.value, if g.failed { "FAILED" } else { "passed" });
        }
        println!("report: {}", self.out.join("index.html").display());
    }
}
