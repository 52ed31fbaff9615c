//! The synthetic object library: real-world-sized household objects built in code as signed
//! distance fields and meshed by marching tetrahedra, so every mesh is closed and 2-manifold
//! (signed distance, penetration and volume work on them without repair).
//!
//! Object frame: base resting on z = 0, centred on the z axis (x, y), metres. Each object names
//! its grasp regions (`handle`, `body`, `rim`, ...) as boxes in the object frame, which the
//! synthetic episodes use to pick intent-dependent grasps.

use hoiprior_core::mesh::{TriMesh, marching_tetrahedra};
use hoiprior_core::sdf::{capsule, rounded_box, smooth_min, sphere, torus, z_cylinder};
use nalgebra::Vector3;

/// The kinds of objects in the library.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum ObjectKind {
    Mug,
    Bottle,
    Box,
    Can,
    Bowl,
    Ball,
    Cylinder,
    Phone,
    Spatula,
}

impl ObjectKind {
    /// Every kind, in a fixed order.
    pub const ALL: [ObjectKind; 9] = [
        ObjectKind::Mug,
        ObjectKind::Bottle,
        ObjectKind::Box,
        ObjectKind::Can,
        ObjectKind::Bowl,
        ObjectKind::Ball,
        ObjectKind::Cylinder,
        ObjectKind::Phone,
        ObjectKind::Spatula,
    ];

    /// The kind of a synthetic object uid (`<name>-<index>`, e.g. `mug-0`), or of a bare name.
    pub fn from_uid(uid: &str) -> Option<ObjectKind> {
        let name = uid.rsplit_once('-').map_or(uid, |(n, _)| n);
        ObjectKind::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Lower-case name (`mug`, `bottle`, ...).
    pub fn name(self) -> &'static str {
        match self {
            ObjectKind::Mug => "mug",
            ObjectKind::Bottle => "bottle",
            ObjectKind::Box => "box",
            ObjectKind::Can => "can",
            ObjectKind::Bowl => "bowl",
            ObjectKind::Ball => "ball",
            ObjectKind::Cylinder => "cylinder",
            ObjectKind::Phone => "phone",
            ObjectKind::Spatula => "spatula",
        }
    }

    /// Signed distance (m, negative inside) in the object frame.
    pub fn sdf(self, p: &Vector3<f64>) -> f64 {
        match self {
            // Hollow mug: outer radius 41 mm, height 95 mm, 5 mm wall, 6 mm base, ring handle.
            ObjectKind::Mug => {
                let outer = z_cylinder(p, 0.0, 0.0, 0.041, 0.0, 0.095);
                let inner = z_cylinder(p, 0.0, 0.0, 0.036, 0.006, 0.2);
                let cup = outer.max(-inner);
                let handle = torus(p, &Vector3::new(0.054, 0.0, 0.05), &Vector3::x(), &Vector3::z(), 0.022, 0.006);
                // Only the outer half of the ring: cut where it would enter the cup.
                let handle = handle.max(0.041 - p.x);
                smooth_min(cup, handle, 0.003)
            }
            // Bottle: body 33 mm radius to 170 mm, shoulder into a 13 mm neck to 225 mm.
            ObjectKind::Bottle => {
                let body = z_cylinder(p, 0.0, 0.0, 0.033, 0.0, 0.17);
                let neck = z_cylinder(p, 0.0, 0.0, 0.013, 0.15, 0.225);
                smooth_min(body, neck, 0.02)
            }
            ObjectKind::Box => rounded_box(p, &Vector3::new(0.0, 0.0, 0.09), &Vector3::new(0.06, 0.03, 0.09), 0.004),
            ObjectKind::Can => z_cylinder(p, 0.0, 0.0, 0.033, 0.0, 0.122),
            // Bowl: spherical shell (radius 75 mm, 6 mm thick) below its rim, on a foot ring.
            ObjectKind::Bowl => {
                let c = Vector3::new(0.0, 0.0, 0.08);
                let shell = (sphere(p, &c, 0.075).abs() - 0.003).max(p.z - 0.07);
                let foot = z_cylinder(p, 0.0, 0.0, 0.035, 0.0, 0.012);
                smooth_min(shell, foot, 0.004)
            }
            ObjectKind::Ball => sphere(p, &Vector3::new(0.0, 0.0, 0.035), 0.035),
            ObjectKind::Cylinder => z_cylinder(p, 0.0, 0.0, 0.025, 0.0, 0.15),
            ObjectKind::Phone => rounded_box(p, &Vector3::new(0.0, 0.0, 0.004), &Vector3::new(0.036, 0.0735, 0.004), 0.0035),
            // Wooden spatula lying flat: 180 mm handle, 60 × 80 mm blade, 5 mm thick.
            ObjectKind::Spatula => {
                let handle = capsule(p, &Vector3::new(-0.13, 0.0, 0.008), &Vector3::new(0.04, 0.0, 0.008), 0.008);
                let blade = rounded_box(p, &Vector3::new(0.08, 0.0, 0.0045), &Vector3::new(0.04, 0.03, 0.0045), 0.0025);
                smooth_min(handle, blade, 0.006)
            }
        }
    }

