//! # hoiprior-py (`hoiprior._native`)
//!
//! Thin PyO3 bindings over the hoiprior crates (datasets, stages, the job runner): each function converts its arguments, releases
//! the GIL, calls one Rust function, and maps errors in one place ([`to_py_err`]). The Python
//! package `hoiprior` (python/hoiprior) wraps the results in typed classes.
//! Does not: hold state, cache episodes, or duplicate any logic of the Rust crates.

use hoiprior_core::hand::{HandModel, HandPose, ModelSpec, SkinnedHand, ik};
use hoiprior_core::stage::Stage as _;
use hoiprior_datasets::{DatasetError, arrays, fixtures, inspect, load_episode, mcap_io};
use hoiprior_schemas::Side;
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use std::path::PathBuf;

pyo3::create_exception!(_native, HoipriorError, pyo3::exceptions::PyException, "Base class of hoiprior errors.");
pyo3::create_exception!(_native, InvalidInputError, HoipriorError, "A field is missing or has a wrong shape, type or value.");
pyo3::create_exception!(_native, CorruptFileError, HoipriorError, "A container is corrupt or truncated.");
pyo3::create_exception!(_native, UnknownSourceError, HoipriorError, "The path is not a supported episode source.");
pyo3::create_exception!(_native, NeedsInputError, HoipriorError, "The source needs a user-supplied file (e.g. MANO) or a conversion.");

/// Stage errors are invalid input (a bad config field or mismatched arrays).
fn stage_err(e: hoiprior_transitions::Error) -> PyErr {
    InvalidInputError::new_err(e.to_string())
}

/// Lift errors: dataset errors keep their class; config and provider problems are invalid
/// input; an episode that cannot be lifted raises the base class.
fn lift_err(e: hoiprior_lift::LiftError) -> PyErr {
    use hoiprior_lift::LiftError as L;
    match e {
        L::Dataset(d) => to_py_err(d),
        L::Config(_) | L::Provider { .. } => InvalidInputError::new_err(e.to_string()),
        L::Frames { .. } => NeedsInputError::new_err(e.to_string()),
        L::Episode { .. } | L::Object(_) | L::NoDepthAt { .. } | L::NothingLifted { .. } => HoipriorError::new_err(e.to_string()),
    }
}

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

fn hand_err(e: hoiprior_core::CoreError) -> PyErr {
    InvalidInputError::new_err(e.to_string())
}

fn parse_side(side: &str) -> PyResult<Side> {
    match side {
        "left" => Ok(Side::Left),
        "right" => Ok(Side::Right),
        other => Err(pyo3::exceptions::PyValueError::new_err(format!("side must be \"left\" or \"right\", got {other:?}"))),
    }
}

fn load_hand(model: &str, side: &str) -> PyResult<SkinnedHand> {
    let side = parse_side(side)?;
    ModelSpec::parse(model).and_then(|m| m.load(side)).map_err(hand_err)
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
        return Err(InvalidInputError::new_err(format!(
            "articulation has {} values, model {} takes {}",
            articulation.len(),
            h.name(),
            h.num_articulation()
        )));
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
        return Err(InvalidInputError::new_err(format!("keypoints: shape {shape:?}, expected (N, 21, 3)")));
    }
    let k: Vec<f64> = keypoints.as_array().iter().copied().collect();
    let c: Option<Vec<f64>> = match &confidence {
        Some(c) => {
            if c.shape() != [shape[0], 21] {
                return Err(InvalidInputError::new_err(format!("confidence: shape {:?}, expected ({}, 21)", c.shape(), shape[0])));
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
    let cfg = hoiprior_transitions::config_from_json(config_json).map_err(stage_err)?;
    let report = py.detach(|| {
        let left = arrays::hand_frames(&ts, Side::Left, &lk, &lc).map_err(to_py_err)?;
        let right = arrays::hand_frames(&ts, Side::Right, &rk, &rc).map_err(to_py_err)?;
        let mut input = hoiprior_transitions::Input { timestamps_ns: &ts, fps_hint: fps, left: &left, right: &right };
        let mut rep = hoiprior_core::stage::Collect::default();
        let out = hoiprior_transitions::Transitions::run(&cfg, &mut input, &mut rep).map_err(stage_err)?;
        let key = hoiprior_transitions::Transitions::run_key(&cfg, &input);
        Ok::<_, PyErr>(out.report(episode_id, rep.0, key))
    })?;
    Ok(serde_json::to_string(&report).expect("report serializes"))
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
        Ok(serde_json::to_string(&ep.truth).expect("truth serializes"))
    })
    .map_err(to_py_err)
}

