//! # hoiprior-qa — stage `qa`
//!
//! The data-quality report people read before they train: from a prior dataset (stage
//! `export`'s layout) it computes per-grasp figures at the transition — the metrics library's
//! penetration depth, interpenetration volume and contact ratio on the exported hand pose and
//! object, simulation displacement (`hoiprior_core::sim`), object size and mesh quality, grasp
//! duration, `align`'s before/after, tracking confidence — their distributions, flags against
//! configurable thresholds (worst first), rendered views of every grasp, a comparison with
//! another build, and `--fail-on` gates.
//!
//! * Inputs: the dataset folder (manifest, `meta/info.json`, `meta/quarantine.json`, the HDF5
//!   files), a [`Config`], optionally another dataset to compare with.
//! * Outputs: a [`QaReport`] (`report.json`) and, through [`html::write`], a self-contained
//!   static HTML report (`index.html`, a page per episode, PNG views, inline SVG charts).
//! * Does not: recompute the pipeline, or implement any metric itself (one implementation, in
//!   `hoiprior_core`).

pub mod compare;
pub mod gates;
pub mod hold;
pub mod html;
pub mod render;
pub mod timeline;
pub mod views;

use hoiprior_core::hand::{HandModel, ModelSpec, SkinnedHand};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{MetricsConfig, Solid};
use hoiprior_core::quality::QualityConfig;
use hoiprior_core::sim::SimConfig;
use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage};
use hoiprior_datasets::prior::{Array, PriorGrasp, object_mesh, pose_at};
use hoiprior_schemas::prior::ManifestRow;
use hoiprior_schemas::qa::{FigureStats, QaEpisode, QaFlag, QaGrasp, QaMetrics, QaReport, QaSettings, QaSummary, ReasonGroup};
use hoiprior_schemas::{SCHEMA_VERSION, Side};
use nalgebra::{Point3, Vector3};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub const NAME: &str = "qa";
pub const VERSION: &str = "1.1.0";

#[derive(Debug, thiserror::Error)]
pub enum QaError {
    #[error(transparent)]
    Prior(#[from] hoiprior_datasets::prior::PriorError),
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    #[error("bad config: {0}")]
    Config(String),
    #[error("bad gate {gate:?}: {reason}")]
    Gate { gate: String, reason: String },
}

/// Settings of the report.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// Figure → `[op, threshold]`: an episode is flagged where a grasp's figure compares so.
    pub thresholds: BTreeMap<String, (String, f64)>,
    pub metrics: MetricsConfig,
    /// The GraspTTA protocol (the papers' row): `SimConfig::default()`.
    pub sim: SimConfig,
    /// The strict protocol: `SimConfig::strict()`; the fields given replace its values.
    #[serde(deserialize_with = "hold::strict_over_defaults")]
    pub strict_sim: SimConfig,
    /// Grasps per dataset simulated under the strict protocol (all when there are fewer; 0:
    /// none), drawn with `strict_seed`. Default 32.
    pub strict_sample: usize,
    /// Seed of the strict sample. Default 0.
    pub strict_seed: u64,
    /// ε (friction cone, contact band); the band also colours the views' contacts.
    pub quality: QualityConfig,
    /// Rendered views per grasp (1–4).
    pub views: usize,
    /// Rendered image size (pixels, square).
    pub image_size: usize,
    /// The hand model the dataset was exported with (`open`, `mano:PATH`, `umetrack:PATH`).
    pub model: String,
}

impl Default for Config {
    fn default() -> Self {
        let t = |op: &str, v: f64| (op.to_string(), v);
        Config {
            thresholds: BTreeMap::from([
                ("penetration_depth_cm".into(), t(">", 0.5)),
                ("intersection_volume_cm3".into(), t(">", 2.0)),
                ("contact_ratio".into(), t("<", 0.02)),
                ("sim_displacement_cm".into(), t(">", 3.0)),
                ("max_approach_penetration_cm".into(), t(">", 0.3)),
                ("tracking_confidence".into(), t("<", 0.5)),
                ("holds".into(), t("<", 0.5)),
            ]),
            metrics: MetricsConfig::default(),
            sim: SimConfig::default(),
            strict_sim: SimConfig::strict(),
            strict_sample: 32,
            strict_seed: 0,
            quality: QualityConfig::default(),
            views: 3,
            image_size: 320,
            model: "open".into(),
        }
    }
}

