//! Volumetric fusion and shape completion in the object (support-plane) frame.
//!
//! [`Volume`] integrates masked metric depth as a truncated signed distance (projective TSDF,
//! Curless & Levoy; the same scheme as Open3D's `ScalableTSDFVolume`, written here because
//! Open3D has no Rust binding and the integration is one loop): object pixels update the
//! running mean of the truncated distance, any pixel that sees past a voxel votes it free
//! (space carving). [`complete`] turns that into a closed field: observed voxels keep their
//! distance, free voxels are outside, and unknown voxels are decided by a shape prior:
//! * `revolve` — for rotationally symmetric objects (axis along the plane normal, fitted to the
//!   observed surface): the field averaged over angle at each (radius, height) bin, so the
//!   unseen side is the seen side turned about the axis;
//! * `extrude` — for the others: the space below an observed surface, down to the support
//!   plane, is inside (objects rest on the plane; what is under their top is them).
//!
//! The surface is extracted with `hoiprior_core::mesh::marching_tetrahedra` (closed and
//! oriented by construction) and reduced to its largest connected component.

use crate::geometry::Pinhole;
use crate::image::Depth;
use nalgebra::{DMatrix, DVector, Isometry3, Point3, Vector3};

/// A TSDF volume over `[origin, origin + dims·voxel)` in the object frame.
#[derive(Debug, Clone)]
pub struct Volume {
    pub origin: Vector3<f64>,
    pub voxel: f64,
    pub dims: [usize; 3],
    pub trunc: f64,
    /// Sum of truncated distances (m) from object pixels.
    sdf_sum: Vec<f32>,
    /// Number of object-pixel observations.
    weight: Vec<u16>,
    /// Number of free-space votes.
    free: Vec<u16>,
}

/// Voxel state after fusion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell {
    /// Truncated signed distance observed (m).
    Observed(f32),
    Free,
    Unknown,
}

impl Volume {
    pub fn new(lo: Vector3<f64>, hi: Vector3<f64>, voxel: f64, trunc: f64) -> Self {
        let dims = [0, 1, 2].map(|a| (((hi[a] - lo[a]) / voxel).ceil() as usize).max(2));
        let n = dims[0] * dims[1] * dims[2];
        Volume { origin: lo, voxel, dims, trunc, sdf_sum: vec![0.0; n], weight: vec![0; n], free: vec![0; n] }
    }

    pub fn len(&self) -> usize {
        self.weight.len()
    }

    pub fn is_empty(&self) -> bool {
        self.weight.is_empty()
    }

    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        (k * self.dims[1] + j) * self.dims[0] + i
    }

    /// Centre of voxel (i, j, k) in the object frame.
    pub fn center(&self, i: usize, j: usize, k: usize) -> Vector3<f64> {
        self.origin + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * self.voxel
    }

    /// Fuse one frame: `mask[pixel] == 1` marks object pixels.
    pub fn integrate(&mut self, k: &Pinhole, camera_from_object: &Isometry3<f64>, depth: &Depth, mask: &[u8]) {
        let [nx, ny, nz] = self.dims;
        let t = self.trunc;
        for kk in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let p = camera_from_object * Point3::from(self.center(i, j, kk));
                    let Some((u, v)) = k.project(&p.coords).and_then(|(u, v)| k.pixel(u, v)) else { continue };
                    let pix = v * k.width + u;
                    let d = depth.data[pix] as f64;
                    if !(d > 0.0 && d.is_finite()) {
                        continue;
                    }
                    let sdf = d - p.z;
                    let idx = self.index(i, j, kk);
                    if mask[pix] == 1 {
                        if sdf > t {
                            self.free[idx] = self.free[idx].saturating_add(1);
                        } else if sdf > -t {
                            self.sdf_sum[idx] += sdf as f32;
                            self.weight[idx] = self.weight[idx].saturating_add(1);
                        }
                    } else if sdf > -t {
                        // The ray reaches another surface (table, hand, background) at or
                        // behind this voxel: the voxel is not the object.
                        self.free[idx] = self.free[idx].saturating_add(1);
                    }
                }
            }
        }
    }

    pub fn cell(&self, idx: usize) -> Cell {
        let (w, f) = (self.weight[idx], self.free[idx]);
        if w > 0 && f <= 2 * w {
            Cell::Observed(self.sdf_sum[idx] / w as f32)
        } else if f > 0 {
            Cell::Free
        } else {
            Cell::Unknown
        }
    }
}

