//! `hoi lift` and `hoi eval lift`: I/O around the `lift` stage.

use anyhow::{Context, Result, bail};
use hoiprior_core::frames::iso_from_pose;
use hoiprior_datasets::objects::ObjectKind;
use hoiprior_datasets::synth::Truth;
use hoiprior_datasets::{LoadedEpisode, load_episode};
use hoiprior_lift::metrics::{Placed, ShapeScores, compare};
use hoiprior_lift::{Completion, Config, Output};
use hoiprior_schemas::Side;
use hoiprior_schemas::lift::LiftReport;
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;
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
    let transitions = match transitions {
        Some(t) => t,
        None => {
            let r = crate::transitions_cmd::detect_episode(&loaded.episode, hoiprior_transitions::TransitionMode::Default)?;
            r.transitions.iter().map(|t| (t.hand, t.frame)).collect()
        }
    };
    let (out, key) =
        hoiprior_lift::files::run_loaded(path, &loaded, cfg, transitions).with_context(|| format!("{}: lift", path.display()))?;
    Ok((loaded, out, key))
}

/// `hoi lift PATH --out DIR`: meshes, point clouds, masks and `summary.json`.
pub fn lift(path: &Path, out_dir: &Path, o: &LiftOpts) -> Result<LiftReport> {
    let cfg = config(o)?;
    let (loaded, out, key) = run(path, &cfg, o.frame.map(|f| vec![(o.hand, f)]))?;
    Ok(hoiprior_lift::files::write(out_dir, &loaded, &out, key)?)
}

