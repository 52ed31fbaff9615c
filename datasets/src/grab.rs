//! GRAB adapter for sequence `.npz` files.
//!
//! GRAB's own files store each part (`rhand`, `lhand`, `object`, ...) as a *pickled* Python dict
//! inside the npz. Rust does not unpickle: `hoiprior.grab.flatten()` (Python, numpy) rewrites such
//! a file into the **flattened layout** read here, and `hoiprior.load_episode` does it on the fly.
//! An original file given to the Rust reader gets an error saying exactly that.
//!
//! Flattened layout (float arrays `f4` or `f8`; strings as `u1` UTF-8 bytes):
//! `framerate` (scalar), `rhand.params.{global_orient,hand_pose,transl,fullpose}` (N×3, N×k,
//! N×3, N×45), the same for `lhand`, `object.params.{transl,global_orient}` (N×3, axis-angle),
//! optional `contact.object` (N×V), and strings `obj_name`, `motion_intent`, `sbj_id`,
//! `object.object_mesh` (path of the object mesh, relative to the GRAB root).
//!
//! What needs a MANO model: hand keypoints and the wrist pose (MANO's root joint depends on the
//! template). Without one, the hands carry their MANO parameters and no keypoints (a warning says
//! so); objects, poses, contact and the mesh reference are read. The GRAB world is z up.

use crate::error::{DatasetError, Result};
use crate::{LoadedEpisode, validate};
use hoiprior_core::frames::pose_from_iso;
use hoiprior_schemas::{Episode, EpisodeMeta, HandFrame, HandParams, ObjectInfo, Pose, SCHEMA_VERSION, Side, SourceFrame, SourceKind};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

struct Npz {
    archive: npyz::npz::NpzArchive<std::io::BufReader<std::fs::File>>,
}

impl Npz {
    fn open(path: &Path) -> Result<Self> {
        let archive = npyz::npz::NpzArchive::open(path).map_err(|e| DatasetError::corrupt(path, "npz", e))?;
        Ok(Npz { archive })
    }

    fn names(&self) -> Vec<String> {
        self.archive.array_names().map(str::to_string).collect()
    }

    /// A float array with its shape, or `None` when the key is absent.
    fn floats(&mut self, path: &Path, key: &str) -> Result<Option<(Vec<u64>, Vec<f64>)>> {
        let Some(npy) = self.archive.by_name(key).map_err(|e| DatasetError::corrupt(path, "npz", format!("{key}: {e}")))? else {
            return Ok(None);
        };
        let shape = npy.shape().to_vec();
        let dtype = npy.dtype();
        let npyz::DType::Plain(ts) = &dtype else {
            return Err(DatasetError::invalid(path, key, format!("structured dtype {}, expected a float array", dtype.descr())));
        };
        if ts.uses_pickled_array() {
            return Err(pickled(path));
        }
        let v: Vec<f64> = match (ts.type_char(), ts.size_field()) {
            (npyz::TypeChar::Float, 4) => npy
                .into_vec::<f32>()
                .map_err(|e| DatasetError::corrupt(path, "npz", format!("{key}: {e}")))?
                .into_iter()
                .map(f64::from)
                .collect(),
            (npyz::TypeChar::Float, 8) => npy.into_vec::<f64>().map_err(|e| DatasetError::corrupt(path, "npz", format!("{key}: {e}")))?,
            _ => return Err(DatasetError::invalid(path, key, format!("dtype {ts}, expected float32 or float64"))),
        };
        validate::check_finite(path, key, v.iter().copied())?;
        Ok(Some((shape, v)))
    }

    fn string(&mut self, path: &Path, key: &str) -> Result<Option<String>> {
        let Some(npy) = self.archive.by_name(key).map_err(|e| DatasetError::corrupt(path, "npz", format!("{key}: {e}")))? else {
            return Ok(None);
        };
        if let npyz::DType::Plain(ts) = npy.dtype()
            && ts.uses_pickled_array()
        {
            return Err(pickled(path));
        }
        let bytes = npy.into_vec::<u8>().map_err(|_| DatasetError::invalid(path, key, "expected UTF-8 bytes (dtype u1)"))?;
        String::from_utf8(bytes).map(Some).map_err(|e| DatasetError::invalid(path, key, e.to_string()))
    }
}

fn pickled(path: &Path) -> DatasetError {
    DatasetError::NeedsInput {
        path: path.into(),
        reason: "this is an original GRAB npz with pickled Python objects; flatten it first with \
                 `python -m hoiprior.grab FILE.npz OUT.npz` (or load it with hoiprior.load_episode, which does it)"
            .into(),
    }
}

fn rows(path: &Path, key: &str, shape: &[u64], data: &[f64], n: usize, cols: Option<usize>) -> Result<Vec<Vec<f64>>> {
    if shape.len() != 2 || shape[0] as usize != n || cols.is_some_and(|c| shape[1] as usize != c) {
        let want = match cols {
            Some(c) => format!("({n}, {c})"),
            None => format!("({n}, k)"),
        };
        return Err(DatasetError::invalid(path, key, format!("shape {shape:?}, expected {want}")));
    }
    Ok(data.chunks_exact(shape[1] as usize).map(<[f64]>::to_vec).collect())
}

fn axis_angle_pose(aa: &[f64], t: &[f64]) -> Pose {
    let iso =
        Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), UnitQuaternion::from_scaled_axis(Vector3::new(aa[0], aa[1], aa[2])));
    pose_from_iso(&iso)
}

