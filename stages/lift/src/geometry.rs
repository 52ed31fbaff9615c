//! Camera geometry and point-set helpers: pinhole projection, back-projection, RANSAC plane
//! fitting, hand capsules, rigid fits. Hand-written because each is a few lines on nalgebra;
//! parry provides the mesh distance queries used elsewhere.

use hoiprior_core::rng::Lcg;
use hoiprior_schemas::{CameraCalibration, HandFrame, KEYPOINT_PARENTS};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Pinhole intrinsics (pixels; OpenCV convention, pixel centres at +0.5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Pinhole {
    pub fn from_calibration(c: &CameraCalibration) -> Self {
        Pinhole { width: c.width as usize, height: c.height as usize, fx: c.fx, fy: c.fy, cx: c.cx, cy: c.cy }
    }
    /// Pixel coordinates of a camera-frame point (`None` behind the camera).
    pub fn project(&self, p: &Vector3<f64>) -> Option<(f64, f64)> {
        (p.z > 1e-6).then(|| (self.fx * p.x / p.z + self.cx, self.fy * p.y / p.z + self.cy))
    }
    /// Camera-frame point at pixel centre (`u`, `v`) and depth `z`.
    pub fn unproject(&self, u: usize, v: usize, z: f64) -> Vector3<f64> {
        Vector3::new((u as f64 + 0.5 - self.cx) / self.fx * z, (v as f64 + 0.5 - self.cy) / self.fy * z, z)
    }
    /// The pixel containing (`u`, `v`), if inside the image.
    pub fn pixel(&self, u: f64, v: f64) -> Option<(usize, usize)> {
        (u >= 0.0 && v >= 0.0 && u < self.width as f64 && v < self.height as f64).then_some((u as usize, v as usize))
    }
    pub fn matrix(&self) -> Matrix3<f64> {
        Matrix3::new(self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)
    }
}

/// A plane `n·x + d = 0` with unit normal `n`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    pub n: Vector3<f64>,
    pub d: f64,
}

impl Plane {
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.n.dot(p) + self.d
    }

    /// Where the ray `origin + t·ray` (t > 0) is `h` above the plane; `None` when it is
    /// parallel to the plane or gets there behind its origin.
    pub fn ray_at_height(&self, origin: &Vector3<f64>, ray: &Vector3<f64>, h: f64) -> Option<Vector3<f64>> {
        let denom = self.n.dot(ray);
        let t = (h - self.distance(origin)) / denom;
        (denom.abs() > 1e-9 && t > 0.0).then(|| origin + ray * t)
    }
}

/// Row-major indices of the pixels whose centres lie within `r` pixels of (`u`, `v`).
pub fn disc_pixels(k: &Pinhole, u: f64, v: f64, r: f64) -> impl Iterator<Item = usize> + '_ {
    let (y0, y1) = ((v - r).floor().max(0.0) as usize, ((v + r).ceil().max(0.0) as usize).min(k.height));
    let (x0, x1) = ((u - r).floor().max(0.0) as usize, ((u + r).ceil().max(0.0) as usize).min(k.width));
    (y0..y1).flat_map(move |y| (x0..x1).map(move |x| (x, y))).filter_map(move |(x, y)| {
        let (du, dv) = (x as f64 + 0.5 - u, y as f64 + 0.5 - v);
        (du * du + dv * dv <= r * r).then_some(y * k.width + x)
    })
}

/// RANSAC plane through `points` (seeded): the plane with most inliers within `tol`, refined by
/// least squares on its inliers; its normal is flipped to point toward `up_hint`. `None` for
/// fewer than 3 points or no plane with 3 inliers.
pub fn ransac_plane(points: &[Vector3<f64>], tol: f64, iterations: usize, up_hint: &Vector3<f64>, seed: u64) -> Option<(Plane, usize)> {
    if points.len() < 3 {
        return None;
    }
    let mut rng = Lcg::new(seed);
    let mut best: Option<(Plane, usize)> = None;
    for _ in 0..iterations {
        let pick = |rng: &mut Lcg| points[(rng.next_u64() % points.len() as u64) as usize];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let n = (b - a).cross(&(c - a));
        if n.norm() < 1e-9 {
            continue;
        }
        let n = n.normalize();
        let plane = Plane { n, d: -n.dot(&a) };
        let count = points.iter().filter(|p| plane.distance(p).abs() < tol).count();
        if best.is_none_or(|(_, c)| count > c) {
            best = Some((plane, count));
        }
    }
    let (plane, _) = best?;
    let inliers: Vec<Vector3<f64>> = points.iter().copied().filter(|p| plane.distance(p).abs() < tol).collect();
    let mut refined = fit_plane(&inliers).unwrap_or(plane);
    if refined.n.dot(up_hint) < 0.0 {
        refined = Plane { n: -refined.n, d: -refined.d };
    }
    let count = points.iter().filter(|p| refined.distance(p).abs() < tol).count();
    Some((refined, count))
}

