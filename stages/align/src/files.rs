//! The stage on files (the I/O edge `hoi align` and the Python package share): load the
//! episode and the objects (a `hoi lift` output folder, or a mesh file with its pose), run, and
//! write `summary.json` atomically (temporary name, then rename).

use crate::{Align, AlignError, Config, GraspObject, Input};
use hoiprior_core::frames::iso_from_pose;
use hoiprior_core::hand::{HandModel, ModelSpec};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::stage::{Collect, Stage as _};
use hoiprior_datasets::load_episode;
use hoiprior_schemas::align::AlignReport;
use hoiprior_schemas::lift::LiftReport;
use hoiprior_schemas::{Pose, Side};
use std::path::{Path, PathBuf};

/// Where the object comes from.
#[derive(Debug, Clone)]
pub enum ObjectSource {
    /// A `hoi lift` output folder (`summary.json` and its meshes).
    Lifted(PathBuf),
    /// A mesh file (PLY, OBJ or GLB, object frame) with its pose, at one grasp.
    Mesh { path: PathBuf, pose: Pose, frame: usize, hand: Side },
    /// The episode's own object meshes and per-frame poses (HOT3D, GRAB, synthetic): every
    /// frame where a hand touches an object ([`crate::contact_frames`]).
    Episode,
}

fn input_err(path: &Path, reason: String) -> AlignError {
    AlignError::Input { path: path.into(), reason }
}

/// Read a mesh file by its extension.
pub fn read_mesh(path: &Path) -> Result<TriMesh, AlignError> {
    let bytes = std::fs::read(path).map_err(|e| input_err(path, format!("cannot read: {e}")))?;
    let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
    TriMesh::from_format(ext, &bytes).map_err(|e| input_err(path, e.to_string()))
}

/// Parse `x,y,z,qw,qx,qy,qz` (metres, unit quaternion).
pub fn parse_pose(s: &str) -> Result<Pose, AlignError> {
    let bad = |r: String| AlignError::Config(format!("pose {s:?}: {r}"));
    let v: Vec<f64> = s.split(',').map(|p| p.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| bad("not numbers".into()))?;
    if v.len() != 7 {
        return Err(bad("expected 7 numbers x,y,z,qw,qx,qy,qz".into()));
    }
    let n = (v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6]).sqrt();
    if (n - 1.0).abs() > 1e-3 {
        return Err(bad(format!("the quaternion has norm {n:.4}, not 1")));
    }
    Ok(Pose { translation: [v[0], v[1], v[2]], rotation_wxyz: [v[3], v[4], v[5], v[6]] })
}

/// The grasps an object source describes (`loaded`: the episode, for [`ObjectSource::Episode`]).
pub fn grasps(
    src: &ObjectSource,
    loaded: &hoiprior_datasets::LoadedEpisode,
    episode_path: &Path,
    cfg: &Config,
) -> Result<Vec<GraspObject>, AlignError> {
    match src {
        ObjectSource::Episode => {
            let meshes = loaded.parse_meshes(episode_path)?;
            if meshes.is_empty() {
                return Err(input_err(
                    episode_path,
                    "the episode has no object meshes: give --object with a lift folder or a mesh file".into(),
                ));
            }
            Ok(crate::contact_frames(&loaded.episode, &meshes, cfg.contact_frame_distance_m))
        }
        ObjectSource::Lifted(dir) => {
            let p = dir.join("summary.json");
            let text = std::fs::read_to_string(&p).map_err(|e| input_err(&p, format!("cannot read (a `hoi lift` output folder?): {e}")))?;
            let r: LiftReport = serde_json::from_str(&text).map_err(|e| input_err(&p, format!("not a lift summary: {e}")))?;
            r.objects
                .iter()
                .map(|o| {
                    let name = o.mesh.as_ref().ok_or_else(|| input_err(&p, format!("object {} has no mesh file", o.uid)))?;
                    Ok(GraspObject {
                        hand: o.hand,
                        frame: o.frame,
                        uid: o.uid.clone(),
                        mesh: read_mesh(&dir.join(name))?,
                        world_from_object: iso_from_pose(&o.world_from_object),
                    })
                })
                .collect()
        }
        ObjectSource::Mesh { path, pose, frame, hand } => {
            let uid = path.file_stem().and_then(|s| s.to_str()).unwrap_or("object").to_string();
            Ok(vec![GraspObject { hand: *hand, frame: *frame, uid, mesh: read_mesh(path)?, world_from_object: iso_from_pose(pose) }])
        }
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), AlignError> {
    hoiprior_datasets::write_atomic(path, bytes).map_err(|e| input_err(path, e.to_string()))
}

/// Align the episode at `path` against `src` with hand `model` (`open`, `mano:…`,
/// `umetrack:…`); writes `out/summary.json` when given. Returns the report.
pub fn align_files(path: &Path, src: &ObjectSource, model: &str, cfg: &Config, out: Option<&Path>) -> Result<AlignReport, AlignError> {
    let loaded = load_episode(path)?;
    let grasps = grasps(src, &loaded, path, cfg)?;
    align_loaded(&loaded, grasps, model, cfg, out)
}

/// Align `grasps` of an episode already loaded (the caller chose them: `hoiprior_jobs` picks
/// the episode's own objects at the detected transitions); writes `out/summary.json` when
/// given. Returns the report.
pub fn align_loaded(
    loaded: &hoiprior_datasets::LoadedEpisode,
    grasps: Vec<GraspObject>,
    model: &str,
    cfg: &Config,
    out: Option<&Path>,
) -> Result<AlignReport, AlignError> {
    let spec = ModelSpec::parse(model).map_err(|e| AlignError::Config(e.to_string()))?;
    let load = |s| spec.load(s).map_err(|e| AlignError::Config(e.to_string()));
    let (left, right) = (load(Side::Left)?, load(Side::Right)?);
    let mut input = Input::skinned(&loaded.episode, &left, &right, grasps);
    let key = Align::run_key(cfg, &input);
    let output = Align::run(cfg, &mut input, &mut Collect::default())?;
    let report = output.report(&loaded.episode, cfg, right.name(), key);
    if let Some(dir) = out {
        std::fs::create_dir_all(dir).map_err(|e| input_err(dir, format!("cannot create: {e}")))?;
        write_atomic(&dir.join("summary.json"), &serde_json::to_vec_pretty(&report).expect("report serializes"))?;
    }
    Ok(report)
}