/// Read a flattened GRAB sequence.
pub fn read(path: &Path) -> Result<LoadedEpisode> {
    let mut npz = Npz::open(path)?;
    let names = npz.names();
    if names.iter().any(|n| n == "rhand" || n == "object") && !names.iter().any(|n| n.contains('.')) {
        return Err(pickled(path));
    }
    let mut warnings = Vec::new();
    let fps = match npz.floats(path, "framerate")? {
        Some((_, v)) if v.len() == 1 && v[0] > 0.0 => v[0],
        Some((_, v)) => return Err(DatasetError::invalid(path, "framerate", format!("{v:?} is not one positive rate"))),
        None => {
            warnings.push("no framerate: assuming GRAB's 120 Hz".into());
            120.0
        }
    };
    let (oshape, otransl) =
        npz.floats(path, "object.params.transl")?.ok_or_else(|| DatasetError::invalid(path, "object.params.transl", "missing"))?;
    let n = oshape.first().copied().unwrap_or(0) as usize;
    if n == 0 {
        return Err(DatasetError::invalid(path, "object.params.transl", "no frames"));
    }
    let otransl = rows(path, "object.params.transl", &oshape, &otransl, n, Some(3))?;
    let (s, d) = npz
        .floats(path, "object.params.global_orient")?
        .ok_or_else(|| DatasetError::invalid(path, "object.params.global_orient", "missing"))?;
    let orient = rows(path, "object.params.global_orient", &s, &d, n, Some(3))?;
    if otransl.iter().flatten().any(|v| v.abs() > validate::MAX_SCENE_EXTENT_M) {
        return Err(DatasetError::invalid(path, "object.params.transl", "values beyond 50 m: millimetres where metres are expected?"));
    }
    let timestamps: Vec<i64> = (0..n).map(|i| (i as f64 * 1e9 / fps).round() as i64).collect();
    let obj_name = npz.string(path, "obj_name")?.unwrap_or_else(|| "object".into());
    let mesh_path = npz.string(path, "object.object_mesh")?;
    let object_track: Vec<Option<Pose>> = (0..n).map(|i| Some(axis_angle_pose(&orient[i], &otransl[i]))).collect();

    let mut hands = BTreeMap::new();
    for (side, prefix) in [(Side::Left, "lhand"), (Side::Right, "rhand")] {
        let mut frames: Vec<HandFrame> = timestamps.iter().map(|&t| HandFrame::missing(t, side)).collect();
        let pose_key = format!("{prefix}.params.fullpose");
        let pca_key = format!("{prefix}.params.hand_pose");
        let pose = match npz.floats(path, &pose_key)? {
            Some((s, d)) => Some((rows(path, &pose_key, &s, &d, n, Some(45))?, false)),
            None => match npz.floats(path, &pca_key)? {
                Some((s, d)) => Some((rows(path, &pca_key, &s, &d, n, None)?, true)),
                None => None,
            },
        };
        for key in ["global_orient", "transl"] {
            let k = format!("{prefix}.params.{key}");
            if let Some((s, d)) = npz.floats(path, &k)? {
                rows(path, &k, &s, &d, n, Some(3))?;
            }
        }
        if let Some((p, pca)) = pose {
            for (f, row) in frames.iter_mut().zip(p) {
                f.params = Some(HandParams::Mano { pose: row, betas: vec![], pca });
            }
        }
        hands.insert(side, frames);
    }
    warnings.push("GRAB hands are MANO parameters: keypoints need a MANO model file (not read here)".into());

    let mut annotations = BTreeMap::new();
    for key in ["motion_intent", "sbj_id"] {
        if let Some(v) = npz.string(path, key)? {
            annotations.insert(key.to_string(), v);
        }
    }
    if let Some((s, d)) = npz.floats(path, "contact.object")? {
        if s.first().copied() != Some(n as u64) {
            return Err(DatasetError::invalid(path, "contact.object", format!("shape {s:?}, expected ({n}, V)")));
        }
        let per = d.len() / n.max(1);
        let frames_in_contact = d.chunks(per.max(1)).filter(|c| c.iter().any(|v| *v > 0.0)).count();
        annotations.insert("contact_frames".into(), frames_in_contact.to_string());
    }
    let intent = annotations.get("motion_intent").cloned();
    let instruction = intent.as_ref().map(|i| format!("{i} the {obj_name}"));
    let mesh_missing_reason = Some(match &mesh_path {
        Some(p) => format!("GRAB mesh {p} is referenced relative to the GRAB root; not embedded"),
        None => "no object.object_mesh in the file".into(),
    });
    let stem = path.file_stem().and_then(|s| s.to_str()).unwrap_or("seq");
    let subject = path.parent().and_then(|p| p.file_name()).and_then(|s| s.to_str()).unwrap_or("s");
    let identity = pose_from_iso(&Isometry3::identity());
    let meta = EpisodeMeta {
        schema_version: SCHEMA_VERSION.into(),
        id: format!("grab/{subject}/{stem}"),
        source: SourceKind::Grab,
        source_path: path.to_string_lossy().into_owned(),
        source_frame: SourceFrame {
            name: "grab_world".into(),
            up_axis: "+z".into(),
            units: "m".into(),
            world_from_source: identity,
            note: "GRAB world is z up; kept".into(),
        },
        fps,
        instruction,
        annotations,
        cameras: vec![],
        objects: vec![ObjectInfo { uid: obj_name.clone(), name: obj_name.clone(), mesh: None, mesh_missing_reason }],
        hand_source: "mano_needs_model".into(),
        warnings,
    };
    let episode = Episode {
        meta,
        timestamps_ns: timestamps,
        left: hands.remove(&Side::Left).unwrap_or_default(),
        right: hands.remove(&Side::Right).unwrap_or_default(),
        camera_poses: vec![None; n],
        camera_frames: vec![None; n],
        object_poses: BTreeMap::from([(obj_name, object_track)]),
    };
    Ok(LoadedEpisode { episode, meshes: vec![] })
}
