//! Dense, frame-aligned arrays of an episode (what the Python API hands to numpy).
//! NaN marks missing values.

use crate::LoadedEpisode;
use hoiprior_core::frames::iso_from_pose;
use hoiprior_schemas::{NUM_KEYPOINTS, Pose, Side};

/// Arrays of one hand.
#[derive(Debug, Clone, PartialEq)]
pub struct HandArrays {
    /// N×21×3, metres, world frame; NaN where missing.
    pub keypoints: Vec<f64>,
    /// N×21; 0 where missing.
    pub confidence: Vec<f32>,
    /// N×4×4 `T_world_from_wrist`, row-major; NaN where missing.
    pub wrist: Vec<f64>,
}

/// Arrays of an episode.
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeArrays {
    pub frames: usize,
    pub timestamps_ns: Vec<i64>,
    pub left: HandArrays,
    pub right: HandArrays,
    /// N×4×4 `T_world_from_camera` of the primary camera; NaN where missing.
    pub camera_poses: Vec<f64>,
    /// Per object (sorted by uid): uid and N×4×4 `T_world_from_object`; NaN where missing.
    pub object_poses: Vec<(String, Vec<f64>)>,
}

fn push_pose(out: &mut Vec<f64>, p: Option<&Pose>) {
    match p {
        Some(p) => {
            let m = iso_from_pose(p).to_homogeneous();
            for r in 0..4 {
                for c in 0..4 {
                    out.push(m[(r, c)]);
                }
            }
        }
        None => out.extend([f64::NAN; 16]),
    }
}

/// Build the dense arrays.
pub fn episode_arrays(loaded: &LoadedEpisode) -> EpisodeArrays {
    let ep = &loaded.episode;
    let n = ep.len();
    let hand = |side: Side| {
        let mut h = HandArrays {
            keypoints: Vec::with_capacity(n * NUM_KEYPOINTS * 3),
            confidence: Vec::with_capacity(n * NUM_KEYPOINTS),
            wrist: Vec::with_capacity(n * 16),
        };
        for f in ep.hand(side) {
            for (k, c) in f.keypoints.iter().zip(&f.confidence) {
                h.keypoints.extend(k.unwrap_or([f64::NAN; 3]));
                h.confidence.push(if k.is_some() { *c } else { 0.0 });
            }
            push_pose(&mut h.wrist, f.wrist.as_ref());
        }
        h
    };
    let mut camera_poses = Vec::with_capacity(n * 16);
    for p in &ep.camera_poses {
        push_pose(&mut camera_poses, p.as_ref());
    }
    let object_poses = ep
        .object_poses
        .iter()
        .map(|(uid, track)| {
            let mut v = Vec::with_capacity(n * 16);
            for p in track {
                push_pose(&mut v, p.as_ref());
            }
            (uid.clone(), v)
        })
        .collect();
    EpisodeArrays {
        frames: n,
        timestamps_ns: ep.timestamps_ns.clone(),
        left: hand(Side::Left),
        right: hand(Side::Right),
        camera_poses,
        object_poses,
    }
}

/// The inverse for one hand: frames from N×21×3 keypoints (NaN = missing) and N×21
/// confidences, one per timestamp. Errors name the array and the expected length.
pub fn hand_frames(
    timestamps_ns: &[i64],
    side: Side,
    keypoints: &[f64],
    confidence: &[f32],
) -> Result<Vec<hoiprior_schemas::HandFrame>, crate::DatasetError> {
    let n = timestamps_ns.len();
    let bad = |what: &str, got: usize, want: usize| crate::DatasetError::Invalid {
        path: std::path::PathBuf::from("<arrays>"),
        field: format!("{}.{what}", side.as_str()),
        reason: format!("has {got} values, expected {want} ({n} frames)"),
    };
    if keypoints.len() != n * NUM_KEYPOINTS * 3 {
        return Err(bad("keypoints", keypoints.len(), n * NUM_KEYPOINTS * 3));
    }
    if confidence.len() != n * NUM_KEYPOINTS {
        return Err(bad("confidence", confidence.len(), n * NUM_KEYPOINTS));
    }
    Ok((0..n)
        .map(|f| {
            let mut hf = hoiprior_schemas::HandFrame::missing(timestamps_ns[f], side);
            for k in 0..NUM_KEYPOINTS {
                let p = &keypoints[(f * NUM_KEYPOINTS + k) * 3..][..3];
                if p.iter().all(|v| v.is_finite()) {
                    hf.keypoints[k] = Some([p[0], p[1], p[2]]);
                    hf.confidence[k] = confidence[f * NUM_KEYPOINTS + k];
                }
            }
            hf
        })
        .collect())
}
