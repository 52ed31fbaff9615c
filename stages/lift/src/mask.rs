//! The default object mask: the object is what the hand approaches.
//!
//! Given a frame's metric depth, the camera pose, the fingertip positions at the grasp
//! transition (on the object's surface, world, metres) and the hands' bones at this frame, a
//! pixel is a candidate when its back-projected point lies within `roi_radius` of the
//! fingertips, above the support plane (found once per object by RANSAC), and clear of both
//! hands; the mask is the set of candidates connected (3-D cells of `connect_step`) to seed
//! pixels near a fingertip. Distractors, the table and the hand are therefore excluded without
//! any learned model. Where depth cannot tell the object from the table (within the support
//! plane's tolerance band) or has holes (thin parts under stereo), the RGB decides: pixels of
//! the object's chromaticity connected to it in the image join the mask (see `ColourTest`).

use crate::depth::hand_pixels;
use crate::geometry::{Pinhole, Plane, distance_to_segments};
use crate::image::{Depth, Rgb};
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
    /// Colour refinement: pixels within this Mahalanobis distance of the object's chromaticity
    /// (and nearer to it than to the table's) join the mask; 0 turns it off.
    pub colour_distance: f64,
}

/// Object mask of one frame (1 = object) and the number of object pixels. With `rgb` and a
/// positive `p.colour_distance`, the mask is refined by colour (see `ColourTest`).
pub fn object_mask(
    k: &Pinhole,
    world_from_camera: &Isometry3<f64>,
    depth: &Depth,
    rgb: Option<&Rgb>,
    prompts: &Prompts,
    hand_bones: &[(Vector3<f64>, Vector3<f64>)],
    p: &MaskParams,
) -> (Vec<u8>, usize) {
    let (w, h) = (k.width, k.height);
    let mut world = vec![Vector3::zeros(); w * h];
    // Per pixel: 0 not a candidate, 1 above the support plane, 2 within its tolerance band, 3
    // within the hand clearance (not grown from, but colour may take it: tracking noise makes
    // the clearance wide, and a handle under the fingers lies within it).
    let mut cand = vec![0u8; w * h];
    let tol = p.plane_tolerance.max(prompts.plane_tolerance);
    for v in 0..h {
        for u in 0..w {
            let i = v * w + u;
            let z = depth.data[i] as f64;
            if !(z > 0.0 && z.is_finite()) {
                continue;
            }
            let x = world_from_camera * nalgebra::Point3::from(k.unproject(u, v, z));
            let x = x.coords;
            let height = prompts.support.distance(&x);
            if (x - prompts.center).norm() > p.roi_radius || height < -tol {
                continue;
            }
            world[i] = x;
            if distance_to_segments(&x, hand_bones) < p.hand_clearance {
                cand[i] = 3;
                continue;
            }
            cand[i] = if height < tol { 2 } else { 1 };
        }
    }
    let mut mask = grow(&world, &cand, &seeds(&world, &cand, prompts, p.seed_radius), p.connect_step);
    if let Some(rgb) = rgb.filter(|r| p.colour_distance > 0.0 && r.width == w && r.height == h) {
        // Where the hand has not arrived yet, a fingertip's pixel shows the object surface it
        // will touch: those pixels sample the object's colour too (a flat object can have
        // almost no pixels above the band). Pixels the tracked hand covers in the image are
        // neither samples nor part of the refined mask.
        // Two hand masks: a wide one (the hand clearance, tracking noise included) keeps the
        // colour samples off the hand, a narrow one (its fingers' width) keeps the mask off it
        // without cutting the object where the hand is about to grasp.
        let near_hand = hand_pixels(k, world_from_camera, hand_bones, p.hand_clearance);
        let on_hand = hand_pixels(k, world_from_camera, hand_bones, 0.6 * p.hand_clearance);
        let inv = world_from_camera.inverse();
        let mut tips = Vec::new();
        for f in &prompts.fingertips {
            let c = (inv * nalgebra::Point3::from(*f)).coords;
            if let Some((u, v)) = k.project(&c).filter(|_| c.z > 0.05) {
                for dv in -2i64..=2 {
                    for du in -2i64..=2 {
                        let (x, y) = (u as i64 + du, v as i64 + dv);
                        if x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h && near_hand[y as usize * w + x as usize] == 0 {
                            tips.push(y as usize * w + x as usize);
                        }
                    }
                }
            }
        }
        if let Some(colour) = ColourTest::fit(rgb, &cand, &mask, &tips, p.colour_distance) {
            mask = colour.refine(k, world_from_camera, depth, &cand, &mask, &tips, &on_hand, prompts, p);
        }
    }
    let count = mask.iter().filter(|&&m| m == 1).count();
    (mask, count)
}

