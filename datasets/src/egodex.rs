//! EgoDex adapter: `task/N.hdf5` (+ optional `N.mp4` beside it).
//!
//! Layout read: `camera/intrinsic` (3×3), `transforms/<joint>` (N×4×4, `T_arkit_world_from_joint`,
//! ARKit world: y up, metres), optional `confidences/<joint>` (N), string attributes
//! `llm_description`, `llm_description2`, `which_llm_description`, `llm_verbs`, `llm_objects`,
//! `task`, `environment`. EgoDex has no timestamps: frame `i` is at `i / 30 s` (EgoDex is 30 Hz;
//! an `fps` attribute overrides it).
//!
//! Hand mapping (25 ARKit joints per hand → our 21): `<side>Hand` = wrist; thumb `Knuckle` = CMC,
//! `IntermediateBase` = MCP, `IntermediateTip` = IP, `Tip`; index/middle/ring/little `Knuckle` =
//! MCP, `IntermediateBase` = PIP, `IntermediateTip` = DIP, `Tip`; the four finger `Metacarpal`
//! joints are dropped. Joint orientations are kept per keypoint.
//!
//! Camera: `transforms/camera` is ARKit's camera (x right, y up, z backward); we store
//! `T_world_from_camera` in OpenCV axes (x right, y down, z forward), i.e. times diag(1, −1, −1).

use crate::LoadedEpisode;
use crate::error::{DatasetError, Result};
use crate::validate;
use hoiprior_core::frames::{iso_from_matrix, pose_from_iso, world_from_y_up};
use hoiprior_schemas::{
    CameraCalibration, CameraFrame, CameraModelKind, Episode, EpisodeMeta, FrameRef, HandFrame, NUM_KEYPOINTS, Pose, SCHEMA_VERSION, Side,
    SourceFrame, SourceKind,
};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, UnitQuaternion};
use std::collections::BTreeMap;
use std::path::Path;

/// Default EgoDex frame rate (Hz).
pub const EGODEX_FPS: f64 = 30.0;
/// EgoDex video resolution (the HDF5 does not store it).
pub const EGODEX_IMAGE_SIZE: (u32, u32) = (1920, 1080);

/// The ARKit joint name (without side prefix) for each of our 21 keypoints.
pub const ARKIT_JOINTS: [&str; NUM_KEYPOINTS] = [
    "Hand",
    "ThumbKnuckle",
    "ThumbIntermediateBase",
    "ThumbIntermediateTip",
    "ThumbTip",
    "IndexFingerKnuckle",
    "IndexFingerIntermediateBase",
    "IndexFingerIntermediateTip",
    "IndexFingerTip",
    "MiddleFingerKnuckle",
    "MiddleFingerIntermediateBase",
    "MiddleFingerIntermediateTip",
    "MiddleFingerTip",
    "RingFingerKnuckle",
    "RingFingerIntermediateBase",
    "RingFingerIntermediateTip",
    "RingFingerTip",
    "LittleFingerKnuckle",
    "LittleFingerIntermediateBase",
    "LittleFingerIntermediateTip",
    "LittleFingerTip",
];

/// Metacarpal joints present in EgoDex and dropped by the mapping.
pub const ARKIT_DROPPED: [&str; 4] = ["IndexFingerMetacarpal", "MiddleFingerMetacarpal", "RingFingerMetacarpal", "LittleFingerMetacarpal"];

/// String attributes copied into the episode annotations.
pub const ATTRIBUTES: [&str; 7] =
    ["llm_description", "llm_description2", "which_llm_description", "llm_verbs", "llm_objects", "task", "environment"];

/// A rigid transform as EgoDex stores it: row-major 4×4 float32, translations times `scale`
/// (1 for metres; 1000 writes the millimetre mistake of negative tests).
pub(crate) fn row_major_f32(iso: &Isometry3<f64>, scale: f64) -> [f32; 16] {
    let m = iso.to_homogeneous();
    std::array::from_fn(|i| (if i % 4 == 3 && i < 12 { m[(i / 4, 3)] * scale } else { m[(i / 4, i % 4)] }) as f32)
}

