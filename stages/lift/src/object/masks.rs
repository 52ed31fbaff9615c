//! The support plane (RANSAC over the scene points near the fingertips, with the depth noise
//! measured about it) and the object masks of the fused frames (from the mask provider; with
//! estimated depth the silhouette rays are collected and the masks eroded at depth edges; a
//! flat object's mask holes are filled with the plane's depth), and the object points they give.

use super::Grasp;
use super::depths::FrameDepth;
use crate::geometry::{self, Pinhole, Plane, pt, ransac_plane};
use crate::mask::Prompts;
use crate::provider::{MaskProvider, MaskRequest, ObservedView};
use crate::source::FrameSource;
use crate::{LiftError, StepTimes, WARN, depth, image, silhouette};
use hoiprior_schemas::stage::{Severity, StageWarning};
use nalgebra::{Isometry3, Vector3};
use std::time::Instant;

/// The support plane, the depth noise measured about it (m), and the mask prompts.
pub(super) struct SupportPlane {
    pub(super) support: Plane,
    pub(super) noise: f64,
    pub(super) prompts: Prompts,
}

/// The masked views and, with estimated depth, the silhouette's edge rays and the sum of the
/// views' pixel scales at the object (m per pixel).
pub(super) struct Seen {
    pub(super) observed: Vec<ObservedView>,
    pub(super) rays: Vec<silhouette::Ray>,
    pub(super) ray_scale: f64,
}

/// Support plane by RANSAC over the scene points near the fingertips, hands excluded (a
/// horizontal plane under the lowest point, with a warning, when none is found), the depth
/// noise from the spread of the points about it, and the prompts of the mask step.
pub(super) fn support_plane(
    g: &Grasp<'_>,
    depths: &[FrameDepth],
    views: &[(usize, Isometry3<f64>)],
    warnings: &mut Vec<StageWarning>,
) -> SupportPlane {
    let (cfg, k, side, frame, center) = (g.cfg, g.k, g.side, g.frame, g.center);
    let mut scene = Vec::new();
    for (f, pose, d) in depths {
        let bones = g.bones_at(*f);
        for v in (0..k.height).step_by(2) {
            for u in (0..k.width).step_by(2) {
                let z = d.at(u, v) as f64;
                if z > 0.0 {
                    let x = (pose * pt(&k.unproject(u, v, z))).coords;
                    // The plane may lie farther than the object (a bottle grasped by the neck).
                    if (x - center).norm() < cfg.roi_radius_m + 0.1 && geometry::distance_to_segments(&x, &bones) > cfg.hand_clearance_m {
                        scene.push(x);
                    }
                }
            }
        }
        if scene.len() > 20_000 {
            break;
        }
    }
    let up_hint = views[0].1.translation.vector - center;
    let support = match ransac_plane(&scene, cfg.plane_tolerance_m, 300, &up_hint, cfg.seed) {
        Some((p, count)) if count * 5 >= scene.len() && p.distance(&center) > -0.01 => p,
        _ => {
            warnings.push(WARN.make(
                Severity::Warning,
                "no_support_plane",
                "no support plane under the fingertips: the object is taken to rest on a horizontal plane under its lowest point".into(),
                Some(side),
                Some(frame),
            ));
            let low = scene.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
            Plane { n: Vector3::z(), d: -(if low.is_finite() { low } else { center.z - 0.1 }) }
        }
    };
    // Depth noise, from the spread of the points about the plane: thresholds scale with it
    // (recorded depth: about a millimetre; stereo from video: several).
    let mut near_plane: Vec<f64> = scene.iter().map(|p| support.distance(p)).filter(|d| d.abs() < 0.02).collect();
    near_plane.sort_by(f64::total_cmp);
    let noise = if near_plane.len() > 50 {
        let med = near_plane[near_plane.len() / 2];
        let mut dev: Vec<f64> = near_plane.iter().map(|d| (d - med).abs()).collect();
        dev.sort_by(f64::total_cmp);
        1.4826 * dev[dev.len() / 2]
    } else {
        0.0
    };
    let plane_tolerance = cfg.plane_tolerance_m.max(3.0 * noise);
    let prompts = Prompts { fingertips: g.tips.clone(), center, support, plane_tolerance };
    SupportPlane { support, noise, prompts }
}

