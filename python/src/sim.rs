//! Simulation of a grasp (`hoiprior_core::sim`): the GraspTTA and the strict protocol, and the
//! collision pieces and mass properties exactly as simulated, for a second engine.

use crate::errors::{invalid, py_err};
use crate::hands::parse_side;
use crate::stages::mesh_of;
use hoiprior_core::hand::ModelSpec;
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::sim::{self, HAND_CELL_M, SimConfig, SimHand, SimObject};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

/// The config of protocol `name` (`"grasptta"` or `"strict"`) with the fields of `overrides`
/// (a JSON object of [`SimConfig`] fields; unknown fields are an error) replaced.
fn protocol_config(name: &str, overrides: &str) -> PyResult<SimConfig> {
    let base = match name {
        "grasptta" => SimConfig::default(),
        "strict" => SimConfig::strict(),
        other => return Err(invalid(format!("protocol must be \"grasptta\" or \"strict\", got {other:?}"))),
    };
    let mut value = serde_json::to_value(&base).expect("SimConfig serializes");
    let extra: serde_json::Value = serde_json::from_str(overrides).map_err(|e| invalid(format!("config: {e}")))?;
    let serde_json::Value::Object(extra) = extra else {
        return Err(invalid("config: expected a JSON object of simulation fields"));
    };
    if let serde_json::Value::Object(fields) = &mut value {
        fields.extend(extra);
    }
    let cfg: SimConfig = serde_json::from_value(value).map_err(|e| invalid(format!("config: {e}")))?;
    cfg.validate().map_err(py_err)?;
    Ok(cfg)
}

/// Part labels of the hand's vertices: `parts` as given, or the bones of hand model
/// `model`/`side` (its vertex count must match the mesh's).
fn hand_parts(parts: Option<PyReadonlyArray1<'_, i64>>, hand: &TriMesh, model: &str, side: &str) -> PyResult<Vec<u32>> {
    let n = hand.vertices.len();
    let labels = match parts {
        Some(p) => {
            let p = p.as_array();
            if let Some(bad) = p.iter().find(|&&x| x < 0 || x > u32::MAX as i64) {
                return Err(invalid(format!("parts: label {bad} is not a part index")));
            }
            p.iter().map(|&x| x as u32).collect::<Vec<u32>>()
        }
        None => {
            let side = parse_side(side)?;
            let h = ModelSpec::parse(model).and_then(|m| m.load(side)).map_err(py_err)?;
            sim::skinned_parts(&h)
        }
    };
    if labels.len() != n {
        return Err(invalid(format!("parts: {} labels for {n} hand vertices (model {model:?} or explicit parts)", labels.len())));
    }
    Ok(labels)
}

/// A 4×4 `T_world_from_object` (rigid; the rotation is re-orthonormalized) as an isometry.
fn isometry(m: &PyReadonlyArray2<'_, f64>) -> PyResult<Isometry3<f64>> {
    if m.shape() != [4, 4] {
        return Err(invalid(format!("world_from_object: shape {:?}, expected (4, 4)", m.shape())));
    }
    let a = m.as_array();
    let h = Matrix4::from_fn(|r, c| a[[r, c]]);
    if h.iter().any(|x| !x.is_finite()) {
        return Err(invalid("world_from_object: non-finite entry"));
    }
    let r: Matrix3<f64> = h.fixed_view::<3, 3>(0, 0).into();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&r));
    Ok(Isometry3::from_parts(Translation3::new(h[(0, 3)], h[(1, 3)], h[(2, 3)]), rot))
}

