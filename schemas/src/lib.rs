//! # hoiprior-schemas
//!
//! Every record type of hoiprior, defined once, as serde types with a [`SCHEMA_VERSION`].
//!
//! * Inputs: none (this crate only defines types).
//! * Outputs: the episode model ([`Episode`] and its parts), the per-message records written to
//!   MCAP channels ([`HandFrame`], [`CameraFrame`], and the Foxglove well-known records in
//!   [`foxglove`]), and [`channel_schemas`], which generates the JSON Schema of every MCAP
//!   channel (`schemas/generated/*.json`, checked current in CI by the `gen-schemas --check` bin).
//! * Does not: read or write files, convert frames or validate values (see `hoiprior-datasets`).
//!
//! Conventions (`docs/guide/conventions.md`): metres, seconds, radians; timestamps are integer nanoseconds;
//! world frame right-handed, z up; poses are `T_world_from_x` as translation + unit quaternion
//! `wxyz`; 21 hand keypoints in the landmark order of [`KEYPOINT_NAMES`].

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub mod align;
pub mod foxglove;
pub mod lift;
pub mod prior;
pub mod qa;
pub mod stage;
pub mod transitions;

/// Version of every record in this crate. Bump the minor version for additive changes, the
/// major version when an old reader would misread new data.
pub const SCHEMA_VERSION: &str = "1.6.0";

/// Number of hand keypoints in the common landmark order.
pub const NUM_KEYPOINTS: usize = 21;

/// The 21 keypoints: 0 wrist; 1–4 thumb (CMC, MCP, IP, tip); 5–8 index, 9–12 middle,
/// 13–16 ring, 17–20 little (MCP, PIP, DIP, tip).
pub const KEYPOINT_NAMES: [&str; NUM_KEYPOINTS] = [
    "wrist",
    "thumb_cmc",
    "thumb_mcp",
    "thumb_ip",
    "thumb_tip",
    "index_mcp",
    "index_pip",
    "index_dip",
    "index_tip",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "middle_tip",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "ring_tip",
    "little_mcp",
    "little_pip",
    "little_dip",
    "little_tip",
];

/// Parent of each keypoint in the landmark tree (wrist is its own root: `usize::MAX`).
pub const KEYPOINT_PARENTS: [usize; NUM_KEYPOINTS] = [usize::MAX, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 11, 0, 13, 14, 15, 0, 17, 18, 19];

/// MCAP topic names of the canonical recording, one place for writer, reader and docs.
pub mod topics {
    /// Left hand track, one [`crate::HandFrame`] per frame.
    pub const HAND_LEFT: &str = "/hands/left";
    /// Right hand track, one [`crate::HandFrame`] per frame.
    pub const HAND_RIGHT: &str = "/hands/right";
    /// `foxglove.FrameTransform`: `world` → `camera/<id>` and `world` → `object/<uid>`.
    pub const TF: &str = "/tf";
    /// [`crate::CameraFrame`]: per-frame image and depth references.
    pub const CAMERA_FRAMES: &str = "/camera/frames";
    /// `foxglove.CameraCalibration`, once per camera at the start.
    pub const CAMERA_CALIBRATION: &str = "/camera/calibration";
    /// `foxglove.CompressedImage` (PNG), embedded RGB images (when the source has pixels).
    pub const CAMERA_IMAGE: &str = "/camera/image";
    /// `foxglove.CompressedImage` (16-bit PNG, millimetres; 0 = no hit), embedded metric depth.
    pub const CAMERA_DEPTH: &str = "/camera/depth";
    /// `foxglove.CompressedImage` (8-bit PNG): instance ids (0 background, 1 table, 10 + i object
    /// i, 100 left hand, 101 right hand).
    pub const CAMERA_MASK: &str = "/camera/mask";
    /// `foxglove.SceneUpdate` with the object meshes, once at the start (for viewing).
    pub const SCENE: &str = "/scene";
    /// Name of the MCAP metadata record holding the [`crate::EpisodeMeta`] JSON.
    pub const META_RECORD: &str = "hoiprior.episode";
    /// Prefix of mesh attachments: `mesh/<uid>.<ext>`.
    pub const MESH_ATTACHMENT_PREFIX: &str = "mesh/";
}

