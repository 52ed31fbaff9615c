//! The recorded side of a synthetic episode: the hand tracks with realistic noise (keypoint
//! jitter, per-joint confidence, one short glitch and one dropout outside the grasp window)
//! next to their truth, and the objects' meshes and pose tracks.

use super::TruthHandPose;
use crate::MeshBlob;
use crate::objects::SizedObject;
use crate::synth::SynthConfig;
use hoiprior_core::frames::pose_from_iso;
use hoiprior_core::hand::{HandModel, HandPose, SkinnedHand};
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::{HandFrame, HandParams, ObjectInfo, Pose, Side};
use nalgebra::{Isometry3, Vector3};
use std::collections::BTreeMap;
use std::ops::Range;

/// The noisy hand tracks, their timestamps and truth, and the injected glitch and dropout
/// frames per hand.
pub(super) struct Tracks {
    pub(super) timestamps: Vec<i64>,
    pub(super) hand_tracks: BTreeMap<Side, Vec<HandFrame>>,
    pub(super) truth_poses: BTreeMap<String, Vec<TruthHandPose>>,
    pub(super) glitch_frames: BTreeMap<String, Vec<usize>>,
    pub(super) dropout_frames: BTreeMap<String, Vec<usize>>,
}

/// Tracks with realistic noise for both hands (`hands`: left, then right, with their poses
/// and models), drawn from `rng`; glitches and dropouts (with `glitches`) stay out of
/// `grasp_window`.
pub(super) fn noisy_tracks(
    rng: &mut Lcg,
    cfg: &SynthConfig,
    n: usize,
    dt: f64,
    grasp_window: Range<usize>,
    hands: [(Side, &[HandPose], &SkinnedHand); 2],
) -> Tracks {
    let mut glitch_frames: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let mut dropout_frames: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    let timestamps: Vec<i64> = (0..n).map(|f| (f as f64 * dt * 1e9).round() as i64).collect();
    let mut hand_tracks: BTreeMap<Side, Vec<HandFrame>> = BTreeMap::new();
    let mut truth_poses: BTreeMap<String, Vec<TruthHandPose>> = BTreeMap::new();
    for (side, poses, model) in hands {
        let pick = |rng: &mut Lcg, len: usize| -> Vec<usize> {
            for _ in 0..50 {
                let s = (rng.next_u64() % (n - len) as u64) as usize;
                if (s..s + len).all(|f| !grasp_window.contains(&f) && f > 2) {
                    return (s..s + len).collect();
                }
            }
            vec![]
        };
        let glitch = if cfg.glitches { pick(rng, 3) } else { vec![] };
        let dropout = if cfg.glitches { pick(rng, 4).into_iter().filter(|f| !glitch.contains(f)).collect() } else { vec![] };
        let offset = Vector3::new(0.05 * rng.centered().signum(), 0.03, 0.0);
        let mut frames = Vec::with_capacity(n);
        let mut truth_list = Vec::with_capacity(n);
        for (f, pose) in poses.iter().enumerate() {
            let k = model.keypoints(pose);
            truth_list.push(TruthHandPose {
                global: pose.global.into(),
                translation: pose.translation.into(),
                articulation: pose.articulation.clone(),
                keypoints: k.iter().map(|p| [p.x, p.y, p.z]).collect(),
            });
            let t = timestamps[f];
            if dropout.contains(&f) {
                frames.push(HandFrame::missing(t, side));
                continue;
            }
            let mut hf = HandFrame::missing(t, side);
            for (i, p) in k.iter().enumerate() {
                let mut q = p + Vector3::new(rng.gauss(cfg.jitter), rng.gauss(cfg.jitter), rng.gauss(cfg.jitter));
                if glitch.contains(&f) {
                    q += offset;
                }
                hf.keypoints[i] = Some([q.x, q.y, q.z]);
                let tip = matches!(i, 4 | 8 | 12 | 16 | 20);
                hf.confidence[i] = (if tip { 0.8 } else { 0.93 } + 0.06 * rng.centered()) as f32;
            }
            hf.wrist = Some(pose_from_iso(&pose.world_from_wrist()));
            hf.params = Some(HandParams::Mano { pose: pose.articulation.clone(), betas: vec![], pca: false });
            frames.push(hf);
        }
        glitch_frames.insert(side.as_str().into(), glitch);
        dropout_frames.insert(side.as_str().into(), dropout);
        hand_tracks.insert(side, frames);
        truth_poses.insert(side.as_str().into(), truth_list);
    }
    Tracks { timestamps, hand_tracks, truth_poses, glitch_frames, dropout_frames }
}

/// The objects' meshes (OBJ text: exact, small), their records, and their pose tracks for the
/// episode and for the truth.
pub(super) struct Objects {
    pub(super) meshes: Vec<MeshBlob>,
    pub(super) objects: Vec<ObjectInfo>,
    pub(super) object_poses: BTreeMap<String, Vec<Option<Pose>>>,
    pub(super) truth_objects: BTreeMap<String, Vec<Pose>>,
}

/// Meshes, records and pose tracks of the objects (`sizes` with their `uids` and placements;
/// the first is the target, moving along `target_track`) over `n` frames.
pub(super) fn objects(
    sizes: &[SizedObject],
    uids: &[String],
    placements: &[Isometry3<f64>],
    target_track: &[Isometry3<f64>],
    n: usize,
) -> Objects {
    let mut meshes = Vec::new();
    let mut objects = Vec::new();
    let mut object_poses: BTreeMap<String, Vec<Option<Pose>>> = BTreeMap::new();
    let mut truth_objects: BTreeMap<String, Vec<Pose>> = BTreeMap::new();
    for (i, (object, uid)) in sizes.iter().zip(uids).enumerate() {
        let kind = object.kind;
        let mesh = object.mesh();
        let bytes = mesh.to_obj().into_bytes();
        objects.push(ObjectInfo {
            uid: uid.clone(),
            name: kind.name().into(),
            mesh: Some(crate::mesh_ref(&mesh, format!("attachment:mesh/{uid}.obj"), "obj", &bytes)),
            mesh_missing_reason: None,
        });
        meshes.push(MeshBlob { uid: uid.clone(), format: "obj".into(), bytes });
        let track: Vec<Pose> =
            if i == 0 { target_track.iter().map(pose_from_iso).collect() } else { vec![pose_from_iso(&placements[i]); n] };
        object_poses.insert(uid.clone(), track.iter().copied().map(Some).collect());
        truth_objects.insert(uid.clone(), track);
    }
    Objects { meshes, objects, object_poses, truth_objects }
}
