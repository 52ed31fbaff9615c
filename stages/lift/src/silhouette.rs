//! Silhouettes for the symmetry axis of estimated depth.
//!
//! Stereo depth measures a symmetric object's front arc to a few millimetres, but its
//! curvature, which a circle fit to the arc alone turns into the axis and radius, barely: a
//! radius a few millimetres short puts the axis as much toward the camera. The mask's sides
//! are the rays that graze the object, and across the line of sight they are good to a pixel.
//! [`edge_rays`] takes them from a frame's mask; [`refine_axis`] fits the axis and the radius
//! profile to the measured surface points and those rays together.
//!
//! Hand-written: the fit is a small Gauss–Newton problem (2 + one radius per slice unknowns)
//! on nalgebra; no library fits a surface of revolution to points and tangent rays.

use crate::geometry::Pinhole;
use nalgebra::{DMatrix, DVector, Isometry3, Vector2, Vector3};

/// A ray from a camera centre (`origin`) along unit `dir`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ray {
    pub origin: Vector3<f64>,
    pub dir: Vector3<f64>,
}

impl Ray {
    pub fn transformed(&self, t: &Isometry3<f64>) -> Ray {
        Ray { origin: (t * nalgebra::Point3::from(self.origin)).coords, dir: t.rotation * self.dir }
    }
}

/// The rays (world frame) through the sides of the object's silhouette in one frame: between
/// an object pixel (`mask == 1`) and its two next pixels across the projected vertical axis
/// (`up`, the support plane's normal, at `center`) when neither is the object, neither of the
/// three is the hand (`hand` painted), the next pixel's depth is not nearer than the object's
/// (an occluder), and the two pixels inward are the object too (a side, not a speck of a
/// sparse mask). The ray runs through the pixels' shared edge.
pub fn edge_rays(
    k: &Pinhole,
    world_from_camera: &Isometry3<f64>,
    mask: &[u8],
    depth: &[f32],
    hand: &[u8],
    center: &Vector3<f64>,
    up: &Vector3<f64>,
) -> Vec<Ray> {
    let inv = world_from_camera.inverse();
    let cam = |x: &Vector3<f64>| (inv * nalgebra::Point3::from(*x)).coords;
    let (Some(a), Some(b)) = (k.project(&cam(center)), k.project(&cam(&(center + up * 0.05)))) else {
        return Vec::new();
    };
    let Some(axis) = Vector2::new(b.0 - a.0, b.1 - a.1).try_normalize(1e-9) else { return Vec::new() };
    let across = (-axis.y, axis.x);
    let step = (across.0.round() as i64, across.1.round() as i64);
    let (w, h) = (k.width as i64, k.height as i64);
    let origin = world_from_camera.translation.vector;
    let mut rays = Vec::new();
    for v in 0..h {
        for u in 0..w {
            let i = (v * w + u) as usize;
            if mask[i] != 1 || hand[i] != 0 {
                continue;
            }
            for s in [1i64, -1] {
                let (dx, dy) = (s * step.0, s * step.1);
                let inside = |n: i64| u + n * dx >= 0 && u + n * dx < w && v + n * dy >= 0 && v + n * dy < h;
                if !inside(2) || !inside(-2) {
                    continue;
                }
                let at = |n: i64| ((v + n * dy) * w + u + n * dx) as usize;
                let (n1, n2) = (at(1), at(2));
                if mask[n1] == 1 || mask[n2] == 1 || hand[n1] != 0 || hand[n2] != 0 {
                    continue;
                }
                // A side, not a speck: two more object pixels inward.
                if mask[at(-1)] != 1 || mask[at(-2)] != 1 {
                    continue;
                }
                if depth[n1] > 0.0 && depth[i] > 0.0 && depth[n1] < depth[i] - 0.01 {
                    continue;
                }
                let (eu, ev) = (u as f64 + 0.5 + 0.5 * dx as f64, v as f64 + 0.5 + 0.5 * dy as f64);
                let d = Vector3::new((eu - k.cx) / k.fx, (ev - k.cy) / k.fy, 1.0).normalize();
                rays.push(Ray { origin, dir: world_from_camera.rotation * d });
            }
        }
    }
    rays
}

