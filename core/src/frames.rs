//! Poses and frame conversions.
//!
//! Names follow `T_a_from_b`: a pose that maps coordinates in frame `b` to frame `a`.

use hoiprior_schemas::Pose;
use nalgebra::{Isometry3, Matrix3, Matrix4, Point3, Quaternion, Rotation3, Translation3, UnitQuaternion, Vector3};

/// A [`Pose`] as an nalgebra isometry (the quaternion is renormalized).
pub fn iso_from_pose(p: &Pose) -> Isometry3<f64> {
    let [w, x, y, z] = p.rotation_wxyz;
    let q = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
    Isometry3::from_parts(Translation3::new(p.translation[0], p.translation[1], p.translation[2]), q)
}

/// An isometry as a [`Pose`] with `w >= 0` (canonical sign).
pub fn pose_from_iso(iso: &Isometry3<f64>) -> Pose {
    let q = iso.rotation.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    let t = iso.translation.vector;
    Pose { translation: [t.x, t.y, t.z], rotation_wxyz: [s * q.w, s * q.i, s * q.j, s * q.k] }
}

/// Why a 4×4 matrix is not a rigid transform.
#[derive(Debug, Clone, PartialEq)]
pub enum RigidError {
    /// A value is NaN or infinite.
    NotFinite,
    /// The last row is not (0, 0, 0, 1).
    BadLastRow,
    /// The 3×3 block is not a rotation (orthonormality error or determinant given).
    NotRotation { orthonormality_error: f64, determinant: f64 },
}

impl std::fmt::Display for RigidError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RigidError::NotFinite => write!(f, "contains NaN or infinite values"),
            RigidError::BadLastRow => write!(f, "last row is not (0, 0, 0, 1)"),
            RigidError::NotRotation { orthonormality_error, determinant } => {
                write!(f, "rotation block is not orthonormal (|RᵀR − I| = {orthonormality_error:.3e}, det = {determinant:.4})")
            }
        }
    }
}

/// A row-major 4×4 rigid transform as an isometry; rejects scale, shear and reflections
/// (tolerance `1e-3` on `RᵀR − I`, enough for float32 sources).
pub fn iso_from_matrix(m: &Matrix4<f64>) -> Result<Isometry3<f64>, RigidError> {
    if m.iter().any(|v| !v.is_finite()) {
        return Err(RigidError::NotFinite);
    }
    let last = m.row(3);
    if last[0].abs() > 1e-6 || last[1].abs() > 1e-6 || last[2].abs() > 1e-6 || (last[3] - 1.0).abs() > 1e-6 {
        return Err(RigidError::BadLastRow);
    }
    let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
    let err = (r.transpose() * r - Matrix3::identity()).norm();
    let det = r.determinant();
    if err > 1e-3 || det < 0.0 {
        return Err(RigidError::NotRotation { orthonormality_error: err, determinant: det });
    }
    // Already checked orthonormal: the direct (Shepperd) quaternion extraction is exact up to
    // the float32 noise of the source; `Rotation3::from_matrix` would iterate for nothing.
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]), UnitQuaternion::new_normalize(q.into_inner())))
}

/// `T_world_from_source` for a y-up source world (ARKit, HOT3D Quest): `(x, y, z) ↦ (x, −z, y)`.
/// A proper rotation (+90° about x), so handedness is kept.
pub fn world_from_y_up() -> Isometry3<f64> {
    let r = Matrix3::new(1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0);
    Isometry3::from_parts(Translation3::identity(), UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)))
}

/// The rotation that maps a measured gravity direction (source world) onto −z (our world),
/// turning about the horizontal axis only (no yaw added).
pub fn world_from_gravity(gravity_source: Vector3<f64>) -> Option<Isometry3<f64>> {
    let g = gravity_source.try_normalize(1e-9)?;
    let q = UnitQuaternion::rotation_between(&g, &-Vector3::z()).unwrap_or_else(|| {
        // Opposite vectors: half turn about x.
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
    });
    Some(Isometry3::from_parts(Translation3::identity(), q))
}

/// Apply an isometry to a point given as an array.
pub fn transform_point(t: &Isometry3<f64>, p: [f64; 3]) -> [f64; 3] {
    let q = t * Point3::new(p[0], p[1], p[2]);
    [q.x, q.y, q.z]
}

