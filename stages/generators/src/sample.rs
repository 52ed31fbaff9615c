//! `hoi sample`: grasps for a given object mesh and instruction, as arrays and as a canonical
//! MCAP recording (hand keypoints and wrist poses per frame, the object mesh as an attachment at
//! the world origin) that Foxglove opens.

use crate::GenError;
use crate::diffusion::Condition;
use crate::generate::Generators;
use crate::repr::window_last_pose;
use crate::run::instruction_embeddings;
use hoiprior_core::frames::pose_from_iso;
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::Solid;
use hoiprior_datasets::{LoadedEpisode, MeshBlob};
use hoiprior_schemas::{Episode, EpisodeMeta, HandFrame, ObjectInfo, Pose, SCHEMA_VERSION, Side, SourceFrame, SourceKind};
use nalgebra::Isometry3;
use std::collections::BTreeMap;
use std::path::Path;

/// What to sample.
#[derive(Debug, Clone, PartialEq)]
pub struct SampleRequest {
    /// `flow` (a grasp-phase window per sample), `ddpm` (the same, baseline) or `sns` (one grasp).
    pub model: String,
    pub text: String,
    /// Intent name (SNS-Grasp); default: the intent rules applied to `text`.
    pub intent: Option<String>,
    pub samples: usize,
    pub seed: u64,
}

/// Generated hand poses (object frame = world frame of the output): per sample, its frames.
#[derive(Debug, Clone)]
pub struct Sampled {
    pub model: String,
    pub intent: String,
    pub poses: Vec<Vec<HandPose>>,
    /// Per sample, per frame: the 21 keypoints.
    pub keypoints: Vec<Vec<[[f64; 3]; 21]>>,
    pub fps: f64,
}

/// Sample grasps of `mesh` (object frame) from the checkpoint's models.
pub fn sample(g: &Generators, mesh: &TriMesh, mesh_path: &Path, req: &SampleRequest) -> Result<Sampled, GenError> {
    let info = &g.meta.bps_basis;
    let basis = hoiprior_datasets::prior::bps_basis(info.points, info.radius_m, info.seed);
    let solid = Solid::new(mesh, Isometry3::identity()).map_err(|e| GenError::data(mesh_path, e.to_string()))?;
    let (bps, _) = hoiprior_datasets::prior::bps_encode(&solid, mesh, &basis).map_err(|e| GenError::data(mesh_path, e))?;
    let bps: Vec<f32> = bps.iter().map(|v| *v as f32).collect();
    let intent = match &req.intent {
        Some(name) => g
            .meta
            .intents
            .index(name)
            .ok_or_else(|| GenError::data(mesh_path, format!("intent {name:?} is not one of {:?}", g.meta.intents.names)))?,
        None => g.meta.intents.intent_of(&req.text),
    };
    let n = req.samples.max(1);
    let missing = |m: &str| GenError::checkpoint(Path::new(&g.meta.dataset), format!("the checkpoint has no trained {m} model"));
    let (poses, fps): (Vec<Vec<HandPose>>, f64) = match req.model.as_str() {
        "flow" | "ddpm" => {
            let text = instruction_embeddings(g, &[req.text.as_str()])?.remove(0);
            // The initial state: the training set's mean start (zero after normalization).
            let init = g.meta.init_norm.mean.clone();
            let c = g.window_condition(&vec![(bps.clone(), text, init); n]);
            let windows = if req.model == "flow" { g.sample_flow(&c, req.seed) } else { g.sample_ddpm(&c, req.seed) }
                .ok_or_else(|| missing(&req.model))?;
            let w = g.meta.window;
            let poses = windows
                .iter()
                .map(|x| (0..w).filter_map(|f| window_last_pose(&x[..(f + 1) * crate::repr::FRAME_DIM], &Isometry3::identity())).collect())
                .collect();
            (poses, 30.0)
        }
        "sns" => {
            let pts = crate::data::object_points(mesh);
            let c = Condition { batch: n, bps: bps.repeat(n), intent: vec![intent; n], ..Default::default() };
            let refs: Vec<&[f32]> = vec![pts.as_slice(); n];
            let mut poses = g.sample_sns(&c, &refs, req.seed, g.meta.config.sns.noise_scaling).ok_or_else(|| missing("sns"))?.result();
            if g.meta.config.sns.refine == "align" {
                for p in poses.iter_mut() {
                    crate::run::refine_pose(g, p, &solid);
                }
            }
            (poses.into_iter().map(|p| vec![p]).collect(), 2.0)
        }
        other => return Err(GenError::data(mesh_path, format!("model {other:?}: expected flow, ddpm or sns"))),
    };
    let keypoints =
        poses.iter().map(|s: &Vec<HandPose>| s.iter().map(|p| g.hand.keypoints(p).map(|k| [k.x, k.y, k.z])).collect()).collect();
    Ok(Sampled { model: req.model.clone(), intent: g.meta.intents.names[intent].clone(), poses, keypoints, fps })
}