/// A fitted surface of revolution about a vertical axis (object frame, z up from the plane).
#[derive(Debug, Clone, PartialEq)]
pub struct AxisProfile {
    pub cx: f64,
    pub cy: f64,
    /// Radius per height slice of `slice` m from z = 0.
    pub radii: Vec<f64>,
    pub slice: f64,
    /// Height of the top (m).
    pub top: f64,
    /// Rays used (their grazing point lies between the plane and the top).
    pub rays_used: usize,
}

/// Fit the axis through (`cx`, `cy`) (start) and the radius of each `slice` from z = 0 to
/// `top` to the surface `points` (residual: distance to the axis − the slice's radius, scale
/// `sigma_points`) and the silhouette `rays` (residual: at the ray's point nearest to the axis
/// across, distance − radius, 0 for a ray grazing a vertical side; scale `sigma_rays`; the
/// points together and the rays together weigh as 200 independent ones at most), with Huber
/// weights and a
/// smoothness term on the profile. Rays whose nearest point is above the top or below the
/// base are not grazing the side and are left out. `None` with fewer than 20 points or a
/// singular system.
#[allow(clippy::too_many_arguments)]
pub fn refine_axis(
    points: &[Vector3<f64>],
    rays: &[Ray],
    cx: f64,
    cy: f64,
    slice: f64,
    top: f64,
    sigma_points: f64,
    sigma_rays: f64,
) -> Option<AxisProfile> {
    if points.len() < 20 || top <= slice {
        return None;
    }
    let ns = (top / slice).ceil() as usize;
    let slice_of = |z: f64| ((z / slice).max(0.0) as usize).min(ns - 1);
    let pts: Vec<&Vector3<f64>> = points.iter().filter(|p| p.z >= 0.0 && p.z < top).collect();
    let mut c = Vector2::new(cx, cy);
    let median_radii = |c: &Vector2<f64>| -> Vec<f64> {
        let mut per: Vec<Vec<f64>> = vec![Vec::new(); ns];
        for p in &pts {
            per[slice_of(p.z)].push((p.xy() - c).norm());
        }
        let med: Vec<Option<f64>> = per
            .iter_mut()
            .map(|r| {
                (!r.is_empty()).then(|| {
                    r.sort_by(f64::total_cmp);
                    r[r.len() / 2]
                })
            })
            .collect();
        let known: Vec<usize> = (0..ns).filter(|&k| med[k].is_some()).collect();
        (0..ns).map(|k| known.iter().min_by_key(|&&j| (j as i64 - k as i64).unsigned_abs()).and_then(|&j| med[j]).unwrap_or(0.0)).collect()
    };
    let mut r = median_radii(&c);
    // The radius at height `z`: linear between the slices' middles, as (slice, weight) pairs.
    let at = |z: f64| -> [(usize, f64); 2] {
        let x = (z / slice - 0.5).clamp(0.0, (ns - 1) as f64);
        let (k, f) = (x.floor() as usize, x - x.floor());
        [(k, 1.0 - f), ((k + 1).min(ns - 1), f)]
    };
    let radius = |r: &[f64], z: f64| at(z).iter().map(|&(k, w)| w * r[k]).sum::<f64>();
    // A ray's grazing point: where it passes nearest to the axis (across, in the plane). Exact
    // for vertical sides; `None` when that point is not between the plane and the top (the
    // ray passes over the top rim or under the base: not a side).
    let graze = |ray: &Ray, c: &Vector2<f64>| -> Option<Vector3<f64>> {
        let d2 = ray.dir.xy();
        if d2.norm_squared() < 1e-12 {
            return None;
        }
        let t = (c - ray.origin.xy()).dot(&d2) / d2.norm_squared();
        let q = ray.origin + ray.dir * t;
        (t > 0.0 && q.z > 0.5 * slice && q.z < top - 0.5 * slice).then_some(q)
    };
    // Stereo's errors are correlated over its matching window, and a mask's side is off by
    // the same pixel all along: thousands of points or rays are not thousands of independent
    // measurements. Together the points weigh as `EFFECTIVE` at most, and so do the rays (with
    // the rays unbounded, a few thousand of them at 640×480 outweighed the points 180 to 1 and
    // pulled a bottle's axis 25 mm along the line of sight, which the rays barely see).
    const EFFECTIVE: f64 = 200.0;
    let point_scale = (pts.len() as f64 / EFFECTIVE).max(1.0).sqrt();
    let ray_scale = (rays.len() as f64 / EFFECTIVE).max(1.0).sqrt();
    let m = 2 + ns;
    let huber = |e: f64| if e.abs() <= 1.5 { 1.0 } else { 1.5 / e.abs() };
    let mut used = 0;
    for _ in 0..15 {
        let mut ata = DMatrix::<f64>::zeros(m, m);
        let mut atb = DVector::<f64>::zeros(m);
        // One residual `e` with Jacobian entries `row` (unknown, value) and scale `s`.
        let mut add = |row: &[(usize, f64)], e: f64, s: f64, robust: bool| {
            let w = if robust { huber(e / s) } else { 1.0 } / (s * s);
            for &(a, va) in row {
                atb[a] -= w * va * e;
                for &(b, vb) in row {
                    ata[(a, b)] += w * va * vb;
                }
            }
        };
        // Distance to the axis − radius at the height, for a surface point or a grazing point:
        // (Jacobian row, residual).
        let residual = |q: &Vector3<f64>| -> ([(usize, f64); 4], f64) {
            let d = q.xy() - c;
            let rho = d.norm().max(1e-9);
            let [(k0, w0), (k1, w1)] = at(q.z);
            ([(0, -d.x / rho), (1, -d.y / rho), (2 + k0, -w0), (2 + k1, -w1)], rho - radius(&r, q.z))
        };
        for p in &pts {
            let (row, e) = residual(p);
            add(&row, e, sigma_points * point_scale, true);
        }
        used = 0;
        for ray in rays {
            if let Some(q) = graze(ray, &c) {
                let (row, e) = residual(&q);
                add(&row, e, sigma_rays * ray_scale, true);
                used += 1;
            }
        }
        // Smoothness: the profile's second difference within 2 mm per slice (tapers and
        // shoulders pass, a slice's noise does not), and a weak pull of every radius to its
        // start so that a slice without data is not free.
        for k in 1..ns.saturating_sub(1) {
            let e = r[k - 1] - 2.0 * r[k] + r[k + 1];
            add(&[(1 + k, 1.0), (2 + k, -2.0), (3 + k, 1.0)], e, 0.002, false);
        }
        for k in 0..ns {
            ata[(2 + k, 2 + k)] += 1e-6 / (sigma_points * sigma_points);
        }
        let dx = ata.lu().solve(&atb)?;
        c += Vector2::new(dx[0], dx[1]);
        for k in 0..ns {
            r[k] = (r[k] + dx[2 + k]).max(0.0);
        }
        if dx.norm() < 1e-6 {
            break;
        }
    }
    Some(AxisProfile { cx: c.x, cy: c.y, radii: r, slice, top, rays_used: used })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cylinder of radius 3 cm about (0.01, -0.02), 10 cm tall, seen from a camera 40 cm away
    /// and 30 cm up: its front arc (±50°) is measured with the radius 4 mm short (as a noisy arc
    /// fit would have it), the start axis is 4 mm toward the camera; the grazing rays put the
    /// axis and radius back.
    #[test]
    fn grazing_rays_correct_an_arc_fit_short_of_radius() {
        let (c, r): (Vector2<f64>, f64) = (Vector2::new(0.01, -0.02), 0.03);
        let cams: [Vector3<f64>; 3] = [Vector3::new(-0.4, -0.02, 0.3), Vector3::new(-0.38, 0.1, 0.32), Vector3::new(-0.36, -0.14, 0.28)];
        let mut points = Vec::new();
        let mut rays = Vec::new();
        for cam in &cams {
            let to = (c - cam.xy()).normalize();
            let base = (-to.y).atan2(-to.x);
            for j in 0..=20 {
                let a = base + (j as f64 / 20.0 - 0.5) * 100f64.to_radians();
                for zz in 0..10 {
                    let z = 0.005 + 0.01 * zz as f64;
                    // Measured points: on the true surface, as stereo sees the front.
                    points.push(Vector3::new(c.x + r * a.cos(), c.y + r * a.sin(), z));
                }
            }
            // Grazing rays: the 2-D tangents from the camera, at several heights.
            let d = (c - cam.xy()).norm();
            let half = (r / d).asin();
            for side in [-1.0, 1.0] {
                let rot = nalgebra::Rotation2::new(side * half);
                let dir2 = rot * to;
                let foot = cam.xy() + dir2 * (d * half.cos());
                for zz in 1..9 {
                    let target = Vector3::new(foot.x, foot.y, 0.01 * zz as f64 + 0.005);
                    rays.push(Ray { origin: *cam, dir: (target - cam).normalize() });
                }
            }
        }
        let toward = (cams[0].xy() - c).normalize() * 0.004;
        let start = c + toward;
        let fit = refine_axis(&points, &rays, start.x, start.y, 0.01, 0.1, 0.003, 0.0015).unwrap();
        let err = (Vector2::new(fit.cx, fit.cy) - c).norm();
        assert!(err < 0.001, "axis off by {:.2} mm", err * 1e3);
        let mean_r = fit.radii.iter().sum::<f64>() / fit.radii.len() as f64;
        assert!((mean_r - r).abs() < 0.001, "radius {mean_r}");
        assert!(fit.rays_used >= 30, "{} rays used", fit.rays_used);

        // Now the stereo arc is curved too much (as noise at the arc's ends makes it): the
        // points lie on a circle 4 mm narrower whose front is the true front. Fitted to them
        // alone, the axis is 4 mm toward the cameras; the grazing rays, which see the true
        // width, keep it within half of that.
        let narrow: Vec<Vector3<f64>> = points
            .iter()
            .map(|p| {
                let c2 = c + toward;
                let d = (p.xy() - c2).normalize() * (r - 0.004);
                Vector3::new(c2.x + d.x, c2.y + d.y, p.z)
            })
            .collect();
        let alone = refine_axis(&narrow, &[], c.x, c.y, 0.01, 0.1, 0.003, 0.0015).unwrap();
        let alone = (Vector2::new(alone.cx, alone.cy) - c).norm();
        let fit = refine_axis(&narrow, &rays, c.x, c.y, 0.01, 0.1, 0.003, 0.0015).unwrap();
        let err = (Vector2::new(fit.cx, fit.cy) - c).norm();
        assert!(alone > 0.003, "points alone: {:.2} mm", alone * 1e3);
        assert!(err < 0.5 * alone, "axis off by {:.2} mm with the rays, {:.2} mm without", err * 1e3, alone * 1e3);
    }

    /// The edge rays of a rectangle mask: one on each side of each row, through the pixel edge.
    #[test]
    fn edge_rays_come_from_the_sides_across_the_axis() {
        let k = Pinhole { width: 40, height: 30, fx: 40.0, fy: 40.0, cx: 20.0, cy: 15.0 };
        // Camera at the origin looking along +z; world "up" is −y (image up), so the projected
        // axis is vertical in the image and the sides are left and right.
        let pose = Isometry3::identity();
        let mut mask = vec![0u8; 40 * 30];
        for v in 10..20 {
            for u in 15..25 {
                mask[v * 40 + u] = 1;
            }
        }
        let depth = vec![1.0f32; 40 * 30];
        let mut hand = vec![0u8; 40 * 30];
        let rays = edge_rays(&k, &pose, &mask, &depth, &hand, &Vector3::new(0.0, 0.0, 1.0), &-Vector3::y());
        assert_eq!(rays.len(), 20);
        let left = rays.iter().filter(|r| r.dir.x < 0.0).count();
        assert_eq!(left, 10);
        // The left edge is at u = 15, i.e. x = (15 − 20) / 40 at z = 1.
        assert!(rays.iter().any(|r| ((r.dir.x / r.dir.z) + 5.0 / 40.0).abs() < 1e-9));
        // A speck (one pixel of a sparse mask) has no sides.
        let mut specked = mask.clone();
        specked[5 * 40 + 5] = 1;
        assert_eq!(edge_rays(&k, &pose, &specked, &depth, &hand, &Vector3::new(0.0, 0.0, 1.0), &-Vector3::y()).len(), 20);
        // The hand next to the right side hides it.
        for v in 10..20 {
            hand[v * 40 + 26] = 1;
        }
        let rays = edge_rays(&k, &pose, &mask, &depth, &hand, &Vector3::new(0.0, 0.0, 1.0), &-Vector3::y());
        assert_eq!(rays.len(), 10);
    }
}
