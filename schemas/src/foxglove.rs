//! Foxglove well-known message types (JSON encoding), so a recording opens in Foxglove.
//!
//! Field names and meanings follow Foxglove's published schemas; in JSON encoding `bytes`
//! fields are base64 strings and times are `{sec, nsec}`.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// `foxglove.Time`-compatible timestamp.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    /// From integer nanoseconds (negative times clamp to zero: Foxglove times are unsigned).
    pub fn from_ns(ns: i64) -> Self {
        let ns = ns.max(0) as u64;
        Time { sec: (ns / 1_000_000_000) as u32, nsec: (ns % 1_000_000_000) as u32 }
    }
    /// To integer nanoseconds.
    pub fn to_ns(self) -> i64 {
        self.sec as i64 * 1_000_000_000 + self.nsec as i64
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// `foxglove.FrameTransform`: `T_parent_from_child`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FrameTransform {
    pub timestamp: Time,
    pub parent_frame_id: String,
    pub child_frame_id: String,
    pub translation: Vector3,
    pub rotation: Quaternion,
}

impl FrameTransform {
    /// Build from a [`crate::Pose`] `T_parent_from_child`.
    pub fn from_pose(timestamp_ns: i64, parent: &str, child: &str, pose: &crate::Pose) -> Self {
        let [w, x, y, z] = pose.rotation_wxyz;
        let [tx, ty, tz] = pose.translation;
        FrameTransform {
            timestamp: Time::from_ns(timestamp_ns),
            parent_frame_id: parent.to_string(),
            child_frame_id: child.to_string(),
            translation: Vector3 { x: tx, y: ty, z: tz },
            rotation: Quaternion { x, y, z, w },
        }
    }
    /// The transform as a [`crate::Pose`].
    pub fn pose(&self) -> crate::Pose {
        crate::Pose {
            translation: [self.translation.x, self.translation.y, self.translation.z],
            rotation_wxyz: [self.rotation.w, self.rotation.x, self.rotation.y, self.rotation.z],
        }
    }
}

/// `foxglove.CameraCalibration`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CameraCalibration {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    /// `plumb_bob`, `rational_polynomial` or `kannala_brandt` (Foxglove's names).
    pub distortion_model: String,
    #[serde(rename = "D")]
    pub d: Vec<f64>,
    #[serde(rename = "K")]
    pub k: [f64; 9],
    #[serde(rename = "R")]
    pub r: [f64; 9],
    #[serde(rename = "P")]
    pub p: [f64; 12],
}

/// `foxglove.CompressedImage` (`data` base64 in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct CompressedImage {
    pub timestamp: Time,
    pub frame_id: String,
    pub data: String,
    /// `jpeg` or `png`.
    pub format: String,
}

/// `foxglove.RawImage` (`data` base64 in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RawImage {
    pub timestamp: Time,
    pub frame_id: String,
    pub width: u32,
    pub height: u32,
    /// e.g. `32FC1` for metric depth in metres, `rgb8`.
    pub encoding: String,
    pub step: u32,
    pub data: String,
}

/// `foxglove.Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FoxPose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

/// `foxglove.Color`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Color {
    pub r: f64,
    pub g: f64,
    pub b: f64,
    pub a: f64,
}

/// `foxglove.ModelPrimitive`: a glTF model, embedded (`data`, base64) or by `url`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ModelPrimitive {
    pub pose: FoxPose,
    pub scale: Vector3,
    pub color: Color,
    pub override_color: bool,
    pub url: String,
    pub media_type: String,
    pub data: String,
}

/// `foxglove.SceneEntity` (only the model primitives are used by hoiprior).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneEntity {
    pub timestamp: Time,
    pub frame_id: String,
    pub id: String,
    pub frame_locked: bool,
    pub models: Vec<ModelPrimitive>,
}

/// `foxglove.SceneUpdate`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct SceneUpdate {
    pub entities: Vec<SceneEntity>,
}