/// The object mask of every fused frame from the mask provider. With estimated depth, the
/// silhouette's edge rays are collected (before the erosion) and the masks eroded at depth
/// edges; a flat object's holes then get the plane's depth ([`fill_flat_object`]).
pub(super) fn object_views(
    g: &Grasp<'_>,
    provider: &mut dyn MaskProvider,
    frames: &mut dyn FrameSource,
    depths: Vec<FrameDepth>,
    prompts: &Prompts,
    estimated: bool,
) -> Result<Seen, LiftError> {
    let (cfg, k, center) = (g.cfg, g.k, g.center);
    let support = prompts.support;
    let mut observed: Vec<ObservedView> = Vec::with_capacity(depths.len());
    let mut rays: Vec<silhouette::Ray> = Vec::new();
    let mut ray_scale = 0.0;
    for (f, pose, d) in depths {
        let bones = g.bones_at(f);
        let req = MaskRequest { frame: f, k, world_from_camera: pose, depth: &d, prompts, hand_bones: &bones };
        let mut m = provider.mask(&req, frames)?;
        if m.len() != k.width * k.height {
            return Err(LiftError::Provider { provider: provider.name(), reason: format!("frame {f}: mask has {} pixels", m.len()) });
        }
        if estimated && cfg.silhouette_px > 0.0 {
            // The silhouette before the erosion below, which moves it inward.
            let hand = depth::hand_pixels(k, &pose, &bones, 0.6 * cfg.hand_clearance_m);
            rays.extend(silhouette::edge_rays(k, &pose, &m, &d.data, &hand, &center, &support.n));
            ray_scale += (pose.translation.vector - center).norm() / k.fx;
        }
        if estimated && cfg.edge_erosion_px > 0 {
            erode_at_depth_edges(&mut m, &d, cfg.edge_erosion_px);
        }
        observed.push(ObservedView { frame: f, world_from_camera: pose, depth: d, mask: m });
    }
    fill_flat_object(k, &mut observed, &support, prompts.plane_tolerance);
    Ok(Seen { observed, rays, ray_scale })
}

/// The object pixels with depth over the masked views (the mask step's time ends here, from
/// `t0`). Errors when fewer than `min_object_points`: the object was not seen.
pub(super) fn count_object_points(
    g: &Grasp<'_>,
    observed: &[ObservedView],
    times: &mut StepTimes,
    t0: Instant,
) -> Result<usize, LiftError> {
    let (cfg, side, frame) = (g.cfg, g.side, g.frame);
    let counts: Vec<usize> =
        observed.iter().map(|v| v.mask.iter().zip(&v.depth.data).filter(|(m, z)| **m == 1 && **z > 0.0).count()).collect();
    times.mask_s += t0.elapsed().as_secs_f64();
    let object_points: usize = counts.iter().sum();
    if object_points < cfg.min_object_points {
        return Err(LiftError::Object(format!(
            "object not visible: {object_points} object pixels over {} frames near the {} hand's fingertips at frame {frame} (need {})",
            observed.len(),
            side.as_str(),
            cfg.min_object_points
        )));
    }
    Ok(object_points)
}

/// The object points (world) of the masked views: every object pixel with depth, unprojected.
pub(super) fn object_points(k: &Pinhole, observed: &[ObservedView]) -> Vec<Vector3<f64>> {
    let mut points: Vec<Vector3<f64>> = Vec::new();
    for v in observed {
        for (i, (&m, &z)) in v.mask.iter().zip(&v.depth.data).enumerate() {
            if m == 1 && z > 0.0 {
                points.push((v.world_from_camera * pt(&k.unproject(i % k.width, i / k.width, z as f64))).coords);
            }
        }
    }
    points
}

