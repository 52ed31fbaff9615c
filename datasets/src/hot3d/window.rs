//! HOT3D recording windows stored as one `.npz` (the `hot3d/Aria_window` fixture layout).
//!
//! A window is a stretch of a HOT3D recording with both hands and one object, as the public
//! `hot3d-aria-viewer` republishes it (resampled onto the 30 Hz RGB timeline). Arrays:
//!
//! * `t_s` (N, seconds since the recording start; strictly increasing), `frame_index` (N, into
//!   the recording), `timecode_ns_first`, `fps_nominal` (scalars);
//! * `object_uid`, `object_name` (strings), `object_t_world` (N×3, m) and
//!   `object_q_wxyz_world` (N×4): `T_world_from_object`;
//! * per hand, prefix `left_` / `right_`: `wrist_t_world` (N×3, m), `wrist_q_wxyz_world` (N×4,
//!   the UmeTrack `wrist_xform`, world from wrist) and `umetrack_joint_angles` (N×22, rad).
//!
//! The world is the Aria MPS world, z up (the window carries no gravity, so it is kept as is).
//! Hands are posed with a UmeTrack hand model: a `umetrack_hand_user_profile.json` beside the
//! file, else the generic model `hands/umetrack_generic_hand_model.json` found in a folder above
//! it (the shared fixtures' layout), else one given in [`WindowOptions`]; the right hand is the
//! mirrored model, as in HOT3D's clips. Without a model the hands keep their wrist poses and
//! joint angles and get no keypoints (a warning says so). The object mesh comes from the
//! `object_library/` found beside the file or up to two folders above it.
//!
//! Entry points: [`read`] (what [`crate::load_episode`] calls for such a file, detected by
//! [`is_window_npz`]) and [`read_with`] to name the hand model. Every error names the file, the
//! array and, for values, the frame.

use crate::error::{DatasetError, Result};
use crate::{LoadedEpisode, validate};
use hoiprior_core::frames::{iso_from_pose, pose_from_iso};
use hoiprior_core::hand::umetrack::UmeTrackHand;
use hoiprior_schemas::{Episode, EpisodeMeta, HandFrame, HandParams, NUM_KEYPOINTS, Pose, SCHEMA_VERSION, Side, SourceFrame, SourceKind};
use nalgebra::Isometry3;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Arrays every window has (besides the per-hand ones, of which at least one hand is needed).
const REQUIRED: [&str; 4] = ["t_s", "object_uid", "object_t_world", "object_q_wxyz_world"];

/// Name of the generic UmeTrack model file searched for above a window.
pub const GENERIC_HAND_MODEL: &str = "hands/umetrack_generic_hand_model.json";

/// Options of [`read_with`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WindowOptions {
    /// The UmeTrack hand model (generic model or HOT3D user profile) to pose both hands with;
    /// `None` searches as [`find_hand_model`] does.
    pub hand_model: Option<PathBuf>,
}

/// Whether `path` is a HOT3D window `.npz` (has the window's time and object arrays and at
/// least one hand's wrist track), as opposed to a GRAB sequence. Reads only the archive index.
pub fn is_window_npz(path: &Path) -> bool {
    let is_npz = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e.eq_ignore_ascii_case("npz"));
    if !is_npz {
        return false;
    }
    let Ok(archive) = npyz::npz::NpzArchive::open(path) else { return false };
    let names: Vec<&str> = archive.array_names().collect();
    REQUIRED.iter().all(|r| names.contains(r)) && names.iter().any(|n| n.ends_with("_wrist_t_world"))
}

/// The UmeTrack model a window is posed with when none is given: `umetrack_hand_user_profile.json`
/// beside the file, else [`GENERIC_HAND_MODEL`] in the file's folder or up to four folders above.
pub fn find_hand_model(path: &Path) -> Option<PathBuf> {
    let dir = path.parent()?;
    let profile = dir.join("umetrack_hand_user_profile.json");
    if profile.is_file() {
        return Some(profile);
    }
    dir.ancestors().take(5).map(|d| d.join(GENERIC_HAND_MODEL)).find(|p| p.is_file())
}

/// Read a window with the hand model found by [`find_hand_model`].
pub fn read(path: &Path) -> Result<LoadedEpisode> {
    read_with(path, &WindowOptions::default())
}

