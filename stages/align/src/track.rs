//! A recorded object track corrected from the hand–object relation over the frames the hands
//! hold it (`docs/decisions/0029-align-track-correction.md`).
//!
//! A single grasp frame says little about where a recorded object really is: at a hand's first
//! contact only one or two pads touch, and the solve slides the object towards pads that do
//! not. Over the whole hold the object turns in the hands, so the pads that touch at each frame
//! constrain a constant world offset from many directions. [`fit_offset`] finds that offset: one
//! world translation of the track, fitted jointly over every frame either hand holds the object
//! (both hands through a hand-over), by robust point-to-surface ICP on each fingerpad's closest
//! vertex with shrinking bands (a pad attracts only where it is within the band at that
//! frame), on the **unsigned** distance to the scan: the scans are open, and near their holes
//! the sign is wrong. [`smooth_track`] then takes out the tracker's per-frame noise (local
//! quadratic regression of translation and rotation).

use hoiprior_core::frames::{iso_from_pose, pose_from_iso};
use hoiprior_core::hand::HandModel;
use hoiprior_core::hand::ik::{IkConfig, fit_sequence};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::{Solid, query_band};
use hoiprior_schemas::{Episode, Pose, Side};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Settings of the track correction (lengths in metres, times in seconds).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TrackConfig {
    /// Correct recorded object tracks at all (the pipeline's choice per source).
    pub enabled: bool,
    /// The fit's rounds, by band: at each, a frame takes part when a fingerpad of the hand is
    /// within the band of the scan, and the pads within it attract (robust scale: half the band).
    pub bands_m: Vec<f64>,
    /// Gauss–Newton iterations per band.
    pub iterations: usize,
    /// A frame is held by a hand when its mesh comes within this of the scan (corrected track).
    pub hold_distance_m: f64,
    /// Fewer held frames than this over both hands: the track is left as recorded.
    pub min_held_frames: usize,
    /// At most this many vertices per fingerpad (an even subsample).
    pub max_pad_vertices: usize,
    /// Half-width of the local quadratic regression that smooths the track (0: none).
    pub smooth_half_window_s: f64,
}

impl Default for TrackConfig {
    fn default() -> Self {
        TrackConfig {
            enabled: true,
            bands_m: vec![0.012, 0.008, 0.005],
            iterations: 5,
            hold_distance_m: 0.003,
            min_held_frames: 10,
            max_pad_vertices: 60,
            smooth_half_window_s: 0.2,
        }
    }
}

/// What the fit found.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackFit {
    /// The world translation added to every recorded pose.
    pub offset: Vector3<f64>,
    /// Per hand (left, right) the frames it holds the object at the corrected track.
    pub held: [Vec<usize>; 2],
    /// RMS (m) of the attracting pads' distances at the last band, and how many there were.
    pub rms_m: f64,
    pub residuals: usize,
}

/// One hand at one frame: its pads' vertices in the object's frame at the recorded pose, and
/// the object's rotation (world from object).
struct Sample {
    side: usize,
    frame: usize,
    pads: Vec<Vec<Vector3<f64>>>,
    rotation: UnitQuaternion<f64>,
}

/// The hands' pads per frame, in the object's frame at the recorded poses (frames where the
/// hand could be fitted and comes within the widest band of the object's bounding box).
fn samples(episode: &Episode, poses: &[Option<Pose>], solid: &Solid, models: [&dyn HandModel; 2], cfg: &TrackConfig) -> Vec<Sample> {
    let reach = cfg.bands_m.iter().copied().fold(cfg.hold_distance_m, f64::max);
    let mut out = Vec::new();
    for (h, side) in Side::BOTH.into_iter().enumerate() {
        let model = models[h];
        let pads: Vec<Vec<u32>> = model
            .fingerpads()
            .values()
            .map(|ids| {
                let step = ids.len().div_ceil(cfg.max_pad_vertices.max(1)).max(1);
                ids.iter().step_by(step).copied().collect()
            })
            .collect();
        let track = episode.hand(side);
        let targets: Vec<_> = track.iter().map(hoiprior_core::contact::targets).collect();
        let fits = fit_sequence(model, &targets, episode.meta.fps.max(1.0), &IkConfig::default());
        for (f, fit) in fits.iter().enumerate() {
            let (Some(fit), Some(Some(pose))) = (fit, poses.get(f)) else { continue };
            let inv = iso_from_pose(pose).inverse();
            let local: Vec<Vec<Vector3<f64>>> = pads
                .iter()
                .map(|ids| model.vertices_of(&fit.pose, ids).into_iter().map(|v| (inv * Point3::from(v)).coords).collect())
                .collect();
            let near = local.iter().flatten().any(|p| solid.box_distance(p) <= reach + 0.03);
            if near {
                out.push(Sample { side: h, frame: f, pads: local, rotation: inv.rotation.inverse() });
            }
        }
    }
    out
}

