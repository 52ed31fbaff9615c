//! Metric depth without a depth sensor: multi-view stereo from the head's own motion.
//!
//! EgoDex gives RGB video and metric camera poses (ARKit), and the object is static until it is
//! grasped, so the frames before the grasp see it from several positions a few centimetres
//! apart. [`plane_sweep`] tests depth hypotheses on fronto-parallel planes of a reference view
//! (uniform in inverse depth): each source view is warped onto the reference through the plane,
//! compared by zero-mean normalised cross-correlation (ZNCC) over a square window, and the
//! per-source scores are aggregated robustly (mean of the better half, so a hand hiding the
//! object in one source does not decide). The winner is refined to sub-plane precision with a
//! parabola and kept only where the image has texture, the match is good and unambiguous.
//! Metric because the poses are. Written here rather than through OpenCV's SGBM because SGBM
//! needs rectified pairs and a single baseline, while plane sweep uses every pose as it is.

use crate::geometry::Pinhole;
use crate::image::Depth;
use nalgebra::{Isometry3, Vector3};
use serde::{Deserialize, Serialize};

/// Plane-sweep settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default, deny_unknown_fields)]
pub struct MvsConfig {
    /// Depth hypotheses (planes), uniform in inverse depth.
    pub planes: usize,
    /// Half size of the matching window (pixels; the window is 2r + 1 wide); 0 = the same
    /// angle at every resolution: 4 px at a 288 px focal length (the synthetic 320×240
    /// video), 8 px at 576 (640×480), 10 px at EgoDex's 736.
    pub window: usize,
    /// Aggregated ZNCC a match needs.
    pub min_score: f32,
    /// Standard deviation of the reference window's intensity (0–1 scale) a match needs.
    pub min_texture: f32,
    /// Source views per reference view.
    pub sources: usize,
    /// Smallest camera baseline for a source view (m).
    pub min_baseline_m: f64,
    /// Largest camera baseline for a source view (m): wider pairs see slanted surfaces too
    /// differently for window matching, and more of what the hand hides.
    pub max_baseline_m: f64,
    /// The best score must exceed the best score more than two planes away by this much
    /// (0 = no ambiguity test; the score curve of fine texture is broad, so the test mostly
    /// rejects good matches).
    pub min_margin: f32,
    /// Depth hypotheses span the fingertip depths ± this (m).
    pub depth_margin_m: f64,
    /// The intensity matched: `"value"` (the largest of R, G, B: a saturated object keeps its
    /// texture's full contrast) or `"luma"` (Rec. 601 grey, which dilutes a red or blue
    /// object's texture to a third).
    pub channel: String,
    /// A source pixel within this of a tracked hand bone (its projected capsule) shows the
    /// hand, not the scene: that source is left out of the pixel's score (0: off).
    pub hand_radius_m: f64,
}

impl Default for MvsConfig {
    fn default() -> Self {
        MvsConfig {
            planes: 192,
            window: 0,
            min_score: 0.85,
            min_texture: 0.02,
            sources: 4,
            min_baseline_m: 0.015,
            max_baseline_m: 0.06,
            min_margin: 0.0,
            depth_margin_m: 0.3,
            channel: "value".into(),
            hand_radius_m: 0.02,
        }
    }
}

impl MvsConfig {
    /// The window's half size in pixels for focal length `fx` (pixels).
    pub fn window_px(&self, fx: f64) -> usize {
        if self.window > 0 { self.window } else { ((4.0 * fx / 288.0).round() as usize).max(2) }
    }
}

/// A view for matching: grey image (0–1), `T_world_from_camera`, and where the tracked hands
/// are in it (1 = hand; empty = not known).
#[derive(Debug, Clone)]
pub struct GrayView {
    pub frame: usize,
    pub world_from_camera: Isometry3<f64>,
    pub gray: Vec<f32>,
    pub hand: Vec<u8>,
}

