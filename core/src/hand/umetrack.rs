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
use crate::hand::skeleton::{Dof, Joint, Skeleton, SkinnedPoint};
use crate::hand::{HandModel, HandPose, KeypointDef, PosePrior, SkinnedHand, geometric_fingerpads};
use hoiprior_schemas::Side;
use nalgebra::{DVector, Isometry3, Unit, Vector3};
use serde::Deserialize;
use std::collections::BTreeMap;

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

/// A UmeTrack hand, in metres: the parsed file plus the left and right [`SkinnedHand`]s built on
/// the generic skeleton (joint 0 the wrist, then 20 hinge joints, 4 per digit).
#[derive(Debug, Clone)]
pub struct UmeTrackHand {
    /// Joint limits (radians) per joint, when the file has them.
    pub joint_limits: Option<Vec<[f64; 2]>>,
    /// Mesh vertices (metres, rest pose, left hand) and triangles.
    pub mesh_vertices: Vec<[f64; 3]>,
    pub mesh_triangles: Vec<[u32; 3]>,
    left: SkinnedHand,
    right: SkinnedHand,
}

fn bad(field: &str, reason: impl Into<String>) -> CoreError {
    CoreError::HandModel { field: field.to_string(), reason: reason.into() }
}

/// UmeTrack skinning frame → engine joint (frames 0 and 1 are the root and the wrist).
fn frame_joint(f: usize) -> usize {
    if f < 2 { 0 } else { 1 + 4 * ((f - 2) / 3) + (f - 2) % 3 + 1 }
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
        let rest: Vec<Vector3<f64>> = raw.joint_rest_positions.iter().map(|p| Vector3::from(*p) * scale).collect();
        let mut joints = vec![Joint { name: "wrist".into(), parent: None, pivot: Vector3::zeros(), dof: Dof::Fixed }];
        for (i, a) in raw.joint_rotation_axes.iter().enumerate().take(20) {
            let axis =
                Unit::try_new(Vector3::from(*a), 1e-9).ok_or_else(|| bad("joint_rotation_axes", format!("joint {i} has a zero axis")))?;
            let parent = if i % 4 == 0 { 0 } else { i };
            joints.push(Joint { name: format!("joint{i}"), parent: Some(parent), pivot: rest[i], dof: Dof::Hinge(axis) });
        }
        let sparse = |w: &[f64], idx: &[f64], field: &str| -> Result<Weights, CoreError> {
            let mut out: Weights = Vec::new();
            for (w, i) in w.iter().zip(idx).filter(|(w, _)| **w != 0.0) {
                let i = *i as usize;
                if i >= NUM_FRAMES {
                    return Err(bad(field, format!("bone index {i} ≥ {NUM_FRAMES}")));
                }
                let j = frame_joint(i);
                match out.iter_mut().find(|(jj, _)| *jj == j) {
                    Some((_, ww)) => *ww += w,
                    None => out.push((j, *w)),
                }
            }
            Ok(out)
        };
        let mut landmarks = Vec::new();
        for k in 0..NUM_LANDMARKS {
            let w = sparse(&raw.landmark_rest_bone_weights[k], &raw.landmark_rest_bone_indices[k], "landmark_rest_bone_indices")?;
            landmarks.push(SkinnedPoint { rest: Vector3::from(raw.landmark_rest_positions[k]) * scale, weights: w });
        }
        let keypoints: Vec<KeypointDef> = OURS_FROM_UMETRACK
            .iter()
            .map(|src| match src {
                Some(l) => KeypointDef::Point(landmarks[*l].clone()),
                // Thumb CMC: rest position of joint 1 carried by the wrist and joint 0.
                None => KeypointDef::Point(SkinnedPoint::rigid(rest[1], 1)),
            })
            .collect();
        let mesh_vertices: Vec<[f64; 3]> = raw.mesh_vertices.unwrap_or_default().iter().map(|v| v.map(|c| c * scale)).collect();
        let mesh_triangles: Vec<[u32; 3]> = raw.mesh_triangles.unwrap_or_default().iter().map(|t| t.map(|i| i as u32)).collect();
        let dense = raw.dense_bone_weights.unwrap_or_default();
        if !mesh_vertices.is_empty() && dense.len() != mesh_vertices.len() {
            return Err(bad("dense_bone_weights", format!("{} rows for {} vertices", dense.len(), mesh_vertices.len())));
        }
        let mut vertex_weights = Vec::with_capacity(dense.len());
        for row in &dense {
            let idx: Vec<f64> = (0..row.len()).map(|i| i as f64).collect();
            vertex_weights.push(sparse(row, &idx, "dense_bone_weights")?);
        }
        let limits: Vec<[f64; 2]> = match &raw.joint_limits {
            Some(l) if l.len() >= 20 => l[..20].to_vec(),
            _ => vec![[-std::f64::consts::PI, std::f64::consts::PI]; 20],
        };
        let mean: Vec<f64> = limits.iter().map(|[lo, hi]| 0.0f64.clamp(*lo, *hi)).collect();
        let sigma: Vec<f64> = limits.iter().map(|[lo, hi]| ((hi - lo) / 4.0).max(0.05)).collect();
        let mut left = SkinnedHand {
            name: "umetrack".into(),
            side: Side::Left,
            skeleton: Skeleton::new(joints).map_err(|e| bad("joint_parent", e))?,
            keypoints,
            rest_vertices: mesh_vertices.iter().map(|v| Vector3::from(*v)).collect(),
            vertex_weights,
            faces: mesh_triangles.clone(),
            limits,
            prior: PosePrior::diagonal(DVector::from_vec(mean), &sigma),
            fingerpads: BTreeMap::new(),
            pose_blend: None,
            basis: None,
            prior_cache: Default::default(),
            columns_cache: Default::default(),
        };
        left.fingerpads = geometric_fingerpads(&left);
        let right = mirrored_x(&left);
        Ok(UmeTrackHand { joint_limits: raw.joint_limits, mesh_vertices, mesh_triangles, left, right })
    }

    /// The model as a [`SkinnedHand`] for one side (articulation: 20 joint angles).
    pub fn hand(&self, side: Side) -> &SkinnedHand {
        match side {
            Side::Left => &self.left,
            Side::Right => &self.right,
        }
    }

    fn pose(joint_angles: &[f64], world_from_wrist: &Isometry3<f64>) -> HandPose {
        HandPose {
            global: world_from_wrist.rotation.scaled_axis(),
            translation: world_from_wrist.translation.vector,
            articulation: joint_angles[..20].to_vec(),
        }
    }

    /// The 21 keypoints (our order, metres) for joint angles (≥ 20; UmeTrack's last two wrist
    /// angles are not used by its skinning) and `T_world_from_wrist`.
    pub fn keypoints(&self, joint_angles: &[f64], world_from_wrist: &Isometry3<f64>, right: bool) -> Result<[[f64; 3]; 21], CoreError> {
        if joint_angles.len() < 20 {
            return Err(bad("joint_angles", format!("expected ≥ 20 angles, got {}", joint_angles.len())));
        }
        let side = if right { Side::Right } else { Side::Left };
        let k = self.hand(side).keypoints(&Self::pose(joint_angles, world_from_wrist));
        Ok(k.map(|p| [p.x, p.y, p.z]))
    }

    /// Posed mesh vertices (metres, world) by linear blend skinning.
    pub fn vertices(&self, joint_angles: &[f64], world_from_wrist: &Isometry3<f64>, right: bool) -> Result<Vec<[f64; 3]>, CoreError> {
        if joint_angles.len() < 20 {
            return Err(bad("joint_angles", format!("expected ≥ 20 angles, got {}", joint_angles.len())));
        }
        let side = if right { Side::Right } else { Side::Left };
        Ok(self.hand(side).vertices(&Self::pose(joint_angles, world_from_wrist)).iter().map(|p| [p.x, p.y, p.z]).collect())
    }
}