/// Run the `lift` stage on the episode file at `path` and write its outputs into `out_dir`.
/// `transitions`: `[(hand, frame)]` to lift, or `None` for the ones the `transitions` stage
/// detects (default config). Returns `summary.json` as JSON.
#[pyfunction]
#[pyo3(signature = (path, out_dir, config_json="{}", transitions=None))]
fn lift(py: Python<'_>, path: PathBuf, out_dir: PathBuf, config_json: &str, transitions: Option<Vec<(String, usize)>>) -> PyResult<String> {
    let cfg = hoiprior_lift::config_from_json(config_json).map_err(lift_err)?;
    let transitions =
        transitions.map(|t| t.into_iter().map(|(s, f)| parse_side(&s).map(|s| (s, f))).collect::<PyResult<Vec<_>>>()).transpose()?;
    let report = py.detach(|| {
        let loaded = load_episode(&path).map_err(to_py_err)?;
        let (out, key) =
            hoiprior_jobs::pipeline::lift_episode(&path, &loaded, &cfg, transitions, &mut hoiprior_core::stage::Collect::default())
                .map_err(pipeline_err)?;
        hoiprior_lift::files::write(&out_dir, &loaded, &out, key).map_err(lift_err)
    })?;
    Ok(serde_json::to_string(&report).expect("report serializes"))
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
        Ok(serde_json::to_string(&ep.truth).expect("truth serializes"))
    })
    .map_err(to_py_err)
}

/// Align errors: config problems are invalid input, unreadable files need input; the rest
/// raise the base class.
fn align_err(e: hoiprior_align::AlignError) -> PyErr {
    use hoiprior_align::AlignError as A;
    match e {
        A::Config(_) | A::Contact(hoiprior_core::contact::ContactError::Config(_)) => InvalidInputError::new_err(e.to_string()),
        A::Dataset(d) => to_py_err(d),
        A::Input { .. } => NeedsInputError::new_err(e.to_string()),
        A::Contact(_) | A::Episode { .. } => HoipriorError::new_err(e.to_string()),
    }
}

fn prior_err(e: hoiprior_datasets::prior::PriorError) -> PyErr {
    use hoiprior_datasets::prior::PriorError as X;
    match e {
        X::Config(_) => InvalidInputError::new_err(e.to_string()),
        X::File { ref reason, .. } if reason.contains("no such file") => pyo3::exceptions::PyFileNotFoundError::new_err(e.to_string()),
        X::File { .. } | X::SchemaVersion { .. } => CorruptFileError::new_err(e.to_string()),
    }
}

fn export_err(e: hoiprior_export::ExportError) -> PyErr {
    use hoiprior_export::ExportError as X;
    match e {
        X::Prior(p) => prior_err(p),
        X::Episode { .. } => HoipriorError::new_err(e.to_string()),
    }
}

fn pipeline_err(e: hoiprior_jobs::pipeline::PipelineError) -> PyErr {
    use hoiprior_jobs::pipeline::PipelineError as P;
    match e {
        P::Dataset(d) => to_py_err(d),
        P::Lift { source, .. } => lift_err(source),
        P::Align { source, .. } => align_err(source),
        P::Export { source, .. } => export_err(source),
        P::Input { .. } => NeedsInputError::new_err(e.to_string()),
        P::Transitions { .. } | P::Propagate { .. } => HoipriorError::new_err(e.to_string()),
    }
}

