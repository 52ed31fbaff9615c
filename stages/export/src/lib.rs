//! # hoiprior-export — stage `export`
//!
//! Turns propagated grasps into one episode of the **prior dataset**, in the layout of
//! [`hoiprior_datasets::prior`] (EgoDex-style HDF5 with the FlowHOI representation of each grasp).
//!
//! * Input ([`Input`]): the episode, the hand model, the propagated grasps (stage `propagate`)
//!   with their object meshes, and the provenance (source hash, stage versions, run keys).
//! * Output ([`PriorEpisode`]): every array of the file, typed ([`Array`]), built by the pure
//!   [`run`]; [`hoiprior_datasets::prior`] writes it, reads it back and adds it to a dataset
//!   folder (manifest row, info, split).
//! * Does not: align or propagate (earlier stages), train (generators), or decide quality gates
//!   (QA); the manifest carries the figures QA reads.

use hoiprior_core::frames::{iso_from_pose, rotation_6d};
use hoiprior_core::hand::HandModel;
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{HandObjectMetrics, Solid};
use hoiprior_core::stage::{Reporter, RunKey, Scope, Stage, Warn};
use hoiprior_datasets::prior::{
    Array, Data, PriorEpisode, PriorError, PriorGrasp, Propagated, bps_basis, bps_encode, qa_metrics, sanitize,
};
use hoiprior_schemas::prior::{GraspQuality, Phase, PropagateReport, Provenance};
use hoiprior_schemas::stage::Severity;
use hoiprior_schemas::{Episode, NUM_KEYPOINTS, SCHEMA_VERSION, Side};
use nalgebra::{Isometry3, Point3, Vector3};
use std::collections::BTreeMap;

/// The stage's config: the prior's layout settings.
pub use hoiprior_datasets::prior::PriorConfig as Config;

/// Stage name (provenance, run keys).
pub const NAME: &str = "export";
/// Stage version: bump when the written arrays change for the same config and input.
pub const VERSION: &str = "1.1.0";

const WARN: Warn = Warn { stage: NAME };

/// One grasp to export.
#[derive(Debug)]
pub struct GraspInput<'a> {
    pub propagated: &'a Propagated,
    pub report: PropagateReport,
    pub mesh: &'a TriMesh,
    pub object_name: String,
    /// The align offset (quality figure).
    pub align_offset_m: Vector3<f64>,
    /// `align`'s metrics at the transition before and after alignment (quality figures).
    pub align_metrics: Option<(HandObjectMetrics, HandObjectMetrics)>,
}

/// Errors of stage `export`.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A config or prior-format error (the setting or path first).
    #[error(transparent)]
    Prior(#[from] PriorError),
    #[error("episode {episode}: {reason}")]
    Episode { episode: String, reason: String },
}

/// Parse a JSON config (unknown fields refused).
pub fn config_from_json(text: &str) -> Result<Config, ExportError> {
    Ok(hoiprior_datasets::prior::config_from_json(text)?)
}

/// Stage input.
#[derive(Debug)]
pub struct Input<'a> {
    pub episode: &'a Episode,
    /// Hand models by side (the grasping sides must be present).
    pub left: &'a dyn HandModel,
    pub right: &'a dyn HandModel,
    pub grasps: Vec<GraspInput<'a>>,
    pub provenance: Provenance,
}

/// EgoDex joint names of our 21 keypoints (prefixed by the side: `rightIndexFingerTip`), the
/// EgoDex adapter's table.
pub use hoiprior_datasets::egodex::ARKIT_JOINTS as EGODEX_JOINTS;

/// The run key of an export: config, stage version, and the propagate run keys of its grasps.
fn run_key(cfg: &Config, input: &Input<'_>) -> String {
    let mut k = RunKey::new(NAME, VERSION, cfg);
    k.bytes(input.episode.meta.id.as_bytes());
    k.bytes(input.provenance.source_sha256.as_bytes());
    for g in &input.grasps {
        k.bytes(g.report.run_key.as_bytes()).bytes(g.object_name.as_bytes());
    }
    k.finish()
}

fn f32s(v: impl IntoIterator<Item = f64>) -> Vec<f32> {
    v.into_iter().map(|x| x as f32).collect()
}

