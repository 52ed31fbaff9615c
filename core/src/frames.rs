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
}