/// Pixels covered by the capsules of radius `radius` around the hand `bones` (world), seen
/// from `world_from_camera`: each bone is sampled every 2 mm and a disc of the capsule's
/// projected radius painted at each sample. Hand-written: a few hundred discs per frame.
pub fn hand_pixels(k: &Pinhole, world_from_camera: &Isometry3<f64>, bones: &[(Vector3<f64>, Vector3<f64>)], radius: f64) -> Vec<u8> {
    let mut out = vec![0u8; k.width * k.height];
    let inv = world_from_camera.inverse();
    for (a, b) in bones {
        let n = (((b - a).norm() / 0.002).ceil() as usize).max(1);
        for i in 0..=n {
            let x = a + (b - a) * (i as f64 / n as f64);
            let c = (inv * nalgebra::Point3::from(x)).coords;
            if c.z < 0.05 {
                continue;
            }
            let Some((u, v)) = k.project(&c) else { continue };
            for i in crate::geometry::disc_pixels(k, u, v, k.fx * radius / c.z) {
                out[i] = 1;
            }
        }
    }
    out
}

/// Summed-area table with one row and column of zeros in front.
struct Integral {
    w: usize,
    s: Vec<f64>,
}

impl Integral {
    fn new(w: usize, h: usize, f: impl Fn(usize) -> f64) -> Self {
        let mut s = vec![0.0; (w + 1) * (h + 1)];
        for y in 0..h {
            let mut row = 0.0;
            for x in 0..w {
                row += f(y * w + x);
                s[(y + 1) * (w + 1) + x + 1] = s[y * (w + 1) + x + 1] + row;
            }
        }
        Integral { w, s }
    }
    /// Sum over `[x0, x1) × [y0, y1)`.
    fn sum(&self, x0: usize, y0: usize, x1: usize, y1: usize) -> f64 {
        let w = self.w + 1;
        self.s[y1 * w + x1] - self.s[y0 * w + x1] - self.s[y1 * w + x0] + self.s[y0 * w + x0]
    }
}

fn bilinear(img: &[f32], w: usize, h: usize, x: f64, y: f64) -> Option<f32> {
    // Pixel centres at +0.5.
    let (x, y) = (x - 0.5, y - 0.5);
    if x < 0.0 || y < 0.0 || x >= (w - 1) as f64 || y >= (h - 1) as f64 {
        return None;
    }
    let (x0, y0) = (x as usize, y as usize);
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let i = y0 * w + x0;
    let top = img[i] * (1.0 - fx) + img[i + 1] * fx;
    let bottom = img[i + w] * (1.0 - fx) + img[i + w + 1] * fx;
    Some(top * (1.0 - fy) + bottom * fy)
}

/// Pick up to `n` source views for `reference` among `candidates`, by their **stereo
/// baseline toward `target`** (a world point on the object): the part of the camera
/// displacement perpendicular to the ray from the reference camera to the target. Moving along
/// that ray (a head leaning in toward the table) changes scale but gives almost no disparity
/// at the object, so it does not count. The baseline must lie in `[min_baseline,
/// max_baseline]`; views are spread by taking the largest baselines first and skipping views
/// closer than half the minimum baseline to one already taken.
pub fn pick_sources<'a>(
    reference: &GrayView,
    candidates: &'a [GrayView],
    target: &Vector3<f64>,
    n: usize,
    min_baseline: f64,
    max_baseline: f64,
) -> Vec<&'a GrayView> {
    let c0 = reference.world_from_camera.translation.vector;
    let ray = (target - c0).try_normalize(1e-9).unwrap_or_else(|| reference.world_from_camera.rotation * Vector3::z());
    let mut by_baseline: Vec<(f64, &GrayView)> = candidates
        .iter()
        .filter(|v| v.frame != reference.frame)
        .map(|v| ((v.world_from_camera.translation.vector - c0).cross(&ray).norm(), v))
        .filter(|(b, _)| *b >= min_baseline && *b <= max_baseline)
        .collect();
    by_baseline.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.frame.cmp(&b.1.frame)));
    let mut out: Vec<&GrayView> = Vec::new();
    for (_, v) in by_baseline {
        let c = v.world_from_camera.translation.vector;
        if out.iter().all(|o| (o.world_from_camera.translation.vector - c).norm() >= 0.5 * min_baseline) {
            out.push(v);
        }
        if out.len() == n {
            break;
        }
    }
    out
}

