//! # hoiprior-py (`hoiprior._native`)
//!
//! Thin PyO3 bindings over `hoiprior-datasets`: each function converts its arguments, releases
//! the GIL, calls one Rust function, and maps errors in one place ([`to_py_err`]). The Python
//! package `hoiprior` (python/hoiprior) wraps the results in typed classes.
//! Does not: hold state, cache episodes, or duplicate any logic of the Rust crates.

use hoiprior_datasets::{DatasetError, arrays, fixtures, inspect, load_episode, mcap_io};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

pyo3::create_exception!(_native, HoipriorError, pyo3::exceptions::PyException, "Base class of hoiprior errors.");
pyo3::create_exception!(_native, InvalidInputError, HoipriorError, "A field is missing or has a wrong shape, type or value.");
pyo3::create_exception!(_native, CorruptFileError, HoipriorError, "A container is corrupt or truncated.");
pyo3::create_exception!(_native, UnknownSourceError, HoipriorError, "The path is not a supported episode source.");
pyo3::create_exception!(_native, NeedsInputError, HoipriorError, "The source needs a user-supplied file (e.g. MANO) or a conversion.");

/// The one place Rust errors become Python exceptions.
fn to_py_err(e: DatasetError) -> PyErr {
    let msg = e.to_string();
    match e {
        DatasetError::Io { source, .. } if source.kind() == std::io::ErrorKind::NotFound => {
            pyo3::exceptions::PyFileNotFoundError::new_err(msg)
        }
        DatasetError::Io { .. } => pyo3::exceptions::PyOSError::new_err(msg),
        DatasetError::Invalid { .. } => InvalidInputError::new_err(msg),
        DatasetError::Corrupt { .. } => CorruptFileError::new_err(msg),
        DatasetError::UnknownSource { .. } => UnknownSourceError::new_err(msg),
        DatasetError::NeedsInput { .. } => NeedsInputError::new_err(msg),
    }
}

fn hand_dict<'py>(py: Python<'py>, h: arrays::HandArrays, n: usize) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("keypoints", PyArray1::from_vec(py, h.keypoints).reshape([n, 21, 3])?)?;
    d.set_item("confidence", PyArray1::from_vec(py, h.confidence).reshape([n, 21])?)?;
    d.set_item("wrist", PyArray1::from_vec(py, h.wrist).reshape([n, 4, 4])?)?;
    Ok(d)
}

/// Load any supported source. Returns a dict: `meta_json`, `timestamps_ns` (N,), `left`/`right`
/// (`keypoints` N×21×3, `confidence` N×21, `wrist` N×4×4), `camera_poses` N×4×4,
/// `object_poses` {uid: N×4×4}. NaN marks missing values.
#[pyfunction]
fn load_episode_arrays<'py>(py: Python<'py>, path: PathBuf) -> PyResult<Bound<'py, PyDict>> {
    let (meta, a) = py
        .detach(|| {
            let loaded = load_episode(&path)?;
            let meta = serde_json::to_string(&loaded.episode.meta).expect("meta serializes");
            Ok::<_, DatasetError>((meta, arrays::episode_arrays(&loaded)))
        })
        .map_err(to_py_err)?;
    let n = a.frames;
    let d = PyDict::new(py);
    d.set_item("meta_json", meta)?;
    d.set_item("timestamps_ns", PyArray1::from_vec(py, a.timestamps_ns))?;
    d.set_item("left", hand_dict(py, a.left, n)?)?;
    d.set_item("right", hand_dict(py, a.right, n)?)?;
    d.set_item("camera_poses", PyArray1::from_vec(py, a.camera_poses).reshape([n, 4, 4])?)?;
    let objs = PyDict::new(py);
    for (uid, v) in a.object_poses {
        objs.set_item(uid, PyArray1::from_vec(py, v).reshape([n, 4, 4])?)?;
    }
    d.set_item("object_poses", objs)?;
    Ok(d)
}

/// `hoi inspect --json` as a JSON string.
#[pyfunction]
fn inspect_json(py: Python<'_>, path: PathBuf) -> PyResult<String> {
    let r = py.detach(|| inspect::inspect(&path)).map_err(to_py_err)?;
    Ok(serde_json::to_string(&r).expect("report serializes"))
}

/// Convert any supported source to a canonical MCAP recording (temp file + rename).
#[pyfunction]
fn convert(py: Python<'_>, path: PathBuf, out: PathBuf) -> PyResult<()> {
    py.detach(|| load_episode(&path).and_then(|l| mcap_io::write_episode_file(&l, &out))).map_err(to_py_err)
}

/// Generated JSON Schemas of every MCAP channel: {schema name: JSON text}.
#[pyfunction]
fn channel_schemas(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    for s in hoiprior_schemas::channel_schemas() {
        d.set_item(s.name, serde_json::to_string(&s.schema).expect("schema serializes"))?;
    }
    Ok(d)
}

/// Write a generated EgoDex-layout file (`frames` frames; `millimetres` writes a unit mix-up).
#[pyfunction]
#[pyo3(signature = (path, frames=90, confidences=true, millimetres=false))]
fn write_egodex_fixture(py: Python<'_>, path: PathBuf, frames: usize, confidences: bool, millimetres: bool) -> PyResult<()> {
    let fx = fixtures::EgodexFixture { frames, confidences, attributes: true, scale: if millimetres { 1000.0 } else { 1.0 } };
    py.detach(|| fixtures::write_egodex(&path, &fx))
        .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: cannot write fixture: {e}", path.display())))
}

/// Write a generated flattened GRAB sequence with `frames` frames.
#[pyfunction]
#[pyo3(signature = (path, frames=240))]
fn write_grab_fixture(py: Python<'_>, path: PathBuf, frames: usize) -> PyResult<()> {
    py.detach(|| fixtures::write_grab_flat(&path, frames))
        .map_err(|e| pyo3::exceptions::PyOSError::new_err(format!("{}: cannot write fixture: {e}", path.display())))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add("SCHEMA_VERSION", hoiprior_schemas::SCHEMA_VERSION)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add("HoipriorError", py.get_type::<HoipriorError>())?;
    m.add("InvalidInputError", py.get_type::<InvalidInputError>())?;
    m.add("CorruptFileError", py.get_type::<CorruptFileError>())?;
    m.add("UnknownSourceError", py.get_type::<UnknownSourceError>())?;
    m.add("NeedsInputError", py.get_type::<NeedsInputError>())?;
    m.add_function(wrap_pyfunction!(load_episode_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(inspect_json, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(channel_schemas, m)?)?;
    m.add_function(wrap_pyfunction!(write_egodex_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(write_grab_fixture, m)?)?;
    Ok(())
}