/// Full joint name, e.g. `leftIndexFingerTip`.
pub fn joint_name(side: Side, joint: &str) -> String {
    format!("{}{joint}", side.as_str())
}

fn h5err(path: &Path, e: hdf5::Error) -> DatasetError {
    DatasetError::corrupt(path, "HDF5", e)
}

fn read_string_attr(file: &hdf5::File, name: &str) -> Option<String> {
    use hdf5::types::{VarLenAscii, VarLenUnicode};
    let a = file.attr(name).ok()?;
    if let Ok(s) = a.read_scalar::<VarLenUnicode>() {
        return Some(s.as_str().to_string());
    }
    if let Ok(s) = a.read_scalar::<VarLenAscii>() {
        return Some(s.as_str().to_string());
    }
    if let Ok(v) = a.read_raw::<VarLenUnicode>() {
        return Some(v.iter().map(|s| s.as_str()).collect::<Vec<_>>().join(", "));
    }
    None
}

/// Read an N×4×4 transform dataset into rigid transforms (row-major matrices).
fn read_transforms(file: &hdf5::File, path: &Path, field: &str, n: Option<usize>) -> Result<Vec<Matrix4<f64>>> {
    let ds = file.dataset(field).map_err(|e| DatasetError::invalid(path, field, format!("missing dataset ({e})")))?;
    let shape = ds.shape();
    if shape.len() != 3 || shape[1] != 4 || shape[2] != 4 {
        return Err(DatasetError::invalid(path, field, format!("shape {shape:?}, expected (N, 4, 4)")));
    }
    if let Some(n) = n
        && shape[0] != n
    {
        return Err(DatasetError::invalid(path, field, format!("{} frames, but transforms/camera has {n}", shape[0])));
    }
    let raw: Vec<f64> = ds.read_raw::<f64>().map_err(|e| h5err(path, e))?;
    validate::check_finite(path, field, raw.iter().copied())?;
    Ok(raw.chunks_exact(16).map(Matrix4::from_row_slice).collect())
}

fn read_confidence(file: &hdf5::File, path: &Path, field: &str, n: usize) -> Result<Option<Vec<f32>>> {
    let Ok(ds) = file.dataset(field) else { return Ok(None) };
    let shape = ds.shape();
    if shape != [n] {
        return Err(DatasetError::invalid(path, field, format!("shape {shape:?}, expected ({n},)")));
    }
    let v: Vec<f32> = ds.read_raw::<f32>().map_err(|e| h5err(path, e))?;
    validate::check_finite(path, field, v.iter().map(|&c| c as f64))?;
    if let Some(c) = v.iter().find(|c| !(0.0..=1.0).contains(*c)) {
        return Err(DatasetError::invalid(path, field, format!("confidence {c} outside [0, 1]")));
    }
    Ok(Some(v))
}

fn to_rigid(path: &Path, field: &str, frame: usize, m: &Matrix4<f64>) -> Result<Isometry3<f64>> {
    iso_from_matrix(m).map_err(|e| DatasetError::invalid(path, field, format!("frame {frame}: not a rigid transform: {e}")))
}