/// Least-squares plane (smallest principal axis of the covariance).
pub fn fit_plane(points: &[Vector3<f64>]) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let c = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = cov.symmetric_eigen();
    let i = eig.eigenvalues.imin();
    let n = eig.eigenvectors.column(i).into_owned().normalize();
    Some(Plane { n, d: -n.dot(&c) })
}

/// Hand bones as segments (world, m).
pub type Bones = Vec<(Vector3<f64>, Vector3<f64>)>;

/// The bones of a tracked hand as capsule segments (parent → child keypoint, world).
pub fn hand_segments(frame: &HandFrame, min_confidence: f32) -> Vec<(Vector3<f64>, Vector3<f64>)> {
    let ok = |i: usize| frame.keypoints.get(i).copied().flatten().filter(|_| frame.confidence.get(i).is_some_and(|c| *c >= min_confidence));
    let mut out = Vec::new();
    for (i, &parent) in KEYPOINT_PARENTS.iter().enumerate() {
        if parent == usize::MAX {
            continue;
        }
        if let (Some(a), Some(b)) = (ok(parent), ok(i)) {
            out.push((Vector3::from(a), Vector3::from(b)));
        }
    }
    // The palm: wrist to each MCP is already a bone; add the MCP ring across the knuckles.
    for (a, b) in [(5, 9), (9, 13), (13, 17), (1, 5)] {
        if let (Some(a), Some(b)) = (ok(a), ok(b)) {
            out.push((Vector3::from(a), Vector3::from(b)));
        }
    }
    out
}

/// Distance from `p` to the nearest segment.
pub fn distance_to_segments(p: &Vector3<f64>, segments: &[(Vector3<f64>, Vector3<f64>)]) -> f64 {
    segments.iter().map(|(a, b)| hoiprior_core::sdf::segment_distance(p, a, b).0).fold(f64::INFINITY, f64::min)
}

/// A frame on the support plane: origin at `origin` projected onto the plane, z along the plane
/// normal, x along world x projected onto the plane (world y where x is nearly normal).
pub fn plane_frame(plane: &Plane, origin: &Vector3<f64>) -> Isometry3<f64> {
    let z = plane.n;
    let x0 = if z.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    let x = (x0 - z * z.dot(&x0)).normalize();
    let y = z.cross(&x);
    let rot = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
    let o = origin - z * plane.distance(origin);
    Isometry3::from_parts(Translation3::from(o), UnitQuaternion::from_rotation_matrix(&rot))
}

/// Least-squares rigid transform mapping `src[i]` onto `dst[i]` (core's Kabsch).
pub fn kabsch(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Option<Isometry3<f64>> {
    hoiprior_core::frames::rigid_fit(src, dst, None)
}

/// `p` as a point (for isometry products).
pub fn pt(p: &Vector3<f64>) -> Point3<f64> {
    Point3::from(*p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    #[test]
    fn ransac_finds_the_table_under_clutter() {
        let mut rng = Lcg::new(3);
        let mut pts: Vec<Vector3<f64>> = (0..400).map(|_| Vector3::new(rng.uniform(), rng.uniform(), 0.75 + rng.gauss(0.001))).collect();
        pts.extend((0..150).map(|_| Vector3::new(0.5 + 0.05 * rng.centered(), 0.5 + 0.05 * rng.centered(), 0.8 + 0.1 * rng.uniform())));
        let (plane, inliers) = ransac_plane(&pts, 0.005, 200, &Vector3::z(), 1).unwrap();
        assert!(plane.n.z > 0.999, "{plane:?}");
        assert!((plane.d + 0.75).abs() < 0.002);
        assert!(inliers >= 390);
    }

    proptest! {
        #[test]
        fn kabsch_recovers_a_rigid_motion(ax in -1.0..1.0f64, ay in -1.0..1.0f64, az in -1.0..1.0f64, tx in -1.0..1.0f64) {
            let iso = Isometry3::new(Vector3::new(tx, 0.2, -0.1), Vector3::new(ax, ay, az));
            let src: Vec<Vector3<f64>> = (0..10).map(|i| Vector3::new((i as f64).sin(), (i as f64 * 1.3).cos(), i as f64 * 0.1)).collect();
            let dst: Vec<Vector3<f64>> = src.iter().map(|p| (iso * pt(p)).coords).collect();
            let fit = kabsch(&src, &dst).unwrap();
            for (s, d) in src.iter().zip(&dst) {
                prop_assert!(((fit * pt(s)).coords - d).norm() < 1e-9);
            }
        }

        #[test]
        fn projection_inverts_unprojection(u in 0usize..320, v in 0usize..240, z in 0.1..5.0f64) {
            let k = Pinhole { width: 320, height: 240, fx: 288.0, fy: 288.0, cx: 160.0, cy: 120.0 };
            let p = k.unproject(u, v, z);
            let (pu, pv) = k.project(&p).unwrap();
            prop_assert!((pu - (u as f64 + 0.5)).abs() < 1e-9 && (pv - (v as f64 + 0.5)).abs() < 1e-9);
            prop_assert_eq!(k.pixel(pu, pv), Some((u, v)));
        }
    }
}
