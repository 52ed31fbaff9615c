//! # hoiprior-datasets
//!
//! Readers and writers of episode sources, all converting into the one episode model of
//! `hoiprior-schemas` in our world frame (z up, metres, nanoseconds).
//!
//! * Inputs: an EgoDex `task/N.hdf5` (+ optional `N.mp4`), a HOT3D clip folder (Quest 3 or
//!   Aria layout, with the object library beside it) or HOT3D window `.npz` ([`hot3d::window`]), a GRAB sequence `.npz` (flattened, see
//!   [`grab`]), or our canonical `.mcap` recording.
//! * Outputs: a [`LoadedEpisode`] (episode + mesh bytes); [`mcap_io`] writes and streams the
//!   canonical MCAP recording; [`fixtures`] writes small EgoDex-layout files for tests/benches.
//! * Does not: detect transitions, lift objects or align hands (the stages do); decode video.
//!
//! Every error names the file and the field ([`DatasetError`]); no adapter panics on bad input.

pub mod arrays;
pub mod egodex;
pub mod egodex_export;
pub mod error;
pub mod fixtures;
pub mod grab;
pub mod grasp;
pub mod hot3d;
pub mod ingest;
pub mod inspect;
pub mod mcap_io;
pub mod objects;
pub mod prior;
pub mod render;
pub mod synth;
pub mod validate;

pub use error::{DatasetError, Result};
use hoiprior_schemas::{Episode, SourceKind};
use std::path::Path;

/// Mesh bytes of one object, as stored (`glb`, `ply`, `obj`).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshBlob {
    pub uid: String,
    pub format: String,
    pub bytes: Vec<u8>,
}

/// An episode and the meshes of its objects (sorted by uid).
#[derive(Debug, Clone, PartialEq)]
pub struct LoadedEpisode {
    pub episode: Episode,
    pub meshes: Vec<MeshBlob>,
}

impl LoadedEpisode {
    /// The object meshes parsed (`glb`, `ply`, `obj`), with their uids, in stored order;
    /// `path` is the episode's file, for messages.
    pub fn parse_meshes(&self, path: &Path) -> Result<Vec<(String, hoiprior_core::mesh::TriMesh)>> {
        self.meshes
            .iter()
            .map(|m| {
                hoiprior_core::mesh::TriMesh::from_format(&m.format, &m.bytes)
                    .map(|mesh| (m.uid.clone(), mesh))
                    .map_err(|e| DatasetError::invalid(path, format!("mesh {}", m.uid), e.to_string()))
            })
            .collect()
    }
}

/// Which adapter reads `path`, from its extension or folder layout.
pub fn detect_source(path: &Path) -> Result<SourceKind> {
    if path.is_dir() {
        if hot3d::is_clip_dir(path) {
            return Ok(SourceKind::Hot3d);
        }
        return Err(DatasetError::UnknownSource {
            path: path.into(),
            reason: "folder is not a HOT3D clip (no metadata.json with a `headset`, no *_hand_pose_trajectory.jsonl)".into(),
        });
    }
    if !path.exists() {
        return Err(DatasetError::io(path, "open", std::io::Error::from(std::io::ErrorKind::NotFound)));
    }
    match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
        Some("hdf5") | Some("h5") => Ok(SourceKind::Egodex),
        Some("mcap") => Ok(SourceKind::Mcap),
        Some("npz") if hot3d::window::is_window_npz(path) => Ok(SourceKind::Hot3d),
        Some("npz") => Ok(SourceKind::Grab),
        other => Err(DatasetError::UnknownSource {
            path: path.into(),
            reason: format!("extension {other:?} is none of .hdf5 (EgoDex), .npz (GRAB), .mcap, or a HOT3D clip folder"),
        }),
    }
}

/// Read any supported source into the episode model.
pub fn load_episode(path: &Path) -> Result<LoadedEpisode> {
    match detect_source(path)? {
        SourceKind::Egodex => egodex::read(path),
        SourceKind::Hot3d => hot3d::read(path),
        SourceKind::Grab => grab::read(path),
        SourceKind::Mcap | SourceKind::Synthetic => mcap_io::McapEpisode::open(path)?.load(),
    }
}

/// The [`hoiprior_schemas::MeshRef`] of a mesh stored as `bytes` at `uri`: counts, bounding box,
/// watertightness (after merging duplicate vertices within 1 µm) and the bytes' SHA-256.
pub fn mesh_ref(mesh: &hoiprior_core::mesh::TriMesh, uri: String, format: &str, bytes: &[u8]) -> hoiprior_schemas::MeshRef {
    let (lo, hi) = mesh.bbox().unwrap_or(([0.0; 3], [0.0; 3]));
    hoiprior_schemas::MeshRef {
        uri,
        format: format.into(),
        units: "m".into(),
        vertices: mesh.vertices.len() as u64,
        triangles: mesh.triangles.len() as u64,
        bbox_min: lo,
        bbox_max: hi,
        watertight: mesh.merged(1e-6).is_watertight(),
        sha256: sha256_hex(bytes),
    }
}

/// Write `bytes` to `path` through a temporary file beside it (`.<name>.tmp`), renamed into
/// place: a reader never sees a half-written file, and a failed write leaves the old one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("out");
    // Hidden, per-process temporary name; flushed to disk before the rename so a crash leaves
    // the old file or the new one, never a torn one.
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let written = (|| {
        use std::io::Write as _;
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_all()
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(DatasetError::io(path, "write", e));
    }
    std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, "rename into place", e))
}

/// SHA-256 of a file as lowercase hex, streamed (the file is never held in memory whole).
pub fn sha256_file(path: &Path) -> Result<String> {
    use sha2::Digest as _;
    let mut f = std::fs::File::open(path).map_err(|e| DatasetError::io(path, "open", e))?;
    let mut h = sha2::Sha256::new();
    std::io::copy(&mut f, &mut h).map_err(|e| DatasetError::io(path, "read", e))?;
    Ok(hex::encode(h.finalize()))
}

/// SHA-256 of bytes as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest as _;
    hex::encode(sha2::Sha256::digest(bytes))
}