impl Config {
    pub fn validate(&self) -> Result<(), QaError> {
        for (k, (op, v)) in &self.thresholds {
            if op != ">" && op != "<" {
                return Err(QaError::Config(format!("thresholds.{k}: op {op:?}, expected \">\" or \"<\"")));
            }
            if !v.is_finite() {
                return Err(QaError::Config(format!("thresholds.{k}: {v} is not a number")));
            }
            if !FIGURES.iter().any(|(f, _, _)| f == k) {
                return Err(QaError::Config(format!("thresholds.{k}: unknown figure (known: {})", figure_names())));
            }
        }
        self.sim.validate().map_err(|e| QaError::Config(format!("sim: {e}")))?;
        self.strict_sim.validate().map_err(|e| QaError::Config(format!("strict_sim: {e}")))?;
        self.quality.validate().map_err(|e| QaError::Config(format!("quality: {e}")))?;
        if !(1..=4).contains(&self.views) || !(32..=2048).contains(&self.image_size) {
            return Err(QaError::Config("views must be 1–4 and image_size 32–2048".into()));
        }
        Ok(())
    }
}

/// The report's figures: (name, unit, lower is better).
pub const FIGURES: [(&str, &str, bool); 17] = [
    ("penetration_depth_cm", "cm", true),
    ("intersection_volume_cm3", "cm³", true),
    ("contact_ratio", "share of hand vertices", false),
    ("sim_displacement_cm", "cm", true),
    ("strict_displacement_cm", "cm, largest of six gravity directions", true),
    ("epsilon", "Ferrari–Canny ε", false),
    ("holds", "1 holds, 0 does not hold", false),
    ("max_approach_penetration_cm", "cm", true),
    ("max_manipulation_penetration_cm", "cm", true),
    ("align_offset_mm", "mm", true),
    ("grasp_duration_s", "s", false),
    ("object_size_cm", "cm", false),
    ("object_triangles", "triangles", false),
    ("repaired_frames", "frames", true),
    ("tracking_confidence", "0–1", false),
    ("grasps_per_episode", "grasps", false),
    ("transitions_per_episode", "transitions", false),
];

pub fn figure_names() -> String {
    FIGURES.iter().map(|f| f.0).collect::<Vec<_>>().join(", ")
}

/// The value of `figure` for one grasp of `ep` (`None` for per-episode figures it lacks).
pub fn figure(ep: &QaEpisode, g: &QaGrasp, figure: &str) -> Option<f64> {
    Some(match figure {
        "penetration_depth_cm" => g.metrics.penetration_depth_cm,
        "intersection_volume_cm3" => g.metrics.intersection_volume_cm3,
        "contact_ratio" => g.metrics.contact_ratio,
        "sim_displacement_cm" => g.sim.displacement_cm,
        "strict_displacement_cm" => g.sim_strict.as_ref()?.max_displacement_cm,
        "epsilon" => g.epsilon,
        "holds" => f64::from(u8::from(!g.does_not_hold)),
        "max_approach_penetration_cm" => g.max_approach_penetration_cm,
        "max_manipulation_penetration_cm" => g.max_manipulation_penetration_cm,
        "align_offset_mm" => g.align_offset_mm,
        "grasp_duration_s" => g.grasp_duration_s,
        "object_size_cm" => g.object_size_cm,
        "object_triangles" => g.object_triangles as f64,
        "repaired_frames" => g.repaired_frames as f64,
        "tracking_confidence" => ep.tracking_confidence,
        "grasps_per_episode" => ep.grasps.len() as f64,
        "transitions_per_episode" => ep.transitions? as f64,
        _ => return None,
    })
}

/// Statistics of `v` (NaNs left out); p50/p95 by nearest rank.
pub fn stats(v: &[f64]) -> FigureStats {
    let mut v: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return FigureStats::default();
    }
    v.sort_by(f64::total_cmp);
    let rank = |q: f64| v[((q * v.len() as f64).ceil() as usize).clamp(1, v.len()) - 1];
    FigureStats {
        count: v.len(),
        mean: v.iter().sum::<f64>() / v.len() as f64,
        min: v[0],
        p50: rank(0.5),
        p95: rank(0.95),
        max: v[v.len() - 1],
    }
}

