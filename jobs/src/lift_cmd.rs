//! `hoi lift` and `hoi eval lift`: I/O around the `lift` stage.

use crate::render::Render;
use anyhow::{Context, Result, bail};
use hoiprior_datasets::{LoadedEpisode, load_episode};
use hoiprior_jobs::eval::lift::LiftEval;
use hoiprior_lift::{Completion, Config, Output};
use hoiprior_schemas::Side;
use hoiprior_schemas::lift::LiftReport;
use std::path::{Path, PathBuf};

/// Options of `hoi lift` beyond the config file.
#[derive(Debug, Clone)]
pub struct LiftOpts {
    pub config: Option<PathBuf>,
    pub depth: Option<String>,
    pub mask: Option<String>,
    pub mesh: Option<String>,
    pub completion: Option<String>,
    /// Lift this transition instead of the detected ones.
    pub frame: Option<usize>,
    pub hand: Side,
}

/// The stage config: the config file (or the defaults) with the provider options applied.
pub fn config(o: &LiftOpts) -> Result<Config> {
    let mut cfg = match &o.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).with_context(|| format!("{}: cannot read", p.display()))?;
            hoiprior_lift::config_from_json(&text).with_context(|| format!("{}: bad lift config", p.display()))?
        }
        None => Config::default(),
    };
    if let Some(d) = &o.depth {
        cfg.depth = d.clone();
    }
    if let Some(m) = &o.mask {
        cfg.mask = m.clone();
    }
    if let Some(m) = &o.mesh {
        cfg.mesh = m.clone();
    }
    if let Some(c) = &o.completion {
        cfg.completion = match c.as_str() {
            "auto" => Completion::Auto,
            "revolve" => Completion::Revolve,
            "extrude" => Completion::Extrude,
            "none" => Completion::None,
            other => bail!("--completion {other:?}: expected auto, revolve, extrude or none"),
        };
    }
    cfg.validate()?;
    Ok(cfg)
}

/// Run the stage on the episode at `path` (at `transitions`, or the detected ones).
pub fn run(path: &Path, cfg: &Config, transitions: Option<Vec<(Side, usize)>>) -> Result<(LoadedEpisode, Output, String)> {
    let loaded = load_episode(path)?;
    let (out, key) = hoiprior_jobs::pipeline::lift_episode(path, &loaded, cfg, transitions, &mut hoiprior_core::stage::Collect::default())?;
    Ok((loaded, out, key))
}

/// `hoi lift PATH --out DIR`: meshes, point clouds, masks and `summary.json`.
pub fn lift(path: &Path, out_dir: &Path, o: &LiftOpts) -> Result<Lifted> {
    let cfg = config(o)?;
    let (loaded, out, key) = run(path, &cfg, o.frame.map(|f| vec![(o.hand, f)]))?;
    let report = hoiprior_lift::files::write(out_dir, &loaded, &out, key)?;
    Ok(Lifted { report, out: out_dir.to_path_buf() })
}

/// A lift report and the folder it was written to (serializes as the report).
#[derive(serde::Serialize)]
#[serde(transparent)]
pub struct Lifted {
    pub report: LiftReport,
    #[serde(skip)]
    pub out: PathBuf,
}

impl Render for Lifted {
    fn text(&self) {
        let (r, out_dir) = (&self.report, &self.out);
        println!("{}: {} object(s) lifted -> {}", r.episode, r.objects.len(), out_dir.display());
        for o in &r.objects {
            let q = &o.quality;
            let t = o.world_from_object.translation;
            println!(
                "  {:<5} frame {:>4}  {:<14} {:?} via {}  at ({:.3}, {:.3}, {:.3}) m  extent {:.0}×{:.0}×{:.0} mm  volume {:.0} cm³  {} views, {} object px, seen {:.0} %, residual {:.1} mm, hand hides {:.0} %{}{}",
                o.hand.as_str(),
                o.frame,
                o.uid,
                o.method,
                o.depth_source,
                t[0],
                t[1],
                t[2],
                1000.0 * q.extent_m[0],
                1000.0 * q.extent_m[1],
                1000.0 * q.extent_m[2],
                q.volume_m3 * 1e6,
                q.views,
                q.object_points,
                100.0 * q.observed_fraction,
                1000.0 * q.fit_residual_m,
                100.0 * q.hand_occlusion,
                if q.watertight { "" } else { ", NOT watertight" },
                q.anchor_scale.map(|s| format!(", anchor scale {s:.3}")).unwrap_or_default()
            );
        }
        for w in &r.warnings {
            println!("  warning [{}] {}", w.code, w.message);
        }
    }
}

impl Render for LiftEval {
    fn text(&self) {
        let r = self;
        println!("lift on {} (mesh provider {}; against the true meshes at their true poses)", r.dir, r.mesh);
        println!(
            "{:<18} {:<8} {:<12} {:>7} {:>8} {:>9} {:>7} {:>6} {:>8} {:>8}",
            "episode", "object", "method", "depth", "acc mm", "compl mm", "F@5mm", "IoU", "seen", "pos mm"
        );
        for row in &r.rows {
            let s = &row.scores;
            println!(
                "{:<18} {:<8} {:<12} {:>7} {:>8.2} {:>9.2} {:>7.3} {:>6.3} {:>7.0}% {:>8.1}",
                row.episode,
                row.object,
                row.method,
                row.depth_source,
                1000.0 * s.accuracy_m,
                1000.0 * s.completeness_m,
                s.fscore,
                s.volume_iou,
                100.0 * s.observed_coverage,
                1000.0 * row.position_error_m
            );
        }
        println!(
            "{:<20} {:>8} {:>8} {:>9} {:>7} {:>6} {:>8} {:>8} {:>8}",
            "group", "episodes", "acc mm", "compl mm", "F@5mm", "IoU", "seen", "pos mm", "max pos"
        );
        for (name, g) in &r.groups {
            println!(
                "{:<20} {:>8} {:>8.2} {:>9.2} {:>7.3} {:>6.3} {:>7.0}% {:>8.1} {:>8.1}",
                name,
                g.episodes,
                g.accuracy_mm,
                g.completeness_mm,
                g.fscore_5mm,
                g.volume_iou,
                100.0 * g.observed_coverage,
                g.position_error_mm,
                g.max_position_error_mm
            );
        }
        for e in &r.errors {
            eprintln!("error: {e}");
        }
    }
}