/// Hand side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Side {
    Left,
    Right,
}

impl Side {
    /// Both sides, left first (the order used in every file).
    pub const BOTH: [Side; 2] = [Side::Left, Side::Right];
    /// `"left"` or `"right"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Side::Left => "left",
            Side::Right => "right",
        }
    }
}

/// A rigid transform `T_a_from_b`: translation (metres) and unit quaternion (w, x, y, z).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    pub translation: [f64; 3],
    pub rotation_wxyz: [f64; 4],
}

impl Pose {
    /// The identity transform.
    pub const IDENTITY: Pose = Pose { translation: [0.0; 3], rotation_wxyz: [1.0, 0.0, 0.0, 0.0] };
}

/// Where an episode came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum SourceKind {
    /// EgoDex `task/N.hdf5` (+ `N.mp4`).
    Egodex,
    /// A HOT3D clip folder (Quest 3 or Aria layout).
    Hot3d,
    /// A GRAB sequence `.npz`.
    Grab,
    /// Our canonical MCAP recording.
    Mcap,
    /// Rendered by `hoi synth`.
    Synthetic,
}

impl SourceKind {
    pub fn as_str(self) -> &'static str {
        match self {
            SourceKind::Egodex => "egodex",
            SourceKind::Hot3d => "hot3d",
            SourceKind::Grab => "grab",
            SourceKind::Mcap => "mcap",
            SourceKind::Synthetic => "synthetic",
        }
    }
}

/// The source's own world frame and how it was converted into ours (z up, metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SourceFrame {
    /// Name of the source frame, e.g. `arkit_world_y_up`.
    pub name: String,
    /// Up axis of the source world: `+y`, `+z`, ...
    pub up_axis: String,
    /// Length unit of the source (`m` or `mm`).
    pub units: String,
    /// `T_world_from_source`: applied to every source pose and point.
    pub world_from_source: Pose,
    /// Free-text note on how the frame was determined.
    pub note: String,
}

/// Camera projection model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum CameraModelKind {
    /// OpenCV pinhole; `distortion` is OpenCV's (k1, k2, p1, p2[, k3...]) or empty.
    Pinhole,
    /// Meta FISHEYE624 (Quest 3 / HOT3D): `distortion` = 6 radial, 2 tangential, 4 thin prism.
    Fisheye624,
    /// Aria `FisheyeRadTanThinPrism` (single focal): same distortion layout as FISHEYE624.
    FisheyeRadTanThinPrism,
}

/// Intrinsic calibration of one camera (OpenCV axes: x right, y down, z forward).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraCalibration {
    /// Camera id, e.g. `rgb`, `1201-1`.
    pub id: String,
    /// Human label from the source (`camera-rgb`, `camera-slam-left`).
    pub label: String,
    pub model: CameraModelKind,
    pub width: u32,
    pub height: u32,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Distortion coefficients in the layout of `model`.
    pub distortion: Vec<f64>,
    /// `T_device_from_camera` where the source has a device (headset) frame.
    pub device_from_camera: Option<Pose>,
}

/// Reference to a mesh: an MCAP attachment or a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct MeshRef {
    /// Where the mesh lives: `attachment:mesh/<uid>.glb` inside the recording, or a file path.
    pub uri: String,
    /// `glb`, `ply` or `obj`.
    pub format: String,
    /// Unit of the mesh coordinates (`m`).
    pub units: String,
    pub vertices: u64,
    pub triangles: u64,
    /// Axis-aligned bounding box in the object frame, metres.
    pub bbox_min: [f64; 3],
    pub bbox_max: [f64; 3],
    /// Whether every edge is shared by exactly two triangles (after merging duplicate vertices).
    pub watertight: bool,
    /// SHA-256 of the mesh bytes as stored.
    pub sha256: String,
}