    /// Bounding box of the shape (object frame), padded for meshing.
    fn extent(self) -> (Vector3<f64>, Vector3<f64>) {
        let (lo, hi) = match self {
            ObjectKind::Mug => (Vector3::new(-0.045, -0.045, -0.003), Vector3::new(0.09, 0.045, 0.1)),
            ObjectKind::Bottle => (Vector3::new(-0.036, -0.036, -0.003), Vector3::new(0.036, 0.036, 0.23)),
            ObjectKind::Box => (Vector3::new(-0.063, -0.033, -0.003), Vector3::new(0.063, 0.033, 0.183)),
            ObjectKind::Can => (Vector3::new(-0.036, -0.036, -0.003), Vector3::new(0.036, 0.036, 0.125)),
            ObjectKind::Bowl => (Vector3::new(-0.082, -0.082, -0.003), Vector3::new(0.082, 0.082, 0.075)),
            ObjectKind::Ball => (Vector3::new(-0.038, -0.038, -0.003), Vector3::new(0.038, 0.038, 0.073)),
            ObjectKind::Cylinder => (Vector3::new(-0.028, -0.028, -0.003), Vector3::new(0.028, 0.028, 0.153)),
            ObjectKind::Phone => (Vector3::new(-0.039, -0.077, -0.003), Vector3::new(0.039, 0.077, 0.011)),
            ObjectKind::Spatula => (Vector3::new(-0.142, -0.034, -0.003), Vector3::new(0.124, 0.034, 0.02)),
        };
        (lo, hi)
    }

    /// Meshing pitch: a third of the thinnest feature, at most 3 mm.
    fn pitch(self) -> f64 {
        match self {
            ObjectKind::Phone => 0.002,
            ObjectKind::Spatula | ObjectKind::Bowl | ObjectKind::Mug => 0.0015,
            _ => 0.003,
        }
    }

    /// The closed mesh of this object (object frame, metres).
    pub fn mesh(self) -> TriMesh {
        let (lo, hi) = self.extent();
        let (v, t) = marching_tetrahedra(|p| self.sdf(p), lo, hi, self.pitch());
        TriMesh { vertices: v.iter().map(|p| [p.x, p.y, p.z]).collect(), triangles: t }
    }

    /// Named grasp regions (object frame boxes: min, max), e.g. the mug's `handle` and `body`.
    pub fn grasp_regions(self) -> Vec<(&'static str, [f64; 3], [f64; 3])> {
        match self {
            ObjectKind::Mug => {
                vec![("handle", [0.045, -0.01, 0.025], [0.085, 0.01, 0.075]), ("body", [-0.045, -0.045, 0.01], [0.041, 0.045, 0.09])]
            }
            ObjectKind::Bottle => {
                vec![("neck", [-0.015, -0.015, 0.16], [0.015, 0.015, 0.225]), ("body", [-0.035, -0.035, 0.02], [0.035, 0.035, 0.16])]
            }
            ObjectKind::Bowl => {
                vec![("rim", [-0.08, -0.08, 0.055], [0.08, 0.08, 0.072]), ("body", [-0.08, -0.08, 0.0], [0.08, 0.08, 0.055])]
            }
            ObjectKind::Spatula => {
                vec![("handle", [-0.14, -0.01, 0.0], [0.03, 0.01, 0.017]), ("blade", [0.04, -0.032, 0.0], [0.122, 0.032, 0.01])]
            }
            k => {
                let (lo, hi) = k.extent();
                vec![("body", [lo.x, lo.y, lo.z.max(0.0)], [hi.x, hi.y, hi.z])]
            }
        }
    }
}