pub fn print(r: &LiftReport, out_dir: &Path) {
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

/// One evaluated episode.
#[derive(Debug, Clone, Serialize)]
pub struct EvalRow {
    pub episode: String,
    pub object: String,
    pub method: String,
    pub depth_source: String,
    pub symmetric_kind: bool,
    pub scores: ShapeScores,
    /// Distance of the reconstructed solid's centroid from the true one's (m).
    pub position_error_m: f64,
    /// Extent of the reconstructed mesh in its object frame (z: height above the support
    /// plane) and of the true mesh in its own (m).
    pub extent_m: [f64; 3],
    pub true_extent_m: [f64; 3],
    /// Fused object points against the true surface: signed distance quantiles 5 / 50 / 95 %
    /// (m, negative inside) and the fraction more than 1 cm off (the depth and mask's errors,
    /// before any completion).
    pub points_signed_m: [f64; 3],
    pub points_far: f64,
    pub warnings: Vec<String>,
}

/// Mean figures of a group of rows.
#[derive(Debug, Clone, Default, Serialize)]
pub struct EvalGroup {
    pub episodes: usize,
    pub accuracy_mm: f64,
    pub completeness_mm: f64,
    pub fscore_5mm: f64,
    pub volume_iou: f64,
    pub observed_coverage: f64,
    pub position_error_mm: f64,
    pub max_position_error_mm: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct LiftEval {
    pub dir: String,
    pub mesh: String,
    pub rows: Vec<EvalRow>,
    /// `all`, `symmetric` (mug, bottle, can, bowl, ball, cylinder), `other`, and `method M`
    /// per shape method.
    pub groups: BTreeMap<String, EvalGroup>,
    pub errors: Vec<String>,
}

fn group(rows: &[&EvalRow]) -> EvalGroup {
    let n = rows.len().max(1) as f64;
    let mean = |f: &dyn Fn(&EvalRow) -> f64| rows.iter().map(|r| f(r)).sum::<f64>() / n;
    EvalGroup {
        episodes: rows.len(),
        accuracy_mm: 1000.0 * mean(&|r| r.scores.accuracy_m),
        completeness_mm: 1000.0 * mean(&|r| r.scores.completeness_m),
        fscore_5mm: mean(&|r| r.scores.fscore),
        volume_iou: mean(&|r| r.scores.volume_iou),
        observed_coverage: mean(&|r| r.scores.observed_coverage),
        position_error_mm: 1000.0 * mean(&|r| r.position_error_m),
        max_position_error_mm: 1000.0 * rows.iter().map(|r| r.position_error_m).fold(0.0, f64::max),
    }
}

/// `hoi eval lift DIR`: reconstruct the target of the true transition of every episode with
/// truth and compare with the true mesh placed at its true pose.
pub fn eval(dir: &Path, cfg: &Config) -> Result<LiftEval> {
    let pairs = crate::transitions_cmd::truth_pairs(dir)?;
    if pairs.is_empty() {
        bail!("{}: no episodes with ground truth (make some with `hoi synth`)", dir.display());
    }
    let mut rows = Vec::new();
    let mut errors = Vec::new();
    for (ep_path, truth_path) in pairs {
        let row = (|| -> Result<EvalRow> {
            let text = std::fs::read_to_string(&truth_path).with_context(|| format!("{}: cannot read", truth_path.display()))?;
            let t: Truth = serde_json::from_str(&text).with_context(|| format!("{}: not a truth file", truth_path.display()))?;
            let frame = *t.transitions.get("right").and_then(|v| v.first()).context("truth has no right-hand transition")?;
            let (_, out, _) = run(&ep_path, cfg, Some(vec![(Side::Right, frame)]))?;
            let obj = out.objects.first().context("nothing lifted")?;
            let object = t.target_object().with_context(|| format!("{}: unknown target {}", truth_path.display(), t.target))?;
            let true_mesh = object.mesh();
            let pose = t.object_poses.get(&t.target).and_then(|p| p.get(frame)).context("truth has no target pose at the transition")?;
            let truth_mesh = Placed::new(&true_mesh, iso_from_pose(pose)).context("true mesh")?;
            let recon = Placed::new(&obj.mesh, obj.world_from_object).context("reconstructed mesh is empty")?;
            let pts: Vec<Vector3<f64>> = obj.points.iter().map(|p| Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect();
            let scores = compare(&recon, &truth_mesh, &pts, 0.005, 6000);
            let mut signed: Vec<f64> = pts.iter().map(|p| truth_mesh.signed_distance(p)).collect();
            signed.sort_by(f64::total_cmp);
            let q = |f: f64| signed.get(((signed.len().max(1) - 1) as f64 * f) as usize).copied().unwrap_or(f64::NAN);
            let points_signed_m = [q(0.05), q(0.5), q(0.95)];
            let points_far = signed.iter().filter(|d| d.abs() > 0.01).count() as f64 / signed.len().max(1) as f64;
            Ok(EvalRow {
                episode: t.id.clone(),
                object: object.kind.name().to_string(),
                method: format!("{:?}", obj.record.method),
                depth_source: obj.record.depth_source.clone(),
                symmetric_kind: matches!(
                    object.kind,
                    ObjectKind::Mug | ObjectKind::Bottle | ObjectKind::Can | ObjectKind::Bowl | ObjectKind::Ball | ObjectKind::Cylinder
                ),
                position_error_m: scores.center_error_m,
                extent_m: obj.record.quality.extent_m,
                points_signed_m,
                points_far,
                true_extent_m: true_mesh.bbox().map_or([0.0; 3], |(lo, hi)| [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]),
                scores,
                warnings: out.warnings.iter().map(|w| w.code.clone()).collect(),
            })
        })();
        match row {
            Ok(r) => rows.push(r),
            // `run` already names the file.
            Err(e) => errors.push(format!("{e:#}")),
        }
    }
    let mut groups = BTreeMap::new();
    groups.insert("all".to_string(), group(&rows.iter().collect::<Vec<_>>()));
    groups.insert("symmetric".to_string(), group(&rows.iter().filter(|r| r.symmetric_kind).collect::<Vec<_>>()));
    groups.insert("other".to_string(), group(&rows.iter().filter(|r| !r.symmetric_kind).collect::<Vec<_>>()));
    // Per shape method (e.g. the catalog fits that were accepted vs the fallbacks).
    let methods: std::collections::BTreeSet<String> = rows.iter().map(|r| r.method.clone()).collect();
    for m in methods {
        groups.insert(format!("method {m}"), group(&rows.iter().filter(|r| r.method == m).collect::<Vec<_>>()));
    }
    Ok(LiftEval { dir: dir.display().to_string(), mesh: cfg.mesh.clone(), rows, groups, errors })
}

pub fn print_eval(r: &LiftEval) {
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