/// Read an EgoDex episode: intrinsics, camera poses, both hands, annotations, the video beside
/// the file, then the episode.
pub fn read(path: &Path) -> Result<LoadedEpisode> {
    let file = hdf5::File::open(path).map_err(|e| DatasetError::corrupt(path, "HDF5", format!("cannot open: {e}")))?;
    let mut warnings = Vec::new();

    // Intrinsics.
    let k = read_intrinsics(&file, path)?;

    let cam = read_transforms(&file, path, "transforms/camera", None)?;
    let n = cam.len();
    if n == 0 {
        return Err(DatasetError::invalid(path, "transforms/camera", "no frames"));
    }
    let fps = file.attr("fps").ok().and_then(|a| a.read_scalar::<f64>().ok()).unwrap_or(EGODEX_FPS);
    if !(fps.is_finite() && fps > 0.0) {
        return Err(DatasetError::invalid(path, "fps", format!("{fps} is not a positive frame rate")));
    }
    let timestamps: Vec<i64> = (0..n).map(|i| (i as f64 * 1e9 / fps).round() as i64).collect();

    let world_from_src = world_from_y_up();
    let camera_poses = read_camera_poses(path, &cam, &world_from_src)?;
    let mut hands = read_hands(&file, path, &timestamps, &world_from_src, &mut warnings)?;

    // Annotations.
    let (annotations, instruction) = read_annotations(&file, &mut warnings);

    // Video beside the file.
    let camera_frames = video_frames(path, &timestamps, &mut warnings);

    let task = path.parent().and_then(|p| p.file_name()).and_then(|s| s.to_str()).unwrap_or("unknown");
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("0");
    let meta = EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id: format!("egodex/{task}/{stem}"),
        source: SourceKind::Egodex,
        source_path: path.to_string_lossy().into_owned(),
        source_frame: SourceFrame {
            name: "arkit_world".into(),
            up_axis: "+y".into(),
            units: "m".into(),
            world_from_source: pose_from_iso(&world_from_src),
            note: "ARKit world (y up, gravity −y) rotated +90° about x".into(),
        },
        fps,
        instruction,
        annotations,
        cameras: vec![CameraCalibration {
            id: "main".into(),
            label: "egodex-main".into(),
            model: CameraModelKind::Pinhole,
            width: EGODEX_IMAGE_SIZE.0,
            height: EGODEX_IMAGE_SIZE.1,
            fx: k[(0, 0)],
            fy: k[(1, 1)],
            cx: k[(0, 2)],
            cy: k[(1, 2)],
            distortion: vec![],
            device_from_camera: None,
        }],
        objects: vec![],
        hand_source: "egodex_arkit".into(),
        warnings,
    };
    let left = hands.remove(&Side::Left).unwrap_or_default();
    let right = hands.remove(&Side::Right).unwrap_or_default();
    let episode = Episode { meta, timestamps_ns: timestamps, left, right, camera_poses, camera_frames, object_poses: BTreeMap::new() };
    validate::check_units(path, "transforms/<hand joints>", &episode)?;
    Ok(LoadedEpisode { episode, meshes: vec![] })
}

/// `camera/intrinsic`: a finite 3×3 pinhole matrix (positive focal lengths, `K[2,2] = 1`).
fn read_intrinsics(file: &hdf5::File, path: &Path) -> Result<Matrix3<f64>> {
    let k_ds =
        file.dataset("camera/intrinsic").map_err(|e| DatasetError::invalid(path, "camera/intrinsic", format!("missing dataset ({e})")))?;
    if k_ds.shape() != [3, 3] {
        return Err(DatasetError::invalid(path, "camera/intrinsic", format!("shape {:?}, expected (3, 3)", k_ds.shape())));
    }
    let k: Vec<f64> = k_ds.read_raw().map_err(|e| h5err(path, e))?;
    validate::check_finite(path, "camera/intrinsic", k.iter().copied())?;
    let k = Matrix3::from_row_slice(&k);
    if k[(0, 0)] <= 0.0 || k[(1, 1)] <= 0.0 || k[(2, 2)] != 1.0 {
        return Err(DatasetError::invalid(
            path,
            "camera/intrinsic",
            format!("not a pinhole matrix: fx={} fy={} K[2,2]={}", k[(0, 0)], k[(1, 1)], k[(2, 2)]),
        ));
    }
    Ok(k)
}

/// `T_world_from_camera` per frame from `transforms/camera` (ARKit camera axes turned into
/// OpenCV's, the world turned to z up).
fn read_camera_poses(path: &Path, cam: &[Matrix4<f64>], world_from_src: &Isometry3<f64>) -> Result<Vec<Option<Pose>>> {
    let n = cam.len();
    let cv_from_arkit_cam = Isometry3::from_parts(
        nalgebra::Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&nalgebra::Vector3::new(
            1.0, -1.0, -1.0,
        )))),
    );
    let mut camera_poses = Vec::with_capacity(n);
    for (i, m) in cam.iter().enumerate() {
        let t = to_rigid(path, "transforms/camera", i, m)?;
        camera_poses.push(Some(pose_from_iso(&(world_from_src * t * cv_from_arkit_cam))));
    }
    Ok(camera_poses)
}

