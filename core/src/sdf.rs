//! Signed-distance primitives (negative inside, metres) for building closed meshes with
//! [`crate::mesh::marching_tetrahedra`]: the open hand and the synthetic object library.

use nalgebra::Vector3;

/// Distance from `p` to segment `ab` and the segment parameter of the closest point.
pub fn segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> (f64, f64) {
    let ab = b - a;
    let t = ((p - a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
    ((p - (a + ab * t)).norm(), t)
}

/// Polynomial smooth minimum (blend radius `k`).
pub fn smooth_min(a: f64, b: f64, k: f64) -> f64 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    b + (a - b) * h - k * h * (1.0 - h)
}

/// Box with half extents `half`, edges rounded by `radius`.
pub fn rounded_box(p: &Vector3<f64>, center: &Vector3<f64>, half: &Vector3<f64>, radius: f64) -> f64 {
    let q = (p - center).abs() - (half - Vector3::repeat(radius));
    let outside = q.map(|v| v.max(0.0)).norm();
    outside + q.x.max(q.y).max(q.z).min(0.0) - radius
}

/// Capsule around segment `ab`.
pub fn capsule(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>, r: f64) -> f64 {
    segment_distance(p, a, b).0 - r
}

/// Cylinder along z from `z0` to `z1`, radius `r`, axis through (`cx`, `cy`).
pub fn z_cylinder(p: &Vector3<f64>, cx: f64, cy: f64, r: f64, z0: f64, z1: f64) -> f64 {
    let d_r = ((p.x - cx).powi(2) + (p.y - cy).powi(2)).sqrt() - r;
    let d_z = (z0 - p.z).max(p.z - z1);
    let (a, b) = (d_r.max(0.0), d_z.max(0.0));
    (a * a + b * b).sqrt() + d_r.max(d_z).min(0.0)
}

/// Torus in the plane spanned by `u`, `v` (unit, orthogonal) around `center`: major radius
/// `big`, tube radius `small`.
pub fn torus(p: &Vector3<f64>, center: &Vector3<f64>, u: &Vector3<f64>, v: &Vector3<f64>, big: f64, small: f64) -> f64 {
    let d = p - center;
    let w = u.cross(v);
    let in_plane = (d.dot(u).powi(2) + d.dot(v).powi(2)).sqrt() - big;
    (in_plane * in_plane + d.dot(&w).powi(2)).sqrt() - small
}

/// Sphere.
pub fn sphere(p: &Vector3<f64>, center: &Vector3<f64>, r: f64) -> f64 {
    (p - center).norm() - r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_have_the_right_sign_and_scale() {
        let o = Vector3::zeros();
        assert!((sphere(&Vector3::new(2.0, 0.0, 0.0), &o, 1.0) - 1.0).abs() < 1e-12);
        assert!((rounded_box(&Vector3::new(0.0, 0.0, 2.0), &o, &Vector3::repeat(1.0), 0.1) - 1.0).abs() < 1e-12);
        assert!(rounded_box(&o, &o, &Vector3::repeat(1.0), 0.1) < 0.0);
        assert!((z_cylinder(&Vector3::new(0.0, 0.0, 0.5), 0.0, 0.0, 1.0, 0.0, 1.0) + 0.5).abs() < 1e-12);
        assert!((z_cylinder(&Vector3::new(3.0, 0.0, 0.5), 0.0, 0.0, 1.0, 0.0, 1.0) - 2.0).abs() < 1e-12);
        let (u, v) = (Vector3::x(), Vector3::y());
        assert!((torus(&Vector3::new(2.0, 0.0, 0.0), &o, &u, &v, 2.0, 0.5) + 0.5).abs() < 1e-12);
        assert!(smooth_min(1.0, 1.0, 0.1) < 1.0);
        assert!((capsule(&Vector3::new(0.5, 1.0, 0.0), &o, &Vector3::x(), 0.25) - 0.75).abs() < 1e-12);
    }
}