/// One array of the archive: its shape and values as `f64` (float32, float64 or int64).
struct Array {
    shape: Vec<u64>,
    values: Vec<f64>,
}

struct Npz<'p> {
    path: &'p Path,
    archive: npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>,
}

impl<'p> Npz<'p> {
    fn open(path: &'p Path) -> Result<Self> {
        let archive = npyz::npz::NpzArchive::open(path).map_err(|e| DatasetError::corrupt(path, "npz", e))?;
        Ok(Npz { path, archive })
    }

    fn entry(&mut self, key: &str) -> Result<Option<npyz::NpyFile<zip::read::ZipFile<'_>>>> {
        self.archive.by_name(key).map_err(|e| DatasetError::corrupt(self.path, "npz", format!("{key}: {e}")))
    }

    /// A numeric array, or `None` when absent.
    fn numbers(&mut self, key: &str) -> Result<Option<Array>> {
        let path = self.path;
        let Some(npy) = self.entry(key)? else { return Ok(None) };
        let shape = npy.shape().to_vec();
        let npyz::DType::Plain(ts) = npy.dtype() else {
            return Err(DatasetError::invalid(path, key, "structured dtype, expected a numeric array"));
        };
        let corrupt = |e: std::io::Error| DatasetError::corrupt(path, "npz", format!("{key}: {e}"));
        let values: Vec<f64> = match (ts.type_char(), ts.size_field()) {
            (npyz::TypeChar::Float, 4) => npy.into_vec::<f32>().map_err(corrupt)?.into_iter().map(f64::from).collect(),
            (npyz::TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(corrupt)?,
            (npyz::TypeChar::Int, 8) => npy.into_vec::<i64>().map_err(corrupt)?.into_iter().map(|v| v as f64).collect(),
            _ => return Err(DatasetError::invalid(path, key, format!("dtype {ts}, expected float32, float64 or int64"))),
        };
        Ok(Some(Array { shape, values }))
    }

    /// A scalar string (numpy `U` or UTF-8 bytes `u1`), or `None` when absent.
    fn string(&mut self, key: &str) -> Result<Option<String>> {
        let path = self.path;
        let Some(npy) = self.entry(key)? else { return Ok(None) };
        let npyz::DType::Plain(ts) = npy.dtype() else {
            return Err(DatasetError::invalid(path, key, "structured dtype, expected a string"));
        };
        let s = match ts.type_char() {
            npyz::TypeChar::UnicodeStr => {
                let v = npy.into_vec::<String>().map_err(|e| DatasetError::corrupt(path, "npz", format!("{key}: {e}")))?;
                v.into_iter().next().unwrap_or_default()
            }
            npyz::TypeChar::Uint if ts.size_field() == 1 => {
                let bytes = npy.into_vec::<u8>().map_err(|e| DatasetError::corrupt(path, "npz", format!("{key}: {e}")))?;
                String::from_utf8(bytes).map_err(|e| DatasetError::invalid(path, key, e.to_string()))?
            }
            _ => return Err(DatasetError::invalid(path, key, format!("dtype {ts}, expected a string"))),
        };
        Ok(Some(s))
    }

    /// An N×`cols` array checked for shape and finite values; `None` when absent.
    fn rows(&mut self, key: &str, n: usize, cols: usize) -> Result<Option<Vec<Vec<f64>>>> {
        let Some(a) = self.numbers(key)? else { return Ok(None) };
        if a.shape != [n as u64, cols as u64] {
            return Err(DatasetError::invalid(self.path, key, format!("shape {:?}, expected ({n}, {cols})", a.shape)));
        }
        let rows: Vec<Vec<f64>> = a.values.chunks_exact(cols).map(<[f64]>::to_vec).collect();
        for (f, r) in rows.iter().enumerate() {
            if let Some(v) = r.iter().find(|v| !v.is_finite()) {
                return Err(DatasetError::invalid(self.path, key, format!("frame {f}: non-finite value {v}")));
            }
        }
        Ok(Some(rows))
    }

    fn required_rows(&mut self, key: &str, n: usize, cols: usize) -> Result<Vec<Vec<f64>>> {
        self.rows(key, n, cols)?.ok_or_else(|| DatasetError::invalid(self.path, key, "missing"))
    }
}

