//! The per-episode stages on their own: `transitions` on dense tracks, `lift` and `align` on
//! episode files, and the hand–object metrics (signed distance, per-frame metrics) on meshes.

use crate::errors::{invalid, py_err};
use crate::hands::parse_side;
use hoiprior_core::stage::Stage as _;
use hoiprior_datasets::{arrays, load_episode};
use hoiprior_schemas::Side;
use numpy::{PyArray1, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use std::path::PathBuf;

/// Run the `transitions` stage on dense tracks. `left`/`right`: (keypoints N×21×3 with NaN
/// for missing, confidence N×21); `config_json`: the stage config (unknown fields are an
/// error). Returns the report as JSON (what `hoi transitions --json` prints).
#[pyfunction]
#[pyo3(signature = (episode_id, timestamps_ns, fps, left_keypoints, left_confidence, right_keypoints, right_confidence, config_json="{}"))]
#[allow(clippy::too_many_arguments)]
fn detect_transitions<'py>(
    py: Python<'py>,
    episode_id: &str,
    timestamps_ns: PyReadonlyArray1<'py, i64>,
    fps: f64,
    left_keypoints: PyReadonlyArray3<'py, f64>,
    left_confidence: PyReadonlyArray2<'py, f64>,
    right_keypoints: PyReadonlyArray3<'py, f64>,
    right_confidence: PyReadonlyArray2<'py, f64>,
    config_json: &str,
) -> PyResult<String> {
    let ts: Vec<i64> = timestamps_ns.as_array().iter().copied().collect();
    let flat = |a: &PyReadonlyArray3<'py, f64>| a.as_array().iter().copied().collect::<Vec<f64>>();
    let conf = |a: &PyReadonlyArray2<'py, f64>| a.as_array().iter().map(|&c| c as f32).collect::<Vec<f32>>();
    let (lk, lc, rk, rc) = (flat(&left_keypoints), conf(&left_confidence), flat(&right_keypoints), conf(&right_confidence));
    let cfg = hoiprior_transitions::config_from_json(config_json).map_err(py_err)?;
    let report = py.detach(|| {
        let left = arrays::hand_frames(&ts, Side::Left, &lk, &lc).map_err(py_err)?;
        let right = arrays::hand_frames(&ts, Side::Right, &rk, &rc).map_err(py_err)?;
        let mut input = hoiprior_transitions::Input { timestamps_ns: &ts, fps_hint: fps, left: &left, right: &right, objects: None };
        let mut rep = hoiprior_core::stage::Collect::default();
        let out = hoiprior_transitions::Transitions::run(&cfg, &mut input, &mut rep).map_err(py_err)?;
        let key = hoiprior_transitions::Transitions::run_key(&cfg, &input);
        Ok::<_, PyErr>(out.report(episode_id, rep.0, key))
    })?;
    Ok(serde_json::to_string(&report).expect("report serializes"))
}

/// Run the `lift` stage on the episode file at `path` and write its outputs into `out_dir`.
/// `transitions`: `[(hand, frame)]` to lift, or `None` for the ones the `transitions` stage
/// detects (default config). Returns `summary.json` as JSON.
#[pyfunction]
#[pyo3(signature = (path, out_dir, config_json="{}", transitions=None))]
fn lift(py: Python<'_>, path: PathBuf, out_dir: PathBuf, config_json: &str, transitions: Option<Vec<(String, usize)>>) -> PyResult<String> {
    let cfg = hoiprior_lift::config_from_json(config_json).map_err(py_err)?;
    let transitions =
        transitions.map(|t| t.into_iter().map(|(s, f)| parse_side(&s).map(|s| (s, f))).collect::<PyResult<Vec<_>>>()).transpose()?;
    let report = py.detach(|| {
        let loaded = load_episode(&path).map_err(py_err)?;
        let (out, key) =
            hoiprior_jobs::pipeline::lift_episode(&path, &loaded, &cfg, transitions, &mut hoiprior_core::stage::Collect::default())
                .map_err(py_err)?;
        hoiprior_lift::files::write(&out_dir, &loaded, &out, key).map_err(py_err)
    })?;
    Ok(serde_json::to_string(&report).expect("report serializes"))
}

/// Run the `align` stage on an episode file against a `hoi lift` folder or a mesh file with a
/// pose (`x,y,z,qw,qx,qy,qz`); returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (path, object, model="open", config_json="{}", out_dir=None, pose=None, frame=None, hand="right"))]
#[allow(clippy::too_many_arguments)]
fn align(
    py: Python<'_>,
    path: PathBuf,
    object: PathBuf,
    model: &str,
    config_json: &str,
    out_dir: Option<PathBuf>,
    pose: Option<String>,
    frame: Option<usize>,
    hand: &str,
) -> PyResult<String> {
    use hoiprior_align::files::{ObjectSource, parse_pose};
    use hoiprior_jobs::pipeline::align_files;
    let cfg = hoiprior_align::config_from_json(config_json).map_err(py_err)?;
    let src = if object.as_os_str() == "episode" {
        ObjectSource::Episode
    } else if object.is_dir() {
        ObjectSource::Lifted(object)
    } else {
        let pose = pose.ok_or_else(|| invalid("object is a mesh file: give pose=\"x,y,z,qw,qx,qy,qz\""))?;
        let frame = frame.ok_or_else(|| invalid("object is a mesh file: give frame="))?;
        let side = parse_side(hand)?;
        ObjectSource::Mesh { path: object, pose: parse_pose(&pose).map_err(py_err)?, frame, hand: side }
    };
    let report = py.detach(|| align_files(&path, &src, model, &cfg, out_dir.as_deref())).map_err(py_err)?;
    Ok(serde_json::to_string(&report).expect("report serializes"))
}

