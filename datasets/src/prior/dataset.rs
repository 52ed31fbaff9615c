//! The dataset folder: prior files under `task/N.hdf5`, `manifest.jsonl` (one row per episode,
//! sorted by id), `meta/info.json` (schema version, hand model, window, basis, fields) and
//! `meta/bps_basis.json`. Every file is written to a temporary name and renamed into place.
//!
//! Splits are deterministic by group: the `task/object` of an episode's first grasp is hashed
//! (SHA-256), so every episode of one task and object lands in the same split and a new
//! episode never moves an old one.

use super::{PriorConfig, PriorEpisode, PriorError, sanitize};
use hoiprior_core::hand::HandModel;
use hoiprior_schemas::SCHEMA_VERSION;
use hoiprior_schemas::prior::{BpsInfo, FieldInfo, HandModelInfo, ManifestRow, PRIOR_FIELDS, PRIOR_FORMAT, PriorInfo, SplitInfo};
use sha2::Digest as _;
use std::path::{Path, PathBuf};

/// Manifest file name under the dataset root.
pub const MANIFEST: &str = "manifest.jsonl";
/// Info file under the dataset root.
pub const INFO: &str = "meta/info.json";
/// Basis file under the dataset root.
pub const BASIS: &str = "meta/bps_basis.json";

/// The split of a group (`task/object`): `test` for an object of
/// [`PriorConfig::test_objects`], otherwise by the first 8 bytes of the group's SHA-256 as a
/// fraction in [0, 1).
pub fn split_of(group: &str, cfg: &PriorConfig) -> &'static str {
    let object = group.rsplit_once('/').map_or(group, |(_, o)| o);
    let kind = object.rsplit_once('-').map_or(object, |(n, _)| n);
    if cfg.test_objects.iter().any(|o| o == object || o == kind) {
        return "test";
    }
    let h = sha2::Sha256::digest(group.as_bytes());
    let u = u64::from_be_bytes(h[..8].try_into().expect("8 bytes")) as f64 / 2f64.powi(64);
    if u < cfg.train_fraction {
        "train"
    } else if u < cfg.train_fraction + cfg.val_fraction {
        "val"
    } else {
        "test"
    }
}

/// `meta/info.json` for a dataset made with `cfg` and `model`.
pub fn info(cfg: &PriorConfig, model: &dyn HandModel, contact_threshold_m: f64) -> PriorInfo {
    let pads: Vec<String> = model.fingerpads().keys().cloned().collect();
    let width = |shape: &str| -> Vec<usize> {
        match shape {
            "" => vec![],
            "A" => vec![model.num_articulation()],
            "P" => vec![pads.len()],
            s => s.split('×').filter_map(|p| p.parse().ok()).collect(),
        }
    };
    PriorInfo {
        format: PRIOR_FORMAT.to_string(),
        schema_version: SCHEMA_VERSION.to_string(),
        hoiprior_version: env!("CARGO_PKG_VERSION").to_string(),
        hand: HandModelInfo {
            name: model.name().to_string(),
            vertices: model
                .vertices(&hoiprior_core::hand::HandPose {
                    global: nalgebra::Vector3::zeros(),
                    translation: nalgebra::Vector3::zeros(),
                    articulation: model.rest_articulation(),
                })
                .len(),
            faces: model.faces().len(),
            articulation: model.num_articulation(),
            fingerpads: pads.clone(),
        },
        window: cfg.window_frames,
        contact_threshold_m,
        bps: BpsInfo { points: cfg.bps_points, radius_m: cfg.bps_radius_m, seed: cfg.bps_seed, file: BASIS.to_string() },
        splits: SplitInfo {
            train: cfg.train_fraction,
            val: cfg.val_fraction,
            by: "sha256(task/object of the first grasp)".to_string(),
            test_objects: cfg.test_objects.clone(),
        },
        conventions: super::CONVENTIONS.to_string(),
        fields: PRIOR_FIELDS
            .iter()
            .map(|f| FieldInfo {
                name: f.name.to_string(),
                dtype: f.dtype.to_string(),
                shape: width(f.shape),
                unit: f.unit.to_string(),
                description: f.description.to_string(),
            })
            .collect(),
    }
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), PriorError> {
    crate::write_atomic(path, bytes).map_err(|e| PriorError::file(path, e))
}

/// Read `manifest.jsonl` of a dataset (empty when there is none yet).
pub fn read_manifest(root: &Path) -> Result<Vec<ManifestRow>, PriorError> {
    let p = root.join(MANIFEST);
    let text = match std::fs::read_to_string(&p) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(e) => return Err(PriorError::file(&p, format!("cannot read: {e}"))),
    };
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| serde_json::from_str(l).map_err(|e| PriorError::file(&p, format!("line {}: not a manifest row: {e}", i + 1))))
        .collect()
}