/// Per-figure statistics over grasps (episodes for the per-episode figures).
pub fn figure_stats(episodes: &[QaEpisode]) -> BTreeMap<String, FigureStats> {
    FIGURES
        .iter()
        .map(|(name, _, _)| {
            let vals: Vec<f64> = if per_episode(name) {
                episodes.iter().filter_map(|e| episode_figure(e, name)).collect()
            } else {
                episodes.iter().flat_map(|e| e.grasps.iter().filter_map(move |g| figure(e, g, name))).collect()
            };
            (name.to_string(), stats(&vals))
        })
        .collect()
}

fn f32s(a: &Array) -> Option<&[f32]> {
    a.f32_values()
}

fn side_name(s: Side) -> &'static str {
    s.as_str()
}

/// Mean tracking confidence of the joints of `sides` (EgoDex names start with the side).
fn tracking_confidence(conf: &BTreeMap<String, Array>, sides: &[Side]) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for (name, a) in conf {
        if !sides.iter().any(|s| name.to_lowercase().starts_with(side_name(*s))) {
            continue;
        }
        if let Some(v) = f32s(a) {
            for x in v.iter().filter(|x| x.is_finite()) {
                sum += *x as f64;
                n += 1;
            }
        }
    }
    if n == 0 { f64::NAN } else { sum / n as f64 }
}

/// Per-frame series of a grasp's `full` part for the timeline, keyed by their axis label (name
/// and unit): wrist speed (m/s), aperture (thumb tip to index tip, cm), penetration (cm),
/// contact ratio (share of hand vertices).
pub fn series(g: &PriorGrasp, fps: f64) -> BTreeMap<&'static str, Vec<f64>> {
    let mut out = BTreeMap::new();
    if let Some(kp) = g.full.get("keypoints").and_then(f32s) {
        let n = kp.len() / 63;
        let p = |f: usize, k: usize| Vector3::new(kp[f * 63 + k * 3] as f64, kp[f * 63 + k * 3 + 1] as f64, kp[f * 63 + k * 3 + 2] as f64);
        out.insert("wrist speed (m/s)", (0..n).map(|f| if f == 0 { 0.0 } else { (p(f, 0) - p(f - 1, 0)).norm() * fps }).collect());
        out.insert("aperture (cm)", (0..n).map(|f| 100.0 * (p(f, 4) - p(f, 8)).norm()).collect());
    }
    for (name, field) in [("penetration (cm)", "penetration_cm"), ("contact ratio (share of hand vertices)", "contact_ratio")] {
        if let Some(v) = g.full.get(field).and_then(f32s) {
            out.insert(name, v.iter().map(|x| *x as f64).collect());
        }
    }
    out
}

/// The contact band (m) of the views' colours: the band of ε's contacts.
fn contact_band_m(cfg: &Config) -> f64 {
    cfg.quality.contact_band_m
}

/// What the report computes per grasp from the exported data.
#[derive(Debug)]
pub struct GraspFigures {
    pub grasp: QaGrasp,
    /// Hand and object in world coordinates at the transition (for the views).
    pub hand_world: (Vec<Vector3<f64>>, Vec<[u32; 3]>),
    pub object_world: (Vec<Vector3<f64>>, Vec<[u32; 3]>),
    /// Signed distance (m, negative inside) of every hand vertex to the object, exact within
    /// the contact band (farther vertices read the band).
    pub hand_signed_distance_m: Vec<f64>,
}