/// Poses from N×3 translations and N×4 wxyz quaternions, each checked: inside the scene,
/// quaternion of unit norm (a zero quaternion is an error naming the frame).
fn poses(path: &Path, t_key: &str, q_key: &str, t: &[Vec<f64>], q: &[Vec<f64>]) -> Result<Vec<Pose>> {
    let mut out = Vec::with_capacity(t.len());
    for (f, (t, q)) in t.iter().zip(q).enumerate() {
        if let Some(v) = t.iter().find(|v| v.abs() > validate::MAX_SCENE_EXTENT_M) {
            return Err(DatasetError::invalid(
                path,
                t_key,
                format!("frame {f}: {v} m is outside a {} m scene: millimetres where metres are expected?", validate::MAX_SCENE_EXTENT_M),
            ));
        }
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-9 {
            return Err(DatasetError::invalid(path, q_key, format!("frame {f}: zero quaternion")));
        }
        if (norm - 1.0).abs() > 1e-3 {
            return Err(DatasetError::invalid(path, q_key, format!("frame {f}: quaternion norm {norm:.4}, expected 1")));
        }
        out.push(Pose { translation: [t[0], t[1], t[2]], rotation_wxyz: [q[0], q[1], q[2], q[3]] });
    }
    Ok(out)
}

/// Timestamps (ns) from `t_s`: finite, non-negative, strictly increasing (errors name the frame).
fn timestamps(path: &Path, t_s: &Array) -> Result<Vec<i64>> {
    if t_s.shape.len() != 1 || t_s.values.is_empty() {
        return Err(DatasetError::invalid(path, "t_s", format!("shape {:?}, expected (N,) with N ≥ 1", t_s.shape)));
    }
    let mut out = Vec::with_capacity(t_s.values.len());
    for (f, &t) in t_s.values.iter().enumerate() {
        if !(t.is_finite() && t >= 0.0) {
            return Err(DatasetError::invalid(path, "t_s", format!("frame {f}: {t} is not a finite non-negative time")));
        }
        let ns = (t * 1e9).round() as i64;
        if let Some(&prev) = out.last()
            && ns <= prev
        {
            return Err(DatasetError::invalid(
                path,
                "t_s",
                format!("frame {f}: time {t} s does not increase on frame {} ({} s)", f - 1, prev as f64 * 1e-9),
            ));
        }
        out.push(ns);
    }
    Ok(out)
}

/// One hand's frames: wrist pose, UmeTrack joint angles, and keypoints when a model is given.
fn read_hand(npz: &mut Npz<'_>, side: Side, ts: &[i64], model: Option<&UmeTrackHand>) -> Result<Option<Vec<HandFrame>>> {
    let path = npz.path;
    let n = ts.len();
    let p = side.as_str();
    let (tk, qk, ak) = (format!("{p}_wrist_t_world"), format!("{p}_wrist_q_wxyz_world"), format!("{p}_umetrack_joint_angles"));
    let Some(t) = npz.rows(&tk, n, 3)? else { return Ok(None) };
    let q = npz.required_rows(&qk, n, 4)?;
    let angles = npz.required_rows(&ak, n, 22)?;
    let wrists = poses(path, &tk, &qk, &t, &q)?;
    let mut frames = Vec::with_capacity(n);
    for (f, (wrist, angles)) in wrists.into_iter().zip(angles).enumerate() {
        let mut hf = HandFrame::missing(ts[f], side);
        if let Some(model) = model {
            let kp = model
                .keypoints(&angles, &iso_from_pose(&wrist), side == Side::Right)
                .map_err(|e| DatasetError::invalid(path, &ak, format!("frame {f}: {e}")))?;
            hf.keypoints = kp.iter().map(|k| Some(*k)).collect();
            hf.confidence = vec![1.0; NUM_KEYPOINTS];
        }
        hf.wrist = Some(wrist);
        hf.params = Some(HandParams::Umetrack { joint_angles: angles });
        frames.push(hf);
    }
    Ok(Some(frames))
}

