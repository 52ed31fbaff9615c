//! Write an episode in the EgoDex layout (`task/N.hdf5` + `N.mp4`), so the EgoDex adapter path
//! is exercised end to end on synthetic data.
//!
//! Inverse of [`crate::egodex`]: our world (z up) → ARKit world (y up); OpenCV camera axes →
//! ARKit camera axes; each of our 21 keypoints becomes its ARKit joint transform (translation =
//! keypoint, rotation = the hand model's joint frame where given, else the wrist's); the four
//! finger metacarpals (not in our model) sit halfway between wrist and MCP. A frame where a hand
//! was not tracked repeats the last tracked position with confidence 0 (EgoDex stores no gaps).
//! The MP4 is encoded from PNG frames by the `ffmpeg` command (Debian's package; the set-up
//! scripts install it).

use crate::egodex::{ARKIT_DROPPED, ARKIT_JOINTS, joint_name, row_major_f32};
use crate::error::{DatasetError, Result};
use hoiprior_core::frames::{iso_from_pose, world_from_y_up};
use hoiprior_schemas::{Episode, Side};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use std::path::Path;

/// A deliberate mistake in the written file, for negative tests of readers and QA.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mistake {
    /// Translations in millimetres instead of metres.
    Millimetres,
    /// Our z-up world written as if it were ARKit's y-up world (no frame conversion).
    ZUpAsYUp,
}

/// Write the HDF5 part (temp file, then renamed into place).
pub fn write_hdf5(ep: &Episode, path: &Path) -> Result<()> {
    write_hdf5_with(ep, path, None)
}

/// [`write_hdf5`] with an optional deliberate [`Mistake`].
pub fn write_hdf5_with(ep: &Episode, path: &Path, mistake: Option<Mistake>) -> Result<()> {
    let tmp = path.with_extension("hdf5.tmp");
    let result = write_hdf5_at(ep, &tmp, path, mistake);
    match result {
        Ok(()) => std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, "rename into place", e)),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

fn write_hdf5_at(ep: &Episode, file_path: &Path, path: &Path, mistake: Option<Mistake>) -> Result<()> {
    let err = |e: hdf5::Error| DatasetError::corrupt(path, "HDF5", e);
    let n = ep.len();
    let file = hdf5::File::create(file_path).map_err(err)?;
    let cam = ep.meta.cameras.first().ok_or_else(|| DatasetError::invalid(path, "cameras", "an EgoDex episode needs a camera"))?;
    let k: [f32; 9] = [cam.fx as f32, 0.0, cam.cx as f32, 0.0, cam.fy as f32, cam.cy as f32, 0.0, 0.0, 1.0];
    file.create_group("camera")
        .map_err(err)?
        .new_dataset::<f32>()
        .shape([3, 3])
        .create("intrinsic")
        .map_err(err)?
        .write_raw(&k)
        .map_err(err)?;
    let tg = file.create_group("transforms").map_err(err)?;
    let cg = file.create_group("confidences").map_err(err)?;
    let src_from_world = if mistake == Some(Mistake::ZUpAsYUp) { Isometry3::identity() } else { world_from_y_up().inverse() };
    let scale = if mistake == Some(Mistake::Millimetres) { 1000.0 } else { 1.0 };
    let row_major = |iso: &Isometry3<f64>| row_major_f32(iso, scale);
    let arkit_from_cv = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))),
    );
    let mut data = Vec::with_capacity(n * 16);
    for p in &ep.camera_poses {
        let iso = p.map(|p| iso_from_pose(&p)).unwrap_or_else(Isometry3::identity);
        data.extend(row_major(&(src_from_world * iso * arkit_from_cv)));
    }
    tg.new_dataset::<f32>().shape([n, 4, 4]).create("camera").map_err(err)?.write_raw(&data).map_err(err)?;
    for side in Side::BOTH {
        let track = ep.hand(side);
        // The frame whose keypoints each frame writes: itself, or the last tracked one (the first
        // tracked one before any was seen).
        let first = (0..n).find(|&g| track[g].is_valid()).unwrap_or(0);
        let mut last = first;
        let frames: Vec<usize> = (0..n)
            .map(|f| {
                if track[f].is_valid() {
                    last = f;
                }
                last
            })
            .collect();
        let iso_of = |f: usize, k: usize| -> Isometry3<f64> {
            let fr = &track[frames[f]];
            let p = fr.keypoints[k].unwrap_or([0.0; 3]);
            let rot = fr
                .joint_rotations_wxyz
                .as_ref()
                .map(|r| r[k])
                .or(fr.wrist.map(|w| w.rotation_wxyz))
                .map(|q| UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q[0], q[1], q[2], q[3])))
                .unwrap_or_else(UnitQuaternion::identity);
            src_from_world * Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), rot)
        };
        for (k, joint) in ARKIT_JOINTS.iter().enumerate() {
            let name = joint_name(side, joint);
            let mut data = Vec::with_capacity(n * 16);
            let mut conf = Vec::with_capacity(n);
            for f in 0..n {
                data.extend(row_major(&iso_of(f, k)));
                conf.push(if track[f].is_valid() { track[f].confidence[k].clamp(0.0, 1.0) } else { 0.0 });
            }
            tg.new_dataset::<f32>().shape([n, 4, 4]).create(name.as_str()).map_err(err)?.write_raw(&data).map_err(err)?;
            cg.new_dataset::<f32>().shape([n]).create(name.as_str()).map_err(err)?.write_raw(&conf).map_err(err)?;
        }
        // Metacarpals: halfway between the wrist and the finger's MCP (keypoints 5, 9, 13, 17).
        for (joint, mcp) in ARKIT_DROPPED.iter().zip([5usize, 9, 13, 17]) {
            let name = joint_name(side, joint);
            let mut data = Vec::with_capacity(n * 16);
            for f in 0..n {
                let (w, m) = (iso_of(f, 0), iso_of(f, mcp));
                data.extend(row_major(&Isometry3::from_parts(
                    Translation3::from((w.translation.vector + m.translation.vector) / 2.0),
                    w.rotation,
                )));
            }
            tg.new_dataset::<f32>().shape([n, 4, 4]).create(name.as_str()).map_err(err)?.write_raw(&data).map_err(err)?;
        }
    }
    let attrs = [
        ("llm_description", ep.meta.instruction.clone().unwrap_or_default()),
        ("llm_description2", ep.meta.instruction.clone().unwrap_or_default()),
        ("which_llm_description", "1".to_string()),
        ("task", "synthetic".to_string()),
        ("environment", "synthetic table".to_string()),
        ("llm_objects", ep.meta.objects.iter().map(|o| o.name.clone()).collect::<Vec<_>>().join(", ")),
    ];
    for (k, v) in attrs {
        let v: hdf5::types::VarLenUnicode = v.parse().map_err(|_| DatasetError::invalid(path, k, "text is not valid for HDF5"))?;
        file.new_attr::<hdf5::types::VarLenUnicode>().shape(()).create(k).map_err(err)?.write_scalar(&v).map_err(err)?;
    }
    file.new_attr::<f64>().shape(()).create("fps").map_err(err)?.write_scalar(&ep.meta.fps).map_err(err)?;
    Ok(())
}

