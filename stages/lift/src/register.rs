//! Catalog-mesh registration: place a known mesh (HOT3D object library, a user-given mesh, the
//! meshes an episode carries) on the observed points. A coarse global search (each catalog axis
//! as "up" along the support-plane normal × 24 turns about it, resting on the plane) seeds
//! trimmed point-to-point ICP (closest points by parry's BVH projection, rigid update by
//! Kabsch); the best few seeds are refined. Hand-written rather than Open3D's
//! `registration_icp` (no Rust binding); the loop is short and its pieces are libraries.

use crate::geometry::{Plane, kabsch, pt};
use hoiprior_core::mesh::TriMesh;
use hoiprior_core::metrics::Solid;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

/// Result of registering one catalog mesh.
#[derive(Debug, Clone, PartialEq)]
pub struct Registration {
    pub world_from_object: Isometry3<f64>,
    /// Mean distance of the observed points to the placed mesh (m).
    pub residual_m: f64,
    /// Fraction of observed points within `inlier_m` of the placed mesh.
    pub inlier_fraction: f64,
    /// |observed height above the plane − mesh height above the plane| (m).
    pub height_error_m: f64,
}

fn icp(mesh: &Solid, points: &[Vector3<f64>], mut t: Isometry3<f64>, iterations: usize) -> (Isometry3<f64>, f64) {
    let mut score = f64::INFINITY;
    for it in 0..=iterations {
        let inv = t.inverse();
        let mut pairs: Vec<(f64, Vector3<f64>, Vector3<f64>)> = points
            .iter()
            .map(|q| {
                let local = (inv * pt(q)).coords;
                let c = mesh.query(&local).closest;
                ((c - local).norm(), c, *q)
            })
            .collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        // Trim the worst 10 % (hand-contact pixels, mask bleed).
        let keep = (pairs.len() * 9 / 10).max(3);
        score = pairs[..keep].iter().map(|p| p.0).sum::<f64>() / keep as f64;
        if it == iterations {
            break;
        }
        let src: Vec<Vector3<f64>> = pairs[..keep].iter().map(|p| p.1).collect();
        let dst: Vec<Vector3<f64>> = pairs[..keep].iter().map(|p| p.2).collect();
        match kabsch(&src, &dst) {
            Some(next) => t = next,
            None => break,
        }
    }
    (t, score)
}

/// Register `catalog` (its own frame) to `observed` world points resting on `plane`.
pub fn register(catalog: &TriMesh, observed: &[Vector3<f64>], plane: &Plane, inlier_m: f64) -> Option<Registration> {
    if observed.len() < 10 || catalog.triangles.is_empty() {
        return None;
    }
    // The catalog mesh in its own frame: closest points for ICP.
    let mesh = Solid::new(catalog, Isometry3::identity()).ok()?;
    let stride = |n: usize| (observed.len() / n).max(1);
    let coarse: Vec<Vector3<f64>> = observed.iter().step_by(stride(300)).copied().collect();
    let fine: Vec<Vector3<f64>> = observed.iter().step_by(stride(2000)).copied().collect();
    let centroid = observed.iter().sum::<Vector3<f64>>() / observed.len() as f64;
    let obs_height = observed.iter().map(|p| plane.distance(p)).fold(f64::NEG_INFINITY, f64::max);
    let cat_centroid = catalog.vertices.iter().map(|v| Vector3::from(*v)).sum::<Vector3<f64>>() / catalog.vertices.len() as f64;
    let ups = [Vector3::x(), -Vector3::x(), Vector3::y(), -Vector3::y(), Vector3::z(), -Vector3::z()];
    let mut seeds: Vec<(f64, Isometry3<f64>)> = Vec::new();
    for up in ups {
        // An "up" axis whose height above the plane does not match the observed top within
        // 3 cm is skipped (the final fit must match it within `catalog_max_height_error_m`).
        let along: Vec<f64> = catalog.vertices.iter().map(|v| Vector3::from(*v).dot(&up)).collect();
        let height = along.iter().copied().fold(f64::NEG_INFINITY, f64::max) - along.iter().copied().fold(f64::INFINITY, f64::min);
        if (height - obs_height).abs() > 0.03 {
            continue;
        }
        let to_normal = UnitQuaternion::rotation_between(&up, &plane.n).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(
                &nalgebra::Unit::new_normalize(up.cross(&Vector3::x()).try_normalize(1e-9).unwrap_or(Vector3::y())),
                std::f64::consts::PI,
            )
        });
        for step in 0..24 {
            let yaw = UnitQuaternion::from_axis_angle(&nalgebra::Unit::new_normalize(plane.n), step as f64 * std::f64::consts::PI / 12.0);
            let rot = yaw * to_normal;
            // Rest on the plane, horizontal centre under the observed centroid.
            let rotated: Vec<Vector3<f64>> = catalog.vertices.iter().map(|v| rot * Vector3::from(*v)).collect();
            let lowest = rotated.iter().map(|p| plane.n.dot(p)).fold(f64::INFINITY, f64::min);
            let c = rot * cat_centroid;
            let horizontal = (centroid - c) - plane.n * plane.n.dot(&(centroid - c));
            let t = horizontal + plane.n * (-plane.d - lowest);
            let init = Isometry3::from_parts(Translation3::from(t), rot);
            let (fit, score) = icp(&mesh, &coarse, init, 8);
            seeds.push((score, fit));
        }
    }
    seeds.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut best: Option<(f64, Isometry3<f64>)> = None;
    for (_, seed) in seeds.into_iter().take(6) {
        let (fit, score) = icp(&mesh, &fine, seed, 25);
        if best.is_none_or(|(s, _)| score < s) {
            best = Some((score, fit));
        }
    }
    let (_, t) = best?;
    let inv = t.inverse();
    let d: Vec<f64> = observed.iter().map(|q| mesh.query(&(inv * pt(q)).coords).distance.abs()).collect();
    let residual_m = d.iter().sum::<f64>() / d.len() as f64;
    let inlier_fraction = d.iter().filter(|x| **x < inlier_m).count() as f64 / d.len() as f64;
    let mesh_height =
        catalog.vertices.iter().map(|v| plane.distance(&(t * Point3::from(Vector3::from(*v))).coords)).fold(f64::NEG_INFINITY, f64::max);
    Some(Registration { world_from_object: t, residual_m, inlier_fraction, height_error_m: (mesh_height - obs_height).abs() })
}
