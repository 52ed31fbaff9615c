//! Reading the prior dataset into training samples, and the per-dimension normalizer.
//!
//! One [`Sample`] per exported grasp: its grasp window and single-frame grasp (see
//! [`crate::repr`]), the initial hand-object state (the window's first real frame), the object's
//! BPS encoding, the instruction and its intent label, the object mesh, and the hand and object
//! point sets the intent recognizer reads. Episodes are read one file at a time.

use crate::repr::{FRAME_DIM, GRASP_DIM, frame_of, grasp_of};
use crate::{GenError, IntentRules};
use hoiprior_core::hand::{HandModel, HandPose};
use hoiprior_core::mesh::TriMesh;
use hoiprior_datasets::prior::{Array, Data};
use hoiprior_schemas::Side;
use nalgebra::{Isometry3, Translation3, Vector3};
use sha2::Digest as _;
use std::path::Path;
use std::sync::Arc;

/// Hand vertices the recognizer reads (an even subsample of the hand mesh).
pub const HAND_POINTS: usize = 64;
/// Object surface points the recognizer reads (an even subsample of the mesh vertices).
pub const OBJECT_POINTS: usize = 64;

/// One grasp of the prior.
#[derive(Debug, Clone)]
pub struct Sample {
    pub episode: String,
    pub hand: Side,
    pub object: String,
    pub split: String,
    pub instruction: String,
    pub intent: usize,
    /// `W × FRAME_DIM`, frame-major, object frame at the transition.
    pub window: Vec<f32>,
    /// `W`: 1 for real frames, 0 for padding before the episode's first frame.
    pub valid: Vec<f32>,
    /// The window's first real frame.
    pub init: Vec<f32>,
    /// The grasp at the transition, `GRASP_DIM`.
    pub grasp: Vec<f32>,
    /// BPS distances (m).
    pub bps: Vec<f32>,
    /// Object mesh (object frame) and its pose at the transition.
    pub mesh: Arc<TriMesh>,
    pub world_from_object: Isometry3<f64>,
    /// The pose at the transition (world), as exported.
    pub pose: HandPose,
    /// Object surface points (object frame), `OBJECT_POINTS × 3`.
    pub object_points: Vec<f32>,
}

fn f32s<'a>(a: &'a Array, path: &Path, what: &str) -> Result<&'a [f32], GenError> {
    a.f32_values().ok_or_else(|| GenError::data(path, format!("{what}: expected f32")))
}

fn field<'a>(m: &'a std::collections::BTreeMap<String, Array>, name: &str, path: &Path) -> Result<&'a Array, GenError> {
    m.get(name).ok_or_else(|| GenError::data(path, format!("field {name} missing")))
}

/// Every `k`-th of `n` indices so that `count` come out (repeating when `n < count`).
pub fn even_subsample(n: usize, count: usize) -> Vec<usize> {
    (0..count).map(|i| (i * n) / count.max(1)).map(|i| i.min(n.saturating_sub(1))).collect()
}

/// Object points (object frame) of a mesh: an even subsample of its vertices.
pub fn object_points(mesh: &TriMesh) -> Vec<f32> {
    even_subsample(mesh.vertices.len(), OBJECT_POINTS).into_iter().flat_map(|i| mesh.vertices[i].map(|v| v as f32)).collect()
}

/// The hand vertex ids the recognizer reads.
pub fn hand_point_ids(model: &dyn HandModel) -> Vec<u32> {
    let n = model.vertices(&HandPose::from_slice(&vec![0.0; 6 + model.num_articulation()])).len();
    even_subsample(n, HAND_POINTS).into_iter().map(|i| i as u32).collect()
}

