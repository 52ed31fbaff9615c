//! Episodes: load any supported source into arrays, inspect, convert to MCAP, the channel
//! schemas, and the generated fixtures (EgoDex, GRAB and synthetic episodes with truth).

use crate::errors::{fixture_err, py_err};
use hoiprior_datasets::{DatasetError, arrays, fixtures, inspect, load_episode, mcap_io};
use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

/// One hand's arrays as a dict: `keypoints` N×21×3, `confidence` N×21, `wrist` N×4×4.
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
        .map_err(py_err)?;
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
    let r = py.detach(|| inspect::inspect(&path)).map_err(py_err)?;
    Ok(serde_json::to_string(&r).expect("report serializes"))
}

/// Convert any supported source to a canonical MCAP recording (temp file + rename).
#[pyfunction]
fn convert(py: Python<'_>, path: PathBuf, out: PathBuf) -> PyResult<()> {
    py.detach(|| load_episode(&path).and_then(|l| mcap_io::write_episode_file(&l, &out))).map_err(py_err)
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
    py.detach(|| fixtures::write_egodex(&path, &fx)).map_err(fixture_err(&path))
}

/// Write a generated flattened GRAB sequence with `frames` frames.
#[pyfunction]
#[pyo3(signature = (path, frames=240))]
fn write_grab_fixture(py: Python<'_>, path: PathBuf, frames: usize) -> PyResult<()> {
    py.detach(|| fixtures::write_grab_flat(&path, frames)).map_err(fixture_err(&path))
}

/// Write synthetic episode `index` of the set `seed` (no images) as MCAP to `path`; returns
/// its ground truth as JSON (test fixture and quick experiments).
#[pyfunction]
#[pyo3(signature = (path, seed=0, index=0, fps=30.0))]
fn write_synth_fixture(py: Python<'_>, path: PathBuf, seed: u64, index: usize, fps: f64) -> PyResult<String> {
    py.detach(|| {
        let cfg = hoiprior_datasets::synth::SynthConfig { fps, frames: (5.0 * fps) as usize, render: false, ..Default::default() };
        let ep = hoiprior_datasets::synth::generate(seed, index, &cfg);
        mcap_io::write_episode_file(&ep.loaded, &path)?;
        Ok::<_, DatasetError>(serde_json::to_string(&ep.truth).expect("truth serializes"))
    })
    .map_err(py_err)
}

/// Write synthetic episode `index` of `seed` with rendered RGB, depth and masks (MCAP) to
/// `path`, at `width`×`height`; returns its ground truth as JSON.
#[pyfunction]
#[pyo3(signature = (path, seed=0, index=0, width=240, height=180))]
fn write_rendered_synth_fixture(py: Python<'_>, path: PathBuf, seed: u64, index: usize, width: u32, height: u32) -> PyResult<String> {
    py.detach(|| {
        let cfg = hoiprior_datasets::synth::SynthConfig { width, height, ..Default::default() };
        let ep = hoiprior_datasets::synth::generate(seed, index, &cfg);
        mcap_io::write_episode_file_with_images(&ep.loaded, &ep.images, &path)?;
        Ok::<_, DatasetError>(serde_json::to_string(&ep.truth).expect("truth serializes"))
    })
    .map_err(py_err)
}

/// Add this module's functions to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(load_episode_arrays, m)?)?;
    m.add_function(wrap_pyfunction!(inspect_json, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(channel_schemas, m)?)?;
    m.add_function(wrap_pyfunction!(write_egodex_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(write_grab_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(write_synth_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(write_rendered_synth_fixture, m)?)?;
    Ok(())
}
