//! `hoi eval lift`: the lifted target against the true mesh at its true pose.

use super::{Context, Result, bail, truth_pairs};
use hoiprior_core::frames::iso_from_pose;
use hoiprior_datasets::load_episode;
use hoiprior_datasets::objects::ObjectKind;
use hoiprior_lift::Config;
use hoiprior_lift::metrics::{Placed, ShapeScores, compare};
use hoiprior_schemas::Side;
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::Path;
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
    let pairs = truth_pairs(dir)?;
    if pairs.is_empty() {
        bail!("{}: no episodes with ground truth (make some with `hoi synth`)", dir.display());
    }
    let mut rows = Vec::new();
    let mut errors = Vec::new();
    for (ep_path, truth_path) in pairs {
        let row = (|| -> Result<EvalRow> {
            let t = super::read_truth(&truth_path)?;
            let frame = *t.transitions.get("right").and_then(|v| v.first()).context("truth has no right-hand transition")?;
            let loaded = load_episode(&ep_path)?;
            let at = Some(vec![(Side::Right, frame)]);
            let (out, _) = crate::pipeline::lift_episode(&ep_path, &loaded, cfg, at, &mut hoiprior_core::stage::Collect::default())?;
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