/// Read `meta/info.json` of a dataset.
pub fn read_info(root: &Path) -> Result<PriorInfo, PriorError> {
    let p = root.join(INFO);
    let text = std::fs::read_to_string(&p).map_err(|e| PriorError::file(&p, format!("cannot read (not a prior dataset?): {e}")))?;
    serde_json::from_str(&text).map_err(|e| PriorError::file(&p, format!("not a prior dataset info: {e}")))
}

/// What [`add`] wrote.
#[derive(Debug, Clone)]
pub struct Added {
    pub file: PathBuf,
    pub row: ManifestRow,
}

/// Create the dataset folder with its `meta/info.json` and basis on first use; refuse a dataset
/// made with another hand model, window, basis, splits or schema major.
pub fn ensure_meta(root: &Path, cfg: &PriorConfig, info: &PriorInfo) -> Result<(), PriorError> {
    std::fs::create_dir_all(root.join("meta")).map_err(|e| PriorError::file(root, format!("cannot create the dataset folder: {e}")))?;
    match read_info(root) {
        Ok(old) => {
            let same = old.hand == info.hand && old.window == info.window && old.bps == info.bps && old.splits == info.splits;
            let major = |v: &str| v.split('.').next().unwrap_or("").to_string();
            if !same || major(&old.schema_version) != major(&info.schema_version) {
                return Err(PriorError::file(
                    &root.join(INFO),
                    format!(
                        "the dataset was made with hand {} (window {}, {} basis points, schema {}); this export uses hand {} (window {}, {} basis points, schema {}) with other settings: export into a new folder",
                        old.hand.name,
                        old.window,
                        old.bps.points,
                        old.schema_version,
                        info.hand.name,
                        info.window,
                        info.bps.points,
                        info.schema_version
                    ),
                ));
            }
            Ok(())
        }
        Err(_) if !root.join(INFO).exists() => {
            write_atomic(&root.join(INFO), &serde_json::to_vec_pretty(info).expect("info serializes"))?;
            let basis: Vec<[f64; 3]> =
                super::bps_basis(cfg.bps_points, cfg.bps_radius_m, cfg.bps_seed).iter().map(|b| [b.x, b.y, b.z]).collect();
            write_atomic(&root.join(BASIS), &serde_json::to_vec(&basis).expect("basis serializes"))
        }
        Err(e) => Err(e),
    }
}

/// The manifest row of `ep` (its file at `row.file`, relative to the dataset root).
pub fn row_of(ep: &PriorEpisode, cfg: &PriorConfig) -> ManifestRow {
    let task = ep.task().to_string();
    let stem = sanitize(ep.id.rsplit('/').next().unwrap_or(&ep.id));
    let first = ep.grasps.first();
    let group = format!("{task}/{}", first.map(|g| g.object_name.as_str()).unwrap_or("none"));
    ManifestRow {
        id: ep.id.clone(),
        file: format!("{}/{stem}.hdf5", sanitize(&task)),
        instruction: ep.attrs.get("llm_description").cloned(),
        frames: ep.transforms.get("camera").map(|a| a.shape[0]).unwrap_or(0),
        fps: ep.fps,
        grasps: ep.grasps.iter().map(|g| g.quality.clone()).collect(),
        split: split_of(&group, cfg).to_string(),
        split_group: group,
        task,
    }
}

/// Write `manifest.jsonl` (rows sorted by id) in one rename.
pub fn write_manifest(root: &Path, rows: &[ManifestRow]) -> Result<(), PriorError> {
    let mut rows: Vec<&ManifestRow> = rows.iter().collect();
    rows.sort_by(|a, b| a.id.cmp(&b.id));
    let mut text = String::new();
    for r in rows {
        text.push_str(&serde_json::to_string(r).expect("row serializes"));
        text.push('\n');
    }
    write_atomic(&root.join(MANIFEST), text.as_bytes())
}

/// Add (or replace) `ep` in the dataset at `root`: writes `task/N.hdf5`, the info and basis on
/// first use (a dataset made with another hand model, window or basis is refused), and the
/// manifest row.
pub fn add(root: &Path, ep: &PriorEpisode, cfg: &PriorConfig, info: &PriorInfo) -> Result<Added, PriorError> {
    ensure_meta(root, cfg, info)?;
    let row = row_of(ep, cfg);
    let file = root.join(&row.file);
    std::fs::create_dir_all(file.parent().expect("task folder")).map_err(|e| PriorError::file(&file, format!("cannot create: {e}")))?;
    super::write(ep, &file)?;
    let mut rows: Vec<ManifestRow> = read_manifest(root)?.into_iter().filter(|r| r.id != row.id).collect();
    rows.push(row.clone());
    write_manifest(root, &rows)?;
    Ok(Added { file, row })
}
