//! Surface and volume comparison of two meshes placed in the world: accuracy (reconstructed →
//! true, mean), completeness (true → reconstructed, mean), F-score at a distance, volume IoU,
//! and the coverage of the true surface by observed points. Distances and inside tests are
//! [`hoiprior_core::metrics::Solid`]'s (parry's BVH projection, pseudo-normal containment).

use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::Solid;
use hoiprior_core::rng::Lcg;
use nalgebra::{Isometry3, Point3, Vector3};

/// A mesh placed in the world, ready for distance queries: the core [`Solid`] (one
/// implementation of distance and containment) plus the source mesh, for surface samples.
pub struct Placed {
    solid: Solid,
    source: TriMesh,
}

impl std::fmt::Debug for Placed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Placed").field("triangles", &self.source.triangles.len()).finish()
    }
}

impl Placed {
    /// `None` for an empty or degenerate mesh.
    pub fn new(mesh: &TriMesh, world_from_mesh: Isometry3<f64>) -> Option<Self> {
        Some(Placed { solid: Solid::new(mesh, world_from_mesh).ok()?, source: mesh.clone() })
    }

    /// Unsigned distance from world point `p` to the surface (m).
    pub fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.solid.query(p).distance.abs()
    }

    /// Signed distance from world point `p` to the surface (m, negative inside): one query.
    pub fn signed_distance(&self, p: &Vector3<f64>) -> f64 {
        self.solid.signed_distance(p)
    }

    /// Whether world point `p` is inside the (closed, outward-oriented) mesh.
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        self.solid.contains(p)
    }

    /// `n` points on the surface, area-weighted, deterministic for `seed` (world frame).
    pub fn sample(&self, n: usize, seed: u64) -> Vec<Vector3<f64>> {
        let world_from_mesh = self.solid.world_from_mesh();
        sample_surface(&self.source, n, seed).iter().map(|p| (world_from_mesh * Point3::from(*p)).coords).collect()
    }

    /// World bounding box.
    pub fn bbox(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.solid.bbox()
    }
}

/// Area-weighted surface samples of `mesh` (mesh frame).
pub fn sample_surface(mesh: &TriMesh, n: usize, seed: u64) -> Vec<Vector3<f64>> {
    let v = |i: u32| Vector3::from(mesh.vertices[i as usize]);
    let mut cum = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0.0;
    for t in &mesh.triangles {
        total += 0.5 * (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0]))).norm();
        cum.push(total);
    }
    if total <= 0.0 {
        return Vec::new();
    }
    let mut rng = Lcg::new(seed);
    (0..n)
        .map(|_| {
            let x = rng.uniform() * total;
            let i = cum.partition_point(|c| *c < x).min(mesh.triangles.len() - 1);
            let t = mesh.triangles[i];
            let (mut a, mut b) = (rng.uniform(), rng.uniform());
            if a + b > 1.0 {
                a = 1.0 - a;
                b = 1.0 - b;
            }
            v(t[0]) + (v(t[1]) - v(t[0])) * a + (v(t[2]) - v(t[0])) * b
        })
        .collect()
}

/// Reconstruction quality against the truth.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct ShapeScores {
    /// Mean distance of reconstructed surface samples to the true surface (m).
    pub accuracy_m: f64,
    /// Mean distance of true surface samples to the reconstructed surface (m).
    pub completeness_m: f64,
    /// F-score at `tau` (harmonic mean of the fractions within `tau` both ways).
    pub fscore: f64,
    pub precision: f64,
    pub recall: f64,
    /// Volume intersection over union (grid sampled at 2 mm).
    pub volume_iou: f64,
    /// Fraction of the true surface within `tau` of an observed point.
    pub observed_coverage: f64,
    /// Distance between the two solids' centroids (m): the object's position error.
    pub center_error_m: f64,
    /// Reconstructed centroid minus true centroid (world, m; z up): which way it is off.
    pub center_offset_m: [f64; 3],
}