/// The per-frame fields of one propagated grasp (frames `0..n`), in [`PRIOR_FIELDS`] order.
///
/// [`PRIOR_FIELDS`]: hoiprior_schemas::prior::PRIOR_FIELDS
fn grasp_fields(ep: &Episode, model: &dyn HandModel, p: &Propagated, solid: &Solid) -> Result<BTreeMap<String, Array>, String> {
    let n = p.frames.len();
    let pads: Vec<&String> = model.fingerpads().keys().collect();
    let a = model.num_articulation();
    let origin = p.frames[p.transition].world_from_object.translation.vector;
    let mut cols: BTreeMap<&str, Vec<f32>> = BTreeMap::new();
    let mut phase = Vec::with_capacity(n);
    let mut contact = Vec::with_capacity(n * pads.len());
    for fr in &p.frames {
        let w = fr.pose.world_from_wrist();
        let kp = model.keypoints(&fr.pose);
        let inv = fr.world_from_object.inverse();
        let (mut vecs, mut sdf) = (Vec::with_capacity(63), Vec::with_capacity(21));
        for k in &kp {
            let local = (inv * Point3::from(*k)).coords;
            let h = solid.query(&local);
            vecs.extend((fr.world_from_object.rotation * (local - h.closest)).iter().copied());
            sdf.push(h.distance);
        }
        let mut push = |name: &'static str, v: Vec<f32>| cols.entry(name).or_default().extend(v);
        push("root_translation", f32s((w.translation.vector - origin).iter().copied()));
        push("global_orient_6d", f32s(rotation_6d(&w.rotation)));
        push("global_orient", f32s(fr.pose.global.iter().copied()));
        push("pose", f32s(fr.pose.articulation.iter().copied()));
        push("keypoints", f32s(kp.iter().flat_map(|k| [k.x, k.y, k.z])));
        push("joint_sdf_vectors", f32s(vecs));
        push("joint_sdf", f32s(sdf));
        push("object_translation", f32s(fr.world_from_object.translation.vector.iter().copied()));
        push("object_rot_6d", f32s(rotation_6d(&fr.world_from_object.rotation)));
        push("fingerpad_distance", f32s(pads.iter().map(|k| fr.metrics.fingerpad_distance_m.get(*k).copied().unwrap_or(f64::NAN))));
        push("penetration_cm", vec![(100.0 * fr.metrics.penetration_depth_m) as f32]);
        push("contact_ratio", vec![fr.metrics.contact_ratio as f32]);
        contact.extend(pads.iter().map(|k| u8::from(fr.metrics.fingerpads_in_contact.contains(k))));
        phase.push(fr.phase as u8);
    }
    let width = |name: &str| match name {
        "root_translation" | "global_orient" | "object_translation" => vec![3],
        "global_orient_6d" | "object_rot_6d" => vec![6],
        "pose" => vec![a],
        "keypoints" | "joint_sdf_vectors" => vec![NUM_KEYPOINTS, 3],
        "joint_sdf" => vec![NUM_KEYPOINTS],
        "fingerpad_distance" => vec![pads.len()],
        _ => vec![],
    };
    let mut out: BTreeMap<String, Array> = cols
        .into_iter()
        .map(|(k, v)| {
            let mut shape = vec![n];
            shape.extend(width(k));
            (k.to_string(), Array::f32(shape, v))
        })
        .collect();
    out.insert("fingerpad_contact".into(), Array { shape: vec![n, pads.len()], data: Data::U8(contact) });
    out.insert("phase".into(), Array { shape: vec![n], data: Data::U8(phase) });
    out.insert("valid".into(), Array { shape: vec![n], data: Data::U8(vec![1; n]) });
    out.insert("timestamps_ns".into(), Array { shape: vec![n], data: Data::I64(ep.timestamps_ns.clone()) });
    Ok(out)
}

/// Frames `start..end` of every field (`start` may be negative: the first frame repeated, with
/// `valid` 0, pads the window).
fn window(full: &BTreeMap<String, Array>, start: i64, len: usize) -> BTreeMap<String, Array> {
    full.iter()
        .map(|(name, a)| {
            let row: usize = a.shape[1..].iter().product();
            let frames: Vec<usize> = (0..len as i64).map(|i| (start + i).max(0) as usize).collect();
            let data = match &a.data {
                Data::F32(v) => Data::F32(frames.iter().flat_map(|&f| v[f * row..(f + 1) * row].iter().copied()).collect()),
                Data::U8(_) if name == "valid" => Data::U8((0..len as i64).map(|i| u8::from(start + i >= 0)).collect()),
                Data::U8(v) => Data::U8(frames.iter().flat_map(|&f| v[f * row..(f + 1) * row].iter().copied()).collect()),
                Data::U32(v) => Data::U32(frames.iter().flat_map(|&f| v[f * row..(f + 1) * row].iter().copied()).collect()),
                Data::I64(v) => Data::I64(frames.iter().flat_map(|&f| v[f * row..(f + 1) * row].iter().copied()).collect()),
            };
            let mut shape = a.shape.clone();
            shape[0] = len;
            (name.clone(), Array { shape, data })
        })
        .collect()
}

