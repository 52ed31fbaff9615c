//! HOT3D clip adapter, both headset layouts.
//!
//! * Quest 3: `camera_models.json` (FISHEYE624 cameras); world is y up (converted to z up).
//! * Aria: calibration in `mps/slam/online_calibration.jsonl` (FisheyeRadTanThinPrism); world is
//!   the MPS world, whose gravity `mps/slam/closed_loop_trajectory.csv` states (z up in practice).
//!
//! Common files: `metadata.json`, `headset_trajectory.csv` (`T_world_from_device`),
//! `umetrack_hand_pose_trajectory.jsonl` (posed with the clip's `umetrack_hand_user_profile.json`
//! into our 21 keypoints), `mano_hand_pose_trajectory.jsonl` (kept as parameters: posing needs a
//! MANO file), `dynamic_objects.csv` (`T_world_from_object`), `masks/*.csv` (per timestamp and
//! stream validity: a pose whose `mask_*_pose_available` is False on every stream is dropped), and
//! the object library (`object_library/instance.json` + `<uid>.glb`) in the clip's parent or
//! grandparent folder. A mesh missing from the library is reported, not fatal.
//! Hands `"0"` = left, `"1"` = right. Frames are the hand-trajectory timestamps.
//!
//! A recording window stored as one `.npz` (the `Aria_window` layout) is read by [`window`];
//! [`read`] dispatches to it when given such a file.

use crate::error::{DatasetError, Result};
use crate::{LoadedEpisode, MeshBlob, validate};
use hoiprior_core::frames::{iso_from_pose, pose_from_iso, world_from_gravity, world_from_y_up};
use hoiprior_core::hand::umetrack::UmeTrackHand;
use hoiprior_core::mesh::TriMesh;
use hoiprior_schemas::{
    CameraCalibration, CameraModelKind, Episode, EpisodeMeta, HandFrame, HandParams, NUM_KEYPOINTS, ObjectInfo, Pose, SCHEMA_VERSION, Side,
    SourceFrame, SourceKind,
};
use nalgebra::{Isometry3, Vector3};
use serde::Deserialize;
use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

pub mod window;

