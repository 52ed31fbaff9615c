//! The prior dataset format: one HDF5 file per episode in an EgoDex-style layout (`task/N.hdf5`)
//! with the FlowHOI representation of each grasp, a manifest (`manifest.jsonl`), the dataset info
//! (`meta/info.json`), the shared BPS basis and the deterministic splits. Stage `export` builds a
//! [`PriorEpisode`]; this module writes ([`write`], [`dataset::add`]) and reads ([`read`],
//! [`read_grasp`], [`dataset::read_manifest`]) it, for the QA report, the generators and Python.
//!
//! The file (all lengths in metres, world frame z up, our conventions):
//! ```text
//! /                       attrs: llm_description (the instruction), llm_* / task / environment
//!                         copied from the source where it has them, fps, episode_id,
//!                         hoiprior_format, hoiprior_schema_version, conventions, provenance (JSON)
//! /transforms/camera      N×4×4 float32 T_world_from_camera (OpenCV axes), row-major
//! /transforms/<joint>     N×4×4 tracked joints, EgoDex names (rightIndexFingerTip, ...): the
//!                         keypoint and the source's joint rotation (else the wrist's)
//! /confidences/<joint>    N tracked confidence (0 where the source had no keypoint)
//! /hoi/<side>/            attrs: object, object_name, transition_frame, release_frame,
//!                         release_source, window_start, window, object_motion, quality (JSON),
//!                         propagate_report (JSON: per-frame metrics)
//! /hoi/<side>/full/*      the fields of `PRIOR_FIELDS`, N frames
//! /hoi/<side>/grasp/*     the same for the grasp window: W frames ending at the transition,
//!                         padded at the start (valid = 0) when the episode is shorter
//! /hoi/<side>/object/*    vertices V×3, faces F×3 (uint32), bps B, bps_basis B×3, bps_centre 3
//! ```

pub mod dataset;
mod hdf;
mod propagated;

use hoiprior_core::hand::HandPose;
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{HandObjectMetrics, Solid};
use hoiprior_core::rng::Lcg;
use hoiprior_schemas::Side;
use hoiprior_schemas::prior::{GraspQuality, PropagateReport, Provenance};
use nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

pub use hdf::{CONVENTIONS, GraspSample, read, read_grasp, write};
pub use propagated::{AlignedGrasp, Propagated, PropagatedFrame};

/// The prior dataset's layout settings: the grasp window, the object encoding (BPS) and the
/// splits (stage `export`'s config).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PriorConfig {
    /// Grasp-window length in frames (FlowHOI: 50).
    pub window_frames: usize,
    /// Basis points of the object encoding.
    pub bps_points: usize,
    /// Radius of the ball the basis points are drawn in (m), around the object's box centre.
    pub bps_radius_m: f64,
    /// Seed of the basis (fixed: every file of a dataset shares one basis).
    pub bps_seed: u64,
    /// Split fractions by the hash of `task/object` (the rest is `test`).
    pub train_fraction: f64,
    pub val_fraction: f64,
    /// Objects held out as unseen: every episode whose first grasp is of one of these (an object
    /// name, or a name before its `-index`, e.g. `spatula` for `spatula-0`) is `test`, whatever
    /// its hash. Empty by default.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub test_objects: Vec<String>,
}

impl Default for PriorConfig {
    fn default() -> Self {
        PriorConfig {
            window_frames: 50,
            bps_points: 1024,
            bps_radius_m: 0.15,
            bps_seed: 7,
            train_fraction: 0.8,
            val_fraction: 0.1,
            test_objects: Vec::new(),
        }
    }
}

impl PriorConfig {
    pub fn validate(&self) -> Result<(), PriorError> {
        let bad = |m: String| Err(PriorError::Config(m));
        if self.window_frames == 0 || self.bps_points == 0 {
            return bad("window_frames and bps_points must be at least 1".into());
        }
        if !(self.bps_radius_m.is_finite() && self.bps_radius_m > 0.0) {
            return bad(format!("bps_radius_m must be > 0 (got {})", self.bps_radius_m));
        }
        let (t, v) = (self.train_fraction, self.val_fraction);
        if !(0.0..=1.0).contains(&t) || !(0.0..=1.0).contains(&v) || t + v > 1.0 + 1e-12 {
            return bad(format!("split fractions must lie in [0, 1] and sum to at most 1 (train {t}, val {v})"));
        }
        if let Some(o) = self.test_objects.iter().find(|o| o.trim().is_empty() || o.contains('/')) {
            return bad(format!("test_objects: {o:?} is not an object name"));
        }
        Ok(())
    }
}