/// Transitions → align → propagate → export on one episode, added to the dataset at `out_dir`.
/// `object`: `episode` or a `hoi lift` folder. `config_json`: `{transitions, align, propagate,
/// export}` sections, each optional. Returns `{file, row, propagate}` as JSON.
#[pyfunction]
#[pyo3(signature = (path, out_dir, object="episode", model="open", config_json="{}"))]
fn export_episode(py: Python<'_>, path: PathBuf, out_dir: PathBuf, object: &str, model: &str, config_json: &str) -> PyResult<String> {
    use hoiprior_jobs::pipeline::{Objects, Settings, prior_episode};
    let s = Settings::from_json(config_json, model).map_err(|e| InvalidInputError::new_err(format!("config: {e}")))?;
    let objects = if object == "episode" { Objects::Episode } else { Objects::Lifted(PathBuf::from(object)) };
    let r = py.detach(|| prior_episode(&path, &objects, &s, &out_dir)).map_err(pipeline_err)?;
    Ok(serde_json::json!({ "file": r.added.file, "row": r.added.row, "propagate": r.reports, "warnings": r.warnings }).to_string())
}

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
    let g = py.detach(|| hoiprior_datasets::prior::read_grasp(&path, side, part, fields.as_deref())).map_err(prior_err)?;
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
    use hoiprior_align::files::{ObjectSource, align_files, parse_pose};
    let cfg = hoiprior_align::config_from_json(config_json).map_err(align_err)?;
    let src = if object.as_os_str() == "episode" {
        ObjectSource::Episode
    } else if object.is_dir() {
        ObjectSource::Lifted(object)
    } else {
        let pose = pose.ok_or_else(|| InvalidInputError::new_err("object is a mesh file: give pose=\"x,y,z,qw,qx,qy,qz\""))?;
        let frame = frame.ok_or_else(|| InvalidInputError::new_err("object is a mesh file: give frame="))?;
        let side = parse_side(hand)?;
        ObjectSource::Mesh { path: object, pose: parse_pose(&pose).map_err(align_err)?, frame, hand: side }
    };
    let report = py.detach(|| align_files(&path, &src, model, &cfg, out_dir.as_deref())).map_err(align_err)?;
    Ok(serde_json::to_string(&report).expect("report serializes"))
}

fn mesh_of(vertices: &PyReadonlyArray2<'_, f64>, faces: &PyReadonlyArray2<'_, i64>, what: &str) -> PyResult<hoiprior_core::mesh::TriMesh> {
    if vertices.shape()[1] != 3 || faces.shape()[1] != 3 {
        return Err(InvalidInputError::new_err(format!("{what}: vertices must be (N, 3) and faces (M, 3)")));
    }
    let n = vertices.shape()[0] as i64;
    let v = vertices.as_array();
    let f = faces.as_array();
    let mut tris = Vec::with_capacity(f.nrows());
    for r in f.rows() {
        if r.iter().any(|&i| i < 0 || i >= n) {
            return Err(InvalidInputError::new_err(format!("{what}: a face index is outside 0..{n}")));
        }
        tris.push([r[0] as u32, r[1] as u32, r[2] as u32]);
    }
    Ok(hoiprior_core::mesh::TriMesh { vertices: v.rows().into_iter().map(|r| [r[0], r[1], r[2]]).collect(), triangles: tris })
}

fn solid_of(
    vertices: &PyReadonlyArray2<'_, f64>,
    faces: &PyReadonlyArray2<'_, i64>,
    what: &str,
) -> PyResult<hoiprior_core::metrics::Solid> {
    let mesh = mesh_of(vertices, faces, what)?;
    hoiprior_core::metrics::Solid::new(&mesh, nalgebra::Isometry3::identity())
        .map_err(|e| InvalidInputError::new_err(format!("{what}: {e}")))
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
        return Err(InvalidInputError::new_err("points must be (N, 3)"));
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
        return Err(InvalidInputError::new_err(format!("fingerpad {name}: a vertex id is outside 0..{n}")));
    }
    if !(contact_threshold_m > 0.0 && voxel_pitch_m > 0.0) {
        return Err(InvalidInputError::new_err("contact_threshold_m and voxel_pitch_m must be positive"));
    }
    let cfg = hoiprior_core::metrics::MetricsConfig { contact_threshold_m, voxel_pitch_m };
    let verts: Vec<nalgebra::Vector3<f64>> = hand.vertices.iter().map(|v| nalgebra::Vector3::from(*v)).collect();
    let m = py
        .detach(|| hoiprior_core::metrics::hand_object(&verts, &hand.triangles, &pads, &object, &cfg))
        .map_err(|e| InvalidInputError::new_err(format!("hand: {e}")))?;
    Ok(serde_json::to_string(&m).expect("metrics serialize"))
}

/// Job-runner errors: a bad job file is invalid input; the rest raise the base class.
fn job_err(e: hoiprior_jobs::JobError) -> PyErr {
    match e {
        hoiprior_jobs::JobError::Spec(_) => InvalidInputError::new_err(e.to_string()),
        hoiprior_jobs::JobError::Dataset(d) => to_py_err(d),
        _ => HoipriorError::new_err(e.to_string()),
    }
}

