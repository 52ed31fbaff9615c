//! The HDF5 edge: [`write`] a [`PriorEpisode`] (temporary file, then rename), [`read`] it back
//! with the schema version checked, [`read_grasp`] one grasp's selected fields.

use super::{Array, Data, PriorEpisode, PriorError, PriorGrasp};
use hdf5::types::{FloatSize, IntSize, TypeDescriptor, VarLenUnicode};
use hoiprior_schemas::prior::PRIOR_FORMAT;
use hoiprior_schemas::{SCHEMA_VERSION, Side};
use std::collections::BTreeMap;
use std::path::Path;

/// Root attributes that are not part of [`PriorEpisode::attrs`].
const RESERVED: [&str; 6] = ["fps", "episode_id", "hoiprior_format", "hoiprior_schema_version", "conventions", "provenance"];

/// Conventions written into every file.
pub const CONVENTIONS: &str = "metres, seconds (timestamps integer ns), radians; world frame right-handed, z up; transforms T_world_from_x, row-major 4x4; camera axes OpenCV (x right, y down, z forward); 21 keypoints in landmark order (wrist; thumb CMC MCP IP tip; index, middle, ring, little MCP PIP DIP tip); 6D rotation = first two matrix columns";

fn write_array(g: &hdf5::Group, name: &str, a: &Array) -> hdf5::Result<()> {
    let shape = a.shape.clone();
    match &a.data {
        Data::F32(v) => g.new_dataset::<f32>().shape(shape).create(name)?.write_raw(v),
        Data::U8(v) => g.new_dataset::<u8>().shape(shape).create(name)?.write_raw(v),
        Data::U32(v) => g.new_dataset::<u32>().shape(shape).create(name)?.write_raw(v),
        Data::I64(v) => g.new_dataset::<i64>().shape(shape).create(name)?.write_raw(v),
    }
}

fn read_array(g: &hdf5::Group, name: &str) -> Result<Array, String> {
    let ds = g.dataset(name).map_err(|e| format!("dataset {name}: {e}"))?;
    let shape = ds.shape();
    let desc = ds.dtype().and_then(|t| t.to_descriptor()).map_err(|e| format!("dataset {name}: {e}"))?;
    let r = |e: hdf5::Error| format!("dataset {name}: {e}");
    let data = match desc {
        TypeDescriptor::Float(FloatSize::U4) => Data::F32(ds.read_raw::<f32>().map_err(r)?),
        TypeDescriptor::Unsigned(IntSize::U1) => Data::U8(ds.read_raw::<u8>().map_err(r)?),
        TypeDescriptor::Unsigned(IntSize::U4) => Data::U32(ds.read_raw::<u32>().map_err(r)?),
        TypeDescriptor::Integer(IntSize::U8) => Data::I64(ds.read_raw::<i64>().map_err(r)?),
        other => return Err(format!("dataset {name}: type {other:?} is none of float32, uint8, uint32, int64")),
    };
    if data.len() != shape.iter().product::<usize>() {
        return Err(format!("dataset {name}: {} values for shape {shape:?}", data.len()));
    }
    Ok(Array { shape, data })
}

fn write_str(loc: &hdf5::Location, name: &str, v: &str) -> Result<(), String> {
    let v: VarLenUnicode = v.parse().map_err(|_| format!("attribute {name}: text is not valid for HDF5"))?;
    loc.new_attr::<VarLenUnicode>().shape(()).create(name).and_then(|a| a.write_scalar(&v)).map_err(|e| format!("attribute {name}: {e}"))
}

fn write_u64(loc: &hdf5::Location, name: &str, v: u64) -> Result<(), String> {
    loc.new_attr::<u64>().shape(()).create(name).and_then(|a| a.write_scalar(&v)).map_err(|e| format!("attribute {name}: {e}"))
}

fn read_str(loc: &hdf5::Location, name: &str) -> Result<String, String> {
    let a = loc.attr(name).map_err(|e| format!("attribute {name} missing ({e})"))?;
    a.read_scalar::<VarLenUnicode>().map(|s| s.as_str().to_string()).map_err(|e| format!("attribute {name}: {e}"))
}

fn read_u64(loc: &hdf5::Location, name: &str) -> Result<usize, String> {
    let a = loc.attr(name).map_err(|e| format!("attribute {name} missing ({e})"))?;
    a.read_scalar::<u64>().map(|v| v as usize).map_err(|e| format!("attribute {name}: {e}"))
}

fn read_json<T: serde::de::DeserializeOwned>(loc: &hdf5::Location, name: &str) -> Result<T, String> {
    serde_json::from_str(&read_str(loc, name)?).map_err(|e| format!("attribute {name}: {e}"))
}

