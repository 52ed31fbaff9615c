//! Fixture shared by the `sim` benchmark and the tests of `src/sim/` (included by `src/sim/mod.rs` with
//! `#[path]`): a power grasp of the open default hand round a standing can, closed against the
//! can's exact distance function. The parent module provides `SkinnedHand`, `HandModel`,
//! `HandPose`, `TriMesh`, `Isometry3`, `Vector3` and `Translation3`.
//!
//! Hand frame (right hand): fingers +x, palm facing −z, thumb +y. The can's axis runs along the
//! hand's y (across the palm, parallel to the knuckles) at `x = 5 cm`, the palm pressing
//! `squeeze` into it. Each digit flexes its three joints together (MCP : PIP : DIP = 1 : 1.1 :
//! 0.8 of the flexion limit; the thumb about the axis that turns it toward the palm, starting
//! opened away from it, since at rest it reaches across the palm into the can) until its deepest
//! vertex is `squeeze` inside the can (a negative `squeeze`: that far outside), found by a scan
//! and bisection. The world frame
//! turns the hand so the can stands upright (world z), held by friction against gravity along
//! its axis, as a can is held.

use super::*;

const DIGITS: [[usize; 3]; 5] = [[1, 2, 3], [4, 5, 6], [7, 8, 9], [10, 11, 12], [13, 14, 15]];

/// A grasp of a can: the posed hand mesh (world), the can mesh (its frame: axis z, centred),
/// and the can's pose.
#[derive(Debug, Clone)]
pub struct CanGrasp {
    pub hand: TriMesh,
    pub can: TriMesh,
    pub world_from_can: Isometry3<f64>,
    /// Digits that reached the can (the others closed fully without touching it).
    pub touching: usize,
}

/// Closed cylinder, axis z, centred at the origin: `segments` around, `rings` bands on the side.
pub fn cylinder(radius: f64, height: f64, segments: u32, rings: u32) -> TriMesh {
    let mut vertices = Vec::new();
    for k in 0..=rings {
        let z = height * (k as f64 / rings as f64 - 0.5);
        for j in 0..segments {
            let a = std::f64::consts::TAU * j as f64 / segments as f64;
            vertices.push([radius * a.cos(), radius * a.sin(), z]);
        }
    }
    let bottom = vertices.len() as u32;
    vertices.push([0.0, 0.0, -height / 2.0]);
    vertices.push([0.0, 0.0, height / 2.0]);
    let at = |k: u32, j: u32| k * segments + j % segments;
    let mut triangles = Vec::new();
    for k in 0..rings {
        for j in 0..segments {
            triangles.push([at(k, j), at(k, j + 1), at(k + 1, j + 1)]);
            triangles.push([at(k, j), at(k + 1, j + 1), at(k + 1, j)]);
        }
    }
    for j in 0..segments {
        triangles.push([bottom, at(0, j + 1), at(0, j)]);
        triangles.push([bottom + 1, at(rings, j), at(rings, j + 1)]);
    }
    TriMesh { vertices, triangles }
}

/// Power grasp of a can of `radius` and `height` (m) with `squeeze` (m) of pressure depth.
pub fn can_grasp(hand: &SkinnedHand, radius: f64, height: f64, squeeze: f64) -> CanGrasp {
    let (xc, zc) = (0.05, -0.0105 - radius + squeeze);
    let sdf = |p: &Vector3<f64>| (((p.x - xc).powi(2) + (p.z - zc).powi(2)).sqrt() - radius).max(p.y.abs() - height / 2.0);
    let thumb_dir = hand.skeleton.joints[14].pivot - hand.skeleton.joints[13].pivot;
    let thumb_axis = thumb_dir.cross(&-Vector3::z()).normalize();
    let set = |art: &mut [f64], d: usize, c: f64| {
        for (k, &j) in DIGITS[d].iter().enumerate() {
            let o = 3 * (j - 1);
            if d == 4 {
                let theta = [0.5, 0.7, 0.9][k] * c;
                for a in 0..3 {
                    art[o + a] = thumb_axis[a] * theta;
                }
            } else {
                let hi = hand.limits[o + 1][1];
                art[o + 1] = ([1.0, 1.1, 0.8][k] * c * hi / 1.6).min(hi);
            }
        }
    };
    let mut pose = HandPose { global: Vector3::zeros(), translation: Vector3::zeros(), articulation: vec![0.0; 45] };
    let mut touching = 0;
    for d in 0..5 {
        let ids = hand.vertices_of_joints(&DIGITS[d]);
        let mut depth = |c: f64| {
            set(&mut pose.articulation, d, c);
            hand.vertices_of(&pose, &ids).iter().map(&sdf).fold(f64::INFINITY, f64::min)
        };
        // The thumb at rest reaches across the palm into the can: it starts opened away.
        let start = if d == 4 { -1.0 } else { 0.0 };
        let (mut lo, mut hi) = (start, None);
        let mut c = start;
        while c < 1.0 {
            let next = (c + 0.025f64).min(1.0);
            if depth(next) < -squeeze {
                hi = Some(next);
                break;
            }
            lo = next;
            c = next;
        }
        if let Some(mut h) = hi {
            touching += 1;
            for _ in 0..12 {
                let mid = 0.5 * (lo + h);
                if depth(mid) < -squeeze {
                    h = mid;
                } else {
                    lo = mid;
                }
            }
        }
        set(&mut pose.articulation, d, lo);
    }
    // World: the hand's y (the can's axis) up.
    pose.global = Vector3::x() * std::f64::consts::FRAC_PI_2;
    let world_from_hand = pose.world_from_wrist();
    let vertices = hand.vertices(&pose).iter().map(|v| [v.x, v.y, v.z]).collect();
    let centre = world_from_hand * nalgebra::Point3::new(xc, 0.0, zc);
    CanGrasp {
        hand: TriMesh { vertices, triangles: hand.faces().to_vec() },
        can: cylinder(radius, height, 96, 4),
        world_from_can: Isometry3::from_parts(Translation3::from(centre.coords), Default::default()),
        touching,
    }
}