/// A pad's closest vertex to the scan within `band` (unsigned), with its outward direction in
/// the object's frame, the vertices moved by `shift` (object frame).
fn closest(solid: &Solid, pad: &[Vector3<f64>], shift: &Vector3<f64>, band: f64) -> Option<(f64, Vector3<f64>)> {
    let mut best: Option<(f64, Vector3<f64>)> = None;
    for v in pad {
        let p = v - shift;
        let limit = best.map_or(band, |b| b.0);
        let Some(hit) = query_band(solid, &p, limit) else { continue };
        let u = hit.distance.abs();
        if u > limit || best.is_some_and(|b| u >= b.0) {
            continue;
        }
        let d = p - hit.closest;
        let n = if d.norm() > 1e-9 { d / d.norm() } else { hit.gradient * hit.distance.signum() };
        best = Some((u, n));
    }
    best
}

/// The world offset of the object track that best puts the holding hands' pads onto the scan,
/// over every frame either hand holds it. `None` when fewer than `min_held_frames` frames hold.
pub fn fit_offset(
    episode: &Episode,
    uid: &str,
    mesh: &TriMesh,
    models: [&dyn HandModel; 2],
    cfg: &TrackConfig,
) -> Result<Option<TrackFit>, hoiprior_core::CoreError> {
    let Some(poses) = episode.object_poses.get(uid) else { return Ok(None) };
    let solid = Solid::new(mesh, Isometry3::identity())?;
    let samples = samples(episode, poses, &solid, models, cfg);
    let mut t = Vector3::zeros();
    let (mut rms, mut count) = (0.0, 0);
    for &band in &cfg.bands_m {
        let scale = 0.5 * band;
        for _ in 0..cfg.iterations {
            let (mut a, mut b) = (Matrix3::zeros(), Vector3::zeros());
            let (mut sq, mut n) = (0.0, 0usize);
            for s in &samples {
                let shift = s.rotation.inverse() * t;
                for pad in &s.pads {
                    let Some((u, normal)) = closest(&solid, pad, &shift, band) else { continue };
                    // d u / d t = −(R n)ᵀ: moving the object by t moves the pad by −t.
                    let j = -(s.rotation * normal);
                    let w = (scale * scale / (scale * scale + u * u)).powi(2);
                    a += w * j * j.transpose();
                    b += w * j * u;
                    sq += u * u;
                    n += 1;
                }
            }
            if n < 3 {
                break;
            }
            let damping = 1e-3 * a.trace() / 3.0 + 1e-12;
            let Some(step) = (a + Matrix3::identity() * damping).try_inverse().map(|m| -(m * b)) else { break };
            t += step;
            (rms, count) = ((sq / n as f64).sqrt(), n);
            if step.norm() < 1e-5 {
                break;
            }
        }
    }
    let mut held = [Vec::new(), Vec::new()];
    for s in &samples {
        let shift = s.rotation.inverse() * t;
        if s.pads.iter().any(|pad| closest(&solid, pad, &shift, cfg.hold_distance_m).is_some()) {
            held[s.side].push(s.frame);
        }
    }
    if held[0].len() + held[1].len() < cfg.min_held_frames {
        return Ok(None);
    }
    Ok(Some(TrackFit { offset: t, held, rms_m: rms, residuals: count }))
}

/// The info the pipeline reports for a corrected track.
pub fn fit_warning(uid: &str, fit: &TrackFit) -> hoiprior_schemas::stage::StageWarning {
    let o = fit.offset * 1e3;
    crate::WARN.make(
        hoiprior_schemas::stage::Severity::Info,
        "object_track_corrected",
        format!(
            "object {uid}: the recorded track moved by ({:.1}, {:.1}, {:.1}) mm, fitted over {} left and {} right held frames (pad RMS {:.1} mm)",
            o.x,
            o.y,
            o.z,
            fit.held[0].len(),
            fit.held[1].len(),
            fit.rms_m * 1e3
        ),
        None,
        None,
    )
}

