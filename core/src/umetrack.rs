//! The UmeTrack hand model (facebookresearch/UmeTrack JSON; HOT3D user profiles use the same
//! format, wrapped in `{"hand_model": ...}`) and its forward kinematics.
//!
//! The model is defined for a **left** hand in millimetres; we convert it to metres on load.
//! 22 one-axis joints: 4 per digit (thumb, index, middle, ring, little; joints 0–19) and two
//! wrist joints (20, 21) that the skinning does not use. Each joint rotates about its axis through
//! its rest position (both in the wrist frame). Skinning uses 17 frames: root, wrist, then three
//! frames per digit (after joints 2, 3 and 4 of that digit's chain).
//!
//! Landmarks come in UmeTrack's order (tips 0–4, wrist 5, thumb intermediate/distal 6–7,
//! proximal/intermediate/distal per finger 8–19, palm centre 20). [`UmeTrackHand::keypoints`]
//! maps them to our 21-keypoint order; UmeTrack has no thumb CMC landmark, so ours is the rest
//! position of thumb joint 1 carried by the wrist and thumb joint 0 (its pivot is fixed by its
//! own rotation). The palm centre is dropped.
//! For a right hand the wrist transform's x column is negated (the model is mirrored), as the
//! HOT3D toolkit does.

use crate::CoreError;
use nalgebra::{Isometry3, Matrix4, Point3, Rotation3, Unit, Vector3};
use serde::Deserialize;

const NUM_JOINTS: usize = 22;
const NUM_FRAMES: usize = 17;
const NUM_LANDMARKS: usize = 21;

/// Sparse skinning weights: (frame index, weight).
type Weights = Vec<(usize, f64)>;

/// Our keypoint index → UmeTrack landmark index (`None`: thumb CMC, computed from joint 1).
const OURS_FROM_UMETRACK: [Option<usize>; 21] = [
    Some(5),
    None,
    Some(6),
    Some(7),
    Some(0),
    Some(8),
    Some(9),
    Some(10),
    Some(1),
    Some(11),
    Some(12),
    Some(13),
    Some(2),
    Some(14),
    Some(15),
    Some(16),
    Some(3),
    Some(17),
    Some(18),
    Some(19),
    Some(4),
];

#[derive(Deserialize)]
struct RawModel {
    joint_rotation_axes: Vec<[f64; 3]>,
    joint_rest_positions: Vec<[f64; 3]>,
    joint_limits: Option<Vec<[f64; 2]>>,
    landmark_rest_positions: Vec<[f64; 3]>,
    landmark_rest_bone_weights: Vec<Vec<f64>>,
    landmark_rest_bone_indices: Vec<Vec<f64>>,
    mesh_vertices: Option<Vec<[f64; 3]>>,
    mesh_triangles: Option<Vec<[f64; 3]>>,
    dense_bone_weights: Option<Vec<Vec<f64>>>,
    hand_scale: Option<f64>,
}

/// A UmeTrack hand, in metres.
#[derive(Debug, Clone)]
pub struct UmeTrackHand {
    axes: Vec<Unit<Vector3<f64>>>,
    rest: Vec<Vector3<f64>>,
    /// Joint limits (radians) per joint, when the file has them.
    pub joint_limits: Option<Vec<[f64; 2]>>,
    /// Landmark rest positions and their skinning weights over the 17 frames.
    landmarks: Vec<(Vector3<f64>, Weights)>,
    /// Mesh vertices (metres, rest pose), triangles and dense skinning weights.
    pub mesh_vertices: Vec<[f64; 3]>,
    pub mesh_triangles: Vec<[u32; 3]>,
    dense_weights: Vec<Weights>,
}

fn bad(field: &str, reason: impl Into<String>) -> CoreError {
    CoreError::HandModel { field: field.to_string(), reason: reason.into() }
}