/// Depth of `reference` inside `roi` = `[u0, v0, u1, v1)` by plane sweep against `sources`,
/// hypotheses in `[z_near, z_far]`. Pixels without a reliable match are 0.
pub fn plane_sweep(
    k: &Pinhole,
    reference: &GrayView,
    sources: &[&GrayView],
    roi: [usize; 4],
    z_near: f64,
    z_far: f64,
    cfg: &MvsConfig,
) -> Depth {
    let (w, h) = (k.width, k.height);
    let mut out = Depth { width: w, height: h, data: vec![0.0; w * h] };
    let r = cfg.window_px(k.fx);
    let [u0, v0, u1, v1] = [roi[0].max(r), roi[1].max(r), roi[2].min(w.saturating_sub(r)), roi[3].min(h.saturating_sub(r))];
    if sources.is_empty() || u1 <= u0 || v1 <= v0 || cfg.planes < 3 || z_near <= 0.0 || z_far <= z_near {
        return out;
    }
    // Work on the ROI grown by the window.
    let (gx0, gy0, gx1, gy1) = (u0 - r, v0 - r, u1 + r, v1 + r);
    let (gw, gh) = (gx1 - gx0, gy1 - gy0);
    let refg: Vec<f64> = (0..gw * gh).map(|i| reference.gray[(gy0 + i / gw) * w + gx0 + i % gw] as f64).collect();
    let ir = Integral::new(gw, gh, |i| refg[i]);
    let ir2 = Integral::new(gw, gh, |i| refg[i] * refg[i]);
    let (rw, rh) = (u1 - u0, v1 - v0);
    let area = ((2 * r + 1) * (2 * r + 1)) as f64;
    let win = |x: usize, y: usize| (x - r, y - r, x + r + 1, y + r + 1);
    // Reference window statistics; pixels without texture are skipped.
    let mut ref_mean = vec![0.0; rw * rh];
    let mut ref_std = vec![0.0; rw * rh];
    for y in 0..rh {
        for x in 0..rw {
            let (a, b, c, d) = win(x + r, y + r);
            let m = ir.sum(a, b, c, d) / area;
            let var = (ir2.sum(a, b, c, d) / area - m * m).max(0.0);
            ref_mean[y * rw + x] = m;
            ref_std[y * rw + x] = var.sqrt();
        }
    }
    let inv_near = 1.0 / z_near;
    let inv_far = 1.0 / z_far;
    let inv_of = |p: usize| inv_far + (inv_near - inv_far) * p as f64 / (cfg.planes - 1) as f64;
    let mut volume = vec![f32::NEG_INFINITY; cfg.planes * rw * rh];
    let mut warped = vec![0.0f64; gw * gh];
    let mut valid = vec![0.0f64; gw * gh];
    let mut hand_hit = vec![0.0f64; gw * gh];
    let mut per_source = vec![0.0f32; sources.len() * rw * rh];
    for p in 0..cfg.planes {
        let z = 1.0 / inv_of(p);
        for (si, s) in sources.iter().enumerate() {
            let s_from_ref = s.world_from_camera.inverse() * reference.world_from_camera;
            let rot = s_from_ref.rotation.to_rotation_matrix().into_inner();
            let t = s_from_ref.translation.vector;
            hand_hit.fill(0.0);
            for gy in 0..gh {
                for gx in 0..gw {
                    let (u, v) = (gx0 + gx, gy0 + gy);
                    let ray = Vector3::new((u as f64 + 0.5 - k.cx) / k.fx, (v as f64 + 0.5 - k.cy) / k.fy, 1.0);
                    let q = rot * (ray * z) + t;
                    let i = gy * gw + gx;
                    match k.project(&q).and_then(|(x, y)| bilinear(&s.gray, w, h, x, y).map(|v| (v, x, y))) {
                        Some((val, x, y)) => {
                            warped[i] = val as f64;
                            let on_hand = !s.hand.is_empty() && s.hand[(y as usize).min(h - 1) * w + (x as usize).min(w - 1)] == 1;
                            if on_hand {
                                hand_hit[i] = 1.0;
                            }
                            valid[i] = 1.0;
                        }
                        None => {
                            warped[i] = 0.0;
                            valid[i] = 0.0;
                        }
                    }
                }
            }
            let ih = Integral::new(gw, gh, |i| hand_hit[i]);
            let iw = Integral::new(gw, gh, |i| warped[i]);
            let iw2 = Integral::new(gw, gh, |i| warped[i] * warped[i]);
            let irw = Integral::new(gw, gh, |i| warped[i] * refg[i]);
            let iv = Integral::new(gw, gh, |i| valid[i]);
            for y in 0..rh {
                for x in 0..rw {
                    let (a, b, c, d) = win(x + r, y + r);
                    let j = y * rw + x;
                    let score = if ih.sum(a, b, c, d) > 0.5 {
                        // The window lands on the hand in this source: no say.
                        f32::NAN
                    } else if iv.sum(a, b, c, d) < area - 0.5 || ref_std[j] < cfg.min_texture as f64 {
                        -1.0
                    } else {
                        let mw = iw.sum(a, b, c, d) / area;
                        let vw = (iw2.sum(a, b, c, d) / area - mw * mw).max(0.0);
                        let cov = irw.sum(a, b, c, d) / area - mw * ref_mean[j];
                        if vw < 1e-10 { -1.0 } else { (cov / (vw.sqrt() * ref_std[j])) as f32 }
                    };
                    per_source[si * rw * rh + j] = score;
                }
            }
        }
        // Robust aggregation: mean of the better half of the sources that see the scene there
        // (not the hand).
        let mut scores = Vec::with_capacity(sources.len());
        for j in 0..rw * rh {
            scores.clear();
            scores.extend((0..sources.len()).map(|si| per_source[si * rw * rh + j]).filter(|s| !s.is_nan()));
            if scores.is_empty() {
                continue;
            }
            scores.sort_by(|a, b| b.total_cmp(a));
            let keep = scores.len().div_ceil(2);
            volume[p * rw * rh + j] = scores[..keep].iter().sum::<f32>() / keep as f32;
        }
    }
    for y in 0..rh {
        for x in 0..rw {
            let j = y * rw + x;
            let col = |p: usize| volume[p * rw * rh + j];
            let (mut best, mut bp) = (f32::NEG_INFINITY, 0);
            for p in 0..cfg.planes {
                if col(p) > best {
                    best = col(p);
                    bp = p;
                }
            }
            if best < cfg.min_score || bp == 0 || bp + 1 == cfg.planes {
                continue;
            }
            if cfg.min_margin > 0.0 {
                let second = (0..cfg.planes).filter(|&p| p + 2 < bp || p > bp + 2).map(col).fold(f32::NEG_INFINITY, f32::max);
                if best - second < cfg.min_margin {
                    continue;
                }
            }
            let (a, b, c) = (col(bp - 1) as f64, best as f64, col(bp + 1) as f64);
            let denom = a - 2.0 * b + c;
            let off = if denom < -1e-9 { (0.5 * (a - c) / denom).clamp(-0.5, 0.5) } else { 0.0 };
            let inv = inv_of(bp) + off * (inv_near - inv_far) / (cfg.planes - 1) as f64;
            out.data[(v0 + y) * w + u0 + x] = (1.0 / inv) as f32;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// The automatic window keeps its angle across resolutions; an explicit one is kept.
    #[test]
    fn the_automatic_window_scales_with_the_focal_length() {
        let auto = MvsConfig::default();
        assert_eq!(auto.window_px(288.0), 4);
        assert_eq!(auto.window_px(576.0), 8);
        assert_eq!(auto.window_px(736.6), 10);
        assert_eq!(auto.window_px(60.0), 2);
        assert_eq!(MvsConfig { window: 6, ..MvsConfig::default() }.window_px(576.0), 6);
    }

    /// A textured plane at depth `z` seen by cameras 5 cm apart (96 px wide: 1 px of disparity
    /// is 14 cm of depth here, so millimetres mean sub-pixel matching): the sweep recovers `z`.
    #[test]
    fn plane_sweep_recovers_a_textured_plane() {
        let k = Pinhole { width: 96, height: 72, fx: 90.0, fy: 90.0, cx: 48.0, cy: 36.0 };
        let z = 0.8;
        let render = |cam: &Isometry3<f64>| -> Vec<f32> {
            let mut img = vec![0.0; 96 * 72];
            for v in 0..72 {
                for u in 0..96 {
                    let d = Vector3::new((u as f64 + 0.5 - 48.0) / 90.0, (v as f64 + 0.5 - 36.0) / 90.0, 1.0);
                    let dir = cam.rotation * d;
                    let t = (z - cam.translation.vector.z) / dir.z;
                    let p = cam.translation.vector + dir * t;
                    img[v * 96 + u] = (0.5 + 0.5 * hoiprior_datasets::render::solid_noise(&Vector3::new(p.x, p.y, 0.0))) as f32;
                }
            }
            img
        };
        let cams: Vec<Isometry3<f64>> = [0.0, 0.05, -0.05]
            .iter()
            .map(|&x| Isometry3::from_parts(Translation3::new(x, 0.01 * x, 0.0), UnitQuaternion::identity()))
            .collect();
        let views: Vec<GrayView> =
            cams.iter().enumerate().map(|(i, c)| GrayView { frame: i, world_from_camera: *c, gray: render(c), hand: Vec::new() }).collect();
        let sources = pick_sources(&views[0], &views, &Vector3::new(0.0, 0.0, z), 2, 0.02, 0.1);
        assert_eq!(sources.len(), 2);
        let d = plane_sweep(&k, &views[0], &sources, [10, 10, 86, 62], 0.5, 1.3, &MvsConfig { window: 4, ..MvsConfig::default() });
        let vals: Vec<f32> = d.data.iter().copied().filter(|v| *v > 0.0).collect();
        assert!(vals.len() > 1500, "{} matched pixels", vals.len());
        let mut err: Vec<f64> = vals.iter().map(|v| (*v as f64 - z).abs()).collect();
        err.sort_by(f64::total_cmp);
        let median = err[err.len() / 2];
        let within = err.iter().filter(|e| **e < 0.01).count() as f64 / err.len() as f64;
        assert!(median < 0.006 && within > 0.9, "median depth error {median} m, {within} within 1 cm");

        // Two more sources show a hand (noise) over the middle of the plane. Told where the
        // hand is, the sweep leaves them out there; not told, they outvote the good source.
        let hand_cam = |x: f64| Isometry3::from_parts(Translation3::new(x, 0.03, 0.0), UnitQuaternion::identity());
        let bone = (Vector3::new(-0.05, 0.0, 0.4), Vector3::new(0.05, 0.0, 0.4));
        let mut rng = hoiprior_core::rng::Lcg::new(3);
        let handed = |c: Isometry3<f64>, i: usize, told: bool, rng: &mut hoiprior_core::rng::Lcg| {
            let hand = hand_pixels(&k, &c, &[bone], 0.03);
            let mut gray = render(&c);
            for (g, h) in gray.iter_mut().zip(&hand) {
                if *h == 1 {
                    *g = rng.uniform() as f32;
                }
            }
            GrayView { frame: i, world_from_camera: c, gray, hand: if told { hand } else { Vec::new() } }
        };
        let covered = hand_pixels(&k, &cams[0], &[bone], 0.03);
        assert!(covered[36 * 96 + 48] == 1 && covered[5 * 96 + 5] == 0, "the bone's capsule covers the middle only");
        let centre = |told: bool, rng: &mut hoiprior_core::rng::Lcg| {
            let extra = [handed(hand_cam(0.04), 5, told, rng), handed(hand_cam(-0.04), 6, told, rng)];
            let srcs = vec![&views[1], &extra[0], &extra[1]];
            let d = plane_sweep(&k, &views[0], &srcs, [30, 26, 66, 46], 0.5, 1.3, &MvsConfig { window: 4, ..MvsConfig::default() });
            d.data.iter().filter(|v| (**v as f64 - z).abs() < 0.01).count()
        };
        let (told, not_told) = (centre(true, &mut rng), centre(false, &mut rng));
        assert!(told > 500 && not_told < told / 2, "{told} pixels right when told where the hand is, {not_told} when not");
    }
}
