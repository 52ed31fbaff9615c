//! The QA report (`report.json` of `hoi qa`): settings, summary, per-figure statistics,
//! per-episode figures and flags, an optional comparison with another build, and gate results.
//! Units are in the field names (cm, cm³, s, mm); ratios are shares in 0..1.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Statistics of one figure over the grasps (or episodes) that have it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FigureStats {
    pub count: usize,
    pub mean: f64,
    pub min: f64,
    pub p50: f64,
    pub p95: f64,
    pub max: f64,
}

/// Metrics of one hand against its object at one frame (DESIGN.md §7).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaMetrics {
    pub penetration_depth_cm: f64,
    pub intersection_volume_cm3: f64,
    /// Share of hand vertices within the contact threshold of the object surface.
    pub contact_ratio: f64,
    pub fingerpads_in_contact: Vec<String>,
}

/// Simulation displacement of one grasp (hand fixed, object dynamic).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaSim {
    pub displacement_cm: f64,
    pub success: bool,
    /// Convex pieces of the object's decomposition.
    pub hulls: usize,
}

/// The strict simulation of one grasp: the GraspTTA scene under gravity along each of six
/// world directions (±x, ±y, ±z) in turn, for a longer hold and a stated friction
/// (`QaSettings::strict_*`). The grasp holds if the object stays within the threshold in all six.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaStrictSim {
    pub holds: bool,
    /// Displacement of the centre of mass (cm) under gravity along +x, −x, +y, −y, +z, −z.
    pub displacements_cm: [f64; 6],
    pub max_displacement_cm: f64,
}

/// One flagged figure of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaFlag {
    pub figure: String,
    pub value: f64,
    /// `>` or `<`: the value is bad when it compares so with the threshold.
    pub op: String,
    pub threshold: f64,
    /// How far past the threshold, relative to it (0 at the threshold).
    pub excess: f64,
}

/// One grasp of an episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaGrasp {
    pub hand: String,
    pub object: String,
    pub object_name: String,
    pub transition_frame: usize,
    pub release_frame: usize,
    /// Transition → release (s).
    pub grasp_duration_s: f64,
    /// At the transition, recomputed from the exported hand pose and object (metrics library).
    pub metrics: QaMetrics,
    /// `align`'s before / after metrics at the transition, when the export recorded them.
    pub align_before: Option<QaMetrics>,
    pub align_after: Option<QaMetrics>,
    pub align_offset_mm: f64,
    pub max_approach_penetration_cm: f64,
    pub max_manipulation_penetration_cm: f64,
    pub repaired_frames: usize,
    /// The GraspTTA protocol (the papers' row; `QaSettings::sim_*`).
    pub sim: QaSim,
    /// Ferrari–Canny ε of the grasp's contacts at the transition (`hoiprior_core::quality`,
    /// friction cone of `QaSettings::quality_friction`); 0 without force closure.
    #[serde(default)]
    pub epsilon: f64,
    /// Contacts ε was computed from (per hand part and cell, the deepest vertex in the band).
    #[serde(default)]
    pub contacts: usize,
    /// The strict protocol, where this grasp was in the strict sample (`None`: not simulated).
    #[serde(default)]
    pub sim_strict: Option<QaStrictSim>,
    /// The grasp fails the GraspTTA protocol, or the strict one where it was simulated.
    #[serde(default)]
    pub does_not_hold: bool,
    /// Bounding-box diagonal of the object mesh (cm).
    pub object_size_cm: f64,
    pub object_triangles: usize,
    pub object_watertight: bool,
    /// Rendered views of hand and object at the transition, relative to the report folder.
    pub images: Vec<String>,
    /// The name of each view in `images` (same order), e.g. `top (+z)`.
    #[serde(default)]
    pub image_views: Vec<String>,
}

/// One exported episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaEpisode {
    pub id: String,
    pub file: String,
    pub task: String,
    pub split: String,
    pub instruction: Option<String>,
    pub frames: usize,
    pub fps: f64,
    /// SHA-256 of the episode's prior file (what `--against` compares).
    pub sha256: String,
    /// Mean tracking confidence of the grasping hands' joints (0..1).
    pub tracking_confidence: f64,
    /// Transitions stage `transitions` detected in the episode (all hands; the export keeps
    /// each hand's first); `None` when the prior does not record them.
    #[serde(default)]
    pub transitions: Option<usize>,
    pub grasps: Vec<QaGrasp>,
    pub flags: Vec<QaFlag>,
    /// Page of the episode, relative to the report folder.
    pub page: String,
}