/// Seeds of the region growing: candidates (`cand == 1`) within `radius` of a fingertip. Where
/// the surface next to the fingertips was not measured (stereo holes on surfaces seen
/// edge-on), the candidates nearest to the fingertips instead.
fn seeds(world: &[Vector3<f64>], cand: &[u8], prompts: &Prompts, radius: f64) -> Vec<usize> {
    let mut seeds = Vec::new();
    let mut nearest = Vec::new();
    for i in (0..world.len()).filter(|&i| cand[i] == 1) {
        let d = prompts.fingertips.iter().map(|f| (f - world[i]).norm()).fold(f64::INFINITY, f64::min);
        if d < radius {
            seeds.push(i);
        }
        nearest.push((d, i));
    }
    if seeds.len() < 5 && !nearest.is_empty() {
        nearest.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        let d0 = nearest[0].0;
        if d0 < 2.0 * radius {
            seeds = nearest.iter().take_while(|(d, _)| *d < d0 + 0.01).map(|(_, i)| *i).collect();
        }
    }
    seeds
}

/// Region growing in 3-D, not on the pixel grid, so holes in the depth (stereo leaves many) do
/// not cut the object apart: the candidates (`cand == 1`) are bucketed into cells of `step`
/// and the cells reachable from the seeds' cells through neighbouring occupied cells are the
/// object.
fn grow(world: &[Vector3<f64>], cand: &[u8], seeds: &[usize], step: f64) -> Vec<u8> {
    let key = |x: &Vector3<f64>| ((x.x / step).floor() as i64, (x.y / step).floor() as i64, (x.z / step).floor() as i64);
    let mut cells: Vec<((i64, i64, i64), usize)> = (0..world.len()).filter(|&i| cand[i] == 1).map(|i| (key(&world[i]), i)).collect();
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
    let mut mask = vec![0u8; world.len()];
    for (k, i) in &cells {
        if keys.binary_search(k).is_ok_and(|c| reached[c]) {
            mask[*i] = 1;
        }
    }
    mask
}

/// Chromaticity `(r, g) / (r + g + b)`: unchanged by shading and albedo brightness, which is
/// what separates an object from the table its base stands on. `None` for dark pixels.
fn chroma(p: &[u8]) -> Option<[f64; 2]> {
    let s = p[0] as f64 + p[1] as f64 + p[2] as f64;
    (s >= 60.0).then(|| [p[0] as f64 / s, p[1] as f64 / s])
}

/// A Gaussian over chromaticities: mean and the inverse of the (regularised) covariance.
struct ColourModel {
    mean: [f64; 2],
    inv: [f64; 3],
}

