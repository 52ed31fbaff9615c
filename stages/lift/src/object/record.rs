//! The lifted object's record and outputs: the quality figures of the mesh against the object
//! points (watertightness, volume, fit residual, observed fraction, extent), the
//! [`LiftObject`] record, and the QA artifacts (masks, fused depth, sampled points).

use super::Grasp;
use super::mesh::Shape;
use crate::geometry::Plane;
use crate::{LiftedObject, WARN, metrics};
use hoiprior_core::frames::pose_from_iso;
use hoiprior_core::mesh::TriMesh;
use hoiprior_schemas::lift::{LiftObject, LiftQuality};
use hoiprior_schemas::stage::{Severity, StageWarning};
use nalgebra::{Isometry3, Point3, Vector3};

/// The figures of the earlier steps that go into the quality record.
pub(super) struct Counts {
    pub(super) depth_points: usize,
    pub(super) object_points: usize,
    pub(super) hand_occlusion: f64,
    pub(super) anchor_scale: Option<f64>,
}

/// The lifted object: its quality figures (a warning when the mesh is not watertight), its
/// record, and the masks, fused depth maps and points (at most about 20 000) of the views.
#[allow(clippy::too_many_arguments)]
pub(super) fn lifted_object(
    g: &Grasp<'_>,
    shape: Shape,
    depth_source: String,
    observed: Vec<crate::provider::ObservedView>,
    points: &[Vector3<f64>],
    support: &Plane,
    counts: Counts,
    warnings: &mut Vec<StageWarning>,
) -> LiftedObject {
    let (ep, k, side, frame) = (g.ep, g.k, g.side, g.frame);
    let Shape { mesh, world_from_object, method, uid, symmetry_residual, symmetric } = shape;
    let Counts { depth_points, object_points, hand_occlusion, anchor_scale } = counts;
    let watertight = mesh.is_watertight();
    let volume_m3 = mesh.signed_volume();
    if !watertight {
        warnings.push(WARN.make(Severity::Warning, "mesh_not_closed", "the object mesh is not watertight".into(), Some(side), Some(frame)));
    }
    let placed = metrics::Placed::new(&mesh, world_from_object);
    let step = (points.len() / 2000).max(1);
    let sample: Vec<Vector3<f64>> = points.iter().step_by(step).copied().collect();
    let fit_residual_m =
        placed.as_ref().map_or(f64::NAN, |p| sample.iter().map(|q| p.distance(q)).sum::<f64>() / sample.len().max(1) as f64);
    let observed_fraction = observed_fraction(&mesh, &world_from_object, points, 0.003);
    let (lo, hi) = mesh.bbox().unwrap_or(([0.0; 3], [0.0; 3]));
    let record = LiftObject {
        hand: side,
        frame,
        timestamp_ns: ep.timestamps_ns[frame],
        uid,
        mesh: None,
        method,
        depth_source,
        world_from_object: pose_from_iso(&world_from_object),
        support_plane: [support.n.x, support.n.y, support.n.z, support.d],
        quality: LiftQuality {
            views: observed.len(),
            depth_points,
            object_points,
            observed_fraction,
            fit_residual_m,
            symmetry_residual_m: symmetry_residual,
            symmetric,
            hand_occlusion,
            anchor_scale,
            watertight,
            volume_m3,
            extent_m: [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]],
        },
        frames: observed.iter().map(|v| v.frame).collect(),
    };
    let step = (points.len() / 20_000).max(1);
    let (masks, depths) = observed.into_iter().map(|v| ((v.frame, v.mask), v.depth.data)).unzip();
    LiftedObject {
        record,
        mesh,
        world_from_object,
        points: points.iter().step_by(step).map(|p| [p.x as f32, p.y as f32, p.z as f32]).collect(),
        masks,
        depths,
        width: k.width,
        height: k.height,
    }
}

/// Fraction of mesh vertices within `tol` of an observed point.
fn observed_fraction(mesh: &TriMesh, world_from_object: &Isometry3<f64>, points: &[Vector3<f64>], tol: f64) -> f64 {
    let key = |p: &Vector3<f64>| ((p.x / tol).floor() as i64, (p.y / tol).floor() as i64, (p.z / tol).floor() as i64);
    let mut keys: Vec<(i64, i64, i64)> = points.iter().map(key).collect();
    keys.sort_unstable();
    keys.dedup();
    let near = mesh
        .vertices
        .iter()
        .filter(|v| {
            let (a, b, c) = key(&(world_from_object * Point3::from(Vector3::from(**v))).coords);
            (-1..=1).any(|i| (-1..=1).any(|j| (-1..=1).any(|l| keys.binary_search(&(a + i, b + j, c + l)).is_ok())))
        })
        .count();
    near as f64 / mesh.vertices.len().max(1) as f64
}