/// Read the grasps of one prior file.
pub fn read_file(path: &Path, split: &str, rules: &IntentRules) -> Result<Vec<Sample>, GenError> {
    let ep = hoiprior_datasets::prior::read(path).map_err(|e| GenError::data(path, e.to_string()))?;
    let instruction = ep.attrs.get("llm_description").cloned().unwrap_or_default();
    let intent = rules.intent_of(&instruction);
    let mut out = Vec::new();
    for g in &ep.grasps {
        let part = &g.grasp;
        let w = g.window;
        let rows = |name: &str, width: usize| -> Result<&[f32], GenError> {
            let v = f32s(field(part, name, path)?, path, name)?;
            if v.len() != w * width {
                return Err(GenError::data(
                    path,
                    format!("hoi/{}/grasp/{name}: {} values, expected {}", g.hand.as_str(), v.len(), w * width),
                ));
            }
            Ok(v)
        };
        let root = rows("root_translation", 3)?;
        let orient = rows("global_orient", 3)?;
        let art = rows("pose", 45)?;
        let ot = rows("object_translation", 3)?;
        let or = rows("object_rot_6d", 6)?;
        let valid: Vec<f32> = match &field(part, "valid", path)?.data {
            Data::U8(v) => v.iter().map(|x| *x as f32).collect(),
            _ => return Err(GenError::data(path, "valid: expected u8")),
        };
        let last = w - 1;
        let r6: [f64; 6] = std::array::from_fn(|i| or[last * 6 + i] as f64);
        let rot = hoiprior_core::frames::rotation_from_6d(&r6)
            .ok_or_else(|| GenError::data(path, "object_rot_6d degenerate at the transition"))?;
        let origin = Vector3::new(ot[last * 3] as f64, ot[last * 3 + 1] as f64, ot[last * 3 + 2] as f64);
        let world_from_object = Isometry3::from_parts(Translation3::from(origin), rot);
        let pose_at = |f: usize| HandPose {
            global: Vector3::new(orient[f * 3] as f64, orient[f * 3 + 1] as f64, orient[f * 3 + 2] as f64),
            translation: Vector3::new(root[f * 3] as f64, root[f * 3 + 1] as f64, root[f * 3 + 2] as f64) + origin,
            articulation: art[f * 45..(f + 1) * 45].iter().map(|v| *v as f64).collect(),
        };
        let first = valid.iter().position(|v| *v > 0.5).ok_or_else(|| GenError::data(path, "grasp window has no real frame"))?;
        let mut window = Vec::with_capacity(w * FRAME_DIM);
        for f in 0..w {
            // Padded frames repeat the first real frame (the loss masks them out).
            window.extend(frame_of(&pose_at(f.max(first)), &world_from_object));
        }
        let pose = pose_at(last);
        let mesh = hoiprior_datasets::prior::object_mesh(g).ok_or_else(|| GenError::data(path, "object mesh missing"))?;
        let bps = f32s(field(&g.object_arrays, "bps", path)?, path, "bps")?.to_vec();
        out.push(Sample {
            episode: ep.id.clone(),
            hand: g.hand,
            object: g.object_name.clone(),
            split: split.to_string(),
            instruction: instruction.clone(),
            intent,
            init: window[first * FRAME_DIM..(first + 1) * FRAME_DIM].to_vec(),
            window,
            valid,
            grasp: grasp_of(&pose, &world_from_object).to_vec(),
            bps,
            object_points: object_points(&mesh),
            mesh: Arc::new(mesh),
            world_from_object,
            pose,
        });
    }
    debug_assert!(out.iter().all(|s| s.grasp.len() == GRASP_DIM));
    Ok(out)
}