/// Both hands per frame from the 21 mapped ARKit joints (`transforms/<joint>`, confidences 1
/// where `confidences/<joint>` is missing, with one warning for all of them), with the joint
/// rotations kept per keypoint.
fn read_hands(
    file: &hdf5::File,
    path: &Path,
    timestamps: &[i64],
    world_from_src: &Isometry3<f64>,
    warnings: &mut Vec<String>,
) -> Result<BTreeMap<Side, Vec<HandFrame>>> {
    let n = timestamps.len();
    let mut hands: BTreeMap<Side, Vec<HandFrame>> = BTreeMap::new();
    let mut missing_conf = Vec::new();
    for side in Side::BOTH {
        let mut frames: Vec<HandFrame> = timestamps.iter().map(|&t| HandFrame::missing(t, side)).collect();
        let mut rots: Vec<Vec<[f64; 4]>> = vec![vec![[1.0, 0.0, 0.0, 0.0]; NUM_KEYPOINTS]; n];
        let mut any = false;
        for (k, joint) in ARKIT_JOINTS.iter().enumerate() {
            let name = joint_name(side, joint);
            let field = format!("transforms/{name}");
            if file.dataset(&field).is_err() {
                return Err(DatasetError::invalid(path, &field, "missing dataset (every EgoDex hand has 25 joints)"));
            }
            let tf = read_transforms(file, path, &field, Some(n))?;
            let conf = read_confidence(file, path, &format!("confidences/{name}"), n)?;
            if conf.is_none() {
                missing_conf.push(name.clone());
            }
            for (i, m) in tf.iter().enumerate() {
                let iso = world_from_src * to_rigid(path, &field, i, m)?;
                let c = conf.as_ref().map_or(1.0, |c| c[i]);
                let p = iso.translation.vector;
                let pose = pose_from_iso(&iso);
                frames[i].keypoints[k] = Some([p.x, p.y, p.z]);
                frames[i].confidence[k] = c;
                rots[i][k] = pose.rotation_wxyz;
                if k == 0 {
                    frames[i].wrist = Some(pose);
                }
                any = true;
            }
        }
        if any {
            for (f, r) in frames.iter_mut().zip(rots) {
                f.joint_rotations_wxyz = Some(r);
            }
        }
        hands.insert(side, frames);
    }
    if !missing_conf.is_empty() {
        warnings.push(format!("no confidences for {} joints (e.g. {}): confidence set to 1", missing_conf.len(), missing_conf[0]));
    }
    Ok(hands)
}

/// The string attributes of [`ATTRIBUTES`] present in the file, and the instruction (the
/// description `which_llm_description` names; a warning when there is none).
fn read_annotations(file: &hdf5::File, warnings: &mut Vec<String>) -> (BTreeMap<String, String>, Option<String>) {
    let mut annotations = BTreeMap::new();
    for a in ATTRIBUTES {
        if let Some(v) = read_string_attr(file, a) {
            annotations.insert(a.to_string(), v);
        }
    }
    let instruction = match annotations.get("which_llm_description").map(String::as_str) {
        Some("2") => annotations.get("llm_description2").cloned(),
        _ => annotations.get("llm_description").cloned(),
    };
    if instruction.is_none() {
        warnings.push("no llm_description attribute: episode has no instruction".into());
    }
    (annotations, instruction)
}

/// A camera frame per timestamp referring to the video `N.mp4` beside the file (none, with a
/// warning, when it is missing).
fn video_frames(path: &Path, timestamps: &[i64], warnings: &mut Vec<String>) -> Vec<Option<CameraFrame>> {
    let n = timestamps.len();
    let video = path.with_extension("mp4");
    if video.exists() {
        let video_path = video.to_string_lossy().into_owned();
        timestamps
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                Some(CameraFrame {
                    timestamp_ns: t,
                    camera_id: "main".into(),
                    image: Some(FrameRef::Video { path: video_path.clone(), frame_index: i as u64 }),
                    depth: None,
                })
            })
            .collect()
    } else {
        warnings.push(format!("video {} missing: stages that need pixels cannot run on this episode", video.display()));
        vec![None; n]
    }
}

/// `T_world_from_camera` of frame `i` as stored (for tests).
pub fn camera_pose(ep: &Episode, i: usize) -> Option<Pose> {
    ep.camera_poses.get(i).copied().flatten()
}