/// Tracked joints of both hands as N×4×4 transforms and N confidences; a frame where a keypoint
/// is missing repeats its last position (the first seen before any) with confidence 0.
fn tracked_transforms(ep: &Episode) -> (BTreeMap<String, Array>, BTreeMap<String, Array>) {
    let n = ep.len();
    let mut transforms = BTreeMap::new();
    let mut confidences = BTreeMap::new();
    let row_major = |iso: &Isometry3<f64>| -> [f32; 16] {
        let m = iso.to_homogeneous();
        let mut out = [0.0f32; 16];
        for r in 0..4 {
            for c in 0..4 {
                out[r * 4 + c] = m[(r, c)] as f32;
            }
        }
        out
    };
    let camera: Vec<f32> =
        ep.camera_poses.iter().flat_map(|p| row_major(&p.map(|p| iso_from_pose(&p)).unwrap_or_else(Isometry3::identity))).collect();
    transforms.insert("camera".to_string(), Array::f32(vec![n, 4, 4], camera));
    for side in Side::BOTH {
        let track = ep.hand(side);
        for (k, joint) in EGODEX_JOINTS.iter().enumerate() {
            let first = track.iter().find_map(|f| f.keypoints.get(k).copied().flatten()).unwrap_or([0.0; 3]);
            let mut last = (first, nalgebra::UnitQuaternion::identity());
            let (mut data, mut conf) = (Vec::with_capacity(n * 16), Vec::with_capacity(n));
            for f in track {
                let present = f.keypoints.get(k).copied().flatten();
                if let Some(p) = present {
                    let q = f
                        .joint_rotations_wxyz
                        .as_ref()
                        .and_then(|r| r.get(k).copied())
                        .or(f.wrist.map(|w| w.rotation_wxyz))
                        .map(|q| nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])))
                        .unwrap_or_else(nalgebra::UnitQuaternion::identity);
                    last = (p, q);
                }
                data.extend(row_major(&Isometry3::from_parts(nalgebra::Translation3::new(last.0[0], last.0[1], last.0[2]), last.1)));
                conf.push(if present.is_some() { f.confidence.get(k).copied().unwrap_or(0.0) } else { 0.0 });
            }
            let name = format!("{}{joint}", side.as_str());
            transforms.insert(name.clone(), Array::f32(vec![n, 4, 4], data));
            confidences.insert(name, Array::f32(vec![n], conf));
        }
    }
    (transforms, confidences)
}

/// The root string attributes: the instruction as `llm_description`, and the source's EgoDex
/// annotations where it has them; `task` always (the source's, else from the id).
fn root_attrs(ep: &Episode) -> BTreeMap<String, String> {
    let mut a = BTreeMap::new();
    for key in ["llm_description2", "which_llm_description", "llm_verbs", "llm_objects", "environment"] {
        if let Some(v) = ep.meta.annotations.get(key) {
            a.insert(key.to_string(), v.clone());
        }
    }
    if let Some(i) = ep.meta.instruction.as_ref().or(ep.meta.annotations.get("llm_description")) {
        a.insert("llm_description".to_string(), i.clone());
    }
    a.insert("task".to_string(), task_of(ep));
    a
}

/// The dataset task of an episode: the source's `task` annotation, else the middle part of an
/// id like `egodex/basic_pick_place/3`, else the source kind.
pub fn task_of(ep: &Episode) -> String {
    if let Some(t) = ep.meta.annotations.get("task").filter(|t| !t.is_empty()) {
        return sanitize(t);
    }
    let parts: Vec<&str> = ep.meta.id.split('/').collect();
    if parts.len() >= 3 {
        return sanitize(parts[parts.len() - 2]);
    }
    ep.meta.source.as_str().to_string()
}

/// Stage `export`: the prior file of one episode (pure: [`hoiprior_datasets::prior`] writes it).
#[derive(Debug, Clone, Copy, Default)]
pub struct Export;

impl Stage for Export {
    const NAME: &'static str = NAME;
    const VERSION: &'static str = VERSION;
    const SCOPE: Scope = Scope::Episode;
    type Config = Config;
    type Input<'a> = Input<'a>;
    type Output = PriorEpisode;
    type Error = ExportError;

    fn run_key(config: &Config, input: &Input<'_>) -> String {
        run_key(config, input)
    }

    fn run(config: &Config, input: &mut Input<'_>, reporter: &mut dyn Reporter) -> Result<PriorEpisode, ExportError> {
        run(config, input, reporter)
    }
}