/// Read a window, posing the hands with `options.hand_model` (or the one [`find_hand_model`]
/// finds).
pub fn read_with(path: &Path, options: &WindowOptions) -> Result<LoadedEpisode> {
    let mut warnings = Vec::new();
    let mut npz = Npz::open(path)?;
    let t_s = npz.numbers("t_s")?.ok_or_else(|| DatasetError::invalid(path, "t_s", "missing"))?;
    let ts = timestamps(path, &t_s)?;
    let n = ts.len();
    let uid = npz.string("object_uid")?.ok_or_else(|| DatasetError::invalid(path, "object_uid", "missing"))?;
    if uid.trim().is_empty() {
        return Err(DatasetError::invalid(path, "object_uid", "empty"));
    }
    let ot = npz.required_rows("object_t_world", n, 3)?;
    let oq = npz.required_rows("object_q_wxyz_world", n, 4)?;
    let object_track: Vec<Option<Pose>> = poses(path, "object_t_world", "object_q_wxyz_world", &ot, &oq)?.into_iter().map(Some).collect();

    let model_path = options.hand_model.clone().or_else(|| find_hand_model(path));
    let model = match &model_path {
        Some(p) => {
            let bytes = std::fs::read(p).map_err(|e| DatasetError::io(p, "read", e))?;
            Some(UmeTrackHand::from_json(&bytes).map_err(|e| DatasetError::invalid(p, "hand_model", e.to_string()))?)
        }
        None => {
            warnings.push(format!(
                "no UmeTrack hand model beside {} or {GENERIC_HAND_MODEL} above it: hands keep wrist poses and joint angles, no keypoints",
                path.display()
            ));
            None
        }
    };
    let left = read_hand(&mut npz, Side::Left, &ts, model.as_ref())?;
    let right = read_hand(&mut npz, Side::Right, &ts, model.as_ref())?;
    if left.is_none() && right.is_none() {
        return Err(DatasetError::invalid(path, "left_wrist_t_world", "no hand track (neither left_ nor right_ arrays)"));
    }
    let missing = |side| (0..n).map(|f| HandFrame::missing(ts[f], side)).collect::<Vec<_>>();
    let left = left.unwrap_or_else(|| missing(Side::Left));
    let right = right.unwrap_or_else(|| missing(Side::Right));

    let mut annotations = BTreeMap::from([("headset".to_string(), "Aria".to_string())]);
    if let Some(a) = npz.numbers("frame_index")?.filter(|a| a.values.len() == n) {
        let (first, last) = (a.values[0], a.values[n - 1]);
        annotations.insert("recording_frames".into(), format!("{first}..={last}"));
    }
    if let Some(a) = npz.numbers("timecode_ns_first")?.filter(|a| a.values.len() == 1) {
        annotations.insert("timecode_ns_first".into(), format!("{}", a.values[0] as i64));
    }
    if let Some(p) = &model_path {
        annotations.insert("hand_model".into(), p.to_string_lossy().into_owned());
    }
    let name = npz.string("object_name")?.filter(|s| !s.trim().is_empty());
    if let Some(name) = &name {
        annotations.insert("object_name".into(), name.clone());
    }
    let object_poses = BTreeMap::from([(uid.clone(), object_track)]);
    let dir = path.parent().unwrap_or(Path::new("."));
    let (mut objects, meshes) = super::read_object_library(dir, &object_poses, &mut warnings)?;
    for o in &mut objects {
        if o.name == o.uid
            && let Some(name) = &name
        {
            o.name = name.clone();
        }
    }
    let recording = dir.file_name().and_then(|s| s.to_str()).unwrap_or("window");
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("window");
    let fps = if n > 1 { (n - 1) as f64 / ((ts[n - 1] - ts[0]) as f64 * 1e-9) } else { 30.0 };
    let meta = EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id: format!("hot3d/{recording}/{stem}"),
        source: SourceKind::Hot3d,
        source_path: path.to_string_lossy().into_owned(),
        source_frame: SourceFrame {
            name: "aria_mps_world".into(),
            up_axis: "+z".into(),
            units: "m".into(),
            world_from_source: pose_from_iso(&Isometry3::identity()),
            note: "Aria MPS world (z up), kept: the window carries no gravity".into(),
        },
        fps,
        instruction: None,
        annotations,
        cameras: vec![],
        objects,
        hand_source: if model.is_some() { "umetrack".into() } else { "umetrack_needs_model".into() },
        warnings,
    };
    let episode = Episode { meta, timestamps_ns: ts, left, right, camera_poses: vec![None; n], camera_frames: vec![None; n], object_poses };
    validate::check_units(path, "hand keypoints", &episode)?;
    Ok(LoadedEpisode { episode, meshes })
}

#[cfg(test)]
mod tests;