/// Quarantined episodes with the same stage and reason.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ReasonGroup {
    pub stage: String,
    pub reason: String,
    pub count: usize,
    pub episodes: Vec<String>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaSummary {
    /// Exported + quarantined.
    pub episodes_in: usize,
    pub exported: usize,
    pub quarantined: usize,
    pub grasps: usize,
    pub flagged: usize,
    /// Share of grasps that hold under the GraspTTA protocol.
    pub sim_success_rate: f64,
    /// Share of grasps without the "does not hold" flag (they hold under the GraspTTA
    /// protocol and, where simulated, the strict one).
    #[serde(default)]
    pub held_fraction: f64,
    /// Grasps simulated under the strict protocol (the seeded sample) and the share of them
    /// that hold (`None` when none was simulated).
    #[serde(default)]
    pub strict_simulated: usize,
    #[serde(default)]
    pub strict_held_fraction: Option<f64>,
    pub quarantine_reasons: Vec<ReasonGroup>,
}

/// The settings every figure was computed with (stated in the report).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaSettings {
    pub contact_threshold_m: f64,
    pub voxel_pitch_m: f64,
    pub sim_timestep_s: f64,
    pub sim_steps: usize,
    pub sim_friction: f64,
    pub sim_object_mass_kg: f64,
    pub sim_gravity_m_s2: [f64; 3],
    pub sim_success_threshold_cm: f64,
    /// The strict protocol: time step (s), steps, friction, object mass (kg), gravity
    /// magnitude (m/s², along each of ±x, ±y, ±z in turn), success threshold (cm).
    #[serde(default)]
    pub strict_timestep_s: f64,
    #[serde(default)]
    pub strict_steps: usize,
    #[serde(default)]
    pub strict_friction: f64,
    #[serde(default)]
    pub strict_object_mass_kg: f64,
    #[serde(default)]
    pub strict_gravity_m_s2: f64,
    #[serde(default)]
    pub strict_success_threshold_cm: f64,
    /// Grasps per dataset simulated under the strict protocol (all when there are fewer),
    /// drawn with `strict_seed`.
    #[serde(default)]
    pub strict_sample: usize,
    #[serde(default)]
    pub strict_seed: u64,
    /// ε: friction coefficient of the cone, its edges, and the contact band (m).
    #[serde(default)]
    pub quality_friction: f64,
    #[serde(default)]
    pub quality_cone_edges: usize,
    #[serde(default)]
    pub quality_contact_band_m: f64,
    /// Figure → (op, threshold) of the flags.
    pub thresholds: BTreeMap<String, (String, f64)>,
    pub hand_model: String,
}

/// One figure of two builds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FigureDelta {
    pub this_mean: f64,
    pub other_mean: f64,
    pub this_p95: f64,
    pub other_p95: f64,
    /// Whether lower is better for this figure.
    pub lower_is_better: bool,
    /// `better`, `worse` or `same` (mean).
    pub verdict: String,
}

/// One episode that differs between the builds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeChange {
    pub id: String,
    /// `changed`, `added` (only here) or `removed` (only in the other build).
    pub change: String,
    /// Figure → this − other (first grasp).
    pub deltas: BTreeMap<String, f64>,
    /// `better`, `worse`, `mixed` or `same`.
    pub verdict: String,
}

/// `--against`: this build against another.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaComparison {
    pub other: String,
    pub figures: BTreeMap<String, FigureDelta>,
    pub episodes: Vec<EpisodeChange>,
}

/// A `--fail-on` gate and its outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GateResult {
    pub gate: String,
    pub value: f64,
    pub failed: bool,
}

/// `report.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct QaReport {
    pub schema_version: String,
    pub hoiprior_version: String,
    pub dataset: String,
    pub settings: QaSettings,
    pub summary: QaSummary,
    /// Figure → statistics over grasps (`tracking_confidence`, `grasps_per_episode`: episodes).
    pub figures: BTreeMap<String, FigureStats>,
    pub episodes: Vec<QaEpisode>,
    /// Flagged episode ids, worst first.
    pub flagged: Vec<String>,
    pub comparison: Option<QaComparison>,
    pub gates: Vec<GateResult>,
}