/// Whether `dir` looks like a HOT3D clip.
pub fn is_clip_dir(dir: &Path) -> bool {
    dir.join("umetrack_hand_pose_trajectory.jsonl").exists() || dir.join("mano_hand_pose_trajectory.jsonl").exists() || {
        std::fs::read(dir.join("metadata.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v.get("headset").is_some())
    }
}

fn read_file(path: &Path) -> Result<Vec<u8>> {
    std::fs::read(path).map_err(|e| DatasetError::io(path, "read", e))
}

#[derive(Deserialize)]
struct Metadata {
    headset: String,
    recording_name: Option<String>,
    participant_id: Option<String>,
}

#[derive(Deserialize)]
struct WristXform {
    t_xyz: [f64; 3],
    q_wxyz: [f64; 4],
}

#[derive(Deserialize)]
struct HandPoseRec {
    wrist_xform: WristXform,
    joint_angles: Option<Vec<f64>>,
    pose: Option<Vec<f64>>,
    betas: Option<Vec<f64>>,
    hand_confidence: Option<f64>,
}

#[derive(Deserialize)]
struct HandLine {
    timestamp_ns: i64,
    hand_poses: BTreeMap<String, HandPoseRec>,
}

fn read_hand_jsonl(path: &Path) -> Result<Vec<HandLine>> {
    let text = String::from_utf8(read_file(path)?).map_err(|e| DatasetError::corrupt(path, "JSON Lines", e))?;
    let mut out: Vec<HandLine> = Vec::new();
    for (i, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let rec: HandLine =
            serde_json::from_str(line).map_err(|e| DatasetError::invalid(path, format!("line {}", i + 1), e.to_string()))?;
        for (hand, p) in &rec.hand_poses {
            let vals = p
                .wrist_xform
                .t_xyz
                .iter()
                .chain(&p.wrist_xform.q_wxyz)
                .chain(p.joint_angles.iter().flatten())
                .chain(p.pose.iter().flatten());
            validate::check_finite(path, &format!("line {}: hand {hand}", i + 1), vals.copied())?;
            if p.wrist_xform.t_xyz.iter().any(|v| v.abs() > validate::MAX_SCENE_EXTENT_M) {
                return Err(DatasetError::invalid(
                    path,
                    format!("line {}: hand {hand}: wrist_xform.t_xyz", i + 1),
                    format!(
                        "{:?} is outside a {} m scene: millimetres where metres are expected?",
                        p.wrist_xform.t_xyz,
                        validate::MAX_SCENE_EXTENT_M
                    ),
                ));
            }
        }
        out.push(rec);
    }
    validate::check_timestamps(path, "timestamp_ns", &out.iter().map(|l| l.timestamp_ns).collect::<Vec<_>>())?;
    Ok(out)
}

/// `timestamp[ns]` → whether any stream says True.
fn read_mask(path: &Path) -> Result<Option<BTreeMap<i64, bool>>> {
    if !path.exists() {
        return Ok(None);
    }
    let mut rdr = csv::Reader::from_path(path).map_err(|e| DatasetError::corrupt(path, "CSV", e))?;
    let mut out: BTreeMap<i64, bool> = BTreeMap::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| DatasetError::corrupt(path, "CSV", e))?;
        let t: i64 = rec
            .get(0)
            .and_then(|s| s.trim().parse().ok())
            .ok_or_else(|| DatasetError::invalid(path, format!("row {}: timestamp[ns]", i + 1), "not an integer"))?;
        let v = match rec.get(2).map(str::trim) {
            Some("True") | Some("true") | Some("1") => true,
            Some("False") | Some("false") | Some("0") => false,
            other => return Err(DatasetError::invalid(path, format!("row {}: mask", i + 1), format!("{other:?} is not a boolean"))),
        };
        *out.entry(t).or_insert(false) |= v;
    }
    Ok(Some(out))
}

/// Rows of `object_uid,timestamp[ns],t_x,t_y,t_z,q_w,q_x,q_y,q_z` (headset and object files).
fn read_pose_csv(path: &Path) -> Result<Vec<(String, i64, Pose)>> {
    let mut rdr = csv::Reader::from_path(path).map_err(|e| DatasetError::corrupt(path, "CSV", e))?;
    let headers = rdr.headers().map_err(|e| DatasetError::corrupt(path, "CSV", e))?.clone();
    if headers.len() < 9 {
        return Err(DatasetError::invalid(
            path,
            "header",
            format!("{} columns, expected 9 (object_uid, timestamp[ns], t_wo_xyz, q_wo_wxyz)", headers.len()),
        ));
    }
    let mut out = Vec::new();
    for (i, rec) in rdr.records().enumerate() {
        let rec = rec.map_err(|e| DatasetError::corrupt(path, "CSV", format!("row {}: {e}", i + 1)))?;
        let num = |k: usize| -> Result<f64> {
            let v: f64 = rec
                .get(k)
                .and_then(|s| s.trim().parse().ok())
                .ok_or_else(|| DatasetError::invalid(path, format!("row {}: {}", i + 1, &headers[k]), "not a number"))?;
            if !v.is_finite() {
                return Err(DatasetError::invalid(path, format!("row {}: {}", i + 1, &headers[k]), format!("non-finite value {v}")));
            }
            Ok(v)
        };
        let t: i64 = rec
            .get(1)
            .and_then(|s| s.trim().parse().ok())
            .ok_or_else(|| DatasetError::invalid(path, format!("row {}: timestamp[ns]", i + 1), "not an integer"))?;
        let tr = [num(2)?, num(3)?, num(4)?];
        if tr.iter().any(|v| v.abs() > validate::MAX_SCENE_EXTENT_M) {
            return Err(DatasetError::invalid(
                path,
                format!("row {}: t_wo", i + 1),
                format!("{tr:?} is outside a {} m scene: millimetres?", validate::MAX_SCENE_EXTENT_M),
            ));
        }
        let q = [num(5)?, num(6)?, num(7)?, num(8)?];
        let qn = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (qn - 1.0).abs() > 1e-3 {
            return Err(DatasetError::invalid(path, format!("row {}: q_wo", i + 1), format!("quaternion norm {qn:.4}, expected 1")));
        }
        out.push((rec.get(0).unwrap_or_default().trim().to_string(), t, Pose { translation: tr, rotation_wxyz: q }));
    }
    Ok(out)
}

