//! Hand models: their static description, forward kinematics, and IK fits to tracked
//! keypoints; plus the `side` argument every binding parses the same way.

use crate::errors::{invalid, py_err};
use hoiprior_core::hand::{HandModel, HandPose, ModelSpec, SkinnedHand, ik};
use hoiprior_schemas::Side;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// `"left"` or `"right"` as a [`Side`]; anything else is a `ValueError`.
pub(crate) fn parse_side(side: &str) -> PyResult<Side> {
    match side {
        "left" => Ok(Side::Left),
        "right" => Ok(Side::Right),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!("side must be \"left\" or \"right\", got {other:?}"))),
    }
}

/// The hand model `model` (`open`, `mano:…`, …) of `side`.
fn load_hand(model: &str, side: &str) -> PyResult<SkinnedHand> {
    let side = parse_side(side)?;
    ModelSpec::parse(model).and_then(|m| m.load(side)).map_err(py_err)
}

/// Static description of a hand model: name, articulation size and rest values, rest mesh,
/// faces, fingerpad vertex sets and joint limits.
#[pyfunction]
#[pyo3(signature = (model="open", side="right"))]
fn hand_model_info<'py>(py: Python<'py>, model: &str, side: &str) -> PyResult<Bound<'py, PyDict>> {
    let h = py.detach(|| load_hand(model, side))?;
    let d = PyDict::new(py);
    d.set_item("name", h.name())?;
    d.set_item("side", h.side().as_str())?;
    d.set_item("num_articulation", h.num_articulation())?;
    d.set_item("rest_articulation", PyArray1::from_vec(py, h.rest_articulation()))?;
    let nv = h.rest_vertices.len();
    d.set_item("rest_vertices", PyArray1::from_vec(py, h.rest_vertices.iter().flat_map(|v| [v.x, v.y, v.z]).collect()).reshape([nv, 3])?)?;
    let nf = h.faces.len();
    d.set_item("faces", PyArray1::from_vec(py, h.faces.iter().flat_map(|f| *f).collect()).reshape([nf, 3])?)?;
    let pads = PyDict::new(py);
    for (k, v) in &h.fingerpads {
        pads.set_item(k, PyArray1::from_vec(py, v.clone()))?;
    }
    d.set_item("fingerpads", pads)?;
    let nl = h.limits.len();
    d.set_item("limits", PyArray1::from_vec(py, h.limits.iter().flat_map(|l| *l).collect()).reshape([nl, 2])?)?;
    d.set_item("joint_names", h.skeleton.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>())?;
    d.set_item("joint_parents", h.skeleton.joints.iter().map(|j| j.parent.map_or(-1, |p| p as i64)).collect::<Vec<_>>())?;
    Ok(d)
}

/// Forward kinematics: keypoints (21×3), vertices (V×3) and joint frames (J×4×4).
#[pyfunction]
#[pyo3(signature = (global_rotation, translation, articulation, model="open", side="right"))]
fn hand_forward<'py>(
    py: Python<'py>,
    global_rotation: [f64; 3],
    translation: [f64; 3],
    articulation: Vec<f64>,
    model: &str,
    side: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let h = py.detach(|| load_hand(model, side))?;
    if articulation.len() != h.num_articulation() {
        return Err(invalid(format!("articulation has {} values, model {} takes {}", articulation.len(), h.name(), h.num_articulation())));
    }
    let pose = HandPose { global: global_rotation.into(), translation: translation.into(), articulation };
    let (k, v, frames) = py.detach(|| (h.keypoints(&pose), h.vertices(&pose), h.joint_frames(&pose)));
    let d = PyDict::new(py);
    d.set_item("keypoints", PyArray1::from_vec(py, k.iter().flat_map(|p| [p.x, p.y, p.z]).collect()).reshape([21, 3])?)?;
    let nv = v.len();
    d.set_item("vertices", PyArray1::from_vec(py, v.iter().flat_map(|p| [p.x, p.y, p.z]).collect()).reshape([nv, 3])?)?;
    let nj = frames.len();
    let flat: Vec<f64> = frames
        .iter()
        .flat_map(|f| {
            let m = f.to_homogeneous();
            (0..16).map(move |i| m[(i / 4, i % 4)])
        })
        .collect();
    d.set_item("joint_frames", PyArray1::from_vec(py, flat).reshape([nj, 4, 4])?)?;
    Ok(d)
}

/// Fit a hand model to tracked keypoints (N×21×3, NaN = missing) with confidences (N×21).
#[pyfunction]
#[pyo3(signature = (keypoints, confidence=None, model="open", side="right", fps=30.0, sequence=true))]
fn fit_hand<'py>(
    py: Python<'py>,
    keypoints: PyReadonlyArray3<'py, f64>,
    confidence: Option<PyReadonlyArray2<'py, f64>>,
    model: &str,
    side: &str,
    fps: f64,
    sequence: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let shape = keypoints.shape().to_vec();
    if shape.len() != 3 || shape[1] != 21 || shape[2] != 3 {
        return Err(invalid(format!("keypoints: shape {shape:?}, expected (N, 21, 3)")));
    }
    let k: Vec<f64> = keypoints.as_array().iter().copied().collect();
    let c: Option<Vec<f64>> = match &confidence {
        Some(c) => {
            if c.shape() != [shape[0], 21] {
                return Err(invalid(format!("confidence: shape {:?}, expected ({}, 21)", c.shape(), shape[0])));
            }
            Some(c.as_array().iter().copied().collect())
        }
        None => None,
    };
    let h = py.detach(|| load_hand(model, side))?;
    let r = py.detach(|| ik::fit_arrays(&h, &k, c.as_deref(), fps, sequence, &ik::IkConfig::default()));
    let n = r.frames;
    let d = PyDict::new(py);
    d.set_item("global_rotation", PyArray1::from_vec(py, r.global).reshape([n, 3])?)?;
    d.set_item("translation", PyArray1::from_vec(py, r.translation).reshape([n, 3])?)?;
    d.set_item("articulation", PyArray1::from_vec(py, r.articulation).reshape([n, r.num_articulation])?)?;
    d.set_item("mean_error", PyArray1::from_vec(py, r.mean_error))?;
    d.set_item("observed", PyArray1::from_vec(py, r.observed))?;
    Ok(d)
}

/// Add this module's functions to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(hand_model_info, m)?)?;
    m.add_function(wrap_pyfunction!(hand_forward, m)?)?;
    m.add_function(wrap_pyfunction!(fit_hand, m)?)?;
    Ok(())
}