/// The track moved by `offset` (world) and smoothed over `half` frames each side (local
/// quadratic regression of the translation and of the rotation's log about the frame's own;
/// tricube weights). Frames without a pose stay without.
pub fn correct_track(poses: &[Option<Pose>], offset: &Vector3<f64>, half: usize) -> Vec<Option<Pose>> {
    let shift = Translation3::from(*offset);
    let isos: Vec<Option<Isometry3<f64>>> = poses.iter().map(|p| p.as_ref().map(|p| shift * iso_from_pose(p))).collect();
    (0..isos.len())
        .map(|f| {
            let centre = isos[f]?;
            if half == 0 {
                return Some(pose_from_iso(&centre));
            }
            let lo = f.saturating_sub(half);
            let hi = (f + half).min(isos.len() - 1);
            let mut pts = Vec::new();
            for (i, iso) in isos.iter().enumerate().take(hi + 1).skip(lo) {
                let Some(iso) = iso else { continue };
                let x = (i as f64 - f as f64) / (half as f64 + 1.0);
                let w = (1.0 - x.abs().powi(3)).powi(3);
                let rot = (centre.rotation.inverse() * iso.rotation).scaled_axis();
                pts.push((x, w, iso.translation.vector, rot));
            }
            let t = regress_at_zero(pts.iter().map(|p| (p.0, p.1, p.2)));
            let r = regress_at_zero(pts.iter().map(|p| (p.0, p.1, p.3)));
            let (Some(t), Some(r)) = (t, r) else { return Some(pose_from_iso(&centre)) };
            let rotation = centre.rotation * UnitQuaternion::from_rotation_matrix(&Rotation3::from_scaled_axis(r));
            Some(pose_from_iso(&Isometry3::from_parts(Translation3::from(t), rotation)))
        })
        .collect()
}

/// Weighted quadratic least squares of `y(x)`, its value at 0 (`None` when degenerate).
fn regress_at_zero(pts: impl Iterator<Item = (f64, f64, Vector3<f64>)>) -> Option<Vector3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = [Vector3::zeros(); 3];
    for (x, w, y) in pts {
        let phi = Vector3::new(1.0, x, x * x);
        a += w * phi * phi.transpose();
        for k in 0..3 {
            b[k] += w * phi * y[k];
        }
    }
    let inv = a.try_inverse()?;
    let row = inv.row(0);
    Some(Vector3::new((row * b[0])[0], (row * b[1])[0], (row * b[2])[0]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose(t: Vector3<f64>, r: Vector3<f64>) -> Option<Pose> {
        Some(pose_from_iso(&Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(r))))
    }

    #[test]
    fn smoothing_keeps_a_quadratic_motion_and_takes_out_noise() {
        let mut rng = hoiprior_core::rng::Lcg::new(5);
        let truth: Vec<(Vector3<f64>, Vector3<f64>)> = (0..60)
            .map(|i| {
                let s = i as f64 / 30.0;
                (Vector3::new(0.1 * s, 0.2 * s * s, -0.05 * s), Vector3::new(0.3 * s, 0.1 * s * s, 0.0))
            })
            .collect();
        let noisy: Vec<Option<Pose>> = truth
            .iter()
            .map(|(t, r)| {
                let n = Vector3::new(rng.gauss(0.001), rng.gauss(0.001), rng.gauss(0.001));
                pose(t + n, *r)
            })
            .collect();
        let offset = Vector3::new(0.01, 0.0, -0.02);
        let out = correct_track(&noisy, &offset, 6);
        let err = |p: &[Option<Pose>]| -> f64 {
            p.iter().zip(&truth).map(|(p, (t, _))| (iso_from_pose(p.as_ref().unwrap()).translation.vector - t - offset).norm()).sum::<f64>()
                / truth.len() as f64
        };
        let raw = correct_track(&noisy, &offset, 0);
        assert!(err(&out) < 0.6 * err(&raw), "smoothed {} raw {}", err(&out), err(&raw));
        let clean: Vec<Option<Pose>> = truth.iter().map(|(t, r)| pose(*t, *r)).collect();
        let kept = correct_track(&clean, &Vector3::zeros(), 6);
        for (p, (t, r)) in kept.iter().zip(&truth) {
            let iso = iso_from_pose(p.as_ref().unwrap());
            assert!((iso.translation.vector - t).norm() < 1e-9, "a quadratic path is kept");
            assert!(iso.rotation.angle_to(&UnitQuaternion::from_scaled_axis(*r)) < 2e-3);
        }
    }
}