fn device_from_camera_quest(v: &serde_json::Value) -> Option<Pose> {
    let t = v.get("translation_xyz")?.as_array()?;
    let q = v.get("quaternion_wxyz")?.as_array()?;
    Some(Pose {
        translation: [t.first()?.as_f64()?, t.get(1)?.as_f64()?, t.get(2)?.as_f64()?],
        rotation_wxyz: [q.first()?.as_f64()?, q.get(1)?.as_f64()?, q.get(2)?.as_f64()?, q.get(3)?.as_f64()?],
    })
}

fn quest_cameras(path: &Path) -> Result<Vec<CameraCalibration>> {
    let v: serde_json::Value = serde_json::from_slice(&read_file(path)?).map_err(|e| DatasetError::corrupt(path, "JSON", e))?;
    let list = v.as_array().ok_or_else(|| DatasetError::invalid(path, "<root>", "expected a list of cameras"))?;
    let mut out = Vec::new();
    for (i, c) in list.iter().enumerate() {
        let field = |k: &str| format!("[{i}].{k}");
        let params: Vec<f64> = c
            .get("projectionParams")
            .and_then(|p| p.as_array())
            .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
            .ok_or_else(|| DatasetError::invalid(path, field("projectionParams"), "missing"))?;
        if params.len() < 4 {
            return Err(DatasetError::invalid(path, field("projectionParams"), format!("{} values, expected ≥ 4", params.len())));
        }
        let model = c.get("projectionModelType").and_then(|m| m.as_str()).unwrap_or("");
        let kind = if model.contains("FISHEYE624") { CameraModelKind::Fisheye624 } else { CameraModelKind::Pinhole };
        out.push(CameraCalibration {
            id: c.get("stream_id").and_then(|s| s.as_str()).unwrap_or("cam").to_string(),
            label: c.get("label").and_then(|s| s.as_str()).unwrap_or("").to_string(),
            model: kind,
            width: c.get("imageWidth").and_then(|w| w.as_u64()).unwrap_or(0) as u32,
            height: c.get("imageHeight").and_then(|w| w.as_u64()).unwrap_or(0) as u32,
            fx: params[0],
            fy: params[1],
            cx: params[2],
            cy: params[3],
            distortion: params[4..].to_vec(),
            device_from_camera: c.get("T_Device_Camera").and_then(device_from_camera_quest),
        });
    }
    Ok(out)
}

/// Aria image sizes by camera label (the online calibration does not carry them).
fn aria_image_size(label: &str, cx: f64, cy: f64) -> (u32, u32) {
    match label {
        "camera-rgb" => (1408, 1408),
        l if l.starts_with("camera-slam") => (640, 480),
        _ => ((2.0 * cx).round() as u32, (2.0 * cy).round() as u32),
    }
}