/// Shape prior for the unseen part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Prior {
    /// Revolve about the vertical axis through (`cx`, `cy`) (object frame).
    Revolve {
        cx: f64,
        cy: f64,
    },
    Extrude,
    /// Unknown stays outside (free-space carving and observed surface only).
    None,
}

/// A circle fit of the observed surface about the plane normal: axis and robust residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisFit {
    pub cx: f64,
    pub cy: f64,
    /// Median |radius − slice radius| (m).
    pub median_residual: f64,
    /// Fraction of points within `inlier_tol` of their slice's radius.
    pub inlier_fraction: f64,
    /// Angle around the axis covered by the points (radians, 0–2π).
    pub arc: f64,
    pub max_radius: f64,
}

/// Fit a vertical symmetry axis to surface `points` (object frame): Kåsa's algebraic circle fit
/// with one centre shared by all height slices (linear least squares), then per-slice median
/// radii and residuals.
pub fn fit_axis(points: &[Vector3<f64>], slice: f64, inlier_tol: f64) -> Option<AxisFit> {
    if points.len() < 20 {
        return None;
    }
    let zmin = points.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    let slice_of = |p: &Vector3<f64>| ((p.z - zmin) / slice) as usize;
    let ns = points.iter().map(slice_of).max()? + 1;
    // Unknowns: a, b (centre), c_k per slice; rows: 2a x + 2b y + c_k = x² + y².
    let m = 2 + ns;
    let mut ata = DMatrix::<f64>::zeros(m, m);
    let mut atb = DVector::<f64>::zeros(m);
    let mut used = vec![false; ns];
    for p in points {
        let k = slice_of(p);
        used[k] = true;
        let row = [(0, 2.0 * p.x), (1, 2.0 * p.y), (2 + k, 1.0)];
        let rhs = p.x * p.x + p.y * p.y;
        for &(i, a) in &row {
            atb[i] += a * rhs;
            for &(j, b) in &row {
                ata[(i, j)] += a * b;
            }
        }
    }
    for (k, u) in used.iter().enumerate() {
        if !u {
            ata[(2 + k, 2 + k)] = 1.0;
        }
    }
    let sol = ata.lu().solve(&atb)?;
    let (cx, cy) = (sol[0], sol[1]);
    let mut radii: Vec<Vec<f64>> = vec![Vec::new(); ns];
    for p in points {
        radii[slice_of(p)].push(((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt());
    }
    let med: Vec<f64> = radii
        .iter_mut()
        .map(|r| {
            if r.is_empty() {
                return 0.0;
            }
            r.sort_by(f64::total_cmp);
            r[r.len() / 2]
        })
        .collect();
    let mut res: Vec<f64> = points.iter().map(|p| (((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt() - med[slice_of(p)]).abs()).collect();
    let inliers = res.iter().filter(|r| **r < inlier_tol).count() as f64 / res.len() as f64;
    res.sort_by(f64::total_cmp);
    // Angular coverage: 36 sectors.
    let mut sectors = [false; 36];
    for p in points {
        let a = (p.y - cy).atan2(p.x - cx) + std::f64::consts::PI;
        sectors[((a / (2.0 * std::f64::consts::PI) * 36.0) as usize).min(35)] = true;
    }
    let arc = sectors.iter().filter(|s| **s).count() as f64 / 36.0 * 2.0 * std::f64::consts::PI;
    let max_radius = med.iter().copied().fold(0.0, f64::max);
    Some(AxisFit { cx, cy, median_residual: res[res.len() / 2], inlier_fraction: inliers, arc, max_radius })
}

/// The 99th-percentile height (z) of `points`: the top of a solid of revolution fitted to
/// them, robust to the depth's tails. `None` for no points.
pub fn top_height(points: &[Vector3<f64>]) -> Option<f64> {
    let mut zs: Vec<f64> = points.iter().map(|p| p.z).collect();
    zs.sort_by(f64::total_cmp);
    zs.get((zs.len().max(1) - 1) * 99 / 100).copied()
}

/// A solid of revolution about the vertical axis through (`cx`, `cy`) (object frame, z up
/// from the support plane) whose radius at each height is the **median** distance of the
/// observed surface `points` there (slices of `slice` m; heights without points take the
/// radius of the nearest height with them), from the plane up to the points' 99th-percentile
/// height, meshed at `voxel`. For noisy estimated depth: the median ignores the depth's
/// tails, where the angle-averaged TSDF profile of [`complete`] grows with them. `None` with
/// too few points.
pub fn lathe(points: &[Vector3<f64>], cx: f64, cy: f64, slice: f64, voxel: f64) -> Option<hoiprior_core::mesh::TriMesh> {
    if points.len() < 20 {
        return None;
    }
    let top = top_height(points)?;
    if top <= slice {
        return None;
    }
    let ns = (top / slice).ceil() as usize;
    let mut radii: Vec<Vec<f64>> = vec![Vec::new(); ns];
    for p in points {
        if p.z >= 0.0 && p.z < top {
            radii[((p.z / slice) as usize).min(ns - 1)].push(((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt());
        }
    }
    let med: Vec<Option<f64>> = radii
        .iter_mut()
        .map(|r| {
            (r.len() >= 5).then(|| {
                r.sort_by(f64::total_cmp);
                r[r.len() / 2]
            })
        })
        .collect();
    let known: Vec<usize> = (0..ns).filter(|&k| med[k].is_some()).collect();
    if known.is_empty() {
        return None;
    }
    // Fill gaps from the nearest known slice (ties: the lower one), then a 3-slice median.
    let filled: Vec<f64> = (0..ns)
        .map(|k| {
            let j = *known.iter().min_by_key(|&&j| (j as i64 - k as i64).unsigned_abs()).expect("non-empty");
            med[j].expect("known")
        })
        .collect();
    let profile: Vec<f64> = (0..ns)
        .map(|k| {
            let mut w = [filled[k.saturating_sub(1)], filled[k], filled[(k + 1).min(ns - 1)]];
            w.sort_by(f64::total_cmp);
            w[1]
        })
        .collect();
    revolve_profile(&profile, slice, top, cx, cy, voxel)
}

/// The solid of revolution about the vertical axis through (`cx`, `cy`) whose radius is
/// `profile[k]` at the middle of slice `k` (slices of `slice` m from the plane, linear in
/// between), from the plane up to `top`, meshed at `voxel`. `None` for an empty mesh.
pub fn revolve_profile(profile: &[f64], slice: f64, top: f64, cx: f64, cy: f64, voxel: f64) -> Option<hoiprior_core::mesh::TriMesh> {
    let ns = profile.len();
    if ns == 0 || top <= 0.0 {
        return None;
    }
    let rmax = profile.iter().copied().fold(0.0, f64::max);
    let radius_at = |z: f64| -> f64 {
        let x = (z / slice - 0.5).clamp(0.0, (ns - 1) as f64);
        let (k, f) = (x.floor() as usize, x - x.floor());
        let k1 = (k + 1).min(ns - 1);
        profile[k] * (1.0 - f) + profile[k1] * f
    };
    let field = |p: &Vector3<f64>| -> f64 {
        let r = ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt();
        (r - radius_at(p.z)).max(-p.z).max(p.z - top)
    };
    let m = rmax + 2.0 * voxel;
    let lo = Vector3::new(cx - m, cy - m, -2.0 * voxel);
    let hi = Vector3::new(cx + m, cy + m, top + 2.0 * voxel);
    let (verts, tris) = hoiprior_core::mesh::marching_tetrahedra(field, lo, hi, voxel);
    let mesh = largest_component(&verts, &tris);
    (!mesh.triangles.is_empty()).then_some(mesh)
}

/// The closed field (m, negative inside) of the volume under `prior`. The outermost voxel layer
/// is outside, so the extracted surface is closed.
pub fn complete(vol: &Volume, prior: Prior) -> Vec<f32> {
    let [nx, ny, nz] = vol.dims;
    let t = vol.trunc as f32;
    let cells: Vec<Cell> = (0..vol.len()).map(|i| vol.cell(i)).collect();
    let mut field = vec![t; vol.len()];
    // Column rule (extrude): unknown below an observed inside voxel is inside, down to the
    // support plane.
    let extrude = |field: &mut Vec<f32>, cells: &[Cell]| {
        for j in 0..ny {
            for i in 0..nx {
                let mut below_surface = false;
                for kk in (0..nz).rev() {
                    let idx = vol.index(i, j, kk);
                    match cells[idx] {
                        Cell::Observed(d) => {
                            field[idx] = d;
                            if d < 0.0 {
                                below_surface = true;
                            }
                        }
                        Cell::Free => {
                            field[idx] = t;
                            below_surface = false;
                        }
                        // Not below the support plane (the object frame's z = 0).
                        Cell::Unknown => field[idx] = if below_surface && vol.center(i, j, kk).z >= 0.0 { -t } else { t },
                    }
                }
            }
        }
    };
    match prior {
        Prior::None => {
            for (f, c) in field.iter_mut().zip(&cells) {
                *f = match c {
                    Cell::Observed(d) => *d,
                    _ => t,
                };
            }
        }
        Prior::Extrude => extrude(&mut field, &cells),
        Prior::Revolve { cx, cy } => {
            // Profile bins (radius, height) at voxel pitch: mean of observed values over angle.
            let rmax =
                (0..2).flat_map(|a| [vol.origin[a], vol.origin[a] + vol.dims[a] as f64 * vol.voxel]).fold(0.0f64, |m, v| m.max(v.abs()))
                    + (cx.abs() + cy.abs());
            let nr = (rmax * 1.5 / vol.voxel) as usize + 2;
            let mut sum = vec![0.0f64; nr * nz];
            let mut cnt = vec![0u32; nr * nz];
            let rbin = |p: &Vector3<f64>| ((((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt() / vol.voxel) as usize).min(nr - 1);
            for kk in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let idx = vol.index(i, j, kk);
                        let v = match cells[idx] {
                            Cell::Observed(d) => d as f64,
                            Cell::Free => t as f64,
                            Cell::Unknown => continue,
                        };
                        let b = kk * nr + rbin(&vol.center(i, j, kk));
                        sum[b] += v;
                        cnt[b] += 1;
                    }
                }
            }
            // Profile cells never observed at any angle: inside below an inside cell.
            let mut profile = vec![t; nr * nz];
            for r in 0..nr {
                let mut below = false;
                for kk in (0..nz).rev() {
                    let b = kk * nr + r;
                    if cnt[b] > 0 {
                        let v = (sum[b] / cnt[b] as f64) as f32;
                        profile[b] = v;
                        below = v < 0.0;
                    } else {
                        profile[b] = if below { -t } else { t };
                    }
                }
            }
            for kk in 0..nz {
                for j in 0..ny {
                    for i in 0..nx {
                        let idx = vol.index(i, j, kk);
                        field[idx] = match cells[idx] {
                            Cell::Observed(d) => d,
                            Cell::Free => t,
                            Cell::Unknown => profile[kk * nr + rbin(&vol.center(i, j, kk))],
                        };
                    }
                }
            }
        }
    }
    // Closed: the border is outside; the first layer above the plane may be inside (the
    // object's base), the layer below the plane is outside.
    for kk in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if i == 0 || j == 0 || kk == 0 || i + 1 == nx || j + 1 == ny || kk + 1 == nz {
                    field[vol.index(i, j, kk)] = t;
                }
            }
        }
    }
    field
}

/// Extract the zero surface of `field` (on `vol`'s grid) as a closed mesh, largest component.
pub fn extract(vol: &Volume, field: &[f32]) -> hoiprior_core::mesh::TriMesh {
    let h = vol.voxel;
    let lo = vol.origin + Vector3::repeat(0.5 * h);
    let hi = lo + Vector3::new((vol.dims[0] - 1) as f64, (vol.dims[1] - 1) as f64, (vol.dims[2] - 1) as f64) * h;
    let lookup = |p: &Vector3<f64>| -> f64 {
        let q = (p - lo) / h;
        let (i, j, k) = (q.x.round(), q.y.round(), q.z.round());
        if i < 0.0 || j < 0.0 || k < 0.0 {
            return vol.trunc;
        }
        let (i, j, k) = (i as usize, j as usize, k as usize);
        if i >= vol.dims[0] || j >= vol.dims[1] || k >= vol.dims[2] {
            return vol.trunc;
        }
        field[vol.index(i, j, k)] as f64
    };
    let (verts, tris) = hoiprior_core::mesh::marching_tetrahedra(lookup, lo, hi, h);
    largest_component(&verts, &tris)
}

/// The connected component with the most triangles, vertices renumbered.
pub fn largest_component(verts: &[Vector3<f64>], tris: &[[u32; 3]]) -> hoiprior_core::mesh::TriMesh {
    let mut parent: Vec<usize> = (0..verts.len()).collect();
    fn find(p: &mut [usize], mut x: usize) -> usize {
        while p[x] != x {
            p[x] = p[p[x]];
            x = p[x];
        }
        x
    }
    for t in tris {
        let a = find(&mut parent, t[0] as usize);
        for &v in &t[1..] {
            let b = find(&mut parent, v as usize);
            if a != b {
                parent[b] = a;
            }
        }
    }
    let mut count = vec![0usize; verts.len()];
    for t in tris {
        let r = find(&mut parent, t[0] as usize);
        count[r] += 1;
    }
    let best = (0..verts.len()).max_by_key(|&i| (count[i], std::cmp::Reverse(i)));
    let mut remap = vec![u32::MAX; verts.len()];
    let mut out = hoiprior_core::mesh::TriMesh { vertices: Vec::new(), triangles: Vec::new() };
    let Some(best) = best else { return out };
    for t in tris {
        if find(&mut parent, t[0] as usize) != best {
            continue;
        }
        let mut tri = [0u32; 3];
        for (c, &v) in t.iter().enumerate() {
            if remap[v as usize] == u32::MAX {
                remap[v as usize] = out.vertices.len() as u32;
                let p = verts[v as usize];
                out.vertices.push([p.x, p.y, p.z]);
            }
            tri[c] = remap[v as usize];
        }
        out.triangles.push(tri);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The top of a 2 cm block seen from above, extruded: the solid goes down to the support
    /// plane (z = 0), not into the volume's margin below it.
    #[test]
    fn extrusion_stops_at_the_support_plane() {
        let k = Pinhole { width: 60, height: 60, fx: 150.0, fy: 150.0, cx: 30.0, cy: 30.0 };
        let down = nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI);
        let object_from_camera = Isometry3::from_parts(nalgebra::Translation3::new(0.0, 0.0, 0.3), down);
        let (mut depth, mut mask) = (vec![0.0f32; 3600], vec![0u8; 3600]);
        for v in 0..60 {
            for u in 0..60 {
                let ray = object_from_camera.rotation * k.unproject(u, v, 1.0);
                let top = object_from_camera.translation.vector + ray * ((0.02 - 0.3) / ray.z);
                let on = top.x.abs() < 0.015 && top.y.abs() < 0.015;
                let h = if on { 0.02 } else { 0.0 };
                let x = object_from_camera.translation.vector + ray * ((h - 0.3) / ray.z);
                depth[v * 60 + u] = (object_from_camera.inverse() * nalgebra::Point3::from(x)).z as f32;
                mask[v * 60 + u] = on as u8;
            }
        }
        let mut vol = Volume::new(Vector3::new(-0.03, -0.03, -0.006), Vector3::new(0.03, 0.03, 0.04), 0.002, 0.008);
        vol.integrate(&k, &object_from_camera.inverse(), &Depth { width: 60, height: 60, data: depth }, &mask);
        let mesh = extract(&vol, &complete(&vol, Prior::Extrude));
        let (lo, hi) = mesh.bbox().expect("a solid");
        assert!(lo[2] > -0.0015 && lo[2] < 0.0015, "bottom at {} m", lo[2]);
        assert!((hi[2] - 0.02).abs() < 0.003, "top at {} m", hi[2]);
    }

    /// Noisy points on the seen third of a cylinder (radius 3 cm, 10 cm tall), a tenth of
    /// them 2 cm off (stereo's tails): the lathe keeps the median radius and the height.
    #[test]
    fn the_lathe_takes_the_median_radius_of_noisy_points() {
        let mut rng = hoiprior_core::rng::Lcg::new(5);
        let pts: Vec<Vector3<f64>> = (0..3000)
            .map(|i| {
                let a = std::f64::consts::PI * (0.3 + 0.6 * rng.uniform());
                let r = 0.03 + rng.gauss(0.003) + if i % 10 == 0 { 0.02 } else { 0.0 };
                Vector3::new(r * a.cos(), r * a.sin(), 0.005 + 0.095 * rng.uniform())
            })
            .collect();
        let mesh = lathe(&pts, 0.0, 0.0, 0.004, 0.002).expect("a solid");
        assert!(mesh.is_watertight());
        let (lo, hi) = mesh.bbox().unwrap();
        let (w, h) = (hi[0] - lo[0], hi[2] - lo[2]);
        assert!((w - 0.06).abs() < 0.004, "width {w}");
        assert!((h - 0.1).abs() < 0.005, "height {h}");
        assert!(lathe(&pts[..10], 0.0, 0.0, 0.004, 0.002).is_none());
    }

    #[test]
    fn axis_fit_finds_a_cylinder_and_rejects_a_box() {
        let mut rng = hoiprior_core::rng::Lcg::new(2);
        // Front half of a cylinder, radius 4 cm, axis at (0.01, -0.02).
        let cyl: Vec<Vector3<f64>> = (0..800)
            .map(|_| {
                let a = std::f64::consts::PI * (0.5 + rng.uniform());
                Vector3::new(0.01 + 0.04 * a.cos() + rng.gauss(0.0005), -0.02 + 0.04 * a.sin(), 0.12 * rng.uniform())
            })
            .collect();
        let fit = fit_axis(&cyl, 0.005, 0.004).unwrap();
        assert!((fit.cx - 0.01).abs() < 0.002 && (fit.cy + 0.02).abs() < 0.002, "{fit:?}");
        assert!(fit.median_residual < 0.001 && fit.inlier_fraction > 0.95);
        // Front and top faces of a box.
        let boxy: Vec<Vector3<f64>> = (0..800)
            .map(|i| {
                if i % 2 == 0 {
                    Vector3::new(-0.05, 0.08 * rng.centered(), 0.1 * rng.uniform())
                } else {
                    Vector3::new(0.05 * rng.centered(), 0.08 * rng.centered(), 0.1)
                }
            })
            .collect();
        let fit = fit_axis(&boxy, 0.005, 0.004).unwrap();
        assert!(fit.inlier_fraction < 0.7 || fit.median_residual > 0.003, "{fit:?}");
    }

    #[test]
    fn largest_component_drops_specks() {
        let v: Vec<Vector3<f64>> = (0..6).map(|i| Vector3::new(i as f64, (i % 2) as f64, 0.0)).collect();
        let m = largest_component(&v, &[[0, 1, 2], [1, 2, 3], [4, 5, 4]]);
        assert_eq!(m.triangles.len(), 2);
        assert_eq!(m.vertices.len(), 4);
    }
}