fn write_group(parent: &hdf5::Group, name: &str, arrays: &BTreeMap<String, Array>) -> Result<(), String> {
    let g = parent.create_group(name).map_err(|e| format!("group {name}: {e}"))?;
    for (k, a) in arrays {
        write_array(&g, k, a).map_err(|e| format!("{name}/{k}: {e}"))?;
    }
    Ok(())
}

fn read_group(parent: &hdf5::Group, name: &str, only: Option<&[String]>) -> Result<BTreeMap<String, Array>, String> {
    let g = parent.group(name).map_err(|e| format!("group {name} missing ({e})"))?;
    let names = g.member_names().map_err(|e| format!("group {name}: {e}"))?;
    if let Some(only) = only
        && let Some(missing) = only.iter().find(|f| !names.contains(f))
    {
        return Err(format!("group {name} has no field {missing:?} (it has {})", names.join(", ")));
    }
    names
        .into_iter()
        .filter(|n| only.is_none_or(|o| o.contains(n)))
        .map(|n| read_array(&g, &n).map(|a| (n, a)).map_err(|e| format!("{name}/{e}")))
        .collect()
}

/// Write `ep` to `path` (temporary name beside it, renamed into place; the old file stays
/// whole when writing fails).
pub fn write(ep: &PriorEpisode, path: &Path) -> Result<(), PriorError> {
    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("prior.hdf5");
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let result = write_at(ep, &tmp)
        .and_then(|()| std::fs::File::open(&tmp).and_then(|f| f.sync_all()).map_err(|e| format!("cannot flush to disk: {e}")));
    match result {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| PriorError::file(path, format!("cannot rename into place: {e}"))),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(PriorError::file(path, e))
        }
    }
}

fn write_at(ep: &PriorEpisode, tmp: &Path) -> Result<(), String> {
    let file = hdf5::File::create(tmp).map_err(|e| format!("cannot create: {e}"))?;
    write_str(&file, "hoiprior_format", PRIOR_FORMAT)?;
    write_str(&file, "hoiprior_schema_version", &ep.schema_version)?;
    write_str(&file, "episode_id", &ep.id)?;
    write_str(&file, "conventions", CONVENTIONS)?;
    write_str(&file, "provenance", &json(&ep.provenance))?;
    file.new_attr::<f64>().shape(()).create("fps").and_then(|a| a.write_scalar(&ep.fps)).map_err(|e| format!("attribute fps: {e}"))?;
    for (k, v) in &ep.attrs {
        write_str(&file, k, v)?;
    }
    write_group(&file, "transforms", &ep.transforms)?;
    write_group(&file, "confidences", &ep.confidences)?;
    let hoi = file.create_group("hoi").map_err(|e| format!("group hoi: {e}"))?;
    for g in &ep.grasps {
        let side = hoi.create_group(g.hand.as_str()).map_err(|e| format!("group hoi/{}: {e}", g.hand.as_str()))?;
        write_str(&side, "object", &g.object)?;
        write_str(&side, "object_name", &g.object_name)?;
        write_str(&side, "release_source", &g.release_source)?;
        write_str(&side, "object_motion", &g.object_motion)?;
        write_str(&side, "quality", &json(&g.quality))?;
        write_str(&side, "propagate_report", &json(&g.report))?;
        for (k, v) in [
            ("transition_frame", g.transition_frame),
            ("release_frame", g.release_frame),
            ("window_start", g.window_start),
            ("window", g.window),
        ] {
            write_u64(&side, k, v as u64)?;
        }
        write_group(&side, "full", &g.full)?;
        write_group(&side, "grasp", &g.grasp)?;
        write_group(&side, "object", &g.object_arrays)?;
    }
    file.close().map_err(|e| format!("cannot close: {e}"))
}

/// JSON of a record kept in an attribute.
fn json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string(v).expect("records serialize")
}

/// Open `path` and check it is a prior file of a readable schema version.
fn open(path: &Path) -> Result<hdf5::File, PriorError> {
    if !path.exists() {
        return Err(PriorError::file(path, "no such file"));
    }
    let file =
        hdf5::File::open(path).map_err(|e| PriorError::file(path, format!("cannot open as HDF5 (truncated, or not an HDF5 file): {e}")))?;
    let format = read_str(&file, "hoiprior_format")
        .map_err(|_| PriorError::file(path, "not a hoiprior prior file (no hoiprior_format attribute)"))?;
    if format != PRIOR_FORMAT {
        return Err(PriorError::file(path, format!("format {format:?}, expected {PRIOR_FORMAT:?}")));
    }
    let found = read_str(&file, "hoiprior_schema_version").map_err(|e| PriorError::file(path, e))?;
    let major = |v: &str| v.split('.').next().unwrap_or("").to_string();
    if major(&found) != major(SCHEMA_VERSION) {
        return Err(PriorError::SchemaVersion { path: path.into(), found, expected: major(SCHEMA_VERSION) });
    }
    Ok(file)
}