fn aria_cameras(path: &Path) -> Result<Vec<CameraCalibration>> {
    let text = String::from_utf8(read_file(path)?).map_err(|e| DatasetError::corrupt(path, "JSON Lines", e))?;
    let first =
        text.lines().find(|l| !l.trim().is_empty()).ok_or_else(|| DatasetError::invalid(path, "<line 1>", "empty calibration file"))?;
    let v: serde_json::Value =
        serde_json::from_str(first).map_err(|e| DatasetError::corrupt(path, "JSON Lines", format!("line 1: {e}")))?;
    let cams = v
        .get("CameraCalibrations")
        .and_then(|c| c.as_array())
        .ok_or_else(|| DatasetError::invalid(path, "CameraCalibrations", "missing"))?;
    let mut out = Vec::new();
    for (i, c) in cams.iter().enumerate() {
        let label = c.get("Label").and_then(|s| s.as_str()).unwrap_or("").to_string();
        let params: Vec<f64> = c
            .pointer("/Projection/Params")
            .and_then(|p| p.as_array())
            .map(|a| a.iter().filter_map(|x| x.as_f64()).collect())
            .ok_or_else(|| DatasetError::invalid(path, format!("CameraCalibrations[{i}].Projection.Params"), "missing"))?;
        if params.len() < 3 {
            return Err(DatasetError::invalid(path, format!("CameraCalibrations[{i}].Projection.Params"), "fewer than 3 values"));
        }
        let tdc = c.get("T_Device_Camera");
        let device_from_camera = tdc.and_then(|t| {
            let tr = t.get("Translation")?.as_array()?;
            let q = t.get("UnitQuaternion")?.as_array()?;
            let xyz = q.get(1)?.as_array()?;
            Some(Pose {
                translation: [tr.first()?.as_f64()?, tr.get(1)?.as_f64()?, tr.get(2)?.as_f64()?],
                rotation_wxyz: [q.first()?.as_f64()?, xyz.first()?.as_f64()?, xyz.get(1)?.as_f64()?, xyz.get(2)?.as_f64()?],
            })
        });
        let (w, h) = aria_image_size(&label, params[1], params[2]);
        let id = match label.as_str() {
            "camera-rgb" => "214-1".to_string(),
            "camera-slam-left" => "1201-1".to_string(),
            "camera-slam-right" => "1201-2".to_string(),
            other => other.to_string(),
        };
        out.push(CameraCalibration {
            id,
            label,
            model: CameraModelKind::FisheyeRadTanThinPrism,
            width: w,
            height: h,
            fx: params[0],
            fy: params[0],
            cx: params[1],
            cy: params[2],
            distortion: params[3..].to_vec(),
            device_from_camera,
        });
    }
    // The RGB camera is the primary one on Aria.
    out.sort_by_key(|c| c.label != "camera-rgb");
    Ok(out)
}

fn aria_gravity(dir: &Path) -> Result<Option<Vector3<f64>>> {
    let path = dir.join("mps/slam/closed_loop_trajectory.csv");
    if !path.exists() {
        return Ok(None);
    }
    let mut rdr = csv::Reader::from_path(&path).map_err(|e| DatasetError::corrupt(&path, "CSV", e))?;
    let h = rdr.headers().map_err(|e| DatasetError::corrupt(&path, "CSV", e))?.clone();
    let col = |n: &str| h.iter().position(|x| x == n);
    let (Some(gx), Some(gy), Some(gz)) = (col("gravity_x_world"), col("gravity_y_world"), col("gravity_z_world")) else { return Ok(None) };
    if let Some(rec) = rdr.records().next() {
        let rec = rec.map_err(|e| DatasetError::corrupt(&path, "CSV", e))?;
        let g = |k: usize| rec.get(k).and_then(|s| s.parse::<f64>().ok());
        if let (Some(x), Some(y), Some(z)) = (g(gx), g(gy), g(gz)) {
            return Ok(Some(Vector3::new(x, y, z)));
        }
    }
    Ok(None)
}

fn find_object_library(dir: &Path) -> Option<PathBuf> {
    [dir.join("object_library"), dir.join("../object_library"), dir.join("../../object_library")]
        .into_iter()
        .find(|p| p.join("instance.json").exists() || p.is_dir())
}

/// Look up the pose nearest to `t` within `tol` ns.
fn nearest<T: Copy>(m: &BTreeMap<i64, T>, t: i64, tol: i64) -> Option<T> {
    let after = m.range(t..).next();
    let before = m.range(..t).next_back();
    [after, before].into_iter().flatten().filter(|(k, _)| (**k - t).abs() <= tol).min_by_key(|(k, _)| (**k - t).abs()).map(|(_, v)| *v)
}