/// Parse a JSON config (unknown fields refused).
pub fn config_from_json(text: &str) -> Result<PriorConfig, PriorError> {
    let c: PriorConfig = serde_json::from_str(text).map_err(|e| PriorError::Config(e.to_string()))?;
    c.validate()?;
    Ok(c)
}

/// Errors reading or writing a prior dataset; every message starts with the path or the setting.
#[derive(Debug, thiserror::Error)]
pub enum PriorError {
    #[error("export config: {0}")]
    Config(String),
    /// A prior file that cannot be read or written (the path first).
    #[error("{path}: {reason}")]
    File { path: PathBuf, reason: String },
    /// Written by a different major schema version.
    #[error("{path}: written with prior schema {found}, this reader reads {expected}.x; re-export it or use a matching hoiprior")]
    SchemaVersion { path: PathBuf, found: String, expected: String },
}

impl PriorError {
    pub fn file(path: &Path, reason: impl std::fmt::Display) -> Self {
        PriorError::File { path: path.into(), reason: reason.to_string() }
    }
}

/// Typed values of one array.
#[derive(Debug, Clone, PartialEq)]
pub enum Data {
    F32(Vec<f32>),
    U8(Vec<u8>),
    U32(Vec<u32>),
    I64(Vec<i64>),
}

