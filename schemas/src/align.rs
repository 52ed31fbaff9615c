//! Output records of the `align` stage (`hoi align PATH --object DIR`, `summary.json`).
//!
//! Units follow `../shared/DESIGN.md` §7 and are named in every field: penetration in cm,
//! interpenetration volume in cm³ (voxel pitch stated in [`AlignReport::voxel_pitch_m`]),
//! offsets in metres.

use crate::stage::StageWarning;
use crate::{Pose, Side};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Hand–object metrics of one grasp (one hand, one object, one frame).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GraspMetrics {
    /// Deepest hand vertex inside the object (cm; 0 without penetration).
    pub penetration_depth_cm: f64,
    /// Voxel centres inside both hand and object × pitch³ (cm³).
    pub intersection_volume_cm3: f64,
    /// Share of the hand's vertices within the contact threshold of the object surface.
    pub contact_ratio: f64,
    /// Fingerpads (`thumb`, `index`, `middle`, `ring`, `little`, `palm`) within the contact
    /// threshold.
    pub fingerpads_in_contact: Vec<String>,
    /// Per fingerpad: signed distance of its closest vertex to the object (cm; negative inside).
    pub fingerpad_distance_cm: BTreeMap<String, f64>,
}

/// One aligned grasp.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AlignedGrasp {
    pub hand: Side,
    pub frame: usize,
    pub timestamp_ns: i64,
    /// Object uid (from `lift` or the catalog).
    pub object: String,
    /// Metrics of the IK fit against the object as given.
    pub before: GraspMetrics,
    /// Metrics after alignment.
    pub after: GraspMetrics,
    /// Translation added to the object's position (world, m).
    pub object_offset_m: [f64; 3],
    /// Corrected `T_world_from_object`.
    #[serde(rename = "T_world_from_object")]
    pub world_from_object: Pose,
    /// The aligned hand pose: global rotation vector (rad), wrist translation (m, world) and
    /// the model's articulation parameters.
    pub hand_global: [f64; 3],
    pub hand_translation: [f64; 3],
    pub hand_articulation: Vec<f64>,
    /// Tracked frames averaged into the IK targets (the grasp frame and the held frames after
    /// it that fit it rigidly; 1: the grasp frame alone; reports before align 1.1.0 lack it).
    #[serde(default = "one")]
    pub ik_frames: usize,
    /// Whether the grasp already held as given (fingerpads in contact, shallow penetration)
    /// and was polished from there, without the offset search (reports before align 1.2.0
    /// lack it).
    #[serde(default)]
    pub polished: bool,
    /// Fingerpads the solver attracted to the surface (chosen from the fit, not all five).
    pub attracted: Vec<String>,
    /// Solver iterations summed over restarts, the restart kept and whether it converged.
    pub iterations: usize,
    pub restart: usize,
    pub converged: bool,
    /// Cost before and after (the solver's objective, dimensionless).
    pub cost_before: f64,
    pub cost_after: f64,
    /// RMS of the attracted fingerpads' surface distances after alignment (m).
    pub contact_residual_m: f64,
    /// Mean keypoint displacement from the IK fit (m).
    pub keypoint_change_m: f64,
    /// Whether alignment was possible (false: the hand is too far from the object to touch
    /// it; reported, the grasp left as it was).
    pub aligned: bool,
}

/// `summary.json` of `hoi align`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct AlignReport {
    pub schema_version: String,
    pub episode: String,
    pub stage_version: String,
    pub run_key: String,
    pub hand_model: String,
    /// Contact threshold (m) and voxel pitch (m) of the metrics.
    pub contact_threshold_m: f64,
    pub voxel_pitch_m: f64,
    pub grasps: Vec<AlignedGrasp>,
    pub warnings: Vec<StageWarning>,
}

fn one() -> usize {
    1
}