/// Read a HOT3D clip folder: metadata, world frame, cameras, hands, headset (camera) poses,
/// object poses, the object library, then the episode. A window `.npz` file
/// ([`window::is_window_npz`]) is read by [`window::read`].
pub fn read(dir: &Path) -> Result<LoadedEpisode> {
    if dir.is_file() {
        return window::read(dir);
    }
    let mut warnings = Vec::new();
    let meta_path = dir.join("metadata.json");
    let md: Metadata =
        serde_json::from_slice(&read_file(&meta_path)?).map_err(|e| DatasetError::invalid(&meta_path, "<root>", e.to_string()))?;
    let headset = md.headset.clone();
    let is_aria = match headset.as_str() {
        "Aria" => true,
        "Quest3" => false,
        other => return Err(DatasetError::invalid(&meta_path, "headset", format!("{other:?} is neither \"Aria\" nor \"Quest3\""))),
    };

    // World frame.
    let (world_from_src, source_frame) = world_frame(dir, is_aria, &mut warnings)?;
    let to_world = |p: &Pose| pose_from_iso(&(world_from_src * iso_from_pose(p)));

    // Cameras.
    let cameras = read_cameras(dir, is_aria, &mut warnings)?;

    // Hands.
    let Hands { timestamps, left, right, hand_source } = read_hands(dir, &world_from_src, &mut warnings)?;
    let frame_tol = if timestamps.len() > 1 { (timestamps[1] - timestamps[0]).abs() / 2 } else { 1_000_000 };

    // Headset → camera poses.
    let camera_poses = read_camera_poses(dir, &timestamps, frame_tol, &world_from_src, &cameras, &mut warnings)?;

    // Objects.
    let object_poses = read_object_poses(dir, &timestamps, frame_tol, &to_world)?;
    let (objects, meshes) = read_object_library(dir, &object_poses, &mut warnings)?;

    let fps = if timestamps.len() > 1 {
        (timestamps.len() - 1) as f64 / ((timestamps[timestamps.len() - 1] - timestamps[0]) as f64 * 1e-9)
    } else {
        30.0
    };
    let name = md.recording_name.clone().unwrap_or_else(|| dir.file_name().and_then(|s| s.to_str()).unwrap_or("clip").to_string());
    let mut annotations = BTreeMap::from([("headset".to_string(), headset)]);
    if let Some(p) = md.participant_id {
        annotations.insert("participant_id".into(), p);
    }
    let meta = EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id: format!("hot3d/{name}"),
        source: SourceKind::Hot3d,
        source_path: dir.to_string_lossy().into_owned(),
        source_frame,
        fps,
        instruction: None,
        annotations,
        cameras,
        objects,
        hand_source: hand_source.into(),
        warnings,
    };
    let n = timestamps.len();
    let episode = Episode { meta, timestamps_ns: timestamps, left, right, camera_poses, camera_frames: vec![None; n], object_poses };
    validate::check_units(dir, "hand keypoints", &episode)?;
    Ok(LoadedEpisode { episode, meshes })
}

/// `T_world_from_source` and its description: Aria's MPS world turned so its gravity is −z
/// (z up assumed, with a warning, without gravity), or Quest 3's y-up world turned to z up.
fn world_frame(dir: &Path, is_aria: bool, warnings: &mut Vec<String>) -> Result<(Isometry3<f64>, SourceFrame)> {
    Ok(if is_aria {
        let g = aria_gravity(dir)?;
        let iso = match g.and_then(world_from_gravity) {
            Some(iso) => iso,
            None => {
                warnings.push("no gravity in mps/slam/closed_loop_trajectory.csv: assuming the Aria world is z up".into());
                Isometry3::identity()
            }
        };
        let note = match g {
            Some(g) => format!("Aria MPS world; gravity {:?} from closed_loop_trajectory.csv aligned to −z", [g.x, g.y, g.z]),
            None => "Aria MPS world, assumed z up".into(),
        };
        (
            iso,
            SourceFrame {
                name: "aria_mps_world".into(),
                up_axis: "+z".into(),
                units: "m".into(),
                world_from_source: pose_from_iso(&iso),
                note,
            },
        )
    } else {
        let iso = world_from_y_up();
        (
            iso,
            SourceFrame {
                name: "hot3d_quest3_world".into(),
                up_axis: "+y".into(),
                units: "m".into(),
                world_from_source: pose_from_iso(&iso),
                note: "HOT3D Quest 3 world (y up) rotated +90° about x".into(),
            },
        )
    })
}

