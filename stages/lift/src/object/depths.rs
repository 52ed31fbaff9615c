//! The depth of the fused frames: one depth map per view from the depth provider (frames it
//! has no depth for are skipped), then, for estimated depth, the multi-view consistency filter.

use super::Grasp;
use crate::geometry::{self, Pinhole, pt};
use crate::provider::{DepthProvider, DepthRequest};
use crate::source::FrameSource;
use crate::{LiftError, StepTimes, WARN, image};
use hoiprior_schemas::stage::{Severity, StageWarning};
use nalgebra::{Isometry3, Point3};
use std::collections::BTreeMap;
use std::time::Instant;

/// A fused frame's depth: the frame, `T_world_from_camera` and the depth map.
pub(crate) type FrameDepth = (usize, Isometry3<f64>, image::Depth);

/// Depth of every view in `views` (with the window as the provider's sources), filtered for
/// multi-view consistency when estimated, and the number of valid depth pixels over them.
/// Errors when no view has depth or there are fewer than `min_depth_points` valid pixels.
#[allow(clippy::too_many_arguments)]
pub(super) fn fused_depths(
    g: &Grasp<'_>,
    provider: &mut dyn DepthProvider,
    frames: &mut dyn FrameSource,
    window: &[(usize, Isometry3<f64>)],
    views: &[(usize, Isometry3<f64>)],
    estimated: bool,
    warnings: &mut Vec<StageWarning>,
    times: &mut StepTimes,
) -> Result<(Vec<FrameDepth>, usize), LiftError> {
    let (cfg, k, side, frame) = (g.cfg, g.k, g.side, g.frame);
    let episode_err = LiftError::Object;
    let t0 = Instant::now();
    let mut depths = Vec::with_capacity(views.len());
    let mut skipped = Vec::new();
    let hand_bones: BTreeMap<usize, geometry::Bones> = window.iter().map(|(f, _)| (*f, g.bones_at(*f))).collect();
    for &(f, pose) in views {
        let req = DepthRequest { frame: f, k, world_from_camera: pose, window, anchors: &g.tips, hand_bones: &hand_bones };
        match provider.depth(&req, frames) {
            Ok(d) if d.width == k.width && d.height == k.height => depths.push((f, pose, d)),
            Ok(d) => {
                return Err(LiftError::Provider {
                    provider: provider.name(),
                    reason: format!("frame {f}: depth is {}×{}, the camera is {}×{}", d.width, d.height, k.width, k.height),
                });
            }
            Err(e @ LiftError::NoDepthAt { .. }) => skipped.push(e.to_string()),
            Err(e) => return Err(e),
        }
    }
    if depths.is_empty() {
        return Err(episode_err(format!("no depth in any of the {} frames: {}", views.len(), skipped.join("; "))));
    }
    if !skipped.is_empty() {
        warnings.push(WARN.make(
            Severity::Info,
            "frames_without_depth",
            format!("{} of {} frames had no depth and were skipped: {}", skipped.len(), views.len(), skipped[0]),
            Some(side),
            Some(frame),
        ));
    }
    if cfg.min_consistent_views > 0 && estimated && depths.len() > cfg.min_consistent_views {
        consistency_filter(k, &mut depths, cfg.min_consistent_views, cfg.consistency_tolerance, cfg.max_free_space_ratio);
    }
    let depth_points: usize = depths.iter().map(|d| d.2.valid()).sum();
    times.depth_s += t0.elapsed().as_secs_f64();
    if depth_points < cfg.min_depth_points {
        return Err(episode_err(format!(
            "too few depth points: {depth_points} valid pixels over {} frames (need {}), depth from {}",
            depths.len(),
            cfg.min_depth_points,
            provider.name()
        )));
    }
    Ok((depths, depth_points))
}

/// Multi-view consistency (as in COLMAP's fusion): a depth pixel is kept when its point,
/// projected into the other fused frames, agrees with their depth within `tol` (relative) in
/// at least `min_views` of them and (with `free_ratio` > 0) no more than `free_ratio` times as
/// many see past it. The object is static before the grasp, so mismatches are stereo outliers
/// (or the moving hand, which the mask drops anyway).
pub(crate) fn consistency_filter(
    k: &Pinhole,
    depths: &mut [(usize, Isometry3<f64>, image::Depth)],
    min_views: usize,
    tol: f64,
    free_ratio: f64,
) {
    let snapshot: Vec<(Isometry3<f64>, image::Depth)> = depths.iter().map(|d| (d.1.inverse(), d.2.clone())).collect();
    for (i, (_, pose, d)) in depths.iter_mut().enumerate() {
        for v in 0..k.height {
            for u in 0..k.width {
                let z = d.data[v * k.width + u] as f64;
                if z <= 0.0 {
                    continue;
                }
                let x = *pose * pt(&k.unproject(u, v, z));
                let (agree, past) = depth_votes(k, &snapshot, &x, tol, i);
                if agree < min_views || (free_ratio > 0.0 && past as f64 > free_ratio * agree as f64) {
                    d.data[v * k.width + u] = 0.0;
                }
            }
        }
    }
}

/// How many of the depth maps (`(camera_from_world, depth)`, all but the `skip`th) see the
/// world point `x` (their depth at its pixel within `tol` × its depth), and how many see past
/// it (farther by more than that).
fn depth_votes(k: &Pinhole, depths: &[(Isometry3<f64>, image::Depth)], x: &Point3<f64>, tol: f64, skip: usize) -> (usize, usize) {
    let (mut agree, mut past) = (0, 0);
    for (j, (inv, other)) in depths.iter().enumerate() {
        if j == skip {
            continue;
        }
        let c = (inv * x).coords;
        if let Some((pu, pv)) = k.project(&c).and_then(|(a, b)| k.pixel(a, b)) {
            let dz = other.data[pv * k.width + pu] as f64;
            if dz > 0.0 && (dz - c.z).abs() < tol * c.z {
                agree += 1;
            } else if dz > c.z * (1.0 + tol) {
                past += 1;
            }
        }
    }
    (agree, past)
}