/// Simulate one grasp under protocol `"grasptta"` (the default config: gravity −z, friction 3,
/// 35 steps) or `"strict"` (six gravity directions, 1 s, friction 0.5): the hand (world) as
/// convex pieces split by `parts` (default: the bones of `model`), fixed; the object (its own
/// frame) at `world_from_object`, dynamic. `config_json` overrides protocol fields. Returns the
/// result as JSON: `protocol`, `holds`, `displacements_m` (one per gravity direction),
/// `max_displacement_m`, `gravity_directions`, `failed_directions`, `steps`, `hulls`, `config`.
#[pyfunction]
#[pyo3(signature = (hand_vertices, hand_faces, object_vertices, object_faces, world_from_object, parts=None, protocol="grasptta", config_json="{}", model="open", side="right"))]
#[allow(clippy::too_many_arguments)]
fn simulate_grasp<'py>(
    py: Python<'py>,
    hand_vertices: PyReadonlyArray2<'py, f64>,
    hand_faces: PyReadonlyArray2<'py, i64>,
    object_vertices: PyReadonlyArray2<'py, f64>,
    object_faces: PyReadonlyArray2<'py, i64>,
    world_from_object: PyReadonlyArray2<'py, f64>,
    parts: Option<PyReadonlyArray1<'py, i64>>,
    protocol: &str,
    config_json: &str,
    model: &str,
    side: &str,
) -> PyResult<String> {
    let cfg = protocol_config(protocol, config_json)?;
    let hand = mesh_of(&hand_vertices, &hand_faces, "hand")?;
    let object = mesh_of(&object_vertices, &object_faces, "object")?;
    let pose = isometry(&world_from_object)?;
    let labels = hand_parts(parts, &hand, model, side)?;
    let out = py.detach(|| -> Result<serde_json::Value, hoiprior_core::CoreError> {
        if protocol == "strict" {
            let r = sim::simulate_grasp_strict(&hand, &labels, &object, &pose, &cfg)?;
            Ok(serde_json::json!({
                "protocol": protocol, "holds": r.holds, "displacements_m": r.displacements_m,
                "max_displacement_m": r.max_displacement_m, "gravity_directions": sim::STRICT_GRAVITY_DIRECTIONS.map(|d| {
                    let g = cfg.gravity_m_s2.iter().map(|c| c * c).sum::<f64>().sqrt() / 9.81;
                    d.map(|c| c * g)
                }),
                "failed_directions": r.failed_directions, "steps": r.steps, "hulls": r.hulls, "config": cfg,
            }))
        } else {
            let r = sim::simulate_grasp(&hand, &labels, &object, &pose, &cfg)?;
            Ok(serde_json::json!({
                "protocol": protocol, "holds": r.success, "displacements_m": [r.displacement_m],
                "max_displacement_m": r.displacement_m, "gravity_directions": [cfg.gravity_m_s2],
                "failed_directions": if r.success { vec![] } else { vec![0] }, "steps": r.steps, "hulls": r.hulls, "config": cfg,
            }))
        }
    });
    Ok(out.map_err(py_err)?.to_string())
}

fn pieces_list<'py>(py: Python<'py>, pieces: &[Vec<Vector3<f64>>]) -> PyResult<Bound<'py, PyList>> {
    let arrays = pieces
        .iter()
        .map(|p| PyArray1::from_vec(py, p.iter().flat_map(|v| [v.x, v.y, v.z]).collect()).reshape([p.len(), 3]))
        .collect::<PyResult<Vec<_>>>()?;
    PyList::new(py, arrays)
}

/// The collision pieces and mass properties the simulation uses: `hand_pieces` (list of K×3
/// vertex arrays, world frame, each a convex hull; split by `parts` as [`simulate_grasp`]
/// does), `object_pieces` (object frame), `object_mass` (JSON: `mass_kg`, `center_of_mass`,
/// `inertia`, `principal_inertia`, `principal_axes` `[x, y, z, w]`) at `mass_kg`,
/// `hand_cell_m`, `object_decomposed`.
#[pyfunction]
#[pyo3(signature = (hand_vertices, hand_faces, object_vertices, object_faces, parts=None, max_convex_hulls=16, mass_kg=1.0, model="open", side="right"))]
#[allow(clippy::too_many_arguments)]
fn sim_collision_pieces<'py>(
    py: Python<'py>,
    hand_vertices: PyReadonlyArray2<'py, f64>,
    hand_faces: PyReadonlyArray2<'py, i64>,
    object_vertices: PyReadonlyArray2<'py, f64>,
    object_faces: PyReadonlyArray2<'py, i64>,
    parts: Option<PyReadonlyArray1<'py, i64>>,
    max_convex_hulls: usize,
    mass_kg: f64,
    model: &str,
    side: &str,
) -> PyResult<Bound<'py, PyDict>> {
    if !(mass_kg.is_finite() && mass_kg > 0.0) {
        return Err(invalid(format!("mass_kg must be finite and > 0, got {mass_kg}")));
    }
    let hand = mesh_of(&hand_vertices, &hand_faces, "hand")?;
    let object = mesh_of(&object_vertices, &object_faces, "object")?;
    let labels = hand_parts(parts, &hand, model, side)?;
    let (h, o) = py
        .detach(|| -> Result<_, hoiprior_core::CoreError> {
            Ok((SimHand::convex_pieces(&hand, Some(&labels), HAND_CELL_M)?, SimObject::new(&object, max_convex_hulls)?))
        })
        .map_err(py_err)?;
    let d = PyDict::new(py);
    d.set_item("hand_pieces", pieces_list(py, &h.piece_vertices().unwrap_or_default())?)?;
    d.set_item("object_pieces", pieces_list(py, &o.piece_vertices())?)?;
    d.set_item("object_mass", serde_json::to_string(&o.mass_properties(mass_kg)).expect("mass serializes"))?;
    d.set_item("object_decomposed", o.decomposed())?;
    d.set_item("hand_cell_m", HAND_CELL_M)?;
    Ok(d)
}