impl Data {
    pub fn len(&self) -> usize {
        match self {
            Data::F32(v) => v.len(),
            Data::U8(v) => v.len(),
            Data::U32(v) => v.len(),
            Data::I64(v) => v.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// An n-dimensional array (row-major).
#[derive(Debug, Clone, PartialEq)]
pub struct Array {
    pub shape: Vec<usize>,
    pub data: Data,
}

impl Array {
    pub fn f32(shape: Vec<usize>, v: Vec<f32>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), v.len());
        Array { shape, data: Data::F32(v) }
    }
    pub fn f32_values(&self) -> Option<&[f32]> {
        match &self.data {
            Data::F32(v) => Some(v),
            _ => None,
        }
    }
}

/// One exported grasp.
#[derive(Debug, Clone, PartialEq)]
pub struct PriorGrasp {
    pub hand: Side,
    pub object: String,
    pub object_name: String,
    pub transition_frame: usize,
    pub release_frame: usize,
    pub release_source: String,
    pub window_start: usize,
    pub window: usize,
    pub object_motion: String,
    pub quality: GraspQuality,
    pub report: PropagateReport,
    /// `full` and `grasp` parts: field name → array (frame axis first).
    pub full: BTreeMap<String, Array>,
    pub grasp: BTreeMap<String, Array>,
    /// vertices, faces, bps, bps_basis, bps_centre.
    pub object_arrays: BTreeMap<String, Array>,
}

/// Everything one prior file holds.
#[derive(Debug, Clone, PartialEq)]
pub struct PriorEpisode {
    pub id: String,
    pub schema_version: String,
    pub fps: f64,
    /// Root string attributes (EgoDex `llm_*`, `task`, `environment`), sorted.
    pub attrs: BTreeMap<String, String>,
    pub provenance: Provenance,
    /// `camera` and the tracked joints (N×4×4).
    pub transforms: BTreeMap<String, Array>,
    /// Tracked joints' confidence (N).
    pub confidences: BTreeMap<String, Array>,
    pub grasps: Vec<PriorGrasp>,
}

impl PriorEpisode {
    /// The dataset task (`task` attribute).
    pub fn task(&self) -> &str {
        self.attrs.get("task").map(String::as_str).unwrap_or("unknown")
    }
}

/// Metrics in the report units (cm, cm³).
pub fn qa_metrics(m: &HandObjectMetrics) -> hoiprior_schemas::qa::QaMetrics {
    hoiprior_schemas::qa::QaMetrics {
        penetration_depth_cm: 100.0 * m.penetration_depth_m,
        intersection_volume_cm3: 1e6 * m.intersection_volume_m3,
        contact_ratio: m.contact_ratio,
        fingerpads_in_contact: m.fingerpads_in_contact.clone(),
    }
}

fn f32s(a: &Array) -> Option<&[f32]> {
    a.f32_values()
}

/// One frame's row of a per-frame array (frame axis first), as f64.
pub fn row_of(a: &BTreeMap<String, Array>, name: &str, frame: usize) -> Option<Vec<f64>> {
    let arr = a.get(name)?;
    let width: usize = arr.shape.iter().skip(1).product();
    f32s(arr)?.get(frame * width..(frame + 1) * width).map(|s| s.iter().map(|v| *v as f64).collect())
}

/// The object mesh of a grasp (object frame).
pub fn object_mesh(g: &PriorGrasp) -> Option<TriMesh> {
    let v = f32s(g.object_arrays.get("vertices")?)?;
    let f = match &g.object_arrays.get("faces")?.data {
        Data::U32(f) => f.clone(),
        _ => return None,
    };
    Some(TriMesh {
        vertices: v.chunks(3).map(|c| [c[0] as f64, c[1] as f64, c[2] as f64]).collect(),
        triangles: f.chunks(3).map(|c| [c[0], c[1], c[2]]).collect(),
    })
}

/// The hand pose and `T_world_from_object` of a grasp at `frame` of its `full` part, from the
/// exported fields (root translation is relative to the object's position at the transition).
pub fn pose_at(g: &PriorGrasp, frame: usize) -> Option<(HandPose, Isometry3<f64>)> {
    let full = &g.full;
    let origin = row_of(full, "object_translation", g.transition_frame)?;
    let root = row_of(full, "root_translation", frame)?;
    let global = row_of(full, "global_orient", frame)?;
    let art = row_of(full, "pose", frame)?;
    let ot = row_of(full, "object_translation", frame)?;
    let or: [f64; 6] = row_of(full, "object_rot_6d", frame)?.try_into().ok()?;
    let rot = hoiprior_core::frames::rotation_from_6d(&or)?;
    let pose = HandPose {
        global: Vector3::new(global[0], global[1], global[2]),
        translation: Vector3::new(root[0] + origin[0], root[1] + origin[1], root[2] + origin[2]),
        articulation: art,
    };
    Some((pose, Isometry3::from_parts(Translation3::new(ot[0], ot[1], ot[2]), rot)))
}

/// The basis point set: `points` uniform in a ball of `radius` (seeded, the same on every
/// machine).
pub fn bps_basis(points: usize, radius: f64, seed: u64) -> Vec<Vector3<f64>> {
    let mut rng = Lcg::new(seed);
    let mut out = Vec::with_capacity(points);
    while out.len() < points {
        let p = Vector3::new(rng.centered(), rng.centered(), rng.centered());
        if p.norm_squared() <= 1.0 {
            out.push(p * radius);
        }
    }
    out
}

/// BPS encoding of `mesh` (object frame; `solid` its solid, built once by the caller): per basis
/// point (around the bounding-box centre) the distance to the surface. Returns the encoding and
/// the centre.
pub fn bps_encode(solid: &Solid, mesh: &TriMesh, basis: &[Vector3<f64>]) -> Result<(Vec<f64>, Vector3<f64>), String> {
    let (lo, hi) = mesh.bbox().ok_or("the object mesh is empty")?;
    let centre = (Vector3::from(lo) + Vector3::from(hi)) / 2.0;
    Ok((basis.iter().map(|b| solid.query(&(centre + b)).distance.abs()).collect(), centre))
}

/// A file-name-safe version of `s` (letters, digits, `-`, `_`, `.`; others become `_`).
pub fn sanitize(s: &str) -> String {
    let t: String = s.chars().map(|c| if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.') { c } else { '_' }).collect();
    if t.is_empty() || t.starts_with('.') { format!("_{t}") } else { t }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn basis_is_seeded_and_inside_the_ball() {
        let a = bps_basis(256, 0.15, 7);
        assert_eq!(a, bps_basis(256, 0.15, 7));
        assert_ne!(a, bps_basis(256, 0.15, 8));
        assert!(a.iter().all(|p| p.norm() <= 0.15));
    }

    #[test]
    fn splits_are_stable_and_proportional() {
        let cfg = PriorConfig::default();
        let counts = (0..2000).map(|i| dataset::split_of(&format!("task{i}/mug"), &cfg)).fold([0usize; 3], |mut c, s| {
            c[["train", "val", "test"].iter().position(|x| *x == s).unwrap()] += 1;
            c
        });
        assert!((1500..1700).contains(&counts[0]) && (140..260).contains(&counts[1]), "{counts:?}");
        assert_eq!(dataset::split_of("pick/mug", &cfg), dataset::split_of("pick/mug", &cfg));
        let held = PriorConfig { test_objects: vec!["mug".into(), "can".into()], ..cfg.clone() };
        for g in ["pick/mug", "pour/mug-3", "lift/can-0"] {
            assert_eq!(dataset::split_of(g, &held), "test", "{g}");
        }
        assert_eq!(dataset::split_of("pick/bottle", &held), dataset::split_of("pick/bottle", &cfg));
        assert_eq!(dataset::split_of("pick/mugs", &held), dataset::split_of("pick/mugs", &cfg));
        assert!(PriorConfig { test_objects: vec![" ".into()], ..cfg.clone() }.validate().is_err());
        assert_eq!(sanitize("a b/c"), "a_b_c");
        assert!(config_from_json(r#"{"train_fraction": 0.9, "val_fraction": 0.2}"#).is_err());
    }
}
