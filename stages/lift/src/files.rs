//! The stage on episode files (the I/O edge `hoi lift` and the Python package share): load an
//! episode with its pixels and catalog meshes, run, and write `summary.json`, the meshes (PLY,
//! object frame), the fused points (PLY, world), the masks (PNG) and the fused depth (16-bit
//! PNG, mm). Every file is written to a temporary name and renamed into place.

use crate::{Config, Input, Lift, LiftError, LiftedObject, Output};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::stage::{Reporter, Stage as _};
use hoiprior_datasets::LoadedEpisode;
use hoiprior_schemas::Side;
use hoiprior_schemas::lift::LiftReport;
use std::path::Path;

/// The meshes an episode carries, as a registration catalog.
pub fn catalog(loaded: &LoadedEpisode, path: &Path) -> Result<Vec<(String, TriMesh)>, LiftError> {
    Ok(loaded.parse_meshes(path)?)
}

/// Run the stage on the loaded episode read from `path` (pixels from the same file, or the
/// EgoDex MP4 beside it). Returns the output and the run key.
pub fn run_loaded(
    path: &Path,
    loaded: &LoadedEpisode,
    cfg: &Config,
    transitions: Vec<(Side, usize)>,
    reporter: &mut dyn Reporter,
) -> Result<(Output, String), LiftError> {
    cfg.validate()?;
    let catalog = if cfg.mesh == "tsdf" || cfg.mesh.starts_with("python:") { Vec::new() } else { catalog(loaded, path)? };
    let mut frames = crate::source::open_frames(path, &loaded.episode)?;
    let mut input = Input { episode: &loaded.episode, frames: frames.as_mut(), transitions, catalog };
    let key = Lift::run_key(cfg, &input);
    let out = Lift::run(cfg, &mut input, reporter)?;
    Ok((out, key))
}

fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), LiftError> {
    hoiprior_datasets::write_atomic(path, bytes).map_err(|e| LiftError::Frames { path: path.into(), reason: e.to_string() })
}

fn points_ply(points: &[[f32; 3]]) -> String {
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment hoiprior lift: fused object points, world frame, metres\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nend_header\n",
        points.len()
    );
    for p in points {
        s.push_str(&format!("{} {} {}\n", p[0], p[1], p[2]));
    }
    s
}

fn write_object(dir: &Path, o: &LiftedObject) -> Result<String, LiftError> {
    let stem = format!("{}-{}-{}", o.record.hand.as_str(), o.record.frame, o.record.uid);
    let mesh_name = format!("{stem}.mesh.ply");
    write_atomic(&dir.join(&mesh_name), o.mesh.to_ply().as_bytes())?;
    write_atomic(&dir.join(format!("{stem}.points.ply")), points_ply(&o.points).as_bytes())?;
    let masks = dir.join(format!("{stem}.masks"));
    std::fs::create_dir_all(&masks).map_err(|e| LiftError::Frames { path: masks.clone(), reason: format!("cannot create: {e}") })?;
    let depths = dir.join(format!("{stem}.depth"));
    std::fs::create_dir_all(&depths).map_err(|e| LiftError::Frames { path: depths.clone(), reason: format!("cannot create: {e}") })?;
    let (w, h) = (o.width as u32, o.height as u32);
    for ((f, m), d) in o.masks.iter().zip(&o.depths) {
        let img: Vec<u8> = m.iter().map(|v| v.saturating_mul(255)).collect();
        write_atomic(&masks.join(format!("{f:06}.png")), &hoiprior_datasets::render::png8(w, h, 1, &img))?;
        write_atomic(&depths.join(format!("{f:06}.png")), &hoiprior_datasets::render::png_depth_mm(w, h, d))?;
    }
    Ok(mesh_name)
}

/// Write the outputs into `out_dir`; returns the summary (also `out_dir/summary.json`).
pub fn write(out_dir: &Path, loaded: &LoadedEpisode, out: &Output, key: String) -> Result<LiftReport, LiftError> {
    std::fs::create_dir_all(out_dir).map_err(|e| LiftError::Frames { path: out_dir.into(), reason: format!("cannot create: {e}") })?;
    let mut report = out.report(&loaded.episode, key);
    for (rec, obj) in report.objects.iter_mut().zip(&out.objects) {
        rec.mesh = Some(write_object(out_dir, obj)?);
    }
    write_atomic(&out_dir.join("summary.json"), &serde_json::to_vec_pretty(&report).expect("report serializes"))?;
    Ok(report)
}