/// A triangle mesh from vertex (N×3) and face (M×3) arrays; `what` names it in errors.
pub(crate) fn mesh_of(
    vertices: &PyReadonlyArray2<'_, f64>,
    faces: &PyReadonlyArray2<'_, i64>,
    what: &str,
) -> PyResult<hoiprior_core::mesh::TriMesh> {
    if vertices.shape()[1] != 3 || faces.shape()[1] != 3 {
        return Err(invalid(format!("{what}: vertices must be (N, 3) and faces (M, 3)")));
    }
    let n = vertices.shape()[0] as i64;
    let v = vertices.as_array();
    let f = faces.as_array();
    let mut tris = Vec::with_capacity(f.nrows());
    for r in f.rows() {
        if r.iter().any(|&i| i < 0 || i >= n) {
            return Err(invalid(format!("{what}: a face index is outside 0..{n}")));
        }
        tris.push([r[0] as u32, r[1] as u32, r[2] as u32]);
    }
    Ok(hoiprior_core::mesh::TriMesh { vertices: v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect(), triangles: tris })
}

/// A closed solid (world frame) from vertex and face arrays, for signed distances.
fn solid_of(
    vertices: &PyReadonlyArray2<'_, f64>,
    faces: &PyReadonlyArray2<'_, i64>,
    what: &str,
) -> PyResult<hoiprior_core::metrics::Solid> {
    let mesh = mesh_of(vertices, faces, what)?;
    hoiprior_core::metrics::Solid::new(&mesh, nalgebra::Isometry3::identity()).map_err(|e| invalid(format!("{what}: {e}")))
}

/// Signed distances (m, negative inside) of points (N×3) to a closed mesh (world frame).
#[pyfunction]
fn signed_distance<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    object_vertices: PyReadonlyArray2<'py, f64>,
    object_faces: PyReadonlyArray2<'py, i64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    if points.shape()[1] != 3 {
        return Err(invalid("points must be (N, 3)"));
    }
    let solid = solid_of(&object_vertices, &object_faces, "object")?;
    let pts: Vec<nalgebra::Vector3<f64>> = points.as_array().rows().into_iter().map(|r| nalgebra::Vector3::new(r[0], r[1], r[2])).collect();
    let d = py.detach(|| pts.iter().map(|p| solid.signed_distance(p)).collect::<Vec<f64>>());
    Ok(PyArray1::from_vec(py, d))
}

/// Hand–object metrics of one frame (DESIGN.md §7): hand mesh (world) with named fingerpad
/// vertex ids against an object mesh (world). Returns a dict in SI units.
#[pyfunction]
#[pyo3(signature = (hand_vertices, hand_faces, object_vertices, object_faces, fingerpads=None, contact_threshold_m=0.005, voxel_pitch_m=0.005))]
#[allow(clippy::too_many_arguments)]
fn hand_object_metrics<'py>(
    py: Python<'py>,
    hand_vertices: PyReadonlyArray2<'py, f64>,
    hand_faces: PyReadonlyArray2<'py, i64>,
    object_vertices: PyReadonlyArray2<'py, f64>,
    object_faces: PyReadonlyArray2<'py, i64>,
    fingerpads: Option<std::collections::BTreeMap<String, Vec<u32>>>,
    contact_threshold_m: f64,
    voxel_pitch_m: f64,
) -> PyResult<String> {
    let hand = mesh_of(&hand_vertices, &hand_faces, "hand")?;
    let object = solid_of(&object_vertices, &object_faces, "object")?;
    let pads = fingerpads.unwrap_or_default();
    let n = hand.vertices.len() as u32;
    if let Some((name, _)) = pads.iter().find(|(_, ids)| ids.iter().any(|&i| i >= n)) {
        return Err(invalid(format!("fingerpad {name}: a vertex id is outside 0..{n}")));
    }
    if !(contact_threshold_m > 0.0 && voxel_pitch_m > 0.0) {
        return Err(invalid("contact_threshold_m and voxel_pitch_m must be positive"));
    }
    let cfg = hoiprior_core::metrics::MetricsConfig { contact_threshold_m, voxel_pitch_m };
    let verts: Vec<nalgebra::Vector3<f64>> = hand.vertices.iter().map(|v| nalgebra::Vector3::from(*v)).collect();
    let m = py
        .detach(|| hoiprior_core::metrics::hand_object(&verts, &hand.triangles, &pads, &object, &cfg))
        .map_err(|e| invalid(format!("hand: {e}")))?;
    Ok(serde_json::to_string(&m).expect("metrics serialize"))
}

/// Add this module's functions to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(detect_transitions, m)?)?;
    m.add_function(wrap_pyfunction!(lift, m)?)?;
    m.add_function(wrap_pyfunction!(align, m)?)?;
    m.add_function(wrap_pyfunction!(signed_distance, m)?)?;
    m.add_function(wrap_pyfunction!(hand_object_metrics, m)?)?;
    Ok(())
}