/// The figures of one exported grasp: the metrics library, ε and the GraspTTA simulation (and,
/// with `strict`, the strict one) on the hand and object at the transition.
pub fn grasp_figures(
    g: &PriorGrasp,
    fps: f64,
    model: &SkinnedHand,
    parts: &[u32],
    cfg: &Config,
    strict: bool,
) -> Result<GraspFigures, String> {
    let (pose, world_from_object) = pose_at(g, g.transition_frame).ok_or("the prior lacks the pose fields at the transition")?;
    let mesh = object_mesh(g).ok_or("the prior lacks the object mesh")?;
    let solid = Solid::new(&mesh, world_from_object).map_err(|e| e.to_string())?;
    let verts = model.vertices(&pose);
    let m =
        hoiprior_core::metrics::hand_object(&verts, model.faces(), model.fingerpads(), &solid, &cfg.metrics).map_err(|e| e.to_string())?;
    let hand_mesh = TriMesh { vertices: verts.iter().map(|v| [v.x, v.y, v.z]).collect(), triangles: model.faces().to_vec() };
    let hold = hold::hold(&hand_mesh, parts, &mesh, &solid, &world_from_object, cfg, strict)?;
    let (lo, hi) = mesh.bbox().ok_or("empty object mesh")?;
    let q = &g.quality;
    let object_world: Vec<Vector3<f64>> =
        mesh.vertices.iter().map(|v| (world_from_object * Point3::new(v[0], v[1], v[2])).coords).collect();
    Ok(GraspFigures {
        grasp: QaGrasp {
            hand: g.hand.as_str().into(),
            object: g.object.clone(),
            object_name: g.object_name.clone(),
            transition_frame: g.transition_frame,
            release_frame: g.release_frame,
            grasp_duration_s: g.release_frame.saturating_sub(g.transition_frame) as f64 / fps.max(1e-9),
            metrics: hoiprior_datasets::prior::qa_metrics(&m),
            align_before: q.align_before.clone(),
            align_after: q.align_after.clone(),
            align_offset_mm: q.align_offset_mm,
            max_approach_penetration_cm: q.max_approach_penetration_cm,
            max_manipulation_penetration_cm: q.max_manipulation_penetration_cm,
            repaired_frames: q.repaired_frames,
            does_not_hold: hold.does_not_hold(),
            sim: hold.sim,
            object_size_cm: 100.0 * (Vector3::from(hi) - Vector3::from(lo)).norm(),
            object_triangles: mesh.triangles.len(),
            object_watertight: m.object_watertight,
            epsilon: hold.epsilon,
            contacts: hold.contacts,
            sim_strict: hold.strict,
            images: vec![],
            image_views: vec![],
        },
        hand_signed_distance_m: hoiprior_core::metrics::signed_distances(&solid, &verts, contact_band_m(cfg)),
        hand_world: (verts, model.faces().to_vec()),
        object_world: (object_world, mesh.triangles.clone()),
    })
}

/// Flags of an episode against `thresholds`, worst first.
pub fn flags(ep: &QaEpisode, thresholds: &BTreeMap<String, (String, f64)>) -> Vec<QaFlag> {
    let mut out = Vec::new();
    for (fig, (op, t)) in thresholds {
        let vals: Vec<f64> = if per_episode(fig) {
            episode_figure(ep, fig).into_iter().collect()
        } else {
            ep.grasps.iter().filter_map(|g| figure(ep, g, fig)).collect()
        };
        for v in vals.into_iter().filter(|v| v.is_finite()) {
            let bad = if op == ">" { v > *t } else { v < *t };
            if bad {
                let excess = if t.abs() > 1e-12 { (v - t).abs() / t.abs() } else { (v - t).abs() };
                out.push(QaFlag { figure: fig.clone(), value: v, op: op.clone(), threshold: *t, excess });
                break;
            }
        }
    }
    out.sort_by(|a, b| b.excess.total_cmp(&a.excess).then_with(|| a.figure.cmp(&b.figure)));
    out
}

/// Whether `figure` is one value per episode (not per grasp).
pub fn per_episode(figure: &str) -> bool {
    matches!(figure, "tracking_confidence" | "grasps_per_episode" | "transitions_per_episode")
}

/// A per-episode figure of `ep`.
pub fn episode_figure(ep: &QaEpisode, figure: &str) -> Option<f64> {
    match figure {
        "tracking_confidence" => Some(ep.tracking_confidence),
        "grasps_per_episode" => Some(ep.grasps.len() as f64),
        "transitions_per_episode" => ep.transitions.map(|t| t as f64),
        _ => None,
    }
}

