//! Records of stages `propagate` and `export`: the per-frame report of a propagated grasp, and
//! the prior dataset's metadata (`meta/info.json`), manifest rows (`manifest.jsonl`) and
//! provenance. The HDF5 arrays themselves are described by [`PRIOR_FIELDS`] (one table for the
//! writer, the readers, `info.json` and the README).

use crate::Side;
use crate::stage::StageWarning;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Phase of a frame in a propagated sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Before the grasp window: tracked hand, object static, no correction.
    Before = 0,
    /// The grasp window (approach up to the transition): the correction fades in.
    Approach = 1,
    /// From the transition until the release: the object rides with the hand.
    Manipulation = 2,
    /// After the release: object static where it was put down, the correction fades out.
    After = 3,
}

/// Metrics of one propagated frame (units in the names).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameMetrics {
    pub frame: usize,
    pub phase: Phase,
    pub penetration_depth_cm: f64,
    /// Share of hand vertices within the contact threshold of the object.
    pub contact_ratio: f64,
    pub fingerpads_in_contact: Vec<String>,
    /// The hand was pushed out of the object at this frame (penetration above the repair
    /// threshold after the correction).
    pub repaired: bool,
}

/// `summary.json` of `hoi propagate`, also kept inside the exported file (`provenance`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PropagateReport {
    pub schema_version: String,
    pub episode: String,
    pub stage_version: String,
    pub run_key: String,
    pub hand: Side,
    pub object: String,
    pub transition_frame: usize,
    /// Last frame the object rides with the hand is `release_frame - 1`.
    pub release_frame: usize,
    /// `detected` (fingertips leave their grip), `end` (held to the end of the episode).
    pub release_source: String,
    /// First frame of the grasp window (`transition_frame + 1 - window`, clipped at 0).
    pub window_start: usize,
    /// `hand` (object rides rigidly with the hand) or `source` (the source's object poses).
    pub object_motion: String,
    pub contact_threshold_m: f64,
    /// Frames pushed out of the object.
    pub repaired_frames: usize,
    /// Deepest penetration over the approach (grasp window before the transition), cm.
    pub max_approach_penetration_cm: f64,
    /// Deepest penetration over the manipulation phase, cm.
    pub max_manipulation_penetration_cm: f64,
    pub frames: Vec<FrameMetrics>,
    pub warnings: Vec<StageWarning>,
}

/// Version and run key of one stage that produced an exported grasp.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct StageProvenance {
    pub version: String,
    /// SHA-256 over stage, version, config and inputs (the incremental-reprocessing key).
    pub run_key: String,
}

/// Where an exported episode came from.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Provenance {
    pub source_path: String,
    /// SHA-256 of the source file (of `metadata.json` for a HOT3D folder).
    pub source_sha256: String,
    pub schema_version: String,
    /// hoiprior package version that wrote the file.
    pub hoiprior_version: String,
    /// Per stage name (`transitions`, `lift`, `align`, `propagate`, `export`).
    pub stages: BTreeMap<String, StageProvenance>,
}

/// Quality figures of one exported grasp (manifest and QA).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GraspQuality {
    pub hand: Side,
    pub object: String,
    pub transition_frame: usize,
    pub release_frame: usize,
    pub transition_penetration_cm: f64,
    pub transition_contact_ratio: f64,
    pub fingerpads_in_contact: Vec<String>,
    pub max_approach_penetration_cm: f64,
    pub max_manipulation_penetration_cm: f64,
    pub repaired_frames: usize,
    /// Norm of the object offset found by `align`, mm.
    pub align_offset_mm: f64,
    /// `align`'s metrics at the transition before and after alignment (schema 1.5).
    #[serde(default)]
    pub align_before: Option<crate::qa::QaMetrics>,
    #[serde(default)]
    pub align_after: Option<crate::qa::QaMetrics>,
}

/// One row of `manifest.jsonl` (one per episode, sorted by id).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ManifestRow {
    pub id: String,
    /// Path of the HDF5 file relative to the dataset root (`task/N.hdf5`).
    pub file: String,
    pub task: String,
    pub instruction: Option<String>,
    pub frames: usize,
    pub fps: f64,
    pub grasps: Vec<GraspQuality>,
    /// `train`, `val` or `test`, from the hash of the split group.
    pub split: String,
    /// What the split was drawn from: `task/object` of the first grasp.
    pub split_group: String,
}

/// One array of an exported grasp (`hoi/<side>/<part>/<name>`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FieldSpec {
    pub name: &'static str,
    /// `f32`, `u8` or `i64`.
    pub dtype: &'static str,
    /// Shape after the frame axis, for people (`""`: one number per frame; `A`: the hand
    /// model's articulation width; `P`: its fingerpad count).
    pub shape: &'static str,
    pub unit: &'static str,
    pub description: &'static str,
}