/// Build the prior file of one episode (pure: nothing is written).
fn run(cfg: &Config, input: &Input<'_>, reporter: &mut dyn Reporter) -> Result<PriorEpisode, ExportError> {
    cfg.validate()?;
    let ep = input.episode;
    let err = |reason: String| ExportError::Episode { episode: ep.meta.id.clone(), reason };
    if input.grasps.is_empty() {
        return Err(err("no propagated grasp to export".into()));
    }
    let basis = bps_basis(cfg.bps_points, cfg.bps_radius_m, cfg.bps_seed);
    let mut grasps = Vec::new();
    let mut sides = std::collections::BTreeSet::new();
    for g in &input.grasps {
        let p = g.propagated;
        if !sides.insert(p.hand) {
            return Err(err(format!("two grasps of the {} hand: export takes one per hand", p.hand.as_str())));
        }
        if p.frames.len() != ep.len() {
            return Err(err(format!("the propagated {} hand has {} frames, the episode {}", p.hand.as_str(), p.frames.len(), ep.len())));
        }
        let model = match p.hand {
            Side::Left => input.left,
            Side::Right => input.right,
        };
        // One solid of the mesh (object frame) for the joint distances and the encoding.
        let solid = Solid::new(g.mesh, Isometry3::identity()).map_err(|e| err(format!("object {}: {e}", p.uid)))?;
        let full = grasp_fields(ep, model, p, &solid).map_err(|e| err(format!("object {}: {e}", p.uid)))?;
        let start = p.transition as i64 + 1 - cfg.window_frames as i64;
        if start < 0 {
            reporter.report(WARN.make(
                Severity::Info,
                "window_padded",
                format!(
                    "the {} hand's transition is at frame {}: the {}-frame grasp window starts with {} padded frames (valid = 0)",
                    p.hand.as_str(),
                    p.transition,
                    cfg.window_frames,
                    -start
                ),
                Some(p.hand),
                Some(0),
            ));
        }
        let grasp = window(&full, start, cfg.window_frames);
        let (bps, centre) = bps_encode(&solid, g.mesh, &basis).map_err(|e| err(format!("object {}: {e}", p.uid)))?;
        let mut object_arrays = BTreeMap::new();
        object_arrays
            .insert("vertices".to_string(), Array::f32(vec![g.mesh.vertices.len(), 3], f32s(g.mesh.vertices.iter().flatten().copied())));
        object_arrays.insert(
            "faces".to_string(),
            Array { shape: vec![g.mesh.triangles.len(), 3], data: Data::U32(g.mesh.triangles.iter().flatten().copied().collect()) },
        );
        object_arrays.insert("bps".to_string(), Array::f32(vec![basis.len()], f32s(bps)));
        object_arrays.insert("bps_basis".to_string(), Array::f32(vec![basis.len(), 3], f32s(basis.iter().flat_map(|b| [b.x, b.y, b.z]))));
        object_arrays.insert("bps_centre".to_string(), Array::f32(vec![3], f32s(centre.iter().copied())));
        let t = &p.frames[p.transition].metrics;
        let quality = GraspQuality {
            hand: p.hand,
            object: p.uid.clone(),
            transition_frame: p.transition,
            release_frame: p.release,
            transition_penetration_cm: 100.0 * t.penetration_depth_m,
            transition_contact_ratio: t.contact_ratio,
            fingerpads_in_contact: t.fingerpads_in_contact.clone(),
            max_approach_penetration_cm: g.report.max_approach_penetration_cm,
            max_manipulation_penetration_cm: g.report.max_manipulation_penetration_cm,
            repaired_frames: g.report.repaired_frames,
            align_offset_mm: 1e3 * g.align_offset_m.norm(),
            align_before: g.align_metrics.as_ref().map(|m| qa_metrics(&m.0)),
            align_after: g.align_metrics.as_ref().map(|m| qa_metrics(&m.1)),
        };
        debug_assert!(p.frames.iter().any(|f| f.phase == Phase::Manipulation));
        grasps.push(PriorGrasp {
            hand: p.hand,
            object: p.uid.clone(),
            object_name: g.object_name.clone(),
            transition_frame: p.transition,
            release_frame: p.release,
            release_source: p.release_source.to_string(),
            window_start: start.max(0) as usize,
            window: cfg.window_frames,
            object_motion: p.object_motion.to_string(),
            quality,
            report: g.report.clone(),
            full,
            grasp,
            object_arrays,
        });
    }
    let (transforms, confidences) = tracked_transforms(ep);
    Ok(PriorEpisode {
        id: ep.meta.id.clone(),
        schema_version: SCHEMA_VERSION.to_string(),
        fps: ep.meta.fps,
        attrs: root_attrs(ep),
        provenance: input.provenance.clone(),
        transforms,
        confidences,
        grasps,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_pads_before_the_first_frame() {
        let mut full = BTreeMap::new();
        full.insert("x".to_string(), Array::f32(vec![4, 2], (0..8).map(|v| v as f32).collect()));
        full.insert("valid".to_string(), Array { shape: vec![4], data: Data::U8(vec![1; 4]) });
        let w = window(&full, -2, 5);
        assert_eq!(w["x"].shape, vec![5, 2]);
        assert_eq!(w["x"].f32_values().unwrap(), &[0.0, 1.0, 0.0, 1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(w["valid"].data, Data::U8(vec![0, 0, 1, 1, 1]));
    }
}