/// Encode RGB PNG frames into `path` (H.264 MP4) with the `ffmpeg` command.
pub fn write_mp4(png_frames: &[Vec<u8>], fps: f64, path: &Path) -> Result<()> {
    let dir = tempfile_dir(path)?;
    for (i, f) in png_frames.iter().enumerate() {
        let p = dir.join(format!("{i:06}.png"));
        std::fs::write(&p, f).map_err(|e| DatasetError::io(&p, "write", e))?;
    }
    let tmp = path.with_extension("mp4.tmp.mp4");
    let out = std::process::Command::new("ffmpeg")
        .args(["-loglevel", "error", "-y", "-framerate"])
        .arg(format!("{fps}"))
        .arg("-i")
        .arg(dir.join("%06d.png"))
        // High quality (CRF 14): EgoDex ships 1080p video at a high bit rate, so fine texture survives
        // there; at our small synthetic sizes the default CRF 23 would blur it away.
        .args(["-c:v", "libx264", "-crf", "14", "-pix_fmt", "yuv420p", "-movflags", "+faststart"])
        .arg(&tmp)
        .output()
        .map_err(|e| DatasetError::NeedsInput {
            path: path.into(),
            reason: format!("cannot run `ffmpeg` to encode the MP4 ({e}); install Debian's ffmpeg package"),
        })?;
    let _ = std::fs::remove_dir_all(&dir);
    if !out.status.success() {
        let _ = std::fs::remove_file(&tmp);
        return Err(DatasetError::corrupt(path, "MP4", String::from_utf8_lossy(&out.stderr).trim().to_string()));
    }
    std::fs::rename(&tmp, path).map_err(|e| DatasetError::io(path, "rename into place", e))
}

fn tempfile_dir(path: &Path) -> Result<std::path::PathBuf> {
    let parent = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    let dir = parent.join(format!(".frames-{}-{}", path.file_stem().and_then(|s| s.to_str()).unwrap_or("video"), std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| DatasetError::io(&dir, "create folder", e))?;
    Ok(dir)
}
