//! Output records of the `lift` stage (`hoi lift PATH --out DIR`, `summary.json`).

use crate::stage::StageWarning;
use crate::{Pose, Side};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// How the object's shape was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ShapeMethod {
    /// TSDF fusion of the masked depth, unseen side closed by revolving the observed profile
    /// about the fitted symmetry axis (mugs, bottles, cans, bowls, balls).
    TsdfRevolve,
    /// TSDF fusion, unseen space below observed surface (toward the support plane) filled: the
    /// shape prior for objects that are not rotationally symmetric.
    TsdfExtrude,
    /// TSDF fusion with free-space carving only (completion switched off).
    Tsdf,
    /// A catalog mesh registered to the observed points (ICP after a coarse global search).
    Catalog,
    /// A user-supplied mesh provider (`python:module:function`).
    Provider,
}

/// Quality figures of one lifted object.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LiftQuality {
    /// Frames whose depth was fused.
    pub views: usize,
    /// Valid depth pixels in the fused frames.
    pub depth_points: usize,
    /// Object pixels (mask) over all fused frames.
    pub object_points: usize,
    /// Fraction of the final surface within 3 mm of an observed (fused) point: how much of the
    /// shape was seen rather than completed.
    pub observed_fraction: f64,
    /// Mean distance of the observed points to the final surface (m).
    pub fit_residual_m: f64,
    /// Median distance of the observed surface to the fitted surface of revolution (m); `null`
    /// when no axis could be fitted.
    pub symmetry_residual_m: Option<f64>,
    /// Whether the object was judged rotationally symmetric.
    pub symmetric: bool,
    /// Of the object points seen in any fused frame, the fraction hidden at the transition
    /// behind something that is not the object (the hand): 0 = nothing hidden.
    pub hand_occlusion: f64,
    /// Ratio of fingertip depth (tracked hand, metric) to the measured depth at the fingertips'
    /// pixels in frames before the hand arrives (lower quartile: fingertips on the far side of
    /// the object read high): 1 when the depth scale agrees with the hand; `null` without
    /// anchors.
    pub anchor_scale: Option<f64>,
    pub watertight: bool,
    pub volume_m3: f64,
    /// Axis-aligned extent in the object frame (m).
    pub extent_m: [f64; 3],
}

/// One lifted object: the target of one grasp transition.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LiftObject {
    /// Which hand grasps it, at which transition frame.
    pub hand: Side,
    pub frame: usize,
    pub timestamp_ns: i64,
    /// Catalog uid when a catalog mesh was registered, else `object-<hand>-<frame>`.
    pub uid: String,
    /// Mesh file (object frame, metres), relative to the summary; filled by the writer.
    pub mesh: Option<String>,
    pub method: ShapeMethod,
    /// Which depth provider measured the fused frames (`channel`, `mvs`, `python:...`).
    pub depth_source: String,
    /// `T_world_from_object` at the transition (object frame: origin on the support plane
    /// under the object, z along the plane normal; catalog meshes keep their own frame).
    #[serde(rename = "T_world_from_object")]
    pub world_from_object: Pose,
    /// Support plane in the world: unit normal (up) and offset, `n·x + d = 0`.
    pub support_plane: [f64; 4],
    pub quality: LiftQuality,
    /// Frames fused.
    pub frames: Vec<usize>,
}

/// `summary.json` of `hoi lift`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LiftReport {
    pub schema_version: String,
    pub episode: String,
    pub stage_version: String,
    pub objects: Vec<LiftObject>,
    pub warnings: Vec<StageWarning>,
    /// SHA-256 of the stage name, version, config and inputs (incremental reprocessing key).
    pub run_key: String,
}
