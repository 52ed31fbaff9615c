//! The default object mask: the object is what the hand approaches.
//!
//! Given a frame's metric depth, the camera pose, the fingertip positions at the grasp
//! transition (on the object's surface, world, metres) and the hands' bones at this frame, a
//! pixel is a candidate when its back-projected point lies within `roi_radius` of the
//! fingertips, above the support plane (found once per object by RANSAC), and clear of both
//! hands; the mask is the set of candidates connected (4-neighbours, 3-D steps under
//! `connect_step`) to seed pixels near a fingertip. Distractors, the table and the hand are
//! therefore excluded without any learned model. Not done: colour refinement of the depth mask
//! (GrabCut), which would need OpenCV; the depth edges of the mask are already pixel-accurate
//! where depth is.

use crate::geometry::{Pinhole, Plane, distance_to_segments};
use crate::image::Depth;
use nalgebra::{Isometry3, Vector3};

/// Prompts and scene facts for one object.
#[derive(Debug, Clone)]
pub struct Prompts {
    /// Fingertips of the grasping hand at the transition (world, m).
    pub fingertips: Vec<Vector3<f64>>,
    /// Centre of the fingertips.
    pub center: Vector3<f64>,
    pub support: Plane,
    /// Points closer than this to the support plane are the plane (m; grows with depth noise).
    pub plane_tolerance: f64,
}

/// Settings of the default mask.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MaskParams {
    pub roi_radius: f64,
    pub plane_tolerance: f64,
    pub hand_clearance: f64,
    pub seed_radius: f64,
    pub connect_step: f64,
}

/// Object mask of one frame (1 = object) and the number of object pixels.
pub fn object_mask(
    k: &Pinhole,
    world_from_camera: &Isometry3<f64>,
    depth: &Depth,
    prompts: &Prompts,
    hand_bones: &[(Vector3<f64>, Vector3<f64>)],
    p: &MaskParams,
) -> (Vec<u8>, usize) {
    let (w, h) = (k.width, k.height);
    let mut world = vec![Vector3::zeros(); w * h];
    let mut cand = vec![false; w * h];
    let mut seeds = Vec::new();
    let mut nearest = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = depth.data[i] as f64;
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            let x = world_from_camera * nalgebra::Point3::from(k.unproject(u, v, z));
            let x = x.coords;
            if (x - prompts.center).norm() > p.roi_radius || prompts.support.distance(&x) < p.plane_tolerance.max(prompts.plane_tolerance) {
                continue;
            }
            if distance_to_segments(&x, hand_bones) < p.hand_clearance {
                continue;
            }
            world[i] = x;
            cand[i] = true;
            let d = prompts.fingertips.iter().map(|f| (f - x).norm()).fold(f64::INFINITY, f64::min);
            if d < p.seed_radius {
                seeds.push(i);
            }
            nearest.push((d, i));
        }
    }
    // Where the surface next to the fingertips was not measured (stereo holes on surfaces seen
    // edge-on), the seeds are the candidates nearest to the fingertips instead.
    if seeds.len() < 5 && !nearest.is_empty() {
        nearest.sort_by(|a, b| a.0.total_cmp(&b.0));
        let d0 = nearest[0].0;
        if d0 < 2.0 * p.seed_radius {
            seeds = nearest.iter().take_while(|(d, _)| *d < d0 + 0.01).map(|(_, i)| *i).collect();
        }
    }
    // Region growing in 3-D, not on the pixel grid, so holes in the depth (stereo leaves
    // many) do not cut the object apart: candidates are bucketed into cells of `connect_step`
    // and the cells reachable from the seeds' cells through neighbouring occupied cells are
    // the object.
    let step = p.connect_step;
    let key = |x: &Vector3<f64>| ((x.x / step).floor() as i64, (x.y / step).floor() as i64, (x.z / step).floor() as i64);
    let mut cells: Vec<((i64, i64, i64), usize)> = (0..w * h).filter(|&i| cand[i]).map(|i| (key(&world[i]), i)).collect();
    cells.sort_unstable();
    let mut keys: Vec<(i64, i64, i64)> = cells.iter().map(|c| c.0).collect();
    keys.dedup();
    let mut reached = vec![false; keys.len()];
    let mut queue: Vec<usize> = seeds.iter().filter_map(|&i| keys.binary_search(&key(&world[i])).ok()).collect();
    for &q in &queue {
        reached[q] = true;
    }
    while let Some(c) = queue.pop() {
        let (a, b, cc) = keys[c];
        for da in -1..=1 {
            for db in -1..=1 {
                for dc in -1..=1 {
                    if let Ok(n) = keys.binary_search(&(a + da, b + db, cc + dc))
                        && !reached[n]
                    {
                        reached[n] = true;
                        queue.push(n);
                    }
                }
            }
        }
    }
    let mut mask = vec![0u8; w * h];
    let mut count = 0;
    for (k, i) in &cells {
        if keys.binary_search(k).is_ok_and(|c| reached[c]) {
            mask[*i] = 1;
            count += 1;
        }
    }
    (mask, count)
}
