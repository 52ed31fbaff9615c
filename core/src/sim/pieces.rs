//! The collision pieces and mass properties of the simulation, as plain arrays, so that another
//! engine can be given exactly what rapier simulates (the cross-check against pybullet,
//! `python/tests/test_sim_crosscheck.py`).

use super::{SimHand, SimObject};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rapier3d::prelude::{Pose, SharedShape};

/// Mass properties of a prepared object at a given mass (object frame, SI units).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct ObjectMass {
    /// Mass (kg).
    pub mass_kg: f64,
    /// Centre of mass (m, object frame).
    pub center_of_mass: [f64; 3],
    /// Inertia tensor (kg·m²) about the centre of mass, object axes, row-major.
    pub inertia: [[f64; 3]; 3],
    /// Principal moments of inertia (kg·m²), about the axes of [`ObjectMass::principal_axes`].
    pub principal_inertia: [f64; 3],
    /// Rotation from the principal frame to the object frame, quaternion `[x, y, z, w]`.
    pub principal_axes: [f64; 4],
}

/// Vertices of every convex piece of `shape` placed at `at` plus `offset`: one list per piece
/// (a convex polyhedron, a compound of them, or another convex primitive's hull points);
/// `None` for a shape that is not convex pieces (a triangle mesh).
fn convex_vertices(shape: &SharedShape, offset: Vector3<f64>) -> Option<Vec<Vec<Vector3<f64>>>> {
    let one = |pose: &Pose, s: &SharedShape| -> Option<Vec<Vector3<f64>>> {
        let poly = s.as_convex_polyhedron()?;
        Some(
            poly.points()
                .iter()
                .map(|p| {
                    let w = pose * *p;
                    Vector3::new(w.x as f64, w.y as f64, w.z as f64) + offset
                })
                .collect(),
        )
    };
    match shape.as_compound() {
        Some(c) => c.shapes().iter().map(|(pose, s)| one(pose, s)).collect(),
        None => one(&Pose::IDENTITY, shape).map(|v| vec![v]),
    }
}

impl SimObject {
    /// Vertices (m, object frame) of each convex piece of the collider, in the collider's order;
    /// each piece is the convex hull of its vertices.
    pub fn piece_vertices(&self) -> Vec<Vec<Vector3<f64>>> {
        convex_vertices(&self.shape, Vector3::zeros()).unwrap_or_default()
    }

    /// Mass properties as simulated at `mass_kg` (the closed mesh's, or the pieces' for an open
    /// mesh; see [`SimObject::new`]).
    pub fn mass_properties(&self, mass_kg: f64) -> ObjectMass {
        let mut m = self.unit_mass;
        m.set_mass(mass_kg as f32, true);
        let i = m.reconstruct_inertia_matrix();
        let cols = [i.x_axis, i.y_axis, i.z_axis];
        let inertia = Matrix3::from_fn(|r, c| cols[c][r] as f64);
        let p = m.principal_inertia();
        let q = m.principal_inertia_local_frame;
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(q.w as f64, q.x as f64, q.y as f64, q.z as f64));
        ObjectMass {
            mass_kg,
            center_of_mass: self.local_com.into(),
            inertia: [0, 1, 2].map(|r| [0, 1, 2].map(|c| inertia[(r, c)])),
            principal_inertia: [p.x as f64, p.y as f64, p.z as f64],
            principal_axes: [q.i, q.j, q.k, q.w],
        }
    }
}

impl SimHand {
    /// Vertices (m, world frame) of each convex piece of a [`SimHand::convex_pieces`] hand, in
    /// the collider's order; `None` for a [`SimHand::mesh`] hand (one triangle mesh, not convex
    /// pieces).
    pub fn piece_vertices(&self) -> Option<Vec<Vec<Vector3<f64>>>> {
        convex_vertices(&self.shape, self.origin)
    }
}