/// `hoi sample` and `hoiprior.sample`: read the mesh file, load the checkpoint, sample, and
/// write the recording to `out` when given.
pub fn sample_file(checkpoint: &Path, mesh_path: &Path, req: &SampleRequest, out: Option<&Path>) -> Result<Sampled, GenError> {
    let bytes = std::fs::read(mesh_path).map_err(|e| GenError::data(mesh_path, format!("cannot read: {e}")))?;
    let ext = mesh_path.extension().and_then(|e| e.to_str()).unwrap_or("").to_lowercase();
    let mesh = TriMesh::from_format(&ext, &bytes).map_err(|e| GenError::data(mesh_path, format!("not a mesh: {e}")))?;
    let g = Generators::load(checkpoint)?;
    let s = sample(&g, &mesh, mesh_path, req)?;
    if let Some(o) = out {
        let ep = to_episode(&s, &mesh, &req.text, checkpoint);
        hoiprior_datasets::mcap_io::write_episode_file(&ep, o).map_err(|e| GenError::data(o, e.to_string()))?;
    }
    Ok(s)
}

/// The samples as one canonical recording: the samples one after another (right hand), the
/// object at the origin.
pub fn to_episode(s: &Sampled, mesh: &TriMesh, text: &str, checkpoint: &Path) -> LoadedEpisode {
    let mut right = Vec::new();
    let mut timestamps = Vec::new();
    let dt = (1e9 / s.fps) as i64;
    for (i, (poses, kps)) in s.poses.iter().zip(&s.keypoints).enumerate() {
        for (p, k) in poses.iter().zip(kps) {
            // Half a second of gap between samples.
            let t = (timestamps.len() as i64) * dt + i as i64 * 500_000_000;
            let mut hf = HandFrame::missing(t, Side::Right);
            for (j, q) in k.iter().enumerate() {
                hf.keypoints[j] = Some(*q);
                hf.confidence[j] = 1.0;
            }
            hf.wrist = Some(pose_from_iso(&p.world_from_wrist()));
            right.push(hf);
            timestamps.push(t);
        }
    }
    let n = timestamps.len();
    let bytes = mesh.to_obj().into_bytes();
    let uid = "object".to_string();
    let meta = EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id: format!("sample/{}", s.model),
        source: SourceKind::Synthetic,
        source_path: format!("hoi sample {}", checkpoint.display()),
        source_frame: SourceFrame {
            name: "object".into(),
            up_axis: "+z".into(),
            units: "m".into(),
            world_from_source: Pose::IDENTITY,
            note: "generated grasps in the object's frame".into(),
        },
        fps: s.fps,
        instruction: Some(text.to_string()),
        annotations: BTreeMap::from([
            ("model".to_string(), s.model.clone()),
            ("intent".to_string(), s.intent.clone()),
            ("samples".to_string(), s.poses.len().to_string()),
        ]),
        cameras: vec![],
        objects: vec![ObjectInfo {
            uid: uid.clone(),
            name: "object".into(),
            mesh: Some(hoiprior_datasets::mesh_ref(mesh, format!("attachment:mesh/{uid}.obj"), "obj", &bytes)),
            mesh_missing_reason: None,
        }],
        hand_source: "open_default".into(),
        warnings: vec![],
    };
    let left = timestamps.iter().map(|t| HandFrame::missing(*t, Side::Left)).collect();
    let episode = Episode {
        meta,
        timestamps_ns: timestamps,
        left,
        right,
        camera_poses: vec![None; n],
        camera_frames: vec![None; n],
        object_poses: BTreeMap::from([(uid.clone(), vec![Some(Pose::IDENTITY); n])]),
    };
    LoadedEpisode { episode, meshes: vec![MeshBlob { uid, format: "obj".into(), bytes }] }
}