/// Episode ids with flags, worst first (most flags, then the largest excess).
pub fn flagged(episodes: &[QaEpisode]) -> Vec<String> {
    let mut v: Vec<&QaEpisode> = episodes.iter().filter(|e| !e.flags.is_empty()).collect();
    v.sort_by(|a, b| {
        b.flags.len().cmp(&a.flags.len()).then_with(|| b.flags[0].excess.total_cmp(&a.flags[0].excess)).then_with(|| a.id.cmp(&b.id))
    });
    v.into_iter().map(|e| e.id.clone()).collect()
}

/// `meta/quarantine.json` grouped by stage and reason (the part of the error after the path).
pub fn quarantine_groups(dataset: &Path) -> Result<(usize, Vec<ReasonGroup>), QaError> {
    let path = dataset.join("meta/quarantine.json");
    if !path.exists() {
        return Ok((0, vec![]));
    }
    let text = std::fs::read_to_string(&path).map_err(|e| QaError::File { path: path.clone(), reason: format!("cannot read: {e}") })?;
    let rows: Vec<serde_json::Value> =
        serde_json::from_str(&text).map_err(|e| QaError::File { path: path.clone(), reason: format!("not a quarantine list: {e}") })?;
    let mut groups: BTreeMap<(String, String), Vec<String>> = BTreeMap::new();
    for r in &rows {
        let stage = r["stage"].as_str().unwrap_or("?").to_string();
        let ep = r["episode"].as_str().unwrap_or("?").to_string();
        let err = r["error"].as_str().unwrap_or("");
        let p = r["path"].as_str().unwrap_or("");
        let reason = err.strip_prefix(p).map(|s| s.trim_start_matches(':').trim()).unwrap_or(err);
        // Numbers differ per episode; the reason's words group them.
        let reason: String = reason.split(':').next().unwrap_or(reason).trim().to_string();
        groups.entry((stage, reason)).or_default().push(ep);
    }
    let out = groups
        .into_iter()
        .map(|((stage, reason), mut episodes)| {
            episodes.sort();
            ReasonGroup { stage, reason, count: episodes.len(), episodes }
        })
        .collect();
    Ok((rows.len(), out))
}

/// The file-system-safe name of an episode page.
pub fn page_name(id: &str) -> String {
    id.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect()
}

