//! Stage `generators`: train the grasp generators, validate a checkpoint, sample grasps.

use crate::errors::{invalid, py_err};
use hoiprior_core::hand::HandPose;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// Stage `generators`: train the models of a TOML config; returns the summary as JSON.
#[pyfunction]
fn train(py: Python<'_>, config: PathBuf) -> PyResult<String> {
    let s = py.detach(|| hoiprior_generators::run::train(&config, &mut |_, _, _, _| {})).map_err(py_err)?;
    Ok(serde_json::to_string(&s).expect("summary serializes"))
}

/// Stage `generators`: validate a checkpoint on a split; `options_json` is a
/// `ValidateOptions` object (every field optional). Returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (checkpoint, data, options_json="{}"))]
fn validate(py: Python<'_>, checkpoint: PathBuf, data: PathBuf, options_json: &str) -> PyResult<String> {
    let opts: hoiprior_generators::run::ValidateOptions =
        serde_json::from_str(options_json).map_err(|e| invalid(format!("options: {e}")))?;
    let r = py.detach(|| hoiprior_generators::run::validate(&checkpoint, &data, &opts)).map_err(py_err)?;
    Ok(serde_json::to_string(&r).expect("report serializes"))
}

/// Stage `generators`: sample grasps of an object mesh; arrays per sample and frame
/// (`keypoints` S×F×21×3, `global_orient` S×F×3, `translation` S×F×3, `articulation` S×F×45,
/// object frame, metres / radians), plus `model` and `intent`; writes an MCAP when `out` is given.
#[pyfunction]
#[pyo3(signature = (checkpoint, object, text, model="flow", samples=4, seed=0, intent=None, out=None))]
#[allow(clippy::too_many_arguments)]
fn sample<'py>(
    py: Python<'py>,
    checkpoint: PathBuf,
    object: PathBuf,
    text: String,
    model: &str,
    samples: usize,
    seed: u64,
    intent: Option<String>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let req = hoiprior_generators::sample::SampleRequest { model: model.into(), text, intent, samples, seed };
    let s = py.detach(|| hoiprior_generators::sample::sample_file(&checkpoint, &object, &req, out.as_deref())).map_err(py_err)?;
    let (n, f) = (s.poses.len(), s.poses.first().map_or(0, Vec::len));
    let flat = |g: &dyn Fn(&HandPose) -> Vec<f64>| -> Vec<f64> { s.poses.iter().flatten().flat_map(g).collect() };
    let d = PyDict::new(py);
    d.set_item("model", &s.model)?;
    d.set_item("intent", &s.intent)?;
    let kp: Vec<f64> = s.keypoints.iter().flatten().flat_map(|k| k.iter().flatten().copied()).collect();
    d.set_item("keypoints", PyArray1::from_vec(py, kp).reshape([n, f, 21, 3])?)?;
    d.set_item("global_orient", PyArray1::from_vec(py, flat(&|p| p.global.iter().copied().collect())).reshape([n, f, 3])?)?;
    d.set_item("translation", PyArray1::from_vec(py, flat(&|p| p.translation.iter().copied().collect())).reshape([n, f, 3])?)?;
    d.set_item("articulation", PyArray1::from_vec(py, flat(&|p| p.articulation.clone())).reshape([n, f, 45])?)?;
    Ok(d)
}

/// Add this module's functions to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(validate, m)?)?;
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    Ok(())
}