/// The camera calibrations of the headset (none, with a warning, when the file is missing).
fn read_cameras(dir: &Path, is_aria: bool, warnings: &mut Vec<String>) -> Result<Vec<CameraCalibration>> {
    Ok(if is_aria {
        let p = dir.join("mps/slam/online_calibration.jsonl");
        if p.exists() {
            aria_cameras(&p)?
        } else {
            warnings.push(format!("{} missing: no camera calibration", p.display()));
            vec![]
        }
    } else {
        let p = dir.join("camera_models.json");
        if p.exists() {
            quest_cameras(&p)?
        } else {
            warnings.push(format!("{} missing: no camera calibration", p.display()));
            vec![]
        }
    })
}

/// The hand tracks of a clip: the frame timestamps, both hands per frame, and where the
/// keypoints come from.
struct Hands {
    timestamps: Vec<i64>,
    left: Vec<HandFrame>,
    right: Vec<HandFrame>,
    hand_source: &'static str,
}

/// Both hands per frame of the hand trajectory: UmeTrack poses posed into keypoints with the
/// clip's user profile (MANO parameters kept alongside), else MANO parameters only; poses that
/// `masks/mask_hand_pose_available.csv` marks unavailable are dropped.
fn read_hands(dir: &Path, world_from_src: &Isometry3<f64>, warnings: &mut Vec<String>) -> Result<Hands> {
    let world_from_src = *world_from_src;
    let ume_path = dir.join("umetrack_hand_pose_trajectory.jsonl");
    let mano_path = dir.join("mano_hand_pose_trajectory.jsonl");
    let profile_path = dir.join("umetrack_hand_user_profile.json");
    let ume = if ume_path.exists() { Some(read_hand_jsonl(&ume_path)?) } else { None };
    let mano = if mano_path.exists() { Some(read_hand_jsonl(&mano_path)?) } else { None };
    let (lines, hand_source) = match (&ume, &mano) {
        (Some(u), _) => (u, "umetrack"),
        (None, Some(m)) => {
            warnings.push("only MANO hand poses: keypoints need a MANO model file (see README); wrist poses and parameters kept".into());
            (m, "mano_needs_model")
        }
        (None, None) => {
            return Err(DatasetError::invalid(
                dir,
                "umetrack_hand_pose_trajectory.jsonl",
                "no hand trajectory (neither UmeTrack nor MANO)",
            ));
        }
    };
    let hand_model = if ume.is_some() {
        if profile_path.exists() {
            Some(
                UmeTrackHand::from_json(&read_file(&profile_path)?)
                    .map_err(|e| DatasetError::invalid(&profile_path, "hand_model", e.to_string()))?,
            )
        } else {
            warnings.push(format!("{} missing: UmeTrack poses cannot be turned into keypoints", profile_path.display()));
            None
        }
    } else {
        None
    };
    let mano_by_t: BTreeMap<i64, &HandLine> = mano.iter().flatten().map(|l| (l.timestamp_ns, l)).collect();
    let timestamps: Vec<i64> = lines.iter().map(|l| l.timestamp_ns).collect();
    let hand_mask = read_mask(&dir.join("masks/mask_hand_pose_available.csv"))?;
    let mut left = Vec::with_capacity(lines.len());
    let mut right = Vec::with_capacity(lines.len());
    let mut masked = 0usize;
    for line in lines {
        let t = line.timestamp_ns;
        let allowed = hand_mask.as_ref().is_none_or(|m| m.get(&t).copied().unwrap_or(true));
        for (key, side) in [("0", Side::Left), ("1", Side::Right)] {
            let mut f = HandFrame::missing(t, side);
            if let Some(rec) = line.hand_poses.get(key).filter(|_| allowed) {
                let wrist_src = Pose { translation: rec.wrist_xform.t_xyz, rotation_wxyz: rec.wrist_xform.q_wxyz };
                let wrist_iso = world_from_src * iso_from_pose(&wrist_src);
                f.wrist = Some(pose_from_iso(&wrist_iso));
                let conf = rec.hand_confidence.unwrap_or(1.0).clamp(0.0, 1.0) as f32;
                if let (Some(model), Some(angles)) = (&hand_model, &rec.joint_angles) {
                    let kp = model
                        .keypoints(angles, &wrist_iso, side == Side::Right)
                        .map_err(|e| DatasetError::invalid(&ume_path, format!("t={t} hand {key}: joint_angles"), e.to_string()))?;
                    f.keypoints = kp.iter().map(|p| Some(*p)).collect();
                    f.confidence = vec![conf; NUM_KEYPOINTS];
                    f.params = Some(HandParams::Umetrack { joint_angles: angles.clone() });
                }
                if f.params.is_none()
                    && let Some(m) = mano_by_t.get(&t).and_then(|l| l.hand_poses.get(key))
                {
                    f.params = Some(HandParams::Mano {
                        pose: m.pose.clone().unwrap_or_default(),
                        betas: m.betas.clone().unwrap_or_default(),
                        pca: true,
                    });
                }
            } else if !allowed {
                masked += 1;
            }
            match side {
                Side::Left => left.push(f),
                Side::Right => right.push(f),
            }
        }
    }
    if masked > 0 {
        warnings.push(format!("{masked} hand poses dropped by masks/mask_hand_pose_available.csv"));
    }
    Ok(Hands { timestamps, left, right, hand_source })
}