/// An object of the episode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectInfo {
    /// Source id (HOT3D `object_uid`, GRAB object name, ...).
    pub uid: String,
    /// Human name (`mouse`, `mug`).
    pub name: String,
    /// The mesh, when the source has one.
    pub mesh: Option<MeshRef>,
    /// Why there is no mesh, when there is none.
    pub mesh_missing_reason: Option<String>,
}

/// Episode-level metadata, stored once per recording.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct EpisodeMeta {
    pub schema_version: String,
    /// Stable id, e.g. `egodex/basic_pick_place/3` or `hot3d/P0002_273c2819`.
    pub id: String,
    pub source: SourceKind,
    /// Path of the source file or folder as given.
    pub source_path: String,
    pub source_frame: SourceFrame,
    /// Nominal frame rate (Hz); timestamps are authoritative.
    pub fps: f64,
    /// Language instruction (EgoDex `llm_description`), when the source has one.
    pub instruction: Option<String>,
    /// Other source annotations, sorted by key (EgoDex `llm_verbs`, `task`, ...).
    pub annotations: BTreeMap<String, String>,
    pub cameras: Vec<CameraCalibration>,
    pub objects: Vec<ObjectInfo>,
    /// Hand model that produced the keypoints (`egodex_arkit`, `umetrack`, `mano_needed`, ...).
    pub hand_source: String,
    /// Warnings found while reading the source.
    pub warnings: Vec<String>,
}

/// Source-specific hand parameters kept next to the keypoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "model", rename_all = "snake_case")]
pub enum HandParams {
    /// UmeTrack: 22 one-axis joint angles (radians).
    Umetrack { joint_angles: Vec<f64> },
    /// MANO: pose coefficients (PCA or axis-angle, as the source stores them) and shape.
    Mano { pose: Vec<f64>, betas: Vec<f64>, pca: bool },
}

/// One hand at one frame. MCAP message on `/hands/left` and `/hands/right`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HandFrame {
    pub timestamp_ns: i64,
    pub side: Side,
    /// 21 keypoints in world coordinates (metres); `null` where the source has none.
    pub keypoints: Vec<Option<[f64; 3]>>,
    /// Per-keypoint confidence in [0, 1]; 0 where the keypoint is missing.
    pub confidence: Vec<f32>,
    /// Per-keypoint world orientation (wxyz) where the source has joint frames (EgoDex).
    pub joint_rotations_wxyz: Option<Vec<[f64; 4]>>,
    /// `T_world_from_wrist` where the source has it.
    pub wrist: Option<Pose>,
    /// Source hand-model parameters (UmeTrack angles, MANO pose) where present.
    pub params: Option<HandParams>,
}

impl HandFrame {
    /// A frame where the hand was not tracked.
    pub fn missing(timestamp_ns: i64, side: Side) -> Self {
        HandFrame {
            timestamp_ns,
            side,
            keypoints: vec![None; NUM_KEYPOINTS],
            confidence: vec![0.0; NUM_KEYPOINTS],
            joint_rotations_wxyz: None,
            wrist: None,
            params: None,
        }
    }

    /// Whether at least one keypoint is present.
    pub fn is_valid(&self) -> bool {
        self.keypoints.iter().any(Option::is_some)
    }
}

/// Where the pixels of one frame are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum FrameRef {
    /// Frame `frame_index` of a video file (path relative to the recording or absolute).
    Video { path: String, frame_index: u64 },
    /// A message in this recording (`/camera/image`, `/camera/depth`) at `log_time_ns`.
    Channel { topic: String, log_time_ns: i64 },
    /// An image file.
    File { path: String },
}

/// One camera frame: image and depth references. Poses travel on `/tf`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraFrame {
    pub timestamp_ns: i64,
    pub camera_id: String,
    pub image: Option<FrameRef>,
    pub depth: Option<FrameRef>,
}