impl ColourModel {
    /// Robust: centred on the per-channel median, fitted to the samples within 0.06 of it
    /// (chromaticity units), then refitted without those beyond 3σ. A thin handle's samples
    /// include table pixels beside it, which would otherwise stretch the model onto the table.
    fn fit(samples: &[[f64; 2]]) -> Option<ColourModel> {
        if samples.len() < 30 {
            return None;
        }
        let median = |a: usize| {
            let mut v: Vec<f64> = samples.iter().map(|s| s[a]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        let m = [median(0), median(1)];
        let near: Vec<[f64; 2]> = samples.iter().filter(|s| (s[0] - m[0]).hypot(s[1] - m[1]) <= 0.06).copied().collect();
        let first = Self::fit_once(&near)?;
        let kept: Vec<[f64; 2]> = near.iter().filter(|s| first.d2(s) <= 9.0).copied().collect();
        Self::fit_once(&kept).or(Some(first))
    }

    fn fit_once(samples: &[[f64; 2]]) -> Option<ColourModel> {
        if samples.len() < 30 {
            return None;
        }
        let n = samples.len() as f64;
        let mean = [samples.iter().map(|s| s[0]).sum::<f64>() / n, samples.iter().map(|s| s[1]).sum::<f64>() / n];
        let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
        for s in samples {
            let (x, y) = (s[0] - mean[0], s[1] - mean[1]);
            a += x * x;
            b += x * y;
            c += y * y;
        }
        // Floor of 0.01 on the standard deviation: JPEG/H.264 chroma noise.
        let (a, b, c) = (a / n + 1e-4, b / n, c / n + 1e-4);
        let det = a * c - b * b;
        Some(ColourModel { mean, inv: [c / det, -b / det, a / det] })
    }

    /// Squared Mahalanobis distance.
    fn d2(&self, s: &[f64; 2]) -> f64 {
        let (x, y) = (s[0] - self.mean[0], s[1] - self.mean[1]);
        let [a, b, c] = self.inv;
        a * x * x + 2.0 * b * x * y + c * y * y
    }
}

/// The colour refinement of the depth mask (the GrabCut step, reduced to what depth and the
/// prompts leave open). Depth cannot tell an object from the table within the support plane's
/// tolerance band (a spatula lying flat), and stereo leaves holes on thin parts (its handle),
/// so there colour decides. A Gaussian over the chromaticity of the depth mask's pixels and of
/// the pixels at the fingertips (`tips`) is the object, one over the band's pixels the table; a
/// pixel is object-coloured when it is within `max_distance` (Mahalanobis) of the object's
/// model and nearer to it than to the table's. Hand-written because it is two 2-D Gaussians and
/// a flood fill; OpenCV's GrabCut (GMMs + graph cut) would bring the OpenCV dependency the
/// pipeline does not otherwise need.
struct ColourTest<'a> {
    rgb: &'a Rgb,
    object: ColourModel,
    table: ColourModel,
    limit: f64,
}

impl<'a> ColourTest<'a> {
    fn fit(rgb: &'a Rgb, cand: &[u8], mask: &[u8], tips: &[usize], max_distance: f64) -> Option<Self> {
        let px = |i: usize| &rgb.data[3 * i..3 * i + 3];
        let object: Vec<[f64; 2]> =
            (0..mask.len()).filter(|&i| mask[i] == 1).chain(tips.iter().copied()).filter_map(|i| chroma(px(i))).collect();
        let table: Vec<[f64; 2]> = (0..cand.len()).filter(|&i| cand[i] == 2 && mask[i] == 0).filter_map(|i| chroma(px(i))).collect();
        let (object, table) = (ColourModel::fit(&object)?, ColourModel::fit(&table)?);
        let limit = max_distance * max_distance;
        // An object the colour of the table (or samples that are mostly table) is left to depth.
        if table.d2(&object.mean) <= limit || object.d2(&table.mean) <= limit {
            return None;
        }
        Some(ColourTest { rgb, object, table, limit })
    }

    /// (object-coloured, table-coloured: beyond the object's limit and nearer the table's
    /// colour than the object's; skin is, on a wooden table) for pixel `i`.
    fn classify(&self, i: usize) -> (bool, bool) {
        let Some(c) = chroma(&self.rgb.data[3 * i..3 * i + 3]) else { return (false, false) };
        let (o, t) = (self.object.d2(&c), self.table.d2(&c));
        (o <= self.limit && o < t, o > self.limit && t < o)
    }