impl UmeTrackHand {
    /// Parse the JSON of a generic hand model or a HOT3D user profile (`{"hand_model": ...}`).
    pub fn from_json(bytes: &[u8]) -> Result<Self, CoreError> {
        let value: serde_json::Value = serde_json::from_slice(bytes).map_err(|e| bad("<root>", e.to_string()))?;
        let value = value.get("hand_model").cloned().unwrap_or(value);
        let raw: RawModel = serde_json::from_value(value).map_err(|e| bad("<root>", e.to_string()))?;
        let scale = raw.hand_scale.unwrap_or(1.0) * 1e-3; // millimetres → metres
        if raw.joint_rotation_axes.len() != NUM_JOINTS || raw.joint_rest_positions.len() != NUM_JOINTS {
            return Err(bad("joint_rotation_axes", format!("expected {NUM_JOINTS} joints, got {}", raw.joint_rotation_axes.len())));
        }
        if raw.landmark_rest_positions.len() != NUM_LANDMARKS
            || raw.landmark_rest_bone_weights.len() != NUM_LANDMARKS
            || raw.landmark_rest_bone_indices.len() != NUM_LANDMARKS
        {
            return Err(bad("landmark_rest_positions", format!("expected {NUM_LANDMARKS} landmarks")));
        }
        let mut axes = Vec::new();
        for (i, a) in raw.joint_rotation_axes.iter().enumerate() {
            axes.push(
                Unit::try_new(Vector3::from(*a), 1e-9).ok_or_else(|| bad("joint_rotation_axes", format!("joint {i} has a zero axis")))?,
            );
        }
        let rest = raw.joint_rest_positions.iter().map(|p| Vector3::from(*p) * scale).collect();
        let sparse = |w: &[f64], idx: &[f64], field: &str| -> Result<Vec<(usize, f64)>, CoreError> {
            w.iter()
                .zip(idx)
                .filter(|(w, _)| **w != 0.0)
                .map(|(w, i)| {
                    let i = *i as usize;
                    if i >= NUM_FRAMES { Err(bad(field, format!("bone index {i} ≥ {NUM_FRAMES}"))) } else { Ok((i, *w)) }
                })
                .collect()
        };
        let mut landmarks = Vec::new();
        for k in 0..NUM_LANDMARKS {
            let w = sparse(&raw.landmark_rest_bone_weights[k], &raw.landmark_rest_bone_indices[k], "landmark_rest_bone_indices")?;
            landmarks.push((Vector3::from(raw.landmark_rest_positions[k]) * scale, w));
        }
        let mesh_vertices: Vec<[f64; 3]> = raw.mesh_vertices.unwrap_or_default().iter().map(|v| v.map(|c| c * scale)).collect();
        let mesh_triangles: Vec<[u32; 3]> = raw.mesh_triangles.unwrap_or_default().iter().map(|t| t.map(|i| i as u32)).collect();
        let dense_weights: Vec<Vec<(usize, f64)>> = raw
            .dense_bone_weights
            .unwrap_or_default()
            .iter()
            .map(|row| row.iter().enumerate().filter(|(_, w)| **w != 0.0).map(|(i, w)| (i, *w)).collect())
            .collect();
        if !mesh_vertices.is_empty() && dense_weights.len() != mesh_vertices.len() {
            return Err(bad("dense_bone_weights", format!("{} rows for {} vertices", dense_weights.len(), mesh_vertices.len())));
        }
        Ok(UmeTrackHand { axes, rest, joint_limits: raw.joint_limits, landmarks, mesh_vertices, mesh_triangles, dense_weights })
    }

    /// The 17 skinning frames for `joint_angles` (≥ 20 values) and `T_world_from_wrist`.
    fn frames(&self, joint_angles: &[f64], world_from_wrist: &Matrix4<f64>) -> [Matrix4<f64>; NUM_FRAMES] {
        let local = |j: usize| -> Matrix4<f64> {
            let r = Rotation3::from_axis_angle(&self.axes[j], joint_angles[j]);
            let t = self.rest[j] - r * self.rest[j];
            Isometry3::from_parts(t.into(), r.into()).to_homogeneous()
        };
        let mut out = [*world_from_wrist; NUM_FRAMES];
        for digit in 0..5 {
            let mut m = *world_from_wrist;
            for k in 0..4 {
                m *= local(digit * 4 + k);
                if k >= 1 {
                    out[2 + digit * 3 + (k - 1)] = m;
                }
            }
        }
        out
    }

    /// `T_world_from_wrist` as a 4×4, mirrored for the right hand.
    fn wrist_matrix(world_from_wrist: &Isometry3<f64>, right: bool) -> Matrix4<f64> {
        let mut m = world_from_wrist.to_homogeneous();
        if right {
            for r in 0..4 {
                m[(r, 0)] = -m[(r, 0)];
            }
        }
        m
    }