/// The first camera's pose per frame from `headset_trajectory.csv` (`T_world_from_device`
/// nearest in time, within `frame_tol` ns, times the camera's `T_device_from_camera`), none
/// where `masks/mask_headset_pose_available.csv` marks it unavailable.
fn read_camera_poses(
    dir: &Path,
    timestamps: &[i64],
    frame_tol: i64,
    world_from_src: &Isometry3<f64>,
    cameras: &[CameraCalibration],
    warnings: &mut Vec<String>,
) -> Result<Vec<Option<Pose>>> {
    let headset_path = dir.join("headset_trajectory.csv");
    let mut camera_poses = vec![None; timestamps.len()];
    if headset_path.exists() {
        let rows = read_pose_csv(&headset_path)?;
        validate::check_timestamps(&headset_path, "timestamp[ns]", &rows.iter().map(|r| r.1).collect::<Vec<_>>())?;
        let by_t: BTreeMap<i64, Pose> = rows.into_iter().map(|(_, t, p)| (t, p)).collect();
        let mask = read_mask(&dir.join("masks/mask_headset_pose_available.csv"))?;
        let device_from_cam =
            cameras.first().and_then(|c| c.device_from_camera).map(|p| iso_from_pose(&p)).unwrap_or_else(Isometry3::identity);
        for (i, &t) in timestamps.iter().enumerate() {
            if mask.as_ref().is_some_and(|m| !m.get(&t).copied().unwrap_or(true)) {
                continue;
            }
            if let Some(p) = nearest(&by_t, t, frame_tol) {
                camera_poses[i] = Some(pose_from_iso(&(world_from_src * iso_from_pose(&p) * device_from_cam)));
            }
        }
    } else {
        warnings.push(format!("{} missing: no camera poses", headset_path.display()));
    }
    Ok(camera_poses)
}

