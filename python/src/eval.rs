//! The evaluation harnesses (`hoi eval …`, `hoiprior_jobs::eval`): a stage run on every
//! synthetic episode with ground truth in a folder (`<id>.truth.json` beside the episode) and
//! scored against it. Each binding returns the report as JSON, what `hoi eval … --json` prints.
//!
//! Errors: a bad option, or a folder without truth (missing, unreadable or empty), raises
//! `InvalidInputError`; a failure on one episode is in the report's `errors`.

use crate::errors::{invalid, py_err};
use hoiprior_jobs::eval::{self, EvalError};
use hoiprior_transitions::TransitionMode;
use pyo3::prelude::*;
use std::path::PathBuf;

/// Run one evaluation with the GIL released; `f` returns the report as JSON.
fn run_eval(py: Python<'_>, f: impl FnOnce() -> Result<String, EvalError> + Send) -> PyResult<String> {
    py.detach(f).map_err(py_err)
}

/// The modes `mode` names: `paper`, `default`, or `both` (paper, then default).
fn parse_modes(mode: &str) -> PyResult<Vec<TransitionMode>> {
    match mode {
        "both" => Ok(vec![TransitionMode::Paper, TransitionMode::Default]),
        "paper" => Ok(vec![TransitionMode::Paper]),
        "default" => Ok(vec![TransitionMode::Default]),
        other => Err(invalid(format!("mode {other:?}: expected paper, default or both"))),
    }
}

/// `hoi eval transitions DIR`: precision, recall and F1 of transition detection per mode
/// (`paper`, `default` or `both`); a detection within `tolerance` frames of the true transition
/// (or inside the grasp dwell) is correct. Returns `{dir, tolerance_frames, modes: {mode:
/// summary}, errors}` as JSON.
#[pyfunction]
#[pyo3(signature = (dir, mode="both", tolerance=5))]
fn eval_transitions(py: Python<'_>, dir: PathBuf, mode: &str, tolerance: usize) -> PyResult<String> {
    let modes = parse_modes(mode)?;
    run_eval(py, || {
        let r = eval::transitions::eval(&dir, &modes, tolerance)?;
        Ok(serde_json::to_string(&r).expect("report serializes"))
    })
}

/// `hoi eval lift DIR`: shape and pose accuracy of `lift` at each episode's true right-hand
/// transition against the true mesh at its true pose. `config_json`: the lift stage config
/// (unknown fields are an error). Returns `{dir, mesh, rows, groups, errors}` as JSON.
#[pyfunction]
#[pyo3(signature = (dir, config_json="{}"))]
fn eval_lift(py: Python<'_>, dir: PathBuf, config_json: &str) -> PyResult<String> {
    let cfg = hoiprior_lift::config_from_json(config_json).map_err(py_err)?;
    run_eval(py, || {
        let r = eval::lift::eval(&dir, &cfg)?;
        Ok(serde_json::to_string(&r).expect("report serializes"))
    })
}

/// `hoi eval align DIR`: the true object moved by a seeded offset of 30–100 % of
/// `max_offset_mm`, the hand fitted to the tracked keypoints with `pose_noise_rad` articulation
/// noise (default `POSE_NOISE_RAD`) or, with `true_hand`, the true hand pose (the two exclude
/// each other); aligned and scored. `config_json`: the align stage config. Returns the
/// report (`grasps`, before/after penetration, volume and contact, offset errors, `rows`,
/// `errors`) as JSON.
#[pyfunction]
#[pyo3(signature = (dir, config_json="{}", max_offset_mm=30.0, seed=0, pose_noise_rad=None, true_hand=false))]
fn eval_align(
    py: Python<'_>,
    dir: PathBuf,
    config_json: &str,
    max_offset_mm: f64,
    seed: u64,
    pose_noise_rad: Option<f64>,
    true_hand: bool,
) -> PyResult<String> {
    if true_hand && pose_noise_rad.is_some() {
        return Err(invalid("pose_noise_rad and true_hand exclude each other"));
    }
    let noise = pose_noise_rad.unwrap_or(eval::align::POSE_NOISE_RAD);
    if !(noise.is_finite() && noise >= 0.0) {
        return Err(invalid(format!("pose_noise_rad must be a finite number ≥ 0, not {noise}")));
    }
    if !(max_offset_mm.is_finite() && max_offset_mm >= 0.0) {
        return Err(invalid(format!("max_offset_mm must be a finite number ≥ 0, not {max_offset_mm}")));
    }
    let cfg = hoiprior_align::config_from_json(config_json).map_err(py_err)?;
    run_eval(py, || {
        Ok(serde_json::to_string(&eval::align::eval(&dir, &cfg, max_offset_mm / 1000.0, noise, seed, true_hand)?)
            .expect("report serializes"))
    })
}

/// `hoi eval propagate DIR`: the true grasp aligned, then the object carried on the hand's
/// tracked motion; object pose error through manipulation, approach penetration, contacts at the
/// transition, release frame. `config_json`: optional sections `transitions`, `align`,
/// `propagate`, `export`; `model`: the hand model. Returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (dir, config_json="{}", model="open"))]
fn eval_propagate(py: Python<'_>, dir: PathBuf, config_json: &str, model: &str) -> PyResult<String> {
    let s = hoiprior_jobs::pipeline::Settings::from_json(config_json, model).map_err(|e| invalid(format!("config: {e}")))?;
    run_eval(py, || {
        let r = eval::propagate::eval(&dir, &s)?;
        Ok(serde_json::to_string(&r).expect("report serializes"))
    })
}

/// Add this module's functions and the default pose noise to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("POSE_NOISE_RAD", eval::align::POSE_NOISE_RAD)?;
    m.add_function(wrap_pyfunction!(eval_transitions, m)?)?;
    m.add_function(wrap_pyfunction!(eval_lift, m)?)?;
    m.add_function(wrap_pyfunction!(eval_align, m)?)?;
    m.add_function(wrap_pyfunction!(eval_propagate, m)?)?;
    Ok(())
}