/// The samples of a dataset's `splits` (all when empty), sorted by episode and hand, and the
/// files that could not be read (path: reason) — one bad file does not stop training.
pub fn load(root: &Path, splits: &[&str], rules: &IntentRules) -> Result<(Vec<Sample>, Vec<String>), GenError> {
    let rows = hoiprior_datasets::prior::dataset::read_manifest(root).map_err(|e| GenError::data(root, e.to_string()))?;
    let mut out = Vec::new();
    let mut skipped = Vec::new();
    for row in rows {
        if !splits.is_empty() && !splits.contains(&row.split.as_str()) {
            continue;
        }
        let path = root.join(&row.file);
        match read_file(&path, &row.split, rules) {
            Ok(s) => out.extend(s),
            Err(e) => skipped.push(e.to_string()),
        }
    }
    out.sort_by(|a, b| (&a.episode, a.hand.as_str()).cmp(&(&b.episode, b.hand.as_str())));
    Ok((out, skipped))
}

/// SHA-256 of a dataset: `manifest.jsonl`, `meta/info.json` and every listed file's bytes, in
/// manifest order (the checkpoint records it; validation warns when it differs).
pub fn dataset_hash(root: &Path) -> Result<String, GenError> {
    let mut h = sha2::Sha256::new();
    for f in [hoiprior_datasets::prior::dataset::MANIFEST, hoiprior_datasets::prior::dataset::INFO] {
        let p = root.join(f);
        h.update(std::fs::read(&p).map_err(|e| GenError::data(&p, format!("cannot read: {e}")))?);
    }
    let rows = hoiprior_datasets::prior::dataset::read_manifest(root).map_err(|e| GenError::data(root, e.to_string()))?;
    for row in rows {
        let p = root.join(&row.file);
        h.update(row.file.as_bytes());
        h.update(std::fs::read(&p).map_err(|e| GenError::data(&p, format!("cannot read: {e}")))?);
    }
    Ok(hex::encode(h.finalize()))
}

/// Per-dimension mean and standard deviation (floored), saved with every checkpoint.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    /// From rows of width `dim` (weights: rows with weight 0 are left out).
    pub fn fit(rows: &[&[f32]], dim: usize, floor: f32) -> Self {
        let n = rows.len().max(1) as f64;
        let mut mean = vec![0f64; dim];
        for r in rows {
            for (m, v) in mean.iter_mut().zip(r.iter()) {
                *m += *v as f64 / n;
            }
        }
        let mut var = vec![0f64; dim];
        for r in rows {
            for ((s, v), m) in var.iter_mut().zip(r.iter()).zip(&mean) {
                *s += (*v as f64 - m).powi(2) / n;
            }
        }
        Normalizer { mean: mean.iter().map(|m| *m as f32).collect(), std: var.iter().map(|v| (v.sqrt() as f32).max(floor)).collect() }
    }
    /// Normalize `x` (whose length is a multiple of the width) in place.
    pub fn apply(&self, x: &mut [f32]) {
        let d = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            *v = (*v - self.mean[i % d]) / self.std[i % d];
        }
    }
    /// Undo [`Normalizer::apply`].
    pub fn invert(&self, x: &mut [f32]) {
        let d = self.mean.len();
        for (i, v) in x.iter_mut().enumerate() {
            *v = *v * self.std[i % d] + self.mean[i % d];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normalizer_round_trips() {
        let rows: Vec<Vec<f32>> = (0..10).map(|i| vec![i as f32, 2.0 * i as f32 + 1.0, 5.0]).collect();
        let refs: Vec<&[f32]> = rows.iter().map(|r| r.as_slice()).collect();
        let n = Normalizer::fit(&refs, 3, 1e-3);
        assert!((n.mean[0] - 4.5).abs() < 1e-5 && (n.std[2] - 1e-3).abs() < 1e-9);
        let mut x = rows[3].clone();
        n.apply(&mut x);
        n.invert(&mut x);
        for (a, b) in x.iter().zip(&rows[3]) {
            assert!((a - b).abs() < 1e-4);
        }
    }

    #[test]
    fn even_subsample_spans_and_repeats() {
        assert_eq!(even_subsample(10, 5), vec![0, 2, 4, 6, 8]);
        assert_eq!(even_subsample(2, 4), vec![0, 0, 1, 1]);
    }
}