/// A library object at a size: the kind's shape scaled by `scale` about the object frame's
/// origin (the base centre), so it still rests on z = 0. Synthetic episodes draw the target's
/// scale from [`crate::synth::SynthConfig::size_range`]; `scale` 1 is the kind as
/// built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SizedObject {
    pub kind: ObjectKind,
    pub scale: f64,
}

impl From<ObjectKind> for SizedObject {
    fn from(kind: ObjectKind) -> Self {
        SizedObject { kind, scale: 1.0 }
    }
}

impl SizedObject {
    /// Signed distance (m, negative inside) in the object frame: `s · sdf(p / s)` is the exact
    /// distance to the scaled surface.
    pub fn sdf(&self, p: &Vector3<f64>) -> f64 {
        self.scale * self.kind.sdf(&(p / self.scale))
    }

    /// A point given for the kind as built, on the scaled object (object frame).
    pub fn at(&self, p: Vector3<f64>) -> Vector3<f64> {
        p * self.scale
    }

    /// The closed mesh (object frame, metres): the kind's mesh with its vertices scaled.
    pub fn mesh(&self) -> TriMesh {
        let mut m = self.kind.mesh();
        if self.scale != 1.0 {
            for v in &mut m.vertices {
                for c in v.iter_mut() {
                    *c *= self.scale;
                }
            }
        }
        m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_object_is_closed_outward_and_real_sized() {
        for k in ObjectKind::ALL {
            let m = k.mesh();
            assert!(m.is_watertight(), "{} mesh is not closed", k.name());
            let vol = m.signed_volume();
            assert!(vol > 0.0, "{}: volume {vol} (normals must point outward)", k.name());
            let (lo, hi) = m.bbox().unwrap();
            let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
            let longest = size.iter().copied().fold(0.0, f64::max);
            assert!((0.06..0.3).contains(&longest), "{}: longest side {longest} m", k.name());
            assert!(lo[2].abs() < 0.002, "{} rests on z = 0 (min z {})", k.name(), lo[2]);
        }
    }

    #[test]
    fn a_scaled_object_is_the_kind_scaled() {
        let ball = SizedObject { kind: ObjectKind::Ball, scale: 1.2 };
        // Radius 35 mm → 42 mm, centre 35 → 42 mm above the base.
        assert!((ball.sdf(&Vector3::new(0.0, 0.0, 0.042)) + 0.042).abs() < 1e-12);
        assert!(ball.sdf(&Vector3::new(0.0, 0.0, 0.0)).abs() < 1e-12);
        let m = ball.mesh();
        assert!(m.is_watertight());
        let exact = 4.0 / 3.0 * std::f64::consts::PI * 0.042f64.powi(3);
        assert!((m.signed_volume() - exact).abs() / exact < 0.03, "{} vs {exact}", m.signed_volume());
        assert_eq!(SizedObject::from(ObjectKind::Can).mesh(), ObjectKind::Can.mesh());
        assert_eq!(ball.at(Vector3::new(0.0, 0.0, 0.07)), Vector3::new(0.0, 0.0, 0.07 * 1.2));
    }

    #[test]
    fn hollow_shapes_have_cavities_and_volumes_are_plausible() {
        // Mug: an empty cup holds ~0.35 l; the ceramic is a fraction of the outer cylinder.
        let mug = ObjectKind::Mug.mesh().signed_volume();
        let outer = std::f64::consts::PI * 0.041f64.powi(2) * 0.095;
        assert!(mug < 0.5 * outer && mug > 0.1 * outer, "mug material volume {mug} vs cylinder {outer}");
        assert!(ObjectKind::Mug.sdf(&Vector3::new(0.0, 0.0, 0.05)) > 0.0, "inside the cup is empty");
        assert!(ObjectKind::Mug.sdf(&Vector3::new(0.076, 0.0, 0.05)) < 0.0, "the handle is solid");
        // Can: analytic cylinder volume within 3 %.
        let can = ObjectKind::Can.mesh().signed_volume();
        let exact = std::f64::consts::PI * 0.033f64.powi(2) * 0.122;
        assert!((can - exact).abs() / exact < 0.03, "can {can} vs {exact}");
    }
}
