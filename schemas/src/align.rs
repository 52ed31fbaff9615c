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
    /// Whether the grasp holds, before (the IK fit on the object as given) and after
    /// alignment: its force-closure measure and both simulation verdicts (absent when the
    /// config turns the checks off, and in reports before align 1.3.0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check_before: Option<GraspCheck>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub check_after: Option<GraspCheck>,
}

/// Whether one grasp holds (the protocols are stated in [`CheckSettings`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GraspCheck {
    /// Ferrari–Canny ε of the contact wrenches (unit normal forces, torques over the object's
    /// torque length; 0: no force closure).
    pub epsilon: f64,
    /// Contacts ε was computed from (per hand part and cell, the deepest vertex in the band).
    pub contacts: usize,
    /// Deepest hand vertex inside the object (cm): the squeeze of a pressing pad.
    pub penetration_depth_cm: f64,
    /// The GraspTTA protocol (the row compared with papers): whether the object stays within
    /// the threshold, and its displacement (cm).
    pub grasptta_holds: bool,
    pub grasptta_displacement_cm: f64,
    /// The strict protocol (gravity along six directions, each held ≥ 1 s): whether the object
    /// stays within the threshold in all of them, and the largest displacement (cm). Absent
    /// when the config leaves it out (it costs about 40 GraspTTA simulations).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strict_holds: Option<bool>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub strict_max_displacement_cm: Option<f64>,
}

impl GraspCheck {
    /// Holds under the strict protocol where it was run, else under GraspTTA's.
    pub fn holds(&self) -> bool {
        self.strict_holds.unwrap_or(self.grasptta_holds)
    }
}

/// The protocols of [`GraspCheck`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CheckSettings {
    /// Friction coefficient of the cone ε is computed under, and its edges.
    pub epsilon_friction: f64,
    pub epsilon_cone_edges: usize,
    /// A hand vertex within this of the surface (or inside) is a contact (m).
    pub contact_band_m: f64,
    /// GraspTTA protocol: friction, steps of `timestep_s`, gravity −z.
    pub grasptta_friction: f64,
    pub grasptta_steps: usize,
    /// Strict protocol: friction, steps per direction (six directions).
    pub strict_friction: f64,
    pub strict_steps: usize,
    pub timestep_s: f64,
    /// Object mass (kg) and success threshold on the centre of mass's displacement (m), both
    /// protocols.
    pub object_mass_kg: f64,
    pub threshold_m: f64,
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
    /// The protocols of the grasps' checks (absent when the checks are off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub checks: Option<CheckSettings>,
    pub grasps: Vec<AlignedGrasp>,
    pub warnings: Vec<StageWarning>,
}

fn one() -> usize {
    1
}