/// The per-frame arrays of an exported grasp, written for the full sequence (`full`, N frames)
/// and the grasp window (`grasp`, W frames ending at the transition).
pub const PRIOR_FIELDS: &[FieldSpec] = &[
    FieldSpec { name: "timestamps_ns", dtype: "i64", shape: "", unit: "ns", description: "frame timestamps" },
    FieldSpec {
        name: "phase",
        dtype: "u8",
        shape: "",
        unit: "",
        description: "0 before, 1 approach (grasp window), 2 manipulation, 3 after release",
    },
    FieldSpec {
        name: "valid",
        dtype: "u8",
        shape: "",
        unit: "",
        description: "1 for a real frame, 0 for padding (grasp window longer than the frames before the transition)",
    },
    FieldSpec {
        name: "root_translation",
        dtype: "f32",
        shape: "3",
        unit: "m",
        description: "wrist position minus the object position at the transition frame (world axes)",
    },
    FieldSpec {
        name: "global_orient_6d",
        dtype: "f32",
        shape: "6",
        unit: "",
        description: "wrist rotation in world, first two columns of the rotation matrix (r00 r10 r20 r01 r11 r21)",
    },
    FieldSpec { name: "global_orient", dtype: "f32", shape: "3", unit: "rad", description: "wrist rotation in world as a rotation vector" },
    FieldSpec {
        name: "pose",
        dtype: "f32",
        shape: "A",
        unit: "rad",
        description: "hand model articulation (width in meta/info.json hand.articulation; MANO: the model's pose space)",
    },
    FieldSpec {
        name: "keypoints",
        dtype: "f32",
        shape: "21×3",
        unit: "m",
        description: "the aligned hand's 21 keypoints in world (landmark order)",
    },
    FieldSpec {
        name: "joint_sdf_vectors",
        dtype: "f32",
        shape: "21×3",
        unit: "m",
        description: "per keypoint: keypoint minus its closest point on the posed object mesh",
    },
    FieldSpec {
        name: "joint_sdf",
        dtype: "f32",
        shape: "21",
        unit: "m",
        description: "per keypoint: signed distance to the object surface (negative inside)",
    },
    FieldSpec { name: "object_translation", dtype: "f32", shape: "3", unit: "m", description: "T_world_from_object translation" },
    FieldSpec { name: "object_rot_6d", dtype: "f32", shape: "6", unit: "", description: "T_world_from_object rotation, 6D" },
    FieldSpec {
        name: "fingerpad_contact",
        dtype: "u8",
        shape: "P",
        unit: "",
        description: "1 where the fingerpad is within the contact threshold (order in meta/info.json hand.fingerpads)",
    },
    FieldSpec {
        name: "fingerpad_distance",
        dtype: "f32",
        shape: "P",
        unit: "m",
        description: "signed distance of each fingerpad's closest vertex to the object",
    },
    FieldSpec { name: "penetration_cm", dtype: "f32", shape: "", unit: "cm", description: "deepest hand vertex inside the object" },
    FieldSpec {
        name: "contact_ratio",
        dtype: "f32",
        shape: "",
        unit: "",
        description: "share of hand vertices within the contact threshold",
    },
];

/// A field of [`PRIOR_FIELDS`] by name.
pub fn prior_field(name: &str) -> Option<&'static FieldSpec> {
    PRIOR_FIELDS.iter().find(|f| f.name == name)
}

/// One field as listed in `meta/info.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FieldInfo {
    pub name: String,
    pub dtype: String,
    /// Shape after the frame axis.
    pub shape: Vec<usize>,
    pub unit: String,
    pub description: String,
}

/// The hand model of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HandModelInfo {
    pub name: String,
    pub vertices: usize,
    pub faces: usize,
    /// Width of the `pose` field.
    pub articulation: usize,
    /// Order of `fingerpad_contact` and `fingerpad_distance`.
    pub fingerpads: Vec<String>,
}

/// The basis point set of the object encoding.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct BpsInfo {
    pub points: usize,
    /// Basis points are uniform in a ball of this radius around the object's bounding-box centre.
    pub radius_m: f64,
    pub seed: u64,
    /// The stored basis (float32 B×3, metres): also inside every file as `object/bps_basis`.
    pub file: String,
}

/// Split fractions; the rest is `test`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SplitInfo {
    pub train: f64,
    pub val: f64,
    /// What the split hash is drawn from.
    pub by: String,
    /// Objects held out as unseen (always `test`).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub test_objects: Vec<String>,
}

/// `meta/info.json` of a prior dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PriorInfo {
    /// `hoiprior-prior`.
    pub format: String,
    pub schema_version: String,
    pub hoiprior_version: String,
    pub hand: HandModelInfo,
    /// Grasp-window length (frames ending at the transition).
    pub window: usize,
    pub contact_threshold_m: f64,
    pub bps: BpsInfo,
    pub splits: SplitInfo,
    /// World frame and units of every array.
    pub conventions: String,
    pub fields: Vec<FieldInfo>,
}

/// `format` of [`PriorInfo`].
pub const PRIOR_FORMAT: &str = "hoiprior-prior";