/// A flat object (four fifths of its measured mask pixels lower than twice the support plane's
/// tolerance, as a spatula lying on the table, or five times as many holes as measured pixels
/// with the median measured pixel that low): its mask pixels without depth (the colour
/// refinement adds them, stereo leaves holes on thin parts such as a handle) get the depth of
/// the plane raised to the median measured height within 1.5 cm of them (the object's median
/// where fewer than 5 pixels are measured there; at most the tolerance), so fusion
/// sees the object's whole footprint. Other objects are left as they are: a hole on a can's
/// side is not on the plane.
pub(crate) fn fill_flat_object(k: &Pinhole, views: &mut [ObservedView], support: &Plane, tolerance: f64) {
    let mut measured = Vec::new();
    let mut holes = 0usize;
    for v in views.iter() {
        for (i, (&m, &z)) in v.mask.iter().zip(&v.depth.data).enumerate() {
            if m != 1 {
                continue;
            }
            if z > 0.0 {
                measured.push((v.world_from_camera * pt(&k.unproject(i % k.width, i / k.width, z as f64))).coords);
            } else {
                holes += 1;
            }
        }
    }
    if holes == 0 || measured.len() < 20 {
        return;
    }
    let mut heights: Vec<f64> = measured.iter().map(|x| support.distance(x)).collect();
    heights.sort_by(f64::total_cmp);
    // A thin handle is mostly holes: its few measured pixels are its edges and the blade, so
    // the 80th percentile can sit on a raised edge; five holes per measured pixel with a low
    // median still says flat.
    let mostly_holes = holes >= 5 * heights.len() && heights[heights.len() / 2] < 2.0 * tolerance;
    if heights[heights.len() * 4 / 5] >= 2.0 * tolerance && !mostly_holes {
        return;
    }
    let median = heights[heights.len() / 2].clamp(0.002, tolerance);
    // The height near each hole: the median of the measured pixels within `CELL` of it (in
    // the plane), so a handle standing higher than the blade keeps its height.
    const CELL: f64 = 0.015;
    let frame = geometry::plane_frame(support, &measured[0]).inverse();
    let cell = |x: &Vector3<f64>| {
        let p = (frame * pt(x)).coords;
        ((p.x / CELL).floor() as i64, (p.y / CELL).floor() as i64)
    };
    let mut cells: Vec<((i64, i64), f64)> = measured.iter().map(|x| (cell(x), support.distance(x))).collect();
    cells.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let local = |x: &Vector3<f64>| -> f64 {
        let (a, b) = cell(x);
        let mut near: Vec<f64> = Vec::new();
        for da in -1..=1 {
            let lo = cells.partition_point(|c| c.0 < (a + da, b - 1));
            let hi = cells.partition_point(|c| c.0 <= (a + da, b + 1));
            near.extend(cells[lo..hi].iter().map(|c| c.1));
        }
        if near.len() < 5 {
            return median;
        }
        near.sort_by(f64::total_cmp);
        near[near.len() / 2].clamp(0.002, tolerance)
    };
    for v in views.iter_mut() {
        let origin = v.world_from_camera.translation.vector;
        let to_camera = v.world_from_camera.inverse();
        for i in 0..v.mask.len() {
            if v.mask[i] != 1 || v.depth.data[i] > 0.0 {
                continue;
            }
            let ray = v.world_from_camera.rotation * k.unproject(i % k.width, i / k.width, 1.0);
            let Some(x) = support.ray_at_height(&origin, &ray, median) else { continue };
            if let Some(x) = support.ray_at_height(&origin, &ray, local(&x)) {
                v.depth.data[i] = (to_camera * pt(&x)).coords.z as f32;
            }
        }
    }
}

/// Drop object pixels within `e` pixels (square neighbourhood) of a pixel that has depth and is
/// not the object: the silhouette, where window matching smears depth. Holes in the depth do
/// not erode.
pub(crate) fn erode_at_depth_edges(mask: &mut [u8], depth: &image::Depth, e: usize) {
    let (w, h) = (depth.width, depth.height);
    let edge: Vec<bool> = (0..w * h).map(|i| mask[i] != 1 && depth.data[i] > 0.0).collect();
    let src = mask.to_vec();
    for v in 0..h {
        for u in 0..w {
            if src[v * w + u] != 1 {
                continue;
            }
            let near =
                (v.saturating_sub(e)..(v + e + 1).min(h)).any(|y| (u.saturating_sub(e)..(u + e + 1).min(w)).any(|x| edge[y * w + x]));
            if near {
                mask[v * w + u] = 0;
            }
        }
    }
}