/// Read a whole prior file.
pub fn read(path: &Path) -> Result<PriorEpisode, PriorError> {
    let file = open(path)?;
    let e = |m: String| PriorError::file(path, m);
    let mut attrs = BTreeMap::new();
    for name in file.attr_names().map_err(|x| e(x.to_string()))? {
        if !RESERVED.contains(&name.as_str()) {
            attrs.insert(name.clone(), read_str(&file, &name).map_err(e)?);
        }
    }
    let fps = file.attr("fps").and_then(|a| a.read_scalar::<f64>()).map_err(|x| e(format!("attribute fps: {x}")))?;
    let hoi = file.group("hoi").map_err(|x| e(format!("group hoi missing ({x})")))?;
    let mut grasps = Vec::new();
    for side in Side::BOTH {
        if hoi.link_exists(side.as_str()) {
            grasps.push(read_side(&hoi, side).map_err(|m| e(format!("hoi/{}: {m}", side.as_str())))?);
        }
    }
    Ok(PriorEpisode {
        id: read_str(&file, "episode_id").map_err(e)?,
        schema_version: read_str(&file, "hoiprior_schema_version").map_err(e)?,
        fps,
        attrs,
        provenance: read_json(&file, "provenance").map_err(e)?,
        transforms: read_group(&file, "transforms", None).map_err(e)?,
        confidences: read_group(&file, "confidences", None).map_err(e)?,
        grasps,
    })
}

fn read_side(hoi: &hdf5::Group, side: Side) -> Result<PriorGrasp, String> {
    let g = hoi.group(side.as_str()).map_err(|e| e.to_string())?;
    Ok(PriorGrasp {
        hand: side,
        object: read_str(&g, "object")?,
        object_name: read_str(&g, "object_name")?,
        transition_frame: read_u64(&g, "transition_frame")?,
        release_frame: read_u64(&g, "release_frame")?,
        release_source: read_str(&g, "release_source")?,
        window_start: read_u64(&g, "window_start")?,
        window: read_u64(&g, "window")?,
        object_motion: read_str(&g, "object_motion")?,
        quality: read_json(&g, "quality")?,
        report: read_json(&g, "propagate_report")?,
        full: read_group(&g, "full", None)?,
        grasp: read_group(&g, "grasp", None)?,
        object_arrays: read_group(&g, "object", None)?,
    })
}

/// One grasp's arrays for training: the `part` (`full` or `grasp`) fields named in `fields`
/// (all when `None`) and the object arrays, plus the grasp's attributes.
#[derive(Debug, Clone, PartialEq)]
pub struct GraspSample {
    pub id: String,
    pub hand: Side,
    pub object: String,
    pub instruction: Option<String>,
    pub transition_frame: usize,
    pub window_start: usize,
    pub fields: BTreeMap<String, Array>,
    pub object_arrays: BTreeMap<String, Array>,
}

/// Read one grasp (`hand`) of a prior file.
pub fn read_grasp(path: &Path, hand: Side, part: &str, fields: Option<&[String]>) -> Result<GraspSample, PriorError> {
    if part != "full" && part != "grasp" {
        return Err(PriorError::Config(format!("part {part:?}: expected `full` or `grasp`")));
    }
    let file = open(path)?;
    let e = |m: String| PriorError::file(path, m);
    let hoi = file.group("hoi").map_err(|x| e(format!("group hoi missing ({x})")))?;
    if !hoi.link_exists(hand.as_str()) {
        return Err(e(format!("no grasp of the {} hand", hand.as_str())));
    }
    let g = hoi.group(hand.as_str()).map_err(|x| e(x.to_string()))?;
    let at = |m: String| e(format!("hoi/{}/{m}", hand.as_str()));
    Ok(GraspSample {
        id: read_str(&file, "episode_id").map_err(e)?,
        hand,
        object: read_str(&g, "object").map_err(at)?,
        instruction: read_str(&file, "llm_description").ok(),
        transition_frame: read_u64(&g, "transition_frame").map_err(at)?,
        window_start: read_u64(&g, "window_start").map_err(at)?,
        fields: read_group(&g, part, fields).map_err(at)?,
        object_arrays: read_group(&g, "object", None).map_err(at)?,
    })
}