/// Compute the report of the dataset at `dataset`. With `images`, views of every grasp are
/// rendered into that folder (`images/<page>-<hand>-<k>.png`, names relative to its parent).
fn compute(dataset: &Path, cfg: &Config, images: Option<&Path>, reporter: &mut dyn Reporter) -> Result<QaReport, QaError> {
    cfg.validate()?;
    let rows: Vec<ManifestRow> = hoiprior_datasets::prior::dataset::read_manifest(dataset)?;
    let info = hoiprior_datasets::prior::dataset::read_info(dataset).ok();
    let spec = ModelSpec::parse(&cfg.model).map_err(|e| QaError::Config(format!("model: {e}")))?;
    let left = spec.load(Side::Left).map_err(|e| QaError::Config(format!("model: {e}")))?;
    let right = spec.load(Side::Right).map_err(|e| QaError::Config(format!("model: {e}")))?;
    if let Some(i) = &info
        && i.hand.name != right.name()
    {
        reporter.report(hoiprior_core::stage::Warn { stage: NAME }.make(
            hoiprior_schemas::stage::Severity::Warning,
            "hand_model_mismatch",
            format!("the dataset was exported with hand {}, the report uses {} (pass its model)", i.hand.name, right.name()),
            None,
            None,
        ));
    }
    let (left_parts, right_parts) = (hoiprior_core::sim::skinned_parts(&left), hoiprior_core::sim::skinned_parts(&right));
    if let Some(dir) = images {
        std::fs::create_dir_all(dir).map_err(|e| QaError::File { path: dir.into(), reason: format!("cannot create: {e}") })?;
    }
    let strict = hold::strict_sample(&rows, cfg.strict_sample, cfg.strict_seed);
    let mut episodes = Vec::new();
    for (r, row) in rows.iter().enumerate() {
        let path = dataset.join(&row.file);
        let sha = hoiprior_datasets::sha256_file(&path).map_err(|e| QaError::File { path: path.clone(), reason: e.to_string() })?;
        let ep = hoiprior_datasets::prior::read(&path)?;
        let mut grasps = Vec::new();
        for (k, g) in ep.grasps.iter().enumerate() {
            let (model, parts) = if g.hand == Side::Left { (&left, &left_parts) } else { (&right, &right_parts) };
            let mut gf = grasp_figures(g, ep.fps, model, parts, cfg, strict.contains(&(r, k)))
                .map_err(|reason| QaError::File { path: path.clone(), reason })?;
            if let Some(dir) = images {
                let stem = format!("{}-{}", page_name(&row.id), g.hand.as_str());
                for (file, view) in views::write_views(&gf, contact_band_m(cfg), cfg.views, cfg.image_size, dir, &stem)? {
                    gf.grasp.images.push(file);
                    gf.grasp.image_views.push(view);
                }
            }
            grasps.push(gf.grasp);
        }
        let sides: Vec<Side> = ep.grasps.iter().map(|g| g.hand).collect();
        let mut q = QaEpisode {
            id: row.id.clone(),
            file: row.file.clone(),
            task: row.task.clone(),
            split: row.split.clone(),
            instruction: row.instruction.clone(),
            frames: row.frames,
            fps: row.fps,
            sha256: sha,
            tracking_confidence: tracking_confidence(&ep.confidences, &sides),
            transitions: ep
                .attrs
                .get("hoi_transitions")
                .and_then(|t| serde_json::from_str::<Vec<serde_json::Value>>(t).ok())
                .map(|v| v.len()),
            grasps,
            flags: vec![],
            page: format!("episodes/{}.html", page_name(&row.id)),
        };
        q.flags = flags(&q, &cfg.thresholds);
        episodes.push(q);
    }
    let (quarantined, quarantine_reasons) = quarantine_groups(dataset)?;
    let grasps: Vec<&QaGrasp> = episodes.iter().flat_map(|e| &e.grasps).collect();
    let flagged_ids = flagged(&episodes);
    let share = |n: usize, of: usize| if of == 0 { 0.0 } else { n as f64 / of as f64 };
    let strict_run: Vec<bool> = grasps.iter().filter_map(|g| g.sim_strict.as_ref().map(|s| s.holds)).collect();
    let summary = QaSummary {
        episodes_in: episodes.len() + quarantined,
        exported: episodes.len(),
        quarantined,
        grasps: grasps.len(),
        flagged: flagged_ids.len(),
        sim_success_rate: share(grasps.iter().filter(|g| g.sim.success).count(), grasps.len()),
        held_fraction: share(grasps.iter().filter(|g| !g.does_not_hold).count(), grasps.len()),
        strict_simulated: strict_run.len(),
        strict_held_fraction: (!strict_run.is_empty()).then(|| share(strict_run.iter().filter(|h| **h).count(), strict_run.len())),
        quarantine_reasons,
    };
    Ok(QaReport {
        schema_version: SCHEMA_VERSION.into(),
        hoiprior_version: env!("CARGO_PKG_VERSION").into(),
        dataset: dataset.display().to_string(),
        settings: QaSettings {
            contact_threshold_m: cfg.metrics.contact_threshold_m,
            voxel_pitch_m: cfg.metrics.voxel_pitch_m,
            sim_timestep_s: cfg.sim.timestep_s,
            sim_steps: cfg.sim.steps,
            sim_friction: cfg.sim.friction,
            sim_object_mass_kg: cfg.sim.object_mass_kg,
            sim_gravity_m_s2: cfg.sim.gravity_m_s2,
            sim_success_threshold_cm: 100.0 * cfg.sim.success_threshold_m,
            strict_timestep_s: cfg.strict_sim.timestep_s,
            strict_steps: cfg.strict_sim.steps,
            strict_friction: cfg.strict_sim.friction,
            strict_object_mass_kg: cfg.strict_sim.object_mass_kg,
            strict_gravity_m_s2: Vector3::from(hoiprior_core::sim::STRICT_GRAVITY_DIRECTIONS[0]).norm(),
            strict_success_threshold_cm: 100.0 * cfg.strict_sim.success_threshold_m,
            strict_sample: cfg.strict_sample,
            strict_seed: cfg.strict_seed,
            quality_friction: cfg.quality.friction,
            quality_cone_edges: cfg.quality.cone_edges,
            quality_contact_band_m: cfg.quality.contact_band_m,
            thresholds: cfg.thresholds.clone(),
            hand_model: right.name().to_string(),
        },
        figures: figure_stats(&episodes),
        summary,
        episodes,
        flagged: flagged_ids,
        comparison: None,
        gates: vec![],
    })
}