/// An episode in memory: metadata plus frame-aligned tracks. Every `Vec` indexed by frame has
/// `timestamps_ns.len()` entries.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Episode {
    pub meta: EpisodeMeta,
    /// Strictly increasing frame timestamps (ns).
    pub timestamps_ns: Vec<i64>,
    pub left: Vec<HandFrame>,
    pub right: Vec<HandFrame>,
    /// `T_world_from_camera` of the primary camera (`meta.cameras[0]`) per frame.
    pub camera_poses: Vec<Option<Pose>>,
    /// Image/depth references of the primary camera per frame.
    pub camera_frames: Vec<Option<CameraFrame>>,
    /// `T_world_from_object` per object uid per frame, sorted by uid.
    pub object_poses: BTreeMap<String, Vec<Option<Pose>>>,
}

impl Episode {
    /// Number of frames.
    pub fn len(&self) -> usize {
        self.timestamps_ns.len()
    }
    /// Whether the episode has no frames.
    pub fn is_empty(&self) -> bool {
        self.timestamps_ns.is_empty()
    }
    /// The track of one hand.
    pub fn hand(&self, side: Side) -> &[HandFrame] {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }
    /// Number of frames in which `side` has at least one keypoint.
    pub fn valid_frames(&self, side: Side) -> usize {
        self.hand(side).iter().filter(|f| f.is_valid()).count()
    }
    /// Duration from first to last timestamp in seconds.
    pub fn duration_s(&self) -> f64 {
        match (self.timestamps_ns.first(), self.timestamps_ns.last()) {
            (Some(a), Some(b)) => (b - a) as f64 * 1e-9,
            _ => 0.0,
        }
    }
}

/// A generated JSON Schema of one MCAP channel or record.
#[derive(Debug, Clone)]
pub struct ChannelSchema {
    /// Schema name as written in MCAP (`hoiprior.HandFrame`, `foxglove.FrameTransform`).
    pub name: &'static str,
    /// File name under `schemas/generated/`.
    pub file: &'static str,
    /// The JSON Schema document.
    pub schema: serde_json::Value,
}

fn schema_of<T: JsonSchema>(name: &'static str, file: &'static str) -> ChannelSchema {
    let mut schema = serde_json::to_value(schemars::schema_for!(T)).expect("schema serializes");
    if let Some(obj) = schema.as_object_mut() {
        obj.insert(
            "$comment".into(),
            serde_json::Value::String(format!(
                "GENERATED by `cargo run -p hoiprior-schemas --bin gen-schemas` from hoiprior-schemas {SCHEMA_VERSION}; do not edit"
            )),
        );
        obj.insert("title".into(), serde_json::Value::String(name.to_string()));
    }
    ChannelSchema { name, file, schema }
}

/// JSON Schemas of every MCAP channel and record, sorted by name.
pub fn channel_schemas() -> Vec<ChannelSchema> {
    let mut v = vec![
        schema_of::<EpisodeMeta>("hoiprior.EpisodeMeta", "hoiprior.EpisodeMeta.json"),
        schema_of::<qa::QaReport>("hoiprior.QaReport", "hoiprior.QaReport.json"),
        schema_of::<HandFrame>("hoiprior.HandFrame", "hoiprior.HandFrame.json"),
        schema_of::<CameraFrame>("hoiprior.CameraFrame", "hoiprior.CameraFrame.json"),
        schema_of::<foxglove::FrameTransform>("foxglove.FrameTransform", "foxglove.FrameTransform.json"),
        schema_of::<foxglove::CameraCalibration>("foxglove.CameraCalibration", "foxglove.CameraCalibration.json"),
        schema_of::<foxglove::CompressedImage>("foxglove.CompressedImage", "foxglove.CompressedImage.json"),
        schema_of::<foxglove::RawImage>("foxglove.RawImage", "foxglove.RawImage.json"),
        schema_of::<foxglove::SceneUpdate>("foxglove.SceneUpdate", "foxglove.SceneUpdate.json"),
        schema_of::<InspectReport>("hoiprior.InspectReport", "hoiprior.InspectReport.json"),
        schema_of::<transitions::TransitionsReport>("hoiprior.TransitionsReport", "hoiprior.TransitionsReport.json"),
        schema_of::<lift::LiftReport>("hoiprior.LiftReport", "hoiprior.LiftReport.json"),
        schema_of::<align::AlignReport>("hoiprior.AlignReport", "hoiprior.AlignReport.json"),
        schema_of::<prior::PropagateReport>("hoiprior.PropagateReport", "hoiprior.PropagateReport.json"),
        schema_of::<prior::ManifestRow>("hoiprior.ManifestRow", "hoiprior.ManifestRow.json"),
        schema_of::<prior::PriorInfo>("hoiprior.PriorInfo", "hoiprior.PriorInfo.json"),
        schema_of::<prior::Provenance>("hoiprior.Provenance", "hoiprior.Provenance.json"),
    ];
    v.sort_by_key(|s| s.name);
    v
}