/// A job run's driver, for executors written in Python (`hoiprior.ray_executor`): it plans,
/// hands out units (JSON), records results (the catalog's one writer) and publishes the dataset.
#[pyclass(unsendable)]
struct JobDriver {
    spec: hoiprior_jobs::spec::JobSpec,
    driver: Option<hoiprior_jobs::driver::Driver>,
}

#[pymethods]
impl JobDriver {
    #[new]
    #[pyo3(signature = (job, failed=false, executor="ray", workers=0, progress=false))]
    fn new(py: Python<'_>, job: PathBuf, failed: bool, executor: &str, workers: usize, progress: bool) -> PyResult<Self> {
        let spec = hoiprior_jobs::spec::JobSpec::load(&job).map_err(|e| job_err(e.into()))?;
        let mode = if failed { hoiprior_jobs::engine::Mode::FailedOnly } else { hoiprior_jobs::engine::Mode::All };
        let o = hoiprior_jobs::job::RunOptions { mode, executor: executor.into(), workers, progress };
        let driver = py.detach(|| hoiprior_jobs::job::start(&spec, &o)).map_err(job_err)?;
        Ok(JobDriver { spec, driver: Some(driver) })
    }

    /// The resolved job spec as JSON (what `execute_unit` takes).
    #[getter]
    fn spec_json(&self) -> String {
        serde_json::to_string(&self.spec).expect("spec serializes")
    }

    /// The units with tasks to run, as JSON strings.
    fn pending(&self) -> PyResult<Vec<String>> {
        let d = self.driver.as_ref().ok_or_else(|| HoipriorError::new_err("the run is finished"))?;
        Ok(d.pending().iter().map(|u| serde_json::to_string(u).expect("unit serializes")).collect())
    }

    /// Record one unit's result (JSON from `execute_unit`).
    fn record(&mut self, py: Python<'_>, result_json: &str) -> PyResult<()> {
        let r: hoiprior_jobs::engine::UnitResult =
            serde_json::from_str(result_json).map_err(|e| InvalidInputError::new_err(format!("unit result: {e}")))?;
        let d = self.driver.as_mut().ok_or_else(|| HoipriorError::new_err("the run is finished"))?;
        py.detach(|| d.record(&r)).map_err(job_err)
    }

    /// Finish the run; the summary as JSON.
    fn finish(&mut self, py: Python<'_>) -> PyResult<String> {
        let d = self.driver.take().ok_or_else(|| HoipriorError::new_err("the run is finished"))?;
        let spec = &self.spec;
        let s = py.detach(|| hoiprior_jobs::job::finish(spec, d)).map_err(job_err)?;
        Ok(serde_json::to_string(&s).expect("summary serializes"))
    }
}

/// Execute one unit (JSON) of a job (its spec as JSON) against the job's store: what one Ray
/// task runs. Returns the unit's result as JSON.
#[pyfunction]
fn execute_unit(py: Python<'_>, spec_json: &str, unit_json: &str) -> PyResult<String> {
    py.detach(|| hoiprior_jobs::job::execute_json(spec_json, unit_json)).map_err(job_err)
}

/// Run a job on the local executor; the summary as JSON.
#[pyfunction]
#[pyo3(signature = (job, failed=false, workers=0))]
fn run_job(py: Python<'_>, job: PathBuf, failed: bool, workers: usize) -> PyResult<String> {
    let spec = hoiprior_jobs::spec::JobSpec::load(&job).map_err(|e| job_err(e.into()))?;
    let mode = if failed { hoiprior_jobs::engine::Mode::FailedOnly } else { hoiprior_jobs::engine::Mode::All };
    let o = hoiprior_jobs::job::RunOptions { mode, executor: "local".into(), workers, progress: false };
    let s = py.detach(|| hoiprior_jobs::job::run_local(&spec, &o)).map_err(job_err)?;
    Ok(serde_json::to_string(&s).expect("summary serializes"))
}