/// Per object uid of `dynamic_objects.csv`, its pose per frame (nearest in time, within
/// `frame_tol` ns, through `to_world`), none where `masks/mask_object_pose_available.csv` marks
/// it unavailable.
fn read_object_poses(
    dir: &Path,
    timestamps: &[i64],
    frame_tol: i64,
    to_world: &dyn Fn(&Pose) -> Pose,
) -> Result<BTreeMap<String, Vec<Option<Pose>>>> {
    let obj_path = dir.join("dynamic_objects.csv");
    let mut object_poses: BTreeMap<String, Vec<Option<Pose>>> = BTreeMap::new();
    if obj_path.exists() {
        let rows = read_pose_csv(&obj_path)?;
        let mut per: BTreeMap<String, BTreeMap<i64, Pose>> = BTreeMap::new();
        for (uid, t, p) in rows {
            per.entry(uid).or_default().insert(t, p);
        }
        let mask = read_mask(&dir.join("masks/mask_object_pose_available.csv"))?;
        for (uid, by_t) in per {
            let track = timestamps
                .iter()
                .map(|&t| {
                    if mask.as_ref().is_some_and(|m| !m.get(&t).copied().unwrap_or(true)) {
                        return None;
                    }
                    nearest(&by_t, t, frame_tol).map(|p| to_world(&p))
                })
                .collect();
            object_poses.insert(uid, track);
        }
    }
    Ok(object_poses)
}

/// The object records and meshes of the tracked objects from the object library (names from
/// its `instance.json`, meshes `<uid>.glb`); missing meshes and open meshes are warned about.
pub(crate) fn read_object_library(
    dir: &Path,
    object_poses: &BTreeMap<String, Vec<Option<Pose>>>,
    warnings: &mut Vec<String>,
) -> Result<(Vec<ObjectInfo>, Vec<MeshBlob>)> {
    let lib = find_object_library(dir);
    let names: BTreeMap<String, String> = match lib.as_ref().map(|l| l.join("instance.json")).filter(|p| p.exists()) {
        Some(p) => {
            let v: serde_json::Value = serde_json::from_slice(&read_file(&p)?).map_err(|e| DatasetError::corrupt(&p, "JSON", e))?;
            v.as_object()
                .map(|o| {
                    o.iter().map(|(k, v)| (k.clone(), v.get("instance_name").and_then(|n| n.as_str()).unwrap_or(k).to_string())).collect()
                })
                .unwrap_or_default()
        }
        None => {
            warnings.push("no object_library/instance.json next to the clip: object names unknown".into());
            BTreeMap::new()
        }
    };
    let mut objects = Vec::new();
    let mut meshes = Vec::new();
    let mut missing_meshes = BTreeSet::new();
    for uid in object_poses.keys() {
        let name = names.get(uid).cloned().unwrap_or_else(|| uid.clone());
        let glb = lib.as_ref().map(|l| l.join(format!("{uid}.glb")));
        let (mesh, reason) = match glb.filter(|p| p.exists()) {
            Some(p) => {
                let bytes = read_file(&p)?;
                let m = TriMesh::from_glb(&bytes).map_err(|e| DatasetError::invalid(&p, "mesh", e.to_string()))?;
                let r = crate::mesh_ref(&m, p.to_string_lossy().into_owned(), "glb", &bytes);
                meshes.push(MeshBlob { uid: uid.clone(), format: "glb".into(), bytes });
                (Some(r), None)
            }
            None => {
                missing_meshes.insert(format!("{uid} ({name})"));
                (None, Some("mesh not in the object library".to_string()))
            }
        };
        objects.push(ObjectInfo { uid: uid.clone(), name, mesh, mesh_missing_reason: reason });
    }
    if !missing_meshes.is_empty() {
        warnings.push(format!(
            "{} object meshes missing from the library: {}",
            missing_meshes.len(),
            missing_meshes.into_iter().collect::<Vec<_>>().join(", ")
        ));
    }
    let open = objects.iter().filter(|o| o.mesh.as_ref().is_some_and(|m| !m.watertight)).count();
    if open > 0 {
        warnings.push(format!("{open} object meshes are not watertight: stages needing inside/outside must close them"));
    }
    Ok((objects, meshes))
}