/// What the QA stage reads: a whole prior dataset (the stage runs over the dataset, not per
/// episode), and where to render the grasp views (none: no images).
#[derive(Debug, Clone, Copy)]
pub struct QaInput<'a> {
    pub dataset: &'a Path,
    pub images: Option<&'a Path>,
}

/// Stage `qa`: the data-quality report of a prior dataset ([`Scope::Dataset`]). Its input is
/// the dataset folder, which it reads; [`write_report`] is the edge that also writes the pages.
#[derive(Debug, Clone, Copy, Default)]
pub struct Qa;

impl Stage for Qa {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Dataset;
    type Config = Config;
    type Input<'a> = QaInput<'a>;
    type Output = QaReport;
    type Error = QaError;

    /// Stage, version, config and the dataset's manifest (its rows carry every file's hash).
    fn run_key(config: &Config, input: &QaInput<'_>) -> String {
        let mut k = RunKey::new(NAME, VERSION, config);
        let manifest = input.dataset.join(hoiprior_datasets::prior::dataset::MANIFEST);
        k.bytes(&std::fs::read(manifest).unwrap_or_default());
        k.finish()
    }

    fn run(config: &Config, input: &mut QaInput<'_>, reporter: &mut dyn Reporter) -> Result<QaReport, QaError> {
        compute(input.dataset, config, input.images, reporter)
    }
}

/// `hoi qa`: the report of `dataset` (and of `against`) by [`Qa`], `gates` evaluated, and
/// `report.json`, `index.html`, the episode pages and the images written into `out`.
pub fn write_report(
    dataset: &Path,
    out: &Path,
    cfg: &Config,
    against: Option<&Path>,
    gates: &[String],
    reporter: &mut dyn Reporter,
) -> Result<QaReport, QaError> {
    let parsed: Vec<gates::Gate> = gates.iter().map(|g| gates::Gate::parse(g)).collect::<Result<_, _>>()?;
    std::fs::create_dir_all(out)
        .map_err(|e| QaError::File { path: out.into(), reason: format!("cannot create the report folder: {e}") })?;
    let images = out.join("images");
    let mut report = Qa::run(cfg, &mut QaInput { dataset, images: Some(&images) }, reporter)?;
    if let Some(other) = against {
        let o = Qa::run(cfg, &mut QaInput { dataset: other, images: None }, reporter)?;
        report.comparison = Some(compare::compare(&report, &o));
    }
    report.gates = parsed.iter().map(|g| g.evaluate(&report)).collect();
    html::write(out, &report)?;
    Ok(report)
}

/// The QA metrics of one hand–object pair (what the report shows), for callers that check it
/// against the library.
pub fn metrics_of(m: &hoiprior_core::metrics::HandObjectMetrics) -> QaMetrics {
    hoiprior_datasets::prior::qa_metrics(m)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_use_nearest_rank() {
        let s = stats(&[1.0, 2.0, 3.0, 4.0, f64::NAN]);
        assert_eq!((s.count, s.min, s.p50, s.p95, s.max), (4, 1.0, 2.0, 4.0, 4.0));
        assert_eq!(s.mean, 2.5);
        assert_eq!(stats(&[]).count, 0);
    }

    #[test]
    fn config_refuses_unknown_figures_and_ops() {
        let mut c = Config::default();
        c.validate().unwrap();
        c.thresholds.insert("nope".into(), (">".into(), 1.0));
        assert!(c.validate().unwrap_err().to_string().contains("unknown figure"));
        let mut c = Config::default();
        c.thresholds.insert("contact_ratio".into(), (">=".into(), 1.0));
        assert!(c.validate().is_err());
    }
}