/// Compare `recon` against `truth` (both placed); `observed` are the fused points (world).
pub fn compare(recon: &Placed, truth: &Placed, observed: &[Vector3<f64>], tau: f64, samples: usize) -> ShapeScores {
    let rs = recon.sample(samples, 11);
    let ts = truth.sample(samples, 12);
    let rd: Vec<f64> = rs.iter().map(|p| truth.distance(p)).collect();
    let td: Vec<f64> = ts.iter().map(|p| recon.distance(p)).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len().max(1) as f64;
    let frac = |v: &[f64]| v.iter().filter(|d| **d < tau).count() as f64 / v.len().max(1) as f64;
    let (precision, recall) = (frac(&rd), frac(&td));
    let fscore = if precision + recall > 0.0 { 2.0 * precision * recall / (precision + recall) } else { 0.0 };
    // Observed coverage: true samples with an observed point within tau (grid hash of points).
    let cell = tau;
    let key = |p: &Vector3<f64>| ((p.x / cell).floor() as i64, (p.y / cell).floor() as i64, (p.z / cell).floor() as i64);
    let mut keys: Vec<((i64, i64, i64), usize)> = observed.iter().enumerate().map(|(i, p)| (key(p), i)).collect();
    keys.sort_unstable();
    let near = |p: &Vector3<f64>| {
        let (a, b, c) = key(p);
        for da in -1..=1 {
            for db in -1..=1 {
                for dc in -1..=1 {
                    let k = (a + da, b + db, c + dc);
                    let start = keys.partition_point(|(kk, _)| *kk < k);
                    for (kk, i) in &keys[start..] {
                        if *kk != k {
                            break;
                        }
                        if (observed[*i] - p).norm() < tau {
                            return true;
                        }
                    }
                }
            }
        }
        false
    };
    let observed_coverage = ts.iter().filter(|p| near(p)).count() as f64 / ts.len().max(1) as f64;
    // Volume IoU on a 2 mm grid over the union of the boxes.
    let (l1, h1) = recon.bbox();
    let (l2, h2) = truth.bbox();
    let (lo, hi) = (l1.inf(&l2), h1.sup(&h2));
    let step = 0.002;
    let n = ((hi - lo) / step).map(|v| v.ceil() as usize);
    let (mut inter, mut union) = (0usize, 0usize);
    let (mut sum_t, mut sum_r, mut n_t, mut n_r) = (Vector3::zeros(), Vector3::zeros(), 0usize, 0usize);
    for k in 0..n.z {
        for j in 0..n.y {
            for i in 0..n.x {
                let p = lo + Vector3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * step;
                let in_t = p.x >= l2.x && p.y >= l2.y && p.z >= l2.z && p.x <= h2.x && p.y <= h2.y && p.z <= h2.z && truth.contains(&p);
                let in_r = p.x >= l1.x && p.y >= l1.y && p.z >= l1.z && p.x <= h1.x && p.y <= h1.y && p.z <= h1.z && recon.contains(&p);
                if in_t {
                    sum_t += p;
                    n_t += 1;
                }
                if in_r {
                    sum_r += p;
                    n_r += 1;
                }
                inter += (in_t && in_r) as usize;
                union += (in_t || in_r) as usize;
            }
        }
    }
    let offset = if n_t > 0 && n_r > 0 { sum_r / n_r as f64 - sum_t / n_t as f64 } else { Vector3::repeat(f64::INFINITY) };
    let center_error_m = offset.norm();
    ShapeScores {
        accuracy_m: mean(&rd),
        completeness_m: mean(&td),
        fscore,
        precision,
        recall,
        volume_iou: if union > 0 { inter as f64 / union as f64 } else { 0.0 },
        observed_coverage,
        center_error_m,
        center_offset_m: [offset.x, offset.y, offset.z],
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hoiprior_core::mesh::marching_tetrahedra;

    fn sphere(r: f64) -> TriMesh {
        let (v, t) = marching_tetrahedra(|p| p.norm() - r, Vector3::repeat(-r - 0.01), Vector3::repeat(r + 0.01), 0.004);
        TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles: t }
    }

    #[test]
    fn identical_meshes_score_perfectly_and_offsets_are_measured() {
        let s = sphere(0.04);
        let a = Placed::new(&s, Isometry3::identity()).unwrap();
        let pts = a.sample(5000, 1);
        let same = compare(&a, &a, &pts, 0.005, 2000);
        assert!(same.accuracy_m < 1e-4 && same.fscore > 0.999 && same.volume_iou > 0.99 && same.observed_coverage > 0.99, "{same:?}");
        let b = Placed::new(&s, Isometry3::translation(0.003, 0.0, 0.0)).unwrap();
        let off = compare(&b, &a, &[], 0.005, 2000);
        assert!(off.accuracy_m > 0.0008 && off.accuracy_m < 0.003, "{off:?}");
        assert!(off.volume_iou < 0.95 && off.volume_iou > 0.7);
        assert_eq!(off.observed_coverage, 0.0);
        assert!((off.center_error_m - 0.003).abs() < 5e-4, "{off:?}");
    }
}