/// Look up the generated schema of `name`.
pub fn channel_schema(name: &str) -> Option<ChannelSchema> {
    channel_schemas().into_iter().find(|s| s.name == name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keypoint_tree_is_consistent() {
        for (i, &p) in KEYPOINT_PARENTS.iter().enumerate().skip(1) {
            assert!(p < i, "parent of {} must come first", KEYPOINT_NAMES[i]);
        }
        assert!(KEYPOINT_NAMES[4].ends_with("tip") && KEYPOINT_NAMES[20] == "little_tip");
    }

    #[test]
    fn hand_frame_round_trips_with_missing_keypoints() {
        let mut f = HandFrame::missing(5, Side::Right);
        f.keypoints[3] = Some([0.1, 0.2, 0.3]);
        let s = serde_json::to_string(&f).unwrap();
        assert!(s.contains("null"));
        let back: HandFrame = serde_json::from_str(&s).unwrap();
        assert_eq!(back, f);
        assert!(back.is_valid());
        assert!(!HandFrame::missing(0, Side::Left).is_valid());
    }

    #[test]
    fn schema_names_are_unique_and_titled() {
        let s = channel_schemas();
        let mut names: Vec<_> = s.iter().map(|c| c.name).collect();
        names.dedup();
        assert_eq!(names.len(), s.len());
        for c in &s {
            assert_eq!(c.schema["title"], c.name);
        }
    }

    #[test]
    fn hand_frame_schema_snapshot() {
        insta::assert_json_snapshot!(channel_schema("hoiprior.HandFrame").unwrap().schema);
    }
}

/// Per-hand counts in an [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct HandSummary {
    /// Frames with at least one keypoint.
    pub valid_frames: usize,
    /// Frames with all 21 keypoints.
    pub complete_frames: usize,
    /// Mean confidence over present keypoints.
    pub mean_confidence: Option<f64>,
}

/// Camera part of an [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraSummary {
    pub calibrations: Vec<CameraCalibration>,
    /// Frames with a `T_world_from_camera`.
    pub posed_frames: usize,
    /// Frames with an image reference.
    pub image_frames: usize,
}

/// Object part of an [`InspectReport`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ObjectSummary {
    pub uid: String,
    pub name: String,
    /// Frames with a `T_world_from_object`.
    pub posed_frames: usize,
    pub mesh: Option<MeshRef>,
    pub mesh_missing_reason: Option<String>,
}

/// What `hoi inspect --json` prints (and `hoiprior.inspect` returns).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct InspectReport {
    pub schema_version: String,
    pub id: String,
    /// `egodex`, `hot3d`, `grab`, `mcap` (for a recording: the original source is `origin`).
    pub source: SourceKind,
    /// Source the episode was converted from (equal to `source` for non-MCAP inputs).
    pub origin: SourceKind,
    pub path: String,
    pub frames: usize,
    pub fps: f64,
    pub duration_s: f64,
    pub start_time_ns: Option<i64>,
    pub source_frame: SourceFrame,
    pub instruction: Option<String>,
    pub hand_source: String,
    /// `left` and `right`.
    pub hands: BTreeMap<String, HandSummary>,
    pub camera: Option<CameraSummary>,
    pub objects: Vec<ObjectSummary>,
    pub warnings: Vec<String>,
}