    /// The refined mask: the depth mask less its table-coloured pixels (window matching
    /// fattens the silhouette onto the table; a hand's pixels slip past its tracked bones), plus the object-coloured pixels
    /// connected to it or to the fingertips in the image (4-neighbours, also across the tracked
    /// hand's pixels `on_hand`, which are never the object), that are candidates by depth, or that have no depth and whose
    /// ray meets the support plane inside the ROI. Those have no depth; the stage gives them the plane's (see `lift_one`).
    #[allow(clippy::too_many_arguments)]
    fn refine(
        &self,
        k: &Pinhole,
        world_from_camera: &Isometry3<f64>,
        depth: &Depth,
        cand: &[u8],
        mask: &[u8],
        tips: &[usize],
        on_hand: &[u8],
        prompts: &Prompts,
        p: &MaskParams,
    ) -> Vec<u8> {
        let (w, h) = (k.width, k.height);
        let origin = world_from_camera.translation.vector;
        let allowed = |i: usize| -> bool {
            if on_hand[i] == 1 {
                return false;
            }
            // Depth that makes the pixel a candidate decides; depth that does not (below the
            // plane, off in the distance: stereo's mismatches on a thin handle) has no say.
            if depth.data[i] > 0.0 && cand[i] != 0 {
                return true;
            }
            let ray = world_from_camera.rotation * k.unproject(i % w, i / w, 1.0);
            prompts.support.ray_at_height(&origin, &ray, 0.0).is_some_and(|x| (x - prompts.center).norm() <= p.roi_radius)
        };
        let mut out = vec![0u8; w * h];
        let mut stack = Vec::new();
        for i in (0..w * h).filter(|&i| mask[i] == 1).chain(tips.iter().copied()) {
            let (object, table) = self.classify(i);
            if out[i] == 0 && ((mask[i] == 1 && !table) || (object && allowed(i))) {
                out[i] = 1;
                stack.push(i);
            }
        }
        // The fill passes under the hand (its pixels are visited, marked 2, never the object):
        // a handle the hand lies across continues on the hand's other side. Within 2 pixels of
        // the hand it also passes pixels of neither colour (the hand's shadow, its blended
        // edge).
        let mut ring = on_hand.to_vec();
        for i in (0..w * h).filter(|&i| on_hand[i] == 1) {
            let (u, v) = (i % w, i / w);
            for y in v.saturating_sub(2)..(v + 3).min(h) {
                for x in u.saturating_sub(2)..(u + 3).min(w) {
                    ring[y * w + x] = 1;
                }
            }
        }
        while let Some(i) = stack.pop() {
            let (u, v) = (i % w, i / w);
            let next = [(u > 0).then(|| i - 1), (u + 1 < w).then(|| i + 1), (v > 0).then(|| i - w), (v + 1 < h).then(|| i + w)];
            for j in next.into_iter().flatten() {
                if out[j] != 0 {
                    continue;
                }
                if on_hand[j] == 1 {
                    out[j] = 2;
                    stack.push(j);
                    continue;
                }
                let (object, table) = self.classify(j);
                if object && allowed(j) {
                    out[j] = 1;
                    stack.push(j);
                } else if ring[j] == 1 && !table {
                    out[j] = 2;
                    stack.push(j);
                }
            }
        }
        for o in &mut out {
            if *o == 2 {
                *o = 0;
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const W: usize = 160;
    const H: usize = 120;

    /// A camera 0.5 m above a table (z = 0) looking straight down; a red slab 4 mm thick
    /// (inside the plane tolerance) lies under the fingertips, a skin-coloured patch beside it.
    fn scene() -> (Pinhole, Isometry3<f64>, Depth, Rgb, Prompts) {
        let k = Pinhole { width: W, height: H, fx: 160.0, fy: 160.0, cx: 80.0, cy: 60.0 };
        let down = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let pose = Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.5), down);
        let (mut depth, mut rgb) = (vec![0.0f32; W * H], vec![0u8; W * H * 3]);
        let mut rng = hoiprior_core::rng::Lcg::new(9);
        for v in 0..H {
            for u in 0..W {
                let i = v * W + u;
                let ray = pose.rotation * k.unproject(u, v, 1.0);
                let at = |h: f64| pose.translation.vector + ray * ((h - 0.5) / ray.z);
                let slab = at(0.004);
                let on_slab = slab.x.abs() < 0.05 && slab.y.abs() < 0.02;
                let skin = slab.x > 0.07 && slab.x < 0.1 && slab.y.abs() < 0.02;
                let x = if on_slab { slab } else { at(0.0) };
                depth[i] = (pose.inverse() * nalgebra::Point3::from(x)).z as f32;
                let shade = 0.6 + 0.4 * rng.uniform();
                let c = if on_slab {
                    [0.85, 0.25, 0.2]
                } else if skin {
                    [0.93, 0.76, 0.64]
                } else {
                    [0.55, 0.42, 0.3]
                };
                for a in 0..3 {
                    rgb[3 * i + a] = (255.0 * c[a] * shade) as u8;
                }
            }
        }
        let tips = vec![Vector3::new(0.0, 0.0, 0.012), Vector3::new(0.01, 0.0, 0.012)];
        let prompts = Prompts {
            fingertips: tips,
            center: Vector3::new(0.005, 0.0, 0.012),
            support: Plane { n: Vector3::z(), d: 0.0 },
            plane_tolerance: 0.006,
        };
        (k, pose, Depth { width: W, height: H, data: depth }, Rgb { width: W, height: H, data: rgb }, prompts)
    }

    fn params(colour: f64) -> MaskParams {
        MaskParams {
            roi_radius: 0.25,
            plane_tolerance: 0.006,
            hand_clearance: 0.023,
            seed_radius: 0.035,
            connect_step: 0.012,
            colour_distance: colour,
        }
    }

    /// Depth alone cannot see an object within the plane's band; its colour can, and only its
    /// colour joins (not the table, not the skin-coloured patch).
    #[test]
    fn colour_finds_a_flat_object_that_depth_cannot() {
        let (k, pose, depth, rgb, prompts) = scene();
        let (_, by_depth) = object_mask(&k, &pose, &depth, Some(&rgb), &prompts, &[], &params(0.0));
        assert_eq!(by_depth, 0, "depth alone: nothing above the band");
        let (mask, n) = object_mask(&k, &pose, &depth, Some(&rgb), &prompts, &[], &params(3.0));
        let slab = (0..W * H).filter(|&i| rgb.data[3 * i] as u32 > 2 * rgb.data[3 * i + 1] as u32).collect::<Vec<_>>();
        let hit = slab.iter().filter(|&&i| mask[i] == 1).count();
        assert!(hit as f64 > 0.9 * slab.len() as f64, "{hit} of {} slab pixels", slab.len());
        assert!(n <= slab.len() + 5, "{n} mask pixels for a {}-pixel slab", slab.len());
        // Without an image the colour step is skipped.
        assert_eq!(object_mask(&k, &pose, &depth, None, &prompts, &[], &params(3.0)).1, 0);
    }

    /// Pixels on the tracked hand neither sample the colour nor join.
    #[test]
    fn the_hand_is_kept_out_of_the_colour_mask() {
        let (k, pose, depth, rgb, prompts) = scene();
        // A bone lying over the slab's left end, 2 cm above it.
        let bones = [(Vector3::new(-0.06, 0.0, 0.025), Vector3::new(-0.035, 0.0, 0.025))];
        let (mask, _) = object_mask(&k, &pose, &depth, Some(&rgb), &prompts, &bones, &params(3.0));
        let on_hand = hand_pixels(&k, &pose, &bones, 0.6 * 0.023);
        assert!(on_hand.contains(&1));
        assert!(mask.iter().zip(&on_hand).all(|(m, h)| !(*m == 1 && *h == 1)), "a hand pixel is in the mask");
        let n = mask.iter().filter(|&&m| m == 1).count();
        assert!(n > 150, "the rest of the slab is found: {n} pixels");
    }

    /// A hand lying across the slab does not cut it: the fill passes under the hand's pixels and
    /// takes the slab's far end, still never a hand pixel.
    #[test]
    fn the_colour_fill_passes_under_a_hand_across_the_object() {
        let (k, pose, depth, rgb, prompts) = scene();
        let bones = [(Vector3::new(-0.025, -0.04, 0.02), Vector3::new(-0.025, 0.04, 0.02))];
        let (mask, _) = object_mask(&k, &pose, &depth, Some(&rgb), &prompts, &bones, &params(3.0));
        let on_hand = hand_pixels(&k, &pose, &bones, 0.6 * 0.023);
        assert!(mask.iter().zip(&on_hand).all(|(m, h)| !(*m == 1 && *h == 1)), "a hand pixel is in the mask");
        // The slab's far end (x from −5 to −4.5 cm), beyond the hand from the fingertips.
        let (mut far, mut far_in) = (0, 0);
        for v in 0..H {
            for u in 0..W {
                let ray = pose.rotation * k.unproject(u, v, 1.0);
                let x = pose.translation.vector + ray * ((0.004 - 0.5) / ray.z);
                if x.x > -0.049 && x.x < -0.045 && x.y.abs() < 0.018 {
                    far += 1;
                    far_in += mask[v * W + u] as usize;
                }
            }
        }
        assert!(far > 10 && far_in * 10 >= far * 9, "{far_in} of the far end's {far} pixels in the mask");
    }

    /// A model fitted to object samples with a tenth of table pixels among them stays on the
    /// object's colour.
    #[test]
    fn the_colour_model_ignores_a_minority_of_outliers() {
        let mut rng = hoiprior_core::rng::Lcg::new(4);
        let mut samples: Vec<[f64; 2]> = (0..300).map(|_| [0.65 + 0.01 * rng.centered(), 0.19 + 0.01 * rng.centered()]).collect();
        samples.extend((0..30).map(|_| [0.43 + 0.01 * rng.centered(), 0.33 + 0.01 * rng.centered()]));
        let m = ColourModel::fit(&samples).unwrap();
        assert!((m.mean[0] - 0.65).abs() < 0.005 && (m.mean[1] - 0.19).abs() < 0.005, "{:?}", m.mean);
        assert!(m.d2(&[0.43, 0.33]) > 100.0, "the table's colour is far outside: {}", m.d2(&[0.43, 0.33]));
        assert!(ColourModel::fit(&samples[..20]).is_none(), "too few samples");
    }
}