    /// The 21 keypoints (our order, metres) for joint angles and `T_world_from_wrist`.
    pub fn keypoints(&self, joint_angles: &[f64], world_from_wrist: &Isometry3<f64>, right: bool) -> Result<[[f64; 3]; 21], CoreError> {
        if joint_angles.len() < 20 {
            return Err(bad("joint_angles", format!("expected ≥ 20 angles, got {}", joint_angles.len())));
        }
        let w = Self::wrist_matrix(world_from_wrist, right);
        let frames = self.frames(joint_angles, &w);
        let mut out = [[0.0; 3]; 21];
        for (ours, src) in OURS_FROM_UMETRACK.iter().enumerate() {
            let p = match src {
                Some(l) => {
                    let (pos, weights) = &self.landmarks[*l];
                    skin(&frames, pos, weights)
                }
                None => {
                    // Thumb CMC: rest position of joint 1 carried by the wrist and joint 0.
                    let r0 = Rotation3::from_axis_angle(&self.axes[0], joint_angles[0]);
                    let t0 = self.rest[0] - r0 * self.rest[0];
                    let local = Isometry3::from_parts(t0.into(), r0.into()).to_homogeneous();
                    (w * local).transform_point(&Point3::from(self.rest[1])).coords
                }
            };
            out[ours] = [p.x, p.y, p.z];
        }
        Ok(out)
    }

    /// Posed mesh vertices (metres, world) by linear blend skinning.
    pub fn vertices(&self, joint_angles: &[f64], world_from_wrist: &Isometry3<f64>, right: bool) -> Result<Vec<[f64; 3]>, CoreError> {
        if joint_angles.len() < 20 {
            return Err(bad("joint_angles", format!("expected ≥ 20 angles, got {}", joint_angles.len())));
        }
        let frames = self.frames(joint_angles, &Self::wrist_matrix(world_from_wrist, right));
        Ok(self
            .mesh_vertices
            .iter()
            .zip(&self.dense_weights)
            .map(|(v, w)| {
                let p = skin(&frames, &Vector3::from(*v), w);
                [p.x, p.y, p.z]
            })
            .collect())
    }
}

fn skin(frames: &[Matrix4<f64>; NUM_FRAMES], p: &Vector3<f64>, weights: &[(usize, f64)]) -> Vector3<f64> {
    let mut acc = Vector3::zeros();
    for &(i, w) in weights {
        acc += frames[i].transform_point(&Point3::from(*p)).coords * w;
    }
    acc
}

#[cfg(test)]
mod tests {
    use super::*;

    fn generic() -> Option<UmeTrackHand> {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/data/hands/umetrack_generic_hand_model.json");
        match std::fs::read(path) {
            Ok(b) => Some(UmeTrackHand::from_json(&b).unwrap()),
            Err(e) => {
                assert!(std::env::var_os("CI").is_none(), "{path}: shared fixture missing under CI: {e}");
                None
            }
        }
    }

    #[test]
    fn rest_pose_landmarks_match_file() {
        let Some(h) = generic() else { return };
        let k = h.keypoints(&[0.0; 22], &Isometry3::identity(), false).unwrap();
        // Wrist landmark is the origin of the wrist frame in the generic model.
        assert!(Vector3::from(k[0]).norm() < 1e-9);
        // Wrist → middle tip of an adult hand: 15–22 cm.
        let len = (Vector3::from(k[12]) - Vector3::from(k[0])).norm();
        assert!((0.15..0.22).contains(&len), "wrist-middle tip {len}");
        assert_eq!(h.mesh_vertices.len(), 788);
    }

    #[test]
    fn bending_keeps_bone_lengths_and_mirror_flips_x() {
        let Some(h) = generic() else { return };
        let rest = h.keypoints(&[0.0; 22], &Isometry3::identity(), false).unwrap();
        let bent = h.keypoints(&[0.6; 22], &Isometry3::identity(), false).unwrap();
        // Bone 1 (wrist → thumb CMC) is not a rigid bone: the CMC pivots about thumb joint 0.
        for (i, &p) in hoiprior_schemas::KEYPOINT_PARENTS.iter().enumerate().skip(2) {
            let a = (Vector3::from(rest[i]) - Vector3::from(rest[p])).norm();
            let b = (Vector3::from(bent[i]) - Vector3::from(bent[p])).norm();
            assert!((a - b).abs() < 1e-6, "bone {i}: {a} vs {b}");
        }
        let right = h.keypoints(&[0.0; 22], &Isometry3::identity(), true).unwrap();
        assert!((right[12][0] + rest[12][0]).abs() < 1e-12 && (right[12][1] - rest[12][1]).abs() < 1e-12);
    }

    #[test]
    fn malformed_model_is_an_error() {
        assert!(matches!(UmeTrackHand::from_json(b"{\"joint_rotation_axes\": []}"), Err(CoreError::HandModel { .. })));
    }
}