/// Stage `qa` on a prior dataset: writes the report folder; returns `report.json` as JSON.
#[pyfunction]
#[pyo3(signature = (dataset, out, config_json="{}", against=None, fail_on=vec![], model="open"))]
fn qa(
    py: Python<'_>,
    dataset: PathBuf,
    out: PathBuf,
    config_json: &str,
    against: Option<PathBuf>,
    fail_on: Vec<String>,
    model: &str,
) -> PyResult<String> {
    let mut cfg: hoiprior_qa::Config =
        serde_json::from_str(config_json).map_err(|e| InvalidInputError::new_err(format!("qa config: {e}")))?;
    cfg.model = model.to_string();
    let r = py
        .detach(|| {
            let mut rep = hoiprior_core::stage::Collect::default();
            hoiprior_qa::write_report(&dataset, &out, &cfg, against.as_deref(), &fail_on, &mut rep)
        })
        .map_err(|e| match e {
            hoiprior_qa::QaError::Config(_) | hoiprior_qa::QaError::Gate { .. } => InvalidInputError::new_err(e.to_string()),
            other => HoipriorError::new_err(other.to_string()),
        })?;
    Ok(serde_json::to_string(&r).expect("report serializes"))
}

fn gen_err(e: hoiprior_generators::GenError) -> PyErr {
    use hoiprior_generators::GenError as G;
    match e {
        G::Config { .. } => InvalidInputError::new_err(e.to_string()),
        G::Data { .. } => InvalidInputError::new_err(e.to_string()),
        G::Checkpoint { .. } => CorruptFileError::new_err(e.to_string()),
        G::Text { .. } => NeedsInputError::new_err(e.to_string()),
    }
}

/// Stage `generators`: train the models of a TOML config; returns the summary as JSON.
#[pyfunction]
fn train(py: Python<'_>, config: PathBuf) -> PyResult<String> {
    let s = py.detach(|| hoiprior_generators::run::train(&config, &mut |_, _, _, _| {})).map_err(gen_err)?;
    Ok(serde_json::to_string(&s).expect("summary serializes"))
}

/// Stage `generators`: validate a checkpoint on a split; `options_json` is a
/// `ValidateOptions` object (every field optional). Returns the report as JSON.
#[pyfunction]
#[pyo3(signature = (checkpoint, data, options_json="{}"))]
fn validate(py: Python<'_>, checkpoint: PathBuf, data: PathBuf, options_json: &str) -> PyResult<String> {
    let opts: hoiprior_generators::run::ValidateOptions =
        serde_json::from_str(options_json).map_err(|e| InvalidInputError::new_err(format!("options: {e}")))?;
    let r = py.detach(|| hoiprior_generators::run::validate(&checkpoint, &data, &opts)).map_err(gen_err)?;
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
    let s = py.detach(|| hoiprior_generators::sample::sample_file(&checkpoint, &object, &req, out.as_deref())).map_err(gen_err)?;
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
    m.add_function(wrap_pyfunction!(align, m)?)?;
    m.add_function(wrap_pyfunction!(signed_distance, m)?)?;
    m.add_function(wrap_pyfunction!(hand_object_metrics, m)?)?;
    m.add_function(wrap_pyfunction!(lift, m)?)?;
    m.add_function(wrap_pyfunction!(write_rendered_synth_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(inspect_json, m)?)?;
    m.add_function(wrap_pyfunction!(convert, m)?)?;
    m.add_function(wrap_pyfunction!(channel_schemas, m)?)?;
    m.add_function(wrap_pyfunction!(write_egodex_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(write_grab_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(hand_model_info, m)?)?;
    m.add_function(wrap_pyfunction!(hand_forward, m)?)?;
    m.add_function(wrap_pyfunction!(fit_hand, m)?)?;
    m.add_function(wrap_pyfunction!(detect_transitions, m)?)?;
    m.add_function(wrap_pyfunction!(write_synth_fixture, m)?)?;
    m.add_function(wrap_pyfunction!(export_episode, m)?)?;
    m.add_function(wrap_pyfunction!(read_prior_grasp, m)?)?;
    m.add_function(wrap_pyfunction!(execute_unit, m)?)?;
    m.add_function(wrap_pyfunction!(run_job, m)?)?;
    m.add_function(wrap_pyfunction!(qa, m)?)?;
    m.add_function(wrap_pyfunction!(train, m)?)?;
    m.add_function(wrap_pyfunction!(validate, m)?)?;
    m.add_function(wrap_pyfunction!(sample, m)?)?;
    m.add_class::<JobDriver>()?;
    Ok(())
}