/// The config of protocol `name` (`"grasptta"` or `"strict"`) as JSON, with
/// `gravity_directions` (the strict protocol's six, or the default's one).
#[pyfunction]
fn sim_protocol(name: &str) -> PyResult<String> {
    let cfg = protocol_config(name, "{}")?;
    let dirs: Vec<[f64; 3]> = if name == "strict" { sim::STRICT_GRAVITY_DIRECTIONS.to_vec() } else { vec![cfg.gravity_m_s2] };
    let mut v = serde_json::to_value(&cfg).expect("SimConfig serializes");
    v["gravity_directions"] = serde_json::json!(dirs);
    Ok(v.to_string())
}

/// The truth grasp of synthetic episode `index` of `seed` (as the `synthetic` source generates
/// it, without rendering): at the grasping hand's first transition frame, the open hand's posed
/// mesh (`hand_vertices`, world; `hand_faces`; `parts`, its bones), the target object's mesh
/// (`object_vertices`, object frame; `object_faces`) and `world_from_object` (4×4), plus `side`,
/// `frame`, `target`, `style`. `InvalidInputError` when the episode has no transition.
#[pyfunction]
#[pyo3(signature = (seed=0, index=0))]
fn synth_truth_grasp(py: Python<'_>, seed: u64, index: usize) -> PyResult<Bound<'_, PyDict>> {
    use hoiprior_core::hand::HandModel as _;
    let grasp = py.detach(|| {
        let cfg = hoiprior_datasets::synth::SynthConfig { render: false, ..Default::default() };
        let truth = hoiprior_datasets::synth::generate(seed, index, &cfg).truth;
        let found = truth.transitions.iter().find_map(|(side, t)| t.first().map(|&f| (side.clone(), f)));
        let (side_name, frame) = found.ok_or_else(|| format!("synthetic episode {seed}/{index}: no transition"))?;
        let side = match side_name.as_str() {
            "left" => hoiprior_schemas::Side::Left,
            _ => hoiprior_schemas::Side::Right,
        };
        let hand = hoiprior_core::hand::open::open_hand_cached(side);
        let hp = truth
            .hand_poses
            .get(&side_name)
            .and_then(|p| p.get(frame))
            .ok_or_else(|| format!("{side_name} hand: no pose at frame {frame}"))?;
        let object = truth.target_object().ok_or_else(|| format!("unknown target object {:?}", truth.target))?;
        let op = truth
            .object_poses
            .get(&truth.target)
            .and_then(|p| p.get(frame))
            .ok_or_else(|| format!("{}: no pose at frame {frame}", truth.target))?;
        let q = op.rotation_wxyz;
        let pose = Isometry3::from_parts(
            Translation3::from(Vector3::from(op.translation)),
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])),
        );
        let verts = hand.vertices(&hp.pose());
        Ok::<_, String>((
            side_name,
            frame,
            truth.target.clone(),
            truth.style.clone(),
            verts,
            hand.faces().to_vec(),
            sim::skinned_parts(hand),
            object.mesh(),
            pose,
        ))
    });
    let (side, frame, target, style, verts, faces, parts, object, pose) = grasp.map_err(invalid)?;
    let d = PyDict::new(py);
    let flat = |v: Vec<[f64; 3]>| v.into_iter().flatten().collect::<Vec<f64>>();
    let nv = verts.len();
    d.set_item("hand_vertices", PyArray1::from_vec(py, flat(verts.iter().map(|p| [p.x, p.y, p.z]).collect())).reshape([nv, 3])?)?;
    let nf = faces.len();
    d.set_item("hand_faces", PyArray1::from_vec(py, faces.into_iter().flatten().map(i64::from).collect()).reshape([nf, 3])?)?;
    d.set_item("parts", PyArray1::from_vec(py, parts.into_iter().map(i64::from).collect()))?;
    let no = object.vertices.len();
    d.set_item("object_vertices", PyArray1::from_vec(py, flat(object.vertices)).reshape([no, 3])?)?;
    let nt = object.triangles.len();
    d.set_item("object_faces", PyArray1::from_vec(py, object.triangles.into_iter().flatten().map(i64::from).collect()).reshape([nt, 3])?)?;
    let h = pose.to_homogeneous();
    d.set_item("world_from_object", PyArray1::from_vec(py, (0..16).map(|i| h[(i / 4, i % 4)]).collect()).reshape([4, 4])?)?;
    d.set_item("side", side)?;
    d.set_item("frame", frame)?;
    d.set_item("target", target)?;
    d.set_item("style", style)?;
    Ok(d)
}

/// Add this module's functions to `m`.
pub(crate) fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate_grasp, m)?)?;
    m.add_function(wrap_pyfunction!(sim_collision_pieces, m)?)?;
    m.add_function(wrap_pyfunction!(sim_protocol, m)?)?;
    m.add_function(wrap_pyfunction!(synth_truth_grasp, m)?)?;
    Ok(())
}