/// Mirror a left UmeTrack hand into a right one (x ↦ −x, as the HOT3D toolkit negates the wrist
/// transform's x axis). Hinge axes transform as `a ↦ det(S)·S·a = (a_x, −a_y, −a_z)`, so the same
/// joint angles pose both hands.
fn mirrored_x(left: &SkinnedHand) -> SkinnedHand {
    let mut h = left.clone();
    h.invalidate_caches();
    h.side = Side::Right;
    let s = |v: &Vector3<f64>| Vector3::new(-v.x, v.y, v.z);
    let mut joints = h.skeleton.joints.clone();
    for j in &mut joints {
        j.pivot = s(&j.pivot);
        if let Dof::Hinge(a) = &j.dof {
            j.dof = Dof::Hinge(Unit::new_normalize(Vector3::new(a.x, -a.y, -a.z)));
        }
    }
    h.skeleton = Skeleton::new(joints).expect("mirrored skeleton");
    for v in &mut h.rest_vertices {
        *v = s(v);
    }
    for k in &mut h.keypoints {
        if let KeypointDef::Point(p) = k {
            p.rest = s(&p.rest);
        }
    }
    for f in &mut h.faces {
        f.swap(1, 2);
    }
    h.fingerpads = geometric_fingerpads(&h);
    h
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
    fn jacobians_match_finite_differences_both_sides() {
        let Some(h) = generic() else { return };
        for side in Side::BOTH {
            let hand = h.hand(side);
            let art: Vec<f64> = (0..20).map(|i| 0.1 + 0.05 * (i % 5) as f64).collect();
            let pose = HandPose { global: Vector3::new(0.4, -1.1, 2.0), translation: Vector3::new(0.1, 0.2, 0.8), articulation: art };
            let ids: Vec<u32> = (0..788).step_by(41).collect();
            let (ek, ev) = crate::hand::max_jacobian_error(hand, &pose, &ids);
            assert!(ek < 1e-7 && ev < 1e-7, "{side:?}: {ek} {ev}");
            for name in crate::hand::FINGERPADS {
                assert!(!hand.fingerpads[name].is_empty(), "{side:?} {name}");
            }
        }
    }

    #[test]
    fn malformed_model_is_an_error() {
        assert!(matches!(UmeTrackHand::from_json(b"{\"joint_rotation_axes\": []}"), Err(CoreError::HandModel { .. })));
    }
}