/// Weighted least-squares rigid transform mapping `src[i]` onto `dst[i]` (Kabsch with the
/// reflection fix): minimises `Σ wᵢ |T·srcᵢ − dstᵢ|²`. `None` with fewer than 3 points of
/// positive weight or a degenerate cross-covariance. Hand-written: 3×3 SVD in nalgebra is
/// all it needs, and no geometry crate exposes the weighted form.
pub fn rigid_fit(src: &[Vector3<f64>], dst: &[Vector3<f64>], weights: Option<&[f64]>) -> Option<Isometry3<f64>> {
    if src.len() != dst.len() {
        return None;
    }
    let w = |i: usize| weights.map_or(1.0, |w| w[i].max(0.0));
    let (mut cs, mut cd, mut total, mut used) = (Vector3::zeros(), Vector3::zeros(), 0.0, 0);
    for i in 0..src.len() {
        let wi = w(i);
        if wi > 0.0 {
            cs += src[i] * wi;
            cd += dst[i] * wi;
            total += wi;
            used += 1;
        }
    }
    if used < 3 || total <= 0.0 {
        return None;
    }
    cs /= total;
    cd /= total;
    let mut h = Matrix3::zeros();
    for i in 0..src.len() {
        h += (src[i] - cs) * (dst[i] - cd).transpose() * w(i);
    }
    let svd = h.svd(true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (vt.transpose() * u.transpose()).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let r = vt.transpose() * d * u.transpose();
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Some(Isometry3::from_parts(Translation3::from(cd - rot * cs), rot))
}

/// Gaussian kernel with standard deviation `sigma` samples (radius 3σ), normalized; `[1]` for
/// `sigma <= 0`.
pub fn gaussian_kernel(sigma: f64) -> Vec<f64> {
    if sigma <= 0.0 {
        return vec![1.0];
    }
    let r = (3.0 * sigma).ceil() as i64;
    let k: Vec<f64> = (-r..=r).map(|i| (-(i as f64).powi(2) / (2.0 * sigma * sigma)).exp()).collect();
    let s: f64 = k.iter().sum();
    k.into_iter().map(|v| v / s).collect()
}

/// The 6D rotation representation: the first two columns of the rotation matrix
/// (`r00 r10 r20 r01 r11 r21`).
pub fn rotation_6d(q: &UnitQuaternion<f64>) -> [f64; 6] {
    let m = q.to_rotation_matrix();
    let m = m.matrix();
    [m[(0, 0)], m[(1, 0)], m[(2, 0)], m[(0, 1)], m[(1, 1)], m[(2, 1)]]
}

/// The rotation of a 6D representation (Gram–Schmidt on the two columns).
pub fn rotation_from_6d(r: &[f64; 6]) -> Option<UnitQuaternion<f64>> {
    let a = Vector3::new(r[0], r[1], r[2]).try_normalize(1e-12)?;
    let b = Vector3::new(r[3], r[4], r[5]);
    let b = (b - a * a.dot(&b)).try_normalize(1e-12)?;
    let c = a.cross(&b);
    Some(UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[a, b, c]))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn y_up_maps_to_z_up() {
        let t = world_from_y_up();
        let up = transform_point(&t, [0.0, 1.0, 0.0]);
        assert!((up[2] - 1.0).abs() < 1e-12 && up[0].abs() < 1e-12 && up[1].abs() < 1e-12);
        assert!((t.rotation.to_rotation_matrix().matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn gravity_alignment() {
        let t = world_from_gravity(Vector3::new(0.0, -9.81, 0.0)).unwrap();
        let g = t.rotation * Vector3::new(0.0, -1.0, 0.0);
        assert!((g - (-Vector3::z())).norm() < 1e-9);
        let id = world_from_gravity(Vector3::new(0.0, 0.0, -9.81)).unwrap();
        assert!(id.rotation.angle() < 1e-12);
    }

    #[test]
    fn rejects_scaled_matrix() {
        let mut m = Matrix4::identity();
        m[(0, 0)] = 2.0;
        assert!(matches!(iso_from_matrix(&m), Err(RigidError::NotRotation { .. })));
        m[(0, 0)] = f64::NAN;
        assert_eq!(iso_from_matrix(&m), Err(RigidError::NotFinite));
    }

    proptest! {
        #[test]
        fn pose_round_trip(ax in -3.0f64..3.0, ay in -3.0f64..3.0, az in -3.0f64..3.0,
                           tx in -5.0f64..5.0, ty in -5.0f64..5.0, tz in -5.0f64..5.0) {
            let iso = Isometry3::new(Vector3::new(tx, ty, tz), Vector3::new(ax, ay, az));
            let back = iso_from_pose(&pose_from_iso(&iso));
            prop_assert!((back.to_homogeneous() - iso.to_homogeneous()).norm() < 1e-9);
            let m = iso.to_homogeneous();
            let from_m = iso_from_matrix(&m).unwrap();
            prop_assert!((from_m.to_homogeneous() - m).norm() < 1e-9);
        }
    }

    #[test]
    fn rigid_fit_recovers_a_transform_and_6d_round_trips() {
        let t = Isometry3::from_parts(Translation3::new(0.1, -0.2, 0.3), UnitQuaternion::from_euler_angles(0.3, -0.5, 1.1));
        let src: Vec<Vector3<f64>> = (0..6).map(|i| Vector3::new(i as f64 * 0.01, (i * i) as f64 * 0.003, (i % 2) as f64 * 0.02)).collect();
        let dst: Vec<Vector3<f64>> = src.iter().map(|p| (t * Point3::from(*p)).coords).collect();
        let w = [1.0, 2.0, 0.5, 1.0, 1.0, 3.0];
        let f = rigid_fit(&src, &dst, Some(&w)).unwrap();
        assert!((f.translation.vector - t.translation.vector).norm() < 1e-9 && f.rotation.angle_to(&t.rotation) < 1e-9);
        assert!(rigid_fit(&src[..2], &dst[..2], None).is_none());
        let q = rotation_from_6d(&rotation_6d(&t.rotation)).unwrap();
        assert!(q.angle_to(&t.rotation) < 1e-12);
        let k = gaussian_kernel(1.5);
        assert!((k.iter().sum::<f64>() - 1.0).abs() < 1e-12 && k.len() == 11);
    }
}
