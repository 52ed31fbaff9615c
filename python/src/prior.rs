//! The prior dataset: export one episode through the per-episode chain into a dataset, and
//! read one grasp of a prior file back as arrays.

use crate::errors::{invalid, py_err};
use crate::hands::parse_side;
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// Transitions → align → propagate → export on one episode, added to the dataset at `out_dir`.
/// `object`: `episode` or a `hoi lift` folder. `config_json`: `{transitions, align, propagate,
/// export}` sections, each optional. Returns `{file, row, propagate}` as JSON.
#[pyfunction]
#[pyo3(signature = (path, out_dir, object="episode", model="open", config_json="{}"))]
fn export_episode(py: Python<'_>, path: PathBuf, out_dir: PathBuf, object: &str, model: &str, config_json: &str) -> PyResult<String> {
    use hoiprior_jobs::pipeline::{Objects, Settings, prior_episode};
    let s = Settings::from_json(config_json, model).map_err(|e| invalid(format!("config: {e}")))?;
    let objects = if object == "episode" { Objects::Episode } else { Objects::Lifted(PathBuf::from(object)) };
    let r = py.detach(|| prior_episode(&path, &objects, &s, &out_dir)).map_err(py_err)?;
    Ok(serde_json::json!({ "file": r.added.file, "row": r.added.row, "propagate": r.reports, "warnings": r.warnings }).to_string())
}

/// A prior-file array as a NumPy array of its type and shape.
fn array_to_py<'py>(py: Python<'py>, a: hoiprior_datasets::prior::Array) -> PyResult<Bound<'py, PyAny>> {
    use hoiprior_datasets::prior::Data;
    let shape = a.shape.clone();
    Ok(match a.data {
        Data::F32(v) => PyArray1::from_vec(py, v).reshape(shape)?.into_any(),
        Data::U8(v) => PyArray1::from_vec(py, v).reshape(shape)?.into_any(),
        Data::U32(v) => PyArray1::from_vec(py, v).reshape(shape)?.into_any(),
        Data::I64(v) => PyArray1::from_vec(py, v).reshape(shape)?.into_any(),
    })
}

/// One grasp of a prior file: `{fields: {name: array}, object: {name: array}, id, hand,
/// object_uid, instruction, transition_frame, window_start}`. `part`: `grasp` (the window) or
/// `full`; `fields`: names to read (all when `None`).
#[pyfunction]
#[pyo3(signature = (path, hand="right", part="grasp", fields=None))]
fn read_prior_grasp<'py>(
    py: Python<'py>,
    path: PathBuf,
    hand: &str,
    part: &str,
    fields: Option<Vec<String>>,
) -> PyResult<Bound<'py, PyDict>> {
    let side = parse_side(hand)?;
    let g = py.detach(|| hoiprior_datasets::prior::read_grasp(&path, side, part, fields.as_deref())).map_err(py_err)?;
    let d = PyDict::new(py);
    let f = PyDict::new(py);
    for (k, a) in g.fields {
        f.set_item(k, array_to_py(py, a)?)?;
    }
    let o = PyDict::new(py);
    for (k, a) in g.object_arrays {
        o.set_item(k, array_to_py(py, a)?)?;
    }
    d.set_item("fields", f)?;
    d.set_item("object", o)?;
    d.set_item("id", g.id)?;
    d.set_item("hand", g.hand.as_str())?;
    d.set_item("object_uid", g.object)?;
    d.set_item("instruction", g.instruction)?;
    d.set_item("transition_frame", g.transition_frame)?;
    d.set_item("window_start", g.window_start)?;
    Ok(d)
}

/// Add this module's functions to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(export_episode, m)?)?;
    m.add_function(wrap_pyfunction!(read_prior_grasp, m)?)?;
    Ok(())
}
